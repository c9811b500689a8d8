//! `wrist convert --weights i8 --calibrate <LeRobot v3.0 dataset folder>`: a dataset recorded
//! with `firmware-sim`'s own writer calibrates exactly as the same frames given as a
//! safetensors file (bit-identical blob), with one camera and with two (matched to the policy's
//! cameras by key); a folder that is not a dataset and a dataset without a camera are typed
//! errors.

use firmware_sim::dataset::{replay, replay_cameras, replay_with, Cameras, DatasetWriter};
use firmware_sim::expert::ExpertConfig;
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use std::path::Path;
use wrist_convert::calibrate::{read_calibration, read_dataset, read_frames, Frames};
use wrist_convert::dataset::DatasetError;
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, ConvertOptions};
use wrist_tests::{calibrated_i8, materialize};

/// A pusher path around the centre of the table.
fn actions(n: usize, phase: f64) -> Vec<[f64; 2]> {
    (0..n)
        .map(|t| {
            let a = phase + t as f64 * 0.4;
            [256.0 + 120.0 * a.cos(), 256.0 + 120.0 * a.sin()]
        })
        .collect()
}

/// Records episodes (seed, steps) into `root`; returns every frame's (image, state), in order.
fn record(root: &Path, episodes: &[(u64, usize)]) -> Vec<(Vec<u8>, [f32; 2])> {
    let mut w = DatasetWriter::create(root).unwrap();
    let mut all = Vec::new();
    for &(seed, n) in episodes {
        let ep = replay(seed, &actions(n, seed as f64));
        w.add_episode(&ep).unwrap();
        all.extend(ep.frames.into_iter().map(|f| (f.image, f.state)));
    }
    w.finish(&ExpertConfig::default()).unwrap();
    all
}

fn write_frames(path: &Path, frames: &[&(Vec<u8>, [f32; 2])]) {
    let img: Vec<u8> = frames.iter().flat_map(|f| f.0.iter().copied()).collect();
    let st: Vec<u8> = frames
        .iter()
        .flat_map(|f| f.1.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    let s = frames.len();
    let views = vec![
        (
            "obs.image".to_string(),
            TensorView::new(Dtype::U8, vec![s, 96, 96, 3], &img).unwrap(),
        ),
        (
            "obs.state".to_string(),
            TensorView::new(Dtype::F32, vec![s, 2], &st).unwrap(),
        ),
    ];
    safetensors::tensor::serialize_to_file(views, None, path).unwrap();
}

fn same(a: &Frames, b: &Frames) {
    assert_eq!(a.hw, b.hw);
    assert_eq!(a.state_dim, b.state_dim);
    assert_eq!(a.env_state_dim, b.env_state_dim);
    assert_eq!(a.images, b.images);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.states), bits(&b.states));
    assert_eq!(bits(&a.env_states), bits(&b.env_states));
}

