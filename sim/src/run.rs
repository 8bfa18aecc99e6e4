//! Running a scenario: integration, recording at the output interval, the metrics of
//! the summary, and the `timeseries.csv`, `convergence.csv` and `summary.json` files.

use std::path::Path;
use std::time::Instant;

use generated::vehicle::ControlGains;
use kernel_api::ModelLayout;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::SimError;
use crate::closed_loop::{
    AdaptiveLoop, IdealLoop, TrajectorySource, adaptive_initial_state, control_gains,
};
use crate::integrate::{Observer, Stats, StiffSystem, Workspace, integrate};
use crate::output::AtomicFile;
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

/// The components `(parameter, weight)` of the unit vector `v` with `|weight| ≥ threshold`,
/// largest first (ties in parameter order), the sign fixed so that the largest is
/// positive (deterministic output). How every report names a parameter direction.
pub fn named_components<S: AsRef<str>>(
    v: &[f64],
    names: &[S],
    threshold: f64,
) -> Vec<(String, f64)> {
    let big = (0..v.len())
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap_or(0);
    let sign = if v.get(big).is_some_and(|x| *x < 0.0) {
        -1.0
    } else {
        1.0
    };
    let mut comb: Vec<(String, f64)> = (0..v.len())
        .filter(|&k| v[k].abs() >= threshold)
        .map(|k| (names[k].as_ref().to_string(), sign * v[k]))
        .collect();
    comb.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
    comb
}

/// A named direction in words: `+0.70·W +0.70·B`.
pub fn describe_components(c: &[(String, f64)]) -> String {
    c.iter()
        .map(|(n, w)| format!("{w:+.2}·{n}"))
        .collect::<Vec<_>>()
        .join(" ")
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
    /// For the identifiable parameterisation: what each merged parameter is in the model
    /// file's parameters (`neg_wb_plus_tc3 = neg_wb + tc3`); those file parameters are
    /// identified only through the combination. Empty for the full parameterisation.
    pub combinations: Vec<String>,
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
    /// Smallest `λ_min` of `Z(t)` on the identifiable subspace (the orthogonal complement
    /// of the structural null directions) over `[settle_time, T]`; equals
    /// `lambda_min_z_after_settle` when the model has no structural null direction.
    pub lambda_min_z_identifiable_after_settle: f64,
    /// Largest `|nᵀ Z(t) n|` along a structural null direction `n`: zero up to round-off.
    pub max_abs_z_structural_null: f64,
    /// Number of structural null directions (pairs of proportional regressor columns).
    pub structural_null_directions: usize,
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
    /// Thruster use (models with `[actuators]` only).
    pub actuators: Option<ActuatorSummary>,
}

impl Summary {
    /// The lines `auv simulate` prints: integrator work and speed, the window's tracking
    /// error, and for the adaptive controller the estimates' convergence.
    pub fn terminal(&self) -> String {
        let st = &self.stats;
        let mut t = format!(
            "{}: {} steps accepted, {} rejected, {} rhs and {} Jacobian evaluations in {:.3} s ({:.0} simulated s per s)\n",
            self.scenario.name(),
            st.steps_accepted,
            st.steps_rejected,
            st.rhs_evaluations,
            st.jacobian_evaluations,
            self.wall_time_seconds,
            self.wall_sim_seconds_per_second
        );
        let tr = &self.tracking;
        t.push_str(&format!(
            "max |η − η_d| on [{}, {}] s: {:?}\n",
            tr.window[0],
            tr.window[1],
            tr.max_abs_error_in_window.map(|e| format!("{e:.2e}"))
        ));
        if let Some(a) = &self.adaptive {
            if !a.combinations.is_empty() {
                t.push_str(&format!(
                    "identifiable parameterisation: {} (the file's parameters in a combination are identified only through it)\n",
                    a.combinations.join("; ")
                ));
            }
            t.push_str(&format!(
                "estimates within 1 %: {} of {}; not within 5 %: {:?}; max |Φ_f Θ − τ_f| = {:.2e}\n",
                a.converged_1pct.len(),
                a.parameters.len(),
                a.not_converged_5pct,
                a.max_filter_identity_residual
            ));
        }
        t
    }
}

