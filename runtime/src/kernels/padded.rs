//! The trunk's 3×3 convolutions (stride 1 and 2, zero padding 1) over a zero-padded copy of
//! the input: no edge cases left in the inner loop.
//!
//! [`conv3x3_padded`] first writes the input, with a border of one zero row/column on each side
//! and a zero tail, into a scratch buffer the memory plan provides (an op-local tensor of
//! [`padded_len`] elements; see [`crate::arena`]). Every tap of every output position then
//! reads inside that buffer, so a tile is `P` output positions whose inputs are `P` equally
//! spaced scalars: position `j` reads `xp[base + j·stride + ci·plane + ky·pitch + kx]`.
//!
//! * Stride 1 runs are *flat*: output (oy, ox) reads its window at offset `oy·pitch + ox` of the
//!   padded plane, so consecutive offsets are consecutive outputs across row ends. A run of P
//!   offsets therefore covers several short rows; the two offsets per row that fall on the
//!   padding columns are computed and dropped (9 % extra work on a 21-wide map, 40 % on 3×3).
//! * Stride 2 runs stay within one output row; the last run of a row may compute a few
//!   positions past its end, also dropped.
//!
//! `P` is picked per call from a short menu (the fewest computed positions), each tile keeps
//! `NP`·`P` ≤ 24 accumulators of 16 lanes. Reading the input scalars from fixed-length row
//! slices lets the compiler prove every index in bounds. Only the AVX-512 path instantiates the
//! tiles (32 vector registers); AVX2 and the portable path run [`super::gemm`]'s kernel on the
//! same padded buffer (a valid convolution, so it never takes its edge path). Like every
//! kernel here, the work is a function of the shapes only.
#![forbid(unsafe_code)]

use super::conv2d::Conv2dShape;
use super::gemm::{self, Call, Elem, Geom, Out, Path, Simd, LANES};
use crate::weights::Weights;

/// Zero elements after the padded planes (the longest run's overshoot: ≤ 15·2 + 3).
pub const TAIL: usize = 40;

/// Elements of the padded scratch for an input of (cin, h, w) and padding `pad`.
pub const fn padded_len(cin: usize, h: usize, w: usize, pad: usize) -> usize {
    cin * (h + 2 * pad) * (w + 2 * pad) + TAIL
}

/// Whether [`conv3x3_padded`] handles `s` (3×3, padding 1, stride 1 or 2).
pub const fn handles(s: &Conv2dShape) -> bool {
    s.k == 3 && s.pad == 1 && (s.stride == 1 || s.stride == 2)
}

/// y = conv2d(x, w) + b for a shape [`handles`] accepts, through `scratch` (at least
/// [`padded_len`]`(cin, h, w, 1)` elements; its contents on entry do not matter). Same result
/// as [`super::conv2d::conv2d`] up to f32 summation order (the same order, in fact: ci, ky, kx).
pub fn conv3x3_padded(
    x: &[f32],
    s: Conv2dShape,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    scratch: &mut [f32],
    y: &mut [f32],
) {
    assert!(handles(&s), "conv3x3_padded: unsupported shape");
    let (hp, wp) = (s.h + 2, s.w + 2);
    let need = padded_len(s.cin, s.h, s.w, 1);
    let xp = &mut scratch[..need];
    pad_into(&x[..s.cin * s.h * s.w], s.cin, s.h, s.w, xp);
    let (ho, wo) = s.out_hw();
    let y = &mut y[..s.cout * ho * wo];
    let g = PGeom {
        cin: s.cin,
        plane: hp * wp,
        pitch: wp,
        stride: s.stride,
        ho,
        wo,
        cout: s.cout,
    };
    #[cfg(target_arch = "x86_64")]
    if gemm::path() == Path::Avx512 {
        if let Some(t) = super::x86_avx512::Avx512::new() {
            return t.conv3x3_padded(xp, &g, wt, b, y);
        }
    }
    // Other paths: the general kernel, as a valid (unpadded) convolution of the padded input.
    let geom = Geom {
        cin: s.cin,
        h: hp,
        w: wp,
        kh: 3,
        kw: 3,
        stride: s.stride,
        pad_h: 0,
        pad_w: 0,
        ho,
        wo,
    };
    gemm::run(
        &Call {
            x: &xp[..s.cin * hp * wp],
            g: geom,
            w: *wt,
            wbase: 0,
            panel_stride: geom.reduce() * LANES,
            cout: s.cout,
            bias: b,
            out: Out {
                off: 0,
                cstride: ho * wo,
                step: 1,
            },
        },
        y,
    );
}

