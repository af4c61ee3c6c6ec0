//! Shared fixtures of the estimator benchmarks: a noise-free orbit around a grid of `N`
//! points, and a driver that times `update` calls with a full window only.

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::{Vector3, Vector6};
use vsloss_core::synthetic::{constant_screw, SyntheticSample};
use vsloss_core::{Camera, CameraToWorld, DepthEstimate, DepthEstimator, EstimatorContext, Observation};
use vsloss_estimators::Registry;

/// Sampling period of the fixture, s.
pub const TE: f64 = 0.05;
/// Timed updates per estimator instance before it is rebuilt and warmed up again.
pub const TIMED_PER_INSTANCE: usize = 200;
/// Distance of the grid from the camera, m.
const RADIUS: f64 = 2.2;

/// A track of `n_samples` samples orbiting a square grid of `n_points` points (every
/// point imaged at every sample).
pub fn orbit(n_points: usize, n_samples: usize) -> (Camera, Vec<SyntheticSample>, Vec<f64>) {
    let camera = Camera::default();
    let side = (n_points as f64).sqrt().ceil() as usize;
    let landmark: Vec<Vector3<f64>> = (0..n_points)
        .map(|i| {
            let (r, c) = ((i / side) as f64, (i % side) as f64);
            let span = (side.max(2) - 1) as f64;
            let (u, v) = (c / span - 0.5, r / span - 0.5);
            Vector3::new(0.5 * u, 0.5 * v, RADIUS + 0.1 * (u * v + u))
        })
        .collect();
    let v = 0.1;
    let screw = Vector6::new(v, 0.03, 0.01, 0.0, -v / RADIUS, 0.0);
    let track = constant_screw(&camera, &landmark, CameraToWorld::identity(), screw, TE, n_samples);
    assert!(track.iter().all(|s| s.features.iter().all(Option::is_some)), "fixture: a point left the image");
    let depths = landmark.iter().map(|p| p.z).collect();
    (camera, track, depths)
}

/// The context of the fixture (noise-free, nominal 1 px noise for the noise-aware rules).
pub fn context(camera: &Camera, depths: &[f64]) -> EstimatorContext {
    EstimatorContext {
        n_points: depths.len(),
        sampling_period: TE,
        focal: camera.focal,
        pixel_sigma: 1.0,
        odometry_sigma: 0.01,
        desired_depths: depths.to_vec(),
    }
}

fn observation(s: &SyntheticSample) -> Observation<'_> {
    Observation {
        sample: s.sample,
        time: s.sample as f64 * TE,
        features: &s.features,
        odometry: &s.pose,
        screw: &s.screw,
    }
}

/// A prepared benchmark: `warm` samples fill the window, the rest are timed.
pub struct Fixture {
    /// Estimator name.
    pub name: String,
    n_pc: Option<usize>,
    ctx: EstimatorContext,
    track: Vec<SyntheticSample>,
    warm: usize,
}

impl Fixture {
    /// `name` with window `n_pc` (or none) on `n_points` points.
    pub fn new(name: &str, n_pc: Option<usize>, n_points: usize) -> Self {
        let warm = n_pc.unwrap_or(10) + 1;
        let (camera, track, depths) = orbit(n_points, warm + TIMED_PER_INSTANCE);
        Fixture { name: name.to_string(), n_pc, ctx: context(&camera, &depths), track, warm }
    }

    fn build(&self) -> Box<dyn DepthEstimator> {
        let registry = Registry::builtin();
        match self.n_pc {
            Some(n) => registry.build(&self.name, vsloss_estimators::registry::window_params(n), &self.ctx),
            None => registry.build(&self.name, vsloss_estimators::registry::defaults(), &self.ctx),
        }
        .expect("fixture estimator builds")
    }

    /// Times `iters` updates with a full window (criterion's `iter_custom`).
    pub fn time_updates(&self, iters: u64) -> Duration {
        let mut out = vec![DepthEstimate::valid(1.0); self.ctx.n_points];
        let mut total = Duration::ZERO;
        let mut left = iters;
        while left > 0 {
            let mut est = self.build();
            for s in &self.track[..self.warm] {
                est.update(&observation(s), &mut out);
            }
            let take = (left as usize).min(self.track.len() - self.warm);
            let timed = &self.track[self.warm..self.warm + take];
            let start = Instant::now();
            for s in timed {
                est.update(black_box(&observation(s)), black_box(&mut out));
            }
            total += start.elapsed();
            left -= take as u64;
        }
        total
    }
}
