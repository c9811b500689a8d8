//! `firmware-sim run` (the default): Push-T episodes with a policy (or the scripted mover or the
//! MPC expert) under a control deadline, optionally with injected faults, the budget planner
//! choosing the chunk-ahead work, and the MPC expert on the same seeds for comparison; the
//! summary, and a JSON report, GIF and plots where asked.

use super::common::{check_fits, run_loop, run_loop_faults};
use super::policies::{
    default_blob, trained_blob, PolicyKind, Size, TrainedWeights, TRAINED_CHECKPOINT,
};
use super::schedule::{describe, ScheduleArgs, ScheduleKind};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use firmware_sim::device::{self, Driver, LoopConfig};
use firmware_sim::media;
use std::path::PathBuf;
use wrist_convert::AlignedBytes;
use wrist_runtime::{ChunkAhead, Policy, Schedule, Work};

#[derive(Clone, Copy, ValueEnum)]
pub enum DriverKind {
    /// The diffusion policy on the no_std runtime.
    Policy,
    /// The state-based scripted mover (checks the loop and the metric without a policy).
    Scripted,
    /// The state-based MPC expert (cross-entropy method on the simulator itself).
    Expert,
}

#[derive(clap::Args, Clone)]
pub struct RunArgs {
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
pub struct FaultArgs {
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

/// Runs `firmware-sim run`.
pub fn run(a: RunArgs) -> Result<()> {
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
                "policy {}{}: down_dims {:?}, DDIM {} steps, {} obs steps, {} action steps; schedule {}; {} kernel thread(s), kernel path {}",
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
                threads,
                wrist_runtime::kernels::path().name()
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
