//! Adaptation gains for a target convergence time, with a prediction of how long each
//! identifiable direction needs before simulating.
//!
//! Along a run whose memory has built up, the adaptive law's estimation error obeys
//! `θ̃' ≈ −Γ K_θ Z θ̃` (the `K_θ(Zθ̂ − q)` term, with `q = ZΘ`; the tracking term `Φᵀs`
//! vanishes as the loop converges). With `Z(t) ≈ (1 − e^{−t/ε_m}) Z̄` from rest, a
//! direction of rate `r` (an eigenvalue of `(ΓK_θ)^{1/2} Z̄ (ΓK_θ)^{1/2}`) falls from 100 %
//! (θ̂(0) = 0) to 1 % at the `t` with `r F(t) = ln 100`, `F(t) = t − ε_m (1 − e^{−t/ε_m})`
//! (about `√(2 ε_m ln 100 / r)` when that is short against `ε_m`, `ε_m + ln(100)/r` when
//! long).
//!
//! The design keeps the scenario's gains when its slowest direction is predicted to
//! reach 1 % by the scenario's `settle_time` (the window the run is judged on). Otherwise
//! it keeps `Γ` and sets `K_θ,j = c / (γ_j Z̄_jj)`, which makes the rates `c` times the
//! eigenvalues of the Jacobi-scaled `Ẑ = D^{-1/2} Z̄ D^{-1/2}` (`D = diag Z̄`): no
//! parameter's units slow it down. `c = 2 ln(100) / (λ_min(Ẑ) F(settle_time))` (a factor
//! 2 of margin), capped so that the fastest rate `c λ_max(Ẑ)` stays below
//! `10⁵ s⁻¹` (a stiffness the integrator takes in its stride). When the cap binds, the
//! slowest direction is the bottleneck and the report says what it would take: the
//! settle time it needs, or how much more information (amplitude²) at this duration.

use nalgebra::{DMatrix, SymmetricEigen};
use serde::Serialize;

/// Largest adaptation rate the design allows [1/s].
pub const RATE_MAX: f64 = 1e5;

/// One direction of the parameter error and when it is predicted to reach 1 %.
#[derive(Clone, Debug, Serialize)]
pub struct DirectionTime {
    /// Components `(parameter, weight)` with `|weight| ≥ 0.1` of the unit direction.
    pub combination: Vec<(String, f64)>,
    /// Its rate [1/s].
    pub rate: f64,
    /// Predicted time to 1 % from θ̂(0) = 0 [s].
    pub time_to_1pct: f64,
}

/// The gains used and why.
#[derive(Clone, Debug, Serialize)]
pub struct GainDesign {
    /// Whether `K_θ` was designed (false: the scenario's gains already reach the target).
    pub designed: bool,
    /// The target: the scenario's `settle_time` [s].
    pub target_time: f64,
    /// `ε_m` [s].
    pub memory: f64,
    /// The scale `c` of the designed rates (None: not designed).
    pub rate_scale: Option<f64>,
    /// `Γ` (diagonal, the scenario's).
    pub gamma: Vec<f64>,
    /// `K_θ` (diagonal) used.
    pub k_theta: Vec<f64>,
    /// Every direction with the scenario's gains, slowest first.
    pub predicted_with_scenario_gains: Vec<DirectionTime>,
    /// Every direction with the gains used, slowest first.
    pub predicted: Vec<DirectionTime>,
    /// `λ_min` and `λ_max` of the Jacobi-scaled memory `Ẑ`.
    pub scaled_memory_range: [f64; 2],
    /// When the target is not reached: which direction, and what it would take.
    pub bottleneck: Option<String>,
    /// When the target is not reached: the settle time the slowest direction needs [s].
    pub needed_settle_time: Option<f64>,
    /// The run lengthened for the bottleneck (`auv excite` does unless told not to).
    pub horizon: Option<HorizonChange>,
    /// When the target is not reached: the factor on its information (amplitude²) it
    /// needs at the scenario's duration.
    pub needed_information_factor: Option<f64>,
}

/// A run lengthened for a bottleneck: `[from, to]`.
#[derive(Clone, Debug, Serialize)]
pub struct HorizonChange {
    /// Duration [s].
    pub duration: [f64; 2],
    /// `settle_time` [s].
    pub settle_time: [f64; 2],
}

