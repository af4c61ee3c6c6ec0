//! `argmin-ls`: iterative least squares with argmin's Gauss-Newton method, on criterion
//! (19) or on the multi-view reprojection error.
//!
//! **Method.** For each point with a full window of `n_pc` past measured frames, one
//! Gauss-Newton solve ([`argmin::solver::gaussnewton::GaussNewton`], full steps) per sample,
//! selected by `criterion`:
//! - `"eq19"`: criterion (19) itself. The residuals are `a_X + b_X u - X~` and
//!   `a_Y + b_Y u - Y~` per past frame (eqs. 17-18 written affine in `u = 1/z`, MATH.md
//!   finding 3), the unknown is the inverse depth `u`, started from the point's previous
//!   estimate or, cold, from the desired depth `Z*`. Being linear in `u`, it converges in
//!   one step to the `exact-ls` minimiser; a second step confirms it. This criterion exists
//!   to check the iterative machinery against the closed form.
//! - `"reprojection"`: multi-view reprojection. The unknown is the point's 3D position in
//!   the current camera frame `F_C(t)`, in inverse-depth form `p = (m_x, m_y, 1) / rho`
//!   (smooth through small parallax and through `rho = 0`). The residuals are the pixel
//!   reprojection errors in the current image, `f m - (X~, Y~)`, and in each past image,
//!   `proj(R_j (p - T_j)) - (X_j, Y_j)` with `R_j`, `T_j` of `H_C(tj)/C(t)` from odometry.
//!   Under i.i.d. Gaussian pixel noise this is the maximum-likelihood estimate; unlike (19)
//!   it does not take the past features as exact. It is warm-started from the `exact-ls`
//!   solution and the current measured feature. The output is `z = 1/rho`.
//!
//! A solve counts as converged when argmin's stopping rule fires (the residual norm changes
//! by less than `cost_tolerance` px between iterations); the estimate is then argmin's best
//! iterate. A variance is given from the Gauss-Newton normal matrix with the nominal pixel
//! noise: `var(u) = 2 sigma^2 / sum b^2` for eq19 (as `exact-ls`), `sigma^2 [(J^T J)^-1]_rho`
//! for reprojection, and `var(z) = z^4 var(u)` (first order).
//!
//! **Reference.** Criterion (19) and eqs. 14-18 of Durand Petiteville et al., section III.B;
//! the affine form is MATH.md finding 3, `H^ij` and `T` as in finding 2. The reprojection
//! criterion is standard multi-view triangulation (Hartley and Zisserman, *Multiple View
//! Geometry*, 2nd ed., section 12.1 and appendix A6 on Gauss-Newton).
//!
//! **Frames and units.** Features in pixels centred on the principal point; `H_C(tj)/C(t)`
//! from the odometry poses (eq. 6), `T = -R^T t` in metres (the `t_j` camera centre in
//! `F_C(t)`); `f` the focal length the robot believes, px. Residuals and `cost_tolerance`
//! are in pixels. The output is the camera-frame `z` of the point at `t`, m; the variance
//! m^2. Odometry is taken as exact in both criteria.
//!
//! **Failure modes.** Fewer than `n_pc` frames: [`NoEstimate::TooFewFrames`]. The shared
//! [`DegeneracyRule`] (its excitation floor, and its noise-aware test taken at the point's
//! desired depth `Z*`, [`DegeneracyRule::judge_at`]) depends on the window only, so it is
//! applied before solving: [`NoEstimate::DegenerateMotion`], counted in
//! `rejected_degenerate`; its depth range is applied to the solution:
//! [`NoEstimate::Rejected`]. A solve that errors (singular normal matrix, a past camera
//! with the point on its image plane), stops at `max_iters` without meeting its tolerance
//! (counted in `solver_max_iterations`) or ends non-finite gives
//! [`NoEstimate::SolverFailure`]; these and range rejections are counted in
//! `rejected_other`. Plain Gauss-Newton has no damping: it relies on the warm start and on
//! degenerate windows being rejected before the solve.
//!
//! ```
//! use vsloss_core::{DepthEstimate, DepthEstimator, EstimatorContext, Observation};
//! use vsloss_estimators::argmin_ls::{ArgminLs, ArgminLsConfig, Criterion};
//!
//! let (camera, track) = vsloss_core::synthetic::demo_track(6);
//! let ctx = EstimatorContext {
//!     n_points: 4, sampling_period: 0.05, focal: camera.focal,
//!     pixel_sigma: 0.0, odometry_sigma: 0.0, desired_depths: vec![1.0; 4],
//! };
//! for criterion in [Criterion::Eq19, Criterion::Reprojection] {
//!     let config = ArgminLsConfig { n_pc: 5, criterion, ..Default::default() };
//!     let mut est = ArgminLs::new(config, &ctx).unwrap();
//!     let mut out = vec![DepthEstimate::valid(1.0); 4];
//!     for s in &track {
//!         let obs = Observation { sample: s.sample, time: s.sample as f64 * 0.05,
//!             features: &s.features, odometry: &s.pose, screw: &s.screw };
//!         est.update(&obs, &mut out);
//!     }
//!     let last = track.last().unwrap();
//!     for (e, z) in out.iter().zip(&last.depths) {
//!         // Observed: 3e-15 m.
//!         assert!((e.depth().unwrap() - z).abs() < 1e-12);
//!     }
//!     assert_eq!(est.stats().solver_converged, 4);
//! }
//! ```

