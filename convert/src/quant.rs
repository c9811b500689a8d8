//! Weight quantisation for `wrist convert --weights f16|i8`.
//!
//! - i8: symmetric, per output channel: scale_c = max|w_c| / 127 (1 where the channel is all
//!   zero), q = round_half_even(w / scale_c) clamped to [−127, 127]; value = q·scale_c.
//! - f16: IEEE binary16, round to nearest even (`half`); a weight beyond ±65504 is refused.
//!
//! Activations, biases, norms and tables stay f32.

/// Stored element type of weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WeightType {
    /// IEEE binary32 (the default).
    #[default]
    F32,
    /// IEEE binary16.
    F16,
    /// 8-bit with per-output-channel f32 scales.
    I8,
}

/// Channel index of flat element `i` for a tensor of `shape` quantised along `axis`.
pub fn channel_of(shape: &[usize], axis: usize, i: usize) -> usize {
    let inner: usize = shape[axis + 1..].iter().product();
    (i / inner.max(1)) % shape[axis]
}

/// i8 quantisation along `axis`: (values, one scale per channel).
pub fn quantize_i8(w: &[f32], shape: &[usize], axis: usize) -> (Vec<i8>, Vec<f32>) {
    let c = shape[axis];
    let mut maxabs = vec![0.0f32; c];
    for (i, &v) in w.iter().enumerate() {
        let ch = channel_of(shape, axis, i);
        maxabs[ch] = maxabs[ch].max(v.abs());
    }
    let scale: Vec<f32> = maxabs
        .iter()
        .map(|&m| if m > 0.0 { m / 127.0 } else { 1.0 })
        .collect();
    let q = w
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            (v / scale[channel_of(shape, axis, i)])
                .round_ties_even()
                .clamp(-127.0, 127.0) as i8
        })
        .collect();
    (q, scale)
}

/// The values an i8 tensor stands for.
pub fn dequantize_i8(q: &[i8], scale: &[f32], shape: &[usize], axis: usize) -> Vec<f32> {
    q.iter()
        .enumerate()
        .map(|(i, &v)| v as f32 * scale[channel_of(shape, axis, i)])
        .collect()
}

/// f16 bits of each value; `Err(index)` for the first value beyond the f16 range.
pub fn to_f16(w: &[f32]) -> Result<Vec<u16>, usize> {
    w.iter()
        .enumerate()
        .map(|(i, &v)| {
            let h = half::f16::from_f32(v);
            if h.is_infinite() {
                Err(i)
            } else {
                Ok(h.to_bits())
            }
        })
        .collect()
}

/// Signal-to-quantisation-noise ratio in dB: 10·log10(Σw² / Σ(w − ŵ)²) (∞ when exact).
pub fn sqnr_db(w: &[f32], wq: &[f32]) -> f64 {
    let s: f64 = w.iter().map(|&x| (x as f64).powi(2)).sum();
    let n: f64 = w
        .iter()
        .zip(wq)
        .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
        .sum();
    if n == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (s / n).log10()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn i8_per_channel_roundtrip() {
        // (2, 3) along axis 0: rows scaled independently
        let w = [0.5, -1.0, 0.25, 10.0, 0.0, -5.0];
        let (q, s) = quantize_i8(&w, &[2, 3], 0);
        assert_eq!(s, vec![1.0 / 127.0, 10.0 / 127.0]);
        assert_eq!(q, vec![64, -127, 32, 127, 0, -64]);
        let d = dequantize_i8(&q, &s, &[2, 3], 0);
        for (a, b) in w.iter().zip(&d) {
            assert!((a - b).abs() <= s[1] / 2.0 + 1e-6);
        }
        // axis 1 of (2, 2, 2): channel = (i / 2) % 2
        assert_eq!(
            (0..8)
                .map(|i| channel_of(&[2, 2, 2], 1, i))
                .collect::<Vec<_>>(),
            vec![0, 0, 1, 1, 0, 0, 1, 1]
        );
        // an all-zero channel gets scale 1 and zeros
        let (q, s) = quantize_i8(&[0.0, 0.0], &[1, 2], 0);
        assert_eq!((q, s), (vec![0, 0], vec![1.0]));
    }
    #[test]
    fn f16_and_sqnr() {
        assert_eq!(to_f16(&[1.0, -2.0]).unwrap(), vec![0x3c00, 0xc000]);
        assert_eq!(to_f16(&[1.0, 1e6]), Err(1));
        assert!(sqnr_db(&[1.0, 2.0], &[1.0, 2.0]).is_infinite());
        let s = sqnr_db(&[1.0, 1.0], &[1.1, 0.9]);
        assert!((s - 20.0).abs() < 1e-5, "{s}");
    }
}
