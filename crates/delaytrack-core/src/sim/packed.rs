//! Runs of one structure side by side, one run per SIMD lane: the paper's
//! loop (the kinematic unicycle (5), measured exactly, the chain (10)–(12)
//! and the law (37)) for [`LANES`] runs at once that share the step, the
//! delays, the number of stages and the reference, and differ in anything
//! else a lane can hold: the law's and the chain's gains, the initial pose,
//! the initial prediction.
//!
//! It is the portable integrator ([`super::ClosedLoop::run_portable`]) with
//! every number widened to [`Lanes`]: the same RK4 stages, the same stored
//! past (grid points and Hermite midpoints), the same one-sided evaluations
//! where a delayed input jumps, the same interpolated midpoint commands, and
//! every operation the portable one's, written once per lane. Each lane is
//! therefore its run through the portable integrator *bit for bit* (tested),
//! whatever the other lanes hold. Where the portable code branches on a
//! value (the law's short series for `|e3| < 1/16`, `wrap_angle`'s fast path
//! for `|a| < 3`), the lanes take the common branch together and a lane off
//! it is computed alone by the same scalar function.
//!
//! The lanes are plain arrays: the loop is compiled once for AVX2 and FMA
//! (four doubles to a register) and once for any CPU, where the compiler
//! vectorises them for what the target has (SSE2's two doubles on any
//! x86-64, NEON's on an ARM computer such as a Turtlebot3's). No multiply–add
//! is fused (the portable integrator's roundings), so both builds give the
//! same numbers.
//!
//! A lane's run can end before the others (its observer stops it, or its
//! state blows up): it is then refilled with a copy of a lane still running,
//! so that a blown-up lane's NaNs do not send every step down the scalar
//! branches, and its observer ignores it from then on.

use super::{jump_schedule, CubicSteps, Grid, PastTargets, Store, Sub, REF_BLOCK};
use crate::control::{CommandLimits, ErrorDefinition};
use crate::error::SimError;
use crate::fastmath::{
    sin_cos, sin_cos_sinc_with, Unfused, C1, C2, C3, C4, C5, C6, INVPIO2, MEDIUM, PIO2_1, PIO2_1T, PIO4, S1, S2, S3, S4, S5, S6, SMALL,
    TINY, TOINT,
};
use crate::reference::{RefPoint, Reference};

#[cfg(target_arch = "x86_64")]
mod avx;
mod measured;

pub use measured::{NoisyLanes, PackedMeasurement};

use std::ops::{self, Add, Div, Mul, Neg};

/// Runs per group: two AVX registers of four doubles.
pub const LANES: usize = 8;

/// One number of each of [`LANES`] runs, and the lane-by-lane arithmetic
/// the packed loop is written in: IEEE operations, each lane rounded as the
/// scalar operation would round it (no fused multiply–add).
///
/// Two kinds: [`Lanes`], plain arrays, for any CPU, and on x86-64 one
/// register of AVX (`avx::Avx`, used only inside code compiled for AVX2).
/// A scalar operand is on the right (`a * 2.0`): IEEE addition and
/// multiplication commute exactly, so `x * a` rounds as `a * x`.
pub trait Pack:
    Copy
    + Default
    + Add<Output = Self>
    + ops::Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + ops::Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
{
    /// One flag per lane.
    type Mask: Copy;
    /// Whether the numbers are AVX registers, whose functions out of line
    /// are compiled for AVX2 (`PackedLoop::rates`).
    const AVX2: bool;
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    fn from_array(a: [f64; LANES]) -> Self;
    fn to_array(self) -> [f64; LANES];
    /// `|x|` (the sign bit cleared, as `f64::abs`).
    fn abs(self) -> Self;
    /// `⌊x⌋`, as `f64::floor`.
    fn floor(self) -> Self;
    /// `self < b`, false where either is NaN.
    fn lt(self, b: Self) -> Self::Mask;
    /// `self ≤ b`, false where either is NaN.
    fn le(self, b: Self) -> Self::Mask;
    /// Lane by lane, `m ? a : self`.
    fn pick(self, m: Self::Mask, a: Self) -> Self;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn not(m: Self::Mask) -> Self::Mask;
    /// Whether any flag is set.
    fn any(m: Self::Mask) -> bool;
    fn flags(m: Self::Mask) -> Mask;
    fn mask(f: Mask) -> Self::Mask;

    // The lane functions' branches off their common path, each compiled
    // once, out of line, for the CPU this kind runs on. Inlined into each
    // of the loop's law evaluations (seven, in each kind of lane) they
    // multiplied the loop's code, and its compile time, for branches that
    // a run that tracks seldom takes.
    /// `sin_cos_sinc_lanes` off its short series, out of line.
    fn sin_cos_sinc_long_apart(x: Self) -> (Self, Self, Self);
    /// `sin_cos_lanes` with a lane past π/4, out of line.
    fn sin_cos_far_apart(x: Self) -> (Self, Self);
    /// `wrap_lanes` with a lane at `|a| ≥ 3`, out of line.
    fn wrap_far_apart(a: Self) -> Self;

    /// Lane `l`'s number.
    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        self.to_array()[l]
    }

    /// `self.clamp(-limit, limit)` of `f64`, lane by lane (NaN stays NaN).
    #[inline(always)]
    fn clamp_sym(self, limit: f64) -> Self {
        let (lo, hi) = (Self::splat(-limit), Self::splat(limit));
        let x = self.pick(self.lt(lo), lo);
        x.pick(hi.lt(x), hi)
    }

    /// `if e > self { e } else { self }`: the larger, a NaN `e` passed over.
    #[inline(always)]
    fn max_of(self, e: Self) -> Self {
        self.pick(self.lt(e), e)
    }
}

/// One flag per lane, as plain booleans.
pub type Mask = [bool; LANES];

/// Whether any flag is set.
#[inline(always)]
pub fn any(m: Mask) -> bool {
    m.iter().any(|&b| b)
}

/// [`Pack`] as plain arrays: for any CPU (the compiler vectorises what it
/// can for the target).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    #[inline(always)]
    fn zip(self, b: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut o = self.0;
        for (v, b) in o.iter_mut().zip(b.0) {
            *v = f(*v, b);
        }
        Self(o)
    }

    #[inline(always)]
    fn test(self, b: Self, f: impl Fn(f64, f64) -> bool) -> Mask {
        let mut o = [false; LANES];
        for ((m, a), b) in o.iter_mut().zip(self.0).zip(b.0) {
            *m = f(a, b);
        }
        o
    }
}

