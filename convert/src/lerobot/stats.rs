//! Normalisation statistics: from LeRobot 0.4+ processor files (policy_preprocessor.json,
//! policy_postprocessor.json and their safetensors) or from the in-model buffers of ≤0.3
//! checkpoints, one [`Norm`] per feature.

use super::config::{ParsedConfig, SUPPORTED_MODES};
use super::json::{read_json, unsupported};
use super::tensors::Tensors;
use crate::error::ConvertError;
use serde_json::Value;
use std::path::Path;
use wrist_runtime::config::{Norm, IMAGE_CHANNELS};

/// Where the normalisation statistics came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StatsSource {
    /// LeRobot 0.4+ processor files.
    Processors,
    /// ≤0.3 buffers inside model.safetensors.
    InModel,
}

/// Normalisation of the three features.
#[derive(Clone, Debug)]
pub struct Stats {
    /// Each camera's image statistics, in camera order.
    pub images: Vec<Norm>,
    /// Robot state.
    pub state: Norm,
    /// Action.
    pub action: Norm,
    /// Environment state (identity when the model has none).
    pub env_state: Norm,
    /// Where they came from.
    pub source: StatsSource,
    /// Remarks (a feature without statistics passes through unchanged, as in LeRobot).
    pub warnings: Vec<String>,
}

fn hv(
    x: &[f32],
) -> Result<heapless::Vec<f32, { wrist_runtime::config::MAX_VEC_DIM }>, ConvertError> {
    heapless::Vec::from_slice(x)
        .map_err(|_| ConvertError::Stats("statistics longer than 32 values".into()))
}

/// Two statistics of a feature (mean/std or min/max).
type StatPair = (Vec<f32>, Vec<f32>);

/// Looks up one statistic (`mean`, `min`, …) of a feature.
type StatLookup<'a> = dyn Fn(&str) -> Result<Option<Vec<f32>>, ConvertError> + 'a;

/// Builds one feature's Norm from a stats lookup.
fn make_norm(
    mode: &str,
    key: &str,
    len: usize,
    eps: f32,
    get: &StatLookup<'_>,
    warnings: &mut Vec<String>,
) -> Result<Norm, ConvertError> {
    let need = |stat: &str| -> Result<Option<Vec<f32>>, ConvertError> {
        match get(stat)? {
            Some(v) if v.len() == len => Ok(Some(v)),
            Some(v) => Err(ConvertError::Stats(format!(
                "`{key}.{stat}` has {} values, expected {len}",
                v.len()
            ))),
            None => Ok(None),
        }
    };
    // Both statistics present → the mode. A feature without any statistics passes through
    // (LeRobot skips a key absent from its stats); one with statistics that lack the mode's
    // raises in LeRobot, and is a typed error here.
    let mut pair = |a: &str, b: &str| -> Result<Option<StatPair>, ConvertError> {
        match (need(a)?, need(b)?) {
            (Some(x), Some(y)) => Ok(Some((x, y))),
            (x, _) => {
                let mut have = Vec::new();
                for s in KNOWN_STATS {
                    if get(s)?.is_some() {
                        have.push(s.to_string());
                    }
                }
                if have.is_empty() {
                    warnings.push(format!(
                        "no statistics for `{key}`: it passes through unnormalised (as LeRobot does)"
                    ));
                    return Ok(None);
                }
                Err(ConvertError::MissingStat {
                    key: key.to_string(),
                    mode: mode.to_string(),
                    stat: if x.is_none() { a } else { b }.to_string(),
                    have,
                })
            }
        }
    };
    Ok(match mode {
        "IDENTITY" => Norm::Identity,
        "MEAN_STD" => match pair("mean", "std")? {
            Some((m, s)) => Norm::MeanStd {
                mean: hv(&m)?,
                std: hv(&s)?,
                eps,
            },
            None => Norm::Identity,
        },
        "MIN_MAX" => match pair("min", "max")? {
            Some((a, b)) => Norm::MinMax {
                min: hv(&a)?,
                max: hv(&b)?,
                eps,
            },
            None => Norm::Identity,
        },
        "QUANTILES" => match pair("q01", "q99")? {
            Some((a, b)) => Norm::Quantiles {
                q01: hv(&a)?,
                q99: hv(&b)?,
                eps,
            },
            None => Norm::Identity,
        },
        "QUANTILE10" => match pair("q10", "q90")? {
            Some((a, b)) => Norm::Quantile10 {
                q10: hv(&a)?,
                q90: hv(&b)?,
                eps,
            },
            None => Norm::Identity,
        },
        other => return Err(unsupported("normalization mode", other, SUPPORTED_MODES)),
    })
}

/// The statistics LeRobot writes per feature (probed to tell "no statistics" from "not these").
const KNOWN_STATS: [&str; 10] = [
    "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
];

/// Looks up `<key>.<stat>` in a safetensors file.
fn stats_lookup(
    t: &Tensors,
    key: String,
) -> impl Fn(&str) -> Result<Option<Vec<f32>>, ConvertError> + '_ {
    move |stat| Ok(t.get(&format!("{key}.{stat}"))?.map(|d| d.data))
}

/// Finds the processor step `registry_name` in a pipeline json; returns (state_file, config).
fn processor_step(pipeline: &Value, registry_name: &str) -> Option<(String, Value)> {
    pipeline.get("steps")?.as_array()?.iter().find_map(|s| {
        (s.get("registry_name")?.as_str()? == registry_name).then(|| {
            (
                s.get("state_file")
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_string(),
                s.get("config").cloned().unwrap_or(Value::Null),
            )
        })
    })
}

