//! A small column table and its Parquet form: what a sweep shard writes, what merge
//! reads back a row group at a time and merges, what the report reads a column at a time. Columns are 64-bit integers, doubles, booleans and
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

    /// Whether `other` has the same column names and types, in order.
    pub fn same_columns(&self, other: &Table) -> bool {
        self.columns.len() == other.columns.len()
            && self
                .columns
                .iter()
                .zip(&other.columns)
                .all(|((a, x), (b, y))| {
                    a == b && std::mem::discriminant(x) == std::mem::discriminant(y)
                })
    }

    /// Append row `row` of `from`, a table with the same columns (see
    /// [`Table::same_columns`]).
    pub fn push_row(&mut self, from: &Table, row: usize) {
        for ((_, out), (_, c)) in self.columns.iter_mut().zip(&from.columns) {
            out.push_from(c, row);
        }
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
        let parts = (0..reader.num_row_groups())
            .map(|g| read_group(&reader, g, None))
            .collect::<Result<Vec<_>, _>>()?;
        if parts.is_empty() {
            return Ok(Table::default());
        }
        Table::concat(parts).ok_or_else(|| TableError("row groups disagree".into()))
    }
}

/// Row group `g` of `reader`: every column, or only column `only`.
fn read_group<R: parquet::file::reader::ChunkReader + 'static>(
    reader: &SerializedFileReader<R>,
    g: usize,
    only: Option<usize>,
) -> Result<Table, TableError> {
    let schema = reader.metadata().file_metadata().schema_descr_ptr();
    let rg = reader.get_row_group(g).map_err(perr)?;
    let n = rg.metadata().num_rows() as usize;
    let mut columns = Vec::new();
    for j in (0..schema.num_columns()).filter(|j| only.is_none_or(|k| k == *j)) {
        let d = schema.column(j);
        let optional = d.max_def_level() > 0;
        let data = read_column(rg.get_column_reader(j).map_err(perr)?, n, optional)?;
        columns.push((d.name().to_string(), data));
    }
    Ok(Table { columns })
}

/// Columns read by name, whole: a [`Table`] in memory, or a [`ParquetFile`] read one
/// column at a time (what the sweep report reads, so that it never holds every column).
pub trait Columns {
    /// Number of rows.
    fn rows(&self) -> usize;
    /// The column names, in order.
    fn names(&self) -> Vec<String>;
    /// The column `name` (`None` when there is none).
    fn read(&self, name: &str) -> Result<Option<ColumnData>, TableError>;

    /// A double or integer column as doubles (nulls as `None`).
    fn numbers(&self, name: &str) -> Result<Option<Vec<Option<f64>>>, TableError> {
        Ok(match self.read(name)? {
            Some(ColumnData::F64(v)) => Some(v),
            Some(ColumnData::I64(v)) => Some(v.iter().map(|x| x.map(|i| i as f64)).collect()),
            _ => None,
        })
    }
    /// An integer column (empty when there is none).
    fn integers(&self, name: &str) -> Result<Vec<Option<i64>>, TableError> {
        Ok(match self.read(name)? {
            Some(ColumnData::I64(v)) => v,
            _ => Vec::new(),
        })
    }
    /// A string column (empty when there is none).
    fn strings(&self, name: &str) -> Result<Vec<String>, TableError> {
        Ok(match self.read(name)? {
            Some(ColumnData::Str(v)) => v,
            _ => Vec::new(),
        })
    }
}

impl Columns for Table {
    fn rows(&self) -> usize {
        Table::rows(self)
    }
    fn names(&self) -> Vec<String> {
        self.column_names().map(str::to_string).collect()
    }
    fn read(&self, name: &str) -> Result<Option<ColumnData>, TableError> {
        Ok(self.column(name).cloned())
    }
}

/// A Parquet file on disk, read a row group or a column at a time, never whole.
pub struct ParquetFile {
    reader: SerializedFileReader<std::fs::File>,
    names: Vec<String>,
}

impl ParquetFile {
    /// Open `path`.
    pub fn open(path: &std::path::Path) -> Result<ParquetFile, TableError> {
        let file = std::fs::File::open(path)
            .map_err(|e| TableError(format!("{}: {e}", path.display())))?;
        let reader = SerializedFileReader::new(file).map_err(perr)?;
        let schema = reader.metadata().file_metadata().schema_descr_ptr();
        let names = (0..schema.num_columns())
            .map(|j| schema.column(j).name().to_string())
            .collect();
        Ok(ParquetFile { reader, names })
    }

    /// Number of row groups.
    pub fn groups(&self) -> usize {
        self.reader.num_row_groups()
    }

    /// Row group `g`, every column.
    pub fn group(&self, g: usize) -> Result<Table, TableError> {
        read_group(&self.reader, g, None)
    }
}

impl Columns for ParquetFile {
    fn rows(&self) -> usize {
        let m = self.reader.metadata();
        (0..m.num_row_groups())
            .map(|g| m.row_group(g).num_rows() as usize)
            .sum()
    }
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn read(&self, name: &str) -> Result<Option<ColumnData>, TableError> {
        let Some(j) = self.names.iter().position(|n| n == name) else {
            return Ok(None);
        };
        let mut out: Option<ColumnData> = None;
        for g in 0..self.groups() {
            let mut t = read_group(&self.reader, g, Some(j))?;
            let (_, c) = t.columns.pop().expect("one column read");
            match &mut out {
                None => out = Some(c),
                Some(o) => {
                    if !o.append(c) {
                        return Err(TableError(format!("column {name}: row groups disagree")));
                    }
                }
            }
        }
        Ok(out)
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
    fn a_file_read_by_groups_and_by_columns_is_the_table_written() {
        let t = sample();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let mut buf = Vec::new();
        let mut w = TableWriter::new(&mut buf, &t).unwrap();
        for rows in [[0, 1], [2, 0]] {
            w.write(&t.select(&rows)).unwrap();
        }
        w.finish().unwrap();
        std::fs::write(&path, buf).unwrap();
        let f = ParquetFile::open(&path).unwrap();
        assert_eq!((f.groups(), Columns::rows(&f)), (2, 4));
        assert_eq!(f.names(), Columns::names(&t));
        let all = t.select(&[0, 1, 2, 0]);
        for name in f.names() {
            let (got, want) = (f.read(&name).unwrap(), all.column(&name).cloned());
            // NaN-aware: compared as debug text
            assert_eq!(format!("{got:?}"), format!("{want:?}"), "{name}");
        }
        assert_eq!(f.read("no such").unwrap(), None);
        assert_eq!(
            f.integers("sample").unwrap(),
            vec![Some(0), Some(3), Some(6), Some(0)]
        );
        assert_eq!(f.numbers("sample").unwrap().unwrap()[1], Some(3.0));
        assert_eq!(
            f.group(1).unwrap().i64s("sample").unwrap(),
            &[Some(6), Some(0)]
        );
        assert!(f.group(0).unwrap().same_columns(&t));
        let mut retyped = t.clone();
        retyped.columns[0].1 = ColumnData::F64(vec![Some(0.0); 3]);
        assert!(!retyped.same_columns(&t));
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
