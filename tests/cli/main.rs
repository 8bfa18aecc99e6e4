//! `auv` as a user runs it (the binary cargo builds for this test, `CARGO_BIN_EXE_auv`, started outside the repository): reproduce into a temporary folder, every file parses, the
//! report has every section and its numbers equal those in the JSON files; bad input
//! gives a clear error and a non-zero exit. Golden report structure: `UPDATE_GOLDEN=1`.

use std::path::Path;
use std::process::Command;

mod identify;

fn auv() -> Command {
    // the binary cargo built for this test target (never a stale one from another build),
    // started outside the repository: every command must work from any folder
    let mut c = Command::new(env!("CARGO_BIN_EXE_auv"));
    c.current_dir(outside_the_repository());
    c
}

/// A folder outside the repository for the binary to start in: the system's temporary
/// folder, or `/` when the repository lies inside it (a clean clone under `/tmp`).
fn outside_the_repository() -> std::path::PathBuf {
    let tmp = std::env::temp_dir();
    if Path::new(env!("CARGO_MANIFEST_DIR")).starts_with(&tmp) {
        "/".into()
    } else {
        tmp
    }
}

fn structure(md: &str) -> String {
    md.lines()
        .filter(|l| {
            l.starts_with('#')
                || l.starts_with("| claim")
                || l.starts_with("| property")
                || l.starts_with("| parameter")
                || l.starts_with("| quantity")
        })
        .map(|l| format!("{l}\n"))
        .collect()
}

#[test]
fn reproduce_writes_a_complete_consistent_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let status = auv()
        .args(["reproduce", "--quiet", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    for f in [
        "report.md",
        "report.html",
        "summary.json",
        "check/check.json",
        "paper-ideal/timeseries.csv",
        "paper-ideal/summary.json",
        "paper-ideal/certificate.json",
        "paper-ideal/certificate.md",
        "paper-adaptive/timeseries.csv",
        "paper-adaptive/summary.json",
        "paper-adaptive/certificate.json",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    // CSV, JSON, SVG and HTML all parse
    let mut rdr = csv::Reader::from_path(out.join("paper-adaptive/timeseries.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header.len(), 25 + 22 + 3);
    assert_eq!(
        header[header.len() - 3..],
        [
            "lambda_min_z",
            "lambda_min_z_identifiable",
            "z_structural_null"
        ]
    );
    assert!(
        rdr.records()
            .all(|r| r.unwrap().iter().all(|x| x.parse::<f64>().is_ok()))
    );
    let json = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(p)).unwrap()).unwrap()
    };
    let cert1 = json("paper-ideal/certificate.json");
    let sum2 = json("paper-adaptive/summary.json");
    let svgs: Vec<_> = std::fs::read_dir(out.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(svgs.len() >= 9, "{svgs:?}");
    for s in &svgs {
        let text = std::fs::read_to_string(s).unwrap();
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", s.display()));
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    let doc =
        roxmltree::Document::parse_with_options(&html, opts).expect("report.html is well-formed");
    assert!(
        doc.descendants().filter(|n| n.has_tag_name("svg")).count() >= 9,
        "inline SVG figures"
    );
    // the report's numbers are the JSON's numbers
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let rate = cert1["certified_rate"].as_f64().unwrap();
    assert!(
        md.contains(&format!("certified {rate:.4e}")),
        "λ1 {rate:.4e} not in the report"
    );
    let resid = sum2["adaptive"]["max_filter_identity_residual"]
        .as_f64()
        .unwrap();
    assert!(
        md.contains(&format!("{resid:.3e}")),
        "residual {resid:.3e} not in the report"
    );
    for p in sum2["adaptive"]["parameters"].as_array().unwrap() {
        let est = p["final_estimate"].as_f64().unwrap();
        assert!(
            md.contains(&format!("{est:.6}")),
            "estimate {est:.6} of {} not in the report",
            p["name"]
        );
    }
    for section in [
        "## Summary",
        "## Model checks",
        "## Identifiability",
        "## Scenario paper-ideal",
        "## Scenario paper-adaptive",
        "## Readings of the printed text",
    ] {
        assert!(md.contains(section), "missing section {section}");
    }
    assert!(md.contains("| claim | where | measured here | verdict | explanation |"));
    // golden structure (not timings)
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/report-structure.txt");
    let actual = structure(&md);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&golden, &actual).unwrap();
    } else {
        assert_eq!(
            actual,
            std::fs::read_to_string(&golden).expect("golden file (UPDATE_GOLDEN=1 to record)")
        );
    }
    // a rerun into the same folder replaces the files cleanly, with the same bytes
    let first = std::fs::read(out.join("paper-adaptive/timeseries.csv")).unwrap();
    let first_cert = std::fs::read(out.join("paper-ideal/certificate.md")).unwrap();
    std::fs::write(out.join("paper-ideal/timeseries.csv"), "stale").unwrap();
    let status = auv()
        .args(["reproduce", "--quiet", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(
        first,
        std::fs::read(out.join("paper-adaptive/timeseries.csv")).unwrap()
    );
    assert_eq!(
        first_cert,
        std::fs::read(out.join("paper-ideal/certificate.md")).unwrap()
    );
    assert_ne!(
        std::fs::read_to_string(out.join("paper-ideal/timeseries.csv")).unwrap(),
        "stale"
    );
    assert!(
        std::fs::read_dir(&out).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains(".tmp"))
    );
}

/// A scenario that breaks every coincidence of the paper: `tc3 = 2` (the paper has
/// `−(W − B) = Θ_c3 = 8`), a non-zero initial estimate with `θ̂_neg_wb(0) ≠ θ̂_tc3(0)`.
const BROKEN_COINCIDENCES: &str = "base = \"paper-adaptive\"\nname = \"broken-coincidences\"\nduration = 40.0\ndisturbance = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]\n[initial]\neta = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]\ntheta_hat = [30, 60, 60, 0.2, 8, 8, 1, 100, 100, 0.1, 150, 80, 3, 0, 0, 0, 0, 0, -1, 0, 0, 0]\n";

#[test]
fn reproduce_runs_the_pipeline_on_user_scenarios_and_states_only_what_they_show() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("short.toml");
    std::fs::write(
        &file,
        "base = \"paper-ideal\"\nname = \"short-ideal\"\nduration = 20.0\n[gains]\nkp = 0.3\n",
    )
    .unwrap();
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, BROKEN_COINCIDENCES).unwrap();
    let out = dir.path().join("out");
    let run = auv()
        .args(["reproduce", "--scenario"])
        .arg(&file)
        .arg("--scenario")
        .arg(&broken)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Scenario short-ideal"));
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("short-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    // K_p = 0.3 I now limits λ1
    assert!(
        (cert["certified_rate"].as_f64().unwrap() - 0.3).abs() < 1e-6,
        "{}",
        cert["certified_rate"]
    );
    // the identifiability prose follows this run's numbers, not the paper's
    assert!(
        md.contains("true values neg_wb = 8 and tc3 = 2 (neg_wb + tc3 = 10)"),
        "{md}"
    );
    assert!(md.contains("the estimates start at 3 and -1"));
    assert!(md.contains("stays at its initial value 4"));
    assert!(md.contains("Individually they are not identified"));
    for false_here in [
        "Both look identified",
        "both true values are 8",
        "half the sum",
    ] {
        assert!(!md.contains(false_here), "report says `{false_here}`");
    }
    // the fitted-rate line of the figure passes through the data on its window
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("short-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    let o = &cert["observed"];
    let (b, r) = (
        o["fitted_log_intercept"].as_f64().unwrap(),
        o["fitted_rate"].as_f64().unwrap(),
    );
    let mut rdr = csv::Reader::from_path(out.join("short-ideal/convergence.csv")).unwrap();
    let rows: Vec<(f64, f64)> = rdr
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r[0].parse().unwrap(), r[1].parse().unwrap())
        })
        .collect();
    for end in [
        o["window"][0].as_f64().unwrap(),
        o["window"][1].as_f64().unwrap(),
    ] {
        let (_, d) = rows.iter().find(|(t, _)| *t >= end).unwrap();
        let line = (b - r * end).exp();
        assert!(
            (line / d - 1.0).abs() < 0.05,
            "fit {line} against data {d} at t = {end}"
        );
    }
    // the terminal table prints every verdict whole, in lines that fit 100 columns
    let stdout = String::from_utf8_lossy(&run.stdout);
    let table: Vec<&str> = stdout
        .lines()
        .take_while(|l| !l.starts_with("report:"))
        .collect();
    assert!(table.iter().all(|l| l.chars().count() <= 100), "{stdout}");
    let at = table
        .iter()
        .position(|l| l.starts_with("not reproduced ") && l.contains("contraction rate λ2"))
        .expect("the λ2 row");
    let row = table[at..].join(" ");
    assert!(
        row.contains("λmax(M2)") && row.contains("(semi-contraction only)"),
        "{stdout}"
    );
}