macro_rules! lanes_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl ops::$tr for Lanes {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: Self) -> Self {
                self.zip(b, |a, b| a $op b)
            }
        }
        impl ops::$tr<f64> for Lanes {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: f64) -> Self {
                self.zip(Self::splat(b), |a, b| a $op b)
            }
        }
    };
}
lanes_op!(Add, add, +);
lanes_op!(Sub, sub, -);
lanes_op!(Mul, mul, *);
lanes_op!(Div, div, /);

impl Neg for Lanes {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self(self.0.map(|a| -a))
    }
}

impl Pack for Lanes {
    type Mask = Mask;
    const AVX2: bool = false;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self([x; LANES])
    }
    #[inline(always)]
    fn from_array(a: [f64; LANES]) -> Self {
        Self(a)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        self.0
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Self(self.0.map(f64::abs))
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Self(self.0.map(f64::floor))
    }
    #[inline(always)]
    fn lt(self, b: Self) -> Mask {
        self.test(b, |a, b| a < b)
    }
    #[inline(always)]
    fn le(self, b: Self) -> Mask {
        self.test(b, |a, b| a <= b)
    }
    #[inline(always)]
    fn pick(self, m: Mask, a: Self) -> Self {
        let mut o = self.0;
        for ((v, a), p) in o.iter_mut().zip(a.0).zip(m) {
            *v = if p { a } else { *v };
        }
        Self(o)
    }
    #[inline(always)]
    fn and(a: Mask, b: Mask) -> Mask {
        std::array::from_fn(|l| a[l] && b[l])
    }
    #[inline(always)]
    fn not(m: Mask) -> Mask {
        m.map(|b| !b)
    }
    #[inline(always)]
    fn any(m: Mask) -> bool {
        any(m)
    }
    #[inline(always)]
    fn flags(m: Mask) -> Mask {
        m
    }
    #[inline(always)]
    fn mask(f: Mask) -> Mask {
        f
    }
    #[inline(never)]
    fn sin_cos_sinc_long_apart(x: Self) -> (Self, Self, Self) {
        sin_cos_sinc_long(x)
    }
    #[inline(never)]
    fn sin_cos_far_apart(x: Self) -> (Self, Self) {
        sin_cos_far(x)
    }
    #[inline(never)]
    fn wrap_far_apart(a: Self) -> Self {
        wrap_far(a)
    }
}

/// `wrap_angle` of each lane, as its branches give it: the angle itself for
/// `|a| < 3`, one turn off for `π < |a| < 3π` (a continuous heading against
/// a wrapped one that has crossed ±π: common), and otherwise (a heading that
/// has spun many turns, in a run that is blowing up) its general formula.
#[inline(always)]
pub fn wrap_lanes<V: Pack>(a: V) -> V {
    if !V::any(V::not(a.abs().lt(V::splat(3.0)))) {
        return a;
    }
    V::wrap_far_apart(a)
}

/// [`wrap_lanes`] where a lane has `|a| ≥ 3` (out of line: [`Pack`]).
#[inline(always)]
fn wrap_far<V: Pack>(a: V) -> V {
    use std::f64::consts::{PI, TAU};
    let near = a.abs().lt(V::splat(3.0));
    let above = V::and(V::splat(PI).lt(a), a.lt(V::splat(3.0 * PI)));
    let below = V::and(a.lt(V::splat(-PI)), V::splat(-3.0 * PI).lt(a));
    let rest = V::and(V::and(V::not(near), V::not(above)), V::not(below));
    let wrapped = a.pick(above, a - TAU).pick(below, a + TAU);
    if V::any(rest) {
        return wrapped.pick(rest, wrap_general(a));
    }
    wrapped
}

/// `wrap_angle`'s general formula, `a − 2π ⌊(a + π)/2π⌋` into `(−π, π]`,
/// lane by lane, operation for operation (NaN and ±∞ give NaN, as there).
#[inline(always)]
fn wrap_general<V: Pack>(a: V) -> V {
    use std::f64::consts::{PI, TAU};
    let r = a - ((a + PI) / V::splat(TAU)).floor() * TAU;
    r.pick(r.le(V::splat(-PI)), r + TAU).pick(V::splat(PI).lt(r), r - TAU)
}

/// `(sin x, cos x, sin(x)/x)` of each lane, as the law's
/// `sin_cos_sinc_with::<Unfused>` gives them: its short series for
/// `|x| < 1/16`, fdlibm's kernels up to π/4, and beyond, `sin_cos`'s
/// reduction by π/2 ([`one_reduction`]); a lane that reduction does not take
/// (rare) sends every lane through the function itself, lane by lane.
#[inline(always)]
pub fn sin_cos_sinc_lanes<V: Pack>(x: V) -> (V, V, V) {
    if !V::any(V::not(x.abs().lt(V::splat(SMALL)))) {
        return series(x);
    }
    V::sin_cos_sinc_long_apart(x)
}

/// [`sin_cos_sinc_lanes`] where a lane is off the short series (out of
/// line: [`Pack`]).
#[inline(always)]
fn sin_cos_sinc_long<V: Pack>(x: V) -> (V, V, V) {
    let a = x.abs();
    let short = a.lt(V::splat(SMALL));
    // Off the series but within π/4: a large tracking error, early in a
    // run; beyond: a run turning away, or blowing up.
    let far = V::not(a.le(V::splat(PIO4)));
    let (s, c, q) = if !V::any(far) {
        kernels(x)
    } else if let Some(t) = reduced_sinc(x, far) {
        t
    } else {
        let (s, c, q) = sin_cos_sinc_apart(x.to_array());
        return (V::from_array(s), V::from_array(c), V::from_array(q));
    };
    let (ss, cs, qs) = series(x);
    (s.pick(short, ss), c.pick(short, cs), q.pick(short, qs))
}

/// [`sin_cos_sinc_lanes`] off the short series with a lane past π/4: every
/// lane through [`one_reduction`], a lane beyond π/4 taking the sine over
/// `x` for its sinc.
#[inline(always)]
fn reduced_sinc<V: Pack>(x: V, far: V::Mask) -> Option<(V, V, V)> {
    let r = one_reduction(x, far)?;
    let near = V::not(far);
    Some((r.sin.pick(near, r.sin_near), r.cos, (r.sin / x).pick(near, r.sinc_near)))
}

