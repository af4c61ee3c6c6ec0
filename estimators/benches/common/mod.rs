//! Shared fixtures of the estimator benchmarks: an orbit around a grid of `N` points,
//! noise-free or noisy (pixel noise, odometry noise and outliers, so that the robust and
//! iterative solves actually run), and a driver that times `update` calls with a full
//! window only.

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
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

/// Sensor noise of a fixture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Pixel noise standard deviation, px.
    pub pixel_sigma: f64,
    /// Relative odometry noise per screw component.
    pub odometry_sigma: f64,
    /// Probability that a feature is replaced by a uniform position within
    /// `OUTLIER_HALF_WIDTH` px of the principal point.
    pub outlier_probability: f64,
}

impl Noise {
    /// Noise-free features and odometry (the noise-aware rules use a nominal 1 px, 1 %).
    pub const NONE: Noise = Noise { pixel_sigma: 0.0, odometry_sigma: 0.0, outlier_probability: 0.0 };
    /// 2 px pixel noise, 5 % odometry noise, 2 % outliers.
    #[allow(dead_code)] // Only the `estimators` bench times the noisy fixture.
    pub const NOISY: Noise = Noise { pixel_sigma: 2.0, odometry_sigma: 0.05, outlier_probability: 0.02 };
}

/// Half-width of the square outliers are drawn in, px.
const OUTLIER_HALF_WIDTH: f64 = 400.0;
/// Seed of the noisy fixture.
const NOISE_SEED: u64 = 2026;

/// The track with `noise` applied: odometry integrated from the perturbed screws, pixel
/// noise and outliers on the features (seeded, so every bench run sees the same data).
pub fn perturb(track: &[SyntheticSample], noise: Noise) -> Vec<SyntheticSample> {
    if noise == Noise::NONE {
        return track.to_vec();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    let mut pose = track.first().map(|s| s.pose).unwrap_or_else(CameraToWorld::identity);
    track
        .iter()
        .map(|s| {
            let mut screw = s.screw;
            if s.sample > 0 {
                for c in 0..6 {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    screw[c] *= 1.0 + noise.odometry_sigma * n;
                }
                pose = pose.advance(&screw, TE);
            }
            let features = s
                .features
                .iter()
                .map(|f| {
                    f.map(|p| {
                        if rng.random::<f64>() < noise.outlier_probability {
                            let mut uniform = || OUTLIER_HALF_WIDTH * (2.0 * rng.random::<f64>() - 1.0);
                            vsloss_core::Pixel::new(uniform(), uniform())
                        } else {
                            let (nx, ny): (f64, f64) =
                                (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
                            vsloss_core::Pixel::new(p.x + noise.pixel_sigma * nx, p.y + noise.pixel_sigma * ny)
                        }
                    })
                })
                .collect();
            SyntheticSample { sample: s.sample, pose, screw, features, depths: s.depths.clone() }
        })
        .collect()
}

/// The context of the fixture: the noise levels, or a nominal 1 px, 1 % noise-free, for
/// the noise-aware rules.
pub fn context(camera: &Camera, depths: &[f64], noise: Noise) -> EstimatorContext {
    let noisy = noise != Noise::NONE;
    EstimatorContext {
        n_points: depths.len(),
        sampling_period: TE,
        focal: camera.focal,
        pixel_sigma: if noisy { noise.pixel_sigma } else { 1.0 },
        odometry_sigma: if noisy { noise.odometry_sigma } else { 0.01 },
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
    /// `name` with window `n_pc` (or none) on `n_points` points, noise-free.
    pub fn new(name: &str, n_pc: Option<usize>, n_points: usize) -> Self {
        Self::with_noise(name, n_pc, n_points, Noise::NONE)
    }

    /// `name` with window `n_pc` (or none) on `n_points` points under `noise`.
    pub fn with_noise(name: &str, n_pc: Option<usize>, n_points: usize, noise: Noise) -> Self {
        let warm = n_pc.unwrap_or(10) + 1;
        let (camera, track, depths) = orbit(n_points, warm + TIMED_PER_INSTANCE);
        let track = perturb(&track, noise);
        Fixture { name: name.to_string(), n_pc, ctx: context(&camera, &depths, noise), track, warm }
    }

    /// The estimator's counters after one pass over the timed samples (to check that a
    /// fixture exercises the solve it is meant to time).
    #[allow(dead_code)] // Only the `estimators` bench checks its fixture.
    pub fn stats_after_one_pass(&self) -> vsloss_core::EstimatorStats {
        let mut out = vec![DepthEstimate::valid(1.0); self.ctx.n_points];
        let mut est = self.build();
        for s in &self.track {
            est.update(&observation(s), &mut out);
        }
        est.stats()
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
