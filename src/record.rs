//! Tidy per-sample records: one row per sample and point.
//!
//! [`RunRecorder`] is an [`Observer`] that keeps the rows of a run in memory; figures are
//! drawn from them and [`write_csv`] writes them as CSV for users who plot elsewhere.
//! Missing values are empty fields, never `NaN`. Floats are written in Rust's shortest
//! round-trip form, so the same run gives the same bytes.

use std::fmt::Write as _;
use std::io::{self, Write};

use crate::camera::Pixel;
use crate::estimator::DepthEstimate;
use crate::simulation::{FeatureSource, Observer, RunOutcome, SampleView};

/// One row: a point at a sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Sample index.
    pub sample: usize,
    /// Time, s.
    pub time: f64,
    /// Point index.
    pub point: usize,
    /// Noise-free feature, px.
    pub true_pixel: Option<Pixel>,
    /// Measured feature, px.
    pub measured: Option<Pixel>,
    /// Reconstructed feature (eqs. 8-10), px.
    pub predicted: Option<Pixel>,
    /// Feature used by the controller, px.
    pub current: Option<Pixel>,
    /// Where `current` came from.
    pub source: FeatureSource,
    /// True depth, m.
    pub true_depth: f64,
    /// The estimator's output.
    pub estimate: DepthEstimate,
    /// The depth Algorithm 1 holds, m.
    pub held_depth: Option<f64>,
    /// The depth in `L`, m.
    pub depth_in_l: Option<f64>,
    /// Whether the whole image was lost.
    pub image_lost: bool,
    /// True camera state `chi`.
    pub true_state: [f64; 6],
    /// Odometry camera state `chi`.
    pub odometry_state: [f64; 6],
    /// Applied screw `(V, Omega)` in `F_C`.
    pub screw: [f64; 6],
    /// Focal length used by the robot, px.
    pub focal: f64,
}

/// Column names of [`write_csv`], in order. Feature coordinates are pixels relative to the
/// principal point (`X = f x / z`, the model's image frame), times are `k * T_e` to 1e-9 s.
pub const CSV_HEADER: &str = "sample,time_s,point,true_x_px_from_pp,true_y_px_from_pp,measured_x_px_from_pp,measured_y_px_from_pp,predicted_x_px_from_pp,predicted_y_px_from_pp,current_x_px_from_pp,current_y_px_from_pp,source,true_depth_m,estimate_m,estimate_variance_m2,estimate_status,held_depth_m,depth_in_l_m,image_lost,point_measured,true_x_c,true_y_c,true_z_c,true_psi,true_theta,true_phi,odo_x_c,odo_y_c,odo_z_c,odo_psi,odo_theta,odo_phi,v_x,v_y,v_z,w_x,w_y,w_z,focal";

/// Keeps every row of a run.
#[derive(Debug, Clone, Default)]
pub struct RunRecorder {
    /// Rows in sample, then point, order.
    pub rows: Vec<Row>,
    /// The run's summary, once finished.
    pub outcome: Option<RunOutcome>,
}

impl Observer for RunRecorder {
    fn observe(&mut self, view: &SampleView<'_>) {
        let true_state = view.true_pose.to_state().to_array();
        let odometry_state = view.odometry_pose.to_state().to_array();
        let mut screw = [0.0; 6];
        screw.copy_from_slice(view.screw.as_slice());
        for (i, p) in view.points.iter().enumerate() {
            self.rows.push(Row {
                sample: view.sample,
                time: view.time,
                point: i,
                true_pixel: p.true_pixel,
                measured: p.measured,
                predicted: p.predicted,
                current: p.current,
                source: p.source,
                true_depth: p.true_depth,
                estimate: p.estimate,
                held_depth: p.held_depth,
                depth_in_l: p.depth_in_l,
                image_lost: view.image_lost,
                true_state,
                odometry_state,
                screw,
                focal: view.focal,
            });
        }
    }

    fn finish(&mut self, outcome: &RunOutcome) {
        self.outcome = Some(*outcome);
    }
}

impl RunRecorder {
    /// The rows of one point, in sample order.
    pub fn point(&self, point: usize) -> impl Iterator<Item = &Row> + '_ {
        self.rows.iter().filter(move |r| r.point == point)
    }
}

fn opt(buf: &mut String, v: Option<f64>) {
    if let Some(v) = v.filter(|v| v.is_finite()) {
        let _ = write!(buf, "{v}");
    }
}

/// Writes the header and every row as CSV.
pub fn write_csv<W: Write>(rows: &[Row], mut out: W) -> io::Result<()> {
    writeln!(out, "{CSV_HEADER}")?;
    let mut line = String::with_capacity(512);
    for r in rows {
        line.clear();
        let _ = write!(line, "{},{:.9},{},", r.sample, r.time, r.point);
        for px in [r.true_pixel, r.measured, r.predicted, r.current] {
            opt(&mut line, px.map(|p| p.x));
            line.push(',');
            opt(&mut line, px.map(|p| p.y));
            line.push(',');
        }
        line.push_str(r.source.as_str());
        line.push(',');
        opt(&mut line, Some(r.true_depth));
        line.push(',');
        opt(&mut line, r.estimate.depth());
        line.push(',');
        opt(&mut line, r.estimate.variance());
        line.push(',');
        line.push_str(match r.estimate {
            DepthEstimate::Valid { .. } => "valid",
            DepthEstimate::Missing(why) => why.as_str(),
        });
        line.push(',');
        opt(&mut line, r.held_depth);
        line.push(',');
        opt(&mut line, r.depth_in_l);
        let _ = write!(line, ",{},{}", r.image_lost, r.measured.is_some());
        for v in r.true_state.iter().chain(&r.odometry_state).chain(&r.screw) {
            line.push(',');
            opt(&mut line, Some(*v));
        }
        line.push(',');
        opt(&mut line, Some(r.focal));
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}
