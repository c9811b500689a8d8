//! DAgger-style relabelled demonstrations (`firmware-sim dagger`): a policy drives the
//! simulator and the expert labels every state it visits.
//!
//! Each control step of an episode: the observation is taken (the 96×96 frame, the agent
//! position and the block keypoints), the policy's `select_action` gives its target (LeRobot's
//! queue semantics, the runtime's own noise), and the expert — in the configuration given,
//! normally the demonstration mode, with its step bound starting from the target commanded at
//! the previous step — decides what it would command from that state. The frame is recorded
//! with the **expert's** target as its action; the simulator is stepped with the **policy's**
//! (with probability `beta` the expert's instead, DAgger's mixture; 0 is pure DAgger). Episodes
//! end at success or at the step limit, and every episode is kept: the states a policy drifts to
//! are the ones its demonstrations lacked. The dataset has the layout of `record --env-state`,
//! so it merges with a recorded one (`lerobot-edit-dataset --operation.type merge`).

use crate::dataset::{Cameras, DatasetWriter, Frame, RecordedEpisode};
use crate::env::PushT;
use crate::expert::{Expert, ExpertConfig, SplitMix64};
use crate::render::{Frame512, Obs96, OBS};
use anyhow::{anyhow, Result};
use std::path::{Path, PathBuf};
use wrist_convert::{AlignedBytes, Progress};
use wrist_runtime::{Observation, Policy};

/// One relabelled episode and what the policy did in it.
#[derive(Clone, Debug)]
pub struct DaggerEpisode {
    /// The recorded frames (expert labels as actions).
    pub episode: RecordedEpisode,
    /// Whether the executed actions reached success.
    pub success: bool,
    /// Best coverage reached.
    pub max_coverage: f64,
    /// Steps whose executed action was the expert's (the `beta` mixture).
    pub expert_steps: usize,
    /// Mean |policy target − expert label| over the steps, px.
    pub mean_disagreement: f64,
    /// The targets the simulator was stepped with.
    pub executed: Vec<[f64; 2]>,
}

/// Runs one episode from `reset(seed)` with `policy` acting and `cfg`'s expert labelling.
pub fn relabel_episode(
    policy: &mut Policy<'_>,
    cfg: &ExpertConfig,
    seed: u64,
    max_steps: u32,
    beta: f64,
) -> Result<DaggerEpisode> {
    let mut env = PushT::new();
    env.reset(Some(seed));
    policy.reset();
    policy.set_seed(seed);
    let mut expert = Expert::new(*cfg, seed);
    expert.reset(seed);
    let mut coin = SplitMix64::new(seed ^ 0xDA66_E500_0000_0001);
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; OBS * OBS * 3];
    let mut act = [0.0f32; 2];
    let mut frames = Vec::new();
    let mut executed_all = Vec::new();
    let (mut success, mut max_cov, mut expert_steps, mut disagree) = (false, 0.0f64, 0, 0.0);
    for t in 0..max_steps {
        let agent = env.pixels_agent_pos(&mut frame, &mut obs);
        let keypoints = env.env_state_obs().environment_state.map(|v| v as f32);
        let state = [agent[0] as f32, agent[1] as f32];
        let images: &[&[u8]] = if policy.config().n_cameras > 0 {
            &[&obs[..]]
        } else {
            &[]
        };
        let env_state: &[f32] = if policy.config().env_state_dim > 0 {
            &keypoints
        } else {
            &[]
        };
        policy
            .select_action(
                &Observation {
                    images,
                    state: &state,
                    env_state,
                },
                None,
                &mut act,
            )
            .map_err(|e| anyhow!("seed {seed}, step {t}: {e}"))?;
        let mine = [act[0] as f64, act[1] as f64];
        let label = expert.act(&env);
        disagree += ((mine[0] - label[0]).powi(2) + (mine[1] - label[1]).powi(2)).sqrt();
        let executed = if beta > 0.0 && coin.uniform() <= beta {
            expert_steps += 1;
            label
        } else {
            mine
        };
        // the expert's step bound goes on from what was commanded, not from its own label
        expert.set_prev(executed);
        executed_all.push(executed);
        let info = env.step(executed);
        max_cov = max_cov.max(info.coverage);
        let done = info.terminated || t + 1 == max_steps;
        frames.push(Frame {
            image: obs.to_vec(),
            wrist: Vec::new(),
            state,
            env_state: keypoints.to_vec(),
            action: [label[0] as f32, label[1] as f32],
            reward: info.reward as f32,
            done,
            success: info.terminated,
        });
        if info.terminated {
            success = true;
            break;
        }
    }
    let n = frames.len().max(1) as f64;
    Ok(DaggerEpisode {
        episode: RecordedEpisode { seed, frames },
        success,
        max_coverage: max_cov,
        expert_steps,
        mean_disagreement: disagree / n,
        executed: executed_all,
    })
}

