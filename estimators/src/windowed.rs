//! One generic driver for windowed estimators (kornia-rs's RANSAC driver: the estimator
//! supplies the mathematics, the driver owns the loop).
//!
//! A windowed estimator solves, for each point and sample, a problem over the point's last
//! `n_pc` measured frames. Everything around that solve is the same for all of them and
//! lives here, in [`Windowed`]:
//!
//! 1. the window ([`FrameWindow`]): the shared transforms are brought to the current
//!    odometry pose once per sample, and the current measurements are pushed after the
//!    solves;
//! 2. the answers without a solve: [`NoEstimate::NotMeasured`] when the point has no
//!    measurement, [`NoEstimate::TooFewFrames`] until its window holds `n_pc` frames;
//! 3. counting: every solve is an [`EstimatorStats::attempts`]; a rejection is counted
//!    under its reason;
//! 4. the degeneracy rule ([`DegeneracyRule::judge_at`], at the point's desired depth
//!    `Z*`) on the solve's depth and effective excitation;
//! 5. the dispatch: when the point's frames are the last `n_pc` shared frames (the usual
//!    case: no occlusion inside the window), [`WindowSolve::solve_aligned`] gets them as
//!    aligned columns and runs compiled for AVX2 where the CPU has it; otherwise
//!    [`WindowSolve::solve_frames`] gets each frame with its transform computed from its
//!    pose, newest first.
//!
//! The estimator implements [`WindowSolve`]: one function over aligned frames and one over
//! general frames, returning a [`Candidate`] (depth, excitation, optional variance) or a
//! [`NoEstimate`] (a solver failure). It keeps any scratch space or per-point state it
//! needs (a warm start, say) in itself; the solve gets the point index.
//!
//! **Vectorisation.** [`WindowSolve::solve_aligned`] should be `#[inline(always)]` and
//! written as one pass over the columns into the estimator's scratch, then the sums: the
//! driver calls it from a function compiled with AVX2 enabled, and inlining carries the
//! feature into the estimator's loop. Without FMA (not enabled, and Rust never contracts)
//! the AVX2 and the baseline code give the same bits.
//!
//! **Pre-gate values.** [`Windowed::last_candidate`] gives, per point, the depth the last
//! solve produced before the degeneracy rule judged it, so a figure can show what a
//! rejected estimate would have been.
//!
//! **Adopting it.** An iterative estimator (argmin-ls, robust-huber, focal-refinement)
//! fits as well: its solve may run its solver in either function (the aligned one can
//! build its residuals from the columns), report [`NoEstimate::SolverFailure`] from
//! either, and add its iteration counts through [`WindowSolve::solver_stats`].

use vsloss_core::estimator::{
    DepthEstimate, DepthEstimator, EstimatorContext, EstimatorStats, NoEstimate, Observation,
};
use vsloss_core::window::{AlignedFrames, FrameWindow, RelativeFrame};
use vsloss_core::Pixel;

use crate::affine::{validate_window, DegeneracyRule};
use crate::EstimatorError;

/// What one solve found for one point, before the degeneracy rule judges it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Camera-frame depth `z(t)`, m (may be anything: the driver judges it).
    pub depth: f64,
    /// Effective excitation of the window, px m ([`crate::affine::Excitation::effective`]).
    pub excitation: f64,
    /// Variance of `depth`, m^2, when the method gives one (see the crate's variance
    /// convention in [`Windowed`]).
    pub variance: Option<f64>,
}

/// The mathematics of a windowed estimator: its per-point solve over a window view.
pub trait WindowSolve: Send {
    /// The registered name.
    const NAME: &'static str;

    /// Solves for `point` over its last `n_pc` frames as aligned columns, oldest first.
    /// `now` is the current measured feature, px.
    fn solve_aligned(&mut self, point: usize, frames: &AlignedFrames<'_>, now: Pixel) -> Result<Candidate, NoEstimate>;

    /// Solves for `point` over its last `n_pc` frames, newest first, each with its
    /// transform to the current pose.
    fn solve_frames(
        &mut self,
        point: usize,
        frames: impl Iterator<Item = RelativeFrame>,
        now: Pixel,
    ) -> Result<Candidate, NoEstimate>;

    /// Counters of an iterative solver (iterations, convergence), added to the driver's.
    fn solver_stats(&self) -> EstimatorStats {
        EstimatorStats::default()
    }
}

/// The driver: a [`DepthEstimator`] made of a [`WindowSolve`], a window of `n_pc` frames
/// and a [`DegeneracyRule`].
///
/// **Variance convention.** A variance is the first-order variance of `z` in m^2 under
/// independent Gaussian pixel noise of the run's nominal `pixel_sigma` on every measured
/// feature (current and past), odometry taken as exact; noise-free it is 0. A method that
/// cannot give one returns `None`.
#[derive(Debug, Clone)]
pub struct Windowed<S> {
    solver: S,
    n_pc: usize,
    min_frames: usize,
    degeneracy: DegeneracyRule,
    pixel_sigma: f64,
    reference_depths: Vec<f64>,
    window: FrameWindow,
    stats: EstimatorStats,
    last_candidate: Vec<Option<f64>>,
}

impl<S: WindowSolve> Windowed<S> {
    /// A driver for `solver` over windows of `n_pc` frames. Checks `n_pc` and the rule
    /// and validates the context ([`crate::validate_context`]).
    pub fn with_solver(
        solver: S,
        n_pc: usize,
        degeneracy: DegeneracyRule,
        ctx: &EstimatorContext,
    ) -> Result<Self, EstimatorError> {
        validate_window(S::NAME, n_pc)?;
        degeneracy.validate(S::NAME)?;
        crate::validate_context(S::NAME, ctx)?;
        Ok(Windowed {
            solver,
            n_pc,
            min_frames: n_pc,
            degeneracy,
            pixel_sigma: ctx.pixel_sigma,
            reference_depths: ctx.desired_depths.clone(),
            window: FrameWindow::new(ctx.n_points, n_pc),
            stats: EstimatorStats::default(),
            last_candidate: vec![None; ctx.n_points],
        })
    }

