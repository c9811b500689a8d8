//! NEON (Advanced SIMD) instantiation of the kernels for aarch64, where NEON is part of the
//! base architecture: a 16-lane vector is four q registers. The padded convolution
//! ([`super::padded`]) runs on tiles of one panel and up to 6 positions (24 accumulators, the
//! panel's four weight quarters and the broadcast input: 29 of the 32 registers); the general
//! kernel ([`super::gemm`], linear layers and the keypoint conv) on up to 4 positions.
//!
//! Weights are widened to f32 in registers: f16 with `fcvtl`/`fcvtl2` (written as inline
//! assembly because the intrinsics that take `float16x4_t` are not stable Rust), i8 with
//! `sxtl` + `scvtf`. Activations stay f32, so an i8 or f16 blob computes the same products as
//! on the x86 paths; only the summation order and fusing differ (`fmla` fuses).
//!
//! GroupNorm, Mish and the softmax exponential run the portable code, which the compiler
//! already vectorises with NEON (it is in the baseline target features).
#![allow(unsafe_code)]

use super::gemm::{conv_any, Call};
use super::padded::{conv_padded_any, Ctx, Line, PGeom};
use super::simd::{Elem, Simd, Typed3, LANES};
use super::winograd::{transform_on, Transform};
use crate::weights::Weights;
use core::arch::aarch64::*;
use core::arch::asm;

/// Proof that NEON is available (always, on the targets this module is compiled for: see
/// `kernels/mod.rs`).
#[derive(Clone, Copy, Debug)]
pub struct Neon(());

impl Neon {
    /// The token.
    #[inline]
    pub fn new() -> Option<Self> {
        Some(Neon(()))
    }

    /// One convolution call (see [`super::gemm::run`]).
    pub fn conv(self, c: &Call<'_>, y: &mut [f32]) {
        conv_any::<Neon, 4>(self, c, y)
    }

    /// A convolution over a padded input (see [`super::padded`]).
    pub fn conv_padded(
        self,
        xp: &[f32],
        g: &PGeom,
        w: &Weights<'_>,
        b: Option<&[f32]>,
        y: &mut [f32],
    ) {
        conv_padded_any::<Neon>(self, xp, g, w, b, None, y)
    }

    /// One Winograd transform (see [`super::winograd`]).
    pub(crate) fn winograd(
        self,
        t: Transform<'_>,
        dims: (usize, usize, usize, usize),
        out: &mut [f32],
    ) {
        transform_on::<Neon>(self, t, dims, out)
    }
}

