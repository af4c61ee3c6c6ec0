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

use std::sync::{Arc, Mutex};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use vsloss_core::estimator::{DepthEstimate, DepthEstimator, EstimatorContext, NoEstimate, Observation};
use vsloss_estimators::{BuildEstimator, CheckedSpec, EstimatorError, Registration, Registry};

use crate::convert::json_to_py;
use crate::interrupt::fail;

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

/// A registered Python estimator factory, `factory(params, context)`.
struct Factory {
    name: &'static str,
    factory: Arc<Py<PyAny>>,
}

/// The Python estimators registered by name, in registration order.
static FACTORIES: Mutex<Vec<Factory>> = Mutex::new(Vec::new());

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

/// The checked spec of a registered Python estimator: the factory and the parameters it
/// is called with for every run. Checking the parameters is the factory's business: it
/// runs once when an experiment is loaded (the registry builds every case once), so a
/// factory that raises is a load error.
struct FactorySpec {
    name: &'static str,
    factory: Arc<Py<PyAny>>,
    params: serde_json::Value,
}

impl std::fmt::Debug for FactorySpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FactorySpec").field("name", &self.name).field("params", &self.params).finish()
    }
}

impl BuildEstimator for FactorySpec {
    fn name(&self) -> &'static str {
        self.name
    }

    fn build(&self, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
        vsloss_estimators::validate_context(self.name, ctx)?;
        Python::attach(|py| -> PyResult<PyEstimator> {
            let object = self.factory.bind(py).call1((json_to_py(py, &self.params)?, context_dict(py, ctx)?))?;
            Ok(PyEstimator::new(py, object.unbind(), self.name, ctx.focal))
        })
        .map(|e| Box::new(e) as Box<dyn DepthEstimator>)
        .map_err(|e| EstimatorError::Config {
            estimator: self.name.to_string(),
            key: String::new(),
            reason: format!("the factory raised {e}"),
        })
    }

    fn window_size(&self) -> Option<usize> {
        None
    }
}

/// Registers (or replaces) a Python estimator factory under `name`.
pub fn register(name: &str, factory: Py<PyAny>) -> Result<(), String> {
    if Registry::builtin().get(name).is_ok() || name == OBJECT_NAME {
        return Err(format!("`{name}` is taken by a built-in estimator; choose another name"));
    }
    let mut f = FACTORIES.lock().map_err(|_| "the registry lock is poisoned".to_string())?;
    let factory = Arc::new(factory);
    if let Some(entry) = f.iter_mut().find(|e| e.name == name) {
        entry.factory = factory;
        return Ok(());
    }
    // Registry names are `&'static str`: each distinct registered name lives as long as
    // the process (re-registering a name reuses it).
    f.push(Factory { name: Box::leak(name.to_string().into_boxed_str()), factory });
    Ok(())
}

/// The names of the registered Python estimators.
pub fn registered() -> Vec<&'static str> {
    FACTORIES.lock().map(|f| f.iter().map(|e| e.name).collect()).unwrap_or_default()
}

/// The registry of the Python API: the built-in estimators and the registered Python
/// ones. Its specs are wrapped by [`crate::interrupt::interruptible`] where they are run.
pub fn registry() -> Registry {
    let mut reg = Registry::builtin();
    let factories: Vec<(&'static str, Arc<Py<PyAny>>)> =
        FACTORIES.lock().map(|f| f.iter().map(|e| (e.name, e.factory.clone())).collect()).unwrap_or_default();
    for (name, factory) in factories {
        reg.add(Registration::custom(name, "estimator written in Python", move |params: serde_json::Value| {
            Ok(Arc::new(FactorySpec { name, factory: factory.clone(), params }) as CheckedSpec)
        }));
    }
    reg
}

/// The name under which a Python object passed directly to `simulate` or `replay` runs.
pub const OBJECT_NAME: &str = "python-object";

/// The spec of a Python object passed directly: every build drives that same object.
struct ObjectSpec(Arc<Py<PyAny>>);

impl std::fmt::Debug for ObjectSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(OBJECT_NAME)
    }
}

impl BuildEstimator for ObjectSpec {
    fn name(&self) -> &'static str {
        OBJECT_NAME
    }

    fn build(&self, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
        vsloss_estimators::validate_context(OBJECT_NAME, ctx)?;
        Ok(Box::new(Python::attach(|py| PyEstimator::new(py, self.0.clone_ref(py), OBJECT_NAME, ctx.focal))))
    }

    fn window_size(&self) -> Option<usize> {
        None
    }
}

/// The checked spec of a directly passed Python object.
pub fn object_spec(object: Py<PyAny>) -> CheckedSpec {
    Arc::new(ObjectSpec(Arc::new(object)))
}

/// [`registry`] plus the directly passed `object` under [`OBJECT_NAME`] (it takes no
/// parameters).
pub fn registry_with_object(object: Py<PyAny>) -> Registry {
    let mut reg = registry();
    let spec = object_spec(object);
    reg.add(Registration::custom(OBJECT_NAME, "a Python object", move |_: serde::de::IgnoredAny| Ok(spec.clone())));
    reg
}
