//! Reading a logged experiment: CSV or Parquet with the columns of `auv simulate`'s
//! `timeseries.csv` (`t`, η, v, then `tau1..tau6` or the thruster commands `u1..uK`).
//! Rows with a missing or non-finite value and gaps in time split the log into
//! segments (the filters restart in each), and each is a named warning; missing
//! columns and time that runs backwards are named errors.

use std::ops::Range;
use std::path::Path;

use sim::allocation::Allocation;
use sim::model::Model;
use sim::output::human;

use crate::IdentifyError;

/// The state columns, in order: time, η, v.
pub const STATE_COLUMNS: [&str; 13] = [
    "t", "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
];

/// Where the logged force comes from.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ForceSource {
    /// The body force `tau1..tau6`.
    Tau,
    /// Thruster commands `u1..uK`, mapped through the model's allocation `τ = T u`.
    Thrusters {
        /// `K`.
        count: usize,
    },
}

/// A log ready for identification: finite rows, time increasing, split at gaps.
#[derive(Clone, Debug)]
pub struct Log {
    /// The file, as given.
    pub path: String,
    /// Time stamps [s].
    pub t: Vec<f64>,
    /// `η = [x y z φ θ ψ]` per row.
    pub eta: Vec<[f64; 6]>,
    /// `v = [u v w p q r]` per row.
    pub nu: Vec<[f64; 6]>,
    /// The body force `τ` per row (from `tau1..tau6` or `T u`).
    pub force: Vec<[f64; 6]>,
    /// Which columns the force came from.
    pub force_source: ForceSource,
    /// Contiguous pieces (index ranges into the rows above).
    pub segments: Vec<Range<usize>>,
    /// Rows in the file.
    pub rows_in_file: usize,
    /// What was skipped or split, in words.
    pub warnings: Vec<String>,
}

/// Named columns as read from the file (NaN where a value is missing), and the file's
/// whole header (for the hints of a missing column).
struct Columns {
    names: Vec<String>,
    values: Vec<Vec<f64>>,
    header: Vec<String>,
}

impl Columns {
    fn get(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(&self.values[i])
    }
}

fn read_error(path: &str, message: impl Into<String>) -> IdentifyError {
    IdentifyError::Read {
        path: path.to_string(),
        message: message.into(),
    }
}

/// The columns of a CSV file named in `wanted` (the rest are not parsed).
fn read_csv(
    path: &str,
    wanted: &dyn Fn(&[String]) -> Vec<String>,
) -> Result<Columns, IdentifyError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| read_error(path, format!("cannot read: {e}")))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| read_error(path, format!("no header row: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    // only the wanted columns the file has are parsed; a missing one is reported by the
    // caller with the whole header
    let (names, index): (Vec<String>, Vec<usize>) = wanted(&header)
        .into_iter()
        .filter_map(|n| header.iter().position(|h| *h == n).map(|i| (n, i)))
        .unzip();
    let mut values = vec![Vec::new(); names.len()];
    let mut record = csv::ByteRecord::new();
    let mut row = 0;
    loop {
        match reader.read_byte_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(read_error(path, format!("row {}: {e}", row + 1))),
        }
        row += 1;
        for (c, &i) in index.iter().enumerate() {
            let field = match record.get(i) {
                None => "",
                Some(b) => std::str::from_utf8(b).unwrap_or("(not UTF-8)"),
            };
            let v = if field.is_empty() || field.eq_ignore_ascii_case("nan") {
                f64::NAN
            } else {
                field.parse::<f64>().map_err(|_| IdentifyError::BadRow {
                    path: path.to_string(),
                    row,
                    time: f64::NAN,
                    message: format!("column `{}`: `{field}` is not a number", names[c]),
                })?
            };
            values[c].push(v);
        }
    }
    Ok(Columns {
        names,
        values,
        header,
    })
}

