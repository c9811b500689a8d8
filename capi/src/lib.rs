//! # wrist-capi
//!
//! The C API of the wrist runtime, for Linux controllers written in C or C++ (ROS 2 nodes,
//! vendor SDKs): `libwrist_capi.a` / `libwrist_capi.so` and the header `capi/include/wrist.h`
//! (generated from this file by cbindgen; `docs/c-api.md` is the guide).
//!
//! Rules every function keeps:
//! - **No heap.** The policy object, its arena and every output live in memory the caller
//!   provides; no call allocates (tested with a counting allocator, `tests/no_alloc.rs`).
//! - **No panic crosses the boundary.** Every body runs under `catch_unwind`; a panic (a bug in
//!   wrist) returns [`wrist_status::WRIST_ERR_PANIC`] and poisons the policy it ran on.
//! - **Every pointer is checked** for NULL and for its type's alignment, every length is
//!   passed explicitly, and every buffer is checked not to overlap the ones it must not alias.
//!   A pointer may be NULL only where its length is 0 (or where a function says so).
//! - **Errors are codes plus text.** Each call returns a [`wrist_status`];
//!   [`wrist_status_str`] names it and [`wrist_policy_last_error`] (or the `err_buf` of the
//!   functions that run before a policy exists) gives the runtime's full message.
#![deny(missing_docs)]
#![allow(non_camel_case_types)]
#![warn(clippy::all)]

use core::ffi::{c_char, c_void};
use core::fmt::{self, Write};
use core::mem::{align_of, size_of};
use core::ptr::{self, addr_of, addr_of_mut};
use std::panic::{catch_unwind, AssertUnwindSafe};

use wrist_runtime::blob::Trust;
use wrist_runtime::config::{MAX_CAMERAS, MAX_OBS_STEPS};
use wrist_runtime::kernels::{self, Path};
use wrist_runtime::normalize::unnormalize_vec;
use wrist_runtime::{Error, Observation, Policy};

/// Most cameras a model has (frames per observation).
pub const WRIST_MAX_CAMERAS: usize = 4;
/// Most observation steps a model has (observations per `wrist_predict_chunk` window).
pub const WRIST_MAX_OBS_STEPS: usize = 8;
/// Alignment the blob must have, in bytes.
pub const WRIST_BLOB_ALIGN: usize = 4;
/// Alignment the arena must have, in bytes.
pub const WRIST_ARENA_ALIGN: usize = 4;
/// Bytes of an Ed25519 public key (`wrist_policy_init_trusted`'s keys).
pub const WRIST_KEY_LEN: usize = 32;
/// Bytes of a policy identity (`wrist_policy_init_trusted`'s `policy_id`).
pub const WRIST_POLICY_ID_LEN: usize = 16;

// The header's constants are literals (cbindgen does not evaluate paths): the runtime's values.
const _: () = {
    assert!(WRIST_MAX_CAMERAS == MAX_CAMERAS);
    assert!(WRIST_MAX_OBS_STEPS == MAX_OBS_STEPS);
    assert!(WRIST_BLOB_ALIGN == wrist_runtime::blob::BLOB_ALIGN);
    assert!(WRIST_POLICY_ID_LEN == wrist_runtime::signature::POLICY_ID_LEN);
    assert!(WRIST_KEY_LEN == size_of::<wrist_runtime::signature::PublicKey>());
};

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

/// The instruction set the kernels use (process-wide: `wrist_set_kernel_path`).
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum wrist_kernel_path {
    /// The best path this CPU has (the default): AVX-512, else AVX2, else NEON, else portable.
    WRIST_KERNEL_AUTO = 0,
    /// Portable code (what a firmware image without target features runs).
    WRIST_KERNEL_PORTABLE = 1,
    /// x86_64 AVX2 + FMA + F16C.
    WRIST_KERNEL_AVX2 = 2,
    /// x86_64 AVX-512F.
    WRIST_KERNEL_AVX512 = 3,
    /// aarch64 NEON.
    WRIST_KERNEL_NEON = 4,
}

/// A policy's dimensions (`wrist_policy_dims`); every length an input or output must have
/// follows from them.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct wrist_dims {
    /// Robot state values per observation (`state_len`).
    pub state_dim: usize,
    /// Environment state values per observation (`env_len`; 0 for a model without one).
    pub env_state_dim: usize,
    /// Values per action (`action_len`).
    pub action_dim: usize,
    /// Cameras: frames per observation (`n_images`; 0 for a model without one).
    pub n_cameras: usize,
    /// Frame height in pixels (0 without a camera).
    pub image_height: usize,
    /// Frame width in pixels (0 without a camera).
    pub image_width: usize,
    /// Bytes per frame (`image_len`): height × width × 3, u8 HWC RGB, row-major (0 without a
    /// camera).
    pub frame_bytes: usize,
    /// Actions per denoised chunk.
    pub horizon: usize,
    /// Observations the model conditions on (the `wrist_predict_chunk` window).
    pub n_obs_steps: usize,
    /// Actions executed per chunk (`wrist_select_action` computes a chunk every this many calls).
    pub n_action_steps: usize,
    /// horizon × action_dim: the noise length and the `wrist_predict_chunk` output length.
    pub chunk_len: usize,
}

