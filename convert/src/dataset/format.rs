//! The LeRobot dataset format v3.0 (what lerobot 0.6.1 writes and loads): file layout, path
//! templates, feature keys, the columns every dataset has, and how image and float features
//! are stored in parquet cells. Both sides of `wrist` use it: the reader that calibrates from a
//! dataset ([`crate::dataset`], `wrist convert --calibrate <dataset dir>`) and `firmware-sim
//! record`, which writes them.
//!
//! ```text
//! <root>/meta/info.json                               codebase_version "v3.0", fps, features, totals, path templates
//! <root>/meta/stats.json                              per-feature statistics (min/max/mean/std/count/q01..q99)
//! <root>/meta/tasks.parquet                           task_index, task
//! <root>/meta/episodes/chunk-CCC/file-FFF.parquet     one row per episode (EPISODES_COLUMNS, video locations)
//! <root>/data/chunk-CCC/file-FFF.parquet              one row per frame, in `index` order
//! <root>/videos/<key>/chunk-CCC/file-FFF.mp4          video features (the episodes of a file concatenated)
//! ```
//!
//! What each side uses differs. The reader needs a subset: of `meta/info.json` only
//! `codebase_version`, `features`, `total_frames` and `video_path`, of the frame columns the
//! cameras, the states, `timestamp` and `episode_index`, of `meta/episodes` the episode index
//! and the `videos/<key>/…` location columns, and it never reads `meta/stats.json` or
//! `meta/tasks.parquet`. The writer stores images as PNG in the parquet files (no video
//! features), and writes every file above but the videos. The `meta/info.json` and
//! `meta/stats.json` field names are spelled where they are read or written; what is shared here
//! is the layout and the column knowledge both depend on.

use parquet::record::{Field, ListAccessor, Row, RowAccessor};

/// `meta/info.json` → `codebase_version` of this format.
pub const CODEBASE_VERSION: &str = "v3.0";
/// The dataset's metadata: fps, features, totals, path templates.
pub const INFO_PATH: &str = "meta/info.json";
/// The statistics of every feature (LeRobot normalises with them).
pub const STATS_PATH: &str = "meta/stats.json";
/// The task strings (`task_index`, `task`; the pandas index is `task`).
pub const TASKS_PATH: &str = "meta/tasks.parquet";
/// The folder of the episode files (`chunk-CCC/file-FFF.parquet`).
pub const EPISODES_DIR: &str = "meta/episodes";
/// The folder of the frame files (`chunk-CCC/file-FFF.parquet`).
pub const DATA_DIR: &str = "data";
/// LeRobot's `DEFAULT_EPISODES_PATH` template.
pub const EPISODES_PATH: &str =
    "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// LeRobot's `DEFAULT_DATA_PATH` template (`meta/info.json` → `data_path`).
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// LeRobot's `DEFAULT_VIDEO_PATH` template (`meta/info.json` → `video_path` of datasets with
/// video features).
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// LeRobot's `DEFAULT_CHUNK_SIZE` (files per chunk folder; `meta/info.json` → `chunks_size`).
pub const CHUNKS_SIZE: usize = 1000;
/// LeRobot's `DEFAULT_DATA_FILE_SIZE_IN_MB`: a data file is closed once it passes this size.
pub const DATA_FILE_SIZE_IN_MB: usize = 100;
/// LeRobot's `DEFAULT_VIDEO_FILE_SIZE_IN_MB`.
pub const VIDEO_FILE_SIZE_IN_MB: usize = 200;

/// A file's path (relative to the dataset root) from a template ([`DATA_PATH`],
/// [`EPISODES_PATH`], [`VIDEO_PATH`] or `meta/info.json`'s own): `{video_key}`,
/// `{chunk_index:03d}` and `{file_index:03d}` filled in, as Python's `str.format` fills them.
pub fn fill_path(template: &str, video_key: &str, chunk_index: i64, file_index: i64) -> String {
    template
        .replace("{video_key}", video_key)
        .replace("{chunk_index:03d}", &format!("{chunk_index:03}"))
        .replace("{file_index:03d}", &format!("{file_index:03}"))
}

/// The single-camera key of LeRobot's Push-T datasets.
pub const IMAGE_KEY: &str = "observation.image";
/// The prefix of LeRobot's multi-camera keys (`observation.images.<name>`).
pub const IMAGES_PREFIX: &str = "observation.images.";
/// The robot state key.
pub const STATE_KEY: &str = "observation.state";
/// The environment state key (LeRobot's ENV feature).
pub const ENV_STATE_KEY: &str = "observation.environment_state";
/// The action key.
pub const ACTION_KEY: &str = "action";

