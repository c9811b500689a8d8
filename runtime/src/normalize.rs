//! LeRobot 0.4+ normalisation (`NormalizerProcessorStep`, float32, in this operation order):
//! - MEAN_STD: x' = (x − mean)/(std + eps); inverse y = x·std + mean.
//! - MIN_MAX: x' = (2·(x − min))/d − 1, d = max − min, or eps where d == 0; inverse
//!   y = ((x + 1)/2)·d + min.
//! - QUANTILES: x' = (2·(x − q01))/d − 1, d = q99 − q01, or eps where d == 0; inverse
//!   y = ((x + 1)·d)/2 + q01.
//! - QUANTILE10: as QUANTILES with q10/q90.
//! - IDENTITY: unchanged.
#![forbid(unsafe_code)]

use crate::config::Norm;

/// Normalises element `i` (per-channel index for images) of a feature.
#[inline]
pub fn normalize(n: &Norm, i: usize, x: f32) -> f32 {
    match n {
        Norm::Identity => x,
        Norm::MeanStd { mean, std, eps } => (x - mean[i]) / (std[i] + eps),
        Norm::MinMax { min, max, eps } => {
            let d = max[i] - min[i];
            let d = if d == 0.0 { *eps } else { d };
            (2.0 * (x - min[i])) / d - 1.0
        }
        Norm::Quantiles {
            q01: lo,
            q99: hi,
            eps,
        }
        | Norm::Quantile10 {
            q10: lo,
            q90: hi,
            eps,
        } => {
            let d = span(lo[i], hi[i], *eps);
            (2.0 * (x - lo[i])) / d - 1.0
        }
    }
}

/// The denominator of the range modes: hi − lo, or eps where that is 0 (LeRobot's
/// `torch.where(denom == 0, eps, denom)`).
#[inline]
fn span(lo: f32, hi: f32, eps: f32) -> f32 {
    let d = hi - lo;
    if d == 0.0 {
        eps
    } else {
        d
    }
}

/// Inverse of [`normalize`].
#[inline]
pub fn unnormalize(n: &Norm, i: usize, x: f32) -> f32 {
    match n {
        Norm::Identity => x,
        Norm::MeanStd { mean, std, .. } => x * std[i] + mean[i],
        Norm::MinMax { min, max, eps } => {
            let d = max[i] - min[i];
            let d = if d == 0.0 { *eps } else { d };
            ((x + 1.0) / 2.0) * d + min[i]
        }
        Norm::Quantiles {
            q01: lo,
            q99: hi,
            eps,
        }
        | Norm::Quantile10 {
            q10: lo,
            q90: hi,
            eps,
        } => ((x + 1.0) * span(lo[i], hi[i], *eps)) / 2.0 + lo[i],
    }
}

/// Normalises a vector feature into `out`.
pub fn normalize_vec(n: &Norm, x: &[f32], out: &mut [f32]) {
    for (i, (o, &v)) in out.iter_mut().zip(x).enumerate() {
        *o = normalize(n, i, v);
    }
}

