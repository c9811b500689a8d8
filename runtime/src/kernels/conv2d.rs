//! 2-D convolution (direct), for the ResNet18 trunk: 7×7/2, 3×3/1, 3×3/2, 1×1/2 and the 1×1
//! keypoint conv.

use super::gemm::{self, Call, Geom, Out};
use crate::weights::Weights;

/// Shape of a conv2d call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dShape {
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Square kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub pad: usize,
}

impl Conv2dShape {
    /// Output (height, width).
    pub const fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }
    /// Output elements.
    pub const fn out_len(&self) -> usize {
        let (a, b) = self.out_hw();
        self.cout * a * b
    }
}

/// y = conv2d(x, w) + b. `x` is (cin, h, w), `wt` is the packed (cout, cin, k, k) weight in any
/// stored type, `b` has cout entries, `y` is (cout, ho, wo). One [`gemm`] call.
pub fn conv2d(x: &[f32], s: Conv2dShape, wt: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    debug_assert_eq!(x.len(), s.cin * s.h * s.w);
    debug_assert_eq!(
        wt.len(),
        s.cout.div_ceil(gemm::LANES) * gemm::LANES * s.cin * s.k * s.k
    );
    debug_assert_eq!(y.len(), s.cout * ho * wo);
    let g = Geom {
        cin: s.cin,
        h: s.h,
        w: s.w,
        kh: s.k,
        kw: s.k,
        stride: s.stride,
        pad_h: s.pad,
        pad_w: s.pad,
        ho,
        wo,
    };
    gemm::run(
        &Call {
            x,
            g,
            w: *wt,
            wbase: 0,
            panel_stride: g.reduce() * gemm::LANES,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::{each_variant, naive_conv2d, test_input, test_weights};

    #[test]
    fn every_path_and_type_matches_naive_for_trunk_shapes() {
        // odd sizes, cout not a multiple of 16, every kernel/stride of the trunk
        for (cin, h, w, cout) in [
            (3, 9, 11, 3),
            (5, 13, 7, 21),
            (2, 20, 23, 16),
            (4, 3, 3, 33),
        ] {
            for (k, stride, pad) in [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0), (1, 1, 0)] {
                let s = Conv2dShape {
                    cin,
                    h,
                    w,
                    cout,
                    k,
                    stride,
                    pad,
                };
                let x = test_input(cin * h * w);
                let wt = test_weights(cout * cin * k * k);
                let b: std::vec::Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
                let what = std::format!("conv2d {s:?}");
                each_variant(&what, &wt, &[cout, cin, k, k], 0, |wv, wl| {
                    let mut y = std::vec![0.0f32; s.out_len()];
                    conv2d(&x, s, wv, Some(&b), &mut y);
                    (y, naive_conv2d(&x, s, wl, Some(&b)))
                });
            }
        }
    }
}
