//! The camera trajectory in 3D with start and goal camera glyphs and the landmark points.

use super::*;
use plotters::coord::CoordTranslate;

/// A camera pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre `(x, y, z)` in world units.
    pub position: [f64; 3],
    /// Rotation matrix, row-major (`rotation[row][col]`), whose **columns** are the camera
    /// axes x_C, y_C, z_C expressed in the world frame. The camera looks along z_C; y_C
    /// points down in the image.
    pub rotation: [[f64; 3]; 3],
}

impl CameraPose {
    /// A camera at `position` with rotation `rotation` (columns = camera axes in the world).
    pub fn new(position: [f64; 3], rotation: [[f64; 3]; 3]) -> Self {
        Self { position, rotation }
    }

    /// Column `j` of the rotation: camera axis j in world coordinates.
    fn axis(&self, j: usize) -> [f64; 3] {
        [self.rotation[0][j], self.rotation[1][j], self.rotation[2][j]]
    }

    fn is_finite(&self) -> bool {
        self.position.iter().all(|v| v.is_finite()) && self.rotation.iter().flatten().all(|v| v.is_finite())
    }
}

/// A polyline in 3D (world coordinates) with a legend entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Path3d {
    /// Legend label; an empty name keeps the path out of the legend.
    pub name: String,
    /// Points in drawing order; `None` or a non-finite coordinate is a gap.
    pub points: Vec<Option<[f64; 3]>>,
    /// Line style (markers are not drawn in 3D).
    pub style: SeriesStyle,
}

impl Path3d {
    /// A path from its parts.
    pub fn new(name: impl Into<String>, points: Vec<Option<[f64; 3]>>, style: SeriesStyle) -> Self {
        Self { name: name.into(), points, style }
    }
}

/// 3D chart of the camera trajectory (the paper's Fig. 3).
///
/// World z is drawn vertical (up); the view is a right-handed orthographic projection rotated
/// by `view_yaw` about the vertical axis and tilted by `view_pitch`. All three axes use the
/// same scale so camera glyphs and distances are not distorted. Cameras are drawn as
/// pyramids (apex at the optical centre, base in front of the camera along z_C) with a small
/// triangle on the -y_C side of the base marking the image "up" direction.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory3dChart {
    /// Title printed above the plot.
    pub title: String,
    /// Axis titles for world x, y, z, including units, e.g. `["x [m]", "y [m]", "z [m]"]`.
    pub axis_labels: [String; 3],
    /// Camera path(s).
    pub paths: Vec<Path3d>,
    /// Start camera, drawn in red.
    pub start: Option<CameraPose>,
    /// Goal camera, drawn in green.
    pub goal: Option<CameraPose>,
    /// Legend label of the start camera (default "initial camera").
    pub start_label: String,
    /// Legend label of the goal camera (default "desired camera").
    pub goal_label: String,
    /// Landmark points, drawn as black dots.
    pub landmarks: Vec<[f64; 3]>,
    /// Legend label of the landmarks (default "landmark points").
    pub landmark_label: String,
    /// Depth of the camera glyphs in world units; default 12 % of the scene extent.
    pub camera_size: Option<f64>,
    /// Rotation of the view about the vertical axis, in radians (default 0.6).
    pub view_yaw: f64,
    /// Tilt of the view, in radians (default 0.35; positive looks down on the scene).
    pub view_pitch: f64,
    /// Picture size in px (width, height).
    pub size: (u32, u32),
}

impl Default for Trajectory3dChart {
    fn default() -> Self {
        Self {
            title: String::new(),
            axis_labels: ["x [m]".to_string(), "y [m]".to_string(), "z [m]".to_string()],
            paths: Vec::new(),
            start: None,
            goal: None,
            start_label: "initial camera".to_string(),
            goal_label: "desired camera".to_string(),
            landmarks: Vec::new(),
            landmark_label: "landmark points".to_string(),
            camera_size: None,
            view_yaw: 0.6,
            view_pitch: 0.35,
            size: DEFAULT_SIZE,
        }
    }
}

impl Trajectory3dChart {
    /// An empty chart with a title; axis titles `"x [m]"`, `"y [m]"`, `"z [m]"`.
    pub fn new(title: impl Into<String>) -> Self {
        Self { title: title.into(), ..Self::default() }
    }
}