/// Unnormalises a vector feature in place.
pub fn unnormalize_vec(n: &Norm, x: &mut [f32]) {
    for (i, v) in x.iter_mut().enumerate() {
        *v = unnormalize(n, i, *v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heapless::Vec;
    #[test]
    fn pusht_min_max_roundtrip() {
        let n = Norm::MinMax {
            min: Vec::from_slice(&[12.0, 25.0]).unwrap(),
            max: Vec::from_slice(&[511.0, 511.0]).unwrap(),
            eps: 1e-8,
        };
        assert_eq!(normalize(&n, 0, 12.0), -1.0);
        assert_eq!(normalize(&n, 1, 511.0), 1.0);
        assert_eq!(unnormalize(&n, 0, -1.0), 12.0);
        assert_eq!(unnormalize(&n, 1, 1.0), 511.0);
        let ms = Norm::MeanStd {
            mean: Vec::from_slice(&[0.5]).unwrap(),
            std: Vec::from_slice(&[0.5]).unwrap(),
            eps: 1e-8,
        };
        // 0.5 + 1e-8 rounds to 0.5 in f32, so this is exactly 2x − 1.
        assert_eq!(normalize(&ms, 0, 1.0), 1.0);
        assert_eq!(normalize(&ms, 0, 0.0), -1.0);
        let z = Norm::MinMax {
            min: Vec::from_slice(&[3.0]).unwrap(),
            max: Vec::from_slice(&[3.0]).unwrap(),
            eps: 1e-8,
        };
        assert_eq!(normalize(&z, 0, 3.0), -1.0);
    }

    // Printed by tests/reference/quantile_norm_reference.py (lerobot 0.6.1, torch 2.11.0+cu130,
    // numpy 2.2.6): LeRobot's NormalizerProcessorStep / UnnormalizerProcessorStep in float32,
    // eps 1e-8. With `--normalize-processor` pointing at lerobot 0.7.1's normalize_processor.py
    // it prints the same numbers.
    const QUANTILES_STATE: [f32; 12] = [
        -1.0,
        -0.14285713,
        -1.0,
        -0.0025706887,
        -1.1428572,
        50000000.0,
        1.0,
        1.0,
        -100000000.0,
        1.4164524,
        0.1428572,
        -1.0,
    ];
    const QUANTILES_IMAGE: [f32; 12] = [
        -1.1428572,
        -0.57142854,
        0.0044819117,
        1.1428571,
        -1.3333334,
        -0.6666666,
        0.005228877,
        1.3333333,
        -100000000.0,
        -50000000.0,
        392161.8,
        100000000.0,
    ];
    const QUANTILES_ACTION: [f32; 9] = [
        12.5, 0.5, 7.0, 316.40625, -2.125, 7.0, 620.3125, -3.875, 7.0,
    ];
    const QUANTILE10_STATE: [f32; 12] = [
        -1.1322216,
        -0.19999999,
        -1.0,
        0.023228168,
        -2.0666666,
        50000000.0,
        1.1846337,
        1.9333334,
        -100000000.0,
        1.6670637,
        0.33333337,
        -1.0,
    ];
    const QUANTILE10_IMAGE: [f32; 12] = [
        -1.2857143,
        -0.57142854,
        0.14845955,
        1.5714285,
        -1.8,
        -0.8,
        0.2078433,
        2.2,
        -100000000.0,
        -50000000.0,
        392161.8,
        100000000.0,
    ];
    const QUANTILE10_ACTION: [f32; 9] = [
        40.25, 0.375, 7.0, 302.59375, -1.03125, 7.0, 564.9375, -1.96875, 7.0,
    ];

    // The script's inputs (dimension / channel 2 has equal quantiles: LeRobot divides by eps).
    const STATE_X: [[f32; 3]; 4] = [
        [12.5, 0.0, 7.0],
        [255.0, -3.5, 7.25],
        [498.75, 4.0, 6.5],
        [600.0, 1.0, 7.0],
    ];
    const ACTION_X: [[f32; 3]; 3] = [[-1.0, 0.0, 1.0], [0.25, -0.75, 0.5], [1.5, -1.25, -0.125]];
    const IMG_X: [f32; 4] = [0.0, 0.25, 0.5019608, 1.0];

    fn v(x: &[f32]) -> Vec<f32, 32> {
        Vec::from_slice(x).unwrap()
    }

    /// Checks `n` against the reference: state normalised, action unnormalised, image per
    /// channel; bit for bit.
    fn check(n_vec: &Norm, n_img: &Norm, state: &[f32], image: &[f32], action: &[f32]) {
        let mut out = [0.0f32; 3];
        for (r, x) in STATE_X.iter().enumerate() {
            normalize_vec(n_vec, x, &mut out);
            for (i, o) in out.iter().enumerate() {
                assert_eq!(
                    o.to_bits(),
                    state[r * 3 + i].to_bits(),
                    "state row {r} dim {i}: {o}"
                );
            }
        }
        for (r, x) in ACTION_X.iter().enumerate() {
            let mut a = *x;
            unnormalize_vec(n_vec, &mut a);
            for (i, o) in a.iter().enumerate() {
                assert_eq!(
                    o.to_bits(),
                    action[r * 3 + i].to_bits(),
                    "action row {r} dim {i}: {o}"
                );
            }
        }
        for ch in 0..3 {
            for (k, &x) in IMG_X.iter().enumerate() {
                let o = normalize(n_img, ch, x);
                assert_eq!(
                    o.to_bits(),
                    image[ch * 4 + k].to_bits(),
                    "image ch {ch} px {k}: {o}"
                );
            }
        }
    }

    #[test]
    fn lerobot_quantile_reference() {
        let q = Norm::Quantiles {
            q01: v(&[12.5, -3.0, 7.0]),
            q99: v(&[498.75, 4.0, 7.0]),
            eps: 1e-8,
        };
        let qi = Norm::Quantiles {
            q01: v(&[0.0625, 0.125, 0.5]),
            q99: v(&[0.9375, 0.875, 0.5]),
            eps: 1e-8,
        };
        check(
            &q,
            &qi,
            &QUANTILES_STATE,
            &QUANTILES_IMAGE,
            &QUANTILES_ACTION,
        );
        let q10 = Norm::Quantile10 {
            q10: v(&[40.25, -1.5, 7.0]),
            q90: v(&[460.0, 2.25, 7.0]),
            eps: 1e-8,
        };
        let q10i = Norm::Quantile10 {
            q10: v(&[0.1, 0.2, 0.5]),
            q90: v(&[0.8, 0.7, 0.5]),
            eps: 1e-8,
        };
        check(
            &q10,
            &q10i,
            &QUANTILE10_STATE,
            &QUANTILE10_IMAGE,
            &QUANTILE10_ACTION,
        );
    }
}
