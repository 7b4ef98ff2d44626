//! A scenario from its file: the checked [`Document`] becomes a
//! [`Scenario`] (the one place where the file's keys meet the struct's
//! fields), and [`ValidScenario`] is that scenario validated once, which
//! `simulate`, the tracker, the batch runner and the design tool take as it
//! is (docs/architecture.md, "Data flow").

use super::{NoiseSpec, PredictorSpec, Scenario, SimulationMode, Timestamps};
use crate::control::{ErrorDefinition, TrackingLaw};
use crate::error::{ConfigError, SimError};
use crate::plant::{Drive, PlantSpec};
use crate::predictor::InitialPrediction;
use std::sync::Arc;

use crate::reference::{Circle, Lemniscate, Samples, WaypointOptions, Waypoints};
use crate::schema::{Document, Value, MAX_DEPTH};
use crate::sim::Grid;
use crate::tracker::Tracker;
use crate::trajectory::{Field, Table, Trajectory};
use crate::{DeploySpec, PredictorKind, ReferenceSpec};

/// The paper's scenario (§V) as `scenarios/paper.toml` holds it: the one
/// copy, read by [`Scenario::paper`] and, through the binding, by Python.
pub const PAPER_TOML: &str = include_str!("../../../../scenarios/paper.toml");

impl Value {
    /// A TOML document as a value tree (dates are refused: no key takes
    /// one; nesting deeper than [`MAX_DEPTH`] is refused by the key it is under).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let table: toml::Table = text.parse().map_err(|e| ConfigError::new("scenario", format!("not valid TOML: {e}")))?;
        fn convert(v: toml::Value, path: &str, depth: usize) -> Result<Value, ConfigError> {
            let name = if path.is_empty() { "scenario" } else { path };
            if depth > MAX_DEPTH {
                return Err(ConfigError::new(name, format!("nests more than {MAX_DEPTH} levels deep")));
            }
            Ok(match v {
                toml::Value::String(s) => Value::Str(s),
                toml::Value::Integer(i) => Value::Int(i),
                toml::Value::Float(x) => Value::Float(x),
                toml::Value::Boolean(b) => Value::Bool(b),
                toml::Value::Datetime(d) => return Err(ConfigError::new(name, format!("a date ({d}) is not a scenario value"))),
                toml::Value::Array(a) => Value::List(a.into_iter().map(|v| convert(v, path, depth + 1)).collect::<Result<_, _>>()?),
                toml::Value::Table(t) => Value::Table(
                    t.into_iter()
                        .map(|(k, v)| {
                            // Named down to `section.key`, as a document is.
                            let dotted = match depth {
                                0 => k.clone(),
                                1 => format!("{path}.{k}"),
                                _ => path.to_string(),
                            };
                            Ok((k, convert(v, &dotted, depth + 1)?))
                        })
                        .collect::<Result<_, _>>()?,
                ),
            })
        }
        convert(toml::Value::Table(table), "", 0)
    }
}

impl Scenario {
    /// Builds the scenario of a checked document, filling in the defaults
    /// that depend on other keys (the name, `predictor.stages` and
    /// `predictor.gains` for the kinds without a chain). The cross-key
    /// rules are [`Scenario::validate`]'s.
    pub fn from_document(doc: &mut Document) -> Result<Self, ConfigError> {
        Self::from_document_with(doc, None)
    }

