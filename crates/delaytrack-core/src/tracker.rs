//! The deployable, discrete-time tracker: fed the latest measured pose at
//! every control tick, it returns the command for that tick.
//!
//! This is the chain (10)–(12) and the law (37) of the paper, run at a
//! control period `Ts` instead of integrated as a delay-differential system.
//!
//! # Discretization of the chain (10)
//!
//! On a tick `[t_k, t_k + Ts)` the robot receives a held command (zero-order
//! hold), and every delay in (10) is a whole number of periods (h̄ = m·Ts),
//! so stage j's input `u_j = u(t − (n−j)h̄)` is exactly constant over the
//! tick: `u_{k−(n−j)m}`. The injection term `Λj (r_j − ŵj(t − h̄))` is taken
//! at the tick's start (`r_1` the pose measured at t_k, `r_j = ŵ_{j−1}(t_k)`,
//! `ŵj(t_k − h̄)` the stored state m ticks back) and held. With both held,
//! stage j's equation is linear with constant coefficients, and it is solved
//! **exactly** over the period (exact ZOH): with `z = ŵj1 + i ŵj2`,
//! `c = Λj ⊙ (r_j − ŵj(t−h̄))`, `b = (v_j + c1) + i c2`, `a = ω_j Ts / 2`,
//!
//! ```text
//! z(t_k+Ts) = e^{−2ia} z(t_k) + Ts e^{−ia} sinc(a) b,   ŵj3(t_k+Ts) = ŵj3(t_k) + (ω_j + c3) Ts.
//! ```
//!
//! Why this choice: when the predictions are exact the injection terms are
//! zero and each stage moves exactly as the (held-command) unicycle does, so
//! exact prediction is a fixed point of the discrete chain for any Ts — no
//! discretization error where it matters (an RK4 step would leave an
//! O(Ts⁵) error per tick there). The held injection makes the transient
//! first order in Ts, the same order as the zero-order hold of the command
//! itself. One `sin_cos` per stage per tick.
//!
//! # The law
//!
//! `u_k = (37)(ŵn(t_k), ξd(t_k + h))`: the command computed at t_k reaches
//! the wheels at t_k + h (h the input delay), so it aims at the reference
//! there, as in the continuous simulator.
//!
//! # Fixed-age measurements (beyond the paper)
//!
//! Poses carry their capture time. With `pose_age = Some(D)` the tracker
//! buffers the poses and feeds the chain, at t_k, the pose captured at
//! `t_k − D` (linear interpolation between the two samples around it). The
//! chain then sees a constant total delay `H = h + D` (a measurement delay
//! and an input delay add up for the unicycle), so it is built for H:
//! `h̄ = H/n`, and ŵn still estimates ξr(t_k + h). The delay the chain must
//! compensate grows by D, but it no longer jitters.
//!
//! # Bad input: the rules
//!
//! Every rule leaves the command finite; [`TrackerStats`] counts each case.
//!
//! | input | rule |
//! |---|---|
//! | tick time `t` not finite, or not after the last tick | the tick is refused: the last command is held, nothing advances (`refused_ticks`) |
//! | a pose or stamp that is not finite | ignored and counted (`nonfinite`); the tick runs without a pose |
//! | a stamp earlier than the last accepted one | ignored and counted (`out_of_order`) |
//! | the same stamp again | not new: the tick runs without a pose (`repeated`) |
//! | a stamp after `t` | ignored and counted (`future`) |
//! | a pose older than the buffer (plain: H; fixed-age: D + Ts) | ignored and counted (`too_old`) |
//! | a tick without a usable pose | stage 1's injection is skipped (it predicts open loop over the tick) (`blind_ticks`) |
//! | no accepted pose for longer than `timeout` | stop: the command is (0, 0) until a pose arrives (`stopped_ticks`) |
//! | before the first accepted pose | (0, 0); the chain starts at the first pose (`waiting_ticks`) |
//!
//! No allocation happens after construction: every buffer is sized once.
//!
//! # Acceleration limits (beyond the paper)
//!
//! With `accel_limits` `(a_v, a_ω)` set, the command goes through a rate
//! limiter, as Nav2's velocity smoother and ros2_control's diff drive
//! controller have one: the limited command `s_k` follows the law's `u_k`
//! by at most `a·Ts` a tick, per axis, and stays within the law's and the
//! robot's clamps (so that it never winds up beyond what the wheels get):
//! `s_k = clamp(s_{k−1} + clamp(u_k − s_{k−1}, ±a·Ts), ±min(limits, robot_limits))`.
//! Then, in this order, the resolution grid (the grid value nearest `s_k`,
//! within the law's limits) and the robot's clamp give what the wheels get,
//! and that is what the chain (10) is fed, so an exact model keeps an exact
//! prediction (tested with the limit active). Without a grid the commands
//! sent change by at most `a·Ts` a tick; with one they are `s_k` on the
//! grid, so a change is at most `a·Ts` plus one grid step, and `a·Ts` on
//! average (the robot, truncating a smoother's output, gets the same); a
//! limited command halfway between two grid values takes the one nearer
//! the last, the smaller change. The limiter holds through stops and timeouts (the command
//! ramps down to zero); [`Tracker::reset`] starts it again from zero.

