//! What one control step gives the policy ([`Observation`]) and the checks every input passes
//! before anything changes: sizes against the model config and finite values.
#![forbid(unsafe_code)]

use crate::blob::NormStats;
use crate::config::ModelConfig;
use crate::error::Error;
use crate::normalize::normalize_vec;

/// One observation: one u8 HWC RGB frame of the configured size per camera, the raw robot
/// state and the raw environment state.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'b> {
    /// One frame per camera, in the model's camera order (`wrist inspect` lists it): H·W·3
    /// bytes each, row-major HWC, as gym-pusht's `pixels`.
    pub images: &'b [&'b [u8]],
    /// `state_dim` raw (unnormalised) values.
    pub state: &'b [f32],
    /// `env_state_dim` raw values (LeRobot's `observation.environment_state`, e.g. gym-pusht's
    /// 16 block keypoints); empty for a model without one.
    pub env_state: &'b [f32],
}

pub(super) fn check_finite(what: &'static str, v: &[f32]) -> Result<(), Error> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::NonFiniteInput {
            what,
            index: i as u32,
        }),
        None => Ok(()),
    }
}

pub(super) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), Error> {
    if expected != got {
        return Err(Error::InputSize {
            what,
            expected: expected as u32,
            got: got.min(u32::MAX as usize) as u32,
        });
    }
    Ok(())
}

/// Checks an observation's frames, state and environment state against the config: the
/// first wrong size (`InputSize`) or non-finite value (`NonFiniteInput`). The guard uses it too.
pub(crate) fn check_obs(
    cfg: &ModelConfig,
    frame_len: usize,
    o: &Observation<'_>,
) -> Result<(), Error> {
    check_len("camera frames", cfg.n_cameras as usize, o.images.len())?;
    for im in o.images {
        check_len("image", frame_len, im.len())?;
    }
    check_len("state", cfg.state_dim as usize, o.state.len())?;
    check_finite("state", o.state)?;
    check_len(
        "environment state",
        cfg.env_state_dim as usize,
        o.env_state.len(),
    )?;
    check_finite("environment state", o.env_state)
}

/// Normalises an observation's state and environment state into `state` and `env`.
pub(super) fn normalize_low_dim(
    norm: &NormStats,
    o: &Observation<'_>,
    state: &mut [f32],
    env: &mut [f32],
) {
    normalize_vec(&norm.state, o.state, state);
    normalize_vec(&norm.env_state, o.env_state, env);
}
