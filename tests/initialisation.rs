//! The initialisation phase (the paper's remark after Fig. 5): a prescribed exciting
//! motion before the task, during which depths are estimated and IBVS is not applied.

use vsloss_core::ibvs::ControlStatus;
use vsloss_core::record::RunRecorder;
use vsloss_core::scenario::InitialisationPhase;
use vsloss_core::simulation::SampleView;
use vsloss_core::{simulate, DepthInL, LossSchedule, Observer, ObserverMode, RunSpec, Scenario, SensorConfig};
use vsloss_estimators::registry::window_params;
use vsloss_estimators::Registry;

const SCREW: [f64; 6] = [0.2, 0.0, 0.0, 0.0, 0.0, 0.05];

fn scenario(phase: Option<InitialisationPhase>) -> Scenario {
    Scenario { depth_in_l: DepthInL::Estimated, initialisation: phase, ..Scenario::default() }
}

/// Records the screw and control status of every sample.
#[derive(Default)]
struct Controls(Vec<([f64; 6], ControlStatus)>);

impl Observer for Controls {
    fn observe(&mut self, view: &SampleView<'_>) {
        let mut s = [0.0; 6];
        s.copy_from_slice(view.screw.as_slice());
        self.0.push((s, view.control));
    }
}

#[test]
fn noise_free_the_phase_gives_exact_depths_and_the_task_then_converges() {
    let phase = InitialisationPhase { duration: 1.0, screw: SCREW };
    let spec = RunSpec {
        scenario: scenario(Some(phase)),
        sensors: SensorConfig::default(),
        losses: LossSchedule::none(),
        seed: 1,
        run: 0,
    }
    .check()
    .unwrap();
    assert_eq!(spec.scenario.n_samples(), 421, "1 s of phase, then the 20 s task");
    let mut est = Registry::builtin().build("exact-ls", window_params(10), &spec.estimator_context().unwrap()).unwrap();
    let (mut rec, mut controls) = (RunRecorder::default(), Controls::default());
    let outcome =
        simulate(&spec, est.as_mut(), &mut [(&mut rec, ObserverMode::Always), (&mut controls, ObserverMode::Always)])
            .unwrap();
    for (k, (screw, status)) in controls.0.iter().enumerate() {
        if k < 20 {
            assert_eq!((*screw, *status), (SCREW, ControlStatus::Initialisation), "k={k}");
        } else {
            assert_ne!(*status, ControlStatus::Initialisation, "k={k}");
        }
    }
    let mut worst_phase = 0.0f64;
    for r in rec.rows.iter().filter(|r| (10..20).contains(&r.sample)) {
        let z = r.estimate.depth().unwrap_or_else(|| panic!("no estimate at k={} ({:?})", r.sample, r.estimate));
        worst_phase = worst_phase.max((z - r.true_depth).abs());
    }
    assert!(worst_phase < 1e-9, "worst estimate error during the phase {worst_phase:e} m");
    // The task starts with exact depths in L, not the desired depth Z*.
    for r in rec.rows.iter().filter(|r| r.sample == 20) {
        let z = r.depth_in_l.expect("a depth in L");
        assert!((z - r.true_depth).abs() < 1e-9, "point {}: depth in L {z} vs {}", r.point, r.true_depth);
    }
    assert!(outcome.final_feature_error_px < 1.0, "final error {} px", outcome.final_feature_error_px);
}

#[test]
fn without_the_phase_the_task_starts_on_the_desired_depth() {
    let spec = RunSpec {
        scenario: scenario(None),
        sensors: SensorConfig::default(),
        losses: LossSchedule::none(),
        seed: 1,
        run: 0,
    }
    .check()
    .unwrap();
    let goal_depths = spec.goal().depths.clone();
    let mut est = Registry::builtin().build("exact-ls", window_params(10), &spec.estimator_context().unwrap()).unwrap();
    let mut rec = RunRecorder::default();
    simulate(&spec, est.as_mut(), &mut [(&mut rec, ObserverMode::Always)]).unwrap();
    for r in rec.rows.iter().filter(|r| r.sample == 0) {
        assert_eq!(r.depth_in_l, Some(goal_depths[r.point]));
        assert!((r.true_depth - goal_depths[r.point]).abs() > 0.5, "the start is far from the goal depth");
    }
}

#[test]
fn a_phase_that_is_not_a_multiple_of_the_period_is_refused_by_key() {
    for (phase, key) in [
        (InitialisationPhase { duration: 0.123, screw: SCREW }, "scenario.initialisation.duration"),
        (InitialisationPhase { duration: -1.0, screw: SCREW }, "scenario.initialisation.duration"),
        (
            InitialisationPhase { duration: 1.0, screw: [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0] },
            "scenario.initialisation.screw",
        ),
    ] {
        let err = scenario(Some(phase)).validate("scenario").unwrap_err().to_string();
        assert!(err.contains(key), "{err}");
    }
}
