//! `delaytrack._core.Scenario`: a scenario document validated once by the
//! core, which `simulate`, `Tracker`, `run_batch` and the design functions
//! take as it is; and the schema (every key, its type, default, unit and
//! rule) for the Python package and the docs.

use delaytrack_core as core;
use delaytrack_core::schema;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{to_python, to_value};
use crate::errors::cfg;

/// A validated scenario.
///
/// ``Scenario(document)``: `document` is the scenario file's TOML as plain
/// Python (a dict of sections; lists, numbers, strings). It is checked key by
/// key against the schema, then as a whole; `ScenarioError` names the key at
/// fault.
#[pyclass(module = "delaytrack._core", name = "Scenario", frozen, subclass)]
pub struct PyScenario {
    pub(crate) inner: core::ValidScenario,
}

impl PyScenario {
    pub(crate) fn scenario(&self) -> &core::Scenario {
        self.inner.scenario()
    }

    pub(crate) fn doc(&self) -> &core::Document {
        self.inner.document().expect("a Scenario made in Python has its document")
    }
}

#[pymethods]
impl PyScenario {
    #[new]
    fn new(document: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = document.py();
        let value = to_value(document, "")?;
        Ok(Self { inner: cfg(py, core::ValidScenario::from_value(&value))? })
    }

    /// The document, every default filled in, as a dict of sections.
    fn document<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.doc().to_value())
    }

    /// The value of the dotted `key` (None: unset).
    fn get<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        if schema::key_spec(key).is_none() {
            return Err(crate::errors::scenario_error(py, key, "is not a scenario key"));
        }
        self.doc().get(key).map(|v| to_python(py, v)).transpose()
    }

    /// A copy with the dotted keys of `changes` set (None: unset), validated again.
    fn with_values(&self, changes: &Bound<'_, PyDict>) -> PyResult<Self> {
        let py = changes.py();
        let mut document = self.doc().clone();
        for (k, v) in changes.iter() {
            let key: String = k.extract()?;
            let value = if v.is_none() { None } else { Some(to_value(&v, &key)?) };
            cfg(py, document.set(&key, value.as_ref()))?;
        }
        Ok(Self { inner: cfg(py, core::ValidScenario::from_document(document))? })
    }

    #[getter]
    fn name(&self) -> String {
        self.scenario().name.clone()
    }

    /// The fixed age D (s) a sampled scenario's `fixed-age` mode uses (None
    /// without jitter).
    fn fixed_age(&self, py: Python<'_>) -> PyResult<Option<f64>> {
        cfg(py, self.scenario().fixed_age())
    }

    /// The command `(v, ω)` (m/s, rad/s) as the scenario's robot firmware
    /// leaves it: truncated to `plant.command_resolution`, then clamped to
    /// the plant's speed limits.
    fn received(&self, v: f64, omega: f64) -> (f64, f64) {
        let u = self.scenario().deploy.plant.received([v, omega]);
        (u[0], u[1])
    }

    /// The scenario's reference at the times `t` (s, an array), as the run
    /// follows it (waypoints timed with the robot's limits): a dict of
    /// arrays `x`, `y` (m), `theta` (rad, in (−π, π]), `v` (m/s), `omega`
    /// (rad/s).
    fn reference_columns<'py>(&self, py: Python<'py>, t: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
        reference_points(py, &self.scenario().reference, t)
    }

    /// The reference against the robot's limits over the run: the warnings
    /// (a peak `vd` or `|ωd|` above 80 % of a limit), one line each.
    /// Raises `ScenarioError` where a peak exceeds a limit (a run of it is
    /// refused; its design is not).
    fn feasibility(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        cfg(py, self.inner.feasibility().map(<[String]>::to_vec))
    }

    /// The reference's peak `vd` and `|ωd|` over the run, as the core's
    /// check of it computes them (the one computation; the span is the
    /// run's, or one lap of a path that repeats): a dict of `horizon` (s),
    /// `peak_v` (m/s), `peak_v_at` (s, the first time within rounding),
    /// `peak_v_constant` (held over the whole span), `peak_v_text` (the
    /// peak in the checks' words), and the same for `peak_omega` (`|ωd|`,
    /// rad/s).
    fn reference_peaks<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (horizon, v, w) = py.detach(|| self.scenario().reference_peaks());
        let d = PyDict::new(py);
        d.set_item("horizon", horizon)?;
        for (name, what, unit, p) in [("peak_v", "vd", "m/s", v), ("peak_omega", "|ωd|", "rad/s", w)] {
            d.set_item(name, p.value)?;
            d.set_item(format!("{name}_at"), p.at)?;
            d.set_item(format!("{name}_constant"), p.constant)?;
            d.set_item(format!("{name}_text"), p.describe(what, unit))?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("Scenario(name={:?})", self.scenario().name)
    }
}

