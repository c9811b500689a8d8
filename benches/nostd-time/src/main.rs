//! `wrist-nostd-time BLOB [RUNS (30)]`: wall time of one DDIM chunk on the runtime compiled
//! without its `std` feature, so the kernel path is the one the build's target features select
//! at compile time (no runtime detection). Run it through `benches/nostd-time/run.sh`, which
//! builds it with explicit `-C target-feature` flags in a target directory of its own.
//!
//! * `chunk`: [`Policy::predict_chunk`], every frame of the window encoded;
//! * `stream_chunk`: `select_action` on reset queues, one new frame (encoded once, its features
//!   reused for the other slots), then the DDIM loop: a streaming loop's chunk.
//!
//! Frames are fixed pseudo-random bytes, the noise a fixed pattern; the runtime's work does not
//! depend on the values. The harness uses std (clock, file reading); the runtime does not.
use std::hint::black_box;
use std::time::Instant;
use wrist_runtime::kernels::path;
use wrist_runtime::{Observation, Policy};

/// `n` zero bytes at a 16-byte aligned start (the blob and the arena need 16-byte alignment),
/// as (storage, offset).
fn aligned(n: usize) -> (Vec<u8>, usize) {
    let v = vec![0u8; n + 16];
    let off = v.as_ptr().align_offset(16);
    (v, off)
}

fn median_max(mut ms: Vec<f64>) -> (f64, f64) {
    ms.sort_by(|a, b| a.total_cmp(b));
    let n = ms.len();
    let med = if n % 2 == 1 {
        ms[n / 2]
    } else {
        0.5 * (ms[n / 2 - 1] + ms[n / 2])
    };
    (med, ms[n - 1])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 2 {
        eprintln!("usage: wrist-nostd-time BLOB [RUNS (30)]");
        std::process::exit(2);
    }
    let runs: usize = args.get(2).map_or(30, |s| s.parse().expect("RUNS"));
    let raw = std::fs::read(&args[1]).unwrap_or_else(|e| {
        eprintln!("reading {}: {e}", args[1]);
        std::process::exit(1)
    });
    let (mut bs, bo) = aligned(raw.len());
    bs[bo..bo + raw.len()].copy_from_slice(&raw);
    drop(raw);
    let blob = &bs[bo..bo + bs.len() - 16];
    let need = Policy::arena_bytes(blob).expect("blob parses");
    let (mut ar, ao) = aligned(need);
    let mut p = Policy::new(blob, &mut ar[ao..ao + need]).expect("policy loads");
    let cfg = p.config().clone();
    let n_obs = cfg.n_obs_steps as usize;
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut byte = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 56) as u8
    };
    let frames: Vec<Vec<u8>> = (0..n_obs)
        .map(|_| (0..cfg.image.frame_bytes()).map(|_| byte()).collect())
        .collect();
    let states: Vec<[f32; 2]> = (0..n_obs)
        .map(|i| [100.0 + 50.0 * i as f32, 300.0])
        .collect();
    let frame_sets: Vec<[&[u8]; 1]> = frames.iter().map(|f| [f.as_slice()]).collect();
    let window: Vec<Observation<'_>> = frame_sets
        .iter()
        .zip(&states)
        .map(|(f, s)| Observation {
            images: f,
            state: s,
            env_state: &[],
        })
        .collect();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| ((i * 7 % 13) as f32 - 6.0) / 4.0)
        .collect();
    let mut chunk = vec![0.0f32; cfg.chunk_len()];
    let mut act = vec![0.0f32; cfg.action_dim as usize];
    let warmup = 3;
    let time = |f: &mut dyn FnMut()| {
        for _ in 0..warmup {
            f();
        }
        let ms: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        median_max(ms)
    };
    let (c_med, c_max) = time(&mut || {
        p.predict_chunk(black_box(&window), &noise, &mut chunk)
            .expect("predict_chunk")
    });
    let (s_med, s_max) = time(&mut || {
        p.reset();
        let info = p
            .select_action(black_box(&window[0]), Some(&noise), &mut act)
            .expect("select_action");
        assert!(info.chunk_computed);
    });
    let dims: Vec<String> = cfg.unet.down_dims.iter().map(|d| d.to_string()).collect();
    println!(
        "{{\"blob\": {:?}, \"runtime_std_feature\": false, \"kernel_path\": \"{:?}\", \"down_dims\": [{}], \"runs\": {runs}, \"warmup\": {warmup}, \"chunk\": {{\"median_ms\": {c_med:.4}, \"max_ms\": {c_max:.4}}}, \"stream_chunk\": {{\"median_ms\": {s_med:.4}, \"max_ms\": {s_max:.4}}}}}",
        args[1],
        path(),
        dims.join(", ")
    );
}
