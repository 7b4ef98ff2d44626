//! Batches of closed-loop runs, summarised as they run (no trajectory is
//! kept): the engine of the stability map and of parameter sweeps.
//!
//! [`run_batch`] runs a slice of [`Scenario`]s on rayon's thread pool and
//! returns one [`RunSummary`] per scenario, in the slice's order, whatever
//! the number of threads (each run is deterministic and independent). A
//! run that blows up is a summary with `diverged_at` set, never an error;
//! only a scenario the core refuses is an error ([`BatchError`], naming its
//! index). [`run_batch_valid`] takes [`ValidScenario`]s, which are not
//! validated again.
//!
//! Runs of one structure (the same grid, stages, law kind and reference,
//! each the paper's loop measured exactly) run eight at a time, one run per
//! SIMD lane (`packed`): each such run's summary is its run through the
//! portable integrator bit for bit. A run left over (a group of fewer than
//! three) and every other loop run alone, through the
//! same integrator as [`run_one`] (the SIMD lanes within one run where the
//! CPU has them); the two agree to rounding (tested: 1e-12).
//!
//! The summaries come from [`SummaryObserver`], which keeps `O(h/Δ)`
//! numbers: a ring of the last `h` seconds of stage states (to form the
//! prediction errors (13) `w̃j(t − j h̄) = ξr(t) − ŵj(t − j h̄)` as soon as
//! the true state they predicted is measured) and running sums.

use std::ops::ControlFlow;

use rayon::prelude::*;

mod packed;

/// Runs a packed group holds, one per SIMD lane.
pub use crate::sim::packed::LANES;

use crate::control::TrackingLaw;
use crate::error::{ConfigError, SimError};
use crate::measurement::Measurement;
use crate::model::Pose;
use crate::plant::Plant;
use crate::predictor::Predictor;
use crate::reference::{Reference, ReferenceSpec};
use crate::rules::{positive, positive_or_off};
use crate::scenario::{LoopVisitor, Scenario, SimulationMode, ValidScenario};
use crate::sim::{ClosedLoop, Grid, Observer, Sample};

/// How a run is summarised and judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SummaryOptions {
    /// A run has converged when it finished and its prediction error stayed
    /// below this over the final window (default 1e-6; m and rad).
    pub tolerance: f64,
    /// Length of the final window, s (default 1 s; at least one step).
    pub final_window: f64,
    /// The position error a settled run stays within, m (default 0.01).
    pub settle_radius: f64,
    /// A prediction error or command beyond this magnitude counts as a
    /// blow-up (default 1e3: a kilometre, or a thousand m/s or rad/s, for a
    /// robot tracking a metre-sized path): the run is marked diverged then.
    pub blow_up: f64,
    /// Stop a run at its blow-up instead of integrating on to the end
    /// (default true; the summary is the same up to the blow-up time).
    pub stop_on_blow_up: bool,
    /// Window of the RMS position error, s. `None` (default): the last lap
    /// of the reference when the run is at least a lap long, else the last
    /// 10 s (the whole run if shorter).
    pub tail: Option<f64>,
}

impl Default for SummaryOptions {
    fn default() -> Self {
        Self { tolerance: 1e-6, final_window: 1.0, settle_radius: 0.01, blow_up: 1e3, stop_on_blow_up: true, tail: None }
    }
}

impl SummaryOptions {
    /// Checks every value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("tolerance", self.tolerance),
            ("final_window", self.final_window),
            ("settle_radius", self.settle_radius),
            ("blow_up", self.blow_up),
        ] {
            positive(key, v)?;
        }
        positive_or_off("tail", self.tail)?;
        Ok(())
    }
}

