//! The dataset writer: episodes appended as row groups of the frame files (a new file once one
//! passes LeRobot's size limit), the statistics gathered on the way, and the metadata files
//! written at the end.

use super::contents::{
    data_columns_with, data_schema, features_with, hf_metadata, Cameras, CHUNKS_SIZE,
    DATA_FILE_SIZE_IN_MB, ENV_STATE_DIM, FPS, TASK,
};
use super::episode::{encode_png, RecordedEpisode};
use super::parquet_writer::{
    f32_lists, i64s, list_of, message, prim, props, write_row_group, Leaf,
};
use super::statistics::{image_stats, stats_of, Acc};
use crate::expert::ExpertConfig;
use crate::render::OBS;
use anyhow::{bail, ensure, Context, Result};
use parquet::basic::{LogicalType, Type as PhysicalType};
use parquet::data_type::ByteArray;
use parquet::file::metadata::KeyValue;
use parquet::file::writer::SerializedFileWriter;
use serde_json::{json, Value};
use std::fs::File;
use std::path::{Path, PathBuf};
use wrist_convert::dataset::format::{
    fill_path, CODEBASE_VERSION, DATA_PATH, EPISODES_COLUMNS, EPISODES_PATH, INFO_PATH, STATS_PATH,
    TASKS_PATH, TASK_INDEX, VIDEO_FILE_SIZE_IN_MB,
};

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
        let episodes = root.join(Self::episodes_path());
        std::fs::create_dir_all(episodes.parent().expect("has a parent"))?;
        // the statistics of every column but the cameras'
        let names = data_columns_with(cameras, env_state).split_off(cameras.keys().len());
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
        fill_path(DATA_PATH, "", chunk as i64, file as i64)
    }

    /// The one episodes file.
    fn episodes_path() -> String {
        fill_path(EPISODES_PATH, "", 0, 0)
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
            prim(TASK_INDEX, P::INT64, None),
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
        let f = File::create(self.root.join(TASKS_PATH))?;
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
        let fields = EPISODES_COLUMNS
            .iter()
            .map(|&c| match c {
                "tasks" => list_of(c, P::BYTE_ARRAY, Some(LogicalType::String)),
                _ => prim(c, P::INT64, None),
            })
            .collect();
        let f = File::create(self.root.join(Self::episodes_path()))?;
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
            stats.insert(
                (*k).into(),
                image_stats(&self.image_hist[c], self.total_frames),
            );
        }
        for (name, acc) in &self.accs {
            stats.insert((*name).into(), stats_of(&acc.dims, self.total_frames));
        }
        std::fs::write(
            self.root.join(STATS_PATH),
            serde_json::to_string_pretty(&Value::Object(stats))?,
        )?;
        let info = json!({
            "codebase_version": CODEBASE_VERSION,
            "fps": FPS,
            "features": features_with(self.cameras, self.env_state),
            "total_episodes": self.episodes.len(),
            "total_frames": self.total_frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILE_SIZE_IN_MB,
            "data_path": DATA_PATH,
            "video_path": null,
            "robot_type": "2d pointer",
            "splits": {"train": format!("0:{}", self.episodes.len())},
        });
        std::fs::write(
            self.root.join(INFO_PATH),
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
