//! MATH.md's reference values for the canonical scenario, noise-free, with the true depth
//! in `L`, plus the predictor and interaction-matrix checks. No estimator is involved.

use nalgebra::{Vector3, Vector6};
use vsloss_core::estimator::{DepthEstimate, DepthEstimator, NoEstimate, Observation};
use vsloss_core::ibvs::interaction_rows;
use vsloss_core::predictor::{predict_feature, FeatureDepth};
use vsloss_core::record::RunRecorder;
use vsloss_core::{simulate, DepthInL, LossSchedule, RunSpec, RunStatus, Scenario, SensorConfig};

struct NoDepth;
impl DepthEstimator for NoDepth {
    fn name(&self) -> &str {
        "none"
    }
    fn update(&mut self, _obs: &Observation<'_>, out: &mut [DepthEstimate]) {
        out.fill(DepthEstimate::Missing(NoEstimate::TooFewFrames));
    }
}

fn canonical_run() -> RunRecorder {
    let spec = RunSpec {
        scenario: Scenario { depth_in_l: DepthInL::True, ..Scenario::default() },
        sensors: SensorConfig::default(),
        losses: LossSchedule::none(),
        seed: 1,
        run: 0,
    };
    spec.validate().unwrap();
    let mut rec = RunRecorder::default();
    simulate(&spec, &mut NoDepth, &mut rec).unwrap();
    rec
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tol {tol})");
}

#[test]
fn sample_zero_matches_math_md() {
    let rec = canonical_run();
    let x = [105.835223, 176.521607, 260.732133, 182.025699];
    let y = [-486.787604, -597.574238, -513.363712, -410.597127];
    let z = [3.712310601, 3.358757211, 3.358757211, 3.712310601];
    let v = [0.856512396, -0.955325343, 1.229024181, 0.279934832, -0.308708811, 0.376472794];
    for i in 0..4 {
        let r = &rec.rows[i];
        assert_eq!((r.sample, r.point), (0, i));
        let px = r.true_pixel.unwrap();
        close(px.x, x[i], 1e-6, "X");
        close(px.y, y[i], 1e-6, "Y");
        close(r.true_depth, z[i], 1e-6, "z");
    }
    for (got, want) in rec.rows[0].screw.iter().zip(&v) {
        close(*got, *want, 1e-6, "v");
    }
}

#[test]
fn sample_100_and_400_match_math_md() {
    let rec = canonical_run();
    let at = |k: usize| rec.rows.iter().filter(move |r| r.sample == k);
    let r100: Vec<_> = at(100).collect();
    let pos = [1.912678207, 0.022204497, 0.098345889];
    for (got, want) in r100[0].true_state.iter().zip(&pos) {
        close(*got, *want, 1e-6, "position at k=100");
    }
    let z = [2.117662201, 2.087672122, 2.056218952, 2.086209031];
    for i in 0..4 {
        close(r100[i].true_depth, z[i], 1e-6, "z at k=100");
    }
    let r400: Vec<_> = at(400).collect();
    let pos = [1.999957894, 7.402e-06, 4.0124e-05];
    close(r400[0].true_state[0], pos[0], 1e-6, "x at k=400");
    close(r400[0].true_state[1], pos[1], 1e-6, "y at k=400");
    close(r400[0].true_state[2], pos[2], 1e-6, "z at k=400");
    let outcome = rec.outcome.unwrap();
    assert_eq!(outcome.status, RunStatus::Completed);
    assert_eq!(outcome.samples, 401);
    close(outcome.final_feature_error_px, 0.025, 5e-4, "final feature error");
    assert!(outcome.final_feature_error_px < 0.05);
}

#[test]
fn desired_features_match_math_md() {
    let g = Scenario::default().goal().unwrap();
    let expected = [(-100.0, 100.0), (-100.0, -100.0), (100.0, -100.0), (100.0, 100.0)];
    for (p, (x, y)) in g.features.iter().zip(expected) {
        close(p.x, x, 1e-9, "X*");
        close(p.y, y, 1e-9, "Y*");
    }
}

#[test]
fn chained_prediction_over_30_samples_matches_projection() {
    let rec = canonical_run();
    let scenario = Scenario::default();
    let f = scenario.camera.focal;
    let landmark = scenario.landmark_points();
    // Replay the true poses of samples 50..80 and chain eqs. 8-10 from sample 50.
    let poses: Vec<_> = (50..=80)
        .map(|k| {
            let r = rec.rows.iter().find(|r| r.sample == k).unwrap();
            vsloss_core::CameraToWorld::from_state(&vsloss_core::EulerState::from_array(r.true_state))
        })
        .collect();
    for (i, p) in landmark.iter().enumerate() {
        let pc = poses[0].world_to_camera(p);
        let mut fd = FeatureDepth { pixel: vsloss_core::Pixel::new(f * pc.x / pc.z, f * pc.y / pc.z), depth: pc.z };
        for w in poses.windows(2) {
            fd = predict_feature(&w[0].relative_to(&w[1]), f, &fd).unwrap();
        }
        let truth = poses[30].world_to_camera(p);
        close(fd.pixel.x, f * truth.x / truth.z, 1e-9, "chained X");
        close(fd.pixel.y, f * truth.y / truth.z, 1e-9, "chained Y");
        close(fd.depth, truth.z, 1e-9, "chained z");
        let _ = i;
    }
}

#[test]
fn interaction_matrix_matches_finite_differences() {
    let p = Vector3::new(0.3, -0.2, 2.5);
    let screw = Vector6::new(0.2, -0.1, 0.3, 0.15, -0.25, 0.1);
    let x = p.x / p.z;
    let y = p.y / p.z;
    let rows = interaction_rows(x, y, p.z);
    let h = 1e-6;
    let pose = vsloss_core::CameraToWorld::identity();
    // The point is fixed in the world; the camera moves with the screw.
    let proj = |dt: f64| {
        let q = pose.advance(&screw, dt).world_to_camera(&p);
        (q.x / q.z, q.y / q.z)
    };
    let (xp, yp) = proj(h);
    let (xm, ym) = proj(-h);
    let dx = (xp - xm) / (2.0 * h);
    let dy = (yp - ym) / (2.0 * h);
    let lx: f64 = rows[0].iter().zip(screw.iter()).map(|(a, b)| a * b).sum();
    let ly: f64 = rows[1].iter().zip(screw.iter()).map(|(a, b)| a * b).sum();
    close(dx, lx, 1e-8, "x_dot");
    close(dy, ly, 1e-8, "y_dot");
}

#[test]
fn noise_free_ibvs_converges() {
    let rec = canonical_run();
    let last: Vec<_> = rec.rows.iter().filter(|r| r.sample == 400).collect();
    let goal = Scenario::default().goal().unwrap();
    for r in last {
        let d = r.true_pixel.unwrap().distance(&goal.features[r.point]);
        assert!(d < 0.05, "point {}: {d} px", r.point);
    }
}
