//! Closed-loop simulation of the vehicle under the ideal and the adaptive controller,
//! built on the generated kernels: scenarios (section 5 of the paper), integrators
//! (RK4, ROS34PW2, RODAS4 and Radau IIA 5, the default), thrust allocation, sensor
//! noise, the sampled (exported) controller's loop, metrics, and atomic CSV/JSON output.
//! Sweeps are the `sweep` crate, plots the `plot` crate.
//!
//! Run a scenario (a built-in, shortened here by overriding its duration):
//!
//! ```
//! let s = sim::Scenario::from_str(
//!     "base = \"paper-ideal\"\nduration = 2.0\n",
//!     "short.toml",
//! )?;
//! let run = sim::simulate(&s)?;
//! assert_eq!(run.summary.output_rows, 201); // every 0.01 s, both ends included
//! assert!(run.summary.tracking.rms_position_error.is_finite());
//! let dir = tempfile::tempdir()?;
//! sim::simulate_into(&s, dir.path())?; // the same run, rows streamed to timeseries.csv
//! assert!(dir.path().join("summary.json").is_file());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod accuracy;
pub mod actuated;
pub mod allocation;
pub mod closed_loop;
pub mod dense_lu;
pub mod eigen;
pub mod finite_json;
pub mod integrate;
pub mod measurement;
pub mod model;
pub mod output;

pub mod run;
pub mod sampled;
pub mod scenario;
pub mod system;
#[cfg(test)]
pub(crate) mod test_problems;

pub use integrate::{Method, Stats, WorkBudget};
pub use run::{RunOutput, Summary, simulate, simulate_into, simulate_watched};
pub use scenario::{ControllerKind, Parameterisation, Scenario, ScenarioSpec};

/// Why a simulation could not be set up or did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A scenario file or field is invalid.
    #[error("{file}: field `{field}`: {message}")]
    Scenario {
        /// File (or built-in name).
        file: String,
        /// Dotted field name.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The state stopped being finite.
    #[error("the simulation diverged at t = {} s: state entry {index} is not finite", output::human(*time))]
    NonFinite {
        /// Simulated time.
        time: f64,
        /// Index into the state vector.
        index: usize,
    },
    /// The adaptive step size collapsed.
    #[error(
        "the step size collapsed to {step:e} s at t = {} s (the problem is too stiff or discontinuous here)",
        output::human(*time)
    )]
    StepSizeTooSmall {
        /// Simulated time.
        time: f64,
        /// Last step tried.
        step: f64,
    },
    /// The run used up its work budget ([`integrate::WorkBudget`]).
    #[error(
        "the work budget ran out at t = {} s: `{field}` = {limit} reached",
        output::human(*time)
    )]
    WorkBudgetExceeded {
        /// Simulated time reached.
        time: f64,
        /// The scenario field that set the limit.
        field: &'static str,
        /// The limit.
        limit: u64,
    },
    /// The caller's watcher asked the run to stop (e.g. Ctrl-C in a notebook).
    #[error("the simulation was cancelled at t = {} s", output::human(*time))]
    Cancelled {
        /// Simulated time reached.
        time: f64,
    },
    /// A kernel refused its input (e.g. θ entered the singular margin).
    #[error("at t = {} s: {source}", output::human(*time))]
    Kernel {
        /// Simulated time.
        time: f64,
        /// What the kernel refused.
        source: generated::KernelError,
    },
    /// A run was stopped because it left any sensible range (a sweep's divergence bound).
    #[error("the simulation diverged at t = {} s: {message}", output::human(*time))]
    Diverged {
        /// Simulated time.
        time: f64,
        /// What grew too large.
        message: String,
    },
    /// Writing output failed.
    #[error("{path}: {message}")]
    Io {
        /// Path.
        path: String,
        /// What failed.
        message: String,
    },
}
