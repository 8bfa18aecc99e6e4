//! The kernel catalogue: every kernel a model gets, by section, with its inputs, shape,
//! summary and equation (what the emitter prints as its doc comment).

use super::sections::{
    AdaptiveLaw, AdaptiveLoop, AdaptiveStates, Controllers, Dynamics, IdealLoop, Inputs,
    Kinematics, Regressors, VirtualSystems,
};
use super::{AdaptiveLayout, Kernel, KernelInput, input, kernel};
use crate::model::Model;
use kernel_api::KernelId;

/// Every section's expressions, for the catalogue.
pub(super) struct Parts {
    pub i: Inputs,
    pub k: Kinematics,
    pub d: Dynamics,
    pub r: Regressors,
    pub c: Controllers,
    pub ideal: IdealLoop,
    pub st: AdaptiveStates,
    pub law: AdaptiveLaw,
    pub aloop: AdaptiveLoop,
    pub v: VirtualSystems,
    pub layout: AdaptiveLayout,
}

impl Parts {
    fn eta_input(&self) -> KernelInput {
        input(
            "eta",
            "position and attitude `η = [x y z φ θ ψ]`",
            &self.i.eta,
        )
    }
    fn eta2_input(&self) -> KernelInput {
        input(
            "eta2",
            "attitude `η₂ = [φ θ ψ]` (ZYX Euler angles)",
            &self.i.eta2,
        )
    }
    fn nu_input(&self) -> KernelInput {
        input("nu", "body velocity `v = [u v w p q r]`", &self.i.nu)
    }
    fn theta_input(&self) -> KernelInput {
        input(
            "params",
            "parameter vector Θ (true values, or the estimate θ̂)",
            &self.i.theta,
        )
    }
    fn traj_input(&self) -> KernelInput {
        input("traj", "desired trajectory `[η_d, η̇_d, η̈_d]`", &self.i.traj)
    }
    fn kp_input(&self) -> KernelInput {
        input("kp", "diagonal of the position gain `K_p`", &self.i.kp)
    }
    /// `eta, nu, traj, kp, kd, params`: the ideal law's inputs.
    fn control_inputs(&self) -> Vec<KernelInput> {
        vec![
            self.eta_input(),
            self.nu_input(),
            self.traj_input(),
            self.kp_input(),
            self.kd_input(),
            self.theta_input(),
        ]
    }
    fn kd_input(&self) -> KernelInput {
        input("kd", "diagonal of the velocity gain `K_D`", &self.i.kd)
    }
    fn k_theta_input(&self) -> KernelInput {
        input("k_theta", "diagonal of `K_θ`", &self.st.k_theta)
    }
    fn z_input(&self) -> KernelInput {
        input(
            "z",
            "memory `Z`, packed upper triangle (row-major, i ≤ j)",
            &self.st.z,
        )
    }
    fn nu_r_input(&self) -> KernelInput {
        input("nu_r", "reference velocity `v_r`", &self.i.nu_r)
    }
    fn a_r_input(&self) -> KernelInput {
        input("a_r", "reference acceleration `v̇_r`", &self.i.a_r)
    }
}

/// Every kernel, in [`KernelId`] order; kernels with an empty output are left out.
pub(super) fn catalogue(m: &Model, p: &Parts) -> Vec<Kernel> {
    let mut kernels = Vec::new();
    kernels.extend(kinematics_kernels(m, p));
    kernels.extend(dynamics_kernels(m, p));
    kernels.extend(regressor_kernels(p));
    kernels.extend(controller_kernels(p));
    kernels.extend(closed_loop_kernels(p));
    kernels.extend(virtual_kernels(p));
    kernels.retain(|k| k.rows * k.cols > 0);
    kernels
}

