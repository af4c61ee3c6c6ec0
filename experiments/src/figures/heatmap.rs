//! Heatmaps: a grid of values over two labelled axes with a colour bar.

use super::*;
use plotters::style::FontTransform;

/// A table of values drawn as coloured cells (viridis colour scale, dark = low, yellow =
/// high) with the value printed in each cell, e.g. a summary metric over two grid axes.
///
/// Row 0 is drawn at the top. Missing cells (`None`, non-finite values, or rows shorter than
/// the widest row) are drawn light grey with diagonal hatching and labelled "n/a"; the
/// legend beside the colour bar explains the hatching.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    /// Title printed above the grid.
    pub title: String,
    /// Title of the horizontal axis (columns), including the unit if any.
    pub x_label: String,
    /// Title of the vertical axis (rows), including the unit if any.
    pub y_label: String,
    /// Column labels, left to right (categorical or formatted numbers).
    pub x_ticks: Vec<String>,
    /// Row labels, top to bottom.
    pub y_ticks: Vec<String>,
    /// Cell values, `values[row][col]`.
    pub values: Vec<Vec<Option<f64>>>,
    /// Title of the colour bar: the quantity and its unit, e.g. `"RMSE [m]"`.
    pub value_label: String,
    /// Fixed colour range; values outside take the end colours. Default: finite data range.
    pub value_range: Option<(f64, f64)>,
    /// Decimals printed in the cells; default: 3 significant digits.
    pub decimals: Option<usize>,
    /// Picture size in px (width, height).
    pub size: (u32, u32),
    /// Logarithmic colour scale (for values spanning decades): colours and colour-bar ticks
    /// follow `log10(value)`; cells still print the value. Values `<= 0` are missing.
    pub log_scale: bool,
}

impl Default for Heatmap {
    fn default() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            x_ticks: Vec::new(),
            y_ticks: Vec::new(),
            values: Vec::new(),
            value_label: String::new(),
            value_range: None,
            decimals: None,
            size: DEFAULT_SIZE,
            log_scale: false,
        }
    }
}

impl Heatmap {
    /// An empty heatmap with title, axis titles and colour-bar title.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
        value_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            value_label: value_label.into(),
            ..Self::default()
        }
    }
}

