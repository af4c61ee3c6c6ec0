//! Robustness: bad input, degenerate geometry and run-time faults never panic, never
//! give a NaN, and never leave partial results.
//!
//! One test per fault with its documented outcome asserted, proptests over random valid
//! scenarios (every built-in estimator) and random invalid configurations, and a
//! stable-Rust stand-in for the `cargo fuzz` target of `experiments/fuzz`: seeded
//! mutations of the shipped experiment files fed to the configuration parser.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::Command;

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vsloss_core::camera::Unprojectable;
use vsloss_core::ibvs::ControlStatus;
use vsloss_core::record::{write_csv, RunRecorder};
use vsloss_core::simulation::{FeatureSource, Observer, SampleView};
use vsloss_core::{
    simulate, Camera, DepthEstimate, DepthEstimator, DepthInL, EstimatorContext, LossSchedule, LossWindow, NoEstimate,
    Observation, ObserverMode, RunOutcome, RunSpec, RunStatus, Scenario, SensorConfig,
};
use vsloss_estimators::registry::defaults;
use vsloss_estimators::{Checked, EstimatorError, EstimatorParams, Registry};
use vsloss_experiments::config::{self, ConfigError};
use vsloss_experiments::engine::{self, RunOptions, Unit};
use vsloss_experiments::pipeline::{self, Destinations, PipelineOptions};

// --- helpers ---------------------------------------------------------------------

fn spec(scenario: Scenario, sensors: SensorConfig, losses: LossSchedule) -> RunSpec {
    RunSpec { scenario, sensors, losses, seed: 7, run: 0 }
}

fn short(duration: f64) -> Scenario {
    Scenario { duration, ..Scenario::default() }
}

fn run_named(spec: &RunSpec, name: &str) -> (RunOutcome, RunRecorder) {
    spec.validate().unwrap_or_else(|e| panic!("{e}"));
    let ctx = spec.estimator_context().unwrap();
    let mut est = Registry::builtin().build(name, defaults(), &ctx).unwrap();
    run_with(spec, est.as_mut())
}

fn run_with(spec: &RunSpec, est: &mut dyn DepthEstimator) -> (RunOutcome, RunRecorder) {
    let spec = spec.clone().check().unwrap_or_else(|e| panic!("{e}"));
    let mut rec = RunRecorder::default();
    let out = simulate(&spec, est, &mut [(&mut rec, ObserverMode::Always)]).unwrap_or_else(|e| panic!("{e}"));
    (out, rec)
}

/// The record CSV of a run; asserts that it holds no NaN or infinity, and that every
/// numeric field is finite (missing values are empty fields).
fn assert_csv_finite(rec: &RunRecorder) -> String {
    let mut bytes = Vec::new();
    write_csv(&rec.rows, None, &mut bytes).unwrap();
    let text = String::from_utf8(bytes).unwrap();
    assert_text_finite("records.csv", &text);
    for line in text.lines().skip(1) {
        for field in line.split(',') {
            if let Ok(v) = field.parse::<f64>() {
                assert!(v.is_finite(), "non-finite field `{field}` in `{line}`");
            }
        }
    }
    text
}

fn assert_text_finite(name: &str, text: &str) {
    for bad in ["NaN", "nan,", ",nan", "inf", "Infinity"] {
        assert!(!text.contains(bad), "{name} contains `{bad}`");
    }
}

fn assert_outcome_sane(spec: &RunSpec, out: &RunOutcome) {
    let n = spec.scenario.landmark.len() as u64;
    assert!(out.samples >= 1 && out.samples <= spec.scenario.n_samples());
    if out.status == RunStatus::Completed {
        assert_eq!(out.samples, spec.scenario.n_samples());
    }
    // Finite, or +inf when a point is not imaged at the end (reported as "no data").
    assert!(out.final_feature_error_px.is_finite() || out.final_feature_error_px == f64::INFINITY);
    assert!(out.final_feature_error_px >= 0.0);
    assert!(out.valid_estimates + out.invalid_estimates <= out.samples as u64 * n);
    assert!(out.held_still_samples <= out.samples as u64);
    assert_eq!(out.never_estimated(), out.valid_estimates == 0);
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vsloss-robust-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn parse(text: &str, registry: &Registry) -> Result<config::Experiment, ConfigError> {
    config::parse(Path::new("x.toml"), text, registry)
}

/// Runs an experiment's pipeline into a fresh directory and checks that no output
/// holds a NaN or an infinity; returns the reports and block results of case 0.
fn pipeline_outputs(
    name: &str,
    text: &str,
    registry: &Registry,
) -> (Vec<vsloss_experiments::results::CaseReport>, PathBuf) {
    let exp = parse(text, registry).unwrap_or_else(|e| panic!("{e}"));
    let dir = tmp(name);
    let dest = Destinations { out_dir: dir.clone(), figures_dir: dir.clone() };
    let out = pipeline::run(&exp, &dest, PipelineOptions { run: RunOptions { quiet: true }, force: false })
        .unwrap_or_else(|e| panic!("{e}"));
    for f in &out.files {
        let text = std::fs::read_to_string(f).unwrap();
        assert_text_finite(&f.display().to_string(), &text);
    }
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        assert!(!p.file_name().unwrap().to_string_lossy().contains(".tmp"), "temporary file left: {}", p.display());
    }
    (out.reports, dir)
}

// --- run-time faults -------------------------------------------------------------

/// Off the sensor: the point is not measured (`OutsideImage`) and Algorithm 1 predicts
/// it; with exact depths and odometry the prediction is the true feature.
#[test]
fn a_point_leaving_the_image_is_unavailable_and_predicted() {
    // With Z* in L the canonical features bow outwards: x reaches about -490 px while the
    // start and goal features lie in [-100, 261] px.
    let camera = Camera { focal: 800.0, principal_point: [300.0, 700.0], image_size: Some([700.0, 1400.0]) };
    let sc = Scenario { duration: 20.0, depth_in_l: DepthInL::Desired, camera, ..Scenario::default() };
    let s = spec(sc, SensorConfig::default(), LossSchedule::none());
    let (out, rec) = run_named(&s, "exact-ls");
    assert_outcome_sane(&s, &out);
    assert_eq!(out.status, RunStatus::Completed);
    let off: Vec<_> = rec.rows.iter().filter(|r| r.measured.is_none()).collect();
    assert!(off.len() > 20, "no point left the image ({} rows)", off.len());
    let mut predicted = 0;
    for r in &off {
        let truth = r.true_pixel.expect("in front of the camera");
        assert!(!camera.contains(&truth), "k={} point {} is on the sensor but not measured", r.sample, r.point);
        assert_eq!(r.estimate, DepthEstimate::Missing(NoEstimate::NotMeasured));
        if r.source == FeatureSource::Predicted {
            predicted += 1;
            let p = r.predicted.unwrap();
            assert_eq!(r.current, Some(p));
            assert!(p.distance(&truth) < 1e-6, "k={}: predicted {p:?}, true {truth:?}", r.sample);
        }
    }
    assert_eq!(predicted, off.len(), "every off-image point had a previous feature");
    // The exact prediction keeps the closed loop on the trajectory of an unbounded image.
    let unbounded = Scenario { camera: Camera::default(), ..s.scenario.clone() };
    let (reference, _) = run_named(&spec(unbounded, SensorConfig::default(), LossSchedule::none()), "exact-ls");
    assert!((out.final_feature_error_px - reference.final_feature_error_px).abs() < 1e-3);
    assert_csv_finite(&rec);
}

