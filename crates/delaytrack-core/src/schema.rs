//! The scenario schema: every key of a scenario file, its type, unit,
//! default and rule, defined once (docs/scenario.md is generated from
//! [`KEYS`]).
//!
//! A scenario document is a tree of plain [`Value`]s (what a TOML parser or
//! the Python binding produces). [`Document::from_value`] checks it against
//! the schema (unknown sections and keys, types, the per-key rules of
//! [`crate::rules`]) and flattens it into one value per dotted key, the
//! static defaults filled in. The cross-key rules (a step divides h/n, …)
//! and the defaults that depend on other keys are the scenario's
//! ([`crate::scenario::ValidScenario`]).

use crate::error::ConfigError;
use crate::rules;

/// How deep a document may nest, in tables and lists: 16. A scenario is
/// four levels deep at most (the document, a section, a key's list, a
/// point); every reader of a document tree (TOML here, Python values in
/// the binding) refuses a deeper one, naming the key, before its own
/// recursion can exhaust the stack.
pub const MAX_DEPTH: usize = 16;

/// A plain configuration value, as a TOML document holds it.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<Value>),
    /// Keys in the document's order.
    Table(Vec<(String, Value)>),
}

impl Value {
    /// The value as a number (an integer is one).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Self::Float(x) => Some(*x),
            Self::Int(i) => Some(*i as f64),
            _ => None,
        }
    }

    /// What kind of value this is, for messages ("a string \"x\"").
    pub(crate) fn describe(&self) -> String {
        match self {
            Self::Bool(b) => format!("a boolean {b}"),
            Self::Int(i) => format!("an integer {i}"),
            Self::Float(x) => format!("a number {x}"),
            Self::Str(s) => format!("a string {s:?}"),
            Self::List(l) => format!("a list of {} values", l.len()),
            Self::Table(_) => "a table".to_string(),
        }
    }

    fn list_of_numbers(v: &[f64]) -> Self {
        Self::List(v.iter().map(|x| Self::Float(*x)).collect())
    }
}

/// The rule a number meets (the helpers of [`crate::rules`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    Finite,
    Positive,
    NonNegative,
    /// In [0, 1).
    Fraction,
    /// Finite and not 0 (a rate whose sign is a direction).
    NonZero,
}

impl Rule {
    fn check(self, key: &str, v: f64) -> Result<f64, ConfigError> {
        match self {
            Self::Finite => rules::finite(key, v),
            Self::Positive => rules::positive(key, v),
            Self::NonNegative => rules::non_negative(key, v),
            Self::Fraction => rules::fraction(key, v),
            Self::NonZero => rules::non_zero(key, v),
        }
    }

    /// The rule in words, for the key table.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Finite => "finite",
            Self::Positive => "> 0",
            Self::NonNegative => "≥ 0",
            Self::Fraction => "in [0, 1)",
            Self::NonZero => "finite, ≠ 0",
        }
    }
}

/// What type a key's value has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    Number(Rule),
    /// An integer ≥ `min`.
    Integer {
        min: i64,
    },
    Str,
    /// One of the listed spellings.
    Choice(&'static [&'static str]),
    /// `len` numbers, each meeting the rule.
    Numbers {
        len: usize,
        rule: Rule,
    },
    /// Gain triples > 0: one triple for every stage, or a list of triples
    /// (stored as a list of lists).
    Triples,
    Bool,
    /// A list of points `[x, y]`, finite (at least one).
    Points,
    /// A list of finite numbers (at least one).
    Series,
}

impl Kind {
    /// The type in words, for the key table.
    pub fn describe(self) -> String {
        match self {
            Self::Number(_) => "number".into(),
            Self::Integer { .. } => "integer".into(),
            Self::Str | Self::Choice(_) => "string".into(),
            Self::Numbers { len, .. } => format!("{len} numbers"),
            Self::Triples => "3 numbers, or n triples".into(),
            Self::Bool => "boolean".into(),
            Self::Points => "list of [x, y]".into(),
            Self::Series => "list of numbers".into(),
        }
    }

    /// The sweep's name for the kind of one value: `"float"`, `"int"`,
    /// `"triple"` or `"str"`.
    pub fn sweep_kind(self) -> &'static str {
        match self {
            Self::Number(_) => "float",
            Self::Integer { .. } => "int",
            Self::Str | Self::Choice(_) => "str",
            Self::Numbers { .. } | Self::Triples => "triple",
            Self::Bool => "bool",
            Self::Points => "points",
            Self::Series => "series",
        }
    }
}

