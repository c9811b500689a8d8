//! Reading LeRobot `pretrained_model/` folders: config.json (0.6-style draccus JSON, also what
//! ≤0.3 wrote), model.safetensors, and the pre/post-processor normaliser files (0.4+), or the
//! in-model normalisation buffers of ≤0.3 checkpoints.
//!
//! - [`parse_config`] reads config.json into the runtime's model config, refusing every setting
//!   that changes inference and is not implemented;
//! - [`Tensors`] reads model.safetensors (and the processors' statistics files);
//! - [`read_stats`] builds each feature's normalisation from the processor files or the
//!   in-model buffers.

mod config;
mod json;
mod stats;
mod tensors;

pub use config::{parse_config, Features, ParsedConfig, SchedulerConfig};
pub use stats::{read_stats, Stats, StatsSource};
pub use tensors::{TensorData, Tensors};
