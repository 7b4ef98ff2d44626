//! A scenario: the plain configuration of one closed-loop run
//! (docs/scenario.md), validated once here, and [`simulate`], which runs it.
//!
//! Every refusal is a [`ConfigError`] naming the scenario key. The keys, their
//! types and per-key rules are [`crate::schema`]'s; this module holds the
//! rules that join several keys and builds the loop from the result.

mod document;
pub use document::{reference_of_section, ValidScenario, PAPER_TOML};

use crate::baselines::{AlvarezAguirrePredictor, OpenLoopPredictor};
use crate::control::{CommandLimits, ErrorDefinition, TrackingLaw};
use crate::delay_profile::{DelayChange, DelayProfile};
use crate::error::{ConfigError, SimError};
use crate::measurement::{Exact, Measurement, PoseNoise};
use crate::model::Pose;
use crate::plant::{KinematicUnicycle, Plant, PlantSpec, RobotPlant};
use crate::predictor::{FixedChain, InitialPrediction, NoPredictor, Predictor, SubpredictorChain};
use crate::rules::{finite_entries, non_negative, positive, positive_triples, whole_steps};
use crate::sampled::SampledRun;
use crate::sim::{ClosedLoop, Grid, Observer};
use crate::tracker::{Tracker, TrackerConfig};
use crate::trajectory::{Field, Recorder, Table, TableRecorder, Trajectory};

// The scenario's path and predictor kinds live with the paths and the
// predictors; here too, as the scenario's fields use them.
pub use crate::predictor::PredictorKind;
use crate::reference::Peak;
pub use crate::reference::ReferenceSpec;

/// `[predictor]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorSpec {
    pub kind: PredictorKind,
    /// n ≥ 1.
    pub stages: usize,
    /// One triple for all stages, or one per stage (1/s).
    pub gains: Vec<[f64; 3]>,
    pub initial: InitialPrediction,
}

/// `[noise]`: pose measurement noise, σ in m and rad, and its seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseSpec {
    pub position: f64,
    pub heading: f64,
    pub seed: u64,
}

/// `[simulation] mode`: how the loop is run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimulationMode {
    /// The delay-differential closed loop, RK4 (docs/numerics.md, "Integrating the delay system").
    #[default]
    Continuous,
    /// The discrete [`crate::tracker::Tracker`] at `control_period`, driving
    /// the continuous plant through a zero-order hold ([`crate::sampled`]).
    Sampled,
}

/// `[simulation] timestamps`: how the sampled loop's tracker uses the
/// poses' capture times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Timestamps {
    /// The latest pose is taken as the current one (the paper's chain).
    #[default]
    Latest,
    /// Each pose is buffered to a fixed age D ≥ the jitter bound, so the
    /// chain sees the constant delay h + D ([`crate::tracker`]).
    FixedAge,
}

/// The deployment-side options: sampled mode, the realistic plant and the
/// measurement path (all off by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeploySpec {
    pub mode: SimulationMode,
    /// `[simulation] control_period` Ts, s (sampled mode).
    pub control_period: Option<f64>,
    pub timestamps: Timestamps,
    /// `[plant]`.
    pub plant: PlantSpec,
    /// `[delay] jitter` J, s: each pose reaches the tracker after a latency
    /// uniform in [0, J) (sampled mode; 0: none).
    pub jitter: f64,
    /// `[delay] jitter_seed`.
    pub jitter_seed: u64,
    /// `[plant] drop_rate`: probability that a pose sample is lost, in [0, 1)
    /// (sampled mode).
    pub drop_rate: f64,
    /// `[plant] drop_seed`.
    pub drop_seed: u64,
    /// `[delay] change_at`, s: when the plant's delay steps (sampled mode;
    /// with `delay_change_to`).
    pub delay_change_at: Option<f64>,
    /// `[delay] change_to`, s: the plant's delay from `delay_change_at` on.
    pub delay_change_to: Option<f64>,
    /// `[delay] drift`, s/s: the rate the plant's delay changes at (sampled
    /// mode; 0: none). See [`crate::delay_profile`].
    pub delay_drift: f64,
}

/// A whole scenario file, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    /// `[robot] initial_pose`, (m, m, rad).
    pub initial_pose: Pose,
    /// `[robot] max_linear_speed`, m/s (None: unlimited).
    pub max_linear_speed: Option<f64>,
    /// `[robot] max_angular_speed`, rad/s (None: unlimited).
    pub max_angular_speed: Option<f64>,
    /// `[robot] max_linear_accel`, m/s²: the tracker's limit on how fast
    /// the command it sends changes (None: unlimited; sampled mode only).
    pub max_linear_accel: Option<f64>,
    /// `[robot] max_angular_accel`, rad/s² (None: unlimited; sampled mode only).
    pub max_angular_accel: Option<f64>,
    /// `[delay] input`, the input delay h the controller is designed for, s.
    pub delay: f64,
    /// `[delay] actual`, the delay the plant really applies, s (None: `delay`;
    /// 0: the delay-free plant).
    pub actual_delay: Option<f64>,
    /// `[noise]` (None: exact measurements).
    pub noise: Option<NoiseSpec>,
    pub reference: ReferenceSpec,
    pub predictor: PredictorSpec,
    /// `[controller] gains` (k1, k2, k3).
    pub controller_gains: [f64; 3],
    pub error: ErrorDefinition,
    /// `[simulation] duration`, s.
    pub duration: f64,
    /// `[simulation] step`, s.
    pub step: f64,
    /// `[plant]`, `[simulation] mode`, jitter and drops.
    pub deploy: DeploySpec,
}

