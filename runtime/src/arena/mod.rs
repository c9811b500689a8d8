//! The memory plan: where every buffer lives in the caller's arena. A pure function of the
//! model config; the converter runs the same function and stores the total in the header.
//!
//! ```text
//! [ frames: n_obs × n_cameras × H×W×3 u8 ][pad to 16]
//! [ f32 region:
//!     states    n_obs × (state_dim + env_state_dim)  normalised state queue (each slot: state,
//!               then environment state)
//!     features  n_obs × n_cameras·2K  encoder output cache, one per queue slot (cameras in order)
//!     cond      global_cond_dim        global conditioning of the last chunk
//!     chunk     horizon × action_dim   normalised sample being denoised / last chunk
//!     model_out horizon × action_dim   UNet output of the current step
//!     noise     horizon × action_dim   the last chunk's initial noise
//!     actions   n_action_steps × A     normalised action queue
//!     work      liveness-planned activations of one encoder run / one UNet call ]
//! ```
//!
//! The persistent regions live for the whole program. The work region is laid out by the
//! liveness-based [`crate::planner`] (the generic placer): [`model_graph`] describes the execution order of
//! one encoder run followed by one UNet call as ops and the tensors each uses (activations and
//! op-local scratch), and [`planner::greedy`] gives every tensor an offset. The encoder and UNet
//! never run at the same time, so their tensors share the region. [`encoder`](crate::encoder)
//! and [`unet`](crate::unet) take their buffers from [`Plan::bufs`] with the ids of
//! [`EncoderIds`] / [`UnetIds`], so the code that runs and the plan cannot drift apart without
//! the plan's overlap check or a length assertion failing.
//!
//! The lower bound [`Plan::lower_bound_bytes`] is the frames and persistent regions plus the
//! largest sum of (unpadded) tensor sizes alive at one op; the plan can only exceed it (padding,
//! fragmentation).
//!
//! The module holds the execution order ([`model_graph_for`], with its pause points
//! [`Pauses`]), the tensor ids ([`EncoderIds`], [`UnetIds`]), the sizes and offsets
//! ([`plan_for`], [`Plan`]) and the plan's typed views of one op's tensors ([`Plan::bufs`]).
//!
//! [`planner::greedy`]: crate::planner::greedy
#![forbid(unsafe_code)]

mod graph;
mod ids;
mod offsets;
mod views;

pub use graph::{model_graph, model_graph_for, ModelGraph, Pauses};
pub use ids::{EncBlockIds, EncoderIds, ResIds, UnetIds, MAX_RES_BLOCKS};
pub use offsets::{plan, plan_for, Plan};

#[cfg(test)]
pub(crate) mod tests;
