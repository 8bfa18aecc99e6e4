//! Robust batch least squares on the filtered equations, and what the data say about
//! each parameter.
//!
//! - **Scaling.** Parameters are estimated as relative changes `z` from the model
//!   file's nominal values, `θ = θ_nom + S z` with `S = diag(|θ_nom|)` (1 in SI units
//!   where the nominal is 0), so an eigenvalue `μ` of the scaled information matrix
//!   says how well a relative change along its direction is determined
//!   (standard error `≈ 1/√μ`).
//! - **Loss.** Huber's, per axis in units of a robust scale `σ_a = 1.4826 · median |r_a|`
//!   of the ordinary-least-squares residuals (then fixed), minimised by iteratively
//!   reweighted least squares. Axis weights `1/σ_a²` make forces and moments
//!   commensurable.
//! - **Identifiability.** A direction of the σ-weighted information matrix with `μ < 1`
//!   (a change of 100 % of the nominal along it is within one standard error) or
//!   `μ < 10⁻¹² μ_max` (round-off) is *unidentifiable*: it is reported by name and the
//!   estimate keeps the nominal value along it (no silent regularisation elsewhere). The
//!   subspace is decided once, before the Huber iterations, which then solve one convex
//!   problem on it.
//! - **Covariance.** The M-estimator's sandwich `B⁺ Ω B⁺`, with the covariance `Ω` of
//!   the scores' sum from overlapping batch means (Bartlett-kernel HAC): the filter makes
//!   the equation errors of neighbouring samples correlated, so the i.i.d. formula would
//!   be optimistic by the correlation length. The bandwidth is the larger of 4 filter
//!   time constants and 3 correlation lengths of the residuals; intervals use Student's
//!   t with the batch-means degrees of freedom `1.5 (N/L − 1)`.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rayon::prelude::*;
use sim::model::Model;

use crate::filter::Equations;
use crate::{IdentifyError, Options};

/// One unidentifiable direction.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Direction {
    /// Eigenvalue of the scaled information matrix (`1/√μ` ≈ relative standard error).
    pub information: f64,
    /// Components `(parameter, weight)` of the unit direction with `|weight| ≥ 0.1`.
    pub combination: Vec<(String, f64)>,
}

/// Residual diagnostics of one axis of the filtered equations.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AxisResiduals {
    /// Axis name (`X`, `Y`, `Z`, `K`, `M`, `N`).
    pub axis: &'static str,
    /// RMS of the filtered force [N or N m].
    pub rms_force: f64,
    /// RMS residual.
    pub rms_residual: f64,
    /// `1 − SS_res / SS_tot` of the filtered force.
    pub r2: f64,
    /// Robust scale `σ_a`.
    pub scale: f64,
    /// Fraction of samples the Huber loss down-weights (`|r| > c σ_a`).
    pub downweighted_fraction: f64,
    /// Autocorrelation of the residual at `(lag [s], value)`.
    pub autocorrelation: Vec<(f64, f64)>,
    /// First lag at which the autocorrelation falls below `1/e` [s].
    pub correlation_time: f64,
    /// Lag-1 autocorrelation of consecutive batch sums of length `L`: near 0 when the
    /// bandwidth covers the correlation the covariance must account for.
    pub batch_autocorrelation: f64,
}

/// How the fit went.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Fit {
    /// IRLS iterations.
    pub iterations: usize,
    /// Whether the relative change of the estimate fell below 1e-10.
    pub converged: bool,
    /// Huber threshold.
    pub huber_c: f64,
    /// Bandwidth `L` of the batch means [samples].
    pub bandwidth_samples: usize,
    /// The same in seconds.
    pub bandwidth_seconds: f64,
    /// Degrees of freedom of the intervals.
    pub degrees_of_freedom: f64,
    /// Two-sided 95 % quantile of Student's t used.
    pub t_quantile: f64,
    /// Number of samples (six equations each).
    pub samples: usize,
}

