//! The one convolution micro-kernel (implicit GEMM, output channels in vector lanes) and the
//! choice of instruction set.
//!
//! Every conv2d, conv1d, linear and transposed conv1d is one call of [`conv`]: the weights are
//! packed by the converter into panels of [`LANES`] output channels, `[panel][ci][ky][kx][lane]`
//! (see [`crate::weights`]). For each panel and each run of P output positions of one output row,
//! the kernel keeps P accumulators of 16 lanes (one per position), and for each reduction index
//! (ci, ky, kx) loads one weight vector and multiply-adds it with the broadcast input scalar of
//! each position. The input stays channels-first and unpadded: rows above/below the image are
//! skipped by restricting ky (from the shape only); a run whose taps leave the row on the left or
//! right reads its row segment from a small zero-filled stack line (`(P−1)·stride + kw` values,
//! the valid part copied per (ci, ky)); interior runs read the input in place. Nothing depends on
//! the data: the instruction count is a function of the shapes.
//!
//! The instruction set is abstracted by [`Simd`] (one 16-lane f32 vector and its loads); the same
//! generic code is instantiated for the portable path here (fixed-size `[f32; 16]` arrays the
//! compiler vectorises), and for AVX2+FMA+F16C and AVX-512 in `x86_avx2.rs` / `x86_avx512.rs`
//! inside `#[target_feature]` functions. [`path`](super::dispatch::path) picks one: at compile time from the enabled
//! target features, or (with the `std` feature) by runtime detection, cached; tests force one
//! with `set_path`.
#![forbid(unsafe_code)]

use super::simd::{Elem, Simd, LANES};
use crate::weights::Weights;

/// Longest staged row segment: (P − 1)·stride + kw for P ≤ 16, stride ≤ 2, kw ≤ 34.
const LINE: usize = 64;

/// Geometry of one convolution: input (cin, h, w), kernel kh×kw, one stride for both axes,
/// zero padding, output (ho, wo) (given, so a transposed conv's phases can use any length).
/// A 1-D conv is h = kh = 1, pad_h = 0; a linear layer is additionally w = kw = ho = wo = 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geom {
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width (or length).
    pub w: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Rows of zero padding above and below.
    pub pad_h: usize,
    /// Columns of zero padding left and right.
    pub pad_w: usize,
    /// Output height.
    pub ho: usize,
    /// Output width.
    pub wo: usize,
}

impl Geom {
    /// Reduction length per output channel: cin·kh·kw.
    pub const fn reduce(&self) -> usize {
        self.cin * self.kh * self.kw
    }
}

/// Where the outputs go: channel o, output position q = oy·wo + ox is written to
/// `y[off + o·cstride + q·step]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Out {
    /// First element.
    pub off: usize,
    /// Distance between channels.
    pub cstride: usize,
    /// Distance between output positions.
    pub step: usize,
}

/// One convolution call on packed weights.
#[derive(Clone, Copy, Debug)]
pub struct Call<'a> {
    /// Input, (cin, h, w).
    pub x: &'a [f32],
    /// Geometry.
    pub g: Geom,
    /// Packed weights (a panel is `g.reduce()·16` elements from `wbase + panel·panel_stride`).
    pub w: Weights<'a>,
    /// Element offset of panel 0.
    pub wbase: usize,
    /// Elements between panels.
    pub panel_stride: usize,
    /// Output channels (the last panel may be partly padding).
    pub cout: usize,
    /// One bias per output channel.
    pub bias: Option<&'a [f32]>,
    /// Output addressing.
    pub out: Out,
}

/// [`conv`] for whichever stored type `c.w` has.
#[inline(always)]
pub fn conv_any<S: Simd, const PMAX: usize>(s: S, c: &Call<'_>, y: &mut [f32]) {
    match c.w {
        Weights::F32(w) => conv::<S, f32, PMAX>(s, c, w, None, y),
        Weights::F16(w) => conv::<S, u16, PMAX>(s, c, w, None, y),
        Weights::I8 { q, scale } => conv::<S, i8, PMAX>(s, c, q, Some(scale), y),
    }
}

/// Range of kernel rows ky whose input row oy·s + ky − p lies in 0..h.
#[inline(always)]
fn ky_range(oy: usize, g: &Geom) -> (usize, usize) {
    let base = oy * g.stride;
    let lo = g.pad_h.saturating_sub(base).min(g.kh);
    let hi = (g.h + g.pad_h).saturating_sub(base).min(g.kh);
    (lo, hi.max(lo))
}

