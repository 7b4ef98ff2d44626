//! What the packed loop's chain measures of each lane's pose: the pose
//! itself ([`Exact`]), or the pose with each lane's own seeded noise
//! ([`NoisyLanes`]), formed lane by lane as [`PoseNoise::measure`] forms it
//! alone, operation for operation, so that a noisy lane is its run through
//! the portable integrator bit for bit, as an exact one is.
//!
//! The noise is drawn once per step and held over it (the measurement jumps
//! at every grid point: [`PackedMeasurement::STEPWISE`]). Every lane draws
//! from its own seed, the lanes side by side (`measurement::draws_each`:
//! the hashing, the uniforms and Box–Muller's logarithm, square root, sine
//! and cosine, all in vectors and all the project's own arithmetic), and
//! what the loop evaluates several times a step (the rotation by the
//! measured heading) is in the lanes too.

use super::{sin_cos_lanes, Lanes, Mask, Pack, LANES};
use crate::measurement::{draws_each, Exact, PoseNoise};

/// The measurement of each lane's true body-frame state, as the packed
/// loop asks for it.
pub trait PackedMeasurement {
    /// As [`crate::measurement::Measurement::STEPWISE`]: the measurement
    /// jumps at every grid point, and the loop then evaluates every step's
    /// end one-sided.
    const STEPWISE: bool;
    /// Makes step `step`'s draws ready. The loop calls it for steps 0, 1,
    /// 2, … in order, each before it measures during that step; the step
    /// before stays ready.
    fn draw(&mut self, step: usize);
    /// Each lane's measurement during step `step` of its true body-frame
    /// state `body` (m, m, rad).
    fn measure<V: Pack>(&self, step: usize, body: [V; 3]) -> [V; 3];
    /// From now on the lanes of `to` draw what lane `from` draws (a lane
    /// refilled with a copy of a running lane follows that lane's run).
    fn copy_lane(&mut self, from: usize, to: Mask);
}

impl PackedMeasurement for Exact {
    const STEPWISE: bool = false;

    #[inline(always)]
    fn draw(&mut self, _step: usize) {}

    #[inline(always)]
    fn measure<V: Pack>(&self, _step: usize, body: [V; 3]) -> [V; 3] {
        body
    }

    fn copy_lane(&mut self, _from: usize, _to: Mask) {}
}

/// One step's noise of every lane (`measurement::StepNoise` of each).
#[derive(Debug, Clone, Copy, Default)]
struct StepLanes {
    /// World-frame position offsets, m.
    dx: Lanes,
    dy: Lanes,
    /// Heading offsets, rad, with their cosines and sines.
    dth: Lanes,
    cos_dth: Lanes,
    sin_dth: Lanes,
}

/// Each lane's [`PoseNoise`] (its own σs and seed) and the noise of the
/// last two steps, step `k`'s in slot `k mod 2`.
#[derive(Debug, Clone)]
pub struct NoisyLanes {
    seeds: [u64; LANES],
    /// σ of x and y (m) and of θ (rad).
    position: Lanes,
    heading: Lanes,
    slots: [StepLanes; 2],
}

impl NoisyLanes {
    /// Lane `l` measured through `noise[l]`, one for each of [`LANES`].
    pub fn new(noise: &[PoseNoise]) -> Self {
        assert_eq!(noise.len(), LANES, "a noise model for every lane");
        let sigma = |l: usize| noise[l].sigmas();
        Self {
            seeds: std::array::from_fn(|l| noise[l].seed()),
            position: Lanes(std::array::from_fn(|l| sigma(l).0)),
            heading: Lanes(std::array::from_fn(|l| sigma(l).1)),
            slots: [StepLanes::default(); 2],
        }
    }
}

impl PackedMeasurement for NoisyLanes {
    const STEPWISE: bool = true;

    /// `PoseNoise::step_noise` of each lane: σ times its draws, and the
    /// heading offset's sine and cosine (`fastmath::sin_cos`, in lanes).
    /// Inlined, so that it is compiled for the loop's CPU.
    #[inline(always)]
    fn draw(&mut self, step: usize) {
        let [a, b, c] = draws_each(&self.seeds, step);
        let slot = &mut self.slots[step & 1];
        (slot.dx, slot.dy, slot.dth) = (self.position * Lanes(a), self.position * Lanes(b), self.heading * Lanes(c));
        (slot.sin_dth, slot.cos_dth) = sin_cos_lanes(slot.dth);
    }

    /// [`PoseNoise::measure`] of each lane: with θ' = θ + dθ,
    /// `R(−dθ)(xr, yr) + R(−θ')(dx, dy)` and θ', its sums in its order.
    #[inline(always)]
    fn measure<V: Pack>(&self, step: usize, body: [V; 3]) -> [V; 3] {
        let n = &self.slots[step & 1];
        let load = |l: Lanes| V::from_array(l.0);
        let (dx, dy, cos_dth, sin_dth) = (load(n.dx), load(n.dy), load(n.cos_dth), load(n.sin_dth));
        let th = body[2] + load(n.dth);
        let (s, c) = sin_cos_lanes(th);
        let (xr, yr) = (body[0], body[1]);
        [cos_dth * xr + sin_dth * yr + c * dx + s * dy, -sin_dth * xr + cos_dth * yr - s * dx + c * dy, th]
    }

    fn copy_lane(&mut self, from: usize, to: Mask) {
        for l in (0..LANES).filter(|&l| to[l]) {
            self.seeds[l] = self.seeds[from];
        }
        let noise = self.slots.iter_mut().flat_map(|s| [&mut s.dx, &mut s.dy, &mut s.dth, &mut s.cos_dth, &mut s.sin_dth]);
        for v in noise.chain([&mut self.position, &mut self.heading]) {
            *v = v.pick(to, Lanes::splat(v.0[from]));
        }
    }
}
