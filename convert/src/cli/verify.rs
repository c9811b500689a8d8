//! `wrist verify`: a (quantised) blob against the f32 path on a rollout; exit 1 outside the
//! bounds.

use anyhow::{anyhow, Context, Result};
use std::path::PathBuf;
use wrist_convert::{convert_dir, rollout, AlignedBytes, ConvertOptions};
use wrist_runtime::blob::Blob;

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// The blob to check.
    blob: PathBuf,
    /// The f32 blob of the same policy, or its pretrained_model folder.
    #[arg(long)]
    against: PathBuf,
    /// io.safetensors rollout inputs (obs.image, obs.state, noise; obs.env_state for a policy
    /// with an environment state, which may then leave out obs.image if it has no camera).
    #[arg(long)]
    inputs: PathBuf,
}

pub fn run(args: VerifyArgs) -> Result<()> {
    let VerifyArgs {
        blob,
        against,
        inputs,
    } = args;
    let q = std::fs::read(&blob).with_context(|| format!("reading {}", blob.display()))?;
    let io = rollout::read_inputs(&inputs)?;
    let reference = if against.is_dir() {
        let steps = Blob::parse(AlignedBytes::from_slice(&q).as_slice())
            .map_err(|e| anyhow!("{}: {e}", blob.display()))?
            .header
            .schedule
            .steps
            .len();
        convert_dir(
            &against,
            &ConvertOptions {
                ddim_steps: Some(steps),
                ..Default::default()
            },
        )?
        .blob
    } else {
        std::fs::read(&against).with_context(|| format!("reading {}", against.display()))?
    };
    let r = wrist_convert::verify::verify(&q, &reference, &io)?;
    print!("{}", wrist_convert::verify::format(&r));
    if !r.pass() {
        std::process::exit(1);
    }
    Ok(())
}
