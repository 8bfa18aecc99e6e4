//! Sweep throughput (issue 16), measured in one process so the ratios are like for like:
//! one paper-adaptive sample metrics-only against the full `simulate` of the same
//! scenario (10 001 recorded rows, λ_min(Z) per row); samples/s of the benchmark plan
//! on 1 and 2 threads; and three shards plus merge against one process.
//!
//! `cargo run --release -p auv-benches --example sweep_throughput -- [SAMPLES]`
//! (default 1000 samples of `examples/sweep/remus-throughput.toml`).

use std::path::Path;
use std::time::Instant;

use sweep::{self, Plan, Shard};

fn best_of(n: usize, mut f: impl FnMut()) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn one_sample(tol: f64) {
    let text = format!("base = \"paper-adaptive\"\n[integrator]\nrtol = {tol:e}\natol = {tol:e}\n");
    let s = sim::Scenario::from_str(&text, "bench.toml").expect("scenario");
    let settings = sweep::plan::MetricSettings {
        convergence_tolerance: 0.05,
        divergence_bound: 100.0,
    };
    let metrics = best_of(3, || {
        sweep::run_metrics(&s, settings);
    });
    let full = best_of(3, || {
        sim::simulate(&s).expect("run");
    });
    println!(
        "| paper-adaptive, rtol = atol = {tol:e} | {metrics:.3} s | {full:.3} s | {:.1}× |",
        full / metrics
    );
}

fn shard_run(plan: &Plan, shard: Shard, dir: &Path, threads: usize) {
    sweep::store_plan(plan, dir).expect("plan");
    let t = Instant::now();
    let r = sweep::run_samples(plan, &shard.samples(plan.total()), threads, &|_| {}).expect("run");
    sweep::write_part(plan, shard, &r, dir, threads, t.elapsed().as_secs_f64()).expect("part");
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map_or(1000, |a| a.parse().expect("SAMPLES"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("examples/sweep/remus-throughput.toml");
    let text = std::fs::read_to_string(&path)
        .expect("plan")
        .replace("samples = 1000", &format!("samples = {n}"));
    let tmp = tempfile::tempdir().expect("tmp");
    let plan_path = tmp.path().join("plan.toml");
    std::fs::write(&plan_path, text).expect("write");
    let plan = Plan::load(&plan_path).expect("plan");

    println!("| one sample | metrics only | full simulate | ratio |\n|---|---|---|---|");
    one_sample(1e-7);
    one_sample(1e-9);

    let all: Vec<usize> = (0..plan.total()).collect();
    let sub = &all[..all.len().min(100)];
    let t1 = best_of(1, || {
        sweep::run_samples(&plan, sub, 1, &|_| {}).expect("run");
    });
    let t2 = best_of(1, || {
        sweep::run_samples(&plan, sub, 2, &|_| {}).expect("run");
    });
    println!(
        "\n| threads | samples | wall | samples/s |\n|---|---|---|---|\n| 1 | {} | {t1:.2} s | {:.2} |\n| 2 | {} | {t2:.2} s | {:.2} |",
        sub.len(),
        sub.len() as f64 / t1,
        sub.len(),
        sub.len() as f64 / t2
    );
    let one = tmp.path().join("one");
    let whole = best_of(1, || {
        shard_run(&plan, Shard::ALL, &one, 2);
        sweep::merge(&one).expect("merge");
    });
    let three = tmp.path().join("three");
    let sharded = best_of(1, || {
        for i in 0..3 {
            shard_run(&plan, Shard::new(i, 3).expect("shard"), &three, 2);
        }
        sweep::merge(&three).expect("merge");
    });
    let failed = sweep::merge(&one)
        .expect("merge")
        .manifests
        .iter()
        .map(|m| m.failed)
        .sum::<usize>();
    println!(
        "\n| {n} samples on 2 threads | wall | samples/s |\n|---|---|---|\n| one process + merge | {whole:.1} s | {:.2} |\n| 3 shards in turn + merge | {sharded:.1} s | {:.2} |\n\nsharding + merge cost: {:+.1} % ({failed} failed samples)",
        n as f64 / whole,
        n as f64 / sharded,
        100.0 * (sharded / whole - 1.0)
    );
}