use argmin::core::{Error as ArgminError, Executor, Jacobian, Operator, State, TerminationReason};
use argmin::solver::gaussnewton::GaussNewton;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use vsloss_core::estimator::{
    DepthEstimate, DepthEstimator, EstimatorContext, EstimatorStats, NoEstimate, Observation,
};
use vsloss_core::window::{FrameWindow, RelativeFrame};
use vsloss_core::Pixel;

use crate::affine::{affine_terms, reference_depths, validate_window, DegeneracyRule};
use crate::EstimatorError;

/// The registered name.
pub const NAME: &str = "argmin-ls";

/// Which criterion the Gauss-Newton solve minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Criterion (19) in the inverse depth (`"eq19"`).
    Eq19,
    /// Pixel reprojection error in every image of the window (`"reprojection"`).
    Reprojection,
}

/// Configuration of [`ArgminLs`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArgminLsConfig {
    /// Number of past images `n_pc` (>= 1).
    pub n_pc: usize,
    /// `"eq19"` or `"reprojection"`.
    pub criterion: Criterion,
    /// Gauss-Newton iteration limit per solve (>= 1; a solve needs one iteration more
    /// than its steps, to see the cost settle: eq19 takes 2 from a cold start).
    pub max_iters: u64,
    /// argmin's stopping rule: the residual norm changes by less than this between two
    /// iterations, px (> 0).
    pub cost_tolerance: f64,
    /// The degenerate-motion rule.
    pub degeneracy: DegeneracyRule,
}

impl Default for ArgminLsConfig {
    fn default() -> Self {
        ArgminLsConfig {
            n_pc: 10,
            criterion: Criterion::Reprojection,
            max_iters: 20,
            cost_tolerance: 1e-9,
            degeneracy: DegeneracyRule::default(),
        }
    }
}

impl ArgminLsConfig {
    /// Range checks.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        validate_window(NAME, self.n_pc)?;
        if self.max_iters == 0 {
            return Err(EstimatorError::invalid(NAME, "max_iters", "must be >= 1, got 0"));
        }
        if !(self.cost_tolerance.is_finite() && self.cost_tolerance > 0.0) {
            return Err(EstimatorError::invalid(
                NAME,
                "cost_tolerance",
                format!("must be a finite number > 0 px, got {}", self.cost_tolerance),
            ));
        }
        self.degeneracy.validate(NAME)
    }
}

/// Running state of the Gauss-Newton estimator.
#[derive(Debug, Clone)]
pub struct ArgminLs {
    config: ArgminLsConfig,
    focal: f64,
    pixel_sigma: f64,
    window: FrameWindow,
    /// Per point: the depth the degeneracy test is scaled by (`Z*`).
    reference_depths: Vec<f64>,
    /// Per point: the last valid inverse depth, else `1 / Z*` (eq19's starting point).
    start_inverse_depth: Vec<f64>,
    stats: EstimatorStats,
}

