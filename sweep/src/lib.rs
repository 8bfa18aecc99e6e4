//! Monte Carlo robustness sweeps: a plan ([`plan`]) names a base scenario and what
//! varies; every sample runs metrics-only ([`metrics`]) on a rayon pool; a shard (`I/N`,
//! from the command line or a scheduler's array-job environment) runs the samples
//! `k ≡ I (mod N)` and writes one Parquet part with a JSON manifest, atomically; merge
//! checks that the parts form one complete sweep and concatenates them.
//!
//! Everything a sample computes depends only on `(plan, k)`, so a sweep's merged table
//! is the same bytes whatever the thread count or the number of shards.
//!
//! Closed loops of actuated vehicles under controller files (the REMUS 100) sweep with
//! their own plans ([`actuated`]).

pub mod actuated;
pub mod metrics;
pub mod plan;
pub mod replay;
pub mod report;
pub mod stats;
pub mod table;

use std::path::{Path, PathBuf};

use rayon::prelude::*;

pub use metrics::{Completed, SampleMetrics, Status, run_metrics};
pub use plan::{Plan, SampleSpec};
pub use replay::{ReplayComparison, compare_with_sweep};
pub use table::{ColumnData, Columns, ParquetFile, Table, TableWriter};

use sim::output::AtomicFile;

/// Version of the manifest and table layout.
pub const SCHEMA_VERSION: u32 = 1;