    /// [`Scenario::from_document`], taking `reuse` as the reference (one
    /// built from the same `[reference]` and robot limits) instead of
    /// building it again.
    fn from_document_with(doc: &mut Document, reuse: Option<&ReferenceSpec>) -> Result<Self, ConfigError> {
        doc.fill("name", Value::Str("scenario".into()));
        let kind = PredictorKind::parse(doc.text("predictor.kind").unwrap_or("subpredictor"))?;
        let chain = kind == PredictorKind::Subpredictor;
        match doc.integer("predictor.stages") {
            None if chain => return Err(ConfigError::new("predictor.stages", "is missing")),
            None => doc.fill("predictor.stages", Value::Int(1)),
            Some(n) if !chain && n != 1 => {
                let name = doc.text("predictor.kind").unwrap_or_default();
                return Err(ConfigError::new("predictor.stages", format!("only the sub-predictor chain has stages; \"{name}\" takes 1")));
            }
            Some(_) => {}
        }
        if doc.get("predictor.gains").is_none() {
            if matches!(kind, PredictorKind::None | PredictorKind::OpenLoop) {
                doc.fill("predictor.gains", Value::List(vec![Value::List(vec![Value::Float(1.0); 3])]));
            } else {
                return Err(ConfigError::new("predictor.gains", "is missing"));
            }
        }
        let number = |key: &str| doc.number(key).ok_or_else(|| ConfigError::new(key, "is missing"));
        let seed = |key: &str| doc.integer(key).unwrap_or(0) as u64;
        let reference = match reuse {
            Some(r) => r.clone(),
            None => reference_of(doc)?,
        };
        let noise = doc.has_section("noise").then(|| NoiseSpec {
            position: doc.number("noise.position").unwrap_or(0.0),
            heading: doc.number("noise.heading").unwrap_or(0.0),
            seed: seed("noise.seed"),
        });
        let plant = PlantSpec {
            command_resolution: doc.number("plant.command_resolution"),
            max_linear_speed: doc.number("plant.max_linear_speed"),
            max_angular_speed: doc.number("plant.max_angular_speed"),
            lag: doc.number("plant.lag"),
            drive: match doc.text("plant.drive") {
                Some("differential") => Drive::Differential,
                _ => Drive::Unicycle,
            },
            wheel_radius: number("plant.wheel_radius")?,
            wheel_separation: number("plant.wheel_separation")?,
            max_wheel_speed: doc.number("plant.max_wheel_speed"),
        };
        let deploy = DeploySpec {
            mode: match doc.text("simulation.mode") {
                Some("sampled") => SimulationMode::Sampled,
                _ => SimulationMode::Continuous,
            },
            control_period: doc.number("simulation.control_period"),
            timestamps: match doc.text("simulation.timestamps") {
                Some("fixed-age") => Timestamps::FixedAge,
                _ => Timestamps::Latest,
            },
            plant,
            jitter: doc.number("delay.jitter").unwrap_or(0.0),
            jitter_seed: seed("delay.jitter_seed"),
            drop_rate: doc.number("plant.drop_rate").unwrap_or(0.0),
            drop_seed: seed("plant.drop_seed"),
            delay_change_at: doc.number("delay.change_at"),
            delay_change_to: doc.number("delay.change_to"),
            delay_drift: doc.number("delay.drift").unwrap_or(0.0),
        };
        let missing = |key: &str| ConfigError::new(key, "is missing");
        Ok(Self {
            name: doc.text("name").unwrap_or("scenario").to_string(),
            initial_pose: doc.numbers3("robot.initial_pose").ok_or_else(|| missing("robot.initial_pose"))?,
            max_linear_speed: doc.number("robot.max_linear_speed"),
            max_angular_speed: doc.number("robot.max_angular_speed"),
            max_linear_accel: doc.number("robot.max_linear_accel"),
            max_angular_accel: doc.number("robot.max_angular_accel"),
            delay: number("delay.input")?,
            actual_delay: doc.number("delay.actual"),
            noise,
            reference,
            predictor: PredictorSpec {
                kind,
                stages: doc.integer("predictor.stages").unwrap_or(1) as usize,
                gains: doc.triples("predictor.gains").ok_or_else(|| missing("predictor.gains"))?,
                initial: InitialPrediction::parse(doc.text("predictor.initial").unwrap_or("zero"))?,
            },
            controller_gains: doc.numbers3("controller.gains").ok_or_else(|| missing("controller.gains"))?,
            error: ErrorDefinition::parse(doc.text("controller.error").unwrap_or("paper"))?,
            duration: number("simulation.duration")?,
            step: number("simulation.step")?,
            deploy,
        })
    }

