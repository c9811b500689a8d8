//! LeRobot video datasets (cameras stored as AV1 in MP4, LeRobot's default): the fixtures
//! `tests/fixtures/video-dataset` (LeRobot 0.6.1) and `tests/fixtures/video-dataset-0.7.1`
//! (LeRobot 0.7.1) were written by LeRobot itself (`tests/reference/make_video_dataset.py`:
//! `LeRobotDataset.create(..., use_videos=True)`, two cameras, 2 episodes, 18 frames), with the
//! sha256 of every frame LeRobot's loader decodes from them (`decoded.json`).

use safetensors::tensor::TensorView;
use safetensors::Dtype;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use wrist_convert::calibrate::{read_calibration, read_dataset, read_frames};
use wrist_convert::dataset::DatasetError;
use wrist_convert::video::{decode_frames, parse_mp4, VideoError};
use wrist_tests::{calibrated_i8, materialize};

/// The cameras in the fixtures' column order (and the two-camera golden cases' order).
const KEYS: [&str; 2] = ["observation.images.scene", "observation.images.gripper"];
const FL: usize = 96 * 96 * 3;
const RELEASES: [&str; 2] = ["video-dataset", "video-dataset-0.7.1"];

fn fixture(release: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(release)
}

fn mp4(release: &str, key: &str) -> Vec<u8> {
    std::fs::read(fixture(release).join(format!("dataset/videos/{key}/chunk-000/file-000.mp4")))
        .unwrap()
}

fn sha(b: &[u8]) -> String {
    Sha256::digest(b)
        .iter()
        .map(|x| format!("{x:02x}"))
        .collect()
}

/// One frame as LeRobot's loader returns it: (sha256, mean value).
type Decoded = (String, f64);

/// LeRobot's decoded frames, [frame][camera], and the states.
fn lerobot_frames(release: &str) -> (Vec<[Decoded; 2]>, Vec<f32>) {
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture(release).join("decoded.json")).unwrap(),
    )
    .unwrap();
    let frames: Vec<[Decoded; 2]> = j["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            let cam = |c: usize| {
                (
                    row[c]["sha256"].as_str().unwrap().to_string(),
                    row[c]["mean"].as_f64().unwrap(),
                )
            };
            [cam(0), cam(1)]
        })
        .collect();
    assert_eq!(frames.len(), 18);
    let states = j["states"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
        })
        .collect();
    (frames, states)
}

fn mean(b: &[u8]) -> f64 {
    b.iter().map(|&x| x as f64).sum::<f64>() / b.len() as f64
}

/// Every frame of both cameras, decoded by wrist (the MP4 demuxer, rav1d, the swscale
/// arithmetic), equals the frame LeRobot's loader returns, byte for byte (sha256), for both
/// releases' files.
#[test]
fn decoded_frames_equal_lerobots() {
    for release in RELEASES {
        let (want, _) = lerobot_frames(release);
        for (c, key) in KEYS.iter().enumerate() {
            let file = mp4(release, key);
            let t = parse_mp4(&file).unwrap();
            assert_eq!((t.codec.as_str(), t.width, t.height), ("av01", 96, 96));
            assert_eq!(t.samples.len(), 18);
            assert!(t.samples[0].sync);
            // in reverse order too: decoding restarts at the sync sample before each frame
            let ts: Vec<f64> = (0..18).rev().map(|i| i as f64 / 10.0).collect();
            let frames = decode_frames(&file, &t, &ts, 1e-4).unwrap();
            for (k, f) in frames.iter().enumerate() {
                let i = 17 - k;
                assert_eq!(
                    (sha(&f.rgb), f.height, f.width),
                    (want[i][c].0.clone(), 96, 96),
                    "{release} {key} frame {i}: mean {} vs LeRobot's {}",
                    mean(&f.rgb),
                    want[i][c].1
                );
            }
        }
    }
}

/// `read_dataset` on the video datasets: their cameras (sorted by key), every frame equal to
/// LeRobot's and the states bit for bit; the CLI's sampling (every 4th frame) takes frames
/// 0, 4, …, 16 across the two episodes (the second's from its own place in the MP4).
/// Calibrating the two-camera golden case (cameras scene and gripper, one encoder each) from
/// the folder gives the blob the same frames in a safetensors file give.
#[test]
fn video_dataset_reads_as_lerobot_loads_it_and_calibrates() {
    let c = materialize("two-cameras-separate").unwrap();
    let conv = |frames| calibrated_i8(&c, frames).unwrap();
    for release in RELEASES {
        let (want, states) = lerobot_frames(release);
        let root = fixture(release).join("dataset");
        let d = read_dataset(&root, 1, 100).unwrap();
        assert_eq!((d.len(), d.views, d.hw), (18, 2, (96, 96)));
        assert_eq!(
            d.keys,
            ["observation.images.gripper", "observation.images.scene"]
        );
        let frame = |i: usize, v: usize| &d.images[(2 * i + v) * FL..(2 * i + v + 1) * FL];
        for (i, w) in want.iter().enumerate() {
            assert_eq!(sha(frame(i, 1)), w[0].0, "{release} frame {i} scene");
            assert_eq!(sha(frame(i, 0)), w[1].0, "{release} frame {i} gripper");
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&d.states), bits(&states), "{release}");
        let cli = read_calibration(&root).unwrap();
        assert_eq!(cli.len(), 5);
        let pick = [0usize, 4, 8, 12, 16];
        for (k, &i) in pick.iter().enumerate() {
            assert!(cli.images[(2 * k + 1) * FL..(2 * k + 2) * FL] == *frame(i, 1));
        }
        // the same frames, unnamed, in the policy's camera order (scene, gripper)
        let img: Vec<u8> = pick
            .iter()
            .flat_map(|&i| [frame(i, 1), frame(i, 0)].concat())
            .collect();
        let sts: Vec<u8> = pick
            .iter()
            .flat_map(|&i| {
                d.states[2 * i..2 * i + 2]
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
            })
            .collect();
        let tmp = tempfile::tempdir().unwrap();
        let st = tmp.path().join("frames.safetensors");
        safetensors::tensor::serialize_to_file(
            vec![
                (
                    "obs.image".to_string(),
                    TensorView::new(Dtype::U8, vec![5, 2, 96, 96, 3], &img).unwrap(),
                ),
                (
                    "obs.state".to_string(),
                    TensorView::new(Dtype::F32, vec![5, 2], &sts).unwrap(),
                ),
            ],
            None,
            &st,
        )
        .unwrap();
        let a = conv(cli);
        let b = conv(read_frames(&st).unwrap());
        assert!(a.calibrated > 0);
        assert!(a.blob == b.blob, "{release}: blobs differ");
    }
}

