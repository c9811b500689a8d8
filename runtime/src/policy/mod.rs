//! `Policy`: LeRobot's `select_action` on the no_std runtime, in a caller-provided arena.
//!
//! Per call: validate the inputs (nothing changes on error) → normalise the state (and the
//! environment state) → push the frames (one per camera) and states into the observation queue
//! (filled with copies after `reset`) → if the action queue is empty: encode the frames of the
//! queue not yet encoded, build global_cond `[state₀, feat₀, env₀, state₁, feat₁, env₁, …]`
//! (oldest first; `feat` is every camera's features in camera order, `env` only when the model
//! has an environment state), run the fixed DDIM loop from the given or
//! generated noise, queue actions `n_obs_steps−1 .. n_obs_steps−1+n_action_steps` of the chunk →
//! pop the front action and unnormalise it.
//!
//! Features are cached per frame: LeRobot re-encodes every queued frame for every chunk, which
//! gives the same numbers because the encoder is a pure function of the frame. With the cache
//! on (the default), a frame the next chunk will use is encoded in the call it arrives in
//! (look-ahead), so a chunk call runs at most one encoder pass (after a reset: one, for the
//! copies of the first frame).
//!
//! The methods are grouped by what they do: construction and settings here; `select_action`
//! and the queues in `select`; schedules and chunks computed piecewise in `chunks`; cost
//! measurement in `cost`; single encoder and UNet calls outside the queues in `diagnostics`.
#![forbid(unsafe_code)]

mod chunks;
mod cost;
mod diagnostics;
mod model;
mod observation;
mod regions;
mod report;
mod select;

use crate::arena::{plan, plan_for, Pauses, Plan};
use crate::blob::{Blob, Header};
use crate::config::{ModelConfig, MAX_BLOCKS};
use crate::error::Error;
use crate::queue::{ActionQueue, ObsQueue};
use crate::rng::NoiseRng;
use crate::schedule::Cursor;
pub use crate::schedule::{Aggregate, ChunkAhead, Schedule};
use crate::unet::Unet;
use crate::weights::{f32_view_mut, BlobSource};
pub use model::{bind_model, bind_model_bounded, encoder_count, encoder_prefix, Encoders};
pub(crate) use observation::check_obs;
pub use observation::Observation;
pub use report::{ChunkProgress, StepInfo};

/// A loaded policy: weights borrowed from the blob, every activation in the arena.
///
/// `B` bounds the trunk blocks each encoder holds (the default, [`MAX_BLOCKS`], fits every
/// torchvision ResNet; [`Backbone::blocks`](crate::config::Backbone::blocks) gives a trunk's
/// count): a firmware that runs ResNet18 policies only can hold a `Policy<'_, 8>`
/// ([`Policy::new_bounded`]; 33,624 bytes on x86_64 against 87,384) and is refused blobs with
/// deeper trunks.
pub struct Policy<'a, const B: usize = MAX_BLOCKS> {
    /// The blob, as given (the weights are read from it in place).
    blob: &'a [u8],
    header: Header,
    encoders: Encoders<'a, B>,
    unet: Unet<'a>,
    plan: Plan,
    frames: &'a mut [u8],
    mem: &'a mut [f32],
    obs: ObsQueue,
    actions: ActionQueue,
    rng: NoiseRng,
    next_frame: u32,
    /// `select_action` calls so far (the chunk-ahead schedule's clock).
    calls: u32,
    cache_features: bool,
    /// The chunk in progress: DDIM steps already applied to the chunk region (conditioned on
    /// the cond region) and UNet ops of the next step run, `None` when there is none.
    job: Option<Cursor>,
    /// The call (frame id) a chunk-ahead chunk in progress began in.
    job_tick: Option<u32>,
    schedule: Schedule,
}

impl<'a> Policy<'a> {
    /// Parses and validates `blob` (checksum, header, tensor table, shapes against the config)
    /// and lays out the arena. `blob` must be 4-byte aligned; `arena` must be 4-byte aligned and
    /// at least [`Policy::arena_bytes`] long.
    pub fn new(blob: &'a [u8], arena: &'a mut [u8]) -> Result<Self, Error> {
        Self::new_bounded(blob, arena)
    }

