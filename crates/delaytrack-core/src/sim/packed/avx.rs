//! [`Pack`] in one AVX register: the packed loop's numbers where the CPU
//! has AVX2 (`PackedLoop::run_avx2`).
//!
//! Its methods call AVX intrinsics without a CPU check of their own: the
//! type is private to the packed loop, and its values are made and used
//! only inside `run_avx2`, which is entered after checking the CPU. They
//! are plain functions, always inlined, so that they inline into it and
//! compile with its features. Every operation is the IEEE one of `f64`,
//! lane by lane (no multiply–add is fused), so the numbers are those of
//! [`super::Lanes`] to the bit.

use std::arch::x86_64::*;
use std::ops;

use super::{Mask, Pack, LANES};

/// AVX registers of four doubles each, as many as [`LANES`] needs.
const REGS: usize = LANES / 4;

/// [`LANES`] doubles in AVX registers.
#[derive(Clone, Copy)]
pub(super) struct Avx([__m256d; REGS]);

/// `f` of each register.
#[inline(always)]
fn each(f: impl Fn(usize) -> __m256d) -> [__m256d; REGS] {
    std::array::from_fn(f)
}

macro_rules! avx_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl ops::$tr for Avx {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: Self) -> Self {
                // SAFETY: see the module's documentation.
                Self(each(|r| unsafe { $intr(self.0[r], b.0[r]) }))
            }
        }
        impl ops::$tr<f64> for Avx {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: f64) -> Self {
                ops::$tr::$f(self, Self::splat(b))
            }
        }
    };
}
avx_op!(Add, add, _mm256_add_pd);
avx_op!(Sub, sub, _mm256_sub_pd);
avx_op!(Mul, mul, _mm256_mul_pd);
avx_op!(Div, div, _mm256_div_pd);

/// Zeros.
impl Default for Avx {
    #[inline(always)]
    fn default() -> Self {
        Self::splat(0.0)
    }
}

impl ops::Neg for Avx {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        // The sign bit flipped, as `-x` does.
        // SAFETY: see the module's documentation.
        Self(each(|r| unsafe { _mm256_xor_pd(self.0[r], _mm256_set1_pd(-0.0)) }))
    }
}

