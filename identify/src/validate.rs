//! Validation on a second log: replay a model open-loop with the logged force from each
//! segment's first logged state (RK4, four steps per logged interval, the force
//! linear between samples, or held) and compare the trajectory with the log; and the fit of
//! the filtered equations on that log. Done for the identified and the nominal
//! parameters, so the report says which model predicts the log better.

use sim::integrate::{Method, Observer, StiffSystem, WorkBudget, Workspace, integrate};
use sim::model::Model;

use crate::filter::Equations;
use crate::log::Log;
use crate::{ForceHold, IdentifyError, Options};

/// How one parameter set predicts a log.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Prediction {
    /// `identified` or `nominal`.
    pub parameters: &'static str,
    /// `completed`, or where the replay stopped.
    pub status: String,
    /// RMS of `η − η_log` per axis over the replay.
    pub rms_eta_error: [f64; 6],
    /// RMS of `v − v_log` per axis.
    pub rms_nu_error: [f64; 6],
    /// RMS of the logged `v` per axis (the scale of the errors above).
    pub rms_nu: [f64; 6],
    /// `R²` of the filtered equations per axis on this log.
    pub filtered_force_r2: [f64; 6],
}

/// The validation section of the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Validation {
    /// The second log.
    pub log: String,
    /// Length of the replay windows [s].
    pub horizon: f64,
    /// Rows used.
    pub rows: usize,
    /// Seconds covered.
    pub duration: f64,
    /// Identified first, nominal second.
    pub predictions: Vec<Prediction>,
}

/// Steps of the replay per logged interval.
const SUBSTEPS: usize = 4;

fn force_at(log: &Log, k: usize, s: f64, hold: ForceHold) -> [f64; 6] {
    match hold {
        ForceHold::Zoh => log.force[k - 1],
        ForceHold::Smooth => std::array::from_fn(|i| {
            log.force[k - 1][i] + s * (log.force[k][i] - log.force[k - 1][i])
        }),
    }
}

/// The plant driven by the logged force of the interval ending at row `k` (linear in
/// time between its samples, or held), for `sim::integrate`'s RK4.
struct Replay<'a> {
    model: &'a Model,
    theta: &'a [f64],
    log: &'a Log,
    hold: ForceHold,
    k: usize,
}

impl StiffSystem for Replay<'_> {
    fn dims(&self) -> (usize, usize) {
        (12, 0)
    }

    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), sim::SimError> {
        let (t0, t1) = (self.log.t[self.k - 1], self.log.t[self.k]);
        let force = force_at(self.log, self.k, (t - t0) / (t1 - t0), self.hold);
        self.model
            .plant_rhs(t, &x[..6], &x[6..12], &force, self.theta, dx)
    }

    fn jacobian(
        &mut self,
        _t: f64,
        _x: &[f64],
        _stiff: &mut [f64],
        diag: &mut [f64],
    ) -> Result<(), sim::SimError> {
        // RK4 never asks; nothing is stiff
        diag.fill(0.0);
        Ok(())
    }
}

/// The state at the last output time.
struct Last([f64; 12]);

impl Observer for Last {
    fn observe(&mut self, _t: f64, x: &[f64]) -> Result<(), sim::SimError> {
        self.0.copy_from_slice(x);
        Ok(())
    }
}

/// Replay `theta` open-loop on every segment of `log`, restarting from the logged state
/// every `horizon` seconds: `sim::integrate`'s RK4, [`SUBSTEPS`] steps per logged
/// interval.
fn replay(
    model: &Model,
    theta: &[f64],
    log: &Log,
    hold: ForceHold,
    horizon: f64,
    name: &'static str,
) -> Prediction {
    let mut se_eta = [0.0; 6];
    let mut se_nu = [0.0; 6];
    let mut ss_nu = [0.0; 6];
    let mut n = 0usize;
    let mut status = "completed".to_string();
    let mut sys = Replay {
        model,
        theta,
        log,
        hold,
        k: 1,
    };
    let mut ws = Workspace::for_system(&sys);
    let logged = |k: usize| -> [f64; 12] {
        std::array::from_fn(|i| {
            if i < 6 {
                log.eta[k][i]
            } else {
                log.nu[k][i - 6]
            }
        })
    };
    'segments: for seg in &log.segments {
        let mut x = logged(seg.start);
        let mut window_start = log.t[seg.start];
        for k in seg.start + 1..seg.end {
            if log.t[k - 1] - window_start >= horizon - 1e-9 {
                x = logged(k - 1);
                window_start = log.t[k - 1];
            }
            sys.k = k;
            let (t0, t1) = (log.t[k - 1], log.t[k]);
            let method = Method::Rk4 {
                step: (t1 - t0) / SUBSTEPS as f64,
            };
            let mut last = Last(x);
            let run = integrate(
                &mut sys,
                method,
                WorkBudget::UNLIMITED,
                t0,
                t1,
                &x,
                t1 - t0,
                &mut last,
                &mut ws,
            );
            if let Err(e) = run {
                status = format!("stopped: {e}");
                break 'segments;
            }
            x = last.0;
            for i in 0..6 {
                se_eta[i] += (x[i] - log.eta[k][i]).powi(2);
                se_nu[i] += (x[6 + i] - log.nu[k][i]).powi(2);
                ss_nu[i] += log.nu[k][i].powi(2);
            }
            n += 1;
        }
    }
    let root = |v: [f64; 6]| v.map(|s| (s / n.max(1) as f64).sqrt());
    Prediction {
        parameters: name,
        status,
        rms_eta_error: root(se_eta),
        rms_nu_error: root(se_nu),
        rms_nu: root(ss_nu),
        filtered_force_r2: [f64::NAN; 6],
    }
}

/// `R²` of the filtered equations of `eq` with `theta`, per axis.
fn filtered_r2(eq: &Equations, theta: &[f64]) -> [f64; 6] {
    let r = crate::estimate::residuals(eq, theta);
    std::array::from_fn(|a| {
        let force: Vec<f64> = eq.tau_f.iter().map(|f| f[a]).collect();
        let res: Vec<f64> = r.iter().map(|x| x[a]).collect();
        crate::estimate::r_squared(&force, &res)
    })
}

/// Validate the identified parameters against the nominal ones on `log`.
pub fn validate(
    model: &Model,
    identified: &[f64],
    log: &Log,
    options: &Options,
    horizon: f64,
) -> Result<Validation, IdentifyError> {
    let eq = Equations::from_log(log, model, options)?;
    let nominal = model.layout().theta_nominal.clone();
    let predictions = [("identified", identified), ("nominal", &nominal[..])]
        .into_iter()
        .map(|(name, theta)| {
            let mut p = replay(model, theta, log, options.force_hold, horizon, name);
            p.filtered_force_r2 = filtered_r2(&eq, theta);
            p
        })
        .collect();
    Ok(Validation {
        log: log.path.clone(),
        horizon,
        rows: log.rows_used(),
        duration: log.duration(),
        predictions,
    })
}
