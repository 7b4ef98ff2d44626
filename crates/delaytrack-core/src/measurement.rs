//! What the controller measures of the robot: exactly its pose, or the pose
//! with seeded Gaussian noise (a motion-capture system is σ ≈ 1 mm and
//! 0.005 rad).
//!
//! Noise is drawn once per integration step and held over it, from a
//! counter-based generator: the draw for step `k` depends only on the seed
//! and `k`, so a run is reproducible bit for bit. The only state is a cache
//! of the last two steps' draws (the simulator asks several times a step),
//! which changes no result.
//!
//! A step's draws are Box–Muller's, through the logarithm and the sine and
//! cosine of a turn of the private module `gaussian`: the project's own
//! arithmetic, so that a seed draws the same noise on every platform.

mod gaussian;

use std::cell::Cell;

use crate::error::ConfigError;
use crate::model::Pose;
use crate::rules::non_negative;

/// Turns the true body-frame state into the measured one.
pub trait Measurement {
    /// Whether the measurement jumps at every grid point (noise drawn per
    /// step and held over it): the simulator then evaluates the end of each
    /// step one-sided, with that step's draw.
    const STEPWISE: bool = false;
    /// Whether this is [`Exact`] (the simulator then may run the loop in
    /// SIMD lanes).
    const EXACT: bool = false;
    /// The measurement during step `step` of the true body-frame state `body`.
    fn measure(&self, step: usize, body: &Pose) -> Pose;
}

/// A perfect sensor.
#[derive(Debug, Clone, Copy, Default)]
pub struct Exact;

impl Measurement for Exact {
    const EXACT: bool = true;

    #[inline(always)]
    fn measure(&self, _step: usize, body: &Pose) -> Pose {
        *body
    }
}

/// Zero-mean Gaussian noise on the world pose: σ `position` (m) on x and y,
/// σ `heading` (rad) on θ.
#[derive(Debug, Clone)]
pub struct PoseNoise {
    position: f64,
    heading: f64,
    seed: u64,
    /// The noise of the last even and the last odd step: the simulator
    /// measures several times per step (every RK stage), going back and
    /// forth between a step and the next, and the draws are the same within
    /// a step.
    last: [Cell<Option<(usize, StepNoise)>>; 2],
}

/// Two noise models are equal when they draw the same noise (the cache
/// aside).
impl PartialEq for PoseNoise {
    fn eq(&self, other: &Self) -> bool {
        (self.position, self.heading, self.seed) == (other.position, other.heading, other.seed)
    }
}

/// One step's noise, in the form [`PoseNoise::measure`] applies it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepNoise {
    /// World-frame position offset, m.
    dx: f64,
    dy: f64,
    /// Heading offset, rad, with its cosine and sine.
    dth: f64,
    cos_dth: f64,
    sin_dth: f64,
}

impl PoseNoise {
    /// Validates σs (finite, ≥ 0).
    pub fn new(position: f64, heading: f64, seed: u64) -> Result<Self, ConfigError> {
        non_negative("noise.position", position)?;
        non_negative("noise.heading", heading)?;
        Ok(Self { position, heading, seed, last: [Cell::new(None), Cell::new(None)] })
    }

