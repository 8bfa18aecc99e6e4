//! The Rosenbrock methods: ROS34PW2 (Rang & Angermann 2005: 4 stages, order 3, embedded
//! order 2, L-stable, stiffly accurate), a W-method that keeps its order for any matrix in
//! place of the Jacobian, and RODAS4 (Hairer & Wanner: 6 stages, order 4, embedded 3),
//! which needs the exact Jacobian.

use super::{Attempt, Stats, Stepper, StiffSystem, Workspace, retry_step};
use crate::SimError;
use crate::dense_lu::{lu_factor, lu_solve_transposed, transpose_in_place};

/// The Rosenbrock methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// ROS34PW2 (Rang & Angermann 2005): 4 stages, order 3, embedded 2, a W-method — its
    /// order holds for any matrix in place of the Jacobian (stale, structured, approximate).
    Ros34pw2,
    /// RODAS4 (Hairer & Wanner, `rodas.f`): 6 stages, order 4, embedded 3, stiffly
    /// accurate, L-stable. Not a W-method: its order needs the exact Jacobian and `∂f/∂t`
    /// (a central difference here), so the Jacobian is evaluated and factored every step;
    /// with the structured approximation of the adaptive loop its order drops.
    Rodas4,
}

impl Scheme {
    /// Whether the order holds for an approximate Jacobian.
    pub fn is_w_method(self) -> bool {
        matches!(self, Scheme::Ros34pw2)
    }
}

