//! The Monte-Carlo engine: cases, blocks of runs, parallel execution, shards.
//!
//! A case's runs are cut into blocks of [`BLOCK_RUNS`]. A block runs its runs in order and
//! accumulates them from an empty state; blocks are computed in parallel (rayon) in waves
//! and folded into their case strictly in block order. Run `r` of a case draws its noise
//! from `(seed, r)` only (see `vsloss_core::sensors`), so every estimator and every case
//! sees the same realisation for the same run index (common random numbers), and the
//! result is bit-identical for any thread count. A shard runs a contiguous range of the
//! experiment's blocks and writes them as JSON lines; merging the shards in order feeds
//! the same fold.

use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use vsloss_core::estimator::{DepthEstimate, DepthEstimator, EstimatorStats, NoEstimate, Observation};
use vsloss_core::record::RunRecorder;
use vsloss_core::simulation::{FeatureSource, Observer, RunStatus, SampleView};
use vsloss_core::{simulate, CheckedRunSpec, ObserverMode};

use crate::config::{Case, Experiment};
use crate::error::ExperimentError;
use crate::figspec::FigureSpec;
use crate::output::AtomicFile;
use crate::stats::{Moments, SampleStats};

/// Runs per block.
pub const BLOCK_RUNS: u64 = 10;

/// Relative depth error within which an estimate counts as converged.
pub const CONVERGENCE_TOLERANCE: f64 = 0.05;

/// An estimate counts as converged only if it stays within tolerance for at least this
/// long before the end of the run, s.
pub const CONVERGENCE_HOLD_S: f64 = 1.0;

/// Final feature error under which a run counts as a success, px.
pub const SUCCESS_THRESHOLD_PX: f64 = 1.0;

/// Per-run scalar metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// Run index.
    pub run: u64,
    /// Whether every sample was simulated.
    pub completed: bool,
    /// Final feature error, px (`None` if a point was not imaged).
    pub final_feature_error_px: Option<f64>,
    /// Completed with a final feature error under [`SUCCESS_THRESHOLD_PX`].
    pub success: bool,
    /// Time after which the summary point's valid estimates stay within 5 % until the end
    /// of the run, for at least [`CONVERGENCE_HOLD_S`] (the latest over points when every
    /// point is summarised); `None` if never.
    pub convergence_time_s: Option<f64>,
    /// `|held depth - true depth|` at the last sample, m (mean over summarised points).
    pub final_abs_error_m: Option<f64>,
    /// Point-samples with a valid estimate.
    pub valid: u64,
    /// Measured point-samples with a full window but no valid estimate.
    pub missing: u64,
    /// Point-samples whose estimate was non-finite or non-positive.
    pub invalid: u64,
    /// No valid estimate at any sample of the run (e.g. the image lost from the start).
    #[serde(default)]
    pub never_estimated: bool,
    /// Samples at which fewer than three points were available and the camera held still.
    #[serde(default)]
    pub held_still_samples: u64,
    /// The estimator's counters.
    pub estimator: EstimatorStats,
    /// Median wall time of one `update` call, ns. Timing: excluded from the determinism
    /// guarantee and written to its own file.
    pub median_update_ns: u64,
}

/// One block of runs of one case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockResult {
    /// Case index.
    pub case: usize,
    /// Block index within the case.
    pub block: usize,
    /// Statistics per sample and point, index `k * n_points + i`.
    pub samples: Vec<SampleStats>,
    /// Errors of the summarised points' valid estimates inside the RMSE window.
    pub window_error: Moments,
    /// Per-run metrics, in run order.
    pub runs: Vec<RunMetrics>,
    /// Run 0's full records, for a case whose figures need them, taken in the same
    /// simulation as its statistics. Not part of a shard.
    #[serde(skip)]
    pub record: RunZero,
}

/// Run 0's records of a recorded case (compared by their rows).
#[derive(Debug, Clone, Default)]
pub struct RunZero(pub Option<RunRecorder>);

impl PartialEq for RunZero {
    fn eq(&self, other: &Self) -> bool {
        self.0.as_ref().map(|r| &r.rows) == other.0.as_ref().map(|r| &r.rows)
    }
}

