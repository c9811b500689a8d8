//! Reading LeRobot `pretrained_model/` folders: config.json (0.6-style draccus JSON, also what
//! ≤0.3 wrote), model.safetensors, and the pre/post-processor normaliser files (0.4+), or the
//! in-model normalisation buffers of ≤0.3 checkpoints.

use crate::error::ConvertError;
use crate::noise_schedule::BetaSchedule;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use wrist_runtime::config::{
    Backbone, BackboneNorm, EncoderConfig, ImageConfig, ModelConfig, Norm, PredictionType,
    UnetConfig, IMAGE_CHANNELS,
};

/// The scheduler settings of config.json.
#[derive(Clone, Debug, PartialEq)]
pub struct SchedulerConfig {
    /// "DDPM" or "DDIM".
    pub kind: String,
    /// num_train_timesteps.
    pub num_train_timesteps: usize,
    /// beta_schedule as written (linear, scaled_linear or squaredcos_cap_v2).
    pub beta_schedule: String,
    /// The betas it names, with beta_start / beta_end.
    pub betas: BetaSchedule,
    /// num_inference_steps (None → num_train_timesteps in LeRobot).
    pub num_inference_steps: Option<usize>,
}

impl SchedulerConfig {
    /// The DDIM step count `wrist convert` uses when `--ddim-steps` is not given: the config's
    /// `num_inference_steps` when it samples with DDIM (null → num_train_timesteps, as LeRobot),
    /// else 10.
    pub fn default_ddim_steps(&self) -> usize {
        if self.kind == "DDIM" {
            self.num_inference_steps.unwrap_or(self.num_train_timesteps)
        } else {
            10
        }
    }
}

/// Feature keys and normalisation modes found in config.json.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// The camera keys (e.g. `observation.image`, or `observation.images.top`,
    /// `observation.images.wrist`), in LeRobot's order: the order of `input_features` in
    /// config.json, which is the order LeRobot stacks the frames in.
    pub image_keys: Vec<String>,
    /// The state key (`observation.state`).
    pub state_key: String,
    /// The action key (`action`).
    pub action_key: String,
    /// The environment-state key (`observation.environment_state`), when the config has an ENV
    /// feature.
    pub env_state_key: Option<String>,
    /// normalization_mapping: VISUAL/STATE/ENV/ACTION → mode.
    pub norm_mode: BTreeMap<String, String>,
}

/// Everything taken from config.json.
#[derive(Clone, Debug)]
pub struct ParsedConfig {
    /// The runtime model config.
    pub model: ModelConfig,
    /// Scheduler settings.
    pub scheduler: SchedulerConfig,
    /// Feature keys.
    pub features: Features,
    /// Non-fatal remarks (ignored training-only settings, …).
    pub warnings: Vec<String>,
}

fn field<'a>(v: &'a Value, k: &str) -> Result<&'a Value, ConvertError> {
    v.get(k)
        .ok_or_else(|| ConvertError::MissingField(k.to_string()))
}
fn bad(k: &str, why: impl Into<String>) -> ConvertError {
    ConvertError::BadField {
        field: k.to_string(),
        why: why.into(),
    }
}
fn get_usize(v: &Value, k: &str) -> Result<usize, ConvertError> {
    field(v, k)?
        .as_u64()
        .map(|x| x as usize)
        .ok_or_else(|| bad(k, "expected a non-negative integer"))
}
fn get_bool(v: &Value, k: &str) -> Result<bool, ConvertError> {
    field(v, k)?
        .as_bool()
        .ok_or_else(|| bad(k, "expected true or false"))
}
fn get_f64(v: &Value, k: &str) -> Result<f64, ConvertError> {
    field(v, k)?
        .as_f64()
        .ok_or_else(|| bad(k, "expected a number"))
}
fn get_str<'a>(v: &'a Value, k: &str) -> Result<&'a str, ConvertError> {
    field(v, k)?
        .as_str()
        .ok_or_else(|| bad(k, "expected a string"))
}
fn usize_list(v: &Value, k: &str) -> Result<Vec<usize>, ConvertError> {
    let a = v
        .as_array()
        .ok_or_else(|| bad(k, "expected a list of integers"))?;
    a.iter()
        .map(|x| {
            x.as_u64()
                .map(|x| x as usize)
                .ok_or_else(|| bad(k, "expected a list of integers"))
        })
        .collect()
}
fn unsupported(setting: &str, value: impl ToString, why: &str) -> ConvertError {
    ConvertError::Unsupported {
        setting: setting.to_string(),
        value: value.to_string(),
        why: why.to_string(),
    }
}
fn u16_of(k: &str, x: usize) -> Result<u16, ConvertError> {
    u16::try_from(x).map_err(|_| bad(k, "too large"))
}

