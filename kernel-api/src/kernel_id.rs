//! The kernels every model's derivation produces, as a type: code that calls a kernel
//! names it by [`KernelId`], never by a string, so renaming a kernel breaks the build of
//! every caller instead of failing at run time. The generator names its kernels from
//! [`KernelId::name`], and both the compiled tables and the interpreter look them up by it.

/// Declares [`KernelId`] with each variant's kernel name, in derivation order.
macro_rules! kernel_ids {
    ($($(#[$doc:meta])* $variant:ident = $name:literal,)*) => {
        /// One of the kernels a model's derivation produces (a model may lack some, e.g.
        /// `plant_regressor` when it has no identified parameter).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum KernelId {
            $($(#[$doc])* $variant,)*
        }

        impl KernelId {
            /// Every kernel, in derivation order.
            pub const ALL: &[KernelId] = &[$(KernelId::$variant,)*];

            /// The kernel's function name in the generated code.
            pub const fn name(self) -> &'static str {
                match self {
                    $(KernelId::$variant => $name,)*
                }
            }
        }
    };
}

kernel_ids! {
    /// Rotation `R(η₂)` from body to earth frame (eq (14), docs/model.md reading).
    Rotation = "rotation",
    /// Euler-angle rate matrix `T(η₂)` (eq (15)).
    EulerRate = "euler_rate",
    /// Closed-form `T⁻¹(η₂)` (eq (15), inverted).
    EulerRateInverse = "euler_rate_inverse",
    /// Kinematic transformation `J(η₂) = blockdiag(R, T)` (eq (13)).
    KinematicJacobian = "kinematic_jacobian",
    /// `J⁻¹(η₂) = blockdiag(Rᵀ, T⁻¹)` (eq (13), inverted by structure).
    KinematicJacobianInverse = "kinematic_jacobian_inverse",
    /// `J̇(η₂, η̇₂)·x` with `η̇₂ = T(η₂) v₂`, one directional derivative (eq (30)).
    KinematicJacobianDotTimes = "kinematic_jacobian_dot_times",
    /// Inertia matrix `M` including added mass (eq (16)).
    Inertia = "inertia",
    /// `M⁻¹` (symbolic LDLᵀ of `M`; the reciprocals of the diagonal when `M` is diagonal) (eq (16)).
    InertiaInverse = "inertia_inverse",
    /// Coriolis and centripetal matrix `C(v)` (eq (17)).
    Coriolis = "coriolis",
    /// Hydrodynamic damping `D(v)` (eq (18)).
    Damping = "damping",
    /// Restoring forces `G(η₂)` (eq (19)).
    Restoring = "restoring",
    /// Current disturbance `τ_c(η₂) = Φ_c(η₂) Θ_c` (eqs (20)-(21)).
    Disturbance = "disturbance",
    /// Plant right-hand side `[η̇; v̇] = [J v; M⁻¹(τ − C v − D v − G − τ_c)]` (eqs (11)-(12)).
    PlantRhs = "plant_rhs",
    /// Plant regressor `Φ(η₂, v, a)` with `Φ Θ = M a + C(v) v + D(v) v + G + τ_c` (eqs (22)-(25)).
    PlantRegressor = "plant_regressor",
    /// Controller regressor `Φ(η₂, v, v_r, a_r)` with `Φ Θ = M a_r + C(v) v_r + D(v) v_r + G + τ_c` (eq (37)).
    ControllerRegressor = "controller_regressor",
    /// The distinct non-acceleration entries of the plant regressor, each low-pass filtered once for `Φ_f` (eqs (26)-(27)).
    RegressorSignals = "regressor_signals",
    /// Filtered regressor `Φ_f` assembled from the signal filters and the velocity filter (`f(s)[v̇] = λ_f (v − w)`) (eq (27)).
    FilteredRegressor = "filtered_regressor",
    /// Reference velocity `v_r = J⁻¹(η̇_d − K_p e)` (eq (29), docs/model.md reading).
    ReferenceVelocity = "reference_velocity",
    /// Reference acceleration `v̇_r = J⁻¹(η̈_r − J̇ v_r)`, `η̈_r = η̈_d − K_p(J v − η̇_d)` (eq (30), docs/model.md reading).
    ReferenceAcceleration = "reference_acceleration",
    /// Ideal control law `τ = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀ e − K_D (v − v_r)` (eqs (28)-(31), docs/model.md reading).
    IdealControl = "ideal_control",
    /// Jacobian of the ideal law without its velocity feedback, `τ + K_D (v − v_r) = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀ e`, with respect to `[η; v; η_d; η̇_d; η̈_d]` (6×30): with `−K_D ṡ`, the rate `τ̇` along a run, which bounds the zero-order hold's error `τ(t_k) − τ(t)` (eqs (28)-(31), differentiated).
    IdealFeedforwardJacobian = "ideal_feedforward_jacobian",
    /// Jacobian of the ideal law with respect to the state it measures, `∂τ/∂[η; v]` (6×12): how far a measurement error moves the command, the sensor-noise part of the robust tube (eqs (28)-(31), differentiated).
    IdealControlJacobian = "ideal_control_jacobian",
    /// Adaptive control law `τ = Φ(η₂, v, v_r, v̇_r) θ̂ − Jᵀ e − K_D (v − v_r)` (pass θ̂ as `params`) (eq (38)).
    AdaptiveControl = "adaptive_control",
    /// Everything one step of the sampled adaptive controller needs, in one pass: `[τ; Φᵀ s; signals; Φ_fᵀΦ_f (packed upper triangle); Φ_fᵀ τ_f]` (the continuous law is `θ̂' = −Γ(Φᵀ s + K_θ(Z θ̂ − q))`, `ε_m Ż = Φ_fᵀΦ_f − Z`, `ε_m q̇ = Φ_fᵀ τ_f − q`, and every filter `ẋ = λ_f(input − x)`) (eqs (38)-(41), docs/model.md exact form).
    AdaptiveLawTerms = "adaptive_law_terms",
    /// Right-hand side of the ideal closed loop, state `[η; v]` (eqs (11)-(12) with (28)-(30)).
    IdealClosedLoopRhs = "ideal_closed_loop_rhs",
    /// Jacobian of the ideal closed loop with respect to `[η; v]` (eqs (11)-(12) with (28)-(30), differentiated).
    IdealClosedLoopJacobian = "ideal_closed_loop_jacobian",
    /// Right-hand side of the adaptive closed loop: plant, controller, adaptive law with `β = Z θ̂ − q`, filters and memory (eqs (11)-(12), (38)-(41), docs/model.md exact form).
    AdaptiveClosedLoopRhs = "adaptive_closed_loop_rhs",
    /// Right-hand side of the adaptive closed loop when the plant receives an applied force `τ_applied` (allocated to thrusters and saturated) instead of the controller's `τ`; the torque filter takes the applied force too (eqs (11)-(12), (38)-(41) with actuators).
    AdaptiveClosedLoopRhsApplied = "adaptive_closed_loop_rhs_applied",
    /// Jacobian of the stiff part `[η̇; v̇; θ̂']` of the adaptive closed loop with respect to `[η; v; θ̂]` (eqs (11)-(12), (38)-(39), differentiated).
    AdaptiveClosedLoopStiffJacobian = "adaptive_closed_loop_stiff_jacobian",
    /// Generalized Jacobian `J1` of the ideal virtual system (metric `M1 = diag(I, M)`), ξ = [ξ_η; ξ_v] (eqs (32)-(34)).
    VirtualJacobianIdeal = "virtual_jacobian_ideal",
    /// Symmetric part `(J1 + J1ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D)` (eq (36)).
    VirtualJacobianIdealSym = "virtual_jacobian_ideal_sym",
    /// Generalized Jacobian `J2` of the adaptive virtual system (metric `M2 = diag(I, M, Γ⁻¹)`), ξ = [ξ_η; ξ_v; ξ_θ] (eqs (46)-(48)).
    VirtualJacobianAdaptive = "virtual_jacobian_adaptive",
    /// Symmetric part `(J2 + J2ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D, sym(K_θ Z))` (eq (50)).
    VirtualJacobianAdaptiveSym = "virtual_jacobian_adaptive_sym",
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_distinct_identifiers() {
        let mut names: Vec<&str> = KernelId::ALL.iter().map(|k| k.name()).collect();
        assert!(
            names
                .iter()
                .all(|n| n.chars().all(|c| c == '_' || c.is_ascii_lowercase()))
        );
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), KernelId::ALL.len());
    }
}
