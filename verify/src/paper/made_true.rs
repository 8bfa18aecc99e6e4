//! "What it takes to make the paper's claims true": the paper's adaptive scenario with
//! the identifiable parameterisation and a designed excitation (`auv excite`), run from
//! the scenario file the design writes, certified, and compared with the paper's run.

use std::path::Path;

use super::Result;
use crate::During;
use sim::output::human;

use super::claims::Claim;
use super::doc::Doc;

/// The designed run and its evidence.
pub struct MadeTrue {
    /// The design and its re-measurement.
    pub design: crate::excite::ExciteReport,
    /// The designed scenario's run (loaded from the written scenario file).
    pub run: sim::RunOutput,
    /// Its λ2 certificate.
    pub cert: crate::certify::Certificate,
}

/// Design for `paper-adaptive`, write `out/excite/`, run and certify the written scenario.
pub fn run(out: &Path) -> Result<MadeTrue> {
    let base = sim::Scenario::load("paper-adaptive")?;
    let design = crate::excite::design(&base, &crate::excite::ExciteOptions::default())
        .during(|| "designing the excitation".into())?;
    let dir = out.join("excite");
    sim::output::write_atomic(&dir.join("scenario.toml"), design.scenario_toml.as_bytes())?;
    sim::output::write_atomic(&dir.join("excite.md"), design.markdown().as_bytes())?;
    let json = sim::finite_json::to_string_pretty(&design).map_err(crate::VerifyError::Io)?;
    sim::output::write_atomic(&dir.join("excite.json"), json.as_bytes())?;
    // the claim rests on the file a user would run, not on the in-memory scenario
    let file = dir.join("scenario.toml");
    let s = sim::Scenario::load(&file.display().to_string())?;
    let run = sim::simulate(&s).during(|| format!("simulating `{}`", s.name()))?;
    run.write(&out.join(s.name()))?;
    let cert = crate::certify::certify(&s, Some(&run))?;
    cert.write(&out.join(s.name()))?;
    Ok(MadeTrue { design, run, cert })
}

fn within_1pct(a: &sim::run::AdaptiveSummary) -> (usize, usize) {
    let n = a
        .parameters
        .iter()
        .filter(|p| p.final_error <= 0.01)
        .count();
    (n, a.parameters.len())
}

/// The claims-table row: Theorem 4.2(1) as printed, and after the fix.
pub fn claim(m: &MadeTrue, paper_lambda2: f64) -> Claim {
    let a = m.run.summary.adaptive.as_ref().expect("adaptive run");
    let (n, total) = within_1pct(a);
    let rate = m.cert.certified_rate;
    let holds = n == total && rate > 0.0 && a.lambda_min_z_after_settle > 0.0;
    let verdict = match (paper_lambda2 > 0.0, holds) {
        (false, true) => format!(
            "not reproduced as printed; holds after reparameterisation and designed excitation (λ2 = {rate:.4e} certified on the region, assuming the measured Z(t) ⪰ λ_z I; the run's coverage is not proved)"
        ),
        (false, false) => {
            "not reproduced as printed, nor after reparameterisation and designed excitation".into()
        }
        (true, _) => "reproduced".into(),
    };
    Claim {
        claim: "Theorem 4.2(1): θ̂ → Θ exponentially, the adaptive loop contracting at λ2 > 0"
            .into(),
        source: "Theorem 4.2, eqs (42)-(50)".into(),
        measured: format!(
            "as printed: λ2 certified {}; identifiable parameterisation ({}) with the designed excitation: {n} of {total} parameters within 1 % at t = {} s, λ_z = {:.3e} (unexcited {:.3e}), λ2 certified {rate:.4e} ({})",
            human(paper_lambda2),
            m.design.combinations.join("; "),
            human(m.run.summary.scenario.duration()),
            a.lambda_min_z_after_settle,
            m.design.lambda_z_before,
            m.cert.scope,
        ),
        verdict,
        explanation: "made-true".into(),
    }
}

