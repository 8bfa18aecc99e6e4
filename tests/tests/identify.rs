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
    assert_eq!(
        log.force_source,
        identify::ForceSource::Thrusters { count: 8 }
    );
    let e = identify::identify(&log, &model, &Options::default()).unwrap();
    // the log's plant is the model file's nominal one
    for j in 0..e.names.len() {
        assert!(
            e.identifiable[j],
            "{} not identified: {:?}",
            e.names[j], e.unidentifiable
        );
        let err = relative_error(e.theta[j], e.nominal[j]);
        assert!(
            err < 1e-3,
            "{}: {} vs {} ({:.3e})",
            e.names[j],
            e.theta[j],
            e.nominal[j],
            err
        );
    }
    assert!(e.unidentifiable.is_empty());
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
                let n = if s > 0.0 {
                    Normal::new(0.0, s).unwrap().sample(&mut rng)
                } else {
                    0.0
                };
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
            let [lo, hi] =
                e.ci95[j].unwrap_or_else(|| panic!("seed {seed}: {} not identifiable", e.names[j]));
            total += 1;
            if (lo..=hi).contains(&e.nominal[j]) {
                inside += 1;
            } else {
                report.push(format!(
                    "seed {seed}: {} {} not in [{lo}, {hi}]",
                    e.names[j], e.nominal[j]
                ));
            }
        }
    }
    let coverage = inside as f64 / total as f64;
    eprintln!("coverage of the 95 % intervals: {inside}/{total} = {coverage:.3}");
    assert!(
        coverage >= 0.9,
        "coverage {inside}/{total} = {coverage:.3}: {report:#?}"
    );
    // and the intervals are not vacuous: the noise moves the estimates, the intervals
    // are what a 95 % interval should be, not everything
    assert!(
        coverage < 1.0 || total < 100,
        "every interval covers: too wide?"
    );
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
        assert_eq!(
            e.identifiable[j], expected,
            "{name}: {:?}",
            e.unidentifiable
        );
        if !expected {
            assert!(e.std_error[j].is_none() && e.ci95[j].is_none());
            // kept at the nominal value, not regularised to something else
            assert!(
                relative_error(e.theta[j], e.nominal[j]) < 1e-9,
                "{name}: {}",
                e.theta[j]
            );
            let named = e
                .unidentifiable
                .iter()
                .any(|d| d.combination.iter().any(|(n, _)| n == name));
            assert!(named, "{name} not named in {:?}", e.unidentifiable);
            assert!(
                e.warnings
                    .iter()
                    .any(|w| w.contains("unidentifiable direction") && w.contains(name.as_str()))
            );
        } else {
            assert!(
                relative_error(e.theta[j], e.nominal[j]) < 1e-3,
                "{name}: {}",
                e.theta[j]
            );
        }
    }
}

/// The CSV log at `path` as an uncompressed Parquet file at `out`.
fn parquet_copy(path: &Path, out: &Path) {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_string)
        .collect();
    let mut columns: Vec<Vec<Option<f64>>> = vec![Vec::new(); header.len()];
    for record in reader.records() {
        for (c, v) in record.unwrap().iter().enumerate() {
            columns[c].push(Some(v.parse().unwrap()));
        }
    }
    let table = sweep::Table {
        columns: header
            .into_iter()
            .zip(columns.into_iter().map(sweep::ColumnData::F64))
            .collect(),
    };
    std::fs::write(out, table.to_parquet().unwrap()).unwrap();
}

#[test]
fn a_parquet_log_identifies_to_the_same_bytes_as_its_csv_and_any_thread_count_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let text = EXCITED
        .replace("duration = 120.0", "duration = 40.0")
        .replace("settle_time = 60.0", "settle_time = 20.0");
    let csv_path = simulate(&text, dir.path());
    let parquet = dir.path().join("log.parquet");
    parquet_copy(&csv_path, &parquet);
    let model = bluerov2();
    let o = Options::default();
    let run =
        |p: &Path| identify::identify(&Log::read(p, &model, 3.0).unwrap(), &model, &o).unwrap();
    let (a, b) = (run(&csv_path), run(&parquet));
    assert_eq!(a.theta, b.theta);
    assert_eq!(a.covariance, b.covariance);
    // one thread gives the same bytes as the default pool
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let c = one.install(|| run(&csv_path));
    assert_eq!(a.theta, c.theta);
    assert_eq!(a.covariance, c.covariance);
}

