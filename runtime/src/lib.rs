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
//!
//! ## Use
//!
//! A device loads the blob once (in place: flash, or an aligned `static`), gives the policy an
//! arena of [`Policy::arena_bytes`], and calls [`Policy::select_action`] once per control tick,
//! [`Policy::reset`] at the start of an episode. Nothing allocates; every failure is an
//! [`Error`], never a panic:
//!
//! ```
//! use wrist_runtime::blob::AlignedBlob;
//! use wrist_runtime::{Error, Observation, Policy};
//!
//! // A blob, 4-byte aligned (flash, a static, or a file read into aligned memory): here the
//! // tiny environment-state policy of the runtime's fixtures (no camera, 2-D state, 16-D
//! // environment state, 2-D actions, 8 actions per chunk).
//! static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("../fixtures/tiny-state.blob"));
//! let blob: &[u8] = &BLOB.0;
//!
//! let need = Policy::arena_bytes(blob)?; // validates the blob first
//! let mut arena = AlignedBlob([0u8; 8192]);
//! assert!(need <= arena.0.len());
//! let mut policy = Policy::new(blob, &mut arena.0)?; // borrows the weights in place
//! policy.reset(); // at the start of every episode
//!
//! // One control tick: the frames (none here), the raw state in; the next action out. A chunk
//! // is computed when the action queue is empty: on the first tick and every 8th after it.
//! let mut action = [0.0f32; 2];
//! for tick in 0..10 {
//!     let state = [100.0 + tick as f32, 200.0];
//!     let env_state = [256.0f32; 16];
//!     let obs = Observation { images: &[], state: &state, env_state: &env_state };
//!     let info = policy.select_action(&obs, None, &mut action)?;
//!     assert_eq!(info.chunk_computed, tick % 8 == 0);
//!     assert!(action.iter().all(|a| a.is_finite()));
//! }
//!
//! // Bytes that are not a blob are refused with a typed error, never a panic:
//! let junk = AlignedBlob([0x55u8; 64]);
//! assert_eq!(Policy::arena_bytes(&junk.0), Err(Error::BadMagic));
//! # Ok::<(), Error>(())
//! ```
//!
//! The noise generator is fixed by its seed on every target ([`rng`]):
//!
//! ```
//! let mut rng = wrist_runtime::rng::NoiseRng::new(0);
//! let mut z = [0.0f32; 3];
//! rng.fill_normal(&mut z);
//! assert_eq!(z, [-0.45275763, 0.20776607, 2.650605]);
//! ```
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