    /// Like [`Policy::new`], for a blob that must be signed by a key `trust` holds (keys compiled
    /// into the firmware, say), with a security counter at least the device's minimum: the
    /// signature is checked first ([`crate::blob::verify_trusted`]: `Unsigned`,
    /// `RevokedSigner`, `UntrustedSigner`, `BadSignature`, `Rollback` or `WrongPolicy` for a
    /// blob that is not, and the arena is not touched), then everything [`Policy::new`] checks.
    ///
    /// ```
    /// use wrist_runtime::{blob::Trust, Error, Policy};
    /// # use wrist_runtime::blob::AlignedBlob;
    /// # static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("../../fixtures/tiny-state.blob"));
    /// # let blob: &[u8] = &BLOB.0;
    /// # let mut arena = AlignedBlob([0u8; 8192]);
    /// // The key the firmware trusts: the 32 bytes after the 8-byte magic of a `.pub` file.
    /// let key: [u8; 32] = include_bytes!("../../fixtures/test-key.pub")[8..].try_into().unwrap();
    /// let keys = [key];
    /// let trust = Trust::keys(&keys).min_counter(1);
    /// let policy = Policy::new_trusted(blob, &mut arena.0, &trust)?; // signed by it, counter 1
    /// drop(policy);
    /// // A device whose minimum counter is already 2 refuses it (anti-rollback), and so does one
    /// // that trusts another key:
    /// let newer = trust.min_counter(2);
    /// let refused = Policy::new_trusted(blob, &mut arena.0, &newer).err();
    /// assert!(matches!(refused, Some(Error::Rollback { counter: 1, .. })));
    /// let other = [[7u8; 32]];
    /// let refused = Policy::new_trusted(blob, &mut arena.0, &Trust::keys(&other)).err();
    /// assert!(matches!(refused, Some(Error::UntrustedSigner { .. })));
    /// # Ok::<(), Error>(())
    /// ```
    pub fn new_trusted(
        blob: &'a [u8],
        arena: &'a mut [u8],
        trust: &crate::blob::Trust<'_>,
    ) -> Result<Self, Error> {
        Self::new_trusted_bounded(blob, arena, trust)
    }

    /// Arena bytes a blob needs (from its header, after full validation: it equals the memory
    /// plan of the config and is at most [`crate::blob::MAX_ARENA_BYTES`]).
    pub fn arena_bytes(blob: &[u8]) -> Result<usize, Error> {
        Ok(Blob::parse(blob)?.header.arena_bytes as usize)
    }

    /// Arena bytes a blob needs under `schedule` ([`Policy::arena_bytes`] unless it pauses
    /// inside UNet steps).
    pub fn arena_bytes_for(blob: &[u8], schedule: &Schedule) -> Result<usize, Error> {
        Self::arena_bytes_with(blob, schedule.pauses())
    }

    /// Arena bytes a blob needs laid out for `pauses` ([`Policy::set_pauses`]).
    pub fn arena_bytes_with(blob: &[u8], pauses: Pauses) -> Result<usize, Error> {
        let b = Blob::parse(blob)?;
        Ok(plan_for(&b.header.model, pauses).total_bytes)
    }
}

impl<'a, const B: usize> Policy<'a, B> {
    /// [`Policy::new`] with room for `B` trunk blocks per encoder: `InvalidField`
    /// (`vision_backbone`) for a blob whose trunk has more (e.g. `Policy::<8>` takes ResNet18
    /// policies only: `let p: Policy<'_, 8> = Policy::new_bounded(blob, arena)?`).
    pub fn new_bounded(blob: &'a [u8], arena: &'a mut [u8]) -> Result<Self, Error> {
        let parsed = Blob::parse(blob)?;
        let cfg = &parsed.header.model;
        // Blob::parse checked header.arena_bytes == plan(cfg).total_bytes ≤ MAX_ARENA_BYTES.
        let p = plan(cfg);
        if arena.len() < p.total_bytes {
            return Err(Error::ArenaTooSmall {
                needed: p.total_bytes as u64,
                got: arena.len() as u64,
            });
        }
        if !(arena.as_ptr() as usize).is_multiple_of(4) {
            return Err(Error::Misaligned {
                what: "arena",
                align: 4,
            });
        }
        let mut src = BlobSource::new(&parsed);
        let (encoders, unet) =
            bind_model_bounded(&mut src, cfg, parsed.header.schedule.steps.len())?;
        src.finish()?;
        // The policy keeps the whole arena: a schedule that pauses inside UNet steps may need
        // more of it than the header's plan ([`Policy::set_schedule`]).
        let whole = p.frame_bytes + (arena.len() - p.frame_bytes) / 4 * 4;
        let (frames, rest) = arena[..whole].split_at_mut(p.frame_bytes);
        let mem = f32_view_mut(rest).ok_or(Error::Misaligned {
            what: "arena",
            align: 4,
        })?;
        let obs = ObsQueue::new(cfg.n_obs_steps as usize);
        let actions = ActionQueue::new(cfg.n_action_steps as usize);
        Ok(Policy {
            blob,
            header: parsed.header,
            encoders,
            unet,
            plan: p,
            frames,
            mem,
            obs,
            actions,
            rng: NoiseRng::new(0),
            next_frame: 0,
            calls: 0,
            cache_features: true,
            job: None,
            job_tick: None,
            schedule: Schedule::Synchronous,
        })
    }