impl Scenario {
    /// The paper's case (§V): h = 0.12 s, n = 3, λ = (4, 4, 4), pose
    /// (0.7, −0.5, π/2), the lemniscate, 60 s at 1 ms; k = (1, 5, 2) is ours
    /// (Table 1 is not in the text). Read from `scenarios/paper.toml`
    /// ([`PAPER_TOML`]), the one copy.
    pub fn paper() -> Self {
        Self::from_toml(PAPER_TOML).expect("scenarios/paper.toml is a valid scenario")
    }

    /// The per-stage gain triples (a single triple repeated n times).
    pub fn stage_gains(&self) -> Result<Vec<[f64; 3]>, ConfigError> {
        self.check_gain_count()?;
        let n = self.predictor.stages;
        Ok(if self.predictor.gains.len() == 1 { vec![self.predictor.gains[0]; n] } else { self.predictor.gains.clone() })
    }

    /// One gain triple for all stages or one per stage.
    fn check_gain_count(&self) -> Result<(), ConfigError> {
        let n = self.predictor.stages;
        match self.predictor.gains.len() {
            1 => Ok(()),
            k if k == n => Ok(()),
            k => Err(ConfigError::new("predictor.gains", format!("has {k} triples; give one for all stages or one per stage ({n})"))),
        }
    }

    /// Checks every value and returns the time grid and the law.
    pub fn validate(&self) -> Result<(Grid, TrackingLaw), ConfigError> {
        self.validated().map(|(grid, law, _)| (grid, law))
    }

    /// The reference against the robot's limits (`robot.max_linear_speed`,
    /// `robot.max_angular_speed`, and the firmware's `plant.*` ones) over
    /// the run, `[0, duration + h]`: refused when its peak `vd` or `|ωd|`
    /// exceeds a limit (naming the peak, when it occurs and the limit);
    /// above [`FEASIBILITY_MARGIN`] of one, the warnings to print (the law
    /// needs room to correct).
    pub fn feasibility(&self) -> Result<Vec<String>, ConfigError> {
        let limit = |a: Option<f64>, b: Option<f64>, key_a: &'static str, key_b: &'static str| match (a, b) {
            (Some(a), Some(b)) if b < a => Some((b, key_b)),
            (Some(a), _) => Some((a, key_a)),
            (None, Some(b)) => Some((b, key_b)),
            (None, None) => None,
        };
        let plant = &self.deploy.plant;
        let linear = limit(self.max_linear_speed, plant.max_linear_speed, "robot.max_linear_speed", "plant.max_linear_speed");
        let angular = limit(self.max_angular_speed, plant.max_angular_speed, "robot.max_angular_speed", "plant.max_angular_speed");
        if linear.is_none() && angular.is_none() {
            return Ok(Vec::new());
        }
        let (_, v, w) = self.reference_peaks();
        let mut warnings = Vec::new();
        for (peak, lim, what, unit) in [(v, linear, "vd", "m/s"), (w, angular, "|ωd|", "rad/s")] {
            let Some((lim, key)) = lim else { continue };
            let said = peak.describe(what, unit);
            if peak.value > lim {
                return Err(ConfigError::new("reference", format!("its {said} exceeds {key} = {lim} {unit}; slow the path down")));
            }
            if peak.value > FEASIBILITY_MARGIN * lim {
                warnings.push(format!(
                    "reference: its {said} is {:.0} % of {key} = {lim} {unit}; the law has little room to correct",
                    100.0 * peak.value / lim
                ));
            }
        }
        Ok(warnings)
    }

    /// The reference's peak `vd` and `|ωd|` over the run as every check
    /// states them (this one computation: [`Scenario::feasibility`], the
    /// design tool, the node's check of its scenario): `(span, vd, |ωd|)`.
    /// The span is the run's, `[0, duration + h]`, or the path's own where
    /// that is shorter (one lap of a path that repeats: later laps have the
    /// same peaks), sampled every 5 ms and at most 2·10⁶ times, so that the work is bounded whatever
    /// the duration.
    pub fn reference_peaks(&self) -> (f64, Peak, Peak) {
        let horizon = (self.duration + self.delay).min(self.reference.horizon().max(FEASIBILITY_STEP));
        let dt = FEASIBILITY_STEP.min(horizon / 16.0).max(horizon / FEASIBILITY_SAMPLES);
        let (v, w) = self.reference.peak_report(0.0, horizon, dt);
        (horizon, v, w)
    }