/// What one run came to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Finished, no blow-up, and `final_prediction_error < tolerance`.
    pub converged: bool,
    /// `max_j ‖w̃j‖∞` over the final window (m / rad; NaN if no prediction
    /// could be checked, e.g. a run shorter than the delay).
    pub final_prediction_error: f64,
    /// Max prediction error over the last quarter of the run over that of
    /// the quarter before: < 1 for a decaying error, > 1 for a growing one
    /// (NaN if undefined).
    pub prediction_error_trend: f64,
    /// RMS of the robot-to-reference distance over the tail window, m.
    pub rms_position_error: f64,
    /// Length of the tail window actually used, s.
    pub tail: f64,
    /// The time after which the position error stays below
    /// `settle_radius` (0 if it always was); `None` if it does not end
    /// below it or the run did not finish.
    pub settling_time: Option<f64>,
    /// `max |v|`, `max |ω|` of the commands computed, m/s, rad/s.
    pub peak_linear_speed: f64,
    pub peak_angular_speed: f64,
    /// When the run blew up: a state became non-finite or a prediction
    /// error or command passed `blow_up`; `None` if it did not.
    pub diverged_at: Option<f64>,
    /// The last time observed, s (the duration for a run that finished).
    pub end_time: f64,
}

/// A scenario of a batch the core refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scenario {index} ({name}): {error}")]
pub struct BatchError {
    /// Its index in the slice.
    pub index: usize,
    pub name: String,
    pub error: ConfigError,
}

/// An [`Observer`] that reduces a run to a [`RunSummary`] as it goes.
pub struct SummaryObserver<'a> {
    reference: &'a ReferenceSpec,
    schedule: Schedule,
    /// What is checked, kept until the state it predicted is measured:
    /// the stage states (or the prediction of a predictor without stages).
    past: PastRows,
    /// Whether the rows hold stage states (else the prediction).
    store_state: bool,
    tally: Tally,
}

/// When, in a run over a given grid, each part of a summary is taken: the
/// same for every run of one grid and predictor (the packed runs share it).
#[derive(Debug, Clone)]
pub(crate) struct Schedule {
    options: SummaryOptions,
    step: f64,
    /// How many steps ahead each stage (or the prediction) predicts,
    /// ascending.
    lags: Vec<usize>,
    final_from: usize,
    half: usize,
    three_quarters: usize,
    tail_from: usize,
    tail: f64,
    settle_sq: f64,
}

impl Schedule {
    /// For a run over `grid` of a predictor with `stages` chain stages of
    /// `lag_steps` steps each (with `stages = 0`, one prediction
    /// `lag_steps` ahead).
    fn new(reference: &ReferenceSpec, grid: Grid, stages: usize, lag_steps: usize, options: SummaryOptions) -> Self {
        let lap = reference_lap(reference);
        let steps = grid.steps;
        let lags = if stages > 0 { (1..=stages).map(|j| j * lag_steps).collect::<Vec<_>>() } else { vec![lag_steps] };
        let duration = steps as f64 * grid.step;
        let tail = options.tail.unwrap_or(match lap {
            Some(l) if l <= duration => l,
            _ => 10.0,
        });
        let tail = tail.min(duration);
        let from = |seconds: f64| steps.saturating_sub((seconds / grid.step).round() as usize);
        Self {
            options,
            step: grid.step,
            lags,
            final_from: from(options.final_window).min(steps.saturating_sub(1)),
            half: steps / 2,
            three_quarters: (3 * steps) / 4,
            tail_from: from(tail),
            tail,
            settle_sq: options.settle_radius * options.settle_radius,
        }
    }
}

/// What a run has come to so far: the running maxima and sums a
/// [`RunSummary`] is made of.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Tally {
    final_max: f64,
    q3_max: f64,
    q4_max: f64,
    checked_final: bool,
    sq_sum: f64,
    sq_count: usize,
    last_outside: Option<usize>,
    last_inside: bool,
    peak_v: f64,
    peak_w: f64,
    diverged_at: Option<f64>,
    end_time: f64,
}

impl Tally {
    /// Nothing observed yet.
    fn new() -> Self {
        Self { last_inside: true, ..Self::default() }
    }

    fn mark_diverged(&mut self, t: f64) {
        if self.diverged_at.is_none() {
            self.diverged_at = Some(t);
        }
    }