/// Behind the camera: unprojectable, not measured, nothing to predict from; the camera
/// holds still and no estimate is ever possible.
#[test]
fn points_behind_the_camera_are_unavailable_and_the_camera_holds_still() {
    let mut sc = short(2.0);
    // Beyond the landmark (x = 4), looking along +x as at the goal.
    sc.start = [6.0, 0.0, 0.0, sc.goal[3], sc.goal[4], sc.goal[5]];
    let s = spec(sc, SensorConfig { pixel_sigma: 1.0, ..SensorConfig::default() }, LossSchedule::none());
    for name in ["paper-eq24", "kalman"] {
        let (out, rec) = run_named(&s, name);
        assert_outcome_sane(&s, &out);
        assert_eq!(out.status, RunStatus::Completed);
        assert!(out.never_estimated());
        assert_eq!(out.held_still_samples, s.scenario.n_samples() as u64);
        assert_eq!(out.final_feature_error_px, f64::INFINITY);
        for r in &rec.rows {
            assert!(r.true_depth < 0.0);
            assert_eq!((r.true_pixel, r.measured, r.current), (None, None, None));
            assert_eq!(r.source, FeatureSource::Missing);
            assert_eq!(r.screw, [0.0; 6]);
            assert_eq!(r.true_state, rec.rows[0].true_state);
        }
        assert_csv_finite(&rec);
    }
}

/// Records every sample's control status and screw.
#[derive(Default)]
struct ControlLog(Vec<(ControlStatus, [f64; 6], Vec<Option<Unprojectable>>)>);

impl Observer for ControlLog {
    fn observe(&mut self, v: &SampleView<'_>) {
        let mut s = [0.0; 6];
        s.copy_from_slice(v.screw.as_slice());
        self.0.push((v.control, s, v.points.iter().map(|p| p.unprojectable).collect()));
    }
}

/// The image lost from the first sample to the end: no estimate is ever possible, the
/// camera holds still, every output is finite or empty.
#[test]
fn image_lost_from_the_first_sample_to_the_end() {
    let s = spec(
        short(2.0),
        SensorConfig { pixel_sigma: 1.0, ..SensorConfig::default() },
        LossSchedule::total(&[(0.0, 2.0)]),
    );
    for r in Registry::builtin().entries() {
        let (out, rec) = run_named(&s, r.name);
        assert_outcome_sane(&s, &out);
        assert_eq!(out.status, RunStatus::Completed, "{}", r.name);
        assert!(out.never_estimated(), "{}", r.name);
        assert_eq!((out.valid_estimates, out.first_valid_sample), (0, None));
        assert_eq!(out.held_still_samples, 41, "{}", r.name);
        assert!(rec.rows.iter().all(|row| row.image_lost && row.measured.is_none() && row.screw == [0.0; 6]));
        assert!(rec.rows.iter().all(|row| row.source == FeatureSource::Missing));
        assert_csv_finite(&rec);
    }
    // Through the engine and the pipeline: the run says so, and the outputs hold no NaN.
    let text = r#"
name = "lost"
runs = 3
[base.scenario]
duration = 2.0
[base.sensors]
pixel_sigma = 1.0
[base.losses]
start = 0.0
duration = 2.0
[base.estimator]
name = "paper-eq24"
n_pc = 5
[[case]]
name = "lost"
[[case]]
name = "one"
runs = 1
[[figure]]
kind = "depth_time"
file = "depth.svg"
case = "one"
[[figure]]
kind = "depth_mean"
file = "mean.svg"
cases = ["lost"]
[[figure]]
kind = "rmse_time"
file = "rmse.svg"
cases = ["lost"]
[[figure]]
kind = "image_plane"
file = "image.svg"
case = "one"
"#;
    let registry = Registry::builtin();
    let exp = parse(text, &registry).unwrap();
    let block = engine::run_block(&exp, Unit { case: 0, block: 0 }, false).unwrap();
    for m in &block.runs {
        assert!(m.never_estimated && m.completed && !m.success);
        assert_eq!((m.valid, m.invalid, m.held_still_samples), (0, 0, 41));
        assert_eq!(m.convergence_time_s, None);
    }
    let (reports, dir) = pipeline_outputs("lost", text, &registry);
    assert_eq!(reports[0].summary.counts, [0, 0, 0]);
    assert_eq!(reports[0].summary.rmse_m, None);
    let _ = std::fs::remove_dir_all(dir);
}

/// The image lost over the first second only: the camera holds still until it returns,
/// then the task goes on.
#[test]
fn image_lost_from_the_first_sample_then_back() {
    let s = spec(short(3.0), SensorConfig::default(), LossSchedule::total(&[(0.0, 1.0)]));
    let ctx = s.estimator_context().unwrap();
    let mut est = Registry::builtin().build("paper-eq24", defaults(), &ctx).unwrap();
    let mut log = ControlLog::default();
    let out = simulate(&s.clone().check().unwrap(), est.as_mut(), &mut [(&mut log, ObserverMode::Always)]).unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    assert_eq!(out.held_still_samples, 20);
    assert!(out.first_valid_sample.is_some_and(|k| k >= 20));
    for (k, (status, screw, _)) in log.0.iter().enumerate() {
        if k < 20 {
            assert_eq!((*status, *screw), (ControlStatus::HeldStill, [0.0; 6]), "k={k}");
        } else {
            assert_eq!(*status, ControlStatus::NormalEquations, "k={k}");
            assert!(screw.iter().any(|c| *c != 0.0));
        }
    }
}

/// A loss lasting to the end of the run (window end = duration) covers the final sample:
/// every point is predicted to the end, the run completes, and the outputs are finite.
#[test]
fn a_loss_lasting_to_the_end_of_the_run() {
    let s = spec(short(4.0), SensorConfig::default(), LossSchedule::total(&[(2.0, 4.0)]));
    for r in Registry::builtin().entries() {
        let (out, rec) = run_named(&s, r.name);
        assert_outcome_sane(&s, &out);
        assert_eq!(out.status, RunStatus::Completed);
        let last = rec.rows.iter().rev().take(4).collect::<Vec<_>>();
        for row in last {
            assert_eq!(row.sample, 80);
            assert!(row.image_lost && row.measured.is_none(), "{}: final sample measured", r.name);
            assert_eq!(row.source, FeatureSource::Predicted, "{}", r.name);
            // Perfect odometry: the reconstruction error is that of the depth held at the
            // start of the loss.
            let err = row.predicted.unwrap().distance(&row.true_pixel.unwrap());
            let exact = ["paper-eq24", "exact-ls", "focal-refinement", "argmin-ls", "robust-huber"];
            let tolerance = if exact.contains(&r.name) { 1e-6 } else { f64::INFINITY };
            assert!(err < tolerance, "{}: reconstruction error {err} px with perfect odometry", r.name);
        }
        let lost = rec.rows.iter().filter(|row| row.image_lost).count();
        assert_eq!(lost, 41 * 4);
        assert_csv_finite(&rec);
    }
}

/// `sin(theta) = 0` at the start, the goal and along the whole trajectory: the SE(3)
/// plant and the state convention give finite states, and the task converges.
#[test]
fn euler_singularity_in_the_state_is_harmless() {
    let sc = Scenario {
        landmark: vec![[-0.25, -0.25, 3.0], [0.25, -0.25, 3.0], [0.25, 0.25, 3.0], [-0.25, 0.25, 3.0]],
        start: [0.2, -0.1, 0.4, 0.3, 0.0, 0.2],
        goal: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        duration: 20.0,
        ..Scenario::default()
    };
    let s = spec(sc, SensorConfig::default(), LossSchedule::none());
    assert!(vsloss_core::pose::euler_rates(
        &vsloss_core::EulerState::from_array(s.scenario.start),
        &nalgebra::Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    )
    .is_err());
    let (out, rec) = run_named(&s, "paper-eq24");
    assert_outcome_sane(&s, &out);
    assert_eq!(out.status, RunStatus::Completed);
    assert!(out.final_feature_error_px < 0.1, "{}", out.final_feature_error_px);
    let first = &rec.rows[0];
    assert_eq!(first.true_state[4], 0.0);
    assert!((first.true_state[3] - 0.5).abs() < 1e-12, "psi + phi = 0.5 with phi = 0: {:?}", first.true_state);
    assert_eq!(first.true_state[5], 0.0);
    for r in &rec.rows {
        assert!(r.true_state.iter().chain(&r.odometry_state).all(|v| v.is_finite()));
        assert!(r.true_state[4].abs() < 1e-6, "theta = {}", r.true_state[4]);
    }
    assert_csv_finite(&rec);
}

