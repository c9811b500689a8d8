//! Quantised blobs (f16, i8 per-output-channel weights): the kernels that widen f16/i8 weights
//! in registers compute what the f32 kernels compute on the dequantised weights, the blob sizes
//! (all-i8 ≤ 26 %, all-f16 ≤ 51 % of f32, padding included), and the layout (scales follow i8
//! weights; biases, norms and tables stay f32).
//!
//! Fidelity against LeRobot's reference on every small golden case: the f16 preset within
//! 0.5 px, calibrated all-i8 (`--calibrate`) within 5 px; the plain-rounding i8 mix is kept as a
//! second measured setting. pusht-full is measured by `quant_measure` (docs/quantisation.md), not here.

use wrist_convert::quant::WeightType;
use wrist_convert::verify::{dequantise_blob, weight_type};
use wrist_convert::{convert_dir, AlignedBytes, ConvertOptions};
use wrist_runtime::blob::{Blob, DType};
use wrist_runtime::{Observation, Policy};
use wrist_tests::materialize;

fn conv_winograd(dir: &std::path::Path, w: WeightType, winograd: Option<u8>) -> Vec<u8> {
    convert_dir(
        dir,
        &ConvertOptions {
            ddim_steps: Some(10),
            weights: w,
            winograd,
            ..Default::default()
        },
    )
    .unwrap()
    .blob
}

/// Encoder features, one UNet call, and a whole chunk, on fixed inputs.
fn outputs(blob: &[u8]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let a = AlignedBytes::from_slice(blob);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let frame: Vec<u8> = (0..cfg.image.frame_bytes())
        .map(|i| ((i * 7) % 251) as u8)
        .collect();
    let mut feat = vec![0.0; cfg.feature_dim()];
    p.encode_frame(&frame, &mut feat).unwrap();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let mut chunk = vec![0.0; cfg.chunk_len()];
    let w = [
        Observation {
            images: &[&frame],
            state: &[100.0, 200.0],
            env_state: &[],
        },
        Observation {
            images: &[&frame],
            state: &[110.0, 190.0],
            env_state: &[],
        },
    ];
    p.predict_chunk(&w, &noise, &mut chunk).unwrap();
    let mut eps = vec![0.0; cfg.chunk_len()];
    p.unet_step(0, &noise, &mut eps).unwrap();
    (feat, eps, chunk)
}

fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    let scale = b
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs() as f64))
        .max(1e-6);
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max)
        / scale
}