    /// The scenario of a TOML text (checked key by key; not yet validated
    /// as a whole: see [`ValidScenario`]).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        Self::from_document(&mut Document::from_value(&Value::from_toml(text)?)?)
    }
}

/// The reference of a checked document's `[reference]` (the waypoints
/// timed with `robot.max_linear_speed` and `robot.max_angular_speed`).
fn reference_of(doc: &Document) -> Result<ReferenceSpec, ConfigError> {
    let number = |key: &str| doc.number(key).ok_or_else(|| ConfigError::new(key, "is missing"));
    Ok(match doc.text("reference.kind") {
        Some("lemniscate") => {
            ReferenceSpec::Lemniscate(Lemniscate { a: number("reference.A")?, b: number("reference.B")?, p: number("reference.p")? })
        }
        Some("circle") => ReferenceSpec::Circle(Circle {
            center: doc.numbers2("reference.center").ok_or_else(|| ConfigError::new("reference.center", "is missing"))?,
            radius: number("reference.radius")?,
            rate: number("reference.rate")?,
            phase: doc.number("reference.phase").unwrap_or(0.0),
        }),
        Some("waypoints") => {
            let points = doc.points("reference.points").ok_or_else(|| ConfigError::new("reference.points", "is missing"))?;
            let limit = |key: &str| doc.number(key).unwrap_or(f64::INFINITY);
            let options = WaypointOptions {
                speed: number("reference.speed")?,
                accel: doc.number("reference.accel").unwrap_or(0.5),
                closed: doc.flag("reference.closed").unwrap_or(false),
                start: doc.number("reference.start").unwrap_or(0.0),
                max_linear_speed: limit("robot.max_linear_speed"),
                max_angular_speed: limit("robot.max_angular_speed"),
            };
            ReferenceSpec::Waypoints(Arc::new(Waypoints::new(&points, options)?))
        }
        Some("file") => {
            let path = doc.text("reference.path").ok_or_else(|| ConfigError::new("reference.path", "is missing"))?;
            ReferenceSpec::Samples(Arc::new(Samples::from_csv(std::path::Path::new(path))?))
        }
        Some("samples") => {
            let series = |key: &str| doc.series(key).ok_or_else(|| ConfigError::new(key, "is missing"));
            let (t, x, y) = (series("reference.t")?, series("reference.x")?, series("reference.y")?);
            ReferenceSpec::Samples(Arc::new(match doc.series("reference.theta") {
                None => Samples::new("reference.t", &t, &x, &y)?,
                Some(theta) => Samples::with_headings("reference.theta", &t, &x, &y, &theta)?,
            }))
        }
        other => return Err(ConfigError::new("reference.kind", format!("unknown value {other:?}"))),
    })
}

/// The reference of the `[reference]` table `table` (its keys as a
/// document holds them), timed with the robot limits of `doc` and checked
/// as a scenario's is: how a running tracker is handed a new path.
pub fn reference_of_section(doc: &Document, table: &Value) -> Result<ReferenceSpec, ConfigError> {
    let reference = reference_of(&doc.with_section("reference", table)?)?;
    super::check_reference(&reference)?;
    Ok(reference)
}

/// Keys whose change builds the reference again.
fn remakes_reference(key: &str) -> bool {
    key.starts_with("reference") || matches!(key, "robot.max_linear_speed" | "robot.max_angular_speed")
}

/// Keys whose change checks the reference against the limits again.
fn rechecks_feasibility(key: &str) -> bool {
    remakes_reference(key) || key.starts_with("plant") || matches!(key, "simulation.duration" | "delay.input")
}

/// A scenario validated once, with what validation found and built: the
/// time grid, the law, a sampled scenario's tracker, and the document it
/// came from (defaults filled in).
#[derive(Debug, Clone)]
pub struct ValidScenario {
    document: Option<Document>,
    scenario: Scenario,
    grid: Grid,
    law: TrackingLaw,
    /// Sampled mode: the tracker validation built, not yet updated (each
    /// run starts from a copy).
    tracker: Option<Tracker>,
    /// What [`Scenario::feasibility`] found: the warnings, or why a run
    /// of it is refused (a design of it is not).
    feasibility: Result<Vec<String>, ConfigError>,
}

