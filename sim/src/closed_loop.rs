//! The ideal (12 states) and adaptive (model-sized) closed loops of any model as
//! [`StiffSystem`]s over its checked kernels, and the desired-trajectory sources.

use codegen::Tape;
use generated::vehicle::{ControlGains, TrajectorySample, helix};

use std::sync::Arc;

use crate::SimError;
use crate::integrate::StiffSystem;
use crate::measurement::{Measurement, NoiseSequence};
use crate::model::{AdaptiveGains, Model};
use crate::scenario::{Scenario, TrajectorySpec};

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

/// The trajectory file the generated `helix` kernel was derived from (build time), for
/// its interval enclosure.
const HELIX_SOURCE: &str = include_str!("../../models/trajectories/helix.toml");

/// The tape `t ↦ [η_d, η̇_d, η̈_d]` of a trajectory file's text.
fn trajectory_tape(source: &str, file: &str) -> Result<Tape, SimError> {
    trajectory_tape_of(source, file, codegen::Trajectory::with_derivatives)
}

/// The tape of `outputs` of the trajectory in `source`.
fn trajectory_tape_of(
    source: &str,
    file: &str,
    outputs: fn(&mut codegen::Trajectory) -> Vec<codegen::NodeId>,
) -> Result<Tape, SimError> {
    let mut t = codegen::Trajectory::from_str(source, file).map_err(|e| SimError::Scenario {
        file: file.to_string(),
        field: e.field.clone(),
        message: e.message.clone(),
    })?;
    let outs = outputs(&mut t);
    Tape::new(&t.arena, &[t.time], &outs).map_err(|e| SimError::Scenario {
        file: file.to_string(),
        field: "trajectory".into(),
        message: e.to_string(),
    })
}

