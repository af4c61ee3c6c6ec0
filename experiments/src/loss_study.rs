//! The loss-management study: why a task with the estimate in `L` fails after a loss.
//!
//! Every setting runs the paper's single-loss case (2 px, 5 % odometry, one loss
//! [5, 6.5) s) for 100 runs on the same noise, for 40 s: the first 20 s are the paper's
//! task, identical sample for sample to a 20 s run (the noise of sample `k` depends only
//! on the seed, the run and `k`), so one run gives both horizons. Two observers run in the
//! same pass: a per-sample recorder of the true feature error, the screw and the depths
//! in `L`, and the servo diagnostics ([`vsloss_core::diagnostics::ServoObserver`]) every
//! 0.5 s.
//!
//! A run **succeeds** at a horizon when every true feature is within 1 px of `s*` there.
//! The local stability of the goal is judged with the depths the controller holds: the
//! eigenvalues of `L_hat(s*, z_L)^+ L(s*, Z*)`, the linearisation of the loop at `e = 0`
//! (true depths at the goal are `Z*`). A failing run is classified over the last 2 s
//! before the horizon, in this order:
//! 1. **unstable**: that matrix has an eigenvalue with a negative real part at some
//!    diagnostics sample: with these held depths `e = 0` repels the loop;
//! 2. **slow**: its smallest real part is below [`SLOW_EIGENVALUE`] (a time constant
//!    above `1 / (lambda 0.1)` = 20 s);
//! 3. **equilibrium**: `e = 0` is locally stable, yet the true feature error changed by
//!    less than [`STATIONARY_RELATIVE`] over the last 5 s: the loop rests at another
//!    equilibrium, where the measured error lies in the null space of `L_hat^+` (the
//!    screw there is the noise's jitter);
//! 4. **drift**: a depth in `L` moved by more than [`DRIFT_RELATIVE`] over the last 5 s;
//! 5. **other**.
//!
//! The eigenvalues of `L_hat^+ L` at the *current* features (the servo diagnostics) are
//! reported beside them; away from the goal they describe the loop where it is, not the
//! stability of `e = 0`.

use rayon::prelude::*;
use serde::Serialize;
use vsloss_core::diagnostics::{servo_diagnostics, DiagnosticPoint, ServoObserver};
use vsloss_core::scenario::InitialisationPhase;
use vsloss_core::simulation::{Observer, SampleView};
use vsloss_core::{
    simulate, CheckedRunSpec, DepthInL, LossSchedule, LossWindow, ObserverMode, RunSpec, Scenario, SensorConfig,
};
use vsloss_estimators::{CheckedSpec, Registry};

use crate::error::ExperimentError;

/// Smallest real part under which a mode counts as slow.
pub const SLOW_EIGENVALUE: f64 = 0.1;
/// Relative change of the true feature error over 5 s under which a failing run counts
/// as resting at an equilibrium.
pub const STATIONARY_RELATIVE: f64 = 0.1;
/// Relative change of a depth in `L` over 5 s that counts as drift.
pub const DRIFT_RELATIVE: f64 = 0.01;
/// Final error under which a run succeeds, px.
pub const SUCCESS_PX: f64 = 1.0;
/// The two horizons, s.
pub const HORIZONS: [f64; 2] = [20.0, 40.0];

/// One setting of the study.
#[derive(Debug, Clone)]
pub struct Setting {
    /// Short name for tables and files.
    pub name: &'static str,
    /// What it is, for the legend.
    pub label: &'static str,
    /// Registered estimator.
    pub estimator: &'static str,
    /// Its parameters.
    pub params: serde_json::Value,
    /// The depth in `L`.
    pub depth_in_l: DepthInL,
    /// An initialisation phase before the task.
    pub initialisation: Option<InitialisationPhase>,
}

