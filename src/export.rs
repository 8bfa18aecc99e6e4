//! `auv export`: write a model's sampled controller as a standalone package (no_std
//! Rust crate or C99 source, f64 or f32), then close the loop through the exported code
//! against the continuous plant and report how it compares with the continuous-time
//! controller (`closed-loop.md` and `closed-loop.json` in the package). A scenario of an
//! actuated vehicle exports its controller file instead (docs/export.md, "Controller
//! files").

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use codegen::emit::{Dialect, Float};
use codegen::export::{ControllerKind, ExportDefaults, export_package};
use codegen::export_actuated::ControllerExport;
use sim::sampled::{sampled_gains, sampled_theta0};
use verify::export_check::ExportCheck;

/// What `auv export` was asked for.
pub struct ExportRequest {
    /// Model name or file.
    pub model: String,
    /// Ideal or adaptive.
    pub kind: ControllerKind,
    /// Rust or C.
    pub dialect: Dialect,
    /// f64 or f32.
    pub float: Float,
    /// Package folder.
    pub out: PathBuf,
    /// Scenario for the defaults and the check (default: the model's built-in one).
    pub scenario: Option<String>,
    /// Control period of the check [s].
    pub period: f64,
    /// Periods of the sweep for the largest period that still tracks.
    pub periods: Vec<f64>,
    /// Window RMS position error [m] below which a sampled run "tracks".
    pub track_bound: f64,
    /// Skip the closed-loop check.
    pub no_check: bool,
}

