//! Running a scenario: integration, recording at the output interval, the metrics of
//! the summary, and the `timeseries.csv`, `convergence.csv` and `summary.json` files.

use std::path::Path;
use std::time::Instant;

use generated::remus;
use generated::vehicle::{ControlGains, N_THETA, Theta, Vehicle};
use nalgebra::SMatrix;
use serde::Serialize;

use crate::SimError;
use crate::closed_loop::{
    AdaptiveLoop, IdealLoop, N_ADAPTIVE, TrajectorySource, adaptive_gains, adaptive_initial_state,
    control_gains,
};
use crate::integrate::{Observer, Stats, Workspace, integrate};
use crate::output::{fmt_f64, write_atomic};
use crate::scenario::{ControllerKind, Scenario};

/// Names of the six position/attitude axes.
pub const AXES: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];

/// Per-parameter identification result.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParameterResult {
    /// Name in Θ.
    pub name: String,
    /// True value.
    pub true_value: f64,
    /// `θ̂(T)`.
    pub final_estimate: f64,
    /// Final error: relative, or absolute when the true value is 0.
    pub final_error: f64,
    /// `"relative"` or `"absolute"`.
    pub error_kind: &'static str,
    /// First time after which the error stays within 1 % (null if never).
    pub within_1pct_after: Option<f64>,
    /// First time after which the error stays within 5 % (null if never).
    pub within_5pct_after: Option<f64>,
}

/// One weakly excited direction of the final memory `Z`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct WeakDirection {
    /// Eigenvalue of `Z(T)`.
    pub eigenvalue: f64,
    /// Largest components `(parameter, weight)` of the unit eigenvector (|weight| ≥ 0.1).
    pub combination: Vec<(String, f64)>,
}

/// Identification metrics of an adaptive run.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct AdaptiveSummary {
    /// Per parameter, in Θ order.
    pub parameters: Vec<ParameterResult>,
    /// Parameters whose final error is within 1 %.
    pub converged_1pct: Vec<String>,
    /// Parameters whose final error exceeds 5 %.
    pub not_converged_5pct: Vec<String>,
    /// Eigenvalues of `Z(T)`, ascending.
    pub final_z_eigenvalues: Vec<f64>,
    /// The least-excited directions (smallest eigenvalues) with the parameter combinations.
    pub least_excited: Vec<WeakDirection>,
    /// `λ_min(Z(t))` at the end.
    pub lambda_min_z_final: f64,
    /// Smallest `λ_min(Z(t))` over `[settle_time, T]`: the `λ_z` the run reached.
    pub lambda_min_z_after_settle: f64,
    /// Largest `|Φ_f Θ − τ_f|` (max norm) along the run: the pipeline identity.
    pub max_filter_identity_residual: f64,
    /// Largest `|τ_f|` along the run (scale of the residual).
    pub max_abs_tau_f: f64,
}

/// Tracking metrics.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TrackingSummary {
    /// `[settle_time, T]`.
    pub window: [f64; 2],
    /// `max |η − η_d|` per axis over the window.
    pub max_abs_error_in_window: [f64; 6],
    /// RMS position error `|η₁ − η₁d|` over the whole run.
    pub rms_position_error: f64,
    /// RMS position error over the window.
    pub rms_position_error_in_window: f64,
    /// Peak `|τ|` per axis.
    pub peak_abs_tau: [f64; 6],
    /// `η(T)`.
    pub final_eta: [f64; 6],
    /// `v(T)`.
    pub final_nu: [f64; 6],
}

/// Everything `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Tool version.
    pub tool_version: &'static str,
    /// The scenario as run.
    pub scenario: Scenario,
    /// Integrator statistics.
    pub stats: Stats,
    /// Simulated seconds.
    pub simulated_seconds: f64,
    /// Number of output rows.
    pub output_rows: usize,
    /// Wall-clock seconds of the integration (timing field; differs between runs).
    pub wall_time_seconds: f64,
    /// Simulated seconds per wall-clock second (timing field).
    pub wall_sim_seconds_per_second: f64,
    /// Tracking metrics.
    pub tracking: TrackingSummary,
    /// Identification metrics (adaptive controller only).
    pub adaptive: Option<AdaptiveSummary>,
}

/// A finished run: recorded series and summary.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// Column names of the time series.
    pub columns: Vec<String>,
    /// Row-major samples.
    pub rows: Vec<f64>,
    /// `(t, metric distance to the reference, |v − v_r|)` per sample.
    pub convergence: Vec<[f64; 3]>,
    /// The summary.
    pub summary: Summary,
}

impl RunOutput {
    /// Number of columns.
    pub fn n_cols(&self) -> usize {
        self.columns.len()
    }

