//! # wrist-runtime
//!
//! A `#![no_std]`, heap-free runtime for visuomotor diffusion policies as LeRobot builds them
//! (ResNet18 vision encoder → SpatialSoftmax → Linear/ReLU, feeding a 1-D conditional UNet that a
//! fixed-step DDIM sampler runs), read in place from one blob written by `wrist convert`.
//!
//! Where things are:
//! - [`blob`]: the blob format (preamble, postcard header, aligned weight section, CRC) and its
//!   validation; [`signature`]: the optional Ed25519 signature section and its verification
//!   against trusted keys ([`Policy::new_trusted`]). [`config`]: the model configuration the header carries.
//! - [`kernels`]: conv2d, conv1d, transposed conv1d, linear (one SIMD micro-kernel on packed
//!   weights, AVX-512/AVX2/NEON/portable; with `std`, optionally on several threads), GroupNorm,
//!   activations, pooling.
//! - [`encoder`]: the ResNet18 trunk, SpatialSoftmax and head. [`unet`]: ConditionalUnet1D.
//! - [`ddim`]: the sampler step. [`normalize`]: LeRobot's (un)normalisation.
//! - [`queue`]: LeRobot's observation and action queue semantics. [`policy`]: `Policy`, which
//!   ties them together in a caller-provided arena. [`schedule`]: when chunks are computed
//!   (synchronous, chunk-ahead by DDIM steps or by UNet-op MAC budgets) and the budget planner. [`arena`]: the memory plan, built by the
//!   liveness-based [`planner`].
//! - [`guard`]: what the controller sends when an observation is missing, stale or malformed, a
//!   state is not finite or out of range, a step overran or the weights changed (a defined
//!   fallback, never an error; every action finite and inside the bounds); [`integrity`]: the
//!   re-check of the blob's bytes in flight, a bounded number per control step.
//! - [`rng`]: the documented portable noise generator. [`platform`]: clock/camera/actuator seams.
#![no_std]
#![deny(missing_docs)]
#![deny(unsafe_code)]
#![warn(clippy::all)]

#[cfg(any(test, feature = "std"))]
extern crate std;

mod fmt;

pub mod arena;
pub mod blob;
pub mod config;
pub mod crc;
pub mod ddim;
pub mod encoder;
pub mod error;
pub mod guard;
pub mod integrity;
pub mod kernels;
pub mod layout;
pub mod normalize;
pub mod planner;
pub mod platform;
pub mod policy;
pub mod queue;
pub mod resize;
pub mod rng;
pub mod schedule;
pub mod signature;
pub mod unet;
pub mod weights;

pub use error::Error;
pub use policy::{ChunkProgress, Observation, Policy, StepInfo};
pub use schedule::{Aggregate, ChunkAhead, Schedule, Work};