fn view<'b>(k: &str, dt: Dtype, shape: Vec<usize>, b: &'b [u8]) -> (String, TensorView<'b>) {
    (k.to_string(), TensorView::new(dt, shape, b).unwrap())
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A dataset with `observation.environment_state` (`record --env-state`: the 16 block
/// keypoint coordinates) calibrates the environment-state policies: the camera one
/// (env-state) and the one without a camera (env-state-only), bit-identically to the same
/// frames as a safetensors file with `obs.env_state` (without `obs.image` for the policy
/// without a camera); a dataset without the environment state is refused by name for them.
#[test]
fn environment_state_dataset_calibrates_env_state_policies() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut w = DatasetWriter::create_layout(&root, Cameras::Scene, true).unwrap();
    let mut all = Vec::new();
    for (seed, n) in [(8u64, 8usize), (9, 7)] {
        let ep = replay_with(seed, &actions(n, seed as f64), Cameras::Scene, true);
        w.add_episode(&ep).unwrap();
        all.extend(ep.frames);
    }
    w.finish(&ExpertConfig::default()).unwrap();
    let d = read_dataset(&root, 3, 5).unwrap();
    assert_eq!((d.len(), d.views, d.env_state_dim), (5, 1, 16));
    let picked: Vec<_> = [0usize, 3, 6, 9, 12].iter().map(|&i| &all[i]).collect();
    for (i, f) in picked.iter().enumerate() {
        assert_eq!(&d.env_states[16 * i..16 * (i + 1)], &f.env_state[..]);
    }
    let img: Vec<u8> = picked.iter().flat_map(|f| f.image.clone()).collect();
    let st: Vec<u8> = f32_bytes(&picked.iter().flat_map(|f| f.state).collect::<Vec<_>>());
    let env: Vec<u8> = f32_bytes(&d.env_states);
    let with_image = tmp.path().join("frames.safetensors");
    let without_image = tmp.path().join("states.safetensors");
    safetensors::tensor::serialize_to_file(
        vec![
            view("obs.image", Dtype::U8, vec![5, 96, 96, 3], &img),
            view("obs.state", Dtype::F32, vec![5, 2], &st),
            view("obs.env_state", Dtype::F32, vec![5, 16], &env),
        ],
        None,
        &with_image,
    )
    .unwrap();
    safetensors::tensor::serialize_to_file(
        vec![
            view("obs.state", Dtype::F32, vec![5, 2], &st),
            view("obs.env_state", Dtype::F32, vec![5, 16], &env),
        ],
        None,
        &without_image,
    )
    .unwrap();
    let st_frames = read_frames(&with_image).unwrap();
    same(&d, &st_frames);
    let states_only = read_frames(&without_image).unwrap();
    assert_eq!((states_only.views, states_only.env_state_dim), (0, 16));

    for (case, other) in [("env-state", &st_frames), ("env-state-only", &states_only)] {
        let c = materialize(case).unwrap();
        let a = calibrated_i8(&c, d.clone()).unwrap();
        let b = calibrated_i8(&c, other.clone()).unwrap();
        assert!(a.calibrated > 0, "{case}");
        assert!(a.blob == b.blob, "{case}: blobs differ");
        // the keypoints matter: other environment states calibrate differently
        let mut moved = d.clone();
        moved.env_states.iter_mut().for_each(|v| *v += 40.0);
        assert!(calibrated_i8(&c, moved).unwrap().blob != a.blob, "{case}");
        // frames without an environment state are refused, naming it
        let mut none = d.clone();
        none.env_states.clear();
        none.env_state_dim = 0;
        let e = calibrated_i8(&c, none).unwrap_err();
        assert!(
            format!("{e:#}").contains("environment-state"),
            "{case}: {e:#}"
        );
    }
    // a policy with a camera needs frames: states alone are refused
    let c = materialize("env-state").unwrap();
    let e = calibrated_i8(&c, states_only).unwrap_err();
    assert!(format!("{e:#}").contains("0 cameras"), "{e:#}");
}

#[test]
fn dataset_folder_calibrates_like_the_same_frames_as_safetensors() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let all = record(&root, &[(3, 10), (4, 9)]);
    // every 2nd frame, at most 6: frames 0, 2, 4, 6, 8 of episode 0 and frame 0 of episode 1
    let picked: Vec<_> = (0..all.len()).step_by(2).take(6).map(|i| &all[i]).collect();
    let st = tmp.path().join("frames.safetensors");
    write_frames(&st, &picked);
    let from_ds = read_dataset(&root, 2, 6).unwrap();
    let from_st = read_frames(&st).unwrap();
    assert_eq!(from_ds.len(), 6);
    same(&from_ds, &from_st);
    // the CLI's defaults: every 4th frame, at most 64 (19 frames → 0, 4, 8, 12, 16)
    let d = read_calibration(&root).unwrap();
    assert_eq!(d.len(), 5);
    assert_eq!(&d.images[96 * 96 * 3..2 * 96 * 96 * 3], &all[4].0[..]);
    assert_eq!(&d.states[8..10], &all[16].1[..]);

    let c = materialize("pusht-small").unwrap();
    let conv = |frames: Frames| calibrated_i8(&c, frames).unwrap();
    let a = conv(from_ds);
    let b = conv(from_st);
    assert!(a.calibrated > 0);
    assert_eq!(a.calibrated, b.calibrated);
    assert!(a.blob == b.blob, "blobs differ");
}

