//! `firmware-sim`: the Push-T device loop (the main job) and the simulator's golden checks.
//!
//! `firmware-sim` (no arguments) runs Push-T episodes with the default policy, an UNTRAINED
//! Push-T-shaped policy built from the deterministic weight generator on first run, and prints
//! the summary. `firmware-sim check-golden <dir>` checks the simulator against gym-pusht data.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use firmware_sim::device::{self, Driver, LoopConfig};
use firmware_sim::media;
use indicatif::ProgressBar;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use wrist_convert::{convert_dir, wgen, AlignedBytes, ConvertOptions, Progress};
use wrist_runtime::{Aggregate, ChunkAhead, Policy, Schedule, Work};

#[global_allocator]
static ALLOC: device::CountingAlloc = device::CountingAlloc;

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "Push-T device loop for wrist policies, and gym-pusht golden checks"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run episodes with a policy (or the scripted mover) under a control deadline (the default).
    Run(RunArgs),
    /// Neural-collapse metrics (CDNV, STDNorm, STDAngle) of a blob's encoder features over RePo classes.
    NcReport(firmware_sim::nc_report::NcReportArgs),
    /// Run the MPC expert for N seeded episodes; print success rate, coverage and decision time.
    Expert(firmware_sim::expert::ExpertArgs),
    /// Record expert demonstrations as a LeRobot v3.0 dataset (parquet, PNG image features).
    Record(firmware_sim::dataset::RecordArgs),
    /// DAgger: a policy acts, the expert (demonstration mode) labels every state it visits; a
    /// LeRobot v3.0 dataset with the layout of `record --env-state`.
    Dagger(firmware_sim::dagger::DaggerArgs),
    /// Closed loop with two blobs of the same policy on the same seeds: per seed, the first step
    /// at which the block positions differ by more than --tol-px, and the final coverages.
    CompareBlobs(CompareBlobsArgs),
    /// The device loop over many episodes in one process (default 1,000 = 300,000 control
    /// ticks): heap allocations, arena guard, blob hash, memory growth, latency drift, digest.
    Soak(SoakArgs),
    /// Check the simulator against a folder in the gym-pusht golden format.
    CheckGolden {
        /// The folder.
        dir: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum DriverKind {
    /// The diffusion policy on the no_std runtime.
    Policy,
    /// The state-based scripted mover (checks the loop and the metric without a policy).
    Scripted,
    /// The state-based MPC expert (cross-entropy method on the simulator itself).
    Expert,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ScheduleKind {
    /// LeRobot's select_action with look-ahead encoding: the whole chunk in the call whose
    /// action queue is empty, the frame before it encoded ahead (the same actions as
    /// `lerobot`, at most one encoder pass per call).
    #[value(alias = "look-ahead")]
    Sync,
    /// LeRobot's select_action exactly as LeRobot computes it: the chunk call re-encodes every
    /// queued frame (no feature cache, no look-ahead).
    Lerobot,
    /// LeRobot's async inference on this CPU: the next chunk begins when --threshold actions
    /// remain and runs --steps-per-tick DDIM steps per control step.
    ChunkAhead,
}

#[derive(Clone, Copy, ValueEnum)]
enum AggregateKind {
    /// The new chunk's action.
    LatestOnly,
    /// 0.3·queued + 0.7·new (LeRobot's default).
    WeightedAverage,
    /// 0.5·queued + 0.5·new.
    Average,
    /// 0.7·queued + 0.3·new.
    Conservative,
}

impl From<AggregateKind> for Aggregate {
    fn from(k: AggregateKind) -> Aggregate {
        match k {
            AggregateKind::LatestOnly => Aggregate::LatestOnly,
            AggregateKind::WeightedAverage => Aggregate::Blend { old_weight: 0.3 },
            AggregateKind::Average => Aggregate::Blend { old_weight: 0.5 },
            AggregateKind::Conservative => Aggregate::Blend { old_weight: 0.7 },
        }
    }
}

/// When the policy computes its chunks.
#[derive(clap::Args, Clone)]
struct ScheduleArgs {
    /// Schedule.
    #[arg(long, value_enum, default_value_t = ScheduleKind::Sync)]
    schedule: ScheduleKind,
    /// chunk-ahead: queued actions at or below which the next chunk begins.
    #[arg(long, default_value_t = 4)]
    threshold: usize,
    /// chunk-ahead: DDIM steps per control step.
    #[arg(long, default_value_t = 3)]
    steps_per_tick: usize,
    /// chunk-ahead: instead of whole steps, UNet ops up to this many multiply-accumulates per
    /// control step (a step may be spread over several; the arena grows to keep what a pause
    /// inside a step holds).
    #[arg(long, conflicts_with = "steps_per_tick")]
    macs_per_tick: Option<u64>,
    /// chunk-ahead: how a new chunk's actions combine with the queued ones.
    #[arg(long, value_enum, default_value_t = AggregateKind::WeightedAverage)]
    aggregate: AggregateKind,
}

fn schedule_of(
    kind: ScheduleKind,
    threshold: usize,
    steps: usize,
    macs: Option<u64>,
    agg: AggregateKind,
) -> Schedule {
    match kind {
        ScheduleKind::Sync | ScheduleKind::Lerobot => Schedule::Synchronous,
        ScheduleKind::ChunkAhead => Schedule::ChunkAhead(ChunkAhead {
            threshold,
            work_per_tick: match macs {
                Some(m) => Work::Macs(m),
                None => Work::Steps(steps),
            },
            aggregate: agg.into(),
        }),
    }
}

impl ScheduleArgs {
    fn schedule(&self) -> Schedule {
        schedule_of(
            self.schedule,
            self.threshold,
            self.steps_per_tick,
            self.macs_per_tick,
            self.aggregate,
        )
    }
}

/// A schedule in words.
fn describe(s: Schedule, kind: ScheduleKind) -> String {
    match s {
        Schedule::Synchronous if kind == ScheduleKind::Lerobot => {
            "synchronous, every queued frame re-encoded in the chunk step (LeRobot's computation)"
                .into()
        }
        Schedule::Synchronous => {
            "synchronous with look-ahead encoding (LeRobot's select_action actions)".into()
        }
        Schedule::ChunkAhead(c) => format!(
            "chunk-ahead (threshold {}, {} per control step, {:?})",
            c.threshold,
            match c.work_per_tick {
                Work::Steps(n) => format!("{n} DDIM steps"),
                Work::Macs(m) => format!("UNet ops up to {m} MACs"),
            },
            c.aggregate
        ),
    }
}

/// The policy that drives the loop when no --blob is given.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum PolicyKind {
    /// The trained environment-state Push-T policy of `models/pusht-state/` (LeRobot 0.7.1,
    /// keypoints + agent position, no camera), converted at start with --weights.
    Trained,
    /// An UNTRAINED image policy (ResNet18 + UNet, random weights from the deterministic
    /// generator, --policy-size): the latency and memory of the vision path; its coverage means
    /// nothing.
    Untrained,
}

/// How the trained policy is converted.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum TrainedWeights {
    /// f32 weights.
    F32,
    /// The f16 preset (`--weights f16 --keep-f32 unet.down_modules`).
    F16,
    /// i8 weights calibrated on the committed demonstration states
    /// (`tests/fixtures/calib/pusht-state-demo128.safetensors`).
    I8,
}