fn add(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

/// Line segments (as polylines) of a camera glyph of depth `d`.
fn camera_glyph(cam: &CameraPose, d: f64) -> Vec<Vec<[f64; 3]>> {
    let (x, y, z) = (cam.axis(0), cam.axis(1), cam.axis(2));
    let c = cam.position;
    let base = add(c, z, d);
    let (a, b) = (0.5 * d, 0.35 * d);
    let corner = |sx: f64, sy: f64| add(add(base, x, sx * a), y, sy * b);
    let (c00, c10, c11, c01) = (corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0));
    let top = add(base, y, -b);
    let roof = vec![add(top, x, -0.45 * a), add(top, y, -0.45 * d), add(top, x, 0.45 * a)];
    vec![vec![c00, c10, c11, c01, c00], vec![c, c00], vec![c, c10], vec![c, c11], vec![c, c01], roof]
}

/// World (x, y, z) with z up to plotters' frame (X right, Y up, Z towards the viewer); the
/// map (x, z, -y) is a proper rotation, so the picture is not mirrored.
fn to_plot(p: [f64; 3]) -> (f64, f64, f64) {
    (p[0], p[2], -p[1])
}

/// Renders a [`Trajectory3dChart`] to an SVG document.
///
/// Errors: picture size outside 320x240..4000x4000, a camera pose or glyph size with
/// non-finite entries, non-finite view angles, or coordinates whose magnitude exceeds 1e150.
/// Without any finite point the box is drawn empty with the note "no data".
pub fn render_trajectory3d_chart(chart: &Trajectory3dChart) -> Result<String, FigureError> {
    let id = chart_id("3D trajectory chart", &chart.title);
    check_size(&id, chart.size)?;
    let bad = |reason: String| FigureError::InvalidData { chart: id.clone(), reason };
    for (name, cam) in [("start", &chart.start), ("goal", &chart.goal)] {
        if let Some(c) = cam {
            if !c.is_finite() {
                return Err(bad(format!("{name} camera pose has non-finite entries")));
            }
        }
    }
    if !chart.view_yaw.is_finite() || !chart.view_pitch.is_finite() {
        return Err(bad("view angles must be finite".to_string()));
    }
    if let Some(s) = chart.camera_size {
        if !(s.is_finite() && s > 0.0) {
            return Err(bad(format!("camera size must be positive and finite, got {s}")));
        }
    }

    let finite3 = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let runs: Vec<Vec<Vec<[f64; 3]>>> = chart
        .paths
        .iter()
        .map(|path| {
            let mut out = Vec::new();
            let mut cur = Vec::new();
            for p in &path.points {
                match p {
                    Some(q) if finite3(q) => cur.push(*q),
                    _ => {
                        if !cur.is_empty() {
                            out.push(std::mem::take(&mut cur));
                        }
                    }
                }
            }
            if !cur.is_empty() {
                out.push(cur);
            }
            out
        })
        .collect();
    let landmarks: Vec<[f64; 3]> = chart.landmarks.iter().filter(|p| finite3(p)).copied().collect();
    let cams: Vec<(&CameraPose, RGBColor)> =
        [(chart.start.as_ref(), INITIAL_RED), (chart.goal.as_ref(), DESIRED_GREEN)]
            .into_iter()
            .filter_map(|(c, col)| c.map(|c| (c, col)))
            .collect();

    let mut points: Vec<[f64; 3]> = runs.iter().flatten().flatten().copied().collect();
    points.extend(&landmarks);
    points.extend(cams.iter().map(|(c, _)| c.position));
    let has_data = !points.is_empty();
    let bounds = |pts: &[[f64; 3]], k: usize| finite_bounds(pts.iter().map(|p| p[k]));
    // Validate magnitudes before any arithmetic on them.
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        auto_span(bounds(&points, k), 0.0, &id, axis)?;
    }
    let extent = (0..3).filter_map(|k| bounds(&points, k).map(|(lo, hi)| hi - lo)).fold(0.0f64, f64::max);
    let glyph = chart.camera_size.unwrap_or(if extent > 0.0 { 0.12 * extent } else { 0.2 });
    let glyphs: Vec<(Vec<Vec<[f64; 3]>>, RGBColor)> =
        cams.iter().map(|(c, col)| (camera_glyph(c, glyph), *col)).collect();
    points.extend(glyphs.iter().flat_map(|(g, _)| g.iter().flatten().copied()));

    // One common span for all axes keeps the box proportional to the scene.
    let spans: Vec<Span> = ["x", "y", "z"]
        .into_iter()
        .enumerate()
        .map(|(k, axis)| auto_span(bounds(&points, k), 0.05, &id, axis))
        .collect::<Result<_, _>>()?;
    let common = spans.iter().map(|s| s.width()).fold(0.0f64, f64::max);
    let spans: Vec<Span> = spans
        .iter()
        .map(|s| {
            let c = 0.5 * (s.lo + s.hi);
            Span { lo: c - 0.5 * common, hi: c + 0.5 * common }
        })
        .collect();
    // Ticks too close to the box corners would collide with the next axis' labels.
    let ticks: Vec<Ticks> = spans
        .iter()
        .map(|s| {
            let t = linear_ticks(*s, 5);
            let keep = |v: &f64| *v >= s.lo + 0.07 * s.width() && *v <= s.hi - 0.07 * s.width();
            let (values, labels) =
                t.values.iter().zip(&t.labels).filter(|(v, _)| keep(v)).map(|(v, l)| (*v, l.clone())).unzip();
            Ticks { values, labels }
        })
        .collect();
    let max_tick_w = ticks.iter().map(|t| t.max_label_width(TICK_SIZE)).max().unwrap_or(0);
    // Plot axes: X = world x, Y = world z, Z = -world y (labels still show world y).
    let neg = |s: Span| Span { lo: -s.hi, hi: -s.lo };
    let neg_ticks = |t: &Ticks| Ticks {
        values: t.values.iter().map(|v| if *v == 0.0 { 0.0 } else { -v }).collect(),
        labels: t.labels.clone(),
    };
    let plot_spans = [spans[0], spans[2], neg(spans[1])];
    let plot_ticks = [ticks[0].clone(), ticks[2].clone(), neg_ticks(&ticks[1])];
    // Axis titles in plot order.
    let plot_titles = [&chart.axis_labels[0], &chart.axis_labels[2], &chart.axis_labels[1]];

    let mut entries: Vec<LegendEntry> = chart
        .paths
        .iter()
        .filter(|p| !p.name.is_empty())
        .map(|p| LegendEntry { label: p.name.clone(), swatch: Swatch::Line(p.style) })
        .collect();
    if chart.start.is_some() {
        entries.push(LegendEntry { label: chart.start_label.clone(), swatch: Swatch::Camera(INITIAL_RED) });
    }
    if chart.goal.is_some() {
        entries.push(LegendEntry { label: chart.goal_label.clone(), swatch: Swatch::Camera(DESIRED_GREEN) });
    }
    if !landmarks.is_empty() {
        entries.push(LegendEntry { label: chart.landmark_label.clone(), swatch: Swatch::Dot(BLACK) });
    }

    let (w, h) = chart.size;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let err = draw_err(&id);
        root.fill(&WHITE).map_err(&err)?;
        let band = draw_title(&root, &chart.title, &id)?;
        let legend_w = if entries.is_empty() { 0 } else { legend_width(&entries, (w as f64 * 0.3) as i32) };
        let legend_x = w as i32 - legend_w - CHART_MARGIN;
        let plot_area = root.margin(band, CHART_MARGIN, CHART_MARGIN, w as i32 - legend_x + CHART_MARGIN);
        let mut ctx = ChartBuilder::on(&plot_area)
            .build_cartesian_3d(
                TickedAxis::new(plot_spans[0], &plot_ticks[0]),
                TickedAxis::new(plot_spans[1], &plot_ticks[1]),
                TickedAxis::new(plot_spans[2], &plot_ticks[2]),
            )
            .map_err(&err)?;
        let (yaw, pitch) = (chart.view_yaw, chart.view_pitch);
        // Fit the projected box into the area, leaving room for tick labels and titles:
        // project the 8 corners at scale 1 (the box is symmetric about the area centre),
        // then rescale. Nothing is drawn before the final projection is set.
        ctx.with_projection(|mut pb| {
            pb.yaw = yaw;
            pb.pitch = pitch;
            pb.into_matrix()
        });
        let (bw, bh) = {
            let coord = ctx.as_coord_spec();
            let corners: Vec<(i32, i32)> = (0..8)
                .map(|k: usize| {
                    let pick = |axis: usize| {
                        let s = plot_spans[axis];
                        if k >> axis & 1 == 1 {
                            s.hi
                        } else {
                            s.lo
                        }
                    };
                    coord.translate(&(pick(0), pick(1), pick(2)))
                })
                .collect();
            let ext = |f: fn(&(i32, i32)) -> i32| {
                let lo = corners.iter().map(f).min().unwrap_or(0);
                let hi = corners.iter().map(f).max().unwrap_or(1);
                (hi - lo).max(1) as f64
            };
            (ext(|p| p.0), ext(|p| p.1))
        };
        let (aw, ah) = plot_area.dim_in_pixel();
        let room_x = 2 * (max_tick_w + text_width("x [m]", AXIS_TITLE_SIZE).max(40) + 30);
        let room_y = 2 * (2 * text_height(TICK_SIZE) + 14);
        let scale =
            ((aw as i32 - room_x).max(40) as f64 / bw).min((ah as i32 - room_y).max(40) as f64 / bh).clamp(0.05, 20.0);
        ctx.with_projection(|mut pb| {
            pb.yaw = yaw;
            pb.pitch = pitch;
            pb.scale = scale;
            pb.into_matrix()
        });
        let fx = {
            let t = plot_ticks[0].clone();
            move |v: &f64| t.label_for(*v)
        };
        let fy = {
            let t = plot_ticks[1].clone();
            move |v: &f64| t.label_for(*v)
        };
        let fz = {
            let t = plot_ticks[2].clone();
            move |v: &f64| t.label_for(*v)
        };
        const TICK_PX: i32 = 5;
        ctx.configure_axes()
            .label_style(text_style(TICK_SIZE, BLACK))
            .tick_size(TICK_PX)
            .max_light_lines(0)
            .bold_grid_style(GRID_GREY.stroke_width(1))
            .axis_panel_style(RGBColor(246, 246, 246).filled())
            .x_formatter(&fx)
            .y_formatter(&fy)
            .z_formatter(&fz)
            .draw()
            .map_err(&err)?;

        for (path, path_runs) in chart.paths.iter().zip(&runs) {
            let color = resolve_color(path.style.color);
            let shape = series_stroke(&path.style);
            for run in path_runs {
                let pts: Vec<(f64, f64, f64)> = run.iter().map(|p| to_plot(*p)).collect();
                if pts.len() == 1 {
                    ctx.draw_series(std::iter::once(Circle::new(pts[0], 3, color.filled()))).map_err(&err)?;
                    continue;
                }
                ctx.draw_series(LineSeries::new(pts, shape)).map_err(&err)?;
            }
        }
        for (g, color) in &glyphs {
            for line in g {
                let pts: Vec<(f64, f64, f64)> = line.iter().map(|p| to_plot(*p)).collect();
                ctx.draw_series(std::iter::once(PathElement::new(pts, color.stroke_width(2)))).map_err(&err)?;
            }
        }
        for (c, color) in &cams {
            ctx.draw_series(std::iter::once(Circle::new(to_plot(c.position), 3, color.filled()))).map_err(&err)?;
        }
        ctx.draw_series(landmarks.iter().map(|p| Circle::new(to_plot(*p), 4, BLACK.filled()))).map_err(&err)?;

        // Axis titles: plotters draws no titles on 3D axes, so place Text next to the edge
        // that carries the tick labels, on the far side of those labels.
        let coord = ctx.as_coord_spec().clone();
        let (xr, yr) = ctx.plotting_area().get_pixel_range();
        let center = ((xr.start + xr.end) / 2, (yr.start + yr.end) / 2);
        for (axis, title) in plot_titles.iter().enumerate() {
            let (a, b) = tick_edge(&coord, &plot_spans, axis);
            let pa = coord.translate(&a);
            let pb = coord.translate(&b);
            let dir = label_direction(pa, pb, center);
            let mid = ((pa.0 + pb.0) / 2, (pa.1 + pb.1) / 2);
            let label_w = plot_ticks[axis].max_label_width(TICK_SIZE);
            let label_h = text_height(TICK_SIZE);
            let gap = 3 * TICK_PX + 8;
            let gap_v = gap + 6;
            let (pos, anchor) = match dir {
                (dx, _) if dx < 0 => ((mid.0 - gap - label_w, mid.1), (HPos::Right, VPos::Center)),
                (dx, _) if dx > 0 => ((mid.0 + gap + label_w, mid.1), (HPos::Left, VPos::Center)),
                (_, dy) if dy < 0 => ((mid.0, mid.1 - gap_v - label_h), (HPos::Center, VPos::Bottom)),
                _ => ((mid.0, mid.1 + gap_v + label_h), (HPos::Center, VPos::Top)),
            };
            let style = anchored(text_style(AXIS_TITLE_SIZE, BLACK), anchor.0, anchor.1);
            root.draw(&Text::new(title.to_string(), pos, style)).map_err(&err)?;
        }
        drop(ctx);
        if !has_data {
            draw_no_data(&root, center, &id)?;
        }
        draw_legend(&root, &entries, (legend_x, band + 10), legend_w, h as i32 - band - 20, &id)?;
        root.present().map_err(&err)?;
    }
    Ok(tidy_svg(&svg, ""))
}

