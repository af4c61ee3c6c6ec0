//! A bounded, robust Levenberg-Marquardt loop, shared by the iterative estimators.
//!
//! **Method.** Marquardt's damped Gauss-Newton: at the current point the problem builds its
//! normal equations `J^T W J`, `J^T W r` ([`LmProblem::linearize`], with the IRLS weights `W`
//! of a [`RobustKernel`]); each trial solves `(J^T W J + lambda diag(J^T W J + floor)) dx =
//! -J^T W r` and projects `x + dx` onto the box bounds ([`LmProblem::propose`]). A trial that
//! does not raise the cost is accepted and `lambda` shrinks tenfold; otherwise `lambda` grows
//! tenfold and the trial is retried from the same point. Projection keeps every iterate
//! inside the bounds; only cost-lowering projected steps are kept, so the cost never rises.
//! The loop owns the damping and the termination rules; the problem owns its parameters,
//! storage and the structure of its normal equations (dense fixed-size in [`DenseLm`], an
//! arrowhead for the focal refinement, [`super::schur`]).
//!
//! **Termination** ([`Termination`]): converged when the largest relative parameter change
//! of a step is at most `step_tolerance`, or an accepted step lowers the cost by at most
//! `cost_tolerance` times the cost, or lowers `sqrt(cost)` (the residual norm) by at most
//! `norm_tolerance` (a rejected step whose cost change is within these tolerances also
//! converges: only rounding rejected it); `max_iters` trial steps without that; stalled when `lambda` passes
//! `LAMBDA_MAX` without a decrease; failed when the equations cannot be solved or the cost
//! is undefined at the starting point. The best point so far is always the current one.
//!
//! **argmin.** [`LevenbergMarquardt`] is an argmin [`Solver`] (one trial step per
//! `next_iter`), so argmin's [`argmin::core::Executor`] and its observers can drive it; the
//! estimators call [`LevenbergMarquardt::minimize`] instead, which runs the same trial step
//! in a plain loop. The executor allocates on every run (an `Arc` for its interrupt flag,
//! its function-count map), which a per-point solve of about a microsecond cannot afford.
//!
//! **Reference.** K. Levenberg (1944), D. W. Marquardt, "An algorithm for least-squares
//! estimation of nonlinear parameters", SIAM J. Appl. Math. 11 (1963); Nocedal and Wright,
//! *Numerical Optimization*, 2nd ed., section 10.3; robust kernels and IRLS: Triggs et al.,
//! "Bundle adjustment: a modern synthesis" (1999), section 3.3; Zhang, "Parameter
//! estimation techniques" (1997), section 3 (Huber, Cauchy).
//!
//! ```
//! use nalgebra::{SMatrix, SVector, Vector2};
//! use vsloss_estimators::lsq::lm::{DenseLm, LevenbergMarquardt, LmConfig, ResidualBlocks, RobustKernel, Termination};
//!
//! /// Fits `y = a exp(b x)` to exact data: 2-D residuals `(model - y, 0)`.
//! struct Exp(Vec<(f64, f64)>);
//! impl ResidualBlocks<2> for Exp {
//!     fn residuals<F: FnMut(Vector2<f64>, &SMatrix<f64, 2, 2>)>(&self, p: &SVector<f64, 2>, mut f: F) -> Option<()> {
//!         for &(x, y) in &self.0 {
//!             let e = (p[1] * x).exp();
//!             f(Vector2::new(p[0] * e - y, 0.0), &SMatrix::<f64, 2, 2>::new(e, p[0] * x * e, 0.0, 0.0));
//!         }
//!         Some(())
//!     }
//! }
//! let data = (0..8).map(|k| { let x = 0.25 * k as f64; (x, 1.5 * (-0.7 * x).exp()) }).collect();
//! let mut problem = DenseLm::new(Exp(data), RobustKernel::Squared, SVector::from([1.0, 0.0]));
//! let report = LevenbergMarquardt::new(LmConfig::default()).minimize(&mut problem);
//! assert_eq!(report.termination, Termination::Converged);
//! assert!((problem.x()[0] - 1.5).abs() < 1e-9 && (problem.x()[1] + 0.7).abs() < 1e-9);
//! ```