/// Why a sweep could not run or merge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SweepError {
    /// A plan field is invalid.
    #[error("{file}: field `{field}`: {message}")]
    Plan {
        /// Plan file.
        file: String,
        /// Dotted field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The base scenario (with the plan's fields) is invalid.
    #[error(transparent)]
    Scenario(#[from] sim::SimError),
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// Path.
        path: String,
        /// What failed.
        message: String,
    },
    /// The parts in a folder do not form one complete sweep.
    #[error("{dir}: {message}")]
    Incomplete {
        /// The sweep folder.
        dir: String,
        /// What is missing, mixed or duplicated.
        message: String,
    },
    /// The shard specification is invalid.
    #[error("shard: {0}")]
    Shard(String),
    /// The caller asked the sweep to stop (e.g. Ctrl-C in a notebook).
    #[error("the sweep was cancelled after {done} of {total} samples")]
    Cancelled {
        /// Samples finished.
        done: usize,
        /// Samples asked for.
        total: usize,
    },
}

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Shard `index` of `count`: the samples `k` with `k mod count = index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// This shard, from 0.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole sweep in one process.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// `I/N`.
    pub fn parse(s: &str) -> Result<Shard, SweepError> {
        let bad = || SweepError::Shard(format!("`{s}`: expected I/N with 0 ≤ I < N"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        Shard::new(index, count).ok_or_else(bad)
    }

    /// `index/count` when `index < count`.
    pub fn new(index: usize, count: usize) -> Option<Shard> {
        (count > 0 && index < count).then_some(Shard { index, count })
    }

    /// The shard the scheduler's array-job variables give on their own (see
    /// [`ArrayTask::from_env`]); a sweep folder should settle it with
    /// [`ArrayTask::settle`] instead, so that a rerun of one task keeps the sweep's count.
    pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>, SweepError> {
        ArrayTask::from_env(var)?
            .map(|t| t.shard(t.count, t.first))
            .transpose()
    }

    /// This shard's samples of a sweep of `total`.
    pub fn samples(self, total: usize) -> Vec<usize> {
        (self.index..total).step_by(self.count).collect()
    }

    /// `part-IIIII-of-NNNNN`.
    pub fn stem(self) -> String {
        format!("part-{:05}-of-{:05}", self.index, self.count)
    }
}

/// One task of an array job as the scheduler describes it: its id, and the number of tasks
/// and first id *of the submission it belongs to* — which, for a rerun of one task
/// (`sbatch --array=1`), is not the sweep's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArrayTask {
    /// The task's id.
    pub id: usize,
    /// Tasks in this submission.
    pub count: usize,
    /// The submission's first id.
    pub first: usize,
    /// The variable the id came from.
    pub source: &'static str,
    /// The variable the count came from.
    pub count_source: &'static str,
}

/// `shards.json` of a sweep folder: the shard count and first array id of the first task
/// that ran there, which every later task uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShardLayout {
    /// Shards of the sweep.
    pub count: usize,
    /// The array id of shard 0.
    pub first_id: usize,
}

impl ArrayTask {
    /// The scheduler's array-job variables, looked up with `var`: Slurm
    /// (`SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_COUNT`, `SLURM_ARRAY_TASK_MIN`),
    /// Kubernetes Indexed Jobs (`JOB_COMPLETION_INDEX` of `AUV_SHARD_COUNT`), AWS Batch
    /// (`AWS_BATCH_JOB_ARRAY_INDEX` of `AWS_BATCH_JOB_ARRAY_SIZE`). `None` when none is set.
    pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<Option<ArrayTask>, SweepError> {
        let schedulers = [
            (
                "SLURM_ARRAY_TASK_ID",
                "SLURM_ARRAY_TASK_COUNT",
                Some("SLURM_ARRAY_TASK_MIN"),
            ),
            ("JOB_COMPLETION_INDEX", "AUV_SHARD_COUNT", None),
            (
                "AWS_BATCH_JOB_ARRAY_INDEX",
                "AWS_BATCH_JOB_ARRAY_SIZE",
                None,
            ),
        ];
        for (id_var, count_var, min_var) in schedulers {
            let Some(id) = var(id_var) else { continue };
            let num = |name: &str, v: &str| -> Result<usize, SweepError> {
                v.trim()
                    .parse()
                    .map_err(|_| SweepError::Shard(format!("{name} = `{v}` is not a whole number")))
            };
            let count = var(count_var).ok_or_else(|| {
                SweepError::Shard(format!("{id_var} is set but {count_var} is not"))
            })?;
            let (id, count) = (num(id_var, &id)?, num(count_var, &count)?);
            let first = match min_var.and_then(&var) {
                Some(m) => num(min_var.unwrap_or_default(), &m)?,
                None => 0,
            };
            return Ok(Some(ArrayTask {
                id,
                count,
                first,
                source: id_var,
                count_source: count_var,
            }));
        }
        Ok(None)
    }

    /// This task's shard of a sweep of `count` shards whose shard 0 is array id `first_id`.
    pub fn shard(self, count: usize, first_id: usize) -> Result<Shard, SweepError> {
        let index = self.id.checked_sub(first_id).ok_or_else(|| {
            SweepError::Shard(format!(
                "{} = {} is below the array's first index {first_id}",
                self.source, self.id
            ))
        })?;
        Shard::new(index, count).ok_or_else(|| {
            let of = if (count, first_id) == (self.count, self.first) {
                format!("{} = {count}", self.count_source)
            } else {
                format!("the sweep's {count} shards (shards.json)")
            };
            SweepError::Shard(format!(
                "{} = {} gives shard {index}, not below {of}",
                self.source, self.id
            ))
        })
    }

    /// This task's shard in the sweep folder `dir`: the layout its first task recorded in
    /// `shards.json` (created atomically, first writer wins), else this submission's,
    /// recorded now. So rerunning one task of a 4-task array (`sbatch --array=1`, whose
    /// own count is 1) still computes shard 1 of 4. Returns the shard and the layout.
    pub fn settle(self, dir: &Path) -> Result<(Shard, ShardLayout), SweepError> {
        let path = dir.join("shards.json");
        let mine = ShardLayout {
            count: self.count,
            first_id: self.first,
        };
        if !path.exists() {
            let json = serde_json::to_string_pretty(&mine).map_err(|e| io_err(&path, e))? + "\n";
            let tmp = dir.join(format!(".shards.json.{}.tmp", std::process::id()));
            std::fs::write(&tmp, json).map_err(|e| io_err(&tmp, e))?;
            // a hard link fails when the target exists: exactly one task's layout wins
            let linked = std::fs::hard_link(&tmp, &path);
            let _ = std::fs::remove_file(&tmp);
            match linked {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io_err(&path, e)),
            }
        }
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        let layout: ShardLayout = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
        Ok((self.shard(layout.count, layout.first_id)?, layout))
    }
}

/// One finished sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleRecord {
    /// Sample index.
    pub index: usize,
    /// Grid point and replicate.
    pub grid_point: usize,
    /// Replicate.
    pub replicate: usize,
    /// Varied values (plan order, then grid columns).
    pub values: Vec<f64>,
    /// Sensor-noise seed.
    pub noise_seed: Option<u64>,
    /// Metrics.
    pub metrics: SampleMetrics,
}

/// Run sample `k` of `plan`.
pub fn run_sample(plan: &Plan, k: usize) -> Result<SampleRecord, SweepError> {
    let spec = plan.sample(k)?;
    let metrics = match spec.scenario(&format!("{} (sample {k})", plan.file)) {
        Ok(s) => run_metrics(&s, plan.metrics),
        Err(e) => SampleMetrics::refused(e.to_string()),
    };
    Ok(SampleRecord {
        index: k,
        grid_point: spec.grid_point,
        replicate: spec.replicate,
        values: spec.values,
        noise_seed: spec.noise_seed,
        metrics,
    })
}

/// Run `samples` of `plan` on `threads` threads (0: one per core), calling `done`
/// after each (from any thread). Results are in the order of `samples`.
pub fn run_samples(
    plan: &Plan,
    samples: &[usize],
    threads: usize,
    done: &(dyn Fn(&SampleRecord) + Sync),
) -> Result<Vec<SampleRecord>, SweepError> {
    run_samples_until(plan, samples, threads, done, &|| false)
}

/// [`run_samples`], asking `stop()` before each sample: once it answers `true` no sample
/// starts, those running finish, and the result is [`SweepError::Cancelled`].
pub fn run_samples_until(
    plan: &Plan,
    samples: &[usize],
    threads: usize,
    done: &(dyn Fn(&SampleRecord) + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<SampleRecord>, SweepError> {
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| SweepError::Shard(format!("cannot start {threads} threads: {e}")))?;
    pool.install(|| {
        samples
            .par_iter()
            .map(|&k| {
                if stop() {
                    return Err(SweepError::Cancelled {
                        done: finished.load(std::sync::atomic::Ordering::Relaxed),
                        total: samples.len(),
                    });
                }
                let r = run_sample(plan, k)?;
                finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                done(&r);
                Ok(r)
            })
            .collect()
    })
}

/// The results table of `records` for `plan` (one row per record, in order).
pub fn records_table(plan: &Plan, records: &[SampleRecord]) -> Table {
    let base = plan.base();
    let adaptive = base.controller() == sim::ControllerKind::Adaptive;
    let has_actuators = base.model().layout().actuators.is_some();
    let mut cols: Vec<(String, ColumnData)> = Vec::new();
    let int =
        |f: &dyn Fn(&SampleRecord) -> Option<i64>| ColumnData::I64(records.iter().map(f).collect());
    let dbl =
        |f: &dyn Fn(&SampleRecord) -> Option<f64>| ColumnData::F64(records.iter().map(f).collect());
    let done = |r: &SampleRecord| r.metrics.completed.clone();
    cols.push(("sample".into(), int(&|r| Some(r.index as i64))));
    cols.push(("grid_point".into(), int(&|r| Some(r.grid_point as i64))));
    cols.push(("replicate".into(), int(&|r| Some(r.replicate as i64))));
    cols.push((
        "status".into(),
        ColumnData::Str(
            records
                .iter()
                .map(|r| r.metrics.status.as_str().into())
                .collect(),
        ),
    ));
    cols.push(("status_time".into(), dbl(&|r| r.metrics.status_time)));
    cols.push((
        "message".into(),
        ColumnData::Str(records.iter().map(|r| r.metrics.message.clone()).collect()),
    ));
    for (j, name) in plan.value_columns().into_iter().enumerate() {
        cols.push((name, dbl(&|r| Some(r.values[j]))));
    }
    if plan.has_noise() {
        cols.push((
            "noise_seed".into(),
            int(&|r| r.noise_seed.map(|s| s as i64)),
        ));
    }
    cols.push((
        "rms_position_error".into(),
        dbl(&|r| done(r).map(|c| c.rms_position_error)),
    ));
    cols.push((
        "max_position_error".into(),
        dbl(&|r| done(r).map(|c| c.max_position_error)),
    ));
    for (a, axis) in sim::run::AXES.iter().enumerate() {
        cols.push((
            format!("max_abs_error.{axis}"),
            dbl(&|r| done(r).map(|c| c.max_abs_error[a])),
        ));
    }
    cols.push((
        "convergence_time".into(),
        dbl(&|r| done(r).and_then(|c| c.convergence_time)),
    ));
    for a in 0..6 {
        cols.push((
            format!("peak_abs_tau.{}", a + 1),
            dbl(&|r| done(r).map(|c| c.peak_abs_tau[a])),
        ));
    }
    cols.push(("rms_tau".into(), dbl(&|r| done(r).map(|c| c.rms_tau))));
    if has_actuators {
        cols.push((
            "saturation_fraction".into(),
            dbl(&|r| done(r).and_then(|c| c.saturation_fraction)),
        ));
    }
    if adaptive {
        let names = &base.model().layout().theta_names;
        let err =
            |r: &SampleRecord, j: usize| done(r).and_then(|c| c.estimate_errors).map(|e| e[j]);
        cols.push((
            "max_estimate_error".into(),
            dbl(&|r| {
                done(r)
                    .and_then(|c| c.estimate_errors)
                    .map(|e| e.iter().copied().fold(0.0, f64::max))
            }),
        ));
        for (j, n) in names.iter().enumerate() {
            cols.push((format!("estimate_error.{n}"), dbl(&|r| err(r, j))));
        }
        cols.push((
            "lambda_min_z_final".into(),
            dbl(&|r| done(r).and_then(|c| c.lambda_min_z_final)),
        ));
    }
    cols.push((
        "max_velocity_fraction".into(),
        dbl(&|r| Some(r.metrics.max_velocity_fraction)),
    ));
    cols.push((
        "max_pitch_fraction".into(),
        dbl(&|r| Some(r.metrics.max_pitch_fraction)),
    ));
    cols.push((
        "left_region".into(),
        ColumnData::Bool(
            records
                .iter()
                .map(|r| r.metrics.status == Status::LeftRegion)
                .collect(),
        ),
    ));
    cols.push((
        "steps_accepted".into(),
        int(&|r| r.metrics.steps_accepted.map(|s| s as i64)),
    ));
    cols.push((
        "rhs_evaluations".into(),
        int(&|r| r.metrics.rhs_evaluations.map(|s| s as i64)),
    ));
    Table { columns: cols }
}

/// What one shard wrote: `part-IIIII-of-NNNNN.manifest.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Tool version.
    pub tool_version: String,
    /// Plan name.
    pub plan_name: String,
    /// [`Plan::hash`].
    pub plan_sha256: String,
    /// Model name.
    pub model: String,
    /// SHA-256 of the model file.
    pub model_sha256: String,
    /// This shard.
    pub shard: Shard,
    /// Samples in the whole sweep.
    pub samples_total: usize,
    /// The samples in this part, ascending.
    pub samples: Vec<usize>,
    /// The Parquet file, relative to the folder.
    pub part: String,
    /// SHA-256 of the Parquet file.
    pub part_sha256: String,
    /// Samples that failed (did not reach the end).
    pub failed: usize,
    /// Samples that left the certified region.
    pub left_region: usize,
    /// Threads used (timing context, not a result).
    pub threads: usize,
    /// Wall-clock seconds of the shard's samples (timing field; differs between runs).
    pub wall_time_seconds: f64,
}

