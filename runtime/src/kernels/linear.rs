//! Fully connected layers: a [`super::gemm`] call with one output position (its matrix-vector path).

use super::dispatch::run;
use super::gemm::{Call, Geom, Out};
use crate::layout::LANES;
use crate::weights::Weights;

/// y = W·x + b. `w` is the packed (out, inp) weight (output channels on axis 0), `b` has `out`
/// entries, `y` has `out` entries.
pub fn linear(x: &[f32], w: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    debug_assert_eq!(w.len(), y.len().div_ceil(LANES) * LANES * x.len());
    let g = Geom {
        cin: x.len(),
        h: 1,
        w: 1,
        kh: 1,
        kw: 1,
        stride: 1,
        pad_h: 0,
        pad_w: 0,
        ho: 1,
        wo: 1,
    };
    run(
        &Call {
            x,
            g,
            w: *w,
            wbase: 0,
            panel_stride: x.len() * LANES,
            cout: y.len(),
            bias: b,
            out: Out {
                off: 0,
                cstride: 1,
                step: 1,
            },
        },
        y,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::each_variant;
    use std::vec::Vec;

    #[test]
    fn linear_every_path_and_type() {
        for (inp, out) in [
            (3usize, 2usize),
            (1, 1),
            (17, 16),
            (130, 33),
            (64, 64),
            // short last panel groups (5 and 7 panels), odd input length
            (260, 80),
            (7, 100),
            (2, 129),
        ] {
            let x: Vec<f32> = (0..inp).map(|i| (i as f32 * 0.37).sin()).collect();
            let w: Vec<f32> = (0..inp * out).map(|i| (i as f32 * 0.11).cos()).collect();
            let b: Vec<f32> = (0..out).map(|i| i as f32 * 0.5).collect();
            each_variant(
                &std::format!("linear {inp}→{out}"),
                &w,
                &[out, inp],
                0,
                |wv, wl| {
                    let mut y = std::vec![0.0; out];
                    linear(&x, wv, Some(&b), &mut y);
                    let want = (0..out)
                        .map(|o| {
                            (b[o] as f64
                                + (0..inp)
                                    .map(|i| wl[o * inp + i] as f64 * x[i] as f64)
                                    .sum::<f64>()) as f32
                        })
                        .collect();
                    (y, want)
                },
            );
        }
    }
}
