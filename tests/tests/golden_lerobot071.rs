//! Golden tests against the real LeRobot 0.7.1: the cases of `tests/fixtures/policy-0.7.1/`,
//! made by `tests/reference/regenerate.sh` with `LEROBOT_RELEASE=0.7.1` (the same argument lists
//! as the 0.6.1 cases of `tests/fixtures/policy/`). Each case is converted and rolled out as
//! `golden_policy` does, with the same bounds; and where a case exists for both releases, the two
//! references are compared with each other (same inputs, same weights: their expected outputs
//! may differ only by float rounding, so they must agree within the same bounds).

use safetensors::SafeTensors;
use std::path::Path;
use wrist_tests::{
    assert_within, expected, fixture_cases, materialize_from, max_abs_diff, policy_fixtures,
    rebuild_shared_io, release_fixtures, run_golden, Bounds, Errors,
};

const RELEASE: &str = "0.7.1";

/// The committed 0.7.1 cases, all of which must be present (a case added later is tested too:
/// every case in the folder is).
const REQUIRED: [&str; 25] = [
    "pusht-small",
    "pusht-variant",
    "pusht-batchnorm",
    "obs3-h32-k3",
    "nonsquare-crop",
    "no-crop",
    "two-level",
    "noclip-ddim5",
    "linear-vpred",
    "scaled-linear-sample",
    "resize-crop",
    "camera-480x640",
    "env-state",
    "env-state-only",
    "quantiles",
    "two-cameras",
    "two-cameras-separate",
    "pusht-full",
    "quantile10",
    "arm-6dof",
    "resnet34",
    "resnet50",
    "resnet50-batchnorm",
    "resnet101",
    "resnet152",
];

/// The full-size case (its own `#[ignore]`d test below).
const NOT_GOLDEN: [&str; 1] = ["pusht-full"];

/// `versions.lerobot` of a case's meta.json.
fn lerobot_version(case_dir: &Path) -> String {
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case_dir.join("meta.json")).unwrap())
            .unwrap();
    meta["versions"]["lerobot"]
        .as_str()
        .unwrap_or("")
        .to_string()
}

/// The 0.7.1 cases (each made by LeRobot 0.7.1, as its meta.json says).
fn cases() -> Vec<String> {
    let root = release_fixtures(RELEASE);
    let cases = fixture_cases(&root).expect("tests/fixtures/policy-0.7.1");
    for c in &cases {
        assert_eq!(
            lerobot_version(&root.join(c)),
            RELEASE,
            "{c}: meta.json versions.lerobot"
        );
    }
    for r in REQUIRED {
        assert!(
            cases.iter().any(|c| c == r),
            "case {r} missing from tests/fixtures/policy-{RELEASE}"
        );
    }
    cases
}

fn golden(case: &str) -> (Errors, Bounds) {
    let root = release_fixtures(RELEASE);
    let c = materialize_from(&root, case).expect("fixture rebuilds");
    let (e, b, _) = run_golden(&c.model_dir(), &c.io_path()).expect("rollout runs");
    (e, b)
}

/// Every 0.7.1 case (but those in [`NOT_GOLDEN`]): wrist against LeRobot 0.7.1, features and
/// global_cond ≤ 1e-4, chunk ≤ 1e-4 · max(1, max|ref|), actions ≤ 0.05 px · max(1, max|ref|/512).
#[test]
fn golden_lerobot071_cases() {
    let mut failed = Vec::new();
    for case in cases() {
        if NOT_GOLDEN.contains(&case.as_str()) {
            continue;
        }
        let (e, b) = golden(&case);
        let ok = std::panic::catch_unwind(|| assert_within(&format!("{RELEASE} {case}"), &e, &b));
        if ok.is_err() {
            failed.push(case);
        }
    }
    assert!(failed.is_empty(), "outside the bounds: {failed:?}");
}

/// The full Push-T size, if its 0.7.1 case was generated. Slow (1 GB of weights): `cargo test
/// --release -p wrist-tests --test golden_lerobot071 -- --ignored`.
#[test]
#[ignore]
fn pusht_full() {
    if release_fixtures(RELEASE).join("pusht-full").is_dir() {
        let (e, b) = golden("pusht-full");
        assert_within(&format!("{RELEASE} pusht-full"), &e, &b);
    }
}