/// Parses a LeRobot diffusion config.json into the runtime config, refusing every setting that
/// changes inference and is not implemented (the message names it).
pub fn parse_config(text: &str) -> Result<ParsedConfig, ConvertError> {
    let v: Value = serde_json::from_str(text)
        .map_err(|e| bad("config.json", format!("not valid JSON: {e}")))?;
    let mut warnings = Vec::new();
    let ty = get_str(&v, "type")?;
    if ty != "diffusion" {
        return Err(unsupported(
            "type",
            ty,
            "wrist converts LeRobot diffusion policies only",
        ));
    }

    // Features.
    let inputs = field(&v, "input_features")?
        .as_object()
        .ok_or_else(|| bad("input_features", "expected an object"))?;
    let mut images = Vec::new();
    let mut state = None;
    let mut env = None;
    // serde_json's map is sorted by key; the camera order is the file's key order
    let order = input_feature_order(text)?;
    let mut inputs: Vec<(&String, &Value)> = inputs.iter().collect();
    inputs.sort_by_key(|(k, _)| order.iter().position(|o| o == *k));
    for (k, f) in inputs {
        let t = get_str(f, "type").map_err(|_| {
            bad(
                &format!("input_features.{k}.type"),
                "missing or not a string",
            )
        })?;
        let shape = usize_list(field(f, "shape")?, &format!("input_features.{k}.shape"))?;
        match t {
            "VISUAL" => images.push((k.clone(), shape)),
            "STATE" => {
                if state.is_some() {
                    return Err(unsupported(
                        "input_features",
                        k,
                        "more than one STATE feature",
                    ));
                }
                state = Some((k.clone(), shape))
            }
            "ENV" => {
                if env.is_some() {
                    return Err(unsupported(
                        "input_features",
                        k,
                        "more than one ENV feature",
                    ));
                }
                env = Some((k.clone(), shape))
            }
            other => {
                return Err(unsupported(
                    &format!("input_features.{k}.type"),
                    other,
                    "unknown feature type",
                ))
            }
        }
    }
    if images.is_empty() && env.is_none() {
        return Err(unsupported(
            "input_features",
            "no VISUAL or ENV feature",
            "a camera or an environment state input is required (LeRobot requires one too)",
        ));
    }
    if images.len() > wrist_runtime::config::MAX_CAMERAS {
        return Err(unsupported(
            "input_features",
            format!("{} VISUAL features", images.len()),
            "at most 4 cameras are supported",
        ));
    }
    // without a camera (environment state only) the image settings are unused
    let ishape = images
        .first()
        .map_or_else(|| vec![IMAGE_CHANNELS, 4, 4], |i| i.1.clone());
    for (k, shape) in &images {
        if shape.len() != 3 || shape[0] != IMAGE_CHANNELS {
            return Err(unsupported(
                &format!("input_features.{k}.shape"),
                format!("{shape:?}"),
                "images must be [3, H, W]",
            ));
        }
        // LeRobot's validate_features refuses cameras of different shapes too
        if *shape != ishape {
            return Err(bad(
                &format!("input_features.{k}.shape"),
                format!(
                    "{shape:?} differs from {}'s {ishape:?}: LeRobot needs one shape for every camera",
                    images[0].0
                ),
            ));
        }
    }
    let n_cameras = images.len();
    let image_keys: Vec<String> = images.into_iter().map(|(k, _)| k).collect();
    let (state_key, sshape) = state.ok_or_else(|| {
        unsupported(
            "input_features",
            "no STATE feature",
            "a robot state input is required",
        )
    })?;
    if sshape.len() != 1 {
        return Err(bad(
            &format!("input_features.{state_key}.shape"),
            "expected [state_dim]",
        ));
    }
    let env_dim = match &env {
        None => 0,
        Some((k, shape)) => match shape[..] {
            [d] if (1..=wrist_runtime::config::MAX_VEC_DIM).contains(&d) => d,
            _ => {
                return Err(unsupported(
                    &format!("input_features.{k}.shape"),
                    format!("{shape:?}"),
                    "the environment state must be [env_dim] with env_dim in 1..=32",
                ))
            }
        },
    };
    let outputs = field(&v, "output_features")?
        .as_object()
        .ok_or_else(|| bad("output_features", "expected an object"))?;
    let mut action = None;
    for (k, f) in outputs {
        if get_str(f, "type")? == "ACTION" {
            action = Some((
                k.clone(),
                usize_list(field(f, "shape")?, &format!("output_features.{k}.shape"))?,
            ));
        }
    }
    let (action_key, ashape) = action.ok_or_else(|| bad("output_features", "no ACTION feature"))?;
    if ashape.len() != 1 {
        return Err(bad(
            &format!("output_features.{action_key}.shape"),
            "expected [action_dim]",
        ));
    }
    let nm = field(&v, "normalization_mapping")?
        .as_object()
        .ok_or_else(|| bad("normalization_mapping", "expected an object"))?;
    let mut norm_mode = BTreeMap::new();
    for (k, m) in nm {
        let m = m
            .as_str()
            .ok_or_else(|| bad("normalization_mapping", "modes must be strings"))?;
        if !matches!(
            m,
            "MEAN_STD" | "MIN_MAX" | "QUANTILES" | "QUANTILE10" | "IDENTITY"
        ) {
            return Err(unsupported(
                &format!("normalization_mapping.{k}"),
                m,
                &format!("supported: {SUPPORTED_MODES}"),
            ));
        }
        norm_mode.insert(k.clone(), m.to_string());
    }

    // Encoder.
    let backbone_name = get_str(&v, "vision_backbone")?;
    let backbone = Backbone::from_name(backbone_name).ok_or_else(|| {
        unsupported(
            "vision_backbone",
            backbone_name,
            "supported: resnet18, resnet34, resnet50, resnet101, resnet152",
        )
    })?;
    // resize_shape / crop_ratio / crop_shape as LeRobot's DiffusionConfig.__post_init__ derives
    // them on load: with a resize, the crop is int(resize · crop_ratio) where crop_ratio < 1 and
    // none where it is 1 (crop_shape as saved is then ignored); without one, crop_shape as is.
    let resize = match v.get("resize_shape") {
        None | Some(Value::Null) => None,
        Some(r) => {
            let r = usize_list(r, "resize_shape")?;
            if r.len() != 2 || r.contains(&0) {
                return Err(bad(
                    "resize_shape",
                    "expected [height, width] of positive sides or null",
                ));
            }
            Some((u16_of("resize_shape", r[0])?, u16_of("resize_shape", r[1])?))
        }
    };
    let crop_ratio = match v.get("crop_ratio") {
        None => 1.0,
        Some(cr) => cr
            .as_f64()
            .ok_or_else(|| bad("crop_ratio", "expected a number"))?,
    };
    if !(crop_ratio > 0.0 && crop_ratio <= 1.0) {
        return Err(bad("crop_ratio", format!("{crop_ratio} must be in (0, 1]")));
    }
    let saved_crop = match field(&v, "crop_shape")? {
        Value::Null => None,
        c => {
            let c = usize_list(c, "crop_shape")?;
            if c.len() != 2 {
                return Err(bad("crop_shape", "expected [height, width] or null"));
            }
            Some((c[0], c[1]))
        }
    };
    let crop = match resize {
        Some((rh, rw)) => {
            let derived = (crop_ratio < 1.0).then_some((
                (rh as f64 * crop_ratio) as usize,
                (rw as f64 * crop_ratio) as usize,
            ));
            if derived != saved_crop {
                warnings.push(format!(
                    "crop_shape {saved_crop:?} differs from what LeRobot derives from resize_shape \
                     {resize:?} and crop_ratio {crop_ratio} ({derived:?}); using LeRobot's"
                ));
            }
            derived
        }
        None => {
            if let Some(c) = saved_crop.filter(|_| n_cameras > 0) {
                if c.0 > ishape[1] || c.1 > ishape[2] {
                    return Err(bad(
                        "crop_shape",
                        format!("{c:?} does not fit in the image {ishape:?}"),
                    ));
                }
            }
            saved_crop
        }
    };
    let crop = match crop {
        Some((h, w)) if h == 0 || w == 0 => {
            return Err(bad(
                "crop_ratio",
                format!("{crop_ratio} gives an empty crop of {resize:?}"),
            ))
        }
        Some((h, w)) => Some((u16_of("crop_shape", h)?, u16_of("crop_shape", w)?)),
        None => None,
    };
    let use_gn = get_bool(&v, "use_group_norm")?;
    let sep = get_bool(&v, "use_separate_rgb_encoder_per_camera")?;
    let kp = get_usize(&v, "spatial_softmax_num_keypoints")?;

    // UNet.
    let down_dims = usize_list(field(&v, "down_dims")?, "down_dims")?;
    if down_dims.is_empty() || down_dims.len() > wrist_runtime::config::MAX_LEVELS {
        return Err(unsupported(
            "down_dims",
            format!("{down_dims:?}"),
            "1 to 4 levels are supported",
        ));
    }
    let mut dd = heapless::Vec::new();
    for &d in &down_dims {
        dd.push(u32::try_from(d).map_err(|_| bad("down_dims", "too large"))?)
            .map_err(|_| bad("down_dims", "too many"))?;
    }
    let unet = UnetConfig {
        down_dims: dd,
        kernel_size: u16_of("kernel_size", get_usize(&v, "kernel_size")?)?,
        n_groups: u16_of("n_groups", get_usize(&v, "n_groups")?)?,
        step_embed_dim: u16_of(
            "diffusion_step_embed_dim",
            get_usize(&v, "diffusion_step_embed_dim")?,
        )?,
        film_scale: get_bool(&v, "use_film_scale_modulation")?,
    };

    // Scheduler and sampling.
    let kind = get_str(&v, "noise_scheduler_type")?.to_string();
    if kind != "DDPM" && kind != "DDIM" {
        return Err(unsupported("noise_scheduler_type", &kind, "DDPM or DDIM"));
    }
    let beta_schedule = get_str(&v, "beta_schedule")?.to_string();
    let betas = if beta_schedule == "squaredcos_cap_v2" {
        BetaSchedule::SquaredcosCapV2
    } else {
        let (start, end) = (get_f64(&v, "beta_start")?, get_f64(&v, "beta_end")?);
        BetaSchedule::from_config(&beta_schedule, start, end).map_err(|(f, why)| {
            if f == "beta_schedule" {
                unsupported(f, &beta_schedule, &why)
            } else {
                bad(f, why)
            }
        })?
    };
    let num_train_timesteps = get_usize(&v, "num_train_timesteps")?;
    let num_inference_steps = match field(&v, "num_inference_steps")? {
        Value::Null => None,
        x => Some(
            x.as_u64()
                .ok_or_else(|| bad("num_inference_steps", "expected an integer or null"))?
                as usize,
        ),
    };
    let prediction = match get_str(&v, "prediction_type")? {
        "epsilon" => PredictionType::Epsilon,
        "sample" => PredictionType::Sample,
        "v_prediction" => PredictionType::VPrediction,
        other => {
            return Err(unsupported(
                "prediction_type",
                other,
                "epsilon, sample or v_prediction",
            ))
        }
    };
    let clip_sample = if get_bool(&v, "clip_sample")? {
        Some(get_f64(&v, "clip_sample_range")? as f32)
    } else {
        None
    };
    if prediction == PredictionType::VPrediction {
        warnings.push(
            "prediction_type v_prediction: LeRobot's DiffusionConfig (0.6.1, 0.7.1) refuses it when \
             loading this config, so LeRobot cannot run this checkpoint as saved; wrist samples it \
             as diffusers' DDIMScheduler does"
                .into(),
        );
    }
    if v.get("use_amp").and_then(Value::as_bool) == Some(true) {
        warnings.push(
            "use_amp is true: LeRobot would evaluate under autocast; wrist runs float32".into(),
        );
    }

    let model = ModelConfig {
        n_obs_steps: u16_of("n_obs_steps", get_usize(&v, "n_obs_steps")?)?,
        horizon: u16_of("horizon", get_usize(&v, "horizon")?)?,
        n_action_steps: u16_of("n_action_steps", get_usize(&v, "n_action_steps")?)?,
        state_dim: u16_of("state_dim", sshape[0])?,
        action_dim: u16_of("action_dim", ashape[0])?,
        image: if n_cameras == 0 {
            ImageConfig::NO_CAMERA
        } else {
            ImageConfig {
                height: u16_of("image height", ishape[1])?,
                width: u16_of("image width", ishape[2])?,
                resize,
                crop,
            }
        },
        encoder: EncoderConfig {
            norm: if use_gn {
                BackboneNorm::GroupNorm
            } else {
                BackboneNorm::FoldedBatchNorm
            },
            num_keypoints: u16_of("spatial_softmax_num_keypoints", kp)?,
            separate_per_camera: sep,
            // what the checkpoint has; `wrist convert` chooses the stored form
            winograd_layers: 0,
            backbone,
        },
        unet,
        prediction,
        clip_sample,
        env_state_dim: u16_of("env_state_dim", env_dim)?,
        n_cameras: n_cameras as u8,
    };
    model.validate().map_err(|(f, why)| bad(f, why))?;
    Ok(ParsedConfig {
        model,
        scheduler: SchedulerConfig {
            kind,
            num_train_timesteps,
            beta_schedule,
            betas,
            num_inference_steps,
        },
        features: Features {
            image_keys,
            state_key,
            action_key,
            env_state_key: env.map(|(k, _)| k),
            norm_mode,
        },
        warnings,
    })
}

