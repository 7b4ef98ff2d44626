//! Plants: what the delayed command drives.
//!
//! A plant is an ODE state driven by the command that reaches it,
//! `u(t − h)`; the simulator owns the delay. The measured quantity is the
//! body-frame state ξr (4).

use crate::model::{body_rates, world_to_body, Command, Pose};

/// The robot being driven.
pub trait Plant {
    /// Whether this is the kinematic unicycle integrated in the body frame,
    /// [`KinematicUnicycle`] (the simulator then may run it in SIMD lanes).
    const KINEMATIC_UNICYCLE: bool = false;
    /// Length of the plant's state vector.
    fn dim(&self) -> usize;
    /// The state at rest in the world pose `pose` (m, m, rad).
    fn initial_state(&self, pose: &Pose, out: &mut [f64]);
    /// The state's time derivative under the command `u` that reaches the
    /// wheels now (already delayed).
    fn rates(&self, state: &[f64], u: Command, out: &mut [f64]);
    /// The body-frame state ξr (4) a perfect sensor measures.
    fn body_pose(&self, state: &[f64]) -> Pose;
}

/// The kinematic unicycle (3), integrated in the body frame (5).
///
/// (4) is a global diffeomorphism, so (5) carries the same trajectory as (3);
/// its right-hand side needs no trigonometry, which makes it the cheaper
/// form to integrate. The state is ξr = (xr, yr, θ).
#[derive(Debug, Clone, Copy, Default)]
pub struct KinematicUnicycle;

impl Plant for KinematicUnicycle {
    const KINEMATIC_UNICYCLE: bool = true;

    fn dim(&self) -> usize {
        3
    }

    fn initial_state(&self, pose: &Pose, out: &mut [f64]) {
        out.copy_from_slice(&world_to_body(pose));
    }

    #[inline]
    fn rates(&self, state: &[f64], u: Command, out: &mut [f64]) {
        out.copy_from_slice(&body_rates(&[state[0], state[1], state[2]], u));
    }

    #[inline]
    fn body_pose(&self, state: &[f64]) -> Pose {
        [state[0], state[1], state[2]]
    }
}

/// How the robot turns `(v, ω)` into motion ([`PlantSpec::drive`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Drive {
    /// The command is the body velocity itself (the paper's (1)).
    #[default]
    Unicycle,
    /// Two driven wheels: `φR,L = (v ± ω L/2)/r` (rad/s), each clamped to
    /// the wheel speed limit, and the body velocity recovered as
    /// `v = r (φR + φL)/2`, `ω = r (φR − φL)/L`.
    Differential,
}

/// `[plant]`: what a real robot does to the command it receives, applied in
/// this order (each off by default):
///
/// 1. `command_resolution` q: truncation toward zero to whole multiples of
///    q, as `turtlebot3_node` does (`int32(v·100)`, `int32(ω·100)`, q = 0.01
///    m/s and rad/s): `v ↦ trunc(v·(1/q)) / (1/q)`;
/// 2. `max_linear_speed`, `max_angular_speed`: the firmware's clamp (Waffle
///    Pi: 0.26 m/s, 1.82 rad/s);
/// 3. `drive = differential`: wheel speeds, clamped to `max_wheel_speed`;
/// 4. `lag` τ: a first-order actuator lag `ẏ = (y_cmd − y)/τ` on the body
///    velocity (unicycle) or on each wheel speed (differential);
/// 5. the kinematics (5) in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantSpec {
    /// m/s and rad/s (the same quantum for both), > 0.
    pub command_resolution: Option<f64>,
    /// m/s, > 0.
    pub max_linear_speed: Option<f64>,
    /// rad/s, > 0.
    pub max_angular_speed: Option<f64>,
    /// Actuator time constant τ, s, > 0.
    pub lag: Option<f64>,
    pub drive: Drive,
    /// m (Waffle Pi: 0.033).
    pub wheel_radius: f64,
    /// m (Waffle Pi: 0.287).
    pub wheel_separation: f64,
    /// rad/s, > 0 (Waffle Pi: 0.26/0.033 = 7.88).
    pub max_wheel_speed: Option<f64>,
}