#[test]
fn bad_input_is_a_clear_error_with_nonzero_exit_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "base = \"paper-ideal\"\n[gains]\nkd = -1\n").unwrap();
    let out = dir.path().join("o");
    let simulate = |file: &Path| {
        let o = auv()
            .args(["simulate"])
            .arg(file)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let err = simulate(&bad);
    assert!(
        err.contains("bad.toml") && err.contains("gains.kd") && err.contains("positive definite"),
        "{err}"
    );
    assert!(!out.exists(), "no output for a rejected scenario");
    // a run past its work budget stops with the field and the time, and writes nothing
    let budget = dir.path().join("budget.toml");
    std::fs::write(
        &budget,
        "base = \"paper-ideal\"\n[integrator]\nmax_steps = 50\n",
    )
    .unwrap();
    let err = simulate(&budget);
    assert!(
        err.contains("work budget ran out at t = ") && err.contains("`integrator.max_steps` = 50"),
        "{err}"
    );
    let written = std::fs::read_dir(&out).map_or(0, |d| d.count());
    assert_eq!(written, 0, "no output for a run that ran out of budget");
    // reproduce on a model without built-in scenarios asks for one, before writing anything
    let toy = dir.path().join("toy.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/toy.toml"),
        &toy,
    )
    .unwrap();
    let rout = dir.path().join("r");
    let o = auv()
        .args(["reproduce", "--quiet", "--model"])
        .arg(&toy)
        .arg("--out")
        .arg(&rout)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`toy`")
            && err.contains("no built-in scenarios")
            && err.contains("--scenario"),
        "{err}"
    );
    assert!(!rout.exists());
    let badm = dir.path().join("m.toml");
    std::fs::write(&badm, "[model]\nname = \"x\"\n").unwrap();
    let o = auv()
        .args(["check", "--model"])
        .arg(&badm)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("m.toml"));
    // semi-contraction only: the certificate is written, the exit code says nothing was certified
    let cdir = dir.path().join("cert");
    let o = auv()
        .args(["certify", "--scenario", "paper-adaptive", "--out"])
        .arg(&cdir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("not proved for the run as configured")
            && err.contains("no positive rate proved"),
        "{err}"
    );
    assert!(cdir.join("paper-adaptive/certificate.md").is_file());
    // a run the certificate proves as configured: exit 0, and the line says so
    let o = auv()
        .args(["certify", "--scenario", "paper-ideal", "--out"])
        .arg(&cdir)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let line = String::from_utf8_lossy(&o.stdout);
    assert!(
        line.contains("covers this run: proved; proves this run as configured: yes"),
        "{line}"
    );
    let o = auv().args(["check"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(String::from_utf8_lossy(&o.stdout).contains("not identifiable"));
}

#[test]
fn simulate_runs_the_torpedo_under_its_controller_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("depth");
    let o = auv()
        .args(["simulate", "remus100-depth-step", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("remus100_autopilot") && stdout.contains("depth error"),
        "{stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(
        summary["final_depth_error"].as_f64().unwrap().abs() < 0.01,
        "{summary}"
    );
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("t,x,y,z,") && header.contains("delta_s_cmd"),
        "{header}"
    );
    assert_eq!(csv.lines().count(), 2002, "200 s at 0.1 s, and the header");
    // a controller file for another plant, or a missing reference, is named; nothing written
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/scenarios/remus100-depth-step.toml"),
    )
    .unwrap();
    std::fs::write(&bad, text.replace("psi_ref = 0.0\n", "")).unwrap();
    let o = auv()
        .args(["simulate"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("references.psi_ref"),
        "{stderr}"
    );
    assert!(!dir.path().join("never").exists());
}

#[test]
fn check_and_reproduce_adapt_to_the_torpedo_and_run_on_its_file() {
    // `auv check` states what holds for an under-actuated vehicle, and fails a mutation
    let o = auv()
        .args(["check", "--model", "remus100"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for needle in [
        "[proved] M = M_RB + M_A",
        "[sampled] C(ν_r) skew",
        "[stated] under-actuated",
        "input authority along `remus100-depth-step`: rank 3",
    ] {
        assert!(stdout.contains(needle), "{needle}: {stdout}");
    }
    let dir = tempfile::tempdir().unwrap();
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/remus100.toml"))
            .unwrap();
    let negative = dir.path().join("negative-damping.toml");
    std::fs::write(&negative, text.replacen("\"d3\"", "\"-d3\"", 1)).unwrap();
    let o = auv()
        .args(["check", "--model"])
        .arg(&negative)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("[failed] D(ν_r) dissipative"), "{stdout}");
    // reproduce on a copy of the model file (another SHA-256: interpreted, and said so)
    let file = dir.path().join("remus100-copy.toml");
    std::fs::write(&file, format!("# a user's copy\n{text}")).unwrap();
    let out = dir.path().join("out");
    let o = auv()
        .args(["reproduce", "--quiet", "--out"])
        .arg(&out)
        .arg("--model")
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let sha = summary["check"]["model_sha256"]
        .as_str()
        .unwrap()
        .to_string();
    let runs = summary["runs"].as_array().unwrap();
    let names: Vec<&str> = runs
        .iter()
        .map(|r| r["scenario"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "remus100-depth-step",
            "remus100-depth-ccm",
            "remus100-depth-speed-range",
            "remus100-heading-step",
            "remus100-heading-step-ismc",
            "remus100-lawnmower"
        ]
    );
    let lawnmower = &runs[5]["path"];
    let cross = lawnmower["max_abs_cross_track_settled"].as_f64().unwrap();
    assert!(cross < 1.0, "{lawnmower}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains(&format!("`{sha}` (interpreted kernels)")),
        "the report is about the file it was given"
    );
    assert_eq!(summary["plant_kernels"], "interpreted");
    assert_ne!(sha, summary_sha_of_builtin(), "the copy is another file");
    for section in [
        "## Model checks",
        "## Runs",
        "### `remus100-lawnmower`: path following",
        "## Actuator use",
        "## Certificates",
    ] {
        assert!(report.contains(section), "{section}");
    }
    // the report's numbers are the runs': the lawnmower's worst settled cross-track
    assert!(report.contains(&format!("| {cross:.2} |")), "{report}");
    let c: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("remus100-depth-step/certificate.json")).unwrap(),
    )
    .unwrap();
    assert!(
        report.contains(&format!("**{}**", c["status"].as_str().unwrap())),
        "{report}"
    );
    for run in names {
        assert!(out.join(run).join("timeseries.csv").is_file(), "{run}");
    }
    // the speed range: a metric affine in u proved, a constant one impossible, side by side
    let read = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(p)).unwrap()).unwrap()
    };
    let affine = read("remus100-depth-speed-range/certificate.json");
    let constant = read("remus100-depth-speed-range/constant-metric/certificate.json");
    assert_eq!(affine["status"], "proved", "{affine}");
    assert_eq!(affine["metric_states"], serde_json::json!(["u"]));
    assert_eq!(constant["status"], "not proved", "{constant}");
    assert!(
        constant["reason"]
            .as_str()
            .unwrap()
            .contains("eigenvalue with real part ≥ 0"),
        "{constant}"
    );
    for line in [
        "`remus100-depth-speed-range` (remus100_autopilot, metric affine in `u`): **proved**",
        "`remus100-depth-speed-range` (remus100_autopilot, constant metric): **not proved**",
        "Details in `remus100-depth-speed-range/constant-metric/certificate.md`",
    ] {
        assert!(report.contains(line), "{line}");
    }
}