/// A unit of work: one block of one case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Unit {
    /// Case index.
    pub case: usize,
    /// Block index.
    pub block: usize,
}

/// Every unit of an experiment, case-major, blocks in order.
pub fn units(exp: &Experiment) -> Vec<Unit> {
    exp.cases
        .iter()
        .enumerate()
        .flat_map(|(c, case)| {
            let blocks = (case.runs as u64).div_ceil(BLOCK_RUNS) as usize;
            (0..blocks).map(move |b| Unit { case: c, block: b })
        })
        .collect()
}

/// The contiguous share of `units` of shard `index` out of `count`.
pub fn shard_range(n_units: usize, index: usize, count: usize) -> std::ops::Range<usize> {
    (index * n_units / count)..((index + 1) * n_units / count)
}

/// One `update` call in this many is timed.
const TIMING_STRIDE: usize = 8;

struct TimedEstimator<'a> {
    inner: &'a mut dyn DepthEstimator,
    nanos: Vec<u64>,
}

impl DepthEstimator for TimedEstimator<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn update(&mut self, observation: &Observation<'_>, out: &mut [DepthEstimate]) {
        // A clock read costs ~0.1 us here, as much as a closed-form update: every
        // TIMING_STRIDE-th update is timed, which keeps the median and the run fast.
        if !observation.sample.is_multiple_of(TIMING_STRIDE) {
            self.inner.update(observation, out);
            return;
        }
        let t = Instant::now();
        self.inner.update(observation, out);
        self.nanos.push(t.elapsed().as_nanos() as u64);
    }
    fn refined_focal(&self) -> Option<f64> {
        self.inner.refined_focal()
    }
    fn stats(&self) -> EstimatorStats {
        self.inner.stats()
    }
}

struct BlockObserver<'a> {
    samples: &'a mut [SampleStats],
    window_error: &'a mut Moments,
    n_points: usize,
    window: (f64, f64),
    summary_point: Option<usize>,
    converged_since: Vec<Option<f64>>,
    any_valid: Vec<bool>,
    last_held_error: Vec<Option<f64>>,
    valid: u64,
    missing: u64,
    invalid: u64,
}

impl BlockObserver<'_> {
    fn summarised(&self, i: usize) -> bool {
        self.summary_point.is_none_or(|p| p == i)
    }
}

impl Observer for BlockObserver<'_> {
    fn observe(&mut self, view: &SampleView<'_>) {
        let t = view.time;
        let in_window = t >= self.window.0 - 1e-9 && t <= self.window.1 + 1e-9;
        for (i, p) in view.points.iter().enumerate() {
            let idx = view.sample * self.n_points + i;
            let summarised = self.summarised(i);
            let Some(s) = self.samples.get_mut(idx) else { continue };
            s.runs += 1;
            s.true_depth.push(p.true_depth);
            match p.estimate {
                DepthEstimate::Valid { depth, variance } => {
                    let e = depth - p.true_depth;
                    s.valid += 1;
                    s.estimate.push(depth);
                    s.error.push(e);
                    s.estimate_hist.push(depth);
                    s.error_hist.push(e);
                    if let Some(v) = variance.filter(|v| *v > 0.0) {
                        s.nees.push(e * e / v);
                    }
                    self.valid += 1;
                    self.any_valid[i] = true;
                    if (e / p.true_depth).abs() <= CONVERGENCE_TOLERANCE {
                        self.converged_since[i].get_or_insert(t);
                    } else {
                        self.converged_since[i] = None;
                    }
                    if summarised && in_window {
                        self.window_error.push(e);
                    }
                }
                DepthEstimate::Missing(NoEstimate::Invalid) => {
                    s.invalid += 1;
                    self.invalid += 1;
                }
                DepthEstimate::Missing(NoEstimate::NotMeasured | NoEstimate::TooFewFrames) => {}
                DepthEstimate::Missing(_) => self.missing += 1,
            }
            self.last_held_error[i] = p.held_depth.map(|z| (z - p.true_depth).abs());
            if let Some(z) = p.held_depth {
                s.held_error.push(z - p.true_depth);
            }
            if p.source == FeatureSource::Predicted {
                if let (Some(pred), Some(truth)) = (p.predicted, p.true_pixel) {
                    s.reconstruction_px.push(pred.distance(&truth));
                }
            }
        }
    }
}

