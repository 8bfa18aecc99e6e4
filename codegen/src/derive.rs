//! Derivation of every kernel the toolkit needs from a parsed [`Model`]: kinematics,
//! dynamics, regressors (as `∂/∂Θ` with the linearity check), filtered-regressor
//! signals, controllers, closed loops and their Jacobians, and the generalized
//! Jacobians of the virtual systems with their symmetric parts.
//!
//! Structure is used instead of generic algebra: `R⁻¹ = Rᵀ`, the model's closed-form
//! `T⁻¹` (checked numerically here), a diagonal `M` with reciprocals, and `J̇·x` as one
//! directional derivative along `η̇₂ = T(η₂) v₂`.

use std::collections::HashMap;

use crate::emit::{Kernel, KernelInput};
use crate::eval::Tape;
use crate::expr::{Arena, NodeId};
use crate::model::{Model, Trajectory};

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

/// Layout of the adaptive closed-loop state vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdaptiveLayout {
    /// Number of identified parameters.
    pub n_theta: usize,
    /// Number of distinct filtered signals.
    pub n_signals: usize,
    /// Offset of `θ̂`.
    pub theta_hat: usize,
    /// Offset of `τ_f`.
    pub tau_f: usize,
    /// Offset of the velocity filter `w`.
    pub velocity_filter: usize,
    /// Offset of the signal filters.
    pub signals: usize,
    /// Offset of the packed upper triangle of `Z`.
    pub memory: usize,
    /// Offset of `q`.
    pub memory_q: usize,
    /// Total length.
    pub len: usize,
}

impl AdaptiveLayout {
    fn new(n_theta: usize, n_signals: usize) -> Self {
        let theta_hat = 12;
        let tau_f = theta_hat + n_theta;
        let velocity_filter = tau_f + 6;
        let signals = velocity_filter + 6;
        let memory = signals + n_signals;
        let memory_q = memory + n_theta * (n_theta + 1) / 2;
        let len = memory_q + n_theta;
        AdaptiveLayout {
            n_theta,
            n_signals,
            theta_hat,
            tau_f,
            velocity_filter,
            signals,
            memory,
            memory_q,
            len,
        }
    }

    /// Index of `Z[i][j]` in the packed upper triangle (row-major, `i ≤ j`).
    pub fn packed(n: usize, i: usize, j: usize) -> usize {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        i * n - i * (i + 1) / 2 + j
    }
}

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