impl ValidScenario {
    /// Validates a scenario built in code (it has no document).
    pub fn new(scenario: Scenario) -> Result<Self, ConfigError> {
        Self::validated(None, scenario, None)
    }

    /// Builds and validates the scenario of a checked document.
    pub fn from_document(document: Document) -> Result<Self, ConfigError> {
        Self::built(document, None, None)
    }

    /// Builds and validates, taking the reference and the warnings of
    /// another scenario where the document leaves them as they were.
    fn built(
        mut document: Document,
        reference: Option<&ReferenceSpec>,
        feasibility: Option<&Result<Vec<String>, ConfigError>>,
    ) -> Result<Self, ConfigError> {
        let scenario = Scenario::from_document_with(&mut document, reference)?;
        Self::validated(Some(document), scenario, feasibility)
    }

    fn validated(
        document: Option<Document>,
        scenario: Scenario,
        feasibility: Option<&Result<Vec<String>, ConfigError>>,
    ) -> Result<Self, ConfigError> {
        let (grid, law, tracker) = scenario.validated()?;
        let feasibility = match feasibility {
            Some(f) => f.clone(),
            None => scenario.feasibility(),
        };
        Ok(Self { document, scenario, grid, law, tracker, feasibility })
    }

    /// Checks a document tree against the schema, then as a whole.
    pub fn from_value(value: &Value) -> Result<Self, ConfigError> {
        Self::from_document(Document::from_value(value)?)
    }

    /// A copy with the keys of `changes` set (checked by their rules) and
    /// validated again: how the batch runner and a sweep vary a run.
    pub fn with_values(&self, changes: &[(&str, Value)]) -> Result<Self, ConfigError> {
        let mut document = self.document.clone().ok_or_else(|| ConfigError::new("scenario", "was built in code, not from a document"))?;
        for (key, value) in changes {
            document.set(key, Some(value))?;
        }
        // A sweep over gains or delays keeps the path: it is not built (a
        // file read, a spline solved) or checked against the limits again.
        let reference = (!changes.iter().any(|(k, _)| remakes_reference(k))).then_some(&self.scenario.reference);
        let feasibility = (!changes.iter().any(|(k, _)| rechecks_feasibility(k))).then_some(&self.feasibility);
        Self::built(document, reference, feasibility)
    }

    /// [`ValidScenario::with_values`] of every row, on rayon's pool (a sweep
    /// builds thousands of runs; validated one by one they took a tenth of a
    /// short map's time on one core). The runs in the rows' order, or the
    /// first row, by index, that fails and why.
    pub fn with_values_each(&self, rows: &[Vec<(&str, Value)>]) -> Result<Vec<Self>, (usize, ConfigError)> {
        use rayon::prelude::*;
        let runs: Vec<Result<Self, ConfigError>> =
            rows.par_iter().map(|row| if row.is_empty() { Ok(self.clone()) } else { self.with_values(row) }).collect();
        runs.into_iter().enumerate().map(|(i, run)| run.map_err(|e| (i, e))).collect()
    }

    /// A copy with section `name` replaced by `table` (the keys of a whole
    /// `[reference]`, say), validated again.
    pub fn with_section(&self, name: &str, table: &Value) -> Result<Self, ConfigError> {
        let document = self.document.as_ref().ok_or_else(|| ConfigError::new("scenario", "was built in code, not from a document"))?;
        Self::from_document(document.with_section(name, table)?)
    }