/// How the thrusters were used, from the recorded rows.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ActuatorSummary {
    /// Whether the plant received the allocated, saturated `T u` (always, for both
    /// controllers; kept so that readers of older summaries can tell).
    pub in_loop: bool,
    /// Number of actuators.
    pub count: usize,
    /// Fraction of the recorded rows in which each actuator saturated.
    pub saturated_fraction: Vec<f64>,
    /// Largest `|u_i|` commanded (after saturation).
    pub peak_abs_command: Vec<f64>,
    /// Largest position error `|η₁ − η₁d|` in a row where some actuator saturated.
    pub max_position_error_while_saturated: Option<f64>,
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
    /// The state at the end of the run (`[η; v]`, or the whole adaptive state).
    pub final_state: Vec<f64>,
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

    /// Write `timeseries.csv`, `convergence.csv` and `summary.json` into `dir`, atomically
    /// (all three are written to temporary names first, then renamed).
    pub fn write(&self, dir: &Path) -> Result<(), SimError> {
        let mut csv = AtomicFile::create(&dir.join("timeseries.csv"))?;
        csv.write_all(self.csv().as_bytes())?;
        let (conv, summary) = (self.convergence_file(dir)?, self.summary_file(dir)?);
        csv.commit()?;
        conv.commit()?;
        summary.commit()
    }

    fn convergence_file(&self, dir: &Path) -> Result<AtomicFile, SimError> {
        let mut conv = String::from("t,metric_distance,velocity_error_norm\n");
        for c in &self.convergence {
            csv_line(&mut conv, c);
        }
        let mut f = AtomicFile::create(&dir.join("convergence.csv"))?;
        f.write_all(conv.as_bytes())?;
        Ok(f)
    }

    fn summary_file(&self, dir: &Path) -> Result<AtomicFile, SimError> {
        let path = dir.join("summary.json");
        let json = crate::finite_json::to_string_pretty(&self.summary).map_err(|message| {
            SimError::Io {
                path: path.display().to_string(),
                message,
            }
        })?;
        let mut f = AtomicFile::create(&path)?;
        f.write_all((json + "\n").as_bytes())?;
        Ok(f)
    }

    /// The time series as CSV text.
    pub fn csv(&self) -> String {
        let mut out = String::with_capacity(self.rows.len() * 20);
        out.push_str(&self.columns.join(","));
        out.push('\n');
        for row in self.rows.chunks(self.n_cols()) {
            csv_line(&mut out, row);
        }
        out
    }
}

fn columns(adaptive: bool, names: &[String], n_null: usize, n_act: usize) -> Vec<String> {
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
        c.extend(names.iter().map(|n| format!("hat_{n}")));
        c.push("lambda_min_z".into());
        if n_null > 0 {
            c.push("lambda_min_z_identifiable".into());
            c.push("z_structural_null".into());
        }
    }
    c.extend((1..=n_act).map(|i| format!("u{i}")));
    c
}

/// Thruster commands and their saturation, row by row.
struct ActuatorAcc {
    in_loop: bool,
    actuation: crate::closed_loop::Actuation,
    saturated_rows: Vec<usize>,
    peak: Vec<f64>,
    worst_error_saturated: Option<f64>,
    rows: usize,
}