/// Kinematics, eqs (13)–(15).
fn kinematics_kernels(m: &Model, p: &Parts) -> Vec<Kernel> {
    vec![
        kernel(
            KernelId::Rotation,
            "Rotation `R(η₂)` from body to earth frame.",
            "eq (14), docs/model.md reading",
            vec![p.eta2_input()],
            3,
            3,
            m.rotation.clone(),
        ),
        kernel(
            KernelId::EulerRate,
            "Euler-angle rate matrix `T(η₂)`.",
            "eq (15)",
            vec![p.eta2_input()],
            3,
            3,
            m.euler_rate.clone(),
        ),
        kernel(
            KernelId::EulerRateInverse,
            "Closed-form `T⁻¹(η₂)`.",
            "eq (15), inverted",
            vec![p.eta2_input()],
            3,
            3,
            m.euler_rate_inverse.clone(),
        ),
        kernel(
            KernelId::KinematicJacobian,
            "Kinematic transformation `J(η₂) = blockdiag(R, T)`.",
            "eq (13)",
            vec![p.eta2_input()],
            6,
            6,
            p.k.jac.clone(),
        ),
        kernel(
            KernelId::KinematicJacobianInverse,
            "`J⁻¹(η₂) = blockdiag(Rᵀ, T⁻¹)`.",
            "eq (13), inverted by structure",
            vec![p.eta2_input()],
            6,
            6,
            p.k.jac_inv.clone(),
        ),
        kernel(
            KernelId::KinematicJacobianDotTimes,
            "`J̇(η₂, η̇₂)·x` with `η̇₂ = T(η₂) v₂`, one directional derivative.",
            "eq (30)",
            vec![
                p.eta2_input(),
                p.nu_input(),
                input("x", "the vector multiplied", &p.i.xvec),
            ],
            6,
            1,
            p.k.jdot_x.clone(),
        ),
    ]
}

/// Dynamics and the plant, eqs (11)–(12), (16)–(21).
fn dynamics_kernels(m: &Model, p: &Parts) -> Vec<Kernel> {
    vec![
        kernel(
            KernelId::Inertia,
            "Inertia matrix `M` including added mass.",
            "eq (16)",
            vec![p.theta_input()],
            6,
            6,
            m.inertia.clone(),
        ),
        kernel(
            KernelId::InertiaInverse,
            "`M⁻¹` (symbolic LDLᵀ of `M`; the reciprocals of the diagonal when `M` is diagonal).",
            "eq (16)",
            vec![p.theta_input()],
            6,
            6,
            p.d.m_inv.clone(),
        ),
        kernel(
            KernelId::Coriolis,
            "Coriolis and centripetal matrix `C(v)`.",
            "eq (17)",
            vec![p.nu_input(), p.theta_input()],
            6,
            6,
            m.coriolis.clone(),
        ),
        kernel(
            KernelId::Damping,
            "Hydrodynamic damping `D(v)`.",
            "eq (18)",
            vec![p.nu_input(), p.theta_input()],
            6,
            6,
            m.damping.clone(),
        ),
        kernel(
            KernelId::Restoring,
            "Restoring forces `G(η₂)`.",
            "eq (19)",
            vec![p.eta2_input(), p.theta_input()],
            6,
            1,
            p.d.g.clone(),
        ),
        kernel(
            KernelId::Disturbance,
            "Current disturbance `τ_c(η₂) = Φ_c(η₂) Θ_c`.",
            "eqs (20)-(21)",
            vec![p.eta2_input(), p.theta_input()],
            6,
            1,
            p.d.tc.clone(),
        ),
        kernel(
            KernelId::PlantRhs,
            "Plant right-hand side `[η̇; v̇] = [J v; M⁻¹(τ − C v − D v − G − τ_c)]`.",
            "eqs (11)-(12)",
            vec![
                p.eta_input(),
                p.nu_input(),
                input("tau", "control forces and torques `τ`", &p.i.tau),
                p.theta_input(),
            ],
            12,
            1,
            p.d.plant_rhs.clone(),
        ),
    ]
}