/// What a key is when a document leaves it out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Default {
    /// It must be given.
    Required,
    /// Unset: the option is off.
    Off(&'static str),
    Number(f64),
    Integer(i64),
    Text(&'static str),
    Flag(bool),
    /// Filled in from other keys, as described
    /// ([`crate::scenario::ValidScenario`]).
    Depends(&'static str),
}

impl Default {
    fn value(self) -> Option<Value> {
        match self {
            Self::Number(x) => Some(Value::Float(x)),
            Self::Integer(i) => Some(Value::Int(i)),
            Self::Text(s) => Some(Value::Str(s.to_string())),
            Self::Flag(b) => Some(Value::Bool(b)),
            Self::Required | Self::Off(_) | Self::Depends(_) => None,
        }
    }

    /// The default in words, for the key table.
    pub fn describe(self) -> String {
        match self {
            Self::Required => "required".into(),
            Self::Off(what) | Self::Depends(what) => what.into(),
            Self::Number(x) => format!("{x}"),
            Self::Integer(i) => format!("{i}"),
            Self::Text(s) => format!("\"{s}\""),
            Self::Flag(b) => format!("{b}"),
        }
    }
}

/// One key of a scenario file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeySpec {
    /// Dotted key, `section.name` (`name` alone for the top-level key).
    pub key: &'static str,
    pub kind: Kind,
    pub default: Default,
    /// SI unit ("" for none).
    pub unit: &'static str,
    /// The Python attribute of `delaytrack.Scenario` that holds it (""
    /// when its section is one object there, see [`SectionSpec::field`]).
    pub field: &'static str,
    /// Whether a sweep (and the batch runner) may vary it run by run.
    pub sweep: bool,
    /// `Some((key, value))`: the key belongs to that choice of another key
    /// only (`reference.radius` to `reference.kind = "circle"`); given with
    /// another, it is refused, and its default and requirement apply only
    /// with that one.
    pub only: Option<(&'static str, &'static str)>,
    /// What it means, in a line.
    pub doc: &'static str,
}

impl KeySpec {
    /// The section, `""` for a top-level key.
    pub fn section(&self) -> &'static str {
        self.key.split_once('.').map_or("", |(s, _)| s)
    }

    /// Whether the key is in `section` (`""`: a top-level key), as
    /// `section() == section` without searching the key for its dot (a
    /// scenario's build asks it of every key).
    pub fn is_in(&self, section: &str) -> bool {
        if section.is_empty() {
            return !self.key.contains('.');
        }
        self.key.len() > section.len() && self.key.as_bytes()[section.len()] == b'.' && self.key.starts_with(section)
    }

    /// The key within its section.
    pub fn name(&self) -> &'static str {
        self.key.split_once('.').map_or(self.key, |(_, n)| n)
    }

    /// Checks `value` against the key's type and rule; the value as stored
    /// (integers given for numbers become numbers; gains a list of lists).
    pub fn check(&self, value: &Value) -> Result<Value, ConfigError> {
        let key = self.key;
        let wrong = |expected: &str| ConfigError::new(key, format!("must be {expected}, not {}", value.describe()));
        match self.kind {
            Kind::Number(rule) => {
                let x = value.as_f64().ok_or_else(|| wrong("a number"))?;
                Ok(Value::Float(rule.check(key, x)?))
            }
            Kind::Integer { min } => match value {
                Value::Int(i) if *i >= min => Ok(Value::Int(*i)),
                Value::Int(i) => Err(ConfigError::new(key, format!("must be an integer >= {min}, not {i}"))),
                _ => Err(wrong(&format!("an integer >= {min}"))),
            },
            Kind::Str => match value {
                Value::Str(_) => Ok(value.clone()),
                _ => Err(wrong("a string")),
            },
            Kind::Choice(options) => match value {
                Value::Str(s) if options.contains(&s.as_str()) => Ok(value.clone()),
                Value::Str(s) => {
                    Err(ConfigError::new(key, format!("unknown value {s:?} (expected one of: {})", quoted(options).join(", "))))
                }
                _ => Err(wrong(&format!("a string, one of {}", quoted(options).join(", ")))),
            },
            Kind::Numbers { len, rule } => Ok(Value::list_of_numbers(&numbers(key, value, len, rule)?)),
            Kind::Triples => {
                let triples = match value {
                    Value::List(items) if !items.is_empty() && items.iter().all(|v| matches!(v, Value::List(_))) => {
                        items.iter().map(|t| numbers(key, t, 3, Rule::Positive)).collect::<Result<Vec<_>, _>>()?
                    }
                    _ => vec![numbers(key, value, 3, Rule::Positive)?],
                };
                Ok(Value::List(triples.iter().map(|t| Value::list_of_numbers(t)).collect()))
            }
            Kind::Bool => match value {
                Value::Bool(_) => Ok(value.clone()),
                _ => Err(wrong("true or false")),
            },
            Kind::Points => match value {
                Value::List(items) if !items.is_empty() => Ok(Value::List(
                    items
                        .iter()
                        .enumerate()
                        .map(|(i, p)| {
                            numbers(key, p, 2, Rule::Finite)
                                .map(|xy| Value::list_of_numbers(&xy))
                                .map_err(|e| ConfigError::new(key, format!("point {}: {}", i + 1, e.problem)))
                        })
                        .collect::<Result<_, _>>()?,
                )),
                _ => Err(wrong("a list of points [x, y]")),
            },
            Kind::Series => match value {
                Value::List(items) if !items.is_empty() => Ok(Value::list_of_numbers(&numbers(key, value, items.len(), Rule::Finite)?)),
                _ => Err(wrong("a list of numbers")),
            },
        }
    }
}

fn quoted(options: &[&str]) -> Vec<String> {
    options.iter().map(|o| format!("\"{o}\"")).collect()
}

/// `len` numbers meeting `rule`, from a list.
fn numbers(key: &str, value: &Value, len: usize, rule: Rule) -> Result<Vec<f64>, ConfigError> {
    let Value::List(items) = value else {
        return Err(ConfigError::new(key, format!("must be a list of {len} numbers, not {}", value.describe())));
    };
    if items.len() != len {
        return Err(ConfigError::new(key, format!("must have {len} numbers, not {}", items.len())));
    }
    items
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let x = v
                .as_f64()
                .ok_or_else(|| ConfigError::new(key, format!("must be a list of {len} numbers; entry {} is {}", i + 1, v.describe())))?;
            rule.check(key, x).map_err(|e| ConfigError::new(key, format!("entry {} {}", i + 1, e.problem)))
        })
        .collect()
}

/// One `[section]` of a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SectionSpec {
    pub name: &'static str,
    /// A file must have it.
    pub required: bool,
    /// Absent, the whole section is off (its keys get no defaults): `[noise]`.
    pub off_when_absent: bool,
    /// The Python attribute of `delaytrack.Scenario` that holds the section
    /// as one object ("" when its keys are attributes of their own).
    pub field: &'static str,
    pub doc: &'static str,
}