type Coord3d = plotters::coord::cartesian::Cartesian3d<TickedAxis, TickedAxis, TickedAxis>;

/// The edge along plot axis `axis` on which plotters 0.3.7 draws that axis' ticks: it lies
/// on the back panels and, among the candidates, is nearest the viewer and then highest on
/// screen. Mirrors `ChartContext::draw_axis` so the titles land next to the tick labels.
fn tick_edge(coord: &Coord3d, spans: &[Span; 3], axis: usize) -> ((f64, f64, f64), (f64, f64, f64)) {
    let depth = |p: [f64; 3]| coord.projected_depth(&p[0], &p[1], &p[2]);
    let lo = [spans[0].lo, spans[1].lo, spans[2].lo];
    let hi = [spans[0].hi, spans[1].hi, spans[2].hi];
    // Position of the back panel perpendicular to each axis.
    let back: Vec<f64> = (0..3)
        .map(|k| {
            let mut c = lo;
            c[k] = hi[k];
            if depth(lo) >= depth(c) {
                lo[k]
            } else {
                hi[k]
            }
        })
        .collect();
    // (sort key, start, end) of the best candidate edge so far.
    type Candidate = ((i32, i32), [f64; 3], [f64; 3]);
    let mut best: Option<Candidate> = None;
    let mut start = lo;
    let mut end = hi;
    for i in (0..3).filter(|i| *i != axis) {
        start[i] = back[i];
        end[i] = back[i];
        for j in (0..3).filter(|j| *j != axis && *j != i) {
            for v in [lo[j], hi[j]] {
                start[j] = v;
                end[j] = v;
                let t = |p: [f64; 3]| coord.translate(&(p[0], p[1], p[2]));
                let key = (depth(start) + depth(end), t(start).1 + t(end).1);
                if best.as_ref().is_none_or(|(k, _, _)| key < *k) {
                    best = Some((key, start, end));
                }
            }
        }
    }
    let (_, s, e) = best.unwrap_or(((0, 0), lo, hi));
    ((s[0], s[1], s[2]), (e[0], e[1], e[2]))
}