/// `auv design` writes the shipped contraction-metric controller file byte for byte, and
/// refuses a scenario without a `[design]` table by name, writing nothing.
#[test]
fn design_writes_the_shipped_contraction_metric_controller() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ccm.toml");
    let o = auv()
        .args(["design", "--scenario", "remus100-depth-ccm", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("from a contraction metric") && stdout.contains("K_theta = "),
        "{stdout}"
    );
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/controllers/remus100-ccm.toml"),
    )
    .unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), shipped);
    let none = dir.path().join("none.toml");
    let o = auv()
        .args(["design", "--scenario", "remus100-depth-step", "--out"])
        .arg(&none)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no [design] table"), "{stderr}");
    assert!(!none.exists());
}

fn summary_sha_of_builtin() -> String {
    let o = auv()
        .args(["check", "--model", "remus100", "--json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["model_sha256"].as_str().unwrap().to_string()
}

#[test]
fn sweep_runs_an_actuated_plan_the_same_on_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    let text = "name = \"depth-currents\"\nbase = \"remus100-depth-step\"\nsamples = 4\nseed = 3\n\n[scenario]\nduration = 60.0\nsettle_time = 40.0\n\n[[vary]]\nfield = \"parameters.V_c\"\ndistribution = \"uniform\"\nrange = [0.0, 0.4]\n";
    std::fs::write(&plan, text).unwrap();
    let mut csv = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.path().join(format!("out{threads}"));
        let o = auv()
            .arg("sweep")
            .arg(&plan)
            .args(["--quiet", "--threads", threads, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        csv.push(std::fs::read(out.join("sweep.csv")).unwrap());
        assert!(out.join("sweep.parquet").is_file());
        let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
        assert!(md.contains("4 samples, 4 completed, 0 failed"), "{md}");
    }
    assert_eq!(csv[0], csv[1], "one thread and two give the same bytes");
    assert_eq!(String::from_utf8_lossy(&csv[0]).lines().count(), 5);
    // a field the scenario does not have is named; nothing is written
    std::fs::write(&plan, text.replace("parameters.V_c", "parameters.V_x")).unwrap();
    let never = dir.path().join("never");
    let o = auv()
        .arg("sweep")
        .arg(&plan)
        .arg("--out")
        .arg(&never)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("vary[0].field"),
        "{stderr}"
    );
    assert!(!never.exists());
}

#[test]
fn an_actuated_plan_runs_in_shards_that_merge_to_the_one_process_bytes_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    let text = "name = \"heading-currents\"\nbase = \"remus100-heading-step\"\nsamples = 5\nseed = 11\n\n[scenario]\nduration = 40.0\nsettle_time = 30.0\n\n[[vary]]\nfield = \"parameters.V_c\"\ndistribution = \"uniform\"\nrange = [0.0, 0.3]\n";
    std::fs::write(&plan, text).unwrap();
    let sweep = |out: &Path, envs: &[(&str, &str)], shard: Option<&str>| {
        let mut c = auv();
        c.arg("sweep")
            .arg(&plan)
            .arg("--quiet")
            .arg("--out")
            .arg(out);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        for (k, v) in envs {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let one = dir.path().join("one");
    sweep(&one, &[], None);
    // shards 0 and 2 by flag, shard 1 as a Slurm task of a 3-task array from id 1
    let three = dir.path().join("three");
    sweep(&three, &[], Some("0/3"));
    sweep(&three, &[], Some("2/3"));
    let merge = |d: &Path| auv().args(["sweep", "merge"]).arg(d).output().unwrap();
    let o = merge(&three);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("part-00001-of-00003"),
        "{stderr}"
    );
    assert!(!three.join("sweep.parquet").exists(), "nothing merged yet");
    let slurm = [
        ("SLURM_ARRAY_TASK_ID", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
    ];
    sweep(&three, &slurm, None);
    let o = merge(&three);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["sweep.parquet", "sweep.csv", "sweep.md"] {
        assert_eq!(
            std::fs::read(one.join(f)).unwrap(),
            std::fs::read(three.join(f)).unwrap(),
            "{f}: merged shards differ from one process"
        );
    }
    // a sample replays in full and its row is the sweep's
    let run = dir.path().join("run3");
    let o = auv()
        .args(["sweep", "replay"])
        .arg(&three)
        .args(["--sample", "3", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("metrics identical to row 3"),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(run.join("timeseries.csv").is_file() && run.join("scenario.toml").is_file());
    // the folder holds this plan: another seed is another plan, refused there
    std::fs::write(&plan, text.replace("seed = 11", "seed = 12")).unwrap();
    let o = auv()
        .arg("sweep")
        .arg(&plan)
        .arg("--out")
        .arg(&three)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("another plan"),
        "{stderr}"
    );
}

#[test]
fn certify_says_what_it_proves_for_the_torpedo_loop_and_what_it_cannot() {
    let dir = tempfile::tempdir().unwrap();
    let certify = |scenario: &str, out: &Path| {
        let o = auv()
            .args(["certify", "--scenario", scenario, "--out"])
            .arg(out)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        let c: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("certificate.json")).unwrap())
                .unwrap();
        let md = std::fs::read_to_string(out.join("certificate.md")).unwrap();
        (o.status.code(), stdout, c, md)
    };
    // the scenario's box near the end of the step is proved, at half the sampled rate,
    // by the centred test (the midpoint test alone fails on the whole box)
    let (code, stdout, c, md) = certify("remus100-depth-step", &dir.path().join("small"));
    assert_eq!(code, Some(0), "{stdout}");
    assert_eq!(c["status"], "proved", "{c}");
    let (rate, sampled) = (
        c["proved_rate"].as_f64().unwrap(),
        c["sampled_rate"].as_f64().unwrap(),
    );
    assert!(rate > 0.0 && (rate - 0.5 * sampled).abs() < 1e-15, "{c}");
    let margin = c["whole_box_margin"].as_array().unwrap();
    assert!(
        margin[0].as_f64().unwrap() < margin[1].as_f64().unwrap(),
        "{c}"
    );
    assert!(c["boxes_proved"].as_u64().unwrap() > 1, "{c}");
    assert!(
        md.contains("Proved: the closed loop restricted to the box"),
        "{md}"
    );
    // three times that box: the metric holds at every falsification point, but the proof
    // stays undecided within the file's budget — exit 1, with the numbers
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/certify/remus100-depth-full-box.toml");
    let (code, stdout, c, md) = certify(file.to_str().unwrap(), &dir.path().join("full"));
    assert_eq!(code, Some(1), "{stdout}");
    assert!(
        stdout.contains("not proved")
            && stdout.contains("after 5000 boxes")
            && stdout.contains("(sampled)"),
        "{stdout}"
    );
    assert_eq!(c["status"], "not proved");
    assert!(
        c["proved_rate"].is_null() && c["sampled_rate"].as_f64().unwrap() > 0.0,
        "{c}"
    );
    assert!(
        c["sampled_margin"]["smallest_eigenvalue"].as_f64().unwrap() > 0.0,
        "{c}"
    );
    assert!(
        md.contains("Sampled (not proved)") && !md.contains("Proved: the closed loop"),
        "{md}"
    );
}

#[test]
fn simulate_runs_any_model_compiled_or_interpreted_and_says_which() {
    let dir = tempfile::tempdir().unwrap();
    let short = dir.path().join("short.toml");
    std::fs::write(
        &short,
        "base = \"bluerov2-ideal\"\nduration = 10.0\n[metrics]\nsettle_time = 5.0\n",
    )
    .unwrap();
    let copy = dir.path().join("myrov.toml");
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/bluerov2.toml"))
            .unwrap();
    std::fs::write(&copy, text + "# my copy\n").unwrap();
    for (model, interpreted) in [(None, false), (Some(&copy), true)] {
        let out = dir.path().join(if interpreted { "i" } else { "c" });
        let mut cmd = auv();
        cmd.arg("simulate").arg(&short).arg("--out").arg(&out);
        if let Some(m) = model {
            cmd.arg("--model").arg(m);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.contains("is interpreted"), interpreted, "{err}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["scenario"]["model_name"], "bluerov2");
        assert_eq!(summary["scenario"]["model_compiled"], !interpreted);
    }
    // certify and reproduce run on the uncompiled copy as well
    let o = auv()
        .arg("certify")
        .arg("--scenario")
        .arg(&short)
        .arg("--model")
        .arg(&copy)
        .arg("--out")
        .arg(dir.path().join("cert"))
        .output()
        .unwrap();
    // the nominal rate is proved; the run has thrusters with limits, which it does not cover
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("thrust allocation"));
    assert!(String::from_utf8_lossy(&o.stdout).contains("certified 5.000000e-1"));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr)
            .matches("is interpreted")
            .count(),
        1
    );
    let o = auv()
        .args(["reproduce", "--quiet", "--model"])
        .arg(&copy)
        .arg("--scenario")
        .arg(&short)
        .arg("--out")
        .arg(dir.path().join("rep"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.path().join("rep/report.md")).unwrap();
    assert!(
        md.contains("interpreted)"),
        "the report says the model was interpreted"
    );
}

