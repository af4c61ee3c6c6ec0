//! One `update` of each estimator for 4 points with a full window, at n_pc 10, 25, 50
//! (estimators without a window once), noise-free (`update_4pts`) and, for the estimators
//! whose robust or iterative solve only runs under noise, on the noisy fixture (2 px, 5 %
//! odometry, 2 % outliers; `update_4pts_noisy`). Run with
//! `cargo bench -p vsloss-estimators --bench estimators`.

mod common;

use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

/// Estimators with a window of `n_pc` past images.
const WINDOWED: [&str; 5] = ["paper-eq24", "exact-ls", "argmin-ls", "focal-refinement", "robust-huber"];
/// Estimators whose solve depends on the noise: also timed on the noisy fixture.
const NOISY: [&str; 3] = ["robust-huber", "argmin-ls", "focal-refinement"];
/// Estimators without one.
const OBSERVERS: [&str; 3] = ["kalman", "corke-flow", "active-sfm"];

fn updates(c: &mut Criterion) {
    let mut g = c.benchmark_group("update_4pts");
    for name in WINDOWED {
        for n_pc in [10, 25, 50] {
            let fx = common::Fixture::new(name, Some(n_pc), 4);
            g.bench_function(BenchmarkId::new(name, format!("npc{n_pc}")), |b| b.iter_custom(|i| fx.time_updates(i)));
        }
    }
    for name in OBSERVERS {
        let fx = common::Fixture::new(name, None, 4);
        g.bench_function(BenchmarkId::new(name, "nowindow"), |b| b.iter_custom(|i| fx.time_updates(i)));
    }
    g.finish();
    let mut g = c.benchmark_group("update_4pts_noisy");
    for name in NOISY {
        for n_pc in [10, 25, 50] {
            let fx = common::Fixture::with_noise(name, Some(n_pc), 4, common::Noise::NOISY);
            let stats = fx.stats_after_one_pass();
            // The fixture must exercise the solve: most points reach it.
            assert!(
                stats.attempts > 0 && stats.rejected_degenerate * 2 < stats.attempts,
                "{name} npc{n_pc}: the noisy fixture does not exercise the solve: {stats:?}"
            );
            eprintln!("{name} npc{n_pc} noisy: {stats:?}");
            g.bench_function(BenchmarkId::new(name, format!("npc{n_pc}")), |b| b.iter_custom(|i| fx.time_updates(i)));
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(800));
    targets = updates
}
criterion_main!(benches);
