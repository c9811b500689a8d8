//! No C API call allocates: a counting global allocator in this test binary (one test, so no
//! other thread allocates meanwhile) is armed around every function, on success and error
//! paths alike: loading (plain and trusted, accepted and refused), the queries, select_action
//! with given and generated noise, predict_chunk (normalised and unnormalised), refused
//! inputs, the error texts, the kernel-path switch and fini.

mod common;

use common::*;
use firmware_sim::device::{count_allocations, CountingAlloc};
use std::ptr;
use wrist_capi::wrist_status::*;
use wrist_capi::*;
use wrist_convert::AlignedBytes;

// the device loop's counting allocator (firmware-sim), installed for this test binary
#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// Runs `f` with the counter armed; the allocations it made.
fn count(f: impl FnOnce()) -> usize {
    count_allocations(f).1 as usize
}

#[test]
fn no_c_api_call_allocates() {
    // Everything the calls need, made before arming.
    let plain = AlignedBytes::from_slice(blob());
    let signed = AlignedBytes::from_slice(signed());
    let need = wrist_runtime::Policy::arena_bytes(plain.as_slice()).unwrap();
    let size = wrist_policy_storage_size();
    let mut storage = AlignedBytes::zeroed(size);
    let mut arena = AlignedBytes::zeroed(need);
    let keys = [wrist_tests::test_signing_key().public()];
    let other = [wrist_tests::other_signing_key().public()];
    let id = wrist_runtime::signature::policy_id("tiny").unwrap();
    let d = loaded().dims;
    let steps: Vec<StepInputs> = (0..=d.n_action_steps).map(|s| step_inputs(&d, s)).collect();
    let ptrs: Vec<Vec<*const u8>> = steps
        .iter()
        .map(|s| s.frames.iter().map(|f| f.as_ptr()).collect())
        .collect();
    let obs: Vec<wrist_observation> = steps[..d.n_obs_steps]
        .iter()
        .zip(&ptrs)
        .map(|(s, p)| wrist_observation {
            images: p.as_ptr(),
            n_images: p.len(),
            image_len: d.frame_bytes,
            state: s.state.as_ptr(),
            state_len: s.state.len(),
            env_state: ptr::null(),
            env_len: 0,
        })
        .collect();
    let z = noise(&d);
    let nan_state = [f32::NAN, 0.0];
    let mut action = vec![0f32; d.action_dim];
    let mut chunk = vec![0f32; d.chunk_len];
    let mut err = [0u8; 512];
    let mut key = [0u8; 128];
    let mut dims = wrist_dims::default();
    let mut queued = 0usize;
    let mut got_need = 0usize;
    // one untimed round first: lazily initialised statics (CPU feature detection) are not
    // the API's allocations, though none is expected
    let mut run = |storage: &mut AlignedBytes, arena: &mut AlignedBytes| unsafe {
        let st = storage.as_mut_slice().as_mut_ptr().cast();
        let ar = arena.as_mut_slice().as_mut_ptr().cast();
        let e = err.as_mut_ptr().cast();
        let (pb, pl) = (plain.as_slice().as_ptr(), plain.as_slice().len());
        let (sb, sl) = (signed.as_slice().as_ptr(), signed.as_slice().len());
        let mut p: *mut wrist_policy = ptr::null_mut();
        let _ = wrist_policy_storage_size() + wrist_policy_storage_align();
        let _ = (wrist_version(), wrist_status_str(3), wrist_status_str(99));
        assert_eq!(wrist_arena_size(pb, pl, &mut got_need, e, 512), WRIST_OK);
        assert_eq!(
            wrist_arena_size(pb, 100, &mut got_need, e, 512),
            WRIST_ERR_BLOB_FORMAT
        );
        assert_eq!(
            wrist_policy_init(st, size, pb, pl, ar, need - 1, &mut p, e, 512),
            WRIST_ERR_ARENA_TOO_SMALL
        );
        let tr = |blob: *const u8,
                  len: usize,
                  k: &[[u8; 32]],
                  id: *const u8,
                  p: &mut *mut wrist_policy| {
            wrist_policy_init_trusted(
                st,
                size,
                blob,
                len,
                ar,
                need,
                k.as_ptr(),
                k.len(),
                ptr::null(),
                0,
                0,
                id,
                p,
                e,
                512,
            )
        };
        assert_eq!(tr(pb, pl, &keys, ptr::null(), &mut p), WRIST_ERR_UNSIGNED);
        assert_eq!(
            tr(sb, sl, &other, ptr::null(), &mut p),
            WRIST_ERR_UNTRUSTED_SIGNER
        );
        assert_eq!(tr(sb, sl, &keys, id.as_ptr(), &mut p), WRIST_OK);
        assert_eq!(wrist_policy_fini(p), WRIST_OK);
        assert_eq!(
            wrist_policy_init(st, size, pb, pl, ar, need, &mut p, e, 512),
            WRIST_OK
        );
        assert_eq!(wrist_policy_dims(p, &mut dims), WRIST_OK);
        assert_eq!(
            wrist_camera_key(p, 0, key.as_mut_ptr().cast(), key.len()),
            WRIST_OK
        );
        assert_eq!(wrist_set_seed(p, 5), WRIST_OK);
        assert_eq!(wrist_reset(p), WRIST_OK);
        for (s, inp) in steps.iter().enumerate() {
            let nz = if s == 0 {
                (z.as_ptr(), z.len())
            } else {
                (ptr::null(), 0)
            };
            let st = wrist_select_action(
                p,
                ptrs[s].as_ptr(),
                1,
                d.frame_bytes,
                inp.state.as_ptr(),
                inp.state.len(),
                ptr::null(),
                0,
                nz.0,
                nz.1,
                action.as_mut_ptr(),
                action.len(),
            );
            assert_eq!(st, WRIST_OK);
            assert_eq!(wrist_queued_actions(p, &mut queued), WRIST_OK);
        }
        // generated noise on a chunk call (after a reset)
        assert_eq!(wrist_reset(p), WRIST_OK);
        let sel = |state: &[f32], n: usize, action: &mut [f32]| {
            wrist_select_action(
                p,
                ptrs[0].as_ptr(),
                1,
                d.frame_bytes,
                state.as_ptr(),
                n,
                ptr::null(),
                0,
                ptr::null(),
                0,
                action.as_mut_ptr(),
                action.len(),
            )
        };
        assert_eq!(sel(&steps[0].state, 2, &mut action), WRIST_OK);
        assert_eq!(sel(&steps[0].state, 1, &mut action), WRIST_ERR_INPUT_SIZE);
        assert!(wrist_policy_last_error(p, e, 512) > 0);
        assert_eq!(sel(&nan_state, 2, &mut action), WRIST_ERR_NON_FINITE_INPUT);
        assert!(wrist_policy_last_error(p, e, 16) > 16);
        for un in [0, 1] {
            let s = wrist_predict_chunk(
                p,
                obs.as_ptr(),
                obs.len(),
                z.as_ptr(),
                z.len(),
                chunk.as_mut_ptr(),
                chunk.len(),
                un,
            );
            assert_eq!(s, WRIST_OK);
        }
        let s = wrist_predict_chunk(
            p,
            obs.as_ptr(),
            1,
            z.as_ptr(),
            z.len(),
            chunk.as_mut_ptr(),
            chunk.len(),
            0,
        );
        assert_eq!(s, WRIST_ERR_INPUT_SIZE);
        assert_eq!(wrist_reset(ptr::null_mut()), WRIST_ERR_NULL_POINTER);
        assert!(wrist_policy_last_error(ptr::null_mut(), e, 512) > 0);
        assert_eq!(wrist_set_kernel_path(1), WRIST_OK);
        let _ = wrist_get_kernel_path();
        assert_eq!(wrist_set_kernel_path(77), WRIST_ERR_INVALID_ARGUMENT);
        assert_eq!(wrist_set_kernel_path(0), WRIST_OK);
        assert_eq!(wrist_policy_fini(p), WRIST_OK);
        assert_eq!(wrist_policy_fini(p), WRIST_ERR_INVALID_HANDLE);
    };
    assert_eq!(
        count(|| drop(std::hint::black_box(vec![1u8; 3]))),
        1,
        "the counter counts"
    );
    run(&mut storage, &mut arena);
    let n = count(|| run(&mut storage, &mut arena));
    assert_eq!(n, 0, "C API calls allocated {n} times");
    println!("every C API call of the round: 0 heap allocations");
}