/// The settings the study compares.
pub fn settings() -> Vec<Setting> {
    use serde_json::json;
    let gated = json!({ "n_pc": 25, "degeneracy": { "max_relative_std": 0.02 } });
    vec![
        Setting {
            name: "eq24-printed",
            label: "paper-eq24 as printed (no gate), estimated depth in L",
            estimator: "paper-eq24",
            params: json!({ "n_pc": 25, "degeneracy": { "max_relative_std": 0.0 } }),
            depth_in_l: DepthInL::Estimated,
            initialisation: None,
        },
        Setting {
            name: "eq24-gated",
            label: "paper-eq24, 2 % gate, estimated depth in L (Fig. 5)",
            estimator: "paper-eq24",
            params: gated.clone(),
            depth_in_l: DepthInL::Estimated,
            initialisation: None,
        },
        Setting {
            name: "eq24-gated-init",
            label: "paper-eq24, 2 % gate, 2 s lateral initialisation phase (0.25 m/s)",
            estimator: "paper-eq24",
            params: gated.clone(),
            depth_in_l: DepthInL::Estimated,
            initialisation: Some(InitialisationPhase { duration: 2.0, screw: [0.25, 0.0, 0.0, 0.0, 0.0, 0.0] }),
        },
        Setting {
            name: "eq24-adaptive",
            label: "paper-eq24-adaptive (2 % target, 5-100 frames), estimated depth in L",
            estimator: "paper-eq24-adaptive",
            params: json!({}),
            depth_in_l: DepthInL::Estimated,
            initialisation: None,
        },
        Setting {
            name: "paper-pc",
            label: "paper-pc (eq. 10 predictor fused with eq. 24), estimated depth in L",
            estimator: "paper-pc",
            params: json!({ "n_pc": 25 }),
            depth_in_l: DepthInL::Estimated,
            initialisation: None,
        },
        Setting {
            name: "kalman",
            label: "kalman, estimated depth in L",
            estimator: "kalman",
            params: json!({}),
            depth_in_l: DepthInL::Estimated,
            initialisation: None,
        },
        Setting {
            name: "eq24-gated-desired",
            label: "paper-eq24, 2 % gate, desired depth Z* in L",
            estimator: "paper-eq24",
            params: gated,
            depth_in_l: DepthInL::Desired,
            initialisation: None,
        },
    ]
}

/// How a run ended at a horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndState {
    /// Every feature within 1 px.
    Success,
    /// The goal's linearisation has an eigenvalue with a negative real part.
    Unstable,
    /// Its smallest real part is below [`SLOW_EIGENVALUE`].
    Slow,
    /// The loop rests away from `s*` although `e = 0` is locally stable.
    Equilibrium,
    /// A depth in `L` is drifting.
    Drift,
    /// None of the above.
    Other,
}

impl EndState {
    /// Every state, in table order.
    pub const ALL: [EndState; 6] = [
        EndState::Success,
        EndState::Unstable,
        EndState::Slow,
        EndState::Equilibrium,
        EndState::Drift,
        EndState::Other,
    ];

    /// The CSV name.
    pub fn as_str(self) -> &'static str {
        match self {
            EndState::Success => "success",
            EndState::Unstable => "unstable",
            EndState::Slow => "slow",
            EndState::Equilibrium => "equilibrium",
            EndState::Drift => "drift",
            EndState::Other => "other",
        }
    }
}

/// Per-sample values the classification needs.
#[derive(Debug, Clone)]
struct Trace {
    goal: vsloss_core::scenario::Goal,
    true_focal: f64,
    every: usize,
    scratch: Vec<DiagnosticPoint>,
    /// `(sample, smallest real part at the goal)`, every `every` samples.
    goal_eigen: Vec<(usize, Option<f64>)>,
    /// Largest true feature error over the points, px (infinite if a point is not imaged).
    worst_error_px: Vec<f64>,
    screw_norm: Vec<f64>,
    /// Depths in `L` per point (NaN where a point is not in `L`).
    depth_in_l: Vec<Vec<f64>>,
    /// `z_L / z_true - 1` per point.
    depth_error: Vec<Vec<f64>>,
    /// Sum of squared reconstruction errors (predicted against true features) while the
    /// image is lost, px^2, and their count.
    loss_sq_error: f64,
    loss_count: usize,
    /// Largest `|z_held / z_true - 1|` at the first lost sample.
    onset_depth_error: Option<f64>,
}