/// The numeric columns of a Parquet file (doubles, floats or integers; nulls as NaN).
fn read_parquet(path: &str) -> Result<Columns, IdentifyError> {
    let bytes = std::fs::read(path).map_err(|e| read_error(path, format!("cannot read: {e}")))?;
    let table = sweep::Table::from_parquet(bytes)
        .map_err(|e| read_error(path, format!("not a readable Parquet file: {e}")))?;
    let mut names = Vec::new();
    let mut values = Vec::new();
    for name in table.column_names() {
        let v: Vec<f64> = match table.column(name) {
            Some(sweep::ColumnData::F64(v)) => v.iter().map(|x| x.unwrap_or(f64::NAN)).collect(),
            Some(sweep::ColumnData::I64(v)) => v
                .iter()
                .map(|x| x.map(|i| i as f64).unwrap_or(f64::NAN))
                .collect(),
            _ => continue,
        };
        names.push(name.to_string());
        values.push(v);
    }
    Ok(Columns {
        header: names.clone(),
        names,
        values,
    })
}

/// Other names people give the state columns.
const ALIASES: [(&str, &[&str]); 13] = [
    ("t", &["time", "timestamp", "time_s"]),
    ("x", &["north", "n"]),
    ("y", &["east", "e"]),
    ("z", &["down", "depth", "d"]),
    ("phi", &["roll"]),
    ("theta", &["pitch"]),
    ("psi", &["yaw", "heading"]),
    ("u", &["surge"]),
    ("v", &["sway"]),
    ("w", &["heave"]),
    ("p", &["roll_rate"]),
    ("q", &["pitch_rate"]),
    ("r", &["yaw_rate"]),
];

fn normalised(s: &str) -> String {
    let s = s.split(['[', '(']).next().unwrap_or(s);
    s.chars()
        .filter(|c| c.is_alphanumeric() || *c == '_')
        .collect::<String>()
        .trim_matches('_')
        .to_lowercase()
}

/// A column of `header` that is probably `wanted` under another name.
fn similar<'a>(wanted: &str, header: &'a [String]) -> Option<&'a str> {
    let aliases = ALIASES
        .iter()
        .find(|(n, _)| *n == wanted)
        .map(|(_, a)| *a)
        .unwrap_or(&[]);
    header
        .iter()
        .find(|h| {
            let n = normalised(h);
            n == wanted || aliases.contains(&n.as_str())
        })
        .map(String::as_str)
}

/// The force columns the model needs from a log with `header`.
fn force_columns(model: &Model, header: &[String]) -> (ForceSource, Vec<String>) {
    let has = |n: &str| header.iter().any(|h| h == n);
    if let Some(a) = &model.layout().actuators {
        let u: Vec<String> = (1..=a.count).map(|i| format!("u{i}")).collect();
        if u.iter().all(|n| has(n)) {
            return (ForceSource::Thrusters { count: a.count }, u);
        }
    }
    (
        ForceSource::Tau,
        (1..=6).map(|i| format!("tau{i}")).collect(),
    )
}

fn missing_error(
    path: &str,
    model: &Model,
    header: &[String],
    missing: Vec<String>,
) -> IdentifyError {
    let mut hints: Vec<String> = missing
        .iter()
        .filter_map(|m| similar(m, header).map(|h| format!("found `{h}`: rename it to `{m}`")))
        .collect();
    if missing.iter().any(|m| m.starts_with("tau")) {
        hints.push(match &model.layout().actuators {
            Some(a) => format!(
                "the force is `tau1..tau6` or the {} thruster commands `u1..u{}`",
                a.count, a.count
            ),
            None => "the force is `tau1..tau6` (the model has no thrusters)".to_string(),
        });
    }
    IdentifyError::MissingColumns {
        path: path.to_string(),
        missing: missing.iter().map(|m| format!("`{m}`")).collect(),
        hint: if hints.is_empty() {
            String::new()
        } else {
            format!(" ({})", hints.join("; "))
        },
    }
}

