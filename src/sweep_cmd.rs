//! `auv sweep`: run a plan's samples (all of them, or one shard of an array job), merge
//! the shards' parts into one table and report, and replay one sample in full.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sim::output::AtomicFile;
use sweep::{Plan, SampleRecord, Shard};

/// `auv sweep PLAN --out DIR`.
pub struct RunRequest<'a> {
    /// Plan file.
    pub plan: &'a Path,
    /// Sweep folder.
    pub out: &'a Path,
    /// `--shard I/N` (else the scheduler's environment, else the whole sweep).
    pub shard: Option<&'a str>,
    /// Threads (0: one per core).
    pub threads: usize,
    /// No progress bar.
    pub quiet: bool,
    /// A certificate whose robust tube the merged samples are checked against.
    pub tube: Option<&'a Path>,
}

fn progress(quiet: bool, len: usize) -> ProgressBar {
    let b = ProgressBar::with_draw_target(
        Some(len as u64),
        if quiet || !std::io::stderr().is_terminal() {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    b.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} samples, {per_sec}, {eta} left")
            .expect("style")
            .progress_chars("=> "),
    );
    b
}

/// Run a plan (or one shard of it) and write its part; a whole sweep in one process is
/// merged and reported at once.
pub fn run(req: &RunRequest) -> Result<ExitCode> {
    if sweep::actuated::ActuatedPlan::is_actuated_plan(req.plan) {
        return run_actuated(req);
    }
    let plan = Plan::load(req.plan)?;
    sweep::store_plan(&plan, req.out)?;
    let shard = settle_shard(req)?;
    let samples = shard.samples(plan.total());
    let threads = if req.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        req.threads
    };
    let bar = progress(req.quiet, samples.len());
    let failures = AtomicUsize::new(0);
    let done = |r: &SampleRecord| {
        if r.metrics.status.failed() {
            failures.fetch_add(1, Ordering::Relaxed);
        }
        bar.set_message(format!("{} failed", failures.load(Ordering::Relaxed)));
        bar.inc(1);
    };
    // a row group at a time: the shard's memory does not grow with its samples
    let m = sweep::run_part(&plan, shard, req.out, threads, &done)?;
    let wall = m.wall_time_seconds;
    bar.finish_and_clear();
    if !req.quiet {
        println!(
            "shard {}/{}: {} samples in {wall:.1} s ({:.2} samples/s on {threads} threads), {} failed, {} left the certified region -> {}",
            shard.index,
            shard.count,
            samples.len(),
            samples.len() as f64 / wall.max(1e-9),
            m.failed,
            m.left_region,
            req.out.join(&m.part).display()
        );
    }
    if shard.count == 1 {
        return merge(req.out, req.quiet, req.tube);
    }
    print_merge_hint(req);
    Ok(ExitCode::SUCCESS)
}

fn print_merge_hint(req: &RunRequest) {
    if !req.quiet {
        println!(
            "when every shard has finished: auv sweep merge {}",
            req.out.display()
        );
    }
}

/// This run's shard: `--shard I/N`, else the scheduler's array task settled against the
/// sweep folder's layout (`shards.json`), else the whole sweep.
fn settle_shard(req: &RunRequest) -> Result<Shard> {
    Ok(match req.shard {
        Some(s) => Shard::parse(s)?,
        None => match sweep::ArrayTask::from_env(|k| std::env::var(k).ok())? {
            // the folder's layout, not this submission's task count, sets the shard count
            Some(task) => {
                let (shard, layout) = task.settle(req.out)?;
                if (layout.count, layout.first_id) != (task.count, task.first) && !req.quiet {
                    println!(
                        "{} = {}: this submission has {} task(s) from id {}, the sweep in {} has {} shards from id {} (shards.json): running shard {}/{}",
                        task.source,
                        task.id,
                        task.count,
                        task.first,
                        req.out.display(),
                        layout.count,
                        layout.first_id,
                        shard.index,
                        shard.count
                    );
                }
                shard
            }
            None => Shard::ALL,
        },
    })
}

/// Why `--tube` is refused for an actuated vehicle's plan.
const NO_TUBE: &str = "--tube checks samples against a robust tube of the paper's controllers; an actuated vehicle's plan has none";

