//! Reference trajectories: the desired path, known in advance, and the
//! virtual robot (35) that moves along it.
//!
//! From a path `(xd, yd)(t)` with analytic derivatives the virtual robot's
//! heading and inputs follow (docs/numerics.md, "Reference and preview"):
//! `θd = atan2(ẏd, ẋd)`, `vd = √(ẋd² + ẏd²)`, `ωd = (ẋd ÿd − ẏd ẍd)/(ẋd² + ẏd²)`.

use std::sync::Arc;

use crate::model::Pose;

mod followed;
mod joined;
mod samples;
mod waypoints;

pub use followed::{Followed, Recording};
pub use joined::Joined;
pub use samples::{Samples, MAX_FILE_SPEED, MIN_FILE_ROWS};
pub use waypoints::{WaypointOptions, Waypoints};

/// The virtual robot at one instant: pose (m, m, rad), heading's cosine and
/// sine, its body-frame position (4), and inputs (m/s, rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefPoint {
    pub x: f64,
    pub y: f64,
    /// `θd`, in `(−π, π]`.
    pub theta: f64,
    pub cos_theta: f64,
    pub sin_theta: f64,
    /// `xrd = cos θd xd + sin θd yd`, the body-frame position (4) that the
    /// paper's error (34) compares with, m.
    pub body_x: f64,
    /// `yrd = −sin θd xd + cos θd yd`, m.
    pub body_y: f64,
    pub v: f64,
    pub omega: f64,
}

impl RefPoint {
    /// The virtual robot from a path point and its first two derivatives.
    ///
    /// Where the path stops (`ẋd = ẏd = 0`) the heading is undefined; the
    /// point is then taken as heading 0 with zero inputs.
    #[inline]
    pub fn from_path(x: f64, y: f64, dx: f64, dy: f64, ddx: f64, ddy: f64) -> Self {
        let speed_sq = dx * dx + dy * dy;
        if speed_sq == 0.0 {
            return Self::with_heading(x, y, 0.0, 1.0, 0.0, 0.0, 0.0);
        }
        let v = speed_sq.sqrt();
        let omega = (dx * ddy - dy * ddx) / speed_sq;
        Self::with_heading(x, y, heading(dy, dx), dx / v, dy / v, v, omega)
    }

    /// The virtual robot of a path point and its first three derivatives
    /// (`[p, ṗ, p̈, p⃛]`, each `[x, y]`) by the flatness map. Where the path
    /// is at rest (`ṗ = 0`) the heading is the direction it moves off in,
    /// that of the first non-zero derivative (`p̈`, else `p⃛`; else 0), and
    /// `ωd = 0`: no division by a zero speed.
    #[inline]
    pub fn from_jet(j: [[f64; 2]; 4]) -> Self {
        let [p, d1, d2, d3] = j;
        let speed_sq = d1[0] * d1[0] + d1[1] * d1[1];
        // Rest, to within rounding of the derivative's size.
        let scale = d2[0].hypot(d2[1]) + d3[0].hypot(d3[1]);
        if speed_sq > (1e-12 * scale).powi(2) && speed_sq > 0.0 {
            return Self::from_path(p[0], p[1], d1[0], d1[1], d2[0], d2[1]);
        }
        let dir = if d2 != [0.0; 2] { d2 } else { d3 };
        let norm = dir[0].hypot(dir[1]);
        if norm == 0.0 {
            return Self::with_heading(p[0], p[1], 0.0, 1.0, 0.0, 0.0, 0.0);
        }
        Self::with_heading(p[0], p[1], heading(dir[1], dir[0]), dir[0] / norm, dir[1] / norm, speed_sq.sqrt(), 0.0)
    }

    /// The virtual robot at `(x, y)` heading `theta` (with its cosine and
    /// sine) at speeds `(v, omega)`.
    #[inline(always)]
    pub fn with_heading(x: f64, y: f64, theta: f64, cos_theta: f64, sin_theta: f64, v: f64, omega: f64) -> Self {
        Self { x, y, theta, cos_theta, sin_theta, body_x: cos_theta * x + sin_theta * y, body_y: -sin_theta * x + cos_theta * y, v, omega }
    }

    /// The squared distance (m²) from the robot, given by its body-frame
    /// state `body` (4), to this point, without going back to the world
    /// frame: `p − pd = R(θ)(ξ − R(θd − θ) (xrd, yrd))`, and a rotation keeps
    /// lengths. The angle between the two headings is mostly small, where
    /// its sine and cosine are short series.
    #[inline(always)]
    pub fn distance_sq(&self, body: &Pose) -> f64 {
        let e = crate::model::wrap_angle(self.theta - body[2]);
        let (s, c, _) = crate::fastmath::sin_cos_sinc_with::<crate::fastmath::Unfused>(e);
        let dx = body[0] - (c * self.body_x - s * self.body_y);
        let dy = body[1] - (s * self.body_x + c * self.body_y);
        dx * dx + dy * dy
    }
}