use argmin::core::{Error as ArgminError, IterState, Problem, Solver, State, TerminationReason, KV};
use nalgebra::{Cholesky, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

use super::schur::DAMPING_FLOOR;

/// Damping never falls below this.
pub const LAMBDA_MIN: f64 = 1e-12;
/// Damping above this without a decrease: stalled.
pub const LAMBDA_MAX: f64 = 1e12;

/// The loss applied to each residual block's squared norm `s = |r|^2`: its cost `rho(s)`
/// and IRLS weight `rho'(s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum RobustKernel {
    /// Least squares: `rho(s) = s`.
    #[default]
    Squared,
    /// Huber: `s` up to `delta^2`, then `2 delta sqrt(s) - delta^2` (linear in `|r|`).
    Huber {
        /// Threshold on `|r|`, > 0.
        delta: f64,
    },
    /// Cauchy (Lorentzian): `c^2 ln(1 + s / c^2)`, weight `1 / (1 + s / c^2)`.
    Cauchy {
        /// Scale `c` on `|r|`, > 0.
        scale: f64,
    },
}

impl RobustKernel {
    /// `(rho(s), rho'(s))` for the squared norm `s`.
    #[inline(always)]
    pub fn cost_weight(&self, s: f64) -> (f64, f64) {
        match *self {
            RobustKernel::Squared => (s, 1.0),
            RobustKernel::Huber { delta } => {
                if s <= delta * delta {
                    (s, 1.0)
                } else {
                    let n = s.sqrt();
                    (2.0 * delta * n - delta * delta, delta / n)
                }
            }
            RobustKernel::Cauchy { scale } => {
                let c2 = scale * scale;
                ((c2 * (s / c2).ln_1p()), 1.0 / (1.0 + s / c2))
            }
        }
    }

    /// Whether the kernel's parameter is finite and positive (always for `Squared`).
    pub fn is_valid(&self) -> bool {
        match *self {
            RobustKernel::Squared => true,
            RobustKernel::Huber { delta: v } | RobustKernel::Cauchy { scale: v } => v.is_finite() && v > 0.0,
        }
    }
}

/// Stopping rules of [`LevenbergMarquardt`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LmConfig {
    /// Trial steps per solve (>= 1).
    pub max_iters: usize,
    /// Converged when a step's largest relative parameter change is at most this.
    pub step_tolerance: f64,
    /// Converged when an accepted step lowers the cost by at most this fraction (0: off).
    pub cost_tolerance: f64,
    /// Converged when an accepted step lowers `sqrt(cost)` by at most this (0: off).
    pub norm_tolerance: f64,
    /// Initial damping `lambda` (0: the first trial is a Gauss-Newton step).
    pub initial_damping: f64,
}

impl Default for LmConfig {
    fn default() -> Self {
        LmConfig {
            max_iters: 50,
            step_tolerance: 1e-10,
            cost_tolerance: 1e-14,
            norm_tolerance: 0.0,
            initial_damping: 1e-4,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// No solve ran.
    #[default]
    NotRun,
    /// A step or cost decrease fell below its tolerance.
    Converged,
    /// `max_iters` trial steps without convergence; the best point so far is kept.
    MaxIterations,
    /// No decrease even at the largest damping; the best point so far is kept.
    Stalled,
    /// The normal equations could not be solved, or the cost was undefined at the start.
    SolverFailure,
}

/// What one solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LmReport {
    /// Trial steps taken.
    pub iterations: usize,
    /// How it ended.
    pub termination: Termination,
    /// Cost at the starting point.
    pub initial_cost: f64,
    /// Cost at the final point.
    pub cost: f64,
}

/// A least-squares problem the loop can drive. The problem holds its parameters.
pub trait LmProblem {
    /// Builds the normal equations at the current parameters; returns the cost there, or
    /// `None` where it is undefined.
    fn linearize(&mut self) -> Option<f64>;
    /// Solves the normal equations damped by `lambda`, projects the new point onto the
    /// bounds and keeps it as the trial; returns the largest relative parameter change, or
    /// `None` if the damped equations cannot be solved.
    fn propose(&mut self, lambda: f64) -> Option<f64>;
    /// The cost at the trial point, `None` where undefined.
    fn trial_cost(&mut self) -> Option<f64>;
    /// Makes the trial point current.
    fn accept(&mut self);
}

impl<T: LmProblem + ?Sized> LmProblem for &mut T {
    fn linearize(&mut self) -> Option<f64> {
        (**self).linearize()
    }
    fn propose(&mut self, lambda: f64) -> Option<f64> {
        (**self).propose(lambda)
    }
    fn trial_cost(&mut self) -> Option<f64> {
        (**self).trial_cost()
    }
    fn accept(&mut self) {
        (**self).accept()
    }
}

/// The Levenberg-Marquardt loop and its running state (damping, cost, count).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevenbergMarquardt {
    config: LmConfig,
    lambda: f64,
    report: LmReport,
}