/// The keys of config.json's `input_features` in the file's order (serde_json's `Value` map
/// sorts them; LeRobot keeps the file's order, and stacks the cameras in it).
fn input_feature_order(text: &str) -> Result<Vec<String>, ConvertError> {
    use serde::de::{Deserializer, IgnoredAny, MapAccess, Visitor};
    struct Keys(Vec<String>);
    impl<'de> serde::Deserialize<'de> for Keys {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Keys;
                fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                    f.write_str("an object")
                }
                fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Keys, A::Error> {
                    let mut keys = Vec::new();
                    while let Some(k) = m.next_key::<String>()? {
                        m.next_value::<IgnoredAny>()?;
                        keys.push(k);
                    }
                    Ok(Keys(keys))
                }
            }
            d.deserialize_map(V)
        }
    }
    #[derive(serde::Deserialize)]
    struct Top {
        input_features: Keys,
    }
    serde_json::from_str::<Top>(text)
        .map(|t| t.input_features.0)
        .map_err(|e| bad("input_features", format!("cannot read its key order: {e}")))
}

/// A safetensors file, read into memory.
pub struct Tensors {
    /// Path (for messages).
    pub path: PathBuf,
    bytes: Vec<u8>,
}

/// One tensor read from a safetensors file.
#[derive(Clone, Debug)]
pub struct TensorData {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: Vec<f32>,
}

