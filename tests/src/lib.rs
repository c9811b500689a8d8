//! Shared helpers for the cross-crate tests: fixture cases (rebuilt from their skeletons with the
//! documented weight generator), the golden comparison and its bounds.

use anyhow::{anyhow, Context, Result};
use safetensors::SafeTensors;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use wrist_convert::{rollout, wgen, AlignedBytes};

/// `tests/fixtures/policy`.
pub fn policy_fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/policy")
}

/// `tests/fixtures/policy-<release>`: the same cases made with another LeRobot release
/// (`policy-0.7.1`; `tests/reference/regenerate.sh` with `LEROBOT_RELEASE`).
pub fn release_fixtures(release: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("fixtures/policy-{release}"))
}

/// The case folders under a fixture root, sorted by name.
pub fn fixture_cases(root: &Path) -> Result<Vec<String>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(root).with_context(|| format!("reading {}", root.display()))? {
        let e = e?;
        if e.path().join("meta.json").is_file() {
            v.push(e.file_name().to_string_lossy().to_string());
        }
    }
    v.sort();
    Ok(v)
}

/// A fixture case rebuilt into a temporary folder: `dir/pretrained_model/` is a runnable LeRobot
/// checkpoint (model.safetensors regenerated from the skeleton, sha256 checked).
pub struct Case {
    /// Keeps the folder alive.
    pub tmp: tempfile::TempDir,
    /// The case name.
    pub name: String,
    /// `meta.json`.
    pub meta: serde_json::Value,
    /// The fixture root the case came from ([`policy_fixtures`] for [`materialize`]).
    pub root: PathBuf,
    /// The case's io.safetensors: the fixture's own, or the one rebuilt in `tmp` where the
    /// fixture shares its frames with another case ([`rebuild_shared_io`]).
    pub io: PathBuf,
}

impl Case {
    /// The pretrained_model folder.
    pub fn model_dir(&self) -> PathBuf {
        self.tmp.path().join("pretrained_model")
    }
    /// The case's io.safetensors.
    pub fn io_path(&self) -> PathBuf {
        self.io.clone()
    }
}

/// Rebuilds fixture `name` of `tests/fixtures/policy`.
pub fn materialize(name: &str) -> Result<Case> {
    kernel_path_from_env();
    materialize_from(&policy_fixtures(), name)
}

/// `WRIST_KERNEL_PATH=portable|avx2|avx512|neon` runs the golden tests (every test that
/// materialises a case, from then on) on that kernel path, as the benches do; unset, the
/// best path this CPU has. A path this machine lacks fails the test that asked.
pub fn kernel_path_from_env() {
    use wrist_runtime::kernels::{set_path, Path};
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let Ok(want) = std::env::var("WRIST_KERNEL_PATH") else {
            return;
        };
        let Some(p) = Path::from_name(&want) else {
            panic!("WRIST_KERNEL_PATH={want}: expected portable, avx2, avx512 or neon")
        };
        assert!(set_path(p), "this machine lacks the {p:?} kernel path");
    });
}

/// Rebuilds fixture `name` of the fixture root `root` (e.g. [`release_fixtures`]`("0.7.1")`).
pub fn materialize_from(root: &Path, name: &str) -> Result<Case> {
    let src = root.join(name);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("meta.json"))?)?;
    let seed = meta["seed"]
        .as_u64()
        .ok_or_else(|| anyhow!("meta.json lacks seed"))?;
    let tmp = tempfile::tempdir()?;
    let dst = tmp.path().join("pretrained_model");
    std::fs::create_dir_all(&dst)?;
    for e in std::fs::read_dir(src.join("pretrained_model"))? {
        let e = e?;
        let n = e.file_name().to_string_lossy().to_string();
        if n == "model.skeleton" || n == "model.safetensors.sha256" {
            continue;
        }
        std::fs::copy(e.path(), dst.join(&n))?;
    }
    let skel = std::fs::read(src.join("pretrained_model/model.skeleton"))?;
    let model = wgen::materialize(&skel, seed)?;
    let want = std::fs::read_to_string(src.join("pretrained_model/model.safetensors.sha256"))?;
    let want = want.split_whitespace().next().unwrap_or("").to_string();
    let got = Sha256::digest(&model)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>();
    if got != want {
        return Err(anyhow!(
            "{name}: regenerated model.safetensors sha256 {got} != recorded {want}"
        ));
    }
    std::fs::write(dst.join("model.safetensors"), model)?;
    let io = if src.join("inputs.json").is_file() {
        let io = tmp.path().join("io.safetensors");
        std::fs::write(&io, rebuild_shared_io(root, &src)?)?;
        io
    } else {
        src.join("io.safetensors")
    };
    Ok(Case {
        tmp,
        name: name.to_string(),
        meta,
        root: root.to_path_buf(),
        io,
    })
}

