//! The `waypoints` reference: a smooth curve through a list of points,
//! driven at a cruise speed within the robot's limits (docs/numerics.md,
//! "Waypoints").
//!
//! The curve `P(s)` is the quintic spline through the points
//! ([`crate::spline`]), parameterised by its arc length `s` (to within a
//! fraction of a percent: two refits on the measured lengths). The time law
//! `s(t)` rests until `start`, ramps up over `T_r` (the rate `ṡ` follows
//! the quintic smooth step `6u⁵ − 15u⁴ + 10u³`, so `s` is C³ and so is the
//! position), cruises at `ṡ_c`, and on an open path ramps down by the
//! mirror image to rest on the last point. With `ẋ = P′ṡ` and
//! `ẍ = P″ṡ² + P′s̈`, the flatness map gives
//!
//! - `θd = atan2(P′y, P′x)`: the curve's tangent, defined at rest too;
//! - `vd = |P′| ṡ`;
//! - `ωd = (P′ × P″)/|P′|² · ṡ` (0 at rest, no division by `vd`).
//!
//! The cruise rate is the largest that keeps, with `M1 = max|P′|`,
//! `M2 = max|P″|` and `W = max|P′ × P″|/|P′|²` over the curve:
//! `vd ≤ M1 ṡ_c ≤ min(speed, robot.max_linear_speed)`,
//! `|ωd| ≤ W ṡ_c ≤ robot.max_angular_speed`, and the acceleration
//! `|ẍ| ≤ M2 ṡ² + M1 |s̈| ≤ accel`, half of it left to the turns
//! (`M2 ṡ_c² ≤ accel/2`) and the rest to the ramp (`s̈ ≤ 1.875 ṡ_c/T_r`).

use super::{heading, RefPoint, Reference};
use crate::error::ConfigError;
use crate::spline::{PlanarSpline, SplineError};

/// Points per piece at which the curve's bounds are sampled.
const BOUND_SAMPLES: usize = 48;

/// Margin on the sampled bounds (a maximum may fall between samples).
const BOUND_MARGIN: f64 = 1.01;

/// The most significant slope of the smooth step `q(u) = 6u⁵ − 15u⁴ + 10u³`:
/// `max q′ = 30/16` at `u = 1/2`.
const RAMP_SLOPE: f64 = 1.875;

/// A curve through waypoints, driven at a cruise speed.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoints {
    curve: PlanarSpline,
    /// Arc length of the curve (one lap of a closed one), m.
    length: f64,
    closed: bool,
    /// Time the ramp from rest begins, s.
    start: f64,
    /// Cruise rate `ṡ_c`, m/s of arc.
    rate: f64,
    /// Ramp duration `T_r`, s.
    ramp: f64,
    /// Cruise duration of an open path, s.
    cruise: f64,
}

/// What a waypoints reference is asked for (the `[reference]` keys and the
/// robot's limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointOptions {
    /// Cruise speed, m/s, > 0.
    pub speed: f64,
    /// Largest acceleration, m/s², > 0.
    pub accel: f64,
    pub closed: bool,
    /// When the ramp from rest begins, s.
    pub start: f64,
    /// The robot's limits (m/s, rad/s; infinite: none).
    pub max_linear_speed: f64,
    pub max_angular_speed: f64,
}