/// Runs one block.
///
/// With `record`, run 0 of a case in [`record_cases`] is also recorded in full, in the same
/// simulation ([`ObserverMode::OnlyRun`]).
pub fn run_block(exp: &Experiment, unit: Unit, record: bool) -> Result<BlockResult, ExperimentError> {
    let case = &exp.cases[unit.case];
    let n_points = case.spec.scenario.landmark.len();
    let n_samples = case.spec.scenario.n_samples();
    let mut samples = vec![SampleStats::default(); n_samples * n_points];
    let mut window_error = Moments::default();
    let first = unit.block as u64 * BLOCK_RUNS;
    let last = (first + BLOCK_RUNS).min(case.runs as u64);
    let window = exp.rmse_window.unwrap_or((0.0, case.spec.scenario.run_duration()));
    let mut runs = Vec::with_capacity((last - first) as usize);
    let recorded = record && record_cases(exp).contains(&unit.case);
    let mut record_zero = RunZero::default();
    for run in first..last {
        let (spec, mut est) = prepare_run(case, run)?;
        let mut timed = TimedEstimator { inner: est.as_mut(), nanos: Vec::with_capacity(n_samples) };
        let mut obs = BlockObserver {
            samples: &mut samples,
            window_error: &mut window_error,
            n_points,
            window,
            summary_point: exp.summary_point,
            converged_since: vec![None; n_points],
            any_valid: vec![false; n_points],
            last_held_error: vec![None; n_points],
            valid: 0,
            missing: 0,
            invalid: 0,
        };
        let mut recorder = RunRecorder::default();
        let observers: vsloss_core::Observers<'_, '_> = if recorded && run == 0 {
            &mut [(&mut obs, ObserverMode::Always), (&mut recorder, ObserverMode::OnlyRun(0))]
        } else {
            &mut [(&mut obs, ObserverMode::Always)]
        };
        let outcome = simulate(&spec, &mut timed, observers)
            .map_err(|source| ExperimentError::Core { case: case.name.clone(), source })?;
        if recorded && run == 0 {
            record_zero = RunZero(Some(recorder));
        }
        // The configuration checks `summary_point < n_points`; an out-of-range point gives
        // no data here rather than a panic.
        let points: Vec<usize> = match exp.summary_point {
            Some(p) if p < n_points => vec![p],
            Some(_) => Vec::new(),
            None => (0..n_points).collect(),
        };
        let end = (outcome.samples.saturating_sub(1)) as f64 * spec.scenario.sampling_period;
        let convergence_time_s = points
            .iter()
            .map(|&i| obs.converged_since[i].filter(|t| obs.any_valid[i] && *t <= end - CONVERGENCE_HOLD_S + 1e-9))
            .try_fold(0.0f64, |acc, t| t.map(|t| acc.max(t)))
            .filter(|_| !points.is_empty());
        let final_errors: Option<Vec<f64>> = points.iter().map(|&i| obs.last_held_error[i]).collect();
        let final_abs_error_m = final_errors.filter(|v| !v.is_empty()).map(|v| v.iter().sum::<f64>() / v.len() as f64);
        let mut nanos = std::mem::take(&mut timed.nanos);
        nanos.sort_unstable();
        let completed = outcome.status == RunStatus::Completed;
        runs.push(RunMetrics {
            run,
            completed,
            final_feature_error_px: Some(outcome.final_feature_error_px).filter(|e| e.is_finite()),
            success: outcome.succeeded(SUCCESS_THRESHOLD_PX),
            convergence_time_s,
            final_abs_error_m: if completed { final_abs_error_m } else { None },
            valid: obs.valid,
            missing: obs.missing,
            invalid: obs.invalid,
            never_estimated: outcome.never_estimated(),
            held_still_samples: outcome.held_still_samples,
            estimator: outcome.estimator,
            median_update_ns: nanos.get(nanos.len() / 2).copied().unwrap_or(0),
        });
    }
    Ok(BlockResult { case: unit.case, block: unit.block, samples, window_error, runs, record: record_zero })
}

