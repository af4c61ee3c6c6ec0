//! Servo diagnostics in the style of ViSP's `vpServo`: the rank and singular values of
//! the interaction matrix the controller uses, and the eigenvalues of `L_hat^+ L`.
//!
//! With the law `v = -lambda L_hat^+ e` (eq. 3) and the true interaction matrix `L`, the
//! feature error obeys `de/dt = -lambda L L_hat^+ e`. The non-zero eigenvalues of the
//! `2N x 2N` matrix `L L_hat^+` are those of the `6 x 6` matrix `L_hat^+ L`, so `e = 0` is
//! locally asymptotically stable in the camera's configuration space when every
//! eigenvalue of `L_hat^+ L` has a positive real part, and unstable when one has a
//! negative real part. A real part near zero is a slow mode. With `L_hat = L` (true depth
//! in `L`, exact features) the matrix is the identity.
//!
//! `L_hat` is built from what the controller uses: the current features (measured, or
//! predicted during a loss) with the depth chosen by [`DepthInL`] (for
//! [`DepthInL::Mean`], `(L(s, Z) + L(s*, Z*)) / 2`). `L` is built from the true features
//! and the true depths. Both are in normalised coordinates.
//!
//! A degenerate situation (fewer than three points, a non-finite entry, a decomposition
//! that does not converge within its iteration cap) gives `None`, never a NaN.

use nalgebra::{DMatrix, Matrix6};

use crate::camera::Pixel;
use crate::feature::PointFeature;
use crate::ibvs::DepthInL;
use crate::scenario::Goal;
use crate::simulation::{CheckedRunSpec, Observer, PointState, SampleView};

/// Singular values below this fraction of the largest count as zero for the rank and
/// the pseudo-inverse (the same cut-off as the control law's SVD fallback).
pub const RANK_RELATIVE_CUTOFF: f64 = crate::ibvs::SVD_RELATIVE_CUTOFF;

/// Iteration cap of the SVD and Schur decompositions: they stop, converged or not.
pub const MAX_DECOMPOSITION_ITERATIONS: usize = 500;

/// Convergence tolerance of the SVD and Schur iterations. The Schur iteration on a
/// matrix near the identity (the ideal case) stalls at `f64::EPSILON`.
pub const DECOMPOSITION_TOLERANCE: f64 = 1e-13;

/// One point as the diagnostics see it. Features are normalised (`X / f`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiagnosticPoint {
    /// The feature the controller uses (measured, or predicted during a loss).
    pub s: [f64; 2],
    /// The desired feature `s*`.
    pub s_star: [f64; 2],
    /// The depth the controller puts in `L_hat`, m.
    pub z_used: f64,
    /// The desired depth `Z*`, m.
    pub z_star: f64,
    /// The true feature, normalised.
    pub s_true: [f64; 2],
    /// The true depth, m.
    pub z_true: f64,
}

/// The diagnostics of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoDiagnostics {
    /// Numerical rank of `L_hat` (at most 6).
    pub rank: usize,
    /// Smallest singular value of `L_hat`.
    pub singular_min: f64,
    /// Largest singular value of `L_hat`.
    pub singular_max: f64,
    /// Smallest real part of the eigenvalues of `L_hat^+ L`.
    pub eigen_real_min: f64,
    /// Largest real part of the eigenvalues of `L_hat^+ L`.
    pub eigen_real_max: f64,
    /// Largest `|z_used / z_true - 1|` over the points.
    pub depth_relative_error_max: f64,
}

fn stacked(points: &[DiagnosticPoint], row: impl Fn(&DiagnosticPoint) -> [[f64; 6]; 2]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(2 * points.len(), 6);
    for (i, p) in points.iter().enumerate() {
        let rows = row(p);
        for (r, values) in rows.iter().enumerate() {
            for (c, v) in values.iter().enumerate() {
                m[(2 * i + r, c)] = *v;
            }
        }
    }
    m
}

/// `L_hat` as the controller builds it for `mode` (the true-depth mode uses the true
/// depth in `z_used`, as the driver passes it).
pub fn controller_interaction(points: &[DiagnosticPoint], mode: DepthInL) -> DMatrix<f64> {
    match mode {
        DepthInL::Mean => stacked(points, |p| {
            let a = PointFeature::new(p.s[0], p.s[1]).interaction(p.z_used);
            let b = PointFeature::new(p.s_star[0], p.s_star[1]).interaction(p.z_star);
            let mut out = [[0.0; 6]; 2];
            for r in 0..2 {
                for c in 0..6 {
                    out[r][c] = 0.5 * (a[r][c] + b[r][c]);
                }
            }
            out
        }),
        DepthInL::Desired => stacked(points, |p| PointFeature::new(p.s[0], p.s[1]).interaction(p.z_star)),
        DepthInL::True | DepthInL::Estimated => {
            stacked(points, |p| PointFeature::new(p.s[0], p.s[1]).interaction(p.z_used))
        }
    }
}

