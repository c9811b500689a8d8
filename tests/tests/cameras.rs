//! Several cameras: the frame order is the config's `input_features` order (not the keys'
//! alphabetical order), each observation carries one frame per camera with its size checked,
//! camera keys resolve to positions, and the converter refuses what LeRobot refuses.

use wrist_convert::lerobot::parse_config;
use wrist_convert::{convert_dir, AlignedBytes, ConvertError, ConvertOptions};
use wrist_runtime::{Error, Observation, Policy};
use wrist_tests::materialize;

fn blob(case: &str) -> AlignedBytes {
    let c = materialize(case).expect("fixture rebuilds");
    let conv = convert_dir(
        &c.model_dir(),
        &ConvertOptions {
            ddim_steps: Some(10),
            ..Default::default()
        },
    )
    .expect("converts");
    AlignedBytes::from_slice(&conv.blob)
}

#[test]
fn camera_keys_follow_the_config_order_and_resolve_to_positions() {
    for case in ["two-cameras", "two-cameras-separate"] {
        let b = blob(case);
        let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
        let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
        let keys: Vec<String> = p.camera_keys().map(str::to_string).collect();
        // config.json names scene before gripper; sorting would put gripper first
        assert_eq!(
            keys,
            ["observation.images.scene", "observation.images.gripper"],
            "{case}"
        );
        assert_eq!(p.camera_index("observation.images.gripper"), Ok(1));
        assert_eq!(
            p.camera_index("observation.images.wrist"),
            Err(Error::UnknownCamera)
        );
        let cfg = p.config().clone();
        assert_eq!(cfg.n_cameras, 2);
        let fl = cfg.image.frame_bytes();
        let (a, c) = (vec![40u8; fl], vec![200u8; fl]);
        let mut act = [0.0f32; 2];
        let state = [250.0f32, 250.0];
        // one frame for a two-camera model, three frames, a short second frame: typed errors,
        // and nothing queued
        for (images, want) in [
            (
                vec![a.as_slice()],
                Error::InputSize {
                    what: "camera frames",
                    expected: 2,
                    got: 1,
                },
            ),
            (
                vec![a.as_slice(), c.as_slice(), a.as_slice()],
                Error::InputSize {
                    what: "camera frames",
                    expected: 2,
                    got: 3,
                },
            ),
            (
                vec![a.as_slice(), &c[..fl - 1]],
                Error::InputSize {
                    what: "image",
                    expected: fl as u32,
                    got: fl as u32 - 1,
                },
            ),
        ] {
            let o = Observation {
                images: &images,
                state: &state,
                env_state: &[],
            };
            assert_eq!(p.select_action(&o, None, &mut act), Err(want), "{case}");
            assert_eq!(p.queued_actions(), 0);
        }
        // each camera's frame goes to its own slot of the features: swapping the frames swaps
        // the feature blocks with a shared encoder and identical statistics, and changes them
        // otherwise (here the statistics differ per camera, so only a change is checked)
        let f = cfg.feature_dim();
        let mut fa = vec![0.0f32; f];
        let mut fb = vec![0.0f32; f];
        p.encode_camera_frame(0, &a, &mut fa).unwrap();
        p.encode_camera_frame(1, &a, &mut fb).unwrap();
        assert_ne!(fa, fb, "{case}: camera 1 uses its own statistics / encoder");
        assert!(matches!(
            p.encode_camera_frame(2, &a, &mut fa),
            Err(Error::InputSize { .. })
        ));
        let obs = Observation {
            images: &[&a, &c],
            state: &state,
            env_state: &[],
        };
        p.select_action(&obs, None, &mut act).unwrap();
        let mut fc = vec![0.0f32; f];
        p.encode_camera_frame(1, &c, &mut fc).unwrap();
        let step = p.last_features(0).to_vec();
        assert_eq!(step.len(), 2 * f);
        assert_eq!(&step[..f], fa.as_slice(), "{case}: camera 0's block");
        assert_eq!(&step[f..], fc.as_slice(), "{case}: camera 1's block");
    }
}

fn config_of(case: &str) -> serde_json::Value {
    let c = materialize(case).unwrap();
    let t = std::fs::read_to_string(c.model_dir().join("config.json")).unwrap();
    serde_json::from_str(&t).unwrap()
}

