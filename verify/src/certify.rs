//! Contraction certificates for λ1 (ideal controller, eqs 32-36) and λ2 (adaptive
//! controller, eqs 46-50). Rates are *found* with Clarabel and exact eigenvalues, and
//! *proved* only by the verified positive-definiteness test of [`crate::verified`]: on
//! samples, or on the whole velocity box when the generator's structural facts
//! (`<model>::FACTS`, emitted at build time) make the vertex argument exact. Also: the
//! metric search with every solver status kept, λ2 as a function of λ_z, a proof (or
//! not) that the run stays in the certified region, and the provenance of every input.

use generated::vehicle::ControlGains;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sim::{ControllerKind, RunOutput, Scenario};

use crate::VerifyError;
use crate::sdp::{self, Feasibility};
use crate::verified::{self, ProvedRate};

mod adaptive;
mod comparison;
mod context;
mod ideal;
mod invariance;
mod observed;
mod provenance;
mod region;
mod render;
mod request;
mod scope;
mod tube;

use adaptive::certify_adaptive;
pub(crate) use context::enclosure_radius;
use context::{Context, mat, record_call};
use ideal::certify_ideal;
pub use observed::observed_distance;
use observed::observed_rate;
use provenance::provenance;
pub use provenance::{ProofNote, Provenance, SolverCall};
use region::{
    abs_velocity_vertices, attitude_grid, sampled_certificate, scope_of, set_block_rates,
    velocity_samples, velocity_vertices,
};
pub use region::{region_certificate, virtual_metric};
pub use request::{Tubes, certify_plan, certify_with_tubes};

pub use invariance::{ComparisonOutcome, Invariance, InvarianceBound};
pub use scope::{check_consistency, integration_floor, integration_slack, unmodelled};
pub use tube::{
    DisturbanceBound, NOISE_PROBABILITY, NoiseBound, ObservedTube, ParameterBox, ParameterRange,
    PeriodTried, RobustTube, SampledData, SweepAgainstTube, TubeClaim, gaussian_tail_bound,
    robust_tube, robust_tube_scaled, sampled_data, sampled_data_tube,
};

/// Seed of every sampler here.
pub const SEED: u64 = 0;
/// Version of the `certificate.json` layout.
pub const SCHEMA_VERSION: u32 = 3;
/// Upper bound `c` of the metric search `I ⪯ P ⪯ c·I`: part of every claim it makes.
pub const METRIC_CAP: f64 = 1e6;

/// The sampled certificate.
#[derive(Clone, Debug, Serialize)]
pub struct SampledCertificate {
    /// Samples in all (vertices of the velocity box, `v = 0`, random states).
    pub samples: usize,
    /// Of which box vertices (every sign pattern).
    pub vertices: usize,
    /// Clarabel's answer.
    pub solver: sdp::SdpRate,
    /// Exact optimum over the samples (Cholesky + smallest eigenvalue per sample).
    pub exact: f64,
    /// Sample index where the exact optimum is attained.
    pub binding_sample: usize,
    /// The state of the binding sample: `v` (and `λ_min(Z)` for λ2).
    pub binding_state: Vec<f64>,
    /// The verified proof on the samples, if one succeeded.
    pub proof: Option<ProvedRate>,
    /// The rate proved at the samples (`−∞` when nothing was proved): sampled, never a
    /// claim about the region (`proved_at_samples` in `certificate.json`).
    #[serde(rename = "proved_at_samples")]
    pub certified: f64,
    /// `solver − certified`: how far the interior-point answer sat above the proved value.
    pub solver_margin: f64,
}