    /// The reference against the robot's limits ([`Scenario::feasibility`]):
    /// the warnings (a peak above 80 % of a limit), one line each, or the
    /// refusal of a run (a peak above a limit).
    pub fn feasibility(&self) -> Result<&[String], ConfigError> {
        self.feasibility.as_deref().map_err(Clone::clone)
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The document, defaults filled in (`None` for a scenario built in code).
    pub fn document(&self) -> Option<&Document> {
        self.document.as_ref()
    }

    pub fn grid(&self) -> Grid {
        self.grid
    }

    pub fn law(&self) -> &TrackingLaw {
        &self.law
    }

    /// The tracker a sampled scenario runs, as validation built it (`None`
    /// in continuous mode).
    pub fn sampled_tracker(&self) -> Option<&Tracker> {
        self.tracker.as_ref()
    }

    /// Runs it and records every step (no validation again; a sampled run
    /// starts from a copy of [`ValidScenario::sampled_tracker`]).
    pub fn simulate(&self) -> Result<Trajectory, SimError> {
        self.feasibility()?;
        super::simulate_valid(&self.scenario, self.grid, &self.law, self.tracker.as_ref())
    }

    /// [`ValidScenario::simulate`] recording only `fields`, in one
    /// row-major [`Table`]; the recorded numbers are the same to the bit.
    pub fn simulate_table(&self, fields: &[Field]) -> Result<Table, SimError> {
        self.feasibility()?;
        super::simulate_valid_table(&self.scenario, self.grid, &self.law, self.tracker.as_ref(), fields)
    }

    /// The scenario, for the callers that take one by value.
    pub fn into_scenario(self) -> Scenario {
        self.scenario
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_file_is_the_papers_case() {
        // §V of the paper: h = 0.12 s, n = 3, λ = 4, the lemniscate
        // (0.7, 0.4, π/20), the robot at (0.7, −0.5, π/2); 60 s at 1 ms.
        let s = Scenario::paper();
        assert_eq!(s.delay, 0.12);
        assert_eq!((s.predictor.stages, s.predictor.gains.clone()), (3, vec![[4.0; 3]]));
        assert_eq!(s.reference, ReferenceSpec::Lemniscate(Lemniscate::PAPER));
        assert_eq!(s.initial_pose, [0.7, -0.5, std::f64::consts::FRAC_PI_2]);
        assert_eq!((s.duration, s.step, s.controller_gains), (60.0, 1e-3, [1.0, 5.0, 2.0]));
        assert_eq!(s.deploy, DeploySpec::default());
        assert!(s.noise.is_none() && s.actual_delay.is_none());
    }

    #[test]
    fn a_valid_scenario_varies_by_key_and_is_checked_again() {
        let v = ValidScenario::from_value(&Value::from_toml(PAPER_TOML).unwrap()).unwrap();
        assert_eq!(v.grid().steps, 60_000);
        let shorter = v.with_values(&[("simulation.duration", Value::Float(2.0)), ("predictor.stages", Value::Int(2))]).unwrap();
        assert_eq!((shorter.grid().steps, shorter.scenario().predictor.stages), (2000, 2));
        assert_eq!(v.with_values(&[("simulation.step", Value::Float(7e-4))]).unwrap_err().key, "simulation.step");
        assert_eq!(v.with_values(&[("predictor.kind", Value::Str("none".into()))]).unwrap_err().key, "predictor.stages");
        let none = v.with_values(&[("predictor.kind", Value::Str("none".into())), ("predictor.stages", Value::Int(1))]).unwrap();
        assert_eq!(none.scenario().predictor.kind, PredictorKind::None);
    }

    #[test]
    fn kinds_without_a_chain_get_one_stage_and_unit_gains() {
        let text = PAPER_TOML.replace("kind = \"subpredictor\"\nstages = 3\ngains = [4.0, 4.0, 4.0]", "kind = \"open-loop\"");
        let mut doc = Document::from_value(&Value::from_toml(&text).unwrap()).unwrap();
        let s = Scenario::from_document(&mut doc).unwrap();
        assert_eq!((s.predictor.stages, s.predictor.gains.clone()), (1, vec![[1.0; 3]]));
        assert_eq!(doc.integer("predictor.stages"), Some(1));
        let chain = PAPER_TOML.replace("stages = 3\n", "");
        let err = Scenario::from_toml(&chain).unwrap_err();
        assert_eq!((err.key.as_str(), err.problem.as_str()), ("predictor.stages", "is missing"));
    }
}
