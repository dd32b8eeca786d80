//! Arrow columns and Parquet files as every writer of automoma makes them: non-null fixed-size
//! lists, zstd at the pipeline's level, page statistics, byte-stream-split floats, the column
//! table ([`Column`]) in each file's key-value metadata, and parts that roll over near a target
//! size ([`PartWriter`]). Deterministic: the same batches give the same bytes.

use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why the dataset could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Parquet { path: PathBuf, message: String },
    #[error("{what}: {message}")]
    Input { what: String, message: String },
}

/// A column: name, Parquet/Arrow type in words, unit, meaning. The one table behind the
/// Parquet metadata, `dataset.json` and the README's schema section.
pub(crate) type Column = (&'static str, &'static str, &'static str, &'static str);

/// A non-null float64 fixed-size list column from row-major values.
pub(crate) fn fixed_f64(values: Vec<f64>, size: usize) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float64, false));
    Arc::new(FixedSizeListArray::new(item, size as i32, Arc::new(Float64Array::from(values)), None))
}

/// A non-null float32 fixed-size list column from row-major values.
pub(crate) fn fixed_f32(values: Vec<f32>, size: usize) -> ArrayRef {
    let rows = values.len() / size.max(1);
    fixed_f32_rows(values, size, rows)
}

/// [`fixed_f32`] with the row count given, so that lists of size 0 (a rigid object's joints)
/// have as many rows as the other columns.
pub(crate) fn fixed_f32_rows(values: Vec<f32>, size: usize, rows: usize) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    Arc::new(
        FixedSizeListArray::try_new_with_length(item, size as i32, Arc::new(Float32Array::from(values)), None, rows)
            .expect("values fill the rows"),
    )
}

/// The field of a column array (non-null).
pub(crate) fn field_of(name: &str, a: &ArrayRef) -> Field {
    Field::new(name, a.data_type().clone(), false)
}

/// A record batch from named columns.
pub(crate) fn batch(cols: Vec<(&str, ArrayRef)>) -> RecordBatch {
    let schema = Arc::new(Schema::new(cols.iter().map(|(n, a)| field_of(n, a)).collect::<Vec<_>>()));
    RecordBatch::try_new(schema, cols.into_iter().map(|(_, a)| a).collect())
        .expect("columns of one length and their own types")
}

/// Rows per row group: large enough for scans, small enough that a reader can skip by
/// statistics.
pub(crate) const ROW_GROUP_ROWS: usize = 128 * 1024;

/// A Parquet file being written: zstd at `level`, page statistics, byte-stream-split floats,
/// `meta` as key-value metadata.
pub(crate) struct ParquetFile {
    path: PathBuf,
    w: parquet::arrow::ArrowWriter<std::io::BufWriter<std::fs::File>>,
    rows: u64,
}

impl ParquetFile {
    pub(crate) fn create(
        path: &Path,
        schema: &arrow_schema::SchemaRef,
        meta: Vec<(String, String)>,
        level: i32,
    ) -> Result<ParquetFile, DatasetError> {
        Self::with_row_groups(path, schema, meta, level, ROW_GROUP_ROWS)
    }

    /// [`ParquetFile::create`] with row groups of `rows` rows (a table of wide rows keeps less
    /// in memory while its row group fills).
    pub(crate) fn with_row_groups(
        path: &Path,
        schema: &arrow_schema::SchemaRef,
        meta: Vec<(String, String)>,
        level: i32,
        rows: usize,
    ) -> Result<ParquetFile, DatasetError> {
        use parquet::basic::{Compression, ZstdLevel};
        use parquet::file::metadata::KeyValue;
        use parquet::file::properties::{EnabledStatistics, WriterProperties};
        let pq = |e: &dyn std::fmt::Display| DatasetError::Parquet { path: path.into(), message: e.to_string() };
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| DatasetError::Io { path: d.into(), source: e })?;
        }
        let mut props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(level).map_err(|e| pq(&e))?))
            .set_statistics_enabled(EnabledStatistics::Page)
            .set_max_row_group_row_count(Some(rows))
            .set_key_value_metadata(Some(meta.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect()));
        // Floats of smooth trajectories compress far better split into byte planes than as they are.
        let descr = parquet::arrow::ArrowSchemaConverter::new().convert(schema).map_err(|e| pq(&e))?;
        for c in descr.columns() {
            if matches!(c.physical_type(), parquet::basic::Type::DOUBLE | parquet::basic::Type::FLOAT) {
                props = props
                    .set_column_encoding(c.path().clone(), parquet::basic::Encoding::BYTE_STREAM_SPLIT)
                    .set_column_dictionary_enabled(c.path().clone(), false);
            }
        }
        let file = std::fs::File::create(path).map_err(|e| DatasetError::Io { path: path.into(), source: e })?;
        let w =
            parquet::arrow::ArrowWriter::try_new(std::io::BufWriter::new(file), schema.clone(), Some(props.build()))
                .map_err(|e| pq(&e))?;
        Ok(ParquetFile { path: path.into(), w, rows: 0 })
    }

    pub(crate) fn write(&mut self, b: &RecordBatch) -> Result<(), DatasetError> {
        self.rows += b.num_rows() as u64;
        self.w.write(b).map_err(|e| DatasetError::Parquet { path: self.path.clone(), message: e.to_string() })
    }

    /// Bytes written so far plus the row group in progress (an estimate of the final size).
    pub(crate) fn size(&self) -> u64 {
        (self.w.bytes_written() + self.w.in_progress_size()) as u64
    }

    /// Finishes the file; returns its rows and size in bytes.
    pub(crate) fn close(self) -> Result<(u64, u64), DatasetError> {
        let path = self.path;
        self.w.close().map_err(|e| DatasetError::Parquet { path: path.clone(), message: e.to_string() })?;
        Ok((self.rows, std::fs::metadata(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?.len()))
    }
}

