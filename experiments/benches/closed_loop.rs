//! One 401-sample closed-loop run with paper-eq24 (n_pc = 25, one thread), and the
//! paper's 100-run case #2 (2 px, 5 % odometry, n_pc = 25, true depth in L) through the
//! Monte-Carlo engine on 2 threads. Monte-Carlo throughput (`throughput.toml`, the same
//! case): 200 runs as a bare `simulate` loop on one thread against the engine with every
//! statistic it keeps (blocks, the fold, the finalised report) on one and two threads.
//! Run with `cargo bench -p vsloss-experiments --bench closed_loop`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use vsloss_core::simulate;
use vsloss_estimators::Registry;
use vsloss_experiments::config::{self, Experiment};
use vsloss_experiments::engine::{run_units, units, Aggregator, CaseAccumulator, CaseSink, RunOptions};
use vsloss_experiments::error::ExperimentError;
use vsloss_experiments::results::finalise;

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

/// Finalises each case, as `run` does before writing.
struct Finalise(usize);

impl CaseSink for Finalise {
    fn case_done(&mut self, exp: &Experiment, acc: CaseAccumulator) -> Result<(), ExperimentError> {
        self.0 += black_box(finalise(exp, &acc)).series.len();
        Ok(())
    }
}

fn throughput(c: &mut Criterion) {
    const RUNS: usize = 200;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("throughput.toml");
    let mut exp = config::load(&path, &Registry::builtin()).expect("throughput.toml loads");
    exp.cases[0].runs = RUNS;
    let case = &exp.cases[0];
    let ctx = case.spec.estimator_context().unwrap();
    let mut g = c.benchmark_group("mc_throughput_200_runs");
    g.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(4));
    g.bench_function("bare_simulate_1_thread", |b| {
        b.iter(|| {
            for run in 0..RUNS as u64 {
                let spec = case.spec.with_run(run);
                let mut est = case.estimator.checked.build(&ctx).unwrap();
                black_box(simulate(&spec, est.as_mut(), &mut []).unwrap());
            }
        })
    });
    let all = units(&exp);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        g.bench_function(format!("engine_all_statistics_{threads}_threads"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let mut sink = Finalise(0);
                    let mut agg = Aggregator::new(&exp);
                    run_units(&exp, &all, false, RunOptions { quiet: true }, &mut |blk| agg.push(blk, &mut sink))
                        .unwrap();
                    assert_eq!(sink.0, 401 * 4);
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, closed_loop, throughput);
criterion_main!(benches);
