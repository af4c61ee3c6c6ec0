//! Finished cases: per-sample series, per-case summaries, and their tidy CSV and markdown
//! tables.

use std::fmt::Write as _;
use std::io::Write;

use crate::config::Experiment;
use crate::engine::{CaseAccumulator, CaseSink};
use crate::error::ExperimentError;
use crate::output::AtomicFile;

/// Statistics over runs of one point at one sample, finalised.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesRow {
    /// Sample index.
    pub sample: usize,
    /// Time, s.
    pub time: f64,
    /// Point.
    pub point: usize,
    /// Runs that reached the sample.
    pub runs: u64,
    /// Runs with a valid estimate.
    pub valid: u64,
    /// Runs with an invalid (non-finite, non-positive) estimate.
    pub invalid: u64,
    /// Mean true depth, m.
    pub true_depth: Option<f64>,
    /// Mean, variance, median, first and third quartiles of the estimate, m / m^2.
    pub estimate: [Option<f64>; 5],
    /// The same for the error `z_hat - z`.
    pub error: [Option<f64>; 5],
    /// Root mean square of the error over runs, m.
    pub error_rms: Option<f64>,
    /// Mean NEES.
    pub nees: Option<f64>,
    /// RMS error of the depth Algorithm 1 holds, m.
    pub held_error_rms: Option<f64>,
    /// RMS reconstruction error of predicted features, px.
    pub reconstruction_rms_px: Option<f64>,
}

/// Per-case summary over runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Summary {
    /// Runs.
    pub runs: usize,
    /// Runs stopped as diverged.
    pub diverged: usize,
    /// Fraction of runs with a final feature error under 1 px.
    pub success_rate: f64,
    /// RMSE of valid estimates in the RMSE window, pooled over runs, m.
    pub rmse_m: Option<f64>,
    /// Median convergence time (within 5 %, staying) over converged runs, s.
    pub convergence_time_s: Option<f64>,
    /// Runs that converged.
    pub converged_runs: usize,
    /// Mean final `|held depth - true depth|`, m.
    pub final_abs_error_m: Option<f64>,
    /// Invalid estimates over measured point-samples with a full window.
    pub invalid_fraction: Option<f64>,
    /// Missing (rejected) estimates over the same.
    pub missing_fraction: Option<f64>,
    /// Valid, missing and invalid counts.
    pub counts: [u64; 3],
    /// Degenerate-motion rejections.
    pub rejected_degenerate: u64,
    /// Solver iterations per attempted update.
    pub iterations_per_update: Option<f64>,
    /// Iterative solves that met their tolerance, and that stopped at their iteration
    /// limit (the termination reasons of iterative estimators).
    pub solver_terminations: [u64; 2],
    /// RMS reconstruction error during losses, all points, px.
    pub reconstruction_rmse_px: Option<f64>,
    /// Mean NEES over estimates with a variance.
    pub nees: Option<f64>,
    /// Median over runs of the median `update` time, us (timing, not deterministic).
    pub median_update_us: Option<f64>,
}

impl Summary {
    /// A metric by its name in [`crate::figspec::METRICS`].
    pub fn metric(&self, name: &str) -> Option<f64> {
        match name {
            "rmse_m" => self.rmse_m,
            "final_abs_error_m" => self.final_abs_error_m,
            "convergence_time_s" => self.convergence_time_s,
            "invalid_fraction" => self.invalid_fraction,
            "missing_fraction" => self.missing_fraction,
            "success_rate" => Some(self.success_rate),
            "reconstruction_rmse_px" => self.reconstruction_rmse_px,
            "nees" => self.nees,
            _ => None,
        }
    }
}