/// Bad video input is a typed error, never a panic: a truncated MP4, another codec, a timestamp
/// with no frame near it, a video feature without `video_path`, and (for the demuxer and the
/// decoder) every truncation and a spread of flipped bytes.
#[test]
fn bad_video_input_gives_typed_errors() {
    let file = mp4(RELEASES[0], KEYS[0]);
    let t = parse_mp4(&file).unwrap();
    assert!(matches!(
        decode_frames(&file, &t, &[5.0], 1e-4),
        Err(VideoError::Timestamp { frames: 18, .. })
    ));
    // another codec: rename the sample entry
    let stsd = file.windows(4).position(|w| w == b"stsd").unwrap();
    let at = stsd + file[stsd..].windows(4).position(|w| w == b"av01").unwrap();
    let mut h264 = file.clone();
    h264[at..at + 4].copy_from_slice(b"avc1");
    assert_eq!(parse_mp4(&h264), Err(VideoError::Codec("avc1".into())));
    // a truncated file (its last box, the coded data, cut short)
    let cut = &file[..file.len() - 100];
    assert!(matches!(parse_mp4(cut), Err(VideoError::Container(_))));
    // a chunk offset pointing past the end of the file
    let stco = file.windows(4).position(|w| w == b"stco").unwrap();
    let mut far = file.clone();
    far[stco + 12..stco + 16].copy_from_slice(&0x7fff_0000u32.to_be_bytes());
    let tf = parse_mp4(&far).unwrap();
    assert!(matches!(
        decode_frames(&far, &tf, &[0.0], 1e-4),
        Err(VideoError::Container(_))
    ));
    // the demuxer on every truncation, the decoder on flipped bytes of the coded data
    for n in 0..file.len() {
        if let Ok(t) = parse_mp4(&file[..n]) {
            let _ = decode_frames(&file[..n], &t, &[0.0, 0.5], 1e-4);
        }
    }
    let mdat = file.windows(4).position(|w| w == b"mdat").unwrap() + 4;
    let flips: usize = std::env::var("WRIST_VIDEO_FLIPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    let mut errors = 0;
    for k in 0..flips {
        let mut f = file.clone();
        let i = mdat + (k * 7919) % (file.len() - mdat);
        f[i] ^= 0x5a;
        errors += decode_frames(&f, &t, &[0.0, 0.1, 0.9], 1e-4).is_err() as usize;
    }
    println!("{flips} single-byte corruptions of the coded data: {errors} decode errors, the rest decoded");
    // a temporal unit missing from the middle (a lost frame: memorysafety/rav1d#1497's case)
    for lost in 1..17 {
        let mut gap = t.clone();
        gap.samples.remove(lost);
        let ts: Vec<f64> = (0..17).map(|i| gap.time_s(i)).collect();
        let _ = decode_frames(&file, &gap, &ts, 1e-4);
    }
    // the dataset: a video feature without video_path
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    copy_dir(&fixture(RELEASES[0]).join("dataset"), &root);
    let info_p = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_p).unwrap()).unwrap();
    info["video_path"] = serde_json::Value::Null;
    std::fs::write(&info_p, info.to_string()).unwrap();
    let e = read_calibration(&root).unwrap_err();
    assert!(
        matches!(e.downcast_ref::<DatasetError>(), Some(DatasetError::Unsupported { why, .. }) if why.contains("video_path")),
        "{e:#}"
    );
    // a truncated MP4 in the dataset: a read error naming the file
    std::fs::write(
        &info_p,
        std::fs::read(fixture(RELEASES[0]).join("dataset/meta/info.json")).unwrap(),
    )
    .unwrap();
    let p = root.join("videos/observation.images.scene/chunk-000/file-000.mp4");
    std::fs::write(&p, &file[..file.len() / 2]).unwrap();
    let e = read_calibration(&root).unwrap_err();
    assert!(
        matches!(e.downcast_ref::<DatasetError>(), Some(DatasetError::Read { path, .. }) if path.ends_with("file-000.mp4")),
        "{e:#}"
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// Decoding cost, for the docs: `WRIST_VIDEO_DATASET=<folder> cargo test --release -p
/// wrist-tests --test video_dataset -- --ignored --nocapture time_a_video_dataset` reads the
/// CLI's calibration sample (every 4th frame, at most 64) of a video dataset and reports the
/// time.
#[test]
#[ignore]
fn time_a_video_dataset() {
    let Some(root) = std::env::var_os("WRIST_VIDEO_DATASET") else {
        return;
    };
    let t = std::time::Instant::now();
    let d = read_calibration(Path::new(&root)).unwrap();
    println!(
        "{} frames of {} cameras at {}x{} in {:.2} s",
        d.len(),
        d.views,
        d.hw.0,
        d.hw.1,
        t.elapsed().as_secs_f64()
    );
}