impl ActuatorAcc {
    /// `lagged`: the actuator outputs when they are states (empty: instantaneous).
    fn add(&mut self, tau: &[f64; 6], lagged: &[f64], position_error: f64, row: &mut Vec<f64>) {
        let a = &mut self.actuation;
        a.allocation.allocate_into(tau, &mut a.u, &mut a.saturated);
        if !lagged.is_empty() {
            // record what the thrusters produce, not what they are commanded
            let n = a.u.len();
            a.u.copy_from_slice(&lagged[..n]);
        }
        let mut any = false;
        for (i, (&u, &sat)) in a.u.iter().zip(&a.saturated).enumerate() {
            self.peak[i] = self.peak[i].max(u.abs());
            if sat {
                self.saturated_rows[i] += 1;
                any = true;
            }
        }
        if any {
            self.worst_error_saturated = Some(
                self.worst_error_saturated
                    .unwrap_or(0.0)
                    .max(position_error),
            );
        }
        self.rows += 1;
        row.extend_from_slice(&a.u);
    }

    fn finish(&self) -> ActuatorSummary {
        ActuatorSummary {
            in_loop: self.in_loop,
            count: self.peak.len(),
            saturated_fraction: self
                .saturated_rows
                .iter()
                .map(|&k| k as f64 / self.rows.max(1) as f64)
                .collect(),
            peak_abs_command: self.peak.clone(),
            max_position_error_while_saturated: self.worst_error_saturated,
        }
    }
}

/// Metric distance `sqrt(|η − η_d|² + (v − v_r)ᵀ M (v − v_r))` of the ideal virtual
/// system's metric `M1 = diag(I, M)` (any symmetric `M`, row-major), and `|v − v_r|`.
fn metric_distance(
    eta: &[f64],
    eta_d: &[f64],
    nu: &[f64],
    nu_r: &[f64; 6],
    inertia: &[f64; 36],
) -> (f64, f64) {
    let s: [f64; 6] = std::array::from_fn(|i| nu[i] - nu_r[i]);
    let mut d2 = 0.0;
    for i in 0..6 {
        d2 += (eta[i] - eta_d[i]).powi(2);
        d2 += s[i] * (0..6).map(|j| inertia[i * 6 + j] * s[j]).sum::<f64>();
    }
    (d2.sqrt(), s.iter().map(|x| x * x).sum::<f64>().sqrt())
}

/// Where recorded rows go: kept in memory (figures, certificates) or streamed to the
/// CSV file as they are produced (bounded memory).
enum RowSink {
    Memory(Vec<f64>),
    Csv { file: AtomicFile, line: String },
}

impl RowSink {
    fn push(&mut self, row: &[f64]) -> Result<(), SimError> {
        match self {
            RowSink::Memory(rows) => {
                rows.extend_from_slice(row);
                Ok(())
            }
            RowSink::Csv { file, line } => {
                line.clear();
                csv_line(line, row);
                file.write_all(line.as_bytes())
            }
        }
    }
}

fn csv_line(out: &mut String, row: &[f64]) {
    for (j, v) in row.iter().enumerate() {
        if j > 0 {
            out.push(',');
        }
        crate::output::write_f64(out, *v);
    }
    out.push('\n');
}

/// Tracking metrics accumulated row by row.
struct TrackingAcc {
    settle_time: f64,
    max_err: [f64; 6],
    peak_tau: [f64; 6],
    sq_all: f64,
    sq_win: f64,
    n: usize,
    n_win: usize,
    last_eta: [f64; 6],
    last_nu: [f64; 6],
}

impl TrackingAcc {
    fn new(settle_time: f64) -> Self {
        TrackingAcc {
            settle_time,
            max_err: [0.0; 6],
            peak_tau: [0.0; 6],
            sq_all: 0.0,
            sq_win: 0.0,
            n: 0,
            n_win: 0,
            last_eta: [0.0; 6],
            last_nu: [0.0; 6],
        }
    }