/// A finished case.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseReport {
    /// Case index.
    pub index: usize,
    /// Case name.
    pub name: String,
    /// Legend label.
    pub label: String,
    /// Estimator name.
    pub estimator: String,
    /// Grid coordinates.
    pub grid: Vec<(String, String)>,
    /// Scenario x estimator coordinates, with an estimator axis.
    pub axis: Option<crate::config::AxisCoords>,
    /// Per run, in run order: the score of the valid estimates and of the held depth.
    pub run_scores: Vec<[crate::engine::RunScore; 2]>,
    /// Points.
    pub n_points: usize,
    /// Per sample and point, sample-major.
    pub series: Vec<SeriesRow>,
    /// Summary.
    pub summary: Summary,
}

impl CaseReport {
    /// The series of one point.
    pub fn point(&self, point: usize) -> impl Iterator<Item = &SeriesRow> + '_ {
        self.series.iter().filter(move |r| r.point == point)
    }
}

/// The median, `None` for no values.
pub(crate) fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Finalises an accumulated case.
pub fn finalise(exp: &Experiment, acc: &CaseAccumulator) -> CaseReport {
    let case = &exp.cases[acc.case];
    let n = case.spec.scenario.landmark.len();
    let te = case.spec.scenario.sampling_period;
    let mut series = Vec::with_capacity(acc.samples.len());
    let mut recon = crate::stats::Moments::default();
    let mut nees = crate::stats::Moments::default();
    for (idx, s) in acc.samples.iter().enumerate() {
        recon.merge(&s.reconstruction_px);
        nees.merge(&s.nees);
        if s.runs == 0 {
            continue;
        }
        let quart = |h: &crate::stats::Histogram| [h.quantile(0.5), h.quantile(0.25), h.quantile(0.75)];
        let qe = quart(&s.estimate_hist);
        let qr = quart(&s.error_hist);
        series.push(SeriesRow {
            sample: idx / n,
            time: (idx / n) as f64 * te,
            point: idx % n,
            runs: s.runs,
            valid: s.valid,
            invalid: s.invalid,
            true_depth: s.true_depth.mean(),
            estimate: [s.estimate.mean(), s.estimate.variance(), qe[0], qe[1], qe[2]],
            error: [s.error.mean(), s.error.variance(), qr[0], qr[1], qr[2]],
            error_rms: s.error.rms(),
            nees: s.nees.mean(),
            held_error_rms: s.held_error.rms(),
            reconstruction_rms_px: s.reconstruction_px.rms(),
        });
    }
    let runs = &acc.runs;
    let conv: Vec<f64> = runs.iter().filter_map(|r| r.convergence_time_s).collect();
    let finals: Vec<f64> = runs.iter().filter_map(|r| r.final_abs_error_m).collect();
    let (valid, missing, invalid) =
        runs.iter().fold((0, 0, 0), |(a, b, c), r| (a + r.valid, b + r.missing, c + r.invalid));
    let judged = valid + missing + invalid;
    let attempts: u64 = runs.iter().map(|r| r.estimator.attempts).sum();
    let iterations: u64 = runs.iter().map(|r| r.estimator.iterations).sum();
    let summary = Summary {
        runs: runs.len(),
        diverged: runs.iter().filter(|r| !r.completed).count(),
        success_rate: runs.iter().filter(|r| r.success).count() as f64 / runs.len().max(1) as f64,
        rmse_m: acc.window_error.rms(),
        converged_runs: conv.len(),
        convergence_time_s: median(conv),
        final_abs_error_m: (!finals.is_empty()).then(|| finals.iter().sum::<f64>() / finals.len() as f64),
        invalid_fraction: (judged > 0).then(|| invalid as f64 / judged as f64),
        missing_fraction: (judged > 0).then(|| missing as f64 / judged as f64),
        counts: [valid, missing, invalid],
        rejected_degenerate: runs.iter().map(|r| r.estimator.rejected_degenerate).sum(),
        iterations_per_update: (attempts > 0 && iterations > 0).then(|| iterations as f64 / attempts as f64),
        solver_terminations: [
            runs.iter().map(|r| r.estimator.solver_converged).sum(),
            runs.iter().map(|r| r.estimator.solver_max_iterations).sum(),
        ],
        reconstruction_rmse_px: recon.rms(),
        nees: nees.mean(),
        median_update_us: median(runs.iter().map(|r| r.median_update_ns as f64 / 1e3).collect()),
    };
    CaseReport {
        index: acc.case,
        name: case.name.clone(),
        label: case.label.clone(),
        estimator: case.estimator.name.clone(),
        grid: case.grid.clone(),
        axis: case.axis.clone(),
        run_scores: runs.iter().map(|r| [r.estimate_score, r.held_score]).collect(),
        n_points: n,
        series,
        summary,
    }
}

