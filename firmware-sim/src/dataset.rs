//! Demonstration datasets in the LeRobot dataset format v3.0 (what lerobot 0.6.1 loads).
//!
//! ```text
//! <out>/meta/info.json                                codebase_version "v3.0", fps 10, features, totals, paths
//! <out>/meta/stats.json                               min/max/mean/std/count/q01..q99 of every feature
//! <out>/meta/tasks.parquet                            task_index, task (pandas index "task")
//! <out>/meta/episodes/chunk-000/file-000.parquet      one row per episode: tasks, length, data file, index range
//! <out>/data/chunk-CCC/file-FFF.parquet               one row per frame, one row group per episode
//! <out>/meta/wrist_record.json                        (wrist's own) the reset seed and outcome of every episode
//! ```
//!
//! Frame columns (the layout of LeRobot's `pusht` image dataset): `observation.image` (the 96×96
//! observation, PNG-encoded, as the Hugging Face `Image` struct `{bytes, path}`: lossless, no
//! video) — or, with [`Cameras::SceneAndWrist`] (`record --wrist-camera`), LeRobot's
//! multi-camera keys `observation.images.scene` (the same frame) and `observation.images.wrist`
//! (the pusher-centred view, a wrist-camera analogue), in that order — `observation.state` (agent position, float32 ×2),
//! with `record --env-state` `observation.environment_state` (gym-pusht's 16 block keypoint
//! coordinates, float32 ×16, the layout of LeRobot's `pusht_keypoints`), `action` (absolute pusher target,
//! float32 ×2), `next.reward`, `next.done`, `next.success`, `timestamp` (frame_index / fps),
//! `frame_index`, `episode_index`, `index`, `task_index`. Frame t is the observation before action
//! t; `next.*` describe the step that action t took. The parquet files carry the `huggingface`
//! feature metadata `datasets` writes; columns are nullable with the nesting pyarrow writes
//! (`fixed_size_list` is read back as a list and cast by LeRobot's features).
//!
//! Not written: the per-episode `stats/...` columns of the episodes file (LeRobot drops them on
//! load; only dataset aggregation reads them). The global statistics are exact (all frames, all
//! pixels), quantiles by linear interpolation (numpy's default).

use crate::env::PushT;
use crate::expert::{self, ExpertConfig, ExpertEpisode};
use crate::render::{Frame512, Obs96, OBS};
use anyhow::{bail, ensure, Context, Result};
use parquet::basic::{Compression, LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};
use serde_json::{json, Value};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wrist_convert::Progress;

/// Frames per second of Push-T (`metadata["render_fps"]`).
pub const FPS: u32 = 10;
/// The task string of LeRobot's `pusht` dataset.
pub const TASK: &str = "Push the T-shaped block onto the T-shaped target.";
/// LeRobot's `DEFAULT_CHUNK_SIZE` (files per chunk folder).
pub const CHUNKS_SIZE: usize = 1000;
/// LeRobot's `DEFAULT_DATA_FILE_SIZE_IN_MB`: a data file is closed once it passes this size.
pub const DATA_FILE_SIZE_IN_MB: usize = 100;

/// The environment state key (written with `record --env-state`).
pub const ENV_STATE_KEY: &str = "observation.environment_state";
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
            Cameras::Scene => &["observation.image"],
            Cameras::SceneAndWrist => &["observation.images.scene", "observation.images.wrist"],
        }
    }
}

/// One recorded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// 96×96×3 RGB, row-major HWC (the simulator's `pixels`).
    pub image: Vec<u8>,
    /// The pusher-centred view (96×96×3) for [`Cameras::SceneAndWrist`]; empty otherwise.
    pub wrist: Vec<u8>,
    /// Agent position.
    pub state: [f32; 2],
    /// The block keypoints (gym-pusht's `environment_state`, [`ENV_STATE_DIM`] values) where
    /// the dataset records them; empty otherwise.
    pub env_state: Vec<f32>,
    /// Absolute pusher target.
    pub action: [f32; 2],
    /// Reward of the step this action took.
    pub reward: f32,
    /// The episode ends after this step.
    pub done: bool,
    /// Coverage > 0.95 after this step.
    pub success: bool,
}

/// One recorded episode.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedEpisode {
    /// Reset seed.
    pub seed: u64,
    /// Frames.
    pub frames: Vec<Frame>,
}

/// Replays `actions` from `reset(seed)`, rendering the observation before every action.
pub fn replay(seed: u64, actions: &[[f64; 2]]) -> RecordedEpisode {
    replay_cameras(seed, actions, Cameras::Scene)
}

