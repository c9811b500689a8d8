//! [`AlignedBytes`]: owned bytes at 64-byte alignment (blobs, arenas).

/// Bytes at 64-byte alignment (blobs, arenas): `std::fs::read` gives no alignment guarantee.
pub struct AlignedBytes {
    blocks: Vec<Block>,
    len: usize,
}

#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Block([u8; 64]);

impl AlignedBytes {
    /// `len` zero bytes.
    pub fn zeroed(len: usize) -> Self {
        AlignedBytes {
            blocks: vec![Block([0; 64]); len.div_ceil(64)],
            len,
        }
    }
    /// A copy of `bytes`.
    pub fn from_slice(bytes: &[u8]) -> Self {
        let mut a = Self::zeroed(bytes.len());
        a.as_mut_slice().copy_from_slice(bytes);
        a
    }
    /// Reads a file.
    pub fn read(path: &std::path::Path) -> std::io::Result<Self> {
        Ok(Self::from_slice(&std::fs::read(path)?))
    }
    /// The bytes.
    #[allow(unsafe_code)]
    pub fn as_slice(&self) -> &[u8] {
        // SAFETY: Block is repr(C) with a single [u8; 64] field: n Blocks are exactly 64·n
        // initialised bytes, and len ≤ 64·n.
        unsafe { std::slice::from_raw_parts(self.blocks.as_ptr() as *const u8, self.len) }
    }
    /// The bytes, mutable.
    #[allow(unsafe_code)]
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        // SAFETY: as in `as_slice`; the unique borrow of self covers the returned slice.
        unsafe { std::slice::from_raw_parts_mut(self.blocks.as_mut_ptr() as *mut u8, self.len) }
    }
}

#[cfg(test)]
mod tests {
    use super::AlignedBytes;
    #[test]
    fn aligned_bytes() {
        for n in [0usize, 1, 63, 64, 65, 1000] {
            let src: Vec<u8> = (0..n).map(|i| i as u8).collect();
            let mut a = AlignedBytes::from_slice(&src);
            assert_eq!(a.as_slice(), &src[..]);
            assert_eq!(a.as_slice().as_ptr() as usize % 64, 0);
            if n > 0 {
                a.as_mut_slice()[n - 1] = 7;
                assert_eq!(a.as_slice()[n - 1], 7);
            }
        }
    }
}
