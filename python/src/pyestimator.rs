//! Estimators written in Python, inside the Rust closed loop and the replay.
//!
//! A Python estimator is any object with `update(observation)`. Each sample it gets a
//! dict with the same content as the Rust [`Observation`]: `sample`, `time`, `features`
//! (a list with `(x, y)` centred pixels or `None` per point), `odometry`
//! (`{"position": [x, y, z], "rotation": 3x3 nested list}`, `H_O/C`), `screw`
//! (`[vx, vy, vz, wx, wy, wz]`) and `focal` (the believed focal length, px). It returns
//! `None` (no estimate for any point) or one item per point: a depth (float, m), a
//! `(depth, variance)` pair, `None`, or a status name (`"too_few_frames"`,
//! `"degenerate_motion"`, `"solver_failure"`, `"rejected"`, `"not_measured"`).
//!
//! Bad returns are handled as the Rust driver handles bad depths: a list of the wrong
//! length or an item that is not one of the above makes every point of that sample (or
//! that item) `Invalid`; a NaN, infinite or non-positive depth becomes `Invalid` in the
//! driver. Either way it is counted and never reaches `L`. An exception raised by
//! `update` ends the run and is re-raised to the caller, with the sample index added.

use std::sync::Mutex;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use vsloss_core::estimator::{DepthEstimate, DepthEstimator, EstimatorContext, NoEstimate, Observation};
use vsloss_estimators::{EstimatorError, Registration, Registry};

use crate::convert::toml_to_py;
use crate::interrupt::{fail, Interruptible};

/// A Python object driven as a [`DepthEstimator`].
pub struct PyEstimator {
    object: Py<PyAny>,
    name: String,
    focal: f64,
}

impl PyEstimator {
    /// Wraps `object`; its `name` attribute, if any, names it.
    pub fn new(py: Python<'_>, object: Py<PyAny>, fallback_name: &str, focal: f64) -> Self {
        let name = object
            .bind(py)
            .getattr("name")
            .ok()
            .and_then(|n| n.extract::<String>().ok())
            .unwrap_or_else(|| fallback_name.to_string());
        PyEstimator { object, name, focal }
    }
}

fn status(name: &str) -> Option<NoEstimate> {
    [
        NoEstimate::NotMeasured,
        NoEstimate::TooFewFrames,
        NoEstimate::DegenerateMotion,
        NoEstimate::SolverFailure,
        NoEstimate::Invalid,
        NoEstimate::Rejected,
    ]
    .into_iter()
    .find(|s| s.as_str() == name)
}

fn item_estimate(item: &Bound<'_, PyAny>, measured: bool) -> DepthEstimate {
    let missing = if measured { NoEstimate::Rejected } else { NoEstimate::NotMeasured };
    if item.is_none() {
        return DepthEstimate::Missing(missing);
    }
    if let Ok(s) = item.cast::<PyString>() {
        return s
            .to_str()
            .ok()
            .and_then(status)
            .map_or(DepthEstimate::Missing(NoEstimate::Invalid), DepthEstimate::Missing);
    }
    if let Ok(depth) = item.extract::<f64>() {
        return DepthEstimate::Valid { depth, variance: None };
    }
    if let Ok((depth, variance)) = item.extract::<(f64, Option<f64>)>() {
        return DepthEstimate::Valid { depth, variance };
    }
    DepthEstimate::Missing(NoEstimate::Invalid)
}

fn observation_dict<'py>(py: Python<'py>, obs: &Observation<'_>, focal: f64) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("sample", obs.sample)?;
    d.set_item("time", obs.time)?;
    let features = PyList::empty(py);
    for f in obs.features {
        match f {
            Some(p) => features.append(PyTuple::new(py, [p.x, p.y])?)?,
            None => features.append(py.None())?,
        }
    }
    d.set_item("features", features)?;
    let odo = PyDict::new(py);
    let r = &obs.odometry.rotation;
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect();
    odo.set_item("rotation", rows)?;
    let t = &obs.odometry.translation;
    odo.set_item("position", [t.x, t.y, t.z])?;
    d.set_item("odometry", odo)?;
    d.set_item("screw", obs.screw.as_slice().to_vec())?;
    d.set_item("focal", focal)?;
    Ok(d)
}

impl DepthEstimator for PyEstimator {
    fn name(&self) -> &str {
        &self.name
    }

    fn update(&mut self, obs: &Observation<'_>, out: &mut [DepthEstimate]) {
        let result = Python::attach(|py| -> PyResult<()> {
            py.check_signals()?;
            let d = observation_dict(py, obs, self.focal)?;
            let r = self.object.bind(py).call_method1("update", (d,)).map_err(|e| {
                let msg = format!("Python estimator `{}` raised at sample {}: {e}", self.name, obs.sample);
                let new = PyErr::new::<pyo3::exceptions::PyRuntimeError, _>(msg);
                new.set_cause(py, Some(e));
                new
            })?;
            if r.is_none() {
                for (o, f) in out.iter_mut().zip(obs.features) {
                    *o = DepthEstimate::Missing(if f.is_some() {
                        NoEstimate::Rejected
                    } else {
                        NoEstimate::NotMeasured
                    });
                }
                return Ok(());
            }
            let items: Option<Vec<Bound<'_, PyAny>>> =
                r.try_iter().ok().and_then(|it| it.collect::<PyResult<Vec<_>>>().ok());
            match items {
                Some(items) if items.len() == out.len() => {
                    for ((o, item), f) in out.iter_mut().zip(&items).zip(obs.features) {
                        *o = item_estimate(item, f.is_some());
                    }
                }
                _ => out.fill(DepthEstimate::Missing(NoEstimate::Invalid)),
            }
            Ok(())
        });
        if let Err(e) = result {
            fail(e);
        }
    }
}