/// The heading of the direction `(dx, dy)`, in `(−π, π]` as doubles:
/// `atan2`, whose result may round to `−π` itself (for a direction just
/// below the negative x axis), which is taken as `π`.
#[inline]
pub(crate) fn heading(dy: f64, dx: f64) -> f64 {
    let th = crate::fastmath::atan2(dy, dx);
    if th <= -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        th
    }
}

/// Points per chunk of [`sample_spline`] (at most [`crate::spline::BULK`]).
const FLAT_CHUNK: usize = 32;

/// Fills `out` with the virtual robot on `curve` at the parameters and
/// rates `param(k)` gives (`(u, u̇)`, `u̇ ≥ 0`: the velocity is `d1·u̇` with
/// `d1` the curve's tangent in `u`), or `special(k)`'s own point where
/// `param` returns `None` or the speed is at most `min_speed` (m/s; a
/// rest, say; negative: never). The flatness map (35):
/// `θd = atan2(d1)`, `vd = |d1| u̇`, `ωd = (d1 × d2)/|d1|² · u̇`. In chunks of
/// passes, as in [`Lemniscate::sample`]: the parameters, one after
/// another; the curve's points, a piece's run of them at once
/// ([`crate::spline::PlanarSpline::jets2`]); then, each pass independent
/// from point to point (so the compiler evaluates several per instruction),
/// the unit tangents, speeds, turn rates and body-frame positions, and the
/// turn from the point before, `asin(cross)`; then the headings, a running
/// sum of the turns, or computed afresh where a turn is not small.
///
/// On x86-64 CPUs with AVX2 and FMA the same code is compiled for them.
#[inline]
pub(crate) fn sample_spline(
    out: &mut [RefPoint],
    curve: &crate::spline::PlanarSpline,
    param: impl FnMut(usize) -> Option<(f64, f64)>,
    min_speed: f64,
    special: impl Fn(usize) -> RefPoint,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA (just checked).
        return unsafe { sample_spline_avx2(out, curve, param, min_speed, special) };
    }
    sample_spline_points(out, curve, param, min_speed, special)
}

/// [`sample_spline`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sample_spline_avx2(
    out: &mut [RefPoint],
    curve: &crate::spline::PlanarSpline,
    param: impl FnMut(usize) -> Option<(f64, f64)>,
    min_speed: f64,
    special: impl Fn(usize) -> RefPoint,
) {
    sample_spline_points(out, curve, param, min_speed, special)
}

/// [`sample_spline`]'s passes.
#[inline(always)]
fn sample_spline_points(
    out: &mut [RefPoint],
    curve: &crate::spline::PlanarSpline,
    mut param: impl FnMut(usize) -> Option<(f64, f64)>,
    min_speed: f64,
    special: impl Fn(usize) -> RefPoint,
) {
    use crate::fastmath::{asin_small, ASIN_SMALL_MAX};
    use crate::spline::BULK;
    use std::f64::consts::{PI, TAU};
    let mut jets = [[0.0f64; BULK]; 6];
    let (mut u, mut rate) = ([0.0f64; FLAT_CHUNK], [0.0f64; FLAT_CHUNK]);
    let mut plain = [true; FLAT_CHUNK];
    let [mut c, mut s, mut v, mut omega, mut bx, mut by, mut turn] = [[0.0f64; FLAT_CHUNK]; 7];
    let mut small = [false; FLAT_CHUNK];
    let mut hint = 0;
    // The point before the chunk's first: heading, cosine, sine (none at first).
    let mut prev: Option<(f64, f64, f64)> = None;
    for (ci, chunk) in out.chunks_mut(FLAT_CHUNK).enumerate() {
        let len = chunk.len();
        let base = ci * FLAT_CHUNK;
        for k in 0..len {
            match param(base + k) {
                Some((uk, rk)) => (u[k], rate[k], plain[k]) = (uk, rk, true),
                // Any value will do (the point is not used); the one before
                // keeps a piece's run together.
                None => (u[k], rate[k], plain[k]) = (if k > 0 { u[k - 1] } else { curve.domain().0 }, 0.0, false),
            }
        }
        curve.jets2(&u[..len], &mut hint, &mut jets);
        let [px, py, d1x, d1y, d2x, d2y] = &jets;
        for k in 0..len {
            let q = d1x[k] * d1x[k] + d1y[k] * d1y[k];
            let inv = 1.0 / q.sqrt();
            let (ck, sk) = (d1x[k] * inv, d1y[k] * inv);
            (c[k], s[k], v[k]) = (ck, sk, q * inv * rate[k]);
            omega[k] = (d1x[k] * d2y[k] - d1y[k] * d2x[k]) * (inv * inv) * rate[k];
            (bx[k], by[k]) = (ck * px[k] + sk * py[k], -sk * px[k] + ck * py[k]);
            plain[k] &= v[k] > min_speed;
        }
        let (c0, s0) = prev.map_or((1.0, 0.0), |(_, c, s)| (c, s));
        for k in 0..len {
            let (pc, ps) = if k == 0 { (c0, s0) } else { (c[k - 1], s[k - 1]) };
            let cross = pc * s[k] - ps * c[k];
            small[k] = (pc * c[k] + ps * s[k] > 0.0) & (cross.abs() <= ASIN_SMALL_MAX);
            turn[k] = asin_small(cross);
        }
        for (k, o) in chunk.iter_mut().enumerate() {
            if !plain[k] {
                *o = special(base + k);
                // Its tangent is not the one the pass above took: the next
                // heading is computed afresh.
                if k + 1 < len {
                    small[k + 1] = false;
                }
            } else {
                let theta = match prev {
                    Some((th, _, _)) if small[k] => {
                        let t = th + turn[k];
                        if t > PI {
                            t - TAU
                        } else if t <= -PI {
                            t + TAU
                        } else {
                            t
                        }
                    }
                    _ => heading(s[k], c[k]),
                };
                *o = RefPoint {
                    x: px[k],
                    y: py[k],
                    theta,
                    cos_theta: c[k],
                    sin_theta: s[k],
                    body_x: bx[k],
                    body_y: by[k],
                    v: v[k],
                    omega: omega[k],
                };
            }
            prev = Some((o.theta, o.cos_theta, o.sin_theta));
        }
    }
}