impl GainDesign {
    /// With a bottleneck, the run lengthened so that its slowest direction converges:
    /// `settle_time` 1.25× what it needs (whole seconds), the window after it kept;
    /// recorded in `horizon`, returned as `(duration, settle_time)`.
    pub fn lengthen(&mut self, duration: f64, settle: f64) -> Option<(f64, f64)> {
        let need = self.needed_settle_time.filter(|t| t.is_finite())?;
        let to_settle = (1.25 * need).ceil();
        let to_duration = to_settle + (duration - settle);
        self.horizon = Some(HorizonChange {
            duration: [duration, to_duration],
            settle_time: [settle, to_settle],
        });
        Some((to_duration, to_settle))
    }

    /// The thrust the needed information would take, estimated: the amplitude factor
    /// `√(information factor)` times the designed run's peak thrust fraction (thrust
    /// grows about linearly with the amplitude), and whether that exceeds the limits.
    pub fn thrust_verdict(&self, peak_fraction: f64) -> Option<String> {
        let f = self.needed_information_factor?;
        let need = f.sqrt() * peak_fraction;
        let cannot = if need > 1.0 {
            ": the thrusters cannot, a longer run can"
        } else {
            ""
        };
        Some(format!(
            "amplitudes × {:.2} would need about {:.0} % of the thrusters' limits (estimated, thrust ∝ amplitude){cannot}",
            f.sqrt(),
            100.0 * need
        ))
    }
}

/// `F(t) = t − ε (1 − e^{−t/ε})`: the integral of the memory's build-up `1 − e^{−s/ε}`.
fn build_up(t: f64, eps: f64) -> f64 {
    t + eps * (-t / eps).exp_m1()
}