/// The region certificate.
#[derive(Clone, Debug, Serialize)]
pub struct RegionCertificate {
    /// Whether the vertex argument is exact for this kernel (from the generator's facts).
    pub applicable: bool,
    /// Why (or why not).
    pub reason: String,
    /// Assumptions the region claim rests on (empty: none).
    pub assumptions: Vec<String>,
    /// Rate proved at every vertex, hence on the region (when applicable).
    pub certified: Option<f64>,
    /// The verified proof at the vertices.
    pub proof: Option<ProvedRate>,
    /// Exact optimum over the vertices (found, not proved).
    pub exact: f64,
    /// Vertices checked.
    pub vertices: usize,
    /// The vertex `(|v_1|, …, |v_6|)` where the exact optimum is attained.
    pub binding_vertex: [f64; 6],
    /// Per block of the symmetric part: `(block, rate)`.
    pub block_rates: Vec<(String, f64)>,
    /// The block that limits the rate.
    pub limiting_block: String,
    /// `[largest ‖S_exact − S‖₂ over the vertices, ‖Metric_exact − Metric‖₂]`: the kernels'
    /// own rounding, enclosed by the generated interval kernels and added to the verified
    /// shift (`None`: not enclosed; then it is an assumption).
    pub kernel_rounding: Option<[f64; 2]>,
    /// Which gain would raise it.
    pub raise_with: String,
}

/// The metric search.
#[derive(Clone, Debug, Serialize)]
pub struct MetricSearch {
    /// Largest λ whose metric (found by Clarabel) was proved by the verified test on the
    /// samples: sampled (`proved_on_samples` in `certificate.json`).
    #[serde(rename = "proved_on_samples")]
    pub certified: f64,
    /// Smallest λ for which the solver said "infeasible" (upper end of the bracket), if any.
    pub infeasible: Option<f64>,
    /// Whether that infeasibility was proved from the dual certificate.
    pub infeasible_verified: bool,
    /// The metric class searched: the claim is about these metrics only.
    pub metric_bounds: String,
    /// Samples used.
    pub samples: usize,
    /// Every feasibility problem, with its status.
    pub calls: Vec<SolverCall>,
    /// Rate of the paper's metric on the same samples (exact eigenvalues, found).
    pub paper_metric_rate: f64,
}

/// A direction in which the adaptive virtual system does not move at all, for every
/// state: then no constant metric can certify λ2 > 0.
#[derive(Clone, Debug, Serialize)]
pub struct NullDirection {
    /// Samples of `J2` (with memories `Z` built from the plant regressor) that were stacked.
    pub samples: usize,
    /// Smallest singular value of the stacked `J2` relative to the largest.
    pub relative_singular_value: f64,
    /// Rank tolerance used, relative to `σ_max` (`max(rows, cols)·ε`).
    pub relative_tolerance: f64,
    /// Components `(state, weight)` of the unit null vector with |weight| ≥ 0.05.
    pub direction: Vec<(String, f64)>,
}

/// Rate observed in the simulation.
#[derive(Clone, Debug, Serialize)]
pub struct ObservedRate {
    /// Window `[t1, t2]`.
    pub window: [f64; 2],
    /// `−ln(d(t2)/d(t1)) / (t2 − t1)` of the metric distance.
    pub endpoint_rate: f64,
    /// Least-squares slope of `ln d` over the window.
    pub fitted_rate: f64,
    /// Intercept of that least-squares line: `ln d(t) ≈ fitted_log_intercept − fitted_rate·t`
    /// on the window.
    pub fitted_log_intercept: f64,
    /// Largest `|v_i| / v_max,i` along the run (observed).
    pub max_velocity_fraction: f64,
    /// Largest `|θ| / θ_max` along the run (observed).
    pub max_pitch_fraction: f64,
    /// `(peak, time)` of `|u|, |v|, |w|, |p|, |q|, |r|, |θ|` along the run (observed).
    pub peaks: Vec<(f64, f64)>,
}

/// How λ_z was decided.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LambdaZ {
    /// `λ_min(Z)` after the settling time, as the run measured it.
    pub measured: f64,
    /// `‖Z‖₂` at the end of the run.
    pub z_norm: f64,
    /// The band `n·ε·‖Z‖₂` inside which an eigenvalue counts as zero.
    pub zero_band: f64,
    /// The value used: 0 inside the band or when a structural null direction exists.
    pub used: f64,
    /// Why.
    pub reason: String,
}

