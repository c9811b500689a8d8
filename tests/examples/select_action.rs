//! Deploying a policy with the runtime: load a blob in place, size the arena, and call
//! `select_action` once per control tick, as a device loop would.
//!
//! ```sh
//! cargo run --release -p wrist-tests --example select_action -- policy.blob   # your blob
//! cargo run --release -p wrist-tests --example select_action                  # a tiny untrained one
//! ```
//!
//! With no argument it builds a tiny untrained Push-T-shaped policy (UNet down_dims 8/16,
//! weights from the converter's deterministic generator), so `cargo test` runs this file and
//! checks what it prints is true: a chunk is computed exactly when the action queue is empty,
//! actions are finite, a bad input is refused without changing the policy, and a second run
//! gives the same bits.

use std::error::Error;
use wrist_convert::{wgen, AlignedBytes};
use wrist_runtime::{Observation, Policy};

fn main() -> Result<(), Box<dyn Error>> {
    // 1. The blob: read into memory aligned for in-place reads (on a device: flash, or a
    //    `static` with `include_bytes!` in an aligned wrapper). The runtime borrows it and
    //    never copies a weight.
    // (`cargo test` runs this file with its own flags: only an existing file is a blob path)
    let path = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-') && std::path::Path::new(a).is_file());
    let blob = match path {
        Some(path) => AlignedBytes::read(path.as_ref())?,
        None => tiny_untrained_blob()?,
    };

    // 2. The arena: every activation lives here. Its size is a pure function of the blob's
    //    config (also printed by `wrist inspect`); on a device it is a `static mut [u8; N]`.
    let arena_bytes = Policy::arena_bytes(blob.as_slice())?;
    let mut arena = AlignedBytes::zeroed(arena_bytes);

    let first = run(blob.as_slice(), arena.as_mut_slice(), true)?;
    // Same blob, same seed, a fresh policy in the same arena: the same bits.
    let second = run(blob.as_slice(), arena.as_mut_slice(), false)?;
    assert_eq!(
        first.iter().map(|a| a.to_bits()).collect::<Vec<_>>(),
        second.iter().map(|a| a.to_bits()).collect::<Vec<_>>(),
        "a rerun gave other actions"
    );
    println!("rerun: bit-identical actions");
    Ok(())
}

/// Runs 20 control ticks on synthetic frames; returns every action.
fn run(blob: &[u8], arena: &mut [u8], verbose: bool) -> Result<Vec<f32>, Box<dyn Error>> {
    // 3. The policy: validates the whole blob (checksum, header, every tensor's name, shape
    //    and alignment) and plans the arena; a typed error otherwise, never a panic.
    let mut policy = Policy::new(blob, arena)?;
    let cfg = policy.config().clone();
    let (h, w) = (cfg.image.height as usize, cfg.image.width as usize);
    let per_chunk = cfg.n_action_steps as usize;
    if verbose {
        println!(
            "policy: {}x{} frames, state {}, action {}, {} actions per chunk, {} DDIM steps, arena {} bytes",
            h,
            w,
            cfg.state_dim,
            cfg.action_dim,
            per_chunk,
            policy.header().schedule.steps.len(),
            policy.plan().total_bytes
        );
    }
    // 4. On every environment reset: empty the queues (LeRobot's `reset`), fix the noise seed.
    policy.reset();
    policy.set_seed(7);

    let mut frame = vec![0u8; h * w * 3];
    let mut state = vec![0.0f32; cfg.state_dim as usize];
    let mut action = vec![0.0f32; cfg.action_dim as usize];
    let mut all = Vec::new();
    for tick in 0..20 {
        // a synthetic camera frame and robot state (a bright disc moving across grey)
        let cx = 10.0 + 3.0 * tick as f32;
        for (i, px) in frame.chunks_exact_mut(3).enumerate() {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let d2 = (x - cx).powi(2) + (y - h as f32 / 2.0).powi(2);
            px.fill(if d2 < 64.0 { 230 } else { 180 });
        }
        for (k, s) in state.iter_mut().enumerate() {
            *s = 100.0 + 20.0 * tick as f32 + k as f32;
        }
        let obs = Observation {
            images: &[&frame],
            state: &state,
            env_state: &[],
        };

        if tick == 3 {
            // A frame of the wrong size is refused with a typed error and changes nothing.
            let queued = policy.queued_actions();
            let bad = Observation {
                images: &[&frame[..frame.len() - 3]],
                state: &state,
                env_state: &[],
            };
            let e = policy
                .select_action(&bad, None, &mut action)
                .expect_err("a short frame must be refused");
            assert_eq!(
                policy.queued_actions(),
                queued,
                "a refused input changed the queue"
            );
            if verbose {
                println!("tick {tick:>2}: short frame refused: {e}");
            }
        }

        // 5. One call per control tick: a chunk is denoised only when the action queue is
        //    empty (every `n_action_steps` ticks); otherwise the next queued action is popped.
        let empty_before = policy.queued_actions() == 0;
        let info = policy.select_action(&obs, None, &mut action)?;
        assert_eq!(
            info.chunk_computed, empty_before,
            "chunk iff the queue was empty"
        );
        assert_eq!(
            info.chunk_computed,
            tick % per_chunk == 0,
            "chunk every {per_chunk} ticks"
        );
        assert!(action.iter().all(|a| a.is_finite()), "non-finite action");
        if verbose {
            println!(
                "tick {tick:>2}: action {:?}{}",
                action
                    .iter()
                    .map(|a| (a * 100.0).round() / 100.0)
                    .collect::<Vec<_>>(),
                if info.chunk_computed {
                    format!("  (new chunk, {} frame(s) encoded)", info.frames_encoded)
                } else {
                    String::new()
                }
            );
        }
        all.extend_from_slice(&action);
    }
    Ok(all)
}

/// A tiny untrained policy: a LeRobot-format checkpoint from the deterministic generator
/// (`wrist synth`), converted as `wrist convert` does.
fn tiny_untrained_blob() -> Result<AlignedBytes, Box<dyn Error>> {
    let dir = std::env::temp_dir().join(format!("wrist-example-{}", std::process::id()));
    wgen::synth_pusht_checkpoint(&dir, &[8, 16], 1)?;
    let converted = wrist_convert::convert_dir(&dir, &Default::default());
    std::fs::remove_dir_all(&dir).ok();
    println!("built a tiny UNTRAINED policy (UNet down_dims 8/16): its actions mean nothing");
    Ok(AlignedBytes::from_slice(&converted?.blob))
}
