//! Winograd F(4×4, 3×3) for the trunk's 3×3 stride-1 convolutions (pad 1): 4× fewer
//! multiplies than the direct convolution on full tiles (36 products per 4×4 output tile and
//! channel pair instead of 144; 3.1× on a 21×21 map, 3.4× on 11×11, 2.25× on 6×6 and 3×3, where
//! partial tiles compute outputs that are dropped), at the cost of two cheap transforms.
//!
//! Lavin & Gray's construction on the points 0, ±1, ±2, ∞: for a 6×6 input tile d and a 3×3
//! kernel g, the 4×4 output tile is Aᵀ[(G g Gᵀ) ⊙ (Bᵀ d B)]A. Summed over input channels the
//! element-wise product becomes 36 independent matrix products
//! `M_ξ[co][t] = Σ_ci U_ξ[co][ci] · V_ξ[ci][t]`, one per point ξ = 6i + j of the 6×6 transform
//! domain, t a tile. The kernel transforms U = G g Gᵀ once, at conversion (`wrist convert`,
//! f64 arithmetic, stored as the tensor `<conv>.winograd` of logical shape (36·cout, cin),
//! packed in panels like every layer weight); here the runtime
//!
//! 1. transforms the input of a block of tile rows (16 channels per vector) into V, laid out
//!    `[ξ][ci][t]`,
//! 2. runs the 36 products as 1×1 convolutions on the padded kernel of the current path
//!    ([`super::padded`]), writing M as `[ξ][t][co]` (output channels contiguous, one vector
//!    store per tile and panel), and
//! 3. transforms M back (16 channels per vector), adds the bias and writes the (cout, h, w)
//!    output.
//!
//! A block is as many rows of tiles as the scratch holds ([`crate::layout::winograd_rows_in`]),
//! at least one; the memory plan gives a Winograd conv the room the arena has beside the
//! tensors alive at that op ([`crate::arena::model_graph_for`]), so the arena never grows for
//! it, and on the trunk's maps that is the whole map (every weight read once per conv). The
//! result does not depend on the block (each output is the same sums in the same order). Like
//! every kernel here, the work is a function of the shapes only. The transforms use only
//! additions and multiplications by small integers (exact in f32 up to rounding of the sums);
//! the rounding of U and of the sums is the only difference from the direct convolution,
//! within the golden bounds (tested against an f64 reference below and on every golden case).
#![forbid(unsafe_code)]

use super::gemm::Out;
use super::padded::PGeom;
use super::simd::{Simd, LANES};
use crate::layout::{winograd_tiles, TAIL, WINOGRAD_POINTS};
use crate::weights::Weights;

/// G of F(4×4, 3×3) (6×3): U = G g Gᵀ.
pub const G: [[f64; 3]; 6] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// The transformed kernel U = G g Gᵀ of one 3×3 kernel `g` (row-major), in f64; element
/// ξ = 6i + j.
pub fn transform_kernel(g: &[f64; 9]) -> [f64; WINOGRAD_POINTS] {
    // Gg (6×3), then (Gg)Gᵀ (6×6)
    let mut gg = [[0.0f64; 3]; 6];
    for (i, row) in gg.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| G[i][k] * g[k * 3 + c]).sum();
        }
    }
    let mut u = [0.0f64; WINOGRAD_POINTS];
    for i in 0..6 {
        for j in 0..6 {
            u[6 * i + j] = (0..3).map(|k| gg[i][k] * G[j][k]).sum();
        }
    }
    u
}

/// The logical `(36·cout, cin)` Winograd weight of a `(cout, cin, 3, 3)` row-major conv
/// weight: row ξ·cout + co, column ci holds U_ξ of kernel (co, ci). `dst` has
/// 36·cout·cin elements; returns `false` on wrong lengths.
pub fn transform_weights(w: &[f32], cout: usize, cin: usize, dst: &mut [f32]) -> bool {
    if w.len() != cout * cin * 9 || dst.len() != WINOGRAD_POINTS * cout * cin {
        return false;
    }
    for co in 0..cout {
        for ci in 0..cin {
            let k = &w[(co * cin + ci) * 9..(co * cin + ci + 1) * 9];
            let g: [f64; 9] = core::array::from_fn(|i| k[i] as f64);
            let u = transform_kernel(&g);
            for (xi, v) in u.iter().enumerate() {
                dst[(xi * cout + co) * cin + ci] = *v as f32;
            }
        }
    }
    true
}