/// Zero camera motion (start = goal, noise-free): the screw is exactly zero and every
/// estimator says "no estimate" (degenerate motion), never a depth.
#[test]
fn zero_camera_motion_gives_no_estimate() {
    let sc =
        Scenario { duration: 2.0, start: Scenario::default().goal, allow_start_at_goal: true, ..Scenario::default() };
    let s = spec(sc, SensorConfig::default(), LossSchedule::none());
    for r in Registry::builtin().entries() {
        let (out, rec) = run_named(&s, r.name);
        assert_outcome_sane(&s, &out);
        assert_eq!(out.status, RunStatus::Completed);
        assert_eq!(out.final_feature_error_px, 0.0);
        assert!(out.never_estimated(), "{}: {out:?}", r.name);
        assert_eq!(out.invalid_estimates, 0);
        assert!(out.estimator.rejected_degenerate > 0, "{}", r.name);
        for row in &rec.rows {
            assert_eq!(row.screw, [0.0; 6]);
            assert!(
                matches!(row.estimate, DepthEstimate::Missing(NoEstimate::DegenerateMotion | NoEstimate::TooFewFrames)),
                "{}: {:?}",
                r.name,
                row.estimate
            );
            assert_eq!(row.held_depth, None);
            assert_eq!(row.depth_in_l, Some(2.0), "the desired depth until an estimate exists");
        }
        assert_csv_finite(&rec);
    }
}

/// A deliberately broken estimator: NaN, negative, infinite and zero depths, and a NaN
/// variance, in a fixed pattern; it counts what it produced.
struct Broken {
    produced_invalid: u64,
}

impl Broken {
    fn answer(k: usize, i: usize) -> DepthEstimate {
        match (k + i) % 6 {
            0 => DepthEstimate::valid(f64::NAN),
            1 => DepthEstimate::valid(-1.0),
            2 => DepthEstimate::valid(f64::INFINITY),
            3 => DepthEstimate::valid(0.0),
            4 => DepthEstimate::Valid { depth: 2.5, variance: Some(f64::NAN) },
            _ => DepthEstimate::Valid { depth: 2.5, variance: Some(0.01) },
        }
    }
}

impl DepthEstimator for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn update(&mut self, o: &Observation<'_>, out: &mut [DepthEstimate]) {
        for (i, e) in out.iter_mut().enumerate() {
            *e = Self::answer(o.sample, i);
            if e.sanitized() != *e {
                self.produced_invalid += 1;
            }
        }
    }
}

#[derive(Debug, Clone, Default, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
struct BrokenParams {}

impl EstimatorParams for BrokenParams {
    const NAME: &'static str = "broken";
    const SUMMARY: &'static str = "test";
    type Estimator = Broken;
    fn validate(&self) -> Result<(), EstimatorError> {
        Ok(())
    }
    fn build(_: &Checked<Self>, _: &EstimatorContext) -> Result<Broken, EstimatorError> {
        Ok(Broken { produced_invalid: 0 })
    }
}

#[test]
fn non_finite_or_negative_depths_are_counted_as_invalid_and_never_reach_l() {
    let s = spec(short(3.0), SensorConfig { pixel_sigma: 0.5, ..SensorConfig::default() }, LossSchedule::none());
    let mut est = Broken { produced_invalid: 0 };
    let (out, rec) = run_with(&s, &mut est);
    assert_outcome_sane(&s, &out);
    assert_eq!(out.status, RunStatus::Completed);
    let n = 61 * 4;
    let pattern = (0..61).flat_map(|k| (0..4).map(move |i| (k, i)));
    let expected = pattern.filter(|&(k, i)| Broken::answer(k, i).sanitized() != Broken::answer(k, i)).count();
    assert_eq!((est.produced_invalid, expected), (204, 204), "5 of 6 answers are invalid");
    assert_eq!(out.invalid_estimates, est.produced_invalid);
    assert_eq!(out.valid_estimates, n as u64 - est.produced_invalid);
    for r in &rec.rows {
        match Broken::answer(r.sample, r.point).sanitized() {
            DepthEstimate::Missing(NoEstimate::Invalid) => {
                assert_eq!(r.estimate, DepthEstimate::Missing(NoEstimate::Invalid));
                // The held depth is the previous one propagated, never the bad value.
                assert!(r.held_depth.is_none_or(|z| z.is_finite() && z > 0.0));
            }
            valid => assert_eq!(r.estimate, valid),
        }
        let z = r.depth_in_l.unwrap();
        assert!(z.is_finite() && z > 0.0, "depth in L {z}");
    }
    let csv = assert_csv_finite(&rec);
    assert_eq!(csv.matches(",invalid,").count() as u64, out.invalid_estimates);

    // Through the engine: counted per run and reported in the summary.
    let mut registry = Registry::builtin();
    registry.register::<BrokenParams>();
    let text = "name = \"broken\"\nruns = 2\n[base.scenario]\nduration = 3.0\n[base.estimator]\nname = \"broken\"\n";
    let exp = parse(text, &registry).unwrap();
    let block = engine::run_block(&exp, Unit { case: 0, block: 0 }, false).unwrap();
    for m in &block.runs {
        assert_eq!(m.invalid, est.produced_invalid);
        assert_eq!(m.valid, out.valid_estimates);
    }
    let (reports, dir) = pipeline_outputs("broken", text, &registry);
    assert_eq!(reports[0].summary.counts[2], 2 * est.produced_invalid);
    assert!(reports[0].summary.invalid_fraction.is_some_and(|f| f > 0.8));
    let _ = std::fs::remove_dir_all(dir);
}

/// Fewer than three points available (two hidden from the first sample): `L` is
/// rank-deficient and the camera holds still, with an exactly zero screw.
#[test]
fn fewer_than_three_points_hold_still() {
    let losses = LossSchedule { windows: vec![LossWindow { start: 0.0, end: 1.0, points: Some(vec![0, 1]) }] };
    let s =
        spec(short(2.0), SensorConfig { pixel_sigma: 1.0, odometry_sigma: 0.05, ..SensorConfig::default() }, losses);
    let ctx = s.estimator_context().unwrap();
    let mut est = Registry::builtin().build("exact-ls", defaults(), &ctx).unwrap();
    let mut log = ControlLog::default();
    let out = simulate(&s.clone().check().unwrap(), est.as_mut(), &mut [(&mut log, ObserverMode::Always)]).unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    assert_eq!(out.held_still_samples, 20);
    for (k, (status, screw, _)) in log.0.iter().enumerate().take(20) {
        assert_eq!(*status, ControlStatus::HeldStill, "k={k}");
        assert_eq!(*screw, [0.0; 6], "k={k}");
    }
    assert!(log.0[20..].iter().all(|(st, s, _)| *st != ControlStatus::HeldStill && s.iter().all(|c| c.is_finite())));
    let (_, rec) = run_named(&s, "exact-ls");
    let first = rec.rows[0].true_state;
    assert!(rec.rows.iter().filter(|r| r.sample < 20).all(|r| r.true_state == first), "the camera moved");
    assert_csv_finite(&rec);
}

fn unstable() -> Scenario {
    // lambda T_e = 2.2 > 2: the discrete loop amplifies the feature error 1.2 times a step.
    let g = Scenario::default().goal;
    Scenario {
        duration: 4.0,
        gain: 44.0,
        depth_in_l: DepthInL::True,
        divergence_px: 2000.0,
        start: [g[0], g[1] + 0.05, g[2], g[3], g[4], g[5]],
        ..Scenario::default()
    }
}