/// A complete certificate for one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct Certificate {
    /// Where everything came from.
    pub provenance: Provenance,
    /// Scenario name.
    pub scenario: String,
    /// `"lambda1"` or `"lambda2"`.
    pub rate: String,
    /// Controller.
    pub controller: ControllerKind,
    /// Metric of the virtual system.
    pub metric: String,
    /// Velocity box.
    pub velocity_max: [f64; 6],
    /// Pitch bound.
    pub theta_max: f64,
    /// For λ2: how λ_z was decided.
    pub lambda_z: Option<LambdaZ>,
    /// Every solver call and its status.
    pub solver_calls: Vec<SolverCall>,
    /// The paper's analytic bound.
    pub paper_bound: f64,
    /// Formula of the paper's bound.
    pub paper_formula: String,
    /// Sampled SDP.
    pub sampled: SampledCertificate,
    /// Region certificate.
    pub region: RegionCertificate,
    /// Metric search (λ1 only).
    pub metric_search: Option<MetricSearch>,
    /// For λ2: a state-independent null direction of `J2`, if there is one.
    pub null_direction: Option<NullDirection>,
    /// λ2 proved on the region for a range of λ_z (adaptive only): `(λ_z, λ2)`.
    pub lambda2_vs_lambda_z: Vec<(f64, f64)>,
    /// Observed rate in simulation.
    pub observed: Option<ObservedRate>,
    /// Whether the certificate covers the run: a proof that the state stays in the region.
    pub invariance: Invariance,
    /// Verdict in words.
    pub verdict: String,
    /// Where the headline number holds: "on the region", "on N samples", "on the region, assuming …".
    pub scope: String,
    /// Assumptions the proof needs that the paper does not state.
    pub hidden_assumptions: Vec<String>,
    /// "How this was checked": one line per certified number.
    pub proofs: Vec<ProofNote>,
    /// The headline number: the rate proved on the region (with the assumptions in
    /// `scope`, if any); 0 when none is proved. A rate proved only on samples is never it.
    pub certified_rate: f64,
    /// What this run configures beyond the nominal continuous-time loop the proofs are
    /// about (design mismatch, sensor noise, thrust allocation with limits); empty: none.
    pub unmodelled: Vec<String>,
    /// From when the certified rate bounds this run's metric distance (while it is in the
    /// region): 0 when it is proved for this run, the start of the window where λ_z was
    /// measured when it rests on that measurement, `None` when it is not about this run.
    pub rate_holds_from: Option<f64>,
    /// Whether the certificate proves the run as configured: a positive rate on the region
    /// without assumptions, nothing unmodelled, and the run covered (`auv certify` exits 0
    /// only then).
    pub proves_this_run: bool,
    /// Why not, one reason a line (empty when it does).
    pub not_proved_because: Vec<String>,
    /// The robust tube for a parameter box, when one was asked for ([`robust_tube`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_tube: Option<RobustTube>,
    /// The sampled-data tube at a controller period, when one was asked for
    /// ([`sampled_data`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sampled_data: Option<SampledData>,
}

impl Certificate {
    /// Whether the run as configured is proved: by the certificate itself, or — for a run
    /// whose only deviations from the nominal loop are a design mismatch, sensor noise and
    /// thrust allocation with limits — by a robust tube that is proved, whose box contains
    /// the run's plant, and that bounds the noise (this run's own noise samples checked
    /// against its bound) and the allocation's force.
    pub fn run_is_proved(&self) -> bool {
        self.proves_this_run
            || self.robust_tube.as_ref().is_some_and(|t| {
                let noise_bounded = t.disturbance.sensor_noise.is_some();
                let allocation_bounded = t.disturbance.saturation_force.is_some();
                t.status == "proved"
                    && t.covers_this_run
                    && self.unmodelled.iter().all(|u| {
                        u.starts_with("design mismatch")
                            || (noise_bounded && u.starts_with("sensor noise"))
                            || (allocation_bounded
                                && u.starts_with("thrust allocation")
                                && !u.contains("lags"))
                    })
            })
    }
}

