//! Replay of recorded logs: export, exactness against the closed loop, located errors,
//! the CLI.

use std::path::{Path, PathBuf};
use std::process::Command;

use vsloss_core::loss::{LossSchedule, LossWindow};
use vsloss_core::record::RunRecorder;
use vsloss_core::{simulate, CheckedRunSpec, DepthEstimate, ObserverMode, RunSpec, Scenario, SensorConfig};
use vsloss_estimators::Registry;
use vsloss_experiments::log;
use vsloss_experiments::replay::{self, ReplayEstimator};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vsloss-replay-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn canonical(losses: LossSchedule) -> CheckedRunSpec {
    RunSpec { scenario: Scenario::default(), sensors: SensorConfig::default(), losses, seed: 1, run: 0 }
        .check()
        .unwrap()
}

fn estimator(name: &str, params: &str) -> ReplayEstimator {
    let params: toml::Table = toml::from_str(params).unwrap();
    ReplayEstimator::check(&Registry::builtin(), name, toml::Value::Table(params), None).unwrap()
}

/// The closed-loop records of `spec` with `est`, and the replay of its exported log.
fn closed_loop_and_replay(spec: &CheckedRunSpec, est: &ReplayEstimator) -> (RunRecorder, Vec<DepthEstimate>) {
    let ctx = spec.estimator_context().unwrap();
    let mut rec = RunRecorder::default();
    simulate(spec, est.checked.build(&ctx).unwrap().as_mut(), &mut [(&mut rec, ObserverMode::Always)]).unwrap();
    let text = log::export(spec, est.checked.build(&ctx).unwrap().as_mut()).unwrap();
    let parsed = log::parse(Path::new("exported.csv"), &text).unwrap();
    assert_eq!(parsed.estimator_context(), ctx);
    let mut fresh = est.checked.build(&parsed.estimator_context()).unwrap();
    let estimates = replay::replay_estimates(&parsed, fresh.as_mut(), &mut || false).unwrap();
    (rec, estimates)
}

fn assert_same_estimates(rec: &RunRecorder, replayed: &[DepthEstimate], tol: f64) -> usize {
    assert_eq!(rec.rows.len(), replayed.len());
    let mut valid = 0;
    for (row, r) in rec.rows.iter().zip(replayed) {
        match (row.estimate, *r) {
            (DepthEstimate::Valid { depth: a, .. }, DepthEstimate::Valid { depth: b, .. }) => {
                assert!((a - b).abs() <= tol, "sample {} point {}: closed loop {a}, replay {b}", row.sample, row.point);
                valid += 1;
            }
            (a, b) => assert_eq!(a, b, "sample {} point {}", row.sample, row.point),
        }
    }
    valid
}

#[test]
fn replaying_an_exported_noise_free_log_gives_the_closed_loop_estimates() {
    for (name, params) in [("exact-ls", "n_pc = 10"), ("paper-eq24", "n_pc = 10"), ("kalman", "")] {
        let (rec, replayed) = closed_loop_and_replay(&canonical(LossSchedule::default()), &estimator(name, params));
        let valid = assert_same_estimates(&rec, &replayed, 1e-12);
        assert!(valid > 1000, "{name}: only {valid} valid estimates compared");
    }
}

#[test]
fn replay_matches_the_closed_loop_through_a_loss_of_two_points() {
    let losses = LossSchedule {
        windows: vec![
            LossWindow { start: 5.0, end: 6.5, points: Some(vec![0, 2]) },
            LossWindow { start: 10.0, end: 11.0, points: None },
        ],
    };
    let spec = canonical(losses);
    let (rec, replayed) = closed_loop_and_replay(&spec, &estimator("exact-ls", "n_pc = 5"));
    assert_same_estimates(&rec, &replayed, 1e-12);
    let hidden = rec.rows.iter().filter(|r| r.measured.is_none()).count();
    assert!(hidden > 0, "the loss hid nothing");
}

