//! The `wrist` CLI end to end on the pusht-small golden case: convert → inspect → run, and the
//! refusals of `run` (ddim_steps mismatch).

use std::path::Path;
use std::process::Command;

fn wrist(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_wrist"))
        .args(args)
        .output()
        .expect("wrist runs")
}

fn f32s(st: &safetensors::SafeTensors<'_>, k: &str) -> Vec<f32> {
    st.tensor(k)
        .unwrap()
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn convert_inspect_run() {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/policy/pusht-small");
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("pretrained_model");
    std::fs::create_dir_all(&model).unwrap();
    for f in std::fs::read_dir(fx.join("pretrained_model")).unwrap() {
        let f = f.unwrap();
        let n = f.file_name().to_string_lossy().to_string();
        if n.ends_with(".json") || n.starts_with("policy_") {
            std::fs::copy(f.path(), model.join(&n)).unwrap();
        }
    }
    let skel = std::fs::read(fx.join("pretrained_model/model.skeleton")).unwrap();
    std::fs::write(
        model.join("model.safetensors"),
        wrist_convert::wgen::materialize(&skel, 1).unwrap(),
    )
    .unwrap();
    let blob = tmp.path().join("p.blob");
    let o = wrist(&[
        "convert",
        model.to_str().unwrap(),
        "-o",
        blob.to_str().unwrap(),
        "--ddim-steps",
        "10",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = wrist(&["inspect", blob.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        text.contains("MACs per denoising step (UNet, LeRobot count): 19,230,720"),
        "{text}"
    );
    assert!(text.contains("arena:"), "{text}");
    // the arena is the same under both schedules (a chunk in progress needs no more memory)
    let planned = text
        .split("arena: ")
        .nth(1)
        .and_then(|t| t.split(" bytes planned").next())
        .expect("arena line");
    assert!(
        text.contains(&format!(
            "per schedule: synchronous {planned} bytes, chunk-ahead {planned} bytes"
        )),
        "{text}"
    );
    let out = tmp.path().join("out.safetensors");
    let io = fx.join("io.safetensors");
    let o = wrist(&[
        "run",
        blob.to_str().unwrap(),
        "--inputs",
        io.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ob = std::fs::read(&out).unwrap();
    let ib = std::fs::read(&io).unwrap();
    let (os, is) = (
        safetensors::SafeTensors::deserialize(&ob).unwrap(),
        safetensors::SafeTensors::deserialize(&ib).unwrap(),
    );
    for (k, bound) in [
        ("action", 0.05f32),
        ("chunk", 1e-4),
        ("features", 1e-4),
        ("global_cond", 1e-4),
    ] {
        let (a, b) = (f32s(&os, k), f32s(&is, &format!("expected.{k}")));
        assert_eq!(
            os.tensor(k).unwrap().shape(),
            is.tensor(&format!("expected.{k}")).unwrap().shape(),
            "{k}"
        );
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(err <= bound, "{k}: {err}");
    }
    // A blob with another step count is refused with a message that says what to do.
    let blob8 = tmp.path().join("p8.blob");
    assert!(wrist(&[
        "convert",
        model.to_str().unwrap(),
        "-o",
        blob8.to_str().unwrap(),
        "--ddim-steps",
        "8"
    ])
    .status
    .success());
    let o = wrist(&[
        "run",
        blob8.to_str().unwrap(),
        "--inputs",
        io.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--ddim-steps 10"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A corrupt blob is refused with the runtime's message.
    let mut b = std::fs::read(&blob).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0xff;
    std::fs::write(&blob, &b).unwrap();
    let o = wrist(&["inspect", blob.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("checksum"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
