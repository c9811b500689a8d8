//! The `firmware-sim` subcommands, one module each: its arguments and its `run`. Part of the
//! binary only (`src/lib.rs` is the library crate and does not include them); they use the
//! library by name (`firmware_sim::…`). `record`, `expert`, `dagger` and `nc-report` have their
//! arguments and their `run_cli` in the library, beside what they run.
//!
//! * [`run`]: the device loop (the default), with [`schedule`] (when chunks are computed) and
//!   [`policies`] (the trained and the untrained default policies).
//! * [`compare_blobs`], [`soak`], [`check_golden`].
//! * [`common`]: the loop with a progress bar, loading a blob, exit codes.

pub mod check_golden;
pub mod common;
pub mod compare_blobs;
pub mod policies;
pub mod run;
pub mod schedule;
pub mod soak;
