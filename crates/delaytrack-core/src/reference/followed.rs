//! A follower's reference in a platoon: the path of the robot it follows, a
//! time gap τ later and offset by d to its left (docs/platoon.md, "Exact
//! semantics"; the paper's Remark 6).
//!
//! With f the followed robot, `(v_f, ω_f)(s)` the input f has *applied* at s
//! (its command sent at `s − h_f`; zero before its first arrives):
//!
//! ```text
//! xd(t) = x_f(t − τ) − d sin θ_f(t − τ)     vd(t) = v_f(t − τ) − d ω_f(t − τ)
//! yd(t) = y_f(t − τ) + d cos θ_f(t − τ)     ωd(t) = ω_f(t − τ)
//! θd(t) = θ_f(t − τ)
//! ```
//!
//! and before its t = 0 f stands at rest at its initial pose. The parallel
//! path is exact for the unicycle: `d/dt (x_f − d sin θ_f) = (v_f − d ω_f)
//! cos θ_f`, and likewise for y.
//!
//! The values come from a [`Recording`] of f's run on the continuous loop's
//! half-step grid (its pose at each grid point and step midpoint, its
//! commands per step), so on that grid they are f's own numbers, not an
//! interpolation of them: τ is a whole number of steps.

use std::sync::Arc;

use crate::model::{Command, Pose};
use crate::reference::{RefPoint, Reference};

/// A robot's run on the continuous loop's half-step grid, kept for the
/// robots that follow it.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The step Δ, s.
    step: f64,
    /// The delay the robot's plant applies, in steps: its applied input at
    /// step k is its command of step `k − delay_steps`.
    delay_steps: usize,
    /// The world pose (m, m, rad; θ continuous) at rest before t = 0.
    initial: Pose,
    /// World poses on the half-step grid, with the sine and cosine of
    /// their heading: `poses[2k]` at `t_k`, `poses[2k + 1]` at the midpoint
    /// of step k.
    poses: Vec<Placed>,
    /// Per step k, the commands computed at `t_k`, at its midpoint, and the
    /// left limit at `t_{k+1}` (m/s, rad/s).
    commands: Vec<[Command; 3]>,
    /// The steps (ascending) whose midpoint command the loop evaluated
    /// rather than interpolated: about each of them the robot's command may
    /// kink; elsewhere it is smooth.
    evaluated: Vec<usize>,
}

impl Recording {
    /// An empty recording of a run at step `step` (s) whose plant delays
    /// its commands by `delay_steps` steps, from rest at world pose
    /// `initial`; room for `steps` steps.
    pub fn new(step: f64, delay_steps: usize, initial: Pose, steps: usize) -> Self {
        let (poses, commands) = (Vec::with_capacity(2 * steps + 1), Vec::with_capacity(steps));
        Self { step, delay_steps, initial, poses, commands, evaluated: Vec::new() }
    }

    /// Appends the body-frame pose ξr (4) at grid point `t_k` (every row,
    /// in order).
    pub fn push_grid(&mut self, body: &Pose) {
        self.push_pose(body);
    }

    /// Closes step k: its body-frame pose at the midpoint and its three
    /// commands (after [`Recording::push_grid`] of `t_k`, before that of
    /// `t_{k+1}`); `interpolated`: whether the loop interpolated the
    /// midpoint command (else it evaluated the law there, and the command
    /// may kink about step k).
    pub fn push_step(&mut self, mid_body: &Pose, commands: [Command; 3], interpolated: bool) {
        if !interpolated {
            self.evaluated.push(self.commands.len());
        }
        self.push_pose(mid_body);
        self.commands.push(commands);
    }

    /// Appends a body-frame pose, the sine and cosine of its heading turned
    /// on from the last pose's by the small angle between them
    /// ([`turned`]), computed afresh every [`FRESH_TRIG`] poses and after
    /// any turn of more than [`SMALL_TURN`] (a half step's turn is some
    /// 1e-3 rad at 1 ms): two rounding errors a pose, bounded by the fresh
    /// ones at 2 × 1024 × 1.1e-16 ≈ 2.3e-13.
    fn push_pose(&mut self, body: &Pose) {
        let placed = match self.poses.last() {
            Some(last) if !self.poses.len().is_multiple_of(FRESH_TRIG) && (body[2] - last.theta).abs() < SMALL_TURN => {
                let (sin, cos) = turned(last.sin, last.cos, body[2] - last.theta);
                Placed::rotated(body, sin, cos)
            }
            _ => Placed::of_body(body),
        };
        self.poses.push(placed);
    }

