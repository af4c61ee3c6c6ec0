//! Arrowhead normal equations solved by the Schur complement on the shared parameters.
//!
//! **Method.** A least-squares problem whose unknowns split into `n` independent blocks of
//! `P` parameters (one per point) and `Q` parameters shared by all blocks (a focal length,
//! a scale) has Gauss-Newton normal equations with arrowhead structure:
//!
//! ```text
//! [ A_1          C_1 ] [dx_1]     [g_1]
//! [      ...     ... ] [ .. ] = - [ ..]
//! [          A_n C_n ] [dx_n]     [g_n]
//! [ C_1^T .. C_n^T D ] [dx_s]     [g_s]
//! ```
//!
//! with `A_i` (`P x P`), `C_i` (`P x Q`), `D` (`Q x Q`). Eliminating the blocks leaves the
//! Schur complement `S = D - sum_i C_i^T A_i^-1 C_i` and the reduced gradient
//! `g_r = g_s - sum_i C_i^T A_i^-1 g_i`; then `S dx_s = -g_r` and
//! `dx_i = -A_i^-1 (g_i + C_i dx_s)`. The cost is `O(n (P^3 + P^2 Q + P Q^2) + Q^3)`
//! instead of `O((n P + Q)^3)` for the dense system. With the shared parameters *held*,
//! `dx_s = 0` and each block is solved on its own. Marquardt damping adds
//! `lambda (H_kk + DAMPING_FLOOR)` to every diagonal entry of `H`.
//!
//! The blocks are nalgebra fixed-size matrices factored by Cholesky on the stack; all
//! storage is allocated once, in [`Arrowhead::new`], for a fixed capacity of blocks.
//!
//! **Reference.** Triggs, McLauchlan, Hartley, Fitzgibbon, "Bundle adjustment: a modern
//! synthesis" (1999), section 6.1 (eq. 6.2, the reduced camera system); Hartley and
//! Zisserman, *Multiple View Geometry*, 2nd ed., appendix A6.3 (sparse Levenberg-Marquardt).
//!
//! **Failure modes.** A damped block or Schur complement that is not positive definite,
//! or a non-finite entry, is a [`SchurError`]; nothing is solved silently.
//!
//! ```
//! use nalgebra::{Matrix1, Matrix2, Vector1, Vector2};
//! use vsloss_estimators::lsq::schur::Arrowhead;
//!
//! // Two 2-parameter blocks coupled through one shared parameter.
//! let mut sys = Arrowhead::<2, 1>::new(2);
//! sys.set_len(2).unwrap();
//! for i in 0..2 {
//!     sys.set_block(i, Matrix2::new(4.0, 1.0, 1.0, 3.0), Vector2::new(1.0, 0.5).into(), Vector2::new(1.0, -2.0));
//! }
//! sys.set_shared(Matrix1::new(5.0), Vector1::new(0.5));
//! sys.reduce(0.0).unwrap();
//! sys.solve(true).unwrap();
//! // The step solves H dx = -g: check the shared row, sum_i C_i^T dx_i + D dx_s = -g_s.
//! let row: f64 = (0..2).map(|i| Vector2::new(1.0, 0.5).dot(sys.step(i))).sum::<f64>()
//!     + 5.0 * sys.step_shared()[0];
//! assert!((row + 0.5).abs() < 1e-12);
//! ```

use nalgebra::{Cholesky, Const, SMatrix, SVector};
use thiserror::Error;

/// Marquardt damping adds `lambda (H_kk + DAMPING_FLOOR)` to each diagonal entry, so a
/// zero diagonal entry is still damped.
pub const DAMPING_FLOOR: f64 = 1e-12;

/// Why an arrowhead system could not be solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SchurError {
    /// More blocks were asked for than the system was built for.
    #[error("arrowhead system: {requested} blocks requested, capacity {capacity}")]
    Capacity {
        /// Blocks asked for.
        requested: usize,
        /// Blocks allocated in `new`.
        capacity: usize,
    },
    /// A damped point block is not positive definite.
    #[error("arrowhead system: block {block} is not positive definite")]
    BlockNotPositiveDefinite {
        /// The block's index.
        block: usize,
    },
    /// The damped Schur complement on the shared parameters is not positive definite.
    #[error("arrowhead system: the Schur complement is not positive definite")]
    SchurNotPositiveDefinite,
    /// A non-finite value appeared in the reduction or the step.
    #[error("arrowhead system: non-finite value in the {stage}")]
    NonFinite {
        /// `"reduction"` or `"step"`.
        stage: &'static str,
    },
    /// [`Arrowhead::solve`] or a variance was asked for before [`Arrowhead::reduce`].
    #[error("arrowhead system: not reduced")]
    NotReduced,
}