/// One observation for `wrist_predict_chunk`: one frame per camera, the raw robot state and
/// the raw environment state. A pointer may be NULL where its length is 0.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct wrist_observation {
    /// `n_images` pointers to frames of `image_len` bytes each, in the model's camera order.
    pub images: *const *const u8,
    /// Frames (the model's camera count).
    pub n_images: usize,
    /// Bytes per frame (`wrist_dims.frame_bytes`).
    pub image_len: usize,
    /// `state_len` raw state values.
    pub state: *const f32,
    /// Values of `state` (`wrist_dims.state_dim`).
    pub state_len: usize,
    /// `env_len` raw environment state values.
    pub env_state: *const f32,
    /// Values of `env_state` (`wrist_dims.env_state_dim`).
    pub env_len: usize,
}

/// An opaque policy, constructed in caller storage by `wrist_policy_init`.
pub struct wrist_policy {
    magic: u64,
    poisoned: bool,
    last: Option<Fail>,
    /// Address ranges the policy borrows (storage, blob, arena): outputs must not overlap them.
    borrowed: [Span; 3],
    policy: Policy<'static>,
}

const MAGIC: u64 = u64::from_le_bytes(*b"WRISTpol");
const DEAD: u64 = u64::from_le_bytes(*b"wristDED");

/// What went wrong in a call: a runtime error or a check of the C boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fail {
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
    fn status(&self) -> wrist_status {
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

/// Writes formatted text into a C buffer: as much as fits, cut at a UTF-8 character boundary,
/// always NUL-terminated (when the buffer has room for the NUL); counts the full length.
struct CBuf<'b> {
    buf: &'b mut [u8],
    at: usize,
    total: usize,
    cut: bool,
}

impl<'b> CBuf<'b> {
    fn new(buf: &'b mut [u8]) -> Self {
        CBuf {
            buf,
            at: 0,
            total: 0,
            cut: false,
        }
    }
    /// Writes the terminating NUL; returns the full length of the text (without the NUL).
    fn finish(self) -> usize {
        if let Some(b) = self.buf.get_mut(self.at) {
            *b = 0;
        }
        self.total
    }
}

impl Write for CBuf<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.total = self.total.saturating_add(s.len());
        if self.cut {
            return Ok(());
        }
        // room for the text, keeping one byte for the NUL
        let room = self.buf.len().saturating_sub(1).saturating_sub(self.at);
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.at..self.at + n].copy_from_slice(&s.as_bytes()[..n]);
        self.at += n;
        if n < s.len() {
            self.cut = true;
        }
        Ok(())
    }
}

/// Writes `text` into `buf` (`len` bytes; nothing when `buf` is NULL or `len` is 0); the full
/// length. The buffer was checked by the caller or is (NULL, any).
unsafe fn write_text(buf: *mut c_char, len: usize, text: &dyn fmt::Display) -> usize {
    let out: &mut [u8] = match bytes_mut(buf.cast::<u8>(), len, "err_buf") {
        Ok(b) => b,
        Err(_) => &mut [],
    };
    let mut w = CBuf::new(out);
    let _ = write!(w, "{text}");
    w.finish()
}

/// An address range [start, end).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct Span {
    start: usize,
    end: usize,
}

impl Span {
    fn of<T>(s: &[T]) -> Span {
        let start = s.as_ptr() as usize;
        Span {
            start,
            end: start + core::mem::size_of_val(s),
        }
    }
    fn overlaps(self, o: Span) -> bool {
        self.start < self.end && o.start < o.end && self.start < o.end && o.start < self.end
    }
}

/// Checks (pointer, length) for a slice of `T`: a NULL or any pointer with length 0 is the
/// empty slice; otherwise non-NULL, aligned for `T`, and not running past the address space.
fn check_raw<T>(p: *const T, len: usize, what: &'static str) -> Result<bool, Fail> {
    if len == 0 {
        return Ok(false);
    }
    if p.is_null() {
        return Err(Fail::Null(what));
    }
    if !(p as usize).is_multiple_of(align_of::<T>()) {
        return Err(Fail::Misaligned {
            what,
            align: align_of::<T>(),
        });
    }
    let size = size_of::<T>().max(1);
    match len.checked_mul(size) {
        Some(bytes)
            if bytes <= isize::MAX as usize && (p as usize).checked_add(bytes).is_some() =>
        {
            Ok(true)
        }
        _ => Err(Fail::TooLong(what)),
    }
}

/// The address range of (pointer, length) of `T`s, checked as [`check_raw`] does (empty for
/// length 0), before any reference to it exists.
fn raw_span<T>(p: *const T, len: usize, what: &'static str) -> Result<Span, Fail> {
    if !check_raw(p, len, what)? {
        return Ok(Span::default());
    }
    let start = p as usize;
    Ok(Span {
        start,
        end: start + len * size_of::<T>(),
    })
}

/// A caller slice (see [`check_raw`]); the caller guarantees `len` valid `T`s at `p`.
unsafe fn slice<'s, T>(p: *const T, len: usize, what: &'static str) -> Result<&'s [T], Fail> {
    Ok(if check_raw(p, len, what)? {
        // SAFETY: non-NULL, aligned, in the address space; valid for `len` per the contract.
        unsafe { core::slice::from_raw_parts(p, len) }
    } else {
        &[]
    })
}

