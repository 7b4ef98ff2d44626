//! What this CPU can run: the one check shared by the code paths compiled
//! for AVX2 and FMA (the SIMD loop, the reference's blocks).

/// Whether this CPU has AVX2 and FMA (the result is cached by `std`; a
/// check costs a load or two).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2_fma() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}