/// ROS34PW2 in the Hairer–Wanner form (α, γ, b, b̂).
const GAMMA: f64 = 0.435_866_521_508_459;
const ALPHA: [[f64; 4]; 4] = [
    [0.0, 0.0, 0.0, 0.0],
    [0.871_733_043_016_918, 0.0, 0.0, 0.0],
    [0.844_570_600_153_694_2, -0.112_990_642_364_841_85, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
];
const GAMMA_OFF: [[f64; 4]; 4] = [
    [0.0, 0.0, 0.0, 0.0],
    [-0.871_733_043_016_918, 0.0, 0.0, 0.0],
    [
        -0.903_380_570_130_440_8,
        0.054_180_672_388_095_326,
        0.0,
        0.0,
    ],
    [
        0.242_123_807_060_953_46,
        -1.223_250_583_904_514_7,
        0.545_260_255_335_102_1,
        0.0,
    ],
];
const B: [f64; 4] = [
    0.242_123_807_060_953_46,
    -1.223_250_583_904_514_7,
    1.545_260_255_335_102,
    GAMMA,
];
const B_HAT: [f64; 4] = [
    0.378_109_031_458_193_7,
    -0.096_042_292_212_423_18,
    0.5,
    0.217_933_260_754_229_5,
];

/// Most stages of a tableau.
pub const MAX_STAGES: usize = 6;

/// A Rosenbrock method in transformed variables `uᵢ = Σⱼ γᵢⱼ kⱼ`, which avoids
/// products with the Jacobian: `(I/(hγ) − W) uᵢ = f(t + αᵢh, y + Σ aᵢⱼ uⱼ) + Σ cᵢⱼ uⱼ / h
/// + h dᵢ ∂f/∂t`, `y₁ = y + Σ mᵢ uᵢ`, error `Σ eᵢ uᵢ`.
#[derive(Clone, Copy, Debug)]
pub struct Tableau {
    /// Number of stages.
    pub stages: usize,
    /// `γ`.
    pub gamma: f64,
    /// `A = α Γ⁻¹` (strictly lower).
    pub a: [[f64; MAX_STAGES]; MAX_STAGES],
    /// `C = −Γ⁻¹` off the diagonal (strictly lower).
    pub c: [[f64; MAX_STAGES]; MAX_STAGES],
    /// `m = bᵀ Γ⁻¹`.
    pub m: [f64; MAX_STAGES],
    /// `e = (b − b̂)ᵀ Γ⁻¹`.
    pub e: [f64; MAX_STAGES],
    /// Stage times `αᵢ = Σⱼ αᵢⱼ`.
    pub alpha: [f64; MAX_STAGES],
    /// `dᵢ = Σⱼ γᵢⱼ`, the weights of `∂f/∂t` (zero for a W-method, which treats `t` as
    /// a state whose Jacobian column is approximated by zero).
    pub d: [f64; MAX_STAGES],
    /// Order of the embedded solution plus one: the error is `O(h^q)`.
    pub error_order: f64,
}

impl Tableau {
    /// The tableau of `scheme`.
    pub fn of(scheme: Scheme) -> Tableau {
        match scheme {
            Scheme::Ros34pw2 => Tableau::ros34pw2(),
            Scheme::Rodas4 => Tableau::rodas4(),
        }
    }

    /// ROS34PW2, transformed.
    pub fn ros34pw2() -> Tableau {
        let mut g = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                g[i][j] = if i == j { GAMMA } else { GAMMA_OFF[i][j] };
            }
        }
        // inverse of the lower-triangular Γ
        let mut gi = [[0.0; 4]; 4];
        for col in 0..4 {
            for i in 0..4 {
                let rhs = if i == col { 1.0 } else { 0.0 };
                let s: f64 = (0..i).map(|k| g[i][k] * gi[k][col]).sum();
                gi[i][col] = (rhs - s) / g[i][i];
            }
        }
        let mut t = Tableau {
            stages: 4,
            gamma: GAMMA,
            a: [[0.0; MAX_STAGES]; MAX_STAGES],
            c: [[0.0; MAX_STAGES]; MAX_STAGES],
            m: [0.0; MAX_STAGES],
            e: [0.0; MAX_STAGES],
            alpha: [0.0; MAX_STAGES],
            d: [0.0; MAX_STAGES],
            error_order: 3.0,
        };
        for i in 0..4 {
            t.alpha[i] = ALPHA[i].iter().sum();
            for j in 0..i {
                t.a[i][j] = (0..4).map(|k| ALPHA[i][k] * gi[k][j]).sum();
                t.c[i][j] = -gi[i][j];
            }
            t.m[i] = (0..4).map(|k| B[k] * gi[k][i]).sum();
            t.e[i] = (0..4).map(|k| (B[k] - B_HAT[k]) * gi[k][i]).sum();
        }
        t
    }

    /// RODAS4 (Hairer & Wanner, *Solving ODEs II*, §VI.4; the coefficients of `rodas.f`,
    /// `METH = 1`), already in transformed form. Stiffly accurate: stage 6's input is the
    /// embedded solution and `u₆` the error.
    #[allow(clippy::excessive_precision)]
    pub fn rodas4() -> Tableau {
        let mut t = Tableau {
            stages: 6,
            gamma: 0.25,
            a: [[0.0; MAX_STAGES]; MAX_STAGES],
            c: [[0.0; MAX_STAGES]; MAX_STAGES],
            m: [0.0; MAX_STAGES],
            e: [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            alpha: [0.0, 0.386, 0.21, 0.63, 1.0, 1.0],
            d: [0.25, -0.1043, 0.1035, -0.3620000000000023e-01, 0.0, 0.0],
            error_order: 4.0,
        };
        let a5 = [
            0.1221224509226641e+01,
            0.6019134481288629e+01,
            0.1253708332932087e+02,
            -0.6878860361058950e+00,
        ];
        t.a[1][0] = 0.1544000000000000e+01;
        t.a[2][..2].copy_from_slice(&[0.9466785280815826e+00, 0.2557011698983284e+00]);
        t.a[3][..3].copy_from_slice(&[
            0.3314825187068521e+01,
            0.2896124015972201e+01,
            0.9986419139977817e+00,
        ]);
        t.a[4][..4].copy_from_slice(&a5);
        t.a[5][..4].copy_from_slice(&a5);
        t.a[5][4] = 1.0;
        t.c[1][0] = -0.5668800000000000e+01;
        t.c[2][..2].copy_from_slice(&[-0.2430093356833875e+01, -0.2063599157091915e+00]);
        t.c[3][..3].copy_from_slice(&[
            -0.1073529058151375e+00,
            -0.9594562251023355e+01,
            -0.2047028614809616e+02,
        ]);
        t.c[4][..4].copy_from_slice(&[
            0.7496443313967647e+01,
            -0.1024680431464352e+02,
            -0.3399990352819905e+02,
            0.1170890893206160e+02,
        ]);
        t.c[5][..5].copy_from_slice(&[
            0.8083246795921522e+01,
            -0.7981132988064893e+01,
            -0.3152159432874371e+02,
            0.1631930543123136e+02,
            -0.6058818238834054e+01,
        ]);
        t.m[..4].copy_from_slice(&a5);
        t.m[4] = 1.0;
        t.m[5] = 1.0;
        t
    }
}