    /// The summary; `finished` says whether the run reached its last step.
    fn summary(&self, schedule: &Schedule, finished: bool) -> RunSummary {
        let final_error = if self.checked_final { self.final_max } else { f64::NAN };
        let finished = finished && self.diverged_at.is_none();
        let trend = if finished && self.q3_max > 0.0 { self.q4_max / self.q3_max } else { f64::NAN };
        RunSummary {
            converged: finished && final_error < schedule.options.tolerance,
            final_prediction_error: final_error,
            prediction_error_trend: trend,
            rms_position_error: if self.sq_count > 0 { (self.sq_sum / self.sq_count as f64).sqrt() } else { f64::NAN },
            tail: schedule.tail,
            settling_time: match (finished, self.last_inside, self.last_outside) {
                (true, true, None) => Some(0.0),
                (true, true, Some(k)) => Some((k + 1) as f64 * schedule.step),
                _ => None,
            },
            peak_linear_speed: self.peak_v,
            peak_angular_speed: self.peak_w,
            diverged_at: self.diverged_at,
            end_time: self.end_time,
        }
    }
}

impl<'a> SummaryObserver<'a> {
    /// An observer for a run over `grid` of a predictor with `stages`
    /// chain stages of `lag_steps` steps each (stage j predicts `j·lag_steps`
    /// steps ahead); with `stages = 0`, its prediction is compared with the
    /// state `lag_steps` later.
    pub fn new(reference: &'a ReferenceSpec, grid: Grid, stages: usize, lag_steps: usize, options: SummaryOptions) -> Self {
        let schedule = Schedule::new(reference, grid, stages, lag_steps, options);
        Self {
            reference,
            past: PastRows::new(schedule.lags.len(), schedule.lags.last().map_or(0, |l| l + 1)),
            schedule,
            store_state: stages > 0,
            tally: Tally::new(),
        }
    }

    fn mark_diverged(&mut self, t: f64) {
        self.tally.mark_diverged(t);
    }

    /// The summary of what was observed; `finished` says whether the run
    /// reached its last step.
    pub fn summary(&self, finished: bool) -> RunSummary {
        self.tally.summary(&self.schedule, finished)
    }
}

