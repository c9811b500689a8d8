//! `wrist-time`: wall-clock latency of one blob on the host with `std::time::Instant` — the
//! wrist column of the side-by-side comparison (`benches/compare/`).
//!
//! ```text
//! wrist-time --blob B [--runs 100] [--warmup 5] [--threads 1] [--only encoder,unet,chunk,stream]
//! wrist-time --blob B --once [--seed S] [--threads 1]
//! WRIST_KERNEL_PATH=portable|avx2|avx512 wrist-time ...    # force a kernel path (default: the best)
//! ```
//!
//! `--threads N` (default 1: this thread only) calls [`set_threads`] once, before anything is
//! run; the JSON's `threads` is the count it returned (`threads_requested` what was asked), and
//! a count the pool cannot give is an error (exit 2). The kernel thread pool splits the padded
//! convolutions' output panels; results are bit-identical for every count.
//!
//! Measurements (each: `warmup` untimed runs, then `runs` timed ones; JSON on stdout with
//! median / p90 / max / mean in milliseconds and max/median):
//!
//! * `encoder_1_image`: [`Policy::encode_frame`] on one frame (crop → ResNet18 → SpatialSoftmax
//!   → Linear+ReLU).
//! * `encoder_2_images`: `encode_frame` on each of the `n_obs_steps` (2) frames in turn (the
//!   key is `encoder_<n_obs_steps>_images`).
//! * `unet_step`: one [`Policy::unet_step`] (UNet call, no DDIM update) with the last chunk's
//!   global_cond.
//! * `chunk`: [`Policy::predict_chunk`] on `n_obs_steps` new frames: every frame encoded, then the
//!   DDIM loop — what LeRobot and the ONNX Runtime reference compute per chunk.
//! * `stream_chunk`: a chunk with **one** new frame, the others' features taken from the runtime's
//!   per-frame feature cache. It goes through [`Policy::select_action_timed`] after
//!   [`Policy::reset`] with a fresh frame each run: the observation queue is then filled with
//!   copies of that frame, the runtime encodes it once and reuses its features for the other
//!   slots (the same cache that keeps a frame encoded across chunks in the device loop), then
//!   runs the DDIM loop. Work per run: 1 encoder call + the DDIM steps, as a streaming loop that
//!   encodes each frame once. The JSON also carries the runtime's own `StepInfo` split of it
//!   (frames encoded, encoder and chunk microseconds, median over the runs).
//!
//! `--once --seed S` runs exactly one `chunk` (n_obs_steps frames + DDIM) on frames, states and
//! noise derived from S with integer arithmetic only (so the input generation itself costs the
//! same instructions for every seed) and prints a checksum of the chunk. The work is inside the
//! never-inlined function `wrist_time_measured_chunk`, so `valgrind --tool=callgrind
//! --toggle-collect=wrist_time_measured_chunk` counts the chunk alone
//! (`benches/compare/constant_time.sh`).

use std::hint::black_box;
use std::time::Instant;
use wrist_convert::AlignedBytes;
use wrist_runtime::blob::{Blob, DType};
use wrist_runtime::kernels::{path, set_threads};
use wrist_runtime::platform::StdClock;
use wrist_runtime::{Observation, Policy};

struct Args {
    blob: String,
    runs: usize,
    warmup: usize,
    once: bool,
    seed: u64,
    threads: usize,
    only: Vec<String>,
}