/// Before/after figure: λ_min(Z(t)), the relative errors of the roll parameters, and the
/// desired roll and pitch with and without the designed excitation.
fn figure(doc: &mut Doc, out: &Path, m: &MadeTrue) -> Result<()> {
    use plot::{COLORS, Panel, Series};
    let Some(before) = &m.design.unexcited else {
        return Ok(());
    };
    let after = &m.run;
    let col = |r: &sim::RunOutput, c: &str| r.column(c).unwrap_or_default();
    let line =
        |r: &sim::RunOutput, c: &str, f: &dyn Fn(f64) -> f64, name: &str, k: usize, dashed| {
            let (t, y) = (col(r, "t"), col(r, c));
            Series {
                name: name.to_string(),
                points: t.iter().zip(&y).map(|(t, y)| (*t, f(*y))).collect(),
                color: COLORS[k],
                dashed,
                markers: false,
            }
        };
    let id = |y: f64| y;
    let panel = |title: &str, y: &str, series: Vec<Series>, log_y: bool| Panel {
        title: title.into(),
        x_label: "t [s]".into(),
        y_label: y.into(),
        series,
        log_y,
        x_range: None,
        equal_aspect: false,
    };
    let mut errors = Vec::new();
    for (k, name) in ["m44", "d44"].iter().enumerate() {
        let truth = after
            .summary
            .adaptive
            .as_ref()
            .and_then(|a| a.parameters.iter().find(|p| p.name == *name))
            .map_or(1.0, |p| p.true_value);
        let rel = move |y: f64| ((y - truth) / truth).abs().max(1e-12);
        let c = format!("hat_{name}");
        errors.push(line(
            before,
            &c,
            &rel,
            &format!("{name}, unexcited"),
            k,
            true,
        ));
        errors.push(line(
            after,
            &c,
            &rel,
            &format!("{name}, designed"),
            k,
            false,
        ));
    }
    let panels = [
        panel(
            "λ_min(Z(t)) on the identifiable parameterisation",
            "λ_min(Z)",
            vec![
                line(
                    before,
                    "lambda_min_z",
                    &|y: f64| y.max(1e-16),
                    "unexcited",
                    0,
                    true,
                ),
                line(
                    after,
                    "lambda_min_z",
                    &|y: f64| y.max(1e-16),
                    "designed",
                    1,
                    false,
                ),
            ],
            true,
        ),
        panel(
            "relative error of the roll estimates",
            "|θ̂ − θ| / |θ|",
            errors,
            true,
        ),
        panel(
            "desired roll and pitch",
            "rad",
            vec![
                line(before, "phi_d", &id, "φ_d, unexcited", 0, true),
                line(after, "phi_d", &id, "φ_d, designed", 0, false),
                line(after, "theta_d", &id, "θ_d, designed", 1, false),
            ],
            false,
        ),
    ];
    let svg = plot::figure(
        "identifiable parameterisation: unexcited against the designed excitation",
        &panels,
        3,
        400.0,
        300.0,
    );
    doc.figure(
        out,
        "made-true.svg",
        &svg,
        "λ_min(Z), the roll estimates' errors and the designed reference, before and after the excitation design",
    )
}

/// The report section.
pub fn section(doc: &mut Doc, out: &Path, m: &MadeTrue) -> Result<()> {
    let d = &m.design;
    let a = m.run.summary.adaptive.as_ref().expect("adaptive run");
    doc.h(
        2,
        "What it takes to make the paper's claims true",
        "made-true",
    );
    doc.p(&format!(
        "Two changes, both computed by this run. (1) The identifiable parameterisation: the regressor columns of {} are merged into one ({}), so every column is independent and Z can be non-singular; the gains are mapped so that the closed loop is the same one. (2) A designed excitation (`auv excite`, written to `excite/scenario.toml` and `excite/excite.md`): {} candidate sinusoids on the desired trajectory, {} within the bounds, weighted by an E-optimal Clarabel SDP (status {}, verified λ_min of the scaled design {}). The run below is loaded from the written scenario file; its certificate is in `{}/`.",
        d.combinations
            .iter()
            .map(|c| c.split(" = ").nth(1).unwrap_or(c).replace(" + ", " and "))
            .collect::<Vec<_>>()
            .join(", "),
        d.combinations.join("; "),
        d.candidates.len(),
        d.candidates.iter().filter(|c| c.admissible).count(),
        d.design.status,
        d.design_lambda_verified
            .map_or("not proved".into(), |v| format!("{v:.4e}")),
        m.run.summary.scenario.name(),
    ));
    let (n, total) = within_1pct(a);
    let nb = d
        .parameters
        .iter()
        .filter(|p| p.error_before <= 0.01)
        .count();
    let mut rows = vec![
        vec![
            "λ_min(Z(T))".to_string(),
            format!("{:.4e}", d.lambda_min_z_before),
            format!("{:.4e}", a.lambda_min_z_final),
        ],
        vec![
            "λ_z (smallest λ_min(Z(t)) on the window)".into(),
            format!("{:.4e}", d.lambda_z_before),
            format!("{:.4e}", a.lambda_min_z_after_settle),
        ],
        vec![
            "parameters within 1 % at the end".into(),
            format!("{nb} of {total}"),
            format!("{n} of {total}"),
        ],
        vec![
            "λ2 certified on the region (assuming Z(t) ⪰ λ_z I on the window)".into(),
            "—".into(),
            format!("{:.4e}", m.cert.certified_rate),
        ],
    ];
    for name in ["m44", "d44", "d55", "d66"] {
        if let Some(p) = d.parameters.iter().find(|p| p.name == name) {
            let after = a
                .parameters
                .iter()
                .find(|q| q.name == name)
                .map_or(f64::NAN, |q| q.final_error);
            rows.push(vec![
                format!("final error of {name}"),
                format!("{:.2e}", p.error_before),
                format!("{after:.2e}"),
            ]);
        }
    }
    doc.table(
        &[
            "quantity",
            "identifiable, unexcited",
            "identifiable, designed excitation",
        ],
        &rows,
        None,
    );
    figure(doc, out, m)
}
