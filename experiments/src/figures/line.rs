//! Line charts of sampled signals (depth, errors, variances) over time, with optional grey
//! bands for image-loss windows.

use super::*;

/// One named curve. A `None` or non-finite value is a gap: the line stops there and resumes
/// at the next finite sample. Points with a non-finite x are gaps as well.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label; an empty name keeps the series out of the legend.
    pub name: String,
    /// Samples `(x, y)` in drawing order (not required to be sorted).
    pub points: Vec<(f64, Option<f64>)>,
    /// Colour, pattern, width and markers.
    pub style: SeriesStyle,
}

impl Series {
    /// A series from its parts.
    pub fn new(name: impl Into<String>, points: Vec<(f64, Option<f64>)>, style: SeriesStyle) -> Self {
        Self { name: name.into(), points, style }
    }

    /// A series without gaps from parallel slices (extra elements of the longer one are
    /// ignored); non-finite values still become gaps.
    pub fn from_xy(name: impl Into<String>, x: &[f64], y: &[f64], style: SeriesStyle) -> Self {
        Self::new(name, x.iter().zip(y).map(|(a, b)| (*a, Some(*b))).collect(), style)
    }
}

/// A 2D line chart: several series over a shared x axis (e.g. time in s).
///
/// The picture has the title on top, the plot, and the legend below the x axis, so the
/// legend never covers data; the legend adds its height to `size`.
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    /// Title printed above the plot.
    pub title: String,
    /// X axis title including the unit, e.g. `"time [s]"`.
    pub x_label: String,
    /// Y axis title including the unit, e.g. `"depth z [m]"`.
    pub y_label: String,
    /// The curves, drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// X intervals `(start, end)` shaded in light grey, e.g. image-loss windows. Reversed
    /// intervals are accepted; non-finite ones are ignored.
    pub shaded: Vec<(f64, f64)>,
    /// Legend label of the shaded intervals (default "image lost"; empty: no entry).
    pub shaded_label: String,
    /// Logarithmic y axis. Values `<= 0` cannot be shown on it and become gaps.
    pub y_log: bool,
    /// Logarithmic x axis (positive x only).
    pub x_log: bool,
    /// Fixed x range; default: the x extent of the finite data (tight).
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; default: the extent of the finite data plus a 5 % margin. Data outside
    /// a fixed range is clipped at the plot border.
    pub y_range: Option<(f64, f64)>,
    /// Picture size in px (width, height), without the legend below the plot.
    pub size: (u32, u32),
    /// Filled y bands (e.g. interquartile ranges), drawn under the series.
    pub bands: Vec<Band>,
}

/// A filled band between a lower and an upper curve over the same x values, with a legend
/// entry. Samples where either bound is missing split the band.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Legend label; empty for none.
    pub name: String,
    /// `(x, lower, upper)`.
    pub points: Vec<(f64, Option<f64>, Option<f64>)>,
    /// Fill colour (drawn at 25 % opacity).
    pub color: SeriesColor,
}

impl Default for LineChart {
    fn default() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            shaded: Vec::new(),
            shaded_label: "image lost".to_string(),
            y_log: false,
            x_log: false,
            x_range: None,
            y_range: None,
            size: DEFAULT_SIZE,
            bands: Vec::new(),
        }
    }
}

impl LineChart {
    /// An empty chart with title and axis titles; other fields at their defaults.
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self { title: title.into(), x_label: x_label.into(), y_label: y_label.into(), ..Self::default() }
    }
}

/// Renders a [`LineChart`] to an SVG document.
///
/// Errors: picture size outside 320x240..4000x4000, an unusable explicit range (non-finite,
/// empty, non-positive on a log axis), or data whose magnitude exceeds 1e150. A chart whose
/// series hold no finite sample is drawn with empty axes and the note "no data".
pub fn render_line_chart(chart: &LineChart) -> Result<String, FigureError> {
    render_line(chart, true)
}

/// The legend entries of a line chart: named series, the shaded intervals, named bands.
pub(super) fn line_legend(chart: &LineChart) -> Vec<LegendEntry> {
    let mut entries: Vec<LegendEntry> = chart
        .series
        .iter()
        .filter(|s| !s.name.is_empty())
        .map(|s| LegendEntry { label: s.name.clone(), swatch: Swatch::Line(s.style) })
        .collect();
    if !chart.shaded_label.is_empty() && chart.shaded.iter().any(|(a, b)| a.is_finite() && b.is_finite()) {
        entries.push(LegendEntry { label: chart.shaded_label.clone(), swatch: Swatch::Area(SHADE_GREY, SHADE_ALPHA) });
    }
    for b in chart.bands.iter().filter(|b| !b.name.is_empty()) {
        entries.push(LegendEntry { label: b.name.clone(), swatch: Swatch::Area(resolve_color(b.color), BAND_ALPHA) });
    }
    entries
}