    /// [`Scenario::validate`], with the tracker a sampled scenario's check
    /// built (`None` in continuous mode), kept so that its run does not
    /// build it again.
    fn validated(&self) -> Result<(Grid, TrackingLaw, Option<Tracker>), ConfigError> {
        finite_entries("robot.initial_pose", &self.initial_pose)?;
        positive("delay.input", self.delay)?;
        positive("simulation.step", self.step)?;
        positive("simulation.duration", self.duration)?;
        // Sizes first, before anything is allocated by them: the work of
        // the chain (stages × steps) and its stored past (stages × the
        // delay's steps), the run's steps, the delay's (every history holds
        // h/Δ rows) and one step at least per stage.
        check_work(self)?;
        let actual = self.actual_delay.filter(|a| a.is_finite()).unwrap_or(0.0);
        for (key, span) in [("simulation.duration", self.duration), ("delay.input", self.delay), ("delay.actual", actual)] {
            let steps = span / self.step;
            if steps > MAX_STEPS as f64 {
                return Err(ConfigError::new(
                    key,
                    format!(
                        "{span} s at steps of {} s is {steps:.3e} steps; a run takes at most {MAX_STEPS:.0e} (use a coarser step)",
                        self.step
                    ),
                ));
            }
        }
        check_reference(&self.reference)?;
        if let Some(end) = self.reference.defined_until() {
            // The law aims at ξd(t + h): the run needs the path until duration + h.
            let needed = self.duration + self.delay;
            if end < needed - 1e-9 * needed {
                return Err(ConfigError::new(
                    "simulation.duration",
                    format!(
                        "{} s needs the reference until {needed} s (duration + h), and it ends at {end} s; shorten the run or extend the path",
                        self.duration
                    ),
                ));
            }
        }
        if self.predictor.stages < 1 {
            return Err(ConfigError::new("predictor.stages", "must be at least 1"));
        }
        positive_triples("predictor.gains", &self.predictor.gains)?;
        let n = match self.predictor.kind {
            PredictorKind::Subpredictor => self.predictor.stages,
            _ => 1,
        };
        if n as f64 * self.step > self.delay * (1.0 + 1e-9) {
            return Err(ConfigError::new(
                "predictor.stages",
                format!("{n} stages make h/n shorter than one step of {} s (h = {} s)", self.step, self.delay),
            ));
        }
        self.check_gain_count()?;
        let per_stage = self.delay / n as f64;
        let tracker = self.validate_deploy()?;
        let m = if self.deploy.mode == SimulationMode::Sampled {
            // The tracker checks h̄ against Ts; the plant's sub-step only
            // has to divide Ts (checked in `validate_deploy`).
            ((self.delay / self.step).round() as usize / n).max(1)
        } else {
            whole_steps(per_stage, self.step).ok_or_else(|| {
                ConfigError::new(
                    "simulation.step",
                    format!("{} s does not divide h/n = {} s into a whole number of steps", self.step, per_stage),
                )
            })?
        };
        let steps = whole_steps(self.duration, self.step).ok_or_else(|| {
            ConfigError::new("simulation.duration", format!("{} s is not a whole number of steps of {} s", self.duration, self.step))
        })?;
        let limits = CommandLimits {
            linear: self.max_linear_speed.unwrap_or(f64::INFINITY),
            angular: self.max_angular_speed.unwrap_or(f64::INFINITY),
        };
        let law = TrackingLaw::new(self.controller_gains, self.error, limits)?;
        let plant_delay = match self.actual_delay {
            None => m * n,
            Some(a) if non_negative("delay.actual", a)? == 0.0 => 0,
            Some(a) => whole_steps(a, self.step)
                .ok_or_else(|| ConfigError::new("delay.actual", format!("{a} s is not a whole number of steps of {} s", self.step)))?,
        };
        if let Some(noise) = self.noise {
            PoseNoise::new(noise.position, noise.heading, noise.seed)?;
        }
        Ok((Grid { step: self.step, steps, delay_steps: plant_delay, horizon_steps: m * n }, law, tracker))
    }

    /// The deployment options: sampled mode's period, the plant, jitter,
    /// drops (these two only in sampled mode). A sampled scenario's tracker
    /// is checked by building it: it is returned.
    fn validate_deploy(&self) -> Result<Option<Tracker>, ConfigError> {
        let d = &self.deploy;
        d.plant.validate()?;
        non_negative("delay.jitter", d.jitter)?;
        self.check_delay_profile()?;
        crate::rules::fraction("plant.drop_rate", d.drop_rate)?;
        match d.mode {
            SimulationMode::Continuous => {
                let only = |key: &str| ConfigError::new(key, "is supported only with simulation.mode = \"sampled\"");
                // The continuous loop's command is the law's value at every
                // instant; limiting its rate would make it a state of the
                // delay system, which the integrator does not have.
                if self.max_linear_accel.is_some() {
                    return Err(only("robot.max_linear_accel"));
                }
                if self.max_angular_accel.is_some() {
                    return Err(only("robot.max_angular_accel"));
                }
                if d.jitter > 0.0 {
                    return Err(only("delay.jitter"));
                }
                if d.drop_rate > 0.0 {
                    return Err(only("plant.drop_rate"));
                }
                // The integrator's plant reads its input a fixed number of
                // steps back; a varying delay is the sampled loop's.
                if d.delay_change_at.is_some() {
                    return Err(only("delay.change_at"));
                }
                if d.delay_drift != 0.0 {
                    return Err(only("delay.drift"));
                }
                if d.timestamps != Timestamps::Latest {
                    return Err(only("simulation.timestamps"));
                }
                if d.control_period.is_some() {
                    return Err(only("simulation.control_period"));
                }
            }
            SimulationMode::Sampled => {
                let ts =
                    d.control_period.ok_or_else(|| ConfigError::new("simulation.control_period", "is required with mode = \"sampled\""))?;
                positive("simulation.control_period", ts)?;
                whole_steps(ts, self.step).ok_or_else(|| {
                    ConfigError::new(
                        "simulation.step",
                        format!("{} s does not divide the control period {ts} s into whole steps", self.step),
                    )
                })?;
                whole_steps(self.duration, ts).ok_or_else(|| {
                    ConfigError::new(
                        "simulation.duration",
                        format!("{} s is not a whole number of control periods of {ts} s", self.duration),
                    )
                })?;
                return Ok(Some(Tracker::new(self.sampled_tracker_config()?)?));
            }
        }
        Ok(None)
    }