impl Trace {
    fn new(goal: vsloss_core::scenario::Goal, true_focal: f64, every: usize) -> Self {
        Trace {
            goal,
            true_focal,
            every,
            scratch: Vec::new(),
            goal_eigen: Vec::new(),
            worst_error_px: Vec::new(),
            screw_norm: Vec::new(),
            depth_in_l: Vec::new(),
            depth_error: Vec::new(),
            loss_sq_error: 0.0,
            loss_count: 0,
            onset_depth_error: None,
        }
    }
}

impl Observer for Trace {
    fn observe(&mut self, view: &SampleView<'_>) {
        let goal = &self.goal;
        if view.sample.is_multiple_of(self.every) {
            self.scratch.clear();
            for ((p, star), &z_star) in view.points.iter().zip(&goal.features).zip(&goal.depths) {
                let Some(z) = p.depth_in_l else { continue };
                self.scratch.push(DiagnosticPoint {
                    s: [star.x / view.focal, star.y / view.focal],
                    s_star: [star.x / view.focal, star.y / view.focal],
                    z_used: z,
                    z_star,
                    s_true: [star.x / self.true_focal, star.y / self.true_focal],
                    z_true: z_star,
                });
            }
            // `z_used` is already the depth the controller put in `L`, whatever the mode.
            let eig = servo_diagnostics(&self.scratch, DepthInL::Estimated).map(|d| d.eigen_real_min);
            self.goal_eigen.push((view.sample, eig));
        }
        let worst = view.points.iter().zip(&goal.features).fold(0.0f64, |w, (p, g)| match p.true_pixel {
            Some(t) => w.max(t.distance(g)),
            None => f64::INFINITY,
        });
        self.worst_error_px.push(worst);
        if view.image_lost {
            for p in view.points {
                if let (Some(cur), Some(truth)) = (p.current, p.true_pixel) {
                    self.loss_sq_error += (cur.x - truth.x).powi(2) + (cur.y - truth.y).powi(2);
                    self.loss_count += 1;
                }
            }
            if self.onset_depth_error.is_none() {
                let worst = view
                    .points
                    .iter()
                    .filter_map(|p| p.held_depth.map(|z| (z / p.true_depth - 1.0).abs()))
                    .fold(0.0, f64::max);
                self.onset_depth_error = Some(worst);
            }
        }
        self.screw_norm.push(view.screw.norm());
        self.depth_in_l.push(view.points.iter().map(|p| p.depth_in_l.unwrap_or(f64::NAN)).collect());
        self.depth_error
            .push(view.points.iter().map(|p| p.depth_in_l.map_or(f64::NAN, |z| z / p.true_depth - 1.0)).collect());
    }
}

/// One run's result at one horizon.
#[derive(Debug, Clone, Serialize)]
pub struct RunRow {
    /// Setting name.
    pub setting: &'static str,
    /// Horizon, s (task time, after any initialisation phase).
    pub horizon_s: f64,
    /// Run index.
    pub run: u64,
    /// Largest true feature error at the horizon, px.
    pub final_error_px: f64,
    /// First time after which every true feature stays within 1 px up to the horizon, s
    /// of task time; empty if never.
    pub time_to_1px_s: Option<f64>,
    /// The classified end state.
    pub end_state: &'static str,
    /// Smallest real part of the eigenvalues of the goal's linearisation
    /// `L_hat(s*, z_L)^+ L(s*, Z*)` over the last 2 s.
    pub goal_eigen_real_min: Option<f64>,
    /// Smallest real part of the eigenvalues of `L_hat^+ L` at the current features over
    /// the last 2 s.
    pub eigen_real_min: Option<f64>,
    /// Relative change of the largest true feature error over the last 5 s.
    pub error_change: f64,
    /// Screw norm at the horizon.
    pub screw_norm: f64,
    /// Largest relative change of a depth in `L` over the last 5 s.
    pub depth_drift: f64,
    /// Spread of `z_L / z_true - 1` over the points at the horizon (max - min).
    pub depth_inconsistency: f64,
    /// Estimates accepted over the run (all points).
    pub accepted_estimates: u64,
    /// Largest relative error of a held depth when the loss starts.
    pub onset_depth_error: Option<f64>,
    /// RMS reconstruction error over the loss (per coordinate), px.
    pub loss_reconstruction_rms_px: Option<f64>,
}