const USAGE: &str = "usage: wrist-time --blob B [--runs N (100)] [--warmup W (5)] \
[--threads T (1)] [--only encoder,unet,chunk,stream] | wrist-time --blob B --once [--seed S (1)] \
[--threads T (1)]";

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        blob: String::new(),
        runs: 100,
        warmup: 5,
        once: false,
        seed: 1,
        threads: 1,
        only: ["encoder", "unet", "chunk", "stream"]
            .map(String::from)
            .to_vec(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match k.as_str() {
            "--blob" => a.blob = val("--blob")?,
            "--runs" => a.runs = val("--runs")?.parse().map_err(|e| format!("--runs: {e}"))?,
            "--warmup" => {
                a.warmup = val("--warmup")?
                    .parse()
                    .map_err(|e| format!("--warmup: {e}"))?
            }
            "--seed" => a.seed = val("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--threads" => {
                a.threads = val("--threads")?
                    .parse()
                    .map_err(|e| format!("--threads: {e}"))?
            }
            "--only" => {
                a.only = val("--only")?.split(',').map(String::from).collect();
                for w in &a.only {
                    if !["encoder", "unet", "chunk", "stream"].contains(&w.as_str()) {
                        return Err(format!("--only: unknown measurement {w:?}"));
                    }
                }
            }
            "--once" => a.once = true,
            "-h" | "--help" => return Err(USAGE.into()),
            _ => return Err(format!("unknown argument {k:?}\n{USAGE}")),
        }
    }
    if a.blob.is_empty() {
        return Err(format!("--blob is required\n{USAGE}"));
    }
    if a.runs == 0 {
        return Err("--runs must be at least 1".into());
    }
    if a.threads == 0 {
        return Err("--threads must be at least 1".into());
    }
    Ok(a)
}

/// splitmix64: integer-only, the same instruction count for every state.
struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1) from 24 bits.
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }
    /// Approximately standard normal: Irwin–Hall, the sum of 12 uniforms minus 6 (no branches,
    /// no libm).
    fn normal(&mut self) -> f32 {
        let mut s = 0.0f32;
        for _ in 0..12 {
            s += self.unit();
        }
        s - 6.0
    }
}

/// Inputs of one chunk: `n_obs_steps` frames, states and the initial noise.
struct Inputs {
    /// Per observation step, one frame per camera.
    frames: Vec<Vec<Vec<u8>>>,
    states: Vec<[f32; 2]>,
    noise: Vec<f32>,
}

fn make_inputs(p: &Policy<'_>, seed: u64) -> Inputs {
    let cfg = p.config();
    let mut r = SplitMix(seed.wrapping_mul(0xD134_2543_DE82_EF95) ^ 0x5DEE_CE66);
    let n_obs = cfg.n_obs_steps as usize;
    let frames = (0..n_obs)
        .map(|_| {
            (0..cfg.n_cameras)
                .map(|_| {
                    (0..cfg.image.frame_bytes())
                        .map(|_| (r.next() >> 56) as u8)
                        .collect()
                })
                .collect()
        })
        .collect();
    // Push-T agent positions lie in [0, 512).
    let states = (0..n_obs)
        .map(|_| [20.0 + 480.0 * r.unit(), 20.0 + 480.0 * r.unit()])
        .collect();
    let noise = (0..cfg.chunk_len()).map(|_| r.normal()).collect();
    Inputs {
        frames,
        states,
        noise,
    }
}

/// Per observation step, its camera frames as slices.
fn frame_sets(inp: &Inputs) -> Vec<Vec<&[u8]>> {
    inp.frames
        .iter()
        .map(|cams| cams.iter().map(Vec::as_slice).collect())
        .collect()
}

fn window<'i>(sets: &'i [Vec<&'i [u8]>], inp: &'i Inputs) -> Vec<Observation<'i>> {
    sets.iter()
        .zip(&inp.states)
        .map(|(f, s)| Observation {
            images: f,
            state: s,
            env_state: &[],
        })
        .collect()
}

