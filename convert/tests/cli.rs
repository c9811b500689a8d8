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
    // plain i8 only when asked for by name
    let i8_blob = tmp.path().join("p-i8.blob");
    let plain = |extra: &[&str]| {
        let mut a = vec![
            "convert",
            model.to_str().unwrap(),
            "-o",
            i8_blob.to_str().unwrap(),
            "--weights",
            "i8",
        ];
        a.extend_from_slice(extra);
        wrist(&a)
    };
    let o = plain(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--calibrate") && err.contains("--uncalibrated"),
        "{err}"
    );
    assert!(!i8_blob.exists(), "a refused conversion writes nothing");
    let o = plain(&["--uncalibrated"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("rounded to i8 plainly"));
    let o = wrist(&["inspect", blob.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        text.contains("MACs per denoising step (UNet, LeRobot count): 19,230,720"),
        "{text}"
    );
    assert!(text.contains("arena:"), "{text}");
    // whole-step schedules share the header's arena; pausing inside UNet steps needs its own
    let planned = text
        .split("arena: ")
        .nth(1)
        .and_then(|t| t.split(" bytes planned").next())
        .expect("arena line");
    assert!(
        text.contains(&format!(
            "per schedule: synchronous and chunk-ahead by whole DDIM steps {planned} bytes"
        )),
        "{text}"
    );
    let cfg = wrist_runtime::blob::Blob::parse(&std::fs::read(&blob).unwrap())
        .unwrap()
        .header
        .model;
    let ops = wrist_runtime::arena::plan_for(&cfg, wrist_runtime::arena::Pauses::Ops);
    let ops_bytes = ops.total_bytes.to_string();
    let grouped: String = {
        // 646896 → 646,896
        let d = ops_bytes.as_bytes();
        let mut o = String::new();
        for (i, c) in d.iter().enumerate() {
            if i > 0 && (d.len() - i).is_multiple_of(3) {
                o.push(',');
            }
            o.push(*c as char);
        }
        o
    };
    assert!(
        text.contains(&format!(
            "chunk-ahead by MACs (paused inside UNet steps) {grouped} bytes"
        )),
        "{text}"
    );
    // the budget planner: measure here, save the table, plan from the file for two periods
    let costs = tmp.path().join("costs.json");
    let o = wrist(&[
        "plan",
        blob.to_str().unwrap(),
        "--reps",
        "2",
        "--save-costs",
        costs.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("chunk-ahead: UNet ops up to"), "{text}");
    let file: wrist_convert::budget::CostFile =
        serde_json::from_str(&std::fs::read_to_string(&costs).unwrap()).unwrap();
    assert_eq!(file.unet_ops.len(), ops.unet_ops);
    assert_eq!(file.reps, 2);
    let o = wrist(&[
        "plan",
        blob.to_str().unwrap(),
        "--costs",
        costs.to_str().unwrap(),
        "--period-ms",
        "0.001",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("chunk-ahead: no schedule fits: one encoder run"),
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

#[test]
fn sign_with_counter_and_policy_id_then_inspect_trust() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n).to_str().unwrap().to_string();
    let ok = |o: std::process::Output| {
        assert!(
            o.status.success(),
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    ok(wrist(&["synth", "-o", &p("ckpt"), "--down-dims", "8,16"]));
    ok(wrist(&["convert", &p("ckpt"), "-o", &p("b.blob")]));
    ok(wrist(&["keygen", "-o", &p("owner")]));
    ok(wrist(&["keygen", "-o", &p("other")]));
    // --counter is required: a signature without a counter is never made by accident
    let o = wrist(&["sign", &p("b.blob"), "--key", &p("owner.key")]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--counter"));
    let sign = |id: &str| {
        wrist(&[
            "sign",
            &p("b.blob"),
            "--key",
            &p("owner.key"),
            "--counter",
            "2",
            "--policy-id",
            id,
        ])
    };
    assert!(
        !sign("0123456789abcdefg").status.success(),
        "a 17-byte identity is refused"
    );
    let out = ok(sign("tiny"));
    assert!(out.contains("security counter 2"), "{out}");
    let out = ok(wrist(&["inspect", &p("b.blob")]));
    assert!(out.contains("counter     2"), "{out}");
    assert!(out.contains("policy id   \"tiny\""), "{out}");
    assert!(out.contains("128-byte signature section"), "{out}");
    let trust = |extra: &[&str]| {
        let mut a = vec![
            "inspect".to_string(),
            p("b.blob"),
            "--trust".into(),
            p("owner.pub"),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        wrist(&a)
    };
    let out = ok(trust(&["--min-counter", "2", "--policy-id", "tiny"]));
    assert!(out.contains("trusted     yes"), "{out}");
    for (extra, want) in [
        (vec!["--min-counter", "3"], "below this device's minimum 3"),
        (vec!["--revoked", &p("owner.pub")], "revoked"),
        (vec!["--policy-id", "pusht"], "another policy identity"),
    ] {
        let o = trust(&extra);
        let text = String::from_utf8_lossy(&o.stdout);
        assert_eq!(o.status.code(), Some(1), "{extra:?}: {text}");
        assert!(
            text.contains("trusted     NO") && text.contains(want),
            "{extra:?}: {text}"
        );
    }
    // convert --sign takes the counter too (and needs it)
    let o = wrist(&[
        "convert",
        &p("ckpt"),
        "-o",
        &p("c.blob"),
        "--sign",
        &p("owner.key"),
    ]);
    assert!(!o.status.success());
    ok(wrist(&[
        "convert",
        &p("ckpt"),
        "-o",
        &p("c.blob"),
        "--sign",
        &p("owner.key"),
        "--counter",
        "5",
    ]));
    let o = wrist(&["inspect", &p("c.blob"), "--trust", &p("other.pub")]);
    assert_eq!(o.status.code(), Some(1));
    let out = ok(wrist(&[
        "inspect",
        &p("c.blob"),
        "--trust",
        &p("owner.pub"),
        "--min-counter",
        "5",
    ]));
    assert!(out.contains("counter 5 ≥ minimum 5"), "{out}");
}

#[test]
fn plan_takes_a_policy_without_a_camera_and_prints_the_integrity_cycle() {
    let tmp = tempfile::tempdir().unwrap();
    let blob = tmp.path().join("state.blob");
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pusht-state");
    let o = wrist(&[
        "convert",
        ckpt.to_str().unwrap(),
        "-o",
        blob.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = wrist(&[
        "plan",
        blob.to_str().unwrap(),
        "--reps",
        "1",
        "--scrub-bytes",
        "65536",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // 17,670,924 bytes in 64 KiB segments
    assert!(
        out.contains("integrity re-check: 65536 bytes per control step, the whole blob (17670924 bytes) every 270 control steps"),
        "{out}"
    );
}

/// `wrist export-lerobot`: the LeRobot policy folder of the plugin (config.json with the blob's
/// features and shapes, a copy of the blob, the trust keys), and its refusals.
#[test]
fn export_lerobot_writes_a_plugin_folder_and_checks_trust() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pusht-state");
    let tmp = tempfile::tempdir().unwrap();
    let blob = tmp.path().join("p.blob");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let out = wrist(&["convert", &s(&model), "-o", &s(&blob)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let dir = tmp.path().join("policy");
    let out = wrist(&["export-lerobot", &s(&blob), &s(&dir)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read(dir.join("policy.blob")).unwrap(),
        std::fs::read(&blob).unwrap()
    );
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(c["type"], "wrist");
    assert_eq!(c["blob"], "policy.blob");
    assert_eq!(c["noise"], "torch");
    assert_eq!(
        (&c["n_obs_steps"], &c["horizon"], &c["n_action_steps"]),
        (&2.into(), &16.into(), &8.into())
    );
    // the features of the checkpoint the blob came from, as LeRobot wrote them
    let orig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("config.json")).unwrap()).unwrap();
    assert_eq!(c["input_features"], orig["input_features"]);
    assert_eq!(c["output_features"], orig["output_features"]);
    assert_eq!(c["trusted_keys"], serde_json::json!([]));

    // with trust: an unsigned blob is refused, a signed one exported with its key copied
    let key = tmp.path().join("k");
    assert!(wrist(&["keygen", "-o", &s(&key)]).status.success());
    let pubk = key.with_extension("pub");
    let refused = wrist(&[
        "export-lerobot",
        &s(&blob),
        &s(&tmp.path().join("x")),
        "--trust",
        &s(&pubk),
    ]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("not signed"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(
        !tmp.path().join("x").exists(),
        "nothing is written for a refused blob"
    );
    let signed = tmp.path().join("signed.blob");
    let out = wrist(&[
        "sign",
        &s(&blob),
        "--key",
        &s(&key.with_extension("key")),
        "--counter",
        "3",
        "-o",
        &s(&signed),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let low = wrist(&[
        "export-lerobot",
        &s(&signed),
        &s(&tmp.path().join("y")),
        "--trust",
        &s(&pubk),
        "--min-counter",
        "4",
    ]);
    assert!(!low.status.success());
    assert!(String::from_utf8_lossy(&low.stderr).contains("counter"));
    let dir2 = tmp.path().join("signed-policy");
    let out = wrist(&[
        "export-lerobot",
        &s(&signed),
        &s(&dir2),
        "--trust",
        &s(&pubk),
        "--min-counter",
        "3",
        "--noise",
        "wrist",
        "--seed",
        "9",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir2.join("config.json")).unwrap()).unwrap();
    let k0 = c["trusted_keys"][0].as_str().unwrap();
    assert_eq!(
        std::fs::read(dir2.join(k0)).unwrap(),
        std::fs::read(&pubk).unwrap()
    );
    assert_eq!(
        (&c["min_counter"], &c["noise"], &c["seed"]),
        (&3.into(), &"wrist".into(), &9.into())
    );
    // revocation options need --trust
    assert!(!wrist(&[
        "export-lerobot",
        &s(&blob),
        &s(&tmp.path().join("z")),
        "--min-counter",
        "1"
    ])
    .status
    .success());
}
