//! `algebraic-ls`: criterion (19) with each frame's residuals scaled by `alpha1_j`, solved
//! in closed form from sliding sums, so an update costs the same for any window size.
//!
//! **Method.** Multiplying the affine predictors of eqs. 17-18 by `alpha1_j` (eq. 14) gives
//! residuals that are polynomial in the poses: `alpha1 (X^ - X~) = c_X + d_X u` with
//! `u = 1/z(t)`, `c_X = alpha2 - alpha1 X~` and `d_X = alpha1 f T1 - alpha2 T3` (and
//! likewise in `Y`). Write `w_j = R_j (X_j/f, Y_j/f, 1)` for the past feature's ray in the
//! odometry frame, `p_j` for the past camera centre, `c` for the current one and `r1, r2,
//! r3` for the current camera axes (the columns of `R_t`). Then `alpha1 = r3 . w_j`,
//! `alpha2 = f r1 . w_j`, `T = R_t^T (p_j - c)`, and by the Binet-Cauchy identity
//! `d_X = f r2 . g_j`, `d_Y = -f r1 . g_j` with `g_j = w_j x (p_j - c) = n_j + c x w_j`,
//! where `(w_j, n_j = w_j x p_j)` are the Plücker coordinates of the past ray. So
//! `sum_j d^2 = f^2 (r1^T G r1 + r2^T G r2)` and
//! `sum_j c d = f (e1^T K r2 - e2^T K r1)` with `e1 = f r1 - X~ r3`, `e2 = f r2 - Y~ r3`,
//! `G = sum g g^T = S_nn + S_nw C^T + C S_wn + C S_ww C^T`, `K = sum w g^T = S_wn + S_ww C^T`,
//! `C = [c]_x`: everything the window contributes is in the sliding sums `S_ww = sum w w^T`,
//! `S_wn = sum w n^T`, `S_nn = sum n n^T`, `sum w` and `sum n` (27 numbers per point).
//! The minimiser is `u = -sum c d / sum d^2`, `z = 1/u`. Each new frame is added to the
//! sums and the frame leaving the window subtracted (O(1) per sample); after every `n_pc`
//! added frames the sums are recomputed from the stored rays about a new anchor (the
//! newest camera centre), still O(1) per sample on average. The re-summation bounds the
//! drift of the running sums, and the anchor keeps `c - anchor` within about two windows
//! of motion, so expanding `g_j = n_j + c x w_j` about it cancels no more than a few bits
//! (the sums agree with the direct O(n_pc) sums to 1e-12 relative, tested under noise
//! and occlusion).
//!
//! **Why not eq. 24 or exact-ls themselves.** Their frame terms contain `1/alpha1_j =
//! 1/(r3 . w_j)` (eq. 24 through `Num_j`, `Den_j`; exact-ls through `a` and `b`). As a
//! function of the current optical axis `r3` and the past ray `w_j`, `1/(r3 . w)` is not
//! a finite sum `sum_k phi_k(r3) psi_k(w)`: its expansion about `r3 . w = 1` contains every
//! power `(r3 . w)^m`, and the powers are linearly independent tensors of `w`. No finite
//! set of sums over past frames therefore gives eq. 24 or exact-ls exactly for an
//! arbitrary current pose; their cost stays linear in `n_pc`. Scaling the residual by
//! `alpha1_j` (this estimator) removes the division and with it the obstruction.
//!
//! **Relation to the others.** Noise-free, every frame's residuals vanish at the true
//! `u`, so the estimate is exact, like eq. 24 and exact-ls. Under noise it weights frame
//! `j` by `alpha1_j^2` where exact-ls weights it by 1 and eq. 24 (finding 3 of
//! `vsloss_core::model`) by `alpha1_j`; `alpha1_j` is the ratio of the point's depths
//! `(z(t) - T3) / z(t_j)`, near 1 over a short window.
//!
//! **Reference.** Criterion (19) and eqs. 11-18 of Durand Petiteville et al.; `H^ij` and
//! `T` as in `vsloss_core::model`, finding 2. Plücker coordinates and the Binet-Cauchy
//! identity: R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., section 3.2.2.
//!
//! **Frames and units.** Features in px centred on the principal point; poses from the
//! odometry (`H_O/C`), m; `f` the focal length the robot believes, px. The result is the
//! camera-frame `z` at `t`, m; the variance (m^2) is `z^4 sigma^2 / E^2` with the effective
//! excitation `E` of [`Excitation::effective`] computed from `d` (which equals `alpha1 b`),
//! so it treats `alpha1_j` as 1 in the noise model.
//!
//! **Failure modes.** Fewer than `n_pc` past frames: [`NoEstimate::TooFewFrames`]. Little
//! translation over the window: `sum d^2` tends to zero and the shared [`DegeneracyRule`]
//! reports [`NoEstimate::DegenerateMotion`]; impossible depths are
//! [`NoEstimate::Rejected`].
//!
//! ```
//! use vsloss_core::{DepthEstimate, DepthEstimator, EstimatorContext, Observation};
//! use vsloss_estimators::algebraic_ls::{AlgebraicLs, AlgebraicLsConfig};
//!
//! let (camera, track) = vsloss_core::synthetic::demo_track(40);
//! let ctx = EstimatorContext {
//!     n_points: 4, sampling_period: 0.05, focal: camera.focal,
//!     pixel_sigma: 0.0, odometry_sigma: 0.0, desired_depths: vec![1.0; 4],
//! };
//! let mut est = AlgebraicLs::new(AlgebraicLsConfig { n_pc: 10, ..Default::default() }, &ctx).unwrap();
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

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use vsloss_core::estimator::{
    DepthEstimate, DepthEstimator, EstimatorContext, EstimatorStats, NoEstimate, Observation,
};
use vsloss_core::{CameraToWorld, Pixel};