    /// Column by name.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.chunks(self.n_cols()).map(|r| r[j]).collect())
    }

    /// Write `timeseries.csv`, `convergence.csv` and `summary.json` into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), SimError> {
        write_atomic(&dir.join("timeseries.csv"), self.csv().as_bytes())?;
        let mut conv = String::from("t,metric_distance,velocity_error_norm\n");
        for c in &self.convergence {
            conv.push_str(&format!(
                "{},{},{}\n",
                fmt_f64(c[0]),
                fmt_f64(c[1]),
                fmt_f64(c[2])
            ));
        }
        write_atomic(&dir.join("convergence.csv"), conv.as_bytes())?;
        let json = serde_json::to_string_pretty(&self.summary).map_err(|e| SimError::Io {
            path: dir.join("summary.json").display().to_string(),
            message: e.to_string(),
        })?;
        write_atomic(&dir.join("summary.json"), (json + "\n").as_bytes())
    }

    /// The time series as CSV text.
    pub fn csv(&self) -> String {
        let mut out = String::with_capacity(self.rows.len() * 20);
        out.push_str(&self.columns.join(","));
        out.push('\n');
        for row in self.rows.chunks(self.n_cols()) {
            for (j, v) in row.iter().enumerate() {
                if j > 0 {
                    out.push(',');
                }
                out.push_str(&fmt_f64(*v));
            }
            out.push('\n');
        }
        out
    }
}

fn columns(adaptive: bool) -> Vec<String> {
    let mut c: Vec<String> = [
        "t", "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    c.extend(
        ["x_d", "y_d", "z_d", "phi_d", "theta_d", "psi_d"]
            .iter()
            .map(|s| s.to_string()),
    );
    c.extend((1..=6).map(|i| format!("tau{i}")));
    if adaptive {
        c.extend(remus::THETA_NAMES.iter().map(|n| format!("hat_{n}")));
        c.push("lambda_min_z".into());
    }
    c
}

/// Metric distance `sqrt(|η − η_d|² + (v − v_r)ᵀ M (v − v_r))` of the ideal virtual
/// system's metric `M1 = diag(I, M)`.
fn metric_distance(
    eta: &[f64],
    eta_d: &[f64],
    nu: &[f64],
    nu_r: &[f64; 6],
    m_diag: &[f64; 6],
) -> (f64, f64) {
    let mut d2 = 0.0;
    let mut s2 = 0.0;
    for i in 0..6 {
        d2 += (eta[i] - eta_d[i]).powi(2);
        let s = nu[i] - nu_r[i];
        d2 += m_diag[i] * s * s;
        s2 += s * s;
    }
    (d2.sqrt(), s2.sqrt())
}

struct Recorder {
    vehicle: Vehicle,
    gains: ControlGains,
    theta: Theta,
    trajectory: TrajectorySource,
    adaptive: bool,
    lambda_f: f64,
    n_cols: usize,
    rows: Vec<f64>,
    convergence: Vec<[f64; 3]>,
    max_residual: f64,
    max_tau_f: f64,
    m_diag: [f64; 6],
}

impl Recorder {
    fn record(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
        let err = |source| SimError::Kernel { time: t, source };
        let eta: [f64; 6] = std::array::from_fn(|i| x[i]);
        let nu: [f64; 6] = std::array::from_fn(|i| x[6 + i]);
        let tr = self.trajectory.sample(t);
        let theta_hat: Theta = if self.adaptive {
            std::array::from_fn(|i| x[remus::OFFSET_THETA_HAT + i])
        } else {
            self.theta
        };
        let tau = if self.adaptive {
            self.vehicle
                .adaptive_control(&eta, &nu, &tr, &self.gains, &theta_hat)
                .map_err(err)?
        } else {
            self.vehicle
                .ideal_control(&eta, &nu, &tr, &self.gains, &self.theta)
                .map_err(err)?
        };
        let nu_r = self
            .vehicle
            .reference_velocity(&eta, &tr, &self.gains)
            .map_err(err)?;
        let (d, s) = metric_distance(&eta, &tr[..6], &nu, &nu_r, &self.m_diag);
        self.convergence.push([t, d, s]);
        let start = self.rows.len();
        self.rows.push(t);
        self.rows.extend_from_slice(&x[..12]);
        self.rows.extend_from_slice(&tr[..6]);
        self.rows.extend_from_slice(&tau);
        if self.adaptive {
            self.rows.extend_from_slice(&theta_hat);
            let z = memory_matrix(x);
            let lmin = z.symmetric_eigenvalues().min();
            self.rows.push(lmin);
            // Pipeline identity Φ_f Θ = τ_f (plant, regressor, filters and controller together).
            let sig: [f64; remus::N_SIGNALS] =
                std::array::from_fn(|i| x[remus::OFFSET_SIGNALS + i]);
            let w: [f64; 6] = std::array::from_fn(|i| x[remus::OFFSET_VELOCITY_FILTER + i]);
            let phi_f = self
                .vehicle
                .filtered_regressor(&sig, &nu, &w, &[self.lambda_f])
                .map_err(err)?;
            for r in 0..6 {
                let pred: f64 = (0..N_THETA)
                    .map(|j| phi_f[r * N_THETA + j] * self.theta[j])
                    .sum();
                let tau_f = x[remus::OFFSET_TAU_F + r];
                self.max_residual = self.max_residual.max((pred - tau_f).abs());
                self.max_tau_f = self.max_tau_f.max(tau_f.abs());
            }
        }
        debug_assert_eq!(self.rows.len() - start, self.n_cols);
        Ok(())
    }
}