/// [`replay`], rendering the views `cameras` names.
pub fn replay_cameras(seed: u64, actions: &[[f64; 2]], cameras: Cameras) -> RecordedEpisode {
    replay_with(seed, actions, cameras, false)
}

/// [`replay_cameras`], keeping each frame's environment state (the block keypoints) where
/// `env_state` is set.
pub fn replay_with(
    seed: u64,
    actions: &[[f64; 2]],
    cameras: Cameras,
    env_state: bool,
) -> RecordedEpisode {
    let mut env = PushT::new();
    env.reset(Some(seed));
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; OBS * OBS * 3];
    let mut near: Obs96 = [0; OBS * OBS * 3];
    let mut frames = Vec::with_capacity(actions.len());
    for (t, a) in actions.iter().enumerate() {
        let agent = env.pixels_agent_pos(&mut frame, &mut obs);
        let wrist = match cameras {
            Cameras::Scene => Vec::new(),
            Cameras::SceneAndWrist => {
                env.pusher_view(&frame, &mut near);
                near.to_vec()
            }
        };
        let keypoints = if env_state {
            env.env_state_obs()
                .environment_state
                .iter()
                .map(|&v| v as f32)
                .collect()
        } else {
            Vec::new()
        };
        let info = env.step(*a);
        frames.push(Frame {
            image: obs.to_vec(),
            wrist,
            state: [agent[0] as f32, agent[1] as f32],
            env_state: keypoints,
            action: [a[0] as f32, a[1] as f32],
            reward: info.reward as f32,
            done: info.terminated || info.truncated || t + 1 == actions.len(),
            success: info.terminated,
        });
    }
    RecordedEpisode { seed, frames }
}

/// Encodes a 96×96 RGB observation as PNG (lossless).
pub fn encode_png(rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, OBS as u32, OBS as u32);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        let mut w = e.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(out)
}

/// Decodes a PNG written by [`encode_png`] (or PIL) into 96×96 RGB.
/// ([`wrist_convert::dataset::decode_png`], the reader `wrist convert --calibrate` uses).
pub fn decode_png(bytes: &[u8]) -> Result<Vec<u8>> {
    let (h, w, rgb) = wrist_convert::dataset::decode_png(bytes).map_err(anyhow::Error::msg)?;
    ensure!(h == OBS && w == OBS, "not a 96×96 PNG: {h}×{w}");
    Ok(rgb)
}

// ---------------------------------------------------------------- parquet schema helpers

fn prim(name: &str, t: PhysicalType, logical: Option<LogicalType>) -> TypePtr {
    Arc::new(
        Type::primitive_type_builder(name, t)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(logical)
            .build()
            .expect("valid primitive"),
    )
}

/// pyarrow's list nesting: `optional group name (LIST) { repeated group list { optional T element } }`.
fn list_of(name: &str, t: PhysicalType, logical: Option<LogicalType>) -> TypePtr {
    let list = Type::group_type_builder("list")
        .with_repetition(Repetition::REPEATED)
        .with_fields(vec![prim("element", t, logical)])
        .build()
        .expect("valid list");
    Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(Some(LogicalType::List))
            .with_fields(vec![Arc::new(list)])
            .build()
            .expect("valid list group"),
    )
}

fn image_struct(name: &str) -> TypePtr {
    Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::OPTIONAL)
            .with_fields(vec![
                prim("bytes", PhysicalType::BYTE_ARRAY, None),
                prim("path", PhysicalType::BYTE_ARRAY, Some(LogicalType::String)),
            ])
            .build()
            .expect("valid struct"),
    )
}

fn message(fields: Vec<TypePtr>) -> Arc<Type> {
    Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .expect("valid message"),
    )
}

fn props(kv: Vec<KeyValue>) -> Arc<WriterProperties> {
    Arc::new(
        WriterProperties::builder()
            .set_compression(Compression::UNCOMPRESSED)
            .set_dictionary_enabled(false)
            .set_key_value_metadata(Some(kv))
            .build(),
    )
}

/// One leaf column's values with their definition/repetition levels.
enum Leaf {
    Bytes(Vec<ByteArray>, Vec<i16>, Option<Vec<i16>>),
    F32(Vec<f32>, Vec<i16>, Option<Vec<i16>>),
    I64(Vec<i64>, Vec<i16>, Option<Vec<i16>>),
    Bool(Vec<bool>, Vec<i16>, Option<Vec<i16>>),
}

fn f32_lists<'r>(rows: impl Iterator<Item = &'r [f32]>) -> Leaf {
    let (mut v, mut d, mut r) = (Vec::new(), Vec::new(), Vec::new());
    for x in rows {
        v.extend_from_slice(x);
        for i in 0..x.len() {
            d.push(3);
            r.push(if i == 0 { 0 } else { 1 });
        }
    }
    Leaf::F32(v, d, Some(r))
}

