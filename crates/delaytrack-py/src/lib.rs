//! `delaytrack._core`: the Python binding of delaytrack-core.
//!
//! Thin by design: Python builds a plain dict of SI values (see
//! `delaytrack.scenario.Scenario.to_core`), this module turns it into a
//! `delaytrack_core::Scenario`, runs it with the GIL released and returns
//! numpy arrays. Core errors cross as typed Python exceptions:
//! `ScenarioError(ValueError)` (with `.key` and `.problem`) for a refused
//! configuration, `SimulationError(RuntimeError)` (with `.time`) for a run
//! that failed.

mod design;
mod tracker;

use delaytrack_core as core;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pyo3::create_exception!(
    _core,
    ScenarioError,
    PyValueError,
    "A scenario value was refused; `.key` names the scenario key, `.problem` says why."
);
pyo3::create_exception!(
    _core,
    SimulationError,
    PyRuntimeError,
    "A well-formed run failed (the closed loop diverged); `.time` is when, in seconds."
);

fn scenario_error(py: Python<'_>, key: &str, problem: &str) -> PyErr {
    let err = ScenarioError::new_err(format!("{key}: {problem}"));
    let value = err.value(py);
    // Attributes are best effort: the message already carries both.
    let _ = value.setattr("key", key);
    let _ = value.setattr("problem", problem);
    err
}

fn sim_error(py: Python<'_>, e: core::SimError) -> PyErr {
    match e {
        core::SimError::Config(c) => scenario_error(py, &c.key, &c.problem),
        core::SimError::Diverged { time } => {
            let err = SimulationError::new_err(e.to_string());
            let _ = err.value(py).setattr("time", time);
            err
        }
    }
}

/// Reads `key` from the config dict as `T`, or a ScenarioError naming it.
fn get<'py, T>(d: &Bound<'py, PyDict>, key: &str, expected: &str) -> PyResult<T>
where
    T: FromPyObjectOwned<'py>,
{
    let py = d.py();
    let item = d.get_item(key)?.ok_or_else(|| scenario_error(py, key, "is missing"))?;
    item.extract::<T>().map_err(|_| scenario_error(py, key, &format!("must be {expected}")))
}

/// Like [`get`], `None` when the key is absent or None.
fn get_opt<'py, T>(d: &Bound<'py, PyDict>, key: &str, expected: &str) -> PyResult<Option<T>>
where
    T: FromPyObjectOwned<'py>,
{
    match d.get_item(key)? {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(_) => get(d, key, expected).map(Some),
    }
}

fn cfg<T>(py: Python<'_>, r: Result<T, core::ConfigError>) -> PyResult<T> {
    r.map_err(|c| scenario_error(py, &c.key, &c.problem))
}

/// Builds the core scenario from the binding's plain dict.
fn scenario_from_dict(d: &Bound<'_, PyDict>) -> PyResult<core::Scenario> {
    let py = d.py();
    let reference = match get::<String>(d, "reference.kind", "a string")?.as_str() {
        "lemniscate" => core::ReferenceSpec::Lemniscate(core::Lemniscate {
            a: get(d, "reference.A", "a number")?,
            b: get(d, "reference.B", "a number")?,
            p: get(d, "reference.p", "a number")?,
        }),
        other => return Err(scenario_error(py, "reference.kind", &format!("unknown reference {other:?} (expected \"lemniscate\")"))),
    };
    let kind = cfg(py, core::PredictorKind::parse(&get::<String>(d, "predictor.kind", "a string")?))?;
    let initial = cfg(py, core::InitialPrediction::parse(&get::<String>(d, "predictor.initial", "a string")?))?;
    let error = cfg(py, core::ErrorDefinition::parse(&get::<String>(d, "controller.error", "a string")?))?;
    let stages: i64 = get(d, "predictor.stages", "an integer")?;
    if stages < 1 {
        return Err(scenario_error(py, "predictor.stages", &format!("{stages} must be at least 1")));
    }
    Ok(core::Scenario {
        name: get(d, "name", "a string")?,
        initial_pose: get(d, "robot.initial_pose", "three numbers [x, y, theta]")?,
        max_linear_speed: get_opt(d, "robot.max_linear_speed", "a number")?,
        max_angular_speed: get_opt(d, "robot.max_angular_speed", "a number")?,
        delay: get(d, "delay.input", "a number")?,
        actual_delay: get_opt(d, "delay.actual", "a number")?,
        noise: match get_opt::<f64>(d, "noise.position", "a number")? {
            None => None,
            Some(position) => Some(core::scenario::NoiseSpec {
                position,
                heading: get(d, "noise.heading", "a number")?,
                seed: get(d, "noise.seed", "an integer >= 0")?,
            }),
        },
        reference,
        predictor: core::PredictorSpec {
            kind,
            stages: stages as usize,
            gains: get(d, "predictor.gains", "a list of [l1, l2, l3] triples")?,
            initial,
        },
        controller_gains: get(d, "controller.gains", "three numbers [k1, k2, k3]")?,
        error,
        duration: get(d, "simulation.duration", "a number")?,
        step: get(d, "simulation.step", "a number")?,
        deploy: tracker::deploy_from_dict(d)?,
    })
}