impl Waypoints {
    /// The reference through `points` (m). Refusals name `reference.points`
    /// (fewer than 2, 3 when closed; two consecutive equal points; a curve
    /// that stops), or the limit that leaves no motion.
    pub fn new(points: &[[f64; 2]], options: WaypointOptions) -> Result<Self, ConfigError> {
        let key = "reference.points";
        let mut points = points.to_vec();
        if options.closed && points.len() > 3 && points.first() == points.last() {
            // A closed list that repeats its first point at the end.
            points.pop();
        }
        let needed = if options.closed { 3 } else { 2 };
        if points.len() < needed {
            return Err(ConfigError::new(key, format!("needs at least {needed} points, not {}", points.len())));
        }
        if let Some(p) = points.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(ConfigError::new(key, format!("point {} is not finite", p + 1)));
        }
        let n = points.len();
        let pairs = if options.closed { n } else { n - 1 };
        for i in 0..pairs {
            let (a, b) = (points[i], points[(i + 1) % n]);
            if a == b {
                return Err(ConfigError::new(
                    key,
                    format!("points {} and {} are the same point ({}, {})", i + 1, (i + 1) % n + 1, a[0], a[1]),
                ));
            }
        }
        let fit = |u: &[f64], total: f64| -> Result<PlanarSpline, ConfigError> {
            let s = if options.closed {
                PlanarSpline::periodic(u, &points, total)
            } else {
                // Leaving along the first segment and arriving along the
                // last, at unit speed in arc length, not turning.
                let dir = |a: [f64; 2], b: [f64; 2]| {
                    let d = distance(a, b);
                    [(b[0] - a[0]) / d, (b[1] - a[1]) / d]
                };
                PlanarSpline::clamped(u, &points, [[dir(points[0], points[1]), [0.0; 2]], [dir(points[n - 2], points[n - 1]), [0.0; 2]]])
            };
            s.map_err(|e| match e {
                SplineError::TooMany => ConfigError::new(key, e.to_string()),
                _ => ConfigError::new(key, format!("admit no smooth curve ({e})")),
            })
        };
        // Chord lengths first, then twice the arc lengths of the last fit.
        let chords: Vec<f64> = (0..pairs).map(|i| distance(points[i], points[(i + 1) % n])).collect();
        let (mut u, mut total) = cumulative(&chords, n);
        let mut curve = fit(&u, total)?;
        for _ in 0..2 {
            let lengths: Vec<f64> = (0..pairs).map(|i| arc_length(&curve, u[i], if i + 1 < n { u[i + 1] } else { total })).collect();
            (u, total) = cumulative(&lengths, n);
            curve = fit(&u, total)?;
        }
        let length = if options.closed { total } else { u[n - 1] };
        let bounds = Bounds::of(&curve);
        if bounds.min_speed.is_nan() || bounds.min_speed <= 1e-6 * bounds.m1 {
            return Err(ConfigError::new(key, "make a curve with a cusp (it stops and turns back); spread the points more evenly"));
        }
        let linear = options.speed.min(options.max_linear_speed);
        let mut rate = (linear / bounds.m1).min((0.5 * options.accel / bounds.m2.max(f64::MIN_POSITIVE)).sqrt());
        if options.max_angular_speed.is_finite() && bounds.w > 0.0 {
            rate = rate.min(options.max_angular_speed / bounds.w);
        }
        let ramp_of = |rate: f64| RAMP_SLOPE * bounds.m1 * rate / (options.accel - bounds.m2 * rate * rate);
        let mut ramp = ramp_of(rate);
        if !options.closed && rate * ramp > length {
            // Too short to reach the cruise rate: the two ramps meet.
            // ṡ_c T_r = 1.875 M1 ṡ_c²/(a − M2 ṡ_c²) = S.
            rate = (length * options.accel / (RAMP_SLOPE * bounds.m1 + length * bounds.m2)).sqrt();
            ramp = ramp_of(rate);
        }
        if !(rate > 0.0 && rate.is_finite() && ramp.is_finite()) {
            return Err(ConfigError::new("reference.speed", "leaves the path no speed to move at"));
        }
        let cruise = if options.closed { f64::INFINITY } else { ((length - rate * ramp) / rate).max(0.0) };
        Ok(Self { curve, length, closed: options.closed, start: options.start, rate, ramp, cruise })
    }

    /// Arc length of the curve (one lap when closed), m.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// The cruise speed reached, `max|P′|·ṡ_c` bounds it, m/s (of arc).
    pub fn cruise_rate(&self) -> f64 {
        self.rate
    }

    /// The ramp's duration, s.
    pub fn ramp(&self) -> f64 {
        self.ramp
    }

    /// One lap at the cruise rate (closed), s.
    pub fn lap(&self) -> Option<f64> {
        self.closed.then(|| self.length / self.rate)
    }

    /// When an open path comes to rest on its last point, s.
    pub fn end(&self) -> Option<f64> {
        (!self.closed).then_some(self.start + 2.0 * self.ramp + self.cruise)
    }

    /// The arc length travelled by `t` and its first two derivatives:
    /// `(s, ṡ, s̈)`.
    #[inline]
    fn timing(&self, t: f64) -> (f64, f64, f64) {
        let (c, tr) = (self.rate, self.ramp);
        let t = t - self.start;
        if t <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if t < tr {
            let u = t / tr;
            return (c * tr * step_integral(u), c * step(u), c / tr * step_slope(u));
        }
        let cruising = t - tr;
        if cruising <= self.cruise {
            return (c * tr * 0.5 + c * cruising, c, 0.0);
        }
        let left = tr - (cruising - self.cruise);
        if left <= 0.0 {
            return (self.length, 0.0, 0.0);
        }
        let u = left / tr;
        (self.length - c * tr * step_integral(u), c * step(u), -c / tr * step_slope(u))
    }

    /// The point at `t` (one `atan2`).
    #[inline]
    fn point(&self, t: f64, hint: &mut usize) -> RefPoint {
        let (s, ds, _) = self.timing(t);
        let [p, d1, d2] = self.curve.jet2(s, hint);
        let norm_sq = d1[0] * d1[0] + d1[1] * d1[1];
        let inv = 1.0 / norm_sq.sqrt();
        let omega = (d1[0] * d2[1] - d1[1] * d2[0]) * (inv * inv) * ds;
        RefPoint::with_heading(p[0], p[1], heading(d1[1], d1[0]), d1[0] * inv, d1[1] * inv, norm_sq * inv * ds, omega)
    }

    /// [`Reference::sample`]'s points ([`super::sample_spline`]: the
    /// curve's tangent in s, at the rate ṡ).
    #[inline]
    fn sample_points(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        let param = |k: usize| {
            let (s, ds, _) = self.timing(t0 + k as f64 * dt);
            Some((s, ds))
        };
        super::sample_spline(out, &self.curve, param, -1.0, |k| self.at(t0 + k as f64 * dt));
    }
}

