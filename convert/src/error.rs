//! Typed conversion errors: each names the key, setting or file and says what was expected.
use thiserror::Error;

/// Why a checkpoint could not be converted.
#[derive(Debug, Error)]
pub enum ConvertError {
    /// A file of the pretrained_model folder could not be read.
    #[error("cannot read {path}: {why}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        why: String,
    },
    /// config.json lacks a field inference needs.
    #[error("config.json: missing field `{0}` (wrist reads every setting from config.json, never from defaults)")]
    MissingField(String),
    /// A config field has the wrong JSON type or an invalid value.
    #[error("config.json: field `{field}` is invalid: {why}")]
    BadField {
        /// The field.
        field: String,
        /// What is wrong.
        why: String,
    },
    /// A setting that changes inference and that wrist does not implement.
    #[error("unsupported setting `{setting}` = {value}: {why}")]
    Unsupported {
        /// The setting.
        setting: String,
        /// Its value in config.json.
        value: String,
        /// Why it is refused / what is supported.
        why: String,
    },
    /// The calibration run for `--calibrate` failed (bad frames, wrong state size, ...).
    #[error("calibration: {why}")]
    Calibration {
        /// What went wrong.
        why: String,
    },
    /// A tensor the config implies is missing from the checkpoint.
    #[error("model.safetensors: missing tensor `{key}` (implied by config.json; is the checkpoint for another config?)")]
    MissingKey {
        /// The state_dict key.
        key: String,
    },
    /// A tensor has another shape than the config implies.
    #[error(
        "model.safetensors: tensor `{key}` has shape {found:?}, config.json implies {expected:?}"
    )]
    Shape {
        /// The key.
        key: String,
        /// Shape implied by the config.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// A tensor has an unsupported dtype.
    #[error("{file}: tensor `{key}` has dtype {found}, expected F32")]
    DType {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// Its dtype.
        found: String,
    },
    /// A tensor holds NaN or infinity.
    #[error("{file}: tensor `{key}` holds a non-finite value at element {index}")]
    NonFinite {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// First bad element.
        index: usize,
    },
    /// A feature's normalisation mode needs a statistic its statistics file lacks (LeRobot
    /// refuses such a checkpoint too).
    #[error("normalisation statistics: `{key}` uses {mode}, which needs `{key}.{stat}`; the statistics have {have:?}")]
    MissingStat {
        /// The feature (`observation.state`, …).
        key: String,
        /// Its normalisation mode.
        mode: String,
        /// The statistic it lacks (`q01`, `std`, …).
        stat: String,
        /// The statistics the feature does have.
        have: Vec<String>,
    },
    /// Normalisation statistics are missing or malformed.
    #[error("normalisation statistics: {0}")]
    Stats(String),
    /// A safetensors file is malformed.
    #[error("{file}: not a valid safetensors file: {why}")]
    Safetensors {
        /// The file.
        file: String,
        /// The parser's message.
        why: String,
    },
    /// The runtime rejected what was built (a bug in the converter or an unsupported config).
    #[error("runtime check failed: {0}")]
    Runtime(wrist_runtime::Error),
}

impl From<wrist_runtime::Error> for ConvertError {
    fn from(e: wrist_runtime::Error) -> Self {
        ConvertError::Runtime(e)
    }
}
