//! Binding stored tensors to the model's layers, in one canonical order.
//!
//! [`crate::encoder::Encoder::bind`] and [`crate::unet::Unet::bind`] ask a [`TensorSource`] for
//! each tensor, by name and shape, in the order they need them. [`BlobSource`] answers from a
//! blob's tensor table (checking name and shape, borrowing the bytes in place); the converter
//! answers with the checkpoint's tensors and records the order. That order is the blob's order,
//! so it is defined once, here in the runtime.

use crate::blob::{pack_shape, Blob, DType, Layout, TensorIter};
use crate::error::Error;
use core::fmt::Write;

/// A tensor name being built (`heapless::String`, no allocation).
pub type Name = heapless::String<128>;

/// Formats a tensor name.
#[macro_export]
#[doc(hidden)]
macro_rules! tname {
    ($($arg:tt)*) => {{
        let mut n = $crate::weights::Name::new();
        // A name longer than the capacity is cut; every name the runtime builds is far shorter.
        let _ = ::core::fmt::Write::write_fmt(&mut n, format_args!($($arg)*));
        n
    }};
}

/// Answers the binders' requests for tensors.
pub trait TensorSource<'a> {
    /// The next tensor, which must be called `name`, have shape `shape` and be F32.
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], Error>;
    /// The next tensor, a layer's weight that may be stored as F32, F16 or I8 (then followed by
    /// `<name>.scale`, one f32 per index of axis `axis`, its output-channel axis), packed in
    /// panels along `axis` (see [`packed_index`]).
    fn take_weights(
        &mut self,
        name: &str,
        shape: &[usize],
        axis: usize,
    ) -> Result<Weights<'a>, Error> {
        let _ = axis;
        self.take(name, shape).map(Weights::F32)
    }
}

/// A layer's weights as stored: f32, f16 bits, or i8 with per-output-channel scales, always
/// packed in panels of [`LANES`] output channels (the layout the one kernel in
/// [`crate::kernels::gemm`] reads; see [`packed_index`]). Kernels convert in registers, never
/// into an f32 copy.
#[derive(Clone, Copy, Debug)]
pub enum Weights<'a> {
    /// IEEE binary32.
    F32(&'a [f32]),
    /// IEEE binary16 bits.
    F16(&'a [u16]),
    /// value = q · scale[output channel].
    I8 {
        /// Quantised values.
        q: &'a [i8],
        /// One scale per output channel, zero-padded to whole panels (⌈cout/16⌉·16 entries).
        scale: &'a [f32],
    },
}

impl Default for Weights<'_> {
    fn default() -> Self {
        Weights::F32(&[])
    }
}

impl Weights<'_> {
    /// Number of stored elements (padding included).
    pub fn len(&self) -> usize {
        match self {
            Weights::F32(w) => w.len(),
            Weights::F16(w) => w.len(),
            Weights::I8 { q, .. } => q.len(),
        }
    }
    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Output channels per panel.
pub use crate::layout::LANES;

/// Stored elements of a layer weight of logical `shape` packed along output-channel `axis`:
/// the channel count is rounded up to whole panels.
pub fn packed_len(shape: &[usize], axis: usize) -> usize {
    let numel: usize = shape.iter().product();
    match shape.get(axis) {
        Some(&c) if c > 0 => numel / c * c.div_ceil(LANES) * LANES,
        _ => numel,
    }
}