    /// The step Δ, s.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// Number of closed steps.
    pub fn steps(&self) -> usize {
        self.commands.len()
    }

    /// The world pose at half-step `half` (`t = half·Δ/2`): the initial
    /// pose before t = 0, the last recorded one past the end.
    fn pose(&self, half: i64) -> Placed {
        if half < 0 || self.poses.is_empty() {
            return Placed::of_world(&self.initial);
        }
        self.poses[(half as usize).min(self.poses.len() - 1)]
    }

    /// The command of step `k` at slot `sub` (0 start, 1 midpoint, 2 left
    /// limit at its end); zero before t = 0 (and past the end, which no
    /// follower reaches: h ≤ τ).
    fn command(&self, k: i64, sub: usize) -> Command {
        if k < 0 {
            return [0.0; 2];
        }
        self.commands.get(k as usize).map_or([0.0; 2], |c| c[sub])
    }

    /// The input applied at half-step `half`; `left`: its left limit (the
    /// value just before a grid point, where the applied input may jump).
    fn applied(&self, half: i64, left: bool) -> Command {
        let k = half.div_euclid(2) - self.delay_steps as i64;
        match (half.rem_euclid(2), left) {
            (0, false) => self.command(k, 0),
            (0, true) => self.command(k - 1, 2),
            _ => self.command(k, 1),
        }
    }

    /// The grid points (step indices, ascending) about which the robot's
    /// command may kink: the loop evaluates the midpoints of both steps
    /// whose interpolation stencil holds a kink at `t_c` as an inner node,
    /// steps c and c + 1 (docs/numerics.md, "Platoons"), so a run of
    /// evaluated steps a..=b holds kinks at a..b (its last step is the
    /// neighbour of the one before; a run of one, at a). Taking every
    /// evaluated step instead would add a neighbour per run, and down a
    /// chain each follower's evaluations would spread from its own
    /// neighbours.
    pub fn kink_steps(&self) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.evaluated.len());
        for (j, &k) in self.evaluated.iter().enumerate() {
            let ends_run = self.evaluated.get(j + 1) != Some(&(k + 1));
            let starts_run = j == 0 || self.evaluated[j - 1] + 1 != k;
            if !ends_run || starts_run {
                out.push(k);
            }
        }
        out
    }

    /// The steps (ascending) at which the robot's command jumps: where the
    /// left limit at `t_k` differs from the value there (t = 0 too, from the
    /// zero history).
    pub fn command_jumps(&self) -> Vec<usize> {
        let mut out = Vec::new();
        let mut before = [0.0; 2];
        for (k, c) in self.commands.iter().enumerate() {
            if c[0] != before {
                out.push(k);
            }
            before = c[2];
        }
        out
    }
}

/// A world pose (m, m, rad; θ continuous) with the sine and cosine of its
/// heading, computed once where it is recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Placed {
    x: f64,
    y: f64,
    theta: f64,
    sin: f64,
    cos: f64,
}

/// Poses between two whose heading's sine and cosine are computed afresh.
const FRESH_TRIG: usize = 1024;

/// The largest turn between two recorded poses taken by [`turned`], rad.
const SMALL_TURN: f64 = 0.01;

/// `(sin(θ + δ), cos(θ + δ))` from `sin θ`, `cos θ` and a small `δ`
/// (|δ| < [`SMALL_TURN`]): the angle-addition formulas with `sin δ`, `cos δ`
/// by their Taylor series to δ⁷ and δ⁶ (the next terms, below 0.01⁸/8! ≈
/// 2.5e-21, are far under a rounding of the result). Multiplications only:
/// a division would cost more than the sine it saves. Each series is split
/// in two halves in δ² (Estrin's scheme), so its chain of dependent
/// operations is short: the recording sits on its robot's step.
#[inline(always)]
fn turned(sin: f64, cos: f64, delta: f64) -> (f64, f64) {
    const S: [f64; 3] = [1.0 / 6.0, 1.0 / 120.0, 1.0 / 5040.0];
    const C: [f64; 3] = [1.0 / 2.0, 1.0 / 24.0, 1.0 / 720.0];
    let d2 = delta * delta;
    let d4 = d2 * d2;
    let sd = delta * ((1.0 - d2 * S[0]) + d4 * (S[1] - d2 * S[2]));
    let cd = (1.0 - d2 * C[0]) + d4 * (C[1] - d2 * C[2]);
    (sin * cd + cos * sd, cos * cd - sin * sd)
}

