//! One sweep sample, metrics only: the scenario's closed loop integrated exactly as
//! `simulate` would, with an observer that keeps running sums instead of the time
//! series (no rows, no per-row eigen-decomposition; `λ_min(Z)` once, at the end).

use nalgebra::DMatrix;

use super::plan::MetricSettings;
use sim::closed_loop::{Actuation, CommandedForce, TrajectorySource};
use sim::integrate::Observer;
use sim::model::Model;
use sim::{ControllerKind, Scenario, SimError};

/// How a sample ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Ran to the end inside the certified region.
    Ok,
    /// Ran to the end, but the state left the region the certificate covers.
    LeftRegion,
    /// The state stopped being finite, reached the pitch singularity, or the position
    /// error passed the plan's divergence bound.
    Diverged,
    /// The integrator's step size collapsed.
    IntegratorFailure,
    /// The sample used up the plan's work budget (`integrator.max_steps` or
    /// `integrator.max_rhs_evaluations`) before the end.
    BudgetExceeded,
    /// The sample's scenario was refused (e.g. a drawn plant that is not physical).
    Invalid,
}

impl Status {
    /// Lower-case name as written in the results.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::LeftRegion => "left_region",
            Status::Diverged => "diverged",
            Status::IntegratorFailure => "integrator_failure",
            Status::BudgetExceeded => "budget_exceeded",
            Status::Invalid => "invalid",
        }
    }

    /// Every status, in the order reports list them.
    pub const ALL: [Status; 6] = [
        Status::Ok,
        Status::LeftRegion,
        Status::Diverged,
        Status::IntegratorFailure,
        Status::BudgetExceeded,
        Status::Invalid,
    ];

    /// Parse [`Status::as_str`].
    pub fn parse(s: &str) -> Option<Status> {
        Status::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// Whether the run failed (did not reach the end).
    pub fn failed(self) -> bool {
        !matches!(self, Status::Ok | Status::LeftRegion)
    }
}

/// Metrics of a run that reached the end.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Completed {
    /// RMS of `|η₁ − η₁d|` on the window `[settle_time, T]` [m].
    pub rms_position_error: f64,
    /// Largest `|η₁ − η₁d|` on the window [m].
    pub max_position_error: f64,
    /// Largest `|η_i − η_di|` per axis on the window.
    pub max_abs_error: [f64; 6],
    /// First time after which `|η₁ − η₁d|` stays within the convergence tolerance
    /// (`None`: still outside at the end).
    pub convergence_time: Option<f64>,
    /// Largest `|τ_i|` per axis (controller output).
    pub peak_abs_tau: [f64; 6],
    /// RMS of `|τ|` over the run.
    pub rms_tau: f64,
    /// Fraction of the output instants with some actuator saturated (models with
    /// `[actuators]` only).
    pub saturation_fraction: Option<f64>,
    /// Final estimate errors per parameter, relative (absolute where the true value is
    /// 0), adaptive controller only.
    pub estimate_errors: Option<Vec<f64>>,
    /// `λ_min(Z(T))`, adaptive controller only.
    pub lambda_min_z_final: Option<f64>,
}

/// Everything recorded about one sample.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleMetrics {
    /// How it ended.
    pub status: Status,
    /// When it failed, or first left the region.
    pub status_time: Option<f64>,
    /// What failed (empty when nothing did).
    pub message: String,
    /// Metrics of a run that reached the end.
    pub completed: Option<Completed>,
    /// Largest `|v_i| / v_max,i` over the run (up to a failure).
    pub max_velocity_fraction: f64,
    /// Largest `|θ| / θ_max` over the run.
    pub max_pitch_fraction: f64,
    /// Accepted integrator steps (a run that failed reports none).
    pub steps_accepted: Option<u64>,
    /// Right-hand-side evaluations.
    pub rhs_evaluations: Option<u64>,
}

impl SampleMetrics {
    /// A sample whose scenario was refused before it ran.
    pub fn refused(message: String) -> SampleMetrics {
        failed(Status::Invalid, None, message, None)
    }
}

