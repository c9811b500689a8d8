//! Typed reads of JSON fields (config.json, the processor files) and the errors that name the
//! field or setting at fault.

use crate::error::ConvertError;
use serde_json::Value;
use std::path::Path;

pub(super) fn field<'a>(v: &'a Value, k: &str) -> Result<&'a Value, ConvertError> {
    v.get(k)
        .ok_or_else(|| ConvertError::MissingField(k.to_string()))
}
pub(super) fn bad(k: &str, why: impl Into<String>) -> ConvertError {
    ConvertError::BadField {
        field: k.to_string(),
        why: why.into(),
    }
}
pub(super) fn get_usize(v: &Value, k: &str) -> Result<usize, ConvertError> {
    field(v, k)?
        .as_u64()
        .map(|x| x as usize)
        .ok_or_else(|| bad(k, "expected a non-negative integer"))
}
pub(super) fn get_bool(v: &Value, k: &str) -> Result<bool, ConvertError> {
    field(v, k)?
        .as_bool()
        .ok_or_else(|| bad(k, "expected true or false"))
}
pub(super) fn get_f64(v: &Value, k: &str) -> Result<f64, ConvertError> {
    field(v, k)?
        .as_f64()
        .ok_or_else(|| bad(k, "expected a number"))
}
pub(super) fn get_str<'a>(v: &'a Value, k: &str) -> Result<&'a str, ConvertError> {
    field(v, k)?
        .as_str()
        .ok_or_else(|| bad(k, "expected a string"))
}
pub(super) fn usize_list(v: &Value, k: &str) -> Result<Vec<usize>, ConvertError> {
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
pub(super) fn unsupported(setting: &str, value: impl ToString, why: &str) -> ConvertError {
    ConvertError::Unsupported {
        setting: setting.to_string(),
        value: value.to_string(),
        why: why.to_string(),
    }
}
pub(super) fn u16_of(k: &str, x: usize) -> Result<u16, ConvertError> {
    u16::try_from(x).map_err(|_| bad(k, "too large"))
}

pub(super) fn read_json(path: &Path) -> Result<Value, ConvertError> {
    let t = std::fs::read_to_string(path).map_err(|e| ConvertError::Io {
        path: path.display().to_string(),
        why: e.to_string(),
    })?;
    serde_json::from_str(&t).map_err(|e| ConvertError::BadField {
        field: path.display().to_string(),
        why: e.to_string(),
    })
}
