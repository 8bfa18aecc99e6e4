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
use sim::closed_loop::TrajectoryEnclosure;

use kernel_api::Interval;

use super::comparison::{Comparison, up};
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
    /// The plant's parameters Θ (the kernels' `params`).
    pub params: &'a [f64],
    /// What the bound on `Rᵀ`'s rows rests on (the one assumption of the argument), in words.
    pub rotation_check: String,
    /// `‖Metric_exact − Metric‖₂`: how far the exact metric (the one the rate is proved in,
    /// with the exact `M(Θ)`) can lie from the f64 one these bounds compute with.
    pub metric_radius: f64,
}

/// The exact metric `G_e` within `r` of `G` in the 2-norm, with `ρ = r/λ_min(G)`:
/// `(1 − ρ)G ⪯ G_e ⪯ (1 + ρ)G`, so distances in `G_e` are at most `√(1 + ρ)` times those in
/// `G`, `√((G_e⁻¹)_ii) ≤ √((G⁻¹)_ii)/√(1 − ρ)`, and `|G_e⁻¹ − G⁻¹|_ij ≤ ρ/(λ_min(1 − ρ))`.
/// `(distance factor, root factor, inverse widening)`, all 1, 1, 0 when `r = 0`.
fn metric_slack(metric: &DMatrix<f64>, radius: f64) -> Result<(f64, f64, f64), VerifyError> {
    if radius == 0.0 {
        return Ok((1.0, 1.0, 0.0));
    }
    let lb = verified::lambda_min_lower_bound(metric)
        .filter(|l| *l > 0.0)
        .ok_or(VerifyError::MetricNotPositiveDefinite)?;
    let rho = up(radius / lb);
    if rho.is_nan() || rho >= 0.5 {
        return Err(VerifyError::MetricNotPositiveDefinite);
    }
    let below = (1.0 - rho).next_down();
    Ok((
        up((1.0 + rho).sqrt()),
        up(1.0 / below.sqrt()),
        up(rho / (lb * below).next_down()),
    ))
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
    /// Initial metric distance `d(0)` (`None`: coverage not tried).
    pub initial_distance: Option<f64>,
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
    /// Which argument gave the bounds, in words.
    pub argument: String,
    /// The refined argument (comparison system), when it was tried.
    pub comparison: Option<ComparisonOutcome>,
}

/// What the comparison-system argument found.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ComparisonOutcome {
    /// Whether it closed (every bound strictly inside its box).
    pub proved: bool,
    /// The velocity box `|v_i| ≤ box_i` it was closed on (last one tried if not).
    pub velocity_box: [f64; 6],
    /// The pitch bound of that box.
    pub theta_box: f64,
    /// Boxes tried.
    pub rounds: usize,
    /// Steps of the rigorous integration on the last box.
    pub steps: usize,
    /// Why it did not apply or did not close (empty when proved).
    pub reason: String,
}

impl Invariance {
    /// Coverage not tried, with the reason as its status (no bounds, nothing assumed).
    pub fn not_applied(status: String, horizon: f64) -> Invariance {
        Invariance {
            covered: false,
            status,
            initial_distance: None,
            rate: 0.0,
            horizon,
            bounds: Vec::new(),
            assumptions: Vec::new(),
            needed_region: None,
            argument: "not applied".into(),
            comparison: None,
        }
    }
}

const NAMES: [&str; 6] = ["u", "v", "w", "p", "q", "r"];

/// Whether every off-diagonal entry is exactly zero.
fn is_diagonal(m: &DMatrix<f64>) -> bool {
    let n = m.nrows();
    (0..n).all(|i| (0..n).all(|j| i == j || m[(i, j)] == 0.0))
}