    /// The delay the plant applies over the run ([`crate::delay_profile`]):
    /// `delay.actual` (or h) at the start, `delay.change_at`/`change_to`,
    /// `delay.drift`.
    pub fn plant_delay_profile(&self) -> DelayProfile {
        let d = &self.deploy;
        DelayProfile {
            initial: self.actual_delay.unwrap_or(self.delay),
            change: match (d.delay_change_at, d.delay_change_to) {
                (Some(at), Some(to)) => Some(DelayChange { at, to }),
                _ => None,
            },
            drift: d.delay_drift,
        }
    }

    /// The change and drift keys as a pair and in range; the plant's
    /// largest delay within the work budget (its commands are stored).
    fn check_delay_profile(&self) -> Result<(), ConfigError> {
        let d = &self.deploy;
        match (d.delay_change_at, d.delay_change_to) {
            (Some(at), Some(to)) => {
                non_negative("delay.change_at", at)?;
                non_negative("delay.change_to", to)?;
            }
            (Some(_), None) => return Err(ConfigError::new("delay.change_to", "is required with delay.change_at")),
            (None, Some(_)) => return Err(ConfigError::new("delay.change_at", "is required with delay.change_to")),
            (None, None) => {}
        }
        if !d.delay_drift.is_finite() {
            return Err(ConfigError::new("delay.drift", format!("must be finite, not {}", d.delay_drift)));
        }
        let largest = self.plant_delay_profile().max_over(self.duration);
        let steps = largest / self.step;
        if steps > MAX_STEPS as f64 {
            let key = if d.delay_drift != 0.0 { "delay.drift" } else { "delay.change_to" };
            return Err(ConfigError::new(
                key,
                format!("makes the plant's delay reach {largest:.3e} s, {steps:.3e} steps of {} s; at most {MAX_STEPS:.0e}", self.step),
            ));
        }
        Ok(())
    }

    /// Number of chain stages a run records (0 for predictors without).
    pub fn recorded_stages(&self) -> usize {
        match self.predictor.kind {
            PredictorKind::Subpredictor => self.predictor.stages,
            _ => 0,
        }
    }

    /// Builds the scenario's plant, predictor and measurement for `grid` and
    /// hands them to `visitor`: the one place where the configuration's
    /// kinds become types, shared by [`simulate`] and the batch runner.
    pub fn with_loop<V: LoopVisitor>(&self, grid: &Grid, visitor: V) -> Result<V::Output, ConfigError> {
        match self.noise {
            None => self.with_predictor(grid, &Exact, visitor),
            Some(n) => self.with_predictor(grid, &PoseNoise::new(n.position, n.heading, n.seed)?, visitor),
        }
    }

    fn with_predictor<M: Measurement, V: LoopVisitor>(&self, grid: &Grid, meas: &M, v: V) -> Result<V::Output, ConfigError> {
        // The ideal plant keeps its own (cheaper) type.
        if self.deploy.plant.is_ideal() {
            self.with_plant(&KinematicUnicycle, grid, meas, v)
        } else {
            self.with_plant(&RobotPlant { spec: self.deploy.plant }, grid, meas, v)
        }
    }

    fn with_plant<Pl: Plant, M: Measurement, V: LoopVisitor>(
        &self,
        plant: &Pl,
        grid: &Grid,
        meas: &M,
        v: V,
    ) -> Result<V::Output, ConfigError> {
        let h = grid.horizon_steps;
        let spec = &self.predictor;
        Ok(match spec.kind {
            PredictorKind::None => v.visit(plant, &NoPredictor, meas, grid.delay_steps),
            PredictorKind::OpenLoop => v.visit(plant, &OpenLoopPredictor::new(h)?, meas, grid.delay_steps),
            PredictorKind::AlvarezAguirre => {
                let predictor = AlvarezAguirrePredictor::new(spec.gains[0], spec.initial, h)?;
                v.visit(plant, &predictor, meas, grid.delay_steps)
            }
            PredictorKind::Subpredictor => {
                let n = spec.stages;
                let m = h / n;
                let chain = SubpredictorChain::new(self.stage_gains()?, spec.initial, m)?;
                // The common stage counts with the count fixed at compile
                // time (the same numbers, faster); others through the
                // general chain.
                macro_rules! fixed {
                    ($($k:literal)*) => {
                        match n {
                            $($k => v.visit(plant, &FixedChain::<$k>::new(&chain).expect("n stages"), meas, m),)*
                            _ => v.visit(plant, &chain, meas, m),
                        }
                    };
                }
                fixed!(1 2 3 4 5 6)
            }
        })
    }
}

