//! Weight quantisation for `wrist convert --weights f16|i8`.
//!
//! - i8: symmetric, per output channel: scale_c = max|w_c| / 127 (1 where the channel is all
//!   zero), q = round_half_even(w / scale_c) clamped to [−127, 127]; value = q·scale_c.
//! - f16: IEEE binary16, round to nearest even (`half`); a weight beyond ±65504 is refused.
//!
//! - i8 with calibration (`--calibrate`): the same scales, but each row is rounded in order
//!   with the error of every rounded element spread over the row's later elements, weighted by
//!   the layer's input statistics H = Σ x·xᵀ (the optimal-brain-quantiser update, as GPTQ runs
//!   it: Frantar et al. 2023), so that the layer's *outputs* on inputs like the calibration
//!   ones move less than plain rounding moves them. See [`quantise_i8_gptq`].
//!
//! Activations, biases, norms and tables stay f32.

/// Stored element type of weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WeightType {
    /// IEEE binary32 (the default).
    #[default]
    F32,
    /// IEEE binary16.
    F16,
    /// 8-bit with per-output-channel f32 scales.
    I8,
}

/// Channel index of flat element `i` for a tensor of `shape` quantised along `axis`.
pub fn channel_of(shape: &[usize], axis: usize, i: usize) -> usize {
    let inner: usize = shape[axis + 1..].iter().product();
    (i / inner.max(1)) % shape[axis]
}

/// i8 quantisation along `axis`: (values, one scale per channel).
pub fn quantise_i8(w: &[f32], shape: &[usize], axis: usize) -> (Vec<i8>, Vec<f32>) {
    let c = shape[axis];
    let mut maxabs = vec![0.0f32; c];
    for (i, &v) in w.iter().enumerate() {
        let ch = channel_of(shape, axis, i);
        maxabs[ch] = maxabs[ch].max(v.abs());
    }
    let scale: Vec<f32> = maxabs
        .iter()
        .map(|&m| if m > 0.0 { m / 127.0 } else { 1.0 })
        .collect();
    let q = w
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            (v / scale[channel_of(shape, axis, i)])
                .round_ties_even()
                .clamp(-127.0, 127.0) as i8
        })
        .collect();
    (q, scale)
}

/// Relative dampening added to H's diagonal before it is inverted (× the mean diagonal).
pub const GPTQ_DAMP: f64 = 0.01;