/// A case folded over all its blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseAccumulator {
    /// Case index.
    pub case: usize,
    /// Blocks folded so far.
    pub blocks: usize,
    /// Per sample and point.
    pub samples: Vec<SampleStats>,
    /// Window errors.
    pub window_error: Moments,
    /// Per-run metrics.
    pub runs: Vec<RunMetrics>,
}

/// Receives each case when all its blocks are folded.
pub trait CaseSink {
    /// One finished case.
    fn case_done(&mut self, exp: &Experiment, acc: CaseAccumulator) -> Result<(), ExperimentError>;
}

/// Folds blocks, arriving in unit order, into cases.
pub struct Aggregator<'a> {
    exp: &'a Experiment,
    current: Option<CaseAccumulator>,
}

impl<'a> Aggregator<'a> {
    /// An empty aggregator.
    pub fn new(exp: &'a Experiment) -> Self {
        Aggregator { exp, current: None }
    }

    /// Folds one block; blocks must come in [`units`] order.
    pub fn push(&mut self, block: BlockResult, sink: &mut dyn CaseSink) -> Result<(), ExperimentError> {
        let acc = match self.current.take() {
            Some(mut acc) if acc.case == block.case => {
                for (a, b) in acc.samples.iter_mut().zip(&block.samples) {
                    a.merge(b);
                }
                acc.window_error.merge(&block.window_error);
                acc.runs.extend(block.runs);
                acc.blocks += 1;
                acc
            }
            other => {
                if other.is_some() {
                    return Err(ExperimentError::Usage(format!(
                        "internal: case {} ended before all its blocks arrived",
                        block.case
                    )));
                }
                CaseAccumulator {
                    case: block.case,
                    blocks: 1,
                    samples: block.samples,
                    window_error: block.window_error,
                    runs: block.runs,
                }
            }
        };
        let total = (self.exp.cases[acc.case].runs as u64).div_ceil(BLOCK_RUNS) as usize;
        if acc.blocks == total {
            sink.case_done(self.exp, acc)
        } else {
            self.current = Some(acc);
            Ok(())
        }
    }
}

/// Options for running units.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// No progress bar.
    pub quiet: bool,
}

fn progress_bar(total: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(total);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs ({eta})") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb
}

/// Runs `units` in parallel and feeds each block, in unit order, to `feed`.
///
/// Workers (as many as rayon's current thread count) take units in order; a unit more than
/// `8 x workers` ahead of the next one to feed waits, which bounds the blocks held in
/// memory. Blocks are fed strictly in unit order, so the fold is the same for any thread
/// count and any scheduling.
pub fn run_units(
    exp: &Experiment,
    units: &[Unit],
    record: bool,
    options: RunOptions,
    feed: &mut dyn FnMut(BlockResult) -> Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    use std::collections::BTreeMap;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::{mpsc, Condvar, Mutex};

    let total: u64 = units
        .iter()
        .map(|u| {
            let runs = exp.cases[u.case].runs as u64;
            (runs - (u.block as u64 * BLOCK_RUNS)).min(BLOCK_RUNS)
        })
        .sum();
    let pb = progress_bar(total, options.quiet);
    pb.set_message(exp.name.clone());
    let workers = rayon::current_num_threads().max(1);
    let window = workers * 8;
    let next = AtomicUsize::new(0);
    let abort = AtomicBool::new(false);
    let fed = (Mutex::new(0usize), Condvar::new());
    let (tx, rx) = mpsc::channel::<(usize, Result<BlockResult, ExperimentError>)>();
    let mut outcome = Ok(());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (next, abort, fed, pb) = (&next, &abort, &fed, &pb);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= units.len() || abort.load(Ordering::SeqCst) {
                    break;
                }
                {
                    let mut done = fed.0.lock().unwrap_or_else(|e| e.into_inner());
                    while i >= *done + window && !abort.load(Ordering::SeqCst) {
                        done = fed.1.wait(done).unwrap_or_else(|e| e.into_inner());
                    }
                }
                let r = run_block(exp, units[i], record);
                if let Ok(b) = &r {
                    pb.inc(b.runs.len() as u64);
                }
                if tx.send((i, r)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let mut pending = BTreeMap::new();
        let mut expect = 0usize;
        for (i, r) in rx.iter() {
            if outcome.is_err() {
                continue;
            }
            pending.insert(i, r);
            while let Some(r) = pending.remove(&expect) {
                if let Err(e) = r.and_then(&mut *feed) {
                    outcome = Err(e);
                    abort.store(true, Ordering::SeqCst);
                    break;
                }
                expect += 1;
            }
            *fed.0.lock().unwrap_or_else(|e| e.into_inner()) = expect;
            fed.1.notify_all();
            if outcome.is_err() {
                // Wake the waiting workers so they see the abort flag.
                fed.1.notify_all();
            }
        }
    });
    pb.finish_and_clear();
    outcome
}

