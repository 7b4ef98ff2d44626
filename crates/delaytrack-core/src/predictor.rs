//! Predictors: estimates of the body-frame state `h` seconds ahead.
//!
//! A predictor is a (possibly empty) delay-differential state driven by the
//! measured state `ξr(t)` and the past commands. The closed-loop simulator
//! and the discrete tracker both drive predictors through [`Past`], which
//! hides how the past is stored.

use crate::error::ConfigError;
use crate::model::{Command, Pose};
use crate::rules::positive_triples;

/// Which predictor feeds the law.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    /// The law acts on the measured state; the delay is ignored.
    None,
    /// The chain (10)–(12).
    Subpredictor,
    /// The measured pose carried forward over the last h of commands
    /// ([`crate::baselines::OpenLoopPredictor`]).
    OpenLoop,
    /// The predictor-observer of the paper's reference \[25\]
    /// ([`crate::baselines::AlvarezAguirrePredictor`]).
    AlvarezAguirre,
}

impl PredictorKind {
    /// Parses the scenario spelling.
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        match s {
            "none" => Ok(Self::None),
            "subpredictor" => Ok(Self::Subpredictor),
            "open-loop" => Ok(Self::OpenLoop),
            "alvarez-aguirre" => Ok(Self::AlvarezAguirre),
            other => Err(ConfigError::new(
                "predictor.kind",
                format!("unknown predictor {other:?} (expected \"subpredictor\", \"none\", \"open-loop\" or \"alvarez-aguirre\")"),
            )),
        }
    }
}

/// The stored past, as seen from the current evaluation time `t`. Lags are
/// counted in integration steps (the simulator's or the tracker's), so a
/// predictor asks for `u(t − lag·Δ)` or its own state at `t − lag·Δ`.
pub trait Past {
    /// The command `u(t − lag·Δ)`; `lag = 0` is the command being computed
    /// now. Before t = 0 the robot was at rest: `u = 0`.
    fn input(&self, lag: usize) -> Command;
    /// The predictor's own state at `t − lag·Δ` (`lag ≥ 1`); before t = 0 it
    /// is its value at t = 0.
    fn state(&self, lag: usize) -> &[f64];
}

/// How the predictor state starts at t = 0 (and before it: docs/numerics.md, "Histories before t = 0").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialPrediction {
    /// `ŵj(0) = 0` for every stage.
    Zero,
    /// `ŵj(0) = ξr(0)`, the measured body-frame state.
    Measured,
}

impl InitialPrediction {
    /// Parses the scenario spelling (`"zero"`, `"measured"`).
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        match s {
            "zero" => Ok(Self::Zero),
            "measured" => Ok(Self::Measured),
            other => Err(ConfigError::new(
                "predictor.initial",
                format!("unknown initial prediction {other:?} (expected \"zero\" or \"measured\")"),
            )),
        }
    }
}

/// An estimator of the body-frame state `ξr(t + h)`.
pub trait Predictor {
    /// Length of the predictor's state vector.
    fn dim(&self) -> usize;
    /// Number of chain stages reported in outputs (the state is `3 × stages`
    /// for a chain; 0 for predictors without stage states).
    fn stages(&self) -> usize;
    /// The state at t = 0 given the measured body-frame state `ξr(0)`.
    fn initial_state(&self, measured: &Pose, out: &mut [f64]);
    /// The state's time derivative at the current time.
    fn rates<P: Past>(&self, measured: &Pose, state: &[f64], past: &P, out: &mut [f64]);
    /// The predicted body-frame state `ξ̂r(t + h)` the control law acts on.
    fn prediction(&self, measured: &Pose, state: &[f64]) -> Pose;
    /// The largest lag, in steps, that [`Predictor::rates`] asks of [`Past`].
    fn max_lag(&self) -> usize;
    /// Step indices `k ≥ 1` at which the state's derivative may jump (where
    /// a delayed input reaches the command jump at t = 0). The simulator
    /// keeps a one-sided derivative there so interpolation stays exact.
    fn derivative_jumps(&self) -> Vec<usize>;
    /// The chain (10)–(12) this predictor is, if it is one (the simulator
    /// then may run it in SIMD lanes).
    fn as_chain(&self) -> Option<&SubpredictorChain> {
        None
    }
}

