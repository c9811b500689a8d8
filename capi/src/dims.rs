//! What a policy expects: its dimensions (`wrist_dims`, every input and output length follows
//! from them) and its camera keys, in frame order.

use core::ffi::c_char;

use wrist_runtime::Error;

use crate::buffers::{bytes_mut, raw_span, slice_mut};
use crate::handle::{no_overlap, with_policy, wrist_policy};
use crate::status::{wrist_status, Fail};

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