/// Runs the whole experiment and hands each finished case to `sink`. Returns run 0's
/// records of the cases in [`record_cases`], by case index, from the same simulations.
pub fn run_experiment(
    exp: &Experiment,
    options: RunOptions,
    sink: &mut dyn CaseSink,
) -> Result<Vec<(usize, RunRecorder)>, ExperimentError> {
    let all = units(exp);
    let mut agg = Aggregator::new(exp);
    let mut records = Vec::new();
    run_units(exp, &all, true, options, &mut |mut b| {
        if let Some(rec) = b.record.0.take() {
            records.push((b.case, rec));
        }
        agg.push(b, sink)
    })?;
    Ok(records)
}

#[derive(Debug, Serialize, Deserialize)]
struct ShardHeader {
    experiment: String,
    hash: String,
    shard: usize,
    shards: usize,
    first_unit: usize,
    end_unit: usize,
}

/// Runs shard `index` of `count` and writes its blocks to `path` (atomically).
pub fn run_shard(
    exp: &Experiment,
    index: usize,
    count: usize,
    path: &Path,
    options: RunOptions,
) -> Result<(), ExperimentError> {
    if count == 0 || index >= count {
        return Err(ExperimentError::Usage(format!("--shard {index}/{count}: needs 0 <= i < n")));
    }
    let all = units(exp);
    let range = shard_range(all.len(), index, count);
    let mut file = AtomicFile::create(path)?;
    let header = ShardHeader {
        experiment: exp.name.clone(),
        hash: format!("{:016x}", exp.hash),
        shard: index,
        shards: count,
        first_unit: range.start,
        end_unit: range.end,
    };
    let line = serde_json::to_string(&header).map_err(|e| ExperimentError::io(path, std::io::Error::other(e)))?;
    writeln!(file, "{line}").map_err(|e| ExperimentError::io(path, e))?;
    run_units(exp, &all[range], false, options, &mut |b| {
        let line = serde_json::to_string(&b).map_err(|e| ExperimentError::io(path, std::io::Error::other(e)))?;
        writeln!(file, "{line}").map_err(|e| ExperimentError::io(path, e))
    })?;
    file.commit()
}

