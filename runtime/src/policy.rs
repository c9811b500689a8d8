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
#![forbid(unsafe_code)]

use crate::arena::{plan, plan_for, Pauses, Plan};
use crate::blob::{Blob, Header, NormStats};
use crate::config::{ModelConfig, MAX_BLOCKS, MAX_CAMERAS, MAX_DDIM_STEPS, MAX_OBS_STEPS};
use crate::ddim;
use crate::encoder::Encoder;
use crate::error::Error;
use crate::normalize::{normalize_vec, unnormalize};
use crate::platform::{Clock, NoClock};
use crate::queue::{ActionQueue, ObsQueue};
use crate::rng::NoiseRng;
use crate::schedule::{advance, Cursor, OpCosts, Work};
pub use crate::schedule::{Aggregate, ChunkAhead, Schedule};
use crate::tname;
use crate::unet::Unet;
use crate::weights::{f32_view_mut, BlobSource, Name, TensorSource};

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

/// What one `select_action` call did, and how long its parts took (by the clock passed to
/// [`Policy::select_action_timed`]; all zero with [`select_action`](Policy::select_action)).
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

fn elapsed(c: &impl Clock, t0: u64) -> u32 {
    c.now_us().saturating_sub(t0).min(u32::MAX as u64) as u32
}

/// How far a chunk computed piecewise has come ([`Policy::begin_chunk`],
/// [`Policy::advance_chunk`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkProgress {
    /// DDIM steps finished so far.
    pub steps_done: usize,
    /// DDIM steps of the blob's schedule.
    pub steps_total: usize,
    /// UNet ops of the next step already run (0 unless paused inside a step).
    pub ops_done: usize,
    /// UNet ops per step ([`Plan::unet_ops`]).
    pub ops_per_step: usize,
}

impl ChunkProgress {
    /// Whether every step has run (the chunk is in [`Policy::last_chunk`]).
    pub fn is_ready(&self) -> bool {
        self.steps_done == self.steps_total
    }
}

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
fn encode_camera<const B: usize>(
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

/// Disjoint views of the f32 region.
struct Regions<'m> {
    states: &'m mut [f32],
    features: &'m mut [f32],
    cond: &'m mut [f32],
    chunk: &'m mut [f32],
    model_out: &'m mut [f32],
    noise: &'m mut [f32],
    actions: &'m mut [f32],
    work: &'m mut [f32],
}

fn regions<'m>(mem: &'m mut [f32], p: &Plan) -> Regions<'m> {
    let (states, r) = mem.split_at_mut(p.features);
    let (features, r) = r.split_at_mut(p.cond - p.features);
    let (cond, r) = r.split_at_mut(p.chunk - p.cond);
    let (chunk, r) = r.split_at_mut(p.model_out - p.chunk);
    let (model_out, r) = r.split_at_mut(p.noise - p.model_out);
    let (noise, r) = r.split_at_mut(p.actions - p.noise);
    let (actions, work) = r.split_at_mut(p.work - p.actions);
    Regions {
        states,
        features,
        cond,
        chunk,
        model_out,
        noise,
        actions,
        work,
    }
}

