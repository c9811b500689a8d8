//! Golden tests against the real LeRobot 0.6.1 (fixtures made by tests/reference/): convert each
//! case's checkpoint (weights regenerated from the skeleton), run the closed rollout, compare
//! features, global_cond, chunks and actions with the acceptance bounds.

use wrist_tests::{assert_within, materialize, run_golden, run_golden_with};

fn golden(case: &str) {
    let c = materialize(case).expect("fixture rebuilds");
    let (e, b, _) = run_golden(&c.model_dir(), &c.io_path()).expect("rollout runs");
    assert_within(case, &e, &b);
}

#[test]
fn pusht_small() {
    golden("pusht-small");
}
#[test]
fn pusht_variant() {
    golden("pusht-variant");
}
#[test]
fn pusht_batchnorm() {
    golden("pusht-batchnorm");
}
#[test]
fn obs3_h32_k3() {
    golden("obs3-h32-k3");
}
#[test]
fn nonsquare_crop() {
    golden("nonsquare-crop");
}
#[test]
fn no_crop() {
    golden("no-crop");
}
#[test]
fn two_level() {
    golden("two-level");
}
#[test]
fn noclip_ddim5() {
    golden("noclip-ddim5");
}

/// The full Push-T size (down_dims 512, 1024, 2048; 262.7 M parameters, a 1.05 GB checkpoint
/// generated at test time). Slow: `cargo test --release -p wrist-tests --test golden_policy -- --ignored`.
#[test]
#[ignore]
fn pusht_full() {
    golden("pusht-full");
}

/// Feature caching (each frame encoded once, frames the next chunk uses encoded in the call they
/// arrive: look-ahead) gives actions identical, bit for bit, to the re-encoding path (LeRobot's:
/// every queued frame encoded for every chunk), on golden cases. The encoder runs: with the
/// cache, one per distinct frame a chunk uses, plus the look-ahead frames of the last
/// n_obs_steps − 1 calls when the rollout ends just before a chunk (both rollouts do: 5 + 1 and
/// 4 + 2); without it, n_obs_steps per chunk.
#[test]
fn feature_cache_equals_reencoding() {
    for (case, cached, reencoded) in [("pusht-small", 5 + 1, 6), ("obs3-h32-k3", 4 + 2, 6)] {
        let c = materialize(case).unwrap();
        let (e1, b, on) = run_golden_with(&c.model_dir(), &c.io_path(), true).unwrap();
        let (_, _, off) = run_golden_with(&c.model_dir(), &c.io_path(), false).unwrap();
        assert_within(case, &e1, &b);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&on.action), bits(&off.action), "{case}: actions");
        assert_eq!(bits(&on.chunk), bits(&off.chunk), "{case}: chunks");
        assert_eq!(bits(&on.features), bits(&off.features), "{case}: features");
        assert_eq!(
            (on.frames_encoded, off.frames_encoded),
            (cached, reencoded),
            "{case}: encoder runs"
        );
    }
}
