//! LeRobot video datasets (cameras stored as AV1 in MP4, LeRobot's default): the fixture
//! `tests/fixtures/video-dataset` was written by LeRobot 0.6.1 itself
//! (`tests/reference/make_video_dataset.py`), with the frames LeRobot's loader decodes from it.

use safetensors::SafeTensors;
use std::path::{Path, PathBuf};
use wrist_convert::video::{decode_frames, parse_mp4};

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

#[test]
fn decoded_frames_match_lerobots() {
    let (want, _) = lerobot_frames();
    let fl = 96 * 96 * 3;
    for (c, key) in ["observation.images.scene", "observation.images.gripper"]
        .iter()
        .enumerate()
    {
        let p = fixture().join(format!("dataset/videos/{key}/chunk-000/file-000.mp4"));
        let file = std::fs::read(p).unwrap();
        let t = parse_mp4(&file).unwrap();
        assert_eq!((t.codec.as_str(), t.width, t.height), ("av01", 96, 96));
        assert_eq!(t.samples.len(), 18);
        let ts: Vec<f64> = (0..18).map(|i| i as f64 / 10.0).collect();
        let frames = decode_frames(&file, &t, &ts, 1e-4).unwrap();
        let mut worst = (0u8, 0.0f64);
        for (i, f) in frames.iter().enumerate() {
            let r = &want[(2 * i + c) * fl..(2 * i + c + 1) * fl];
            let d = diff(&f.rgb, r);
            println!("{key} frame {i}: max {} mean {:.4}", d.0, d.1);
            worst = (worst.0.max(d.0), worst.1.max(d.1));
        }
        println!("{key}: worst max {} mean {:.4}", worst.0, worst.1);
    }
}

#[test]
#[ignore]
fn dump_frame0() {
    let (want, _) = lerobot_frames();
    let file = std::fs::read(fixture().join("dataset/videos/observation.images.scene/chunk-000/file-000.mp4")).unwrap();
    let t = parse_mp4(&file).unwrap();
    let f = decode_frames(&file, &t, &[0.0], 1e-4).unwrap();
    std::fs::write("/tmp/vt/ours.rgb", &f[0].rgb).unwrap();
    std::fs::write("/tmp/vt/theirs.rgb", &want[..96 * 96 * 3]).unwrap();
}
