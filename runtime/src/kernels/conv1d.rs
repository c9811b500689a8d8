//! 1-D convolutions for the UNet: Conv1d (any k, stride 1 or 2, "same" padding or 1) and
//! ConvTranspose1d(k 4, s 2, p 1), each one (or two) calls of the [`gemm`] micro-kernel on
//! packed weights; no scratch.

use super::gemm::{self, Call, Geom, Out, LANES};
use crate::weights::Weights;

/// Elements of the im2col scratch the former conv1d needed (none is needed now; kept for the
/// arena plan until it drops the buffer).
pub const fn conv1d_scratch(cin: usize, k: usize, t_out: usize) -> usize {
    cin * k * t_out
}

/// y = conv1d(x, w) + b with x (cin, t), w the packed (cout, cin, k) weight, y (cout, t_out),
/// t_out = ⌊(t + 2p − k)/s⌋ + 1.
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
    y: &mut [f32],
) {
    let t_out = (t + 2 * pad - k) / stride + 1;
    let cout = y.len() / t_out;
    debug_assert_eq!(x.len(), cin * t);
    debug_assert_eq!(w.len(), cout.div_ceil(LANES) * LANES * cin * k);
    debug_assert_eq!(y.len(), cout * t_out);
    let g = Geom {
        cin,
        h: 1,
        w: t,
        kh: 1,
        kw: k,
        stride,
        pad_h: 0,
        pad_w: pad,
        ho: 1,
        wo: t_out,
    };
    gemm::run(
        &Call {
            x,
            g,
            w: *w,
            wbase: 0,
            panel_stride: cin * k * LANES,
            cout,
            bias: b,
            out: Out {
                off: 0,
                cstride: t_out,
                step: 1,
            },
        },
        y,
    );
}

/// ConvTranspose1d(c_in → c_out, kernel 4, stride 2, padding 1): y (c_out, 2t),
/// y[o, j] = b[o] + Σ_i Σ_κ x[i, n]·W[i, o, κ] over j = 2n − 1 + κ. `w` is the (c_in, c_out, 4)
/// weight packed as two k = 2 convolutions (see [`crate::weights::packed_index`]): even outputs
/// y[2m] read x[m−1], x[m] (padding 1), odd outputs y[2m+1] read x[m], x[m+1] (padding 0, the
/// last tap past the end is zero).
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
    debug_assert_eq!(w.len(), cout.div_ceil(LANES) * LANES * cin * 4);
    debug_assert_eq!(y.len(), cout * to);
    for phase in 0..2 {
        let g = Geom {
            cin,
            h: 1,
            w: t,
            kh: 1,
            kw: 2,
            stride: 1,
            pad_h: 0,
            pad_w: 1 - phase,
            ho: 1,
            wo: t,
        };
        gemm::run(
            &Call {
                x,
                g,
                w: *w,
                wbase: phase * cin * 2 * LANES,
                panel_stride: cin * 4 * LANES,
                cout,
                bias: Some(b),
                out: Out {
                    off: phase,
                    cstride: to,
                    step: 2,
                },
            },
            y,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::each_variant;
    use std::vec::Vec;

    #[test]
    fn conv1d_every_path_and_type_matches_naive() {
        for (cin, t, cout) in [
            (3usize, 8usize, 4usize),
            (7, 16, 33),
            (2, 5, 16),
            (9, 1, 17),
            (4, 40, 3),
        ] {
            let x: Vec<f32> = (0..cin * t)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..cout).map(|i| i as f32 * 0.25 - 0.5).collect();
            for (k, stride, pad) in [(5, 1, 2), (3, 1, 1), (3, 2, 1), (1, 1, 0)] {
                if t + 2 * pad < k {
                    continue;
                }
                let t_out = (t + 2 * pad - k) / stride + 1;
                let w: Vec<f32> = (0..cout * cin * k)
                    .map(|i| ((i * 5 % 9) as f32 - 4.0) * 0.1)
                    .collect();
                let what = std::format!("conv1d cin {cin} t {t} cout {cout} k{k} s{stride} p{pad}");
                each_variant(&what, &w, &[cout, cin, k], 0, |wv, wl| {
                    let mut y = std::vec![0.0; cout * t_out];
                    conv1d(&x, cin, t, wv, Some(&b), k, stride, pad, &mut y);
                    let mut want = std::vec![0.0; cout * t_out];
                    for o in 0..cout {
                        for j in 0..t_out {
                            let mut acc = b[o] as f64;
                            for i in 0..cin {
                                for kk in 0..k {
                                    let p = (j * stride + kk) as isize - pad as isize;
                                    if p >= 0 && (p as usize) < t {
                                        acc += wl[(o * cin + i) * k + kk] as f64
                                            * x[i * t + p as usize] as f64;
                                    }
                                }
                            }
                            want[o * t_out + j] = acc as f32;
                        }
                    }
                    (y, want)
                });
            }
        }
    }

    #[test]
    fn conv_transpose_every_path_and_type_matches_definition() {
        for (cin, t, cout) in [
            (2usize, 4usize, 3usize),
            (5, 16, 33),
            (16, 1, 16),
            (3, 7, 20),
        ] {
            let x: Vec<f32> = (0..cin * t).map(|i| i as f32 * 0.05 - 1.0).collect();
            let w: Vec<f32> = (0..cin * cout * 4)
                .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..cout).map(|i| 0.1 * i as f32).collect();
            let what = std::format!("convT cin {cin} t {t} cout {cout}");
            each_variant(&what, &w, &[cin, cout, 4], 1, |wv, wl| {
                let mut y = std::vec![0.0; cout * 2 * t];
                conv_transpose1d_k4s2p1(&x, cin, t, wv, &b, &mut y);
                let mut want = std::vec![0.0; cout * 2 * t];
                for o in 0..cout {
                    for j in 0..2 * t {
                        let mut acc = b[o] as f64;
                        for i in 0..cin {
                            for n in 0..t {
                                for kk in 0..4 {
                                    if 2 * n + kk == j + 1 {
                                        acc += (x[i * t + n] * wl[(i * cout + o) * 4 + kk]) as f64;
                                    }
                                }
                            }
                        }
                        want[o * 2 * t + j] = acc as f32;
                    }
                }
                (y, want)
            });
        }
    }
}
