//! Small multiples: line charts laid out in a grid under one title, with one legend for all
//! panels below them.

use super::line::{line_legend, render_line};
use super::*;

/// Line charts in a grid of `columns`, row-major, each drawn at `panel_size` without its own
/// legend; the legend below the grid holds every distinct entry of the panels (the first
/// panel's style wins for a label shared by several), shaded intervals last, then `notes`
/// as lines of text across the width.
///
/// Give every panel the same axis ranges where the panels are to be compared.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelFigure {
    /// Title printed above the grid.
    pub title: String,
    /// The panels (their titles are the panel headings).
    pub panels: Vec<LineChart>,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel in px.
    pub panel_size: (u32, u32),
    /// Lines of text under the legend (what was merged or clipped).
    pub notes: Vec<String>,
}

/// Renders a [`PanelFigure`]: each panel is a complete line chart placed with a translation.
///
/// Errors: no panel, a panel size outside the line chart's range, a canvas over 4000 px, or
/// any panel's own error.
pub fn render_panel_figure(fig: &PanelFigure) -> Result<String, FigureError> {
    let id = chart_id("panel figure", &fig.title);
    if fig.panels.is_empty() || fig.columns == 0 {
        return Err(FigureError::InvalidData { chart: id, reason: "no panels".into() });
    }
    let mut entries: Vec<LegendEntry> = Vec::new();
    for p in &fig.panels {
        for e in line_legend(p) {
            if !entries.iter().any(|x| x.label == e.label) {
                entries.push(e);
            }
        }
    }
    // Shaded intervals and bands after the lines.
    entries.sort_by_key(|e| matches!(e.swatch, Swatch::Area(..)));
    let panels: Vec<String> = fig
        .panels
        .iter()
        .map(|p| render_line(&LineChart { size: fig.panel_size, ..p.clone() }, false))
        .collect::<Result<_, _>>()?;
    compose(&id, &fig.title, &panels, fig.columns, fig.panel_size, &entries, &fig.notes)
}

/// Heatmaps in a grid of `columns`, row-major, each drawn at its own size (give them all
/// the same), under one title; each keeps its own colour bar.
///
/// Errors: no map, `columns` 0, a canvas over 4000 px, or any map's own error.
pub fn render_heatmap_panels(title: &str, maps: &[Heatmap], columns: usize) -> Result<String, FigureError> {
    let id = chart_id("heatmap panels", title);
    let Some(first) = maps.first().filter(|_| columns > 0) else {
        return Err(FigureError::InvalidData { chart: id, reason: "no panels".into() });
    };
    let panels: Vec<String> = maps.iter().map(render_heatmap).collect::<Result<_, _>>()?;
    compose(&id, title, &panels, columns, first.size, &[], &[])
}