#[test]
fn the_derived_screw_is_the_measured_one() {
    let spec = canonical(LossSchedule::default());
    let ctx = spec.estimator_context().unwrap();
    let est = estimator("exact-ls", "");
    let text = log::export(&spec, est.checked.build(&ctx).unwrap().as_mut()).unwrap();
    let parsed = log::parse(Path::new("exported.csv"), &text).unwrap();
    let mut rec = RunRecorder::default();
    simulate(&spec, est.checked.build(&ctx).unwrap().as_mut(), &mut [(&mut rec, ObserverMode::Always)]).unwrap();
    let n = spec.scenario.landmark.len();
    assert_eq!(parsed.samples[0].screw, nalgebra::Vector6::zeros());
    // Noise-free odometry: the screw measured over [k-1, k) is the one applied at k-1.
    for k in 1..parsed.samples.len() {
        let applied = rec.rows[(k - 1) * n].screw;
        for (c, a) in applied.iter().enumerate() {
            assert!((parsed.samples[k].screw[c] - a).abs() < 1e-9, "k {k} component {c}");
        }
    }
}

const GOOD: &str = "# focal = 800\n# sampling_period = 0.05\n\
time,point,u,v,x,y,z,qw,qx,qy,qz,true_depth\n\
0,a,10,20,0,0,0,1,0,0,0,2\n\
0,b,-10,20,0,0,0,1,0,0,0,2\n\
0.05,a,11,21,0,0,0.01,1,0,0,0,1.99\n\
0.05,b,,,0,0,0.01,1,0,0,0,\n";

fn parse_err(text: &str) -> String {
    log::parse(Path::new("bad.csv"), text).unwrap_err().to_string()
}

#[test]
fn a_good_log_parses_with_its_points_gaps_and_metadata() {
    let l = log::parse(Path::new("good.csv"), GOOD).unwrap();
    assert_eq!(l.points, vec!["a", "b"]);
    assert_eq!(l.samples.len(), 2);
    assert_eq!(l.samples[1].features[1], None);
    assert_eq!(l.samples[1].true_depth[0], Some(1.99));
    assert_eq!(l.focal, 800.0);
    // Derived screw: 0.01 m along z over 0.05 s.
    assert!((l.samples[1].screw[2] - 0.2).abs() < 1e-12);
}

#[test]
fn bad_logs_get_located_errors() {
    let cases: [(String, &str); 7] = [
        (GOOD.replace("0.05,a,", "-1,a,"), "bad.csv:6:1: `time`: time goes back"),
        (GOOD.replace("0.05,b,", "0.05,c,"), "bad.csv:7:6: `point`: unknown point id `c`"),
        (GOOD.replace("0.05,a,11,21,0,0,0.01,1,", "0.05,a,11,21,0,0,0.01,0.9,"), "bad.csv:6:23: `qw`: the quaternion"),
        (GOOD.replace("# focal = 800\n", ""), "bad.csv:1:1: `focal`: missing intrinsics"),
        (GOOD.replace("0,a,10,20", "0,a,ten,20"), "bad.csv:4:5: `u`: `ten` is not a number"),
        (GOOD.replace(",true_depth", ",depth"), "bad.csv:3:"),
        (GOOD.replace("0.05,b,,,0,0,0.01", "0.05,b,,,0,0,0.02"), "bad.csv:7:1: `x`: the odometry pose"),
    ];
    for (text, expected) in cases {
        let msg = parse_err(&text);
        assert!(msg.starts_with(expected), "expected `{expected}`, got `{msg}`");
    }
    assert!(parse_err(&GOOD.replace(",true_depth", ",depth")).contains("`depth`: unknown column"));
}

fn vsloss(args: &[&str], dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vsloss")).args(args).current_dir(dir).output().unwrap()
}

