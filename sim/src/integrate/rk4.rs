//! Classical RK4 with a fixed step: the baseline the adaptive methods are measured
//! against, and the independent reference of `benches/README.md`'s accuracy checks.

use super::{Attempt, Stats, Stepper, StiffSystem, Workspace};
use crate::SimError;

/// Classical RK4 with a fixed step.
pub(super) struct Rk4 {
    pub(super) step: f64,
}

impl Stepper for Rk4 {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError> {
        rk4_step(sys, t, step, ws)?;
        stats.rhs_evaluations += 4;
        Ok(Attempt::Accepted { next: self.step })
    }
}

fn rk4_step(
    sys: &mut impl StiffSystem,
    t: f64,
    h: f64,
    ws: &mut Workspace,
) -> Result<(), SimError> {
    let n = ws.n;
    // k1 = f0 (already known)
    for i in 0..n {
        ws.ys[i] = ws.y[i] + 0.5 * h * ws.f0[i];
    }
    sys.rhs(t + 0.5 * h, &ws.ys, &mut ws.u[1])?;
    for i in 0..n {
        ws.ys[i] = ws.y[i] + 0.5 * h * ws.u[1][i];
    }
    sys.rhs(t + 0.5 * h, &ws.ys, &mut ws.u[2])?;
    for i in 0..n {
        ws.ys[i] = ws.y[i] + h * ws.u[2][i];
    }
    sys.rhs(t + h, &ws.ys, &mut ws.u[3])?;
    for i in 0..n {
        ws.y1[i] =
            ws.y[i] + h / 6.0 * (ws.f0[i] + 2.0 * ws.u[1][i] + 2.0 * ws.u[2][i] + ws.u[3][i]);
    }
    Ok(())
}