/// Screen direction in which plotters offsets the tick labels of an edge from `a` to `b`:
/// away from the plot centre, along whichever screen axis is more perpendicular to the edge.
fn label_direction(a: (i32, i32), b: (i32, i32), center: (i32, i32)) -> (i32, i32) {
    let axis_dir = (b.0 - a.0, b.1 - a.1);
    let x_dir = if a.0 < center.0 { (-1, 0) } else { (1, 0) };
    let y_dir = if a.1 < center.1 { (0, -1) } else { (0, 1) };
    let x_score = (x_dir.0 * axis_dir.0).abs();
    let y_score = (y_dir.1 * axis_dir.1).abs();
    if x_score < y_score {
        x_dir
    } else {
        y_dir
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotation whose columns are the given camera axes.
    fn from_axes(x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> [[f64; 3]; 3] {
        [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]
    }

    pub(crate) fn sample_chart() -> Trajectory3dChart {
        let path: Vec<Option<[f64; 3]>> = (0..=50)
            .map(|i| {
                let s = i as f64 / 50.0;
                Some([2.0 * s, 1.0 - s, 1.0 - s + 0.3 * (std::f64::consts::PI * s).sin()])
            })
            .collect();
        let s = std::f64::consts::FRAC_1_SQRT_2;
        Trajectory3dChart {
            paths: vec![Path3d::new("camera path", path, SeriesStyle::palette(0))],
            start: Some(CameraPose::new([0.0, 1.0, 1.0], from_axes([s, s, 0.0], [0.0, 0.0, -1.0], [-s, s, 0.0]))),
            goal: Some(CameraPose::new(
                [2.0, 0.0, 0.0],
                from_axes([0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]),
            )),
            landmarks: vec![[-1.0, 0.1, 0.1], [-1.0, -0.1, 0.1], [-1.0, -0.1, -0.1], [-1.0, 0.1, -0.1]],
            ..Trajectory3dChart::new("Camera trajectory during the IBVS")
        }
    }

    #[test]
    fn renders_title_axes_legend_and_glyphs() {
        let svg = render_trajectory3d_chart(&sample_chart()).unwrap();
        assert_clean(&svg);
        for s in [
            "Camera trajectory during the IBVS",
            "x [m]",
            "y [m]",
            "z [m]",
            "camera path",
            "initial camera",
            "desired camera",
            "landmark points",
        ] {
            assert!(svg.contains(s), "missing {s}");
        }
        // Each glyph has 6 polylines; plus a legend swatch of 3 lines per camera.
        let red = format!("stroke=\"#{:02X}{:02X}{:02X}\"", INITIAL_RED.0, INITIAL_RED.1, INITIAL_RED.2);
        assert!(svg.matches(&red).count() >= 6, "{}", svg.matches(&red).count());
        assert_eq!(svg.matches("<circle").count(), 4 + 2 + 1);
    }

    #[test]
    fn deterministic() {
        let c = sample_chart();
        assert_eq!(render_trajectory3d_chart(&c).unwrap(), render_trajectory3d_chart(&c).unwrap());
    }

    #[test]
    fn world_z_is_up_and_not_mirrored() {
        // Points on the world axes: z must be above the origin; and seen from above
        // (pitch ~ 90 deg), x -> y must turn counter-clockwise on screen.
        let mk = |pitch: f64| Trajectory3dChart {
            landmarks: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            view_pitch: pitch,
            ..Trajectory3dChart::new("axes")
        };
        let centers = |svg: &str| -> Vec<(f64, f64)> {
            svg.lines()
                .filter(|l| l.starts_with("<circle"))
                .map(|l| {
                    let get = |k: &str| -> f64 {
                        l.split(&format!(" {k}=\"")).nth(1).unwrap().split('"').next().unwrap().parse().unwrap()
                    };
                    (get("cx"), get("cy"))
                })
                .collect()
        };
        let c = centers(&render_trajectory3d_chart(&mk(0.35)).unwrap());
        assert!(c[3].1 < c[0].1 - 20.0, "z up: {c:?}");
        let c = centers(&render_trajectory3d_chart(&mk(1.5)).unwrap());
        let (o, x, y) = (c[0], c[1], c[2]);
        let (ax, ay) = (x.0 - o.0, -(x.1 - o.1));
        let (bx, by) = (y.0 - o.0, -(y.1 - o.1));
        assert!(ax * by - ay * bx > 0.0, "right-handed: {c:?}");
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let base = Trajectory3dChart::new("degenerate");
        let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let cases = vec![
            base.clone(),
            Trajectory3dChart {
                paths: vec![Path3d::new("gaps", vec![None, Some([f64::NAN, 0.0, 0.0]), None], SeriesStyle::default())],
                ..base.clone()
            },
            Trajectory3dChart {
                paths: vec![Path3d::new("one", vec![Some([1.0, 1.0, 1.0])], SeriesStyle::default().dashed())],
                ..base.clone()
            },
            Trajectory3dChart {
                start: Some(CameraPose::new([0.0, 0.0, 0.0], eye)),
                goal: Some(CameraPose::new([0.0, 0.0, 0.0], [[0.0; 3]; 3])),
                ..base.clone()
            },
            Trajectory3dChart {
                landmarks: vec![[1e140, 0.0, 0.0], [-1e140, 1.0, 0.0]],
                paths: vec![Path3d::new(
                    "dashed",
                    vec![Some([0.0, 0.0, 0.0]), Some([1.0, 1.0, 1.0])],
                    SeriesStyle::default().dotted(),
                )],
                ..base.clone()
            },
        ];
        for c in &cases {
            match render_trajectory3d_chart(c) {
                Ok(svg) => assert_clean(&svg),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        assert!(render_trajectory3d_chart(&cases[1]).unwrap().contains("no data"));
        let nan_cam = Trajectory3dChart { start: Some(CameraPose::new([f64::NAN, 0.0, 0.0], eye)), ..base.clone() };
        assert!(matches!(render_trajectory3d_chart(&nan_cam), Err(FigureError::InvalidData { .. })));
        let huge = Trajectory3dChart { landmarks: vec![[f64::MAX, 0.0, 0.0]], ..base };
        assert!(render_trajectory3d_chart(&huge).is_err());
    }
}