/// The scenario as the deployable parts: the [`Tracker`]'s configuration and
/// the sampled run ([`crate::sampled`]). The tracker knows nothing of
/// scenarios; these build its plain configuration from one.
impl Scenario {
    /// The tracker of the scenario's `[delay]`, `[reference]`,
    /// `[predictor]`, `[controller]` and `[robot]` limits, at control period
    /// `period` (s), with the fixed-age mode's measurement age `pose_age`
    /// (s; None: the latest pose is taken as the current one).
    pub fn tracker_config(&self, period: f64, pose_age: Option<f64>) -> Result<TrackerConfig, ConfigError> {
        let limits = CommandLimits {
            linear: self.max_linear_speed.unwrap_or(f64::INFINITY),
            angular: self.max_angular_speed.unwrap_or(f64::INFINITY),
        };
        let law = TrackingLaw::new(self.controller_gains, self.error, limits)?;
        let gains = match self.predictor.kind {
            PredictorKind::Subpredictor => self.stage_gains()?,
            PredictorKind::None => Vec::new(),
            _ => {
                return Err(ConfigError::new(
                    "predictor.kind",
                    "the discrete tracker runs the sub-predictor chain (\"subpredictor\") or none (\"none\")",
                ))
            }
        };
        Ok(TrackerConfig {
            period,
            delay: self.delay,
            pose_age,
            gains,
            initial: self.predictor.initial,
            law,
            reference: self.reference.clone(),
            timeout: 0.5,
            command_resolution: self.deploy.plant.command_resolution,
            robot_limits: CommandLimits {
                linear: self.deploy.plant.max_linear_speed.unwrap_or(f64::INFINITY),
                angular: self.deploy.plant.max_angular_speed.unwrap_or(f64::INFINITY),
            },
            accel_limits: CommandLimits {
                linear: self.max_linear_accel.unwrap_or(f64::INFINITY),
                angular: self.max_angular_accel.unwrap_or(f64::INFINITY),
            },
        })
    }

    /// The fixed age D (s) the sampled loop's `fixed-age` mode buffers poses
    /// to ([`crate::tracker::fixed_age`]; None without jitter).
    pub fn fixed_age(&self) -> Result<Option<f64>, ConfigError> {
        let ts = self.sampled_period()?;
        let n = match self.predictor.kind {
            PredictorKind::Subpredictor => self.predictor.stages,
            _ => 1,
        };
        crate::tracker::fixed_age(self.delay, ts, self.deploy.jitter, n)
    }

    /// The parts of a validated sampled scenario's run.
    pub fn sampled_run(&self) -> Result<SampledRun, ConfigError> {
        self.sampled_run_of(self.sampled_tracker_config()?)
    }

    /// The parts of the sampled run of this scenario with the tracker
    /// `tracker` (the one of [`Scenario::sampled_tracker_config`]).
    fn sampled_run_of(&self, tracker: TrackerConfig) -> Result<SampledRun, ConfigError> {
        let noise = match self.noise {
            None => None,
            Some(n) => Some(PoseNoise::new(n.position, n.heading, n.seed)?),
        };
        let d = &self.deploy;
        Ok(SampledRun {
            tracker,
            plant: d.plant,
            initial_pose: self.initial_pose,
            duration: self.duration,
            step: self.step,
            delay: self.plant_delay_profile(),
            jitter: d.jitter,
            jitter_seed: d.jitter_seed,
            drop_rate: d.drop_rate,
            drop_seed: d.drop_seed,
            noise,
        })
    }

    /// The tracker a sampled scenario runs: at `[simulation] control_period`,
    /// with the fixed age of `timestamps = "fixed-age"`.
    fn sampled_tracker_config(&self) -> Result<TrackerConfig, ConfigError> {
        let ts = self.sampled_period()?;
        let age = match self.deploy.timestamps {
            Timestamps::Latest => None,
            Timestamps::FixedAge => self.fixed_age()?,
        };
        self.tracker_config(ts, age)
    }

    /// `[simulation] control_period`, required in sampled mode.
    fn sampled_period(&self) -> Result<f64, ConfigError> {
        self.deploy.control_period.ok_or_else(|| ConfigError::new("simulation.control_period", "is required with mode = \"sampled\""))
    }
}

/// What to do with a built closed loop (see [`Scenario::with_loop`]).
/// `lag_steps` is how far ahead, in steps, the recorded states estimate:
/// h̄ for each chain stage, the plant's delay for the prediction of a
/// predictor without stages.
pub trait LoopVisitor {
    type Output;
    fn visit<Pl: Plant, Pr: Predictor, M: Measurement>(self, plant: &Pl, predictor: &Pr, measurement: &M, lag_steps: usize)
        -> Self::Output;
}

/// Runs a built loop into the observer `start` makes for the predictor's
/// stage count and the number of rows, and returns `finish` of it: a
/// recorded run, whatever it records into.
struct Record<'a, S, F> {
    scenario: &'a Scenario,
    grid: Grid,
    law: &'a TrackingLaw,
    start: S,
    finish: F,
}

impl<O: Observer, T, S: FnOnce(usize, usize) -> O, F: FnOnce(O) -> T> LoopVisitor for Record<'_, S, F> {
    type Output = Result<T, SimError>;
    fn visit<Pl: Plant, Pr: Predictor, M: Measurement>(self, plant: &Pl, predictor: &Pr, meas: &M, _lag: usize) -> Self::Output {
        let mut observer = (self.start)(predictor.stages(), self.grid.steps + 1);
        let (reference, law) = (&self.scenario.reference, self.law);
        ClosedLoop { plant, predictor, reference, law }.run_measured(meas, &self.scenario.initial_pose, self.grid, &mut observer)?;
        Ok((self.finish)(observer))
    }
}