/// Where logical element `i` (row-major in the PyTorch `shape`) of a layer weight lives in the
/// packed form, or `None` for a layout the runtime has no kernel for.
///
/// - Output channels on axis 0 (Conv2d (cout, cin, k, k), Conv1d (cout, cin, k), Linear
///   (out, in), and a per-channel scale vector (c,)): with R = elements per channel,
///   element (o, r) goes to `[o / 16][r][o % 16]`, i.e. panel-major, then the reduction index
///   (ci, ky, kx), then the lane.
/// - ConvTranspose1d(k 4, s 2, p 1) (cin, cout, 4), output channels on axis 1: repacked as two
///   k = 2 convolutions, even outputs `y[2m] = x[m−1]·W[..,3] + x[m]·W[..,1]` and odd outputs
///   `y[2m+1] = x[m]·W[..,2] + x[m+1]·W[..,0]`: element (ci, o, κ) goes to
///   `[o / 16][phase][ci][tap][o % 16]` with (phase, tap) = (0, 0) for κ = 3, (0, 1) for κ = 1,
///   (1, 0) for κ = 2 and (1, 1) for κ = 0 (tap t reads input m − 1 + t in phase 0, m + t in 1).
pub fn packed_index(shape: &[usize], axis: usize, i: usize) -> Option<usize> {
    match (axis, shape) {
        (0, [c, ..]) if *c > 0 => {
            let r: usize = shape[1..].iter().product();
            let (o, k) = (i / r, i % r);
            Some((o / LANES) * r * LANES + k * LANES + o % LANES)
        }
        (1, [cin, cout, 4]) => {
            let (ci, o, kappa) = (i / (cout * 4), (i / 4) % cout, i % 4);
            let (phase, tap) = match kappa {
                3 => (0, 0),
                1 => (0, 1),
                2 => (1, 0),
                _ => (1, 1),
            };
            Some(
                (o / LANES) * cin * 4 * LANES
                    + phase * cin * 2 * LANES
                    + (ci * 2 + tap) * LANES
                    + o % LANES,
            )
        }
        _ => None,
    }
}

/// Packs a logical row-major weight into `dst` (of [`packed_len`] elements; padding lanes are
/// set to `zero`). `false` for a layout [`packed_index`] does not know or wrong lengths.
pub fn pack<T: Copy>(src: &[T], shape: &[usize], axis: usize, zero: T, dst: &mut [T]) -> bool {
    if src.len() != shape.iter().product::<usize>() || dst.len() != packed_len(shape, axis) {
        return false;
    }
    dst.fill(zero);
    for (i, v) in src.iter().enumerate() {
        match packed_index(shape, axis, i) {
            Some(j) => dst[j] = *v,
            None => return false,
        }
    }
    true
}

/// The inverse of [`pack`]: the logical row-major weight from its packed form.
pub fn unpack<T: Copy>(src: &[T], shape: &[usize], axis: usize, dst: &mut [T]) -> bool {
    if dst.len() != shape.iter().product::<usize>() || src.len() != packed_len(shape, axis) {
        return false;
    }
    for (i, v) in dst.iter_mut().enumerate() {
        match packed_index(shape, axis, i) {
            Some(j) => *v = src[j],
            None => return false,
        }
    }
    true
}

/// A [`TensorSource`] over a validated blob.
pub struct BlobSource<'a> {
    weights: &'a [u8],
    iter: TensorIter<'a>,
    index: u32,
    count: u32,
}

impl<'a> BlobSource<'a> {
    /// Starts at the first tensor of `blob`.
    pub fn new(blob: &Blob<'a>) -> Self {
        BlobSource {
            weights: blob.weights(),
            iter: blob.tensors(),
            index: 0,
            count: blob.header.tensor_count,
        }
    }
    /// Checks that every tensor was used.
    pub fn finish(self) -> Result<(), Error> {
        if self.index != self.count {
            return Err(Error::TensorCount {
                expected: self.index,
                got: self.count,
            });
        }
        Ok(())
    }
}

impl<'a> BlobSource<'a> {
    /// The next entry, checked for name and shape.
    fn next_entry(
        &mut self,
        name: &str,
        shape: &[usize],
    ) -> Result<(u32, crate::blob::TensorEntry<'a>), Error> {
        let index = self.index;
        let e = match self.iter.next() {
            Some(e) => e?,
            None => {
                return Err(Error::TensorCount {
                    expected: index + 1,
                    got: self.count,
                })
            }
        };
        self.index += 1;
        if e.name != name {
            return Err(Error::TensorName { index });
        }
        let want = pack_shape(shape).ok_or(Error::TensorBounds { index })?;
        if e.shape != want {
            return Err(Error::TensorShape {
                index,
                expected: want,
                got: e.shape,
            });
        }
        Ok((index, e))
    }