/// The convolution over all panels and output positions. `PMAX` is the register budget in
/// 16-lane accumulators: an output row is cut into runs of `len` ≤ PMAX positions, and when a
/// run is short, `np` = PMAX / len panels (up to 4) share it, so each broadcast input feeds
/// `np` weight vectors and there are enough independent accumulators to hide the FMA latency.
#[inline(always)]
pub fn conv<S: Simd, E: Elem, const PMAX: usize>(
    s: S,
    c: &Call<'_>,
    w: &[E],
    scale: Option<&[f32]>,
    y: &mut [f32],
) {
    let g = &c.g;
    if g.h == 1 && g.w == 1 && g.kh == 1 && g.kw == 1 && g.ho == 1 && g.wo == 1 {
        return matvec(s, c, w, scale, y);
    }
    assert!(
        15 * g.stride.min(2) + g.kw <= LINE,
        "kernel too wide for the staging line"
    );
    let r = g.reduce() * LANES;
    let runs = g.wo.div_ceil(PMAX).max(1);
    let len = g.wo.div_ceil(runs);
    // when a run is a whole short row, a tile takes several rows (≤ 4)
    let rows = if runs == 1 {
        (PMAX / len.max(1)).clamp(1, 4).min(g.ho.max(1))
    } else {
        1
    };
    let np_full = match (rows, PMAX / len.max(1)) {
        (1, 2 | 3) => 2,
        (1, 4..) => 4,
        _ => 1,
    };
    let panels = c.cout.div_ceil(LANES);
    let epilogue = |p: usize| {
        let valid = (c.cout - p * LANES).min(LANES);
        let mut bias = [0.0f32; LANES];
        if let Some(b) = c.bias {
            bias[..valid].copy_from_slice(&b[p * LANES..p * LANES + valid]);
        }
        Epilogue {
            bias: s.load(&bias),
            scale: scale.map(|sc| {
                let a: &[f32; LANES] = sc[p * LANES..p * LANES + LANES]
                    .try_into()
                    .expect("16 scales");
                s.load(a)
            }),
            chan0: p * LANES,
            valid,
        }
    };
    let panel = |p: usize| {
        let start = c.wbase + p * c.panel_stride;
        &w[start..start + r]
    };
    let mut p = 0;
    while p < panels {
        let np = if panels - p >= np_full { np_full } else { 1 };
        let eps = [0, 1, 2, 3].map(|k| epilogue(p + k.min(np - 1)));
        let wps = [0, 1, 2, 3].map(|k| panel(p + k.min(np - 1)));
        let mut oy = 0;
        while oy < g.ho {
            let nr = (g.ho - oy).min(rows);
            let mut ox = 0;
            while ox < g.wo {
                let n = (g.wo - ox).min(len);
                let t = Tile {
                    oy,
                    ox,
                    wps: &wps,
                    eps: &eps,
                };
                match g.stride {
                    1 => tile_n::<S, E, PMAX, 1>(n, nr, np, s, c, &t, y),
                    2 => tile_n::<S, E, PMAX, 2>(n, nr, np, s, c, &t, y),
                    _ => tile::<S, E, 1, 1, 1, 0>(s, c, &t, y),
                }
                ox += if g.stride <= 2 { n } else { 1 };
            }
            oy += if g.stride <= 2 { nr } else { 1 };
        }
        p += np;
    }
}

