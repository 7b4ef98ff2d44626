//! `delaytrack._core.Platoon`: a platoon file validated once by the core
//! (the leader and its `[[follower]]` tables, docs/platoon.md), and
//! `simulate_platoon`, every robot's recorded run.

use delaytrack_core as core;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{to_python, to_value};
use crate::errors::{cfg, sim_error};

/// A validated platoon.
///
/// ``Platoon(document)``: the scenario file's TOML as plain Python, its
/// ``follower`` list of tables included. `ScenarioError` names the key at
/// fault (``follower[2].time_gap``, ``delay.input``, ...).
#[pyclass(module = "delaytrack._core", name = "Platoon", frozen)]
pub struct PyPlatoon {
    inner: core::Platoon,
}

#[pymethods]
impl PyPlatoon {
    #[new]
    fn new(document: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = document.py();
        let value = to_value(document, "")?;
        Ok(Self { inner: cfg(py, core::Platoon::from_value(&value))? })
    }

    /// The robots' names: the leader (``"leader"``), then the followers in
    /// the file's order.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.robots().iter().map(|r| r.name.clone()).collect()
    }

    /// Per robot, how it follows: ``None`` for the leader, else a dict of
    /// ``follows`` (a name), ``time_gap`` (s) and ``offset`` (m, left).
    fn links<'py>(&self, py: Python<'py>) -> PyResult<Vec<Option<Bound<'py, PyDict>>>> {
        let robots = self.inner.robots();
        robots
            .iter()
            .map(|r| {
                r.link
                    .as_ref()
                    .map(|l| {
                        let d = PyDict::new(py);
                        d.set_item("follows", &robots[l.follows].name)?;
                        d.set_item("time_gap", l.time_gap)?;
                        d.set_item("offset", l.offset)?;
                        Ok(d)
                    })
                    .transpose()
            })
            .collect()
    }

    /// Per robot, its scenario's document, every default filled in (a
    /// follower's: the leader's with its own keys set).
    fn documents<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        self.inner
            .robots()
            .iter()
            .map(|r| to_python(py, &r.scenario.document().expect("a platoon is read from a document").to_value()))
            .collect()
    }

    /// The followers whose references fold back (an offset past the path's
    /// radius of curvature), one line each, naming when.
    fn warnings(&self, py: Python<'_>) -> Vec<String> {
        py.detach(|| self.inner.warnings())
    }

    /// Robot `index`'s time gap and offset from the leader's path, summed
    /// along its chain: ``(lag s, offset m)``.
    fn shift_from_leader(&self, index: usize) -> PyResult<(f64, f64)> {
        if index >= self.inner.robots().len() {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!("robot {index} of {}", self.inner.robots().len())));
        }
        Ok(self.inner.shift_from_leader(index))
    }

    fn __len__(&self) -> usize {
        self.inner.robots().len()
    }
}

/// Runs every robot of a `Platoon` on the continuous loop: a list, in
/// `Platoon.names`' order, of what `simulate` returns for one run (`table`,
/// `fields`, `stages`), each recording `record` (`None`: every field). The
/// GIL is released while the core runs.
#[pyfunction]
#[pyo3(signature = (platoon, record=None))]
fn simulate_platoon<'py>(
    py: Python<'py>,
    platoon: PyRef<'py, PyPlatoon>,
    record: Option<Vec<String>>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let fields = crate::chosen_fields(record)?;
    let inner = &platoon.inner;
    let tables = py.detach(|| inner.simulate(&fields)).map_err(|e| sim_error(py, e))?;
    tables.into_iter().map(|table| crate::table_dict(py, table)).collect()
}

/// Runs every platoon of `platoons` on rayon's pool (the GIL released) and
/// summarises each robot over the last `window` s: per platoon, a list of
/// dicts per robot (`rms_error` m, `error_norm` m·s^½, `min_spacing` m,
/// `string_ratio`; NaN for the leader's last two), or the message of the
/// `SimulationError` that stopped it (a diverged run does not stop the
/// others).
#[pyfunction]
fn summarize_platoons<'py>(py: Python<'py>, platoons: Vec<PyRef<'py, PyPlatoon>>, window: f64) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let owned: Vec<core::Platoon> = platoons.iter().map(|p| p.inner.clone()).collect();
    let results = py.detach(|| core::platoon::summarize_platoons(&owned, window));
    results
        .into_iter()
        .map(|r| match r {
            Err(core::SimError::Config(e)) => Err(crate::errors::config_error(py, e)),
            Err(e) => Ok(e.to_string().into_pyobject(py)?.into_any()),
            Ok(robots) => {
                let list = pyo3::types::PyList::empty(py);
                for s in robots {
                    let d = PyDict::new(py);
                    d.set_item("rms_error", s.rms_error)?;
                    d.set_item("error_norm", s.error_norm)?;
                    d.set_item("min_spacing", s.min_spacing)?;
                    d.set_item("string_ratio", s.string_ratio)?;
                    list.append(d)?;
                }
                Ok(list.into_any())
            }
        })
        .collect()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlatoon>()?;
    m.add_function(wrap_pyfunction!(simulate_platoon, m)?)?;
    m.add_function(wrap_pyfunction!(summarize_platoons, m)?)?;
    m.add("MAX_ROBOTS", core::platoon::MAX_ROBOTS)?;
    Ok(())
}
