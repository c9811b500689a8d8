//! Writing safetensors files (f32 tensors by name), shared by the weight generator
//! ([`crate::wgen`]) and the rollout's outputs ([`crate::rollout::write_outputs`]).

use crate::error::ConvertError;
use std::collections::BTreeMap;
use std::path::Path;

/// Writes named f32 tensors (name → (shape, values)) as a safetensors file.
pub fn write_f32_safetensors(
    path: &Path,
    tensors: &BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<(), ConvertError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, (s, d))| {
            (
                k.clone(),
                s.clone(),
                d.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
        .iter()
        .map(|(k, s, b)| {
            (
                k.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .expect("sizes match"),
            )
        })
        .collect();
    safetensors::tensor::serialize_to_file(views, metadata, path).map_err(|e| ConvertError::Io {
        path: path.display().to_string(),
        why: e.to_string(),
    })
}
