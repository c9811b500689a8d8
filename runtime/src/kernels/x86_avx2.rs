//! AVX2 + FMA + F16C instantiation of the kernels: a 16-lane vector is two ymm registers, up to
//! 4 output positions per tile (16 registers). The generic code lives in [`super::gemm`],
//! [`super::act`] and [`super::norm`]; here it is compiled inside `#[target_feature]` functions,
//! which may only be reached through an [`Avx2`] token, and a token exists only where the CPU
//! has the instructions (compile-time target features, or runtime detection with `std`).
#![allow(unsafe_code)]

use super::gemm::{conv_any, Call, Simd, LANES};
use core::arch::x86_64::*;

/// Proof that AVX2, FMA and F16C are available.
#[derive(Clone, Copy, Debug)]
pub struct Avx2(());

impl Avx2 {
    /// The token, where the instructions exist.
    #[inline]
    pub fn new() -> Option<Self> {
        #[cfg(all(
            target_feature = "avx2",
            target_feature = "fma",
            target_feature = "f16c"
        ))]
        {
            Some(Avx2(()))
        }
        #[cfg(all(
            not(all(
                target_feature = "avx2",
                target_feature = "fma",
                target_feature = "f16c"
            )),
            any(test, feature = "std")
        ))]
        {
            if std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
                && std::is_x86_feature_detected!("f16c")
            {
                Some(Avx2(()))
            } else {
                None
            }
        }
        #[cfg(all(
            not(all(
                target_feature = "avx2",
                target_feature = "fma",
                target_feature = "f16c"
            )),
            not(any(test, feature = "std"))
        ))]
        {
            None
        }
    }

    /// One convolution call (see [`super::gemm::run`]).
    pub fn conv(self, c: &Call<'_>, y: &mut [f32]) {
        // SAFETY: the token exists only where AVX2, FMA and F16C are available (see `new`).
        unsafe { conv_impl(self, c, y) }
    }

    /// Mish over a slice, in place.
    pub fn mish(self, x: &mut [f32]) {
        // SAFETY: as in `conv`.
        unsafe { mish_impl(x) }
    }

    /// GroupNorm (see [`super::norm::group_norm`]).
    pub fn group_norm(
        self,
        x: &mut [f32],
        ch: usize,
        groups: usize,
        g: &[f32],
        b: &[f32],
        eps: f32,
    ) {
        // SAFETY: as in `conv`.
        unsafe { gn_impl(x, ch, groups, g, b, eps) }
    }

    /// exp(x − m) in place, returning the sum (see [`super::act::exp_shift_sum`]).
    pub fn exp_shift_sum(self, x: &mut [f32], m: f32) -> f32 {
        // SAFETY: as in `conv`.
        unsafe { exp_impl(x, m) }
    }
}

#[target_feature(enable = "avx2,fma,f16c")]
fn conv_impl(t: Avx2, c: &Call<'_>, y: &mut [f32]) {
    conv_any::<Avx2, 4>(t, c, y)
}

#[target_feature(enable = "avx2,fma,f16c")]
fn mish_impl(x: &mut [f32]) {
    super::act::mish_portable(x)
}

#[target_feature(enable = "avx2,fma,f16c")]
fn gn_impl(x: &mut [f32], ch: usize, groups: usize, g: &[f32], b: &[f32], eps: f32) {
    super::norm::group_norm_portable(x, ch, groups, g, b, eps)
}

#[target_feature(enable = "avx2,fma,f16c")]
fn exp_impl(x: &mut [f32], m: f32) -> f32 {
    super::act::exp_shift_sum_portable(x, m)
}

impl Simd for Avx2 {
    type V = (__m256, __m256);
    #[inline(always)]
    fn zero(self) -> Self::V {
        // SAFETY: AVX2 is available (token); no memory is touched.
        unsafe { (_mm256_setzero_ps(), _mm256_setzero_ps()) }
    }
    #[inline(always)]
    fn splat(self, x: f32) -> Self::V {
        // SAFETY: as in `zero`.
        unsafe {
            let v = _mm256_set1_ps(x);
            (v, v)
        }
    }
    #[inline(always)]
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        // SAFETY: FMA is available (token); no memory is touched.
        unsafe {
            (
                _mm256_fmadd_ps(a.0, b.0, c.0),
                _mm256_fmadd_ps(a.1, b.1, c.1),
            )
        }
    }
    #[inline(always)]
    fn add(self, a: Self::V, b: Self::V) -> Self::V {
        // SAFETY: as in `zero`.
        unsafe { (_mm256_add_ps(a.0, b.0), _mm256_add_ps(a.1, b.1)) }
    }
    #[inline(always)]
    fn load(self, v: &[f32; LANES]) -> Self::V {
        // SAFETY: AVX is available; `v` is 16 readable f32 (two unaligned 8-lane loads).
        unsafe {
            (
                _mm256_loadu_ps(v.as_ptr()),
                _mm256_loadu_ps(v.as_ptr().add(8)),
            )
        }
    }
    #[inline(always)]
    fn load_f16(self, v: &[u16; LANES]) -> Self::V {
        // SAFETY: F16C is available; `v` is 32 readable bytes (two unaligned 16-byte loads).
        unsafe {
            let p = v.as_ptr() as *const __m128i;
            (
                _mm256_cvtph_ps(_mm_loadu_si128(p)),
                _mm256_cvtph_ps(_mm_loadu_si128(p.add(1))),
            )
        }
    }
    #[inline(always)]
    fn load_i8(self, v: &[i8; LANES]) -> Self::V {
        // SAFETY: AVX2 is available; `v` is 16 readable bytes (one unaligned 16-byte load).
        unsafe {
            let b = _mm_loadu_si128(v.as_ptr() as *const __m128i);
            (
                _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(b)),
                _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_srli_si128(b, 8))),
            )
        }
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        // SAFETY: AVX is available; `out` is 16 writable f32 (two unaligned 8-lane stores).
        unsafe {
            _mm256_storeu_ps(out.as_mut_ptr(), v.0);
            _mm256_storeu_ps(out.as_mut_ptr().add(8), v.1);
        }
    }
}