#[test]
fn quantised_kernels_equal_dequantised_f32_and_sizes() {
    let c = materialize("pusht-small").unwrap();
    // Without Winograd weights (`--winograd none`) every layer weight has the blob's type and
    // the sizes are the quantisation's; with the default ones (layers 1 and 2: f32 in an f16
    // blob, f16 in an i8 blob, 4× the elements of the direct weights) only the kernels'
    // equivalence is checked.
    for winograd in [Some(0), None] {
        let f32b = conv_winograd(&c.model_dir(), WeightType::F32, winograd);
        for (w, max_ratio) in [(WeightType::F16, 0.51), (WeightType::I8, 0.26)] {
            let q = conv_winograd(&c.model_dir(), w, winograd);
            let a = AlignedBytes::from_slice(&q);
            let parsed = Blob::parse(a.as_slice()).unwrap();
            if winograd == Some(0) {
                let ratio = q.len() as f64 / f32b.len() as f64;
                assert!(ratio <= max_ratio, "{w:?}: {ratio}");
                assert_eq!(weight_type(&parsed), w);
            }
            // layout: every i8 weight is followed by its f32 scales; biases stay f32
            let entries: Vec<_> = parsed.tensors().map(|e| e.unwrap()).collect();
            for (i, e) in entries.iter().enumerate() {
                if e.dtype == DType::I8 {
                    assert_eq!(entries[i + 1].name, format!("{}.scale", e.name));
                    assert_eq!(entries[i + 1].dtype, DType::F32);
                }
                if e.name.ends_with(".bias") || e.name == "unet.step_embedding" {
                    assert_eq!(e.dtype, DType::F32, "{}", e.name);
                }
            }
            // The f32-activation kernels: the same values as the dequantised f32 blob, in a
            // different summation order (scale applied after the dot product): the differences
            // are rounding-level in one call; the chunk (10 chained calls) stays close.
            let integer = wrist_runtime::kernels::set_i8_integer(false);
            let (fq, eq, cq) = outputs(&q);
            wrist_runtime::kernels::set_i8_integer(integer);
            let (fd, ed, cd) = outputs(&dequantise_blob(&q).unwrap());
            assert!(
                rel_err(&fq, &fd) < 1e-5,
                "{w:?} features {}",
                rel_err(&fq, &fd)
            );
            assert!(
                rel_err(&eq, &ed) < 1e-5,
                "{w:?} unet step {}",
                rel_err(&eq, &ed)
            );
            assert!(
                rel_err(&cq, &cd) < 1e-3,
                "{w:?} chunk {}",
                rel_err(&cq, &cd)
            );
            // The integer i8 tiles (where this CPU's path has them) also round each conv's
            // input to 16 bits (max |x| ↦ 32767), about 1.5e-5 of its largest value per layer.
            // Measured on pusht-small, AMD EPYC Zen 4, 2026-12-21, against the dequantised blob
            // (without and with Winograd weights), the same on the AVX-512 path and with the AVX2
            // path forced: features 6.5e-5 and 7.0e-5, UNet step 7.1e-5 and 1.4e-4, chunk
            // 2.2e-4 and 2.5e-4. The bounds allow about 3× the largest (the chunk's is the
            // f32-activation kernels' own). The path is not forced here:
            // the other tests of this binary run at the same time, and the calibrated
            // conversions' determinism check needs one path throughout.
            if w == WeightType::I8 && wrist_runtime::kernels::i8_integer() {
                let p = wrist_runtime::kernels::path();
                let (fi, ei, ci) = outputs(&q);
                let (df, de, dc) = (rel_err(&fi, &fd), rel_err(&ei, &ed), rel_err(&ci, &cd));
                println!(
                    "integer i8 tiles on {p:?}: features {df:.2e}, unet step {de:.2e}, chunk {dc:.2e}"
                );
                assert!(df < 2e-4, "{p:?}: integer features {df}");
                assert!(de < 4e-4, "{p:?}: integer unet step {de}");
                assert!(dc < 1e-3, "{p:?}: integer chunk {dc}");
            }
            // and the quantised path differs from f32 by far more than that: the weights really are quantised
            let (ff, _, _) = outputs(&f32b);
            assert!(rel_err(&fq, &ff) > 1e-5, "{w:?}");
        }
    }
}

#[test]
fn stage_overrides_choose_each_weights_type() {
    let c = materialize("two-level").unwrap();
    let q = convert_dir(
        &c.model_dir(),
        &ConvertOptions {
            ddim_steps: Some(10),
            weights: WeightType::I8,
            keep_f32: vec!["unet.final_conv.".into(), "rgb_encoder.backbone.0.".into()],
            keep_f16: vec!["cond_encoder".into(), "unet.final_conv.".into()],
            i8_min_elements: 100_000,
            calibrate: None,
            // the default: trunk layers 1 and 2 as Winograd weights, f16 in an i8 blob
            winograd: None,
        },
    )
    .unwrap()
    .blob;
    let a = AlignedBytes::from_slice(&q);
    let b = Blob::parse(a.as_slice()).unwrap();
    let layer_weights: Vec<String> = wrist_convert::write::tensor_list(&b.header.model, 10)
        .unwrap()
        .into_iter()
        .filter(|s| s.weight_axis.is_some())
        .map(|s| s.name)
        .collect();
    let (mut seen, mut winograd) = (0, 0);
    for e in b.tensors().map(|e| e.unwrap()) {
        if layer_weights.contains(&e.name.to_string()) {
            let kept = e.name.starts_with("unet.final_conv.")
                || e.name.starts_with("rgb_encoder.backbone.0.");
            let elements: u64 = e.shape[..wrist_runtime::blob::rank(&e.shape)]
                .iter()
                .map(|&d| d as u64)
                .product();
            let half = !kept
                && (e.name.contains("cond_encoder")
                    || elements < 100_000
                    || e.name.ends_with(".winograd"));
            winograd += e.name.ends_with(".winograd") as usize;
            let want = if kept {
                DType::F32
            } else if half {
                DType::F16
            } else {
                DType::I8
            };
            assert_eq!(e.dtype, want, "{}", e.name);
            seen += 1;
        }
    }
    assert_eq!(seen, layer_weights.len());
    // layer 1's four convs and layer 2's three stride-1 ones
    assert_eq!(winograd, 7);
}

