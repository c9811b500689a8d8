//! The soak: the device loop over many episodes with one policy, one arena and one process,
//! checking what must hold however long a controller runs.
//!
//! The episodes run in ten equal blocks (deciles of the run). After each block it records the
//! control-step latency percentiles, the chunk latency, heap allocations inside `select_action`
//! and the process's resident memory. At the end it checks:
//! - heap allocations during control: 0 in every block;
//! - the arena: the runtime wrote nothing outside it (guard pages on both sides, painted before
//!   the first step, compared after the last) and its size is the memory plan's;
//! - the blob: unchanged (SHA-256 before and after);
//! - anonymous resident memory (heap, stacks): no growth from the end of the first block to the
//!   end of the last beyond the run's own result records (a few bytes per tick);
//! - latency drift: the first and last 10 % of control steps side by side (p50, p99, max), for
//!   people to read; timing is not a pass/fail criterion (a shared machine's noise would decide).
//!
//! The digest (SHA-256 over every episode's seed, steps, coverage and block pose, and the FNV
//! digest of every action) is what two runs in different processes compare: equal digests mean
//! bit-identical runs.

use crate::device::{self, pcts, Driver, LoopConfig, Pcts, Summary};
use serde::Serialize;
use sha2::{Digest, Sha256};
use wrist_convert::sign::hex;
use wrist_runtime::Policy;

/// Bytes of guard on each side of the arena.
pub const GUARD: usize = 4096;
/// The guard's paint.
pub const GUARD_PAINT: u8 = 0x5A;

/// One decile of the run.
#[derive(Clone, Debug, Serialize)]
pub struct Block {
    /// First episode index of the block.
    pub first_episode: usize,
    /// Episodes in the block.
    pub episodes: usize,
    /// Control steps in the block.
    pub control_steps: u32,
    /// Control-step compute latency, microseconds.
    pub control_step: Pcts,
    /// Whole-chunk latency, microseconds.
    pub chunk: Pcts,
    /// Deadline misses.
    pub deadline_misses: u32,
    /// Heap allocations inside `select_action`.
    pub heap_allocations_during_control: u64,
    /// Anonymous resident memory at the end of the block, bytes (0 where /proc is missing).
    pub rss_bytes: u64,
    /// Successful episodes.
    pub successes: usize,
}

/// The soak's report.
#[derive(Clone, Debug, Serialize)]
pub struct SoakReport {
    /// Episodes run.
    pub episodes: usize,
    /// Control steps run.
    pub control_steps: u64,
    /// Seed of the first episode.
    pub seed: u64,
    /// The ten blocks.
    pub blocks: Vec<Block>,
    /// Heap allocations inside `select_action` over the run.
    pub heap_allocations_during_control: u64,
    /// Arena bytes (the memory plan's total).
    pub arena_bytes: usize,
    /// Whether the guard bytes on both sides of the arena are intact.
    pub arena_guard_intact: bool,
    /// SHA-256 of the blob before the run.
    pub blob_sha256_before: String,
    /// SHA-256 of the blob after the run.
    pub blob_sha256_after: String,
    /// RSS growth from the end of the first block to the end of the last, bytes (negative:
    /// shrank).
    pub rss_growth_bytes: i64,
    /// What the run's own records (episode coverage and pose, latency samples) may add to the
    /// RSS over the same ticks, bytes.
    pub rss_allowance_bytes: i64,
    /// First 10 % of control steps.
    pub first_decile: Pcts,
    /// Last 10 % of control steps.
    pub last_decile: Pcts,
    /// Deadline misses over the run.
    pub deadline_misses: u32,
    /// Deadline, microseconds.
    pub deadline_us: u64,
    /// The run's digest (hex SHA-256), for comparing runs.
    pub digest: String,
}

impl SoakReport {
    /// The checks that must hold (latency is reported, not checked): an empty list means pass.
    pub fn failures(&self) -> Vec<String> {
        let mut f = Vec::new();
        if self.heap_allocations_during_control != 0 {
            f.push(format!(
                "{} heap allocations during control",
                self.heap_allocations_during_control
            ));
        }
        if !self.arena_guard_intact {
            f.push("the runtime wrote outside its arena".into());
        }
        if self.blob_sha256_before != self.blob_sha256_after {
            f.push("the blob changed during the run".into());
        }
        if self.rss_growth_bytes > self.rss_allowance_bytes {
            f.push(format!(
                "resident memory grew by {} bytes (allowance {})",
                self.rss_growth_bytes, self.rss_allowance_bytes
            ));
        }
        f
    }
}

