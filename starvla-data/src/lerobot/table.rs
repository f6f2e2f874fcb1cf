//! Parquet files as plain columns: numeric scalars and fixed-width vectors (LeRobot's
//! `FixedSizeList<Float32>`, also `List`/`LargeList` of older writers), strings and string lists.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float16Type, Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, UInt8Type, UInt16Type, UInt32Type, UInt64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use starvla_core::{Error, Result};

/// One column, rows in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Numbers, `dim` per row (1 for scalars), row-major.
    Num { dim: usize, values: Vec<f64> },
    /// Strings (e.g. `task` of `tasks.parquet`).
    Str(Vec<String>),
    /// Lists of strings (e.g. `tasks` of the episodes parquet).
    StrList(Vec<Vec<String>>),
    /// Encoded files: LeRobot/HF `Image` columns (`struct<bytes, path>`) or plain binary.
    Bytes(Vec<Vec<u8>>),
    /// Something we do not read (images, nested stats); kept by name only.
    Other(String),
}

/// A whole parquet file read into columns.
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub num_rows: usize,
    pub columns: HashMap<String, Column>,
    /// Column names in file order.
    pub names: Vec<String>,
}

fn perr(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse { file: path.display().to_string(), message: message.into() }
}

impl Table {
    /// Reads every row group of `path`; `only` restricts the columns read (None: all).
    pub fn read(path: &Path, only: Option<&[&str]>) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| perr(path, format!("not a readable parquet file: {e}")))?;
        let builder = match only {
            Some(names) => {
                let schema = builder.parquet_schema();
                let roots: Vec<usize> =
                    (0..schema.root_schema().get_fields().len()).filter(|&i| names.contains(&schema.root_schema().get_fields()[i].name())).collect();
                let mask = parquet::arrow::ProjectionMask::roots(schema, roots);
                builder.with_projection(mask)
            }
            None => builder,
        };
        let reader = builder.with_batch_size(64 * 1024).build().map_err(|e| perr(path, format!("cannot read: {e}")))?;
        let mut table = Table::default();
        for batch in reader {
            let batch = batch.map_err(|e| perr(path, format!("corrupt data: {e}")))?;
            table.append(path, &batch)?;
        }
        Ok(table)
    }

    fn append(&mut self, path: &Path, batch: &RecordBatch) -> Result<()> {
        let schema = batch.schema();
        for (field, array) in schema.fields().iter().zip(batch.columns()) {
            let name = field.name().clone();
            let col = convert(array).map_err(|m| perr(path, format!("column `{name}`: {m}")))?;
            match self.columns.get_mut(&name) {
                None => {
                    self.names.push(name.clone());
                    self.columns.insert(name, col);
                }
                Some(existing) => match (existing, col) {
                    (Column::Num { dim, values }, Column::Num { dim: d2, values: v2 }) if *dim == d2 => values.extend(v2),
                    (Column::Str(a), Column::Str(b)) => a.extend(b),
                    (Column::StrList(a), Column::StrList(b)) => a.extend(b),
                    (Column::Bytes(a), Column::Bytes(b)) => a.extend(b),
                    (Column::Other(_), Column::Other(_)) => {}
                    _ => return Err(perr(path, format!("column `{name}` changes type between row groups"))),
                },
            }
        }
        self.num_rows += batch.num_rows();
        Ok(())
    }

    pub fn column(&self, name: &str, path: &Path) -> Result<&Column> {
        self.columns.get(name).ok_or_else(|| perr(path, format!("has no column `{name}` (columns: {})", self.names.join(", "))))
    }

    /// A numeric column as `(dim, values)`.
    pub fn num(&self, name: &str, path: &Path) -> Result<(usize, &[f64])> {
        match self.column(name, path)? {
            Column::Num { dim, values } => Ok((*dim, values)),
            _ => Err(perr(path, format!("column `{name}` is not numeric"))),
        }
    }

    /// A scalar integer column.
    pub fn ints(&self, name: &str, path: &Path) -> Result<Vec<i64>> {
        let (dim, v) = self.num(name, path)?;
        if dim != 1 {
            return Err(perr(path, format!("column `{name}` has {dim} values per row, expected 1")));
        }
        Ok(v.iter().map(|&x| x as i64).collect())
    }
}