/// Normal equations with `P` parameters per block and `Q` shared parameters (see the module
/// documentation). Storage for `capacity` blocks is allocated once.
#[derive(Debug, Clone)]
pub struct Arrowhead<const P: usize, const Q: usize> {
    n: usize,
    blocks: Vec<SMatrix<f64, P, P>>,
    coupling: Vec<SMatrix<f64, P, Q>>,
    grad: Vec<SVector<f64, P>>,
    shared: SMatrix<f64, Q, Q>,
    grad_shared: SVector<f64, Q>,
    /// Per block, `A_i^-1 C_i` and `A_i^-1 g_i` (damped).
    solved_coupling: Vec<SMatrix<f64, P, Q>>,
    solved_grad: Vec<SVector<f64, P>>,
    /// The damped Schur complement and reduced gradient.
    reduced: SMatrix<f64, Q, Q>,
    reduced_rhs: SVector<f64, Q>,
    /// Cholesky factor of `reduced`, after a solve with the shared parameters free.
    reduced_factor: Option<Cholesky<f64, Const<Q>>>,
    reduced_ok: bool,
    step: Vec<SVector<f64, P>>,
    step_shared: SVector<f64, Q>,
}

fn damped<const N: usize>(m: &SMatrix<f64, N, N>, lambda: f64) -> SMatrix<f64, N, N> {
    let mut d = *m;
    for k in 0..N {
        d[(k, k)] += lambda * (m[(k, k)] + DAMPING_FLOOR);
    }
    d
}

impl<const P: usize, const Q: usize> Arrowhead<P, Q> {
    /// A system for at most `capacity` blocks, all zero, with no block in use.
    pub fn new(capacity: usize) -> Self {
        Arrowhead {
            n: 0,
            blocks: vec![SMatrix::zeros(); capacity],
            coupling: vec![SMatrix::zeros(); capacity],
            grad: vec![SVector::zeros(); capacity],
            shared: SMatrix::zeros(),
            grad_shared: SVector::zeros(),
            solved_coupling: vec![SMatrix::zeros(); capacity],
            solved_grad: vec![SVector::zeros(); capacity],
            reduced: SMatrix::zeros(),
            reduced_rhs: SVector::zeros(),
            reduced_factor: None,
            reduced_ok: false,
            step: vec![SVector::zeros(); capacity],
            step_shared: SVector::zeros(),
        }
    }

    /// The number of blocks storage was allocated for.
    pub fn capacity(&self) -> usize {
        self.blocks.len()
    }

    /// The number of blocks in use.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether no block is in use.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Uses the first `n` blocks; invalidates any earlier reduction.
    pub fn set_len(&mut self, n: usize) -> Result<(), SchurError> {
        if n > self.capacity() {
            return Err(SchurError::Capacity { requested: n, capacity: self.capacity() });
        }
        self.n = n;
        self.reduced_ok = false;
        Ok(())
    }

    /// Writes block `i` (`i < len()`): `A_i`, `C_i` and `g_i`.
    ///
    /// # Panics
    /// If `i >= capacity()` (a programming error, not a data-dependent one).
    pub fn set_block(&mut self, i: usize, a: SMatrix<f64, P, P>, c: SMatrix<f64, P, Q>, g: SVector<f64, P>) {
        self.blocks[i] = a;
        self.coupling[i] = c;
        self.grad[i] = g;
        self.reduced_ok = false;
    }

    /// Writes the shared block `D` and gradient `g_s`.
    pub fn set_shared(&mut self, d: SMatrix<f64, Q, Q>, g: SVector<f64, Q>) {
        self.shared = d;
        self.grad_shared = g;
        self.reduced_ok = false;
    }

    /// Adds `d` to `D` and `g` to `g_s` (a prior on the shared parameters).
    pub fn add_shared(&mut self, d: SMatrix<f64, Q, Q>, g: SVector<f64, Q>) {
        self.shared += d;
        self.grad_shared += g;
        self.reduced_ok = false;
    }

    /// Eliminates the blocks with damping `lambda`, forming the Schur complement and the
    /// reduced gradient.
    pub fn reduce(&mut self, lambda: f64) -> Result<(), SchurError> {
        self.reduced_ok = false;
        self.reduced_factor = None;
        let mut reduced = damped(&self.shared, lambda);
        let mut rhs = self.grad_shared;
        for i in 0..self.n {
            let chol = Cholesky::new(damped(&self.blocks[i], lambda))
                .ok_or(SchurError::BlockNotPositiveDefinite { block: i })?;
            let c = &self.coupling[i];
            let sc = chol.solve(c);
            let sg = chol.solve(&self.grad[i]);
            reduced -= c.transpose() * sc;
            rhs -= c.transpose() * sg;
            self.solved_coupling[i] = sc;
            self.solved_grad[i] = sg;
        }
        if !(reduced.iter().all(|v| v.is_finite()) && rhs.iter().all(|v| v.is_finite())) {
            return Err(SchurError::NonFinite { stage: "reduction" });
        }
        self.reduced = reduced;
        self.reduced_rhs = rhs;
        self.reduced_ok = true;
        Ok(())
    }