impl Log {
    /// Read `path` (Parquet when it ends in `.parquet` or starts with `PAR1`, else CSV)
    /// for `model`, splitting it where a row is unusable or the time jumps by more than
    /// `gap_factor` median intervals.
    pub fn read(path: &Path, model: &Model, gap_factor: f64) -> Result<Log, IdentifyError> {
        let p = path.display().to_string();
        let parquet = path.extension().is_some_and(|e| e == "parquet") || has_parquet_magic(path);
        let columns = if parquet {
            read_parquet(&p)?
        } else {
            read_csv(&p, &|header| {
                let (_, force) = force_columns(model, header);
                let mut all: Vec<String> = STATE_COLUMNS.iter().map(|s| s.to_string()).collect();
                all.extend(force);
                all
            })?
        };
        let header = &columns.header;
        let (source, force) = force_columns(model, header);
        let wanted: Vec<String> = STATE_COLUMNS
            .iter()
            .map(|s| s.to_string())
            .chain(force.iter().cloned())
            .collect();
        let missing: Vec<String> = wanted
            .iter()
            .filter(|n| columns.get(n).is_none())
            .cloned()
            .collect();
        if !missing.is_empty() {
            return Err(missing_error(&p, model, header, missing));
        }
        let data: Vec<&[f64]> = wanted
            .iter()
            .map(|n| columns.get(n).unwrap_or(&[]))
            .collect();
        Log::from_columns(p, model, &wanted, &data, source, gap_factor)
    }

    /// Assemble a log from equal-length columns in the order `t`, η, v, force.
    fn from_columns(
        path: String,
        model: &Model,
        names: &[String],
        data: &[&[f64]],
        source: ForceSource,
        gap_factor: f64,
    ) -> Result<Log, IdentifyError> {
        let rows = data[0].len();
        let allocation = match (&source, &model.layout().actuators) {
            (ForceSource::Thrusters { .. }, Some(a)) => Some(
                Allocation::new(a, &model.layout().file)
                    .map_err(|e| read_error(&path, e.to_string()))?,
            ),
            _ => None,
        };
        let mut log = Log {
            path,
            t: Vec::with_capacity(rows),
            eta: Vec::with_capacity(rows),
            nu: Vec::with_capacity(rows),
            force: Vec::with_capacity(rows),
            force_source: source,
            segments: Vec::new(),
            rows_in_file: rows,
            warnings: Vec::new(),
        };
        let mut skipped = Skipped::default();
        let mut row_of = Vec::with_capacity(rows);
        // the force columns of one row (reused: no allocation per row)
        let mut f = vec![0.0; data.len() - 13];
        for row in 0..rows {
            if let Some(c) = (0..data.len()).find(|&c| !data[c][row].is_finite()) {
                skipped.add(row, &names[c]);
                continue;
            }
            let t = data[0][row];
            if let Some(&last) = log.t.last()
                && t <= last
            {
                return Err(IdentifyError::BadRow {
                    path: log.path.clone(),
                    row: row + 1,
                    time: t,
                    message: format!(
                        "time does not increase (the row before has t = {}); sort the log or remove repeated rows",
                        human(last)
                    ),
                });
            }
            log.t.push(t);
            log.eta.push(std::array::from_fn(|i| data[1 + i][row]));
            log.nu.push(std::array::from_fn(|i| data[7 + i][row]));
            for (x, c) in f.iter_mut().zip(&data[13..]) {
                *x = c[row];
            }
            log.force.push(match &allocation {
                Some(a) => a.apply(&f),
                None => std::array::from_fn(|i| f[i]),
            });
            row_of.push(row);
        }
        skipped.warn(&mut log.warnings);
        log.split(&row_of, gap_factor);
        Ok(log)
    }

