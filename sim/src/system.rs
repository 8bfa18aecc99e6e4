//! The interface every integrator steps: a system `ẋ = f(t, x)` whose first states carry
//! the stiffness, with a structured Jacobian and optional breakpoints (held inputs).

use crate::SimError;

/// A system `ẋ = f(t, x)` with `N` states whose first `S` states carry the stiffness.
pub trait StiffSystem {
    /// `(N, S)`: the number of states and of stiff states.
    fn dims(&self) -> (usize, usize);
    /// `f(t, x)`.
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), SimError>;
    /// Approximate Jacobian: the dense `S×S` block of `∂f/∂x` for the first `S` states
    /// (row-major, `stiff[i * S + j]`) and the diagonal for the remaining ones (`diag[i]`
    /// for `i ≥ S`).
    fn jacobian(
        &mut self,
        t: f64,
        x: &[f64],
        stiff: &mut [f64],
        diag: &mut [f64],
    ) -> Result<(), SimError>;
    /// The end of the current smooth piece: `f` may jump there (a held input such as a
    /// sensor sample), so the integrators end a step on it and start the next piece
    /// afresh. Default: `f` is smooth everywhere.
    fn next_breakpoint(&self) -> f64 {
        f64::INFINITY
    }
    /// Enter the piece starting at `t` (called at the start and at every breakpoint).
    fn enter_piece(&mut self, _t: f64) {}
}