use crate::control::{CommandLimits, TrackingLaw};
use crate::error::ConfigError;
use crate::history::RingBuffer;
use crate::model::{body_to_world, world_to_body, wrap_angle, Command, Pose};
use crate::plant::for_truncation;
use crate::predictor::InitialPrediction;
use crate::reference::{RefPoint, Reference, ReferenceSpec};
use crate::rules::{positive, positive_or_off, positive_triples};

/// Counts of what the tracker did with its input (see the module's rules).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// Ticks that produced a command from the chain.
    pub ticks: u64,
    /// Poses accepted.
    pub accepted: u64,
    pub nonfinite: u64,
    pub out_of_order: u64,
    pub repeated: u64,
    pub future: u64,
    pub too_old: u64,
    pub blind_ticks: u64,
    pub stopped_ticks: u64,
    pub waiting_ticks: u64,
    pub refused_ticks: u64,
}

/// A pose measurement: capture time (s) and world pose (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub stamp: f64,
    pub pose: Pose,
}

/// The plain configuration of a [`Tracker`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Control period Ts, s.
    pub period: f64,
    /// Input delay h, s (the command computed at t acts at t + h).
    pub delay: f64,
    /// Fixed-age mode: the measurement age D, s (None: the latest pose is
    /// taken as the current one, as in the paper).
    pub pose_age: Option<f64>,
    /// Gains per stage, 1/s (empty: no predictor, the law acts on the pose).
    pub gains: Vec<[f64; 3]>,
    pub initial: InitialPrediction,
    pub law: TrackingLaw,
    pub reference: ReferenceSpec,
    /// Stop after this long without an accepted pose, s.
    pub timeout: f64,
    /// The robot truncates commands to multiples of this (m/s and rad/s;
    /// `plant.command_resolution`, Turtlebot3: 0.01). The tracker then
    /// sends each command nudged to read as the nearest multiple
    /// ([`crate::plant::for_truncation`]) and feeds its chain that multiple,
    /// which is what the wheels get, so the chain's model stays exact.
    /// None: commands are sent, and fed back, as computed.
    pub command_resolution: Option<f64>,
    /// The robot's own clamp after its truncation (`plant.max_linear_speed`,
    /// `plant.max_angular_speed`; Waffle Pi: 0.26 m/s, 1.82 rad/s): fed back
    /// with the truncation, so the chain sees a saturated command as the
    /// wheels get it. [`CommandLimits::NONE`] for none.
    pub robot_limits: CommandLimits,
    /// Acceleration limits, m/s² and rad/s² (`robot.max_linear_accel`,
    /// `robot.max_angular_accel`; Turtlebot3's Nav2 velocity smoother:
    /// 2.5, 3.2): each tick the command may change by at most `a·Ts` per
    /// axis from the last one (see the module's "Acceleration limits").
    /// [`CommandLimits::NONE`] for none.
    pub accel_limits: CommandLimits,
}

impl TrackerConfig {
    /// The total delay the chain compensates, `H = h + D`, s.
    pub fn horizon(&self) -> f64 {
        self.delay + self.pose_age.unwrap_or(0.0)
    }
}

/// `Some(k)` when `total ≈ k · step`, `k ≥ 1` whole (relative 1e-9).
pub(crate) fn periods(total: f64, step: f64) -> Option<usize> {
    let k = (total / step).round();
    if (1.0..1e9).contains(&k) && (k * step - total).abs() <= 1e-9 * total.abs() {
        Some(k as usize)
    } else {
        None
    }
}

/// The fixed age D (s) the fixed-age mode buffers poses to, for latencies
/// below the jitter bound `jitter` J (s): the smallest whole number of
/// periods ≥ J for which (h + D)/n is a whole number of periods, with `delay`
/// h (s), `period` Ts (s) and `stages` n (1 without a chain). None when
/// J = 0: nothing to compensate.
pub fn fixed_age(delay: f64, period: f64, jitter: f64, stages: usize) -> Result<Option<f64>, ConfigError> {
    if jitter == 0.0 {
        return Ok(None);
    }
    let h = periods(delay, period)
        .ok_or_else(|| ConfigError::new("delay.input", format!("{delay} s is not a whole number of control periods of {period} s")))?;
    let n = stages.max(1);
    let mut age = (jitter / period - 1e-9).ceil().max(1.0) as usize;
    while !(h + age).is_multiple_of(n) {
        age += 1;
    }
    Ok(Some(age as f64 * period))
}