#[test]
fn camera_shapes_and_counts_are_checked_by_name() {
    use serde_json::json;
    // cameras of different shapes: LeRobot's validate_features refuses them too
    let mut v = config_of("two-cameras");
    v["input_features"]["observation.images.gripper"]["shape"] = json!([3, 64, 64]);
    match parse_config(&v.to_string()) {
        // (serde_json's Value sorts the keys: gripper comes first here, so scene is named)
        Err(ConvertError::BadField { field, why }) => {
            assert!(field.contains("observation.images."), "{field}");
            assert!(why.contains("one shape"), "{why}");
        }
        other => panic!("{other:?}"),
    }
    // five cameras: more than a blob holds
    let mut v = config_of("two-cameras");
    for k in ["a", "b", "c"] {
        v["input_features"][format!("observation.images.{k}")] =
            json!({"type": "VISUAL", "shape": [3, 96, 96]});
    }
    assert!(matches!(
        parse_config(&v.to_string()),
        Err(ConvertError::Unsupported { setting, .. }) if setting == "input_features"
    ));
    // the order comes from the file, whatever the keys sort to
    let c = materialize("two-cameras").unwrap();
    let text = std::fs::read_to_string(c.model_dir().join("config.json")).unwrap();
    let c = parse_config(&text).unwrap();
    assert_eq!(
        c.features.image_keys,
        ["observation.images.scene", "observation.images.gripper"]
    );
    assert_eq!(c.model.n_cameras, 2);
}

/// A config that says one shared encoder for a checkpoint with one encoder per camera is
/// refused, naming the setting.
#[test]
fn per_camera_encoder_layout_is_checked() {
    let c = materialize("two-cameras-separate").unwrap();
    let dir = c.model_dir();
    // config says shared, the checkpoint has rgb_encoder.0 / rgb_encoder.1
    let cfg = dir.join("config.json");
    let orig = std::fs::read_to_string(&cfg).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&orig).unwrap();
    v["use_separate_rgb_encoder_per_camera"] = serde_json::json!(false);
    std::fs::write(&cfg, v.to_string()).unwrap();
    let e = convert_dir(&dir, &ConvertOptions::default()).unwrap_err();
    std::fs::write(&cfg, orig).unwrap();
    assert!(
        e.to_string()
            .contains("use_separate_rgb_encoder_per_camera"),
        "{e}"
    );
}

/// One episode of 9 control steps of the device loop (seed 3, no deadline to speak of).
fn nine_steps_in_the_loop(p: &mut Policy<'_>) -> firmware_sim::device::Summary {
    use firmware_sim::device::{self, Driver, LoopConfig};
    device::run(
        Driver::Policy(p),
        &LoopConfig {
            episodes: 1,
            seed: 3,
            deadline_us: 1_000_000_000,
            max_steps: 9,
            record_first_episode: false,
            first_action_waits: false,
        },
    )
    .expect("the loop runs")
}

/// The device loop runs a two-camera policy: the simulator renders the scene and the
/// pusher-centred view each step and passes them in the policy's camera order.
#[test]
fn device_loop_feeds_both_views() {
    let b = blob("two-cameras");
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let s = nine_steps_in_the_loop(&mut p);
    // chunks at steps 0 and 8 (8 actions per chunk)
    assert_eq!(s.latencies.chunk_us.len(), 2);
    assert_eq!(s.control_steps, 9);
}

