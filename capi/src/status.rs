//! Status codes (`wrist_status`) and the failures they report: a runtime error or a check of
//! the C boundary, with the text `wrist_policy_last_error` gives.

use core::fmt;

use wrist_runtime::Error;

/// What a call did: `WRIST_OK` (0), or why it failed. One code per family of runtime errors;
/// the full text is `wrist_policy_last_error` (or the `err_buf` of the functions that run
/// before a policy exists).
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum wrist_status {
    /// Success.
    WRIST_OK = 0,
    /// A pointer that must not be NULL is NULL.
    WRIST_ERR_NULL_POINTER = 1,
    /// A buffer is not aligned as required (the blob and the arena to 4 bytes, the policy
    /// storage to `wrist_policy_storage_align()`, float buffers to 4, pointer arrays to the
    /// pointer size).
    WRIST_ERR_MISALIGNED = 2,
    /// The policy storage is smaller than `wrist_policy_storage_size()`.
    WRIST_ERR_STORAGE_TOO_SMALL = 3,
    /// The arena is smaller than `wrist_arena_size` says.
    WRIST_ERR_ARENA_TOO_SMALL = 4,
    /// An argument is out of range, or buffers overlap that must not.
    WRIST_ERR_INVALID_ARGUMENT = 5,
    /// The policy pointer is not a live policy (never initialised, or finalised).
    WRIST_ERR_INVALID_HANDLE = 6,
    /// The blob is malformed: truncated, bad magic, unsupported version, undecodable or
    /// inconsistent header, tensor table not matching the config.
    WRIST_ERR_BLOB_FORMAT = 7,
    /// The blob's CRC-32 does not match its bytes (corrupt or modified).
    WRIST_ERR_CHECKSUM = 8,
    /// A stored weight is NaN or infinite.
    WRIST_ERR_NON_FINITE_WEIGHT = 9,
    /// A signed blob was required and this one is not signed.
    WRIST_ERR_UNSIGNED = 10,
    /// The blob is signed by a key that is not trusted.
    WRIST_ERR_UNTRUSTED_SIGNER = 11,
    /// The signature does not verify (the blob or the signature was altered).
    WRIST_ERR_BAD_SIGNATURE = 12,
    /// The signature section is malformed or uses an unsupported algorithm.
    WRIST_ERR_SIGNATURE_FORMAT = 13,
    /// The blob is signed by a revoked key.
    WRIST_ERR_REVOKED_SIGNER = 14,
    /// The blob's security counter is below the minimum (anti-rollback).
    WRIST_ERR_ROLLBACK = 15,
    /// The blob is signed for another policy identity.
    WRIST_ERR_WRONG_POLICY = 16,
    /// An input or output has the wrong number of elements.
    WRIST_ERR_INPUT_SIZE = 17,
    /// An input (state, environment state, noise) holds NaN or an infinity.
    WRIST_ERR_NON_FINITE_INPUT = 18,
    /// A byte of the blob changed since it was loaded.
    WRIST_ERR_WEIGHTS_CORRUPTED = 19,
    /// The kernel path asked for is not available on this machine or build.
    WRIST_ERR_UNSUPPORTED = 20,
    /// Any other runtime error (the text says which).
    WRIST_ERR_OTHER = 21,
    /// wrist panicked (a bug): the call was abandoned and the policy it ran on is poisoned
    /// (every later call on it but `wrist_policy_fini` returns this code).
    WRIST_ERR_PANIC = 22,
}

