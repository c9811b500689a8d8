//! config.json of a LeRobot diffusion policy: the runtime's model config, the scheduler
//! settings and the feature keys, with every unsupported setting refused by name.

use super::json::{
    bad, field, get_bool, get_f64, get_str, get_usize, u16_of, unsupported, usize_list,
};
use crate::error::ConvertError;
use crate::noise_schedule::BetaSchedule;
use serde_json::Value;
use std::collections::BTreeMap;
use wrist_runtime::config::{
    Backbone, BackboneNorm, EncoderConfig, ImageConfig, ModelConfig, PredictionType, UnetConfig,
    IMAGE_CHANNELS,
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

/// The normalisation modes of LeRobot's `NormalizationMode` (0.6.1 and 0.7.1), all supported.
pub(super) const SUPPORTED_MODES: &str = "MEAN_STD, MIN_MAX, QUANTILES, QUANTILE10 or IDENTITY";
