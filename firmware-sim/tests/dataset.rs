//! The LeRobot v3.0 dataset writer: schema, metadata, frames equal the simulator's renders,
//! round trip through the parquet reader.

use firmware_sim::dataset::{
    data_columns, decode_png, encode_png, read_data_file, record, replay, replay_cameras, Cameras,
    DatasetWriter, DATA_COLUMNS,
};
use firmware_sim::expert::ExpertConfig;
use firmware_sim::render::{Frame512, OBS};
use firmware_sim::PushT;
use serde_json::Value;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wrist-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn png_round_trip_is_lossless() {
    let mut env = PushT::new();
    env.reset(Some(5));
    let mut f = Frame512::new();
    let mut o = [0u8; OBS * OBS * 3];
    env.pixels(&mut f, &mut o);
    assert_eq!(decode_png(&encode_png(&o).unwrap()).unwrap(), o.to_vec());
}

#[test]
fn recorded_dataset_has_the_v3_layout_and_round_trips() {
    let out = scratch("record");
    let cfg = ExpertConfig::default();
    let seeds = [0u64, 1, 2];
    let (idx, eps) = record(&out, &cfg, &seeds, 300, true, 2).unwrap();
    assert_eq!(idx.len(), 3);
    assert!(eps.iter().all(|e| e.success));

    // info.json
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 3);
    let total: usize = eps.iter().map(|e| e.steps as usize).sum();
    assert_eq!(info["total_frames"], total);
    assert_eq!(info["video_path"], Value::Null);
    assert_eq!(info["features"]["observation.image"]["dtype"], "image");
    let keys: Vec<&str> = info["features"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    let mut want = DATA_COLUMNS.to_vec();
    want.sort();
    let mut got = keys.clone();
    got.sort();
    assert_eq!(got, want);
    assert_eq!(info["splits"]["train"], "0:3");

    // stats.json: every feature, image stats of shape (3, 1, 1), action bounds from the data.
    let stats: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    for k in DATA_COLUMNS {
        for s in ["min", "max", "mean", "std", "count", "q01", "q99"] {
            assert!(!stats[k][s].is_null(), "{k}/{s}");
        }
    }
    assert_eq!(
        stats["observation.image"]["mean"].as_array().unwrap().len(),
        3
    );
    assert!(stats["observation.image"]["mean"][0][0][0]
        .as_f64()
        .is_some());
    assert_eq!(stats["observation.image"]["count"][0], total);
    let amin = stats["action"]["min"][0].as_f64().unwrap();
    let want_min = eps
        .iter()
        .flat_map(|e| e.actions.iter().map(|a| a[0] as f32 as f64))
        .fold(f64::INFINITY, f64::min);
    assert_eq!(amin, want_min);

    assert!(out.join("meta/tasks.parquet").exists());
    assert!(out
        .join("meta/episodes/chunk-000/file-000.parquet")
        .exists());

    // data: one row group per episode; every frame equals the simulator's render before that
    // action, the actions and states equal the expert's (as float32).
    let rb = read_data_file(&out.join("data/chunk-000/file-000.parquet")).unwrap();
    assert_eq!(rb.row_groups, 3);
    assert!(rb.hf_metadata.unwrap().contains("\"Image\""));
    assert_eq!(rb.frames.len(), total);
    let mut row = 0;
    for (e, ep) in eps.iter().enumerate() {
        assert_eq!(idx[e].from_index, row);
        assert_eq!(idx[e].length, ep.actions.len());
        let mut env = PushT::new();
        env.reset(Some(ep.seed));
        let mut f = Frame512::new();
        let mut o = [0u8; OBS * OBS * 3];
        for (t, a) in ep.actions.iter().enumerate() {
            let agent = env.pixels_agent_pos(&mut f, &mut o);
            let fr = &rb.frames[row];
            assert_eq!(fr.image, o.to_vec(), "episode {e} frame {t}");
            assert_eq!(fr.state, [agent[0] as f32, agent[1] as f32]);
            assert_eq!(fr.action, [a[0] as f32, a[1] as f32]);
            let info = env.step(*a);
            assert_eq!(fr.reward, info.reward as f32);
            assert_eq!(fr.success, info.terminated);
            assert_eq!(fr.done, t + 1 == ep.actions.len());
            assert_eq!(
                rb.indices[row],
                (e as i64, t as i64, row as i64, 0, t as f32 / 10.0)
            );
            row += 1;
        }
        assert!(rb.frames[row - 1].success);
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn writer_refuses_a_non_empty_folder_and_empty_datasets() {
    let out = scratch("refuse");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("x"), b"x").unwrap();
    assert!(DatasetWriter::create(&out).is_err());
    std::fs::remove_dir_all(&out).unwrap();
    let w = DatasetWriter::create(&out).unwrap();
    assert!(w.finish(&ExpertConfig::default()).is_err());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn replay_marks_the_last_frame_done() {
    let r = replay(4, &[[200.0, 200.0], [210.0, 210.0], [220.0, 220.0]]);
    assert_eq!(r.frames.len(), 3);
    assert_eq!(
        r.frames.iter().map(|f| f.done).collect::<Vec<_>>(),
        [false, false, true]
    );
}

/// `record --wrist-camera`: two image columns, `observation.images.scene` (the frame the
/// one-camera dataset has) and `observation.images.wrist` (the pusher-centred view), before the
/// state, each with its own statistics; frames round-trip through the parquet reader.
#[test]
fn two_camera_dataset_round_trips() {
    let out = scratch("two-cameras");
    let acts: Vec<[f64; 2]> = (0..7)
        .map(|t| [200.0 + 9.0 * t as f64, 300.0 - 7.0 * t as f64])
        .collect();
    let ep = replay_cameras(3, &acts, Cameras::SceneAndWrist);
    let one = replay(3, &acts);
    let mut w = DatasetWriter::create_with(&out, Cameras::SceneAndWrist).unwrap();
    w.add_episode(&ep).unwrap();
    w.finish(&ExpertConfig::default()).unwrap();

    for (a, b) in ep.frames.iter().zip(&one.frames) {
        assert_eq!(a.image, b.image, "the scene camera is the one-camera frame");
        assert_eq!(a.state, b.state);
        assert_eq!(a.wrist.len(), OBS * OBS * 3);
        assert_ne!(a.wrist, a.image);
        assert!(b.wrist.is_empty());
    }
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    let f = &info["features"];
    assert!(f.get("observation.image").is_none());
    for k in Cameras::SceneAndWrist.keys() {
        assert_eq!(f[*k]["dtype"], "image", "{k}");
    }
    let stats: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    let mean = |k: &str| stats[k]["mean"][0][0][0].as_f64().unwrap();
    assert_ne!(
        mean("observation.images.scene"),
        mean("observation.images.wrist")
    );
    assert_eq!(
        data_columns(Cameras::SceneAndWrist)[..3],
        [
            "observation.images.scene",
            "observation.images.wrist",
            "observation.state"
        ]
    );
    let rb = read_data_file(&out.join("data/chunk-000/file-000.parquet")).unwrap();
    assert_eq!(rb.frames, ep.frames);
    // a frame without its wrist view is refused
    let out2 = scratch("two-cameras-missing");
    let mut w = DatasetWriter::create_with(&out2, Cameras::SceneAndWrist).unwrap();
    assert!(w.add_episode(&one).is_err());
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&out2).unwrap();
}

/// `record --env-state`: `observation.environment_state` (the 16 block keypoint coordinates of
/// gym-pusht's `environment_state_agent_pos`, float32), the column after `observation.state`, with its
/// statistics; frames round-trip, with one camera and with two, and an episode without the
/// keypoints is refused.
#[test]
fn environment_state_dataset_round_trips() {
    use firmware_sim::dataset::{data_columns_with, replay_with, ENV_STATE_DIM, ENV_STATE_KEY};
    let acts: Vec<[f64; 2]> = (0..6)
        .map(|t| [220.0 + 11.0 * t as f64, 280.0 - 5.0 * t as f64])
        .collect();
    for cams in [Cameras::Scene, Cameras::SceneAndWrist] {
        let out = scratch(&format!("env-state-{cams:?}"));
        let ep = replay_with(4, &acts, cams, true);
        let mut env = firmware_sim::env::PushT::new();
        env.reset(Some(4));
        let first = env.env_state_obs().environment_state.map(|v| v as f32);
        assert_eq!(ep.frames[0].env_state, first);
        assert!(ep.frames.iter().all(|f| f.env_state.len() == ENV_STATE_DIM));
        let mut w = DatasetWriter::create_layout(&out, cams, true).unwrap();
        w.add_episode(&ep).unwrap();
        w.finish(&ExpertConfig::default()).unwrap();
        let info: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
                .unwrap();
        let f = &info["features"];
        assert_eq!(f[ENV_STATE_KEY]["dtype"], "float32");
        assert_eq!(f[ENV_STATE_KEY]["shape"][0], ENV_STATE_DIM);
        let cols = data_columns_with(cams, true);
        assert_eq!(cols[cols.len() - 10], ENV_STATE_KEY);
        let stats: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
                .unwrap();
        let min0 = stats[ENV_STATE_KEY]["min"][0].as_f64().unwrap();
        let want = ep
            .frames
            .iter()
            .map(|f| f.env_state[0] as f64)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(min0, want);
        let rb = read_data_file(&out.join("data/chunk-000/file-000.parquet")).unwrap();
        assert_eq!(rb.frames, ep.frames, "{cams:?}");
        std::fs::remove_dir_all(&out).unwrap();
        // frames without the keypoints are refused by a writer that records them
        let out2 = scratch(&format!("env-state-missing-{cams:?}"));
        let mut w = DatasetWriter::create_layout(&out2, cams, true).unwrap();
        assert!(w.add_episode(&replay_cameras(4, &acts, cams)).is_err());
        std::fs::remove_dir_all(&out2).unwrap();
    }
}