#[test]
fn outliers_in_the_log_are_down_weighted_by_the_huber_loss() {
    let dir = tempfile::tempdir().unwrap();
    let clean = simulate(EXCITED, dir.path());
    let noisy = dir.path().join("noisy.csv");
    noisy_copy(&clean, 3, &noisy);
    // one row in a hundred with a DVL glitch of 0.3 m/s in surge (a lost bottom lock):
    // the filtered acceleration λ_f(v − w) takes it at once, a gross error in that
    // sample's equations (a glitch in the force or in a filtered signal is spread over
    // the filter's 1 s and stays small)
    let mut reader = csv::Reader::from_path(&noisy).unwrap();
    let header = reader.headers().unwrap().clone();
    let u3 = header.iter().position(|h| h == "u").unwrap();
    let glitched = dir.path().join("glitched.csv");
    let mut writer = csv::Writer::from_path(&glitched).unwrap();
    writer.write_record(&header).unwrap();
    for (k, record) in reader.records().enumerate() {
        let mut row: Vec<String> = record.unwrap().iter().map(str::to_string).collect();
        if k % 100 == 37 {
            let x: f64 = row[u3].parse().unwrap();
            row[u3] = format!("{:?}", x + 0.3);
        }
        writer.write_record(&row).unwrap();
    }
    writer.flush().unwrap();
    let model = bluerov2();
    let log = Log::read(&glitched, &model, 3.0).unwrap();
    let worst = |c: f64| {
        let o = Options {
            huber_c: c,
            ..Options::default()
        };
        let e = identify::identify(&log, &model, &o).unwrap();
        (0..e.names.len())
            .map(|j| {
                relative_error(e.theta[j], e.nominal[j]) / e.std_error[j].unwrap()
                    * e.nominal[j].abs()
            })
            .fold(0.0, f64::max)
    };
    // the worst error in standard errors: least squares (c = ∞) is pulled off by the
    // glitches, Huber is not
    let (huber, least_squares) = (worst(1.345), worst(f64::INFINITY));
    eprintln!("worst error in standard errors: Huber {huber:.2}, least squares {least_squares:.2}");
    assert!(huber < 3.5, "{huber}");
    assert!(
        least_squares > 1.5 * huber,
        "Huber {huber} vs least squares {least_squares}"
    );
}

#[test]
fn remus_is_identified_on_its_identifiable_parameterisation_and_its_model_file_merges_back() {
    // the paper's ideal run: the current enters through Θ_c, and neg_wb and tc3 have
    // proportional columns, merged into neg_wb_plus_tc3 = neg_wb + tc3
    let dir = tempfile::tempdir().unwrap();
    let s = Scenario::load("paper-ideal").unwrap();
    sim::simulate_into(&s, dir.path()).unwrap();
    let file = Model::compiled_by_name("remus").unwrap();
    let model = identify::working_model(&file, false, "remus").unwrap();
    assert_eq!(model.name(), "remus_identifiable");
    let log = Log::read(&dir.path().join("timeseries.csv"), &model, 3.0).unwrap();
    let e = identify::identify(&log, &model, &Options::default()).unwrap();
    let truth = model
        .layout()
        .reduction
        .as_ref()
        .unwrap()
        .reduce(&s.theta_true());
    let merged = e.names.iter().position(|n| n == "neg_wb_plus_tc3").unwrap();
    assert!(e.identifiable[merged]);
    assert!(
        (e.theta[merged] - truth[merged]).abs() < 1e-4 * truth[merged].abs(),
        "{} vs {}",
        e.theta[merged],
        truth[merged]
    );
    let text = identify::report::identified_model_file(&model, &e, "timeseries.csv").unwrap();
    let parsed = codegen::Model::from_str(&text, "model.toml").unwrap();
    let value =
        |n: &str| parsed.theta_values[parsed.theta_names.iter().position(|x| x == n).unwrap()];
    assert_eq!(value("neg_wb"), e.theta[merged]);
    assert_eq!(value("tc3"), 0.0);
    assert!(text.contains("name = \"remus_identified\""));
}
