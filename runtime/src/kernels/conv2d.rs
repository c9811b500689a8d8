//! 2-D convolution (direct), for the ResNet18 trunk: 7×7/2, 3×3/1, 3×3/2, 1×1/2 and the 1×1
//! keypoint conv.

use super::dispatch::{run, run_padded, run_padded_scratch};
use super::gemm::{Call, Geom, Out};
use super::padded::{pad_into, PGeom};
use crate::layout::{conv2d_scratch_len, gathers, handles, padded_len, Conv2dShape, LANES};
use crate::layout::{winograd_rows_in, winograd_tiles, TAIL, WINOGRAD_POINTS};
use crate::weights::Weights;

/// y = conv2d(x, w) + b. `x` is (cin, h, w), `wt` is the packed (cout, cin, k, k) weight in any
/// stored type, `b` has cout entries, `y` is (cout, ho, wo). One [`super::gemm`] call.
pub fn conv2d(x: &[f32], s: Conv2dShape, wt: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    debug_assert_eq!(x.len(), s.cin * s.h * s.w);
    debug_assert_eq!(wt.len(), s.cout.div_ceil(LANES) * LANES * s.cin * s.k * s.k);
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
    run(
        &Call {
            x,
            g,
            w: *wt,
            wbase: 0,
            panel_stride: g.reduce() * LANES,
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

/// y = conv2d(x, w) + b for a shape [`handles`] accepts, through `scratch` (at least
/// [`conv2d_scratch_len`] elements; its contents on entry do not matter, and on return it holds
/// the padded input, quantised where i8 weights ran the integer tiles). Same result as
/// [`conv2d`] up to f32 summation order (the same order, in fact: ci, ky, kx).
pub fn conv2d_padded(
    x: &[f32],
    s: Conv2dShape,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    scratch: &mut [f32],
    y: &mut [f32],
) {
    assert!(handles(&s), "conv2d_padded: unsupported shape");
    let (ho, wo) = s.out_hw();
    let xp = &mut scratch[..conv2d_scratch_len(&s)];
    let x = &x[..s.cin * s.h * s.w];
    if gathers(&s) {
        // every other row and column: a dense (cin, ho, wo) map
        for c in 0..s.cin {
            for oy in 0..ho {
                let src = &x[(c * s.h + 2 * oy) * s.w..];
                let dst = &mut xp[(c * ho + oy) * wo..(c * ho + oy + 1) * wo];
                for (ox, d) in dst.iter_mut().enumerate() {
                    *d = src[2 * ox];
                }
            }
        }
        xp[s.cin * ho * wo..].fill(0.0);
        let g = PGeom::image(s.cin, ho, wo, 0, 1, 1, ho, wo, s.cout);
        return run_padded_scratch(xp, &[g], wt, b, y);
    }
    pad_into(x, s.cin, s.h, s.w, s.pad, s.pad, xp);
    let g = PGeom::image(s.cin, s.h, s.w, s.pad, s.k, s.stride, ho, wo, s.cout);
    run_padded_scratch(
        &mut xp[..padded_len(s.cin, s.h, s.w, s.pad)],
        &[g],
        wt,
        b,
        y,
    )
}

/// [`conv2d_padded`] on an input that is already padded: `xp` holds (cin, h + 2·pad,
/// w + 2·pad) with a zero border and at least [`TAIL`] zeros after it (the encoder writes the
/// stem's input this way).
pub fn conv2d_prepadded(
    xp: &[f32],
    s: Conv2dShape,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    y: &mut [f32],
) {
    assert!(
        handles(&s) && !gathers(&s),
        "conv2d_prepadded: unsupported shape"
    );
    let (ho, wo) = s.out_hw();
    let g = PGeom::image(s.cin, s.h, s.w, s.pad, s.k, s.stride, ho, wo, s.cout);
    run_padded(&xp[..padded_len(s.cin, s.h, s.w, s.pad)], &g, wt, b, y)
}

/// y = conv2d(x, w) + b for a 3×3 stride-1 pad-1 conv through Winograd F(4×4, 3×3)
/// ([`super::winograd`]): `x` is (cin, h, w), `u` the packed (36·cout, cin) transformed
/// weight, `y` is (cout, h, w), `scratch` at least [`crate::layout::winograd_scratch_len`] elements for one row
/// of tiles (its contents on entry do not matter): it runs as many rows of tiles at a time as
/// the scratch holds (the result does not depend on how many). cout must be a multiple of 16.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_winograd(
    x: &[f32],
    (cin, h, w): (usize, usize, usize),
    u: &Weights<'_>,
    cout: usize,
    b: Option<&[f32]>,
    scratch: &mut [f32],
    y: &mut [f32],
) {
    use super::dispatch::{winograd_products, winograd_transform};
    use super::winograd::{eligible, scratch_parts, Rows, Transform};
    assert!(eligible(3, 1, 1, cout), "conv3x3_winograd: cout");
    assert_eq!(
        u.len(),
        WINOGRAD_POINTS * cout * cin,
        "conv3x3_winograd: weights"
    );
    let (tw, th) = (winograd_tiles(w), winograd_tiles(h));
    let block = winograd_rows_in(cin, cout, h, w, scratch.len());
    assert!(block > 0, "conv3x3_winograd: scratch");
    let (x, y) = (&x[..cin * h * w], &mut y[..cout * h * w]);
    let dims = (cin, cout, h, w);
    let mut first = 0;
    while first < th {
        let rows = Rows {
            first,
            n: block.min(th - first),
        };
        let nt = rows.n * tw;
        let (vlen, mlen) = scratch_parts(cin, cout, nt);
        let (v, m) = scratch.split_at_mut(vlen);
        v[vlen - TAIL..].fill(0.0);
        winograd_transform(Transform::Input { x, rows }, dims, &mut v[..vlen - TAIL]);
        products(v, u, (cin, cout, nt), &mut m[..mlen]);
        winograd_transform(
            Transform::Output {
                m: &m[..mlen],
                rows,
                bias: b,
            },
            dims,
            y,
        );
        first += rows.n;
    }

    /// The 36 products, split by points over the threads (`std`) where they are large enough.
    fn products(v: &[f32], u: &Weights<'_>, d: (usize, usize, usize), m: &mut [f32]) {
        winograd_products(v, u, d, m)
    }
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
