//! Helpers of the C API tests: the tiny test blob, a policy loaded through the C API in
//! caller memory, and the deterministic inputs the C example uses.
#![allow(dead_code)]

use std::ffi::CStr;
use std::ptr;
use std::sync::OnceLock;
use wrist_capi::*;
use wrist_convert::AlignedBytes;

/// The tiny untrained Push-T blob (one 96×96 camera, state 2, action 2), converted once.
pub fn blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| wrist_tests::tiny_checkpoint().expect("tiny checkpoint").1)
}

/// The signing counter and identity of [`signed`].
pub const COUNTER: u32 = 3;

/// Signs `bytes` with `key`, counter `counter`, identity `id`.
pub fn sign(
    bytes: &[u8],
    key: &wrist_convert::sign::SigningKey,
    counter: u32,
    id: Option<&str>,
) -> Vec<u8> {
    let meta = wrist_convert::sign::SignMeta::new(counter, id).expect("meta");
    wrist_convert::sign::sign_blob(bytes, key, &meta).expect("signs")
}

/// [`blob`] signed with the test key, counter [`COUNTER`], identity "tiny".
pub fn signed() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        sign(
            blob(),
            &wrist_tests::test_signing_key(),
            COUNTER,
            Some("tiny"),
        )
    })
}

/// A C string returned by the API as a Rust string.
pub fn cstr(p: *const std::ffi::c_char) -> String {
    assert!(!p.is_null());
    // SAFETY: the API returns static NUL-terminated strings.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// The NUL-terminated text in `buf`.
pub fn text(buf: &[u8]) -> String {
    let n = buf.iter().position(|&b| b == 0).expect("NUL-terminated");
    String::from_utf8(buf[..n].to_vec()).expect("UTF-8")
}

/// A policy loaded through the C API: the storage, blob and arena it borrows, all owned here.
pub struct Loaded {
    pub storage: AlignedBytes,
    pub blob: AlignedBytes,
    pub arena: AlignedBytes,
    pub p: *mut wrist_policy,
    pub dims: wrist_dims,
}

impl Drop for Loaded {
    fn drop(&mut self) {
        // SAFETY: p was set by wrist_policy_init on self.storage (or is NULL).
        let s = unsafe { wrist_policy_fini(self.p) };
        if !self.p.is_null() {
            assert_eq!(s, wrist_status::WRIST_OK);
        }
    }
}

/// How to load: untrusted, or trusted with these settings.
pub enum Load<'k> {
    Plain,
    Trusted {
        keys: &'k [[u8; 32]],
        revoked: &'k [[u8; 32]],
        min_counter: u32,
        policy_id: Option<[u8; 16]>,
    },
}

/// Loads `bytes` through `wrist_policy_init` (or `_trusted`): the policy, or the status and
/// the err_buf text.
pub fn load(bytes: &[u8], how: Load<'_>) -> Result<Loaded, (wrist_status, String)> {
    let blob = AlignedBytes::from_slice(bytes);
    let mut err = [0xffu8; 512];
    let mut need = 0usize;
    // SAFETY: valid buffers of the given lengths.
    let s = unsafe {
        wrist_arena_size(
            blob.as_slice().as_ptr(),
            blob.as_slice().len(),
            &mut need,
            err.as_mut_ptr().cast(),
            err.len(),
        )
    };
    if s != wrist_status::WRIST_OK && !matches!(how, Load::Trusted { .. }) {
        return Err((s, text(&err)));
    }
    let mut storage = AlignedBytes::zeroed(wrist_policy_storage_size());
    let mut arena = AlignedBytes::zeroed(need.max(1 << 20));
    let mut p: *mut wrist_policy = ptr::null_mut();
    // SAFETY: valid buffers of the given lengths, kept alive (and unmoved: AlignedBytes owns
    // its heap blocks) by the returned Loaded.
    let s = unsafe {
        match &how {
            Load::Plain => wrist_policy_init(
                storage.as_mut_slice().as_mut_ptr().cast(),
                storage.as_slice().len(),
                blob.as_slice().as_ptr(),
                blob.as_slice().len(),
                arena.as_mut_slice().as_mut_ptr().cast(),
                arena.as_slice().len(),
                &mut p,
                err.as_mut_ptr().cast(),
                err.len(),
            ),
            Load::Trusted {
                keys,
                revoked,
                min_counter,
                policy_id,
            } => wrist_policy_init_trusted(
                storage.as_mut_slice().as_mut_ptr().cast(),
                storage.as_slice().len(),
                blob.as_slice().as_ptr(),
                blob.as_slice().len(),
                arena.as_mut_slice().as_mut_ptr().cast(),
                arena.as_slice().len(),
                keys.as_ptr(),
                keys.len(),
                revoked.as_ptr(),
                revoked.len(),
                *min_counter,
                policy_id.as_ref().map_or(ptr::null(), |id| id.as_ptr()),
                &mut p,
                err.as_mut_ptr().cast(),
                err.len(),
            ),
        }
    };
    if s != wrist_status::WRIST_OK {
        assert!(p.is_null(), "a failed init leaves *out NULL");
        return Err((s, text(&err)));
    }
    assert_eq!(text(&err), "", "success writes an empty message");
    let mut dims = wrist_dims::default();
    // SAFETY: a live policy and a valid output.
    assert_eq!(
        unsafe { wrist_policy_dims(p, &mut dims) },
        wrist_status::WRIST_OK
    );
    Ok(Loaded {
        storage,
        blob,
        arena,
        p,
        dims,
    })
}