fn spec_for(setting: &Setting, seed: u64) -> Result<CheckedRunSpec, ExperimentError> {
    let scenario = Scenario {
        depth_in_l: setting.depth_in_l,
        duration: HORIZONS[1],
        initialisation: setting.initialisation,
        ..Scenario::default()
    };
    let sensors = SensorConfig { pixel_sigma: 2.0, odometry_sigma: 0.05, ..SensorConfig::default() };
    let shift = scenario.initialisation_duration();
    let losses = LossSchedule { windows: vec![LossWindow { start: 5.0 + shift, end: 6.5 + shift, points: None }] };
    RunSpec { scenario, sensors, losses, seed, run: 0 }
        .check()
        .map_err(|source| ExperimentError::Core { case: setting.name.to_string(), source })
}

/// Runs one setting for `runs` runs and classifies each at both horizons.
pub fn run_setting(
    registry: &Registry,
    setting: &Setting,
    seed: u64,
    runs: u64,
) -> Result<Vec<RunRow>, ExperimentError> {
    let spec = spec_for(setting, seed)?;
    let checked: CheckedSpec = registry
        .check(setting.estimator, setting.params.clone())
        .map_err(|source| ExperimentError::Estimator { case: setting.name.to_string(), source })?;
    let per_run: Result<Vec<Vec<RunRow>>, ExperimentError> =
        (0..runs).into_par_iter().map(|r| run_one(setting, &spec.with_run(r), &checked, r)).collect();
    Ok(per_run?.into_iter().flatten().collect())
}

fn run_one(
    setting: &Setting,
    spec: &CheckedRunSpec,
    checked: &CheckedSpec,
    run: u64,
) -> Result<Vec<RunRow>, ExperimentError> {
    let case = || format!("{} run {run}", setting.name);
    let core = |source| ExperimentError::Core { case: case(), source };
    let ctx = spec.estimator_context().map_err(core)?;
    let mut estimator = checked.build(&ctx).map_err(|source| ExperimentError::Estimator { case: case(), source })?;
    let sc = &spec.scenario;
    let te = sc.sampling_period;
    let every = (0.5 / te).round().max(1.0) as usize;
    let mut trace = Trace::new(spec.goal().clone(), sc.camera.focal, every);
    let mut servo = ServoObserver::new(sc.depth_in_l, sc.camera.focal, spec.goal().clone());
    let outcome = simulate(
        spec,
        estimator.as_mut(),
        &mut [(&mut trace, ObserverMode::Always), (&mut servo, ObserverMode::Every(every))],
    )
    .map_err(core)?;
    let start = sc.task_start_sample();
    let mut rows = Vec::new();
    for horizon in HORIZONS {
        let k_end = (start + (horizon / te).round() as usize).min(trace.worst_error_px.len().saturating_sub(1));
        let final_error_px = trace.worst_error_px[k_end];
        let stays = trace.worst_error_px[..=k_end].iter().rposition(|e| *e > SUCCESS_PX);
        let time_to_1px_s = match stays {
            None => Some(0.0),
            Some(k) if k < k_end => Some((k + 1).saturating_sub(start) as f64 * te),
            Some(_) => None,
        };
        let from = k_end.saturating_sub((2.0 / te).round() as usize);
        let eigen_real_min = servo
            .rows
            .iter()
            .filter(|r| (from..=k_end).contains(&r.sample))
            .filter_map(|r| r.servo.map(|d| d.eigen_real_min))
            .reduce(f64::min);
        let goal_eigen_real_min = trace
            .goal_eigen
            .iter()
            .filter(|(k, _)| (from..=k_end).contains(k))
            .filter_map(|(_, e)| *e)
            .reduce(f64::min);
        let screw_norm = trace.screw_norm[k_end];
        let back = k_end.saturating_sub((5.0 / te).round() as usize);
        let error_change = (trace.worst_error_px[k_end] / trace.worst_error_px[back] - 1.0).abs();
        let depth_drift = trace.depth_in_l[k_end]
            .iter()
            .zip(&trace.depth_in_l[back])
            .map(|(a, b)| (a / b - 1.0).abs())
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let errs: Vec<f64> = trace.depth_error[k_end].iter().copied().filter(|v| v.is_finite()).collect();
        let depth_inconsistency =
            errs.iter().copied().fold(f64::NEG_INFINITY, f64::max) - errs.iter().copied().fold(f64::INFINITY, f64::min);
        let end_state = if final_error_px <= SUCCESS_PX {
            EndState::Success
        } else if goal_eigen_real_min.is_some_and(|e| e < 0.0) {
            EndState::Unstable
        } else if goal_eigen_real_min.is_some_and(|e| e < SLOW_EIGENVALUE) {
            EndState::Slow
        } else if error_change < STATIONARY_RELATIVE {
            EndState::Equilibrium
        } else if depth_drift > DRIFT_RELATIVE {
            EndState::Drift
        } else {
            EndState::Other
        };
        rows.push(RunRow {
            setting: setting.name,
            horizon_s: horizon,
            run,
            final_error_px,
            time_to_1px_s,
            end_state: end_state.as_str(),
            goal_eigen_real_min,
            eigen_real_min,
            error_change,
            screw_norm,
            depth_drift,
            depth_inconsistency: if errs.is_empty() { f64::NAN } else { depth_inconsistency },
            accepted_estimates: outcome.valid_estimates,
            onset_depth_error: trace.onset_depth_error,
            loss_reconstruction_rms_px: (trace.loss_count > 0)
                .then(|| (trace.loss_sq_error / (2.0 * trace.loss_count as f64)).sqrt()),
        });
    }
    Ok(rows)
}

