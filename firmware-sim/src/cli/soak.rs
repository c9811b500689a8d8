//! `firmware-sim soak`: the device loop over many episodes in one process, checking heap
//! allocations, the arena guard, the blob hash, memory growth and latency drift.

use super::common::check_fits;
use super::policies::{default_blob, Size};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use wrist_convert::{AlignedBytes, Progress};

#[derive(clap::Args, Clone)]
pub struct SoakArgs {
    /// Policy blob (default: the small untrained default policy).
    #[arg(long)]
    blob: Option<PathBuf>,
    /// Episodes (300 control steps each unless one succeeds earlier).
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 100_000)]
    seed: u64,
    /// Control-step compute deadline in milliseconds.
    #[arg(long, default_value_t = 100.0)]
    deadline_ms: f64,
    /// Write the report as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
}

/// Runs `firmware-sim soak`.
pub fn run(a: SoakArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let path = match &a.blob {
        Some(p) => p.clone(),
        None => default_blob(Size::Small, 10)?,
    };
    let bytes = AlignedBytes::read(&path).with_context(|| format!("reading {}", path.display()))?;
    check_fits(&path, &bytes)?;
    println!(
        "soak: {} ({} bytes), {} episodes from seed {}, deadline {} ms; one process, one policy, one arena",
        path.display(),
        bytes.as_slice().len(),
        a.episodes,
        a.seed,
        a.deadline_ms
    );
    let bar = Progress::Terminal.bar(a.episodes as u64, "soak episodes");
    let r = firmware_sim::soak::run(
        bytes.as_slice(),
        a.episodes,
        a.seed,
        (a.deadline_ms * 1000.0) as u64,
        |b| {
            bar.suspend(|| println!("{}", firmware_sim::soak::format_block(b)));
            bar.inc(b.episodes as u64);
        },
    )
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    bar.finish_and_clear();
    print!("{}", firmware_sim::soak::format_report(&r));
    if let Some(p) = &a.report {
        std::fs::write(p, serde_json::to_string_pretty(&r)?)?;
        println!("report → {}", p.display());
    }
    if !r.failures().is_empty() {
        bail!("soak failed: {}", r.failures().join("; "));
    }
    Ok(())
}
