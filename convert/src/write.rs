//! Turning a LeRobot checkpoint into a blob: bind the runtime's tensor list, fetch (or derive)
//! each tensor, fold BatchNorm, precompute the step embedding and the DDIM table, lay out the
//! weight section and checksum it.

use crate::embed::step_embedding_table;
use crate::error::ConvertError;
use crate::lerobot::{parse_config, read_stats, ParsedConfig, Stats, StatsSource, Tensors};
use crate::noise_schedule::ddim_schedule;
use crate::progress::Progress;
use crate::quant::{quantise_i8, quantise_i8_gptq, to_f16, WeightType};
use std::collections::BTreeSet;
use std::path::Path;
use wrist_runtime::arena::plan;
use wrist_runtime::blob::{
    pack_shape, Blob, DType, DdimSchedule, Header, Layout, NormStats, TensorEntry, FORMAT_VERSION,
    MAGIC, PREAMBLE_LEN, WEIGHT_ALIGN,
};
use wrist_runtime::config::{BackboneNorm, ModelConfig};
use wrist_runtime::encoder::grid_coord;
use wrist_runtime::kernels::winograd::transform_weights;
use wrist_runtime::layout::WINOGRAD_POINTS;
use wrist_runtime::policy::{bind_model, encoder_prefix};
use wrist_runtime::weights::{pack, packed_len, BlobSource, TensorSource, Weights};

/// One tensor the runtime binds: name, shape and, for a layer weight that may be quantised,
/// its output-channel axis.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// Name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Output-channel axis of a quantisable weight; `None` for biases, norms, tables.
    pub weight_axis: Option<usize>,
}

/// Records the sequence of tensors the runtime binds.
#[derive(Default)]
pub struct Collector {
    /// In bind order.
    pub list: Vec<TensorSpec>,
}

impl<'a> TensorSource<'a> for Collector {
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], wrist_runtime::Error> {
        self.list.push(TensorSpec {
            name: name.to_string(),
            shape: shape.to_vec(),
            weight_axis: None,
        });
        Ok(&[])
    }
    fn take_weights(
        &mut self,
        name: &str,
        shape: &[usize],
        axis: usize,
    ) -> Result<Weights<'a>, wrist_runtime::Error> {
        self.list.push(TensorSpec {
            name: name.to_string(),
            shape: shape.to_vec(),
            weight_axis: Some(axis),
        });
        Ok(Weights::F32(&[]))
    }
}

/// The tensors a config's blob holds, in order (quantised weights are each followed by their
/// `.scale` tensor in the blob; this list has the logical tensors).
pub fn tensor_list(cfg: &ModelConfig, n_steps: usize) -> Result<Vec<TensorSpec>, ConvertError> {
    let mut c = Collector::default();
    bind_model(&mut c, cfg, n_steps)?;
    Ok(c.list)
}

/// The SpatialSoftmax of encoder `prefix`: the position grid LeRobot saved must be the one the
/// image config implies, and a learnt temperature must be 1.
fn check_pool(model: &Tensors, prefix: &str, m: &ModelConfig) -> Result<(), ConvertError> {
    // The position grid LeRobot saved must be the one the image config implies.
    let (fh, fw) = m.feature_map_hw();
    let grid_key = format!("diffusion.{prefix}.pool.pos_grid");
    if let Some(g) = model.get(&grid_key)? {
        if g.shape != [fh * fw, 2] {
            return Err(ConvertError::Shape {
                key: grid_key,
                expected: vec![fh * fw, 2],
                found: g.shape,
            });
        }
        for p in 0..fh * fw {
            let want = [grid_coord(fw, p % fw), grid_coord(fh, p / fw)];
            if (g.data[2 * p] - want[0]).abs() > 1e-6 || (g.data[2 * p + 1] - want[1]).abs() > 1e-6
            {
                return Err(ConvertError::BadField {
                    field: grid_key,
                    why: "values differ from linspace(-1, 1) grid".into(),
                });
            }
        }
    } else if let Some(t) = model.get(&format!("diffusion.{prefix}.pool.temperature"))? {
        if t.data.iter().any(|&x| x != 1.0) {
            return Err(ConvertError::Unsupported {
                setting: format!("diffusion.{prefix}.pool.temperature"),
                value: format!("{:?}", t.data),
                why: "only temperature 1.0 is supported".into(),
            });
        }
    }
    Ok(())
}

