//! Noise-free exactness of the closed forms in the canonical closed loop, and loss
//! reconstruction with true odometry.

use vsloss_core::record::RunRecorder;
use vsloss_core::simulation::FeatureSource;
use vsloss_core::{simulate, DepthEstimator, DepthInL, LossSchedule, ObserverMode, RunSpec, Scenario, SensorConfig};
use vsloss_estimators::registry::window_params;
use vsloss_estimators::Registry;

fn spec(losses: LossSchedule) -> RunSpec {
    RunSpec {
        scenario: Scenario { depth_in_l: DepthInL::True, ..Scenario::default() },
        sensors: SensorConfig::default(),
        losses,
        seed: 3,
        run: 0,
    }
}

fn run(name: &str, n_pc: usize, losses: LossSchedule) -> RunRecorder {
    let spec = spec(losses).check().unwrap();
    let mut est: Box<dyn DepthEstimator> =
        Registry::builtin().build(name, window_params(n_pc), &spec.estimator_context().unwrap()).unwrap();
    let mut rec = RunRecorder::default();
    simulate(&spec, est.as_mut(), &mut [(&mut rec, ObserverMode::Always)]).unwrap();
    rec
}

#[test]
fn closed_forms_are_exact_noise_free_for_every_window() {
    for name in ["paper-eq24", "exact-ls"] {
        // Over the whole task the bound is 1e-9 m, except for n_pc = 1 over the last
        // 2 s: there the one-sample translation is ~1e-6 m and the features' own f64
        // rounding (~1e-13 px against a ~6e-4 px parallax) sets a floor near 1.8e-9 m.
        for (n_pc, tol) in [(1usize, 2e-9), (10, 1e-9), (50, 1e-9)] {
            let rec = run(name, n_pc, LossSchedule::none());
            let mut worst = 0.0f64;
            let mut early_worst = 0.0f64;
            for r in &rec.rows {
                if r.sample < n_pc {
                    assert!(r.estimate.depth().is_none(), "{name}: estimate before the window is full");
                    continue;
                }
                let z = r
                    .estimate
                    .depth()
                    .unwrap_or_else(|| panic!("{name} n_pc={n_pc}: no estimate at k={} ({:?})", r.sample, r.estimate));
                if r.sample <= 360 {
                    early_worst = early_worst.max((z - r.true_depth).abs());
                }
                worst = worst.max((z - r.true_depth).abs());
            }
            assert!(early_worst < 1e-9, "{name} n_pc={n_pc}: worst error up to 18 s {early_worst:e} m");
            assert!(worst < tol, "{name} n_pc={n_pc}: worst error {worst:e} m");
        }
    }
}

#[test]
fn loss_reconstruction_matches_truth_noise_free() {
    let rec = run("paper-eq24", 10, LossSchedule::total(&[(5.0, 6.5)]));
    let predicted: Vec<_> = rec.rows.iter().filter(|r| r.source == FeatureSource::Predicted).collect();
    assert_eq!(predicted.len(), 30 * 4);
    for r in predicted {
        let (p, t) = (r.predicted.unwrap(), r.true_pixel.unwrap());
        assert!(p.distance(&t) < 1e-6, "k={} point {}: {} px", r.sample, r.point, p.distance(&t));
        assert!((r.held_depth.unwrap() - r.true_depth).abs() < 1e-8);
    }
}

/// Mean normalised estimation error squared `e^2 / var` of the valid estimates.
#[derive(Default)]
struct Nees {
    sum: f64,
    count: u64,
}

impl vsloss_core::Observer for Nees {
    fn observe(&mut self, view: &vsloss_core::SampleView<'_>) {
        for p in view.points {
            if let (Some(z), Some(v)) = (p.estimate.depth(), p.estimate.variance()) {
                if v > 0.0 {
                    let e = z - p.true_depth;
                    self.sum += e * e / v;
                    self.count += 1;
                }
            }
        }
    }
}

/// The variance convention (first-order variance of `z` under the nominal pixel noise,
/// odometry exact): over Monte-Carlo runs with 1 px noise and exact odometry, on the
/// canonical trajectory (true depth in `L`), each variance-giving estimator's mean NEES
/// lies in the interval its documentation states (1 for a consistent variance).
#[test]
fn variances_are_consistent_by_nees() {
    // Measured (12 runs, seed 21): exact-ls 1.28, kalman 0.33, argmin-ls 1.05, robust-huber 1.56.
    let intervals = [("exact-ls", 1.0, 1.6), ("kalman", 0.2, 0.5), ("argmin-ls", 0.8, 1.3), ("robust-huber", 1.2, 2.0)];
    for (name, lo, hi) in intervals {
        let mut nees = Nees::default();
        for run in 0..12 {
            let spec = RunSpec {
                sensors: SensorConfig { pixel_sigma: 1.0, ..SensorConfig::default() },
                seed: 21,
                run,
                ..spec(LossSchedule::none())
            }
            .check()
            .unwrap();
            let ctx = spec.estimator_context().unwrap();
            let mut est = Registry::builtin().build(name, vsloss_estimators::registry::defaults(), &ctx).unwrap();
            simulate(&spec, est.as_mut(), &mut [(&mut nees, ObserverMode::Always)]).unwrap();
        }
        let mean = nees.sum / nees.count as f64;
        println!("{name}: mean NEES {mean:.3} over {} estimates", nees.count);
        assert!(nees.count > 5_000, "{name}: only {} estimates with a variance", nees.count);
        assert!((lo..=hi).contains(&mean), "{name}: mean NEES {mean} outside [{lo}, {hi}]");
    }
}