/// A caller output slice (see [`check_raw`]).
unsafe fn slice_mut<'s, T>(p: *mut T, len: usize, what: &'static str) -> Result<&'s mut [T], Fail> {
    Ok(if check_raw(p, len, what)? {
        // SAFETY: as `slice`; writable and unaliased per the contract (overlaps are checked by
        // the callers against the buffers they know of).
        unsafe { core::slice::from_raw_parts_mut(p, len) }
    } else {
        &mut []
    })
}

unsafe fn bytes_mut<'s>(p: *mut u8, len: usize, what: &'static str) -> Result<&'s mut [u8], Fail> {
    unsafe { slice_mut(p, len, what) }
}

/// Runs `f` under `catch_unwind`: a panic becomes `Fail::Panic(name)`.
fn guarded<R>(name: &'static str, f: impl FnOnce() -> Result<R, Fail>) -> Result<R, Fail> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(_) => Err(Fail::Panic(name)),
    }
}

/// Runs `f` under `catch_unwind` for a function returning a plain value: `fallback` on panic.
fn guarded_value<R>(fallback: R, f: impl FnOnce() -> R) -> R {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

fn code(r: Result<(), Fail>) -> wrist_status {
    match r {
        Ok(()) => wrist_status::WRIST_OK,
        Err(e) => e.status(),
    }
}

/// The live policy at `p`, checked: non-NULL, aligned, initialised and not finalised.
unsafe fn handle<'h>(p: *mut wrist_policy) -> Result<&'h mut wrist_policy, Fail> {
    if p.is_null() {
        return Err(Fail::Null("policy"));
    }
    if !(p as usize).is_multiple_of(align_of::<wrist_policy>()) {
        return Err(Fail::Misaligned {
            what: "policy",
            align: align_of::<wrist_policy>(),
        });
    }
    // SAFETY: aligned and non-NULL; the caller passes storage it gave wrist_policy_init (only
    // the magic field is read before anything else is assumed).
    if unsafe { ptr::read(addr_of!((*p).magic)) } != MAGIC {
        return Err(Fail::Handle);
    }
    // SAFETY: the magic says wrist_policy_init constructed a policy here, not yet finalised.
    Ok(unsafe { &mut *p })
}

/// Runs `f` on the live policy at `p` under `catch_unwind`; records a failure as the policy's
/// last error (a panic also poisons it).
unsafe fn with_policy(
    p: *mut wrist_policy,
    name: &'static str,
    f: impl FnOnce(&mut wrist_policy) -> Result<(), Fail>,
) -> wrist_status {
    let r = guarded(name, || {
        // SAFETY: per this function's contract.
        let h = unsafe { handle(p) }?;
        if h.poisoned {
            h.last = Some(Fail::Poisoned);
            return Err(Fail::Poisoned);
        }
        let r = guarded(name, || f(&mut *h));
        if let Err(e) = r {
            if matches!(e, Fail::Panic(_)) {
                h.poisoned = true;
            }
            h.last = Some(e);
        }
        r
    });
    code(r)
}

/// Bytes of the opaque policy object (`wrist_policy`) the caller provides storage for.
#[no_mangle]
pub extern "C" fn wrist_policy_storage_size() -> usize {
    guarded_value(0, size_of::<wrist_policy>)
}

/// Alignment, in bytes, the policy storage must have.
#[no_mangle]
pub extern "C" fn wrist_policy_storage_align() -> usize {
    guarded_value(0, align_of::<wrist_policy>)
}

/// The library version (`"0.1.0"`), a static NUL-terminated string.
#[no_mangle]
pub extern "C" fn wrist_version() -> *const c_char {
    guarded_value(ptr::null(), || {
        concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
    })
}

/// The name of a status code (`"ok"`, `"null pointer"`, …), a static NUL-terminated string;
/// `"unknown status code"` for a value that is not a `wrist_status`.
#[no_mangle]
pub extern "C" fn wrist_status_str(code: i32) -> *const c_char {
    guarded_value(c"unknown status code".as_ptr(), || {
        let s: &'static core::ffi::CStr = match code {
            0 => c"ok",
            1 => c"null pointer",
            2 => c"misaligned buffer",
            3 => c"policy storage too small",
            4 => c"arena too small",
            5 => c"invalid argument",
            6 => c"not a live policy",
            7 => c"malformed blob",
            8 => c"blob checksum mismatch",
            9 => c"non-finite weight in blob",
            10 => c"blob is not signed",
            11 => c"blob signed by an untrusted key",
            12 => c"blob signature does not verify",
            13 => c"malformed or unsupported signature section",
            14 => c"blob signed by a revoked key",
            15 => c"blob security counter below the minimum (rollback)",
            16 => c"blob signed for another policy",
            17 => c"wrong input or output size",
            18 => c"non-finite input",
            19 => c"blob bytes changed since load",
            20 => c"kernel path not available",
            21 => c"runtime error",
            22 => c"internal panic",
            _ => c"unknown status code",
        };
        s.as_ptr()
    })
}