/// Regressors, eqs (22)–(27), and the filtered regressor.
fn regressor_kernels(p: &Parts) -> Vec<Kernel> {
    let nt = p.i.theta.len();
    let ns = p.r.signals.len();
    vec![
        kernel(
            KernelId::PlantRegressor,
            "Plant regressor `Φ(η₂, v, a)` with `Φ Θ = M a + C(v) v + D(v) v + G + τ_c`.",
            "eqs (22)-(25)",
            vec![
                p.eta2_input(),
                p.nu_input(),
                input("accel", "acceleration `a` (`v̇`)", &p.i.accel),
            ],
            6,
            nt,
            p.r.phi_plant.clone(),
        ),
        kernel(
            KernelId::ControllerRegressor,
            "Controller regressor `Φ(η₂, v, v_r, a_r)` with `Φ Θ = M a_r + C(v) v_r + D(v) v_r + G + τ_c`.",
            "eq (37)",
            vec![p.eta2_input(), p.nu_input(), p.nu_r_input(), p.a_r_input()],
            6,
            nt,
            p.r.phi_ctrl.clone(),
        ),
        kernel(
            KernelId::RegressorSignals,
            "The distinct non-acceleration entries of the plant regressor, each low-pass filtered once for `Φ_f`.",
            "eqs (26)-(27)",
            vec![p.eta2_input(), p.nu_input()],
            ns,
            1,
            p.r.signals.clone(),
        ),
        kernel(
            KernelId::FilteredRegressor,
            "Filtered regressor `Φ_f` assembled from the signal filters and the velocity filter (`f(s)[v̇] = λ_f (v − w)`).",
            "eq (27)",
            vec![
                input(
                    "signals",
                    "filtered signals (states of the signal filters)",
                    &p.st.sig,
                ),
                p.nu_input(),
                input("w", "velocity filter state `w`", &p.st.w_f),
                input("lambda_f", "filter gain `λ_f`", &[p.st.lambda_f]),
            ],
            6,
            nt,
            p.law.phi_f.clone(),
        ),
    ]
}

