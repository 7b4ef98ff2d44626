//! The kinematic unicycle (1), its delayed form (3), the body-frame
//! transformation (4) and the body-frame dynamics (5).
//!
//! Units: metres, radians, seconds; inputs `u = (v, ω)` in m/s and rad/s.
//! Angles are continuous (never wrapped) in states; [`wrap_angle`] is used
//! only where an angle *difference* enters a control law.

use std::f64::consts::{PI, TAU};

/// A pose `(x, y, θ)` in metres and radians.
pub type Pose = [f64; 3];
/// A command `(v, ω)` in m/s and rad/s.
pub type Command = [f64; 2];

/// Right-hand side of the unicycle (1) in the world frame:
/// `ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω`. With `u = u(t − h)` this is (3).
#[inline]
pub fn unicycle_rates(pose: &Pose, u: Command) -> Pose {
    let (s, c) = crate::fastmath::sin_cos(pose[2]);
    [u[0] * c, u[0] * s, u[1]]
}

/// The globally invertible transformation (4): world pose to body frame,
/// `xr = cos θ x + sin θ y`, `yr = −sin θ x + cos θ y`, `θr = θ`.
#[inline]
pub fn world_to_body(pose: &Pose) -> Pose {
    let (s, c) = crate::fastmath::sin_cos(pose[2]);
    [c * pose[0] + s * pose[1], -s * pose[0] + c * pose[1], pose[2]]
}

/// Inverse of (4): body-frame state to world pose.
#[inline]
pub fn body_to_world(body: &Pose) -> Pose {
    let (s, c) = crate::fastmath::sin_cos(body[2]);
    [c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]]
}

/// Right-hand side of the body-frame dynamics (5):
/// `ẋr = v + ω yr, ẏr = −ω xr, θ̇r = ω`, with `u` the (delayed) input.
///
/// It needs no trigonometry, which is why the simulator integrates the
/// plant in this frame.
#[inline]
pub fn body_rates(body: &Pose, u: Command) -> Pose {
    [u[0] + u[1] * body[1], -u[1] * body[0], u[1]]
}

/// Wraps an angle into `(−π, π]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    // Fast path, bitwise the same as the general formula: for |a| < 3,
    // (a + π)/2π lies in (0, 1), so the floor is 0 and r = a.
    if a.abs() < 3.0 {
        return a;
    }
    // One turn off (a continuous heading against a wrapped one that has
    // crossed ±π, the usual case past the fast path): the general formula
    // with its floor at ±1, without the division. `a − 2π` stays above −π
    // for every double `a > π` (and symmetrically), so it needs no fix-up.
    if a > PI && a < 3.0 * PI {
        return a - TAU;
    }
    if a < -PI && a > -3.0 * PI {
        return a + TAU;
    }
    wrap_angle_general(a)
}

/// [`wrap_angle`] by its general formula, `a − 2π ⌊(a + π)/2π⌋` into
/// `(−π, π]`.
#[inline]
fn wrap_angle_general(a: f64) -> f64 {
    let r = a - TAU * floor((a + PI) / TAU);
    // `r` is in [−π, π) up to rounding; the interval is closed at +π.
    if r <= -PI {
        r + TAU
    } else if r > PI {
        r - TAU
    } else {
        r
    }
}

/// `x.floor()` for finite `|x| < 2⁶³` (larger or non-finite `x` goes to
/// `f64::floor`): without SSE4.1 `f64::floor` is a libm call; the
/// truncating conversion is one instruction and exact here.
#[inline(always)]
fn floor(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= 9.2e18 {
        return x.floor();
    }
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_transform_round_trips() {
        let p = [0.7, -0.5, 1.3];
        let b = world_to_body(&p);
        let q = body_to_world(&b);
        for k in 0..3 {
            assert!((p[k] - q[k]).abs() < 1e-15);
        }
    }

    #[test]
    fn body_transform_of_paper_initial_pose() {
        // (0.7, −0.5, π/2): xr = −0.5, yr = −0.7 by hand from (4).
        let b = world_to_body(&[0.7, -0.5, PI / 2.0]);
        assert!((b[0] + 0.5).abs() < 1e-15 && (b[1] + 0.7).abs() < 1e-15);
    }

    #[test]
    fn body_rates_match_differentiated_transform() {
        // d/dt of (4) along (1) must equal (5); check by finite differences.
        let p = [0.3, 0.2, 0.4];
        let u = [0.5, -0.8];
        let dt = 1e-6;
        let f = unicycle_rates(&p, u);
        let p1 = [p[0] + dt * f[0], p[1] + dt * f[1], p[2] + dt * f[2]];
        let p0 = [p[0] - dt * f[0], p[1] - dt * f[1], p[2] - dt * f[2]];
        let (b1, b0) = (world_to_body(&p1), world_to_body(&p0));
        let fd: Vec<f64> = (0..3).map(|k| (b1[k] - b0[k]) / (2.0 * dt)).collect();
        let g = body_rates(&world_to_body(&p), u);
        for k in 0..3 {
            assert!((fd[k] - g[k]).abs() < 1e-8, "{k}: {} vs {}", fd[k], g[k]);
        }
    }

    #[test]
    fn floor_matches_std() {
        for x in [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 1e17 + 2.0, -3.000000001, 1e19, -1e300, f64::INFINITY] {
            assert_eq!(floor(x), x.floor(), "{x}");
        }
        assert!(floor(f64::NAN).is_nan());
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + TAU)).abs() < 1e-15);
        assert_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn wrap_angle_one_turn_off_matches_the_general_formula() {
        // The shortcut for |a| in (π, 3π) against the general floor
        // formula, and the result in (−π, π], densely and at the edges.
        let edges = [PI, 3.0 * PI, f64::from_bits(PI.to_bits() + 1), f64::from_bits((3.0 * PI).to_bits() - 1), 3.0, 9.0];
        let dense = (0..=100_000).map(|k| 3.0 + (3.0 * PI - 3.0) * k as f64 / 100_000.0);
        for a in dense.chain(edges) {
            for a in [a, -a] {
                let w = wrap_angle(a);
                assert_eq!(w, wrap_angle_general(a), "{a}");
                assert!(w > -PI && w <= PI, "{a} -> {w}");
            }
        }
    }
}