/// The smallest and largest real parts of the eigenvalues of `m`.
///
/// The Schur iteration runs on `(m - mu I) / scale` (`mu` the mean of the diagonal,
/// `scale` the largest entry left): near the identity, which is the ideal case, the
/// unshifted iteration stalls on off-diagonal entries of a few ulps.
fn eigen_real_range(m: &Matrix6<f64>) -> Option<(f64, f64)> {
    let mu = m.trace() / 6.0;
    let centred = m - Matrix6::identity() * mu;
    let scale = centred.amax();
    if scale == 0.0 {
        return Some((mu, mu));
    }
    let schur = (centred / scale).try_schur(DECOMPOSITION_TOLERANCE, MAX_DECOMPOSITION_ITERATIONS)?;
    let re = schur.complex_eigenvalues().map(|c| mu + scale * c.re);
    Some((re.min(), re.max()))
}

/// Computes the diagnostics, or `None` in a degenerate situation (see the module doc).
pub fn servo_diagnostics(points: &[DiagnosticPoint], mode: DepthInL) -> Option<ServoDiagnostics> {
    if points.len() < 3 {
        return None;
    }
    let l_hat = controller_interaction(points, mode);
    let l_true = stacked(points, |p| PointFeature::new(p.s_true[0], p.s_true[1]).interaction(p.z_true));
    if !(l_hat.iter().all(|v| v.is_finite()) && l_true.iter().all(|v| v.is_finite())) {
        return None;
    }
    let svd = l_hat.try_svd(true, true, DECOMPOSITION_TOLERANCE, MAX_DECOMPOSITION_ITERATIONS)?;
    let singular_max = svd.singular_values.max();
    let singular_min = svd.singular_values.min();
    let cutoff = singular_max * RANK_RELATIVE_CUTOFF;
    let rank = svd.singular_values.iter().filter(|s| **s > cutoff).count();
    let pinv = svd.pseudo_inverse(cutoff).ok()?;
    let product = pinv * l_true;
    let (eigen_real_min, eigen_real_max) = eigen_real_range(&Matrix6::from_iterator(product.iter().copied()))?;
    let depth_relative_error_max = points.iter().map(|p| (p.z_used / p.z_true - 1.0).abs()).fold(0.0_f64, f64::max);
    let out =
        ServoDiagnostics { rank, singular_min, singular_max, eigen_real_min, eigen_real_max, depth_relative_error_max };
    let finite = [singular_min, singular_max, eigen_real_min, eigen_real_max, depth_relative_error_max]
        .iter()
        .all(|v| v.is_finite());
    finite.then_some(out)
}

/// The diagnostics of one sample, as [`ServoObserver`] records them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiagnosticsRow {
    /// Sample index `k`.
    pub sample: usize,
    /// Run time, s.
    pub time: f64,
    /// `None` when the controller had fewer than three points or a decomposition failed.
    pub servo: Option<ServoDiagnostics>,
    /// `||s - s*||` over the points the controller uses, px (`None` with none).
    pub measured_error_px: Option<f64>,
    /// `||s_true - s*||` over every point the true camera images, px (`None` with none).
    pub true_error_px: Option<f64>,
    /// `||(V, Omega)||` of the screw computed at `k`.
    pub screw_norm: f64,
}

/// What the servo diagnostics of a run need besides each sample's points: the
/// depth-in-`L` mode, the true camera's focal length and the goal.
///
/// The true interaction matrix uses the true camera's focal length for the true
/// features; `L_hat` uses the focal length the robot believes. With a focal error the two
/// normalisations differ, and the eigenvalues then describe `L_hat^+ L` as each side
/// sees it (an approximation of the loop's linearisation).
#[derive(Debug, Clone, PartialEq)]
pub struct ServoContext {
    mode: DepthInL,
    true_focal: f64,
    goal: Goal,
}

/// One point of one sample as the simulation or its records hold it (pixels from the
/// principal point, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplePoint {
    /// The feature the controller uses.
    pub current: Option<Pixel>,
    /// The depth that entered `L`.
    pub depth_in_l: Option<f64>,
    /// The noise-free feature.
    pub true_pixel: Option<Pixel>,
    /// The true depth.
    pub true_depth: f64,
}

impl From<&PointState> for SamplePoint {
    fn from(p: &PointState) -> Self {
        SamplePoint { current: p.current, depth_in_l: p.depth_in_l, true_pixel: p.true_pixel, true_depth: p.true_depth }
    }
}

impl ServoContext {
    /// A context for this depth-in-`L` mode, true focal length (px) and goal.
    pub fn new(mode: DepthInL, true_focal: f64, goal: Goal) -> Self {
        ServoContext { mode, true_focal, goal }
    }

    /// The context of a checked run.
    pub fn of(spec: &CheckedRunSpec) -> Self {
        ServoContext::new(spec.scenario.depth_in_l, spec.scenario.camera.focal, spec.goal().clone())
    }