/// Criterion (19) as residuals affine in `u`: `r = offset + slope u`.
struct Eq19Residuals {
    offset: DVector<f64>,
    slope: DVector<f64>,
}

impl Operator for Eq19Residuals {
    type Param = DVector<f64>;
    type Output = DVector<f64>;

    fn apply(&self, p: &DVector<f64>) -> Result<DVector<f64>, ArgminError> {
        Ok(&self.offset + &self.slope * p[0])
    }
}

impl Jacobian for Eq19Residuals {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;

    fn jacobian(&self, _p: &DVector<f64>) -> Result<DMatrix<f64>, ArgminError> {
        Ok(DMatrix::from_column_slice(self.slope.len(), 1, self.slope.as_slice()))
    }
}

/// One past image of the reprojection criterion: `R_j`, `T_j` and the measured feature.
struct PastView {
    rotation: Matrix3<f64>,
    t: Vector3<f64>,
    pixel: Pixel,
}

/// The reprojection residuals of one point; parameters `(m_x, m_y, rho)`.
struct ReprojectionResiduals {
    focal: f64,
    now: Pixel,
    past: Vec<PastView>,
}

/// Past-camera depths (in units of the current depth) below this are treated as the point
/// lying on that camera's image plane: the projection is undefined there.
const MIN_VIEW_DEPTH: f64 = 1e-9;

impl ReprojectionResiduals {
    /// `w = R_j ((m_x, m_y, 1) - rho T_j)`, proportional to the point in `F_C(tj)`.
    #[inline]
    fn view(&self, v: &PastView, p: &DVector<f64>) -> Result<Vector3<f64>, ArgminError> {
        let w = v.rotation * (Vector3::new(p[0], p[1], 1.0) - v.t * p[2]);
        if !w.iter().all(|c| c.is_finite()) || w.z <= MIN_VIEW_DEPTH {
            return Err(ArgminError::msg("the point is on or behind a past camera's image plane"));
        }
        Ok(w)
    }
}

impl Operator for ReprojectionResiduals {
    type Param = DVector<f64>;
    type Output = DVector<f64>;

    fn apply(&self, p: &DVector<f64>) -> Result<DVector<f64>, ArgminError> {
        let f = self.focal;
        let mut r = DVector::zeros(2 * (self.past.len() + 1));
        r[0] = f * p[0] - self.now.x;
        r[1] = f * p[1] - self.now.y;
        for (j, v) in self.past.iter().enumerate() {
            let w = self.view(v, p)?;
            r[2 * j + 2] = f * w.x / w.z - v.pixel.x;
            r[2 * j + 3] = f * w.y / w.z - v.pixel.y;
        }
        Ok(r)
    }
}

impl Jacobian for ReprojectionResiduals {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;

    fn jacobian(&self, p: &DVector<f64>) -> Result<DMatrix<f64>, ArgminError> {
        let f = self.focal;
        let mut jac = DMatrix::zeros(2 * (self.past.len() + 1), 3);
        jac[(0, 0)] = f;
        jac[(1, 1)] = f;
        for (j, v) in self.past.iter().enumerate() {
            let w = self.view(v, p)?;
            // dw/d(m_x, m_y, rho) = [R e1, R e2, -R T].
            let dw = [v.rotation.column(0).into_owned(), v.rotation.column(1).into_owned(), -(v.rotation * v.t)];
            let iz = 1.0 / w.z;
            for (k, d) in dw.iter().enumerate() {
                jac[(2 * j + 2, k)] = f * (d.x - w.x * iz * d.z) * iz;
                jac[(2 * j + 3, k)] = f * (d.y - w.y * iz * d.z) * iz;
            }
        }
        Ok(jac)
    }
}

/// What one Gauss-Newton solve gave.
struct Solve<O> {
    /// Best parameters, if the solve converged to finite values.
    param: Option<DVector<f64>>,
    /// The problem, handed back by argmin.
    problem: Option<O>,
    iterations: u64,
    converged: bool,
    hit_max_iters: bool,
}