/// An exploding feature error: the run is stopped and marked diverged at the sample
/// where the error crossed the threshold; the other cases of the sweep carry on.
#[test]
fn a_diverging_run_is_stopped_and_marked_and_the_sweep_carries_on() {
    let s = spec(unstable(), SensorConfig::default(), LossSchedule::none());
    let (out, rec) = run_named(&s, "exact-ls");
    assert_outcome_sane(&s, &out);
    let RunStatus::Diverged { sample } = out.status else { panic!("{out:?}") };
    assert_eq!(out.samples, sample + 1);
    assert!(!out.succeeded(1.0));
    let worst = |k: usize| {
        rec.rows
            .iter()
            .filter(|r| r.sample == k)
            .map(|r| r.current.unwrap().distance(&s.scenario.goal().unwrap().features[r.point]))
            .fold(0.0, f64::max)
    };
    assert!(worst(sample) > 2000.0 && worst(sample - 1) <= 2000.0);
    assert!(worst(sample - 1) > 10.0 * worst(0), "the error grew");
    assert_csv_finite(&rec);

    let text = r#"
name = "sweep"
runs = 3
[base.scenario]
duration = 4.0
[base.sensors]
pixel_sigma = 0.5
[base.estimator]
name = "paper-eq24"
n_pc = 5
[[case]]
name = "unstable"
sensors = { pixel_sigma = 0.0 }
scenario = { gain = 44.0, depth_in_l = "true", divergence_px = 2000.0, start = [2.0, 0.05, 0.0, "pi/2", "pi/2", "pi/2"] }
[[case]]
name = "stable"
[[case]]
name = "unstable-one"
runs = 1
scenario = { gain = 44.0, depth_in_l = "true", divergence_px = 2000.0, start = [2.0, 0.05, 0.0, "pi/2", "pi/2", "pi/2"] }
[[figure]]
kind = "depth_mean"
file = "mean.svg"
cases = ["unstable", "stable"]
[[figure]]
kind = "rmse_time"
file = "rmse.svg"
cases = ["unstable", "stable"]
[[figure]]
kind = "depth_time"
file = "depth.svg"
case = "unstable-one"
[[figure]]
kind = "trajectory3d"
file = "traj.svg"
case = "unstable-one"
"#;
    let (reports, dir) = pipeline_outputs("sweep", text, &Registry::builtin());
    assert_eq!((reports[0].summary.runs, reports[0].summary.diverged), (3, 3));
    assert_eq!(reports[0].summary.success_rate, 0.0);
    assert_eq!((reports[1].summary.runs, reports[1].summary.diverged), (3, 0));
    // Diverged runs stop early: their last samples are not counted.
    let last = reports[0].series.iter().map(|r| r.sample).max().unwrap();
    assert!(last < 80, "{last}");
    let _ = std::fs::remove_dir_all(dir);
}

// --- input -----------------------------------------------------------------------

