//! What a device-loop run measured and how it reads: the episodes, the latency samples and
//! their percentiles, the action digest, and the human summary the `firmware-sim` binary
//! prints.

use crate::faults::FaultCounts;
use crate::quantile::{quantile, Method};
use serde::Serialize;

/// One episode.
#[derive(Clone, Debug, Serialize)]
pub struct Episode {
    /// Reset seed.
    pub seed: u64,
    /// Steps taken.
    pub steps: u32,
    /// Coverage after the last step.
    pub final_coverage: f64,
    /// Best coverage reached.
    pub max_coverage: f64,
    /// gym-pusht's success: coverage > 0.95 within the step limit.
    pub success: bool,
    /// Coverage after every step.
    pub coverage: Vec<f64>,
    /// Steps whose compute exceeded the deadline.
    pub deadline_misses: u32,
    /// Block pose after every step: origin x, y (px) and raw angle (rad).
    pub block_pose: Vec<[f64; 3]>,
    /// Faults injected and what the guard did (all zero without fault injection).
    pub faults: FaultCounts,
}

/// Latency samples, microseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Latencies {
    /// One encoder run each.
    pub encoder_us: Vec<u32>,
    /// One denoising step (UNet + DDIM update) each.
    pub denoise_step_us: Vec<u32>,
    /// The chunk work of each call that finished a chunk (synchronous: the whole chunk;
    /// chunk-ahead: that call's DDIM steps).
    pub chunk_us: Vec<u32>,
    /// One control step's compute (select_action) each (steps with a deadline).
    pub control_step_us: Vec<u32>,
    /// The first control step of each episode, when the arm waits for it
    /// ([`LoopConfig::first_action_waits`](super::LoopConfig::first_action_waits)).
    pub first_action_us: Vec<u32>,
    /// Rendering the observation (simulator side, not firmware) each.
    pub render_us: Vec<u32>,
    /// One simulator step each.
    pub sim_step_us: Vec<u32>,
}

/// Percentiles of a sample.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Pcts {
    /// Samples.
    pub n: usize,
    /// Median.
    pub p50: u32,
    /// 99th percentile (nearest rank).
    pub p99: u32,
    /// Maximum.
    pub max: u32,
}

/// Nearest-rank percentiles ([`Method::NearestRank`]).
pub fn pcts(v: &[u32]) -> Pcts {
    if v.is_empty() {
        return Pcts::default();
    }
    let mut s = v.to_vec();
    s.sort_unstable();
    let rank = |p: f64| quantile(&s, p, Method::NearestRank).expect("not empty");
    Pcts {
        n: s.len(),
        p50: rank(0.5),
        p99: rank(0.99),
        max: s[s.len() - 1],
    }
}

/// Everything a run measured.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// What drove the block.
    pub driver: String,
    /// The policy's chunk schedule (`synchronous`, `synchronous (re-encoding)` without the
    /// feature cache, or `chunk-ahead`; empty for other drivers).
    pub schedule: String,
    /// Episodes.
    pub episodes: Vec<Episode>,
    /// Latency samples.
    pub latencies: Latencies,
    /// Deadline, microseconds.
    pub deadline_us: u64,
    /// Deadline misses over all episodes.
    pub deadline_misses: u32,
    /// Control steps over all episodes.
    pub control_steps: u32,
    /// Control steps that had a deadline (all but the first of each episode when
    /// [`LoopConfig::first_action_waits`](super::LoopConfig::first_action_waits)).
    pub deadline_steps: u32,
    /// Arena bytes (0 for the scripted driver).
    pub arena_bytes: usize,
    /// Blob bytes (0 for the scripted driver).
    pub blob_bytes: usize,
    /// Heap allocations inside `select_action` over the whole run.
    pub heap_allocations_during_control: u64,
    /// FNV-1a (64-bit) over the bits of every action the driver took, in order: equal digests
    /// mean bit-identical actions (runs in different processes compare with it).
    pub action_digest: u64,
    /// 512×512 RGB frames of the first episode with the action target (not serialised).
    #[serde(skip)]
    pub frames: Vec<Vec<u8>>,
}

/// FNV-1a, 64-bit: a small, fixed, dependency-free digest for comparing runs (not a
/// cryptographic hash).
#[derive(Clone, Copy, Debug)]
pub struct Fnv1a(pub u64);

impl Fnv1a {
    /// The offset basis.
    pub fn new() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
    /// Absorbs bytes.
    pub fn add(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
}

impl Default for Fnv1a {
    fn default() -> Self {
        Self::new()
    }
}

/// The first step (0-based index into `block_pose`) at which the two episodes' block positions
/// are more than `tol_px` apart; `None` if they never are over the steps both took.
pub fn first_block_divergence(a: &Episode, b: &Episode, tol_px: f64) -> Option<usize> {
    a.block_pose
        .iter()
        .zip(&b.block_pose)
        .position(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]) > tol_px)
}

