//! Writing parquet files as pyarrow lays them out: nullable columns, lists as
//! `optional group (LIST) { repeated group list { optional element } }`, the Hugging Face
//! `Image` struct, uncompressed pages without dictionaries, and one row group written from the
//! leaf columns' values with their definition and repetition levels.

use anyhow::{ensure, Context, Result};
use parquet::basic::{Compression, LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};
use std::sync::Arc;
use wrist_convert::dataset::format::{IMAGE_BYTES_FIELD, IMAGE_PATH_FIELD};

/// A nullable primitive column.
pub(super) fn prim(name: &str, t: PhysicalType, logical: Option<LogicalType>) -> TypePtr {
    Arc::new(
        Type::primitive_type_builder(name, t)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(logical)
            .build()
            .expect("valid primitive"),
    )
}

/// pyarrow's list nesting: `optional group name (LIST) { repeated group list { optional T element } }`.
pub(super) fn list_of(name: &str, t: PhysicalType, logical: Option<LogicalType>) -> TypePtr {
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

/// The Hugging Face `Image` struct `{bytes, path}`.
pub(super) fn image_struct(name: &str) -> TypePtr {
    Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::OPTIONAL)
            .with_fields(vec![
                prim(IMAGE_BYTES_FIELD, PhysicalType::BYTE_ARRAY, None),
                prim(
                    IMAGE_PATH_FIELD,
                    PhysicalType::BYTE_ARRAY,
                    Some(LogicalType::String),
                ),
            ])
            .build()
            .expect("valid struct"),
    )
}

/// The file's schema (message `schema`) of `fields`.
pub(super) fn message(fields: Vec<TypePtr>) -> Arc<Type> {
    Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .expect("valid message"),
    )
}

/// Uncompressed, no dictionaries, with the key-value metadata `kv`.
pub(super) fn props(kv: Vec<KeyValue>) -> Arc<WriterProperties> {
    Arc::new(
        WriterProperties::builder()
            .set_compression(Compression::UNCOMPRESSED)
            .set_dictionary_enabled(false)
            .set_key_value_metadata(Some(kv))
            .build(),
    )
}

/// One leaf column's values with their definition/repetition levels.
pub(super) enum Leaf {
    Bytes(Vec<ByteArray>, Vec<i16>, Option<Vec<i16>>),
    F32(Vec<f32>, Vec<i16>, Option<Vec<i16>>),
    I64(Vec<i64>, Vec<i16>, Option<Vec<i16>>),
    Bool(Vec<bool>, Vec<i16>, Option<Vec<i16>>),
}

/// A list-of-float32 column, one list per row.
pub(super) fn f32_lists<'r>(rows: impl Iterator<Item = &'r [f32]>) -> Leaf {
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

/// An int64 column without nulls.
pub(super) fn i64s(v: Vec<i64>) -> Leaf {
    let d = vec![1; v.len()];
    Leaf::I64(v, d, None)
}

/// Writes `leaves` (in schema order) as one row group.
pub(super) fn write_row_group<W: std::io::Write + Send>(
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