/// Who a part belongs to: the plan's name and hash, its model's name and hash, and the
/// sweep's sample count (what every kind of plan's manifest records).
pub(crate) struct PartOwner<'a> {
    pub(crate) plan_name: &'a str,
    pub(crate) plan_sha256: &'a str,
    pub(crate) model: &'a str,
    pub(crate) model_sha256: &'a str,
    pub(crate) samples_total: usize,
}

impl Manifest {
    /// The manifest of shard `shard` of `owner`'s sweep holding `samples`, with `(failed,
    /// left_region)` counts; the part's name and hash are left empty for the writer.
    pub(crate) fn new(
        owner: &PartOwner<'_>,
        shard: Shard,
        samples: Vec<usize>,
        (failed, left_region): (usize, usize),
        threads: usize,
        wall_time_seconds: f64,
    ) -> Manifest {
        Manifest {
            schema_version: SCHEMA_VERSION,
            tool_version: env!("CARGO_PKG_VERSION").into(),
            plan_name: owner.plan_name.to_string(),
            plan_sha256: owner.plan_sha256.to_string(),
            model: owner.model.to_string(),
            model_sha256: owner.model_sha256.to_string(),
            shard,
            samples_total: owner.samples_total,
            samples,
            part: String::new(),
            part_sha256: String::new(),
            failed,
            left_region,
            threads,
            wall_time_seconds,
        }
    }

