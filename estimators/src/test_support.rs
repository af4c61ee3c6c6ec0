//! Shared test fixtures: a disturbed synthetic track and a driver that compares an
//! estimator's fast path with a reference computed over `FrameWindow::relative`.

use vsloss_core::estimator::{DepthEstimate, DepthEstimator, EstimatorContext, Observation};
use vsloss_core::record::RunRecorder;
use vsloss_core::synthetic::SyntheticSample;
use vsloss_core::window::{FrameWindow, RelativeFrame};
use vsloss_core::{simulate, DepthInL, LossSchedule, ObserverMode, Pixel, RunSpec, Scenario, SensorConfig};

/// The canonical scenario, noise-free, with the true depth in `L` (a fixed trajectory).
pub(crate) fn canonical_spec() -> RunSpec {
    RunSpec {
        scenario: Scenario { depth_in_l: DepthInL::True, ..Scenario::default() },
        sensors: SensorConfig::default(),
        losses: LossSchedule::none(),
        seed: 3,
        run: 0,
    }
}

/// Simulates `spec` with `est` and keeps every record.
pub(crate) fn record(spec: &RunSpec, est: &mut dyn DepthEstimator) -> RunRecorder {
    let spec = spec.clone().check().expect("a valid test scenario");
    let mut rec = RunRecorder::default();
    simulate(&spec, est, &mut [(&mut rec, ObserverMode::Always)]).expect("the test run simulates");
    rec
}

/// Per point, the first time after which every estimate is valid and within `tol`
/// (relative) of the true depth, or `None` if the last one is not.
pub(crate) fn convergence_times(rec: &RunRecorder, n: usize, tol: f64) -> Vec<Option<f64>> {
    (0..n)
        .map(|i| {
            let mut first_good = None;
            for r in rec.rows.iter().filter(|r| r.point == i) {
                let ok = r.estimate.depth().is_some_and(|z| ((z - r.true_depth) / r.true_depth).abs() <= tol);
                match (ok, first_good) {
                    (true, None) => first_good = Some(r.time),
                    (false, _) => first_good = None,
                    _ => {}
                }
            }
            first_good
        })
        .collect()
}

/// Feeds `track`, disturbed by `disturb(k, point, pixel)` (noise, or `None` to hide the
/// point), to `est`; for every valid estimate, calls `check(k, point, frames, now, estimate)`
/// with the point's last `n_pc` measured frames seen from the current pose. Returns the
/// number of estimates checked.
pub(crate) fn compare_with_reference(
    est: &mut dyn DepthEstimator,
    n_pc: usize,
    track: &[SyntheticSample],
    disturb: impl Fn(usize, usize, Pixel) -> Option<Pixel>,
    mut check: impl FnMut(usize, usize, &[RelativeFrame], Pixel, DepthEstimate),
) -> usize {
    let n = track.first().map_or(0, |s| s.features.len());
    let mut reference = FrameWindow::new(n, n_pc);
    let mut out = vec![DepthEstimate::valid(1.0); n];
    let mut compared = 0;
    for s in track {
        let k = s.sample;
        let features: Vec<Option<Pixel>> =
            s.features.iter().enumerate().map(|(i, f)| f.and_then(|p| disturb(k, i, p))).collect();
        let obs =
            Observation { sample: k, time: k as f64 * 0.05, features: &features, odometry: &s.pose, screw: &s.screw };
        est.update(&obs, &mut out);
        reference.update_relative(&s.pose);
        for (i, feature) in features.iter().enumerate() {
            let frames = reference.relative(i);
            let Some(now) = feature.filter(|_| frames.len() >= n_pc) else { continue };
            if matches!(out[i], DepthEstimate::Valid { .. }) {
                check(k, i, &frames[..n_pc], now, out[i]);
                compared += 1;
            }
        }
        reference.push(k, &s.pose, &features);
    }
    compared
}

/// The context of the 4-point demo track: `T_e = 0.05` s, noise-free, 1 m priors.
pub(crate) fn demo_context(focal: f64) -> EstimatorContext {
    EstimatorContext {
        n_points: 4,
        sampling_period: 0.05,
        focal,
        pixel_sigma: 0.0,
        odometry_sigma: 0.0,
        desired_depths: vec![1.0; 4],
    }
}

/// Feeds every sample of `track` to `est`, calling `each` with the estimates of each
/// sample; returns those of the last one.
pub(crate) fn feed_each(
    est: &mut dyn DepthEstimator,
    track: &[SyntheticSample],
    mut each: impl FnMut(&[DepthEstimate]),
) -> Vec<DepthEstimate> {
    let mut out = vec![DepthEstimate::valid(1.0); track.first().map_or(0, |s| s.features.len())];
    for s in track {
        let obs = Observation {
            sample: s.sample,
            time: s.sample as f64 * 0.05,
            features: &s.features,
            odometry: &s.pose,
            screw: &s.screw,
        };
        est.update(&obs, &mut out);
        each(&out);
    }
    out
}

/// [`feed_each`] without a per-sample check.
pub(crate) fn feed(est: &mut dyn DepthEstimator, track: &[SyntheticSample]) -> Vec<DepthEstimate> {
    feed_each(est, track, |_| {})
}
