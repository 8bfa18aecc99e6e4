//! Sweeps of an actuated vehicle's closed loop under a controller file (docs/sweep.md,
//! "Actuated vehicles"): a plan names an actuated base scenario (the REMUS 100's depth
//! step, heading step or survey, or a file), fields set on every sample, and scalar fields
//! of the scenario that vary (`parameters.V_c`, `initial.eta[2]`, `references.z_ref`, …),
//! each uniform on a range or normal about the base value. Every sample is simulated
//! whole on a rayon pool; its row holds the drawn values, a status and the run's tracking
//! and actuator metrics. A sample's draws depend only on `(seed, k)`, so the table is the
//! same bytes whatever the thread count.

use std::fmt::Write as _;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};
use rayon::prelude::*;
use serde::Deserialize;
use sim::actuated::closed_loop::{ActuatedScenario, ActuatedSummary, simulate};
use toml::{Table as TomlTable, Value};

use crate::table::{ColumnData, Table};
use crate::{Manifest, Shard, SweepError, stats};

/// `[[vary]]` as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVary {
    field: String,
    distribution: String,
    #[serde(default)]
    range: Option<[f64; 2]>,
    #[serde(default)]
    std: Option<f64>,
}

/// A plan as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    name: String,
    base: String,
    samples: usize,
    seed: u64,
    #[serde(default)]
    scenario: TomlTable,
    #[serde(default)]
    vary: Vec<RawVary>,
}

/// How one field varies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Draw {
    /// Uniform on `[lo, hi]`.
    Uniform(f64, f64),
    /// Normal about the base value with this standard deviation.
    Normal(f64),
}

/// One varied field.
#[derive(Clone, Debug, PartialEq)]
pub struct Varied {
    /// Dotted path into the scenario (`parameters.V_c`, `initial.eta[2]`).
    pub field: String,
    /// The base scenario's value.
    pub base: f64,
    /// Its distribution.
    pub draw: Draw,
}

/// A checked sweep plan of an actuated closed loop.
#[derive(Clone, Debug)]
pub struct ActuatedPlan {
    /// Plan name.
    pub name: String,
    /// The plan file.
    pub file: String,
    /// Samples.
    pub samples: usize,
    /// Seed of every draw.
    pub seed: u64,
    /// What varies, in column order.
    pub vary: Vec<Varied>,
    /// The base scenario's fields with the plan's `[scenario]` fields set.
    base: TomlTable,
    /// The base with the plan's fields, loaded once: its plant and controller are reused
    /// by every sample.
    loaded: Box<ActuatedScenario>,
    /// The plan file's text.
    text: String,
    /// The base scenario's text, as resolved (a built-in's, or the file's).
    base_text: String,
    /// SHA-256 of the plan text, the base text and the model and controller files: a
    /// sweep folder holds the parts of one plan.
    pub hash: String,
}

fn plan_err(file: &str, field: &str, message: impl Into<String>) -> SweepError {
    SweepError::Plan {
        file: file.to_string(),
        field: field.to_string(),
        message: message.into(),
    }
}

/// The text of an actuated base: a built-in closed-loop scenario, or a file (relative to
/// the plan's folder, or as given).
fn base_text(base: &str, plan_dir: &Path, file: &str) -> Result<Option<String>, SweepError> {
    let builtin = ActuatedScenario::builtin_text(base);
    if !builtin.is_empty() {
        return Ok(Some(builtin.to_string()));
    }
    for path in [plan_dir.join(base), base.into()] {
        if let Ok(text) = std::fs::read_to_string(&path) {
            let actuated = ActuatedScenario::is_actuated(&path.display().to_string());
            return Ok(actuated.then_some(text));
        }
    }
    Err(plan_err(
        file,
        "base",
        format!("`{base}` is neither a built-in scenario nor a readable file"),
    ))
}

/// Split `eta[2]` into `("eta", Some(2))`.
fn key_index(part: &str) -> (&str, Option<usize>) {
    match part.split_once('[') {
        Some((k, rest)) => (k, rest.strip_suffix(']').and_then(|i| i.parse().ok())),
        None => (part, None),
    }
}

