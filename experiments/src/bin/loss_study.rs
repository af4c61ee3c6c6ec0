//! The loss-management study ([`vsloss_experiments::loss_study`]): runs every setting on
//! the paper's single-loss case and writes `results/loss_study/runs.csv` (one row per run
//! and horizon) and `figures/loss_study.md` (the end-state fractions).
//!
//! ```text
//! cargo run --release -p vsloss-experiments --bin loss_study -- [--runs N] [--out DIR]
//! ```

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vsloss_estimators::Registry;
use vsloss_experiments::loss_study::{fractions, fractions_markdown, run_setting, runs_csv, settings};
use vsloss_experiments::output::write_atomic;

/// The paper experiment's seed, so run `r` has the noise of the paper's run `r`.
const SEED: u64 = 20100503;

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let (mut runs, mut out) = (100u64, root.join("results/loss_study"));
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--runs" => runs = args.next().context("--runs needs a number")?.parse().context("--runs")?,
            "--out" => out = PathBuf::from(args.next().context("--out needs a directory")?),
            other => bail!("unknown argument `{other}` (use --runs N, --out DIR)"),
        }
    }
    let registry = Registry::builtin();
    let settings = settings();
    let mut rows = Vec::new();
    for s in &settings {
        rows.extend(run_setting(&registry, s, SEED, runs)?);
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("runs.csv"), &runs_csv(&rows)?)?;
    let table = fractions_markdown(&fractions(&rows), &settings);
    let md = format!(
        "# Loss study: end states of the single-loss case\n\n{runs} runs per setting, 2 px, 5 % odometry, one loss [5, 6.5) s of task time, \
         seed {SEED}; each run lasts 40 s of task time and is judged at 20 and 40 s. End states are defined in \
         `vsloss_experiments::loss_study`.\n\n{table}"
    );
    write_atomic(&root.join("figures/loss_study.md"), md.as_bytes())?;
    print!("{table}");
    Ok(())
}