/// Per-component factors `√((G⁻¹)_ii)` of the metric, rounded up.
fn inverse_diagonal_roots(metric: &DMatrix<f64>) -> Result<Vec<f64>, VerifyError> {
    let n = metric.nrows();
    if is_diagonal(metric) {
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

/// The error at `t = 0` in the metric's coordinates, and its metric length `d(0)`.
pub(super) struct Start {
    /// `(η − η_d, v − v_r, θ̂ − Θ)` at `t = 0`.
    pub error: Vec<f64>,
    /// `d(0) = √(eᵀ G e)`, rounded up.
    pub distance: f64,
}

pub(super) fn start(
    s: &Scenario,
    set: &Setting<'_>,
    traj: &TrajectoryEnclosure,
    metric: &DMatrix<f64>,
    theta_err: &[f64],
) -> Result<Start, VerifyError> {
    // η_d(0) and v_r(0) enclosed (trajectory tape and generated interval kernel), so the
    // rounding of both is inside the bound on |e(0)|
    let tr0 = traj.over(0.0, 0.0);
    let eta0: Vec<Interval> = s.eta0().iter().map(|&x| Interval::point(x)).collect();
    let kp: Vec<Interval> = set.gains.kp.iter().map(|&x| Interval::point(x)).collect();
    let v_r0 = set.model.eval_kernel_interval(
        kernel_api::KernelId::ReferenceVelocity,
        &[("eta", &eta0), ("traj", &tr0), ("kp", &kp)],
    )?;
    let n = metric.nrows();
    let mut e0 = vec![0.0; n];
    for i in 0..6 {
        e0[i] = (eta0[i] - tr0[i]).magnitude();
        e0[6 + i] = (Interval::point(s.nu0()[i]) - v_r0[i]).magnitude();
    }
    for (k, e) in theta_err.iter().enumerate() {
        e0[12 + k] = e.abs();
    }
    if e0.iter().any(|e| !e.is_finite()) {
        return Err(VerifyError::Unsupported(
            "the initial error is not bounded: η_d(0) or v_r(0) could not be enclosed".into(),
        ));
    }
    // |e|ᵀ|G||e| ≥ eᵀGe, a sum of non-negative terms: its rounding is relative
    let quad: f64 = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| e0[i] * metric[(i, j)].abs() * e0[j])
        .sum();
    Ok(Start {
        error: e0,
        distance: quad.sqrt() * (1.0 + 4.0 * (n * n + 4) as f64 * UNIT_ROUNDOFF),
    })
}

/// Bounds over one time interval of what the state bounds need from the desired
/// trajectory: `sup ‖η̇_d,lin‖₂`, `sup ‖η̇_d,ang‖₂`, `sup |θ_d|`.
#[derive(Clone, Copy)]
struct TrajectoryBounds {
    lin_rate: f64,
    ang_rate: f64,
    pitch: f64,
}

impl TrajectoryBounds {
    /// From an enclosure of `[η_d, η̇_d, η̈_d]` over the interval.
    fn of(enclosure: &[Interval]) -> TrajectoryBounds {
        let norm = |r: std::ops::Range<usize>| {
            up(r.map(|i| enclosure[i].magnitude().powi(2))
                .sum::<f64>()
                .sqrt())
        };
        let finite = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
        TrajectoryBounds {
            lin_rate: finite(norm(6..9)),
            ang_rate: finite(norm(9..12)),
            pitch: finite(enclosure[4].magnitude()),
        }
    }
}

/// What the state bounds need from the errors at one time (all upper bounds).
struct ErrorBounds {
    /// `‖K_p e_lin‖₂`.
    kp_e_lin: f64,
    /// `‖K_p e_ang‖₂`.
    kp_e_ang: f64,
    /// `|v_i − v_r,i|`.
    s: [f64; 6],
    /// `|θ − θ_d|`.
    e_theta: f64,
}

/// Bounds on `|u|, …, |r|, |θ|` over a time interval from bounds on the errors and on the
/// desired trajectory over the same interval: `v = v_r + s` with `v_r = J⁻¹(η̇_d − K_p e)`
/// bounded row by row, `θ = θ_d + e_θ`.
fn state_bounds(set: &Setting<'_>, tr: &TrajectoryBounds, e: &ErrorBounds) -> [f64; 7] {
    let y_lin = up(tr.lin_rate + e.kp_e_lin);
    let y_ang = up(tr.ang_rate + e.kp_e_ang);
    let mut out = [0.0; 7];
    for i in 0..6 {
        let v_r = if i < 3 {
            y_lin
        } else {
            up(set.row_bounds[i - 3] * y_ang)
        };
        out[i] = up(v_r + e.s[i]);
    }
    out[6] = up(tr.pitch + e.e_theta);
    out
}

/// [`state_bounds`] from a comparison step's enclosure of `|z| = (|e|, |v − v_r|)` and the
/// trajectory enclosed over the same step.
pub(super) fn enclosure_state_bounds(
    set: &Setting<'_>,
    traj: &TrajectoryEnclosure,
    step: &super::comparison::Step,
) -> [f64; 7] {
    let b = &step.enclosure;
    let kp = set.gains.kp;
    let tr = TrajectoryBounds::of(&traj.over(step.t0, step.t1));
    let kp_norm =
        |r: std::ops::Range<usize>| up(r.map(|i| (kp[i] * b[i]).powi(2)).sum::<f64>().sqrt());
    let e = ErrorBounds {
        kp_e_lin: kp_norm(0..3),
        kp_e_ang: kp_norm(3..6),
        s: std::array::from_fn(|i| b[6 + i]),
        e_theta: b[4],
    };
    state_bounds(set, &tr, &e)
}

/// Per-quantity worst `(bound, time)`, folded over time.
pub(super) type Worst = [(f64, f64); 7];

pub(super) fn fold_worst(worst: &mut Worst, b: &[f64; 7], t: f64) {
    for (w, &x) in worst.iter_mut().zip(b) {
        if x > w.0 || x.is_nan() {
            *w = (x, t);
        }
    }
}

/// The metric-ball argument: `d(t) ≤ d(0)e^{−λt}` and `|z_i| ≤ d(t)·√((G⁻¹)_ii)`, on steps
/// of `h`: on each, `d` at its start (it decreases) and the trajectory enclosed over it.
fn ball_bounds(
    s: &Scenario,
    set: &Setting<'_>,
    traj: &TrajectoryEnclosure,
    d0: f64,
    roots: &[f64],
    rate: f64,
    h: f64,
) -> Worst {
    let steps = (s.duration() / h).ceil() as usize;
    let kp_lin = set.gains.kp[..3].iter().copied().fold(0.0, f64::max);
    let kp_ang = set.gains.kp[3..].iter().copied().fold(0.0, f64::max);
    let max_root = |r: &[f64]| r.iter().copied().fold(0.0, f64::max);
    let mut worst = [(0.0f64, 0.0f64); 7];
    for k in 0..steps.max(1) {
        let t0 = (k as f64 * h).min(s.duration());
        let t1 = ((k + 1) as f64 * h).min(s.duration());
        let tr = TrajectoryBounds::of(&traj.over(t0, t1));
        let d = up(d0 * (-rate * t0).exp());
        let e = ErrorBounds {
            kp_e_lin: up(kp_lin * d * max_root(&roots[..3])),
            kp_e_ang: up(kp_ang * d * max_root(&roots[3..6])),
            s: std::array::from_fn(|i| up(d * roots[6 + i])),
            e_theta: up(d * roots[4]),
        };
        fold_worst(&mut worst, &state_bounds(set, &tr, &e), t0);
    }
    worst
}

/// The comparison system of `G ż = J1(x) z` (diagonal `G`) with `J1`'s entries enclosed
/// over the box `|v_i| ≤ bv_i`, `|θ| ≤ θ_b` (φ, ψ anything) by the generated interval
/// kernel; `Err` says why there is none.
pub(super) fn comparison_on_box(
    set: &Setting<'_>,
    g_inv: &[Interval],
    params: &[Interval],
    bv: &[f64; 6],
    theta_b: f64,
) -> Result<Result<Comparison, String>, VerifyError> {
    let eta2 = [
        Interval::ENTIRE,
        Interval::symmetric(theta_b),
        Interval::ENTIRE,
    ];
    let nu: Vec<Interval> = bv.iter().map(|&b| Interval::symmetric(b)).collect();
    comparison_of(set, g_inv, params, &eta2, &nu)
}

/// The comparison system of `G ż = J1(x) z` with `J1`'s entries enclosed over the attitudes
/// `eta2`, the velocities `nu` and the parameters `params` (boxes), `G⁻¹` enclosed by
/// `g_inv`; `Err` says why there is none.
pub(super) fn comparison_of(
    set: &Setting<'_>,
    g_inv: &[Interval],
    params: &[Interval],
    eta2: &[Interval],
    nu: &[Interval],
) -> Result<Result<Comparison, String>, VerifyError> {
    let pts = |x: &[f64]| x.iter().map(|&v| Interval::point(v)).collect::<Vec<_>>();
    let entries = set.model.eval_kernel_interval(
        kernel_api::KernelId::VirtualJacobianIdeal,
        &[
            ("eta2", eta2),
            ("nu", nu),
            ("kp", &pts(&set.gains.kp)),
            ("kd", &pts(&set.gains.kd)),
            ("params", params),
        ],
    )?;
    let n = 12;
    let mut c = Comparison {
        diag: vec![0.0; n],
        off: vec![vec![0.0; n]; n],
    };
    for i in 0..n {
        for j in 0..n {
            // F = Metric⁻¹ J1, entry by entry in interval arithmetic
            let f = (0..n)
                .filter(|&k| g_inv[i * n + k] != Interval::point(0.0))
                .fold(Interval::point(0.0), |acc, k| {
                    acc + g_inv[i * n + k] * entries[k * n + j]
                });
            let (value, finite) = if i == j {
                (f.hi, f.hi.is_finite())
            } else {
                (f.magnitude(), f.is_bounded())
            };
            if !finite {
                return Ok(Err(format!(
                    "entry ({i}, {j}) of Metric⁻¹·J1 is not bounded on the box (interval {:?})",
                    [f.lo, f.hi]
                )));
            }
            if i == j {
                c.diag[i] = value;
            } else {
                c.off[i][j] = value;
            }
        }
    }
    Ok(Ok(c))
}

/// A rigorous enclosure of `G⁻¹` (row-major intervals) for a point matrix `G`; see
/// [`interval_inverse`].
fn inverse_enclosure(g: &DMatrix<f64>) -> Option<Vec<Interval>> {
    let n = g.nrows();
    let entries: Vec<Interval> = (0..n * n)
        .map(|k| Interval::point(g[(k / n, k % n)]))
        .collect();
    interval_inverse(&entries, n)
}

/// A rigorous enclosure of `G⁻¹` for every `G` in the interval matrix `g` (row-major,
/// n×n): exact zeros and outward-rounded reciprocals where every off-diagonal entry is
/// exactly zero; otherwise `X ± δ` around the floating-point inverse `X` of the midpoint,
/// with `R = I − G X` enclosed in interval arithmetic (over the whole box), `ρ = ‖R‖∞ < 1`
/// and `|G⁻¹ − X|_ij = |(X R (I − R)⁻¹)_ij| ≤ ‖row_i X‖₁ · ρ / (1 − ρ)`. `None` if `ρ ≥ 1`
/// or an entry is unbounded.
pub(super) fn interval_inverse(g: &[Interval], n: usize) -> Option<Vec<Interval>> {
    let zero = Interval::point(0.0);
    let diagonal = (0..n * n).all(|k| k / n == k % n || g[k] == zero);
    if g.iter().any(|x| !x.is_bounded()) {
        return None;
    }
    if diagonal {
        return (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                if i != j {
                    Some(zero)
                } else if g[k].lo > 0.0 || g[k].hi < 0.0 {
                    Some(Interval::point(1.0) / g[k])
                } else {
                    None
                }
            })
            .collect();
    }
    let mid = DMatrix::from_fn(n, n, |i, j| 0.5 * g[i * n + j].lo + 0.5 * g[i * n + j].hi);
    let x = mid.try_inverse()?;
    let rho = up((0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let gx = (0..n).fold(zero, |acc, k| {
                        acc + g[i * n + k] * Interval::point(x[(k, j)])
                    });
                    (Interval::point(if i == j { 1.0 } else { 0.0 }) - gx).magnitude()
                })
                .sum::<f64>()
        })
        .fold(0.0, f64::max));
    if rho >= 1.0 || !rho.is_finite() {
        return None;
    }
    let factor = up(rho / (1.0 - rho).next_down());
    Some(
        (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                let row: f64 = up((0..n).map(|m| x[(i, m)].abs()).sum());
                Interval::point(x[(i, j)]) + Interval::symmetric(up(row * factor))
            })
            .collect(),
    )
}

