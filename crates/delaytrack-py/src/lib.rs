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
mod platoon;
mod scenario;
mod tracker;

use delaytrack_core as core;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::sim_error;
use crate::scenario::PyScenario;

/// The fields `record` names (`None`: every field), in any order.
fn chosen_fields(record: Option<Vec<String>>) -> PyResult<Vec<core::Field>> {
    let Some(names) = record else { return Ok(core::Field::ALL.to_vec()) };
    names
        .iter()
        .map(|name| {
            core::Field::parse(name).ok_or_else(|| {
                let known: Vec<&str> = core::Field::ALL.iter().map(|f| f.name()).collect();
                PyValueError::new_err(format!("record: {name:?} is not a field of a run (the fields: {})", known.join(", ")))
            })
        })
        .collect()
}

/// Runs a validated `Scenario` and returns its recorded fields in one
/// buffer: a dict with `table` (N, k) (every recorded number, one row per
/// step, row-major), `fields` (name → (first column, width), in table
/// order: `t`, `pose`, `command`, `reference`, `stage_states`,
/// `tracking_error`, `body`, `prediction`) and `stages` (int). `record`
/// names the fields to record (`None`: all; an empty list: none, the run
/// still checked for divergence). The GIL is released while the core runs,
/// and the buffer goes to numpy as it is (not copied).
#[pyfunction]
#[pyo3(signature = (scenario, record=None))]
fn simulate<'py>(py: Python<'py>, scenario: PyRef<'py, PyScenario>, record: Option<Vec<String>>) -> PyResult<Bound<'py, PyDict>> {
    let fields = chosen_fields(record)?;
    let valid = &scenario.inner;
    let table = py.detach(|| valid.simulate_table(&fields)).map_err(|e| sim_error(py, e))?;
    table_dict(py, table)
}

/// A recorded run as `simulate` returns it: `table`, `fields`, `stages`.
pub(crate) fn table_dict(py: Python<'_>, table: core::Table) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("stages", table.stages)?;
    let columns = PyDict::new(py);
    for &(f, at) in &table.fields {
        columns.set_item(f.name(), (at, f.width(table.stages)))?;
    }
    out.set_item("fields", columns)?;
    let shape = (table.rows(), table.width);
    let array = Array2::from_shape_vec(shape, table.data).expect("a table holds whole rows");
    out.set_item("table", array.into_pyarray(py))?;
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
    platoon::register(m)?;
    tracker::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
