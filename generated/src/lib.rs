//! Kernels generated at build time from the model files in `models/`, behind a small
//! typed API ([`vehicle`]) that validates inputs (finite numbers, attitude away from
//! the `θ = ±π/2` singularity) while the kernels themselves stay branch-free.
//!
//! Evaluate a kernel through the checked API, and see the check refuse a bad input:
//!
//! ```
//! use generated::{KernelError, Vehicle};
//!
//! let vehicle = Vehicle::default();
//! let theta = vehicle.theta_nominal();
//! let eta = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3];
//! let nu = [0.5, 0.0, 0.1, 0.0, 0.0, 0.02];
//! let tau = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0];
//! let rhs = vehicle.plant_rhs(&eta, &nu, &tau, &theta)?; // [η̇; v̇], eqs (11)-(12)
//! assert!(rhs.iter().all(|x| x.is_finite()));
//! let near_singular = [0.0, 0.0, 0.0, 0.0, 1.56, 0.0];
//! assert!(matches!(
//!     vehicle.plant_rhs(&near_singular, &nu, &tau, &theta),
//!     Err(KernelError::NearSingularity { .. })
//! ));
//! # Ok::<(), KernelError>(())
//! ```

include!(concat!(env!("OUT_DIR"), "/models.rs"));

pub mod facts;
pub mod vehicle;

pub use facts::ModelFacts;

pub use vehicle::{AdaptiveGains, ControlGains, KernelError, Vehicle};

/// The embedded text of a model or trajectory file this build was generated from, by its
/// path relative to the workspace root (`models/remus.toml`), as [`SOURCES`] holds it.
pub fn embedded_source(file: &str) -> Option<&'static str> {
    SOURCES
        .iter()
        .find(|(f, _)| *f == file)
        .map(|(_, text)| *text)
}