    fn bytes(&self, e: &crate::blob::TensorEntry<'a>) -> &'a [u8] {
        &self.weights[e.offset as usize..(e.offset + e.len) as usize]
    }
}

impl<'a> TensorSource<'a> for BlobSource<'a> {
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], Error> {
        let (index, e) = self.next_entry(name, shape)?;
        match (e.dtype, e.layout) {
            (DType::F32, Layout::Plain) => {
                let v = f32_view(self.bytes(&e)).ok_or(Error::TensorBounds { index })?;
                finite(index, v, f32::to_bits, 0x7f80_0000)
            }
            _ => Err(Error::InvalidField {
                field: "tensor dtype",
                reason: "biases, norms and tables must be F32, unpacked",
            }),
        }
    }

    fn take_weights(
        &mut self,
        name: &str,
        shape: &[usize],
        axis: usize,
    ) -> Result<Weights<'a>, Error> {
        let (index, e) = self.next_entry(name, shape)?;
        if e.layout != (Layout::Panels { axis: axis as u8 })
            || packed_index(shape, axis, 0).is_none()
        {
            return Err(Error::InvalidField {
                field: "tensor layout",
                reason: "layer weights must be packed in panels along their output-channel axis",
            });
        }
        let bytes = self.bytes(&e);
        match e.dtype {
            DType::F32 => {
                let v = f32_view(bytes).ok_or(Error::TensorBounds { index })?;
                finite(index, v, f32::to_bits, 0x7f80_0000).map(Weights::F32)
            }
            DType::F16 => {
                let v = u16_view(bytes).ok_or(Error::TensorBounds { index })?;
                // the portable kernels' f16 conversion is exact for finite values only, see
                // `kernels::simd::f16_finite_to_f32`
                finite(index, v, u32::from, 0x7c00).map(Weights::F16)
            }
            DType::I8 => {
                let q = i8_view(bytes);
                let channels = shape.get(axis).copied().unwrap_or(1);
                let (sindex, s) =
                    self.next_entry(&crate::weights::join(name, ".scale"), &[channels])?;
                if s.dtype != DType::F32 || s.layout != (Layout::Panels { axis: 0 }) {
                    return Err(Error::InvalidField {
                        field: "tensor dtype",
                        reason: "i8 scales must be F32, padded to whole panels",
                    });
                }
                let scale =
                    f32_view(self.bytes(&s)).ok_or(Error::TensorBounds { index: sindex })?;
                if scale.iter().any(|s| !s.is_finite()) {
                    return Err(Error::NonFiniteWeight { what: "i8 scale" });
                }
                Ok(Weights::I8 { q, scale })
            }
        }
    }
}

/// `v`, unless a value has all its exponent bits (`exp`, of the bits `bits` gives) set, a NaN
/// or an infinity: then the first such value, as the error for tensor `index`. Blocks of 256
/// are checked without branches (the compiler vectorises them; a tensor of a million values
/// costs a fraction of a millisecond), and only a block that has one is searched.
fn finite<T: Copy>(index: u32, v: &[T], bits: impl Fn(T) -> u32, exp: u32) -> Result<&[T], Error> {
    let special = |x: &T| bits(*x) & exp == exp;
    for (b, block) in v.chunks(256).enumerate() {
        if block.iter().fold(false, |any, x| any | special(x)) {
            let i = block.iter().position(special).unwrap_or(0);
            return Err(Error::NonFiniteTensor {
                index,
                element: (b * 256 + i) as u32,
            });
        }
    }
    Ok(v)
}