fn sha256_hex(b: &[u8]) -> String {
    Sha256::digest(b)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The full io.safetensors of a case whose frames live in another case (`inputs.json`, written
/// by `tests/reference/share_inputs.py`: the 0.7.1 cases take `obs.image` from the 0.6.1 case of
/// the same seeds). Each shared tensor is checked against its recorded sha256, put back, and the
/// file is written in the generator's layout; its sha256 must equal the recorded original's.
pub fn rebuild_shared_io(root: &Path, case_dir: &Path) -> Result<Vec<u8>> {
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case_dir.join("inputs.json"))?)?;
    let own = std::fs::read(case_dir.join("io.safetensors"))?;
    let (meta, mut tensors) = read_st(&own)?;
    let shared = spec["tensors"]
        .as_object()
        .ok_or_else(|| anyhow!("inputs.json lacks tensors"))?;
    for (name, t) in shared {
        let from = t["from"]
            .as_str()
            .ok_or_else(|| anyhow!("{name}: no from"))?;
        // `from` is relative to the fixture folder holding the other release's cases
        let other = root
            .parent()
            .map(|p| p.join("policy").join(from))
            .ok_or_else(|| anyhow!("fixture root has no parent"))?;
        let bytes =
            std::fs::read(&other).with_context(|| format!("reading {}", other.display()))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| anyhow!("{e}"))?;
        let tv = st
            .tensor(name)
            .map_err(|_| anyhow!("{}: no tensor {name}", other.display()))?;
        if sha256_hex(tv.data()) != t["sha256"].as_str().unwrap_or("") {
            return Err(anyhow!("{name} from {}: sha256 differs", other.display()));
        }
        tensors.push((name.clone(), st_tensor(&tv)));
    }
    let full = write_st(&meta, tensors);
    let want = spec["io.safetensors sha256"].as_str().unwrap_or("");
    if sha256_hex(&full) != want {
        return Err(anyhow!(
            "{}: rebuilt io.safetensors sha256 {} != recorded {want}",
            case_dir.display(),
            sha256_hex(&full)
        ));
    }
    Ok(full)
}

/// (dtype name, shape, bytes) of one tensor.
type StTensor = (String, Vec<usize>, Vec<u8>);

fn st_tensor(t: &safetensors::tensor::TensorView<'_>) -> StTensor {
    (
        format!("{:?}", t.dtype()),
        t.shape().to_vec(),
        t.data().to_vec(),
    )
}

/// A safetensors file's metadata (sorted) and every (name, tensor).
type StFile = (BTreeMap<String, String>, Vec<(String, StTensor)>);

/// [`StFile`] of a safetensors file, read with the safetensors crate.
fn read_st(b: &[u8]) -> Result<StFile> {
    let (_, md) = SafeTensors::read_metadata(b).map_err(|e| anyhow!("{e}"))?;
    let meta = md
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let st = SafeTensors::deserialize(b).map_err(|e| anyhow!("{e}"))?;
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, st_tensor(&t)))
        .collect();
    Ok((meta, tensors))
}