    fn add(&mut self, t: f64, eta: &[f64; 6], nu: &[f64; 6], eta_d: &[f64], tau: &[f64; 6]) {
        let in_window = t >= self.settle_time;
        let mut pos2 = 0.0;
        for a in 0..6 {
            let e = eta[a] - eta_d[a];
            if a < 3 {
                pos2 += e * e;
            }
            if in_window {
                self.max_err[a] = self.max_err[a].max(e.abs());
            }
            self.peak_tau[a] = self.peak_tau[a].max(tau[a].abs());
        }
        self.sq_all += pos2;
        self.n += 1;
        if in_window {
            self.sq_win += pos2;
            self.n_win += 1;
        }
        self.last_eta = *eta;
        self.last_nu = *nu;
    }

    fn finish(&self, duration: f64) -> TrackingSummary {
        TrackingSummary {
            window: [self.settle_time, duration],
            max_abs_error_in_window: self.max_err,
            rms_position_error: (self.sq_all / self.n.max(1) as f64).sqrt(),
            rms_position_error_in_window: (self.sq_win / self.n_win.max(1) as f64).sqrt(),
            peak_abs_tau: self.peak_tau,
            final_eta: self.last_eta,
            final_nu: self.last_nu,
        }
    }
}

/// Per-parameter "within tolerance since" times and the excitation of `Z`, row by row.
struct EstimateAcc {
    names: Vec<String>,
    truth: Vec<f64>,
    settle_time: f64,
    /// First time after which the error has stayed within 1 % / 5 % (None: outside now).
    within: [Vec<Option<f64>>; 2],
    last_hat: Vec<f64>,
    lam_after: f64,
    lam_final: f64,
    lam_id_after: f64,
    max_null: f64,
    max_residual: f64,
    max_tau_f: f64,
}

impl EstimateAcc {
    fn new(names: Vec<String>, truth: Vec<f64>, settle_time: f64) -> Self {
        let n = truth.len();
        EstimateAcc {
            names,
            truth,
            settle_time,
            within: [vec![None; n], vec![None; n]],
            last_hat: vec![0.0; n],
            lam_after: f64::INFINITY,
            lam_final: f64::NAN,
            lam_id_after: f64::INFINITY,
            max_null: 0.0,
            max_residual: 0.0,
            max_tau_f: 0.0,
        }
    }

    fn error(&self, j: usize, estimate: f64) -> f64 {
        let truth = self.truth[j];
        let scale = if truth == 0.0 { 1.0 } else { truth.abs() };
        (estimate - truth).abs() / scale
    }

    fn add(&mut self, t: f64, hat: &[f64], excitation: &Excitation) {
        for j in 0..self.truth.len() {
            let e = self.error(j, hat[j]);
            for (k, tol) in [0.01, 0.05].into_iter().enumerate() {
                let w = &mut self.within[k][j];
                if e > tol {
                    *w = None;
                } else if w.is_none() {
                    *w = Some(t);
                }
            }
        }
        self.last_hat.copy_from_slice(hat);
        self.lam_final = excitation.lambda_min;
        if t >= self.settle_time {
            self.lam_after = self.lam_after.min(excitation.lambda_min);
            self.lam_id_after = self.lam_id_after.min(excitation.lambda_min_identifiable);
        }
        self.max_null = self.max_null.max(excitation.structural_null.abs());
    }

    fn parameters(&self) -> Vec<ParameterResult> {
        self.names
            .iter()
            .enumerate()
            .map(|(j, name)| ParameterResult {
                name: name.clone(),
                true_value: self.truth[j],
                final_estimate: self.last_hat[j],
                final_error: self.error(j, self.last_hat[j]),
                error_kind: if self.truth[j] == 0.0 {
                    "absolute"
                } else {
                    "relative"
                },
                within_1pct_after: self.within[0][j],
                within_5pct_after: self.within[1][j],
            })
            .collect()
    }
}

/// Excitation of the memory `Z` at one instant.
struct Excitation {
    lambda_min: f64,
    lambda_min_identifiable: f64,
    structural_null: f64,
}

