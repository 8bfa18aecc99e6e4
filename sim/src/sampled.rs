//! The sampled closed loop: a controller called once per control period (an exported
//! controller, through [`SampledController`]) against the continuous plant, its command
//! held over the period (zero-order hold). The plant is integrated by RK4 with a fixed
//! number of sub-steps per period; tracking and estimate errors are measured at the
//! samples, on the same window as the continuous run.

use kernel_api::sampled::{SampledController, SampledGains};
use serde::Serialize;

use crate::SimError;
use crate::closed_loop::TrajectorySource;
use crate::scenario::Scenario;

/// How a sampled run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum SampledStatus {
    /// It reached the end.
    Completed,
    /// The controller refused a step (its message) at `time`.
    Refused {
        /// Simulated time [s].
        time: f64,
        /// The controller's error.
        message: String,
    },
    /// The plant state stopped being finite, left `|x| ≤ 10⁶`, or reached the pitch
    /// singularity, at `time`.
    Diverged {
        /// Simulated time [s].
        time: f64,
        /// What happened.
        message: String,
    },
}

/// Metrics of one sampled run, measured at the samples.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SampledRun {
    /// What ran.
    pub controller: String,
    /// Control period [s].
    pub period: f64,
    /// RK4 sub-steps of the plant per period.
    pub substeps: usize,
    /// Steps taken.
    pub steps: usize,
    /// How it ended.
    pub status: SampledStatus,
    /// `[settle_time, T]`.
    pub window: [f64; 2],
    /// `max |η − η_d|` per axis over the window (`None`: the run stopped before it).
    pub max_abs_error_in_window: Option<[f64; 6]>,
    /// RMS position error `|η₁ − η₁d|` over the window (`None`: stopped before it).
    pub rms_position_error_in_window: Option<f64>,
    /// `[η; v]` at the last sample.
    pub final_state: [f64; 12],
    /// The final estimate (adaptive) or the parameters used (ideal).
    pub final_estimate: Vec<f64>,
    /// Per-step commands `τ` (only when asked for: for comparing two controllers).
    #[serde(skip)]
    pub commands: Vec<[f64; 6]>,
}

impl SampledRun {
    /// Whether the run completed and tracked: window RMS position error at most `bound`.
    pub fn tracks(&self, bound: f64) -> bool {
        self.status == SampledStatus::Completed
            && self
                .rms_position_error_in_window
                .is_some_and(|e| e <= bound)
    }
}

/// The scenario's gains in sampled form.
pub fn sampled_gains(s: &Scenario) -> SampledGains {
    let a = s.adaptive();
    SampledGains {
        kp: s.kp(),
        kd: s.kd(),
        gamma: a.map(|a| a.gamma.clone()).unwrap_or_default(),
        k_theta: a.map(|a| a.k_theta.clone()).unwrap_or_default(),
        lambda_f: a.map_or(1.0, |a| a.lambda_f),
        eps_m: a.map_or(1.0, |a| a.eps_m),
    }
}

/// The initial values a sampled controller of `s` starts from: `θ̂(0)` (adaptive) or
/// the true parameters (ideal).
pub fn sampled_theta0(s: &Scenario) -> Vec<f64> {
    match s.adaptive() {
        Some(a) => a.theta_hat0.clone(),
        None => s.theta_true(),
    }
}

/// Options of [`run_sampled`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledOptions {
    /// Control period [s].
    pub period: f64,
    /// RK4 sub-steps of the plant per period.
    pub substeps: usize,
    /// Record every step's `τ` in [`SampledRun::commands`].
    pub record_commands: bool,
}

