//! Recorded episodes: the frames of an episode (observation, state, action, reward, flags), the
//! replay that renders them from a seed and a list of actions, and the PNG codec of the 96×96
//! camera frames.

use super::contents::Cameras;
use crate::env::PushT;
use crate::render::{Frame512, Obs96, OBS};
use anyhow::{ensure, Result};
use wrist_convert::dataset::format;

/// One recorded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// 96×96×3 RGB, row-major HWC (the simulator's `pixels`).
    pub image: Vec<u8>,
    /// The pusher-centred view (96×96×3) for [`Cameras::SceneAndWrist`]; empty otherwise.
    pub wrist: Vec<u8>,
    /// Agent position.
    pub state: [f32; 2],
    /// The block keypoints (gym-pusht's `environment_state`,
    /// [`ENV_STATE_DIM`](super::ENV_STATE_DIM) values) where the dataset records them; empty
    /// otherwise.
    pub env_state: Vec<f32>,
    /// Absolute pusher target.
    pub action: [f32; 2],
    /// Reward of the step this action took.
    pub reward: f32,
    /// The episode ends after this step.
    pub done: bool,
    /// Coverage > 0.95 after this step.
    pub success: bool,
}

/// One recorded episode.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedEpisode {
    /// Reset seed.
    pub seed: u64,
    /// Frames.
    pub frames: Vec<Frame>,
}

/// Replays `actions` from `reset(seed)`, rendering the observation before every action.
pub fn replay(seed: u64, actions: &[[f64; 2]]) -> RecordedEpisode {
    replay_cameras(seed, actions, Cameras::Scene)
}

/// [`replay`], rendering the views `cameras` names.
pub fn replay_cameras(seed: u64, actions: &[[f64; 2]], cameras: Cameras) -> RecordedEpisode {
    replay_with(seed, actions, cameras, false)
}

/// [`replay_cameras`], keeping each frame's environment state (the block keypoints) where
/// `env_state` is set.
pub fn replay_with(
    seed: u64,
    actions: &[[f64; 2]],
    cameras: Cameras,
    env_state: bool,
) -> RecordedEpisode {
    let mut env = PushT::new();
    env.reset(Some(seed));
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; OBS * OBS * 3];
    let mut near: Obs96 = [0; OBS * OBS * 3];
    let mut frames = Vec::with_capacity(actions.len());
    for (t, a) in actions.iter().enumerate() {
        let agent = env.pixels_agent_pos(&mut frame, &mut obs);
        let wrist = match cameras {
            Cameras::Scene => Vec::new(),
            Cameras::SceneAndWrist => {
                env.pusher_view(&frame, &mut near);
                near.to_vec()
            }
        };
        let keypoints = if env_state {
            env.env_state_obs()
                .environment_state
                .iter()
                .map(|&v| v as f32)
                .collect()
        } else {
            Vec::new()
        };
        let info = env.step(*a);
        frames.push(Frame {
            image: obs.to_vec(),
            wrist,
            state: [agent[0] as f32, agent[1] as f32],
            env_state: keypoints,
            action: [a[0] as f32, a[1] as f32],
            reward: info.reward as f32,
            done: info.terminated || info.truncated || t + 1 == actions.len(),
            success: info.terminated,
        });
    }
    RecordedEpisode { seed, frames }
}

/// Encodes a 96×96 RGB observation as PNG (lossless;
/// [`wrist_convert::dataset::format::encode_png`], the encoding of image features).
pub fn encode_png(rgb: &[u8]) -> Result<Vec<u8>> {
    Ok(format::encode_png(OBS as u32, OBS as u32, rgb)?)
}

/// Decodes a PNG written by [`encode_png`] (or PIL) into 96×96 RGB
/// ([`wrist_convert::dataset::decode_png`], the reader `wrist convert --calibrate` uses).
pub fn decode_png(bytes: &[u8]) -> Result<Vec<u8>> {
    let (h, w, rgb) = format::decode_png(bytes).map_err(anyhow::Error::msg)?;
    ensure!(h == OBS && w == OBS, "not a 96×96 PNG: {h}×{w}");
    Ok(rgb)
}
