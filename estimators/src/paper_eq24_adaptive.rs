//! `paper-eq24-adaptive`: eq. 24 over a window whose length is chosen per point and
//! sample from the window's excitation and the noise model.
//!
//! **Method.** The paper notes that "the value of n_pc depends on the signal/noise ratio"
//! (section III.B, footnote 3). Eq. 24 (as printed, see `paper-eq24`) is evaluated over
//! the newest `m` of the point's measured frames, for the smallest `m` in
//! `[n_min, n_max]` at which the predicted relative standard deviation of the depth,
//! `Z* sigma / E(m)`, is at most `target_relative_std`. `E(m)` is the effective excitation
//! of those `m` frames ([`Excitation::effective`]; the least-squares `1/z` has standard
//! deviation `sigma / E` under pixel noise `sigma`, the run's nominal `pixel_sigma`), and
//! `Z*` is the point's desired depth, a depth known before the estimate (judging the
//! candidate by itself would bias the accepted estimates low). When no `m` meets the
//! target, all `n_max` frames are used and the shared [`DegeneracyRule`] judges the
//! result as for the fixed windows. A short window is used when the motion is strong (it
//! forgets odometry drift and follows the depth quickly), a long one when the motion
//! dies out. Noise-free (`sigma = 0`) the target is met at `n_min`, and the estimate is
//! eq. 24 with `n_pc = n_min`, bit for bit.
//!
//! **Reference.** Durand Petiteville et al., eqs. 11-24 and footnote 3; the excitation and
//! the degeneracy rule are those of `vsloss_core::model`, finding 4.
//!
//! **Frames and units.** As `paper-eq24`: pixels centred on the principal point,
//! `H_C(tj)/C(t)` from the odometry, `T = -R^T t`, `f` the believed focal length, px. The
//! result is the camera-frame `z` at `t`, m. [`AdaptiveEq24::last_window`] gives the
//! window each point used last.
//!
//! **Failure modes.** Fewer than `n_min` frames: [`NoEstimate::TooFewFrames`]; too little
//! excitation even over `n_max` frames: [`NoEstimate::DegenerateMotion`] by the rule. The
//! noise model has no odometry term: a long window accumulates odometry drift that the
//! choice does not see. No variance is given (eq. 24 has none).
//!
//! ```
//! use vsloss_core::{DepthEstimate, DepthEstimator, EstimatorContext, Observation};
//! use vsloss_estimators::paper_eq24_adaptive::{AdaptiveEq24, AdaptiveEq24Config};
//!
//! let (camera, track) = vsloss_core::synthetic::demo_track(40);
//! let ctx = EstimatorContext {
//!     n_points: 4, sampling_period: 0.05, focal: camera.focal,
//!     pixel_sigma: 0.0, odometry_sigma: 0.0, desired_depths: vec![2.0; 4],
//! };
//! let mut est = AdaptiveEq24::new(AdaptiveEq24Config::default(), &ctx).unwrap();
//! let mut out = vec![DepthEstimate::valid(1.0); 4];
//! for s in &track {
//!     let obs = Observation { sample: s.sample, time: s.sample as f64 * 0.05,
//!         features: &s.features, odometry: &s.pose, screw: &s.screw };
//!     est.update(&obs, &mut out);
//! }
//! let last = track.last().unwrap();
//! for (e, z) in out.iter().zip(&last.depths) {
//!     assert!((e.depth().unwrap() - z).abs() < 1e-9);
//! }
//! ```

use serde::{Deserialize, Serialize};
use vsloss_core::estimator::{EstimatorContext, NoEstimate};
use vsloss_core::window::{AlignedFrames, RelativeFrame};
use vsloss_core::Pixel;

use crate::affine::{affine_terms, DegeneracyRule, Excitation};
use crate::paper_eq24::eq24_terms;
use crate::windowed::{aligned_frame, Candidate, WindowSolve, Windowed};
use crate::{Checked, EstimatorError, EstimatorParams};

