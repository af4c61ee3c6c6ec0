//! `vsloss._vsloss`: the compiled half of the `vsloss` Python package.
//!
//! The Python half (`python/vsloss/__init__.py`) turns the tidy CSV text returned here into
//! dicts of numpy arrays, so the arrays carry exactly the columns and values of the files
//! the command-line program writes. Configuration dicts are converted to TOML and go
//! through the experiment-file parser: the same checks and error messages as the CLI.

use std::path::{Path, PathBuf};

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vsloss_core::record::{write_csv, RunRecorder};
use vsloss_core::{DepthEstimator, Observer, RunSpec};
use vsloss_estimators::Registry;
use vsloss_experiments::config::{self, Experiment};
use vsloss_experiments::engine::{self, RunOptions};
use vsloss_experiments::error::ExperimentError;
use vsloss_experiments::pipeline::{self, Destinations, PipelineOptions};
use vsloss_experiments::replay::{self, ReplayEstimator, ReplayPlan};
use vsloss_experiments::results::{self, Collector};

mod convert;
mod interrupt;
mod pyestimator;

use convert::{dict_to_table, toml_to_py};
use interrupt::run_detached;
use pyestimator::{registry, registry_with_object, PyEstimator, OBJECT_NAME};

create_exception!(_vsloss, ConfigError, PyValueError, "A configuration or log error, located as file:line:column.");

fn to_py_err(e: ExperimentError) -> PyErr {
    if e.is_input_error() || matches!(e, ExperimentError::Estimator { .. }) {
        ConfigError::new_err(e.to_string())
    } else {
        PyRuntimeError::new_err(e.to_string())
    }
}

/// The one place that runs a closed-loop simulation.
fn run_simulation(
    spec: &RunSpec,
    estimator: &mut dyn DepthEstimator,
    observer: &mut dyn Observer,
) -> Result<vsloss_core::RunOutcome, vsloss_core::CoreError> {
    vsloss_core::simulate(spec, estimator, observer)
}

/// The default parameters of an estimator, as its config struct serializes them.
fn parameter_defaults(name: &str) -> Option<toml::Table> {
    use vsloss_estimators::*;
    fn table<T: serde::Serialize>(t: T) -> Option<toml::Table> {
        toml::Table::try_from(t).ok()
    }
    match name {
        paper_eq24::NAME => table(paper_eq24::PaperEq24Config::default()),
        exact_ls::NAME => table(exact_ls::ExactLsConfig::default()),
        focal_refinement::NAME => table(focal_refinement::FocalRefinementConfig::default()),
        argmin_ls::NAME => table(argmin_ls::ArgminLsConfig::default()),
        robust_huber::NAME => table(robust_huber::RobustHuberConfig::default()),
        kalman::NAME => table(kalman::KalmanConfig::default()),
        corke_flow::NAME => table(corke_flow::CorkeFlowConfig::default()),
        active_sfm::NAME => table(active_sfm::ActiveSfmConfig::default()),
        _ => None,
    }
}

/// The registered estimators: name, summary, default parameters, and whether it is
/// written in Python.
#[pyfunction]
fn estimators(py: Python<'_>) -> PyResult<Py<PyList>> {
    let out = PyList::empty(py);
    let python = pyestimator::registered();
    for r in registry().entries() {
        let d = PyDict::new(py);
        d.set_item("name", r.name)?;
        d.set_item("summary", r.summary)?;
        let params = PyDict::new(py);
        for (k, v) in parameter_defaults(r.name).unwrap_or_default() {
            params.set_item(k, toml_to_py(py, &v)?)?;
        }
        d.set_item("params", params)?;
        d.set_item("python", python.contains(&r.name))?;
        out.append(d)?;
    }
    Ok(out.unbind())
}

/// Registers a Python estimator: `factory(params: dict, context: dict)` returns an object
/// with `update(observation)`.
#[pyfunction]
fn register_estimator(name: &str, factory: Py<PyAny>) -> PyResult<()> {
    pyestimator::register(name, factory).map_err(PyValueError::new_err)
}

/// An experiment from a path, or from TOML text when `source` is not a file.
fn load_experiment(source: &str, reg: &Registry) -> Result<Experiment, ExperimentError> {
    let path = Path::new(source);
    if !source.contains('\n') && path.exists() {
        Ok(config::load(path, reg)?)
    } else if source.contains('\n') || source.contains('=') {
        Ok(config::parse(Path::new("<text>"), source, reg)?)
    } else {
        Err(ExperimentError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such experiment file"),
        })
    }
}

/// A finished experiment: reports, files written, run-0 records `(case, records)`.
type Finished = (Vec<results::CaseReport>, Vec<PathBuf>, Vec<(usize, RunRecorder)>);

