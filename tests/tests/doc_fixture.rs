//! The runtime's doctests run a real policy: `runtime/fixtures/tiny-state.blob` (117 KB), an
//! untrained environment-state policy (no camera; down_dims 8/16, step embedding 8, DDIM 4,
//! generator seed 1) signed by the repository's test key (counter 1, policy id "tiny"), and that
//! key, `runtime/fixtures/test-key.pub`. The runtime has no dev-dependencies, so the blob is
//! committed; this test checks that it is exactly what `wrist synth` + `wrist convert` +
//! `wrist sign` make of that policy today (`WRIST_BLESS=1` rewrites both files).

use wrist_convert::sign::{public_key_file_bytes, sign_blob, SignMeta};
use wrist_convert::wgen::{synth_checkpoint_with, SynthInputs};

#[test]
fn the_doctests_tiny_blob_is_what_the_converter_makes() {
    let tmp = tempfile::tempdir().unwrap();
    let inputs = SynthInputs {
        env_state: true,
        no_camera: true,
        step_embed_dim: Some(8),
        ..SynthInputs::default()
    };
    synth_checkpoint_with(tmp.path(), &[8, 16], "resnet18", 1, &inputs).unwrap();
    let c = wrist_convert::convert_dir(
        tmp.path(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(4),
            ..Default::default()
        },
    )
    .unwrap();
    let key = wrist_tests::test_signing_key();
    let blob = sign_blob(&c.blob, &key, &SignMeta::new(1, Some("tiny")).unwrap()).unwrap();
    let public = public_key_file_bytes(&key.public());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../runtime/fixtures");
    if std::env::var_os("WRIST_BLESS").is_some() {
        std::fs::write(dir.join("tiny-state.blob"), &blob).unwrap();
        std::fs::write(dir.join("test-key.pub"), &public).unwrap();
    }
    let committed = std::fs::read(dir.join("tiny-state.blob")).unwrap();
    assert_eq!(
        committed.len(),
        blob.len(),
        "runtime/fixtures/tiny-state.blob: size"
    );
    assert!(
        committed == blob,
        "runtime/fixtures/tiny-state.blob differs from what the converter makes: WRIST_BLESS=1 \
         cargo test --release -p wrist-tests --test doc_fixture"
    );
    assert_eq!(std::fs::read(dir.join("test-key.pub")).unwrap(), public);
}