/// Both releases' checkpoints of `case`, rebuilt from their skeletons, hold the same tensors
/// (names, dtypes, shapes, bytes). The files differ: 0.7.1 saves with huggingface_hub's
/// `save_torch_state_dict`, whose header has `__metadata__ {"format": "pt"}`, so the
/// model.safetensors sha256 is not the same.
fn same_weights(case: &str) {
    let a = materialize_from(&policy_fixtures(), case).expect("0.6.1 fixture rebuilds");
    let b = materialize_from(&release_fixtures(RELEASE), case).expect("0.7.1 fixture rebuilds");
    let read =
        |c: &wrist_tests::Case| std::fs::read(c.model_dir().join("model.safetensors")).unwrap();
    let (ab, bb) = (read(&a), read(&b));
    let (sa, sb) = (
        SafeTensors::deserialize(&ab).unwrap(),
        SafeTensors::deserialize(&bb).unwrap(),
    );
    let mut na: Vec<_> = sa.names().into_iter().map(String::from).collect();
    let mut nb: Vec<_> = sb.names().into_iter().map(String::from).collect();
    na.sort();
    nb.sort();
    assert_eq!(na, nb, "{case}: tensor names differ between the releases");
    for n in &na {
        let (ta, tb) = (sa.tensor(n).unwrap(), sb.tensor(n).unwrap());
        assert!(
            ta.dtype() == tb.dtype() && ta.shape() == tb.shape() && ta.data() == tb.data(),
            "{case}: tensor {n} differs between the releases"
        );
    }
}

/// Both releases' `model.skeleton` of `case` describe the same tensors (the header's tensor table,
/// `__metadata__` left out) with the same kept buffer bytes, for the same seed: the weight
/// generator then makes the same model. Cheap, so it also covers pusht-full, whose 1 GB
/// checkpoints [`same_weights`] does not rebuild in the default run.
fn same_skeleton(case: &str) {
    let read = |root: &Path| {
        let b = std::fs::read(root.join(case).join("pretrained_model/model.skeleton")).unwrap();
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        let mut h: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&b[8..8 + n]).unwrap();
        h.remove("__metadata__");
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root.join(case).join("meta.json")).unwrap(),
        )
        .unwrap();
        (h, b[8 + n..].to_vec(), meta["seed"].clone())
    };
    let (a, b) = (read(&policy_fixtures()), read(&release_fixtures(RELEASE)));
    assert!(
        a == b,
        "{case}: model.skeleton tensors, buffers or seed differ"
    );
}

/// The raw bytes of tensor `k` of a safetensors file (None if absent).
fn tensor_bytes(st: &SafeTensors, k: &str) -> Option<(Vec<usize>, Vec<u8>)> {
    st.tensor(k)
        .ok()
        .map(|t| (t.shape().to_vec(), t.data().to_vec()))
}

