//! delaytrack-core: delay-compensated trajectory tracking for
//! differential-drive robots.
//!
//! The system of J. A. Báez-Hernández et al.,
//! "Non-linear prediction-based trajectory tracking for non-holonomic mobile
//! robots", IEEE Access 11 (2023) 124272: a unicycle whose command arrives
//! `h` seconds late (3), a chain of `n` non-linear sub-predictors (10)–(12)
//! that estimates the body-frame state `h` ahead, and the tracking law (37)
//! acting on that estimate. Equation numbers in this crate are the paper's.
//!
//! Pure Rust: no I/O, no Python. Modules, one concept each:
//! [`model`] (1), (3)–(5); [`reference`](mod@reference) (35);
//! [`predictor`] (10)–(12); [`control`] (34), (36)–(37); [`history`] (ring
//! buffers, Hermite); [`plant`]; [`sim`] (closed-loop RK4, the paper's loop
//! in SIMD lanes where the CPU has AVX2); [`trajectory`]; [`scenario`];
//! [`stability`] (Theorem 1 (24), Corollary 1 (31), the exact margins);
//! [`batch`] (many runs on rayon, summarised, runs of one structure
//! eight at a time in SIMD lanes); [`tracker`] (the deployable
//! discrete tracker); [`sampled`] (the tracker driving the plant through a
//! zero-order hold).
//!
//! Each module imports only modules of lower layers (no cycles): the layers
//! and what each module may import are in docs/architecture.md, and
//! tests/all/architecture.rs checks the sources against them.

pub mod baselines;
pub mod batch;
pub mod control;
mod cpu;
pub mod delay_profile;
pub mod error;
mod fastmath;
pub mod history;
pub mod measurement;
pub mod model;
pub mod plant;
pub mod platoon;
pub mod predictor;
pub mod reference;
pub mod rules;
pub mod sampled;
pub mod scenario;
pub mod schema;
pub mod sim;
pub mod spline;
pub mod stability;
pub mod tracker;
pub mod trajectory;

pub use batch::{run_batch, BatchError, RunSummary, SummaryOptions};
pub use control::{CommandLimits, ErrorDefinition, TrackingLaw};
pub use error::{ConfigError, SimError};
pub use plant::{Drive, PlantSpec};
pub use platoon::{Platoon, LEADER};
pub use predictor::{InitialPrediction, NoPredictor, Past, Predictor, PredictorKind, SubpredictorChain};
pub use reference::{Circle, Joined, Lemniscate, Peak, RefPoint, Reference, ReferenceSpec, Samples, WaypointOptions, Waypoints};
pub use sampled::SampledRun;
pub use scenario::{reference_of_section, DeploySpec, SimulationMode, Timestamps, ValidScenario, PAPER_TOML};
pub use scenario::{simulate, PredictorSpec, Scenario};
pub use schema::{Document, Value};
pub use stability::{design_bounds, DesignBounds, Theorem1Bound};
pub use tracker::{PoseSample, Tracker, TrackerConfig, TrackerStats};
pub use trajectory::{Field, Table, Trajectory};