impl Observer for SummaryObserver<'_> {
    // Inlined into the loop, where it then needs no `Sample` in memory (and
    // compiles for the loop's CPU features); left to itself the compiler
    // declines (the loop is large).
    #[inline(always)]
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        let i = s.index;
        let (sched, tally) = (&self.schedule, &mut self.tally);
        tally.end_time = s.t;
        // Prediction errors whose true state is measured now: this step's
        // row is stored first (a row outlives the longest lag), then the
        // rows the stages predicted it from are read. (`x > err` rather
        // than `max`: a NaN is passed over either way, and the comparison
        // is one instruction.)
        self.past.store(i, if self.store_state { s.predictor_state } else { &s.prediction });
        let err = self.past.largest_miss(i, &sched.lags, &s.body);
        if err >= 0.0 {
            if i >= sched.final_from {
                tally.final_max = tally.final_max.max(err);
                tally.checked_final = true;
            }
            if i >= sched.three_quarters {
                tally.q4_max = tally.q4_max.max(err);
            } else if i >= sched.half {
                tally.q3_max = tally.q3_max.max(err);
            }
        }
        let (v, w) = (s.command[0].abs(), s.command[1].abs());
        if v > tally.peak_v {
            tally.peak_v = v;
        }
        if w > tally.peak_w {
            tally.peak_w = w;
        }
        // `!(x <= b)` is also true for NaN.
        let big = sched.options.blow_up;
        if !(err <= big && v <= big && w <= big) {
            tally.mark_diverged(s.t);
        }
        // Position error against the reference at t (squared: no root
        // needed), from the loop's own reference where it has one at hand
        // (t ≥ h).
        let d2 = match s.reference {
            Some(r) => r.distance_sq(&s.body),
            None => self.reference.at(s.t).distance_sq(&s.body),
        };
        tally.last_inside = d2 < sched.settle_sq;
        if !tally.last_inside {
            tally.last_outside = Some(i);
        }
        if i >= sched.tail_from {
            tally.sq_sum += d2;
            tally.sq_count += 1;
        }
        if tally.diverged_at.is_some() && sched.options.stop_on_blow_up {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// The rows of the last steps, `width` poses each (one per stage), each
/// pose as four numbers `[x, y, θ, θ]` (the heading twice, so that a pose
/// fills a vector register): row `k mod capacity` holds step `k` until it
/// is overwritten, `capacity` (a power of two) steps later. What
/// [`crate::history::RingBuffer`] does, with rows of fixed-size poses: on
/// its rows of any length the summarised run was slower (0.95×, median of
/// 10 alternating pairs).
#[derive(Debug, Clone)]
struct PastRows {
    rows: Vec<[f64; 4]>,
    width: usize,
    mask: usize,
}

impl PastRows {
    /// Room for at least `steps` rows (zeros).
    fn new(width: usize, steps: usize) -> Self {
        let capacity = steps.max(1).next_power_of_two();
        Self { rows: vec![[0.0; 4]; width * capacity], width, mask: capacity - 1 }
    }

    /// Stores step `k`'s row, `row` read as triples (as many as fit; the
    /// rest of the row keeps what it held).
    #[inline(always)]
    fn store(&mut self, k: usize, row: &[f64]) {
        let at = (k & self.mask) * self.width;
        for (slot, t) in self.rows[at..at + self.width].iter_mut().zip(row.chunks_exact(3)) {
            *slot = [t[0], t[1], t[2], t[2]];
        }
    }

    /// `max_j ‖body − pose j of step k − lags[j]‖∞` over the poses whose
    /// step is stored (`k ≥ lags[j]`; `lags` ascending, each below the
    /// capacity), or −1 if none is. A NaN difference is passed over.
    #[inline(always)]
    fn largest_miss(&self, k: usize, lags: &[usize], body: &Pose) -> f64 {
        let now = [body[0], body[1], body[2], body[2]];
        // Lane by lane (`e > m`, one vector maximum where the loop has
        // vectors), then across the lanes.
        let mut m = [-1.0f64; 4];
        for (j, &lag) in lags.iter().enumerate() {
            if k < lag {
                break;
            }
            let then = &self.rows[((k - lag) & self.mask) * self.width + j];
            for c in 0..4 {
                let e = (now[c] - then[c]).abs();
                m[c] = if e > m[c] { e } else { m[c] };
            }
        }
        let (a, b) = (if m[1] > m[0] { m[1] } else { m[0] }, if m[3] > m[2] { m[3] } else { m[2] });
        if b > a {
            b
        } else {
            a
        }
    }
}

/// The period of a reference, if it has one (s).
pub fn reference_lap(reference: &ReferenceSpec) -> Option<f64> {
    reference.period()
}

/// Runs one scenario and summarises it.
///
/// A blown-up run is cut short there when `options.stop_on_blow_up` (the
/// observer ends it).
pub fn run_one(scenario: &Scenario, options: &SummaryOptions) -> Result<RunSummary, ConfigError> {
    options.validate()?;
    let (grid, law) = scenario.validate()?;
    continuous_only(scenario)?;
    summarise(scenario, grid, &law, options)
}

/// [`run_one`] of a validated scenario (nothing validated again but the
/// options).
pub fn run_one_valid(scenario: &ValidScenario, options: &SummaryOptions) -> Result<RunSummary, ConfigError> {
    options.validate()?;
    continuous_only(scenario.scenario())?;
    summarise(scenario.scenario(), scenario.grid(), scenario.law(), options)
}

/// Batches summarise the continuous loop (10)–(12), (37) only.
fn continuous_only(scenario: &Scenario) -> Result<(), ConfigError> {
    if scenario.deploy.mode != SimulationMode::Continuous {
        return Err(ConfigError::new("simulation.mode", "batches run the continuous loop only"));
    }
    Ok(())
}

/// Runs a validated scenario's loop under a [`SummaryObserver`].
fn summarise(scenario: &Scenario, grid: Grid, law: &TrackingLaw, options: &SummaryOptions) -> Result<RunSummary, ConfigError> {
    scenario.with_loop(&grid, Summarise { scenario, law, grid, options })?
}

/// Runs a built loop under a [`SummaryObserver`].
struct Summarise<'a> {
    scenario: &'a Scenario,
    law: &'a TrackingLaw,
    grid: Grid,
    options: &'a SummaryOptions,
}

