//! Latency of one chunk (n_obs_steps new frames encoded + the DDIM loop), one encoder call and
//! one UNet step, for the small (64,128,256) and the full Push-T (512,1024,2048) configs, each
//! with f32, f16 and i8 weights (groups `<config>/<weights>`), with untrained weights from the
//! deterministic generator (latency does not depend on the values).
//!
//! `cargo bench -p wrist-benches --bench chunk` (set `WRIST_BENCH_SKIP_FULL=1` to skip the
//! 1 GB full-size policy; `WRIST_KERNEL_PATH=portable|avx2|avx512` forces a kernel path, default
//! the best this machine has).

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::time::Duration;
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, wgen, AlignedBytes, ConvertOptions};
use wrist_runtime::{Observation, Policy};

const WEIGHTS: [(WeightType, &str); 3] = [
    (WeightType::F32, "f32"),
    (WeightType::F16, "f16"),
    (WeightType::I8, "i8"),
];

/// Synthesises the checkpoint once and benches each weight type's blob in turn (one blob in
/// memory at a time).
fn bench_config(c: &mut Criterion, name: &str, dims: &[usize]) {
    let tmp = std::env::temp_dir().join(format!("wrist-bench-{name}"));
    wgen::synth_pusht_checkpoint(&tmp, dims, 1).expect("synthesise");
    for (weights, wname) in WEIGHTS {
        let conv = convert_dir(
            &tmp,
            &ConvertOptions {
                ddim_steps: Some(10),
                weights,
                ..Default::default()
            },
        )
        .expect("convert");
        let blob = AlignedBytes::from_slice(&conv.blob);
        drop(conv);
        bench_blob(c, &format!("{name}/{wname}"), dims, &blob);
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

fn bench_blob(c: &mut Criterion, name: &str, dims: &[usize], blob: &AlignedBytes) {
    let need = Policy::arena_bytes(blob.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let f0: Vec<u8> = (0..cfg.image.frame_bytes())
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let f1: Vec<u8> = (0..cfg.image.frame_bytes())
        .map(|i| (i * 13 % 241) as u8)
        .collect();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| ((i as f32) * 0.37).sin())
        .collect();
    let mut chunk = vec![0.0f32; cfg.chunk_len()];
    let window = [
        Observation {
            images: &[&f0],
            state: &[100.0, 200.0],
            env_state: &[],
        },
        Observation {
            images: &[&f1],
            state: &[110.0, 210.0],
            env_state: &[],
        },
    ];
    let mut g = c.benchmark_group(name);
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(if dims[0] >= 512 { 60 } else { 10 }));
    g.bench_function("chunk_ddim10_2_images", |b| {
        b.iter(|| {
            p.predict_chunk(black_box(&window), black_box(&noise), &mut chunk)
                .unwrap()
        })
    });
    let mut out = vec![0.0f32; cfg.chunk_len()];
    g.bench_function("unet_step", |b| {
        b.iter(|| p.unet_step(0, black_box(&noise), &mut out).unwrap())
    });
    let mut feat = vec![0.0f32; cfg.feature_dim()];
    g.bench_function("encoder_1_image", |b| {
        b.iter(|| p.encode_frame(black_box(&f0), &mut feat).unwrap())
    });
    g.finish();
    println!(
        "{name}: arena {need} bytes, blob {} bytes",
        blob.as_slice().len()
    );
}

fn benches(c: &mut Criterion) {
    use wrist_runtime::kernels::path;
    wrist_benches::kernel_path_from_env();
    println!("kernel path: {:?}", path());
    bench_config(c, "small_64_128_256", &[64, 128, 256]);
    if std::env::var_os("WRIST_BENCH_SKIP_FULL").is_none() {
        bench_config(c, "pusht_512_1024_2048", &[512, 1024, 2048]);
    }
}

criterion_group!(chunk, benches);
criterion_main!(chunk);