/// Lays rendered panels (`panel_size` wide, each row as tall as its tallest) out in
/// `columns` under `title`, with `entries` as one legend below them and `notes` under it.
fn compose(
    id: &str,
    title: &str,
    panels: &[String],
    columns: usize,
    panel_size: (u32, u32),
    entries: &[LegendEntry],
    notes: &[String],
) -> Result<String, FigureError> {
    let columns = columns.min(panels.len());
    let width = panel_size.0 * columns as u32;
    let legend = LegendGrid::new(entries, width as i32 - 2 * CHART_MARGIN);
    let note_w = width as i32 - 2 * CHART_MARGIN - LEGEND_PAD;
    let notes: Vec<String> = notes.iter().flat_map(|n| wrap_text(n, LEGEND_SIZE, note_w, 3)).collect();
    let notes_h = notes.len() as i32 * text_height(LEGEND_SIZE);
    let height_of = |svg: &str| -> u32 {
        svg.lines()
            .next()
            .and_then(|l| l.split(" height=\"").nth(1))
            .and_then(|r| r.split('"').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(panel_size.1)
    };
    let row_h: Vec<u32> =
        panels.chunks(columns).map(|row| row.iter().map(|s| height_of(s)).max().unwrap_or(0)).collect();
    let title_h = {
        let lines = title_lines(title, width).len().max(1) as i32;
        (lines * text_height(TITLE_SIZE) + 14) as u32
    };
    let height = title_h + row_h.iter().sum::<u32>() + (legend.height() + notes_h) as u32 + CHART_MARGIN as u32;
    check_size(id, (width, height))?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(id))?;
        draw_title(&root, title, id)?;
        let legend_y = (height - CHART_MARGIN as u32) as i32 - legend.height() - notes_h;
        draw_legend_grid(&root, entries, &legend, (CHART_MARGIN, legend_y), id)?;
        let line_h = text_height(LEGEND_SIZE);
        for (k, n) in notes.iter().enumerate() {
            root.draw_text(
                n,
                &anchored(text_style(LEGEND_SIZE, BLACK), HPos::Left, VPos::Center),
                (CHART_MARGIN + LEGEND_PAD, legend_y + legend.height() + k as i32 * line_h + line_h / 2),
            )
            .map_err(draw_err(id))?;
        }
        root.present().map_err(draw_err(id))?;
    }
    let mut overlay = String::new();
    let mut y = title_h;
    for (r, row) in panels.chunks(columns).enumerate() {
        for (c, panel) in row.iter().enumerate() {
            let x = c as u32 * panel_size.0;
            overlay.push_str(&format!("<g transform=\"translate({x}, {y})\">\n"));
            // The panel without its own <svg> element.
            for line in panel.lines().skip(1).filter(|l| *l != "</svg>") {
                overlay.push_str(line);
                overlay.push('\n');
            }
            overlay.push_str("</g>\n");
        }
        y += row_h[r];
    }
    Ok(group_fills(&tidy_svg(&svg, &overlay)))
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

    fn panel(title: &str, k: usize) -> LineChart {
        let pts: Vec<(f64, Option<f64>)> =
            (0..50).map(|i| (i as f64 * 0.4, Some(10f64.powf(-(i as f64) / 10.0)))).collect();
        LineChart {
            series: vec![
                Series::new("paper-eq24", pts.clone(), SeriesStyle::palette(0)),
                Series::new(format!("estimator {k}"), pts, SeriesStyle::palette(k).dashed()),
            ],
            shaded: vec![(5.0, 6.5)],
            y_log: true,
            ..LineChart::new(title, "time [s]", "RMSE [m]")
        }
    }

    #[test]
    fn heatmap_panels_stack_under_one_title() {
        let map = |k: usize| Heatmap {
            x_ticks: vec!["1".into(), "2".into()],
            y_ticks: vec!["a".into(), "b".into()],
            values: vec![vec![Some(k as f64), Some(2.0)], vec![None, Some(4.0)]],
            size: (640, 330),
            ..Heatmap::new(format!("map {k}"), "x [s]", "y [s]", "value [px]")
        };
        let svg = render_heatmap_panels("two maps", &[map(1), map(3)], 1).unwrap();
        check_svg(&svg).unwrap();
        assert_eq!(svg.matches("<svg").count(), 1);
        assert_eq!(svg.matches("<g transform=\"translate(").count(), 2);
        assert!(svg.starts_with("<svg width=\"640\""), "{}", &svg[..60]);
        for k in [1, 3] {
            assert_eq!(svg.matches(&format!(">\nmap {k}\n<")).count(), 1, "map {k} heading");
        }
        assert!(render_heatmap_panels("none", &[], 1).is_err());
    }

    #[test]
    fn panels_share_one_legend_and_pass_the_checks() {
        let fig = PanelFigure {
            title: "RMSE over runs".into(),
            panels: (1..=4).map(|k| panel(&format!("panel {k}"), k)).collect(),
            columns: 2,
            panel_size: (320, 280),
            notes: vec!["values under 1e-6 m drawn at it".into()],
        };
        let svg = render_panel_figure(&fig).unwrap();
        check_svg(&svg).unwrap();
        assert_eq!(svg.matches("<g transform=\"translate(").count(), 4);
        for k in 1..=4 {
            assert_eq!(svg.matches(&format!(">\npanel {k}\n<")).count(), 1, "panel {k} heading");
        }
        // One legend entry per distinct label, shared by the panels.
        assert_eq!(svg.matches(">\npaper-eq24\n<").count(), 1);
        assert_eq!(svg.matches(">\nimage lost\n<").count(), 1);
        assert!(svg.contains("values under 1e-6 m drawn at it"));
        assert!(svg.starts_with("<svg width=\"640\""), "{}", &svg[..60]);
        // Runs of markers of one fill share a <g> and carry no paint of their own.
        let markers = PanelFigure {
            panels: (1..=2)
                .map(|k| {
                    let mut p = panel(&format!("markers {k}"), k);
                    p.series[1].style = SeriesStyle::palette(k).markers_only(Marker::Circle);
                    p
                })
                .collect(),
            ..fig.clone()
        };
        let grouped = render_panel_figure(&markers).unwrap();
        check_svg(&grouped).unwrap();
        assert!(grouped.contains("<g fill=\"#"), "grouped markers");
        assert!(!grouped.lines().any(|l| l.starts_with("<circle") && l.contains("fill=")));
        assert!(render_panel_figure(&PanelFigure { panels: vec![], ..fig }).is_err());
    }
}
