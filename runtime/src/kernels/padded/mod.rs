//! Convolutions over a zero-padded copy of the input: no edge cases left in the inner loop.
//! Every 2-D conv of the ResNet18 trunk (7×7/2 stem, 3×3/1, 3×3/2, 1×1/2 downsample) and every
//! 1-D conv of the UNet (k 5 "same", k 3 stride 2, k 1, both phases of the k 4 transposed conv)
//! runs here; only linear layers and the keypoint 1×1 conv stay on [`super::gemm`]'s kernel.
//!
//! The input is written, with a border of zeros (`pad` rows/columns on each side) and a zero
//! tail, into a scratch buffer the memory plan provides (an op-local tensor of
//! [`padded_len`](crate::layout::padded_len) elements; see [`crate::arena`]). The stem's input is written padded by the
//! encoder's normalise-crop step, so it has no copy. Every tap of every output position then
//! reads inside that buffer, so a tile is `P` output positions whose inputs are `P` equally
//! spaced scalars: position `j`, tap `(ky, kx)` of channel `ci` reads
//! `xp[base + j·stride + ci·plane + ky·pitch + kx]`, and the weights of a panel are read in
//! order (`[ci][ky][kx][16]`, one vector per tap, from a small table of tap offsets).
//!
//! * Stride 1 runs are *flat*: output (oy, ox) reads its window at offset `oy·pitch + ox` of the
//!   padded plane, so consecutive offsets are consecutive outputs across row ends. A run of P
//!   offsets therefore covers several short rows; the 2·pad offsets per row that fall on the
//!   padding columns are computed and dropped (10 of 46 on a 6×6 map with pad 1). Where cutting
//!   each row into runs computes at least 10 % fewer positions, the map runs per row instead
//!   (layer 3's 6×6: 36 positions by rows). A 1-D conv is one row: its flat line is exactly
//!   its outputs.
//! * Stride 2 runs stay within one output row; the last run of a row may compute a few
//!   positions past its end, also dropped.
//! * A 1×1 stride-2 conv (the downsample projection) reads only every other row and column: its
//!   input is gathered into the scratch as a dense (cin, ho, wo) map and run as a 1×1 stride-1
//!   conv.
//!
//! `P` is picked per call from a short menu (the fewest computed positions), each tile keeps
//! `NP`·`P` ≤ 24 accumulators of 16 lanes. The AVX-512 (`x86_avx512.rs`), AVX2 (`x86_avx2.rs`)
//! and NEON (`aarch64_neon.rs`) paths instantiate the tiles that fit their registers (raw-pointer
//! loads after one bounds check per tile); the portable path runs [`super::gemm`]'s kernel on the
//! same padded buffer (a valid convolution, so it never takes its edge path). Like every kernel
//! here, the work is a function of the shapes only.
//!
//! **Integer i8 tiles.** With i8 weights, on AVX2 and on AVX-512 with VNNI, the padded copy is
//! quantised in place ([`quantise_pairs`]) into 16-bit integers, one scale for the whole input
//! (its largest |x| ↦ 32767), two input channels per 32-bit word, and the tiles multiply them by
//! the i8 weights in integers: `vpmaddwd` (AVX2: 16 multiply-adds per instruction where an f32
//! FMA does 8) or `vpdpwssd` (VNNI: 32 per instruction where an FMA does 16), the sums in i32
//! lanes, moved into f32 every [`flush_pairs`] channel pairs before they could overflow. The
//! weights stay in the blob's layout and are interleaved into channel pairs in registers, once
//! per tap and pair per tile, so the tiles take one panel each ([`Tiles::INT_MAX_NP`]): each
//! interleave then serves every position of the tile, where three panels of 6 positions spent
//! as many instructions on interleaves as on multiply-adds. The epilogue is the f32 tiles';
//! the result is `sum · activation scale · weight scale + bias`. Rounding the activations adds
//! at most `Σ|w| · scale / 2` to an output (about 1/258 of what rounding the weights to i8
//! adds). The calibration probe sees the f32 input (it reports before the copy is quantised).
//! The stem (its input padded by the encoder's crop step, which the caller keeps) and the
//! Winograd products keep f32 activations. [`super::dispatch::set_i8_integer`] turns the
//! integer tiles off (std).
#![forbid(unsafe_code)]