/// The fraction of runs in each end state, per setting and horizon.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StateFractions {
    /// Setting name.
    pub setting: &'static str,
    /// Horizon, s.
    pub horizon_s: f64,
    /// Runs.
    pub runs: usize,
    /// Per [`EndState::ALL`], the number of runs.
    pub counts: [usize; 6],
    /// Median final error, px.
    pub median_final_error_px: f64,
    /// Median time to reach 1 px and stay, s, over the runs that do.
    pub median_time_to_1px_s: Option<f64>,
    /// Median accepted estimates per run.
    pub median_accepted: f64,
    /// Median largest relative error of a held depth at the loss onset.
    pub median_onset_depth_error: Option<f64>,
    /// Median RMS reconstruction error over the loss, px.
    pub median_reconstruction_px: Option<f64>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Counts end states per setting and horizon, in the order of `rows`.
pub fn fractions(rows: &[RunRow]) -> Vec<StateFractions> {
    let mut keys: Vec<(&'static str, f64)> = Vec::new();
    for r in rows {
        if !keys.iter().any(|(s, h)| *s == r.setting && *h == r.horizon_s) {
            keys.push((r.setting, r.horizon_s));
        }
    }
    keys.into_iter()
        .map(|(setting, horizon_s)| {
            let sel: Vec<&RunRow> = rows.iter().filter(|r| r.setting == setting && r.horizon_s == horizon_s).collect();
            let mut counts = [0; 6];
            for r in &sel {
                if let Some(i) = EndState::ALL.iter().position(|s| s.as_str() == r.end_state) {
                    counts[i] += 1;
                }
            }
            StateFractions {
                setting,
                horizon_s,
                runs: sel.len(),
                counts,
                median_final_error_px: median(sel.iter().map(|r| r.final_error_px).collect()).unwrap_or(f64::NAN),
                median_time_to_1px_s: median(sel.iter().filter_map(|r| r.time_to_1px_s).collect()),
                median_accepted: median(sel.iter().map(|r| r.accepted_estimates as f64).collect()).unwrap_or(f64::NAN),
                median_onset_depth_error: median(sel.iter().filter_map(|r| r.onset_depth_error).collect()),
                median_reconstruction_px: median(sel.iter().filter_map(|r| r.loss_reconstruction_rms_px).collect()),
            }
        })
        .collect()
}

/// The markdown table of [`fractions`], with the settings' labels.
pub fn fractions_markdown(fractions: &[StateFractions], settings: &[Setting]) -> String {
    let mut out = String::from(
        "| setting | horizon | success | unstable | slow | equilibrium | drift | other | median final error (px) | median time to 1 px (s) | median accepted estimates | median depth error at loss onset | median reconstruction RMS (px) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for f in fractions {
        let label = settings.iter().find(|s| s.name == f.setting).map_or(f.setting, |s| s.label);
        let pct = |c: usize| format!("{:.0} %", 100.0 * c as f64 / f.runs.max(1) as f64);
        out.push_str(&format!(
            "| {label} | {} s | {} | {} | {} | {} | {} | {} | {:.3} | {} | {:.0} | {} | {} |\n",
            f.horizon_s,
            pct(f.counts[0]),
            pct(f.counts[1]),
            pct(f.counts[2]),
            pct(f.counts[3]),
            pct(f.counts[4]),
            pct(f.counts[5]),
            f.median_final_error_px,
            f.median_time_to_1px_s.map_or_else(|| "-".to_string(), |t| format!("{t:.2}")),
            f.median_accepted,
            f.median_onset_depth_error.map_or_else(|| "-".to_string(), |e| format!("{:.1} %", 100.0 * e)),
            f.median_reconstruction_px.map_or_else(|| "-".to_string(), |e| format!("{e:.2}")),
        ));
    }
    out
}

/// The per-run rows as CSV.
pub fn runs_csv(rows: &[RunRow]) -> Result<Vec<u8>, ExperimentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| ExperimentError::Usage(format!("loss study CSV: {e}")))?;
    }
    w.into_inner().map_err(|e| ExperimentError::Usage(format!("loss study CSV: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsloss_core::record::RunRecorder;

    /// The noise of sample `k` depends only on the seed, the run and `k`: the first 20 s of
    /// a 40 s run are the 20 s run, bit for bit, so one run judges both horizons.
    #[test]
    fn the_first_twenty_seconds_of_a_long_run_are_the_short_run() {
        let registry = Registry::builtin();
        let setting = &settings()[1];
        let long = spec_for(setting, 11).unwrap().with_run(3);
        let mut short_spec = long.clone().into_inner();
        short_spec.scenario.duration = 20.0;
        let short = short_spec.check().unwrap();
        let checked = registry.check(setting.estimator, setting.params.clone()).unwrap();
        let record = |spec: &CheckedRunSpec| {
            let mut est = checked.build(&spec.estimator_context().unwrap()).unwrap();
            let mut rec = RunRecorder::default();
            simulate(spec, est.as_mut(), &mut [(&mut rec, ObserverMode::Always)]).unwrap();
            rec.rows
        };
        let (a, b) = (record(&long), record(&short));
        assert_eq!(b.len(), 401 * 4);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(format!("{x:?}"), format!("{y:?}"), "sample {}", x.sample);
        }
    }

    /// Kalman (the estimator the comparison finds consistent) succeeds; the classification
    /// gives one row per run and horizon and the fractions add up.
    #[test]
    fn classification_rows_and_fractions_add_up() {
        let registry = Registry::builtin();
        let all = settings();
        let kalman = all.iter().find(|s| s.name == "kalman").unwrap();
        let rows = run_setting(&registry, kalman, 20100503, 4).unwrap();
        assert_eq!(rows.len(), 8);
        assert!(rows.iter().all(|r| r.end_state == "success" && r.final_error_px < SUCCESS_PX), "{rows:?}");
        let f = fractions(&rows);
        assert_eq!(f.len(), 2);
        assert!(f.iter().all(|f| f.runs == 4 && f.counts.iter().sum::<usize>() == 4));
        let md = fractions_markdown(&f, &all);
        assert!(md.contains("| kalman, estimated depth in L | 20 s | 100 % |"), "{md}");
    }
}

#[cfg(test)]
mod readme {
    use std::path::Path;

    /// The README's loss-study table is the one the `loss_study` binary wrote.
    #[test]
    fn readme_loss_study_table_is_the_generated_one() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let md = std::fs::read_to_string(root.join("figures/loss_study.md")).unwrap();
        let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
        let table: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
        let block = readme
            .split("<!-- loss-study -->")
            .nth(1)
            .and_then(|r| r.split("<!-- /loss-study -->").next())
            .expect("README has the loss-study markers");
        let in_readme: Vec<&str> = block.lines().filter(|l| l.starts_with('|')).collect();
        assert!(table.len() > 10, "{md}");
        assert_eq!(in_readme, table, "run the loss_study binary and copy figures/loss_study.md's table");
    }
}
