//! AVX-512F instantiation of the kernels: one zmm register per 16-lane vector, up to 16 output
//! positions per tile. The generic code lives in [`super::gemm`], [`super::act`] and
//! [`super::norm`]; here it is compiled inside `#[target_feature]` functions, which may only be
//! reached through an [`Avx512`] token, and a token exists only where the CPU has the
//! instructions (compile-time target feature, or runtime detection with `std`).
#![allow(unsafe_code)]

use super::gemm::{conv_any, Call};
use super::padded::{conv_padded_any, flush_pairs, pair_rows, Ctx, Line, PGeom, Tiles};
use super::simd::{Elem, Simd, Typed3, LANES};
use super::winograd::{transform_on, Transform};
use super::x86_avx2::prefetch_pair;
use crate::weights::Weights;
use core::arch::x86_64::*;

/// Proof that AVX-512F (and FMA/F16C, implied by every AVX-512 CPU) is available.
#[derive(Clone, Copy, Debug)]
pub struct Avx512(());

impl Avx512 {
    /// The token, where the instructions exist.
    #[inline]
    pub fn new() -> Option<Self> {
        #[cfg(target_feature = "avx512f")]
        {
            Some(Avx512(()))
        }
        #[cfg(all(not(target_feature = "avx512f"), any(test, feature = "std")))]
        {
            if std::is_x86_feature_detected!("avx512f") {
                Some(Avx512(()))
            } else {
                None
            }
        }
        #[cfg(all(not(target_feature = "avx512f"), not(any(test, feature = "std"))))]
        {
            None
        }
    }

    /// One convolution call (see [`super::gemm::run`]).
    pub fn conv(self, c: &Call<'_>, y: &mut [f32]) {
        // SAFETY: the token exists only where AVX-512F is available (see `new`).
        unsafe { conv_impl(self, c, y) }
    }