/// The registered name.
pub const NAME: &str = "paper-eq24-adaptive";

/// Configuration of [`AdaptiveEq24`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveEq24Config {
    /// Shortest window, frames (>= 1).
    pub n_min: usize,
    /// Longest window, frames (>= `n_min`).
    pub n_max: usize,
    /// Largest acceptable predicted relative standard deviation of the depth (> 0).
    pub target_relative_std: f64,
    /// The degenerate-motion rule, applied to the chosen window.
    pub degeneracy: DegeneracyRule,
}

impl Default for AdaptiveEq24Config {
    fn default() -> Self {
        AdaptiveEq24Config { n_min: 5, n_max: 100, target_relative_std: 0.02, degeneracy: DegeneracyRule::default() }
    }
}

impl EstimatorParams for AdaptiveEq24Config {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str = "eq. 24 over a per-point window chosen from its excitation and the pixel noise";
    type Estimator = AdaptiveEq24;
    fn validate(&self) -> Result<(), EstimatorError> {
        if self.n_min == 0 {
            return Err(EstimatorError::invalid(NAME, "n_min", "the window needs at least 1 past image, got 0"));
        }
        if self.n_max > 100_000 {
            return Err(EstimatorError::invalid(NAME, "n_max", format!("at most 100000 images, got {}", self.n_max)));
        }
        if self.n_max < self.n_min {
            return Err(EstimatorError::invalid(
                NAME,
                "n_max",
                format!("must be >= n_min ({}), got {}", self.n_min, self.n_max),
            ));
        }
        let t = self.target_relative_std;
        if !(t.is_finite() && t > 0.0) {
            return Err(EstimatorError::invalid(
                NAME,
                "target_relative_std",
                format!("must be a finite number > 0, got {t}"),
            ));
        }
        self.degeneracy.validate(NAME)
    }
    fn build(params: &Checked<Self>, ctx: &EstimatorContext) -> Result<AdaptiveEq24, EstimatorError> {
        AdaptiveEq24::new(**params, ctx)
    }
    fn window_size(&self) -> Option<usize> {
        Some(self.n_max)
    }
}

/// The adaptive window run by the windowed driver.
pub type AdaptiveEq24 = Windowed<AdaptiveWindow>;

/// The per-point solve: eq. 24 over the shortest window that meets the target.
#[derive(Debug, Clone)]
pub struct AdaptiveWindow {
    focal: f64,
    n_min: usize,
    /// `(target / sigma)`, so the test is `Z* <= E * ratio`; infinite noise-free.
    excitation_ratio: f64,
    desired_depths: Vec<f64>,
    last_window: Vec<usize>,
    /// Per-frame terms of the fast path, `5 n_max` values (no allocation per sample).
    scratch: Vec<f64>,
}

impl AdaptiveWindow {
    /// Adds frames newest first and stops at the first window that meets the target.
    #[inline(always)]
    fn accumulate(&mut self, point: usize, terms: impl Iterator<Item = [f64; 5]>) -> Candidate {
        let z_star = self.desired_depths[point];
        let (mut num, mut den, mut used) = (0.0, 0.0, 0);
        let mut e = Excitation::default();
        for [n, d, b2, bx, by] in terms {
            num += n;
            den += d;
            e.sum_b2 += b2;
            e.sum_bx += bx;
            e.sum_by += by;
            used += 1;
            if used >= self.n_min && z_star <= e.effective() * self.excitation_ratio {
                break;
            }
        }
        self.last_window[point] = used;
        Candidate { depth: -num / den, excitation: e.effective(), variance: None }
    }
}

impl WindowSolve for AdaptiveWindow {
    const NAME: &'static str = NAME;

