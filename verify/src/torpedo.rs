//! `auv reproduce --model remus100`: the torpedo's report (docs/remus100.md). It checks
//! the actuated model ([`check`]), runs every built-in closed-loop scenario of the model
//! (depth step, heading step, the lawnmower survey under ALOS guidance), certifies the
//! loops whose scenario declares a `[certificate]` box, and writes `report.md` and
//! `summary.json` from those runs — every number in them computed by this run.

pub mod check;
pub mod sampled;

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use sim::actuated::closed_loop::{ActuatedScenario, ActuatedSummary, BUILTIN, simulate};
use sim::output::write_atomic;

use crate::VerifyError;
use crate::actuated::ClosedLoopCertificate;
pub use check::{ActuatedCheck, check_actuated};

/// What `auv reproduce --model NAME` found for an actuated model.
#[derive(Clone, Debug, Serialize)]
pub struct TorpedoSummary {
    /// Model name.
    pub model: String,
    /// `compiled` when the model file is one the build compiled (its SHA-256 matches),
    /// else `interpreted`.
    pub plant_kernels: String,
    /// The model checks.
    pub check: ActuatedCheck,
    /// Each run's summary, in scenario order.
    pub runs: Vec<ActuatedSummary>,
    /// Each certificate, for the scenarios with a `[certificate]` box.
    pub certificates: Vec<ClosedLoopCertificate>,
    /// Wall seconds of the whole reproduction (timing field).
    pub wall_seconds: f64,
}

/// The built-in closed-loop scenarios of the actuated model named `model`, in order.
pub fn builtin_scenarios(model: &str) -> Vec<String> {
    BUILTIN
        .iter()
        .filter(|(_, text)| {
            text.parse::<toml::Table>()
                .is_ok_and(|t| t.get("model").and_then(|m| m.as_str()) == Some(model))
        })
        .map(|(name, _)| name.to_string())
        .collect()
}

/// The scenarios a reproduction of `model` (a built-in actuated model's name or an
/// actuated model file) runs: `scenarios` as given, or else the built-ins written for a
/// model of its name — run on the file's model when `model` is a file (its controller
/// files are checked against it again).
pub fn load_scenarios(
    model: &str,
    scenarios: &[String],
) -> Result<Vec<ActuatedScenario>, VerifyError> {
    if !scenarios.is_empty() {
        return Ok(scenarios
            .iter()
            .map(|n| ActuatedScenario::load(n))
            .collect::<Result<_, _>>()?);
    }
    let plant = sim::actuated::ActuatedPlant::load(model)?;
    let names = builtin_scenarios(plant.name());
    if names.is_empty() {
        let message = format!(
            "no closed-loop scenario is built in for a model named `{}`: give --scenario",
            plant.name()
        );
        return Err(VerifyError::Unsupported(message));
    }
    let is_builtin = sim::actuated::BUILTIN.iter().any(|(n, _)| *n == model);
    let mut out = Vec::new();
    for name in names {
        let text = ActuatedScenario::builtin_text(&name);
        let text = match is_builtin {
            true => text.to_string(),
            false => with_model(text, model).map_err(|e| io(Path::new(&name), e))?,
        };
        out.push(ActuatedScenario::from_str(&text, &name)?);
    }
    Ok(out)
}

/// Scenario text with its `model` replaced by `file`.
fn with_model(text: &str, file: &str) -> Result<String, String> {
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
    table.insert("model".into(), toml::Value::String(file.to_string()));
    toml::to_string(&table).map_err(|e| e.to_string())
}

fn io(path: &Path, e: impl std::fmt::Display) -> VerifyError {
    VerifyError::Io(format!("{}: {e}", path.display()))
}