/// The number at a dotted path (with `[i]` on the last part), mutable.
fn number_mut<'a>(table: &'a mut TomlTable, dotted: &str) -> Option<&'a mut Value> {
    let mut parts = dotted.split('.').peekable();
    let mut current = table;
    while let Some(part) = parts.next() {
        let (key, index) = key_index(part);
        let value = current.get_mut(key)?;
        if parts.peek().is_none() {
            let v = match index {
                Some(i) => value.as_array_mut()?.get_mut(i)?,
                None => value,
            };
            return (v.is_float() || v.is_integer()).then_some(v);
        }
        current = value.as_table_mut()?;
    }
    None
}

fn as_f64(v: &Value) -> f64 {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap_or(f64::NAN)
}

/// Set every key of `over` into `into`, tables merged key by key.
fn merge(into: &mut TomlTable, over: &TomlTable) {
    for (k, v) in over {
        match (into.get_mut(k), v) {
            (Some(Value::Table(a)), Value::Table(b)) => merge(a, b),
            _ => {
                into.insert(k.clone(), v.clone());
            }
        }
    }
}

impl ActuatedPlan {
    /// Whether the plan file's `base` is an actuated closed loop (a controller file, not
    /// the paper's `ideal`/`adaptive`).
    pub fn is_actuated_plan(path: &Path) -> bool {
        let Ok(text) = std::fs::read_to_string(path) else {
            return false;
        };
        let Ok(t) = text.parse::<TomlTable>() else {
            return false;
        };
        let Some(base) = t.get("base").and_then(|b| b.as_str()) else {
            return false;
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        base_text(base, dir, "").ok().flatten().is_some()
    }

    /// Load and check a plan file.
    pub fn load(path: &Path) -> Result<ActuatedPlan, SweepError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| crate::io_err(path, e))?;
        ActuatedPlan::from_str(&text, &file, path.parent().unwrap_or(Path::new(".")))
    }

    /// Parse and check plan text; `file` names it in errors, `dir` resolves a base file.
    pub fn from_str(text: &str, file: &str, dir: &Path) -> Result<ActuatedPlan, SweepError> {
        let raw = raw_plan(text, file)?;
        let Some(base) = base_text(&raw.base, dir, file)? else {
            return Err(plan_err(
                file,
                "base",
                "not a closed loop of an actuated vehicle",
            ));
        };
        ActuatedPlan::from_parts(text, &base, file)
    }

    /// The plan kept in a sweep folder (`plan.toml` and the base it resolved, `base.toml`;
    /// see [`ActuatedPlan::store`]).
    pub fn load_stored(dir: &Path) -> Result<ActuatedPlan, SweepError> {
        let (text, base) = crate::read_plan_files(dir)?;
        ActuatedPlan::from_parts(&text, &base, &dir.join("plan.toml").display().to_string())
    }

    /// Whether the sweep folder `dir` holds an actuated plan.
    pub fn is_stored_in(dir: &Path) -> bool {
        dir.join("plan.toml").is_file()
            && ActuatedScenario::is_actuated(&dir.join("base.toml").display().to_string())
    }

    /// Keep the plan in the sweep folder (`plan.toml`, `base.toml`), or check that the
    /// folder's plan is this one: a folder holds one sweep.
    pub fn store(&self, dir: &Path) -> Result<(), SweepError> {
        std::fs::create_dir_all(dir).map_err(|e| crate::io_err(dir, e))?;
        if dir.join("plan.toml").exists() {
            let kept = ActuatedPlan::load_stored(dir);
            if kept.is_ok_and(|k| k.hash == self.hash) {
                return Ok(());
            }
            return Err(SweepError::Incomplete {
                dir: dir.display().to_string(),
                message: format!(
                    "holds a sweep of another plan (or files that changed since it ran); this plan is sha256 {}: use another --out folder",
                    self.hash
                ),
            });
        }
        crate::write_plan_files(dir, &self.text, &self.base_text)
    }

    /// The plan from its text and its base scenario's text.
    fn from_parts(text: &str, base_text: &str, file: &str) -> Result<ActuatedPlan, SweepError> {
        let raw = raw_plan(text, file)?;
        let mut base: TomlTable =
            sim::scenario::parse_toml(base_text).map_err(|m| plan_err(file, "base", m))?;
        merge(&mut base, &raw.scenario);
        if raw.samples == 0 {
            return Err(plan_err(file, "samples", "must be at least 1"));
        }
        let merged =
            toml::to_string(&base).map_err(|e| plan_err(file, "scenario", e.to_string()))?;
        let loaded = Box::new(ActuatedScenario::from_str(&merged, file)?);
        let hash = codegen::sha256_hex(
            format!(
                "{text}\0{base_text}\0{}\0{}",
                loaded.plant.sha256(),
                loaded.controller.sha256()
            )
            .as_bytes(),
        );
        let mut vary = Vec::new();
        for (i, v) in raw.vary.iter().enumerate() {
            default_parameter(&mut base, &v.field, &loaded.plant);
            vary.push(varied(v, &mut base, file, i)?);
        }
        let plan = ActuatedPlan {
            name: raw.name,
            file: file.to_string(),
            samples: raw.samples,
            seed: raw.seed,
            vary,
            base,
            loaded,
            text: text.to_string(),
            base_text: base_text.to_string(),
            hash,
        };
        // sample 0 must be a valid scenario
        plan.scenario(0)?;
        Ok(plan)
    }

    /// Sample `k`'s drawn values and scenario.
    pub fn scenario(&self, k: usize) -> Result<(Vec<f64>, ActuatedScenario), SweepError> {
        let (drawn, text) = self.scenario_text(k)?;
        let file = format!("{} (sample {k})", self.file);
        let s = ActuatedScenario::from_str_like(&text, &file, &self.loaded)?;
        Ok((drawn, s))
    }

    /// Sample `k`'s drawn values and its scenario file's text.
    pub fn scenario_text(&self, k: usize) -> Result<(Vec<f64>, String), SweepError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(k as u64);
        let mut t = self.base.clone();
        let mut drawn = Vec::new();
        for v in &self.vary {
            let x = match v.draw {
                Draw::Uniform(lo, hi) => Uniform::new_inclusive(lo, hi).sample(&mut rng),
                Draw::Normal(s) => Normal::new(v.base, s).map_or(v.base, |n| n.sample(&mut rng)),
            };
            if let Some(slot) = number_mut(&mut t, &v.field) {
                *slot = Value::Float(x);
            }
            drawn.push(x);
        }
        let text =
            toml::to_string(&t).map_err(|e| plan_err(&self.file, "scenario", e.to_string()))?;
        Ok((drawn, text))
    }

    /// Run every sample on the current rayon pool; rows in sample order.
    pub fn run(&self) -> Table {
        let all: Vec<usize> = (0..self.samples).collect();
        self.run_samples(&all)
    }

    /// Run the samples `ks` (ascending) on the current rayon pool; rows in that order.
    pub fn run_samples(&self, ks: &[usize]) -> Table {
        let rows: Vec<Row> = ks.par_iter().map(|&k| self.row(k)).collect();
        self.table(&rows)
    }

    /// Run every sample on `threads` threads (0: one per core); the table and the
    /// number of threads used.
    pub fn run_on(&self, threads: usize) -> Result<(Table, usize), SweepError> {
        self.run_shard_on(Shard::ALL, threads)
    }

    /// Run shard `shard`'s samples on `threads` threads (0: one per core); its rows and
    /// the number of threads used.
    pub fn run_shard_on(&self, shard: Shard, threads: usize) -> Result<(Table, usize), SweepError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SweepError::Io {
                path: "(thread pool)".into(),
                message: format!("cannot start {threads} threads: {e}"),
            })?;
        let ks = shard.samples(self.samples);
        Ok((
            pool.install(|| self.run_samples(&ks)),
            pool.current_num_threads(),
        ))
    }

    /// Write shard `shard`'s rows `table` and its manifest into the sweep folder `dir`
    /// (the same files as a paper plan's shard: `part-IIIII-of-NNNNN.parquet` and
    /// `.manifest.json`).
    pub fn write_part(
        &self,
        shard: Shard,
        table: &Table,
        dir: &Path,
        threads: usize,
        wall_time_seconds: f64,
    ) -> Result<Manifest, SweepError> {
        let bytes = table.to_parquet().map_err(|e| crate::io_err(dir, e))?;
        let owner = crate::PartOwner {
            plan_name: &self.name,
            plan_sha256: &self.hash,
            model: self.loaded.plant.name(),
            model_sha256: self.loaded.plant.sha256(),
            samples_total: self.samples,
        };
        let samples = table.i64s("sample").unwrap_or_default();
        let samples = samples.iter().flatten().map(|&k| k as usize).collect();
        let counts = (failed_rows(table), 0);
        let manifest = Manifest::new(&owner, shard, samples, counts, threads, wall_time_seconds);
        crate::write_part_bytes(dir, &bytes, manifest)
    }

    /// Merge the parts in the sweep folder `dir` (every shard present, each sample once):
    /// the rows by sample, the same bytes as the sweep run in one process.
    pub fn merge(&self, dir: &Path) -> Result<Table, SweepError> {
        Ok(crate::merge_parts(dir, &self.hash, self.samples)?.1)
    }

    fn row(&self, k: usize) -> Row {
        match self.scenario(k) {
            Err(e) => Row::failed(k, vec![f64::NAN; self.vary.len()], e.to_string()),
            Ok((drawn, s)) => match simulate(&s) {
                Ok(run) => Row::ok(k, drawn, run.summary),
                Err(e) => Row::failed(k, drawn, e.to_string()),
            },
        }
    }
}

