//! Offline identification of a vehicle model from a logged experiment (`auv identify`).
//!
//! The dynamics `M v̇ + C(v)v + D(v)v + g(η) + τ_c = τ` are linear in the identified
//! parameters, `Φ(η, v, v̇) Θ = τ` (eqs 22–25). Differentiating a noisy logged `v` is
//! what this crate never does: like the adaptive law (eqs 38–41), it filters both sides
//! with `f(s) = λ_f/(s + λ_f)`, which turns the acceleration into `λ_f (v − w)`
//! (`ẇ = λ_f (v − w)`), and solves `Φ_f Θ = τ_f` by robust batch least squares on the
//! identifiable parameterisation. `docs/identify.md` states every choice.
//!
//! - [`log`]: reading CSV or Parquet logs, with named errors and warnings;
//! - [`filter`]: the filtered equations, sample by sample, from the generated kernels;
//! - [`estimate`]: Huber IRLS, the sandwich covariance with overlapping batch means,
//!   identifiable and unidentifiable directions;
//! - [`validate`]: open-loop replay of a model on a second log;
//! - [`report`]: `identify.json`, `identify.md`, figures and the identified model file.

pub mod estimate;
pub mod filter;
pub mod log;
pub mod report;
pub mod validate;

use sim::model::Model;

pub use estimate::{Estimate, Fit};
pub use log::{ForceSource, Log};
pub use report::Identification;

/// What can stop an identification (a poorly excited direction is not an error: it is
/// reported).
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The log cannot be read.
    #[error("{path}: {message}")]
    Read {
        /// Log file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Columns the identification needs are missing.
    #[error("{path}: missing column{} {}{}", if .missing.len() == 1 { "" } else { "s" }, .missing.join(", "), .hint)]
    MissingColumns {
        /// Log file.
        path: String,
        /// The missing names, quoted.
        missing: Vec<String>,
        /// Suggestions (columns of similar names) or what else would do.
        hint: String,
    },
    /// A value of the log is wrong where it cannot be skipped.
    #[error("{path}: row {row} (t = {time}): {message}")]
    BadRow {
        /// Log file.
        path: String,
        /// Data row, 1-based (the CSV line is one more).
        row: usize,
        /// Its time stamp.
        time: f64,
        /// What is wrong.
        message: String,
    },
    /// The log has too little data for the parameters.
    #[error("{path}: {message}")]
    TooShort {
        /// Log file.
        path: String,
        /// How much there is and how much is needed.
        message: String,
    },
    /// A model kernel refused a logged state (for example θ near ±π/2).
    #[error("{path}: {source}")]
    Model {
        /// Log file.
        path: String,
        /// The kernel's error, with the time.
        source: sim::SimError,
    },
    /// The identified model file could not be written (a parameter not on a line of its
    /// own, or the file does not parse back to the estimates).
    #[error("cannot write the identified model file: {0}")]
    ModelFile(String),
    /// Writing the outputs failed.
    #[error("{0}")]
    Write(sim::SimError),
}

/// How the logged force is taken between samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceHold {
    /// Interpolated like the states, by the quadratic through three neighbouring
    /// samples (a continuous force, as `auv simulate` logs it).
    Smooth,
    /// Held from each sample to the next (a sampled controller's zero-order hold).
    Zoh,
}

/// Settings of an identification.
#[derive(Clone, Debug)]
pub struct Options {
    /// Filter gain `λ_f` [1/s] of `f(s) = λ_f/(s + λ_f)`.
    pub lambda_f: f64,
    /// How the force is interpolated between samples.
    pub force_hold: ForceHold,
    /// Huber threshold in robust standard deviations (1.345: 95 % efficiency for
    /// Gaussian residuals).
    pub huber_c: f64,
    /// Identify the file's full parameterisation instead of the identifiable one.
    pub full_parameterisation: bool,
    /// A gap between samples larger than this many median intervals splits the log.
    pub gap_factor: f64,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            lambda_f: 1.0,
            force_hold: ForceHold::Smooth,
            huber_c: 1.345,
            full_parameterisation: false,
            gap_factor: 3.0,
        }
    }
}

/// The model identification works on: the identifiable parameterisation of `model`
/// (proportional regressor columns merged) unless `full` is asked for.
pub fn working_model(model: &Model, full: bool, file: &str) -> Result<Model, sim::SimError> {
    if full {
        return Ok(model.clone());
    }
    Ok(model.identifiable(file)?.unwrap_or_else(|| model.clone()))
}

/// Identify `model`'s parameters from `log`: the filtered equations, the robust fit, the
/// covariance and the diagnostics, ready for [`report`].
pub fn identify(log: &Log, model: &Model, options: &Options) -> Result<Estimate, IdentifyError> {
    let equations = filter::Equations::from_log(log, model, options)?;
    estimate::estimate(&equations, model, options, &log.path)
}
