//! Sweeps across crates: shards run through each scheduler's environment merge into
//! the one-process table row for row; a diverging sample is a row, not an abort; the
//! Parquet written reads back with the parquet crate; a replayed sample reproduces its
//! metrics exactly; sensor noise reaches the controller and is seeded.

use std::path::Path;

use sweep::{self, Plan, Shard, Status, Table};

const PLAN: &str = r#"
name = "shards"
base = "paper-ideal"
samples = 4
seed = 11
[scenario]
duration = 3.0
sensor_noise = { rate = 20.0, eta_std = 0.01, nu_std = 0.01 }
[[vary.plant]]
parameters = ["m11", "m22", "d11", "d22"]
distribution = "uniform"
relative = 0.2
[vary.initial]
eta = { distribution = "normal", absolute = [0.2, 0.2, 0.2, 0.0, 0.0, 0.0] }
[[grid]]
field = "gains.kp"
scale = [0.5, 1.0]
"#;

/// The surge mass so uncertain that some drawn plants have m11 < 0: the controller,
/// designed for the nominal plant, pushes them the wrong way and they run off.
const DIVERGE_PLAN: &str = r#"
name = "diverge"
base = "paper-ideal"
samples = 6
seed = 3
[scenario]
duration = 2.0
[[vary.plant]]
parameters = ["m11"]
distribution = "normal"
relative = 2.0
"#;

fn plan_in(dir: &Path, text: &str) -> Plan {
    let path = dir.join("plan.toml");
    std::fs::write(&path, text).unwrap();
    Plan::load(&path).unwrap()
}

fn run_shard(plan: &Plan, shard: Shard, out: &Path, threads: usize) {
    sweep::store_plan(plan, out).unwrap();
    let records = sweep::run_samples(plan, &shard.samples(plan.total()), threads, &|_| {}).unwrap();
    sweep::write_part(plan, shard, &records, out, threads, 0.0).unwrap();
}

/// The merge streams: parts read a row group at a time, rows merged by sample into row
/// groups of a fixed size. Its bytes do not depend on the sharding or on the parts' groups,
/// and a part whose rows are not its manifest's samples in order is refused.
#[test]
fn the_streamed_merge_is_the_same_bytes_for_any_sharding_and_refuses_rows_out_of_order() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), PLAN);
    let (one, three) = (tmp.path().join("one"), tmp.path().join("three"));
    run_shard(&plan, Shard::ALL, &one, 2);
    sweep::store_plan(&plan, &three).unwrap();
    for i in 0..3 {
        // each part in row groups of 2
        sweep::run_part_in_groups(&plan, Shard::new(i, 3).unwrap(), &three, 1, &|_| {}, 2).unwrap();
    }
    let merged = |dir: &Path| {
        let mut bytes = Vec::new();
        sweep::merge_parts_in_groups(dir, &plan.hash, plan.total(), &mut bytes, 3).unwrap();
        bytes
    };
    let bytes = merged(&one);
    assert_eq!(merged(&three), bytes);
    let file = tmp.path().join("m.parquet");
    std::fs::write(&file, &bytes).unwrap();
    let f = sweep::ParquetFile::open(&file).unwrap();
    assert_eq!(f.groups(), 3, "8 rows in groups of 3");
    let whole = sweep::merge(&one).unwrap().table;
    let samples: Vec<i64> = (0..8).collect();
    assert_eq!(
        whole.i64s("sample").unwrap(),
        samples.iter().map(|k| Some(*k)).collect::<Vec<_>>()
    );
    let back = (0..f.groups()).map(|g| f.group(g).unwrap()).collect();
    assert_eq!(sweep::Table::concat(back).unwrap(), whole);

    // part 1 holds samples 1, 4, 7: written as 4, 1, 7 (its manifest's hash updated), the
    // merge names the part and the sample out of place
    let part = three.join("part-00001-of-00003.parquet");
    let t = sweep::Table::from_parquet(std::fs::read(&part).unwrap()).unwrap();
    let swapped = t.select(&[1, 0, 2]).to_parquet().unwrap();
    std::fs::write(&part, &swapped).unwrap();
    let m = three.join("part-00001-of-00003.manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
    manifest["part_sha256"] = codegen::sha256_hex(&swapped).into();
    std::fs::write(&m, manifest.to_string()).unwrap();
    let e = sweep::merge(&three).err().unwrap().to_string();
    assert!(
        e.contains("part-00001-of-00003.parquet: holds sample 4 where its manifest names sample 1"),
        "{e}"
    );
}