/// Max abs action error (px) against LeRobot's reference of the golden rollout of `case`,
/// converted with `opts` (its ddim_steps taken from the case).
fn action_error_vs_lerobot(case: &str, opts: ConvertOptions) -> f64 {
    let c = materialize(case).unwrap();
    let io = wrist_convert::rollout::read_inputs(&c.io_path()).unwrap();
    let q = convert_dir(
        &c.model_dir(),
        &ConvertOptions {
            ddim_steps: io.ddim_steps,
            ..opts
        },
    )
    .unwrap()
    .blob;
    let a = AlignedBytes::from_slice(&q);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let out = wrist_convert::rollout::run(&mut p, &io).unwrap();
    let reference = wrist_tests::expected(&c.io_path()).unwrap();
    wrist_tests::max_abs_diff(&out.action, &reference.action)
}

/// The measured f16 preset: f16 everywhere but the UNet's down levels (`--weights f16
/// --keep-f32 unet.down_modules`) keeps the actions within the 0.5 px target of LeRobot's
/// reference on every golden case (measured max 0.424 px on pusht-small; all-f16 reaches
/// 0.552 / 0.599 px on pusht-small / obs3-h32-k3, see docs/quantisation.md). The bound is the target,
/// not a fitted one.
#[test]
fn f16_preset_within_half_pixel_of_lerobot_on_every_case() {
    for case in wrist_tests::SMALL_GOLDEN_CASES {
        let err = action_error_vs_lerobot(
            case,
            ConvertOptions {
                weights: WeightType::F16,
                keep_f32: vec!["unet.down_modules".into()],
                ..Default::default()
            },
        );
        println!("{case}: f16 preset action error vs LeRobot {err:.3} px");
        assert!(err <= 0.5, "{case}: {err} px");
        assert!(err > 1e-3, "{case}: the weights really are f16 ({err} px)");
    }
}

/// A measured i8 mix: i8 for the weights of at least 500,000 elements (where the bytes are),
/// f16 for the smaller ones (`--weights i8 --i8-min-elements 500000`) keeps the actions within
/// 5 px on these eight cases (measured max 2.61 px on nonsquare-crop, blobs 30–34 % of f32;
/// all-i8 reaches 11–12 px on pusht-small and nonsquare-crop). Not a universal fix: on the full
/// Push-T size the same option measures 7.10 px where all-i8 measures 4.20 px (docs/quantisation.md).
#[test]
fn i8_preset_within_five_pixels_of_lerobot_on_every_case() {
    for case in wrist_tests::SMALL_GOLDEN_CASES {
        let err = action_error_vs_lerobot(
            case,
            ConvertOptions {
                weights: WeightType::I8,
                i8_min_elements: 500_000,
                ..Default::default()
            },
        );
        println!("{case}: i8 preset action error vs LeRobot {err:.3} px");
        assert!(err <= 5.0, "{case}: {err} px");
        assert!(
            err > 1e-2,
            "{case}: the weights really are quantised ({err} px)"
        );
    }
}

/// Calibrated all-i8 (`--weights i8 --calibrate tests/fixtures/calib/pusht-traj64.safetensors`:
/// every conv and linear weight i8, rounded with the inputs each layer sees on 64 gym-pusht
/// frames of other episodes) keeps the actions within the 5 px of LeRobot's reference
/// on every golden case. Measured max 4.16 px on the integer tiles of the AVX-512 path and of
/// `WRIST_KERNEL_PATH=avx2` (nonsquare-crop; pusht-small 4.03 px; AMD EPYC Zen 4,
/// 2026-12-21; 4.23 px with f32 activations); plain rounding of the pusht-small blob
/// reaches 11.3 px there (docs/quantisation.md). The bound is the target, not a fitted one.
///
/// The cases are split in two tests (even and odd positions in the list) so that the test
/// harness's threads share them.
#[test]
fn calibrated_i8_within_five_pixels_of_lerobot_on_every_case() {
    calibrated_i8_within_five_pixels(0);
}

/// The odd-positioned half of [`calibrated_i8_within_five_pixels_of_lerobot_on_every_case`].
#[test]
fn calibrated_i8_within_five_pixels_of_lerobot_on_every_case_odd() {
    calibrated_i8_within_five_pixels(1);
}

fn calibrated_i8_within_five_pixels(half: usize) {
    let frames = wrist_tests::calibration_frames();
    for case in wrist_tests::SMALL_GOLDEN_CASES.iter().skip(half).step_by(2) {
        let err = action_error_vs_lerobot(
            case,
            ConvertOptions {
                weights: WeightType::I8,
                calibrate: Some(frames.clone()),
                ..Default::default()
            },
        );
        println!("{case}: calibrated i8 action error vs LeRobot {err:.3} px");
        assert!(err <= 5.0, "{case}: {err} px");
        assert!(err > 1e-2, "{case}: the weights really are i8 ({err} px)");
    }
}

