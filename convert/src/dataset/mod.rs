//! Reading LeRobot v3.0 datasets (the format `firmware-sim record` writes and lerobot 0.6.1
//! loads): `meta/info.json` and the frame rows of `data/chunk-CCC/file-FFF.parquet`.
//!
//! Only what calibration needs is read: the camera columns (`image` features: the Hugging Face
//! `Image` struct `{bytes, path}` with PNG bytes; `observation.image`, or every
//! `observation.images.<name>`), `observation.state` (a list of float32) and, where the
//! dataset has it, `observation.environment_state` (a list of float32, e.g. gym-pusht's 16
//! block keypoint coordinates of LeRobot's `pusht_keypoints`).
//! Cameras stored as video (`dtype` "video": AV1 in MP4, LeRobot's default for recorded arm
//! datasets) are decoded with [`crate::video`]: each frame is looked up in its episode's MP4 file
//! (`meta/episodes`: `videos/<key>/chunk_index`, `file_index`, `from_timestamp`; the file named
//! by `video_path`) at `from_timestamp + timestamp`, the nearest frame within LeRobot's
//! tolerance (1e-4 s), as LeRobot's loader finds it.
//! Data files are read in path order (chunk, then file), rows in file order, which is the
//! dataset's `index` order for datasets LeRobot or `firmware-sim record` wrote.
//!
//! The format itself (layout, path templates, keys, columns, cell encodings), which
//! `firmware-sim record` writes by, is [`format`](mod@format).

pub mod format;

pub use format::{decode_png, ENV_STATE_KEY, IMAGES_PREFIX, IMAGE_KEY, STATE_KEY};

use format::{
    fill_path, float_list_cell, image_cell, video_column, CODEBASE_VERSION, DATA_DIR,
    DTYPE_FLOAT32, DTYPE_IMAGE, DTYPE_VIDEO, EPISODES_DIR, EPISODE_INDEX, INFO_PATH, TIMESTAMP,
};
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::{Field, RowAccessor};
use serde_json::Value;
use std::fs::File;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a dataset could not be read.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// The folder is not a LeRobot v3.0 dataset.
    #[error("{path} is not a LeRobot v3.0 dataset: {why}")]
    NotADataset {
        /// The folder.
        path: String,
        /// What is missing or different.
        why: String,
    },
    /// A feature the reader needs is not in `meta/info.json`.
    #[error("dataset {path}: no feature {wanted} (its features: {have:?})")]
    MissingFeature {
        /// The dataset folder.
        path: String,
        /// What was looked for.
        wanted: String,
        /// The features it has.
        have: Vec<String>,
    },
    /// A feature is stored in a way this reader does not decode.
    #[error("dataset {path}: feature `{key}`: {why}")]
    Unsupported {
        /// The dataset folder.
        path: String,
        /// The feature.
        key: String,
        /// What is not supported.
        why: String,
    },
    /// A file could not be read or decoded.
    #[error("{path}: {why}")]
    Read {
        /// The file.
        path: String,
        /// The reader's message.
        why: String,
    },
}

fn read_err(path: &Path, why: impl ToString) -> DatasetError {
    DatasetError::Read {
        path: path.display().to_string(),
        why: why.to_string(),
    }
}

/// A v3.0 dataset's metadata and data files.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The dataset folder.
    pub root: PathBuf,
    /// `meta/info.json` → `features`.
    pub features: serde_json::Map<String, Value>,
    /// `meta/info.json` → `total_frames`.
    pub total_frames: usize,
    /// The data files, in path order.
    pub data_files: Vec<PathBuf>,
    /// `meta/info.json` → `video_path` (the template of the MP4 files), if any.
    pub video_path: Option<String>,
}

/// LeRobot's default `tolerance_s`: a video frame must lie this close to the asked timestamp.
pub const VIDEO_TOLERANCE_S: f64 = 1e-4;

/// Where one episode's frames of one camera are: (chunk index, file index, from_timestamp).
type VideoSpan = (i64, i64, f64);

