// Included as `generated::<model>::vehicle` (see build.rs): `k` is the model module.
use super as k;
use crate::vehicle::{ControlGains, KernelError, TrajectorySample, finite};

/// Number of identified parameters Θ.
pub const N_THETA: usize = k::N_THETA;
/// Size of the stiff block `[η; v; θ̂]` of the adaptive closed loop.
pub const N_STIFF: usize = k::N_STIFF;
/// Length of the adaptive closed-loop state.
pub const ADAPTIVE_STATE_LEN: usize = k::ADAPTIVE_STATE_LEN;
/// Number of distinct filtered regressor signals.
pub const N_SIGNALS: usize = k::N_SIGNALS;
/// Entries of the packed memory `Z`.
pub const N_MEMORY: usize = k::N_MEMORY;
/// Size of the adaptive virtual system `[ξ_η; ξ_v; ξ_θ]`.
pub const N_VIRTUAL_ADAPTIVE: usize = 12 + N_THETA;

/// A parameter vector Θ (or an estimate θ̂).
pub type Theta = [f64; N_THETA];

/// Settings of the adaptive law (eqs 39-41).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveGains {
    /// Diagonal of `Γ`.
    pub gamma: Theta,
    /// Diagonal of `K_θ`.
    pub k_theta: Theta,
    /// Filter gain `λ_f`.
    pub lambda_f: f64,
    /// Memory `ε_m`.
    pub eps_m: f64,
}

/// This model, with the singularity margin used to validate inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vehicle {
    /// Margin (rad) to `θ = ±π/2` inside which evaluation is refused.
    pub singularity_margin: f64,
}

impl Default for Vehicle {
    fn default() -> Self {
        Vehicle {
            singularity_margin: crate::vehicle::DEFAULT_SINGULARITY_MARGIN,
        }
    }
}

