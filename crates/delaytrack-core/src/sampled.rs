//! Sampled-data simulation (`[simulation] mode = "sampled"`): the discrete
//! [`Tracker`] at the control period Ts drives the continuous plant through
//! a zero-order hold, as on the real robot.
//!
//! Per tick k (t_k = k·Ts):
//! 1. the motion-capture sample of t_k is taken from the true pose, with the
//!    scenario's noise (`[noise]`, drawn per sample), lost with probability
//!    `plant.drop_rate`, and delivered after a latency uniform in
//!    `[0, delay.jitter)` (seeded); so the total delay is
//!    `h(t) = h + latency`, bounded by `h + J`;
//! 2. the tracker is given the newest sample that has arrived by t_k;
//! 3. the plant integrates `[t_k, t_{k+1}]` by RK4 with `simulation.step`
//!    sub-steps under the held command computed `h` earlier (`delay.actual`
//!    when set; a delay that steps or drifts, [`crate::delay_profile`], is
//!    read at each sub-step's start), through the `[plant]` non-idealities.
//!
//! One row per tick is recorded, in the layout of the continuous run.

use crate::delay_profile::DelayProfile;
use crate::error::{ConfigError, SimError};
use crate::measurement::{uniform, Exact, Measurement, PoseNoise};
use crate::model::{body_to_world, Command, Pose};
use crate::plant::{KinematicUnicycle, Plant, PlantSpec, RobotPlant};
use crate::reference::Reference;
use crate::tracker::{periods, PoseSample, Tracker, TrackerConfig};
use crate::trajectory::Trajectory;

/// The plain parts of one sampled run: the tracker, the plant and what
/// happens to the poses on the way. A scenario builds it
/// (`Scenario::sampled_run`, once the scenario is validated); nothing here
/// knows of scenario files.
#[derive(Debug, Clone)]
pub struct SampledRun {
    /// The tracker (`period` is the control period Ts, s; `reference` the
    /// path the run is recorded against).
    pub tracker: TrackerConfig,
    /// The plant the held commands drive (`[plant]`).
    pub plant: PlantSpec,
    /// The robot's world pose at t = 0, (m, m, rad).
    pub initial_pose: Pose,
    /// Run length, s: a whole number of control periods.
    pub duration: f64,
    /// The plant's RK4 sub-step, s: divides Ts.
    pub step: f64,
    /// The delay the plant applies over time (its initial value, s, a
    /// whole number of control periods; the tracker's h unless
    /// `delay.actual` says otherwise).
    pub delay: DelayProfile,
    /// Jitter bound J, s: each pose arrives after a latency uniform in [0, J).
    pub jitter: f64,
    pub jitter_seed: u64,
    /// Probability that a pose sample is lost, in [0, 1).
    pub drop_rate: f64,
    pub drop_seed: u64,
    /// Pose measurement noise (None: exact poses).
    pub noise: Option<PoseNoise>,
}

/// Runs a sampled loop and records one row per tick (the tracker built
/// from `run.tracker` here).
pub fn simulate_sampled(run: &SampledRun) -> Result<Trajectory, SimError> {
    simulate_sampled_with(run, Tracker::new(run.tracker.clone())?)
}

/// [`simulate_sampled`] with the tracker already built: `tracker` is
/// `Tracker::new(run.tracker)`, not yet updated (what a validated scenario
/// keeps, so that its runs do not build it again).
pub fn simulate_sampled_with(run: &SampledRun, tracker: Tracker) -> Result<Trajectory, SimError> {
    debug_assert!(tracker.config() == &run.tracker && tracker.stats() == Default::default(), "the run's own tracker, fresh");
    match &run.noise {
        None => run_measured(run, tracker, &Exact),
        Some(noise) => run_measured(run, tracker, noise),
    }
}

fn run_measured<M: Measurement>(run: &SampledRun, tracker: Tracker, meas: &M) -> Result<Trajectory, SimError> {
    if run.plant.is_ideal() {
        run_plant(run, tracker, meas, &KinematicUnicycle)
    } else {
        run_plant(run, tracker, meas, &RobotPlant { spec: run.plant })
    }
}

/// Streams of the seeded draws.
const DROP: u64 = 1;
const LATENCY: u64 = 2;