/// Loads the plain test blob.
pub fn loaded() -> Loaded {
    load(blob(), Load::Plain).expect("the test blob loads")
}

/// The policy's last error text.
pub fn last_error(p: *mut wrist_policy) -> String {
    let mut buf = [0xffu8; 512];
    // SAFETY: a valid buffer.
    let n = unsafe { wrist_policy_last_error(p, buf.as_mut_ptr().cast(), buf.len()) };
    let t = text(&buf);
    assert_eq!(n, t.len(), "the returned length is the text's");
    t
}

/// The inputs of step `s` that examples/c/run_blob.c and `wrist_tests::firmware_actions` use:
/// camera c's frame byte i is `(i·31 + s·17 + c·7) mod 251` (camera 0: the firmware's),
/// `state[j] = 100 + 10·s + j`, `env_state[j] = 1 + 2·s + 0.25·j`.
pub struct StepInputs {
    pub frames: Vec<Vec<u8>>,
    pub state: Vec<f32>,
    pub env: Vec<f32>,
}

pub fn step_inputs(d: &wrist_dims, s: usize) -> StepInputs {
    StepInputs {
        frames: (0..d.n_cameras)
            .map(|c| {
                (0..d.frame_bytes)
                    .map(|i| ((i * 31 + s * 17 + c * 7) % 251) as u8)
                    .collect()
            })
            .collect(),
        state: (0..d.state_dim)
            .map(|j| 100.0 + 10.0 * s as f32 + j as f32)
            .collect(),
        env: (0..d.env_state_dim)
            .map(|j| 1.0 + 2.0 * s as f32 + 0.25 * j as f32)
            .collect(),
    }
}

/// The chunk noise element k: `sinf(0.37·k)`.
pub fn noise(d: &wrist_dims) -> Vec<f32> {
    (0..d.chunk_len)
        .map(|k| libm::sinf(0.37 * k as f32))
        .collect()
}

/// `wrist_select_action` on `inp`, noise `noise` (None: the generator's).
pub fn select(
    p: *mut wrist_policy,
    inp: &StepInputs,
    noise: Option<&[f32]>,
    action: &mut [f32],
) -> wrist_status {
    let ptrs: Vec<*const u8> = inp.frames.iter().map(|f| f.as_ptr()).collect();
    let image_len = inp.frames.first().map_or(0, |f| f.len());
    // SAFETY: valid buffers of the given lengths.
    unsafe {
        wrist_select_action(
            p,
            ptrs.as_ptr(),
            ptrs.len(),
            image_len,
            inp.state.as_ptr(),
            inp.state.len(),
            inp.env.as_ptr(),
            inp.env.len(),
            noise.map_or(ptr::null(), |n| n.as_ptr()),
            noise.map_or(0, |n| n.len()),
            action.as_mut_ptr(),
            action.len(),
        )
    }
}

