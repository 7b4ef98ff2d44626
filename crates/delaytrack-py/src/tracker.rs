//! `delaytrack.Tracker`: the core's discrete tracker (delaytrack_core::tracker)
//! as a Python class.

use delaytrack_core as core;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::to_value;
use crate::errors::cfg;
use crate::scenario::PyScenario;

/// The discrete tracker: the chain (10)–(12), discretized by exact
/// zero-order hold over one control period, and the law (37) aimed at the
/// reference at t + h. Feed it the latest pose every control tick.
///
/// ``Tracker(scenario, control_period, pose_age=None, timeout=0.5)``:
/// `scenario` a validated `Scenario` (`delaytrack.Scenario.to_core()`); the
/// period Ts (s) must divide h̄ = (h + pose_age)/n into whole ticks;
/// `pose_age` D (s) turns on the fixed-age mode; `timeout` (s): stop after
/// this long without a pose.
#[pyclass(module = "delaytrack._core", name = "Tracker")]
pub struct Tracker {
    inner: core::Tracker,
    /// The scenario's document: what a new `[reference]` table is read
    /// against (the robot's limits time a waypoints path).
    document: core::Document,
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (scenario, control_period, pose_age=None, timeout=0.5))]
    fn new(scenario: PyRef<'_, PyScenario>, control_period: f64, pose_age: Option<f64>, timeout: f64) -> PyResult<Self> {
        let py = scenario.py();
        let mut c = cfg(py, scenario.scenario().tracker_config(control_period, pose_age))?;
        c.timeout = timeout;
        Ok(Self { inner: cfg(py, core::Tracker::new(c))?, document: scenario.doc().clone() })
    }

    /// Hands the tracker a new path, `reference` a `[reference]` table (a
    /// dict of its keys, as in a scenario file): from `start` (s, on the
    /// tracker's clock) over `blend` s the reference moves smoothly from
    /// the current one to it, so the command has no jump. Raises
    /// `ScenarioError` naming the key of a bad table.
    #[pyo3(signature = (reference, start, blend=1.0))]
    fn set_reference(&mut self, reference: &Bound<'_, PyAny>, start: f64, blend: f64) -> PyResult<()> {
        let py = reference.py();
        let value = to_value(reference, "reference")?;
        let spec = cfg(py, core::reference_of_section(&self.document, &value))?;
        cfg(py, self.inner.set_reference(spec, start, blend))
    }

    /// `set_reference` with a path read and fitted beforehand
    /// (`prepare_reference`): no parsing or fitting here, so a control tick
    /// can hand a path of thousands of points over in microseconds.
    #[pyo3(signature = (reference, start, blend=1.0))]
    fn set_prepared_reference(&mut self, reference: PyRef<'_, PreparedReference>, start: f64, blend: f64) -> PyResult<()> {
        let py = reference.py();
        cfg(py, self.inner.set_reference(reference.spec.clone(), start, blend))
    }

    /// The chain's prediction of the world pose at t + h, (x, y, θ) (m, m,
    /// rad), that the last command used.
    #[getter]
    fn predicted_pose(&self) -> (f64, f64, f64) {
        let p = core::tracker::prediction_world(&self.inner.prediction());
        (p[0], p[1], p[2])
    }

    /// One control tick at time `t` (s) with the latest world pose
    /// `(x, y, θ)` (m, m, rad; None if none arrived) captured at `stamp`
    /// (s; default `t`). Returns `(v, ω)` (m/s, rad/s), always finite; bad
    /// input is handled by the rules in the docs and counted in `stats`.
    #[pyo3(signature = (t, pose=None, stamp=None))]
    fn update(&mut self, t: f64, pose: Option<(f64, f64, f64)>, stamp: Option<f64>) -> (f64, f64) {
        let sample = pose.map(|p| core::PoseSample { stamp: stamp.unwrap_or(t), pose: [p.0, p.1, p.2] });
        let u = self.inner.update(t, sample);
        (u[0], u[1])
    }

    /// Back to the state before the first tick.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// ξ̂r(t + h), body frame (m, m, rad), that the last command used.
    #[getter]
    fn prediction(&self) -> (f64, f64, f64) {
        let p = self.inner.prediction();
        (p[0], p[1], p[2])
    }

    /// The desired pose ξd(t) = (xd, yd, θd) at time `t` (s): m, m, rad,
    /// θd in (−π, π].
    fn reference(&self, t: f64) -> (f64, f64, f64) {
        let r = self.inner.reference(t);
        (r.x, r.y, r.theta)
    }

    /// The tracking error es(t) (34) = (e1, e2, e3) (m, m, rad) of the world
    /// pose `(x, y, θ)` against ξd(t), in the scenario's error definition.
    fn tracking_error(&self, t: f64, pose: (f64, f64, f64)) -> (f64, f64, f64) {
        let e = self.inner.tracking_error(t, &[pose.0, pose.1, pose.2]);
        (e[0], e[1], e[2])
    }

    /// ŵ1..ŵn at the last tick, body frame, as a list of 3n floats.
    #[getter]
    fn stage_states(&self) -> Vec<f64> {
        self.inner.stage_states().to_vec()
    }

    #[getter]
    fn stages(&self) -> usize {
        self.inner.stages()
    }

    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.config().period
    }

    /// The delay the chain compensates, H = h + pose_age, s.
    #[getter]
    fn horizon(&self) -> f64 {
        self.inner.config().horizon()
    }

    /// Counts of accepted and rejected input (dict of ints).
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.stats();
        let d = PyDict::new(py);
        for (k, v) in [
            ("ticks", s.ticks),
            ("accepted", s.accepted),
            ("nonfinite", s.nonfinite),
            ("out_of_order", s.out_of_order),
            ("repeated", s.repeated),
            ("future", s.future),
            ("too_old", s.too_old),
            ("blind_ticks", s.blind_ticks),
            ("stopped_ticks", s.stopped_ticks),
            ("waiting_ticks", s.waiting_ticks),
            ("refused_ticks", s.refused_ticks),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
}