/// Calibration changes only the rounding: the same tensors, types, shapes, scales and size as
/// plain i8 (only the i8 values differ, and nearly every i8 weight has some changed), every
/// i8 weight saw calibration inputs, and the conversion is deterministic.
#[test]
fn calibration_changes_rounding_only() {
    let c = materialize("two-level").unwrap();
    let conv = |calibrate| {
        convert_dir(
            &c.model_dir(),
            &ConvertOptions {
                ddim_steps: Some(10),
                weights: WeightType::I8,
                calibrate,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let plain = conv(None);
    let cal = conv(Some(wrist_tests::calibration_frames()));
    let again = conv(Some(wrist_tests::calibration_frames()));
    assert_eq!(
        cal.blob, again.blob,
        "calibrated conversion is deterministic"
    );
    assert_eq!(plain.calibrated, 0);
    // plain i8 says what it costs and names the option that avoids it
    assert!(
        plain
            .warnings
            .iter()
            .any(|w| w.contains("rounded to i8 plainly") && w.contains("--calibrate")),
        "{:?}",
        plain.warnings
    );
    assert_eq!(plain.blob.len(), cal.blob.len());
    let (pa, ca) = (
        AlignedBytes::from_slice(&plain.blob),
        AlignedBytes::from_slice(&cal.blob),
    );
    let (pb, cb) = (
        Blob::parse(pa.as_slice()).unwrap(),
        Blob::parse(ca.as_slice()).unwrap(),
    );
    let (pe, ce): (Vec<_>, Vec<_>) = (
        pb.tensors().map(|e| e.unwrap()).collect(),
        cb.tensors().map(|e| e.unwrap()).collect(),
    );
    assert_eq!(pe.len(), ce.len());
    let (mut i8_weights, mut changed) = (0, 0);
    for (p, q) in pe.iter().zip(&ce) {
        assert_eq!((p.name, p.dtype, p.shape), (q.name, q.dtype, q.shape));
        let (bp, bq) = (pb.tensor_bytes(p), cb.tensor_bytes(q));
        if p.dtype == DType::I8 {
            i8_weights += 1;
            changed += usize::from(bp != bq);
        } else {
            // scales, biases, norms, tables: identical
            assert_eq!(bp, bq, "{}", p.name);
        }
    }
    assert_eq!(
        cal.calibrated, i8_weights,
        "every i8 weight saw calibration inputs"
    );
    assert!(
        changed * 10 >= i8_weights * 9,
        "{changed} of {i8_weights} weights re-rounded"
    );
    assert!(cal.warnings.is_empty(), "{:?}", cal.warnings);
}

/// Bad calibration input gets a typed error: frames with the wrong state size.
#[test]
fn calibration_with_wrong_state_size_is_refused() {
    let c = materialize("two-level").unwrap();
    let mut frames = wrist_tests::calibration_frames();
    frames.states = frames.states.iter().flat_map(|&v| [v, v, v]).collect();
    frames.state_dim = 6;
    let e = convert_dir(
        &c.model_dir(),
        &ConvertOptions {
            ddim_steps: Some(10),
            weights: WeightType::I8,
            calibrate: Some(frames),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(e, wrist_convert::ConvertError::Calibration { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("state values"), "{e}");
}

/// The full Push-T size (262.7 M parameters, generated at test time, ~5 GB of memory while
/// converting): calibrated all-i8 within 5 px of LeRobot (measured 0.359 px; plain rounding
/// 4.20 px). Slow, like the f32 golden test of this case:
/// `cargo test --release -p wrist-tests --test quantised -- --ignored`.
#[test]
#[ignore]
fn calibrated_i8_within_five_pixels_of_lerobot_on_pusht_full() {
    let err = action_error_vs_lerobot(
        "pusht-full",
        ConvertOptions {
            weights: WeightType::I8,
            calibrate: Some(wrist_tests::calibration_frames()),
            ..Default::default()
        },
    );
    println!("pusht-full: calibrated i8 action error vs LeRobot {err:.3} px");
    assert!(err <= 5.0, "pusht-full: {err} px");
    assert!(
        err > 1e-3,
        "pusht-full: the weights really are i8 ({err} px)"
    );
}