/// The time of a frame in its episode, seconds (`frame_index / fps`).
pub const TIMESTAMP: &str = "timestamp";
/// A frame's position in its episode.
pub const FRAME_INDEX: &str = "frame_index";
/// A frame's (or an episode file row's) episode.
pub const EPISODE_INDEX: &str = "episode_index";
/// A frame's position in the dataset.
pub const INDEX: &str = "index";
/// A frame's task (a row of [`TASKS_PATH`]).
pub const TASK_INDEX: &str = "task_index";
/// LeRobot's `DEFAULT_FEATURES`, the columns every frame file ends with: (key, dtype), in
/// LeRobot's order. Each is described in `meta/info.json` with shape `[1]` and no names.
pub const DEFAULT_FEATURES: [(&str, &str); 5] = [
    (TIMESTAMP, "float32"),
    (FRAME_INDEX, "int64"),
    (EPISODE_INDEX, "int64"),
    (INDEX, "int64"),
    (TASK_INDEX, "int64"),
];

/// The `dtype` of a feature stored as images in the parquet files.
pub const DTYPE_IMAGE: &str = "image";
/// The `dtype` of a feature stored as video (MP4 files under `videos/`).
pub const DTYPE_VIDEO: &str = "video";
/// The `dtype` of float features (states, actions: a list of float32 per frame).
pub const DTYPE_FLOAT32: &str = "float32";

/// The columns of a `meta/episodes` file, in LeRobot's order, without the per-episode
/// `stats/<feature>/…` columns (LeRobot drops them on load) and the video columns
/// ([`video_column`]). `tasks` is a list of strings, the others int64.
pub const EPISODES_COLUMNS: [&str; 9] = [
    EPISODE_INDEX,
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
];

/// The `meta/episodes` column `videos/<key>/<field>` of video feature `key`: `chunk_index`,
/// `file_index` (its MP4 file), `from_timestamp`, `to_timestamp` (the episode's span in it).
pub fn video_column(key: &str, field: &str) -> String {
    format!("videos/{key}/{field}")
}

/// The field of an image cell (the Hugging Face `Image` struct `{bytes, path}`) that holds the
/// encoded image.
pub const IMAGE_BYTES_FIELD: &str = "bytes";
/// The field of an image cell that names a file instead (null when the bytes are embedded).
pub const IMAGE_PATH_FIELD: &str = "path";

/// Encodes `width`×`height` RGB (row-major HWC) as an 8-bit RGB PNG (lossless), as image
/// features store frames.
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, width, height);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        let mut w = e.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(out)
}

/// Decodes an 8-bit RGB PNG (palette images are expanded): returns (height, width, HWC RGB).
pub fn decode_png(bytes: &[u8]) -> Result<(usize, usize, Vec<u8>), String> {
    let mut d = png::Decoder::new(bytes);
    d.set_transformations(png::Transformations::EXPAND);
    let mut r = d.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).map_err(|e| e.to_string())?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(format!(
            "not an RGB8 PNG: {:?} {:?}",
            info.color_type, info.bit_depth
        ));
    }
    buf.truncate(info.buffer_size());
    Ok((info.height as usize, info.width as usize, buf))
}

/// The image in column `column` of a frame row (an image cell with embedded PNG bytes),
/// decoded: (height, width, HWC RGB).
pub fn image_cell(row: &Row, column: usize) -> Result<(usize, usize, Vec<u8>), String> {
    let img = row.get_group(column).map_err(|e| e.to_string())?;
    let bytes = img
        .get_column_iter()
        .find(|(n, _)| n.as_str() == IMAGE_BYTES_FIELD)
        .map(|(_, f)| f);
    match bytes {
        Some(Field::Bytes(b)) => decode_png(b.data()),
        _ => Err("image without embedded PNG bytes (`bytes` is null or missing)".into()),
    }
}

/// The values of a float32 feature (a list cell) in column `column` of a frame row.
pub fn float_list_cell(row: &Row, column: usize) -> Result<Vec<f32>, String> {
    let l = row.get_list(column).map_err(|e| e.to_string())?;
    (0..l.len())
        .map(|j| l.get_float(j).map_err(|e| e.to_string()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_fill_as_python_formats_them() {
        assert_eq!(
            fill_path(DATA_PATH, "", 0, 7),
            "data/chunk-000/file-007.parquet"
        );
        assert_eq!(
            fill_path(EPISODES_PATH, "", 1, 12),
            "meta/episodes/chunk-001/file-012.parquet"
        );
        assert_eq!(
            fill_path(VIDEO_PATH, "observation.images.top", 0, 1000),
            "videos/observation.images.top/chunk-000/file-1000.mp4"
        );
        assert!(DATA_PATH.starts_with(DATA_DIR) && EPISODES_PATH.starts_with(EPISODES_DIR));
    }

    #[test]
    fn png_round_trip() {
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        let png = encode_png(4, 3, &rgb).unwrap();
        assert_eq!(decode_png(&png).unwrap(), (3, 4, rgb));
    }
}