/// An angle already in `[−π, π]` as a heading in `(−π, π]`.
#[inline]
fn heading_of_angle(a: f64) -> f64 {
    if a <= -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        a
    }
}

/// A desired trajectory, a function of time only.
pub trait Reference {
    /// The virtual robot at time `t` (s).
    fn at(&self, t: f64) -> RefPoint;

    /// The virtual robot at `t0 + k·dt` (s) for `k = 0..out.len()`: the
    /// points of [`Reference::at`], to within rounding. The simulator asks
    /// for its references in such blocks, so a path may override this with
    /// something cheaper than one [`Reference::at`] per point.
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.at(t0 + k as f64 * dt);
        }
    }

    /// The path's position, velocity and acceleration at `t`: `[p, ṗ, p̈]`,
    /// each `[x, y]` (m, m/s, m/s²).
    fn jet(&self, t: f64) -> [[f64; 2]; 3];

    /// The times (s, ascending) about which the virtual robot's inputs may
    /// kink (a first or second derivative jumps), so that the continuous
    /// loop does not interpolate its commands across them; `None`: anywhere
    /// (the loop then evaluates the law at every step's midpoint). None for
    /// a path given as a smooth function of time; a robot's recorded run
    /// ([`Followed`]) kinks where that robot's commands do.
    fn input_kinks(&self) -> Option<&[f64]> {
        Some(&[])
    }

    /// The times (s, ascending) at which the virtual robot's inputs jump;
    /// none for a path given as a function of time.
    fn input_jumps(&self) -> &[f64] {
        &[]
    }

    /// The virtual robot just before `t`: its left limit where its inputs
    /// jump at `t` ([`Reference::input_jumps`]), elsewhere [`Reference::at`].
    fn before(&self, t: f64) -> RefPoint {
        self.at(t)
    }
}

/// The lemniscate of the paper (§V): `xd = A cos(pt)`, `yd = B sin(2pt)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lemniscate {
    /// Half-width along x, m.
    pub a: f64,
    /// Half-height along y, m.
    pub b: f64,
    /// Angular frequency, rad/s (one lap takes 2π/p s).
    pub p: f64,
}

impl Lemniscate {
    /// The paper's path: A = 0.7 m, B = 0.4 m, p = π/20 rad/s.
    pub const PAPER: Self = Self { a: 0.7, b: 0.4, p: std::f64::consts::PI / 20.0 };
}

impl Reference for Lemniscate {
    #[inline]
    fn at(&self, t: f64) -> RefPoint {
        let (s1, c1) = crate::fastmath::sin_cos(self.p * t);
        // Double angle: one sin_cos for both frequencies.
        let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
        let p = self.p;
        RefPoint::from_path(
            self.a * c1,
            self.b * s2,
            -self.a * p * s1,
            2.0 * self.b * p * c2,
            -self.a * p * p * c1,
            -4.0 * self.b * p * p * s2,
        )
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        let (s1, c1) = crate::fastmath::sin_cos(self.p * t);
        let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
        let p = self.p;
        [[self.a * c1, self.b * s2], [-self.a * p * s1, 2.0 * self.b * p * c2], [-self.a * p * p * c1, -4.0 * self.b * p * p * s2]]
    }

    /// The same points as [`Lemniscate::at`] without a sine or an arctangent
    /// per point: `(sin pt, cos pt)` advances by a rotation, and the heading
    /// by the angle between successive unit tangents, `asin(cross)`, a small
    /// angle whose series is short. Where the turn per point is not small,
    /// or the path stops, the heading is computed afresh.
    ///
    /// On x86-64 CPUs with AVX2 and FMA the same code is compiled for them
    /// (four points per instruction; no fused multiply–adds, so the points
    /// are the same to the bit).
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA (just checked).
            return unsafe { self.sample_avx2(t0, dt, out) };
        }
        self.sample_points(t0, dt, out)
    }
}

/// Points per chunk of [`Lemniscate::sample_points`] (a multiple of
/// [`PHASE_CHAINS`]).
const CHUNK: usize = 32;

