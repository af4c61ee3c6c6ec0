//! Feature trajectories in the image plane (pixel coordinates, Y pointing down).

use super::*;

/// A group of feature trajectories drawn in one style with one legend entry, e.g. all
/// "real" trajectories (solid) or all "reconstructed" ones (dashed).
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySet {
    /// Legend label; an empty name keeps the set out of the legend.
    pub name: String,
    /// One polyline per feature, in pixel coordinates `(X, Y)`; `None` or a non-finite
    /// coordinate is a gap (e.g. while the image is lost).
    pub trajectories: Vec<Vec<Option<(f64, f64)>>>,
    /// Line style shared by all trajectories of the set.
    pub style: SeriesStyle,
}

impl TrajectorySet {
    /// A set from its parts.
    pub fn new(name: impl Into<String>, trajectories: Vec<Vec<Option<(f64, f64)>>>, style: SeriesStyle) -> Self {
        Self { name: name.into(), trajectories, style }
    }
}

/// Image-plane chart of feature trajectories (the paper's Fig. 4(a), 5(b) and 5(d)).
///
/// Coordinates are pixels with X to the right and Y **downwards**, as in an image: the
/// y axis is drawn inverted (smallest Y at the top, values grow down the axis), so the
/// picture looks like the camera image. Initial features are red crosses, desired features
/// green crosses. With `equal_aspect` one pixel in X and one in Y have the same length on
/// screen (the view is widened along one axis to achieve it).
#[derive(Debug, Clone, PartialEq)]
pub struct ImagePlaneChart {
    /// Title printed above the plot.
    pub title: String,
    /// X axis title, e.g. `"X [px]"`.
    pub x_label: String,
    /// Y axis title, e.g. `"Y [px] (down)"`.
    pub y_label: String,
    /// Trajectory groups, drawn in order.
    pub sets: Vec<TrajectorySet>,
    /// Initial feature positions (red crosses).
    pub initial: Vec<(f64, f64)>,
    /// Desired feature positions (green crosses).
    pub desired: Vec<(f64, f64)>,
    /// Legend label of the initial features (default "initial features").
    pub initial_label: String,
    /// Legend label of the desired features (default "desired features").
    pub desired_label: String,
    /// Image size `(width, height)` in px: draws the image border `[0, w] x [0, h]` and
    /// includes it in the automatic view.
    pub image_size: Option<(f64, f64)>,
    /// Fixed X range `(min, max)`; default: the data (and image border) plus a margin.
    pub x_range: Option<(f64, f64)>,
    /// Fixed Y range `(min, max)` in image Y (min is drawn at the top).
    pub y_range: Option<(f64, f64)>,
    /// Same scale on both axes (default true).
    pub equal_aspect: bool,
    /// Picture size in px (width, height).
    pub size: (u32, u32),
}

impl Default for ImagePlaneChart {
    fn default() -> Self {
        Self {
            title: String::new(),
            x_label: "X [px]".to_string(),
            y_label: "Y [px]".to_string(),
            sets: Vec::new(),
            initial: Vec::new(),
            desired: Vec::new(),
            initial_label: "initial features".to_string(),
            desired_label: "desired features".to_string(),
            image_size: None,
            x_range: None,
            y_range: None,
            equal_aspect: true,
            size: DEFAULT_SIZE,
        }
    }
}

impl ImagePlaneChart {
    /// An empty chart with a title and the default axis titles `"X [px]"` / `"Y [px]"`.
    pub fn new(title: impl Into<String>) -> Self {
        Self { title: title.into(), ..Self::default() }
    }
}

const CROSS_SIZE: i32 = 7;

/// Ticks for the inverted image Y axis: positions are `-Y`, labels show `Y`.
fn image_y_ticks(y: Span, target: usize) -> Ticks {
    let t = linear_ticks(y, target);
    Ticks { values: t.values.iter().map(|v| if *v == 0.0 { 0.0 } else { -v }).collect(), labels: t.labels }
}