impl Default for PlantSpec {
    fn default() -> Self {
        Self {
            command_resolution: None,
            max_linear_speed: None,
            max_angular_speed: None,
            lag: None,
            drive: Drive::Unicycle,
            wheel_radius: WAFFLE_PI_WHEEL_RADIUS,
            wheel_separation: WAFFLE_PI_WHEEL_SEPARATION,
            max_wheel_speed: None,
        }
    }
}

/// `x` truncated toward zero to a whole multiple of `q`, as a robot that
/// reads `int32(x/q)` does: `trunc(x·(1/q)) / (1/q)`.
#[inline]
pub fn truncated(x: f64, q: f64) -> f64 {
    let inv = 1.0 / q;
    (x * inv).trunc() / inv
}

/// What to send a robot that truncates to multiples of `q` ([`truncated`])
/// so that it reads the multiple nearest `x`: `(sent, read)`, with `read`
/// exactly `truncated(sent, q)`. Rounding instead of truncation halves the
/// worst error and removes its bias toward zero. `sent` is nudged away from
/// zero by a millionth of a step, since `k·q·(1/q)` may fall just short of
/// `k` in doubles (0.57 · 100 = 56.99999999999999).
#[inline]
pub fn for_truncation(x: f64, q: f64) -> (f64, f64) {
    let inv = 1.0 / q;
    let k = (x * inv).round();
    if k == 0.0 || !k.is_finite() {
        return (0.0, 0.0);
    }
    let sent = (k + 1e-6f64.copysign(k)) / inv;
    (sent, truncated(sent, q))
}

/// Turtlebot3 Waffle Pi wheel radius, m (ROBOTIS e-manual).
pub const WAFFLE_PI_WHEEL_RADIUS: f64 = 0.033;
/// Turtlebot3 Waffle Pi wheel separation, m (ROBOTIS e-manual).
pub const WAFFLE_PI_WHEEL_SEPARATION: f64 = 0.287;

impl PlantSpec {
    /// True when every option is off (the plant is the paper's unicycle).
    pub fn is_ideal(&self) -> bool {
        self.command_resolution.is_none()
            && self.max_linear_speed.is_none()
            && self.max_angular_speed.is_none()
            && self.lag.is_none()
            && self.drive == Drive::Unicycle
    }

    /// Checks every value; errors name the `plant.*` key.
    pub fn validate(&self) -> Result<(), crate::error::ConfigError> {
        let opt = [
            ("plant.command_resolution", self.command_resolution),
            ("plant.max_linear_speed", self.max_linear_speed),
            ("plant.max_angular_speed", self.max_angular_speed),
            ("plant.lag", self.lag),
            ("plant.max_wheel_speed", self.max_wheel_speed),
        ];
        let req = [("plant.wheel_radius", Some(self.wheel_radius)), ("plant.wheel_separation", Some(self.wheel_separation))];
        for (key, v) in opt.into_iter().chain(req) {
            crate::rules::positive_or_off(key, v)?;
        }
        Ok(())
    }

    /// Steps 1–2: what the robot's firmware makes of the command `u`.
    #[inline]
    pub fn received(&self, u: Command) -> Command {
        let mut u = u;
        if let Some(q) = self.command_resolution {
            u = [truncated(u[0], q), truncated(u[1], q)];
        }
        if let Some(l) = self.max_linear_speed {
            u[0] = u[0].clamp(-l, l);
        }
        if let Some(l) = self.max_angular_speed {
            u[1] = u[1].clamp(-l, l);
        }
        u
    }

    /// Step 3: the actuator set-points, `(v, ω)` or `(φR, φL)`.
    #[inline]
    fn setpoints(&self, u: Command) -> [f64; 2] {
        match self.drive {
            Drive::Unicycle => u,
            Drive::Differential => {
                let half = 0.5 * self.wheel_separation;
                let mut w = [(u[0] + u[1] * half) / self.wheel_radius, (u[0] - u[1] * half) / self.wheel_radius];
                if let Some(l) = self.max_wheel_speed {
                    w = [w[0].clamp(-l, l), w[1].clamp(-l, l)];
                }
                w
            }
        }
    }

    /// Actuator state to body velocity `(v, ω)`.
    #[inline]
    fn body_velocity(&self, a: [f64; 2]) -> Command {
        match self.drive {
            Drive::Unicycle => a,
            Drive::Differential => {
                let r = self.wheel_radius;
                [0.5 * r * (a[0] + a[1]), r * (a[0] - a[1]) / self.wheel_separation]
            }
        }
    }