/// `λ_min(Z)`, `λ_min` of `Z` on the identifiable subspace (the orthogonal complement of
/// the `r` independent structural null directions), and the largest `|nᵀZn|` along them,
/// from one eigenvalue computation per row: by Cauchy interlacing the smallest eigenvalue
/// of `Z` restricted to that complement lies between the `r`-th and `(r+1)`-th smallest
/// eigenvalues of `Z`, and since `Z n = 0` for these directions (up to round-off,
/// `‖Z n‖ ≤ √(λ_max(Z) · nᵀZn)`) it equals the `(r+1)`-th.
struct ExcitationProbe {
    /// Unit null vectors `n ∝ e_j − c e_k` of the proportional column pairs.
    nulls: Vec<DVector<f64>>,
    /// Number of independent null directions.
    rank: usize,
    /// Eigenvalue workspace (one per recorder: no allocation per row).
    eigen: crate::eigen::SymmetricEigenvalues,
}

impl ExcitationProbe {
    fn new(layout: &ModelLayout) -> Self {
        let nt = layout.n_theta();
        let nulls: Vec<DVector<f64>> = layout
            .facts
            .proportional_columns
            .iter()
            .map(|&(j, k, c)| {
                let mut n = DVector::zeros(nt);
                n[j] = 1.0;
                n[k] = -c;
                n.normalize()
            })
            .collect();
        let mut q: Vec<DVector<f64>> = Vec::new();
        for n in &nulls {
            let mut v = n.clone();
            for b in &q {
                v -= b * b.dot(&v);
            }
            if v.norm() > 1e-12 {
                q.push(v.normalize());
            }
        }
        ExcitationProbe {
            nulls,
            rank: q.len(),
            eigen: Default::default(),
        }
    }

    fn probe(&mut self, t: f64, z: &DMatrix<f64>) -> Result<Excitation, SimError> {
        let eig = self
            .eigen
            .compute(z.nrows(), |i, j| z[(i, j)])
            .map_err(|e| SimError::Diverged {
                time: t,
                message: format!("memory Z: {e}"),
            })?;
        let (lambda_min, lambda_min_identifiable) = (eig[0], eig[self.rank.min(eig.len() - 1)]);
        let structural_null = self
            .nulls
            .iter()
            .map(|n| quadratic_form(z, n))
            .fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
        Ok(Excitation {
            lambda_min,
            lambda_min_identifiable,
            structural_null,
        })
    }
}

/// `nᵀ Z n` without forming `Z n` (no allocation per output row).
fn quadratic_form(z: &DMatrix<f64>, n: &DVector<f64>) -> f64 {
    (0..n.len())
        .filter(|&i| n[i] != 0.0)
        .map(|i| n[i] * (0..n.len()).map(|j| z[(i, j)] * n[j]).sum::<f64>())
        .sum()
}

struct Recorder {
    model: crate::model::Model,
    gains: ControlGains,
    theta: Vec<f64>,
    /// What the controller commands (measured state, θ̂ or the design Θ).
    force: crate::closed_loop::CommandedForce,
    trajectory: TrajectorySource,
    adaptive: bool,
    lambda_f: f64,
    inertia: [f64; 36],
    probe: ExcitationProbe,
    row: Vec<f64>,
    sink: RowSink,
    convergence: Vec<[f64; 3]>,
    tracking: TrackingAcc,
    estimates: EstimateAcc,
    last_state: Vec<f64>,
    actuators: Option<ActuatorAcc>,
    /// Scratch: `Φ_f`, `Z`.
    phi_f: Vec<f64>,
    z: DMatrix<f64>,
}