impl LoopVisitor for Summarise<'_> {
    type Output = Result<RunSummary, ConfigError>;

    fn visit<Pl: Plant, Pr: Predictor, M: Measurement>(self, plant: &Pl, predictor: &Pr, meas: &M, lag_steps: usize) -> Self::Output {
        let Self { scenario, law, grid, options } = self;
        let reference = &scenario.reference;
        let mut obs = SummaryObserver::new(reference, grid, predictor.stages(), lag_steps, *options);
        let cl = ClosedLoop { plant, predictor, reference, law };
        match cl.run_measured(meas, &scenario.initial_pose, grid, &mut obs) {
            // A run the observer stopped has its blow-up marked, which
            // the summary reads as not finished.
            Ok(()) => Ok(obs.summary(true)),
            Err(SimError::Diverged { time }) => {
                obs.mark_diverged(time);
                Ok(obs.summary(false))
            }
            Err(SimError::Config(c)) => Err(c),
        }
    }
}

/// Runs every scenario on rayon's pool and returns their summaries in the
/// slice's order. Every scenario is validated (once) before any runs.
pub fn run_batch(scenarios: &[Scenario], options: &SummaryOptions) -> Result<Vec<RunSummary>, BatchError> {
    let refuse = |index: usize, error: ConfigError| BatchError { index, name: scenarios[index].name.clone(), error };
    options.validate().map_err(|e| refuse(0, e))?;
    let valid = scenarios
        .iter()
        .enumerate()
        .map(|(i, s)| ValidScenario::new(s.clone()).map_err(|e| refuse(i, e)))
        .collect::<Result<Vec<_>, _>>()?;
    run_all(&valid, options)
}

/// [`run_batch`] of validated scenarios (as the binding and a sweep hold
/// them, [`ValidScenario::with_values`]): nothing is validated again but
/// the options and the mode.
pub fn run_batch_valid(scenarios: &[ValidScenario], options: &SummaryOptions) -> Result<Vec<RunSummary>, BatchError> {
    let refuse = |index: usize, error: ConfigError| BatchError { index, name: scenarios[index].scenario().name.clone(), error };
    options.validate().map_err(|e| refuse(0, e))?;
    run_all(scenarios, options)
}

/// One task of a batch on rayon's pool, by the runs' indices in the batch.
enum Job<'a> {
    /// Runs of one structure packed one per lane.
    Group(&'a [usize]),
    /// A run alone.
    Alone(usize),
}

