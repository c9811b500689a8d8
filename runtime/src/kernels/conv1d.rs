//! 1-D convolutions for the UNet: Conv1d (any odd k, stride 1 or 2, "same" padding or 1) and
//! ConvTranspose1d(k 4, s 2, p 1).

use crate::weights::Weights;

/// Elements of the im2col scratch `conv1d` needs.
pub const fn conv1d_scratch(cin: usize, k: usize, t_out: usize) -> usize {
    cin * k * t_out
}

/// y = conv1d(x, w) + b with x (cin, t), w (cout, cin, k), y (cout, t_out),
/// t_out = ⌊(t + 2p − k)/s⌋ + 1. `col` is scratch of at least cin·k·t_out elements: the input is
/// gathered into columns (one contiguous cin·k vector per output position) so each output is one
/// dot product with a weight row.
#[allow(clippy::too_many_arguments)]
pub fn conv1d(
    x: &[f32],
    cin: usize,
    t: usize,
    w: &Weights<'_>,
    b: Option<&[f32]>,
    k: usize,
    stride: usize,
    pad: usize,
    col: &mut [f32],
    y: &mut [f32],
) {
    let t_out = (t + 2 * pad - k) / stride + 1;
    let cout = y.len() / t_out;
    let ck = cin * k;
    debug_assert_eq!(x.len(), cin * t);
    debug_assert_eq!(w.len(), cout * ck);
    debug_assert_eq!(y.len(), cout * t_out);
    let col = &mut col[..ck * t_out];
    for j in 0..t_out {
        let cj = &mut col[j * ck..(j + 1) * ck];
        for i in 0..cin {
            for kk in 0..k {
                let pos = (j * stride + kk) as isize - pad as isize;
                cj[i * k + kk] = if pos >= 0 && (pos as usize) < t {
                    x[i * t + pos as usize]
                } else {
                    0.0
                };
            }
        }
    }
    for o in 0..cout {
        let bo = b.map_or(0.0, |b| b[o]);
        for j in 0..t_out {
            y[o * t_out + j] = w.dot_row(o, &col[j * ck..(j + 1) * ck]) + bo;
        }
    }
}

/// ConvTranspose1d(c_in → c_out, kernel 4, stride 2, padding 1): y (c_out, 2t),
/// y[o, j] = b[o] + Σ_i Σ_κ x[i, n]·W[i, o, κ] over j = 2n − 1 + κ. `w` is (c_in, c_out, 4) as
/// PyTorch stores it.
pub fn conv_transpose1d_k4s2p1(
    x: &[f32],
    cin: usize,
    t: usize,
    w: &Weights<'_>,
    b: &[f32],
    y: &mut [f32],
) {
    let cout = b.len();
    let to = 2 * t;
    debug_assert_eq!(x.len(), cin * t);
    debug_assert_eq!(w.len(), cin * cout * 4);
    debug_assert_eq!(y.len(), cout * to);
    for o in 0..cout {
        y[o * to..(o + 1) * to].fill(0.0);
    }
    for i in 0..cin {
        let xr = &x[i * t..(i + 1) * t];
        for o in 0..cout {
            let base = (i * cout + o) * 4;
            let wk = [
                w.get(base),
                w.get(base + 1),
                w.get(base + 2),
                w.get(base + 3),
            ];
            let yr = &mut y[o * to..(o + 1) * to];
            // even outputs 2m: κ=1 from n=m, κ=3 from n=m−1; odd 2m+1: κ=2 from n=m, κ=0 from n=m+1
            for m in 0..t {
                let xm = xr[m];
                yr[2 * m] += xm * wk[1];
                yr[2 * m + 1] += xm * wk[2];
                if m + 1 < t {
                    yr[2 * m + 2] += xm * wk[3];
                }
                if m > 0 {
                    yr[2 * m - 1] += xm * wk[0];
                }
            }
        }
    }
    for o in 0..cout {
        for v in &mut y[o * to..(o + 1) * to] {
            *v += b[o];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conv1d_matches_naive() {
        let (cin, t, cout) = (3usize, 8usize, 4usize);
        let x: [f32; 24] = core::array::from_fn(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1);
        let w: [f32; 4 * 3 * 5] = core::array::from_fn(|i| ((i * 5 % 9) as f32 - 4.0) * 0.1);
        let b = [0.5, -0.5, 0.25, 0.0];
        for (k, stride, pad) in [(5, 1, 2), (3, 1, 1), (3, 2, 1), (1, 1, 0)] {
            let t_out = (t + 2 * pad - k) / stride + 1;
            let mut col = [0.0; 256];
            let mut y = [0.0; 64];
            conv1d(
                &x,
                cin,
                t,
                &Weights::F32(&w[..cout * cin * k]),
                Some(&b),
                k,
                stride,
                pad,
                &mut col,
                &mut y[..cout * t_out],
            );
            for o in 0..cout {
                for j in 0..t_out {
                    let mut acc = b[o] as f64;
                    for i in 0..cin {
                        for kk in 0..k {
                            let p = (j * stride + kk) as isize - pad as isize;
                            if p >= 0 && (p as usize) < t {
                                acc += (w[(o * cin + i) * k + kk] * x[i * t + p as usize]) as f64;
                            }
                        }
                    }
                    assert!(
                        (y[o * t_out + j] as f64 - acc).abs() < 1e-5,
                        "k{k} s{stride}"
                    );
                }
            }
        }
    }

    #[test]
    fn conv_transpose_matches_definition() {
        let (cin, t, cout) = (2usize, 4usize, 3usize);
        let x: [f32; 8] = core::array::from_fn(|i| i as f32 * 0.5 - 1.0);
        let w: [f32; 24] = core::array::from_fn(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1);
        let b = [0.1, 0.2, 0.3];
        let mut y = [0.0; 24];
        conv_transpose1d_k4s2p1(&x, cin, t, &Weights::F32(&w), &b, &mut y);
        for o in 0..cout {
            for j in 0..2 * t {
                let mut acc = b[o] as f64;
                for i in 0..cin {
                    for n in 0..t {
                        for kk in 0..4 {
                            if 2 * n + kk == j + 1 {
                                acc += (x[i * t + n] * w[(i * cout + o) * 4 + kk]) as f64;
                            }
                        }
                    }
                }
                assert!((y[o * 2 * t + j] as f64 - acc).abs() < 1e-6);
            }
        }
    }
}