#[test]
fn three_shards_from_each_scheduler_merge_into_the_one_process_table() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), PLAN);
    let one = tmp.path().join("one");
    run_shard(&plan, Shard::ALL, &one, 2);
    let whole = sweep::merge(&one).unwrap().table;
    assert_eq!(whole.rows(), 8);

    let env: [&[(&str, &str)]; 3] = [
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ],
        &[("JOB_COMPLETION_INDEX", "1"), ("AUV_SHARD_COUNT", "3")],
        &[
            ("AWS_BATCH_JOB_ARRAY_INDEX", "2"),
            ("AWS_BATCH_JOB_ARRAY_SIZE", "3"),
        ],
    ];
    let three = tmp.path().join("three");
    let mut shards = Vec::new();
    for vars in env {
        let shard = Shard::from_env(|k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        })
        .unwrap()
        .unwrap();
        shards.push(shard.index);
        // one thread here, two above: the thread count must not matter
        run_shard(&plan, shard, &three, 1);
    }
    assert_eq!(shards, [0, 1, 2]);
    let merged = sweep::merge(&three).unwrap();
    assert_eq!(
        merged.table, whole,
        "merged shards differ from the one-process table"
    );
    assert_eq!(
        merged.table.to_parquet().unwrap(),
        whole.to_parquet().unwrap()
    );
    assert_eq!(merged.manifests.len(), 3);
    // sample k belongs to shard k mod 3
    assert_eq!(merged.manifests[1].samples, [1, 4, 7]);

    // a rerun shard is idempotent; a missing part is named
    run_shard(&plan, Shard::new(1, 3).unwrap(), &three, 2);
    assert_eq!(sweep::merge(&three).unwrap().table, whole);
    std::fs::remove_file(three.join("part-00002-of-00003.manifest.json")).unwrap();
    let e = sweep::merge(&three).err().unwrap().to_string();
    assert!(e.contains("part-00002-of-00003"), "{e}");
    // a part from another plan is refused by name
    let other = plan_in(
        &tmp.path().join("..").join(tmp.path().file_name().unwrap()),
        &PLAN.replace("seed = 11", "seed = 12"),
    );
    assert!(sweep::store_plan(&other, &three).is_err());
}

#[test]
fn a_part_written_a_row_group_at_a_time_merges_to_the_same_table() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), PLAN);
    let whole = tmp.path().join("whole");
    run_shard(&plan, Shard::ALL, &whole, 2);
    let in_threes = |dir: &Path, threads: usize| {
        sweep::store_plan(&plan, dir).unwrap();
        sweep::run_part_in_groups(&plan, Shard::ALL, dir, threads, &|_| {}, 3).unwrap()
    };
    let grouped = tmp.path().join("grouped");
    // 8 samples in groups of 3: three row groups, the last short
    let m = in_threes(&grouped, 2);
    assert_eq!(m.samples, (0..8).collect::<Vec<_>>());
    let bytes = std::fs::read(grouped.join(&m.part)).unwrap();
    assert_eq!(codegen::sha256_hex(&bytes), m.part_sha256);
    let reader =
        parquet::file::reader::SerializedFileReader::new(bytes::Bytes::from(bytes)).unwrap();
    assert_eq!(
        parquet::file::reader::FileReader::num_row_groups(&reader),
        3
    );
    let (a, b) = (
        sweep::merge(&whole).unwrap(),
        sweep::merge(&grouped).unwrap(),
    );
    assert_eq!(a.table.to_parquet().unwrap(), b.table.to_parquet().unwrap());
    // the same bytes on one thread
    let m1 = in_threes(&tmp.path().join("again"), 1);
    assert_eq!(m1.part_sha256, m.part_sha256);
}

