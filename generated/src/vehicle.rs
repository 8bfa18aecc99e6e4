//! Typed, validated API over the generated kernels. Each model `M` has its own
//! `generated::M::vehicle` (the same API, sized by the model: Θ, the adaptive state, the
//! signals); this module holds what they share and re-exports the default model's
//! (REMUS) for code written against one model.
//!
//! Every method checks that its inputs are finite and that the pitch angle is outside
//! a configurable margin of the singularity `θ = ±π/2` (Assumption 3.1), then calls the
//! branch-free kernel. Matrices are row-major fixed-size arrays; the shapes are the
//! `*_SHAPE` constants of the model's module.

pub use crate::remus::vehicle::*;

/// `[η_d, η̇_d, η̈_d]`.
pub type TrajectorySample = [f64; 18];

/// Default margin to the singularity: `|θ| ≤ π/2 − 0.05` rad.
pub const DEFAULT_SINGULARITY_MARGIN: f64 = 0.05;

/// An input the kernels must not be evaluated at.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum KernelError {
    /// The pitch is within the margin of `±π/2`, where `T(η₂)` is singular.
    #[error(
        "pitch θ = {theta:.4} rad is within {margin} rad of the singularity θ = ±π/2 (Assumption 3.1: T(η₂) is singular there)"
    )]
    NearSingularity {
        /// The pitch angle.
        theta: f64,
        /// The margin in force.
        margin: f64,
    },
    /// An input is NaN or infinite.
    #[error("input `{input}` entry {index} is not finite ({value})")]
    NonFinite {
        /// Argument name.
        input: &'static str,
        /// Index in the argument.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// Gains of the ideal and adaptive controllers that are diagonal matrices.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlGains {
    /// Diagonal of `K_p`.
    pub kp: [f64; 6],
    /// Diagonal of `K_D`.
    pub kd: [f64; 6],
}

pub(crate) fn finite(input: &'static str, values: &[f64]) -> Result<(), KernelError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(KernelError::NonFinite {
            input,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Refuse a pitch within `margin` of `θ = ±π/2` (or a non-finite one).
pub fn check_pitch(theta: f64, margin: f64) -> Result<(), KernelError> {
    use std::f64::consts::{FRAC_PI_2, PI};
    // distance from θ to the nearest odd multiple of π/2
    let r = (theta - FRAC_PI_2).rem_euclid(PI);
    let to_singularity = r.min(PI - r);
    if !theta.is_finite() || to_singularity <= margin {
        return Err(KernelError::NearSingularity { theta, margin });
    }
    Ok(())
}

/// The built-in desired trajectory `helix` (eq 52): `[η_d, η̇_d, η̈_d](t)`.
pub fn helix(t: f64) -> TrajectorySample {
    crate::trajectories::helix(&[t])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_the_singularity_and_non_finite_inputs() {
        let v = Vehicle::default();
        assert!(v.check_pitch(0.3).is_ok());
        assert!(v.check_pitch(1.5).is_ok());
        assert!(matches!(
            v.check_pitch(1.56),
            Err(KernelError::NearSingularity { .. })
        ));
        assert!(matches!(
            v.check_pitch(-1.55),
            Err(KernelError::NearSingularity { .. })
        ));
        assert!(matches!(
            v.check_pitch(1.5 * std::f64::consts::PI + 1e-3),
            Err(KernelError::NearSingularity { .. })
        ));
        assert!(v.check_pitch(f64::NAN).is_err());
        let e = v
            .euler_rate(&[0.0, std::f64::consts::FRAC_PI_2, 0.0])
            .unwrap_err();
        assert!(e.to_string().contains("singularity"));
        let e = v.rotation(&[0.0, 0.0, f64::INFINITY]).unwrap_err();
        assert_eq!(
            e,
            KernelError::NonFinite {
                input: "eta2",
                index: 2,
                value: f64::INFINITY
            }
        );
    }
}
