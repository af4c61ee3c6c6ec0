//! Horizontal box plots: the distribution of one value (for example the per-run RMSE) for
//! each of several named groups, on a shared, optionally logarithmic, axis.

use super::*;

/// One box: a name on the category axis and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxGroup {
    /// Category label.
    pub name: String,
    /// The values; non-finite ones are ignored, and on a log axis values `<= 0` too.
    pub values: Vec<f64>,
    /// Box colour.
    pub color: SeriesColor,
    /// An extra value marked with a cross (for example the pooled RMSE a table reports).
    pub mark: Option<f64>,
}

/// Box plots, one row per group from the top: box from the first to the third quartile,
/// median bar, whiskers to the furthest value within 1.5 interquartile ranges (Tukey),
/// values beyond as dots.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxPlot {
    /// Title printed above the plot.
    pub title: String,
    /// Title of the value axis, with unit.
    pub value_label: String,
    /// The groups, drawn top to bottom.
    pub groups: Vec<BoxGroup>,
    /// Logarithmic value axis.
    pub log: bool,
    /// Legend label of the group marks.
    pub mark_label: String,
    /// Picture width and height of the plot part in px (the legend adds its height).
    pub size: (u32, u32),
}

impl BoxPlot {
    /// An empty box plot with a title and a value-axis title.
    pub fn new(title: impl Into<String>, value_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            value_label: value_label.into(),
            groups: Vec::new(),
            log: false,
            mark_label: String::new(),
            size: DEFAULT_SIZE,
        }
    }
}

/// Quartiles and Tukey whiskers of sorted values: `[low whisker, q1, median, q3, high whisker]`.
fn box_stats(sorted: &[f64]) -> Option<[f64; 5]> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    // Linear interpolation between order statistics (type 7, the common default).
    let q = |p: f64| {
        let h = (n - 1) as f64 * p;
        let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
        sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
    };
    let (q1, med, q3) = (q(0.25), q(0.5), q(0.75));
    let reach = 1.5 * (q3 - q1);
    let lo = sorted.iter().copied().find(|v| *v >= q1 - reach).unwrap_or(q1);
    let hi = sorted.iter().rev().copied().find(|v| *v <= q3 + reach).unwrap_or(q3);
    Some([lo, q1, med, q3, hi])
}