#[test]
fn a_diverging_sample_is_a_row_with_its_time_and_the_sweep_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), DIVERGE_PLAN);
    let records =
        sweep::run_samples(&plan, &(0..plan.total()).collect::<Vec<_>>(), 2, &|_| {}).unwrap();
    assert_eq!(records.len(), 6);
    let diverged: Vec<_> = records
        .iter()
        .filter(|r| r.metrics.status.failed())
        .collect();
    assert!(records.iter().any(|r| r.metrics.status == Status::Diverged));
    assert!(
        !diverged.is_empty(),
        "{:?}",
        records.iter().map(|r| r.metrics.status).collect::<Vec<_>>()
    );
    for r in &diverged {
        let t = r.metrics.status_time.unwrap();
        assert!(t > 0.0 && t < 2.0, "{t}");
        assert!(r.metrics.message.contains("t ="), "{}", r.metrics.message);
        assert!(r.metrics.completed.is_none());
    }
    assert!(records.iter().any(|r| !r.metrics.status.failed()));
    let table = sweep::records_table(&plan, &records);
    let back = Table::from_parquet(table.to_parquet().unwrap()).unwrap();
    let st = back.strs("status").unwrap();
    let time = back.f64s("status_time").unwrap();
    for (k, r) in records.iter().enumerate() {
        assert_eq!(st[k], r.metrics.status.as_str());
        assert_eq!(time[k], r.metrics.status_time);
    }
}

/// The budget plan: runs of 2 to 16 s, so some samples need far more steps than
/// others.
fn budget_plan(dir: &Path, budget: &str) -> Plan {
    plan_in(
        dir,
        &format!(
            r#"
name = "budget"
base = "paper-ideal"
samples = 1
seed = 5
[scenario]
duration = 4.0
integrator = {{ {budget} }}
[[grid]]
field = "duration"
scale = [0.5, 1.0, 2.0, 4.0]
"#
        ),
    )
}

#[test]
fn a_sample_past_the_work_budget_is_a_row_with_its_status_and_the_shard_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let all = |plan: &Plan| {
        sweep::run_samples(plan, &(0..plan.total()).collect::<Vec<_>>(), 2, &|_| {}).unwrap()
    };
    let free = all(&budget_plan(tmp.path(), "method = \"radau5\""));
    let work: Vec<u64> = free
        .iter()
        .map(|r| r.metrics.rhs_evaluations.unwrap())
        .collect();
    let (lo, hi) = (*work.iter().min().unwrap(), *work.iter().max().unwrap());
    assert!(hi > lo + 200, "the grid does not spread the work: {work:?}");
    let limit = (lo + hi) / 2;
    let plan = budget_plan(
        tmp.path(),
        &format!("method = \"radau5\", max_rhs_evaluations = {limit}"),
    );
    let limited = all(&plan);
    // the budget is checked before each attempt, and one pass of the step loop costs at
    // most 3·14 + 3 evaluations (a cold Radau start's Newton iterations, the second
    // error estimate, the new end point, a breakpoint's fresh derivative)
    for (r, w) in limited.iter().zip(&work) {
        let m = &r.metrics;
        if *w < limit {
            assert_eq!(m.status, Status::Ok, "{w} of {limit}: {}", m.message);
            assert_eq!(
                m, &free[r.index].metrics,
                "a budget that is not reached changes nothing"
            );
        } else if *w > limit + 45 {
            assert_eq!(m.status, Status::BudgetExceeded, "{w} of {limit}");
            let t = m.status_time.unwrap();
            assert!(t > 0.0 && t < 16.0, "{t}");
            assert!(
                m.message.contains("`integrator.max_rhs_evaluations` = ")
                    && m.message.contains(&limit.to_string()),
                "{}",
                m.message
            );
        }
    }
    assert!(
        limited
            .iter()
            .any(|r| r.metrics.status == Status::BudgetExceeded)
    );
    assert!(limited.iter().any(|r| r.metrics.status == Status::Ok));
    // the shard completes and the table says which samples ran out, the same bytes again
    let out = tmp.path().join("out");
    run_shard(&plan, Shard::ALL, &out, 2);
    let table = sweep::merge(&out).unwrap().table;
    let st = table.strs("status").unwrap();
    for (k, r) in limited.iter().enumerate() {
        assert_eq!(st[k], r.metrics.status.as_str());
    }
    assert_eq!(table, sweep::records_table(&plan, &all(&plan)));
    // a budget that is not a whole number is refused by field
    let path = tmp.path().join("bad.toml");
    std::fs::write(
        &path,
        "name = \"b\"\nbase = \"paper-ideal\"\nsamples = 1\nseed = 1\n[scenario]\nintegrator = { max_steps = 2.5 }\n",
    )
    .unwrap();
    let e = Plan::load(&path).err().unwrap().to_string();
    assert!(
        e.contains("integrator.max_steps") && e.contains("whole number"),
        "{e}"
    );
}