impl Dataset {
    /// Opens `root`: reads `meta/info.json` (codebase_version "v3.0") and lists
    /// `data/chunk-*/file-*.parquet`.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let not = |why: String| DatasetError::NotADataset {
            path: root.display().to_string(),
            why,
        };
        let info_p = root.join(INFO_PATH);
        let text = std::fs::read_to_string(&info_p)
            .map_err(|e| not(format!("cannot read meta/info.json ({e})")))?;
        let info: Value = serde_json::from_str(&text).map_err(|e| read_err(&info_p, e))?;
        let version = info.get("codebase_version").and_then(Value::as_str);
        if version != Some(CODEBASE_VERSION) {
            return Err(not(format!(
                "meta/info.json has codebase_version {version:?}, expected \"v3.0\""
            )));
        }
        let features = info
            .get("features")
            .and_then(Value::as_object)
            .cloned()
            .ok_or_else(|| not("meta/info.json has no `features` object".into()))?;
        let total_frames = info
            .get("total_frames")
            .and_then(Value::as_u64)
            .unwrap_or(0) as usize;
        let mut data_files = Vec::new();
        let data = root.join(DATA_DIR);
        let mut chunks: Vec<PathBuf> = std::fs::read_dir(&data)
            .map_err(|e| not(format!("cannot list data/ ({e})")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_dir()
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with("chunk-"))
            })
            .collect();
        chunks.sort();
        for c in chunks {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&c)
                .map_err(|e| read_err(&c, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().is_some_and(|x| x == "parquet")
                        && p.file_name()
                            .is_some_and(|n| n.to_string_lossy().starts_with("file-"))
                })
                .collect();
            files.sort();
            data_files.extend(files);
        }
        if data_files.is_empty() {
            return Err(not(
                "no data/chunk-*/file-*.parquet files (no frames)".into()
            ));
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            features,
            total_frames,
            data_files,
            video_path: info
                .get("video_path")
                .and_then(Value::as_str)
                .map(String::from),
        })
    }

    fn missing(&self, wanted: &str) -> DatasetError {
        DatasetError::MissingFeature {
            path: self.root.display().to_string(),
            wanted: wanted.to_string(),
            have: self.features.keys().cloned().collect(),
        }
    }

    fn unsupported(&self, key: &str, why: String) -> DatasetError {
        DatasetError::Unsupported {
            path: self.root.display().to_string(),
            key: key.to_string(),
            why,
        }
    }

    /// The camera keys: `observation.image` if the dataset has it, else its
    /// `observation.images.*` features, sorted by key (calibration matches them to the
    /// policy's cameras by key).
    pub fn camera_keys(&self) -> Result<Vec<String>, DatasetError> {
        if self.features.contains_key(IMAGE_KEY) {
            return Ok(vec![IMAGE_KEY.to_string()]);
        }
        let mut cams: Vec<String> = self
            .features
            .keys()
            .filter(|k| k.starts_with(IMAGES_PREFIX))
            .cloned()
            .collect();
        cams.sort();
        if cams.is_empty() {
            return Err(self.missing(&format!("`{IMAGE_KEY}` or `{IMAGES_PREFIX}*`")));
        }
        Ok(cams)
    }

    /// Whether the dataset has an environment state ([`ENV_STATE_KEY`]).
    pub fn has_env_state(&self) -> bool {
        self.features.contains_key(ENV_STATE_KEY)
    }

    fn check_float_list(&self, key: &str) -> Result<(), DatasetError> {
        let feat = self
            .features
            .get(key)
            .ok_or_else(|| self.missing(&format!("`{key}`")))?;
        if feat.get("dtype").and_then(Value::as_str) != Some(DTYPE_FLOAT32) {
            return Err(self.unsupported(key, "expected dtype float32".into()));
        }
        Ok(())
    }

    /// Reads every `every`-th frame (frames 0, every, 2·every, … in dataset order), at most
    /// `limit` of them: the frame of each camera in `cameras` (PNG-decoded to HWC RGB; every
    /// camera's frames must have one size), `observation.state`, and with `env_state`
    /// `observation.environment_state`. `cameras` may be empty only with `env_state`.
    pub fn sample(
        &self,
        cameras: &[String],
        env_state: bool,
        every: usize,
        limit: usize,
    ) -> Result<SampledFrames, DatasetError> {
        if cameras.is_empty() && !env_state {
            return Err(self.missing(&format!(
                "`{IMAGE_KEY}`, `{IMAGES_PREFIX}*` or `{ENV_STATE_KEY}`"
            )));
        }
        for camera in cameras {
            let feat = self
                .features
                .get(camera)
                .ok_or_else(|| self.missing(&format!("`{camera}`")))?;
            match feat.get("dtype").and_then(Value::as_str) {
                Some(DTYPE_IMAGE) => {}
                Some(DTYPE_VIDEO) => {
                    if self.video_path.is_none() {
                        return Err(self.unsupported(
                            camera,
                            "stored as video but meta/info.json has no video_path".into(),
                        ));
                    }
                    self.video_shape(camera)?;
                }
                other => {
                    return Err(self.unsupported(
                        camera,
                        format!("dtype {other:?}, expected \"image\" or \"video\""),
                    ))
                }
            }
        }
        self.check_float_list(STATE_KEY)?;
        if env_state {
            self.check_float_list(ENV_STATE_KEY)?;
        }
        let every = every.max(1);
        let videos: Vec<usize> = (0..cameras.len())
            .filter(|&c| self.is_video(&cameras[c]))
            .collect();
        let mut frame_at: Vec<(i64, f64)> = Vec::new();
        let mut out = SampledFrames {
            cameras: cameras.to_vec(),
            ..Default::default()
        };
        let mut g = 0usize; // global frame number
        for path in &self.data_files {
            if out.len() >= limit {
                break;
            }
            let f = File::open(path).map_err(|e| read_err(path, e))?;
            let r = SerializedFileReader::new(f).map_err(|e| read_err(path, e))?;
            let fields = r.metadata().file_metadata().schema_descr().root_schema();
            let names: Vec<String> = fields
                .get_fields()
                .iter()
                .map(|f| f.name().to_string())
                .collect();
            let col = |k: &str| {
                names
                    .iter()
                    .position(|n| n == k)
                    .ok_or_else(|| read_err(path, format!("no column `{k}` (columns {names:?})")))
            };
            // image cameras: their column; video cameras: none (their frames are in MP4 files)
            let cis = cameras
                .iter()
                .map(|c| {
                    if self.is_video(c) {
                        Ok(None)
                    } else {
                        col(c).map(Some)
                    }
                })
                .collect::<Result<Vec<_>, _>>()?;
            let ti = if videos.is_empty() {
                None
            } else {
                Some((col(TIMESTAMP)?, col(EPISODE_INDEX)?))
            };
            let si = col(STATE_KEY)?;
            let ei = if env_state {
                Some(col(ENV_STATE_KEY)?)
            } else {
                None
            };
            for row in r.get_row_iter(None).map_err(|e| read_err(path, e))? {
                if out.len() >= limit {
                    break;
                }
                let take = g.is_multiple_of(every);
                g += 1;
                if !take {
                    continue;
                }
                let row = row.map_err(|e| read_err(path, e))?;
                let state = float_list_cell(&row, si).map_err(|e| read_err(path, e))?;
                let env = match ei {
                    Some(ei) => float_list_cell(&row, ei).map_err(|e| read_err(path, e))?,
                    None => Vec::new(),
                };
                if out.is_empty() {
                    out.state_dim = state.len();
                    out.env_state_dim = env.len();
                } else if state.len() != out.state_dim || env.len() != out.env_state_dim {
                    return Err(read_err(
                        path,
                        format!(
                            "frame {} has {} state and {} environment-state values, earlier ones {} and {}",
                            g - 1,
                            state.len(),
                            env.len(),
                            out.state_dim,
                            out.env_state_dim
                        ),
                    ));
                }
                if let Some((tc, ec)) = ti {
                    let t = row.get_float(tc).map_err(|e| read_err(path, e))?;
                    let ep = row.get_long(ec).map_err(|e| read_err(path, e))?;
                    frame_at.push((ep, t as f64));
                }
                for (c, &ci) in cis.iter().enumerate() {
                    let (h, w, rgb) = match ci {
                        Some(ci) => image_cell(&row, ci).map_err(|e| read_err(path, e))?,
                        None => {
                            // filled from the video below
                            let (h, w) = self.video_shape(&cameras[c])?;
                            (h, w, vec![0u8; h * w * 3])
                        }
                    };
                    if out.is_empty() && c == 0 {
                        out.hw = (h, w);
                    } else if (h, w) != out.hw {
                        return Err(read_err(
                            path,
                            format!(
                                "frame {} of `{}` is {h}×{w}, earlier ones {}×{}",
                                g - 1,
                                cameras[c],
                                out.hw.0,
                                out.hw.1,
                            ),
                        ));
                    }
                    out.images.extend_from_slice(&rgb);
                }
                out.states.extend_from_slice(&state);
                out.env_states.extend_from_slice(&env);
                out.frame_numbers.push(g - 1);
            }
        }
        if out.is_empty() {
            return Err(DatasetError::NotADataset {
                path: self.root.display().to_string(),
                why: "its data files hold no frames".into(),
            });
        }
        if !videos.is_empty() {
            self.fill_video_frames(&mut out, &videos, &frame_at)?;
        }
        Ok(out)
    }

    /// Whether camera `key` is stored as video.
    pub fn is_video(&self, key: &str) -> bool {
        self.features
            .get(key)
            .and_then(|f| f.get("dtype"))
            .and_then(Value::as_str)
            == Some(DTYPE_VIDEO)
    }

    /// (height, width) of video camera `key` (its feature's shape [H, W, 3]).
    fn video_shape(&self, key: &str) -> Result<(usize, usize), DatasetError> {
        let shape: Option<Vec<usize>> = self
            .features
            .get(key)
            .and_then(|f| f.get("shape"))
            .and_then(Value::as_array)
            .and_then(|a| a.iter().map(|x| x.as_u64().map(|v| v as usize)).collect());
        match shape.as_deref() {
            Some(&[h, w, 3]) if h > 0 && w > 0 && h <= 8192 && w <= 8192 => Ok((h, w)),
            _ => Err(self.unsupported(
                key,
                format!("video shape {shape:?}, expected [height, width, 3]"),
            )),
        }
    }

    /// Each episode's MP4 location for every camera in `keys` (`meta/episodes/*/*.parquet`).
    fn video_spans(
        &self,
        keys: &[&str],
    ) -> Result<std::collections::HashMap<(String, i64), VideoSpan>, DatasetError> {
        let dir = self.root.join(EPISODES_DIR);
        let mut files = Vec::new();
        for c in std::fs::read_dir(&dir).map_err(|e| read_err(&dir, e))? {
            let c = c.map_err(|e| read_err(&dir, e))?.path();
            if c.is_dir() {
                for f in std::fs::read_dir(&c).map_err(|e| read_err(&c, e))? {
                    let f = f.map_err(|e| read_err(&c, e))?.path();
                    if f.extension().is_some_and(|x| x == "parquet") {
                        files.push(f);
                    }
                }
            }
        }
        files.sort();
        let mut spans = std::collections::HashMap::new();
        for path in &files {
            let f = File::open(path).map_err(|e| read_err(path, e))?;
            let r = SerializedFileReader::new(f).map_err(|e| read_err(path, e))?;
            for row in r.get_row_iter(None).map_err(|e| read_err(path, e))? {
                let row = row.map_err(|e| read_err(path, e))?;
                let get = |name: &str| -> Result<f64, DatasetError> {
                    match row.get_column_iter().find(|(n, _)| n.as_str() == name) {
                        Some((_, Field::Long(v))) => Ok(*v as f64),
                        Some((_, Field::Int(v))) => Ok(*v as f64),
                        Some((_, Field::Double(v))) => Ok(*v),
                        Some((_, Field::Float(v))) => Ok(*v as f64),
                        other => Err(read_err(
                            path,
                            format!("episode column `{name}`: {other:?}, expected a number"),
                        )),
                    }
                };
                let ep = get(EPISODE_INDEX)? as i64;
                for k in keys {
                    let chunk = get(&video_column(k, "chunk_index"))? as i64;
                    let file = get(&video_column(k, "file_index"))? as i64;
                    let from = get(&video_column(k, "from_timestamp"))?;
                    spans.insert((k.to_string(), ep), (chunk, file, from));
                }
            }
        }
        Ok(spans)
    }

    /// Decodes the video cameras' frames of `out` (camera positions `videos` in `out.cameras`;
    /// `frame_at[s]` is frame s's (episode_index, timestamp)) into their slots.
    fn fill_video_frames(
        &self,
        out: &mut SampledFrames,
        videos: &[usize],
        frame_at: &[(i64, f64)],
    ) -> Result<(), DatasetError> {
        let keys: Vec<&str> = videos.iter().map(|&c| out.cameras[c].as_str()).collect();
        let spans = self.video_spans(&keys)?;
        let template = self.video_path.clone().unwrap_or_default();
        let (h, w) = out.hw;
        let (n, fl) = (out.cameras.len(), h * w * 3);
        for (&c, key) in videos.iter().zip(&keys) {
            // the frames of each file: (frame slot, timestamp in the file)
            let mut by_file: std::collections::BTreeMap<(i64, i64), Vec<(usize, f64)>> =
                Default::default();
            for (s, &(ep, t)) in frame_at.iter().enumerate() {
                let &(chunk, file, from) = spans.get(&(key.to_string(), ep)).ok_or_else(|| {
                    self.unsupported(
                        key,
                        format!("episode {ep} has no video entry in meta/episodes"),
                    )
                })?;
                by_file
                    .entry((chunk, file))
                    .or_default()
                    .push((s, from + t));
            }
            for ((chunk, file), frames) in by_file {
                let rel = fill_path(&template, key, chunk, file);
                let path = self.root.join(&rel);
                let bytes = std::fs::read(&path).map_err(|e| read_err(&path, e))?;
                let track = crate::video::parse_mp4(&bytes).map_err(|e| read_err(&path, e))?;
                let ts: Vec<f64> = frames.iter().map(|f| f.1).collect();
                let decoded = crate::video::decode_frames(&bytes, &track, &ts, VIDEO_TOLERANCE_S)
                    .map_err(|e| read_err(&path, e))?;
                for (&(s, _), d) in frames.iter().zip(decoded) {
                    if (d.height, d.width) != (h, w) {
                        return Err(read_err(
                            &path,
                            format!(
                                "frames are {}×{}, the feature's shape says {h}×{w}",
                                d.height, d.width
                            ),
                        ));
                    }
                    let at = (s * n + c) * fl;
                    out.images[at..at + fl].copy_from_slice(&d.rgb);
                }
            }
        }
        Ok(())
    }
}

