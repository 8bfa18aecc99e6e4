//! "The certificate covers this run": a bootstrap proof that the state never leaves the
//! box on which the rate was certified.
//!
//! With the rate `λ` proved on the region and metric `G`, the metric distance between the
//! run and the desired solution obeys `d(t) ≤ d(0)·e^{−λt}` while the state is in the box,
//! so every error component is bounded: `|e_i(t)| ≤ d(t)·√((G⁻¹)_ii)`. The reference
//! velocity `v_r = J⁻¹(η)(η̇_d − K_p(η − η_d))` (eq 29) is then bounded row by row:
//! `Rᵀ` has unit rows, and the generator bounds the rows of `T⁻¹` for every attitude.
//! Hence `|v_i| ≤ |v_r,i| + |e_v,i|` and `|θ| ≤ |θ_d| + |e_θ|`. If every bound stays strictly
//! inside the box on `[0, T]`, the state cannot reach the boundary (it would have to cross a
//! level the bound excludes, while the bound holds up to that moment): the run is covered.

use generated::vehicle::ControlGains;
use nalgebra::DMatrix;
use serde::Serialize;
use sim::Scenario;
use sim::closed_loop::TrajectorySource;

use crate::VerifyError;
use crate::verified::{self, UNIT_ROUNDOFF};

/// What the proof needs besides the scenario.
pub struct Setting<'a> {
    /// Kernels.
    pub model: &'a sim::model::Model,
    /// Gains.
    pub gains: &'a ControlGains,
    /// Velocity box.
    pub vm: [f64; 6],
    /// Pitch bound.
    pub theta_max: f64,
    /// Bounds on the row norms of `T⁻¹` (generator).
    pub row_bounds: [f64; 3],
}

/// One bounded quantity.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct InvarianceBound {
    /// What is bounded (`|u|`, …, `|θ|`).
    pub quantity: String,
    /// Its proved bound over `[0, T]`.
    pub bound: f64,
    /// The region's limit.
    pub limit: f64,
    /// `limit − bound` (negative: violated).
    pub margin: f64,
    /// Time at which the bound is largest.
    pub at_time: f64,
}

/// Whether the certificate covers the run.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Invariance {
    /// `true` when proved.
    pub covered: bool,
    /// "proved" or "not proved (…)".
    pub status: String,
    /// Initial metric distance `d(0)`.
    pub initial_distance: f64,
    /// The rate used.
    pub rate: f64,
    /// Horizon `T`.
    pub horizon: f64,
    /// Every bound.
    pub bounds: Vec<InvarianceBound>,
    /// What the proof assumes.
    pub assumptions: Vec<String>,
    /// When not proved: the region the bounds would need.
    pub needed_region: Option<String>,
}

const NAMES: [&str; 6] = ["u", "v", "w", "p", "q", "r"];

/// Per-component factors `√((G⁻¹)_ii)` of the metric, rounded up.
fn inverse_diagonal_roots(metric: &DMatrix<f64>) -> Result<Vec<f64>, VerifyError> {
    let n = metric.nrows();
    let diagonal = (0..n).all(|i| (0..n).all(|j| i == j || metric[(i, j)] == 0.0));
    if diagonal {
        return Ok((0..n)
            .map(|i| (1.0 / metric[(i, i)]).sqrt() * (1.0 + 4.0 * UNIT_ROUNDOFF))
            .collect());
    }
    // (G⁻¹)_ii ≤ 1/λ_min(G), with a rigorous lower bound on λ_min
    let lb = verified::lambda_min_lower_bound(metric)
        .filter(|l| *l > 0.0)
        .ok_or(VerifyError::MetricNotPositiveDefinite)?;
    Ok(vec![(1.0 / lb).sqrt() * (1.0 + 4.0 * UNIT_ROUNDOFF); n])
}

