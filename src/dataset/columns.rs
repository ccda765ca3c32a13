//! Arrow column helpers: build the column types LeRobot writes and read them back tolerantly
//! (FixedSizeList or List, f32 or f64, Utf8 or LargeUtf8, any child-field name).

use std::path::Path;
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, BinaryArray, FixedSizeListArray, Float32Array, Float64Array,
    Float64Builder, Int64Array, ListArray, ListBuilder, StringArray, StructArray,
};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Field, Fields, Float64Type, Int64Type};
use arrow::record_batch::RecordBatch;

use super::DatasetError;

fn column<'a>(
    batch: &'a RecordBatch,
    name: &str,
    path: &Path,
) -> Result<&'a ArrayRef, DatasetError> {
    batch
        .column_by_name(name)
        .ok_or_else(|| DatasetError::invalid(path, format!("column `{name}` is missing")))
}

fn cast_to(
    array: &ArrayRef,
    to: &DataType,
    name: &str,
    path: &Path,
) -> Result<ArrayRef, DatasetError> {
    cast(array, to).map_err(|e| {
        DatasetError::invalid(
            path,
            format!(
                "column `{name}` has type {} (expected {to}): {e}",
                array.data_type()
            ),
        )
    })
}

/// Integer column (any integer type) as i64; nulls are an error.
pub fn i64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<i64>, DatasetError> {
    let a = cast_to(column(batch, name, path)?, &DataType::Int64, name, path)?;
    let a = a.as_primitive::<Int64Type>();
    if a.null_count() > 0 {
        return Err(DatasetError::invalid(
            path,
            format!("column `{name}` has null values"),
        ));
    }
    Ok(a.values().to_vec())
}

/// Float column (f32 or f64) as f64; nulls are an error.
pub fn f64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<f64>, DatasetError> {
    let a = cast_to(column(batch, name, path)?, &DataType::Float64, name, path)?;
    let a = a.as_primitive::<Float64Type>();
    if a.null_count() > 0 {
        return Err(DatasetError::invalid(
            path,
            format!("column `{name}` has null values"),
        ));
    }
    Ok(a.values().to_vec())
}

/// Vector column (FixedSizeList or List of any numeric type) as rows of f32.
pub fn f32_vectors(
    batch: &RecordBatch,
    name: &str,
    path: &Path,
) -> Result<Vec<Vec<f32>>, DatasetError> {
    let target = DataType::List(Arc::new(Field::new("item", DataType::Float32, true)));
    let a = cast_to(column(batch, name, path)?, &target, name, path)?;
    let list = a.as_list::<i32>();
    let values = list
        .values()
        .as_primitive::<arrow::datatypes::Float32Type>();
    let offsets = list.value_offsets();
    let mut rows = Vec::with_capacity(list.len());
    for i in 0..list.len() {
        if list.is_null(i) {
            return Err(DatasetError::invalid(
                path,
                format!("column `{name}` row {i} is null"),
            ));
        }
        let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
        rows.push(values.values()[s..e].to_vec());
    }
    Ok(rows)
}

/// Any (nested) numeric list column, each row flattened to f64 (stats columns).
pub fn f64_flattened(array: &ArrayRef) -> Option<Vec<Vec<f64>>> {
    let mut out = Vec::with_capacity(array.len());
    for i in 0..array.len() {
        if array.is_null(i) {
            return None;
        }
        let mut row = Vec::new();
        flatten_into(&array.slice(i, 1), &mut row)?;
        out.push(row);
    }
    Some(out)
}

fn flatten_into(array: &ArrayRef, out: &mut Vec<f64>) -> Option<()> {
    match array.data_type() {
        DataType::List(_) => {
            let l = array.as_list::<i32>();
            for i in 0..l.len() {
                flatten_into(&l.value(i), out)?;
            }
        }
        DataType::LargeList(_) => {
            let l = array.as_list::<i64>();
            for i in 0..l.len() {
                flatten_into(&l.value(i), out)?;
            }
        }
        DataType::FixedSizeList(_, _) => {
            let l = array.as_fixed_size_list();
            for i in 0..l.len() {
                flatten_into(&l.value(i), out)?;
            }
        }
        _ => {
            let a = cast(array, &DataType::Float64).ok()?;
            let a = a.as_primitive::<Float64Type>();
            out.extend(a.iter().map(|v| v.unwrap_or(f64::NAN)));
        }
    }
    Some(())
}