/// Every scenario continuous (checked before any runs), then all run on
/// rayon's pool, in the slice's order: runs of one structure packed one per
/// SIMD lane, a group of up to [`LANES`] at a time (`packed`), the
/// rest alone.
fn run_all(scenarios: &[ValidScenario], options: &SummaryOptions) -> Result<Vec<RunSummary>, BatchError> {
    let refuse = |index: usize, error: ConfigError| BatchError { index, name: scenarios[index].scenario().name.clone(), error };
    for (i, s) in scenarios.iter().enumerate() {
        continuous_only(s.scenario()).map_err(|e| refuse(i, e))?;
    }
    let plan = packed::plan(scenarios);
    let alone = |i: usize| (i, summarise(scenarios[i].scenario(), scenarios[i].grid(), scenarios[i].law(), options));
    let jobs: Vec<Job<'_>> = plan.packed.iter().map(|g| Job::Group(g)).chain(plan.alone.iter().map(|&i| Job::Alone(i))).collect();
    let done: Vec<Vec<(usize, Result<RunSummary, ConfigError>)>> = jobs
        .par_iter()
        .map(|job| match *job {
            Job::Alone(i) => vec![alone(i)],
            Job::Group(runs) => {
                let group: Vec<&ValidScenario> = runs.iter().map(|&i| &scenarios[i]).collect();
                match packed::run_group(&group, options) {
                    Ok(sums) => runs.iter().copied().zip(sums.into_iter().map(Ok)).collect(),
                    // Alone, each run's refusal names its own index.
                    Err(_) => runs.iter().map(|&i| alone(i)).collect(),
                }
            }
        })
        .collect();
    let mut results: Vec<Option<Result<RunSummary, ConfigError>>> = vec![None; scenarios.len()];
    for (i, r) in done.into_iter().flatten() {
        results[i] = Some(r);
    }
    results.into_iter().enumerate().map(|(i, r)| r.expect("every run planned once").map_err(|e| refuse(i, e))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::simulate;

    fn short(lambda: f64, hbar: f64, duration: f64) -> Scenario {
        let mut s = Scenario::paper();
        s.predictor.stages = 1;
        s.predictor.gains = vec![[lambda; 3]];
        s.delay = hbar;
        s.duration = duration;
        s.step = 0.005;
        s
    }

    #[test]
    fn summary_matches_the_recorded_trajectory() {
        // The paper's run (60 s): every summary number recomputed from the
        // full trajectory that `simulate` records.
        let s = Scenario::paper();
        let sum = run_one(&s, &SummaryOptions::default()).unwrap();
        let tr = simulate(&s).unwrap();
        let (rows, n, m) = (tr.len(), 3, 40);
        let mut final_max = 0.0f64;
        for i in (rows - 1 - 1000)..rows {
            for j in 1..=n {
                if i >= j * m {
                    for k in 0..3 {
                        let e = tr.body[3 * i + k] - tr.stage_states[(i - j * m) * 9 + 3 * (j - 1) + k];
                        final_max = final_max.max(e.abs());
                    }
                }
            }
        }
        assert_eq!(sum.final_prediction_error, final_max);
        assert!(sum.converged && sum.final_prediction_error < 1e-9);
        let dist: Vec<f64> =
            (0..rows).map(|i| (tr.pose[3 * i] - tr.reference[3 * i]).hypot(tr.pose[3 * i + 1] - tr.reference[3 * i + 1])).collect();
        // 60 s ≥ one 40 s lap: the last lap.
        assert!((sum.tail - 40.0).abs() < 1e-12);
        let tail = &dist[rows - 1 - 40_000..];
        let rms = (tail.iter().map(|d| d * d).sum::<f64>() / tail.len() as f64).sqrt();
        assert!((sum.rms_position_error - rms).abs() < 1e-15 * rms.max(1e-300) + 1e-18, "{} {rms}", sum.rms_position_error);
        let last_out = dist.iter().rposition(|d| *d >= 0.01).unwrap();
        assert!(last_out > 0 && last_out < rows - 1);
        assert_eq!(sum.settling_time, Some((last_out + 1) as f64 * 1e-3));
        let pv = tr.command.chunks(2).map(|c| c[0].abs()).fold(0.0, f64::max);
        let pw = tr.command.chunks(2).map(|c| c[1].abs()).fold(0.0, f64::max);
        assert_eq!((sum.peak_linear_speed, sum.peak_angular_speed), (pv, pw));
        assert_eq!(sum.diverged_at, None);
        assert_eq!(sum.end_time, tr.t[rows - 1]);
        assert!(sum.prediction_error_trend.is_finite());
    }

    #[test]
    fn blow_up_is_a_summary_not_an_error() {
        // λ h̄ = 10·0.3 = 3 > π/2: unstable.
        let sum = run_one(&short(10.0, 0.3, 20.0), &SummaryOptions::default()).unwrap();
        assert!(!sum.converged);
        let t = sum.diverged_at.expect("blew up");
        assert!(t > 0.0 && t < 20.0 && sum.end_time == t);
        assert_eq!(sum.settling_time, None);
        // Without stopping early: the same verdict, at the same time.
        let opts = SummaryOptions { stop_on_blow_up: false, ..SummaryOptions::default() };
        let full = run_one(&short(10.0, 0.3, 20.0), &opts).unwrap();
        assert!(!full.converged && full.diverged_at == Some(t));
        assert!(full.end_time >= t);
    }

    #[test]
    fn scalar_margin_is_seen_by_simulation() {
        // λ = 4: π/(2λ) = 0.393 s. Well inside converges, well outside not.
        let inside = run_one(&short(4.0, 0.2, 20.0), &SummaryOptions::default()).unwrap();
        let outside = run_one(&short(4.0, 0.45, 20.0), &SummaryOptions::default()).unwrap();
        assert!(inside.converged, "{inside:?}");
        // Growing (trend > 1) or blown up (trend undefined).
        let trend = outside.prediction_error_trend;
        assert!(!outside.converged && (trend.is_nan() || trend > 1.0), "{outside:?}");
    }

    #[test]
    fn batch_keeps_order_and_matches_single_runs() {
        let scenarios: Vec<Scenario> =
            [(2.0, 0.1), (10.0, 0.3), (4.0, 0.05), (20.0, 0.2), (1.0, 0.01)].iter().map(|&(l, h)| short(l, h, 5.0)).collect();
        let opts = SummaryOptions::default();
        let batch = run_batch(&scenarios, &opts).unwrap();
        // Compared by their printed form, in which NaN equals NaN.
        let same = |a: &RunSummary, b: &RunSummary| format!("{a:?}") == format!("{b:?}");
        for (s, b) in scenarios.iter().zip(&batch) {
            assert!(same(b, &run_one(s, &opts).unwrap()));
        }
        // The same again (deterministic), and a mix of outcomes.
        let again = run_batch(&scenarios, &opts).unwrap();
        assert!(batch.iter().zip(&again).all(|(a, b)| same(a, b)));
        assert!(batch.iter().any(|b| b.converged) && batch.iter().any(|b| b.diverged_at.is_some()));
        // Validated scenarios run to the same summaries, bit for bit.
        let valid: Vec<ValidScenario> = scenarios.iter().map(|s| ValidScenario::new(s.clone()).unwrap()).collect();
        let from_valid = run_batch_valid(&valid, &opts).unwrap();
        assert!(batch.iter().zip(&from_valid).all(|(a, b)| same(a, b)));
        assert!(valid.iter().zip(&batch).all(|(v, b)| same(&run_one_valid(v, &opts).unwrap(), b)));
    }

    #[test]
    fn validated_scenarios_are_refused_by_index_for_the_mode_and_the_options() {
        let mut sampled = short(4.0, 0.1, 5.0);
        sampled.deploy.mode = SimulationMode::Sampled;
        sampled.deploy.control_period = Some(0.05);
        let valid = [ValidScenario::new(short(4.0, 0.1, 5.0)).unwrap(), ValidScenario::new(sampled.clone()).unwrap()];
        let err = run_batch_valid(&valid, &SummaryOptions::default()).unwrap_err();
        assert_eq!((err.index, err.error.key.as_str()), (1, "simulation.mode"));
        // The same refusal as the scenarios' own batch.
        let plain = run_batch(&[short(4.0, 0.1, 5.0), sampled], &SummaryOptions::default()).unwrap_err();
        assert_eq!((plain.index, plain.error), (err.index, err.error));
        let opts = SummaryOptions { tail: Some(0.0), ..SummaryOptions::default() };
        assert_eq!(run_batch_valid(&valid[..1], &opts).unwrap_err().error.key, "tail");
    }

    #[test]
    fn refused_scenario_names_its_index() {
        let mut bad = short(4.0, 0.1, 5.0);
        bad.step = 0.003; // does not divide h̄ = 0.1
        let err = run_batch(&[short(4.0, 0.1, 5.0), bad], &SummaryOptions::default()).unwrap_err();
        assert_eq!(err.index, 1);
        assert_eq!(err.error.key, "simulation.step");
        let opts = SummaryOptions { tolerance: -1.0, ..SummaryOptions::default() };
        assert_eq!(run_batch(&[short(4.0, 0.1, 5.0)], &opts).unwrap_err().error.key, "tolerance");
    }

    #[test]
    fn no_predictor_compares_the_prediction_h_later() {
        let mut s = short(4.0, 0.1, 5.0);
        s.predictor.kind = crate::predictor::PredictorKind::None;
        let sum = run_one(&s, &SummaryOptions::default()).unwrap();
        // ξr(t) used as ξr(t + h) while moving: a prediction error of about vd·h.
        assert!(!sum.converged && sum.final_prediction_error > 1e-3, "{sum:?}");
    }
}