/// The sections, in file order.
pub const SECTIONS: &[SectionSpec] = &[
    SectionSpec { name: "robot", required: true, off_when_absent: false, field: "", doc: "the robot: its initial pose and command limits" },
    SectionSpec { name: "delay", required: true, off_when_absent: false, field: "", doc: "the input delay h of (3) and its variations" },
    SectionSpec {
        name: "noise",
        required: false,
        off_when_absent: true,
        field: "noise",
        doc: "pose measurement noise, zero-mean Gaussian, held over each step, seeded (a seed draws the same noise on every platform; absent: exact poses)",
    },
    SectionSpec { name: "reference", required: true, off_when_absent: false, field: "reference", doc: "the desired path ξd(t)" },
    SectionSpec {
        name: "predictor",
        required: true,
        off_when_absent: false,
        field: "",
        doc: "what estimates ξr(t + h): the chain (10)–(12) or a baseline",
    },
    SectionSpec { name: "controller", required: true, off_when_absent: false, field: "", doc: "the tracking law (37)" },
    SectionSpec { name: "simulation", required: true, off_when_absent: false, field: "", doc: "how the closed loop is run" },
    SectionSpec {
        name: "plant",
        required: false,
        off_when_absent: false,
        field: "plant",
        doc: "what a real robot does to the command (Remark 5; all off by default)",
    },
];

/// The predictor kinds (`predictor.kind`).
pub const PREDICTOR_KINDS: &[&str] = &["subpredictor", "none", "open-loop", "alvarez-aguirre"];
/// The reference kinds (`reference.kind`).
pub const REFERENCE_KINDS: &[&str] = &["lemniscate", "circle", "waypoints", "file", "samples"];

const LEMNISCATE: Option<(&str, &str)> = Some(("reference.kind", "lemniscate"));
const CIRCLE: Option<(&str, &str)> = Some(("reference.kind", "circle"));
const WAYPOINTS: Option<(&str, &str)> = Some(("reference.kind", "waypoints"));
const FILE: Option<(&str, &str)> = Some(("reference.kind", "file"));
const SAMPLES: Option<(&str, &str)> = Some(("reference.kind", "samples"));

