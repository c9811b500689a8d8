//! LeRobot video datasets (cameras stored as AV1 in MP4, LeRobot's default): the fixture
//! `tests/fixtures/video-dataset` was written by LeRobot 0.6.1 itself
//! (`tests/reference/make_video_dataset.py`), with the frames LeRobot's loader decodes from it.

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::path::{Path, PathBuf};
use wrist_convert::calibrate::{read_calibration, read_dataset, read_frames};
use wrist_convert::dataset::DatasetError;
use wrist_convert::quant::WeightType;
use wrist_convert::video::{decode_frames, parse_mp4, VideoError};
use wrist_convert::{convert_dir, ConvertOptions};
use wrist_tests::materialize;

const KEYS: [&str; 2] = ["observation.images.scene", "observation.images.gripper"];
const FL: usize = 96 * 96 * 3;

fn mp4(key: &str) -> Vec<u8> {
    std::fs::read(fixture().join(format!("dataset/videos/{key}/chunk-000/file-000.mp4"))).unwrap()
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/video-dataset")
}

/// LeRobot's decoded frames [S, 2, 96, 96, 3] (cameras scene, gripper) and states [S, 2].
fn lerobot_frames() -> (Vec<u8>, Vec<f32>) {
    let b = std::fs::read(fixture().join("decoded.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&b).unwrap();
    let f = st.tensor("frames").unwrap();
    assert_eq!(f.shape(), [18, 2, 96, 96, 3]);
    let s = st.tensor("states").unwrap();
    let states = s
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (f.data().to_vec(), states)
}

/// (max, mean) absolute difference of two byte buffers.
fn diff(a: &[u8], b: &[u8]) -> (u8, f64) {
    assert_eq!(a.len(), b.len());
    let mut m = 0u8;
    let mut s = 0u64;
    for (x, y) in a.iter().zip(b) {
        let d = x.abs_diff(*y);
        m = m.max(d);
        s += d as u64;
    }
    (m, s as f64 / a.len() as f64)
}

/// Every frame of both cameras, decoded by wrist (the MP4 demuxer, rav1d, the swscale
/// arithmetic), equals the frame LeRobot's loader returns, byte for byte.
#[test]
fn decoded_frames_equal_lerobots() {
    let (want, _) = lerobot_frames();
    for (c, key) in KEYS.iter().enumerate() {
        let file = mp4(key);
        let t = parse_mp4(&file).unwrap();
        assert_eq!((t.codec.as_str(), t.width, t.height), ("av01", 96, 96));
        assert_eq!(t.samples.len(), 18);
        assert!(t.samples[0].sync);
        // in reverse order too: decoding restarts at the sync sample before each frame
        let ts: Vec<f64> = (0..18).rev().map(|i| i as f64 / 10.0).collect();
        let frames = decode_frames(&file, &t, &ts, 1e-4).unwrap();
        for (k, f) in frames.iter().enumerate() {
            let i = 17 - k;
            let r = &want[(2 * i + c) * FL..(2 * i + c + 1) * FL];
            let (m, mean) = diff(&f.rgb, r);
            assert_eq!((m, mean), (0, 0.0), "{key} frame {i}");
        }
    }
}

/// `read_dataset` on the video dataset: its cameras (sorted by key), every frame equal to
/// LeRobot's and the states bit for bit; the CLI's sampling (every 4th frame) takes frames
/// 0, 4, …, 16 across the two episodes (the second's from its own place in the MP4).
#[test]
fn video_dataset_reads_as_lerobot_loads_it() {
    let (want, states) = lerobot_frames();
    let d = read_dataset(&fixture().join("dataset"), 1, 100).unwrap();
    assert_eq!((d.len(), d.views, d.hw), (18, 2, (96, 96)));
    assert_eq!(
        d.keys,
        ["observation.images.gripper", "observation.images.scene"]
    );
    for i in 0..18 {
        for (v, c) in [(0usize, 1usize), (1, 0)] {
            let got = &d.images[(2 * i + v) * FL..(2 * i + v + 1) * FL];
            assert!(
                got == &want[(2 * i + c) * FL..(2 * i + c + 1) * FL],
                "frame {i} {}",
                KEYS[c]
            );
        }
    }
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&d.states), bits(&states));
    let cli = read_calibration(&fixture().join("dataset")).unwrap();
    assert_eq!(cli.len(), 5);
    for (k, i) in [0usize, 4, 8, 12, 16].iter().enumerate() {
        assert!(
            cli.images[(2 * k + 1) * FL..(2 * k + 2) * FL] == want[(2 * i) * FL..(2 * i + 1) * FL]
        );
    }
}

/// Calibrating the two-camera golden case (cameras scene and gripper, one encoder each) from
/// the video dataset gives the blob that LeRobot's own decoded frames give (the same frames in
/// a safetensors file, in the policy's camera order).
#[test]
fn video_dataset_calibrates_like_lerobots_frames() {
    let (want, states) = lerobot_frames();
    let tmp = tempfile::tempdir().unwrap();
    let st = tmp.path().join("frames.safetensors");
    // the CLI's sample: every 4th frame
    let pick = [0usize, 4, 8, 12, 16];
    let img: Vec<u8> = pick
        .iter()
        .flat_map(|&i| want[2 * i * FL..(2 * i + 2) * FL].to_vec())
        .collect();
    let sts: Vec<u8> = pick
        .iter()
        .flat_map(|&i| {
            states[2 * i..2 * i + 2]
                .iter()
                .flat_map(|v| v.to_le_bytes())
        })
        .collect();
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
    let c = materialize("two-cameras-separate").unwrap();
    let conv = |frames| {
        convert_dir(
            &c.model_dir(),
            &ConvertOptions {
                ddim_steps: Some(10),
                weights: WeightType::I8,
                calibrate: Some(frames),
                ..Default::default()
            },
        )
        .unwrap()
    };
    let a = conv(read_calibration(&fixture().join("dataset")).unwrap());
    let b = conv(read_frames(&st).unwrap());
    assert!(a.calibrated > 0);
    assert!(a.blob == b.blob, "blobs differ");
}

/// Bad video input is a typed error, never a panic: a truncated MP4, another codec, a timestamp
/// with no frame near it, a video feature without `video_path`, and (for the demuxer and the
/// decoder) every truncation and a spread of flipped bytes.
#[test]
fn bad_video_input_gives_typed_errors() {
    let file = mp4(KEYS[0]);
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
    copy_dir(&fixture().join("dataset"), &root);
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
        std::fs::read(fixture().join("dataset/meta/info.json")).unwrap(),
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