    /// [`Policy::new_trusted`] with room for `B` trunk blocks per encoder.
    pub fn new_trusted_bounded(
        blob: &'a [u8],
        arena: &'a mut [u8],
        trust: &crate::blob::Trust<'_>,
    ) -> Result<Self, Error> {
        crate::blob::verify_trusted(blob, trust)?;
        Self::new_bounded(blob, arena)
    }

    /// The cameras' feature keys, in the order [`Observation::images`] takes their frames.
    pub fn camera_keys(&self) -> impl Iterator<Item = &str> {
        self.header.cameras.iter().map(|k| k.as_str())
    }

    /// The position of camera `key` (e.g. `observation.images.wrist`) in the frame order of
    /// [`Observation::images`]; `UnknownCamera` for a key the model does not have.
    pub fn camera_index(&self, key: &str) -> Result<usize, Error> {
        self.header
            .cameras
            .iter()
            .position(|k| k.as_str() == key)
            .ok_or(Error::UnknownCamera)
    }

    /// The blob header.
    pub fn header(&self) -> &Header {
        &self.header
    }
    /// The model config.
    pub fn config(&self) -> &ModelConfig {
        &self.header.model
    }
    /// The blob this policy reads its weights from (the slice it was built on): what an
    /// integrity re-check ([`crate::integrity::Scrubber`]) checks.
    pub fn blob(&self) -> &'a [u8] {
        self.blob
    }

    /// The memory plan in use.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Clears the observation and action queues and drops any chunk in progress (call on every
    /// environment reset).
    pub fn reset(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.job = None;
        self.job_tick = None;
    }

    /// Reseeds the built-in noise generator (used when `select_action` gets no noise).
    pub fn set_seed(&mut self, seed: u64) {
        self.rng = NoiseRng::new(seed);
    }

    /// Turns the per-frame feature cache on (the default) or off. Off, every chunk re-encodes
    /// every queued frame, exactly as LeRobot does; the actions are identical either way (the
    /// encoder is a pure function of the frame), only the encoder work differs.
    pub fn set_feature_cache(&mut self, on: bool) {
        self.cache_features = on;
    }

    /// Whether the per-frame feature cache (and with it look-ahead encoding) is on.
    pub fn feature_cache(&self) -> bool {
        self.cache_features
    }

    /// Actions still queued.
    pub fn queued_actions(&self) -> usize {
        self.actions.len()
    }
}

#[cfg(test)]
mod tests {
    /// The sizes the fixed capacities give the bound structs (`MAX_BLOCKS` trunk blocks per
    /// encoder, `MAX_CAMERAS` encoders, the planner's `MAX_TENSORS` / `MAX_OPS`).
    #[test]
    fn bound_struct_sizes() {
        extern crate std;
        use core::mem::size_of;
        std::println!(
            "size_of: Policy {} B (Policy<'_, 8>: {} B), Encoders {} B, Unet {} B, Plan {} B, ModelGraph {} B, Graph {} B",
            size_of::<super::Policy>(),
            size_of::<super::Policy<'_, 8>>(),
            size_of::<super::Encoders>(),
            size_of::<crate::unet::Unet>(),
            size_of::<crate::arena::Plan>(),
            size_of::<crate::arena::ModelGraph>(),
            size_of::<crate::planner::Graph>(),
        );
    }
}