/// Python estimator factories registered by name: `factory(params, context)`.
static FACTORIES: Mutex<Vec<(&'static str, Py<PyAny>)>> = Mutex::new(Vec::new());

/// At most this many Python estimators can be registered (each name takes a constructor
/// slot for the registry, whose constructors are plain functions).
pub const MAX_PYTHON_ESTIMATORS: usize = 32;

fn context_dict<'py>(py: Python<'py>, ctx: &EstimatorContext) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("n_points", ctx.n_points)?;
    d.set_item("sampling_period", ctx.sampling_period)?;
    d.set_item("focal", ctx.focal)?;
    d.set_item("pixel_sigma", ctx.pixel_sigma)?;
    d.set_item("odometry_sigma", ctx.odometry_sigma)?;
    d.set_item("desired_depths", ctx.desired_depths.clone())?;
    Ok(d)
}

fn build_slot<const I: usize>(
    params: &toml::Table,
    ctx: &EstimatorContext,
) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    let entry = FACTORIES.lock().ok().and_then(|f| f.get(I).map(|(n, o)| (*n, Python::attach(|py| o.clone_ref(py)))));
    let Some((name, factory)) = entry else {
        return Err(EstimatorError::Config { estimator: format!("python slot {I}"), reason: "not registered".into() });
    };
    let built = Python::attach(|py| -> PyResult<Py<PyAny>> {
        let p = PyDict::new(py);
        for (k, v) in params {
            p.set_item(k, toml_to_py(py, v)?)?;
        }
        Ok(factory.bind(py).call1((p, context_dict(py, ctx)?))?.unbind())
    });
    match built {
        Ok(object) => {
            let est = Python::attach(|py| PyEstimator::new(py, object, name, ctx.focal));
            Ok(Box::new(est))
        }
        Err(e) => {
            Err(EstimatorError::Config { estimator: name.to_string(), reason: format!("the factory raised {e}") })
        }
    }
}

macro_rules! slots {
    ($($i:literal)*) => { [$(build_slot::<$i> as vsloss_estimators::BuildFn),*] };
}

const SLOTS: [vsloss_estimators::BuildFn; MAX_PYTHON_ESTIMATORS] =
    slots!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31);

/// Registers (or replaces) a Python estimator factory under `name`.
pub fn register(name: &str, factory: Py<PyAny>) -> Result<(), String> {
    if Registry::builtin().get(name).is_ok() {
        return Err(format!("`{name}` is a built-in estimator; choose another name"));
    }
    let mut f = FACTORIES.lock().map_err(|_| "the registry lock is poisoned".to_string())?;
    if let Some(slot) = f.iter_mut().find(|(n, _)| *n == name) {
        slot.1 = factory;
        return Ok(());
    }
    if f.len() >= MAX_PYTHON_ESTIMATORS {
        return Err(format!("at most {MAX_PYTHON_ESTIMATORS} Python estimators can be registered"));
    }
    // Registry names are `&'static str`: a registered name lives as long as the process.
    f.push((Box::leak(name.to_string().into_boxed_str()), factory));
    Ok(())
}

/// The names of the registered Python estimators.
pub fn registered() -> Vec<&'static str> {
    FACTORIES.lock().map(|f| f.iter().map(|(n, _)| *n).collect()).unwrap_or_default()
}

fn interruptible_builtin<const I: usize>(
    params: &toml::Table,
    ctx: &EstimatorContext,
) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    let builtin = Registry::builtin();
    let Some(r) = builtin.entries().get(I) else {
        return Err(EstimatorError::Config { estimator: format!("built-in {I}"), reason: "no such estimator".into() });
    };
    Ok(Box::new(Interruptible((r.build)(params, ctx)?)))
}

macro_rules! builtins {
    ($($i:literal)*) => { [$(interruptible_builtin::<$i> as vsloss_estimators::BuildFn),*] };
}

const BUILTIN_SLOTS: [vsloss_estimators::BuildFn; 16] = builtins!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);

/// The registry of the Python API: the built-in estimators, interruptible, and the
/// registered Python estimators.
pub fn registry() -> Registry {
    let mut reg = Registry::builtin();
    let builtin: Vec<Registration> = reg.entries().to_vec();
    for (i, r) in builtin.iter().enumerate().take(BUILTIN_SLOTS.len()) {
        reg.register(Registration { build: BUILTIN_SLOTS[i], ..*r });
    }
    for (i, name) in registered().into_iter().enumerate() {
        reg.register(Registration { name, summary: "estimator written in Python", build: SLOTS[i] });
    }
    reg
}

/// A registration for a Python object passed directly to `simulate` or `replay`: only
/// used to validate the rest of the configuration; the object itself runs.
pub const OBJECT_NAME: &str = "python-object";

fn build_placeholder(_: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    vsloss_estimators::validate_context(OBJECT_NAME, ctx)?;
    Ok(Box::new(Placeholder))
}

struct Placeholder;

impl DepthEstimator for Placeholder {
    fn name(&self) -> &str {
        OBJECT_NAME
    }
    fn update(&mut self, _: &Observation<'_>, out: &mut [DepthEstimate]) {
        out.fill(DepthEstimate::Missing(NoEstimate::Invalid));
    }
}

/// [`registry`] plus the placeholder of a directly passed object.
pub fn registry_with_object() -> Registry {
    let mut reg = registry();
    reg.register(Registration { name: OBJECT_NAME, summary: "a Python object", build: build_placeholder });
    reg
}