/// Controllers (27)–(30), (37) and the adaptive law's terms (38)–(41).
fn controller_kernels(p: &Parts) -> Vec<Kernel> {
    let nt = p.i.theta.len();
    let ns = p.r.signals.len();
    vec![
        kernel(
            KernelId::ReferenceVelocity,
            "Reference velocity `v_r = J⁻¹(η̇_d − K_p e)`.",
            "eq (29), docs/model.md reading",
            vec![p.eta_input(), p.traj_input(), p.kp_input()],
            6,
            1,
            p.c.v_r.clone(),
        ),
        kernel(
            KernelId::ReferenceAcceleration,
            "Reference acceleration `v̇_r = J⁻¹(η̈_r − J̇ v_r)`, `η̈_r = η̈_d − K_p(J v − η̇_d)`.",
            "eq (30), docs/model.md reading",
            vec![p.eta_input(), p.nu_input(), p.traj_input(), p.kp_input()],
            6,
            1,
            p.c.vr_dot.clone(),
        ),
        kernel(
            KernelId::IdealControl,
            "Ideal control law `τ = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀ e − K_D (v − v_r)`.",
            "eqs (28)-(31), docs/model.md reading",
            p.control_inputs(),
            6,
            1,
            p.c.tau_ideal.clone(),
        ),
        kernel(
            KernelId::IdealFeedforwardJacobian,
            "Jacobian of the ideal law without its velocity feedback, `τ + K_D (v − v_r) = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀ e`, with respect to `[η; v; η_d; η̇_d; η̈_d]` (6×30): with `−K_D ṡ`, the rate `τ̇` along a run, which bounds the zero-order hold's error `τ(t_k) − τ(t)`.",
            "eqs (28)-(31), differentiated",
            p.control_inputs(),
            6,
            30,
            p.ideal.feedforward_jacobian.clone(),
        ),
        kernel(
            KernelId::IdealControlJacobian,
            "Jacobian of the ideal law with respect to the state it measures, `∂τ/∂[η; v]` (6×12): how far a measurement error moves the command, the sensor-noise part of the robust tube.",
            "eqs (28)-(31), differentiated",
            p.control_inputs(),
            6,
            12,
            p.ideal.control_jacobian.clone(),
        ),
        kernel(
            KernelId::AdaptiveControl,
            "Adaptive control law `τ = Φ(η₂, v, v_r, v̇_r) θ̂ − Jᵀ e − K_D (v − v_r)` (pass θ̂ as `params`).",
            "eq (38)",
            p.control_inputs(),
            6,
            1,
            p.c.tau_adaptive.clone(),
        ),
        kernel(
            KernelId::AdaptiveLawTerms,
            "Everything one step of the sampled adaptive controller needs, in one pass: `[τ; Φᵀ s; signals; Φ_fᵀΦ_f (packed upper triangle); Φ_fᵀ τ_f]` (the continuous law is `θ̂' = −Γ(Φᵀ s + K_θ(Z θ̂ − q))`, `ε_m Ż = Φ_fᵀΦ_f − Z`, `ε_m q̇ = Φ_fᵀ τ_f − q`, and every filter `ẋ = λ_f(input − x)`).",
            "eqs (38)-(41), docs/model.md exact form",
            vec![
                p.eta_input(),
                p.nu_input(),
                p.traj_input(),
                p.kp_input(),
                p.kd_input(),
                input("theta_hat", "the estimate θ̂", &p.st.theta_hat),
                input(
                    "filters",
                    "filter states `[τ_f; w; signal filters]`",
                    &p.st
                        .tau_f
                        .iter()
                        .chain(&p.st.w_f)
                        .chain(&p.st.sig)
                        .copied()
                        .collect::<Vec<_>>(),
                ),
                input("lambda_f", "filter gain `λ_f`", &[p.st.lambda_f]),
            ],
            6 + 2 * nt + ns + p.law.gram.len(),
            1,
            p.law
                .tau_a
                .iter()
                .chain(&p.law.phi_t_s)
                .chain(&p.r.signals)
                .chain(&p.law.gram)
                .chain(&p.law.phi_f_tau)
                .copied()
                .collect(),
        ),
    ]
}