/// The discrete tracker (see the module docs).
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    n: usize,
    /// h̄ in ticks.
    m: usize,
    /// h in ticks (the law's preview).
    h_ticks: usize,
    /// D in ticks (fixed-age mode).
    age_ticks: usize,
    /// Per-stage `(λ1, λ2, λ3)`.
    gains: Vec<[f64; 3]>,
    w: Vec<f64>,
    w_next: Vec<f64>,
    /// Stage states per tick (width 3n).
    w_hist: RingBuffer,
    /// Commands per tick (width 2).
    u_hist: RingBuffer,
    /// Accepted poses (width 4: stamp, x, y, θ unwrapped), fixed-age mode.
    poses: RingBuffer,
    pose_count: usize,
    k: usize,
    started: bool,
    last_t: f64,
    last_stamp: f64,
    last_theta: f64,
    last_body: Pose,
    last_command: Command,
    /// The rate limiter's state `s_{k−1}` (the limited command before the grid).
    limited: Command,
    /// The grid value the robot read of the last command (with a resolution).
    last_read: Command,
    stats: TrackerStats,
}

impl Tracker {
    /// Builds a tracker; refuses a period that does not divide h̄ = H/n into
    /// whole ticks (the error says which periods would).
    pub fn new(cfg: TrackerConfig) -> Result<Self, ConfigError> {
        let ts = cfg.period;
        positive("simulation.control_period", ts)?;
        positive("delay.input", cfg.delay)?;
        positive("timeout", cfg.timeout)?;
        positive_or_off("plant.command_resolution", cfg.command_resolution)?;
        crate::rules::positive_limit("robot.max_linear_accel", cfg.accel_limits.linear)?;
        crate::rules::positive_limit("robot.max_angular_accel", cfg.accel_limits.angular)?;
        let h_ticks = periods(cfg.delay, ts).ok_or_else(|| fit_error("delay.input", "h", cfg.delay, ts))?;
        let age_ticks = match positive_or_off("delay.pose_age", cfg.pose_age)? {
            None => 0,
            Some(d) => periods(d, ts).ok_or_else(|| fit_error("delay.pose_age", "D", d, ts))?,
        };
        positive_triples("predictor.gains", &cfg.gains)?;
        let n = cfg.gains.len();
        let horizon = cfg.horizon();
        let m = if n == 0 {
            h_ticks + age_ticks
        } else {
            let hbar = horizon / n as f64;
            periods(hbar, ts).ok_or_else(|| fit_error("simulation.control_period", "h̄ = H/n", hbar, ts))?
        };
        let width = 3 * n;
        let u_cap = (n.saturating_sub(1) * m).max(1) + 2;
        Ok(Self {
            n,
            m,
            h_ticks,
            age_ticks,
            gains: cfg.gains.clone(),
            w: vec![0.0; width],
            w_next: vec![0.0; width],
            w_hist: RingBuffer::new(width, m + 2),
            u_hist: RingBuffer::new(2, u_cap),
            poses: RingBuffer::new(4, age_ticks + 4),
            pose_count: 0,
            k: 0,
            started: false,
            last_t: f64::NEG_INFINITY,
            last_stamp: f64::NEG_INFINITY,
            last_theta: 0.0,
            last_body: [0.0; 3],
            last_command: [0.0; 2],
            limited: [0.0; 2],
            last_read: [0.0; 2],
            stats: TrackerStats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Number of stages n.
    pub fn stages(&self) -> usize {
        self.n
    }

    /// h̄ in ticks.
    pub fn ticks_per_stage(&self) -> usize {
        self.m
    }

    /// The stage states ŵ1..ŵn (body frame, m, m, rad), 3n numbers.
    /// These are the states at the last tick's time t_k, the ones its
    /// command was computed from (zeros before the first tick).
    pub fn stage_states(&self) -> &[f64] {
        self.w_hist.row(self.k.wrapping_sub(1))
    }

    /// The prediction ξ̂r(t + h) the law acted on at the last tick (body
    /// frame; the last measured pose without a predictor).
    pub fn prediction(&self) -> Pose {
        if self.n == 0 {
            self.last_body
        } else {
            // `w` was advanced after the command: the law used the stored row.
            let row = self.w_hist.row(self.k.wrapping_sub(1));
            let i = 3 * self.n - 3;
            [row[i], row[i + 1], row[i + 2]]
        }
    }

    /// Hands the tracker a new path: from `start` (s, on the reference's
    /// clock) over `blend` s the reference moves from the current one to
    /// `new` by a smooth step ([`crate::reference::Joined`]), so the command
    /// has no jump; after `start + blend` it is `new`. A hand-over already
    /// complete by `start` is dropped from the chain of references, so a
    /// tracker that is handed paths for hours does not keep them all.
    pub fn set_reference(&mut self, new: ReferenceSpec, start: f64, blend: f64) -> Result<(), ConfigError> {
        crate::rules::finite("start", start)?;
        positive("blend", blend)?;
        let mut old = self.cfg.reference.clone();
        while let ReferenceSpec::Joined(j) = &old {
            if j.start + j.length > start {
                break;
            }
            old = j.new.clone();
        }
        self.cfg.reference = ReferenceSpec::Joined(std::sync::Arc::new(crate::reference::Joined { old, new, start, length: blend }));
        Ok(())
    }

    /// The virtual robot (35) at time `t` (s): the desired pose the law
    /// tracks, ξd(t), with its inputs.
    pub fn reference(&self, t: f64) -> RefPoint {
        self.cfg.reference.at(t)
    }

    /// The tracking error es(t) (34) of the world pose `pose` (m, m, rad)
    /// against the virtual robot at `t`, in the law's error definition: the
    /// error a log records beside the command (the law itself acts on the
    /// prediction, not on this).
    pub fn tracking_error(&self, t: f64, pose: &Pose) -> Pose {
        self.cfg.law.errors(&world_to_body(pose), &self.reference(t))
    }

    /// The last command returned, (m/s, rad/s).
    pub fn last_command(&self) -> Command {
        self.last_command
    }

    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Back to the state before the first tick (counts cleared too).
    pub fn reset(&mut self) {
        self.k = 0;
        self.started = false;
        self.pose_count = 0;
        self.last_t = f64::NEG_INFINITY;
        self.last_stamp = f64::NEG_INFINITY;
        self.last_command = [0.0; 2];
        self.limited = [0.0; 2];
        self.last_read = [0.0; 2];
        self.stats = TrackerStats::default();
    }

    /// Accepts or rejects a sample (the rules of the module docs); returns
    /// the accepted world pose with θ unwrapped.
    fn accept(&mut self, t: f64, s: &PoseSample) -> Option<Pose> {
        let st = &mut self.stats;
        if !(s.stamp.is_finite() && s.pose.iter().all(|x| x.is_finite())) {
            st.nonfinite += 1;
            return None;
        }
        if s.stamp > t + 1e-9 {
            st.future += 1;
            return None;
        }
        if s.stamp < self.last_stamp {
            st.out_of_order += 1;
            return None;
        }
        if s.stamp == self.last_stamp {
            st.repeated += 1;
            return None;
        }
        let max_age = if self.cfg.pose_age.is_some() { (self.age_ticks + 1) as f64 * self.cfg.period } else { self.cfg.horizon() };
        if t - s.stamp > max_age + 1e-9 {
            st.too_old += 1;
            return None;
        }
        st.accepted += 1;
        let theta =
            if self.pose_count == 0 && !self.started { s.pose[2] } else { self.last_theta + wrap_angle(s.pose[2] - self.last_theta) };
        self.last_theta = theta;
        self.last_stamp = s.stamp;
        let pose = [s.pose[0], s.pose[1], theta];
        let row = self.poses.row_mut(self.pose_count);
        row.copy_from_slice(&[s.stamp, pose[0], pose[1], pose[2]]);
        self.pose_count += 1;
        Some(pose)
    }

    /// The body-frame pose of age D at time t (interpolated), if buffered.
    fn aged(&self, t: f64) -> Option<Pose> {
        let tau = t - self.age_ticks as f64 * self.cfg.period;
        let eps = 1e-9 * (1.0 + tau.abs());
        let held = self.pose_count.min(self.poses.capacity());
        let mut later: Option<&[f64]> = None;
        for back in 1..=held {
            let row = self.poses.row(self.pose_count - back);
            if (row[0] - tau).abs() <= eps {
                return Some(world_to_body(&[row[1], row[2], row[3]]));
            }
            if row[0] < tau {
                let b = later?;
                if b[0] - row[0] > 2.0 * self.cfg.period + eps {
                    return None;
                }
                let s = (tau - row[0]) / (b[0] - row[0]);
                let p = [row[1] + s * (b[1] - row[1]), row[2] + s * (b[2] - row[2]), row[3] + s * (b[3] - row[3])];
                return Some(world_to_body(&p));
            }
            later = Some(row);
        }
        None
    }

    /// One control tick at time `t` (s, on the reference's clock) with the
    /// latest pose measurement, if any; returns `(v, ω)` (m/s, rad/s) to
    /// send now. Never returns a non-finite command.
    pub fn update(&mut self, t: f64, sample: Option<PoseSample>) -> Command {
        if !(t.is_finite() && t > self.last_t) {
            self.stats.refused_ticks += 1;
            return self.last_command;
        }
        self.last_t = t;
        let fresh = sample.and_then(|s| self.accept(t, &s));
        if !self.started {
            let Some(pose) = fresh else {
                self.stats.waiting_ticks += 1;
                self.last_command = [0.0; 2];
                return self.last_command;
            };
            self.start(&world_to_body(&pose));
        }
        let measured = if self.cfg.pose_age.is_some() { self.aged(t) } else { fresh.map(|p| world_to_body(&p)) };
        if let Some(b) = measured {
            self.last_body = b;
        } else {
            self.stats.blind_ticks += 1;
        }
        self.stats.ticks += 1;
        let stale = t - self.last_stamp > self.cfg.timeout;
        let k = self.k;
        let width = 3 * self.n;
        // The law (37) on ŵn(t_k) (or the measured pose), aimed at ξd(t_k + h).
        let mut u = if stale {
            self.stats.stopped_ticks += 1;
            [0.0; 2]
        } else {
            let pred = if self.n == 0 { self.last_body } else { [self.w[width - 3], self.w[width - 2], self.w[width - 1]] };
            let r = self.cfg.reference.at(t + self.h_ticks as f64 * self.cfg.period);
            self.cfg.law.command(&pred, &r)
        };
        if !(u[0].is_finite() && u[1].is_finite()) {
            self.stats.stopped_ticks += 1;
            u = [0.0; 2];
        }
        u = self.rate_limited(u);
        // The chain is fed what the wheels will get.
        let applied = match self.cfg.command_resolution {
            Some(q) => {
                let lim = self.cfg.law.limits;
                let (v, w) = (self.tie_toward_last(0, u[0], q), self.tie_toward_last(1, u[1], q));
                let ((v, v_read), (w, w_read)) = (on_grid(v, q, lim.linear), on_grid(w, q, lim.angular));
                u = [v, w];
                self.last_read = [v_read, w_read];
                [v_read, w_read]
            }
            None => u,
        };
        let applied = self.cfg.robot_limits.apply(applied);
        self.u_hist.row_mut(k).copy_from_slice(&applied);
        if self.n > 0 {
            self.w_hist.row_mut(k).copy_from_slice(&self.w);
            self.advance(measured.as_ref());
        }
        self.k += 1;
        self.last_command = u;
        u
    }

    /// The rate limiter (module docs, "Acceleration limits"): `u` moved at
    /// most `a·Ts` per axis from the last limited command, within the
    /// law's and the robot's clamps. An axis without a limit passes `u` as it is.
    fn rate_limited(&mut self, u: Command) -> Command {
        let (acc, robot, law, ts) = (self.cfg.accel_limits, self.cfg.robot_limits, self.cfg.law.limits, self.cfg.period);
        let mut out = u;
        for (i, (a, lim)) in
            [(acc.linear, robot.linear.min(law.linear)), (acc.angular, robot.angular.min(law.angular))].into_iter().enumerate()
        {
            if a.is_finite() {
                let (prev, step) = (self.limited[i], a * ts);
                // `u` itself where it is within reach (prev + (u − prev) may
                // round past it, and past the law's limit).
                let next = if (u[i] - prev).abs() <= step { u[i] } else { prev + step.copysign(u[i] - prev) };
                out[i] = next.clamp(-lim, lim);
            }
        }
        self.limited = out;
        out
    }

    /// With an acceleration limit on axis `i`, a limited command `x` halfway
    /// between two grid values (as `a·Ts` often is: 2.5 m/s² × 10 ms is 2.5
    /// steps of 0.01) goes to the one nearer the last grid value read, the
    /// smaller change; otherwise `x` as it is.
    fn tie_toward_last(&self, i: usize, x: f64, q: f64) -> f64 {
        let a = [self.cfg.accel_limits.linear, self.cfg.accel_limits.angular][i];
        let k = x / q;
        if !(a.is_finite() && k.is_finite()) || (k - k.floor() - 0.5).abs() > 1e-9 {
            return x;
        }
        let (lo, hi) = (k.floor() * q, k.ceil() * q);
        let last = self.last_read[i];
        if (lo - last).abs() <= (hi - last).abs() {
            lo
        } else {
            hi
        }
    }

    fn start(&mut self, body: &Pose) {
        let w0 = match self.cfg.initial {
            InitialPrediction::Zero => [0.0; 3],
            InitialPrediction::Measured => *body,
        };
        for s in self.w.chunks_exact_mut(3) {
            s.copy_from_slice(&w0);
        }
        self.w_hist.fill_rows(&self.w);
        self.u_hist.fill_rows(&[0.0, 0.0]);
        self.k = 0;
        self.started = true;
    }

    /// The exact-ZOH step of the chain (module docs) from t_k to t_k + Ts.
    #[inline]
    fn advance(&mut self, measured: Option<&Pose>) {
        let (n, m, k, ts) = (self.n, self.m, self.k, self.cfg.period);
        let delayed = self.w_hist.row(k.wrapping_sub(m));
        let mut r = measured.copied();
        for j in 0..n {
            let lag = (n - 1 - j) * m;
            let u = self.u_hist.row(k.wrapping_sub(lag));
            let (v, om) = (u[0], u[1]);
            let w = &self.w[3 * j..3 * j + 3];
            let l = self.gains[j];
            let c = match r {
                Some(r) => [l[0] * (r[0] - delayed[3 * j]), l[1] * (r[1] - delayed[3 * j + 1]), l[2] * (r[2] - delayed[3 * j + 2])],
                None => [0.0; 3],
            };
            let a = 0.5 * om * ts;
            let (s, co) = crate::fastmath::sin_cos(a);
            let sinc = if a.abs() < 1e-4 { 1.0 - a * a / 6.0 } else { s / a };
            // e^{−2ia} = (co² − s²) − i 2 s co; φ = Ts sinc(a) (co − i s).
            let (er, ei) = (co * co - s * s, -2.0 * s * co);
            let (pr, pi) = (ts * sinc * co, -ts * sinc * s);
            let (br, bi) = (v + c[0], c[1]);
            let (zr, zi) = (w[0], w[1]);
            let out = &mut self.w_next[3 * j..3 * j + 3];
            out[0] = er * zr - ei * zi + pr * br - pi * bi;
            out[1] = er * zi + ei * zr + pr * bi + pi * br;
            out[2] = w[2] + (om + c[2]) * ts;
            r = Some([w[0], w[1], w[2]]);
        }
        std::mem::swap(&mut self.w, &mut self.w_next);
    }
}

/// [`for_truncation`] kept within `limit`: where the grid value nearest `x`
/// lies past the law's limit, the one next to it toward zero.
fn on_grid(x: f64, q: f64, limit: f64) -> (f64, f64) {
    let (sent, read) = for_truncation(x, q);
    if read.abs() <= limit {
        (sent, read)
    } else {
        for_truncation(((limit / q).floor() * q).copysign(x), q)
    }
}

/// The world pose of a body-frame state (re-exported for callers of
/// [`Tracker::prediction`]).
pub fn prediction_world(body: &Pose) -> Pose {
    body_to_world(body)
}

fn fit_error(key: &str, what: &str, total: f64, ts: f64) -> ConfigError {
    let q = total / ts;
    let mut fits: Vec<String> = Vec::new();
    for k in [q.floor(), q.ceil()] {
        if k >= 1.0 {
            let p = total / k;
            let s = format!("{p:.6}").trim_end_matches('0').trim_end_matches('.').to_string();
            if !fits.contains(&s) {
                fits.push(s);
            }
        }
    }
    ConfigError::new(
        key,
        format!(
            "{what} = {total} s is not a whole number of control periods of {ts} s; periods that fit are {total}/k s for whole k, e.g. {} s",
            fits.join(" or ")
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_commands_stay_within_the_laws_limit() {
        // 0.2549 rounds to 0.25; 0.2551 would round to 0.26, past a limit of
        // 0.255, so it goes to 0.25; a limit on the grid is reached exactly.
        assert_eq!(on_grid(0.2549, 0.01, 0.255).1, 0.25);
        assert_eq!(on_grid(0.2551, 0.01, 0.255).1, 0.25);
        assert_eq!(on_grid(-0.2551, 0.01, 0.255).1, -0.25);
        assert_eq!(on_grid(0.26, 0.01, 0.26).1, 0.26);
        assert_eq!(on_grid(1.82, 0.01, 1.82).1, 1.82);
        assert_eq!(on_grid(0.3, 0.01, f64::INFINITY).1, 0.3);
    }

    /// The paper's case (§V) as plain values: h = 0.12 s, n = 3,
    /// λ = (4, 4, 4), k = (1, 5, 2), the lemniscate, no limits.
    fn paper_config(ts: f64, initial: InitialPrediction) -> TrackerConfig {
        TrackerConfig {
            period: ts,
            delay: 0.12,
            pose_age: None,
            gains: vec![[4.0; 3]; 3],
            initial,
            law: TrackingLaw::new([1.0, 5.0, 2.0], crate::control::ErrorDefinition::Paper, CommandLimits::NONE).unwrap(),
            reference: ReferenceSpec::Lemniscate(crate::reference::Lemniscate::PAPER),
            timeout: 0.5,
            command_resolution: None,
            robot_limits: CommandLimits::NONE,
            accel_limits: CommandLimits::NONE,
        }
    }

    fn paper_tracker(ts: f64) -> Tracker {
        Tracker::new(paper_config(ts, InitialPrediction::Zero)).unwrap()
    }

    #[test]
    fn period_that_does_not_divide_hbar_names_periods_that_do() {
        let err = Tracker::new(paper_config(0.015, InitialPrediction::Zero)).unwrap_err();
        assert_eq!(err.key, "simulation.control_period");
        assert!(err.problem.contains("0.013333") && err.problem.contains("0.02"), "{}", err.problem);
    }

    /// Runs `cfg` (Ts = 10 ms, h = 0.12 s: 12 ticks) against the exact
    /// discrete unicycle for `ticks` ticks, the wheels getting `wheels(sent)`
    /// 12 ticks after it was sent. Returns the worst prediction error (the
    /// prediction made 12 ticks earlier against the body state now) and
    /// the commands sent.
    fn against_exact_unicycle(cfg: TrackerConfig, wheels: impl Fn(Command) -> Command, ticks: usize) -> (f64, Vec<Command>) {
        let mut tr = Tracker::new(cfg).unwrap();
        let mut body = world_to_body(&[0.7, -0.5, std::f64::consts::FRAC_PI_2]);
        let mut past = vec![[0.0; 2]; 12];
        let mut worst: f64 = 0.0;
        let mut preds = Vec::new();
        let mut sent = Vec::new();
        for k in 0..ticks {
            let t = k as f64 * 0.01;
            let u = tr.update(t, Some(PoseSample { stamp: t, pose: body_to_world(&body) }));
            sent.push(u);
            preds.push(tr.prediction());
            if k >= 12 {
                let p = preds[k - 12];
                worst = worst.max((0..3).map(|i| (p[i] - body[i]).abs()).fold(0.0, f64::max));
            }
            past.push(wheels(u));
            let ud = past[past.len() - 13];
            // Exact unicycle over one period with held ud.
            let a = 0.5 * ud[1] * 0.01;
            let sinc = if a.abs() < 1e-8 { 1.0 } else { a.sin() / a };
            let (zr, zi) = (body[0], body[1]);
            let (er, ei) = ((2.0 * a).cos(), -(2.0 * a).sin());
            let (pr, pi) = (0.01 * sinc * a.cos(), -0.01 * sinc * a.sin());
            body = [er * zr - ei * zi + pr * ud[0], er * zi + ei * zr + pi * ud[0], body[2] + ud[1] * 0.01];
        }
        (worst, sent)
    }

    #[test]
    fn exact_prediction_is_a_fixed_point() {
        // Stage j started at ξr(j h̄) of the robot at rest, u = 0: with the
        // measured initial state the prediction stays exact (all zero
        // injection) while the robot, driven by the same delayed commands,
        // moves. Checked by running the tracker against the exact unicycle.
        let (worst, _) = against_exact_unicycle(paper_config(0.01, InitialPrediction::Measured), |u| u, 2000);
        assert!(worst < 1e-12, "{worst}");
    }

    /// The ticks on which the limiter held the change of axis `i` to `a·Ts`
    /// (the limit was active), and the largest change of that axis, the
    /// first command's from rest included.
    fn limited_ticks(sent: &[Command], i: usize, a_ts: f64) -> (usize, f64) {
        let from_rest: Vec<Command> = std::iter::once([0.0; 2]).chain(sent.iter().copied()).collect();
        let deltas: Vec<f64> = from_rest.windows(2).map(|w| (w[1][i] - w[0][i]).abs()).collect();
        (deltas.iter().filter(|d| (**d - a_ts).abs() < 1e-12).count(), deltas.iter().copied().fold(0.0, f64::max))
    }

    #[test]
    fn acceleration_limits_keep_the_prediction_exact() {
        // 0.5 m/s² and 1 rad/s² at Ts = 10 ms: 5 mm/s and 10 mrad/s a tick,
        // which the law's first commands exceed (the robot starts 0.5 m off
        // the path), so the limiter is active for many ticks. The chain is
        // fed the limited command, so an exact model still predicts exactly.
        let cfg =
            TrackerConfig { accel_limits: CommandLimits { linear: 0.5, angular: 1.0 }, ..paper_config(0.01, InitialPrediction::Measured) };
        let (worst, sent) = against_exact_unicycle(cfg, |u| u, 2000);
        assert!(worst < 1e-12, "{worst}");
        let (active_v, max_dv) = limited_ticks(&sent, 0, 0.005);
        let (active_w, max_dw) = limited_ticks(&sent, 1, 0.01);
        assert!(active_v > 50 && active_w > 10, "limit active on {active_v}, {active_w} ticks");
        assert!(max_dv <= 0.005 + 1e-15 && max_dw <= 0.01 + 1e-15, "{max_dv} {max_dw}");
        // Without the limits the first command jumps from rest by more.
        let (_, free) = against_exact_unicycle(paper_config(0.01, InitialPrediction::Measured), |u| u, 2000);
        let (free_dv, free_dw) = (limited_ticks(&free, 0, 0.005).1, limited_ticks(&free, 1, 0.01).1);
        assert!(free_dv > 0.01 && free_dw > 0.02, "{free_dv} {free_dw}");
    }

    #[test]
    fn acceleration_limits_with_the_grid_and_the_robots_clamp_keep_the_prediction_exact() {
        // The Turtlebot3 case: the wheels get the sent command truncated to
        // 0.01 and clamped to 0.26 m/s, 1.82 rad/s; the smoother's 2.5 m/s²
        // and 3.2 rad/s² (25 mm/s and 32 mrad/s a tick here).
        let robot = CommandLimits { linear: 0.26, angular: 1.82 };
        let cfg = TrackerConfig {
            command_resolution: Some(0.01),
            robot_limits: robot,
            accel_limits: CommandLimits { linear: 2.5, angular: 3.2 },
            ..paper_config(0.01, InitialPrediction::Measured)
        };
        let wheels = |u: Command| robot.apply([crate::plant::truncated(u[0], 0.01), crate::plant::truncated(u[1], 0.01)]);
        let (worst, sent) = against_exact_unicycle(cfg, wheels, 2000);
        assert!(worst < 1e-12, "{worst}");
        // On the grid, a change is at most a·Ts plus one grid step.
        let read: Vec<Command> = sent.iter().map(|u| wheels(*u)).collect();
        let (_, max_dv) = limited_ticks(&read, 0, 0.025);
        let (_, max_dw) = limited_ticks(&read, 1, 0.032);
        assert!(max_dv <= 0.035 + 1e-12 && max_dw <= 0.042 + 1e-12, "{max_dv} {max_dw}");
        assert!(read.iter().all(|u| u[0].abs() <= 0.26 && u[1].abs() <= 1.82));
    }

    #[test]
    fn bad_input_never_gives_a_nan_command() {
        let mut tr = paper_tracker(0.01);
        let p = [0.7, -0.5, 1.5];
        assert_eq!(tr.update(0.0, None), [0.0, 0.0]);
        let u0 = tr.update(0.01, Some(PoseSample { stamp: 0.01, pose: p }));
        assert!(u0[0].is_finite());
        let u = tr.update(0.02, Some(PoseSample { stamp: 0.02, pose: [f64::NAN, 0.0, 0.0] }));
        assert!(u.iter().all(|x| x.is_finite()));
        tr.update(0.03, Some(PoseSample { stamp: 0.005, pose: p }));
        tr.update(0.04, Some(PoseSample { stamp: -5.0, pose: p }));
        let held = tr.last_command();
        assert_eq!(tr.update(0.035, Some(PoseSample { stamp: 0.035, pose: p })), held);
        assert_eq!(tr.update(f64::NAN, None), held);
        tr.update(0.05, Some(PoseSample { stamp: 0.06, pose: p }));
        let st = tr.stats();
        assert_eq!((st.nonfinite, st.out_of_order, st.refused_ticks, st.future, st.waiting_ticks), (1, 2, 2, 1, 1));
        // No pose for longer than the timeout: stop.
        let mut t = 0.05;
        for _ in 0..60 {
            t += 0.01;
            tr.update(t, None);
        }
        assert_eq!(tr.last_command(), [0.0, 0.0]);
        assert!(tr.stats().stopped_ticks > 0);
        // An old pose: ignored.
        tr.update(t + 0.01, Some(PoseSample { stamp: t - 0.3, pose: p }));
        assert_eq!(tr.stats().too_old, 1);
    }
}
