//! The block-diagonal input statistics H = Σ x·xᵀ of one layer ([`Hessian`]) and the index
//! arithmetic shared by calibration ([`crate::calibrate`], which accumulates H) and data-aware
//! rounding ([`crate::quant::quantize_i8_gptq`], which uses it).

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

    /// Adds n input vectors, given as the columns of `xt` (R × n, row-major).
    pub(crate) fn add(&mut self, xt: &[f64], n: usize) {
        for (b, blk) in self.blocks.iter_mut().enumerate() {
            let s = b * BLOCK;
            let l = block_len(self.r, b);
            for i in 0..l {
                let xi = &xt[(s + i) * n..(s + i + 1) * n];
                if xi.iter().all(|&v| v == 0.0) {
                    continue;
                }
                for j in i..l {
                    let xj = &xt[(s + j) * n..(s + j + 1) * n];
                    blk[i * l + j] += dot(xi, xj) as f32;
                }
            }
        }
        self.samples += n as u64;
    }

    /// Mirrors the upper triangles (accumulation writes only j ≥ i).
    pub(crate) fn symmetrise(&mut self) {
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

/// Σ a·b with eight partial sums (so that the compiler can vectorise it).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f64>() + tail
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
        let mut h = Hessian::new(r);
        assert_eq!(h.blocks.len(), 2);
        // two input vectors as the columns of xt
        let xt: Vec<f64> = (0..r * 2).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        h.add(&xt, 2);
        h.symmetrise();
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
}
