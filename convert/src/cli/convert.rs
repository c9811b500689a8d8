//! `wrist convert`: a LeRobot pretrained_model folder → a blob (optionally quantised, signed).

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use wrist_convert::ConvertOptions;

#[derive(Clone, Copy, clap::ValueEnum)]
enum Weights {
    F32,
    F16,
    I8,
}

impl From<Weights> for wrist_convert::quant::WeightType {
    fn from(w: Weights) -> Self {
        match w {
            Weights::F32 => Self::F32,
            Weights::F16 => Self::F16,
            Weights::I8 => Self::I8,
        }
    }
}

#[derive(clap::Args)]
pub struct ConvertArgs {
    /// The folder save_pretrained() wrote (config.json, model.safetensors, processors).
    dir: PathBuf,
    /// Output blob.
    #[arg(short, long)]
    out: PathBuf,
    /// DDIM steps (default: the config's num_inference_steps when it says DDIM, else 10).
    #[arg(long)]
    ddim_steps: Option<usize>,
    /// Stored type of the conv/linear weights (biases, norms and tables stay f32).
    #[arg(long, value_enum, default_value_t = Weights::F32)]
    weights: Weights,
    /// Keep the weights whose names contain one of these (comma-separated) in f32, e.g.
    /// `rgb_encoder.backbone.0.,unet.final_conv.`.
    #[arg(long, value_delimiter = ',')]
    keep_f32: Vec<String>,
    /// With `--weights i8`: store the weights whose names contain one of these
    /// (comma-separated) as f16, e.g. `cond_encoder`.
    #[arg(long, value_delimiter = ',')]
    keep_f16: Vec<String>,
    /// With `--weights i8`: store weights with fewer elements than this as f16 (0: all i8).
    #[arg(long, default_value_t = 0)]
    i8_min_elements: usize,
    /// With `--weights i8`: calibration frames, e.g. frames of other episodes than the ones
    /// you test on: a LeRobot v3.0 dataset folder (every 4th frame, at most 64, of its
    /// camera and `observation.state`), or a safetensors file with `obs.image` U8
    /// [S, H, W, 3] and `obs.state` F32 [S, d]. The i8 weights are then rounded with the inputs each layer sees on
    /// them (GPTQ-style error feedback) instead of plainly; scales and blob size are the same.
    #[arg(long)]
    calibrate: Option<PathBuf>,
    /// With `--weights i8` and no `--calibrate`: round the i8 weights plainly anyway. Without
    /// this flag such a conversion is refused: plain rounding moved a trained Push-T
    /// policy's actions by 37 px (docs/quantisation.md).
    #[arg(long)]
    uncalibrated: bool,
    /// Trunk layers whose 3×3 stride-1 convolutions are stored as Winograd F(4×4, 3×3)
    /// weights (comma-separated layer numbers 1-4, or `none`; default 1,2): faster on
    /// every kernel path, 4× the bytes for those convs (+1.8 M elements with the default).
    /// `none` gives the smallest blob (flash-limited targets).
    #[arg(long, value_parser = parse_winograd)]
    winograd: Option<u8>,
    /// Sign the blob with this secret key file (`wrist keygen`): devices that trust the
    /// key's public half load it with `Policy::new_trusted`.
    #[arg(long, requires = "counter")]
    sign: Option<PathBuf>,
    /// With `--sign`: the security counter signed into the blob (anti-rollback: devices
    /// refuse blobs whose counter is below the minimum they store; raise it with every
    /// release that must replace the previous one).
    #[arg(long, requires = "sign")]
    counter: Option<u32>,
    /// With `--sign`: the policy identity signed into the blob (1 to 16 bytes, e.g.
    /// `pusht-state`; devices that expect one refuse other policies).
    #[arg(long, requires = "sign")]
    policy_id: Option<String>,
}

pub fn run(args: ConvertArgs) -> Result<()> {
    let ConvertArgs {
        dir,
        out,
        ddim_steps,
        weights,
        keep_f32,
        keep_f16,
        i8_min_elements,
        calibrate,
        uncalibrated,
        winograd,
        sign,
        counter,
        policy_id,
    } = args;
    let t = Instant::now();
    if matches!(weights, Weights::I8) && calibrate.is_none() && !uncalibrated {
        anyhow::bail!(
            "--weights i8 needs calibration frames: give --calibrate <LeRobot dataset folder or frames.safetensors> \
             (frames from the deployment camera or, for an environment-state policy, states from the task), \
             or --uncalibrated to round plainly (up to 37 px of action error on a trained Push-T policy; docs/quantisation.md)"
        );
    }
    let key = sign
        .map(|p| wrist_convert::sign::SigningKey::read(&p))
        .transpose()?;
    let calibrate = calibrate
        .map(|p| wrist_convert::calibrate::read_calibration(&p))
        .transpose()?;
    let c = wrist_convert::write::convert_dir_with_progress(
        &dir,
        &ConvertOptions {
            ddim_steps,
            weights: weights.into(),
            keep_f32: keep_f32.clone(),
            keep_f16: keep_f16.clone(),
            i8_min_elements,
            calibrate,
            winograd,
        },
        wrist_convert::Progress::Terminal,
    )?;
    for w in &c.warnings {
        eprintln!("warning: {w}");
    }
    let meta = wrist_convert::sign::SignMeta::new(counter.unwrap_or(0), policy_id.as_deref())?;
    let blob_bytes = match &key {
        Some(k) => wrist_convert::sign::sign_blob(&c.blob, k, &meta)?,
        None => c.blob.clone(),
    };
    std::fs::write(&out, &blob_bytes).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "wrote {} ({} bytes, DDIM {} steps, statistics from {:?}{}{}) in {:.1} s",
        out.display(),
        blob_bytes.len(),
        c.ddim_steps,
        c.stats_source,
        if c.calibrated > 0 {
            format!(", {} i8 weights rounded with calibration", c.calibrated)
        } else {
            String::new()
        },
        key.map(|k| format!(
            ", signed by key {} with security counter {}",
            wrist_convert::sign::hex(&k.public()),
            meta.security_counter
        ))
        .unwrap_or_default(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `--winograd 1,2` → 0b0011; `none` → 0.
fn parse_winograd(s: &str) -> Result<u8, String> {
    if s == "none" {
        return Ok(0);
    }
    let mut mask = 0u8;
    for part in s.split(',') {
        match part.trim().parse::<u8>() {
            Ok(l @ 1..=4) => mask |= 1 << (l - 1),
            _ => {
                return Err(format!(
                    "`{part}`: expected trunk layer numbers 1-4 (e.g. 1,2) or `none`"
                ))
            }
        }
    }
    Ok(mask)
}