fn vsloss(args: &[&str], cwd: &Path) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vsloss")).args(args).current_dir(cwd).output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn wrong_types_and_unknown_keys_exit_2_with_file_line_column_and_write_nothing() {
    let dir = tmp("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("sampling_period = \"fast\"", "base.scenario.sampling_period", "4:19"),
        ("sampling_rate = 0.05", "base.scenario.sampling_rate", "4:17"),
        ("landmark = [[4.0, 0.0, 0.0], [4.0, 0.1, 0.0]]", "base.scenario.landmark", "4:12"),
        ("duration = 2.01", "base.scenario.duration", "4:12"),
    ];
    for (line, key, at) in cases {
        let text = format!("name = \"c\"\nruns = 1\n[base.scenario]\n{line}\n[base.estimator]\nname = \"exact-ls\"\n");
        std::fs::write(dir.join("c.toml"), text).unwrap();
        let (code, err) = vsloss(&["run", "c.toml", "--out", "out", "-q"], &dir);
        assert_eq!(code, 2, "{line}: {err}");
        assert!(err.contains(&format!("c.toml:{at}:")), "{line}: {err}");
        assert!(err.contains(key), "{line}: {err}");
        assert!(!dir.join("out").exists(), "{line}: an output directory was created");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resource_limits_and_summary_point_are_checked() {
    let registry = Registry::builtin();
    let base = "name = \"t\"\n[base.estimator]\nname = \"exact-ls\"\n";
    let err = parse(&format!("summary_point = 4\n{base}"), &registry).unwrap_err();
    assert_eq!((err.key.as_str(), err.location), ("summary_point", Some((1, 17))));
    assert!(err.reason.contains("4 landmark points"), "{err}");
    let err = parse(&format!("runs = 100000000000\n{base}"), &registry).unwrap_err();
    assert_eq!(err.key, "runs");
    let err = parse(&format!("rmse_window = [30.0, 40.0]\n{base}"), &registry).unwrap_err();
    assert_eq!(err.key, "rmse_window");
    let err = parse(&format!("{base}[base.scenario]\nduration = 100000.0\n"), &registry).unwrap_err();
    assert_eq!((err.key.as_str(), err.location), ("base.scenario.duration", Some((5, 12))));
    assert!(err.reason.contains("point-samples"), "{err}");
    let grid = "[grid]\n\"sensors.pixel_sigma\" = [0,1,2,3,4,5,6,7,8,9,10]\n\"sensors.odometry_sigma\" = [0,1,2,3,4,5,6,7,8,9]\n\"scenario.gain\" = [1,2,3,4,5,6,7,8,9,10]\n\"sensors.focal_error\" = [0,1,2,3,4,5,6,7,8,9]\n";
    let Err(err) = parse(&format!("{base}{grid}"), &registry) else { panic!("11 000 cases accepted") };
    assert_eq!(err.key, "grid");
    assert!(err.reason.contains("10000"), "{err}");
}

/// One invalid line: where it goes, what it says, and the key the error must name.
#[derive(Debug, Clone)]
struct Invalid {
    section: &'static str,
    line: String,
    key: &'static str,
}

fn invalid_lines() -> impl Strategy<Value = Invalid> {
    let num = |lo: f64, hi: f64| lo..hi;
    let inv = |section: &'static str, key: &'static str, line: String| Invalid { section, line, key };
    prop_oneof![
        prop::sample::select(vec!["0.0", "-0.05", "nan", "inf", "\"fast\"", "[0.05]"]).prop_map(move |v| inv(
            "scenario",
            "scenario.sampling_period",
            format!("sampling_period = {v}")
        )),
        num(0.001, 0.049).prop_map(move |d| inv("scenario", "scenario.duration", format!("duration = {}", 2.0 + d))),
        prop::sample::select(vec!["-1.0", "0.0", "nan", "-inf", "true"]).prop_map(move |v| inv(
            "scenario",
            "scenario.duration",
            format!("duration = {v}")
        )),
        prop::sample::select(vec!["0.0", "-0.5", "nan", "\"x\""]).prop_map(move |v| inv(
            "scenario",
            "scenario.gain",
            format!("gain = {v}")
        )),
        prop::sample::select(vec!["0.0", "-1.0", "inf"]).prop_map(move |v| inv(
            "scenario",
            "scenario.divergence_px",
            format!("divergence_px = {v}")
        )),
        (num(3.0, 5.0), num(-0.5, 0.5)).prop_map(move |(x, y)| inv(
            "scenario",
            "scenario.landmark",
            format!("landmark = [[{x}, {y}, 0.0], [{x}, {}, 0.1]]", y + 0.2)
        )),
        (num(3.0, 5.0), num(-0.5, 0.5)).prop_map(move |(x, y)| inv(
            "scenario",
            "scenario.landmark[2]",
            format!("landmark = [[{x}, {y}, 0.0], [{x}, {}, 0.1], [{x}, {y}, 0.0]]", y + 0.2)
        )),
        Just(inv(
            "scenario",
            "scenario.landmark[1]",
            "landmark = [[4.0, 0.0, 0.0], [4.0, nan, 0.0], [4.0, 0.2, 0.2]]".into()
        )),
        Just(inv(
            "scenario",
            "scenario.goal",
            "goal = [0, 1, 1, \"pi/4\", \"pi/2\", \"pi/4\"]\nstart = [0, 1, 1, \"pi/4\", \"pi/2\", \"pi/4\"]".into()
        )),
        prop::sample::select(vec!["[0, 1, 1]", "[0, 1, 1, \"pi/4\", \"tau\", 0]", "[0, 1, 1, 0, 0, nan]", "\"here\""])
            .prop_map(move |v| inv("scenario", "scenario.start", format!("start = {v}"))),
        prop::sample::select(vec!["0.0", "-800.0", "nan", "\"f\""]).prop_map(move |v| inv(
            "scenario",
            "scenario.camera.focal",
            format!("camera = {{ focal = {v} }}")
        )),
        Just(inv("scenario", "scenario.camera.image_size", "camera = { image_size = [0.0, 480.0] }".into())),
        Just(inv(
            "scenario",
            "scenario.goal",
            "camera = { image_size = [10.0, 10.0] }\ngoal = [2.0, 0.0, 0.0, \"pi/2\", \"pi/2\", \"pi/2\"]".into()
        )),
        prop::sample::select(vec!["\"bogus\"", "1"]).prop_map(move |v| inv(
            "scenario",
            "scenario.depth_in_l",
            format!("depth_in_l = {v}")
        )),
        Just(inv("scenario", "scenario.speed", "speed = 1.0".into())),
        (
            prop::sample::select(vec!["pixel_sigma", "odometry_sigma", "odometry_bias_sigma", "outlier_half_width"]),
            num(-10.0, -0.001)
        )
            .prop_map(move |(k, v)| Invalid { section: "sensors", line: format!("{k} = {v}"), key: k }),
        prop::sample::select(vec!["-0.95", "10.0", "nan"]).prop_map(move |v| inv(
            "sensors",
            "sensors.focal_error",
            format!("focal_error = {v}")
        )),
        prop::sample::select(vec!["1.5", "-0.1", "nan"]).prop_map(move |v| inv(
            "sensors",
            "sensors.outlier_probability",
            format!("outlier_probability = {v}")
        )),
        Just(inv("sensors", "sensors.pixel_noise", "pixel_noise = 1.0".into())),
        num(2.01, 50.0).prop_map(move |e| inv(
            "losses",
            "losses.windows[0].end",
            format!("windows = [{{ start = 1.0, end = {e} }}]")
        )),
        prop::sample::select(vec![
            "[{ start = -1.0, end = 1.0 }]",
            "[{ start = 1.5, end = 1.0 }]",
            "[{ start = nan, end = 1.0 }]"
        ])
        .prop_map(move |v| inv("losses", "losses.windows[0]", format!("windows = {v}"))),
        (4usize..100).prop_map(move |p| inv(
            "losses",
            "losses.windows[0].points",
            format!("windows = [{{ start = 0.5, end = 1.0, points = [{p}] }}]")
        )),
        Just(inv("losses", "losses.windows.stop", "windows = [{ start = 0.5, stop = 1.0 }]".into())),
        Just(inv("losses", "losses.duration", "start = 1.0\nduration = -0.5".into())),
        prop::sample::select(vec!["0", "-3", "1.5", "\"ten\""]).prop_map(move |v| inv(
            "estimator",
            "estimator.n_pc",
            format!("n_pc = {v}")
        )),
        Just(inv("estimator", "estimator.window", "window = 3".into())),
        Just(inv("estimator", "estimator.name", "name = \"nope\"".into())),
        prop::sample::select(vec!["0", "-1", "\"many\""]).prop_map(move |v| inv("top", "runs", format!("runs = {v}"))),
        prop::sample::select(vec!["-1", "\"s\"", "1.5"]).prop_map(move |v| inv("top", "seed", format!("seed = {v}"))),
        (4usize..1000).prop_map(move |p| inv("top", "summary_point", format!("summary_point = {p}"))),
        Just(inv("top", "rmse_window", "rmse_window = [3.0, 1.0]".into())),
        Just(inv("top", "colour", "colour = \"red\"".into())),
    ]
}

/// A valid experiment with `bad` placed in its section; returns the text and the
/// 1-based line of `bad`'s first key.
fn invalid_experiment(bad: &Invalid, pixel_sigma: f64, estimator: &str) -> (String, usize) {
    let mut lines: Vec<String> = vec!["name = \"p\"".into()];
    if !bad.line.starts_with("runs =") {
        lines.push("runs = 2".into());
    }
    let mut at = 0;
    let push = |lines: &mut Vec<String>, section: &str, body: Vec<String>| {
        if !section.is_empty() {
            lines.push(section.to_string());
        }
        lines.extend(body);
    };
    if bad.section == "top" {
        at = lines.len() + 1;
        lines.push(bad.line.clone());
    }
    let est_name = if bad.key == "estimator.name" { None } else { Some(format!("name = \"{estimator}\"")) };
    for (section, header, mut body) in [
        ("scenario", "[base.scenario]", vec!["duration = 2.0".to_string()]),
        ("sensors", "[base.sensors]", vec![format!("pixel_sigma = {pixel_sigma}")]),
        ("losses", "[base.losses]", vec![]),
        ("estimator", "[base.estimator]", est_name.into_iter().collect()),
    ] {
        if bad.section == section {
            let keys: Vec<&str> = bad.line.lines().filter_map(|l| l.split_once(" =").map(|(k, _)| k)).collect();
            body.retain(|l| !keys.iter().any(|k| l.starts_with(&format!("{k} ="))));
            at = lines.len() + 2 + body.len();
            body.push(bad.line.clone());
        }
        push(&mut lines, header, body);
    }
    (lines.join("\n") + "\n", at)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, failure_persistence: None, ..ProptestConfig::default() })]

    /// Random invalid configurations: an error naming the file, the line and column of
    /// the offending key and the key itself, never a panic.
    #[test]
    fn invalid_configurations_give_located_errors(bad in invalid_lines(), sigma in 0.0f64..3.0, est in 0usize..2) {
        let estimator = if bad.section == "estimator" { "paper-eq24" } else { ["exact-ls", "paper-eq24"][est] };
        let (text, at) = invalid_experiment(&bad, sigma, estimator);
        let registry = Registry::builtin();
        let result = catch_unwind(AssertUnwindSafe(|| parse(&text, &registry)));
        let Ok(result) = result else { panic!("the parser panicked on:\n{text}") };
        let err = match result {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e,
        };
        let shown = err.to_string();
        prop_assert!(err.key.ends_with(bad.key), "key `{}` for `{}`: {shown}\n{text}", err.key, bad.key);
        // Deduced keys (start = goal, image too small for s*) are located where written,
        // or unlocated when the value is a default.
        let (line, col) = err.location.unwrap_or_else(|| panic!("no location: {shown}\n{text}"));
        let last = bad.key.rsplit('.').next().unwrap_or("").split('[').next().unwrap_or("");
        let offset = bad.line.lines().position(|l| l.starts_with(last)).unwrap_or(0);
        let written = bad.line.lines().nth(offset).unwrap_or("");
        prop_assert_eq!(line, at + offset, "{}\n{}", shown, text);
        prop_assert!(col >= 1 && col <= written.chars().count(), "{}", shown);
        prop_assert!(shown.starts_with(&format!("x.toml:{line}:{col}: `")), "{}", shown);
        prop_assert!(err.reason.len() > 8, "{}", shown);
    }
}

// --- random valid scenarios ------------------------------------------------------

#[derive(Debug, Clone)]
struct Random {
    landmark: Vec<[f64; 3]>,
    start: [f64; 6],
    depth_in_l: DepthInL,
    gain: f64,
    bounded: bool,
    sensors: SensorConfig,
    windows: Vec<(f64, f64, Option<Vec<usize>>)>,
    seed: u64,
}