/// Whether a conv of this geometry can run here: 3×3, stride 1, pad 1, output channels in
/// whole panels (the 36 products' weights then start on panel boundaries).
pub const fn eligible(k: usize, stride: usize, pad: usize, cout: usize) -> bool {
    k == 3 && stride == 1 && pad == 1 && cout > 0 && cout.is_multiple_of(LANES)
}

/// Bᵀ applied to six vectors (one column or row of a 6×6 input tile).
#[inline(always)]
fn bt<S: Simd>(s: S, d: [S::V; 6]) -> [S::V; 6] {
    let (m1, two, four, five) = (s.splat(-1.0), s.splat(2.0), s.splat(4.0), s.splat(-5.0));
    let sub = |a: S::V, b: S::V| s.fma(b, m1, a);
    let [d0, d1, d2, d3, d4, d5] = d;
    let d4m2 = sub(d4, d2);
    [
        // 4 d0 − 5 d2 + d4
        s.fma(d0, four, s.fma(d2, five, d4)),
        // −4 (d1 + d2) + (d3 + d4)
        s.fma(s.add(d1, d2), s.splat(-4.0), s.add(d3, d4)),
        // 4 (d1 − d2) + (d4 − d3)
        s.fma(sub(d1, d2), four, sub(d4, d3)),
        // 2 (d3 − d1) + (d4 − d2)
        s.fma(sub(d3, d1), two, d4m2),
        // 2 (d1 − d3) + (d4 − d2)
        s.fma(sub(d1, d3), two, d4m2),
        // 4 d1 − 5 d3 + d5
        s.fma(d1, four, s.fma(d3, five, d5)),
    ]
}

/// Aᵀ applied to six vectors (one column or row of a 6×6 product tile).
#[inline(always)]
fn at<S: Simd>(s: S, m: [S::V; 6]) -> [S::V; 4] {
    let m1 = s.splat(-1.0);
    let sub = |a: S::V, b: S::V| s.fma(b, m1, a);
    let [m0, m1_, m2, m3, m4, m5] = m;
    let (p12, d12) = (s.add(m1_, m2), sub(m1_, m2));
    let (p34, d34) = (s.add(m3, m4), sub(m3, m4));
    [
        s.add(s.add(m0, p12), p34),
        s.fma(d34, s.splat(2.0), d12),
        s.fma(p34, s.splat(4.0), p12),
        s.fma(d34, s.splat(8.0), s.add(d12, m5)),
    ]
}

/// A block of tile rows `first .. first + n`, transformed and multiplied together (their
/// tiles numbered row by row from 0).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rows {
    /// The first tile row.
    pub first: usize,
    /// Tile rows in the block.
    pub n: usize,
}

impl Rows {
    /// (tile row, tile column) of every tile of the block, in order.
    fn tiles(self, tw: usize) -> impl Iterator<Item = (usize, usize)> {
        (self.first..self.first + self.n).flat_map(move |ty| (0..tw).map(move |tx| (ty, tx)))
    }
}

/// The geometry of one conv.
#[derive(Clone, Copy, Debug)]
struct Shape {
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    /// Tiles per row.
    tw: usize,
}

