//! `delaytrack._core`: the Python binding of delaytrack-core.
//!
//! Thin by design: Python reads a scenario file into plain values and hands
//! them to `Scenario` ([`scenario`]), which the core validates once against
//! its schema; `simulate`, `Tracker`, `run_batch` and the design functions
//! take that validated value, run the core with the GIL released and return
//! numpy arrays. Core errors cross as the typed exceptions of [`errors`].

mod convert;
mod design;
mod errors;
mod scenario;
mod tracker;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::sim_error;
use crate::scenario::PyScenario;

/// A flat row-major field of width `width > 0` as an (N, width) array.
fn array2<'py>(py: Python<'py>, data: Vec<f64>, width: usize) -> Bound<'py, PyAny> {
    let rows = data.len() / width;
    Array2::from_shape_vec((rows, width), data).expect("trajectory fields are whole rows").into_pyarray(py).into_any()
}

/// Runs a validated `Scenario` and returns a dict of numpy arrays, one row
/// per step: `t` (N,), `pose` (N, 3) world (m, m, rad), `body` (N, 3) ξr,
/// `command` (N, 2) (m/s, rad/s), `reference` (N, 3), `stage_states`
/// (N, 3n), `prediction` (N, 3), `tracking_error` (N, 3), and `stages`
/// (int). The GIL is released while the core runs.
#[pyfunction]
fn simulate<'py>(py: Python<'py>, scenario: PyRef<'py, PyScenario>) -> PyResult<Bound<'py, PyDict>> {
    let valid = &scenario.inner;
    let tr = py.detach(|| valid.simulate()).map_err(|e| sim_error(py, e))?;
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
    errors::register(m)?;
    scenario::register(m)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(write_csv, m)?)?;
    design::register(m)?;
    tracker::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
