//! The block-diagonal input statistics H = Σ x·xᵀ of one layer ([`Hessian`]) and the index
//! arithmetic shared by calibration ([`crate::calibrate`], which accumulates H) and data-aware
//! rounding ([`crate::quant::quantise_i8_gptq`], which uses it).

/// Reduction indices per block of the block-diagonal H.
pub const BLOCK: usize = 512;

/// Block-diagonal Σ x·xᵀ of one layer's inputs, over its reduction index.
#[derive(Clone, Debug)]
pub struct Hessian {
    /// Reduction length R (elements per output channel).
    pub r: usize,
    /// Row-major L × L blocks, block b covering indices b·[`BLOCK`] .. min(R, (b+1)·BLOCK).
    pub blocks: Vec<Vec<f32>>,
    /// Input vectors accumulated (output positions seen).
    pub samples: u64,
}

impl Hessian {
    /// Zero blocks for a reduction of length `r`.
    pub(crate) fn new(r: usize) -> Self {
        let blocks = (0..r.div_ceil(BLOCK))
            .map(|b| {
                let l = block_len(r, b);
                vec![0.0; l * l]
            })
            .collect();
        Hessian {
            r,
            blocks,
            samples: 0,
        }
    }

    /// Mirrors the upper triangles (accumulation writes only j ≥ i).
    fn symmetrise(&mut self) {
        for (b, blk) in self.blocks.iter_mut().enumerate() {
            let l = block_len(self.r, b);
            for i in 0..l {
                for j in 0..i {
                    blk[i * l + j] = blk[j * l + i];
                }
            }
        }
    }
}

/// Accumulates one layer's [`Hessian`] from the input windows of its calls.
#[derive(Debug)]
pub(crate) struct Accumulator {
    h: Hessian,
    /// Columns of calls with fewer than [`COLS`] positions, gathered (R × [`COLS`], row-major)
    /// until they fill it, so that a UNet layer at T = 4 pays for its R²/2 dot products once per
    /// 16 calls, not every call.
    pending: Vec<f64>,
    /// Columns in `pending`.
    pending_n: usize,
}

impl Accumulator {
    /// Nothing accumulated yet, for a reduction of length `r`.
    pub(crate) fn new(r: usize) -> Self {
        Accumulator {
            h: Hessian::new(r),
            pending: Vec::new(),
            pending_n: 0,
        }
    }

    /// Adds n input vectors, given as the columns of `xt` (R × n, row-major).
    #[cfg(test)]
    pub(crate) fn add(&mut self, xt: &[f64], n: usize) {
        let r = self.h.r;
        self.add_with(n, |buf, stride, col| {
            for k in 0..r {
                buf[k * stride + col..][..n].copy_from_slice(&xt[k * n..(k + 1) * n]);
            }
        });
    }

    /// Adds n input vectors, which `fill(buf, stride, col)` writes as columns col..col + n of
    /// `buf` (row k, the reduction index, at k · stride; the columns arrive zeroed). Calls of
    /// fewer than [`COLS`] columns are gathered first; [`Accumulator::finish`] adds what is left.
    pub(crate) fn add_with(&mut self, n: usize, fill: impl FnOnce(&mut [f64], usize, usize)) {
        self.h.samples += n as u64;
        if n >= COLS {
            let mut xt = vec![0.0f64; self.h.r * n];
            fill(&mut xt, n, 0);
            accumulate(&mut self.h.blocks, self.h.r, &xt, n, n);
            return;
        }
        if self.pending_n + n > COLS {
            self.flush();
        }
        if self.pending.is_empty() {
            self.pending = vec![0.0; self.h.r * COLS];
        }
        fill(&mut self.pending, COLS, self.pending_n);
        self.pending_n += n;
    }

    /// Accumulates the gathered columns and clears them.
    fn flush(&mut self) {
        if self.pending_n > 0 {
            accumulate(
                &mut self.h.blocks,
                self.h.r,
                &self.pending,
                COLS,
                self.pending_n,
            );
            self.pending.fill(0.0);
            self.pending_n = 0;
        }
    }

    /// The statistics: the gathered columns added, the upper triangles mirrored.
    pub(crate) fn finish(mut self) -> Hessian {
        self.flush();
        self.h.symmetrise();
        self.h
    }
}