/// Step 1 for tile row `ty`: V[(ξ·cin + ci)·tw + tx] = (Bᵀ d B)_ξ of channel ci's 6×6 input
/// tile at rows 4ty − 1 .., columns 4tx − 1 .. (zero outside the map).
#[inline(always)]
fn input_transform<S: Simd>(s: S, x: &[f32], sh: Shape, rows: Rows, v: &mut [f32]) {
    let (h, w, cin, tw) = (sh.h, sh.w, sh.cin, sh.tw);
    let hw = h * w;
    let nt = rows.n * tw;
    let mut d = [[0.0f32; LANES]; WINOGRAD_POINTS];
    let mut c0 = 0;
    while c0 < cin {
        let nc = (cin - c0).min(LANES);
        for (ty, tx) in rows.tiles(tw) {
            let tile = (ty - rows.first) * tw + tx;
            let (r0, q0) = ((4 * ty) as isize - 1, (4 * tx) as isize - 1);
            let interior = r0 >= 0 && q0 >= 0 && r0 as usize + 6 <= h && q0 as usize + 6 <= w;
            if interior && nc == LANES {
                let base = r0 as usize * w + q0 as usize;
                for r in 0..6 {
                    for c in 0..6 {
                        let o = base + r * w + c;
                        let dv = &mut d[6 * r + c];
                        for (l, e) in dv.iter_mut().enumerate() {
                            *e = x[(c0 + l) * hw + o];
                        }
                    }
                }
            } else {
                for r in 0..6 {
                    for c in 0..6 {
                        let (yy, xx) = (r0 + r as isize, q0 + c as isize);
                        let inside = yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w;
                        let dv = &mut d[6 * r + c];
                        for (l, e) in dv.iter_mut().enumerate() {
                            *e = if inside && l < nc {
                                x[(c0 + l) * hw + yy as usize * w + xx as usize]
                            } else {
                                0.0
                            };
                        }
                    }
                }
            }
            // columns: t[i][c] = Σ_r Bᵀ[i][r] d[r][c]; then rows: v[i][j] = Σ_c t[i][c] B[c][j]
            let mut t = [[s.zero(); 6]; 6];
            for c in 0..6 {
                let col = bt(s, core::array::from_fn(|r| s.load(&d[6 * r + c])));
                for (ti, v) in t.iter_mut().zip(col) {
                    ti[c] = v;
                }
            }
            let mut tmp = [0.0f32; LANES];
            for (i, ti) in t.iter().enumerate() {
                let row = bt(s, *ti);
                for (j, vv) in row.iter().enumerate() {
                    s.store(*vv, &mut tmp);
                    let xi = 6 * i + j;
                    // lane l to V row xi·cin + c0 + l (stride nt); `step_by` keeps the bounds
                    // checks out of the loop
                    let at = (xi * cin + c0) * nt + tile;
                    for (o, e) in v[at..].iter_mut().step_by(nt).zip(&tmp[..nc]) {
                        *o = *e;
                    }
                }
            }
        }
        c0 += LANES;
    }
}

/// Step 3 for tile row `ty`: y = Aᵀ M A + bias for every tile of the row, 16 output channels
/// at a time, written where the 4×4 tile lies inside the map.
#[inline(always)]
fn output_transform<S: Simd>(
    s: S,
    m: &[f32],
    sh: Shape,
    rows: Rows,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    let (h, w, cout, tw) = (sh.h, sh.w, sh.cout, sh.tw);
    let hw = h * w;
    let nt = rows.n * tw;
    let mut tmp = [0.0f32; LANES];
    for (ty, tx) in rows.tiles(tw) {
        let t = (ty - rows.first) * tw + tx;
        for p in 0..cout / LANES {
            let c0 = p * LANES;
            let ld = |xi: usize| {
                let a = (xi * nt + t) * cout + c0;
                let r: &[f32; LANES] = m[a..a + LANES].try_into().expect("16 lanes");
                s.load(r)
            };
            let b = match bias {
                Some(b) => {
                    let r: &[f32; LANES] = b[c0..c0 + LANES].try_into().expect("16 lanes");
                    s.load(r)
                }
                None => s.zero(),
            };
            // columns: q[k][j] = Σ_i Aᵀ[k][i] m[i][j]; then rows: o[k][l] = Σ_j q[k][j] A[j][l]
            let mut q = [[s.zero(); 6]; 4];
            for j in 0..6 {
                let col = at(s, core::array::from_fn(|i| ld(6 * i + j)));
                for (qk, c) in q.iter_mut().zip(col) {
                    qk[j] = c;
                }
            }
            for (k, qk) in q.iter().enumerate() {
                let oy = 4 * ty + k;
                if oy >= h {
                    break;
                }
                let row = at(s, *qk);
                for (l, o) in row.iter().enumerate() {
                    let ox = 4 * tx + l;
                    if ox >= w {
                        break;
                    }
                    s.store(s.add(*o, b), &mut tmp);
                    let at = c0 * hw + oy * w + ox;
                    for (o, e) in y[at..].iter_mut().step_by(hw).zip(&tmp) {
                        *o = *e;
                    }
                }
            }
        }
    }
}

