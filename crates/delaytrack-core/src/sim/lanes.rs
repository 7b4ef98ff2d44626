//! The paper's closed loop in SIMD lanes: the kinematic unicycle (5) and the
//! first `n − 1` stages of the chain (10)–(12) side by side in the four
//! lanes of AVX registers; the last stage, the one the law (37) reads and
//! the only one driven by the command being computed, in a register of its
//! own, `[x, y, θ, ·]` (the law itself in scalars).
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
//! Neither the plant nor those stages depend on the command being computed
//! (their inputs are delayed by at least `min(h, h̄)`), so the lanes run
//! ahead of the last stage, which reads what it needs of them from a
//! [`Feed`] per step: two streams of work that do not wait on each other.
//!
//! It is the portable integrator
//! ([`ClosedLoop::run_portable`](super::ClosedLoop::run_portable)) step for
//! step: RK4, the same stored past (grid points and Hermite midpoints), the
//! same one-sided evaluations where a delayed input jumps; only the
//! arithmetic differs (fused multiply–adds, sums in another order, and for
//! the paper's law the last stage's errors formed from each RK stage's base
//! state, [`slope`]), so the two agree to rounding (tested: 3e-14 over
//! 20 s). [`super::ClosedLoop`]
//! takes it for the kinematic unicycle with exact measurement and a chain of
//! up to four stages on x86-64 CPUs with AVX2 and FMA; everything else runs
//! the portable integrator.

use std::arch::x86_64::*;

mod slope;

use super::{mid_command, Grid, Observer, PastTargets, Sample, Schedule, REF_BLOCK};
use crate::control::TrackingLaw;
use crate::error::SimError;
use crate::model::{Command, Pose};
use crate::predictor::{Predictor, SubpredictorChain};
use crate::reference::{RefPoint, Reference};
use slope::{AnyLaw, LastStageLaw, PaperLaw, Slope};

/// The most stages the lanes carry: the plant and `n − 1` stages fill the
/// four lanes.
pub(super) const MAX_STAGES: usize = 4;