fn i64s(v: Vec<i64>) -> Leaf {
    let d = vec![1; v.len()];
    Leaf::I64(v, d, None)
}

fn write_row_group<W: std::io::Write + Send>(
    w: &mut SerializedFileWriter<W>,
    leaves: Vec<Leaf>,
) -> Result<()> {
    let mut rg = w.next_row_group()?;
    let mut it = leaves.into_iter();
    while let Some(mut col) = rg.next_column()? {
        let leaf = it.next().context("fewer leaves than columns")?;
        match leaf {
            Leaf::Bytes(v, d, r) => {
                col.typed::<ByteArrayType>()
                    .write_batch(&v, Some(&d), r.as_deref())?;
            }
            Leaf::F32(v, d, r) => {
                col.typed::<FloatType>()
                    .write_batch(&v, Some(&d), r.as_deref())?;
            }
            Leaf::I64(v, d, r) => {
                col.typed::<Int64Type>()
                    .write_batch(&v, Some(&d), r.as_deref())?;
            }
            Leaf::Bool(v, d, r) => {
                col.typed::<BoolType>()
                    .write_batch(&v, Some(&d), r.as_deref())?;
            }
        }
        col.close()?;
    }
    ensure!(it.next().is_none(), "more leaves than columns");
    rg.close()?;
    Ok(())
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
    let mut f = serde_json::Map::new();
    for k in cameras.keys() {
        f.insert(
            (*k).into(),
            json!({"dtype": "image", "shape": [OBS, OBS, 3], "names": ["height", "width", "channel"]}),
        );
    }
    let rest = json!({
        "observation.state": {"dtype": "float32", "shape": [2], "names": {"motors": ["x", "y"]}},
        "action": {"dtype": "float32", "shape": [2], "names": {"motors": ["x", "y"]}},
        "next.reward": scalar("float32"),
        "next.done": scalar("bool"),
        "next.success": scalar("bool"),
        "timestamp": scalar("float32"),
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
    });
    for (k, v) in rest.as_object().expect("an object") {
        f.insert(k.clone(), v.clone());
        if env_state && k == "observation.state" {
            let names: Vec<String> = (0..ENV_STATE_DIM / 2)
                .flat_map(|i| [format!("kp{i}_x"), format!("kp{i}_y")])
                .collect();
            f.insert(
                ENV_STATE_KEY.into(),
                json!({"dtype": "float32", "shape": [ENV_STATE_DIM], "names": names}),
            );
        }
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

/// Column order of the one-camera data files (that of `features()`).
pub const DATA_COLUMNS: [&str; 11] = [
    "observation.image",
    "observation.state",
    "action",
    "next.reward",
    "next.done",
    "next.success",
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// The `huggingface` schema metadata `datasets` writes for these features.
fn hf_metadata(cameras: Cameras, env_state: bool) -> String {
    let v = |dt: &str| json!({"dtype": dt, "_type": "Value"});
    let l2 =
        json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": 2, "_type": "List"});
    let mut f = serde_json::Map::new();
    for k in cameras.keys() {
        f.insert((*k).into(), json!({"_type": "Image"}));
    }
    f.insert("observation.state".into(), l2.clone());
    if env_state {
        f.insert(
            ENV_STATE_KEY.into(),
            json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": ENV_STATE_DIM, "_type": "List"}),
        );
    }
    f.insert("action".into(), l2);
    for (k, dt) in [
        ("next.reward", "float32"),
        ("next.done", "bool"),
        ("next.success", "bool"),
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        f.insert(k.into(), v(dt));
    }
    json!({"info": {"features": f}}).to_string()
}

fn data_schema(cameras: Cameras, env_state: bool) -> Arc<Type> {
    use PhysicalType as P;
    let mut fields: Vec<TypePtr> = cameras.keys().iter().map(|k| image_struct(k)).collect();
    fields.push(list_of("observation.state", P::FLOAT, None));
    if env_state {
        fields.push(list_of(ENV_STATE_KEY, P::FLOAT, None));
    }
    fields.extend([
        list_of("action", P::FLOAT, None),
        prim("next.reward", P::FLOAT, None),
        prim("next.done", P::BOOLEAN, None),
        prim("next.success", P::BOOLEAN, None),
        prim("timestamp", P::FLOAT, None),
        prim("frame_index", P::INT64, None),
        prim("episode_index", P::INT64, None),
        prim("index", P::INT64, None),
        prim("task_index", P::INT64, None),
    ]);
    message(fields)
}

/// Where an episode's frames went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeEntry {
    pub episode_index: usize,
    pub length: usize,
    pub chunk_index: usize,
    pub file_index: usize,
    pub from_index: usize,
    pub to_index: usize,
}

/// Running statistics of one feature (all values kept for exact quantiles).
#[derive(Default)]
struct Acc {
    dims: Vec<Vec<f64>>,
}

impl Acc {
    fn push(&mut self, xs: &[f64]) {
        if self.dims.is_empty() {
            self.dims = vec![Vec::new(); xs.len()];
        }
        for (d, x) in self.dims.iter_mut().zip(xs) {
            d.push(*x);
        }
    }
}

/// numpy's default (linear) quantile of sorted values.
fn quantile(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return 0.0;
    }
    let pos = q * (s.len() - 1) as f64;
    let i = pos.floor() as usize;
    let f = pos - i as f64;
    if i + 1 < s.len() {
        s[i] + f * (s[i + 1] - s[i])
    } else {
        s[i]
    }
}

/// min/max/mean/std (population)/quantiles of each dimension of `v`.
fn stats_of(dims: &[Vec<f64>], count: usize) -> Value {
    let mut o = serde_json::Map::new();
    let names = [
        "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
    ];
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for d in dims {
        let mut s = d.clone();
        s.sort_by(|a, b| a.total_cmp(b));
        let n = s.len().max(1) as f64;
        let mean = s.iter().sum::<f64>() / n;
        let var = s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let vals = [
            s.first().copied().unwrap_or(0.0),
            s.last().copied().unwrap_or(0.0),
            mean,
            var.sqrt(),
            quantile(&s, 0.01),
            quantile(&s, 0.10),
            quantile(&s, 0.50),
            quantile(&s, 0.90),
            quantile(&s, 0.99),
        ];
        for (c, v) in cols.iter_mut().zip(vals) {
            c.push(v);
        }
    }
    for (n, c) in names.iter().zip(cols) {
        o.insert((*n).into(), json!(c));
    }
    o.insert("count".into(), json!([count]));
    Value::Object(o)
}

/// Writes a LeRobot v3.0 dataset to `out` (which must not exist or be empty).
pub struct DatasetWriter {
    root: PathBuf,
    writer: Option<SerializedFileWriter<File>>,
    file_index: usize,
    episodes: Vec<EpisodeEntry>,
    seeds: Vec<u64>,
    total_frames: usize,
    cameras: Cameras,
    env_state: bool,
    /// Image pixel values per camera and channel, as 256-bin histograms (exact statistics at no
    /// memory cost).
    image_hist: Vec<[[u64; 256]; 3]>,
    accs: Vec<(&'static str, Acc)>,
    file_bytes_limit: u64,
}

impl DatasetWriter {
    /// Starts a one-camera dataset in `root`.
    pub fn create(root: &Path) -> Result<Self> {
        Self::create_with(root, Cameras::Scene)
    }

    /// Starts a dataset with `cameras` in `root`.
    pub fn create_with(root: &Path, cameras: Cameras) -> Result<Self> {
        Self::create_layout(root, cameras, false)
    }

    /// Starts a dataset with `cameras`, and the environment state where `env_state` is set
    /// (every episode's frames must then carry it), in `root`.
    pub fn create_layout(root: &Path, cameras: Cameras, env_state: bool) -> Result<Self> {
        if root.exists() && std::fs::read_dir(root)?.next().is_some() {
            bail!("{} exists and is not empty", root.display());
        }
        std::fs::create_dir_all(root.join("meta/episodes/chunk-000"))?;
        let mut names = vec!["observation.state"];
        if env_state {
            names.push(ENV_STATE_KEY);
        }
        names.extend([
            "action",
            "next.reward",
            "next.done",
            "next.success",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        ]);
        Ok(DatasetWriter {
            root: root.to_path_buf(),
            writer: None,
            file_index: 0,
            episodes: Vec::new(),
            seeds: Vec::new(),
            total_frames: 0,
            cameras,
            env_state,
            image_hist: vec![[[0; 256]; 3]; cameras.keys().len()],
            accs: names.iter().map(|n| (*n, Acc::default())).collect(),
            file_bytes_limit: (DATA_FILE_SIZE_IN_MB as u64) << 20,
        })
    }

    fn data_path(chunk: usize, file: usize) -> String {
        format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
    }

    fn open_file(&mut self) -> Result<()> {
        let rel = Self::data_path(self.file_index / CHUNKS_SIZE, self.file_index % CHUNKS_SIZE);
        let p = self.root.join(&rel);
        std::fs::create_dir_all(p.parent().expect("has a parent"))?;
        let f = File::create(&p).with_context(|| format!("creating {}", p.display()))?;
        self.writer = Some(SerializedFileWriter::new(
            f,
            data_schema(self.cameras, self.env_state),
            props(vec![KeyValue::new(
                "huggingface".into(),
                hf_metadata(self.cameras, self.env_state),
            )]),
        )?);
        Ok(())
    }

    /// Appends one episode (one row group).
    pub fn add_episode(&mut self, ep: &RecordedEpisode) -> Result<()> {
        ensure!(
            !ep.frames.is_empty(),
            "episode seed {} has no frames",
            ep.seed
        );
        if let Some(w) = &self.writer {
            if w.bytes_written() as u64 >= self.file_bytes_limit {
                self.writer.take().expect("open").close()?;
                self.file_index += 1;
            }
        }
        if self.writer.is_none() {
            self.open_file()?;
        }
        let want = if self.env_state { ENV_STATE_DIM } else { 0 };
        ensure!(
            ep.frames.iter().all(|f| f.env_state.len() == want),
            "episode seed {}: every frame must carry {want} environment-state values",
            ep.seed
        );
        let e = self.episodes.len();
        let n = ep.frames.len();
        let from = self.total_frames;
        let nc = self.cameras.keys().len();
        let mut pngs: Vec<Vec<ByteArray>> = vec![Vec::with_capacity(n); nc];
        for f in &ep.frames {
            let views: [&[u8]; 2] = [&f.image, &f.wrist];
            for (c, view) in views.iter().take(nc).enumerate() {
                ensure!(
                    view.len() == OBS * OBS * 3,
                    "{} frame is not 96×96×3",
                    self.cameras.keys()[c]
                );
                pngs[c].push(ByteArray::from(encode_png(view)?));
                for px in view.chunks_exact(3) {
                    for (h, &v) in self.image_hist[c].iter_mut().zip(px) {
                        h[v as usize] += 1;
                    }
                }
            }
        }
        let ts: Vec<f32> = (0..n).map(|i| i as f32 / FPS as f32).collect();
        let mut leaves = Vec::new();
        for p in pngs {
            leaves.push(Leaf::Bytes(p, vec![2; n], None));
            leaves.push(Leaf::Bytes(Vec::new(), vec![1; n], None));
        }
        leaves.push(f32_lists(ep.frames.iter().map(|f| &f.state[..])));
        if self.env_state {
            leaves.push(f32_lists(ep.frames.iter().map(|f| &f.env_state[..])));
        }
        leaves.extend([
            f32_lists(ep.frames.iter().map(|f| &f.action[..])),
            Leaf::F32(
                ep.frames.iter().map(|f| f.reward).collect(),
                vec![1; n],
                None,
            ),
            Leaf::Bool(ep.frames.iter().map(|f| f.done).collect(), vec![1; n], None),
            Leaf::Bool(
                ep.frames.iter().map(|f| f.success).collect(),
                vec![1; n],
                None,
            ),
            Leaf::F32(ts.clone(), vec![1; n], None),
            i64s((0..n as i64).collect()),
            i64s(vec![e as i64; n]),
            i64s((from as i64..(from + n) as i64).collect()),
            i64s(vec![0; n]),
        ]);
        write_row_group(self.writer.as_mut().expect("open"), leaves)?;
        for (i, f) in ep.frames.iter().enumerate() {
            let mut vals: Vec<Vec<f64>> = vec![vec![f.state[0] as f64, f.state[1] as f64]];
            if self.env_state {
                vals.push(f.env_state.iter().map(|&v| v as f64).collect());
            }
            vals.extend([
                vec![f.action[0] as f64, f.action[1] as f64],
                vec![f.reward as f64],
                vec![f.done as u8 as f64],
                vec![f.success as u8 as f64],
                vec![ts[i] as f64],
                vec![i as f64],
                vec![e as f64],
                vec![(from + i) as f64],
                vec![0.0],
            ]);
            for ((_, a), v) in self.accs.iter_mut().zip(&vals) {
                a.push(v);
            }
        }
        self.episodes.push(EpisodeEntry {
            episode_index: e,
            length: n,
            chunk_index: self.file_index / CHUNKS_SIZE,
            file_index: self.file_index % CHUNKS_SIZE,
            from_index: from,
            to_index: from + n,
        });
        self.seeds.push(ep.seed);
        self.total_frames += n;
        Ok(())
    }

    fn write_tasks(&self) -> Result<()> {
        use PhysicalType as P;
        let schema = message(vec![
            prim("task_index", P::INT64, None),
            prim("task", P::BYTE_ARRAY, Some(LogicalType::String)),
        ]);
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
            ],
            "attributes": {},
            "creator": {"library": "wrist firmware-sim", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.3.3"
        });
        let f = File::create(self.root.join("meta/tasks.parquet"))?;
        let mut w = SerializedFileWriter::new(
            f,
            schema,
            props(vec![KeyValue::new("pandas".into(), pandas.to_string())]),
        )?;
        write_row_group(
            &mut w,
            vec![
                i64s(vec![0]),
                Leaf::Bytes(vec![ByteArray::from(TASK)], vec![1], None),
            ],
        )?;
        w.close()?;
        Ok(())
    }

    fn write_episodes(&self) -> Result<()> {
        use PhysicalType as P;
        let int_cols = [
            "episode_index",
            "length",
            "data/chunk_index",
            "data/file_index",
            "dataset_from_index",
            "dataset_to_index",
            "meta/episodes/chunk_index",
            "meta/episodes/file_index",
        ];
        let mut fields = vec![prim(int_cols[0], P::INT64, None)];
        fields.push(list_of("tasks", P::BYTE_ARRAY, Some(LogicalType::String)));
        for c in &int_cols[1..] {
            fields.push(prim(c, P::INT64, None));
        }
        let f = File::create(self.root.join("meta/episodes/chunk-000/file-000.parquet"))?;
        let mut w = SerializedFileWriter::new(f, message(fields), props(Vec::new()))?;
        let n = self.episodes.len();
        let col = |g: fn(&EpisodeEntry) -> usize| {
            i64s(self.episodes.iter().map(|e| g(e) as i64).collect())
        };
        let leaves = vec![
            col(|e| e.episode_index),
            Leaf::Bytes(vec![ByteArray::from(TASK); n], vec![3; n], Some(vec![0; n])),
            col(|e| e.length),
            col(|e| e.chunk_index),
            col(|e| e.file_index),
            col(|e| e.from_index),
            col(|e| e.to_index),
            i64s(vec![0; n]),
            i64s(vec![0; n]),
        ];
        write_row_group(&mut w, leaves)?;
        w.close()?;
        Ok(())
    }

    fn image_stats(&self, camera: usize) -> Value {
        let mut o = serde_json::Map::new();
        let total: u64 = self.image_hist[camera][0].iter().sum();
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); 9];
        for h in &self.image_hist[camera] {
            let n = total.max(1) as f64;
            let lo = h.iter().position(|&c| c > 0).unwrap_or(0) as f64 / 255.0;
            let hi = h.iter().rposition(|&c| c > 0).unwrap_or(0) as f64 / 255.0;
            let mean = h
                .iter()
                .enumerate()
                .map(|(v, &c)| v as f64 / 255.0 * c as f64)
                .sum::<f64>()
                / n;
            let var = h
                .iter()
                .enumerate()
                .map(|(v, &c)| (v as f64 / 255.0 - mean).powi(2) * c as f64)
                .sum::<f64>()
                / n;
            // Linear-interpolated quantile over the sorted pixel values (from the histogram).
            let at = |k: u64| -> f64 {
                let mut acc = 0u64;
                for (v, &c) in h.iter().enumerate() {
                    acc += c;
                    if acc > k {
                        return v as f64 / 255.0;
                    }
                }
                1.0
            };
            let q = |p: f64| {
                let pos = p * (total.max(1) - 1) as f64;
                let i = pos.floor() as u64;
                let f = pos - i as f64;
                let a = at(i);
                let b = if i + 1 < total { at(i + 1) } else { a };
                a + f * (b - a)
            };
            let vals = [
                lo,
                hi,
                mean,
                var.sqrt(),
                q(0.01),
                q(0.10),
                q(0.50),
                q(0.90),
                q(0.99),
            ];
            for (c, v) in cols.iter_mut().zip(vals) {
                c.push(v);
            }
        }
        for (n, c) in [
            "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
        ]
        .iter()
        .zip(cols)
        {
            o.insert(
                (*n).into(),
                json!(c.iter().map(|x| json!([[x]])).collect::<Vec<_>>()),
            );
        }
        o.insert("count".into(), json!([self.total_frames]));
        Value::Object(o)
    }

    /// Closes the data file and writes the metadata; returns the episode index.
    pub fn finish(mut self, expert: &ExpertConfig) -> Result<Vec<EpisodeEntry>> {
        ensure!(!self.episodes.is_empty(), "no episodes recorded");
        if let Some(w) = self.writer.take() {
            w.close()?;
        }
        self.write_tasks()?;
        self.write_episodes()?;
        let mut stats = serde_json::Map::new();
        for (c, k) in self.cameras.keys().iter().enumerate() {
            stats.insert((*k).into(), self.image_stats(c));
        }
        for (name, acc) in &self.accs {
            stats.insert((*name).into(), stats_of(&acc.dims, self.total_frames));
        }
        std::fs::write(
            self.root.join("meta/stats.json"),
            serde_json::to_string_pretty(&Value::Object(stats))?,
        )?;
        let info = json!({
            "codebase_version": "v3.0",
            "fps": FPS,
            "features": features_with(self.cameras, self.env_state),
            "total_episodes": self.episodes.len(),
            "total_frames": self.total_frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_SIZE_IN_MB,
            "video_files_size_in_mb": 200,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": null,
            "robot_type": "2d pointer",
            "splits": {"train": format!("0:{}", self.episodes.len())},
        });
        std::fs::write(
            self.root.join("meta/info.json"),
            serde_json::to_string_pretty(&info)?,
        )?;
        let rec = json!({
            "generator": "wrist firmware-sim record (MPC expert, cross-entropy method on the simulator)",
            "simulator": "firmware-sim, faithful to gym-pusht 0.1.8 (PushT-v0, obs_type pixels_agent_pos)",
            "expert_config": format!("{expert:?}"),
            "episodes": self.episodes.iter().zip(&self.seeds).map(|(e, s)| json!({"episode_index": e.episode_index, "seed": s, "length": e.length})).collect::<Vec<_>>(),
        });
        std::fs::write(
            self.root.join("meta/wrist_record.json"),
            serde_json::to_string_pretty(&rec)?,
        )?;
        Ok(self.episodes)
    }
}