/// Worst bounds of the comparison argument on one box, and the steps it took.
fn comparison_bounds(
    s: &Scenario,
    set: &Setting<'_>,
    traj: &TrajectoryEnclosure,
    c: &Comparison,
    st: &Start,
    roots: &[f64],
    rate: f64,
    h_max: f64,
) -> (Worst, usize) {
    let w0: Vec<f64> = st.error.iter().map(|e| up(e.abs())).collect();
    let d0 = st.distance;
    let caps = |t: f64| -> Vec<f64> {
        let d = up(d0 * (-rate * t).exp());
        roots.iter().map(|r| up(d * r)).collect()
    };
    // resolve the fastest mode at the start, then grow the step to the trajectory grid
    let fastest = c.diag.iter().map(|a| a.abs()).fold(1e-9, f64::max);
    let h0 = (0.02 / fastest).min(h_max);
    let mut worst = [(0.0f64, 0.0f64); 7];
    let mut steps = 0;
    c.integrate(
        &w0,
        s.duration(),
        caps,
        |k| (h0 * 1.05f64.powi(k as i32)).min(h_max),
        |step| {
            fold_worst(
                &mut worst,
                &enclosure_state_bounds(set, traj, step),
                step.t0,
            );
            steps += 1;
        },
    );
    (worst, steps)
}