impl TrajectorySource {
    /// Build from a scenario's specification.
    pub fn from_spec(spec: &TrajectorySpec, file: &str) -> Result<Self, SimError> {
        match spec {
            TrajectorySpec::Builtin { .. } => Ok(TrajectorySource::Helix),
            TrajectorySpec::Expressions { source, .. } => {
                let tape = trajectory_tape(source, file)?;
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

/// `[η_d, η̇_d, η̈_d]` enclosed over whole time intervals (interval arithmetic on the
/// trajectory's symbolic derivatives, outward rounded): what a proof needs between the
/// points where [`TrajectorySource::sample`] is evaluated. The built-in `helix` is enclosed
/// from the trajectory file its generated kernel was derived from.
pub struct TrajectoryEnclosure {
    tape: Tape,
    /// `[η̇_d, η̈_d, η⃛_d]`.
    rates: Tape,
}

impl TrajectoryEnclosure {
    /// Build from a scenario's specification.
    pub fn from_spec(spec: &TrajectorySpec, file: &str) -> Result<Self, SimError> {
        let (source, file) = match spec {
            TrajectorySpec::Builtin { .. } => (HELIX_SOURCE, "models/trajectories/helix.toml"),
            TrajectorySpec::Expressions { source, .. } => (source.as_str(), file),
        };
        Ok(TrajectoryEnclosure {
            tape: trajectory_tape(source, file)?,
            rates: trajectory_tape_of(source, file, codegen::Trajectory::rates)?,
        })
    }

    /// Every output encloses its exact value for every `t ∈ [t0, t1]`.
    pub fn over(&self, t0: f64, t1: f64) -> Vec<kernel_api::Interval> {
        self.tape.eval_interval(&[Self::time(t0, t1)])
    }

    /// `[η̇_d, η̈_d, η⃛_d]` (the rates of [`TrajectoryEnclosure::over`]'s outputs), enclosed
    /// for every `t ∈ [t0, t1]`.
    pub fn rates_over(&self, t0: f64, t1: f64) -> Vec<kernel_api::Interval> {
        self.rates.eval_interval(&[Self::time(t0, t1)])
    }

    fn time(t0: f64, t1: f64) -> kernel_api::Interval {
        kernel_api::Interval {
            lo: t0.min(t1),
            hi: t0.max(t1),
        }
    }
}

/// The ideal closed loop, state `[η; v]`.
pub struct IdealLoop {
    /// The model.
    pub model: Model,
    /// Gains.
    pub gains: ControlGains,
    /// True plant parameters.
    pub theta: Vec<f64>,
    /// The parameters the controller uses (`theta` unless the scenario has `[design]`).
    pub design: Vec<f64>,
    /// Desired trajectory.
    pub trajectory: TrajectorySource,
    /// Scratch for the 12×12 Jacobian.
    pub jacobian: Vec<f64>,
    /// Sensor noise: the controller runs on measurements.
    pub measurement: Option<Measurement>,
    /// Thrust allocation when the model has actuators: `τ` is allocated, saturated, and
    /// the plant receives `T u`.
    pub actuators: Option<Actuation>,
}

/// Thrusters in the loop: the allocator, the actuators' time constants and scratch.
///
/// With time constants `T_i > 0` each thruster is a first-order lag, `u̇_i = (c_i − u_i)/T_i`
/// with `c` the saturated command, and its output `u_i` is a state appended after the
/// loop's own states (starting at rest, `u(0) = 0`; the W-method's matrix has `−1/T_i`
/// on their diagonal). Without time constants the plant receives `T sat(T_W⁺ τ)` at once.
pub struct Actuation {
    /// The allocator.
    pub allocation: crate::allocation::Allocation,
    /// Commands.
    pub u: Vec<f64>,
    /// Which commands saturated.
    pub saturated: Vec<bool>,
    /// First-order time constants (empty: instantaneous actuators).
    pub time_constants: Vec<f64>,
}

impl Actuation {
    /// The model's thrusters, if it has any, with their command limits scaled by
    /// `limit_scale`; errors name the model's file.
    pub fn of(model: &Model, limit_scale: f64) -> Result<Option<Actuation>, SimError> {
        let Some(a) = &model.layout().actuators else {
            return Ok(None);
        };
        let file = &model.layout().file;
        let a = a.with_limit_scale(limit_scale);
        let allocation = crate::allocation::Allocation::new(&a, file)?;
        let n = allocation.count();
        let lagged = a.time_constants.iter().filter(|t| **t > 0.0).count();
        if lagged != 0 && lagged != n {
            return Err(SimError::Scenario {
                file: file.clone(),
                field: "actuators.time_constant".into(),
                message: format!(
                    "{lagged} of {n} actuators have a time constant: give one to every actuator, or to none"
                ),
            });
        }
        Ok(Some(Actuation {
            allocation,
            u: vec![0.0; n],
            saturated: vec![false; n],
            time_constants: if lagged == n {
                a.time_constants.clone()
            } else {
                Vec::new()
            },
        }))
    }

    /// Number of actuator states appended to the loop's state.
    pub fn n_states(&self) -> usize {
        self.time_constants.len()
    }

    /// The force the plant receives, and the actuator states' derivatives when they are
    /// lagged: `tau` is the controller's, `lagged` the actuator outputs (the tail of the
    /// state; empty for instantaneous actuators).
    pub fn force(&mut self, tau: &[f64; 6], lagged: &[f64], du: &mut [f64]) -> [f64; 6] {
        let applied = self
            .allocation
            .allocate_into(tau, &mut self.u, &mut self.saturated);
        if self.time_constants.is_empty() {
            return applied;
        }
        for (i, d) in du.iter_mut().enumerate() {
            *d = (self.u[i] - lagged[i]) / self.time_constants[i];
        }
        self.allocation.apply(lagged)
    }
}

/// Length of the loop state with the actuator states of `a`.
fn with_actuators(len: usize, a: &Option<Actuation>) -> usize {
    len + a.as_ref().map_or(0, Actuation::n_states)
}

/// `−1/T_i` on the diagonal of the actuator states (from `base` on).
fn actuator_diagonal(a: &Option<Actuation>, base: usize, diag: &mut [f64]) {
    if let Some(a) = a {
        for (i, t) in a.time_constants.iter().enumerate() {
            diag[base + i] = -1.0 / t;
        }
    }
}

/// The scenario's sensor noise as the loops see it (`None` without `[sensor_noise]`).
pub fn measurement_of(s: &Scenario) -> Option<Measurement> {
    s.sensor_noise()
        .map(|n| Measurement::new(Arc::new(NoiseSequence::new(n, s.duration()))))
}

/// `[η; v]` as the controller sees it: measured, or the true state.
fn observed(m: &Option<Measurement>, x: &[f64]) -> [f64; 12] {
    match m {
        Some(m) => m.measure(x),
        None => std::array::from_fn(|i| x[i]),
    }
}

/// The end of the current sensor sample (no breakpoint without sensor noise).
fn breakpoint(m: &Option<Measurement>) -> f64 {
    m.as_ref()
        .map_or(f64::INFINITY, Measurement::next_breakpoint)
}

/// Enter the sensor sample in force at `t`.
fn enter_piece(m: &mut Option<Measurement>, t: f64) {
    if let Some(m) = m {
        m.enter(t);
    }
}

impl IdealLoop {
    /// The ideal loop of a scenario.
    pub fn new(s: &Scenario) -> Result<IdealLoop, SimError> {
        Ok(IdealLoop {
            model: s.model().clone(),
            gains: control_gains(s),
            theta: s.theta_true(),
            design: s.theta_design(),
            trajectory: TrajectorySource::from_spec(s.trajectory(), s.source())?,
            jacobian: vec![0.0; 144],
            actuators: Actuation::of(s.model(), s.actuator_limit_scale())?,
            measurement: measurement_of(s),
        })
    }
}

impl StiffSystem for IdealLoop {
    fn dims(&self) -> (usize, usize) {
        (with_actuators(12, &self.actuators), 12)
    }

    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        if self.actuators.is_none() && self.measurement.is_none() && self.design == self.theta {
            // the generated closed-loop kernel: controller and plant in one
            return self
                .model
                .ideal_closed_loop_rhs(t, x, &tr, &self.gains, &self.theta, dx);
        }
        let seen = observed(&self.measurement, x);
        let mut tau = [0.0; 6];
        let (eta_m, nu_m) = seen.split_at(6);
        self.model.control(
            t,
            false,
            eta_m,
            nu_m,
            &tr,
            &self.gains,
            &self.design,
            &mut tau,
        )?;
        let (plant, du) = dx.split_at_mut(12);
        let applied = match &mut self.actuators {
            Some(act) => act.force(&tau, &x[12..], du),
            None => tau,
        };
        self.model
            .plant_rhs(t, &x[..6], &x[6..12], &applied, &self.theta, plant)
    }

    fn next_breakpoint(&self) -> f64 {
        breakpoint(&self.measurement)
    }

    fn enter_piece(&mut self, t: f64) {
        enter_piece(&mut self.measurement, t);
    }

    /// The closed loop's Jacobian without saturation: with thrusters that saturate it is
    /// an approximation, which a W-method tolerates without losing order.
    fn jacobian(
        &mut self,
        t: f64,
        x: &[f64],
        stiff: &mut [f64],
        _diag: &mut [f64],
    ) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        actuator_diagonal(&self.actuators, 12, _diag);
        self.model
            .ideal_closed_loop_jacobian(t, &x[..12], &tr, &self.gains, &self.design, stiff)
    }
}

/// The adaptive closed loop (plant, controller, adaptive law, filters, memory).
pub struct AdaptiveLoop {
    /// The model.
    pub model: Model,
    /// Gains.
    pub gains: ControlGains,
    /// Adaptive-law settings.
    pub adaptive: AdaptiveGains,
    /// True plant parameters.
    pub theta: Vec<f64>,
    /// Desired trajectory.
    pub trajectory: TrajectorySource,
    /// Thrust allocation when the model has actuators.
    pub actuators: Option<Actuation>,
    /// Scratch: θ̂.
    pub theta_hat: Vec<f64>,
    /// Sensor noise: the controller and the adaptive law run on measurements.
    pub measurement: Option<Measurement>,
    /// Scratch: the loop state with `[η; v]` replaced by the measurement.
    pub seen: Vec<f64>,
}

impl AdaptiveLoop {
    /// The adaptive loop of a scenario (`None` for an ideal-controller scenario).
    pub fn new(s: &Scenario) -> Result<Option<AdaptiveLoop>, SimError> {
        let Some(a) = s.adaptive() else {
            return Ok(None);
        };
        Ok(Some(AdaptiveLoop {
            model: s.model().clone(),
            gains: control_gains(s),
            adaptive: a.gains(),
            theta: s.theta_true(),
            trajectory: TrajectorySource::from_spec(s.trajectory(), s.source())?,
            actuators: Actuation::of(s.model(), s.actuator_limit_scale())?,
            theta_hat: vec![0.0; s.model().n_theta()],
            measurement: measurement_of(s),
            seen: vec![0.0; s.model().layout().adaptive.len],
        }))
    }
}

impl StiffSystem for AdaptiveLoop {
    fn dims(&self) -> (usize, usize) {
        let l = self.model.layout();
        (with_actuators(l.adaptive.len, &self.actuators), l.n_stiff())
    }

    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        if self.actuators.is_none() && self.measurement.is_none() {
            return self.model.adaptive_closed_loop_rhs(
                t,
                x,
                &tr,
                &self.gains,
                &self.adaptive,
                &self.theta,
                dx,
            );
        }
        let len = self.model.layout().adaptive.len;
        // the controller's side (control law, adaptive law, filters, memory) sees the
        // measured [η; v]; the plant below moves with the true state
        self.seen.copy_from_slice(&x[..len]);
        self.seen[..12].copy_from_slice(&observed(&self.measurement, x));
        let off = self.model.layout().adaptive.theta_hat;
        let n = self.theta_hat.len();
        self.theta_hat.copy_from_slice(&x[off..off + n]);
        let mut tau = [0.0; 6];
        self.model.control(
            t,
            true,
            &self.seen[..6],
            &self.seen[6..12],
            &tr,
            &self.gains,
            &self.theta_hat,
            &mut tau,
        )?;
        let (own, du) = dx.split_at_mut(len);
        let applied = match &mut self.actuators {
            Some(act) => act.force(&tau, &x[len..], du),
            None => tau,
        };
        self.model.adaptive_closed_loop_rhs_applied(
            t,
            &self.seen,
            &tr,
            &self.gains,
            &self.adaptive,
            &self.theta,
            &applied,
            own,
        )?;
        if self.measurement.is_some() {
            let plant = &mut own[..12];
            self.model
                .plant_rhs(t, &x[..6], &x[6..12], &applied, &self.theta, plant)?;
        }
        Ok(())
    }

    fn next_breakpoint(&self) -> f64 {
        breakpoint(&self.measurement)
    }

    fn enter_piece(&mut self, t: f64) {
        enter_piece(&mut self.measurement, t);
    }

    fn jacobian(
        &mut self,
        t: f64,
        x: &[f64],
        stiff: &mut [f64],
        diag: &mut [f64],
    ) -> Result<(), SimError> {
        let tr = self.trajectory.sample(t);
        let len = self.model.layout().adaptive.len;
        self.model.adaptive_closed_loop_stiff_jacobian(
            t,
            &x[..len],
            &tr,
            &self.gains,
            &self.adaptive,
            &self.theta,
            stiff,
        )?;
        // The slow states are linear with exactly these diagonals.
        let l = self.model.layout();
        let (n_stiff, memory) = (l.n_stiff(), l.adaptive.memory);
        actuator_diagonal(&self.actuators, len, diag);
        for (i, d) in diag[..len].iter_mut().enumerate().skip(n_stiff) {
            *d = if i < memory {
                -self.adaptive.lambda_f
            } else {
                -1.0 / self.adaptive.eps_m
            };
        }
        Ok(())
    }
}

/// What the controller commands along a recorded run: the control law on the measured
/// `[η; v]` (sensor noise at the output instant, when the scenario has it) with θ̂ from
/// the adaptive state or, for the ideal controller, the Θ it was designed with. Shared by
/// the time-series recorder and the sweeps' metrics observer.
pub struct CommandedForce {
    model: Model,
    gains: ControlGains,
    adaptive: bool,
    design: Vec<f64>,
    measurement: Option<Measurement>,
    theta_hat: Vec<f64>,
}

impl CommandedForce {
    /// The controller of scenario `s`.
    pub fn new(s: &Scenario) -> CommandedForce {
        CommandedForce {
            model: s.model().clone(),
            gains: control_gains(s),
            adaptive: s.controller() == crate::ControllerKind::Adaptive,
            design: s.theta_design(),
            measurement: measurement_of(s),
            theta_hat: vec![0.0; s.model().n_theta()],
        }
    }