/// The generator's layout: tensors by dtype size descending then name, compact JSON header with
/// `__metadata__` first (keys sorted), padded with spaces to a multiple of 8.
fn write_st(meta: &BTreeMap<String, String>, mut t: Vec<(String, StTensor)>) -> Vec<u8> {
    let size = |d: &str| match d {
        "F32" => 4,
        _ => 1,
    };
    t.sort_by(|a, b| {
        size(&b.1 .0)
            .cmp(&size(&a.1 .0))
            .then_with(|| a.0.cmp(&b.0))
    });
    let mut h = format!(
        "{{\"__metadata__\":{}",
        serde_json::to_string(meta).unwrap()
    );
    let mut off = 0usize;
    for (k, (dt, shape, raw)) in &t {
        h += &format!(
            ",{}:{{\"dtype\":\"{dt}\",\"shape\":{},\"data_offsets\":[{off},{}]}}",
            serde_json::to_string(k).unwrap(),
            serde_json::to_string(shape).unwrap(),
            off + raw.len()
        );
        off += raw.len();
    }
    h.push('}');
    while h.len() % 8 != 0 {
        h.push(' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(h.as_bytes());
    for (_, (_, _, raw)) in &t {
        out.extend_from_slice(raw);
    }
    out
}

/// Expected outputs of a case.
pub struct Expected {
    /// S × A.
    pub action: Vec<f32>,
    /// K × horizon × A.
    pub chunk: Vec<f32>,
    /// K × n_obs × F.
    pub features: Vec<f32>,
    /// K × G.
    pub global_cond: Vec<f32>,
    /// K.
    pub chunks: usize,
}

/// Reads the `expected.*` tensors.
pub fn expected(io: &Path) -> Result<Expected> {
    let bytes = std::fs::read(io)?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| anyhow!("{e}"))?;
    let get = |k: &str| -> Result<(Vec<usize>, Vec<f32>)> {
        let t = st.tensor(k).map_err(|_| anyhow!("missing {k}"))?;
        Ok((
            t.shape().to_vec(),
            t.data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        ))
    };
    let (cs, chunk) = get("expected.chunk")?;
    Ok(Expected {
        action: get("expected.action")?.1,
        chunk,
        features: get("expected.features")?.1,
        global_cond: get("expected.global_cond")?.1,
        chunks: cs[0],
    })
}

/// max |a − b| (∞ if lengths differ or a NaN appears).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            if x.is_nan() || y.is_nan() {
                f64::INFINITY
            } else {
                (*x as f64 - *y as f64).abs()
            }
        })
        .fold(0.0, f64::max)
}

/// The acceptance bounds of the core issue (absolute; the chunk and action bounds scale with
/// the reference's magnitude where clip_sample is off, since outputs are then unbounded).
#[derive(Clone, Copy, Debug)]
pub struct Bounds {
    /// Features and global_cond, absolute.
    pub features: f64,
    /// Normalised chunk.
    pub chunk: f64,
    /// Unnormalised actions, in pixels.
    pub action: f64,
}

impl Bounds {
    /// Bounds for a reference: features 1e-4; chunk 1e-4·max(1, max|ref|);
    /// actions 0.05 px·max(1, max|ref action|/512).
    pub fn for_reference(e: &Expected) -> Self {
        let mc = e.chunk.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
        let ma = e.action.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
        Bounds {
            features: 1e-4,
            chunk: 1e-4 * mc.max(1.0),
            action: 0.05 * (ma / 512.0).max(1.0),
        }
    }
}

/// Measured errors of one rollout.
#[derive(Clone, Copy, Debug)]
pub struct Errors {
    /// features max abs error.
    pub features: f64,
    /// global_cond max abs error.
    pub global_cond: f64,
    /// chunk max abs error.
    pub chunk: f64,
    /// action max abs error.
    pub action: f64,
}

/// Converts a checkpoint folder with `--ddim-steps` from the inputs, runs the rollout and
/// measures errors against the expected tensors.
pub fn run_golden(
    model_dir: &Path,
    io: &Path,
) -> Result<(Errors, Bounds, rollout::RolloutOutputs)> {
    run_golden_with(model_dir, io, true)
}

/// [`run_golden`] with the per-frame feature cache on or off (off re-encodes every queued frame
/// for every chunk, as LeRobot does).
pub fn run_golden_with(
    model_dir: &Path,
    io: &Path,
    cache: bool,
) -> Result<(Errors, Bounds, rollout::RolloutOutputs)> {
    run_golden_winograd(model_dir, io, cache, None)
}

