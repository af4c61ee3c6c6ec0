//! The calibrated pinhole camera (section II.A, eq. 4).
//!
//! Image coordinates are in pixels. The workbench works in coordinates centred on the
//! principal point: `X = f x / z`, `Y = f y / z` (`vsloss_core::model`), which is what the paper's
//! equations use. The sensor rectangle, when a size is set, spans `[0, width) x
//! [0, height)` in raw pixel coordinates `u = X + c_x`, `v = Y + c_y`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// An image point in pixels, relative to the principal point.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pixel {
    /// Horizontal coordinate `X`, px.
    pub x: f64,
    /// Vertical coordinate `Y`, px.
    pub y: f64,
}

impl Pixel {
    /// A pixel from its two coordinates.
    pub fn new(x: f64, y: f64) -> Self {
        Pixel { x, y }
    }

    /// Euclidean distance to another pixel, px.
    pub fn distance(&self, other: &Pixel) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// Why a point has no image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unprojectable {
    /// `z <= min_depth`: the point is behind (or on) the image plane.
    BehindCamera,
    /// The point projects outside the sensor rectangle.
    OutsideImage,
}

/// Pinhole camera parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Focal length `f`, px.
    pub focal: f64,
    /// Principal point `(c_x, c_y)` in raw pixel coordinates.
    pub principal_point: [f64; 2],
    /// Sensor size `(width, height)` in pixels; `None` is an unbounded image plane.
    pub image_size: Option<[f64; 2]>,
}

/// Points closer than this to the optical centre along `z` are treated as behind it.
pub const MIN_DEPTH: f64 = 1e-6;

impl Default for Camera {
    fn default() -> Self {
        Camera { focal: 800.0, principal_point: [0.0, 0.0], image_size: None }
    }
}

impl Camera {
    /// Checks the parameters; `key` is the configuration path used in errors.
    pub fn validate(&self, key: &str) -> Result<(), CoreError> {
        if !(self.focal.is_finite() && self.focal > 0.0) {
            return Err(CoreError::invalid(
                format!("{key}.focal"),
                format!("must be a finite number > 0 px, got {}", self.focal),
            ));
        }
        if !self.principal_point.iter().all(|c| c.is_finite()) {
            return Err(CoreError::invalid(format!("{key}.principal_point"), "must be finite"));
        }
        if let Some([w, h]) = self.image_size {
            if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
                return Err(CoreError::invalid(
                    format!("{key}.image_size"),
                    format!("width and height must be finite and > 0 px, got [{w}, {h}]"),
                ));
            }
        }
        Ok(())
    }

    /// Projects a camera-frame point (eq. 4) with focal length `focal`, checking depth
    /// and the sensor rectangle.
    pub fn project_with(&self, focal: f64, p: &Vector3<f64>) -> Result<Pixel, Unprojectable> {
        if p.z.is_nan() || p.z <= MIN_DEPTH {
            return Err(Unprojectable::BehindCamera);
        }
        let px = Pixel::new(focal * p.x / p.z, focal * p.y / p.z);
        if !self.contains(&px) {
            return Err(Unprojectable::OutsideImage);
        }
        Ok(px)
    }

    /// Projects with the true focal length.
    pub fn project(&self, p: &Vector3<f64>) -> Result<Pixel, Unprojectable> {
        self.project_with(self.focal, p)
    }

    /// Whether a centred pixel falls on the sensor.
    pub fn contains(&self, px: &Pixel) -> bool {
        match self.image_size {
            None => px.x.is_finite() && px.y.is_finite(),
            Some([w, h]) => {
                let u = px.x + self.principal_point[0];
                let v = px.y + self.principal_point[1];
                (0.0..w).contains(&u) && (0.0..h).contains(&v)
            }
        }
    }

    /// The sensor rectangle in centred coordinates `[x_min, x_max, y_min, y_max]`, or
    /// `fallback_half_width` around the principal point for an unbounded image.
    pub fn bounds(&self, fallback_half_width: f64) -> [f64; 4] {
        match self.image_size {
            None => [-fallback_half_width, fallback_half_width, -fallback_half_width, fallback_half_width],
            Some([w, h]) => {
                let [cx, cy] = self.principal_point;
                [-cx, w - cx, -cy, h - cy]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_visibility() {
        let cam = Camera { focal: 800.0, principal_point: [320.0, 240.0], image_size: Some([640.0, 480.0]) };
        let px = cam.project(&Vector3::new(0.1, -0.05, 2.0)).unwrap();
        assert_eq!(px, Pixel::new(40.0, -20.0));
        assert_eq!(cam.project(&Vector3::new(0.0, 0.0, -1.0)), Err(Unprojectable::BehindCamera));
        assert_eq!(cam.project(&Vector3::new(2.0, 0.0, 2.0)), Err(Unprojectable::OutsideImage));
        assert_eq!(cam.bounds(0.0), [-320.0, 320.0, -240.0, 240.0]);
    }

    #[test]
    fn validation_names_the_key() {
        let cam = Camera { focal: -1.0, ..Camera::default() };
        let err = cam.validate("scenario.camera").unwrap_err();
        assert!(err.to_string().contains("scenario.camera.focal"), "{err}");
    }
}
