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

/// [`conv_staged`] for whichever stored type `c.w` has.
#[inline(always)]
pub fn conv_any_staged<S: Simd, const PMAX: usize>(s: S, c: &Call<'_>, y: &mut [f32]) {
    match c.w {
        Weights::F32(w) => conv_staged::<S, f32, PMAX>(s, c, w, None, y),
        Weights::F16(w) => conv_staged::<S, u16, PMAX>(s, c, w, None, y),
        Weights::I8 { q, scale } => conv_staged::<S, i8, PMAX>(s, c, q, Some(scale), y),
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
    if is_linear(g) {
        return matvec(s, c, w, scale, y);
    }
    let plan = Plan::new::<PMAX>(c);
    let mut p = 0;
    while p < plan.panels {
        let np = plan.np(p);
        let wps = panels(c, w, p, np);
        plan.sweep::<S, E, PMAX>(s, c, p, np, scale, &wps, Reduce::whole(g), y);
        p += np;
    }
}

/// The stored weights of the `np` panels from `p` (the missing ones of a short group repeat
/// the last real one).
#[inline(always)]
fn panels<'w, E: Elem>(c: &Call<'_>, w: &'w [E], p: usize, np: usize) -> [&'w [E]; 4] {
    let r = c.g.reduce() * LANES;
    [0, 1, 2, 3].map(|k| {
        let start = c.wbase + (p + k.min(np - 1)) * c.panel_stride;
        &w[start..start + r]
    })
}

/// f32 values a staged weight block holds (32 KiB of stack). Measured on the portable path
/// (x86_64, the trunk's 3×3 convolutions, f16 and i8): 32 KiB beat 8 and 16 KiB by 5–9 %,
/// fewer blocks meaning fewer passes of the partial sums through `y`; the firmware image's
/// stack high-water mark is the same with it (its peak is in `Policy` construction).
pub const STAGE: usize = 8192;

/// [`conv`] for the portable path, where widening f16 or i8 weights costs as much as the
/// multiply-adds it feeds (a branch-free bit conversion or an int-to-float per weight, where a
/// vector ISA has one instruction). The reduction is cut into blocks of input channels whose
/// widened weights fit [`STAGE`]; each block is widened once onto the stack and swept over every
/// output position, the partial sums waiting in `y` between blocks. Every output is the same
/// sequence of f32 operations as in [`conv`] (the same terms, added in the same order onto the
/// same accumulator), so the result is bit for bit [`conv`]'s; only the number of conversions
/// changes: once per map instead of once per tile. The staged sweeps of both types and the f32
/// weights' sweep are one compiled function (`sweep_f32`). A call with one tile per panel
/// group (nothing to reuse) is [`conv`]; a kernel whose panels' block of one channel does not
/// fit the stage (more than `STAGE / 16` taps: none in these models) runs position by position
/// on its stored weights.
#[inline(always)]
pub fn conv_staged<S: Simd, E: Elem, const PMAX: usize>(
    s: S,
    c: &Call<'_>,
    w: &[E],
    scale: Option<&[f32]>,
    y: &mut [f32],
) {
    let g = &c.g;
    if is_linear(g) {
        return matvec(s, c, w, scale, y);
    }
    let kk = g.kh * g.kw * LANES;
    let plan = Plan::new::<PMAX>(c);
    if let Some(wf) = E::as_f32(w) {
        // nothing to widen: the whole reduction in one sweep
        let mut p = 0;
        while p < plan.panels {
            let np = plan.np(p);
            let wps = panels(c, wf, p, np);
            sweep_f32::<S, PMAX>(&plan, s, c, p, np, scale, &wps, Reduce::whole(g), y);
            p += np;
        }
        return;
    }
    if plan.tiles < 2 {
        // one tile per panel group: nothing to reuse, widened in registers
        return conv::<S, E, PMAX>(s, c, w, scale, y);
    }
    if plan.np_full * kk > STAGE {
        return slow(s, c, w, scale, y);
    }
    let mut stage = [0.0f32; STAGE];
    let mut p = 0;
    while p < plan.panels {
        let np = plan.np(p);
        let blk = STAGE / (np * kk);
        let mut ci0 = 0;
        while ci0 < g.cin {
            let ci1 = (ci0 + blk).min(g.cin);
            let n = (ci1 - ci0) * kk;
            for k in 0..np {
                let src = c.wbase + (p + k) * c.panel_stride + ci0 * kk;
                E::widen(&w[src..src + n], &mut stage[k * n..(k + 1) * n]);
            }
            let wps: [&[f32]; 4] = [0, 1, 2, 3].map(|k| {
                let a = k.min(np - 1) * n;
                &stage[a..a + n]
            });
            let red = Reduce {
                ci0,
                ci1,
                first: ci0 == 0,
                last: ci1 == g.cin,
            };
            sweep_f32::<S, PMAX>(&plan, s, c, p, np, scale, &wps, red, y);
            ci0 = ci1;
        }
        p += np;
    }
}

