//! The design tool's bindings: delay bounds (`design_bounds`,
//! `map_bounds`) and the batch runner (`run_batch`), GIL released
//! around every long call.

use delaytrack_core as core;
use delaytrack_core::schema;
use delaytrack_core::stability;
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::to_value;
use crate::errors::{cfg, scenario_error};
use crate::scenario::PyScenario;

fn theorem1_dict<'py>(py: Python<'py>, t: &core::Theorem1Bound) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("hbar_max", t.hbar_max)?;
    d.set_item("first_term", t.first_term)?;
    d.set_item("heading_term", t.heading_term)?;
    d.set_item("alpha", t.alpha)?;
    d.set_item("beta", t.beta)?;
    d.set_item("epsilon", t.epsilon)?;
    d.set_item("eta", t.eta)?;
    d.set_item("p_bar", t.p_bar)?;
    d.set_item("evaluations", t.evaluations)?;
    Ok(d)
}

/// Every delay bound for delay `h` (s) and one gain triple for all stages,
/// with Lemma 2 driven by the reference of the `Scenario` `config` over
/// `horizon` s (default: one lap). Returns a dict of plain numbers (see
/// `delaytrack.design`).
#[pyfunction]
#[pyo3(signature = (delay, gains, config, horizon=None))]
fn design_bounds<'py>(
    py: Python<'py>,
    delay: f64,
    gains: [f64; 3],
    config: PyRef<'py, PyScenario>,
    horizon: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let reference = config.scenario().reference.clone();
    let horizon = horizon.unwrap_or_else(|| stability::reference_period(&reference));
    let b = cfg(py, py.detach(|| stability::design_bounds(delay, &gains, &reference, horizon)))?;
    let d = PyDict::new(py);
    d.set_item("delay", b.delay)?;
    d.set_item("gains", b.gains.to_vec())?;
    d.set_item("lambda_j", b.lambda_j)?;
    d.set_item("n_min", b.n_min)?;
    d.set_item("hbar_max_corollary1", b.hbar_max_corollary1)?;
    d.set_item("hbar_max_theorem1", b.hbar_max_theorem1)?;
    d.set_item("hbar_max_scalar", b.hbar_max_scalar)?;
    d.set_item("hbar_max_frozen_omega", b.hbar_max_frozen_omega)?;
    d.set_item("omega_max", b.omega_max)?;
    d.set_item("n_min_theorem1", b.n_min_theorem1)?;
    d.set_item("n_min_scalar", b.n_min_scalar)?;
    d.set_item("n_min_frozen_omega", b.n_min_frozen_omega)?;
    d.set_item("horizon", horizon)?;
    d.set_item("theorem1", theorem1_dict(py, &b.theorem1)?)?;
    Ok(d)
}

/// Every per-stage bound for each row of `gains` (N, 3), Theorem 1's in
/// parallel, with the reference of `config` over `horizon` s (default: one
/// lap). Returns `corollary1`, `theorem1`, `scalar`, `frozen_omega` (s,
/// arrays (N,)) and `omega_max` (rad/s).
#[pyfunction]
#[pyo3(signature = (gains, config, horizon=None))]
fn map_bounds<'py>(
    py: Python<'py>,
    gains: PyReadonlyArray2<'py, f64>,
    config: PyRef<'py, PyScenario>,
    horizon: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let view = gains.as_array();
    if view.ncols() != 3 {
        return Err(PyValueError::new_err(format!("gains must have shape (N, 3), not {:?}", view.shape())));
    }
    let triples: Vec<[f64; 3]> = view.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let reference = config.scenario().reference.clone();
    let horizon = horizon.unwrap_or_else(|| stability::reference_period(&reference));
    type Columns = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, f64);
    let (c1, t1, sc, fo, omega_max) = cfg(
        py,
        py.detach(|| -> Result<Columns, core::ConfigError> {
            let t1 = stability::theorem1_hbar_max_many(&triples, &reference, horizon)?;
            let omega_max = stability::max_abs_omega(&reference, horizon);
            let mut cols: Columns = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), omega_max);
            for (g, t) in triples.iter().zip(&t1) {
                cols.0.push(stability::corollary1_hbar_max(g)?);
                cols.1.push(t.hbar_max);
                cols.2.push(stability::scalar_hbar_max(g)?);
                cols.3.push(stability::frozen_omega_hbar_max(g, omega_max)?);
            }
            Ok(cols)
        }),
    )?;
    let d = PyDict::new(py);
    d.set_item("corollary1", PyArray1::from_vec(py, c1))?;
    d.set_item("theorem1", PyArray1::from_vec(py, t1))?;
    d.set_item("scalar", PyArray1::from_vec(py, sc))?;
    d.set_item("frozen_omega", PyArray1::from_vec(py, fo))?;
    d.set_item("omega_max", omega_max)?;
    Ok(d)
}