fn gauss_newton<O>(problem: O, init: DVector<f64>, config: &ArgminLsConfig, stats: &mut EstimatorStats) -> Solve<O>
where
    O: Operator<Param = DVector<f64>, Output = DVector<f64>> + Jacobian<Param = DVector<f64>, Jacobian = DMatrix<f64>>,
{
    let mut solve = Solve { param: None, problem: None, iterations: 0, converged: false, hit_max_iters: false };
    // `cost_tolerance > 0` was validated, so this does not fail; if it did, the solve fails.
    if let Ok(solver) = GaussNewton::new().with_tolerance(config.cost_tolerance) {
        let run = Executor::new(problem, solver)
            .configure(|state| state.param(init).max_iters(config.max_iters))
            .ctrlc(false)
            .timer(false)
            .run();
        if let Ok(mut result) = run {
            let state = &result.state;
            solve.iterations = state.get_iter();
            solve.converged = matches!(state.get_termination_reason(), Some(TerminationReason::SolverConverged));
            solve.hit_max_iters = matches!(state.get_termination_reason(), Some(TerminationReason::MaxItersReached));
            solve.param = state
                .get_best_param()
                .or(state.get_param())
                .filter(|p| solve.converged && p.iter().all(|c| c.is_finite()))
                .cloned();
            solve.problem = result.problem.take_problem();
        }
    }
    stats.iterations += solve.iterations;
    stats.solver_converged += u64::from(solve.converged);
    stats.solver_max_iterations += u64::from(solve.hit_max_iters);
    solve
}

/// Criterion (19) for one point from `u0`: `(u, var(u))` or why not.
fn solve_eq19(
    config: &ArgminLsConfig,
    f: f64,
    sigma: f64,
    frames: &[RelativeFrame],
    now: Pixel,
    u0: f64,
    stats: &mut EstimatorStats,
) -> Result<(f64, f64), NoEstimate> {
    let m = 2 * frames.len();
    let mut offset = DVector::zeros(m);
    let mut slope = DVector::zeros(m);
    let mut excitation = crate::affine::Excitation::default();
    for (j, frame) in frames.iter().enumerate() {
        let a = affine_terms(frame, f);
        offset[2 * j] = a.a_x - now.x;
        offset[2 * j + 1] = a.a_y - now.y;
        slope[2 * j] = a.b_x;
        slope[2 * j + 1] = a.b_y;
        excitation.add(a.b_x, a.b_y);
    }
    let solve = gauss_newton(Eq19Residuals { offset, slope }, DVector::from_element(1, u0), config, stats);
    let p = solve.param.ok_or(NoEstimate::SolverFailure)?;
    // The same first-order variance as `exact-ls`: the current feature's noise enters every
    // residual (see `Excitation::effective`).
    Ok((p[0], (sigma / excitation.effective()).powi(2)))
}

/// The reprojection criterion for one point from the `exact-ls` inverse depth `u_ls`:
/// `(rho, var(rho))` or why not.
fn solve_reprojection(
    config: &ArgminLsConfig,
    f: f64,
    sigma: f64,
    frames: &[RelativeFrame],
    now: Pixel,
    u_ls: f64,
    stats: &mut EstimatorStats,
) -> Result<(f64, f64), NoEstimate> {
    if !u_ls.is_finite() {
        return Err(NoEstimate::SolverFailure);
    }
    let problem = ReprojectionResiduals {
        focal: f,
        now,
        past: frames.iter().map(|fr| PastView { rotation: fr.rotation, t: fr.t, pixel: fr.pixel }).collect(),
    };
    let init = DVector::from_vec(vec![now.x / f, now.y / f, u_ls]);
    let solve = gauss_newton(problem, init, config, stats);
    let p = solve.param.ok_or(NoEstimate::SolverFailure)?;
    let var = solve
        .problem
        .and_then(|pb| pb.jacobian(&p).ok())
        .and_then(|j| (j.transpose() * j).try_inverse())
        .map(|inv| sigma * sigma * inv[(2, 2)])
        .filter(|v| v.is_finite() && *v >= 0.0)
        .unwrap_or(f64::INFINITY);
    Ok((p[2], var))
}