/// Anonymous resident memory of this process (heap, stacks, anonymous maps: `RssAnon` of
/// /proc/self/status), bytes; 0 where it is missing. File-backed pages (the binary's code as it
/// is paged in) are left out: they are not memory the loop allocates.
pub fn rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let l = s.lines().find(|l| l.starts_with("RssAnon:"))?;
            l.split_whitespace().nth(1)?.parse::<u64>().ok()
        })
        .map_or(0, |kb| kb * 1024)
}

fn absorb(h: &mut Sha256, s: &Summary) {
    h.update(s.action_digest.to_le_bytes());
    for e in &s.episodes {
        h.update(e.seed.to_le_bytes());
        h.update(e.steps.to_le_bytes());
        h.update([e.success as u8]);
        for c in &e.coverage {
            h.update(c.to_bits().to_le_bytes());
        }
        for p in &e.block_pose {
            for v in p {
                h.update(v.to_bits().to_le_bytes());
            }
        }
    }
}

/// Runs the soak: `episodes` episodes from `seed`, with the blob `blob` (64-byte aligned bytes).
/// `on_block` is called after every block (for progress).
pub fn run(
    blob: &[u8],
    episodes: usize,
    seed: u64,
    deadline_us: u64,
    mut on_block: impl FnMut(&Block),
) -> Result<SoakReport, wrist_runtime::Error> {
    let blob_before = hex(&Sha256::digest(blob));
    let need = Policy::arena_bytes(blob)?;
    // The arena between two painted guards; allocated once, before the first step.
    let mut mem = wrist_convert::AlignedBytes::zeroed(need + 2 * GUARD);
    mem.as_mut_slice().fill(GUARD_PAINT);
    let (lo, rest) = mem.as_mut_slice().split_at_mut(GUARD);
    let (arena, hi) = rest.split_at_mut(need);
    let mut p = Policy::new(blob, arena)?;
    let arena_bytes = p.plan().total_bytes;

    // Everything the run keeps is allocated here, before the first step: the simulator and its
    // frame buffers (reused by every block) and room for every control-step sample.
    let mut rig = device::Rig::new();
    let mut blocks = Vec::with_capacity(10);
    let mut all_steps: Vec<u32> = Vec::with_capacity(episodes * 300);
    let mut h = Sha256::new();
    let mut first_rss = 0u64;
    let n_blocks = 10.min(episodes.max(1));
    let mut done = 0usize;
    let mut misses = 0u32;
    for b in 0..n_blocks {
        let count = (episodes * (b + 1)) / n_blocks - done;
        let cfg = LoopConfig {
            episodes: count,
            seed: seed + done as u64,
            deadline_us,
            max_steps: 300,
            record_first_episode: false,
            first_action_waits: false,
        };
        let s = device::run_on(
            &mut rig,
            Driver::Policy(&mut p),
            &cfg,
            &indicatif::ProgressBar::hidden(),
        )?;
        absorb(&mut h, &s);
        let rss = rss_bytes();
        if b == 0 {
            first_rss = rss;
        }
        let blk = Block {
            first_episode: done,
            episodes: count,
            control_steps: s.control_steps,
            control_step: pcts(&s.latencies.control_step_us),
            chunk: pcts(&s.latencies.chunk_us),
            deadline_misses: s.deadline_misses,
            heap_allocations_during_control: s.heap_allocations_during_control,
            rss_bytes: rss,
            successes: s.episodes.iter().filter(|e| e.success).count(),
        };
        on_block(&blk);
        misses += s.deadline_misses;
        all_steps.extend_from_slice(&s.latencies.control_step_us);
        blocks.push(blk);
        done += count;
    }
    let guard_ok = lo.iter().chain(hi.iter()).all(|&x| x == GUARD_PAINT);
    let blob_after = hex(&Sha256::digest(blob));
    let tenth = (all_steps.len() / 10).max(1).min(all_steps.len());
    let last_rss = blocks.last().map_or(0, |b| b.rss_bytes);
    // What may still grow after block 1: the pages of the pre-reserved sample vector as they are
    // written (4 bytes per tick) and the allocator's slack for the per-block summaries, which
    // are dropped after each block (256 KiB).
    let later_ticks: u64 = blocks.iter().skip(1).map(|b| b.control_steps as u64).sum();
    let allowance = (4 * later_ticks + (256 << 10)) as i64;
    Ok(SoakReport {
        episodes,
        control_steps: all_steps.len() as u64,
        seed,
        heap_allocations_during_control: blocks
            .iter()
            .map(|b| b.heap_allocations_during_control)
            .sum(),
        blocks,
        arena_bytes,
        arena_guard_intact: guard_ok,
        blob_sha256_before: blob_before,
        blob_sha256_after: blob_after,
        rss_growth_bytes: last_rss as i64 - first_rss as i64,
        rss_allowance_bytes: allowance,
        first_decile: pcts(&all_steps[..tenth]),
        last_decile: pcts(&all_steps[all_steps.len() - tenth..]),
        deadline_misses: misses,
        deadline_us,
        digest: hex(&h.finalize()),
    })
}

