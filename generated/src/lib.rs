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

/// `laws(plant, references, own, out)` / `initial(plant, references, out)`: a compiled
/// kernel on slices; `None` when a slice's length is not the kernel's.
pub type ControllerKernel = fn(&[f64], &[f64], &[f64], &mut [f64]) -> Option<()>;

/// `initial(plant, references, out)`: a compiled kernel on slices.
pub type InitialKernel = fn(&[f64], &[f64], &mut [f64]) -> Option<()>;

/// The compiled kernels of a controller file (docs/remus100.md, "Controllers as files").
#[derive(Debug)]
pub struct CompiledController {
    /// Controller name.
    pub name: &'static str,
    /// SHA-256 of the file it was generated from.
    pub sha256: &'static str,
    /// Number of references.
    pub references: usize,
    /// Number of the controller's own states.
    pub states: usize,
    /// `laws(plant [η; ν], references, own states, out)`: the commands (one per plant
    /// input), then the rates of its states.
    pub laws: ControllerKernel,
    /// `initial(plant [η; ν], references, out)`: its states at `t = 0`.
    pub initial: InitialKernel,
    /// `switch(plant, references, own states, out)`: the waypoint guidance's leg is done
    /// when it is ≥ 0 (for a file with `[guidance]`).
    pub switch: Option<ControllerKernel>,
}

/// `kernel(η, ν, u, Θ, out)`: a compiled plant kernel on slices; `None` when a slice's
/// length is not the kernel's.
pub type ActuatedKernel = fn(&[f64], &[f64], &[f64], &[f64], &mut [f64]) -> Option<()>;

/// The compiled kernels of an actuated model (`kind = "actuated"`) and of the controller
/// files in `models/controllers/` written for it.
#[derive(Debug)]
pub struct CompiledActuated {
    /// Model name.
    pub name: &'static str,
    /// SHA-256 of the model file it was generated from.
    pub sha256: &'static str,
    /// Number of inputs.
    pub inputs: usize,
    /// Number of kernel parameters Θ.
    pub parameters: usize,
    /// `plant_rhs_actuated(η, ν, u, Θ)`: `[η̇; ν̇]` (12).
    pub rhs: ActuatedKernel,
    /// `∂[η̇; ν̇]/∂[η; ν]`, row-major 12×12.
    pub state_jacobian: ActuatedKernel,
    /// `∂[η̇; ν̇]/∂u`, row-major 12×inputs.
    pub input_jacobian: ActuatedKernel,
    /// Its controllers.
    pub controllers: &'static [CompiledController],
}

/// The compiled actuated model whose file has SHA-256 `sha256`.
pub fn compiled_actuated(sha256: &str) -> Option<&'static CompiledActuated> {
    ACTUATED.iter().copied().find(|m| m.sha256 == sha256)
}

/// The embedded text of a model or trajectory file this build was generated from, by its
/// path relative to the workspace root (`models/remus.toml`), as [`SOURCES`] holds it.
pub fn embedded_source(file: &str) -> Option<&'static str> {
    SOURCES
        .iter()
        .find(|(f, _)| *f == file)
        .map(|(_, text)| *text)
}