#[test]
fn parquet_reads_back_and_a_replay_reproduces_the_metrics_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), PLAN);
    let out = tmp.path().join("out");
    run_shard(&plan, Shard::ALL, &out, 2);
    let bytes = std::fs::read(out.join("part-00000-of-00001.parquet")).unwrap();
    let table = Table::from_parquet(bytes).unwrap();
    let k = 5;
    let again = sweep::run_sample(&sweep::load_plan(&out).unwrap(), k).unwrap();
    let row = sweep::records_table(&plan, std::slice::from_ref(&again));
    assert_eq!(table.select(&[k]), row);
    // the columns carry what was asked for
    let m11 = table.f64s("plant.m11").unwrap()[k].unwrap();
    assert_eq!(m11, again.values[0]);
    assert!(table.f64s("rms_position_error").unwrap()[k].unwrap() > 0.0);
    assert!(table.i64s("noise_seed").unwrap()[k].is_some());
    // and the sample's scenario text, run by `simulate`, is the same closed loop
    let s = sim::Scenario::from_str(
        &plan.sample(k).unwrap().scenario_text().unwrap(),
        "replay.toml",
    )
    .unwrap();
    let full = sim::simulate(&s).unwrap();
    let c = again.metrics.completed.unwrap();
    assert_eq!(full.summary.tracking.peak_abs_tau, c.peak_abs_tau);
    assert_eq!(
        full.summary.stats.steps_accepted,
        again.metrics.steps_accepted.unwrap()
    );
}

#[test]
fn sensor_noise_reaches_the_controller_and_is_seeded() {
    let run = |noise: &str| {
        let text = format!("base = \"paper-ideal\"\nduration = 5.0\n{noise}");
        sim::simulate(&sim::Scenario::from_str(&text, "noise.toml").unwrap()).unwrap()
    };
    let clean = run("");
    let zero = run("[sensor_noise]\nrate = 20.0\nseed = 1\n");
    let a = run("[sensor_noise]\nrate = 20.0\neta_std = 0.05\nnu_std = 0.05\nseed = 1\n");
    let b = run("[sensor_noise]\nrate = 20.0\neta_std = 0.05\nnu_std = 0.05\nseed = 1\n");
    let c = run("[sensor_noise]\nrate = 20.0\neta_std = 0.05\nnu_std = 0.05\nseed = 2\n");
    let rms = |r: &sim::RunOutput| r.summary.tracking.rms_position_error;
    // zero noise: the same run up to the integrator's tolerance (steps end on the samples)
    assert!(
        (rms(&zero) - rms(&clean)).abs() < 1e-6 * rms(&clean),
        "{} {}",
        rms(&zero),
        rms(&clean)
    );
    assert!(
        zero.summary.stats.steps_accepted >= 100,
        "one step per sample at least"
    );
    assert_eq!(a.rows, b.rows, "the same seed must give the same run");
    assert_ne!(a.rows, c.rows);
    // the plant moves with what the controller commanded from the noisy measurement:
    // the commanded force jumps between samples, which the noise-free run never does
    let tau = |r: &sim::RunOutput| r.column("tau1").unwrap();
    let jumps = |v: &[f64]| {
        v.windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        jumps(&tau(&a)) > 10.0 * jumps(&tau(&clean)),
        "{} {}",
        jumps(&tau(&a)),
        jumps(&tau(&clean))
    );
    // a negative standard deviation is refused by name
    let e = sim::Scenario::from_str(
        "base = \"paper-ideal\"\n[sensor_noise]\nrate = 1.0\neta_std = [0,0,-1,0,0,0]\n",
        "n.toml",
    )
    .unwrap_err();
    assert!(e.to_string().contains("sensor_noise.eta_std[2]"), "{e}");
}

