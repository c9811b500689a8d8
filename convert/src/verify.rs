//! `wrist verify`: how far a quantised blob is from the f32 path of the same policy — per-layer
//! weight SQNR, and the encoder features, global_cond, chunk and action errors of the golden
//! closed rollout on the same inputs and noise — checked against stated bounds.

use crate::aligned::AlignedBytes;
use crate::quant::{dequantise_i8, sqnr_db, WeightType};
use crate::rollout::{self, RolloutInputs, RolloutOutputs};
use crate::write::tensor_list;
use anyhow::{anyhow, Result};
use std::collections::HashMap;
use wrist_runtime::blob::{Blob, DType};
use wrist_runtime::weights::{f32_view, i8_view, u16_view, unpack};
use wrist_runtime::Policy;

/// Bounds a blob of a weight type must meet against the f32 path (max abs errors). Set from
/// the measurements in docs/quantisation.md (golden cases and the full Push-T size) with margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifyBounds {
    /// Encoder features and global_cond.
    pub features: f64,
    /// Normalised chunk.
    pub chunk: f64,
    /// Unnormalised actions (px).
    pub action_px: f64,
}

impl VerifyBounds {
    /// The bounds for a weight type.
    pub fn for_type(t: WeightType) -> Self {
        match t {
            WeightType::F32 => VerifyBounds {
                features: 1e-6,
                chunk: 1e-6,
                action_px: 1e-3,
            },
            WeightType::F16 => VerifyBounds {
                features: 2e-3,
                chunk: 5e-3,
                action_px: 0.5,
            },
            WeightType::I8 => VerifyBounds {
                features: 5e-2,
                chunk: 5e-2,
                action_px: 5.0,
            },
        }
    }
}

/// One layer's weight fidelity.
#[derive(Clone, Debug)]
pub struct LayerSqnr {
    /// Tensor name.
    pub name: String,
    /// Stored type.
    pub dtype: DType,
    /// SQNR in dB (∞ when stored exactly).
    pub sqnr_db: f64,
}

/// What `verify` measured.
#[derive(Clone, Debug)]
pub struct VerifyReport {
    /// The blob's weight type (the narrowest stored).
    pub weight_type: WeightType,
    /// Per quantised layer.
    pub layers: Vec<LayerSqnr>,
    /// Blob bytes, reference bytes.
    pub bytes: (usize, usize),
    /// Max abs errors against the f32 path.
    pub features: f64,
    /// global_cond.
    pub global_cond: f64,
    /// Normalised chunk.
    pub chunk: f64,
    /// Actions, px.
    pub action_px: f64,
    /// The bounds applied.
    pub bounds: VerifyBounds,
}

impl VerifyReport {
    /// Whether every figure is within its bound.
    pub fn pass(&self) -> bool {
        self.features <= self.bounds.features
            && self.global_cond <= self.bounds.features
            && self.chunk <= self.bounds.chunk
            && self.action_px <= self.bounds.action_px
    }
    /// Min and mean SQNR over the quantised layers.
    pub fn sqnr_summary(&self) -> (f64, f64) {
        let v: Vec<f64> = self
            .layers
            .iter()
            .map(|l| l.sqnr_db)
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return (f64::INFINITY, f64::INFINITY);
        }
        (
            v.iter().cloned().fold(f64::INFINITY, f64::min),
            v.iter().sum::<f64>() / v.len() as f64,
        )
    }
}

/// The narrowest weight type in a blob.
pub fn weight_type(b: &Blob<'_>) -> WeightType {
    let mut t = WeightType::F32;
    for e in b.tensors().flatten() {
        match e.dtype {
            DType::I8 => return WeightType::I8,
            DType::F16 => t = WeightType::F16,
            DType::F32 => {}
        }
    }
    t
}

