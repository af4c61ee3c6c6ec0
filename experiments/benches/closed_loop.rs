//! One 401-sample closed-loop run with paper-eq24 (n_pc = 25, one thread), and the
//! paper's 100-run case #2 (2 px, 5 % odometry, n_pc = 25, true depth in L) through the
//! Monte-Carlo engine on 2 threads. Run with
//! `cargo bench -p vsloss-experiments --bench closed_loop`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use vsloss_core::simulate;
use vsloss_estimators::Registry;
use vsloss_experiments::config::{self, Experiment};
use vsloss_experiments::engine::{run_units, units, RunOptions};

fn paper() -> Experiment {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("paper.toml");
    config::load(&path, &Registry::builtin()).expect("paper.toml loads")
}

fn closed_loop(c: &mut Criterion) {
    let exp = paper();
    let case_index = exp.cases.iter().position(|c| c.name == "case2").expect("paper.toml has case2");
    let case = &exp.cases[case_index];
    assert_eq!(case.spec.scenario.n_samples(), 401);
    assert_eq!(case.runs, 100);

    let mut g = c.benchmark_group("closed_loop");
    g.sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));
    let spec = case.spec.clone();
    let ctx = spec.estimator_context().unwrap();
    g.bench_function("run_401_paper_eq24_npc25", |b| {
        b.iter(|| {
            let mut est = case.estimator.checked.build(&ctx).unwrap();
            simulate(black_box(&spec), est.as_mut(), &mut []).unwrap()
        })
    });

    let case_units: Vec<_> = units(&exp).into_iter().filter(|u| u.case == case_index).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    g.bench_function("case2_100_runs_2_threads", |b| {
        b.iter(|| {
            pool.install(|| {
                let mut blocks = 0;
                run_units(&exp, &case_units, false, RunOptions { quiet: true }, &mut |blk| {
                    blocks += black_box(blk).runs.len();
                    Ok(())
                })
                .unwrap();
                assert_eq!(blocks, 100);
            })
        })
    });
    g.finish();
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