/// Independent phase rotations in [`Lemniscate::sample_points`]: point
/// `k` advances from point `k − PHASE_CHAINS`.
const PHASE_CHAINS: usize = 4;

impl Lemniscate {
    /// [`Reference::sample`] compiled for AVX2 and FMA.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sample_avx2(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        self.sample_points(t0, dt, out)
    }

    /// [`Reference::sample`]'s points, in chunks of four passes, three of
    /// them independent from point to point (so the compiler evaluates
    /// several points per instruction, square roots and divisions included):
    ///
    /// 1. the phases `(sin pt, cos pt)`: [`PHASE_CHAINS`] interleaved
    ///    rotations by `PHASE_CHAINS·p·dt`, each started exactly at the
    ///    block's start, so rounding drifts over `len/PHASE_CHAINS` rotations
    ///    at most (a test bounds it);
    /// 2. each point's position, unit tangent, speed, turn rate (35) and
    ///    body-frame position (4);
    /// 3. the turn from the point before, the arcsine of the cross product of
    ///    the two unit tangents, and whether every turn in the chunk is small
    ///    and the path moves throughout;
    /// 4. the headings, a running sum of the turns (the recurrence), written
    ///    out with the rest; or, in a chunk with a stop or a large turn, each
    ///    point on its own as in [`Lemniscate::at`].
    #[inline(always)]
    fn sample_points(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        use crate::fastmath::{asin_small, sin_cos, ASIN_SMALL_MAX};
        use std::f64::consts::{PI, TAU};
        let Some((first, rest)) = out.split_first_mut() else { return };
        *first = self.at(t0);
        let (a, b, p) = (self.a, self.b, self.p);
        // The path's coefficients, once: x = A c1, y = B s2, and so on.
        let (ap, bp2, app, bpp4) = (a * p, 2.0 * b * p, a * p * p, 4.0 * b * p * p);
        let (sd, cd) = sin_cos(PHASE_CHAINS as f64 * p * dt);
        // The phases of the next PHASE_CHAINS points.
        let (mut ps, mut pc) = ([0.0f64; PHASE_CHAINS], [0.0f64; PHASE_CHAINS]);
        for l in 0..PHASE_CHAINS {
            (ps[l], pc[l]) = sin_cos(p * (t0 + (l + 1) as f64 * dt));
        }
        let [mut sin1, mut cos1, mut x, mut y, mut v, mut omega, mut speed_sq, mut body_x, mut body_y, mut turn] = [[0.0f64; CHUNK]; 10];
        // The unit tangents, slot 0 the point before the chunk's.
        let (mut c, mut s) = ([0.0f64; CHUNK + 1], [0.0f64; CHUNK + 1]);
        (c[0], s[0]) = (first.cos_theta, first.sin_theta);
        // The heading of the point before, and whether it moved.
        let (mut theta, mut moving) = (first.theta, first.v != 0.0);
        for chunk in rest.chunks_mut(CHUNK) {
            let len = chunk.len();
            // 1. Only the last chunk may be short; a group past its end is
            // computed and not used.
            for g in 0..len.div_ceil(PHASE_CHAINS) {
                for l in 0..PHASE_CHAINS {
                    (sin1[PHASE_CHAINS * g + l], cos1[PHASE_CHAINS * g + l]) = (ps[l], pc[l]);
                    (ps[l], pc[l]) = (ps[l] * cd + pc[l] * sd, pc[l] * cd - ps[l] * sd);
                }
            }
            // 2.
            for k in 0..len {
                let (s1, c1) = (sin1[k], cos1[k]);
                let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
                let (dx, dy) = (-ap * s1, bp2 * c2);
                let (ddx, ddy) = (-app * c1, -bpp4 * s2);
                let q = dx * dx + dy * dy;
                let speed = q.sqrt();
                // One division for the three quotients by v and v² (at a
                // stop these are not finite, and not used).
                let inv = 1.0 / speed;
                let (xk, yk, ck, sk) = (a * c1, b * s2, dx * inv, dy * inv);
                (x[k], y[k], c[k + 1], s[k + 1], v[k], speed_sq[k]) = (xk, yk, ck, sk, speed, q);
                omega[k] = (dx * ddy - dy * ddx) * (inv * inv);
                (body_x[k], body_y[k]) = (ck * xk + sk * yk, -sk * xk + ck * yk);
            }
            // 3. (`&`, not `&&`: no branch per point.)
            let mut ordinary = moving;
            for k in 0..len {
                let cross = c[k] * s[k + 1] - s[k] * c[k + 1];
                let dot = c[k] * c[k + 1] + s[k] * s[k + 1];
                ordinary &= (dot > 0.0) & (cross.abs() <= ASIN_SMALL_MAX) & (speed_sq[k] != 0.0);
                turn[k] = asin_small(cross);
            }
            // 4.
            if ordinary {
                for (k, o) in chunk.iter_mut().enumerate() {
                    let th = theta + turn[k];
                    theta = if th > PI {
                        th - TAU
                    } else if th <= -PI {
                        th + TAU
                    } else {
                        th
                    };
                    *o = RefPoint {
                        x: x[k],
                        y: y[k],
                        theta,
                        cos_theta: c[k + 1],
                        sin_theta: s[k + 1],
                        body_x: body_x[k],
                        body_y: body_y[k],
                        v: v[k],
                        omega: omega[k],
                    };
                }
            } else {
                for (k, o) in chunk.iter_mut().enumerate() {
                    let small_turn = c[k] * c[k + 1] + s[k] * s[k + 1] > 0.0 && (c[k] * s[k + 1] - s[k] * c[k + 1]).abs() <= ASIN_SMALL_MAX;
                    *o = if speed_sq[k] == 0.0 || !moving {
                        // A stop (or a path through one) has no heading to advance.
                        let (s1, c1) = (sin1[k], cos1[k]);
                        let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
                        RefPoint::from_path(x[k], y[k], -ap * s1, bp2 * c2, -app * c1, -bpp4 * s2)
                    } else {
                        let th = if small_turn { crate::model::wrap_angle(theta + turn[k]) } else { heading(s[k + 1], c[k + 1]) };
                        RefPoint::with_heading(x[k], y[k], th, c[k + 1], s[k + 1], v[k], omega[k])
                    };
                    (theta, moving) = (o.theta, o.v != 0.0);
                }
            }
            (c[0], s[0]) = (c[len], s[len]);
        }
    }
}

