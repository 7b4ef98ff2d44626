//! The tracking law (36)/(37) fed by a (predicted) body-frame state, with
//! the two error definitions of docs/numerics.md ("The tracking law").

use crate::error::ConfigError;
use crate::fastmath::{sin_cos_sinc_with, MulAdd, Unfused};
use crate::model::{wrap_angle, Command, Pose};
use crate::reference::RefPoint;
use crate::rules::{positive_entries, positive_limit};

/// How the position error `(e1, e2)` is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorDefinition {
    /// (34): the virtual robot's body-frame coordinates, rotated by `θd`,
    /// minus the robot's, `e1 = cos θd xd + sin θd yd − xr`,
    /// `e2 = −sin θd xd + cos θd yd − yr`.
    Paper,
    /// Kanayama's: the world position error rotated into the robot's frame,
    /// `e1 = cos θ (xd − x) + sin θ (yd − y)`, `e2 = −sin θ (xd − x) + cos θ (yd − y)`,
    /// which with `(x, y)` recovered from the body frame is
    /// `e1 = cos θ xd + sin θ yd − xr`, `e2 = −sin θ xd + cos θ yd − yr`.
    RobotFrame,
}

impl ErrorDefinition {
    /// Parses the scenario spelling (`"paper"`, `"robot-frame"`).
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        match s {
            "paper" => Ok(Self::Paper),
            "robot-frame" => Ok(Self::RobotFrame),
            other => Err(ConfigError::new(
                "controller.error",
                format!("unknown error definition {other:?} (expected \"paper\" or \"robot-frame\")"),
            )),
        }
    }

    /// The scenario spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::RobotFrame => "robot-frame",
        }
    }
}

/// `sin(e)/e`, 1 at 0 (a series near 0 keeps it smooth and exact in doubles).
#[inline]
pub fn sinc(e: f64) -> f64 {
    if e.abs() < 1e-4 {
        1.0 - e * e / 6.0
    } else {
        e.sin() / e
    }
}

/// Symmetric saturation limits on the command, m/s and rad/s
/// (`f64::INFINITY` for none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    pub linear: f64,
    pub angular: f64,
}

impl CommandLimits {
    /// No saturation.
    pub const NONE: Self = Self { linear: f64::INFINITY, angular: f64::INFINITY };

    #[inline]
    pub fn apply(&self, u: Command) -> Command {
        [u[0].clamp(-self.linear, self.linear), u[1].clamp(-self.angular, self.angular)]
    }
}

/// The tracking law (37) with gains `k = (k1, k2, k3)` (1/s, rad/m², 1/s):
///
/// `v = vd cos e3 + k1 e1`, `ω = ωd + k2 vd sinc(e3) e2 + k3 e3`,
/// with `e3 = wrap(θd − θ̂)` and `(e1, e2)` from [`ErrorDefinition`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingLaw {
    pub gains: [f64; 3],
    pub error: ErrorDefinition,
    pub limits: CommandLimits,
}

impl TrackingLaw {
    /// Validates the gains (all finite and > 0, as Theorem 2 asks) and the
    /// limits (> 0; +∞: unlimited).
    pub fn new(gains: [f64; 3], error: ErrorDefinition, limits: CommandLimits) -> Result<Self, ConfigError> {
        positive_entries("controller.gains", &gains)?;
        positive_limit("robot.max_linear_speed", limits.linear)?;
        positive_limit("robot.max_angular_speed", limits.angular)?;
        Ok(Self { gains, error, limits })
    }

    /// The tracking error `(e1, e2, e3)` of a body-frame state `body`
    /// (ξr, or its prediction ŵn) against the virtual robot `r`.
    #[inline(always)]
    pub fn errors(&self, body: &Pose, r: &RefPoint) -> Pose {
        let (xrd, yrd) = match self.error {
            ErrorDefinition::Paper => (r.body_x, r.body_y),
            ErrorDefinition::RobotFrame => {
                let (s, c) = crate::fastmath::sin_cos(body[2]);
                (c * r.x + s * r.y, -s * r.x + c * r.y)
            }
        };
        [xrd - body[0], yrd - body[1], wrap_angle(r.theta - body[2])]
    }

    /// The command (37) for the body-frame state `body` against `r`, saturated
    /// to the limits.
    #[inline(always)]
    pub fn command(&self, body: &Pose, r: &RefPoint) -> Command {
        self.command_with::<Unfused>(body, r)
    }