fn ms(us: u32) -> f64 {
    us as f64 / 1000.0
}

/// One block as a table row.
pub fn format_block(b: &Block) -> String {
    format!(
        "  episodes {:>5}–{:<5} ticks {:>6}  control p50/p99/max {:>6.2} / {:>6.2} / {:>6.2} ms  chunk p50/max {:>6.2} / {:>6.2} ms  misses {:>3}  allocs {}  rss {:.1} MiB",
        b.first_episode,
        b.first_episode + b.episodes - 1,
        b.control_steps,
        ms(b.control_step.p50),
        ms(b.control_step.p99),
        ms(b.control_step.max),
        ms(b.chunk.p50),
        ms(b.chunk.max),
        b.deadline_misses,
        b.heap_allocations_during_control,
        b.rss_bytes as f64 / (1 << 20) as f64
    )
}

/// The report in words.
pub fn format_report(r: &SoakReport) -> String {
    let mut s = String::new();
    let f = r.failures();
    s += &format!(
        "soak: {} episodes, {} control steps, seeds {}–{}\n",
        r.episodes,
        r.control_steps,
        r.seed,
        r.seed + r.episodes as u64 - 1
    );
    s += &format!(
        "  heap allocations during control: {}\n",
        r.heap_allocations_during_control
    );
    s += &format!(
        "  arena {} bytes (the memory plan), guard bytes on both sides {}\n",
        r.arena_bytes,
        if r.arena_guard_intact {
            "intact"
        } else {
            "OVERWRITTEN"
        }
    );
    s += &format!(
        "  blob sha256 {} before, {}\n",
        &r.blob_sha256_before[..16],
        if r.blob_sha256_before == r.blob_sha256_after {
            "unchanged after"
        } else {
            "CHANGED after"
        }
    );
    s += &format!(
        "  resident memory growth, end of first block → end of last: {:+.2} MiB (allowance for the run's own records {:.2} MiB)\n",
        r.rss_growth_bytes as f64 / (1 << 20) as f64,
        r.rss_allowance_bytes as f64 / (1 << 20) as f64
    );
    let (a, b) = (&r.first_decile, &r.last_decile);
    s += &format!(
        "  control step, first 10 % of ticks: p50 {:.2} / p99 {:.2} / max {:.2} ms; last 10 %: p50 {:.2} / p99 {:.2} / max {:.2} ms (p99 ratio {:.3}, max ratio {:.3})\n",
        ms(a.p50), ms(a.p99), ms(a.max), ms(b.p50), ms(b.p99), ms(b.max),
        b.p99 as f64 / a.p99.max(1) as f64,
        b.max as f64 / a.max.max(1) as f64
    );
    s += &format!(
        "  deadline {} ms: {} misses in {} control steps\n",
        r.deadline_us as f64 / 1000.0,
        r.deadline_misses,
        r.control_steps
    );
    s += &format!("  digest {}\n", r.digest);
    if f.is_empty() {
        s += "  PASS\n";
    } else {
        for x in f {
            s += &format!("  FAIL: {x}\n");
        }
    }
    s
}