#[derive(Clone, Copy, ValueEnum)]
enum Size {
    /// down_dims (64, 128, 256): 16.1 M parameters.
    Small,
    /// down_dims (512, 1024, 2048): the Push-T checkpoint size, 262.7 M parameters.
    Pusht,
}

#[derive(clap::Args, Clone)]
struct RunArgs {
    /// Policy blob (default: --policy).
    #[arg(long)]
    blob: Option<PathBuf>,
    /// Without --blob: the trained environment-state policy, or the untrained image policy.
    #[arg(long, value_enum, default_value_t = PolicyKind::Trained)]
    policy: PolicyKind,
    /// The trained policy's checkpoint folder (LeRobot's `pretrained_model/`).
    #[arg(long, default_value = TRAINED_CHECKPOINT)]
    checkpoint: PathBuf,
    /// The trained policy's weights.
    #[arg(long, value_enum, default_value_t = TrainedWeights::F32)]
    weights: TrainedWeights,
    /// Episodes.
    #[arg(long, default_value_t = 3)]
    episodes: usize,
    /// Seed of the first episode (episode i uses seed + i).
    #[arg(long, default_value_t = 100_000)]
    seed: u64,
    /// Control-step compute deadline in milliseconds (the control period is 100 ms).
    #[arg(long, default_value_t = 100.0)]
    deadline_ms: f64,
    /// DDIM steps (the default policy is built with it; a given blob must have been converted with it).
    #[arg(long)]
    ddim_steps: Option<usize>,
    /// Who acts.
    #[arg(long, value_enum, default_value_t = DriverKind::Policy)]
    driver: DriverKind,
    /// Size of the untrained policy (`--policy untrained`).
    #[arg(long, value_enum, default_value_t = Size::Small)]
    policy_size: Size,
    /// Print only the summary, not a line per episode.
    #[arg(long)]
    quiet: bool,
    /// Write the summary and every latency sample as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the first episode as a GIF (512 render with the action target).
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Write PNG plots (latency histogram, coverage over time) into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Skip the comparison line (the MPC expert on the same seeds).
    #[arg(long)]
    no_expert_comparison: bool,
    #[command(flatten)]
    schedule: ScheduleArgs,
    /// Kernel threads (a fixed pool created before the first episode; 1 = this thread only).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// chunk-ahead: measure the policy's costs here first (`--reps` each, this thread count)
    /// and let the budget planner pick the work per control step and the threshold for the
    /// deadline (overrides --threshold, --steps-per-tick, --macs-per-tick).
    #[arg(long)]
    auto_budget: bool,
    /// With --auto-budget: the share of the deadline the planner may fill (the rest is margin
    /// for what the measured slowest times did not see).
    #[arg(long, default_value_t = 0.8)]
    budget_share: f64,
    /// With --auto-budget: repetitions of each measured op.
    #[arg(long, default_value_t = 5)]
    reps: u32,
    /// The arm waits for each episode's first action (the first control step has no
    /// deadline; its compute is reported as "first action"), as LeRobot's async client does.
    #[arg(long)]
    first_action_waits: bool,
    #[command(flatten)]
    faults: FaultArgs,
}

