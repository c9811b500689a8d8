//! The soak, short: 20 episodes (6,000 control ticks) of the small default policy, run by the
//! `firmware-sim soak` binary in two processes at once. Each must pass its checks (no heap
//! allocation during control, arena guards intact, blob unchanged, no memory growth) and the two
//! must be bit-identical (same digest over every action, coverage and block pose). The
//! 1,000-episode run is documented in docs/robustness.md.

use firmware_sim::soak::SoakReport;
use std::process::Command;
use wrist_convert::{convert_dir, wgen, ConvertOptions};

#[test]
fn soak_20_episodes_in_two_processes_is_clean_and_bit_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("ckpt");
    wgen::synth_pusht_checkpoint(&ck, &[64, 128, 256], 1).unwrap();
    let c = convert_dir(
        &ck,
        &ConvertOptions {
            ddim_steps: Some(10),
            ..Default::default()
        },
    )
    .unwrap();
    let blob = tmp.path().join("small.blob");
    std::fs::write(&blob, &c.blob).unwrap();
    let exe = env!("CARGO_BIN_EXE_firmware-sim");
    let children: Vec<_> = (0..2)
        .map(|i| {
            let report = tmp.path().join(format!("soak{i}.json"));
            let child = Command::new(exe)
                .args(["soak", "--episodes", "20", "--blob"])
                .arg(&blob)
                .arg("--report")
                .arg(&report)
                .spawn()
                .expect("firmware-sim runs");
            (child, report)
        })
        .collect();
    let mut digests = Vec::new();
    for (mut child, report) in children {
        let st = child.wait().unwrap();
        assert!(st.success(), "soak process failed: {st:?}");
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        assert_eq!(r["episodes"], 20);
        assert_eq!(r["heap_allocations_during_control"], 0);
        assert_eq!(r["arena_guard_intact"], true);
        assert_eq!(r["blob_sha256_before"], r["blob_sha256_after"]);
        assert_eq!(r["blocks"].as_array().unwrap().len(), 10);
        assert!(r["control_steps"].as_u64().unwrap() >= 20 * 100);
        digests.push(r["digest"].as_str().unwrap().to_string());
    }
    assert_eq!(digests[0], digests[1], "two processes, bit-identical runs");
}

#[test]
fn soak_checks_fail_when_they_should() {
    let ok = SoakReport {
        episodes: 1,
        control_steps: 300,
        seed: 0,
        blocks: vec![],
        heap_allocations_during_control: 0,
        arena_bytes: 1,
        arena_guard_intact: true,
        blob_sha256_before: "a".into(),
        blob_sha256_after: "a".into(),
        rss_growth_bytes: 0,
        rss_allowance_bytes: 10,
        first_decile: Default::default(),
        last_decile: Default::default(),
        deadline_misses: 0,
        deadline_us: 1,
        digest: String::new(),
    };
    assert!(ok.failures().is_empty());
    let bad = [
        SoakReport {
            heap_allocations_during_control: 1,
            ..ok.clone()
        },
        SoakReport {
            arena_guard_intact: false,
            ..ok.clone()
        },
        SoakReport {
            blob_sha256_after: "b".into(),
            ..ok.clone()
        },
        SoakReport {
            rss_growth_bytes: 11,
            ..ok.clone()
        },
    ];
    for b in bad {
        assert_eq!(b.failures().len(), 1, "{b:?}");
    }
}