/// The argmin state [`LevenbergMarquardt`] runs with: the parameters live in the problem.
pub type LmState = IterState<(), (), (), (), (), f64>;

impl LevenbergMarquardt {
    /// A loop with these stopping rules.
    pub fn new(config: LmConfig) -> Self {
        LevenbergMarquardt { config, lambda: config.initial_damping, report: LmReport::default() }
    }

    /// Linearises at the starting point; `None` (and a failed report) if the cost is
    /// undefined there.
    fn start<P: LmProblem + ?Sized>(&mut self, problem: &mut P) -> Option<f64> {
        self.lambda = self.config.initial_damping;
        self.report = LmReport::default();
        match problem.linearize() {
            Some(c) => {
                self.report.initial_cost = c;
                self.report.cost = c;
                Some(c)
            }
            None => {
                self.report.termination = Termination::SolverFailure;
                None
            }
        }
    }

    /// One trial step; `Some` when the solve has ended.
    fn trial<P: LmProblem + ?Sized>(&mut self, problem: &mut P) -> Option<Termination> {
        let cfg = &self.config;
        if self.report.iterations >= cfg.max_iters {
            return Some(Termination::MaxIterations);
        }
        self.report.iterations += 1;
        let Some(rel_step) = problem.propose(self.lambda).filter(|s| s.is_finite()) else {
            return Some(Termination::SolverFailure);
        };
        let cost = self.report.cost;
        match problem.trial_cost() {
            Some(tc) if tc <= cost => {
                problem.accept();
                self.report.cost = tc;
                self.lambda = (self.lambda * 0.1).max(LAMBDA_MIN);
                let decrease = cost - tc;
                if rel_step <= cfg.step_tolerance
                    || decrease <= cfg.cost_tolerance * cost
                    || cost.sqrt() - tc.sqrt() <= cfg.norm_tolerance
                {
                    return Some(Termination::Converged);
                }
                problem.linearize().is_none().then_some(Termination::SolverFailure)
            }
            trial => {
                // At the minimum to tolerance, rounding alone can reject the step: a step as
                // small as the step tolerance, or a cost change within the cost tolerances.
                let within = trial.is_some_and(|tc| {
                    tc - cost <= cfg.cost_tolerance * cost || tc.sqrt() - cost.sqrt() <= cfg.norm_tolerance
                });
                if rel_step <= cfg.step_tolerance || within {
                    return Some(Termination::Converged);
                }
                self.lambda = (self.lambda * 10.0).max(LAMBDA_MIN);
                (self.lambda > LAMBDA_MAX).then_some(Termination::Stalled)
            }
        }
    }

    /// Minimises `problem` from its current parameters, which end at the best point found.
    pub fn minimize<P: LmProblem + ?Sized>(&mut self, problem: &mut P) -> LmReport {
        if self.start(problem).is_none() {
            return self.report;
        }
        self.report.termination = loop {
            if let Some(t) = self.trial(problem) {
                break t;
            }
        };
        self.report
    }

    /// The last solve's report.
    pub fn report(&self) -> LmReport {
        self.report
    }
}

