//! `auv reproduce`: model checks, both paper scenarios, certificates, figures, and the
//! report a reviewer reads (`report.md` with linked SVG, `report.html` self-contained).

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::plot::{COLORS, Panel, Series, figure};

/// One row of the verdict table.
#[derive(Serialize, Clone)]
pub struct Claim {
    /// The paper's claim.
    pub claim: String,
    /// Where in the paper.
    pub source: String,
    /// What this run measured.
    pub measured: String,
    /// reproduced / not reproduced / reproduced only under a reading.
    pub verdict: String,
    /// Anchor of the explanation.
    pub explanation: String,
}

/// The terminal/JSON summary.
#[derive(Serialize)]
pub struct ReproduceSummary {
    /// Tool version.
    pub tool_version: &'static str,
    /// Claims and verdicts.
    pub claims: Vec<Claim>,
    /// Report path.
    pub report: String,
    /// Wall time (timing field).
    pub wall_time_seconds: f64,
}

/// Markdown and HTML written side by side from the same calls.
struct Doc {
    md: String,
    html: String,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

impl Doc {
    fn new(title: &str) -> Doc {
        Doc {
            md: format!("# {title}\n\n"),
            html: format!(
                "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/><title>{}</title><style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;line-height:1.45}}table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:4px 8px;vertical-align:top}}th{{background:#eee}}.v-reproduced{{background:#e3f6e3}}.v-not{{background:#fbe3e3}}.v-reading{{background:#fff5d6}}code{{background:#f3f3f3}}</style></head><body>\n<h1>{}</h1>\n",
                esc(title),
                esc(title)
            ),
        }
    }
    fn h(&mut self, level: usize, text: &str, anchor: &str) {
        self.md
            .push_str(&format!("{} {text}\n\n", "#".repeat(level)));
        self.html.push_str(&format!(
            "<h{level} id=\"{anchor}\">{}</h{level}>\n",
            esc(text)
        ));
    }
    fn p(&mut self, text: &str) {
        self.md.push_str(text);
        self.md.push_str("\n\n");
        self.html.push_str(&format!("<p>{}</p>\n", esc(text)));
    }
    fn list(&mut self, items: &[String]) {
        self.html.push_str("<ul>\n");
        for i in items {
            self.md.push_str(&format!("- {i}\n"));
            self.html.push_str(&format!("<li>{}</li>\n", esc(i)));
        }
        self.md.push('\n');
        self.html.push_str("</ul>\n");
    }
    fn table(&mut self, head: &[&str], rows: &[Vec<String>], verdict_col: Option<usize>) {
        self.md.push_str(&format!(
            "| {} |\n|{}\n",
            head.join(" | "),
            "---|".repeat(head.len())
        ));
        self.html.push_str("<table><tr>");
        for h in head {
            self.html.push_str(&format!("<th>{}</th>", esc(h)));
        }
        self.html.push_str("</tr>\n");
        for r in rows {
            self.md.push_str(&format!(
                "| {} |\n",
                r.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | ")
            ));
            self.html.push_str("<tr>");
            for (k, c) in r.iter().enumerate() {
                let class = match verdict_col {
                    Some(v) if v == k && c.starts_with("reproduced only") => " class=\"v-reading\"",
                    Some(v) if v == k && c.starts_with("reproduced") => " class=\"v-reproduced\"",
                    Some(v) if v == k && c.starts_with("not") => " class=\"v-not\"",
                    _ => "",
                };
                self.html.push_str(&format!("<td{class}>{}</td>", esc(c)));
            }
            self.html.push_str("</tr>\n");
        }
        self.md.push('\n');
        self.html.push_str("</table>\n");
    }
    fn figure(&mut self, out: &Path, file: &str, svg: &str, caption: &str) -> Result<()> {
        sim::output::write_atomic(&out.join("figures").join(file), svg.as_bytes())?;
        self.md
            .push_str(&format!("![{caption}](figures/{file})\n\n*{caption}*\n\n"));
        self.html.push_str(&format!(
            "<figure>{svg}<figcaption>{}</figcaption></figure>\n",
            esc(caption)
        ));
        Ok(())
    }
    fn raw_md(&mut self, md: &str) {
        self.md.push_str(md);
        self.md.push('\n');
        self.html.push_str(&format!("<pre>{}</pre>\n", esc(md)));
    }
}

fn series(t: &[f64], y: &[f64], name: &str, color: &'static str, dashed: bool) -> Series {
    Series {
        name: name.into(),
        points: t.iter().copied().zip(y.iter().copied()).collect(),
        color,
        dashed,
    }
}

fn panel(title: &str, x: &str, y: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        series,
        log_y: false,
        x_range: None,
        equal_aspect: false,
    }
}