impl Reference for Waypoints {
    fn at(&self, t: f64) -> RefPoint {
        self.point(t, &mut 0)
    }

    /// The points of [`Waypoints::at`] without an `atan2` per point (see
    /// the shared spline sampler), compiled for AVX2 and FMA where the CPU has
    /// them.
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        self.sample_points(t0, dt, out)
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        let (s, ds, dds) = self.timing(t);
        let j = self.curve.jet(s, &mut 0);
        let v = [j[1][0] * ds, j[1][1] * ds];
        let a = [j[2][0] * ds * ds + j[1][0] * dds, j[2][1] * ds * ds + j[1][1] * dds];
        [j[0], v, a]
    }
}

/// The smooth step `q(u) = 6u⁵ − 15u⁴ + 10u³`: 0 to 1 with zero first and
/// second derivatives at both ends.
#[inline]
fn step(u: f64) -> f64 {
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// `q′(u) = 30u²(1 − u)²`.
#[inline]
fn step_slope(u: f64) -> f64 {
    30.0 * u * u * (1.0 - u) * (1.0 - u)
}

/// `∫₀ᵘ q = u⁶ − 3u⁵ + 2.5u⁴` (1/2 at u = 1).
#[inline]
fn step_integral(u: f64) -> f64 {
    u * u * u * u * (2.5 + u * (-3.0 + u))
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// Parameters at the points from the lengths between them, and the total
/// (the closing length included for a closed list).
fn cumulative(lengths: &[f64], n: usize) -> (Vec<f64>, f64) {
    let mut u = Vec::with_capacity(n);
    let mut acc = 0.0;
    u.push(0.0);
    for l in lengths.iter().take(n - 1) {
        acc += l;
        u.push(acc);
    }
    let total = if lengths.len() == n { acc + lengths[n - 1] } else { acc };
    (u, total)
}

/// Arc length of the curve over `[a, b]`: 8-point Gauss–Legendre on each
/// of 4 sub-intervals.
fn arc_length(curve: &PlanarSpline, a: f64, b: f64) -> f64 {
    const X: [f64; 4] = [0.183_434_642_495_649_8, 0.525_532_409_916_329, 0.796_666_477_413_626_7, 0.960_289_856_497_536_3];
    const W: [f64; 4] = [0.362_683_783_378_362, 0.313_706_645_877_887_3, 0.222_381_034_453_374_5, 0.101_228_536_290_376_3];
    let parts = 4;
    let h = (b - a) / parts as f64;
    let mut hint = 0;
    let mut total = 0.0;
    for p in 0..parts {
        let mid = a + (p as f64 + 0.5) * h;
        for (x, w) in X.iter().zip(W) {
            for sign in [-1.0, 1.0] {
                let d = curve.jet(mid + sign * x * 0.5 * h, &mut hint)[1];
                total += w * 0.5 * h * d[0].hypot(d[1]);
            }
        }
    }
    total
}

/// Bounds of the curve's derivatives over its domain, sampled.
struct Bounds {
    m1: f64,
    m2: f64,
    w: f64,
    min_speed: f64,
}

impl Bounds {
    fn of(curve: &PlanarSpline) -> Self {
        let (mut m1, mut m2, mut w, mut min_speed) = (0.0f64, 0.0f64, 0.0f64, f64::INFINITY);
        let breaks = curve.breaks();
        let mut hint = 0;
        for i in 0..curve.pieces() {
            let (a, b) = (breaks[i], breaks[i + 1]);
            for k in 0..=BOUND_SAMPLES {
                let j = curve.jet(a + (b - a) * k as f64 / BOUND_SAMPLES as f64, &mut hint);
                let (d1, d2) = (j[1], j[2]);
                let q = d1[0] * d1[0] + d1[1] * d1[1];
                m1 = m1.max(q.sqrt());
                min_speed = min_speed.min(q.sqrt());
                m2 = m2.max(d2[0].hypot(d2[1]));
                if q > 0.0 {
                    w = w.max((d1[0] * d2[1] - d1[1] * d2[0]).abs() / q);
                }
            }
        }
        Self { m1: m1 * BOUND_MARGIN, m2: m2 * BOUND_MARGIN, w: w * BOUND_MARGIN, min_speed }
    }
}
