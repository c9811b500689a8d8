//! safetensors files (model.safetensors, the processors' statistics): F32 tensors by name,
//! checked finite and of the expected shape.

use crate::error::ConvertError;
use std::path::{Path, PathBuf};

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