/// Viridis colour map sampled at 9 points, linearly interpolated.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// Colour for `t` in [0, 1] (clamped; non-finite maps to the low end).
fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (p as f64 + f * (q as f64 - p as f64)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Black or white, whichever reads better on `c`.
fn text_color_on(c: RGBColor) -> RGBColor {
    let lum = 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
    if lum < 140.0 {
        WHITE
    } else {
        BLACK
    }
}

/// Font size that fits `text` into a `w` x `h` px box, at most `max`; `None` if below 9.
fn fitting_size(text: &str, w: f64, h: f64, max: f64, min: f64) -> Option<f64> {
    let chars = text.chars().count().max(1) as f64;
    let by_w = (w - 6.0) * 1.24 / (CHAR_EM * chars);
    let by_h = h * 0.5 * 1.24;
    let s = max.min(by_w).min(by_h);
    (s >= min).then_some(s)
}

const BAR_W: i32 = 22;

/// Renders a [`Heatmap`] to an SVG document.
///
/// Errors: picture size outside 320x240..4000x4000, an unusable `value_range`, values whose
/// magnitude exceeds 1e150, or more cells than the picture can show (cells under 3 px).
/// An empty grid is drawn as an empty frame with the note "no data".
pub fn render_heatmap(map: &Heatmap) -> Result<String, FigureError> {
    let id = chart_id("heatmap", &map.title);
    check_size(&id, map.size)?;
    let ncols = map.values.iter().map(|r| r.len()).max().unwrap_or(0).max(map.x_ticks.len());
    let nrows = map.values.len().max(map.y_ticks.len());
    let cell = |r: usize, c: usize| -> Option<f64> {
        map.values
            .get(r)
            .and_then(|row| row.get(c))
            .copied()
            .flatten()
            .filter(|v| v.is_finite() && (!map.log_scale || *v > 0.0))
    };
    // The colour coordinate of a value: itself, or its logarithm on a log scale.
    let colour_of = |v: f64| if map.log_scale { v.log10() } else { v };
    let finite: Vec<f64> = (0..nrows).flat_map(|r| (0..ncols).filter_map(move |c| cell(r, c))).collect();
    let span = match map.value_range {
        Some(r) => {
            let s = explicit_span(r, &id, "colour", map.log_scale)?;
            Span { lo: colour_of(s.lo), hi: colour_of(s.hi) }
        }
        None => auto_span(finite_bounds(finite.iter().map(|v| colour_of(*v))), 0.0, &id, "colour")?,
    };
    let bar_ticks_for =
        |target: usize| if map.log_scale { log_ticks(span, target) } else { linear_ticks(span, target) };
    let has_missing = finite.len() < nrows * ncols;
    let fmt_cell = |v: f64| match map.decimals {
        Some(d) if v.abs() < 1e6 => format!("{:.*}", d.min(10), v),
        _ => format_value(v, 3),
    };

    let (w, h) = (map.size.0 as i32, map.size.1 as i32);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w as u32, h as u32)).into_drawing_area();
        let err = draw_err(&id);
        root.fill(&WHITE).map_err(&err)?;
        let band = draw_title(&root, &map.title, &id)?;
        let axis_h = text_height(AXIS_TITLE_SIZE);
        let tick_h = text_height(TICK_SIZE);

        // Right block: colour bar, its tick labels and its title.
        let bar_ticks_probe = bar_ticks_for(6);
        let bar_label_w = bar_ticks_probe.max_label_width(TICK_SIZE);
        let na_w = text_width("n/a (missing)", LEGEND_SIZE) + 34;
        let right_block = (24 + BAR_W + 8 + bar_label_w + 14 + axis_h + 8).max(if has_missing { na_w + 20 } else { 0 });
        // Left block: y title and row labels (capped to a quarter of the width).
        let y_label_w = map.y_ticks.iter().map(|t| text_width(t, TICK_SIZE)).max().unwrap_or(0).min(w / 4);
        let left_block = CHART_MARGIN + axis_h + 12 + y_label_w + 10;
        let grid_x0 = left_block;
        let grid_x1 = w - CHART_MARGIN - right_block;
        let grid_w = (grid_x1 - grid_x0).max(1);
        let cell_w = grid_w as f64 / ncols.max(1) as f64;
        // Column labels: horizontal if they fit the cell width, else rotated (capped).
        let x_label_max = map.x_ticks.iter().map(|t| text_width(t, TICK_SIZE)).max().unwrap_or(0);
        let rotate = x_label_max as f64 > cell_w - 6.0;
        let x_label_cap = (h as f64 * 0.3) as i32;
        let x_labels_h = if rotate { x_label_max.min(x_label_cap) } else { tick_h };
        let grid_y0 = band + 10;
        let grid_y1 = h - CHART_MARGIN - axis_h - 12 - x_labels_h - 8;
        let grid_h = (grid_y1 - grid_y0).max(1);
        let cell_h = grid_h as f64 / nrows.max(1) as f64;
        if ncols > 0 && nrows > 0 && (cell_w < 3.0 || cell_h < 3.0) {
            return Err(FigureError::InvalidData {
                chart: id.clone(),
                reason: format!("{nrows}x{ncols} cells do not fit into {grid_w}x{grid_h} px"),
            });
        }
        let cx = |c: usize| grid_x0 + (c as f64 * cell_w).round() as i32;
        let cy = |r: usize| grid_y0 + (r as f64 * cell_h).round() as i32;

        for r in 0..nrows {
            for c in 0..ncols {
                let (x0, y0, x1, y1) = (cx(c), cy(r), cx(c + 1), cy(r + 1));
                let (text, color) = match cell(r, c) {
                    Some(v) => {
                        let fill = viridis((colour_of(v) - span.lo) / span.width());
                        root.draw(&Rectangle::new([(x0, y0), (x1, y1)], fill.filled())).map_err(&err)?;
                        (fmt_cell(v), text_color_on(fill))
                    }
                    None => {
                        draw_hatched_cell(&root, (x0, y0), (x1, y1), &id)?;
                        ("n/a".to_string(), RGBColor(80, 80, 80))
                    }
                };
                if let Some(size) = fitting_size(&text, cell_w, cell_h, LEGEND_SIZE + 1.0, min_font_size(w as u32)) {
                    root.draw_text(
                        &text,
                        &anchored(text_style(size, color), HPos::Center, VPos::Center),
                        ((x0 + x1) / 2, (y0 + y1) / 2),
                    )
                    .map_err(&err)?;
                }
            }
        }
        // Thin white separators keep neighbouring cells of similar colour apart.
        let sep = WHITE.stroke_width(1);
        for c in 1..ncols {
            root.draw(&PathElement::new(vec![(cx(c), grid_y0), (cx(c), grid_y1)], sep)).map_err(&err)?;
        }
        for r in 1..nrows {
            root.draw(&PathElement::new(vec![(grid_x0, cy(r)), (grid_x1, cy(r))], sep)).map_err(&err)?;
        }
        root.draw(&Rectangle::new([(grid_x0, grid_y0), (grid_x1, grid_y1)], BLACK.stroke_width(1))).map_err(&err)?;
        if ncols == 0 || nrows == 0 {
            draw_no_data(&root, ((grid_x0 + grid_x1) / 2, (grid_y0 + grid_y1) / 2), &id)?;
        }

        // Axis labels.
        let tick_style = text_style(TICK_SIZE, BLACK);
        for (c, t) in map.x_ticks.iter().enumerate().take(ncols) {
            let x = (cx(c) + cx(c + 1)) / 2;
            if rotate {
                let style = anchored(tick_style.clone(), HPos::Right, VPos::Center).transform(FontTransform::Rotate270);
                root.draw_text(&fit_text(t, TICK_SIZE, x_label_cap), &style, (x, grid_y1 + 6))
            } else {
                let style = anchored(tick_style.clone(), HPos::Center, VPos::Top);
                root.draw_text(t, &style, (x, grid_y1 + 6))
            }
            .map_err(&err)?;
        }
        for (r, t) in map.y_ticks.iter().enumerate().take(nrows) {
            let y = (cy(r) + cy(r + 1)) / 2;
            let style = anchored(tick_style.clone(), HPos::Right, VPos::Center);
            root.draw_text(&fit_text(t, TICK_SIZE, y_label_w), &style, (grid_x0 - 8, y)).map_err(&err)?;
        }
        let axis_style = text_style(AXIS_TITLE_SIZE, BLACK);
        root.draw_text(
            &fit_text(&map.x_label, AXIS_TITLE_SIZE, grid_w),
            &anchored(axis_style.clone(), HPos::Center, VPos::Bottom),
            ((grid_x0 + grid_x1) / 2, h - CHART_MARGIN),
        )
        .map_err(&err)?;
        root.draw_text(
            &fit_text(&map.y_label, AXIS_TITLE_SIZE, grid_h),
            &anchored(axis_style.clone(), HPos::Center, VPos::Top).transform(FontTransform::Rotate270),
            (CHART_MARGIN, (grid_y0 + grid_y1) / 2),
        )
        .map_err(&err)?;

        // Colour bar (the legend of the cell colours), with the hatched "n/a" sample below.
        let bar_x0 = grid_x1 + 24;
        let bar_y0 = grid_y0;
        let bar_y1 = if has_missing { grid_y1 - 40 } else { grid_y1 }.max(bar_y0 + 20);
        let steps = 64;
        for k in 0..steps {
            let ya = bar_y1 - ((k as f64) / steps as f64 * (bar_y1 - bar_y0) as f64).round() as i32;
            let yb = bar_y1 - (((k + 1) as f64) / steps as f64 * (bar_y1 - bar_y0) as f64).round() as i32;
            let color = viridis((k as f64 + 0.5) / steps as f64);
            root.draw(&Rectangle::new([(bar_x0, yb), (bar_x0 + BAR_W, ya)], color.filled())).map_err(&err)?;
        }
        root.draw(&Rectangle::new([(bar_x0, bar_y0), (bar_x0 + BAR_W, bar_y1)], BLACK.stroke_width(1)))
            .map_err(&err)?;
        let bar_ticks = bar_ticks_for(tick_target(bar_y1 - bar_y0, 40));
        for (v, label) in bar_ticks.values.iter().zip(&bar_ticks.labels) {
            let t = (v - span.lo) / span.width();
            let y = bar_y1 - (t * (bar_y1 - bar_y0) as f64).round() as i32;
            root.draw(&PathElement::new(vec![(bar_x0 + BAR_W, y), (bar_x0 + BAR_W + 5, y)], BLACK.stroke_width(1)))
                .map_err(&err)?;
            root.draw_text(label, &anchored(tick_style.clone(), HPos::Left, VPos::Center), (bar_x0 + BAR_W + 8, y))
                .map_err(&err)?;
        }
        let bar_title_x = bar_x0 + BAR_W + 8 + bar_ticks.max_label_width(TICK_SIZE) + 14;
        root.draw_text(
            &fit_text(&map.value_label, AXIS_TITLE_SIZE, bar_y1 - bar_y0),
            &anchored(axis_style, HPos::Center, VPos::Top).transform(FontTransform::Rotate270),
            (bar_title_x.min(w - axis_h - 2), (bar_y0 + bar_y1) / 2),
        )
        .map_err(&err)?;
        if has_missing {
            let y = grid_y1 - 14;
            draw_swatch(&root, Swatch::Hatched, (bar_x0 - 4, bar_x0 + 30), y, &id)?;
            root.draw_text(
                "n/a (missing)",
                &anchored(text_style(LEGEND_SIZE, BLACK), HPos::Left, VPos::Center),
                (bar_x0 + 34, y),
            )
            .map_err(&err)?;
        }
        root.present().map_err(&err)?;
    }
    Ok(tidy_svg(&svg, ""))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    pub(crate) fn sample_map() -> Heatmap {
        Heatmap {
            x_ticks: vec!["10".into(), "25".into(), "50".into()],
            y_ticks: vec!["2 px, 5 %".into(), "5 px, 10 %".into()],
            values: vec![vec![Some(0.0123), Some(0.0081), Some(0.0052)], vec![Some(0.0412), None, Some(0.0154)]],
            ..Heatmap::new(
                "Final depth error per noise case",
                "n_pc [images]",
                "noise (pixel, odometry)",
                "final |z - ẑ| [m]",
            )
        }
    }

    #[test]
    fn renders_cells_labels_and_colour_bar() {
        let svg = render_heatmap(&sample_map()).unwrap();
        assert_clean(&svg);
        for s in [
            "Final depth error per noise case",
            "n_pc [images]",
            "noise (pixel, odometry)",
            "final |z - ẑ| [m]",
            "2 px, 5 %",
            "50",
            "0.0123",
            "0.0412",
            "n/a",
            "n/a (missing)",
        ] {
            assert!(svg.contains(s), "missing {s}");
        }
        // Low values dark, high values yellow: the extreme cells take the end colours.
        let lo = viridis(0.0);
        let hi = viridis(1.0);
        assert!(svg.contains(&format!("fill=\"#{:02X}{:02X}{:02X}\"", lo.0, lo.1, lo.2)));
        assert!(svg.contains(&format!("fill=\"#{:02X}{:02X}{:02X}\"", hi.0, hi.1, hi.2)));
    }

    #[test]
    fn deterministic() {
        let m = sample_map();
        assert_eq!(render_heatmap(&m).unwrap(), render_heatmap(&m).unwrap());
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let base = Heatmap::new("degenerate", "x", "y", "v [m]");
        let cases = vec![
            base.clone(),
            Heatmap { values: vec![vec![None, Some(f64::NAN)], vec![]], ..base.clone() },
            Heatmap {
                values: vec![vec![Some(3.0)]],
                x_ticks: vec!["a very long categorical column label indeed".into()],
                y_ticks: vec!["row".into(), "extra row without values".into()],
                ..base.clone()
            },
            Heatmap { values: vec![vec![Some(1e140), Some(-1e140)]], ..base.clone() },
            Heatmap {
                values: vec![vec![Some(2.0), Some(2.0)], vec![Some(2.0)]],
                decimals: Some(2),
                value_range: Some((0.0, 1.0)),
                ..base.clone()
            },
            Heatmap {
                values: (0..60).map(|r| (0..60).map(|c| Some((r * c) as f64)).collect()).collect(),
                x_ticks: (0..60).map(|c| format!("column {c}")).collect(),
                ..base.clone()
            },
        ];
        for m in &cases {
            match render_heatmap(m) {
                Ok(svg) => assert_clean(&svg),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        assert!(render_heatmap(&base).unwrap().contains("no data"));
        let too_many = Heatmap { values: vec![vec![Some(1.0); 1000]], ..base.clone() };
        assert!(matches!(render_heatmap(&too_many), Err(FigureError::InvalidData { .. })));
        let bad_range = Heatmap { values: vec![vec![Some(1.0)]], value_range: Some((1.0, f64::NAN)), ..base };
        assert!(matches!(render_heatmap(&bad_range), Err(FigureError::InvalidRange { .. })));
    }

    /// On a log scale the colours follow the decades (1, 10 and 100 take the low, middle
    /// and high colours; a linear scale would put 10 near the low end), the colour bar is
    /// ticked at powers of ten, the cells print the values, and a value <= 0 is missing.
    #[test]
    fn log_scale_colours_follow_the_decades() {
        let map = Heatmap {
            values: vec![vec![Some(1.0), Some(10.0), Some(100.0), Some(0.0)]],
            log_scale: true,
            ..Heatmap::new("log scale", "x", "y", "error [px]")
        };
        let svg = render_heatmap(&map).unwrap();
        assert_clean(&svg);
        for t in [0.0, 0.5, 1.0] {
            let c = viridis(t);
            assert!(svg.contains(&format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2)), "no colour at {t}");
        }
        assert!(svg.contains("10²") && svg.contains("n/a (missing)"));
        let linear = render_heatmap(&Heatmap { log_scale: false, ..map.clone() }).unwrap();
        let mid = viridis(0.5);
        assert!(!linear.contains(&format!("fill=\"#{:02X}{:02X}{:02X}\"", mid.0, mid.1, mid.2)));
        let bad = Heatmap { value_range: Some((0.0, 10.0)), ..map };
        assert!(matches!(render_heatmap(&bad), Err(FigureError::InvalidRange { .. })));
    }

    #[test]
    fn viridis_is_clamped() {
        assert_eq!(viridis(-1.0), viridis(0.0));
        assert_eq!(viridis(2.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
    }
}
