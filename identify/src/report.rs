//! What `auv identify` writes: `identify.json`, `identify.md` with its figures
//! (`forces.svg`: logged against predicted filtered forces; `intervals.svg`: each
//! estimate and its 95 % interval relative to the nominal value), and the identified
//! model file (the model file with the estimates in `[parameters]`).

use std::fmt::Write;
use std::path::Path;

use plot::{COLORS, Panel, Series, figure};
use serde::Serialize;
use sim::model::Model;
use sim::output::{fmt_f64, human, write_atomic};

use crate::estimate::{AxisResiduals, Direction, Estimate, Fit};
use crate::log::{ForceSource, Log};
use crate::validate::Validation;
use crate::{ForceHold, IdentifyError, Options};

/// One parameter of `identify.json`.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterRow {
    /// Name (the model's `[identified]` name, or a merged combination's).
    pub name: String,
    /// Estimate (the nominal value when not identifiable).
    pub estimate: f64,
    /// Standard error (null when not identifiable).
    pub std_error: Option<f64>,
    /// 95 % interval (null when not identifiable).
    pub ci95: Option<[f64; 2]>,
    /// The model file's value.
    pub nominal: f64,
    /// Whether the log determines it.
    pub identifiable: bool,
    /// For a merged parameter: what it is in the file's parameters.
    pub combination: Option<String>,
}

/// The log as used.
#[derive(Clone, Debug, Serialize)]
pub struct LogSummary {
    /// File.
    pub file: String,
    /// Rows in the file.
    pub rows_in_file: usize,
    /// Rows used (in segments).
    pub rows_used: usize,
    /// Contiguous segments.
    pub segments: usize,
    /// Seconds covered by the segments.
    pub duration: f64,
    /// Median sampling interval [s].
    pub median_interval: f64,
    /// Where the force came from.
    pub force_source: ForceSource,
}

/// The model identified.
#[derive(Clone, Debug, Serialize)]
pub struct ModelSummary {
    /// Name.
    pub name: String,
    /// File.
    pub file: String,
    /// SHA-256 of the file.
    pub sha256: String,
    /// `identifiable` or `full`.
    pub parameterisation: &'static str,
    /// Merged parameters of the identifiable parameterisation.
    pub combinations: Vec<String>,
}

/// How the estimate was computed.
#[derive(Clone, Debug, Serialize)]
pub struct MethodSummary {
    /// The filter.
    pub filter: String,
    /// `λ_f` [1/s].
    pub lambda_f: f64,
    /// Force between samples.
    pub force_hold: ForceHold,
    /// Loss and scale.
    pub loss: String,
    /// Covariance estimator.
    pub covariance: String,
    /// Iterations, bandwidth, degrees of freedom.
    pub fit: Fit,
}

/// Everything `identify.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Identification {
    /// Tool version.
    pub tool_version: &'static str,
    /// The log.
    pub log: LogSummary,
    /// The model.
    pub model: ModelSummary,
    /// The method.
    pub method: MethodSummary,
    /// Per parameter.
    pub parameters: Vec<ParameterRow>,
    /// Condition number of the scaled information matrix on the identifiable subspace.
    pub condition_number: f64,
    /// Its eigenvalues, ascending.
    pub information_eigenvalues: Vec<f64>,
    /// Directions the log does not determine, by name.
    pub unidentifiable: Vec<Direction>,
    /// Residual diagnostics per axis.
    pub residuals: Vec<AxisResiduals>,
    /// Warnings from reading and fitting, in words.
    pub warnings: Vec<String>,
    /// Validation on a second log.
    pub validation: Option<Validation>,
    /// The identified model file written next to this report.
    pub model_file: String,
    /// Wall-clock seconds of the identification (timing field; differs between runs).
    pub wall_time_seconds: f64,
}