    /// The (damped) Schur complement of the last [`Arrowhead::reduce`]: with `lambda = 0`,
    /// the curvature of the cost in the shared parameters once every block has re-adjusted.
    pub fn schur_complement(&self) -> Option<&SMatrix<f64, Q, Q>> {
        self.reduced_ok.then_some(&self.reduced)
    }

    /// After [`Arrowhead::reduce`]: the step, with the shared parameters free or held.
    pub fn solve(&mut self, shared_free: bool) -> Result<(), SchurError> {
        if !self.reduced_ok {
            return Err(SchurError::NotReduced);
        }
        if shared_free {
            let chol = Cholesky::new(self.reduced).ok_or(SchurError::SchurNotPositiveDefinite)?;
            self.step_shared = -chol.solve(&self.reduced_rhs);
            self.reduced_factor = Some(chol);
        } else {
            self.step_shared = SVector::zeros();
            self.reduced_factor = None;
        }
        for i in 0..self.n {
            self.step[i] = -(self.solved_grad[i] + self.solved_coupling[i] * self.step_shared);
        }
        let finite = self.step_shared.iter().all(|v| v.is_finite())
            && self.step[..self.n].iter().all(|s| s.iter().all(|v| v.is_finite()));
        if finite {
            Ok(())
        } else {
            Err(SchurError::NonFinite { stage: "step" })
        }
    }

    /// Block `i`'s step after [`Arrowhead::solve`].
    pub fn step(&self, i: usize) -> &SVector<f64, P> {
        &self.step[i]
    }

    /// The shared step after [`Arrowhead::solve`] (zero when held).
    pub fn step_shared(&self) -> &SVector<f64, Q> {
        &self.step_shared
    }

