//! The run-time contract between generated kernels and the code that uses them: kernel
//! tables (compiled or interpreted, by index through slices), the model layout that
//! comes with them, outward-rounded intervals, the sampled-controller interface, and the
//! structural facts the generator proves. Small and dependency-free (besides
//! `thiserror`), so that the simulator, the verifier and bindings link it without the
//! generator (no `syn`, `quote` or `prettyplease` at run time).
//!
//! ```
//! use kernel_api::{AdaptiveLayout, Interval};
//!
//! // the adaptive state of a model with 3 parameters and 2 filtered signals
//! let l = AdaptiveLayout::new(3, 2);
//! assert_eq!((l.theta_hat, l.len), (12, 12 + 3 + 6 + 6 + 2 + 6 + 3));
//! // interval arithmetic encloses every point value
//! let x = Interval::new(-0.5, 0.25);
//! assert!((x * x).contains(0.25) && (x * x).contains(0.0));
//! ```

pub mod interval;
pub mod kernel_id;
pub mod layout;
pub mod package;
pub mod sampled;
pub mod table;

pub use interval::Interval;
pub use kernel_id::KernelId;
pub use layout::{Actuators, AdaptiveLayout, ModelFacts, Reduction, StructuralFacts};
pub use sampled::{SampledCommand, SampledController, SampledGains};
pub use table::{KernelSpec, KernelTable, ModelLayout, TableError};

/// `sign(x)` with `sign(0) = 0` and `sign(NaN) = 0` (the generated kernels' `sign`).
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}
