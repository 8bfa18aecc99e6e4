//! The ideal (12 states) and adaptive (348 states) closed loops as [`StiffSystem`]s over
//! the typed generated kernels, and the desired-trajectory sources.

use codegen::Tape;
use generated::remus;
use generated::vehicle::{
    ADAPTIVE_STATE_LEN, AdaptiveGains, ControlGains, N_STIFF, Theta, TrajectorySample, Vehicle,
    helix,
};

use crate::SimError;
use crate::integrate::StiffSystem;
use crate::scenario::{Scenario, TrajectorySpec};

/// Length of the adaptive state.
pub const N_ADAPTIVE: usize = ADAPTIVE_STATE_LEN;

/// Where `[η_d, η̇_d, η̈_d](t)` comes from.
pub enum TrajectorySource {
    /// The generated `helix` kernel (eq 52).
    Helix,
    /// A user trajectory: symbolic derivatives evaluated by the interpreter.
    Interpreted {
        /// Compiled tape `t ↦ 18 values`.
        tape: Tape,
        /// Reused scratch (no allocation after the first call).
        scratch: Vec<f64>,
    },
}

impl TrajectorySource {
    /// Build from a scenario's specification.
    pub fn from_spec(spec: &TrajectorySpec, file: &str) -> Result<Self, SimError> {
        match spec {
            TrajectorySpec::Builtin { .. } => Ok(TrajectorySource::Helix),
            TrajectorySpec::Expressions { source, .. } => {
                let mut t = codegen::Trajectory::from_str(source, file).map_err(|e| {
                    SimError::Scenario {
                        file: file.to_string(),
                        field: e.field.clone(),
                        message: e.message.clone(),
                    }
                })?;
                let outs = t.with_derivatives();
                let tape =
                    Tape::new(&t.arena, &[t.time], &outs).map_err(|e| SimError::Scenario {
                        file: file.to_string(),
                        field: "trajectory".into(),
                        message: e.to_string(),
                    })?;
                let scratch = Vec::with_capacity(4096);
                Ok(TrajectorySource::Interpreted { tape, scratch })
            }
        }
    }

    /// `[η_d, η̇_d, η̈_d](t)`.
    pub fn sample(&mut self, t: f64) -> TrajectorySample {
        match self {
            TrajectorySource::Helix => helix(t),
            TrajectorySource::Interpreted { tape, scratch } => {
                let mut out = [0.0; 18];
                tape.eval_into(&[t], scratch, &mut out);
                out
            }
        }
    }
}

fn kernel_err(time: f64) -> impl Fn(generated::KernelError) -> SimError {
    move |source| SimError::Kernel { time, source }
}

/// The ideal closed loop, state `[η; v]`.
pub struct IdealLoop {
    /// Validated kernels.
    pub vehicle: Vehicle,
    /// Gains.
    pub gains: ControlGains,
    /// True parameters (known to the ideal controller).
    pub theta: Theta,
    /// Desired trajectory.
    pub trajectory: TrajectorySource,
}

impl StiffSystem<12, 12> for IdealLoop {
    fn rhs(&mut self, t: f64, x: &[f64; 12], dx: &mut [f64; 12]) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        *dx = self
            .vehicle
            .ideal_closed_loop_rhs(x, &tr, &self.gains, &self.theta)
            .map_err(kernel_err(t))?;
        Ok(())
    }

    fn jacobian(
        &mut self,
        t: f64,
        x: &[f64; 12],
        stiff: &mut [[f64; 12]; 12],
        _diag: &mut [f64; 12],
    ) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        let j = self
            .vehicle
            .ideal_closed_loop_jacobian(x, &tr, &self.gains, &self.theta)
            .map_err(kernel_err(t))?;
        for (i, row) in stiff.iter_mut().enumerate() {
            row.copy_from_slice(&j[i * 12..(i + 1) * 12]);
        }
        Ok(())
    }
}

/// The adaptive closed loop (plant, controller, adaptive law, filters, memory).
pub struct AdaptiveLoop {
    /// Validated kernels.
    pub vehicle: Vehicle,
    /// Gains.
    pub gains: ControlGains,
    /// Adaptive-law settings.
    pub adaptive: AdaptiveGains,
    /// True plant parameters.
    pub theta: Theta,
    /// Desired trajectory.
    pub trajectory: TrajectorySource,
}

impl StiffSystem<N_ADAPTIVE, N_STIFF> for AdaptiveLoop {
    fn rhs(
        &mut self,
        t: f64,
        x: &[f64; N_ADAPTIVE],
        dx: &mut [f64; N_ADAPTIVE],
    ) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        *dx = self
            .vehicle
            .adaptive_closed_loop_rhs(x, &tr, &self.gains, &self.adaptive, &self.theta)
            .map_err(kernel_err(t))?;
        Ok(())
    }

    fn jacobian(
        &mut self,
        t: f64,
        x: &[f64; N_ADAPTIVE],
        stiff: &mut [[f64; N_STIFF]; N_STIFF],
        diag: &mut [f64; N_ADAPTIVE],
    ) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        let j = self
            .vehicle
            .adaptive_closed_loop_stiff_jacobian(x, &tr, &self.gains, &self.adaptive, &self.theta)
            .map_err(kernel_err(t))?;
        for (i, row) in stiff.iter_mut().enumerate() {
            row.copy_from_slice(&j[i * N_STIFF..(i + 1) * N_STIFF]);
        }
        // The slow states are linear with exactly these diagonals.
        for (i, d) in diag.iter_mut().enumerate().skip(N_STIFF) {
            *d = if i < remus::OFFSET_MEMORY {
                -self.adaptive.lambda_f
            } else {
                -1.0 / self.adaptive.eps_m
            };
        }
        Ok(())
    }
}

/// Gains of a scenario in kernel form.
pub fn control_gains(s: &Scenario) -> ControlGains {
    ControlGains { kp: s.kp, kd: s.kd }
}

/// Adaptive gains of a scenario in kernel form (`None` for the ideal controller).
pub fn adaptive_gains(s: &Scenario) -> Option<AdaptiveGains> {
    s.adaptive().map(|a| a.gains())
}

/// Initial adaptive state: `η(0), v(0), θ̂(0)`, filters at rest (`w(0) = v(0)`), `Z = 0`, `q = 0`.
pub fn adaptive_initial_state(s: &Scenario) -> [f64; N_ADAPTIVE] {
    let mut x = [0.0; N_ADAPTIVE];
    x[..6].copy_from_slice(&s.eta0);
    x[6..12].copy_from_slice(&s.nu0);
    if let Some(a) = &s.adaptive {
        x[remus::OFFSET_THETA_HAT..remus::OFFSET_THETA_HAT + remus::N_THETA]
            .copy_from_slice(&a.theta_hat0);
    }
    x[remus::OFFSET_VELOCITY_FILTER..remus::OFFSET_VELOCITY_FILTER + 6].copy_from_slice(&s.nu0);
    x
}
