//! When and how a chunk is computed: the schedule and the arena's pause points, the chunk in
//! progress advanced by DDIM steps or UNet-op budgets ([`Policy::begin_chunk`],
//! [`Policy::advance_chunk_by`]), [`Policy::predict_chunk`] in one go, and the last chunk's
//! results.
#![forbid(unsafe_code)]

use super::model::encode_camera;
use super::observation::{check_finite, check_len, check_obs, normalize_low_dim, Observation};
use super::regions::{cond_parts, regions};
use super::report::{elapsed, ChunkProgress, StepInfo};
use super::Policy;
use crate::arena::{plan_for, Pauses};
use crate::ddim;
use crate::error::Error;
use crate::platform::{Clock, NoClock};
use crate::schedule::{advance, Aggregate, Cursor, Schedule, Work};

impl<'a, const B: usize> Policy<'a, B> {
    /// Chooses when `select_action` computes chunks (default [`Schedule::Synchronous`]); drops
    /// any chunk in progress. `InvalidField` for a chunk-ahead threshold outside
    /// 1..n_action_steps, zero work per tick, or a blend weight outside [0, 1];
    /// `ArenaTooSmall` when the schedule pauses inside UNet steps ([`Work::Macs`]) and the
    /// arena is smaller than that plan ([`Policy::arena_bytes_for`]). Nothing changes on error.
    ///
    /// ```
    /// use wrist_runtime::{Aggregate, ChunkAhead, Error, Observation, Policy, Schedule, Work};
    /// # use wrist_runtime::blob::AlignedBlob;
    /// # static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("../../fixtures/tiny-state.blob"));
    /// # let blob: &[u8] = &BLOB.0;
    /// # let mut arena = AlignedBlob([0u8; 8192]);
    /// let mut p = Policy::new(blob, &mut arena.0)?;
    /// // compute the next chunk ahead, one DDIM step per tick, once 4 actions are left
    /// let ahead = ChunkAhead {
    ///     threshold: 4,
    ///     work_per_tick: Work::Steps(1),
    ///     aggregate: Aggregate::Blend { old_weight: 0.3 },
    /// };
    /// p.set_schedule(Schedule::ChunkAhead(ahead))?;
    /// let (state, env) = ([100.0f32, 200.0], [256.0f32; 16]);
    /// let mut action = [0.0f32; 2];
    /// for _ in 0..24 {
    ///     let obs = Observation { images: &[], state: &state, env_state: &env };
    ///     p.select_action(&obs, None, &mut action)?;
    ///     assert!(action.iter().all(|a| a.is_finite()));
    /// }
    /// // a threshold that leaves no time to compute is refused, and nothing changes
    /// let bad = ChunkAhead { threshold: 8, ..ahead };
    /// assert!(matches!(p.set_schedule(Schedule::ChunkAhead(bad)), Err(Error::InvalidField { .. })));
    /// assert_eq!(p.schedule(), Schedule::ChunkAhead(ahead));
    /// # Ok::<(), Error>(())
    /// ```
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

    /// Loads the noise region into the chunk region: a chunk in progress with no step done.
    pub(super) fn start_job(&mut self) {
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
    pub(super) fn run_work<C: Clock>(
        &mut self,
        work: Work,
        clock: &C,
        info: &mut StepInfo,
    ) -> ChunkProgress {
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
    pub(super) fn run_ops(&mut self, step: usize, ops: core::ops::Range<usize>) {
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
    ///
    /// ```
    /// use wrist_runtime::{Observation, Policy};
    /// # use wrist_runtime::blob::AlignedBlob;
    /// # static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("../../fixtures/tiny-state.blob"));
    /// # let blob: &[u8] = &BLOB.0;
    /// # let mut arena = AlignedBlob([0u8; 8192]);
    /// let mut p = Policy::new(blob, &mut arena.0)?;
    /// let (state, env) = ([100.0f32, 200.0], [256.0f32; 16]);
    /// let obs = Observation { images: &[], state: &state, env_state: &env };
    /// let window = [obs, obs]; // n_obs_steps observations, oldest first
    /// let noise = [0.1f32; 16 * 2]; // horizon × action_dim
    /// let mut whole = [0.0f32; 16 * 2];
    /// p.predict_chunk(&window, &noise, &mut whole)?;
    ///
    /// // The same chunk one DDIM step per call (say one per control tick): the same bits.
    /// p.begin_chunk(&window, &noise)?;
    /// let mut calls = 1;
    /// while !p.advance_chunk(1)?.is_ready() {
    ///     calls += 1;
    /// }
    /// assert_eq!(calls, 4); // DDIM 4
    /// assert_eq!(p.last_chunk(), &whole[..]);
    /// # Ok::<(), wrist_runtime::Error>(())
    /// ```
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
}
