//! Element-wise activations and the exponential, branch-free with a constant instruction count
//! (nothing depends on the values), vectorised by the compiler over 16-lane chunks; the x86
//! paths compile the same code with AVX2/AVX-512 enabled (see [`super::dispatch::path`]).

use super::simd::LANES;

/// exp(x) for x in [−87, 88] (clamped there; NaN stays NaN): x = k·ln2 + r with k = round(x/ln2)
/// (magic-number rounding), ln2 split in two (Cody–Waite), e^r by its degree-7 Taylor polynomial
/// on |r| ≤ ln2/2 (truncation < 6e-9 relative), times 2^k built in the exponent bits.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2^23: adding it rounds to an integer
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    let t = x * core::f32::consts::LOG2_E + MAGIC;
    let k = t - MAGIC;
    let n = (t.to_bits() as i32).wrapping_sub(0x4B40_0000);
    let r = x - k * 0.693_359_4; // ln2_hi = 355/512: k·ln2_hi is exact
    let r = r - k * -2.121_944_4e-4; // ln2_lo = ln2 − ln2_hi
    let p = 1.0 / 5040.0;
    let p = p * r + 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    p * f32::from_bits((n.wrapping_add(127) as u32) << 23)
}

/// Mish(x) = x·tanh(softplus(x)) = x·n(n+2)/(n(n+2)+2) with n = eˣ (x capped at 20, where the
/// ratio is 1 in f32), branch-free.
#[inline(always)]
pub fn mish(x: f32) -> f32 {
    let n = exp(if x > 20.0 { 20.0 } else { x });
    let m = n * (n + 2.0);
    x * (m / (m + 2.0))
}

/// Applies `f` to every element, 16 lanes at a time (the tail through a padded chunk).
#[inline(always)]
fn map16(x: &mut [f32], f: impl Fn(f32) -> f32) {
    let mut it = x.chunks_exact_mut(LANES);
    for c in &mut it {
        let c: &mut [f32; LANES] = c.try_into().expect("16 lanes");
        for v in c.iter_mut() {
            *v = f(*v);
        }
    }
    let tail = it.into_remainder();
    let mut c = [0.0f32; LANES];
    c[..tail.len()].copy_from_slice(tail);
    for v in c.iter_mut() {
        *v = f(*v);
    }
    let n = tail.len();
    tail.copy_from_slice(&c[..n]);
}

/// Mish over a slice, portable code (the arch paths compile this with their features).
#[inline(always)]
pub fn mish_portable(x: &mut [f32]) {
    map16(x, mish)
}

/// exp(x − m) in place, returning Σ exp(x − m) (16 partial sums), portable code.
#[inline(always)]
pub fn exp_shift_sum_portable(x: &mut [f32], m: f32) -> f32 {
    map16(x, |v| exp(v - m));
    let mut acc = [0.0f32; LANES];
    let mut it = x.chunks_exact(LANES);
    for c in &mut it {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += *v;
        }
    }
    for (a, v) in acc.iter_mut().zip(it.remainder()) {
        *a += *v;
    }
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    s
}

/// ReLU over a slice, in place (NaN stays NaN, as in PyTorch).
pub fn relu_inplace(x: &mut [f32]) {
    for v in x {
        *v = if *v < 0.0 { 0.0 } else { *v };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::dispatch::{exp_shift_sum, mish_inplace};

    /// Max error in ulps of the f32 result against `r` (f64).
    fn ulps(got: f32, r: f64) -> f64 {
        let rf = r as f32;
        let ulp = (f32::from_bits(rf.abs().to_bits() + 1) - rf.abs()) as f64;
        (got as f64 - r).abs() / ulp.max(f32::MIN_POSITIVE as f64)
    }

    #[test]
    fn exp_and_mish_against_libm() {
        // Every 1/512 over [-30, 30] plus the ends: the reference is libm's f64 formula.
        let (mut emax, mut mmax, mut mrel) = (0.0f64, 0.0f64, 0.0f64);
        let mut i = -30 * 512;
        while i <= 30 * 512 {
            let x = i as f32 / 512.0 + 0.000_37;
            emax = emax.max(ulps(exp(x), libm::exp(x as f64)));
            let r = x as f64 * libm::tanh(libm::log1p(libm::exp(x as f64)));
            let got = mish(x) as f64;
            mmax = mmax.max(ulps(mish(x), r));
            mrel = mrel.max((got - r).abs() / r.abs().max(1e-30));
            assert!(
                (got - r).abs() <= 4.0 * f32::EPSILON as f64 * r.abs().max(1e-30),
                "mish({x}) = {got}, want {r}"
            );
            i += 1;
        }
        std::println!("exp max error {emax:.2} ulp, mish max error {mmax:.2} ulp (rel {mrel:.2e}) over [-30, 30]");
        assert!(emax <= 2.0, "exp {emax} ulp");
        assert!(mmax <= 4.0, "mish {mmax} ulp");
        assert_eq!(mish(0.0), 0.0);
        assert_eq!(mish(100.0), 100.0);
        assert!(mish(-200.0) == 0.0 || mish(-200.0).abs() < 1e-30);
        assert!(mish(f32::NAN).is_nan() && exp(f32::NAN).is_nan());
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn slices_and_tails() {
        for n in [0usize, 1, 15, 16, 17, 40] {
            let mut v: std::vec::Vec<f32> = (0..n).map(|i| i as f32 * 0.7 - 9.0).collect();
            let want: std::vec::Vec<f32> = v.iter().map(|&x| mish(x)).collect();
            mish_inplace(&mut v);
            assert_eq!(v, want);
            let mut e: std::vec::Vec<f32> = (0..n).map(|i| -(i as f32) * 0.3).collect();
            let s = exp_shift_sum(&mut e, 0.5);
            let ws: f64 = (0..n).map(|i| libm::exp(-(i as f64) * 0.3 - 0.5)).sum();
            assert!((s as f64 - ws).abs() < 1e-5 * ws.max(1.0), "{s} {ws}");
        }
    }

    #[test]
    fn relu() {
        let mut v = [-1.0, 0.0, 2.0, -0.0];
        relu_inplace(&mut v);
        assert_eq!(v, [0.0, 0.0, 2.0, -0.0]);
    }
}
