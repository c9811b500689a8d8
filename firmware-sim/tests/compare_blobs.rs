//! `compare-blobs`: two identical blobs never diverge; `first_block_divergence` finds the first
//! step whose block positions are more than the tolerance apart.

use firmware_sim::device::{first_block_divergence, Episode};
use std::process::Command;
use wrist_convert::{convert_dir, wgen, ConvertOptions};

fn episode(poses: &[[f64; 3]]) -> Episode {
    Episode {
        seed: 0,
        steps: poses.len() as u32,
        final_coverage: 0.0,
        max_coverage: 0.0,
        success: false,
        coverage: vec![0.0; poses.len()],
        deadline_misses: 0,
        block_pose: poses.to_vec(),
        faults: Default::default(),
    }
}

#[test]
fn first_divergence_uses_position_distance() {
    let a = episode(&[[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [5.0, 5.0, 0.0]]);
    // step 1: 0.9 px apart (and a large angle difference, which does not count), step 2: 1.41 px
    let b = episode(&[[0.9, 0.0, 3.0], [2.0, 2.0, 0.0], [5.0, 5.0, 0.0]]);
    assert_eq!(first_block_divergence(&a, &b, 1.0), Some(1));
    assert_eq!(first_block_divergence(&a, &b, 1.5), None);
    assert_eq!(first_block_divergence(&a, &a, 0.0), None);
}

#[test]
fn identical_blobs_never_diverge() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("ck");
    wgen::synth_pusht_checkpoint(&ck, &[8, 16], 3).unwrap();
    let blob = convert_dir(
        &ck,
        &ConvertOptions {
            ddim_steps: Some(4),
            ..Default::default()
        },
    )
    .unwrap()
    .blob;
    let (a, b) = (tmp.path().join("a.blob"), tmp.path().join("b.blob"));
    std::fs::write(&a, &blob).unwrap();
    std::fs::write(&b, &blob).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("compare-blobs")
        .arg("--blob")
        .arg(&a)
        .arg("--blob-b")
        .arg(&b)
        .args(["--episodes", "2", "--seed", "7", "--max-steps", "10"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with(['7', '8']))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    for r in rows {
        let f: Vec<&str> = r.split_whitespace().collect();
        assert_eq!(f[1], "never", "{text}");
        assert_eq!(f[4], "+0.000", "{text}");
    }
    assert!(
        text.contains("median first-divergence step never (2 of 2 never diverged)"),
        "{text}"
    );
}
