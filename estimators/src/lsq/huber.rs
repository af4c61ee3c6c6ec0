//! The exact minimiser of a one-dimensional Huber problem `min_u sum_i rho_delta(b_i u - c_i)`.
//!
//! **Method.** With `rho_delta(r) = r^2 / 2` for `|r| <= delta` and `delta |r| - delta^2 / 2`
//! beyond, the objective `F(u)` is convex and piecewise quadratic; its derivative
//! `F'(u) = sum_i b_i clamp(b_i u - c_i, -delta, delta)` is continuous, non-decreasing and
//! piecewise linear, with breakpoints where a residual crosses `+-delta`,
//! `u = (c_i +- delta) / b_i`. On a segment between breakpoints the split of the residuals
//! into the quadratic set `Q` (`|r_i| <= delta`) and the linear set `L` is fixed and
//! `F'(u) = 0` gives
//! `u = (sum_Q b_i c_i - delta sum_L |b_i| s_i) / sum_Q b_i^2` with `s_i = sign(b_i r_i)`.
//! [`Huber1d::solve`] first tries this *segment step* from a warm start (the previous
//! sample's solution): a step that lands in the segment it was computed for (same split) is
//! the minimiser, certified, which is semismooth Newton on `F'`. After `MAX_NEWTON_STEPS`
//! uncertified steps it falls back to the breakpoint sweep: the `2 n` breakpoints are
//! sorted, `F'` is followed from `-delta sum |b_i|` at `-inf` by updating its slope and
//! offset at each breakpoint, and the segment where it changes sign is solved by the same
//! segment step. Either way the value is that of the segment formula for the minimiser's
//! split, so it does not depend on the warm start. The cost is `O(n)` per Newton step and
//! `O(n log n)` for the sweep; the scratch storage is allocated once.
//!
//! **Reference.** P. J. Huber, "Robust estimation of a location parameter", Ann. Math.
//! Statist. 35 (1964), section 4; the piecewise-linear derivative and its root by sorting
//! the knots: Madsen and Nielsen, "Finite algorithms for robust linear regression", BIT 30
//! (1990).
//!
//! **Failure modes.** No residual with `b_i != 0`, or non-finite data: `None`. When the
//! minimiser is not unique (every residual of a segment in the linear regime and
//! `F' = 0` on it), the segment's midpoint is returned.
//!
//! ```
//! use vsloss_estimators::lsq::huber::Huber1d;
//! // Residuals u - c: the Huber location of {1, 2, 3, 100} with delta = 1 is 2.5.
//! let mut h = Huber1d::with_capacity(4);
//! let s = h.solve(&[1.0; 4], &[1.0, 2.0, 3.0, 100.0], 1.0, None).unwrap();
//! assert!((s.u - 2.5).abs() < 1e-15);
//! ```

/// Uncertified segment steps before the sweep.
pub const MAX_NEWTON_STEPS: usize = 3;

/// How [`Huber1d::solve`] found the minimiser.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HuberSolution {
    /// The minimiser.
    pub u: f64,
    /// Segment steps taken from the warm start (certified or not).
    pub newton_steps: usize,
    /// Whether the breakpoint sweep ran.
    pub swept: bool,
}

/// Scratch storage of the breakpoint sweep.
#[derive(Debug, Clone, Default)]
pub struct Huber1d {
    /// `(position, change of the slope of F', change of its offset)`.
    events: Vec<(f64, f64, f64)>,
}

/// The split at `u` as the line `F'(v) = slope v - offset` of `u`'s segment.
#[derive(Debug, Clone, Copy)]
struct Segment {
    slope: f64,
    offset: f64,
}

impl Segment {
    fn at(b: &[f64], c: &[f64], delta: f64, u: f64) -> Segment {
        let (mut slope, mut offset) = (0.0, 0.0);
        for (bi, ci) in b.iter().zip(c) {
            let r = bi * u - ci;
            if r.abs() <= delta {
                slope += bi * bi;
                offset += bi * ci;
            } else {
                offset -= delta * bi * r.signum();
            }
        }
        Segment { slope, offset }
    }

    /// The root of the segment's line, if it has a slope.
    fn root(&self) -> Option<f64> {
        let v = self.offset / self.slope;
        (self.slope > 0.0 && v.is_finite()).then_some(v)
    }
}

/// The segment step for the split at `u`: the root of `F'` on the segment containing `u`,
/// if the quadratic set is not empty.
fn segment_step(b: &[f64], c: &[f64], delta: f64, u: f64) -> Option<f64> {
    Segment::at(b, c, delta, u).root()
}