/// A two-camera dataset (`record --wrist-camera`: `observation.images.scene`,
/// `observation.images.wrist`) calibrates a two-camera policy with each camera's own frames,
/// matched by key: frames under the policy's keys in either order, and the same frames as an
/// unnamed [S, 2, H, W, 3] safetensors file in the policy's order, give one blob; keys the
/// policy does not have are refused by name.
#[test]
fn two_camera_dataset_calibrates_each_camera_with_its_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut w = DatasetWriter::create_with(&root, Cameras::SceneAndWrist).unwrap();
    let mut all = Vec::new();
    for (seed, n) in [(6u64, 7usize), (7, 6)] {
        let ep = replay_cameras(seed, &actions(n, seed as f64), Cameras::SceneAndWrist);
        w.add_episode(&ep).unwrap();
        all.extend(ep.frames);
    }
    w.finish(&ExpertConfig::default()).unwrap();
    let d = read_dataset(&root, 3, 3).unwrap();
    assert_eq!(d.len(), 3);
    assert_eq!(d.views, 2);
    assert_eq!(
        d.keys,
        ["observation.images.scene", "observation.images.wrist"]
    );
    let fl = 96 * 96 * 3;
    for (i, f) in [0usize, 3, 6].iter().map(|&i| &all[i]).enumerate() {
        assert_eq!(&d.images[(2 * i) * fl..(2 * i + 1) * fl], &f.image[..]);
        assert_eq!(&d.images[(2 * i + 1) * fl..(2 * i + 2) * fl], &f.wrist[..]);
    }

    // the two-camera golden case's cameras are observation.images.scene and .gripper
    let c = materialize("two-cameras-separate").unwrap();
    let conv = |frames: Frames| calibrated_i8(&c, frames);
    let e = conv(d.clone()).unwrap_err();
    assert!(
        format!("{e:#}").contains("no camera `observation.images.gripper`"),
        "{e:#}"
    );
    // the wrist view under the policy's key
    let mut named = d.clone();
    named.keys[1] = "observation.images.gripper".into();
    // the same, views stored the other way round
    let mut swapped = named.clone();
    swapped.keys.reverse();
    for step in swapped.images.chunks_exact_mut(2 * fl) {
        let (a, b) = step.split_at_mut(fl);
        a.swap_with_slice(b);
    }
    // unnamed, in the policy's order
    let st = tmp.path().join("frames.safetensors");
    let states: Vec<u8> = d.states.iter().flat_map(|v| v.to_le_bytes()).collect();
    safetensors::tensor::serialize_to_file(
        vec![
            (
                "obs.image".to_string(),
                TensorView::new(Dtype::U8, vec![3, 2, 96, 96, 3], &d.images).unwrap(),
            ),
            (
                "obs.state".to_string(),
                TensorView::new(Dtype::F32, vec![3, 2], &states).unwrap(),
            ),
        ],
        None,
        &st,
    )
    .unwrap();
    let unnamed = read_frames(&st).unwrap();
    assert_eq!((unnamed.views, unnamed.keys.len()), (2, 0));
    let a = conv(named).unwrap();
    let b = conv(swapped).unwrap();
    let u = conv(unnamed).unwrap();
    assert!(a.calibrated > 0);
    assert!(a.blob == b.blob, "key matching: blobs differ");
    assert!(a.blob == u.blob, "unnamed frames: blobs differ");
    // one camera's frames on both cameras calibrate differently
    let mut one = d.clone();
    one.views = 1;
    one.keys.truncate(1);
    one.images = d
        .images
        .chunks_exact(2 * fl)
        .flat_map(|s| s[..fl].iter().copied())
        .collect();
    assert!(conv(one).unwrap().blob != a.blob);
    // three views for two cameras
    let mut three = unnamed_like(&d, 3);
    three.keys.clear();
    let e = conv(three).unwrap_err();
    assert!(
        format!("{e:#}").contains("3 cameras per observation"),
        "{e:#}"
    );
}

/// `d` with `views` copies of its first view per step.
fn unnamed_like(d: &Frames, views: usize) -> Frames {
    let fl = d.hw.0 * d.hw.1 * 3;
    let mut f = d.clone();
    f.views = views;
    f.images = d
        .images
        .chunks_exact(d.views * fl)
        .flat_map(|s| s[..fl].repeat(views))
        .collect();
    f
}

