//! The converter: ≤0.3 checkpoint layout, refusals that name the setting, key/shape errors
//! that name the key, and `inspect`'s MAC counts against the spec.

use std::collections::BTreeMap;
use std::path::Path;
use wrist_convert::lerobot::{parse_config, StatsSource};
use wrist_convert::{convert_dir, ConvertError, ConvertOptions};
use wrist_tests::{assert_within, materialize, run_golden};

fn read_all(p: &Path) -> BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)> {
    let b = std::fs::read(p).unwrap();
    let st = safetensors::SafeTensors::deserialize(&b).unwrap();
    st.tensors()
        .into_iter()
        .map(|(k, t)| (k, (t.dtype(), t.shape().to_vec(), t.data().to_vec())))
        .collect()
}

fn write_all(p: &Path, m: &BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)>) {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = m
        .iter()
        .map(|(k, (d, s, b))| {
            (
                k.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::tensor::serialize_to_file(views, None, p).unwrap();
}

/// LeRobot ≤0.3 kept the statistics inside model.safetensors (spec §5.7 / §2.3) and had no
/// processor files. Built from the 0.6.1 pusht-small case; the expected outputs stay the 0.6.1
/// ones (the old formula differs from 0.4+ only at ulp level, and LeRobot 0.6.1 ignores the
/// old buffers).
#[test]
fn legacy_layout_with_in_model_statistics() {
    let c = materialize("pusht-small").unwrap();
    let dir = c.model_dir();
    let pre = read_all(&dir.join("policy_preprocessor_step_3_normalizer_processor.safetensors"));
    let mut model = read_all(&dir.join("model.safetensors"));
    for (k, v) in &pre {
        let (feat, stat) = k.rsplit_once('.').unwrap();
        let buf = feat.replace('.', "_");
        let prefix = if feat == "action" {
            "normalize_targets"
        } else {
            "normalize_inputs"
        };
        model.insert(format!("{prefix}.buffer_{buf}.{stat}"), v.clone());
        if feat == "action" {
            model.insert(
                format!("unnormalize_outputs.buffer_{buf}.{stat}"),
                v.clone(),
            );
        }
    }
    write_all(&dir.join("model.safetensors"), &model);
    for f in std::fs::read_dir(&dir).unwrap() {
        let f = f.unwrap();
        if f.file_name().to_string_lossy().starts_with("policy_") {
            std::fs::remove_file(f.path()).unwrap();
        }
    }
    let conv = convert_dir(
        &dir,
        &ConvertOptions {
            ddim_steps: Some(10),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(conv.stats_source, StatsSource::InModel);
    let (e, b, _) = run_golden(&dir, &c.io_path()).unwrap();
    assert_within("legacy-layout(pusht-small)", &e, &b);
}

fn config_text() -> String {
    let p = wrist_tests::policy_fixtures().join("pusht-small/pretrained_model/config.json");
    std::fs::read_to_string(p).unwrap()
}

fn with(field: &str, value: serde_json::Value) -> String {
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v[field] = value;
    v.to_string()
}

#[test]
fn unsupported_settings_are_refused_by_name() {
    use serde_json::json;
    let cases = [
        ("beta_schedule", json!("sigmoid")),
        ("beta_schedule", json!("cosine")),
        ("prediction_type", json!("x0")),
        ("vision_backbone", json!("resnet200")),
        ("vision_backbone", json!("wide_resnet50_2")),
        ("type", json!("act")),
    ];
    for (f, v) in cases {
        match parse_config(&with(f, v.clone())) {
            Err(ConvertError::Unsupported { setting, .. }) => assert_eq!(setting, f),
            other => panic!("{f} = {v}: {other:?}"),
        }
    }
    // resize_shape / crop_ratio as LeRobot derives them: with a resize, the crop is
    // int(resize · crop_ratio) (none at 1.0); without one, crop_ratio plays no part
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v["resize_shape"] = json!([80, 90]);
    v["crop_ratio"] = json!(0.9);
    let c = parse_config(&v.to_string()).unwrap();
    assert_eq!(
        (c.model.image.resize, c.model.image.crop),
        (Some((80, 90)), Some((72, 81)))
    );
    assert!(
        c.warnings.iter().any(|w| w.contains("crop_shape")),
        "{:?}",
        c.warnings
    );
    v["crop_ratio"] = json!(1.0);
    let c = parse_config(&v.to_string()).unwrap();
    assert_eq!(
        (c.model.image.resize, c.model.image.crop),
        (Some((80, 90)), None)
    );
    let c = parse_config(&with("crop_ratio", json!(0.5))).unwrap();
    assert_eq!(
        (c.model.image.resize, c.model.image.crop),
        (None, Some((84, 84)))
    );
    for (f, val) in [
        ("crop_ratio", json!(1.5)),
        ("crop_ratio", json!(0.0)),
        ("resize_shape", json!([0, 64])),
        ("resize_shape", json!([64])),
    ] {
        assert!(
            matches!(parse_config(&with(f, val.clone())), Err(ConvertError::BadField { field, .. }) if field == f),
            "{f} = {val}"
        );
    }
    // more than a 16× downscale: refused by name
    let e = parse_config(&with("resize_shape", json!([5, 96]))).unwrap_err();
    assert!(e.to_string().contains("resize_shape"), "{e}");
    // linear betas need beta_start / beta_end in (0, 1)
    assert!(matches!(
        parse_config(&with("beta_schedule", json!("linear"))),
        Ok(c) if c.scheduler.betas == wrist_convert::noise_schedule::BetaSchedule::Linear { start: 1e-4, end: 0.02 }
    ));
    let mut v: serde_json::Value =
        serde_json::from_str(&with("beta_schedule", json!("linear"))).unwrap();
    v["beta_start"] = json!(0.0);
    assert!(
        matches!(parse_config(&v.to_string()), Err(ConvertError::BadField { field, .. }) if field == "beta_start")
    );
    // v_prediction runs, with a warning that LeRobot's own config validation refuses it
    let c = parse_config(&with("prediction_type", json!("v_prediction"))).unwrap();
    assert_eq!(
        c.model.prediction,
        wrist_runtime::config::PredictionType::VPrediction
    );
    assert!(
        c.warnings.iter().any(|w| w.contains("v_prediction")),
        "{:?}",
        c.warnings
    );
    // two cameras
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v["input_features"]["observation.images.wrist"] =
        json!({"type": "VISUAL", "shape": [3, 96, 96]});
    let c = parse_config(&v.to_string()).unwrap();
    assert_eq!(c.model.n_cameras, 2);
    assert_eq!(c.model.global_cond_dim(), 2 * (2 + 2 * 64));
    // neither a camera nor an environment state: refused (LeRobot refuses it too)
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v["input_features"]
        .as_object_mut()
        .unwrap()
        .remove("observation.image");
    let e = parse_config(&v.to_string()).unwrap_err();
    assert!(
        matches!(&e, ConvertError::Unsupported { setting, .. } if setting == "input_features"),
        "{e}"
    );
    assert!(e.to_string().contains("environment state"), "{e}");
    // environment state: [env_dim] with env_dim in 1..=32 is read; other shapes are refused
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v["input_features"]["observation.environment_state"] = json!({"type": "ENV", "shape": [16]});
    let c = parse_config(&v.to_string()).unwrap();
    assert_eq!(c.model.env_state_dim, 16);
    assert_eq!(c.model.global_cond_dim(), 2 * (2 + 64 + 16));
    assert_eq!(
        c.features.env_state_key.as_deref(),
        Some("observation.environment_state")
    );
    for shape in [json!([4, 4]), json!([0]), json!([33])] {
        v["input_features"]["observation.environment_state"]["shape"] = shape.clone();
        match parse_config(&v.to_string()) {
            Err(ConvertError::Unsupported { setting, .. }) => assert_eq!(
                setting,
                "input_features.observation.environment_state.shape"
            ),
            other => panic!("ENV shape {shape}: {other:?}"),
        }
    }
    // an environment state without a camera (the env-state-only fixture): no encoder, the
    // image settings (crop_shape [84, 84] as saved) are unused and stored as NO_CAMERA
    let p = wrist_tests::policy_fixtures().join("env-state-only/pretrained_model/config.json");
    let c = parse_config(&std::fs::read_to_string(p).unwrap()).unwrap();
    assert_eq!(c.model.n_cameras, 0);
    assert_eq!(c.model.image, wrist_runtime::config::ImageConfig::NO_CAMERA);
    assert_eq!(c.model.global_cond_dim(), 2 * (2 + 16));
    assert!(c.features.image_keys.is_empty());
    // missing field: never a default
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    v.as_object_mut().unwrap().remove("horizon");
    assert!(
        matches!(parse_config(&v.to_string()), Err(ConvertError::MissingField(f)) if f == "horizon")
    );
    // horizon not a multiple of 2^levels
    assert!(matches!(
        parse_config(&with("horizon", json!(12))),
        Err(ConvertError::BadField { .. })
    ));
    // crop larger than the image
    assert!(matches!(
        parse_config(&with("crop_shape", json!([100, 84]))),
        Err(ConvertError::BadField { .. })
    ));
}

#[test]
fn missing_tensor_and_wrong_shape_name_the_key() {
    let (tmp, _) = wrist_tests::tiny_checkpoint().unwrap();
    let dir = tmp.path();
    // wrong shape: config says kernel_size 3, the weights are k = 5
    let orig = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&orig).unwrap();
    v["kernel_size"] = serde_json::json!(3);
    std::fs::write(dir.join("config.json"), v.to_string()).unwrap();
    match convert_dir(dir, &ConvertOptions::default()) {
        Err(ConvertError::Shape {
            key,
            expected,
            found,
        }) => {
            assert_eq!(key, "diffusion.unet.down_modules.0.0.conv1.block.0.weight");
            assert_eq!((expected, found), (vec![8, 2, 3], vec![8, 2, 5]));
        }
        other => panic!("{other:?}"),
    }
    std::fs::write(dir.join("config.json"), &orig).unwrap();
    // missing tensor
    let mut m = read_all(&dir.join("model.safetensors"));
    m.remove("diffusion.unet.mid_modules.1.cond_encoder.1.bias");
    write_all(&dir.join("model.safetensors"), &m);
    match convert_dir(dir, &ConvertOptions::default()) {
        Err(e @ ConvertError::MissingKey { .. }) => {
            assert!(
                e.to_string()
                    .contains("diffusion.unet.mid_modules.1.cond_encoder.1.bias"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    // NaN in a weight
    let mut m = read_all(&dir.join("model.safetensors"));
    m.insert(
        "diffusion.unet.mid_modules.1.cond_encoder.1.bias".into(),
        (
            safetensors::Dtype::F32,
            vec![32],
            [f32::NAN; 32]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        ),
    );
    write_all(&dir.join("model.safetensors"), &m);
    assert!(matches!(
        convert_dir(dir, &ConvertOptions::default()),
        Err(ConvertError::NonFinite { index: 0, .. })
    ));
    // garbage safetensors
    std::fs::write(dir.join("model.safetensors"), b"not a safetensors file").unwrap();
    assert!(matches!(
        convert_dir(dir, &ConvertOptions::default()),
        Err(ConvertError::Safetensors { .. })
    ));
}

#[test]
fn ddim_steps_default_and_override() {
    let (tmp, _) = wrist_tests::tiny_checkpoint().unwrap();
    // Push-T config says DDPM → 10 DDIM steps by default
    let c = convert_dir(tmp.path(), &ConvertOptions::default()).unwrap();
    assert_eq!(c.ddim_steps, 10);
    let c = convert_dir(
        tmp.path(),
        &ConvertOptions {
            ddim_steps: Some(25),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(c.ddim_steps, 25);
    assert!(convert_dir(
        tmp.path(),
        &ConvertOptions {
            ddim_steps: Some(101),
            ..Default::default()
        }
    )
    .is_err());
    // a DDIM config with num_inference_steps uses it
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("config.json")).unwrap())
            .unwrap();
    v["noise_scheduler_type"] = serde_json::json!("DDIM");
    v["num_inference_steps"] = serde_json::json!(7);
    std::fs::write(tmp.path().join("config.json"), v.to_string()).unwrap();
    assert_eq!(
        convert_dir(tmp.path(), &ConvertOptions::default())
            .unwrap()
            .ddim_steps,
        7
    );
}

/// MAC counts of `wrist inspect` equal the spec's (shared/spec/lerobot-diffusion.md §6, measured
/// with torch.utils.flop_counter).
#[test]
fn mac_counts_match_spec() {
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    for (dims, per_step) in [
        ([512, 1024, 2048], 1_169_522_688u64),
        ([256, 512, 1024], 294_371_328),
        ([64, 128, 256], 19_230_720),
    ] {
        v["down_dims"] = serde_json::json!(dims);
        let cfg = parse_config(&v.to_string()).unwrap().model;
        let m = wrist_convert::inspect::macs(&cfg);
        assert_eq!(m.unet_total(), per_step, "{dims:?}");
        assert_eq!(m.encoder_total(), 296_209_728);
        if dims[0] == 512 {
            let get = |k: &str| m.unet.iter().find(|x| x.0 == k).unwrap().1;
            assert_eq!(get("step encoder"), 131_072);
            assert_eq!(get("down.0") + get("down.1") + get("down.2"), 538_599_424);
            assert_eq!(get("mid"), 337_674_240);
            assert_eq!(get("up.0") + get("up.1"), 272_130_048);
            assert_eq!(get("final"), 20_987_904);
            let enc = |k: &str| m.encoder.iter().find(|x| x.0 == k).unwrap().1;
            assert_eq!(enc("conv1"), 16_595_712);
            assert_eq!(enc("layer1"), 65_028_096);
            assert_eq!(enc("layer2"), 63_438_848);
            assert_eq!(enc("layer3"), 75_497_472);
            assert_eq!(enc("layer4"), 75_497_472);
        }
    }
}

/// Encoder MACs of every backbone equal torch.utils.flop_counter's on LeRobot 0.6.1's
/// `DiffusionRgbEncoder` (84×84 crop of a 96×96 frame, 32 keypoints; FLOPs/2), and the trunk
/// parameter counts torchvision's (children up to layer4).
#[test]
fn mac_counts_of_every_backbone_match_torch() {
    let mut v: serde_json::Value = serde_json::from_str(&config_text()).unwrap();
    for (name, macs) in [
        ("resnet18", 296_209_728u64),
        ("resnet34", 612_429_120),
        ("resnet50", 682_888_512),
        ("resnet101", 1_364_725_056),
        ("resnet152", 2_020_937_024),
    ] {
        v["vision_backbone"] = serde_json::json!(name);
        let cfg = parse_config(&v.to_string()).unwrap().model;
        assert_eq!(cfg.encoder.backbone.name(), name);
        let m = wrist_convert::inspect::macs(&cfg);
        assert_eq!(m.encoder_total(), macs, "{name}");
    }
}

/// Quantile normalisation (LeRobot's QUANTILES / QUANTILE10): converted from the processor
/// files' q01/q99 (q10/q90); a quantile mode whose statistics lack them is a typed error naming
/// the feature and the statistic (LeRobot raises too), and the blob round-trips the mode.
#[test]
fn quantile_modes_read_their_statistics() {
    use wrist_runtime::config::Norm;
    for (mode, lo, hi) in [("QUANTILES", "q01", "q99"), ("QUANTILE10", "q10", "q90")] {
        let c = materialize("pusht-small").unwrap();
        let dir = c.model_dir();
        // config.json and both processors: STATE and ACTION use the mode
        let cfg_p = dir.join("config.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&cfg_p).unwrap()).unwrap();
        v["normalization_mapping"]["STATE"] = mode.into();
        v["normalization_mapping"]["ACTION"] = mode.into();
        std::fs::write(&cfg_p, v.to_string()).unwrap();
        for f in ["policy_preprocessor.json", "policy_postprocessor.json"] {
            let p = dir.join(f);
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            for step in v["steps"].as_array_mut().unwrap() {
                if let Some(nm) = step["config"].get_mut("norm_map") {
                    nm["STATE"] = mode.into();
                    nm["ACTION"] = mode.into();
                }
            }
            std::fs::write(&p, v.to_string()).unwrap();
        }
        let opts = ConvertOptions {
            ddim_steps: Some(10),
            ..Default::default()
        };
        // the generator's statistics have min/max/mean/std only
        match convert_dir(&dir, &opts) {
            Err(ConvertError::MissingStat {
                key,
                mode: m,
                stat,
                have,
            }) => {
                assert_eq!(
                    (key.as_str(), m.as_str(), stat.as_str()),
                    ("observation.state", mode, lo)
                );
                assert_eq!(have, ["min", "max"]);
            }
            other => panic!("{mode}: {:?}", other.map(|_| ())),
        }
        // add the quantiles: state [lo, hi] = [20, 500], [40, 505]; action [15, 510], [30, 508]
        let f32s = |x: &[f32]| -> (safetensors::Dtype, Vec<usize>, Vec<u8>) {
            let b = x.iter().flat_map(|v| v.to_le_bytes()).collect();
            (safetensors::Dtype::F32, vec![x.len()], b)
        };
        for f in [
            "policy_preprocessor_step_3_normalizer_processor.safetensors",
            "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
        ] {
            let mut m = read_all(&dir.join(f));
            m.insert(format!("observation.state.{lo}"), f32s(&[20.0, 40.0]));
            m.insert(format!("observation.state.{hi}"), f32s(&[500.0, 505.0]));
            m.insert(format!("action.{lo}"), f32s(&[15.0, 30.0]));
            m.insert(format!("action.{hi}"), f32s(&[510.0, 508.0]));
            write_all(&dir.join(f), &m);
        }
        let conv = convert_dir(&dir, &opts).unwrap();
        let a = wrist_convert::aligned::AlignedBytes::from_slice(&conv.blob);
        let h = wrist_runtime::blob::Blob::parse(a.as_slice())
            .unwrap()
            .header;
        let (lo_s, hi_s, lo_a) = match (&h.norm.state, &h.norm.action, mode) {
            (Norm::Quantiles { q01, q99, .. }, Norm::Quantiles { q01: a, .. }, "QUANTILES") => {
                (q01.clone(), q99.clone(), a.clone())
            }
            (Norm::Quantile10 { q10, q90, .. }, Norm::Quantile10 { q10: a, .. }, "QUANTILE10") => {
                (q10.clone(), q90.clone(), a.clone())
            }
            other => panic!("{mode}: {other:?}"),
        };
        assert_eq!(
            (&lo_s[..], &hi_s[..], &lo_a[..]),
            (&[20.0, 40.0][..], &[500.0, 505.0][..], &[15.0, 30.0][..])
        );
    }
}