/// Every key of a scenario file, in file order: the one definition the
/// reader, the binding, the sweep and the docs' key table use.
pub const KEYS: &[KeySpec] = &[
    KeySpec {
        key: "name",
        kind: Kind::Str,
        default: Default::Depends("the file's name"),
        unit: "",
        field: "name",
        sweep: false,
        only: None,
        doc: "a label for plots and tables",
    },
    KeySpec {
        key: "robot.initial_pose",
        kind: Kind::Numbers { len: 3, rule: Rule::Finite },
        default: Default::Required,
        unit: "m, m, rad",
        field: "initial_pose",
        sweep: true,
        only: None,
        doc: "(x, y, θ) at t = 0; the robot is at rest before",
    },
    KeySpec {
        key: "robot.max_linear_speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "m/s",
        field: "max_linear_speed",
        sweep: true,
        only: None,
        doc: "the law's command saturation",
    },
    KeySpec {
        key: "robot.max_angular_speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "rad/s",
        field: "max_angular_speed",
        sweep: true,
        only: None,
        doc: "the law's command saturation",
    },
    KeySpec {
        key: "robot.max_linear_accel",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "m/s²",
        field: "max_linear_accel",
        sweep: true,
        only: None,
        doc: "the tracker's acceleration limit: each tick v changes by at most this × Ts from the last command sent, and the chain is fed \
              the limited command (as Nav2's velocity smoother does); sampled mode and the tracker only: the continuous loop refuses it",
    },
    KeySpec {
        key: "robot.max_angular_accel",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "rad/s²",
        field: "max_angular_accel",
        sweep: true,
        only: None,
        doc: "the same for ω: each tick it changes by at most this × Ts; sampled mode and the tracker only",
    },
    KeySpec {
        key: "delay.input",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "s",
        field: "delay",
        sweep: true,
        only: None,
        doc: "the input delay h the predictor is designed for",
    },
    KeySpec {
        key: "delay.actual",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Off("`delay.input`"),
        unit: "s",
        field: "actual_delay",
        sweep: true,
        only: None,
        doc: "the delay the plant really applies (0: none), a whole number of steps (sampled: of control periods)",
    },
    KeySpec {
        key: "delay.change_at",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Off("no change"),
        unit: "s",
        field: "delay_change_at",
        sweep: true,
        only: None,
        doc: "when the plant's delay steps to `delay.change_to` (sampled only; with `delay.change_to`)",
    },
    KeySpec {
        key: "delay.change_to",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Off("no change"),
        unit: "s",
        field: "delay_change_to",
        sweep: true,
        only: None,
        doc: "the plant's delay from `delay.change_at` on; need not be whole control periods: the command in effect at t is the one \
              sent at or before t − d(t)",
    },
    KeySpec {
        key: "delay.drift",
        kind: Kind::Number(Rule::Finite),
        default: Default::Number(0.0),
        unit: "s/s",
        field: "delay_drift",
        sweep: true,
        only: None,
        doc: "the plant's delay changes at this rate from t = 0: d(t) = max(0, d₀(t) + drift·t), d₀ `delay.actual`, then \
              `delay.change_to` (sampled only)",
    },
    KeySpec {
        key: "delay.jitter",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Number(0.0),
        unit: "s",
        field: "jitter",
        sweep: true,
        only: None,
        doc: "pose latency uniform in [0, J); > 0 only with `simulation.mode = \"sampled\"`",
    },
    KeySpec {
        key: "delay.jitter_seed",
        kind: Kind::Integer { min: 0 },
        default: Default::Integer(0),
        unit: "",
        field: "jitter_seed",
        sweep: true,
        only: None,
        doc: "seed of the latency draws",
    },
    KeySpec {
        key: "noise.position",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Number(0.0),
        unit: "m",
        field: "",
        sweep: true,
        only: None,
        doc: "σ of the position noise",
    },
    KeySpec {
        key: "noise.heading",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Number(0.0),
        unit: "rad",
        field: "",
        sweep: true,
        only: None,
        doc: "σ of the heading noise",
    },
    KeySpec {
        key: "noise.seed",
        kind: Kind::Integer { min: 0 },
        default: Default::Integer(0),
        unit: "",
        field: "",
        sweep: true,
        only: None,
        doc: "seed of the noise draws",
    },
    KeySpec {
        key: "reference.kind",
        kind: Kind::Choice(REFERENCE_KINDS),
        default: Default::Required,
        unit: "",
        field: "",
        sweep: false,
        only: None,
        doc: "the path: `\"lemniscate\"`, xd = A cos(pt), yd = B sin(2pt) (35); `\"circle\"`, driven forward at a constant rate; \
              `\"waypoints\"`, a smooth curve through points at a cruise speed; `\"file\"`, timed samples t, x, y from a CSV file; \
              `\"samples\"`, timed samples given in the document",
    },
    KeySpec {
        key: "reference.A",
        kind: Kind::Number(Rule::Finite),
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: true,
        only: LEMNISCATE,
        doc: "the lemniscate's x amplitude (A and B not both 0)",
    },
    KeySpec {
        key: "reference.B",
        kind: Kind::Number(Rule::Finite),
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: true,
        only: LEMNISCATE,
        doc: "the lemniscate's y amplitude",
    },
    KeySpec {
        key: "reference.p",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "rad/s",
        field: "",
        sweep: true,
        only: LEMNISCATE,
        doc: "the lemniscate's angular rate",
    },
    KeySpec {
        key: "reference.center",
        kind: Kind::Numbers { len: 2, rule: Rule::Finite },
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: true,
        only: CIRCLE,
        doc: "the circle's centre (cx, cy)",
    },
    KeySpec {
        key: "reference.radius",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: true,
        only: CIRCLE,
        doc: "the circle's radius R; vd = R·|rate|",
    },
    KeySpec {
        key: "reference.rate",
        kind: Kind::Number(Rule::NonZero),
        default: Default::Required,
        unit: "rad/s",
        field: "",
        sweep: true,
        only: CIRCLE,
        doc: "the angular rate, ωd (> 0: counter-clockwise)",
    },
    KeySpec {
        key: "reference.phase",
        kind: Kind::Number(Rule::Finite),
        default: Default::Number(0.0),
        unit: "rad",
        field: "",
        sweep: true,
        only: CIRCLE,
        doc: "the angle of the point at t = 0: (cx + R cos φ, cy + R sin φ)",
    },
    KeySpec {
        key: "reference.points",
        kind: Kind::Points,
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: false,
        only: WAYPOINTS,
        doc: "the points [x, y] the curve passes through, in order (at least 2; 3 when closed; no two consecutive equal)",
    },
    KeySpec {
        key: "reference.speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "m/s",
        field: "",
        sweep: true,
        only: WAYPOINTS,
        doc: "the cruise speed: vd ≤ speed (lower where the robot's limits or the turns ask for it)",
    },
    KeySpec {
        key: "reference.accel",
        kind: Kind::Number(Rule::Positive),
        default: Default::Number(0.5),
        unit: "m/s²",
        field: "",
        sweep: true,
        only: WAYPOINTS,
        doc: "the largest acceleration of the reference point, turns included",
    },
    KeySpec {
        key: "reference.closed",
        kind: Kind::Bool,
        default: Default::Flag(false),
        unit: "",
        field: "",
        sweep: false,
        only: WAYPOINTS,
        doc: "true: through the points again and again (a closed curve); false: from rest at the first to rest at the last",
    },
    KeySpec {
        key: "reference.start",
        kind: Kind::Number(Rule::NonNegative),
        default: Default::Number(0.0),
        unit: "s",
        field: "",
        sweep: true,
        only: WAYPOINTS,
        doc: "when the reference sets off from rest at the first point",
    },
    KeySpec {
        key: "reference.path",
        kind: Kind::Str,
        default: Default::Required,
        unit: "",
        field: "",
        sweep: false,
        only: FILE,
        doc: "a CSV file of rows t, x, y (s, m, m; relative to the scenario file), t increasing, at least 6 rows, covering the run and h",
    },
    KeySpec {
        key: "reference.t",
        kind: Kind::Series,
        default: Default::Required,
        unit: "s",
        field: "",
        sweep: false,
        only: SAMPLES,
        doc: "the sample times, increasing (at least 2)",
    },
    KeySpec {
        key: "reference.x",
        kind: Kind::Series,
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: false,
        only: SAMPLES,
        doc: "the samples' x",
    },
    KeySpec {
        key: "reference.y",
        kind: Kind::Series,
        default: Default::Required,
        unit: "m",
        field: "",
        sweep: false,
        only: SAMPLES,
        doc: "the samples' y",
    },
    KeySpec {
        key: "reference.theta",
        kind: Kind::Series,
        default: Default::Depends("none: the path's tangent"),
        unit: "rad",
        field: "",
        sweep: false,
        only: SAMPLES,
        doc: "the samples' headings (optional): the reference moves along the path in the direction nearer them, backing where \
              the path runs against them, and turning to them below 0.02 m/s",
    },
    KeySpec {
        key: "predictor.kind",
        kind: Kind::Choice(PREDICTOR_KINDS),
        default: Default::Text("subpredictor"),
        unit: "",
        field: "predictor",
        sweep: true,
        only: None,
        doc: "the chain (10)–(12); `\"none\"` (the law on the measured state), `\"open-loop\"` (the pose carried over the last h of \
              commands), `\"alvarez-aguirre\"` (the predictor-observer of the paper's [25]); sampled mode: the first two",
    },
    KeySpec {
        key: "predictor.stages",
        kind: Kind::Integer { min: 1 },
        default: Default::Depends("required for the chain; 1 for the other kinds"),
        unit: "",
        field: "stages",
        sweep: true,
        only: None,
        doc: "n, the number of sub-predictors (h̄ = h/n); only 1 for the other kinds",
    },
    KeySpec {
        key: "predictor.gains",
        kind: Kind::Triples,
        default: Default::Depends("required for the chain and `\"alvarez-aguirre\"`; unused by `\"none\"`, `\"open-loop\"`"),
        unit: "1/s",
        field: "predictor_gains",
        sweep: true,
        only: None,
        doc: "(λj1, λj2, λj3): one triple for every stage, or one per stage",
    },
    KeySpec {
        key: "predictor.initial",
        kind: Kind::Choice(&["zero", "measured"]),
        default: Default::Text("zero"),
        unit: "",
        field: "initial",
        sweep: true,
        only: None,
        doc: "ŵj(0) = 0, or ŵj(0) = ξr(0)",
    },
    KeySpec {
        key: "controller.gains",
        kind: Kind::Numbers { len: 3, rule: Rule::Positive },
        default: Default::Required,
        unit: "k1, k3: 1/s; k2: rad/m²",
        field: "controller_gains",
        sweep: true,
        only: None,
        doc: "(k1, k2, k3) of (37)",
    },
    KeySpec {
        key: "controller.error",
        kind: Kind::Choice(&["paper", "robot-frame"]),
        default: Default::Text("paper"),
        unit: "",
        field: "error",
        sweep: true,
        only: None,
        doc: "the tracking error: the paper's (34), or Kanayama's robot-frame error",
    },
    KeySpec {
        key: "simulation.duration",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "s",
        field: "duration",
        sweep: true,
        only: None,
        doc: "run length, a whole number of steps (sampled: of control periods)",
    },
    KeySpec {
        key: "simulation.step",
        kind: Kind::Number(Rule::Positive),
        default: Default::Required,
        unit: "s",
        field: "step",
        sweep: true,
        only: None,
        doc: "the RK4 step; divides h/n (sampled: the plant's sub-step, divides `control_period`)",
    },
    KeySpec {
        key: "simulation.mode",
        kind: Kind::Choice(&["continuous", "sampled"]),
        default: Default::Text("continuous"),
        unit: "",
        field: "mode",
        sweep: true,
        only: None,
        doc: "the delay-differential loop, or the discrete `Tracker` driving the plant through a zero-order hold",
    },
    KeySpec {
        key: "simulation.control_period",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("required when sampled"),
        unit: "s",
        field: "control_period",
        sweep: true,
        only: None,
        doc: "Ts, sampled mode only; h and h̄ = h/n whole numbers of it",
    },
    KeySpec {
        key: "simulation.timestamps",
        kind: Kind::Choice(&["latest", "fixed-age"]),
        default: Default::Text("latest"),
        unit: "",
        field: "timestamps",
        sweep: true,
        only: None,
        doc: "the newest pose taken as current, or poses buffered to a fixed age D ≥ the jitter (sampled only)",
    },
    KeySpec {
        key: "plant.command_resolution",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("none"),
        unit: "m/s, rad/s",
        field: "",
        sweep: true,
        only: None,
        doc: "truncation of the command to this grid (Turtlebot3: 0.01)",
    },
    KeySpec {
        key: "plant.max_linear_speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "m/s",
        field: "",
        sweep: true,
        only: None,
        doc: "the robot's clamp (Waffle Pi: 0.26)",
    },
    KeySpec {
        key: "plant.max_angular_speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "rad/s",
        field: "",
        sweep: true,
        only: None,
        doc: "the robot's clamp (Waffle Pi: 1.82)",
    },
    KeySpec {
        key: "plant.lag",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("none"),
        unit: "s",
        field: "",
        sweep: true,
        only: None,
        doc: "first-order actuator lag τ",
    },
    KeySpec {
        key: "plant.drive",
        kind: Kind::Choice(&["unicycle", "differential"]),
        default: Default::Text("unicycle"),
        unit: "",
        field: "",
        sweep: true,
        only: None,
        doc: "the command as the body velocity, or two wheels",
    },
    KeySpec {
        key: "plant.wheel_radius",
        kind: Kind::Number(Rule::Positive),
        default: Default::Number(crate::plant::WAFFLE_PI_WHEEL_RADIUS),
        unit: "m",
        field: "",
        sweep: true,
        only: None,
        doc: "r (differential drive)",
    },
    KeySpec {
        key: "plant.wheel_separation",
        kind: Kind::Number(Rule::Positive),
        default: Default::Number(crate::plant::WAFFLE_PI_WHEEL_SEPARATION),
        unit: "m",
        field: "",
        sweep: true,
        only: None,
        doc: "L (differential drive)",
    },
    KeySpec {
        key: "plant.max_wheel_speed",
        kind: Kind::Number(Rule::Positive),
        default: Default::Off("unlimited"),
        unit: "rad/s",
        field: "",
        sweep: true,
        only: None,
        doc: "each wheel's clamp (differential drive)",
    },
    KeySpec {
        key: "plant.drop_rate",
        kind: Kind::Number(Rule::Fraction),
        default: Default::Number(0.0),
        unit: "",
        field: "",
        sweep: true,
        only: None,
        doc: "probability that a pose sample is lost; > 0 only when sampled",
    },
    KeySpec {
        key: "plant.drop_seed",
        kind: Kind::Integer { min: 0 },
        default: Default::Integer(0),
        unit: "",
        field: "",
        sweep: true,
        only: None,
        doc: "seed of the drops",
    },
];