/// One run's override values, key by key: `overrides` maps dotted
/// scenario keys to N values each (a numpy array, (N,) or (N, 3), or a
/// list), and run `i` takes the `i`-th of each.
fn override_rows(overrides: &Bound<'_, PyDict>) -> PyResult<Vec<Vec<(&'static str, core::Value)>>> {
    let py = overrides.py();
    let mut columns: Vec<(&'static str, Vec<core::Value>)> = Vec::new();
    for (k, v) in overrides.iter() {
        let key: String = k.extract()?;
        let spec = schema::key_spec(&key).ok_or_else(|| scenario_error(py, &key, "is not a scenario key"))?;
        if !spec.sweep {
            return Err(scenario_error(py, &key, "cannot be varied run by run"));
        }
        if let Ok(a) = v.cast::<numpy::PyUntypedArray>() {
            if a.ndim() == 0 {
                return Err(PyValueError::new_err(format!("overrides[{key:?}] must hold one value per run, not a 0-d array")));
            }
        }
        let values = match numeric_column(&v) {
            Some(values) => values,
            None => match to_value(&v, &key)? {
                core::Value::List(values) => values,
                _ => return Err(PyValueError::new_err(format!("overrides[{key:?}] must hold one value per run (an array or a list)"))),
            },
        };
        columns.push((spec.key, values));
    }
    let n = columns.first().map_or(1, |(_, c)| c.len());
    if let Some((key, _)) = columns.iter().find(|(_, c)| c.len() != n) {
        return Err(PyValueError::new_err(format!("overrides[{key:?}] has a different length from the others ({n})")));
    }
    Ok((0..n).map(|i| columns.iter().map(|(k, c)| (*k, c[i].clone())).collect()).collect())
}

/// A float64 or int64 numpy column, (N,) or (N, k), as its N values,
/// read from the array itself: the values `to_value` gives through
/// `tolist()`, element for element (a float, an integer, or a row as a list
/// of them), without making a Python object of each. `None` for anything
/// else (other dtypes, other shapes, an array borrowed for writing), which
/// goes through `to_value`.
fn numeric_column(v: &Bound<'_, PyAny>) -> Option<Vec<core::Value>> {
    column_of::<f64>(v, core::Value::Float).or_else(|| column_of::<i64>(v, core::Value::Int))
}

/// [`numeric_column`] of an array of `T`, each element `value` of it.
fn column_of<T: numpy::Element + Copy>(v: &Bound<'_, PyAny>, value: fn(T) -> core::Value) -> Option<Vec<core::Value>> {
    use numpy::{PyArray1, PyArray2, PyArrayMethods};
    if let Ok(a) = v.cast::<PyArray1<T>>() {
        return Some(a.try_readonly().ok()?.as_array().iter().map(|&x| value(x)).collect());
    }
    let rows = v.cast::<PyArray2<T>>().ok()?.try_readonly().ok()?;
    Some(rows.as_array().rows().into_iter().map(|r| core::Value::List(r.iter().map(|&x| value(x)).collect())).collect())
}

/// Runs the validated `Scenario` `config` once per row of `overrides` and
/// returns one summary per run, as arrays of length N in the rows' order.
///
/// `overrides` maps dotted scenario keys (any key the schema lets a sweep
/// vary) to N values: float64 or int64 arrays (N,), float64 (N, 3) for
/// triples, or lists. Each run is the scenario with its row's values set,
/// checked by the same rules as a file. The runs go on rayon's pool with
/// the GIL released. Returns `converged` (bool), `final_prediction_error`,
/// `prediction_error_trend`, `rms_position_error`, `tail`, `settling_time`,
/// `peak_linear_speed`, `peak_angular_speed`, `diverged_at`, `end_time`
/// (float64; NaN where a value does not exist).
#[pyfunction]
#[pyo3(signature = (config, overrides, tolerance=1e-6, final_window=1.0, settle_radius=0.01, blow_up=1e3, tail=None))]
#[allow(clippy::too_many_arguments)]
fn run_batch<'py>(
    py: Python<'py>,
    config: PyRef<'py, PyScenario>,
    overrides: &Bound<'py, PyDict>,
    tolerance: f64,
    final_window: f64,
    settle_radius: f64,
    blow_up: f64,
    tail: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let rows = override_rows(overrides)?;
    let base = &config.inner;
    let scenarios =
        py.detach(|| base.with_values_each(&rows)).map_err(|(i, e)| scenario_error(py, &e.key, &format!("{} (run {i})", e.problem)))?;
    let options = core::SummaryOptions { tolerance, final_window, settle_radius, blow_up, tail, ..Default::default() };
    let summaries = py
        .detach(|| core::batch::run_batch_valid(&scenarios, &options))
        .map_err(|e| scenario_error(py, &e.error.key, &format!("{} (run {}; {})", e.error.problem, e.index, e.name)))?;
    summary_columns(py, &summaries)
}

