//! `firmware-sim`: a Push-T simulator faithful to gym-pusht 0.1.8.
//!
//! * [`np_random`]: numpy SeedSequence/PCG64/Generator, bit-exact resets.
//! * [`geom`]: constants, block geometry, keypoints, coverage (exact convex clipping), reward.
//! * [`physics`]: the Chipmunk 7 subset Push-T uses (GJK/EPA, contact clipping, arbiter cache,
//!   warm starting, slop/bias position correction, damping 0).
//! * [`env`](mod@env): the environment (reset, step, observations, info).
//! * [`render`]: pygame/cv2-exact 512×512 frame and 96×96 observation.
//! * [`scripted`]: the scripted mover of the golden data.
//! * [`device`]: the device loop (the runtime drives the simulator under a deadline).
//! * [`soak`]: the device loop over many episodes, checking allocations, arena, blob, memory
//!   and latency drift.
//! * [`media`]: GIF of an episode, PNG plots.
//! * [`expert`]: the sampling-based MPC expert (cross-entropy method on the simulator itself).
//! * [`dataset`]: LeRobot v3.0 demonstration datasets (parquet, PNG image features).
//! * [`faults`]: fault injection in the device loop (dropped, stale, zeroed, corrupted frames,
//!   NaN states, overruns) and what the runtime's guard did about them.
//! * [`dagger`]: DAgger-style datasets: a policy acts, the expert labels the states it visits.
//! * [`golden`]: reading the gym-pusht golden data and checking against it (`check-golden`).
//! * [`quantile`]: quantiles, the one definition behind every percentile printed or written.

pub mod dagger;
pub mod dataset;
pub mod device;
pub mod env;
pub mod expert;
pub mod faults;
pub mod geom;
pub mod golden;
pub mod media;
pub mod nc;
pub mod nc_report;
pub mod np_random;
pub mod physics;
pub mod quantile;
pub mod render;
pub mod repo;
pub mod scripted;
pub mod soak;
pub mod vec2;

pub use env::{BodyState, PushT, StepInfo};
pub use render::{Frame512, Obs96};
