//! `auv identify` as a user runs it: a log of a BlueROV2 whose parameters differ from
//! the model file's by factors of 0.5 to 2 (as published parameter sets do), identified
//! into a model file that `auv simulate` runs, validated on a second log where it
//! predicts better than the nominal model; bad logs are named errors with no output.

use std::path::{Path, PathBuf};

use super::auv;

/// The plant the logs are simulated with: the model file's values changed.
const PLANT: [(&str, f64); 6] = [
    ("ma1", 8.25),
    ("ma2", 6.35),
    ("dq1", 36.36),
    ("dq3", 18.5),
    ("dl2", 12.44),
    ("I6", 0.364),
];

fn fixture() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/identify/bluerov2-excited.toml"),
    )
    .unwrap()
}

/// Simulate the fixture (with `edit` applied and the plant above) into `dir/name`.
fn log(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let mut text = edit(fixture());
    text.push_str("\n[plant]\n");
    for (k, v) in PLANT {
        text.push_str(&format!("{k} = {v}\n"));
    }
    let scenario = dir.join(format!("{name}.toml"));
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join(name);
    let o = auv()
        .args(["simulate"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("timeseries.csv")
}

#[test]
fn identify_recovers_a_different_plant_writes_a_model_simulate_runs_and_validates() {
    let dir = tempfile::tempdir().unwrap();
    let first = log(dir.path(), "first", |t| t);
    // the validation log: other frequencies, the same plant
    let second = log(dir.path(), "second", |t| {
        t.replace("sin(0.7*t)", "sin(1.1*t)")
            .replace("sin(0.9*t)", "sin(0.5*t)")
            .replace("duration = 120.0", "duration = 60.0")
            .replace("settle_time = 60.0", "settle_time = 30.0")
    });
    let out = dir.path().join("id");
    let o = auv()
        .args(["identify"])
        .arg(&first)
        .args(["--model", "bluerov2", "--out"])
        .arg(&out)
        .arg("--validate")
        .arg(&second)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("identified 21 of 21 parameters of `bluerov2`"),
        "{stdout}"
    );
    for f in [
        "identify.json",
        "identify.md",
        "forces.svg",
        "intervals.svg",
        "model.toml",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("identify.json")).unwrap()).unwrap();
    let params = j["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 21);
    for p in params {
        let name = p["name"].as_str().unwrap();
        let truth = PLANT
            .iter()
            .find(|(k, _)| *k == name)
            .map_or(p["nominal"].as_f64().unwrap(), |(_, v)| *v);
        let est = p["estimate"].as_f64().unwrap();
        assert!(
            (est - truth).abs() < 1e-3 * truth.abs(),
            "{name}: {est} vs {truth}"
        );
        let ci = p["ci95"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() < est && est < ci[1].as_f64().unwrap());
        assert!(p["std_error"].as_f64().unwrap() > 0.0);
    }
    // validation: the identified model predicts the second log, the nominal one does not
    let v = &j["validation"]["predictions"];
    let rms = |i: usize| -> f64 {
        v[i]["rms_nu_error"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    assert_eq!(v[0]["parameters"], "identified");
    assert_eq!(v[1]["parameters"], "nominal");
    assert!(
        rms(0) < 0.05 * rms(1),
        "identified {} vs nominal {}",
        rms(0),
        rms(1)
    );
    let md = std::fs::read_to_string(out.join("identify.md")).unwrap();
    assert!(
        md.contains("## Validation on") && md.contains("| identified | completed |"),
        "{md}"
    );
    // the identified model file runs: the first experiment on it is the logged one
    let model = out.join("model.toml");
    let text = std::fs::read_to_string(&model).unwrap();
    assert!(
        text.contains("name = \"bluerov2_identified\"") && text.contains("ma1 = 8.2"),
        "{text}"
    );
    let replay = dir.path().join("replay");
    let scenario = dir.path().join("first-on-identified.toml");
    std::fs::write(&scenario, fixture()).unwrap();
    let o = auv()
        .args(["simulate"])
        .arg(&scenario)
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&replay)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let final_nu = |p: &Path| -> Vec<f64> {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("summary.json")).unwrap())
                .unwrap();
        s["tracking"]["final_nu"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (logged, replayed) = (final_nu(first.parent().unwrap()), final_nu(&replay));
    for i in 0..6 {
        assert!(
            (logged[i] - replayed[i]).abs() < 1e-3,
            "v[{i}]: {} vs {}",
            logged[i],
            replayed[i]
        );
    }
}

#[test]
fn bad_logs_are_named_errors_with_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let good = log(dir.path(), "log", |t| {
        t.replace("duration = 120.0", "duration = 5.0")
            .replace("settle_time = 60.0", "settle_time = 1.0")
    });
    let text = std::fs::read_to_string(&good).unwrap();
    let identify = |name: &str, body: &str| -> String {
        let path = dir.path().join(name);
        std::fs::write(&path, body).unwrap();
        let out = dir.path().join(format!("{name}.out"));
        let o = auv()
            .args(["identify"])
            .arg(&path)
            .args(["--model", "bluerov2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{name} was accepted");
        assert!(!out.exists(), "{name}: output written for a rejected log");
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(err.contains(name), "{err}");
        err
    };
    // a misnamed column, with the hint
    let renamed = text.replacen(",psi,", ",yaw,", 1);
    let err = identify("renamed.csv", &renamed);
    assert!(
        err.contains("missing column `psi`") && err.contains("found `yaw`"),
        "{err}"
    );
    // time that runs backwards, by row
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(10, 11);
    let err = identify("backwards.csv", &lines.join("\n"));
    assert!(
        err.contains("row 11") && err.contains("time does not increase"),
        "{err}"
    );
    // too short for the parameters
    let short: Vec<&str> = text.lines().take(20).collect();
    let err = identify("short.csv", &short.join("\n"));
    assert!(err.contains("usable samples for 21 parameters"), "{err}");
    // a pitch at the Euler singularity, by time
    let mut rows: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<String> = rows[300].split(',').map(str::to_string).collect();
    let t = cells[0].clone();
    cells[5] = "1.5707".into();
    rows[300] = cells.join(",");
    let err = identify("singular.csv", &rows.join("\n"));
    assert!(
        err.contains(&format!("t = {}", t.trim_end_matches(".0"))) && err.contains("θ"),
        "{err}"
    );
}

/// What pandas and pyarrow write by default (Snappy-compressed Parquet) reads like the
/// CSV it came from. Needs `AUV_PYTHON` with pandas and pyarrow (`.ci/run` makes that
/// environment); skipped with the reason otherwise, failed when `AUV_REQUIRE_PYTHON` is set.
#[test]
fn a_snappy_parquet_log_from_pandas_identifies_like_its_csv() {
    let tool = super::python_venv().and_then(|p| {
        let o = std::process::Command::new(&p)
            .args(["-c", "import pandas, pyarrow"])
            .output()
            .map_err(|e| e.to_string())?;
        if o.status.success() {
            Ok(p)
        } else {
            Err(format!("AUV_PYTHON={p} lacks pandas or pyarrow"))
        }
    });
    let Some(python) = super::needed(tool, "AUV_REQUIRE_PYTHON", "the pandas Parquet log test")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let csv = log(dir.path(), "log", |t| {
        t.replace("duration = 120.0", "duration = 40.0")
            .replace("settle_time = 60.0", "settle_time = 20.0")
    });
    let parquet = dir.path().join("log.parquet");
    let script = format!(
        "import pandas as pd, pyarrow.parquet as pq\ndf = pd.read_csv({:?}, float_precision='round_trip')\ndf.to_parquet({:?}, index=False)\nassert pq.ParquetFile({:?}).metadata.row_group(0).column(0).compression == 'SNAPPY'\n",
        csv.display().to_string(),
        parquet.display().to_string(),
        parquet.display().to_string()
    );
    let o = std::process::Command::new(&python)
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let identify = |log: &Path, out: &str| -> serde_json::Value {
        let out = dir.path().join(out);
        let o = auv()
            .args(["identify"])
            .arg(log)
            .args(["--model", "bluerov2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("identify.json")).unwrap())
                .unwrap();
        j["parameters"].clone()
    };
    assert_eq!(
        identify(&csv, "from-csv"),
        identify(&parquet, "from-parquet")
    );
}