/// The observer: running sums over the output instants.
struct MetricsObserver {
    model: Model,
    adaptive: bool,
    force: CommandedForce,
    trajectory: TrajectorySource,
    actuation: Option<Actuation>,
    settings: MetricSettings,
    settle_time: f64,
    velocity_max: [f64; 6],
    theta_max: f64,
    // sums
    n: usize,
    n_win: usize,
    sq_pos_win: f64,
    max_pos_win: f64,
    max_abs_err: [f64; 6],
    last_outside: Option<f64>,
    first_inside_after: Option<f64>,
    peak_tau: [f64; 6],
    sq_tau: f64,
    saturated_rows: usize,
    max_v_frac: f64,
    max_pitch_frac: f64,
    left_region_at: Option<f64>,
    last_state: Vec<f64>,
}

impl MetricsObserver {
    fn new(s: &Scenario, settings: MetricSettings) -> Result<MetricsObserver, SimError> {
        let model = s.model().clone();
        let layout = model.layout();
        Ok(MetricsObserver {
            adaptive: s.controller() == ControllerKind::Adaptive,
            force: CommandedForce::new(s),
            trajectory: TrajectorySource::from_spec(s.trajectory(), s.source())?,
            actuation: Actuation::of(&model, s.actuator_limit_scale())?,
            settings,
            settle_time: s.settle_time(),
            velocity_max: layout.velocity_max,
            theta_max: layout.theta_max,
            n: 0,
            n_win: 0,
            sq_pos_win: 0.0,
            max_pos_win: 0.0,
            max_abs_err: [0.0; 6],
            last_outside: None,
            first_inside_after: None,
            peak_tau: [0.0; 6],
            sq_tau: 0.0,
            saturated_rows: 0,
            max_v_frac: 0.0,
            max_pitch_frac: 0.0,
            left_region_at: None,
            last_state: Vec::new(),
            model,
        })
    }

    fn region(&mut self, t: f64, x: &[f64]) {
        let vf = (0..6)
            .map(|i| x[6 + i].abs() / self.velocity_max[i])
            .fold(0.0, f64::max);
        let pf = x[4].abs() / self.theta_max;
        self.max_v_frac = self.max_v_frac.max(vf);
        self.max_pitch_frac = self.max_pitch_frac.max(pf);
        if (vf > 1.0 || pf > 1.0) && self.left_region_at.is_none() {
            self.left_region_at = Some(t);
        }
    }

