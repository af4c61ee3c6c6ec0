//! Time per `update` against the window size, n_pc in {10, 30, 100, 300, 1000}, 4 points,
//! noise-free orbit: the direct sums of paper-eq24 and exact-ls and the iterative solves
//! (argmin-ls, focal-refinement) grow with the window, the sliding sums of algebraic-ls do
//! not; kalman has no window (one point, `nowindow`). Results go to
//! `target/criterion/window_<estimator>/npc/<n_pc>/new/estimates.json`;
//! `cargo run --release -p vsloss-experiments --bin scaling` plots them
//! (`figures/scaling.svg`).

mod common;

use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};

/// Window sizes.
const WINDOWS: [usize; 5] = [10, 30, 100, 300, 1000];
/// Windowed estimators compared.
const WINDOWED: [&str; 5] = ["paper-eq24", "exact-ls", "algebraic-ls", "argmin-ls", "focal-refinement"];

fn window(c: &mut Criterion) {
    for name in WINDOWED {
        let mut g = c.benchmark_group(format!("window_{name}"));
        g.sampling_mode(SamplingMode::Flat);
        for n_pc in WINDOWS {
            let fx = common::Fixture::new(name, Some(n_pc), 4);
            g.bench_function(BenchmarkId::new("npc", n_pc), |b| b.iter_custom(|i| fx.time_updates(i)));
        }
        g.finish();
    }
    let mut g = c.benchmark_group("window_kalman");
    g.sampling_mode(SamplingMode::Flat);
    let fx = common::Fixture::new("kalman", None, 4);
    g.bench_function(BenchmarkId::new("nowindow", 4), |b| b.iter_custom(|i| fx.time_updates(i)));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_millis(600));
    targets = window
}
criterion_main!(benches);