    /// Solves as soon as a point's window holds `min_frames` frames (`1..=n_pc`), over
    /// all the frames it holds up to `n_pc`, instead of waiting for `n_pc` (an adaptive
    /// window chooses its own length within them).
    pub fn with_min_frames(mut self, min_frames: usize) -> Result<Self, EstimatorError> {
        if !(1..=self.n_pc).contains(&min_frames) {
            return Err(EstimatorError::invalid(
                S::NAME,
                "n_min",
                format!("must be within 1..={} (the window), got {min_frames}", self.n_pc),
            ));
        }
        self.min_frames = min_frames;
        Ok(self)
    }

    /// The solver.
    pub fn solver(&self) -> &S {
        &self.solver
    }

    /// Per point, the depth of its last solve before the degeneracy rule (`None` before
    /// the first solve), whether that solve was accepted or rejected.
    pub fn last_candidate(&self) -> &[Option<f64>] {
        &self.last_candidate
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn solve_aligned_avx2<S: WindowSolve>(
    solver: &mut S,
    point: usize,
    frames: &AlignedFrames<'_>,
    now: Pixel,
) -> Result<Candidate, NoEstimate> {
    solver.solve_aligned(point, frames, now)
}

/// [`WindowSolve::solve_aligned`] with the widest vectors the CPU has.
#[inline]
fn solve_aligned<S: WindowSolve>(
    solver: &mut S,
    point: usize,
    frames: &AlignedFrames<'_>,
    now: Pixel,
) -> Result<Candidate, NoEstimate> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { solve_aligned_avx2(solver, point, frames, now) };
    }
    solver.solve_aligned(point, frames, now)
}

impl<S: WindowSolve> DepthEstimator for Windowed<S> {
    fn name(&self) -> &str {
        S::NAME
    }

    fn update(&mut self, obs: &Observation<'_>, out: &mut [DepthEstimate]) {
        self.window.update_shared(obs.odometry);
        for (i, (slot, feature)) in out.iter_mut().zip(obs.features).enumerate() {
            let Some(now) = *feature else {
                *slot = DepthEstimate::Missing(NoEstimate::NotMeasured);
                continue;
            };
            let held = self.window.len(i);
            if held < self.min_frames {
                *slot = DepthEstimate::Missing(NoEstimate::TooFewFrames);
                continue;
            }
            let n_pc = held.min(self.n_pc);
            self.stats.attempts += 1;
            let solved = match self.window.aligned(i, n_pc) {
                Some(frames) => solve_aligned(&mut self.solver, i, &frames, now),
                None => self.solver.solve_frames(i, self.window.relative_to(i, n_pc, obs.odometry), now),
            };
            let judged = solved.and_then(|c| {
                self.last_candidate[i] = Some(c.depth);
                self.degeneracy
                    .judge_at(c.depth, c.excitation, self.pixel_sigma, self.reference_depths[i])
                    .map(|depth| DepthEstimate::Valid { depth, variance: c.variance })
            });
            *slot = judged.unwrap_or_else(|why| {
                self.stats.count_rejection(why);
                DepthEstimate::Missing(why)
            });
        }
        self.window.push(obs.sample, obs.odometry, obs.features);
    }

    fn stats(&self) -> EstimatorStats {
        let s = self.solver.solver_stats();
        EstimatorStats {
            iterations: self.stats.iterations + s.iterations,
            solver_converged: self.stats.solver_converged + s.solver_converged,
            solver_max_iterations: self.stats.solver_max_iterations + s.solver_max_iterations,
            ..self.stats
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper_eq24::{PaperEq24, PaperEq24Config};
    use crate::test_support::{demo_context, feed};

    /// A rule that rejects every depth (range below the scene) still exposes each point's
    /// candidate, the exact depth on noise-free data, and counts the rejections by reason.
    #[test]
    fn rejected_candidates_are_exposed_and_counted() {
        let (camera, track) = vsloss_core::synthetic::demo_track(12);
        let ctx = demo_context(camera.focal);
        let degeneracy = DegeneracyRule { min_depth: 1e-3, max_depth: 2e-3, ..DegeneracyRule::default() };
        let mut est = PaperEq24::new(PaperEq24Config { n_pc: 10, degeneracy }, &ctx).unwrap();
        let out = feed(&mut est, &track);
        let last = track.last().unwrap();
        assert!(out.iter().all(|e| *e == DepthEstimate::Missing(NoEstimate::Rejected)));
        for (candidate, z) in est.last_candidate().iter().zip(&last.depths) {
            assert!((candidate.unwrap() - z).abs() < 1e-9, "{candidate:?} vs {z}");
        }
        let stats = est.stats();
        // Samples 10 and 11 have full windows: 2 solves per point.
        assert_eq!((stats.attempts, stats.rejected_other, stats.rejected_degenerate), (8, 8, 0));
    }
}
