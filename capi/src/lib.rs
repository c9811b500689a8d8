//! # wrist-capi
//!
//! The C API of the wrist runtime, for Linux controllers written in C or C++ (ROS 2 nodes,
//! vendor SDKs): `libwrist_capi.a` / `libwrist_capi.so` and the header `capi/include/wrist.h`
//! (generated from this crate's source by cbindgen; `docs/c-api.md` is the guide).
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

// cbindgen writes the functions in the order it reads them, module by module in the order of
// these declarations: keep that order (one declaration per group, so rustfmt keeps it too).

// Fixed sizes and alignments.
mod limits;

// Status codes and the failures they report.
mod status;

// Checks of caller pointers and lengths.
mod buffers;

// The catch_unwind guard of every call.
mod panic_guard;

// The opaque policy object and the checks of a handle.
mod handle;

// Calls that need no policy.
mod info;

// wrist_arena_size, wrist_policy_init(_trusted), wrist_policy_fini.
mod lifecycle;

// wrist_policy_dims, wrist_camera_key.
mod dims;

// wrist_select_action, wrist_predict_chunk and the queue controls.
mod inference;

// Error text and wrist_policy_last_error.
mod error_text;

// wrist_set_kernel_path, wrist_get_kernel_path.
mod kernel_path;

pub use dims::{wrist_camera_key, wrist_dims, wrist_policy_dims};
pub use error_text::wrist_policy_last_error;
pub use handle::wrist_policy;
pub use inference::{
    wrist_observation, wrist_predict_chunk, wrist_queued_actions, wrist_reset, wrist_select_action,
    wrist_set_seed,
};
pub use info::{
    wrist_policy_storage_align, wrist_policy_storage_size, wrist_status_str, wrist_version,
};
pub use kernel_path::{wrist_get_kernel_path, wrist_kernel_path, wrist_set_kernel_path};
pub use lifecycle::{
    wrist_arena_size, wrist_policy_fini, wrist_policy_init, wrist_policy_init_trusted,
};
pub use limits::{
    WRIST_ARENA_ALIGN, WRIST_BLOB_ALIGN, WRIST_KEY_LEN, WRIST_MAX_CAMERAS, WRIST_MAX_OBS_STEPS,
    WRIST_POLICY_ID_LEN,
};
pub use status::wrist_status;