/// The transforms of one tile row on one instruction set (called through
/// [`super::dispatch`]'s per-path entry).
#[derive(Clone, Copy)]
pub(crate) enum Transform<'a> {
    /// Step 1 into V.
    Input { x: &'a [f32], rows: Rows },
    /// Step 3 from M.
    Output {
        m: &'a [f32],
        rows: Rows,
        bias: Option<&'a [f32]>,
    },
}

/// Runs `t` with the vectors of `s`.
#[inline(always)]
pub(crate) fn transform_on<S: Simd>(
    s: S,
    t: Transform<'_>,
    (cin, cout, h, w): (usize, usize, usize, usize),
    out: &mut [f32],
) {
    let sh = Shape {
        cin,
        cout,
        h,
        w,
        tw: winograd_tiles(w),
    };
    match t {
        Transform::Input { x, rows } => input_transform(s, x, sh, rows, out),
        Transform::Output { m, rows, bias } => output_transform(s, m, sh, rows, bias, out),
    }
}

/// The products' geometry for point `xi` of a block of `nt` tiles: a 1×1 conv over the tiles
/// of V's point `xi` (channel stride `nt`), written to M's `[xi][t][co]` block.
pub(crate) fn product_geom(cin: usize, cout: usize, nt: usize, xi: usize) -> PGeom {
    PGeom {
        cin,
        plane: nt,
        pitch: nt,
        kh: 1,
        kw: 1,
        stride: 1,
        ho: 1,
        wo: nt,
        cout,
        x0: xi * cin * nt,
        wbase: 0,
        panel_stride: cin * LANES,
        out: Out {
            off: xi * nt * cout,
            cstride: 1,
            step: cout,
        },
    }
}

/// Point `xi`'s weights (panels `xi·cout/16 ..`) of a packed `(36·cout, cin)` Winograd weight.
pub(crate) fn point_weights<'a>(
    u: &Weights<'a>,
    cout: usize,
    cin: usize,
    xi: usize,
) -> Weights<'a> {
    let (a, b) = (xi * cout * cin, (xi + 1) * cout * cin);
    match *u {
        Weights::F32(w) => Weights::F32(&w[a..b]),
        Weights::F16(w) => Weights::F16(&w[a..b]),
        Weights::I8 { q, scale } => Weights::I8 {
            q: &q[a..b],
            scale: &scale[xi * cout..(xi + 1) * cout],
        },
    }
}