/// One chunk on `window`; the function callgrind's `--toggle-collect` names.
#[inline(never)]
#[no_mangle]
pub fn wrist_time_measured_chunk(
    p: &mut Policy<'_>,
    window: &[Observation<'_>],
    noise: &[f32],
    chunk: &mut [f32],
) {
    p.predict_chunk(window, noise, chunk)
        .expect("predict_chunk");
}

struct Stats {
    median: f64,
    p90: f64,
    max: f64,
    min: f64,
    mean: f64,
}

fn stats(mut ms: Vec<f64>) -> Stats {
    ms.sort_by(|a, b| a.total_cmp(b));
    let n = ms.len();
    let q = |f: f64| ms[((f * (n - 1) as f64).round() as usize).min(n - 1)];
    let median = if n % 2 == 1 {
        ms[n / 2]
    } else {
        0.5 * (ms[n / 2 - 1] + ms[n / 2])
    };
    Stats {
        median,
        p90: q(0.9),
        max: ms[n - 1],
        min: ms[0],
        mean: ms.iter().sum::<f64>() / n as f64,
    }
}

fn stats_json(s: &Stats, runs: usize) -> String {
    format!(
        "{{\"runs\": {runs}, \"median_ms\": {:.4}, \"p90_ms\": {:.4}, \"max_ms\": {:.4}, \"min_ms\": {:.4}, \"mean_ms\": {:.4}, \"max_over_median\": {:.4}}}",
        s.median,
        s.p90,
        s.max,
        s.min,
        s.mean,
        s.max / s.median
    )
}

/// Times `f` `runs` times after `warmup` untimed calls; milliseconds per call.
fn time(warmup: usize, runs: usize, mut f: impl FnMut(usize)) -> Vec<f64> {
    for i in 0..warmup {
        f(i);
    }
    (0..runs)
        .map(|i| {
            let t = Instant::now();
            f(warmup + i);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

fn weights_label(blob: &[u8]) -> String {
    let b = Blob::parse(blob).expect("blob parses");
    let (mut f32n, mut f16n, mut i8n) = (0u64, 0u64, 0u64);
    for e in b.tensors() {
        let e = e.expect("tensor entry");
        let n = e
            .shape
            .iter()
            .filter(|&&d| d != 0)
            .map(|&d| d as u64)
            .product::<u64>();
        match e.dtype {
            DType::F32 => f32n += n,
            DType::F16 => f16n += n,
            DType::I8 => i8n += n,
        }
    }
    format!("{{\"f32_elements\": {f32n}, \"f16_elements\": {f16n}, \"i8_elements\": {i8n}}}")
}

fn main() {
    let a = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    wrist_benches::kernel_path_from_env();
    // Once, before anything runs: the pool (for more than 1) starts its workers here.
    let threads = set_threads(a.threads);
    if threads != a.threads {
        eprintln!(
            "--threads {}: the kernel thread pool gives at most {threads}",
            a.threads
        );
        std::process::exit(2);
    }
    let blob = AlignedBytes::read(std::path::Path::new(&a.blob)).unwrap_or_else(|e| {
        eprintln!("reading {}: {e}", a.blob);
        std::process::exit(1)
    });
    let need = Policy::arena_bytes(blob.as_slice()).expect("blob parses");
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).expect("policy loads");
    let cfg = p.config().clone();
    let n = cfg.chunk_len();
    let mut chunk = vec![0.0f32; n];

    if a.once {
        let inp = make_inputs(&p, a.seed);
        let sets = frame_sets(&inp);
        let w = window(&sets, &inp);
        wrist_time_measured_chunk(&mut p, &w, &inp.noise, &mut chunk);
        let sum: f64 = chunk.iter().map(|&v| v as f64).sum();
        let bits = chunk.iter().fold(0u64, |h, v| {
            (h ^ v.to_bits() as u64).wrapping_mul(0x100_0000_01B3)
        });
        println!(
            "{{\"seed\": {}, \"threads\": {threads}, \"chunk_sum\": {sum:.9}, \"chunk_fnv\": \"{bits:016x}\", \"chunk_first\": [{:.7}, {:.7}]}}",
            a.seed, chunk[0], chunk[1]
        );
        return;
    }

    // Inputs for the timed runs: a few seeds cycled, so no run sees the previous run's frame.
    let inputs: Vec<Inputs> = (0..4).map(|s| make_inputs(&p, 1000 + s)).collect();
    let sets: Vec<Vec<Vec<&[u8]>>> = inputs.iter().map(frame_sets).collect();
    let windows: Vec<Vec<Observation<'_>>> = inputs
        .iter()
        .zip(&sets)
        .map(|(i, s)| window(s, i))
        .collect();
    let mut out = Vec::new();
    let want = |w: &str| a.only.iter().any(|x| x == w);
    // global_cond for unet_step comes from the last chunk
    wrist_time_measured_chunk(&mut p, &windows[0], &inputs[0].noise, &mut chunk);

    if want("encoder") {
        let mut feat = vec![0.0f32; cfg.feature_dim()];
        let ms = time(a.warmup, a.runs, |i| {
            p.encode_frame(black_box(&inputs[i % 4].frames[0][0]), &mut feat)
                .expect("encode_frame")
        });
        out.push(format!(
            "\"encoder_1_image\": {}",
            stats_json(&stats(ms), a.runs)
        ));
        let ms = time(a.warmup, a.runs, |i| {
            for cams in &inputs[i % 4].frames {
                for (c, f) in cams.iter().enumerate() {
                    p.encode_camera_frame(c, black_box(f), &mut feat)
                        .expect("encode_frame")
                }
            }
        });
        out.push(format!(
            "\"encoder_{}_images\": {}",
            cfg.n_obs_steps,
            stats_json(&stats(ms), a.runs)
        ));
    }
    if want("unet") {
        let mut o = vec![0.0f32; n];
        let ms = time(a.warmup, a.runs, |i| {
            p.unet_step(0, black_box(&inputs[i % 4].noise), &mut o)
                .expect("unet_step")
        });
        out.push(format!("\"unet_step\": {}", stats_json(&stats(ms), a.runs)));
    }
    if want("chunk") {
        let ms = time(a.warmup, a.runs, |i| {
            let k = i % 4;
            wrist_time_measured_chunk(&mut p, &windows[k], &inputs[k].noise, &mut chunk)
        });
        out.push(format!("\"chunk\": {}", stats_json(&stats(ms), a.runs)));
    }
    if want("stream") {
        let clock = StdClock::default();
        let mut act = vec![0.0f32; cfg.action_dim as usize];
        let (mut enc_us, mut chunk_us, mut n_enc) = (Vec::new(), Vec::new(), Vec::new());
        let ms = time(a.warmup, a.runs, |i| {
            let k = i % 4;
            p.reset();
            let info = p
                .select_action_timed(&windows[k][0], Some(&inputs[k].noise), &mut act, &clock)
                .expect("select_action");
            assert!(info.chunk_computed);
            n_enc.push(info.frames_encoded);
            enc_us.push(info.encode_us.iter().sum::<u32>() as f64 / 1e3);
            chunk_us.push(info.chunk_us as f64 / 1e3);
        });
        let w = a.warmup;
        let frames = n_enc[w..].iter().copied().max().unwrap_or(0);
        out.push(format!(
            "\"stream_chunk\": {}, \"stream_chunk_info\": {{\"frames_encoded_per_chunk\": {frames}, \"encoder_median_ms\": {:.4}, \"chunk_median_ms_runtime_clock\": {:.4}}}",
            stats_json(&stats(ms), a.runs),
            stats(enc_us[w..].to_vec()).median,
            stats(chunk_us[w..].to_vec()).median
        ));
    }
    let dims: Vec<String> = cfg.unet.down_dims.iter().map(|d| d.to_string()).collect();
    println!(
        "{{\"blob\": {:?}, \"kernel_path\": \"{:?}\", \"threads\": {threads}, \"threads_requested\": {}, \"blob_bytes\": {}, \"arena_bytes\": {need}, \"down_dims\": [{}], \"ddim_steps\": {}, \"n_obs_steps\": {}, \"weights\": {}, \"warmup\": {}, {}}}",
        a.blob,
        path(),
        a.threads,
        blob.as_slice().len(),
        dims.join(", "),
        p.header().schedule.steps.len(),
        cfg.n_obs_steps,
        weights_label(blob.as_slice()),
        a.warmup,
        out.join(", ")
    );
}
