//! The binding's two exceptions, as a caller needs them (the core's
//! `ConfigError` and `SimError`): `ScenarioError(ValueError)` for a refused
//! configuration, with `.key` (the dotted scenario key) and `.problem`; and
//! `SimulationError(RuntimeError)` for a run that failed, with `.time`.
//! Every `ScenarioError`, the Python package's included, is made by
//! [`scenario_error`].

use delaytrack_core as core;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    _core,
    ScenarioError,
    PyValueError,
    "A scenario value was refused: `.key` names the dotted scenario key (or the file), `.problem` says why; the message is `key: problem`."
);
pyo3::create_exception!(
    _core,
    SimulationError,
    PyRuntimeError,
    "A well-formed run failed (the closed loop diverged); `.time` is when, in seconds."
);

/// The `ScenarioError` for `key` with its attributes set.
pub(crate) fn scenario_error(py: Python<'_>, key: &str, problem: &str) -> PyErr {
    // A key a document made up, control characters escaped (one line).
    let key = core::error::shown_key(key);
    let err = ScenarioError::new_err(format!("{key}: {problem}"));
    let value = err.value(py);
    // Setting an attribute on a fresh exception instance cannot fail short
    // of memory exhaustion; if it does, that error is the one raised.
    if let Err(e) = value.setattr("key", key).and_then(|_| value.setattr("problem", problem)) {
        return e;
    }
    err
}

/// A core `ConfigError` as a `ScenarioError`.
pub(crate) fn config_error(py: Python<'_>, e: core::ConfigError) -> PyErr {
    scenario_error(py, &e.key, &e.problem)
}

/// `r`, its `ConfigError` as a `ScenarioError`.
pub(crate) fn cfg<T>(py: Python<'_>, r: Result<T, core::ConfigError>) -> PyResult<T> {
    r.map_err(|e| config_error(py, e))
}

/// A core `SimError` as the matching exception.
pub(crate) fn sim_error(py: Python<'_>, e: core::SimError) -> PyErr {
    match e {
        core::SimError::Config(c) => config_error(py, c),
        core::SimError::Diverged { time } => {
            let err = SimulationError::new_err(e.to_string());
            if let Err(set) = err.value(py).setattr("time", time) {
                return set;
            }
            err
        }
    }
}

/// `scenario_error(key, problem)`: the `ScenarioError` for a refused value,
/// for the Python package's own refusals (files, sweep specs).
#[pyfunction(name = "scenario_error")]
fn make_scenario_error(py: Python<'_>, key: &str, problem: &str) -> Py<PyAny> {
    scenario_error(py, key, problem).into_value(py).into_any()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // Named by the module Python imports them from, so that they pickle
    // (a Dask worker's refusal reaches the client as the same class).
    for ty in [py.get_type::<ScenarioError>(), py.get_type::<SimulationError>()] {
        ty.setattr("__module__", "delaytrack._core")?;
        m.add(ty.name()?, ty)?;
    }
    m.add_function(wrap_pyfunction!(make_scenario_error, m)?)?;
    Ok(())
}