/// What [`one_reduction`] gives every lane: `sin_cos`'s reduced sine and
/// cosine, and the kernels' sine and sinc of a lane within π/4.
struct Reduced<V> {
    sin: V,
    cos: V,
    sin_near: V,
    sinc_near: V,
}

/// Every lane through one reduction by π/2 and one set of kernels, where a
/// lane is past π/4 (`far`). A lane within π/4 reduces to `n = 0`,
/// `y0 = x`, `y1 = 0`, where `k_cos(y0, y1)` is `kernels`' cosine operation
/// for operation and `k_sin`'s polynomial is `kernels`' too, from which
/// its sine and sinc are formed as there (`sin_near`, `sinc_near`); a lane
/// beyond takes `sin_cos`'s reduced sine and cosine. `None` when a lane
/// of `far` needs more than the reduction's first step takes (`|x|` beyond
/// the medium range or NaN, a nearest `n` off by one, only under directed
/// rounding, or `y0` small against `x`: `x` near a multiple of π/2, where
/// `sin_cos` takes 33 more bits of π/2), or when a lane within π/4 would
/// not reduce to `n = 0`.
#[inline(always)]
fn one_reduction<V: Pack>(x: V, far: V::Mask) -> Option<Reduced<V>> {
    let (f, y0, y1, first_step) = reduction(x);
    let whole_turn = f.abs().lt(V::splat(0.5));
    if V::any(V::and(far, V::not(first_step))) || V::any(V::and(V::not(far), V::not(whole_turn))) {
        return None;
    }
    let z = y0 * y0;
    let r = sin_poly(z);
    // Within π/4, `kernels`' sine and sinc (y0 = x); beyond, `k_sin(y0, y1)`.
    let (sin_near, sinc_near) = sin_sinc_within(y0, z, r);
    let s = k_sin_of(y0, y1, z, r);
    let c = k_cos_lanes(y0, y1);
    let (sin, cos) = quadrant(f, s, c);
    Some(Reduced { sin, cos, sin_near, sinc_near })
}

/// `sin_cos(x)` of each lane (`fastmath::sin_cos`, bit for bit): the
/// kernels up to π/4 (`x` and 1 below [`TINY`]), the reduction by π/2
/// beyond, and every lane through the function itself where a lane needs
/// what the reduction here does not take.
#[inline(always)]
pub fn sin_cos_lanes<V: Pack>(x: V) -> (V, V) {
    if V::any(V::not(x.abs().le(V::splat(PIO4)))) {
        return V::sin_cos_far_apart(x);
    }
    within_pio4(x)
}

/// `sin_cos(x)` of lanes within π/4: the kernels, `x` and 1 below [`TINY`].
#[inline(always)]
fn within_pio4<V: Pack>(x: V) -> (V, V) {
    let (s, c, _) = kernels(x);
    let tiny = x.abs().lt(V::splat(TINY));
    (s.pick(tiny, x), c.pick(tiny, V::splat(1.0)))
}

/// [`sin_cos_lanes`] where a lane is past π/4 (out of line: [`Pack`]):
/// every lane through [`one_reduction`], `x` and 1 below [`TINY`].
#[inline(always)]
fn sin_cos_far<V: Pack>(x: V) -> (V, V) {
    let far = V::not(x.abs().le(V::splat(PIO4)));
    let Some(r) = one_reduction(x, far) else {
        let (s, c) = sin_cos_apart(x.to_array());
        return (V::from_array(s), V::from_array(c));
    };
    let tiny = x.abs().lt(V::splat(TINY));
    (r.sin.pick(V::not(far), r.sin_near).pick(tiny, x), r.cos.pick(tiny, V::splat(1.0)))
}

/// `sin_cos`'s medium reduction `x = n·π/2 + (y0 + y1)`: `(n, y0, y1)`, and
/// the lanes its first step takes. `sin_cos` refines when y0's exponent is
/// more than 16 below x's, which implies |y0| < 2⁻¹⁶|x| (exact: a power of
/// two): a lane past that bound takes the first step alone, as there.
#[inline(always)]
fn reduction<V: Pack>(x: V) -> (V, V, V, V::Mask) {
    let a = x.abs();
    let f = x * INVPIO2 + TOINT - TOINT;
    let r = x - f * PIO2_1;
    let w = f * PIO2_1T;
    let y0 = r - w;
    let y1 = (r - y0) - w;
    let b = y0.abs();
    let first_step = V::and(V::and(a.lt(V::splat(MEDIUM)), b.le(V::splat(PIO4))), (a * (1.0 / 65_536.0)).le(b));
    (f, y0, y1, first_step)
}

/// `(sin x, cos x)` from the kernels `s`, `c` of the reduced argument, by
/// the quadrant of `n` (`f`): n mod 4 from `g = n − 4·round(n/4)` in
/// {−2, …, 2}, all exact.
#[inline(always)]
fn quadrant<V: Pack>(f: V, s: V, c: V) -> (V, V) {
    let g = f - (f * 0.25 + TOINT - TOINT) * 4.0;
    let q1 = V::and(V::splat(0.5).lt(g), g.lt(V::splat(1.5)));
    let q2 = V::splat(1.5).lt(g.abs());
    let q3 = V::and(V::splat(-1.5).lt(g), g.lt(V::splat(-0.5)));
    let sin = s.pick(q1, c).pick(q2, -s).pick(q3, -c);
    let cos = c.pick(q1, -s).pick(q2, -c).pick(q3, s);
    (sin, cos)
}

/// fdlibm's sine polynomial `r` of `z = x²` (`k_sin`'s and `k_sin_sinc`'s).
#[inline(always)]
fn sin_poly<V: Pack>(z: V) -> V {
    let w = z * z;
    z * (z * S4 + S3) + S2 + z * w * (z * S6 + S5)
}

/// `k_sin(x, y)` from `z = x²` and its polynomial `r`.
#[inline(always)]
fn k_sin_of<V: Pack>(x: V, y: V, z: V, r: V) -> V {
    let v = z * x;
    x - ((z * (y * 0.5 - v * r) - y) - v * S1)
}

/// `k_sin_sinc(x)`'s `(sin x, sin(x)/x)` from `z = x²` and its polynomial `r`.
#[inline(always)]
fn sin_sinc_within<V: Pack>(x: V, z: V, r: V) -> (V, V) {
    let q = z * r + S1;
    (x + z * x * q, z * q + 1.0)
}