/// Writes `b` as one Parquet file (see [`ParquetFile`]). Returns the file size in bytes.
pub fn write_parquet(
    path: &Path,
    b: &RecordBatch,
    meta: Vec<(String, String)>,
    level: i32,
) -> Result<u64, DatasetError> {
    let mut f = ParquetFile::create(path, &b.schema(), meta, level)?;
    f.write(b)?;
    Ok(f.close()?.1)
}

/// The `automoma.columns` metadata value: the column table as JSON.
pub(crate) fn columns_json(cols: &[Column]) -> String {
    serde_json::to_string(
        &cols
            .iter()
            .map(|(n, t, u, d)| serde_json::json!({ "name": n, "type": t, "unit": u, "description": d }))
            .collect::<Vec<_>>(),
    )
    .expect("strings serialise")
}

/// A file the dataset wrote, as `dataset.json` lists it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FileEntry {
    pub path: String,
    pub(crate) rows: u64,
    pub(crate) bytes: u64,
    /// The group (steps, lerobot) or task (mcap) the file belongs to.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub(crate) of: String,
}

/// Parquet files `<prefix>/part-NNNNN.parquet` of one table: a part is closed once its size
/// passes `target` bytes, so parts stay near it; batches are never split.
pub(crate) struct PartWriter<'a> {
    root: &'a Path,
    prefix: String,
    meta: Vec<(String, String)>,
    level: i32,
    target: u64,
    of: String,
    open: Option<(String, ParquetFile)>,
    done: Vec<FileEntry>,
}

impl<'a> PartWriter<'a> {
    pub(crate) fn new(
        root: &'a Path,
        prefix: String,
        meta: Vec<(String, String)>,
        level: i32,
        target: u64,
        of: &str,
    ) -> PartWriter<'a> {
        PartWriter { root, prefix, meta, level, target, of: of.into(), open: None, done: Vec::new() }
    }

    pub(crate) fn write(&mut self, b: &RecordBatch) -> Result<(), DatasetError> {
        if self.open.is_none() {
            let rel = format!("{}/part-{:05}.parquet", self.prefix, self.done.len());
            let f = ParquetFile::create(&self.root.join(&rel), &b.schema(), self.meta.clone(), self.level)?;
            self.open = Some((rel, f));
        }
        let (_, f) = self.open.as_mut().expect("opened above");
        f.write(b)?;
        if f.size() >= self.target {
            self.close()?;
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), DatasetError> {
        if let Some((path, f)) = self.open.take() {
            let (rows, bytes) = f.close()?;
            self.done.push(FileEntry { path, rows, bytes, of: self.of.clone() });
        }
        Ok(())
    }

    pub(crate) fn finish(mut self) -> Result<Vec<FileEntry>, DatasetError> {
        self.close()?;
        Ok(self.done)
    }
}

/// Reads a Parquet file back into record batches (for checks and `inspect`).
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let pq = |e: &dyn std::fmt::Display| DatasetError::Parquet { path: path.into(), message: e.to_string() };
    let f = std::fs::File::open(path).map_err(|e| DatasetError::Io { path: path.into(), source: e })?;
    let r = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
        .map_err(|e| pq(&e))?
        .build()
        .map_err(|e| pq(&e))?;
    r.map(|b| b.map_err(|e| pq(&e))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parquet_round_trips_with_metadata() {
        let d = tempfile::tempdir().unwrap();
        let b = batch(vec![
            ("a", Arc::new(arrow_array::Int64Array::from(vec![1, 2, 3])) as ArrayRef),
            ("p", fixed_f64(vec![0.0; 21], 7)),
        ]);
        let p = d.path().join("x.parquet");
        write_parquet(&p, &b, vec![("k".into(), "v".into())], 1).unwrap();
        let back = read_parquet(&p).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].num_rows(), 3);
        assert_eq!(back[0].column(1).data_type(), b.column(1).data_type());
        let bytes = std::fs::read(&p).unwrap();
        write_parquet(&p, &b, vec![("k".into(), "v".into())], 1).unwrap();
        assert_eq!(bytes, std::fs::read(&p).unwrap(), "the writer is deterministic");
        let r = parquet::file::serialized_reader::SerializedFileReader::new(std::fs::File::open(&p).unwrap()).unwrap();
        use parquet::file::reader::FileReader;
        let kv = r.metadata().file_metadata().key_value_metadata().unwrap();
        assert!(kv.iter().any(|k| k.key == "k" && k.value.as_deref() == Some("v")));
    }
}
