//! The freestanding firmware image (firmware-sim/image: #![no_std], #![no_main], no libc, no
//! heap, static arena, painted stack) is built, run on a blob, and must print exactly the
//! actions the host runtime computes for the same blob and fixed inputs. It runs only blobs signed
//! by the key it embeds (`firmware-sim/image/trusted.pub`, the test key): unsigned blobs, blobs
//! signed by another key or by the key it revoked, altered bytes and blobs older than its minimum
//! security counter are refused with the runtime's typed error.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

fn build_image() -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware-sim/image");
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(&dir).args(["build", "--release", "-q"]);
    for (k, _) in std::env::vars() {
        if k.starts_with("CARGO_") || k == "RUSTFLAGS" || k == "RUSTC_WRAPPER" {
            cmd.env_remove(k);
        }
    }
    let st = cmd.status().expect("cargo runs");
    assert!(st.success(), "building the firmware image failed");
    dir.join("target/x86_64-unknown-linux-gnu/release/wrist-firmware-image")
}

fn run_image(exe: &Path, blob: &[u8]) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("image runs");
    child.stdin.take().unwrap().write_all(blob).unwrap();
    let out = child.wait_with_output().unwrap();
    (out.status, String::from_utf8_lossy(&out.stdout).to_string())
}

#[test]
fn firmware_image_matches_host_runtime() {
    let exe = build_image();
    // The image embeds the test key's public half.
    let embedded = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware-sim/image/trusted.pub"),
    )
    .unwrap();
    let test_key = wrist_tests::test_signing_key();
    assert_eq!(
        embedded,
        wrist_convert::sign::public_key_file_bytes(&test_key.public())
    );
    // ... and its secret half is committed beside it (for the README's tour), as the same key.
    let committed = wrist_convert::sign::SigningKey::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware-sim/image/test.key"),
    )
    .unwrap();
    assert_eq!(committed.public(), test_key.public());
    let (_tmp, unsigned) = wrist_tests::tiny_checkpoint().unwrap();
    let meta = |counter| wrist_convert::sign::SignMeta::new(counter, Some("tiny")).unwrap();
    // The image's minimum security counter is 1.
    let blob = wrist_convert::sign::sign_blob(&unsigned, &test_key, &meta(1)).unwrap();
    let older = wrist_convert::sign::sign_blob(&unsigned, &test_key, &meta(0)).unwrap();

    // Refused: unsigned, signed by another key, one weight byte altered (CRC fixed up), an
    // older blob (counter below the image's minimum).
    let other =
        wrist_convert::sign::sign_blob(&unsigned, &wrist_tests::other_signing_key(), &meta(1))
            .unwrap();
    let revoked =
        wrist_convert::sign::sign_blob(&unsigned, &wrist_tests::revoked_signing_key(), &meta(1))
            .unwrap();
    // the image's revoked.pub is that key's public half
    assert_eq!(
        std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware-sim/image/revoked.pub")
        )
        .unwrap(),
        wrist_convert::sign::public_key_file_bytes(&wrist_tests::revoked_signing_key().public())
    );
    let mut altered = blob.clone();
    let s = unsigned.len();
    altered[s / 2] ^= 0x08;
    wrist_tests::fix_crc(&mut altered[..s]);
    for (what, bad, want) in [
        (
            "unsigned",
            &unsigned,
            wrist_runtime::Error::Unsigned.to_string(),
        ),
        (
            "another key",
            &other,
            wrist_runtime::Error::UntrustedSigner {
                key_id: wrist_runtime::signature::key_id(
                    &wrist_tests::other_signing_key().public(),
                ),
            }
            .to_string(),
        ),
        (
            "altered",
            &altered,
            wrist_runtime::Error::BadSignature.to_string(),
        ),
        (
            "revoked (though listed as trusted)",
            &revoked,
            wrist_runtime::Error::RevokedSigner {
                key_id: wrist_runtime::signature::key_id(
                    &wrist_tests::revoked_signing_key().public(),
                ),
            }
            .to_string(),
        ),
        (
            "older",
            &older,
            wrist_runtime::Error::Rollback {
                counter: 0,
                minimum: 1,
            }
            .to_string(),
        ),
    ] {
        let (st, text) = run_image(&exe, bad);
        assert_eq!(st.code(), Some(1), "{what}: {text}");
        assert!(
            text.contains(&format!("error: {want}")),
            "{what}: image printed {text:?}"
        );
        assert!(!text.contains("action "), "{what}: ran anyway");
    }

    let (status, text) = run_image(&exe, &blob);
    println!("{text}");
    assert!(status.success(), "image exited with {:?}: {text}", status);
    let got: Vec<String> = text
        .lines()
        .filter(|l| l.starts_with("action "))
        .map(str::to_string)
        .collect();
    assert_eq!(
        got,
        wrist_tests::firmware_actions(&blob),
        "bit-exact actions"
    );
    let hw = text
        .lines()
        .find_map(|l| l.strip_prefix("stack high-water "))
        .expect("reports the stack");
    let bytes: usize = hw.split_whitespace().next().unwrap().parse().unwrap();
    assert!(bytes > 1000 && bytes < 1 << 20, "stack high-water {bytes}");
}
