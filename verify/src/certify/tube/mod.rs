//! The robust tube of the ideal controller: a proved bound on the tracking error for
//! **every plant in a parameter box**, when the controller was designed for one point of
//! it (docs/certificates.md, "Robust tube").
//!
//! With the controller's `Θ_d` and the plant's `Θ`, the error `z = (e, s) = (η − η_d,
//! v − v_r)` obeys `G_Θ ż = J1(x, Θ) z + (0, f)`, `G_Θ = diag(I, M_Θ)`, exactly: the nominal
//! identity of the coverage proof plus the force the controller gets wrong,
//! `f = Φ(η₂, v, v_r, v̇_r)(Θ_d − Θ)` (its law is affine in Θ, eq (37)). Two facts are proved
//! on the region for every plant of the box, from the generated interval kernels:
//! - **contraction with a margin on the velocities**: `−sym J1 − λ G_Θ − μ·diag(0, I) ⪰ 0`
//!   (the position block is `K_p − λI`; the velocity block is enclosed in interval
//!   arithmetic over the box at the 64 vertices of the `|v|` box, where `sym J1` is affine
//!   in `|v|`, and proved by the verified eigenvalue bound minus the enclosure's radius);
//! - **the force error** `‖f‖₂` over each step of a candidate tube (the kernels
//!   `reference_velocity`, `reference_acceleration`, `controller_regressor` on intervals).
//!
//! Then `V = zᵀG_Θz` obeys `V̇ ≤ −2λV − 2μ‖s‖² + 2‖s‖‖f‖ ≤ −2λV + ‖f‖²/(2μ)`, integrated
//! exactly step by step and rounded upwards; `‖e_lin‖, ‖e_ang‖ ≤ √V` and
//! `|s_i| ≤ √(V (M⁻¹)_ii)`. The force bound depends on the error (through `v_r`, `v̇_r`, `v`),
//! so it is taken over a candidate tube and the result accepted only if it stays strictly
//! inside that candidate on every step and the state bounds it implies strictly inside the
//! region: up to the first time the state could touch either, every bound is valid, so it
//! never does (the bootstrap of the coverage proof, on a tube).

use serde::Serialize;
use sim::Scenario;

use super::invariance::{self, Setting};
use crate::VerifyError;

mod claim;
mod hold;
mod noise;
mod parameter_box;
mod sampled;
mod saturation;
mod search;

pub use claim::{SweepAgainstTube, TubeClaim};
pub use noise::{NOISE_PROBABILITY, NoiseBound, gaussian_tail_bound};
pub use parameter_box::{ParameterBox, ParameterRange};
pub use sampled::{PeriodTried, SampledData, sampled_data};

/// What the robust tube proves (or why it does not).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RobustTube {
    /// "proved" or "not proved: …".
    pub status: String,
    /// The parameter box.
    #[serde(rename = "box")]
    pub parameter_box: ParameterBox,
    /// The disturbance bound `w̄` and its parts.
    pub disturbance: DisturbanceBound,
    /// `|p − p_d| ≤` this [m] on `[from_time, horizon]` (`None`: not proved).
    pub position_error_bound: Option<f64>,
    /// `‖(φ, θ, ψ) − (φ_d, θ_d, ψ_d)‖₂ ≤` this [rad] on `[from_time, horizon]`.
    pub attitude_error_bound: Option<f64>,
    /// Start of the window the two bounds are stated on (the scenario's settling time).
    pub from_time: f64,
    /// End of it (the scenario's duration).
    pub horizon: f64,
    /// The controller's period [s] when the tube is for the sampled controller (a
    /// zero-order hold of the law computed at each sample); absent: continuous.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub period: Option<f64>,
    /// Proved bounds on `|u| … |r|, |θ|` over `[0, horizon]` (inside the region).
    pub state_bounds: Vec<invariance::InvarianceBound>,
    /// Candidate tubes tried.
    pub rounds: usize,
    /// Steps of the rigorous integration.
    pub steps: usize,
    /// Whether this scenario's own plant lies in the box (and nothing else the tube does
    /// not model is configured): then the tube bounds this very run.
    pub covers_this_run: bool,
    /// What the argument is, in words.
    pub argument: String,
    /// What it assumes.
    pub assumptions: Vec<String>,
    /// This scenario's run against the bound, when it was simulated.
    pub observed: Option<ObservedTube>,
    /// Wall time of the proof [s] (not part of the claim).
    pub wall_seconds: f64,
}

