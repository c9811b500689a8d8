//! What the policy's calls report: [`StepInfo`] for one `select_action` call (whether a chunk
//! was computed, and the time of its parts) and [`ChunkProgress`] for a chunk computed
//! piecewise.
#![forbid(unsafe_code)]

use crate::config::{MAX_DDIM_STEPS, MAX_OBS_STEPS};
use crate::platform::Clock;

/// What one `select_action` call did, and how long its parts took (by the clock passed to
/// [`Policy::select_action_timed`]; all zero with [`select_action`][Policy::select_action]).
///
/// [`Policy::select_action_timed`]: crate::Policy::select_action_timed
/// [Policy::select_action]: crate::Policy::select_action
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StepInfo {
    /// Whether a new chunk was finished in this call (and its actions queued).
    pub chunk_computed: bool,
    /// Camera frames run through the encoder in this call.
    pub frames_encoded: u32,
    /// Microseconds of each observation's encoder runs (all its cameras) in this call.
    pub encode_us: heapless::Vec<u32, MAX_OBS_STEPS>,
    /// Microseconds of each denoising step (UNet call + DDIM update) of this call.
    pub step_us: heapless::Vec<u32, MAX_DDIM_STEPS>,
    /// Microseconds of this call's chunk work (encoding, conditioning, denoising; with
    /// chunk-ahead, the DDIM steps run in this call), 0 without any.
    pub chunk_us: u32,
}

/// Microseconds on `c` since `t0`, saturated to `u32`.
pub(super) fn elapsed(c: &impl Clock, t0: u64) -> u32 {
    c.now_us().saturating_sub(t0).min(u32::MAX as u64) as u32
}

/// How far a chunk computed piecewise has come ([`Policy::begin_chunk`],
/// [`Policy::advance_chunk`]).
///
/// [`Policy::begin_chunk`]: crate::Policy::begin_chunk
/// [`Policy::advance_chunk`]: crate::Policy::advance_chunk
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkProgress {
    /// DDIM steps finished so far.
    pub steps_done: usize,
    /// DDIM steps of the blob's schedule.
    pub steps_total: usize,
    /// UNet ops of the next step already run (0 unless paused inside a step).
    pub ops_done: usize,
    /// UNet ops per step ([`Plan::unet_ops`](crate::arena::Plan::unet_ops)).
    pub ops_per_step: usize,
}

impl ChunkProgress {
    /// Whether every step has run (the chunk is in [`Policy::last_chunk`]).
    ///
    /// [`Policy::last_chunk`]: crate::Policy::last_chunk
    pub fn is_ready(&self) -> bool {
        self.steps_done == self.steps_total
    }
}