/// Reinterprets little-endian u16 (f16 bit) bytes in place; `None` unless 2-byte aligned and
/// of even length.
#[allow(unsafe_code)]
pub fn u16_view(bytes: &[u8]) -> Option<&[u16]> {
    if !(bytes.as_ptr() as usize).is_multiple_of(core::mem::align_of::<u16>())
        || !bytes.len().is_multiple_of(2)
    {
        return None;
    }
    // SAFETY: aligned for u16 (checked), a whole number of u16s, every bit pattern is a valid
    // u16, and the slice borrows `bytes` immutably for the same lifetime.
    Some(unsafe { core::slice::from_raw_parts(bytes.as_ptr() as *const u16, bytes.len() / 2) })
}

/// Reinterprets bytes as i8 in place.
#[allow(unsafe_code)]
pub fn i8_view(bytes: &[u8]) -> &[i8] {
    // SAFETY: i8 and u8 have the same size and alignment and every bit pattern is valid; the
    // slice borrows `bytes` immutably for the same lifetime.
    unsafe { core::slice::from_raw_parts(bytes.as_ptr() as *const i8, bytes.len()) }
}

/// Reinterprets little-endian f32 bytes in place.
///
/// `None` when the slice is not 4-byte aligned or its length is not a multiple of 4.
#[allow(unsafe_code)]
pub fn f32_view(bytes: &[u8]) -> Option<&[f32]> {
    #[cfg(target_endian = "big")]
    compile_error!(
        "wrist-runtime reads little-endian weights in place; big-endian targets are not supported"
    );
    if !(bytes.as_ptr() as usize).is_multiple_of(core::mem::align_of::<f32>())
        || !bytes.len().is_multiple_of(4)
    {
        return None;
    }
    // SAFETY: the pointer is aligned for f32 (checked above), the length is a whole number of
    // f32s, every bit pattern is a valid f32, and the returned slice borrows `bytes` immutably
    // for the same lifetime, so the memory stays valid and unmutated.
    Some(unsafe { core::slice::from_raw_parts(bytes.as_ptr() as *const f32, bytes.len() / 4) })
}

/// Reinterprets an aligned byte buffer as f32s for scratch use.
///
/// `None` when the slice is not 4-byte aligned.
#[allow(unsafe_code)]
pub fn f32_view_mut(bytes: &mut [u8]) -> Option<&mut [f32]> {
    if !(bytes.as_ptr() as usize).is_multiple_of(core::mem::align_of::<f32>()) {
        return None;
    }
    let n = bytes.len() / 4;
    // SAFETY: aligned (checked), `n` f32s fit in the slice, every bit pattern is a valid f32,
    // and the returned slice takes over the unique borrow of `bytes` for its lifetime.
    Some(unsafe { core::slice::from_raw_parts_mut(bytes.as_mut_ptr() as *mut f32, n) })
}

/// Writes `name` followed by `suffix` into a fresh [`Name`].
pub fn join(prefix: &str, suffix: &str) -> Name {
    let mut n = Name::new();
    let _ = n.write_str(prefix);
    let _ = n.write_str(suffix);
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[repr(C, align(8))]
    struct Buf([u8; 24]);

    #[test]
    fn f32_view_checks_alignment_and_length() {
        let mut b = Buf([0; 24]);
        b.0[4..8].copy_from_slice(&1.5f32.to_le_bytes());
        let v = f32_view(&b.0).expect("aligned");
        assert_eq!(v.len(), 6);
        assert_eq!(v[1], 1.5);
        assert!(f32_view(&b.0[1..9]).is_none(), "misaligned");
        assert!(f32_view(&b.0[..6]).is_none(), "not a whole number of f32");
        assert_eq!(f32_view(&b.0[..0]).map(|v| v.len()), Some(0));
        let m = f32_view_mut(&mut b.0[8..]).expect("aligned");
        assert_eq!(m.len(), 4);
        m[0] = -2.0;
        assert_eq!(&b.0[8..12], &(-2.0f32).to_le_bytes());
        assert!(f32_view_mut(&mut b.0[2..]).is_none());
        // a trailing partial element is not exposed
        assert_eq!(f32_view_mut(&mut b.0[..7]).map(|v| v.len()), Some(1));
    }
}