/// fdlibm's `k_cos(x, y)`, `cos(x + y)` for `|x + y| ≤ π/4`, lane by lane.
#[inline(always)]
fn k_cos_lanes<V: Pack>(x: V, y: V) -> V {
    let z = x * x;
    let w = z * z;
    let r = z * (z * (z * C3 + C2) + C1) + w * w * (z * (z * C6 + C5) + C4);
    let hz = z * 0.5;
    let w = V::splat(1.0) - hz;
    w + (((V::splat(1.0) - w) - hz) + (z * r - x * y))
}

/// `sin_cos_sinc_with`'s short series (`|x| < 1/16`), lane by lane.
#[inline(always)]
fn series<V: Pack>(x: V) -> (V, V, V) {
    // The series of `sin_cos_sinc_with`, operation for operation (its
    // multiply–adds a multiply, then an add).
    let z = x * x;
    let z2 = z * z;
    let q = z2 * (z2 * (1.0 / 362_880.0) + (z * (-1.0 / 5040.0) + 1.0 / 120.0)) + (z * (-1.0 / 6.0) + 1.0);
    let c = z2 * (z2 * (1.0 / 40_320.0) + (z * (-1.0 / 720.0) + 1.0 / 24.0)) + (z * (-0.5) + 1.0);
    (x * q, c, q)
}

/// fdlibm's kernels `k_sin_sinc(x)` and `k_cos(x, 0)` (`|x| ≤ π/4`), lane
/// by lane, operation for operation.
#[inline(always)]
fn kernels<V: Pack>(x: V) -> (V, V, V) {
    let z = x * x;
    let (sin, sinc) = sin_sinc_within(x, z, sin_poly(z));
    // `k_cos(x, 0)`, operation for operation (its `x·y` is `x·0`).
    (sin, k_cos_lanes(x, V::splat(0.0)), sinc)
}

/// [`sin_cos_lanes`] lane by lane, for lanes its reduction does not take
/// (out of line: rare).
#[cold]
#[inline(never)]
fn sin_cos_apart(x: [f64; LANES]) -> ([f64; LANES], [f64; LANES]) {
    let (mut s, mut c) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        (s[l], c[l]) = sin_cos(x[l]);
    }
    (s, c)
}

/// [`sin_cos_sinc_lanes`] lane by lane, for lanes its reduction does not take.
#[cold]
#[inline(never)]
fn sin_cos_sinc_apart(x: [f64; LANES]) -> ([f64; LANES], [f64; LANES], [f64; LANES]) {
    let (mut s, mut c, mut q) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        (s[l], c[l], q[l]) = sin_cos_sinc_with::<Unfused>(x[l]);
    }
    (s, c, q)
}

/// The law (37) of each lane: the gains per lane, the error definition and
/// the limits shared. [`crate::control::TrackingLaw::command`], lane by
/// lane.
#[derive(Debug, Clone, Copy)]
pub struct PackedLaw {
    /// `(k1, k2, k3)`, each lane's own (1/s, rad/m², 1/s).
    pub gains: [Lanes; 3],
    pub error: ErrorDefinition,
    pub limits: CommandLimits,
}

impl PackedLaw {
    /// The command `(v, ω)` of each lane's body-frame state `body` against
    /// the shared virtual robot `r`.
    #[inline(always)]
    fn command<V: Pack>(&self, gains: &[V; 3], body: &[V; 3], r: &RefPoint) -> [V; 2] {
        let (xrd, yrd) = match self.error {
            ErrorDefinition::Paper => (V::splat(r.body_x), V::splat(r.body_y)),
            ErrorDefinition::RobotFrame => robot_frame(body[2], r),
        };
        let e = [xrd - body[0], yrd - body[1], wrap_lanes(V::splat(r.theta) - body[2])];
        let [k1, k2, k3] = *gains;
        let (_, cos_e3, sinc_e3) = sin_cos_sinc_lanes(e[2]);
        let v = cos_e3 * r.v + k1 * e[0];
        let w = (k2 * r.v * e[1]) * sinc_e3 + (k3 * e[2] + r.omega);
        if self.limits == CommandLimits::NONE {
            [v, w]
        } else {
            [v.clamp_sym(self.limits.linear), w.clamp_sym(self.limits.angular)]
        }
    }
}

/// The virtual robot's position in each lane's robot frame (the
/// robot-frame errors' `(xrd, yrd)`), through [`sin_cos_lanes`].
#[inline(always)]
fn robot_frame<V: Pack>(theta: V, r: &RefPoint) -> (V, V) {
    let (s, c) = sin_cos_lanes(theta);
    (c * r.x + s * r.y, -s * r.x + c * r.y)
}

/// The chain (10)–(12) of each lane: `gains[j]` stage j's `(λ1, λ2, λ3)`,
/// each lane's own; `steps_per_stage` the steps of h̄, shared.
#[derive(Debug, Clone)]
pub struct PackedChain {
    pub gains: Vec<[Lanes; 3]>,
    pub steps_per_stage: usize,
}

/// One grid row of every lane, handed to a [`PackedObserver`].
#[derive(Debug, Clone, Copy)]
pub struct PackedRow<'a, V> {
    pub index: usize,
    /// Time, s.
    pub t: f64,
    /// The true body-frame state ξr(t) (measured exactly).
    pub body: [V; 3],
    /// The stage states ŵ1..ŵn, three numbers a stage.
    pub stages: &'a [V],
    /// The command computed at t, `u(t)`.
    pub command: [V; 2],
    /// ξd(t), where the loop has it at hand (t ≥ h), as in
    /// [`super::Sample::reference`].
    pub reference: Option<&'a RefPoint>,
}

/// Receives every grid row of a group of packed runs.
pub trait PackedObserver {
    /// Takes one row; returns the lanes whose runs end after it.
    fn observe<V: Pack>(&mut self, row: &PackedRow<'_, V>) -> Mask;
    /// The runs of `lanes` blew up: their state stopped being finite at
    /// `time`, the end of the last observed row's step.
    fn blew_up(&mut self, lanes: Mask, time: f64);
}

/// The stored past of the lanes: `super::Store` with lanes for numbers,
/// read as `super::View` reads it.
impl<V: Pack> Store<V> {
    /// The delayed input `lag` steps back at the RK stage `sub` of step
    /// `piece` (`u_now` for no lag), as `super::View::input` reads it.
    #[inline(always)]
    fn input(&self, piece: usize, sub: Sub, lag: usize, u_now: [V; 2]) -> [V; 2] {
        if lag == 0 {
            return u_now;
        }
        self.u[piece.wrapping_sub(lag) & self.mask][sub as usize]
    }