// ---------------------------------------------------------------- reading back (tests, checks)

/// A data file read back: the frames of every row, with their indices.
#[derive(Clone, Debug, Default)]
pub struct ReadBack {
    /// Frames in row order.
    pub frames: Vec<Frame>,
    /// (episode_index, frame_index, index, task_index, timestamp) per row.
    pub indices: Vec<(i64, i64, i64, i64, f32)>,
    /// Row groups in the file.
    pub row_groups: usize,
    /// The `huggingface` metadata.
    pub hf_metadata: Option<String>,
}

/// Reads a data file written by [`DatasetWriter`] with the parquet crate's record reader.
pub fn read_data_file(path: &Path) -> Result<ReadBack> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::{Field, ListAccessor, RowAccessor};
    let r = SerializedFileReader::new(File::open(path)?)?;
    let md = r.metadata();
    let mut out = ReadBack {
        row_groups: md.num_row_groups(),
        hf_metadata: md
            .file_metadata()
            .key_value_metadata()
            .and_then(|kv| kv.iter().find(|k| k.key == "huggingface"))
            .and_then(|k| k.value.clone()),
        ..Default::default()
    };
    let names: Vec<String> = md
        .file_metadata()
        .schema_descr()
        .root_schema()
        .get_fields()
        .iter()
        .map(|f| f.name().to_string())
        .collect();
    let layouts = [Cameras::Scene, Cameras::SceneAndWrist]
        .into_iter()
        .flat_map(|c| [(c, false), (c, true)]);
    let (nc, env) = match layouts
        .into_iter()
        .find(|&(c, e)| names == data_columns_with(c, e))
    {
        Some((c, e)) => (c.keys().len(), e),
        None => bail!("columns {names:?}"),
    };
    let o = nc - 1; // the state column shifts by the extra cameras
    let q = o + env as usize; // the columns after it by the environment state too
    for row in r.get_row_iter(None)? {
        let row = row?;
        let mut views = Vec::with_capacity(nc);
        for c in 0..nc {
            let img = row.get_group(c)?;
            if !matches!(img.get_column_iter().nth(1), Some((_, Field::Null))) {
                bail!("image path is not null");
            }
            views.push(decode_png(img.get_bytes(0)?.data())?);
        }
        let floats = |i: usize| -> Result<Vec<f32>> {
            let l = row.get_list(i)?;
            (0..l.len()).map(|j| Ok(l.get_float(j)?)).collect()
        };
        let pair = |i: usize| -> Result<[f32; 2]> {
            let v = floats(i)?;
            ensure!(v.len() == 2, "list of {} values", v.len());
            Ok([v[0], v[1]])
        };
        let wrist = if nc > 1 {
            views.pop().expect("two views")
        } else {
            Vec::new()
        };
        out.frames.push(Frame {
            image: views.pop().expect("one view"),
            wrist,
            state: pair(1 + o)?,
            env_state: if env { floats(2 + o)? } else { Vec::new() },
            action: pair(2 + q)?,
            reward: row.get_float(3 + q)?,
            done: row.get_bool(4 + q)?,
            success: row.get_bool(5 + q)?,
        });
        out.indices.push((
            row.get_long(8 + q)?,
            row.get_long(7 + q)?,
            row.get_long(9 + q)?,
            row.get_long(10 + q)?,
            row.get_float(6 + q)?,
        ));
    }
    Ok(out)
}