    /// [`Manifest::new`] for a paper plan.
    fn of_plan(
        plan: &Plan,
        shard: Shard,
        samples: Vec<usize>,
        counts: (usize, usize),
        threads: usize,
        wall_time_seconds: f64,
    ) -> Manifest {
        let base = plan.base();
        let owner = PartOwner {
            plan_name: &plan.name,
            plan_sha256: &plan.hash,
            model: base.model().name(),
            model_sha256: base.model().sha256(),
            samples_total: plan.total(),
        };
        Manifest::new(&owner, shard, samples, counts, threads, wall_time_seconds)
    }
}

/// `(failed, left the certified region)` among `records`.
fn status_counts(records: &[SampleRecord]) -> (usize, usize) {
    let failed = records.iter().filter(|r| r.metrics.status.failed()).count();
    let left = records
        .iter()
        .filter(|r| r.metrics.status == Status::LeftRegion)
        .count();
    (failed, left)
}

/// Keep the plan in the sweep folder (`plan.toml`, `base.toml`), or check that the
/// folder's plan is this one: a folder holds one sweep.
pub fn store_plan(plan: &Plan, dir: &Path) -> Result<(), SweepError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    if actuated::ActuatedPlan::is_stored_in(dir) {
        return Err(SweepError::Incomplete {
            dir: dir.display().to_string(),
            message: "holds a sweep of an actuated vehicle's plan: use another --out folder".into(),
        });
    }
    if dir.join("plan.toml").exists() {
        let kept = load_plan(dir)?;
        if kept.hash != plan.hash {
            return Err(SweepError::Incomplete {
                dir: dir.display().to_string(),
                message: format!(
                    "holds a sweep of another plan (`{}`, sha256 {}); this plan is sha256 {}: use another --out folder",
                    kept.name, kept.hash, plan.hash
                ),
            });
        }
        return Ok(());
    }
    write_plan_files(dir, &plan.text, &plan.base_text)
}

/// Write a plan's text and its base's as `plan.toml` and `base.toml` of the sweep folder
/// `dir`, each whole or not at all (every kind of plan keeps these two).
pub(crate) fn write_plan_files(dir: &Path, plan: &str, base: &str) -> Result<(), SweepError> {
    for (name, text) in [("base.toml", base), ("plan.toml", plan)] {
        let mut f = AtomicFile::create(&dir.join(name))?;
        f.write_all(text.as_bytes())?;
        f.commit()?;
    }
    Ok(())
}

/// `plan.toml` and `base.toml` of the sweep folder `dir`: the plan's text and its base's.
pub(crate) fn read_plan_files(dir: &Path) -> Result<(String, String), SweepError> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| io_err(&p, e))
    };
    Ok((read("plan.toml")?, read("base.toml")?))
}

/// The plan kept in a sweep folder.
pub fn load_plan(dir: &Path) -> Result<Plan, SweepError> {
    let (text, base) = read_plan_files(dir)?;
    let file = dir.join("plan.toml").display().to_string();
    let base_file = dir.join("base.toml").display().to_string();
    let base = sim::scenario::ScenarioSpec::resolve(&base, &base_file)?;
    Plan::from_parts(&text, &base, &file)
}

/// Write a shard's part and manifest into `dir`. The Parquet file is written to a
/// temporary name and renamed, then the manifest the same way: a killed shard leaves
/// no part, or a part without a manifest (which merge reports); a rerun replaces both.
pub fn write_part(
    plan: &Plan,
    shard: Shard,
    records: &[SampleRecord],
    dir: &Path,
    threads: usize,
    wall_time_seconds: f64,
) -> Result<Manifest, SweepError> {
    let bytes = records_table(plan, records)
        .to_parquet()
        .map_err(|e| io_err(dir, e))?;
    let manifest = Manifest::of_plan(
        plan,
        shard,
        records.iter().map(|r| r.index).collect(),
        status_counts(records),
        threads,
        wall_time_seconds,
    );
    write_part_bytes(dir, &bytes, manifest)
}

