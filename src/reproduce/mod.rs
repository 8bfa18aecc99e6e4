//! `auv reproduce`: model checks, both paper scenarios, certificates, figures, and the
//! report a reviewer reads (`report.md` with linked SVG, `report.html` self-contained).

mod claims;
mod doc;
mod figures;
mod findings;
mod made_true;

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use sim::output::human;

use claims::Claim;
use doc::Doc;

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

fn bar(quiet: bool, len: u64, msg: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template("{spinner} {msg:<44} [{bar:30}] {pos}/{len} {elapsed}")
            .expect("style")
            .progress_chars("=> "),
    );
    b.set_message(msg.to_string());
    b
}

/// The model every part of the run uses (a compiled model's name or a model file), the
/// name of its file in the report, and the scenarios to run when none are given.
fn resolve_model(
    model: &str,
    scenarios: &[String],
) -> Result<(sim::model::Model, String, Vec<String>)> {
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
            bail!(
                "model `{}` has no built-in scenarios: give one or more with --scenario FILE (a file may start with base = \"bluerov2-ideal\")",
                m.name()
            );
        }
        own
    };
    Ok((m, file, names))
}

/// Run the whole pipeline into `out`.
pub fn reproduce(
    out: &Path,
    scenarios: &[String],
    model: &str,
    quiet: bool,
    json: bool,
) -> Result<ExitCode> {
    let start = Instant::now();
    let (the_model, model_file, names) = resolve_model(model, scenarios)?;
    crate::note_if_interpreted(&the_model);
    let quiet = quiet || json;
    // 1. model checks (of the text the kernels were built from: embedded when compiled)
    let b = bar(quiet, 1, "model checks and identifiability");
    let check = verify::check::check_model_text(the_model.source_text(), &model_file)
        .with_context(|| format!("checking {model_file}"))?;
    sim::output::write_atomic(&out.join("check/check.json"), json_text(&check)?.as_bytes())?;
    sim::output::write_atomic(&out.join("check/check.txt"), check.to_text().as_bytes())?;
    b.inc(1);
    b.finish();
    // 2. simulations
    let b = bar(quiet, names.len() as u64, "closed-loop simulations");
    let mut runs = Vec::new();
    for n in &names {
        b.set_message(format!("simulating {n}"));
        let s = sim::Scenario::load_with_model(n, Some(model))?;
        let run = sim::simulate(&s).with_context(|| format!("simulating `{}`", s.name()))?;
        run.write(&out.join(s.name()))?;
        runs.push(run);
        b.inc(1);
    }
    b.finish();
    // 3. certificates
    let b = bar(
        quiet,
        runs.len() as u64,
        "contraction certificates (Clarabel)",
    );
    let mut certs = Vec::new();
    for run in &runs {
        let s = &run.summary.scenario;
        b.set_message(format!("certifying {}", s.name()));
        let c = verify::certify::certify(s, Some(run))?;
        c.write(&out.join(s.name()))?;
        certs.push(c);
        b.inc(1);
    }
    b.finish();
    // 3b. the paper's identification claim made true (REMUS and its own scenarios only)
    let made_true = if scenarios.is_empty() && the_model.name() == "remus" {
        let b = bar(
            quiet,
            1,
            "identifiable parameterisation and excitation design",
        );
        let m = made_true::run(out)?;
        b.inc(1);
        b.finish();
        Some(m)
    } else {
        None
    };
    // 4. report
    let b = bar(quiet, 1, "report and figures");
    let printed_r = printed_rotation_error();
    let error_equations = claims::error_equations(&runs[0].summary.scenario)
        .context("evaluating the error equations (31)")?;
    let mut claims = claims::claims(&claims::Evidence {
        check: &check,
        runs: &runs,
        certs: &certs,
        printed_rotation_error: printed_r,
        error_equations,
    });
    if let Some(m) = &made_true {
        let paper_lambda2 = runs
            .iter()
            .zip(&certs)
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
        model_file,
        the_model.sha256(),
        if the_model.compiled() { "compiled" } else { "interpreted" },
        names.join(", ")
    ));
    summary_section(&mut doc, &claims);
    checks_section(&mut doc, &check);
    identifiability_section(&mut doc, &the_model, &check, &runs);
    for (run, cert) in runs.iter().zip(&certs) {
        scenario_section(&mut doc, out, run, cert)?;
    }
    if let Some(m) = &made_true {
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
    b.inc(1);
    b.finish();
    let report = out.join("report.md").display().to_string();
    let summary = ReproduceSummary {
        tool_version: env!("CARGO_PKG_VERSION"),
        model: the_model.name().to_string(),
        model_sha256: the_model.sha256().to_string(),
        claims,
        report: report.clone(),
        wall_time_seconds: start.elapsed().as_secs_f64(),
    };
    let text = json_text(&summary)?;
    sim::output::write_atomic(&out.join("summary.json"), text.as_bytes())?;
    if json {
        print!("{text}");
    } else if !quiet {
        println!();
        print!("{}", verdict_table(&summary.claims));
        println!(
            "\nreport: {report} (and report.html) in {:.2} s",
            summary.wall_time_seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn json_text<T: Serialize>(value: &T) -> Result<String> {
    Ok(sim::finite_json::to_string_pretty(value).map_err(anyhow::Error::msg)? + "\n")
}

/// Width of the terminal summary: every line fits in it.
const TERMINAL_COLUMNS: usize = 100;

/// The terminal table, at most [`TERMINAL_COLUMNS`] wide: the verdict's head ("reproduced",
/// "not reproduced", … — the text before its first `:` or ` (`) in a column as wide as the
/// widest head, the claim beside it, and the rest of the verdict under the claim; long
/// text wraps at word boundaries and nothing is cut.
fn verdict_table(claims: &[Claim]) -> String {
    let split = |v: &str| -> (String, String) {
        let cut = [v.find(": "), v.find(" (")].into_iter().flatten().min();
        match cut {
            Some(k) => (
                v[..k].to_string(),
                v[k..].trim_start_matches(':').trim().to_string(),
            ),
            None => (v.to_string(), String::new()),
        }
    };
    let parts: Vec<(String, String)> = claims.iter().map(|c| split(&c.verdict)).collect();
    let width = parts
        .iter()
        .map(|(h, _)| h.chars().count())
        .max()
        .unwrap_or(0)
        .min(TERMINAL_COLUMNS / 3);
    let text_width = TERMINAL_COLUMNS - width - 2;
    let mut out = String::new();
    for (c, (head, detail)) in claims.iter().zip(&parts) {
        let mut lines = wrap(&c.claim, text_width);
        if !detail.is_empty() {
            let detail = if detail.starts_with('(') {
                detail.clone()
            } else {
                format!("({detail})")
            };
            lines.extend(wrap(&detail, text_width));
        }
        let heads = wrap(head, width);
        for k in 0..lines.len().max(heads.len()) {
            let h = heads.get(k).map_or("", String::as_str);
            let l = lines.get(k).map_or("", String::as_str);
            let pad = width - h.chars().count();
            out.push_str(format!("{h}{}  {l}", " ".repeat(pad)).trim_end());
            out.push('\n');
        }
    }
    out
}

/// `text` in lines of at most `width` characters, broken at spaces (a word longer than
/// `width` stays whole on its own line).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let n = line.chars().count();
        if n > 0 && n + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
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

fn checks_section(doc: &mut Doc, check: &verify::check::CheckReport) {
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
    check: &verify::check::CheckReport,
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
    cert: &verify::certify::Certificate,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_table_never_cuts_a_verdict_and_fits_the_terminal() {
        let claim = |claim: &str, verdict: &str| Claim {
            claim: claim.into(),
            source: String::new(),
            measured: String::new(),
            verdict: verdict.into(),
            explanation: String::new(),
        };
        let long = "reproduced (the paper's bound holds and is conservative)";
        let wordy = "the paper's identification claim, that every parameter converges to its true value under the adaptive law, on the model as given";
        let t = verdict_table(&[
            claim("c1", "reproduced"),
            claim("c2", long),
            claim(wordy, "not reproduced: semi-contraction only"),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert!(
            lines.iter().all(|l| l.chars().count() <= TERMINAL_COLUMNS),
            "{t}"
        );
        // every word of every verdict and claim is there
        let words: Vec<&str> = t.split_whitespace().collect();
        for w in long.split_whitespace().chain(wordy.split_whitespace()) {
            let w = w.trim_matches(|c| c == '(' || c == ')');
            assert!(words.iter().any(|x| x.contains(w)), "{w} missing from\n{t}");
        }
        // the claims start in one column
        let col = |l: &str, c: &str| l.find(c).map(|k| l[..k].chars().count());
        assert_eq!(col(lines[0], "c1"), col(lines[1], "c2"));
        assert_eq!(col(lines[0], "c1"), col(lines[3], "the paper's"));
        assert!(
            lines[2].trim_start().starts_with("(the paper's bound"),
            "{t}"
        );
        assert!(t.contains("(semi-contraction only)"), "{t}");
    }
}