    /// After [`Arrowhead::reduce`] and [`Arrowhead::solve`] (both undamped): the diagonal
    /// entry of `H^-1` for component `k` of block `i`: `[A_i^-1]_kk`, plus `w^T S^-1 w`
    /// with `w = (A_i^-1 C_i)[k, :]` when the shared parameters are free.
    pub fn marginal_variance(&self, i: usize, k: usize) -> Result<f64, SchurError> {
        if !self.reduced_ok {
            return Err(SchurError::NotReduced);
        }
        let chol = Cholesky::new(self.blocks[i]).ok_or(SchurError::BlockNotPositiveDefinite { block: i })?;
        let mut unit = SVector::<f64, P>::zeros();
        unit[k] = 1.0;
        let mut v = chol.solve(&unit)[k];
        if let Some(s) = &self.reduced_factor {
            let w: SVector<f64, Q> = self.solved_coupling[i].row(k).transpose();
            v += w.dot(&s.solve(&w));
        }
        if v.is_finite() {
            Ok(v)
        } else {
            Err(SchurError::NonFinite { stage: "step" })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::DenseSolveCore;
    use faer::prelude::Solve;
    use faer::{Mat, Side};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random arrowhead `H = J^T J + I` and gradient, dense (faer) and in the system.
    fn random_system<const P: usize, const Q: usize>(
        rng: &mut ChaCha8Rng,
        n: usize,
    ) -> (Arrowhead<P, Q>, Mat<f64>, Mat<f64>) {
        let dim = n * P + Q;
        let mut h = Mat::<f64>::zeros(dim, dim);
        let mut g = Mat::<f64>::zeros(dim, 1);
        for i in 0..n {
            // Each row of J touches one block and the shared parameters.
            for _ in 0..(P + Q + 3) {
                let row: Vec<f64> = (0..P + Q).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
                let r = rng.random::<f64>() * 2.0 - 1.0;
                let idx: Vec<usize> = (0..P).map(|k| i * P + k).chain((0..Q).map(|l| n * P + l)).collect();
                for (a, &ia) in idx.iter().enumerate() {
                    g[(ia, 0)] += row[a] * r;
                    for (b, &ib) in idx.iter().enumerate() {
                        h[(ia, ib)] += row[a] * row[b];
                    }
                }
            }
        }
        for k in 0..dim {
            h[(k, k)] += 1.0;
        }
        let mut sys = Arrowhead::<P, Q>::new(n + 2);
        sys.set_len(n).unwrap();
        for i in 0..n {
            let a = SMatrix::<f64, P, P>::from_fn(|k, l| h[(i * P + k, i * P + l)]);
            let c = SMatrix::<f64, P, Q>::from_fn(|k, l| h[(i * P + k, n * P + l)]);
            let gi = SVector::<f64, P>::from_fn(|k, _| g[(i * P + k, 0)]);
            sys.set_block(i, a, c, gi);
        }
        let d = SMatrix::<f64, Q, Q>::from_fn(|k, l| h[(n * P + k, n * P + l)]);
        let gs = SVector::<f64, Q>::from_fn(|k, _| g[(n * P + k, 0)]);
        sys.set_shared(d, gs);
        (sys, h, g)
    }

    fn check_against_dense<const P: usize, const Q: usize>(seed: u64, n: usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut sys, h, g) = random_system::<P, Q>(&mut rng, n);
        let dim = n * P + Q;
        let neg_g = Mat::<f64>::from_fn(dim, 1, |k, _| -g[(k, 0)]);
        for lambda in [0.0, 0.3] {
            let mut hd = h.clone();
            for k in 0..dim {
                hd[(k, k)] += lambda * (h[(k, k)] + DAMPING_FLOOR);
            }
            let dense = hd.llt(Side::Lower).unwrap().solve(&neg_g);
            let lu = hd.partial_piv_lu().solve(&neg_g);
            sys.reduce(lambda).unwrap();
            sys.solve(true).unwrap();
            let mut worst = 0.0f64;
            for i in 0..n {
                for k in 0..P {
                    worst = worst.max((sys.step(i)[k] - dense[(i * P + k, 0)]).abs());
                    worst = worst.max((sys.step(i)[k] - lu[(i * P + k, 0)]).abs());
                }
            }
            for l in 0..Q {
                worst = worst.max((sys.step_shared()[l] - dense[(n * P + l, 0)]).abs());
            }
            assert!(worst < 1e-12, "P={P} Q={Q} lambda={lambda}: {worst:e}");
            if lambda == 0.0 {
                let inv = hd.llt(Side::Lower).unwrap().inverse();
                for i in 0..n {
                    for k in 0..P {
                        let v = sys.marginal_variance(i, k).unwrap();
                        assert!((v - inv[(i * P + k, i * P + k)]).abs() < 1e-12, "variance ({i}, {k})");
                    }
                }
            }
        }
        // Held shared parameters: each block alone.
        sys.reduce(0.0).unwrap();
        sys.solve(false).unwrap();
        assert_eq!(*sys.step_shared(), SVector::<f64, Q>::zeros());
        for i in 0..n {
            let a = h.as_ref().submatrix(i * P, i * P, P, P).to_owned();
            let gi = Mat::<f64>::from_fn(P, 1, |k, _| -g[(i * P + k, 0)]);
            let x = a.llt(Side::Lower).unwrap().solve(&gi);
            for k in 0..P {
                assert!((sys.step(i)[k] - x[(k, 0)]).abs() < 1e-12);
            }
            let inv = a.llt(Side::Lower).unwrap().inverse();
            assert!((sys.marginal_variance(i, 0).unwrap() - inv[(0, 0)]).abs() < 1e-12);
        }
    }

    #[test]
    fn schur_solve_matches_the_dense_solve() {
        check_against_dense::<3, 1>(11, 7);
        check_against_dense::<3, 2>(12, 5);
        check_against_dense::<2, 3>(13, 4);
        check_against_dense::<1, 1>(14, 9);
    }

    #[test]
    fn failures_are_reported() {
        let mut sys = Arrowhead::<2, 1>::new(2);
        assert_eq!(sys.set_len(3), Err(SchurError::Capacity { requested: 3, capacity: 2 }));
        sys.set_len(2).unwrap();
        assert_eq!(sys.solve(true), Err(SchurError::NotReduced));
        // Block 1 indefinite.
        sys.set_block(0, SMatrix::identity(), SMatrix::zeros(), SVector::zeros());
        sys.set_block(1, SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 1.0), SMatrix::zeros(), SVector::zeros());
        sys.set_shared(SMatrix::identity(), SVector::zeros());
        assert_eq!(sys.reduce(0.0), Err(SchurError::BlockNotPositiveDefinite { block: 1 }));
        // Positive blocks, but the coupling makes H indefinite: S = 1 - 2 * 1 < 0.
        sys.set_block(1, SMatrix::identity(), SMatrix::<f64, 2, 1>::new(1.0, 0.0), SVector::zeros());
        sys.set_block(0, SMatrix::identity(), SMatrix::<f64, 2, 1>::new(1.0, 0.0), SVector::zeros());
        sys.reduce(0.0).unwrap();
        assert!((sys.schur_complement().unwrap()[0] + 1.0).abs() < 1e-15);
        assert_eq!(sys.solve(true), Err(SchurError::SchurNotPositiveDefinite));
        // Held, the blocks alone are fine.
        sys.solve(false).unwrap();
        sys.set_shared(SMatrix::identity(), SVector::from_element(f64::NAN));
        assert_eq!(sys.reduce(0.0), Err(SchurError::NonFinite { stage: "reduction" }));
    }
}
