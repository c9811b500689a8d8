//! The `wrist` subcommands, one module each: its arguments (`XArgs`, flattened into
//! `main.rs`'s `Cmd::X`) and its `run`. Part of the binary only (`src/lib.rs` is the library
//! crate and does not include them); the subcommand modules use the library by name
//! (`wrist_convert::…`) and, inside the binary, only [`common`].

pub mod common;
pub mod convert;
pub mod demo;
pub mod export_lerobot;
pub mod inspect;
pub mod keygen;
pub mod plan;
pub mod run;
pub mod sign;
pub mod synth;
pub mod verify;
