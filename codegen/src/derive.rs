//! Derivation of every kernel the toolkit needs from a parsed [`Model`]: kinematics,
//! dynamics, regressors (as `∂/∂Θ` with the linearity check), filtered-regressor
//! signals, controllers, closed loops and their Jacobians, and the generalized
//! Jacobians of the virtual systems with their symmetric parts.
//!
//! Structure is used instead of generic algebra: `R⁻¹ = Rᵀ`, the model's closed-form
//! `T⁻¹` (checked numerically here), a diagonal `M` with reciprocals, and `J̇·x` as one
//! directional derivative along `η̇₂ = T(η₂) v₂`.

use crate::eval::Tape;
use crate::expr::{Arena, NodeId};
use crate::kernel::{Kernel, KernelInput};
use crate::model::{Model, Trajectory};

mod catalogue;
mod sections;
use kernel_api::KernelId;

/// Why a model cannot be turned into kernels.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DeriveError {
    /// The dynamics are not linear in a declared identified parameter.
    #[error(
        "{file}: the dynamics are not linear in the identified parameter `{parameter}`: row {row} of M a + C(v) v + D(v) v + G + tau_c has d/d{parameter} = {coefficient}, which still depends on {culprits}"
    )]
    NonLinear {
        /// Model file.
        file: String,
        /// Parameter name.
        parameter: String,
        /// Row of the dynamics (0-based).
        row: usize,
        /// The offending coefficient.
        coefficient: String,
        /// Identified parameters it depends on.
        culprits: String,
    },
    /// Part of the dynamics does not involve any identified parameter.
    #[error(
        "{file}: row {row} of M a + C(v) v + D(v) v + G + tau_c has a part that no identified parameter multiplies: {rest} (declare the parameters it uses as identified)"
    )]
    NotParameterized {
        /// Model file.
        file: String,
        /// Row.
        row: usize,
        /// The unexplained remainder.
        rest: String,
    },
    /// The inertia matrix is not symbolically symmetric (`M⁻¹` is derived from its lower
    /// triangle, so an asymmetric `M` would silently be replaced by another matrix).
    #[error(
        "{file}: field `dynamics.inertia`: entries ({row}, {col}) and ({col}, {row}) differ; M must be symmetric"
    )]
    NonSymmetricInertia {
        /// Model file.
        file: String,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
    /// The declared `T⁻¹` is not the inverse of `T`.
    #[error(
        "{file}: field `kinematics.euler_rate_inverse`: T * T_inv differs from I by {error:e} at attitude {attitude:?}"
    )]
    BadInverse {
        /// Model file.
        file: String,
        /// Largest entry error.
        error: f64,
        /// Where.
        attitude: [f64; 3],
    },
    /// An acceleration coefficient of the regressor depends on the state.
    #[error(
        "{file}: the plant regressor entry ({row}, {col}) multiplies the acceleration by a state-dependent factor; the filtered regressor needs constant acceleration coefficients"
    )]
    StateDependentAcceleration {
        /// Model file.
        file: String,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
    /// A generated symbol name is already used by the model.
    #[error("{file}: the name `{name}` is reserved for the generator; rename it in the model")]
    ReservedName {
        /// Model file.
        file: String,
        /// Name.
        name: String,
    },
}

/// One entry of the filtered regressor `Φ_f`: constant acceleration coefficients and at
/// most one filtered signal times a coefficient.
#[derive(Clone, Debug, PartialEq)]
pub struct FilteredEntry {
    /// `Φᵢⱼ = Σ_k acceleration[k]·a_k + coefficient·signal`.
    pub acceleration: [f64; 6],
    /// `(signal index, coefficient)`.
    pub signal: Option<(usize, f64)>,
}

pub use kernel_api::AdaptiveLayout;

/// Everything derived from a model.
#[derive(Clone, Debug)]
pub struct Derived {
    /// The arena (the model's, extended).
    pub arena: Arena,
    /// The kernels, in emission order.
    pub kernels: Vec<Kernel>,
    /// Filtered-regressor entries, row-major `6 × n_theta`.
    pub filtered: Vec<FilteredEntry>,
    /// The distinct signals, rendered.
    pub signal_descriptions: Vec<String>,
    /// Adaptive state layout.
    pub layout: AdaptiveLayout,
}