fn run_plant<M: Measurement, Pl: Plant>(run: &SampledRun, mut tracker: Tracker, meas: &M, plant: &Pl) -> Result<Trajectory, SimError> {
    let ts = run.tracker.period;
    let ticks = periods(run.duration, ts).expect("validated");
    let sub = periods(ts, run.step).expect("validated");
    let dt = ts / sub as f64;
    let plant_delay = match run.delay.initial {
        0.0 => Some(0),
        a => periods(a, ts),
    }
    .ok_or_else(|| ConfigError::new("delay.actual", format!("is not a whole number of control periods of {ts} s")))?;
    // The commands sent, as far back as the plant's largest delay reaches,
    // and never more than the run sends (a delay longer than the run keeps
    // every command, not a ring sized for the delay).
    let reach = if run.delay.is_constant() { plant_delay + 1 } else { (run.delay.max_over(run.duration) / ts).ceil() as usize + 2 };
    let kept = reach.min(ticks + 2);
    let varying = !run.delay.is_constant();
    let law = tracker.config().law;
    let stages = tracker.stages();
    let rows = ticks + 1;
    let mut tr = Trajectory::with_capacity(stages, rows);
    let p = plant.dim();
    assert!(p <= 8, "plant state too large");
    let mut x = [0.0; 8];
    plant.initial_state(&run.initial_pose, &mut x[..p]);
    // Commands on their way to the robot, and the captured samples still
    // in flight (stamp, noisy world pose, arrival time; NaN arrival: lost).
    let mut queue: Vec<Command> = vec![[0.0; 2]; kept];
    let flight = (run.jitter / ts).ceil() as usize + 2;
    let mut captured: Vec<(PoseSample, f64)> = vec![(PoseSample { stamp: f64::NAN, pose: [0.0; 3] }, f64::NAN); flight];
    for k in 0..=ticks {
        let t = k as f64 * ts;
        let body = plant.body_pose(&x[..p]);
        // 1. Capture.
        let noisy = body_to_world(&meas.measure(k, &body));
        let lost = run.drop_rate > 0.0 && uniform(run.drop_seed, DROP, k as u64) < run.drop_rate;
        let arrival = if lost { f64::NAN } else { t + run.jitter * uniform(run.jitter_seed, LATENCY, k as u64) };
        captured[k % flight] = (PoseSample { stamp: t, pose: noisy }, arrival);
        // 2. The newest sample arrived by t.
        let newest =
            (0..flight.min(k + 1)).map(|back| captured[(k - back) % flight]).find(|(_, arr)| *arr <= t + 1e-12).map(|(smp, _)| smp);
        let u = tracker.update(t, newest);
        queue[k % kept] = u;
        let r = run.tracker.reference.at(t);
        tr.t.push(t);
        tr.pose.extend_from_slice(&body_to_world(&body));
        tr.body.extend_from_slice(&body);
        tr.command.extend_from_slice(&u);
        tr.reference.extend_from_slice(&[r.x, r.y, r.theta]);
        tr.stage_states.extend_from_slice(tracker.stage_states());
        tr.prediction.extend_from_slice(&tracker.prediction());
        tr.tracking_error.extend_from_slice(&law.errors(&body, &r));
        if k == ticks {
            break;
        }
        // 3. The plant over the tick, under the command computed h earlier
        // (for a varying delay, the one in effect at each sub-step's start).
        let sent = |tick: Option<usize>| tick.map_or([0.0; 2], |i| queue[i % kept]);
        let held = sent(k.checked_sub(plant_delay));
        for j in 0..sub {
            let u = if varying { sent(run.delay.tick_in_effect(t + j as f64 * dt, ts)) } else { held };
            rk4(plant, &mut x[..p], u, dt);
        }
        if x[..p].iter().any(|v| !v.is_finite()) {
            return Err(SimError::Diverged { time: t + ts });
        }
    }
    Ok(tr)
}

/// One RK4 step of the plant under a constant command.
fn rk4<Pl: Plant>(plant: &Pl, x: &mut [f64], u: Command, dt: f64) {
    let p = x.len();
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = ([0.0; 8], [0.0; 8], [0.0; 8], [0.0; 8], [0.0; 8]);
    plant.rates(x, u, &mut k1[..p]);
    for i in 0..p {
        tmp[i] = x[i] + 0.5 * dt * k1[i];
    }
    plant.rates(&tmp[..p], u, &mut k2[..p]);
    for i in 0..p {
        tmp[i] = x[i] + 0.5 * dt * k2[i];
    }
    plant.rates(&tmp[..p], u, &mut k3[..p]);
    for i in 0..p {
        tmp[i] = x[i] + dt * k3[i];
    }
    plant.rates(&tmp[..p], u, &mut k4[..p]);
    for i in 0..p {
        x[i] += dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
}
