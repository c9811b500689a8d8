//! The plan's sizes and offsets: where the frames, every persistent region and every tensor of
//! the work region live in the arena ([`Plan`]), computed from the model config by
//! [`plan_for`] (the work region laid out by [`planner::greedy`]).
#![forbid(unsafe_code)]

use super::graph::{model_graph_for, Pauses};
use super::ids::{EncoderIds, UnetIds};
use crate::config::ModelConfig;
use crate::planner::{self, Phase, MAX_TENSORS};

/// Offsets (in f32 elements from the start of the f32 region) and sizes of everything.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    /// Bytes of the u8 frame queue, n_obs × n_cameras frames (before the f32 region, padded to
    /// 16).
    pub frame_bytes: usize,
    /// Bytes of one camera's frame (0 without a camera).
    pub frame_len: usize,
    /// State queue.
    pub states: usize,
    /// Feature cache.
    pub features: usize,
    /// Global conditioning.
    pub cond: usize,
    /// Denoised sample.
    pub chunk: usize,
    /// UNet output.
    pub model_out: usize,
    /// Initial noise.
    pub noise: usize,
    /// Action queue.
    pub actions: usize,
    /// Start of the planned work region.
    pub work: usize,
    /// Elements of the work region.
    pub work_len: usize,
    /// f32 elements in all.
    pub f32_len: usize,
    /// The encoder's tensor ids.
    pub encoder: EncoderIds,
    /// The UNet's tensor ids.
    pub unet: UnetIds,
    /// (offset within the work region, elements) of every tensor of
    /// [`model_graph`](super::model_graph).
    pub spans: [(usize, usize); MAX_TENSORS],
    /// Arena bytes needed.
    pub total_bytes: usize,
    /// Bytes that must be alive at once at the worst op (see the module docs).
    pub lower_bound_bytes: usize,
    /// The op of [`model_graph`](super::model_graph) where the lower bound is reached.
    pub lower_bound_op: usize,
    /// The op where the planned work region reaches its end.
    pub peak_op: usize,
    /// Where a chunk in progress may pause.
    pub pauses: Pauses,
    /// Index in [`model_graph`](super::model_graph) of the UNet's first op (the ones before
    /// are the encoder's).
    pub unet_op0: usize,
    /// Ops of one UNet call.
    pub unet_ops: usize,
    /// Multiply-accumulates of each UNet op, in execution order (`unet_ops` entries).
    pub unet_op_macs: [u64; planner::MAX_OPS],
}

fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

/// The whole plan for `cfg` (which must have passed [`ModelConfig::validate`]), pausable
/// between DDIM steps: the plan the blob header records.
pub fn plan(cfg: &ModelConfig) -> Plan {
    plan_for(cfg, Pauses::Steps)
}

/// The whole plan for `cfg` with the given pause points.
pub fn plan_for(cfg: &ModelConfig, pauses: Pauses) -> Plan {
    let n_obs = cfg.n_obs_steps as usize;
    let n_cams = cfg.n_cameras as usize;
    let frame_len = if n_cams == 0 {
        0
    } else {
        cfg.image.frame_bytes()
    };
    let frame_bytes = round_up(n_obs * n_cams * frame_len, 16);
    let chunk_len = cfg.chunk_len();
    let mut off = 0usize;
    let mut persistent = 0usize;
    let mut take = |n: usize| {
        let o = off;
        off += round_up(n, 4);
        persistent += n;
        o
    };
    let states = take(n_obs * cfg.low_dim());
    let features = take(n_obs * cfg.image_feature_dim());
    let cond = take(cfg.global_cond_dim());
    let chunk = take(chunk_len);
    let model_out = take(chunk_len);
    let noise = take(chunk_len);
    let actions = take(cfg.n_action_steps as usize * cfg.action_dim as usize);
    let mg = model_graph_for(cfg, pauses);
    let placed = planner::greedy(&mg.graph);
    let ops = mg.graph.ops();
    let unet_op0 = ops
        .iter()
        .position(|o| o.phase == Phase::Unet)
        .unwrap_or(ops.len());
    let unet_ops = ops.len() - unet_op0;
    let mut unet_op_macs = [0u64; planner::MAX_OPS];
    unet_op_macs[..unet_ops].copy_from_slice(&mg.graph.macs()[unet_op0..]);
    let work = take(placed.extent);
    let f32_len = off;
    let mut spans = [(0usize, 0usize); MAX_TENSORS];
    for (i, t) in mg.graph.tensors().iter().enumerate() {
        spans[i] = (placed.offsets[i], t.size);
    }
    let (lb, lower_bound_op) = mg.graph.lower_bound();
    // `persistent` now also counts the work region; the bound counts exact sizes instead
    let persistent = persistent - placed.extent;
    Plan {
        frame_bytes,
        frame_len,
        states,
        features,
        cond,
        chunk,
        model_out,
        noise,
        actions,
        work,
        work_len: placed.extent,
        f32_len,
        encoder: mg.encoder,
        unet: mg.unet,
        spans,
        total_bytes: frame_bytes + 4 * f32_len,
        lower_bound_bytes: n_obs * n_cams * frame_len + 4 * (persistent + lb),
        lower_bound_op,
        peak_op: planner::peak_op(&mg.graph, &placed),
        pauses,
        unet_op0,
        unet_ops,
        unet_op_macs,
    }
}