/// Frames read from a dataset.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SampledFrames {
    /// The camera keys, in the order of `images`.
    pub cameras: Vec<String>,
    /// S × N × H × W × 3 RGB (N = `cameras.len()`, may be 0).
    pub images: Vec<u8>,
    /// (H, W).
    pub hw: (usize, usize),
    /// S × state_dim.
    pub states: Vec<f32>,
    /// state_dim.
    pub state_dim: usize,
    /// S × env_state_dim (empty unless the environment state was read).
    pub env_states: Vec<f32>,
    /// env_state_dim (0 unless the environment state was read).
    pub env_state_dim: usize,
    /// The dataset frame number (0-based, dataset order) of each frame.
    pub frame_numbers: Vec<usize>,
}

impl SampledFrames {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frame_numbers.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.frame_numbers.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder with `info.json` features `keys` (image dtype) and one (empty) data file.
    fn fake(keys: &[&str]) -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("meta")).unwrap();
        std::fs::create_dir_all(d.path().join("data/chunk-000")).unwrap();
        std::fs::write(d.path().join("data/chunk-000/file-000.parquet"), b"").unwrap();
        let mut f = serde_json::Map::new();
        for k in keys {
            f.insert((*k).into(), serde_json::json!({"dtype": "image"}));
        }
        f.insert(
            STATE_KEY.into(),
            serde_json::json!({"dtype": "float32", "shape": [2]}),
        );
        let info = serde_json::json!({"codebase_version": "v3.0", "features": f});
        std::fs::write(d.path().join("meta/info.json"), info.to_string()).unwrap();
        d
    }

    #[test]
    fn camera_key_rules() {
        let cam = |keys: &[&str]| Dataset::open(fake(keys).path()).unwrap().camera_keys();
        assert_eq!(cam(&[IMAGE_KEY]).unwrap(), [IMAGE_KEY]);
        assert_eq!(
            cam(&["observation.images.wrist"]).unwrap(),
            ["observation.images.wrist"]
        );
        // observation.image wins over observation.images.*
        assert_eq!(
            cam(&["observation.images.top", IMAGE_KEY]).unwrap(),
            [IMAGE_KEY]
        );
        // several cameras, sorted by key
        assert_eq!(
            cam(&["observation.images.wrist", "observation.images.top"]).unwrap(),
            ["observation.images.top", "observation.images.wrist"]
        );
        assert!(matches!(cam(&[]), Err(DatasetError::MissingFeature { .. })));
        // no data files
        let d = fake(&[IMAGE_KEY]);
        std::fs::remove_file(d.path().join("data/chunk-000/file-000.parquet")).unwrap();
        assert!(matches!(
            Dataset::open(d.path()),
            Err(DatasetError::NotADataset { .. })
        ));
    }
}