/// No prediction: the law acts on the measured state, the delay ignored.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoPredictor;

impl Predictor for NoPredictor {
    fn dim(&self) -> usize {
        0
    }
    fn stages(&self) -> usize {
        0
    }
    fn initial_state(&self, _measured: &Pose, _out: &mut [f64]) {}
    fn rates<P: Past>(&self, _measured: &Pose, _state: &[f64], _past: &P, _out: &mut [f64]) {}
    #[inline]
    fn prediction(&self, measured: &Pose, _state: &[f64]) -> Pose {
        *measured
    }
    fn max_lag(&self) -> usize {
        0
    }
    fn derivative_jumps(&self) -> Vec<usize> {
        Vec::new()
    }
}

/// The chain of `n` non-linear sub-predictors (10)–(12).
///
/// Stage `j = 1..n` estimates `ξr(t + j h̄)`, `h̄ = h/n`:
///
/// ```text
/// ŵj1' = v_j + ω_j ŵj2 + λj1 (r_j1(t) − ŵj1(t − h̄))
/// ŵj2' = −ω_j ŵj1      + λj2 (r_j2(t) − ŵj2(t − h̄))
/// ŵj3' = ω_j           + λj3 (r_j3(t) − ŵj3(t − h̄))
/// ```
///
/// with `u_j(t) = u(t − (n − j) h̄)`, `r_1 = ξr(t)` and `r_j = ŵ_{j−1}(t)`;
/// the bracket is the delayed injection error `e_wj(t − h̄)` (Remark 1).
/// The state is `[ŵ1, …, ŵn]`, three numbers per stage, body frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SubpredictorChain {
    gains: Vec<[f64; 3]>,
    initial: InitialPrediction,
    /// h̄ in steps of the driving integrator or tracker.
    steps_per_stage: usize,
}

impl SubpredictorChain {
    /// A chain with one gain triple `(λj1, λj2, λj3)` (1/s) per stage and
    /// `h̄ = steps_per_stage · Δ`.
    pub fn new(gains: Vec<[f64; 3]>, initial: InitialPrediction, steps_per_stage: usize) -> Result<Self, ConfigError> {
        if gains.is_empty() {
            return Err(ConfigError::new("predictor.stages", "must be at least 1"));
        }
        positive_triples("predictor.gains", &gains)?;
        if steps_per_stage == 0 {
            return Err(ConfigError::new("simulation.step", "h/n must span at least one step"));
        }
        Ok(Self { gains, initial, steps_per_stage })
    }

    /// Number of stages `n`.
    pub fn len(&self) -> usize {
        self.gains.len()
    }

    /// Always false: a chain has at least one stage.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The gain triples, one per stage.
    pub fn gains(&self) -> &[[f64; 3]] {
        &self.gains
    }

    /// h̄ in steps of the driving integrator or tracker.
    pub fn steps_per_stage(&self) -> usize {
        self.steps_per_stage
    }
}

impl Predictor for SubpredictorChain {
    fn dim(&self) -> usize {
        3 * self.gains.len()
    }

    fn stages(&self) -> usize {
        self.gains.len()
    }

    fn initial_state(&self, measured: &Pose, out: &mut [f64]) {
        let w0 = match self.initial {
            InitialPrediction::Zero => [0.0; 3],
            InitialPrediction::Measured => *measured,
        };
        for stage in out.chunks_exact_mut(3) {
            stage.copy_from_slice(&w0);
        }
    }

    #[inline]
    fn rates<P: Past>(&self, measured: &Pose, state: &[f64], past: &P, out: &mut [f64]) {
        chain_rates(&self.gains, self.steps_per_stage, measured, state, past, out);
    }

    #[inline]
    fn prediction(&self, _measured: &Pose, state: &[f64]) -> Pose {
        let k = state.len() - 3;
        [state[k], state[k + 1], state[k + 2]]
    }

    fn max_lag(&self) -> usize {
        // u(t − (n−1)h̄) for stage 1 and ŵj(t − h̄) for every stage.
        self.steps_per_stage * (self.gains.len() - 1).max(1)
    }

