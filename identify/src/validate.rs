//! Validation on a second log: replay a model open-loop with the logged force from each
//! segment's first logged state (RK4, four steps per logged interval, the force
//! linear between samples, or held) and compare the trajectory with the log; and the fit of
//! the filtered equations on that log. Done for the identified and the nominal
//! parameters, so the report says which model predicts the log better.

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

/// One RK4 step of the plant from `x` over `[t, t + h]` with the force at fractions
/// `s0`, `s0 + ds/2`, `s0 + ds` of the logged interval ending at row `k`.
fn rk4_step(
    model: &Model,
    theta: &[f64],
    log: &Log,
    k: usize,
    (t, h, s0, ds): (f64, f64, f64, f64),
    x: &mut [f64; 12],
    hold: ForceHold,
) -> Result<(), sim::SimError> {
    let f = |tt: f64, s: f64, y: &[f64; 12]| -> Result<[f64; 12], sim::SimError> {
        let mut out = [0.0; 12];
        model.plant_rhs(
            tt,
            &y[..6],
            &y[6..],
            &force_at(log, k, s, hold),
            theta,
            &mut out,
        )?;
        Ok(out)
    };
    let add = |y: &[f64; 12], d: &[f64; 12], c: f64| -> [f64; 12] {
        std::array::from_fn(|i| y[i] + c * d[i])
    };
    let k1 = f(t, s0, x)?;
    let k2 = f(t + h / 2.0, s0 + ds / 2.0, &add(x, &k1, h / 2.0))?;
    let k3 = f(t + h / 2.0, s0 + ds / 2.0, &add(x, &k2, h / 2.0))?;
    let k4 = f(t + h, s0 + ds, &add(x, &k3, h))?;
    for i in 0..12 {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(sim::SimError::NonFinite {
            time: t + h,
            index: i,
        });
    }
    Ok(())
}

/// Replay `theta` open-loop on every segment of `log`, restarting from the logged state
/// every `horizon` seconds.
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
    'segments: for seg in &log.segments {
        let logged = |k: usize| -> [f64; 12] {
            std::array::from_fn(|i| {
                if i < 6 {
                    log.eta[k][i]
                } else {
                    log.nu[k][i - 6]
                }
            })
        };
        let mut x = logged(seg.start);
        let mut window_start = log.t[seg.start];
        for k in seg.start + 1..seg.end {
            if log.t[k - 1] - window_start >= horizon - 1e-9 {
                x = logged(k - 1);
                window_start = log.t[k - 1];
            }
            let h = (log.t[k] - log.t[k - 1]) / SUBSTEPS as f64;
            for j in 0..SUBSTEPS {
                let t = log.t[k - 1] + j as f64 * h;
                let s0 = j as f64 / SUBSTEPS as f64;
                if let Err(e) = rk4_step(
                    model,
                    theta,
                    log,
                    k,
                    (t, h, s0, 1.0 / SUBSTEPS as f64),
                    &mut x,
                    hold,
                ) {
                    status = format!("stopped: {e}");
                    break 'segments;
                }
            }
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
    std::array::from_fn(|a| {
        let n = eq.len() as f64;
        let mean = eq.tau_f.iter().map(|f| f[a]).sum::<f64>() / n;
        let ss_tot: f64 = eq.tau_f.iter().map(|f| (f[a] - mean).powi(2)).sum();
        let ss_res: f64 = (0..eq.len())
            .map(|k| (eq.tau_f[k][a] - eq.predict(k, theta)[a]).powi(2))
            .sum();
        if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            f64::NAN
        }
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