    /// The stage states `lag` steps back, as `super::View::state` reads them.
    #[inline(always)]
    fn state(&self, piece: usize, sub: Sub, lag: usize) -> &[V] {
        self.w_row(piece.wrapping_sub(lag).wrapping_mul(2).wrapping_add(sub as usize))
    }

    /// Every stored number of lane `from` copied into the lanes of `to`
    /// (inlined, so that in AVX registers it compiles with the loop's CPU
    /// features: out of line, each lane operation was a call).
    #[inline(always)]
    fn copy_lane(&mut self, from: usize, to: V::Mask) {
        for v in self.w.iter_mut().chain(self.u.iter_mut().flatten().flatten()) {
            copy_lane(v, from, to);
        }
    }
}

/// Stage j's right-hand side (10)–(12) into `o`: its input `u`, its state
/// `w` now and `wd` h̄ ago, its gains `l`, and `prev` the stage before it
/// now (the measured ξr for the first).
#[inline(always)]
fn stage_rates<V: Pack>(u: [V; 2], w: &[V], wd: &[V], l: &[V; 3], prev: [V; 3], o: &mut [V]) {
    o[0] = u[0] + u[1] * w[1] + l[0] * (prev[0] - wd[0]);
    o[1] = -u[1] * w[0] + l[1] * (prev[1] - wd[1]);
    o[2] = u[1] + l[2] * (prev[2] - wd[2]);
}

/// Lane `from` of `v` copied into the lanes of `to`.
#[inline(always)]
fn copy_lane<V: Pack>(v: &mut V, from: usize, to: V::Mask) {
    *v = v.pick(to, V::splat(v.lane(from)));
}

/// The packed loop: law, chain and the shared reference.
pub struct PackedLoop<'a, R> {
    pub law: &'a PackedLaw,
    pub chain: &'a PackedChain,
    pub reference: &'a R,
}

/// What one evaluation of the right-hand side reads: the measurement, the
/// gains, the stored past and the plant's delay (steps), at RK stage `sub`
/// of step `piece`, of the state `y` (or `y + a·k`) against the reference
/// point `r`.
struct Eval<'a, V, Me> {
    meas: &'a Me,
    gains: &'a Gains<V>,
    store: &'a Store<V>,
    delay: usize,
    piece: usize,
    sub: Sub,
    y: &'a [V],
    /// With `AHEAD`, the state read is the RK stage's `y + a·k`.
    k: &'a [V],
    a: f64,
    r: &'a RefPoint,
}

/// The gains of law and chain as the loop's lanes.
struct Gains<V> {
    law: [V; 3],
    chain: Vec<[V; 3]>,
}