use crate::affine::{reference_depths, validate_window, DegeneracyRule, Excitation};
use crate::{Checked, EstimatorError, EstimatorParams};

/// The registered name.
pub const NAME: &str = "algebraic-ls";

/// Configuration of [`AlgebraicLs`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlgebraicLsConfig {
    /// Number of past images `n_pc` (>= 1).
    pub n_pc: usize,
    /// The degenerate-motion rule.
    pub degeneracy: DegeneracyRule,
}

impl Default for AlgebraicLsConfig {
    fn default() -> Self {
        AlgebraicLsConfig { n_pc: 10, degeneracy: DegeneracyRule::default() }
    }
}

impl EstimatorParams for AlgebraicLsConfig {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str =
        "criterion (19) scaled by alpha1, closed form from sliding Plücker sums: O(1) in n_pc";
    type Estimator = AlgebraicLs;
    fn validate(&self) -> Result<(), EstimatorError> {
        validate_window(NAME, self.n_pc)?;
        self.degeneracy.validate(NAME)
    }
    fn build(params: &Checked<Self>, ctx: &EstimatorContext) -> Result<AlgebraicLs, EstimatorError> {
        AlgebraicLs::new(**params, ctx)
    }
    fn window_size(&self) -> Option<usize> {
        Some(self.n_pc)
    }
}

/// One past frame of a point: its ray direction in the odometry frame and the camera
/// centre it was seen from.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ray {
    w: Vector3<f64>,
    p: Vector3<f64>,
}

/// The sliding sums of one point, about `anchor`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RaySums {
    anchor: Vector3<f64>,
    s_ww: Matrix3<f64>,
    s_wn: Matrix3<f64>,
    s_nn: Matrix3<f64>,
    sum_w: Vector3<f64>,
    sum_n: Vector3<f64>,
}

