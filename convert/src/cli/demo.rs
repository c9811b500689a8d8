//! `wrist demo` (also what `wrist` with no subcommand runs): an untrained Push-T policy through
//! `select_action` on synthetic frames.

use anyhow::Result;
use std::time::Instant;
use wrist_convert::{convert_dir, wgen, AlignedBytes, ConvertOptions};
use wrist_runtime::{Observation, Policy};

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Steps to run.
    #[arg(long, default_value_t = 16)]
    pub steps: usize,
    /// UNet down_dims of the generated policy.
    #[arg(long, value_delimiter = ',', default_value = "64,128,256")]
    pub down_dims: Vec<usize>,
    /// Weight generator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(args: DemoArgs) -> Result<()> {
    let DemoArgs {
        steps,
        down_dims,
        seed,
    } = args;
    demo(steps, &down_dims, seed)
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