/// Checks the blob (all of `wrist_policy_init`'s validation: checksum, header, tensor table)
/// and writes the arena bytes it needs into `*out`. The blob must be `WRIST_BLOB_ALIGN`-aligned.
/// `err_buf` (`err_len` bytes, may be NULL when `err_len` is 0) receives the error text,
/// NUL-terminated and truncated to fit, or "" on success.
///
/// # Safety
/// `blob` points to `blob_len` readable bytes; `out` to a writable `size_t`; `err_buf` to
/// `err_len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn wrist_arena_size(
    blob: *const u8,
    blob_len: usize,
    out: *mut usize,
    err_buf: *mut c_char,
    err_len: usize,
) -> wrist_status {
    let r = guarded("wrist_arena_size", || {
        let out = unsafe { slice_mut(out, 1, "out") }?;
        let out = out.first_mut().ok_or(Fail::Null("out"))?;
        let blob = unsafe { slice(blob, blob_len, "blob") }?;
        *out = Policy::arena_bytes(blob)?;
        Ok(())
    });
    unsafe { report(r, err_buf, err_len) }
}

/// Writes the text of `r` (or "") into the error buffer; the status of `r`.
unsafe fn report(r: Result<(), Fail>, err_buf: *mut c_char, err_len: usize) -> wrist_status {
    guarded_value((), || match &r {
        Ok(()) => {
            unsafe { write_text(err_buf, err_len, &"") };
        }
        Err(e) => {
            unsafe { write_text(err_buf, err_len, e) };
        }
    });
    code(r)
}

/// Trust settings for `init_common` (raw, checked there).
struct RawTrust {
    keys: *const [u8; 32],
    n_keys: usize,
    revoked: *const [u8; 32],
    n_revoked: usize,
    min_counter: u32,
    policy_id: *const u8,
}

#[allow(clippy::too_many_arguments)]
unsafe fn init_common(
    name: &'static str,
    storage: *mut c_void,
    storage_len: usize,
    blob: *const u8,
    blob_len: usize,
    arena: *mut c_void,
    arena_len: usize,
    trust: Option<RawTrust>,
    out: *mut *mut wrist_policy,
    err_buf: *mut c_char,
    err_len: usize,
) -> wrist_status {
    let r = guarded(name, || {
        let out = unsafe { slice_mut(out, 1, "out") }?;
        let out = out.first_mut().ok_or(Fail::Null("out"))?;
        *out = ptr::null_mut();
        let need = size_of::<wrist_policy>();
        if storage.is_null() {
            return Err(Fail::Null("storage"));
        }
        if storage_len < need {
            return Err(Fail::StorageTooSmall {
                needed: need,
                got: storage_len,
            });
        }
        let storage = storage.cast::<wrist_policy>();
        check_raw(storage, 1, "storage")?;
        let blob = unsafe { slice(blob, blob_len, "blob") }?;
        let arena = unsafe { bytes_mut(arena.cast::<u8>(), arena_len, "arena") }?;
        let st = Span {
            start: storage as usize,
            end: storage as usize + need,
        };
        let (bs, ars) = (Span::of(blob), Span::of(arena));
        if st.overlaps(bs) || st.overlaps(ars) {
            return Err(Fail::Overlap("storage"));
        }
        if bs.overlaps(ars) {
            return Err(Fail::Overlap("arena"));
        }
        let policy = match trust {
            None => Policy::new(blob, arena)?,
            Some(t) => {
                let keys = unsafe { slice(t.keys, t.n_keys, "keys") }?;
                let revoked = unsafe { slice(t.revoked, t.n_revoked, "revoked") }?;
                let id = if t.policy_id.is_null() {
                    None
                } else {
                    let b = unsafe { slice(t.policy_id, WRIST_POLICY_ID_LEN, "policy_id") }?;
                    let mut id = [0u8; WRIST_POLICY_ID_LEN];
                    id.copy_from_slice(b);
                    Some(id)
                };
                let trust = Trust {
                    keys,
                    revoked,
                    min_counter: t.min_counter,
                    policy_id: id,
                };
                Policy::new_trusted(blob, arena, &trust)?
            }
        };
        // SAFETY: storage is non-NULL, aligned and `need` bytes long (checked above); the
        // fields are written one by one (the policy is large), the magic last.
        unsafe {
            ptr::write(addr_of_mut!((*storage).policy), policy);
            ptr::write(addr_of_mut!((*storage).poisoned), false);
            ptr::write(addr_of_mut!((*storage).last), None);
            ptr::write(addr_of_mut!((*storage).borrowed), [st, bs, ars]);
            ptr::write(addr_of_mut!((*storage).magic), MAGIC);
        }
        *out = storage;
        Ok(())
    });
    unsafe { report(r, err_buf, err_len) }
}

/// Constructs a policy from `blob` in caller `storage` and writes its pointer into `*out`
/// (NULL on failure).
///
/// - `storage`: at least `wrist_policy_storage_size()` bytes, aligned to
///   `wrist_policy_storage_align()`.
/// - `blob`: the policy blob (`wrist convert`), `WRIST_BLOB_ALIGN` (4)-aligned; the weights are
///   read from it in place.
/// - `arena`: at least `wrist_arena_size(blob)` bytes, `WRIST_ARENA_ALIGN` (4)-aligned (64 is
///   better for the caches); every activation lives there.
///
/// The three must not overlap, and the caller keeps them alive, unmoved and (blob, arena)
/// unmodified until `wrist_policy_fini`. `err_buf` (`err_len` bytes, may be NULL when
/// `err_len` is 0) receives the error text, NUL-terminated and truncated to fit, or "".
///
/// # Safety
/// Each pointer points to as many valid bytes as its length says, and the buffers stay valid
/// as above.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_init(
    storage: *mut c_void,
    storage_len: usize,
    blob: *const u8,
    blob_len: usize,
    arena: *mut c_void,
    arena_len: usize,
    out: *mut *mut wrist_policy,
    err_buf: *mut c_char,
    err_len: usize,
) -> wrist_status {
    unsafe {
        init_common(
            "wrist_policy_init",
            storage,
            storage_len,
            blob,
            blob_len,
            arena,
            arena_len,
            None,
            out,
            err_buf,
            err_len,
        )
    }
}