/// i8 quantisation along `axis` with error feedback from the layer's calibration statistics.
///
/// Scales are those of [`quantise_i8`] (max |w| per output channel / 127). For each output
/// channel's row w (length R, in PyTorch's flattening of the reduction index) and each block
/// of `h` (block-diagonal, [`crate::hessian::BLOCK`] indices), with Hd = H_block + λ·I
/// (λ = [`GPTQ_DAMP`] · mean diagonal; an input never seen gets diagonal 1) and U the upper
/// Cholesky factor of Hd⁻¹: for i in order, q_i = round(w_i / s), e = (w_i − q_i·s) / U_ii,
/// w_j −= e·U_ij for j > i in the block. Minimises (greedily) ‖(w − q·s)·X‖² over the
/// calibration inputs X. A block whose Hd is not positive definite (cannot happen with λ > 0
/// unless H holds non-finite values) is rounded plainly. Returns (values, scales, blocks
/// rounded plainly).
pub fn quantise_i8_gptq(
    w: &[f32],
    shape: &[usize],
    axis: usize,
    h: &crate::hessian::Hessian,
) -> (Vec<i8>, Vec<f32>, usize) {
    use crate::hessian::{block_len, logical_index, BLOCK};
    let (q0, scale) = quantise_i8(w, shape, axis);
    let rows = shape[axis];
    let r = w.len() / rows.max(1);
    assert_eq!(h.r, r, "calibration statistics for another shape");
    let mut q = q0;
    let mut plain = 0;
    for (b, blk) in h.blocks.iter().enumerate() {
        let l = block_len(r, b);
        let Some(u) = inverse_cholesky_upper(blk, l) else {
            plain += 1;
            continue;
        };
        let s0 = b * BLOCK;
        // GPTQ_ROWS output channels at a time, interleaved (element j of row g at
        // j · GPTQ_ROWS + g), so that U, 2 MB for a block of 512 and beyond the L2, streams once
        // per group instead of once per row. Every row's operations are those of rounding it
        // alone, in the same order; a last, partial group is padded with zero rows.
        let mut wb = vec![0.0f64; l * GPTQ_ROWS];
        for o0 in (0..rows).step_by(GPTQ_ROWS) {
            let group = (rows - o0).min(GPTQ_ROWS);
            let mut sc = [1.0f64; GPTQ_ROWS];
            wb.fill(0.0);
            for g in 0..group {
                sc[g] = scale[o0 + g] as f64;
                for i in 0..l {
                    wb[i * GPTQ_ROWS + g] = w[logical_index(shape, axis, o0 + g, s0 + i)] as f64;
                }
            }
            for i in 0..l {
                let mut e = [0.0f64; GPTQ_ROWS];
                for g in 0..GPTQ_ROWS {
                    let wi = wb[i * GPTQ_ROWS + g];
                    let qi = (wi / sc[g]).round_ties_even().clamp(-127.0, 127.0);
                    if g < group {
                        q[logical_index(shape, axis, o0 + g, s0 + i)] = qi as i8;
                    }
                    e[g] = (wi - qi * sc[g]) / u[i * l + i];
                }
                spread_error(
                    &mut wb[(i + 1) * GPTQ_ROWS..],
                    &u[i * l + i + 1..(i + 1) * l],
                    e,
                );
            }
        }
    }
    (q, scale, plain)
}

/// Output channels [`quantise_i8_gptq`] rounds together.
const GPTQ_ROWS: usize = 4;

/// w[j][g] −= e[g] · u[j] for the interleaved rows of a group ([`quantise_i8_gptq`]).
fn spread_error(w: &mut [f64], u: &[f64], e: [f64; GPTQ_ROWS]) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU has the feature.
    #[allow(unsafe_code)]
    unsafe {
        spread_error_sse2(w, u, e)
    }
    #[cfg(not(target_arch = "x86_64"))]
    for (wj, &uj) in w.chunks_exact_mut(GPTQ_ROWS).zip(u) {
        for g in 0..GPTQ_ROWS {
            wj[g] -= e[g] * uj;
        }
    }
}

/// [`spread_error`] with SSE2 vectors (rows 0–1 and 2–3): the compiler's own vectorisation of
/// the plain loop shuffles the rows' lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn spread_error_sse2(w: &mut [f64], u: &[f64], e: [f64; GPTQ_ROWS]) {
    use std::arch::x86_64::{
        _mm_cvtsd_f64, _mm_mul_pd, _mm_set1_pd, _mm_set_pd, _mm_sub_pd, _mm_unpackhi_pd,
    };
    let (e01, e23) = (_mm_set_pd(e[1], e[0]), _mm_set_pd(e[3], e[2]));
    for (wj, &uj) in w.chunks_exact_mut(GPTQ_ROWS).zip(u) {
        let uv = _mm_set1_pd(uj);
        let a = _mm_sub_pd(_mm_set_pd(wj[1], wj[0]), _mm_mul_pd(e01, uv));
        let b = _mm_sub_pd(_mm_set_pd(wj[3], wj[2]), _mm_mul_pd(e23, uv));
        wj[0] = _mm_cvtsd_f64(a);
        wj[1] = _mm_cvtsd_f64(_mm_unpackhi_pd(a, a));
        wj[2] = _mm_cvtsd_f64(b);
        wj[3] = _mm_cvtsd_f64(_mm_unpackhi_pd(b, b));
    }
}

