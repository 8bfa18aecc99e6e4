//! The derivation by section of the paper, each a function returning the expressions it
//! derives. They run in this order (each node is created in the same order as before the
//! split, so the generated code is byte for byte the same): inputs, kinematics (13)–(15),
//! dynamics (11)–(12), (16)–(21), regressors (22)–(27), controllers (28)–(30) and (37),
//! the ideal closed loop, the adaptive law (38)–(43) and its closed loop, and the virtual
//! systems (32)–(36), (46)–(50).

use std::collections::HashMap;

use super::{AdaptiveLayout, Builder, DeriveError, FilteredEntry, transpose};
use crate::expr::NodeId;

/// The symbols the kernels take besides the model's own state and parameters.
pub(super) struct Inputs {
    /// Names of the position and attitude coordinates (`x … psi`).
    pub pos_names: Vec<String>,
    /// Names of the body velocities (`u … r`).
    pub vel_names: Vec<String>,
    /// `η`, the model's position and attitude.
    pub eta: Vec<NodeId>,
    /// `η₂ = [φ θ ψ]`.
    pub eta2: Vec<NodeId>,
    /// `v`, the model's body velocity.
    pub nu: Vec<NodeId>,
    /// `Θ`, the identified parameters.
    pub theta: Vec<NodeId>,
    /// `τ`, the control forces and torques.
    pub tau: Vec<NodeId>,
    /// `a = v̇` (the regressor's acceleration argument).
    pub accel: Vec<NodeId>,
    /// `v_r` and `v̇_r` as free arguments (the controller regressor's).
    pub nu_r: Vec<NodeId>,
    pub a_r: Vec<NodeId>,
    /// `η_d`, `η̇_d`, `η̈_d` and the three stacked (`traj`).
    pub eta_d: Vec<NodeId>,
    pub deta_d: Vec<NodeId>,
    pub ddeta_d: Vec<NodeId>,
    pub traj: Vec<NodeId>,
    /// Diagonals of `K_p` and `K_D`.
    pub kp: Vec<NodeId>,
    pub kd: Vec<NodeId>,
    /// The vector `x` of `J̇·x`.
    pub xvec: Vec<NodeId>,
}

pub(super) fn inputs(b: &mut Builder) -> Result<Inputs, DeriveError> {
    let m = b.m;
    let pos_names: Vec<String> = m.position.iter().map(|&s| b.a.describe(s)).collect();
    let vel_names: Vec<String> = m.velocity.iter().map(|&s| b.a.describe(s)).collect();
    let numbered = |prefix: &str, range: std::ops::Range<usize>| -> Vec<String> {
        range.map(|i| format!("{prefix}{i}")).collect()
    };
    let tau = b.syms(&numbered("tau", 1..7))?;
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
    let xvec = b.syms(&numbered("x_", 0..6))?;
    Ok(Inputs {
        eta: m.position.clone(),
        eta2: m.position[3..6].to_vec(),
        nu: m.velocity.clone(),
        theta: m.theta.clone(),
        pos_names,
        vel_names,
        tau,
        accel,
        nu_r,
        a_r,
        eta_d,
        deta_d,
        ddeta_d,
        traj,
        kp,
        kd,
        xvec,
    })
}

/// Kinematics, eqs (13)–(15): `J(η₂) = blockdiag(R, T)`, its inverse and transpose, and
/// `J̇·x` as one directional derivative.
pub(super) struct Kinematics {
    /// `J`, row-major 6×6.
    pub jac: Vec<NodeId>,
    /// `J⁻¹ = blockdiag(Rᵀ, T⁻¹)`.
    pub jac_inv: Vec<NodeId>,
    /// `Jᵀ`.
    pub jac_t: Vec<NodeId>,
    /// `J̇(η₂, η̇₂)·x` in the symbols `x`.
    pub jdot_x: Vec<NodeId>,
}