/// Lengths of the scratch's parts for a block of `nt` tiles: V (with its zero tail), then M.
pub(crate) const fn scratch_parts(cin: usize, cout: usize, nt: usize) -> (usize, usize) {
    let v = WINOGRAD_POINTS * cin * nt + TAIL;
    (v, WINOGRAD_POINTS * nt * cout)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv2d::conv3x3_winograd;
    use crate::kernels::testutil::{each_variant_within, naive_conv2d, test_input, test_weights};
    use crate::layout::{winograd_scratch_len, Conv2dShape};
    use std::vec::Vec;

    const BT: [[f64; 6]; 6] = [
        [4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
        [0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
        [0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
        [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
        [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
        [0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
    ];
    const AT: [[f64; 6]; 4] = [
        [1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
        [0.0, 1.0, -1.0, 2.0, -2.0, 0.0],
        [0.0, 1.0, 1.0, 4.0, 4.0, 0.0],
        [0.0, 1.0, -1.0, 8.0, -8.0, 1.0],
    ];

    /// Winograd in f64 with the matrices written out, from the logical (36·cout, cin) `u`.
    #[allow(clippy::needless_range_loop)] // the matrix products, index by index
    fn reference(
        x: &[f32],
        cin: usize,
        h: usize,
        w: usize,
        u: &[f64],
        cout: usize,
        b: &[f32],
    ) -> Vec<f64> {
        let mut y = std::vec![0.0f64; cout * h * w];
        for ty in 0..h.div_ceil(4) {
            for tx in 0..w.div_ceil(4) {
                // V[ξ][ci]
                let mut v = std::vec![0.0f64; 36 * cin];
                for ci in 0..cin {
                    let d = |r: usize, c: usize| {
                        let (yy, xx) = ((4 * ty + r) as isize - 1, (4 * tx + c) as isize - 1);
                        if yy < 0 || xx < 0 || yy as usize >= h || xx as usize >= w {
                            0.0
                        } else {
                            x[(ci * h + yy as usize) * w + xx as usize] as f64
                        }
                    };
                    for i in 0..6 {
                        for j in 0..6 {
                            let mut acc = 0.0;
                            for r in 0..6 {
                                for c in 0..6 {
                                    acc += BT[i][r] * d(r, c) * BT[j][c];
                                }
                            }
                            v[(6 * i + j) * cin + ci] = acc;
                        }
                    }
                }
                for co in 0..cout {
                    let m: Vec<f64> = (0..36)
                        .map(|xi| {
                            (0..cin)
                                .map(|ci| u[(xi * cout + co) * cin + ci] * v[xi * cin + ci])
                                .sum()
                        })
                        .collect();
                    for k in 0..4 {
                        for l in 0..4 {
                            let (oy, ox) = (4 * ty + k, 4 * tx + l);
                            if oy >= h || ox >= w {
                                continue;
                            }
                            let mut acc = b[co] as f64;
                            for i in 0..6 {
                                for j in 0..6 {
                                    acc += AT[k][i] * m[6 * i + j] * AT[l][j];
                                }
                            }
                            y[(co * h + oy) * w + ox] = acc;
                        }
                    }
                }
            }
        }
        y
    }

    fn transformed(wt: &[f32], cout: usize, cin: usize) -> Vec<f32> {
        let mut u = std::vec![0.0f32; 36 * cout * cin];
        assert!(transform_weights(wt, cout, cin, &mut u));
        u
    }

    #[test]
    fn exact_transform_is_the_convolution() {
        // with U in f64 the construction is exact: the f64 Winograd equals the direct conv
        for (cin, h, w, cout) in [(3, 9, 11, 2), (2, 4, 4, 3), (1, 1, 1, 1), (2, 6, 5, 2)] {
            let x = test_input(cin * h * w);
            let wt = test_weights(cout * cin * 9);
            let b: Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
            let mut u = std::vec![0.0f64; 36 * cout * cin];
            for co in 0..cout {
                for ci in 0..cin {
                    let g: [f64; 9] = core::array::from_fn(|i| wt[(co * cin + ci) * 9 + i] as f64);
                    for (xi, v) in transform_kernel(&g).iter().enumerate() {
                        u[(xi * cout + co) * cin + ci] = *v;
                    }
                }
            }
            let s = Conv2dShape {
                cin,
                h,
                w,
                cout,
                k: 3,
                stride: 1,
                pad: 1,
            };
            let want = naive_conv2d(&x, s, &wt, Some(&b));
            let got = reference(&x, cin, h, w, &u, cout, &b);
            for (i, (g, r)) in got.iter().zip(&want).enumerate() {
                assert!((g - *r as f64).abs() <= 1e-6, "{s:?} at {i}: {g} vs {r}");
            }
        }
    }

    #[test]
    fn every_path_and_type_matches_the_references() {
        // odd sizes (partial tiles at the right and bottom), cin not a multiple of 16, one and
        // several panels, maps smaller than a tile, the trunk's 21×21 and 11×11
        for (cin, h, w, cout) in [
            (3, 9, 11, 16),
            (17, 6, 5, 48),
            (5, 1, 1, 16),
            (2, 3, 3, 32),
            (16, 21, 21, 64),
            (32, 11, 11, 32),
        ] {
            let s = Conv2dShape {
                cin,
                h,
                w,
                cout,
                k: 3,
                stride: 1,
                pad: 1,
            };
            let x = test_input(cin * h * w);
            let wt = test_weights(cout * cin * 9);
            let b: Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
            let direct = naive_conv2d(&x, s, &wt, Some(&b));
            let u = transformed(&wt, cout, cin);
            let what = std::format!("winograd {s:?}");
            // Between paths 5e-5 instead of 1e-5: the transforms sum terms up to ~64× the output
            // (Aᵀ's 8s on both sides) before they cancel, and fused (AVX2, AVX-512, NEON) and
            // unfused (portable) multiply-adds round those sums differently. Measured on these
            // shapes: at most 1.22e-5 between paths, 1.07e-5 from the f64 reference.
            each_variant_within(&what, &u, &[36 * cout, cin], 0, 5e-5, |uv, ul| {
                // the whole map as one block of tile rows, and one row at a time (plus a few
                // spare elements, too few for a second row): the same result, bit for bit
                let run = |len: usize| {
                    let mut scratch = std::vec![f32::NAN; len];
                    let mut y = std::vec![f32::NAN; cout * h * w];
                    conv3x3_winograd(&x, (cin, h, w), uv, cout, Some(&b), &mut scratch, &mut y);
                    y
                };
                let y = run(winograd_scratch_len(cin, cout, h.div_ceil(4), w));
                let one_row = run(winograd_scratch_len(cin, cout, 1, w) + 7);
                assert!(
                    y.iter()
                        .zip(&one_row)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{what}: rows"
                );
                let ul: Vec<f64> = ul.iter().map(|&v| v as f64).collect();
                let want: Vec<f32> = reference(&x, cin, h, w, &ul, cout, &b)
                    .iter()
                    .map(|&v| v as f32)
                    .collect();
                if matches!(uv, Weights::F32(_)) {
                    // f32 U: the direct convolution too, at the kernels' usual bound
                    for (i, (g, r)) in y.iter().zip(&direct).enumerate() {
                        assert!(
                            (g - r).abs() <= 1e-4 * (1.0 + r.abs()),
                            "{what} at {i}: {g} vs direct {r}"
                        );
                    }
                }
                (y, want)
            });
        }
    }

    #[test]
    fn threads_give_the_same_bits() {
        use crate::kernels::threads::set_threads;
        // the points split over 2 and 3 threads (uneven: 36 = 12 · 3 = 18 · 2, and a 5×7 map
        // of one row of tiles)
        for (cin, h, w, cout) in [(5, 7, 5, 16), (16, 11, 11, 48)] {
            let x = test_input(cin * h * w);
            let wt = test_weights(cout * cin * 9);
            let b: Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
            let u = transformed(&wt, cout, cin);
            let what = std::format!("winograd threads {cin} {h}x{w} {cout}");
            each_variant_within(&what, &u, &[36 * cout, cin], 0, 5e-5, |uv, ul| {
                let run = |t: usize| {
                    assert_eq!(set_threads(t), t);
                    let mut scratch =
                        std::vec![f32::NAN; winograd_scratch_len(cin, cout, h.div_ceil(4), w)];
                    let mut y = std::vec![f32::NAN; cout * h * w];
                    conv3x3_winograd(&x, (cin, h, w), uv, cout, Some(&b), &mut scratch, &mut y);
                    y
                };
                let one = run(1);
                for t in [3, 2] {
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&run(t)), bits(&one), "{what}: {t} threads");
                }
                set_threads(1);
                let ul: Vec<f64> = ul.iter().map(|&v| v as f64).collect();
                (
                    one,
                    reference(&x, cin, h, w, &ul, cout, &b)
                        .iter()
                        .map(|&v| v as f32)
                        .collect(),
                )
            });
        }
    }
}