fn col(run: &sim::RunOutput, name: &str) -> Vec<f64> {
    run.column(name).unwrap_or_default()
}

fn scenario_figures(
    doc: &mut Doc,
    out: &Path,
    run: &sim::RunOutput,
    cert: Option<&verify::certify::Certificate>,
) -> Result<()> {
    let s = &run.summary.scenario;
    let name = &s.name();
    let t = col(run, "t");
    let axes = sim::run::AXES;
    // 3-D trajectory (isometric projection) and top view.
    let (x, y, z) = (col(run, "x"), col(run, "y"), col(run, "z"));
    let (xd, yd, zd) = (col(run, "x_d"), col(run, "y_d"), col(run, "z_d"));
    let (c30, s30) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let iso = |x: &[f64], y: &[f64], z: &[f64]| -> Vec<(f64, f64)> {
        (0..x.len())
            .map(|k| ((x[k] - y[k]) * c30, (x[k] + y[k]) * s30 - z[k]))
            .collect()
    };
    let mut p3 = panel(
        "isometric view: x right-back, y left-back, −z up",
        "(x − y)·cos 30° [m]",
        "(x + y)·sin 30° − z [m]",
        vec![
            Series {
                name: "actual".into(),
                points: iso(&x, &y, &z),
                color: COLORS[0],
                dashed: false,
            },
            Series {
                name: "desired".into(),
                points: iso(&xd, &yd, &zd),
                color: COLORS[1],
                dashed: true,
            },
        ],
    );
    p3.equal_aspect = true;
    let mut top = panel(
        "top view",
        "x [m]",
        "y [m]",
        vec![
            series(&x, &y, "actual", COLORS[0], false),
            series(&xd, &yd, "desired", COLORS[1], true),
        ],
    );
    top.equal_aspect = true;
    let svg = figure(
        &format!("{name}: trajectory, actual against desired (cf. paper Figs 2 and 5)"),
        &[p3, top],
        2,
        480.0,
        420.0,
    );
    doc.figure(
        out,
        &format!("{name}-trajectory.svg"),
        &svg,
        &format!("{name}: 3-D trajectory (isometric projection) and top view"),
    )?;
    // errors
    let mut pos = Vec::new();
    let mut att = Vec::new();
    for (k, a) in axes.iter().enumerate() {
        let e: Vec<f64> = col(run, a)
            .iter()
            .zip(col(run, &format!("{a}_d")))
            .map(|(p, q)| p - q)
            .collect();
        let s = series(&t, &e, &format!("{a} − {a}_d"), COLORS[k], false);
        if k < 3 { pos.push(s) } else { att.push(s) }
    }
    let conv = &run.convergence;
    let tc: Vec<f64> = conv.iter().map(|c| c[0]).collect();
    let sn: Vec<f64> = conv.iter().map(|c| c[2]).collect();
    let mut zoom = panel(
        "|v − v_r|, first 2 s",
        "t [s]",
        "|v − v_r| [m/s, rad/s]",
        vec![series(&tc, &sn, "|v − v_r|", COLORS[0], false)],
    );
    zoom.x_range = Some((0.0, 2.0));
    let mut vlog = panel(
        "|v − v_r| (log scale)",
        "t [s]",
        "|v − v_r|",
        vec![series(&tc, &sn, "|v − v_r|", COLORS[0], false)],
    );
    vlog.log_y = true;
    let svg = figure(
        &format!("{name}: tracking errors (cf. paper Figs 3 and 6)"),
        &[
            panel("position error", "t [s]", "error [m]", pos),
            panel("attitude error", "t [s]", "error [rad]", att),
            vlog,
            zoom,
        ],
        2,
        480.0,
        300.0,
    );
    doc.figure(
        out,
        &format!("{name}-errors.svg"),
        &svg,
        &format!("{name}: position/attitude errors, velocity error and its first seconds"),
    )?;
    // control inputs
    let tau_series = |axes: std::ops::Range<usize>| -> Vec<Series> {
        axes.map(|k| {
            series(
                &t,
                &col(run, &format!("tau{}", k + 1)),
                &format!("τ{}", k + 1),
                COLORS[k],
                false,
            )
        })
        .collect()
    };
    let (forces, torques) = (tau_series(0..3), tau_series(3..6));
    let svg = figure(
        &format!("{name}: control inputs (cf. paper Figs 4 and 7)"),
        &[
            panel("forces (surge, sway, heave)", "t [s]", "force [N]", forces),
            panel(
                "torques (roll, pitch, yaw)",
                "t [s]",
                "torque [N m]",
                torques,
            ),
        ],
        2,
        480.0,
        300.0,
    );
    doc.figure(
        out,
        &format!("{name}-inputs.svg"),
        &svg,
        &format!("{name}: control forces and torques"),
    )?;
    // metric distance with certified/observed rates
    let d: Vec<f64> = conv.iter().map(|c| c[1]).collect();
    let mut dist = panel(
        "metric distance between (η, v) and (η_d, v_r)",
        "t [s]",
        "distance (metric M1)",
        vec![series(&tc, &d, "distance", COLORS[0], false)],
    );
    dist.log_y = true;
    if let Some(c) = cert {
        let d5 = tc
            .iter()
            .position(|x| *x >= 5.0)
            .map(|k| d[k])
            .unwrap_or(d[0]);
        if c.certified_rate > 0.0 {
            let line: Vec<(f64, f64)> = tc
                .iter()
                .filter(|x| **x >= 5.0)
                .map(|x| (*x, d5 * (-c.certified_rate * (x - 5.0)).exp()))
                .collect();
            dist.series.push(Series {
                name: format!("certified e^(−{:.4} t)", c.certified_rate),
                points: line,
                color: COLORS[1],
                dashed: true,
            });
        }
        if let Some(o) = &c.observed {
            let line: Vec<(f64, f64)> = tc
                .iter()
                .filter(|x| **x >= 5.0)
                .map(|x| (*x, d5 * (-o.endpoint_rate * (x - 5.0)).exp()))
                .collect();
            dist.series.push(Series {
                name: format!("observed e^(−{:.4} t)", o.endpoint_rate),
                points: line,
                color: COLORS[2],
                dashed: true,
            });
        }
    }
    let mut panels = vec![dist];
    if let Some(a) = &run.summary.adaptive {
        let lam = col(run, "lambda_min_z");
        let lam_abs: Vec<f64> = lam.iter().map(|l| l.abs().max(1e-30)).collect();
        let mut lp = panel(
            "|λ_min(Z(t))| (log scale)",
            "t [s]",
            "|λ_min(Z)|",
            vec![series(&t, &lam_abs, "|λ_min(Z)|", COLORS[3], false)],
        );
        lp.log_y = true;
        panels.push(lp);
        let svg = figure(
            &format!("{name}: convergence and excitation"),
            &panels,
            2,
            480.0,
            320.0,
        );
        doc.figure(out, &format!("{name}-convergence.svg"), &svg, &format!("{name}: metric distance with certified and observed rates; smallest eigenvalue of Z (λ_z = {:.3e} after the settling time)", a.lambda_min_z_after_settle))?;
        // parameter grid
        let theta = s.theta_true();
        let mut grid = Vec::new();
        for (j, p) in a.parameters.iter().enumerate() {
            let est = col(run, &format!("hat_{}", p.name));
            let truth = vec![theta[j]; t.len()];
            grid.push(panel(
                &format!("{} (final error {:.1e})", p.name, p.final_error),
                "t [s]",
                "",
                vec![
                    series(&t, &est, "", COLORS[0], false),
                    series(&t, &truth, "", COLORS[1], true),
                ],
            ));
        }
        let svg = figure(
            &format!(
                "{name}: the 22 estimates (blue) against their true values (red, dashed) (cf. paper Fig. 8)"
            ),
            &grid,
            4,
            300.0,
            200.0,
        );
        doc.figure(
            out,
            &format!("{name}-estimates.svg"),
            &svg,
            &format!("{name}: parameter estimates against true values"),
        )?;
    } else {
        let svg = figure(&format!("{name}: convergence"), &panels, 1, 640.0, 340.0);
        doc.figure(
            out,
            &format!("{name}-convergence.svg"),
            &svg,
            &format!("{name}: metric distance with certified and observed exponential rates"),
        )?;
    }
    Ok(())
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

/// Run the whole pipeline into `out`.
pub fn reproduce(
    out: &Path,
    scenarios: &[String],
    model: &Path,
    quiet: bool,
    json: bool,
) -> Result<ExitCode> {
    let start = Instant::now();
    let names: Vec<String> = if scenarios.is_empty() {
        vec!["paper-ideal".into(), "paper-adaptive".into()]
    } else {
        scenarios.to_vec()
    };
    // 1. model checks
    let b = bar(quiet || json, 1, "model checks and identifiability");
    let check = verify::check::check_model_file(model)
        .with_context(|| format!("checking {}", model.display()))?;
    sim::output::write_atomic(
        &out.join("check/check.json"),
        (serde_json::to_string_pretty(&check)? + "\n").as_bytes(),
    )?;
    sim::output::write_atomic(&out.join("check/check.txt"), check.to_text().as_bytes())?;
    b.inc(1);
    b.finish();
    // 2. simulations
    let b = bar(quiet || json, names.len() as u64, "closed-loop simulations");
    let mut runs = Vec::new();
    for n in &names {
        b.set_message(format!("simulating {n}"));
        let s = sim::Scenario::load(n)?;
        let run = sim::simulate(&s).with_context(|| format!("simulating `{}`", s.name()))?;
        run.write(&out.join(&s.name()))?;
        runs.push(run);
        b.inc(1);
    }
    b.finish();
    // 3. certificates
    let b = bar(
        quiet || json,
        runs.len() as u64,
        "contraction certificates (Clarabel)",
    );
    let mut certs = Vec::new();
    for run in &runs {
        let s = &run.summary.scenario;
        b.set_message(format!("certifying {}", s.name()));
        let c = verify::certify::certify(s, Some(run))?;
        c.write(&out.join(&s.name()))?;
        certs.push(c);
        b.inc(1);
    }
    b.finish();
    // 4. report
    let b = bar(quiet || json, 1, "report and figures");
    let mut claims = Vec::new();
    let printed_r = printed_rotation_error();
    for (run, cert) in runs.iter().zip(&certs) {
        let s = &run.summary.scenario;
        let tr = &run.summary.tracking;
        let pos = tr.max_abs_error_in_window[..3]
            .iter()
            .copied()
            .fold(0.0, f64::max);
        let att = tr.max_abs_error_in_window[3..]
            .iter()
            .copied()
            .fold(0.0, f64::max);
        let ok = pos < 1e-2 && att < 1e-3;
        claims.push(Claim {
            claim: format!("{}: the vehicle tracks the spiral, error ≈ 0 after about {} s", s.name(), s.settle_time()),
            source: if s.controller() == sim::ControllerKind::Ideal { "section 5.1, Figs 2-3" } else { "section 5.2, Figs 5-6" }.into(),
            measured: format!("max |position error| on [{}, {}] s = {pos:.2e} m, max |attitude error| = {att:.2e} rad", tr.window[0], tr.window[1]),
            verdict: if ok { "reproduced" } else { "not reproduced" }.into(),
            explanation: format!("#{}", s.name()),
        });
        if let Some(a) = &run.summary.adaptive {
            let n = a.parameters.len();
            let within5 = n - a.not_converged_5pct.len();
            let by30 = a
                .parameters
                .iter()
                .filter(|p| p.within_5pct_after.is_some_and(|t| t <= 30.0))
                .count();
            claims.push(Claim {
                claim: "all 22 estimates converge to their true values, most before 30 s, a few around 50 s".into(),
                source: "section 5.2, Fig. 8".into(),
                measured: format!(
                    "{} of {n} within 1 % and {within5} within 5 % at t = {} s ({by30} within 5 % by 30 s); not within 5 %: {}",
                    a.converged_1pct.len(),
                    s.duration(),
                    if a.not_converged_5pct.is_empty() { "none".into() } else { a.not_converged_5pct.join(", ") }
                ),
                verdict: if a.not_converged_5pct.is_empty() { "reproduced" } else { "not reproduced" }.into(),
                explanation: "#identifiability".into(),
            });
            claims.push(Claim {
                claim: "the regressor is sufficiently exciting (λ_z > 0), so θ̂ → Θ exponentially (Theorem 4.2 (1))".into(),
                source: "eqs (42)-(43), Theorem 4.2".into(),
                measured: format!("λ_min(Z(t)) for t ≥ {} s: {:.3e}; regressor rank {} of {}", s.settle_time(), a.lambda_min_z_after_settle, check.regressor_rank.0, check.regressor_rank.1),
                verdict: if verify::certify::decide_lambda_z(
                    a.lambda_min_z_after_settle,
                    a.final_z_eigenvalues.iter().fold(0.0f64, |m, e| m.max(e.abs())),
                    verify::certify::structural_null_pair().as_deref(),
                )
                .used
                    > 0.0
                {
                    "reproduced"
                } else {
                    "not reproduced"
                }
                .into(),
                explanation: "#identifiability".into(),
            });
        }
        claims.push(Claim {
            claim: format!(
                "contraction rate {} = {}",
                if cert.rate == "lambda1" { "λ1" } else { "λ2" },
                cert.paper_formula
            ),
            source: if cert.rate == "lambda1" {
                "eq (36), Theorem 4.1"
            } else {
                "eq (50), Theorem 4.2"
            }
            .into(),
            measured: format!(
                "paper's bound {:.4e}; certified {:.4e} ({}); observed {:.4e}",
                cert.paper_bound,
                cert.certified_rate,
                if cert.region.certified.is_some() {
                    "on the region"
                } else {
                    "on samples"
                },
                cert.observed.as_ref().map_or(f64::NAN, |o| o.endpoint_rate)
            ),
            verdict: if cert.certified_rate > 0.0 && cert.certified_rate >= cert.paper_bound {
                "reproduced (the paper's bound holds and is conservative)".into()
            } else if cert.certified_rate <= 0.0 {
                "not reproduced: semi-contraction only".into()
            } else {
                "not reproduced".into()
            },
            explanation: format!("#cert-{}", s.name()),
        });
    }
    let props_ok = check
        .properties
        .iter()
        .filter(|p| p.name.starts_with('M') || p.name.starts_with("C(") || p.name.starts_with("D("))
        .all(|p| p.passed);
    claims.push(Claim {
        claim: "Remark 3.1: M = Mᵀ > 0, C(v) skew-symmetric, D(v) ⪰ 0".into(),
        source: "Remark 3.1".into(),
        measured: check
            .properties
            .iter()
            .take(3)
            .map(|p| format!("{}: {}", p.name, if p.passed { "holds" } else { "FAILS" }))
            .collect::<Vec<_>>()
            .join("; "),
        verdict: if props_ok {
            "reproduced"
        } else {
            "not reproduced"
        }
        .into(),
        explanation: "#checks".into(),
    });
    claims.push(Claim {
        claim: "R(η₂) of eq (14) is the rotation from body to earth frame".into(),
        source: "eq (14)".into(),
        measured: format!("the printed matrix has max |RᵀR − I| = {printed_r:.3} over 50 attitudes; the standard ZYX matrix (docs/model.md) has {}", check.properties.iter().find(|p| p.name.starts_with("R orth")).map(|p| p.detail.clone()).unwrap_or_default()),
        verdict: "reproduced only under a reading of the text".into(),
        explanation: "#readings".into(),
    });
    claims.push(Claim {
        claim: "controller (28)-(30)".into(),
        source: "eqs (28)-(31)".into(),
        measured: "as printed, (28) omits −Jᵀe − K_D(v − v_r) and (29)-(30) are garbled; the reading of docs/model.md (v_r = J⁻¹(η̇_d − K_p e), consistent with (31) and (37)) is what is simulated".into(),
        verdict: "reproduced only under a reading of the text".into(),
        explanation: "#readings".into(),
    });

    let mut doc = Doc::new(
        "Reproduction of “Adaptive trajectory tracking control and parameter identification for AUVs based on contraction theory”",
    );
    doc.p(&format!(
        "Generated by auv {} (`auv reproduce`). Every number below comes from this run; the model is `{}`, scenarios: {}. Timing fields aside, the output is deterministic.",
        env!("CARGO_PKG_VERSION"),
        model.display(),
        names.join(", ")
    ));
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

    doc.h(2, "Model checks", "checks");
    let prow: Vec<Vec<String>> = check
        .properties
        .iter()
        .map(|p| {
            vec![
                p.name.clone(),
                p.used_by.clone(),
                if p.passed {
                    "holds".into()
                } else {
                    "FAILS".into()
                },
                p.detail.clone(),
            ]
        })
        .collect();
    doc.table(&["property", "used by", "result", "detail"], &prow, None);

    doc.h(2, "Identifiability", "identifiability");
    doc.p(&format!(
        "The plant regressor stacked over {} random states has rank {} of {}. Any direction in its null space is invisible to every trajectory, so Z(t) = ∫ Φ_fᵀΦ_f is singular along it for all t and λ_z = 0: the sufficient-excitation condition (42) cannot hold, whatever the trajectory or the gains.",
        check.samples, check.regressor_rank.0, check.regressor_rank.1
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
    doc.list(&items);
    doc.p("Physically: −(W − B) (net buoyancy) and Θ_c3 (the vertical current force in the earth frame) both enter as a constant vertical earth-frame force rotated into the body frame, Rᵀe_z; only their sum is identifiable. In paper-adaptive both true values are 8 and both estimates start at 0, so by symmetry each converges to half the sum — they look identified only because of that coincidence.");

    for (run, cert) in runs.iter().zip(&certs) {
        let s = &run.summary.scenario;
        doc.h(2, &format!("Scenario {}", s.name()), &s.name());
        doc.p(&format!(
            "{}. Integrator {:?}; {} steps accepted, {} rejected, {} right-hand-side and {} Jacobian evaluations; simulated {} s in {:.3} s of wall time (timing). Files: {n}/timeseries.csv, {n}/summary.json, {n}/certificate.md.",
            s.description(),
            s.integrator(),
            run.summary.stats.steps_accepted,
            run.summary.stats.steps_rejected,
            run.summary.stats.rhs_evaluations,
            run.summary.stats.jacobian_evaluations,
            s.duration(),
            run.summary.wall_time_seconds,
            n = s.name()
        ));
        let tr = &run.summary.tracking;
        let mrows: Vec<Vec<String>> = sim::run::AXES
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
                &format!("max |η − η_d| on [{}, {}] s", tr.window[0], tr.window[1]),
                "peak |τ|",
            ],
            &mrows,
            None,
        );
        doc.p(&format!(
            "RMS position error: {:.4e} m over the run, {:.4e} m on the window.",
            tr.rms_position_error, tr.rms_position_error_in_window
        ));
        if let Some(a) = &run.summary.adaptive {
            let prow: Vec<Vec<String>> = a
                .parameters
                .iter()
                .map(|p| {
                    vec![
                        p.name.clone(),
                        format!("{}", p.true_value),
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
                &prow,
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
            doc.p("Least-excited directions of the final memory Z (why the estimates that do not converge do not):");
            doc.list(&weak);
            doc.p(&format!(
                "Pipeline identity Φ_f Θ = τ_f along the whole run: max |Φ_f Θ − τ_f| = {:.3e} against max |τ_f| = {:.3e} — at the level of the integration error, which checks plant, regressor, filters and controller together.",
                a.max_filter_identity_residual, a.max_abs_tau_f
            ));
        }
        scenario_figures(&mut doc, out, run, Some(cert))?;
        doc.h(
            3,
            &format!("Certificate ({})", s.name()),
            &format!("cert-{}", s.name()),
        );
        doc.raw_md(&cert.to_markdown());
    }
    doc.h(2, "Readings of the printed text", "readings");
    doc.list(&[
        format!("eq (14): the printed R is not orthogonal (max |RᵀR − I| = {printed_r:.3}); the standard ZYX rotation is used, and `auv check` rejects a non-orthogonal R."),
        "eqs (28)-(30): v_r = J⁻¹(η̇_d − K_p e), v̇_r = J⁻¹(η̈_r − J̇ v_r) with η̈_r = η̈_d − K_p(J v − η̇_d), τ = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀe − K_D(v − v_r) (consistent with eqs 31 and 37).".into(),
        "eq (40): the printed β ODE equals β = Z(θ̂ − Θ) only when Γ commutes with Z; the simulator uses the exact β = Zθ̂ − q with q̇ = (Φ_fᵀτ_f − q)/ε_m.".into(),
        "eq (52): ψ_d = atan(y_d/x_d) jumps by π at t = 10π s; the continuous branch ψ_d = 0.05 t is used.".into(),
    ]);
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
        claims: claims.clone(),
        report: report.clone(),
        wall_time_seconds: start.elapsed().as_secs_f64(),
    };
    sim::output::write_atomic(
        &out.join("summary.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if !quiet {
        println!();
        for c in &claims {
            println!(
                "{:<34} {}",
                c.verdict.chars().take(34).collect::<String>(),
                c.claim
            );
        }
        println!(
            "\nreport: {report} (and report.html) in {:.2} s",
            summary.wall_time_seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}