/// Run scenario `s` with `controller` called every `period` seconds against the
/// continuous plant (true parameters, current included), the command held in between.
pub fn run_sampled(
    s: &Scenario,
    controller: &mut dyn SampledController,
    opts: SampledOptions,
) -> Result<SampledRun, SimError> {
    if !(opts.period.is_finite() && opts.period > 0.0) || opts.substeps == 0 {
        return Err(SimError::Scenario {
            file: s.source().to_string(),
            field: "period".into(),
            message: format!(
                "the control period must be positive and finite and the sub-steps at least 1 (got {} s, {})",
                opts.period, opts.substeps
            ),
        });
    }
    let model = s.model();
    let theta = s.theta_true();
    let mut trajectory = TrajectorySource::from_spec(s.trajectory(), s.source())?;
    let steps = (s.duration() / opts.period).round() as usize;
    let h = opts.period / opts.substeps as f64;
    let mut x = [0.0; 12];
    x[..6].copy_from_slice(&s.eta0());
    x[6..].copy_from_slice(&s.nu0());
    let mut acc = WindowErrors::new(s.settle_time());
    let mut commands = Vec::new();
    let mut status = SampledStatus::Completed;
    let mut taken = 0;
    for k in 0..=steps {
        let t = k as f64 * opts.period;
        let traj = trajectory.sample(t);
        let (eta, nu): ([f64; 6], [f64; 6]) = (
            std::array::from_fn(|i| x[i]),
            std::array::from_fn(|i| x[6 + i]),
        );
        acc.add(t, &eta, &traj[..6]);
        if k == steps {
            break;
        }
        let cmd = match controller.step(opts.period, &eta, &nu, &traj) {
            Ok(c) => c,
            Err(message) => {
                status = SampledStatus::Refused { time: t, message };
                break;
            }
        };
        if opts.record_commands {
            commands.push(cmd.tau);
        }
        let mut failed = None;
        for j in 0..opts.substeps {
            match rk4(model, t + j as f64 * h, h, &x, &cmd.applied, &theta) {
                Ok(next) => x = next,
                Err(e) => {
                    failed = Some(e.to_string());
                    break;
                }
            }
        }
        taken += 1;
        if failed.is_none() && x.iter().any(|v| !v.is_finite() || v.abs() > 1e6) {
            failed = Some("the plant state is not finite or exceeds 1e6".into());
        }
        if let Some(message) = failed {
            status = SampledStatus::Diverged {
                time: t + opts.period,
                message,
            };
            break;
        }
    }
    let (max_abs_error_in_window, rms_position_error_in_window) = acc.finish();
    Ok(SampledRun {
        controller: controller.label(),
        period: opts.period,
        substeps: opts.substeps,
        steps: taken,
        status,
        window: [s.settle_time(), s.duration()],
        max_abs_error_in_window,
        rms_position_error_in_window,
        final_state: x,
        final_estimate: controller.estimate(),
        commands,
    })
}

/// One classical RK4 step of the plant with a constant force.
fn rk4(
    model: &crate::model::Model,
    t: f64,
    h: f64,
    x: &[f64; 12],
    tau: &[f64; 6],
    theta: &[f64],
) -> Result<[f64; 12], SimError> {
    let f = |t: f64, x: &[f64; 12]| -> Result<[f64; 12], SimError> {
        let mut out = [0.0; 12];
        model.plant_rhs(t, &x[..6], &x[6..], tau, theta, &mut out)?;
        Ok(out)
    };
    let shift = |a: &[f64; 12], k: &[f64; 12], c: f64| -> [f64; 12] {
        std::array::from_fn(|i| a[i] + c * k[i])
    };
    let k1 = f(t, x)?;
    let k2 = f(t + h / 2.0, &shift(x, &k1, h / 2.0))?;
    let k3 = f(t + h / 2.0, &shift(x, &k2, h / 2.0))?;
    let k4 = f(t + h, &shift(x, &k3, h))?;
    Ok(std::array::from_fn(|i| {
        x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    }))
}

/// Tracking errors on `[settle_time, T]` at the samples.
struct WindowErrors {
    settle_time: f64,
    max_err: [f64; 6],
    sq: f64,
    n: usize,
}

impl WindowErrors {
    fn new(settle_time: f64) -> Self {
        WindowErrors {
            settle_time,
            max_err: [0.0; 6],
            sq: 0.0,
            n: 0,
        }
    }

    fn add(&mut self, t: f64, eta: &[f64; 6], eta_d: &[f64]) {
        if t < self.settle_time {
            return;
        }
        let mut pos2 = 0.0;
        for a in 0..6 {
            let e = eta[a] - eta_d[a];
            self.max_err[a] = self.max_err[a].max(e.abs());
            if a < 3 {
                pos2 += e * e;
            }
        }
        self.sq += pos2;
        self.n += 1;
    }

    fn finish(&self) -> (Option<[f64; 6]>, Option<f64>) {
        if self.n == 0 {
            return (None, None);
        }
        (Some(self.max_err), Some((self.sq / self.n as f64).sqrt()))
    }
}
