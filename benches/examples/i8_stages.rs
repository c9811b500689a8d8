//! The policy's stages with f32, i8 and (optionally) f16 weights in one process, the calls taken
//! in rounds (one call of each configuration in turn), so that a slow stretch of a shared machine
//! falls on all of them alike: f32 weights; f16 weights (with a third blob); i8 weights times f32
//! activations (the integer tiles off); i8 weights on the integer tiles where this path has them
//! ([`i8_integer`]). Prints the fastest and the median call of each stage, in ms: one encoder
//! call (one frame), one UNet call, and a whole chunk (`n_obs_steps` frames and the DDIM loop);
//! then each quantised configuration's fastest call against f32's (f32 ÷ it: at least 1 where it
//! is at most as slow as f32).
//!
//! ```sh
//! target/release/wrist synth -o small --down-dims 64,128,256
//! target/release/wrist convert small -o small-f32.blob --ddim-steps 10 --weights f32
//! target/release/wrist convert small -o small-i8.blob --ddim-steps 10 --weights i8
//! target/release/wrist convert small -o small-f16.blob --ddim-steps 10 --weights f16
//! RUNS=30 WRIST_KERNEL_PATH=avx2 cargo run --release -p wrist-benches --example i8_stages -- small-f32.blob small-i8.blob small-f16.blob
//! ```
use std::time::Instant;
use wrist_convert::AlignedBytes;
use wrist_runtime::kernels::{i8_integer, path, set_i8_integer};
use wrist_runtime::policy::{Observation, Policy};

fn main() {
    wrist_benches::kernel_path_from_env();
    let runs: usize = std::env::var("RUNS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(30);
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (f32_blob, i8_blob, f16_blob) = match &args[..] {
        [a, b] => (a, b, None),
        [a, b, c] => (a, b, Some(c)),
        _ => {
            eprintln!("usage: i8_stages F32_BLOB I8_BLOB [F16_BLOB]");
            std::process::exit(2);
        }
    };
    let load = |p: &str| AlignedBytes::read(std::path::Path::new(p)).expect("blob reads");
    let (bf, bq) = (load(f32_blob), load(i8_blob));
    let bh = f16_blob.map(|p| load(p));
    let arena = |b: &AlignedBytes| {
        AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).expect("blob parses"))
    };
    let (mut af, mut aq) = (arena(&bf), arena(&bq));
    let mut ah = bh.as_ref().map(arena);
    let mut pf = Policy::new(bf.as_slice(), af.as_mut_slice()).expect("f32 policy loads");
    let mut pq = Policy::new(bq.as_slice(), aq.as_mut_slice()).expect("i8 policy loads");
    let mut ph = bh
        .as_ref()
        .zip(ah.as_mut())
        .map(|(b, a)| Policy::new(b.as_slice(), a.as_mut_slice()).expect("f16 policy loads"));
    let cfg = pf.config().clone();
    let frame: Vec<u8> = (0..cfg.image.frame_bytes())
        .map(|i| ((i * 7) % 251) as u8)
        .collect();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let (mut feat, mut out) = (vec![0.0; cfg.feature_dim()], vec![0.0; cfg.chunk_len()]);
    let state = [100.0f32, 200.0];
    let images = [frame.as_slice()];
    let obs: Vec<Observation<'_>> = (0..cfg.n_obs_steps)
        .map(|_| Observation {
            images: &images,
            state: &state,
            env_state: &[],
        })
        .collect();
    let integer = i8_integer();
    // (configuration, stage) → call times, s
    let names = ["f32", "f16", "i8 f32-act", "i8 integer"];
    let mut t = vec![[Vec::new(), Vec::new(), Vec::new()]; 4];
    for round in 0..runs + 3 {
        for (c, times) in t.iter_mut().enumerate() {
            if (c == 1 && ph.is_none()) || (c == 3 && !integer) {
                continue;
            }
            set_i8_integer(c == 3);
            let p = match c {
                0 => &mut pf,
                1 => ph.as_mut().expect("an f16 policy"),
                _ => &mut pq,
            };
            let t0 = Instant::now();
            p.encode_frame(&frame, &mut feat).expect("encoder");
            let t1 = Instant::now();
            p.unet_step(0, &noise, &mut out).expect("unet");
            let t2 = Instant::now();
            p.predict_chunk(&obs, &noise, &mut out).expect("chunk");
            let t3 = Instant::now();
            if round >= 3 {
                times[0].push((t1 - t0).as_secs_f64());
                times[1].push((t2 - t1).as_secs_f64());
                times[2].push((t3 - t2).as_secs_f64());
            }
        }
    }
    println!(
        "kernel path {:?}; integer tiles: {integer}; {runs} rounds; ms fastest / median",
        path()
    );
    println!("| weights | encoder, 1 frame | UNet step | chunk |");
    println!("|---|---|---|---|");
    for v in t.iter_mut().flatten() {
        v.sort_by(f64::total_cmp);
    }
    for (c, times) in t.iter().enumerate() {
        if times[0].is_empty() {
            continue;
        }
        let cells: Vec<String> = times
            .iter()
            .map(|v| format!("{:.2} / {:.2}", v[0] * 1e3, v[v.len() / 2] * 1e3))
            .collect();
        println!("| {} | {} |", names[c], cells.join(" | "));
    }
    println!("\nf32 ÷ quantised, fastest calls (≥ 1: at most as slow as f32)");
    println!("| weights | encoder, 1 frame | UNet step | chunk |");
    println!("|---|---|---|---|");
    for (c, times) in t.iter().enumerate().skip(1) {
        if times[0].is_empty() {
            continue;
        }
        let cells: Vec<String> = (0..3)
            .map(|k| format!("{:.2}", t[0][k][0] / times[k][0]))
            .collect();
        println!("| {} | {} |", names[c], cells.join(" | "));
    }
}
