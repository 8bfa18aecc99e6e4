//! `auv identify`: read the log, identify, validate, write the report (the work is in
//! the `identify` crate).

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Result, bail};
use identify::report::{Identification, identified_model_file, write_outputs};
use identify::{Log, Options};
use sim::model::Model;

/// What `auv identify` was asked.
pub struct IdentifyRequest<'a> {
    /// The log.
    pub log: &'a Path,
    /// A compiled model's name or a model file.
    pub model: &'a str,
    /// Output folder.
    pub out: &'a Path,
    /// A second log to validate on.
    pub validate: Option<&'a Path>,
    /// Replay windows of the validation [s].
    pub horizon: f64,
    /// Filter, loss and parameterisation.
    pub options: Options,
    /// Print identify.json.
    pub json: bool,
}

/// Run `auv identify`.
pub fn identify(r: &IdentifyRequest) -> Result<ExitCode> {
    let o = &r.options;
    if !(o.lambda_f.is_finite() && o.lambda_f > 0.0) {
        bail!(
            "--lambda-f must be a positive number of 1/s, not {}",
            o.lambda_f
        );
    }
    if !(r.horizon.is_finite() && r.horizon > 0.0) {
        bail!(
            "--horizon must be a positive number of seconds, not {}",
            r.horizon
        );
    }
    let file = Model::load(r.model, r.model)?;
    let model = identify::working_model(&file, o.full_parameterisation, r.model)?;
    let start = Instant::now();
    let log = Log::read(r.log, &model, o.gap_factor)?;
    let estimate = identify::identify(&log, &model, o)?;
    let validation = match r.validate {
        Some(p) => {
            let second = Log::read(p, &model, o.gap_factor)?;
            Some(identify::validate::validate(
                &model,
                &estimate.theta,
                &second,
                o,
                r.horizon,
            )?)
        }
        None => None,
    };
    let mut report = Identification::new(&log, &model, o, &estimate, validation);
    report.wall_time_seconds = start.elapsed().as_secs_f64();
    let model_file = identified_model_file(&model, &estimate, &r.log.display().to_string())?;
    write_outputs(r.out, &report, &estimate, &model_file)?;
    if r.json {
        print!("{}", report.to_json());
    } else {
        print_summary(&report, r.out);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_summary(report: &Identification, out: &Path) {
    let identified = report.parameters.iter().filter(|p| p.identifiable).count();
    println!(
        "identified {identified} of {} parameters of `{}` from {} rows ({} s) in {:.2} s; condition number {:.3e}; {} unidentifiable direction(s)",
        report.parameters.len(),
        report.model.name,
        report.log.rows_used,
        sim::output::human(report.log.duration),
        report.wall_time_seconds,
        report.condition_number,
        report.unidentifiable.len()
    );
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "wrote {}/identify.md, identify.json, forces.svg, intervals.svg, model.toml",
        out.display()
    );
}
