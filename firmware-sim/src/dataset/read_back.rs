//! Reading a recorded frame file back (for tests and checks): every row's frame and indices, the
//! row groups and the `huggingface` metadata.

use super::contents::{data_columns_with, Cameras};
use super::episode::Frame;
use crate::render::OBS;
use anyhow::{bail, ensure, Result};
use std::fs::File;
use std::path::Path;
use wrist_convert::dataset::format::{float_list_cell, image_cell, IMAGE_PATH_FIELD};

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

/// Reads a data file written by [`DatasetWriter`](super::DatasetWriter) with the parquet crate's
/// record reader.
pub fn read_data_file(path: &Path) -> Result<ReadBack> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::{Field, RowAccessor};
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
            let path = img.get_column_iter().nth(1);
            if !matches!(path, Some((n, Field::Null)) if n == IMAGE_PATH_FIELD) {
                bail!("image path is not null");
            }
            let (h, w, rgb) = image_cell(&row, c).map_err(anyhow::Error::msg)?;
            ensure!(h == OBS && w == OBS, "not a 96×96 PNG: {h}×{w}");
            views.push(rgb);
        }
        let floats = |i: usize| float_list_cell(&row, i).map_err(anyhow::Error::msg);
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
