//! The closed loop's kernels as the certificate evaluates them: in f64, with the radius
//! of their interval enclosure at the same point, and packed into the symmetric parts and
//! Jacobians of the virtual systems (eqs 35 and 49).

use generated::vehicle::ControlGains;
use kernel_api::KernelId;
use nalgebra::DMatrix;

use super::{ProofNote, SolverCall, comparison};
use crate::VerifyError;
use crate::verified;

pub(super) struct Context {
    pub(super) model: sim::model::Model,
    pub(super) facts: kernel_api::StructuralFacts,
    pub(super) nt: usize,
    pub(super) theta: Vec<f64>,
    pub(super) gains: ControlGains,
    pub(super) vm: [f64; 6],
    pub(super) theta_max: f64,
    pub(super) inertia: [f64; 36],
    pub(super) hidden: Vec<String>,
    pub(super) calls: Vec<SolverCall>,
    pub(super) proofs: Vec<ProofNote>,
    /// The sampled `RᵀR = I` check: `(passed, what was checked)`.
    pub(super) rotation: (bool, String),
}

/// Frobenius norm (≥ the 2-norm) of the distance from the f64 values `f` to the ends of
/// their enclosures, rounded up: how far the exact matrix can lie from the computed one.
pub(crate) fn enclosure_radius(f: &[f64], enclosure: &[kernel_api::Interval]) -> f64 {
    let sum: f64 = f
        .iter()
        .zip(enclosure)
        .map(|(x, iv)| {
            let d = comparison::up((iv.hi - x).max(x - iv.lo).max(0.0));
            if d.is_nan() { f64::INFINITY } else { d * d }
        })
        .sum();
    comparison::up(sum.sqrt())
}