impl Identification {
    /// The report of `estimate` for `log` and the working `model`.
    pub fn new(
        log: &Log,
        model: &Model,
        options: &Options,
        estimate: &Estimate,
        validation: Option<Validation>,
    ) -> Identification {
        let l = model.layout();
        let combos = l
            .reduction
            .as_ref()
            .map(|r| r.combinations.clone())
            .unwrap_or_default();
        let parameters = (0..estimate.names.len())
            .map(|j| {
                let name = estimate.names[j].clone();
                ParameterRow {
                    combination: combos
                        .iter()
                        .find(|c| c.starts_with(&format!("{name} = ")))
                        .cloned(),
                    name,
                    estimate: estimate.theta[j],
                    std_error: estimate.std_error[j],
                    ci95: estimate.ci95[j],
                    nominal: estimate.nominal[j],
                    identifiable: estimate.identifiable[j],
                }
            })
            .collect();
        let mut warnings = log.warnings.clone();
        warnings.extend(estimate.warnings.iter().cloned());
        Identification {
            tool_version: env!("CARGO_PKG_VERSION"),
            log: LogSummary {
                file: log.path.clone(),
                rows_in_file: log.rows_in_file,
                rows_used: log.rows_used(),
                segments: log.segments.len(),
                duration: log.duration(),
                median_interval: log.median_interval(),
                force_source: log.force_source.clone(),
            },
            model: ModelSummary {
                name: model.name().to_string(),
                file: l.file.clone(),
                sha256: model.sha256().to_string(),
                parameterisation: if l.reduction.is_some() {
                    "identifiable"
                } else {
                    "full"
                },
                combinations: combos,
            },
            method: MethodSummary {
                filter:
                    "f(s) = λ_f/(s + λ_f) on every regressor signal and on τ; f(s)[v̇] = λ_f (v − w)"
                        .into(),
                lambda_f: options.lambda_f,
                force_hold: options.force_hold,
                loss: format!(
                    "Huber (c = {}) per axis, scale 1.4826·median|r|, IRLS",
                    options.huber_c
                ),
                covariance:
                    "sandwich B⁺ΩB⁺, Ω by overlapping batch means (Bartlett HAC); Student t".into(),
                fit: estimate.fit.clone(),
            },
            parameters,
            condition_number: estimate.condition_number,
            information_eigenvalues: estimate.information_eigenvalues.clone(),
            unidentifiable: estimate.unidentifiable.clone(),
            residuals: estimate.residuals.clone(),
            warnings,
            validation,
            model_file: "model.toml".into(),
            wall_time_seconds: 0.0,
        }
    }

    /// `identify.json`.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
            + "\n"
    }

    /// `identify.md`.
    pub fn to_markdown(&self) -> String {
        let mut md = String::new();
        let _ = writeln!(
            md,
            "# Identification of `{}` from `{}`\n",
            self.model.name, self.log.file
        );
        let _ = writeln!(
            md,
            "{} of {} rows used in {} segment(s), {} s at a median interval of {} s; force from {}. Filter `λ_f = {}` 1/s, {}. {} Huber iterations ({}). Covariance: {}, bandwidth {} samples ({} s), {} degrees of freedom (t = {:.3}).\n",
            self.log.rows_used,
            self.log.rows_in_file,
            self.log.segments,
            human(self.log.duration),
            human(self.log.median_interval),
            match self.log.force_source {
                ForceSource::Tau => "`tau1..tau6`".to_string(),
                ForceSource::Thrusters { count } =>
                    format!("`u1..u{count}` through the allocation"),
            },
            human(self.method.lambda_f),
            self.method.loss,
            self.method.fit.iterations,
            if self.method.fit.converged {
                "converged"
            } else {
                "NOT converged"
            },
            self.method.covariance,
            self.method.fit.bandwidth_samples,
            human(self.method.fit.bandwidth_seconds),
            human(self.method.fit.degrees_of_freedom),
            self.method.fit.t_quantile,
        );
        self.parameter_table(&mut md);
        self.diagnostics(&mut md);
        md
    }

    fn parameter_table(&self, md: &mut String) {
        let _ = writeln!(
            md,
            "## Parameters\n\n| parameter | estimate | std. error | 95 % interval | nominal | estimate / nominal |\n|---|---|---|---|---|---|"
        );
        for p in &self.parameters {
            let ratio = if p.nominal != 0.0 {
                format!("{:.4}", p.estimate / p.nominal)
            } else {
                "—".into()
            };
            let (se, ci) = match (p.std_error, p.ci95) {
                (Some(s), Some([lo, hi])) => (human(s), format!("[{}, {}]", human(lo), human(hi))),
                _ => ("not identifiable".into(), "—".into()),
            };
            let name = match &p.combination {
                Some(c) => format!("`{}` ({c})", p.name),
                None => format!("`{}`", p.name),
            };
            let _ = writeln!(
                md,
                "| {name} | {} | {se} | {ci} | {} | {ratio} |",
                human(p.estimate),
                human(p.nominal)
            );
        }
        let _ = writeln!(
            md,
            "\nCondition number of the scaled information matrix on the identifiable subspace: {:.3e}.\n\n![parameters](intervals.svg)\n",
            self.condition_number
        );
        if self.unidentifiable.is_empty() {
            let _ = writeln!(
                md,
                "Every direction of the parameter space is determined by the log.\n"
            );
        } else {
            let _ = writeln!(
                md,
                "Unidentifiable directions (kept at the nominal values, not estimated):\n"
            );
            for d in &self.unidentifiable {
                let c: Vec<String> = d
                    .combination
                    .iter()
                    .map(|(n, w)| format!("{w:+.3}·`{n}`"))
                    .collect();
                let _ = writeln!(md, "- {} (information {:.3e})", c.join(" "), d.information);
            }
            md.push('\n');
        }
    }

    fn diagnostics(&self, md: &mut String) {
        let _ = writeln!(
            md,
            "## Residuals of the filtered equations\n\n| axis | RMS force | RMS residual | R² | scale σ | down-weighted | correlation time [s] | batch-sum autocorrelation |\n|---|---|---|---|---|---|---|---|"
        );
        for r in &self.residuals {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.6} | {} | {:.2} % | {} | {:.2} |",
                r.axis,
                human(r.rms_force),
                human(r.rms_residual),
                r.r2,
                human(r.scale),
                100.0 * r.downweighted_fraction,
                human(r.correlation_time),
                r.batch_autocorrelation
            );
        }
        let _ = writeln!(md, "\n![forces](forces.svg)\n");
        if let Some(v) = &self.validation {
            let _ = writeln!(
                md,
                "## Validation on `{}` ({} rows, {} s)\n\nOpen-loop replay with the logged force over windows of {} s, each from the logged state at its start; RMS errors over the replay and R² of the filtered equations.\n\n| parameters | status | RMS v error (u v w p q r) | RMS η error (x y z φ θ ψ) | filtered-force R² (X Y Z K M N) |\n|---|---|---|---|---|",
                v.log,
                v.rows,
                human(v.duration),
                human(v.horizon)
            );
            for p in &v.predictions {
                let list = |x: &[f64; 6], f: &dyn Fn(f64) -> String| {
                    x.iter().map(|v| f(*v)).collect::<Vec<_>>().join(", ")
                };
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} |",
                    p.parameters,
                    p.status,
                    list(&p.rms_nu_error, &|v| format!("{v:.3e}")),
                    list(&p.rms_eta_error, &|v| format!("{v:.3e}")),
                    list(&p.filtered_force_r2, &|v| format!("{v:.5}"))
                );
            }
            md.push('\n');
        }
        if !self.warnings.is_empty() {
            let _ = writeln!(md, "## Warnings\n");
            for w in &self.warnings {
                let _ = writeln!(md, "- {w}");
            }
            md.push('\n');
        }
    }
}