/// The identified parameters and everything the report states about them.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// Parameter names (the working model's).
    pub names: Vec<String>,
    /// Nominal values from the model file.
    pub nominal: Vec<f64>,
    /// Estimates (nominal along unidentifiable directions).
    pub theta: Vec<f64>,
    /// Whether each parameter is determined by the data (not in an unidentifiable direction).
    pub identifiable: Vec<bool>,
    /// Standard errors (identifiable parameters).
    pub std_error: Vec<Option<f64>>,
    /// 95 % intervals (identifiable parameters).
    pub ci95: Vec<Option<[f64; 2]>>,
    /// Covariance of the estimates (row-major), zero along unidentifiable directions.
    pub covariance: Vec<f64>,
    /// Eigenvalues of the scaled information matrix, ascending.
    pub information_eigenvalues: Vec<f64>,
    /// Condition number of the scaled information matrix on the identifiable subspace.
    pub condition_number: f64,
    /// Unidentifiable directions.
    pub unidentifiable: Vec<Direction>,
    /// Per axis.
    pub residuals: Vec<AxisResiduals>,
    /// The fit.
    pub fit: Fit,
    /// Up to 1500 samples for figures: `(t, τ_f, Φ_f θ)`.
    pub trace: Vec<(f64, [f64; 6], [f64; 6])>,
    /// Named warnings (poor excitation, short logs, correlation beyond the bandwidth).
    pub warnings: Vec<String>,
}

/// Axis names of the body force.
pub const AXES: [&str; 6] = ["X", "Y", "Z", "K", "M", "N"];

/// Samples per chunk of the parallel passes: fixed, so that the sums are added in the
/// same order — and the results are the same bytes — on any number of threads.
const CHUNK: usize = 4096;

/// `1 − SS_res / SS_tot` of `force` (about its mean) with residuals `r`; NaN for a
/// constant force.
pub(crate) fn r_squared(force: &[f64], r: &[f64]) -> f64 {
    let mean = force.iter().sum::<f64>() / force.len() as f64;
    let ss_tot: f64 = force.iter().map(|x| (x - mean).powi(2)).sum();
    let ss_res: f64 = r.iter().map(|x| x * x).sum();
    if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else {
        f64::NAN
    }
}