    /// The three standard normal draws of step `step`.
    pub fn draws(&self, step: usize) -> [f64; 3] {
        draws_each(&[self.seed], step).map(|d| d[0])
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// σ of x and y (m) and of θ (rad).
    pub fn sigmas(&self) -> (f64, f64) {
        (self.position, self.heading)
    }
}

/// The multipliers of the seed and the step in a step's base word, and
/// the words each of its four hashes is keyed with.
const SEED_MIX: u64 = 0x9E37_79B9_7F4A_7C15;
const STEP_MIX: u64 = 0xD1B5_4A32_D192_ED03;
const WORDS: [u64; 4] = [0, 0x5851_F42D_4C95_7F2D, 0x1405_7B7E_F767_814F, 0x2545_F491_4F6C_DD1D];

/// The three standard normal draws of step `step` for each of `L` seeds
/// ([`PoseNoise::draws`] is one seed's): four SplitMix64 words of the seed
/// and the step, two Box–Muller pairs, the last normal unused. One loop
/// over the seeds without branches, inlined into its caller, so that for
/// several seeds (the packed loop's lanes) it compiles to vector code for
/// the caller's CPU (not through `array::map`, which stays out of line);
/// each seed's draws are the same operations as alone.
#[inline(always)]
pub fn draws_each<const L: usize>(seeds: &[u64; L], step: usize) -> [[f64; L]; 3] {
    let step_word = (step as u64).wrapping_mul(STEP_MIX);
    let mut draws = [[0.0; L]; 3];
    for (l, seed) in seeds.iter().enumerate() {
        let base = seed.wrapping_mul(SEED_MIX) ^ step_word;
        let word = |k: usize| splitmix64(base ^ WORDS[k]);
        let (u1a, u2a) = (unit_open_low(word(0)), unit(word(1)));
        let (u1b, u2b) = (unit_open_low(word(2)), unit(word(3)));
        // Box–Muller: r = √(−2 ln u1), then r cos(2π u2) and r sin(2π u2).
        let (ra, rb) = ((-2.0 * gaussian::ln(u1a)).sqrt(), (-2.0 * gaussian::ln(u1b)).sqrt());
        let (sin_a, cos_a) = gaussian::sin_cos_turn(u2a);
        draws[0][l] = ra * cos_a;
        draws[1][l] = ra * sin_a;
        draws[2][l] = rb * gaussian::sin_cos_turn(u2b).1;
    }
    draws
}

impl PoseNoise {
    fn step_noise(&self, step: usize) -> StepNoise {
        let slot = &self.last[step & 1];
        if let Some((k, n)) = slot.get() {
            if k == step {
                return n;
            }
        }
        let d = self.draws(step);
        let dth = self.heading * d[2];
        let (sin_dth, cos_dth) = crate::fastmath::sin_cos(dth);
        let n = StepNoise { dx: self.position * d[0], dy: self.position * d[1], dth, cos_dth, sin_dth };
        slot.set(Some((step, n)));
        n
    }
}

impl Measurement for PoseNoise {
    const STEPWISE: bool = true;