/// `forces.svg`: logged and predicted filtered forces per axis.
pub fn forces_figure(estimate: &Estimate) -> String {
    let panels: Vec<Panel> = (0..6)
        .map(|a| Panel {
            title: format!("axis {}", crate::estimate::AXES[a]),
            x_label: "t [s]".into(),
            y_label: if a < 3 {
                "τ_f [N]".into()
            } else {
                "τ_f [N m]".into()
            },
            series: vec![
                Series {
                    name: "logged τ_f".into(),
                    points: estimate.trace.iter().map(|(t, f, _)| (*t, f[a])).collect(),
                    color: COLORS[0],
                    dashed: false,
                    markers: false,
                },
                Series {
                    name: "Φ_f θ̂".into(),
                    points: estimate.trace.iter().map(|(t, _, p)| (*t, p[a])).collect(),
                    color: COLORS[1],
                    dashed: true,
                    markers: false,
                },
            ],
            log_y: false,
            x_range: None,
            equal_aspect: false,
        })
        .collect();
    figure(
        "Filtered forces: logged against the identified model",
        &panels,
        2,
        420.0,
        240.0,
    )
}

/// `intervals.svg`: estimate and 95 % interval over nominal, per identifiable parameter
/// with a nonzero nominal value.
pub fn intervals_figure(report: &Identification) -> String {
    let shown: Vec<&ParameterRow> = report
        .parameters
        .iter()
        .filter(|p| p.identifiable && p.nominal != 0.0)
        .collect();
    let at = |f: &dyn Fn(&ParameterRow) -> f64| -> Vec<(f64, f64)> {
        shown
            .iter()
            .enumerate()
            .map(|(i, p)| (i as f64 + 1.0, f(p)))
            .collect()
    };
    let panel = Panel {
        title: format!(
            "estimate / nominal with 95 % intervals ({} parameters, in table order)",
            shown.len()
        ),
        x_label: "parameter (table order)".into(),
        y_label: "value / nominal".into(),
        series: vec![
            Series {
                name: "estimate".into(),
                points: at(&|p| p.estimate / p.nominal),
                color: COLORS[0],
                dashed: false,
                markers: true,
            },
            Series {
                name: "95 % interval, low".into(),
                points: at(&|p| p.ci95.map_or(f64::NAN, |c| c[0]) / p.nominal),
                color: COLORS[1],
                dashed: false,
                markers: true,
            },
            Series {
                name: "95 % interval, high".into(),
                points: at(&|p| p.ci95.map_or(f64::NAN, |c| c[1]) / p.nominal),
                color: COLORS[2],
                dashed: false,
                markers: true,
            },
        ],
        log_y: false,
        x_range: None,
        equal_aspect: false,
    };
    figure("Identified parameters", &[panel], 1, 840.0, 320.0)
}

