//! The policy's f32 arena region cut into its disjoint parts (state queue, feature cache,
//! global conditioning, chunk, model output, noise, action queue, work region) by the memory
//! plan, and one observation step of the global conditioning cut into its parts.
#![forbid(unsafe_code)]

use crate::arena::Plan;
use crate::config::ModelConfig;

/// Disjoint views of the f32 region.
pub(super) struct Regions<'m> {
    pub(super) states: &'m mut [f32],
    pub(super) features: &'m mut [f32],
    pub(super) cond: &'m mut [f32],
    pub(super) chunk: &'m mut [f32],
    pub(super) model_out: &'m mut [f32],
    pub(super) noise: &'m mut [f32],
    pub(super) actions: &'m mut [f32],
    pub(super) work: &'m mut [f32],
}

pub(super) fn regions<'m>(mem: &'m mut [f32], p: &Plan) -> Regions<'m> {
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

/// One observation step of global_cond split into its (state, features, environment state)
/// parts; `c` has `cfg.obs_cond_dim()` values.
pub(super) fn cond_parts<'c>(
    cfg: &ModelConfig,
    c: &'c mut [f32],
) -> (&'c mut [f32], &'c mut [f32], &'c mut [f32]) {
    let (state, rest) = c.split_at_mut(cfg.state_dim as usize);
    let (features, env) = rest.split_at_mut(cfg.image_feature_dim());
    (state, features, env)
}
