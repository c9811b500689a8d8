//! The portable kernel path computes the same bits on every target: Rust does not contract or
//! reorder floating point, and the portable kernels sum in a fixed order, so a golden rollout on
//! the portable path must give bit-identical actions, chunks and features on x86_64 and aarch64
//! (and anywhere else). The SHA-256 of each small golden case's outputs is kept in
//! `tests/fixtures/portable-digests.json`; this test recomputes them on the host it runs on —
//! `cargo test` on x86_64, `bash tests/arm/run.sh -p wrist-tests --test portable_bits` on aarch64
//! under qemu — and compares.
//!
//! The digests are this repository's own x86_64 output, not reference numbers (the golden tests
//! compare with LeRobot). A change to the portable kernels that reorders a sum changes them:
//! regenerate with `WRIST_WRITE_PORTABLE_DIGESTS=1 cargo test --release -p wrist-tests --test
//! portable_bits` on x86_64, after checking the golden tests still pass.

use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use wrist_runtime::kernels::{set_path, Path as KernelPath};
use wrist_tests::{materialize, run_golden, SMALL_GOLDEN_CASES};

fn digest(v: &[&[f32]]) -> String {
    let mut h = Sha256::new();
    for s in v {
        for x in *s {
            h.update(x.to_bits().to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn portable_path_bits_match_the_recorded_x86_64_digests() {
    assert!(
        set_path(KernelPath::Portable),
        "the portable path always exists"
    );
    let mut got = BTreeMap::new();
    for case in SMALL_GOLDEN_CASES {
        let c = materialize(case).expect("fixture rebuilds");
        let (_, _, out) = run_golden(&c.model_dir(), &c.io_path()).expect("rollout runs");
        got.insert(
            case.to_string(),
            digest(&[&out.action, &out.chunk, &out.features, &out.global_cond]),
        );
    }
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/portable-digests.json");
    if std::env::var_os("WRIST_WRITE_PORTABLE_DIGESTS").is_some() {
        assert_eq!(
            std::env::consts::ARCH,
            "x86_64",
            "the recorded digests are x86_64's"
        );
        std::fs::write(&file, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        println!("wrote {}", file.display());
        return;
    }
    let want: BTreeMap<String, String> =
        serde_json::from_str(&std::fs::read_to_string(&file).expect("digests fixture")).unwrap();
    println!("arch {}", std::env::consts::ARCH);
    for (case, d) in &got {
        println!("{case}: {d}");
    }
    assert_eq!(
        got, want,
        "portable-path bits differ from the x86_64 record"
    );
}