/// The spec of a dotted key.
pub fn key_spec(key: &str) -> Option<&'static KeySpec> {
    key_index(key).map(|i| &KEYS[i])
}

/// Where `key` is in [`KEYS`], by a table built once: building a
/// scenario looks up most keys, and a sweep builds thousands. The table is
/// fixed, so a key that collides on purpose slows only its own lookup: it
/// hashes with FxHash, eight bytes a multiply, not SipHash.
fn key_index(key: &str) -> Option<usize> {
    static INDEX: std::sync::LazyLock<rustc_hash::FxHashMap<&'static str, usize>> =
        std::sync::LazyLock::new(|| KEYS.iter().enumerate().map(|(i, k)| (k.key, i)).collect());
    INDEX.get(key).copied()
}

/// Whether `spec` belongs to the document's choices (see [`KeySpec::only`]).
fn applies(spec: &KeySpec, values: &[Option<Value>]) -> bool {
    spec.only.is_none_or(|(key, choice)| matches!(key_index(key).and_then(|i| values[i].as_ref()), Some(Value::Str(s)) if s == choice))
}

fn not_here(spec: &KeySpec) -> ConfigError {
    let (key, choice) = spec.only.unwrap_or_default();
    ConfigError::new(spec.key, format!("applies only with {key} = \"{choice}\""))
}