/// Samples a shard runs and writes as one row group of its part (see [`run_part`]).
pub const PART_ROW_GROUP: usize = 256;

/// What a part is written through: the staged file, hashed on the way.
struct HashingSink<'a> {
    file: &'a mut AtomicFile,
    hash: sha2::Sha256,
}

impl std::io::Write for HashingSink<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        use sha2::Digest;
        self.file
            .write_all(buf)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        self.hash.update(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Run shard `shard` of `plan` on `threads` threads and write its part and manifest into
/// `dir`, as [`run_samples`] and [`write_part`] would, but [`PART_ROW_GROUP`] samples at a
/// time, each chunk a row group written as it finishes: a shard's memory does not grow
/// with its sample count. The part's bytes depend on the plan and the shard only (the
/// chunks are fixed), not on the thread count.
pub fn run_part(
    plan: &Plan,
    shard: Shard,
    dir: &Path,
    threads: usize,
    done: &(dyn Fn(&SampleRecord) + Sync),
) -> Result<Manifest, SweepError> {
    run_part_in_groups(plan, shard, dir, threads, done, PART_ROW_GROUP)
}

/// [`run_part`] with `group` samples a row group.
pub fn run_part_in_groups(
    plan: &Plan,
    shard: Shard,
    dir: &Path,
    threads: usize,
    done: &(dyn Fn(&SampleRecord) + Sync),
    group: usize,
) -> Result<Manifest, SweepError> {
    let clock = std::time::Instant::now();
    let all = shard.samples(plan.total());
    let part = format!("{}.parquet", shard.stem());
    let mut file = AtomicFile::create(&dir.join(&part))?;
    let mut sink = HashingSink {
        file: &mut file,
        hash: sha2::Digest::new(),
    };
    let (mut failed, mut left_region) = (0, 0);
    let mut writer =
        TableWriter::new(&mut sink, &records_table(plan, &[])).map_err(|e| io_err(dir, e))?;
    // an empty shard still writes a valid, empty part
    let chunks: Vec<&[usize]> = match all.is_empty() {
        true => vec![&[]],
        false => all.chunks(group.max(1)).collect(),
    };
    for chunk in chunks {
        let records = run_samples(plan, chunk, threads, done)?;
        let (f, l) = status_counts(&records);
        (failed, left_region) = (failed + f, left_region + l);
        writer
            .write(&records_table(plan, &records))
            .map_err(|e| io_err(dir, e))?;
    }
    writer.finish().map_err(|e| io_err(dir, e))?;
    let digest = sha2::Digest::finalize(sink.hash);
    file.commit()?;
    let mut manifest = Manifest::of_plan(
        plan,
        shard,
        all,
        (failed, left_region),
        threads,
        clock.elapsed().as_secs_f64(),
    );
    manifest.part = part;
    manifest.part_sha256 = codegen::hex(&digest);
    write_manifest(dir, &manifest)?;
    Ok(manifest)
}

fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), SweepError> {
    let json = serde_json::to_string_pretty(manifest).map_err(|e| io_err(dir, e))?;
    let mut f = AtomicFile::create(&dir.join(format!("{}.manifest.json", manifest.shard.stem())))?;
    f.write_all((json + "\n").as_bytes())?;
    f.commit()?;
    Ok(())
}

/// Write `bytes` as the Parquet part of `manifest.shard`, then the manifest with the
/// part's name and SHA-256 filled in; each to a temporary name and renamed, so a killed
/// shard leaves no part, or a part without a manifest (which merge reports). What every
/// kind of plan's shards write.
pub fn write_part_bytes(
    dir: &Path,
    bytes: &[u8],
    mut manifest: Manifest,
) -> Result<Manifest, SweepError> {
    let stem = manifest.shard.stem();
    manifest.part = format!("{stem}.parquet");
    manifest.part_sha256 = codegen::sha256_hex(bytes);
    let mut f = AtomicFile::create(&dir.join(&manifest.part))?;
    f.write_all(bytes)?;
    f.commit()?;
    write_manifest(dir, &manifest)?;
    Ok(manifest)
}

/// A complete sweep: the plan, every manifest (by shard) and the merged table (sorted
/// by sample).
pub struct Merged {
    /// The plan.
    pub plan: Plan,
    /// Manifests by shard index.
    pub manifests: Vec<Manifest>,
    /// All rows, by sample.
    pub table: Table,
}