impl RaySums {
    fn zero(anchor: Vector3<f64>) -> Self {
        RaySums {
            anchor,
            s_ww: Matrix3::zeros(),
            s_wn: Matrix3::zeros(),
            s_nn: Matrix3::zeros(),
            sum_w: Vector3::zeros(),
            sum_n: Vector3::zeros(),
        }
    }

    #[inline]
    fn accumulate(&mut self, ray: &Ray, sign: f64) {
        let n = ray.w.cross(&(ray.p - self.anchor));
        let w = ray.w * sign;
        self.s_ww += w * ray.w.transpose();
        self.s_wn += w * n.transpose();
        self.s_nn += (n * sign) * n.transpose();
        self.sum_w += w;
        self.sum_n += n * sign;
    }
}

/// Per-point window: a ring of the last `n_pc` rays and their sums.
#[derive(Debug, Clone)]
struct PointWindow {
    rays: Vec<Ray>,
    /// Index of the oldest ray once the ring is full.
    head: usize,
    sums: RaySums,
    added_since_resum: usize,
}

impl PointWindow {
    fn new(capacity: usize) -> Self {
        PointWindow {
            rays: Vec::with_capacity(capacity),
            head: 0,
            sums: RaySums::zero(Vector3::zeros()),
            added_since_resum: 0,
        }
    }

    fn push(&mut self, ray: Ray, capacity: usize) {
        if self.rays.len() < capacity {
            self.rays.push(ray);
        } else {
            let old = std::mem::replace(&mut self.rays[self.head], ray);
            self.head = (self.head + 1) % capacity;
            self.sums.accumulate(&old, -1.0);
        }
        self.added_since_resum += 1;
        if self.added_since_resum >= capacity {
            self.resum(ray.p);
        } else {
            self.sums.accumulate(&ray, 1.0);
        }
    }

    /// Recomputes the sums of every stored ray about `anchor`.
    fn resum(&mut self, anchor: Vector3<f64>) {
        self.sums = RaySums::zero(anchor);
        for ray in &self.rays {
            self.sums.accumulate(ray, 1.0);
        }
        self.added_since_resum = 0;
    }
}

/// What one point's window gives at the current pose: `sum c d`, `sum d^2` and the
/// excitation of `d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlgebraicSums {
    /// `sum_j (c_X d_X + c_Y d_Y)`, px^2 m.
    pub sum_cd: f64,
    /// The excitation sums of `d` (which plays the role of `alpha1 b`).
    pub excitation: Excitation,
}

#[inline]
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn evaluate(sums: &RaySums, current: &CameraToWorld, f: f64, now: Pixel) -> AlgebraicSums {
    let r = &current.rotation;
    let (r1, r2, r3) = (r.column(0).into_owned(), r.column(1).into_owned(), r.column(2).into_owned());
    let c = skew(&(current.translation - sums.anchor));
    let ct = c.transpose();
    let g = sums.s_nn + sums.s_wn.transpose() * ct + c * sums.s_wn + c * sums.s_ww * ct;
    let k = sums.s_wn + sums.s_ww * ct;
    let sum_g = sums.sum_n + c * sums.sum_w;
    let e1 = r1 * f - r3 * now.x;
    let e2 = r2 * f - r3 * now.y;
    let sum_d2 = f * f * ((r1.transpose() * g * r1)[0] + (r2.transpose() * g * r2)[0]);
    let sum_cd = f * ((e1.transpose() * k * r2)[0] - (e2.transpose() * k * r1)[0]);
    AlgebraicSums {
        sum_cd,
        excitation: Excitation { sum_b2: sum_d2, sum_bx: f * r2.dot(&sum_g), sum_by: -f * r1.dot(&sum_g) },
    }
}

/// Running state of [`AlgebraicLs`].
#[derive(Debug, Clone)]
pub struct AlgebraicLs {
    config: AlgebraicLsConfig,
    focal: f64,
    pixel_sigma: f64,
    reference_depths: Vec<f64>,
    points: Vec<PointWindow>,
    stats: EstimatorStats,
}