/// A scenario document checked key by key: one value per dotted key of
/// [`KEYS`] (`None`: absent, no static default).
#[derive(Debug, Clone, PartialEq)]
pub struct Document {
    values: Vec<Option<Value>>,
}

impl Document {
    /// Checks a document tree (the top-level table) against the schema:
    /// unknown sections and keys, missing required sections and keys, each
    /// value's type and rule. Static defaults are filled in; `[noise]` keys
    /// only when the section is there.
    pub fn from_value(doc: &Value) -> Result<Self, ConfigError> {
        let Value::Table(top) = doc else {
            return Err(ConfigError::new("scenario", format!("must be a table of sections, not {}", doc.describe())));
        };
        let mut values: Vec<Option<Value>> = vec![None; KEYS.len()];
        let mut present = [false; SECTIONS.len()];
        for (name, value) in top {
            if let Some(i) = key_index(name).filter(|_| !name.contains('.')) {
                values[i] = Some(KEYS[i].check(value)?);
                continue;
            }
            let Some(s) = SECTIONS.iter().position(|s| s.name == name) else {
                let names: Vec<&str> = SECTIONS.iter().map(|s| s.name).collect();
                let expected = format!("expected name or one of: {}", names.join(", "));
                if name.is_empty() {
                    return Err(ConfigError::new("scenario", format!("has a key with an empty name ({expected})")));
                }
                return Err(ConfigError::new(name.as_str(), format!("unknown key ({expected})")));
            };
            let Value::Table(entries) = value else {
                return Err(ConfigError::new(name.as_str(), format!("must be a table ([{name}]), not {}", value.describe())));
            };
            present[s] = true;
            for (k, v) in entries {
                let dotted = format!("{name}.{k}");
                let Some(i) = key_index(&dotted) else {
                    let mut known: Vec<&str> = KEYS.iter().filter(|spec| spec.section() == name).map(|spec| spec.name()).collect();
                    known.sort_unstable();
                    return Err(ConfigError::new(dotted, format!("unknown key (expected one of: {})", known.join(", "))));
                };
                values[i] = Some(KEYS[i].check(v)?);
            }
        }
        for (s, section) in SECTIONS.iter().enumerate() {
            if section.required && !present[s] {
                return Err(ConfigError::new(section.name, "section is missing"));
            }
        }
        for (i, spec) in KEYS.iter().enumerate() {
            if !applies(spec, &values) {
                if values[i].is_some() {
                    return Err(not_here(spec));
                }
                continue;
            }
            let section_on =
                SECTIONS.iter().position(|s| s.name == spec.section()).is_none_or(|s| present[s] || !SECTIONS[s].off_when_absent);
            if values[i].is_none() && section_on {
                if spec.default == Default::Required {
                    return Err(ConfigError::new(spec.key, "is missing"));
                }
                values[i] = spec.default.value();
            }
        }
        Ok(Self { values })
    }

    /// The value of `key` (`None`: absent, or not a key).
    pub fn get(&self, key: &str) -> Option<&Value> {
        key_index(key).and_then(|i| self.values[i].as_ref())
    }

    /// Sets `key` to `value` (checked by the key's type and rule), or
    /// removes it (`None`). Setting a `[noise]` key turns the noise on, its
    /// other keys at their defaults (σ = 0, seed 0).
    pub fn set(&mut self, key: &str, value: Option<&Value>) -> Result<(), ConfigError> {
        let i = key_index(key).ok_or_else(|| ConfigError::new(key, "is not a scenario key"))?;
        if value.is_some() && !applies(&KEYS[i], &self.values) {
            return Err(not_here(&KEYS[i]));
        }
        self.values[i] = value.map(|v| KEYS[i].check(v)).transpose()?;
        let section = KEYS[i].section();
        if value.is_some() && SECTIONS.iter().any(|s| s.name == section && s.off_when_absent) {
            for (j, spec) in KEYS.iter().enumerate() {
                if spec.is_in(section) && self.values[j].is_none() {
                    self.values[j] = spec.default.value();
                }
            }
        }
        Ok(())
    }

    /// Fills `key` (a default that depends on other keys) if it is absent.
    pub(crate) fn fill(&mut self, key: &str, value: Value) {
        if let Some(i) = key_index(key) {
            self.values[i].get_or_insert(value);
        }
    }

    /// Whether `section`'s keys are there (`[noise]` is off when absent).
    pub fn has_section(&self, section: &str) -> bool {
        KEYS.iter().zip(&self.values).any(|(k, v)| k.is_in(section) && v.is_some())
    }

    /// The document as a tree again: sections in file order, absent keys
    /// left out.
    pub fn to_value(&self) -> Value {
        let mut top: Vec<(String, Value)> = Vec::new();
        for (spec, value) in KEYS.iter().zip(&self.values) {
            let Some(value) = value else { continue };
            let section = spec.section();
            if section.is_empty() {
                top.push((spec.key.to_string(), value.clone()));
                continue;
            }
            let at = match top.iter().position(|(name, _)| name == section) {
                Some(at) => at,
                None => {
                    top.push((section.to_string(), Value::Table(Vec::new())));
                    top.len() - 1
                }
            };
            if let Value::Table(entries) = &mut top[at].1 {
                entries.push((spec.name().to_string(), value.clone()));
            }
        }
        Value::Table(top)
    }

