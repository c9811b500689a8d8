//! Running a policy: `wrist_select_action` (LeRobot `select_action`, with its observation and
//! action queues), `wrist_predict_chunk` (one denoised chunk from an observation window), and
//! the queue and noise-generator controls.

use wrist_runtime::config::{MAX_CAMERAS, MAX_OBS_STEPS};
use wrist_runtime::normalize::unnormalize_vec;
use wrist_runtime::{Error, Observation};

use crate::buffers::{raw_span, slice, slice_mut, Span};
use crate::handle::{no_overlap, with_policy, wrist_policy};
use crate::status::{wrist_status, Fail};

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