/// Residual `τ_f − Φ_f θ` of every sample.
pub(crate) fn residuals(eq: &Equations, theta: &[f64]) -> Vec<[f64; 6]> {
    (0..eq.len())
        .into_par_iter()
        .with_min_len(CHUNK)
        .map(|k| {
            let p = eq.predict(k, theta);
            std::array::from_fn(|a| eq.tau_f[k][a] - p[a])
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// `σ_a = 1.4826 · median |r_a|`, floored at 1e-7 of the axis's RMS filtered force
/// (below that, residuals are the interpolation's and round-off, not information) and at
/// 1e-9 of the largest (an axis the data never move must not weigh its round-off).
fn robust_scales(eq: &Equations, r: &[[f64; 6]]) -> [f64; 6] {
    let force: [f64; 6] = std::array::from_fn(|a| rms(eq.tau_f.iter().map(|f| f[a])));
    let global = force.iter().cloned().fold(0.0, f64::max) * 1e-9;
    std::array::from_fn(|a| {
        let s = 1.4826 * median(r.iter().map(|x| x[a].abs()).collect());
        s.max(1e-7 * force[a]).max(global).max(f64::MIN_POSITIVE)
    })
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    (s / n.max(1) as f64).sqrt()
}

/// `Σ w φ̃ φ̃ᵀ` and `Σ w φ̃ (τ_f − Φ_f θ_nom)` in the scaled coordinates, with the weight
/// of each equation from `weight(k, axis)`: chunks in parallel, added in chunk order.
fn normal_equations(
    eq: &Equations,
    scale: &[f64],
    rhs: &[[f64; 6]],
    weight: impl Fn(usize, usize) -> f64 + Sync,
) -> (DMatrix<f64>, DVector<f64>) {
    let p = eq.n_theta;
    let chunks: Vec<(DMatrix<f64>, DVector<f64>)> = (0..eq.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut a = DMatrix::zeros(p, p);
            let mut b = DVector::zeros(p);
            for k in c * CHUNK..((c + 1) * CHUNK).min(eq.len()) {
                accumulate(eq, scale, rhs, k, &weight, &mut a, &mut b);
            }
            (a, b)
        })
        .collect();
    let mut a = DMatrix::zeros(p, p);
    let mut b = DVector::zeros(p);
    for (ca, cb) in chunks {
        a += ca;
        b += cb;
    }
    for i in 0..p {
        for j in 0..i {
            a[(j, i)] = a[(i, j)];
        }
    }
    (a, b)
}

/// Sample `k`'s six equations into the lower triangle of `a` and into `b`.
fn accumulate(
    eq: &Equations,
    scale: &[f64],
    rhs: &[[f64; 6]],
    k: usize,
    weight: &impl Fn(usize, usize) -> f64,
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
) {
    for ax in 0..6 {
        let w = weight(k, ax);
        if w == 0.0 {
            continue;
        }
        let (cols, vals) = eq.row(k, ax);
        for (i, (&ci, &vi)) in cols.iter().zip(vals).enumerate() {
            let x = w * vi * scale[ci];
            b[ci] += x * rhs[k][ax];
            for (&cj, &vj) in cols[..=i].iter().zip(&vals[..=i]) {
                a[(ci, cj)] += x * vj * scale[cj];
            }
        }
    }
}

/// The identifiable subspace of a scaled information matrix `Ã` (relative changes,
/// weights `1/σ²`): its eigen-directions `u`, each kept when its information `uᵀ Ã u`
/// is above round-off (`10⁻¹²` of the largest) and, once the weights carry the noise
/// scale, at least 1 (a change of 100 % of the nominal along `u` is more than one
/// standard error).
struct Subspace {
    /// Kept unit directions (relative-change coordinates) with their information.
    kept: Vec<(DVector<f64>, f64)>,
    /// Dropped unit directions with their information.
    dropped: Vec<(DVector<f64>, f64)>,
    /// The information of every direction, ascending.
    information: Vec<f64>,
    /// The round-off level: `10⁻¹²` of the largest information.
    round_off: f64,
}

impl Subspace {
    fn of(a: &DMatrix<f64>, noise_scaled: bool) -> Subspace {
        let eigen = SymmetricEigen::new(a.clone());
        let max = eigen.eigenvalues.iter().cloned().fold(0.0, f64::max);
        let round_off = 1e-12 * max;
        let mut s = Subspace {
            kept: Vec::new(),
            dropped: Vec::new(),
            information: Vec::new(),
            round_off,
        };
        for (i, &w) in eigen.eigenvalues.iter().enumerate() {
            let u = eigen.eigenvectors.column(i).into_owned();
            if w > round_off && (!noise_scaled || w >= 1.0) {
                s.kept.push((u, w));
            } else {
                s.dropped.push((u, w.max(0.0)));
            }
        }
        s.information = eigen.eigenvalues.iter().map(|w| w.max(0.0)).collect();
        s.information.sort_by(f64::total_cmp);
        s
    }

    /// The kept directions as the columns of `U`.
    fn basis(&self) -> DMatrix<f64> {
        let n = self.information.len();
        if self.kept.is_empty() {
            return DMatrix::zeros(n, 0);
        }
        DMatrix::from_columns(&self.kept.iter().map(|(u, _)| u.clone()).collect::<Vec<_>>())
    }

    /// `U (Uᵀ A U)⁻¹ Uᵀ` for another matrix `A` on the kept directions (a later
    /// iteration's weights, or the bread).
    fn restricted_inverse(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        let u = self.basis();
        let inner = u.transpose() * a * &u;
        let eigen = SymmetricEigen::new(inner);
        let mut inv = DMatrix::zeros(u.ncols(), u.ncols());
        for (i, &w) in eigen.eigenvalues.iter().enumerate() {
            if w > 0.0 {
                let v = eigen.eigenvectors.column(i);
                inv += v * v.transpose() / w;
            }
        }
        &u * inv * u.transpose()
    }

    /// `Ã⁺ x` on the kept directions.
    fn solve(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut z = DVector::zeros(x.len());
        for (u, w) in &self.kept {
            z += u * (u.dot(x) / w);
        }
        z
    }

    /// The dropped directions, named.
    fn dropped(&self, names: &[String]) -> Vec<Direction> {
        let mut out: Vec<Direction> = self
            .dropped
            .iter()
            .map(|(v, info)| Direction {
                information: *info,
                combination: sim::run::named_components(v.as_slice(), names, 0.1),
            })
            .collect();
        out.sort_by(|a, b| a.information.total_cmp(&b.information));
        out
    }

    /// Per parameter: whether it lies (to 1 %) in the span of the kept directions (unit
    /// eigenvectors, so already orthonormal).
    fn determined(&self) -> Vec<bool> {
        let n = self.information.len();
        (0..n)
            .map(|j| {
                let inside: f64 = self.kept.iter().map(|(u, _)| u[j] * u[j]).sum();
                1.0 - inside < 1e-2
            })
            .collect()
    }
}

/// Huber's `ψ(u)/u` (the IRLS weight) and `ψ(u)`.
fn huber_weight(u: f64, c: f64) -> f64 {
    if u.abs() <= c { 1.0 } else { c / u.abs() }
}

/// The robust fit: IRLS from ordinary least squares.
struct Irls {
    theta: Vec<f64>,
    sigma: [f64; 6],
    r: Vec<[f64; 6]>,
    /// Residuals at the nominal parameters (the right-hand side of every solve).
    base: Vec<[f64; 6]>,
    iterations: usize,
    converged: bool,
    /// The identifiable subspace.
    sub: Subspace,
}

fn irls(eq: &Equations, nominal: &[f64], scale: &[f64], c: f64) -> Irls {
    let p = eq.n_theta;
    let base = residuals(eq, nominal);
    let update =
        |z: &DVector<f64>| -> Vec<f64> { (0..p).map(|j| nominal[j] + scale[j] * z[j]).collect() };
    // ordinary least squares for the axis scales, then the weighted information decides
    // the identifiable subspace once (so the iterations below solve one convex problem)
    let (a, b) = normal_equations(eq, scale, &base, |_, _| 1.0);
    let z0 = Subspace::of(&a, false).solve(&b);
    let sigma = robust_scales(eq, &residuals(eq, &update(&z0)));
    let (a, b) = normal_equations(eq, scale, &base, |_, ax| 1.0 / (sigma[ax] * sigma[ax]));
    let sub = Subspace::of(&a, true);
    let mut z = sub.solve(&b);
    let mut r = residuals(eq, &update(&z));
    // Huber with the scale fixed
    let (mut iterations, mut converged) = (2, false);
    while iterations < 100 {
        let (a, b) = normal_equations(eq, scale, &base, |k, ax| {
            huber_weight(r[k][ax] / sigma[ax], c) / (sigma[ax] * sigma[ax])
        });
        let z_new = sub.restricted_inverse(&a) * b;
        let change = (&z_new - &z).amax();
        z = z_new;
        r = residuals(eq, &update(&z));
        iterations += 1;
        if change <= 1e-9 * (1.0 + z.amax()) {
            converged = true;
            break;
        }
    }
    Irls {
        theta: update(&z),
        sigma,
        r,
        base,
        iterations,
        converged,
        sub,
    }
}

/// Two-sided 95 % quantile of Student's t with `nu` degrees of freedom (Cornish–Fisher
/// expansion about the normal quantile; relative error 1.2e-3 at `nu = 3`, 1.1e-4 at 5,
/// 4e-6 at 10, so about a tenth of a percent narrow at worst).
pub fn t_quantile_95(nu: f64) -> f64 {
    let z: f64 = 1.959_963_984_540_054;
    let (z3, z5, z7, z9) = (z.powi(3), z.powi(5), z.powi(7), z.powi(9));
    z + (z3 + z) / (4.0 * nu)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * nu.powi(2))
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * nu.powi(3))
        + (79.0 * z9 + 776.0 * z7 + 1482.0 * z5 - 1920.0 * z3 - 945.0 * z) / (92160.0 * nu.powi(4))
}