    // Typed reads for the scenario builder: the schema has checked the type.

    pub(crate) fn number(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(Value::as_f64)
    }

    pub(crate) fn integer(&self, key: &str) -> Option<i64> {
        match self.get(key) {
            Some(Value::Int(i)) => Some(*i),
            _ => None,
        }
    }

    pub(crate) fn text(&self, key: &str) -> Option<&str> {
        match self.get(key) {
            Some(Value::Str(s)) => Some(s),
            _ => None,
        }
    }

    pub(crate) fn numbers2(&self, key: &str) -> Option<[f64; 2]> {
        match self.get(key) {
            Some(Value::List(l)) if l.len() == 2 => Some([l[0].as_f64()?, l[1].as_f64()?]),
            _ => None,
        }
    }

    pub(crate) fn numbers3(&self, key: &str) -> Option<[f64; 3]> {
        match self.get(key) {
            Some(Value::List(l)) if l.len() == 3 => Some([l[0].as_f64()?, l[1].as_f64()?, l[2].as_f64()?]),
            _ => None,
        }
    }

    pub(crate) fn flag(&self, key: &str) -> Option<bool> {
        match self.get(key) {
            Some(Value::Bool(b)) => Some(*b),
            _ => None,
        }
    }

    pub(crate) fn series(&self, key: &str) -> Option<Vec<f64>> {
        match self.get(key) {
            Some(Value::List(l)) => l.iter().map(Value::as_f64).collect(),
            _ => None,
        }
    }

    pub(crate) fn points(&self, key: &str) -> Option<Vec<[f64; 2]>> {
        match self.get(key) {
            Some(Value::List(l)) => l
                .iter()
                .map(|p| match p {
                    Value::List(p) if p.len() == 2 => Some([p[0].as_f64()?, p[1].as_f64()?]),
                    _ => None,
                })
                .collect(),
            _ => None,
        }
    }

    /// A copy with section `name` replaced by `table` (a [`Value::Table`]
    /// of its keys), checked again as a whole document: how a whole
    /// `[reference]` is swapped.
    pub fn with_section(&self, name: &str, table: &Value) -> Result<Self, ConfigError> {
        if !SECTIONS.iter().any(|s| s.name == name) {
            return Err(ConfigError::new(name, "is not a section"));
        }
        let Value::Table(mut top) = self.to_value() else { unreachable!("a document is a table") };
        match top.iter_mut().find(|(n, _)| n == name) {
            Some(entry) => entry.1 = table.clone(),
            None => top.push((name.to_string(), table.clone())),
        }
        Self::from_value(&Value::Table(top))
    }

    pub(crate) fn triples(&self, key: &str) -> Option<Vec<[f64; 3]>> {
        match self.get(key) {
            Some(Value::List(l)) => l
                .iter()
                .map(|t| match t {
                    Value::List(t) if t.len() == 3 => Some([t[0].as_f64()?, t[1].as_f64()?, t[2].as_f64()?]),
                    _ => None,
                })
                .collect(),
            _ => None,
        }
    }
}