/// λ_z as used by the certificate: 0 inside `n·ε·‖Z‖₂`, and 0 whenever the generator found a
/// structural null direction of the regressor (then no trajectory excites it).
pub fn decide_lambda_z(
    measured: f64,
    z_norm: f64,
    n_theta: usize,
    structural_null: Option<&str>,
) -> LambdaZ {
    let zero_band = n_theta as f64 * f64::EPSILON * z_norm.abs();
    let (used, reason) = if let Some(pair) = structural_null {
        (
            0.0,
            format!(
                "the regressor columns of {pair} are proportional for every state (generator), so Z is singular for every trajectory and λ_z = 0 with the full parameterisation"
            ),
        )
    } else if measured.is_nan() {
        (0.0, "no run: λ_z = 0 assumed".into())
    } else {
        let v = verified::eigenvalue_or_zero(measured, n_theta, z_norm).max(0.0);
        (
            v,
            if v == 0.0 {
                format!(
                    "measured λ_min(Z) = {measured:.3e} lies within n·ε·‖Z‖₂ = {zero_band:.3e} of zero (or below it): λ_z = 0"
                )
            } else {
                "measured λ_min(Z) after the settling time".into()
            },
        )
    };
    LambdaZ {
        measured,
        z_norm,
        zero_band,
        used,
        reason,
    }
}

/// The structural null pair of a model named for people, if the generator found one.
pub fn structural_null_pair(model: &sim::model::Model) -> Option<String> {
    let l = model.layout();
    l.facts.proportional_columns.first().map(|&(j, k, c)| {
        format!(
            "`{}` and `{}` (ratio {c})",
            l.theta_names[j], l.theta_names[k]
        )
    })
}

/// Certify the scenario's contraction rate (λ1 for the ideal controller, λ2 for the
/// adaptive one). `run` (the scenario's simulation) supplies `λ_z` and the observed rate.
pub fn certify(s: &Scenario, run: Option<&RunOutput>) -> Result<Certificate, VerifyError> {
    let model = s.model().clone();
    let facts = model.layout().facts.clone();
    let theta = s.theta_true();
    let inertia = model.inertia(&theta)?;
    let layout = model.layout().clone();
    let mut ctx = Context {
        nt: layout.n_theta(),
        model,
        facts,
        theta,
        gains: ControlGains { kp: s.kp(), kd: s.kd() },
        vm: layout.velocity_max,
        theta_max: layout.theta_max,
        inertia,
        hidden: vec![
            "the rate holds only on the region where the metric and the bounds were checked (abs(v_i) ≤ v_max,i, abs(θ) ≤ θ_max); the paper states it globally, but T(η₂) and J⁻¹ are singular at θ = ±π/2 (Assumption 3.1), so no global certificate exists".to_string(),
            "M is constant (Assumption 3.3), so the metric has no time derivative".to_string(),
        ],
        calls: Vec::new(),
        proofs: Vec::new(),
        rotation: (false, String::new()),
    };
    ctx.rotation = scope::rotation_check(&ctx.model)?;
    match s.controller() {
        ControllerKind::Ideal => certify_ideal(s, run, &mut ctx),
        ControllerKind::Adaptive => certify_adaptive(s, run, &mut ctx),
    }
}