/// The plan's fields, typed.
fn raw_plan(text: &str, file: &str) -> Result<RawPlan, SweepError> {
    let table = sim::scenario::parse_toml(text).map_err(|m| plan_err(file, "(syntax)", m))?;
    Ok(sim::scenario::spec::typed(Value::Table(table), file, "")?)
}

/// Rows whose status is `failed`.
pub fn failed_rows(t: &Table) -> usize {
    t.strs("status")
        .map_or(0, |s| s.iter().filter(|s| *s == "failed").count())
}

/// A varied `parameters.NAME` the base does not set is the model's value of `NAME`.
fn default_parameter(base: &mut TomlTable, field: &str, plant: &sim::actuated::ActuatedPlant) {
    let Some(name) = field.strip_prefix("parameters.") else {
        return;
    };
    let Some((_, value)) = plant.parameters().find(|(n, _)| *n == name) else {
        return;
    };
    let parameters = base
        .entry("parameters")
        .or_insert_with(|| Value::Table(TomlTable::new()));
    if let Some(t) = parameters.as_table_mut() {
        t.entry(name).or_insert(Value::Float(value));
    }
}

/// One `[[vary]]` entry checked against the base.
fn varied(v: &RawVary, base: &mut TomlTable, file: &str, i: usize) -> Result<Varied, SweepError> {
    let at = |f: &str| format!("vary[{i}].{f}");
    let Some(value) = number_mut(base, &v.field) else {
        return Err(plan_err(
            file,
            &at("field"),
            format!(
                "`{}` is not a number of the base scenario (give e.g. parameters.V_c or initial.eta[2])",
                v.field
            ),
        ));
    };
    let base_value = as_f64(value);
    let draw = match (v.distribution.as_str(), v.range, v.std) {
        ("uniform", Some([lo, hi]), None) if lo.is_finite() && hi.is_finite() && lo <= hi => {
            Draw::Uniform(lo, hi)
        }
        ("uniform", _, _) => {
            return Err(plan_err(
                file,
                &at("range"),
                "uniform needs range = [lo, hi], finite, lo ≤ hi (and no std)",
            ));
        }
        ("normal", None, Some(s)) if s.is_finite() && s >= 0.0 => Draw::Normal(s),
        ("normal", _, _) => {
            return Err(plan_err(
                file,
                &at("std"),
                "normal needs std ≥ 0, finite (and no range): it is drawn about the base value",
            ));
        }
        (other, _, _) => {
            return Err(plan_err(
                file,
                &at("distribution"),
                format!("`{other}`: expected uniform or normal"),
            ));
        }
    };
    Ok(Varied {
        field: v.field.clone(),
        base: base_value,
        draw,
    })
}

