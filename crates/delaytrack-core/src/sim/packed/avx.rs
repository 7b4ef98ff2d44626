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

/// Four doubles in an AVX register.
#[derive(Clone, Copy)]
pub(super) struct Avx(__m256d);

macro_rules! avx_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl ops::$tr for Avx {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: Self) -> Self {
                // SAFETY: see the module's documentation.
                Self(unsafe { $intr(self.0, b.0) })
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

impl ops::Neg for Avx {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        // The sign bit flipped, as `-x` does.
        // SAFETY: see the module's documentation.
        Self(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
    }
}

impl Pack for Avx {
    /// All ones in a lane for true, zeros for false.
    type Mask = __m256d;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        // SAFETY: see the module's documentation.
        Self(unsafe { _mm256_set1_pd(x) })
    }

    #[inline(always)]
    fn from_array(a: [f64; LANES]) -> Self {
        // SAFETY: see the module's documentation; `a` is four readable f64s.
        Self(unsafe { _mm256_loadu_pd(a.as_ptr()) })
    }

    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        let mut a = [0.0; LANES];
        // SAFETY: see the module's documentation; `a` is four writable f64s.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
        a
    }

    #[inline(always)]
    fn abs(self) -> Self {
        // SAFETY: see the module's documentation.
        Self(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
    }

    #[inline(always)]
    fn lt(self, b: Self) -> __m256d {
        // Ordered, quiet: false where either is NaN, as `<`.
        // SAFETY: see the module's documentation.
        unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, b.0) }
    }

    #[inline(always)]
    fn le(self, b: Self) -> __m256d {
        // SAFETY: see the module's documentation.
        unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(self.0, b.0) }
    }

    #[inline(always)]
    fn pick(self, m: __m256d, a: Self) -> Self {
        // SAFETY: see the module's documentation.
        Self(unsafe { _mm256_blendv_pd(self.0, a.0, m) })
    }

    #[inline(always)]
    fn and(a: __m256d, b: __m256d) -> __m256d {
        // SAFETY: see the module's documentation.
        unsafe { _mm256_and_pd(a, b) }
    }

    #[inline(always)]
    fn not(m: __m256d) -> __m256d {
        // SAFETY: see the module's documentation.
        unsafe { _mm256_xor_pd(m, _mm256_castsi256_pd(_mm256_set1_epi64x(-1))) }
    }

    #[inline(always)]
    fn any(m: __m256d) -> bool {
        // SAFETY: see the module's documentation.
        unsafe { _mm256_movemask_pd(m) != 0 }
    }

    #[inline(always)]
    fn flags(m: __m256d) -> Mask {
        // SAFETY: see the module's documentation.
        let bits = unsafe { _mm256_movemask_pd(m) };
        std::array::from_fn(|l| bits & (1 << l) != 0)
    }

    #[inline(always)]
    fn mask(f: Mask) -> __m256d {
        let a: [i64; LANES] = f.map(|b| -(b as i64));
        // SAFETY: see the module's documentation; `a` is four readable i64s.
        unsafe { _mm256_castsi256_pd(_mm256_loadu_si256(a.as_ptr().cast())) }
    }
}