/// A linear layer (one output position): four panels at a time, each with two accumulators
/// (even and odd input index, added at the end) so eight independent FMA chains hide the
/// latency; the input is walked once per four panels, the weights once.
#[inline(always)]
fn matvec<S: Simd, E: Elem>(s: S, c: &Call<'_>, w: &[E], scale: Option<&[f32]>, y: &mut [f32]) {
    let cin = c.g.cin;
    let x = &c.x[..cin];
    let r = cin * LANES;
    let panels = c.cout.div_ceil(LANES);
    let mut p = 0;
    while p < panels {
        let np = (panels - p).min(4);
        // the missing panels of a short group repeat the last real one (computed, not stored)
        let wps: [&[E]; 4] = core::array::from_fn(|k| {
            let a = c.wbase + (p + k.min(np - 1)) * c.panel_stride;
            &w[a..a + r]
        });
        let mut even = [s.zero(); 4];
        let mut odd = [s.zero(); 4];
        let pairs = cin / 2;
        for i in 0..pairs {
            let (xe, xo) = (s.splat(x[2 * i]), s.splat(x[2 * i + 1]));
            for k in 0..4 {
                let we: &[E; LANES] = wps[k][2 * i * LANES..(2 * i + 1) * LANES]
                    .try_into()
                    .expect("16 lanes");
                let wo: &[E; LANES] = wps[k][(2 * i + 1) * LANES..(2 * i + 2) * LANES]
                    .try_into()
                    .expect("16 lanes");
                even[k] = s.fma(E::load(s, we), xe, even[k]);
                odd[k] = s.fma(E::load(s, wo), xo, odd[k]);
            }
        }
        if cin % 2 == 1 {
            let xl = s.splat(x[cin - 1]);
            for k in 0..4 {
                let wl: &[E; LANES] = wps[k][(cin - 1) * LANES..cin * LANES]
                    .try_into()
                    .expect("16 lanes");
                even[k] = s.fma(E::load(s, wl), xl, even[k]);
            }
        }
        let mut tmp = [0.0f32; LANES];
        for k in 0..np {
            let pk = p + k;
            let valid = (c.cout - pk * LANES).min(LANES);
            let mut bias = [0.0f32; LANES];
            if let Some(b) = c.bias {
                bias[..valid].copy_from_slice(&b[pk * LANES..pk * LANES + valid]);
            }
            let (acc, bias) = (s.add(even[k], odd[k]), s.load(&bias));
            // the same epilogue as the tiles: sum·scale + bias, fused
            let v = match scale {
                Some(sc) => {
                    let a: &[f32; LANES] = sc[pk * LANES..pk * LANES + LANES]
                        .try_into()
                        .expect("16 scales");
                    s.fma(acc, s.load(a), bias)
                }
                None => s.add(acc, bias),
            };
            s.store(v, &mut tmp);
            for (l, v) in tmp[..valid].iter().enumerate() {
                y[c.out.off + (pk * LANES + l) * c.out.cstride] = *v;
            }
        }
        p += np;
    }
}

/// One tile's position and panels.
struct Tile<'t, E, V> {
    oy: usize,
    ox: usize,
    wps: &'t [&'t [E]; 4],
    eps: &'t [Epilogue<V>; 4],
}

/// The tile menu: tiles of at most 4 accumulators (every path; on AVX-512 this kernel serves only
/// the keypoint 1×1 conv, every other conv runs on the padded tiles, and linear layers on the
/// matrix-vector path).
macro_rules! tile_menu {
    (@arms $n:ident, $nr:ident, $np:ident, $s:ident, $c:ident, $t:ident, $y:ident, $S:ident,
     $E:ident, $ST:ident; $($npv:literal $r:literal: $($p:literal)*;)*) => {
        match ($np, $nr, $n) {
            $($(($npv, $r, $p) => tile::<$S, $E, $p, $r, $npv, $ST>($s, $c, $t, $y),)*)*
            _ => tile::<$S, $E, 1, 1, 1, $ST>($s, $c, $t, $y),
        }
    };
    (small, $($a:ident),*) => {
        tile_menu!(@arms $($a),*;
            1 1: 2 3 4;
            1 2: 1 2;
            1 3: 1;
            1 4: 1;
            2 1: 1 2;
            4 1: 1;
        )
    };
}

/// [`tile`] with the run length `n`, row count `nr` and panel count `np` as constants
/// (n·nr·np ≤ PMAX). Only the menu that fits the register budget is named (a named tile is
/// compiled even where no input could select it; the `if` on the constant is resolved before
/// code generation).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile_n<S: Simd, E: Elem, const PMAX: usize, const ST: usize>(
    n: usize,
    nr: usize,
    np: usize,
    s: S,
    c: &Call<'_>,
    t: &Tile<'_, E, S::V>,
    y: &mut [f32],
) {
    tile_menu!(small, n, nr, np, s, c, t, y, S, E, ST)
}

/// Per-panel output transform: acc·scale + bias, lanes chan0.. of which `valid` are real.
struct Epilogue<V> {
    bias: V,
    scale: Option<V>,
    chan0: usize,
    valid: usize,
}