impl<R: Reference> PackedLoop<'_, R> {
    /// Runs every lane from its state `initial` (`[ξr | ŵ1 … ŵn]`, the
    /// portable integrator's starting state) over `grid` (a plant delay of
    /// at least one step, the chain spanning the horizon), handing every
    /// row to `observer`, until every lane's run has ended; the chain reads
    /// each lane's pose through `meas`.
    pub fn run<Me: PackedMeasurement, O: PackedObserver>(
        &self,
        meas: &mut Me,
        initial: &[Lanes],
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        let n = self.chain.gains.len();
        assert!(n > 0 && grid.delay_steps > 0 && initial.len() == 3 + 3 * n, "the packed loop's preconditions");
        assert_eq!(n * self.chain.steps_per_stage, grid.horizon_steps, "the chain spans the horizon");
        crate::rules::positive("grid.step", grid.step)?;
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.run_avx2(meas, initial, grid, observer) };
        }
        self.run_in::<Lanes, Me, O, 0>(meas, initial, grid, observer)
    }

    /// [`PackedLoop::run`] in plain arrays whatever the CPU: what the AVX
    /// registers are tested against.
    pub fn run_any_cpu<Me: PackedMeasurement, O: PackedObserver>(
        &self,
        meas: &mut Me,
        initial: &[Lanes],
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        crate::rules::positive("grid.step", grid.step)?;
        self.run_in::<Lanes, Me, O, 0>(meas, initial, grid, observer)
    }

    /// [`PackedLoop::run_in`] in AVX registers, compiled for AVX2 (no
    /// multiply–add is fused all the same).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2<Me: PackedMeasurement, O: PackedObserver>(
        &self,
        meas: &mut Me,
        initial: &[Lanes],
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        self.run_staged::<avx::Avx, Me, O>(meas, initial, grid, observer)
    }

    /// [`PackedLoop::run_in`] with the chain's length fixed when compiled
    /// for the common chains (one stage measured exactly: the stability
    /// map's; three, measured exactly or with noise: the paper's and its
    /// seed sweeps), so that the loops over the state unroll and their
    /// bounds checks go (one thread, the paper's runs at 1 ms: 1.28× the
    /// runs/s; its noisy runs on two threads: 1.05–1.10×); any length
    /// otherwise. Only in AVX registers and only these three: each fixed
    /// length is another whole copy of the loop to compile.
    #[inline(always)]
    fn run_staged<V: Pack, Me: PackedMeasurement, O: PackedObserver>(
        &self,
        meas: &mut Me,
        initial: &[Lanes],
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        match (Me::STEPWISE, self.chain.gains.len()) {
            (false, 1) => self.run_in::<V, Me, O, 1>(meas, initial, grid, observer),
            (_, 3) => self.run_in::<V, Me, O, 3>(meas, initial, grid, observer),
            _ => self.run_in::<V, Me, O, 0>(meas, initial, grid, observer),
        }
    }

    /// The right-hand side of every lane at one RK stage of step `piece`;
    /// returns the command computed from the stage's state.
    ///
    /// Out of line, compiled for the CPU the lanes run on. The loop
    /// evaluates it four or five times a step; inlined at each call, the
    /// paper's step was about 3,000 instructions of straight code, and it
    /// ran at 0.78–0.81 of the runs/s of the same loop calling it (one
    /// thread, the paper's runs at 1 ms, `RAYON_NUM_THREADS=1 taskset -c 1
    /// examples/batch_paper 16 0.001`, the two builds alternating four
    /// times), though it executed 10 % fewer instructions (940 M against
    /// 1,038 M for `batch_paper 8 0.001` under callgrind). The likely cause:
    /// a step's code inlined four times over no longer fits what the CPU
    /// keeps of its decoded instructions. The one-stage loop (the
    /// stability map's) is short enough to inline it: there the call took
    /// 2–6 % more time (`examples/map_batch`, alternating four times).
    ///
    /// With `AHEAD` the state evaluated is the RK stage's `y + a·k`, formed
    /// inside: one stage state fewer stored and read back a call (1.02×
    /// the runs/s, one thread, median of 20 alternations:
    /// `bench/ab_examples.py OLD NEW -- batch_paper 16 0.001`).
    #[inline(always)]
    fn rates<V: Pack, Me: PackedMeasurement, const N: usize, const AHEAD: bool>(&self, e: &Eval<'_, V, Me>, out: &mut [V]) -> [V; 2] {
        if N == 1 {
            return self.rates_inline::<V, Me, N, AHEAD>(e, out);
        }
        #[cfg(target_arch = "x86_64")]
        if V::AVX2 {
            // SAFETY: numbers in AVX registers are made and used only
            // inside `run_avx2`, entered after checking the CPU.
            return unsafe { self.rates_avx2::<V, Me, N, AHEAD>(e, out) };
        }
        self.rates_apart::<V, Me, N, AHEAD>(e, out)
    }

    /// [`Self::rates_inline`] out of line, for any CPU.
    #[inline(never)]
    fn rates_apart<V: Pack, Me: PackedMeasurement, const N: usize, const AHEAD: bool>(&self, e: &Eval<'_, V, Me>, out: &mut [V]) -> [V; 2] {
        self.rates_inline::<V, Me, N, AHEAD>(e, out)
    }

    /// [`Self::rates_inline`] out of line, compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rates_avx2<V: Pack, Me: PackedMeasurement, const N: usize, const AHEAD: bool>(
        &self,
        e: &Eval<'_, V, Me>,
        out: &mut [V],
    ) -> [V; 2] {
        self.rates_inline::<V, Me, N, AHEAD>(e, out)
    }

    /// [`Self::rates`]' body.
    #[inline(always)]
    fn rates_inline<V: Pack, Me: PackedMeasurement, const N: usize, const AHEAD: bool>(
        &self,
        e: &Eval<'_, V, Me>,
        out: &mut [V],
    ) -> [V; 2] {
        let &Eval { meas, gains, store, delay, piece, sub, y, k, a, r } = e;
        let n = stages::<N>(gains.chain.len());
        let (y, k, out, chain) = (&y[..3 + 3 * n], &k[..3 + 3 * n], &mut out[..3 + 3 * n], &gains.chain[..n]);
        // The state: `y`, or the RK stage's `y + a·k`, formed as it is read
        // (the portable integrator's `axpy`, the same operations) rather
        // than stored and read back.
        let at = |i: usize| if AHEAD { y[i] + k[i] * a } else { y[i] };
        let m = self.chain.steps_per_stage;
        let last = 3 * n;
        // The last stage's state, which the law reads and the chain's last
        // stage integrates: formed once for both.
        let w_last = [at(last), at(last + 1), at(last + 2)];
        let u_now = self.law.command(&gains.law, &w_last, r);
        // The plant (5), fed u(t − h).
        let u = store.input(piece, sub, delay, u_now);
        let x = [at(0), at(1), at(2)];
        out[0] = u[0] + u[1] * x[1];
        out[1] = -u[1] * x[0];
        out[2] = u[1];
        // The chain (10)–(12): stage j reads u(t − (n − 1 − j) h̄), its own
        // state h̄ ago and the stage before it now (the measured ξr for the
        // first).
        let delayed = &store.state(piece, sub, m)[..3 * n];
        let mut prev = meas.measure(piece, x);
        for (j, l) in chain.iter().enumerate() {
            let u = store.input(piece, sub, (n - 1 - j) * m, u_now);
            let w = if j + 1 == n { w_last } else { [at(3 + 3 * j), at(4 + 3 * j), at(5 + 3 * j)] };
            let wd = &delayed[3 * j..3 * j + 3];
            stage_rates(u, &w, wd, l, prev, &mut out[3 + 3 * j..6 + 3 * j]);
            prev = w;
        }
        u_now
    }

    /// The one-sided end slope of step `piece`'s first stage ([`Self::rates`]
    /// at `Sub::End` of the state `y` that ends it, into `out[3..6]`) where
    /// the measurement jumps at every step and no delayed input jumps at
    /// this step's end. There the state, its past, the reference, the
    /// command `u_now` and every delayed input are the numbers that the
    /// next step's first slope (`rates` at `Sub::Start` of step
    /// `piece + 1`, the same state) reads: a step's command at its end and
    /// at the next one's start are the law of one state, stored in two
    /// slots. So the later stages' end slopes are that first slope's, bit
    /// for bit, and only the first stage, which reads this step's
    /// measurement instead of the next one's, is evaluated again, by
    /// `rates`' own operations: a whole evaluation's law, plant and chain
    /// saved. (The plant's end slope is not needed: it serves the stages'
    /// Hermite midpoint.)
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn end_slope_stepwise<V: Pack, Me: PackedMeasurement, const N: usize>(
        &self,
        meas: &Me,
        gains: &Gains<V>,
        store: &Store<V>,
        piece: usize,
        y: &[V],
        u_now: [V; 2],
        out: &mut [V],
    ) {
        let n = stages::<N>(gains.chain.len());
        let m = self.chain.steps_per_stage;
        let u = store.input(piece, Sub::End, (n - 1) * m, u_now);
        let wd = &store.state(piece, Sub::End, m)[..3];
        let measured = meas.measure(piece, [y[0], y[1], y[2]]);
        stage_rates(u, &y[3..6], wd, &gains.chain[0], measured, &mut out[3..6]);
    }

    /// The loop of [`super::ClosedLoop`]'s portable integrator, every number
    /// a lane of each run.
    #[inline(always)]
    fn run_in<V: Pack, Me: PackedMeasurement, O: PackedObserver, const N: usize>(
        &self,
        meas: &mut Me,
        initial: &[Lanes],
        grid: Grid,
        observer: &mut O,
    ) -> Result<(), SimError> {
        let n = stages::<N>(self.chain.gains.len());
        let m = self.chain.steps_per_stage;
        let (p, q) = (3, 3 * n);
        let d = p + q;
        let dt = grid.step;
        let (half_dt, sixth_dt) = (0.5 * dt, dt / 6.0);
        let delay = grid.delay_steps;
        let ahead = grid.horizon_steps;
        let horizon = dt * ahead as f64;
        let to_v = |g: &[Lanes; 3]| g.map(|l| V::from_array(l.0));
        let gains = Gains { law: to_v(&self.law.gains), chain: self.chain.gains.iter().map(to_v).collect() };
        // The chain's largest lag and the steps at which its inputs reach
        // the command's jump at t = 0 (`SubpredictorChain::max_lag`,
        // `derivative_jumps`).
        let max_lag = m * (n - 1).max(1);
        let jumps = jump_schedule((1..n).map(|k| k * m).collect(), delay);
        let mut next_jump = 0;
        let mut cubic = CubicSteps::with_stepwise(&jumps, max_lag, Me::STEPWISE);

        let zero = V::splat(0.0);
        let [mut y, mut y_next, mut k1, mut k1_next, mut k2, mut k3, mut k4, mut d1] =
            std::array::from_fn::<Vec<V>, 8, _>(|_| vec![zero; d]);
        for (v, l) in y.iter_mut().zip(initial) {
            *v = V::from_array(l.0);
        }
        let mut store = Store::new(q, delay.max(max_lag) + 2, &y[p..]);
        // The right-hand side's inputs at RK stage `sub` of step `piece`.
        macro_rules! at {
            // The state `y` itself (`k` not read).
            ($piece:expr, $sub:expr, $y:expr, $r:expr) => {
                at!($piece, $sub, $y, 0.0, $y, $r)
            };
            // The RK stage's state `y + a·k`.
            ($piece:expr, $sub:expr, $y:expr, $a:expr, $k:expr, $r:expr) => {
                Eval { meas: &*meas, gains: &gains, store: &store, delay, piece: $piece, sub: $sub, y: $y, k: $k, a: $a, r: $r }
            };
        }

        let mut refs = [RefPoint::default(); 2 * REF_BLOCK + 1];
        self.reference.sample(horizon, half_dt, &mut refs);
        let mut targets = PastTargets::new(refs[0], ahead);

        let mut alive = [true; LANES];
        meas.draw(0);
        let mut u_i = self.rates::<V, Me, N, false>(&at!(0, Sub::Start, &y, &refs[0]), &mut k1);
        store.u_slots(0)[0] = u_i;
        for i in 0..=grid.steps {
            let t = i as f64 * dt;
            let row =
                PackedRow { index: i, t, body: [y[0], y[1], y[2]], stages: &y[p..], command: u_i, reference: targets.reference_at(i) };
            let ended = observer.observe(&row);
            if any(ended) && !end_lanes(&mut alive, ended, &mut store, meas, y.iter_mut().chain(&mut k1).chain(&mut u_i)) {
                return Ok(());
            }
            if i == grid.steps {
                break;
            }

            let s = i % REF_BLOCK;
            if s == 0 && i > 0 {
                self.reference.sample(t + horizon, half_dt, &mut refs);
            }
            let (r_mid, r_end) = (refs[2 * s + 1], refs[2 * s + 2]);
            self.rates::<V, Me, N, true>(&at!(i, Sub::Mid, &y, half_dt, &k1, &r_mid), &mut k2);
            self.rates::<V, Me, N, true>(&at!(i, Sub::Mid, &y, half_dt, &k2, &r_mid), &mut k3);
            self.rates::<V, Me, N, true>(&at!(i, Sub::End, &y, dt, &k3, &r_end), &mut k4);
            // The new state, its stages also the next grid row of the past;
            // a lane is finite while |x| < ∞ for all its numbers.
            let finite = {
                let inf = V::splat(f64::INFINITY);
                let mut finite = V::mask([true; LANES]);
                let row = &mut store.w_row_mut(2 * i + 2)[..q];
                let (y, k1, k2, k3, k4, y_next) = (&y[..d], &k1[..d], &k2[..d], &k3[..d], &k4[..d], &mut y_next[..d]);
                for k in 0..d {
                    let next = y[k] + (k1[k] + (k2[k] + k3[k]) * 2.0 + k4[k]) * sixth_dt;
                    finite = V::and(finite, next.abs().lt(inf));
                    y_next[k] = next;
                    if k >= p {
                        row[k - p] = next;
                    }
                }
                finite
            };
            if V::any(V::not(finite)) {
                let finite = V::flags(finite);
                let blown: Mask = std::array::from_fn(|l| alive[l] && !finite[l]);
                if any(blown) {
                    observer.blew_up(blown, t + dt);
                    let numbers = y.iter_mut().chain(&mut y_next).chain(&mut k1).chain(&mut u_i);
                    if !end_lanes(&mut alive, blown, &mut store, meas, numbers) {
                        return Ok(());
                    }
                }
            }

            // The next step's first slope and command; the end slope and
            // the command's left limit, one-sided where a delayed input
            // jumps or the measurement does; the Hermite midpoint of the
            // stages and the command there.
            meas.draw(i + 1);
            let u_next = self.rates::<V, Me, N, false>(&at!(i + 1, Sub::Start, &y_next, &r_end), &mut k1_next);
            store.u_slots(i + 1)[0] = u_next;
            let jump = jumps[next_jump] == i + 1;
            next_jump += jump as usize;
            // The end slope of the first stage and of the later ones: all
            // `d1` where an input jumps, the first stage's alone in `d1`
            // where only the measurement does (`end_slope_stepwise`).
            let (u_end, first_end, later_end) = if jump {
                let u_end = self.rates::<V, Me, N, false>(&at!(i, Sub::End, &y_next, &r_end), &mut d1);
                (u_end, &d1, &d1)
            } else if Me::STEPWISE {
                self.end_slope_stepwise::<V, Me, N>(meas, &gains, &store, i, &y_next, u_next, &mut d1);
                (u_next, &d1, &k1_next)
            } else {
                (u_next, &k1_next, &k1_next)
            };
            store.u_slots(i)[2] = u_end;
            {
                let row = &mut store.w_row_mut(2 * i + 1)[..q];
                let (y, k1, y_next) = (&y[..d], &k1[..d], &y_next[..d]);
                for k in 0..q {
                    let end = if k < 3 { first_end[p + k] } else { later_end[p + k] };
                    row[k] = hermite_lanes(y[p + k], k1[p + k], y_next[p + k], end, dt);
                }
            }
            let u_mid = if cubic.interpolates(i) {
                let u = |k: usize| store.u[k & store.mask][0];
                let (a, b, c) = (u(i - 2), u(i - 1), u(i));
                std::array::from_fn(|ch| mid_lanes(a[ch], b[ch], c[ch], u_next[ch]))
            } else {
                // The law at the Hermite midpoint (the chain's prediction
                // needs the stage states only).
                let w = store.w_row(2 * i + 1);
                self.law.command(&gains.law, &[w[q - 3], w[q - 2], w[q - 1]], &r_mid)
            };
            store.u_slots(i)[1] = u_mid;

            std::mem::swap(&mut y, &mut y_next);
            std::mem::swap(&mut k1, &mut k1_next);
            targets.record(i + 1, &r_end);
            u_i = u_next;
        }
        Ok(())
    }
}

