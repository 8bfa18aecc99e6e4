//! What a certificate's proofs cover of the run as it is configured, and the check that a
//! simulated run never contradicts a bound the certificate calls proved.
//!
//! The rate and coverage proofs are about the *nominal continuous-time loop*: the ideal
//! controller knows the plant's Θ, measures the state exactly, and its force reaches the
//! plant unchanged. [`unmodelled`] names everything a scenario configures beyond that, so a
//! certificate says "not proved" for such a run instead of proving the wrong loop.

use nalgebra::SMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::Scenario;

use super::{Certificate, SEED};
use crate::VerifyError;

/// Everything the scenario configures that the nominal continuous-time loop does not have,
/// in words (empty: the proofs are about this very loop).
pub fn unmodelled(s: &Scenario) -> Vec<String> {
    let mut out = Vec::new();
    let layout = s.model().layout();
    if s.controller() == sim::ControllerKind::Ideal && s.has_design_mismatch() {
        let (truth, design) = (s.theta_true(), s.theta_design());
        let differ: Vec<String> = layout
            .theta_names
            .iter()
            .zip(truth.iter().zip(&design))
            .filter(|(_, (t, d))| t != d)
            .map(|(n, (t, d))| format!("{n} = {d} (plant {t})"))
            .collect();
        if !differ.is_empty() {
            out.push(format!(
                "design mismatch: the controller's [design] Θ differs from the plant's ({})",
                differ.join(", ")
            ));
        }
    }
    if let Some(n) = s.sensor_noise() {
        out.push(format!(
            "sensor noise: the controller runs on measurements sampled at {} Hz and held, with σ_η = {:?}, σ_v = {:?}",
            n.rate, n.eta_std, n.nu_std
        ));
    }
    if let Some(a) = &layout.actuators {
        let lagged = a.time_constants.iter().any(|t| *t > 0.0);
        out.push(format!(
            "thrust allocation onto {} actuators with command limits (× {}){}: saturation is not excluded by a proof",
            a.count,
            s.actuator_limit_scale(),
            if lagged { " and first-order actuator lags" } else { "" }
        ));
    }
    out
}

/// The sampled orthogonality check of `R(η₂)` the coverage argument rests on (its rows of
/// `Rᵀ` are taken to have unit norm): `(passed, what was checked)`, on 500 seeded attitudes
/// with `|θ| ≤ θ_max`, by the model's own `rotation` kernel.
pub fn rotation_check(model: &sim::model::Model) -> Result<(bool, String), VerifyError> {
    let mut r = ChaCha8Rng::seed_from_u64(SEED + 3);
    let theta_max = model.layout().theta_max;
    let mut worst = 0.0f64;
    let samples = 500;
    for _ in 0..samples {
        let e = [
            r.gen_range(-3.1..3.1),
            r.gen_range(-theta_max..=theta_max),
            r.gen_range(-3.1..3.1),
        ];
        let rv = model.eval_kernel(kernel_api::KernelId::Rotation, e[1], &[("eta2", &e)])?;
        let rm = SMatrix::<f64, 3, 3>::from_row_slice(&rv);
        let o = (rm.transpose() * rm - SMatrix::<f64, 3, 3>::identity())
            .abs()
            .max();
        worst = worst.max(if o.is_nan() { f64::INFINITY } else { o });
    }
    let passed = worst < 1e-12;
    Ok((
        passed,
        format!(
            "R(η₂) is orthogonal, so the rows of Rᵀ have unit norm: checked inside certify on {samples} attitudes with abs(θ) ≤ θ_max (max abs(RᵀR − I) = {worst:.3e}{}), sampled, not proved",
            if passed { "" } else { ": FAILS" }
        ),
    ))
}

/// How far a simulated quantity may exceed a proved bound by the integration's own error
/// (relative, and absolute in units of the starting distance): 1e-6, or 1000× the
/// integrator's tolerance (`h⁴` for RK4's fixed step) when that is larger, so a loosely
/// integrated run is not called a bug.
pub fn integration_slack(s: &Scenario) -> f64 {
    (1e3 * integration_tolerance(s)).max(1e-6)
}

