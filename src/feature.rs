//! The image point feature (ViSP's `vpFeaturePoint`): its interaction matrix and the
//! dynamics of its inverse depth.
//!
//! A point at camera-frame `(X_c, Y_c, Z)` gives the normalised feature
//! `s = (x, y) = (X_c / Z, Y_c / Z)` (pixels centred on the principal point divided by the
//! focal length) and the inverse depth `rho = 1 / Z`. Under the camera screw
//! `(V, Omega)` in `F_C` (m/s, rad/s):
//!
//! - `s' = L(s, Z) (V, Omega)` with
//!   `L = [[-rho, 0, x rho, x y, -(1 + x^2), y], [0, -rho, y rho, 1 + y^2, -x y, -x]]`
//!   (eq. 3's interaction matrix), split as `L = [rho Lv(s) | Lw(s)]`;
//! - `rho' = rho^2 V_z + rho (y Omega_x - x Omega_y)`.
//!
//! The controller, the filters and the observers all evaluate these here, so there is one
//! copy of the algebra.

use nalgebra::{Vector2, Vector6};

/// A normalised image point `s = (x, y)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointFeature {
    /// `x = X_c / Z`.
    pub x: f64,
    /// `y = Y_c / Z`.
    pub y: f64,
}

impl PointFeature {
    /// The feature `(x, y)`.
    #[inline]
    pub fn new(x: f64, y: f64) -> Self {
        PointFeature { x, y }
    }

    /// The two rows of `L(s, Z)` at depth `z`, m.
    #[inline]
    pub fn interaction(&self, z: f64) -> [[f64; 6]; 2] {
        self.interaction_inverse(1.0 / z)
    }

    /// The two rows of `L(s, Z)` at inverse depth `rho = 1 / Z`, 1/m.
    #[inline]
    pub fn interaction_inverse(&self, rho: f64) -> [[f64; 6]; 2] {
        let (x, y) = (self.x, self.y);
        [[-rho, 0.0, x * rho, x * y, -(1.0 + x * x), y], [0.0, -rho, y * rho, 1.0 + y * y, -x * y, -x]]
    }

    /// `Lv(s) V`: the feature velocity per unit inverse depth caused by the translation
    /// `V = screw[0..3]`, so that `s' = rho Lv V + Lw Omega`.
    #[inline]
    pub fn translational_flow(&self, screw: &Vector6<f64>) -> Vector2<f64> {
        Vector2::new(-screw[0] + self.x * screw[2], -screw[1] + self.y * screw[2])
    }

    /// `Lw(s) Omega`: the feature velocity caused by the rotation `Omega = screw[3..6]`.
    #[inline]
    pub fn rotational_flow(&self, screw: &Vector6<f64>) -> Vector2<f64> {
        let (x, y) = (self.x, self.y);
        let (wx, wy, wz) = (screw[3], screw[4], screw[5]);
        Vector2::new(x * y * wx - (1.0 + x * x) * wy + y * wz, (1.0 + y * y) * wx - x * y * wy - x * wz)
    }

    /// `rho' = rho^2 V_z + rho (y Omega_x - x Omega_y)`, 1/(m s).
    #[inline]
    pub fn inverse_depth_rate(&self, rho: f64, screw: &Vector6<f64>) -> f64 {
        rho * rho * screw[2] + rho * (self.y * screw[3] - self.x * screw[4])
    }

    /// The row `d rho' / d (V, Omega)`: `[0, 0, rho^2, y rho, -x rho, 0]`.
    #[inline]
    pub fn inverse_depth_row(&self, rho: f64) -> [f64; 6] {
        [0.0, 0.0, rho * rho, self.y * rho, -self.x * rho, 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{CameraToWorld, EulerState};
    use nalgebra::Vector3;

    /// `L`, the flows and `rho'` against finite differences of a point seen by a camera
    /// moving with a constant screw.
    #[test]
    fn dynamics_match_finite_differences() {
        let start = CameraToWorld::from_state(&EulerState::from_array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2]));
        let world = Vector3::new(0.3, -0.2, 2.5);
        let screw = Vector6::new(0.05, -0.02, 0.1, 0.03, -0.04, 0.02);
        let feature = |pose: &CameraToWorld| {
            let p = pose.world_to_camera(&world);
            (PointFeature::new(p.x / p.z, p.y / p.z), 1.0 / p.z)
        };
        let h = 1e-6;
        let (s0, rho0) = feature(&start);
        let (s1, rho1) = feature(&start.advance(&screw, h));
        let ds = Vector2::new((s1.x - s0.x) / h, (s1.y - s0.y) / h);
        let rows = s0.interaction_inverse(rho0);
        let from_l = Vector2::new(
            (0..6).map(|c| rows[0][c] * screw[c]).sum::<f64>(),
            (0..6).map(|c| rows[1][c] * screw[c]).sum::<f64>(),
        );
        let split = s0.translational_flow(&screw) * rho0 + s0.rotational_flow(&screw);
        assert!((from_l - ds).norm() < 1e-5, "{from_l} vs {ds}");
        assert!((split - from_l).norm() < 1e-15);
        let drho = (rho1 - rho0) / h;
        assert!((s0.inverse_depth_rate(rho0, &screw) - drho).abs() < 1e-5);
        let row = s0.inverse_depth_row(rho0);
        let from_row: f64 = (0..6).map(|c| row[c] * screw[c]).sum();
        assert!((from_row - s0.inverse_depth_rate(rho0, &screw)).abs() < 1e-15);
        assert_eq!(s0.interaction(1.0 / rho0), s0.interaction_inverse(1.0 / (1.0 / rho0)));
    }
}