impl AlgebraicLs {
    /// Builds the estimator; the configuration and the context are validated here, once.
    pub fn new(config: AlgebraicLsConfig, ctx: &EstimatorContext) -> Result<Self, EstimatorError> {
        EstimatorParams::validate(&config)?;
        crate::validate_context(NAME, ctx)?;
        Ok(AlgebraicLs {
            config,
            focal: ctx.focal,
            pixel_sigma: ctx.pixel_sigma,
            reference_depths: reference_depths(ctx),
            points: (0..ctx.n_points).map(|_| PointWindow::new(config.n_pc)).collect(),
            stats: EstimatorStats::default(),
        })
    }

    /// The window sums of `point` evaluated at `current` with the measured feature `now`
    /// (`None` before the window is full). Exposed for tests and benchmarks.
    pub fn sums(&self, point: usize, current: &CameraToWorld, now: Pixel) -> Option<AlgebraicSums> {
        let window = self.points.get(point)?;
        (window.rays.len() >= self.config.n_pc).then(|| evaluate(&window.sums, current, self.focal, now))
    }
}

impl DepthEstimator for AlgebraicLs {
    fn name(&self) -> &str {
        NAME
    }

    fn update(&mut self, obs: &Observation<'_>, out: &mut [DepthEstimate]) {
        let f = self.focal;
        let n_pc = self.config.n_pc;
        for (i, (slot, feature)) in out.iter_mut().zip(obs.features).enumerate() {
            let Some(now) = feature else {
                *slot = DepthEstimate::Missing(NoEstimate::NotMeasured);
                continue;
            };
            let window = &self.points[i];
            if window.rays.len() < n_pc {
                *slot = DepthEstimate::Missing(NoEstimate::TooFewFrames);
                continue;
            }
            self.stats.attempts += 1;
            let s = evaluate(&window.sums, obs.odometry, f, *now);
            let z = -s.excitation.sum_b2 / s.sum_cd;
            let e = s.excitation.effective();
            *slot = match self.config.degeneracy.judge_at(z, e, self.pixel_sigma, self.reference_depths[i]) {
                Ok(z) => {
                    let var_u = self.pixel_sigma * self.pixel_sigma / (e * e);
                    DepthEstimate::Valid { depth: z, variance: Some(z.powi(4) * var_u) }
                }
                Err(why) => {
                    self.stats.count_rejection(why);
                    DepthEstimate::Missing(why)
                }
            };
        }
        let rotation = &obs.odometry.rotation;
        for (window, feature) in self.points.iter_mut().zip(obs.features) {
            if let Some(px) = feature {
                let w = rotation * Vector3::new(px.x / f, px.y / f, 1.0);
                let ray = Ray { w, p: obs.odometry.translation };
                window.push(ray, n_pc);
            }
        }
    }

    fn stats(&self) -> EstimatorStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affine::affine_terms;
    use vsloss_core::window::FrameWindow;

    /// The direct O(n_pc) sums of the same criterion, from the affine terms of eqs. 14-18:
    /// `d = alpha1 b`, `c = alpha1 (a - X~)`.
    fn direct(
        window: &FrameWindow,
        point: usize,
        n_pc: usize,
        current: &CameraToWorld,
        f: f64,
        now: Pixel,
    ) -> (f64, f64) {
        let (mut cd, mut d2) = (0.0, 0.0);
        for frame in window.relative_to(point, n_pc, current) {
            let a = affine_terms(&frame, f);
            let (dx, dy) = (a.alpha1 * a.b_x, a.alpha1 * a.b_y);
            let (cx, cy) = (a.alpha1 * (a.a_x - now.x), a.alpha1 * (a.a_y - now.y));
            cd += cx * dx + cy * dy;
            d2 += dx * dx + dy * dy;
        }
        (cd, d2)
    }