/// Widens 8 f16 (bits) to two vectors of 4 f32 with `fcvtl` / `fcvtl2` (exact, as every f16 is
/// an f32).
#[inline(always)]
fn f16x8_to_f32(h: uint16x8_t) -> (float32x4_t, float32x4_t) {
    let lo: float32x4_t;
    let hi: float32x4_t;
    // SAFETY: NEON is available (base architecture); the instructions only read and write the
    // named vector registers.
    unsafe {
        asm!(
            "fcvtl {lo:v}.4s, {h:v}.4h",
            "fcvtl2 {hi:v}.4s, {h:v}.8h",
            h = in(vreg) h,
            lo = out(vreg) lo,
            hi = out(vreg) hi,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    (lo, hi)
}

/// Widens 16 i8 to four vectors of 4 f32 (`sxtl`, `sxtl2`, `scvtf`; exact).
#[inline(always)]
fn i8x16_to_f32(b: int8x16_t) -> [float32x4_t; 4] {
    // SAFETY: NEON is available (base architecture); register-only operations.
    unsafe {
        let lo = vmovl_s8(vget_low_s8(b));
        let hi = vmovl_high_s8(b);
        [
            vcvtq_f32_s32(vmovl_s16(vget_low_s16(lo))),
            vcvtq_f32_s32(vmovl_high_s16(lo)),
            vcvtq_f32_s32(vmovl_s16(vget_low_s16(hi))),
            vcvtq_f32_s32(vmovl_high_s16(hi)),
        ]
    }
}

/// A stored weight type, loaded from a raw pointer as the four quarters of a 16-lane row.
trait RawElem: Copy {
    /// 16 weights from `p` as f32.
    ///
    /// # Safety
    /// `p` points at 16 readable elements.
    unsafe fn ld(p: *const Self) -> [float32x4_t; 4];
}
impl RawElem for f32 {
    #[inline(always)]
    unsafe fn ld(p: *const f32) -> [float32x4_t; 4] {
        // SAFETY: per the contract (vld1q has no alignment requirement beyond the element's).
        unsafe {
            [
                vld1q_f32(p),
                vld1q_f32(p.add(4)),
                vld1q_f32(p.add(8)),
                vld1q_f32(p.add(12)),
            ]
        }
    }
}
impl RawElem for u16 {
    #[inline(always)]
    unsafe fn ld(p: *const u16) -> [float32x4_t; 4] {
        // SAFETY: per the contract, 16 readable u16.
        let (a, b) = unsafe { (vld1q_u16(p), vld1q_u16(p.add(8))) };
        let (a0, a1) = f16x8_to_f32(a);
        let (b0, b1) = f16x8_to_f32(b);
        [a0, a1, b0, b1]
    }
}
impl RawElem for i8 {
    #[inline(always)]
    unsafe fn ld(p: *const i8) -> [float32x4_t; 4] {
        // SAFETY: per the contract, 16 readable i8.
        i8x16_to_f32(unsafe { vld1q_s8(p) })
    }
}

super::padded::one_panel_tiles!(Neon, padded_tile);

/// One tile of `Tiles::tile_n`'s shapes, on the stored type of `w`.
#[inline(always)]
fn padded_tile<E: Elem, const P: usize, const STR: usize>(
    ctx: &Ctx<'_, Neon>,
    w: [&[E]; 3],
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    match E::typed(w) {
        Typed3::F32(w) => padded_tile_impl::<f32, P, STR>(ctx, w[0], p, line, j0, y),
        Typed3::F16(w) => padded_tile_impl::<u16, P, STR>(ctx, w[0], p, line, j0, y),
        Typed3::I8(w) => padded_tile_impl::<i8, P, STR>(ctx, w[0], p, line, j0, y),
    }
}

/// One tile of the padded kernel: positions j0..j0+P of `line` for panel `p`, all four
/// quarters of the panel in the same pass over (ci, tap) (each weight is read once and used P
/// times), as its own function with raw-pointer loads after one bounds check (see the AVX-512
/// tile: through slices, the accumulators were spilled after every FMA).
#[inline(never)]
// index loops on purpose: iterators over the accumulators let them escape to memory
#[allow(clippy::needless_range_loop)]
fn padded_tile_impl<W: RawElem, const P: usize, const STR: usize>(
    ctx: &Ctx<'_, Neon>,
    w: &[W],
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    let g = ctx.g;
    let base = line.base + j0 * STR;
    // every weight and input read lies inside `w` and `xp` (checked here)
    let offs = ctx.tile_offs(base, (P - 1) * STR + 1, w.len());
    let xp = ctx.xp.as_ptr();
    let wp = w.as_ptr();
    // SAFETY: register-only operation.
    let z = unsafe { vdupq_n_f32(0.0) };
    let mut acc = [[z; 4]; P];
    let mut wi = 0;
    for ci in 0..g.cin {
        let xc = base + ci * g.plane;
        for &off in offs {
            let o = xc + off;
            // SAFETY: wi + 16 ≤ cin·taps·16 ≤ w.len() (wi counts the cin·taps rows of 16), and
            // o + j·STR < xp.len() (`tile_offs` checked the farthest read; `off` ≤
            // offs[taps − 1]).
            unsafe {
                let wv = W::ld(wp.add(wi));
                let xr = xp.add(o);
                for j in 0..P {
                    let xb = *xr.add(j * STR);
                    for q in 0..4 {
                        acc[j][q] = vfmaq_n_f32(acc[j][q], wv[q], xb);
                    }
                }
            }
            wi += LANES;
        }
    }
    let mut sums = [[[[0.0f32; LANES]; P]; 1]; 1];
    for j in 0..P {
        for q in 0..4 {
            // SAFETY: each target is 4 writable f32 inside `sums[0][0][j]`.
            unsafe { vst1q_f32(sums[0][0][j].as_mut_ptr().add(4 * q), acc[j][q]) };
        }
    }
    ctx.finish::<1, P, 1>(&sums, p, line, j0, y)
}

impl Simd for Neon {
    type V = [float32x4_t; 4];
    #[inline(always)]
    fn zero(self) -> Self::V {
        // SAFETY: register-only operation (NEON is in the base architecture).
        unsafe { [vdupq_n_f32(0.0); 4] }
    }
    #[inline(always)]
    fn splat(self, x: f32) -> Self::V {
        // SAFETY: as in `zero`.
        unsafe { [vdupq_n_f32(x); 4] }
    }
    #[inline(always)]
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        // SAFETY: as in `zero`. vfmaq_f32(c, a, b) = c + a·b, fused.
        unsafe {
            [
                vfmaq_f32(c[0], a[0], b[0]),
                vfmaq_f32(c[1], a[1], b[1]),
                vfmaq_f32(c[2], a[2], b[2]),
                vfmaq_f32(c[3], a[3], b[3]),
            ]
        }
    }
    #[inline(always)]
    fn add(self, a: Self::V, b: Self::V) -> Self::V {
        // SAFETY: as in `zero`.
        unsafe {
            [
                vaddq_f32(a[0], b[0]),
                vaddq_f32(a[1], b[1]),
                vaddq_f32(a[2], b[2]),
                vaddq_f32(a[3], b[3]),
            ]
        }
    }
    #[inline(always)]
    fn load(self, v: &[f32; LANES]) -> Self::V {
        // SAFETY: `v` is 16 readable f32.
        unsafe { f32::ld(v.as_ptr()) }
    }
    #[inline(always)]
    fn load_f16(self, v: &[u16; LANES]) -> Self::V {
        // SAFETY: `v` is 16 readable u16.
        unsafe { u16::ld(v.as_ptr()) }
    }
    #[inline(always)]
    fn load_i8(self, v: &[i8; LANES]) -> Self::V {
        // SAFETY: `v` is 16 readable i8.
        unsafe { i8::ld(v.as_ptr()) }
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        // SAFETY: `out` is 16 writable f32.
        unsafe {
            for (q, x) in v.iter().enumerate() {
                vst1q_f32(out.as_mut_ptr().add(4 * q), *x);
            }
        }
    }
}