fn values(b: &Blob<'_>) -> Values {
    b.tensors()
        .flatten()
        .map(|e| {
            let r = wrist_runtime::blob::rank(&e.shape);
            (
                e.name.to_string(),
                (
                    e.dtype,
                    e.shape[..r].iter().map(|&d| d as usize).collect(),
                    b.tensor_bytes(&e).to_vec(),
                ),
            )
        })
        .collect()
}

type Values = HashMap<String, (DType, Vec<usize>, Vec<u8>)>;

/// The logical (PyTorch-order) f32 values a stored tensor stands for: widened from f16, or i8
/// times its channel's scale, and unpacked from panels when it is a layer weight (`axis`).
fn logical_f32(
    v: &Values,
    name: &str,
    dt: DType,
    shape: &[usize],
    axis: Option<usize>,
    bytes: &[u8],
) -> Result<Vec<f32>> {
    let b = AlignedBytes::from_slice(bytes);
    let stored: Vec<f32> = match dt {
        DType::F32 => f32_view(b.as_slice())
            .ok_or_else(|| anyhow!("{name}: not f32"))?
            .to_vec(),
        DType::F16 => u16_view(b.as_slice())
            .ok_or_else(|| anyhow!("{name}: not f16"))?
            .iter()
            .map(|&h| half::f16::from_bits(h).to_f32())
            .collect(),
        DType::I8 => {
            let axis = axis.ok_or_else(|| anyhow!("{name}: i8 but not a layer weight"))?;
            let (_, _, sb) = v
                .get(&format!("{name}.scale"))
                .ok_or_else(|| anyhow!("{name} lacks scales"))?;
            let sa = AlignedBytes::from_slice(sb);
            let c = shape[axis];
            let mut scale = vec![0.0f32; c];
            let padded = f32_view(sa.as_slice()).unwrap_or(&[]);
            if !unpack(padded, &[c], 0, &mut scale) {
                return Err(anyhow!("{name}: bad scale length"));
            }
            let pq = i8_view(b.as_slice());
            let mut q = vec![0i8; shape.iter().product()];
            if !unpack(pq, shape, axis, &mut q) {
                return Err(anyhow!("{name}: bad packed length"));
            }
            return Ok(dequantise_i8(&q, &scale, shape, axis));
        }
    };
    match axis {
        None => Ok(stored),
        Some(axis) => {
            let mut out = vec![0.0f32; shape.iter().product()];
            if !unpack(&stored, shape, axis, &mut out) {
                return Err(anyhow!("{name}: bad packed length"));
            }
            Ok(out)
        }
    }
}

fn run(blob: &[u8], io: &RolloutInputs) -> Result<RolloutOutputs> {
    let a = AlignedBytes::from_slice(blob);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice())?);
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice())?;
    rollout::run(&mut p, io)
}

fn max_abs(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max)
}

/// Compares `blob` with the f32 `reference` blob of the same policy on the rollout `io`.
pub fn verify(blob: &[u8], reference: &[u8], io: &RolloutInputs) -> Result<VerifyReport> {
    let (qa, ra) = (
        AlignedBytes::from_slice(blob),
        AlignedBytes::from_slice(reference),
    );
    let (q, r) = (Blob::parse(qa.as_slice())?, Blob::parse(ra.as_slice())?);
    if q.header.model != r.header.model || q.header.schedule != r.header.schedule {
        return Err(anyhow!(
            "the blob and the reference are not the same policy (config or DDIM schedule differ)"
        ));
    }
    let wt = weight_type(&q);
    let (qv, rv) = (values(&q), values(&r));
    let mut layers = Vec::new();
    for spec in tensor_list(&q.header.model, q.header.schedule.steps.len())? {
        let Some(axis) = spec.weight_axis else {
            continue;
        };
        let (dt, shape, bytes) = qv
            .get(&spec.name)
            .ok_or_else(|| anyhow!("blob lacks {}", spec.name))?;
        let (_, _, rbytes) = rv
            .get(&spec.name)
            .ok_or_else(|| anyhow!("reference lacks {}", spec.name))?;
        let w = logical_f32(&rv, &spec.name, DType::F32, shape, Some(axis), rbytes)?;
        let wq = logical_f32(&qv, &spec.name, *dt, shape, Some(axis), bytes)?;
        layers.push(LayerSqnr {
            name: spec.name.clone(),
            dtype: *dt,
            sqnr_db: sqnr_db(&w, &wq),
        });
    }
    let (oq, or) = (run(blob, io)?, run(reference, io)?);
    Ok(VerifyReport {
        weight_type: wt,
        layers,
        bytes: (blob.len(), reference.len()),
        features: max_abs(&oq.features, &or.features),
        global_cond: max_abs(&oq.global_cond, &or.global_cond),
        chunk: max_abs(&oq.chunk, &or.chunk),
        action_px: max_abs(&oq.action, &or.action),
        bounds: VerifyBounds::for_type(wt),
    })
}