/// The comparison argument, on boxes inside the region until one closes: a box
/// `|v| ≤ bv`, `|θ| ≤ θ_b` inside the region is invariant when every bound computed on it
/// stays strictly inside it (the bootstrap), and the rate λ used for the caps holds there.
fn comparison_proof(
    s: &Scenario,
    set: &Setting<'_>,
    traj: &TrajectoryEnclosure,
    metric: &DMatrix<f64>,
    widen: f64,
    st: &Start,
    roots: &[f64],
    rate: f64,
    h_max: f64,
) -> Result<(ComparisonOutcome, Worst), VerifyError> {
    let n = metric.nrows();
    let mut outcome = ComparisonOutcome {
        proved: false,
        velocity_box: set.vm,
        theta_box: set.theta_max,
        rounds: 0,
        steps: 0,
        reason: String::new(),
    };
    let g_inv = match (n == 12).then(|| inverse_enclosure(metric)).flatten() {
        // widened to enclose the exact metric's inverse too
        Some(g) => g
            .into_iter()
            .map(|x| x + Interval::symmetric(widen))
            .collect::<Vec<_>>(),
        None => {
            outcome.reason = "the comparison argument needs the ideal controller's 12×12 metric with an enclosable inverse".into();
            return Ok((outcome, [(f64::INFINITY, 0.0); 7]));
        }
    };
    let (mut bv, mut theta_b) = (set.vm, set.theta_max);
    let mut worst = [(f64::INFINITY, 0.0); 7];
    for round in 1..=8 {
        outcome.rounds = round;
        outcome.velocity_box = bv;
        outcome.theta_box = theta_b;
        let params: Vec<Interval> = set.params.iter().map(|&x| Interval::point(x)).collect();
        let c = match comparison_on_box(set, &g_inv, &params, &bv, theta_b)? {
            Ok(c) => c,
            Err(why) => {
                outcome.reason = why;
                return Ok((outcome, worst));
            }
        };
        let (w, steps) = comparison_bounds(s, set, traj, &c, st, roots, rate, h_max);
        worst = w;
        outcome.steps = steps;
        let inside = (0..6).all(|i| w[i].0 < bv[i]) && w[6].0 < theta_b;
        if inside {
            outcome.proved = true;
            return Ok((outcome, worst));
        }
        // the next box: around the bounds just found, never outside the region
        let next: [f64; 6] = std::array::from_fn(|i| (1.05 * w[i].0).min(set.vm[i]));
        let next_theta = (1.05 * w[6].0).min(set.theta_max);
        let same = next.iter().zip(&bv).all(|(a, b)| (a - b).abs() <= 1e-3 * b)
            && (next_theta - theta_b).abs() <= 1e-3 * theta_b;
        if same {
            break;
        }
        (bv, theta_b) = (next, next_theta);
    }
    let violated: Vec<String> = (0..7)
        .filter(|&i| w_exceeds(&worst, i, &bv, theta_b))
        .map(|i| format!("{} ≤ {:.4}", quantity_name(i), worst[i].0))
        .collect();
    outcome.reason = format!(
        "no box closed after {} rounds (on the last, {} reached the box)",
        outcome.rounds,
        violated.join(", ")
    );
    Ok((outcome, worst))
}