/// A simulated run against the tube's bounds.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ObservedTube {
    /// Largest `|p − p_d|` on `[from_time, horizon]` [m].
    pub position_error_max: f64,
    /// Largest attitude error norm on the same window [rad].
    pub attitude_error_max: f64,
    /// Proved position bound over the observed error (how conservative the proof is).
    pub position_ratio: Option<f64>,
}

/// The disturbance the nominal loop is proved against, and the rates it is weighed with.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct DisturbanceBound {
    /// `sup |Φ(Θ_d − Θ)|` per axis over the tube [N, N·m]: the force the controller gets
    /// wrong (the current `tc1..tc6` is part of Θ, so a box on it is the current's part).
    /// `None`: not proved.
    pub mismatch_force: Option<[f64; 6]>,
    /// `sup |τ(x(t_k), t_k) − τ(x(t), t)|` per axis over the tube [N, N·m]: the zero-order
    /// hold's error (sampled controller only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_force: Option<[f64; 6]>,
    /// `sup |τ(x + n) − τ(x)|` per axis over the tube and every measurement error within
    /// [`DisturbanceBound::sensor_noise`] [N, N·m]: the sensor noise's part.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_force: Option<[f64; 6]>,
    /// The noise bound the tube is proved for (scenarios with `[sensor_noise]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_noise: Option<NoiseBound>,
    /// `sup |T·sat(T⁺τ) − τ|` per axis over the tube [N, N·m]: what the thrust allocation
    /// and its limits change in the commanded force (models with `[actuators]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturation_force: Option<[f64; 6]>,
    /// Whether every thruster command stays within its limits on the whole tube (then
    /// saturation is excluded by the proof).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub commands_within_limits: Option<bool>,
    /// `sup ‖f‖₂` over the tube, `f` the sum of the forces above.
    pub force_norm: Option<f64>,
    /// The proved rate `λ` of `V = zᵀG_Θz` (`−sym J1 − λG_Θ − μ·diag(0, I) ⪰ 0`).
    pub lambda: Option<f64>,
    /// The proved velocity margin `μ` of the same inequality.
    pub mu: Option<f64>,
    /// `sup ‖f‖₂ / (2√(λμ))`: the radius `√V` the tube settles to under the largest force.
    pub steady_radius: Option<f64>,
    /// What the argument does not bound (sensor noise, thruster saturation), named.
    pub not_included: Vec<String>,
}

/// The robust tube of the ideal controller of `s` for every plant of `pbox` on the model's
/// region (see the module doc); with `run` (the scenario's own simulation), the run is
/// checked against it: a run whose plant lies in the box and that exceeds a proved bound
/// is `VerifyError::Inconsistent`.
pub fn robust_tube(
    s: &Scenario,
    pbox: &ParameterBox,
    run: Option<&sim::RunOutput>,
) -> Result<RobustTube, VerifyError> {
    let mut tube = tube_with(s, pbox, 1.0, None)?;
    if let Some(run) = run {
        let observed = tube.observe(run);
        tube.check_run(s, &observed)?;
        tube.observed = Some(observed);
    }
    Ok(tube)
}

/// The same argument with the disturbance bound multiplied by `factor`: a sensitivity
/// study (how much of the tube is the mismatch), and the test of the tests (a bound that
/// is too small must be caught by runs). For `factor ≠ 1` it is **not a proof**, and its
/// status says so.
pub fn robust_tube_scaled(
    s: &Scenario,
    pbox: &ParameterBox,
    factor: f64,
) -> Result<RobustTube, VerifyError> {
    let mut tube = tube_with(s, pbox, factor, None)?;
    if factor != 1.0 && tube.status == "proved" {
        tube.status = format!(
            "not a proof: the disturbance bound was multiplied by {} (sensitivity study)",
            sim::output::human(factor)
        );
        tube.covers_this_run = false;
    }
    Ok(tube)
}

/// The robust tube of the ideal controller of `s` run as a **sampled** controller: the
/// law computed from the exact state and the reference at `t_k = k·period` and held
/// (zero-order hold) until the next sample, for every plant of `pbox`. The hold's error
/// `τ(x(t_k), t_k) − τ(x(t), t)` is a second force beside the mismatch's (module `hold`).
pub fn sampled_data_tube(
    s: &Scenario,
    pbox: &ParameterBox,
    period: f64,
) -> Result<RobustTube, VerifyError> {
    if !(period.is_finite() && period > 0.0) {
        return Err(VerifyError::Unsupported(format!(
            "the sampled-data tube needs a period > 0 s, not {period}"
        )));
    }
    let mut tube = tube_with(s, pbox, 1.0, Some(period))?;
    tube.period = Some(period);
    Ok(tube)
}

