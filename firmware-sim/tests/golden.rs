//! Golden tests against gym-pusht 0.1.8 data copied into `tests/fixtures/pusht/` (made by
//! `shared/tools/make_pusht_golden.py`; no Python needed here).

use std::path::PathBuf;

use firmware_sim::golden::{self, quantile};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/pusht")
}

fn assert_all_pass(checks: &[golden::Check]) {
    for c in checks {
        println!("{c}");
    }
    for c in checks {
        assert!(c.pass, "{c}");
    }
}

#[test]
fn rng_vectors_bit_exact() {
    assert_all_pass(&golden::check_rng(&fixtures().join("rng_vectors.json")).unwrap());
}

#[test]
fn resets_equal_for_every_seed() {
    let c = golden::check_resets(&fixtures().join("resets.json")).unwrap();
    assert!(c[0].figures.starts_with("140 seeds, 0 sampled"), "{}", c[0]);
    assert_all_pass(&c);
}

#[test]
fn coverage_within_1e12() {
    assert_all_pass(&golden::check_coverage(&fixtures().join("coverage.json")).unwrap());
}

#[test]
fn render_cases_byte_equal() {
    let c = golden::check_renders(&fixtures()).unwrap();
    assert!(c[0].figures.contains("512 byte-equal 42/42"), "{}", c[0]);
    assert_all_pass(&c);
}

#[test]
fn trajectories_pusher_coverage_images_and_block_motion() {
    let dir = fixtures();
    let mut all_pos = Vec::new();
    let mut all_ang = Vec::new();
    let mut moving = Vec::new();
    for ep in 0..8 {
        let json = dir.join(format!("traj_{ep:02}.json"));
        let gz = dir.join(format!("traj_{ep:02}_obs96.u8.gz"));
        let r = golden::check_traj(&json, Some(&gz)).unwrap();
        assert_eq!(r.steps, 201);
        assert!(
            r.agent_max_err <= 1e-9,
            "ep {ep}: pusher {}",
            r.agent_max_err
        );
        assert!(
            r.coverage_max_err <= 1e-12,
            "ep {ep}: coverage {}",
            r.coverage_max_err
        );
        assert_eq!(r.terminated_bad, 0);
        assert_eq!((r.sha512_checked, r.obs_checked), (200, 201));
        assert!(
            r.sha512_bad.is_empty() && r.obs_bad.is_empty(),
            "ep {ep}: {:?} {:?}",
            r.sha512_bad,
            r.obs_bad
        );
        assert_all_pass(&golden::traj_checks(&format!("traj_{ep:02}"), &r));
        all_pos.extend(r.block.pos_err);
        all_ang.extend(r.block.ang_err);
        moving.extend(r.block.moving_pos_err);
    }
    assert_eq!(all_pos.len(), 1600);
    assert!(quantile(&all_pos, 0.5) <= golden::BLOCK_MEDIAN_PX);
    assert!(quantile(&all_pos, 0.9) <= golden::BLOCK_P90_PX);
    assert!(quantile(&all_ang, 0.5) <= golden::BLOCK_MEDIAN_RAD);
    assert!(quantile(&moving, 0.5) <= golden::BLOCK_MEDIAN_PX);
    assert!(quantile(&moving, 0.9) <= golden::BLOCK_P90_PX);
}

#[test]
fn check_dir_reads_any_subset() {
    // A folder holding only one small file is checked on its own.
    let tmp = std::env::temp_dir().join(format!("firmware-sim-subset-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::copy(
        fixtures().join("rng_vectors.json"),
        tmp.join("rng_vectors.json"),
    )
    .unwrap();
    let c = golden::check_dir(&tmp).unwrap();
    assert_eq!(c.len(), 1);
    assert!(c[0].pass);
    std::fs::remove_file(tmp.join("rng_vectors.json")).unwrap();
    assert!(
        golden::check_dir(&tmp).is_err(),
        "an empty folder is an error"
    );
    std::fs::remove_dir(&tmp).unwrap();
}
