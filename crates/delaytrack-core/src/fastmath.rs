//! Inlinable `sin`/`cos`/`atan2` for the simulator's hot path.
//!
//! The closed loop evaluates a handful of sines, cosines and arctangents per
//! RK step (the law's `e3`, the reference's `pt` and heading, the recorder's
//! world pose). Through libm each is an opaque call; here they are the
//! classic fdlibm algorithms (as ported by musl: Cody–Waite reduction by π/2
//! in up to three parts, the minimax kernels on [−π/4, π/4], and the
//! table-based `atan`), which are accurate to below 1 ulp, written so that
//! they inline. The tests compare them with `std` over many points and
//! require agreement within 2 ulp (the observed worst case is 1 ulp).
//!
//! Arguments beyond the medium reduction range (|x| ≥ 2²⁰·π/2) and
//! non-finite ones go to `std`.

// The constants are fdlibm's decimal spellings, digit for digit (a test
// checks their bit patterns against fdlibm's hex words).
#![allow(clippy::excessive_precision, clippy::approx_constant)]

// fdlibm's kernel coefficients (musl src/math/__sin.c, __cos.c).
pub(crate) const S1: f64 = -1.666_666_666_666_663_243_48e-01;
pub(crate) const S2: f64 = 8.333_333_333_322_489_461_24e-03;
pub(crate) const S3: f64 = -1.984_126_982_985_794_931_34e-04;
pub(crate) const S4: f64 = 2.755_731_370_707_006_767_89e-06;
pub(crate) const S5: f64 = -2.505_076_025_340_686_341_95e-08;
pub(crate) const S6: f64 = 1.589_690_995_211_550_102_21e-10;

pub(crate) const C1: f64 = 4.166_666_666_666_660_190_37e-02;
pub(crate) const C2: f64 = -1.388_888_888_887_410_957_49e-03;
pub(crate) const C3: f64 = 2.480_158_728_947_672_941_78e-05;
pub(crate) const C4: f64 = -2.755_731_435_139_066_330_35e-07;
pub(crate) const C5: f64 = 2.087_572_321_298_174_827_90e-09;
pub(crate) const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `sin(x + y)` for `|x + y| ≤ π/4`, `y` the tail of a reduced argument.
#[inline(always)]
fn k_sin(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    x - ((z * (0.5 * y - v * r) - y) - v * S1)
}

/// `(sin x, sin(x)/x)` for `|x| ≤ π/4` (no tail). `sin x = x + x³ q(x²)`,
/// so the quotient is `1 + x² q(x²)`, without a division.
#[inline(always)]
pub(crate) fn k_sin_sinc(x: f64) -> (f64, f64) {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let q = S1 + z * r;
    (x + (z * x) * q, 1.0 + z * q)
}

