//! The feature and depth predictor of section III.A (eqs. 7-10), with eq. 7 corrected
//! (`vsloss_core::model`, finding 1): `P(t2) = H_I/C(t2) H_C(t1)/C(t2)^-1 H_I/C(t1)^-1 P(t1)`.
//!
//! `H^ij` is element `(i, j)` of `H_C(t1)/C(t2)`, and `T = -R^T t` of that matrix
//! (finding 2). Pixels are centred on the principal point; depths are camera-frame `z`,
//! metres.

use crate::camera::{Pixel, MIN_DEPTH};
use crate::pose::RelativePose;

/// A feature with its depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureDepth {
    /// Image point, px.
    pub pixel: Pixel,
    /// Camera-frame `z`, m.
    pub depth: f64,
}

/// Predicts the feature and depth at `t2` from those at `t1` (eqs. 8-10).
///
/// `rel` is `H_C(t1)/C(t2)`, `focal` the focal length the robot believes. Returns `None`
/// when the predicted point is behind the camera or the arithmetic is not finite: the
/// prediction is then missing data, never a NaN.
#[inline]
pub fn predict_feature(rel: &RelativePose, focal: f64, previous: &FeatureDepth) -> Option<FeatureDepth> {
    let h = &rel.rotation;
    let t = rel.inverse_translation();
    let (x1, y1, z1) = (previous.pixel.x, previous.pixel.y, previous.depth);
    if z1.is_nan() || z1 <= MIN_DEPTH {
        return None;
    }
    // Eq. 10.
    let z2 = z1 * (h[(0, 2)] * x1 / focal + h[(1, 2)] * y1 / focal + h[(2, 2)]) + t.z;
    if z2.is_nan() || z2 <= MIN_DEPTH {
        return None;
    }
    let ratio = z1 / z2;
    // Eqs. 8 and 9.
    let x2 = ratio * (h[(0, 0)] * x1 + h[(1, 0)] * y1 + h[(2, 0)] * focal + focal * t.x / z1);
    let y2 = ratio * (h[(0, 1)] * x1 + h[(1, 1)] * y1 + h[(2, 1)] * focal + focal * t.y / z1);
    if !(x2.is_finite() && y2.is_finite()) {
        return None;
    }
    Some(FeatureDepth { pixel: Pixel::new(x2, y2), depth: z2 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{CameraToWorld, EulerState};
    use nalgebra::{Vector3, Vector6};

    #[test]
    fn one_step_prediction_matches_projection() {
        let f = 800.0;
        let p_world = Vector3::new(4.0, 0.2, -0.1);
        let a = CameraToWorld::from_state(&EulerState::from_array([0.0, 1.0, 1.0, 0.8, 1.5, 0.7]));
        let b = a.advance(&Vector6::new(0.3, -0.2, 0.4, 0.05, -0.1, 0.2), 0.5);
        let pa = a.world_to_camera(&p_world);
        let pb = b.world_to_camera(&p_world);
        let prev = FeatureDepth { pixel: Pixel::new(f * pa.x / pa.z, f * pa.y / pa.z), depth: pa.z };
        let next = predict_feature(&a.relative_to(&b), f, &prev).unwrap();
        assert!((next.pixel.x - f * pb.x / pb.z).abs() < 1e-10);
        assert!((next.pixel.y - f * pb.y / pb.z).abs() < 1e-10);
        assert!((next.depth - pb.z).abs() < 1e-12);
    }

    #[test]
    fn point_moving_behind_the_camera_is_missing() {
        let a = CameraToWorld::identity();
        let b = a.advance(&Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0), 1.0);
        let prev = FeatureDepth { pixel: Pixel::new(0.0, 0.0), depth: 2.0 };
        assert_eq!(predict_feature(&a.relative_to(&b), 800.0, &prev), None);
    }
}