/// Whether `u` and `v` split the residuals alike (within a relative slack of `1e-9 delta`,
/// for residuals on a breakpoint).
fn same_split(b: &[f64], c: &[f64], delta: f64, u: f64, v: f64) -> bool {
    let slack = 1e-9 * delta;
    b.iter().zip(c).all(|(bi, ci)| {
        let (r0, r1) = (bi * u - ci, bi * v - ci);
        if r0.abs() <= delta {
            r1.abs() <= delta + slack
        } else {
            r1.abs() >= delta - slack && r1.signum() == r0.signum()
        }
    })
}

/// The segment step from `u`, if it stays in `u`'s segment: then it is the minimiser.
pub fn certified_step(b: &[f64], c: &[f64], delta: f64, u: f64) -> Option<f64> {
    segment_step(b, c, delta, u).filter(|&v| same_split(b, c, delta, u, v))
}

impl Huber1d {
    /// Scratch for up to `n` residuals (more reallocate).
    pub fn with_capacity(n: usize) -> Self {
        Huber1d { events: Vec::with_capacity(2 * n) }
    }

    /// The minimiser of `sum_i rho_delta(b_i u - c_i)`, warm-started from `start`.
    ///
    /// Each segment step also gives the sign of `F'` at its starting point, so the steps
    /// narrow a bracket `(lo, hi)` of the minimiser, and the sweep sorts only the
    /// breakpoints inside it, starting from `lo`'s segment.
    pub fn solve(&mut self, b: &[f64], c: &[f64], delta: f64, start: Option<f64>) -> Option<HuberSolution> {
        if b.len() != c.len() || !(delta.is_finite() && delta > 0.0) {
            return None;
        }
        let mut newton_steps = 0;
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut lo_segment = None;
        if let Some(mut u) = start.filter(|u| u.is_finite()) {
            while newton_steps < MAX_NEWTON_STEPS {
                newton_steps += 1;
                let seg = Segment::at(b, c, delta, u);
                if seg.slope * u - seg.offset < 0.0 {
                    lo = u;
                    lo_segment = Some(seg);
                } else {
                    hi = u;
                }
                let Some(v) = seg.root() else { break };
                if same_split(b, c, delta, u, v) {
                    return Some(HuberSolution { u: v, newton_steps, swept: false });
                }
                // Keep the iterate inside the bracket.
                u = if v > lo && v < hi {
                    v
                } else if lo.is_finite() && hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    break;
                };
            }
        }
        self.sweep(b, c, delta, lo, hi, lo_segment).map(|u| HuberSolution { u, newton_steps, swept: true })
    }

    /// The breakpoint sweep over `(lo, hi)`, from the line of `lo`'s segment (or from
    /// `-inf`, where every residual is linear).
    fn sweep(
        &mut self,
        b: &[f64],
        c: &[f64],
        delta: f64,
        lo: f64,
        hi: f64,
        lo_segment: Option<Segment>,
    ) -> Option<f64> {
        self.events.clear();
        let (mut slope, mut offset) = (0.0, 0.0);
        let mut any = false;
        for (&bi, &ci) in b.iter().zip(c) {
            if !(bi.is_finite() && ci.is_finite()) {
                return None;
            }
            if bi == 0.0 {
                continue;
            }
            any = true;
            let (e1, e2) = ((ci - delta) / bi, (ci + delta) / bi);
            let ab = bi.abs();
            // Left of both breakpoints the residual is linear with b psi = -delta |b|; it
            // enters the quadratic regime at the first and leaves it at the second.
            offset -= delta * ab;
            for (e, d_slope, d_offset) in
                [(e1.min(e2), bi * bi, -bi * ci + delta * ab), (e1.max(e2), -bi * bi, bi * ci + delta * ab)]
            {
                if e > lo && e < hi {
                    self.events.push((e, d_slope, d_offset));
                }
            }
        }
        if !any {
            return None;
        }
        if let Some(seg) = lo_segment {
            slope = seg.slope;
            offset = -seg.offset;
        }
        self.events.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
        let mut left = lo;
        let mut right = hi;
        for &(e, d_slope, d_offset) in &self.events {
            if slope * e + offset >= 0.0 {
                right = e;
                break;
            }
            slope += d_slope;
            offset += d_offset;
            left = e;
        }
        // The split is fixed inside (left, right): solve there, exactly.
        let inside = match (left.is_finite(), right.is_finite()) {
            (true, true) => 0.5 * (left + right),
            (false, true) => right - 1.0 - right.abs(),
            (true, false) => left + 1.0 + left.abs(),
            (false, false) => 0.0,
        };
        let v = match segment_step(b, c, delta, inside) {
            Some(v) => v.max(left).min(right),
            // Every residual linear on the segment: F' = 0 on all of it.
            None => inside,
        };
        v.is_finite().then_some(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn objective(b: &[f64], c: &[f64], delta: f64, u: f64) -> f64 {
        b.iter()
            .zip(c)
            .map(|(bi, ci)| {
                let r = (bi * u - ci).abs();
                if r <= delta {
                    0.5 * r * r
                } else {
                    delta * r - 0.5 * delta * delta
                }
            })
            .sum()
    }

    fn derivative(b: &[f64], c: &[f64], delta: f64, u: f64) -> f64 {
        b.iter().zip(c).map(|(bi, ci)| bi * (bi * u - ci).clamp(-delta, delta)).sum()
    }

    /// Residuals like robust-huber's: slopes of one sign, targets `b u* + noise`, outliers.
    fn random_problem(rng: &mut ChaCha8Rng, n: usize) -> (Vec<f64>, Vec<f64>) {
        let u_true = 0.3 + rng.random::<f64>();
        let b: Vec<f64> = (0..n)
            .map(|_| 5.0 + 60.0 * rng.random::<f64>() * if rng.random::<f64>() < 0.3 { -1.0 } else { 1.0 })
            .collect();
        let c = b
            .iter()
            .map(|bi| {
                let noise = 4.0 * (rng.random::<f64>() - 0.5);
                let outlier = if rng.random::<f64>() < 0.1 { 300.0 * (rng.random::<f64>() - 0.5) } else { 0.0 };
                bi * u_true + noise + outlier
            })
            .collect();
        (b, c)
    }

    #[test]
    fn the_sweep_finds_the_root_of_the_derivative() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut h = Huber1d::with_capacity(8);
        for trial in 0..2000 {
            let n = 1 + trial % 60;
            let (b, c) = random_problem(&mut rng, n);
            let delta = 0.5 + 4.0 * rng.random::<f64>();
            let s = h.solve(&b, &c, delta, None).unwrap();
            assert!(s.swept);
            let scale: f64 = b.iter().map(|v| v.abs()).sum::<f64>() * delta;
            let d = derivative(&b, &c, delta, s.u);
            assert!(d.abs() <= 1e-12 * scale, "trial {trial}: F'(u) = {d:e}");
            // A minimum: no better value nearby (convexity makes it global).
            let f = objective(&b, &c, delta, s.u);
            for du in [1e-6, -1e-6, 1e-3, -1e-3] {
                assert!(objective(&b, &c, delta, s.u + du) >= f - 1e-12 * f.max(1.0));
            }
        }
    }

    #[test]
    fn the_warm_start_changes_the_path_not_the_value() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut h = Huber1d::default();
        let (mut certified, mut total) = (0, 0);
        for _ in 0..500 {
            let (b, c) = random_problem(&mut rng, 50);
            let cold = h.solve(&b, &c, 4.0, None).unwrap();
            for start in [cold.u * (1.0 + 1e-3), cold.u + 0.2, -3.0] {
                let warm = h.solve(&b, &c, 4.0, Some(start)).unwrap();
                total += 1;
                certified += usize::from(!warm.swept);
                assert_eq!(warm.u.to_bits(), cold.u.to_bits(), "start {start}");
            }
        }
        // Near starts certify without the sweep.
        assert!(certified * 3 > total, "{certified} of {total} certified");
    }

    #[test]
    fn small_cases_by_hand() {
        let mut h = Huber1d::default();
        // A location problem: the median-like Huber estimate of {0, 0, 10} with delta 1:
        // two quadratic at u, one linear: 2 u - 1 = 0.
        let s = h.solve(&[1.0; 3], &[0.0, 0.0, 10.0], 1.0, None).unwrap();
        assert!((s.u - 0.5).abs() < 1e-15, "{s:?}");
        // Negative slopes are handled: b = -1 is the same problem in -u.
        let s = h.solve(&[-1.0; 3], &[0.0, 0.0, 10.0], 1.0, Some(7.0)).unwrap();
        assert!((s.u + 0.5).abs() < 1e-15, "{s:?}");
        // Two far clusters, all linear at the optimum: any u between them, the midpoint.
        let s = h.solve(&[1.0; 2], &[-10.0, 10.0], 1.0, None).unwrap();
        assert!(s.u.abs() <= 9.0, "{s:?}");
        assert!(h.solve(&[0.0; 3], &[1.0, 2.0, 3.0], 1.0, None).is_none());
        assert!(h.solve(&[1.0], &[f64::NAN], 1.0, None).is_none());
        assert!(h.solve(&[1.0], &[1.0], 0.0, None).is_none());
    }
}