/// Runs an experiment; returns `{name, summary_csv, series_csv: {case: text},
/// records_csv: {case: text}, files}`.
#[pyfunction]
#[pyo3(signature = (source, out=None, threads=None, progress=true, force=false))]
fn run_experiment(
    py: Python<'_>,
    source: &str,
    out: Option<PathBuf>,
    threads: Option<usize>,
    progress: bool,
    force: bool,
) -> PyResult<Py<PyDict>> {
    let reg = registry();
    let exp = py.detach(|| load_experiment(source, &reg)).map_err(to_py_err)?;
    let run_opts = RunOptions { quiet: !progress };
    let pool = match threads {
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} threads: {e}")))?,
        ),
        None => None,
    };
    let exp_ref = &exp;
    let reg_ref = &reg;
    let work = move || -> Result<Finished, ExperimentError> {
        match out {
            Some(dir) => {
                let dest = Destinations { figures_dir: dir.clone(), out_dir: dir };
                let o = pipeline::run(exp_ref, reg_ref, &dest, PipelineOptions { run: run_opts, force })?;
                Ok((o.reports, o.files, o.records))
            }
            None => {
                let mut collector = Collector::new(None)?;
                engine::run_experiment(exp_ref, reg_ref, run_opts, &mut collector)?;
                let mut records = Vec::new();
                for (i, c) in exp_ref.cases.iter().enumerate().filter(|(_, c)| c.runs == 1) {
                    records.push((i, engine::record_run(c, reg_ref, 0)?));
                }
                Ok((collector.reports, Vec::new(), records))
            }
        }
    };
    let result = run_detached(py, move || match &pool {
        Some(p) => p.install(work),
        None => work(),
    })?;
    let (reports, files, records) = result.map_err(to_py_err)?;
    let d = PyDict::new(py);
    d.set_item("name", &exp.name)?;
    d.set_item("summary_csv", results::summary_csv(&exp, &reports))?;
    let series = PyDict::new(py);
    for r in &reports {
        let mut bytes = Vec::new();
        results::write_series(&mut bytes, r).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let text = format!("{}\n{}", results::SERIES_HEADER, String::from_utf8_lossy(&bytes));
        series.set_item(&r.name, text)?;
    }
    d.set_item("series_csv", series)?;
    let recs = PyDict::new(py);
    for (i, rec) in &records {
        recs.set_item(&exp.cases[*i].name, records_text(rec)?)?;
    }
    d.set_item("records_csv", recs)?;
    d.set_item("files", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>())?;
    Ok(d.unbind())
}

