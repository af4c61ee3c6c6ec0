//! Eqs. 17-18 as predictors affine in the inverse depth `u = 1 / z(t)` (`vsloss_core::model`,
//! finding 3), shared by the windowed closed forms.
//!
//! For a past frame `t_j` seen from the current one (`H = H_C(tj)/C(t)`, `T = -R^T t`):
//! `alpha1 = H13 X_j/f + H23 Y_j/f + H33`, `alpha2 = H11 X_j + H21 Y_j + H31 f`,
//! `alpha3 = H12 X_j + H22 Y_j + H32 f`, and
//! `X^(t|t_j) = a_X + b_X u`, `Y^(t|t_j) = a_Y + b_Y u` with `a_X = alpha2/alpha1`,
//! `b_X = f T1 - alpha2 T3/alpha1`, `a_Y = alpha3/alpha1`, `b_Y = f T2 - alpha3 T3/alpha1`.
//! `b` has units of px m: it is how far the predicted feature moves per unit of inverse
//! depth, and it scales with the translation between `t_j` and `t`.

use serde::{Deserialize, Serialize};
use vsloss_core::window::RelativeFrame;

use crate::EstimatorError;

/// The per-frame terms of eqs. 14-18.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffineTerms {
    /// `alpha1` (eq. 14).
    pub alpha1: f64,
    /// `alpha2` (eq. 15).
    pub alpha2: f64,
    /// `alpha3` (eq. 16).
    pub alpha3: f64,
    /// `T = -R^T t` of `H_C(tj)/C(t)`.
    pub t: [f64; 3],
    /// `a_X`, px.
    pub a_x: f64,
    /// `b_X`, px m.
    pub b_x: f64,
    /// `a_Y`, px.
    pub a_y: f64,
    /// `b_Y`, px m.
    pub b_y: f64,
}

/// Computes the terms of one past frame with focal length `f`.
#[inline(always)]
pub fn affine_terms(frame: &RelativeFrame, f: f64) -> AffineTerms {
    let h = &frame.rotation;
    let (x, y) = (frame.pixel.x, frame.pixel.y);
    let alpha1 = h[(0, 2)] * x / f + h[(1, 2)] * y / f + h[(2, 2)];
    let alpha2 = h[(0, 0)] * x + h[(1, 0)] * y + h[(2, 0)] * f;
    let alpha3 = h[(0, 1)] * x + h[(1, 1)] * y + h[(2, 1)] * f;
    let t = [frame.t.x, frame.t.y, frame.t.z];
    let inv = 1.0 / alpha1;
    AffineTerms {
        alpha1,
        alpha2,
        alpha3,
        t,
        a_x: alpha2 * inv,
        b_x: f * t[0] - alpha2 * t[2] * inv,
        a_y: alpha3 * inv,
        b_y: f * t[1] - alpha3 * t[2] * inv,
    }
}

/// Sums over a window that measure how well it constrains `u = 1/z`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Excitation {
    /// `sum_j b_X^2 + b_Y^2`, px^2 m^2.
    pub sum_b2: f64,
    /// `sum_j b_X`, px m.
    pub sum_bx: f64,
    /// `sum_j b_Y`, px m.
    pub sum_by: f64,
}

impl Excitation {
    /// Adds one frame's `b_X`, `b_Y`.
    #[inline(always)]
    pub fn add(&mut self, b_x: f64, b_y: f64) {
        self.sum_b2 += b_x * b_x + b_y * b_y;
        self.sum_bx += b_x;
        self.sum_by += b_y;
    }

    /// `E = S^2 / sqrt(S^2 + B_X^2 + B_Y^2)` with `S^2 = sum b^2`, `B = sum b`: the
    /// least-squares `u` has standard deviation `sigma / E` under independent pixel noise
    /// `sigma` on the current feature (which enters every residual, hence the `B^2` terms)
    /// and on each past feature (the `S^2` term).
    #[inline]
    pub fn effective(&self) -> f64 {
        let denom = (self.sum_b2 + self.sum_bx * self.sum_bx + self.sum_by * self.sum_by).sqrt();
        if denom > 0.0 {
            self.sum_b2 / denom
        } else {
            0.0
        }
    }
}

