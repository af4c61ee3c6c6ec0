//! The loss-management study ([`vsloss_experiments::loss_study`]): runs every setting on
//! the paper's single-loss case and writes `results/loss_study/runs.csv` (one row per run
//! and horizon), `figures/loss_study.md` (the end-state fractions, the initialisation
//! comparison and the findings) and the figures `figures/loss_study_*.svg`.
//!
//! ```text
//! cargo run --release -p vsloss-experiments --bin loss_study -- [--runs N] [--out DIR]
//! ```

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vsloss_estimators::Registry;
use vsloss_experiments::error::ExperimentError;
use vsloss_experiments::figures::{check_svg, FigureError};
use vsloss_experiments::loss_study::figures::{
    cdf_figure, diagnostics_figure, initialisation_figure, InitialisationRuns,
};
use vsloss_experiments::loss_study::{
    findings_markdown, fractions, fractions_markdown, initialisation_markdown, run_setting, runs_csv, settings,
    trace_run, EndState, RunRow, Setting, SettingRuns, HORIZONS, INITIALISATION_SETTINGS,
};
use vsloss_experiments::output::write_atomic;

/// The paper experiment's seed, so run `r` has the noise of the paper's run `r`.
const SEED: u64 = 20100503;

/// The settings of the CDF figure, with their legend labels: one per estimator and per
/// depth-in-`L` setting, on the Fig. 5 loss without a phase, and the gated estimate without
/// the loss for reference.
const CDF_SETTINGS: [(&str, &str); 8] = [
    ("eq24-printed", "eq. 24 as printed"),
    ("eq24-gated", "eq. 24, 2 % gate (Fig. 5)"),
    ("eq24-gated-no-loss", "eq. 24, 2 % gate, no loss"),
    ("eq24-adaptive", "paper-eq24-adaptive"),
    ("paper-pc", "paper-pc"),
    ("kalman", "kalman"),
    ("eq24-gated-desired", "eq. 24 gated, Z* in L"),
    ("eq24-gated-true", "eq. 24 gated, true z in L"),
];

/// A rendered figure that passed [`check_svg`], written only once every output is ready.
fn checked_figure(name: &str, svg: Result<String, FigureError>) -> Result<(String, String)> {
    let file = format!("figures/{name}");
    let svg = svg.map_err(|e| ExperimentError::Figure { file: file.clone(), reason: e.to_string() })?;
    check_svg(&svg).map_err(|reason| ExperimentError::Figure { file: file.clone(), reason })?;
    Ok((file, svg))
}