/// The `t` with `r F(t) = ln 100` (bisection on the increasing `F`).
pub fn time_to_1pct(rate: f64, eps: f64) -> f64 {
    let goal = 100f64.ln();
    if rate <= 0.0 {
        return f64::INFINITY;
    }
    let (mut lo, mut hi) = (0.0, eps + goal / rate);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if rate * build_up(mid, eps) < goal {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// Rates and predicted times of `Γ K_θ Z` (diagonal gains), slowest first.
pub fn predict(
    z: &DMatrix<f64>,
    gamma: &[f64],
    k: &[f64],
    eps_m: f64,
    names: &[String],
) -> Vec<DirectionTime> {
    let n = z.nrows();
    let g: Vec<f64> = (0..n).map(|j| (gamma[j] * k[j]).max(0.0).sqrt()).collect();
    let s = DMatrix::from_fn(n, n, |i, j| g[i] * z[(i, j)] * g[j]);
    let eigen = SymmetricEigen::new(s);
    let mut out: Vec<DirectionTime> = (0..n)
        .map(|i| {
            // the error's direction: (ΓK)^{1/2} v, normalised
            let mut u: Vec<f64> = (0..n).map(|j| g[j] * eigen.eigenvectors[(j, i)]).collect();
            let norm = u
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt()
                .max(f64::MIN_POSITIVE);
            u.iter_mut().for_each(|x| *x /= norm);
            let combination = sim::run::named_components(&u, names, 0.1);
            let rate = eigen.eigenvalues[i].max(0.0);
            DirectionTime {
                combination,
                rate,
                time_to_1pct: time_to_1pct(rate, eps_m),
            }
        })
        .collect();
    out.sort_by(|a, b| a.rate.total_cmp(&b.rate));
    out
}

/// The gains for memory `z` (`Z̄`, at the end of the designed run with the scenario's
/// gains) of scenario `s`.
pub fn design(z: &DMatrix<f64>, s: &sim::Scenario) -> Option<GainDesign> {
    let a = s.adaptive()?.gains();
    let names = &s.model().layout().theta_names;
    let target = s.settle_time();
    let with_scenario = predict(z, &a.gamma, &a.k_theta, a.eps_m, names);
    let n = z.nrows();
    let d: Vec<f64> = (0..n).map(|j| z[(j, j)]).collect();
    let dmax = d.iter().cloned().fold(0.0, f64::max);
    let zhat = DMatrix::from_fn(n, n, |i, j| {
        z[(i, j)] / (d[i] * d[j]).max(f64::MIN_POSITIVE).sqrt()
    });
    let e = zhat.symmetric_eigenvalues();
    let (lo, hi) = (e.min().max(0.0), e.max());
    let mut g = GainDesign {
        designed: false,
        target_time: target,
        memory: a.eps_m,
        rate_scale: None,
        gamma: a.gamma.clone(),
        k_theta: a.k_theta.clone(),
        predicted: with_scenario.clone(),
        predicted_with_scenario_gains: with_scenario,
        scaled_memory_range: [lo, hi],
        bottleneck: None,
        needed_settle_time: None,
        horizon: None,
        needed_information_factor: None,
    };
    if g.predicted[0].time_to_1pct <= target {
        return Some(g);
    }
    if let Some(j) = (0..n).find(|&j| d[j] <= 1e-14 * dmax) {
        g.bottleneck = Some(format!(
            "`{}` is not excited at all (Z_jj = {:.3e}): no gain makes it converge; excite its axis",
            names[j], d[j]
        ));
        return Some(g);
    }
    let window = build_up(target, a.eps_m);
    let wanted = if window > 0.0 && lo > 0.0 {
        2.0 * 100f64.ln() / (lo * window)
    } else {
        f64::INFINITY
    };
    let c = wanted.min(RATE_MAX / hi);
    g.designed = true;
    g.rate_scale = Some(c);
    g.k_theta = (0..n).map(|j| c / (a.gamma[j] * d[j])).collect();
    g.predicted = predict(z, &g.gamma, &g.k_theta, a.eps_m, names);
    let slowest = &g.predicted[0];
    if slowest.time_to_1pct > target {
        // the rate this duration would need, over the rate the cap allows
        let info_factor = 100f64.ln() / (slowest.rate * window).max(f64::MIN_POSITIVE);
        g.needed_settle_time = Some(slowest.time_to_1pct);
        g.needed_information_factor = Some(info_factor);
        g.bottleneck = Some(format!(
            "direction {} needs {:.1} s to reach 1 % at the largest rate allowed ({:.3e} s⁻¹ fastest): it needs settle_time ≥ {:.1} s (now {:.1} s), or {:.2}× its information (amplitudes × {:.2}) in this duration",
            sim::run::describe_components(&slowest.combination),
            slowest.time_to_1pct,
            RATE_MAX,
            slowest.time_to_1pct,
            target,
            info_factor,
            info_factor.sqrt()
        ));
    }
    Some(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predicted_times_follow_the_rates_of_the_scaled_memory() {
        // two decoupled parameters with information 1 and 1e-4: the designed gains make
        // their rates equal (Ẑ = I), the scenario's leave the second 1e4 times slower
        let z = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 1e-4]));
        let names = vec!["a".to_string(), "b".to_string()];
        let p = predict(&z, &[10.0, 10.0], &[100.0, 100.0], 20.0, &names);
        assert_eq!(p[0].combination[0].0, "b");
        assert!((p[0].rate - 0.1).abs() < 1e-12 && (p[1].rate - 1000.0).abs() < 1e-9);
        // r F(t) = ln 100 at the predicted time; long against ε_m: about ε_m + ln(100)/r
        let t = p[0].time_to_1pct;
        assert!((0.1 * build_up(t, 20.0) - 100f64.ln()).abs() < 1e-9);
        assert!((t / (20.0 + 100f64.ln() / 0.1) - 1.0).abs() < 2e-2, "{t}");
        // short against ε_m: about √(2 ε_m ln 100 / r)
        let short = time_to_1pct(1e4, 100.0);
        assert!(
            (short / (2.0 * 100.0 * 100f64.ln() / 1e4).sqrt() - 1.0).abs() < 1e-2,
            "{short}"
        );
        let k: Vec<f64> = [1.0, 1e-4].iter().map(|zj| 50.0 / (10.0 * zj)).collect();
        let q = predict(&z, &[10.0, 10.0], &k, 20.0, &names);
        assert!((q[0].rate - 50.0).abs() < 1e-9 && (q[1].rate - 50.0).abs() < 1e-9);
    }
}