mod act_quant;

use super::gemm::Out;
use super::simd::{stage, Elem, Simd, LANES};
use crate::layout::MAX_TAPS;
use crate::weights::Weights;
pub use act_quant::{
    act_scale, flush_pairs, pair_rows, quantise_one, quantise_pairs, MAX_PAIR_PRODUCTS,
};

/// Writes (cin, h, w) `x` into `xp` as (cin, h + 2·ph, w + 2·pw) with a zero border, then
/// zeros to the end of `xp` (the tail).
pub(crate) fn pad_into(
    x: &[f32],
    cin: usize,
    h: usize,
    w: usize,
    ph: usize,
    pw: usize,
    xp: &mut [f32],
) {
    let wp = w + 2 * pw;
    let plane = (h + 2 * ph) * wp;
    if ph > 0 || pw > 0 {
        xp[..cin * plane].fill(0.0);
    }
    xp[cin * plane..].fill(0.0);
    for c in 0..cin {
        for r in 0..h {
            let d = c * plane + (r + ph) * wp + pw;
            stage(&mut xp[d..d + w], &x[(c * h + r) * w..(c * h + r + 1) * w]);
        }
    }
}

/// Geometry of a padded convolution.
#[derive(Clone, Copy, Debug)]
pub struct PGeom {
    /// Input channels.
    pub cin: usize,
    /// Elements of one padded input plane.
    pub plane: usize,
    /// Padded row length.
    pub pitch: usize,
    /// Kernel rows.
    pub kh: usize,
    /// Kernel columns.
    pub kw: usize,
    /// 1 or 2.
    pub stride: usize,
    /// Output height.
    pub ho: usize,
    /// Output width.
    pub wo: usize,
    /// Output channels.
    pub cout: usize,
    /// Input offset of output (0, 0)'s first tap.
    pub x0: usize,
    /// Element offset of panel 0 in the weights.
    pub wbase: usize,
    /// Elements between panels.
    pub panel_stride: usize,
    /// Output addressing.
    pub out: Out,
}

impl PGeom {
    /// A (cin, h, w) image padded by `pad`, a k×k kernel, written as (cout, ho, wo).
    #[allow(clippy::too_many_arguments)]
    pub(crate) const fn image(
        cin: usize,
        h: usize,
        w: usize,
        pad: usize,
        k: usize,
        stride: usize,
        ho: usize,
        wo: usize,
        cout: usize,
    ) -> PGeom {
        let pitch = w + 2 * pad;
        PGeom {
            cin,
            plane: (h + 2 * pad) * pitch,
            pitch,
            kh: k,
            kw: k,
            stride,
            ho,
            wo,
            cout,
            x0: 0,
            wbase: 0,
            panel_stride: cin * k * k * LANES,
            out: Out {
                off: 0,
                cstride: ho * wo,
                step: 1,
            },
        }
    }
    /// Taps per input channel.
    pub const fn taps(&self) -> usize {
        self.kh * self.kw
    }
}

/// The run length from `menu` that computes the fewest positions for lines of `len` outputs
/// (each line is cut into runs of `p`, the last one as short as the menu allows); ties go to the
/// longer run.
fn pick(menu: &[usize], len: usize) -> usize {
    let mut best = (usize::MAX, 0);
    for &p in menu {
        // a run longer than the line is the shortest one that covers it
        if p > len && p != fit(menu, len) {
            continue;
        }
        let full = len / p;
        let rem = len % p;
        let last = menu.iter().copied().find(|&m| m >= rem).unwrap_or(p);
        let cost = full * p + if rem > 0 { last } else { 0 };
        if cost < best.0 || (cost == best.0 && p > best.1) {
            best = (cost, p);
        }
    }
    best.1
}