    /// Segments: break where rows were skipped or the time jumps.
    fn split(&mut self, row_of: &[usize], gap_factor: f64) {
        let n = self.t.len();
        let median = median_step(self.t.windows(2).map(|w| w[1] - w[0])).unwrap_or(0.0);
        let mut start = 0;
        for k in 1..=n {
            let cut = k == n
                || row_of[k] != row_of[k - 1] + 1
                || {
                    let dt = self.t[k] - self.t[k - 1];
                    let gap = dt > gap_factor * median;
                    if gap {
                        self.warnings.push(format!(
                        "gap of {} s at t = {} s (median interval {} s): the log is split there and the filters restart",
                        human(dt),
                        human(self.t[k - 1]),
                        human(median)
                    ));
                    }
                    gap
                };
            if cut {
                if k - start >= 3 {
                    self.segments.push(start..k);
                } else {
                    self.warnings.push(format!(
                        "{} row(s) from t = {} s stand alone between gaps and are not used",
                        k - start,
                        human(self.t[start])
                    ));
                }
                start = k;
            }
        }
    }

    /// Rows in use (in segments).
    pub fn rows_used(&self) -> usize {
        self.segments.iter().map(|s| s.len()).sum()
    }

    /// Median sampling interval [s].
    pub fn median_interval(&self) -> f64 {
        let steps = self
            .segments
            .iter()
            .flat_map(|s| self.t[s.clone()].windows(2).map(|w| w[1] - w[0]));
        median_step(steps).unwrap_or(f64::NAN)
    }

    /// Total time covered by the segments [s].
    pub fn duration(&self) -> f64 {
        self.segments
            .iter()
            .map(|s| self.t[s.end - 1] - self.t[s.start])
            .sum()
    }
}

/// The median of the time steps (`None` when there are none).
fn median_step(steps: impl Iterator<Item = f64>) -> Option<f64> {
    let mut dts: Vec<f64> = steps.collect();
    dts.sort_by(f64::total_cmp);
    dts.get(dts.len() / 2).copied()
}

/// Whether the file starts with Parquet's magic `PAR1` (only its first four bytes read).
fn has_parquet_magic(path: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0u8; 4];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .is_ok()
        && &magic == b"PAR1"
}

/// Rows skipped for a missing or non-finite value, as ranges for the warning.
#[derive(Default)]
struct Skipped {
    ranges: Vec<(usize, usize, String)>,
    count: usize,
}

impl Skipped {
    fn add(&mut self, row: usize, column: &str) {
        self.count += 1;
        match self.ranges.last_mut() {
            Some(r) if r.1 + 1 == row => r.1 = row,
            _ => self.ranges.push((row, row, column.to_string())),
        }
    }