impl Context {
    /// A kernel in f64 and the radius of its interval enclosure at the same point (`None`:
    /// the kernel has no interval version or it is not finite there).
    pub(super) fn kernel_enclosed(
        &self,
        name: KernelId,
        pitch: f64,
        inputs: &[(&'static str, &[f64])],
    ) -> Result<(Vec<f64>, Option<f64>), VerifyError> {
        let f = self.kernel(name, pitch, inputs)?;
        let boxes: Vec<Vec<kernel_api::Interval>> = inputs
            .iter()
            .map(|(_, x)| x.iter().map(|&v| kernel_api::Interval::point(v)).collect())
            .collect();
        let named: Vec<(&'static str, &[kernel_api::Interval])> = inputs
            .iter()
            .zip(&boxes)
            .map(|((n, _), b)| (*n, b.as_slice()))
            .collect();
        let radius = self
            .model
            .eval_kernel_interval(name, &named)
            .ok()
            .map(|e| enclosure_radius(&f, &e))
            .filter(|r| r.is_finite());
        Ok((f, radius))
    }

    /// How far the exact metric `blockdiag(I₆, M(Θ), extra)` can lie from the f64 one (M by
    /// the interval `inertia` kernel, each `1/γ` by one rounding); `None`: not enclosed.
    pub(super) fn metric_radius(&self, extra_diagonal: &[f64]) -> Option<f64> {
        let params: Vec<kernel_api::Interval> = self
            .theta
            .iter()
            .map(|&v| kernel_api::Interval::point(v))
            .collect();
        let m = self
            .model
            .eval_kernel_interval(KernelId::Inertia, &[("params", &params)])
            .ok()?;
        let r_m = enclosure_radius(&self.inertia, &m);
        let r_extra = extra_diagonal
            .iter()
            .fold(0.0f64, |a, e| a.max(e.abs() * verified::UNIT_ROUNDOFF));
        Some(comparison::up(r_m + r_extra)).filter(|r| r.is_finite())
    }

    /// The symmetric parts at the vertices `verts` by `eval` (values and enclosure radii),
    /// with the metric's radius: the radii are empty when any kernel has no enclosure.
    pub(super) fn enclosed_parts(
        &self,
        verts: &[[f64; 6]],
        extra_diagonal: &[f64],
        eval: impl Fn(&Context, &[f64; 6]) -> Result<(Vec<f64>, Option<f64>), VerifyError>,
    ) -> Result<(Vec<DMatrix<f64>>, verified::Radii), VerifyError> {
        let n = 12 + extra_diagonal.len();
        let mut syms = Vec::with_capacity(verts.len());
        let mut radii = Some(Vec::with_capacity(verts.len()));
        for v in verts {
            let (f, r) = eval(self, v)?;
            syms.push(mat(n, &f));
            radii = radii.zip(r).map(|(mut all, r)| {
                all.push(r);
                all
            });
        }
        let enclosed = radii.zip(self.metric_radius(extra_diagonal));
        Ok(match enclosed {
            Some((sym, metric)) => (syms, verified::Radii { sym, metric }),
            None => (syms, verified::Radii::default()),
        })
    }

    pub(super) fn kernel(
        &self,
        name: KernelId,
        pitch: f64,
        inputs: &[(&'static str, &[f64])],
    ) -> Result<Vec<f64>, VerifyError> {
        Ok(self.model.eval_kernel(name, pitch, inputs)?)
    }

    /// `sym(J1)`, eq (36).
    pub(super) fn j1_sym(&self, nu: &[f64; 6]) -> Result<Vec<f64>, VerifyError> {
        Ok(self.j1_sym_enclosed(nu)?.0)
    }

    /// `sym(J1)` and the radius of its interval enclosure.
    pub(super) fn j1_sym_enclosed(
        &self,
        nu: &[f64; 6],
    ) -> Result<(Vec<f64>, Option<f64>), VerifyError> {
        let g = &self.gains;
        self.kernel_enclosed(
            KernelId::VirtualJacobianIdealSym,
            0.0,
            &[
                ("nu", nu),
                ("kp", &g.kp),
                ("kd", &g.kd),
                ("params", &self.theta),
            ],
        )
    }

    /// `J1`, eq (35).
    pub(super) fn j1(&self, eta2: &[f64; 3], nu: &[f64; 6]) -> Result<Vec<f64>, VerifyError> {
        let g = &self.gains;
        self.kernel(
            KernelId::VirtualJacobianIdeal,
            eta2[1],
            &[
                ("eta2", eta2),
                ("nu", nu),
                ("kp", &g.kp),
                ("kd", &g.kd),
                ("params", &self.theta),
            ],
        )
    }

    /// `sym(J2)`, eq (50).
    pub(super) fn j2_sym(
        &self,
        nu: &[f64; 6],
        k_theta: &[f64],
        z: &[f64],
    ) -> Result<Vec<f64>, VerifyError> {
        Ok(self.j2_sym_enclosed(nu, k_theta, z)?.0)
    }

    /// `sym(J2)` and the radius of its interval enclosure.
    pub(super) fn j2_sym_enclosed(
        &self,
        nu: &[f64; 6],
        k_theta: &[f64],
        z: &[f64],
    ) -> Result<(Vec<f64>, Option<f64>), VerifyError> {
        let g = &self.gains;
        self.kernel_enclosed(
            KernelId::VirtualJacobianAdaptiveSym,
            0.0,
            &[
                ("nu", nu),
                ("kp", &g.kp),
                ("kd", &g.kd),
                ("k_theta", k_theta),
                ("z", z),
                ("params", &self.theta),
            ],
        )
    }

    /// `J2`, eq (49).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn j2(
        &self,
        eta2: &[f64; 3],
        nu: &[f64; 6],
        nu_r: &[f64; 6],
        a_r: &[f64; 6],
        k_theta: &[f64],
        z: &[f64],
    ) -> Result<Vec<f64>, VerifyError> {
        let g = &self.gains;
        self.kernel(
            KernelId::VirtualJacobianAdaptive,
            eta2[1],
            &[
                ("eta2", eta2),
                ("nu", nu),
                ("nu_r", nu_r),
                ("a_r", a_r),
                ("kp", &g.kp),
                ("kd", &g.kd),
                ("k_theta", k_theta),
                ("z", z),
                ("params", &self.theta),
            ],
        )
    }

    /// `Φ(η₂, v, a)`, eqs (22)-(25).
    pub(super) fn plant_regressor(
        &self,
        eta2: &[f64; 3],
        nu: &[f64; 6],
        accel: &[f64; 6],
    ) -> Result<Vec<f64>, VerifyError> {
        self.kernel(
            KernelId::PlantRegressor,
            eta2[1],
            &[("eta2", eta2), ("nu", nu), ("accel", accel)],
        )
    }

    /// The packed upper triangle of a memory matrix, as the kernels take it.
    pub(super) fn pack_memory(&self, zm: &DMatrix<f64>) -> Vec<f64> {
        let l = self.model.layout();
        let mut z = vec![0.0; self.nt * (self.nt + 1) / 2];
        for i in 0..self.nt {
            for j in i..self.nt {
                z[l.memory_index(i, j)] = zm[(i, j)];
            }
        }
        z
    }
}

fn interpret(status: &str) -> String {
    match status {
        "Solved" => "value used as a starting point; the rate is re-derived exactly and proved by the verified test".into(),
        "AlmostSolved" => "flagged (reduced accuracy); value used only as a starting point, then re-checked and proved".into(),
        _ => "no answer: not used".into(),
    }
}

pub(super) fn record_call(ctx: &mut Context, purpose: &str, status: &str, iterations: u32) {
    ctx.calls.push(SolverCall {
        purpose: purpose.into(),
        status: status.into(),
        iterations,
        interpretation: interpret(status),
    });
}

/// A square `n × n` matrix from its row-major entries.
pub(super) fn mat(n: usize, flat: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(n, n, flat)
}
