//! LeRobot 0.4+ normalisation (`NormalizerProcessorStep`, float32, in this operation order):
//! - MEAN_STD: x' = (x − mean)/(std + eps); inverse y = x·std + mean.
//! - MIN_MAX: x' = (2·(x − min))/d − 1, d = max − min, or eps where d == 0; inverse
//!   y = ((x + 1)/2)·d + min.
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
}