/// A flat row-major field of width `width > 0` as an (N, width) array.
fn array2<'py>(py: Python<'py>, data: Vec<f64>, width: usize) -> Bound<'py, PyAny> {
    let rows = data.len() / width;
    Array2::from_shape_vec((rows, width), data).expect("trajectory fields are whole rows").into_pyarray(py).into_any()
}

/// Validates a scenario dict without running it; raises ScenarioError.
#[pyfunction]
fn validate(config: &Bound<'_, PyDict>) -> PyResult<()> {
    let scenario = scenario_from_dict(config)?;
    cfg(config.py(), scenario.validate().map(|_| ()))
}

/// Runs a scenario dict and returns a dict of numpy arrays, one row per step:
/// `t` (N,), `pose` (N, 3) world (m, m, rad), `body` (N, 3) ξr, `command`
/// (N, 2) (m/s, rad/s), `reference` (N, 3), `stage_states` (N, 3n),
/// `prediction` (N, 3), `tracking_error` (N, 3), and `stages` (int).
/// The GIL is released while the core runs.
#[pyfunction]
fn simulate<'py>(py: Python<'py>, config: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
    let scenario = scenario_from_dict(config)?;
    let tr = py.detach(|| core::simulate(&scenario)).map_err(|e| sim_error(py, e))?;
    let rows = tr.len();
    let out = PyDict::new(py);
    out.set_item("stages", tr.stages)?;
    out.set_item("t", PyArray1::from_vec(py, tr.t))?;
    out.set_item("pose", array2(py, tr.pose, 3))?;
    out.set_item("body", array2(py, tr.body, 3))?;
    out.set_item("command", array2(py, tr.command, 2))?;
    out.set_item("reference", array2(py, tr.reference, 3))?;
    let w = 3 * tr.stages;
    let stage_states = if w == 0 { Array2::<f64>::zeros((rows, 0)).into_pyarray(py).into_any() } else { array2(py, tr.stage_states, w) };
    out.set_item("stage_states", stage_states)?;
    out.set_item("prediction", array2(py, tr.prediction, 3))?;
    out.set_item("tracking_error", array2(py, tr.tracking_error, 3))?;
    Ok(out)
}

/// Writes `table` (N, k) under `header` (k names) as CSV to `path`, every
/// number in the shortest form that reads back to the same double.
#[pyfunction]
fn write_csv(py: Python<'_>, path: std::path::PathBuf, header: Vec<String>, table: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
    let view = table.as_array();
    if view.ncols() != header.len() {
        return Err(PyValueError::new_err(format!("header has {} names for {} columns", header.len(), view.ncols())));
    }
    let owned = view.to_owned();
    py.detach(|| -> std::io::Result<()> {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path)?);
        writeln!(w, "{}", header.join(","))?;
        let mut buf = ryu::Buffer::new();
        for row in owned.rows() {
            for (k, x) in row.iter().enumerate() {
                if k > 0 {
                    w.write_all(b",")?;
                }
                w.write_all(buf.format(*x).as_bytes())?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    })
    .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("cannot write {}: {e}", path.display())))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add_function(wrap_pyfunction!(validate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(write_csv, m)?)?;
    design::register(m)?;
    tracker::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
