//! The paper's closed loop in SIMD lanes: the kinematic unicycle (5) and the
//! first `n − 1` stages of the chain (10)–(12) side by side in the four
//! lanes of AVX registers; the last stage, the one the law (37) reads and
//! the only one driven by the command being computed, in scalars.
//!
//! In the body frame the plant and every stage share one right-hand side,
//!
//! ```text
//! ẋ = u1 + u2 y + λ1 (r1 − x(t − h̄))
//! ẏ =    − u2 x + λ2 (r2 − y(t − h̄))
//! θ̇ = u2        + λ3 (r3 − θ(t − h̄))
//! ```
//!
//! with `λ = 0` for the plant (5), and for stage j its own delayed input
//! `u(t − (n − j) h̄)` and `r = ŵ_{j−1}(t)` (`r = ξr(t)` for stage 1 under
//! exact measurement): the lane to the left. One lane shift then wires the
//! whole chain, and one fused multiply–add per term evaluates all lanes.
//!
//! It is the integrator of [`ClosedLoop::run`](super::ClosedLoop::run) step
//! for step: RK4, the same stored past (grid points and Hermite midpoints),
//! the same one-sided evaluations where a delayed input jumps; only the
//! arithmetic differs (fused multiply–adds, sums in another order), so the
//! two agree to rounding (tested). [`super::ClosedLoop`] takes it for the
//! kinematic unicycle with exact measurement and a chain of up to four
//! stages on x86-64 CPUs with AVX2 and FMA; everything else runs the
//! general loop.

use std::arch::x86_64::*;

use super::{Grid, Observer, Sample, REF_BLOCK};
use crate::control::TrackingLaw;
use crate::error::SimError;
use crate::fastmath::Fused;
use crate::model::{Command, Pose};
use crate::predictor::{Predictor, SubpredictorChain};
use crate::reference::{RefPoint, Reference};

/// The most stages the lanes carry: the plant and `n − 1` stages fill the
/// four lanes.
pub(super) const MAX_STAGES: usize = 4;

/// Whether this CPU runs the lanes (AVX2 and FMA).
pub(super) fn available() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

/// Runs the loop of the kinematic unicycle, measured exactly, with `chain`
/// (at most [`MAX_STAGES`] stages) and a plant delay of at least one step;
/// `None` (and nothing run) when this CPU lacks AVX2 or FMA.
pub(super) fn run<R: Reference, O: Observer>(
    law: &TrackingLaw,
    reference: &R,
    chain: &SubpredictorChain,
    initial_pose: &Pose,
    grid: Grid,
    observer: &mut O,
) -> Option<Result<(), SimError>> {
    assert!(chain.len() <= MAX_STAGES && grid.delay_steps > 0, "the lanes' preconditions");
    if !available() {
        return None;
    }
    // SAFETY: the CPU has AVX2 and FMA (checked just above).
    Some(unsafe { run_avx2(law, reference, chain, initial_pose, grid, observer) })
}

/// Four f64 lanes. Lane 0 is the plant, lane j the chain's stage j.
///
/// Its methods call AVX2 and FMA intrinsics without a CPU check of their
/// own: they are private to this module and run only inside
/// [`run_avx2`], which [`run`] enters after checking the CPU. They are
/// plain functions, always inlined, so that they (and the functions built
/// on them) inline into `run_avx2` and compile with its features.
#[derive(Clone, Copy)]
struct F4(__m256d);