fn tube_with(
    s: &Scenario,
    pbox: &ParameterBox,
    factor: f64,
    hold: Option<f64>,
) -> Result<RobustTube, VerifyError> {
    let model = s.model();
    let layout = model.layout();
    let gains = generated::vehicle::ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    };
    let (rotation_ok, rotation_check) = super::scope::rotation_check(model)?;
    let design = s.theta_design();
    let set = Setting {
        model,
        gains: &gains,
        vm: layout.velocity_max,
        theta_max: layout.theta_max,
        row_bounds: layout.facts.euler_rate_inverse_row_bounds,
        params: &design,
        rotation_check,
        metric_radius: 0.0,
    };
    if rotation_ok {
        search::prove(s, set, pbox, factor, hold)
    } else {
        let mut t = empty_tube(s, pbox);
        t.status = format!(
            "not proved: the argument needs RᵀR = I, and {}",
            set.rotation_check
        );
        Ok(t)
    }
}

impl RobustTube {
    /// A run's largest errors on the tube's window (`[from_time, horizon]`).
    pub fn observe(&self, run: &sim::RunOutput) -> ObservedTube {
        let col = |n: &str| run.column(n).unwrap_or_default();
        let t = col("t");
        let names = ["x", "y", "z", "phi", "theta", "psi"];
        let err: Vec<Vec<f64>> = names
            .iter()
            .map(|n| {
                col(n)
                    .iter()
                    .zip(col(&format!("{n}_d")))
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect();
        let (mut pos, mut att) = (0.0f64, 0.0f64);
        for (k, &tk) in t.iter().enumerate() {
            if tk < self.from_time {
                continue;
            }
            let norm = |r: std::ops::Range<usize>| r.map(|i| err[i][k].powi(2)).sum::<f64>().sqrt();
            pos = pos.max(norm(0..3));
            att = att.max(norm(3..6));
        }
        ObservedTube {
            position_error_max: pos,
            attitude_error_max: att,
            position_ratio: self
                .position_error_bound
                .filter(|_| pos > 0.0)
                .map(|b| b / pos),
        }
    }

    /// `Err(Inconsistent)` when a run the tube covers exceeds a proved bound (beyond the
    /// integration's own error): a bug, as for every proved bound.
    pub fn check_run(&self, s: &Scenario, o: &ObservedTube) -> Result<(), VerifyError> {
        if !self.covers_this_run {
            return Ok(());
        }
        let slack = super::scope::integration_slack(s);
        let pairs = [
            ("position", self.position_error_bound, o.position_error_max),
            ("attitude", self.attitude_error_bound, o.attitude_error_max),
        ];
        for (what, bound, observed) in pairs {
            if let Some(b) = bound
                && observed > b + slack * b.max(1.0)
            {
                return Err(VerifyError::Inconsistent {
                    scenario: s.name().to_string(),
                    claim: format!(
                        "the robust tube's {what} error on [{}, {}] s",
                        self.from_time, self.horizon
                    ),
                    claimed: b,
                    observed,
                    at: self.from_time,
                });
            }
        }
        Ok(())
    }
}

/// What this scenario configures besides a design mismatch that the tube does not model.
pub(super) fn other_deviations(s: &Scenario) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(a) = &s.model().layout().actuators
        && a.time_constants.iter().any(|t| *t > 0.0)
    {
        out.push(format!(
            "first-order lags of the {} actuators: not bounded by this argument",
            a.count
        ));
    }
    out
}

pub(super) fn empty_tube(s: &Scenario, pbox: &ParameterBox) -> RobustTube {
    RobustTube {
        status: String::new(),
        parameter_box: pbox.clone(),
        disturbance: DisturbanceBound {
            mismatch_force: None,
            hold_force: None,
            noise_force: None,
            sensor_noise: None,
            saturation_force: None,
            commands_within_limits: None,
            force_norm: None,
            lambda: None,
            mu: None,
            steady_radius: None,
            not_included: Vec::new(),
        },
        position_error_bound: None,
        attitude_error_bound: None,
        from_time: s.settle_time(),
        horizon: s.duration(),
        period: None,
        state_bounds: Vec::new(),
        rounds: 0,
        steps: 0,
        covers_this_run: false,
        argument: String::new(),
        assumptions: Vec::new(),
        observed: None,
        wall_seconds: 0.0,
    }
}
