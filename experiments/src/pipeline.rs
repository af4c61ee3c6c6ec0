//! From an experiment file to its outputs: runs, tables, records, figures, manifest.
//!
//! Outputs are staged and committed at the end, each file atomically; a configuration
//! error stops everything before anything is written.

use std::path::{Path, PathBuf};

use vsloss_core::record::{write_csv, RunRecorder};

use crate::config::Experiment;
use crate::engine::{self, RunOptions};
use crate::error::ExperimentError;
use crate::output::{check_manifest, write_atomic, write_manifest};
use crate::render;
use crate::results::{summary_csv, summary_markdown, CaseReport, Collector};

/// Where an experiment writes.
#[derive(Debug, Clone)]
pub struct Destinations {
    /// Tables, records and the manifest.
    pub out_dir: PathBuf,
    /// SVG figures.
    pub figures_dir: PathBuf,
}

/// Options of a pipeline run.
#[derive(Debug, Clone, Copy, Default)]
pub struct PipelineOptions {
    /// Engine options.
    pub run: RunOptions,
    /// Overwrite results of a different configuration.
    pub force: bool,
}

/// What a finished experiment produced.
#[derive(Debug, Clone)]
pub struct ExperimentOutput {
    /// Per-case reports.
    pub reports: Vec<CaseReport>,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Run-0 records of the single-run cases and of the cases drawn by record figures,
    /// `(case index, records)`.
    pub records: Vec<(usize, RunRecorder)>,
}

/// A file-system-safe version of a case name.
pub fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' || c == '=' { c } else { '_' })
        .collect()
}

/// Renders every output of a set of finished reports into memory.
/// `simulated`: run 0's records already taken with the statistics; a recorded case
/// without them (a merge of shards) is simulated here.
fn stage(
    exp: &Experiment,
    dest: &Destinations,
    reports: &[CaseReport],
    mut simulated: Vec<(usize, RunRecorder)>,
) -> Result<Staged, ExperimentError> {
    let mut staged: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let out = &dest.out_dir;
    staged.push((out.join(format!("{}_summary.csv", exp.name)), summary_csv(exp, reports)?.into_bytes()));
    staged.push((out.join(format!("{}_summary.md", exp.name)), summary_markdown(exp, reports, false).into_bytes()));
    staged.push((out.join(format!("{}_timing.md", exp.name)), summary_markdown(exp, reports, true).into_bytes()));
    let mut records: Vec<(usize, RunRecorder)> = Vec::new();
    for i in engine::record_cases(exp) {
        let rec = match simulated.iter().position(|(c, _)| *c == i) {
            Some(at) => simulated.swap_remove(at).1,
            None => engine::record_run(&exp.cases[i], 0)?,
        };
        let mut bytes = Vec::new();
        write_csv(&rec.rows, &mut bytes).map_err(|e| ExperimentError::io(out, e))?;
        staged.push((out.join(format!("{}_records.csv", file_stem(&exp.cases[i].name))), bytes));
        records.push((i, rec));
    }
    for fig in &exp.figures {
        let svg = render::figure(exp, fig, reports, &records)?;
        staged.push((dest.figures_dir.join(fig.file()), svg.into_bytes()));
    }
    Ok(Staged { files: staged, records })
}

/// Outputs rendered in memory, and the records they were drawn from.
struct Staged {
    files: Vec<(PathBuf, Vec<u8>)>,
    records: Vec<(usize, RunRecorder)>,
}

fn commit(
    exp: &Experiment,
    dest: &Destinations,
    series: (PathBuf, Collector),
    staged: Staged,
) -> Result<ExperimentOutput, ExperimentError> {
    let (series_path, collector) = series;
    let collector = collector.into_committed()?;
    let mut files = vec![series_path];
    for (path, bytes) in staged.files {
        write_atomic(&path, &bytes)?;
        files.push(path);
    }
    write_manifest(&dest.out_dir, &exp.name, exp.hash)?;
    Ok(ExperimentOutput { reports: collector.reports, files, records: staged.records })
}

/// Checks the manifest, streams the cases that `fill` produces into the series CSV, then
/// stages and commits every other output.
fn produce(
    exp: &Experiment,
    dest: &Destinations,
    options: PipelineOptions,
    fill: impl FnOnce(&mut Collector) -> Result<Vec<(usize, RunRecorder)>, ExperimentError>,
) -> Result<ExperimentOutput, ExperimentError> {
    check_manifest(&dest.out_dir, &exp.name, exp.hash, options.force)?;
    let series = dest.out_dir.join(format!("{}_samples.csv", exp.name));
    let mut collector = Collector::new(Some(&series))?;
    let simulated = fill(&mut collector)?;
    let staged = stage(exp, dest, &collector.reports, simulated)?;
    commit(exp, dest, (series, collector), staged)
}

/// Runs an experiment and writes all its outputs.
pub fn run(
    exp: &Experiment,
    dest: &Destinations,
    options: PipelineOptions,
) -> Result<ExperimentOutput, ExperimentError> {
    produce(exp, dest, options, |c| engine::run_experiment(exp, options.run, c))
}

/// Merges shard files of an experiment and writes its outputs.
pub fn merge(
    exp: &Experiment,
    shards: &[PathBuf],
    dest: &Destinations,
    options: PipelineOptions,
) -> Result<ExperimentOutput, ExperimentError> {
    produce(exp, dest, options, |c| engine::merge_shards(exp, shards, c).map(|()| Vec::new()))
}

/// Resolves a shipped experiment file: relative to the current directory, else to the
/// repository this binary was built from.
pub fn shipped(name: &str) -> PathBuf {
    let local = Path::new("experiments").join(name);
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}
