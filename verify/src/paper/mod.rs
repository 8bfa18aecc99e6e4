//! The paper reproduced, as a library (`auv reproduce` prints what it returns): model
//! checks, both paper scenarios, their certificates, the identification claim made true
//! (REMUS), figures, and the report a reviewer reads (`report.md` with linked SVG,
//! `report.html` self-contained). Every verdict is computed from the run it describes.

mod claims;
mod doc;
mod figures;
mod findings;
mod made_true;

use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use sim::output::human;

pub use claims::Claim;
use doc::Doc;

use crate::{During, VerifyError};

type Result<T> = std::result::Result<T, VerifyError>;

/// The terminal/JSON summary.
#[derive(Serialize)]
pub struct ReproduceSummary {
    /// Tool version.
    pub tool_version: &'static str,
    /// The model every part of the run used.
    pub model: String,
    /// SHA-256 of its file.
    pub model_sha256: String,
    /// Claims and verdicts.
    pub claims: Vec<Claim>,
    /// Report path.
    pub report: String,
    /// Wall time (timing field).
    pub wall_time_seconds: f64,
}

impl ReproduceSummary {
    /// The summary as `summary.json` holds it (pretty JSON, a final newline).
    pub fn to_json(&self) -> Result<String> {
        json_text(self)
    }
}

/// Where a run is (for a progress display): stages, each with a number of steps.
/// Every method does nothing by default.
pub trait Progress {
    /// A stage of `steps` steps starts.
    fn stage(&mut self, _label: &str, _steps: usize) {}
    /// What the stage is doing now.
    fn message(&mut self, _text: &str) {}
    /// One step of the stage is done.
    fn step_done(&mut self) {}
    /// The stage is over.
    fn stage_done(&mut self) {}
}

/// No progress display.
pub struct Silent;

impl Progress for Silent {}

/// What a reproduction runs: the model every part uses, the name of its file in the
/// report, and the scenarios.
pub struct Plan {
    /// The model (a compiled model's name or a model file).
    pub model: sim::model::Model,
    /// Its file as the report names it.
    pub model_file: String,
    /// Scenario names or files.
    pub scenarios: Vec<String>,
    /// The model argument as given (scenarios are loaded against it).
    model_arg: String,
    /// Whether the scenarios are the model's own (no `--scenario` given).
    own_scenarios: bool,
}

impl Plan {
    /// The plan for `model` (a compiled model's name or a model file) and `scenarios`
    /// (none: the model's built-in ideal and adaptive scenarios).
    pub fn new(model: &str, scenarios: &[String]) -> Result<Plan> {
        let m = sim::model::Model::load(model, "--model")?;
        let file = if m.compiled() && !Path::new(model).is_file() {
            m.layout().file.clone()
        } else {
            model.to_string()
        };
        let names = if !scenarios.is_empty() {
            scenarios.to_vec()
        } else if m.name() == "remus" {
            vec!["paper-ideal".into(), "paper-adaptive".into()]
        } else {
            let own: Vec<String> = ["ideal", "adaptive"]
                .iter()
                .map(|c| format!("{}-{c}", m.name()))
                .filter(|n| sim::scenario::BUILTIN.iter().any(|(b, _)| b == n))
                .collect();
            if own.is_empty() {
                return Err(VerifyError::Unsupported(format!(
                    "model `{}` has no built-in scenarios: give one or more with --scenario FILE (a file may start with base = \"bluerov2-ideal\")",
                    m.name()
                )));
            }
            own
        };
        Ok(Plan {
            model: m,
            model_file: file,
            scenarios: names,
            model_arg: model.to_string(),
            own_scenarios: scenarios.is_empty(),
        })
    }
}

/// One stage with `steps` steps, reported to `progress` around `work`.
fn stage<T>(
    progress: &mut dyn Progress,
    label: &str,
    steps: usize,
    work: impl FnOnce(&mut dyn Progress) -> Result<T>,
) -> Result<T> {
    progress.stage(label, steps);
    let value = work(progress)?;
    progress.stage_done();
    Ok(value)
}