/// One sample's row.
struct Row {
    sample: usize,
    drawn: Vec<f64>,
    status: &'static str,
    message: String,
    summary: Option<ActuatedSummary>,
}

impl Row {
    fn ok(sample: usize, drawn: Vec<f64>, summary: ActuatedSummary) -> Row {
        Row {
            sample,
            drawn,
            status: "completed",
            message: String::new(),
            summary: Some(summary),
        }
    }

    fn failed(sample: usize, drawn: Vec<f64>, message: String) -> Row {
        Row {
            sample,
            drawn,
            status: "failed",
            message,
            summary: None,
        }
    }
}

/// The metric columns: name and how a summary gives it.
type Metric = (&'static str, fn(&ActuatedSummary) -> Option<f64>);

const METRICS: &[Metric] = &[
    ("final_depth_error", |s| s.final_depth_error),
    ("max_abs_depth_error_settled", |s| {
        s.max_depth_error_settled.map(f64::abs)
    }),
    ("final_heading_error_deg", |s| {
        s.final_heading_error.map(f64::to_degrees)
    }),
    ("max_abs_heading_error_settled_deg", |s| {
        s.max_heading_error_settled.map(|e| e.abs().to_degrees())
    }),
    ("max_abs_cross_track_settled", |s| {
        s.path.as_ref().and_then(|p| p.max_abs_cross_track_settled)
    }),
    ("legs_started", |s| {
        s.path.as_ref().map(|p| p.legs_started as f64)
    }),
    ("final_surge", |s| Some(s.final_surge)),
];

impl ActuatedPlan {
    fn table(&self, rows: &[Row]) -> Table {
        let mut columns = vec![(
            "sample".to_string(),
            ColumnData::I64(rows.iter().map(|r| Some(r.sample as i64)).collect()),
        )];
        for (j, v) in self.vary.iter().enumerate() {
            let values = rows.iter().map(|r| Some(r.drawn[j])).collect();
            columns.push((v.field.clone(), ColumnData::F64(values)));
        }
        columns.push((
            "status".into(),
            ColumnData::Str(rows.iter().map(|r| r.status.to_string()).collect()),
        ));
        columns.push((
            "message".into(),
            ColumnData::Str(rows.iter().map(|r| r.message.clone()).collect()),
        ));
        for (name, get) in METRICS {
            let values = rows
                .iter()
                .map(|r| r.summary.as_ref().and_then(get))
                .collect();
            columns.push((name.to_string(), ColumnData::F64(values)));
        }
        for input in self.loaded.plant.input_names() {
            let values = rows
                .iter()
                .map(|r| {
                    r.summary
                        .as_ref()
                        .and_then(|s| s.saturated_fraction.get(input).copied())
                })
                .collect();
            columns.push((format!("saturated_{input}"), ColumnData::F64(values)));
        }
        Table { columns }
    }

    /// `sweep.md`: what ran and each metric's distribution over the completed samples.
    pub fn markdown(&self, t: &Table) -> String {
        let status = t.strs("status").unwrap_or(&[]);
        let done = status.iter().filter(|s| *s == "completed").count();
        let mut md = format!(
            "# Sweep `{}`\n\nWritten by `auv sweep` (the plan and its base are kept beside this report as `plan.toml` and `base.toml`) from the table `sweep.parquet` (also `sweep.csv`): {} samples, {done} completed, {} failed; seed {}.\n\n",
            self.name,
            self.samples,
            self.samples - done,
            self.seed
        );
        md.push_str("| varied | base | distribution |\n|---|---|---|\n");
        for v in &self.vary {
            let d = match v.draw {
                Draw::Uniform(lo, hi) => format!("uniform on [{lo}, {hi}]"),
                Draw::Normal(s) => format!("normal, σ = {s}"),
            };
            let _ = writeln!(md, "| `{}` | {} | {d} |", v.field, v.base);
        }
        md.push_str("\n| metric | min | median | 95 % | max |\n|---|---|---|---|---|\n");
        for (name, _) in t.columns.iter().skip(3 + self.vary.len()) {
            let mut x: Vec<f64> = t
                .f64s(name)
                .unwrap_or(&[])
                .iter()
                .flatten()
                .copied()
                .collect();
            if x.is_empty() {
                continue;
            }
            x.sort_by(f64::total_cmp);
            let q = |p: f64| stats::quantile(&x, p).map_or("–".into(), |v| format!("{v:.4}"));
            let _ = writeln!(
                md,
                "| `{name}` | {} | {} | {} | {} |",
                q(0.0),
                q(0.5),
                q(0.95),
                q(1.0)
            );
        }
        let samples = t.i64s("sample").unwrap_or(&[]);
        for (k, m) in samples.iter().zip(t.strs("message").unwrap_or(&[])) {
            let k = k.unwrap_or(-1);
            if !m.is_empty() {
                let _ = writeln!(md, "\nSample {k} failed: {m}");
            }
        }
        md
    }
}

/// The table as CSV: numbers in Rust's shortest round-trip form, empty for a missing value.
pub fn to_csv(t: &Table) -> String {
    let quote = |s: &str| match s.contains([',', '"', '\n']) {
        true => format!("\"{}\"", s.replace('"', "\"\"")),
        false => s.to_string(),
    };
    let names: Vec<String> = t.columns.iter().map(|(n, _)| quote(n)).collect();
    let mut out = names.join(",") + "\n";
    for i in 0..t.rows() {
        let cells: Vec<String> = t
            .columns
            .iter()
            .map(|(_, c)| match c {
                ColumnData::I64(v) => v[i].map_or(String::new(), |x| x.to_string()),
                ColumnData::F64(v) => v[i].map_or(String::new(), |x| x.to_string()),
                ColumnData::Bool(v) => v[i].to_string(),
                ColumnData::Str(v) => quote(&v[i]),
            })
            .collect();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"
name = "currents"
base = "remus100-depth-step"
samples = 6
seed = 7

[scenario]
duration = 60.0
settle_time = 40.0

[[vary]]
field = "parameters.V_c"
distribution = "uniform"
range = [0.0, 0.5]

[[vary]]
field = "initial.eta[2]"
distribution = "normal"
std = 0.5
"#;

    fn plan(text: &str) -> Result<ActuatedPlan, SweepError> {
        ActuatedPlan::from_str(text, "plan.toml", Path::new("."))
    }

    #[test]
    fn samples_draw_within_their_distributions_and_the_table_is_the_same_on_any_pool() {
        let p = plan(PLAN).unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (a, b) = (one.install(|| p.run()), two.install(|| p.run()));
        assert_eq!(a.to_parquet().unwrap(), b.to_parquet().unwrap());
        assert_eq!(a.rows(), 6);
        let v_c = a.f64s("parameters.V_c").unwrap();
        assert!(
            v_c.iter().all(|v| (0.0..=0.5).contains(&v.unwrap())),
            "{v_c:?}"
        );
        let z0 = a.f64s("initial.eta[2]").unwrap();
        assert!(
            z0.windows(2).all(|w| w[0] != w[1]),
            "each sample draws its own: {z0:?}"
        );
        assert!(a.strs("status").unwrap().iter().all(|s| s == "completed"));
        // the row is the run of that sample's scenario
        let (drawn, s) = p.scenario(3).unwrap();
        assert_eq!(s.initial_state()[2], drawn[1]);
        let run = simulate(&s).unwrap();
        assert_eq!(
            a.f64s("final_surge").unwrap()[3],
            Some(run.summary.final_surge)
        );
        assert!(a.f64s("saturated_delta_s").is_some());
        let md = p.markdown(&a);
        assert!(
            md.contains("6 samples, 6 completed, 0 failed") && md.contains("`final_depth_error`"),
            "{md}"
        );
        let csv = to_csv(&a);
        assert_eq!(csv.lines().count(), 7);
        assert!(csv.starts_with("sample,parameters.V_c,initial.eta[2],status,message,"));
    }

    #[test]
    fn shards_merge_into_the_one_process_table_and_a_folder_keeps_one_plan() {
        let p = plan(PLAN).unwrap();
        let dir = tempfile::tempdir().unwrap();
        p.store(dir.path()).unwrap();
        for i in 0..3 {
            let shard = Shard::new(i, 3).unwrap();
            let (t, _) = p.run_shard_on(shard, 1).unwrap();
            assert_eq!(t.rows(), 2, "samples {i} and {}", i + 3);
            p.write_part(shard, &t, dir.path(), 1, 0.0).unwrap();
        }
        let merged = p.merge(dir.path()).unwrap();
        assert_eq!(merged.to_parquet().unwrap(), p.run().to_parquet().unwrap());
        let kept = ActuatedPlan::load_stored(dir.path()).unwrap();
        assert_eq!(kept.hash, p.hash);
        assert!(ActuatedPlan::is_stored_in(dir.path()));
        // another seed is another plan: the folder refuses it
        let other = plan(&PLAN.replacen("seed = 7", "seed = 8", 1)).unwrap();
        assert_ne!(other.hash, p.hash);
        let e = other.store(dir.path()).unwrap_err().to_string();
        assert!(e.contains("another plan"), "{e}");
        // a missing part is named
        std::fs::remove_file(dir.path().join("part-00001-of-00003.manifest.json")).unwrap();
        let e = p.merge(dir.path()).unwrap_err().to_string();
        assert!(e.contains("part-00001-of-00003"), "{e}");
    }

    #[test]
    fn bad_plans_name_the_field() {
        let cases = [
            (
                "field = \"parameters.V_c\"",
                "field = \"parameters.V_x\"",
                "vary[0].field",
            ),
            ("range = [0.0, 0.5]", "range = [0.5, 0.0]", "vary[0].range"),
            ("std = 0.5", "std = -1.0", "vary[1].std"),
            (
                "distribution = \"normal\"",
                "distribution = \"beta\"",
                "vary[1].distribution",
            ),
            ("samples = 6", "samples = 0", "samples"),
            (
                "base = \"remus100-depth-step\"",
                "base = \"paper-ideal\"",
                "base",
            ),
            ("duration = 60.0", "duration = -1.0", "duration"),
        ];
        for (from, to, field) in cases {
            assert!(PLAN.contains(from), "{from}");
            let e = plan(&PLAN.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(field), "{to}: {e}");
        }
    }

    #[test]
    fn a_sample_that_cannot_run_is_a_failed_row_and_the_others_complete() {
        // an output interval drawn outside (0, duration] is not a scenario: those samples
        // are failed rows (sample 0 must be valid, so the plan is checked with a valid
        // range and the range widened after)
        let text = PLAN.replacen(
            "[[vary]]\nfield = \"initial.eta[2]\"",
            "[[vary]]\nfield = \"output_interval\"\ndistribution = \"uniform\"\nrange = [0.05, 0.1]\n\n[[vary]]\nfield = \"initial.eta[2]\"",
            1,
        );
        let mut p_bad = plan(&text).unwrap();
        p_bad.vary[1].draw = Draw::Uniform(-0.1, 0.1);
        let t = p_bad.run();
        let status = t.strs("status").unwrap();
        let failed = status.iter().filter(|s| *s == "failed").count();
        assert!(failed > 0 && failed < 6, "{status:?}");
        let messages = t.strs("message").unwrap();
        let k = status.iter().position(|s| s == "failed").unwrap();
        assert!(messages[k].contains("output_interval"), "{}", messages[k]);
        assert!(t.f64s("final_surge").unwrap()[k].is_none());
    }
}