    /// Whether the CPU also has AVX-512 BW and VNNI, which the integer i8 tiles need.
    #[inline]
    pub fn vnni(self) -> bool {
        #[cfg(all(target_feature = "avx512bw", target_feature = "avx512vnni"))]
        {
            true
        }
        #[cfg(all(
            not(all(target_feature = "avx512bw", target_feature = "avx512vnni")),
            any(test, feature = "std")
        ))]
        {
            std::is_x86_feature_detected!("avx512bw") && std::is_x86_feature_detected!("avx512vnni")
        }
        #[cfg(all(
            not(all(target_feature = "avx512bw", target_feature = "avx512vnni")),
            not(any(test, feature = "std"))
        ))]
        {
            false
        }
    }

    /// A convolution over a padded input (see [`super::padded`]); `act` as in
    /// [`conv_padded_any`] (needs [`Avx512::vnni`]: checked here).
    pub fn conv_padded(
        self,
        xp: &[f32],
        g: &PGeom,
        w: &Weights<'_>,
        b: Option<&[f32]>,
        act: Option<f32>,
        y: &mut [f32],
    ) {
        // the integer tiles' target features (`padded_tile` relies on this check)
        assert!(
            act.is_none() || self.vnni(),
            "integer i8 tiles need AVX-512 BW and VNNI"
        );
        // SAFETY: as in `conv`.
        unsafe { padded_impl(self, xp, g, w, b, act, y) }
    }

    /// One Winograd transform (see [`super::winograd`]).
    pub(crate) fn winograd(
        self,
        t: Transform<'_>,
        dims: (usize, usize, usize, usize),
        out: &mut [f32],
    ) {
        // SAFETY: as in `conv`.
        unsafe { winograd_impl(self, t, dims, out) }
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

#[target_feature(enable = "avx512f")]
fn conv_impl(t: Avx512, c: &Call<'_>, y: &mut [f32]) {
    conv_any::<Avx512, 4>(t, c, y)
}

#[target_feature(enable = "avx512f")]
fn padded_impl(
    t: Avx512,
    xp: &[f32],
    g: &PGeom,
    w: &Weights<'_>,
    b: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) {
    conv_padded_any::<Avx512>(t, xp, g, w, b, act, y)
}

#[target_feature(enable = "avx512f")]
fn winograd_impl(
    t: Avx512,
    tr: Transform<'_>,
    dims: (usize, usize, usize, usize),
    out: &mut [f32],
) {
    transform_on::<Avx512>(t, tr, dims, out)
}

/// A stored weight type, loaded from a raw pointer.
trait RawElem: Copy {
    /// 16 weights from `p` as f32.
    ///
    /// # Safety
    /// AVX-512F is available and `p` points at 16 readable elements.
    unsafe fn ld(p: *const Self) -> __m512;
}
impl RawElem for f32 {
    #[inline(always)]
    unsafe fn ld(p: *const f32) -> __m512 {
        // SAFETY: per the contract.
        unsafe { _mm512_loadu_ps(p) }
    }
}
impl RawElem for u16 {
    #[inline(always)]
    unsafe fn ld(p: *const u16) -> __m512 {
        // SAFETY: per the contract, `p` is 16 readable u16 (the load is unaligned).
        unsafe { Avx512(()).load_f16(&*(p as *const [u16; LANES])) }
    }
}
impl RawElem for i8 {
    #[inline(always)]
    unsafe fn ld(p: *const i8) -> __m512 {
        // SAFETY: per the contract, `p` is 16 readable i8.
        unsafe { Avx512(()).load_i8(&*(p as *const [i8; LANES])) }
    }
}

/// How far ahead of its loads the padded kernel prefetches each weight panel. Measured on a
/// 2048→2048 k 5 i8 conv at T = 4 cycling through 250 MB of weights (as one Push-T UNet step
/// does): 9.0 GB/s without, 11.4 at 512 B, 12.3 at 1 KiB, 12.7 at 4 KiB.
const PREFETCH_BYTES: usize = 4096;

/// One tile of the padded kernel (see [`Tiles`]), as its own function with raw-pointer loads
/// after one bounds check: written through slices, the accumulators were stored back to the
/// stack after every FMA (the bounds-check exits kept them in memory), at a third of the speed.
#[target_feature(enable = "avx512f")]
#[inline(never)]
// index loops on purpose: iterators over the accumulators let them escape to memory
#[allow(clippy::needless_range_loop)]
fn padded_tile_impl<
    W: RawElem,
    const R: usize,
    const P: usize,
    const NP: usize,
    const ST: usize,
>(
    ctx: &Ctx<'_, Avx512>,
    w: [&[W]; 3],
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    let g = ctx.g;
    let base = line.base + j0 * ST;
    // every weight read lies inside each of the NP panels, every input read inside `xp`
    // (checked here)
    let wlen = w[..NP].iter().map(|wk| wk.len()).min().unwrap_or(0);
    let offs = ctx.tile_offs(base, (R - 1) * ST * g.pitch + (P - 1) * ST + 1, wlen);
    let xp = ctx.xp.as_ptr();
    let wp: [*const W; NP] = core::array::from_fn(|k| w[k].as_ptr());
    let mut acc = [[[_mm512_setzero_ps(); P]; R]; NP];
    let ahead = PREFETCH_BYTES / core::mem::size_of::<W>();
    let mut wi = 0;
    for ci in 0..g.cin {
        let xc = base + ci * g.plane;
        for &off in offs {
            let o = xc + off;
            // SAFETY: AVX-512F is available; wi + 16 ≤ cin·taps·16 ≤ the length of every panel
            // slice (wi counts the cin·taps vectors), and o + r·ST·pitch + j·ST < xp.len()
            // (`tile_offs` checked the farthest read; `off` ≤ offs[taps − 1]).
            unsafe {
                // The weights stream from beyond the L2 (each is used by ≤ 16 positions, the
                // UNet's come from DRAM): ask for them PREFETCH_BYTES ahead. A prefetch never
                // faults, and `wrapping_add` makes the address computation defined even past
                // the end of the slice.
                for k in 0..NP {
                    _mm_prefetch::<_MM_HINT_T0>(wp[k].wrapping_add(wi + ahead) as *const i8);
                }
                let wv: [__m512; NP] = core::array::from_fn(|k| W::ld(wp[k].add(wi)));
                for r in 0..R {
                    let xr = xp.add(o + r * ST * g.pitch);
                    for j in 0..P {
                        let xb = _mm512_set1_ps(*xr.add(j * ST));
                        for k in 0..NP {
                            acc[k][r][j] = _mm512_fmadd_ps(wv[k], xb, acc[k][r][j]);
                        }
                    }
                }
            }
            wi += LANES;
        }
    }
    let mut sums = [[[[0.0f32; LANES]; P]; R]; NP];
    for k in 0..NP {
        for r in 0..R {
            for j in 0..P {
                // SAFETY: AVX-512F is available; the target is 16 writable f32.
                unsafe { _mm512_storeu_ps(sums[k][r][j].as_mut_ptr(), acc[k][r][j]) };
            }
        }
    }
    ctx.finish::<R, P, NP>(&sums, p, line, j0, y)
}

/// Run lengths the tiles are instantiated for: with three panels per tile (18 accumulators
/// at most: with the 3 weight vectors and the broadcasts in flight they stay in the 32
/// registers — 3 × 8 spilled and ran no faster than 2 × 6), two, and one (a panel count's
/// last panels). Measured on 21×21 … 3×3 maps on the 2-core Intel Xeon this was tuned on:
/// 3 panels × 6 positions 72–93 GMAC/s, 2 × 12 53.
const MENU1: [usize; 3] = [4, 8, 12];
/// See [`MENU1`].
const MENU2: [usize; 3] = [4, 6, 8];
/// See [`MENU1`].
const MENU3: [usize; 2] = [4, 6];
/// Run lengths of the integer tiles, which take one panel ([`super::padded`]); 10 and 11 cut the
/// trunk's 21- and 11-wide rows exactly. Longer runs spilled accumulators: 16 positions through
/// the stack 60–90 times per tile, 24 positions 190 times, and the 21×21 conv ran 1.3× slower at
/// 24 than at 12 (AMD EPYC Zen 4, 2026-12-21).
const INT_MENU1: [usize; 6] = [4, 6, 8, 10, 11, 12];

impl Tiles for Avx512 {
    const MENUS: [&'static [usize]; 3] = [&MENU1, &MENU2, &MENU3];
    const MAX_NP: usize = 3;
    const MAP3_NP: usize = 2;
    const INT_MAX_NP: usize = 1;
    const INT_MENUS: [&'static [usize]; 3] = [&INT_MENU1, &INT_MENU1, &INT_MENU1];
    const INT_MAP3_NP: usize = 1;

    #[inline(always)]
    fn tile_n<E: Elem>(
        self,
        ctx: &Ctx<'_, Self>,
        np: usize,
        rows: usize,
        n: usize,
        w: [&[E]; 3],
        p: usize,
        line: &Line,
        j0: usize,
        y: &mut [f32],
    ) {
        let st = ctx.g.stride;
        macro_rules! go {
            ($np:literal, $r:literal, $p:literal) => {
                if st == 1 {
                    padded_tile::<E, $r, $p, $np, 1>(ctx, w, p, line, j0, y)
                } else {
                    padded_tile::<E, $r, $p, $np, 2>(ctx, w, p, line, j0, y)
                }
            };
        }
        match (np, rows, n) {
            (2, 3, _) => go!(2, 3, 3),
            (1, 3, _) => go!(1, 3, 3),
            (3, _, 4) => go!(3, 1, 4),
            (3, _, _) => go!(3, 1, 6),
            (2, _, 4) => go!(2, 1, 4),
            (2, _, 6) => go!(2, 1, 6),
            (2, _, _) => go!(2, 1, 8),
            (1, _, 4) => go!(1, 1, 4),
            (1, _, 8) => go!(1, 1, 8),
            (1, _, 6) => int_only::<E, 6>(ctx, w, p, line, j0, y),
            (1, _, 10) => int_only::<E, 10>(ctx, w, p, line, j0, y),
            (1, _, 11) => int_only::<E, 11>(ctx, w, p, line, j0, y),
            _ => go!(1, 1, 12),
        }
    }
}

/// One tile of `Tiles::tile_n`'s shapes, on the stored type of `w`.
#[inline(always)]
fn padded_tile<E: Elem, const R: usize, const P: usize, const NP: usize, const ST: usize>(
    ctx: &Ctx<'_, Avx512>,
    w: [&[E]; 3],
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    // SAFETY: the token exists only where AVX-512F is available.
    unsafe {
        match E::typed(w) {
            Typed3::F32(w) => padded_tile_impl::<f32, R, P, NP, ST>(ctx, w, p, line, j0, y),
            Typed3::F16(w) => padded_tile_impl::<u16, R, P, NP, ST>(ctx, w, p, line, j0, y),
            // `ctx.act` is set only past `Avx512::conv_padded`'s VNNI check, and the integer
            // tiles take one panel (`INT_MAX_NP`, `INT_MAP3_NP`): no integer tile of more
            // panels is compiled
            Typed3::I8(w) => match ctx.act {
                Some(sx) if NP == 1 => int_tile_impl::<R, P, ST>(ctx, w[0], sx, p, line, j0, y),
                Some(_) => unreachable!("an integer tile of {NP} panels"),
                None => padded_tile_impl::<i8, R, P, NP, ST>(ctx, w, p, line, j0, y),
            },
        }
    }
}

/// A tile shape only the integer tiles take (from [`INT_MENU1`]).
#[inline(always)]
fn int_only<E: Elem, const P: usize>(
    ctx: &Ctx<'_, Avx512>,
    w: [&[E]; 3],
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    match (E::typed(w), ctx.act) {
        // SAFETY: as in `padded_tile` (`ctx.act` is set only past the VNNI check)
        (Typed3::I8(w), Some(sx)) => unsafe {
            if ctx.g.stride == 1 {
                int_tile_impl::<1, P, 1>(ctx, w[0], sx, p, line, j0, y)
            } else {
                int_tile_impl::<1, P, 2>(ctx, w[0], sx, p, line, j0, y)
            }
        },
        _ => unreachable!("an integer tile shape without the integer tiles"),
    }
}

/// The integer form of [`padded_tile_impl`] (see [`super::padded`]), with AVX-512 VNNI: `xp`
/// holds the input as channel pairs of i16, and `vpdpwssd` multiplies each by the panel's two
/// channels' i8 weights widened to i16 (lane l: (w_2kp,l, w_2kp+1,l)) and adds both products
/// to the i32 accumulator; every [`flush_pairs`] pairs the sums move into f32, times the
/// activation scale `sx`. One panel ([`Tiles::INT_MAX_NP`]), one zmm accumulator per position:
/// runs of [`INT_MENU1`] and the 3×3 map (R = 3, P = 3).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
#[inline(never)]
#[allow(clippy::needless_range_loop)]
fn int_tile_impl<const R: usize, const P: usize, const ST: usize>(
    ctx: &Ctx<'_, Avx512>,
    w: &[i8],
    sx: f32,
    p: usize,
    line: &Line,
    j0: usize,
    y: &mut [f32],
) {
    let g = ctx.g;
    let base = line.base + j0 * ST;
    // every weight read lies inside the panel, every input read inside `xp` (checked here:
    // pair kp reads the words of plane kp ≤ cin − 1)
    let offs = ctx.tile_offs(base, (R - 1) * ST * g.pitch + (P - 1) * ST + 1, w.len());
    let taps = offs.len();
    let xq = ctx.xp.as_ptr() as *const i32;
    let mut acc = [[_mm512_setzero_si512(); P]; R];
    let mut sums = [[[[0.0f32; LANES]; P]; R]; 1];
    let sxv = _mm512_set1_ps(sx);
    let (pairs, flush) = (g.cin.div_ceil(2), flush_pairs(taps));
    let mut left = flush;
    for kp in 0..pairs {
        let (wa, wb) = pair_rows(w, g.cin, taps, kp);
        let (wa, wb) = (wa.as_ptr(), wb.as_ptr());
        prefetch_pair(wa, taps);
        let xc = base + kp * g.plane;
        for (t, &off) in offs.iter().enumerate() {
            // SAFETY: AVX-512F/BW/VNNI are available (`Avx512::conv_padded` checked VNNI before
            // `ctx.act` could reach here); `wa` and `wb` hold taps rows of 16 (`pair_rows`),
            // and xc + off + r·ST·pitch + j·ST < xp.len() (`tile_offs` checked the farthest read
            // of plane cin − 1 ≥ kp); f32 and i32 have one size and alignment.
            unsafe {
                let a = _mm_loadu_si128(wa.add(t * LANES) as *const __m128i);
                let b = _mm_loadu_si128(wb.add(t * LANES) as *const __m128i);
                let wv = _mm512_cvtepi8_epi16(_mm256_set_m128i(
                    _mm_unpackhi_epi8(a, b),
                    _mm_unpacklo_epi8(a, b),
                ));
                for r in 0..R {
                    let xr = xq.add(xc + off + r * ST * g.pitch);
                    for j in 0..P {
                        let xb = _mm512_set1_epi32(*xr.add(j * ST));
                        acc[r][j] = _mm512_dpwssd_epi32(acc[r][j], wv, xb);
                    }
                }
            }
        }
        left -= 1;
        if left == 0 || kp + 1 == pairs {
            left = flush;
            for r in 0..R {
                for j in 0..P {
                    let s = sums[0][r][j].as_mut_ptr();
                    // SAFETY: AVX-512F is available; `s` is 16 writable f32.
                    unsafe {
                        let f = _mm512_cvtepi32_ps(acc[r][j]);
                        _mm512_storeu_ps(s, _mm512_fmadd_ps(f, sxv, _mm512_loadu_ps(s)));
                    }
                    acc[r][j] = _mm512_setzero_si512();
                }
            }
        }
    }
    ctx.finish::<R, P, 1>(&sums, p, line, j0, y)
}

#[target_feature(enable = "avx512f")]
fn mish_impl(x: &mut [f32]) {
    super::act::mish_portable(x)
}

#[target_feature(enable = "avx512f")]
fn gn_impl(x: &mut [f32], ch: usize, groups: usize, g: &[f32], b: &[f32], eps: f32) {
    super::norm::group_norm_portable(x, ch, groups, g, b, eps)
}

#[target_feature(enable = "avx512f")]
fn exp_impl(x: &mut [f32], m: f32) -> f32 {
    super::act::exp_shift_sum_portable(x, m)
}

impl Simd for Avx512 {
    type V = __m512;
    #[inline(always)]
    fn zero(self) -> __m512 {
        // SAFETY: AVX-512F is available (token); no memory is touched.
        unsafe { _mm512_setzero_ps() }
    }
    #[inline(always)]
    fn splat(self, x: f32) -> __m512 {
        // SAFETY: as in `zero`.
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    fn fma(self, a: __m512, b: __m512, c: __m512) -> __m512 {
        // SAFETY: as in `zero`.
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    fn add(self, a: __m512, b: __m512) -> __m512 {
        // SAFETY: as in `zero`.
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    fn load(self, v: &[f32; LANES]) -> __m512 {
        // SAFETY: AVX-512F is available; `v` is 16 readable f32 (unaligned load).
        unsafe { _mm512_loadu_ps(v.as_ptr()) }
    }
    #[inline(always)]
    fn load_f16(self, v: &[u16; LANES]) -> __m512 {
        // SAFETY: AVX-512F is available; `v` is 32 readable bytes (unaligned load).
        unsafe { _mm512_cvtph_ps(_mm256_loadu_si256(v.as_ptr() as *const __m256i)) }
    }
    #[inline(always)]
    fn load_i8(self, v: &[i8; LANES]) -> __m512 {
        // SAFETY: AVX-512F is available; `v` is 16 readable bytes (unaligned load).
        unsafe {
            _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128(
                v.as_ptr() as *const __m128i
            )))
        }
    }
    #[inline(always)]
    fn stage(self, dst: &mut [f32], src: &[f32]) {
        let n = dst.len().min(src.len());
        let mut i = 0;
        while i < n {
            let m = (n - i).min(LANES);
            let k = ((1u32 << m) - 1) as __mmask16;
            // SAFETY: AVX-512F is available; lanes i..i+m are within both slices (m ≤ n − i)
            // and masked-off lanes are neither read nor written (fault suppression).
            unsafe {
                let v = _mm512_maskz_loadu_ps(k, src.as_ptr().add(i));
                _mm512_mask_storeu_ps(dst.as_mut_ptr().add(i), k, v);
            }
            i += LANES;
        }
    }
    #[inline(always)]
    fn store(self, v: __m512, out: &mut [f32; LANES]) {
        // SAFETY: AVX-512F is available; `out` is 16 writable f32 (unaligned store).
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), v) }
    }
}