    #[inline(always)]
    fn solve_aligned(&mut self, point: usize, frames: &AlignedFrames<'_>, now: Pixel) -> Result<Candidate, NoEstimate> {
        let f = self.focal;
        let n = frames.len();
        let mut scratch = std::mem::take(&mut self.scratch);
        for (j, terms) in scratch[..5 * n].chunks_exact_mut(5).enumerate() {
            let frame = aligned_frame(frames, j);
            let a = affine_terms(&frame, f);
            let (num, den) = eq24_terms(&a, f, now.x, now.y);
            terms.copy_from_slice(&[num, den, a.b_x * a.b_x + a.b_y * a.b_y, a.b_x, a.b_y]);
        }
        let terms = scratch[..5 * n].chunks_exact(5).rev().map(|t| [t[0], t[1], t[2], t[3], t[4]]);
        let c = self.accumulate(point, terms);
        self.scratch = scratch;
        Ok(c)
    }

    fn solve_frames(
        &mut self,
        point: usize,
        frames: impl Iterator<Item = RelativeFrame>,
        now: Pixel,
    ) -> Result<Candidate, NoEstimate> {
        let f = self.focal;
        let terms = frames.map(|frame| {
            let a = affine_terms(&frame, f);
            let (num, den) = eq24_terms(&a, f, now.x, now.y);
            [num, den, a.b_x * a.b_x + a.b_y * a.b_y, a.b_x, a.b_y]
        });
        Ok(self.accumulate(point, terms))
    }
}

impl AdaptiveEq24 {
    /// Builds the estimator; the configuration and the context are validated here, once.
    pub fn new(config: AdaptiveEq24Config, ctx: &EstimatorContext) -> Result<Self, EstimatorError> {
        EstimatorParams::validate(&config)?;
        let solve = AdaptiveWindow {
            focal: ctx.focal,
            n_min: config.n_min,
            excitation_ratio: config.target_relative_std / ctx.pixel_sigma,
            desired_depths: ctx.desired_depths.clone(),
            last_window: vec![0; ctx.n_points],
            scratch: vec![0.0; 5 * config.n_max],
        };
        Windowed::with_solver(solve, config.n_max, config.degeneracy, ctx)?.with_min_frames(config.n_min)
    }

    /// Per point, the number of frames its last solve used (0 before the first).
    pub fn last_window(&self) -> &[usize] {
        &self.solver().last_window
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper_eq24::{PaperEq24, PaperEq24Config};
    use vsloss_core::{DepthEstimate, DepthEstimator, Observation};

    fn ctx(pixel_sigma: f64) -> EstimatorContext {
        EstimatorContext {
            n_points: 4,
            sampling_period: 0.05,
            focal: 800.0,
            pixel_sigma,
            odometry_sigma: 0.0,
            desired_depths: vec![2.0; 4],
        }
    }

    /// Noise-free, the target is met at `n_min`: the estimate is eq. 24 with
    /// `n_pc = n_min`, bit for bit, on both paths (occlusions force the general one).
    #[test]
    fn noise_free_it_is_eq24_over_n_min() {
        let (_, track) = vsloss_core::synthetic::demo_track(160);
        let config = AdaptiveEq24Config { n_min: 7, n_max: 40, ..Default::default() };
        let mut adaptive = AdaptiveEq24::new(config, &ctx(0.0)).unwrap();
        let fixed = PaperEq24Config { n_pc: 7, degeneracy: DegeneracyRule::default() };
        let mut reference = PaperEq24::new(fixed, &ctx(0.0)).unwrap();
        let (mut a, mut b) = (vec![DepthEstimate::valid(1.0); 4], vec![DepthEstimate::valid(1.0); 4]);
        let mut compared = 0;
        for s in &track {
            let k = s.sample;
            let features: Vec<_> =
                s.features.iter().enumerate().map(|(i, p)| p.filter(|_| !(i == 1 && k % 29 < 3))).collect();
            let obs = Observation { sample: k, time: 0.0, features: &features, odometry: &s.pose, screw: &s.screw };
            adaptive.update(&obs, &mut a);
            reference.update(&obs, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.depth().map(f64::to_bits), y.depth().map(f64::to_bits), "k={k}");
                compared += usize::from(x.depth().is_some());
            }
        }
        assert!(compared > 400, "{compared}");
        assert!(adaptive.last_window().iter().all(|&m| m == 7));
    }