/// A circle driven at a constant rate: the point at `t` is
/// `(cx + R cos(rate·t + phase), cy + R sin(rate·t + phase))`, driven
/// forward, so that `vd = R·|rate|`, `ωd = rate` and `θd` is the direction
/// of motion (counter-clockwise for `rate > 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre `(cx, cy)`, m.
    pub center: [f64; 2],
    /// Radius R, m, > 0.
    pub radius: f64,
    /// Angular rate, rad/s, ≠ 0.
    pub rate: f64,
    /// Angle of the starting point, rad.
    pub phase: f64,
}

impl Reference for Circle {
    #[inline]
    fn at(&self, t: f64) -> RefPoint {
        let (s, c) = crate::fastmath::sin_cos(self.rate * t + self.phase);
        let (r, w) = (self.radius, self.rate);
        RefPoint::from_path(self.center[0] + r * c, self.center[1] + r * s, -r * w * s, r * w * c, -r * w * w * c, -r * w * w * s)
    }

    /// The points of [`Circle::at`] without a sine or an `atan2` per point:
    /// the phase's `(sin, cos)` advances by a rotation (`PHASE_CHAINS`
    /// interleaved ones, each started exactly at the block's start, as the
    /// lemniscate's), the heading is the phase plus a quarter turn (forward
    /// along the circle), and its cosine and sine are the phase's.
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        use crate::fastmath::sin_cos;
        use std::f64::consts::FRAC_PI_2;
        let (r, w) = (self.radius, self.rate);
        let turn = if w > 0.0 { FRAC_PI_2 } else { -FRAC_PI_2 };
        let (sign, v) = (w.signum(), r * w.abs());
        let (sd, cd) = sin_cos(PHASE_CHAINS as f64 * w * dt);
        let (mut ps, mut pc) = ([0.0f64; PHASE_CHAINS], [0.0f64; PHASE_CHAINS]);
        for l in 0..PHASE_CHAINS {
            (ps[l], pc[l]) = sin_cos(w * (t0 + l as f64 * dt) + self.phase);
        }
        for (g, group) in out.chunks_mut(PHASE_CHAINS).enumerate() {
            for (l, o) in group.iter_mut().enumerate() {
                let (s, c) = (ps[l], pc[l]);
                let phase = w * (t0 + (PHASE_CHAINS * g + l) as f64 * dt) + self.phase;
                let theta = heading_of_angle(crate::model::wrap_angle(phase + turn));
                *o = RefPoint::with_heading(self.center[0] + r * c, self.center[1] + r * s, theta, -sign * s, sign * c, v, w);
                (ps[l], pc[l]) = (s * cd + c * sd, c * cd - s * sd);
            }
        }
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        let (s, c) = crate::fastmath::sin_cos(self.rate * t + self.phase);
        let (r, w) = (self.radius, self.rate);
        [[self.center[0] + r * c, self.center[1] + r * s], [-r * w * s, r * w * c], [-r * w * w * c, -r * w * w * s]]
    }
}

/// The desired path of a scenario (`[reference]`): one of the paths above,
/// as a value (the ones that hold data share it: a clone is cheap).
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceSpec {
    Lemniscate(Lemniscate),
    Circle(Circle),
    Waypoints(Arc<Waypoints>),
    /// Timed samples: the `file` and `samples` kinds.
    Samples(Arc<Samples>),
    /// A path handed over to another while a tracker runs.
    Joined(Arc<Joined>),
}

