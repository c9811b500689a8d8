//! `wrist`: convert LeRobot diffusion checkpoints to blobs, inspect them, run them.
//! With no subcommand it runs `demo`: an untrained policy through `select_action` on synthetic frames.

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;
use wrist_convert::{convert_dir, inspect, rollout, wgen, AlignedBytes, ConvertOptions};
use wrist_runtime::blob::Blob;
use wrist_runtime::{Observation, Policy};

#[derive(Parser)]
#[command(
    name = "wrist",
    version,
    about = "Deploy LeRobot diffusion policies with a no_std, heap-free runtime"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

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

#[derive(Clone, Copy, clap::ValueEnum)]
enum Noise {
    Torch,
    Wrist,
}

#[derive(Subcommand)]
enum Cmd {
    /// Convert a LeRobot pretrained_model folder into a blob.
    Convert {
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
    },
    /// Make an Ed25519 key pair for signing blobs: OUT.key (secret, mode 0600) and OUT.pub
    /// (the public key a firmware embeds).
    Keygen {
        /// Path prefix of the two files.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Sign a blob (replacing a signature it may carry).
    Sign {
        /// The blob.
        blob: PathBuf,
        /// Secret key file from `wrist keygen`.
        #[arg(long)]
        key: PathBuf,
        /// The security counter signed into the blob (anti-rollback: devices refuse blobs whose
        /// counter is below the minimum they store; raise it with every release that must
        /// replace the previous one).
        #[arg(long)]
        counter: u32,
        /// The policy identity signed into the blob (1 to 16 bytes, e.g. `pusht-state`;
        /// devices that expect one refuse other policies).
        #[arg(long)]
        policy_id: Option<String>,
        /// Where to write the signed blob (default: in place).
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Compare a (quantised) blob with the f32 path: per-layer SQNR, features, chunk and action
    /// errors on a rollout; exits non-zero outside the bounds.
    Verify {
        /// The blob to check.
        blob: PathBuf,
        /// The f32 blob of the same policy, or its pretrained_model folder.
        #[arg(long)]
        against: PathBuf,
        /// io.safetensors rollout inputs (obs.image, obs.state, noise; obs.env_state for a policy
        /// with an environment state, which may then leave out obs.image if it has no camera).
        #[arg(long)]
        inputs: PathBuf,
    },
    /// Show a blob's config, tensors by stage, arena bytes and MACs.
    Inspect {
        /// The blob.
        blob: PathBuf,
        /// Public key files to check the signature against (exit non-zero unless the blob is
        /// signed by one of them and verifies).
        #[arg(long, value_delimiter = ',')]
        trust: Vec<PathBuf>,
        /// With `--trust`: public key files of revoked keys (refused even when trusted).
        #[arg(long, value_delimiter = ',', requires = "trust")]
        revoked: Vec<PathBuf>,
        /// With `--trust`: the device's minimum security counter (older blobs are refused).
        #[arg(long, default_value_t = 0, requires = "trust")]
        min_counter: u32,
        /// With `--trust`: the policy identity the device expects.
        #[arg(long, requires = "trust")]
        policy_id: Option<String>,
    },
    /// The budget planner: for a control period, the chunk-ahead work per control step, the
    /// threshold and the slowest step that fit, from the blob's per-op costs measured on this
    /// machine (or read from a cost file measured on the target); exits 1 when none fits.
    Plan {
        /// The blob.
        blob: PathBuf,
        /// Control period in milliseconds.
        #[arg(long, default_value_t = 100.0)]
        period_ms: f64,
        /// Share of the period the policy's computation may fill (the rest: the rest of the
        /// control loop, and margin beyond the slowest measured times).
        #[arg(long, default_value_t = 0.8)]
        budget_share: f64,
        /// A cost file (`--save-costs` on the target) instead of measuring here.
        #[arg(long, conflicts_with_all = ["threads", "reps"])]
        costs: Option<PathBuf>,
        /// Write the measured costs as JSON.
        #[arg(long)]
        save_costs: Option<PathBuf>,
        /// Kernel threads to measure with.
        #[arg(long)]
        threads: Option<usize>,
        /// Repetitions of each measured piece.
        #[arg(long)]
        reps: Option<u32>,
        /// Bytes of the blob the integrity re-check (`wrist_runtime::integrity`) covers per
        /// control step: prints the control steps per full cycle and the cost per step
        /// measured here (0: skip).
        #[arg(long, default_value_t = 65536)]
        scrub_bytes: usize,
    },
    /// Run the golden closed rollout on io.safetensors inputs and write the outputs.
    Run {
        /// The blob.
        blob: PathBuf,
        /// io.safetensors with obs.image, obs.state, noise (and obs.env_state: see `verify`).
        #[arg(long)]
        inputs: PathBuf,
        /// Output safetensors (action, chunk, features, global_cond).
        #[arg(long)]
        out: PathBuf,
    },
    /// Write an untrained LeRobot-format Push-T checkpoint (deterministic generator weights).
    Synth {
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
    },
    /// Write a LeRobot policy folder that runs the blob through the `lerobot_policy_wrist`
    /// plugin: `lerobot-eval --policy.path=DIR` (config.json of policy type `wrist` and a copy
    /// of the blob; the plugin applies no normalisation, the blob carries it).
    ExportLerobot {
        /// The blob.
        blob: PathBuf,
        /// The folder to write.
        dir: PathBuf,
        /// Public key files the plugin must verify the blob against (copied into the folder;
        /// the blob must pass now).
        #[arg(long, value_delimiter = ',')]
        trust: Vec<PathBuf>,
        /// With `--trust`: revoked public key files.
        #[arg(long, value_delimiter = ',', requires = "trust")]
        revoked: Vec<PathBuf>,
        /// With `--trust`: the minimum security counter.
        #[arg(long, default_value_t = 0, requires = "trust")]
        min_counter: u32,
        /// With `--trust`: the policy identity the signature must carry.
        #[arg(long, requires = "trust")]
        policy_id: Option<String>,
        /// Each chunk's initial noise: `torch` draws it from torch's global generator as
        /// LeRobot's diffusion policy does (a seeded lerobot-eval gives wrist PyTorch's
        /// noise); `wrist` uses the runtime's seeded generator.
        #[arg(long, value_enum, default_value = "torch")]
        noise: Noise,
        /// The runtime generator's seed (`--noise wrist`; environment b uses seed + b).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// wrist kernel threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
    },
    /// Build the default untrained Push-T policy and print the actions it takes (the default).
    Demo {
        /// Steps to run.
        #[arg(long, default_value_t = 16)]
        steps: usize,
        /// UNet down_dims of the generated policy.
        #[arg(long, value_delimiter = ',', default_value = "64,128,256")]
        down_dims: Vec<usize>,
        /// Weight generator seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn load(path: &Path) -> Result<AlignedBytes> {
    AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd.unwrap_or(Cmd::Demo {
        steps: 16,
        down_dims: vec![64, 128, 256],
        seed: 1,
    }) {
        Cmd::Convert {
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
        } => {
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
            let meta =
                wrist_convert::sign::SignMeta::new(counter.unwrap_or(0), policy_id.as_deref())?;
            let blob_bytes = match &key {
                Some(k) => wrist_convert::sign::sign_blob(&c.blob, k, &meta)?,
                None => c.blob.clone(),
            };
            std::fs::write(&out, &blob_bytes)
                .with_context(|| format!("writing {}", out.display()))?;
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
        }
        Cmd::Keygen { out } => {
            let k = wrist_convert::sign::SigningKey::generate()?;
            let (sec, public) = wrist_convert::sign::write_key_pair(&k, &out)?;
            println!("secret key  {sec} (keep it off the robot; mode 0600)");
            println!("public key  {public}");
            println!("key         {}", wrist_convert::sign::hex(&k.public()));
            println!("to trust it in a firmware, embed the .pub file or this constant:");
            print!("{}", wrist_convert::sign::rust_const(&k.public()));
        }
        Cmd::Sign {
            blob,
            key,
            counter,
            policy_id,
            out,
        } => {
            let k = wrist_convert::sign::SigningKey::read(&key)?;
            let meta = wrist_convert::sign::SignMeta::new(counter, policy_id.as_deref())?;
            let bytes =
                std::fs::read(&blob).with_context(|| format!("reading {}", blob.display()))?;
            let signed = wrist_convert::sign::sign_blob(&bytes, &k, &meta)
                .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
            let out = out.unwrap_or(blob);
            std::fs::write(&out, &signed).with_context(|| format!("writing {}", out.display()))?;
            println!(
                "signed {} ({} bytes) with key {}, security counter {}{}",
                out.display(),
                signed.len(),
                wrist_convert::sign::hex(&k.public()),
                counter,
                policy_id
                    .map(|p| format!(", policy id {p:?}"))
                    .unwrap_or_default()
            );
        }
        Cmd::Verify {
            blob,
            against,
            inputs,
        } => {
            let q = std::fs::read(&blob).with_context(|| format!("reading {}", blob.display()))?;
            let io = rollout::read_inputs(&inputs)?;
            let reference = if against.is_dir() {
                let steps = Blob::parse(AlignedBytes::from_slice(&q).as_slice())
                    .map_err(|e| anyhow!("{}: {e}", blob.display()))?
                    .header
                    .schedule
                    .steps
                    .len();
                convert_dir(
                    &against,
                    &ConvertOptions {
                        ddim_steps: Some(steps),
                        ..Default::default()
                    },
                )?
                .blob
            } else {
                std::fs::read(&against).with_context(|| format!("reading {}", against.display()))?
            };
            let r = wrist_convert::verify::verify(&q, &reference, &io)?;
            print!("{}", wrist_convert::verify::format(&r));
            if !r.pass() {
                std::process::exit(1);
            }
        }
        Cmd::Inspect {
            blob,
            trust,
            revoked,
            min_counter,
            policy_id,
        } => {
            let bytes = load(&blob)?;
            let b =
                Blob::parse(bytes.as_slice()).map_err(|e| anyhow!("{}: {e}", blob.display()))?;
            print!("{}", inspect::report(&b));
            println!("{}", inspect::signature_line(&b, bytes.as_slice()));
            if !trust.is_empty() {
                let keys = trust
                    .iter()
                    .map(|p| wrist_convert::sign::read_public_key(p))
                    .collect::<Result<Vec<_>, _>>()?;
                let revoked = revoked
                    .iter()
                    .map(|p| wrist_convert::sign::read_public_key(p))
                    .collect::<Result<Vec<_>, _>>()?;
                let mut t = wrist_runtime::blob::Trust::keys(&keys)
                    .revoked(&revoked)
                    .min_counter(min_counter);
                if let Some(n) = &policy_id {
                    t = t.policy(
                        wrist_runtime::signature::policy_id(n)
                            .ok_or_else(|| anyhow!("--policy-id {n:?}: 1 to 16 bytes, no NUL"))?,
                    );
                }
                match wrist_runtime::blob::verify_trusted(bytes.as_slice(), &t) {
                    Ok(sec) => println!(
                        "trusted     yes: signed by {}, every byte verifies, counter {} ≥ minimum {}",
                        wrist_convert::sign::hex(&sec.signer),
                        sec.security_counter,
                        min_counter
                    ),
                    Err(e) => {
                        println!("trusted     NO: {e}");
                        std::process::exit(1);
                    }
                }
            }
        }
        Cmd::Plan {
            blob,
            period_ms,
            budget_share,
            costs,
            save_costs,
            threads,
            reps,
            scrub_bytes,
        } => {
            if !(period_ms > 0.0 && (0.0..=1.0).contains(&budget_share) && budget_share > 0.0) {
                bail!("--period-ms must be positive and --budget-share in (0, 1]");
            }
            let bytes = load(&blob)?;
            let file = match costs {
                Some(p) => serde_json::from_str(
                    &std::fs::read_to_string(&p)
                        .with_context(|| format!("reading {}", p.display()))?,
                )
                .with_context(|| format!("{}: not a cost file", p.display()))?,
                None => {
                    let t = threads.unwrap_or(1);
                    let got = wrist_runtime::kernels::set_threads(t);
                    if got != t.max(1) {
                        bail!("--threads {t}: at most {got} are supported");
                    }
                    wrist_convert::budget::measure(&bytes, reps.unwrap_or(5), got)
                        .map_err(|e| anyhow!("{}: {e}", blob.display()))?
                }
            };
            if let Some(p) = save_costs {
                std::fs::write(&p, serde_json::to_string_pretty(&file)?)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            let (text, plan) =
                wrist_convert::budget::report(&bytes, &file, period_ms, budget_share)
                    .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
            print!("{text}");
            if scrub_bytes > 0 {
                println!("{}", scrub_line(bytes.as_slice(), scrub_bytes, period_ms)?);
            }
            if plan.is_none() {
                std::process::exit(1);
            }
        }
        Cmd::Run { blob, inputs, out } => {
            let bytes = load(&blob)?;
            let io = rollout::read_inputs(&inputs)?;
            let need = Policy::arena_bytes(bytes.as_slice())
                .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
            let mut arena = AlignedBytes::zeroed(need);
            let mut p = Policy::new(bytes.as_slice(), arena.as_mut_slice())
                .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
            let t = Instant::now();
            let o = rollout::run(&mut p, &io)?;
            let cfg = p.config().clone();
            rollout::write_outputs(&out, &cfg, io.steps, &o)?;
            println!(
                "{} steps, {} chunks, {} frames encoded in {:.2} s → {}",
                io.steps,
                o.chunks,
                o.frames_encoded,
                t.elapsed().as_secs_f64(),
                out.display()
            );
        }
        Cmd::Synth {
            out,
            down_dims,
            seed,
            backbone,
            cameras,
            separate_encoders,
            env_state,
        } => {
            let inputs = wgen::SynthInputs {
                cameras,
                separate_encoders,
                env_state,
            };
            wgen::synth_checkpoint_with(&out, &down_dims, &backbone, seed, &inputs)?;
            println!(
                "wrote an untrained Push-T checkpoint ({backbone}, down_dims {down_dims:?}, seed {seed}; cameras {}{}{}) to {}",
                inputs.camera_keys().join(", "),
                if separate_encoders { ", one encoder each" } else { "" },
                if env_state { "; environment state" } else { "" },
                out.display()
            );
        }
        Cmd::ExportLerobot {
            blob,
            dir,
            trust,
            revoked,
            min_counter,
            policy_id,
            noise,
            seed,
            threads,
        } => {
            use wrist_convert::export::{export_lerobot, ExportOptions, NoiseSource};
            let o = ExportOptions {
                trust,
                revoked,
                min_counter,
                policy_id,
                noise: match noise {
                    Noise::Torch => NoiseSource::Torch,
                    Noise::Wrist => NoiseSource::Wrist,
                },
                seed,
                threads,
            };
            let c = export_lerobot(&blob, &dir, &o)?;
            println!(
                "wrote {} (policy type wrist: {} input features, noise {}{}): lerobot-eval --policy.path={} (with lerobot_policy_wrist installed)",
                dir.display(),
                c["input_features"].as_object().map_or(0, |m| m.len()),
                c["noise"].as_str().unwrap_or("?"),
                if o.trust.is_empty() { "" } else { ", signature checked at load" },
                dir.display()
            );
        }
        Cmd::Demo {
            steps,
            down_dims,
            seed,
        } => demo(steps, &down_dims, seed)?,
    }
    Ok(())
}

/// The main job until the device loop exists: an untrained Push-T-shaped policy, built from the
/// deterministic weight generator, run through `select_action` on synthetic frames.
fn demo(steps: usize, down_dims: &[usize], seed: u64) -> Result<()> {
    println!("wrist demo: UNTRAINED policy (random weights from the deterministic generator, seed {seed}),");
    println!("Push-T config with down_dims {down_dims:?}; the actions are not meaningful, the timing and memory are.");
    let dir = std::env::temp_dir().join(format!(
        "wrist-demo-{}-{seed}",
        down_dims
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("_")
    ));
    let t = Instant::now();
    wgen::synth_pusht_checkpoint(&dir, down_dims, seed)?;
    let c = convert_dir(&dir, &ConvertOptions::default())?;
    println!(
        "built and converted the checkpoint in {:.1} s: blob {} bytes",
        t.elapsed().as_secs_f64(),
        c.blob.len()
    );
    let blob = AlignedBytes::from_slice(&c.blob);
    let need = Policy::arena_bytes(blob.as_slice())?;
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice())?;
    println!(
        "arena {} bytes, DDIM {} steps",
        need,
        p.header().schedule.steps.len()
    );
    let cfg = p.config().clone();
    let (h, w) = (cfg.image.height as usize, cfg.image.width as usize);
    let mut frame = vec![0u8; h * w * 3];
    let mut act = vec![0.0f32; cfg.action_dim as usize];
    p.set_seed(seed);
    for s in 0..steps {
        // a synthetic frame: a bright disc moving across a grey field
        let (cx, cy) = (10.0 + 4.0 * s as f32, 48.0);
        for y in 0..h {
            for x in 0..w {
                let d = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
                let v = if d < 8.0 { 230 } else { 180 };
                frame[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[v, v, v]);
            }
        }
        let state = [100.0 + 20.0 * s as f32, 256.0];
        let t = Instant::now();
        let info = p.select_action(
            &Observation {
                images: &[&frame],
                state: &state,
                env_state: &[],
            },
            None,
            &mut act,
        )?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "step {s:>3}: action [{:>8.3}, {:>8.3}]  {:>8.2} ms{}",
            act[0],
            act[1],
            ms,
            if info.chunk_computed {
                format!("  (new chunk, {} frames encoded)", info.frames_encoded)
            } else {
                String::new()
            }
        );
    }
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

/// `wrist plan`'s integrity line: segments per cycle, and one re-check step's cost measured
/// here (median over two full cycles, at least 64 steps).
fn scrub_line(blob: &[u8], seg: usize, period_ms: f64) -> Result<String> {
    use wrist_runtime::integrity::{table_len, Scrubber};
    let mut table = vec![0u32; table_len(blob.len(), seg)];
    let mut s = Scrubber::new(blob, seg, &mut table).map_err(|e| anyhow!("{e}"))?;
    let k = s.segments();
    let mut us = Vec::new();
    for _ in 0..(2 * k).max(64) {
        let t = Instant::now();
        s.tick(std::hint::black_box(blob))
            .map_err(|e| anyhow!("{e}"))?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    us.sort_by(f64::total_cmp);
    let p50 = us[us.len() / 2];
    let max = us[us.len() - 1];
    Ok(format!(
        "integrity re-check: {seg} bytes per control step, the whole blob ({} bytes) every {k} control steps ({:.1} s at {period_ms} ms); {p50:.1} µs per step here (max {max:.1} µs, {:.2} % of the period)",
        s.signed_len(),
        k as f64 * period_ms / 1000.0,
        100.0 * p50 / (period_ms * 1000.0)
    ))
}