/// The ideal and adaptive closed loops and their Jacobians.
fn closed_loop_kernels(p: &Parts) -> Vec<Kernel> {
    let nt = p.i.theta.len();
    let n_stiff = 12 + nt;
    let ideal_inputs = || {
        vec![
            input("state", "`[η; v]`", &p.ideal.state),
            p.traj_input(),
            p.kp_input(),
            p.kd_input(),
            p.theta_input(),
        ]
    };
    // the adaptive state, the trajectory and the gains, then `rest`
    let adaptive_inputs = |rest: Vec<KernelInput>| {
        let mut inputs = vec![
            input(
                "state",
                "adaptive state (see `adaptive_layout`)",
                &p.aloop.state,
            ),
            p.traj_input(),
            p.kp_input(),
            p.kd_input(),
            input("gamma", "diagonal of `Γ`", &p.st.gamma),
            p.k_theta_input(),
        ];
        inputs.extend(rest);
        inputs
    };
    vec![
        kernel(
            KernelId::IdealClosedLoopRhs,
            "Right-hand side of the ideal closed loop, state `[η; v]`.",
            "eqs (11)-(12) with (28)-(30)",
            ideal_inputs(),
            12,
            1,
            p.ideal.rhs.clone(),
        ),
        kernel(
            KernelId::IdealClosedLoopJacobian,
            "Jacobian of the ideal closed loop with respect to `[η; v]`.",
            "eqs (11)-(12) with (28)-(30), differentiated",
            ideal_inputs(),
            12,
            12,
            p.ideal.jacobian.clone(),
        ),
        kernel(
            KernelId::AdaptiveClosedLoopRhs,
            "Right-hand side of the adaptive closed loop: plant, controller, adaptive law with `β = Z θ̂ − q`, filters and memory.",
            "eqs (11)-(12), (38)-(41), docs/model.md exact form",
            adaptive_inputs(vec![
                input("filter", "`[λ_f, 1/ε_m]`", &[p.st.lambda_f, p.st.inv_eps]),
                input("params", "true parameter vector Θ of the plant", &p.i.theta),
            ]),
            p.layout.len,
            1,
            p.aloop.rhs.clone(),
        ),
        kernel(
            KernelId::AdaptiveClosedLoopRhsApplied,
            "Right-hand side of the adaptive closed loop when the plant receives an applied force `τ_applied` (allocated to thrusters and saturated) instead of the controller's `τ`; the torque filter takes the applied force too.",
            "eqs (11)-(12), (38)-(41) with actuators",
            adaptive_inputs(vec![
                input("filter", "`[λ_f, 1/ε_m]`", &[p.st.lambda_f, p.st.inv_eps]),
                input("params", "true parameter vector Θ of the plant", &p.i.theta),
                input(
                    "tau_applied",
                    "the force and moment the plant receives",
                    &p.aloop.tau_in,
                ),
            ]),
            p.layout.len,
            1,
            p.aloop.rhs_applied.clone(),
        ),
        kernel(
            KernelId::AdaptiveClosedLoopStiffJacobian,
            "Jacobian of the stiff part `[η̇; v̇; θ̂']` of the adaptive closed loop with respect to `[η; v; θ̂]`.",
            "eqs (11)-(12), (38)-(39), differentiated",
            adaptive_inputs(vec![input(
                "params",
                "true parameter vector Θ of the plant",
                &p.i.theta,
            )]),
            n_stiff,
            n_stiff,
            p.aloop.stiff_jacobian.clone(),
        ),
    ]
}

/// The virtual systems' Jacobians and symmetric parts, eqs (32)–(36), (46)–(50).
fn virtual_kernels(p: &Parts) -> Vec<Kernel> {
    let nt = p.i.theta.len();
    let n2 = 12 + nt;
    vec![
        kernel(
            KernelId::VirtualJacobianIdeal,
            "Generalized Jacobian `J1` of the ideal virtual system (metric `M1 = diag(I, M)`), ξ = [ξ_η; ξ_v].",
            "eqs (32)-(34)",
            vec![
                p.eta2_input(),
                p.nu_input(),
                p.kp_input(),
                p.kd_input(),
                p.theta_input(),
            ],
            12,
            12,
            p.v.j1.clone(),
        ),
        kernel(
            KernelId::VirtualJacobianIdealSym,
            "Symmetric part `(J1 + J1ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D)`.",
            "eq (36)",
            vec![p.nu_input(), p.kp_input(), p.kd_input(), p.theta_input()],
            12,
            12,
            p.v.j1_sym.clone(),
        ),
        kernel(
            KernelId::VirtualJacobianAdaptive,
            "Generalized Jacobian `J2` of the adaptive virtual system (metric `M2 = diag(I, M, Γ⁻¹)`), ξ = [ξ_η; ξ_v; ξ_θ].",
            "eqs (46)-(48)",
            vec![
                p.eta2_input(),
                p.nu_input(),
                p.nu_r_input(),
                p.a_r_input(),
                p.kp_input(),
                p.kd_input(),
                p.k_theta_input(),
                p.z_input(),
                p.theta_input(),
            ],
            n2,
            n2,
            p.v.j2.clone(),
        ),
        kernel(
            KernelId::VirtualJacobianAdaptiveSym,
            "Symmetric part `(J2 + J2ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D, sym(K_θ Z))`.",
            "eq (50)",
            vec![
                p.nu_input(),
                p.kp_input(),
                p.kd_input(),
                p.k_theta_input(),
                p.z_input(),
                p.theta_input(),
            ],
            n2,
            n2,
            p.v.j2_sym.clone(),
        ),
    ]
}
