//! The runtime's one error type: small, closed, `no_std`, with enough words to fix the cause.
#![forbid(unsafe_code)]

use core::fmt;

/// A tensor shape as stored in the blob (up to 4 dimensions, unused ones 0).
pub type Shape = [u32; 4];

/// Everything that can go wrong loading a blob or running a policy.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// The blob is shorter than a section it declares (or than the preamble).
    Truncated {
        /// The section that does not fit.
        what: &'static str,
        /// Bytes the section needs (end offset).
        needed: u64,
        /// Bytes present.
        got: u64,
    },
    /// The first 8 bytes are not `WRISTPOL`.
    BadMagic,
    /// A format version this runtime does not read.
    UnsupportedVersion {
        /// Version in the blob.
        found: u32,
        /// Version this runtime reads.
        supported: u32,
    },
    /// The stored CRC-32 does not match the blob's bytes.
    Checksum {
        /// CRC stored in the blob.
        stored: u32,
        /// CRC computed over the blob.
        computed: u32,
    },
    /// The postcard header could not be decoded.
    HeaderDecode(&'static str),
    /// A header field is out of range or inconsistent.
    InvalidField {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The tensor table does not have the tensors the config implies.
    TensorCount {
        /// Tensors the config implies.
        expected: u32,
        /// Tensors in the table.
        got: u32,
    },
    /// Tensor `index` has another name than the config implies.
    TensorName {
        /// Position in the table.
        index: u32,
    },
    /// Tensor `index` has another shape than the config implies.
    TensorShape {
        /// Position in the table.
        index: u32,
        /// Shape the config implies.
        expected: Shape,
        /// Shape in the table.
        got: Shape,
    },
    /// Tensor `index` lies outside the weight section, overlaps another, is misaligned, or its
    /// byte length does not match its shape and dtype.
    TensorBounds {
        /// Position in the table.
        index: u32,
    },
    /// A stored value is NaN or infinite where finite numbers are required.
    NonFiniteWeight {
        /// What holds it.
        what: &'static str,
    },
    /// Tensor `index` (a layer's weights, a bias, a norm or a table) holds NaN or ±inf at
    /// element `element` (found when the policy is bound, before any inference).
    NonFiniteTensor {
        /// Position in the table.
        index: u32,
        /// Index of the first non-finite stored element.
        element: u32,
    },
    /// A buffer is not aligned as required.
    Misaligned {
        /// Which buffer.
        what: &'static str,
        /// Required alignment in bytes.
        align: u32,
    },
    /// The caller's arena is smaller than the blob requires.
    ArenaTooSmall {
        /// Bytes required.
        needed: u64,
        /// Bytes given.
        got: u64,
    },
    /// An input has the wrong number of elements.
    InputSize {
        /// Which input.
        what: &'static str,
        /// Elements expected.
        expected: u32,
        /// Elements given.
        got: u32,
    },
    /// A camera key the model does not have ([`crate::Policy::camera_index`]).
    UnknownCamera,
    /// An input holds NaN or ±inf.
    NonFiniteInput {
        /// Which input.
        what: &'static str,
        /// Index of the first non-finite element.
        index: u32,
    },
    /// `advance_chunk` was called with no chunk in progress (none begun, or the one begun was
    /// replaced by a synchronous chunk of `select_action`).
    NoChunkInProgress,
    /// [`crate::Policy::select_action_repeat`] with no observation queued (after a reset).
    NoObservation,
    /// The caller requires a signed blob and this one has no signature section.
    Unsigned,
    /// The blob is signed, by a key the caller does not trust.
    UntrustedSigner {
        /// The signer's key id (its first 8 bytes, big-endian).
        key_id: u64,
    },
    /// The signature does not verify: a byte of the blob or of the signature was changed after
    /// signing (or the signature was never made with that key).
    BadSignature,
    /// The bytes after the checksum are not a well-formed signature section.
    SignatureSection {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The signature section names an algorithm this runtime does not verify.
    UnsupportedSignature {
        /// Signature algorithm id (1 = Ed25519).
        signature_alg: u8,
        /// Hash algorithm id (1 = SHA-512).
        hash_alg: u8,
    },
    /// The blob is signed by a key the device has revoked ([`crate::blob::Trust::revoked`]).
    RevokedSigner {
        /// The signer's key id (its first 8 bytes, big-endian).
        key_id: u64,
    },
    /// The blob's signed security counter is below the device's minimum: an older blob
    /// (anti-rollback).
    Rollback {
        /// The blob's security counter.
        counter: u32,
        /// The device's minimum.
        minimum: u32,
    },
    /// The blob's signed policy identity is not the one the device expects.
    WrongPolicy,
    /// The integrity re-check found a byte of the blob changed since it was loaded
    /// ([`crate::integrity::Scrubber`]): a flipped bit in the memory the weights are read from.
    WeightsCorrupted {
        /// First byte offset (in the blob) of the segment whose checksum changed.
        offset: u64,
        /// Length of that segment.
        len: u32,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Truncated { what, needed, got } => write!(
                f,
                "blob truncated: {what} needs {needed} bytes, blob has {got}"
            ),
            Error::BadMagic => write!(f, "not a wrist policy blob (bad magic; expected \"WRISTPOL\")"),
            Error::UnsupportedVersion { found, supported } => write!(
                f,
                "blob format version {found} is not supported (this runtime reads version {supported}); re-run `wrist convert`"
            ),
            Error::Checksum { stored, computed } => write!(
                f,
                "blob checksum mismatch (stored crc32 {stored:#010x}, computed {computed:#010x}): the file is corrupt or was modified"
            ),
            Error::HeaderDecode(why) => write!(f, "blob header could not be decoded: {why}"),
            Error::InvalidField { field, reason } => {
                write!(f, "blob header field `{field}` is invalid: {reason}")
            }
            Error::TensorCount { expected, got } => write!(
                f,
                "blob has {got} tensors, its config implies {expected}"
            ),
            Error::TensorName { index } => write!(
                f,
                "tensor #{index} is not the tensor the config implies at that position"
            ),
            Error::TensorShape { index, expected, got } => write!(
                f,
                "tensor #{index}: expected shape {:?}, found {:?}",
                ShapeFmt(expected),
                ShapeFmt(got)
            ),
            Error::TensorBounds { index } => write!(
                f,
                "tensor #{index}: its bytes are out of the weight section, misaligned, overlapping or of the wrong length"
            ),
            Error::NonFiniteWeight { what } => write!(f, "non-finite value in {what}"),
            Error::NonFiniteTensor { index, element } => {
                write!(f, "tensor #{index}: element {element} is NaN or infinite")
            }
            Error::Misaligned { what, align } => {
                write!(f, "{what} must be aligned to {align} bytes")
            }
            Error::ArenaTooSmall { needed, got } => write!(
                f,
                "arena too small: the blob needs {needed} bytes, {got} given"
            ),
            Error::InputSize { what, expected, got } => write!(
                f,
                "{what}: expected {expected} elements, got {got}"
            ),
            Error::NonFiniteInput { what, index } => {
                write!(f, "{what}: element {index} is NaN or infinite")
            }
            Error::UnknownCamera => write!(
                f,
                "no camera of the model has this key (Policy::camera_keys lists them)"
            ),
            Error::NoChunkInProgress => write!(
                f,
                "no chunk in progress: call begin_chunk first (a synchronous select_action chunk replaces one in progress)"
            ),
            Error::NoObservation => write!(
                f,
                "no observation to repeat: none arrived since the last reset"
            ),
            Error::Unsigned => write!(
                f,
                "blob is not signed, and this loader accepts only blobs signed by a trusted key (`wrist sign`)"
            ),
            Error::UntrustedSigner { key_id } => write!(
                f,
                "blob is signed by key {key_id:016x}…, which is not one of the trusted keys"
            ),
            Error::BadSignature => write!(
                f,
                "blob signature does not verify: the blob or its signature was altered after signing"
            ),
            Error::SignatureSection { reason } => {
                write!(f, "blob signature section is malformed: {reason}")
            }
            Error::UnsupportedSignature {
                signature_alg,
                hash_alg,
            } => write!(
                f,
                "blob signature uses signature algorithm {signature_alg} with hash algorithm {hash_alg}; this runtime verifies only Ed25519 (1) over SHA-512 (1)"
            ),
            Error::RevokedSigner { key_id } => write!(
                f,
                "blob is signed by key {key_id:016x}…, which this device has revoked"
            ),
            Error::Rollback { counter, minimum } => write!(
                f,
                "blob security counter {counter} is below this device's minimum {minimum}: an older blob is refused (anti-rollback)"
            ),
            Error::WrongPolicy => write!(
                f,
                "blob is signed for another policy identity than the one this device runs"
            ),
            Error::WeightsCorrupted { offset, len } => write!(
                f,
                "blob bytes {offset}..{} changed since load (integrity re-check): stop the arm and reload the blob",
                offset + len as u64
            ),
        }
    }
}

/// Prints a stored shape without its unused trailing zeros.
struct ShapeFmt(Shape);
impl fmt::Debug for ShapeFmt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0.iter().rposition(|&d| d != 0).map_or(0, |i| i + 1);
        f.debug_list().entries(&self.0[..n]).finish()
    }
}