/// Run the whole reproduction into `out`: `check/`, one folder per scenario, `excite/`
/// and the designed run (REMUS with its own scenarios), `figures/`, `report.md`,
/// `report.html` and `summary.json`.
pub fn reproduce(plan: &Plan, out: &Path, progress: &mut dyn Progress) -> Result<ReproduceSummary> {
    let start = Instant::now();
    let the_model = &plan.model;
    let model_file = &plan.model_file;
    let names = &plan.scenarios;
    // 1. model checks (of the text the kernels were built from: embedded when compiled)
    let check = stage(progress, "model checks and identifiability", 1, |p| {
        let check = crate::check::check_model_text(the_model.source_text(), model_file)
            .during(|| format!("checking {model_file}"))?;
        sim::output::write_atomic(&out.join("check/check.json"), json_text(&check)?.as_bytes())?;
        sim::output::write_atomic(&out.join("check/check.txt"), check.to_text().as_bytes())?;
        p.step_done();
        Ok(check)
    })?;
    // 2. simulations
    let runs = stage(progress, "closed-loop simulations", names.len(), |p| {
        let mut runs = Vec::new();
        for n in names {
            p.message(&format!("simulating {n}"));
            let s = sim::Scenario::load_with_model(n, Some(&plan.model_arg))?;
            let run = sim::simulate(&s).during(|| format!("simulating `{}`", s.name()))?;
            run.write(&out.join(s.name()))?;
            runs.push(run);
            p.step_done();
        }
        Ok(runs)
    })?;
    // 3. certificates
    let certs = stage(
        progress,
        "contraction certificates (Clarabel)",
        runs.len(),
        |p| {
            let mut certs = Vec::new();
            for run in &runs {
                let s = &run.summary.scenario;
                p.message(&format!("certifying {}", s.name()));
                let c = crate::certify::certify(s, Some(run))?;
                c.write(&out.join(s.name()))?;
                certs.push(c);
                p.step_done();
            }
            Ok(certs)
        },
    )?;
    // 3b. the paper's identification claim made true (REMUS and its own scenarios only)
    let made_true = if plan.own_scenarios && the_model.name() == "remus" {
        let label = "identifiable parameterisation and excitation design";
        Some(stage(progress, label, 1, |p| {
            let m = made_true::run(out)?;
            p.step_done();
            Ok(m)
        })?)
    } else {
        None
    };
    // 4. report
    let claims = stage(progress, "report and figures", 1, |p| {
        let claims = report(plan, out, &check, &runs, &certs, made_true.as_ref(), start)?;
        p.step_done();
        Ok(claims)
    })?;
    let summary = ReproduceSummary {
        tool_version: env!("CARGO_PKG_VERSION"),
        model: the_model.name().to_string(),
        model_sha256: the_model.sha256().to_string(),
        claims,
        report: out.join("report.md").display().to_string(),
        wall_time_seconds: start.elapsed().as_secs_f64(),
    };
    sim::output::write_atomic(&out.join("summary.json"), summary.to_json()?.as_bytes())?;
    Ok(summary)
}

/// The claims, and `report.md`/`report.html` with every section.
fn report(
    plan: &Plan,
    out: &Path,
    check: &crate::check::CheckReport,
    runs: &[sim::RunOutput],
    certs: &[crate::certify::Certificate],
    made_true: Option<&made_true::MadeTrue>,
    start: Instant,
) -> Result<Vec<Claim>> {
    let the_model = &plan.model;
    let printed_r = printed_rotation_error();
    let error_equations = claims::error_equations(&runs[0].summary.scenario)
        .during(|| "evaluating the error equations (31)".into())?;
    let mut claims = claims::claims(&claims::Evidence {
        check,
        runs,
        certs,
        printed_rotation_error: printed_r,
        error_equations,
    });
    if let Some(m) = made_true {
        let paper_lambda2 = runs
            .iter()
            .zip(certs)
            .find(|(r, _)| r.summary.adaptive.is_some())
            .map_or(0.0, |(_, c)| c.certified_rate);
        claims.push(made_true::claim(m, paper_lambda2));
    }
    let paper = "“Adaptive trajectory tracking control and parameter identification for AUVs based on contraction theory”";
    let mut doc = Doc::new(&if the_model.name() == "remus" {
        format!("Reproduction of {paper}")
    } else {
        format!(
            "The claims of {paper}, tried on model `{}`",
            the_model.name()
        )
    });
    doc.p(&format!(
        "Generated by auv {} (`auv reproduce`). Every number below is computed by this run, except where a figure is cited from elsewhere. The model is `{}` ({}, SHA-256 {}, {}): the checks, the simulations and the certificates all use it. Scenarios: {}. Timing fields aside, the output is deterministic.",
        env!("CARGO_PKG_VERSION"),
        the_model.name(),
        plan.model_file,
        the_model.sha256(),
        if the_model.compiled() { "compiled" } else { "interpreted" },
        plan.scenarios.join(", ")
    ));
    summary_section(&mut doc, &claims);
    checks_section(&mut doc, check);
    identifiability_section(&mut doc, the_model, check, runs);
    for (run, cert) in runs.iter().zip(certs) {
        scenario_section(&mut doc, out, run, cert)?;
    }
    if let Some(m) = made_true {
        made_true::section(&mut doc, out, m)?;
    }
    readings_section(&mut doc, printed_r);
    doc.p(&format!(
        "Total wall time of `auv reproduce`: {:.2} s (timing).",
        start.elapsed().as_secs_f64()
    ));
    doc.html.push_str("</body></html>\n");
    sim::output::write_atomic(&out.join("report.md"), doc.md.as_bytes())?;
    sim::output::write_atomic(&out.join("report.html"), doc.html.as_bytes())?;
    Ok(claims)
}