impl Pack for Avx {
    /// All ones in a lane for true, zeros for false.
    type Mask = [__m256d; REGS];
    const AVX2: bool = true;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        // SAFETY: see the module's documentation.
        Self(each(|_| unsafe { _mm256_set1_pd(x) }))
    }

    #[inline(always)]
    fn from_array(a: [f64; LANES]) -> Self {
        // SAFETY: see the module's documentation; each pointer is to four
        // readable f64s of `a`.
        Self(each(|r| unsafe { _mm256_loadu_pd(a.as_ptr().add(4 * r)) }))
    }

    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut a = [0.0; LANES];
        for r in 0..REGS {
            // SAFETY: see the module's documentation; the pointer is to four
            // writable f64s of `a`.
            unsafe { _mm256_storeu_pd(a.as_mut_ptr().add(4 * r), self.0[r]) };
        }
        a
    }

    #[inline(always)]
    fn abs(self) -> Self {
        // SAFETY: see the module's documentation.
        Self(each(|r| unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0[r]) }))
    }

    #[inline(always)]
    fn floor(self) -> Self {
        // Rounded toward −∞, exceptions suppressed: IEEE `floor`, NaN and ±∞
        // kept, as `f64::floor`.
        // SAFETY: see the module's documentation.
        Self(each(|r| unsafe { _mm256_round_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(self.0[r]) }))
    }

    #[inline(always)]
    fn lt(self, b: Self) -> Self::Mask {
        // Ordered, quiet: false where either is NaN, as `<`.
        // SAFETY: see the module's documentation.
        each(|r| unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0[r], b.0[r]) })
    }

    #[inline(always)]
    fn le(self, b: Self) -> Self::Mask {
        // SAFETY: see the module's documentation.
        each(|r| unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(self.0[r], b.0[r]) })
    }

    #[inline(always)]
    fn pick(self, m: Self::Mask, a: Self) -> Self {
        // SAFETY: see the module's documentation.
        Self(each(|r| unsafe { _mm256_blendv_pd(self.0[r], a.0[r], m[r]) }))
    }

    #[inline(always)]
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: see the module's documentation.
        each(|r| unsafe { _mm256_and_pd(a[r], b[r]) })
    }

    #[inline(always)]
    fn not(m: Self::Mask) -> Self::Mask {
        // SAFETY: see the module's documentation.
        each(|r| unsafe { _mm256_xor_pd(m[r], _mm256_castsi256_pd(_mm256_set1_epi64x(-1))) })
    }

    #[inline(always)]
    fn any(m: Self::Mask) -> bool {
        // SAFETY: see the module's documentation.
        let mut all = m[0];
        for r in &m[1..] {
            all = unsafe { _mm256_or_pd(all, *r) };
        }
        unsafe { _mm256_movemask_pd(all) != 0 }
    }

    #[inline(always)]
    fn flags(m: Self::Mask) -> Mask {
        // SAFETY: see the module's documentation.
        let bits: [i32; REGS] = std::array::from_fn(|r| unsafe { _mm256_movemask_pd(m[r]) });
        std::array::from_fn(|l| bits[l / 4] & (1 << (l % 4)) != 0)
    }

    #[inline(always)]
    fn mask(f: Mask) -> Self::Mask {
        let a: [i64; LANES] = f.map(|b| -(b as i64));
        // SAFETY: see the module's documentation; each pointer is to four
        // readable i64s of `a`.
        each(|r| unsafe { _mm256_castsi256_pd(_mm256_loadu_si256(a.as_ptr().add(4 * r).cast())) })
    }

    #[inline(always)]
    fn sin_cos_sinc_long_apart(x: Self) -> (Self, Self, Self) {
        // SAFETY: see the module's documentation.
        unsafe { sin_cos_sinc_long(x) }
    }

    #[inline(always)]
    fn sin_cos_far_apart(x: Self) -> (Self, Self) {
        // SAFETY: see the module's documentation.
        unsafe { sin_cos_far(x) }
    }

    #[inline(always)]
    fn wrap_far_apart(a: Self) -> Self {
        // SAFETY: see the module's documentation.
        unsafe { wrap_far(a) }
    }
}

/// `super::sin_cos_sinc_long` compiled once for AVX2, out of line.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn sin_cos_sinc_long(x: Avx) -> (Avx, Avx, Avx) {
    super::sin_cos_sinc_long(x)
}

/// `super::sin_cos_far` compiled once for AVX2, out of line.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn sin_cos_far(x: Avx) -> (Avx, Avx) {
    super::sin_cos_far(x)
}

/// `super::wrap_far` compiled once for AVX2, out of line.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn wrap_far(a: Avx) -> Avx {
    super::wrap_far(a)
}

/// A scalar function of the test, three outputs.
#[cfg(test)]
type Scalar<'a> = &'a dyn Fn(f64) -> [f64; 3];

/// A lane function of the test, three outputs.
#[cfg(test)]
type OfLanes<'a> = &'a dyn Fn([f64; LANES]) -> [[f64; LANES]; 3];

/// The test of `sim::packed` run in AVX registers: `check(xs, f, g)` with
/// `g` the lane functions on [`Avx`] (`sin_cos_sinc_lanes`, `sin_cos_lanes`,
/// `wrap_lanes`).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(test)]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn check(
    xs: &[f64],
    sin_cos_sinc: Scalar<'_>,
    sin_cos: Scalar<'_>,
    wrap: Scalar<'_>,
    check: fn(&[f64], Scalar<'_>, OfLanes<'_>),
) {
    let lanes = |x: [f64; LANES]| {
        let (s, c, q) = super::sin_cos_sinc_lanes(Avx::from_array(x));
        [s.to_array(), c.to_array(), q.to_array()]
    };
    check(xs, sin_cos_sinc, &lanes);
    let sin_cos_of_lanes = |x: [f64; LANES]| {
        let (s, c) = super::sin_cos_lanes(Avx::from_array(x));
        [s.to_array(), c.to_array(), [0.0; LANES]]
    };
    check(xs, sin_cos, &sin_cos_of_lanes);
    let wraps = |x: [f64; LANES]| [super::wrap_lanes(Avx::from_array(x)).to_array(), [0.0; LANES], [0.0; LANES]];
    check(xs, wrap, &wraps);
}