impl Recorder {
    fn record(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
        let eta: [f64; 6] = std::array::from_fn(|i| x[i]);
        let nu: [f64; 6] = std::array::from_fn(|i| x[6 + i]);
        let tr = self.trajectory.sample(t);
        let l = self.model.layout().adaptive;
        let tau = self.force.at(t, x, &tr)?;
        let mut nu_r = [0.0; 6];
        self.model
            .reference_velocity(t, &eta, &tr, &self.gains, &mut nu_r)?;
        let (d, s) = metric_distance(&eta, &tr[..6], &nu, &nu_r, &self.inertia);
        self.convergence.push([t, d, s]);
        self.tracking.add(t, &eta, &nu, &tr[..6], &tau);
        self.row.clear();
        self.row.push(t);
        self.row.extend_from_slice(&x[..12]);
        self.row.extend_from_slice(&tr[..6]);
        self.row.extend_from_slice(&tau);
        if self.adaptive {
            self.row.extend_from_slice(self.force.parameters());
            memory_into(self.model.layout(), x, &mut self.z);
            let exc = self.probe.probe(t, &self.z)?;
            self.row.push(exc.lambda_min);
            if !self.probe.nulls.is_empty() {
                self.row.push(exc.lambda_min_identifiable);
                self.row.push(exc.structural_null);
            }
            self.estimates.add(t, self.force.parameters(), &exc);
            self.filter_identity(t, x, &nu)?;
            self.last_state.clear();
            self.last_state.extend_from_slice(x);
        }
        if let Some(act) = &mut self.actuators {
            let e: f64 = (0..3).map(|i| (eta[i] - tr[i]).powi(2)).sum::<f64>().sqrt();
            let base = if self.adaptive { l.len } else { 12 };
            act.add(&tau, &x[base..], e, &mut self.row);
        }
        self.sink.push(&self.row)
    }

    /// Pipeline identity Φ_f Θ = τ_f (plant, regressor, filters and controller together).
    fn filter_identity(&mut self, t: f64, x: &[f64], nu: &[f64; 6]) -> Result<(), SimError> {
        let l = self.model.layout().adaptive;
        let nt = l.n_theta;
        self.model.filtered_regressor(
            t,
            &x[l.signals..l.signals + l.n_signals],
            nu,
            &x[l.velocity_filter..l.velocity_filter + 6],
            self.lambda_f,
            &mut self.phi_f,
        )?;
        for r in 0..6 {
            let pred: f64 = (0..nt)
                .map(|j| self.phi_f[r * nt + j] * self.theta[j])
                .sum();
            let tau_f = x[l.tau_f + r];
            let e = &mut self.estimates;
            e.max_residual = e.max_residual.max((pred - tau_f).abs());
            e.max_tau_f = e.max_tau_f.max(tau_f.abs());
        }
        Ok(())
    }
}

/// Fill `z` with the memory `Z` (symmetric) of the adaptive state `x`.
fn memory_into(layout: &ModelLayout, x: &[f64], z: &mut DMatrix<f64>) {
    let nt = layout.n_theta();
    let off = layout.adaptive.memory;
    for i in 0..nt {
        for j in 0..nt {
            z[(i, j)] = x[off + layout.memory_index(i, j)];
        }
    }
}

/// The memory `Z` as a symmetric matrix, from the adaptive state of a model.
pub fn memory_matrix(layout: &ModelLayout, x: &[f64]) -> DMatrix<f64> {
    let nt = layout.n_theta();
    let mut z = DMatrix::zeros(nt, nt);
    memory_into(layout, x, &mut z);
    z
}

/// What [`simulate_watched`] calls at every output time: `false` stops the run.
pub type Watch<'a> = &'a mut dyn FnMut(f64) -> bool;

struct Obs<'a, 'w> {
    recorder: &'a mut Recorder,
    watch: Option<Watch<'w>>,
}

impl Observer for Obs<'_, '_> {
    fn observe(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
        if let Some(watch) = self.watch.as_mut()
            && !watch(t)
        {
            return Err(SimError::Cancelled { time: t });
        }
        self.recorder.record(t, x)
    }
}

/// Run a scenario to completion, keeping the time series in memory.
pub fn simulate(s: &Scenario) -> Result<RunOutput, SimError> {
    simulate_in_memory(s, None)
}