/// The key table of docs/scenario.md, as Markdown, from [`SECTIONS`] and
/// [`KEYS`].
pub fn markdown_table() -> String {
    let mut out = String::from("| key | type | default | unit | rule | meaning |\n|---|---|---|---|---|---|\n");
    for spec in KEYS {
        let rule = match spec.kind {
            Kind::Number(rule) | Kind::Numbers { rule, .. } => rule.describe().to_string(),
            Kind::Integer { min } => format!("≥ {min}"),
            Kind::Choice(options) => quoted(options).iter().map(|o| format!("`{o}`")).collect::<Vec<_>>().join(", "),
            Kind::Triples => "> 0".into(),
            Kind::Points | Kind::Series => "finite".into(),
            Kind::Str | Kind::Bool => String::new(),
        };
        let mut default = match spec.default {
            Default::Text(s) => format!("`\"{s}\"`"),
            d => d.describe(),
        };
        if let Some((key, choice)) = spec.only {
            default = format!("{default}, with `{key} = \"{choice}\"` only");
        }
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            spec.key,
            spec.kind.describe(),
            default,
            spec.unit,
            rule,
            spec.doc.replace('|', "\\|")
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(entries: &[(&str, Value)]) -> Value {
        Value::Table(entries.iter().map(|(k, v)| (k.to_string(), v.clone())).collect())
    }

    fn nums(v: &[f64]) -> Value {
        Value::list_of_numbers(v)
    }

    #[test]
    fn every_key_is_in_a_known_section_once() {
        for (i, spec) in KEYS.iter().enumerate() {
            assert!(spec.section().is_empty() || SECTIONS.iter().any(|s| s.name == spec.section()), "{}", spec.key);
            assert!(!KEYS[..i].iter().any(|k| k.key == spec.key), "{} twice", spec.key);
            assert_eq!(key_index(spec.key), Some(i), "{}", spec.key);
            for section in SECTIONS.iter().map(|s| s.name).chain(["", "predicto", "predictor.gains"]) {
                assert_eq!(spec.is_in(section), spec.section() == section, "{} in {section:?}", spec.key);
            }
            // A key of a section held as one object has no field of its
            // own; every other key has one.
            let object = SECTIONS.iter().any(|s| s.name == spec.section() && !s.field.is_empty());
            assert_eq!(spec.field.is_empty(), object, "{}", spec.key);
        }
        assert_eq!(key_index("predictor"), None);
        assert_eq!(key_index("predictor.gain"), None);
    }

    #[test]
    fn a_document_is_checked_and_filled() {
        let doc = table(&[
            ("robot", table(&[("initial_pose", nums(&[0.0, 0.0, 0.0]))])),
            ("delay", table(&[("input", Value::Int(1))])),
            (
                "reference",
                table(&[("kind", Value::Str("lemniscate".into())), ("A", Value::Int(1)), ("B", Value::Int(1)), ("p", Value::Float(0.1))]),
            ),
            ("predictor", table(&[("stages", Value::Int(2)), ("gains", nums(&[1.0, 2.0, 3.0]))])),
            ("controller", table(&[("gains", nums(&[1.0, 5.0, 2.0]))])),
            ("simulation", table(&[("duration", Value::Int(2)), ("step", Value::Float(0.01))])),
        ]);
        let d = Document::from_value(&doc).unwrap();
        assert_eq!(d.get("delay.input"), Some(&Value::Float(1.0)));
        assert_eq!(d.triples("predictor.gains"), Some(vec![[1.0, 2.0, 3.0]]));
        assert_eq!(d.text("predictor.kind"), Some("subpredictor"));
        assert_eq!(d.number("plant.wheel_radius"), Some(crate::plant::WAFFLE_PI_WHEEL_RADIUS));
        assert!(!d.has_section("noise") && d.get("noise.seed").is_none());
        // The tree it gives back reads as the same document.
        assert_eq!(Document::from_value(&d.to_value()).unwrap(), d);
        // Setting one noise key turns the noise on.
        let mut on = d.clone();
        on.set("noise.seed", Some(&Value::Int(3))).unwrap();
        assert_eq!(on.number("noise.position"), Some(0.0));
        assert_eq!(on.set("noise.seed", Some(&Value::Int(-1))).unwrap_err().key, "noise.seed");
    }

    #[test]
    fn keys_of_one_kind_are_refused_with_another() {
        let circle = |extra: &[(&str, Value)]| {
            let mut reference = vec![
                ("kind", Value::Str("circle".into())),
                ("center", nums(&[0.0, 0.0])),
                ("radius", Value::Float(1.0)),
                ("rate", Value::Float(0.2)),
            ];
            reference.extend(extra.iter().cloned());
            table(&[
                ("robot", table(&[("initial_pose", nums(&[0.0, 0.0, 0.0]))])),
                ("delay", table(&[("input", Value::Float(0.1))])),
                ("reference", table(&reference)),
                ("predictor", table(&[("stages", Value::Int(1)), ("gains", nums(&[1.0, 1.0, 1.0]))])),
                ("controller", table(&[("gains", nums(&[1.0, 5.0, 2.0]))])),
                ("simulation", table(&[("duration", Value::Int(1)), ("step", Value::Float(0.01))])),
            ])
        };
        let d = Document::from_value(&circle(&[])).unwrap();
        assert_eq!(d.number("reference.phase"), Some(0.0));
        assert!(d.get("reference.A").is_none());
        let e = Document::from_value(&circle(&[("A", Value::Float(0.7))])).unwrap_err();
        assert_eq!((e.key.as_str(), e.problem.as_str()), ("reference.A", "applies only with reference.kind = \"lemniscate\""));
        assert_eq!(Document::from_value(&circle(&[("rate", Value::Float(0.0))])).unwrap_err().key, "reference.rate");
        let mut d = d;
        assert_eq!(d.set("reference.p", Some(&Value::Float(0.1))).unwrap_err().key, "reference.p");
    }

    #[test]
    fn wrong_values_name_their_key() {
        let pose = KeySpec { ..*key_spec("robot.initial_pose").unwrap() };
        assert_eq!(pose.check(&nums(&[1.0, 2.0])).unwrap_err().problem, "must have 3 numbers, not 2");
        assert_eq!(pose.check(&Value::Str("origin".into())).unwrap_err().problem, "must be a list of 3 numbers, not a string \"origin\"");
        let stages = key_spec("predictor.stages").unwrap();
        assert_eq!(stages.check(&Value::Float(2.0)).unwrap_err().problem, "must be an integer >= 1, not a number 2");
        assert_eq!(stages.check(&Value::Int(0)).unwrap_err().problem, "must be an integer >= 1, not 0");
        let gains = key_spec("predictor.gains").unwrap();
        assert_eq!(
            gains.check(&Value::List(vec![nums(&[1.0; 3]), nums(&[1.0, -1.0, 1.0])])).unwrap_err().problem,
            "entry 2 must be a finite number > 0, not -1"
        );
        let kind = key_spec("predictor.kind").unwrap();
        assert!(kind.check(&Value::Str("smith".into())).unwrap_err().problem.starts_with("unknown value \"smith\""));
    }

    #[test]
    fn an_unknown_key_is_named_on_one_line() {
        // Control characters in a key the schema does not know are shown
        // escaped; a known section's name and printable text are as given.
        let table = |entries: Vec<(&str, Value)>| Value::Table(entries.into_iter().map(|(k, v)| (k.to_string(), v)).collect());
        let cases = [
            (table(vec![("\n", Value::Bool(false))]), "\\n"),
            (table(vec![("controller", table(vec![("\n", Value::Bool(false))]))]), "controller.\\n"),
            (table(vec![("noise", table(vec![("a\u{0}b\tc", Value::Int(1))]))]), "noise.a\\0b\\tc"),
            (table(vec![("plant", table(vec![("rayon", Value::Int(1))]))]), "plant.rayon"),
            (table(vec![("colour", Value::Int(1))]), "colour"),
            (table(vec![("a\"b\\c é\u{1b}", Value::Int(1))]), "a\"b\\c é\\u{1b}"),
        ];
        for (doc, key) in cases {
            let e = Document::from_value(&doc).unwrap_err();
            assert_eq!(e.key, key, "{e}");
            assert!(e.problem.starts_with("unknown key") && !e.to_string().contains('\n'), "{e}");
        }
    }
}