/// U with Uᵀ·U = (H + λI)⁻¹, U upper triangular (row-major l × l), for a symmetric H given
/// row-major; λ = [`GPTQ_DAMP`] · mean diagonal, an index with a zero diagonal (an input never
/// seen: its row and column are zero) gets the identity's row and column first. Computed without
/// forming the inverse: with J the reversal, J·Hd·J = L·Lᵀ (nalgebra's Cholesky) gives
/// Hd⁻¹ = (J·L⁻¹·J)ᵀ·(J·L⁻¹·J), so U = J·L⁻¹·J (L⁻¹ column by column with nalgebra's
/// lower-triangular solve). `None` if not positive definite (or the factor is not finite).
pub fn inverse_cholesky_upper(h: &[f32], l: usize) -> Option<Vec<f64>> {
    use nalgebra::{linalg::Cholesky, DMatrix};
    assert_eq!(h.len(), l * l, "H must be l × l");
    let diag_mean = (0..l)
        .map(|i| h[i * l + i] as f64)
        .filter(|&d| d > 0.0)
        .sum::<f64>()
        / l as f64;
    let damp = GPTQ_DAMP * if diag_mean > 0.0 { diag_mean } else { 1.0 };
    // an index of H, reversed (J·H·J), and whether its input was never seen
    let rev = |i: usize| l - 1 - i;
    let unseen: Vec<bool> = (0..l).map(|i| h[rev(i) * l + rev(i)] <= 0.0).collect();
    // Hd reversed: J·(H + λI)·J
    let a = DMatrix::<f64>::from_fn(l, l, |i, j| {
        let v = if unseen[i] || unseen[j] {
            if i == j {
                1.0
            } else {
                0.0
            }
        } else {
            h[rev(i) * l + rev(j)] as f64
        };
        if i == j {
            v + damp
        } else {
            v
        }
    });
    let low = Cholesky::new(a)?.unpack();
    if !low.iter().all(|v| v.is_finite()) {
        return None;
    }
    // L⁻¹ (lower): column j solves L[j.., j..]·x = e₀ (the rows above j are zero)
    let mut inv = DMatrix::<f64>::zeros(l, l);
    for j in 0..l {
        inv[(j, j)] = 1.0;
        let mut col = inv.view_mut((j, j), (l - j, 1));
        if !low
            .view((j, j), (l - j, l - j))
            .solve_lower_triangular_mut(&mut col)
        {
            return None;
        }
    }
    // U = J·inv·J, row-major
    let mut u = vec![0.0f64; l * l];
    for i in 0..l {
        for j in i..l {
            u[i * l + j] = inv[(rev(i), rev(j))];
        }
    }
    Some(u)
}

/// The values an i8 tensor stands for.
pub fn dequantise_i8(q: &[i8], scale: &[f32], shape: &[usize], axis: usize) -> Vec<f32> {
    q.iter()
        .enumerate()
        .map(|(i, &v)| v as f32 * scale[channel_of(shape, axis, i)])
        .collect()
}

/// f16 bits of each value; `Err(index)` for the first value beyond the f16 range.
pub fn to_f16(w: &[f32]) -> Result<Vec<u16>, usize> {
    w.iter()
        .enumerate()
        .map(|(i, &v)| {
            let h = half::f16::from_f32(v);
            if h.is_infinite() {
                Err(i)
            } else {
                Ok(h.to_bits())
            }
        })
        .collect()
}

