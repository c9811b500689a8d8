//! `select_action`: one control tick through the observation and action queues, computing a
//! chunk when the action queue is empty (or, with chunk-ahead, a piece of the next chunk each
//! tick), with the per-frame feature cache and look-ahead encoding.
#![forbid(unsafe_code)]

use super::model::encode_camera;
use super::observation::{check_finite, check_len, check_obs, normalize_low_dim, Observation};
use super::regions::{cond_parts, regions};
use super::report::{elapsed, StepInfo};
use super::Policy;
use crate::error::Error;
use crate::normalize::unnormalize;
use crate::platform::{Clock, NoClock};
use crate::schedule::{Aggregate, Schedule, Work};

impl<'a, const B: usize> Policy<'a, B> {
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
}
