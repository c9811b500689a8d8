//! The trained environment-state Push-T policy (`models/pusht-state/`, LeRobot 0.7.1) against
//! LeRobot's own outputs on a closed loop of its own trajectory
//! (`tests/fixtures/trained/pusht-state/`, made by `tests/reference/make_trained_golden.py`):
//! the f32 blob within the golden bounds, the f16 preset within 0.5 px and calibrated i8 within
//! 2 px (the targets for trained weights). Measured (AMD EPYC Zen 3, AVX2 path, 2026-12-25):
//! f32 6.1e-5 px, f16 preset 0.046 px, calibrated i8 0.99 px.

use std::path::{Path, PathBuf};
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, AlignedBytes, ConvertOptions};
use wrist_runtime::Policy;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn checkpoint() -> PathBuf {
    repo().join("models/pusht-state")
}

fn io() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/trained/pusht-state/io.safetensors")
}

/// The fixture was made from exactly the committed checkpoint (else regenerate it).
#[test]
fn fixture_matches_the_committed_checkpoint() {
    use sha2::{Digest, Sha256};
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(io().with_file_name("meta.json")).unwrap())
            .unwrap();
    let want = meta["checkpoint_sha256"]
        .as_object()
        .expect("checkpoint_sha256");
    assert!(want.contains_key("model.safetensors"));
    for (name, sha) in want {
        let got: String = Sha256::digest(std::fs::read(checkpoint().join(name)).unwrap())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            got,
            sha.as_str().unwrap(),
            "models/pusht-state/{name} differs from the one the fixture was made from: run tests/reference/make_trained_golden.py"
        );
    }
}

/// Max |action − LeRobot's| (px) of the fixture's rollout with the checkpoint converted by `opts`.
fn action_error(opts: ConvertOptions) -> f64 {
    let inputs = wrist_convert::rollout::read_inputs(&io()).unwrap();
    let blob = convert_dir(
        &checkpoint(),
        &ConvertOptions {
            ddim_steps: inputs.ddim_steps,
            ..opts
        },
    )
    .unwrap()
    .blob;
    let b = AlignedBytes::from_slice(&blob);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let out = wrist_convert::rollout::run(&mut p, &inputs).unwrap();
    let reference = wrist_tests::expected(&io()).unwrap();
    assert_eq!(out.action.len(), reference.action.len());
    wrist_tests::max_abs_diff(&out.action, &reference.action)
}

#[test]
fn f32_matches_lerobot_on_the_trained_policy() {
    wrist_tests::kernel_path_from_env();
    let (e, b, _) = wrist_tests::run_golden(&checkpoint(), &io()).unwrap();
    wrist_tests::assert_within("pusht-state (trained)", &e, &b);
}

#[test]
fn f16_preset_within_half_a_pixel_on_the_trained_policy() {
    wrist_tests::kernel_path_from_env();
    let err = action_error(ConvertOptions {
        weights: WeightType::F16,
        keep_f32: vec!["unet.down_modules".into()],
        ..Default::default()
    });
    println!("pusht-state (trained): f16 preset action error vs LeRobot {err:.4} px");
    assert!(err <= 0.5, "{err} px");
    assert!(err > 1e-4, "the weights really are f16 ({err} px)");
}

#[test]
fn calibrated_i8_within_two_pixels_on_the_trained_policy() {
    wrist_tests::kernel_path_from_env();
    let frames = wrist_convert::calibrate::read_calibration(
        &repo().join("tests/fixtures/calib/pusht-state-demo128.safetensors"),
    )
    .unwrap();
    let err = action_error(ConvertOptions {
        weights: WeightType::I8,
        calibrate: Some(frames),
        ..Default::default()
    });
    println!("pusht-state (trained): calibrated i8 action error vs LeRobot {err:.4} px");
    assert!(err <= 2.0, "{err} px");
}