impl Kinematics {
    /// `J̇·v`: [`Kinematics::jdot_x`] with `x = v`.
    fn jdot_times(&self, b: &mut Builder, i: &Inputs, v: &[NodeId]) -> Vec<NodeId> {
        let map: HashMap<NodeId, NodeId> = i.xvec.iter().copied().zip(v.iter().copied()).collect();
        b.a.substitute(&self.jdot_x, &map)
    }
}

pub(super) fn kinematics(b: &mut Builder, i: &Inputs) -> Kinematics {
    let m = b.m;
    let rot_t = transpose(&m.rotation, 3, 3);
    let jac = b.block_diag(&m.rotation, &m.euler_rate);
    let jac_inv = b.block_diag(&rot_t, &m.euler_rate_inverse);
    let jac_t = transpose(&jac, 6, 6);
    // J̇(η₂, η̇₂)·x: directional derivative of J(η₂)x along η̇₂ = T(η₂) v₂.
    let jx = b.matvec(&jac, &i.xvec);
    let eta2_dot = b.matvec(&m.euler_rate, &i.nu[3..6]);
    let seeds: HashMap<NodeId, NodeId> = i
        .eta2
        .iter()
        .copied()
        .zip(eta2_dot.iter().copied())
        .collect();
    let jdot_x = b.a.derivative(&jx, &seeds);
    Kinematics {
        jac,
        jac_inv,
        jac_t,
        jdot_x,
    }
}

/// Dynamics, eqs (11)–(12) with (16)–(21): `M⁻¹`, `C v`, `D v`, `g`, `τ_c` and the
/// plant's right-hand side.
pub(super) struct Dynamics {
    /// `M⁻¹` by a symbolic LDLᵀ (six reciprocals for a diagonal `M`).
    pub m_inv: Vec<NodeId>,
    /// `C(v) v` and `D(v) v`.
    pub c_nu: Vec<NodeId>,
    pub d_nu: Vec<NodeId>,
    /// Restoring forces `g(η)` and the disturbance `τ_c`.
    pub g: Vec<NodeId>,
    pub tc: Vec<NodeId>,
    /// `η̇ = J v`.
    pub eta_dot: Vec<NodeId>,
    /// `[η̇; v̇]` with `M v̇ = τ − C v − D v − g − τ_c`.
    pub plant_rhs: Vec<NodeId>,
}

impl Dynamics {
    /// `M⁻¹(f − C v − D v − g − τ_c)`: the acceleration under the force `f`.
    fn acceleration_under(&self, b: &mut Builder, f: &[NodeId]) -> Vec<NodeId> {
        let force = b.add_vec(&[
            (f, 1.0),
            (&self.c_nu, -1.0),
            (&self.d_nu, -1.0),
            (&self.g, -1.0),
            (&self.tc, -1.0),
        ]);
        b.matvec(&self.m_inv, &force)
    }
}

pub(super) fn dynamics(b: &mut Builder, i: &Inputs, k: &Kinematics) -> Dynamics {
    let m = b.m;
    let m_inv = crate::rigid_body::symmetric_inverse(&mut b.a, &m.inertia, 6);
    let c_nu = b.matvec(&m.coriolis, &i.nu);
    let d_nu = b.matvec(&m.damping, &i.nu);
    let eta_dot = b.matvec(&k.jac, &i.nu);
    let mut d = Dynamics {
        m_inv,
        c_nu,
        d_nu,
        g: m.restoring.clone(),
        tc: m.disturbance.clone(),
        eta_dot,
        plant_rhs: Vec::new(),
    };
    let nu_dot = d.acceleration_under(b, &i.tau);
    d.plant_rhs = d.eta_dot.iter().chain(&nu_dot).copied().collect();
    d
}

/// Regressors, eqs (22)–(27): the plant's `Φ(η, v, v̇)`, the controller's
/// `Φ(η, v, v_r, v̇_r)`, and the filtered regressor's structure.
pub(super) struct Regressors {
    /// `Φ` with `M a + C v + D v + g + τ_c = Φ(v, a) Θ`, row-major 6×nΘ.
    pub phi_plant: Vec<NodeId>,
    /// The same at `(v_r, v̇_r)`.
    pub phi_ctrl: Vec<NodeId>,
    /// Every entry of `Φ` as constant acceleration coefficients plus one signal.
    pub filtered: Vec<FilteredEntry>,
    /// The distinct signals the filters run on.
    pub signals: Vec<NodeId>,
}

