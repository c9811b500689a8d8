//! A policy's life: the arena size a blob needs, constructing a policy in caller storage
//! (`wrist_policy_init`, and `wrist_policy_init_trusted` for signed blobs) and dropping it
//! (`wrist_policy_fini`).

use core::ffi::{c_char, c_void};
use core::mem::size_of;
use core::ptr::{self, addr_of_mut};

use wrist_runtime::blob::Trust;
use wrist_runtime::Policy;

use crate::buffers::{bytes_mut, check_raw, slice, slice_mut, Span};
use crate::error_text::write_text;
use crate::handle::{handle, wrist_policy, DEAD, MAGIC};
use crate::limits::WRIST_POLICY_ID_LEN;
use crate::panic_guard::{guarded, guarded_value};
use crate::status::{code, wrist_status, Fail};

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