/// The rate-specific parts of a certificate, before the common conclusion.
struct RateParts {
    rate: &'static str,
    metric_name: &'static str,
    metric: DMatrix<f64>,
    lambda_z: Option<LambdaZ>,
    paper_bound: f64,
    paper_formula: &'static str,
    sampled: SampledCertificate,
    region: RegionCertificate,
    metric_search: Option<MetricSearch>,
    null_direction: Option<NullDirection>,
    lambda2_vs_lambda_z: Vec<(f64, f64)>,
    /// `θ̂(0) − Θ` (λ2 only): part of the initial metric distance.
    theta_err: Vec<f64>,
}

/// What every certificate concludes from its parts: the headline rate and where it holds,
/// how it was proved, the observed rate, whether the run is covered, whether the whole
/// run is proved, and the check that the simulation contradicts nothing called proved;
/// `verdict` words the rate and its scope.
fn assemble(
    ctx: &mut Context,
    s: &Scenario,
    run: Option<&RunOutput>,
    p: RateParts,
    verdict: impl FnOnce(f64, &str) -> String,
) -> Result<Certificate, VerifyError> {
    let certified_rate = p.region.certified.unwrap_or(0.0).max(0.0);
    let unmodelled = scope::unmodelled(s);
    let mut scope = scope_of(&p.region, &p.sampled);
    if certified_rate > 0.0 && !unmodelled.is_empty() {
        scope.push_str(", for the nominal continuous-time loop only (not this run)");
    }
    add_rate_proofs(ctx, &p.sampled, &p.region, &p.metric);
    let invariance = coverage(ctx, s, &p, &unmodelled)?;
    let rate_holds_from = rate_holds_from(&p, certified_rate, &unmodelled, s);
    let observed = run.map(|r| observed_rate(r, s, &ctx.vm, ctx.theta_max));
    let not_proved_because =
        run_blockers(&p.region, &scope, certified_rate, &unmodelled, &invariance);
    let c = Certificate {
        provenance: provenance(s),
        scenario: s.name().to_string(),
        rate: p.rate.into(),
        controller: s.controller(),
        metric: p.metric_name.into(),
        velocity_max: ctx.vm,
        theta_max: ctx.theta_max,
        lambda_z: p.lambda_z,
        solver_calls: std::mem::take(&mut ctx.calls),
        paper_bound: p.paper_bound,
        paper_formula: p.paper_formula.into(),
        sampled: p.sampled,
        region: p.region,
        metric_search: p.metric_search,
        null_direction: p.null_direction,
        lambda2_vs_lambda_z: p.lambda2_vs_lambda_z,
        observed,
        invariance,
        verdict: verdict(certified_rate, &scope),
        scope,
        hidden_assumptions: std::mem::take(&mut ctx.hidden),
        proofs: std::mem::take(&mut ctx.proofs),
        certified_rate,
        unmodelled,
        rate_holds_from,
        proves_this_run: not_proved_because.is_empty(),
        not_proved_because,
        robust_tube: None,
        sampled_data: None,
    };
    if let Some(r) = run {
        let t = r.convergence.iter().map(|c| c[0]);
        let distance: Vec<(f64, f64)> = t.zip(observed_distance(r, s)).collect();
        check_consistency(
            &c,
            &distance,
            scope::integration_slack(s),
            scope::integration_floor(s, r),
        )?;
    }
    Ok(c)
}