impl Placed {
    /// The world pose of a body-frame state (4): the inverse rotation by θ.
    fn of_body(body: &Pose) -> Self {
        let (sin, cos) = crate::fastmath::sin_cos(body[2]);
        Self::rotated(body, sin, cos)
    }

    /// [`Placed::of_body`] with the sine and cosine of its heading given.
    #[inline(always)]
    fn rotated(body: &Pose, sin: f64, cos: f64) -> Self {
        Self { x: cos * body[0] - sin * body[1], y: sin * body[0] + cos * body[1], theta: body[2], sin, cos }
    }

    fn of_world(pose: &Pose) -> Self {
        let (sin, cos) = crate::fastmath::sin_cos(pose[2]);
        Self { x: pose[0], y: pose[1], theta: pose[2], sin, cos }
    }
}

/// The path of a recorded robot, `gap_steps` steps later and `offset` m to
/// its left: a follower's reference.
#[derive(Debug, Clone)]
pub struct Followed {
    recording: Arc<Recording>,
    /// τ in steps.
    gap_steps: usize,
    /// d, m (negative: to the right).
    offset: f64,
    /// Where the inputs jump, s (ascending).
    jumps: Vec<f64>,
    /// About where they may kink, s (ascending); None: anywhere.
    kinks: Option<Vec<f64>>,
}

impl Followed {
    /// The path of `recording`'s robot `gap_steps` steps (τ = gap_steps·Δ)
    /// later, `offset` m to its left.
    pub fn new(recording: Arc<Recording>, gap_steps: usize, offset: f64) -> Self {
        let shift = recording.delay_steps + gap_steps;
        let at = |k: usize| (k + shift) as f64 * recording.step;
        let jumps = recording.command_jumps().into_iter().map(at).collect();
        // The followed robot's command is smooth but about the steps whose
        // midpoint it evaluated; where most are (a measurement held over
        // each step), the follower evaluates every one too.
        let evaluated = &recording.evaluated;
        let kinks = (4 * evaluated.len() <= recording.steps()).then(|| recording.kink_steps().into_iter().map(at).collect());
        Self { recording, gap_steps, offset, jumps, kinks }
    }

    /// The virtual robot at half-step `half` of the follower's time; `left`:
    /// its left limit there.
    fn point(&self, half: i64, left: bool) -> RefPoint {
        let half = half - 2 * self.gap_steps as i64;
        let [v, omega] = self.recording.applied(half, left);
        self.offset_point(&self.recording.pose(half), v, omega)
    }

    /// The point d to the left of the robot at `p` moving at `(v, ω)`.
    #[inline(always)]
    fn offset_point(&self, p: &Placed, v: f64, omega: f64) -> RefPoint {
        let d = self.offset;
        RefPoint::with_heading(p.x - d * p.sin, p.y + d * p.cos, crate::model::wrap_angle(p.theta), p.cos, p.sin, v - d * omega, omega)
    }

    /// The points at the half steps `k0, k0 + 1, …` of the follower's time
    /// into `out`: [`Followed::point`] each, read straight from the
    /// recording where the whole block lies inside it (f's poses recorded
    /// and its applied inputs commands it computed, past its delay), as it
    /// does but about f's start and end.
    fn points(&self, k0: i64, out: &mut [RefPoint]) {
        let r = &*self.recording;
        let first = k0 - 2 * self.gap_steps as i64;
        let last = first + out.len() as i64 - 1;
        let lead = 2 * r.delay_steps as i64;
        if first < lead || last >= r.poses.len() as i64 || (last - lead) / 2 >= r.commands.len() as i64 {
            for (j, o) in out.iter_mut().enumerate() {
                *o = self.point(k0 + j as i64, false);
            }
            return;
        }
        for (j, o) in out.iter_mut().enumerate() {
            let half = (first + j as i64) as usize;
            // Half step 2k (+1) applies the command of step k − h_f/Δ at its start (midpoint).
            let [v, omega] = r.commands[(half - lead as usize) / 2][half & 1];
            *o = self.offset_point(&r.poses[half], v, omega);
        }
    }