/// The sweep report is a library (`sweep::report`), so its numbers are checked here
/// against the merged table: the failure count, every failed sample with its replay
/// command, and the figures; the tube section draws the bound it is given.
#[test]
fn the_sweep_report_states_what_the_merged_table_holds() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = plan_in(tmp.path(), DIVERGE_PLAN);
    let out = tmp.path().join("sw");
    run_shard(&plan, Shard { index: 0, count: 1 }, &out, 2);
    let merged = sweep::merge(&out).unwrap();
    let status = merged.table.strs("status").unwrap().to_vec();
    let failed: Vec<usize> = (0..status.len())
        .filter(|&k| Status::parse(&status[k]).unwrap().failed())
        .collect();
    assert!(!failed.is_empty() && failed.len() < 6, "{status:?}");
    let mut report =
        sweep::report::Report::new(&merged.plan, &merged.manifests, &merged.table, &out).unwrap();
    // the report read a column at a time from the merged file says the same
    let file = tmp.path().join("merged.parquet");
    std::fs::write(&file, merged.table.to_parquet().unwrap()).unwrap();
    let columns = sweep::ParquetFile::open(&file).unwrap();
    let from_file =
        sweep::report::Report::new(&merged.plan, &merged.manifests, &columns, &out).unwrap();
    assert_eq!(from_file.markdown(), report.markdown());
    assert_eq!(from_file.html(), report.html());
    assert!(
        report
            .headline()
            .starts_with(&format!("{} of 6 samples failed", failed.len())),
        "{}",
        report.headline()
    );
    let md = report.markdown();
    assert!(md.starts_with("# Sweep `diverge`"), "{md}");
    let samples = merged.table.i64s("sample").unwrap();
    for &k in &failed {
        let replay = format!("--sample {}", samples[k].unwrap());
        assert!(
            md.contains(&replay),
            "no replay command for sample {}",
            samples[k].unwrap()
        );
    }
    report.add_tube(
        "2 samples in the box, none above the bound.",
        &[0.01, 0.02],
        0.05,
    );
    let files = report.figure_files();
    let tube = files
        .iter()
        .find(|(f, _)| f == "figures/tube.svg")
        .expect("tube figure");
    assert!(tube.1.contains("proved bound"));
    assert!(
        report.html().contains("<svg") && report.markdown().contains("## Against the robust tube")
    );
}

/// A plan over a model file that is not compiled: the file is read, parsed and derived
/// once, when the plan is loaded; the samples share those kernels. With the file gone
/// after loading, every sample still runs, to the same bytes.
#[test]
fn a_sweep_reads_its_model_file_once_not_per_sample() {
    let tmp = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let model = tmp.path().join("remus-copy.toml");
    let text = std::fs::read_to_string(root.join("models/remus.toml")).unwrap();
    // one more line: other bytes than the compiled model's, so it is interpreted
    std::fs::write(&model, text + "\n# a user's copy\n").unwrap();
    let plan_text = format!(
        r#"
name = "interpreted"
base = "paper-ideal"
samples = 3
seed = 5
[scenario]
duration = 1.0
model = {:?}
[[vary.plant]]
parameters = ["m11"]
distribution = "uniform"
relative = 0.1
"#,
        model.display().to_string()
    );
    let plan = plan_in(tmp.path(), &plan_text);
    assert!(
        !plan.base().model().compiled(),
        "the copy must be interpreted"
    );
    let all: Vec<usize> = (0..plan.total()).collect();
    let with_file = sweep::run_samples(&plan, &all, 1, &|_| {}).unwrap();
    std::fs::remove_file(&model).unwrap();
    let without_file = sweep::run_samples(&plan, &all, 2, &|_| {}).unwrap();
    assert!(
        with_file
            .iter()
            .all(|r| matches!(r.metrics.status, Status::Ok | Status::LeftRegion)),
        "{:?}",
        with_file
            .iter()
            .map(|r| &r.metrics.status)
            .collect::<Vec<_>>()
    );
    let bytes = |records: &[sweep::SampleRecord]| {
        sweep::records_table(&plan, records).to_parquet().unwrap()
    };
    assert_eq!(bytes(&with_file), bytes(&without_file));
}
