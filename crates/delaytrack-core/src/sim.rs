//! The closed loop as a delay-differential system, integrated by fixed-step
//! RK4 (docs/numerics.md, "Integrating the delay system").
//!
//! State `y = [plant | predictor]`. All delays are whole multiples of the
//! step `Δ` (h̄ = m Δ, h = n m Δ), so delayed values are needed only at grid
//! points (stored exactly) and at step midpoints (cubic Hermite from the
//! stored values and derivatives: O(Δ⁴), so the method stays fourth order).
//!
//! The command at a step's midpoint is the cubic through the four grid
//! commands about it (`mid_command`, also O(Δ⁴)), except where those are
//! not smooth (the first two steps, noise held over each step, the steps
//! about a kink of the command's first or second derivative: `CubicSteps`):
//! there the law is evaluated at the Hermite midpoint of the state.
//!
//! Jumps. Before t = 0 the command is zero; at t = 0 it jumps to the law's
//! value, so every delayed copy `u(t − k h̄)` jumps at `t = k h̄`, a grid
//! point. Delayed values are looked up *per step*: on the step `[t_i,
//! t_i+Δ]` a delay of `L` steps reads the piece `[t_{i−L}, t_{i−L+1}]` of the
//! past, its end value included; so the last RK stage of a step that ends on
//! a jump takes the value from before the jump. Where a state's derivative
//! jumps, the left derivative is evaluated separately for the interpolant.

use std::ops::ControlFlow;

#[cfg(target_arch = "x86_64")]
mod lanes;
pub(crate) mod packed;

use crate::control::TrackingLaw;
use crate::error::{ConfigError, SimError};
use crate::history::hermite_mid;
use crate::measurement::{Exact, Measurement};
use crate::model::{Command, Pose};
use crate::plant::Plant;
use crate::predictor::{Past, Predictor};
use crate::reference::{RefPoint, Reference};

/// The numbers that fix a closed-loop run's time grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Integration step Δ, s.
    pub step: f64,
    /// Number of steps; the run covers `[0, steps·Δ]`.
    pub steps: usize,
    /// The delay the plant applies, in steps (0: the delay-free plant).
    pub delay_steps: usize,
    /// The delay the controller is designed for, in steps: the law aims at
    /// the reference this far ahead. Equal to `delay_steps` unless the run
    /// studies a delay mismatch.
    pub horizon_steps: usize,
}

