//! Max pooling.

/// MaxPool2d(kernel 3, stride 2, padding 1) over (C, H, W); padding counts as −∞.
/// `y` is (C, Ho, Wo) with Ho = ⌊(H − 1)/2⌋ + 1.
pub fn max_pool2d_3x3s2p1(x: &[f32], c: usize, h: usize, w: usize, y: &mut [f32]) {
    let ho = (h - 1) / 2 + 1;
    let wo = (w - 1) / 2 + 1;
    debug_assert_eq!(x.len(), c * h * w);
    debug_assert_eq!(y.len(), c * ho * wo);
    for ch in 0..c {
        let xp = &x[ch * h * w..(ch + 1) * h * w];
        let yp = &mut y[ch * ho * wo..(ch + 1) * ho * wo];
        for oy in 0..ho {
            let y0 = (2 * oy).saturating_sub(1);
            let y1 = (2 * oy + 1).min(h - 1);
            for ox in 0..wo {
                let x0 = (2 * ox).saturating_sub(1);
                let x1 = (2 * ox + 1).min(w - 1);
                let mut m = f32::NEG_INFINITY;
                for iy in y0..=y1 {
                    for ix in x0..=x1 {
                        let v = xp[iy * w + ix];
                        // NaN propagates, as torch's max_pool2d does.
                        if v > m || v.is_nan() {
                            m = v;
                        }
                    }
                }
                yp[oy * wo + ox] = m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn pool_4x4() {
        let x: [f32; 16] = core::array::from_fn(|i| i as f32);
        let mut y = [0.0; 4];
        max_pool2d_3x3s2p1(&x, 1, 4, 4, &mut y);
        assert_eq!(y, [5.0, 7.0, 13.0, 15.0]);
    }
}