/// Signal-to-quantisation-noise ratio in dB: 10·log10(Σw² / Σ(w − ŵ)²) (∞ when exact).
pub fn sqnr_db(w: &[f32], wq: &[f32]) -> f64 {
    let s: f64 = w.iter().map(|&x| (x as f64).powi(2)).sum();
    let n: f64 = w
        .iter()
        .zip(wq)
        .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
        .sum();
    if n == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (s / n).log10()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn i8_per_channel_roundtrip() {
        // (2, 3) along axis 0: rows scaled independently
        let w = [0.5, -1.0, 0.25, 10.0, 0.0, -5.0];
        let (q, s) = quantise_i8(&w, &[2, 3], 0);
        assert_eq!(s, vec![1.0 / 127.0, 10.0 / 127.0]);
        assert_eq!(q, vec![64, -127, 32, 127, 0, -64]);
        let d = dequantise_i8(&q, &s, &[2, 3], 0);
        for (a, b) in w.iter().zip(&d) {
            assert!((a - b).abs() <= s[1] / 2.0 + 1e-6);
        }
        // axis 1 of (2, 2, 2): channel = (i / 2) % 2
        assert_eq!(
            (0..8)
                .map(|i| channel_of(&[2, 2, 2], 1, i))
                .collect::<Vec<_>>(),
            vec![0, 0, 1, 1, 0, 0, 1, 1]
        );
        // an all-zero channel gets scale 1 and zeros
        let (q, s) = quantise_i8(&[0.0, 0.0], &[1, 2], 0);
        assert_eq!((q, s), (vec![0, 0], vec![1.0]));
    }
    #[test]
    fn inverse_cholesky_factor() {
        // U upper with UᵀU = (H + λI)⁻¹, on a random SPD matrix
        let l = 7;
        let m: Vec<f64> = (0..l * l)
            .map(|i| ((i * 37 % 17) as f64 - 8.0) / 5.0)
            .collect();
        let mut h = vec![0.0f32; l * l];
        for i in 0..l {
            for j in 0..l {
                h[i * l + j] = (0..l).map(|k| m[i * l + k] * m[j * l + k]).sum::<f64>() as f32;
            }
        }
        h[3 * l + 3] = 0.0; // an input never seen: its row/column are replaced by the identity
        for j in 0..l {
            if j != 3 {
                h[3 * l + j] = 0.0;
                h[j * l + 3] = 0.0;
            }
        }
        let u = inverse_cholesky_upper(&h, l).unwrap();
        let dm = (0..l).map(|i| h[i * l + i] as f64).sum::<f64>() / l as f64;
        let mut hd: Vec<f64> = h.iter().map(|&v| v as f64).collect();
        hd[3 * l + 3] = 1.0;
        for i in 0..l {
            hd[i * l + i] += GPTQ_DAMP * dm;
        }
        for i in 0..l {
            for j in 0..i {
                assert_eq!(u[i * l + j], 0.0);
            }
        }
        // (UᵀU)·Hd = I
        for i in 0..l {
            for j in 0..l {
                let v: f64 = (0..l)
                    .map(|k| {
                        (0..l).map(|p| u[p * l + i] * u[p * l + k]).sum::<f64>() * hd[k * l + j]
                    })
                    .sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-9, "({i}, {j}) {v}");
            }
        }
        assert!(inverse_cholesky_upper(&[f32::NAN], 1).is_none());
    }

    #[test]
    fn gptq_lowers_the_output_error_on_correlated_inputs() {
        use crate::hessian::{Hessian, BLOCK};
        // one row of 24 weights, inputs strongly correlated across the row
        let r = 24;
        let n = 400;
        let mut rng = wrist_runtime::rng::NoiseRng::new(3);
        let mut z = vec![0.0f32; n * 3];
        rng.fill_normal(&mut z);
        let x: Vec<f64> = (0..n * r)
            .map(|i| {
                let (s, k) = (i / r, i % r);
                z[s * 3] as f64
                    + 0.3 * z[s * 3 + 1] as f64 * (k as f64 / r as f64)
                    + 0.05 * z[s * 3 + 2] as f64 * ((k % 2) as f64)
            })
            .collect();
        let mut hb = vec![0.0f32; r * r];
        for i in 0..r {
            for j in 0..r {
                hb[i * r + j] = (0..n).map(|s| x[s * r + i] * x[s * r + j]).sum::<f64>() as f32;
            }
        }
        assert!(r <= BLOCK);
        let h = Hessian {
            r,
            blocks: vec![hb],
            samples: n as u64,
        };
        let mut wv = vec![0.0f32; 2 * r];
        rng.fill_normal(&mut wv);
        let shape = [2, r];
        let (qr, s) = quantise_i8(&wv, &shape, 0);
        let (qg, s2, plain) = quantise_i8_gptq(&wv, &shape, 0, &h);
        assert_eq!((s.clone(), plain), (s2, 0));
        let out_err = |q: &[i8]| -> f64 {
            (0..n)
                .map(|sm| {
                    (0..2)
                        .map(|o| {
                            (0..r)
                                .map(|k| {
                                    (wv[o * r + k] as f64 - q[o * r + k] as f64 * s[o] as f64)
                                        * x[sm * r + k]
                                })
                                .sum::<f64>()
                                .powi(2)
                        })
                        .sum::<f64>()
                })
                .sum()
        };
        let (er, eg) = (out_err(&qr), out_err(&qg));
        // measured: 4.73e-3 vs 7.57e-3 (0.62×; the 1 % dampening limits the gain on these
        // nearly rank-3 inputs); the bound asks for a clear improvement, not that figure
        assert!(eg < 0.75 * er, "gptq {eg} vs plain {er}");
        // every value stays a valid i8 of the same scale grid
        assert!(qg.iter().all(|&v| v >= -127));
    }

    /// Rounding output channels in groups ([`GPTQ_ROWS`] interleaved rows) gives each row what
    /// rounding it alone gives: 7 rows (a full group and a partial one), two blocks, along
    /// axis 0 and along axis 1 (a ConvTranspose1d's layout).
    #[test]
    fn gptq_groups_round_each_row_as_alone() {
        use crate::hessian::{Hessian, BLOCK};
        let r = BLOCK + 10;
        let mut rng = wrist_runtime::rng::NoiseRng::new(5);
        let mut z = vec![0.0f32; r * 4];
        rng.fill_normal(&mut z);
        // a positive definite block-diagonal H from a few correlated input vectors
        let h = Hessian {
            r,
            blocks: (0..2)
                .map(|b| {
                    let l = crate::hessian::block_len(r, b);
                    let mut m = vec![0.0f32; l * l];
                    for i in 0..l {
                        for j in 0..l {
                            let (a, c) = (b * BLOCK + i, b * BLOCK + j);
                            m[i * l + j] = (0..4).map(|s| z[a * 4 + s] * z[c * 4 + s]).sum::<f32>()
                                + if i == j { 0.5 } else { 0.0 };
                        }
                    }
                    m
                })
                .collect(),
            samples: 4,
        };
        let rows = 7;
        let mut w = vec![0.0f32; rows * r];
        rng.fill_normal(&mut w);
        let (q, s, plain) = quantise_i8_gptq(&w, &[rows, r], 0, &h);
        assert_eq!(plain, 0);
        for o in 0..rows {
            let (qo, so, _) = quantise_i8_gptq(&w[o * r..(o + 1) * r], &[1, r], 0, &h);
            assert_eq!((&q[o * r..(o + 1) * r], s[o]), (&qo[..], so[0]), "row {o}");
        }
        // axis 1: shape (ci, rows, k) with the reduction (ci, k), r = ci · k
        let (ci, k) = (r / 3, 3);
        assert_eq!(ci * k, r);
        let wt: Vec<f32> = (0..ci * rows * k).map(|i| w[i % w.len()]).collect();
        let (qt, _, _) = quantise_i8_gptq(&wt, &[ci, rows, k], 1, &h);
        for o in 0..rows {
            let row: Vec<f32> = (0..r).map(|e| wt[(e / k * rows + o) * k + e % k]).collect();
            let (qo, _, _) = quantise_i8_gptq(&row, &[1, r], 0, &h);
            let got: Vec<i8> = (0..r).map(|e| qt[(e / k * rows + o) * k + e % k]).collect();
            assert_eq!(got, qo, "axis 1, row {o}");
        }
    }

    #[test]
    fn f16_and_sqnr() {
        assert_eq!(to_f16(&[1.0, -2.0]).unwrap(), vec![0x3c00, 0xc000]);
        assert_eq!(to_f16(&[1.0, 1e6]), Err(1));
        assert!(sqnr_db(&[1.0, 2.0], &[1.0, 2.0]).is_infinite());
        let s = sqnr_db(&[1.0, 1.0], &[1.1, 0.9]);
        assert!((s - 20.0).abs() < 1e-5, "{s}");
    }
}