/// Whether the run is covered: the invariance proof when its rate is proved on the region
/// without assumptions for this very loop, else "not proved" with the reason.
fn coverage(
    ctx: &mut Context,
    s: &Scenario,
    p: &RateParts,
    unmodelled: &[String],
) -> Result<Invariance, VerifyError> {
    let horizon = s.duration();
    if !unmodelled.is_empty() {
        return Ok(Invariance::not_applied(
            format!(
                "not proved: the argument assumes the nominal continuous-time loop; this run has {}",
                unmodelled.join("; ")
            ),
            horizon,
        ));
    }
    if !ctx.rotation.0 {
        return Ok(Invariance::not_applied(
            format!(
                "not proved: the argument needs RᵀR = I, and {}",
                ctx.rotation.1
            ),
            horizon,
        ));
    }
    let region_rate = p.region.certified.unwrap_or(0.0).max(0.0);
    if region_rate > 0.0 && !p.region.assumptions.is_empty() {
        return Ok(Invariance::not_applied(
            format!(
                "not proved: the rate it needs rests on an assumption ({})",
                p.region.assumptions.join("; ")
            ),
            horizon,
        ));
    }
    let invariance = invariance::prove(
        s,
        // an unenclosed metric cannot reach here: its region claim carries an assumption
        invariance_setting(ctx, p.region.kernel_rounding.map_or(0.0, |[_, m]| m)),
        &p.metric,
        region_rate,
        &p.theta_err,
    )?;
    if invariance.covered {
        let tightest = invariance
            .bounds
            .iter()
            .min_by(|a, b| (a.margin / a.limit).total_cmp(&(b.margin / b.limit)))
            .expect("seven bounds");
        ctx.proofs.push(ProofNote {
            quantity: format!(
                "the run stays in the region on [0, {}] s (tightest: {} ≤ {:.4} < {})",
                invariance.horizon, tightest.quantity, tightest.bound, tightest.limit
            ),
            value: tightest.margin,
            how: format!(
                "{}; assuming {}",
                invariance.argument,
                invariance.assumptions.join("; ")
            ),
        });
    }
    Ok(invariance)
}

/// See [`Certificate::rate_holds_from`].
fn rate_holds_from(
    p: &RateParts,
    certified_rate: f64,
    unmodelled: &[String],
    s: &Scenario,
) -> Option<f64> {
    if certified_rate <= 0.0 || !unmodelled.is_empty() {
        return None;
    }
    let measured_only =
        p.lambda_z.as_ref().is_some_and(|l| l.used > 0.0) && p.region.assumptions.len() == 1;
    if p.region.assumptions.is_empty() {
        Some(0.0)
    } else if measured_only {
        Some(s.settle_time())
    } else {
        None
    }
}

/// Why the certificate does not prove the run as configured (empty: it does).
fn run_blockers(
    region: &RegionCertificate,
    scope: &str,
    certified_rate: f64,
    unmodelled: &[String],
    invariance: &Invariance,
) -> Vec<String> {
    let mut why = Vec::new();
    if certified_rate <= 0.0 {
        why.push(scope.to_string());
    } else if !region.assumptions.is_empty() {
        why.push(format!(
            "the rate rests on assumptions: {}",
            region.assumptions.join("; ")
        ));
    }
    for u in unmodelled {
        why.push(format!("this run has {u}, which the proofs do not cover"));
    }
    if !invariance.covered && unmodelled.is_empty() {
        why.push(format!("coverage {}", invariance.status));
    }
    why
}

/// `λ_min(K_p)`, `λ_min(K_D)` and the largest `m_ii`: the terms of the paper's bounds.
fn paper_terms(ctx: &Context) -> (f64, f64, f64) {
    let min = |x: &[f64; 6]| x.iter().copied().fold(f64::INFINITY, f64::min);
    let m_max = (0..6).map(|i| ctx.inertia[i * 7]).fold(0.0, f64::max);
    (min(&ctx.gains.kp), min(&ctx.gains.kd), m_max)
}

fn invariance_setting(ctx: &Context, metric_radius: f64) -> invariance::Setting<'_> {
    invariance::Setting {
        model: &ctx.model,
        gains: &ctx.gains,
        vm: ctx.vm,
        theta_max: ctx.theta_max,
        row_bounds: ctx.facts.euler_rate_inverse_row_bounds,
        params: &ctx.theta,
        rotation_check: ctx.rotation.1.clone(),
        metric_radius,
    }
}

