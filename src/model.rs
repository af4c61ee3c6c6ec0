//! # The model: conventions, the paper's equations as implemented, and reference values
//!
//! This is vsloss's account of the model of A. Durand Petiteville, S. Durola, V. Cadenat
//! and M. Courdesses, *Management of visual signal loss during image based visual
//! servoing* (the "seed paper"). Every module doc, estimator doc and test that needs a
//! convention, a correction of the paper or a reference value cites a section of this
//! page ("finding 1" to "finding 4" below). The page holds no code.
//!
//! ## Frames and state
//!
//! - `F_O` is the world frame, `F_C` the camera frame (optical axis `z_C`), `I` the image
//!   plane at distance `f` (px) along `z_C`.
//! - The camera state is `chi = [x_C, y_C, z_C, psi, theta, phi]`: the position of `C` in
//!   `F_O`, m, and ZXZ Euler angles, rad: `psi` about `z_O`, `theta` about the new `x`,
//!   `phi` about the new `z`. The rotation is `R = Rz(psi) Rx(theta) Rz(phi)`; the paper's
//!   eq. 5 is exactly this product.
//! - `H_O/C = [[R, t], [0, 1]]` (eq. 5) maps camera coordinates to world coordinates: a
//!   world point `p_O` is `p_C = R^T (p_O - t)` in the camera
//!   ([`crate::pose::CameraToWorld`]).
//! - `H_C(t1)/C(t2) = H_O/C(t1)^-1 H_O/C(t2)` (eq. 6) maps `F_C(t2)` coordinates to
//!   `F_C(t1)` ([`crate::pose::RelativePose`]).
//! - The kinematic screw `(V, Omega)` (eq. 1) is expressed in `F_C`: `V` in m/s, `Omega` in
//!   rad/s.
//!
//! ## The plant
//!
//! Zero-order hold: the screw computed at sample `k` is applied for one sampling period
//! `T_e`, and the pose is advanced exactly on SE(3):
//! `H(k+1) = H(k) exp((V, Omega) T_e)`. The paper's eq. 2 (Euler rates) is singular at
//! `sin(theta) = 0`; the plant therefore never integrates eq. 2.
//! [`crate::pose::euler_rates`] implements it and reports the singularity as an error.
//!
//! ## Camera and features
//!
//! Pinhole projection with pixels centred on the principal point (eq. 4):
//! `X = f x / z`, `Y = f y / z`, where `(x, y, z)` are camera-frame coordinates.
//! "Depth" is the camera-frame `z` of the point (the paper's footnote 2). The visual
//! features of the control law are the normalised coordinates `x = X / f`, `y = Y / f`.
//!
//! ## The control law
//!
//! IBVS (eq. 3): `v = -lambda L^+ (s - s*)`, with `s` stacked normalised coordinates and
//! the point interaction matrix, for a depth `Z`,
//!
//! ```text
//! L = [ -1/Z    0   x/Z    x y   -(1 + x^2)    y ]
//!     [   0   -1/Z  y/Z  1 + y^2    -x y      -x ]
//! ```
//!
//! The depth in `L` is a choice (ViSP's names): the current true depth, the estimate held
//! by Algorithm 1, the desired depth `Z*`, or the mean `(L(s, Z) + L(s*, Z*)) / 2`
//! ([`crate::ibvs::DepthInL`]).
//!
//! ## Finding 1: eq. 7 corrected
//!
//! Eq. 7 as printed has `H_I/C(t1)` where its inverse is needed. The prediction of a point's
//! image and depth at `t2` from those at `t1` is
//!
//! ```text
//! P(t2) = H_I/C(t2) H_C(t1)/C(t2)^-1 H_I/C(t1)^-1 P(t1),   P = (X, Y, z, 1)^T.
//! ```
//!
//! Eqs. 8-10 are correct as printed ([`crate::predictor`]); noise-free, chaining them over
//! 30 samples reproduces the true features to 1e-9 px (test
//! `chained_prediction_over_30_samples_matches_projection`).
//!
//! ## Finding 2: `H^ij` and `T`
//!
//! In eqs. 8-10, `H^ij` is element `(i, j)` of `H_C(t1)/C(t2)`; in eqs. 11-24 of
//! `H_C(tj)/C(t)`. `T = (T_1, T_2, T_3)` is `-R^T t` of that matrix (the definitions after
//! eq. 10), that is the translation of its inverse.
//!
//! ## Finding 3: eq. 24 is linear least squares in `u = 1/z`
//!
//! With `alpha_1`, `alpha_2`, `alpha_3` of eqs. 14-16 for past image `j`, define
//!
//! ```text
//! a_X = alpha_2 / alpha_1,   b_X = f T_1 - alpha_2 T_3 / alpha_1,
//! a_Y = alpha_3 / alpha_1,   b_Y = f T_2 - alpha_3 T_3 / alpha_1.
//! ```
//!
//! The predictors (17)-(18) then read `X^(t|t_j) = a_X + b_X u`, `Y^(t|t_j) = a_Y + b_Y u`,
//! affine in `u = 1 / z(t)`, and criterion (19) is a linear least-squares problem in `u`.
//! Its exact minimiser is
//!
//! ```text
//! z = sum_j (b_X^2 + b_Y^2) / sum_j (b_X (X~ - a_X) + b_Y (Y~ - a_Y)).
//! ```
//!
//! Eq. 24 as printed simplifies to the same expression with every `j`-term weighted by
//! `alpha_1,j` (the authors multiplied each term of eq. 23 by `alpha_1,j z^3`). The two agree
//! when all `alpha_1,j` are equal, and both are exact on noise-free data. Under noise they
//! differ; the workbench keeps both, as `paper-eq24` (eq. 24 as printed) and `exact-ls`
//! (the exact minimiser).
//!
//! ## Finding 4: degenerate motion
//!
//! `b_X` and `b_Y` scale with the translation between `t_j` and `t`. Under IBVS the screw
//! decays exponentially, so late in the task `sum (b_X^2 + b_Y^2)` tends to zero and the
//! estimate divides noise by almost nothing: estimates spike, change sign or become
//! non-finite. The paper observes this for small `n_pc`; with 2 px noise it also happens
//! for `n_pc = 50` near the end of a 20 s task. Every estimator must say what it does then;
//! the windowed closed forms share one rule (`vsloss_estimators::affine`) and report
//! [`crate::estimator::NoEstimate::DegenerateMotion`].
//!
//! ## The canonical scenario (the paper's section IV)
//!
//! The paper gives the start and goal states; it does not give the landmark, the focal
//! length, the sampling period or the gain. These are the workbench's choices
//! ([`crate::scenario::Scenario::default`]):
//!
//! | quantity | value |
//! | --- | --- |
//! | start state | `[0, 1, 1, pi/4, pi/2, pi/4]` |
//! | goal state | `[2, 0, 0, pi/2, pi/2, pi/2]` |
//! | landmark (world, m) | `(4, -0.25, -0.25)`, `(4, 0.25, -0.25)`, `(4, 0.25, 0.25)`, `(4, -0.25, 0.25)` |
//! | focal length | 800 px; image plane unbounded unless a scenario sets a size |
//! | sampling period `T_e` | 0.05 s; duration 20 s (samples `k = 0..=400`) |
//! | gain `lambda` | 0.5 |
//!
//! ## Reference values
//!
//! The values below were computed by an implementation of these conventions written
//! independently of vsloss, in double precision, for the canonical scenario, noise-free,
//! with the true depth in `L`. `tests/core_reference.rs` asserts each of them (to 1e-6 in
//! the units shown), and `tests/estimators_exact.rs` the estimator bounds.
//!
//! - `s*` (px): `(-100, 100), (-100, -100), (100, -100), (100, 100)`.
//! - `k = 0`: `X = [105.835223, 176.521607, 260.732133, 182.025699]`,
//!   `Y = [-486.787604, -597.574238, -513.363712, -410.597127]`,
//!   `z = [3.712310601, 3.358757211, 3.358757211, 3.712310601]` m,
//!   `v = [0.856512396, -0.955325343, 1.229024181, 0.279934832, -0.308708811, 0.376472794]`.
//! - `k = 100` (t = 5 s): camera at `[1.912678207, 0.022204497, 0.098345889]` m,
//!   `z = [2.117662201, 2.087672122, 2.056218952, 2.086209031]` m.
//! - `k = 400`: camera at `[1.999957894, 7.402e-06, 4.0124e-05]` m; the largest feature
//!   error is 0.025 px.
//! - Eq. 24 and the exact minimiser recover every depth at every `k >= n_pc` to 1e-9 m
//!   (`n_pc = 1`), 1e-10 m (`n_pc = 10`) and 2e-11 m (`n_pc = 50`); the worst cases are the
//!   last samples, where the camera barely moves. For `n_pc = 1` the last 2 s reach
//!   1.8e-9 m: features are rounded to about 1e-13 px against about 6e-4 px of one-sample
//!   parallax, so the f64 floor is reached there.
