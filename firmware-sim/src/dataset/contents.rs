//! The layout of a recorded Push-T dataset: its frame rate and task, its cameras, the
//! `meta/info.json` feature dictionary, the column order of its frame files, and their parquet
//! schema and `huggingface` metadata.

use super::parquet_writer::{image_struct, list_of, message, prim};
use crate::render::OBS;
use parquet::basic::Type as PhysicalType;
use parquet::schema::types::{Type, TypePtr};
use serde_json::{json, Value};
use std::sync::Arc;
use wrist_convert::dataset::format::{
    ACTION_KEY, DEFAULT_FEATURES, DTYPE_FLOAT32, DTYPE_IMAGE, EPISODE_INDEX, FRAME_INDEX,
    IMAGE_KEY, INDEX, STATE_KEY, TASK_INDEX, TIMESTAMP,
};
pub use wrist_convert::dataset::format::{CHUNKS_SIZE, DATA_FILE_SIZE_IN_MB, ENV_STATE_KEY};

/// Frames per second of Push-T (`metadata["render_fps"]`).
pub const FPS: u32 = 10;
/// The task string of LeRobot's `pusht` dataset.
pub const TASK: &str = "Push the T-shaped block onto the T-shaped target.";
/// Values of the environment state: gym-pusht's 8 block keypoints, (x, y) each.
pub const ENV_STATE_DIM: usize = 16;

/// The cameras a dataset records.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Cameras {
    /// One camera, `observation.image` (LeRobot's `pusht` layout).
    #[default]
    Scene,
    /// Two cameras: `observation.images.scene` (the scene frame) and `observation.images.wrist`
    /// (the pusher-centred view, [`crate::render::pusher_view_96`]).
    SceneAndWrist,
}

impl Cameras {
    /// The image feature keys, in column order.
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            Cameras::Scene => &[IMAGE_KEY],
            Cameras::SceneAndWrist => &["observation.images.scene", "observation.images.wrist"],
        }
    }
}

/// The LeRobot feature dictionary of the frame columns (`info.json` → `features`), one camera.
pub fn features() -> Value {
    features_for(Cameras::Scene)
}

/// [`features`] for `cameras` (image features first, in column order).
pub fn features_for(cameras: Cameras) -> Value {
    features_with(cameras, false)
}

/// [`features_for`], with the environment state after `observation.state` where `env_state`
/// is set (the column order).
pub fn features_with(cameras: Cameras, env_state: bool) -> Value {
    let scalar = |dt: &str| json!({"dtype": dt, "shape": [1], "names": null});
    let motors = json!({"dtype": DTYPE_FLOAT32, "shape": [2], "names": {"motors": ["x", "y"]}});
    let mut f = serde_json::Map::new();
    for k in cameras.keys() {
        f.insert(
            (*k).into(),
            json!({"dtype": DTYPE_IMAGE, "shape": [OBS, OBS, 3], "names": ["height", "width", "channel"]}),
        );
    }
    f.insert(STATE_KEY.into(), motors.clone());
    if env_state {
        let names: Vec<String> = (0..ENV_STATE_DIM / 2)
            .flat_map(|i| [format!("kp{i}_x"), format!("kp{i}_y")])
            .collect();
        f.insert(
            ENV_STATE_KEY.into(),
            json!({"dtype": DTYPE_FLOAT32, "shape": [ENV_STATE_DIM], "names": names}),
        );
    }
    f.insert(ACTION_KEY.into(), motors);
    for (k, dt) in NEXT_COLUMNS.iter().chain(&DEFAULT_FEATURES) {
        f.insert((*k).into(), scalar(dt));
    }
    Value::Object(f)
}

/// Column order of the data files for `cameras` (that of [`features_for`]).
pub fn data_columns(cameras: Cameras) -> Vec<&'static str> {
    data_columns_with(cameras, false)
}

/// Column order of the data files for `cameras` and `env_state` (that of [`features_with`]).
pub fn data_columns_with(cameras: Cameras, env_state: bool) -> Vec<&'static str> {
    let mut c = cameras.keys().to_vec();
    c.push(DATA_COLUMNS[1]);
    if env_state {
        c.push(ENV_STATE_KEY);
    }
    c.extend_from_slice(&DATA_COLUMNS[2..]);
    c
}

/// The step-outcome columns of LeRobot's `pusht` dataset, (key, dtype), in column order: they
/// describe the step that the frame's action took.
const NEXT_COLUMNS: [(&str, &str); 3] = [
    ("next.reward", "float32"),
    ("next.done", "bool"),
    ("next.success", "bool"),
];

/// Column order of the one-camera data files (that of `features()`).
pub const DATA_COLUMNS: [&str; 11] = [
    IMAGE_KEY,
    STATE_KEY,
    ACTION_KEY,
    NEXT_COLUMNS[0].0,
    NEXT_COLUMNS[1].0,
    NEXT_COLUMNS[2].0,
    TIMESTAMP,
    FRAME_INDEX,
    EPISODE_INDEX,
    INDEX,
    TASK_INDEX,
];

/// The `huggingface` schema metadata `datasets` writes for these features.
pub(super) fn hf_metadata(cameras: Cameras, env_state: bool) -> String {
    let v = |dt: &str| json!({"dtype": dt, "_type": "Value"});
    let list = |n: usize| json!({"feature": v(DTYPE_FLOAT32), "length": n, "_type": "List"});
    let mut f = serde_json::Map::new();
    for k in cameras.keys() {
        f.insert((*k).into(), json!({"_type": "Image"}));
    }
    f.insert(STATE_KEY.into(), list(2));
    if env_state {
        f.insert(ENV_STATE_KEY.into(), list(ENV_STATE_DIM));
    }
    f.insert(ACTION_KEY.into(), list(2));
    for (k, dt) in NEXT_COLUMNS.iter().chain(&DEFAULT_FEATURES) {
        f.insert((*k).into(), v(dt));
    }
    json!({"info": {"features": f}}).to_string()
}

/// The parquet type of a scalar column's dtype.
fn physical(dtype: &str) -> PhysicalType {
    match dtype {
        "float32" => PhysicalType::FLOAT,
        "bool" => PhysicalType::BOOLEAN,
        "int64" => PhysicalType::INT64,
        other => unreachable!("no scalar column of dtype {other}"),
    }
}

/// The parquet schema of the frame files (the columns of [`data_columns_with`]).
pub(super) fn data_schema(cameras: Cameras, env_state: bool) -> Arc<Type> {
    let mut fields: Vec<TypePtr> = cameras.keys().iter().map(|k| image_struct(k)).collect();
    fields.push(list_of(STATE_KEY, PhysicalType::FLOAT, None));
    if env_state {
        fields.push(list_of(ENV_STATE_KEY, PhysicalType::FLOAT, None));
    }
    fields.push(list_of(ACTION_KEY, PhysicalType::FLOAT, None));
    for (k, dt) in NEXT_COLUMNS.iter().chain(&DEFAULT_FEATURES) {
        fields.push(prim(k, physical(dt), None));
    }
    message(fields)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wrist_convert::dataset::format::IMAGES_PREFIX;

    #[test]
    fn camera_keys_follow_lerobot() {
        assert_eq!(Cameras::Scene.keys(), [IMAGE_KEY]);
        for k in Cameras::SceneAndWrist.keys() {
            assert!(k.starts_with(IMAGES_PREFIX), "{k}");
        }
    }
}