impl F4 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_set1_pd(x) })
    }

    #[inline(always)]
    fn from_array(a: [f64; 4]) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_set_pd(a[3], a[2], a[1], a[0]) })
    }

    /// `([a₀, b₀, c₀, d₀], [a₁, b₁, c₁, d₁])` from four pairs.
    #[inline(always)]
    fn deinterleave(a: &[f64; 2], b: &[f64; 2], c: &[f64; 2], d: &[f64; 2]) -> (Self, Self) {
        // SAFETY: see `F4`; each pointer is to two readable f64s.
        unsafe {
            let ac = _mm256_loadu2_m128d(c.as_ptr(), a.as_ptr());
            let bd = _mm256_loadu2_m128d(d.as_ptr(), b.as_ptr());
            (Self(_mm256_unpacklo_pd(ac, bd)), Self(_mm256_unpackhi_pd(ac, bd)))
        }
    }

    #[inline(always)]
    fn to_array(self) -> [f64; 4] {
        // SAFETY: __m256d and [f64; 4] are the same 32 bytes, and every bit
        // pattern is a valid f64.
        unsafe { std::mem::transmute::<__m256d, [f64; 4]>(self.0) }
    }

    #[inline(always)]
    fn add(self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_add_pd(self.0, b.0) })
    }

    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_sub_pd(self.0, b.0) })
    }

    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_mul_pd(self.0, b.0) })
    }

    /// `self·a + b`, rounded once.
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_fmadd_pd(self.0, a.0, b.0) })
    }

    /// `b − self·a`, rounded once.
    #[inline(always)]
    fn neg_mul_add(self, a: Self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_fnmadd_pd(self.0, a.0, b.0) })
    }

    /// Each lane takes its left neighbour's value (lane 0 keeps its own):
    /// stage j's reference signal is stage j − 1's state.
    #[inline(always)]
    fn from_left(self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_permute4x64_pd::<0b10_01_00_00>(self.0) })
    }

    /// Whether every lane is finite.
    #[inline(always)]
    fn all_finite(self) -> bool {
        // SAFETY: see `F4`.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0);
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(abs, _mm256_set1_pd(f64::INFINITY))) == 0b1111
        }
    }
}

/// The loop's state: the lanes (plant and the first `n − 1` stages, in the
/// body frame) and the last stage ŵn.
#[derive(Clone, Copy)]
struct State {
    x: F4,
    y: F4,
    theta: F4,
    last: Pose,
}

impl State {
    /// `self + a·k`.
    #[inline(always)]
    fn plus(&self, a: f64, k: &State) -> State {
        let va = F4::splat(a);
        State {
            x: k.x.mul_add(va, self.x),
            y: k.y.mul_add(va, self.y),
            theta: k.theta.mul_add(va, self.theta),
            last: std::array::from_fn(|c| k.last[c].mul_add(a, self.last[c])),
        }
    }

    /// The RK4 update `self + Δ/6 (k1 + 2 (k2 + k3) + k4)`, with
    /// `sixth = Δ/6`.
    #[inline(always)]
    fn rk4(&self, sixth: f64, k1: &State, k2: &State, k3: &State, k4: &State) -> State {
        let (two, s) = (F4::splat(2.0), F4::splat(sixth));
        let lane = |y: F4, a: F4, b: F4, c: F4, d: F4| b.add(c).mul_add(two, a.add(d)).mul_add(s, y);
        State {
            x: lane(self.x, k1.x, k2.x, k3.x, k4.x),
            y: lane(self.y, k1.y, k2.y, k3.y, k4.y),
            theta: lane(self.theta, k1.theta, k2.theta, k3.theta, k4.theta),
            last: std::array::from_fn(|c| (k2.last[c] + k3.last[c]).mul_add(2.0, k1.last[c] + k4.last[c]).mul_add(sixth, self.last[c])),
        }
    }

    /// The cubic Hermite midpoint of a step of length `dt` from `(self,
    /// d0)` to `(end, d1)`: `(y0 + y1)/2 + dt (d0 − d1)/8`.
    #[inline(always)]
    fn hermite_mid(&self, d0: &State, end: &State, d1: &State, dt: f64) -> State {
        let (half, eighth) = (F4::splat(0.5), F4::splat(0.125 * dt));
        let lane = |y0: F4, s0: F4, y1: F4, s1: F4| s0.sub(s1).mul_add(eighth, y0.add(y1).mul(half));
        State {
            x: lane(self.x, d0.x, end.x, d1.x),
            y: lane(self.y, d0.y, end.y, d1.y),
            theta: lane(self.theta, d0.theta, end.theta, d1.theta),
            last: std::array::from_fn(|c| (d0.last[c] - d1.last[c]).mul_add(0.125 * dt, 0.5 * (self.last[c] + end.last[c]))),
        }
    }

    #[inline(always)]
    fn is_finite(&self) -> bool {
        self.x.all_finite() && self.y.all_finite() && self.theta.all_finite() && self.last.iter().all(|v| v.is_finite())
    }
}