fn records_text(rec: &RunRecorder) -> PyResult<String> {
    let mut bytes = Vec::new();
    write_csv(&rec.rows, &mut bytes).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The one-case experiment of `simulate`: its spec and estimator choice, checked by the
/// experiment parser.
fn single_run_case(
    py: Python<'_>,
    config: &Bound<'_, PyDict>,
    seed: u64,
    object: bool,
) -> PyResult<(config::Case, Registry)> {
    let mut base = dict_to_table(config, "")?;
    if object {
        let mut t = toml::Table::new();
        t.insert("name".into(), toml::Value::String(OBJECT_NAME.into()));
        base.insert("estimator".into(), toml::Value::Table(t));
    }
    let mut doc = toml::Table::new();
    doc.insert("name".into(), toml::Value::String("simulate".into()));
    doc.insert("seed".into(), toml::Value::Integer(seed as i64));
    doc.insert("runs".into(), toml::Value::Integer(1));
    doc.insert("base".into(), toml::Value::Table(base));
    let text = toml::to_string(&doc).map_err(|e| ConfigError::new_err(e.to_string()))?;
    let reg = if object { registry_with_object() } else { registry() };
    let exp = py.detach(|| config::parse(Path::new("<simulate>"), &text, &reg)).map_err(|e| {
        // The text is generated: name the key as the caller wrote it, without a location.
        let key = e.key.strip_prefix("base.").unwrap_or(&e.key);
        ConfigError::new_err(format!("simulate: `{key}`: {}", e.reason))
    })?;
    let case = exp.cases.into_iter().next().ok_or_else(|| ConfigError::new_err("no case"))?;
    Ok((case, reg))
}

/// The estimator of a run: a Python object, or the registered one named by the case.
fn build_run_estimator(
    py: Python<'_>,
    case: &config::Case,
    reg: &Registry,
    spec: &RunSpec,
    object: Option<Py<PyAny>>,
) -> PyResult<Box<dyn DepthEstimator>> {
    let ctx = spec.estimator_context().map_err(|e| ConfigError::new_err(e.to_string()))?;
    match object {
        Some(o) => Ok(Box::new(PyEstimator::new(py, o, OBJECT_NAME, ctx.focal))),
        None => {
            let e = ReplayEstimator {
                name: case.estimator.name.clone(),
                params: case.estimator.params.clone(),
                label: case.label.clone(),
            };
            py.detach(|| replay::build_estimator(reg, &e, &ctx)).map_err(|e| ConfigError::new_err(e.to_string()))
        }
    }
}

/// One closed-loop run: `config` holds `scenario`, `sensors`, `losses` and, unless
/// `object` is given, `estimator` (`{"name": ..., params}`). Returns the records CSV and
/// the outcome as JSON.
#[pyfunction]
#[pyo3(signature = (config, seed=0, run=0, object=None, log=false))]
fn _simulate(
    py: Python<'_>,
    config: &Bound<'_, PyDict>,
    seed: u64,
    run: u64,
    object: Option<Py<PyAny>>,
    log: bool,
) -> PyResult<(String, String)> {
    let (case, reg) = single_run_case(py, config, seed, object.is_some())?;
    let spec = RunSpec { run, ..case.spec.clone() };
    let mut est = build_run_estimator(py, &case, &reg, &spec, object)?;
    if log {
        let text = run_detached(py, || vsloss_experiments::log::export(&spec, est.as_mut()))?
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        return Ok((text, String::new()));
    }
    let (outcome, rec) = run_detached(py, || {
        let mut rec = RunRecorder::default();
        run_simulation(&spec, est.as_mut(), &mut rec).map(|o| (o, rec))
    })?
    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let json = serde_json::to_string(&outcome).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok((records_text(&rec)?, json))
}

/// Replays one log (a path, or log text when `is_text`) with an estimator dict
/// (`{"name": ..., params}`) or a Python object. Returns the estimates and summary CSV.
#[pyfunction]
#[pyo3(signature = (source, is_text, estimator=None, object=None))]
fn _replay(
    py: Python<'_>,
    source: &str,
    is_text: bool,
    estimator: Option<&Bound<'_, PyDict>>,
    object: Option<Py<PyAny>>,
) -> PyResult<(String, String)> {
    let log = if is_text {
        vsloss_experiments::log::parse(Path::new("<arrays>"), source)
    } else {
        vsloss_experiments::log::read(Path::new(source))
    }
    .map_err(|e| ConfigError::new_err(e.to_string()))?;
    let ctx = log.estimator_context();
    let reg = registry();
    let (spec, mut est): (ReplayEstimator, Box<dyn DepthEstimator>) = match (object, estimator) {
        (Some(o), _) => {
            let est = PyEstimator::new(py, o, OBJECT_NAME, ctx.focal);
            let name = est.name().to_string();
            (ReplayEstimator { name: name.clone(), params: toml::Table::new(), label: name }, Box::new(est))
        }
        (None, Some(d)) => {
            let mut params = dict_to_table(d, "estimator")?;
            let name = match params.remove("name") {
                Some(toml::Value::String(s)) => s,
                _ => return Err(ConfigError::new_err("estimator: `name` (a string) is required")),
            };
            let label = match params.remove("label") {
                Some(toml::Value::String(s)) => s,
                _ => name.clone(),
            };
            let spec = ReplayEstimator { name, params, label };
            let est = replay::build_estimator(&reg, &spec, &ctx).map_err(|e| ConfigError::new_err(e.to_string()))?;
            (spec, est)
        }
        (None, None) => return Err(ConfigError::new_err("replay needs an estimator")),
    };
    let estimates = run_detached(py, || replay::replay_estimates(&log, est.as_mut(), &mut || false))?
        .ok_or_else(|| PyRuntimeError::new_err("replay interrupted"))?;
    let summary = replay::summarise(&log, &estimates);
    let run = replay::ReplayRun { label: spec.label.clone(), estimator: spec.name.clone(), estimates, summary };
    let plan = ReplayPlan { name: "replay".into(), logs: vec![log], estimators: vec![spec] };
    let runs = vec![vec![run]];
    Ok((replay::estimates_csv(&plan, &runs), replay::summary_csv(&plan, &runs)))
}

#[pymodule]
fn _vsloss(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ConfigError", m.py().get_type::<ConfigError>())?;
    m.add_function(wrap_pyfunction!(estimators, m)?)?;
    m.add_function(wrap_pyfunction!(register_estimator, m)?)?;
    m.add_function(wrap_pyfunction!(run_experiment, m)?)?;
    m.add_function(wrap_pyfunction!(_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(_replay, m)?)?;
    Ok(())
}