/// The integrator's tolerance: `max(rtol, atol)`, or `h⁴` for RK4's fixed step.
fn integration_tolerance(s: &Scenario) -> f64 {
    match s.integrator() {
        sim::integrate::Method::Rosenbrock { rtol, atol, .. }
        | sim::integrate::Method::Radau5 { rtol, atol, .. } => rtol.max(atol),
        sim::integrate::Method::Rk4 { step } => step.powi(4),
    }
}

/// The integration's absolute error floor on the metric distance: `10 · tol` times the
/// metric norm of the run's state scale (`1 + max|η_i|`, `1 + max|v_i|` weighted by
/// `λ_max(M)`, `1 + |Θ_j|` weighted by `1/γ_j`). Below it the simulated distance is the
/// integrator's error, not the loop's: a bound the run's own accuracy cannot resolve is
/// not contradicted by it (measured on the designed REMUS run at rtol = atol = 1e-8: the
/// distance flattens at about 3.7e-7 while the proved decay goes on below it).
pub fn integration_floor(s: &Scenario, run: &sim::RunOutput) -> f64 {
    // tolerances below 1e-9 count as 1e-9, as in the relative slack's 1e-6 floor
    let tol = integration_tolerance(s).max(1e-9);
    let peak = |c: &str| {
        run.column(c)
            .unwrap_or_default()
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let eta: f64 = ["x", "y", "z", "phi", "theta", "psi"]
        .iter()
        .map(|c| (1.0 + peak(c)).powi(2))
        .sum();
    let m_max = s
        .model()
        .inertia(&s.theta_true())
        .map(|m| {
            nalgebra::SMatrix::<f64, 6, 6>::from_row_slice(&m)
                .symmetric_eigenvalues()
                .max()
        })
        .unwrap_or(1.0);
    let nu: f64 = ["u", "v", "w", "p", "q", "r"]
        .iter()
        .map(|c| m_max * (1.0 + peak(c)).powi(2))
        .sum();
    let theta: f64 = match s.adaptive() {
        Some(a) => s
            .theta_true()
            .iter()
            .zip(&a.gamma)
            .map(|(t, g)| (1.0 + t.abs()).powi(2) / g)
            .sum(),
        None => 0.0,
    };
    10.0 * tol * (eta + nu + theta).sqrt()
}

/// `Err(Inconsistent)` when the simulation contradicts a bound the certificate calls proved
/// (or a conditional bound whose condition this very run measured): a state bound of the
/// coverage proof, the region, or the metric distance's decay at the certified rate.
/// `distance`: the run's `(t, d(t))` in the certificate's metric; `slack`: the
/// integration's share ([`integration_slack`]); `floor`: its absolute error floor on the
/// distance ([`integration_floor`]).
pub fn check_consistency(
    c: &Certificate,
    distance: &[(f64, f64)],
    slack: f64,
    floor: f64,
) -> Result<(), VerifyError> {
    let Some(o) = &c.observed else {
        return Ok(());
    };
    let inconsistent = |claim: String, claimed: f64, observed: f64, at: f64| {
        Err(VerifyError::Inconsistent {
            scenario: c.scenario.clone(),
            claim,
            claimed,
            observed,
            at,
        })
    };
    if c.invariance.covered {
        for (b, &(peak, at)) in c.invariance.bounds.iter().zip(&o.peaks) {
            if peak > b.bound * (1.0 + slack) {
                return inconsistent(
                    format!(
                        "{} on [0, {}] s (the certificate covers this run: proved)",
                        b.quantity, c.invariance.horizon
                    ),
                    b.bound,
                    peak,
                    at,
                );
            }
        }
    }
    let in_region = o.max_velocity_fraction <= 1.0 && o.max_pitch_fraction <= 1.0;
    let Some(from) = c
        .rate_holds_from
        .filter(|_| in_region && c.certified_rate > 0.0)
    else {
        return Ok(());
    };
    let Some(&(t1, d1)) = distance.iter().find(|(t, _)| *t >= from) else {
        return Ok(());
    };
    for &(t, d) in distance.iter().filter(|(t, _)| *t >= t1) {
        let bound = d1 * (-c.certified_rate * (t - t1)).exp();
        if d > bound * (1.0 + slack) + slack * d1 + floor {
            return inconsistent(
                format!(
                    "the metric distance d(t) ≤ d({t1})·e^(−{}·(t − {t1})) ({}; the run stayed in the region)",
                    c.certified_rate, c.scope
                ),
                bound,
                d,
                t,
            );
        }
    }
    Ok(())
}