fn add_rate_proofs(
    ctx: &mut Context,
    sampled: &SampledCertificate,
    region: &RegionCertificate,
    metric: &DMatrix<f64>,
) {
    let n = metric.nrows();
    let how = |p: &ProvedRate, what: &str| {
        format!(
            "verified Cholesky of −S − λ·Metric − c·I ({n}×{n}) at {} {what}: every factorisation ran with positive pivots and a shift above the rigorous bound γ_{}·tr/(1−γ) + u·max|a_ii| + the rounding of forming the matrix; smallest proved λ_min(−S − λ·Metric) = {:.3e}; back-off {:.3e} below the value found",
            p.matrices,
            n + 1,
            p.smallest_lower_bound,
            p.back_off
        )
    };
    match &sampled.proof {
        Some(p) => ctx.proofs.push(ProofNote {
            quantity: format!(
                "rate at {} samples (sampled: each LMI proved, nothing between them)",
                sampled.samples
            ),
            value: p.rate,
            how: how(p, "samples"),
        }),
        None => ctx.proofs.push(ProofNote {
            quantity: format!("rate at {} samples (sampled)", sampled.samples),
            value: f64::NAN,
            how: "not proved: the verified test failed at every back-off".into(),
        }),
    }
    if let Some(p) = &region.proof {
        let rounding = match region.kernel_rounding {
            Some([s, m]) => format!(
                "the kernels' own rounding is inside the proof: every vertex matrix is enclosed by the generated interval kernel (outward rounded) within ‖ΔS‖₂ ≤ {s:.3e}, and M by the interval inertia kernel within {m:.3e}; both join the shift"
            ),
            None => "the kernels' own rounding is outside the proof (no interval kernel)".into(),
        };
        ctx.proofs.push(ProofNote {
            quantity: "rate on the region".into(),
            value: p.rate,
            how: format!(
                "{}; {rounding}; {}",
                how(p, "vertices of the abs(v) box"),
                region.reason
            ),
        });
    }
}

impl Certificate {
    /// Whether a positive (exponential) rate was certified on the region; semi-contraction
    /// and a rate proved only on samples are not.
    pub fn any_certified(&self) -> bool {
        self.certified_rate > 0.0
    }

    /// Write `certificate.json` and `certificate.md` atomically.
    pub fn write(&self, dir: &std::path::Path) -> Result<(), VerifyError> {
        let json = sim::finite_json::to_string_pretty(self)
            .map_err(|e| VerifyError::Io(format!("certificate.json: {e}")))?;
        sim::output::write_atomic(&dir.join("certificate.json"), (json + "\n").as_bytes())
            .map_err(|e| VerifyError::Io(e.to_string()))?;
        sim::output::write_atomic(&dir.join("certificate.md"), self.to_markdown().as_bytes())
            .map_err(|e| VerifyError::Io(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_z_round_off_is_zero_and_a_structural_null_forces_zero() {
        let lz = decide_lambda_z(1e-17, 100.0, 22, None);
        assert_eq!(lz.used, 0.0);
        let lz = decide_lambda_z(1e-6, 100.0, 22, None);
        assert_eq!(lz.used, 1e-6);
        let lz = decide_lambda_z(1e-3, 100.0, 22, Some("`a` and `b`"));
        assert_eq!(lz.used, 0.0);
        assert!(lz.reason.contains("proportional"));
    }

    #[test]
    fn samples_include_every_vertex_and_zero() {
        let vm = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let v = velocity_samples(&vm, 3, &mut rng);
        assert_eq!(v.len(), 64 + 1 + 3);
        let mut patterns: Vec<u32> = v[..64]
            .iter()
            .map(|x| (0..6).map(|i| u32::from(x[i] > 0.0) << i).sum())
            .collect();
        patterns.sort();
        patterns.dedup();
        assert_eq!(patterns.len(), 64);
        assert_eq!(v[64], [0.0; 6]);
        let pitches: Vec<f64> = attitude_grid(1.3).iter().map(|e| e[1]).collect();
        assert!(pitches.contains(&1.3) && pitches.contains(&-1.3) && pitches.contains(&0.0));
    }
}
