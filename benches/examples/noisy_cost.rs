//! What a noisy sweep sample costs against a noiseless one at the same metric accuracy
//! (issue 29): samples of `examples/sweep/remus-robustness.toml`, each run with its
//! sensor noise and without, at a ladder of tolerances; every recorded metric compared
//! with the same sample at rtol = atol = 1e-9.
//!
//! `cargo run --release -p auv-benches --example noisy_cost -- [SAMPLES] [METHOD] [TOLS] [noisy|noiseless]`
//! (default 4 samples, radau5, tolerances 1e-5,1e-6,1e-7,1e-8, both).
//!
//! `… --example noisy_cost -- throughput SAMPLES THREADS [METHOD]`: the plan's first
//! SAMPLES samples as the sweep runs them (its own method unless METHOD is given), wall
//! time and samples/s.

use std::path::Path;
use std::time::Instant;

use sweep::metrics::SampleMetrics;
use sweep::{self, Plan};

/// Every recorded metric of a completed sample, in a fixed order.
fn metric_values(m: &SampleMetrics) -> Vec<f64> {
    let c = m.completed.as_ref().expect("completed");
    let mut v = vec![c.rms_position_error, c.max_position_error, c.rms_tau];
    v.extend(c.max_abs_error);
    v.extend(c.peak_abs_tau);
    v.push(c.convergence_time.unwrap_or(f64::NAN));
    v.extend(c.estimate_errors.clone().unwrap_or_default());
    v.push(c.lambda_min_z_final.unwrap_or(0.0));
    v.push(m.max_velocity_fraction);
    v.push(m.max_pitch_fraction);
    v
}

/// Names of [`metric_values`] (estimate errors numbered).
fn metric_name(i: usize, n_estimates: usize) -> String {
    let fixed = ["rms_position_error", "max_position_error", "rms_tau"];
    match i {
        0..3 => fixed[i].into(),
        3..9 => format!("max_abs_error.{}", i - 3),
        9..15 => format!("peak_abs_tau.{}", i - 9),
        15 => "convergence_time".into(),
        _ if i < 16 + n_estimates => format!("estimate_error.{}", i - 16),
        _ => [
            "lambda_min_z_final",
            "max_velocity_fraction",
            "max_pitch_fraction",
        ][i - 16 - n_estimates]
            .into(),
    }
}

/// Metrics below this size (m, rad, N, or a relative estimate error) are compared
/// absolutely: a noiseless run's tracking error on the window is ~1e-7 m, where a
/// relative difference measures the tolerance, not the metric.
const FLOOR: f64 = 1e-6;

/// Largest relative difference over the metrics (absolute below [`FLOOR`]), and which
/// metric it is.
fn worst_relative(a: &SampleMetrics, reference: &SampleMetrics) -> (f64, String) {
    let n_est = reference
        .completed
        .as_ref()
        .and_then(|c| c.estimate_errors.as_ref())
        .map_or(0, Vec::len);
    metric_values(a)
        .iter()
        .zip(metric_values(reference))
        .map(|(x, r)| (x - r).abs() / r.abs().max(FLOOR))
        .enumerate()
        .fold((0.0, String::new()), |(w, name), (i, e)| {
            if e > w {
                (e, metric_name(i, n_est))
            } else {
                (w, name)
            }
        })
}

fn run(
    spec: &sim::ScenarioSpec,
    noisy: bool,
    method: &str,
    tol: f64,
    settings: sweep::plan::MetricSettings,
) -> (SampleMetrics, f64) {
    let mut t = spec.clone();
    if !noisy {
        t.sensor_noise = None;
    }
    t.integrator = Some(sim::scenario::spec::IntegratorSpec {
        method: Some(method.to_string()),
        rtol: Some(tol),
        atol: Some(tol),
        ..Default::default()
    });
    let s =
        sim::Scenario::from_spec(t, "", "noisy_cost.toml", &Default::default()).expect("scenario");
    let start = Instant::now();
    let m = sweep::run_metrics(&s, settings);
    (m, start.elapsed().as_secs_f64())
}

/// The plan's first `n` samples on `threads` threads, as `auv sweep` runs them.
fn throughput(plan_path: &Path, mut args: impl Iterator<Item = String>) {
    let n: usize = args.next().map_or(100, |a| a.parse().expect("SAMPLES"));
    let threads: usize = args.next().map_or(2, |a| a.parse().expect("THREADS"));
    let mut text = std::fs::read_to_string(plan_path).expect("plan");
    assert!(
        text.contains("\nsamples = 100\n"),
        "the plan no longer has `samples = 100`"
    );
    text = text.replace("\nsamples = 100\n", &format!("\nsamples = {n}\n"));
    if let Some(m) = args.next() {
        let method = "method = \"rosenbrock\"";
        assert!(text.contains(method), "the plan no longer names {method}");
        text = text.replace(method, &format!("method = \"{m}\""));
    }
    let tmp = tempfile::tempdir().expect("tmp");
    let path = tmp.path().join("plan.toml");
    std::fs::write(&path, &text).expect("write");
    let plan = Plan::load(&path).expect("plan");
    let samples: Vec<usize> = (0..plan.total()).collect();
    let start = Instant::now();
    let records = sweep::run_samples(&plan, &samples, threads, &|_| {}).expect("run");
    let wall = start.elapsed().as_secs_f64();
    let failed = records.iter().filter(|r| r.metrics.status.failed()).count();
    println!(
        "| {n} | {threads} | {wall:.1} s | {:.2} | {failed} failed |",
        n as f64 / wall
    );
}

fn main() {
    let mut args = std::env::args().skip(1).peekable();
    if args.peek().map(String::as_str) == Some("throughput") {
        args.next();
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        return throughput(&root.join("examples/sweep/remus-robustness.toml"), args);
    }
    let n: usize = args.next().map_or(4, |a| a.parse().expect("SAMPLES"));
    let method = args.next().unwrap_or_else(|| "radau5".into());
    let tols: Vec<f64> = args.next().map_or(vec![1e-5, 1e-6, 1e-7, 1e-8], |a| {
        a.split(',')
            .map(|x| x.parse().expect("TOLERANCES"))
            .collect()
    });
    let modes: Vec<bool> = match args.next().as_deref() {
        Some("noisy") => vec![true],
        Some("noiseless") => vec![false],
        _ => vec![false, true],
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let plan = Plan::load(&root.join("examples/sweep/remus-robustness.toml")).expect("plan");
    let settings = plan.metrics;
    println!(
        "| sample | noise | rtol | wall | steps | rhs | worst relative metric error |\n|---|---|---|---|---|---|---|"
    );
    for k in 0..n {
        let spec = plan.sample(k).expect("sample");
        for &noisy in &modes {
            let (reference, _) = run(&spec.spec, noisy, "radau5", 1e-10, settings);
            for &tol in &tols {
                let (m, wall) = run(&spec.spec, noisy, &method, tol, settings);
                let (worst, which) = worst_relative(&m, &reference);
                println!(
                    "| {k} | {noisy} | {tol:e} | {wall:.3} s | {:?} | {:?} | {worst:.2e} ({which}) |",
                    m.steps_accepted.unwrap_or(0),
                    m.rhs_evaluations.unwrap_or(0),
                );
            }
        }
    }
}
