//! The vector abstraction every kernel is written against: [`Simd`] (one 16-lane f32 vector
//! and its loads) and [`Elem`] (a stored weight type). The portable implementation is here;
//! `x86_avx2.rs` and `x86_avx512.rs` implement it with intrinsics.
#![forbid(unsafe_code)]

pub use crate::layout::LANES;

/// A 16-lane f32 vector on some instruction set. Implementations exist only where the
/// instructions do (the arch tokens are created after detection), so every method is safe.
pub trait Simd: Copy {
    /// The vector.
    type V: Copy;
    /// All zeros.
    fn zero(self) -> Self::V;
    /// `x` in every lane.
    fn splat(self, x: f32) -> Self::V;
    /// a·b + c (fused where the hardware fuses).
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// a + b.
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    /// Loads 16 f32.
    fn load(self, v: &[f32; LANES]) -> Self::V;
    /// Loads 16 f16 (bits) and widens them.
    fn load_f16(self, v: &[u16; LANES]) -> Self::V;
    /// Loads 16 i8 and converts them.
    fn load_i8(self, v: &[i8; LANES]) -> Self::V;
    /// Stores 16 f32.
    fn store(self, v: Self::V, out: &mut [f32; LANES]);
    /// Copies a short row segment (≤ 64 values) into the staging line.
    #[inline(always)]
    fn stage(self, dst: &mut [f32], src: &[f32]) {
        stage(dst, src)
    }
}

/// A stored weight element type.
pub trait Elem: Copy {
    /// Loads one panel row of 16 weights as f32.
    fn load<S: Simd>(s: S, w: &[Self; LANES]) -> S::V;
    /// The concrete type of three panel slices (for code written per stored type).
    fn typed(w: [&[Self]; 3]) -> Typed3<'_>;
    /// The weights as f32, where they are f32 (nothing to widen).
    #[inline(always)]
    fn as_f32(_w: &[Self]) -> Option<&[f32]> {
        None
    }
    /// Widens `src` into `dst` as the portable loads do, value by value: a plain loop over
    /// contiguous values, which the compiler vectorises (written as 16-lane loads and stores it
    /// was vectorised across rows, gathering the values one by one).
    fn widen(src: &[Self], dst: &mut [f32]);
}