/// Fault injection (each a per-step probability; at most one fault per step). With any of
/// them, the episodes run twice on the same seeds: without faults, then with them.
#[derive(clap::Args, Clone, Debug)]
struct FaultArgs {
    /// The observation does not arrive.
    #[arg(long, default_value_t = 0.0)]
    fault_drop: f64,
    /// The sensor delivers the previous observation again (stale).
    #[arg(long, default_value_t = 0.0)]
    fault_delay: f64,
    /// The frames are all zeros (a policy without a camera: the states are zeros).
    #[arg(long, default_value_t = 0.0)]
    fault_zero: f64,
    /// A frame arrives one row short (a policy without a camera: a state value is 1e6).
    #[arg(long, default_value_t = 0.0)]
    fault_corrupt: f64,
    /// A state or environment-state value is NaN.
    #[arg(long, default_value_t = 0.0)]
    fault_nan: f64,
    /// The control step overruns its deadline.
    #[arg(long, default_value_t = 0.0)]
    fault_overrun: f64,
    /// Seed of the fault generator.
    #[arg(long, default_value_t = 39)]
    fault_seed: u64,
    /// Steps the last valid observation may stand in for a faulty one before the guard holds
    /// the last action.
    #[arg(long, default_value_t = 3)]
    max_repeats: u32,
    /// Re-check this many bytes of the blob per control step (integrity in flight; 0: off).
    #[arg(long, default_value_t = 0)]
    scrub_bytes: usize,
}