    /// Under noise, occlusions and a whole-image loss, the sliding sums agree with the
    /// direct sums to 1e-12 relative, from a one-frame window to a 120-frame one.
    #[test]
    fn sliding_sums_match_the_direct_sums() {
        let (camera, track) = vsloss_core::synthetic::demo_track(300);
        let f = camera.focal;
        let ctx = EstimatorContext {
            n_points: 4,
            sampling_period: 0.05,
            focal: f,
            pixel_sigma: 1.0,
            odometry_sigma: 0.0,
            desired_depths: vec![2.0; 4],
        };
        for n_pc in [1, 7, 25, 120] {
            let config = AlgebraicLsConfig { n_pc, degeneracy: DegeneracyRule::paper() };
            let mut est = AlgebraicLs::new(config, &ctx).unwrap();
            let mut window = FrameWindow::new(4, n_pc);
            let mut out = vec![DepthEstimate::valid(1.0); 4];
            let mut compared = 0;
            for s in &track {
                let k = s.sample;
                let features: Vec<Option<Pixel>> = s
                    .features
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let p = (*p)?;
                        let hidden = (i == 1 && k % 29 < 3) || (60..64).contains(&k);
                        let noise = ((k * 7 + i * 13) % 11) as f64 * 0.3 - 1.5;
                        (!hidden).then(|| Pixel::new(p.x + noise, p.y - 0.5 * noise))
                    })
                    .collect();
                for (i, now) in features.iter().enumerate() {
                    let Some(now) = now else { continue };
                    let Some(sums) = est.sums(i, &s.pose, *now) else { continue };
                    let (cd, d2) = direct(&window, i, n_pc, &s.pose, f, *now);
                    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
                    assert!(
                        rel(sums.excitation.sum_b2, d2) < 1e-12,
                        "n_pc={n_pc} k={k} i={i}: {} vs {d2}",
                        sums.excitation.sum_b2
                    );
                    assert!(rel(sums.sum_cd, cd) < 1e-12, "n_pc={n_pc} k={k} i={i}: {} vs {cd}", sums.sum_cd);
                    compared += 1;
                }
                let obs = Observation {
                    sample: k,
                    time: k as f64 * 0.05,
                    features: &features,
                    odometry: &s.pose,
                    screw: &s.screw,
                };
                est.update(&obs, &mut out);
                window.push(k, &s.pose, &features);
            }
            assert!(compared > 300, "n_pc={n_pc}: only {compared} compared");
        }
    }

    #[test]
    fn noise_free_estimates_are_exact_and_bad_config_is_named() {
        let (camera, track) = vsloss_core::synthetic::demo_track(160);
        let ctx = EstimatorContext {
            n_points: 4,
            sampling_period: 0.05,
            focal: camera.focal,
            pixel_sigma: 0.0,
            odometry_sigma: 0.0,
            desired_depths: vec![2.0; 4],
        };
        let mut est = AlgebraicLs::new(AlgebraicLsConfig { n_pc: 50, ..Default::default() }, &ctx).unwrap();
        let mut out = vec![DepthEstimate::valid(1.0); 4];
        let mut worst: f64 = 0.0;
        for s in &track {
            let obs =
                Observation { sample: s.sample, time: 0.0, features: &s.features, odometry: &s.pose, screw: &s.screw };
            est.update(&obs, &mut out);
            if s.sample >= 50 {
                for (e, z) in out.iter().zip(&s.depths) {
                    let Some(d) = e.depth() else { panic!("k={} {e:?}", s.sample) };
                    worst = worst.max((d - z).abs());
                }
            }
        }
        assert!(worst < 1e-9, "worst error {worst}");
        let err = AlgebraicLs::new(AlgebraicLsConfig { n_pc: 0, ..Default::default() }, &ctx).unwrap_err();
        assert!(err.to_string().contains("n_pc"), "{err}");
    }
}
