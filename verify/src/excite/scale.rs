//! Candidate excitations sized to the vehicle (`auv excite` without `--frequencies` and
//! `--amplitudes`): per axis the time constant `τ_i = M_ii / D_ii` (inertia with added
//! mass, damping at 30 % of the region's velocity bound, from the generated kernels at
//! the scenario's true parameters), the thrust the allocation gives that axis alone
//! without saturating, and the region. Frequencies are `{0.5, 1, 2, 4} / τ_i` (within
//! 0.05–5 rad/s): below the vehicle's bandwidth the motion is slow, above it the
//! inertia eats the thrust. The amplitude at `ω` is the largest that keeps the
//! velocity amplitude `A ω` within half the region's bound, the force amplitude
//! `A ω √((M_ii ω)² + D_ii²)` within 30 % of the axis's thrust, and the motion itself
//! within 2 m, 0.3 rad of roll, half the pitch bound and 0.5 rad of yaw.

use serde::Serialize;

use crate::VerifyError;

/// What sized one axis's candidates.
#[derive(Clone, Debug, Serialize)]
pub struct AxisScale {
    /// Axis of `η_d`.
    pub axis: &'static str,
    /// `M_ii` (with added mass).
    pub inertia: f64,
    /// `D_ii` at 30 % of the velocity bound.
    pub damping: f64,
    /// `M_ii / D_ii` [s].
    pub time_constant: f64,
    /// Largest force along this axis alone without saturating a thruster (`None`
    /// without `[actuators]`: no thrust limit).
    pub thrust: Option<f64>,
    /// The region's velocity bound on this axis.
    pub velocity_max: f64,
    /// The motion cap (m or rad).
    pub motion_cap: f64,
    /// `(ω, A)` of each candidate.
    pub candidates: Vec<(f64, f64)>,
}

impl AxisScale {
    /// The largest amplitude at `omega` within the velocity, thrust and motion shares.
    pub fn amplitude(&self, omega: f64) -> f64 {
        let by_velocity = VELOCITY_SHARE * self.velocity_max / omega;
        let thrust = self.thrust.unwrap_or(f64::INFINITY);
        let by_thrust =
            THRUST_SHARE * thrust / (omega * (self.inertia * omega).hypot(self.damping));
        by_velocity.min(by_thrust).min(self.motion_cap)
    }
}

/// Fraction of the region's velocity bound a candidate's velocity amplitude may use.
const VELOCITY_SHARE: f64 = 0.5;
/// Fraction of an axis's thrust a candidate's force amplitude may use.
const THRUST_SHARE: f64 = 0.3;

/// The candidates of scenario `s`, sized to its vehicle.
pub fn vehicle_grid(s: &sim::Scenario) -> Result<Vec<AxisScale>, VerifyError> {
    let model = s.model();
    let layout = model.layout();
    let theta = s.theta_true();
    let m = model.inertia(&theta)?;
    let v_typ: Vec<f64> = layout.velocity_max.iter().map(|v| 0.3 * v).collect();
    let d = model.eval_kernel(
        kernel_api::KernelId::Damping,
        0.0,
        &[("nu", &v_typ), ("params", &theta)],
    )?;
    let thrust = match &layout.actuators {
        Some(a) => Some(sim::allocation::Allocation::new(a, &layout.file)?.axis_authority()),
        None => None,
    };
    let motion_cap = [2.0, 2.0, 2.0, 0.3, 0.5 * layout.theta_max, 0.5];
    Ok((0..6)
        .map(|i| {
            let (mi, di) = (m[i * 7], d[i * 7].max(1e-12));
            let tc = mi / di;
            let mut freqs: Vec<f64> = [0.5, 1.0, 2.0, 4.0]
                .iter()
                .map(|f| (f / tc).clamp(0.05, 5.0))
                .collect();
            freqs.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
            let mut a = AxisScale {
                axis: super::AXES[i],
                inertia: mi,
                damping: di,
                time_constant: tc,
                thrust: thrust.map(|t| t[i]),
                velocity_max: layout.velocity_max[i],
                motion_cap: motion_cap[i],
                candidates: Vec::new(),
            };
            a.candidates = freqs.into_iter().map(|w| (w, a.amplitude(w))).collect();
            a
        })
        .collect())
}