impl Derived {
    /// The kernel `id`, when this model has it.
    pub fn kernel(&self, id: KernelId) -> Option<&Kernel> {
        self.kernels.iter().find(|k| k.name == id.name())
    }
}

struct Builder<'m> {
    a: Arena,
    m: &'m Model,
}

fn transpose(m: &[NodeId], rows: usize, cols: usize) -> Vec<NodeId> {
    let mut out = Vec::with_capacity(m.len());
    for j in 0..cols {
        for i in 0..rows {
            out.push(m[i * cols + j]);
        }
    }
    out
}

impl Builder<'_> {
    fn syms(&mut self, names: &[String]) -> Result<Vec<NodeId>, DeriveError> {
        names
            .iter()
            .map(|n| {
                if self.a.find_symbol(n).is_some() {
                    return Err(DeriveError::ReservedName {
                        file: self.m.file.clone(),
                        name: n.clone(),
                    });
                }
                Ok(self.a.symbol(n))
            })
            .collect()
    }

    fn named(
        &mut self,
        prefix: &str,
        names: &[String],
        suffix: &str,
    ) -> Result<Vec<NodeId>, DeriveError> {
        let full: Vec<String> = names
            .iter()
            .map(|n| format!("{prefix}{n}{suffix}"))
            .collect();
        self.syms(&full)
    }

    fn matvec(&mut self, m: &[NodeId], v: &[NodeId]) -> Vec<NodeId> {
        let n = v.len();
        let rows = m.len() / n;
        (0..rows)
            .map(|i| {
                let cols: Vec<usize> = (0..n)
                    .filter(|&j| !self.a.is_zero(m[i * n + j]) && !self.a.is_zero(v[j]))
                    .collect();
                let prods: Vec<NodeId> = cols
                    .into_iter()
                    .map(|j| self.a.mul(m[i * n + j], v[j]))
                    .collect();
                self.a.sum(&prods)
            })
            .collect()
    }

    fn add_vec(&mut self, items: &[(&[NodeId], f64)]) -> Vec<NodeId> {
        let n = items[0].0.len();
        (0..n)
            .map(|i| {
                let terms: Vec<(NodeId, f64)> = items.iter().map(|(v, c)| (v[i], *c)).collect();
                self.a.linear_combination(&terms, 0.0)
            })
            .collect()
    }

    fn hadamard(&mut self, a: &[NodeId], b: &[NodeId]) -> Vec<NodeId> {
        a.iter().zip(b).map(|(&x, &y)| self.a.mul(x, y)).collect()
    }

    fn block_diag(&mut self, a: &[NodeId], b: &[NodeId]) -> Vec<NodeId> {
        let zero = self.a.zero();
        let mut out = vec![zero; 36];
        for i in 0..3 {
            for j in 0..3 {
                out[i * 6 + j] = a[i * 3 + j];
                out[(i + 3) * 6 + j + 3] = b[i * 3 + j];
            }
        }
        out
    }

    fn symmetric_part(&mut self, m: &[NodeId], n: usize) -> Vec<NodeId> {
        let mut out = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let e = self
                    .a
                    .linear_combination(&[(m[i * n + j], 0.5), (m[j * n + i], 0.5)], 0.0);
                out.push(e);
            }
        }
        out
    }
}

fn input(name: &str, doc: &str, symbols: &[NodeId]) -> KernelInput {
    KernelInput {
        name: name.to_string(),
        doc: doc.to_string(),
        symbols: symbols.to_vec(),
    }
}

fn kernel(
    id: KernelId,
    summary: &str,
    equation: &str,
    inputs: Vec<KernelInput>,
    rows: usize,
    cols: usize,
    outputs: Vec<NodeId>,
) -> Kernel {
    named_kernel(id.name(), summary, equation, inputs, rows, cols, outputs)
}

/// [`kernel`] for a kernel outside [`KernelId`] (a trajectory, named by its file).
fn named_kernel(
    name: &str,
    summary: &str,
    equation: &str,
    inputs: Vec<KernelInput>,
    rows: usize,
    cols: usize,
    outputs: Vec<NodeId>,
) -> Kernel {
    debug_assert_eq!(rows * cols, outputs.len(), "{name}");
    Kernel {
        name: name.to_string(),
        summary: summary.to_string(),
        equation: equation.to_string(),
        inputs,
        rows,
        cols,
        outputs,
    }
}