// ---------------------------------------------------------------- CLI

/// `firmware-sim record`.
#[derive(clap::Args, Clone, Debug)]
pub struct RecordArgs {
    /// Episodes to record.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Output folder (must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Reset seed of the first episode (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step limit per episode (gym-pusht: 300).
    #[arg(long, default_value_t = 300)]
    pub max_steps: u32,
    /// Also keep episodes the expert did not solve (default: skip them and report their seeds).
    #[arg(long)]
    pub keep_failures: bool,
    /// Worker threads for the expert (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Record two cameras, `observation.images.scene` (the frame) and
    /// `observation.images.wrist` (the pusher-centred view), instead of `observation.image`.
    #[arg(long)]
    pub wrist_camera: bool,
    /// Also record `observation.environment_state`: the 16 block keypoint coordinates
    /// gym-pusht's `environment_state_agent_pos` observation gives (LeRobot's `pusht_keypoints`
    /// layout), for policies that take an environment state.
    #[arg(long)]
    pub env_state: bool,
    /// Record the expert's demonstration mode ([`ExpertConfig::demo`]): targets that move at
    /// most 20 px per step and stay within 50 px of the pusher, which a policy can imitate.
    #[arg(long)]
    pub demo: bool,
}

/// Records `episodes` expert episodes from `seed` into `out`; returns the episode index and the
/// expert episodes (failures included).
pub fn record(
    out: &Path,
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    keep_failures: bool,
    threads: usize,
) -> Result<(Vec<EpisodeEntry>, Vec<ExpertEpisode>)> {
    record_with_progress(
        out,
        cfg,
        seeds,
        max_steps,
        keep_failures,
        threads,
        Cameras::Scene,
        false,
        Progress::Hidden,
    )
}

