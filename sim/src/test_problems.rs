//! Test problems with known solutions, shared by the integrators' convergence tests.

use crate::SimError;
use crate::integrate::StiffSystem;

/// `y' = λ(y − sin 5t) + 5 cos 5t` (so `y = sin 5t` from `y(0) = 0`), plus a linear slow
/// state `z' = −z/2 + y` (`coupled`, a coupling the structured Jacobian ignores, as in
/// the adaptive loop) or `z' = −z/2 + sin 5t` (the Jacobian is then exact).
/// `jac_factor` scales the stiff entry the integrators are given (1: exact).
pub struct Known {
    pub lambda: f64,
    pub jac_factor: f64,
    pub coupled: bool,
}

impl StiffSystem for Known {
    fn dims(&self) -> (usize, usize) {
        (2, 1)
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), SimError> {
        dx[0] = self.lambda * (x[0] - (5.0 * t).sin()) + 5.0 * (5.0 * t).cos();
        dx[1] = -0.5 * x[1] + if self.coupled { x[0] } else { (5.0 * t).sin() };
        Ok(())
    }
    fn jacobian(
        &mut self,
        _t: f64,
        _x: &[f64],
        s: &mut [f64],
        d: &mut [f64],
    ) -> Result<(), SimError> {
        s[0] = self.jac_factor * self.lambda;
        d[1] = -0.5;
        Ok(())
    }
}

/// The largest error of `[y, z]` against the exact solution at `t`: `z` solves
/// `z' = −z/2 + sin 5t`, `z(0) = 0`, i.e. `(0.5 sin 5t − 5 cos 5t + 5 e^{−t/2}) / 25.25`.
pub fn error_at(t: f64, x: &[f64]) -> f64 {
    let z = (0.5 * (5.0 * t).sin() - 5.0 * (5.0 * t).cos() + 5.0 * (-0.5 * t).exp()) / 25.25;
    (x[0] - (5.0 * t).sin()).abs().max((x[1] - z).abs())
}

/// Least-squares slope of `ln e` against `ln h` over `(h, e)` pairs: the measured order.
pub fn order(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points.iter().map(|(h, e)| (h.ln(), e.ln())).collect();
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}