/// Writes (cin, h, w) `x` into `xp` as (cin, h + 2, w + 2) with a zero border, then zeros.
fn pad_into(x: &[f32], cin: usize, h: usize, w: usize, xp: &mut [f32]) {
    let (hp, wp) = (h + 2, w + 2);
    xp.fill(0.0);
    for c in 0..cin {
        for r in 0..h {
            let d = (c * hp + r + 1) * wp + 1;
            xp[d..d + w].copy_from_slice(&x[(c * h + r) * w..(c * h + r + 1) * w]);
        }
    }
}

/// Geometry of a padded 3×3 convolution.
#[derive(Clone, Copy, Debug)]
pub struct PGeom {
    /// Input channels.
    pub cin: usize,
    /// Elements of one padded input plane.
    pub plane: usize,
    /// Padded row length.
    pub pitch: usize,
    /// 1 or 2.
    pub stride: usize,
    /// Output height.
    pub ho: usize,
    /// Output width.
    pub wo: usize,
    /// Output channels.
    pub cout: usize,
}

/// Run lengths the tiles are instantiated for: with three panels per tile (18 accumulators
/// at most: with the 3 weight vectors and the broadcasts in flight they stay in the 32
/// registers — 3 × 8 spilled and ran no faster than 2 × 6), two, and one (a panel count's
/// last panels). Measured on 21×21 … 3×3 maps on the AVX-512 Xeon this was tuned on: 3 panels ×
/// 6 positions 72–93 GMAC/s, 2 × 12 53.
const MENU3: [usize; 2] = [4, 6];
/// See [`MENU3`].
const MENU2: [usize; 3] = [4, 6, 8];
/// See [`MENU3`].
const MENU1: [usize; 3] = [4, 8, 12];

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

/// The shortest run in `menu` of at least `n` positions.
fn fit(menu: &[usize], n: usize) -> usize {
    menu.iter()
        .copied()
        .find(|&m| m >= n)
        .unwrap_or(menu[menu.len() - 1])
}

/// The padded convolution on one instruction set (called from the `#[target_feature]`
/// wrappers).
#[inline(always)]
pub fn conv_padded_any<S: Simd>(
    s: S,
    xp: &[f32],
    g: &PGeom,
    wt: &Weights<'_>,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    match *wt {
        Weights::F32(w) => conv_padded::<S, f32>(s, xp, g, w, None, bias, y),
        Weights::F16(w) => conv_padded::<S, u16>(s, xp, g, w, None, bias, y),
        Weights::I8 { q, scale } => conv_padded::<S, i8>(s, xp, g, q, Some(scale), bias, y),
    }
}