#[test]
fn cli_exports_replays_and_compares() {
    let dir = tmp("cli");
    let exp = dir.join("exp.toml");
    std::fs::write(
        &exp,
        "name = \"e\"\nruns = 1\n[base.scenario]\nduration = 5.0\n[base.sensors]\npixel_sigma = 0.5\n\
         [base.estimator]\nname = \"exact-ls\"\nn_pc = 5\n[[case]]\nname = \"a\"\n",
    )
    .unwrap();
    for (run, file) in [("0", "r0.csv"), ("1", "r1.csv"), ("2", "r2.csv")] {
        let o = vsloss(&["export-log", "exp.toml", "--run", run, "--out", file], &dir);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = vsloss(&["replay", "r0.csv", "--estimator", "exact-ls", "--param", "n_pc=5", "--out", "one", "-q"], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = std::fs::read_to_string(dir.join("one/replay-r0_summary.csv")).unwrap();
    assert!(summary.starts_with("log,estimator,name,samples,points,valid,invalid,missing,rmse_m,convergence_time_s\nr0,exact-ls,exact-ls,101,4,"));
    assert!(dir.join("one/replay-r0_r0_rmse.svg").exists());
    std::fs::write(
        dir.join("cmp.toml"),
        "name = \"cmp\"\nlogs = [\"r0.csv\", \"r1.csv\", \"r2.csv\"]\n[[estimator]]\nname = \"exact-ls\"\nn_pc = 5\n\
         [[estimator]]\nname = \"paper-eq24\"\nn_pc = 5\nlabel = \"eq24\"\n",
    )
    .unwrap();
    let o = vsloss(&["replay", "cmp.toml", "--out", "cmp"], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.join("cmp/cmp_summary.md")).unwrap();
    let row = md.lines().find(|l| l.starts_with("| eq24 | 3 |")).unwrap_or_else(|| panic!("{md}"));
    assert!(row.contains(", "), "no interval in `{row}`");
    let est = std::fs::read_to_string(dir.join("cmp/cmp_estimates.csv")).unwrap();
    assert_eq!(est.lines().count(), 1 + 3 * 2 * 101 * 4);
}

#[test]
fn cli_rejects_a_bad_log_with_exit_2_and_writes_nothing() {
    let dir = tmp("bad");
    std::fs::write(dir.join("bad.csv"), GOOD.replace("0.05,b,", "0.05,zz,")).unwrap();
    let o = vsloss(&["replay", "bad.csv", "--estimator", "exact-ls", "--out", "out"], &dir);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv:7:6: `point`: unknown point id `zz`"), "{err}");
    assert!(!dir.join("out").exists());
    std::fs::write(dir.join("cmp.toml"), "name = \"c\"\nlogs = [\"bad.csv\"]\n[[estimator]]\nname = \"exact-ls\"\n")
        .unwrap();
    let o = vsloss(&["replay", "cmp.toml", "--out", "out"], &dir);
    assert_eq!(o.status.code(), Some(2));
    assert!(!dir.join("out").exists());
    std::fs::write(dir.join("good.csv"), GOOD).unwrap();
    std::fs::write(dir.join("cmp.toml"), "name = \"c\"\nlogs = [\"good.csv\"]\n[[estimator]]\nname = \"nope\"\n")
        .unwrap();
    let o = vsloss(&["replay", "cmp.toml", "--out", "out"], &dir);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cmp.toml:3:1: `estimator[0]`"), "{err}");
    assert!(!dir.join("out").exists());
}

#[test]
fn quaternion_and_matrix_orientations_agree() {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let quat = format!(
        "# focal = 800\n# sampling_period = 0.1\ntime,point,u,v,x,y,z,qw,qx,qy,qz\n0,0,1,2,0.5,0,0,{h},0,0,{h}\n"
    );
    let matrix = "# focal = 800\n# sampling_period = 0.1\ntime,point,u,v,x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33\n\
                  0,0,1,2,0.5,0,0,0,-1,0,1,0,0,0,0,1\n";
    let q = log::parse(Path::new("q.csv"), &quat).unwrap();
    let m = log::parse(Path::new("m.csv"), matrix).unwrap();
    let diff = (q.samples[0].odometry.rotation - m.samples[0].odometry.rotation).abs().max();
    assert!(diff < 1e-15, "{diff}");
    let both = matrix.replace("r33\n", "r33,qw\n").replace(",1\n", ",1,1\n");
    assert!(parse_err(&both).contains("give the orientation once"));
    let not_rotation = matrix.replace(",0,-1,0,1,0,0,", ",0,-1,0,1,0,0.5,");
    assert!(parse_err(&not_rotation).starts_with("bad.csv:4:"), "{}", parse_err(&not_rotation));
}