/// Run the scenarios ([`load_scenarios`]) into `out`: one
/// folder per scenario (`timeseries.csv`, `summary.json`, and `certificate.json` /
/// `certificate.md` when it has a box), then `check.json`, `summary.json` and
/// `report.md`. `progress` hears each step's name.
pub fn reproduce(
    model: &str,
    scenarios: &[String],
    out: &Path,
    progress: &mut dyn FnMut(&str),
) -> Result<TorpedoSummary, VerifyError> {
    let start = std::time::Instant::now();
    let loaded = load_scenarios(model, scenarios)?;
    let mut runs = Vec::new();
    let mut certificates = Vec::new();
    let mut rank_run = None;
    for s in &loaded {
        progress(&format!("simulating {}", s.spec.name));
        let run = simulate(s).map_err(|e| VerifyError::During {
            during: format!("simulating `{}`", s.spec.name),
            source: Box::new(e.into()),
        })?;
        let dir = out.join(&s.spec.name);
        run.write(&dir)?;
        if let Some(box_spec) = &s.spec.certificate {
            progress(&format!("certifying {}", s.spec.name));
            certificates.push(certify_into(s, &dir)?);
            // a state-dependent metric is shown beside the best constant one on its box
            if box_spec
                .metric_states
                .as_ref()
                .is_some_and(|m| !m.is_empty())
            {
                progress(&format!(
                    "certifying {} with a constant metric",
                    s.spec.name
                ));
                let mut constant = s.clone();
                if let Some(r) = constant.spec.certificate.as_mut() {
                    r.metric_states = None;
                }
                certificates.push(certify_into(&constant, &dir.join("constant-metric"))?);
            }
        }
        runs.push(run.summary);
        if rank_run.is_none() || s.controller.guidance().is_some() {
            rank_run = Some((s.spec.name.clone(), run.rows));
        }
    }
    progress("checking the model");
    let plant = &loaded[0].plant;
    let check = check_actuated(
        plant,
        rank_run.as_ref().map(|(n, r)| (n.as_str(), r.as_slice())),
    );
    let summary = TorpedoSummary {
        model: plant.name().to_string(),
        plant_kernels: match plant.compiled() {
            Some(_) => "compiled".into(),
            None => "interpreted".into(),
        },
        check,
        runs,
        certificates,
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| io(out, e))? + "\n";
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    write_atomic(&out.join("report.md"), report(&summary).as_bytes())?;
    Ok(summary)
}

/// Certify `s`'s loop on its box into `dir` (`certificate.json`, `certificate.md`).
fn certify_into(s: &ActuatedScenario, dir: &Path) -> Result<ClosedLoopCertificate, VerifyError> {
    let c = crate::actuated::certify(s)?;
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let json = serde_json::to_string_pretty(&c).map_err(|e| io(dir, e))? + "\n";
    write_atomic(&dir.join("certificate.json"), json.as_bytes())?;
    write_atomic(&dir.join("certificate.md"), c.markdown().as_bytes())?;
    Ok(c)
}

fn opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("–".into(), |x| format!("{:.digits$}", x * scale))
}

/// `report.md` of a reproduction.
pub fn report(s: &TorpedoSummary) -> String {
    let mut r = format!(
        "# {}: tracking, actuators and certificates\n\nWritten by `auv reproduce --model {}` from the runs below; every number is this run's. Model SHA-256 `{}` ({} kernels).\n\n## Model checks\n\n| property | status | numbers |\n|---|---|---|\n",
        s.model, s.model, s.check.model_sha256, s.plant_kernels
    );
    for i in &s.check.items {
        let cell = |t: &str| t.replace('|', "\\|");
        let _ = writeln!(
            r,
            "| {} | {} | {} |",
            cell(&i.property),
            i.status,
            cell(&i.detail)
        );
    }
    r.push_str("\n`proved`: a floating-point proof; `sampled`: held at every sample, not proved between them; `observed`: a measured fact; `stated`: structural.\n\n## Runs\n\n| scenario | controller | simulated [s] | depth error end / max after settling [m] | heading error end / max after settling [°] | cross-track after each turn, max [m] | final surge [m/s] |\n|---|---|---|---|---|---|---|\n");
    for run in &s.runs {
        let cross = run
            .path
            .as_ref()
            .and_then(|p| p.max_abs_cross_track_settled);
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} / {} | {} / {} | {} | {:.3} |",
            run.scenario,
            run.controller,
            run.duration,
            opt(run.final_depth_error, 1.0, 3),
            opt(run.max_depth_error_settled, 1.0, 3),
            opt(run.final_heading_error, 180.0 / std::f64::consts::PI, 2),
            opt(
                run.max_heading_error_settled,
                180.0 / std::f64::consts::PI,
                2
            ),
            opt(cross, 1.0, 2),
            run.final_surge
        );
    }
    for run in &s.runs {
        path_section(&mut r, run);
    }
    actuator_section(&mut r, &s.runs);
    certificate_section(&mut r, &s.certificates);
    r
}