/// Renders a [`BoxPlot`] to an SVG document.
///
/// Errors: a size outside 320x240..4000x4000 or values beyond 1e150. Groups without a
/// drawable value keep their row, empty.
pub fn render_box_plot(plot: &BoxPlot) -> Result<String, FigureError> {
    let id = chart_id("box plot", &plot.title);
    check_size(&id, plot.size)?;
    let axis = |v: f64| -> Option<f64> {
        if !v.is_finite() {
            None
        } else if plot.log {
            (v > 0.0).then(|| v.log10())
        } else {
            Some(v)
        }
    };
    let groups: Vec<Vec<f64>> = plot
        .groups
        .iter()
        .map(|g| {
            let mut v: Vec<f64> = g.values.iter().filter_map(|&v| axis(v)).collect();
            v.sort_by(f64::total_cmp);
            v
        })
        .collect();
    let marks: Vec<Option<f64>> = plot.groups.iter().map(|g| g.mark.and_then(axis)).collect();
    let has_data = groups.iter().any(|g| !g.is_empty());
    let x_span = auto_span(
        finite_bounds(groups.iter().flatten().copied().chain(marks.iter().flatten().copied())),
        0.04,
        &id,
        "x",
    )?;
    let n = plot.groups.len().max(1);
    let y_span = Span { lo: -0.6, hi: n as f64 - 0.4 };
    // Row i is drawn at y = n - 1 - i, so the first group is on top.
    let y_ticks = Ticks {
        values: (0..plot.groups.len()).map(|i| (n - 1 - i) as f64).collect(),
        labels: plot.groups.iter().map(|g| g.name.clone()).collect(),
    };

    let mut entries = vec![
        LegendEntry { label: "interquartile range, median".into(), swatch: Swatch::Area(NOTE_GREY, 0.5) },
        LegendEntry {
            label: "whiskers: furthest runs within 1.5 IQR; dots: runs beyond".into(),
            swatch: Swatch::Dot(RGBColor(60, 60, 60)),
        },
    ];
    if marks.iter().any(Option::is_some) && !plot.mark_label.is_empty() {
        entries.push(LegendEntry { label: plot.mark_label.clone(), swatch: Swatch::CrossMark(BLACK) });
    }
    let (legend, (w, h)) = legend_below(&entries, plot.size, &plot.title);
    let mut svg = String::new();
    let mut overlay = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let err = draw_err(&id);
        root.fill(&WHITE).map_err(&err)?;
        let band = draw_title(&root, &plot.title, &id)?;
        let y_label_w = y_ticks.max_label_width(TICK_SIZE).min(w as i32 / 3);
        let layout = Layout2d::new((w, h), band, y_label_w, legend.height());
        let x_ticks = x_axis_ticks(x_span, layout.plot_w(), plot.log);
        let mut ctx = build_chart2d(
            &root,
            &layout,
            Axis2d { span: x_span, ticks: &x_ticks, title: &plot.value_label },
            Axis2d { span: y_span, ticks: &y_ticks, title: "" },
            &id,
        )?;
        let to_px = pixel_map(&ctx);
        for (i, (g, v)) in plot.groups.iter().zip(&groups).enumerate() {
            let y = (n - 1 - i) as f64;
            let color = resolve_color(g.color);
            if let Some([lo, q1, med, q3, hi]) = box_stats(v) {
                let hex = |c: RGBColor| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
                let (x_lo, yc) = to_px((lo, y));
                let (x_q1, y_top) = to_px((q1, y + 0.3));
                let (x_q3, y_bot) = to_px((q3, y - 0.3));
                let (x_hi, _) = to_px((hi, y));
                let (x_med, _) = to_px((med, y));
                let (cap_t, cap_b) = (to_px((lo, y + 0.15)).1, to_px((lo, y - 0.15)).1);
                overlay.push_str(&format!(
                    "<path d=\"M{x_lo:.1},{yc:.1} H{x_q1:.1} M{x_q3:.1},{yc:.1} H{x_hi:.1} M{x_lo:.1},{cap_t:.1} V{cap_b:.1} \
                     M{x_hi:.1},{cap_t:.1} V{cap_b:.1}\" fill=\"none\" stroke=\"#3C3C3C\" stroke-width=\"1.5\"/>\n"
                ));
                overlay.push_str(&format!(
                    "<rect x=\"{x_q1:.1}\" y=\"{y_top:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{}\" stroke=\"{}\" \
                     stroke-width=\"1.5\"/>\n",
                    (x_q3 - x_q1).max(1.0),
                    y_bot - y_top,
                    hex(on_white(color, 0.45)),
                    hex(color)
                ));
                overlay.push_str(&format!(
                    "<path d=\"M{x_med:.1},{y_top:.1} V{y_bot:.1}\" fill=\"none\" stroke=\"#000000\" stroke-width=\"3\"/>\n"
                ));
                let beyond = v.iter().filter(|x| **x < lo || **x > hi);
                ctx.draw_series(beyond.map(|&x| Circle::new((x, y), 3, RGBColor(60, 60, 60).filled())))
                    .map_err(&err)?;
            }
            if let Some(m) = marks[i] {
                ctx.draw_series(std::iter::once(Cross::new((m, y), 6, BLACK.stroke_width(2)))).map_err(&err)?;
            }
        }
        draw_minor_log_ticks(&ctx, plot.log.then_some((x_span, &x_ticks)), None, &mut overlay);
        drop(ctx);
        finish_chart2d(&root, &layout, has_data, (&entries, &legend), &id)?;
    }
    Ok(tidy_svg(&svg, &overlay))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_and_whiskers_are_tukeys() {
        let v: Vec<f64> = (1..=9).map(f64::from).chain([100.0]).collect();
        let [lo, q1, med, q3, hi] = box_stats(&v).unwrap();
        assert_eq!((q1, med, q3), (3.25, 5.5, 7.75));
        // 100 is beyond q3 + 1.5 IQR = 14.5: the whisker stops at 9.
        assert_eq!((lo, hi), (1.0, 9.0));
        assert_eq!(box_stats(&[2.0]).unwrap(), [2.0; 5]);
        assert!(box_stats(&[]).is_none());
    }

    #[test]
    fn renders_one_row_per_group_on_a_log_axis() {
        let groups = (0..4)
            .map(|k| BoxGroup {
                name: format!("estimator-{k}"),
                values: (1..=100).map(|i| 10f64.powi(k) * (1.0 + i as f64 / 50.0)).chain([0.0, f64::NAN]).collect(),
                color: SeriesColor::Palette(k as usize),
                mark: Some(10f64.powi(k) * 2.0),
            })
            .collect();
        let plot =
            BoxPlot { groups, log: true, mark_label: "pooled RMSE".into(), ..BoxPlot::new("per-run RMSE", "RMSE [m]") };
        let svg = render_box_plot(&plot).unwrap();
        check_svg(&svg).unwrap();
        // Four boxes.
        assert_eq!(svg.matches("stroke-width=\"1.5\"/>").count(), 4 * 2, "{svg}");
        for k in 0..4 {
            assert!(svg.contains(&format!(">\nestimator-{k}\n<")), "row {k}");
        }
        assert!(svg.contains("pooled RMSE"));
        assert!(svg.contains(">\n10³\n<") || svg.contains(">\n1000\n<"), "log ticks");
    }
}