/// The points of `reference` at the times `t` as a dict of arrays.
pub(crate) fn reference_points<'py>(
    py: Python<'py>,
    reference: &core::ReferenceSpec,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    use core::Reference;
    let times = t.as_array().to_vec();
    let points: Vec<core::RefPoint> = py.detach(|| times.iter().map(|&t| reference.at(t)).collect());
    let d = PyDict::new(py);
    let column = |f: fn(&core::RefPoint) -> f64| PyArray1::from_vec(py, points.iter().map(f).collect());
    d.set_item("x", column(|p| p.x))?;
    d.set_item("y", column(|p| p.y))?;
    d.set_item("theta", column(|p| p.theta))?;
    d.set_item("v", column(|p| p.v))?;
    d.set_item("omega", column(|p| p.omega))?;
    Ok(d)
}

/// The points at the times `t` (s, an array) of the reference whose
/// `[reference]` table is `table` (a dict of its keys), on its own (no
/// robot limits): a dict of arrays `x`, `y`, `theta`, `v`, `omega`.
#[pyfunction]
fn reference_at<'py>(py: Python<'py>, table: &Bound<'py, PyAny>, t: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
    let value = to_value(table, "reference")?;
    let base = cfg(py, core::Value::from_toml(core::PAPER_TOML).and_then(|v| core::Document::from_value(&v)))?;
    let reference = cfg(py, core::reference_of_section(&base, &value))?;
    reference_points(py, &reference, t)
}

/// Every scenario key, in file order: a list of dicts with `key`,
/// `section`, `name`, `type` (in words), `kind` (`"float"`, `"int"`,
/// `"triple"`, `"str"`), `choices`, `default` (in words), `required`,
/// `unit`, `field` (the `delaytrack.Scenario` attribute), `sweep`, `only`
/// (`[key, choice]` when the key belongs to one choice of another) and `doc`.
#[pyfunction(name = "schema")]
fn schema_keys<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    schema::KEYS
        .iter()
        .map(|k| {
            let d = PyDict::new(py);
            d.set_item("key", k.key)?;
            d.set_item("section", k.section())?;
            d.set_item("name", k.name())?;
            d.set_item("type", k.kind.describe())?;
            d.set_item("kind", k.kind.sweep_kind())?;
            let choices: Vec<&str> = match k.kind {
                schema::Kind::Choice(options) => options.to_vec(),
                _ => Vec::new(),
            };
            d.set_item("choices", choices)?;
            d.set_item("default", k.default.describe())?;
            d.set_item("required", k.default == schema::Default::Required)?;
            d.set_item("unit", k.unit)?;
            d.set_item("field", k.field)?;
            d.set_item("sweep", k.sweep)?;
            d.set_item("only", k.only.map(|(key, choice)| vec![key, choice]))?;
            d.set_item("doc", k.doc)?;
            Ok(d)
        })
        .collect()
}

/// The sections, in file order: dicts with `name`, `required`,
/// `off_when_absent`, `field` and `doc`.
#[pyfunction]
fn sections<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    schema::SECTIONS
        .iter()
        .map(|s| {
            let d = PyDict::new(py);
            d.set_item("name", s.name)?;
            d.set_item("required", s.required)?;
            d.set_item("off_when_absent", s.off_when_absent)?;
            d.set_item("field", s.field)?;
            d.set_item("doc", s.doc)?;
            Ok(d)
        })
        .collect()
}

/// The key table of docs/scenario.md (Markdown), from the schema.
#[pyfunction]
fn key_table() -> String {
    schema::markdown_table()
}

/// The paper's scenario (§V) as a document: `scenarios/paper.toml`, the one
/// copy, compiled into the core.
#[pyfunction]
fn paper_document(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let value = cfg(py, core::Value::from_toml(core::PAPER_TOML))?;
    to_python(py, &value)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_function(wrap_pyfunction!(schema_keys, m)?)?;
    m.add_function(wrap_pyfunction!(sections, m)?)?;
    m.add_function(wrap_pyfunction!(key_table, m)?)?;
    m.add_function(wrap_pyfunction!(paper_document, m)?)?;
    m.add_function(wrap_pyfunction!(reference_at, m)?)?;
    Ok(())
}