fn num(buf: &mut String, v: Option<f64>) {
    if let Some(v) = v.filter(|v| v.is_finite()) {
        let _ = write!(buf, "{v}");
    }
}

fn csv_field(s: &str) -> String {
    if s.contains(',') || s.contains('"') || s.contains('\n') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Header of the per-sample statistics CSV.
pub const SERIES_HEADER: &str = "case,sample,time,point,runs,valid,no_estimate,invalid,true_depth,estimate_mean,estimate_var,estimate_median,estimate_q1,estimate_q3,error_mean,error_var,error_median,error_q1,error_q3,error_rms,nees_mean,held_error_rms,reconstruction_rms_px";

/// Writes one case's series rows.
pub fn write_series<W: Write>(out: &mut W, report: &CaseReport) -> std::io::Result<()> {
    let mut line = String::with_capacity(256);
    let name = csv_field(&report.name);
    for r in &report.series {
        line.clear();
        let _ = write!(
            line,
            "{name},{},{},{},{},{},{},{},",
            r.sample,
            r.time,
            r.point,
            r.runs,
            r.valid,
            r.runs - r.valid,
            r.invalid
        );
        num(&mut line, r.true_depth);
        for v in r.estimate.iter().chain(&r.error) {
            line.push(',');
            num(&mut line, *v);
        }
        for v in [r.error_rms, r.nees, r.held_error_rms, r.reconstruction_rms_px] {
            line.push(',');
            num(&mut line, v);
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// The summary CSV (deterministic: no timing).
pub fn summary_csv(exp: &Experiment, reports: &[CaseReport]) -> String {
    let mut s = String::from("case,label,estimator");
    for a in &exp.axes {
        let _ = write!(s, ",{}", csv_field(&a.key));
    }
    s.push_str(",runs,diverged,success_rate,rmse_m,convergence_time_s,converged_runs,final_abs_error_m,valid,missing,invalid,invalid_fraction,missing_fraction,rejected_degenerate,iterations_per_update,solver_converged,solver_max_iterations,reconstruction_rmse_px,nees\n");
    for r in reports {
        let m = &r.summary;
        let _ = write!(s, "{},{},{}", csv_field(&r.name), csv_field(&r.label), r.estimator);
        for (_, v) in &r.grid {
            let _ = write!(s, ",{}", csv_field(v));
        }
        let _ = write!(s, ",{},{},{}", m.runs, m.diverged, m.success_rate);
        for v in [m.rmse_m, m.convergence_time_s] {
            s.push(',');
            num(&mut s, v);
        }
        let _ = write!(s, ",{},", m.converged_runs);
        num(&mut s, m.final_abs_error_m);
        let _ = write!(s, ",{},{},{},", m.counts[0], m.counts[1], m.counts[2]);
        num(&mut s, m.invalid_fraction);
        s.push(',');
        num(&mut s, m.missing_fraction);
        let _ = write!(s, ",{},", m.rejected_degenerate);
        num(&mut s, m.iterations_per_update);
        let _ = write!(s, ",{},{},", m.solver_terminations[0], m.solver_terminations[1]);
        num(&mut s, m.reconstruction_rmse_px);
        s.push(',');
        num(&mut s, m.nees);
        s.push('\n');
    }
    s
}

/// Formats a value with 4 significant digits, or `n/a`.
pub fn sig(v: Option<f64>) -> String {
    match v.filter(|v| v.is_finite()) {
        None => "n/a".into(),
        Some(0.0) => "0".into(),
        Some(v) if v.abs() >= 1e-3 && v.abs() < 1e5 => {
            let digits = (3 - v.abs().log10().floor() as i32).max(0) as usize;
            format!("{v:.digits$}")
        }
        Some(v) => format!("{v:.3e}"),
    }
}

/// The summary as a markdown table (deterministic: no timing unless `timing`).
pub fn summary_markdown(exp: &Experiment, reports: &[CaseReport], timing: bool) -> String {
    let mut s = String::new();
    let _ = write!(s, "| case | label | estimator |");
    for a in &exp.axes {
        let _ = write!(s, " {} |", a.key);
    }
    s.push_str(" runs | success | RMSE (m) | conv. time (s) | converged | final err (m) | missing | invalid | recon. RMSE (px) | NEES |");
    if timing {
        s.push_str(" update (us) | margin vs T_e |");
    }
    s.push('\n');
    let cols = 3 + exp.axes.len() + 10 + if timing { 2 } else { 0 };
    s.push('|');
    for _ in 0..cols {
        s.push_str("---|");
    }
    s.push('\n');
    for r in reports {
        let m = &r.summary;
        let _ = write!(s, "| {} | {} | {} |", r.name, r.label, r.estimator);
        for (_, v) in &r.grid {
            let _ = write!(s, " {v} |");
        }
        let _ = write!(
            s,
            " {} | {:.0} % | {} | {} | {}/{} | {} | {} | {} | {} | {} |",
            m.runs,
            100.0 * m.success_rate,
            sig(m.rmse_m),
            sig(m.convergence_time_s),
            m.converged_runs,
            m.runs,
            sig(m.final_abs_error_m),
            m.counts[1],
            m.counts[2],
            sig(m.reconstruction_rmse_px),
            sig(m.nees)
        );
        if timing {
            let te_us = exp.cases[r.index].spec.scenario.sampling_period * 1e6;
            let margin = m.median_update_us.map(|u| te_us / u.max(1e-3));
            let _ = write!(
                s,
                " {} | {} |",
                sig(m.median_update_us),
                margin.map_or("n/a".into(), |x| format!("{}x", sig(Some(x))))
            );
        }
        s.push('\n');
    }
    s
}

/// A [`CaseSink`] that finalises cases, streams their series to a CSV and keeps the
/// reports.
pub struct Collector {
    series_csv: Option<AtomicFile>,
    /// Finished cases, in case order.
    pub reports: Vec<CaseReport>,
}

impl Collector {
    /// Streams series to `series_path` when given.
    pub fn new(series_path: Option<&std::path::Path>) -> Result<Self, ExperimentError> {
        let series_csv = match series_path {
            Some(p) => {
                let mut f = AtomicFile::create(p)?;
                writeln!(f, "{SERIES_HEADER}").map_err(|e| ExperimentError::io(p, e))?;
                Some(f)
            }
            None => None,
        };
        Ok(Collector { series_csv, reports: Vec::new() })
    }

    /// Commits the series file and returns a collector that only holds the reports.
    pub fn into_committed(self) -> Result<Collector, ExperimentError> {
        if let Some(f) = self.series_csv {
            f.commit()?;
        }
        Ok(Collector { series_csv: None, reports: self.reports })
    }
}

impl CaseSink for Collector {
    fn case_done(&mut self, exp: &Experiment, acc: CaseAccumulator) -> Result<(), ExperimentError> {
        let report = finalise(exp, &acc);
        if let Some(f) = &mut self.series_csv {
            write_series(f, &report).map_err(|e| ExperimentError::io("series csv", e))?;
        }
        self.reports.push(report);
        Ok(())
    }
}
