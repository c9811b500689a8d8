//! The deterministic weight generator of the golden data (documented in
//! `tests/reference/make_policy_golden.py`), re-implemented from its description: every tensor
//! depends only on its state_dict name, shape and the case seed. Used to rebuild a golden case's
//! `model.safetensors` from its skeleton (header + LeRobot's own buffers), and to synthesise
//! untrained checkpoints for any GroupNorm config (the demo policy, benches).
//!
//! FNV-1a 64 of the name, xor seed → key; element i: SplitMix64 finaliser of
//! key + (i+1)·0x9E3779B97F4A7C15; u = (z >> 40)·2⁻²⁴; r = 2u − 1 (f32); value: rank ≥ 2 →
//! r·f32(1/√fan_in); `.running_var` → 1 + 0.5r; other `.weight` → 1 + 0.1r; otherwise 0.1r.

use crate::error::ConvertError;
pub use crate::st_write::write_f32_safetensors;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

fn fnv1a64(s: &str) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for b in s.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// Generates the values of tensor `name` with `shape` for `seed`.
pub fn generate(name: &str, shape: &[usize], seed: u64) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let key = fnv1a64(name) ^ seed;
    let scale = if shape.len() >= 2 {
        (1.0f64 / ((n / shape[0]) as f64).sqrt()) as f32
    } else {
        0.0
    };
    (0..n)
        .map(|i| {
            let mut z = key.wrapping_add((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let u = ((z >> 40) as f32) / 16_777_216.0f32;
            let r = 2.0f32 * u - 1.0f32;
            if shape.len() >= 2 {
                r * scale
            } else if name.ends_with(".running_var") {
                1.0f32 + 0.5f32 * r
            } else if name.ends_with(".weight") {
                1.0f32 + 0.1f32 * r
            } else {
                0.1f32 * r
            }
        })
        .collect()
}

/// Buffers the generator leaves as LeRobot made them (kept in the skeleton).
pub fn kept(name: &str) -> bool {
    name.ends_with("pos_grid") || name.ends_with("num_batches_tracked")
}

/// Largest model a skeleton may describe.
const MAX_MODEL_BYTES: u64 = 4 << 30;

/// Rebuilds `model.safetensors` from a skeleton: the original header verbatim, kept buffers
/// copied from the skeleton (in data-offset order), everything else generated with `seed`.
pub fn materialize(skeleton: &[u8], seed: u64) -> Result<Vec<u8>, ConvertError> {
    materialize_with_limit(skeleton, seed, MAX_MODEL_BYTES)
}

/// [`materialize`], refusing skeletons that describe more than `max_bytes` of tensor data (so a
/// hostile header cannot make it allocate more).
pub fn materialize_with_limit(
    skeleton: &[u8],
    seed: u64,
    max_bytes: u64,
) -> Result<Vec<u8>, ConvertError> {
    let err = |why: &str| ConvertError::Safetensors {
        file: "model.skeleton".into(),
        why: why.into(),
    };
    if skeleton.len() < 8 {
        return Err(err("shorter than 8 bytes"));
    }
    let hl = u64::from_le_bytes(skeleton[..8].try_into().expect("8 bytes"));
    let hl = usize::try_from(hl)
        .ok()
        .filter(|&h| h <= skeleton.len() - 8)
        .ok_or_else(|| err("header length past the end"))?;
    let hdr = skeleton
        .get(8..8 + hl)
        .ok_or_else(|| err("header length past the end"))?;
    let v: Value = serde_json::from_slice(hdr).map_err(|e| err(&e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| err("header is not an object"))?;
    let mut entries = Vec::new();
    for (name, e) in obj {
        if name == "__metadata__" {
            continue;
        }
        let shape: Vec<usize> = e["shape"]
            .as_array()
            .ok_or_else(|| err("shape"))?
            .iter()
            .map(|d| {
                d.as_u64()
                    .map(|d| d as usize)
                    .ok_or_else(|| err("shape entries must be integers"))
            })
            .collect::<Result<_, _>>()?;
        let off = e["data_offsets"]
            .as_array()
            .ok_or_else(|| err("data_offsets"))?;
        let (a, b) = match (
            off.first().and_then(Value::as_u64),
            off.get(1).and_then(Value::as_u64),
        ) {
            (Some(a), Some(b)) if a <= b && b <= max_bytes => (a as usize, b as usize),
            _ => {
                return Err(err(
                    "data_offsets must be [begin, end] with begin <= end <= the size limit",
                ))
            }
        };
        let numel = shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        if !kept(name) && numel.and_then(|n| n.checked_mul(4)) != Some(b - a) {
            return Err(err(
                "a generated tensor's byte length does not match its F32 shape",
            ));
        }
        entries.push((
            a,
            b,
            name.clone(),
            shape,
            e["dtype"].as_str().unwrap_or("").to_string(),
        ));
    }
    entries.sort();
    let total = entries.iter().map(|e| e.1).max().unwrap_or(0);
    let mut out = vec![0u8; 8 + hl + total];
    out[..8 + hl].copy_from_slice(&skeleton[..8 + hl]);
    let mut cursor = 8 + hl;
    for (a, b, name, shape, dtype) in &entries {
        let dst = &mut out[8 + hl + a..8 + hl + b];
        if kept(name) {
            let src = skeleton
                .get(cursor..cursor + (b - a))
                .ok_or_else(|| err("skeleton lacks a kept buffer"))?;
            dst.copy_from_slice(src);
            cursor += b - a;
        } else {
            if dtype != "F32" {
                return Err(err("generated tensors must be F32"));
            }
            for (d, v) in dst.chunks_exact_mut(4).zip(generate(name, shape, seed)) {
                d.copy_from_slice(&v.to_le_bytes());
            }
        }
    }
    Ok(out)
}

/// Push-T statistics (the values LeRobot's Push-T config uses, as in the golden cases).
pub fn pusht_stats() -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let mut m = BTreeMap::new();
    m.insert(
        "observation.image.mean".into(),
        (vec![3, 1, 1], vec![0.5; 3]),
    );
    m.insert(
        "observation.image.std".into(),
        (vec![3, 1, 1], vec![0.5; 3]),
    );
    m.insert(
        "observation.state.min".into(),
        (vec![2], vec![13.456_424, 32.938_293]),
    );
    m.insert(
        "observation.state.max".into(),
        (vec![2], vec![496.146_18, 510.957_9]),
    );
    m.insert("action.min".into(), (vec![2], vec![12.0, 25.0]));
    m.insert("action.max".into(), (vec![2], vec![511.0, 511.0]));
    m
}

/// The Push-T config of the `pusht-small` golden case (LeRobot 0.6.1 config.json), with
/// `down_dims` replaced; the demo and benches start from it.
pub const PUSHT_CONFIG_JSON: &str = include_str!("../assets/pusht_config.json");
/// LeRobot 0.6.1 `policy_preprocessor.json` for Push-T.
pub const PUSHT_PREPROCESSOR_JSON: &str = include_str!("../assets/policy_preprocessor.json");
/// LeRobot 0.6.1 `policy_postprocessor.json` for Push-T.
pub const PUSHT_POSTPROCESSOR_JSON: &str = include_str!("../assets/policy_postprocessor.json");

/// Writes an untrained LeRobot-format checkpoint for the Push-T config with `down_dims` into
/// `dir` (config.json, model.safetensors from the generator with `seed`, processor files with
/// the Push-T statistics). GroupNorm configs only.
pub fn synth_pusht_checkpoint(
    dir: &Path,
    down_dims: &[usize],
    seed: u64,
) -> Result<(), ConvertError> {
    synth_checkpoint(dir, down_dims, "resnet18", seed)
}

/// [`synth_pusht_checkpoint`] with the trunk `vision_backbone` (`resnet18`, `resnet34`,
/// `resnet50`, `resnet101` or `resnet152`).
pub fn synth_checkpoint(
    dir: &Path,
    down_dims: &[usize],
    vision_backbone: &str,
    seed: u64,
) -> Result<(), ConvertError> {
    synth_checkpoint_with(
        dir,
        down_dims,
        vision_backbone,
        seed,
        &SynthInputs::default(),
    )
}

/// The inputs of a synthetic checkpoint.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SynthInputs {
    /// Camera names: `observation.images.<name>` in this order (LeRobot's camera order is the
    /// config's); empty for Push-T's one `observation.image`.
    pub cameras: Vec<String>,
    /// `use_separate_rgb_encoder_per_camera`.
    pub separate_encoders: bool,
    /// Add `observation.environment_state` (16 values, MIN_MAX over 0..512, gym-pusht's block
    /// keypoints).
    pub env_state: bool,
    /// No camera at all (`cameras` ignored): a policy of the state and, with `env_state`, the
    /// environment state only, as LeRobot's `pusht_keypoints` policies are.
    pub no_camera: bool,
    /// `diffusion_step_embed_dim` (Push-T's 128 when `None`); small values make tiny blobs.
    pub step_embed_dim: Option<usize>,
}