/// The memory `Z` as a symmetric matrix, from the adaptive state.
pub fn memory_matrix(x: &[f64]) -> SMatrix<f64, N_THETA, N_THETA> {
    SMatrix::from_fn(|i, j| x[remus::OFFSET_MEMORY + generated::vehicle::packed_index(i, j)])
}

struct IdealObs<'a>(&'a mut Recorder);
impl Observer<12> for IdealObs<'_> {
    fn observe(&mut self, t: f64, x: &[f64; 12]) -> Result<(), SimError> {
        self.0.record(t, x)
    }
}

struct AdaptiveObs<'a>(&'a mut Recorder, [f64; N_ADAPTIVE]);
impl Observer<N_ADAPTIVE> for AdaptiveObs<'_> {
    fn observe(&mut self, t: f64, x: &[f64; N_ADAPTIVE]) -> Result<(), SimError> {
        self.1 = *x;
        self.0.record(t, x)
    }
}

/// Run a scenario to completion.
pub fn simulate(s: &Scenario) -> Result<RunOutput, SimError> {
    let vehicle = Vehicle::with_margin(s.singularity_margin);
    let theta = s.theta_true();
    let gains = control_gains(s);
    let adaptive = s.controller == ControllerKind::Adaptive;
    let cols = columns(adaptive);
    let n_rows = (s.duration / s.output_interval).ceil() as usize + 1;
    let m = vehicle
        .inertia(&theta)
        .map_err(|source| SimError::Kernel { time: 0.0, source })?;
    let mut rec = Recorder {
        vehicle,
        gains,
        theta,
        trajectory: TrajectorySource::from_spec(&s.trajectory, &s.source)?,
        adaptive,
        lambda_f: s.adaptive.as_ref().map_or(1.0, |a| a.lambda_f),
        n_cols: cols.len(),
        rows: Vec::with_capacity((n_rows + 1) * cols.len()),
        convergence: Vec::with_capacity(n_rows + 1),
        max_residual: 0.0,
        max_tau_f: 0.0,
        m_diag: std::array::from_fn(|i| m[i * 7]),
    };
    let start = Instant::now();
    let (stats, final_z) = match s.controller {
        ControllerKind::Ideal => {
            let mut sys = IdealLoop {
                vehicle,
                gains,
                theta,
                trajectory: TrajectorySource::from_spec(&s.trajectory, &s.source)?,
            };
            let mut x0 = [0.0; 12];
            x0[..6].copy_from_slice(&s.eta0);
            x0[6..].copy_from_slice(&s.nu0);
            let mut ws = Workspace::<12, 12>::new();
            let mut obs = IdealObs(&mut rec);
            let st = integrate(
                &mut sys,
                s.integrator,
                0.0,
                s.duration,
                &x0,
                s.output_interval,
                &mut obs,
                &mut ws,
            )?;
            (st, None)
        }
        ControllerKind::Adaptive => {
            let mut sys = AdaptiveLoop {
                vehicle,
                gains,
                adaptive: adaptive_gains(s).expect("adaptive settings"),
                theta,
                trajectory: TrajectorySource::from_spec(&s.trajectory, &s.source)?,
            };
            let x0 = adaptive_initial_state(s);
            let mut ws = Workspace::<N_ADAPTIVE, { generated::vehicle::N_STIFF }>::new();
            let mut obs = AdaptiveObs(&mut rec, [0.0; N_ADAPTIVE]);
            let st = integrate(
                &mut sys,
                s.integrator,
                0.0,
                s.duration,
                &x0,
                s.output_interval,
                &mut obs,
                &mut ws,
            )?;
            let last = obs.1;
            (st, Some(memory_matrix(&last)))
        }
    };
    let wall = start.elapsed().as_secs_f64();
    let n_cols = cols.len();
    let rows = std::mem::take(&mut rec.rows);
    let n = rows.len() / n_cols;
    let col = |name: &str| -> Vec<f64> {
        let j = cols.iter().position(|c| c == name).expect("column");
        rows.chunks(n_cols).map(|r| r[j]).collect()
    };
    let t = col("t");
    let mut max_err = [0.0f64; 6];
    let mut peak_tau = [0.0f64; 6];
    let (mut sq_all, mut sq_win, mut n_win) = (0.0, 0.0, 0usize);
    for (k, row) in rows.chunks(n_cols).enumerate() {
        let mut pos2 = 0.0;
        for a in 0..6 {
            let e = row[1 + a] - row[13 + a];
            if a < 3 {
                pos2 += e * e;
            }
            if t[k] >= s.settle_time {
                max_err[a] = max_err[a].max(e.abs());
            }
            peak_tau[a] = peak_tau[a].max(row[19 + a].abs());
        }
        sq_all += pos2;
        if t[k] >= s.settle_time {
            sq_win += pos2;
            n_win += 1;
        }
    }
    let last = &rows[(n - 1) * n_cols..];
    let tracking = TrackingSummary {
        window: [s.settle_time, s.duration],
        max_abs_error_in_window: max_err,
        rms_position_error: (sq_all / n as f64).sqrt(),
        rms_position_error_in_window: (sq_win / n_win.max(1) as f64).sqrt(),
        peak_abs_tau: peak_tau,
        final_eta: std::array::from_fn(|i| last[1 + i]),
        final_nu: std::array::from_fn(|i| last[7 + i]),
    };
    let adaptive_summary = final_z.map(|z| {
        let names = remus::THETA_NAMES;
        let mut parameters = Vec::new();
        for (j, name) in names.iter().enumerate() {
            let est = col(&format!("hat_{name}"));
            let truth = theta[j];
            let (kind, scale) = if truth == 0.0 {
                ("absolute", 1.0)
            } else {
                ("relative", truth.abs())
            };
            let errs: Vec<f64> = est.iter().map(|e| (e - truth).abs() / scale).collect();
            let within = |tol: f64| -> Option<f64> {
                match errs.iter().rposition(|e| *e > tol) {
                    None => Some(t[0]),
                    Some(k) if k + 1 < errs.len() => Some(t[k + 1]),
                    Some(_) => None,
                }
            };
            parameters.push(ParameterResult {
                name: name.to_string(),
                true_value: truth,
                final_estimate: *est.last().expect("rows"),
                final_error: *errs.last().expect("rows"),
                error_kind: kind,
                within_1pct_after: within(0.01),
                within_5pct_after: within(0.05),
            });
        }
        let eig = nalgebra::SymmetricEigen::new(z);
        let mut order: Vec<usize> = (0..N_THETA).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let final_z_eigenvalues: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let least_excited = order
            .iter()
            .take(4)
            .map(|&i| {
                let v = eig.eigenvectors.column(i);
                // fix the sign so the largest component is positive (deterministic output)
                let big = (0..N_THETA)
                    .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
                    .unwrap_or(0);
                let sign = if v[big] < 0.0 { -1.0 } else { 1.0 };
                let mut comb: Vec<(String, f64)> = (0..N_THETA)
                    .filter(|&k| v[k].abs() >= 0.1)
                    .map(|k| (names[k].to_string(), sign * v[k]))
                    .collect();
                comb.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
                WeakDirection {
                    eigenvalue: eig.eigenvalues[i],
                    combination: comb,
                }
            })
            .collect();
        let lam = col("lambda_min_z");
        let lam_after = t
            .iter()
            .zip(&lam)
            .filter(|(tt, _)| **tt >= s.settle_time)
            .map(|(_, l)| *l)
            .fold(f64::INFINITY, f64::min);
        AdaptiveSummary {
            converged_1pct: parameters
                .iter()
                .filter(|p| p.final_error <= 0.01)
                .map(|p| p.name.clone())
                .collect(),
            not_converged_5pct: parameters
                .iter()
                .filter(|p| p.final_error > 0.05)
                .map(|p| p.name.clone())
                .collect(),
            parameters,
            final_z_eigenvalues,
            least_excited,
            lambda_min_z_final: *lam.last().expect("rows"),
            lambda_min_z_after_settle: lam_after,
            max_filter_identity_residual: rec.max_residual,
            max_abs_tau_f: rec.max_tau_f,
        }
    });
    let convergence = std::mem::take(&mut rec.convergence);
    Ok(RunOutput {
        columns: cols,
        rows,
        convergence,
        summary: Summary {
            tool_version: env!("CARGO_PKG_VERSION"),
            scenario: s.clone(),
            stats,
            simulated_seconds: s.duration,
            output_rows: n,
            wall_time_seconds: wall,
            wall_sim_seconds_per_second: s.duration / wall.max(1e-12),
            tracking,
            adaptive: adaptive_summary,
        },
    })
}
