//! Small multiples: several [`LineChart`] panels in one picture under one title, with one
//! legend for all of them (Fig. 5: one panel per point).

use super::*;

/// Panels in a grid, filled row by row, each `panel_size` px.
///
/// The legend is gathered from the panels: every distinct series name (first occurrence
/// first) and, if any panel has shaded intervals, their label. It is drawn once, under
/// the grid, in as many columns as fit; the panels themselves are drawn without legends.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelChart {
    /// Title above the grid.
    pub title: String,
    /// The panels; their own `size` is replaced by `panel_size`.
    pub panels: Vec<LineChart>,
    /// Panels per row (at least 1).
    pub columns: usize,
    /// Size of one panel, px.
    pub panel_size: (u32, u32),
}

/// Renders a [`PanelChart`] to an SVG document (each panel by [`render_line_chart`]).
///
/// Errors: no panel, a panel or picture size out of bounds, or a panel's own error.
pub fn render_panel_chart(chart: &PanelChart) -> Result<String, FigureError> {
    let id = chart_id("panel chart", &chart.title);
    if chart.panels.is_empty() {
        return Err(FigureError::InvalidData { chart: id, reason: "no panels".into() });
    }
    check_size(&id, chart.panel_size)?;
    let columns = chart.columns.clamp(1, chart.panels.len());
    let rows = chart.panels.len().div_ceil(columns);
    let (pw, ph) = chart.panel_size;

    let mut entries: Vec<LegendEntry> = Vec::new();
    for s in chart.panels.iter().flat_map(|p| &p.series) {
        if !s.name.is_empty() && !entries.iter().any(|e| e.label == s.name) {
            entries.push(LegendEntry { label: s.name.clone(), swatch: Swatch::Line(s.style) });
        }
    }
    if let Some(p) = chart.panels.iter().find(|p| !p.shaded.is_empty() && !p.shaded_label.is_empty()) {
        entries.push(LegendEntry { label: p.shaded_label.clone(), swatch: Swatch::Area(SHADE_GREY, SHADE_ALPHA) });
    }

    let w = pw * columns as u32;
    let band = text_height(TITLE_SIZE) + 18;
    let line_h = text_height(LEGEND_SIZE) + 10;
    let entry_w =
        entries.iter().map(|e| text_width(&e.label, LEGEND_SIZE)).max().unwrap_or(0) + LEGEND_SWATCH_W + 3 * LEGEND_PAD;
    let legend_cols = ((w as i32 - 2 * LEGEND_PAD) / entry_w.max(1)).clamp(1, entries.len().max(1) as i32) as usize;
    let legend_rows = entries.len().div_ceil(legend_cols);
    let legend_h = if entries.is_empty() { 0 } else { legend_rows as i32 * line_h + 2 * LEGEND_PAD };
    let h = band as u32 + ph * rows as u32 + legend_h as u32;
    check_size(&id, (w, h))?;

    let mut groups = String::new();
    for (k, panel) in chart.panels.iter().enumerate() {
        let mut bare = panel.clone();
        bare.size = chart.panel_size;
        bare.shaded_label = String::new();
        for s in &mut bare.series {
            s.name.clear();
        }
        let svg = simple_rotations(&render_line_chart(&bare)?);
        let inner = svg.split_once('\n').map_or("", |(_, rest)| rest);
        let inner = inner.trim_end().strip_suffix("</svg>").unwrap_or(inner);
        let (x, y) = ((k % columns) as u32 * pw, band as u32 + (k / columns) as u32 * ph);
        groups.push_str(&format!("<g transform=\"translate({x}, {y})\">\n{inner}</g>\n"));
    }

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(&id))?;
        draw_title(&root, &chart.title, &id)?;
        let top = band + ph as i32 * rows as i32 + LEGEND_PAD;
        let col_w = (w as i32 - 2 * LEGEND_PAD) / legend_cols as i32;
        let err = draw_err(&id);
        for (i, e) in entries.iter().enumerate() {
            let x0 = LEGEND_PAD + (i % legend_cols) as i32 * col_w;
            let cy = top + (i / legend_cols) as i32 * line_h + line_h / 2;
            let sx1 = x0 + LEGEND_SWATCH_W;
            draw_swatch(&root, e.swatch, (x0, sx1), cy, &id)?;
            let label = fit_text(&e.label, LEGEND_SIZE, col_w - LEGEND_SWATCH_W - 2 * LEGEND_PAD);
            root.draw_text(
                &label,
                &anchored(text_style(LEGEND_SIZE, BLACK), HPos::Left, VPos::Center),
                (sx1 + LEGEND_PAD, cy),
            )
            .map_err(&err)?;
        }
    }
    Ok(group_fills(&simple_rotations(&tidy_svg(&svg, &groups))))
}