/// The Rosenbrock methods (ROS34PW2, a W-method, and RODAS4). W-method: the Jacobian may
/// be stale, so it is refreshed every few steps (scenario field
/// `integrator.jacobian_refresh`, default 2), and the LU of I/(hγ) − W is reused while
/// the step size stays the same (small increases are held back so that it does).
pub(super) struct Rosenbrock {
    pub(super) tab: Tableau,
    pub(super) rtol: f64,
    pub(super) atol: f64,
    pub(super) w_method: bool,
    /// Steps between Jacobian evaluations (1 for RODAS4).
    pub(super) refresh: u32,
    pub(super) jac_age: u32,
    /// The step the current LU was factored for (`NaN`: none).
    pub(super) lu_step: f64,
}

impl Stepper for Rosenbrock {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError> {
        if self.jac_age >= self.refresh {
            sys.jacobian(t, &ws.y, &mut ws.stiff, &mut ws.diag)?;
            stats.jacobian_evaluations += 1;
            self.jac_age = 0;
            self.lu_step = f64::NAN;
            if !self.w_method {
                time_derivative(sys, t, ws)?;
                stats.rhs_evaluations += 2;
            }
        }
        // W-method: an LU of I/(h'γ) − J also serves step h as I/(hγ) − (h'/h)J
        // (rescaled solutions), so it is refactored only when h drifts by > 30 %.
        let refactor = !(self.w_method
            && self.lu_step.is_finite()
            && (step / self.lu_step - 1.0).abs() <= 0.3);
        ws.lu_scale = if refactor { 1.0 } else { step / self.lu_step };
        let err = ros_step(
            sys, &self.tab, t, step, self.rtol, self.atol, ws, stats, refactor,
        )?;
        self.lu_step = if refactor && ws.lu_ok {
            step
        } else if refactor {
            f64::NAN
        } else {
            self.lu_step
        };
        if !err.is_finite() || err > 1.0 {
            stats.steps_rejected += 1;
            // retry with a fresh Jacobian
            self.jac_age = u32::MAX;
            return Ok(Attempt::Rejected {
                next: retry_step(
                    step,
                    err,
                    0.9,
                    self.tab.error_order,
                    0.1,
                    t,
                    &mut ws.stage_error,
                )?,
            });
        }
        let factor = if err > 0.0 {
            (0.9 * err.powf(-1.0 / self.tab.error_order)).clamp(0.2, 5.0)
        } else {
            5.0
        };
        let next = if (1.0..=1.3).contains(&factor) {
            step
        } else {
            step * factor
        };
        self.jac_age = self.jac_age.saturating_add(1);
        Ok(Attempt::Accepted { next })
    }
}

/// `∂f/∂t` at `(t, y)` into `ws.ft` by a central difference (error `O(ε^{2/3})`: a
/// forward difference's `O(√ε)` would cap the accuracy at tight tolerances); two
/// right-hand sides, `ws.ys` as scratch.
fn time_derivative(sys: &mut impl StiffSystem, t: f64, ws: &mut Workspace) -> Result<(), SimError> {
    let dt = f64::EPSILON.cbrt() * (1.0 + t.abs());
    sys.rhs(t + dt, &ws.y, &mut ws.ft)?;
    sys.rhs(t - dt, &ws.y, &mut ws.ys)?;
    for (d, b) in ws.ft.iter_mut().zip(&ws.ys) {
        *d = (*d - b) / (2.0 * dt);
    }
    Ok(())
}