/// [`Plan::sweep`] on f32 weights, compiled once for the portable path's three weight types.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn sweep_f32<S: Simd, const PMAX: usize>(
    plan: &Plan,
    s: S,
    c: &Call<'_>,
    p: usize,
    np: usize,
    scale: Option<&[f32]>,
    wps: &[&[f32]; 4],
    red: Reduce,
    y: &mut [f32],
) {
    plan.sweep::<S, f32, PMAX>(s, c, p, np, scale, wps, red, y)
}

/// Every output position on its own with the stored weights (one panel, one position per tile).
fn slow<S: Simd, E: Elem>(s: S, c: &Call<'_>, w: &[E], scale: Option<&[f32]>, y: &mut [f32]) {
    let plan = Plan {
        len: 1,
        rows: 1,
        np_full: 1,
        panels: c.cout.div_ceil(LANES),
        tiles: c.g.ho * c.g.wo,
    };
    for p in 0..plan.panels {
        let wps = panels(c, w, p, 1);
        plan.sweep_single::<S, E>(s, c, p, scale, &wps, Reduce::whole(&c.g), y);
    }
}

/// A linear layer: one output position from one input vector.
#[inline(always)]
fn is_linear(g: &Geom) -> bool {
    g.h == 1 && g.w == 1 && g.kh == 1 && g.kw == 1 && g.ho == 1 && g.wo == 1
}

/// How [`conv`] cuts a call into tiles.
struct Plan {
    /// Positions per run of an output row.
    len: usize,
    /// Output rows per tile (> 1 when a run is a whole short row).
    rows: usize,
    /// Panels a tile takes where enough remain.
    np_full: usize,
    /// Panels of the call.
    panels: usize,
    /// Tiles per panel group.
    tiles: usize,
}

/// The slice of the reduction (input channels `ci0..ci1`) a sweep adds; `first`: the
/// accumulators start at zero (else from the partial sums in `y`); `last`: the epilogue writes
/// the outputs (else the partial sums go to `y`).
#[derive(Clone, Copy, Debug)]
struct Reduce {
    ci0: usize,
    ci1: usize,
    first: bool,
    last: bool,
}

impl Reduce {
    /// The whole reduction at once.
    #[inline(always)]
    fn whole(g: &Geom) -> Self {
        Reduce {
            ci0: 0,
            ci1: g.cin,
            first: true,
            last: true,
        }
    }
}

impl Plan {
    #[inline(always)]
    fn new<const PMAX: usize>(c: &Call<'_>) -> Self {
        let g = &c.g;
        assert!(
            15 * g.stride.min(2) + g.kw <= LINE,
            "kernel too wide for the staging line"
        );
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
        Plan {
            len,
            rows,
            np_full,
            panels: c.cout.div_ceil(LANES),
            tiles: if g.stride <= 2 {
                g.ho.div_ceil(rows) * g.wo.div_ceil(len)
            } else {
                g.ho * g.wo
            },
        }
    }

    /// Panels of the group starting at panel `p`.
    #[inline(always)]
    fn np(&self, p: usize) -> usize {
        if self.panels - p >= self.np_full {
            self.np_full
        } else {
            1
        }
    }