/// `firmware-sim dagger`: relabelled episodes of a policy, as a LeRobot v3.0 dataset.
#[derive(clap::Args, Clone, Debug)]
pub struct DaggerArgs {
    /// The policy blob that acts (an environment-state Push-T policy, e.g. from
    /// `wrist convert models/pusht-state`).
    #[arg(long)]
    pub blob: PathBuf,
    /// Output folder (must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Episodes (episode i uses seed + i; keep them apart from any evaluation's seeds).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Reset seed of the first episode.
    #[arg(long, default_value_t = 2_000_000)]
    pub seed: u64,
    /// Step limit per episode.
    #[arg(long, default_value_t = 300)]
    pub max_steps: u32,
    /// Probability that a step executes the expert's label instead of the policy's action.
    #[arg(long, default_value_t = 0.0)]
    pub beta: f64,
    /// Label with the expert's default mode instead of its demonstration mode.
    #[arg(long)]
    pub default_expert: bool,
}

/// Runs `firmware-sim dagger`.
pub fn run_cli(a: &DaggerArgs) -> Result<()> {
    let cfg = if a.default_expert {
        ExpertConfig::default()
    } else {
        ExpertConfig::demo()
    };
    record(a, &cfg)
}

fn record(a: &DaggerArgs, cfg: &ExpertConfig) -> Result<()> {
    let t0 = std::time::Instant::now();
    let bytes = AlignedBytes::read(&a.blob)?;
    let parsed = wrist_runtime::blob::Blob::parse(bytes.as_slice())
        .map_err(|e| anyhow!("{}: {e}", a.blob.display()))?;
    crate::device::check_policy_fits(&parsed.header.model)
        .map_err(|e| anyhow!("{}: {e}", a.blob.display()))?;
    let need = Policy::arena_bytes(bytes.as_slice()).map_err(|e| anyhow!("{e}"))?;
    let mut arena = AlignedBytes::zeroed(need);
    let mut policy = Policy::new(bytes.as_slice(), arena.as_mut_slice())
        .map_err(|e| anyhow!("{}: {e}", a.blob.display()))?;
    let env_state = policy.config().env_state_dim > 0;
    let mut w = DatasetWriter::create_layout(Path::new(&a.out), Cameras::Scene, env_state)?;
    let bar = Progress::Terminal.bar(a.episodes as u64, "relabelled episodes");
    let (mut succ, mut frames, mut dis, mut cov) = (0, 0, 0.0, 0.0);
    for i in 0..a.episodes {
        let ep = relabel_episode(&mut policy, cfg, a.seed + i as u64, a.max_steps, a.beta)?;
        succ += ep.success as usize;
        frames += ep.episode.frames.len();
        dis += ep.mean_disagreement;
        cov += ep.max_coverage;
        w.add_episode(&ep.episode)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.finish(cfg)?;
    let n = a.episodes.max(1) as f64;
    println!(
        "relabelled {} episodes ({frames} frames) of seeds {}..={} into {} in {:.1} s: the policy (beta {}) succeeded in {succ}, mean max coverage {:.3}; mean |policy − expert| {:.1} px per step",
        a.episodes,
        a.seed,
        a.seed + a.episodes.saturating_sub(1) as u64,
        a.out.display(),
        t0.elapsed().as_secs_f64(),
        a.beta,
        cov / n,
        dis / n
    );
    Ok(())
}