/// One ROS34PW2 attempt; returns the scaled error norm.
#[allow(clippy::too_many_arguments)]
fn ros_step(
    sys: &mut impl StiffSystem,
    tab: &Tableau,
    t: f64,
    h: f64,
    rtol: f64,
    atol: f64,
    ws: &mut Workspace,
    stats: &mut Stats,
    refactor: bool,
) -> Result<f64, SimError> {
    let (n, s) = (ws.n, ws.s);
    let inv_hg = 1.0 / (h * tab.gamma);
    if refactor {
        for (w, j) in ws.w.iter_mut().zip(&ws.stiff) {
            *w = -j;
        }
        for i in 0..s {
            ws.w[i * s + i] += inv_hg;
        }
        ws.lu_ok = lu_factor(&mut ws.w, s, &mut ws.piv).is_some();
        if !ws.lu_ok {
            return Ok(f64::INFINITY);
        }
        transpose_in_place(&mut ws.w, s);
        stats.lu_factorizations += 1;
    }
    // one division per slow state and step instead of one per stage
    for i in s..n {
        ws.diag_inv[i] = 1.0 / (inv_hg - ws.diag[i]);
    }
    for stage in 0..tab.stages {
        if stage == 0 {
            ws.fs.copy_from_slice(&ws.f0);
        } else {
            // y + Σ a_j u_j, one vectorisable pass per j (same order of operations)
            ws.ys.copy_from_slice(&ws.y);
            for j in 0..stage {
                let a = tab.a[stage][j];
                for (y, u) in ws.ys.iter_mut().zip(&ws.u[j]) {
                    *y += a * u;
                }
            }
            if ws.ys.iter().any(|v| !v.is_finite()) {
                return Ok(f64::INFINITY);
            }
            match sys.rhs(t + tab.alpha[stage] * h, &ws.ys, &mut ws.fs) {
                Ok(()) => {}
                // A stage outside the valid region (e.g. near θ = ±π/2) is a failed attempt.
                Err(e @ SimError::Kernel { .. }) => {
                    ws.stage_error = Some(e);
                    return Ok(f64::INFINITY);
                }
                Err(e) => return Err(e),
            }
            stats.rhs_evaluations += 1;
        }
        let (done, rest) = ws.u.split_at_mut(stage);
        let ui = &mut rest[0];
        ui.copy_from_slice(&ws.fs);
        let hd = h * tab.d[stage];
        if hd != 0.0 {
            for (x, d) in ui.iter_mut().zip(&ws.ft) {
                *x += hd * d;
            }
        }
        for (j, uj) in done.iter().enumerate() {
            let c = tab.c[stage][j] / h;
            for (x, u) in ui.iter_mut().zip(uj) {
                *x += c * u;
            }
        }
        lu_solve_transposed(&ws.w, s, &ws.piv, &mut ui[..s]);
        if ws.lu_scale != 1.0 {
            for x in &mut ui[..s] {
                *x *= ws.lu_scale;
            }
        }
        for i in s..n {
            ui[i] *= ws.diag_inv[i];
        }
    }
    let mut acc = 0.0;
    for i in 0..n {
        let mut y1 = ws.y[i];
        let mut e = 0.0;
        for s in 0..tab.stages {
            y1 += tab.m[s] * ws.u[s][i];
            e += tab.e[s] * ws.u[s][i];
        }
        ws.y1[i] = y1;
        ws.err[i] = e;
        let sc = atol + rtol * ws.y[i].abs().max(y1.abs());
        acc += (e / sc) * (e / sc);
    }
    Ok((acc / n as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transformed_tableau_reproduces_the_original_coefficients() {
        let t = Tableau::ros34pw2();
        let mut g = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                g[i][j] = if i == j { GAMMA } else { GAMMA_OFF[i][j] };
            }
        }
        for i in 0..4 {
            for j in 0..4 {
                // A Γ = α and mᵀ Γ = bᵀ
                let ag: f64 = (0..4).map(|k| t.a[i][k] * g[k][j]).sum();
                assert!((ag - ALPHA[i][j]).abs() < 1e-14, "A Γ [{i},{j}]");
            }
            let mg: f64 = (0..4).map(|k| t.m[k] * g[k][i]).sum();
            assert!((mg - B[i]).abs() < 1e-14, "m Γ [{i}]");
        }
        // order conditions of the underlying method: Σ b = 1, Σ b̂ = 1
        assert!((B.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((B_HAT.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((t.alpha[1] - 0.871_733_043_016_918).abs() < 1e-15);
    }
}