    /// [`Plan::sweep`] with one-position tiles of one panel only.
    #[allow(clippy::too_many_arguments)]
    fn sweep_single<S: Simd, E: Elem>(
        &self,
        s: S,
        c: &Call<'_>,
        p: usize,
        scale: Option<&[f32]>,
        wps: &[&[E]; 4],
        red: Reduce,
        y: &mut [f32],
    ) {
        let eps = [0, 1, 2, 3].map(|_| self.epilogue(s, c, p, scale));
        for oy in 0..c.g.ho {
            for ox in 0..c.g.wo {
                let t = Tile {
                    oy,
                    ox,
                    wps,
                    eps: &eps,
                    red,
                };
                tile::<S, E, 1, 1, 1, 0>(s, c, &t, y);
            }
        }
    }

    /// Panel `p`'s epilogue.
    #[inline(always)]
    fn epilogue<S: Simd>(
        &self,
        s: S,
        c: &Call<'_>,
        p: usize,
        scale: Option<&[f32]>,
    ) -> Epilogue<S::V> {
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
    }

    /// Every tile of the `np` panels from `p` (weights `wps`, indexed from `red.ci0`) over the
    /// reduction slice `red`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn sweep<S: Simd, E: Elem, const PMAX: usize>(
        &self,
        s: S,
        c: &Call<'_>,
        p: usize,
        np: usize,
        scale: Option<&[f32]>,
        wps: &[&[E]; 4],
        red: Reduce,
        y: &mut [f32],
    ) {
        let g = &c.g;
        let eps = [0, 1, 2, 3].map(|k| self.epilogue(s, c, p + k.min(np - 1), scale));
        let mut oy = 0;
        while oy < g.ho {
            let nr = (g.ho - oy).min(self.rows);
            let mut ox = 0;
            while ox < g.wo {
                let n = (g.wo - ox).min(self.len);
                let t = Tile {
                    oy,
                    ox,
                    wps,
                    eps: &eps,
                    red,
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

/// One tile's position, panels and reduction slice.
struct Tile<'t, E, V> {
    oy: usize,
    ox: usize,
    wps: &'t [&'t [E]; 4],
    eps: &'t [Epilogue<V>; 4],
    red: Reduce,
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
/// from the geometry). (The accumulators are indexed, never iterated by reference: see the
/// note before the epilogue.)
#[inline(always)]
#[allow(clippy::needless_range_loop)]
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
    // the output address of panel k's lane 0 at row r, position j
    let at = |k: usize, r: usize, j: usize| {
        let q = (oy + r) * g.wo + ox0 + j;
        c.out.off + t.eps[k].chan0 * c.out.cstride + q * c.out.step
    };
    if !t.red.first {
        let mut tmp = [0.0f32; LANES];
        for k in 0..NP {
            for r in 0..R {
                for j in 0..P {
                    let base = at(k, r, j);
                    let lanes = y[base..].iter().step_by(c.out.cstride);
                    for (v, o) in tmp[..t.eps[k].valid].iter_mut().zip(lanes) {
                        *v = *o;
                    }
                    acc[k][r][j] = s.load(&tmp);
                }
            }
        }
    }
    let kk = g.kh * g.kw * LANES;
    let wps: [&[E]; NP] = core::array::from_fn(|k| t.wps[k]);
    let ci0 = t.red.ci0;
    for ci in ci0..t.red.ci1 {
        let wc: [&[E]; NP] =
            core::array::from_fn(|k| &wps[k][(ci - ci0) * kk..(ci - ci0 + 1) * kk]);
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
                let v = if t.red.last {
                    let a = s.load(a);
                    match ep.scale {
                        Some(sc) => s.fma(a, sc, ep.bias),
                        None => s.add(a, ep.bias),
                    }
                } else {
                    // a partial sum, kept as it is for the next slice
                    s.load(a)
                };
                s.store(v, &mut tmp);
                let base = at(k, r, j);
                let lanes = y[base..].iter_mut().step_by(c.out.cstride);
                for (o, v) in lanes.zip(&tmp[..ep.valid]) {
                    *o = *v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