    fn warn(&self, warnings: &mut Vec<String>) {
        if self.count == 0 {
            return;
        }
        let shown: Vec<String> = self
            .ranges
            .iter()
            .take(5)
            .map(|(a, b, c)| {
                if a == b {
                    format!("row {} (`{c}`)", a + 1)
                } else {
                    format!("rows {}–{} (first `{c}`)", a + 1, b + 1)
                }
            })
            .collect();
        let more = if self.ranges.len() > 5 {
            format!(" and {} more runs", self.ranges.len() - 5)
        } else {
            String::new()
        };
        warnings.push(format!(
            "{} row(s) with a missing or non-finite value are skipped: {}{more}; the log is split there and the filters restart",
            self.count,
            shown.join(", ")
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn header() -> String {
        let mut h: Vec<String> = STATE_COLUMNS.iter().map(|s| s.to_string()).collect();
        h.extend((1..=6).map(|i| format!("tau{i}")));
        h.join(",")
    }

    fn row(t: f64) -> String {
        let mut r = vec![format!("{t}")];
        r.extend((0..18).map(|i| format!("{}", 0.01 * i as f64)));
        r.join(",")
    }

    #[test]
    fn missing_and_misnamed_columns_are_named_with_a_hint() {
        let dir = tempfile::tempdir().unwrap();
        let remus = Model::compiled_by_name("remus").unwrap();
        let text = header().replace(",phi,", ",Roll,") + "\n" + &row(0.0) + "\n";
        let p = write(dir.path(), "a.csv", &text);
        let e = Log::read(&p, &remus, 3.0).unwrap_err().to_string();
        assert!(
            e.contains("missing column `phi`") && e.contains("found `Roll`: rename it to `phi`"),
            "{e}"
        );
        let text = header().replace(",tau6", "") + "\n";
        let p = write(dir.path(), "b.csv", &text);
        let e = Log::read(&p, &remus, 3.0).unwrap_err().to_string();
        assert!(
            e.contains("`tau6`") && e.contains("the model has no thrusters"),
            "{e}"
        );
    }

    #[test]
    fn time_running_backwards_is_an_error_naming_the_row() {
        let dir = tempfile::tempdir().unwrap();
        let remus = Model::compiled_by_name("remus").unwrap();
        let text = [header(), row(0.0), row(0.1), row(0.05)].join("\n");
        let p = write(dir.path(), "a.csv", &text);
        let e = Log::read(&p, &remus, 3.0).unwrap_err().to_string();
        assert!(
            e.contains("row 3 (t = 0.05)") && e.contains("does not increase"),
            "{e}"
        );
        let text = [header(), row(0.0), row(0.1).replace("0.1,", "abc,")].join("\n");
        let p = write(dir.path(), "b.csv", &text);
        let e = Log::read(&p, &remus, 3.0).unwrap_err().to_string();
        assert!(
            e.contains("row 2") && e.contains("`abc` is not a number"),
            "{e}"
        );
    }

    #[test]
    fn nan_rows_and_gaps_split_the_log_with_warnings() {
        let dir = tempfile::tempdir().unwrap();
        let remus = Model::compiled_by_name("remus").unwrap();
        let mut rows = vec![header()];
        for k in 0..10 {
            rows.push(row(0.1 * k as f64));
        }
        rows[5] = rows[5].replacen(",0.01,", ",,", 1);
        for k in 0..10 {
            rows.push(row(5.0 + 0.1 * k as f64));
        }
        let p = write(dir.path(), "a.csv", &rows.join("\n"));
        let log = Log::read(&p, &remus, 3.0).unwrap();
        assert_eq!(log.rows_in_file, 20);
        assert_eq!(log.t.len(), 19);
        assert_eq!(log.segments, vec![0..4, 4..9, 9..19]);
        assert!(
            log.warnings[0].contains("row 5 (`y`)"),
            "{:?}",
            log.warnings
        );
        assert!(
            log.warnings[1].contains("gap of 4.1 s at t = 0.9 s"),
            "{:?}",
            log.warnings
        );
    }

    #[test]
    fn thruster_commands_are_mapped_through_the_allocation() {
        let dir = tempfile::tempdir().unwrap();
        let rov = Model::compiled_by_name("bluerov2").unwrap();
        let a = rov.layout().actuators.clone().unwrap();
        let mut h: Vec<String> = STATE_COLUMNS.iter().map(|s| s.to_string()).collect();
        h.extend((1..=a.count).map(|i| format!("u{i}")));
        let u: Vec<f64> = (0..a.count).map(|i| 1.0 + i as f64).collect();
        let mut r = vec!["0".to_string(); 13];
        r.extend(u.iter().map(|x| format!("{x}")));
        let mut r2 = r.clone();
        r2[0] = "0.1".into();
        let mut r3 = r.clone();
        r3[0] = "0.2".into();
        let text = [h.join(","), r.join(","), r2.join(","), r3.join(",")].join("\n");
        let p = write(dir.path(), "a.csv", &text);
        let log = Log::read(&p, &rov, 3.0).unwrap();
        assert_eq!(log.force_source, ForceSource::Thrusters { count: a.count });
        for i in 0..6 {
            let want: f64 = (0..a.count)
                .map(|k| a.configuration[i * a.count + k] * u[k])
                .sum();
            assert!((log.force[0][i] - want).abs() < 1e-12);
        }
    }
}
