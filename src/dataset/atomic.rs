//! Crash-safe file output (temp file + fsync + rename) and parquet file I/O with error
//! messages that name the file.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::datatypes::Schema;
use arrow::record_batch::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;

use super::DatasetError;

/// Suffix of files being written; leftovers with it are removed by recovery.
pub const TMP_SUFFIX: &str = ".pact-tmp";

/// The temp path next to `path` used while writing it.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(TMP_SUFFIX);
    path.with_file_name(name)
}

fn ensure_parent(path: &Path) -> Result<(), DatasetError> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    }
    Ok(())
}

/// fsync the directory holding `path` so the rename itself is durable.
fn sync_parent(path: &Path) {
    if let Some(parent) = path.parent() {
        if let Ok(dir) = File::open(parent) {
            let _ = dir.sync_all();
        }
    }
}

/// Move a finished temp file over `path`.
pub fn commit(tmp: &Path, path: &Path) -> Result<(), DatasetError> {
    fs::rename(tmp, path).map_err(|e| DatasetError::io(path, e))?;
    sync_parent(path);
    Ok(())
}

/// Write `bytes` to `path` atomically: readers see the old or the new content, never a mix.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    ensure_parent(path)?;
    let tmp = tmp_path(path);
    let mut f = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| DatasetError::io(&tmp, e))?;
    f.sync_all().map_err(|e| DatasetError::io(&tmp, e))?;
    drop(f);
    commit(&tmp, path)
}

/// Write one record batch as a snappy parquet file atomically, with optional top-level
/// key/value metadata (e.g. the pandas index description of `tasks.parquet`).
pub fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    kv: Option<Vec<(String, String)>>,
) -> Result<(), DatasetError> {
    ensure_parent(path)?;
    let tmp = tmp_path(path);
    let file = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(kv.map(|v| {
            v.into_iter()
                .map(|(k, val)| KeyValue::new(k, val))
                .collect()
        }))
        .build();
    let perr = |e: parquet::errors::ParquetError| {
        DatasetError::invalid(&tmp, format!("writing parquet failed: {e}"))
    };
    let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(perr)?;
    writer.write(batch).map_err(perr)?;
    let file = writer.into_inner().map_err(perr)?;
    file.sync_all().map_err(|e| DatasetError::io(&tmp, e))?;
    drop(file);
    commit(&tmp, path)
}

/// Write a parquet file atomically from batches produced one at a time (bounded memory for
/// image columns), `row_group_rows` rows per row group.
pub fn write_parquet_streamed(
    path: &Path,
    schema: Arc<Schema>,
    batches: impl Iterator<Item = Result<RecordBatch, DatasetError>>,
    row_group_rows: usize,
    image_columns: &[String],
) -> Result<(), DatasetError> {
    ensure_parent(path)?;
    let tmp = tmp_path(path);
    let file = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    let mut props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_max_row_group_row_count(Some(row_group_rows.max(1)));
    // PNG bytes are already compressed and unique per row: no snappy, no dictionary
    for c in image_columns {
        let col = ColumnPath::new(vec![c.clone(), "bytes".into()]);
        props = props
            .set_column_compression(col.clone(), Compression::UNCOMPRESSED)
            .set_column_dictionary_enabled(col, false);
    }
    let props = props.build();
    let perr = |e: parquet::errors::ParquetError| {
        DatasetError::invalid(&tmp, format!("writing parquet failed: {e}"))
    };
    let result = (|| {
        let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(perr)?;
        for b in batches {
            writer.write(&b?).map_err(perr)?;
        }
        let file = writer.into_inner().map_err(perr)?;
        file.sync_all().map_err(|e| DatasetError::io(&tmp, e))
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    commit(&tmp, path)
}

/// A whole parquet file: its arrow schema (with metadata), top-level key/values and rows.
pub struct ParquetTable {
    pub schema: Arc<Schema>,
    pub kv: Vec<(String, String)>,
    pub batches: Vec<RecordBatch>,
}

impl ParquetTable {
    /// One batch with every row (empty schema-only batch if the file has no rows).
    pub fn concat(&self, path: &Path) -> Result<RecordBatch, DatasetError> {
        arrow::compute::concat_batches(&self.schema, &self.batches)
            .map_err(|e| DatasetError::invalid(path, format!("cannot combine row groups: {e}")))
    }
    /// Top-level key/value or arrow-schema metadata entry.
    pub fn metadata(&self, key: &str) -> Option<String> {
        self.kv
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .or_else(|| self.schema.metadata.get(key).cloned())
    }
}

/// Read a parquet file completely; a truncated or non-parquet file gives one clear message.
pub fn read_parquet(path: &Path) -> Result<ParquetTable, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| {
        DatasetError::invalid(
            path,
            format!(
                "not a readable parquet file ({e}); it is probably truncated by a crash — \
                 run `pact dataset validate` or reopen the dataset for recording to recover"
            ),
        )
    })?;
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|v| {
            v.iter()
                .map(|kv| (kv.key.clone(), kv.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default();
    let schema = builder.schema().clone();
    let reader = builder
        .with_batch_size(4096)
        .build()
        .map_err(|e| DatasetError::invalid(path, format!("cannot read parquet: {e}")))?;
    let mut batches = Vec::new();
    for b in reader {
        batches.push(
            b.map_err(|e| DatasetError::invalid(path, format!("corrupt parquet data: {e}")))?,
        );
    }
    Ok(ParquetTable {
        schema,
        kv,
        batches,
    })
}
