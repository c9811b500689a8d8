//! The built-in noise generator, used when the caller does not pass initial noise.
//!
//! Portable and fixed by its seed on every target: SplitMix64 (Steele, Lea & Flood 2014) gives
//! 64-bit words; each standard normal is one Box–Muller pair from two words:
//! u₁ = ((w₁ >> 40) + 1)·2⁻²⁴ ∈ (0, 1], u₂ = (w₂ >> 40)·2⁻²⁴ ∈ [0, 1),
//! r = √(−2 ln u₁), z₀ = r·cos(2πu₂), z₁ = r·sin(2πu₂), computed in f64 with libm and rounded
//! to f32; values are produced in the order z₀, z₁, z₀', z₁', ….
//! Test vector (seed 0): -0.45275763, 0.20776607, 2.650605, -0.49042335, -0.988604, 1.8721013.
#![forbid(unsafe_code)]

/// Seeded standard-normal generator.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoiseRng {
    state: u64,
}

impl NoiseRng {
    /// A generator whose sequence is fixed by `seed`.
    pub const fn new(seed: u64) -> Self {
        NoiseRng { state: seed }
    }

    /// Next SplitMix64 word.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Fills `out` with standard normals.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        const INV24: f64 = 1.0 / 16_777_216.0;
        let mut pairs = out.chunks_mut(2);
        for p in &mut pairs {
            let u1 = (((self.next_u64() >> 40) + 1) as f64) * INV24;
            let u2 = ((self.next_u64() >> 40) as f64) * INV24;
            let r = libm::sqrt(-2.0 * libm::log(u1));
            let th = 2.0 * core::f64::consts::PI * u2;
            p[0] = (r * libm::cos(th)) as f32;
            if p.len() > 1 {
                p[1] = (r * libm::sin(th)) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn splitmix_reference_vector() {
        // SplitMix64 seeded with 0: first outputs (published reference values).
        let mut r = NoiseRng::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
    }
    #[test]
    fn normal_test_vector_seed_0() {
        // Computed independently from the documented recipe (Python float64 math, rounded to
        // f32): -0.45275763, 0.20776607, 2.650605, -0.49042335, -0.988604, 1.8721013.
        let mut v = [0.0f32; 6];
        NoiseRng::new(0).fill_normal(&mut v);
        let bits = v.map(f32::to_bits);
        assert_eq!(
            bits,
            [
                0xbee7_cfd9,
                0x3e54_c0a1,
                0x4029_a383,
                0xbefb_18c5,
                0xbf7d_1527,
                0x3fef_a104
            ]
        );
    }
    #[test]
    fn normal_vectors_fixed_by_seed() {
        let mut a = [0.0f32; 7];
        NoiseRng::new(42).fill_normal(&mut a);
        let mut b = [0.0f32; 7];
        NoiseRng::new(42).fill_normal(&mut b);
        assert_eq!(a, b);
        let mut c = [0.0f32; 7];
        NoiseRng::new(43).fill_normal(&mut c);
        assert_ne!(a, c);
        // Moments over many draws.
        let mut r = NoiseRng::new(7);
        let mut buf = [0.0f32; 1000];
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..100 {
            r.fill_normal(&mut buf);
            for &v in &buf {
                s += v as f64;
                s2 += (v as f64) * (v as f64);
            }
        }
        let n = 100_000.0;
        assert!((s / n).abs() < 0.02, "mean {}", s / n);
        assert!((s2 / n - 1.0).abs() < 0.02, "var {}", s2 / n);
    }
}
