//! `wrist synth`: an untrained LeRobot-format Push-T checkpoint from the deterministic weight
//! generator.

use anyhow::Result;
use std::path::PathBuf;
use wrist_convert::wgen;

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Output folder.
    #[arg(short, long)]
    out: PathBuf,
    /// UNet down_dims.
    #[arg(long, value_delimiter = ',', default_value = "512,1024,2048")]
    down_dims: Vec<usize>,
    /// Weight generator seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Trunk (LeRobot `vision_backbone`): resnet18, resnet34, resnet50, resnet101 or
    /// resnet152.
    #[arg(long, default_value = "resnet18")]
    backbone: String,
    /// Cameras `observation.images.<NAME>`, in this order (e.g. `scene,wrist`); default
    /// Push-T's one `observation.image`.
    #[arg(long, value_delimiter = ',')]
    cameras: Vec<String>,
    /// One encoder per camera (`use_separate_rgb_encoder_per_camera`).
    #[arg(long)]
    separate_encoders: bool,
    /// Add `observation.environment_state` (16 values: gym-pusht's block keypoints).
    #[arg(long)]
    env_state: bool,
    /// No camera: a policy of the state and (with `--env-state`) the environment state only.
    #[arg(long)]
    no_camera: bool,
    /// `diffusion_step_embed_dim` (default Push-T's 128).
    #[arg(long)]
    step_embed_dim: Option<usize>,
}

pub fn run(args: SynthArgs) -> Result<()> {
    let SynthArgs {
        out,
        down_dims,
        seed,
        backbone,
        cameras,
        separate_encoders,
        env_state,
        no_camera,
        step_embed_dim,
    } = args;
    let inputs = wgen::SynthInputs {
        cameras,
        separate_encoders,
        env_state,
        no_camera,
        step_embed_dim,
    };
    wgen::synth_checkpoint_with(&out, &down_dims, &backbone, seed, &inputs)?;
    println!(
        "wrote an untrained Push-T checkpoint ({backbone}, down_dims {down_dims:?}, seed {seed}; cameras {}{}{}) to {}",
        if no_camera { "none".to_string() } else { inputs.camera_keys().join(", ") },
        if separate_encoders { ", one encoder each" } else { "" },
        if env_state { "; environment state" } else { "" },
        out.display()
    );
    Ok(())
}