    /// The diagnostics of one sample: its `points` (in point order), the focal length the
    /// robot believes `f_hat` (px) and the norm of the screw computed there; `scratch` is
    /// reused between samples.
    pub fn diagnose(
        &self,
        (sample, time): (usize, f64),
        points: impl Iterator<Item = SamplePoint> + Clone,
        f_hat: f64,
        screw_norm: f64,
        scratch: &mut Vec<DiagnosticPoint>,
    ) -> DiagnosticsRow {
        scratch.clear();
        for (i, p) in points.clone().enumerate() {
            let (Some(cur), Some(z), Some(truth), Some(star), Some(&z_star)) =
                (p.current, p.depth_in_l, p.true_pixel, self.goal.features.get(i), self.goal.depths.get(i))
            else {
                continue;
            };
            scratch.push(DiagnosticPoint {
                s: [cur.x / f_hat, cur.y / f_hat],
                s_star: [star.x / f_hat, star.y / f_hat],
                z_used: z,
                z_star,
                s_true: [truth.x / self.true_focal, truth.y / self.true_focal],
                z_true: p.true_depth,
            });
        }
        let goal = &self.goal.features;
        let measured = points.clone().zip(goal).filter_map(|(p, g)| Some(p.current?.distance(g)));
        let truth = points.zip(goal).filter_map(|(p, g)| Some(p.true_pixel?.distance(g)));
        DiagnosticsRow {
            sample,
            time,
            servo: servo_diagnostics(scratch, self.mode),
            measured_error_px: norm(measured),
            true_error_px: norm(truth),
            screw_norm,
        }
    }
}

/// An [`Observer`] that computes the servo diagnostics at every sample it is given
/// ([`ServoContext::diagnose`]).
#[derive(Debug, Clone)]
pub struct ServoObserver {
    context: ServoContext,
    scratch: Vec<DiagnosticPoint>,
    /// One row per observed sample.
    pub rows: Vec<DiagnosticsRow>,
}

impl ServoObserver {
    /// An observer for a run with this depth-in-`L` mode, true focal length (px) and goal.
    pub fn new(mode: DepthInL, true_focal: f64, goal: Goal) -> Self {
        ServoObserver { context: ServoContext::new(mode, true_focal, goal), scratch: Vec::new(), rows: Vec::new() }
    }
}

fn norm(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, count) = values.fold((0.0, 0usize), |(s, c), v| (s + v * v, c + 1));
    (count > 0).then(|| sum.sqrt())
}

impl Observer for ServoObserver {
    fn observe(&mut self, view: &SampleView<'_>) {
        let row = self.context.diagnose(
            (view.sample, view.time),
            view.points.iter().map(SamplePoint::from),
            view.focal,
            view.screw.norm(),
            &mut self.scratch,
        );
        self.rows.push(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z_used: [f64; 4], z_true: f64) -> Vec<DiagnosticPoint> {
        let s = [[-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1], [0.1, 0.1]];
        (0..4)
            .map(|i| DiagnosticPoint { s: s[i], s_star: s[i], z_used: z_used[i], z_star: 2.0, s_true: s[i], z_true })
            .collect()
    }

    #[test]
    fn true_depths_give_the_identity() {
        let d = servo_diagnostics(&square([2.0; 4], 2.0), DepthInL::True).unwrap();
        assert_eq!(d.rank, 6);
        assert!((d.eigen_real_min - 1.0).abs() < 1e-10 && (d.eigen_real_max - 1.0).abs() < 1e-10);
        assert_eq!(d.depth_relative_error_max, 0.0);
        assert!(d.singular_min > 0.0 && d.singular_max >= d.singular_min);
    }

    #[test]
    fn a_common_depth_scale_keeps_every_eigenvalue_positive() {
        // Every depth 10 % too large: L_hat = L diag(I/1.1, I), so L_hat^+ L = diag(1.1 I, I).
        let d = servo_diagnostics(&square([2.2; 4], 2.0), DepthInL::Estimated).unwrap();
        assert!((d.eigen_real_min - 1.0).abs() < 1e-9 && (d.eigen_real_max - 1.1).abs() < 1e-9, "{d:?}");
        assert!((d.depth_relative_error_max - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_eigenvalues_are_those_of_the_product() {
        let pts = square([1.7, 2.4, 2.0, 2.9], 2.0);
        let d = servo_diagnostics(&pts, DepthInL::Estimated).unwrap();
        // Trace of L_hat^+ L equals the sum of its eigenvalues; the extremes bracket its mean.
        let l_hat = controller_interaction(&pts, DepthInL::Estimated);
        let l_true = controller_interaction(&square([2.0; 4], 2.0), DepthInL::Estimated);
        let product = l_hat.pseudo_inverse(1e-12).unwrap() * l_true;
        let mean = product.trace() / 6.0;
        assert!(d.eigen_real_min <= mean + 1e-12 && mean <= d.eigen_real_max + 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_missing_not_nan() {
        let mut pts = square([2.0; 4], 2.0);
        assert!(servo_diagnostics(&pts[..2], DepthInL::True).is_none());
        pts[0].z_used = f64::NAN;
        assert!(servo_diagnostics(&pts, DepthInL::Estimated).is_none());
        pts[0].z_used = 0.0;
        assert!(servo_diagnostics(&pts, DepthInL::Estimated).is_none());
    }
}
