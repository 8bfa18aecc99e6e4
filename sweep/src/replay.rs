//! A replayed sample against the sweep: the replay's metrics row compared, bit for bit,
//! with the row of the same sample in the merged table or in the shard part that holds it.

use std::fmt;
use std::path::{Path, PathBuf};

use super::{SweepError, Table, io_err};

/// How a replayed row compares with the sweep's row of the same sample.
#[derive(Clone, Debug, PartialEq)]
pub enum ReplayComparison {
    /// No part of the sweep holds the sample yet.
    NothingToCompare,
    /// Every column is identical (NaN-aware, bit for bit).
    Identical {
        /// The table compared with.
        table: PathBuf,
        /// The sample.
        sample: usize,
    },
    /// These columns differ.
    Differs {
        /// The table compared with.
        table: PathBuf,
        /// The columns that differ.
        columns: Vec<String>,
    },
}

impl fmt::Display for ReplayComparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayComparison::NothingToCompare => {
                write!(
                    f,
                    "no part of the sweep holds this sample yet: nothing to compare"
                )
            }
            ReplayComparison::Identical { table, sample } => {
                write!(
                    f,
                    "metrics identical to row {sample} of {}",
                    table.display()
                )
            }
            ReplayComparison::Differs { table, columns } => {
                write!(
                    f,
                    "DIFFERS from {} in {}",
                    table.display(),
                    columns.join(", ")
                )
            }
        }
    }
}

/// The table in `dir` that holds `sample`: the merged `sweep.parquet`, else a part.
fn table_with(dir: &Path, sample: usize) -> Result<Option<PathBuf>, SweepError> {
    let merged = dir.join("sweep.parquet");
    if merged.is_file() {
        return Ok(Some(merged));
    }
    Ok(std::fs::read_dir(dir)
        .map_err(|e| io_err(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
        .find(|p| {
            std::fs::read(p)
                .ok()
                .and_then(|b| Table::from_parquet(b).ok())
                .is_some_and(|t| {
                    t.i64s("sample")
                        .is_some_and(|s| s.contains(&Some(sample as i64)))
                })
        }))
}

/// Compare `row` (a one-row table of the replayed `sample`) with the sweep in `dir`.
pub fn compare_with_sweep(
    dir: &Path,
    row: &Table,
    sample: usize,
) -> Result<ReplayComparison, SweepError> {
    let Some(path) = table_with(dir, sample)? else {
        return Ok(ReplayComparison::NothingToCompare);
    };
    let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
    let table = Table::from_parquet(bytes).map_err(|e| io_err(&path, e))?;
    let r = table
        .i64s("sample")
        .and_then(|s| s.iter().position(|x| *x == Some(sample as i64)))
        .ok_or_else(|| io_err(&path, format!("sample {sample} is not in the table")))?;
    let theirs = table.select(&[r]);
    // NaN-aware, bit-for-bit: the debug text of each column
    let differs =
        |x: &super::ColumnData, y: &super::ColumnData| format!("{x:?}") != format!("{y:?}");
    let same_layout = theirs.columns.len() == row.columns.len()
        && theirs
            .columns
            .iter()
            .zip(&row.columns)
            .all(|((a, _), (b, _))| a == b);
    let columns: Vec<String> = theirs
        .columns
        .iter()
        .zip(&row.columns)
        .filter(|((_, x), (_, y))| differs(x, y))
        .map(|((a, _), _)| a.clone())
        .collect();
    Ok(if same_layout && columns.is_empty() {
        ReplayComparison::Identical {
            table: path,
            sample,
        }
    } else {
        ReplayComparison::Differs {
            table: path,
            columns,
        }
    })
}
