//! The opaque policy object (`wrist_policy`) the caller provides storage for, and the checks
//! every call on it makes: a live handle, not poisoned, outputs not overlapping what it
//! borrows.

use core::mem::align_of;
use core::ptr::{self, addr_of};

use wrist_runtime::Policy;

use crate::buffers::Span;
use crate::panic_guard::guarded;
use crate::status::{code, wrist_status, Fail};

/// An opaque policy, constructed in caller storage by `wrist_policy_init`.
pub struct wrist_policy {
    pub(crate) magic: u64,
    pub(crate) poisoned: bool,
    pub(crate) last: Option<Fail>,
    /// Address ranges the policy borrows (storage, blob, arena): outputs must not overlap them.
    pub(crate) borrowed: [Span; 3],
    pub(crate) policy: Policy<'static>,
}

pub(crate) const MAGIC: u64 = u64::from_le_bytes(*b"WRISTpol");
pub(crate) const DEAD: u64 = u64::from_le_bytes(*b"wristDED");

/// The live policy at `p`, checked: non-NULL, aligned, initialised and not finalised.
pub(crate) unsafe fn handle<'h>(p: *mut wrist_policy) -> Result<&'h mut wrist_policy, Fail> {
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
pub(crate) unsafe fn with_policy(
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

/// Checks output spans against the buffers the policy borrows.
pub(crate) fn no_overlap(h: &wrist_policy, outs: &[Span], what: &'static str) -> Result<(), Fail> {
    if outs
        .iter()
        .any(|o| h.borrowed.iter().any(|b| b.overlaps(*o)))
    {
        return Err(Fail::Overlap(what));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{wrist_policy_fini, wrist_policy_init, wrist_policy_last_error, wrist_reset};
    use core::mem::size_of;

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
}
