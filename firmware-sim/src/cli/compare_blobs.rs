//! `firmware-sim compare-blobs`: two blobs of one policy (or one blob under two schedules) in the
//! closed loop on the same seeds: the first step at which the block positions diverge, and the
//! final coverages.

use super::common::{episodes_bar, load_blob};
use super::schedule::{describe, schedule_of, AggregateKind, ScheduleArgs, ScheduleKind};
use anyhow::Result;
use firmware_sim::device::{self, Driver, LoopConfig};
use std::path::PathBuf;
use wrist_runtime::Policy;

#[derive(clap::Args, Clone)]
pub struct CompareBlobsArgs {
    /// The reference blob (e.g. f32).
    #[arg(long)]
    blob: PathBuf,
    /// The blob compared with it (e.g. i8 or f16 of the same policy; default: the same blob,
    /// to compare schedules).
    #[arg(long)]
    blob_b: Option<PathBuf>,
    /// A's schedule (and its --threshold, --steps-per-tick, --aggregate).
    #[command(flatten)]
    schedule: ScheduleArgs,
    /// B's schedule.
    #[arg(long, value_enum, default_value_t = ScheduleKind::Sync)]
    b_schedule: ScheduleKind,
    /// B's chunk-ahead threshold.
    #[arg(long, default_value_t = 4)]
    b_threshold: usize,
    /// B's chunk-ahead DDIM steps per control step.
    #[arg(long, default_value_t = 3)]
    b_steps_per_tick: usize,
    /// B's chunk-ahead MAC budget per control step (instead of whole steps).
    #[arg(long, conflicts_with = "b_steps_per_tick")]
    b_macs_per_tick: Option<u64>,
    /// B's chunk-ahead aggregation.
    #[arg(long, value_enum, default_value_t = AggregateKind::WeightedAverage)]
    b_aggregate: AggregateKind,
    /// Episodes (seeds seed, seed+1, …).
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 100_000)]
    seed: u64,
    /// Episode step limit.
    #[arg(long, default_value_t = 300)]
    max_steps: u32,
    /// Block-position distance (px) that counts as diverged.
    #[arg(long, default_value_t = 1.0)]
    tol_px: f64,
}

/// Runs `firmware-sim compare-blobs`.
pub fn run(a: CompareBlobsArgs) -> Result<()> {
    let blob_b = a.blob_b.clone().unwrap_or_else(|| a.blob.clone());
    let (sa, sb) = (
        a.schedule.schedule(),
        schedule_of(
            a.b_schedule,
            a.b_threshold,
            a.b_steps_per_tick,
            a.b_macs_per_tick,
            a.b_aggregate,
        ),
    );
    let (ba, mut aa) = load_blob(&a.blob, &sa)?;
    let (bb, mut ab) = load_blob(&blob_b, &sb)?;
    let mut pa = Policy::new(ba.as_slice(), aa.as_mut_slice())
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.blob.display()))?;
    let mut pb = Policy::new(bb.as_slice(), ab.as_mut_slice())
        .map_err(|e| anyhow::anyhow!("{}: {e}", blob_b.display()))?;
    pa.set_feature_cache(a.schedule.schedule != ScheduleKind::Lerobot);
    pb.set_feature_cache(a.b_schedule != ScheduleKind::Lerobot);
    pa.set_schedule(sa)
        .map_err(|e| anyhow::anyhow!("A's schedule: {e}"))?;
    pb.set_schedule(sb)
        .map_err(|e| anyhow::anyhow!("B's schedule: {e}"))?;
    println!(
        "A schedule: {}; B schedule: {}",
        describe(sa, a.schedule.schedule),
        describe(sb, a.b_schedule)
    );
    println!(
        "A = {} ({} bytes), B = {} ({} bytes); {} episodes from seed {}, {} steps max, diverged = block position > {} px apart",
        a.blob.display(),
        ba.as_slice().len(),
        blob_b.display(),
        bb.as_slice().len(),
        a.episodes,
        a.seed,
        a.max_steps,
        a.tol_px
    );
    println!("  seed    first diverged step   cov A   cov B   cov B - A");
    let mut firsts = Vec::new();
    let mut dcov = Vec::new();
    let bar = episodes_bar(a.episodes, "episodes (A and B)");
    for e in 0..a.episodes {
        let cfg = LoopConfig {
            episodes: 1,
            seed: a.seed + e as u64,
            deadline_us: u64::MAX,
            max_steps: a.max_steps,
            record_first_episode: false,
            first_action_waits: false,
        };
        let ea = device::run(Driver::Policy(&mut pa), &cfg)?
            .episodes
            .remove(0);
        let eb = device::run(Driver::Policy(&mut pb), &cfg)?
            .episodes
            .remove(0);
        let first = device::first_block_divergence(&ea, &eb, a.tol_px).map(|i| i + 1);
        let d = eb.final_coverage - ea.final_coverage;
        bar.suspend(|| {
            println!(
                "  {:>6}  {:>19}   {:.3}   {:.3}   {:+.3}",
                cfg.seed,
                first.map_or("never".to_string(), |s| s.to_string()),
                ea.final_coverage,
                eb.final_coverage,
                d
            )
        });
        bar.inc(1);
        firsts.push(first);
        dcov.push(d.abs());
    }
    bar.finish_and_clear();
    // Median over all episodes, "never" counting as later than any step.
    let mut keys: Vec<u32> = firsts
        .iter()
        .map(|f| f.map_or(u32::MAX, |s| s as u32))
        .collect();
    keys.sort_unstable();
    let median = |k: &[u32]| -> String {
        if k.is_empty() {
            return "-".into();
        }
        let (lo, hi) = (k[(k.len() - 1) / 2], k[k.len() / 2]);
        match (lo, hi) {
            (u32::MAX, _) => "never".into(),
            (l, u32::MAX) => format!("{l}/never"),
            (l, h) => format!("{}", (l as f64 + h as f64) / 2.0),
        }
    };
    let never = firsts.iter().filter(|f| f.is_none()).count();
    println!(
        "summary: median first-divergence step {} ({} of {} never diverged), mean |cov B - A| {:.4}, max {:.4}",
        median(&keys),
        never,
        firsts.len(),
        dcov.iter().sum::<f64>() / dcov.len().max(1) as f64,
        dcov.iter().cloned().fold(0.0, f64::max)
    );
    Ok(())
}