impl core::error::Error for Error {}

#[cfg(feature = "defmt")]
impl defmt::Format for Error {
    fn format(&self, f: defmt::Formatter<'_>) {
        // The Display text is the message; defmt gets the variant name and the integers.
        match *self {
            Error::Truncated { what, needed, got } => {
                defmt::write!(f, "Truncated({=str}, {=u64}, {=u64})", what, needed, got)
            }
            Error::BadMagic => defmt::write!(f, "BadMagic"),
            Error::UnsupportedVersion { found, supported } => {
                defmt::write!(f, "UnsupportedVersion({=u32}, {=u32})", found, supported)
            }
            Error::Checksum { stored, computed } => {
                defmt::write!(f, "Checksum({=u32:x}, {=u32:x})", stored, computed)
            }
            Error::HeaderDecode(w) => defmt::write!(f, "HeaderDecode({=str})", w),
            Error::InvalidField { field, reason } => {
                defmt::write!(f, "InvalidField({=str}: {=str})", field, reason)
            }
            Error::TensorCount { expected, got } => {
                defmt::write!(f, "TensorCount({=u32}, {=u32})", expected, got)
            }
            Error::TensorName { index } => defmt::write!(f, "TensorName({=u32})", index),
            Error::TensorShape { index, .. } => defmt::write!(f, "TensorShape({=u32})", index),
            Error::TensorBounds { index } => defmt::write!(f, "TensorBounds({=u32})", index),
            Error::NonFiniteWeight { what } => defmt::write!(f, "NonFiniteWeight({=str})", what),
            Error::NonFiniteTensor { index, element } => {
                defmt::write!(f, "NonFiniteTensor({=u32}, {=u32})", index, element)
            }
            Error::Misaligned { what, align } => {
                defmt::write!(f, "Misaligned({=str}, {=u32})", what, align)
            }
            Error::ArenaTooSmall { needed, got } => {
                defmt::write!(f, "ArenaTooSmall({=u64}, {=u64})", needed, got)
            }
            Error::InputSize {
                what,
                expected,
                got,
            } => {
                defmt::write!(f, "InputSize({=str}, {=u32}, {=u32})", what, expected, got)
            }
            Error::NonFiniteInput { what, index } => {
                defmt::write!(f, "NonFiniteInput({=str}, {=u32})", what, index)
            }
            Error::NoChunkInProgress => defmt::write!(f, "NoChunkInProgress"),
            Error::UnknownCamera => defmt::write!(f, "UnknownCamera"),
            Error::NoObservation => defmt::write!(f, "NoObservation"),
            Error::Unsigned => defmt::write!(f, "Unsigned"),
            Error::UntrustedSigner { key_id } => {
                defmt::write!(f, "UntrustedSigner({=u64:x})", key_id)
            }
            Error::BadSignature => defmt::write!(f, "BadSignature"),
            Error::SignatureSection { reason } => {
                defmt::write!(f, "SignatureSection({=str})", reason)
            }
            Error::UnsupportedSignature {
                signature_alg,
                hash_alg,
            } => defmt::write!(
                f,
                "UnsupportedSignature({=u8}, {=u8})",
                signature_alg,
                hash_alg
            ),
            Error::RevokedSigner { key_id } => {
                defmt::write!(f, "RevokedSigner({=u64:x})", key_id)
            }
            Error::Rollback { counter, minimum } => {
                defmt::write!(f, "Rollback({=u32}, {=u32})", counter, minimum)
            }
            Error::WrongPolicy => defmt::write!(f, "WrongPolicy"),
            Error::WeightsCorrupted { offset, len } => {
                defmt::write!(f, "WeightsCorrupted({=u64}, {=u32})", offset, len)
            }
        }
    }
}
