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
//!
//! The format knowledge this shares with the reader `wrist convert --calibrate` uses (paths,
//! keys, default columns, cell encodings) is [`wrist_convert::dataset::format`].

mod contents;
mod episode;
mod parquet_writer;
mod read_back;
mod record;
mod statistics;
mod writer;

pub use contents::{
    data_columns, data_columns_with, features, features_for, features_with, Cameras, CHUNKS_SIZE,
    DATA_COLUMNS, DATA_FILE_SIZE_IN_MB, ENV_STATE_DIM, ENV_STATE_KEY, FPS, TASK,
};
pub use episode::{
    decode_png, encode_png, replay, replay_cameras, replay_with, Frame, RecordedEpisode,
};
pub use read_back::{read_data_file, ReadBack};
pub use record::{record, record_with_progress, run_cli, RecordArgs};
pub use writer::{DatasetWriter, EpisodeEntry};
