//! Adding an estimator to vsloss from outside the workbench: one file
//! (`temporal_median.rs`) and one registration call; every experiment, table and figure
//! then works with it.
//!
//! `cargo run --release --example custom_estimator -- experiments/examples/custom_estimator.toml`

mod temporal_median;

use std::path::PathBuf;

use vsloss_estimators::Registry;
use vsloss_experiments::config;
use vsloss_experiments::pipeline::{self, Destinations, PipelineOptions};

fn main() -> anyhow::Result<()> {
    let file = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("experiments/examples/custom_estimator.toml"));
    let mut registry = Registry::builtin();
    registry.register::<temporal_median::TemporalMedianConfig>();
    let exp = config::load(&file, &registry)?;
    let out = PathBuf::from("results").join(&exp.name);
    let dest = Destinations { out_dir: out.clone(), figures_dir: out };
    let output = pipeline::run(&exp, &dest, PipelineOptions::default())?;
    print!("{}", vsloss_experiments::results::summary_markdown(&exp, &output.reports, false));
    Ok(())
}