/// (positions computed, tiles) for one line of `len` outputs cut as [`conv_padded`] cuts it.
fn line_cost(menu: &[usize], len: usize) -> (usize, usize) {
    let run = pick(menu, len);
    let (mut j, mut pos, mut tiles) = (0, 0, 0);
    while j < len {
        let n = if len - j >= run {
            run
        } else {
            fit(menu, len - j)
        };
        pos += n;
        tiles += 1;
        j += n;
    }
    (pos, tiles)
}

/// The shortest run in `menu` of at least `n` positions.
fn fit(menu: &[usize], n: usize) -> usize {
    menu.iter()
        .copied()
        .find(|&m| m >= n)
        .unwrap_or(menu[menu.len() - 1])
}

/// The tiles of an instruction set that has them (AVX-512, AVX2, NEON): one tile computes positions
/// j0..j0+P of `line` (and of the R − 1 output rows below it: R > 1 only for a row line) for
/// panels p..p+NP, accumulating over (ci, tap), then calls [`Ctx::finish`]. Each instruction
/// set names the tiles that fit its registers: the run lengths per panel count, the most
/// panels a tile takes, and how many panels a 3×3 output map's one tile takes.
pub trait Tiles: Simd {
    /// Run lengths of tiles with 1, 2 and 3 panels (`MENUS[np - 1]`, ascending; entries for
    /// panel counts above [`Tiles::MAX_NP`] are unused).
    const MENUS: [&'static [usize]; 3];
    /// The most panels one tile takes (1..=3).
    const MAX_NP: usize;
    /// Panels of the one tile (R = 3, P = 3) that computes a whole 3×3 output map, or 0 where a
    /// 3×3 map runs by rows like any other.
    const MAP3_NP: usize;
    /// [`Tiles::MAX_NP`] for the integer i8 tiles (where the instruction set has them).
    const INT_MAX_NP: usize = Self::MAX_NP;
    /// [`Tiles::MENUS`] for the integer i8 tiles.
    const INT_MENUS: [&'static [usize]; 3] = Self::MENUS;
    /// [`Tiles::MAP3_NP`] for the integer i8 tiles.
    const INT_MAP3_NP: usize = Self::MAP3_NP;
    /// One tile with `np` panels, `rows` rows and `n` positions, `n` from the menu of `np`
    /// (or `rows` = 3 = `n` for a 3×3 map): the instruction set's `padded_tile` of that shape.
    #[allow(clippy::too_many_arguments)]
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
    );
}

/// Implements [`Tiles`] for an instruction set whose tiles take one panel and 2, 3, 4 or 6
/// positions (AVX2: 12 of 16 ymm registers as accumulators; NEON: 24 of 32 q registers), given
/// its tile function `tile::<E, P, STRIDE>(ctx, w, p, line, j0, y)` and, where it has one, a
/// whole-3×3-map tile `map3::<E, STRIDE>(ctx, w, p, line, y)`. Six positions fill the
/// registers; the shorter runs serve short lines (a 3-wide row, the UNet's T = 4 and T = 2).
#[cfg(any(
    all(target_arch = "x86_64", any(test, wrist_avx2)),
    all(target_arch = "aarch64", target_feature = "neon")
))]
macro_rules! one_panel_tiles {
    (@one $x:ident) => {
        1
    };
    ($isa:ty, $tile:ident $(, $map3:ident)?) => {
        impl $crate::kernels::padded::Tiles for $isa {
            const MENUS: [&'static [usize]; 3] = [&[2, 3, 4, 6], &[2, 3, 4, 6], &[2, 3, 4, 6]];
            const MAX_NP: usize = 1;
            const MAP3_NP: usize = 0 $(+ $crate::kernels::padded::one_panel_tiles!(@one $map3))?;

            #[inline(always)]
            fn tile_n<E: $crate::kernels::simd::Elem>(
                self,
                ctx: &$crate::kernels::padded::Ctx<'_, Self>,
                _np: usize,
                rows: usize,
                n: usize,
                w: [&[E]; 3],
                p: usize,
                line: &$crate::kernels::padded::Line,
                j0: usize,
                y: &mut [f32],
            ) {
                let st = ctx.g.stride;
                let _ = rows;
                $(
                    if rows == 3 {
                        if st == 1 {
                            $map3::<E, 1>(ctx, w, p, line, y)
                        } else {
                            $map3::<E, 2>(ctx, w, p, line, y)
                        }
                        return;
                    }
                )?
                macro_rules! go {
                    ($n:literal) => {
                        if st == 1 {
                            $tile::<E, $n, 1>(ctx, w, p, line, j0, y)
                        } else {
                            $tile::<E, $n, 2>(ctx, w, p, line, j0, y)
                        }
                    };
                }
                match n {
                    2 => go!(2),
                    3 => go!(3),
                    4 => go!(4),
                    _ => go!(6),
                }
            }
        }
    };
}
#[cfg(any(
    all(target_arch = "x86_64", any(test, wrist_avx2)),
    all(target_arch = "aarch64", target_feature = "neon")
))]
pub(crate) use one_panel_tiles;