/// Summaries as a dict of arrays, one entry per run (NaN where a value does
/// not exist); the keys are `run_batch`'s.
fn summary_columns<'py>(py: Python<'py>, summaries: &[core::RunSummary]) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let col = |f: &dyn Fn(&core::RunSummary) -> f64| summaries.iter().map(f).collect::<Vec<f64>>();
    let nan = f64::NAN;
    out.set_item("converged", PyArray1::from_vec(py, summaries.iter().map(|s| s.converged).collect::<Vec<bool>>()))?;
    out.set_item("final_prediction_error", PyArray1::from_vec(py, col(&|s| s.final_prediction_error)))?;
    out.set_item("prediction_error_trend", PyArray1::from_vec(py, col(&|s| s.prediction_error_trend)))?;
    out.set_item("rms_position_error", PyArray1::from_vec(py, col(&|s| s.rms_position_error)))?;
    out.set_item("tail", PyArray1::from_vec(py, col(&|s| s.tail)))?;
    out.set_item("settling_time", PyArray1::from_vec(py, col(&|s| s.settling_time.unwrap_or(nan))))?;
    out.set_item("peak_linear_speed", PyArray1::from_vec(py, col(&|s| s.peak_linear_speed)))?;
    out.set_item("peak_angular_speed", PyArray1::from_vec(py, col(&|s| s.peak_angular_speed)))?;
    out.set_item("diverged_at", PyArray1::from_vec(py, col(&|s| s.diverged_at.unwrap_or(nan))))?;
    out.set_item("end_time", PyArray1::from_vec(py, col(&|s| s.end_time)))?;
    Ok(out)
}

/// Runs the validated `Scenario` `config` once, recording nothing, and
/// returns its summary in `run_batch`'s dict (arrays of length 1): the
/// numbers a batch of this one run gives. The GIL is released while it
/// runs.
#[pyfunction]
#[pyo3(signature = (config, tolerance=1e-6, final_window=1.0, settle_radius=0.01, blow_up=1e3, tail=None))]
fn summarize<'py>(
    py: Python<'py>,
    config: PyRef<'py, PyScenario>,
    tolerance: f64,
    final_window: f64,
    settle_radius: f64,
    blow_up: f64,
    tail: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let options = core::SummaryOptions { tolerance, final_window, settle_radius, blow_up, tail, ..Default::default() };
    let valid = &config.inner;
    let summary = cfg(py, py.detach(|| core::batch::run_one_valid(valid, &options)))?;
    summary_columns(py, &[summary])
}

/// Adds this file's functions to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(design_bounds, m)?)?;
    m.add_function(wrap_pyfunction!(map_bounds, m)?)?;
    m.add_function(wrap_pyfunction!(run_batch, m)?)?;
    m.add_function(wrap_pyfunction!(summarize, m)?)?;
    Ok(())
}
