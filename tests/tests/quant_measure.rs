//! A measurement harness, not a test: the action, chunk and feature errors of f16/i8 blobs
//! against the f32 path and against LeRobot's reference, on golden cases, for chosen per-stage
//! overrides.
//!
//! `CASES=pusht-small,no-crop W=i8 SETS=';f32:unet.final_conv.;f16:cond_encoder' \
//!   cargo test --release -p wrist-tests --test quant_measure -- --ignored --nocapture`
//!
//! SETS: ';'-separated override sets; each set is '/'-separated `f32:<patterns>` or
//! `f16:<patterns>` items with ','-separated name substrings, or `min:N` (i8 only for weights of
//! at least N elements); the empty set is all-quantised.
//! CASES defaults to every golden case but pusht-full. CAL=1 rounds i8 weights with the
//! calibration frames (tests/fixtures/calib/pusht-traj64.safetensors).
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, rollout, verify, AlignedBytes, ConvertOptions};
use wrist_tests::{expected, materialize, max_abs_diff};

fn parse_set(s: &str) -> (Vec<String>, Vec<String>, usize) {
    let (mut k32, mut k16, mut min) = (Vec::new(), Vec::new(), 0);
    for item in s.split('/').filter(|x| !x.is_empty()) {
        let (kind, pats) = item.split_once(':').expect("f32:... or f16:... or min:N");
        if kind == "min" {
            min = pats.parse().expect("min:<elements>");
            continue;
        }
        let pats = pats.split(',').filter(|x| !x.is_empty()).map(String::from);
        match kind {
            "f32" => k32.extend(pats),
            "f16" => k16.extend(pats),
            _ => panic!("unknown override kind {kind}"),
        }
    }
    (k32, k16, min)
}

#[test]
#[ignore]
fn measure() {
    let cases: Vec<String> = match std::env::var("CASES") {
        Ok(c) if !c.is_empty() => c.split(',').map(String::from).collect(),
        _ => wrist_tests::SMALL_GOLDEN_CASES
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let w = if std::env::var("W").as_deref() == Ok("f16") {
        WeightType::F16
    } else {
        WeightType::I8
    };
    let sets: Vec<String> = std::env::var("SETS")
        .unwrap_or_default()
        .split(';')
        .map(String::from)
        .collect();
    // CAL=1: i8 weights rounded with the calibration frames (`--calibrate`)
    let calibrate =
        (std::env::var("CAL").as_deref() == Ok("1")).then(wrist_tests::calibration_frames);
    for case in &cases {
        let c = materialize(case).unwrap();
        let io = rollout::read_inputs(&c.io_path()).unwrap();
        let reference = expected(&c.io_path()).unwrap();
        let conv = |w, k32: Vec<String>, k16: Vec<String>, min: usize| {
            convert_dir(
                &c.model_dir(),
                &ConvertOptions {
                    ddim_steps: io.ddim_steps,
                    weights: w,
                    keep_f32: k32,
                    keep_f16: k16,
                    i8_min_elements: min,
                    calibrate: calibrate.clone(),
                    winograd: None,
                },
            )
            .unwrap()
            .blob
        };
        let f = conv(WeightType::F32, vec![], vec![], 0);
        for set in &sets {
            let (k32, k16, min) = parse_set(set);
            let q = conv(w, k32, k16, min);
            let v = verify::verify(&q, &f, &io).unwrap();
            let a = AlignedBytes::from_slice(&q);
            let mut arena =
                AlignedBytes::zeroed(wrist_runtime::Policy::arena_bytes(a.as_slice()).unwrap());
            let mut p = wrist_runtime::Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
            let out = rollout::run(&mut p, &io).unwrap();
            let vs_ref = max_abs_diff(&out.action, &reference.action);
            println!(
                "{case:16} {w:?} [{set}]{}: SQNR min/mean {:.1}/{:.1} dB, features {:.2e} global_cond {:.2e} chunk {:.2e} action vs f32 {:.3} px, vs LeRobot {:.3} px, size {:.1}%",
                if calibrate.is_some() && w == WeightType::I8 { " calibrated" } else { "" },
                v.sqnr_summary().0,
                v.sqnr_summary().1,
                v.features,
                v.global_cond,
                v.chunk,
                v.action_px,
                vs_ref,
                100.0 * v.bytes.0 as f64 / v.bytes.1 as f64
            );
        }
    }
}