#[test]
fn reproduce_runs_on_the_bluerov2_and_its_report_is_about_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rov");
    let o = auv()
        .args(["reproduce", "--quiet", "--model", "bluerov2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.starts_with("# The claims of"), "{}", &md[..200]);
    assert!(md.contains("tried on model `bluerov2`"));
    for s in [
        "## Scenario bluerov2-ideal",
        "## Scenario bluerov2-adaptive",
    ] {
        assert!(md.contains(s), "missing {s}");
    }
    // nothing about REMUS's parameters in a BlueROV2 report
    for remus in ["neg_wb", "tc3", "m11"] {
        assert!(!md.contains(remus), "the report mentions {remus}");
    }
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("bluerov2-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(cert["provenance"]["model"], "bluerov2");
    let rate = cert["certified_rate"].as_f64().unwrap();
    assert!(rate > 0.4999 && rate <= 0.5, "{rate}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["model"], "bluerov2");
}

#[test]
fn every_command_runs_for_the_toy_model() {
    let dir = tempfile::tempdir().unwrap();
    let d = |s: &str| dir.path().join(s);
    let runs: Vec<Vec<std::ffi::OsString>> = vec![
        vec!["check".into(), "--model".into(), "toy".into()],
        vec![
            "codegen".into(),
            "--model".into(),
            "toy".into(),
            "--out".into(),
            d("cg").into(),
        ],
        vec![
            "simulate".into(),
            "paper-ideal".into(),
            "--model".into(),
            "toy".into(),
            "--out".into(),
            d("sim").into(),
        ],
        vec![
            "certify".into(),
            "--scenario".into(),
            "paper-ideal".into(),
            "--model".into(),
            "toy".into(),
            "--out".into(),
            d("cert").into(),
        ],
        vec![
            "reproduce".into(),
            "--quiet".into(),
            "--model".into(),
            "toy".into(),
            "--scenario".into(),
            "paper-ideal".into(),
            "--out".into(),
            d("rep").into(),
        ],
    ];
    for args in &runs {
        let o = auv().args(args).output().unwrap();
        // the paper's start lies outside the toy's small region: the rate is proved, the
        // run is not covered, and `certify` says so with exit 1
        let expected = if args[0] == "certify" { 1 } else { 0 };
        assert_eq!(
            o.status.code(),
            Some(expected),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert!(d("cg/toy.rs").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("sim/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["scenario"]["model_name"], "toy");
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d("cert/paper-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(cert["provenance"]["model"], "toy");
    let md = std::fs::read_to_string(d("rep/report.md")).unwrap();
    assert!(md.contains("tried on model `toy`"));
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

#[test]
fn controller_files_export_as_clippy_clean_no_std_crates_and_the_check_sets_the_exit_code() {
    use generated::remus100_actuated::export::remus100_alos;
    let dir = tempfile::tempdir().unwrap();
    let export = |args: &[&str], out: &Path| {
        auv()
            .arg("export")
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let pkg = dir.path().join("alos");
    let o = export(
        &["--scenario", "remus100-lawnmower", "--period", "0.02"],
        &pkg,
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("**tracks**"), "{stdout}");
    // the package's code is the text the tests ran in-tree
    let read = |f: &str| std::fs::read_to_string(pkg.join(f)).unwrap();
    assert!(read("src/kernels.rs") == remus100_alos::KERNELS_SOURCE);
    assert!(read("src/controller.rs") == remus100_alos::CONTROLLER_SOURCE);
    assert!(read("src/lib.rs").contains("#![no_std]"));
    assert!(read("src/defaults.rs").contains("DEFAULT_WAYPOINTS: [[f64; 3]; 18]"));
    assert!(read("closed-loop.md").contains("sampled every 0.02 s"));
    clippy_clean(&pkg, &dir.path().join("target"));
    // a period at which the depth loop degrades: written, said, exit 1
    let slow = dir.path().join("slow");
    let o = export(
        &["--scenario", "remus100-depth-step", "--period", "2"],
        &slow,
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("does not track at the period 2 s"),
        "{stderr}"
    );
    assert!(
        std::fs::read_to_string(slow.join("closed-loop.md"))
            .unwrap()
            .contains("does not track")
    );
    // C in f32: the package with the check (of the f64 arithmetic, said so)
    let c32 = dir.path().join("c32");
    let heading = ["--scenario", "remus100-heading-step"];
    let o = export(
        &[&heading[..], &["--lang", "c", "--float", "f32"]].concat(),
        &c32,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let header = std::fs::read_to_string(c32.join("auv_remus100_autopilot_controller.h")).unwrap();
    assert!(
        header.contains("typedef float auv_remus100_autopilot_real;"),
        "{header}"
    );
    assert!(
        std::fs::read_to_string(c32.join("closed-loop.md"))
            .unwrap()
            .contains(
                "the f32 build's commands (Rust and C equal bit for bit) differ from it by rounding"
            )
    );
    // Rust in f32: the in-tree f32 copy's text (which equals the C float build bit for
    // bit, tests/tests/embedded.rs), clippy-clean, no f64 anywhere
    use generated::remus100_actuated::export_f32::remus100_autopilot as autopilot32;
    let r32 = dir.path().join("r32");
    let o = export(&[&heading[..], &["--float", "f32"]].concat(), &r32);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &str| std::fs::read_to_string(r32.join(f)).unwrap();
    assert!(read("src/kernels.rs") == autopilot32::KERNELS_SOURCE);
    assert!(read("src/controller.rs") == autopilot32::CONTROLLER_SOURCE);
    for f in ["src/kernels.rs", "src/controller.rs", "src/defaults.rs"] {
        assert!(!read(f).contains("f64"), "{f}");
    }
    assert!(read("Cargo.toml").contains("(f32, no_std)"));
    clippy_clean(&r32, &dir.path().join("target"));
}

/// `cargo clippy -D warnings` passes on the exported crate at `pkg`.
fn clippy_clean(pkg: &Path, target: &Path) {
    let o = cargo()
        .args(["clippy", "--offline", "--quiet", "--", "-D", "warnings"])
        .current_dir(pkg)
        .env("CARGO_TARGET_DIR", target)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn exported_rust_crates_are_no_std_clippy_clean_and_the_code_the_simulator_ran() {
    let dir = tempfile::tempdir().unwrap();
    let remus = dir.path().join("remus-adaptive");
    let rov = dir.path().join("bluerov2-ideal");
    for (args, out) in [
        (
            [
                "--model",
                "remus",
                "--controller",
                "adaptive",
                "--float",
                "f32",
            ],
            &remus,
        ),
        (
            [
                "--model",
                "bluerov2",
                "--controller",
                "ideal",
                "--float",
                "f64",
            ],
            &rov,
        ),
    ] {
        let o = auv()
            .args(["export", "--no-check", "--lang", "rust"])
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    // the package's controller is the text the simulator's in-tree copy was compiled from
    let text = std::fs::read_to_string(remus.join("src/controller.rs")).unwrap();
    assert!(
        text == generated::remus::export::adaptive_f32::SOURCE,
        "the exported remus controller differs from the in-tree copy"
    );
    let text = std::fs::read_to_string(rov.join("src/controller.rs")).unwrap();
    assert!(
        text == generated::bluerov2::export::ideal_f64::SOURCE,
        "the exported bluerov2 controller differs from the in-tree copy"
    );
    assert!(
        std::fs::read_to_string(remus.join("src/lib.rs"))
            .unwrap()
            .contains("#![no_std]")
    );
    // a #![no_std] crate that only links core uses both
    let user = dir.path().join("user");
    std::fs::create_dir_all(user.join("src")).unwrap();
    std::fs::write(
        user.join("Cargo.toml"),
        "[package]\nname = \"user\"\nversion = \"0.1.0\"\nedition = \"2024\"\n\n[dependencies]\nremus-adaptive-controller = { path = \"../remus-adaptive\" }\nbluerov2-ideal-controller = { path = \"../bluerov2-ideal\" }\n",
    )
    .unwrap();
    std::fs::write(
        user.join("src/lib.rs"),
        "#![no_std]\n\npub fn first_commands() -> Option<(f32, f64)> {\n    use remus_adaptive_controller as r;\n    use bluerov2_ideal_controller as b;\n    let mut c = r::Controller::new(r::DEFAULT_GAINS, r::DEFAULT_ESTIMATE).ok()?;\n    let z = [0.0f32; 6];\n    let tau = c.step(0.01, &[1.0, 0.0, 0.0, 0.1, 0.0, 0.0], &z, &z, &z, &z).ok()?.tau[0];\n    let mut d = b::Controller::new(b::DEFAULT_GAINS, b::DEFAULT_ESTIMATE).ok()?;\n    let zd = [0.0f64; 6];\n    let u = d.step(0.01, &[1.0, 0.0, 0.0, 0.1, 0.0, 0.0], &zd, &zd, &zd, &zd).ok()?.thrust[0];\n    Some((tau, u))\n}\n",
    )
    .unwrap();
    let target = dir.path().join("target");
    let o = cargo()
        .args(["build", "--offline", "--quiet"])
        .current_dir(&user)
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for pkg in [&remus, &rov] {
        let o = cargo()
            .args(["clippy", "--offline", "--quiet", "--", "-D", "warnings"])
            .current_dir(pkg)
            .env("CARGO_TARGET_DIR", &target)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn exported_c_compiles_with_strict_flags_and_closes_the_loop_like_the_rust_export() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("short.toml");
    std::fs::write(
        &scenario,
        "base = \"paper-adaptive\"\nduration = 6.0\n[metrics]\nsettle_time = 3.0\n",
    )
    .unwrap();
    for float in ["f64", "f32"] {
        let out = dir.path().join(format!("c-{float}"));
        let o = auv()
            .args([
                "export",
                "--model",
                "remus",
                "--controller",
                "adaptive",
                "--lang",
                "c",
            ])
            .args([
                "--float",
                float,
                "--period",
                "0.0005",
                "--periods",
                "0.0005,0.01",
            ])
            // the first seconds of the adaptive run are still converging: judge on 5 m
            .args(["--track-bound", "5"])
            .arg("--scenario")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("closed-loop.json")).unwrap())
                .unwrap();
        let rows = report["rows"].as_array().unwrap();
        let names: Vec<&str> = rows.iter().map(|r| r["what"].as_str().unwrap()).collect();
        let c_row = format!("exported C {float}");
        assert_eq!(
            names,
            [
                "continuous-time controller (the simulator)",
                "exported Rust f64",
                "exported Rust f32",
                c_row.as_str()
            ]
        );
        // the C build computes what the Rust export computes, step after step
        assert!(
            report["c_vs_rust_max_ulps"].as_u64().unwrap() <= 1,
            "{report}"
        );
        assert_eq!(report["largest_tracking_period"].as_f64(), Some(0.0005));
        let md = std::fs::read_to_string(out.join("closed-loop.md")).unwrap();
        assert!(
            md.contains(&format!("| {c_row} |"))
                && md.contains("Largest period that tracks: 0.0005 s")
        );
    }
    // a model with thrusters, f64, compiled on its own with the strict flags
    let rov = dir.path().join("rov");
    let o = auv()
        .args([
            "export",
            "--model",
            "bluerov2",
            "--controller",
            "ideal",
            "--lang",
            "c",
        ])
        .args(["--no-check", "--out"])
        .arg(&rov)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let o = Command::new(cc)
        .args(codegen::export::STRICT_C_FLAGS)
        .arg("-c")
        .arg(rov.join("auv_bluerov2_controller.c"))
        .arg("-o")
        .arg(dir.path().join("rov.o"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let header = std::fs::read_to_string(rov.join("auv_bluerov2_controller.h")).unwrap();
    assert!(header.contains("AUV_BLUEROV2_N_THRUSTERS 8") && !header.contains("math.h"));
}

#[test]
fn export_refuses_a_mismatched_scenario_and_keeps_the_old_package() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pkg");
    let o = auv()
        .args([
            "export",
            "--controller",
            "adaptive",
            "--scenario",
            "paper-ideal",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("runs the ideal controller"), "{err}");
    assert!(!out.exists());
    // an existing package survives a failed export into the same folder
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let o = auv()
        .args([
            "export",
            "--controller",
            "ideal",
            "--model",
            "remus",
            "--period=-1",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("period"));
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "no partial folders left: {leftovers:?}");
}

#[test]
fn certify_proves_a_robust_tube_for_a_small_box_and_fails_for_a_large_one() {
    let dir = tempfile::tempdir().unwrap();
    let run = |percent: &str, out: &Path| {
        auv()
            .args([
                "certify",
                "--scenario",
                "paper-ideal",
                "--mismatch",
                percent,
            ])
            .args(["--mismatch-parameters", "m11,m22,m33,d11,d22,d33", "--out"])
            .arg(out)
            .output()
            .unwrap()
    };
    let small = dir.path().join("small");
    let o = run("1", &small);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(small.join("paper-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    let tube = &cert["robust_tube"];
    assert_eq!(tube["status"], "proved", "{tube}");
    let bound = tube["position_error_bound"].as_f64().unwrap();
    let observed = tube["observed"]["position_error_max"].as_f64().unwrap();
    assert!(observed <= bound && bound < 0.2, "{observed} {bound}");
    assert_eq!(tube["box"]["parameters"].as_array().unwrap().len(), 22);
    let md = std::fs::read_to_string(small.join("paper-ideal/certificate.md")).unwrap();
    assert!(md.contains("## Robust tube"), "{md}");
    // ±10 % is not proved from the paper's start: exit 1, with the reason
    let o = run("10", &dir.path().join("large"));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("robust tube not proved"), "{err}");
    // a parameter the model does not have
    let o = auv()
        .args(["certify", "--scenario", "paper-ideal", "--mismatch", "1"])
        .args(["--mismatch-parameters", "m77", "--out"])
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("m77"));
}

#[test]
fn certify_plan_proves_the_plans_box_and_its_sweep_stays_inside() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    std::fs::write(
        &plan,
        "name = \"ideal-1pct\"\nbase = \"paper-ideal\"\nsamples = 6\nseed = 3\n[[vary.plant]]\nparameters = [\"m11\", \"m22\", \"m33\", \"d11\", \"d22\", \"d33\"]\ndistribution = \"uniform\"\nrelative = 0.01\n[vary.disturbance]\ndistribution = \"uniform\"\nrelative = 0.01\n",
    )
    .unwrap();
    let out = dir.path().join("cert");
    let o = auv()
        .args(["certify", "--plan"])
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("ideal-1pct/certificate.json")).unwrap(),
    )
    .unwrap();
    let tube = &cert["robust_tube"];
    assert_eq!(tube["status"], "proved", "{tube}");
    let bound = tube["position_error_bound"].as_f64().unwrap();
    // the box is the plan's: m11 within ±1 %, the current's tc1 too, m44 fixed
    let range = |name: &str| {
        let p = tube["box"]["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap()
            .clone();
        (
            p["lo"].as_f64().unwrap(),
            p["design"].as_f64().unwrap(),
            p["hi"].as_f64().unwrap(),
        )
    };
    let (lo, d, hi) = range("m11");
    assert!((hi - lo - 0.02 * d).abs() < 1e-9 * d, "{lo} {d} {hi}");
    let (lo, d, hi) = range("tc1");
    assert!((hi - lo - 0.02 * d.abs()).abs() < 1e-9, "{lo} {d} {hi}");
    let (lo, _, hi) = range("m44");
    assert_eq!(lo, hi);
    // every sample of the plan's own sweep stays inside the proved bound, checked by the
    // sweep itself against the certificate
    let sw = dir.path().join("sw");
    let cert_file = out.join("ideal-1pct/certificate.json");
    let o = auv()
        .args(["sweep", "--quiet", "--out"])
        .arg(&sw)
        .arg(&plan)
        .arg("--tube")
        .arg(&cert_file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(sw.join("sweep.md")).unwrap();
    assert!(
        md.contains("## Against the robust tube")
            && md.contains("6 of the 6 samples that reached the end lie in the box")
            && md.contains("None exceeds the bound")
            && md.contains("figures/tube.svg"),
        "{md}"
    );
    // the bound is drawn over the covered samples' distribution, a valid SVG
    let svg = std::fs::read_to_string(sw.join("figures/tube.svg")).unwrap();
    roxmltree::Document::parse(&svg).unwrap();
    assert!(svg.contains("proved bound"));
    let html = std::fs::read_to_string(sw.join("sweep.html")).unwrap();
    assert!(html.contains("Against the robust tube"));
    // a bound the samples exceed (a certificate edited to claim too much) is an
    // inconsistency: named, exit 2
    let text = std::fs::read_to_string(&cert_file).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["robust_tube"]["position_error_bound"] = serde_json::json!(1e-6);
    let forged = dir.path().join("forged.json");
    std::fs::write(&forged, v.to_string()).unwrap();
    let o = auv()
        .args(["sweep", "merge", "--quiet"])
        .arg(&sw)
        .arg("--tube")
        .arg(&forged)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("sweep sample") && err.contains("robust tube"),
        "{err}"
    );
    let table =
        sweep::Table::from_parquet(std::fs::read(sw.join("sweep.parquet")).unwrap()).unwrap();
    let errors = table.f64s("max_position_error").unwrap();
    assert_eq!(errors.len(), 6);
    for e in errors {
        let e = e.unwrap();
        assert!(e <= bound, "sample error {e} > proved {bound}");
    }
    // a normal distribution has no box: refused, naming the column
    std::fs::write(
        &plan,
        "name = \"n\"\nbase = \"paper-ideal\"\nsamples = 2\nseed = 1\n[[vary.plant]]\nparameters = [\"m11\"]\ndistribution = \"normal\"\nrelative = 0.01\n",
    )
    .unwrap();
    let o = auv()
        .args(["certify", "--plan"])
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("plant.m11") && err.contains("normal"), "{err}");
}

#[test]
fn export_exits_non_zero_when_the_exported_controller_does_not_track() {
    let dir = tempfile::tempdir().unwrap();
    // the paper's adaptive gains at the default 100 Hz diverge (K_D·dt/M ≫ 2); shortened
    let scenario = dir.path().join("short.toml");
    std::fs::write(
        &scenario,
        "base = \"paper-adaptive\"\nduration = 10.0\n[metrics]\nsettle_time = 5.0\n",
    )
    .unwrap();
    let out = dir.path().join("paper");
    let o = auv()
        .args(["export", "--model", "remus", "--controller", "adaptive"])
        .args(["--periods", "0.01", "--track-bound", "5", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("does not track at the requested period 0.01 s")
            && err.contains("diverged at t = 3.64 s")
            && err.contains("the largest period tried that tracks is"),
        "{err}"
    );
    // numbers for people: no 17-digit times or angles
    assert!(!err.contains("3.6329999"), "{err}");
    // the package is written, with the verdict in its report
    let md = std::fs::read_to_string(out.join("closed-loop.md")).unwrap();
    assert!(
        md.contains("controller does not track at this period"),
        "{md}"
    );
    // the shipped 100 Hz examples track: exit 0
    for kind in ["ideal", "adaptive"] {
        let example = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("examples/export/remus-100hz-{kind}.toml"));
        let o = auv()
            .args(["export", "--model", "remus", "--controller", kind])
            .arg("--scenario")
            .arg(&example)
            .arg("--out")
            .arg(dir.path().join(kind))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        // the ideal package carries the sampled-data certificate; the adaptive one says
        // it has none
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(kind).join("closed-loop.json")).unwrap(),
        )
        .unwrap();
        let md = std::fs::read_to_string(dir.path().join(kind).join("closed-loop.md")).unwrap();
        if kind == "ideal" {
            let periods = report["sampled_data"]["periods"].as_array().unwrap();
            assert_eq!(periods[0]["period"].as_f64(), Some(0.01));
            assert!(md.contains("## Sampled-data certificate"), "{md}");
        } else {
            assert!(report["sampled_data"].is_null());
            assert!(md.contains("the adaptive one has none"), "{md}");
        }
    }
}

#[test]
fn certify_period_says_why_the_paper_gains_have_no_sampled_data_proof() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("short.toml");
    std::fs::write(
        &scenario,
        "base = \"paper-ideal\"\nduration = 20.0\n[metrics]\nsettle_time = 10.0\n",
    )
    .unwrap();
    let out = dir.path().join("cert");
    let o = auv()
        .args(["certify", "--period", "0.01", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    // the nominal certificate does not cover the paper's start, and the hold is too slow
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("sampled-data tube at 0.01 s not proved") && err.contains("20.214"),
        "{err}"
    );
    let cert: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("paper-ideal/certificate.json")).unwrap(),
    )
    .unwrap();
    let d = &cert["sampled_data"];
    assert_eq!(d["period"].as_f64(), Some(0.01));
    assert_eq!(d["tube"]["period"].as_f64(), Some(0.01));
    assert!(d["periods"].as_array().unwrap().len() > 1, "{d}");
    let md = std::fs::read_to_string(out.join("paper-ideal/certificate.md")).unwrap();
    assert!(md.contains("## Sampled-data tube at 0.01 s"), "{md}");
    // a period that is not one
    let o = auv()
        .args(["certify", "--period=-1", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("period > 0"));
}

#[test]
fn excite_refuses_an_ideal_scenario_and_bad_amplitudes_without_writing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("excite");
    for (args, expect) in [
        (
            vec!["--scenario", "paper-ideal"],
            "runs the ideal controller",
        ),
        (vec!["--amplitudes", "1,2"], "expected 6 numbers"),
        (vec!["--frequencies", "0,1"], "positive finite"),
    ] {
        let o = auv()
            .arg("excite")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(expect), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote output");
    }
}

const SWEEP_PLAN: &str = r#"
name = "cli"
base = "paper-ideal"
samples = 3
seed = 5
[scenario]
duration = 2.0
[[vary.plant]]
parameters = ["m11", "d11"]
distribution = "uniform"
relative = 0.2
[[vary.plant]]
parameters = ["m55"]
distribution = "normal"
relative = 2.0
"#;

#[test]
fn sweep_runs_shards_merges_reports_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    std::fs::write(&plan, SWEEP_PLAN).unwrap();
    let out = dir.path().join("sw");
    for i in 0..2 {
        let st = auv()
            .args(["sweep", "--quiet", "--out"])
            .arg(&out)
            .arg(&plan)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .status()
            .unwrap();
        assert!(st.success());
        if i == 0 {
            // one part of two: merge names the missing one and writes nothing
            let o = auv().args(["sweep", "merge"]).arg(&out).output().unwrap();
            assert!(!o.status.success());
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains("part-00001-of-00002"), "{err}");
            assert!(!out.join("sweep.md").exists());
        }
    }
    // rerunning one task the Slurm way (`sbatch --array=1`: a submission of one task,
    // first id 1) still computes shard 1 of 2, with the same bytes
    let part = out.join("part-00001-of-00002.parquet");
    let before = std::fs::read(&part).unwrap();
    let o = auv()
        .args(["sweep", "--out"])
        .arg(&out)
        .arg(&plan)
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "1")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("running shard 1/2"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(std::fs::read(&part).unwrap(), before);
    assert!(!out.join("part-00000-of-00001.parquet").exists());
    let o = auv().args(["sweep", "merge"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    let html = std::fs::read_to_string(out.join("sweep.html")).unwrap();
    for section in [
        "## Outcome",
        "## What varied",
        "## Metrics",
        "## Failed and out-of-region samples",
    ] {
        assert!(md.contains(section), "missing {section}");
    }
    assert!(
        html.contains("<svg") && !html.contains("src=\"figures/"),
        "html must be self-contained"
    );
    roxmltree::Document::parse(&std::fs::read_to_string(out.join("figures/ecdf.svg")).unwrap())
        .unwrap();
    // the report's counts are the table's
    let table =
        sweep::Table::from_parquet(std::fs::read(out.join("sweep.parquet")).unwrap()).unwrap();
    let status = table.strs("status").unwrap();
    let ok = status.iter().filter(|s| *s == "ok").count();
    assert!(md.contains(&format!("| ok | {ok} |")), "{md}");
    // every non-ok sample has its replay command, and the replay reproduces its row
    let k = status.iter().position(|s| s != "ok").unwrap_or(1);
    if status[k] != "ok" {
        assert!(md.contains(&format!("--sample {k} ")));
    }
    let run = dir.path().join("replay");
    let o = auv()
        .args(["sweep", "replay"])
        .arg(&out)
        .args(["--sample", &k.to_string(), "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("metrics identical"));
    assert!(run.join("scenario.toml").is_file() && run.join("metrics.json").is_file());
    // the replayed scenario is a scenario file `simulate` runs
    let o = auv()
        .args(["simulate", "--out"])
        .arg(dir.path().join("sim"))
        .arg(run.join("scenario.toml"))
        .output()
        .unwrap();
    assert_eq!(
        o.status.success(),
        status[k] == "ok" || status[k] == "left_region"
    );
}

#[test]
fn sweep_refuses_bad_plans_by_field_and_mixed_folders() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            SWEEP_PLAN.replace("samples = 3", "samples = 0"),
            "field `samples`",
        ),
        (
            SWEEP_PLAN.replace("\"d11\"", "\"d99\""),
            "vary.plant[0].parameters",
        ),
        (
            SWEEP_PLAN.replace("relative = 2.0", "relative = -2.0"),
            "vary.plant[1].relative",
        ),
        (
            SWEEP_PLAN.replace(
                "seed = 5",
                "seed = 5\n[[grid]]\nfield = \"gains.kd\"\nscale = []",
            ),
            "grid[0].scale",
        ),
    ];
    for (i, (text, field)) in cases.iter().enumerate() {
        let plan = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&plan, text).unwrap();
        let out = dir.path().join(format!("out{i}"));
        let o = auv()
            .args(["sweep", "--quiet", "--out"])
            .arg(&out)
            .arg(&plan)
            .output()
            .unwrap();
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(field) && err.contains(&format!("bad{i}.toml")),
            "{err}"
        );
        assert!(!out.exists(), "a refused plan must write nothing");
    }
    // a folder holds one sweep: another plan is refused, the first one's files untouched
    let (a, b) = (dir.path().join("a.toml"), dir.path().join("b.toml"));
    std::fs::write(&a, SWEEP_PLAN).unwrap();
    std::fs::write(&b, SWEEP_PLAN.replace("seed = 5", "seed = 6")).unwrap();
    let out = dir.path().join("one");
    assert!(
        auv()
            .args(["sweep", "--quiet", "--shard", "0/3", "--out"])
            .arg(&out)
            .arg(&a)
            .status()
            .unwrap()
            .success()
    );
    let o = auv()
        .args(["sweep", "--quiet", "--shard", "1/3", "--out"])
        .arg(&out)
        .arg(&b)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another plan"));
    assert!(!out.join("part-00001-of-00003.parquet").exists());
}

/// Whether a Slurm cluster takes jobs here: `None` when it does, the reason when not.
fn slurm_unavailable() -> Option<String> {
    // without a configuration sinfo retries for a minute: ask for 10 s at most
    let o = match Command::new("timeout")
        .args(["10", "sinfo", "-h", "-N", "-o", "%T"])
        .output()
    {
        Ok(o) => o,
        Err(e) => return Some(format!("could not run `timeout 10 sinfo` ({e})")),
    };
    let states = String::from_utf8_lossy(&o.stdout).to_string();
    let up = o.status.success()
        && states
            .lines()
            .any(|s| matches!(s.trim(), "idle" | "mixed" | "allocated"));
    (!up).then(|| {
        format!(
            "no node takes jobs (sinfo: {}{}); examples/cluster/single-node-slurm.sh brings one up",
            states.trim(),
            String::from_utf8_lossy(&o.stderr).trim()
        )
    })
}

/// `PATH` with `dir` first.
fn path_with(dir: &Path) -> std::ffi::OsString {
    let rest = std::env::var_os("PATH").unwrap_or_default();
    std::env::join_paths(std::iter::once(dir.to_path_buf()).chain(std::env::split_paths(&rest)))
        .unwrap()
}

/// `sbatch ARGS` (under `timeout 600`) submitted from `dir`, with the binary cargo built
/// for the tests first on the jobs' `PATH`.
fn sbatch(dir: &Path, args: &[std::ffi::OsString]) -> std::process::Output {
    let path = path_with(Path::new(env!("CARGO_BIN_EXE_auv")).parent().unwrap());
    Command::new("timeout")
        .args(["600", "sbatch", "--time=10", "--mem=1G"])
        .args(args)
        .env("PATH", path)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// Run `command` (a Slurm client tool) and insist it succeeds.
fn slurm_ok(command: &str, args: &[&str]) {
    let o = Command::new("timeout")
        .arg("60")
        .arg(command)
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{command} {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `examples/cluster/slurm.sh PLAN OUT` as an array job.
fn slurm_script_args<'a>(
    extra: &[&'a str],
    plan: &'a Path,
    out: &'a Path,
) -> Vec<std::ffi::OsString> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/cluster/slurm.sh");
    extra
        .iter()
        .map(std::ffi::OsString::from)
        .chain([script.into_os_string(), plan.into(), out.into()])
        .collect()
}

#[test]
fn slurm_array_sweep_merges_byte_for_byte() {
    // a real cluster: `.ci/run` installs Debian's slurmd, slurmctld and munge and starts a
    // single node (examples/cluster/single-node-slurm.sh), then requires this test to run
    let available = slurm_unavailable().map_or(Ok(()), Err);
    if needed(available, "AUV_REQUIRE_SLURM", "the Slurm cluster test").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    std::fs::write(&plan, SWEEP_PLAN.replace("samples = 3", "samples = 8")).unwrap();
    // one process
    let single = dir.path().join("single");
    let o = auv()
        .args(["sweep", "--quiet", "--out"])
        .arg(&single)
        .arg(&plan)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let expected = std::fs::read(single.join("sweep.parquet")).unwrap();
    // a four-task array, held while task 2 is cancelled, and a merge job that depends on it
    let out = dir.path().join("array");
    let array = slurm_script_args(&["--parsable", "--hold", "--array=0-3"], &plan, &out);
    let o = sbatch(dir.path(), &array);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let job = String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_string();
    slurm_ok("scancel", &[&format!("{job}_2")]);
    let merge_log = dir.path().join("merge.log");
    let merge_job = |log: &Path, dependency: &str| {
        let wrap = format!("auv sweep merge --quiet {}", out.display());
        let args: Vec<std::ffi::OsString> = vec![
            "--wait".into(),
            format!("--dependency=afterany:{dependency}").into(),
            format!("--output={}", log.display()).into(),
            "--wrap".into(),
            wrap.into(),
        ];
        let dir = dir.path().to_path_buf();
        std::thread::spawn(move || sbatch(&dir, &args))
    };
    let first_merge = merge_job(&merge_log, &job);
    std::thread::sleep(std::time::Duration::from_secs(1));
    slurm_ok("scontrol", &["release", &job]);
    let o = first_merge.join().unwrap();
    assert!(
        !o.status.success(),
        "the merge job succeeded with a task cancelled"
    );
    let log = std::fs::read_to_string(&merge_log).unwrap();
    // the merge names the missing part and gives the Slurm command that reruns it
    assert!(
        log.contains("part-00002-of-00004")
            && log.contains("sbatch --array=2 examples/cluster/slurm.sh PLAN"),
        "{log}"
    );
    for i in [0, 1, 3] {
        assert!(out.join(format!("part-0000{i}-of-00004.parquet")).is_file());
    }
    assert!(!out.join("part-00002-of-00004.parquet").exists());
    // the cancelled task rerun the usual way: a submission of one task, array id 2
    let rerun = slurm_script_args(&["--wait", "--array=2"], &plan, &out);
    let o = sbatch(dir.path(), &rerun);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join("part-00000-of-00001.parquet").exists());
    let o = auv()
        .args(["sweep", "merge", "--quiet"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(out.join("sweep.parquet")).unwrap(),
        expected,
        "the rerun's merge differs from one process"
    );
}

/// The Python interpreter of a virtual environment the package tests may install into
/// (`AUV_PYTHON`), or why there is none.
/// The tool a test needs, or `None` after printing why the test is skipped; a failure
/// instead when `require` (`AUV_REQUIRE_SLURM`, `AUV_REQUIRE_PYTHON`, set by `.ci/run`) is.
fn needed<T>(tool: Result<T, String>, require: &str, what: &str) -> Option<T> {
    match tool {
        Ok(t) => Some(t),
        Err(why) => {
            assert!(
                std::env::var(require).is_err(),
                "{require} is set but {why}"
            );
            eprintln!("skipping {what}: {why}");
            None
        }
    }
}

fn python_venv() -> Result<String, String> {
    let python = std::env::var("AUV_PYTHON")
        .map_err(|_| "AUV_PYTHON is not set (the Python interpreter of a virtual environment with maturin, pytest and mypy; .ci/run makes one)".to_string())?;
    let probe = Command::new(&python)
        .args(["-c", "import maturin, pytest, mypy, numpy"])
        .output()
        .map_err(|e| format!("cannot run AUV_PYTHON={python}: {e}"))?;
    if !probe.status.success() {
        return Err(format!(
            "AUV_PYTHON={python} lacks maturin, pytest, mypy or numpy: {}",
            String::from_utf8_lossy(&probe.stderr).trim()
        ));
    }
    Ok(python)
}

#[test]
fn python_package_installs_and_its_tests_pass() {
    // a real interpreter: `.ci/run` makes a virtual environment and requires this test
    let Some(python) = needed(
        python_venv(),
        "AUV_REQUIRE_PYTHON",
        "the Python package tests",
    ) else {
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // the environment's own `bin` first, as when it is activated (pip runs `maturin`)
    let bin = Path::new(&python).parent().unwrap_or(Path::new("."));
    let path = std::env::join_paths(std::iter::once(bin.to_path_buf()).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .unwrap();
    // installed from this tree now, so the tests never see a stale package
    let o = Command::new(&python)
        .env("PATH", &path)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--force-reinstall",
        ])
        .arg(root.join("python"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "pip install ./python failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    // every kernel of every compiled model evaluated here in Rust, for the package's
    // kernels to equal bit for bit (python/tests/test_kernels.py)
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("kernels.json");
    std::fs::write(&reference, kernel_reference().to_string()).unwrap();
    let o = Command::new(&python)
        .args(["-m", "pytest", "-q", "-rs"])
        .env("AUV_KERNEL_REFERENCE", &reference)
        .arg(root.join("python").join("tests"))
        .env("AUV_BIN", env!("CARGO_BIN_EXE_auv"))
        .env("PATH", &path)
        .current_dir(outside_the_repository())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    eprintln!("{text}");
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains(" passed"), "{text}");
    assert!(
        !text.contains("skipped"),
        "no Python test may skip here: {text}"
    );
}

/// `{model: {kernel: [{inputs: [[…]], bits: ["…"]}]}}`: three deterministic states per
/// kernel (every entry in [−0.3, 0.3], so the pitch is far from ±π/2) and the output's
/// IEEE bits as hex, from the compiled kernels through `sim::model::Model`.
fn kernel_reference() -> serde_json::Value {
    let mut models = serde_json::Map::new();
    for name in sim::model::Model::compiled_names() {
        let model = sim::model::Model::compiled_by_name(&name).unwrap();
        let mut kernels = serde_json::Map::new();
        for (k, spec) in model.kernel_specs().iter().enumerate() {
            let cases: Vec<serde_json::Value> = (0..3)
                .map(|state| {
                    let inputs: Vec<Vec<f64>> = spec
                        .inputs
                        .iter()
                        .enumerate()
                        .map(|(i, (_, len))| {
                            (0..*len)
                                .map(|j| {
                                    0.3 * (1.7 * (state as f64 + 1.0)
                                        + 0.37 * j as f64
                                        + 0.11 * i as f64)
                                        .sin()
                                })
                                .collect()
                        })
                        .collect();
                    let slices: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
                    let mut out = vec![0.0; spec.outputs];
                    model.eval_index(k, &slices, &mut out).unwrap();
                    let bits: Vec<String> = out
                        .iter()
                        .map(|x| format!("{:016x}", x.to_bits()))
                        .collect();
                    serde_json::json!({ "inputs": inputs, "bits": bits })
                })
                .collect();
            kernels.insert(spec.name.clone(), serde_json::Value::Array(cases));
        }
        models.insert(name, serde_json::Value::Object(kernels));
    }
    serde_json::Value::Object(models)
}

/// A run with sensor noise is proved by `auv certify --mismatch` when its robust tube
/// bounds the noise (kσ, this run's own samples within it): exit 0, and `certificate.md`
/// states the bound and its probability. Without `--mismatch` the same run is not proved
/// (the noise is unmodelled): exit 1, naming it.
#[test]
fn certify_proves_a_noisy_run_through_its_tube_and_says_at_what_probability() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("noisy.toml");
    std::fs::write(
        &scenario,
        "base = \"paper-ideal\"\nname = \"noisy\"\nduration = 30.0\n[initial]\neta = [20.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nnu = [0.0, 1.0, -0.1, 0.0, 0.0, 0.05]\n[sensor_noise]\nrate = 50.0\neta_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\nnu_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\n",
    )
    .unwrap();
    let out = dir.path().join("cert");
    let run = |extra: &[&str]| {
        auv()
            .args(["certify", "--scenario"])
            .arg(&scenario)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let plain = run(&[]);
    assert_eq!(plain.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&plain.stderr).contains("sensor noise"));
    let o = run(&["--mismatch", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("noisy/certificate.md")).unwrap();
    assert!(md.contains("Sensor noise bounded at"), "{md}");
    assert!(md.contains("exceeds it with probability ≤"), "{md}");
    let cert: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("noisy/certificate.json")).unwrap())
            .unwrap();
    let noise = &cert["robust_tube"]["disturbance"]["sensor_noise"];
    assert!(
        noise["exceed_probability"].as_f64().unwrap() <= 1e-3,
        "{noise}"
    );
    assert_eq!(cert["robust_tube"]["covers_this_run"], true);
}
