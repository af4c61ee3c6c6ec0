//! Time per `update` against the window size, n_pc in {10, 30, 100, 300, 1000}, 4 points:
//! the direct sums of paper-eq24 and exact-ls grow linearly with the window, the sliding
//! sums of algebraic-ls do not. Results go to
//! `target/criterion/window_<estimator>/npc/<n_pc>/new/estimates.json`;
//! `cargo run --release -p vsloss-experiments --bin scaling` plots them.

mod common;

use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};

/// Window sizes.
const WINDOWS: [usize; 5] = [10, 30, 100, 300, 1000];
/// Closed forms compared.
const CLOSED_FORMS: [&str; 3] = ["paper-eq24", "exact-ls", "algebraic-ls"];

fn window(c: &mut Criterion) {
    for name in CLOSED_FORMS {
        let mut g = c.benchmark_group(format!("window_{name}"));
        g.sampling_mode(SamplingMode::Flat);
        for n_pc in WINDOWS {
            let fx = common::Fixture::new(name, Some(n_pc), 4);
            g.bench_function(BenchmarkId::new("npc", n_pc), |b| b.iter_custom(|i| fx.time_updates(i)));
        }
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_millis(800));
    targets = window
}
criterion_main!(benches);