/// [`simulate`], calling `watch(t)` at every output time: for progress bars, and to
/// cancel (`watch` returns `false`, the run ends with [`SimError::Cancelled`]).
pub fn simulate_watched(s: &Scenario, watch: Watch<'_>) -> Result<RunOutput, SimError> {
    simulate_in_memory(s, Some(watch))
}

fn simulate_in_memory(s: &Scenario, watch: Option<Watch<'_>>) -> Result<RunOutput, SimError> {
    let n_rows = (s.duration / s.output_interval).ceil() as usize + 1;
    let mut out = run(s, watch, |cols| {
        Ok(RowSink::Memory(Vec::with_capacity(n_rows * cols.len())))
    })?;
    if let RowSink::Memory(rows) = out.1 {
        out.0.rows = rows;
    }
    Ok(out.0)
}

/// Run a scenario and write `timeseries.csv`, `convergence.csv` and `summary.json` into
/// `dir`, streaming the rows to the CSV as they are produced (memory does not grow with
/// the time series). Nothing in `dir` changes unless the run succeeds: every file is
/// written to a temporary name and renamed at the end.
pub fn simulate_into(s: &Scenario, dir: &Path) -> Result<Summary, SimError> {
    let (out, sink) = run(s, None, |columns| {
        let mut file = AtomicFile::create(&dir.join("timeseries.csv"))?;
        file.write_all((columns.join(",") + "\n").as_bytes())?;
        Ok(RowSink::Csv {
            file,
            line: String::new(),
        })
    })?;
    let (conv, summary) = (out.convergence_file(dir)?, out.summary_file(dir)?);
    if let RowSink::Csv { file, .. } = sink {
        file.commit()?;
    }
    conv.commit()?;
    summary.commit()?;
    Ok(out.summary)
}

fn run(
    s: &Scenario,
    watch: Option<Watch<'_>>,
    sink: impl FnOnce(&[String]) -> Result<RowSink, SimError>,
) -> Result<(RunOutput, RowSink), SimError> {
    let model = s.model().clone();
    let layout = model.layout().clone();
    let theta = s.theta_true();
    let gains = control_gains(s);
    let adaptive = s.controller == ControllerKind::Adaptive;
    let probe = ExcitationProbe::new(&layout);
    let actuators =
        crate::closed_loop::Actuation::of(&model, s.actuator_limit_scale())?.map(|actuation| {
            let n = actuation.u.len();
            ActuatorAcc {
                in_loop: true,
                actuation,
                saturated_rows: vec![0; n],
                peak: vec![0.0; n],
                worst_error_saturated: None,
                rows: 0,
            }
        });
    let n_act = actuators.as_ref().map_or(0, |a| a.peak.len());
    let cols = columns(adaptive, &layout.theta_names, probe.nulls.len(), n_act);
    let inertia = model.inertia(&theta)?;
    let nt = layout.n_theta();
    let mut rec = Recorder {
        model,
        gains,
        theta: theta.clone(),
        force: crate::closed_loop::CommandedForce::new(s),
        trajectory: TrajectorySource::from_spec(&s.trajectory, &s.source)?,
        adaptive,
        lambda_f: s.adaptive.as_ref().map_or(1.0, |a| a.lambda_f),
        inertia,
        probe,
        row: Vec::with_capacity(cols.len()),
        sink: sink(&cols)?,
        convergence: Vec::new(),
        tracking: TrackingAcc::new(s.settle_time),
        estimates: EstimateAcc::new(layout.theta_names.clone(), theta, s.settle_time),
        last_state: Vec::new(),
        actuators,
        phi_f: vec![0.0; 6 * nt],
        z: DMatrix::zeros(nt, nt),
    };
    let start = Instant::now();
    let mut obs = Obs {
        recorder: &mut rec,
        watch,
    };
    let stats = integrate_scenario(s, &mut obs)?;
    let wall = start.elapsed().as_secs_f64();
    let adaptive_summary = adaptive.then(|| adaptive_summary(&rec, &layout));
    let n = rec.tracking.n;
    let output = RunOutput {
        final_state: rec.last_state.clone(),
        columns: cols,
        rows: Vec::new(),
        convergence: std::mem::take(&mut rec.convergence),
        summary: Summary {
            tool_version: env!("CARGO_PKG_VERSION"),
            scenario: s.clone(),
            stats,
            simulated_seconds: s.duration,
            output_rows: n,
            wall_time_seconds: wall,
            wall_sim_seconds_per_second: s.duration / wall.max(1e-12),
            tracking: rec.tracking.finish(s.duration),
            adaptive: adaptive_summary,
            actuators: rec.actuators.as_ref().map(ActuatorAcc::finish),
        },
    };
    Ok((output, rec.sink))
}