/// Each entry (i, j ≥ i) of every block gains the f64 dot product of rows i and j of `xt`
/// (rows R of `stride` values, the first n of each used), rounded once to f32. The products run
/// in 2 × 2 tiles of (i, j) rows, so that each row loaded serves two dot products, and over
/// column blocks of [`JB`] rows of j, so that the rows a tile streams stay in cache while every
/// i row passes them; an all-zero pair of i rows (an input index no position saw) is skipped.
fn accumulate(blocks: &mut [Vec<f32>], r: usize, xt: &[f64], stride: usize, n: usize) {
    let row = |k: usize| &xt[k * stride..k * stride + n];
    for (b, blk) in blocks.iter_mut().enumerate() {
        let s = b * BLOCK;
        let l = block_len(r, b);
        let seen: Vec<bool> = (0..l)
            .map(|i| row(s + i).iter().any(|&v| v != 0.0))
            .collect();
        for jb in (0..l).step_by(JB) {
            let je = (jb + JB).min(l);
            for i in (0..je).step_by(2) {
                let i1 = (i + 1).min(l - 1);
                if !seen[i] && !seen[i1] {
                    continue;
                }
                // j in pairs from i's own (the tile on the diagonal; i is even)
                for j in (jb.max(i)..je).step_by(2) {
                    let j1 = (j + 1).min(l - 1);
                    let d = dot2x2(row(s + i), row(s + i1), row(s + j), row(s + j1));
                    // each distinct entry once (i1 = i, j1 = j at an odd block end), upper triangle
                    let mut add = |y: usize, x: usize, v: f64| {
                        if x >= y {
                            blk[y * l + x] += v as f32;
                        }
                    };
                    add(i, j, d[0]);
                    if j1 != j {
                        add(i, j1, d[1]);
                    }
                    if i1 != i {
                        add(i1, j, d[2]);
                        if j1 != j {
                            add(i1, j1, d[3]);
                        }
                    }
                }
            }
        }
    }
}

/// Rows of j per column block of [`accumulate`] (64 rows of 441 positions: 226 KB).
const JB: usize = 64;

/// Calls of fewer positions than this are gathered into one accumulation.
pub const COLS: usize = 64;

/// The four f64 dot products a0·b0, a0·b1, a1·b0, a1·b1 (slices of one length). Each keeps four
/// partial sums, lane q taking the indices k ≡ q (mod 4) below the last multiple of 4, summed as
/// (s0 + s2) + (s1 + s3), then the tail added in order: the same operations on every target.
fn dot2x2(a0: &[f64], a1: &[f64], b0: &[f64], b1: &[f64]) -> [f64; 4] {
    let n = a0.len();
    let (a1, b0, b1) = (&a1[..n], &b0[..n], &b1[..n]);
    let m = n / 4 * 4;
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU has the feature.
    #[allow(unsafe_code)]
    let mut out = unsafe { partial_sums(&a0[..m], &a1[..m], &b0[..m], &b1[..m]) };
    #[cfg(not(target_arch = "x86_64"))]
    let mut out = partial_sums(&a0[..m], &a1[..m], &b0[..m], &b1[..m]);
    for k in m..n {
        out[0] += a0[k] * b0[k];
        out[1] += a0[k] * b1[k];
        out[2] += a1[k] * b0[k];
        out[3] += a1[k] * b1[k];
    }
    out
}

/// [`dot2x2`] over a length that is a multiple of 4, with SSE2 vectors (lanes (0, 1) and (2, 3)
/// of each product's partial sums): the compiler's own vectorisation of the plain loop pairs
/// lanes of different products and shuffles every load.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn partial_sums(a0: &[f64], a1: &[f64], b0: &[f64], b1: &[f64]) -> [f64; 4] {
    use std::arch::x86_64::{__m128d, _mm_add_pd, _mm_mul_pd, _mm_set_pd, _mm_setzero_pd};
    let ld = |v: &[f64]| _mm_set_pd(v[1], v[0]);
    let mut acc: [[__m128d; 2]; 4] = [[_mm_setzero_pd(); 2]; 4];
    for (((x0, x1), y0), y1) in a0
        .chunks_exact(4)
        .zip(a1.chunks_exact(4))
        .zip(b0.chunks_exact(4))
        .zip(b1.chunks_exact(4))
    {
        for h in 0..2 {
            let (x0, x1) = (ld(&x0[2 * h..]), ld(&x1[2 * h..]));
            let (y0, y1) = (ld(&y0[2 * h..]), ld(&y1[2 * h..]));
            acc[0][h] = _mm_add_pd(acc[0][h], _mm_mul_pd(x0, y0));
            acc[1][h] = _mm_add_pd(acc[1][h], _mm_mul_pd(x0, y1));
            acc[2][h] = _mm_add_pd(acc[2][h], _mm_mul_pd(x1, y0));
            acc[3][h] = _mm_add_pd(acc[3][h], _mm_mul_pd(x1, y1));
        }
    }
    acc.map(|[lo, hi]| {
        // (s0 + s2, s1 + s3), then their sum
        let v: [f64; 2] = lanes(_mm_add_pd(lo, hi));
        v[0] + v[1]
    })
}

/// The two lanes of an SSE2 vector.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn lanes(v: std::arch::x86_64::__m128d) -> [f64; 2] {
    use std::arch::x86_64::{_mm_cvtsd_f64, _mm_unpackhi_pd};
    [_mm_cvtsd_f64(v), _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))]
}