pub fn export(req: &ExportRequest) -> Result<ExitCode> {
    if let Some(scenario) = &req.scenario
        && sim::actuated::closed_loop::ActuatedScenario::is_actuated(scenario)
    {
        return export_controller_file(req, scenario);
    }
    let scenario_name = req.scenario.clone().unwrap_or_else(|| {
        let base = if req.model == "remus" {
            "paper".to_string()
        } else {
            req.model.clone()
        };
        format!("{base}-{}", req.kind.name())
    });
    let s = sim::Scenario::load_with_model(&scenario_name, Some(&req.model))
        .with_context(|| format!("loading scenario `{scenario_name}` for the export's defaults"))?;
    let scenario_is_adaptive = s.adaptive().is_some();
    if scenario_is_adaptive != (req.kind == ControllerKind::Adaptive) {
        bail!(
            "scenario `{}` runs the {} controller, but --controller {} was asked for: give a scenario with that controller (--scenario)",
            s.name(),
            if scenario_is_adaptive {
                "adaptive"
            } else {
                "ideal"
            },
            req.kind.name()
        );
    }
    let model = s.model().parsed()?;
    let derived = codegen::derive(&model)?;
    let gains = sampled_gains(&s);
    let defaults = ExportDefaults {
        scenario: s.name().to_string(),
        gains: gains.clone(),
        theta0: sampled_theta0(&s),
    };
    let files = export_package(
        &model,
        &derived,
        req.kind,
        req.dialect,
        req.float,
        &defaults,
    )?;
    let report = write_package(&req.out, &files, req.no_check, |staging| {
        let report = verify::export_check::check(
            &ExportCheck {
                kind: req.kind,
                dialect: req.dialect,
                float: req.float,
                period: req.period,
                periods: &req.periods,
                track_bound: req.track_bound,
            },
            &s,
            staging,
        )?;
        let md = report.markdown();
        Ok((report, md))
    })?;
    println!(
        "exported the {} controller of `{}` ({}, {}) to {}: {}",
        req.kind.name(),
        model.name,
        req.dialect.name(),
        req.float.name(),
        req.out.display(),
        file_list(&files)
    );
    if let Some(r) = &report {
        print!("{}", r.terminal());
        if let Some(v) = r.requested.as_ref().filter(|v| !v.tracks) {
            bail!(
                "the {} controller does not track at the requested period {} s: {} (a run tracks when it completes with an RMS position error of at most {} m); {}. The package was written to {} with this check in closed-loop.md; `--no-check` skips the check",
                v.what,
                sim::output::human(r.period),
                v.detail,
                sim::output::human(r.track_bound),
                match r.largest_tracking_period {
                    Some(p) => format!(
                        "the largest period tried that tracks is {} s (pass it with --period)",
                        sim::output::human(p)
                    ),
                    None => "no period tried tracks".into(),
                },
                req.out.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `auv export --scenario S` of an actuated vehicle's closed loop: the scenario's
/// controller file as a `no_std` Rust crate with the scenario's references and waypoints
/// as defaults, and the sampled closed-loop check at `--period` in `closed-loop.md`; exit
/// non-zero (the package written) when the sampled loop does not track.
fn export_controller_file(req: &ExportRequest, scenario: &str) -> Result<ExitCode> {
    let s = sim::actuated::closed_loop::ActuatedScenario::load(scenario)?;
    let controller = codegen::ControllerModel::from_str(
        s.controller.text(),
        s.controller.file(),
        s.plant.model(),
    )?;
    let export = ControllerExport {
        plant: s.plant.model(),
        controller: &controller,
        scenario: s.spec.name.clone(),
        references: s.references.clone(),
        waypoints: s.waypoints.clone(),
    };
    let files = match req.dialect {
        Dialect::Rust => codegen::export_actuated::export_controller_package(&export, req.float)?,
        Dialect::C => codegen::export_actuated_c::export_controller_c(&export, req.float)?,
    };
    let check = write_package(&req.out, &files, req.no_check, |_| {
        let c = verify::torpedo::sampled::check(&s, req.period, req.track_bound)?;
        let mut md = c.markdown();
        if req.float == Float::F32 {
            md.push_str("\nThis check runs the sampled controller in f64 (the f64 export's arithmetic: the Rust and C f64 builds equal it bit for bit); the f32 build's commands (Rust and C equal bit for bit) differ from it by rounding, which the check does not cover.\n");
        }
        Ok((c, md))
    })?;
    println!(
        "exported controller `{}` for `{}` ({}, {}) to {}: {}",
        controller.name,
        s.plant.name(),
        req.dialect.name(),
        req.float.name(),
        req.out.display(),
        file_list(&files)
    );
    if let Some(c) = check {
        print!("{}", c.terminal());
        if !c.tracks {
            bail!(
                "controller `{}` does not track at the period {} s: {}. The package was written to {} with this check in closed-loop.md; `--no-check` skips the check",
                controller.name,
                sim::output::human(req.period),
                c.reason,
                req.out.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The package's file names, for the terminal.
fn file_list(files: &[codegen::export::ExportFile]) -> String {
    let names: Vec<&str> = files.iter().map(|f| f.path.as_str()).collect();
    names.join(", ")
}

/// Write `files` into a staging folder, run `check` there (unless `no_check`) and write
/// its report as `closed-loop.json` and its markdown as `closed-loop.md`, then put the
/// folder at `out`; on any error nothing is left behind and `out` is unchanged.
fn write_package<T: serde::Serialize>(
    out: &Path,
    files: &[codegen::export::ExportFile],
    no_check: bool,
    check: impl FnOnce(&Path) -> Result<(T, String)>,
) -> Result<Option<T>> {
    let staging = staging_dir(out)?;
    let result = (|| -> Result<Option<T>> {
        for f in files {
            let path = staging.join(&f.path);
            std::fs::create_dir_all(path.parent().expect("package files are in a folder"))?;
            std::fs::write(&path, &f.text)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        if no_check {
            return Ok(None);
        }
        let (report, md) = check(&staging)?;
        std::fs::write(staging.join("closed-loop.md"), md)?;
        std::fs::write(staging.join("closed-loop.json"), crate::json_text(&report)?)?;
        Ok(Some(report))
    })();
    match result {
        Ok(r) => {
            replace_dir(&staging, out)?;
            Ok(r)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e.context(format!(
                "exporting to {} (nothing was written)",
                out.display()
            )))
        }
    }
}

/// A fresh sibling folder of `out` to write the package into before it is renamed.
fn staging_dir(out: &Path) -> Result<PathBuf> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "export".into());
    let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging)?;
    Ok(staging)
}

/// Move `staging` to `out`; an existing `out` is replaced only once the new one is complete.
fn replace_dir(staging: &Path, out: &Path) -> Result<()> {
    if out.exists() {
        let old = staging.with_extension("old");
        std::fs::rename(out, &old)
            .with_context(|| format!("moving the old {} aside", out.display()))?;
        std::fs::rename(staging, out)?;
        std::fs::remove_dir_all(&old)?;
    } else {
        std::fs::rename(staging, out).with_context(|| format!("creating {}", out.display()))?;
    }
    Ok(())
}