/// Integrate a scenario's closed loop from its initial state, reporting every output
/// interval to `obs`.
pub fn integrate_scenario(s: &Scenario, obs: &mut impl Observer) -> Result<Stats, SimError> {
    match AdaptiveLoop::new(s)? {
        None => {
            let mut sys = IdealLoop::new(s)?;
            // [η; v], then the actuator outputs at rest when they are lagged
            let mut x0 = vec![0.0; sys.dims().0];
            x0[..6].copy_from_slice(&s.eta0);
            x0[6..12].copy_from_slice(&s.nu0);
            let mut ws = Workspace::for_system(&sys);
            integrate(
                &mut sys,
                s.integrator,
                s.work_budget,
                0.0,
                s.duration,
                &x0,
                s.output_interval,
                obs,
                &mut ws,
            )
        }
        Some(mut sys) => {
            let mut x0 = adaptive_initial_state(s);
            x0.resize(sys.dims().0, 0.0);
            let mut ws = Workspace::for_system(&sys);
            integrate(
                &mut sys,
                s.integrator,
                s.work_budget,
                0.0,
                s.duration,
                &x0,
                s.output_interval,
                obs,
                &mut ws,
            )
        }
    }
}

fn adaptive_summary(rec: &Recorder, layout: &ModelLayout) -> AdaptiveSummary {
    let names = &layout.theta_names;
    let nt = names.len();
    let e = &rec.estimates;
    let parameters = e.parameters();
    let z = memory_matrix(layout, &rec.last_state);
    let eig = nalgebra::SymmetricEigen::new(z);
    let mut order: Vec<usize> = (0..nt).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let final_z_eigenvalues: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i]).collect();
    let least_excited = order
        .iter()
        .take(4)
        .map(|&i| {
            let v: Vec<f64> = eig.eigenvectors.column(i).iter().copied().collect();
            WeakDirection {
                eigenvalue: eig.eigenvalues[i],
                combination: named_components(&v, names, 0.1),
            }
        })
        .collect();
    let names_where = |keep: &dyn Fn(&ParameterResult) -> bool| -> Vec<String> {
        parameters
            .iter()
            .filter(|p| keep(p))
            .map(|p| p.name.clone())
            .collect()
    };
    let combinations = layout
        .reduction
        .as_ref()
        .map(|r| r.combinations.clone())
        .unwrap_or_default();
    AdaptiveSummary {
        combinations,
        converged_1pct: names_where(&|p| p.final_error <= 0.01),
        not_converged_5pct: names_where(&|p| p.final_error > 0.05),
        parameters,
        final_z_eigenvalues,
        least_excited,
        lambda_min_z_final: e.lam_final,
        lambda_min_z_after_settle: e.lam_after,
        lambda_min_z_identifiable_after_settle: e.lam_id_after,
        max_abs_z_structural_null: e.max_null,
        structural_null_directions: rec.probe.nulls.len(),
        max_filter_identity_residual: e.max_residual,
        max_abs_tau_f: e.max_tau_f,
    }
}
