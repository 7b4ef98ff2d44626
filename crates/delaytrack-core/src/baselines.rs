//! Baseline predictors to compare the chain with (docs/paper.md): the
//! open-loop predictor most robot stacks use, and the
//! predictor-observer of the paper's reference \[25\].
//!
//! Both estimate ξr(t + h) for the design delay `h` and plug into the same
//! law (37), so that only the prediction differs between methods.

use crate::error::ConfigError;
use crate::model::{body_to_world, world_to_body, Pose};
use crate::predictor::{InitialPrediction, Past, Predictor};
use crate::rules::positive_entries;

/// Open-loop prediction: the measured pose carried forward over the
/// commands of the last `h` seconds (what Autoware's MPC and Nav2's MPPI
/// do with their command queues).
///
/// Written as a delay-differential state so it integrates to fourth order
/// with everything else: `D(t) ∈ SE(2)`, the displacement that the commands
/// `u(s), s ∈ [t − h, t]` produce in the robot's frame, obeys
///
/// ```text
/// Ḋ = D ξ̂(u(t)) − ξ̂(u(t − h)) D,    D(0) = I  (u = 0 before t = 0),
/// ```
///
/// with `ξ̂(v, ω)` the unicycle's twist. In coordinates `D = (dx, dy, dθ)`:
/// `dθ' = ω(t) − ω(t−h)`, `dx' = v(t) cos dθ − v(t−h) + ω(t−h) dy`,
/// `dy' = v(t) sin dθ − ω(t−h) dx`. The prediction is the measured pose
/// composed with it, `X̂(t + h) = X(t) ∘ D(t)`: exact with an exact model and
/// an exact measurement, and re-anchored on the measurement at every instant
/// (no convergence transient, no filtering of noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopPredictor {
    /// The design delay `h` in steps of the driving integrator or tracker.
    delay_steps: usize,
}

impl OpenLoopPredictor {
    /// An open-loop predictor over `delay_steps ≥ 1` steps.
    pub fn new(delay_steps: usize) -> Result<Self, ConfigError> {
        if delay_steps == 0 {
            return Err(ConfigError::new("delay.input", "must span at least one step"));
        }
        Ok(Self { delay_steps })
    }
}

impl Predictor for OpenLoopPredictor {
    fn dim(&self) -> usize {
        3
    }
    fn stages(&self) -> usize {
        0
    }
    fn initial_state(&self, _measured: &Pose, out: &mut [f64]) {
        out.copy_from_slice(&[0.0; 3]);
    }
    #[inline]
    fn rates<P: Past>(&self, _measured: &Pose, d: &[f64], past: &P, out: &mut [f64]) {
        let u = past.input(0);
        let ud = past.input(self.delay_steps);
        let (s, c) = d[2].sin_cos();
        out[0] = u[0] * c - ud[0] + ud[1] * d[1];
        out[1] = u[0] * s - ud[1] * d[0];
        out[2] = u[1] - ud[1];
    }
    #[inline]
    fn prediction(&self, measured: &Pose, d: &[f64]) -> Pose {
        let x = body_to_world(measured);
        let (s, c) = x[2].sin_cos();
        world_to_body(&[x[0] + c * d[0] - s * d[1], x[1] + s * d[0] + c * d[1], x[2] + d[2]])
    }
    fn max_lag(&self) -> usize {
        self.delay_steps
    }
    fn derivative_jumps(&self) -> Vec<usize> {
        vec![self.delay_steps]
    }
}

/// The predictor-observer of the paper's reference \[25\] (Alvarez-Aguirre,
/// van de Wouw, Oguchi, Nijmeijer, IEEE TCST 22(6), 2014), as reconstructed
/// here: the anticipating-synchronization predictor of Oguchi and Nijmeijer
/// applied to the unicycle (1) in world coordinates, one stage over the
/// whole delay:
///
/// ```text
/// x̂' = v(t) cos θ̂ + kx (x(t) − x̂(t − h))
/// ŷ' = v(t) sin θ̂ + ky (y(t) − ŷ(t − h))
/// θ̂' = ω(t)       + kθ (θ(t) − θ̂(t − h))
/// ```
///
/// Assumptions (the text of \[25\] was not at hand in full): the injection is
/// the delayed own estimate against the current measurement, as in
/// Oguchi–Nijmeijer, with constant diagonal gains; the states are world
/// coordinates, which is why its convergence depends on the robot's speed
/// (Remark 2 of the paper) where the chain's body-frame form does not. \[25\]'s
/// own cascaded tracking controller is not reproduced: the same law (37)
/// acts on every predictor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlvarezAguirrePredictor {
    gains: [f64; 3],
    initial: InitialPrediction,
    delay_steps: usize,
}

impl AlvarezAguirrePredictor {
    /// A predictor with gains `(kx, ky, kθ)` (1/s, > 0) over `delay_steps ≥ 1`.
    pub fn new(gains: [f64; 3], initial: InitialPrediction, delay_steps: usize) -> Result<Self, ConfigError> {
        positive_entries("predictor.gains", &gains)?;
        if delay_steps == 0 {
            return Err(ConfigError::new("delay.input", "must span at least one step"));
        }
        Ok(Self { gains, initial, delay_steps })
    }
}

impl Predictor for AlvarezAguirrePredictor {
    fn dim(&self) -> usize {
        3
    }
    fn stages(&self) -> usize {
        0
    }
    fn initial_state(&self, measured: &Pose, out: &mut [f64]) {
        let w = match self.initial {
            InitialPrediction::Zero => [0.0; 3],
            InitialPrediction::Measured => body_to_world(measured),
        };
        out.copy_from_slice(&w);
    }
    #[inline]
    fn rates<P: Past>(&self, measured: &Pose, z: &[f64], past: &P, out: &mut [f64]) {
        let u = past.input(0);
        let zd = past.state(self.delay_steps);
        let x = body_to_world(measured);
        let (s, c) = z[2].sin_cos();
        let k = &self.gains;
        out[0] = u[0] * c + k[0] * (x[0] - zd[0]);
        out[1] = u[0] * s + k[1] * (x[1] - zd[1]);
        out[2] = u[1] + k[2] * (x[2] - zd[2]);
    }
    #[inline]
    fn prediction(&self, _measured: &Pose, z: &[f64]) -> Pose {
        world_to_body(&[z[0], z[1], z[2]])
    }
    fn max_lag(&self) -> usize {
        self.delay_steps
    }
    fn derivative_jumps(&self) -> Vec<usize> {
        Vec::new()
    }
}