/// The model file's parameters with the estimates: for a merged parameter the first
/// file parameter takes the combination and the others are 0 (the same plant).
fn file_values(model: &Model, estimate: &Estimate) -> Vec<(String, f64)> {
    let l = model.layout();
    match &l.reduction {
        None => (0..estimate.names.len())
            .filter(|&j| estimate.identifiable[j])
            .map(|j| (estimate.names[j].clone(), estimate.theta[j]))
            .collect(),
        Some(r) => {
            let n = r.full_names.len();
            let mut out = Vec::new();
            for (row, chunk) in r.map.chunks(n).enumerate() {
                if !estimate.identifiable[row] {
                    continue;
                }
                let mut first = true;
                for (k, &t) in chunk.iter().enumerate() {
                    if t != 0.0 {
                        out.push((
                            r.full_names[k].clone(),
                            if first { estimate.theta[row] } else { 0.0 },
                        ));
                        first = false;
                    }
                }
            }
            out
        }
    }
}

/// Split `line` into its `key = value` part and its comment.
fn split_comment(line: &str) -> (&str, &str) {
    let mut quoted = false;
    for (i, ch) in line.char_indices() {
        match ch {
            '"' => quoted = !quoted,
            '#' if !quoted => return (&line[..i], &line[i..]),
            _ => {}
        }
    }
    (line, "")
}

/// The identified model file: `model`'s text with each determined parameter's value
/// replaced in `[parameters]` and the name suffixed `_identified`; checked by parsing it
/// back and comparing its parameters with the estimates.
pub fn identified_model_file(
    model: &Model,
    estimate: &Estimate,
    log: &str,
) -> Result<String, IdentifyError> {
    let values = file_values(model, estimate);
    let mut remaining: Vec<&(String, f64)> = values.iter().collect();
    let mut out = format!(
        "# Identified by `auv identify` (version {}) from the log `{log}`; parameters the log\n# does not determine keep the values of `{}`.\n",
        env!("CARGO_PKG_VERSION"),
        model.layout().file
    );
    let mut section = String::new();
    for line in model.source_text().lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            section = trimmed.trim_matches(['[', ']']).trim().to_string();
        }
        let (body, comment) = split_comment(line);
        let key = body.split('=').next().unwrap_or("").trim();
        if section == "model" && key == "name" && body.contains('=') {
            let _ = writeln!(
                out,
                "name = \"{}_identified\"",
                model.name().trim_end_matches("_identifiable")
            );
            continue;
        }
        if section == "parameters"
            && body.contains('=')
            && let Some(pos) = remaining.iter().position(|(n, _)| n == key)
        {
            let (name, value) = remaining.remove(pos);
            let was = body.split_once('=').map(|(_, v)| v.trim()).unwrap_or("");
            let _ = writeln!(
                out,
                "{name} = {}  # identified (was {was}) {comment}",
                fmt_f64(*value)
            );
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    if let Some((name, _)) = remaining.first() {
        return Err(IdentifyError::ModelFile(format!(
            "parameter `{name}` is not on a line of its own in [parameters]"
        )));
    }
    check_model_file(model, estimate, &out)?;
    Ok(out)
}

/// Parse the written file back: every parameter the data determine must come out as
/// estimated.
fn check_model_file(model: &Model, estimate: &Estimate, text: &str) -> Result<(), IdentifyError> {
    let parsed = codegen::Model::from_str(text, "model.toml")
        .map_err(|e| IdentifyError::ModelFile(e.to_string()))?;
    let values = match &model.layout().reduction {
        Some(r) => r.reduce(&parsed.theta_values),
        None => parsed.theta_values.clone(),
    };
    for j in (0..estimate.names.len()).filter(|&j| estimate.identifiable[j]) {
        let (got, want) = (values[j], estimate.theta[j]);
        if (got - want).abs() > 1e-12 * want.abs().max(1e-300) {
            return Err(IdentifyError::ModelFile(format!(
                "the written file gives `{}` = {got}, the estimate is {want}",
                estimate.names[j]
            )));
        }
    }
    Ok(())
}

/// Write every output into `dir` (each file atomically).
pub fn write_outputs(
    dir: &Path,
    report: &Identification,
    estimate: &Estimate,
    model_file: &str,
) -> Result<(), IdentifyError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        IdentifyError::Write(sim::SimError::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })
    })?;
    let w = |name: &str, text: &str| {
        write_atomic(&dir.join(name), text.as_bytes()).map_err(IdentifyError::Write)
    };
    w("model.toml", model_file)?;
    w("forces.svg", &forces_figure(estimate))?;
    w("intervals.svg", &intervals_figure(report))?;
    w("identify.md", &report.to_markdown())?;
    w("identify.json", &report.to_json())
}