fn path_section(r: &mut String, run: &ActuatedSummary) {
    let Some(p) = &run.path else { return };
    let _ = write!(
        r,
        "\n### `{}`: path following\n\n{} waypoints, {} legs started. A leg's error is judged from {} s after its start to its end (legs shorter than that are not judged).\n\n| leg | from [s] | to [s] | max cross-track [m] | after settling [m] | depth error after settling [m] |\n|---|---|---|---|---|---|\n",
        run.scenario, p.waypoints, p.legs_started, p.leg_settle_time
    );
    for l in &p.legs {
        let _ = writeln!(
            r,
            "| {} | {:.1} | {:.1} | {:.2} | {} | {} |",
            l.leg,
            l.start_time,
            l.end_time,
            l.max_abs_cross_track,
            opt(l.max_abs_cross_track_settled, 1.0, 2),
            opt(l.max_abs_depth_error_settled, 1.0, 3)
        );
    }
}

fn actuator_section(r: &mut String, runs: &[ActuatedSummary]) {
    r.push_str("\n## Actuator use\n\n| scenario | input | largest \\|position\\| | commanded beyond its limits (clamped) |\n|---|---|---|---|\n");
    for run in runs {
        for (name, peak) in &run.max_abs_actuator {
            let f = run.saturated_fraction.get(name).copied().unwrap_or(0.0);
            let _ = writeln!(
                r,
                "| {} | {name} | {peak:.4} | {:.1} % of output times |",
                run.scenario,
                100.0 * f
            );
        }
    }
}

/// Whether a certificate of `scenario` with a state-dependent metric is in the list (the
/// constant one beside it lives in its `constant-metric` folder).
fn metric_states_of(certificates: &[ClosedLoopCertificate], scenario: &str) -> bool {
    certificates
        .iter()
        .any(|c| c.scenario == scenario && !c.metric_states.is_empty())
}

fn certificate_section(r: &mut String, certificates: &[ClosedLoopCertificate]) {
    r.push_str("\n## Certificates\n\nA metric — constant, or affine in the states a scenario's `metric_states` names — is searched on samples of each scenario's `[certificate]` box (Clarabel), then checked on the whole box by interval branch-and-bound; a rate is called proved only when every box passes. A box with a state-dependent metric is certified with a constant metric too, side by side.\n\n");
    if certificates.is_empty() {
        r.push_str("No scenario of this run declares a `[certificate]` box.\n");
    }
    for c in certificates {
        let rate = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.4e} /s"));
        let margin = c.whole_box_margin.map_or("–".into(), |[m, need]| {
            format!("{m:.3e} against {need:.3e}")
        });
        let (metric, folder) = match c.metric_states.is_empty() {
            true if metric_states_of(certificates, &c.scenario) => (
                "constant metric".to_string(),
                format!("{}/constant-metric", c.scenario),
            ),
            true => ("constant metric".to_string(), c.scenario.clone()),
            false => (
                format!("metric affine in `{}`", c.metric_states.join("`, `")),
                c.scenario.clone(),
            ),
        };
        let _ = writeln!(
            r,
            "- `{}` ({}, {metric}): **{}**{}. Sampled rate {}; proved rate {}; whole-box margin {}; {} boxes proved, deepest split {}. Details in `{folder}/certificate.md`.",
            c.scenario,
            c.controller,
            c.status,
            if c.reason.is_empty() {
                String::new()
            } else {
                format!(" — {}", c.reason)
            },
            rate(c.sampled_rate),
            rate(c.proved_rate),
            margin,
            c.boxes_proved,
            c.max_depth_used,
        );
        if let Some(m) = &c.slowest_mode {
            let _ = writeln!(
                r,
                "  Computed: the slowest eigenvalue of the loop at the box's centre has real part {:.4e} /s{}; no constant metric certifies a rate above {:.4e} /s on the box (and where the centre is an equilibrium of the slice, no state-dependent one either).",
                m.real,
                m.mostly_in
                    .as_ref()
                    .map_or(String::new(), |s| format!(" (mostly `{s}`)")),
                m.rate_bound
            );
        }
    }
}