/// Rotated text as `x="0" y="0" transform="translate(x, y) rotate(a)"`: ImageMagick's
/// renderer cuts or misplaces the `translate(x, y) rotate(a) translate(-x, -y)` form
/// (a y axis title); both forms are the same transform.
pub fn simple_rotations(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len());
    for line in svg.lines() {
        let simplified = (|| {
            let rest = line.strip_prefix("<text x=\"")?;
            let (x, rest) = rest.split_once("\" y=\"")?;
            let (y, rest) = rest.split_once('"')?;
            let (attrs, tail) = rest.split_once(&format!(" transform=\"translate({x}, {y}) rotate("))?;
            let (angle, tail) = tail.split_once(&format!(") translate(-{x}, -{y})\""))?;
            Some(format!("<text x=\"0\" y=\"0\"{attrs} transform=\"translate({x}, {y}) rotate({angle})\"{tail}"))
        })();
        out.push_str(simplified.as_deref().unwrap_or(line));
        out.push('\n');
    }
    out
}

/// The fill of a filled shape with no stroke and no other paint (a marker), and the line
/// without its paint attributes.
fn marker_paint(line: &str) -> Option<(&str, String)> {
    if !(line.starts_with("<rect ") || line.starts_with("<circle ") || line.starts_with("<polygon "))
        || !line.ends_with("/>")
    {
        return None;
    }
    let start = line.find(" fill=\"#")? + " fill=\"".len();
    let fill = &line[start..start + 7];
    let bare = line
        .replacen(&format!(" fill=\"{fill}\""), "", 1)
        .replace(" stroke=\"none\" stroke-width=\"1\"", "")
        .replace(" stroke=\"none\"", "");
    (!bare.contains("fill") && !bare.contains("stroke") && !bare.contains("opacity")).then_some((fill, bare))
}

/// Runs of markers of one fill go into one `<g fill=.. stroke="none">` (inherited by
/// every renderer): a marker-dense figure stays well under the size cap.
fn group_fills(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut open: Option<&str> = None;
    for line in svg.lines() {
        let paint = marker_paint(line);
        let fill = paint.as_ref().map(|(f, _)| *f);
        if open.is_some() && open != fill {
            out.push_str("</g>\n");
            open = None;
        }
        match paint {
            Some((fill, bare)) => {
                if open.is_none() {
                    out.push_str(&format!("<g fill=\"{fill}\" stroke=\"none\">\n"));
                    open = Some(fill);
                }
                out.push_str(&bare);
            }
            None => out.push_str(line),
        }
        out.push('\n');
    }
    if open.is_some() {
        out.push_str("</g>\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(i: usize) -> LineChart {
        let pts: Vec<(f64, Option<f64>)> =
            (0..50).map(|k| (k as f64 * 0.1, Some((k as f64 * 0.1 + i as f64).sin()))).collect();
        LineChart {
            series: vec![
                Series::new("signal", pts.clone(), SeriesStyle::palette(0)),
                Series::new("markers", pts, SeriesStyle::palette(1).markers_only(Marker::Circle)),
            ],
            shaded: vec![(1.0, 2.0)],
            ..LineChart::new(format!("panel {i}"), "time [s]", "y [m]")
        }
    }

    #[test]
    fn panels_share_one_legend_and_stay_on_the_canvas() {
        let chart = PanelChart {
            title: "four panels".into(),
            panels: (0..4).map(panel).collect(),
            columns: 2,
            panel_size: (500, 320),
        };
        let svg = render_panel_chart(&chart).unwrap();
        assert_clean(&svg);
        check_svg(&svg).unwrap();
        assert!(svg.starts_with("<svg width=\"1000\""), "{}", &svg[..60]);
        for i in 0..4 {
            assert_eq!(svg.matches(&format!(">\npanel {i}\n<")).count(), 1);
        }
        // One legend entry per distinct name, plus the shading.
        for label in ["signal", "markers", "image lost"] {
            assert_eq!(svg.matches(&format!(">\n{label}\n<")).count(), 1, "{label}");
        }
        assert_eq!(svg.matches("<g transform=\"translate(").count(), 4);
        // Markers are grouped by fill and carry no paint of their own.
        assert!(svg.contains("<g fill=\"#"), "grouped markers");
        assert!(!svg.lines().any(|l| l.starts_with("<circle") && l.contains("fill=")));
        assert_eq!(svg, render_panel_chart(&chart).unwrap());
        // Each panel's rotated y title, in the form every renderer places alike.
        assert_eq!(svg.matches("<text x=\"0\" y=\"0\"").count(), 4);
        assert!(!svg.contains(") translate(-"));
    }

    #[test]
    fn no_panels_is_an_error() {
        let chart = PanelChart { title: "none".into(), panels: vec![], columns: 2, panel_size: (500, 320) };
        assert!(render_panel_chart(&chart).is_err());
    }
}