/// `wrist_policy_init` for a blob that must be signed (`wrist sign`) by one of `n_keys`
/// trusted Ed25519 public keys (`keys`, 32 bytes each), none of the `n_revoked` keys of
/// `revoked`, with a signed security counter of at least `min_counter` and, when `policy_id`
/// is not NULL, signed for that policy identity (`WRIST_POLICY_ID_LEN` = 16 bytes, the name
/// zero-padded). The signature is checked before anything else, and the arena is not touched
/// for a refused blob: `WRIST_ERR_UNSIGNED`, `WRIST_ERR_UNTRUSTED_SIGNER`,
/// `WRIST_ERR_REVOKED_SIGNER`, `WRIST_ERR_BAD_SIGNATURE`, `WRIST_ERR_SIGNATURE_FORMAT`,
/// `WRIST_ERR_ROLLBACK` or `WRIST_ERR_WRONG_POLICY`. The key arrays are only read during
/// the call.
///
/// # Safety
/// As `wrist_policy_init`; `keys` and `revoked` point to `n_keys` / `n_revoked` keys (may be
/// NULL when the count is 0), `policy_id` to 16 bytes or is NULL.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_init_trusted(
    storage: *mut c_void,
    storage_len: usize,
    blob: *const u8,
    blob_len: usize,
    arena: *mut c_void,
    arena_len: usize,
    keys: *const [u8; 32],
    n_keys: usize,
    revoked: *const [u8; 32],
    n_revoked: usize,
    min_counter: u32,
    policy_id: *const u8,
    out: *mut *mut wrist_policy,
    err_buf: *mut c_char,
    err_len: usize,
) -> wrist_status {
    unsafe {
        init_common(
            "wrist_policy_init_trusted",
            storage,
            storage_len,
            blob,
            blob_len,
            arena,
            arena_len,
            Some(RawTrust {
                keys,
                n_keys,
                revoked,
                n_revoked,
                min_counter,
                policy_id,
            }),
            out,
            err_buf,
            err_len,
        )
    }
}

/// Drops the policy in place (the storage, blob and arena are the caller's again). A NULL
/// pointer is a no-op (`WRIST_OK`); a pointer that is not a live policy is
/// `WRIST_ERR_INVALID_HANDLE` (a second `wrist_policy_fini` on the same storage, say).
///
/// # Safety
/// `p` is NULL or the pointer `wrist_policy_init` set, its storage still valid.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_fini(p: *mut wrist_policy) -> wrist_status {
    code(guarded("wrist_policy_fini", || {
        if p.is_null() {
            return Ok(());
        }
        unsafe { handle(p) }?;
        // SAFETY: a live policy (checked); dropped once: the magic is cleared right after.
        unsafe {
            ptr::write(addr_of_mut!((*p).magic), DEAD);
            ptr::drop_in_place(addr_of_mut!((*p).policy));
            ptr::drop_in_place(addr_of_mut!((*p).last));
        }
        Ok(())
    }))
}

/// Writes the policy's dimensions into `*out`.
///
/// # Safety
/// `p` is a policy pointer (checked); `out` points to a writable `wrist_dims`.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_dims(
    p: *mut wrist_policy,
    out: *mut wrist_dims,
) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_policy_dims", |h| {
            no_overlap(h, &[raw_span(out, 1, "out")?], "out")?;
            let out = slice_mut(out, 1, "out")?;
            let out = out.first_mut().ok_or(Fail::Null("out"))?;
            let c = h.policy.config();
            let cams = (c.n_cameras > 0) as usize;
            *out = wrist_dims {
                state_dim: c.state_dim as usize,
                env_state_dim: c.env_state_dim as usize,
                action_dim: c.action_dim as usize,
                n_cameras: c.n_cameras as usize,
                // a model without a camera has a placeholder frame size: 0 here
                image_height: cams * c.image.height as usize,
                image_width: cams * c.image.width as usize,
                frame_bytes: cams * c.image.frame_bytes(),
                horizon: c.horizon as usize,
                n_obs_steps: c.n_obs_steps as usize,
                n_action_steps: c.n_action_steps as usize,
                chunk_len: c.chunk_len(),
            };
            Ok(())
        })
    }
}

