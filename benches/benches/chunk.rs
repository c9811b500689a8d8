//! Latency of one chunk (n_obs_steps new frames per camera encoded + the DDIM loop), one encoder
//! call and one UNet step, for the small (64,128,256) and the full Push-T (512,1024,2048) configs
//! and the `arm-6dof` golden case (LeRobot's default config for a two-camera 6-DoF arm), each
//! with f32, f16 and i8 weights (groups `<config>/<weights>`), with untrained weights from the
//! deterministic generator (latency does not depend on the values).
//!
//! `cargo bench -p wrist-benches --bench chunk` (set `WRIST_BENCH_SKIP_FULL=1` to skip the
//! 1 GB full-size policies, `WRIST_BENCH_CONFIGS=small,pusht,arm` to pick configs; `WRIST_KERNEL_PATH=portable|avx2|avx512` forces a kernel path, default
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
    bench_weight_types(c, name, &tmp, dims);
    let _ = std::fs::remove_dir_all(&tmp);
}

/// Converts the checkpoint folder `dir` for each weight type with DDIM 10 steps and benches each
/// blob in turn (one blob in memory at a time).
fn bench_weight_types(c: &mut Criterion, name: &str, dir: &std::path::Path, dims: &[usize]) {
    for (weights, wname) in WEIGHTS {
        let conv = convert_dir(
            dir,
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
}

/// A golden fixture case's checkpoint (weights regenerated from its skeleton and seed, as the
/// golden tests do), converted with DDIM 10 steps for each weight type. `arm-6dof` is LeRobot's
/// default diffusion config for a two-camera 6-DoF arm (480×640 frames resized to 240×320,
/// BatchNorm, horizon 64, 32 action steps).
fn bench_fixture(c: &mut Criterion, name: &str, case: &str) {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/policy")
        .join(case);
    let meta = std::fs::read_to_string(src.join("meta.json")).expect("fixture meta.json");
    // "seed": N at the top level of meta.json
    let seed: u64 = meta
        .lines()
        .find_map(|l| l.trim().strip_prefix("\"seed\": "))
        .and_then(|v| v.trim_end_matches(',').parse().ok())
        .expect("meta.json seed");
    let tmp = std::env::temp_dir().join(format!("wrist-bench-{name}"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    for e in std::fs::read_dir(src.join("pretrained_model")).unwrap() {
        let e = e.unwrap();
        let n = e.file_name();
        if n != "model.skeleton" && n != "model.safetensors.sha256" {
            std::fs::copy(e.path(), tmp.join(&n)).unwrap();
        }
    }
    let skel = std::fs::read(src.join("pretrained_model/model.skeleton")).unwrap();
    std::fs::write(
        tmp.join("model.safetensors"),
        wgen::materialize(&skel, seed).expect("materialize"),
    )
    .unwrap();
    bench_weight_types(c, name, &tmp, &[512]);
    let _ = std::fs::remove_dir_all(&tmp);
}

fn bench_blob(c: &mut Criterion, name: &str, dims: &[usize], blob: &AlignedBytes) {
    let need = Policy::arena_bytes(blob.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let cams = cfg.n_cameras as usize;
    let sd = cfg.state_dim as usize;
    // two observation steps, one frame per camera each (distinct bytes per camera and step)
    let frames: Vec<Vec<u8>> = (0..2 * cams)
        .map(|f| {
            (0..cfg.image.frame_bytes())
                .map(|i| (i * (7 + 6 * f) % 251) as u8)
                .collect()
        })
        .collect();
    let f0 = &frames[0];
    let states: Vec<Vec<f32>> = (0..2)
        .map(|t| {
            (0..sd)
                .map(|j| 100.0 + 10.0 * t as f32 + j as f32)
                .collect()
        })
        .collect();
    let imgs: Vec<Vec<&[u8]>> = (0..2)
        .map(|t| (0..cams).map(|k| frames[t * cams + k].as_slice()).collect())
        .collect();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| ((i as f32) * 0.37).sin())
        .collect();
    let mut chunk = vec![0.0f32; cfg.chunk_len()];
    let window = [
        Observation {
            images: &imgs[0],
            state: &states[0],
            env_state: &[],
        },
        Observation {
            images: &imgs[1],
            state: &states[1],
            env_state: &[],
        },
    ];
    let mut g = c.benchmark_group(name);
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(if dims[0] >= 512 { 60 } else { 10 }));
    g.bench_function(format!("chunk_ddim10_2_obs_steps_{cams}_cameras"), |b| {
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
        b.iter(|| p.encode_frame(black_box(f0), &mut feat).unwrap())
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
    let full = std::env::var_os("WRIST_BENCH_SKIP_FULL").is_none();
    let only = std::env::var("WRIST_BENCH_CONFIGS").ok();
    let want = |n: &str| only.as_deref().is_none_or(|o| o.split(',').any(|x| x == n));
    if want("small") {
        bench_config(c, "small_64_128_256", &[64, 128, 256]);
    }
    if full && want("pusht") {
        bench_config(c, "pusht_512_1024_2048", &[512, 1024, 2048]);
    }
    if full && want("arm") {
        bench_fixture(c, "arm_6dof", "arm-6dof");
    }
}

criterion_group!(chunk, benches);
criterion_main!(chunk);