/// The most steps a run takes: 10⁸ (28 hours at 1 ms; a few minutes of
/// computing), so that a mistyped step or duration is an error rather than
/// a run that never ends or an allocation that fails.
pub const MAX_STEPS: usize = 100_000_000;

/// The most stage-steps a run's chain computes, `predictor.stages ×
/// simulation.duration / simulation.step`: 10⁹. Each step evaluates every
/// stage (four times in the continuous loop), at some 10⁷ stage-steps a
/// second on one core, so the budget is a run of minutes at most; the paper's is 1.8·10⁵, the largest the tests
/// run 6·10⁷ (20,000 s of it, summarised). A scenario above it is a typing
/// slip (`stages = 1e6` with `step = 1e-7` would be 6·10¹⁴) and is refused
/// by name before anything is allocated.
pub const MAX_STAGE_STEPS: f64 = 1e9;

/// The most stage-steps of stored past, `predictor.stages × delay.input /
/// simulation.step`: 10⁶. The continuous loop keeps every stage's state at
/// each half step of the last h (3 numbers each, in a ring rounded up to a
/// power of two: at most 96 bytes a stage-step, so 96 MB at the budget);
/// the paper keeps 360, the tests 14,400 at most (120 stages of 1 ms).
pub const MAX_STAGE_HISTORY: f64 = 1e6;

/// The most numbers a recorded run keeps, rows × columns (a row holds
/// 18 + 3n numbers for n stages): 4·10⁸, 3.2 GB of [`Trajectory`], what
/// [`MAX_RECORDED_ROWS`] rows of the paper's three stages take; the
/// paper's run records 1.6·10⁶. A longer run can still be summarised
/// ([`crate::batch`]), so this is [`simulate`]'s refusal, not validation's.
pub const MAX_RECORDED_VALUES: f64 = 4e8;

/// Refuses a scenario whose chain would compute more than
/// [`MAX_STAGE_STEPS`] or store more than [`MAX_STAGE_HISTORY`]
/// stage-steps, naming `predictor.stages` and the step: checked first of
/// all, on the plain numbers, so that nothing is allocated by them.
fn check_work(s: &Scenario) -> Result<(), ConfigError> {
    if s.predictor.kind != PredictorKind::Subpredictor {
        return Ok(());
    }
    let n = s.predictor.stages as f64;
    let steps = s.duration / s.step;
    if n * steps > MAX_STAGE_STEPS {
        return Err(ConfigError::new(
            "predictor.stages",
            format!(
                "{n} stages × {steps:.2e} steps (simulation.duration {} s / simulation.step {} s) is {:.2e} stage-steps; \
                 the budget is {MAX_STAGE_STEPS:.0e} (fewer stages or steps)",
                s.duration,
                s.step,
                n * steps
            ),
        ));
    }
    let past = s.delay / s.step;
    if n * past > MAX_STAGE_HISTORY {
        return Err(ConfigError::new(
            "predictor.stages",
            format!(
                "{n} stages × {past:.2e} steps (delay.input {} s / simulation.step {} s) is {:.2e} stage-steps to store; \
                 the budget is {MAX_STAGE_HISTORY:.0e} (fewer stages or steps)",
                s.delay,
                s.step,
                n * past
            ),
        ));
    }
    Ok(())
}

/// The fraction of a robot limit above which a reference runs with a
/// warning ([`Scenario::feasibility`]).
pub const FEASIBILITY_MARGIN: f64 = 0.8;

/// The sampling step of [`Scenario::feasibility`], s.
const FEASIBILITY_STEP: f64 = 0.005;

/// The most points [`Scenario::feasibility`] samples: 2·10⁶ (tens of
/// milliseconds; 10,000 s at [`FEASIBILITY_STEP`], coarser beyond).
const FEASIBILITY_SAMPLES: f64 = 2e6;

/// The most rows [`simulate`] records: 2·10⁷ (5.5 hours at 1 ms, 4.3 GB of
/// [`Trajectory`]); longer runs are summarised ([`crate::batch`]).
pub const MAX_RECORDED_ROWS: usize = 20_000_000;

/// The per-kind rules of a reference built in code (a document's are
/// checked as it is read; waypoints and samples as they are built).
pub(crate) fn check_reference(reference: &ReferenceSpec) -> Result<(), ConfigError> {
    match reference {
        ReferenceSpec::Lemniscate(l) => {
            crate::rules::finite("reference.A", l.a)?;
            crate::rules::finite("reference.B", l.b)?;
            positive("reference.p", l.p)?;
            if l.a == 0.0 && l.b == 0.0 {
                return Err(ConfigError::new("reference.A", "A and B cannot both be 0 (the path would not move)"));
            }
        }
        ReferenceSpec::Circle(c) => {
            finite_entries("reference.center", &c.center)?;
            positive("reference.radius", c.radius)?;
            crate::rules::non_zero("reference.rate", c.rate)?;
            crate::rules::finite("reference.phase", c.phase)?;
        }
        // Checked as they were built.
        ReferenceSpec::Waypoints(_) | ReferenceSpec::Samples(_) | ReferenceSpec::Joined(_) => {}
    }
    Ok(())
}