    /// [`TrackingLaw::command`] with its multiply–adds formed as `A` says
    /// ([`Unfused`] gives `command` bit for bit).
    #[inline(always)]
    pub(crate) fn command_with<A: MulAdd>(&self, body: &Pose, r: &RefPoint) -> Command {
        let e = self.errors(body, r);
        let [k1, k2, k3] = self.gains;
        // sinc(e3) straight from the sine's kernel (no division) near 0.
        let (_, cos_e3, sinc_e3) = sin_cos_sinc_with::<A>(e[2]);
        // cos e3 and sinc e3 come last (the law sits on the integrator's
        // critical path), so each enters one multiply–add.
        let v = A::mul_add(r.v, cos_e3, k1 * e[0]);
        let w = A::mul_add(k2 * r.v * e[1], sinc_e3, r.omega + k3 * e[2]);
        // Unlimited is the common case; skip the clamp's two min/max there.
        if self.limits == CommandLimits::NONE {
            [v, w]
        } else {
            self.limits.apply([v, w])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn reference() -> RefPoint {
        // A virtual robot at (1, 2) heading π/4, vd = 0.5, ωd = 0.1.
        let th = PI / 4.0;
        RefPoint::with_heading(1.0, 2.0, th, th.cos(), th.sin(), 0.5, 0.1)
    }

    #[test]
    fn paper_command_by_hand() {
        // ŵn = (0.5, 1.5, 0.5). By hand: cos π/4 = sin π/4 = 0.70710678...
        // xrd = 0.7071·1 + 0.7071·2 = 2.12132034; e1 = 2.12132034 − 0.5 = 1.62132034
        // yrd = −0.7071 + 1.4142 = 0.70710678;   e2 = 0.70710678 − 1.5 = −0.79289322
        // e3 = π/4 − 0.5 = 0.28539816
        // v = 0.5 cos(0.28539816) + 1.62132034 = 2.10109516
        // ω = 0.1 + 5·0.5·sinc(0.28539816)·(−0.79289322) + 2·0.28539816 = −1.28463659
        let law = TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).unwrap();
        let body = [0.5, 1.5, 0.5];
        let e = law.errors(&body, &reference());
        let r2 = std::f64::consts::FRAC_1_SQRT_2;
        assert!((e[0] - (3.0 * r2 - 0.5)).abs() < 1e-15);
        assert!((e[1] - (r2 - 1.5)).abs() < 1e-15);
        assert!((e[2] - (PI / 4.0 - 0.5)).abs() < 1e-15);
        let u = law.command(&body, &reference());
        let e3: f64 = PI / 4.0 - 0.5;
        let v = 0.5 * e3.cos() + (3.0 * r2 - 0.5);
        let w = 0.1 + 5.0 * 0.5 * (e3.sin() / e3) * (r2 - 1.5) + 2.0 * e3;
        assert!((u[0] - v).abs() < 1e-15 && (u[1] - w).abs() < 1e-15);
        // The same numbers evaluated independently (Python's math module).
        assert!((u[0] - 2.101_095_2).abs() < 1e-6, "{}", u[0]);
        assert!((u[1] + 1.284_636_6).abs() < 1e-6, "{}", u[1]);
    }

    #[test]
    fn robot_frame_command_by_hand() {
        // Robot (body) ŵn = (0.5, 1.5, 0.5); world position = R(0.5)(0.5, 1.5).
        let law = TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::RobotFrame, CommandLimits::NONE).unwrap();
        let body = [0.5, 1.5, 0.5];
        let (s, c) = 0.5f64.sin_cos();
        let (xw, yw) = (c * 0.5 - s * 1.5, s * 0.5 + c * 1.5);
        let (dx, dy) = (1.0 - xw, 2.0 - yw);
        let e = law.errors(&body, &reference());
        assert!((e[0] - (c * dx + s * dy)).abs() < 1e-14);
        assert!((e[1] - (-s * dx + c * dy)).abs() < 1e-14);
        // Evaluated independently (Python's math module): e1 = 1.33643364, e2 = −0.22426041.
        assert!((e[0] - 1.336_433_6).abs() < 1e-6, "{}", e[0]);
        assert!((e[1] + 0.224_260_4).abs() < 1e-6, "{}", e[1]);
    }

    #[test]
    fn saturation_clamps_both_signs() {
        let lim = CommandLimits { linear: 0.26, angular: 1.82 };
        assert_eq!(lim.apply([1.0, -5.0]), [0.26, -1.82]);
        assert_eq!(lim.apply([-0.1, 0.3]), [-0.1, 0.3]);
    }

    #[test]
    fn bad_gains_are_refused() {
        let err = TrackingLaw::new([1.0, 0.0, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).unwrap_err();
        assert_eq!(err.key, "controller.gains");
        assert!(TrackingLaw::new([1.0, f64::NAN, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).is_err());
    }

    #[test]
    fn sinc_is_continuous_at_the_switch() {
        let a = sinc(1e-4 * (1.0 - 1e-12));
        let b = sinc(1e-4 * (1.0 + 1e-12));
        assert!((a - b).abs() < 1e-15);
        assert_eq!(sinc(0.0), 1.0);
    }
}