/// `Φ(vel, acc)`: `∂/∂Θ` of `M acc + C vel + D vel + g + τ_c`, with the check that the
/// dynamics are linear in Θ and fully parameterised.
fn regressor(
    b: &mut Builder,
    d: &Dynamics,
    vel: &[NodeId],
    acc: &[NodeId],
) -> Result<Vec<NodeId>, DeriveError> {
    let m = b.m;
    let ma = b.matvec(&m.inertia, acc);
    let cv = b.matvec(&m.coriolis, vel);
    let dv = b.matvec(&m.damping, vel);
    let rows = b.add_vec(&[
        (&ma, 1.0),
        (&cv, 1.0),
        (&dv, 1.0),
        (&d.g, 1.0),
        (&d.tc, 1.0),
    ]);
    let mut phi = Vec::with_capacity(6 * m.theta.len());
    for (r, &row) in rows.iter().enumerate() {
        let (coeffs, rest) =
            b.a.linear_coefficients(row, &m.theta)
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
}

/// Split every entry of `Φ(v, a)` into constant acceleration coefficients plus at most one
/// signal times a coefficient (what the filters of eqs (38)–(39) run on).
fn filtered_structure(
    b: &mut Builder,
    i: &Inputs,
    phi_plant: &[NodeId],
) -> Result<(Vec<FilteredEntry>, Vec<NodeId>), DeriveError> {
    let m = b.m;
    let nt = m.theta.len();
    let state_dependent = |k: usize| DeriveError::StateDependentAcceleration {
        file: m.file.clone(),
        row: k / nt,
        col: k % nt,
    };
    let mut signals: Vec<NodeId> = Vec::new();
    let mut filtered = Vec::with_capacity(6 * nt);
    for (k, &entry) in phi_plant.iter().enumerate() {
        let (acc_c, rest) =
            b.a.linear_coefficients(entry, &i.accel)
                .map_err(|_| state_dependent(k))?;
        let mut acceleration = [0.0; 6];
        for (j, &c) in acc_c.iter().enumerate() {
            acceleration[j] = b.a.as_const(c).ok_or_else(|| state_dependent(k))?;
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
    Ok((filtered, signals))
}

pub(super) fn regressors(
    b: &mut Builder,
    i: &Inputs,
    d: &Dynamics,
) -> Result<Regressors, DeriveError> {
    let phi_plant = regressor(b, d, &i.nu, &i.accel)?;
    let phi_ctrl = regressor(b, d, &i.nu_r, &i.a_r)?;
    let (filtered, signals) = filtered_structure(b, i, &phi_plant)?;
    Ok(Regressors {
        phi_plant,
        phi_ctrl,
        filtered,
        signals,
    })
}

/// Controllers, eqs (27)–(30) as read in docs/model.md, and the adaptive controller (37).
pub(super) struct Controllers {
    /// `v_r = J⁻¹(η̇_d − K_p e)`, eq (27).
    pub v_r: Vec<NodeId>,
    /// `v̇_r`.
    pub vr_dot: Vec<NodeId>,
    /// `s = v − v_r`.
    pub s: Vec<NodeId>,
    /// `M v̇_r`.
    pub m_ar: Vec<NodeId>,
    /// The ideal controller's `τ`, eqs (28)–(30).
    pub tau_ideal: Vec<NodeId>,
    /// `τ + K_D s = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀe`: the law without its velocity
    /// feedback.
    pub tau_feedforward: Vec<NodeId>,
    /// `Φ(η, v, v_r, v̇_r)` with `v_r`, `v̇_r` substituted.
    pub phi_ctrl_cl: Vec<NodeId>,
    /// The adaptive controller's `τ = Φ Θ − Jᵀe − K_D s` (Θ still the true symbols).
    pub tau_adaptive: Vec<NodeId>,
}

pub(super) fn controllers(
    b: &mut Builder,
    i: &Inputs,
    k: &Kinematics,
    d: &Dynamics,
    r: &Regressors,
) -> Controllers {
    let m = b.m;
    let err = b.add_vec(&[(&i.eta, 1.0), (&i.eta_d, -1.0)]);
    let kp_e = b.hadamard(&i.kp, &err);
    let etar_dot = b.add_vec(&[(&i.deta_d, 1.0), (&kp_e, -1.0)]);
    let v_r = b.matvec(&k.jac_inv, &etar_dot);
    let eta_dot_err = b.add_vec(&[(&d.eta_dot, 1.0), (&i.deta_d, -1.0)]);
    let kp_ed = b.hadamard(&i.kp, &eta_dot_err);
    let etar_ddot = b.add_vec(&[(&i.ddeta_d, 1.0), (&kp_ed, -1.0)]);
    let jdot_vr = k.jdot_times(b, i, &v_r);
    let inner = b.add_vec(&[(&etar_ddot, 1.0), (&jdot_vr, -1.0)]);
    let vr_dot = b.matvec(&k.jac_inv, &inner);
    let s = b.add_vec(&[(&i.nu, 1.0), (&v_r, -1.0)]);
    let jt_e = b.matvec(&k.jac_t, &err);
    let kd_s = b.hadamard(&i.kd, &s);
    let m_ar = b.matvec(&m.inertia, &vr_dot);
    let c_vr = b.matvec(&m.coriolis, &v_r);
    let d_vr = b.matvec(&m.damping, &v_r);
    let tau_ideal = b.add_vec(&[
        (&m_ar, 1.0),
        (&c_vr, 1.0),
        (&d_vr, 1.0),
        (&d.g, 1.0),
        (&d.tc, 1.0),
        (&jt_e, -1.0),
        (&kd_s, -1.0),
    ]);
    let tau_feedforward = b.add_vec(&[
        (&m_ar, 1.0),
        (&c_vr, 1.0),
        (&d_vr, 1.0),
        (&d.g, 1.0),
        (&d.tc, 1.0),
        (&jt_e, -1.0),
    ]);
    let ref_map: HashMap<NodeId, NodeId> = i
        .nu_r
        .iter()
        .copied()
        .zip(v_r.iter().copied())
        .chain(i.a_r.iter().copied().zip(vr_dot.iter().copied()))
        .collect();
    let phi_ctrl_cl = b.a.substitute(&r.phi_ctrl, &ref_map);
    let phi_theta = b.matvec(&phi_ctrl_cl, &i.theta);
    let tau_adaptive = b.add_vec(&[(&phi_theta, 1.0), (&jt_e, -1.0), (&kd_s, -1.0)]);
    Controllers {
        v_r,
        vr_dot,
        s,
        m_ar,
        tau_ideal,
        tau_feedforward,
        phi_ctrl_cl,
        tau_adaptive,
    }
}

/// The ideal closed loop `[η̇; v̇]` with `v̇ = v̇_r + M⁻¹(τ − M v̇_r − C v − D v − g − τ_c)`
/// (exact, and cheaper than `M⁻¹` of the whole force), and its Jacobian.
pub(super) struct IdealLoop {
    /// `[η; v]`.
    pub state: Vec<NodeId>,
    pub rhs: Vec<NodeId>,
    pub jacobian: Vec<NodeId>,
    /// `∂(τ + K_D s)/∂[η; v; traj]` of the ideal law (6×30, row-major).
    pub feedforward_jacobian: Vec<NodeId>,
    /// `∂τ/∂[η; v]` of the ideal law (6×12, row-major): a measurement error's effect.
    pub control_jacobian: Vec<NodeId>,
}

pub(super) fn ideal_loop(b: &mut Builder, i: &Inputs, d: &Dynamics, c: &Controllers) -> IdealLoop {
    let resid = b.add_vec(&[
        (&c.tau_ideal, 1.0),
        (&c.m_ar, -1.0),
        (&d.c_nu, -1.0),
        (&d.d_nu, -1.0),
        (&d.g, -1.0),
        (&d.tc, -1.0),
    ]);
    let minv_resid = b.matvec(&d.m_inv, &resid);
    let nu_dot_ideal = b.add_vec(&[(&c.vr_dot, 1.0), (&minv_resid, 1.0)]);
    let rhs: Vec<NodeId> = d.eta_dot.iter().chain(&nu_dot_ideal).copied().collect();
    let state: Vec<NodeId> = i.eta.iter().chain(&i.nu).copied().collect();
    let jacobian = b.a.jacobian(&rhs, &state);
    let control_inputs: Vec<NodeId> = state.iter().chain(&i.traj).copied().collect();
    let feedforward_jacobian = b.a.jacobian(&c.tau_feedforward, &control_inputs);
    let control_jacobian = b.a.jacobian(&c.tau_ideal, &state);
    IdealLoop {
        state,
        rhs,
        jacobian,
        feedforward_jacobian,
        control_jacobian,
    }
}

/// The adaptive controller's states and gains as symbols (the layout of
/// [`AdaptiveLayout`]).
pub(super) struct AdaptiveStates {
    /// `θ̂`.
    pub theta_hat: Vec<NodeId>,
    /// The filtered torque `τ_f`, the velocity filter `w` and the signal filters.
    pub tau_f: Vec<NodeId>,
    pub w_f: Vec<NodeId>,
    pub sig: Vec<NodeId>,
    /// The memory `Z` (packed upper triangle), and `Z` full, row-major.
    pub z: Vec<NodeId>,
    pub z_full: Vec<NodeId>,
    /// The memory `q`.
    pub q_mem: Vec<NodeId>,
    /// Diagonals of `Γ` and `K_θ`; the filter gain `λ_f` and `1/ε_m`.
    pub gamma: Vec<NodeId>,
    pub k_theta: Vec<NodeId>,
    pub lambda_f: NodeId,
    pub inv_eps: NodeId,
}

pub(super) fn adaptive_states(
    b: &mut Builder,
    i: &Inputs,
    n_signals: usize,
) -> Result<AdaptiveStates, DeriveError> {
    let m = b.m;
    let nt = m.theta.len();
    let theta_hat = b.named("hat_", &m.theta_names, "")?;
    let tau_f = b.syms(&(1..=6).map(|i| format!("tau_f{i}")).collect::<Vec<_>>())?;
    let w_f = b.named("wf_", &i.vel_names, "")?;
    let sig = b.syms(
        &(0..n_signals)
            .map(|i| format!("sig_{i}"))
            .collect::<Vec<_>>(),
    )?;
    let z_names: Vec<String> = (0..nt)
        .flat_map(|i| (i..nt).map(move |j| format!("z_{i}_{j}")))
        .collect();
    let z = b.syms(&z_names)?;
    let q_mem = b.named("qmem_", &m.theta_names, "")?;
    let gamma = b.named("gamma_", &m.theta_names, "")?;
    let k_theta = b.named("ktheta_", &m.theta_names, "")?;
    let lambda_f = b.syms(&["lambda_f".to_string()])?[0];
    let inv_eps = b.syms(&["inv_eps_m".to_string()])?[0];
    let z_full: Vec<NodeId> = (0..nt * nt)
        .map(|k| z[AdaptiveLayout::packed(nt, k / nt, k % nt)])
        .collect();
    Ok(AdaptiveStates {
        theta_hat,
        tau_f,
        w_f,
        sig,
        z,
        z_full,
        q_mem,
        gamma,
        k_theta,
        lambda_f,
        inv_eps,
    })
}

/// The adaptive law, eqs (38)–(43) in the exact form of docs/model.md: the controller
/// with `θ̂`, the update `θ̂′ = −Γ(Φᵀs + K_θ β)` with `β = Z θ̂ − q`, the first-order
/// filters (gain `λ_f`) and the memory `Ż = (Φ_fᵀΦ_f − Z)/ε_m`, `q̇ = (Φ_fᵀτ_f − q)/ε_m`.
pub(super) struct AdaptiveLaw {
    /// `τ` with `θ̂` in place of Θ.
    pub tau_a: Vec<NodeId>,
    /// `v̇` of the plant under `τ_a`.
    pub nu_dot: Vec<NodeId>,
    /// `Φᵀ s`.
    pub phi_t_s: Vec<NodeId>,
    /// `θ̂′`.
    pub theta_hat_dot: Vec<NodeId>,
    /// `τ̇_f`, `ẇ` and the signal filters' derivatives.
    pub tau_f_dot: Vec<NodeId>,
    pub w_dot: Vec<NodeId>,
    pub sig_dot: Vec<NodeId>,
    /// `Φ_fᵀΦ_f` (packed), `Ż`, `Φ_fᵀτ_f` and `q̇`.
    pub gram: Vec<NodeId>,
    pub z_dot: Vec<NodeId>,
    pub phi_f_tau: Vec<NodeId>,
    pub q_dot: Vec<NodeId>,
    /// `Φ_f`, row-major 6×nΘ, from the filter states.
    pub phi_f: Vec<NodeId>,
}

/// `λ_f (target − state)`: a first-order filter's derivative.
fn low_pass(b: &mut Builder, lambda_f: NodeId, target: &[NodeId], state: &[NodeId]) -> Vec<NodeId> {
    let d = b.add_vec(&[(target, 1.0), (state, -1.0)]);
    d.iter().map(|&x| b.a.mul(lambda_f, x)).collect()
}

/// `Φ_f` from the filter states: each entry's acceleration coefficients on the filtered
/// acceleration plus its signal's filter state.
fn filtered_regressor(
    b: &mut Builder,
    filtered: &[FilteredEntry],
    sig_state: &[NodeId],
    acc_filtered: &[NodeId],
) -> Vec<NodeId> {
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
}

/// `Φ_fᵀΦ_f` (packed upper triangle) and `Ż = (Φ_fᵀΦ_f − Z)/ε_m`.
fn memory_gram(
    b: &mut Builder,
    st: &AdaptiveStates,
    phi_f: &[NodeId],
) -> (Vec<NodeId>, Vec<NodeId>) {
    let nt = b.m.theta.len();
    let mut z_dot = Vec::with_capacity(st.z.len());
    let mut gram = Vec::with_capacity(st.z.len());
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
            let d = b.a.sub(sum, st.z[AdaptiveLayout::packed(nt, i, j)]);
            z_dot.push(b.a.mul(st.inv_eps, d));
        }
    }
    (gram, z_dot)
}

pub(super) fn adaptive_law(
    b: &mut Builder,
    i: &Inputs,
    d: &Dynamics,
    r: &Regressors,
    c: &Controllers,
    st: &AdaptiveStates,
) -> AdaptiveLaw {
    let nt = b.m.theta.len();
    let hat_map: HashMap<NodeId, NodeId> = i
        .theta
        .iter()
        .copied()
        .zip(st.theta_hat.iter().copied())
        .collect();
    let tau_a = b.a.substitute(&c.tau_adaptive, &hat_map);
    let nu_dot = d.acceleration_under(b, &tau_a);
    let phi_t = transpose(&c.phi_ctrl_cl, 6, nt);
    let phi_t_s = b.matvec(&phi_t, &c.s);
    let z_hat = b.matvec(&st.z_full, &st.theta_hat);
    let beta = b.add_vec(&[(&z_hat, 1.0), (&st.q_mem, -1.0)]);
    let k_beta = b.hadamard(&st.k_theta, &beta);
    let upd = b.add_vec(&[(&phi_t_s, 1.0), (&k_beta, 1.0)]);
    let g_upd = b.hadamard(&st.gamma, &upd);
    let theta_hat_dot: Vec<NodeId> = g_upd.iter().map(|&x| b.a.neg(x)).collect();
    let tau_f_dot = low_pass(b, st.lambda_f, &tau_a, &st.tau_f);
    let w_dot = low_pass(b, st.lambda_f, &i.nu, &st.w_f);
    let sig_dot = low_pass(b, st.lambda_f, &r.signals, &st.sig);
    let acc_f = low_pass(b, st.lambda_f, &i.nu, &st.w_f);
    let phi_f = filtered_regressor(b, &r.filtered, &st.sig, &acc_f);
    let (gram, z_dot) = memory_gram(b, st, &phi_f);
    let phi_f_t = transpose(&phi_f, 6, nt);
    let phi_f_tau = b.matvec(&phi_f_t, &st.tau_f);
    let q_dot: Vec<NodeId> = (0..nt)
        .map(|k| {
            let e = b.a.sub(phi_f_tau[k], st.q_mem[k]);
            b.a.mul(st.inv_eps, e)
        })
        .collect();
    AdaptiveLaw {
        tau_a,
        nu_dot,
        phi_t_s,
        theta_hat_dot,
        tau_f_dot,
        w_dot,
        sig_dot,
        gram,
        z_dot,
        phi_f_tau,
        q_dot,
        phi_f,
    }
}

/// The adaptive closed loop on the state of [`AdaptiveLayout`]: its right-hand side, the
/// same with an applied force (thrusters allocated and saturated: the plant and the torque
/// filter take `tau_applied`, so `Φ_f Θ = τ_f` still holds), and the Jacobian of the
/// stiff block `[η; v; θ̂]`.
pub(super) struct AdaptiveLoop {
    pub state: Vec<NodeId>,
    pub rhs: Vec<NodeId>,
    pub rhs_applied: Vec<NodeId>,
    /// The applied force's symbols.
    pub tau_in: Vec<NodeId>,
    pub stiff_jacobian: Vec<NodeId>,
}

pub(super) fn adaptive_loop(
    b: &mut Builder,
    i: &Inputs,
    d: &Dynamics,
    st: &AdaptiveStates,
    law: &AdaptiveLaw,
    layout: &AdaptiveLayout,
) -> Result<AdaptiveLoop, DeriveError> {
    let state: Vec<NodeId> = [
        &i.eta[..],
        &i.nu[..],
        &st.theta_hat[..],
        &st.tau_f[..],
        &st.w_f[..],
        &st.sig[..],
        &st.z[..],
        &st.q_mem[..],
    ]
    .concat();
    let rhs: Vec<NodeId> = [
        &d.eta_dot[..],
        &law.nu_dot[..],
        &law.theta_hat_dot[..],
        &law.tau_f_dot[..],
        &law.w_dot[..],
        &law.sig_dot[..],
        &law.z_dot[..],
        &law.q_dot[..],
    ]
    .concat();
    debug_assert_eq!(rhs.len(), layout.len);
    let tau_in = b.syms(
        &(1..=6)
            .map(|i| format!("tau_applied{i}"))
            .collect::<Vec<_>>(),
    )?;
    let nu_dot_in = d.acceleration_under(b, &tau_in);
    let tau_f_dot_in = low_pass(b, st.lambda_f, &tau_in, &st.tau_f);
    let mut rhs_applied = rhs.clone();
    rhs_applied[6..12].copy_from_slice(&nu_dot_in);
    rhs_applied[layout.tau_f..layout.tau_f + 6].copy_from_slice(&tau_f_dot_in);
    let n_stiff = 12 + b.m.theta.len();
    let stiff_jacobian = b.a.jacobian(&rhs[..n_stiff], &state[..n_stiff]);
    Ok(AdaptiveLoop {
        state,
        rhs,
        rhs_applied,
        tau_in,
        stiff_jacobian,
    })
}

/// The virtual systems (32)–(34) and (46)–(48) in `ξ`, differentiated: `J1` (eq 35) and
/// `J2` (eq 49) with their symmetric parts (36) and (50).
pub(super) struct VirtualSystems {
    pub j1: Vec<NodeId>,
    pub j1_sym: Vec<NodeId>,
    pub j2: Vec<NodeId>,
    pub j2_sym: Vec<NodeId>,
}

pub(super) fn virtual_systems(
    b: &mut Builder,
    i: &Inputs,
    k: &Kinematics,
    d: &Dynamics,
    r: &Regressors,
    st: &AdaptiveStates,
) -> Result<VirtualSystems, DeriveError> {
    let m = b.m;
    let nt = m.theta.len();
    let xi_eta = b.named("xi_", &i.pos_names, "")?;
    let xi_nu = b.named("xi_", &i.vel_names, "")?;
    let xi_theta = b.named("xi_", &m.theta_names, "")?;
    // eqs (32)-(33): f1 = J ξ_v + K_p(η − ξ_η), f2 = −C ξ_v − D ξ_v − g − τ_c + τ + K_D(v − ξ_v) + Jᵀ(η − ξ_η)
    let j_xi = b.matvec(&k.jac, &xi_nu);
    let e_xi = b.add_vec(&[(&i.eta, 1.0), (&xi_eta, -1.0)]);
    let kp_exi = b.hadamard(&i.kp, &e_xi);
    let f1 = b.add_vec(&[(&j_xi, 1.0), (&kp_exi, 1.0)]);
    let c_xi = b.matvec(&m.coriolis, &xi_nu);
    let d_xi = b.matvec(&m.damping, &xi_nu);
    let s_xi = b.add_vec(&[(&i.nu, 1.0), (&xi_nu, -1.0)]);
    let kd_sxi = b.hadamard(&i.kd, &s_xi);
    let jt_exi = b.matvec(&k.jac_t, &e_xi);
    let f2 = b.add_vec(&[
        (&c_xi, -1.0),
        (&d_xi, -1.0),
        (&d.g, -1.0),
        (&d.tc, -1.0),
        (&i.tau, 1.0),
        (&kd_sxi, 1.0),
        (&jt_exi, 1.0),
    ]);
    let xi1: Vec<NodeId> = xi_eta.iter().chain(&xi_nu).copied().collect();
    let v1: Vec<NodeId> = f1.iter().chain(&f2).copied().collect();
    let j1 = b.a.jacobian(&v1, &xi1);
    let j1_sym = b.symmetric_part(&j1, 12);
    // eqs (46)-(48): the same with −Φ(ξ_θ − Θ) in f2 and f3 = −Φᵀ(v − ξ_v) − K_θ Z (ξ_θ − Θ)
    let dtheta = b.add_vec(&[(&xi_theta, 1.0), (&i.theta, -1.0)]);
    let phi_dtheta = b.matvec(&r.phi_ctrl, &dtheta);
    let f2a = b.add_vec(&[(&f2, 1.0), (&phi_dtheta, -1.0)]);
    let phi_ctrl_t = transpose(&r.phi_ctrl, 6, nt);
    let s_xi = b.add_vec(&[(&i.nu, 1.0), (&xi_nu, -1.0)]);
    let phit_sxi = b.matvec(&phi_ctrl_t, &s_xi);
    let z_dth = b.matvec(&st.z_full, &dtheta);
    let kz_dth = b.hadamard(&st.k_theta, &z_dth);
    let f3 = b.add_vec(&[(&phit_sxi, -1.0), (&kz_dth, -1.0)]);
    let xi2: Vec<NodeId> = xi1.iter().chain(&xi_theta).copied().collect();
    let v2: Vec<NodeId> = f1.iter().chain(&f2a).chain(&f3).copied().collect();
    let j2 = b.a.jacobian(&v2, &xi2);
    let j2_sym = b.symmetric_part(&j2, 12 + nt);
    Ok(VirtualSystems {
        j1,
        j1_sym,
        j2,
        j2_sym,
    })
}