/// The padded convolution on one instruction set (called from the `#[target_feature]`
/// wrappers). `act`: the activation scale where `xp` was quantised by [`quantise_pairs`] (i8
/// weights only; the instruction set's tiles then take their integer form).
#[inline(always)]
pub fn conv_padded_any<S: Tiles>(
    s: S,
    xp: &[f32],
    g: &PGeom,
    wt: &Weights<'_>,
    bias: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) {
    match *wt {
        Weights::F32(w) => conv_padded::<S, f32>(s, xp, g, w, None, bias, None, y),
        Weights::F16(w) => conv_padded::<S, u16>(s, xp, g, w, None, bias, None, y),
        Weights::I8 { q, scale } => conv_padded::<S, i8>(s, xp, g, q, Some(scale), bias, act, y),
    }
}

/// One line of outputs: `len` positions, the first reading the input at `base`; position `j`
/// is output `(oy, ox)` = `flat ? divmod(j, pitch) : (row, j)`.
#[derive(Clone, Copy)]
pub struct Line {
    /// Input offset of position 0.
    pub base: usize,
    /// Positions.
    pub len: usize,
    /// Flat stride-1 line (positions cross row ends) or one output row.
    pub flat: bool,
    /// The output row (row lines).
    pub row: usize,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn conv_padded<S: Tiles, E: Elem>(
    s: S,
    xp: &[f32],
    g: &PGeom,
    w: &[E],
    scale: Option<&[f32]>,
    bias: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) {
    let taps = g.taps();
    assert!((1..=MAX_TAPS).contains(&taps), "padded conv: kernel size");
    let red = g.cin * taps * LANES;
    let panels = g.cout.div_ceil(LANES);
    let flat = g.stride == 1;
    // stride 1: one flat line over the whole map; stride 2: one line per output row
    let (lines, llen) = if flat {
        (1, (g.ho - 1) * g.pitch + g.wo)
    } else {
        (g.ho, g.wo)
    };
    let mut offs = [0usize; MAX_TAPS];
    for (i, o) in offs[..taps].iter_mut().enumerate() {
        *o = (i / g.kw) * g.pitch + i % g.kw;
    }
    let ctx = Ctx {
        s,
        xp,
        g,
        offs,
        scale,
        bias,
        act,
    };
    let panel = |q: usize| {
        let a = g.wbase + q * g.panel_stride;
        &w[a..a + red]
    };
    // A 3×3 output map is one tile per MAP3_NP panels: each weight is read once, no position
    // is wasted (its flat line would be 13 positions, 9 of them outputs, in 3 runs re-reading
    // the weights; by rows, 3 runs of 3; layer 4's weights are 4.7–9.4 MB and come from beyond
    // the L2).
    let (max_np, map3_np, menus) = if act.is_some() {
        (S::INT_MAX_NP, S::INT_MAP3_NP, S::INT_MENUS)
    } else {
        (S::MAX_NP, S::MAP3_NP, S::MENUS)
    };
    if map3_np > 0 && g.ho == 3 && g.wo == 3 {
        let line = Line {
            base: g.x0,
            len: 3,
            flat: false,
            row: 0,
        };
        let mut p = 0;
        while p < panels {
            let np = (panels - p).min(map3_np);
            let wps: [&[E]; 3] = core::array::from_fn(|k| panel(p + k.min(np - 1)));
            s.tile_n(&ctx, np, 3, 3, wps, p, &line, 0, y);
            p += np;
        }
        return;
    }
    let mut p = 0;
    while p < panels {
        let np = (panels - p).min(max_np);
        let menu: &[usize] = menus[np - 1];
        // A stride-1 map runs per row instead when that computes at least 10 % fewer positions
        // (where the flat line's 2·pad dropped positions per row cost more than the rows'
        // rounding up to a run length). Measured on the trunk (f32, 84×84 crop): 6×6 maps
        // (46 positions flat, 36 by rows) 0.35 → 0.30 ms per conv; 21×21 (484 / 462) and
        // 11×11 (142 / 132) were 10 % slower by rows (more short runs), so they stay flat.
        // The integer tiles pay a weight interleave per tile (about INT_TILE_COST positions'
        // multiply-adds) and have runs that fit the trunk's rows exactly (21 = 11 + 10, 11), so
        // they run per row wherever that costs less, counting both.
        let by_rows = flat && g.ho > 1 && {
            let (fp, ft) = line_cost(menu, llen);
            let (rp, rt) = line_cost(menu, g.wo);
            if act.is_some() {
                g.ho * (rp + INT_TILE_COST * rt) < fp + INT_TILE_COST * ft
            } else {
                10 * g.ho * rp < 9 * fp
            }
        };
        let (flat, lines, llen) = if by_rows {
            (false, g.ho, g.wo)
        } else {
            (flat, lines, llen)
        };
        let run = pick(menu, llen);
        let wps: [&[E]; 3] = core::array::from_fn(|k| panel(p + k.min(np - 1)));
        for l in 0..lines {
            let line = Line {
                base: g.x0 + if flat { 0 } else { l * g.stride * g.pitch },
                len: llen,
                flat,
                row: l,
            };
            let mut j0 = 0;
            while j0 < line.len {
                let left = line.len - j0;
                let n = if left >= run { run } else { fit(menu, left) };
                s.tile_n(&ctx, np, 1, n, wps, p, &line, j0, y);
                j0 += n;
            }
        }
        p += np;
    }
}

/// What one integer tile's weight interleave costs, in positions (one multiply-add per position,
/// tap and pair): about 5 instructions per pair and tap on AVX-512 (two loads, two unpacks, one
/// widening) against one `vpdpwssd` per position. With it, the 21×21 and 11×11 maps run per row
/// (runs 11 + 10 and 11 on AVX-512: 441 and 121 positions instead of 484 and 142): those convs
/// 5–8 % and 14 % faster on AVX-512, 21×21 7 % on AVX2, 6×6 and 3×3 unchanged (AMD EPYC Zen 4,
/// 2026-12-21).
const INT_TILE_COST: usize = 4;

/// What every tile of one call shares.
pub struct Ctx<'c, S> {
    /// The instruction set.
    pub s: S,
    /// The padded input.
    pub xp: &'c [f32],
    /// Geometry.
    pub g: &'c PGeom,
    /// Input offset of each tap (ky·pitch + kx), in weight order; `g.taps()` are used.
    pub offs: [usize; MAX_TAPS],
    /// i8 scales (per output channel, whole panels).
    pub scale: Option<&'c [f32]>,
    /// Bias.
    pub bias: Option<&'c [f32]>,
    /// The activation scale where `xp` holds the input quantised into channel pairs
    /// ([`quantise_pairs`]; i8 weights): the integer tiles run.
    pub act: Option<f32>,
}