/// Derive every kernel of the model.
pub fn derive(m: &Model) -> Result<Derived, DeriveError> {
    check_inverse(m)?;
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
    let mut b = Builder {
        a: m.arena.clone(),
        m,
    };
    let pos_names: Vec<String> = m.position.iter().map(|&s| b.a.describe(s)).collect();
    let vel_names: Vec<String> = m.velocity.iter().map(|&s| b.a.describe(s)).collect();
    let nt = m.theta.len();
    let eta = m.position.clone();
    let eta2 = eta[3..6].to_vec();
    let nu = m.velocity.clone();
    let theta = m.theta.clone();

    let tau = b.syms(&(1..=6).map(|i| format!("tau{i}")).collect::<Vec<_>>())?;
    let accel = b.named("", &vel_names, "_dot")?;
    let nu_r = b.named("", &vel_names, "_r")?;
    let a_r = b.named("", &vel_names, "_r_dot")?;
    let eta_d = b.named("", &pos_names, "_d")?;
    let deta_d = b.named("", &pos_names, "_d_dot")?;
    let ddeta_d = b.named("", &pos_names, "_d_ddot")?;
    let traj: Vec<NodeId> = eta_d
        .iter()
        .chain(&deta_d)
        .chain(&ddeta_d)
        .copied()
        .collect();
    let kp = b.named("kp_", &pos_names, "")?;
    let kd = b.named("kd_", &vel_names, "")?;
    let xvec = b.syms(&(0..6).map(|i| format!("x_{i}")).collect::<Vec<_>>())?;

    let rot = m.rotation.clone();
    let rot_t = transpose(&rot, 3, 3);
    let jac = b.block_diag(&rot, &m.euler_rate);
    let jac_inv = b.block_diag(&rot_t, &m.euler_rate_inverse);
    let jac_t = transpose(&jac, 6, 6);

    // J̇(η₂, η̇₂)·x: directional derivative of J(η₂)x along η̇₂ = T(η₂) v₂.
    let jx = b.matvec(&jac, &xvec);
    let eta2_dot = b.matvec(&m.euler_rate, &nu[3..6]);
    let seeds: HashMap<NodeId, NodeId> =
        eta2.iter().copied().zip(eta2_dot.iter().copied()).collect();
    let jdot_x = b.a.derivative(&jx, &seeds);
    let jdot_times = |b: &mut Builder, v: &[NodeId]| -> Vec<NodeId> {
        let map: HashMap<NodeId, NodeId> = xvec.iter().copied().zip(v.iter().copied()).collect();
        b.a.substitute(&jdot_x, &map)
    };

    // M⁻¹ by a symbolic LDLᵀ (the six reciprocals for a diagonal M).
    let m_inv = crate::rigid_body::symmetric_inverse(&mut b.a, &m.inertia, 6);

    // Dynamics pieces.
    let c_nu = b.matvec(&m.coriolis, &nu);
    let d_nu = b.matvec(&m.damping, &nu);
    let g = m.restoring.clone();
    let tc = m.disturbance.clone();

    // Plant right-hand side, eqs (11)-(12).
    let eta_dot = b.matvec(&jac, &nu);
    let force = b.add_vec(&[
        (&tau, 1.0),
        (&c_nu, -1.0),
        (&d_nu, -1.0),
        (&g, -1.0),
        (&tc, -1.0),
    ]);
    let nu_dot = b.matvec(&m_inv, &force);
    let plant_rhs: Vec<NodeId> = eta_dot.iter().chain(&nu_dot).copied().collect();

    // Regressors, eqs (22)-(25) and (37): ∂/∂Θ with the linearity check.
    let regressor =
        |b: &mut Builder, vel: &[NodeId], acc: &[NodeId]| -> Result<Vec<NodeId>, DeriveError> {
            let ma = b.matvec(&m.inertia, acc);
            let cv = b.matvec(&m.coriolis, vel);
            let dv = b.matvec(&m.damping, vel);
            let rows = b.add_vec(&[(&ma, 1.0), (&cv, 1.0), (&dv, 1.0), (&g, 1.0), (&tc, 1.0)]);
            let mut phi = Vec::with_capacity(6 * nt);
            for (r, &row) in rows.iter().enumerate() {
                let (coeffs, rest) =
                    b.a.linear_coefficients(row, &theta)
                        .map_err(|e| DeriveError::NonLinear {
                            file: m.file.clone(),
                            parameter: m.theta_names[e.symbol_index].clone(),
                            row: r,
                            coefficient: e.coefficient.clone(),
                            culprits: e.culprits.join(", "),
                        })?;
                if !b.a.is_zero(rest) {
                    return Err(DeriveError::NotParameterized {
                        file: m.file.clone(),
                        row: r,
                        rest: b.a.describe(rest),
                    });
                }
                phi.extend(coeffs);
            }
            Ok(phi)
        };
    let phi_plant = regressor(&mut b, &nu, &accel)?;
    let phi_ctrl = regressor(&mut b, &nu_r, &a_r)?;

    // Filtered regressor: constant acceleration coefficients plus distinct signals.
    let mut signals: Vec<NodeId> = Vec::new();
    let mut filtered = Vec::with_capacity(6 * nt);
    for (k, &entry) in phi_plant.iter().enumerate() {
        let (acc_c, rest) = b.a.linear_coefficients(entry, &accel).map_err(|_| {
            DeriveError::StateDependentAcceleration {
                file: m.file.clone(),
                row: k / nt,
                col: k % nt,
            }
        })?;
        let mut acceleration = [0.0; 6];
        for (i, &c) in acc_c.iter().enumerate() {
            match b.a.as_const(c) {
                Some(v) => acceleration[i] = v,
                None => {
                    return Err(DeriveError::StateDependentAcceleration {
                        file: m.file.clone(),
                        row: k / nt,
                        col: k % nt,
                    });
                }
            }
        }
        let signal = if b.a.is_zero(rest) {
            None
        } else {
            let (c, unit) = b.a.split_coefficient(rest);
            let idx = match signals.iter().position(|&s| s == unit) {
                Some(i) => i,
                None => {
                    signals.push(unit);
                    signals.len() - 1
                }
            };
            Some((idx, c))
        };
        filtered.push(FilteredEntry {
            acceleration,
            signal,
        });
    }
    let ns = signals.len();
    let layout = AdaptiveLayout::new(nt, ns);
    let signal_descriptions = signals.iter().map(|&s| b.a.describe(s)).collect();

    // Controllers (docs/model.md reading of eqs 28-31).
    let err = b.add_vec(&[(&eta, 1.0), (&eta_d, -1.0)]);
    let kp_e = b.hadamard(&kp, &err);
    let etar_dot = b.add_vec(&[(&deta_d, 1.0), (&kp_e, -1.0)]);
    let v_r = b.matvec(&jac_inv, &etar_dot);
    let eta_dot_err = b.add_vec(&[(&eta_dot, 1.0), (&deta_d, -1.0)]);
    let kp_ed = b.hadamard(&kp, &eta_dot_err);
    let etar_ddot = b.add_vec(&[(&ddeta_d, 1.0), (&kp_ed, -1.0)]);
    let jdot_vr = jdot_times(&mut b, &v_r);
    let inner = b.add_vec(&[(&etar_ddot, 1.0), (&jdot_vr, -1.0)]);
    let vr_dot = b.matvec(&jac_inv, &inner);
    let s = b.add_vec(&[(&nu, 1.0), (&v_r, -1.0)]);
    let jt_e = b.matvec(&jac_t, &err);
    let kd_s = b.hadamard(&kd, &s);
    let m_ar = b.matvec(&m.inertia, &vr_dot);
    let c_vr = b.matvec(&m.coriolis, &v_r);
    let d_vr = b.matvec(&m.damping, &v_r);
    let tau_ideal = b.add_vec(&[
        (&m_ar, 1.0),
        (&c_vr, 1.0),
        (&d_vr, 1.0),
        (&g, 1.0),
        (&tc, 1.0),
        (&jt_e, -1.0),
        (&kd_s, -1.0),
    ]);
    let ref_map: HashMap<NodeId, NodeId> = nu_r
        .iter()
        .copied()
        .zip(v_r.iter().copied())
        .chain(a_r.iter().copied().zip(vr_dot.iter().copied()))
        .collect();
    let phi_ctrl_cl = b.a.substitute(&phi_ctrl, &ref_map);
    let phi_theta = b.matvec(&phi_ctrl_cl, &theta);
    let tau_adaptive = b.add_vec(&[(&phi_theta, 1.0), (&jt_e, -1.0), (&kd_s, -1.0)]);

    // Ideal closed loop: v̇ = v̇_r + M⁻¹(τ − M v̇_r − C v − D v − G − τ_c), exact and cheaper.
    let resid = b.add_vec(&[
        (&tau_ideal, 1.0),
        (&m_ar, -1.0),
        (&c_nu, -1.0),
        (&d_nu, -1.0),
        (&g, -1.0),
        (&tc, -1.0),
    ]);
    let minv_resid = b.matvec(&m_inv, &resid);
    let nu_dot_ideal = b.add_vec(&[(&vr_dot, 1.0), (&minv_resid, 1.0)]);
    let ideal_rhs: Vec<NodeId> = eta_dot.iter().chain(&nu_dot_ideal).copied().collect();
    let ideal_state: Vec<NodeId> = eta.iter().chain(&nu).copied().collect();
    let ideal_jac = b.a.jacobian(&ideal_rhs, &ideal_state);

    // Adaptive closed loop.
    let theta_hat = b.named("hat_", &m.theta_names, "")?;
    let tau_f = b.syms(&(1..=6).map(|i| format!("tau_f{i}")).collect::<Vec<_>>())?;
    let w_f = b.named("wf_", &vel_names, "")?;
    let sig = b.syms(&(0..ns).map(|i| format!("sig_{i}")).collect::<Vec<_>>())?;
    let mut z_names = Vec::new();
    for i in 0..nt {
        for j in i..nt {
            z_names.push(format!("z_{i}_{j}"));
        }
    }
    let z = b.syms(&z_names)?;
    let q_mem = b.named("qmem_", &m.theta_names, "")?;
    let gamma = b.named("gamma_", &m.theta_names, "")?;
    let k_theta = b.named("ktheta_", &m.theta_names, "")?;
    let lambda_f = b.syms(&["lambda_f".to_string()])?[0];
    let inv_eps = b.syms(&["inv_eps_m".to_string()])?[0];
    let z_full: Vec<NodeId> = (0..nt * nt)
        .map(|k| z[AdaptiveLayout::packed(nt, k / nt, k % nt)])
        .collect();

    let hat_map: HashMap<NodeId, NodeId> = theta
        .iter()
        .copied()
        .zip(theta_hat.iter().copied())
        .collect();
    let tau_a = b.a.substitute(&tau_adaptive, &hat_map);
    let force_a = b.add_vec(&[
        (&tau_a, 1.0),
        (&c_nu, -1.0),
        (&d_nu, -1.0),
        (&g, -1.0),
        (&tc, -1.0),
    ]);
    let nu_dot_a = b.matvec(&m_inv, &force_a);
    let phi_t = transpose(&phi_ctrl_cl, 6, nt);
    let phi_t_s = b.matvec(&phi_t, &s);
    let z_hat = b.matvec(&z_full, &theta_hat);
    let beta = b.add_vec(&[(&z_hat, 1.0), (&q_mem, -1.0)]);
    let k_beta = b.hadamard(&k_theta, &beta);
    let upd = b.add_vec(&[(&phi_t_s, 1.0), (&k_beta, 1.0)]);
    let g_upd = b.hadamard(&gamma, &upd);
    let theta_hat_dot: Vec<NodeId> = g_upd.iter().map(|&x| b.a.neg(x)).collect();
    let lf = |b: &mut Builder, target: &[NodeId], state: &[NodeId]| -> Vec<NodeId> {
        let d = b.add_vec(&[(target, 1.0), (state, -1.0)]);
        d.iter().map(|&x| b.a.mul(lambda_f, x)).collect()
    };
    let tau_f_dot = lf(&mut b, &tau_a, &tau_f);
    let w_dot = lf(&mut b, &nu, &w_f);
    let sig_dot = lf(&mut b, &signals, &sig);
    let acc_f = lf(&mut b, &nu, &w_f);
    let assemble =
        |b: &mut Builder, sig_state: &[NodeId], acc_filtered: &[NodeId]| -> Vec<NodeId> {
            filtered
                .iter()
                .map(|e| {
                    let mut terms: Vec<(NodeId, f64)> = e
                        .acceleration
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| **c != 0.0)
                        .map(|(k, &c)| (acc_filtered[k], c))
                        .collect();
                    if let Some((idx, c)) = e.signal {
                        terms.push((sig_state[idx], c));
                    }
                    b.a.linear_combination(&terms, 0.0)
                })
                .collect()
        };
    let phi_f = assemble(&mut b, &sig, &acc_f);
    let mut z_dot = Vec::with_capacity(z.len());
    let mut gram = Vec::with_capacity(z.len());
    for i in 0..nt {
        for j in i..nt {
            let rows: Vec<usize> = (0..6)
                .filter(|&r| !b.a.is_zero(phi_f[r * nt + i]) && !b.a.is_zero(phi_f[r * nt + j]))
                .collect();
            let prods: Vec<NodeId> = rows
                .into_iter()
                .map(|r| b.a.mul(phi_f[r * nt + i], phi_f[r * nt + j]))
                .collect();
            let sum = b.a.sum(&prods);
            gram.push(sum);
            let d = b.a.sub(sum, z[AdaptiveLayout::packed(nt, i, j)]);
            z_dot.push(b.a.mul(inv_eps, d));
        }
    }
    let phi_f_t = transpose(&phi_f, 6, nt);
    let phi_f_tau = b.matvec(&phi_f_t, &tau_f);
    let q_dot: Vec<NodeId> = (0..nt)
        .map(|i| {
            let d = b.a.sub(phi_f_tau[i], q_mem[i]);
            b.a.mul(inv_eps, d)
        })
        .collect();
    let adaptive_state: Vec<NodeId> = eta
        .iter()
        .chain(&nu)
        .chain(&theta_hat)
        .chain(&tau_f)
        .chain(&w_f)
        .chain(&sig)
        .chain(&z)
        .chain(&q_mem)
        .copied()
        .collect();
    let adaptive_rhs: Vec<NodeId> = eta_dot
        .iter()
        .chain(&nu_dot_a)
        .chain(&theta_hat_dot)
        .chain(&tau_f_dot)
        .chain(&w_dot)
        .chain(&sig_dot)
        .chain(&z_dot)
        .chain(&q_dot)
        .copied()
        .collect();
    debug_assert_eq!(adaptive_rhs.len(), layout.len);
    // The same loop when the plant receives an applied force (thrusters: allocated and
    // saturated) instead of the controller's τ: plant and torque filter take `tau_applied`,
    // so the identity Φ_f Θ = τ_f still holds.
    let tau_in = b.syms(
        &(1..=6)
            .map(|i| format!("tau_applied{i}"))
            .collect::<Vec<_>>(),
    )?;
    let force_in = b.add_vec(&[
        (&tau_in, 1.0),
        (&c_nu, -1.0),
        (&d_nu, -1.0),
        (&g, -1.0),
        (&tc, -1.0),
    ]);
    let nu_dot_in = b.matvec(&m_inv, &force_in);
    let tau_f_dot_in = lf(&mut b, &tau_in, &tau_f);
    let mut adaptive_rhs_applied = adaptive_rhs.clone();
    adaptive_rhs_applied[6..12].copy_from_slice(&nu_dot_in);
    adaptive_rhs_applied[layout.tau_f..layout.tau_f + 6].copy_from_slice(&tau_f_dot_in);
    let n_stiff = 12 + nt;
    let stiff_jac =
        b.a.jacobian(&adaptive_rhs[..n_stiff], &adaptive_state[..n_stiff]);

    // Virtual systems (32)/(46), metric-weighted, differentiated with respect to ξ.
    let xi_eta = b.named("xi_", &pos_names, "")?;
    let xi_nu = b.named("xi_", &vel_names, "")?;
    let xi_theta = b.named("xi_", &m.theta_names, "")?;
    let virtual_parts = |b: &mut Builder| -> (Vec<NodeId>, Vec<NodeId>) {
        let j_xi = b.matvec(&jac, &xi_nu);
        let e_xi = b.add_vec(&[(&eta, 1.0), (&xi_eta, -1.0)]);
        let kp_exi = b.hadamard(&kp, &e_xi);
        let f1 = b.add_vec(&[(&j_xi, 1.0), (&kp_exi, 1.0)]);
        let c_xi = b.matvec(&m.coriolis, &xi_nu);
        let d_xi = b.matvec(&m.damping, &xi_nu);
        let s_xi = b.add_vec(&[(&nu, 1.0), (&xi_nu, -1.0)]);
        let kd_sxi = b.hadamard(&kd, &s_xi);
        let jt_exi = b.matvec(&jac_t, &e_xi);
        let f2 = b.add_vec(&[
            (&c_xi, -1.0),
            (&d_xi, -1.0),
            (&g, -1.0),
            (&tc, -1.0),
            (&tau, 1.0),
            (&kd_sxi, 1.0),
            (&jt_exi, 1.0),
        ]);
        (f1, f2)
    };
    let (f1, f2) = virtual_parts(&mut b);
    let xi1: Vec<NodeId> = xi_eta.iter().chain(&xi_nu).copied().collect();
    let v1: Vec<NodeId> = f1.iter().chain(&f2).copied().collect();
    let j1 = b.a.jacobian(&v1, &xi1);
    let j1_sym = b.symmetric_part(&j1, 12);
    let dtheta = b.add_vec(&[(&xi_theta, 1.0), (&theta, -1.0)]);
    let phi_dtheta = b.matvec(&phi_ctrl, &dtheta);
    let f2a = b.add_vec(&[(&f2, 1.0), (&phi_dtheta, -1.0)]);
    let phi_ctrl_t = transpose(&phi_ctrl, 6, nt);
    let s_xi = b.add_vec(&[(&nu, 1.0), (&xi_nu, -1.0)]);
    let phit_sxi = b.matvec(&phi_ctrl_t, &s_xi);
    let z_dth = b.matvec(&z_full, &dtheta);
    let kz_dth = b.hadamard(&k_theta, &z_dth);
    let f3 = b.add_vec(&[(&phit_sxi, -1.0), (&kz_dth, -1.0)]);
    let xi2: Vec<NodeId> = xi1.iter().chain(&xi_theta).copied().collect();
    let v2: Vec<NodeId> = f1.iter().chain(&f2a).chain(&f3).copied().collect();
    let n2 = 12 + nt;
    let j2 = b.a.jacobian(&v2, &xi2);
    let j2_sym = b.symmetric_part(&j2, n2);

    // Kernel catalogue.
    let i_eta = || input("eta", "position and attitude `η = [x y z φ θ ψ]`", &eta);
    let i_eta2 = || input("eta2", "attitude `η₂ = [φ θ ψ]` (ZYX Euler angles)", &eta2);
    let i_nu = || input("nu", "body velocity `v = [u v w p q r]`", &nu);
    let i_theta = || {
        input(
            "params",
            "parameter vector Θ (true values, or the estimate θ̂)",
            &theta,
        )
    };
    let i_traj = || input("traj", "desired trajectory `[η_d, η̇_d, η̈_d]`", &traj);
    let i_kp = || input("kp", "diagonal of the position gain `K_p`", &kp);
    let i_kd = || input("kd", "diagonal of the velocity gain `K_D`", &kd);
    let i_kt = || input("k_theta", "diagonal of `K_θ`", &k_theta);
    let i_z = || {
        input(
            "z",
            "memory `Z`, packed upper triangle (row-major, i ≤ j)",
            &z,
        )
    };
    let i_nu_r = || input("nu_r", "reference velocity `v_r`", &nu_r);
    let i_a_r = || input("a_r", "reference acceleration `v̇_r`", &a_r);
    let mut kernels = vec![
        kernel(
            "rotation",
            "Rotation `R(η₂)` from body to earth frame.",
            "eq (14), docs/model.md reading",
            vec![i_eta2()],
            3,
            3,
            rot.clone(),
        ),
        kernel(
            "euler_rate",
            "Euler-angle rate matrix `T(η₂)`.",
            "eq (15)",
            vec![i_eta2()],
            3,
            3,
            m.euler_rate.clone(),
        ),
        kernel(
            "euler_rate_inverse",
            "Closed-form `T⁻¹(η₂)`.",
            "eq (15), inverted",
            vec![i_eta2()],
            3,
            3,
            m.euler_rate_inverse.clone(),
        ),
        kernel(
            "kinematic_jacobian",
            "Kinematic transformation `J(η₂) = blockdiag(R, T)`.",
            "eq (13)",
            vec![i_eta2()],
            6,
            6,
            jac.clone(),
        ),
        kernel(
            "kinematic_jacobian_inverse",
            "`J⁻¹(η₂) = blockdiag(Rᵀ, T⁻¹)`.",
            "eq (13), inverted by structure",
            vec![i_eta2()],
            6,
            6,
            jac_inv.clone(),
        ),
        kernel(
            "kinematic_jacobian_dot_times",
            "`J̇(η₂, η̇₂)·x` with `η̇₂ = T(η₂) v₂`, one directional derivative.",
            "eq (30)",
            vec![i_eta2(), i_nu(), input("x", "the vector multiplied", &xvec)],
            6,
            1,
            jdot_x.clone(),
        ),
        kernel(
            "inertia",
            "Inertia matrix `M` including added mass.",
            "eq (16)",
            vec![i_theta()],
            6,
            6,
            m.inertia.clone(),
        ),
        kernel(
            "inertia_inverse",
            "`M⁻¹` (symbolic LDLᵀ of `M`; the reciprocals of the diagonal when `M` is diagonal).",
            "eq (16)",
            vec![i_theta()],
            6,
            6,
            m_inv.clone(),
        ),
        kernel(
            "coriolis",
            "Coriolis and centripetal matrix `C(v)`.",
            "eq (17)",
            vec![i_nu(), i_theta()],
            6,
            6,
            m.coriolis.clone(),
        ),
        kernel(
            "damping",
            "Hydrodynamic damping `D(v)`.",
            "eq (18)",
            vec![i_nu(), i_theta()],
            6,
            6,
            m.damping.clone(),
        ),
        kernel(
            "restoring",
            "Restoring forces `G(η₂)`.",
            "eq (19)",
            vec![i_eta2(), i_theta()],
            6,
            1,
            g.clone(),
        ),
        kernel(
            "disturbance",
            "Current disturbance `τ_c(η₂) = Φ_c(η₂) Θ_c`.",
            "eqs (20)-(21)",
            vec![i_eta2(), i_theta()],
            6,
            1,
            tc.clone(),
        ),
        kernel(
            "plant_rhs",
            "Plant right-hand side `[η̇; v̇] = [J v; M⁻¹(τ − C v − D v − G − τ_c)]`.",
            "eqs (11)-(12)",
            vec![
                i_eta(),
                i_nu(),
                input("tau", "control forces and torques `τ`", &tau),
                i_theta(),
            ],
            12,
            1,
            plant_rhs,
        ),
        kernel(
            "plant_regressor",
            "Plant regressor `Φ(η₂, v, a)` with `Φ Θ = M a + C(v) v + D(v) v + G + τ_c`.",
            "eqs (22)-(25)",
            vec![
                i_eta2(),
                i_nu(),
                input("accel", "acceleration `a` (`v̇`)", &accel),
            ],
            6,
            nt,
            phi_plant.clone(),
        ),
        kernel(
            "controller_regressor",
            "Controller regressor `Φ(η₂, v, v_r, a_r)` with `Φ Θ = M a_r + C(v) v_r + D(v) v_r + G + τ_c`.",
            "eq (37)",
            vec![i_eta2(), i_nu(), i_nu_r(), i_a_r()],
            6,
            nt,
            phi_ctrl.clone(),
        ),
        kernel(
            "regressor_signals",
            "The distinct non-acceleration entries of the plant regressor, each low-pass filtered once for `Φ_f`.",
            "eqs (26)-(27)",
            vec![i_eta2(), i_nu()],
            ns,
            1,
            signals.clone(),
        ),
        kernel(
            "filtered_regressor",
            "Filtered regressor `Φ_f` assembled from the signal filters and the velocity filter (`f(s)[v̇] = λ_f (v − w)`).",
            "eq (27)",
            vec![
                input(
                    "signals",
                    "filtered signals (states of the signal filters)",
                    &sig,
                ),
                i_nu(),
                input("w", "velocity filter state `w`", &w_f),
                input("lambda_f", "filter gain `λ_f`", &[lambda_f]),
            ],
            6,
            nt,
            phi_f.clone(),
        ),
        kernel(
            "reference_velocity",
            "Reference velocity `v_r = J⁻¹(η̇_d − K_p e)`.",
            "eq (29), docs/model.md reading",
            vec![i_eta(), i_traj(), i_kp()],
            6,
            1,
            v_r.clone(),
        ),
        kernel(
            "reference_acceleration",
            "Reference acceleration `v̇_r = J⁻¹(η̈_r − J̇ v_r)`, `η̈_r = η̈_d − K_p(J v − η̇_d)`.",
            "eq (30), docs/model.md reading",
            vec![i_eta(), i_nu(), i_traj(), i_kp()],
            6,
            1,
            vr_dot.clone(),
        ),
        kernel(
            "ideal_control",
            "Ideal control law `τ = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀ e − K_D (v − v_r)`.",
            "eqs (28)-(31), docs/model.md reading",
            vec![i_eta(), i_nu(), i_traj(), i_kp(), i_kd(), i_theta()],
            6,
            1,
            tau_ideal.clone(),
        ),
        kernel(
            "adaptive_control",
            "Adaptive control law `τ = Φ(η₂, v, v_r, v̇_r) θ̂ − Jᵀ e − K_D (v − v_r)` (pass θ̂ as `params`).",
            "eq (38)",
            vec![i_eta(), i_nu(), i_traj(), i_kp(), i_kd(), i_theta()],
            6,
            1,
            tau_adaptive,
        ),
        kernel(
            "adaptive_law_terms",
            "Everything one step of the sampled adaptive controller needs, in one pass: `[τ; Φᵀ s; signals; Φ_fᵀΦ_f (packed upper triangle); Φ_fᵀ τ_f]` (the continuous law is `θ̂' = −Γ(Φᵀ s + K_θ(Z θ̂ − q))`, `ε_m Ż = Φ_fᵀΦ_f − Z`, `ε_m q̇ = Φ_fᵀ τ_f − q`, and every filter `ẋ = λ_f(input − x)`).",
            "eqs (38)-(41), docs/model.md exact form",
            vec![
                i_eta(),
                i_nu(),
                i_traj(),
                i_kp(),
                i_kd(),
                input("theta_hat", "the estimate θ̂", &theta_hat),
                input(
                    "filters",
                    "filter states `[τ_f; w; signal filters]`",
                    &tau_f
                        .iter()
                        .chain(&w_f)
                        .chain(&sig)
                        .copied()
                        .collect::<Vec<_>>(),
                ),
                input("lambda_f", "filter gain `λ_f`", &[lambda_f]),
            ],
            6 + 2 * nt + ns + gram.len(),
            1,
            tau_a
                .iter()
                .chain(&phi_t_s)
                .chain(&signals)
                .chain(&gram)
                .chain(&phi_f_tau)
                .copied()
                .collect(),
        ),
        kernel(
            "ideal_closed_loop_rhs",
            "Right-hand side of the ideal closed loop, state `[η; v]`.",
            "eqs (11)-(12) with (28)-(30)",
            vec![
                input("state", "`[η; v]`", &ideal_state),
                i_traj(),
                i_kp(),
                i_kd(),
                i_theta(),
            ],
            12,
            1,
            ideal_rhs,
        ),
        kernel(
            "ideal_closed_loop_jacobian",
            "Jacobian of the ideal closed loop with respect to `[η; v]`.",
            "eqs (11)-(12) with (28)-(30), differentiated",
            vec![
                input("state", "`[η; v]`", &ideal_state),
                i_traj(),
                i_kp(),
                i_kd(),
                i_theta(),
            ],
            12,
            12,
            ideal_jac,
        ),
        kernel(
            "adaptive_closed_loop_rhs",
            "Right-hand side of the adaptive closed loop: plant, controller, adaptive law with `β = Z θ̂ − q`, filters and memory.",
            "eqs (11)-(12), (38)-(41), docs/model.md exact form",
            vec![
                input(
                    "state",
                    "adaptive state (see `adaptive_layout`)",
                    &adaptive_state,
                ),
                i_traj(),
                i_kp(),
                i_kd(),
                input("gamma", "diagonal of `Γ`", &gamma),
                i_kt(),
                input("filter", "`[λ_f, 1/ε_m]`", &[lambda_f, inv_eps]),
                input("params", "true parameter vector Θ of the plant", &theta),
            ],
            layout.len,
            1,
            adaptive_rhs,
        ),
        kernel(
            "adaptive_closed_loop_rhs_applied",
            "Right-hand side of the adaptive closed loop when the plant receives an applied force `τ_applied` (allocated to thrusters and saturated) instead of the controller's `τ`; the torque filter takes the applied force too.",
            "eqs (11)-(12), (38)-(41) with actuators",
            vec![
                input(
                    "state",
                    "adaptive state (see `adaptive_layout`)",
                    &adaptive_state,
                ),
                i_traj(),
                i_kp(),
                i_kd(),
                input("gamma", "diagonal of `Γ`", &gamma),
                i_kt(),
                input("filter", "`[λ_f, 1/ε_m]`", &[lambda_f, inv_eps]),
                input("params", "true parameter vector Θ of the plant", &theta),
                input(
                    "tau_applied",
                    "the force and moment the plant receives",
                    &tau_in,
                ),
            ],
            layout.len,
            1,
            adaptive_rhs_applied,
        ),
        kernel(
            "adaptive_closed_loop_stiff_jacobian",
            "Jacobian of the stiff part `[η̇; v̇; θ̂']` of the adaptive closed loop with respect to `[η; v; θ̂]`.",
            "eqs (11)-(12), (38)-(39), differentiated",
            vec![
                input(
                    "state",
                    "adaptive state (see `adaptive_layout`)",
                    &adaptive_state,
                ),
                i_traj(),
                i_kp(),
                i_kd(),
                input("gamma", "diagonal of `Γ`", &gamma),
                i_kt(),
                input("params", "true parameter vector Θ of the plant", &theta),
            ],
            n_stiff,
            n_stiff,
            stiff_jac,
        ),
        kernel(
            "virtual_jacobian_ideal",
            "Generalized Jacobian `J1` of the ideal virtual system (metric `M1 = diag(I, M)`), ξ = [ξ_η; ξ_v].",
            "eqs (32)-(34)",
            vec![i_eta2(), i_nu(), i_kp(), i_kd(), i_theta()],
            12,
            12,
            j1,
        ),
        kernel(
            "virtual_jacobian_ideal_sym",
            "Symmetric part `(J1 + J1ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D)`.",
            "eq (36)",
            vec![i_nu(), i_kp(), i_kd(), i_theta()],
            12,
            12,
            j1_sym,
        ),
        kernel(
            "virtual_jacobian_adaptive",
            "Generalized Jacobian `J2` of the adaptive virtual system (metric `M2 = diag(I, M, Γ⁻¹)`), ξ = [ξ_η; ξ_v; ξ_θ].",
            "eqs (46)-(48)",
            vec![
                i_eta2(),
                i_nu(),
                i_nu_r(),
                i_a_r(),
                i_kp(),
                i_kd(),
                i_kt(),
                i_z(),
                i_theta(),
            ],
            n2,
            n2,
            j2,
        ),
        kernel(
            "virtual_jacobian_adaptive_sym",
            "Symmetric part `(J2 + J2ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D, sym(K_θ Z))`.",
            "eq (50)",
            vec![i_nu(), i_kp(), i_kd(), i_kt(), i_z(), i_theta()],
            n2,
            n2,
            j2_sym,
        ),
    ];
    kernels.retain(|k| k.rows * k.cols > 0);
    Ok(Derived {
        arena: b.a,
        kernels,
        filtered,
        signal_descriptions,
        layout,
    })
}

/// Kernel for a trajectory: `[η_d, η̇_d, η̈_d]` as functions of `t`.
pub fn derive_trajectory(t: &mut Trajectory) -> Kernel {
    let outputs = t.with_derivatives();
    kernel(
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