    /// `|η₁ − η₁d|`, or the divergence error when it passes the plan's bound.
    fn position_error(&self, t: f64, x: &[f64], eta_d: &[f64]) -> Result<f64, SimError> {
        let pos = (0..3)
            .map(|i| (x[i] - eta_d[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if pos.is_nan() || pos > self.settings.divergence_bound {
            return Err(SimError::Diverged {
                time: t,
                message: format!(
                    "the position error {pos:.4e} m exceeds the plan's divergence bound {} m",
                    self.settings.divergence_bound
                ),
            });
        }
        Ok(pos)
    }

    fn tracking(&mut self, t: f64, x: &[f64], eta_d: &[f64]) -> Result<(), SimError> {
        let pos = self.position_error(t, x, eta_d)?;
        if t >= self.settle_time {
            self.n_win += 1;
            self.sq_pos_win += pos * pos;
            self.max_pos_win = self.max_pos_win.max(pos);
            for a in 0..6 {
                self.max_abs_err[a] = self.max_abs_err[a].max((x[a] - eta_d[a]).abs());
            }
        }
        if pos > self.settings.convergence_tolerance {
            self.last_outside = Some(t);
            self.first_inside_after = None;
        } else if self.first_inside_after.is_none() {
            self.first_inside_after = Some(t);
        }
        Ok(())
    }

    fn effort(&mut self, t: f64, x: &[f64], traj: &[f64; 18]) -> Result<(), SimError> {
        let tau = self.force.at(t, x, traj)?;
        for a in 0..6 {
            self.peak_tau[a] = self.peak_tau[a].max(tau[a].abs());
            self.sq_tau += tau[a] * tau[a];
        }
        if let Some(act) = &mut self.actuation {
            act.allocation
                .allocate_into(&tau, &mut act.u, &mut act.saturated);
            if act.saturated.iter().any(|s| *s) {
                self.saturated_rows += 1;
            }
        }
        Ok(())
    }

    fn completed(&self, s: &Scenario) -> Completed {
        let rows = self.n.max(1) as f64;
        let (estimate_errors, lambda_min_z_final) = if self.adaptive {
            let layout = self.model.layout();
            let l = layout.adaptive;
            let hat = &self.last_state[l.theta_hat..l.theta_hat + l.n_theta];
            let truth = s.theta_true();
            let errors = hat
                .iter()
                .zip(&truth)
                .map(|(h, t)| (h - t).abs() / if *t == 0.0 { 1.0 } else { t.abs() })
                .collect();
            let z: DMatrix<f64> = sim::run::memory_matrix(layout, &self.last_state);
            let lam = sim::eigen::SymmetricEigenvalues::default()
                .compute(z.nrows(), |i, j| z[(i, j)])
                .map_or(f64::NAN, |e| e[0]);
            (Some(errors), Some(lam))
        } else {
            (None, None)
        };
        Completed {
            rms_position_error: (self.sq_pos_win / self.n_win.max(1) as f64).sqrt(),
            max_position_error: self.max_pos_win,
            max_abs_error: self.max_abs_err,
            convergence_time: match (self.last_outside, self.first_inside_after) {
                (None, _) => Some(0.0),
                (Some(_), inside) => inside,
            },
            peak_abs_tau: self.peak_tau,
            rms_tau: (self.sq_tau / rows).sqrt(),
            saturation_fraction: self
                .actuation
                .as_ref()
                .map(|_| self.saturated_rows as f64 / rows),
            estimate_errors,
            lambda_min_z_final,
        }
    }
}

impl Observer for MetricsObserver {
    /// The divergence bound is checked after every step, not only at output times: a
    /// plant that runs off would otherwise collapse the step size before the next one.
    fn accepted(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
        let traj = self.trajectory.sample(t);
        self.position_error(t, x, &traj[..6]).map(|_| ())
    }

    fn observe(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
        let traj = self.trajectory.sample(t);
        self.region(t, x);
        self.tracking(t, x, &traj[..6])?;
        self.effort(t, x, &traj)?;
        self.n += 1;
        self.last_state.clear();
        self.last_state.extend_from_slice(x);
        Ok(())
    }
}

/// Run one sample's scenario and return its metrics. Never an error: a failure is a
/// status with its time and message.
pub fn run_metrics(s: &Scenario, settings: MetricSettings) -> SampleMetrics {
    let mut obs = match MetricsObserver::new(s, settings) {
        Ok(o) => o,
        Err(e) => return SampleMetrics::refused(e.to_string()),
    };
    match sim::run::integrate_scenario(s, &mut obs) {
        Ok(stats) => {
            let (status, status_time) = match obs.left_region_at {
                Some(t) => (Status::LeftRegion, Some(t)),
                None => (Status::Ok, None),
            };
            SampleMetrics {
                status,
                status_time,
                message: String::new(),
                completed: Some(obs.completed(s)),
                max_velocity_fraction: obs.max_v_frac,
                max_pitch_fraction: obs.max_pitch_frac,
                steps_accepted: Some(stats.steps_accepted),
                rhs_evaluations: Some(stats.rhs_evaluations),
            }
        }
        Err(e) => {
            let (status, time) = match &e {
                SimError::NonFinite { time, .. }
                | SimError::Kernel { time, .. }
                | SimError::Diverged { time, .. } => (Status::Diverged, Some(*time)),
                SimError::StepSizeTooSmall { time, .. } => (Status::IntegratorFailure, Some(*time)),
                SimError::WorkBudgetExceeded { time, .. } => (Status::BudgetExceeded, Some(*time)),
                SimError::Scenario { .. } | SimError::Io { .. } => (Status::Invalid, None),
                // a sweep sample is never watched, so never cancelled
                SimError::Cancelled { time } => (Status::Invalid, Some(*time)),
            };
            failed(status, time, e.to_string(), Some(&obs))
        }
    }
}

fn failed(
    status: Status,
    time: Option<f64>,
    message: String,
    obs: Option<&MetricsObserver>,
) -> SampleMetrics {
    SampleMetrics {
        status,
        status_time: time,
        message,
        completed: None,
        max_velocity_fraction: obs.map_or(f64::NAN, |o| o.max_v_frac),
        max_pitch_fraction: obs.map_or(f64::NAN, |o| o.max_pitch_frac),
        steps_accepted: None,
        rhs_evaluations: None,
    }
}
