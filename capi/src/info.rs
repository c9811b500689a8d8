//! What needs no policy: the policy object's size and alignment, the library version and the
//! names of the status codes.

use core::ffi::c_char;
use core::mem::{align_of, size_of};
use core::ptr;

use crate::handle::wrist_policy;
use crate::panic_guard::guarded_value;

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