impl Grid {
    /// Whether the grid can drive `predictor`: a finite step > 0, and for
    /// the chain, `n` stages of its `h̄` spanning the horizon (`n·m =
    /// horizon_steps`: the law aims where the chain predicts).
    fn check<P: Predictor>(&self, predictor: &P) -> Result<(), ConfigError> {
        crate::rules::positive("grid.step", self.step)?;
        if let Some(chain) = predictor.as_chain() {
            let span = chain.len() * chain.steps_per_stage();
            if span != self.horizon_steps {
                return Err(ConfigError::new(
                    "grid.horizon_steps",
                    format!(
                        "{} steps, but the chain's {} stages of {} steps span {span}",
                        self.horizon_steps,
                        chain.len(),
                        chain.steps_per_stage()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// One row of a run, at grid time `t = index·Δ`, handed to an [`Observer`].
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    pub index: usize,
    /// Time, s.
    pub t: f64,
    /// The plant's state.
    pub plant_state: &'a [f64],
    /// The true body-frame state ξr(t).
    pub body: Pose,
    /// What the controller measured of it during this step.
    pub measured: Pose,
    /// The predictor's state (ŵ1..ŵn for the chain).
    pub predictor_state: &'a [f64],
    /// The prediction the law acted on, ξ̂r(t + h).
    pub prediction: Pose,
    /// The command computed at t, `u(t)` (acts at t + h).
    pub command: Command,
    /// The loop's reference at t, ξd(t), where the loop has it at hand: it
    /// evaluated it `h` earlier as the law's target. `None` for t < h.
    pub reference: Option<&'a RefPoint>,
}

/// Receives every grid row of a run, in order.
pub trait Observer {
    /// Takes one row; `ControlFlow::Break(())` ends the run after it (the
    /// run then returns `Ok`, as if it had reached its last step).
    fn observe(&mut self, sample: &Sample<'_>) -> ControlFlow<()>;

    /// Whether the observer takes every step's midpoint
    /// ([`Observer::observe_step`]).
    const STEPS: bool = false;

    /// Takes step `index`'s midpoint, after the row of its start: the
    /// body-frame pose there (the Hermite midpoint of the plant's state,
    /// O(Δ⁴)), the step's commands `[u(t_k), u(t_k + Δ/2), u(t_{k+1}⁻)]`,
    /// the last the left limit at its end, and whether the midpoint command
    /// was interpolated (else the law was evaluated there: the command may
    /// kink about the step). What a platoon records of a followed robot
    /// (`reference::Recording`).
    fn observe_step(&mut self, _index: usize, _mid_body: &Pose, _commands: &[Command; 3], _interpolated: bool) {}
}

/// Where in the current step an evaluation sits: the offset, in half
/// steps, from the step's start (the RK stages sit at 0, ½ and 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
enum Sub {
    Start = 0,
    Mid = 1,
    End = 2,
}

/// The stored past of a run, on the half-step grid `t_k`, `t_k + Δ/2`.
///
/// Ring buffers indexed by absolute half-step (the predictor state) or step
/// (the command) numbers; before t = 0 their slots hold the constant
/// history, so a lookup never branches on "is this before the start": the
/// index simply wraps into those pre-filled slots (the rings hold more than
/// the largest lag, so they are still intact when read).
struct Store<T = f64> {
    /// Predictor width q.
    width: usize,
    /// Mask of the half-step ring (its length, a power of two, minus 1).
    half_mask: usize,
    /// Predictor states: row `2k` is ŵ(t_k), row `2k + 1` the Hermite
    /// midpoint of step k. The state is continuous, so the end of step k is
    /// row `2k + 2`. Before t = 0, ŵ(0).
    w: Vec<T>,
    /// Mask of the step ring.
    mask: usize,
    /// Commands per step k: u(t_k), u(t_k + Δ/2), and the left limit
    /// u(t_{k+1}⁻), which differs from u(t_{k+1}) where the measurement
    /// jumps (held noise). Before t = 0, zero (so the left limit at t = 0
    /// is too).
    u: Vec<[[T; 2]; 3]>,
}

/// The numbers are `f64` for one run, or lanes of several (`packed`).
impl<T: Copy + Default> Store<T> {
    fn new(width: usize, lag_capacity: usize, w0: &[T]) -> Self {
        let steps = lag_capacity.max(1).next_power_of_two();
        let halves = 2 * steps;
        let mut w = vec![T::default(); width * halves];
        if width > 0 {
            for row in w.chunks_exact_mut(width) {
                row.copy_from_slice(w0);
            }
        }
        Self { width, half_mask: halves - 1, w, mask: steps - 1, u: vec![[[T::default(); 2]; 3]; steps] }
    }

    /// Half-step row `h` (absolute; wraps).
    #[inline(always)]
    fn w_row(&self, h: usize) -> &[T] {
        let i = (h & self.half_mask) * self.width;
        &self.w[i..i + self.width]
    }

    #[inline(always)]
    fn w_row_mut(&mut self, h: usize) -> &mut [T] {
        let i = (h & self.half_mask) * self.width;
        &mut self.w[i..i + self.width]
    }

    #[inline(always)]
    fn u_slots(&mut self, k: usize) -> &mut [[T; 2]; 3] {
        &mut self.u[k & self.mask]
    }
}

/// The past as seen from one RK stage of step `piece`: a delay of `L`
/// steps reads step `piece − L` at the same offset `sub`, its end value
/// being the left limit (so the last RK stage of a step that ends on the
/// command's jump takes the value from before the jump).
struct View<'a> {
    store: &'a Store,
    piece: usize,
    sub: Sub,
    u_now: Command,
}

impl Past for View<'_> {
    #[inline(always)]
    fn input(&self, lag: usize) -> Command {
        if lag == 0 {
            return self.u_now;
        }
        // Wrapping: a step before t = 0 lands in the zero-filled slots.
        self.store.u[self.piece.wrapping_sub(lag) & self.store.mask][self.sub as usize]
    }

    #[inline(always)]
    fn state(&self, lag: usize) -> &[f64] {
        // Wrapping (2k + sub modulo 2⁶⁴, then masked): before t = 0 this
        // lands in the slots that hold ŵ(0).
        self.store.w_row(self.piece.wrapping_sub(lag).wrapping_mul(2).wrapping_add(self.sub as usize))
    }
}

/// A closed loop: plant, predictor, reference and law, wired as in Fig. 2
/// with the command delayed by `h` on its way to the plant.
pub struct ClosedLoop<'a, Pl, Pr, R> {
    pub plant: &'a Pl,
    pub predictor: &'a Pr,
    pub reference: &'a R,
    pub law: &'a TrackingLaw,
}

impl<Pl: Plant, Pr: Predictor, R: Reference> ClosedLoop<'_, Pl, Pr, R> {
    /// Right-hand side of the closed loop at one RK stage of step `piece`;
    /// returns the command computed from the stage's state.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn rates<M: Measurement>(
        &self,
        meas: &M,
        store: &Store,
        delay: usize,
        piece: usize,
        sub: Sub,
        y: &[f64],
        r_ahead: &RefPoint,
        out: &mut [f64],
    ) -> Command {
        let p = self.plant.dim();
        let (x, w) = y.split_at(p);
        let body = meas.measure(piece, &self.plant.body_pose(x));
        let u_now = self.law.command(&self.predictor.prediction(&body, w), r_ahead);
        let view = View { store, piece, sub, u_now };
        let (out_plant, out_pred) = out.split_at_mut(p);
        self.plant.rates(x, view.input(delay), out_plant);
        self.predictor.rates(&body, w, &view, out_pred);
        u_now
    }

    /// Runs the loop from rest at `initial_pose` over `grid`, handing every
    /// grid row (t = 0, Δ, …, steps·Δ) to `observer`, until it asks to stop.
    ///
    /// The controller uses the reference `h` ahead: the command computed at
    /// t acts at t + h, so it is aimed at ξd(t + h).
    pub fn run<O: Observer>(&self, initial_pose: &Pose, grid: Grid, observer: &mut O) -> Result<(), SimError> {
        self.run_measured(&Exact, initial_pose, grid, observer)
    }

    /// [`ClosedLoop::run`] with the controller seeing the robot through
    /// `measurement` (noise drawn per step, held over the step).
    pub fn run_measured<M: Measurement, O: Observer>(
        &self,
        measurement: &M,
        initial_pose: &Pose,
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        grid.check(self.predictor)?;
        // The paper's loop (the unicycle, measured exactly, and a chain)
        // runs in SIMD lanes where the CPU has them.
        #[cfg(target_arch = "x86_64")]
        if Pl::KINEMATIC_UNICYCLE && M::EXACT && grid.delay_steps > 0 {
            if let Some(chain) = self.predictor.as_chain().filter(|c| c.len() <= lanes::MAX_STAGES) {
                if let Some(result) = lanes::run(self.law, self.reference, chain, initial_pose, grid, observer) {
                    return result;
                }
            }
        }
        self.portable(measurement, initial_pose, grid, observer)
    }

    /// [`ClosedLoop::run_measured`] through the portable integrator alone,
    /// whatever the CPU and the loop: what the SIMD lanes are tested and
    /// timed against.
    pub fn run_portable<M: Measurement, O: Observer>(
        &self,
        measurement: &M,
        initial_pose: &Pose,
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        grid.check(self.predictor)?;
        self.portable(measurement, initial_pose, grid, observer)
    }

    /// [`ClosedLoop::run_portable`] on a checked grid.
    fn portable<M: Measurement, O: Observer>(
        &self,
        measurement: &M,
        initial_pose: &Pose,
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        // Small states live in stack arrays: with a plant and predictor of
        // fixed dimension the compiler then knows every vector's length.
        if self.plant.dim() + self.predictor.dim() <= STACK_DIM {
            self.run_in::<[f64; STACK_DIM], M, O>(measurement, initial_pose, grid, observer)
        } else {
            self.run_in::<Vec<f64>, M, O>(measurement, initial_pose, grid, observer)
        }
    }

    fn run_in<B: StateBuf, M: Measurement, O: Observer>(
        &self,
        meas: &M,
        initial_pose: &Pose,
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        let (p, q) = (self.plant.dim(), self.predictor.dim());
        let d = p + q;
        let dt = grid.step;
        let (half_dt, sixth_dt) = (0.5 * dt, dt / 6.0);
        let delay = grid.delay_steps;
        let ahead = grid.horizon_steps;
        let horizon = dt * ahead as f64;

        // Step i takes (y, k1) at t_i, with k1 = y'(t_i), to (y_next,
        // k1_next) at t_{i+1}; the pairs then trade places, so neither is
        // ever copied. k2..k4 are the other RK slopes, d1 the end slope at a
        // jump, tmp a scratch state.
        let [mut y_a, mut y_b, mut k1_a, mut k1_b, mut k2, mut k3, mut k4, mut d1, mut tmp] =
            std::array::from_fn::<B, 9, _>(|_| B::zeroed(d));
        let (mut y, mut y_next, mut k1, mut k1_next) = (&mut y_a, &mut y_b, &mut k1_a, &mut k1_b);
        // `v!(x)`, `r!(x)`: the first d numbers of buffer x.
        macro_rules! v {
            ($b:ident) => {
                &mut $b.as_mut_slice()[..d]
            };
        }
        macro_rules! r {
            ($b:ident) => {
                &$b.as_slice()[..d]
            };
        }
        self.plant.initial_state(initial_pose, &mut v!(y)[..p]);
        let body0 = meas.measure(0, &self.plant.body_pose(&r!(y)[..p]));
        self.predictor.initial_state(&body0, &mut v!(y)[p..]);

        let mut store = Store::new(q, delay.max(self.predictor.max_lag()) + 2, &r!(y)[p..]);
        // The steps at which the law's target ξd(t + h) jumps (a followed
        // robot's recorded inputs), where the command itself jumps.
        let Schedule { target_jumps, jumps, mut cubic } = Schedule::new(
            self.predictor.derivative_jumps(),
            delay,
            self.predictor.max_lag(),
            M::STEPWISE,
            self.reference,
            (horizon, dt, grid.steps),
        );
        let mut next_jump = 0;
        let mut next_target_jump = 0;

        // The law's targets ξd(t + h) on the half-step grid, sampled a block
        // of `REF_BLOCK` steps at a time: `refs[2s]` for step `i0 + s`,
        // `refs[2s + 1]` for its midpoint, `refs[2s + 2]` for its end.
        let mut refs = [RefPoint::default(); 2 * REF_BLOCK + 1];
        self.reference.sample(horizon, half_dt, &mut refs);
        let mut targets = PastTargets::new(refs[0], ahead);

        let mut u_i = self.rates(meas, &store, delay, 0, Sub::Start, r!(y), &refs[0], v!(k1));
        store.u_slots(0)[0] = u_i;
        for i in 0..=grid.steps {
            let t = i as f64 * dt;
            {
                let y = r!(y);
                let body = self.plant.body_pose(&y[..p]);
                let measured = meas.measure(i, &body);
                let flow = observer.observe(&Sample {
                    index: i,
                    t,
                    plant_state: &y[..p],
                    body,
                    measured,
                    predictor_state: &y[p..],
                    prediction: self.predictor.prediction(&measured, &y[p..]),
                    command: u_i,
                    reference: targets.reference_at(i),
                });
                if flow.is_break() {
                    return Ok(());
                }
            }
            if i == grid.steps {
                break;
            }

            let s = i % REF_BLOCK;
            if s == 0 && i > 0 {
                self.reference.sample(t + horizon, half_dt, &mut refs);
            }
            let (r_mid, r_end) = (refs[2 * s + 1], refs[2 * s + 2]);
            // Where the target jumps at the step's end, the step's own end
            // stages take its left limit (the next step starts from r_end).
            let target_jump = target_jumps[next_target_jump] == i + 1;
            next_target_jump += target_jump as usize;
            let r_end_left = if target_jump { self.reference.before(t + dt + horizon) } else { r_end };
            axpy(v!(tmp), r!(y), half_dt, r!(k1));
            self.rates(meas, &store, delay, i, Sub::Mid, r!(tmp), &r_mid, v!(k2));
            axpy(v!(tmp), r!(y), half_dt, r!(k2));
            self.rates(meas, &store, delay, i, Sub::Mid, r!(tmp), &r_mid, v!(k3));
            axpy(v!(tmp), r!(y), dt, r!(k3));
            self.rates(meas, &store, delay, i, Sub::End, r!(tmp), &r_end_left, v!(k4));
            // The new state, its predictor part also written as the next
            // grid row of the past (written where it is kept: a copy would
            // read back, as vectors, numbers just stored one by one, and
            // stall on store forwarding).
            let mut finite = true;
            let row = store.w_row_mut(2 * i + 2);
            let (now, s1, s2, s3, s4) = (r!(y), r!(k1), r!(k2), r!(k3), r!(k4));
            for (k, next) in v!(y_next).iter_mut().enumerate() {
                *next = now[k] + sixth_dt * (s1[k] + 2.0 * (s2[k] + s3[k]) + s4[k]);
                finite &= next.is_finite();
                if k >= p {
                    row[k - p] = *next;
                }
            }
            if !finite {
                return Err(SimError::Diverged { time: t + dt });
            }

            // The next step's first slope and the command u(t_{i+1}).
            let u_next = self.rates(meas, &store, delay, i + 1, Sub::Start, r!(y_next), &r_end, v!(k1_next));
            store.u_slots(i + 1)[0] = u_next;
            // Close [t_i, t_{i+1}]: the end slope and the command's left
            // limit, which are the next step's first ones except where a
            // delayed input jumps or the measurement does (held noise: every
            // step); there they are evaluated one-sided. Then the Hermite
            // midpoint of y and the command there.
            let jump = jumps[next_jump] == i + 1;
            next_jump += jump as usize;
            let (end_slope, u_end): (&[f64], Command) = if jump || M::STEPWISE {
                let u_end = self.rates(meas, &store, delay, i, Sub::End, r!(y_next), &r_end_left, v!(d1));
                (r!(d1), u_end)
            } else {
                (r!(k1_next), u_next)
            };
            store.u_slots(i)[2] = u_end;
            let (next, s1) = (r!(y_next), r!(k1));
            for (k, m) in store.w_row_mut(2 * i + 1).iter_mut().enumerate() {
                *m = hermite_mid(now[p + k], s1[p + k], next[p + k], end_slope[p + k], dt);
            }
            let interpolated = cubic.interpolates(i);
            let u_mid = if interpolated {
                let u = |k: usize| store.u[k & store.mask][0];
                mid_command(u(i - 2), u(i - 1), u(i), u_next)
            } else {
                for (k, m) in v!(tmp)[..p].iter_mut().enumerate() {
                    *m = hermite_mid(now[k], s1[k], next[k], end_slope[k], dt);
                }
                let body = meas.measure(i, &self.plant.body_pose(&r!(tmp)[..p]));
                self.law.command(&self.predictor.prediction(&body, store.w_row(2 * i + 1)), &r_mid)
            };
            store.u_slots(i)[1] = u_mid;
            if O::STEPS {
                for (k, m) in v!(tmp)[..p].iter_mut().enumerate() {
                    *m = hermite_mid(now[k], s1[k], next[k], end_slope[k], dt);
                }
                let mid_body = self.plant.body_pose(&r!(tmp)[..p]);
                observer.observe_step(i, &mid_body, &[u_i, u_mid, u_end], interpolated);
            }

            std::mem::swap(&mut y, &mut y_next);
            std::mem::swap(&mut k1, &mut k1_next);
            targets.record(i + 1, &r_end);
            u_i = u_next;
        }
        Ok(())
    }
}

/// The steps at which a delayed input reaches the command's jump at t = 0:
/// the predictor's `derivative_jumps` and the plant's delay (none for a
/// delay of 0), ascending, then a sentinel so that a per-step check needs
/// no length test.
fn jump_schedule(mut jumps: Vec<usize>, delay: usize) -> Vec<usize> {
    if delay > 0 {
        jumps.push(delay);
    }
    jumps.sort_unstable();
    jumps.dedup();
    jumps.push(usize::MAX);
    jumps
}

/// The `schedule` of [`jump_schedule`] with the command's jumps at the
/// steps `target_jumps` too (where the law's target jumps): each reaches the
/// delayed inputs at the same lags as the jump at t = 0, and the command
/// itself at once.
fn jump_schedule_with(schedule: &[usize], target_jumps: &[usize]) -> Vec<usize> {
    let mut jumps = schedule.to_vec();
    if target_jumps.len() > 1 {
        let reach: Vec<usize> = std::iter::once(0).chain(jumps.iter().copied().filter(|&k| k != usize::MAX)).collect();
        jumps.pop();
        for &c in target_jumps.iter().filter(|&&c| c != usize::MAX) {
            jumps.extend(reach.iter().map(|&l| c + l));
        }
        jumps.sort_unstable();
        jumps.dedup();
        jumps.push(usize::MAX);
    }
    jumps
}

/// The steps (ascending, then a sentinel) at which a reference whose inputs
/// jump at `times` (s) makes the law's target ξd(t + horizon) jump: `t_c =
/// time − horizon`, on the step grid `dt`; jumps at or before t = 0, or
/// past the run's `steps`, are none of the run's.
fn target_jump_steps(times: &[f64], horizon: f64, dt: f64, steps: usize) -> Vec<usize> {
    let mut out: Vec<usize> =
        times.iter().map(|&t| ((t - horizon) / dt).round()).filter(|&c| c >= 1.0 && c <= steps as f64).map(|c| c as usize).collect();
    out.dedup();
    out.push(usize::MAX);
    out
}

/// What a loop on `reference` (sampled `horizon` s ahead, on the grid
/// `(dt, steps)`) schedules once before its first step, each part
/// computed once for both integrators.
struct Schedule {
    /// Where the law's target jumps ([`target_jump_steps`]).
    target_jumps: Vec<usize>,
    /// Where a delayed input jumps ([`jump_schedule_with`]).
    jumps: Vec<usize>,
    /// Which midpoints interpolate the command.
    cubic: CubicSteps,
}

impl Schedule {
    /// For the predictor's `derivative_jumps` and largest lag `max_lag`,
    /// the plant's `delay` (steps); `stepwise`: a measurement held over
    /// each step ([`Measurement::STEPWISE`]).
    fn new<R: Reference + ?Sized>(
        derivative_jumps: Vec<usize>,
        delay: usize,
        max_lag: usize,
        stepwise: bool,
        reference: &R,
        (horizon, dt, steps): (f64, f64, usize),
    ) -> Self {
        let target_jumps = target_jump_steps(reference.input_jumps(), horizon, dt, steps);
        let lags = jump_schedule(derivative_jumps, delay);
        let jumps = jump_schedule_with(&lags, &target_jumps);
        let target_kinks = reference.input_kinks().map(|times| target_jump_steps(times, horizon, dt, steps));
        let cubic = CubicSteps::new(&jumps, max_lag, stepwise, &lags, &target_jumps, target_kinks.as_deref());
        Self { target_jumps, jumps, cubic }
    }
}

/// The law's targets ξd(t_k + h) of the last `ahead` steps: the observer's
/// reference at t_i is step `i − ahead`'s target, so it need not be
/// evaluated again.
pub(crate) struct PastTargets {
    /// Step k's target in slot `k & mask` (a power of two above `ahead`).
    ring: Vec<RefPoint>,
    mask: usize,
    ahead: usize,
}

impl PastTargets {
    /// With step 0's target `first`, for a horizon of `ahead` steps.
    pub(crate) fn new(first: RefPoint, ahead: usize) -> Self {
        let ring = vec![first; (ahead + 1).next_power_of_two()];
        Self { mask: ring.len() - 1, ring, ahead }
    }

    /// Step `k`'s target, recorded as the step before it ends (after its
    /// row's [`PastTargets::reference_at`]).
    #[inline(always)]
    pub(crate) fn record(&mut self, k: usize, r: &RefPoint) {
        self.ring[k & self.mask] = *r;
    }

    /// The reference at t_i, where the loop has it (t_i ≥ h).
    #[inline(always)]
    pub(crate) fn reference_at(&self, i: usize) -> Option<&RefPoint> {
        i.checked_sub(self.ahead).map(|k| &self.ring[k & self.mask])
    }
}

/// Which steps take their midpoint command from [`mid_command`]: those
/// whose four grid commands lie on one smooth piece of `u`. The cubic is
/// O(Δ⁴) only there; across a jump in `u`'s first or second derivative at an
/// inner node of its stencil `t_{i−2} … t_{i+1}` it is off by O(Δ²), which
/// enters two RK stages of a step for a few steps and makes the method
/// third order (measured: 7.7× per halving for n = 1). So the law is
/// evaluated at the Hermite midpoint of the state instead:
///
/// - in the first two steps (the stencil would reach before t = 0, past
///   the command's jump there);
/// - with noise held over each step ([`Measurement::STEPWISE`]: the command
///   jumps at every step);
/// - in the two steps about each `L` and `2L`, for `L` a point of the jump
///   schedule (where a delayed input reaches t = 0 and so a first
///   derivative jumps) or the predictor's largest lag (where a delayed state
///   does, its derivative jumping at t = 0 from the constant history). Fed
///   through a loop that reads it without a lag, such a kink reaches the
///   command's second derivative one lag later, hence `2L`. For the chain
///   the command's second derivative jumps at h̄ (its last stage reads its
///   own state h̄ ago and the stage before, whose input u(t − h̄) jumps at
///   h̄), and for n = 1 also at h (the stage reads ξr); without a predictor
///   its first derivative jumps at h and its second at 2h;
/// - about the law's target's own jumps and kinks (a followed robot's
///   recorded run, [`Reference::input_kinks`]), shifted to the steps where
///   the target ξd(t + h) has them: at a jump c the command jumps, so the
///   steps c − 1, c and c + 1 (whose stencils hold c and a node on its
///   other side); at a kink c, c and c + 1; and from either, the two steps
///   about c + L and c + 2L for each lag L of the loop (the jump schedule's
///   and the predictor's largest), as from t = 0 above;
/// - everywhere when the target may kink anywhere (`input_kinks` None).
///
/// A step too many costs one evaluation of the law.
struct CubicSteps {
    /// The steps refused (0 and 1 among them), ascending, then a sentinel.
    refused: Vec<usize>,
    /// The index in `refused` of the next refused step, and that step.
    next: usize,
    next_at: usize,
    stepwise: bool,
}

impl CubicSteps {
    /// For `jumps` from [`jump_schedule`] and the predictor's largest lag
    /// `max_lag` (steps), on a smooth reference; `stepwise`: the law at
    /// every midpoint (a measurement held over each step,
    /// [`Measurement::STEPWISE`]).
    fn with_stepwise(jumps: &[usize], max_lag: usize, stepwise: bool) -> Self {
        Self::refusing(Self::own(jumps, max_lag), stepwise)
    }

    /// The steps refused for the loop's own jumps and lags (0 and 1 too).
    fn own(jumps: &[usize], max_lag: usize) -> Vec<usize> {
        let kinks = jumps.iter().copied().filter(|&k| k != usize::MAX).chain(std::iter::once(max_lag)).filter(|&k| k > 0);
        kinks.flat_map(|k| [k, k.saturating_add(1), k.saturating_mul(2), k.saturating_mul(2).saturating_add(1)]).chain([0, 1]).collect()
    }

    fn refusing(refused: Vec<usize>, stepwise: bool) -> Self {
        let mut refused = ascending(refused);
        refused.push(usize::MAX);
        Self { next_at: refused[0], refused, next: 0, stepwise }
    }

    /// For `jumps` from [`jump_schedule_with`], the predictor's largest lag
    /// `max_lag` (steps), the loop's own lags `lags` from [`jump_schedule`]
    /// (a sentinel last), and the steps where the law's target jumps and
    /// kinks (each from [`target_jump_steps`]; kinks None: anywhere);
    /// `stepwise`: the law at every midpoint (a measurement held over each
    /// step, [`Measurement::STEPWISE`]).
    fn new(
        jumps: &[usize],
        max_lag: usize,
        stepwise: bool,
        lags: &[usize],
        target_jumps: &[usize],
        target_kinks: Option<&[usize]>,
    ) -> Self {
        let Some(target_kinks) = target_kinks else {
            return Self::refusing(vec![0], true);
        };
        let mut refused = Self::own(jumps, max_lag);
        let reach: Vec<usize> =
            lags.iter().copied().filter(|&l| l != usize::MAX).chain(std::iter::once(max_lag)).filter(|&l| l > 0).collect();
        let spread = |c: usize, refused: &mut Vec<usize>| {
            for &l in &reach {
                refused.extend([c + l, c + l + 1, c + 2 * l, c + 2 * l + 1]);
            }
        };
        for &c in target_jumps.iter().filter(|&&c| c != usize::MAX) {
            refused.extend([c - 1, c, c + 1]);
            spread(c, &mut refused);
        }
        for &c in target_kinks.iter().filter(|&&c| c != usize::MAX) {
            refused.extend([c, c + 1]);
            spread(c, &mut refused);
        }
        Self::refusing(refused, stepwise)
    }

    /// Whether step `i` interpolates its midpoint command; asked once per
    /// step, in order from step 0.
    #[inline(always)]
    fn interpolates(&mut self, i: usize) -> bool {
        if i == self.next_at {
            self.advance();
            return false;
        }
        !self.stepwise
    }

    /// Past the refused step `next_at`. Out of line: a few steps of a run
    /// take it, and inlined it cost the summarised loop 1 % more
    /// instructions a step (callgrind).
    #[cold]
    #[inline(never)]
    fn advance(&mut self) {
        self.next += 1;
        self.next_at = self.refused[self.next];
    }
}

/// `steps` ascending, each once. Through a bitset of the steps where they
/// lie within a few times their count of each other (a follower deep in a
/// column refuses some 20 000 steps, which a sort took 2 % of the
/// column's run to order); sorted otherwise.
fn ascending(mut steps: Vec<usize>) -> Vec<usize> {
    let top = steps.iter().copied().max().unwrap_or(0);
    if top / 64 > 4 * steps.len() + 1024 {
        steps.sort_unstable();
        steps.dedup();
        return steps;
    }
    let mut bits = vec![0u64; top / 64 + 1];
    for &k in &steps {
        bits[k / 64] |= 1 << (k % 64);
    }
    steps.clear();
    for (w, &word) in bits.iter().enumerate() {
        let mut rest = word;
        while rest != 0 {
            steps.push(64 * w + rest.trailing_zeros() as usize);
            rest &= rest - 1;
        }
    }
    steps
}

/// The command at the midpoint of step `i` from the grid commands `u_{i−2}`,
/// `u_{i−1}`, `u_i`, `u_{i+1}`: the cubic through them at `t_i + Δ/2`,
/// `(u_{i−2} − 5 u_{i−1} + 15 u_i + 5 u_{i+1})/16`, accurate to O(Δ⁴), so
/// the method stays fourth order (tested), without evaluating the law there
/// (each evaluation sits on the loop's hot path).
#[inline(always)]
fn mid_command(u_m2: Command, u_m1: Command, u_0: Command, u_p1: Command) -> Command {
    std::array::from_fn(|c| (u_m2[c] - 5.0 * u_m1[c] + 15.0 * u_0[c] + 5.0 * u_p1[c]) * (1.0 / 16.0))
}

/// `out = y + a·k`, elementwise.
#[inline(always)]
fn axpy(out: &mut [f64], y: &[f64], a: f64, k: &[f64]) {
    for ((o, &y), &k) in out.iter_mut().zip(y).zip(k) {
        *o = y + a * k;
    }
}

/// Steps per block of reference samples (a block of 2·64 + 1 points, 9 KB,
/// stays in the L1 cache).
const REF_BLOCK: usize = 64;

/// States up to this length are kept on the stack.
const STACK_DIM: usize = 24;

/// The storage of one state-sized vector.
trait StateBuf {
    /// Room for `d` numbers, zeroed.
    fn zeroed(d: usize) -> Self;
    fn as_slice(&self) -> &[f64];
    fn as_mut_slice(&mut self) -> &mut [f64];
}

impl StateBuf for [f64; STACK_DIM] {
    fn zeroed(_d: usize) -> Self {
        [0.0; STACK_DIM]
    }
    fn as_slice(&self) -> &[f64] {
        self
    }
    fn as_mut_slice(&mut self) -> &mut [f64] {
        self
    }
}

impl StateBuf for Vec<f64> {
    fn zeroed(d: usize) -> Self {
        vec![0.0; d]
    }
    fn as_slice(&self) -> &[f64] {
        self
    }
    fn as_mut_slice(&mut self) -> &mut [f64] {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{CommandLimits, ErrorDefinition};
    use crate::plant::KinematicUnicycle;
    use crate::predictor::{InitialPrediction, SubpredictorChain};
    use crate::reference::Lemniscate;

    proptest::proptest! {
        #[test]
        fn refused_steps_come_out_ascending_and_once_as_a_sort_gives_them(
            steps in proptest::collection::vec(0usize..5000, 0..300),
            far in proptest::option::of(1usize << 40..1usize << 41),
        ) {
            // `far`: one step far past the others, which takes the sort.
            let steps: Vec<usize> = steps.into_iter().chain(far).collect();
            let mut sorted = steps.clone();
            sorted.sort_unstable();
            sorted.dedup();
            proptest::prop_assert_eq!(ascending(steps), sorted);
        }
    }

    struct Count(usize);

    impl Observer for Count {
        fn observe(&mut self, _: &Sample<'_>) -> ControlFlow<()> {
            self.0 += 1;
            ControlFlow::Continue(())
        }
    }

    #[test]
    fn a_grid_that_cannot_drive_the_chain_is_refused() {
        // Three stages of 40 steps span 120: a grid aiming elsewhere, or
        // with no step, would run and return rows that mean nothing.
        let chain = SubpredictorChain::new(vec![[4.0; 3]; 3], InitialPrediction::Zero, 40).unwrap();
        let law = TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).unwrap();
        let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &Lemniscate::PAPER, law: &law };
        let pose = [0.7, -0.5, 1.5];
        let good = Grid { step: 1e-3, steps: 100, delay_steps: 120, horizon_steps: 120 };
        let mut rows = Count(0);
        cl.run(&pose, good, &mut rows).unwrap();
        assert_eq!(rows.0, 101);
        for (bad, key) in [
            (Grid { horizon_steps: 100, ..good }, "grid.horizon_steps"),
            (Grid { step: 0.0, ..good }, "grid.step"),
            (Grid { step: f64::NAN, ..good }, "grid.step"),
        ] {
            for result in [cl.run(&pose, bad, &mut Count(0)), cl.run_portable(&Exact, &pose, bad, &mut Count(0))] {
                match result {
                    Err(SimError::Config(e)) => assert_eq!(e.key, key),
                    other => panic!("{bad:?}: expected a refusal, got {other:?}"),
                }
            }
        }
    }
}