/// Whether this CPU runs the lanes (AVX2 and FMA).
pub(super) fn available() -> bool {
    crate::cpu::has_avx2_fma()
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
    // SAFETY (both): the CPU has AVX2 and FMA (checked just above).
    Some(match PaperLaw::of(law) {
        Some(paper) => unsafe { run_avx2(&paper, reference, chain, initial_pose, grid, observer) },
        None => unsafe { run_avx2(&AnyLaw(law), reference, chain, initial_pose, grid, observer) },
    })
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

    /// `self·a − b`, rounded once.
    #[inline(always)]
    fn mul_sub(self, a: Self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_fmsub_pd(self.0, a.0, b.0) })
    }

    /// Whether lanes 0–2 are finite.
    #[inline(always)]
    fn pose_finite(self) -> bool {
        // SAFETY: see `F4`.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0);
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(abs, _mm256_set1_pd(f64::INFINITY))) & 0b0111 == 0b0111
        }
    }

    /// A pose in lanes 0–2, lane 3 a copy of θ: what is in lane 3 is never
    /// read, and a copy, unlike a zero, needs no instruction of its own
    /// (nor one that valgrind 3.19 cannot decode).
    #[inline(always)]
    fn from_pose(p: &Pose) -> Self {
        Self::from_array([p[0], p[1], p[2], p[2]])
    }

    /// Lanes 0–2.
    #[inline(always)]
    fn pose(self) -> Pose {
        // SAFETY: see `F4`.
        unsafe {
            let lo = _mm256_castpd256_pd128(self.0);
            [_mm_cvtsd_f64(lo), _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)), _mm_cvtsd_f64(_mm256_extractf128_pd::<1>(self.0))]
        }
    }

    /// Every lane the value of lane `j`, for `pick` = [`F4::lane_picker`]`(j)`.
    #[inline(always)]
    fn broadcast_lane(self, pick: __m256i) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(self.0), pick)) })
    }

    /// The index vector for [`F4::broadcast_lane`] of lane `j < 4`.
    #[inline(always)]
    fn lane_picker(j: usize) -> __m256i {
        let (a, b) = (2 * j as i32, 2 * j as i32 + 1);
        // SAFETY: see `F4`.
        unsafe { _mm256_setr_epi32(a, b, a, b, a, b, a, b) }
    }

    /// Lanes where `MASK` has a bit from `b`, the others from `self`.
    #[inline(always)]
    fn blend<const MASK: i32>(self, b: Self) -> Self {
        // SAFETY: see `F4`.
        Self(unsafe { _mm256_blend_pd::<MASK>(self.0, b.0) })
    }

    /// `self + Δ/6 (k1 + 2 (k2 + k3) + k4)` (the RK4 update), `sixth = Δ/6`.
    #[inline(always)]
    fn rk4(self, sixth: f64, k1: Self, k2: Self, k3: Self, k4: Self) -> Self {
        k2.add(k3).mul_add(Self::splat(2.0), k1.add(k4)).mul_add(Self::splat(sixth), self)
    }

    /// The cubic Hermite midpoint of a step of length `dt` from `(self,
    /// d0)` to `(end, d1)`: `(y0 + y1)/2 + dt (d0 − d1)/8`.
    #[inline(always)]
    fn hermite_mid(self, d0: Self, end: Self, d1: Self, dt: f64) -> Self {
        d0.sub(d1).mul_add(Self::splat(0.125 * dt), self.add(end).mul(Self::splat(0.5)))
    }

    /// Each lane takes its left neighbour's value (lane 0 keeps its own):
    /// stage j's reference signal is stage j − 1's state.
    #[inline(always)]
    fn left_neighbours(self) -> Self {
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

/// The lanes' state: the plant and the first `n − 1` stages, in the body
/// frame.
#[derive(Clone, Copy)]
struct Lanes {
    x: F4,
    y: F4,
    theta: F4,
}

impl Lanes {
    /// `self + a·k`.
    #[inline(always)]
    fn plus(&self, a: f64, k: &Lanes) -> Lanes {
        let va = F4::splat(a);
        Lanes { x: k.x.mul_add(va, self.x), y: k.y.mul_add(va, self.y), theta: k.theta.mul_add(va, self.theta) }
    }

    /// The RK4 update `self + Δ/6 (k1 + 2 (k2 + k3) + k4)`, `sixth = Δ/6`.
    #[inline(always)]
    fn rk4(&self, sixth: f64, k1: &Lanes, k2: &Lanes, k3: &Lanes, k4: &Lanes) -> Lanes {
        Lanes {
            x: self.x.rk4(sixth, k1.x, k2.x, k3.x, k4.x),
            y: self.y.rk4(sixth, k1.y, k2.y, k3.y, k4.y),
            theta: self.theta.rk4(sixth, k1.theta, k2.theta, k3.theta, k4.theta),
        }
    }

    /// The cubic Hermite midpoint of a step of length `dt` from `(self,
    /// d0)` to `(end, d1)`: `(y0 + y1)/2 + dt (d0 − d1)/8`.
    #[inline(always)]
    fn hermite_mid(&self, d0: &Lanes, end: &Lanes, d1: &Lanes, dt: f64) -> Lanes {
        Lanes {
            x: self.x.hermite_mid(d0.x, end.x, d1.x, dt),
            y: self.y.hermite_mid(d0.y, end.y, d1.y, dt),
            theta: self.theta.hermite_mid(d0.theta, end.theta, d1.theta, dt),
        }
    }

    #[inline(always)]
    fn is_finite(&self) -> bool {
        self.x.all_finite() && self.y.all_finite() && self.theta.all_finite()
    }

    /// Lane `j`'s pose `[x, y, θ, θ]`, for `pick` = [`F4::lane_picker`]`(j)`
    /// (lane 3 a copy, so that it stays finite).
    #[inline(always)]
    fn pose_of(&self, pick: __m256i) -> F4 {
        let (x, y, theta) = (self.x.broadcast_lane(pick), self.y.broadcast_lane(pick), self.theta.broadcast_lane(pick));
        x.blend::<0b0010>(y).blend::<0b1100>(theta)
    }
}

/// What one RK stage of the lanes takes from the past (at the same offset
/// into a step `h̄` or `h` earlier), folded into the terms that do not
/// depend on the stage's state: `u1 − λ1 x(t − h̄)`, `−λ2 y(t − h̄)`,
/// `u2 − λ3 θ(t − h̄)`, and `u2`.
#[derive(Clone, Copy)]
struct Delayed {
    x: F4,
    y: F4,
    theta: F4,
    omega: F4,
}

/// What the last stage reads of the lanes during one step: ŵ_{n−1} (ξr for
/// n = 1) where the step evaluates its right-hand side, at `t + Δ/2` (twice),
/// at `t + Δ` (the trial state), and the step's end state.
/// Each a pose as [`Lanes::pose_of`] gives it.
#[derive(Clone, Copy)]
struct Feed {
    mid1: F4,
    mid2: F4,
    trial: F4,
    end: F4,
}

/// A ring of `T`s indexed by an absolute (wrapping) index.
struct Ring<T> {
    /// `slots.len() − 1`, the length a power of two (fixed at creation).
    mask: usize,
    slots: Box<[T]>,
}

impl<T: Copy> Ring<T> {
    /// At least `len` slots, all `fill`.
    fn new(len: usize, fill: T) -> Self {
        let len = len.max(1).next_power_of_two();
        Self { mask: len - 1, slots: vec![fill; len].into_boxed_slice() }
    }

    #[inline(always)]
    fn at(&self, k: usize) -> &T {
        // SAFETY: `k & mask ≤ mask < slots.len()` (the length is `mask + 1`
        // and never changes). Bounds checks here were a tenth of the loop.
        unsafe { self.slots.get_unchecked(k & self.mask) }
    }

    #[inline(always)]
    fn at_mut(&mut self, k: usize) -> &mut T {
        // SAFETY: as in `at`.
        unsafe { self.slots.get_unchecked_mut(k & self.mask) }
    }
}

/// The loop's constants.
struct Wiring {
    /// h̄ in steps.
    m: usize,
    /// Each lane's input delay in steps: the plant's `h`, stage j's
    /// `(n − j) h̄`; lanes past the chain copy the plant (their state is
    /// never read, only kept finite).
    lags: [usize; 4],
    /// The lanes' gains λ1, λ2, λ3 (zero for the plant and the spare lanes).
    gains: [F4; 3],
    /// The last stage's gains (as a pose: lane 3 unused).
    last_gains: F4,
}

impl Wiring {
    /// The past that the lanes' RK stage at offset `sub` (0, ½, 1 in half
    /// steps) into step `piece` reads: a lag of `L` steps reads step
    /// `piece − L` at the same offset, its end slot being the left limit (so
    /// the last stage of a step that ends on a jump takes the value from
    /// before it). Rows are on the half-step grid: `2k` at `t_k`, `2k + 1`
    /// the midpoint of step k.
    #[inline(always)]
    fn delayed(&self, u: &Ring<[Command; 3]>, rows: &Ring<Lanes>, piece: usize, sub: usize) -> Delayed {
        // Wrapping: a step before t = 0 lands in the zero-filled slots.
        let cmd = |lane: usize| &u.at(piece.wrapping_sub(self.lags[lane]))[sub];
        let (v, omega) = F4::deinterleave(cmd(0), cmd(1), cmd(2), cmd(3));
        // Wrapping, then masked: before t = 0 this lands in the rows that
        // hold the state at 0.
        let w = rows.at(piece.wrapping_sub(self.m).wrapping_mul(2).wrapping_add(sub));
        let [l1, l2, l3] = self.gains;
        Delayed { x: l1.neg_mul_add(w.x, v), y: l2.neg_mul_add(w.y, F4::splat(0.0)), theta: l3.neg_mul_add(w.theta, omega), omega }
    }

    /// The lanes' right-hand side at `s` with the past `d`.
    #[inline(always)]
    fn rates(&self, s: &Lanes, d: &Delayed) -> Lanes {
        let [l1, l2, l3] = self.gains;
        Lanes {
            x: d.omega.mul_add(s.y, l1.mul_add(s.x.left_neighbours(), d.x)),
            y: d.omega.neg_mul_add(s.x, l2.mul_add(s.y.left_neighbours(), d.y)),
            theta: l3.mul_add(s.theta.left_neighbours(), d.theta),
        }
    }

    /// The last stage's own past at `t − h̄`, times its gains.
    #[inline(always)]
    fn last_delayed(&self, rows: &Ring<F4>, piece: usize, sub: usize) -> F4 {
        self.last_gains.mul(*rows.at(piece.wrapping_sub(self.m).wrapping_mul(2).wrapping_add(sub)))
    }

    /// The last stage's injection `λn ⊙ r − lwd`, fed by `r` = ŵ_{n−1}
    /// (from a [`Feed`]), with `lwd` its gains times its state h̄ ago.
    #[inline(always)]
    fn last_injection(&self, r: F4, lwd: F4) -> F4 {
        self.last_gains.mul_sub(r, lwd)
    }
}

/// The lanes' integration, run ahead of the last stage.
struct LanePass {
    state: Lanes,
    /// The slope at the start of the next step.
    k1: Lanes,
    /// The stored past (half-step grid).
    rows: Ring<Lanes>,
    /// One [`Feed`] per step, for the last stage.
    feeds: Ring<Feed>,
    /// Steps where a lane's delayed input jumps, ascending, then a sentinel.
    jumps: Vec<usize>,
    /// The index in `jumps` of the next jump, and its step.
    next_jump: usize,
    next_jump_at: usize,
    /// The first step whose end the lanes could not reach (a non-finite
    /// state); `usize::MAX` while they can.
    blew_up: usize,
    /// Δ, Δ/2, Δ/6.
    steps: (f64, f64, f64),
    /// [`F4::lane_picker`] of the lane the last stage reads (n − 1).
    feed_lane: __m256i,
}

impl LanePass {
    /// Step `k` (steps come in order; every command it reads is stored).
    #[inline(always)]
    fn step(&mut self, wiring: &Wiring, u: &Ring<[Command; 3]>, k: usize) {
        let (dt, half_dt, sixth_dt) = self.steps;
        let (d_mid, d_end) = (wiring.delayed(u, &self.rows, k, 1), wiring.delayed(u, &self.rows, k, 2));
        let y = self.state;
        let t2 = y.plus(half_dt, &self.k1);
        let k2 = wiring.rates(&t2, &d_mid);
        let t3 = y.plus(half_dt, &k2);
        let k3 = wiring.rates(&t3, &d_mid);
        let t4 = y.plus(dt, &k3);
        let k4 = wiring.rates(&t4, &d_end);
        let next = y.rk4(sixth_dt, &self.k1, &k2, &k3, &k4);
        if !next.is_finite() {
            self.blew_up = k + 1;
            return;
        }
        *self.rows.at_mut(2 * k + 2) = next;
        // The next step's past at its start is this one's at its end,
        // except where a delayed input jumps (a lag reaching t = 0 reads the
        // command's left limit, zero, at this end and u(0) at the next
        // start); there the end slope is evaluated one-sided.
        let (k1_next, end_slope) = if self.next_jump_at == k + 1 {
            self.next_jump += 1;
            self.next_jump_at = self.jumps[self.next_jump];
            (wiring.rates(&next, &wiring.delayed(u, &self.rows, k + 1, 0)), wiring.rates(&next, &d_end))
        } else {
            let k1_next = wiring.rates(&next, &d_end);
            (k1_next, k1_next)
        };
        *self.rows.at_mut(2 * k + 1) = y.hermite_mid(&self.k1, &next, &end_slope, dt);
        let j = self.feed_lane;
        *self.feeds.at_mut(k) = Feed { mid1: t2.pose_of(j), mid2: t3.pose_of(j), trial: t4.pose_of(j), end: next.pose_of(j) };
        self.state = next;
        self.k1 = k1_next;
    }
}

/// The longest stretch of steps the lanes run ahead of the last stage.
const MAX_BLOCK: usize = 64;

/// [`run`]'s loop.
///
/// Neither the plant nor the first `n − 1` stages depend on the command
/// being computed: their inputs are delayed by at least `B = min(h, h̄)`
/// (in steps; `h` alone for n = 1). So the lanes run `B − 1` steps ahead of
/// the last stage and the law, which read what they need of the lanes from
/// a [`Feed`] per step; each iteration holds one step of each, independent
/// of each other, which the processor overlaps.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<L: LastStageLaw, R: Reference, O: Observer>(
    stage_law: &L,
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
    let third_dt = 2.0 * sixth_dt;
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
    let block = lags[..n].iter().copied().min().unwrap_or(delay).clamp(1, MAX_BLOCK);
    let wiring = Wiring { m, lags, gains: lane_gains.map(F4::from_array), last_gains: F4::from_pose(&chain.gains()[n - 1]) };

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
    let [x, y, theta] = lane_state.map(F4::from_array);
    let lanes0 = Lanes { x, y, theta };
    let last0 = F4::from_pose(&[w0[3 * n - 3], w0[3 * n - 2], w0[3 * n - 1]]);

    // The stored past (before t = 0: the state at 0, zero commands), deep
    // enough for the longest lag read while the lanes are a block ahead.
    let max_lag = delay.max(chain.max_lag());
    let span = max_lag + block + 3;
    let lane_rows = Ring::new(2 * span, lanes0);
    let mut last_rows = Ring::new(2 * span, last0);
    let mut u: Ring<[Command; 3]> = Ring::new(span, [[0.0; 2]; 3]);
    // Where a lane's delayed input reaches the jump at t = 0, or a jump of
    // the command where the law's target jumps (a followed robot's inputs).
    let Schedule { target_jumps, jumps, mut cubic } =
        Schedule::new(chain.derivative_jumps(), delay, chain.max_lag(), false, reference, (horizon, dt, grid.steps));
    let mut next_target_jump = 0;

    let mut refs = [RefPoint::default(); 2 * REF_BLOCK + 1];
    reference.sample(horizon, half_dt, &mut refs);
    let mut targets = PastTargets::new(refs[0], ahead);

    // The first slopes and u(0).
    let k1 = wiring.rates(&lanes0, &wiring.delayed(&u, &lane_rows, 0, 0));
    let mut pass = LanePass {
        state: lanes0,
        k1,
        rows: lane_rows,
        feeds: Ring::new(block, Feed { mid1: last0, mid2: last0, trial: last0, end: last0 }),
        next_jump_at: jumps[0],
        jumps,
        next_jump: 0,
        blew_up: usize::MAX,
        steps: (dt, half_dt, sixth_dt),
        feed_lane: F4::lane_picker(n - 1),
    };
    let mut w = last0;
    let mut u_i = stage_law.command(w, &refs[0]);
    let inj0 = wiring.last_injection(lanes0.pose_of(pass.feed_lane), wiring.last_delayed(&last_rows, 0, 0));
    let mut w_k1 = stage_law.slope(w, 0.0, &Slope::zero(), &refs[0], inj0).1;
    u.at_mut(0)[0] = u_i;

    // The observer's row: the plant's state, then ŵ1..ŵn.
    let mut row = [0.0; 3 + 3 * MAX_STAGES];
    // The lanes run `lead` steps ahead of the last stage: far enough that
    // a lanes step and a last-stage step in the same iteration are
    // independent (the processor overlaps them), near enough that every
    // input the lanes read is stored.
    let lead = block - 1;
    for k in 0..lead.min(grid.steps) {
        pass.step(&wiring, &u, k);
    }
    for i in 0..=grid.steps {
        if i + lead < grid.steps && pass.blew_up == usize::MAX {
            pass.step(&wiring, &u, i + lead);
        }

        let t = i as f64 * dt;
        {
            let now = pass.rows.at(2 * i);
            let (xs, ys, ths) = (now.x.to_array(), now.y.to_array(), now.theta.to_array());
            for j in 0..n {
                row[3 * j..3 * j + 3].copy_from_slice(&[xs[j], ys[j], ths[j]]);
            }
            let prediction = w.pose();
            row[3 * n..3 * n + 3].copy_from_slice(&prediction);
            let body = [xs[0], ys[0], ths[0]];
            let flow = observer.observe(&Sample {
                index: i,
                t,
                plant_state: &row[..3],
                body,
                measured: body,
                predictor_state: &row[3..3 + 3 * n],
                prediction,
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
        if i + 1 >= pass.blew_up {
            return Err(SimError::Diverged { time: t + dt });
        }

        // The last stage and the law over step i.
        let s = i % REF_BLOCK;
        if s == 0 && i > 0 {
            reference.sample(t + horizon, half_dt, &mut refs);
        }
        let (r_mid, r_end) = (&refs[2 * s + 1], &refs[2 * s + 2]);
        // Where the target jumps at the step's end, the step's own stages
        // take its left limit, and so do the end slope and command that
        // close the step (the next step starts from r_end).
        let target_jump = target_jumps[next_target_jump] == i + 1;
        next_target_jump += target_jump as usize;
        let r_left = if target_jump { reference.before(t + dt + horizon) } else { *r_end };
        let feed = pass.feeds.at(i);
        let (lwd_mid, lwd_end) = (wiring.last_delayed(&last_rows, i, 1), wiring.last_delayed(&last_rows, i, 2));
        let inj = |r: F4, lwd: F4| wiring.last_injection(r, lwd);
        let (_, k2, _) = stage_law.slope(w, half_dt, &w_k1, r_mid, inj(feed.mid1, lwd_mid));
        let (_, k3, _) = stage_law.slope(w, half_dt, &k2, r_mid, inj(feed.mid2, lwd_mid));
        let (_, k4, _) = stage_law.slope(w, dt, &k3, &r_left, inj(feed.trial, lwd_end));
        // The RK4 update as `P + Δ/6 k4`: the slope at the new state then
        // forms its errors from P, one multiply–add after k4. The command
        // at t_{i+1} comes with it. The last stage's input is that command
        // itself, with no lag, so its slope there has no one-sided value:
        // the next step's first slope closes this step, and the command's
        // left limit is the command.
        let p = k2.rate.add(k3.rate).mul_add(F4::splat(third_dt), w_k1.rate.mul_add(F4::splat(sixth_dt), w));
        let (w_next, k1_next, u_next) = stage_law.slope(p, sixth_dt, &k4, r_end, inj(feed.end, lwd_end));
        if !w_next.pose_finite() {
            return Err(SimError::Diverged { time: t + dt });
        }
        *last_rows.at_mut(2 * i + 2) = w_next;
        let (end_rate, u_end) = if target_jump {
            let (_, k1_left, u_left) = stage_law.slope(p, sixth_dt, &k4, &r_left, inj(feed.end, lwd_end));
            (k1_left.rate, u_left)
        } else {
            (k1_next.rate, u_next)
        };
        let mid = w.hermite_mid(w_k1.rate, w_next, end_rate, dt);
        *last_rows.at_mut(2 * i + 1) = mid;
        let interpolated = cubic.interpolates(i);
        let u_mid = if interpolated {
            let grid_u = |k: usize| u.at(k)[0];
            mid_command(grid_u(i - 2), grid_u(i - 1), grid_u(i), u_next)
        } else {
            stage_law.command(mid, r_mid)
        };
        let slots = u.at_mut(i);
        slots[1] = u_mid;
        slots[2] = u_end;
        u.at_mut(i + 1)[0] = u_next;
        if O::STEPS {
            // The plant's lane at the step's midpoint (its Hermite row).
            let m = pass.rows.at(2 * i + 1);
            let mid_body = [m.x.to_array()[0], m.y.to_array()[0], m.theta.to_array()[0]];
            observer.observe_step(i, &mid_body, u.at(i), interpolated);
        }

        w = w_next;
        w_k1 = k1_next;
        u_i = u_next;
        targets.record(i + 1, r_end);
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

    /// A run's rows and its result.
    type Outcome = (Rows, Result<(), SimError>);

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
        fn run_both(&self, stop_at: Option<usize>) -> Option<(Outcome, Outcome)> {
            let chain = SubpredictorChain::new(vec![self.gains; self.stages], self.initial, self.m).unwrap();
            let law = TrackingLaw::new([1.0, 5.0, 2.0], self.error, self.limits).unwrap();
            let grid = Grid { step: 1e-3, steps: self.steps, delay_steps: self.delay_steps, horizon_steps: self.stages * self.m };
            let pose = [0.7, -0.5, std::f64::consts::FRAC_PI_2];
            let reference = Lemniscate::PAPER;
            let mut lanes = Rows { stop_at, ..Rows::default() };
            let lanes_result = run(&law, &reference, &chain, &pose, grid, &mut lanes)?;
            let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &reference, law: &law };
            let mut general = Rows { stop_at, ..Rows::default() };
            let general_result = cl.run_portable(&Exact, &pose, grid, &mut general);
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