impl FaultArgs {
    fn rates(&self) -> firmware_sim::faults::FaultRates {
        firmware_sim::faults::FaultRates {
            drop: self.fault_drop,
            delay: self.fault_delay,
            zero: self.fault_zero,
            corrupt: self.fault_corrupt,
            nan: self.fault_nan,
            overrun: self.fault_overrun,
            seed: self.fault_seed,
        }
    }
    fn check(&self) -> Result<()> {
        let r = self.rates();
        let all = [r.drop, r.delay, r.zero, r.corrupt, r.nan, r.overrun];
        if all.iter().any(|p| !(0.0..=1.0).contains(p)) || all.iter().sum::<f64>() > 1.0 {
            bail!("fault rates must be probabilities in [0, 1] summing to at most 1");
        }
        Ok(())
    }
    /// The setup of the faulty run: the guard with its checks on, the loop's deadline.
    fn setup(&self, deadline_us: u64) -> device::FaultSetup {
        device::FaultSetup {
            rates: self.rates(),
            guard: wrist_runtime::guard::GuardConfig {
                max_repeats: self.max_repeats,
                deadline_us: Some(deadline_us),
                ..Default::default()
            },
            scrub_bytes: self.scrub_bytes,
        }
    }
}

#[derive(clap::Args, Clone)]
struct SoakArgs {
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

#[derive(clap::Args, Clone)]
struct CompareBlobsArgs {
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

/// A progress bar over `n` episodes of the device loop (on stderr when it is a terminal; only
/// for more than one episode). It advances between episodes, never inside a control step.
fn episodes_bar(n: usize, what: &str) -> ProgressBar {
    if n > 1 {
        Progress::Terminal.bar(n as u64, what)
    } else {
        ProgressBar::hidden()
    }
}

/// The device loop with a progress bar over its episodes ([`episodes_bar`]).
fn run_loop(driver: Driver<'_, '_>, cfg: &LoopConfig, what: &str) -> Result<device::Summary> {
    run_loop_faults(driver, cfg, &device::FaultSetup::default(), what)
}

/// [`run_loop`] with faults injected.
fn run_loop_faults(
    driver: Driver<'_, '_>,
    cfg: &LoopConfig,
    setup: &device::FaultSetup,
    what: &str,
) -> Result<device::Summary> {
    let bar = episodes_bar(cfg.episodes, what);
    let s = device::run_on_faults(&mut device::Rig::new(), driver, cfg, setup, &bar);
    bar.finish_and_clear();
    Ok(s?)
}

/// Refuses (naming `path` and the mismatch) a blob that does not parse or whose policy does not
/// fit the simulator ([`device::check_policy_fits`]).
fn check_fits(path: &Path, bytes: &AlignedBytes) -> Result<()> {
    let parsed = wrist_runtime::blob::Blob::parse(bytes.as_slice())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    device::check_policy_fits(&parsed.header.model)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The blob at `path` and a zeroed arena of the size `schedule` needs.
fn load_blob(path: &Path, schedule: &Schedule) -> Result<(AlignedBytes, AlignedBytes)> {
    let bytes = AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))?;
    check_fits(path, &bytes)?;
    let need = Policy::arena_bytes_for(bytes.as_slice(), schedule)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok((bytes, AlignedBytes::zeroed(need)))
}

fn compare_blobs(a: CompareBlobsArgs) -> Result<()> {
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

/// The trained policy's checkpoint in this repository.
const TRAINED_CHECKPOINT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/pusht-state");
/// Calibration states for the trained policy's i8 blob: 128 frames of its demonstrations.
const TRAINED_CALIBRATION: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/fixtures/calib/pusht-state-demo128.safetensors"
);

/// The trained policy, converted from `dir` with `weights` (and DDIM `ddim` steps where given).
fn trained_blob(dir: &Path, weights: TrainedWeights, ddim: Option<usize>) -> Result<Vec<u8>> {
    use wrist_convert::quant::WeightType;
    let t = std::time::Instant::now();
    let mut o = ConvertOptions {
        ddim_steps: ddim,
        ..Default::default()
    };
    match weights {
        TrainedWeights::F32 => {}
        TrainedWeights::F16 => {
            o.weights = WeightType::F16;
            o.keep_f32 = vec!["unet.down_modules".into()];
        }
        TrainedWeights::I8 => {
            o.weights = WeightType::I8;
            o.calibrate = Some(wrist_convert::calibrate::read_calibration(Path::new(
                TRAINED_CALIBRATION,
            ))?);
        }
    }
    let c = convert_dir(dir, &o).with_context(|| format!("converting {}", dir.display()))?;
    if c.config.model.env_state_dim == 0 {
        bail!(
            "{}: the policy takes no environment state, but --policy trained runs the environment-state \
             loop (gym-pusht's environment_state_agent_pos: 16 block keypoint coordinates + the agent \
             position); convert an image policy with `wrist convert` and pass it with --blob",
            dir.display()
        );
    }
    for w in &c.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "converted {} ({} weights, {} bytes) in {:.1} s",
        dir.display(),
        match weights {
            TrainedWeights::F32 => "f32",
            TrainedWeights::F16 => "f16 preset",
            TrainedWeights::I8 => "calibrated i8",
        },
        c.blob.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(c.blob)
}

/// The default policy: an untrained Push-T checkpoint from the weight generator, converted once
/// and cached next to the executable.
fn default_blob(size: Size, ddim: usize) -> Result<PathBuf> {
    let dims: &[usize] = match size {
        Size::Small => &[64, 128, 256],
        Size::Pusht => &[512, 1024, 2048],
    };
    let tag = dims
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join("_");
    let dir = std::env::current_exe()?
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(std::env::temp_dir);
    // The format version is in the name, so a wrist that reads another format builds its own;
    // a cached blob that does not load (damaged, or an older build's) is rebuilt too.
    let blob = dir.join(format!(
        "wrist-default-policy-{tag}-ddim{ddim}-v{}.blob",
        wrist_runtime::blob::FORMAT_VERSION
    ));
    let loads = |p: &Path| {
        AlignedBytes::read(p)
            .ok()
            .is_some_and(|b| Policy::arena_bytes(b.as_slice()).is_ok())
    };
    if !loads(&blob) {
        eprintln!("building the default policy (untrained, generator seed 1, down_dims {dims:?}, DDIM {ddim}) → {}", blob.display());
        let ck = dir.join(format!("wrist-default-checkpoint-{tag}"));
        wgen::synth_pusht_checkpoint(&ck, dims, 1)?;
        let c = convert_dir(
            &ck,
            &ConvertOptions {
                ddim_steps: Some(ddim),
                ..Default::default()
            },
        )?;
        std::fs::write(&blob, &c.blob)?;
        let _ = std::fs::remove_dir_all(&ck);
    }
    Ok(blob)
}

/// Measures the policy's costs on this machine (an observation of the simulator's first
/// frame), runs the budget planner for the deadline and prints what it chose.
fn auto_budget(p: &mut Policy<'_>, a: &RunArgs) -> Result<Schedule> {
    use wrist_runtime::schedule::{plan_chunk_ahead, OpCosts};
    let mut env = firmware_sim::env::PushT::new();
    env.reset(Some(a.seed));
    let mut frame = firmware_sim::render::Frame512::new();
    let mut obs: firmware_sim::render::Obs96 = [0u8; 96 * 96 * 3];
    let agent = env.pixels_agent_pos(&mut frame, &mut obs);
    let state = [agent[0] as f32, agent[1] as f32];
    let o = wrist_runtime::Observation {
        images: &[&obs],
        state: &state,
        env_state: &[],
    };
    let mut costs = OpCosts::default();
    p.measure_costs(&device::StdClock::default(), &o, a.reps, &mut costs)
        .map_err(|e| anyhow::anyhow!("measuring costs: {e}"))?;
    let cfg = p.config();
    let steps = p.header().schedule.steps.len();
    let budget = (a.deadline_ms * 1000.0 * a.budget_share) as u64;
    let plan = wrist_runtime::arena::plan_for(cfg, wrist_runtime::arena::Pauses::Ops);
    let t = plan_chunk_ahead(&plan, steps, cfg.n_action_steps as usize, &costs, budget).map_err(
        |e| {
            anyhow::anyhow!(
                "no chunk-ahead budget fits {budget} µs of compute per control step: {e}"
            )
        },
    )?;
    println!(
        "budget planner: encoder {:.2} ms, UNet step {:.2} ms, call {:.2} ms (slowest of {} reps) → {} per control step, a chunk takes {} control steps, threshold {} (range {}..={}), predicted slowest control step {:.2} ms of {:.2} ms (synchronous chunk step {:.2} ms)",
        costs.encoder.max_us as f64 / 1e3,
        costs.step_max_us() as f64 / 1e3,
        costs.call_overhead.max_us as f64 / 1e3,
        costs.reps,
        match t.work {
            Work::Macs(m) => format!("UNet ops up to {m} MACs"),
            Work::Steps(n) => format!("{n} DDIM steps"),
        },
        t.ready_after,
        t.threshold_max,
        t.threshold_min,
        t.threshold_max,
        t.worst_call_us as f64 / 1e3,
        budget as f64 / 1e3,
        t.synchronous_call_us as f64 / 1e3,
    );
    Ok(Schedule::ChunkAhead(ChunkAhead {
        threshold: t.threshold_max,
        work_per_tick: t.work,
        aggregate: a.schedule.aggregate.into(),
    }))
}

fn run(a: RunArgs) -> Result<()> {
    let cfg = LoopConfig {
        episodes: a.episodes,
        seed: a.seed,
        deadline_us: (a.deadline_ms * 1000.0) as u64,
        max_steps: 300,
        record_first_episode: a.gif.is_some(),
        first_action_waits: a.first_action_waits,
    };
    let mut baseline = None;
    let mut summary = match a.driver {
        DriverKind::Scripted => run_loop(Driver::Scripted, &cfg, "episodes")?,
        DriverKind::Expert => {
            let mut x = firmware_sim::expert::Expert::new(Default::default(), a.seed);
            run_loop(Driver::Expert(&mut x), &cfg, "episodes")?
        }
        DriverKind::Policy => {
            let (path, untrained, bytes) = match (&a.blob, a.policy) {
                (Some(p), _) => (
                    p.clone(),
                    false,
                    AlignedBytes::read(p).with_context(|| format!("reading {}", p.display()))?,
                ),
                (None, PolicyKind::Trained) => (
                    a.checkpoint.clone(),
                    false,
                    AlignedBytes::from_slice(&trained_blob(
                        &a.checkpoint,
                        a.weights,
                        a.ddim_steps,
                    )?),
                ),
                (None, PolicyKind::Untrained) => {
                    let p = default_blob(a.policy_size, a.ddim_steps.unwrap_or(10))?;
                    let b = AlignedBytes::read(&p)
                        .with_context(|| format!("reading {}", p.display()))?;
                    (p, true, b)
                }
            };
            check_fits(&path, &bytes)?;
            // --auto-budget always plans with UNet-op pauses
            let pauses = if a.auto_budget {
                wrist_runtime::arena::Pauses::Ops
            } else {
                a.schedule.schedule().pauses()
            };
            let need = Policy::arena_bytes_with(bytes.as_slice(), pauses)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            // The arena is allocated once, before the first control step.
            let mut arena = AlignedBytes::zeroed(need);
            let mut p = Policy::new(bytes.as_slice(), arena.as_mut_slice())
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let steps = p.header().schedule.steps.len();
            if let Some(d) = a.ddim_steps {
                if d != steps {
                    bail!("{} was converted with {steps} DDIM steps; re-run `wrist convert --ddim-steps {d}`", path.display());
                }
            }
            let threads = wrist_runtime::kernels::set_threads(a.threads);
            if threads != a.threads.max(1) {
                bail!("--threads {}: at most {} are supported", a.threads, threads);
            }
            let sched = if a.auto_budget {
                auto_budget(&mut p, &a)?
            } else {
                a.schedule.schedule()
            };
            p.set_feature_cache(a.schedule.schedule != ScheduleKind::Lerobot);
            p.set_schedule(sched)
                .map_err(|e| anyhow::anyhow!("--schedule: {e}"))?;
            let m = p.config();
            println!(
                "policy {}{}: down_dims {:?}, DDIM {} steps, {} obs steps, {} action steps; schedule {}; {} kernel thread(s)",
                path.display(),
                if untrained {
                    " — UNTRAINED (random weights from the deterministic generator): the coverage is not meaningful, the latency and memory are"
                } else {
                    ""
                },
                m.unet.down_dims.as_slice(),
                steps,
                m.n_obs_steps,
                m.n_action_steps,
                describe(sched, a.schedule.schedule),
                threads
            );
            if let Schedule::ChunkAhead(c) = sched {
                let r = c.ready_after(p.plan(), steps);
                let n_act = m.n_action_steps as usize;
                let in_time = c.ready_in_time(p.plan(), steps, n_act);
                println!(
                    "chunk-ahead: a chunk is ready {r} control steps after it begins; {}",
                    if in_time {
                        "every chunk is ready before the action queue runs out".to_string()
                    } else {
                        format!("NOT always before the queue runs out (needs r ≤ threshold + 1 and 2r ≤ {n_act}): those steps finish the chunk")
                    }
                );
            }
            let faulty = a.faults.rates().any() || a.faults.scrub_bytes > 0;
            if faulty {
                a.faults.check()?;
                let mut clean = run_loop(Driver::Policy(&mut p), &cfg, "episodes without faults")?;
                clean.blob_bytes = bytes.as_slice().len();
                baseline = Some(clean);
            }
            let setup = if faulty {
                a.faults.setup(cfg.deadline_us)
            } else {
                device::FaultSetup::default()
            };
            if setup.scrub_bytes > 0 {
                let n = wrist_runtime::integrity::table_len(
                    wrist_runtime::blob::signed_part(bytes.as_slice())
                        .map_err(|e| anyhow::anyhow!("{e}"))?
                        .len(),
                    setup.scrub_bytes,
                );
                println!(
                    "integrity re-check: {} bytes per control step, the whole blob every {n} control steps ({:.1} s at 10 Hz)",
                    setup.scrub_bytes,
                    n as f64 / 10.0
                );
            }
            let what = if faulty {
                "episodes with faults"
            } else {
                "episodes"
            };
            let mut s = run_loop_faults(Driver::Policy(&mut p), &cfg, &setup, what)?;
            s.blob_bytes = bytes.as_slice().len();
            s
        }
    };
    if let Some(b) = &baseline {
        println!("== without faults (the same seeds) ==");
        print!("{}", device::format_summary(b, true));
        let r = a.faults.rates();
        println!(
            "== with faults: per step drop {}, delay {}, zero {}, corrupt {}, NaN {}, overrun {} (seed {}); at most {} repeats ==",
            r.drop, r.delay, r.zero, r.corrupt, r.nan, r.overrun, r.seed, a.faults.max_repeats
        );
    }
    print!("{}", device::format_summary(&summary, a.quiet));
    if baseline.is_some() {
        print!("{}", device::format_fault_counts(&summary));
    }
    if !a.no_expert_comparison && !matches!(a.driver, DriverKind::Expert) {
        // What success looks like in this simulator: the expert on the same seeds.
        let ecfg = LoopConfig {
            record_first_episode: false,
            first_action_waits: false,
            ..cfg.clone()
        };
        let mut x = firmware_sim::expert::Expert::new(Default::default(), a.seed);
        let e = run_loop(
            Driver::Expert(&mut x),
            &ecfg,
            "MPC expert episodes (comparison)",
        )?;
        let n = e.episodes.len().max(1) as f64;
        let succ = e.episodes.iter().filter(|x| x.success).count();
        let dec = device::pcts(&e.latencies.control_step_us);
        println!(
            "comparison — MPC expert on the same seeds: success {}/{}, mean final coverage {:.3}, mean max coverage {:.3}, decision p50 {:.1} ms",
            succ,
            e.episodes.len(),
            e.episodes.iter().map(|x| x.final_coverage).sum::<f64>() / n,
            e.episodes.iter().map(|x| x.max_coverage).sum::<f64>() / n,
            dec.p50 as f64 / 1000.0
        );
    }
    if let Some(r) = &a.report {
        let json = match &baseline {
            Some(b) => serde_json::to_string_pretty(&serde_json::json!({
                "fault_rates": a.faults.rates(),
                "max_repeats": a.faults.max_repeats,
                "scrub_bytes": a.faults.scrub_bytes,
                "without_faults": b,
                "with_faults": &summary,
            }))?,
            None => serde_json::to_string_pretty(&summary)?,
        };
        std::fs::write(r, json)?;
        println!("report → {}", r.display());
    }
    if let Some(g) = &a.gif {
        media::write_gif(g, &summary.frames, 512, 512, 10)?;
        println!("gif ({} frames) → {}", summary.frames.len(), g.display());
    }
    if let Some(d) = &a.plots {
        std::fs::create_dir_all(d)?;
        let l = &summary.latencies;
        let ms = |v: &[u32]| v.iter().map(|&x| x as f64 / 1000.0).collect::<Vec<_>>();
        media::histogram_png(
            &d.join("control_step_latency_ms.png"),
            &ms(&l.control_step_us),
        )?;
        if !l.chunk_us.is_empty() {
            media::histogram_png(&d.join("chunk_latency_ms.png"), &ms(&l.chunk_us))?;
        }
        let cov: Vec<Vec<f64>> = summary
            .episodes
            .iter()
            .map(|e| e.coverage.clone())
            .collect();
        media::coverage_png(&d.join("coverage.png"), &cov, cfg.max_steps as usize)?;
        println!("plots → {}", d.display());
    }
    summary.frames.clear();
    Ok(())
}

fn soak(a: SoakArgs) -> Result<()> {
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        Some(Cmd::CheckGolden { dir }) => match firmware_sim::golden::check_dir(&dir) {
            Ok(lines) => {
                let mut fail = 0;
                for l in &lines {
                    println!("{l}");
                    fail += (!l.pass) as usize;
                }
                println!("{} checks, {} failed", lines.len(), fail);
                if fail == 0 {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::FAILURE
                }
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        },
        Some(Cmd::Run(a)) => report(run(a)),
        Some(Cmd::CompareBlobs(a)) => report(compare_blobs(a)),
        Some(Cmd::Soak(a)) => report(soak(a)),
        Some(Cmd::NcReport(a)) => report(firmware_sim::nc_report::run_cli(&a)),
        Some(Cmd::Expert(a)) => report(firmware_sim::expert::run_cli(&a)),
        Some(Cmd::Record(a)) => report(firmware_sim::dataset::run_cli(&a)),
        Some(Cmd::Dagger(a)) => report(firmware_sim::dagger::run_cli(&a)),
        None => report(run(cli.run)),
    }
}

fn report(r: Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