fn random_scenarios() -> impl Strategy<Value = Random> {
    use std::f64::consts::FRAC_PI_2;
    let point = (3.5f64..5.0, -0.6f64..0.6, -0.6f64..0.6).prop_map(|(x, y, z)| [x, y, z]);
    let window = (0.0f64..2.0, 0.05f64..2.0, prop::option::of(prop::collection::vec(0usize..3, 1..3)))
        .prop_map(|(s, d, p)| (s, (s + d).min(2.0), p));
    (
        prop::collection::vec(point, 3..6),
        (-1.0f64..0.5, -1.0f64..1.0, -1.0f64..1.0, -0.5f64..0.5, -0.5f64..0.5, -0.5f64..0.5),
        prop::sample::select(vec![DepthInL::True, DepthInL::Estimated, DepthInL::Desired, DepthInL::Mean]),
        0.2f64..2.0,
        any::<bool>(),
        (0.0f64..3.0, 0.0f64..0.1, 0.0f64..0.05, -0.05f64..0.05, prop::sample::select(vec![0.0, 0.0, 0.05])),
        prop::collection::vec(window, 0..3),
        any::<u64>(),
    )
        .prop_map(move |(landmark, d, depth_in_l, gain, bounded, (ps, os, bs, fe, op), windows, seed)| Random {
            landmark,
            start: [2.0 + d.0, d.1, d.2, FRAC_PI_2 + d.3, FRAC_PI_2 + d.4, FRAC_PI_2 + d.5],
            depth_in_l,
            gain,
            bounded,
            sensors: SensorConfig {
                pixel_sigma: ps,
                odometry_sigma: os,
                odometry_bias_sigma: bs,
                focal_error: fe,
                outlier_probability: op,
                ..SensorConfig::default()
            },
            windows,
            seed,
        })
}

fn random_spec(r: &Random) -> Option<RunSpec> {
    let camera = if r.bounded {
        Camera { focal: 800.0, principal_point: [800.0, 800.0], image_size: Some([1600.0, 1600.0]) }
    } else {
        Camera::default()
    };
    let scenario = Scenario {
        landmark: r.landmark.clone(),
        start: r.start,
        duration: 2.0,
        depth_in_l: r.depth_in_l,
        gain: r.gain,
        camera,
        ..Scenario::default()
    };
    let losses = LossSchedule {
        windows: r.windows.iter().map(|(s, e, p)| LossWindow { start: *s, end: *e, points: p.clone() }).collect(),
    };
    let spec = RunSpec { scenario, sensors: r.sensors, losses, seed: r.seed, run: r.seed % 7 };
    // Random landmarks may be (nearly) coincident: those are rejected by validation,
    // which is tested elsewhere.
    spec.validate().ok().map(|_| spec)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// Random valid scenarios (poses, landmarks, noise, outliers, loss windows), every
    /// built-in estimator: no panic, and every output value finite or explicitly missing.
    #[test]
    fn random_valid_scenarios_run_with_every_estimator(r in random_scenarios()) {
        let s = random_spec(&r);
        prop_assume!(s.is_some(), "coincident random landmark points");
        let Some(s) = s else { return Ok(()) };
        for reg in Registry::builtin().entries() {
            let ctx = s.estimator_context().unwrap();
            let mut est = reg.check(defaults()).and_then(|c| c.build(&ctx)).unwrap();
            let checked = s.clone().check().unwrap();
            let run = catch_unwind(AssertUnwindSafe(|| {
                let mut rec = RunRecorder::default();
                simulate(&checked, est.as_mut(), &mut [(&mut rec, ObserverMode::Always)]).map(|o| (o, rec))
            }));
            let Ok(run) = run else { panic!("{} panicked on {r:?}", reg.name) };
            let (out, rec) = run.unwrap_or_else(|e| panic!("{}: {e}", reg.name));
            assert_outcome_sane(&s, &out);
            for row in &rec.rows {
                for px in [row.true_pixel, row.measured, row.predicted, row.current].into_iter().flatten() {
                    prop_assert!(px.x.is_finite() && px.y.is_finite());
                }
                prop_assert!(row.held_depth.is_none_or(|z| z.is_finite() && z > 0.0));
                prop_assert!(row.depth_in_l.is_none_or(|z| z.is_finite()));
                prop_assert_eq!(row.estimate, row.estimate.sanitized());
                prop_assert!(row.screw.iter().all(|c| c.is_finite()));
            }
            assert_csv_finite(&rec);
        }
    }
}

// --- the fuzz target's stand-in --------------------------------------------------

fn shipped_experiments() -> Vec<(PathBuf, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut v: Vec<(PathBuf, String)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml") && !p.ends_with("Cargo.toml"))
        .map(|p| {
            let t = std::fs::read_to_string(&p).unwrap();
            (p, t)
        })
        .collect();
    v.sort();
    assert!(v.len() >= 3);
    v
}

const REPLACEMENTS: &[&str] = &[
    "-1",
    "0",
    "0.0",
    "1e309",
    "-1e-320",
    "nan",
    "-inf",
    "\"x\"",
    "[]",
    "{}",
    "99999999999999999999",
    "\"pi/0\"",
    "true",
    "[[1, 2, 3]]",
    "{ a = 1 }",
    "é",
    "\"\u{0}\"",
];

fn mutate(rng: &mut ChaCha8Rng, text: &str, keys: &[String]) -> (String, String) {
    let mut out = text.to_string();
    let mut what = Vec::new();
    for _ in 0..rng.random_range(1..4) {
        let lines: Vec<&str> = out.lines().collect();
        let n = lines.len().max(1);
        let li = rng.random_range(0..n);
        let kind = rng.random_range(0..8);
        let next = match kind {
            0 => {
                let mut bytes = out.clone().into_bytes();
                if !bytes.is_empty() {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= rng.random_range(1..=255u8);
                }
                what.push("byte flip");
                String::from_utf8_lossy(&bytes).into_owned()
            }
            1 => {
                let mut cut = rng.random_range(0..=out.len());
                while !out.is_char_boundary(cut) {
                    cut -= 1;
                }
                what.push("truncation");
                out[..cut].to_string()
            }
            2 => {
                what.push("line deletion");
                lines.iter().enumerate().filter(|(i, _)| *i != li).map(|(_, l)| *l).collect::<Vec<_>>().join("\n")
            }
            3 => {
                what.push("line duplication");
                let mut v = lines.clone();
                if let Some(l) = lines.get(li) {
                    v.insert(li, l);
                }
                v.join("\n")
            }
            4 => {
                what.push("key rename");
                let k = &keys[rng.random_range(0..keys.len())];
                let other = &keys[rng.random_range(0..keys.len())];
                let new = if rng.random_bool(0.5) { format!("{k}x") } else { other.clone() };
                out.replacen(&format!("{k} ="), &format!("{new} ="), 1)
            }
            5 => {
                what.push("value replacement");
                let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
                if let Some(l) = v.get_mut(li) {
                    if let Some(eq) = l.find('=') {
                        let r = REPLACEMENTS[rng.random_range(0..REPLACEMENTS.len())];
                        *l = format!("{}= {r}", &l[..eq]);
                    }
                }
                v.join("\n")
            }
            6 => {
                what.push("line swap");
                let mut v = lines.clone();
                let lj = rng.random_range(0..n);
                if li < v.len() && lj < v.len() {
                    v.swap(li, lj);
                }
                v.join("\n")
            }
            _ => {
                what.push("junk insertion");
                let junk = ["[[", "]]", "=", "\"", "{", "}", "[base]\n", "[[case]]\n", "\n[grid]\n", ",", "'''", "#"];
                let mut at = rng.random_range(0..=out.len());
                while !out.is_char_boundary(at) {
                    at -= 1;
                }
                let j = junk[rng.random_range(0..junk.len())];
                format!("{}{j}{}", &out[..at], &out[at..])
            }
        };
        out = next;
    }
    (out, what.join(", "))
}