impl<S> Ctx<'_, S> {
    /// The one bounds check of a raw-pointer tile (the instruction-set modules' tiles load
    /// through pointers after it): the shape is one the offsets cover; every input the tile
    /// reads lies below `base + (cin − 1)·plane + the last tap's offset + reach` (the tap
    /// offsets grow with the tap index; `reach` is how far past a tap's first input its
    /// positions go: `(R − 1)·ST·pitch + (P − 1)·ST + 1` for R rows of P positions), inside the
    /// padded input; and each panel's weights (`wlen`: the shortest panel slice) hold the whole
    /// reduction, `cin·taps·16`. Returns the `g.taps()` tap offsets the tile walks.
    #[inline(always)]
    pub fn tile_offs(&self, base: usize, reach: usize, wlen: usize) -> &[usize] {
        let g = self.g;
        let taps = g.taps();
        assert!(
            g.cin > 0 && taps >= 1 && taps <= self.offs.len(),
            "padded tile shape"
        );
        let offs = &self.offs[..taps];
        let last = base + (g.cin - 1) * g.plane + offs[taps - 1] + reach;
        assert!(last <= self.xp.len(), "padded tile input bounds");
        assert!(wlen >= g.cin * taps * LANES, "padded tile weight bounds");
        offs
    }
}

