//! A small column table and its Parquet form: what a sweep shard writes, what merge
//! reads back and concatenates. Columns are 64-bit integers, doubles, booleans and
//! UTF-8 strings, each required or optional (null where a metric does not apply); one
//! row group (or, from a [`TableWriter`], one per chunk of rows), no compression (readable by pandas, polars and DuckDB without codecs).
//! Written through the `parquet` crate's column writers, so the bytes depend only on
//! the values.

use std::sync::Arc;

use parquet::basic::{ConvertedType, Repetition, Type as PhysicalType};
use parquet::column::reader::ColumnReader;
use parquet::column::writer::ColumnWriter;
use parquet::data_type::ByteArray;
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

/// One column's values.
#[derive(Clone, Debug, PartialEq)]
pub enum ColumnData {
    /// 64-bit integers (null allowed).
    I64(Vec<Option<i64>>),
    /// Doubles (null allowed; NaN is a value, not a null).
    F64(Vec<Option<f64>>),
    /// Booleans.
    Bool(Vec<bool>),
    /// Strings.
    Str(Vec<String>),
}

impl ColumnData {
    fn len(&self) -> usize {
        match self {
            ColumnData::I64(v) => v.len(),
            ColumnData::F64(v) => v.len(),
            ColumnData::Bool(v) => v.len(),
            ColumnData::Str(v) => v.len(),
        }
    }

    fn empty_like(&self) -> ColumnData {
        match self {
            ColumnData::I64(_) => ColumnData::I64(Vec::new()),
            ColumnData::F64(_) => ColumnData::F64(Vec::new()),
            ColumnData::Bool(_) => ColumnData::Bool(Vec::new()),
            ColumnData::Str(_) => ColumnData::Str(Vec::new()),
        }
    }

    /// Push row `row` of `other`, a column of the same type (from [`ColumnData::empty_like`]).
    fn push_from(&mut self, other: &ColumnData, row: usize) {
        match (self, other) {
            (ColumnData::I64(a), ColumnData::I64(b)) => a.push(b[row]),
            (ColumnData::F64(a), ColumnData::F64(b)) => a.push(b[row]),
            (ColumnData::Bool(a), ColumnData::Bool(b)) => a.push(b[row]),
            (ColumnData::Str(a), ColumnData::Str(b)) => a.push(b[row].clone()),
            _ => unreachable!("a column is selected into an empty column of its own type"),
        }
    }

    /// Move `other`'s values onto the end (`false`, nothing moved, when the types differ).
    fn append(&mut self, other: ColumnData) -> bool {
        match (self, other) {
            (ColumnData::I64(a), ColumnData::I64(mut b)) => a.append(&mut b),
            (ColumnData::F64(a), ColumnData::F64(mut b)) => a.append(&mut b),
            (ColumnData::Bool(a), ColumnData::Bool(mut b)) => a.append(&mut b),
            (ColumnData::Str(a), ColumnData::Str(mut b)) => a.append(&mut b),
            _ => return false,
        }
        true
    }

    fn nullable(&self) -> bool {
        matches!(self, ColumnData::I64(_) | ColumnData::F64(_))
    }
}

/// Named columns of equal length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    /// `(name, values)` in order.
    pub columns: Vec<(String, ColumnData)>,
}

/// Why a table could not be written or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct TableError(pub String);

fn perr(e: parquet::errors::ParquetError) -> TableError {
    TableError(e.to_string())
}

