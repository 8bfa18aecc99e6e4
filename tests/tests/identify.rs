//! Offline identification (`identify`) on logs the toolkit simulates with known
//! parameters: a clean log recovers every parameter, noisy logs put the truth inside the
//! reported 95 % intervals, and a log that never moves some axes names the directions it
//! cannot determine.

use std::path::{Path, PathBuf};

use identify::{Log, Options};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use sim::Scenario;
use sim::model::Model;

const EXCITED: &str = include_str!("../fixtures/identify/bluerov2-excited.toml");

/// Simulate `text` into `dir` and return the log's path.
fn simulate(text: &str, dir: &Path) -> PathBuf {
    let s = Scenario::from_str(text, "bluerov2-excited.toml").unwrap();
    sim::simulate_into(&s, dir).unwrap();
    dir.join("timeseries.csv")
}

fn bluerov2() -> Model {
    Model::compiled_by_name("bluerov2").unwrap()
}

fn relative_error(estimate: f64, truth: f64) -> f64 {
    (estimate - truth).abs() / truth.abs()
}

#[test]
fn a_clean_log_recovers_every_parameter_within_a_tenth_of_a_percent() {
    let dir = tempfile::tempdir().unwrap();
    let path = simulate(EXCITED, dir.path());
    let model = bluerov2();
    let log = Log::read(&path, &model, 3.0).unwrap();
    assert_eq!(log.force_source, identify::ForceSource::Thrusters { count: 8 });
    let e = identify::identify(&log, &model, &Options::default()).unwrap();
    // the log's plant is the model file's nominal one
    for j in 0..e.names.len() {
        assert!(e.identifiable[j], "{} not identified: {:?}", e.names[j], e.unidentifiable);
        let err = relative_error(e.theta[j], e.nominal[j]);
        assert!(err < 1e-3, "{}: {} vs {} ({:.3e})", e.names[j], e.theta[j], e.nominal[j], err);
    }
    assert!(e.unidentifiable.is_empty());
    // the linear interpolation of the states would miss by 0.4 % at this rate: the
    // quadratic's error is an order smaller
    let worst = (0..e.names.len()).map(|j| relative_error(e.theta[j], e.nominal[j])).fold(0.0, f64::max);
    assert!(worst < 1e-3, "{worst}");
}

/// The log at `path` with seeded Gaussian noise on every measured column: position
/// 0.01 m, angles 0.002 rad, velocities 0.005 m/s or rad/s, thruster commands 0.2 N.
fn noisy_copy(path: &Path, seed: u64, out: &Path) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut reader = csv::Reader::from_path(path).unwrap();
    let header = reader.headers().unwrap().clone();
    let sigma: Vec<f64> = header
        .iter()
        .map(|h| match h {
            "x" | "y" | "z" => 0.01,
            "phi" | "theta" | "psi" => 0.002,
            "u" | "v" | "w" | "p" | "q" | "r" => 0.005,
            h if h.starts_with('u') && h[1..].parse::<usize>().is_ok() => 0.2,
            _ => 0.0,
        })
        .collect();
    let mut writer = csv::Writer::from_path(out).unwrap();
    writer.write_record(&header).unwrap();
    for record in reader.records() {
        let record = record.unwrap();
        let row: Vec<String> = record
            .iter()
            .zip(&sigma)
            .map(|(v, &s)| {
                let x: f64 = v.parse().unwrap();
                let n = if s > 0.0 { Normal::new(0.0, s).unwrap().sample(&mut rng) } else { 0.0 };
                format!("{:?}", x + n)
            })
            .collect();
        writer.write_record(&row).unwrap();
    }
    writer.flush().unwrap();
}

#[test]
fn noisy_logs_put_the_truth_inside_the_95_percent_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let clean = simulate(EXCITED, dir.path());
    let model = bluerov2();
    let (mut inside, mut total) = (0, 0);
    let mut report = Vec::new();
    for seed in 1..=8 {
        let path = dir.path().join(format!("noisy{seed}.csv"));
        noisy_copy(&clean, seed, &path);
        let log = Log::read(&path, &model, 3.0).unwrap();
        let e = identify::identify(&log, &model, &Options::default()).unwrap();
        for j in 0..e.names.len() {
            let [lo, hi] = e.ci95[j].unwrap_or_else(|| panic!("seed {seed}: {} not identifiable", e.names[j]));
            total += 1;
            if (lo..=hi).contains(&e.nominal[j]) {
                inside += 1;
            } else {
                report.push(format!("seed {seed}: {} {} not in [{lo}, {hi}]", e.names[j], e.nominal[j]));
            }
        }
    }
    let coverage = inside as f64 / total as f64;
    eprintln!("coverage of the 95 % intervals: {inside}/{total} = {coverage:.3}");
    assert!(coverage >= 0.9, "coverage {inside}/{total} = {coverage:.3}: {report:#?}");
    // and the intervals are not vacuous: the noise moves the estimates, the intervals
    // are what a 95 % interval should be, not everything
    assert!(coverage < 1.0 || total < 100, "every interval covers: too wide?");
}

#[test]
fn a_log_that_never_moves_sway_roll_and_yaw_names_those_parameters_unidentifiable() {
    // the same experiment in the vertical x–z plane: v = p = r = 0 throughout
    let planar = EXCITED.replace(
        &EXCITED[EXCITED.find("eta_d = [").unwrap()..EXCITED.find("[initial]").unwrap()],
        "eta_d = [\"0.6*sin(0.7*t) + 0.3*sin(1.9*t)\", 0, \"0.5*sin(0.8*t) + 0.2*sin(2.1*t)\", 0, \"0.25*sin(0.5*t) + 0.1*sin(1.3*t)\", 0]\n\n",
    );
    let dir = tempfile::tempdir().unwrap();
    let path = simulate(&planar, dir.path());
    let model = bluerov2();
    let log = Log::read(&path, &model, 3.0).unwrap();
    let e = identify::identify(&log, &model, &Options::default()).unwrap();
    let unexcited = ["ma2", "dl2", "dq2", "I4", "dl4", "dq4", "I6", "dl6", "dq6"];
    for (j, name) in e.names.iter().enumerate() {
        let expected = !unexcited.contains(&name.as_str());
        assert_eq!(e.identifiable[j], expected, "{name}: {:?}", e.unidentifiable);
        if !expected {
            assert!(e.std_error[j].is_none() && e.ci95[j].is_none());
            // kept at the nominal value, not regularised to something else
            assert!(relative_error(e.theta[j], e.nominal[j]) < 1e-9, "{name}: {}", e.theta[j]);
            let named = e.unidentifiable.iter().any(|d| d.combination.iter().any(|(n, _)| n == name));
            assert!(named, "{name} not named in {:?}", e.unidentifiable);
            assert!(e.warnings.iter().any(|w| w.contains("unidentifiable direction") && w.contains(name.as_str())));
        } else {
            assert!(relative_error(e.theta[j], e.nominal[j]) < 1e-3, "{name}: {}", e.theta[j]);
        }
    }
}
