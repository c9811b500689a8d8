//! Cost measurement: what each piece of a chunk-ahead call costs on this device (one encoder
//! run, every UNet op, a call that only pops an action), the table the chunk-ahead planner
//! turns into a work per tick.
#![forbid(unsafe_code)]

use super::model::encode_camera;
use super::observation::{check_obs, normalize_low_dim, Observation};
use super::regions::{cond_parts, regions};
use super::report::elapsed;
use super::Policy;
use crate::error::Error;
use crate::platform::{Clock, NoClock};
use crate::schedule::OpCosts;

impl<'a, const B: usize> Policy<'a, B> {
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
}