fn json_text<T: Serialize>(value: &T) -> Result<String> {
    Ok(sim::finite_json::to_string_pretty(value).map_err(VerifyError::Io)? + "\n")
}

/// The printed eq (14) of the paper, evaluated as printed (to show it is not a rotation).
fn printed_rotation_error() -> f64 {
    let mut worst = 0.0f64;
    for k in 0..50 {
        let (f, th, ps) = (
            0.3 + 0.05 * k as f64,
            -0.7 + 0.03 * k as f64,
            1.1 - 0.04 * k as f64,
        );
        let (sf, cf, st, ct, sp, cp) = (f.sin(), f.cos(), th.sin(), th.cos(), ps.sin(), ps.cos());
        let r = [
            [cp * ct, -sp * ct + cp * st * sf, sp * st + cp * ct * sf],
            [sp * ct, cp * ct + sf * st * sp, -cp * st + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ];
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 =
                    (0..3).map(|l| r[l][i] * r[l][j]).sum::<f64>() - if i == j { 1.0 } else { 0.0 };
                worst = worst.max(d.abs());
            }
        }
    }
    worst
}

fn summary_section(doc: &mut Doc, claims: &[Claim]) {
    doc.h(2, "Summary: the paper's claims against this run", "summary");
    let rows: Vec<Vec<String>> = claims
        .iter()
        .map(|c| {
            vec![
                c.claim.clone(),
                c.source.clone(),
                c.measured.clone(),
                c.verdict.clone(),
                c.explanation.clone(),
            ]
        })
        .collect();
    doc.table(
        &["claim", "where", "measured here", "verdict", "explanation"],
        &rows,
        Some(3),
    );
}

fn checks_section(doc: &mut Doc, check: &crate::check::CheckReport) {
    doc.h(2, "Model checks", "checks");
    let rows: Vec<Vec<String>> = check
        .properties
        .iter()
        .map(|p| {
            vec![
                p.name.clone(),
                p.used_by.clone(),
                p.outcome().into(),
                p.detail.clone(),
            ]
        })
        .collect();
    doc.table(&["property", "used by", "result", "detail"], &rows, None);
}

fn identifiability_section(
    doc: &mut Doc,
    model: &sim::model::Model,
    check: &crate::check::CheckReport,
    runs: &[sim::RunOutput],
) {
    doc.h(2, "Identifiability", "identifiability");
    let (rank, cols) = check.regressor_rank;
    doc.p(&format!(
        "The plant regressor stacked over {} random states has rank {rank} of {cols}.{}",
        check.samples,
        if rank < cols {
            " Any direction in its null space is invisible to every trajectory, so Z(t) = ∫ Φ_fᵀΦ_f is singular along it for all t and λ_z = 0: the sufficient-excitation condition (42) cannot hold, whatever the trajectory or the gains."
        } else {
            " No parameter combination is structurally invisible; whether a trajectory excites every direction is measured by λ_min(Z) in each adaptive scenario."
        }
    ));
    let items: Vec<String> = check
        .unidentifiable
        .iter()
        .map(|u| {
            format!(
                "{} (relative singular value {:.1e}){}",
                u.combination
                    .iter()
                    .map(|(n, w)| format!("{w:+.4}·{n}"))
                    .collect::<Vec<_>>()
                    .join(" "),
                u.relative_singular_value,
                u.symbolic
                    .as_ref()
                    .map(|s| format!(" — {s}"))
                    .unwrap_or_default()
            )
        })
        .collect();
    if !items.is_empty() {
        doc.list(&items);
    }
    for pair in findings::proportional_pairs(model) {
        doc.p(&findings::structural_sentence(model, &pair));
        for run in runs {
            if let Some(text) = findings::run_sentence(run, &pair) {
                doc.p(&text);
            }
        }
    }
}