/// What one RK stage takes from the past (at the same offset into a step
/// `h̄` or `h` earlier), folded into the terms that do not depend on the
/// stage's state.
#[derive(Clone, Copy)]
struct Delayed {
    /// Lanes: `u1 − λ1 x(t − h̄)`, `−λ2 y(t − h̄)`, `u2 − λ3 θ(t − h̄)`, and `u2`.
    x: F4,
    y: F4,
    theta: F4,
    omega: F4,
    /// The last stage: `λ ŵn(t − h̄)`, per component.
    last: Pose,
}

/// The stored past on the half-step grid, as in [`super::Store`]: state row
/// `2k` at `t_k`, row `2k + 1` the Hermite midpoint of step k (before t = 0
/// the state at 0); commands per step `u(t_k)`, `u(t_k + Δ/2)`,
/// `u(t_{k+1}⁻)` (before t = 0 zero).
struct Past {
    half_mask: usize,
    rows: Vec<State>,
    mask: usize,
    u: Vec<[Command; 3]>,
}

impl Past {
    #[inline(always)]
    fn row(&self, half_step: usize) -> &State {
        &self.rows[half_step & self.half_mask]
    }
}

/// The loop's constants.
struct Lanes<'a> {
    law: &'a TrackingLaw,
    /// Stages n.
    n: usize,
    /// h̄ in steps.
    m: usize,
    /// Each lane's input delay in steps: the plant's `h`, stage j's
    /// `(n − j) h̄`; lanes past the chain copy the plant (their state is
    /// never read, only kept finite).
    lags: [usize; 4],
    /// The lanes' gains λ1, λ2, λ3 (zero for the plant and the spare lanes).
    gains: [F4; 3],
    /// The last stage's gains.
    last_gains: [f64; 3],
}

impl Lanes<'_> {
    /// The past that the RK stage at offset `sub` (0, ½, 1 in half steps)
    /// into step `piece` reads: a lag of `L` steps reads step `piece − L`
    /// at the same offset (its end slot being the left limit, so the last
    /// stage of a step that ends on a jump takes the value from before it).
    #[inline(always)]
    fn delayed(&self, past: &Past, piece: usize, sub: usize) -> Delayed {
        // Wrapping: a step before t = 0 lands in the zero-filled slots.
        let u = |lane: usize| &past.u[piece.wrapping_sub(self.lags[lane]) & past.mask][sub];
        let (v, omega) = F4::deinterleave(u(0), u(1), u(2), u(3));
        // Wrapping, then masked: before t = 0 this lands in the rows that
        // hold the state at 0.
        let w = past.row(piece.wrapping_sub(self.m).wrapping_mul(2).wrapping_add(sub));
        let [l1, l2, l3] = self.gains;
        Delayed {
            x: l1.neg_mul_add(w.x, v),
            y: l2.neg_mul_add(w.y, F4::splat(0.0)),
            theta: l3.neg_mul_add(w.theta, omega),
            omega,
            last: std::array::from_fn(|c| self.last_gains[c] * w.last[c]),
        }
    }

    /// The loop's right-hand side at state `s`, with the past `d` and the
    /// law's target `r`; returns the command computed from `s`.
    #[inline(always)]
    fn rates(&self, s: &State, d: &Delayed, r: &RefPoint, out: &mut State) -> Command {
        let [l1, l2, l3] = self.gains;
        out.x = d.omega.mul_add(s.y, l1.mul_add(s.x.from_left(), d.x));
        out.y = d.omega.neg_mul_add(s.x, l2.mul_add(s.y.from_left(), d.y));
        out.theta = l3.mul_add(s.theta.from_left(), d.theta);
        // The last stage: driven by the command now, fed by lane n − 1.
        let j = self.n - 1;
        let prev = [s.x.to_array()[j], s.y.to_array()[j], s.theta.to_array()[j]];
        let inj: Pose = std::array::from_fn(|c| self.last_gains[c].mul_add(prev[c], -d.last[c]));
        let w = s.last;
        let u = self.law.command_with::<Fused>(&w, r);
        out.last = [u[1].mul_add(w[1], u[0] + inj[0]), (-u[1]).mul_add(w[0], inj[1]), u[1] + inj[2]];
        u
    }
}