/// [`render_line_chart`], with or without its legend (a panel of a figure whose legend is
/// shared has none).
pub(super) fn render_line(chart: &LineChart, with_legend: bool) -> Result<String, FigureError> {
    let id = chart_id("line chart", &chart.title);
    check_size(&id, chart.size)?;

    // Data in plot coordinates: y is log10(y) on a log axis, so the axis itself is linear.
    let series_pts: Vec<Vec<Option<(f64, f64)>>> = chart
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .map(|&(x, y)| {
                    let y = y.filter(|v| v.is_finite())?;
                    let y = if chart.y_log {
                        if y > 0.0 {
                            y.log10()
                        } else {
                            return None;
                        }
                    } else {
                        y
                    };
                    let x = if chart.x_log {
                        if x > 0.0 {
                            x.log10()
                        } else {
                            return None;
                        }
                    } else {
                        x
                    };
                    x.is_finite().then_some((x, y))
                })
                .collect()
        })
        .collect();
    let finite = || series_pts.iter().flatten().flatten();
    let has_data = finite().next().is_some();

    let shaded: Vec<(f64, f64)> = chart
        .shaded
        .iter()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|&(a, b)| (a.min(b), a.max(b)))
        .filter(|(a, _)| !chart.x_log || *a > 0.0)
        .map(|(a, b)| if chart.x_log { (a.log10(), b.log10()) } else { (a, b) })
        .collect();

    let x_span = match chart.x_range {
        Some(r) => {
            let s = explicit_span(r, &id, "x", chart.x_log)?;
            if chart.x_log {
                Span { lo: s.lo.log10(), hi: s.hi.log10() }
            } else {
                s
            }
        }
        None => {
            let b = finite_bounds(finite().map(|p| p.0))
                .or_else(|| finite_bounds(shaded.iter().flat_map(|&(a, b)| [a, b])));
            auto_span(b, 0.0, &id, "x")?
        }
    };
    let y_span = match chart.y_range {
        Some(r) => {
            let s = explicit_span(r, &id, "y", chart.y_log)?;
            if chart.y_log {
                Span { lo: s.lo.log10(), hi: s.hi.log10() }
            } else {
                s
            }
        }
        None => auto_span(finite_bounds(finite().map(|p| p.1)), 0.05, &id, "y")?,
    };

    let shaded: Vec<(f64, f64)> =
        shaded.into_iter().map(|(a, b)| (a.max(x_span.lo), b.min(x_span.hi))).filter(|(a, b)| a < b).collect();

    let entries = if with_legend {
        let mut e = line_legend(chart);
        if shaded.is_empty() {
            // Shaded intervals all outside the x range.
            e.retain(|x| !matches!(x.swatch, Swatch::Area(c, _) if c == SHADE_GREY));
        }
        e
    } else {
        Vec::new()
    };
    let (legend, (w, h)) = legend_below(&entries, chart.size, &chart.title);

    let mut svg = String::new();
    let mut overlay = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(&id))?;
        let band = draw_title(&root, &chart.title, &id)?;
        // The y tick count depends only on the plot height, which is known before the width.
        let est_plot_h = h as i32 - band - 2 * CHART_MARGIN - X_AREA - legend.height();
        let y_ticks = if chart.y_log {
            log_ticks(y_span, tick_target(est_plot_h, 55))
        } else {
            linear_ticks(y_span, tick_target(est_plot_h, 55))
        };
        let y_label_w = y_ticks.max_label_width(TICK_SIZE).min(w as i32 / 4);
        let layout = Layout2d::new((w, h), band, y_label_w, legend.height());
        let x_ticks = x_axis_ticks(x_span, layout.plot_w(), chart.x_log);

        let mut ctx = build_chart2d(
            &root,
            &layout,
            Axis2d { span: x_span, ticks: &x_ticks, title: &chart.x_label },
            Axis2d { span: y_span, ticks: &y_ticks, title: &chart.y_label },
            &id,
        )?;
        let err = draw_err(&id);
        ctx.draw_series(shaded.iter().map(|&(a, b)| {
            Rectangle::new([(a, y_span.lo), (b, y_span.hi)], on_white(SHADE_GREY, SHADE_ALPHA).filled())
        }))
        .map_err(&err)?;

        let to_y = |v: f64| -> Option<f64> {
            let v = if chart.y_log { (v > 0.0).then(|| v.log10())? } else { v };
            v.is_finite().then(|| v.clamp(y_span.lo, y_span.hi))
        };
        for band in &chart.bands {
            let color = on_white(resolve_color(band.color), BAND_ALPHA).filled();
            let mut run: Vec<(f64, f64, f64)> = Vec::new();
            let close = |run: &mut Vec<(f64, f64, f64)>, ctx: &mut ChartContext<'_, SVGBackend<'_>, Coord2d>| {
                if run.len() >= 2 {
                    let poly: Vec<(f64, f64)> =
                        run.iter().map(|p| (p.0, p.1)).chain(run.iter().rev().map(|p| (p.0, p.2))).collect();
                    ctx.draw_series(std::iter::once(Polygon::new(poly, color))).map_err(&err)?;
                }
                run.clear();
                Ok::<(), FigureError>(())
            };
            for &(x, lo, hi) in &band.points {
                let x = if chart.x_log { (x > 0.0).then(|| x.log10()) } else { Some(x) };
                match (x.filter(|x| x_span.contains(*x)), lo.and_then(to_y), hi.and_then(to_y)) {
                    (Some(x), Some(a), Some(b)) => run.push((x, a, b)),
                    _ => close(&mut run, &mut ctx)?,
                }
            }
            close(&mut run, &mut ctx)?;
        }
        let clip = ClipRect { x: x_span, y: y_span };
        for (s, pts) in chart.series.iter().zip(&series_pts) {
            for run in split_runs(pts.iter().copied()) {
                draw_data_polyline(&mut ctx, &run, &s.style, &clip, &mut overlay, &id)?;
            }
        }
        draw_minor_log_ticks(
            &ctx,
            chart.x_log.then_some((x_span, &x_ticks)),
            chart.y_log.then_some((y_span, &y_ticks)),
            &mut overlay,
        );
        drop(ctx);
        finish_chart2d(&root, &layout, has_data, (&entries, &legend), &id)?;
    }
    Ok(tidy_svg(&svg, &overlay))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_chart() -> LineChart {
        let t: Vec<f64> = (0..=100).map(|i| i as f64 * 0.05).collect();
        let real: Vec<(f64, Option<f64>)> = t.iter().map(|&t| (t, Some(1.0 + 0.5 * (-t).exp()))).collect();
        let est: Vec<(f64, Option<f64>)> = t
            .iter()
            .map(|&t| {
                let v = if (1.0..1.5).contains(&t) { None } else { Some(1.2 + 0.3 * (-t).exp()) };
                (t, v)
            })
            .collect();
        LineChart {
            series: vec![
                Series::new("real depth", real, SeriesStyle::palette(0)),
                Series::new("estimated depth", est, SeriesStyle::palette(1).dashed()),
            ],
            shaded: vec![(1.0, 1.5), (3.0, 4.0)],
            ..LineChart::new("Depth of feature 1", "time [s]", "depth z [m]")
        }
    }

    #[test]
    fn renders_title_legend_and_shading() {
        let svg = render_line_chart(&depth_chart()).unwrap();
        assert_clean(&svg);
        for s in ["Depth of feature 1", "time [s]", "depth z [m]", "real depth", "estimated depth", "image lost"] {
            assert!(svg.contains(s), "missing {s}");
        }
        // Two shaded bands plus the legend swatch, in the grey pre-blended on white.
        let c = on_white(SHADE_GREY, SHADE_ALPHA);
        let shade = format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
        assert_eq!(svg.matches(&shade).count(), 3, "{svg}");
    }

    #[test]
    fn deterministic() {
        let c = depth_chart();
        assert_eq!(render_line_chart(&c).unwrap(), render_line_chart(&c).unwrap());
    }

    #[test]
    fn gaps_split_polylines() {
        let color = resolve_color(SeriesColor::Palette(0));
        let stroke = format!("stroke=\"#{:02X}{:02X}{:02X}\"", color.0, color.1, color.2);
        let pts = |gap: bool| -> Vec<(f64, Option<f64>)> {
            (0..20).map(|i| (i as f64, if gap && i == 10 { None } else { Some(i as f64) })).collect()
        };
        let mk = |gap| LineChart {
            series: vec![Series::new("s", pts(gap), SeriesStyle::palette(0))],
            ..LineChart::new("gaps", "x [s]", "y [m]")
        };
        let a = render_line_chart(&mk(false)).unwrap();
        let b = render_line_chart(&mk(true)).unwrap();
        let count = |s: &str| {
            s.lines().filter(|l| (l.contains("<polyline") || l.contains("<path")) && l.contains(&stroke)).count()
        };
        // One data polyline plus the legend sample, then one more for the gap.
        assert_eq!(count(&a), 2);
        assert_eq!(count(&b), 3);
    }

    #[test]
    fn log_axis_and_fixed_range() {
        let s = Series::new(
            "variance",
            (0..50)
                .map(|i| (i as f64, Some(10f64.powf(-(i as f64) / 10.0))))
                .chain([(50.0, Some(0.0)), (51.0, Some(-1.0))])
                .collect(),
            SeriesStyle::palette(2).with_marker(Marker::Circle, 5),
        );
        let c = LineChart { series: vec![s], y_log: true, ..LineChart::new("Variance", "time [s]", "variance [m²]") };
        let svg = render_line_chart(&c).unwrap();
        assert_clean(&svg);
        assert!(svg.contains(">\n10⁻³\n<"), "log labels");
        let fixed = LineChart { y_range: Some((1e-3, 1.0)), ..c.clone() };
        assert_clean(&render_line_chart(&fixed).unwrap());
        let bad = LineChart { y_range: Some((0.0, 1.0)), ..c };
        assert!(matches!(render_line_chart(&bad), Err(FigureError::InvalidRange { .. })));
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let base = LineChart::new("degenerate", "x [s]", "y [m]");
        let cases: Vec<LineChart> = vec![
            base.clone(),
            LineChart { series: vec![Series::new("empty", vec![], SeriesStyle::default())], ..base.clone() },
            LineChart {
                series: vec![Series::new(
                    "none",
                    vec![(0.0, None), (1.0, Some(f64::NAN)), (f64::INFINITY, Some(1.0))],
                    SeriesStyle::default(),
                )],
                shaded: vec![(f64::NAN, 1.0), (2.0, 1.0)],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "one",
                    vec![(3.0, Some(7.0))],
                    SeriesStyle::default().with_marker(Marker::Square, 1),
                )],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "same x",
                    vec![(1.0, Some(1.0)), (1.0, Some(2.0)), (1.0, Some(3.0))],
                    SeriesStyle::default(),
                )],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "flat",
                    vec![(0.0, Some(2.0)), (1.0, Some(2.0))],
                    SeriesStyle::default().dotted(),
                )],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "huge",
                    vec![(0.0, Some(1e140)), (1.0, Some(-1e140)), (2.0, Some(1e-300))],
                    SeriesStyle::default(),
                )],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "tiny",
                    vec![(0.0, Some(1e-300)), (1e-300, Some(2e-300))],
                    SeriesStyle::default(),
                )],
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "spike",
                    vec![(0.0, Some(0.0)), (1.0, Some(1e9)), (2.0, Some(0.0))],
                    SeriesStyle::default().dashed(),
                )],
                y_range: Some((-1.0, 1.0)),
                x_range: Some((0.5, 1.5)),
                ..base.clone()
            },
            LineChart {
                series: vec![Series::new(
                    "all nonpositive on log",
                    vec![(0.0, Some(0.0)), (1.0, Some(-3.0))],
                    SeriesStyle::default(),
                )],
                y_log: true,
                ..base.clone()
            },
            LineChart {
                series: (0..40)
                    .map(|i| {
                        Series::new(
                            format!("series number {i} with a rather long legend label"),
                            vec![(0.0, Some(i as f64)), (1.0, Some(i as f64 + 1.0))],
                            SeriesStyle::palette(i),
                        )
                    })
                    .collect(),
                ..base.clone()
            },
        ];
        for c in &cases {
            match render_line_chart(c) {
                Ok(svg) => assert_clean(&svg),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        let no_data = render_line_chart(&cases[2]).unwrap();
        assert!(no_data.contains("no data"));
        // Magnitudes beyond the drawable limit are an error, not a panic.
        let too_big = LineChart {
            series: vec![Series::new(
                "max",
                vec![(0.0, Some(f64::MAX)), (1.0, Some(-f64::MAX))],
                SeriesStyle::default(),
            )],
            ..base.clone()
        };
        assert!(matches!(render_line_chart(&too_big), Err(FigureError::InvalidRange { .. })));
        let bad_size = LineChart { size: (10, 10), ..base };
        assert!(matches!(render_line_chart(&bad_size), Err(FigureError::InvalidSize { .. })));
    }
}