/// How to rerun the shards `indices` of `n` into `dir`: with `--shard I/N` anywhere, and
/// with each scheduler's own command. A Slurm rerun uses the array ids of the folder's
/// `shards.json` (its first id, usually 0 or 1), so the task computes the same shard.
fn rerun_commands(dir: &Path, indices: &[usize], n: usize) -> String {
    let d = dir.display();
    let first_id = std::fs::read_to_string(dir.join("shards.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<ShardLayout>(&t).ok())
        .filter(|l| l.count == n)
        .map(|l| l.first_id);
    let list = |f: &dyn Fn(usize) -> String| indices.iter().map(|&i| f(i)).collect::<Vec<_>>();
    let shard_flags_of = |i: usize| format!("auv sweep PLAN --out {d} --shard {i}/{n}");
    let shard_flags = list(&shard_flags_of);
    let slurm = match first_id {
        Some(first) => format!(
            "sbatch --array={} examples/cluster/slurm.sh PLAN {d}",
            list(&|i| (first + i).to_string()).join(",")
        ),
        None => format!(
            "{} (no shards.json here: the parts were not run as a Slurm array)",
            list(&|i| format!("sbatch --wrap \"{}\"", shard_flags_of(i))).join("; ")
        ),
    };
    let k8s = list(&|i| {
        format!(
            "kubectl create job auv-shard-{i} --image=IMAGE -- {}",
            shard_flags_of(i)
        )
    });
    let aws = list(&|i| {
        format!(
            "aws batch submit-job --job-name auv-shard-{i} --job-queue QUEUE --job-definition DEFINITION --container-overrides 'command=[\"auv\",\"sweep\",\"PLAN\",\"--out\",\"{d}\",\"--shard\",\"{i}/{n}\"]'"
        )
    });
    format!(
        "Rerun them with any of:\n  anywhere:   {}\n  Slurm:      {slurm}\n  Kubernetes: {}\n  AWS Batch:  {}",
        shard_flags.join("; "),
        k8s.join("; "),
        aws.join("; ")
    )
}

fn incomplete(dir: &Path, message: String) -> SweepError {
    SweepError::Incomplete {
        dir: dir.display().to_string(),
        message,
    }
}

fn read_manifests(dir: &Path) -> Result<Vec<(PathBuf, Manifest)>, SweepError> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| io_err(dir, e))? {
        let p = e.map_err(|e| io_err(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if name.starts_with("part-") && name.ends_with(".manifest.json") {
            let text = std::fs::read_to_string(&p).map_err(|e| io_err(&p, e))?;
            let m: Manifest = serde_json::from_str(&text).map_err(|e| io_err(&p, e))?;
            found.push((p, m));
        }
    }
    found.sort_by_key(|(_, m)| (m.shard.count, m.shard.index));
    Ok(found)
}

/// Check that `dir` holds one complete sweep and merge its parts: one plan hash (the
/// folder's), every part `0..N` present with the bytes its manifest names, no sample
/// twice, every sample of the plan once. Errors name what is missing or mixed.
pub fn merge(dir: &Path) -> Result<Merged, SweepError> {
    let plan = load_plan(dir)?;
    let (manifests, table) = merge_parts(dir, &plan.hash, plan.total())?;
    Ok(Merged {
        plan,
        manifests,
        table,
    })
}

/// The parts of the sweep in `dir` whose plan hashes to `plan_hash` and has `total`
/// samples, checked (see [`merge`]) and merged: the manifests by shard and the rows by
/// sample, in memory. What an actuated plan's merge and the tests use; `auv sweep merge`
/// streams with [`merge_parts_into`].
pub fn merge_parts(
    dir: &Path,
    plan_hash: &str,
    total: usize,
) -> Result<(Vec<Manifest>, Table), SweepError> {
    let mut bytes = Vec::new();
    let manifests = merge_parts_into(dir, plan_hash, total, &mut bytes)?;
    let table = Table::from_parquet(bytes).map_err(|e| io_err(dir, e))?;
    Ok((manifests, table))
}

/// Rows in a row group of the merged table.
pub const MERGED_ROW_GROUP: usize = 1024;

/// [`merge_parts`], the merged table written as Parquet into `sink` instead of returned:
/// the parts are read a row group at a time and merged by sample, [`MERGED_ROW_GROUP`]
/// rows a group, so the memory does not grow with the sample count (it holds one row
/// group of each part). The bytes depend on the rows only, not on how they were sharded.
pub fn merge_parts_into<W: std::io::Write + Send>(
    dir: &Path,
    plan_hash: &str,
    total: usize,
    sink: W,
) -> Result<Vec<Manifest>, SweepError> {
    merge_parts_in_groups(dir, plan_hash, total, sink, MERGED_ROW_GROUP)
}

/// [`merge_parts_into`] with `group` rows a row group.
pub fn merge_parts_in_groups<W: std::io::Write + Send>(
    dir: &Path,
    plan_hash: &str,
    total: usize,
    sink: W,
    group: usize,
) -> Result<Vec<Manifest>, SweepError> {
    let group_rows = group.max(1);
    let found = checked_parts(dir, plan_hash, total)?;
    let mut cursors = Vec::new();
    for (_, m) in &found {
        let path = dir.join(&m.part);
        let file = ParquetFile::open(&path).map_err(|e| io_err(&path, e))?;
        cursors.push(PartCursor::new(file, path, &m.samples)?);
    }
    let like = cursors[0].rows.select(&[]);
    for c in &cursors {
        c.check_columns(&like)?;
    }
    let mut heap = std::collections::BinaryHeap::new();
    for (k, c) in cursors.iter_mut().enumerate() {
        if let Some(head) = c.head(&like)? {
            heap.push(std::cmp::Reverse((head, k)));
        }
    }
    let mut writer = TableWriter::new(sink, &like).map_err(|e| io_err(dir, e))?;
    let mut group = like.clone();
    let mut expected = 0i64;
    while let Some(std::cmp::Reverse((sample, k))) = heap.pop() {
        let c = &mut cursors[k];
        if sample != expected {
            return Err(incomplete(
                dir,
                format!(
                    "{} holds sample {sample} where sample {expected} is due: its rows are not the samples its manifest names, in order",
                    c.path.display()
                ),
            ));
        }
        expected += 1;
        group.push_row(&c.rows, c.at);
        c.at += 1;
        if let Some(head) = c.head(&like)? {
            heap.push(std::cmp::Reverse((head, k)));
        }
        if group.rows() == group_rows {
            writer.write(&group).map_err(|e| io_err(dir, e))?;
            group = like.clone();
        }
    }
    if group.rows() > 0 || total == 0 {
        writer.write(&group).map_err(|e| io_err(dir, e))?;
    }
    writer.finish().map_err(|e| io_err(dir, e))?;
    Ok(found.into_iter().map(|(_, m)| m).collect())
}

/// One part read a row group at a time, its rows in sample order.
struct PartCursor {
    file: ParquetFile,
    path: PathBuf,
    /// Next row group to read.
    next: usize,
    /// The current row group and the next row of it.
    rows: Table,
    at: usize,
    /// The manifest's samples, in order, and how many rows were taken.
    samples: Vec<usize>,
    taken: usize,
}

impl PartCursor {
    fn new(file: ParquetFile, path: PathBuf, samples: &[usize]) -> Result<PartCursor, SweepError> {
        // every part's groups are checked against the first part's first group's columns
        // as they are read ([`PartCursor::head`]); this first group is the reference
        let rows = file.group(0).map_err(|e| io_err(&path, e))?;
        Ok(PartCursor {
            file,
            path,
            next: 1,
            rows,
            at: 0,
            samples: samples.to_vec(),
            taken: 0,
        })
    }

    /// The sample of the next row (reading the next row group when this one is done);
    /// `None` at the end. A row group with other columns than `like`, a row that is not
    /// the manifest's next sample, or rows more or fewer than its samples are errors.
    fn head(&mut self, like: &Table) -> Result<Option<i64>, SweepError> {
        while self.at == self.rows.rows() {
            if self.next == self.file.groups() {
                if self.taken != self.samples.len() {
                    let message = format!(
                        "{} rows where its manifest names {} samples",
                        self.taken,
                        self.samples.len()
                    );
                    return Err(io_err(&self.path, message));
                }
                return Ok(None);
            }
            self.rows = self
                .file
                .group(self.next)
                .map_err(|e| io_err(&self.path, e))?;
            (self.next, self.at) = (self.next + 1, 0);
            self.check_columns(like)?;
        }
        let sample = self.rows.i64s("sample").and_then(|s| s[self.at]);
        let due = self.samples.get(self.taken).map(|&k| k as i64);
        if sample.is_none() || sample != due {
            let message = format!(
                "holds sample {} where its manifest names {}: its rows are not the manifest's samples, in order",
                sample.map_or("(none)".into(), |k| k.to_string()),
                due.map_or("no more samples".into(), |k| format!("sample {k}"))
            );
            return Err(io_err(&self.path, message));
        }
        self.taken += 1;
        Ok(sample)
    }
}

impl PartCursor {
    /// The current row group has the columns of `like`, or the part is named.
    fn check_columns(&self, like: &Table) -> Result<(), SweepError> {
        match self.rows.same_columns(like) {
            true => Ok(()),
            false => Err(io_err(
                &self.path,
                "its columns differ from the other parts'",
            )),
        }
    }
}

/// SHA-256 of the file at `path`, read in blocks.
fn file_sha256(path: &Path) -> std::io::Result<String> {
    use sha2::Digest;
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut hash = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hash.update(&buf[..n]);
    }
    Ok(codegen::hex(&hash.finalize()))
}

/// The manifests of `dir`'s parts, checked: one plan, one shard count, every shard, each
/// part the bytes its manifest names, every sample of `total` exactly once.
fn checked_parts(
    dir: &Path,
    plan_hash: &str,
    total: usize,
) -> Result<Vec<(PathBuf, Manifest)>, SweepError> {
    let found = read_manifests(dir)?;
    if found.is_empty() {
        return Err(incomplete(
            dir,
            "no part-*.manifest.json: no shard has finished".into(),
        ));
    }
    let foreign: Vec<String> = found
        .iter()
        .filter(|(_, m)| m.plan_sha256 != plan_hash)
        .map(|(p, m)| format!("{} (plan sha256 {})", p.display(), m.plan_sha256))
        .collect();
    if !foreign.is_empty() {
        return Err(incomplete(
            dir,
            format!(
                "mixed plans: the folder's plan.toml is sha256 {}, but {} come from another plan",
                plan_hash,
                foreign.join(", ")
            ),
        ));
    }
    let counts: std::collections::BTreeSet<usize> =
        found.iter().map(|(_, m)| m.shard.count).collect();
    if counts.len() > 1 {
        return Err(incomplete(
            dir,
            format!(
                "parts of different shard counts {counts:?}: rerun with one count, or remove the others"
            ),
        ));
    }
    let n = found[0].1.shard.count;
    let have: Vec<usize> = found.iter().map(|(_, m)| m.shard.index).collect();
    let missing: Vec<String> = (0..n)
        .filter(|i| !have.contains(i))
        .map(|i| Shard { index: i, count: n }.stem())
        .collect();
    if !missing.is_empty() {
        let indices: Vec<usize> = (0..n).filter(|i| !have.contains(i)).collect();
        return Err(incomplete(
            dir,
            format!(
                "{} of {n} parts missing: {}. {}",
                missing.len(),
                missing.join(", "),
                rerun_commands(dir, &indices, n)
            ),
        ));
    }
    let mut seen = vec![false; total];
    for (path, m) in &found {
        let part = dir.join(&m.part);
        let digest = file_sha256(&part).map_err(|e| {
            incomplete(
                dir,
                format!(
                    "{} names {}, which cannot be read: {e}",
                    path.display(),
                    part.display()
                ),
            )
        })?;
        if digest != m.part_sha256 {
            return Err(incomplete(
                dir,
                format!(
                    "{} does not hold the bytes its manifest names (rerun shard {}/{n})",
                    part.display(),
                    m.shard.index
                ),
            ));
        }
        for &k in &m.samples {
            if k >= seen.len() || seen[k] {
                return Err(incomplete(
                    dir,
                    format!(
                        "sample {k} appears twice or is not in the plan ({})",
                        part.display()
                    ),
                ));
            }
            seen[k] = true;
        }
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        let count = seen.iter().filter(|s| !**s).count();
        return Err(incomplete(
            dir,
            format!("{count} samples missing, the first is {k}"),
        ));
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn the_rerun_message_gives_each_schedulers_command_for_the_same_shard() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().display().to_string();
        // no shards.json: the parts ran with --shard, so Slurm gets the flag, not ids
        let m = rerun_commands(dir.path(), &[2], 4);
        assert!(
            m.contains(&format!("auv sweep PLAN --out {d} --shard 2/4")),
            "{m}"
        );
        assert!(
            m.contains("sbatch --wrap") && m.contains("no shards.json"),
            "{m}"
        );
        // an array whose first id is 1: shards 1 and 3 are array ids 2 and 4
        let layout = ShardLayout {
            count: 4,
            first_id: 1,
        };
        std::fs::write(
            dir.path().join("shards.json"),
            serde_json::to_string(&layout).unwrap(),
        )
        .unwrap();
        let m = rerun_commands(dir.path(), &[1, 3], 4);
        assert!(
            m.contains(&format!(
                "sbatch --array=2,4 examples/cluster/slurm.sh PLAN {d}"
            )),
            "{m}"
        );
        assert!(
            m.contains("kubectl create job auv-shard-3 --image=IMAGE -- auv sweep PLAN"),
            "{m}"
        );
        assert!(
            m.contains("aws batch submit-job --job-name auv-shard-1 "),
            "{m}"
        );
        assert!(m.contains(r#""--shard","3/4"]"#), "{m}");
        // a layout of another count is not this merge's: no ids from it
        let m = rerun_commands(dir.path(), &[1], 8);
        assert!(m.contains("sbatch --wrap"), "{m}");
    }

    #[test]
    fn shards_come_from_the_flag_or_the_scheduler() {
        assert_eq!(Shard::parse("2/5").unwrap(), Shard { index: 2, count: 5 });
        for bad in ["5/5", "1", "a/2", "0/0"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Shard::from_env(env(&[])).unwrap(), None);
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ];
        assert_eq!(Shard::from_env(env(&slurm)).unwrap(), Shard::new(3, 4));
        let k8s = [("JOB_COMPLETION_INDEX", "0"), ("AUV_SHARD_COUNT", "2")];
        assert_eq!(Shard::from_env(env(&k8s)).unwrap(), Shard::new(0, 2));
        let e = Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "0")])).unwrap_err();
        assert!(e.to_string().contains("AUV_SHARD_COUNT"), "{e}");
        let e = Shard::from_env(env(&[
            ("AWS_BATCH_JOB_ARRAY_INDEX", "3"),
            ("AWS_BATCH_JOB_ARRAY_SIZE", "3"),
        ]))
        .unwrap_err();
        assert!(
            e.to_string().contains("AWS_BATCH_JOB_ARRAY_SIZE = 3"),
            "{e}"
        );
        assert_eq!(Shard::new(1, 3).unwrap().samples(8), [1, 4, 7]);
        // the folder keeps the first submission's layout: a rerun of one task of four
        // (Slurm gives it a count of 1 and a first id of 1) is still shard 1 of 4
        let dir = tempfile::tempdir().unwrap();
        let task = |id: &str, count: &str, min: &str| {
            let vars = [
                ("SLURM_ARRAY_TASK_ID", id),
                ("SLURM_ARRAY_TASK_COUNT", count),
                ("SLURM_ARRAY_TASK_MIN", min),
            ];
            ArrayTask::from_env(env(&vars)).unwrap().unwrap()
        };
        let (first, layout) = task("2", "4", "0").settle(dir.path()).unwrap();
        assert_eq!((first, layout.count), (Shard { index: 2, count: 4 }, 4));
        let (rerun, _) = task("1", "1", "1").settle(dir.path()).unwrap();
        assert_eq!(rerun, Shard { index: 1, count: 4 });
        // on its own the rerun would be the whole sweep
        assert_eq!(task("1", "1", "1").shard(1, 1).unwrap(), Shard::ALL);
        let e = task("7", "1", "7").settle(dir.path()).unwrap_err();
        assert!(
            e.to_string().contains("not below the sweep's 4 shards"),
            "{e}"
        );
        assert_eq!(Shard::new(1, 3).unwrap().stem(), "part-00001-of-00003");
    }
}
