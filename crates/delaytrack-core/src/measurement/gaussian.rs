//! The two functions Box–Muller needs for the noise draws, in the
//! project's own arithmetic: the natural logarithm of a uniform in (0, 1]
//! and the sine and cosine of a fraction of a turn.
//!
//! The draws are defined by these operations, not by the C library's
//! `log`, `sin` and `cos`, whose last bits differ between libraries and
//! CPUs: a seed draws the same noise on every platform. Each function is
//! plain IEEE arithmetic without branches (every path computed, the
//! answer selected), so that mapped over an array of several seeds' values
//! it compiles to vector code, each element the same operations as alone.
//! The logarithm is within 1 ulp of `std`'s, the sine and cosine within
//! 2⁻⁵² (1 ulp of 1) of the true values (tested on dense samples).

// fdlibm's logarithm (e_log.c): ln 2 in two parts and the minimax
// coefficients Lg1…Lg7 of 2·atanh(s)/s − 2, as its hex words.
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
const LG1: f64 = f64::from_bits(0x3FE5_5555_5555_5593);
const LG2: f64 = f64::from_bits(0x3FD9_9999_9997_FA04);
const LG3: f64 = f64::from_bits(0x3FD2_4924_9422_9359);
const LG4: f64 = f64::from_bits(0x3FCC_71C5_1D8E_78AF);
const LG5: f64 = f64::from_bits(0x3FC7_4664_96CB_03DE);
const LG6: f64 = f64::from_bits(0x3FC3_9A09_D078_C69F);
const LG7: f64 = f64::from_bits(0x3FC2_F112_DF3E_5244);

/// 2⁵², the double whose last mantissa bit is 1.
const TWO52: f64 = 4_503_599_627_370_496.0;
const MANTISSA: u64 = (1 << 52) - 1;
const EXPONENT_ONE: u64 = 0x3FF0_0000_0000_0000;

/// `ln x` for a positive normal `x` (the draws' uniforms are in
/// [2⁻⁵³, 1]). fdlibm's method: `x = 2ᵏ·m` with `m ∈ [√2/2, √2)`,
/// `f = m − 1`, `s = f/(2 + f)`, `ln m = 2·atanh s = f − (f²/2 − s(f²/2 +
/// R(s²)))`, and `k·ln 2` added in two parts. fdlibm takes this form where
/// `f` is large and a shorter one near 1; here it is taken everywhere
/// (k = 0 makes it fdlibm's k = 0 form exactly), which keeps it within
/// 1 ulp (tested).
#[inline(always)]
pub(super) fn ln(x: f64) -> f64 {
    let bits = x.to_bits();
    let mantissa = bits & MANTISSA;
    // Whether m ≥ √2 with the exponent of 1: fdlibm's test on the top 20
    // mantissa bits (they carry into bit 52 from 0x6A09C on); m is then
    // halved and k one higher.
    let halve = (mantissa + (0x95F64 << 32)) & (1 << 52);
    let m = f64::from_bits(mantissa | (halve ^ EXPONENT_ONE));
    // k from the biased exponent without an integer conversion: the
    // exponent's bits below 2⁵²'s, less 2⁵² and the bias (exact).
    let biased = (bits >> 52) + (halve >> 52);
    let k = f64::from_bits(TWO52.to_bits() | biased) - (TWO52 + 1023.0);
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
}