    /// The body-frame state (4) of the world pose `(x + dx, y + dy, θ + dθ)`,
    /// formed without going through the world frame: with θ' = θ + dθ,
    /// `ξr' = R(−dθ)(xr, yr) + R(−θ')(dx, dy)`, θ' (one sine and cosine a
    /// call; the step's own come from the cache).
    #[inline]
    fn measure(&self, step: usize, body: &Pose) -> Pose {
        let n = self.step_noise(step);
        let th = body[2] + n.dth;
        let (s, c) = crate::fastmath::sin_cos(th);
        let (xr, yr) = (body[0], body[1]);
        [n.cos_dth * xr + n.sin_dth * yr + c * n.dx + s * n.dy, -n.sin_dth * xr + n.cos_dth * yr - s * n.dx + c * n.dy, th]
    }
}

/// A uniform number in [0, 1) for draw `index` of stream `stream` under
/// `seed`: counter-based, so draws need no state and repeat bit for bit.
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    let x = splitmix64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream.wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03),
    );
    (splitmix64(x) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// SplitMix64's output function (Steele, Lea, Flood 2014).
#[inline(always)]
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform in (0, 1] from a word's 53 high bits: never 0 (ln 0 is −∞).
#[inline(always)]
fn unit_open_low(a: u64) -> f64 {
    ((a >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform in [0, 1) from a word's 53 high bits.
#[inline(always)]
fn unit(b: u64) -> f64 {
    (b >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_standard_normal() {
        let noise = PoseNoise::new(1.0, 1.0, 7).unwrap();
        let n = 200_000;
        let (mut sum, mut sq) = ([0.0; 3], [0.0; 3]);
        for k in 0..n {
            let d = noise.draws(k);
            for c in 0..3 {
                sum[c] += d[c];
                sq[c] += d[c] * d[c];
            }
        }
        for c in 0..3 {
            let mean = sum[c] / n as f64;
            let var = sq[c] / n as f64 - mean * mean;
            // Standard errors: mean 1/√n ≈ 0.0022, variance √(2/n) ≈ 0.0032.
            assert!(mean.abs() < 0.01, "component {c}: mean {mean}");
            assert!((var - 1.0).abs() < 0.015, "component {c}: variance {var}");
        }
    }

    #[test]
    fn draws_are_the_generators_to_the_bit() {
        // From an independent implementation of the generator in Python
        // (integers for SplitMix64; Python's IEEE doubles for the uniforms,
        // `math.sqrt`, and the logarithm and the sine and cosine of a turn
        // written out from their formulas), as bit patterns.
        let pinned: [(u64, usize, [u64; 3]); 3] = [
            (0, 0, [0xbfb10f07e59e280e, 0xbfdf98633a9ea413, 0x3f853e5d7cf3da31]),
            (7, 123, [0xbfec30ba83c773cb, 0x3fe582bb4df095c2, 0xbfec3299d3779af3]),
            (u64::MAX, 1 << 20, [0x3ff0fbb8699073c9, 0xbff81e596f805219, 0x3f9a6c47b1c83974]),
        ];
        for (seed, step, bits) in pinned {
            let d = PoseNoise::new(1e-3, 5e-3, seed).unwrap().draws(step);
            assert_eq!(d.map(f64::to_bits), bits, "seed {seed} step {step}: {d:?}");
        }
    }

    #[test]
    fn draws_of_seeds_side_by_side_are_each_seeds_draws() {
        let seeds: [u64; 8] = [0, 1, 7, 42, u64::MAX, 1 << 63, 0x9E37_79B9_7F4A_7C15, 123_456_789];
        let noise = seeds.map(|s| PoseNoise::new(1e-3, 5e-3, s).unwrap());
        for step in (0..2000).chain([1 << 20, usize::MAX]) {
            let each = draws_each(&seeds, step);
            for (l, n) in noise.iter().enumerate() {
                let d = n.draws(step);
                for c in 0..3 {
                    assert_eq!(each[c][l].to_bits(), d[c].to_bits(), "seed {} step {step} draw {c}", seeds[l]);
                }
            }
        }
    }

    #[test]
    fn same_seed_same_draws_other_seed_other_draws() {
        let a = PoseNoise::new(1e-3, 5e-3, 1).unwrap();
        let b = PoseNoise::new(1e-3, 5e-3, 1).unwrap();
        let c = PoseNoise::new(1e-3, 5e-3, 2).unwrap();
        assert_eq!(a.draws(123), b.draws(123));
        assert_ne!(a.draws(123), c.draws(123));
        assert_ne!(a.draws(123), a.draws(124));
    }

    #[test]
    fn measurement_perturbs_the_world_pose_by_sigma() {
        // Through the world frame by hand: (4) there and back.
        use crate::model::{body_to_world, world_to_body};
        let noise = PoseNoise::new(1e-3, 5e-3, 3).unwrap();
        for (k, world) in [(10, [0.3, -0.2, 1.0]), (11, [-0.7, 0.4, -2.9]), (10, [0.1, 0.5, 7.0])] {
            let m = body_to_world(&noise.measure(k, &world_to_body(&world)));
            let d = noise.draws(k);
            assert!((m[0] - (world[0] + 1e-3 * d[0])).abs() < 1e-15, "{k}");
            assert!((m[1] - (world[1] + 1e-3 * d[1])).abs() < 1e-15, "{k}");
            assert!((m[2] - (world[2] + 5e-3 * d[2])).abs() < 1e-15, "{k}");
        }
        assert!(PoseNoise::new(-1.0, 0.0, 0).is_err());
    }
}