impl<S: Simd> Ctx<'_, S> {
    /// A tile's epilogue: sum·scale + bias for panels p..p+NP, stored at the positions that
    /// are real outputs. The sums come through memory: a reference to the accumulators
    /// themselves let them escape, and the compiler then stored every accumulator back to the
    /// stack after each FMA.
    #[inline(always)]
    pub fn finish<const R: usize, const P: usize, const NP: usize>(
        &self,
        acc: &[[[[f32; LANES]; P]; R]; NP],
        p: usize,
        line: &Line,
        j0: usize,
        y: &mut [f32],
    ) {
        let (s, g) = (self.s, self.g);
        let out = g.out;
        let mut tmp = [0.0f32; LANES];
        for (k, acc) in acc.iter().enumerate() {
            let pk = p + k;
            let valid = (g.cout - pk * LANES).min(LANES);
            let mut bv = [0.0f32; LANES];
            if let Some(b) = self.bias {
                bv[..valid].copy_from_slice(&b[pk * LANES..pk * LANES + valid]);
            }
            let bias = s.load(&bv);
            let sc = self.scale.map(|sc| {
                let a: &[f32; LANES] = sc[pk * LANES..pk * LANES + LANES]
                    .try_into()
                    .expect("16 scales");
                s.load(a)
            });
            for (j, a) in acc.iter().flat_map(|r| r.iter()).enumerate() {
                let (rr, jj) = (j / P, j0 + j % P);
                if jj >= line.len {
                    continue;
                }
                let (oy, ox) = if line.flat {
                    (jj / g.pitch, jj % g.pitch)
                } else {
                    (line.row + rr, jj)
                };
                if ox >= g.wo || oy >= g.ho {
                    continue;
                }
                let a = s.load(a);
                let v = match sc {
                    Some(sc) => s.fma(a, sc, bias),
                    None => s.add(a, bias),
                };
                let q = out.off + pk * LANES * out.cstride + (oy * g.wo + ox) * out.step;
                if out.cstride == 1 && valid == LANES {
                    // channels contiguous (the Winograd products): one vector store
                    let dst: &mut [f32; LANES] = (&mut y[q..q + LANES]).try_into().expect("16");
                    s.store(v, dst);
                    continue;
                }
                s.store(v, &mut tmp);
                for (l, v) in tmp[..valid].iter().enumerate() {
                    y[q + l * out.cstride] = *v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