/// [`record`] with `cameras` (and the environment state where `env_state` is set), with
/// progress bars (expert episodes, then episodes written) per
/// [`Progress`].
#[allow(clippy::too_many_arguments)]
pub fn record_with_progress(
    out: &Path,
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    keep_failures: bool,
    threads: usize,
    cameras: Cameras,
    env_state: bool,
    progress: Progress,
) -> Result<(Vec<EpisodeEntry>, Vec<ExpertEpisode>)> {
    let mut w = DatasetWriter::create_layout(out, cameras, env_state)?;
    let bar = progress.bar(seeds.len() as u64, "expert episodes");
    let eps = expert::run_episodes_with_progress(cfg, seeds, max_steps, threads, &bar);
    bar.finish_and_clear();
    let kept: Vec<&ExpertEpisode> = eps.iter().filter(|e| e.success || keep_failures).collect();
    let bar = progress.bar(kept.len() as u64, "episodes written");
    for e in kept {
        let rec = replay_with(e.seed, &e.actions, cameras, env_state);
        w.add_episode(&rec)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let idx = w.finish(cfg)?;
    Ok((idx, eps))
}

/// Runs `firmware-sim record`.
pub fn run_cli(a: &RecordArgs) -> Result<()> {
    let cfg = if a.demo {
        ExpertConfig::demo()
    } else {
        ExpertConfig::default()
    };
    let seeds: Vec<u64> = (0..a.episodes as u64).map(|i| a.seed + i).collect();
    let t = std::time::Instant::now();
    let (idx, eps) = record_with_progress(
        &a.out,
        &cfg,
        &seeds,
        a.max_steps,
        a.keep_failures,
        expert::threads_or_all(a.threads),
        if a.wrist_camera {
            Cameras::SceneAndWrist
        } else {
            Cameras::Scene
        },
        a.env_state,
        Progress::Terminal,
    )?;
    let frames: usize = idx.iter().map(|e| e.length).sum();
    let failed: Vec<u64> = eps.iter().filter(|e| !e.success).map(|e| e.seed).collect();
    println!(
        "recorded {} episodes ({} frames) of seeds {}..={} into {} in {:.1} s",
        idx.len(),
        frames,
        seeds.first().copied().unwrap_or(0),
        seeds.last().copied().unwrap_or(0),
        a.out.display(),
        t.elapsed().as_secs_f64()
    );
    if !failed.is_empty() {
        println!(
            "{} unsolved episodes {}: seeds {failed:?}",
            failed.len(),
            if a.keep_failures { "kept" } else { "skipped" }
        );
    }
    let st = expert::action_stats(&eps);
    println!(
        "demonstrator: success {}/{}; target to pusher mean {:.1} px (p90 {:.1}), change per step mean {:.1} px (p90 {:.1}), mean episode {:.1} steps",
        eps.len() - failed.len(),
        eps.len(),
        st.lead_mean,
        st.lead_p90,
        st.step_mean,
        st.step_p90,
        st.mean_steps
    );
    Ok(())
}