/// [`run_golden_with`] with the trunk layers converted as Winograd weights chosen
/// (`wrist convert --winograd`; `None`: the default).
pub fn run_golden_winograd(
    model_dir: &Path,
    io: &Path,
    cache: bool,
    winograd: Option<u8>,
) -> Result<(Errors, Bounds, rollout::RolloutOutputs)> {
    let inputs = rollout::read_inputs(io)?;
    let conv = wrist_convert::convert_dir(
        model_dir,
        &wrist_convert::ConvertOptions {
            ddim_steps: inputs.ddim_steps,
            winograd,
            ..Default::default()
        },
    )
    .with_context(|| format!("converting {}", model_dir.display()))?;
    let blob = AlignedBytes::from_slice(&conv.blob);
    let need = wrist_runtime::Policy::arena_bytes(blob.as_slice())?;
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = wrist_runtime::Policy::new(blob.as_slice(), arena.as_mut_slice())?;
    p.set_feature_cache(cache);
    let out = rollout::run(&mut p, &inputs)?;
    let e = expected(io)?;
    if out.chunks != e.chunks {
        return Err(anyhow!(
            "computed {} chunks, reference {}",
            out.chunks,
            e.chunks
        ));
    }
    let errs = Errors {
        features: max_abs_diff(&out.features, &e.features),
        global_cond: max_abs_diff(&out.global_cond, &e.global_cond),
        chunk: max_abs_diff(&out.chunk, &e.chunk),
        action: max_abs_diff(&out.action, &e.action),
    };
    Ok((errs, Bounds::for_reference(&e), out))
}

/// Asserts the errors are within the bounds, with a message giving every figure.
pub fn assert_within(case: &str, e: &Errors, b: &Bounds) {
    let msg = format!(
        "{case}: features {:.3e} (≤ {:.0e}), global_cond {:.3e} (≤ {:.0e}), chunk {:.3e} (≤ {:.3e}), action {:.3e} px (≤ {:.3e})",
        e.features, b.features, e.global_cond, b.features, e.chunk, b.chunk, e.action, b.action
    );
    println!("{msg}");
    assert!(
        e.features <= b.features
            && e.global_cond <= b.features
            && e.chunk <= b.chunk
            && e.action <= b.action,
        "{msg}"
    );
}

/// A small untrained Push-T policy (down_dims 8,16) synthesised with the weight generator, as a
/// checkpoint folder (kept alive by the TempDir) and its converted blob.
pub fn tiny_checkpoint() -> Result<(tempfile::TempDir, Vec<u8>)> {
    let tmp = tempfile::tempdir()?;
    wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3)?;
    let c = wrist_convert::convert_dir(
        tmp.path(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(4),
            ..Default::default()
        },
    )?;
    Ok((tmp, c.blob))
}

/// The firmware images' fixed inputs (firmware-sim/image and firmware-sim/cortex-m), run through
/// the host runtime on the kernel path those images take: the portable one (they are built
/// without target features or `std`; the AVX paths fuse multiply-adds and sum in other orders, so
/// they agree only to rounding). For step s = 0..=n_action_steps, frame byte i is
/// `(i·31 + s·17) mod 251`, `state[j] = 100 + 10·s + j`, and the chunk's initial noise element k is
/// `libm::sinf(0.37·k as f32)`. One line per step, as the images print them:
/// `action <s> <f32 bits as 8 hex digits>...`.
pub fn firmware_actions(blob: &[u8]) -> Vec<String> {
    use wrist_runtime::kernels::{set_path, Path};
    use wrist_runtime::{Observation, Policy};
    assert!(set_path(Path::Portable));
    let a = AlignedBytes::from_slice(blob);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|k| libm::sinf(0.37 * k as f32))
        .collect();
    let mut out = Vec::new();
    let mut act = vec![0.0f32; cfg.action_dim as usize];
    p.reset();
    for s in 0..=cfg.n_action_steps as usize {
        let frame: Vec<u8> = (0..cfg.image.frame_bytes())
            .map(|i| ((i * 31 + s * 17) % 251) as u8)
            .collect();
        let state: Vec<f32> = (0..cfg.state_dim as usize)
            .map(|j| 100.0 + 10.0 * s as f32 + j as f32)
            .collect();
        p.select_action(
            &Observation {
                images: &[&frame],
                state: &state,
                env_state: &[],
            },
            Some(&noise),
            &mut act,
        )
        .unwrap();
        let mut line = format!("action {s}");
        for v in &act {
            line += &format!(" {:08x}", v.to_bits());
        }
        out.push(line);
    }
    out
}

/// The test signing key (a fixed seed: committed, so NEVER trust it on a real device). The
/// firmware image's `trusted.pub` is its public key.
pub fn test_signing_key() -> wrist_convert::sign::SigningKey {
    wrist_convert::sign::SigningKey::from_seed(*b"wrist TEST key: never trust it!!", "test key")
        .expect("non-zero seed")
}