/// One line of outputs: `len` positions, the first reading the input at `base`; position `j`
/// is output `(oy, ox)` = `flat ? divmod(q0 + j, pitch) : (row, j)`.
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
fn conv_padded<S: Simd, E: Elem>(
    s: S,
    xp: &[f32],
    g: &PGeom,
    w: &[E],
    scale: Option<&[f32]>,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    let red = g.cin * 9 * LANES;
    let panels = g.cout.div_ceil(LANES);
    let flat = g.stride == 1;
    // stride 1: one flat line over the whole map; stride 2: one line per output row
    let (lines, llen) = if flat {
        (1, (g.ho - 1) * g.pitch + g.wo)
    } else {
        (g.ho, g.wo)
    };
    let ctx = Ctx {
        s,
        xp,
        g,
        scale,
        bias,
    };
    // A 3×3 output map is one tile per panel pair: each weight is read once, no position is
    // wasted (its flat line would be 13 positions, 9 of them outputs, in 3 runs re-reading the
    // weights; layer 4's are 4.7–9.4 MB and come from beyond the L2).
    if g.ho == 3 && g.wo == 3 {
        let line = Line {
            base: 0,
            len: 3,
            flat: false,
            row: 0,
        };
        let mut p = 0;
        while p < panels {
            let np = (panels - p).min(2);
            let wps: [&[E]; 3] = core::array::from_fn(|k| {
                let q = p + k.min(np - 1);
                &w[q * red..(q + 1) * red]
            });
            ctx.tile_n(np, 3, 3, wps, p, &line, 0, y);
            p += np;
        }
        return;
    }
    let mut p = 0;
    while p < panels {
        let np = (panels - p).min(3);
        let menu: &[usize] = match np {
            3 => &MENU3,
            2 => &MENU2,
            _ => &MENU1,
        };
        let run = pick(menu, llen);
        let wps: [&[E]; 3] = core::array::from_fn(|k| {
            let q = p + k.min(np - 1);
            &w[q * red..(q + 1) * red]
        });
        for l in 0..lines {
            let line = Line {
                base: if flat { 0 } else { l * 2 * g.pitch },
                len: llen,
                flat,
                row: l,
            };
            let mut j0 = 0;
            while j0 < line.len {
                let left = line.len - j0;
                let n = if left >= run { run } else { fit(menu, left) };
                ctx.tile_n(np, 1, n, wps, p, &line, j0, y);
                j0 += n;
            }
        }
        p += np;
    }
}

/// What every tile of one call shares.
pub struct Ctx<'c, S> {
    /// The instruction set.
    pub s: S,
    /// The padded input.
    pub xp: &'c [f32],
    /// Geometry.
    pub g: &'c PGeom,
    /// i8 scales (per output channel, whole panels).
    pub scale: Option<&'c [f32]>,
    /// Bias.
    pub bias: Option<&'c [f32]>,
}