/// [`dot2x2`] over a length that is a multiple of 4, in plain code.
#[cfg(not(target_arch = "x86_64"))]
fn partial_sums(a0: &[f64], a1: &[f64], b0: &[f64], b1: &[f64]) -> [f64; 4] {
    let mut acc = [[0.0f64; 4]; 4];
    for (((x0, x1), y0), y1) in a0
        .chunks_exact(4)
        .zip(a1.chunks_exact(4))
        .zip(b0.chunks_exact(4))
        .zip(b1.chunks_exact(4))
    {
        for q in 0..4 {
            acc[0][q] += x0[q] * y0[q];
            acc[1][q] += x0[q] * y1[q];
            acc[2][q] += x1[q] * y0[q];
            acc[3][q] += x1[q] * y1[q];
        }
    }
    acc.map(|a| (a[0] + a[2]) + (a[1] + a[3]))
}

/// Length of block `b` of a reduction of length `r`.
pub fn block_len(r: usize, b: usize) -> usize {
    (r - b * BLOCK).min(BLOCK)
}

/// Flat (row-major PyTorch) index of reduction element `r` of output channel `o` of a weight
/// of `shape` whose output channels are on `axis`.
pub fn logical_index(shape: &[usize], axis: usize, o: usize, r: usize) -> usize {
    let inner: usize = shape[axis + 1..].iter().product();
    let (outer, i) = (r / inner, r % inner);
    (outer * shape[axis] + o) * inner + i
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logical_index_matches_pytorch_flattening() {
        // Conv1d (4, 3, 5), axis 0: row o, element r = ci·5 + k → o·15 + r
        assert_eq!(logical_index(&[4, 3, 5], 0, 2, 7), 2 * 15 + 7);
        // ConvTranspose1d (3, 4, 4), axis 1: (ci, o, κ) with r = ci·4 + κ
        assert_eq!(logical_index(&[3, 4, 4], 1, 2, 4 + 3), (4 + 2) * 4 + 3);
        // Linear (5, 6)
        assert_eq!(logical_index(&[5, 6], 0, 4, 5), 29);
    }

    #[test]
    fn hessian_blocks_hold_x_xt() {
        let r = BLOCK + 3;
        let mut h = Accumulator::new(r);
        assert_eq!(h.h.blocks.len(), 2);
        // two input vectors as the columns of xt
        let xt: Vec<f64> = (0..r * 2).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        h.add(&xt, 2);
        let h = h.finish();
        let x = |k: usize, j: usize| xt[k * 2 + j];
        for (b, blk) in h.blocks.iter().enumerate() {
            let l = block_len(r, b);
            for i in 0..l {
                for j in 0..l {
                    let (a, c) = (b * BLOCK + i, b * BLOCK + j);
                    let want = x(a, 0) * x(c, 0) + x(a, 1) * x(c, 1);
                    assert_eq!(blk[i * l + j] as f64, want, "block {b} ({i}, {j})");
                }
            }
        }
        assert_eq!(h.samples, 2);
    }

    /// The tiled accumulation against plain per-entry sums, on integer inputs (every sum exact,
    /// so any order gives the same f32): odd and even lengths, tails of every length mod 4,
    /// several column blocks, all-zero rows (single and in pairs), two calls added up (gathered
    /// into one accumulation, accumulated one by one when they overflow the gathered columns,
    /// or each accumulated directly).
    #[test]
    fn tiled_accumulation_equals_plain_sums() {
        for r in [1, 2, 3, 7, JB - 1, JB + 1, 2 * JB + 5] {
            for n in [1, 3, 4, 5, 8, 9, 17, 30, 33, COLS, COLS + 3] {
                let mut h = Accumulator::new(r);
                let mut want = vec![0.0f64; r * r];
                for call in 0..2 {
                    let xt: Vec<f64> = (0..r * n)
                        .map(|i| {
                            let k = i / n;
                            if k % 5 == 3 || (k / 2) % 7 == 6 {
                                0.0
                            } else {
                                ((i * 13 + call * 5) % 9) as f64 - 4.0
                            }
                        })
                        .collect();
                    h.add(&xt, n);
                    for a in 0..r {
                        for c in 0..r {
                            want[a * r + c] +=
                                (0..n).map(|p| xt[a * n + p] * xt[c * n + p]).sum::<f64>();
                        }
                    }
                }
                let h = h.finish();
                for a in 0..r {
                    for c in 0..r {
                        assert_eq!(
                            h.blocks[0][a * r + c] as f64,
                            want[a * r + c],
                            "r {r} n {n} ({a}, {c})"
                        );
                    }
                }
                assert_eq!(h.samples, 2 * n as u64);
            }
        }
    }
}