/// Both references of a case: the same inputs (frames, states, environment state, initial noise,
/// bit for bit) and the same weights ([`same_skeleton`]; every tensor, [`same_weights`]), so the expected outputs of 0.6.1
/// and 0.7.1 differ only by what the releases (and their torch) compute. Prints the differences
/// and asserts them within the golden bounds (of the 0.6.1 reference).
#[test]
fn releases_agree() {
    let old_root = policy_fixtures();
    let new_root = release_fixtures(RELEASE);
    let mut compared = 0;
    let mut failed = Vec::new();
    for case in cases() {
        let old = old_root.join(&case);
        if !old.join("meta.json").is_file() {
            println!("{case}: no 0.6.1 case");
            continue;
        }
        assert_eq!(lerobot_version(&old), "0.6.1", "{case}: 0.6.1 meta.json");
        let new = new_root.join(&case);
        // a case sharing its frames with the 0.6.1 case (inputs.json) is rebuilt whole first:
        // the frames are checked against their recorded sha256 there
        let io = |root: &Path, d: &Path| {
            if d.join("inputs.json").is_file() {
                rebuild_shared_io(root, d).expect("shared inputs rebuild")
            } else {
                std::fs::read(d.join("io.safetensors")).expect("io.safetensors")
            }
        };
        let (ob, nb) = (io(&old_root, &old), io(&new_root, &new));
        let (os, ns) = (
            SafeTensors::deserialize(&ob).expect("0.6.1 io"),
            SafeTensors::deserialize(&nb).expect("0.7.1 io"),
        );
        for k in ["obs.image", "obs.state", "obs.env_state", "noise"] {
            assert_eq!(
                tensor_bytes(&os, k),
                tensor_bytes(&ns, k),
                "{case}: input {k} differs between the releases"
            );
        }
        same_skeleton(&case);
        if case != "pusht-full" {
            same_weights(&case);
        }
        let (eo, en) = (
            expected(&old.join("io.safetensors")).expect("0.6.1 expected"),
            expected(&new.join("io.safetensors")).expect("0.7.1 expected"),
        );
        let d = Errors {
            features: max_abs_diff(&eo.features, &en.features),
            global_cond: max_abs_diff(&eo.global_cond, &en.global_cond),
            chunk: max_abs_diff(&eo.chunk, &en.chunk),
            action: max_abs_diff(&eo.action, &en.action),
        };
        let bits_equal = eo.action == en.action
            && eo.chunk == en.chunk
            && eo.features == en.features
            && eo.global_cond == en.global_cond;
        let b = Bounds::for_reference(&eo);
        let label = format!(
            "0.6.1 vs {RELEASE} {case}{}",
            if bits_equal { " (bit-identical)" } else { "" }
        );
        if std::panic::catch_unwind(|| assert_within(&label, &d, &b)).is_err() {
            failed.push(case.clone());
        }
        compared += 1;
    }
    assert!(compared >= REQUIRED.len(), "compared {compared} cases");
    assert!(failed.is_empty(), "references disagree: {failed:?}");
}

/// A case that shares its frames (`inputs.json`) is rebuilt only from the frames it recorded:
/// other frames, or a rebuilt file that is not the original, are errors.
#[test]
fn shared_frames_are_checked() {
    let case = "two-level";
    let tmp = tempfile::tempdir().unwrap();
    let (old, new) = (
        tmp.path().join("policy").join(case),
        tmp.path().join("policy-0.7.1").join(case),
    );
    std::fs::create_dir_all(&old).unwrap();
    std::fs::create_dir_all(&new).unwrap();
    let src = release_fixtures(RELEASE).join(case);
    for f in ["io.safetensors", "inputs.json"] {
        std::fs::copy(src.join(f), new.join(f)).unwrap();
    }
    let theirs = std::fs::read(policy_fixtures().join(case).join("io.safetensors")).unwrap();
    std::fs::write(old.join("io.safetensors"), &theirs).unwrap();
    let root = tmp.path().join("policy-0.7.1");
    assert!(rebuild_shared_io(&root, &new).is_ok());
    // one pixel of the other case's frames changed
    let st = SafeTensors::deserialize(&theirs).unwrap();
    let img = st.tensor("obs.image").unwrap().data().as_ptr() as usize - theirs.as_ptr() as usize;
    let mut bad = theirs.clone();
    bad[img + 100] ^= 1;
    std::fs::write(old.join("io.safetensors"), &bad).unwrap();
    let e = rebuild_shared_io(&root, &new).unwrap_err();
    assert!(format!("{e:#}").contains("sha256"), "{e:#}");
    // the right frames, but a recorded file hash the rebuild does not reach
    std::fs::write(old.join("io.safetensors"), &theirs).unwrap();
    let spec = std::fs::read_to_string(new.join("inputs.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&spec).unwrap();
    v["io.safetensors sha256"] = "00".into();
    std::fs::write(new.join("inputs.json"), v.to_string()).unwrap();
    let e = rebuild_shared_io(&root, &new).unwrap_err();
    assert!(format!("{e:#}").contains("rebuilt io.safetensors"), "{e:#}");
}
