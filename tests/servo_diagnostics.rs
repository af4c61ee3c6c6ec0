//! Servo diagnostics in closed loop: with exact depths in `L`, `L_hat^+ L` is the identity
//! at every sample; with the desired depth it is not, and the error norms and the screw
//! norm decay as the task converges.

use vsloss_core::diagnostics::ServoObserver;
use vsloss_core::{simulate, DepthInL, LossSchedule, ObserverMode, RunSpec, Scenario, SensorConfig};
use vsloss_estimators::registry::window_params;
use vsloss_estimators::Registry;

fn run(depth_in_l: DepthInL) -> ServoObserver {
    let spec = RunSpec {
        scenario: Scenario { depth_in_l, ..Scenario::default() },
        sensors: SensorConfig::default(),
        losses: LossSchedule::none(),
        seed: 1,
        run: 0,
    }
    .check()
    .unwrap();
    let mut est = Registry::builtin().build("exact-ls", window_params(10), &spec.estimator_context().unwrap()).unwrap();
    let mut obs = ServoObserver::new(depth_in_l, spec.scenario.camera.focal, spec.goal().clone());
    simulate(&spec, est.as_mut(), &mut [(&mut obs, ObserverMode::Always)]).unwrap();
    obs
}

#[test]
fn exact_depths_give_the_identity_at_every_sample() {
    for (mode, from) in [(DepthInL::True, 0), (DepthInL::Estimated, 10)] {
        let obs = run(mode);
        assert_eq!(obs.rows.len(), 401);
        for r in &obs.rows[from..] {
            let d = r.servo.unwrap_or_else(|| panic!("{mode:?}: no diagnostics at k={}", r.sample));
            assert_eq!(d.rank, 6, "{mode:?} k={}", r.sample);
            assert!(
                (d.eigen_real_min - 1.0).abs() < 1e-6 && (d.eigen_real_max - 1.0).abs() < 1e-6,
                "{mode:?} k={}: {d:?}",
                r.sample
            );
            assert!(d.depth_relative_error_max < 1e-9, "{mode:?} k={}: {d:?}", r.sample);
            // Noise-free, what the controller sees is the truth.
            let (m, t) = (r.measured_error_px.unwrap(), r.true_error_px.unwrap());
            assert!((m - t).abs() < 1e-9 * t.max(1.0), "k={}: {m} vs {t}", r.sample);
        }
    }
}

#[test]
fn the_desired_depth_is_not_the_identity_and_the_task_still_converges() {
    let obs = run(DepthInL::Desired);
    let first = obs.rows[0].servo.unwrap();
    assert!(first.depth_relative_error_max > 0.4, "{first:?}");
    assert!((first.eigen_real_min - 1.0).abs() > 1e-3 || (first.eigen_real_max - 1.0).abs() > 1e-3, "{first:?}");
    let last = obs.rows.last().unwrap();
    let d = last.servo.unwrap();
    assert!(d.eigen_real_min > 0.0, "{d:?}");
    assert!(last.true_error_px.unwrap() < 0.1 * obs.rows[0].true_error_px.unwrap());
    assert!(last.screw_norm < 0.01 * obs.rows[0].screw_norm);
}
