//! The policies that drive the loop without `--blob`: the trained environment-state Push-T
//! policy of `models/pusht-state/`, converted at start, and the untrained image policy built from
//! the deterministic weight generator and cached next to the executable.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use std::path::{Path, PathBuf};
use wrist_convert::{convert_dir, wgen, AlignedBytes, ConvertOptions};
use wrist_runtime::Policy;

/// The policy that drives the loop when no --blob is given.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum PolicyKind {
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
pub enum TrainedWeights {
    /// f32 weights.
    F32,
    /// The f16 preset (`--weights f16 --keep-f32 unet.down_modules`).
    F16,
    /// i8 weights calibrated on the committed demonstration states
    /// (`tests/fixtures/calib/pusht-state-demo128.safetensors`).
    I8,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Size {
    /// down_dims (64, 128, 256): 16.1 M parameters.
    Small,
    /// down_dims (512, 1024, 2048): the Push-T checkpoint size, 262.7 M parameters.
    Pusht,
}

/// The trained policy's checkpoint in this repository.
pub const TRAINED_CHECKPOINT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/pusht-state");
/// Calibration states for the trained policy's i8 blob: 128 frames of its demonstrations.
pub const TRAINED_CALIBRATION: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/fixtures/calib/pusht-state-demo128.safetensors"
);

/// The trained policy, converted from `dir` with `weights` (and DDIM `ddim` steps where given).
pub fn trained_blob(dir: &Path, weights: TrainedWeights, ddim: Option<usize>) -> Result<Vec<u8>> {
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
pub fn default_blob(size: Size, ddim: usize) -> Result<PathBuf> {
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