/// Widens `a` or `b` around its centre so that both have the same px per unit.
fn equalize(x: Span, y: Span, plot_w: i32, plot_h: i32) -> (Span, Span) {
    let (pw, ph) = (plot_w.max(1) as f64, plot_h.max(1) as f64);
    let k = (pw / x.width()).min(ph / y.width());
    let grow = |s: Span, len: f64| {
        let c = 0.5 * (s.lo + s.hi);
        let half = 0.5 * (len / k).max(s.width());
        Span { lo: c - half, hi: c + half }
    };
    (grow(x, pw), grow(y, ph))
}

/// Renders an [`ImagePlaneChart`] to an SVG document.
///
/// Errors: picture size outside 320x240..4000x4000, an unusable explicit range, or
/// coordinates whose magnitude exceeds 1e150. Without any finite point the axes are drawn
/// empty with the note "no data".
pub fn render_image_plane_chart(chart: &ImagePlaneChart) -> Result<String, FigureError> {
    let id = chart_id("image-plane chart", &chart.title);
    check_size(&id, chart.size)?;

    let runs: Vec<Vec<Vec<(f64, f64)>>> = chart
        .sets
        .iter()
        .map(|s| s.trajectories.iter().flat_map(|t| split_runs(t.iter().copied())).collect())
        .collect();
    let finite_pt = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let initial: Vec<(f64, f64)> = chart.initial.iter().filter(finite_pt).copied().collect();
    let desired: Vec<(f64, f64)> = chart.desired.iter().filter(finite_pt).copied().collect();
    let border = chart.image_size.filter(|(w, h)| w.is_finite() && h.is_finite() && *w > 0.0 && *h > 0.0);

    let all_points: Vec<(f64, f64)> = runs
        .iter()
        .flatten()
        .flatten()
        .chain(&initial)
        .chain(&desired)
        .copied()
        .chain(border.into_iter().flat_map(|(w, h)| [(0.0, 0.0), (w, h)]))
        .collect();
    let has_data = runs.iter().flatten().next().is_some() || !initial.is_empty() || !desired.is_empty();

    let mut x_span = match chart.x_range {
        Some(r) => explicit_span(r, &id, "x", false)?,
        None => auto_span(finite_bounds(all_points.iter().map(|p| p.0)), 0.06, &id, "x")?,
    };
    let mut y_span = match chart.y_range {
        Some(r) => explicit_span(r, &id, "y", false)?,
        None => auto_span(finite_bounds(all_points.iter().map(|p| p.1)), 0.06, &id, "y")?,
    };

    let mut entries: Vec<LegendEntry> = chart
        .sets
        .iter()
        .filter(|s| !s.name.is_empty())
        .map(|s| LegendEntry { label: s.name.clone(), swatch: Swatch::Line(s.style) })
        .collect();
    if !initial.is_empty() {
        entries.push(LegendEntry { label: chart.initial_label.clone(), swatch: Swatch::CrossMark(INITIAL_RED) });
    }
    if !desired.is_empty() {
        entries.push(LegendEntry { label: chart.desired_label.clone(), swatch: Swatch::CrossMark(DESIRED_GREEN) });
    }
    if border.is_some() {
        entries.push(LegendEntry { label: "image border".to_string(), swatch: Swatch::Outline(NOTE_GREY) });
    }

    let (legend, (w, h)) = legend_below(&entries, chart.size, &chart.title);
    let mut svg = String::new();
    let mut overlay = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(&id))?;
        let band = draw_title(&root, &chart.title, &id)?;
        let est_plot_h = h as i32 - band - 2 * CHART_MARGIN - X_AREA - legend.height();
        let target_y = tick_target(est_plot_h, 55);
        // Widening for equal aspect may add a digit to the labels: keep one character spare.
        let y_label_w =
            (image_y_ticks(y_span, target_y).max_label_width(TICK_SIZE) + text_width("0", TICK_SIZE)).min(w as i32 / 4);
        let layout = Layout2d::new((w, h), band, y_label_w, legend.height());
        if chart.equal_aspect {
            (x_span, y_span) = equalize(x_span, y_span, layout.plot_w(), layout.plot_h());
        }
        let y_ticks = image_y_ticks(y_span, target_y);
        let x_ticks = x_axis_ticks(x_span, layout.plot_w(), false);
        let v_span = Span { lo: -y_span.hi, hi: -y_span.lo };

        let mut ctx = build_chart2d(
            &root,
            &layout,
            Axis2d { span: x_span, ticks: &x_ticks, title: &chart.x_label },
            Axis2d { span: v_span, ticks: &y_ticks, title: &chart.y_label },
            &id,
        )?;
        let err = draw_err(&id);
        let clip = ClipRect { x: x_span, y: v_span };
        let flip = |p: &(f64, f64)| (p.0, -p.1);
        if let Some((bw, bh)) = border {
            let outline = SeriesStyle {
                color: SeriesColor::Rgb(NOTE_GREY.0, NOTE_GREY.1, NOTE_GREY.2),
                ..SeriesStyle::default()
            };
            let rect = [(0.0, 0.0), (bw, 0.0), (bw, bh), (0.0, bh), (0.0, 0.0)];
            let pts: Vec<(f64, f64)> = rect.iter().map(flip).collect();
            draw_data_polyline(&mut ctx, &pts, &outline, &clip, &mut overlay, &id)?;
        }
        for (set, set_runs) in chart.sets.iter().zip(&runs) {
            for run in set_runs {
                let pts: Vec<(f64, f64)> = run.iter().map(flip).collect();
                draw_data_polyline(&mut ctx, &pts, &set.style, &clip, &mut overlay, &id)?;
            }
        }
        for (pts, color) in [(&initial, INITIAL_RED), (&desired, DESIRED_GREEN)] {
            ctx.draw_series(
                pts.iter()
                    .map(flip)
                    .filter(|p| clip.contains(*p))
                    .map(|p| Cross::new(p, CROSS_SIZE, color.stroke_width(3))),
            )
            .map_err(&err)?;
        }
        drop(ctx);
        finish_chart2d(&root, &layout, has_data, (&entries, &legend), &id)?;
    }
    Ok(tidy_svg(&svg, &overlay))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Four features converging from a tilted square to a centred square, with a gap.
    pub(crate) fn sample_chart() -> ImagePlaneChart {
        let start = [(150.0, 90.0), (420.0, 60.0), (460.0, 330.0), (170.0, 380.0)];
        let goal = [(220.0, 140.0), (420.0, 140.0), (420.0, 340.0), (220.0, 340.0)];
        let traj = |gap: bool, bias: f64| -> Vec<Vec<Option<(f64, f64)>>> {
            start
                .iter()
                .zip(&goal)
                .map(|(s, g)| {
                    (0..=60)
                        .map(|i| {
                            let a = 1.0 - (-(i as f64) / 12.0).exp();
                            let wob = bias * (i as f64 * 0.3).sin();
                            if gap && (20..30).contains(&i) {
                                None
                            } else {
                                Some((s.0 + a * (g.0 - s.0) + wob, s.1 + a * (g.1 - s.1) + wob))
                            }
                        })
                        .collect()
                })
                .collect()
        };
        ImagePlaneChart {
            sets: vec![
                TrajectorySet::new("real features", traj(false, 0.0), SeriesStyle::palette(0)),
                TrajectorySet::new("reconstructed features", traj(true, 4.0), SeriesStyle::palette(1).dashed()),
            ],
            initial: start.to_vec(),
            desired: goal.to_vec(),
            image_size: Some((640.0, 480.0)),
            ..ImagePlaneChart::new("Feature trajectories in the image")
        }
    }

    #[test]
    fn renders_crosses_legend_and_title() {
        let svg = render_image_plane_chart(&sample_chart()).unwrap();
        assert_clean(&svg);
        for s in [
            "Feature trajectories in the image",
            "real features",
            "reconstructed features",
            "initial features",
            "desired features",
            "image border",
            "X [px]",
            "Y [px]",
        ] {
            assert!(svg.contains(s), "missing {s}");
        }
        // A cross is two lines; 4 initial crosses plus one in the legend.
        let red = format!("stroke=\"#{:02X}{:02X}{:02X}\"", INITIAL_RED.0, INITIAL_RED.1, INITIAL_RED.2);
        assert_eq!(svg.matches(&red).count(), 2 * 5);
        let green = format!("stroke=\"#{:02X}{:02X}{:02X}\"", DESIRED_GREEN.0, DESIRED_GREEN.1, DESIRED_GREEN.2);
        assert_eq!(svg.matches(&green).count(), 2 * 5);
    }

    #[test]
    fn y_axis_points_down() {
        // A feature at small Y must be drawn above (smaller SVG y) one at large Y.
        let c = ImagePlaneChart {
            initial: vec![(100.0, 10.0)],
            desired: vec![(100.0, 400.0)],
            ..ImagePlaneChart::new("orientation")
        };
        let svg = render_image_plane_chart(&c).unwrap();
        let first_y = |color: RGBColor| -> i32 {
            let key = format!("stroke=\"#{:02X}{:02X}{:02X}\"", color.0, color.1, color.2);
            let line = svg.lines().find(|l| l.contains(&key)).unwrap();
            let y1 = line.split("y1=\"").nth(1).unwrap();
            y1.split('"').next().unwrap().parse().unwrap()
        };
        assert!(first_y(INITIAL_RED) < first_y(DESIRED_GREEN));
    }

    #[test]
    fn equal_aspect_keeps_scale() {
        let (x, y) = equalize(Span { lo: 0.0, hi: 100.0 }, Span { lo: 0.0, hi: 100.0 }, 600, 300);
        assert!((x.width() / 600.0 - y.width() / 300.0).abs() < 1e-12);
        assert!(x.width() >= 100.0 && y.width() >= 100.0);
    }

    #[test]
    fn deterministic() {
        let c = sample_chart();
        assert_eq!(render_image_plane_chart(&c).unwrap(), render_image_plane_chart(&c).unwrap());
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let base = ImagePlaneChart::new("degenerate");
        let cases = vec![
            base.clone(),
            ImagePlaneChart {
                sets: vec![TrajectorySet::new("empty", vec![vec![], vec![None, None]], SeriesStyle::default())],
                initial: vec![(f64::NAN, 1.0)],
                ..base.clone()
            },
            ImagePlaneChart {
                sets: vec![TrajectorySet::new("one", vec![vec![Some((5.0, 5.0))]], SeriesStyle::default())],
                ..base.clone()
            },
            ImagePlaneChart {
                initial: vec![(1.0, 1.0), (1.0, 1.0)],
                desired: vec![(1.0, 1.0)],
                equal_aspect: false,
                ..base.clone()
            },
            ImagePlaneChart {
                sets: vec![TrajectorySet::new(
                    "huge",
                    vec![vec![Some((0.0, 0.0)), Some((1e140, -1e140))]],
                    SeriesStyle::default(),
                )],
                ..base.clone()
            },
            ImagePlaneChart {
                sets: vec![TrajectorySet::new(
                    "outside",
                    vec![vec![Some((-1e9, 5.0)), Some((1e9, 50.0))]],
                    SeriesStyle::default().dashed(),
                )],
                x_range: Some((0.0, 640.0)),
                y_range: Some((0.0, 480.0)),
                image_size: Some((f64::INFINITY, -1.0)),
                ..base.clone()
            },
        ];
        for c in &cases {
            match render_image_plane_chart(c) {
                Ok(svg) => assert_clean(&svg),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        assert!(render_image_plane_chart(&cases[1]).unwrap().contains("no data"));
        let bad = ImagePlaneChart { x_range: Some((5.0, 5.0)), ..base };
        assert!(matches!(render_image_plane_chart(&bad), Err(FigureError::InvalidRange { .. })));
    }
}
