//! The delay the plant applies over a sampled run, when it is not the
//! constant h of (3): a step change at a time (`[delay] change_at`,
//! `change_to`) and a slow drift (`[delay] drift`), as a network's delay
//! does when traffic appears or a buffer fills.
//!
//! The plant's delay at time t (s) is
//!
//! ```text
//! d(t) = max(0, d₀(t) + drift · t),   d₀(t) = actual (t < change_at), change_to (t ≥ change_at)
//! ```
//!
//! and the command in effect at t is the zero-order hold's value at
//! t − d(t): the one the tracker sent at the last tick at or before
//! t − d(t) (none, zero, before the first). For a constant d of m control
//! periods that is the command of m ticks before, the constant-delay loop
//! exactly (`docs/numerics.md`, "Sampled runs and a varying plant delay").

/// A step of the plant's delay: from `at` (s) on, the delay is `to` (s)
/// (plus the drift).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayChange {
    /// When the delay steps, s from the start of the run.
    pub at: f64,
    /// The delay from then on, s.
    pub to: f64,
}

/// The plant's delay over time (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayProfile {
    /// The delay at t = 0, s.
    pub initial: f64,
    /// A step change, if any.
    pub change: Option<DelayChange>,
    /// The rate at which the delay changes, s per s (0: none).
    pub drift: f64,
}

impl DelayProfile {
    /// A delay that never changes, s.
    pub fn constant(delay: f64) -> Self {
        Self { initial: delay, change: None, drift: 0.0 }
    }

    /// True when the delay is the same at every time.
    pub fn is_constant(&self) -> bool {
        self.change.is_none() && self.drift == 0.0
    }

    /// d(t), s (module docs).
    pub fn at(&self, t: f64) -> f64 {
        let base = match self.change {
            Some(c) if t >= c.at => c.to,
            _ => self.initial,
        };
        (base + self.drift * t).max(0.0)
    }

    /// The largest d(t) over [0, `duration`], s: d is piecewise linear, so
    /// it is the largest of its values at the ends of the pieces.
    pub fn max_over(&self, duration: f64) -> f64 {
        let ends = self.at(0.0).max(self.at(duration));
        match self.change {
            // Just before the step, and at it.
            Some(c) if c.at <= duration => ends.max((self.initial + self.drift * c.at).max(0.0)).max(self.at(c.at)),
            _ => ends,
        }
    }

    /// The tick whose command is in effect at time `t` (s) on the control
    /// grid of period `ts` (s): ⌊(t − d(t))/ts⌋, None before the first
    /// tick. The tolerance keeps a delay of whole periods on its tick
    /// despite rounding.
    pub fn tick_in_effect(&self, t: f64, ts: f64) -> Option<usize> {
        let sent = ((t - self.at(t)) / ts + 1e-9).floor();
        (sent >= 0.0).then_some(sent as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_and_a_drift_add() {
        // Hand values: 0.12 s, stepping to 0.15 s at 10 s, drifting 1 ms/s.
        let p = DelayProfile { initial: 0.12, change: Some(DelayChange { at: 10.0, to: 0.15 }), drift: 1e-3 };
        assert!((p.at(0.0) - 0.12).abs() < 1e-15);
        assert!((p.at(9.0) - 0.129).abs() < 1e-15);
        assert!((p.at(10.0) - 0.16).abs() < 1e-15);
        assert!((p.max_over(20.0) - 0.17).abs() < 1e-15);
        assert!(!p.is_constant() && DelayProfile::constant(0.1).is_constant());
    }

    #[test]
    fn the_delay_never_goes_below_zero() {
        let p = DelayProfile { initial: 0.1, change: None, drift: -0.01 };
        assert_eq!(p.at(20.0), 0.0);
        assert!((p.max_over(20.0) - 0.1).abs() < 1e-15);
    }

    #[test]
    fn a_constant_delay_of_whole_periods_holds_the_command_m_ticks_back() {
        let ts = 0.02;
        let p = DelayProfile::constant(0.12);
        for k in 0..2000usize {
            for j in 0..20 {
                let t = k as f64 * ts + j as f64 * ts / 20.0;
                assert_eq!(p.tick_in_effect(t, ts), k.checked_sub(6), "k = {k}, j = {j}");
            }
        }
    }

    #[test]
    fn a_step_down_skips_the_commands_it_overtakes() {
        // From 0.1 s to 0.04 s at t = 1 s, Ts = 0.02 s: just before, the
        // command sent at 0.88 s (tick 44) holds; at 1 s, the one of 0.96 s
        // (tick 48): ticks 45 to 47 are never applied.
        let p = DelayProfile { initial: 0.1, change: Some(DelayChange { at: 1.0, to: 0.04 }), drift: 0.0 };
        assert_eq!(p.tick_in_effect(1.0 - 1e-6, 0.02), Some(44));
        assert_eq!(p.tick_in_effect(1.0, 0.02), Some(48));
        assert_eq!(p.tick_in_effect(0.05, 0.02), None);
    }
}
