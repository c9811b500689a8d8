//! The C API through the rlib: every pointer, alignment, size and trust check returns its own
//! status code (never a panic, never OK for bad input), the error texts are the runtime's,
//! and the results are the runtime's bits.

mod common;

use common::*;
use std::collections::BTreeSet;
use std::ptr;
use wrist_capi::wrist_status::*;
use wrist_capi::*;
use wrist_convert::AlignedBytes;
use wrist_runtime::Error;

#[test]
fn storage_size_align_version_and_status_strings() {
    assert!(wrist_policy_storage_size() >= std::mem::size_of::<wrist_runtime::Policy<'static>>());
    let a = wrist_policy_storage_align();
    assert!(a.is_power_of_two() && a >= 8, "align {a}");
    assert_eq!(cstr(wrist_version()), env!("CARGO_PKG_VERSION"));
    let mut seen = BTreeSet::new();
    for c in 0..=22 {
        let s = cstr(wrist_status_str(c));
        assert_ne!(s, "unknown status code", "code {c}");
        assert!(seen.insert(s.clone()), "code {c}: {s} repeats");
    }
    assert_eq!(cstr(wrist_status_str(WRIST_OK as i32)), "ok");
    assert_eq!(
        cstr(wrist_status_str(WRIST_ERR_PANIC as i32)),
        "internal panic"
    );
    for c in [23, -1, i32::MIN, i32::MAX] {
        assert_eq!(cstr(wrist_status_str(c)), "unknown status code");
    }
}

#[test]
fn null_pointers_are_refused() {
    let b = AlignedBytes::from_slice(blob());
    let bl = b.as_slice();
    let mut need = 0usize;
    let mut err = [0u8; 256];
    unsafe {
        assert_eq!(
            wrist_arena_size(ptr::null(), bl.len(), &mut need, ptr::null_mut(), 0),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(
            wrist_arena_size(
                bl.as_ptr(),
                bl.len(),
                ptr::null_mut(),
                err.as_mut_ptr().cast(),
                256
            ),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(text(&err), "out is NULL");
        // a NULL error buffer with a length is ignored, not written
        assert_eq!(
            wrist_arena_size(ptr::null(), 5, &mut need, ptr::null_mut(), 64),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(
            wrist_arena_size(bl.as_ptr(), bl.len(), &mut need, ptr::null_mut(), 0),
            WRIST_OK
        );
    }
    let mut storage = AlignedBytes::zeroed(wrist_policy_storage_size());
    let mut arena = AlignedBytes::zeroed(need);
    let st = storage.as_mut_slice().as_mut_ptr().cast();
    let sl = wrist_policy_storage_size();
    let ar = arena.as_mut_slice().as_mut_ptr().cast();
    let mut p: *mut wrist_policy = ptr::null_mut();
    let e = err.as_mut_ptr().cast();
    unsafe {
        let expect = |msg: &str, s: wrist_status, err: &[u8]| {
            assert_eq!(s, WRIST_ERR_NULL_POINTER, "{msg}");
            assert_eq!(text(err), msg);
        };
        let s = wrist_policy_init(
            ptr::null_mut(),
            sl,
            bl.as_ptr(),
            bl.len(),
            ar,
            need,
            &mut p,
            e,
            256,
        );
        expect("storage is NULL", s, &err);
        let s = wrist_policy_init(st, sl, ptr::null(), bl.len(), ar, need, &mut p, e, 256);
        expect("blob is NULL", s, &err);
        let s = wrist_policy_init(
            st,
            sl,
            bl.as_ptr(),
            bl.len(),
            ptr::null_mut(),
            need,
            &mut p,
            e,
            256,
        );
        expect("arena is NULL", s, &err);
        let s = wrist_policy_init(
            st,
            sl,
            bl.as_ptr(),
            bl.len(),
            ar,
            need,
            ptr::null_mut(),
            e,
            256,
        );
        expect("out is NULL", s, &err);
        let s = wrist_policy_init_trusted(
            st,
            sl,
            bl.as_ptr(),
            bl.len(),
            ar,
            need,
            ptr::null(),
            1,
            ptr::null(),
            0,
            0,
            ptr::null(),
            &mut p,
            e,
            256,
        );
        expect("keys is NULL", s, &err);
        assert!(p.is_null());
        // An empty arena (NULL, 0) is an arena too small, not a NULL pointer.
        assert_eq!(
            wrist_policy_init(
                st,
                sl,
                bl.as_ptr(),
                bl.len(),
                ptr::null_mut(),
                0,
                &mut p,
                e,
                256
            ),
            WRIST_ERR_ARENA_TOO_SMALL
        );
        // Every function taking a policy refuses NULL.
        let np: *mut wrist_policy = ptr::null_mut();
        let mut d = wrist_dims::default();
        let mut a = [0f32; 2];
        let mut q = 0usize;
        assert_eq!(wrist_policy_dims(np, &mut d), WRIST_ERR_NULL_POINTER);
        assert_eq!(wrist_reset(np), WRIST_ERR_NULL_POINTER);
        assert_eq!(wrist_set_seed(np, 1), WRIST_ERR_NULL_POINTER);
        assert_eq!(wrist_queued_actions(np, &mut q), WRIST_ERR_NULL_POINTER);
        assert_eq!(
            wrist_camera_key(np, 0, err.as_mut_ptr().cast(), 256),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(
            wrist_select_action(
                np,
                ptr::null(),
                0,
                0,
                ptr::null(),
                0,
                ptr::null(),
                0,
                ptr::null(),
                0,
                a.as_mut_ptr(),
                2
            ),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(
            wrist_predict_chunk(np, ptr::null(), 0, ptr::null(), 0, a.as_mut_ptr(), 2, 0),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(wrist_policy_fini(np), WRIST_OK, "fini(NULL) is a no-op");
        assert_eq!(last_error(np), "policy is NULL");
    }
    // NULL buffers of a live policy's calls.
    let l = loaded();
    let d = l.dims;
    let inp = step_inputs(&d, 0);
    let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
    let mut act = vec![0f32; d.action_dim];
    let call = |images: *const *const u8,
                image: Option<*const u8>,
                state: *const f32,
                noise: (*const f32, usize),
                action: *mut f32| {
        let one = [image.unwrap_or(ptrs[0])];
        let images = if image.is_some() {
            one.as_ptr()
        } else {
            images
        };
        unsafe {
            wrist_select_action(
                l.p,
                images,
                d.n_cameras,
                d.frame_bytes,
                state,
                d.state_dim,
                ptr::null(),
                0,
                noise.0,
                noise.1,
                action,
                d.action_dim,
            )
        }
    };
    let z = noise(&d);
    let sp = inp.state.as_ptr();
    let ap = act.as_mut_ptr();
    let nul = (ptr::null(), 0);
    let check = |msg: &str, s: wrist_status| {
        assert_eq!(s, WRIST_ERR_NULL_POINTER, "{msg}");
        assert_eq!(last_error(l.p), msg);
    };
    check("images is NULL", call(ptr::null(), None, sp, nul, ap));
    check(
        "image is NULL",
        call(ptrs.as_ptr(), Some(ptr::null()), sp, nul, ap),
    );
    check(
        "state is NULL",
        call(ptrs.as_ptr(), None, ptr::null(), nul, ap),
    );
    check(
        "noise is NULL",
        call(ptrs.as_ptr(), None, sp, (ptr::null(), z.len()), ap),
    );
    check(
        "action is NULL",
        call(
            ptrs.as_ptr(),
            None,
            sp,
            (z.as_ptr(), z.len()),
            ptr::null_mut(),
        ),
    );
    let mut chunk = vec![0f32; d.chunk_len];
    let w: Vec<StepInputs> = (0..d.n_obs_steps).map(|s| step_inputs(&d, s)).collect();
    unsafe {
        assert_eq!(
            wrist_predict_chunk(
                l.p,
                ptr::null(),
                d.n_obs_steps,
                z.as_ptr(),
                z.len(),
                chunk.as_mut_ptr(),
                chunk.len(),
                0
            ),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(last_error(l.p), "window is NULL");
        let mut dd = wrist_dims::default();
        assert_eq!(
            wrist_policy_dims(l.p, ptr::null_mut()),
            WRIST_ERR_NULL_POINTER
        );
        assert_eq!(wrist_policy_dims(l.p, &mut dd), WRIST_OK);
        assert_eq!(dd, d);
    }
    // predict_chunk needs its noise
    let ptrs0: Vec<*const u8> = w[0].frames.iter().map(|f| f.as_ptr()).collect();
    let o = wrist_observation {
        images: ptrs0.as_ptr(),
        n_images: 1,
        image_len: d.frame_bytes,
        state: w[0].state.as_ptr(),
        state_len: d.state_dim,
        env_state: ptr::null(),
        env_len: 0,
    };
    let win = vec![o; d.n_obs_steps];
    unsafe {
        assert_eq!(
            wrist_predict_chunk(
                l.p,
                win.as_ptr(),
                win.len(),
                ptr::null(),
                0,
                chunk.as_mut_ptr(),
                chunk.len(),
                0
            ),
            WRIST_ERR_NULL_POINTER
        );
    }
    assert_eq!(last_error(l.p), "noise is NULL");
    // and with everything valid the same call works
    assert_eq!(select(l.p, &inp, Some(&z), &mut act), WRIST_OK);
}

#[test]
fn misaligned_buffers_are_refused() {
    let b = blob();
    let mut need = 0usize;
    let ab = AlignedBytes::from_slice(b);
    unsafe {
        assert_eq!(
            wrist_arena_size(
                ab.as_slice().as_ptr(),
                b.len(),
                &mut need,
                ptr::null_mut(),
                0
            ),
            WRIST_OK
        );
    }
    // the blob one byte off 4-byte alignment
    let mut shifted = AlignedBytes::zeroed(b.len() + 1);
    shifted.as_mut_slice()[1..].copy_from_slice(b);
    let sb = &shifted.as_slice()[1..];
    let mut err = [0u8; 256];
    unsafe {
        assert_eq!(
            wrist_arena_size(
                sb.as_ptr(),
                sb.len(),
                &mut need,
                err.as_mut_ptr().cast(),
                256
            ),
            WRIST_ERR_MISALIGNED
        );
    }
    assert_eq!(text(&err), "blob must be aligned to 4 bytes");
    let align = wrist_policy_storage_align();
    let size = wrist_policy_storage_size();
    let mut storage = AlignedBytes::zeroed(size + 64);
    let mut arena = AlignedBytes::zeroed(need + 64);
    let mut p: *mut wrist_policy = ptr::null_mut();
    let mut init = |st: *mut u8, bl: &[u8], ar: *mut u8, err: &mut [u8]| unsafe {
        wrist_policy_init(
            st.cast(),
            size,
            bl.as_ptr(),
            bl.len(),
            ar.cast(),
            need,
            &mut p,
            err.as_mut_ptr().cast(),
            err.len(),
        )
    };
    let st = storage.as_mut_slice().as_mut_ptr();
    let ar = arena.as_mut_slice().as_mut_ptr();
    for off in [1, 2, 4, align / 2] {
        assert_eq!(
            init(st.wrapping_add(off), ab.as_slice(), ar, &mut err),
            WRIST_ERR_MISALIGNED,
            "storage +{off}"
        );
        assert_eq!(
            text(&err),
            format!("storage must be aligned to {align} bytes")
        );
    }
    assert_eq!(init(st, sb, ar, &mut err), WRIST_ERR_MISALIGNED);
    assert_eq!(text(&err), "blob must be aligned to 4 bytes");
    for off in [1, 2, 3] {
        assert_eq!(
            init(st, ab.as_slice(), ar.wrapping_add(off), &mut err),
            WRIST_ERR_MISALIGNED,
            "arena +{off}"
        );
        assert_eq!(text(&err), "arena must be aligned to 4 bytes");
    }
    // 4-byte alignment is enough for the arena
    assert_eq!(
        init(st, ab.as_slice(), ar.wrapping_add(4), &mut err),
        WRIST_OK
    );
    let live = p;
    unsafe {
        // a misaligned policy pointer, state, noise and action
        assert_eq!(
            wrist_reset(live.cast::<u8>().wrapping_add(1).cast()),
            WRIST_ERR_MISALIGNED
        );
        let d = {
            let mut d = wrist_dims::default();
            assert_eq!(wrist_policy_dims(live, &mut d), WRIST_OK);
            d
        };
        let inp = step_inputs(&d, 0);
        let mut fbuf = vec![0f32; 64];
        let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
        let odd = fbuf.as_mut_ptr().cast::<u8>().wrapping_add(1).cast::<f32>();
        let mut act = vec![0f32; d.action_dim];
        let s = wrist_select_action(
            live,
            ptrs.as_ptr(),
            1,
            d.frame_bytes,
            odd,
            d.state_dim,
            ptr::null(),
            0,
            ptr::null(),
            0,
            act.as_mut_ptr(),
            d.action_dim,
        );
        assert_eq!(s, WRIST_ERR_MISALIGNED);
        assert_eq!(last_error(live), "state must be aligned to 4 bytes");
        let s = wrist_select_action(
            live,
            ptrs.as_ptr(),
            1,
            d.frame_bytes,
            inp.state.as_ptr(),
            d.state_dim,
            ptr::null(),
            0,
            ptr::null(),
            0,
            odd,
            d.action_dim,
        );
        assert_eq!(s, WRIST_ERR_MISALIGNED);
        assert_eq!(last_error(live), "action must be aligned to 4 bytes");
        // a misaligned array of frame pointers
        let pbuf = [ptrs[0], ptrs[0]];
        let oddp = pbuf
            .as_ptr()
            .cast::<u8>()
            .wrapping_add(1)
            .cast::<*const u8>();
        let s = wrist_select_action(
            live,
            oddp,
            1,
            d.frame_bytes,
            inp.state.as_ptr(),
            d.state_dim,
            ptr::null(),
            0,
            ptr::null(),
            0,
            act.as_mut_ptr(),
            d.action_dim,
        );
        assert_eq!(s, WRIST_ERR_MISALIGNED);
        assert_eq!(wrist_policy_fini(live), WRIST_OK);
    }
}

#[test]
fn too_small_storage_and_arena_are_refused() {
    let ab = AlignedBytes::from_slice(blob());
    let bl = ab.as_slice();
    let mut need = 0usize;
    unsafe { wrist_arena_size(bl.as_ptr(), bl.len(), &mut need, ptr::null_mut(), 0) };
    assert_eq!(need, wrist_runtime::Policy::arena_bytes(bl).unwrap());
    let size = wrist_policy_storage_size();
    let mut storage = AlignedBytes::zeroed(size);
    let mut arena = AlignedBytes::zeroed(need);
    arena.as_mut_slice().fill(0xa5);
    let mut p: *mut wrist_policy = ptr::null_mut();
    let mut err = [0u8; 256];
    unsafe {
        let s = wrist_policy_init(
            storage.as_mut_slice().as_mut_ptr().cast(),
            size - 1,
            bl.as_ptr(),
            bl.len(),
            arena.as_mut_slice().as_mut_ptr().cast(),
            need,
            &mut p,
            err.as_mut_ptr().cast(),
            256,
        );
        assert_eq!(s, WRIST_ERR_STORAGE_TOO_SMALL);
        assert_eq!(
            text(&err),
            format!("policy storage too small: needs {size} bytes (wrist_policy_storage_size), {} given", size - 1)
        );
        let s = wrist_policy_init(
            storage.as_mut_slice().as_mut_ptr().cast(),
            size,
            bl.as_ptr(),
            bl.len(),
            arena.as_mut_slice().as_mut_ptr().cast(),
            need - 1,
            &mut p,
            err.as_mut_ptr().cast(),
            256,
        );
        assert_eq!(s, WRIST_ERR_ARENA_TOO_SMALL);
        assert_eq!(
            text(&err),
            Error::ArenaTooSmall {
                needed: need as u64,
                got: need as u64 - 1
            }
            .to_string()
        );
        assert!(p.is_null());
        assert!(
            storage.as_slice().iter().all(|&b| b == 0),
            "a failed init leaves the storage"
        );
        // exactly the sizes asked for load
        let s = wrist_policy_init(
            storage.as_mut_slice().as_mut_ptr().cast(),
            size,
            bl.as_ptr(),
            bl.len(),
            arena.as_mut_slice().as_mut_ptr().cast(),
            need,
            &mut p,
            err.as_mut_ptr().cast(),
            256,
        );
        assert_eq!(s, WRIST_OK);
        assert_eq!(p.cast::<u8>(), storage.as_mut_slice().as_mut_ptr());
        assert_eq!(wrist_policy_fini(p), WRIST_OK);
    }
}

/// `wrist_policy_init` on `bytes` in place, into reused storage and arena: the status and
/// the err_buf text (the policy is finalised again when it loads).
fn init_in_place(
    bytes: &[u8],
    storage: &mut AlignedBytes,
    arena: &mut AlignedBytes,
) -> (wrist_status, String) {
    let mut p = ptr::null_mut();
    let mut err = [0xffu8; 256];
    let s = unsafe {
        wrist_policy_init(
            storage.as_mut_slice().as_mut_ptr().cast(),
            storage.as_slice().len(),
            bytes.as_ptr(),
            bytes.len(),
            arena.as_mut_slice().as_mut_ptr().cast(),
            arena.as_slice().len(),
            &mut p,
            err.as_mut_ptr().cast(),
            err.len(),
        )
    };
    if s == WRIST_OK {
        assert_eq!(unsafe { wrist_policy_fini(p) }, WRIST_OK);
    } else {
        assert!(p.is_null());
    }
    (s, text(&err))
}

/// Truncations: every length through the preamble, header and tensor table and 4 KiB into
/// the weights, every length in the last 4 KiB, and 4096 lengths spread between (the test blob
/// has 52 MB of ResNet18 weights, so not every length: a length inside the weight section is
/// refused by the same framing check as its neighbours). Then the same truncations with the
/// preamble's weight length patched to fit and the CRC fixed, which reach the tensor table
/// checks. Corruptions: a spread of bytes, with the stored CRC (a checksum error) and with the
/// CRC fixed. Every case is an error code with a text (or, for a changed weight byte, a load),
/// never a panic.
#[test]
fn truncated_and_corrupt_blobs_are_error_codes() {
    let full = AlignedBytes::from_slice(blob());
    let b = full.as_slice();
    let n = b.len();
    let woff = u64::from_le_bytes(b[16..24].try_into().unwrap()) as usize;
    let need = wrist_runtime::Policy::arena_bytes(b).unwrap();
    println!("blob {n} bytes (weights from {woff}), arena {need} bytes");
    let mut storage = AlignedBytes::zeroed(wrist_policy_storage_size());
    let mut arena = AlignedBytes::zeroed(need);
    let lengths: BTreeSet<usize> = (0..woff + 4096)
        .chain(n - 4096..n)
        .chain((0..4096).map(|i| i * n / 4096))
        .collect();
    let mut codes = BTreeSet::new();
    for &len in &lengths {
        let mut got = usize::MAX;
        let mut err = [0u8; 64];
        let s = unsafe { wrist_arena_size(b.as_ptr(), len, &mut got, err.as_mut_ptr().cast(), 64) };
        assert!(
            s != WRIST_OK && s != WRIST_ERR_PANIC,
            "truncated to {len} bytes: {s:?}"
        );
        assert_eq!(got, usize::MAX, "{len}: *out untouched on error");
        assert!(!text(&err).is_empty());
        let (s2, msg) = init_in_place(&b[..len], &mut storage, &mut arena);
        assert_eq!(s2, s, "{len}: init and arena_size agree");
        assert!(!msg.is_empty());
        codes.insert(s as i32);
    }
    println!("{} truncations: codes {codes:?}", lengths.len());
    assert_eq!(init_in_place(b, &mut storage, &mut arena).0, WRIST_OK);
    // Truncated inside the weights, with the framing patched to agree and a valid CRC.
    let mut codes = BTreeSet::new();
    for i in 1..24 {
        let len = woff + 4 + i * (n - woff - 8) / 24;
        let mut t = AlignedBytes::from_slice(&b[..len]);
        let m = t.as_mut_slice();
        m[24..32].copy_from_slice(&((len - 4 - woff) as u64).to_le_bytes());
        wrist_tests::fix_crc(m);
        let (s, msg) = init_in_place(t.as_slice(), &mut storage, &mut arena);
        assert!(
            s != WRIST_OK && s != WRIST_ERR_PANIC && !msg.is_empty(),
            "{len}: {s:?}"
        );
        codes.insert(s as i32);
    }
    println!("truncated weight sections with a valid CRC: codes {codes:?}");
    // Corrupt bytes.
    let mut c = AlignedBytes::from_slice(b);
    let offsets: Vec<usize> = (0..48)
        .chain((0..48).map(|i| 48 + i * (woff - 48) / 48))
        .chain((0..16).map(|i| woff + i * (n - 4 - woff) / 16))
        .collect();
    let (mut fixed_ok, mut codes) = (0, BTreeSet::new());
    for &off in &offsets {
        let m = c.as_mut_slice();
        m[off] ^= 0x5a;
        if off % 3 == 0 {
            let (s, _) = init_in_place(c.as_slice(), &mut storage, &mut arena);
            assert!(s != WRIST_ERR_PANIC && s != WRIST_OK, "{off}: {s:?}");
            if off >= 32 {
                assert_eq!(s, WRIST_ERR_CHECKSUM, "byte {off}");
            }
        }
        wrist_tests::fix_crc(c.as_mut_slice());
        let (s, msg) = init_in_place(c.as_slice(), &mut storage, &mut arena);
        assert!(
            s != WRIST_ERR_PANIC && (s == WRIST_OK || !msg.is_empty()),
            "{off}: {s:?}"
        );
        fixed_ok += (s == WRIST_OK) as usize;
        codes.insert(s as i32);
        let m = c.as_mut_slice();
        m[off] ^= 0x5a;
        m[n - 4..].copy_from_slice(&b[n - 4..]);
    }
    println!(
        "{} corrupt bytes with the CRC fixed: codes {codes:?}, {fixed_ok} still load",
        offsets.len()
    );
}

#[test]
fn trusted_loading_refuses_each_case_with_its_code() {
    use wrist_tests::{other_signing_key, revoked_signing_key, test_signing_key};
    let tk = [test_signing_key().public()];
    let id = |s: &str| wrist_runtime::signature::policy_id(s).unwrap();
    let trusted = |keys, revoked, min_counter, policy_id| Load::Trusted {
        keys,
        revoked,
        min_counter,
        policy_id,
    };
    load(signed(), trusted(&tk, &[], 0, None)).expect("trusted key");
    load(signed(), trusted(&tk, &[], COUNTER, Some(id("tiny")))).expect("counter and identity");
    load(signed(), Load::Plain).expect("the untrusted loader takes a signed blob");
    let expect = |r: Result<Loaded, (wrist_status, String)>, s: wrist_status, e: Error| {
        let (got, msg) = r.err().expect("refused");
        assert_eq!(got, s);
        assert_eq!(msg, e.to_string());
    };
    expect(
        load(blob(), trusted(&tk, &[], 0, None)),
        WRIST_ERR_UNSIGNED,
        Error::Unsigned,
    );
    let by_other = sign(blob(), &other_signing_key(), COUNTER, Some("tiny"));
    expect(
        load(&by_other, trusted(&tk, &[], 0, None)),
        WRIST_ERR_UNTRUSTED_SIGNER,
        Error::UntrustedSigner {
            key_id: wrist_runtime::signature::key_id(&other_signing_key().public()),
        },
    );
    // no trusted key at all: nothing signed loads
    assert_eq!(
        load(signed(), trusted(&[], &[], 0, None)).err().unwrap().0,
        WRIST_ERR_UNTRUSTED_SIGNER
    );
    let both = [test_signing_key().public(), revoked_signing_key().public()];
    let rv = [revoked_signing_key().public()];
    let by_revoked = sign(blob(), &revoked_signing_key(), COUNTER, Some("tiny"));
    expect(
        load(&by_revoked, trusted(&both, &rv, 0, None)),
        WRIST_ERR_REVOKED_SIGNER,
        Error::RevokedSigner {
            key_id: wrist_runtime::signature::key_id(&revoked_signing_key().public()),
        },
    );
    load(signed(), trusted(&both, &rv, 0, None)).expect("the other key is not revoked");
    expect(
        load(signed(), trusted(&tk, &[], COUNTER + 1, None)),
        WRIST_ERR_ROLLBACK,
        Error::Rollback {
            counter: COUNTER,
            minimum: COUNTER + 1,
        },
    );
    expect(
        load(signed(), trusted(&tk, &[], 0, Some(id("pusht")))),
        WRIST_ERR_WRONG_POLICY,
        Error::WrongPolicy,
    );
    let s = signed().len() - wrist_runtime::signature::SIG_SECTION_LEN;
    let mut bad = signed().to_vec();
    bad[s + 100] ^= 0x40;
    expect(
        load(&bad, trusted(&tk, &[], 0, None)),
        WRIST_ERR_BAD_SIGNATURE,
        Error::BadSignature,
    );
    // a refused blob leaves the arena untouched is the runtime's promise; here: *out NULL
    // (checked by `load`) and the codes differ per case.
}

#[test]
fn wrong_sizes_and_non_finite_inputs_change_nothing() {
    let l = loaded();
    let d = l.dims;
    assert_eq!(
        (d.n_cameras, d.state_dim, d.action_dim, d.env_state_dim),
        (1, 2, 2, 0)
    );
    let z = noise(&d);
    let mut act = vec![0f32; d.action_dim];
    assert_eq!(last_error(l.p), "", "no error yet");
    let inp = step_inputs(&d, 0);
    let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
    let five = [ptrs[0]; 5];
    let nan = [f32::NAN, 1.0];
    let inf_noise: Vec<f32> = z
        .iter()
        .enumerate()
        .map(|(k, &v)| if k == 3 { f32::INFINITY } else { v })
        .collect();
    let env = [0.5f32];
    #[allow(clippy::type_complexity)]
    let cases: Vec<(
        &str,
        wrist_status,
        (&[*const u8], usize, &[f32], &[f32], &[f32], usize),
    )> = vec![
        (
            "camera frames: expected 1 elements, got 0",
            WRIST_ERR_INPUT_SIZE,
            (&[], d.frame_bytes, &inp.state, &[], &z, d.action_dim),
        ),
        (
            "camera frames: expected 1 elements, got 5",
            WRIST_ERR_INPUT_SIZE,
            (&five, d.frame_bytes, &inp.state, &[], &z, d.action_dim),
        ),
        (
            "image: expected 27648 elements, got 27647",
            WRIST_ERR_INPUT_SIZE,
            (&ptrs, d.frame_bytes - 1, &inp.state, &[], &z, d.action_dim),
        ),
        (
            "state: expected 2 elements, got 1",
            WRIST_ERR_INPUT_SIZE,
            (&ptrs, d.frame_bytes, &inp.state[..1], &[], &z, d.action_dim),
        ),
        (
            "environment state: expected 0 elements, got 1",
            WRIST_ERR_INPUT_SIZE,
            (&ptrs, d.frame_bytes, &inp.state, &env, &z, d.action_dim),
        ),
        (
            "state: element 0 is NaN or infinite",
            WRIST_ERR_NON_FINITE_INPUT,
            (&ptrs, d.frame_bytes, &nan, &[], &z, d.action_dim),
        ),
        (
            "noise: expected 32 elements, got 31",
            WRIST_ERR_INPUT_SIZE,
            (
                &ptrs,
                d.frame_bytes,
                &inp.state,
                &[],
                &z[..31],
                d.action_dim,
            ),
        ),
        (
            "noise: element 3 is NaN or infinite",
            WRIST_ERR_NON_FINITE_INPUT,
            (
                &ptrs,
                d.frame_bytes,
                &inp.state,
                &[],
                &inf_noise,
                d.action_dim,
            ),
        ),
        (
            "action output: expected 2 elements, got 1",
            WRIST_ERR_INPUT_SIZE,
            (&ptrs, d.frame_bytes, &inp.state, &[], &z, 1),
        ),
    ];
    assert_eq!(d.frame_bytes, 27648);
    assert_eq!(d.chunk_len, 32);
    for (msg, code, (imgs, ilen, st, en, nz, alen)) in cases {
        let s = unsafe {
            wrist_select_action(
                l.p,
                imgs.as_ptr(),
                imgs.len(),
                ilen,
                st.as_ptr(),
                st.len(),
                en.as_ptr(),
                en.len(),
                nz.as_ptr(),
                nz.len(),
                act.as_mut_ptr(),
                alen,
            )
        };
        assert_eq!(s, code, "{msg}");
        assert_eq!(last_error(l.p), msg);
        let mut q = 99;
        assert_eq!(unsafe { wrist_queued_actions(l.p, &mut q) }, WRIST_OK);
        assert_eq!(q, 0, "{msg}: nothing changed");
    }
    // After all that, the policy runs as a fresh one does.
    let fresh = loaded();
    let mut a2 = act.clone();
    for s in 0..=d.n_action_steps {
        let inp = step_inputs(&d, s);
        assert_eq!(select(l.p, &inp, Some(&z), &mut act), WRIST_OK);
        assert_eq!(select(fresh.p, &inp, Some(&z), &mut a2), WRIST_OK);
        assert_eq!(bits(&act), bits(&a2), "step {s}");
    }
    // The last error stays that of the last failing call.
    assert_eq!(last_error(l.p), "action output: expected 2 elements, got 1");
    // predict_chunk's sizes
    let w: Vec<StepInputs> = (0..d.n_obs_steps).map(|s| step_inputs(&d, s)).collect();
    let mut chunk = vec![0f32; d.chunk_len];
    assert_eq!(
        predict(l.p, &w[..1], &z, &mut chunk, false),
        WRIST_ERR_INPUT_SIZE
    );
    assert_eq!(
        last_error(l.p),
        "observation window: expected 2 elements, got 1"
    );
    let nine: Vec<StepInputs> = (0..9).map(|s| step_inputs(&d, s)).collect();
    assert_eq!(
        predict(l.p, &nine, &z, &mut chunk, false),
        WRIST_ERR_INPUT_SIZE
    );
    assert_eq!(
        last_error(l.p),
        "observation window: expected 2 elements, got 9"
    );
    assert_eq!(
        predict(l.p, &w, &z, &mut chunk[..31], false),
        WRIST_ERR_INPUT_SIZE
    );
    assert_eq!(
        last_error(l.p),
        "chunk output: expected 32 elements, got 31"
    );
    assert_eq!(
        predict(l.p, &w, &z[..1], &mut chunk, false),
        WRIST_ERR_INPUT_SIZE
    );
    assert_eq!(
        predict(l.p, &w, &inf_noise, &mut chunk, false),
        WRIST_ERR_NON_FINITE_INPUT
    );
    let mut wn = step_inputs(&d, 0);
    wn.state[1] = f32::NEG_INFINITY;
    let bad = [step_inputs(&d, 0), wn];
    assert_eq!(
        predict(l.p, &bad, &z, &mut chunk, false),
        WRIST_ERR_NON_FINITE_INPUT
    );
    assert_eq!(last_error(l.p), "state: element 1 is NaN or infinite");
    assert_eq!(predict(l.p, &w, &z, &mut chunk, false), WRIST_OK);
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn actions_and_chunks_are_the_runtime_bits() {
    let l = loaded();
    let d = l.dims;
    let want = rust_lines(blob());
    let z = noise(&d);
    let mut act = vec![0f32; d.action_dim];
    let hex = |v: &[f32]| {
        v.iter()
            .map(|x| format!(" {:08x}", x.to_bits()))
            .collect::<String>()
    };
    let mut got = Vec::new();
    assert_eq!(unsafe { wrist_reset(l.p) }, WRIST_OK);
    let mut first = Vec::new();
    for s in 0..=d.n_action_steps {
        assert_eq!(
            select(l.p, &step_inputs(&d, s), Some(&z), &mut act),
            WRIST_OK
        );
        got.push(format!("action {s}{}", hex(&act)));
        if s == 0 {
            first = act.clone();
        }
        let mut q = 0;
        unsafe { wrist_queued_actions(l.p, &mut q) };
        assert_eq!(q, (d.n_action_steps - 1 - s % d.n_action_steps), "step {s}");
    }
    let w: Vec<StepInputs> = (0..d.n_obs_steps).map(|s| step_inputs(&d, s)).collect();
    let mut chunk = vec![0f32; d.chunk_len];
    assert_eq!(predict(l.p, &w, &z, &mut chunk, false), WRIST_OK);
    got.push(format!("chunk normalized{}", hex(&chunk)));
    assert_eq!(predict(l.p, &w, &z, &mut chunk, true), WRIST_OK);
    got.push(format!("chunk unnormalized{}", hex(&chunk)));
    assert_eq!(got, want);
    // After a reset the window is n_obs_steps copies of the first observation: the
    // unnormalised chunk of that window has the first action at row n_obs_steps − 1.
    let copies: Vec<StepInputs> = (0..d.n_obs_steps).map(|_| step_inputs(&d, 0)).collect();
    assert_eq!(predict(l.p, &copies, &z, &mut chunk, true), WRIST_OK);
    let row = (d.n_obs_steps - 1) * d.action_dim;
    assert_eq!(bits(&chunk[row..row + d.action_dim]), bits(&first));
    // The generator's noise: the same seed gives the same actions, another seed others.
    let run = |seed: u64| {
        let l = loaded();
        unsafe { wrist_set_seed(l.p, seed) };
        let mut a = vec![0f32; d.action_dim];
        assert_eq!(select(l.p, &step_inputs(&d, 0), None, &mut a), WRIST_OK);
        bits(&a)
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn dims_camera_keys_and_the_last_error_buffer() {
    let l = loaded();
    let d = l.dims;
    let c = {
        let ab = AlignedBytes::from_slice(blob());
        wrist_runtime::blob::Blob::parse(ab.as_slice())
            .unwrap()
            .header
    };
    assert_eq!(d.horizon, c.model.horizon as usize);
    assert_eq!(d.n_obs_steps, c.model.n_obs_steps as usize);
    assert_eq!(d.n_action_steps, c.model.n_action_steps as usize);
    assert_eq!((d.image_height, d.image_width), (96, 96));
    assert_eq!(d.chunk_len, d.horizon * d.action_dim);
    let mut key = [0xffu8; 80];
    unsafe {
        assert_eq!(
            wrist_camera_key(l.p, 0, key.as_mut_ptr().cast(), key.len()),
            WRIST_OK
        );
        assert_eq!(text(&key), c.cameras[0].as_str());
        let n = c.cameras[0].len();
        assert_eq!(
            wrist_camera_key(l.p, 0, key.as_mut_ptr().cast(), n),
            WRIST_ERR_INVALID_ARGUMENT
        );
        assert_eq!(
            wrist_camera_key(l.p, 0, key.as_mut_ptr().cast(), n + 1),
            WRIST_OK
        );
        assert_eq!(
            wrist_camera_key(l.p, 1, key.as_mut_ptr().cast(), key.len()),
            WRIST_ERR_INPUT_SIZE
        );
        assert_eq!(
            last_error(l.p),
            "camera index (must be below the camera count): expected 1 elements, got 1"
        );
        assert_eq!(
            wrist_camera_key(l.p, usize::MAX, ptr::null_mut(), 0),
            WRIST_ERR_INPUT_SIZE
        );
    }
    // the last error, into buffers of every size: snprintf's contract
    let full = last_error(l.p);
    let mut buf = [0xffu8; 128];
    for len in 0..full.len() + 3 {
        buf.fill(0xff);
        let n = unsafe { wrist_policy_last_error(l.p, buf.as_mut_ptr().cast(), len) };
        assert_eq!(n, full.len());
        if len == 0 {
            assert_eq!(buf[0], 0xff, "nothing written into a 0-byte buffer");
            continue;
        }
        let t = text(&buf[..len]);
        assert_eq!(t, full[..(len - 1).min(full.len())]);
        assert_eq!(buf[len], 0xff, "nothing written past len");
    }
    assert_eq!(
        unsafe { wrist_policy_last_error(l.p, ptr::null_mut(), 0) },
        full.len()
    );
    // a message with a multi-byte character is cut at a character boundary
    let by_other = sign(blob(), &wrist_tests::other_signing_key(), COUNTER, None);
    let tk = [wrist_tests::test_signing_key().public()];
    let (_, msg) = load(
        &by_other,
        Load::Trusted {
            keys: &tk,
            revoked: &[],
            min_counter: 0,
            policy_id: None,
        },
    )
    .err()
    .unwrap();
    let ell = msg
        .find('…')
        .expect("the untrusted-signer text has an ellipsis");
    let b = AlignedBytes::from_slice(&by_other);
    let mut storage = AlignedBytes::zeroed(wrist_policy_storage_size());
    let mut arena = AlignedBytes::zeroed(1 << 20);
    let mut p = ptr::null_mut();
    for cut in [ell + 1, ell + 2, ell + 3] {
        let mut e = vec![0xffu8; cut + 1];
        let s = unsafe {
            wrist_policy_init_trusted(
                storage.as_mut_slice().as_mut_ptr().cast(),
                wrist_policy_storage_size(),
                b.as_slice().as_ptr(),
                b.as_slice().len(),
                arena.as_mut_slice().as_mut_ptr().cast(),
                1 << 20,
                tk.as_ptr(),
                1,
                ptr::null(),
                0,
                0,
                ptr::null(),
                &mut p,
                e.as_mut_ptr().cast(),
                cut,
            )
        };
        assert_eq!(s, WRIST_ERR_UNTRUSTED_SIGNER);
        assert_eq!(text(&e), msg[..ell], "cut {cut}: the ellipsis is not split");
        assert_eq!(e[cut], 0xff);
    }
}

#[test]
fn finalised_and_foreign_pointers_are_invalid_handles() {
    let mut l = loaded();
    let p = l.p;
    unsafe {
        assert_eq!(wrist_policy_fini(p), WRIST_OK);
        l.p = ptr::null_mut();
        assert_eq!(wrist_policy_fini(p), WRIST_ERR_INVALID_HANDLE);
        assert_eq!(wrist_reset(p), WRIST_ERR_INVALID_HANDLE);
        let mut a = [0f32; 2];
        let inp = step_inputs(&l.dims, 0);
        assert_eq!(select(p, &inp, None, &mut a), WRIST_ERR_INVALID_HANDLE);
        assert!(last_error(p).starts_with("not a live policy"));
    }
    // zeroed storage was never initialised
    let mut z = AlignedBytes::zeroed(wrist_policy_storage_size());
    let zp = z.as_mut_slice().as_mut_ptr().cast::<wrist_policy>();
    assert_eq!(unsafe { wrist_reset(zp) }, WRIST_ERR_INVALID_HANDLE);
    assert_eq!(unsafe { wrist_policy_fini(zp) }, WRIST_ERR_INVALID_HANDLE);
    // storage reused after fini loads again
    let b = AlignedBytes::from_slice(blob());
    let mut arena = AlignedBytes::zeroed(1 << 20);
    let mut q = ptr::null_mut();
    let s = unsafe {
        wrist_policy_init(
            p.cast(),
            wrist_policy_storage_size(),
            b.as_slice().as_ptr(),
            b.as_slice().len(),
            arena.as_mut_slice().as_mut_ptr().cast(),
            1 << 20,
            &mut q,
            ptr::null_mut(),
            0,
        )
    };
    assert_eq!(s, WRIST_OK);
    assert_eq!(q, p);
    assert_eq!(unsafe { wrist_policy_fini(q) }, WRIST_OK);
}

#[test]
fn overlapping_buffers_are_refused() {
    let b = AlignedBytes::from_slice(blob());
    let bl = b.as_slice();
    let need = wrist_runtime::Policy::arena_bytes(bl).unwrap();
    let size = wrist_policy_storage_size();
    // one allocation holding blob copy + arena, to make them overlap
    let mut big = AlignedBytes::zeroed(bl.len() + need + size + 256);
    let base = big.as_mut_slice().as_mut_ptr();
    unsafe { ptr::copy_nonoverlapping(bl.as_ptr(), base, bl.len()) };
    let mut storage = AlignedBytes::zeroed(size);
    let mut p = ptr::null_mut();
    let mut err = [0u8; 128];
    // the arena starting inside the blob
    let s = unsafe {
        wrist_policy_init(
            storage.as_mut_slice().as_mut_ptr().cast(),
            size,
            base,
            bl.len(),
            base.add(64).cast(),
            need,
            &mut p,
            err.as_mut_ptr().cast(),
            128,
        )
    };
    assert_eq!(s, WRIST_ERR_INVALID_ARGUMENT);
    assert_eq!(text(&err), "arena overlaps a buffer it must not alias");
    // the storage inside the arena
    let arena = unsafe { base.add(bl.len().div_ceil(64) * 64) };
    let s = unsafe {
        wrist_policy_init(
            arena.add(64).cast(),
            size,
            base,
            bl.len(),
            arena.cast(),
            need,
            &mut p,
            err.as_mut_ptr().cast(),
            128,
        )
    };
    assert_eq!(s, WRIST_ERR_INVALID_ARGUMENT);
    assert_eq!(text(&err), "storage overlaps a buffer it must not alias");
    // outputs into the arena, the blob, the policy object or an input
    let l = loaded();
    let d = l.dims;
    let inp = step_inputs(&d, 0);
    let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
    let mut state = inp.state.clone();
    let targets: [*mut f32; 4] = [
        l.arena.as_slice().as_ptr().cast_mut().cast(),
        l.blob
            .as_slice()
            .as_ptr()
            .cast_mut()
            .wrapping_add(64)
            .cast(),
        l.p.cast(),
        state.as_mut_ptr(),
    ];
    for (i, t) in targets.into_iter().enumerate() {
        let s = unsafe {
            wrist_select_action(
                l.p,
                ptrs.as_ptr(),
                1,
                d.frame_bytes,
                state.as_ptr(),
                d.state_dim,
                ptr::null(),
                0,
                ptr::null(),
                0,
                t,
                d.action_dim,
            )
        };
        assert_eq!(s, WRIST_ERR_INVALID_ARGUMENT, "target {i}");
        assert_eq!(
            last_error(l.p),
            "action overlaps a buffer it must not alias"
        );
    }
    let mut d2 = wrist_dims::default();
    let _ = &mut d2;
    let into_arena = l.arena.as_slice().as_ptr().cast_mut().cast::<wrist_dims>();
    assert_eq!(
        unsafe { wrist_policy_dims(l.p, into_arena) },
        WRIST_ERR_INVALID_ARGUMENT
    );
}

#[test]
fn a_length_past_the_address_space_is_refused() {
    let l = loaded();
    let d = l.dims;
    let inp = step_inputs(&d, 0);
    let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
    let mut a = [0f32; 2];
    let s = unsafe {
        wrist_select_action(
            l.p,
            ptrs.as_ptr(),
            1,
            d.frame_bytes,
            inp.state.as_ptr(),
            usize::MAX / 2,
            ptr::null(),
            0,
            ptr::null(),
            0,
            a.as_mut_ptr(),
            2,
        )
    };
    assert_eq!(s, WRIST_ERR_INVALID_ARGUMENT);
    assert_eq!(
        last_error(l.p),
        "state: the length runs past the address space"
    );
    let mut need = 0;
    let s = unsafe {
        wrist_arena_size(
            l.blob.as_slice().as_ptr(),
            usize::MAX,
            &mut need,
            ptr::null_mut(),
            0,
        )
    };
    assert_eq!(s, WRIST_ERR_INVALID_ARGUMENT);
}