    /// `t` (s) as a half-step index, where it is one (to within rounding).
    fn half_index(&self, t: f64) -> Option<i64> {
        let h = 2.0 * t / self.recording.step;
        let k = h.round();
        ((h - k).abs() < 1e-6).then_some(k as i64)
    }
}

impl Reference for Followed {
    fn at(&self, t: f64) -> RefPoint {
        if let Some(k) = self.half_index(t) {
            return self.point(k, false);
        }
        // Off the grid (a sampled tracker's tick, a plot): the cubic
        // Hermite of the pose between the two half steps about t, with the
        // unicycle's rates from the applied inputs, and the inputs of the
        // earlier point.
        let half_dt = 0.5 * self.recording.step;
        let h = t / half_dt;
        let k = h.floor() as i64;
        let s = h - k as f64;
        let (a, b) = (self.point(k, false), self.point(k + 1, true));
        let world = |p: &RefPoint| [p.x, p.y];
        let rates = |p: &RefPoint| [p.v * p.cos_theta, p.v * p.sin_theta];
        let (pa, pb, ra, rb) = (world(&a), world(&b), rates(&a), rates(&b));
        // The cubic Hermite basis at s (the history module's, one layer up).
        let (h00, h10, h01, h11) = ((1.0 + 2.0 * s) * (1.0 - s).powi(2), s * (1.0 - s).powi(2), s * s * (3.0 - 2.0 * s), s * s * (s - 1.0));
        let xy: [f64; 2] = std::array::from_fn(|i| h00 * pa[i] + h10 * half_dt * ra[i] + h01 * pb[i] + h11 * half_dt * rb[i]);
        let theta = a.theta + s * crate::model::wrap_angle(b.theta - a.theta);
        let (sn, cs) = crate::fastmath::sin_cos(theta);
        RefPoint::with_heading(xy[0], xy[1], crate::model::wrap_angle(theta), cs, sn, a.v, a.omega)
    }

    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        match (self.half_index(t0), (dt / (0.5 * self.recording.step) - 1.0).abs() < 1e-9) {
            (Some(k0), true) => self.points(k0, out),
            _ => {
                for (k, o) in out.iter_mut().enumerate() {
                    *o = self.at(t0 + k as f64 * dt);
                }
            }
        }
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        // Position and velocity of the offset path; its acceleration by a
        // central difference of the velocity over a half step.
        let p = self.at(t);
        let vel = |p: &RefPoint| [p.v * p.cos_theta, p.v * p.sin_theta];
        let e = 0.5 * self.recording.step;
        let (a, b) = (vel(&self.at(t - e)), vel(&self.at(t + e)));
        [[p.x, p.y], vel(&p), [(b[0] - a[0]) / (2.0 * e), (b[1] - a[1]) / (2.0 * e)]]
    }

    fn input_kinks(&self) -> Option<&[f64]> {
        self.kinks.as_deref()
    }

    fn input_jumps(&self) -> &[f64] {
        &self.jumps
    }

    fn before(&self, t: f64) -> RefPoint {
        match self.half_index(t) {
            Some(k) => self.point(k, true),
            None => self.at(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot that drove straight along x at 0.5 m/s from t = Δ on (its
    /// command jumps at step 0, delay 1 step).
    fn straight(steps: usize) -> Recording {
        let dt = 0.1;
        let mut r = Recording::new(dt, 1, [0.0, 0.0, 0.0], steps);
        for k in 0..steps {
            let x = |t: f64| 0.5 * (t - dt).max(0.0);
            // Heading 0: the body frame is the world's.
            r.push_grid(&[x(k as f64 * dt), 0.0, 0.0]);
            r.push_step(&[x((k as f64 + 0.5) * dt), 0.0, 0.0], [[0.5, 0.0]; 3], k > 1);
        }
        r.push_grid(&[0.5 * ((steps - 1) as f64 * dt), 0.0, 0.0]);
        r
    }

    #[test]
    fn the_path_is_the_robots_a_gap_later_offset_to_its_left_and_at_rest_before_its_start() {
        let f = Followed::new(Arc::new(straight(50)), 10, 0.3);
        // Before f's t = 0 (t < τ = 1 s): its initial pose, offset, at rest.
        let p = f.at(0.5);
        assert_eq!((p.x, p.y, p.v, p.omega), (0.0, 0.3, 0.0, 0.0));
        // t = 3 s: f at 2 s, x = 0.5·(2 − 0.1).
        let p = f.at(3.0);
        assert!((p.x - 0.95).abs() < 1e-12 && (p.y - 0.3).abs() < 1e-12 && p.v == 0.5, "{p:?}");
        // f's command jumps at step 0, applied one step later: the follower's
        // input jumps at (0 + 1 + 10)·Δ, with the zero left limit there.
        assert_eq!(f.input_jumps().len(), 1);
        assert!((f.input_jumps()[0] - 1.1).abs() < 1e-12);
        assert_eq!((f.before(1.1).v, f.at(1.1).v), (0.0, 0.5));
        // Off the grid, between the half steps: on the line, between them.
        let p = f.at(3.02);
        assert!((p.x - 0.96).abs() < 1e-9 && (p.y - 0.3).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn the_headings_sine_and_cosine_turned_on_are_the_fresh_ones() {
        // A robot turning at up to 6 rad/s at 1 ms (3e-3 rad a half step),
        // with a turn of 0.5 rad once (computed afresh there).
        let mut r = Recording::new(0.001, 1, [0.0; 3], 5000);
        let theta = |k: usize| 1.0 + 3e-3 * (k as f64) * (1.0 + (k as f64 / 700.0).sin()) + if k > 3000 { 0.5 } else { 0.0 };
        for k in 0..5000 {
            r.push_grid(&[0.3, -0.2, theta(2 * k)]);
            r.push_step(&[0.3, -0.2, theta(2 * k + 1)], [[0.0; 2]; 3], true);
        }
        let mut worst: f64 = 0.0;
        for (k, p) in r.poses.iter().enumerate() {
            let (s, c) = theta(k).sin_cos();
            worst = worst.max((p.sin - s).abs()).max((p.cos - c).abs());
            worst = worst.max((p.x - (c * 0.3 + s * 0.2)).abs()).max((p.y - (s * 0.3 - c * 0.2)).abs());
        }
        assert!(worst < 1e-13, "{worst:e}");
    }

    #[test]
    fn the_kinks_are_the_evaluated_runs_less_each_runs_last_step() {
        // Evaluated: a kink at t_0 (steps 0, 1), at t_10 (10, 11), a jump at
        // t_21 (20, 21, 22) and a run of one (40).
        let mut r = Recording::new(0.1, 1, [0.0; 3], 50);
        for k in 0..50 {
            r.push_grid(&[0.0; 3]);
            r.push_step(&[0.0; 3], [[0.0; 2]; 3], ![0, 1, 10, 11, 20, 21, 22, 40].contains(&k));
        }
        assert_eq!(r.kink_steps(), vec![0, 10, 20, 21, 40]);
        // A follower's kinks are those steps' times, shifted by h_f + τ (1 + 10 steps).
        let f = Followed::new(Arc::new(r), 10, 0.0);
        let kinks: Vec<f64> = f.input_kinks().unwrap().iter().map(|t| (t / 0.1).round()).collect();
        assert_eq!(kinks, vec![11.0, 21.0, 31.0, 32.0, 51.0]);
    }

    #[test]
    fn a_sample_on_the_half_step_grid_is_the_recorded_points() {
        let f = Followed::new(Arc::new(straight(50)), 10, -0.2);
        let mut out = [RefPoint::default(); 9];
        f.sample(2.0, 0.05, &mut out);
        for (j, o) in out.iter().enumerate() {
            assert_eq!(*o, f.point(40 + j as i64, false));
            assert!((o.y + 0.2).abs() < 1e-15);
        }
        // Every block, before f's start, inside, and past its end, of a
        // recording whose every pose and command slot differs (delay 3 steps).
        let mut r = Recording::new(0.1, 3, [0.1, 0.2, 0.3], 40);
        for k in 0..40 {
            let k = k as f64;
            r.push_grid(&[k, -k, 0.01 * k]);
            r.push_step(&[k + 0.5, 0.5 - k, 0.01 * k + 0.005], [[k, 0.1], [k + 0.5, 0.2], [k + 0.9, 0.3]], true);
        }
        r.push_grid(&[40.0, -40.0, 0.4]);
        let f = Followed::new(Arc::new(r), 7, 0.3);
        for k0 in 0..110 {
            f.sample(k0 as f64 * 0.05, 0.05, &mut out);
            for (j, o) in out.iter().enumerate() {
                assert_eq!(*o, f.point(k0 + j as i64, false), "block {k0}, point {j}");
            }
        }
    }
}