/// The chain's length: `N`, or where `N` is 0, `any` (its length at run
/// time).
#[inline(always)]
fn stages<const N: usize>(any: usize) -> usize {
    if N > 0 {
        debug_assert_eq!(N, any, "the chain's length");
        N
    } else {
        any
    }
}

/// Ends the lanes of `ended` (`alive` updated) and refills every lane not
/// running, in `store`, in `meas` and in `numbers`, with a copy of one
/// still running; false if none runs on.
#[inline(always)]
fn end_lanes<'a, V: Pack + 'a>(
    alive: &mut Mask,
    ended: Mask,
    store: &mut Store<V>,
    meas: &mut impl PackedMeasurement,
    numbers: impl Iterator<Item = &'a mut V>,
) -> bool {
    for (a, e) in alive.iter_mut().zip(ended) {
        *a &= !e;
    }
    let Some(donor) = alive.iter().position(|&a| a) else {
        return false;
    };
    let dead = alive.map(|a| !a);
    meas.copy_lane(donor, dead);
    let dead = V::mask(dead);
    store.copy_lane(donor, dead);
    for v in numbers {
        copy_lane(v, donor, dead);
    }
    true
}

/// `history::hermite_mid`, lane by lane: the same sums.
#[inline(always)]
fn hermite_lanes<V: Pack>(y0: V, d0: V, y1: V, d1: V, dt: f64) -> V {
    (y0 + y1) * 0.5 + (d0 - d1) * (0.125 * dt)
}