#[test]
fn not_a_dataset_and_no_camera_are_typed_errors() {
    let tmp = tempfile::tempdir().unwrap();
    // an empty folder, and one with the wrong codebase version
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = read_calibration(&empty).unwrap_err();
    assert!(
        matches!(
            e.downcast_ref::<DatasetError>(),
            Some(DatasetError::NotADataset { .. })
        ),
        "{e:#}"
    );
    let root = tmp.path().join("ds");
    record(&root, &[(5, 6)]);
    let info_p = root.join("meta/info.json");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_p).unwrap()).unwrap();
    let mut old = info.clone();
    old["codebase_version"] = "v2.1".into();
    std::fs::write(&info_p, old.to_string()).unwrap();
    let e = read_calibration(&root).unwrap_err();
    assert!(
        matches!(
            e.downcast_ref::<DatasetError>(),
            Some(DatasetError::NotADataset { why, .. }) if why.contains("v2.1")
        ),
        "{e:#}"
    );
    // no camera feature
    let mut nocam = info.clone();
    nocam["features"]
        .as_object_mut()
        .unwrap()
        .remove("observation.image");
    std::fs::write(&info_p, nocam.to_string()).unwrap();
    let e = read_calibration(&root).unwrap_err();
    match e.downcast_ref::<DatasetError>() {
        Some(DatasetError::MissingFeature { wanted, have, .. }) => {
            assert!(wanted.contains("observation.image"), "{wanted}");
            assert!(have.iter().any(|k| k == "observation.state"));
        }
        _ => panic!("{e:#}"),
    }
    // a camera said to be stored as video in a dataset without videos (no video_path)
    let mut video = info.clone();
    video["features"]["observation.image"]["dtype"] = "video".into();
    std::fs::write(&info_p, video.to_string()).unwrap();
    let e = read_calibration(&root).unwrap_err();
    assert!(
        matches!(
            e.downcast_ref::<DatasetError>(),
            Some(DatasetError::Unsupported { key, .. }) if key == "observation.image"
        ),
        "{e:#}"
    );
    // as written, it reads
    std::fs::write(&info_p, info.to_string()).unwrap();
    assert_eq!(read_calibration(&root).unwrap().len(), 2);
}

/// Calibrating from what `firmware-sim record` writes: 10 expert episodes (seeds 100–109, not
/// the golden cases' episodes), the CLI's sampling (every 4th frame, at most 64), all-i8
/// pusht-small; the actions against LeRobot's reference stay within the 5 px that calibration
/// from `tests/fixtures/calib` meets (docs/quantisation.md has the figure).
/// `cargo test --release -p wrist-tests --test calibrate_dataset -- --ignored --nocapture`
#[test]
#[ignore]
fn recorded_dataset_calibration_on_pusht_small() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let seeds: Vec<u64> = (100..110).collect();
    let t = std::time::Instant::now();
    let (idx, _) =
        firmware_sim::dataset::record(&root, &ExpertConfig::default(), &seeds, 300, false, 2)
            .unwrap();
    let frames: usize = idx.iter().map(|e| e.length).sum();
    println!(
        "recorded {} episodes, {frames} frames in {:.1} s",
        idx.len(),
        t.elapsed().as_secs_f64()
    );
    let cal = read_calibration(&root).unwrap();
    let c = materialize("pusht-small").unwrap();
    let io = wrist_convert::rollout::read_inputs(&c.io_path()).unwrap();
    let t = std::time::Instant::now();
    let conv = convert_dir(
        &c.model_dir(),
        &ConvertOptions {
            ddim_steps: io.ddim_steps,
            weights: WeightType::I8,
            calibrate: Some(cal.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let a = wrist_convert::AlignedBytes::from_slice(&conv.blob);
    let mut arena = wrist_convert::AlignedBytes::zeroed(
        wrist_runtime::Policy::arena_bytes(a.as_slice()).unwrap(),
    );
    let mut p = wrist_runtime::Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let out = wrist_convert::rollout::run(&mut p, &io).unwrap();
    let reference = wrist_tests::expected(&c.io_path()).unwrap();
    let err = wrist_tests::max_abs_diff(&out.action, &reference.action);
    println!(
        "pusht-small, all-i8 calibrated on {} dataset frames: action error vs LeRobot {err:.3} px (convert {secs:.1} s)",
        cal.len()
    );
    assert!(err <= 5.0, "{err} px");
}
