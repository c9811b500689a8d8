//! `wrist plan`: the budget planner (chunk-ahead work per control step, threshold, slowest
//! step) from measured or saved per-op costs; exit 1 when no plan fits.

use super::common::load;
use anyhow::{anyhow, bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct PlanArgs {
    /// The blob.
    blob: PathBuf,
    /// Control period in milliseconds.
    #[arg(long, default_value_t = 100.0)]
    period_ms: f64,
    /// Share of the period the policy's computation may fill (the rest: the rest of the
    /// control loop, and margin beyond the slowest measured times).
    #[arg(long, default_value_t = 0.8)]
    budget_share: f64,
    /// A cost file (`--save-costs` on the target) instead of measuring here.
    #[arg(long, conflicts_with_all = ["threads", "reps"])]
    costs: Option<PathBuf>,
    /// Write the measured costs as JSON.
    #[arg(long)]
    save_costs: Option<PathBuf>,
    /// Kernel threads to measure with.
    #[arg(long)]
    threads: Option<usize>,
    /// Repetitions of each measured piece.
    #[arg(long)]
    reps: Option<u32>,
    /// Bytes of the blob the integrity re-check (`wrist_runtime::integrity`) covers per
    /// control step: prints the control steps per full cycle and the cost per step
    /// measured here (0: skip).
    #[arg(long, default_value_t = 65536)]
    scrub_bytes: usize,
}

pub fn run(args: PlanArgs) -> Result<()> {
    let PlanArgs {
        blob,
        period_ms,
        budget_share,
        costs,
        save_costs,
        threads,
        reps,
        scrub_bytes,
    } = args;
    if !(period_ms > 0.0 && (0.0..=1.0).contains(&budget_share) && budget_share > 0.0) {
        bail!("--period-ms must be positive and --budget-share in (0, 1]");
    }
    let bytes = load(&blob)?;
    let file = match costs {
        Some(p) => serde_json::from_str(
            &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("{}: not a cost file", p.display()))?,
        None => {
            let t = threads.unwrap_or(1);
            let got = wrist_runtime::kernels::set_threads(t);
            if got != t.max(1) {
                bail!("--threads {t}: at most {got} are supported");
            }
            wrist_convert::budget::measure(&bytes, reps.unwrap_or(5), got)
                .map_err(|e| anyhow!("{}: {e}", blob.display()))?
        }
    };
    if let Some(p) = save_costs {
        std::fs::write(&p, serde_json::to_string_pretty(&file)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let (text, plan) = wrist_convert::budget::report(&bytes, &file, period_ms, budget_share)
        .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    print!("{text}");
    if scrub_bytes > 0 {
        println!("{}", scrub_line(bytes.as_slice(), scrub_bytes, period_ms)?);
    }
    if plan.is_none() {
        std::process::exit(1);
    }
    Ok(())
}

/// `wrist plan`'s integrity line: segments per cycle, and one re-check step's cost measured
/// here (median over two full cycles, at least 64 steps).
fn scrub_line(blob: &[u8], seg: usize, period_ms: f64) -> Result<String> {
    use wrist_runtime::integrity::{table_len, Scrubber};
    let mut table = vec![0u32; table_len(blob.len(), seg)];
    let mut s = Scrubber::new(blob, seg, &mut table).map_err(|e| anyhow!("{e}"))?;
    let k = s.segments();
    let mut us = Vec::new();
    for _ in 0..(2 * k).max(64) {
        let t = Instant::now();
        s.tick(std::hint::black_box(blob))
            .map_err(|e| anyhow!("{e}"))?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    us.sort_by(f64::total_cmp);
    let p50 = us[us.len() / 2];
    let max = us[us.len() - 1];
    Ok(format!(
        "integrity re-check: {seg} bytes per control step, the whole blob ({} bytes) every {k} control steps ({:.1} s at {period_ms} ms); {p50:.1} µs per step here (max {max:.1} µs, {:.2} % of the period)",
        s.signed_len(),
        k as f64 * period_ms / 1000.0,
        100.0 * p50 / (period_ms * 1000.0)
    ))
}