/// A policy without a camera (`observation.environment_state` only, the env-state-only
/// case): an observation carries no frame and the 16 keypoint values; a frame, a wrong-sized
/// or non-finite environment state are typed errors that queue nothing, and the device loop
/// runs it on the simulator's keypoints.
#[test]
fn environment_state_without_a_camera() {
    let b = blob("env-state-only");
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    assert_eq!(p.camera_keys().count(), 0);
    assert_eq!(p.plan().frame_bytes, 0);
    let (state, env) = ([250.0f32, 250.0], [256.0f32; 16]);
    let frame = vec![0u8; 96 * 96 * 3];
    let mut act = [0.0f32; 2];
    let mut nan = env;
    nan[3] = f32::NAN;
    for (images, env_state, want) in [
        (
            vec![frame.as_slice()],
            &env[..],
            Error::InputSize {
                what: "camera frames",
                expected: 0,
                got: 1,
            },
        ),
        (
            vec![],
            &env[..15],
            Error::InputSize {
                what: "environment state",
                expected: 16,
                got: 15,
            },
        ),
        (
            vec![],
            &nan[..],
            Error::NonFiniteInput {
                what: "environment state",
                index: 3,
            },
        ),
    ] {
        let o = Observation {
            images: &images,
            state: &state,
            env_state,
        };
        assert_eq!(p.select_action(&o, None, &mut act), Err(want));
        assert_eq!(p.queued_actions(), 0);
    }
    let mut out = [0.0f32; 64];
    assert!(matches!(
        p.encode_frame(&frame, &mut out),
        Err(Error::InputSize { .. })
    ));
    let o = Observation {
        images: &[],
        state: &state,
        env_state: &env,
    };
    let info = p.select_action(&o, None, &mut act).unwrap();
    assert!(info.chunk_computed);
    assert_eq!(info.frames_encoded, 0);
    assert!(info.encode_us.is_empty());
    assert!(p.last_features(0).is_empty());
    assert!(act.iter().all(|a| a.is_finite()));
    p.reset();
    let s = nine_steps_in_the_loop(&mut p);
    assert_eq!(s.latencies.chunk_us.len(), 2);
    assert!(s.latencies.encoder_us.is_empty());
}

/// `wrist synth --cameras wrist,scene --separate-encoders --env-state`: the checkpoint names the
/// cameras in the given order (not sorted), one encoder each (`rgb_encoder.0`, `.1`, each with its
/// position grid) and the environment state; it converts, and the policy takes two frames and
/// the keypoints per observation. (LeRobot 0.6.1's `DiffusionPolicy.from_pretrained` loads such
/// a checkpoint with exactly these keys: docs/cli.md.)
#[test]
fn synth_writes_multi_camera_checkpoints() {
    use wrist_convert::wgen::{synth_checkpoint_with, SynthInputs};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let inputs = SynthInputs {
        cameras: vec!["wrist".into(), "scene".into()],
        separate_encoders: true,
        env_state: true,
        ..SynthInputs::default()
    };
    synth_checkpoint_with(&dir, &[32, 64], "resnet18", 3, &inputs).unwrap();
    let cfg = parse_config(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        cfg.features.image_keys,
        ["observation.images.wrist", "observation.images.scene"]
    );
    assert!(cfg.model.encoder.separate_per_camera);
    assert_eq!((cfg.model.n_cameras, cfg.model.env_state_dim), (2, 16));
    let conv = convert_dir(&dir, &ConvertOptions::default()).unwrap();
    let b = AlignedBytes::from_slice(&conv.blob);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    assert_eq!(
        p.camera_keys().collect::<Vec<_>>(),
        ["observation.images.wrist", "observation.images.scene"]
    );
    // in the device loop the camera named wrist sees the pusher view, the other the scene,
    // whatever their order; with no such name, camera 0 sees the scene
    {
        use firmware_sim::device::{camera_views, Driver, View};
        assert_eq!(
            camera_views(&Driver::Policy(&mut p))[..2],
            [View::Pusher, View::Scene]
        );
        let b2 = blob("two-cameras");
        let mut a2 = AlignedBytes::zeroed(Policy::arena_bytes(b2.as_slice()).unwrap());
        let mut p2 = Policy::new(b2.as_slice(), a2.as_mut_slice()).unwrap();
        assert_eq!(
            camera_views(&Driver::Policy(&mut p2))[..2],
            [View::Scene, View::Pusher]
        );
    }
    let (a, c) = (vec![30u8; 96 * 96 * 3], vec![220u8; 96 * 96 * 3]);
    let mut act = [0.0f32; 2];
    let info = p
        .select_action(
            &Observation {
                images: &[&a, &c],
                state: &[200.0, 300.0],
                env_state: &[250.0; 16],
            },
            None,
            &mut act,
        )
        .unwrap();
    // (the first observation fills both queue slots: encoded once, both cameras)
    assert!(info.chunk_computed && info.frames_encoded == 2);
    assert!(act.iter().all(|v| v.is_finite()));
    // camera 1 has its own encoder: the same frame gives other features than camera 0's
    let (mut f0, mut f1) = (vec![0.0f32; 64], vec![0.0f32; 64]);
    p.encode_camera_frame(0, &a, &mut f0).unwrap();
    p.encode_camera_frame(1, &a, &mut f1).unwrap();
    assert_ne!(f0, f1);
}