    fn derivative_jumps(&self) -> Vec<usize> {
        // Stage j's input u(t − (n−j)h̄) jumps when t − (n−j)h̄ = 0.
        let n = self.gains.len();
        (1..n).map(|k| k * self.steps_per_stage).collect()
    }

    fn as_chain(&self) -> Option<&SubpredictorChain> {
        Some(self)
    }
}

/// The chain's right-hand side (10)–(12), stage by stage; `gains.len()` is
/// n and `m` the steps per h̄. Stage j (0-based here) reads
/// `u(t − (n − 1 − j) h̄)`, its own state at `t − h̄` and the stage before
/// it now (`r_1 = ξr`).
#[inline(always)]
fn chain_rates<P: Past>(gains: &[[f64; 3]], m: usize, measured: &Pose, state: &[f64], past: &P, out: &mut [f64]) {
    let n = gains.len();
    let delayed = past.state(m);
    let mut r = *measured;
    let stages = state.chunks_exact(3).zip(out.chunks_exact_mut(3)).zip(delayed.chunks_exact(3)).zip(gains);
    for (j, (((w, o), wd), l)) in stages.enumerate() {
        let u = past.input((n - 1 - j) * m);
        o[0] = u[0] + u[1] * w[1] + l[0] * (r[0] - wd[0]);
        o[1] = -u[1] * w[0] + l[1] * (r[1] - wd[1]);
        o[2] = u[1] + l[2] * (r[2] - wd[2]);
        r = [w[0], w[1], w[2]];
    }
}

/// A [`SubpredictorChain`] with its stage count `N` fixed at compile time.
///
/// The same predictor, number for number; with `dim()` a constant the
/// simulator's state vectors have a known length, so its loops unroll and
/// its copies become plain moves. [`crate::simulate`] runs the usual stage
/// counts through it.
#[derive(Debug, Clone)]
pub(crate) struct FixedChain<const N: usize> {
    gains: [[f64; 3]; N],
    chain: SubpredictorChain,
}

impl<const N: usize> FixedChain<N> {
    /// `Some` when `chain` has exactly `N` stages.
    pub(crate) fn new(chain: &SubpredictorChain) -> Option<Self> {
        let gains = chain.gains.as_slice().try_into().ok()?;
        Some(Self { gains, chain: chain.clone() })
    }
}

impl<const N: usize> Predictor for FixedChain<N> {
    #[inline(always)]
    fn dim(&self) -> usize {
        3 * N
    }
    fn stages(&self) -> usize {
        N
    }
    fn initial_state(&self, measured: &Pose, out: &mut [f64]) {
        self.chain.initial_state(measured, out)
    }
    #[inline(always)]
    fn rates<P: Past>(&self, measured: &Pose, state: &[f64], past: &P, out: &mut [f64]) {
        // The same sums as `chain_rates`, on arrays of known length (one
        // length check each, then an unrolled loop).
        let m = self.chain.steps_per_stage;
        let w: &[[f64; 3]; N] = state.as_chunks().0.try_into().expect("3N state");
        let wd: &[[f64; 3]; N] = past.state(m).as_chunks().0.try_into().expect("3N state");
        let o: &mut [[f64; 3]; N] = out.as_chunks_mut().0.try_into().expect("3N rates");
        let mut r = *measured;
        for j in 0..N {
            let (u, w, wd, l) = (past.input((N - 1 - j) * m), w[j], wd[j], self.gains[j]);
            o[j] = [u[0] + u[1] * w[1] + l[0] * (r[0] - wd[0]), -u[1] * w[0] + l[1] * (r[1] - wd[1]), u[1] + l[2] * (r[2] - wd[2])];
            r = w;
        }
    }
    #[inline(always)]
    fn prediction(&self, _measured: &Pose, state: &[f64]) -> Pose {
        [state[3 * N - 3], state[3 * N - 2], state[3 * N - 1]]
    }
    fn max_lag(&self) -> usize {
        self.chain.max_lag()
    }
    fn derivative_jumps(&self) -> Vec<usize> {
        self.chain.derivative_jumps()
    }
    fn as_chain(&self) -> Option<&SubpredictorChain> {
        Some(&self.chain)
    }
}