/// `(sin 2πu, cos 2πu)` for `u ∈ [0, 1)`: `4u = n + t` with `n` the
/// nearest quarter turn and `|t| ≤ 1/2` (both exact), fdlibm's kernels of
/// `x = t·π/2` (`|x| ≤ π/4`, no reduction of a rounded 2πu), and the
/// quadrant of `n` by symmetry.
#[inline(always)]
pub(super) fn sin_cos_turn(u: f64) -> (f64, f64) {
    let quarters = 4.0 * u;
    let n = (quarters + crate::fastmath::TOINT) - crate::fastmath::TOINT;
    let x = (quarters - n) * std::f64::consts::FRAC_PI_2;
    let (s, c) = (crate::fastmath::k_sin_sinc(x).0, crate::fastmath::k_cos(x, 0.0));
    // sin(nπ/2 + x), cos(nπ/2 + x) for n = 0…4 (4 is 0).
    let odd = (n == 1.0) | (n == 3.0);
    let (sin, cos) = if odd { (c, s) } else { (s, c) };
    let sin = if (n == 2.0) | (n == 3.0) { -sin } else { sin };
    let cos = if (n == 1.0) | (n == 2.0) { -cos } else { cos };
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in ulps between two finite doubles of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    /// A counter-based stream of words for the samples (SplitMix64's).
    fn words(n: u64) -> impl Iterator<Item = u64> {
        (0..n).map(|k| super::super::splitmix64(k.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
    }

    #[test]
    fn ln_is_within_an_ulp_of_std() {
        // The draws' uniforms (53-bit, (0, 1]), every binade down to 2⁻⁵³,
        // and the edges: 1, the smallest uniform, both sides of √2/2 and
        // of 1, and values past 1 (the function's form holds for any k).
        let uniforms = words(400_000).map(|w| ((w >> 11) + 1) as f64 / TWO52 / 2.0);
        let binades = words(60_000).map(|w| f64::from_bits((w & MANTISSA) | ((1023 - (w >> 58) % 54) << 52)));
        let edges = [1.0, 2f64.powi(-53), 0.5f64.sqrt(), 2f64.sqrt(), 1.0 - f64::EPSILON / 2.0, 1.0 + f64::EPSILON, 2.0, 1e300, 3.7];
        let nudged = edges.into_iter().flat_map(|x: f64| [f64::from_bits(x.to_bits() - 1), x, f64::from_bits(x.to_bits() + 1)]);
        let mut worst = 0;
        for x in uniforms.chain(binades).chain(nudged) {
            let (ours, std) = (ln(x), x.ln());
            assert!(ours == std || (ours.signum() == std.signum() && ulps(ours, std) <= 1), "ln({x:e}) = {ours:e}, std {std:e}");
            worst = worst.max(ulps(ours, std));
        }
        assert_eq!(ln(1.0).to_bits(), 0, "ln 1 = +0 exactly");
        assert!(worst <= 1);
    }

    #[test]
    fn sin_cos_of_a_turn_is_within_an_ulp_of_the_true_values() {
        // Against std's sine and cosine of 2πu taken in two parts
        // (2π·u exactly as hi + lo, the tail through the derivative), at
        // 53-bit uniforms and the quarter turns' edges.
        let tau_lo = 2.449_293_598_294_706_4e-16; // 2π − TAU
        let uniforms = words(400_000).map(|w| (w >> 11) as f64 / TWO52 / 2.0);
        let quarters = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0 - f64::EPSILON / 2.0];
        let nudged =
            quarters.into_iter().flat_map(|u: f64| [f64::from_bits(u.to_bits().saturating_sub(1)), u, f64::from_bits(u.to_bits() + 1)]);
        for u in uniforms.chain(nudged).filter(|u| *u < 1.0) {
            let (s, c) = sin_cos_turn(u);
            let hi = std::f64::consts::TAU * u;
            let lo = std::f64::consts::TAU.mul_add(u, -hi) + tau_lo * u;
            let (ts, tc) = hi.sin_cos();
            let (ts, tc) = (ts + tc * lo, tc - ts * lo);
            // Within an ulp of 1 (the largest value), as fdlibm's kernels.
            assert!((s - ts).abs() <= f64::EPSILON && (c - tc).abs() <= f64::EPSILON, "u = {u:e}: ({s:e}, {c:e}) against ({ts:e}, {tc:e})");
            assert!(s.abs() <= 1.0 && c.abs() <= 1.0);
        }
        assert_eq!(sin_cos_turn(0.0), (0.0, 1.0));
        assert_eq!(sin_cos_turn(0.25), (1.0, 0.0));
        assert_eq!(sin_cos_turn(0.5), (0.0, -1.0));
        assert_eq!(sin_cos_turn(0.75), (-1.0, 0.0));
    }
}