/// `wrist_predict_chunk` on a window of inputs.
pub fn predict(
    p: *mut wrist_policy,
    window: &[StepInputs],
    noise: &[f32],
    chunk: &mut [f32],
    unnormalized: bool,
) -> wrist_status {
    let ptrs: Vec<Vec<*const u8>> = window
        .iter()
        .map(|w| w.frames.iter().map(|f| f.as_ptr()).collect())
        .collect();
    let obs: Vec<wrist_observation> = window
        .iter()
        .zip(&ptrs)
        .map(|(w, ps)| wrist_observation {
            images: ps.as_ptr(),
            n_images: ps.len(),
            image_len: w.frames.first().map_or(0, |f| f.len()),
            state: w.state.as_ptr(),
            state_len: w.state.len(),
            env_state: w.env.as_ptr(),
            env_len: w.env.len(),
        })
        .collect();
    // SAFETY: valid buffers of the given lengths.
    unsafe {
        wrist_predict_chunk(
            p,
            obs.as_ptr(),
            obs.len(),
            noise.as_ptr(),
            noise.len(),
            chunk.as_mut_ptr(),
            chunk.len(),
            unnormalized as i32,
        )
    }
}

/// The lines examples/c/run_blob.c prints for a blob, computed with the Rust runtime directly
/// on the current kernel path: `action <s> <bits>…` for s = 0..=n_action_steps (noise on every
/// chunk), then `chunk normalized <bits>…` and `chunk unnormalized <bits>…` of
/// `predict_chunk` on the window of steps 0..n_obs_steps.
pub fn rust_lines(bytes: &[u8]) -> Vec<String> {
    use wrist_runtime::{Observation, Policy};
    let b = AlignedBytes::from_slice(bytes);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let c = p.config().clone();
    let d = wrist_dims {
        state_dim: c.state_dim as usize,
        env_state_dim: c.env_state_dim as usize,
        action_dim: c.action_dim as usize,
        n_cameras: c.n_cameras as usize,
        image_height: if c.n_cameras > 0 {
            c.image.height as usize
        } else {
            0
        },
        image_width: if c.n_cameras > 0 {
            c.image.width as usize
        } else {
            0
        },
        frame_bytes: if c.n_cameras > 0 {
            c.image.frame_bytes()
        } else {
            0
        },
        horizon: c.horizon as usize,
        n_obs_steps: c.n_obs_steps as usize,
        n_action_steps: c.n_action_steps as usize,
        chunk_len: c.chunk_len(),
    };
    let z = noise(&d);
    let hex = |v: &[f32]| {
        v.iter()
            .map(|x| format!(" {:08x}", x.to_bits()))
            .collect::<String>()
    };
    let mut out = Vec::new();
    let mut act = vec![0.0f32; d.action_dim];
    p.reset();
    for s in 0..=d.n_action_steps {
        let inp = step_inputs(&d, s);
        let frames: Vec<&[u8]> = inp.frames.iter().map(|f| f.as_slice()).collect();
        p.select_action(
            &Observation {
                images: &frames,
                state: &inp.state,
                env_state: &inp.env,
            },
            Some(&z),
            &mut act,
        )
        .unwrap();
        out.push(format!("action {s}{}", hex(&act)));
    }
    let window: Vec<StepInputs> = (0..d.n_obs_steps).map(|s| step_inputs(&d, s)).collect();
    let frames: Vec<Vec<&[u8]>> = window
        .iter()
        .map(|w| w.frames.iter().map(|f| f.as_slice()).collect())
        .collect();
    let obs: Vec<Observation<'_>> = window
        .iter()
        .zip(&frames)
        .map(|(w, f)| Observation {
            images: f,
            state: &w.state,
            env_state: &w.env,
        })
        .collect();
    let mut chunk = vec![0.0f32; d.chunk_len];
    p.predict_chunk(&obs, &z, &mut chunk).unwrap();
    out.push(format!("chunk normalized{}", hex(&chunk)));
    let norm = &p.header().norm.action;
    for row in chunk.chunks_exact_mut(d.action_dim) {
        wrist_runtime::normalize::unnormalize_vec(norm, row);
    }
    out.push(format!("chunk unnormalized{}", hex(&chunk)));
    out
}