impl SynthInputs {
    /// The camera keys, in order.
    pub fn camera_keys(&self) -> Vec<String> {
        if self.no_camera {
            Vec::new()
        } else if self.cameras.is_empty() {
            vec![crate::dataset::IMAGE_KEY.to_string()]
        } else {
            self.cameras
                .iter()
                .map(|c| format!("{}{c}", crate::dataset::IMAGES_PREFIX))
                .collect()
        }
    }

    /// The `input_features` object as JSON text, in LeRobot's order (cameras first, in order;
    /// serde_json's map would sort the keys, and the camera order is the file's).
    fn input_features_json(&self) -> String {
        let mut items: Vec<String> = self
            .camera_keys()
            .iter()
            .map(|k| format!("\"{k}\": {{\"type\": \"VISUAL\", \"shape\": [3, 96, 96]}}"))
            .collect();
        items.push("\"observation.state\": {\"type\": \"STATE\", \"shape\": [2]}".into());
        if self.env_state {
            items.push(format!(
                "\"{}\": {{\"type\": \"ENV\", \"shape\": [16]}}",
                crate::dataset::ENV_STATE_KEY
            ));
        }
        format!("{{{}}}", items.join(", "))
    }
}

/// [`synth_checkpoint`] with the cameras, encoders and environment state of `inputs`.
pub fn synth_checkpoint_with(
    dir: &Path,
    down_dims: &[usize],
    vision_backbone: &str,
    seed: u64,
    inputs: &SynthInputs,
) -> Result<(), ConvertError> {
    let mut cfg: Value = serde_json::from_str(PUSHT_CONFIG_JSON).expect("asset is JSON");
    cfg["down_dims"] = Value::from(down_dims.to_vec());
    cfg["vision_backbone"] = Value::from(vision_backbone);
    cfg["use_separate_rgb_encoder_per_camera"] = Value::from(inputs.separate_encoders);
    cfg["input_features"] = Value::from("@INPUT_FEATURES@");
    if inputs.env_state {
        cfg["normalization_mapping"]["ENV"] = Value::from("MIN_MAX");
    }
    if let Some(e) = inputs.step_embed_dim {
        cfg["diffusion_step_embed_dim"] = Value::from(e);
    }
    let io = |p: &Path, e: std::io::Error| ConvertError::Io {
        path: p.display().to_string(),
        why: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let text = serde_json::to_string_pretty(&cfg)
        .expect("serialises")
        .replace("\"@INPUT_FEATURES@\"", &inputs.input_features_json());
    std::fs::write(dir.join("config.json"), &text).map_err(|e| io(dir, e))?;
    let parsed = crate::lerobot::parse_config(&text)?;
    let m = &parsed.model;
    let mut tensors = BTreeMap::new();
    for crate::write::TensorSpec { name, shape, .. } in crate::write::tensor_list(m, 1)? {
        if name == "unet.step_embedding" {
            let e = m.unet.step_embed_dim as usize;
            for (k, s) in [
                ("1.weight", vec![4 * e, e]),
                ("1.bias", vec![4 * e]),
                ("3.weight", vec![e, 4 * e]),
                ("3.bias", vec![e]),
            ] {
                let key = format!("diffusion.unet.diffusion_step_encoder.{k}");
                let v = generate(&key, &s, seed);
                tensors.insert(key, (s, v));
            }
            continue;
        }
        let key = format!("diffusion.{name}");
        let v = generate(&key, &shape, seed);
        tensors.insert(key, (shape, v));
    }
    let (fh, fw) = m.feature_map_hw();
    let grid: Vec<f32> = (0..fh * fw)
        .flat_map(|p| {
            [
                wrist_runtime::encoder::grid_coord(fw, p % fw),
                wrist_runtime::encoder::grid_coord(fh, p / fw),
            ]
        })
        .collect();
    for e in 0..wrist_runtime::policy::encoder_count(m) {
        let prefix = wrist_runtime::policy::encoder_prefix(m, e);
        tensors.insert(
            format!("diffusion.{}.pool.pos_grid", prefix.as_str()),
            (vec![fh * fw, 2], grid.clone()),
        );
    }
    write_f32_safetensors(&dir.join("model.safetensors"), &tensors, None)?;
    std::fs::write(
        dir.join("policy_preprocessor.json"),
        PUSHT_PREPROCESSOR_JSON,
    )
    .map_err(|e| io(dir, e))?;
    std::fs::write(
        dir.join("policy_postprocessor.json"),
        PUSHT_POSTPROCESSOR_JSON,
    )
    .map_err(|e| io(dir, e))?;
    let mut stats = pusht_stats();
    if inputs.no_camera {
        stats.remove("observation.image.mean");
        stats.remove("observation.image.std");
    } else if !inputs.cameras.is_empty() {
        let (mean, std) = (
            stats
                .remove("observation.image.mean")
                .expect("Push-T has it"),
            stats
                .remove("observation.image.std")
                .expect("Push-T has it"),
        );
        for k in inputs.camera_keys() {
            stats.insert(format!("{k}.mean"), mean.clone());
            stats.insert(format!("{k}.std"), std.clone());
        }
    }
    if inputs.env_state {
        let k = crate::dataset::ENV_STATE_KEY;
        stats.insert(format!("{k}.min"), (vec![16], vec![0.0; 16]));
        stats.insert(format!("{k}.max"), (vec![16], vec![512.0; 16]));
    }
    write_f32_safetensors(
        &dir.join("policy_preprocessor_step_3_normalizer_processor.safetensors"),
        &stats,
        None,
    )?;
    write_f32_safetensors(
        &dir.join("policy_postprocessor_step_0_unnormalizer_processor.safetensors"),
        &stats,
        None,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn generator_kinds() {
        // fan_in 4 → scale 0.5; 1-D weight → 1 ± 0.1; bias → ±0.1; running_var → 1 ± 0.5
        let m = generate("a.weight", &[2, 4], 1);
        assert!(m.iter().all(|v| v.abs() <= 0.5));
        assert!(generate("a.weight", &[5], 1)
            .iter()
            .all(|v| (v - 1.0).abs() <= 0.1));
        assert!(generate("a.bias", &[5], 1).iter().all(|v| v.abs() <= 0.1));
        assert!(generate("bn.running_var", &[5], 1)
            .iter()
            .all(|v| (v - 1.0).abs() <= 0.5));
        assert_ne!(generate("a.bias", &[5], 1), generate("a.bias", &[5], 2));
        assert_eq!(generate("a.bias", &[5], 1), generate("a.bias", &[5], 1));
    }
}
