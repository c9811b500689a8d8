//! `wrist run`: the golden closed rollout on io.safetensors inputs, outputs to safetensors.

use super::common::load;
use anyhow::{anyhow, Result};
use std::path::PathBuf;
use std::time::Instant;
use wrist_convert::{rollout, AlignedBytes};
use wrist_runtime::Policy;

#[derive(clap::Args)]
pub struct RunArgs {
    /// The blob.
    blob: PathBuf,
    /// io.safetensors with obs.image, obs.state, noise (and obs.env_state: see `verify`).
    #[arg(long)]
    inputs: PathBuf,
    /// Output safetensors (action, chunk, features, global_cond).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: RunArgs) -> Result<()> {
    let RunArgs { blob, inputs, out } = args;
    let bytes = load(&blob)?;
    let io = rollout::read_inputs(&inputs)?;
    let need =
        Policy::arena_bytes(bytes.as_slice()).map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(bytes.as_slice(), arena.as_mut_slice())
        .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    let t = Instant::now();
    let o = rollout::run(&mut p, &io)?;
    let cfg = p.config().clone();
    rollout::write_outputs(&out, &cfg, io.steps, &o)?;
    println!(
        "{} steps, {} chunks, {} frames encoded in {:.2} s → {}",
        io.steps,
        o.chunks,
        o.frames_encoded,
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