/// What a windowed closed form does when the motion over its window barely constrains
/// the depth (`vsloss_core::model`, finding 4).
///
/// The excitation of a window is measured by [`Excitation::effective`]: the linear
/// least-squares estimate of `u = 1/z` has the standard deviation `sigma_px / E` (px noise
/// on the current feature, shared by every frame's residual, and on each past feature), so
/// the relative standard deviation of `z` is about `z sigma_px / E`. An estimate is rejected
/// as [`vsloss_core::NoEstimate::DegenerateMotion`] when `S < min_excitation` or when that
/// predicted relative standard deviation, taken at the point's desired depth `Z*`,
/// exceeds `max_relative_std`, using the nominal pixel noise of the run. Noise-free, only the absolute floor applies, so exact data
/// stays exact. Depths outside `[min_depth, max_depth]` are rejected as
/// [`vsloss_core::NoEstimate::Rejected`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DegeneracyRule {
    /// Absolute floor on the effective excitation `E`, px m; below it the window is
    /// degenerate whatever the noise.
    pub min_excitation: f64,
    /// Largest acceptable predicted relative standard deviation of `z`; `0` disables the
    /// noise-aware test.
    pub max_relative_std: f64,
    /// Smallest accepted depth, m.
    pub min_depth: f64,
    /// Largest accepted depth, m.
    pub max_depth: f64,
}

impl Default for DegeneracyRule {
    fn default() -> Self {
        DegeneracyRule { min_excitation: 1e-9, max_relative_std: 0.5, min_depth: 1e-3, max_depth: 1e3 }
    }
}

impl DegeneracyRule {
    /// The rule that only catches exactly zero motion and impossible depths: the paper's
    /// estimator as printed.
    pub fn paper() -> Self {
        DegeneracyRule { max_relative_std: 0.0, ..DegeneracyRule::default() }
    }

    /// Range checks.
    pub fn validate(&self, estimator: &str) -> Result<(), EstimatorError> {
        let check = |key: &str, v: f64, ok: bool, what: &str| {
            if ok && v.is_finite() {
                Ok(())
            } else {
                Err(EstimatorError::invalid(estimator, key, format!("{what}, got {v}")))
            }
        };
        check("degeneracy.min_excitation", self.min_excitation, self.min_excitation >= 0.0, "must be >= 0 px m")?;
        check("degeneracy.max_relative_std", self.max_relative_std, self.max_relative_std >= 0.0, "must be >= 0")?;
        check("degeneracy.min_depth", self.min_depth, self.min_depth > 0.0, "must be > 0 m")?;
        check("degeneracy.max_depth", self.max_depth, self.max_depth > self.min_depth, "must be > degeneracy.min_depth")
    }

    /// Applies the rule to a candidate depth with effective window excitation `excitation`
    /// (px m, [`Excitation::effective`]).
    ///
    /// The noise-aware test scales by `reference_depth`, a depth known before the estimate
    /// (the desired depth `Z*` of the point, or a previous estimate), never by the candidate
    /// itself: judging a candidate by its own value would accept small depths more easily
    /// than large ones and bias the accepted estimates low.
    #[inline]
    pub fn judge_at(
        &self,
        depth: f64,
        excitation: f64,
        pixel_sigma: f64,
        reference_depth: f64,
    ) -> Result<f64, vsloss_core::NoEstimate> {
        use vsloss_core::NoEstimate;
        if excitation.is_nan() || excitation < self.min_excitation || excitation == 0.0 {
            return Err(NoEstimate::DegenerateMotion);
        }
        if self.max_relative_std > 0.0 && reference_depth.abs() * pixel_sigma / excitation > self.max_relative_std {
            return Err(NoEstimate::DegenerateMotion);
        }
        if !(depth >= self.min_depth && depth <= self.max_depth) {
            return Err(NoEstimate::Rejected);
        }
        Ok(depth)
    }
}

/// Reads a `usize` window size from an estimator's parameters, rejecting 0.
pub fn validate_window(estimator: &str, n_pc: usize) -> Result<(), EstimatorError> {
    if n_pc == 0 {
        return Err(EstimatorError::invalid(estimator, "n_pc", "the window needs at least 1 past image, got 0"));
    }
    if n_pc > 100_000 {
        return Err(EstimatorError::invalid(estimator, "n_pc", format!("at most 100000 images, got {n_pc}")));
    }
    Ok(())
}

/// The reference depth per point for the noise-aware degeneracy test: the desired depths
/// of the context, which [`crate::validate_context`] has checked (one finite positive
/// depth per point) before any registered estimator is built.
pub fn reference_depths(ctx: &vsloss_core::EstimatorContext) -> Vec<f64> {
    ctx.desired_depths.clone()
}