/// `mid_command` of one channel, lane by lane: the same sums.
#[inline(always)]
fn mid_lanes<V: Pack>(a: V, b: V, c: V, d: V) -> V {
    (a - b * 5.0 + c * 15.0 + d * 5.0) * (1.0 / 16.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::wrap_angle;

    /// Lanes of `xs` (cycled) in both kinds of [`Pack`] this CPU runs.
    fn check_lanes(xs: &[f64], f: &dyn Fn(f64) -> [f64; 3], g: &dyn Fn([f64; LANES]) -> [[f64; LANES]; 3]) {
        for chunk in xs.chunks(LANES) {
            let x: [f64; LANES] = std::array::from_fn(|l| chunk[l % chunk.len()]);
            let got = g(x);
            for l in 0..LANES {
                let want = f(x[l]);
                for k in 0..3 {
                    assert_eq!(got[k][l].to_bits(), want[k].to_bits(), "x = {:e}, output {k}", x[l]);
                }
            }
        }
    }

    #[test]
    fn lanes_give_the_scalar_functions_bit_for_bit() {
        use std::f64::consts::{FRAC_PI_2, PI};
        // Dense over the series, the kernels and beyond, their edges, and
        // lanes that mix them.
        let mut xs: Vec<f64> = (-4000..=4000).map(|k| k as f64 * 1e-3 * 2.5).collect();
        for e in [SMALL, PIO4, 3.0, PI, 3.0 * PI, 0.0, 1e-9, TINY, MEDIUM] {
            for x in [e, -e, f64::from_bits(e.to_bits() + 1), f64::from_bits(e.to_bits().saturating_sub(1))] {
                xs.push(x);
            }
        }
        // Next to multiples of π/2, where the reduction refines (and, for
        // the nearest doubles, where it does not), and headings many turns
        // round (a run blowing up).
        for k in [1.0, 2.0, 3.0, 4.0, 7.0, 64.0, 1e5] {
            let x = k * FRAC_PI_2;
            for d in [0.0, 1e-12, -1e-12, 1e-5, -1e-5, 1e-3] {
                xs.extend([x + d, -(x + d)]);
            }
            xs.extend([f64::from_bits(x.to_bits() + 1), f64::from_bits(x.to_bits() - 1)]);
        }
        xs.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -20.0, 1e6, 123.456, -9876.5, 1e10, -1e300]);
        // The same numbers again, shuffled, so that lanes mix branches.
        let shuffled: Vec<f64> = (0..xs.len()).map(|k| xs[(k * 7919) % xs.len()]).collect();
        xs.extend(shuffled);
        let scalar = |x: f64| {
            let (s, c, q) = sin_cos_sinc_with::<Unfused>(x);
            [s, c, q]
        };
        let lanes = |x: [f64; LANES]| {
            let (s, c, q) = sin_cos_sinc_lanes(Lanes(x));
            [s.0, c.0, q.0]
        };
        check_lanes(&xs, &scalar, &lanes);
        let sin_cos_scalar = |x: f64| {
            let (s, c) = sin_cos(x);
            [s, c, 0.0]
        };
        let sin_cos_of_lanes = |x: [f64; LANES]| {
            let (s, c) = sin_cos_lanes(Lanes(x));
            [s.0, c.0, [0.0; LANES]]
        };
        check_lanes(&xs, &sin_cos_scalar, &sin_cos_of_lanes);
        let wrap = |x: f64| [wrap_angle(x), 0.0, 0.0];
        let wraps = |x: [f64; LANES]| [wrap_lanes(Lanes(x)).0, [0.0; LANES], [0.0; LANES]];
        check_lanes(&xs, &wrap, &wraps);
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA.
            unsafe { avx::check(&xs, &scalar, &sin_cos_scalar, &wrap, check_lanes) };
        }
    }
}