/// Merges shard files (any order on the command line) into `sink`.
pub fn merge_shards(
    exp: &Experiment,
    paths: &[std::path::PathBuf],
    sink: &mut dyn CaseSink,
) -> Result<(), ExperimentError> {
    let all = units(exp);
    let mut headers = Vec::new();
    for p in paths {
        let f = std::fs::File::open(p).map_err(|e| ExperimentError::io(p, e))?;
        let mut first = String::new();
        BufReader::new(f).read_line(&mut first).map_err(|e| ExperimentError::io(p, e))?;
        let h: ShardHeader = serde_json::from_str(&first)
            .map_err(|e| ExperimentError::Shard { path: p.clone(), reason: format!("not a vsloss shard file: {e}") })?;
        if h.experiment != exp.name || h.hash != format!("{:016x}", exp.hash) {
            return Err(ExperimentError::Shard {
                path: p.clone(),
                reason: format!(
                    "was made by experiment `{}` with configuration hash {}, not `{}` {:016x}",
                    h.experiment, h.hash, exp.name, exp.hash
                ),
            });
        }
        headers.push((h, p.clone()));
    }
    headers.sort_by_key(|(h, _)| h.first_unit);
    let mut expected = 0;
    for (h, p) in &headers {
        if h.first_unit != expected {
            return Err(ExperimentError::Shard {
                path: p.clone(),
                reason: format!("units {expected}..{} are missing from the shard set (or duplicated)", h.first_unit),
            });
        }
        expected = h.end_unit;
    }
    if expected != all.len() {
        return Err(ExperimentError::Shard {
            path: headers.last().map(|(_, p)| p.clone()).unwrap_or_default(),
            reason: format!("the shards cover {expected} of {} units; some shards are missing", all.len()),
        });
    }
    let mut agg = Aggregator::new(exp);
    for (h, p) in &headers {
        let f = std::fs::File::open(p).map_err(|e| ExperimentError::io(p, e))?;
        let mut n = 0;
        for (lineno, line) in BufReader::new(f).lines().enumerate().skip(1) {
            let line = line.map_err(|e| ExperimentError::io(p, e))?;
            let b: BlockResult = serde_json::from_str(&line)
                .map_err(|e| ExperimentError::Shard { path: p.clone(), reason: format!("line {}: {e}", lineno + 1) })?;
            let u = all[h.first_unit + n];
            if (b.case, b.block) != (u.case, u.block) {
                return Err(ExperimentError::Shard {
                    path: p.clone(),
                    reason: format!("line {}: block out of order", lineno + 1),
                });
            }
            agg.push(b, sink)?;
            n += 1;
        }
        if h.first_unit + n != h.end_unit {
            return Err(ExperimentError::Shard {
                path: p.clone(),
                reason: format!(
                    "holds {n} blocks, its header promises {}: the shard is incomplete",
                    h.end_unit - h.first_unit
                ),
            });
        }
    }
    Ok(())
}

/// Cases whose run-0 records are needed: single-run cases and those drawn by record
/// figures.
pub fn record_cases(exp: &Experiment) -> Vec<usize> {
    let mut out: Vec<usize> = exp.cases.iter().enumerate().filter(|(_, c)| c.runs == 1).map(|(i, _)| i).collect();
    for f in &exp.figures {
        let name = match f {
            FigureSpec::Trajectory3d { case, .. }
            | FigureSpec::ImagePlane { case, .. }
            | FigureSpec::DepthTime { case, .. }
            | FigureSpec::FeaturesTime { case, .. } => case,
            _ => continue,
        };
        if let Some(i) = exp.cases.iter().position(|c| &c.name == name) {
            if !out.contains(&i) {
                out.push(i);
            }
        }
    }
    out.sort_unstable();
    out
}

/// The spec of run `run` of a case and a fresh estimator for it.
pub(crate) fn prepare_run(case: &Case, run: u64) -> Result<(CheckedRunSpec, Box<dyn DepthEstimator>), ExperimentError> {
    let spec = case.spec.with_run(run);
    let ctx = spec.estimator_context().map_err(|source| ExperimentError::Core { case: case.name.clone(), source })?;
    let est = case
        .estimator
        .checked
        .build(&ctx)
        .map_err(|source| ExperimentError::Estimator { case: case.name.clone(), source })?;
    Ok((spec, est))
}

/// Simulates run `run` of a case with full per-sample records.
pub fn record_run(case: &Case, run: u64) -> Result<RunRecorder, ExperimentError> {
    let (spec, mut est) = prepare_run(case, run)?;
    let mut rec = RunRecorder::default();
    simulate(&spec, est.as_mut(), &mut [(&mut rec, ObserverMode::Always)])
        .map_err(|source| ExperimentError::Core { case: case.name.clone(), source })?;
    Ok(rec)
}