    /// Under noise the chosen window is the shortest that meets the target: eq. 24 over
    /// that many frames gives the same bits, one frame fewer misses the target, and the
    /// window grows with the noise.
    #[test]
    fn the_chosen_window_is_the_shortest_meeting_the_target() {
        let (_, track) = vsloss_core::synthetic::demo_track(160);
        let disturb = |k: usize, i: usize, p: Pixel| {
            let noise = ((k * 7 + i * 13) % 11) as f64 * 0.3 - 1.5;
            Some(Pixel::new(p.x + noise, p.y - 0.5 * noise))
        };
        let mut mean_window = Vec::new();
        for sigma in [0.5, 2.0] {
            let config = AdaptiveEq24Config {
                n_min: 3,
                n_max: 60,
                target_relative_std: 0.01,
                degeneracy: DegeneracyRule::paper(),
            };
            let c = ctx(sigma);
            let mut est = AdaptiveEq24::new(config, &c).unwrap();
            let (mut windows, mut checked) = (0usize, 0usize);
            let mut out = vec![DepthEstimate::valid(1.0); 4];
            let mut window = vsloss_core::window::FrameWindow::new(4, 60);
            for s in &track {
                let k = s.sample;
                let features: Vec<_> =
                    s.features.iter().enumerate().map(|(i, p)| p.and_then(|p| disturb(k, i, p))).collect();
                let obs = Observation { sample: k, time: 0.0, features: &features, odometry: &s.pose, screw: &s.screw };
                est.update(&obs, &mut out);
                for (i, e) in out.iter().enumerate() {
                    let (Some(z), Some(now)) = (e.depth(), features[i]) else { continue };
                    let m = est.last_window()[i];
                    let frames: Vec<_> = window.relative_to(i, m, &s.pose).collect();
                    let (mut num, mut den) = (0.0, 0.0);
                    let mut ex = Excitation::default();
                    for frame in &frames {
                        let a = affine_terms(frame, c.focal);
                        let (n, d) = eq24_terms(&a, c.focal, now.x, now.y);
                        num += n;
                        den += d;
                        ex.add(a.b_x, a.b_y);
                    }
                    assert_eq!(z.to_bits(), (-num / den).to_bits(), "k={k} point {i} window {m}");
                    let meets = |e: &Excitation| 2.0 <= e.effective() * (0.01 / sigma);
                    assert!(m == window.len(i).min(60) || meets(&ex), "k={k}: window {m} does not meet the target");
                    if m > 3 {
                        let mut shorter = Excitation::default();
                        for frame in &frames[..m - 1] {
                            let a = affine_terms(frame, c.focal);
                            shorter.add(a.b_x, a.b_y);
                        }
                        assert!(!meets(&shorter), "k={k}: {} frames already met the target", m - 1);
                    }
                    windows += m;
                    checked += 1;
                }
                window.push(k, &s.pose, &features);
            }
            assert!(checked > 300, "sigma {sigma}: {checked}");
            mean_window.push(windows as f64 / checked as f64);
        }
        assert!(mean_window[1] > mean_window[0], "{mean_window:?}");
    }

    #[test]
    fn bad_configurations_name_their_key() {
        let bad = |c: AdaptiveEq24Config| AdaptiveEq24::new(c, &ctx(1.0)).unwrap_err().to_string();
        assert!(bad(AdaptiveEq24Config { n_min: 10, n_max: 5, ..Default::default() }).contains("n_max"));
        assert!(
            bad(AdaptiveEq24Config { target_relative_std: 0.0, ..Default::default() }).contains("target_relative_std")
        );
        assert!(bad(AdaptiveEq24Config { n_min: 0, ..Default::default() }).contains("n_min"));
    }
}