/// The stable stand-in for `experiments/fuzz/fuzz_targets/config_parser.rs`: seeded
/// mutations of every shipped experiment file (byte flips, truncations, line deletions,
/// duplications and swaps, key renames, value replacements, junk) fed to the same entry
/// point. Never a panic; every error names the file and, when located, a line of it.
#[test]
fn mutated_shipped_experiment_files_never_panic_the_parser() {
    let registry = Registry::builtin();
    let mut panics = Vec::new();
    let (mut accepted, mut rejected) = (0, 0);
    for (path, text) in shipped_experiments() {
        let mut keys: Vec<String> = text
            .lines()
            .filter_map(|l| l.split_once(" =").map(|(k, _)| k.trim().to_string()))
            .filter(|k| !k.is_empty() && !k.starts_with('#') && !k.contains(' '))
            .collect();
        keys.sort();
        keys.dedup();
        let mut rng = ChaCha8Rng::seed_from_u64(config::fnv1a(path.to_string_lossy().as_bytes()));
        for i in 0..400 {
            let (mutated, what) = mutate(&mut rng, &text, &keys);
            match catch_unwind(AssertUnwindSafe(|| config::parse(&path, &mutated, &registry))) {
                Err(_) => panics.push(format!("{} mutation {i} ({what})", path.display())),
                Ok(Ok(_)) => accepted += 1,
                Ok(Err(e)) => {
                    rejected += 1;
                    assert_eq!(e.file, path);
                    if let Some((line, col)) = e.location {
                        let n_lines = mutated.lines().count().max(1);
                        assert!(line >= 1 && line <= n_lines + 1 && col >= 1, "{e}");
                    }
                    assert!(!e.reason.is_empty());
                }
            }
        }
    }
    assert!(panics.is_empty(), "the parser panicked: {panics:#?}");
    assert!(rejected > 100 && accepted > 0, "accepted {accepted}, rejected {rejected}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    /// Arbitrary text, and arbitrary text after a valid prefix: an error or a valid
    /// experiment, never a panic.
    #[test]
    fn arbitrary_text_never_panics_the_parser(s in "\\PC{0,300}", prefix in any::<bool>()) {
        let registry = Registry::builtin();
        let text = if prefix { format!("name = \"t\"\n[base.estimator]\nname = \"exact-ls\"\n{s}") } else { s };
        let r = catch_unwind(AssertUnwindSafe(|| parse(&text, &registry)));
        prop_assert!(r.is_ok(), "panicked on {:?}", text);
    }
}

// --- issue 12: reliability, second round -------------------------------------------

const FAST: &str =
    "name = \"t\"\nruns = 2\n[base.scenario]\nduration = 1.0\n[base.estimator]\nname = \"paper-eq24\"\nn_pc = 5\n";

fn config_error(text: &str) -> ConfigError {
    parse(text, &Registry::builtin()).map(|_| ()).expect_err("the configuration must be refused")
}

/// Item 1: the triggers of the SVD hang are refused with located errors, and the SVD
/// fallback itself returns (holding still) on overflowing features, so a run that gets
/// such features anyway ends as diverged.
#[test]
fn issue12_1_overflowing_features_are_refused_and_the_svd_fallback_ends() {
    for (extra, key, line) in [
        ("[base.sensors]\npixel_sigma = 1e170\n", "base.sensors.pixel_sigma", 9),
        (
            "[base.sensors]\noutlier_half_width = 1e300\noutlier_probability = 0.5\n",
            "base.sensors.outlier_half_width",
            9,
        ),
        ("[base.scenario.camera]\nfocal = 1e-160\n", "base.scenario.camera.focal", 9),
    ] {
        let err = config_error(&format!("{FAST}{extra}"));
        assert_eq!(err.key, key, "{err}");
        assert_eq!(err.location.map(|l| l.0), Some(line), "{err}");
    }
    let law = vsloss_core::ibvs::IbvsLaw { gain: 0.5, mean_interaction: false };
    let huge = |x: f64| vsloss_core::ibvs::ControlPoint { s: [x, -x], s_star: [0.1, 0.1], z: 1.0, z_star: 1.0 };
    let out = law.control_svd(&[huge(1e160), huge(2e160), huge(-3e160)]);
    assert_eq!(out.status, ControlStatus::HeldStill);
    assert_eq!(out.screw, nalgebra::Vector6::zeros());
    // Past validation (the core API), the same noise ends the run as diverged.
    let sensors = SensorConfig { pixel_sigma: 1e170, ..SensorConfig::default() };
    let s = spec(Scenario { duration: 0.15, ..short(0.15) }, sensors, LossSchedule::default());
    let (out, _) = run_named(&s, "paper-eq24");
    assert!(matches!(out.status, RunStatus::Diverged { .. }), "{:?}", out.status);
}

/// Item 19: a huge gain overflows the pose; the run is diverged, at the last finite pose.
#[test]
fn issue12_19_a_non_finite_camera_state_is_a_divergence() {
    let s = spec(Scenario { gain: 1e300, ..short(1.0) }, SensorConfig::default(), LossSchedule::default());
    let (out, rec) = run_named(&s, "paper-eq24");
    assert!(matches!(out.status, RunStatus::Diverged { .. }), "{:?}", out.status);
    assert_csv_finite(&rec);
    let err = config_error(&FAST.replace("duration = 1.0", "duration = 1.0\ngain = 1e300"));
    assert_eq!(err.key, "base.scenario.gain", "{err}");
}

/// Item 3: shard ranges are computed without overflow and tile the units.
#[test]
fn issue12_3_shard_ranges_never_overflow_and_tile_the_units() {
    assert_eq!(engine::shard_range(10, 1229782938247303441, 1229782938247303442), 9..10);
    assert_eq!(engine::shard_range(10, usize::MAX - 1, usize::MAX), 9..10);
    assert_eq!(engine::shard_range(10, 0, usize::MAX), 0..0);
    for count in [1usize, 3, 7, 10, 11, 20] {
        let mut next = 0;
        for i in 0..count {
            let r = engine::shard_range(10, i, count);
            assert_eq!(r.start, next, "shard {i}/{count}");
            next = r.end;
        }
        assert_eq!(next, 10, "{count} shards");
    }
}

/// Item 6: everything that changes a result byte is in the hash; a run of seed 43 into a
/// seed-42 result directory is refused.
#[test]
fn issue12_6_seed_runs_and_names_are_in_the_configuration_hash() {
    let reg = Registry::builtin();
    let h = |t: &str| parse(t, &reg).unwrap().hash;
    let base = h(FAST);
    assert_ne!(base, h(&FAST.replace("runs = 2", "runs = 2\nseed = 43")));
    assert_ne!(base, h(&FAST.replace("runs = 2", "runs = 3")));
    assert_ne!(h(&format!("{FAST}[[case]]\nname = \"a\"\n")), h(&format!("{FAST}[[case]]\nname = \"b\"\n")));
    assert_ne!(
        h(&format!("{FAST}[[case]]\nname = \"a\"\n")),
        h(&format!("{FAST}[[case]]\nname = \"a\"\nlabel = \"other\"\n"))
    );
    let dir = tmp("seed");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("s42.toml"), FAST.replace("runs = 2", "runs = 2\nseed = 42")).unwrap();
    std::fs::write(dir.join("s43.toml"), FAST.replace("runs = 2", "runs = 2\nseed = 43")).unwrap();
    assert_eq!(vsloss(&["-q", "run", "s42.toml", "--out", "o"], &dir).0, 0);
    let (code, err) = vsloss(&["-q", "run", "s43.toml", "--out", "o"], &dir);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("different configuration"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Item 7: a second writer into a locked output directory is refused at once.
#[test]
fn issue12_7_a_second_writer_into_one_output_directory_is_refused() {
    let reg = Registry::builtin();
    let exp = parse(FAST, &reg).unwrap();
    let dir = tmp("lock");
    let held = vsloss_experiments::output::OutputLock::acquire(&dir).unwrap();
    let dest = Destinations { out_dir: dir.clone(), figures_dir: dir.clone() };
    let opts = PipelineOptions { run: RunOptions { quiet: true }, force: false };
    let err = pipeline::run(&exp, &dest, opts).unwrap_err();
    assert!(matches!(err, vsloss_experiments::error::ExperimentError::Locked { .. }), "{err}");
    assert_eq!(err.exit_code(), 2);
    assert!(!dir.join("t.manifest.json").exists());
    drop(held);
    pipeline::run(&exp, &dest, opts).unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

/// Item 8: experiments sharing an output directory keep their own records; a figure file
/// another experiment's manifest vouches for is refused; `--force` removes the files of
/// the previous configuration, and the manifest lists every file with its hash.
#[test]
fn issue12_8_experiments_sharing_a_directory_never_overwrite_each_other() {
    let reg = Registry::builtin();
    let with = |name: &str, fig: &str| {
        format!(
            "{}[[case]]\nname = \"s\"\nruns = 1\n[[case]]\nname = \"u\"\nruns = 1\n[[figure]]\nkind = \"depth_time\"\nfile = \"{fig}\"\ncase = \"s\"\n",
            FAST.replace("name = \"t\"", &format!("name = \"{name}\""))
        )
    };
    let dir = tmp("share");
    let dest = Destinations { out_dir: dir.clone(), figures_dir: dir.clone() };
    let opts = PipelineOptions { run: RunOptions { quiet: true }, force: false };
    pipeline::run(&parse(&with("one", "one.svg"), &reg).unwrap(), &dest, opts).unwrap();
    pipeline::run(&parse(&with("two", "two.svg"), &reg).unwrap(), &dest, opts).unwrap();
    assert!(dir.join("one.s_records.csv").exists() && dir.join("two.s_records.csv").exists());
    let err = pipeline::run(&parse(&with("three", "one.svg"), &reg).unwrap(), &dest, opts).unwrap_err();
    assert!(err.to_string().contains("belongs to experiment `one`"), "{err}");
    // A new configuration of `one` without case `u`: its records go, the manifest follows.
    let fewer =
        with("one", "one.svg").replace("[[case]]\nname = \"u\"\nruns = 1\n", "").replace("runs = 2", "runs = 3");
    let forced = PipelineOptions { force: true, ..opts };
    pipeline::run(&parse(&fewer, &reg).unwrap(), &dest, forced).unwrap();
    assert!(!dir.join("one.u_records.csv").exists());
    assert!(dir.join("two.u_records.csv").exists());
    let m = vsloss_experiments::output::read_manifest(&dir, "one").unwrap().unwrap();
    let listed: Vec<&str> = m.files.iter().map(|f| f.path.as_str()).collect();
    assert_eq!(
        listed,
        ["one_samples.csv", "one_summary.csv", "one_summary.md", "one_timing.md", "one.s_records.csv", "one.svg"]
    );
    for f in &m.files {
        let bytes = std::fs::read(dir.join(&f.path)).unwrap();
        assert_eq!(f.fnv1a, format!("{:016x}", config::fnv1a(&bytes)));
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Items 9, 10, 16: names that collide or would break a writer are refused, located, at
/// validation, before any run.
#[test]
fn issue12_9_10_16_colliding_or_unsafe_names_are_refused_at_validation() {
    let case = |n: &str| format!("[[case]]\nname = {n:?}\n");
    for (extra, key) in [
        (case("a b"), "case[0].name"),
        (case("a\rb"), "case[0].name"),
        (case(&"a".repeat(300)), "case[0].name"),
        (format!("{}{}", case("x[y]"), case("x_y_")), "case[1].name"),
        ("[[case]]\nname = \"a\"\nlabel = \"a|b\"\n".into(), "case[0].label"),
        ("[[case]]\nname = \"a\"\nlabel = \"a\\nb\"\n".into(), "case[0].label"),
        ("[[figure]]\nkind = \"depth_time\"\ncase = \"t\"\nfile = \"a\\u0000.svg\"\n".into(), "figure[0].file"),
        ("[[figure]]\nkind = \"depth_time\"\ncase = \"t\"\nfile = \"../a.svg\"\n".into(), "figure[0].file"),
        ("[[figure]]\nkind = \"depth_time\"\ncase = \"t\"\nfile = \"a.svg\"\ntitle = \"\\u0001\"\n".into(), "figure[0].title"),
        ("[[figure]]\nkind = \"depth_time\"\ncase = \"t\"\nfile = \"a.svg\"\n[[figure]]\nkind = \"depth_time\"\ncase = \"t\"\nfile = \"a.svg\"\n".into(), "figure[1].file"),
        // A grid-generated name over the limit: 110 characters plus `[pixel_sigma=1.0]`.
        (format!("{}[grid]\n\"sensors.pixel_sigma\" = [1.0]\n", case(&"g".repeat(110))), "case[0].name"),
    ] {
        let text = format!("{FAST}{extra}");
        let err = config_error(&text);
        assert_eq!(err.key, key, "{extra}: {err}");
        assert!(err.location.is_some(), "{extra}: {err}");
    }
}

/// Item 13: values set by the grid are reported at the grid value, single-loss keys as
/// written.
#[test]
fn issue12_13_grid_and_single_loss_errors_are_located_as_written() {
    let err = config_error(&format!("{FAST}[grid]\n\"sensors.pixel_sigma\" = [1.0, -2.0]\n"));
    assert_eq!(err.key, "grid.\"sensors.pixel_sigma\"[1]");
    assert_eq!(err.location, Some((9, 31)));
    let err = config_error(&format!("{FAST}[base.losses]\nstart = -1.0\nduration = 0.5\n"));
    assert_eq!(err.key, "base.losses.start");
    assert_eq!(err.location, Some((9, 9)));
}

/// Item 15: `rmse_window` is exactly two numbers.
#[test]
fn issue12_15_rmse_window_takes_exactly_two_numbers() {
    let err = config_error(&FAST.replace("runs = 2", "runs = 2\nrmse_window = [0.1, 0.5, \"junk\"]"));
    assert_eq!((err.key.as_str(), err.location), ("rmse_window[2]", Some((3, 26))));
    let err = config_error(&FAST.replace("runs = 2", "runs = 2\nrmse_window = [0.1, 0.5, 0.9]"));
    assert_eq!(err.key, "rmse_window");
    assert!(err.reason.contains("exactly two"), "{err}");
}

/// Item 18: an experiment file is read up to 16 MiB.
#[test]
fn issue12_18_unbounded_input_files_are_refused() {
    let err = config::load(Path::new("/dev/zero"), &Registry::builtin()).unwrap_err();
    assert!(err.reason.contains("larger than 16 MiB"), "{err}");
}

/// Item 20: short messages, ordered ranges, one exit code for missing input files.
#[test]
fn issue12_20_messages_are_short_and_missing_inputs_exit_2() {
    let err = config_error(&FAST.replace("duration = 1.0", "duration = 1.0\nsampling_period = 1e-300"));
    assert!(err.to_string().len() < 200, "{err}");
    let dir = tmp("missing");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("t.toml"), FAST).unwrap();
    assert_eq!(vsloss(&["-q", "run", "nope.toml"], &dir).0, 2);
    assert_eq!(vsloss(&["-q", "merge", "t.toml", "nope.jsonl"], &dir).0, 2);
    // `list` reads the working directory.
    let out = Command::new(env!("CARGO_BIN_EXE_vsloss")).arg("list").current_dir(&dir).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("t.toml"), "{text}");
    assert!(!text.contains("paper.toml"), "{text}");
    let _ = std::fs::remove_dir_all(dir);
}