fn w_exceeds(w: &Worst, i: usize, bv: &[f64; 6], theta_b: f64) -> bool {
    w[i].0 >= if i < 6 { bv[i] } else { theta_b }
}

pub(super) fn quantity_name(i: usize) -> String {
    if i < 6 {
        format!("|{}|", NAMES[i])
    } else {
        "|θ|".to_string()
    }
}

/// Prove (or fail to prove) that the run of `s` stays in the box. `rate` must be proved on
/// the region (0 otherwise); `theta_err`: `θ̂(0) − Θ` for λ2 (empty for λ1). The metric
/// ball is tried first; when it does not close, the comparison system (ideal controller).
pub fn prove(
    s: &Scenario,
    set: Setting<'_>,
    metric: &DMatrix<f64>,
    rate: f64,
    theta_err: &[f64],
) -> Result<Invariance, VerifyError> {
    let traj = TrajectoryEnclosure::from_spec(s.trajectory(), s.source())?;
    let st = start(s, &set, &traj, metric, theta_err)?;
    // distances and components in the exact metric the rate is proved in
    let (d_factor, root_factor, widen) = metric_slack(metric, set.metric_radius)?;
    let st = Start {
        distance: if d_factor == 1.0 {
            st.distance
        } else {
            up(st.distance * d_factor)
        },
        error: st.error,
    };
    let d0 = st.distance;
    let roots: Vec<f64> = inverse_diagonal_roots(metric)?
        .into_iter()
        .map(|r| {
            if root_factor == 1.0 {
                r
            } else {
                up(r * root_factor)
            }
        })
        .collect();
    let h = s.output_interval().clamp(1e-4, 0.01);
    let ball = ball_bounds(s, &set, &traj, d0, &roots, rate, h);
    let limit = |i: usize| if i < 6 { set.vm[i] } else { set.theta_max };
    let ball_closes = (0..7).all(|i| ball[i].0 < limit(i));
    let usable = rate > 0.0 && d0.is_finite();
    let mut comparison = None;
    let mut worst = ball;
    let mut argument = format!(
        "metric ball: d(t) ≤ d(0)·e^(−λt) with d(0) = {d0:.6e}, each error component |z_i| ≤ d(t)·√((Metric⁻¹)_ii), and v_r = J⁻¹(η̇_d − K_p e) bounded row by row"
    );
    if usable && !ball_closes && theta_err.is_empty() {
        let (outcome, w) = comparison_proof(s, &set, &traj, metric, widen, &st, &roots, rate, h)?;
        if outcome.proved {
            worst = w;
            argument = format!(
                "comparison system: |z(t)| bounded componentwise by the Metzler system of Metric·ż = J1(x)·z, whose entries the generated interval kernel encloses on the box |v_i| ≤ {:?}, |θ| ≤ {:.4} (φ, ψ anything), integrated rigorously ({} steps, rounded upwards) and capped by the metric ball d(t) ≤ d(0)·e^(−λt); the box is invariant because every bound stays strictly inside it, and it lies inside the region where λ is certified",
                outcome.velocity_box.map(|b| (b * 1e4).ceil() / 1e4),
                outcome.theta_box,
                outcome.steps
            );
        }
        comparison = Some(outcome);
    }
    let mut bounds = Vec::new();
    for (i, &(b, t)) in worst.iter().enumerate() {
        bounds.push(InvarianceBound {
            quantity: quantity_name(i),
            bound: b,
            limit: limit(i),
            margin: limit(i) - b,
            at_time: t,
        });
    }
    let violated: Vec<&InvarianceBound> = bounds.iter().filter(|b| b.margin <= 0.0).collect();
    let covered = usable && violated.is_empty();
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
        initial_distance: Some(d0),
        rate,
        horizon: s.duration(),
        bounds,
        assumptions: vec![set.rotation_check.clone()],
        needed_region,
        argument,
        comparison,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_metric_slack_bounds_distances_in_every_nearby_metric() {
        assert_eq!(
            metric_slack(&DMatrix::identity(2, 2), 0.0).unwrap(),
            (1.0, 1.0, 0.0)
        );
        // G = diag(1, 4), exact metric G + 0.1·I (radius 0.1, ρ = 0.1)
        let g = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 4.0]));
        let (d, r, w) = metric_slack(&g, 0.1).unwrap();
        let ge = &g + DMatrix::identity(2, 2) * 0.1;
        let x = nalgebra::DVector::from_vec(vec![0.7, -0.3]);
        let dist = |m: &DMatrix<f64>| (x.transpose() * m * &x)[(0, 0)].sqrt();
        assert!(dist(&ge) <= d * dist(&g), "{d}");
        let gi = g.clone().try_inverse().unwrap();
        let gei = ge.try_inverse().unwrap();
        for i in 0..2 {
            assert!(gei[(i, i)].sqrt() <= r * gi[(i, i)].sqrt());
            for j in 0..2 {
                assert!((gei[(i, j)] - gi[(i, j)]).abs() <= w);
            }
        }
        // a radius comparable to λ_min: refused
        assert!(metric_slack(&g, 0.6).is_err());
    }

    #[test]
    fn the_inverse_enclosure_contains_the_exact_inverse_and_is_tight() {
        // [[2, 1], [1, 1]]⁻¹ = [[1, −1], [−1, 2]] exactly
        let g = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 1.0]);
        let inv = inverse_enclosure(&g).unwrap();
        for (iv, exact) in inv.iter().zip([1.0, -1.0, -1.0, 2.0]) {
            assert!(
                iv.contains(exact) && iv.hi - iv.lo < 1e-13,
                "{iv:?} ∌ {exact}"
            );
        }
        // a diagonal metric: exact zeros, reciprocals rounded outwards
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 3.0]));
        let inv = inverse_enclosure(&d).unwrap();
        assert_eq!(inv[1], Interval::point(0.0));
        assert!(inv[3].lo < 1.0 / 3.0 && inv[3].hi > 1.0 / 3.0);
        // singular: no enclosure
        assert!(inverse_enclosure(&DMatrix::from_element(2, 2, 1.0)).is_none());
    }
}