/// `auv sweep PLAN` for a closed loop of an actuated vehicle (docs/sweep.md, "Actuated
/// vehicles"): this shard's samples (all of them without sharding) into a part, and the
/// whole sweep merged at once into `sweep.parquet`, `sweep.csv` and `sweep.md`.
fn run_actuated(req: &RunRequest) -> Result<ExitCode> {
    if req.tube.is_some() {
        bail!("{}: {NO_TUBE}", req.plan.display());
    }
    let plan = sweep::actuated::ActuatedPlan::load(req.plan)?;
    plan.store(req.out)?;
    let shard = settle_shard(req)?;
    let start = Instant::now();
    let (table, threads) = plan.run_shard_on(shard, req.threads)?;
    let wall = start.elapsed().as_secs_f64();
    let m = plan.write_part(shard, &table, req.out, threads, wall)?;
    if !req.quiet {
        println!(
            "{}: shard {}/{}: {} samples in {wall:.2} s on {threads} threads, {} failed -> {}",
            plan.name,
            shard.index,
            shard.count,
            m.samples.len(),
            m.failed,
            req.out.join(&m.part).display()
        );
    }
    if shard.count == 1 {
        return merge_actuated(req.out, req.quiet);
    }
    print_merge_hint(req);
    Ok(ExitCode::SUCCESS)
}

/// Write every `(name, bytes)` into `dir`: each staged to a temporary file first, then all
/// renamed, so a failure leaves none of them half-written.
fn write_all_or_none(dir: &Path, files: &[(String, Vec<u8>)]) -> Result<()> {
    write_all_or_none_with(dir, files, Vec::new())
}

/// [`write_all_or_none`], with files already `staged` committed together with them.
fn write_all_or_none_with(
    dir: &Path,
    files: &[(String, Vec<u8>)],
    mut staged: Vec<AtomicFile>,
) -> Result<()> {
    for (name, data) in files {
        let mut f = AtomicFile::create(&dir.join(name))?;
        f.write_all(data)?;
        staged.push(f);
    }
    for f in staged {
        f.commit()?;
    }
    Ok(())
}

/// Merge an actuated plan's parts into `sweep.parquet`, `sweep.csv` and `sweep.md`, each
/// written whole or not at all; exit 1 when a sample failed.
fn merge_actuated(dir: &Path, quiet: bool) -> Result<ExitCode> {
    let plan = sweep::actuated::ActuatedPlan::load_stored(dir)?;
    let table = plan.merge(dir)?;
    write_all_or_none(
        dir,
        &[
            ("sweep.parquet".into(), table.to_parquet()?),
            (
                "sweep.csv".into(),
                sweep::actuated::to_csv(&table).into_bytes(),
            ),
            ("sweep.md".into(), plan.markdown(&table).into_bytes()),
        ],
    )?;
    let failed = sweep::actuated::failed_rows(&table);
    if !quiet {
        println!(
            "{}: {} samples, {failed} failed -> {}",
            plan.name,
            plan.samples,
            dir.join("sweep.md").display()
        );
    }
    Ok(match failed {
        0 => ExitCode::SUCCESS,
        _ => ExitCode::FAILURE,
    })
}