/// The f32 blob a quantised blob stands for: every f16/i8 weight replaced by the f32 values it
/// encodes (scales folded in), same header. Running it must give what the quantised kernels
/// give up to summation order; `wrist verify` and the tests use it to check the kernels.
pub fn dequantise_blob(blob: &[u8]) -> Result<Vec<u8>> {
    let a = AlignedBytes::from_slice(blob);
    let b = Blob::parse(a.as_slice())?;
    let v = values(&b);
    let mut out = Vec::new();
    for spec in tensor_list(&b.header.model, b.header.schedule.steps.len())? {
        let (dt, shape, bytes) = v
            .get(&spec.name)
            .ok_or_else(|| anyhow!("blob lacks {}", spec.name))?;
        let data = logical_f32(&v, &spec.name, *dt, shape, spec.weight_axis, bytes)?;
        let data = crate::write::Stored::F32(data);
        out.push(match spec.weight_axis {
            Some(axis) => crate::write::OutTensor::packed(&spec.name, shape, axis, &data),
            None => crate::write::OutTensor::plain(&spec.name, shape, data),
        });
    }
    Ok(crate::write::write_blob(b.header.clone(), &out))
}

/// The text `wrist verify` prints.
pub fn format(r: &VerifyReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let (mn, mean) = r.sqnr_summary();
    let _ = writeln!(
        s,
        "weights {:?}: blob {} bytes = {:.1}% of the f32 reference ({} bytes)",
        r.weight_type,
        r.bytes.0,
        100.0 * r.bytes.0 as f64 / r.bytes.1 as f64,
        r.bytes.1
    );
    let _ = writeln!(
        s,
        "per-layer weight SQNR: min {mn:.1} dB, mean {mean:.1} dB over {} layers",
        r.layers.len()
    );
    let mut worst: Vec<&LayerSqnr> = r.layers.iter().filter(|l| l.sqnr_db.is_finite()).collect();
    worst.sort_by(|a, b| a.sqnr_db.total_cmp(&b.sqnr_db));
    for l in worst.iter().take(5) {
        let _ = writeln!(s, "  {:<52} {:?} {:>6.1} dB", l.name, l.dtype, l.sqnr_db);
    }
    let b = r.bounds;
    let _ = writeln!(s, "vs the f32 path on the same inputs and noise (max abs):");
    let _ = writeln!(
        s,
        "  encoder features {:.3e} (bound {:.0e})",
        r.features, b.features
    );
    let _ = writeln!(
        s,
        "  global_cond      {:.3e} (bound {:.0e})",
        r.global_cond, b.features
    );
    let _ = writeln!(
        s,
        "  chunk            {:.3e} (bound {:.0e})",
        r.chunk, b.chunk
    );
    let _ = writeln!(
        s,
        "  action           {:.3e} px (bound {} px)",
        r.action_px, b.action_px
    );
    let _ = writeln!(
        s,
        "{}",
        if r.pass() {
            "PASS"
        } else {
            "FAIL: outside the bounds"
        }
    );
    s
}