/// Three panel slices of one concrete stored type.
#[derive(Clone, Copy, Debug)]
pub enum Typed3<'a> {
    /// f32.
    F32([&'a [f32]; 3]),
    /// f16 bits.
    F16([&'a [u16]; 3]),
    /// i8.
    I8([&'a [i8]; 3]),
}

impl Elem for f32 {
    #[inline(always)]
    fn load<S: Simd>(s: S, w: &[f32; LANES]) -> S::V {
        s.load(w)
    }
    #[inline(always)]
    fn typed(w: [&[f32]; 3]) -> Typed3<'_> {
        Typed3::F32(w)
    }
    #[inline(always)]
    fn as_f32(w: &[f32]) -> Option<&[f32]> {
        Some(w)
    }
    #[inline(always)]
    fn widen(src: &[f32], dst: &mut [f32]) {
        dst.copy_from_slice(src)
    }
}
impl Elem for u16 {
    #[inline(always)]
    fn load<S: Simd>(s: S, w: &[u16; LANES]) -> S::V {
        s.load_f16(w)
    }
    #[inline(always)]
    fn typed(w: [&[u16]; 3]) -> Typed3<'_> {
        Typed3::F16(w)
    }
    #[inline(always)]
    fn widen(src: &[u16], dst: &mut [f32]) {
        for (d, &h) in dst.iter_mut().zip(src) {
            *d = f16_finite_to_f32(h);
        }
    }
}
impl Elem for i8 {
    #[inline(always)]
    fn load<S: Simd>(s: S, w: &[i8; LANES]) -> S::V {
        s.load_i8(w)
    }
    #[inline(always)]
    fn typed(w: [&[i8]; 3]) -> Typed3<'_> {
        Typed3::I8(w)
    }
    #[inline(always)]
    fn widen(src: &[i8], dst: &mut [f32]) {
        for (d, &q) in dst.iter_mut().zip(src) {
            *d = q as f32;
        }
    }
}

/// A finite f16 (its bits) as f32, exactly and without branches, so that a loop over lanes
/// vectorises (`half`'s software conversion branches per value; the portable f16 kernels ran 5×
/// slower than f32 with it). The f16 in the upper half of a word, shifted right 3 with its sign
/// copied in: the sign stays in bit 31, and exponent and mantissa land in an f32's place, the
/// value times 2⁻¹¹² (subnormals too: the f32 is then subnormal); clearing the three sign
/// copies in bits 30..28 and one multiplication by 2¹¹² (a power of two: exact) give the value.
/// On SSE2 that is one unpack, shift, and and multiply per 4 values. An f16 with all exponent
/// bits set (±inf, NaN) comes out as a finite f32 (its mantissa times 2¹⁶), which is why the
/// portable path may use it: f16 weights reach the kernels only through
/// [`crate::weights::BlobSource`], which refuses a blob whose f16 (or f32) tensors are not all
/// finite, and from the converter, which refuses weights beyond ±65504. Equal to `half`'s
/// conversion on every finite bit pattern (tested).
#[inline(always)]
pub fn f16_finite_to_f32(h: u16) -> f32 {
    let y = (((h as u32) << 16) as i32) >> 3;
    f32::from_bits(y as u32 & 0x8fff_ffff) * f32::from_bits(0x7780_0000) // 2^112
}

/// The portable vector: 16 f32 in an array (the compiler vectorises the lane loops). The lane
/// loops are plain `for` loops: with `array::from_fn` the conversions' closures were not always
/// inlined, and a call per weight row made the portable f16 encoder 3× slower than f32.
#[derive(Clone, Copy, Debug)]
pub struct Portable;

impl Simd for Portable {
    type V = [f32; LANES];
    #[inline(always)]
    fn zero(self) -> Self::V {
        [0.0; LANES]
    }
    #[inline(always)]
    fn splat(self, x: f32) -> Self::V {
        [x; LANES]
    }
    #[inline(always)]
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        let mut o = c;
        for l in 0..LANES {
            o[l] += a[l] * b[l];
        }
        o
    }
    #[inline(always)]
    fn add(self, a: Self::V, b: Self::V) -> Self::V {
        let mut o = a;
        for l in 0..LANES {
            o[l] += b[l];
        }
        o
    }
    #[inline(always)]
    fn load(self, v: &[f32; LANES]) -> Self::V {
        *v
    }
    #[inline(always)]
    fn load_f16(self, v: &[u16; LANES]) -> Self::V {
        let mut o = [0.0; LANES];
        for l in 0..LANES {
            o[l] = f16_finite_to_f32(v[l]);
        }
        o
    }
    #[inline(always)]
    fn load_i8(self, v: &[i8; LANES]) -> Self::V {
        let mut o = [0.0; LANES];
        for l in 0..LANES {
            o[l] = v[l] as f32;
        }
        o
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        *out = v;
    }
}

/// Copies a short row segment (≤ 64 values) in 8-value blocks, inline (a `copy_from_slice` of
/// unknown length becomes a call to `memmove`, which costs as much as the FMAs it feeds).
#[inline(always)]
pub fn stage(dst: &mut [f32], src: &[f32]) {
    let n = dst.len().min(src.len());
    let mut i = 0;
    while i + 8 <= n {
        let d: &mut [f32; 8] = (&mut dst[i..i + 8]).try_into().expect("8");
        let s: &[f32; 8] = src[i..i + 8].try_into().expect("8");
        *d = *s;
        i += 8;
    }
    for k in 0..8 {
        if i + k < n {
            dst[i + k] = src[i + k];
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn finite_f16_conversion_is_halfs_on_every_finite_bit_pattern() {
        let mut finite = 0;
        for h in 0..=u16::MAX {
            let want = half::f16::from_bits(h);
            if !want.is_finite() {
                continue;
            }
            finite += 1;
            let got = super::f16_finite_to_f32(h);
            assert_eq!(got.to_bits(), want.to_f32().to_bits(), "{h:#06x}");
        }
        // 2 signs × 31 exponents × 1024 mantissas
        assert_eq!(finite, 63_488);
    }
}