impl<S: Simd> Ctx<'_, S> {
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn tile_n<E: Elem>(
        &self,
        np: usize,
        rows: usize,
        n: usize,
        w: [&[E]; 3],
        p: usize,
        line: &Line,
        j0: usize,
        y: &mut [f32],
    ) {
        let (s, st) = (self.s, self.g.stride);
        macro_rules! go {
            ($np:literal, $r:literal, $p:literal) => {
                if st == 1 {
                    s.padded_tile::<E, $r, $p, $np, 1>(self, w, p, line, j0, y)
                } else {
                    s.padded_tile::<E, $r, $p, $np, 2>(self, w, p, line, j0, y)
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
            _ => go!(1, 1, 12),
        }
    }

    /// Positions j0..j0+P of `line` (and of the R − 1 output rows below it: R > 1 only for a
    /// row line) for panels p..p+NP: accumulate over (ci, ky, kx), then scale/bias and store
    /// the positions that are real outputs.
    #[inline(always)]
    pub fn tile<E: Elem, const R: usize, const P: usize, const NP: usize, const ST: usize>(
        &self,
        w: [&[E]; 3],
        p: usize,
        line: &Line,
        j0: usize,
        y: &mut [f32],
    ) {
        let (s, g) = (self.s, self.g);
        let span = (P - 1) * ST + 3;
        let base = line.base + j0 * ST;
        let mut acc = [[[s.zero(); P]; R]; NP];
        const KK: usize = 3 * LANES;
        for ci in 0..g.cin {
            for ky in 0..3 {
                let o = base + ci * g.plane + ky * g.pitch;
                let rows: [&[f32]; R] = core::array::from_fn(|r| {
                    let o = o + r * ST * g.pitch;
                    &self.xp[o..o + span]
                });
                let r = (ci * 3 + ky) * KK;
                let wr: [&[E]; NP] = core::array::from_fn(|k| &w[k][r..r + KK]);
                for kx in 0..3 {
                    let wv: [S::V; NP] = core::array::from_fn(|k| {
                        E::load(
                            s,
                            wr[k][kx * LANES..(kx + 1) * LANES]
                                .try_into()
                                .expect("16 lanes"),
                        )
                    });
                    for (rr, row) in rows.iter().enumerate() {
                        for j in 0..P {
                            let xb = s.splat(row[kx + j * ST]);
                            for k in 0..NP {
                                acc[k][rr][j] = s.fma(wv[k], xb, acc[k][rr][j]);
                            }
                        }
                    }
                }
            }
        }
        let mut sums = [[[[0.0f32; LANES]; P]; R]; NP];
        for k in 0..NP {
            for r in 0..R {
                for j in 0..P {
                    s.store(acc[k][r][j], &mut sums[k][r][j]);
                }
            }
        }
        self.finish::<R, P, NP>(&sums, p, line, j0, y);
    }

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
        let hw = g.ho * g.wo;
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
                s.store(v, &mut tmp);
                let q = pk * LANES * hw + oy * g.wo + ox;
                for (l, v) in tmp[..valid].iter().enumerate() {
                    y[q + l * hw] = *v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::{each_variant, naive_conv2d};

    #[test]
    fn menu_choice_minimises_computed_positions() {
        assert_eq!(pick(&MENU2, 8), 8);
        assert_eq!(pick(&MENU3, 12), 6);
        // flat line of a 6×6 map: 5·8 + 6 = 46 positions: 7 runs of 6 + one of 4
        assert_eq!(pick(&MENU3, 46), 6);
        // 3×3 map: 13 positions, 8 + 6 computed with two panels
        assert_eq!(pick(&MENU2, 13), 8);
        assert_eq!(fit(&MENU3, 5), 6);
        assert_eq!(fit(&MENU1, 9), 12);
    }

    #[test]
    fn every_path_and_type_matches_naive() {
        // odd sizes, cout not a multiple of 16 (odd and even panel counts), both strides
        for (cin, h, w, cout) in [
            (3, 9, 11, 3),
            (5, 13, 7, 21),
            (2, 20, 23, 48),
            (4, 3, 3, 33),
            (6, 1, 1, 32),
            (3, 2, 5, 16),
            (7, 21, 21, 64),
            (3, 6, 6, 48),
            (2, 5, 6, 17),
        ] {
            for stride in [1, 2] {
                let s = Conv2dShape {
                    cin,
                    h,
                    w,
                    cout,
                    k: 3,
                    stride,
                    pad: 1,
                };
                let x: std::vec::Vec<f32> = (0..cin * h * w)
                    .map(|i| ((i * 37 % 17) as f32 - 8.0) * 0.1)
                    .collect();
                let wt: std::vec::Vec<f32> = (0..cout * cin * 9)
                    .map(|i| ((i * 13 % 11) as f32 - 5.0) * 0.05)
                    .collect();
                let b: std::vec::Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
                let what = std::format!("conv3x3_padded {s:?}");
                each_variant(&what, &wt, &[cout, cin, 3, 3], 0, |wv, wl| {
                    // NaN-filled scratch and output: every element must be written
                    let mut scratch = std::vec![f32::NAN; padded_len(cin, h, w, 1)];
                    let mut y = std::vec![f32::NAN; s.out_len()];
                    conv3x3_padded(&x, s, wv, Some(&b), &mut scratch, &mut y);
                    (y, naive_conv2d(&x, s, wl, Some(&b)))
                });
            }
        }
    }
}