/// Stored values of a tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum Stored {
    /// f32.
    F32(Vec<f32>),
    /// f16 bits.
    F16(Vec<u16>),
    /// i8 (its scales are the next tensor).
    I8(Vec<i8>),
}

impl Stored {
    fn dtype(&self) -> DType {
        match self {
            Stored::F32(_) => DType::F32,
            Stored::F16(_) => DType::F16,
            Stored::I8(_) => DType::I8,
        }
    }
    fn byte_len(&self) -> usize {
        match self {
            Stored::F32(v) => 4 * v.len(),
            Stored::F16(v) => 2 * v.len(),
            Stored::I8(v) => v.len(),
        }
    }
    fn write(&self, out: &mut Vec<u8>) {
        match self {
            Stored::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Stored::F16(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Stored::I8(v) => out.extend(v.iter().map(|&x| x as u8)),
        }
    }
}

/// One tensor ready to be written.
#[derive(Clone, Debug)]
pub struct OutTensor {
    /// Name.
    pub name: String,
    /// Logical (PyTorch) shape.
    pub shape: Vec<usize>,
    /// Values, in stored order.
    pub data: Stored,
    /// Stored order.
    pub layout: Layout,
}

impl OutTensor {
    /// A bias, norm or table: stored row-major as it is.
    pub fn plain(name: &str, shape: &[usize], data: Stored) -> Self {
        OutTensor {
            name: name.to_string(),
            shape: shape.to_vec(),
            data,
            layout: Layout::Plain,
        }
    }
    /// A layer weight (or i8 scale vector) given row-major in its logical `shape`, packed in
    /// panels of 16 output channels along `axis` ([`wrist_runtime::weights::pack`]).
    pub fn packed(name: &str, shape: &[usize], axis: usize, data: &Stored) -> Self {
        let n = packed_len(shape, axis);
        let bad = || panic!("{name}: no packed layout for shape {shape:?} axis {axis}");
        let data = match data {
            Stored::F32(v) => {
                let mut o = vec![0.0f32; n];
                if !pack(v, shape, axis, 0.0, &mut o) {
                    bad();
                }
                Stored::F32(o)
            }
            Stored::F16(v) => {
                let mut o = vec![0u16; n];
                if !pack(v, shape, axis, 0, &mut o) {
                    bad();
                }
                Stored::F16(o)
            }
            Stored::I8(v) => {
                let mut o = vec![0i8; n];
                if !pack(v, shape, axis, 0, &mut o) {
                    bad();
                }
                Stored::I8(o)
            }
        };
        OutTensor {
            name: name.to_string(),
            shape: shape.to_vec(),
            data,
            layout: Layout::Panels { axis: axis as u8 },
        }
    }
}

/// Serialises a blob from a header (its `tensor_count` is set here) and tensors.
pub fn write_blob(mut header: Header, tensors: &[OutTensor]) -> Vec<u8> {
    header.tensor_count = tensors.len() as u32;
    let align = |n: usize| n.div_ceil(WEIGHT_ALIGN) * WEIGHT_ALIGN;
    let mut offsets = Vec::with_capacity(tensors.len());
    let mut off = 0usize;
    for t in tensors {
        offsets.push(off);
        off = align(off + t.data.byte_len());
    }
    let weights_len = tensors
        .last()
        .map_or(0, |t| offsets[offsets.len() - 1] + t.data.byte_len());
    let mut hdr = postcard::to_allocvec(&header).expect("header serialises");
    for (t, &o) in tensors.iter().zip(&offsets) {
        let e = TensorEntry {
            name: &t.name,
            dtype: t.data.dtype(),
            layout: t.layout,
            shape: pack_shape(&t.shape).expect("rank ≤ 4"),
            offset: o as u64,
            len: t.data.byte_len() as u64,
        };
        hdr.extend(postcard::to_allocvec(&e).expect("entry serialises"));
    }
    let weights_offset = align(PREAMBLE_LEN + hdr.len());
    let mut out = Vec::with_capacity(weights_offset + weights_len + 4);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(hdr.len() as u32).to_le_bytes());
    out.extend_from_slice(&(weights_offset as u64).to_le_bytes());
    out.extend_from_slice(&(weights_len as u64).to_le_bytes());
    out.extend_from_slice(&hdr);
    out.resize(weights_offset, 0);
    for (t, &o) in tensors.iter().zip(&offsets) {
        out.resize(weights_offset + o, 0);
        t.data.write(&mut out);
    }
    let crc = wrist_runtime::crc::crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Options of `wrist convert`.
#[derive(Clone, Debug, Default)]
pub struct ConvertOptions {
    /// DDIM steps; `None` takes the config's default ([`crate::lerobot::SchedulerConfig::default_ddim_steps`]).
    pub ddim_steps: Option<usize>,
    /// Stored type of the layer weights (conv and linear); biases, norms, tables stay f32.
    pub weights: WeightType,
    /// Weights whose name contains one of these stay f32 (per-stage overrides, e.g.
    /// `rgb_encoder.backbone.0.` for the first conv, `unet.final_conv.` for the last block).
    pub keep_f32: Vec<String>,
    /// Weights whose name contains one of these are stored as f16 in an i8 blob (no effect on
    /// f32 or f16 blobs); `keep_f32` wins where both match.
    pub keep_f16: Vec<String>,
    /// In an i8 blob, weights with fewer elements than this are stored as f16 (0: every weight
    /// i8). Small layers hold few of the bytes, so f16 there costs little size.
    pub i8_min_elements: usize,
    /// Calibration frames for i8 weights: when given, the i8 weights are rounded with the
    /// inputs each layer sees on these frames in the f32 policy ([`crate::calibrate`],
    /// [`crate::quant::quantise_i8_gptq`]); otherwise plainly (round to nearest). No effect on
    /// f32 and f16 weights.
    pub calibrate: Option<crate::calibrate::Frames>,
    /// Trunk layers whose 3×3 stride-1 convolutions are stored as Winograd F(4×4, 3×3) weights
    /// (bit l for layer l + 1; see [`wrist_runtime::config::EncoderConfig::winograd_layers`]);
    /// `None`: [`wrist_runtime::config::DEFAULT_WINOGRAD_LAYERS`].
    pub winograd: Option<u8>,
}

impl ConvertOptions {
    /// The stored type of the layer weight `name` (a name as the runtime binds it, e.g.
    /// `unet.final_conv.1.weight`) under these options.
    /// `elements` is the weight's element count.
    pub fn stored_type(&self, name: &str, elements: usize) -> WeightType {
        let hit = |ps: &[String]| ps.iter().any(|p| name.contains(p.as_str()));
        let winograd = name.ends_with(WINOGRAD_SUFFIX);
        if hit(&self.keep_f32) || (winograd && self.weights == WeightType::F16) {
            WeightType::F32
        } else if self.weights == WeightType::I8
            && (hit(&self.keep_f16) || elements < self.i8_min_elements || winograd)
        {
            WeightType::F16
        } else {
            self.weights
        }
    }
}

/// Name suffix of a Winograd-transformed conv weight (in place of `.weight`). The output
/// transform multiplies a transformed weight's rounding error by up to 64, so these are stored
/// one step finer than the blob's type: f16 in an i8 blob (i8's 1/254 steps do not survive it),
/// f32 in an f16 blob (f16 ones moved the f16 preset's actions on pusht-small from 0.424 px to
/// 0.502 px of LeRobot's, past its 0.5 px target).
pub const WINOGRAD_SUFFIX: &str = ".winograd";

/// What `convert` produced and noticed.
#[derive(Clone, Debug)]
pub struct Converted {
    /// The blob.
    pub blob: Vec<u8>,
    /// The parsed config.
    pub config: ParsedConfig,
    /// The DDIM step count used.
    pub ddim_steps: usize,
    /// Where the statistics came from.
    pub stats_source: StatsSource,
    /// Remarks worth showing the user.
    pub warnings: Vec<String>,
    /// i8 weights rounded with calibration statistics (0 without `calibrate`).
    pub calibrated: usize,
}

/// For a folded-BatchNorm trunk: the BatchNorm module following a conv module.
fn bn_for_conv(conv: &str) -> Option<String> {
    if let Some(p) = conv.strip_suffix(".backbone.0") {
        return Some(format!("{p}.backbone.1"));
    }
    if let Some(p) = conv.strip_suffix(".downsample.0") {
        return Some(format!("{p}.downsample.1"));
    }
    for (c, b) in [(".conv1", ".bn1"), (".conv2", ".bn2"), (".conv3", ".bn3")] {
        if let Some(p) = conv.strip_suffix(c) {
            if p.contains(".backbone.") {
                return Some(format!("{p}{b}"));
            }
        }
    }
    None
}

/// Folds eval-mode BatchNorm into the preceding bias-free conv (f64 arithmetic, rounded once):
/// s = γ/√(var + 1e-5); W' = W·s (per output channel); b' = β − mean·s.
fn fold_bn(
    model: &Tensors,
    conv: &str,
    bn: &str,
    shape: &[usize],
) -> Result<(Vec<f32>, Vec<f32>), ConvertError> {
    let cout = shape[0];
    let w = model.require_shape(&format!("diffusion.{conv}.weight"), shape)?;
    let g = model.require_shape(&format!("diffusion.{bn}.weight"), &[cout])?;
    let b = model.require_shape(&format!("diffusion.{bn}.bias"), &[cout])?;
    let m = model.require_shape(&format!("diffusion.{bn}.running_mean"), &[cout])?;
    let v = model.require_shape(&format!("diffusion.{bn}.running_var"), &[cout])?;
    if let Some(i) = v.data.iter().position(|&x| x < 0.0) {
        return Err(ConvertError::NonFinite {
            file: model.path.display().to_string(),
            key: format!("diffusion.{bn}.running_var (negative)"),
            index: i,
        });
    }
    let per = w.data.len() / cout;
    let mut wf = Vec::with_capacity(w.data.len());
    let mut bf = Vec::with_capacity(cout);
    for o in 0..cout {
        let s = g.data[o] as f64 / (v.data[o] as f64 + 1e-5).sqrt();
        wf.extend(
            w.data[o * per..(o + 1) * per]
                .iter()
                .map(|&x| (x as f64 * s) as f32),
        );
        bf.push((b.data[o] as f64 - m.data[o] as f64 * s) as f32);
    }
    Ok((wf, bf))
}

/// Keys of a checkpoint that wrist knowingly does not read.
fn ignorable(key: &str) -> bool {
    key.ends_with(".num_batches_tracked")
        || key.ends_with(".pos_grid")
        || key.ends_with(".pool.pos_x")
        || key.ends_with(".pool.pos_y")
        || key.ends_with(".pool.temperature")
        || key.starts_with("normalize_inputs.")
        || key.starts_with("normalize_targets.")
        || key.starts_with("unnormalize_outputs.")
}

/// Converts a LeRobot `pretrained_model/` folder.
pub fn convert_dir(dir: &Path, opts: &ConvertOptions) -> Result<Converted, ConvertError> {
    convert_dir_with_progress(dir, opts, Progress::Hidden)
}

/// [`convert_dir`], with progress bars for the long phases (calibration, see [`Progress`]).
pub fn convert_dir_with_progress(
    dir: &Path,
    opts: &ConvertOptions,
    progress: Progress,
) -> Result<Converted, ConvertError> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| ConvertError::Io {
        path: cfg_path.display().to_string(),
        why: e.to_string(),
    })?;
    let config = parse_config(&text)?;
    let model = Tensors::open(&dir.join("model.safetensors"))?;
    let stats = read_stats(dir, &config, &model)?;
    convert_parts_with_progress(config, &model, stats, opts, progress)
}