/// Writes camera `index`'s feature key (e.g. `observation.images.wrist`: frames come in this
/// order) into `buf` (`len` bytes), NUL-terminated; `WRIST_ERR_INPUT_SIZE` for an index
/// past the camera count, `WRIST_ERR_INVALID_ARGUMENT` when the key does not fit.
///
/// # Safety
/// `p` is a policy pointer (checked); `buf` points to `len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn wrist_camera_key(
    p: *mut wrist_policy,
    index: usize,
    buf: *mut c_char,
    len: usize,
) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_camera_key", |h| {
            no_overlap(h, &[raw_span(buf, len, "buf")?], "buf")?;
            let out = bytes_mut(buf.cast::<u8>(), len, "buf")?;
            let n = h.policy.config().n_cameras as usize;
            let key = h.policy.camera_keys().nth(index).ok_or(Error::InputSize {
                what: "camera index (must be below the camera count)",
                expected: n as u32,
                got: index.min(u32::MAX as usize) as u32,
            })?;
            if key.len() >= out.len() {
                return Err(Fail::Invalid("camera key: the buffer is too small"));
            }
            out[..key.len()].copy_from_slice(key.as_bytes());
            out[key.len()] = 0;
            Ok(())
        })
    }
}

/// Checks output spans against the buffers the policy borrows.
fn no_overlap(h: &wrist_policy, outs: &[Span], what: &'static str) -> Result<(), Fail> {
    if outs
        .iter()
        .any(|o| h.borrowed.iter().any(|b| b.overlaps(*o)))
    {
        return Err(Fail::Overlap(what));
    }
    Ok(())
}

/// Frames of one observation: `n` pointers at `images`, each `len` bytes, into `out`.
unsafe fn frames(
    images: *const *const u8,
    n: usize,
    len: usize,
    n_cameras: usize,
    out: &mut [&[u8]; MAX_CAMERAS],
) -> Result<usize, Fail> {
    let ptrs = unsafe { slice(images, n, "images") }?;
    if n > MAX_CAMERAS {
        return Err(Error::InputSize {
            what: "camera frames",
            expected: n_cameras as u32,
            got: n.min(u32::MAX as usize) as u32,
        }
        .into());
    }
    for (o, &p) in out.iter_mut().zip(ptrs) {
        *o = unsafe { slice(p, len, "image") }?;
    }
    Ok(n)
}

/// LeRobot `select_action`: pushes one observation and writes the next action, unnormalised
/// (`action_len` = `action_dim` values), into `action`. A chunk is computed every
/// `n_action_steps` calls (the first after `wrist_reset`), from `noise` (`noise_len` =
/// `chunk_len` values, normalised space) or, when `noise` is NULL (and `noise_len` 0), from the
/// built-in generator (`wrist_set_seed`). `images`: `n_images` (the camera count) pointers to
/// frames of `image_len` (`frame_bytes`) bytes, u8 HWC RGB; `state`: `state_len` raw values;
/// `env_state`: `env_len` raw values (NULL and 0 for a model without one). Nothing changes
/// on error: `WRIST_ERR_INPUT_SIZE` for a wrong length, `WRIST_ERR_NON_FINITE_INPUT` for
/// NaN/inf in the state, environment state or noise.
///
/// # Safety
/// `p` is a policy pointer (checked); every pointer points to as many valid elements as its
/// length says; `action` does not overlap any input.
#[no_mangle]
pub unsafe extern "C" fn wrist_select_action(
    p: *mut wrist_policy,
    images: *const *const u8,
    n_images: usize,
    image_len: usize,
    state: *const f32,
    state_len: usize,
    env_state: *const f32,
    env_len: usize,
    noise: *const f32,
    noise_len: usize,
    action: *mut f32,
    action_len: usize,
) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_select_action", |h| {
            let nc = h.policy.config().n_cameras as usize;
            let mut fr: [&[u8]; MAX_CAMERAS] = [&[]; MAX_CAMERAS];
            let n = frames(images, n_images, image_len, nc, &mut fr)?;
            let state = slice(state, state_len, "state")?;
            let env = slice(env_state, env_len, "env_state")?;
            let noise = if noise.is_null() && noise_len == 0 {
                None
            } else {
                Some(slice(noise, noise_len, "noise")?)
            };
            let a = raw_span(action, action_len, "action")?;
            let ins = [
                Span::of(state),
                Span::of(env),
                noise.map_or(Span::default(), Span::of),
                Span::of(slice(images, n_images, "images")?),
            ];
            if ins.iter().any(|s| s.overlaps(a)) || fr[..n].iter().any(|f| Span::of(f).overlaps(a))
            {
                return Err(Fail::Overlap("action"));
            }
            no_overlap(h, &[a], "action")?;
            let action = slice_mut(action, action_len, "action")?;
            let obs = Observation {
                images: &fr[..n],
                state,
                env_state: env,
            };
            h.policy.select_action(&obs, noise, action)?;
            Ok(())
        })
    }
}