/// [`run`]'s loop.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<R: Reference, O: Observer>(
    law: &TrackingLaw,
    reference: &R,
    chain: &SubpredictorChain,
    initial_pose: &Pose,
    grid: Grid,
    observer: &mut O,
) -> Result<(), SimError> {
    let n = chain.len();
    let m = chain.steps_per_stage();
    let dt = grid.step;
    let (half_dt, sixth_dt) = (0.5 * dt, dt / 6.0);
    let delay = grid.delay_steps;
    let ahead = grid.horizon_steps;
    let horizon = dt * ahead as f64;

    let mut lags = [delay; 4];
    let mut lane_gains = [[0.0; 4]; 3];
    for j in 1..n {
        lags[j] = (n - j) * m;
        for (c, g) in lane_gains.iter_mut().enumerate() {
            g[j] = chain.gains()[j - 1][c];
        }
    }
    let lanes = Lanes {
        law,
        n,
        m,
        lags,
        gains: lane_gains.map(|g| F4::from_array(g)),
        last_gains: chain.gains()[n - 1],
    };

    // The plant from rest at `initial_pose`, every stage from the chain's
    // initial state, the spare lanes copies of the plant.
    let body0 = crate::model::world_to_body(initial_pose);
    let mut w0 = vec![0.0; 3 * n];
    chain.initial_state(&body0, &mut w0);
    let mut lane_state = [[0.0; 4]; 3];
    for (c, l) in lane_state.iter_mut().enumerate() {
        *l = [body0[c]; 4];
        for j in 1..n {
            l[j] = w0[3 * (j - 1) + c];
        }
    }
    let [x, y, theta] = lane_state.map(|l| F4::from_array(l));
    let mut y_now = State { x, y, theta, last: [w0[3 * n - 3], w0[3 * n - 2], w0[3 * n - 1]] };

    let steps = (delay.max(chain.max_lag()) + 2).next_power_of_two();
    let mut past = Past { half_mask: 2 * steps - 1, rows: vec![y_now; 2 * steps], mask: steps - 1, u: vec![[[0.0; 2]; 3]; steps] };
    let mut jumps = chain.derivative_jumps();
    jumps.push(delay);
    jumps.sort_unstable();
    jumps.dedup();
    jumps.push(usize::MAX);
    let mut next_jump = 0;

    let mut refs = [RefPoint::default(); 2 * REF_BLOCK + 1];
    reference.sample(horizon, half_dt, &mut refs);
    let mut r_grid = refs[0];
    let mut targets = vec![r_grid; (ahead + 1).next_power_of_two()];
    let target_mask = targets.len() - 1;

    let mut k1 = y_now;
    let mut u_i = lanes.rates(&y_now, &lanes.delayed(&past, 0, 0), &r_grid, &mut k1);
    past.u[0][0] = u_i;
    let (mut k2, mut k3, mut k4, mut k1_next, mut d1) = (k1, k1, k1, k1, k1);
    // The observer's row: the plant's state, then ŵ1..ŵn.
    let mut row = [0.0; 3 + 3 * MAX_STAGES];
    for i in 0..=grid.steps {
        let t = i as f64 * dt;
        targets[i & target_mask] = r_grid;
        {
            let (xs, ys, ths) = (y_now.x.to_array(), y_now.y.to_array(), y_now.theta.to_array());
            for j in 0..n {
                row[3 * j..3 * j + 3].copy_from_slice(&[xs[j], ys[j], ths[j]]);
            }
            row[3 * n..3 * n + 3].copy_from_slice(&y_now.last);
            let body = [xs[0], ys[0], ths[0]];
            let flow = observer.observe(&Sample {
                index: i,
                t,
                plant_state: &row[..3],
                body,
                measured: body,
                predictor_state: &row[3..3 + 3 * n],
                prediction: y_now.last,
                command: u_i,
                reference: i.checked_sub(ahead).map(|k| &targets[k & target_mask]),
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
            reference.sample(t + horizon, half_dt, &mut refs);
        }
        let (r_mid, r_end) = (&refs[2 * s + 1], &refs[2 * s + 2]);
        let (d_mid, d_end) = (lanes.delayed(&past, i, 1), lanes.delayed(&past, i, 2));
        lanes.rates(&y_now.plus(half_dt, &k1), &d_mid, r_mid, &mut k2);
        lanes.rates(&y_now.plus(half_dt, &k2), &d_mid, r_mid, &mut k3);
        lanes.rates(&y_now.plus(dt, &k3), &d_end, r_end, &mut k4);
        let y_next = y_now.rk4(sixth_dt, &k1, &k2, &k3, &k4);
        if !y_next.is_finite() {
            return Err(SimError::Diverged { time: t + dt });
        }
        past.rows[(2 * i + 2) & past.half_mask] = y_next;

        // The next step's first slope and u(t_{i+1}); then close [t_i,
        // t_{i+1}] as the general loop does: one-sided where a delayed
        // input jumps, the Hermite midpoint and the command there.
        // The next step's past at its start is this one's at its end,
        // except where a delayed input jumps (a lag reaching t = 0 reads
        // the command's left limit there, zero, and u(0) at the next start).
        let jump = jumps[next_jump] == i + 1;
        next_jump += jump as usize;
        let d_next = if jump { lanes.delayed(&past, i + 1, 0) } else { d_end };
        let u_next = lanes.rates(&y_next, &d_next, r_end, &mut k1_next);
        past.u[(i + 1) & past.mask][0] = u_next;
        let (end_slope, u_end) = if jump {
            let u_end = lanes.rates(&y_next, &d_end, r_end, &mut d1);
            (&d1, u_end)
        } else {
            (&k1_next, u_next)
        };
        past.u[i & past.mask][2] = u_end;
        let mid = y_now.hermite_mid(&k1, &y_next, end_slope, dt);
        past.rows[(2 * i + 1) & past.half_mask] = mid;
        past.u[i & past.mask][1] = law.command_with::<Fused>(&mid.last, r_mid);

        y_now = y_next;
        std::mem::swap(&mut k1, &mut k1_next);
        r_grid = *r_end;
        u_i = u_next;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{CommandLimits, ErrorDefinition};
    use crate::measurement::Exact;
    use crate::plant::KinematicUnicycle;
    use crate::predictor::InitialPrediction;
    use crate::reference::Lemniscate;
    use crate::sim::ClosedLoop;

    /// Every row a run hands out: plant state, predictor state, command.
    #[derive(Default)]
    struct Rows {
        rows: Vec<Vec<f64>>,
        stop_at: Option<usize>,
    }

    impl Observer for Rows {
        fn observe(&mut self, s: &Sample<'_>) -> std::ops::ControlFlow<()> {
            let mut row = vec![s.t];
            row.extend_from_slice(s.plant_state);
            row.extend_from_slice(s.predictor_state);
            row.extend_from_slice(&s.command);
            row.extend_from_slice(&s.prediction);
            row.extend_from_slice(&s.measured);
            row.push(s.reference.map_or(f64::NAN, |r| r.theta));
            self.rows.push(row);
            if self.stop_at == Some(s.index) {
                std::ops::ControlFlow::Break(())
            } else {
                std::ops::ControlFlow::Continue(())
            }
        }
    }

    struct Case {
        stages: usize,
        /// h̄ in steps.
        m: usize,
        delay_steps: usize,
        initial: InitialPrediction,
        gains: [f64; 3],
        error: ErrorDefinition,
        limits: CommandLimits,
        steps: usize,
    }

    impl Case {
        fn paper(stages: usize) -> Self {
            // h = 0.12 s at Δ = 1 ms (h̄ = h/n rounded to whole steps).
            let m = 120 / stages;
            Case {
                stages,
                m,
                delay_steps: stages * m,
                initial: InitialPrediction::Zero,
                gains: [4.0; 3],
                error: ErrorDefinition::Paper,
                limits: CommandLimits::NONE,
                steps: 20_000,
            }
        }

        /// (the lanes' rows and result, the general loop's), or `None`
        /// where this CPU has no lanes.
        fn run_both(&self, stop_at: Option<usize>) -> Option<((Rows, Result<(), SimError>), (Rows, Result<(), SimError>))> {
            let chain = SubpredictorChain::new(vec![self.gains; self.stages], self.initial, self.m).unwrap();
            let law = TrackingLaw::new([1.0, 5.0, 2.0], self.error, self.limits).unwrap();
            let grid = Grid { step: 1e-3, steps: self.steps, delay_steps: self.delay_steps, horizon_steps: self.stages * self.m };
            let pose = [0.7, -0.5, std::f64::consts::FRAC_PI_2];
            let reference = Lemniscate::PAPER;
            let mut lanes = Rows { stop_at, ..Rows::default() };
            let lanes_result = run(&law, &reference, &chain, &pose, grid, &mut lanes)?;
            let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &reference, law: &law };
            let mut general = Rows { stop_at, ..Rows::default() };
            let general_result = cl.run_in::<Vec<f64>, Exact, Rows>(&Exact, &pose, grid, &mut general);
            Some(((lanes, lanes_result), (general, general_result)))
        }
    }

    /// The largest difference between two runs' rows (NaN-aware: NaN only
    /// matches NaN).
    fn max_difference(a: &Rows, b: &Rows) -> f64 {
        assert_eq!(a.rows.len(), b.rows.len(), "row counts");
        let mut worst = 0.0f64;
        for (ra, rb) in a.rows.iter().zip(&b.rows) {
            assert_eq!(ra.len(), rb.len());
            for (x, y) in ra.iter().zip(rb) {
                if x.is_nan() || y.is_nan() {
                    assert!(x.is_nan() && y.is_nan(), "{x} vs {y}");
                } else {
                    worst = worst.max((x - y).abs());
                }
            }
        }
        worst
    }

    /// Runs `case` both ways and returns the largest row difference; on a
    /// CPU without the lanes checks that `run` declined.
    fn agreement(case: &Case) -> Option<f64> {
        let Some(((lanes, lr), (general, gr))) = case.run_both(None) else {
            assert!(!available());
            eprintln!("this CPU has no AVX2/FMA: the lanes are not run here");
            return None;
        };
        assert_eq!(lr, gr);
        let worst = max_difference(&lanes, &general);
        eprintln!("lanes vs general loop: rows differ by at most {worst:e}");
        Some(worst)
    }

    #[test]
    fn lanes_agree_with_the_general_loop_for_every_stage_count() {
        // The same method with other roundings: the runs agree to rounding
        // (differences of 1e-13 or so, over a contracting closed loop).
        for stages in 1..=MAX_STAGES {
            let Some(worst) = agreement(&Case::paper(stages)) else { return };
            assert!(worst < 1e-12, "n = {stages}: rows differ by {worst}");
        }
    }

    #[test]
    fn lanes_agree_with_the_general_loop_off_the_paper_case() {
        let cases = [
            // Measured initial state, robot-frame errors, saturation.
            Case {
                initial: InitialPrediction::Measured,
                error: ErrorDefinition::RobotFrame,
                limits: CommandLimits { linear: 0.3, angular: 1.5 },
                ..Case::paper(3)
            },
            // A plant delay longer and shorter than the design's, other gains.
            Case { delay_steps: 150, gains: [2.0, 6.0, 3.0], ..Case::paper(3) },
            Case { delay_steps: 7, ..Case::paper(2) },
            Case { delay_steps: 1, m: 1, ..Case::paper(4) },
        ];
        for (k, case) in cases.iter().enumerate() {
            let Some(worst) = agreement(case) else { return };
            assert!(worst < 1e-12, "case {k}: rows differ by {worst}");
        }
    }

    #[test]
    fn lanes_stop_where_the_observer_asks_and_report_blow_ups_as_the_general_loop() {
        let Some(((lanes, lr), (general, gr))) = Case::paper(3).run_both(Some(1234)) else {
            assert!(!available());
            return;
        };
        assert!(lr.is_ok() && gr.is_ok());
        assert_eq!(lanes.rows.len(), 1235);
        assert!(max_difference(&lanes, &general) < 1e-12);
        // Gains far beyond Theorem 1's bound: the prediction blows up.
        let wild = Case { gains: [900.0; 3], steps: 60_000, ..Case::paper(3) };
        let ((_, lr), (_, gr)) = wild.run_both(None).unwrap();
        match (lr, gr) {
            (Err(SimError::Diverged { time: a }), Err(SimError::Diverged { time: b })) => {
                // Rounding may move the overflow by a step or two.
                assert!((a - b).abs() <= 2.5e-3, "{a} vs {b}");
            }
            other => panic!("expected both to diverge: {other:?}"),
        }
    }
}