fn ms(us: u32) -> String {
    format!("{:.2} ms", us as f64 / 1000.0)
}

/// The Wilson score interval (95 %, z = 1.959964) of `k` successes in `n` trials, as fractions
/// ((0, 1) for no trials).
pub fn wilson95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// The human summary (without a line per episode where `quiet`).
pub fn format_summary(s: &Summary, quiet: bool) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(o, "driver: {}", s.driver);
    for e in s.episodes.iter().filter(|_| !quiet) {
        let _ = writeln!(
            o,
            "  episode seed {:>6}: {:>3} steps, final coverage {:.3}, max {:.3}, success {}, deadline misses {}",
            e.seed, e.steps, e.final_coverage, e.max_coverage, e.success, e.deadline_misses
        );
    }
    let n = s.episodes.len().max(1) as f64;
    let succ = s.episodes.iter().filter(|e| e.success).count();
    let (lo, hi) = wilson95(succ, s.episodes.len());
    let _ = writeln!(
        o,
        "  success {}/{} ({:.1}%, Wilson 95% {:.1}–{:.1}%), mean final coverage {:.3}, mean max coverage {:.3}",
        succ,
        s.episodes.len(),
        100.0 * succ as f64 / n,
        100.0 * lo,
        100.0 * hi,
        s.episodes.iter().map(|e| e.final_coverage).sum::<f64>() / n,
        s.episodes.iter().map(|e| e.max_coverage).sum::<f64>() / n
    );
    let _ = writeln!(o, "latency (p50 / p99 / max, samples):");
    let l = &s.latencies;
    for (k, v) in [
        ("encoder, one frame", &l.encoder_us),
        ("one denoising step", &l.denoise_step_us),
        (
            if s.schedule == "chunk-ahead" {
                "chunk work, finishing call"
            } else {
                "whole chunk"
            },
            &l.chunk_us,
        ),
        ("control step (compute)", &l.control_step_us),
        ("first action (waited)", &l.first_action_us),
        ("render 96x96 (sim)", &l.render_us),
        ("sim step (sim)", &l.sim_step_us),
    ] {
        let p = pcts(v);
        if p.n > 0 {
            let _ = writeln!(
                o,
                "  {k:<24} {:>10} / {:>10} / {:>10}  ({} samples)",
                ms(p.p50),
                ms(p.p99),
                ms(p.max),
                p.n
            );
        }
    }
    let _ = writeln!(
        o,
        "deadline {} ms: {} misses in {} control steps ({:.1}%){}",
        s.deadline_us as f64 / 1000.0,
        s.deadline_misses,
        s.deadline_steps,
        100.0 * s.deadline_misses as f64 / s.deadline_steps.max(1) as f64,
        if s.deadline_steps < s.control_steps {
            " — the arm waited for each episode's first action"
        } else {
            ""
        }
    );
    let _ = writeln!(
        o,
        "arena {} bytes, blob {} bytes",
        s.arena_bytes, s.blob_bytes
    );
    let _ = writeln!(
        o,
        "heap allocations during control: {}",
        s.heap_allocations_during_control
    );
    o
}

/// The fault lines of a run's summary: what was injected, what the guard saw and did, and the
/// outcome (the summary's own lines give latency and memory).
pub fn format_fault_counts(s: &Summary) -> String {
    let t = FaultCounts::total(s.episodes.iter().map(|e| &e.faults));
    let n = s.episodes.len();
    let ok = s.episodes.iter().filter(|e| e.success).count();
    let mean =
        |f: &dyn Fn(&Episode) -> f64| s.episodes.iter().map(f).sum::<f64>() / n.max(1) as f64;
    let (lo, hi) = wilson95(ok, n);
    format!(
        "  success {ok}/{n} ({:.1} %, Wilson 95 % {:.1}–{:.1} %), mean final coverage {:.3}, mean max coverage {:.3}\n\
         \x20 faults injected in {} of {} control steps; the guard saw: missing {}, stale {}, wrong size {}, blank {}, NaN {}, out of range {}, overrun {}, non-finite action {}, policy error {}, integrity {}\n\
         \x20 actions: from a repeated observation {}, last action held {}, safe action {}, none (arm held still) {}, clamped {}; non-finite or out-of-bounds actions sent: {}\n",
        100.0 * ok as f64 / n.max(1) as f64,
        100.0 * lo,
        100.0 * hi,
        mean(&|e| e.final_coverage),
        mean(&|e| e.max_coverage),
        t.injected,
        s.control_steps,
        t.missing,
        t.stale,
        t.bad_shape,
        t.blank,
        t.non_finite,
        t.out_of_range,
        t.overrun,
        t.non_finite_action,
        t.policy_error,
        t.integrity,
        t.repeated,
        t.held,
        t.safe,
        t.no_action,
        t.clamped,
        t.unsafe_actions,
    )
}