impl<O: LmProblem> Solver<O, LmState> for LevenbergMarquardt {
    fn name(&self) -> &str {
        "Levenberg-Marquardt (vsloss)"
    }

    fn init(&mut self, problem: &mut Problem<O>, state: LmState) -> Result<(LmState, Option<KV>), ArgminError> {
        let p = problem.problem.as_mut().ok_or_else(|| ArgminError::msg("no problem"))?;
        let cost = self.start(p).ok_or_else(|| ArgminError::msg("the cost is undefined at the starting point"))?;
        Ok((state.cost(cost), None))
    }

    fn next_iter(&mut self, problem: &mut Problem<O>, state: LmState) -> Result<(LmState, Option<KV>), ArgminError> {
        let p = problem.problem.as_mut().ok_or_else(|| ArgminError::msg("no problem"))?;
        let end = self.trial(p);
        let state = state.cost(self.report.cost);
        Ok(match end {
            None => (state, None),
            Some(t) => {
                self.report.termination = t;
                let reason = match t {
                    Termination::Converged => TerminationReason::SolverConverged,
                    Termination::MaxIterations => TerminationReason::MaxItersReached,
                    Termination::Stalled => TerminationReason::SolverExit("stalled".into()),
                    Termination::NotRun | Termination::SolverFailure => {
                        return Err(ArgminError::msg("the damped normal equations cannot be solved"));
                    }
                };
                (state.terminate_with(reason), None)
            }
        })
    }
}

/// Residual blocks of a small dense problem with `N` parameters: 2-D residuals (image
/// errors, px) and their `2 x N` Jacobians.
pub trait ResidualBlocks<const N: usize> {
    /// Calls `f(r, J)` for each residual block at `x`; `None` where undefined (e.g. a point
    /// behind a camera).
    fn residuals<F: FnMut(Vector2<f64>, &SMatrix<f64, 2, N>)>(&self, x: &SVector<f64, N>, f: F) -> Option<()>;

    /// The residuals alone (for trial costs); by default through [`Self::residuals`].
    fn values<F: FnMut(Vector2<f64>)>(&self, x: &SVector<f64, N>, mut f: F) -> Option<()> {
        self.residuals(x, |r, _| f(r))
    }
}

/// A dense fixed-size problem for [`LevenbergMarquardt`]: residual blocks, a kernel and
/// box bounds on the parameters.
#[derive(Debug, Clone)]
pub struct DenseLm<const N: usize, R> {
    /// The residuals.
    pub residuals: R,
    kernel: RobustKernel,
    lower: SVector<f64, N>,
    upper: SVector<f64, N>,
    /// The relative step of component `k` is `|dx_k| / (scale_k + |x_k|)`.
    scale: SVector<f64, N>,
    x: SVector<f64, N>,
    trial: SVector<f64, N>,
    hessian: SMatrix<f64, N, N>,
    gradient: SVector<f64, N>,
}

impl<const N: usize, R: ResidualBlocks<N>> DenseLm<N, R> {
    /// Unbounded, starting at `x0`, with relative steps measured against `|x_k|` alone.
    pub fn new(residuals: R, kernel: RobustKernel, x0: SVector<f64, N>) -> Self {
        DenseLm {
            residuals,
            kernel,
            lower: SVector::from_element(f64::NEG_INFINITY),
            upper: SVector::from_element(f64::INFINITY),
            scale: SVector::zeros(),
            x: x0,
            trial: x0,
            hessian: SMatrix::zeros(),
            gradient: SVector::zeros(),
        }
    }

    /// Box bounds `lower <= x <= upper` (the start is projected onto them).
    pub fn with_bounds(mut self, lower: SVector<f64, N>, upper: SVector<f64, N>) -> Self {
        self.lower = lower;
        self.upper = upper;
        self.x = self.x.zip_zip_map(&lower, &upper, |v, lo, hi| v.max(lo).min(hi));
        self
    }

    /// Scales of the relative step: `|dx_k| / (scale_k + |x_k|)`.
    pub fn with_step_scale(mut self, scale: SVector<f64, N>) -> Self {
        self.scale = scale;
        self
    }