/// Runs a scenario and records every step.
pub fn simulate(scenario: &Scenario) -> Result<Trajectory, SimError> {
    let (grid, law, tracker) = scenario.validated()?;
    simulate_valid(scenario, grid, &law, tracker.as_ref())
}

/// [`simulate`] of a scenario already validated into `grid`, `law` and, in
/// sampled mode, the built `tracker` (cloned here, not built again).
fn simulate_valid(scenario: &Scenario, grid: Grid, law: &TrackingLaw, tracker: Option<&Tracker>) -> Result<Trajectory, SimError> {
    check_recorded(scenario, grid, tracker, 18 + 3 * scenario.recorded_stages())?;
    if let Some(tracker) = tracker {
        let run = scenario.sampled_run_of(tracker.config().clone())?;
        return crate::sampled::simulate_sampled_with(&run, tracker.clone());
    }
    let start = |stages, rows| Recorder::for_loop_reference(&scenario.reference, law, stages, rows);
    scenario.with_loop(&grid, Record { scenario, grid, law, start, finish: |r: Recorder<'_, _>| r.trajectory })?
}

/// [`simulate_valid`] recording only `fields`, into one [`Table`]. A
/// continuous run computes only what those fields need; a sampled run is
/// recorded whole and its fields copied out.
fn simulate_valid_table(
    scenario: &Scenario,
    grid: Grid,
    law: &TrackingLaw,
    tracker: Option<&Tracker>,
    fields: &[Field],
) -> Result<Table, SimError> {
    let width = Table::new(fields, scenario.recorded_stages(), 0).width;
    check_recorded(scenario, grid, tracker, width)?;
    if let Some(tracker) = tracker {
        let run = scenario.sampled_run_of(tracker.config().clone())?;
        return Ok(Table::from_trajectory(&crate::sampled::simulate_sampled_with(&run, tracker.clone())?, fields));
    }
    let start = |stages, rows| TableRecorder::new(&scenario.reference, law, fields, stages, rows);
    scenario.with_loop(&grid, Record { scenario, grid, law, start, finish: |r: TableRecorder<'_, _>| r.table })?
}

/// Refuses a recording of more than [`MAX_RECORDED_VALUES`] numbers
/// (`columns` a row) or [`MAX_RECORDED_ROWS`] rows, naming the duration.
fn check_recorded(scenario: &Scenario, grid: Grid, tracker: Option<&Tracker>, columns: usize) -> Result<(), ConfigError> {
    // A sampled run records a row per tick, the continuous one per step.
    let rows = match tracker {
        Some(t) => (scenario.duration / t.config().period).round() as usize + 1,
        None => grid.steps + 1,
    };
    let values = rows as f64 * columns as f64;
    if values > MAX_RECORDED_VALUES {
        return Err(ConfigError::new(
            "simulation.duration",
            format!(
                "{} s is {rows} rows to record of {columns} numbers each (predictor.stages = {}), {values:.3e} in all; \
                 a recorded run keeps at most {MAX_RECORDED_VALUES:.0e} numbers (use a coarser step, or summarise it: delaytrack sweep)",
                scenario.duration, scenario.predictor.stages,
            ),
        ));
    }
    if grid.steps >= MAX_RECORDED_ROWS {
        return Err(ConfigError::new(
            "simulation.duration",
            format!(
                "{} s at steps of {} s is {} rows to record; a recorded run keeps at most {MAX_RECORDED_ROWS:.0e} (use a coarser step, or summarise it: delaytrack sweep)",
                scenario.duration,
                scenario.step,
                grid.steps + 1
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key a scenario is refused for (it must be refused).
    fn refused_key(s: &Scenario) -> String {
        match simulate(s) {
            Err(SimError::Config(e)) => e.key,
            other => panic!("expected a refusal, got {:?}", other.map(|t| t.len())),
        }
    }

    #[test]
    fn sizes_beyond_any_run_are_refused_before_anything_is_allocated() {
        // Each would ask for terabytes (or overflow a capacity) if it got as
        // far as building the loop: refused by name instead, at once.
        let paper = Scenario::paper();
        let mut s = paper.clone();
        s.predictor.stages = 1 << 40;
        assert_eq!(refused_key(&s), "predictor.stages");
        s.predictor.stages = usize::MAX;
        assert_eq!(refused_key(&s), "predictor.stages");
        // Without a chain the count is not used (and nothing is allocated by it).
        let none = Scenario {
            predictor: PredictorSpec { kind: PredictorKind::None, stages: 1 << 40, ..paper.predictor.clone() },
            ..paper.clone()
        };
        assert!(simulate(&Scenario { duration: 1.0, ..none }).is_ok());
        // The chain's work, stages × steps, is what these exceed first.
        assert_eq!(refused_key(&Scenario { step: 1e-12, duration: 0.5, ..paper.clone() }), "predictor.stages");
        assert_eq!(refused_key(&Scenario { duration: 1e6, ..paper.clone() }), "predictor.stages");
        assert_eq!(refused_key(&Scenario { duration: 1e12, ..paper.clone() }), "predictor.stages");
        assert_eq!(refused_key(&Scenario { delay: 2e5, duration: 1.0, ..paper.clone() }), "predictor.stages");
        // Without a chain, by the key alone.
        let one = PredictorSpec { kind: PredictorKind::None, stages: 1, ..paper.predictor.clone() };
        assert_eq!(refused_key(&Scenario { step: 1e-12, duration: 0.5, predictor: one.clone(), ..paper.clone() }), "simulation.duration");
        assert_eq!(refused_key(&Scenario { duration: 1e12, predictor: one.clone(), ..paper.clone() }), "simulation.duration");
        assert_eq!(refused_key(&Scenario { delay: 2e5, duration: 1.0, predictor: one, ..paper.clone() }), "delay.input");
        assert_eq!(refused_key(&Scenario { actual_delay: Some(1e6), duration: 1.0, ..paper.clone() }), "delay.actual");
        // One step per stage at least: 120 stages of 1 ms make h = 0.12 s.
        s.predictor.stages = 120;
        s.predictor.gains = vec![[4.0; 3]];
        assert!(s.validate().is_ok());
        s.predictor.stages = 121;
        assert_eq!(s.validate().unwrap_err().key, "predictor.stages");
    }

    #[test]
    fn a_run_too_long_to_record_is_refused_and_still_summarised() {
        // 2e7 steps fit MAX_STEPS but not MAX_RECORDED_ROWS.
        let s = Scenario { duration: 2e4, ..Scenario::paper() };
        assert_eq!(s.validate().unwrap().0.steps, 20_000_000);
        match simulate(&s) {
            Err(SimError::Config(e)) => {
                assert_eq!(e.key, "simulation.duration");
                assert!(e.problem.contains("rows to record"), "{}", e.problem);
            }
            other => panic!("expected a refusal, got {:?}", other.map(|t| t.len())),
        }
    }

    /// Every variant a table must match its trajectory in: the paper's loop
    /// (the SIMD lanes), robot-frame errors, a predictor without stages
    /// (rows before t = h carry no loop reference), noise (the portable
    /// integrator) and the sampled loop (copied from a trajectory).
    fn table_variants() -> Vec<(&'static str, Scenario)> {
        let mut paper = Scenario::paper();
        paper.duration = 3.0;
        paper.step = 0.01;
        let mut robot_frame = paper.clone();
        robot_frame.error = ErrorDefinition::RobotFrame;
        let mut none = paper.clone();
        none.predictor.kind = PredictorKind::None;
        let mut noisy = paper.clone();
        noisy.noise = Some(NoiseSpec { position: 0.01, heading: 0.01, seed: 7 });
        let mut sampled = paper.clone();
        sampled.deploy = DeploySpec { mode: SimulationMode::Sampled, control_period: Some(0.02), ..DeploySpec::default() };
        vec![("paper", paper), ("robot frame", robot_frame), ("no predictor", none), ("noisy", noisy), ("sampled", sampled)]
    }

    #[test]
    fn a_table_holds_its_fields_of_the_trajectory_to_the_bit() {
        let subsets: [&[Field]; 4] = [
            &Field::ALL,
            &[Field::Time],
            &[Field::TrackingError, Field::Command],
            &[Field::Prediction, Field::StageStates, Field::Reference, Field::Reference],
        ];
        for (name, s) in table_variants() {
            let valid = ValidScenario::new(s).unwrap();
            let tr = valid.simulate().unwrap();
            for fields in subsets {
                let table = valid.simulate_table(fields).unwrap();
                assert_eq!(table, Table::from_trajectory(&tr, fields), "{name}, {fields:?}");
                assert_eq!(table.rows(), tr.len(), "{name}");
                // Table order, each field once.
                let order: Vec<Field> = table.fields.iter().map(|f| f.0).collect();
                let want: Vec<Field> = Field::ALL.into_iter().filter(|f| fields.contains(f)).collect();
                assert_eq!(order, want, "{name}");
                for (f, _) in &table.fields {
                    let (at, w) = table.columns(*f).unwrap();
                    let k = tr.len() / 2;
                    assert_eq!(
                        &table.data[k * table.width + at..][..w],
                        Trajectory::row(crate::trajectory::trajectory_field(&tr, *f), w, k)
                    );
                }
            }
        }
    }

    #[test]
    fn a_table_of_no_field_runs_and_holds_nothing() {
        let valid = ValidScenario::new(table_variants().remove(0).1).unwrap();
        let table = valid.simulate_table(&[]).unwrap();
        assert_eq!((table.width, table.rows(), table.data.len()), (0, 0, 0));
    }

    #[test]
    fn a_table_is_refused_by_its_own_width() {
        // 5e6 rows of 40 stages: every field is 138 numbers a row (6.9e8,
        // over the limit of 4e8); the time alone is 5e6 numbers.
        let mut s = Scenario::paper();
        s.duration = 5_000.0;
        s.predictor.stages = 40;
        s.predictor.gains = vec![[4.0; 3]];
        let valid = ValidScenario::new(s).unwrap();
        match valid.simulate_table(&Field::ALL) {
            Err(SimError::Config(e)) => assert_eq!(e.key, "simulation.duration"),
            other => panic!("expected a refusal, got {:?}", other.map(|t| t.rows())),
        }
        assert!(check_recorded(valid.scenario(), valid.grid(), None, 1).is_ok());
    }
}