/// `auv sweep merge DIR`: check the parts, write `sweep.parquet`, `sweep.md`, `sweep.html`.
pub fn merge(dir: &Path, quiet: bool, tube: Option<&Path>) -> Result<ExitCode> {
    if sweep::actuated::ActuatedPlan::is_stored_in(dir) {
        if tube.is_some() {
            bail!("{}: {NO_TUBE}", dir.display());
        }
        return merge_actuated(dir, quiet);
    }
    let plan = sweep::load_plan(dir)?;
    // the merged table streams into a staged sweep.parquet, which the report and the tube
    // check read back a column (a row group) at a time: nothing holds the whole table
    let mut parquet = AtomicFile::create(&dir.join("sweep.parquet"))?;
    let manifests = sweep::merge_parts_into(dir, &plan.hash, plan.total(), &mut parquet)?;
    std::io::Write::flush(&mut parquet)?;
    let table = sweep::ParquetFile::open(parquet.staged_path())?;
    let mut report = sweep::report::Report::new(&plan, &manifests, &table, dir)?;
    let against = match tube {
        Some(file) => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("{}: cannot read", file.display()))?;
            let claim =
                verify::certify::TubeClaim::from_certificate(&text, &file.display().to_string())?;
            Some(claim.check_sweep_file(&plan, &table)?)
        }
        None => None,
    };
    if let Some(a) = &against {
        report.add_tube(
            &a.summary(),
            &a.covered_errors,
            a.claim.position_error_bound,
        );
    }
    let mut files = vec![
        ("sweep.md".to_string(), report.markdown().into_bytes()),
        ("sweep.html".to_string(), report.html().into_bytes()),
    ];
    for (name, svg) in report.figure_files() {
        files.push((name, svg.into_bytes()));
    }
    std::fs::create_dir_all(dir.join("figures"))?;
    drop(table);
    write_all_or_none_with(dir, &files, vec![parquet])?;
    if !quiet {
        println!("{}", report.headline());
        println!(
            "wrote {}, {} and {}",
            dir.join("sweep.parquet").display(),
            dir.join("sweep.md").display(),
            dir.join("sweep.html").display()
        );
    }
    if let Some(a) = &against {
        if !quiet {
            println!("{}", a.markdown().trim().replace("\n\n", "\n"));
        }
        if let Some(&(k, e)) = a.exceeded.first() {
            return Err(verify::VerifyError::Inconsistent {
                scenario: format!("sweep sample {k}"),
                claim: format!(
                    "the robust tube of {} ({})",
                    a.claim.file, a.claim.description
                ),
                claimed: a.claim.position_error_bound,
                observed: e,
                at: a.claim.from_time,
            }
            .into());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `auv sweep replay DIR --sample k --out RUN`: sample `k` as a full `simulate` run
/// (time series, summary), its scenario file, and its metrics checked against the sweep's.
pub fn replay(dir: &Path, sample: usize, out: &Path, quiet: bool) -> Result<ExitCode> {
    if sweep::actuated::ActuatedPlan::is_stored_in(dir) {
        return replay_actuated(dir, sample, out, quiet);
    }
    let plan = sweep::load_plan(dir)?;
    let spec = plan.sample(sample)?;
    let text = spec.scenario_text()?;
    let file = format!("{} (sample {sample})", dir.join("plan.toml").display());
    let scenario = sim::Scenario::from_spec(spec.spec.clone(), &text, &file, &Default::default())?;
    let record = sweep::run_sample(&plan, sample)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let stage = tempfile::Builder::new()
        .prefix(".replay-")
        .tempdir_in(out)
        .with_context(|| format!("creating a staging folder in {}", out.display()))?;
    // the full run may fail where the sample failed: the metrics say so, and the
    // time series up to there is not written (a failed run leaves no partial files)
    let full = sim::simulate_into(&scenario, stage.path());
    let row = sweep::records_table(&plan, std::slice::from_ref(&record));
    let json = serde_json::json!({
        "sample": sample,
        "status": record.metrics.status.as_str(),
        "metrics": record.metrics,
        "values": plan.value_columns().iter().zip(&record.values).map(|(c, v)| (c.clone(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
    });
    std::fs::write(stage.path().join("scenario.toml"), &text)?;
    std::fs::write(
        stage.path().join("metrics.json"),
        crate::json_text(&json)? + "\n",
    )?;
    move_staged(stage.path(), out)?;
    let what = format!(
        "{} ({})",
        record.metrics.status.as_str(),
        match &full {
            Ok(_) => format!("full run in {}", out.display()),
            Err(e) => format!("the full run stopped: {e}"),
        }
    );
    replay_verdict(dir, &row, sample, &what, quiet)
}

/// Compare a replayed sample's row with the sweep's, say so, and fail when they differ.
fn replay_verdict(
    dir: &Path,
    row: &sweep::Table,
    sample: usize,
    what: &str,
    quiet: bool,
) -> Result<ExitCode> {
    let verdict = sweep::compare_with_sweep(dir, row, sample)?;
    if !quiet {
        println!("sample {sample}: {what}; {verdict}");
    }
    if matches!(verdict, sweep::ReplayComparison::Differs { .. }) {
        bail!("the replayed metrics of sample {sample} differ from the sweep's: {verdict}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Move every file of the staging folder `stage` into `out`.
fn move_staged(stage: &Path, out: &Path) -> Result<()> {
    let names: Vec<PathBuf> = std::fs::read_dir(stage)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    for p in names {
        let name = p.file_name().context("file name")?;
        std::fs::rename(&p, out.join(name))?;
    }
    Ok(())
}

/// `auv sweep replay` of an actuated plan's sample: its full run (`timeseries.csv`,
/// `summary.json`) and scenario file, and its row checked against the sweep's. A sample
/// whose run fails writes nothing and says why.
fn replay_actuated(dir: &Path, sample: usize, out: &Path, quiet: bool) -> Result<ExitCode> {
    let plan = sweep::actuated::ActuatedPlan::load_stored(dir)?;
    if sample >= plan.samples {
        bail!(
            "--sample {sample}: the plan in {} has samples 0 to {}",
            dir.display(),
            plan.samples - 1
        );
    }
    let (_, text) = plan.scenario_text(sample)?;
    let (_, scenario) = plan.scenario(sample)?;
    let row = plan.run_samples(&[sample]);
    let full = sim::actuated::closed_loop::simulate(&scenario);
    if let Ok(run) = &full {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let stage = tempfile::Builder::new()
            .prefix(".replay-")
            .tempdir_in(out)
            .with_context(|| format!("creating a staging folder in {}", out.display()))?;
        run.write(stage.path())?;
        std::fs::write(stage.path().join("scenario.toml"), &text)?;
        move_staged(stage.path(), out)?;
    }
    let what = match &full {
        Ok(_) => format!("full run in {}", out.display()),
        Err(e) => format!("the full run stopped (nothing written): {e}"),
    };
    replay_verdict(dir, &row, sample, &what, quiet)
}