/// Reads the statistics: from the 0.4+ processor files when present, else from ≤0.3 in-model
/// buffers (`normalize_inputs.buffer_observation_image.mean`, …).
pub fn read_stats(dir: &Path, cfg: &ParsedConfig, model: &Tensors) -> Result<Stats, ConvertError> {
    let f = &cfg.features;
    let m = &cfg.model;
    let mode_of = |t: &str| {
        f.norm_mode
            .get(t)
            .cloned()
            .unwrap_or_else(|| "IDENTITY".into())
    };
    let mut warnings = Vec::new();
    let pre = dir.join("policy_preprocessor.json");
    let post = dir.join("policy_postprocessor.json");
    if pre.exists() {
        let pre_v = read_json(&pre)?;
        let (state_file, conf) =
            processor_step(&pre_v, "normalizer_processor").ok_or_else(|| {
                ConvertError::Stats(
                    "policy_preprocessor.json has no normalizer_processor step".into(),
                )
            })?;
        let eps = conf.get("eps").and_then(Value::as_f64).unwrap_or(1e-8) as f32;
        // The processor's own norm_map is what LeRobot applies.
        let pmode = |t: &str| {
            conf.get("norm_map")
                .and_then(|nm| nm.get(t))
                .and_then(Value::as_str)
                .map(str::to_string)
                .unwrap_or_else(|| mode_of(t))
        };
        for t in ["VISUAL", "STATE", "ENV", "ACTION"] {
            if pmode(t) != mode_of(t) {
                warnings.push(format!("normaliser norm_map says {t} → {} but config.json says {}; using the processor's", pmode(t), mode_of(t)));
            }
        }
        let pre_t = Tensors::open(&dir.join(&state_file))?;
        let lookup = |t, key: &str| stats_lookup(t, key.to_string());
        let images = f
            .image_keys
            .iter()
            .map(|k| {
                make_norm(
                    &pmode("VISUAL"),
                    k,
                    IMAGE_CHANNELS,
                    eps,
                    &lookup(&pre_t, k),
                    &mut warnings,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let state = make_norm(
            &pmode("STATE"),
            &f.state_key,
            m.state_dim as usize,
            eps,
            &lookup(&pre_t, &f.state_key),
            &mut warnings,
        )?;
        let env_state = match &f.env_state_key {
            Some(k) => make_norm(
                &pmode("ENV"),
                k,
                m.env_state_dim as usize,
                eps,
                &lookup(&pre_t, k),
                &mut warnings,
            )?,
            None => Norm::Identity,
        };
        let action = if post.exists() {
            let post_v = read_json(&post)?;
            let (sf, pconf) =
                processor_step(&post_v, "unnormalizer_processor").ok_or_else(|| {
                    ConvertError::Stats(
                        "policy_postprocessor.json has no unnormalizer_processor step".into(),
                    )
                })?;
            let peps = pconf.get("eps").and_then(Value::as_f64).unwrap_or(1e-8) as f32;
            let amode = pconf
                .get("norm_map")
                .and_then(|nm| nm.get("ACTION"))
                .and_then(Value::as_str)
                .map(str::to_string)
                .unwrap_or_else(|| mode_of("ACTION"));
            let post_t = Tensors::open(&dir.join(&sf))?;
            let look = stats_lookup(&post_t, f.action_key.clone());
            make_norm(
                &amode,
                &f.action_key,
                m.action_dim as usize,
                peps,
                &look,
                &mut warnings,
            )?
        } else {
            return Err(ConvertError::Stats(
                "policy_preprocessor.json exists but policy_postprocessor.json does not".into(),
            ));
        };
        return Ok(Stats {
            images,
            state,
            action,
            env_state,
            source: StatsSource::Processors,
            warnings,
        });
    }
    // ≤0.3: buffers in model.safetensors, keys with '.' replaced by '_'.
    let buf = |prefix: &str, key: &str| {
        stats_lookup(model, format!("{prefix}.buffer_{}", key.replace('.', "_")))
    };
    let has_old = model
        .names()
        .iter()
        .any(|n| n.starts_with("normalize_inputs.") || n.starts_with("unnormalize_outputs."));
    if !has_old {
        return Err(ConvertError::Stats(
            "no policy_preprocessor.json (LeRobot ≥0.4) and no normalize_inputs.* buffers in model.safetensors (≤0.3)".into(),
        ));
    }
    let eps = 1e-8;
    let images = f
        .image_keys
        .iter()
        .map(|k| {
            make_norm(
                &mode_of("VISUAL"),
                k,
                IMAGE_CHANNELS,
                eps,
                &buf("normalize_inputs", k),
                &mut warnings,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let state = make_norm(
        &mode_of("STATE"),
        &f.state_key,
        m.state_dim as usize,
        eps,
        &buf("normalize_inputs", &f.state_key),
        &mut warnings,
    )?;
    let env_state = match &f.env_state_key {
        Some(k) => make_norm(
            &mode_of("ENV"),
            k,
            m.env_state_dim as usize,
            eps,
            &buf("normalize_inputs", k),
            &mut warnings,
        )?,
        None => Norm::Identity,
    };
    let action = make_norm(
        &mode_of("ACTION"),
        &f.action_key,
        m.action_dim as usize,
        eps,
        &buf("unnormalize_outputs", &f.action_key),
        &mut warnings,
    )?;
    Ok(Stats {
        images,
        state,
        action,
        env_state,
        source: StatsSource::InModel,
        warnings,
    })
}
