//! Binding stored tensors to the model's layers, in one canonical order.
//!
//! [`crate::encoder::Encoder::bind`] and [`crate::unet::Unet::bind`] ask a [`TensorSource`] for
//! each tensor, by name and shape, in the order they need them. [`BlobSource`] answers from a
//! blob's tensor table (checking name and shape, borrowing the bytes in place); the converter
//! answers with the checkpoint's tensors and records the order. That order is the blob's order,
//! so it is defined once, here in the runtime.

use crate::blob::{pack_shape, Blob, DType, TensorIter};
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
    /// The next tensor, which must be called `name` and have shape `shape`.
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], Error>;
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

impl<'a> TensorSource<'a> for BlobSource<'a> {
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], Error> {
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
        match e.dtype {
            DType::F32 => {
                let bytes = &self.weights[e.offset as usize..(e.offset + e.len) as usize];
                f32_view(bytes).ok_or(Error::TensorBounds { index })
            }
        }
    }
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
    if bytes.as_ptr() as usize % core::mem::align_of::<f32>() != 0 || bytes.len() % 4 != 0 {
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
    if bytes.as_ptr() as usize % core::mem::align_of::<f32>() != 0 {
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