impl Table {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.len())
    }

    /// A column by name.
    pub fn column(&self, name: &str) -> Option<&ColumnData> {
        self.columns.iter().find(|(n, _)| n == name).map(|(_, c)| c)
    }

    /// A double column as values (nulls as `None`).
    pub fn f64s(&self, name: &str) -> Option<&[Option<f64>]> {
        match self.column(name)? {
            ColumnData::F64(v) => Some(v),
            _ => None,
        }
    }

    /// An integer column.
    pub fn i64s(&self, name: &str) -> Option<&[Option<i64>]> {
        match self.column(name)? {
            ColumnData::I64(v) => Some(v),
            _ => None,
        }
    }

    /// A string column.
    pub fn strs(&self, name: &str) -> Option<&[String]> {
        match self.column(name)? {
            ColumnData::Str(v) => Some(v),
            _ => None,
        }
    }

    /// The rows `order` of this table, in that order.
    pub fn select(&self, order: &[usize]) -> Table {
        let columns = self
            .columns
            .iter()
            .map(|(n, c)| {
                let mut out = c.empty_like();
                for &r in order {
                    out.push_from(c, r);
                }
                (n.clone(), out)
            })
            .collect();
        Table { columns }
    }

    /// All rows of `parts` in order, moved rather than copied; `None` when their columns
    /// differ.
    pub fn concat(parts: Vec<Table>) -> Option<Table> {
        let mut parts = parts.into_iter();
        let mut all = parts.next()?;
        for p in parts {
            if !p.column_names().eq(all.column_names()) {
                return None;
            }
            for ((_, out), (_, c)) in all.columns.iter_mut().zip(p.columns) {
                if !out.append(c) {
                    return None;
                }
            }
        }
        Some(all)
    }

    fn schema(&self) -> Result<Type, TableError> {
        let fields = self
            .columns
            .iter()
            .map(|(name, c)| {
                let (physical, converted) = match c {
                    ColumnData::I64(_) => (PhysicalType::INT64, ConvertedType::NONE),
                    ColumnData::F64(_) => (PhysicalType::DOUBLE, ConvertedType::NONE),
                    ColumnData::Bool(_) => (PhysicalType::BOOLEAN, ConvertedType::NONE),
                    ColumnData::Str(_) => (PhysicalType::BYTE_ARRAY, ConvertedType::UTF8),
                };
                let rep = if c.nullable() {
                    Repetition::OPTIONAL
                } else {
                    Repetition::REQUIRED
                };
                Type::primitive_type_builder(name, physical)
                    .with_repetition(rep)
                    .with_converted_type(converted)
                    .build()
                    .map(Arc::new)
                    .map_err(perr)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Type::group_type_builder("sweep")
            .with_fields(fields)
            .build()
            .map_err(perr)
    }

    /// The table as Parquet bytes, one row group (`created_by` is this tool, so the bytes
    /// do not depend on the parquet crate's version string).
    pub fn to_parquet(&self) -> Result<Vec<u8>, TableError> {
        let mut buf = Vec::new();
        let mut w = TableWriter::new(&mut buf, self)?;
        w.write(self)?;
        w.finish()?;
        Ok(buf)
    }

    /// The column names, in order.
    pub fn column_names(&self) -> impl Iterator<Item = &str> {
        self.columns.iter().map(|(n, _)| n.as_str())
    }

    /// Read a table written by [`Table::to_parquet`] (any number of row groups), or any
    /// Parquet file of 64-bit integer, float, double, boolean and string columns
    /// (uncompressed or Snappy; floats are read as doubles).
    pub fn from_parquet(bytes: Vec<u8>) -> Result<Table, TableError> {
        let reader = SerializedFileReader::new(bytes::Bytes::from(bytes)).map_err(perr)?;
        let schema = reader.metadata().file_metadata().schema_descr_ptr();
        let mut parts = Vec::new();
        for g in 0..reader.num_row_groups() {
            let rg = reader.get_row_group(g).map_err(perr)?;
            let n = rg.metadata().num_rows() as usize;
            let mut columns = Vec::new();
            for j in 0..schema.num_columns() {
                let d = schema.column(j);
                let optional = d.max_def_level() > 0;
                let data = read_column(rg.get_column_reader(j).map_err(perr)?, n, optional)?;
                columns.push((d.name().to_string(), data));
            }
            parts.push(Table { columns });
        }
        if parts.is_empty() {
            return Ok(Table::default());
        }
        Table::concat(parts).ok_or_else(|| TableError("row groups disagree".into()))
    }
}

/// A Parquet file written a row group at a time, each group a [`Table`] with the columns
/// of the first: a long sweep shard's rows need not all be held to be written.
pub struct TableWriter<W: std::io::Write + Send> {
    w: SerializedFileWriter<W>,
    names: Vec<String>,
}

impl<W: std::io::Write + Send> TableWriter<W> {
    /// A writer into `sink` for tables with the columns (names and types) of `like`.
    pub fn new(sink: W, like: &Table) -> Result<TableWriter<W>, TableError> {
        let props = WriterProperties::builder()
            .set_created_by(format!("auv {}", env!("CARGO_PKG_VERSION")))
            .build();
        let w = SerializedFileWriter::new(sink, Arc::new(like.schema()?), Arc::new(props))
            .map_err(perr)?;
        let names = like.column_names().map(str::to_string).collect();
        Ok(TableWriter { w, names })
    }

    /// Append `t` as one row group.
    pub fn write(&mut self, t: &Table) -> Result<(), TableError> {
        if !t.column_names().eq(self.names.iter().map(String::as_str)) {
            return Err(TableError("a row group with other columns".into()));
        }
        let mut rg = self.w.next_row_group().map_err(perr)?;
        for (_, c) in &t.columns {
            let mut col = rg
                .next_column()
                .map_err(perr)?
                .ok_or_else(|| TableError("schema and columns disagree".into()))?;
            write_column(col.untyped(), c).map_err(perr)?;
            col.close().map_err(perr)?;
        }
        rg.close().map_err(perr)?;
        Ok(())
    }

    /// Write the footer.
    pub fn finish(self) -> Result<(), TableError> {
        self.w.close().map_err(perr)?;
        Ok(())
    }
}

fn levels<T: Copy + Default>(v: &[Option<T>]) -> (Vec<T>, Vec<i16>) {
    let values = v.iter().filter_map(|x| *x).collect();
    let def = v.iter().map(|x| i16::from(x.is_some())).collect();
    (values, def)
}

fn write_column(w: &mut ColumnWriter<'_>, c: &ColumnData) -> parquet::errors::Result<()> {
    match (w, c) {
        (ColumnWriter::Int64ColumnWriter(w), ColumnData::I64(v)) => {
            let (values, def) = levels(v);
            w.write_batch(&values, Some(&def), None)?;
        }
        (ColumnWriter::DoubleColumnWriter(w), ColumnData::F64(v)) => {
            let (values, def) = levels(v);
            w.write_batch(&values, Some(&def), None)?;
        }
        (ColumnWriter::BoolColumnWriter(w), ColumnData::Bool(v)) => {
            w.write_batch(v, None, None)?;
        }
        (ColumnWriter::ByteArrayColumnWriter(w), ColumnData::Str(v)) => {
            let values: Vec<ByteArray> = v.iter().map(|s| ByteArray::from(s.as_str())).collect();
            w.write_batch(&values, None, None)?;
        }
        _ => {
            return Err(parquet::errors::ParquetError::General(
                "column type does not match the schema".into(),
            ));
        }
    }
    Ok(())
}

fn with_nulls<T: Copy>(values: Vec<T>, def: &[i16], optional: bool) -> Vec<Option<T>> {
    if !optional {
        return values.into_iter().map(Some).collect();
    }
    let mut it = values.into_iter();
    def.iter()
        .map(|d| if *d > 0 { it.next() } else { None })
        .collect()
}

fn read_column(r: ColumnReader, n: usize, optional: bool) -> Result<ColumnData, TableError> {
    let mut def = Vec::new();
    let defs = if optional { Some(&mut def) } else { None };
    Ok(match r {
        ColumnReader::Int64ColumnReader(mut r) => {
            let mut v = Vec::new();
            r.read_records(n, defs, None, &mut v).map_err(perr)?;
            ColumnData::I64(with_nulls(v, &def, optional))
        }
        ColumnReader::DoubleColumnReader(mut r) => {
            let mut v = Vec::new();
            r.read_records(n, defs, None, &mut v).map_err(perr)?;
            ColumnData::F64(with_nulls(v, &def, optional))
        }
        ColumnReader::FloatColumnReader(mut r) => {
            let mut v = Vec::new();
            r.read_records(n, defs, None, &mut v).map_err(perr)?;
            let v: Vec<f64> = v.into_iter().map(f64::from).collect();
            ColumnData::F64(with_nulls(v, &def, optional))
        }
        ColumnReader::BoolColumnReader(mut r) => {
            let mut v = Vec::new();
            r.read_records(n, defs, None, &mut v).map_err(perr)?;
            ColumnData::Bool(v)
        }
        ColumnReader::ByteArrayColumnReader(mut r) => {
            let mut v: Vec<ByteArray> = Vec::new();
            r.read_records(n, defs, None, &mut v).map_err(perr)?;
            ColumnData::Str(
                v.iter()
                    .map(|b| String::from_utf8_lossy(b.data()).into_owned())
                    .collect(),
            )
        }
        _ => return Err(TableError("unsupported column type".into())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Table {
        Table {
            columns: vec![
                (
                    "sample".into(),
                    ColumnData::I64(vec![Some(0), Some(3), Some(6)]),
                ),
                (
                    "plant.m11".into(),
                    ColumnData::F64(vec![Some(0.5), None, Some(f64::NAN)]),
                ),
                (
                    "left_region".into(),
                    ColumnData::Bool(vec![false, true, false]),
                ),
                (
                    "status".into(),
                    ColumnData::Str(vec!["ok".into(), "diverged".into(), "ok".into()]),
                ),
            ],
        }
    }

    #[test]
    fn parquet_round_trips_values_and_nulls() {
        let t = sample();
        let bytes = t.to_parquet().unwrap();
        assert_eq!(&bytes[..4], b"PAR1");
        let back = Table::from_parquet(bytes.clone()).unwrap();
        assert_eq!(back.rows(), 3);
        assert_eq!(back.i64s("sample").unwrap(), t.i64s("sample").unwrap());
        let m = back.f64s("plant.m11").unwrap();
        assert_eq!((m[0], m[1]), (Some(0.5), None));
        assert!(m[2].unwrap().is_nan());
        assert_eq!(back.strs("status").unwrap(), t.strs("status").unwrap());
        assert_eq!(back.column("left_region"), t.column("left_region"));
        // same values, same bytes
        assert_eq!(sample().to_parquet().unwrap(), bytes);
    }

    #[test]
    fn concat_and_select_keep_rows_in_order() {
        let t = sample();
        let both = Table::concat(vec![t.clone(), t.clone()]).unwrap();
        assert_eq!(both.rows(), 6);
        let picked = both.select(&[4, 0]);
        assert_eq!(picked.i64s("sample").unwrap(), &[Some(3), Some(0)]);
        // each half is the part it came from (compared as Parquet bytes: the sample
        // table holds a NaN)
        for half in [[0, 1, 2], [3, 4, 5]] {
            assert_eq!(
                both.select(&half).to_parquet().unwrap(),
                t.to_parquet().unwrap()
            );
        }
        let mut other = t.clone();
        other.columns.pop();
        assert!(Table::concat(vec![t.clone(), other]).is_none());
        // a column of another type is refused too
        let mut retyped = t.clone();
        retyped.columns[0].1 = ColumnData::F64(vec![Some(0.0); 3]);
        assert!(Table::concat(vec![t, retyped]).is_none());
    }
}