/// Autocorrelation of `x` at `lag`.
fn autocorrelation(x: &[f64], lag: usize) -> f64 {
    let n = x.len();
    if lag >= n {
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let var: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
    if var == 0.0 {
        return 0.0;
    }
    let cov: f64 = (0..n - lag)
        .map(|i| (x[i] - mean) * (x[i + lag] - mean))
        .sum();
    cov / var
}

/// First geometric lag (1, 2, 4, …) at which the autocorrelation is at most `level`.
fn correlation_lag(x: &[f64], level: f64) -> usize {
    let mut lag = 1;
    while lag < x.len() / 2 {
        if autocorrelation(x, lag) <= level {
            return lag;
        }
        lag *= 2;
    }
    x.len() / 2
}

/// The covariance of the sum of the scores (`N × p`, row-major) by overlapping batch
/// means with window `l`: `N` times their long-run covariance, the sandwich's `Ω`.
fn batch_means_covariance(scores: &[f64], p: usize, l: usize) -> DMatrix<f64> {
    let n = scores.len() / p;
    let mean: Vec<f64> = (0..p)
        .map(|j| (0..n).map(|k| scores[k * p + j]).sum::<f64>() / n as f64)
        .collect();
    let mut window = vec![0.0; p];
    for k in 0..l {
        for j in 0..p {
            window[j] += scores[k * p + j] - mean[j];
        }
    }
    let mut omega = DMatrix::zeros(p, p);
    let windows = n - l + 1;
    for start in 0..windows {
        if start > 0 {
            for j in 0..p {
                window[j] += scores[(start + l - 1) * p + j] - scores[(start - 1) * p + j];
            }
        }
        for i in 0..p {
            for j in 0..=i {
                omega[(i, j)] += window[i] * window[j];
            }
        }
    }
    let f = n as f64 / (windows as f64 * l as f64);
    for i in 0..p {
        for j in 0..=i {
            omega[(i, j)] *= f;
            omega[(j, i)] = omega[(i, j)];
        }
    }
    omega
}

/// The residual diagnostics of axis `a`.
fn axis_residuals(eq: &Equations, fit: &Irls, a: usize, c: f64, l: usize, h: f64) -> AxisResiduals {
    let r: Vec<f64> = fit.r.iter().map(|x| x[a]).collect();
    let f: Vec<f64> = eq.tau_f.iter().map(|x| x[a]).collect();
    let lags = [1, (l / 8).max(1), (l / 4).max(1), (l / 2).max(1), l];
    let batch: Vec<f64> = r
        .chunks(l)
        .filter(|c| c.len() == l)
        .map(|c| c.iter().sum())
        .collect();
    AxisResiduals {
        axis: AXES[a],
        rms_force: rms(f.iter().cloned()),
        rms_residual: rms(r.iter().cloned()),
        r2: r_squared(&f, &r),
        scale: fit.sigma[a],
        downweighted_fraction: r.iter().filter(|x| x.abs() > c * fit.sigma[a]).count() as f64
            / r.len() as f64,
        autocorrelation: lags
            .iter()
            .map(|&lag| (lag as f64 * h, autocorrelation(&r, lag)))
            .collect(),
        correlation_time: correlation_lag(&r, (-1.0f64).exp()) as f64 * h,
        batch_autocorrelation: autocorrelation(&batch, 1),
    }
}

/// The scaling `S`: `|θ_nom|`, or 1 where the nominal is 0.
fn parameter_scales(nominal: &[f64]) -> Vec<f64> {
    nominal
        .iter()
        .map(|x| if *x != 0.0 { x.abs() } else { 1.0 })
        .collect()
}

/// The batch-means bandwidth from the filter and the residuals' correlation.
fn bandwidth(
    eq: &Equations,
    fit: &Irls,
    lambda_f: f64,
    h: f64,
    warnings: &mut Vec<String>,
) -> usize {
    let n = eq.len();
    let filter = (4.0 / (lambda_f * h)).ceil() as usize;
    let data = (0..6)
        .map(|a| {
            let r: Vec<f64> = fit.r.iter().map(|x| x[a]).collect();
            correlation_lag(&r, 0.05)
        })
        .max()
        .unwrap_or(1);
    let wanted = filter.max(3 * data).max(1);
    if wanted > n / 4 {
        warnings.push(format!(
            "the log holds {n} samples, fewer than 4 correlation windows of {wanted} samples: the batch-means bandwidth is cut to {}, and the intervals may be optimistic",
            n / 4
        ));
        return (n / 4).max(1);
    }
    wanted
}

/// The sandwich `B⁺ Ω B⁺` in the scaled coordinates: `B` the information with Huber's
/// `ψ'` weights, `Ω` the batch-means covariance of the scores' sum (window `l`).
fn sandwich(eq: &Equations, scale: &[f64], fit: &Irls, c: f64, l: usize) -> DMatrix<f64> {
    let p = eq.n_theta;
    let (bread, _) = normal_equations(eq, scale, &fit.base, |k, ax| {
        let u = fit.r[k][ax] / fit.sigma[ax];
        if u.abs() <= c {
            1.0 / (fit.sigma[ax] * fit.sigma[ax])
        } else {
            0.0
        }
    });
    let mut scores = vec![0.0; eq.len() * p];
    for k in 0..eq.len() {
        for ax in 0..6 {
            let u = fit.r[k][ax] / fit.sigma[ax];
            let psi = u * huber_weight(u, c) / fit.sigma[ax];
            let (cols, vals) = eq.row(k, ax);
            for (&j, &v) in cols.iter().zip(vals) {
                scores[k * p + j] += psi * v * scale[j];
            }
        }
    }
    let omega = batch_means_covariance(&scores, p, l);
    let binv = fit.sub.restricted_inverse(&bread);
    &binv * omega * &binv
}

/// One named warning per unidentifiable direction, saying why.
fn warn_unidentifiable(dirs: &[Direction], round_off: f64, warnings: &mut Vec<String>) {
    for d in dirs {
        let why = if d.information >= 1.0 {
            format!(
                "below the round-off level {round_off:.3e}, 10⁻¹² of the best-determined direction's"
            )
        } else if d.information > 0.0 {
            format!(
                "a change of 100 % of the nominal along it is within {} standard errors",
                sim::output::human(1.0 / d.information.sqrt())
            )
        } else {
            "the log does not move it at all".to_string()
        };
        warnings.push(format!(
            "unidentifiable direction {} (information {:.3e}: {why}); the estimate keeps the nominal value along it",
            sim::run::describe_components(&d.combination),
            d.information,
        ));
    }
}

/// Identify from the filtered equations.
pub fn estimate(
    eq: &Equations,
    model: &Model,
    options: &Options,
    path: &str,
) -> Result<Estimate, IdentifyError> {
    let p = eq.n_theta;
    let names = model.layout().theta_names.clone();
    let nominal = model.layout().theta_nominal.clone();
    let h = median(
        eq.t.windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > 0.0)
            .collect(),
    );
    if eq.len() < 2 * p {
        return Err(IdentifyError::TooShort {
            path: path.to_string(),
            message: format!(
                "{} usable samples for {p} parameters; at least {} are needed",
                eq.len(),
                2 * p
            ),
        });
    }
    let scale = parameter_scales(&nominal);
    let fit = irls(eq, &nominal, &scale, options.huber_c);
    let mut warnings = Vec::new();
    let l = bandwidth(eq, &fit, options.lambda_f, h, &mut warnings);
    let dof = 1.5 * (eq.len() as f64 / l as f64 - 1.0);
    if dof < 3.0 {
        return Err(IdentifyError::TooShort {
            path: path.to_string(),
            message: format!(
                "{} samples cover {:.1} correlation windows of {l} samples ({} s); the intervals need at least 3 — log for longer",
                eq.len(),
                eq.len() as f64 / l as f64,
                sim::output::human(l as f64 * h)
            ),
        });
    }
    let c = options.huber_c;
    let sub = &fit.sub;
    let cov_z = sandwich(eq, &scale, &fit, c, l);
    let t = t_quantile_95(dof);
    let identifiable = sub.determined();
    let mut covariance = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..p {
            covariance[i * p + j] = scale[i] * scale[j] * cov_z[(i, j)];
        }
    }
    let std_error: Vec<Option<f64>> = (0..p)
        .map(|j| identifiable[j].then(|| covariance[j * p + j].max(0.0).sqrt()))
        .collect();
    let ci95 = (0..p)
        .map(|j| std_error[j].map(|s| [fit.theta[j] - t * s, fit.theta[j] + t * s]))
        .collect();
    let eig = sub.information.clone();
    let kept: Vec<f64> = sub.kept.iter().map(|(_, w)| *w).collect();
    let condition_number = kept.iter().cloned().fold(0.0, f64::max)
        / kept.iter().cloned().fold(f64::INFINITY, f64::min);
    let unidentifiable = sub.dropped(&names);
    warn_unidentifiable(&unidentifiable, sub.round_off, &mut warnings);
    let residuals: Vec<AxisResiduals> = (0..6)
        .map(|a| axis_residuals(eq, &fit, a, c, l, h))
        .collect();
    for r in &residuals {
        if r.batch_autocorrelation > 0.3 {
            warnings.push(format!(
                "axis {}: consecutive batch sums are correlated ({:.2}): the residuals are correlated beyond the bandwidth ({} s), so the intervals may be optimistic (unmodelled dynamics or a biased model?)",
                r.axis,
                r.batch_autocorrelation,
                sim::output::human(l as f64 * h)
            ));
        }
    }
    if !fit.converged {
        warnings.push(format!(
            "the Huber iterations did not converge in {} iterations",
            fit.iterations
        ));
    }
    let stride = eq.len().div_ceil(1500).max(1);
    let trace = (0..eq.len())
        .step_by(stride)
        .map(|k| (eq.t[k], eq.tau_f[k], eq.predict(k, &fit.theta)))
        .collect();
    Ok(Estimate {
        names,
        nominal,
        theta: fit.theta.clone(),
        identifiable,
        std_error,
        ci95,
        covariance,
        information_eigenvalues: eig,
        condition_number,
        unidentifiable,
        residuals,
        fit: Fit {
            iterations: fit.iterations,
            converged: fit.converged,
            huber_c: c,
            bandwidth_samples: l,
            bandwidth_seconds: l as f64 * h,
            degrees_of_freedom: dof,
            t_quantile: t,
            samples: eq.len(),
        },
        trace,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_t_quantile_matches_tables() {
        // two-sided 95 %: t(3) = 3.182, t(5) = 2.571, t(10) = 2.228, t(30) = 2.042
        for (nu, want) in [
            (3.0, 3.1824),
            (5.0, 2.5706),
            (10.0, 2.2281),
            (30.0, 2.0423),
            (1e6, 1.96),
        ] {
            let t = t_quantile_95(nu);
            assert!(
                (t - want).abs() / want < 2e-3,
                "t({nu}) = {t}, table {want}"
            );
        }
    }

    #[test]
    fn batch_means_recover_the_long_run_variance_of_a_correlated_series() {
        // AR(1) with coefficient ρ: long-run variance σ²/(1 − ρ)², σ² the innovation's
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let (rho, n) = (0.9, 200_000);
        let mut x = 0.0;
        let s: Vec<f64> = (0..n)
            .map(|_| {
                x = rho * x + normal.sample(&mut rng);
                x
            })
            .collect();
        let omega = batch_means_covariance(&s, 1, 400)[(0, 0)] / n as f64;
        let want = 1.0 / (1.0 - rho).powi(2);
        assert!((omega / want - 1.0).abs() < 0.1, "{omega} vs {want}");
        // the i.i.d. formula would be 1/(1 − ρ²) ≈ 5.3, nineteen times smaller
        assert!(omega > 10.0 / (1.0 - rho * rho));
    }
}