impl Tensors {
    /// Reads `path` and checks that it parses.
    pub fn open(path: &Path) -> Result<Self, ConvertError> {
        let bytes = std::fs::read(path).map_err(|e| ConvertError::Io {
            path: path.display().to_string(),
            why: e.to_string(),
        })?;
        Self::from_bytes(path, bytes)
    }

    /// Checks that `bytes` parse as safetensors; `path` names them in messages.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, ConvertError> {
        safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ConvertError::Safetensors {
            file: path.display().to_string(),
            why: e.to_string(),
        })?;
        Ok(Tensors {
            path: path.to_path_buf(),
            bytes,
        })
    }

    fn st(&self) -> safetensors::SafeTensors<'_> {
        safetensors::SafeTensors::deserialize(&self.bytes).expect("checked in open")
    }

    /// All tensor names.
    pub fn names(&self) -> Vec<String> {
        self.st()
            .names()
            .into_iter()
            .map(|s| s.to_string())
            .collect()
    }

    /// Whether `key` exists.
    pub fn contains(&self, key: &str) -> bool {
        self.st().tensor(key).is_ok()
    }

    /// Reads `key` as f32 values (F32 only), checking they are finite.
    pub fn get(&self, key: &str) -> Result<Option<TensorData>, ConvertError> {
        let st = self.st();
        let t = match st.tensor(key) {
            Ok(t) => t,
            Err(_) => return Ok(None),
        };
        let file = self.path.display().to_string();
        if t.dtype() != safetensors::Dtype::F32 {
            return Err(ConvertError::DType {
                file,
                key: key.into(),
                found: format!("{:?}", t.dtype()),
            });
        }
        let data: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(ConvertError::NonFinite {
                file,
                key: key.into(),
                index: i,
            });
        }
        Ok(Some(TensorData {
            shape: t.shape().to_vec(),
            data,
        }))
    }

    /// Reads `key`, failing with a message naming it when absent.
    pub fn require(&self, key: &str) -> Result<TensorData, ConvertError> {
        self.get(key)?
            .ok_or_else(|| ConvertError::MissingKey { key: key.into() })
    }

    /// Reads `key` and checks its shape.
    pub fn require_shape(&self, key: &str, shape: &[usize]) -> Result<TensorData, ConvertError> {
        let t = self.require(key)?;
        if t.shape != shape {
            return Err(ConvertError::Shape {
                key: key.into(),
                expected: shape.to_vec(),
                found: t.shape,
            });
        }
        Ok(t)
    }
}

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

/// The normalisation modes of LeRobot's `NormalizationMode` (0.6.1 and 0.7.1), all supported.
const SUPPORTED_MODES: &str = "MEAN_STD, MIN_MAX, QUANTILES, QUANTILE10 or IDENTITY";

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

fn read_json(path: &Path) -> Result<Value, ConvertError> {
    let t = std::fs::read_to_string(path).map_err(|e| ConvertError::Io {
        path: path.display().to_string(),
        why: e.to_string(),
    })?;
    serde_json::from_str(&t).map_err(|e| ConvertError::BadField {
        field: path.display().to_string(),
        why: e.to_string(),
    })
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