    /// Restarts from `x0` (projected), keeping the residuals' storage.
    pub fn restart(&mut self, x0: SVector<f64, N>) {
        self.x = x0.zip_zip_map(&self.lower, &self.upper, |v, lo, hi| v.max(lo).min(hi));
    }

    /// The current (after a solve, the best) parameters.
    pub fn x(&self) -> &SVector<f64, N> {
        &self.x
    }

    /// `J^T W J` at the last linearisation.
    pub fn normal_matrix(&self) -> &SMatrix<f64, N, N> {
        &self.hessian
    }

    /// The kernel.
    pub fn kernel(&self) -> RobustKernel {
        self.kernel
    }
}

impl<const N: usize, R: ResidualBlocks<N>> LmProblem for DenseLm<N, R> {
    fn linearize(&mut self) -> Option<f64> {
        let (mut h, mut g, mut cost) = (SMatrix::<f64, N, N>::zeros(), SVector::<f64, N>::zeros(), 0.0);
        let kernel = self.kernel;
        self.residuals.residuals(&self.x, |r, j| {
            let (c, w) = kernel.cost_weight(r.norm_squared());
            cost += c;
            let jt = j.transpose();
            h += w * jt * j;
            g += w * jt * r;
        })?;
        self.hessian = h;
        self.gradient = g;
        cost.is_finite().then_some(cost)
    }

    fn propose(&mut self, lambda: f64) -> Option<f64> {
        let mut damped = self.hessian;
        for k in 0..N {
            damped[(k, k)] += lambda * (self.hessian[(k, k)] + DAMPING_FLOOR);
        }
        // Components at a bound that the step would push out of it are held there and the
        // step re-solved for the others (an active set, at most N passes).
        let mut held = [false; N];
        let mut dx = SVector::<f64, N>::zeros();
        for _ in 0..N {
            let (mut h, mut g) = (damped, self.gradient);
            for k in (0..N).filter(|&k| held[k]) {
                h.row_mut(k).fill(0.0);
                h.column_mut(k).fill(0.0);
                h[(k, k)] = 1.0;
                g[k] = 0.0;
            }
            dx = -Cholesky::new(h)?.solve(&g);
            let mut newly_held = false;
            for k in 0..N {
                let pushes_out =
                    (self.x[k] <= self.lower[k] && dx[k] < 0.0) || (self.x[k] >= self.upper[k] && dx[k] > 0.0);
                if !held[k] && pushes_out {
                    held[k] = true;
                    newly_held = true;
                }
            }
            if !newly_held {
                break;
            }
        }
        let mut rel = 0.0f64;
        for k in 0..N {
            let v = (self.x[k] + dx[k]).max(self.lower[k]).min(self.upper[k]);
            let (change, size) = ((v - self.x[k]).abs(), self.scale[k] + self.x[k].abs());
            // A step away from 0 with no scale counts as a full relative change.
            rel = rel.max(if size > 0.0 {
                change / size
            } else if change > 0.0 {
                1.0
            } else {
                0.0
            });
            self.trial[k] = v;
        }
        Some(rel)
    }

    fn trial_cost(&mut self) -> Option<f64> {
        let mut cost = 0.0;
        let kernel = self.kernel;
        self.residuals.values(&self.trial, |r| cost += kernel.cost_weight(r.norm_squared()).0)?;
        cost.is_finite().then_some(cost)
    }