impl ReferenceSpec {
    /// One lap, s, for the paths that repeat: the natural horizon of
    /// Lemma 2's `P(t)` and of a run's summary. `None` for a path that ends.
    pub fn period(&self) -> Option<f64> {
        match self {
            Self::Lemniscate(l) => Some(std::f64::consts::TAU / l.p),
            Self::Circle(c) => Some(std::f64::consts::TAU / c.rate.abs()),
            Self::Waypoints(w) => w.lap(),
            Self::Samples(_) => None,
            Self::Joined(j) => j.new.period(),
        }
    }

    /// The time the path's motion covers, s, from 0: one lap of a path
    /// that repeats (once its ramp from rest is over), else until it comes
    /// to rest at its end.
    pub fn horizon(&self) -> f64 {
        match self {
            Self::Lemniscate(_) | Self::Circle(_) => self.period().unwrap_or(0.0),
            Self::Waypoints(w) => match (w.lap(), w.end()) {
                (Some(lap), _) => w.ramp() + lap,
                (None, end) => end.unwrap_or(0.0),
            },
            Self::Samples(s) => s.span().1,
            Self::Joined(j) => j.new.horizon().max(j.start + j.length),
        }
    }

    /// Where the path ends (open waypoints, samples), s: a run needing it
    /// later is refused for a sampled path. `None`: defined for all time.
    pub fn defined_until(&self) -> Option<f64> {
        match self {
            Self::Samples(s) => Some(s.span().1),
            Self::Joined(j) => j.new.defined_until(),
            _ => None,
        }
    }

    /// The largest `vd` and `|ωd|` over `[t0, t1]`, sampled every `dt` s,
    /// with the times they occur: `((v, t_v), (ω, t_ω))` ([`Self::peak_report`]).
    pub fn peaks(&self, t0: f64, t1: f64, dt: f64) -> ((f64, f64), (f64, f64)) {
        let (v, w) = self.peak_report(t0, t1, dt);
        ((v.value, v.at), (w.value, w.at))
    }

    /// Whether it holds samples with headings (a follower's record of the
    /// robot ahead), or is handed over to or from such.
    pub fn headed(&self) -> bool {
        match self {
            Self::Samples(s) => s.has_headings(),
            Self::Joined(j) => j.old.headed() || j.new.headed(),
            _ => false,
        }
    }

    /// The largest `|vd|` and `|ωd|` over `[t0, t1]`, sampled every `dt` s:
    /// each with the first time the path comes within rounding
    /// ([`PEAK_ROUNDING`]) of it, and whether it holds that value over the
    /// whole span (a circle's `vd`: "constant", no time of its own).
    pub fn peak_report(&self, t0: f64, t1: f64, dt: f64) -> (Peak, Peak) {
        let mut v = PeakTally::new(t0);
        let mut w = PeakTally::new(t0);
        let steps = ((t1 - t0) / dt).ceil().max(0.0) as usize;
        let mut block = vec![RefPoint::default(); 256];
        let mut k = 0;
        while k <= steps {
            let len = (steps + 1 - k).min(block.len());
            let start = t0 + k as f64 * dt;
            self.sample(start, dt, &mut block[..len]);
            for (i, r) in block[..len].iter().enumerate() {
                let t = start + i as f64 * dt;
                v.add(r.v.abs(), t); // a backing reference's too (samples with headings, a folding parallel)
                w.add(r.omega.abs(), t);
            }
            k += len;
        }
        (v.peak(), w.peak())
    }
}

/// Two samples of a peak closer than this, relative to it, are the same
/// value (rounding: a circle's `vd` wobbles by ~1e-16 of itself).
pub const PEAK_ROUNDING: f64 = 1e-9;

/// A peak of `vd` or `|ωd|` over a span ([`ReferenceSpec::peak_report`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The largest value, m/s or rad/s.
    pub value: f64,
    /// The first time the path comes within rounding of it, s.
    pub at: f64,
    /// The path holds it over the whole span, within rounding.
    pub constant: bool,
}

impl Peak {
    /// The peak in words, as every message writes it: `peak vd = 0.3000
    /// m/s at t = 1.250 s`, or `vd = 0.4000 m/s (constant)` for one the
    /// path holds throughout.
    pub fn describe(&self, what: &str, unit: &str) -> String {
        if self.constant {
            format!("{what} = {:.4} {unit} (constant)", self.value)
        } else {
            format!("peak {what} = {:.4} {unit} at t = {:.3} s", self.value, self.at)
        }
    }
}

/// A running peak: the largest value, the time and value of the sample
/// that set it (later samples within rounding of that one keep its time),
/// the smallest value (for "constant").
struct PeakTally {
    best: f64,
    at: f64,
    at_value: f64,
    least: f64,
}

impl PeakTally {
    fn new(t0: f64) -> Self {
        Self { best: 0.0, at: t0, at_value: 0.0, least: f64::INFINITY }
    }

    fn add(&mut self, x: f64, t: f64) {
        if x > self.best {
            if x - self.at_value > PEAK_ROUNDING * x {
                self.at = t;
                self.at_value = x;
            }
            self.best = x;
        }
        if x < self.least {
            self.least = x;
        }
    }

    fn peak(&self) -> Peak {
        let constant = self.best > 0.0 && self.best - self.least <= PEAK_ROUNDING * self.best;
        Peak { value: self.best, at: self.at, constant }
    }
}