fn check_finite(what: &'static str, v: &[f32]) -> Result<(), Error> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::NonFiniteInput {
            what,
            index: i as u32,
        }),
        None => Ok(()),
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), Error> {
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
fn normalize_low_dim(norm: &NormStats, o: &Observation<'_>, state: &mut [f32], env: &mut [f32]) {
    normalize_vec(&norm.state, o.state, state);
    normalize_vec(&norm.env_state, o.env_state, env);
}

/// One observation step of global_cond split into its (state, features, environment state)
/// parts; `c` has `cfg.obs_cond_dim()` values.
fn cond_parts<'c>(
    cfg: &ModelConfig,
    c: &'c mut [f32],
) -> (&'c mut [f32], &'c mut [f32], &'c mut [f32]) {
    let (state, rest) = c.split_at_mut(cfg.state_dim as usize);
    let (features, env) = rest.split_at_mut(cfg.image_feature_dim());
    (state, features, env)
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

    /// Chooses when `select_action` computes chunks (default [`Schedule::Synchronous`]); drops
    /// any chunk in progress. `InvalidField` for a chunk-ahead threshold outside
    /// 1..n_action_steps, zero work per tick, or a blend weight outside [0, 1];
    /// `ArenaTooSmall` when the schedule pauses inside UNet steps ([`Work::Macs`]) and the
    /// arena is smaller than that plan ([`Policy::arena_bytes_for`]). Nothing changes on error.
    pub fn set_schedule(&mut self, schedule: Schedule) -> Result<(), Error> {
        if let Schedule::ChunkAhead(ca) = schedule {
            let n_act = self.header.model.n_action_steps as usize;
            if ca.threshold == 0 || ca.threshold >= n_act {
                return Err(Error::InvalidField {
                    field: "chunk-ahead threshold",
                    reason: "must be at least 1 and below n_action_steps",
                });
            }
            if !ca.work_per_tick.is_valid() {
                return Err(Error::InvalidField {
                    field: "chunk-ahead work_per_tick",
                    reason: "must be at least 1",
                });
            }
            if let Aggregate::Blend { old_weight } = ca.aggregate {
                if !(0.0..=1.0).contains(&old_weight) {
                    return Err(Error::InvalidField {
                        field: "chunk-ahead blend weight",
                        reason: "must be in [0, 1]",
                    });
                }
            }
        }
        if schedule.pauses() == Pauses::Ops {
            self.set_pauses(Pauses::Ops)?;
        }
        self.schedule = schedule;
        self.job = None;
        self.job_tick = None;
        Ok(())
    }

    /// Lays the arena out for `pauses` ([`Pauses::Ops`]: a chunk may pause between any two
    /// UNet ops while frames are encoded, as [`Policy::advance_chunk_by`] with [`Work::Macs`]
    /// needs); drops any chunk in progress, keeps the queues (the regions before the work
    /// region do not move). `ArenaTooSmall` when the arena cannot hold that plan;
    /// `InvalidField` for [`Pauses::Steps`] while the schedule pauses inside steps. Nothing
    /// changes on error.
    pub fn set_pauses(&mut self, pauses: Pauses) -> Result<(), Error> {
        if pauses == Pauses::Steps && self.schedule.pauses() == Pauses::Ops {
            return Err(Error::InvalidField {
                field: "pauses",
                reason: "the chunk-ahead schedule's Work::Macs pauses inside UNet steps",
            });
        }
        if pauses != self.plan.pauses {
            let p = plan_for(&self.header.model, pauses);
            let have = self.frames.len() + 4 * self.mem.len();
            if p.total_bytes > have {
                return Err(Error::ArenaTooSmall {
                    needed: p.total_bytes as u64,
                    got: have as u64,
                });
            }
            self.plan = p;
        }
        self.job = None;
        self.job_tick = None;
        Ok(())
    }

    /// The schedule in use.
    pub fn schedule(&self) -> Schedule {
        self.schedule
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

    /// LeRobot `select_action`: writes the next unnormalised action into `action`.
    /// `noise` (horizon × action_dim, normalised space) is used only if a chunk is computed in
    /// this call; `None` draws it from the built-in generator.
    pub fn select_action(
        &mut self,
        obs: &Observation<'_>,
        noise: Option<&[f32]>,
        action: &mut [f32],
    ) -> Result<StepInfo, Error> {
        self.select_action_timed(obs, noise, action, &NoClock)
    }

    /// [`select_action`](Policy::select_action), timing the encoder runs, each denoising step
    /// and the chunk with `clock`.
    pub fn select_action_timed<C: Clock>(
        &mut self,
        obs: &Observation<'_>,
        noise: Option<&[f32]>,
        action: &mut [f32],
        clock: &C,
    ) -> Result<StepInfo, Error> {
        self.select_inner(Some(obs), noise, action, clock)
    }

    /// `select_action` on a copy of the newest queued observation, for a control step whose
    /// observation is missing or bad (see [`crate::guard`]): the queues advance exactly as if
    /// that observation had arrived again (its frames are not encoded again: their features
    /// are reused). [`Error::NoObservation`] after [`reset`](Policy::reset), before any
    /// observation; nothing changes on error.
    pub fn select_action_repeat<C: Clock>(
        &mut self,
        noise: Option<&[f32]>,
        action: &mut [f32],
        clock: &C,
    ) -> Result<StepInfo, Error> {
        self.select_inner(None, noise, action, clock)
    }

    /// `select_action` on `obs`, or (None) on the newest queued observation again.
    fn select_inner<C: Clock>(
        &mut self,
        obs: Option<&Observation<'_>>,
        noise: Option<&[f32]>,
        action: &mut [f32],
        clock: &C,
    ) -> Result<StepInfo, Error> {
        let cfg = &self.header.model;
        let (low, a_dim) = (cfg.low_dim(), cfg.action_dim as usize);
        let (chunk_len, n_obs, n_act) = (
            cfg.chunk_len(),
            cfg.n_obs_steps as usize,
            cfg.n_action_steps as usize,
        );
        match obs {
            Some(o) => check_obs(cfg, self.plan.frame_len, o)?,
            None if !self.obs.is_full() => return Err(Error::NoObservation),
            None => {}
        }
        check_len("action output", a_dim, action.len())?;
        if let Some(n) = noise {
            check_len("noise", chunk_len, n.len())?;
            check_finite("noise", n)?;
        }

        // populate_queues
        let id = self.calls;
        self.calls = self.calls.wrapping_add(1);
        let cap = self.obs.capacity();
        let newest = self.obs.slot(cap - 1);
        let frame_id = match obs {
            Some(_) => {
                let f = self.next_frame;
                self.next_frame = self.next_frame.wrapping_add(1);
                f
            }
            // the same frame id: the copy's features are the newest slot's (no encoder run)
            None => self.obs.frame_id(newest),
        };
        let push = self.obs.push(frame_id);
        let r = regions(self.mem, &self.plan);
        let (fl, nc) = (self.plan.frame_len, cfg.n_cameras as usize);
        for j in 0..push.count {
            let p = (push.first + j) % cap;
            match obs {
                Some(obs) => {
                    for (c, im) in obs.images.iter().enumerate() {
                        let at = (p * nc + c) * fl;
                        self.frames[at..at + fl].copy_from_slice(im);
                    }
                    let (state, env) =
                        r.states[p * low..(p + 1) * low].split_at_mut(cfg.state_dim as usize);
                    normalize_low_dim(&self.header.norm, obs, state, env);
                }
                None => {
                    let f = nc * fl;
                    self.frames.copy_within(newest * f..(newest + 1) * f, p * f);
                    r.states
                        .copy_within(newest * low..(newest + 1) * low, p * low);
                }
            }
        }

        let mut info = StepInfo::default();
        let ahead = match self.schedule {
            Schedule::ChunkAhead(ca) => Some(ca),
            Schedule::Synchronous => None,
        };
        if let Some(ca) = ahead {
            // every frame is encoded in the call it arrives in, so a chunk begins with its
            // whole window cached
            self.encode_slot(n_obs - 1, clock, &mut info);
            if self.job_tick.is_some() {
                let t0 = clock.now_us();
                if self.run_work(ca.work_per_tick, clock, &mut info).is_ready() {
                    self.merge_ahead(id, ca.aggregate);
                    info.chunk_computed = true;
                }
                info.chunk_us = elapsed(clock, t0);
            }
            if self.actions.is_empty() && self.job_tick.is_some() {
                // the queue ran out first: finish the chunk in progress now
                let t0 = clock.now_us();
                self.run_work(Work::Steps(usize::MAX), clock, &mut info);
                self.merge_ahead(id, ca.aggregate);
                info.chunk_computed = true;
                info.chunk_us = info.chunk_us.saturating_add(elapsed(clock, t0));
            }
        }
        if self.actions.is_empty() {
            let t0 = clock.now_us();
            if !self.cache_features && ahead.is_none() {
                self.obs.invalidate_features();
            }
            self.encode_queue(clock, &mut info);
            self.fill_cond_from_queue();
            self.load_noise(noise);
            self.denoise(clock, &mut info);
            let r = regions(self.mem, &self.plan);
            let start = (n_obs - 1) * a_dim;
            let n = n_act * a_dim;
            r.actions[..n].copy_from_slice(&r.chunk[start..start + n]);
            self.actions.fill();
            info.chunk_computed = true;
            info.chunk_us = elapsed(clock, t0);
        }
        let slot = match self.actions.pop() {
            Some(s) => s,
            // unreachable: the queue was refilled above when empty
            None => {
                return Err(Error::InvalidField {
                    field: "n_action_steps",
                    reason: "zero",
                })
            }
        };
        let r = regions(self.mem, &self.plan);
        for (i, a) in action.iter_mut().enumerate() {
            *a = unnormalize(&self.header.norm.action, i, r.actions[slot * a_dim + i]);
        }
        if let Some(ca) = ahead {
            if self.job_tick.is_none() && self.actions.len() <= ca.threshold {
                // begin the next chunk on this call's window (every feature is cached)
                self.fill_cond_from_queue();
                self.load_noise(noise);
                self.start_job();
                self.job_tick = Some(id);
            }
            return Ok(info);
        }
        // Look-ahead encoding: the next chunk is computed `queued + 1` calls from now, on the
        // frames of the last n_obs_steps calls then; this call's frame is among them when
        // `queued ≤ n_obs_steps − 2`. Encoding it now (into the per-frame feature cache) leaves
        // the chunk call at most one encoder run. The features are the same numbers (the
        // encoder is a pure function of the frame), so the actions are bit-identical.
        if self.cache_features && self.actions.len() + 2 <= n_obs {
            self.encode_slot(n_obs - 1, clock, &mut info);
        }
        Ok(info)
    }

    /// Writes a chunk's initial noise into the noise region: `noise` (checked by the caller), or
    /// the built-in generator's next draw.
    fn load_noise(&mut self, noise: Option<&[f32]>) {
        let n = self.header.model.chunk_len();
        let r = regions(self.mem, &self.plan);
        match noise {
            Some(v) => r.noise[..n].copy_from_slice(v),
            None => self.rng.fill_normal(&mut r.noise[..n]),
        }
    }

    /// Merges the ready chunk-ahead chunk into the action queue in call `now` (before it pops):
    /// the chunk begun in call t₀ holds the actions of calls t₀ … t₀ + n_action_steps − 1; those
    /// before `now` are dropped, the others aggregated with the queued action of the same call
    /// where there is one, as LeRobot's client does (queued actions past the chunk's end are
    /// dropped too). The merged queue is assembled in the model-output region (free once the
    /// chunk is ready), then copied to the front of the action region.
    fn merge_ahead(&mut self, now: u32, agg: Aggregate) {
        let cfg = &self.header.model;
        let (a_dim, n_obs, n_act) = (
            cfg.action_dim as usize,
            cfg.n_obs_steps as usize,
            cfg.n_action_steps as usize,
        );
        let t0 = self.job_tick.take().unwrap_or(now);
        self.job = None;
        let late = (now.wrapping_sub(t0) as usize).min(n_act);
        let m = n_act - late;
        let r = regions(self.mem, &self.plan);
        for k in 0..m {
            let src = (n_obs - 1 + late + k) * a_dim;
            let old = (k < self.actions.len()).then(|| self.actions.slot(k) * a_dim);
            for i in 0..a_dim {
                let new = r.chunk[src + i];
                r.model_out[k * a_dim + i] = match (agg, old) {
                    (Aggregate::Blend { old_weight }, Some(o)) => {
                        old_weight * r.actions[o + i] + (1.0 - old_weight) * new
                    }
                    _ => new,
                };
            }
        }
        r.actions[..m * a_dim].copy_from_slice(&r.model_out[..m * a_dim]);
        self.actions.fill_n(m);
    }

    /// Encodes the queued frames whose features are not cached.
    fn encode_queue<C: Clock>(&mut self, clock: &C, info: &mut StepInfo) {
        for i in 0..self.obs.capacity() {
            self.encode_slot(i, clock, info);
        }
    }

    /// Encodes the frame at window position `i` (0 = oldest) unless its features are cached.
    fn encode_slot<C: Clock>(&mut self, i: usize, clock: &C, info: &mut StepInfo) {
        let cfg = &self.header.model;
        let (f, nc) = (cfg.feature_dim(), cfg.n_cameras as usize);
        let big_f = cfg.image_feature_dim();
        let fl = self.plan.frame_len;
        let n_obs = self.obs.capacity();
        let p = self.obs.slot(i);
        if self.obs.is_encoded(p) {
            return;
        }
        if nc == 0 {
            // no camera: nothing to encode
            self.obs.set_encoded(p);
            return;
        }
        let r = regions(self.mem, &self.plan);
        // Another slot may hold the same frame (copies after reset): reuse its features
        // (unless caching is off: then every slot is encoded, as LeRobot does).
        let twin = (0..n_obs).map(|j| self.obs.slot(j)).find(|&q| {
            self.cache_features
                && q != p
                && self.obs.frame_id(q) == self.obs.frame_id(p)
                && self.obs.is_encoded(q)
        });
        match twin {
            Some(q) => r
                .features
                .copy_within(q * big_f..(q + 1) * big_f, p * big_f),
            None => {
                let t0 = clock.now_us();
                for c in 0..nc {
                    let at = (p * nc + c) * fl;
                    let o = p * big_f + c * f;
                    encode_camera(
                        &self.encoders,
                        cfg,
                        &self.header.norm,
                        &self.plan,
                        c,
                        &self.frames[at..at + fl],
                        r.work,
                        &mut r.features[o..o + f],
                    );
                }
                info.frames_encoded += nc as u32;
                // capacity n_obs_steps ≤ MAX_OBS_STEPS
                let _ = info.encode_us.push(elapsed(clock, t0));
            }
        }
        self.obs.set_encoded(p);
    }

    /// global_cond from the queue: per step (oldest first) state, features, environment state.
    fn fill_cond_from_queue(&mut self) {
        let cfg = &self.header.model;
        let (s, f, low) = (
            cfg.state_dim as usize,
            cfg.image_feature_dim(),
            cfg.low_dim(),
        );
        let step = cfg.obs_cond_dim();
        let r = regions(self.mem, &self.plan);
        for i in 0..self.obs.capacity() {
            let p = self.obs.slot(i);
            let (state, env) = r.states[p * low..(p + 1) * low].split_at(s);
            let (cs, cf, ce) = cond_parts(cfg, &mut r.cond[i * step..(i + 1) * step]);
            cs.copy_from_slice(state);
            cf.copy_from_slice(&r.features[p * f..(p + 1) * f]);
            ce.copy_from_slice(env);
        }
    }

    /// Runs the DDIM loop from the noise region into the chunk region, in one go.
    fn denoise<C: Clock>(&mut self, clock: &C, info: &mut StepInfo) {
        self.start_job();
        self.run_work(Work::Steps(usize::MAX), clock, info);
        self.job = None;
        self.job_tick = None;
    }

    /// Loads the noise region into the chunk region: a chunk in progress with no step done.
    fn start_job(&mut self) {
        let n = self.header.model.chunk_len();
        let r = regions(self.mem, &self.plan);
        r.chunk[..n].copy_from_slice(&r.noise[..n]);
        self.job = Some(Cursor::default());
    }

    /// Advances the chunk in progress by `work` ([`advance`]: whole DDIM steps, or UNet ops up
    /// to a MAC budget; each step is one UNet call into the model-output region, then one DDIM
    /// update of the chunk region). Between calls only the chunk and cond regions carry the job
    /// — and, paused inside a step, the UNet tensors a [`Pauses::Ops`] plan keeps apart from
    /// the encoder's — so frames may be encoded in between. Times each step run whole in this
    /// call into `info.step_us`. Returns the progress.
    fn run_work<C: Clock>(&mut self, work: Work, clock: &C, info: &mut StepInfo) -> ChunkProgress {
        let total = self.header.schedule.steps.len();
        let n_ops = self.plan.unet_ops;
        let mut c = self.job.unwrap_or(Cursor { step: total, op: 0 });
        let target = advance(work, c, &self.plan, total);
        while c != target {
            let end = if c.step == target.step {
                target.op
            } else {
                n_ops
            };
            let whole = c.op == 0 && end == n_ops;
            let t0 = clock.now_us();
            self.run_ops(c.step, c.op..end);
            if end == n_ops {
                if whole {
                    // capacity: steps ≤ MAX_DDIM_STEPS
                    let _ = info.step_us.push(elapsed(clock, t0));
                }
                c = Cursor {
                    step: c.step + 1,
                    op: 0,
                };
            } else {
                c.op = end;
            }
        }
        self.job = Some(c);
        self.progress(c)
    }

    /// UNet ops `ops` of DDIM step `step` on the chunk region (into the model-output region),
    /// and the step's DDIM update of the chunk region when `ops` ends the step.
    fn run_ops(&mut self, step: usize, ops: core::ops::Range<usize>) {
        let cfg = &self.header.model;
        let (n, g) = (cfg.chunk_len(), cfg.global_cond_dim());
        let ends_step = ops.end == self.plan.unet_ops;
        let r = regions(self.mem, &self.plan);
        self.unet.forward_ops(
            cfg,
            &self.plan,
            step,
            &r.chunk[..n],
            &r.cond[..g],
            r.work,
            &mut r.model_out[..n],
            ops,
        );
        if ends_step {
            ddim::step(
                &self.header.schedule.steps[step],
                cfg.prediction,
                cfg.clip_sample,
                &r.model_out[..n],
                &mut r.chunk[..n],
            );
        }
    }

    fn progress(&self, c: Cursor) -> ChunkProgress {
        ChunkProgress {
            steps_done: c.step,
            steps_total: self.header.schedule.steps.len(),
            ops_done: c.op,
            ops_per_step: self.plan.unet_ops,
        }
    }

    /// Starts a chunk on `window` (n_obs_steps observations, oldest first) from `noise`, to be
    /// denoised piecewise by [`Policy::advance_chunk`]: the window's frames are encoded now
    /// (one encoder pass each) and its global_cond built; no DDIM step runs yet. The queues
    /// are not touched. Between `advance_chunk` calls anything else may run —
    /// [`encode_frame`](Policy::encode_frame), another policy on another arena — except what
    /// replaces the chunk in progress: `begin_chunk`, [`predict_chunk`](Policy::predict_chunk)
    /// and a `select_action` call that computes a chunk. Stepping a chunk to the end in any
    /// number of calls gives the bits of [`predict_chunk`](Policy::predict_chunk) on the same
    /// inputs.
    pub fn begin_chunk(&mut self, window: &[Observation<'_>], noise: &[f32]) -> Result<(), Error> {
        if matches!(self.schedule, Schedule::ChunkAhead(_)) {
            return Err(Error::InvalidField {
                field: "schedule",
                reason: "begin_chunk needs the synchronous schedule (chunk-ahead owns the chunk in progress)",
            });
        }
        let cfg = &self.header.model;
        check_len("observation window", cfg.n_obs_steps as usize, window.len())?;
        for o in window {
            check_obs(cfg, self.plan.frame_len, o)?;
        }
        check_len("noise", cfg.chunk_len(), noise.len())?;
        check_finite("noise", noise)?;
        let step = cfg.obs_cond_dim();
        let r = regions(self.mem, &self.plan);
        for (i, o) in window.iter().enumerate() {
            let (cs, cf, ce) = cond_parts(cfg, &mut r.cond[i * step..(i + 1) * step]);
            normalize_low_dim(&self.header.norm, o, cs, ce);
            let f = cfg.feature_dim();
            for (c, im) in o.images.iter().enumerate() {
                encode_camera(
                    &self.encoders,
                    cfg,
                    &self.header.norm,
                    &self.plan,
                    c,
                    im,
                    r.work,
                    &mut cf[c * f..(c + 1) * f],
                );
            }
        }
        r.noise[..noise.len()].copy_from_slice(noise);
        self.start_job();
        Ok(())
    }

    /// Runs up to `max_steps` more DDIM steps (one UNet call each) of the chunk
    /// [`begin_chunk`](Policy::begin_chunk) started; when the progress is ready the chunk
    /// (normalised, horizon × action_dim) is in [`last_chunk`](Policy::last_chunk). Steps past
    /// the end are not run, so a ready chunk stays as it is. `NoChunkInProgress` when none was
    /// begun or a synchronous chunk replaced it.
    pub fn advance_chunk(&mut self, max_steps: usize) -> Result<ChunkProgress, Error> {
        self.advance_chunk_by(Work::Steps(max_steps))
    }

    /// [`advance_chunk`](Policy::advance_chunk) by any [`Work`]: [`Work::Macs`] runs UNet ops up
    /// to that many multiply-accumulates and may pause inside a step, which needs the
    /// [`Pauses::Ops`] layout ([`Policy::set_pauses`]; `InvalidField` otherwise) — then
    /// [`encode_frame`](Policy::encode_frame) may run between calls and the chunk's bits stay
    /// those of an uninterrupted one.
    pub fn advance_chunk_by(&mut self, work: Work) -> Result<ChunkProgress, Error> {
        // (a chunk-ahead schedule's chunk is advanced by select_action only)
        if self.job.is_none() || self.job_tick.is_some() {
            return Err(Error::NoChunkInProgress);
        }
        if !work.is_valid() {
            return Err(Error::InvalidField {
                field: "work",
                reason: "must be at least 1",
            });
        }
        if matches!(work, Work::Macs(_)) && self.plan.pauses != Pauses::Ops {
            return Err(Error::InvalidField {
                field: "work",
                reason: "pausing inside a UNet step needs set_pauses(Pauses::Ops)",
            });
        }
        Ok(self.run_work(work, &NoClock, &mut StepInfo::default()))
    }

    /// The progress of the chunk begun with [`begin_chunk`](Policy::begin_chunk), `None` when
    /// there is none.
    pub fn chunk_progress(&self) -> Option<ChunkProgress> {
        self.job.map(|c| self.progress(c))
    }

    /// LeRobot `predict_action_chunk` on empty queues: encodes `window` (n_obs_steps
    /// observations, oldest first), denoises from `noise` and writes the normalised chunk
    /// (horizon × action_dim) into `chunk`. The queues are not touched.
    pub fn predict_chunk(
        &mut self,
        window: &[Observation<'_>],
        noise: &[f32],
        chunk: &mut [f32],
    ) -> Result<(), Error> {
        let chunk_len = self.header.model.chunk_len();
        check_len("chunk output", chunk_len, chunk.len())?;
        self.begin_chunk(window, noise)?;
        self.run_work(Work::Steps(usize::MAX), &NoClock, &mut StepInfo::default());
        self.job = None;
        let r = regions(self.mem, &self.plan);
        chunk.copy_from_slice(&r.chunk[..chunk_len]);
        Ok(())
    }

    /// global_cond of the last chunk.
    pub fn last_global_cond(&self) -> &[f32] {
        let g = self.header.model.global_cond_dim();
        &self.mem[self.plan.cond..self.plan.cond + g]
    }
    /// The last chunk, normalised (horizon × action_dim).
    pub fn last_chunk(&self) -> &[f32] {
        &self.mem[self.plan.chunk..self.plan.chunk + self.header.model.chunk_len()]
    }
    /// Encoder features of observation step `s` (0 = oldest) of the last chunk: every
    /// camera's, in camera order.
    pub fn last_features(&self, s: usize) -> &[f32] {
        let cfg = &self.header.model;
        let (sd, f) = (cfg.state_dim as usize, cfg.image_feature_dim());
        let base = self.plan.cond + s * cfg.obs_cond_dim() + sd;
        &self.mem[base..base + f]
    }

    /// One UNet call at DDIM step index `step` on `sample` (horizon × action_dim) with the last
    /// chunk's global_cond, into `out`; for latency budgeting and diagnostics.
    pub fn unet_step(&mut self, step: usize, sample: &[f32], out: &mut [f32]) -> Result<(), Error> {
        let cfg = &self.header.model;
        let n = cfg.chunk_len();
        check_len("sample", n, sample.len())?;
        check_len("model output", n, out.len())?;
        if step >= self.header.schedule.steps.len() {
            return Err(Error::InputSize {
                what: "step index (must be below the DDIM step count)",
                expected: self.header.schedule.steps.len() as u32,
                got: step as u32,
            });
        }
        let g = cfg.global_cond_dim();
        let r = regions(self.mem, &self.plan);
        self.unet
            .forward(cfg, &self.plan, step, sample, &r.cond[..g], r.work, out);
        // the work region now holds this call's tensors: a chunk paused inside a step is gone
        if self.job.is_some_and(|c| c.op > 0) {
            self.job = None;
            self.job_tick = None;
        }
        Ok(())
    }

    /// Measures what each piece of a chunk-ahead call costs here, with `clock` and the current
    /// thread count, `reps` times each after one unrecorded warm-up run (the slowest and
    /// fastest kept): one encoder run of
    /// `obs.image`, every UNet op of the plan in order (the DDIM update counted in the last op;
    /// the steps taken in turn, from generator noise, conditioned on `obs`), and a call that
    /// only pops a queued action. The planner ([`crate::schedule::plan_chunk_ahead`]) turns
    /// the table into a work per tick. Uses the queues and the arena: the policy is
    /// [`reset`](Policy::reset) afterwards (its noise generator is not advanced).
    /// `InvalidField` for `reps` = 0, the usual input errors for `obs`.
    pub fn measure_costs<C: Clock>(
        &mut self,
        clock: &C,
        obs: &Observation<'_>,
        reps: u32,
        costs: &mut OpCosts,
    ) -> Result<(), Error> {
        check_obs(&self.header.model, self.plan.frame_len, obs)?;
        if reps == 0 {
            return Err(Error::InvalidField {
                field: "reps",
                reason: "must be at least 1",
            });
        }
        self.reset();
        let cfg = self.header.model.clone();
        let (n, f) = (cfg.chunk_len(), cfg.image_feature_dim());
        let f1 = cfg.feature_dim();
        let step = cfg.obs_cond_dim();
        let total = self.header.schedule.steps.len();
        let n_ops = self.plan.unet_ops;
        *costs = OpCosts {
            unet_ops: n_ops,
            reps,
            ..OpCosts::default()
        };
        // rep 0 warms caches and the thread pool and is not recorded
        for rep in 0..=reps {
            let r = regions(self.mem, &self.plan);
            let t0 = clock.now_us();
            for (c, im) in obs.images.iter().enumerate() {
                encode_camera(
                    &self.encoders,
                    &cfg,
                    &self.header.norm,
                    &self.plan,
                    c,
                    im,
                    r.work,
                    &mut r.features[c * f1..(c + 1) * f1],
                );
            }
            if rep > 0 {
                costs.encoder.add(elapsed(clock, t0), rep == 1);
            }
        }
        {
            let r = regions(self.mem, &self.plan);
            for i in 0..cfg.n_obs_steps as usize {
                let (cs, cf, ce) = cond_parts(&cfg, &mut r.cond[i * step..(i + 1) * step]);
                normalize_low_dim(&self.header.norm, obs, cs, ce);
                cf.copy_from_slice(&r.features[..f]);
            }
            // the calibration's own noise: the policy's generator is left where it was
            let mut rng = self.rng.clone();
            rng.fill_normal(&mut r.chunk[..n]);
        }
        for rep in 0..=reps {
            let step = rep as usize % total.max(1);
            for k in 0..n_ops {
                let t0 = clock.now_us();
                self.run_ops(step, k..k + 1);
                if rep > 0 {
                    costs.unet_op[k].add(elapsed(clock, t0), rep == 1);
                }
            }
        }
        // a call that only pops: the synchronous schedule with a full action queue
        let schedule = core::mem::take(&mut self.schedule);
        let mut action = [0.0f32; crate::config::MAX_VEC_DIM];
        let a_dim = cfg.action_dim as usize;
        for rep in 0..reps {
            self.actions.fill();
            let t0 = clock.now_us();
            let res = self.select_action_timed(obs, None, &mut action[..a_dim], &NoClock);
            costs.call_overhead.add(elapsed(clock, t0), rep == 0);
            if let Err(e) = res {
                self.schedule = schedule;
                self.reset();
                return Err(e);
            }
        }
        self.schedule = schedule;
        self.reset();
        Ok(())
    }

    /// Encodes one frame (u8 HWC) of the first camera into `out` (feature_dim values), outside
    /// the queues; for diagnostics such as NC metrics on encoder features.
    pub fn encode_frame(&mut self, image: &[u8], out: &mut [f32]) -> Result<(), Error> {
        self.encode_camera_frame(0, image, out)
    }

    /// [`encode_frame`](Policy::encode_frame) for camera `camera` (its encoder and image
    /// statistics); `InputSize` for a camera the model does not have.
    pub fn encode_camera_frame(
        &mut self,
        camera: usize,
        image: &[u8],
        out: &mut [f32],
    ) -> Result<(), Error> {
        let cfg = &self.header.model;
        if camera >= cfg.n_cameras as usize {
            return Err(Error::InputSize {
                what: "camera index (must be below the camera count)",
                expected: cfg.n_cameras as u32,
                got: camera.min(u32::MAX as usize) as u32,
            });
        }
        check_len("image", self.plan.frame_len, image.len())?;
        check_len("feature output", cfg.feature_dim(), out.len())?;
        let r = regions(self.mem, &self.plan);
        encode_camera(
            &self.encoders,
            cfg,
            &self.header.norm,
            &self.plan,
            camera,
            image,
            r.work,
            out,
        );
        Ok(())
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
