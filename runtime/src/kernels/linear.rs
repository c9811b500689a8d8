//! Dot products and fully connected layers.

use crate::weights::Weights;

/// Σ widen(a[i])·b[i] over the common length, with 8 independent accumulators (vectorises
/// well); the one reduction order every dot product here uses.
#[inline(always)]
fn dot_by<T: Copy>(a: &[T], b: &[f32], widen: impl Fn(T) -> f32) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for j in 0..8 {
            acc[j] += widen(x[j]) * y[j];
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        tail += widen(*x) * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// Σ a[i]·b[i] over the common length.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    dot_by(a, b, |x| x)
}

/// Σ f16(a[i])·b[i]: the f16 weights are widened to f32 in registers.
#[inline]
pub fn dot_f16(a: &[u16], b: &[f32]) -> f32 {
    dot_by(a, b, |x| half::f16::from_bits(x).to_f32())
}

/// Σ a[i]·b[i] with i8 `a` (the caller multiplies by the row's scale).
#[inline]
pub fn dot_i8(a: &[i8], b: &[f32]) -> f32 {
    dot_by(a, b, |x| x as f32)
}

/// y = W·x + b. `w` is (out, inp) row-major (channel axis 0), `b` has `out` entries, `y` has
/// `out` entries.
pub fn linear(x: &[f32], w: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    debug_assert_eq!(w.len(), y.len() * x.len());
    for (o, yo) in y.iter_mut().enumerate() {
        *yo = w.dot_row(o, x) + b.map_or(0.0, |b| b[o]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn dot_lengths() {
        for n in [0usize, 1, 7, 8, 9, 13 * 8, 13 * 8 + 5] {
            let a: [f32; 120] = core::array::from_fn(|i| (i as f32 * 0.37).sin());
            let b: [f32; 120] = core::array::from_fn(|i| (i as f32 * 0.11).cos());
            let want: f64 = (0..n).map(|i| a[i] as f64 * b[i] as f64).sum();
            let got = dot(&a[..n], &b[..n]) as f64;
            assert!((got - want).abs() < 1e-5, "n={n}: {got} vs {want}");
        }
    }
    #[test]
    fn linear_small() {
        let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut y = [0.0; 2];
        linear(
            &[1.0, 0.5, -1.0],
            &Weights::F32(&w),
            Some(&[0.5, -0.5]),
            &mut y,
        );
        assert_eq!(y, [1.0 + 1.0 - 3.0 + 0.5, 4.0 + 2.5 - 6.0 - 0.5]);
    }
}