/// LeRobot `predict_action_chunk` on `window` (`n_window` = `n_obs_steps` observations,
/// oldest first) from `noise` (`noise_len` = `chunk_len` values, normalised space; required):
/// writes the chunk (`chunk_len` = horizon × action_dim values, row-major by action) into
/// `chunk`, normalised as the model outputs it when `unnormalized` is 0, else unnormalised
/// with the blob's action statistics (as LeRobot's postprocessor does; `wrist_select_action`
/// returns actions from rows `n_obs_steps − 1 …` of it). The action queue is not touched.
///
/// # Safety
/// `p` is a policy pointer (checked); `window` points to `n_window` observations whose
/// pointers are valid as `wrist_observation` says; `chunk` does not overlap any input.
#[no_mangle]
pub unsafe extern "C" fn wrist_predict_chunk(
    p: *mut wrist_policy,
    window: *const wrist_observation,
    n_window: usize,
    noise: *const f32,
    noise_len: usize,
    chunk: *mut f32,
    chunk_len: usize,
    unnormalized: i32,
) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_predict_chunk", |h| {
            let cfg = h.policy.config();
            let (nc, n_obs) = (cfg.n_cameras as usize, cfg.n_obs_steps as usize);
            let a_dim = cfg.action_dim as usize;
            let raw = slice(window, n_window, "window")?;
            if n_window > MAX_OBS_STEPS {
                return Err(Error::InputSize {
                    what: "observation window",
                    expected: n_obs as u32,
                    got: n_window.min(u32::MAX as usize) as u32,
                }
                .into());
            }
            if noise.is_null() {
                return Err(Fail::Null("noise"));
            }
            let noise = slice(noise, noise_len, "noise")?;
            let c = raw_span(chunk, chunk_len, "chunk")?;
            no_overlap(h, &[c], "chunk")?;
            if Span::of(noise).overlaps(c) || Span::of(raw).overlaps(c) {
                return Err(Fail::Overlap("chunk"));
            }
            let mut fr: [[&[u8]; MAX_CAMERAS]; MAX_OBS_STEPS] = [[&[]; MAX_CAMERAS]; MAX_OBS_STEPS];
            let mut counts = [0usize; MAX_OBS_STEPS];
            let mut lows: [(&[f32], &[f32]); MAX_OBS_STEPS] = [(&[], &[]); MAX_OBS_STEPS];
            for (i, o) in raw.iter().enumerate() {
                counts[i] = frames(o.images, o.n_images, o.image_len, nc, &mut fr[i])?;
                let st = slice(o.state, o.state_len, "window state")?;
                let env = slice(o.env_state, o.env_len, "window env_state")?;
                let ptrs = slice(o.images, o.n_images, "window images")?;
                let frames_overlap = fr[i][..counts[i]].iter().any(|f| Span::of(f).overlaps(c));
                if frames_overlap
                    || [Span::of(st), Span::of(env), Span::of(ptrs)]
                        .iter()
                        .any(|s| s.overlaps(c))
                {
                    return Err(Fail::Overlap("chunk"));
                }
                lows[i] = (st, env);
            }
            let mut w = [Observation {
                images: &[],
                state: &[],
                env_state: &[],
            }; MAX_OBS_STEPS];
            for i in 0..n_window {
                w[i] = Observation {
                    images: &fr[i][..counts[i]],
                    state: lows[i].0,
                    env_state: lows[i].1,
                };
            }
            let out = slice_mut(chunk, chunk_len, "chunk")?;
            h.policy.predict_chunk(&w[..n_window], noise, out)?;
            if unnormalized != 0 {
                let norm = &h.policy.header().norm.action;
                for row in out.chunks_exact_mut(a_dim.max(1)) {
                    unnormalize_vec(norm, row);
                }
            }
            Ok(())
        })
    }
}

/// Clears the observation and action queues (call on every environment reset): the next
/// `wrist_select_action` computes a chunk.
///
/// # Safety
/// `p` is a policy pointer (checked).
#[no_mangle]
pub unsafe extern "C" fn wrist_reset(p: *mut wrist_policy) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_reset", |h| {
            h.policy.reset();
            Ok(())
        })
    }
}

/// Reseeds the built-in noise generator (`wrist_select_action` with NULL noise).
///
/// # Safety
/// `p` is a policy pointer (checked).
#[no_mangle]
pub unsafe extern "C" fn wrist_set_seed(p: *mut wrist_policy, seed: u64) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_set_seed", |h| {
            h.policy.set_seed(seed);
            Ok(())
        })
    }
}

/// Writes the number of actions still queued (0: the next `wrist_select_action` computes a
/// chunk) into `*out`.
///
/// # Safety
/// `p` is a policy pointer (checked); `out` points to a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn wrist_queued_actions(
    p: *mut wrist_policy,
    out: *mut usize,
) -> wrist_status {
    unsafe {
        with_policy(p, "wrist_queued_actions", |h| {
            no_overlap(h, &[raw_span(out, 1, "out")?], "out")?;
            let out = slice_mut(out, 1, "out")?;
            let out = out.first_mut().ok_or(Fail::Null("out"))?;
            *out = h.policy.queued_actions();
            Ok(())
        })
    }
}

/// Writes the full text of the error of the policy's most recent failing call into `buf`
/// (`len` bytes; may be NULL when `len` is 0), NUL-terminated, truncated to fit at a UTF-8
/// character boundary; "" when no call has failed. Returns the length of the whole text
/// (without the NUL), as `snprintf` does: the text was cut when that is ≥ `len`. For a `p`
/// that is not a live policy it writes why; for a `buf` overlapping the policy's storage, blob
/// or arena it writes nothing and returns 0.
///
/// # Safety
/// `p` is a policy pointer (checked); `buf` points to `len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_last_error(
    p: *mut wrist_policy,
    buf: *mut c_char,
    len: usize,
) -> usize {
    guarded_value(0, || {
        let span = raw_span(buf, len, "buf").unwrap_or_default();
        let fail = match unsafe { handle(p) } {
            Ok(h) => {
                if h.borrowed.iter().any(|b| b.overlaps(span)) {
                    return 0;
                }
                h.last
            }
            Err(e) => Some(e),
        };
        match fail {
            Some(e) => unsafe { write_text(buf, len, &e) },
            None => unsafe { write_text(buf, len, &"") },
        }
    })
}

