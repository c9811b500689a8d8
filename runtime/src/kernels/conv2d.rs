//! 2-D convolution (direct), for the ResNet18 trunk: 7×7/2, 3×3/1, 3×3/2, 1×1/2 and the 1×1
//! keypoint conv.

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

/// Range of output indices o in 0..n_out whose input index o·s + kk − p lies in 0..n_in.
#[inline]
fn valid_range(n_out: usize, n_in: usize, kk: usize, s: usize, p: usize) -> (usize, usize) {
    // o·s + kk ≥ p  ⇔  o ≥ ceil((p − kk)/s)
    let lo = if kk >= p { 0 } else { (p - kk).div_ceil(s) };
    // o·s + kk − p ≤ n_in − 1  ⇔  o ≤ (n_in − 1 + p − kk)/s
    let hi = if n_in + p < kk + 1 {
        0
    } else {
        ((n_in - 1 + p - kk) / s + 1).min(n_out)
    };
    (lo.min(hi), hi)
}

/// y = conv2d(x, w) + b. `x` is (cin, h, w), `wt` is (cout, cin, k, k) in any stored type,
/// `b` has cout entries, `y` is (cout, ho, wo).
pub fn conv2d(x: &[f32], s: Conv2dShape, wt: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    match *wt {
        Weights::F32(w) => conv2d_with(x, s, w.len(), |i| w[i], b, y),
        Weights::F16(w) => {
            conv2d_with(x, s, w.len(), |i| half::f16::from_bits(w[i]).to_f32(), b, y)
        }
        Weights::I8 { q, scale, inner } => conv2d_with(
            x,
            s,
            q.len(),
            |i| q[i] as f32 * scale[(i / inner) % scale.len()],
            b,
            y,
        ),
    }
}

#[inline(always)]
fn conv2d_with(
    x: &[f32],
    s: Conv2dShape,
    wlen: usize,
    wt: impl Fn(usize) -> f32,
    b: Option<&[f32]>,
    y: &mut [f32],
) {
    let (ho, wo) = s.out_hw();
    let (h, w, k) = (s.h, s.w, s.k);
    debug_assert_eq!(x.len(), s.cin * h * w);
    debug_assert_eq!(wlen, s.cout * s.cin * k * k);
    debug_assert_eq!(y.len(), s.cout * ho * wo);
    for o in 0..s.cout {
        let yp = &mut y[o * ho * wo..(o + 1) * ho * wo];
        yp.fill(b.map_or(0.0, |b| b[o]));
        for ci in 0..s.cin {
            let xp = &x[ci * h * w..(ci + 1) * h * w];
            let wbase = (o * s.cin + ci) * k * k;
            for ky in 0..k {
                let (oy0, oy1) = valid_range(ho, h, ky, s.stride, s.pad);
                for kx in 0..k {
                    let wv = wt(wbase + ky * k + kx);
                    let (ox0, ox1) = valid_range(wo, w, kx, s.stride, s.pad);
                    if ox0 >= ox1 {
                        continue;
                    }
                    for oy in oy0..oy1 {
                        let iy = oy * s.stride + ky - s.pad;
                        let xrow = &xp[iy * w..(iy + 1) * w];
                        let yrow = &mut yp[oy * wo + ox0..oy * wo + ox1];
                        if s.stride == 1 {
                            let ix0 = ox0 + kx - s.pad;
                            for (yv, xv) in yrow.iter_mut().zip(&xrow[ix0..ix0 + (ox1 - ox0)]) {
                                *yv += wv * xv;
                            }
                        } else {
                            for (j, yv) in yrow.iter_mut().enumerate() {
                                *yv += wv * xrow[(ox0 + j) * s.stride + kx - s.pad];
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Textbook reference.
    fn naive(x: &[f32], s: Conv2dShape, wt: &[f32], b: Option<&[f32]>) -> [f32; 512] {
        let (ho, wo) = s.out_hw();
        let mut y = [0.0f32; 512];
        for o in 0..s.cout {
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = b.map_or(0.0, |b| b[o]) as f64;
                    for ci in 0..s.cin {
                        for ky in 0..s.k {
                            for kx in 0..s.k {
                                let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                                let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                                if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize {
                                    continue;
                                }
                                acc += wt[((o * s.cin + ci) * s.k + ky) * s.k + kx] as f64
                                    * x[(ci * s.h + iy as usize) * s.w + ix as usize] as f64;
                            }
                        }
                    }
                    y[(o * ho + oy) * wo + ox] = acc as f32;
                }
            }
        }
        y
    }

    #[test]
    fn matches_naive_for_trunk_shapes() {
        let x: [f32; 2 * 9 * 11] = core::array::from_fn(|i| ((i * 37 % 17) as f32 - 8.0) * 0.1);
        let wt: [f32; 3 * 2 * 49] = core::array::from_fn(|i| ((i * 13 % 11) as f32 - 5.0) * 0.05);
        let b = [0.1, -0.2, 0.3];
        for (k, stride, pad) in [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0), (1, 1, 0)] {
            let s = Conv2dShape {
                cin: 2,
                h: 9,
                w: 11,
                cout: 3,
                k,
                stride,
                pad,
            };
            let n = s.out_len();
            let mut y = [0.0f32; 512];
            conv2d(
                &x,
                s,
                &Weights::F32(&wt[..3 * 2 * k * k]),
                Some(&b),
                &mut y[..n],
            );
            let want = naive(&x, s, &wt[..3 * 2 * k * k], Some(&b));
            for i in 0..n {
                assert!(
                    (y[i] - want[i]).abs() < 1e-5,
                    "k{k} s{stride} p{pad} at {i}: {} vs {}",
                    y[i],
                    want[i]
                );
            }
        }
    }
}