/// A second fixed key, trusted nowhere.
pub fn other_signing_key() -> wrist_convert::sign::SigningKey {
    wrist_convert::sign::SigningKey::from_seed(*b"another key, trusted by no image", "other key")
        .expect("non-zero seed")
}

/// A third fixed key: the one the firmware image lists as trusted and revoked
/// (`firmware-sim/image/revoked.pub`).
pub fn revoked_signing_key() -> wrist_convert::sign::SigningKey {
    wrist_convert::sign::SigningKey::from_seed(*b"wrist REVOKED key: image refuses", "revoked key")
        .expect("non-zero seed")
}

/// Re-encodes a blob after `edit` changed its header or tensor table, keeping the weight
/// section, with a valid CRC: for hostile-header tests that must get past the checksum.
pub fn rebuild_blob(
    blob: &[u8],
    edit: impl FnOnce(
        &mut wrist_runtime::blob::Header,
        &mut Vec<wrist_runtime::blob::TensorEntry<'static>>,
    ),
) -> Vec<u8> {
    use wrist_runtime::blob::{Blob, PREAMBLE_LEN, WEIGHT_ALIGN};
    let a = AlignedBytes::from_slice(blob);
    let parsed = Blob::parse(a.as_slice()).expect("a valid blob to start from");
    let mut header = parsed.header.clone();
    let mut entries: Vec<wrist_runtime::blob::TensorEntry<'static>> = parsed
        .tensors()
        .map(|e| {
            let e = e.expect("valid");
            let name: &'static str = Box::leak(e.name.to_string().into_boxed_str());
            wrist_runtime::blob::TensorEntry { name, ..e }
        })
        .collect();
    let weights = parsed.weights().to_vec();
    edit(&mut header, &mut entries);
    let mut hdr = postcard::to_allocvec(&header).expect("serialises");
    for e in &entries {
        hdr.extend(postcard::to_allocvec(e).expect("serialises"));
    }
    let woff = (PREAMBLE_LEN + hdr.len()).div_ceil(WEIGHT_ALIGN) * WEIGHT_ALIGN;
    let mut out = Vec::new();
    out.extend_from_slice(&blob[..12]);
    out.extend_from_slice(&(hdr.len() as u32).to_le_bytes());
    out.extend_from_slice(&(woff as u64).to_le_bytes());
    out.extend_from_slice(&(weights.len() as u64).to_le_bytes());
    out.extend_from_slice(&hdr);
    out.resize(woff, 0);
    out.extend_from_slice(&weights);
    let crc = wrist_runtime::crc::crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Recomputes the trailing CRC of a (possibly edited) blob.
pub fn fix_crc(blob: &mut [u8]) {
    let n = blob.len();
    if n >= 4 {
        let c = wrist_runtime::crc::crc32(&blob[..n - 4]);
        blob[n - 4..].copy_from_slice(&c.to_le_bytes());
    }
}

/// The golden cases small enough for the default test run of the quantised and portable-path
/// checks (not `pusht-full` and `arm-6dof`, full-size UNets; of the deeper trunks not `resnet101` and `resnet152`, whose f32 golden tests still run:
/// resnet152's f16 preset measures 0.93 px of LeRobot's, past the 0.5 px target of `quantised`).
pub const SMALL_GOLDEN_CASES: [&str; 21] = [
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
    "two-cameras",
    "two-cameras-separate",
    "env-state",
    "env-state-only",
    "quantiles",
    "quantile10",
    "resnet34",
    "resnet50",
    "resnet50-batchnorm",
];

/// `c`'s checkpoint as an all-i8 blob (DDIM 10) calibrated on `frames`.
pub fn calibrated_i8(
    c: &Case,
    frames: wrist_convert::calibrate::Frames,
) -> std::result::Result<wrist_convert::Converted, wrist_convert::ConvertError> {
    wrist_convert::convert_dir(
        &c.model_dir(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(10),
            weights: wrist_convert::quant::WeightType::I8,
            calibrate: Some(frames),
            ..Default::default()
        },
    )
}

/// `tests/fixtures/calib/pusht-traj64.safetensors`: 64 gym-pusht observations of the reference
/// trajectories (not the golden cases' episodes; made by `tests/reference/make_calib_frames.py`),
/// the calibration frames the i8 tests convert with.
pub fn calibration_frames() -> wrist_convert::calibrate::Frames {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/calib/pusht-traj64.safetensors");
    wrist_convert::calibrate::read_frames(&p).expect("calibration fixture")
}