/// String column (Utf8 or LargeUtf8).
pub fn strings(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<String>, DatasetError> {
    let a = cast_to(column(batch, name, path)?, &DataType::Utf8, name, path)?;
    let a = a.as_string::<i32>();
    Ok((0..a.len()).map(|i| a.value(i).to_string()).collect())
}

/// List-of-strings column (episodes `tasks`).
pub fn string_lists(
    batch: &RecordBatch,
    name: &str,
    path: &Path,
) -> Result<Vec<Vec<String>>, DatasetError> {
    let target = DataType::List(Arc::new(Field::new("item", DataType::Utf8, true)));
    let a = cast_to(column(batch, name, path)?, &target, name, path)?;
    let l = a.as_list::<i32>();
    let mut out = Vec::with_capacity(l.len());
    for i in 0..l.len() {
        let v = l.value(i);
        let s = v.as_string::<i32>();
        out.push((0..s.len()).map(|j| s.value(j).to_string()).collect());
    }
    Ok(out)
}

/// Image column `struct<bytes: binary, path: string>`: the encoded bytes of every row.
pub fn image_bytes(
    batch: &RecordBatch,
    name: &str,
    path: &Path,
) -> Result<Vec<Vec<u8>>, DatasetError> {
    let a = column(batch, name, path)?;
    let st = a.as_struct_opt().ok_or_else(|| {
        DatasetError::invalid(
            path,
            format!(
                "image column `{name}` is {} (expected struct<bytes, path>)",
                a.data_type()
            ),
        )
    })?;
    let bytes = st.column_by_name("bytes").ok_or_else(|| {
        DatasetError::invalid(path, format!("image column `{name}` has no `bytes` field"))
    })?;
    let bytes = cast_to(bytes, &DataType::Binary, name, path)?;
    let b = bytes.as_binary::<i32>();
    let mut out = Vec::with_capacity(b.len());
    for i in 0..b.len() {
        if b.is_null(i) || st.is_null(i) {
            return Err(DatasetError::invalid(
                path,
                format!("image column `{name}` row {i} has no embedded bytes (external image files are not supported)"),
            ));
        }
        out.push(b.value(i).to_vec());
    }
    Ok(out)
}

// ---- builders ----

/// `fixed_size_list<item: float>[n]` from rows of exactly `n` values.
pub fn fixed_f32_list(rows: &[Vec<f32>], n: usize) -> ArrayRef {
    let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    let field = Arc::new(Field::new("item", DataType::Float32, true));
    Arc::new(FixedSizeListArray::new(
        field,
        n as i32,
        Arc::new(Float32Array::from(flat)),
        None,
    ))
}

pub fn i64_array(v: Vec<i64>) -> ArrayRef {
    Arc::new(Int64Array::from(v))
}

pub fn f64_array(v: Vec<f64>) -> ArrayRef {
    Arc::new(Float64Array::from(v))
}

pub fn f32_array(v: Vec<f32>) -> ArrayRef {
    Arc::new(Float32Array::from(v))
}

pub fn string_array(v: Vec<String>) -> ArrayRef {
    Arc::new(StringArray::from(v))
}

/// `list<double>` with one list per row.
pub fn f64_list(rows: &[Vec<f64>]) -> ArrayRef {
    Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(
        rows.iter()
            .map(|r| Some(r.iter().map(|v| Some(*v)).collect::<Vec<_>>())),
    ))
}

/// `list<int64>` with one list per row.
pub fn i64_list(rows: &[Vec<i64>]) -> ArrayRef {
    Arc::new(ListArray::from_iter_primitive::<Int64Type, _, _>(
        rows.iter()
            .map(|r| Some(r.iter().map(|v| Some(*v)).collect::<Vec<_>>())),
    ))
}

/// `list<list<list<double>>>` of shape C×1×1 per row (image statistics).
pub fn chw111_list(rows: &[Vec<f64>]) -> ArrayRef {
    let mut b = ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
    for row in rows {
        for v in row {
            b.values().values().values().append_value(*v);
            b.values().values().append(true);
            b.values().append(true);
        }
        b.append(true);
    }
    Arc::new(b.finish())
}

/// `list<string>` with one list per row.
pub fn string_list(rows: &[Vec<String>]) -> ArrayRef {
    let mut b = ListBuilder::new(arrow::array::StringBuilder::new());
    for row in rows {
        for s in row {
            b.values().append_value(s);
        }
        b.append(true);
    }
    Arc::new(b.finish())
}

/// Fields of an image column.
pub fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// `struct<bytes: binary, path: string>` column of encoded images.
pub fn image_struct(bytes: &[Vec<u8>], names: Vec<String>) -> ArrayRef {
    let b: BinaryArray = bytes.iter().map(|v| Some(v.as_slice())).collect();
    let p = StringArray::from(names);
    Arc::new(StructArray::new(
        image_fields(),
        vec![Arc::new(b) as ArrayRef, Arc::new(p) as ArrayRef],
        None,
    ))
}