    /// `τ` at `(t, x)` with the desired trajectory sample `traj`.
    pub fn at(&mut self, t: f64, x: &[f64], traj: &TrajectorySample) -> Result<[f64; 6], SimError> {
        if self.adaptive {
            let l = self.model.layout().adaptive;
            self.theta_hat
                .copy_from_slice(&x[l.theta_hat..l.theta_hat + l.n_theta]);
        } else {
            self.theta_hat.copy_from_slice(&self.design);
        }
        let seen = match &self.measurement {
            Some(m) => m.measure_at(t, x),
            None => std::array::from_fn(|i| x[i]),
        };
        let mut tau = [0.0; 6];
        let (eta_m, nu_m) = seen.split_at(6);
        self.model.control(
            t,
            self.adaptive,
            eta_m,
            nu_m,
            traj,
            &self.gains,
            &self.theta_hat,
            &mut tau,
        )?;
        Ok(tau)
    }

    /// The parameters of the last [`CommandedForce::at`] (θ̂, or the design Θ).
    pub fn parameters(&self) -> &[f64] {
        &self.theta_hat
    }
}

/// Gains of a scenario in kernel form.
pub fn control_gains(s: &Scenario) -> ControlGains {
    ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    }
}

/// Initial adaptive state: `η(0), v(0), θ̂(0)`, filters at rest (`w(0) = v(0)`), `Z = 0`, `q = 0`.
pub fn adaptive_initial_state(s: &Scenario) -> Vec<f64> {
    let l = &s.model().layout().adaptive;
    let mut x = vec![0.0; l.len];
    x[..6].copy_from_slice(&s.eta0());
    x[6..12].copy_from_slice(&s.nu0());
    if let Some(a) = s.adaptive() {
        x[l.theta_hat..l.theta_hat + a.theta_hat0.len()].copy_from_slice(&a.theta_hat0);
    }
    x[l.velocity_filter..l.velocity_filter + 6].copy_from_slice(&s.nu0());
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_enclosure_contains_every_sample_of_its_interval_and_is_tight() {
        let spec = TrajectorySpec::Builtin {
            name: "helix".into(),
        };
        let enclosure = TrajectoryEnclosure::from_spec(&spec, "builtin").unwrap();
        let mut source = TrajectorySource::from_spec(&spec, "builtin").unwrap();
        for (t0, t1) in [(0.0, 0.0), (0.0, 0.01), (37.3, 37.31), (99.99, 100.0)] {
            let e = enclosure.over(t0, t1);
            for k in 0..=10 {
                let t = t0 + (t1 - t0) * k as f64 / 10.0;
                let x = source.sample(t);
                for i in 0..18 {
                    // the generated kernel's own rounding lies within a few ulp of the box
                    let slack = 1e-12 * (1.0 + x[i].abs());
                    assert!(
                        e[i].lo - slack <= x[i] && x[i] <= e[i].hi + slack,
                        "t = {t}, output {i}: {} ∉ {:?}",
                        x[i],
                        e[i]
                    );
                }
            }
            // a 0.01 s box of a 1 m/s trajectory is a few cm wide, not a blanket bound
            assert!(e[0].hi - e[0].lo < 0.05, "{:?}", e[0]);
        }
    }
}