/// Prove (or fail to prove) that the run of `s` stays in the box. `rate` must be proved on
/// the region (0 otherwise); `theta_err`: `θ̂(0) − Θ` for λ2 (empty for λ1).
pub fn prove(
    s: &Scenario,
    set: Setting<'_>,
    metric: &DMatrix<f64>,
    rate: f64,
    theta_err: &[f64],
) -> Result<Invariance, VerifyError> {
    let mut traj = TrajectorySource::from_spec(s.trajectory(), s.source())
        .map_err(|e| VerifyError::Solver(e.to_string()))?;
    let tr0 = traj.sample(0.0);
    let mut v_r0 = [0.0; 6];
    set.model
        .reference_velocity(0.0, &s.eta0(), &tr0, set.gains, &mut v_r0)?;
    let mut e0 = DMatrix::<f64>::zeros(metric.nrows(), 1);
    for i in 0..6 {
        e0[i] = s.eta0()[i] - tr0[i];
        e0[6 + i] = s.nu0()[i] - v_r0[i];
    }
    for (k, e) in theta_err.iter().enumerate() {
        e0[12 + k] = *e;
    }
    // |e|ᵀ|G||e| ≥ eᵀGe, a sum of non-negative terms: its rounding is relative
    let n = metric.nrows();
    let quad: f64 = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| e0[i].abs() * metric[(i, j)].abs() * e0[j].abs())
        .sum();
    let d0 = quad.sqrt() * (1.0 + 4.0 * (n * n + 4) as f64 * UNIT_ROUNDOFF);
    let roots = inverse_diagonal_roots(metric)?;
    let h = s.output_interval().clamp(1e-4, 0.01);
    let steps = (s.duration() / h).ceil() as usize;
    let kp_lin = set.gains.kp[..3].iter().copied().fold(0.0, f64::max);
    let kp_ang = set.gains.kp[3..].iter().copied().fold(0.0, f64::max);
    // (bound, time) per quantity: u, v, w, p, q, r, θ
    let mut worst = [(0.0f64, 0.0f64); 7];
    for k in 0..=steps {
        let t = (k as f64 * h).min(s.duration());
        let tr = traj.sample(t);
        let d = d0 * (-rate * t).exp() * (1.0 + 4.0 * UNIT_ROUNDOFF);
        let norm =
            |x: &[f64]| x.iter().map(|a| a * a).sum::<f64>().sqrt() * (1.0 + 4.0 * UNIT_ROUNDOFF);
        let e_lin = d * roots[..3].iter().copied().fold(0.0, f64::max);
        let e_ang = d * roots[3..6].iter().copied().fold(0.0, f64::max);
        let y_lin = norm(&tr[6..9]) + kp_lin * e_lin;
        let y_ang = norm(&tr[9..12]) + kp_ang * e_ang;
        for i in 0..6 {
            let v_r = if i < 3 {
                y_lin
            } else {
                set.row_bounds[i - 3] * y_ang
            };
            let b = (v_r + d * roots[6 + i]) * (1.0 + 8.0 * UNIT_ROUNDOFF);
            if b > worst[i].0 {
                worst[i] = (b, t);
            }
        }
        let b = (tr[4].abs() + d * roots[4]) * (1.0 + 4.0 * UNIT_ROUNDOFF);
        if b > worst[6].0 {
            worst[6] = (b, t);
        }
    }
    let mut bounds = Vec::new();
    for (i, &(b, t)) in worst.iter().enumerate() {
        let (quantity, limit) = if i < 6 {
            (format!("|{}|", NAMES[i]), set.vm[i])
        } else {
            ("|θ|".to_string(), set.theta_max)
        };
        bounds.push(InvarianceBound {
            quantity,
            bound: b,
            limit,
            margin: limit - b,
            at_time: t,
        });
    }
    let violated: Vec<&InvarianceBound> = bounds.iter().filter(|b| b.margin <= 0.0).collect();
    let covered = rate > 0.0 && violated.is_empty() && d0.is_finite();
    let status = if covered {
        "proved".to_string()
    } else if rate <= 0.0 {
        "not proved: no positive rate is certified on the region".to_string()
    } else {
        format!(
            "not proved: {}",
            violated
                .iter()
                .map(|b| format!(
                    "{} ≤ {:.4} exceeds its limit {} by {:.4} (at t = {} s)",
                    b.quantity, b.bound, b.limit, -b.margin, b.at_time
                ))
                .collect::<Vec<_>>()
                .join("; ")
        )
    };
    let needed_region = (!covered && rate > 0.0).then(|| {
        format!(
            "the bounds would need |v_i| ≤ {:?} and |θ| ≤ {:.4} (a larger box can lower the certified rate: certify again on it)",
            bounds[..6].iter().map(|b| (b.bound * 1e4).ceil() / 1e4).collect::<Vec<_>>(),
            bounds[6].bound
        )
    });
    Ok(Invariance {
        covered,
        status,
        initial_distance: d0,
        rate,
        horizon: s.duration(),
        bounds,
        assumptions: vec![
            "R(η₂) is orthogonal, so the rows of Rᵀ have unit norm (`auv check` verifies RᵀR = I on 500 attitudes)".into(),
            format!("the sup-norms of η̇_d and θ_d on [0, {}] s are taken on a {h} s grid (the desired trajectory is data, not proved between grid points)", s.duration()),
        ],
        needed_region,
    })
}