/// Chooses the kernels' instruction set, process-wide (every policy, from its next call on;
/// set it before running policies, not while another thread runs one). `WRIST_KERNEL_AUTO`
/// picks the best this CPU has. `WRIST_ERR_UNSUPPORTED` (and no change) for a path this
/// machine or build lacks, `WRIST_ERR_INVALID_ARGUMENT` for a value that is not a
/// `wrist_kernel_path`. The paths agree to rounding only (they fuse multiply-adds and sum
/// in other orders); the portable path gives the bits of a firmware image without target
/// features.
#[no_mangle]
pub extern "C" fn wrist_set_kernel_path(path: i32) -> wrist_status {
    code(guarded("wrist_set_kernel_path", || {
        let p = match path {
            0 => [Path::Avx512, Path::Avx2, Path::Neon, Path::Portable]
                .into_iter()
                .find(|p| p.available())
                .unwrap_or(Path::Portable),
            1 => Path::Portable,
            2 => Path::Avx2,
            3 => Path::Avx512,
            4 => Path::Neon,
            _ => return Err(Fail::Invalid("not a wrist_kernel_path value")),
        };
        if kernels::set_path(p) {
            Ok(())
        } else {
            Err(Fail::Unsupported(path))
        }
    }))
}

/// The kernel path in use.
#[no_mangle]
pub extern "C" fn wrist_get_kernel_path() -> wrist_kernel_path {
    guarded_value(
        wrist_kernel_path::WRIST_KERNEL_PORTABLE,
        || match kernels::path() {
            Path::Portable => wrist_kernel_path::WRIST_KERNEL_PORTABLE,
            Path::Avx2 => wrist_kernel_path::WRIST_KERNEL_AVX2,
            Path::Avx512 => wrist_kernel_path::WRIST_KERNEL_AVX512,
            Path::Neon => wrist_kernel_path::WRIST_KERNEL_NEON,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_the_panic_status() {
        let r: Result<(), Fail> = guarded("f", || panic!("boom"));
        assert_eq!(r, Err(Fail::Panic("f")));
        assert_eq!(code(r), wrist_status::WRIST_ERR_PANIC);
    }

    /// A panic inside a policy call: `WRIST_ERR_PANIC`, the text says so, and the policy
    /// refuses every later call (but fini) as poisoned.
    #[test]
    fn a_panic_in_a_policy_call_poisons_the_policy() {
        let (_tmp, blob) = wrist_tests::tiny_checkpoint().unwrap();
        let blob = wrist_convert::AlignedBytes::from_slice(&blob);
        let need = Policy::arena_bytes(blob.as_slice()).unwrap();
        let mut arena = wrist_convert::AlignedBytes::zeroed(need);
        let mut storage = wrist_convert::AlignedBytes::zeroed(size_of::<wrist_policy>());
        let mut p = ptr::null_mut();
        let mut buf = [0u8; 256];
        let text = |b: &[u8]| {
            let n = b.iter().position(|&c| c == 0).unwrap();
            std::string::String::from_utf8(b[..n].to_vec()).unwrap()
        };
        unsafe {
            let s = wrist_policy_init(
                storage.as_mut_slice().as_mut_ptr().cast(),
                size_of::<wrist_policy>(),
                blob.as_slice().as_ptr(),
                blob.as_slice().len(),
                arena.as_mut_slice().as_mut_ptr().cast(),
                need,
                &mut p,
                ptr::null_mut(),
                0,
            );
            assert_eq!(s, wrist_status::WRIST_OK);
            let s = with_policy(p, "wrist_test_call", |_| panic!("injected"));
            assert_eq!(s, wrist_status::WRIST_ERR_PANIC);
            wrist_policy_last_error(p, buf.as_mut_ptr().cast(), buf.len());
            assert!(text(&buf).starts_with("internal error: wrist_test_call panicked"));
            assert_eq!(wrist_reset(p), wrist_status::WRIST_ERR_PANIC);
            wrist_policy_last_error(p, buf.as_mut_ptr().cast(), buf.len());
            assert!(text(&buf).starts_with("the policy is poisoned"));
            assert_eq!(wrist_policy_fini(p), wrist_status::WRIST_OK);
        }
    }

    #[test]
    fn the_text_writer_truncates_at_a_char_boundary_and_terminates() {
        let mut b = [0xffu8; 6];
        let mut w = CBuf::new(&mut b);
        for piece in ["ab", "…", "c"] {
            let _ = w.write_str(piece);
        }
        assert_eq!(w.finish(), 6);
        // "ab…" needs 5 bytes + NUL = 6: fits exactly up to "ab…"? 2 + 3 = 5 ≤ 5.
        assert_eq!(&b, b"ab\xe2\x80\xa6\0");
        let mut b = [0xffu8; 4];
        let mut w = CBuf::new(&mut b);
        for piece in ["ab", "…", "c"] {
            let _ = w.write_str(piece);
        }
        assert_eq!(w.finish(), 6);
        assert_eq!(&b[..3], b"ab\0");
        let mut none: [u8; 0] = [];
        let w = CBuf::new(&mut none);
        assert_eq!(w.finish(), 0);
    }
}