macro_rules! checked {
    ($(#[$doc:meta])* $name:ident ( $($arg:ident : $ty:ty),* ) -> $out:ty ; pitch = $pitch:expr) => {
        $(#[$doc])*
        pub fn $name(&self, $($arg: &$ty),*) -> Result<$out, KernelError> {
            $(finite(stringify!($arg), &$arg[..])?;)*
            self.check_pitch($pitch)?;
            Ok(k::$name($($arg),*))
        }
    };
    ($(#[$doc:meta])* $name:ident ( $($arg:ident : $ty:ty),* ) -> $out:ty) => {
        $(#[$doc])*
        pub fn $name(&self, $($arg: &$ty),*) -> Result<$out, KernelError> {
            $(finite(stringify!($arg), &$arg[..])?;)*
            Ok(k::$name($($arg),*))
        }
    };
}

impl Vehicle {
    /// A vehicle with a given singularity margin (rad).
    pub fn with_margin(singularity_margin: f64) -> Self {
        Vehicle { singularity_margin }
    }

    /// Names of Θ in order.
    pub fn theta_names(&self) -> [&'static str; N_THETA] {
        k::THETA_NAMES
    }

    /// Nominal (true) Θ from the model file (with `Θ_c = 0`).
    pub fn theta_nominal(&self) -> Theta {
        k::THETA_NOMINAL
    }

    /// Rendered expressions of the filtered signals.
    pub fn signals(&self) -> [&'static str; N_SIGNALS] {
        k::SIGNALS
    }

    /// Refuse a pitch inside the singularity margin (or a non-finite one).
    pub fn check_pitch(&self, theta: f64) -> Result<(), KernelError> {
        crate::vehicle::check_pitch(theta, self.singularity_margin)
    }

    checked!(
        /// `R(η₂)`, eq (14).
        rotation(eta2: [f64; 3]) -> [f64; 9]);
    checked!(
        /// `T(η₂)`, eq (15).
        euler_rate(eta2: [f64; 3]) -> [f64; 9]; pitch = eta2[1]);
    checked!(
        /// `T⁻¹(η₂)`.
        euler_rate_inverse(eta2: [f64; 3]) -> [f64; 9]);
    checked!(
        /// `J(η₂)`, eq (13).
        kinematic_jacobian(eta2: [f64; 3]) -> [f64; 36]; pitch = eta2[1]);
    checked!(
        /// `J⁻¹(η₂)`.
        kinematic_jacobian_inverse(eta2: [f64; 3]) -> [f64; 36]);
    checked!(
        /// `J̇(η₂, η̇₂)·x`.
        kinematic_jacobian_dot_times(eta2: [f64; 3], nu: [f64; 6], x: [f64; 6]) -> [f64; 6]; pitch = eta2[1]);
    checked!(
        /// `M`, eq (16).
        inertia(params: Theta) -> [f64; 36]);
    checked!(
        /// `M⁻¹`.
        inertia_inverse(params: Theta) -> [f64; 36]);
    checked!(
        /// `C(v)`, eq (17).
        coriolis(nu: [f64; 6], params: Theta) -> [f64; 36]);
    checked!(
        /// `D(v)`, eq (18).
        damping(nu: [f64; 6], params: Theta) -> [f64; 36]);
    checked!(
        /// `G(η₂)`, eq (19).
        restoring(eta2: [f64; 3], params: Theta) -> [f64; 6]);
    checked!(
        /// `τ_c(η₂)`, eqs (20)-(21).
        disturbance(eta2: [f64; 3], params: Theta) -> [f64; 6]);
    checked!(
        /// Plant right-hand side, eqs (11)-(12).
        plant_rhs(eta: [f64; 6], nu: [f64; 6], tau: [f64; 6], params: Theta) -> [f64; 12]; pitch = eta[4]);
    checked!(
        /// Plant regressor `Φ(η₂, v, a)` (6×Θ), eqs (22)-(25).
        plant_regressor(eta2: [f64; 3], nu: [f64; 6], accel: [f64; 6]) -> [f64; 6 * N_THETA]);
    checked!(
        /// Controller regressor `Φ(η₂, v, v_r, a_r)` (6×Θ), eq (37).
        controller_regressor(eta2: [f64; 3], nu: [f64; 6], nu_r: [f64; 6], a_r: [f64; 6]) -> [f64; 6 * N_THETA]);
    checked!(
        /// The distinct non-acceleration regressor signals.
        regressor_signals(eta2: [f64; 3], nu: [f64; 6]) -> [f64; N_SIGNALS]);
    checked!(
        /// Filtered regressor `Φ_f` from the filter states, eq (27).
        filtered_regressor(signals: [f64; N_SIGNALS], nu: [f64; 6], w: [f64; 6], lambda_f: [f64; 1]) -> [f64; 6 * N_THETA]);

    /// Reference velocity `v_r`, eq (29).
    pub fn reference_velocity(
        &self,
        eta: &[f64; 6],
        traj: &TrajectorySample,
        gains: &ControlGains,
    ) -> Result<[f64; 6], KernelError> {
        finite("eta", eta)?;
        finite("traj", traj)?;
        self.check_pitch(eta[4])?;
        Ok(k::reference_velocity(eta, traj, &gains.kp))
    }

    /// Reference acceleration `v̇_r`, eq (30).
    pub fn reference_acceleration(
        &self,
        eta: &[f64; 6],
        nu: &[f64; 6],
        traj: &TrajectorySample,
        gains: &ControlGains,
    ) -> Result<[f64; 6], KernelError> {
        finite("eta", eta)?;
        finite("nu", nu)?;
        finite("traj", traj)?;
        self.check_pitch(eta[4])?;
        Ok(k::reference_acceleration(eta, nu, traj, &gains.kp))
    }

    /// Ideal control law, eqs (28)-(31).
    pub fn ideal_control(
        &self,
        eta: &[f64; 6],
        nu: &[f64; 6],
        traj: &TrajectorySample,
        gains: &ControlGains,
        params: &Theta,
    ) -> Result<[f64; 6], KernelError> {
        finite("eta", eta)?;
        finite("nu", nu)?;
        finite("traj", traj)?;
        finite("params", params)?;
        self.check_pitch(eta[4])?;
        Ok(k::ideal_control(
            eta, nu, traj, &gains.kp, &gains.kd, params,
        ))
    }

    /// Adaptive control law with estimate `theta_hat`, eq (38).
    pub fn adaptive_control(
        &self,
        eta: &[f64; 6],
        nu: &[f64; 6],
        traj: &TrajectorySample,
        gains: &ControlGains,
        theta_hat: &Theta,
    ) -> Result<[f64; 6], KernelError> {
        finite("eta", eta)?;
        finite("nu", nu)?;
        finite("traj", traj)?;
        finite("theta_hat", theta_hat)?;
        self.check_pitch(eta[4])?;
        Ok(k::adaptive_control(
            eta, nu, traj, &gains.kp, &gains.kd, theta_hat,
        ))
    }

    /// Ideal closed-loop right-hand side, state `[η; v]`.
    pub fn ideal_closed_loop_rhs(
        &self,
        state: &[f64; 12],
        traj: &TrajectorySample,
        gains: &ControlGains,
        params: &Theta,
    ) -> Result<[f64; 12], KernelError> {
        finite("state", state)?;
        finite("traj", traj)?;
        self.check_pitch(state[4])?;
        Ok(k::ideal_closed_loop_rhs(
            state, traj, &gains.kp, &gains.kd, params,
        ))
    }

    /// Ideal closed-loop Jacobian (12×12).
    pub fn ideal_closed_loop_jacobian(
        &self,
        state: &[f64; 12],
        traj: &TrajectorySample,
        gains: &ControlGains,
        params: &Theta,
    ) -> Result<[f64; 144], KernelError> {
        finite("state", state)?;
        finite("traj", traj)?;
        self.check_pitch(state[4])?;
        Ok(k::ideal_closed_loop_jacobian(
            state, traj, &gains.kp, &gains.kd, params,
        ))
    }

    /// Adaptive closed-loop right-hand side (state layout: the `OFFSET_*` constants).
    pub fn adaptive_closed_loop_rhs(
        &self,
        state: &[f64; ADAPTIVE_STATE_LEN],
        traj: &TrajectorySample,
        gains: &ControlGains,
        adaptive: &AdaptiveGains,
        params: &Theta,
    ) -> Result<[f64; ADAPTIVE_STATE_LEN], KernelError> {
        finite("state", state)?;
        finite("traj", traj)?;
        self.check_pitch(state[4])?;
        let filter = [adaptive.lambda_f, 1.0 / adaptive.eps_m];
        Ok(k::adaptive_closed_loop_rhs(
            state,
            traj,
            &gains.kp,
            &gains.kd,
            &adaptive.gamma,
            &adaptive.k_theta,
            &filter,
            params,
        ))
    }

    /// Jacobian of the stiff block `[η̇; v̇; θ̂']` w.r.t. `[η; v; θ̂]`.
    pub fn adaptive_closed_loop_stiff_jacobian(
        &self,
        state: &[f64; ADAPTIVE_STATE_LEN],
        traj: &TrajectorySample,
        gains: &ControlGains,
        adaptive: &AdaptiveGains,
        params: &Theta,
    ) -> Result<[f64; N_STIFF * N_STIFF], KernelError> {
        finite("state", state)?;
        finite("traj", traj)?;
        self.check_pitch(state[4])?;
        Ok(k::adaptive_closed_loop_stiff_jacobian(
            state,
            traj,
            &gains.kp,
            &gains.kd,
            &adaptive.gamma,
            &adaptive.k_theta,
            params,
        ))
    }

    /// Generalized Jacobian `J1` (12×12) of the ideal virtual system, eq (34).
    pub fn virtual_jacobian_ideal(
        &self,
        eta2: &[f64; 3],
        nu: &[f64; 6],
        gains: &ControlGains,
        params: &Theta,
    ) -> Result<[f64; 144], KernelError> {
        finite("eta2", eta2)?;
        finite("nu", nu)?;
        self.check_pitch(eta2[1])?;
        Ok(k::virtual_jacobian_ideal(
            eta2, nu, &gains.kp, &gains.kd, params,
        ))
    }

    /// Symmetric part of `J1`, eq (36).
    pub fn virtual_jacobian_ideal_sym(
        &self,
        nu: &[f64; 6],
        gains: &ControlGains,
        params: &Theta,
    ) -> Result<[f64; 144], KernelError> {
        finite("nu", nu)?;
        Ok(k::virtual_jacobian_ideal_sym(
            nu, &gains.kp, &gains.kd, params,
        ))
    }

    /// Generalized Jacobian `J2` of the adaptive virtual system, eq (48).
    #[allow(clippy::too_many_arguments)]
    pub fn virtual_jacobian_adaptive(
        &self,
        eta2: &[f64; 3],
        nu: &[f64; 6],
        nu_r: &[f64; 6],
        a_r: &[f64; 6],
        gains: &ControlGains,
        k_theta: &Theta,
        z: &[f64; N_MEMORY],
        params: &Theta,
    ) -> Result<[f64; N_VIRTUAL_ADAPTIVE * N_VIRTUAL_ADAPTIVE], KernelError> {
        finite("eta2", eta2)?;
        finite("nu", nu)?;
        finite("z", z)?;
        self.check_pitch(eta2[1])?;
        Ok(k::virtual_jacobian_adaptive(
            eta2, nu, nu_r, a_r, &gains.kp, &gains.kd, k_theta, z, params,
        ))
    }

    /// Symmetric part of `J2`, eq (50).
    pub fn virtual_jacobian_adaptive_sym(
        &self,
        nu: &[f64; 6],
        gains: &ControlGains,
        k_theta: &Theta,
        z: &[f64; N_MEMORY],
        params: &Theta,
    ) -> Result<[f64; N_VIRTUAL_ADAPTIVE * N_VIRTUAL_ADAPTIVE], KernelError> {
        finite("nu", nu)?;
        finite("z", z)?;
        Ok(k::virtual_jacobian_adaptive_sym(
            nu, &gains.kp, &gains.kd, k_theta, z, params,
        ))
    }
}

/// Index of `Z[i][j]` in the packed upper triangle used by the kernels.
/// The table is emitted by the generator from the one layout it uses for the kernels.
pub fn packed_index(i: usize, j: usize) -> usize {
    k::MEMORY_INDEX[i][j]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_index_matches_the_layout() {
        let mut k = 0;
        for i in 0..N_THETA {
            for j in i..N_THETA {
                assert_eq!(packed_index(i, j), k);
                assert_eq!(packed_index(j, i), k);
                k += 1;
            }
        }
        assert_eq!(k, N_MEMORY);
    }
}
