//! The frame resize of LeRobot's `resize_shape`: torchvision `Resize((h, w))` on a float
//! tensor, which is `interpolate(mode="bilinear", align_corners=False, antialias=True)`. Each
//! axis is a separable filter (width first, then height; an axis whose size does not change is
//! skipped): output index `i` of an axis of `n_in → n_out` reads the inputs around
//! `center = s·(i + ½)`, `s = n_in / n_out`, weighted by the triangle filter
//! `max(0, 1 − |x|)` at `x = (j + lo − center + ½) / max(s, 1)` over a support of `max(s, 1)`
//! either side, the weights divided by their sum. Weights and sums are f32, in torch's order;
//! each tap is a separate multiply and add (torch's AVX2 and AVX-512 builds fuse them, so a
//! value can differ from torch's by an ulp or two: measured ≤ 3.6e-7 on random data, far inside
//! the encoder's golden bounds).
#![forbid(unsafe_code)]

use crate::config::MAX_RESIZE_TAPS;

/// The filter of output index `i` of an axis resized from `n_in` to `n_out`: the first input
/// index and the number of taps; their weights are `w[..count]`. `n_in ≤ 16·n_out` (the config
/// check) keeps the count within [`MAX_RESIZE_TAPS`]; more taps than that are cut off (never
/// reached for a validated config).
pub fn taps(n_in: usize, n_out: usize, i: usize, w: &mut [f32; MAX_RESIZE_TAPS]) -> (usize, usize) {
    let scale = n_in as f32 / n_out as f32;
    let (support, inv) = if scale >= 1.0 {
        (scale, 1.0 / scale)
    } else {
        (1.0, 1.0)
    };
    let center = scale * (i as f32 + 0.5);
    // C++ static_cast<int64_t>: truncation toward zero, then clamped to the axis
    let lo = ((center - support + 0.5) as i64).max(0) as usize;
    let hi = ((center + support + 0.5) as i64).clamp(0, n_in as i64) as usize;
    let count = hi.saturating_sub(lo).min(MAX_RESIZE_TAPS);
    let mut total = 0.0f32;
    for (j, wj) in w[..count].iter_mut().enumerate() {
        let x = (j as f32 + lo as f32 - center + 0.5) * inv;
        let ax = if x < 0.0 { -x } else { x };
        *wj = if ax < 1.0 { 1.0 - ax } else { 0.0 };
        total += *wj;
    }
    if total != 0.0 {
        for wj in &mut w[..count] {
            *wj /= total;
        }
    }
    (lo, count)
}

/// Σ_j src(j)·w_j over the taps `w`, in order, the first term a plain product.
#[inline]
pub fn apply(w: &[f32], mut src: impl FnMut(usize) -> f32) -> f32 {
    let mut acc = 0.0f32;
    for (j, &wj) in w.iter().enumerate() {
        acc = if j == 0 {
            src(0) * wj
        } else {
            acc + src(j) * wj
        };
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscale_by_two_averages_pairs_with_the_triangle() {
        // 8 → 4: s = 2, support 2, centre 2i + 1: taps lo = 2i − 1 .. 2i + 3 with weights
        // (1 − |x|/2) at x = −1, 0, 1, 2 − … → (0.25, 0.75, 0.75, 0.25)/2 inside the axis
        let mut w = [0.0; MAX_RESIZE_TAPS];
        let (lo, n) = taps(8, 4, 1, &mut w);
        assert_eq!((lo, n), (1, 4));
        assert_eq!(&w[..4], &[0.125, 0.375, 0.375, 0.125]);
        // at the border the filter is cut and renormalised
        let (lo, n) = taps(8, 4, 0, &mut w);
        assert_eq!((lo, n), (0, 3));
        let s: f32 = w[..3].iter().sum();
        assert!((s - 1.0).abs() < 1e-6 && w[0] == w[1] && w[2] < w[1]);
    }

    #[test]
    fn same_size_is_the_identity_and_upscale_interpolates() {
        let mut w = [0.0; MAX_RESIZE_TAPS];
        for i in 0..5 {
            let (lo, n) = taps(5, 5, i, &mut w);
            let v = apply(&w[..n], |j| (lo + j) as f32 * 10.0);
            assert_eq!(v, i as f32 * 10.0);
        }
        // 2 → 4: centres 0.25, 0.75, 1.25, 1.75 → inputs at 0, 0, 0.25·x0 + 0.75·x1 …
        let src = [0.0f32, 4.0];
        let got: [f32; 4] = core::array::from_fn(|i| {
            let (lo, n) = taps(2, 4, i, &mut w);
            apply(&w[..n], |j| src[lo + j])
        });
        assert_eq!(got, [0.0, 1.0, 3.0, 4.0]);
    }

    #[test]
    fn taps_stay_within_the_bound_at_the_largest_factor() {
        let mut w = [0.0; MAX_RESIZE_TAPS];
        for (n_in, n_out) in [(1024, 64), (1000, 63), (17, 2), (16, 1)] {
            for i in 0..n_out {
                let (lo, n) = taps(n_in, n_out, i, &mut w);
                assert!(n < MAX_RESIZE_TAPS && lo + n <= n_in, "{n_in}->{n_out} {i}");
                let s: f32 = w[..n].iter().sum();
                assert!((s - 1.0).abs() < 1e-5);
            }
        }
    }
}
