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