/// A `[reference]` table read and fitted once (`prepare_reference`), for
/// `Tracker.set_prepared_reference`; immutable, so any thread may hold it.
#[pyclass(module = "delaytrack._core", name = "PreparedReference", frozen)]
pub struct PreparedReference {
    spec: core::ReferenceSpec,
}

#[pymethods]
impl PreparedReference {
    /// The desired pose ξd(t) = (xd, yd, θd) at `t` (s): m, m, rad.
    fn at(&self, t: f64) -> (f64, f64, f64) {
        use core::Reference;
        let r = self.spec.at(t);
        (r.x, r.y, r.theta)
    }

    /// The largest `vd` and `|ωd|` over `[start, end]` sampled every `step`
    /// s (at most 10⁶ samples: a longer span is sampled more coarsely), and
    /// when they occur: `(peak_v, at, peak_omega, at)` (m/s, s, rad/s, s),
    /// as the core states every reference's peaks
    /// (`ReferenceSpec::peak_report`). The GIL is released while it samples.
    fn peaks(&self, py: Python<'_>, start: f64, end: f64, step: f64) -> (f64, f64, f64, f64) {
        let end = end.max(start);
        let least = ((end - start) / 1e6).max(1e-6);
        let step = if step > 0.0 { step.max(least) } else { least };
        let (v, w) = py.detach(|| self.spec.peak_report(start, end, step));
        (v.value, v.at, w.value, w.at)
    }
}

/// Reads `reference` (a `[reference]` table) against `scenario` (its
/// robot limits time a waypoints path) and fits it, with the GIL released
/// while it fits; raises `ScenarioError` naming the key of a bad table.
/// Meant for a thread beside the control loop (the ROS node's path source).
#[pyfunction]
fn prepare_reference(scenario: PyRef<'_, PyScenario>, reference: &Bound<'_, PyAny>) -> PyResult<PreparedReference> {
    let py = reference.py();
    let value = to_value(reference, "reference")?;
    let document = scenario.doc().clone();
    let spec = py.detach(move || core::reference_of_section(&document, &value));
    Ok(PreparedReference { spec: cfg(py, spec)? })
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Tracker>()?;
    m.add_class::<PreparedReference>()?;
    m.add_function(wrap_pyfunction!(prepare_reference, m)?)?;
    Ok(())
}