    /// The body velocity the robot actually moves with when `u` is the
    /// command it receives and the plant has no lag.
    pub fn applied(&self, u: Command) -> Command {
        self.body_velocity(self.setpoints(self.received(u)))
    }
}

/// A robot with the non-idealities of [`PlantSpec`]. State: ξr (3), then,
/// with a lag, the two actuator states (body velocity or wheel speeds),
/// zero at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotPlant {
    pub spec: PlantSpec,
}

impl Plant for RobotPlant {
    fn dim(&self) -> usize {
        if self.spec.lag.is_some() {
            5
        } else {
            3
        }
    }

    fn initial_state(&self, pose: &Pose, out: &mut [f64]) {
        out[..3].copy_from_slice(&world_to_body(pose));
        for x in &mut out[3..] {
            *x = 0.0;
        }
    }

    #[inline]
    fn rates(&self, state: &[f64], u: Command, out: &mut [f64]) {
        let sp = self.spec.setpoints(self.spec.received(u));
        let vel = match self.spec.lag {
            None => self.spec.body_velocity(sp),
            Some(tau) => {
                let a = [state[3], state[4]];
                out[3] = (sp[0] - a[0]) / tau;
                out[4] = (sp[1] - a[1]) / tau;
                self.spec.body_velocity(a)
            }
        };
        out[..3].copy_from_slice(&body_rates(&[state[0], state[1], state[2]], vel));
    }

    #[inline]
    fn body_pose(&self, state: &[f64]) -> Pose {
        [state[0], state[1], state[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncation_is_turtlebot3_node_int32_times_100() {
        let spec = PlantSpec { command_resolution: Some(0.01), ..PlantSpec::default() };
        for v in [0.2, 0.29, -0.29, 0.005, -0.005, 0.119999, 1.0 / 3.0, -0.257] {
            let want = ((v * 100.0) as i32) as f64 / 100.0;
            assert_eq!(spec.received([v, -v]), [want, -want], "{v}");
        }
    }

    #[test]
    fn sending_for_truncation_reads_back_the_nearest_grid_value() {
        for (x, want) in [(0.129, 0.13), (0.1249, 0.12), (0.23, 0.23), (-0.23, -0.23), (0.004, 0.0), (-0.006, -0.01), (0.57, 0.57)] {
            let (sent, read) = for_truncation(x, 0.01);
            assert_eq!(read, truncated(sent, 0.01));
            // turtlebot3_node's own conversion, int32(v·100)/100.
            assert_eq!(read, ((sent * 100.0) as i32) as f64 / 100.0, "{x}");
            assert!((read - want).abs() < 1e-12, "{x}: read {read}");
            assert!((sent - read).abs() < 1e-7, "{x}: sent {sent}");
        }
        // Without the nudge 0.57 would read as 0.56.
        assert_eq!(truncated(0.57, 0.01), 0.56);
        assert_eq!(for_truncation(f64::NAN, 0.01), (0.0, 0.0));
    }

    #[test]
    fn limits_clamp_after_truncation() {
        let spec = PlantSpec {
            command_resolution: Some(0.01),
            max_linear_speed: Some(0.26),
            max_angular_speed: Some(1.82),
            ..PlantSpec::default()
        };
        assert_eq!(spec.received([0.5, -3.0]), [0.26, -1.82]);
        assert_eq!(spec.received([0.2599, 1.8199]), [0.25, 1.81]);
    }

    #[test]
    fn differential_drive_round_trips_and_clamps_wheels() {
        let spec = PlantSpec { drive: Drive::Differential, ..PlantSpec::default() };
        let u = spec.applied([0.2, 0.5]);
        assert!((u[0] - 0.2).abs() < 1e-15 && (u[1] - 0.5).abs() < 1e-14);
        // Wheel limit 0.26/0.033: pure rotation at 3 rad/s needs 3·0.1435/0.033 = 13 rad/s.
        let lim = PlantSpec { drive: Drive::Differential, max_wheel_speed: Some(0.26 / 0.033), ..PlantSpec::default() };
        let u = lim.applied([0.0, 3.0]);
        assert!((u[1] - 0.26 / 0.1435).abs() < 1e-12, "{}", u[1]);
    }
}