fn scenario_section(
    doc: &mut Doc,
    out: &Path,
    run: &sim::RunOutput,
    cert: &crate::certify::Certificate,
) -> Result<()> {
    let s = &run.summary.scenario;
    let st = &run.summary.stats;
    doc.h(2, &format!("Scenario {}", s.name()), s.name());
    doc.p(&format!(
        "{}. Integrator {}; {} steps accepted, {} rejected, {} right-hand-side and {} Jacobian evaluations; simulated {} s in {:.3} s of wall time (timing). Files: {n}/timeseries.csv, {n}/summary.json, {n}/certificate.md.",
        s.description(),
        s.integrator(),
        st.steps_accepted,
        st.steps_rejected,
        st.rhs_evaluations,
        st.jacobian_evaluations,
        human(s.duration()),
        run.summary.wall_time_seconds,
        n = s.name()
    ));
    let tr = &run.summary.tracking;
    let rows: Vec<Vec<String>> = sim::run::AXES
        .iter()
        .enumerate()
        .map(|(k, a)| {
            vec![
                a.to_string(),
                format!("{:.3e}", tr.max_abs_error_in_window[k]),
                format!("{:.3}", tr.peak_abs_tau[k]),
            ]
        })
        .collect();
    doc.table(
        &[
            "axis",
            &format!(
                "max |η − η_d| on [{}, {}] s",
                human(tr.window[0]),
                human(tr.window[1])
            ),
            "peak |τ|",
        ],
        &rows,
        None,
    );
    doc.p(&format!(
        "RMS position error: {:.4e} m over the run, {:.4e} m on the window.",
        tr.rms_position_error, tr.rms_position_error_in_window
    ));
    if let Some(a) = &run.summary.adaptive {
        estimates_table(doc, a);
    }
    figures::scenario_figures(doc, out, run, Some(cert))?;
    doc.h(
        3,
        &format!("Certificate ({})", s.name()),
        &format!("cert-{}", s.name()),
    );
    doc.raw_md(&cert.to_markdown());
    Ok(())
}

fn estimates_table(doc: &mut Doc, a: &sim::run::AdaptiveSummary) {
    let rows: Vec<Vec<String>> = a
        .parameters
        .iter()
        .map(|p| {
            vec![
                p.name.clone(),
                human(p.true_value),
                format!("{:.6}", p.final_estimate),
                format!("{:.2e} ({})", p.final_error, p.error_kind),
                p.within_1pct_after
                    .map_or("never".into(), |t| format!("{t:.2} s")),
                p.within_5pct_after
                    .map_or("never".into(), |t| format!("{t:.2} s")),
            ]
        })
        .collect();
    doc.table(
        &[
            "parameter",
            "true",
            "final estimate",
            "final error",
            "within 1 % after",
            "within 5 % after",
        ],
        &rows,
        None,
    );
    let weak: Vec<String> = a
        .least_excited
        .iter()
        .map(|w| {
            format!(
                "eigenvalue {:.3e}: {}",
                w.eigenvalue,
                w.combination
                    .iter()
                    .map(|(n, x)| format!("{x:+.3}·{n}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            )
        })
        .collect();
    doc.p(if a.not_converged_5pct.is_empty() {
        "Least-excited directions of the final memory Z:"
    } else {
        "Least-excited directions of the final memory Z (the estimates that do not converge are the large components of these):"
    });
    doc.list(&weak);
    let ratio = a.max_filter_identity_residual / a.max_abs_tau_f.max(f64::MIN_POSITIVE);
    doc.p(&format!(
        "Pipeline identity Φ_f Θ = τ_f along the whole run (it checks plant, regressor, filters and controller together): max |Φ_f Θ − τ_f| = {:.3e} against max |τ_f| = {:.3e}, a ratio of {ratio:.1e}{}.",
        a.max_filter_identity_residual,
        a.max_abs_tau_f,
        if ratio <= 1e-6 {
            ""
        } else {
            " — larger than 1e-6: plant, regressor, filters or controller disagree"
        }
    ));
}

fn readings_section(doc: &mut Doc, printed_r: f64) {
    doc.h(2, "Readings of the printed text", "readings");
    doc.list(&[
        format!("eq (14): the printed R is not orthogonal (max |RᵀR − I| = {printed_r:.3}); the standard ZYX rotation is used, and `auv check` rejects a non-orthogonal R."),
        "eqs (28)-(30): v_r = J⁻¹(η̇_d − K_p e), v̇_r = J⁻¹(η̈_r − J̇ v_r) with η̈_r = η̈_d − K_p(J v − η̇_d), τ = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀe − K_D(v − v_r) (consistent with eqs 31 and 37).".into(),
        "eq (40): the printed β ODE equals β = Z(θ̂ − Θ) only when Γ commutes with Z; the simulator uses the exact β = Zθ̂ − q with q̇ = (Φ_fᵀτ_f − q)/ε_m.".into(),
        "eq (52): ψ_d = atan(y_d/x_d) jumps by π at t = 10π s; the continuous branch ψ_d = 0.05 t is used.".into(),
    ]);
}
