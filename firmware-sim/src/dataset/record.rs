//! `firmware-sim record`: the MPC expert's episodes, replayed and written as a dataset.

use super::contents::Cameras;
use super::episode::replay_with;
use super::writer::{DatasetWriter, EpisodeEntry};
use crate::expert::{self, ExpertConfig, ExpertEpisode};
use anyhow::Result;
use std::path::{Path, PathBuf};
use wrist_convert::Progress;

/// `firmware-sim record`.
#[derive(clap::Args, Clone, Debug)]
pub struct RecordArgs {
    /// Episodes to record.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Output folder (must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Reset seed of the first episode (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step limit per episode (gym-pusht: 300).
    #[arg(long, default_value_t = 300)]
    pub max_steps: u32,
    /// Also keep episodes the expert did not solve (default: skip them and report their seeds).
    #[arg(long)]
    pub keep_failures: bool,
    /// Worker threads for the expert (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Record two cameras, `observation.images.scene` (the frame) and
    /// `observation.images.wrist` (the pusher-centred view), instead of `observation.image`.
    #[arg(long)]
    pub wrist_camera: bool,
    /// Also record `observation.environment_state`: the 16 block keypoint coordinates
    /// gym-pusht's `environment_state_agent_pos` observation gives (LeRobot's `pusht_keypoints`
    /// layout), for policies that take an environment state.
    #[arg(long)]
    pub env_state: bool,
    /// Record the expert's demonstration mode ([`ExpertConfig::demo`]): targets that move at
    /// most 20 px per step and stay within 50 px of the pusher, which a policy can imitate.
    #[arg(long)]
    pub demo: bool,
}

/// Records `episodes` expert episodes from `seed` into `out`; returns the episode index and the
/// expert episodes (failures included).
pub fn record(
    out: &Path,
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    keep_failures: bool,
    threads: usize,
) -> Result<(Vec<EpisodeEntry>, Vec<ExpertEpisode>)> {
    record_with_progress(
        out,
        cfg,
        seeds,
        max_steps,
        keep_failures,
        threads,
        Cameras::Scene,
        false,
        Progress::Hidden,
    )
}

/// [`record`] with `cameras` (and the environment state where `env_state` is set), with
/// progress bars (expert episodes, then episodes written) per
/// [`Progress`].
#[allow(clippy::too_many_arguments)]
pub fn record_with_progress(
    out: &Path,
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    keep_failures: bool,
    threads: usize,
    cameras: Cameras,
    env_state: bool,
    progress: Progress,
) -> Result<(Vec<EpisodeEntry>, Vec<ExpertEpisode>)> {
    let mut w = DatasetWriter::create_layout(out, cameras, env_state)?;
    let bar = progress.bar(seeds.len() as u64, "expert episodes");
    let eps = expert::run_episodes_with_progress(cfg, seeds, max_steps, threads, &bar);
    bar.finish_and_clear();
    let kept: Vec<&ExpertEpisode> = eps.iter().filter(|e| e.success || keep_failures).collect();
    let bar = progress.bar(kept.len() as u64, "episodes written");
    for e in kept {
        let rec = replay_with(e.seed, &e.actions, cameras, env_state);
        w.add_episode(&rec)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let idx = w.finish(cfg)?;
    Ok((idx, eps))
}

/// Runs `firmware-sim record`.
pub fn run_cli(a: &RecordArgs) -> Result<()> {
    let cfg = if a.demo {
        ExpertConfig::demo()
    } else {
        ExpertConfig::default()
    };
    let seeds: Vec<u64> = (0..a.episodes as u64).map(|i| a.seed + i).collect();
    let t = std::time::Instant::now();
    let (idx, eps) = record_with_progress(
        &a.out,
        &cfg,
        &seeds,
        a.max_steps,
        a.keep_failures,
        expert::threads_or_all(a.threads),
        if a.wrist_camera {
            Cameras::SceneAndWrist
        } else {
            Cameras::Scene
        },
        a.env_state,
        Progress::Terminal,
    )?;
    let frames: usize = idx.iter().map(|e| e.length).sum();
    let failed: Vec<u64> = eps.iter().filter(|e| !e.success).map(|e| e.seed).collect();
    println!(
        "recorded {} episodes ({} frames) of seeds {}..={} into {} in {:.1} s",
        idx.len(),
        frames,
        seeds.first().copied().unwrap_or(0),
        seeds.last().copied().unwrap_or(0),
        a.out.display(),
        t.elapsed().as_secs_f64()
    );
    if !failed.is_empty() {
        println!(
            "{} unsolved episodes {}: seeds {failed:?}",
            failed.len(),
            if a.keep_failures { "kept" } else { "skipped" }
        );
    }
    let st = expert::action_stats(&eps);
    println!(
        "demonstrator: success {}/{}; target to pusher mean {:.1} px (p90 {:.1}), change per step mean {:.1} px (p90 {:.1}), mean episode {:.1} steps",
        eps.len() - failed.len(),
        eps.len(),
        st.lead_mean,
        st.lead_p90,
        st.step_mean,
        st.step_p90,
        st.mean_steps
    );
    Ok(())
}
