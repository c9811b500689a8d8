//! Max pooling.

/// max as torch's max_pool2d takes it: NaN propagates, and among equal values the first in
/// scan order is kept.
#[inline(always)]
fn mx(m: f32, v: f32) -> f32 {
    if v > m || v.is_nan() {
        v
    } else {
        m
    }
}

/// The 3×3 window of output (oy, ox), clipped to the plane (padding counts as −∞).
#[inline(always)]
fn window(xp: &[f32], h: usize, w: usize, oy: usize, ox: usize) -> f32 {
    let (y0, y1) = ((2 * oy).saturating_sub(1), (2 * oy + 1).min(h - 1));
    let (x0, x1) = ((2 * ox).saturating_sub(1), (2 * ox + 1).min(w - 1));
    let mut m = f32::NEG_INFINITY;
    for iy in y0..=y1 {
        for ix in x0..=x1 {
            m = mx(m, xp[iy * w + ix]);
        }
    }
    m
}

/// MaxPool2d(kernel 3, stride 2, padding 1) over (C, H, W); padding counts as −∞.
/// `y` is (C, Ho, Wo) with Ho = ⌊(H − 1)/2⌋ + 1. Windows inside the plane (all but the first
/// row and column, for even sides) take the unrolled path, the others the clipped one; both
/// visit the 9 values in the same order.
pub fn max_pool2d_3x3s2p1(x: &[f32], c: usize, h: usize, w: usize, y: &mut [f32]) {
    let ho = (h - 1) / 2 + 1;
    let wo = (w - 1) / 2 + 1;
    debug_assert_eq!(x.len(), c * h * w);
    debug_assert_eq!(y.len(), c * ho * wo);
    // interior columns: 1 ≤ ox and 2·ox + 1 ≤ w − 1
    let ox_end = if w >= 2 { ((w - 2) / 2 + 1).min(wo) } else { 1 }.max(1);
    for ch in 0..c {
        let xp = &x[ch * h * w..(ch + 1) * h * w];
        let yp = &mut y[ch * ho * wo..(ch + 1) * ho * wo];
        for oy in 0..ho {
            let yr = &mut yp[oy * wo..(oy + 1) * wo];
            if oy == 0 || 2 * oy + 1 >= h {
                for (ox, v) in yr.iter_mut().enumerate() {
                    *v = window(xp, h, w, oy, ox);
                }
                continue;
            }
            let r0 = &xp[(2 * oy - 1) * w..(2 * oy) * w];
            let r1 = &xp[(2 * oy) * w..(2 * oy + 1) * w];
            let r2 = &xp[(2 * oy + 1) * w..(2 * oy + 2) * w];
            yr[0] = window(xp, h, w, oy, 0);
            for (ox, v) in yr.iter_mut().enumerate().take(ox_end).skip(1) {
                let c0 = 2 * ox - 1;
                let (a, b, d) = (&r0[c0..c0 + 3], &r1[c0..c0 + 3], &r2[c0..c0 + 3]);
                let mut m = f32::NEG_INFINITY;
                for row in [a, b, d] {
                    m = mx(m, row[0]);
                    m = mx(m, row[1]);
                    m = mx(m, row[2]);
                }
                *v = m;
            }
            for (ox, v) in yr.iter_mut().enumerate().skip(ox_end) {
                *v = window(xp, h, w, oy, ox);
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

    #[test]
    fn every_size_matches_the_clipped_window_bit_for_bit() {
        // odd and even sides, a NaN, signed zeros and ties
        for (c, h, w) in [
            (2, 1, 1),
            (1, 2, 3),
            (3, 5, 4),
            (2, 42, 42),
            (1, 7, 9),
            (2, 6, 11),
        ] {
            let x: std::vec::Vec<f32> = (0..c * h * w)
                .map(|i| match i % 23 {
                    5 => f32::NAN,
                    7 => -0.0,
                    8 => 0.0,
                    _ => ((i * 37 % 19) as f32 - 9.0) * 0.5,
                })
                .collect();
            let (ho, wo) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
            let mut y = std::vec![0.0f32; c * ho * wo];
            max_pool2d_3x3s2p1(&x, c, h, w, &mut y);
            for ch in 0..c {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let want = window(&x[ch * h * w..(ch + 1) * h * w], h, w, oy, ox);
                        let got = y[(ch * ho + oy) * wo + ox];
                        assert_eq!(
                            got.to_bits(),
                            want.to_bits(),
                            "{c}×{h}×{w} ({ch},{oy},{ox})"
                        );
                    }
                }
            }
        }
    }
}
