//! The model a policy runs: its encoders (one per camera, or one shared) and its UNet, bound
//! to the blob's tensors in the blob's canonical order, and one camera's encoder run.
#![forbid(unsafe_code)]

use crate::arena::Plan;
use crate::blob::NormStats;
use crate::config::{ModelConfig, MAX_BLOCKS, MAX_CAMERAS};
use crate::encoder::Encoder;
use crate::error::Error;
use crate::tname;
use crate::unet::Unet;
use crate::weights::{Name, TensorSource};

/// The key prefix of camera `cam`'s encoder: `rgb_encoder.<cam>` with one encoder per camera,
/// `rgb_encoder` for the shared one.
pub fn encoder_prefix(cfg: &ModelConfig, cam: usize) -> Name {
    if cfg.encoder.separate_per_camera {
        tname!("rgb_encoder.{cam}")
    } else {
        tname!("rgb_encoder")
    }
}

/// The bound encoders: one per camera with separate encoders, else the one shared; each with
/// room for `B` trunk blocks.
pub type Encoders<'a, const B: usize = MAX_BLOCKS> = heapless::Vec<Encoder<'a, B>, MAX_CAMERAS>;

/// Encoders the config has: `n_cameras` with separate encoders, else 1 (0 without a camera).
pub fn encoder_count(cfg: &ModelConfig) -> usize {
    if cfg.encoder.separate_per_camera || !cfg.has_cameras() {
        cfg.n_cameras as usize
    } else {
        1
    }
}

/// Binds every tensor of the model, in the blob's canonical order (the encoders in camera
/// order, then the UNet).
pub fn bind_model<'a, S: TensorSource<'a>>(
    src: &mut S,
    cfg: &ModelConfig,
    n_steps: usize,
) -> Result<(Encoders<'a>, Unet<'a>), Error> {
    bind_model_bounded(src, cfg, n_steps)
}

/// [`bind_model`] into encoders with room for `B` trunk blocks (`InvalidField`
/// `vision_backbone` for a trunk with more).
pub fn bind_model_bounded<'a, S: TensorSource<'a>, const B: usize>(
    src: &mut S,
    cfg: &ModelConfig,
    n_steps: usize,
) -> Result<(Encoders<'a, B>, Unet<'a>), Error> {
    let mut encs = Encoders::new();
    for cam in 0..encoder_count(cfg) {
        encs.push(Encoder::EMPTY).map_err(|_| Error::InvalidField {
            field: "n_cameras",
            reason: "must be in 0..=4",
        })?;
        if let Some(e) = encs.last_mut() {
            e.bind_into(src, cfg, &encoder_prefix(cfg, cam))?;
        }
    }
    let unet = Unet::bind(src, cfg, n_steps)?;
    Ok((encs, unet))
}

/// Runs camera `cam`'s encoder (the shared one without separate encoders) on `frame` into
/// `out` (2K features). `encs` and `norm.images` are the validated header's, so `cam` is in
/// range for both.
#[allow(clippy::too_many_arguments)]
pub(super) fn encode_camera<const B: usize>(
    encs: &[Encoder<'_, B>],
    cfg: &ModelConfig,
    norm: &NormStats,
    plan: &Plan,
    cam: usize,
    frame: &[u8],
    work: &mut [f32],
    out: &mut [f32],
) {
    let e = if cfg.encoder.separate_per_camera {
        &encs[cam]
    } else {
        &encs[0]
    };
    e.forward(cfg, &norm.images[cam], plan, frame, work, out);
}