impl ArgminLs {
    /// Builds the estimator; the configuration is validated here, once.
    pub fn new(config: ArgminLsConfig, ctx: &EstimatorContext) -> Result<Self, EstimatorError> {
        config.validate()?;
        let reference_depths = reference_depths(ctx);
        let start_inverse_depth = reference_depths.iter().map(|z| 1.0 / z).collect();
        Ok(ArgminLs {
            config,
            focal: ctx.focal,
            pixel_sigma: ctx.pixel_sigma,
            window: FrameWindow::new(ctx.n_points, config.n_pc),
            reference_depths,
            start_inverse_depth,
            stats: EstimatorStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ArgminLsConfig {
        &self.config
    }
}

impl DepthEstimator for ArgminLs {
    fn name(&self) -> &str {
        NAME
    }

    fn update(&mut self, obs: &Observation<'_>, out: &mut [DepthEstimate]) {
        let ArgminLs { config, focal, pixel_sigma, window, reference_depths, start_inverse_depth, stats } = self;
        let (f, sigma, n_pc, rule) = (*focal, *pixel_sigma, config.n_pc, config.degeneracy);
        window.update_relative(obs.odometry);
        for (i, (slot, feature)) in out.iter_mut().zip(obs.features).enumerate() {
            let Some(now) = feature else {
                *slot = DepthEstimate::Missing(NoEstimate::NotMeasured);
                continue;
            };
            let frames = window.relative(i);
            if frames.len() < n_pc {
                *slot = DepthEstimate::Missing(NoEstimate::TooFewFrames);
                continue;
            }
            stats.attempts += 1;
            let frames = &frames[..n_pc];
            let (u_ls, window_excitation) = crate::exact_ls::solve_inverse_depth_with_excitation(frames, f, *now);
            let excitation = window_excitation.effective();
            let start = start_inverse_depth.get(i).copied().unwrap_or(1.0);
            let reference = reference_depths.get(i).copied().unwrap_or(1.0);
            // The degeneracy test does not depend on the candidate: it is applied before
            // any solve (with the smallest accepted depth as candidate, the range passes).
            let judged = rule
                .judge_at(rule.min_depth, excitation, sigma, reference)
                .and_then(|_| match config.criterion {
                    Criterion::Eq19 => solve_eq19(config, f, sigma, frames, *now, start, stats),
                    Criterion::Reprojection => solve_reprojection(config, f, sigma, frames, *now, u_ls, stats),
                })
                .and_then(|(u, var_u)| {
                    let z = 1.0 / u;
                    if !z.is_finite() {
                        return Err(NoEstimate::SolverFailure);
                    }
                    rule.judge_at(z, excitation, sigma, reference).map(|z| (z, z.powi(4) * var_u))
                });
            *slot = match judged {
                Ok((z, var)) => {
                    if let Some(s) = start_inverse_depth.get_mut(i) {
                        *s = 1.0 / z;
                    }
                    DepthEstimate::Valid { depth: z, variance: Some(var).filter(|v| v.is_finite()) }
                }
                Err(why) => {
                    stats.count_rejection(why);
                    DepthEstimate::Missing(why)
                }
            };
        }
        window.push(obs.sample, obs.odometry, obs.features);
    }

    fn stats(&self) -> EstimatorStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{canonical_spec, record};
    use nalgebra::Vector6;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    use vsloss_core::CameraToWorld;

    use crate::exact_ls::{ExactLs, ExactLsConfig};
    use crate::Registry;

    #[test]
    fn both_criteria_are_exact_noise_free_in_the_closed_loop() {
        let spec = canonical_spec();
        spec.validate().unwrap();
        let ctx = spec.estimator_context().unwrap();
        for criterion in [Criterion::Eq19, Criterion::Reprojection] {
            // The required 1e-6 m holds with a wide margin; the bounds are what the closed
            // forms achieve (tests/estimators_exact.rs): observed 1.8e-9 m for n_pc = 1 (the
            // last samples' parallax is ~6e-4 px), <= 2.6e-10 m for n_pc = 10 and 50.
            for (n_pc, tol) in [(1usize, 2e-9f64), (10, 1e-9), (50, 1e-9)] {
                let config = ArgminLsConfig { n_pc, criterion, ..Default::default() };
                let mut est = ArgminLs::new(config, &ctx).unwrap();
                let rec = record(&spec, &mut est);
                let mut worst = 0.0f64;
                for r in &rec.rows {
                    if r.sample < n_pc {
                        assert_eq!(r.estimate, DepthEstimate::Missing(NoEstimate::TooFewFrames));
                        continue;
                    }
                    let z = r.estimate.depth().unwrap_or_else(|| {
                        panic!("{criterion:?} n_pc={n_pc}: no estimate at k={} ({:?})", r.sample, r.estimate)
                    });
                    worst = worst.max((z - r.true_depth).abs());
                }
                let stats = est.stats();
                let solves = 4 * (401 - n_pc) as u64;
                assert_eq!(stats.attempts, solves);
                assert_eq!(stats.solver_converged, solves);
                assert_eq!(stats.rejected_other + stats.rejected_degenerate + stats.solver_max_iterations, 0);
                eprintln!(
                    "{criterion:?} n_pc={n_pc}: worst {worst:e} m, {:.2} iterations per solve",
                    stats.iterations as f64 / solves as f64
                );
                assert!(worst < tol.min(1e-6), "{criterion:?} n_pc={n_pc}: worst error {worst:e} m");
            }
        }
    }

    /// A noisy open-loop sequence: the demo landmark, a constant screw, `sigma` px of pixel
    /// noise and `odo` relative odometry noise per screw component, seeded.
    struct Noisy {
        features: Vec<Vec<Option<Pixel>>>,
        odometry: Vec<CameraToWorld>,
        screws: Vec<Vector6<f64>>,
        depths: Vec<Vec<f64>>,
    }

    fn noisy_sequence(seed: u64, n: usize, sigma: f64, odo: f64) -> Noisy {
        let (_, track) = vsloss_core::synthetic::demo_track(n);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut odometry = Vec::with_capacity(n);
        let mut screws = Vec::with_capacity(n);
        let mut pose = track[0].pose;
        let mut features = Vec::with_capacity(n);
        for s in &track {
            let mut screw = s.screw;
            if s.sample > 0 {
                for c in 0..6 {
                    screw[c] *= 1.0 + odo * normal();
                }
                pose = pose.advance(&screw, 0.05);
            }
            odometry.push(pose);
            screws.push(screw);
            features.push(
                s.features
                    .iter()
                    .map(|f| f.map(|p| Pixel::new(p.x + sigma * normal(), p.y + sigma * normal())))
                    .collect(),
            );
        }
        Noisy { features, odometry, screws, depths: track.iter().map(|s| s.depths.clone()).collect() }
    }

    fn run_sequence(est: &mut dyn DepthEstimator, seq: &Noisy) -> Vec<Vec<DepthEstimate>> {
        let mut out = vec![DepthEstimate::Missing(NoEstimate::TooFewFrames); 4];
        let mut all = Vec::new();
        for k in 0..seq.features.len() {
            let obs = Observation {
                sample: k,
                time: k as f64 * 0.05,
                features: &seq.features[k],
                odometry: &seq.odometry[k],
                screw: &seq.screws[k],
            };
            est.update(&obs, &mut out);
            all.push(out.clone());
        }
        all
    }

    fn noisy_context(sigma: f64, odo: f64) -> EstimatorContext {
        EstimatorContext {
            n_points: 4,
            sampling_period: 0.05,
            focal: 800.0,
            pixel_sigma: sigma,
            odometry_sigma: odo,
            desired_depths: vec![1.0; 4],
        }
    }

    #[test]
    fn eq19_agrees_with_exact_ls_on_noisy_data() {
        let mut worst = 0.0f64;
        let mut valid = 0;
        for seed in 0..5 {
            let seq = noisy_sequence(seed, 40, 2.0, 0.05);
            let ctx = noisy_context(2.0, 0.05);
            for n_pc in [1usize, 5, 10] {
                let mut exact = ExactLs::new(ExactLsConfig { n_pc, ..Default::default() }, &ctx).unwrap();
                let config = ArgminLsConfig { n_pc, criterion: Criterion::Eq19, ..Default::default() };
                let mut gn = ArgminLs::new(config, &ctx).unwrap();
                let a = run_sequence(&mut exact, &seq);
                let b = run_sequence(&mut gn, &seq);
                for (ka, kb) in a.iter().zip(&b) {
                    for (ea, eb) in ka.iter().zip(kb) {
                        match (ea, eb) {
                            (DepthEstimate::Valid { depth: za, .. }, DepthEstimate::Valid { depth: zb, .. }) => {
                                worst = worst.max((za - zb).abs() / za.abs());
                                valid += 1;
                            }
                            _ => assert_eq!(ea, eb),
                        }
                    }
                }
                assert_eq!(gn.stats().solver_max_iterations, 0);
                assert_eq!(gn.stats().rejected_degenerate, exact.stats().rejected_degenerate);
            }
        }
        eprintln!("eq19 vs exact-ls: worst relative difference {worst:e} over {valid} estimates");
        assert!(valid > 1000, "only {valid} valid estimates");
        assert!(worst < 1e-8, "worst relative difference {worst:e}");
    }

    #[test]
    fn reprojection_beats_criterion_19_under_pixel_noise() {
        // Maximum likelihood under Gaussian pixel noise with exact odometry.
        let (mut se_ls, mut se_rp, mut n) = (0.0, 0.0, 0usize);
        for seed in 0..20 {
            let seq = noisy_sequence(100 + seed, 40, 2.0, 0.0);
            let ctx = noisy_context(2.0, 0.0);
            let mut exact = ExactLs::new(ExactLsConfig::default(), &ctx).unwrap();
            let mut rp = ArgminLs::new(ArgminLsConfig::default(), &ctx).unwrap();
            let a = run_sequence(&mut exact, &seq);
            let b = run_sequence(&mut rp, &seq);
            for (k, (ka, kb)) in a.iter().zip(&b).enumerate() {
                for (i, (ea, eb)) in ka.iter().zip(kb).enumerate() {
                    if let (Some(za), Some(zb)) = (ea.depth(), eb.depth()) {
                        let z = seq.depths[k][i];
                        se_ls += (za - z).powi(2);
                        se_rp += (zb - z).powi(2);
                        n += 1;
                    }
                }
            }
        }
        let (rmse_ls, rmse_rp) = ((se_ls / n as f64).sqrt(), (se_rp / n as f64).sqrt());
        eprintln!("2 px: RMSE exact-ls {rmse_ls:.5} m, reprojection {rmse_rp:.5} m over {n} estimates");
        assert!(n > 1000);
        assert!(rmse_rp < rmse_ls, "reprojection {rmse_rp} vs exact-ls {rmse_ls}");
    }

    #[test]
    fn bad_configuration_is_rejected_by_name() {
        let ctx = noisy_context(1.0, 0.0);
        let bad = |c: ArgminLsConfig, key: &str| {
            let err = ArgminLs::new(c, &ctx).unwrap_err().to_string();
            assert!(err.contains(NAME) && err.contains(&format!("`{key}`")), "{err}");
        };
        let d = ArgminLsConfig::default();
        bad(ArgminLsConfig { n_pc: 0, ..d }, "n_pc");
        bad(ArgminLsConfig { max_iters: 0, ..d }, "max_iters");
        bad(ArgminLsConfig { cost_tolerance: -1e-9, ..d }, "cost_tolerance");
        bad(ArgminLsConfig { cost_tolerance: 0.0, ..d }, "cost_tolerance");
        bad(ArgminLsConfig { cost_tolerance: f64::NAN, ..d }, "cost_tolerance");
        let degeneracy = DegeneracyRule { min_depth: -1.0, ..DegeneracyRule::default() };
        bad(ArgminLsConfig { degeneracy, ..d }, "degeneracy.min_depth");

        let reg = Registry::builtin();
        let mut p = serde_json::Map::new();
        p.insert("criterion".into(), serde_json::json!("l1"));
        let err = reg
            .build(NAME, serde_json::Value::Object(p.clone()), &ctx)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains(NAME) && err.contains("eq19"), "{err}");
        let mut p = serde_json::Map::new();
        p.insert("tolerance".into(), serde_json::json!(1e-9));
        let err = reg
            .build(NAME, serde_json::Value::Object(p.clone()), &ctx)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains(NAME) && err.contains("tolerance"), "{err}");
        let mut p = serde_json::Map::new();
        p.insert("criterion".into(), serde_json::json!("eq19"));
        p.insert("max_iters".into(), serde_json::json!(5));
        assert!(reg.build(NAME, serde_json::Value::Object(p.clone()), &ctx).is_ok());
    }
}
