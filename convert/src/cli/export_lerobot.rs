//! `wrist export-lerobot`: a LeRobot policy folder (policy type `wrist`) that runs the blob
//! through the `lerobot_policy_wrist` plugin.

use super::common::TrustArgs;
use anyhow::Result;
use std::path::PathBuf;
use wrist_convert::export::{export_lerobot, ExportOptions, NoiseSource};

#[derive(Clone, Copy, clap::ValueEnum)]
enum Noise {
    Torch,
    Wrist,
}

#[derive(clap::Args)]
pub struct ExportLerobotArgs {
    /// The blob.
    blob: PathBuf,
    /// The folder to write.
    dir: PathBuf,
    #[command(flatten)]
    trust: TrustArgs,
    /// Each chunk's initial noise: `torch` draws it from torch's global generator as
    /// LeRobot's diffusion policy does (a seeded lerobot-eval gives wrist PyTorch's
    /// noise); `wrist` uses the runtime's seeded generator.
    #[arg(long, value_enum, default_value = "torch")]
    noise: Noise,
    /// The runtime generator's seed (`--noise wrist`; environment b uses seed + b).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// wrist kernel threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

pub fn run(args: ExportLerobotArgs) -> Result<()> {
    let ExportLerobotArgs {
        blob,
        dir,
        trust:
            TrustArgs {
                trust,
                revoked,
                min_counter,
                policy_id,
            },
        noise,
        seed,
        threads,
    } = args;
    let o = ExportOptions {
        trust,
        revoked,
        min_counter,
        policy_id,
        noise: match noise {
            Noise::Torch => NoiseSource::Torch,
            Noise::Wrist => NoiseSource::Wrist,
        },
        seed,
        threads,
    };
    let c = export_lerobot(&blob, &dir, &o)?;
    println!(
        "wrote {} (policy type wrist: {} input features, noise {}{}): lerobot-eval --policy.path={} (with lerobot_policy_wrist installed)",
        dir.display(),
        c["input_features"].as_object().map_or(0, |m| m.len()),
        c["noise"].as_str().unwrap_or("?"),
        if o.trust.is_empty() { "" } else { ", signature checked at load" },
        dir.display()
    );
    Ok(())
}