/// Output rows oy..oy+R, columns ox0..ox0+P, of NP panels. `ST` is the stride (0: read it
/// from the geometry).
#[inline(always)]
fn tile<S: Simd, E: Elem, const P: usize, const R: usize, const NP: usize, const ST: usize>(
    s: S,
    c: &Call<'_>,
    t: &Tile<'_, E, S::V>,
    y: &mut [f32],
) {
    let g = &c.g;
    let (oy, ox0) = (t.oy, t.ox);
    let st = if ST == 0 { g.stride } else { ST };
    // kernel rows any of the R output rows needs; a row whose input row is outside the image
    // reads zeros
    let (ky0, _) = ky_range(oy + R - 1, g);
    let (_, ky1) = ky_range(oy, g);
    // input columns the run reads: [ix0, ix0 + span) (ix0 may be negative)
    let span = (P - 1) * st + g.kw;
    let ix0 = (ox0 * st) as isize - g.pad_w as isize;
    let interior = ix0 >= 0 && ix0 as usize + span <= g.w;
    let lo = ix0.max(0) as usize;
    let hi = ((ix0 + span as isize).min(g.w as isize).max(lo as isize)) as usize;
    let (blo, bhi) = ((lo as isize - ix0) as usize, (hi as isize - ix0) as usize);
    let mut lines = [[0.0f32; LINE]; R];
    let zeros = [0.0f32; LINE];
    let mut acc = [[[s.zero(); P]; R]; NP];
    let kk = g.kh * g.kw * LANES;
    let wps: [&[E]; NP] = core::array::from_fn(|k| t.wps[k]);
    for ci in 0..g.cin {
        let wc: [&[E]; NP] = core::array::from_fn(|k| &wps[k][ci * kk..(ci + 1) * kk]);
        for ky in ky0..ky1.max(ky0) {
            let mut xr: [&[f32]; R] = [&zeros[..span]; R];
            for (r, line) in lines.iter_mut().enumerate() {
                let iy = ((oy + r) * st + ky) as isize - g.pad_h as isize;
                if iy < 0 || iy >= g.h as isize {
                    continue;
                }
                let row = (ci * g.h + iy as usize) * g.w;
                xr[r] = if interior {
                    let a = row + ix0 as usize;
                    &c.x[a..a + span]
                } else {
                    s.stage(&mut line[blo..bhi], &c.x[row + lo..row + hi]);
                    &line[..span]
                };
            }
            let wrow: [&[E]; NP] =
                core::array::from_fn(|k| &wc[k][ky * g.kw * LANES..(ky + 1) * g.kw * LANES]);
            for kx in 0..g.kw {
                // a plain loop, not `array::from_fn`: its closure was not always inlined, and
                // outside the `#[target_feature]` function the load intrinsics became calls
                // (the AVX2 i8 path ran 4× slower than the portable one)
                let mut wv = [s.zero(); NP];
                for (k, v) in wv.iter_mut().enumerate() {
                    *v = E::load(
                        s,
                        wrow[k][kx * LANES..(kx + 1) * LANES]
                            .try_into()
                            .expect("16 lanes"),
                    );
                }
                for r in 0..R {
                    let xs = &xr[r][kx..kx + (P - 1) * st + 1];
                    for j in 0..P {
                        let xb = s.splat(xs[j * st]);
                        for k in 0..NP {
                            acc[k][r][j] = s.fma(wv[k], xb, acc[k][r][j]);
                        }
                    }
                }
            }
        }
    }
    // The sums go through memory before the epilogue: iterating over the accumulators by
    // reference let them escape, and the compiler then stored each one back to the stack
    // after every FMA of the loop above.
    let mut sums = [[[[0.0f32; LANES]; P]; R]; NP];
    for k in 0..NP {
        for r in 0..R {
            for j in 0..P {
                s.store(acc[k][r][j], &mut sums[k][r][j]);
            }
        }
    }
    let mut tmp = [0.0f32; LANES];
    for (k, acc) in sums.iter().enumerate() {
        let ep = &t.eps[k];
        for (r, acc) in acc.iter().enumerate() {
            for (j, a) in acc.iter().enumerate() {
                let a = s.load(a);
                let v = match ep.scale {
                    Some(sc) => s.fma(a, sc, ep.bias),
                    None => s.add(a, ep.bias),
                };
                s.store(v, &mut tmp);
                let q = (oy + r) * g.wo + ox0 + j;
                let base = c.out.off + ep.chan0 * c.out.cstride + q * c.out.step;
                for (l, v) in tmp[..ep.valid].iter().enumerate() {
                    y[base + l * c.out.cstride] = *v;
                }
            }
        }
    }
}