/// What went wrong in a call: a runtime error or a check of the C boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Fail {
    Runtime(Error),
    Null(&'static str),
    Misaligned { what: &'static str, align: usize },
    TooLong(&'static str),
    Overlap(&'static str),
    StorageTooSmall { needed: usize, got: usize },
    Handle,
    Unsupported(i32),
    Invalid(&'static str),
    Panic(&'static str),
    Poisoned,
}

impl From<Error> for Fail {
    fn from(e: Error) -> Self {
        Fail::Runtime(e)
    }
}

impl fmt::Display for Fail {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Fail::Runtime(ref e) => fmt::Display::fmt(e, f),
            Fail::Null(what) => write!(f, "{what} is NULL"),
            Fail::Misaligned { what, align } => write!(f, "{what} must be aligned to {align} bytes"),
            Fail::TooLong(what) => write!(f, "{what}: the length runs past the address space"),
            Fail::Overlap(what) => write!(f, "{what} overlaps a buffer it must not alias"),
            Fail::StorageTooSmall { needed, got } => write!(
                f,
                "policy storage too small: needs {needed} bytes (wrist_policy_storage_size), {got} given"
            ),
            Fail::Handle => write!(
                f,
                "not a live policy: the pointer was not set by wrist_policy_init, or wrist_policy_fini ran on it"
            ),
            Fail::Unsupported(p) => write!(
                f,
                "kernel path {p} is not available on this machine or build"
            ),
            Fail::Invalid(why) => f.write_str(why),
            Fail::Panic(func) => write!(
                f,
                "internal error: {func} panicked (a bug in wrist); the call was abandoned and the policy is poisoned"
            ),
            Fail::Poisoned => write!(
                f,
                "the policy is poisoned by an earlier panic: finalise it and initialise a new one"
            ),
        }
    }
}

impl Fail {
    pub(crate) fn status(&self) -> wrist_status {
        use wrist_status::*;
        match self {
            Fail::Runtime(e) => status_of(e),
            Fail::Null(_) => WRIST_ERR_NULL_POINTER,
            Fail::Misaligned { .. } => WRIST_ERR_MISALIGNED,
            Fail::TooLong(_) | Fail::Overlap(_) | Fail::Invalid(_) => WRIST_ERR_INVALID_ARGUMENT,
            Fail::StorageTooSmall { .. } => WRIST_ERR_STORAGE_TOO_SMALL,
            Fail::Handle => WRIST_ERR_INVALID_HANDLE,
            Fail::Unsupported(_) => WRIST_ERR_UNSUPPORTED,
            Fail::Panic(_) | Fail::Poisoned => WRIST_ERR_PANIC,
        }
    }
}

/// The status code of a runtime error.
fn status_of(e: &Error) -> wrist_status {
    use wrist_status::*;
    match e {
        Error::Truncated { .. }
        | Error::BadMagic
        | Error::UnsupportedVersion { .. }
        | Error::HeaderDecode(_)
        | Error::InvalidField { .. }
        | Error::TensorCount { .. }
        | Error::TensorName { .. }
        | Error::TensorShape { .. }
        | Error::TensorBounds { .. } => WRIST_ERR_BLOB_FORMAT,
        Error::Checksum { .. } => WRIST_ERR_CHECKSUM,
        Error::NonFiniteWeight { .. } | Error::NonFiniteTensor { .. } => {
            WRIST_ERR_NON_FINITE_WEIGHT
        }
        Error::Misaligned { .. } => WRIST_ERR_MISALIGNED,
        Error::ArenaTooSmall { .. } => WRIST_ERR_ARENA_TOO_SMALL,
        Error::InputSize { .. } => WRIST_ERR_INPUT_SIZE,
        Error::NonFiniteInput { .. } => WRIST_ERR_NON_FINITE_INPUT,
        Error::Unsigned => WRIST_ERR_UNSIGNED,
        Error::UntrustedSigner { .. } => WRIST_ERR_UNTRUSTED_SIGNER,
        Error::BadSignature => WRIST_ERR_BAD_SIGNATURE,
        Error::SignatureSection { .. } | Error::UnsupportedSignature { .. } => {
            WRIST_ERR_SIGNATURE_FORMAT
        }
        Error::RevokedSigner { .. } => WRIST_ERR_REVOKED_SIGNER,
        Error::Rollback { .. } => WRIST_ERR_ROLLBACK,
        Error::WrongPolicy => WRIST_ERR_WRONG_POLICY,
        Error::WeightsCorrupted { .. } => WRIST_ERR_WEIGHTS_CORRUPTED,
        _ => WRIST_ERR_OTHER,
    }
}

/// The status of a call's result: `WRIST_OK` or the failure's code.
pub(crate) fn code(r: Result<(), Fail>) -> wrist_status {
    match r {
        Ok(()) => wrist_status::WRIST_OK,
        Err(e) => e.status(),
    }
}
