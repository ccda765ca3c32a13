//! `meta/tasks.parquet`: task strings by `task_index`, written with the pandas metadata that
//! makes pandas (and so LeRobot) use the task string as the DataFrame index.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Schema};
use arrow::record_batch::RecordBatch;

use super::atomic::{read_parquet, write_parquet};
use super::columns::{i64_array, i64_values, string_array, strings};
use super::info::TASKS_PATH;
use super::DatasetError;

/// The pandas metadata of a `DataFrame({"task_index": ...}, index=[tasks])`.
pub const PANDAS_METADATA: &str = r#"{"index_columns": ["__index_level_0__"], "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}], "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null}, {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}], "attributes": {}, "creator": {"library": "pyarrow", "version": "17.0.0"}, "pandas_version": "2.2.2"}"#;

/// Write the task table (row k = task_index k) atomically.
pub fn write_tasks(root: &Path, tasks: &[String]) -> Result<(), DatasetError> {
    let schema = Arc::new(
        Schema::new(vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("__index_level_0__", DataType::Utf8, true),
        ])
        .with_metadata(HashMap::from([(
            "pandas".to_string(),
            PANDAS_METADATA.to_string(),
        )])),
    );
    let path = root.join(TASKS_PATH);
    let batch = RecordBatch::try_new(
        schema,
        vec![
            i64_array((0..tasks.len() as i64).collect()),
            string_array(tasks.to_vec()),
        ],
    )
    .map_err(|e| DatasetError::invalid(&path, format!("cannot build task table: {e}")))?;
    write_parquet(
        &path,
        &batch,
        Some(vec![("pandas".into(), PANDAS_METADATA.into())]),
    )
}

/// The task table as LeRobot writes it (index column `__index_level_0__` or `task`, Utf8 or
/// LargeUtf8), returned in `task_index` order.
pub fn read_tasks(root: &Path) -> Result<Vec<String>, DatasetError> {
    let path = root.join(TASKS_PATH);
    if !path.exists() {
        return Err(DatasetError::invalid(
            &path,
            "missing (every v3.0 dataset has meta/tasks.parquet)",
        ));
    }
    let table = read_parquet(&path)?;
    let batch = table.concat(&path)?;
    let text_col = ["__index_level_0__", "task"]
        .into_iter()
        .find(|c| batch.column_by_name(c).is_some())
        .ok_or_else(|| {
            DatasetError::invalid(&path, "no task text column (`__index_level_0__` or `task`)")
        })?;
    let texts = strings(&batch, text_col, &path)?;
    let idx = i64_values(&batch, "task_index", &path)?;
    let mut out = vec![None; texts.len()];
    for (t, i) in texts.into_iter().zip(idx) {
        let slot = usize::try_from(i)
            .ok()
            .and_then(|i| out.get_mut(i))
            .ok_or_else(|| {
                DatasetError::invalid(&path, format!("task_index {i} is out of range"))
            })?;
        if slot.is_some() {
            return Err(DatasetError::invalid(
                &path,
                format!("task_index {i} appears twice"),
            ));
        }
        *slot = Some(t);
    }
    out.into_iter()
        .enumerate()
        .map(|(i, t)| {
            t.ok_or_else(|| DatasetError::invalid(&path, format!("task_index {i} is missing")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_round_trip_with_pandas_index_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let tasks = vec!["feed the patient".to_string(), "wipe the spill".to_string()];
        write_tasks(dir.path(), &tasks).unwrap();
        assert_eq!(read_tasks(dir.path()).unwrap(), tasks);
        let t = read_parquet(&dir.path().join(TASKS_PATH)).unwrap();
        let pandas = t.metadata("pandas").unwrap();
        let v: serde_json::Value = serde_json::from_str(&pandas).unwrap();
        assert_eq!(v["index_columns"][0], "__index_level_0__");
    }

    #[test]
    fn missing_tasks_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_tasks(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("meta/tasks.parquet") && e.contains("missing"),
            "{e}"
        );
    }
}
