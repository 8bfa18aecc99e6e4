//! Identification speed (issue 28): a 1-hour BlueROV2 log at 50 Hz (180 000 rows,
//! simulated here from `tests/fixtures/identify/bluerov2-excited.toml` made 3600 s long)
//! through `auv identify`'s stages — reading the CSV, the filtered equations, the robust
//! fit with its covariance — each the best of three runs in this process, the total
//! against reading alone (the floor any tool pays), and the peak resident memory.
//!
//! `cargo run --release -p auv-benches --example identify_speed -- [SECONDS] [THREADS]`
//! (default 3600 s; threads default to one per core).

use std::time::Instant;

use identify::filter::Equations;
use identify::{Log, Options};

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..n {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(v);
    }
    (best, out.expect("n > 0"))
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|k| k.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().map_or(3600.0, |s| s.parse().expect("SECONDS"));
    if let Some(t) = args.next() {
        let threads: usize = t.parse().expect("THREADS");
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .expect("pool");
    }
    let fixture = include_str!("../../tests/fixtures/identify/bluerov2-excited.toml");
    let text = fixture
        .replace("duration = 120.0", &format!("duration = {seconds:?}"))
        .replace("output_interval = 0.01", "output_interval = 0.02")
        .replace("settle_time = 60.0", "settle_time = 0.0");
    let s = sim::Scenario::from_str(&text, "identify-speed.toml").expect("scenario");
    let dir = tempfile::tempdir().expect("temp dir");
    sim::simulate_into(&s, dir.path()).expect("simulate");
    let path = dir.path().join("timeseries.csv");
    let before = peak_rss_mb();
    let model = sim::model::Model::compiled_by_name("bluerov2").expect("model");
    let o = Options::default();
    let (read, log) = best_of(3, || Log::read(&path, &model, o.gap_factor).expect("log"));
    let (filter, eq) = best_of(3, || {
        Equations::from_log(&log, &model, &o).expect("equations")
    });
    let (fit, e) = best_of(3, || {
        identify::estimate::estimate(&eq, &model, &o, "log").expect("fit")
    });
    let total = read + filter + fit;
    println!(
        "{} rows ({seconds} s at 50 Hz), {} threads: read {read:.3} s, filtered equations {filter:.3} s, fit {fit:.3} s ({} iterations); total {total:.3} s = {:.2}× reading alone; peak RSS {:.0} MB (simulation before: {before:.0} MB)",
        log.rows_used(),
        rayon::current_num_threads(),
        e.fit.iterations,
        total / read,
        peak_rss_mb()
    );
}
