//! # wrist-convert
//!
//! Host side of wrist: reads LeRobot diffusion-policy checkpoints ([`lerobot`]), writes the
//! runtime's blob ([`write`](mod@write)), inspects blobs ([`inspect`]), runs the golden closed rollout
//! ([`rollout`]), rebuilds deterministic test weights ([`wgen`]) and signs blobs ([`sign`]). The `wrist` binary is the CLI.
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod aligned;
pub mod budget;
pub mod calibrate;
pub mod dataset;
pub mod embed;
pub mod error;
pub mod export;
pub mod hessian;
pub mod inspect;
pub mod lerobot;
pub mod noise_schedule;
pub mod progress;
pub mod quant;
pub mod rollout;
pub mod sign;
pub mod st_write;
pub mod verify;
pub mod video;
pub mod wgen;
pub mod write;

pub use aligned::AlignedBytes;
pub use error::ConvertError;
pub use progress::Progress;
pub use write::{convert_dir, ConvertOptions, Converted};