/// Converts already-opened parts (the checkpoint folder's contents).
pub fn convert_parts(
    config: ParsedConfig,
    model: &Tensors,
    stats: Stats,
    opts: &ConvertOptions,
) -> Result<Converted, ConvertError> {
    convert_parts_with_progress(config, model, stats, opts, Progress::Hidden)
}

/// [`convert_parts`], with progress bars for the long phases (calibration, see [`Progress`]).
pub fn convert_parts_with_progress(
    config: ParsedConfig,
    model: &Tensors,
    stats: Stats,
    opts: &ConvertOptions,
    progress: Progress,
) -> Result<Converted, ConvertError> {
    let mut config = config;
    // (no camera: no trunk, nothing to choose)
    config.model.encoder.winograd_layers = if config.model.has_cameras() {
        opts.winograd
            .unwrap_or(wrist_runtime::config::DEFAULT_WINOGRAD_LAYERS)
    } else {
        0
    };
    config
        .model
        .validate()
        .map_err(|(field, why)| ConvertError::BadField {
            field: field.into(),
            why: why.into(),
        })?;
    let m = &config.model;
    let ddim_steps = opts
        .ddim_steps
        .unwrap_or_else(|| config.scheduler.default_ddim_steps());
    let schedule: DdimSchedule = ddim_schedule(
        &config
            .scheduler
            .betas
            .betas(config.scheduler.num_train_timesteps),
        ddim_steps,
    )
    .map_err(|why| ConvertError::BadField {
        field: "ddim steps".into(),
        why,
    })?;
    let mut warnings = config.warnings.clone();
    warnings.extend(stats.warnings.iter().cloned());

    for cam in 0..wrist_runtime::policy::encoder_count(m) {
        let prefix = encoder_prefix(m, cam);
        check_pool(model, &prefix, m)?;
    }
    let prefix = encoder_prefix(m, 0);
    if !model.contains(&format!("diffusion.{prefix}.backbone.0.weight")) {
        let other = if m.encoder.separate_per_camera {
            "rgb_encoder.backbone.0.weight"
        } else {
            "rgb_encoder.0.backbone.0.weight"
        };
        if model.contains(&format!("diffusion.{other}")) {
            return Err(ConvertError::BadField {
                field: "use_separate_rgb_encoder_per_camera".into(),
                why: format!("config.json says {}, but the checkpoint has the other key layout (`diffusion.{other}`)", m.encoder.separate_per_camera),
            });
        }
    }

    // Data-aware i8 rounding: run the f32 policy over the calibration frames first.
    let calibration = match (&opts.calibrate, opts.weights) {
        (Some(frames), WeightType::I8) => {
            // direct convolutions: the probe records each conv's inputs as LeRobot's layers
            // see them
            let f32_opts = ConvertOptions {
                ddim_steps: Some(ddim_steps),
                winograd: Some(0),
                ..Default::default()
            };
            let f = convert_parts(config.clone(), model, stats.clone(), &f32_opts)?;
            Some(
                crate::calibrate::collect_with_progress(&f.blob, frames, progress).map_err(
                    |e| ConvertError::Calibration {
                        why: format!("{e:#}"),
                    },
                )?,
            )
        }
        _ => None,
    };
    let mut calibrated = 0;
    let mut plain_i8 = 0usize;

    let list = tensor_list(m, schedule.steps.len())?;
    // The layers rounded with calibration statistics, for the progress bar.
    let to_round = calibration.as_ref().map_or(0, |c| {
        list.iter()
            .filter(|s| {
                let n = s.shape.iter().product();
                s.weight_axis.is_some()
                    && opts.stored_type(&s.name, n) == WeightType::I8
                    && c.hessians.get(&s.name).is_some_and(|h| h.samples > 0)
            })
            .count()
    });
    let bar = progress.bar(to_round as u64, "i8 rounding with calibration (layers)");
    let mut used = BTreeSet::new();
    let mut out = Vec::with_capacity(list.len());
    let mut bias_cache: Option<(String, Vec<f32>)> = None;
    for spec in &list {
        let (name, shape) = (&spec.name, &spec.shape);
        // A Winograd weight is read (and BatchNorm-folded) as its conv's `.weight`, then
        // transformed.
        let wino = name.strip_suffix(WINOGRAD_SUFFIX).map(|conv| {
            let (cout, cin) = (shape[0] / WINOGRAD_POINTS, shape[1]);
            (format!("{conv}.weight"), vec![cout, cin, 3, 3])
        });
        let (name, shape) = match &wino {
            Some((n, s)) => (n, s),
            None => (name, shape),
        };
        let data = if name == "unet.step_embedding" {
            let e = m.unet.step_embed_dim as usize;
            let k = |s: &str| format!("diffusion.unet.diffusion_step_encoder.{s}");
            let w1 = model.require_shape(&k("1.weight"), &[4 * e, e])?;
            let b1 = model.require_shape(&k("1.bias"), &[4 * e])?;
            let w2 = model.require_shape(&k("3.weight"), &[e, 4 * e])?;
            let b2 = model.require_shape(&k("3.bias"), &[e])?;
            for s in ["1.weight", "1.bias", "3.weight", "3.bias"] {
                used.insert(k(s));
            }
            let ts: Vec<usize> = schedule.steps.iter().map(|s| s.timestep as usize).collect();
            step_embedding_table(&ts, e, &w1.data, &b1.data, &w2.data, &b2.data)
        } else if m.encoder.norm == BackboneNorm::FoldedBatchNorm
            && bn_for_conv(name.trim_end_matches(".weight")).is_some()
            && name.ends_with(".weight")
        {
            let conv = name.trim_end_matches(".weight");
            let bn = bn_for_conv(conv).expect("checked");
            let (w, b) = fold_bn(model, conv, &bn, shape)?;
            for s in ["weight", "bias", "running_mean", "running_var"] {
                used.insert(format!("diffusion.{bn}.{s}"));
            }
            used.insert(format!("diffusion.{conv}.weight"));
            bias_cache = Some((format!("{conv}.bias"), b));
            w
        } else if m.encoder.norm == BackboneNorm::FoldedBatchNorm
            && bias_cache.as_ref().is_some_and(|(n, _)| n == name)
        {
            bias_cache.take().expect("checked").1
        } else {
            let key = format!("diffusion.{name}");
            let t = model.require_shape(&key, shape)?;
            used.insert(key);
            t.data
        };
        let (name, shape, data) = match &wino {
            Some(_) => {
                let (cout, cin) = (shape[0], shape[1]);
                let mut u = vec![0.0f32; WINOGRAD_POINTS * cout * cin];
                assert!(
                    transform_weights(&data, cout, cin, &mut u),
                    "shapes checked above"
                );
                (&spec.name, &spec.shape, u)
            }
            None => (name, shape, data),
        };
        let stored = opts.stored_type(name, data.len());
        match (spec.weight_axis, stored) {
            (Some(axis), WeightType::I8) => {
                let hess = calibration.as_ref().and_then(|c| c.hessians.get(name));
                let (q, scale) = match hess {
                    Some(h) if h.samples > 0 => {
                        let (q, s, plain) = quantise_i8_gptq(&data, shape, axis, h);
                        if plain > 0 {
                            warnings.push(format!("{name}: {plain} calibration blocks not positive definite, rounded plainly"));
                        }
                        calibrated += 1;
                        bar.inc(1);
                        (q, s)
                    }
                    _ => {
                        if calibration.is_some() {
                            warnings.push(format!(
                                "{name}: no calibration inputs reached this layer, rounded plainly"
                            ));
                        }
                        plain_i8 += 1;
                        quantise_i8(&data, shape, axis)
                    }
                };
                out.push(OutTensor::packed(name, shape, axis, &Stored::I8(q)));
                out.push(OutTensor::packed(
                    &format!("{name}.scale"),
                    &[shape[axis]],
                    0,
                    &Stored::F32(scale),
                ));
            }
            (Some(axis), WeightType::F16) => {
                let h = to_f16(&data).map_err(|i| ConvertError::Unsupported {
                    setting: "--weights f16".into(),
                    value: format!("{name}[{i}] = {}", data[i]),
                    why: "the weight does not fit in f16 (|w| > 65504); keep this tensor in f32 with --keep-f32".into(),
                })?;
                out.push(OutTensor::packed(name, shape, axis, &Stored::F16(h)));
            }
            (Some(axis), _) => out.push(OutTensor::packed(name, shape, axis, &Stored::F32(data))),
            (None, _) => out.push(OutTensor::plain(name, shape, Stored::F32(data))),
        }
    }
    bar.finish_and_clear();
    if plain_i8 > 0 && calibration.is_none() {
        warnings.push(format!(
            "{plain_i8} weights rounded to i8 plainly (no --calibrate): on the golden cases that costs up to 12.5 px of action error against LeRobot (11.3 px on pusht-small; calibrated i8: within 5 px; docs/quantisation.md); give --calibrate <LeRobot dataset folder or frames.safetensors> with frames from the deployment camera"
        ));
    }
    let unused: Vec<String> = model
        .names()
        .into_iter()
        .filter(|k| !used.contains(k) && !ignorable(k))
        .collect();
    if !unused.is_empty() {
        warnings.push(format!(
            "{} checkpoint tensors not used (is this the right config?): {}",
            unused.len(),
            unused.join(", ")
        ));
    }

    let mut cameras = heapless::Vec::new();
    for k in &config.features.image_keys {
        let key =
            heapless::String::try_from(k.as_str()).map_err(|_| ConvertError::Unsupported {
                setting: "input_features".into(),
                value: k.clone(),
                why: format!(
                    "camera keys longer than {} bytes do not fit in a blob",
                    wrist_runtime::blob::CAMERA_KEY_LEN
                ),
            })?;
        // at most MAX_CAMERAS keys: parse_config checked
        let _ = cameras.push(key);
    }
    let header = Header {
        model: m.clone(),
        cameras,
        norm: NormStats {
            images: heapless::Vec::from_slice(&stats.images).map_err(|_| {
                ConvertError::Unsupported {
                    setting: "input_features".into(),
                    value: format!("{} cameras", stats.images.len()),
                    why: "at most 4 cameras are supported".into(),
                }
            })?,
            state: stats.state.clone(),
            action: stats.action.clone(),
            env_state: stats.env_state.clone(),
        },
        schedule,
        arena_bytes: plan(m).total_bytes as u64,
        tensor_count: 0,
    };
    let blob = write_blob(header, &out);
    // Self-check: the runtime accepts what we wrote.
    let aligned = crate::aligned::AlignedBytes::from_slice(&blob);
    let parsed = Blob::parse(aligned.as_slice())?;
    let mut src = BlobSource::new(&parsed);
    bind_model(
        &mut src,
        &parsed.header.model,
        parsed.header.schedule.steps.len(),
    )?;
    src.finish()?;
    Ok(Converted {
        blob,
        config,
        ddim_steps,
        stats_source: stats.source,
        warnings,
        calibrated,
    })
}