/// The example of `state`: the first run in that end state, at 20 s before 40 s, in the
/// Fig. 5 setting before the others with a loss.
fn example(all: &[(Setting, SettingRuns)], state: EndState) -> Option<(&Setting, &RunRow)> {
    let with_loss = all.iter().filter(|(s, _)| s.loss.is_some());
    let (fig5, others): (Vec<_>, Vec<_>) = with_loss.partition(|(s, _)| s.name == "eq24-gated");
    HORIZONS.iter().find_map(|&h| {
        fig5.iter().chain(&others).find_map(|(s, r)| {
            r.rows.iter().find(|row| row.horizon_s == h && row.end_state == state.as_str()).map(|row| (s, row))
        })
    })
}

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
    if runs == 0 {
        bail!("--runs must be at least 1");
    }
    let registry = Registry::builtin();
    let settings = settings();
    let mut all = Vec::new();
    for s in &settings {
        all.push((s.clone(), run_setting(&registry, s, SEED, runs)?));
    }
    let rows: Vec<RunRow> = all.iter().flat_map(|(_, r)| r.rows.iter().cloned()).collect();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("runs.csv"), &runs_csv(&rows)?)?;
    let fr = fractions(&rows);

    // One diagnostics figure per end state that occurs; stale ones of states that no
    // longer occur are removed once the new outputs are written.
    let mut figures = Vec::new();
    let mut stale = Vec::new();
    let mut examples = String::from("## Diagnostics against time: one recorded run per end state\n\n");
    for state in EndState::ALL {
        let name = format!("loss_study_diagnostics_{}.svg", state.as_str());
        let Some((setting, row)) = example(&all, state) else {
            stale.push(root.join("figures").join(&name));
            continue;
        };
        let other = all
            .iter()
            .find(|(s, _)| s.name == setting.name)
            .and_then(|(_, r)| r.rows.iter().find(|o| o.run == row.run && o.horizon_s != row.horizon_s))
            .map_or("-", |o| o.end_state);
        let trace = trace_run(&registry, setting, SEED, row.run)?;
        let heading = format!(
            "{} at {} s ({} at the other horizon): {}, seed {SEED}, run {}",
            state.as_str(),
            row.horizon_s,
            other,
            setting.label,
            row.run
        );
        figures.push(checked_figure(&name, diagnostics_figure(&trace, &heading))?);
        examples.push_str(&format!(
            "- [`{name}`]({name}): **{}** at {} s ({other} at the other horizon): {}, seed {SEED}, run {}; final \
             error {}, smallest real part at the goal {}.\n",
            state.as_str(),
            row.horizon_s,
            setting.label,
            row.run,
            if row.final_error_px.is_finite() {
                format!("{:.2} px", row.final_error_px)
            } else {
                "none (the run was stopped)".to_string()
            },
            row.goal_eigen_real_min.map_or_else(|| "-".to_string(), |e| format!("{e:.3}")),
        ));
    }

    let cdf: Vec<(&str, &Setting, &SettingRuns)> = CDF_SETTINGS
        .iter()
        .filter_map(|(n, label)| all.iter().find(|(s, _)| s.name == *n).map(|(s, r)| (*label, s, r)))
        .collect();
    figures.push(checked_figure("loss_study_final_error_cdf.svg", cdf_figure(&cdf, runs))?);

    let mut traces = Vec::new();
    for n in INITIALISATION_SETTINGS {
        let (s, _) = all.iter().find(|(s, _)| s.name == n).context("initialisation setting missing")?;
        traces.push(trace_run(&registry, s, SEED, 0)?);
    }
    let cases = INITIALISATION_SETTINGS
        .iter()
        .zip(&traces)
        .filter_map(|(n, t)| all.iter().find(|(s, _)| s.name == *n).map(|(s, r)| (s, r, t)))
        .collect();
    let phase_s = all.iter().find_map(|(s, _)| s.initialisation.map(|p| p.duration)).unwrap_or(0.0);
    let init = initialisation_figure(&InitialisationRuns { cases }, phase_s);
    figures.push(checked_figure("loss_study_initialisation.svg", init)?);

    let table = fractions_markdown(&fr, &settings);
    let md = format!(
        "# Loss study: end states of the single-loss case\n\n{runs} runs per setting, 2 px, 5 % odometry, one loss \
         of 1.5 s ([5, 6.5) s of task time unless marked early), seed {SEED}; each run lasts 40 s of task time and \
         is judged at 20 and 40 s. End states are defined in `vsloss_experiments::loss_study`. \"Median time to \
         1 px\" is the time after which every feature stays within 1 px up to the horizon, over the runs that get \
         there; \"never within 1 px\" counts the others.\n\n{table}\n\
         The distribution of the final error per estimator and depth-in-`L` setting, at both horizons: \
         [`loss_study_final_error_cdf.svg`](loss_study_final_error_cdf.svg) (log x from 0.1 to 1000 px; larger \
         errors are drawn at the right border, and runs that diverged never reach the top).\n\n\
         {examples}\n## The initialisation phase\n\n\
         [`loss_study_initialisation.svg`](loss_study_initialisation.svg): the depth of point 0 in run 0 with and \
         without a 2 s lateral phase at 0.25 or 0.75 m/s, the fraction of runs within 1 px against time since the \
         run's start, and the depth error at the loss onset.\n\n{}\n{}",
        initialisation_markdown(&fr, &settings),
        findings_markdown(&fr, &settings),
    );
    for (file, svg) in &figures {
        write_atomic(&root.join(file), svg.as_bytes())?;
    }
    write_atomic(&root.join("figures/loss_study.md"), md.as_bytes())?;
    for path in stale.iter().filter(|p| p.exists()) {
        std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))?;
    }
    print!("{table}");
    Ok(())
}