/// `cos(x + y)` for `|x + y| ≤ π/4`.
#[inline(always)]
pub(crate) fn k_cos(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

pub(crate) const TOINT: f64 = 1.5 / f64::EPSILON;
pub(crate) const INVPIO2: f64 = 6.366_197_723_675_813_824_33e-01;
pub(crate) const PIO4: f64 = 0.785_398_163_397_448_3;
pub(crate) const PIO2_1: f64 = 1.570_796_326_734_125_614_17e+00; // first 33 bits of π/2
pub(crate) const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11; // π/2 − PIO2_1
const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11; // next 33 bits
const PIO2_2T: f64 = 2.022_266_248_795_950_631_54e-21;
const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21; // next 33 bits
const PIO2_3T: f64 = 8.478_427_660_368_899_569_97e-32;

/// Biased exponent of `x`.
#[inline(always)]
fn exponent(x: f64) -> i32 {
    ((x.to_bits() >> 52) & 0x7ff) as i32
}

/// `x = n·π/2 + (y0 + y1)` with `|y0 + y1| ≤ π/4`, for `|x| < 2²⁰·π/2`
/// (fdlibm's medium case: good to 151 bits of π/2, so exact to rounding
/// even next to multiples of π/2).
#[inline(always)]
fn rem_pio2(x: f64) -> (i32, f64, f64) {
    let mut f = x * INVPIO2 + TOINT - TOINT;
    let mut r = x - f * PIO2_1;
    let mut w = f * PIO2_1T;
    // Only under directed rounding can the nearest n be off by one.
    if r - w < -PIO4 {
        f -= 1.0;
        r = x - f * PIO2_1;
        w = f * PIO2_1T;
    } else if r - w > PIO4 {
        f += 1.0;
        r = x - f * PIO2_1;
        w = f * PIO2_1T;
    }
    let mut y0 = r - w;
    let ex = exponent(x);
    if ex - exponent(y0) > 16 {
        // Heavy cancellation: the next 33 bits of π/2.
        let t = r;
        w = f * PIO2_2;
        r = t - w;
        w = f * PIO2_2T - ((t - r) - w);
        y0 = r - w;
        if ex - exponent(y0) > 49 {
            let t = r;
            w = f * PIO2_3;
            r = t - w;
            w = f * PIO2_3T - ((t - r) - w);
            y0 = r - w;
        }
    }
    (f as i32, y0, (r - y0) - w)
}

/// Below this `|x|`, `sin x` rounds to `x` and `cos x` (and `sin(x)/x`) to 1:
/// `x²/2 < 2⁻⁵⁴`, half an ulp below 1.
pub(crate) const TINY: f64 = 1e-8;

/// Below this `|x|` the medium reduction applies (2²⁰·π/2).
pub(crate) const MEDIUM: f64 = 1_647_099.0;

/// `(sin x, cos x)`, within 1 ulp of the correctly rounded values.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let a = x.abs();
    if a <= PIO4 {
        if a < TINY {
            return (x, 1.0);
        }
        return (k_sin_sinc(x).0, k_cos(x, 0.0));
    }
    if a.is_nan() || a >= MEDIUM {
        return libm_sin_cos(x);
    }
    let (n, y0, y1) = rem_pio2(x);
    let (s, c) = (k_sin(y0, y1), k_cos(y0, y1));
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// The C library's `(sin x, cos x)`, for [`sin_cos`]'s far and non-finite
/// arguments. Out of line on purpose: inlined, the compiler may compute it
/// ahead of the branch that needs it (the library's sine and cosine have no
/// side effects), a call on every evaluation; it once did so in a recorder
/// of the loop's rows, at 120 instructions a row.
#[cold]
#[inline(never)]
fn libm_sin_cos(x: f64) -> (f64, f64) {
    x.sin_cos()
}

/// `(sin x, cos x, sin(x)/x)` with `sinc(0) = 1`, for the tracking law
/// (37), which needs all three of `e3`. For `|x| ≤ π/4` the quotient comes
/// from the sine kernel itself, without a division.
///
/// A tracking error is mostly small, and for `|x| < 1/16` ([`SMALL`]) the
/// Taylor series to `x⁹`/`x⁸` already leaves a remainder below `x¹⁰/10!`
/// (relative `2⁻⁶²`), under half an ulp: a shorter evaluation, within an ulp
/// of the kernels' (a test checks against `std`). The series' multiply–adds
/// are formed as `A` says: [`Unfused`] anywhere, [`Fused`] in code compiled
/// with FMA.
#[inline(always)]
pub(crate) fn sin_cos_sinc_with<A: MulAdd>(x: f64) -> (f64, f64, f64) {
    let a = x.abs();
    // The common case first. Below TINY the series gives (x, 1, 1)
    // exactly, as the kernels' branch does.
    if a < SMALL {
        let z = x * x;
        let ma = A::mul_add;
        // Estrin's scheme, `(c0 + c1 z) + z²((c2 + c3 z) + z² c4)`: the
        // pairs are independent, so the series is three multiply–adds deep
        // after z (Horner's is four), and the law sits on the integrator's
        // critical path.
        let z2 = z * z;
        let q = ma(z2, ma(z2, 1.0 / 362_880.0, ma(z, -1.0 / 5040.0, 1.0 / 120.0)), ma(z, -1.0 / 6.0, 1.0));
        let c = ma(z2, ma(z2, 1.0 / 40_320.0, ma(z, -1.0 / 720.0, 1.0 / 24.0)), ma(z, -0.5, 1.0));
        return (x * q, c, q);
    }
    if a <= PIO4 {
        let (s, q) = k_sin_sinc(x);
        return (s, k_cos(x, 0.0), q);
    }
    let (s, c) = sin_cos(x);
    (s, c, s / x)
}

/// How `a·b + c` is formed.
pub(crate) trait MulAdd {
    fn mul_add(a: f64, b: f64, c: f64) -> f64;
}

/// A multiply, then an add (two roundings): for any CPU.
pub(crate) struct Unfused;

impl MulAdd for Unfused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// A fused multiply–add (one rounding), in one instruction only in code
/// compiled with FMA (elsewhere `f64::mul_add` is a slow library call):
/// for the SIMD loop.
#[cfg(target_arch = "x86_64")]
pub(crate) struct Fused;

#[cfg(target_arch = "x86_64")]
impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// Below this, [`sin_cos_sinc_with`] uses its short series.
pub(crate) const SMALL: f64 = 1.0 / 16.0;

// fdlibm's atan (musl src/math/atan.c).
const ATANHI: [f64; 4] = [
    4.636_476_090_008_060_935_15e-01,
    7.853_981_633_974_482_789_99e-01,
    9.827_937_232_473_290_540_82e-01,
    1.570_796_326_794_896_558_00e+00,
];
const ATANLO: [f64; 4] = [
    2.269_877_745_296_168_709_24e-17,
    3.061_616_997_868_383_017_93e-17,
    1.390_331_103_123_099_845_16e-17,
    6.123_233_995_736_766_035_87e-17,
];
const AT: [f64; 11] = [
    3.333_333_333_333_293_180_27e-01,
    -1.999_999_999_987_648_324_76e-01,
    1.428_571_427_250_346_637_11e-01,
    -1.111_111_040_546_235_578_80e-01,
    9.090_887_133_436_506_561_96e-02,
    -7.691_876_205_044_829_994_95e-02,
    6.661_073_137_387_531_206_69e-02,
    -5.833_570_133_790_573_486_45e-02,
    4.976_877_994_615_932_360_17e-02,
    -3.653_157_274_421_691_552_70e-02,
    1.628_582_011_536_578_236_23e-02,
];

/// `atan(x)` for `0 ≤ x < 2⁶⁶` (finite, non-negative).
#[inline(always)]
fn atan_pos(x: f64) -> f64 {
    let (id, x) = if x < 0.4375 {
        if x < 7.450_580_596_923_828e-9 {
            return x; // 2⁻²⁷: x³/3 is below half an ulp
        }
        (usize::MAX, x)
    } else if x < 0.6875 {
        (0, (2.0 * x - 1.0) / (2.0 + x))
    } else if x < 1.1875 {
        (1, (x - 1.0) / (x + 1.0))
    } else if x < 2.4375 {
        (2, (x - 1.5) / (1.0 + 1.5 * x))
    } else {
        (3, -1.0 / x)
    };
    let z = x * x;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    if id == usize::MAX {
        return x - x * (s1 + s2);
    }
    ATANHI[id] - ((x * (s1 + s2) - ATANLO[id]) - x)
}

/// The largest argument [`asin_small`] takes.
pub const ASIN_SMALL_MAX: f64 = 1.0 / 64.0;

/// `asin(x)` for `|x| ≤ 1/64` ([`ASIN_SMALL_MAX`]): the Taylor series to
/// `x⁹`, whose remainder (below `0.023 x¹¹`, relative `2⁻⁶⁵`) is far under
/// half an ulp. For heading increments, the sine of the angle between two
/// unit tangents (their cross product): no division, unlike `atan(cross/dot)`.
#[inline(always)]
pub fn asin_small(x: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    // Estrin's scheme: the pairs are independent.
    let a = 1.0 / 6.0 + z * (3.0 / 40.0);
    let b = 5.0 / 112.0 + z * (35.0 / 1152.0);
    x + (x * z) * (a + w * b)
}

const PI: f64 = std::f64::consts::PI;
const PI_LO: f64 = 1.224_646_799_147_353_177_2e-16;

/// `atan2(y, x)` in `(−π, π]` (fdlibm's, within 2 ulp). Zeros, infinities,
/// NaNs and quotients beyond 2⁶⁴ in size go to `std`.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    // Also false for NaN: those and the edge cases go to std.
    let ordinary = ax > 0.0 && ay > 0.0 && ax < f64::INFINITY && ay < f64::INFINITY;
    if !ordinary || exponent(ay) - exponent(ax) > 64 || exponent(ax) - exponent(ay) > 64 {
        return y.atan2(x);
    }
    let z = atan_pos(ay / ax);
    match (y.is_sign_negative(), x.is_sign_negative()) {
        (false, false) => z,
        (true, false) => -z,
        (false, true) => PI - (z - PI_LO),
        (true, true) => (z - PI_LO) - PI,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn asin_small_matches_std() {
        for i in -2000..=2000 {
            let x = ASIN_SMALL_MAX * i as f64 / 2000.0;
            assert!(ulps(asin_small(x).abs(), x.asin().abs()) <= 1, "x = {x}: {} vs {}", asin_small(x), x.asin());
        }
    }

    /// Distance in ulps between two finite doubles of the same sign region.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let key = |x: f64| {
            let i = x.to_bits() as i64;
            if i < 0 {
                i64::MIN - i
            } else {
                i
            }
        };
        key(a).abs_diff(key(b))
    }

    /// A deterministic stream of numbers in [0, 1) (xorshift).
    fn uniform(n: usize, seed: u64) -> impl Iterator<Item = f64> {
        let mut s = seed;
        (0..n).map(move |_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        })
    }

    fn check_sin_cos(x: f64, worst: &mut u64) {
        let (s, c) = sin_cos(x);
        let (es, ec) = x.sin_cos();
        let (us, uc) = (ulps(s, es), ulps(c, ec));
        assert!(us <= 2 && uc <= 2, "x = {x:e}: sin {s:e} vs {es:e} ({us} ulp), cos {c:e} vs {ec:e} ({uc} ulp)");
        *worst = (*worst).max(us).max(uc);
    }

    #[test]
    fn constants_are_fdlibms() {
        let hex = |hi: u64, lo: u64| f64::from_bits(hi << 32 | lo);
        let table = [
            (S1, hex(0xBFC55555, 0x55555549)),
            (S2, hex(0x3F811111, 0x1110F8A6)),
            (S3, hex(0xBF2A01A0, 0x19C161D5)),
            (S4, hex(0x3EC71DE3, 0x57B1FE7D)),
            (S5, hex(0xBE5AE5E6, 0x8A2B9CEB)),
            (S6, hex(0x3DE5D93A, 0x5ACFD57C)),
            (C1, hex(0x3FA55555, 0x5555554C)),
            (C2, hex(0xBF56C16C, 0x16C15177)),
            (C3, hex(0x3EFA01A0, 0x19CB1590)),
            (C4, hex(0xBE927E4F, 0x809C52AD)),
            (C5, hex(0x3E21EE9E, 0xBDB4B1C4)),
            (C6, hex(0xBDA8FAE9, 0xBE8838D4)),
            (INVPIO2, hex(0x3FE45F30, 0x6DC9C883)),
            (PIO2_1, hex(0x3FF921FB, 0x54400000)),
            (PIO2_1T, hex(0x3DD0B461, 0x1A626331)),
            (PIO2_2, hex(0x3DD0B461, 0x1A600000)),
            (PIO2_2T, hex(0x3BA3198A, 0x2E037073)),
            (PIO2_3, hex(0x3BA3198A, 0x2E000000)),
            (PIO2_3T, hex(0x397B839A, 0x252049C1)),
            (ATANHI[0], hex(0x3FDDAC67, 0x0561BB4F)),
            (ATANHI[1], hex(0x3FE921FB, 0x54442D18)),
            (ATANHI[2], hex(0x3FEF730B, 0xD281F69B)),
            (ATANHI[3], hex(0x3FF921FB, 0x54442D18)),
            (ATANLO[0], hex(0x3C7A2B7F, 0x222F65E2)),
            (ATANLO[1], hex(0x3C81A626, 0x33145C07)),
            (ATANLO[2], hex(0x3C700788, 0x7AF0CBBD)),
            (ATANLO[3], hex(0x3C91A626, 0x33145C07)),
            (AT[0], hex(0x3FD55555, 0x5555550D)),
            (AT[1], hex(0xBFC99999, 0x9998EBC4)),
            (AT[2], hex(0x3FC24924, 0x920083FF)),
            (AT[3], hex(0xBFBC71C6, 0xFE231671)),
            (AT[4], hex(0x3FB745CD, 0xC54C206E)),
            (AT[5], hex(0xBFB3B0F2, 0xAF749A6D)),
            (AT[6], hex(0x3FB10D66, 0xA0D03D51)),
            (AT[7], hex(0xBFADDE2D, 0x52DEFD9A)),
            (AT[8], hex(0x3FA97B4B, 0x24760DEB)),
            (AT[9], hex(0xBFA2B444, 0x2C6A6C2F)),
            (AT[10], hex(0x3F90AD3A, 0xE322DA11)),
            (PI_LO, hex(0x3CA1A626, 0x33145C07)),
        ];
        for (k, (c, h)) in table.iter().enumerate() {
            assert_eq!(c.to_bits(), h.to_bits(), "constant {k}");
        }
        assert_eq!(PIO4, std::f64::consts::FRAC_PI_4);
    }

    #[test]
    fn sin_cos_matches_std_within_2_ulp() {
        let mut worst = 0;
        // Uniform over the ranges the simulator uses, and wider.
        for (u, range) in uniform(400_000, 1).zip((0..).map(|k| [4.0, 40.0, 1e3, 1.5e6][k % 4])) {
            check_sin_cos((2.0 * u - 1.0) * range, &mut worst);
        }
        // Log-uniform magnitudes down to tiny ones.
        for u in uniform(200_000, 2) {
            let x = 10f64.powf(-12.0 + 18.0 * u);
            check_sin_cos(x, &mut worst);
            check_sin_cos(-x, &mut worst);
        }
        // Next to multiples of π/2 (heavy cancellation) and the π/4 switch.
        for k in -200i32..=200 {
            let m = k as f64 * std::f64::consts::FRAC_PI_2;
            let mut x = m;
            for _ in 0..8 {
                check_sin_cos(x, &mut worst);
                x = f64::from_bits(x.to_bits() + 1);
            }
        }
        for x in [PIO4, -PIO4, TINY, -TINY, 0.0, -0.0, 1e-300] {
            check_sin_cos(x, &mut worst);
            check_sin_cos(f64::from_bits(x.to_bits() + 1), &mut worst);
        }
        eprintln!("sin_cos: worst {worst} ulp");
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::INFINITY).1.is_nan());
    }

    fn sin_cos_sinc(x: f64) -> (f64, f64, f64) {
        sin_cos_sinc_with::<Unfused>(x)
    }

    #[test]
    fn sinc_matches_quotient() {
        for u in uniform(200_000, 3) {
            let x = (2.0 * u - 1.0) * 3.2;
            let (s, c, q) = sin_cos_sinc(x);
            if x.abs() >= SMALL {
                assert_eq!((s, c), sin_cos(x));
            }
            assert!(ulps(s, x.sin()) <= 1 && ulps(c, x.cos()) <= 1, "x = {x:e}: ({s:e}, {c:e})");
            let exact = x.sin() / x;
            assert!(ulps(q, exact) <= 2, "x = {x:e}: {q:e} vs {exact:e}");
        }
        // Densely over the short series' range and across its edge.
        for u in uniform(200_000, 4) {
            let x = (2.0 * u - 1.0) * 1.1 * SMALL;
            let (s, c, q) = sin_cos_sinc(x);
            assert!(ulps(s, x.sin()) <= 1 && ulps(c, x.cos()) <= 1, "x = {x:e}: ({s:e}, {c:e})");
            assert!(ulps(q, x.sin() / x) <= 2, "x = {x:e}: {q:e}");
        }
        assert_eq!(sin_cos_sinc(0.0), (0.0, 1.0, 1.0));
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn fused_short_series_is_as_accurate() {
        // The SIMD loop's form (here `f64::mul_add` may be a library call:
        // the same numbers, slower). Below TINY both give (x, 1, 1).
        for u in uniform(200_000, 5) {
            let x = (2.0 * u - 1.0) * 1.1 * SMALL;
            let (s, c, q) = sin_cos_sinc_with::<Fused>(x);
            assert!(ulps(s, x.sin()) <= 1 && ulps(c, x.cos()) <= 1, "x = {x:e}: ({s:e}, {c:e})");
            assert!(ulps(q, x.sin() / x) <= 2, "x = {x:e}: {q:e}");
            if x.abs() >= SMALL {
                assert_eq!((s, c, q), sin_cos_sinc(x));
            }
        }
        for x in [0.0, 1e-300, TINY, -0.5 * TINY] {
            assert_eq!(sin_cos_sinc_with::<Fused>(x), (x, 1.0, 1.0));
            assert_eq!(sin_cos_sinc(x), (x, 1.0, 1.0));
        }
    }

    #[test]
    fn atan2_matches_std_within_2_ulp() {
        let mut worst = 0;
        let mut check = |y: f64, x: f64| {
            let (a, e) = (atan2(y, x), y.atan2(x));
            let d = ulps(a, e);
            assert!(d <= 2, "atan2({y:e}, {x:e}) = {a:e} vs {e:e} ({d} ulp)");
            worst = worst.max(d);
        };
        let us: Vec<f64> = uniform(800_000, 4).collect();
        for p in us.chunks_exact(2) {
            // Points on circles of many radii and on lines through 0.
            let ang = (2.0 * p[0] - 1.0) * PI;
            let rad = 10f64.powf(-6.0 + 12.0 * p[1]);
            check(rad * ang.sin(), rad * ang.cos());
            check(2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0);
        }
        // The table's breakpoints and the edge cases std handles.
        for t in [0.4375f64, 0.6875, 1.1875, 2.4375, 7.450_580_596_923_828e-9, 1.0] {
            for s in [t, f64::from_bits(t.to_bits() - 1), f64::from_bits(t.to_bits() + 1)] {
                check(s, 1.0);
                check(-s, -1.0);
                check(1.0, s);
            }
        }
        for (y, x) in [(0.0, 1.0), (-0.0, -1.0), (1.0, 0.0), (1e300, 1e-300), (1e-300, -1e300), (f64::INFINITY, 1.0)] {
            check(y, x);
        }
        eprintln!("atan2: worst {worst} ulp");
        assert!(atan2(f64::NAN, 1.0).is_nan());
    }
}