fn num_values(a: &dyn Array) -> Result<Vec<f64>, String> {
    macro_rules! prim {
        ($t:ty) => {{
            let p = a.as_primitive::<$t>();
            if p.null_count() > 0 {
                return Err(format!("{} null values", p.null_count()));
            }
            Ok(p.values().iter().map(|&v| v as f64).collect())
        }};
    }
    match a.data_type() {
        DataType::Float32 => prim!(Float32Type),
        DataType::Float64 => prim!(Float64Type),
        DataType::Float16 => {
            let p = a.as_primitive::<Float16Type>();
            Ok(p.values().iter().map(|v| v.to_f64()).collect())
        }
        DataType::Int8 => prim!(Int8Type),
        DataType::Int16 => prim!(Int16Type),
        DataType::Int32 => prim!(Int32Type),
        DataType::Int64 => prim!(Int64Type),
        DataType::UInt8 => prim!(UInt8Type),
        DataType::UInt16 => prim!(UInt16Type),
        DataType::UInt32 => prim!(UInt32Type),
        DataType::UInt64 => prim!(UInt64Type),
        DataType::Boolean => {
            let b = a.as_boolean();
            Ok((0..b.len()).map(|i| b.value(i) as u8 as f64).collect())
        }
        t => Err(format!("unsupported element type {t}")),
    }
}

fn strings(a: &dyn Array) -> Option<Vec<String>> {
    match a.data_type() {
        DataType::Utf8 => Some(a.as_string::<i32>().iter().map(|s| s.unwrap_or("").to_string()).collect()),
        DataType::LargeUtf8 => Some(a.as_string::<i64>().iter().map(|s| s.unwrap_or("").to_string()).collect()),
        DataType::Utf8View => Some(a.as_string_view().iter().map(|s| s.unwrap_or("").to_string()).collect()),
        _ => None,
    }
}

/// Splits a list array into per-row child arrays.
fn list_rows(a: &ArrayRef) -> Option<Vec<ArrayRef>> {
    match a.data_type() {
        DataType::List(_) => Some(a.as_list::<i32>().iter().map(|r| r.unwrap_or_else(|| empty(a))).collect()),
        DataType::LargeList(_) => Some(a.as_list::<i64>().iter().map(|r| r.unwrap_or_else(|| empty(a))).collect()),
        DataType::FixedSizeList(_, _) => Some(a.as_fixed_size_list().iter().map(|r| r.unwrap_or_else(|| empty(a))).collect()),
        _ => None,
    }
}

fn empty(a: &ArrayRef) -> ArrayRef {
    a.slice(0, 0)
}

fn binaries(a: &dyn Array) -> Option<Vec<Vec<u8>>> {
    match a.data_type() {
        DataType::Binary => Some(a.as_binary::<i32>().iter().map(|b| b.unwrap_or_default().to_vec()).collect()),
        DataType::LargeBinary => Some(a.as_binary::<i64>().iter().map(|b| b.unwrap_or_default().to_vec()).collect()),
        DataType::BinaryView => Some(a.as_binary_view().iter().map(|b| b.unwrap_or_default().to_vec()).collect()),
        _ => None,
    }
}

fn convert(a: &ArrayRef) -> Result<Column, String> {
    if let Some(s) = strings(a) {
        return Ok(Column::Str(s));
    }
    if let Some(b) = binaries(a.as_ref()) {
        return Ok(Column::Bytes(b));
    }
    if let DataType::Struct(_) = a.data_type() {
        let st = a.as_struct();
        if let Some(b) = st.column_by_name("bytes").and_then(|c| binaries(c.as_ref())) {
            return Ok(Column::Bytes(b));
        }
        return Ok(Column::Other(a.data_type().to_string()));
    }
    match a.data_type() {
        DataType::FixedSizeList(child, size) if child.data_type().is_primitive() || child.data_type() == &DataType::Boolean => {
            let l = a.as_fixed_size_list();
            if l.null_count() > 0 {
                return Err(format!("{} null rows", l.null_count()));
            }
            let child = l.values().slice(l.offset() * *size as usize, l.len() * *size as usize);
            Ok(Column::Num { dim: *size as usize, values: num_values(child.as_ref())? })
        }
        DataType::List(_) | DataType::LargeList(_) | DataType::FixedSizeList(_, _) => {
            let rows = list_rows(a).unwrap();
            if let Some(first) = rows.first() {
                if strings(first.as_ref()).is_some() {
                    return Ok(Column::StrList(rows.iter().map(|r| strings(r.as_ref()).unwrap_or_default()).collect()));
                }
                if first.data_type().is_primitive() {
                    let dim = first.len();
                    let mut values = Vec::with_capacity(dim * rows.len());
                    for (i, r) in rows.iter().enumerate() {
                        if r.len() != dim {
                            return Err(format!("row {i} has {} values, row 0 has {dim}", r.len()));
                        }
                        values.extend(num_values(r.as_ref())?);
                    }
                    return Ok(Column::Num { dim, values });
                }
            } else {
                return Ok(Column::Num { dim: 0, values: vec![] });
            }
            Ok(Column::Other(a.data_type().to_string()))
        }
        t if t.is_primitive() || t == &DataType::Boolean => Ok(Column::Num { dim: 1, values: num_values(a.as_ref())? }),
        t => Ok(Column::Other(t.to_string())),
    }
}