impl Reference for ReferenceSpec {
    #[inline]
    fn at(&self, t: f64) -> RefPoint {
        match self {
            Self::Lemniscate(l) => l.at(t),
            Self::Circle(c) => c.at(t),
            Self::Waypoints(w) => w.at(t),
            Self::Samples(s) => s.at(t),
            Self::Joined(j) => j.at(t),
        }
    }

    #[inline]
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        match self {
            Self::Lemniscate(l) => l.sample(t0, dt, out),
            Self::Circle(c) => c.sample(t0, dt, out),
            Self::Waypoints(w) => w.sample(t0, dt, out),
            Self::Samples(s) => s.sample(t0, dt, out),
            Self::Joined(j) => j.sample(t0, dt, out),
        }
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        match self {
            Self::Lemniscate(l) => l.jet(t),
            Self::Circle(c) => c.jet(t),
            Self::Waypoints(w) => w.jet(t),
            Self::Samples(s) => s.jet(t),
            Self::Joined(j) => j.jet(t),
        }
    }
}

#[cfg(test)]
mod circle_tests {
    use super::*;

    #[test]
    fn blocks_of_every_kind_match_pointwise() {
        // The block samplers (headings by recurrence, the circle's phase)
        // against one `at` per point, over stops and laps.
        let points = [[0.0, 0.0], [1.0, 0.0], [1.5, 0.8], [0.5, 1.2], [-0.3, 0.6]];
        let limits =
            |closed| WaypointOptions { speed: 0.3, accel: 0.5, closed, start: 0.5, max_linear_speed: 0.26, max_angular_speed: 1.82 };
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 0.02).collect();
        let (x, y): (Vec<f64>, Vec<f64>) = t.iter().map(|&t| ((0.1 * t).sin() * 2.0, (0.05 * t).cos() * t * 0.1)).unzip();
        // A sampled path that comes to rest (a smooth step over 75 s) and
        // ends at 80 s: blocks across its stop and past its end.
        let ts: Vec<f64> = (0..=1600).map(|k| k as f64 * 0.05).collect();
        let step = |t: f64| {
            let u = (t / 75.0).min(1.0);
            u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
        };
        let (sx, sy): (Vec<f64>, Vec<f64>) = ts.iter().map(|&t| (3.0 * step(t), 0.6 * (std::f64::consts::TAU * step(t)).sin())).unzip();
        let kinds = [
            ReferenceSpec::Samples(Arc::new(Samples::new("t", &ts, &sx, &sy).unwrap())),
            ReferenceSpec::Circle(Circle { center: [1.0, -2.0], radius: 0.7, rate: -0.4, phase: 3.0 }),
            ReferenceSpec::Circle(Circle { center: [0.0, 0.0], radius: 0.5, rate: 2.0, phase: 0.0 }),
            ReferenceSpec::Waypoints(Arc::new(Waypoints::new(&points, limits(false)).unwrap())),
            ReferenceSpec::Waypoints(Arc::new(Waypoints::new(&points, limits(true)).unwrap())),
            ReferenceSpec::Samples(Arc::new(Samples::new("t", &t, &x, &y).unwrap())),
        ];
        for (i, r) in kinds.iter().enumerate() {
            for &(t0, dt, len) in &[(0.0, 5e-4, 129), (0.3, 5e-4, 20_001), (3.0, 0.2, 400), (50.0, 1e-3, 129), (74.9, 1e-3, 5_300)] {
                let mut block = vec![RefPoint::default(); len];
                r.sample(t0, dt, &mut block);
                for (k, b) in block.iter().enumerate() {
                    let e = r.at(t0 + k as f64 * dt);
                    let th = crate::model::wrap_angle(b.theta - e.theta);
                    let worst = [
                        b.x - e.x,
                        b.y - e.y,
                        th,
                        b.cos_theta - e.cos_theta,
                        b.sin_theta - e.sin_theta,
                        b.body_x - e.body_x,
                        b.v - e.v,
                        b.omega - e.omega,
                    ]
                    .iter()
                    .fold(0.0f64, |m, d| m.max(d.abs()));
                    assert!(worst < 1e-12, "kind {i}, t0 = {t0}, k = {k}: off by {worst}");
                    assert!(b.theta > -std::f64::consts::PI && b.theta <= std::f64::consts::PI);
                }
            }
        }
    }

    #[test]
    fn a_circle_is_driven_forward_at_its_rate() {
        // By hand: R = 2, rate = 0.5 rad/s, centre (1, -1), phase 0: at t = 0
        // the point (3, -1), heading +y (π/2), vd = R·|rate| = 1, ωd = 0.5.
        let c = Circle { center: [1.0, -1.0], radius: 2.0, rate: 0.5, phase: 0.0 };
        let p = c.at(0.0);
        assert!((p.x - 3.0).abs() < 1e-15 && (p.y + 1.0).abs() < 1e-15);
        assert!((p.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((p.v - 1.0).abs() < 1e-15 && (p.omega - 0.5).abs() < 1e-15);
        // Clockwise: heading -y at the same point, ωd = rate < 0.
        let cw = Circle { rate: -0.5, ..c }.at(0.0);
        assert!((cw.theta + std::f64::consts::FRAC_PI_2).abs() < 1e-15 && (cw.omega + 0.5).abs() < 1e-15);
        // A quarter lap later (t = π) the point is (1, 1), heading −x.
        let q = c.at(std::f64::consts::PI);
        assert!((q.x - 1.0).abs() < 1e-12 && (q.y - 1.0).abs() < 1e-12);
        assert!((q.theta.abs() - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(ReferenceSpec::Circle(c).period(), Some(4.0 * std::f64::consts::PI));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn lemniscate_at_zero_by_hand() {
        // t = 0: (xd, yd) = (A, 0), velocity (0, 2Bp) → θd = π/2, vd = 2Bp,
        // acceleration (−Ap², 0) → ωd = (0·0 − 2Bp·(−Ap²))/(2Bp)² = A p / (2B).
        let l = Lemniscate::PAPER;
        let r = l.at(0.0);
        let p = PI / 20.0;
        assert!((r.x - 0.7).abs() < 1e-15 && r.y.abs() < 1e-15);
        assert!((r.theta - PI / 2.0).abs() < 1e-15);
        assert!((r.v - 0.8 * p).abs() < 1e-15);
        assert!((r.omega - 0.7 * p / 0.8).abs() < 1e-15);
    }

    #[test]
    fn lemniscate_blocks_match_pointwise() {
        // Blocks of the simulator's size and a long one, half steps of
        // 0.5 ms and coarse steps of 0.2 s (each turn then exceeds the small
        // angle, so the heading is recomputed), over several laps.
        let l = Lemniscate::PAPER;
        for &(t0, dt, len) in &[(0.12, 5e-4, 129), (37.3, 5e-4, 129), (0.0, 5e-4, 20_001), (3.0, 0.2, 600)] {
            let mut block = vec![RefPoint::default(); len];
            l.sample(t0, dt, &mut block);
            for (k, r) in block.iter().enumerate() {
                let e = l.at(t0 + k as f64 * dt);
                let th = crate::model::wrap_angle(r.theta - e.theta);
                let worst = [r.x - e.x, r.y - e.y, th, r.cos_theta - e.cos_theta, r.body_x - e.body_x, r.v - e.v, r.omega - e.omega]
                    .iter()
                    .fold(0.0f64, |m, d| m.max(d.abs()));
                assert!(worst < 1e-12, "t0 = {t0}, k = {k}: off by {worst}");
                assert!(r.theta > -PI && r.theta <= PI, "t0 = {t0}, k = {k}: {} vs {}", r.theta, e.theta);
            }
        }
    }

    #[test]
    fn blocks_compiled_for_avx2_are_the_portable_ones_to_the_bit() {
        // `sample` takes the AVX2 build where the CPU has it; without FMA
        // contraction both builds round alike. (On a CPU without AVX2 both
        // calls run the portable build.)
        let l = Lemniscate::PAPER;
        for &(t0, dt, len) in &[(0.12, 5e-4, 129), (3.0, 0.2, 600), (1.0, 1e-3, 37)] {
            let (mut fast, mut portable) = (vec![RefPoint::default(); len], vec![RefPoint::default(); len]);
            l.sample(t0, dt, &mut fast);
            l.sample_points(t0, dt, &mut portable);
            for (f, p) in fast.iter().zip(&portable) {
                let bits = |r: &RefPoint| [r.x, r.y, r.theta, r.cos_theta, r.sin_theta, r.body_x, r.body_y, r.v, r.omega].map(f64::to_bits);
                assert_eq!(bits(f), bits(p));
            }
        }
    }

    #[test]
    fn body_position_is_the_rotated_position() {
        // (4) at t = 0: θd = π/2, so xrd = yd = 0 and yrd = −xd = −A.
        let r = Lemniscate::PAPER.at(0.0);
        assert!(r.body_x.abs() < 1e-15 && (r.body_y + 0.7).abs() < 1e-15);
    }

    #[test]
    fn lemniscate_derivatives_match_finite_differences() {
        let l = Lemniscate::PAPER;
        let dt = 1e-5;
        for &t in &[0.3, 7.0, 13.1, 29.0, 41.7] {
            let (r0, r1) = (l.at(t - dt), l.at(t + dt));
            let r = l.at(t);
            let vx = (r1.x - r0.x) / (2.0 * dt);
            let vy = (r1.y - r0.y) / (2.0 * dt);
            // Central differences: error ~ dt² |x‴| ≈ 1e-11, rounding
            // ~ 1e-16/dt = 1e-11.
            assert!(((vx * vx + vy * vy).sqrt() - r.v).abs() < 1e-8, "t={t}: {} vs {}", (vx * vx + vy * vy).sqrt(), r.v);
            let dth = crate::model::wrap_angle(r1.theta - r0.theta) / (2.0 * dt);
            assert!((dth - r.omega).abs() < 1e-7, "t={t}: {dth} vs {}", r.omega);
        }
    }
}