/// Largest `|T·T⁻¹ − I|` over a grid of attitudes away from the singularity.
fn check_inverse(m: &Model) -> Result<(), DeriveError> {
    let att = m.attitude().to_vec();
    let mut a = m.arena.clone();
    let mut prod = Vec::new();
    for i in 0..3 {
        for j in 0..3 {
            let terms: Vec<NodeId> = (0..3)
                .map(|k| a.mul(m.euler_rate[i * 3 + k], m.euler_rate_inverse[k * 3 + j]))
                .collect();
            prod.push(a.sum(&terms));
        }
    }
    let tape = Tape::new(&a, &att, &prod).map_err(|_| DeriveError::BadInverse {
        file: m.file.clone(),
        error: f64::NAN,
        attitude: [0.0; 3],
    })?;
    for &phi in &[-2.5, -0.4, 0.3, 1.9] {
        for &theta in &[-1.2, -0.2, 0.7, 1.1] {
            for &psi in &[-3.0, 0.5, 2.2] {
                let v = tape.eval(&[phi, theta, psi]);
                let err = (0..9)
                    .map(|k| (v[k] - if k % 4 == 0 { 1.0 } else { 0.0 }).abs())
                    .fold(0.0, f64::max);
                if err.is_nan() || err > 1e-12 {
                    return Err(DeriveError::BadInverse {
                        file: m.file.clone(),
                        error: err,
                        attitude: [phi, theta, psi],
                    });
                }
            }
        }
    }
    Ok(())
}

/// Derive every kernel of the model, section by section ([`sections`]), and list them
/// ([`catalogue`]).
pub fn derive(m: &Model) -> Result<Derived, DeriveError> {
    check_inverse(m)?;
    check_symmetric_inertia(m)?;
    let mut b = Builder {
        a: m.arena.clone(),
        m,
    };
    let i = sections::inputs(&mut b)?;
    let k = sections::kinematics(&mut b, &i);
    let d = sections::dynamics(&mut b, &i, &k);
    let r = sections::regressors(&mut b, &i, &d)?;
    let layout = AdaptiveLayout::new(m.theta.len(), r.signals.len());
    let signal_descriptions = r.signals.iter().map(|&s| b.a.describe(s)).collect();
    let c = sections::controllers(&mut b, &i, &k, &d, &r);
    let ideal = sections::ideal_loop(&mut b, &i, &d, &c);
    let st = sections::adaptive_states(&mut b, &i, r.signals.len())?;
    let law = sections::adaptive_law(&mut b, &i, &d, &r, &c, &st);
    let aloop = sections::adaptive_loop(&mut b, &i, &d, &st, &law, &layout)?;
    let v = sections::virtual_systems(&mut b, &i, &k, &d, &r, &st)?;
    let parts = catalogue::Parts {
        i,
        k,
        d,
        r,
        c,
        ideal,
        st,
        law,
        aloop,
        v,
        layout,
    };
    let kernels = catalogue::catalogue(m, &parts);
    Ok(Derived {
        arena: b.a,
        kernels,
        filtered: parts.r.filtered,
        signal_descriptions,
        layout,
    })
}

/// `M` as the model file gives it must be symmetric entry for entry.
fn check_symmetric_inertia(m: &Model) -> Result<(), DeriveError> {
    for i in 0..6 {
        for j in 0..i {
            if m.inertia[i * 6 + j] != m.inertia[j * 6 + i] {
                return Err(DeriveError::NonSymmetricInertia {
                    file: m.file.clone(),
                    row: i,
                    col: j,
                });
            }
        }
    }
    Ok(())
}

/// Kernel for a trajectory: `[η_d, η̇_d, η̈_d]` as functions of `t`.
pub fn derive_trajectory(t: &mut Trajectory) -> Kernel {
    let outputs = t.with_derivatives();
    named_kernel(
        &t.name,
        &format!(
            "Desired trajectory `{}`: `[η_d, η̇_d, η̈_d](t)`. {}",
            t.name, t.description
        ),
        "eq (52) and its time derivatives, differentiated symbolically",
        vec![input("t", "time [s]", &[t.time])],
        18,
        1,
        outputs,
    )
}