    fn accept(&mut self) {
        self.x = self.trial;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use argmin::core::observers::{Observe, ObserverMode};
    use argmin::core::Executor;
    use std::sync::{Arc, Mutex};

    /// Rosenbrock as residuals `(10 (y - x^2), 1 - x)`.
    struct Rosenbrock;
    impl ResidualBlocks<2> for Rosenbrock {
        fn residuals<F: FnMut(Vector2<f64>, &SMatrix<f64, 2, 2>)>(&self, p: &SVector<f64, 2>, mut f: F) -> Option<()> {
            let (x, y) = (p[0], p[1]);
            f(Vector2::new(10.0 * (y - x * x), 1.0 - x), &SMatrix::<f64, 2, 2>::new(-20.0 * x, 10.0, -1.0, 0.0));
            Some(())
        }
    }

    /// A line `y = a + b x` with one gross outlier, as 1-D residuals in 2-D blocks.
    struct Line(Vec<(f64, f64)>);
    impl ResidualBlocks<2> for Line {
        fn residuals<F: FnMut(Vector2<f64>, &SMatrix<f64, 2, 2>)>(&self, p: &SVector<f64, 2>, mut f: F) -> Option<()> {
            for &(x, y) in &self.0 {
                f(Vector2::new(p[0] + p[1] * x - y, 0.0), &SMatrix::<f64, 2, 2>::new(1.0, x, 0.0, 0.0));
            }
            Some(())
        }
    }

    fn line_with_outlier() -> Line {
        let mut pts: Vec<(f64, f64)> = (0..20).map(|k| (k as f64, 2.0 + 0.5 * k as f64)).collect();
        pts[7].1 += 100.0;
        Line(pts)
    }

    #[test]
    fn converges_on_rosenbrock_from_afar() {
        let mut p = DenseLm::new(Rosenbrock, RobustKernel::Squared, SVector::from([-1.2, 1.0]));
        let report = LevenbergMarquardt::new(LmConfig::default()).minimize(&mut p);
        assert_eq!(report.termination, Termination::Converged, "{report:?}");
        assert!((p.x()[0] - 1.0).abs() < 1e-8 && (p.x()[1] - 1.0).abs() < 1e-8, "{:?}", p.x());
        assert!(report.cost < 1e-20 && report.initial_cost > 1.0);
    }

    #[test]
    fn bounds_hold_and_the_constrained_minimum_is_found() {
        // min (x - 1)^2 + 100 (y - x^2)^2 with x <= 0.5: the minimum is at x = 0.5, y = 0.25.
        let mut p = DenseLm::new(Rosenbrock, RobustKernel::Squared, SVector::from([-1.2, 1.0]))
            .with_bounds(SVector::from([-2.0, -2.0]), SVector::from([0.5, 2.0]));
        let report = LevenbergMarquardt::new(LmConfig::default()).minimize(&mut p);
        assert_eq!(report.termination, Termination::Converged, "{report:?}");
        assert!((p.x()[0] - 0.5).abs() < 1e-9 && (p.x()[1] - 0.25).abs() < 1e-9, "{:?}", p.x());
    }

    #[test]
    fn robust_kernels_ignore_an_outlier_and_least_squares_does_not() {
        let fit = |kernel| {
            let mut p = DenseLm::new(line_with_outlier(), kernel, SVector::from([0.0, 0.0]));
            let cfg = LmConfig { max_iters: 200, ..LmConfig::default() };
            let r = LevenbergMarquardt::new(cfg).minimize(&mut p);
            assert_eq!(r.termination, Termination::Converged, "{kernel:?}: {r:?}");
            *p.x()
        };
        let ls = fit(RobustKernel::Squared);
        assert!((ls[0] - 2.0).abs() > 1.0, "least squares: {ls:?}");
        // Huber: the outlier's influence is bounded, not removed (its residual stays
        // beyond delta and pulls with weight delta). Cauchy re-descends: nearly removed.
        let huber = fit(RobustKernel::Huber { delta: 1.0 });
        assert!((huber[0] - 2.0).abs() < 0.2 && (huber[1] - 0.5).abs() < 0.02, "Huber: {huber:?}");
        let cauchy = fit(RobustKernel::Cauchy { scale: 1.0 });
        assert!((cauchy[0] - 2.0).abs() < 1e-2 && (cauchy[1] - 0.5).abs() < 1e-3, "Cauchy: {cauchy:?}");
    }

    #[test]
    fn kernels_match_their_formulas() {
        let h = RobustKernel::Huber { delta: 2.0 };
        assert_eq!(h.cost_weight(1.0), (1.0, 1.0));
        let (c, w) = h.cost_weight(9.0);
        assert!((c - (2.0 * 2.0 * 3.0 - 4.0)).abs() < 1e-15 && (w - 2.0 / 3.0).abs() < 1e-15);
        let (c, w) = RobustKernel::Cauchy { scale: 2.0 }.cost_weight(4.0);
        assert!((c - 4.0 * 2f64.ln()).abs() < 1e-15 && (w - 0.5).abs() < 1e-15);
        // The weight is d rho / d s (finite difference).
        for k in [h, RobustKernel::Cauchy { scale: 0.7 }] {
            let s = 5.3;
            let fd = (k.cost_weight(s + 1e-6).0 - k.cost_weight(s - 1e-6).0) / 2e-6;
            assert!((fd - k.cost_weight(s).1).abs() < 1e-8, "{k:?}");
        }
        assert!(!RobustKernel::Huber { delta: 0.0 }.is_valid() && RobustKernel::Squared.is_valid());
    }

    #[test]
    fn stalls_and_iteration_limits_are_reported() {
        let mut p = DenseLm::new(Rosenbrock, RobustKernel::Squared, SVector::from([-1.2, 1.0]));
        let r = LevenbergMarquardt::new(LmConfig { max_iters: 3, ..LmConfig::default() }).minimize(&mut p);
        assert_eq!((r.termination, r.iterations), (Termination::MaxIterations, 3));
        assert!(r.cost < r.initial_cost);
        // A cost undefined at the start.
        struct Undefined;
        impl ResidualBlocks<1> for Undefined {
            fn residuals<F: FnMut(Vector2<f64>, &SMatrix<f64, 2, 1>)>(&self, _: &SVector<f64, 1>, _: F) -> Option<()> {
                None
            }
        }
        let mut p = DenseLm::new(Undefined, RobustKernel::Squared, SVector::from([0.0]));
        assert_eq!(
            LevenbergMarquardt::new(LmConfig::default()).minimize(&mut p).termination,
            Termination::SolverFailure
        );
        // A problem whose cost rises in every direction it is pushed: stalled.
        struct Liar;
        impl LmProblem for Liar {
            fn linearize(&mut self) -> Option<f64> {
                Some(1.0)
            }
            fn propose(&mut self, _: f64) -> Option<f64> {
                Some(1.0)
            }
            fn trial_cost(&mut self) -> Option<f64> {
                Some(2.0)
            }
            fn accept(&mut self) {}
        }
        let r = LevenbergMarquardt::new(LmConfig { max_iters: 1000, ..LmConfig::default() }).minimize(&mut Liar);
        assert_eq!(r.termination, Termination::Stalled);
    }

    /// Counts iterations an argmin observer sees.
    struct Count(Arc<Mutex<Vec<f64>>>);
    impl Observe<LmState> for Count {
        fn observe_iter(&mut self, state: &LmState, _kv: &KV) -> Result<(), ArgminError> {
            self.0.lock().unwrap().push(state.get_cost());
            Ok(())
        }
    }

    #[test]
    fn argmins_executor_and_observers_drive_the_same_loop() {
        let start = SVector::from([-1.2, 1.0]);
        let mut direct = DenseLm::new(Rosenbrock, RobustKernel::Squared, start);
        let report = LevenbergMarquardt::new(LmConfig::default()).minimize(&mut direct);

        let mut through_argmin = DenseLm::new(Rosenbrock, RobustKernel::Squared, start);
        let costs = Arc::new(Mutex::new(Vec::new()));
        let result = Executor::new(&mut through_argmin, LevenbergMarquardt::new(LmConfig::default()))
            .configure(|s| s.max_iters(50))
            .add_observer(Count(costs.clone()), ObserverMode::Always)
            .ctrlc(false)
            .timer(false)
            .run()
            .unwrap();
        assert_eq!(result.state.get_termination_reason(), Some(&TerminationReason::SolverConverged));
        assert_eq!(result.state.get_iter() as usize, report.iterations);
        assert_eq!(through_argmin.x(), direct.x());
        let costs = costs.lock().unwrap();
        assert_eq!(costs.len(), report.iterations);
        assert_eq!(*costs.last().unwrap(), report.cost);
        assert!(costs.windows(2).all(|w| w[1] <= w[0]), "the cost never rises");
    }
}
