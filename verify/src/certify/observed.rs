//! What the simulation shows beside the proof: the metric distance between the run and
//! its desired trajectory per output row, and the rate at which it decays.
use super::*;

/// The metric distance whose decay the observed rate measures, per output row: between
/// `(η, v)` and `(η_d, v_r)` in `M1` (ideal), with `(θ̂ − Θ)ᵀΓ⁻¹(θ̂ − Θ)` added (adaptive, `M2`).
pub fn observed_distance(run: &RunOutput, s: &Scenario) -> Vec<f64> {
    let theta = s.theta_true();
    let gamma: Vec<f64> = s.adaptive().map(|a| a.gamma.to_vec()).unwrap_or_default();
    let hats: Vec<Vec<f64>> = if gamma.is_empty() {
        Vec::new()
    } else {
        s.model()
            .layout()
            .theta_names
            .iter()
            .map(|n| run.column(&format!("hat_{n}")).unwrap_or_default())
            .collect()
    };
    run.convergence
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let mut d2 = c[1] * c[1];
            for (j, hat) in hats.iter().enumerate() {
                if let Some(h) = hat.get(k) {
                    d2 += (h - theta[j]).powi(2) / gamma[j];
                }
            }
            d2.sqrt()
        })
        .collect()
}

/// Rate observed in simulation: decay of the metric distance over `[5, 60]` s (or from 20 %
/// to 60 % of a shorter run) for the ideal loop; for the adaptive loop over `[settle_time, T]`, where λ2's
/// assumption `Z(t) ⪰ λ_z I` holds (λ_z is measured there); either ends earlier where
/// the distance has fallen by 10⁶.
pub(super) fn observed_rate(
    run: &RunOutput,
    s: &Scenario,
    vm: &[f64; 6],
    theta_max: f64,
) -> ObservedRate {
    let window = match s.adaptive() {
        Some(_) => [s.settle_time(), s.duration()],
        None => [
            5.0_f64.min(0.2 * s.duration()),
            60.0_f64.min(0.6 * s.duration()),
        ],
    };
    let t: Vec<f64> = run.convergence.iter().map(|c| c[0]).collect();
    let dist = observed_distance(run, s);
    let idx = |tt: f64| {
        t.iter()
            .position(|x| *x >= tt)
            .unwrap_or(t.len().saturating_sub(1))
    };
    let i1 = idx(window[0]);
    // the window ends at 60 s, at 60 % of the run, or where the distance has fallen by
    // 10⁶, whichever is first: below that the integration error, not the dynamics, sets
    // the decay (a fast-contracting run reaches it within seconds)
    let i2 = (i1 + 1..=idx(window[1]))
        .find(|&k| dist[k] <= 1e-6 * dist[i1])
        .unwrap_or(idx(window[1]))
        .max(i1 + 1)
        .min(dist.len().saturating_sub(1));
    let endpoint = -(dist[i2] / dist[i1]).ln() / (t[i2] - t[i1]);
    let pts: Vec<(f64, f64)> = (i1..=i2)
        .filter(|&k| dist[k] > 0.0)
        .map(|k| (t[k], dist[k].ln()))
        .collect();
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |a, p| {
        (a.0 + (p.0 - mx) * (p.1 - my), a.1 + (p.0 - mx).powi(2))
    });
    let frac = |name: &str, limit: f64| {
        run.column(name)
            .unwrap_or_default()
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs() / limit))
    };
    let vfrac = ["u", "v", "w", "p", "q", "r"]
        .iter()
        .enumerate()
        .fold(0.0f64, |m, (j, n)| m.max(frac(n, vm[j])));
    let peak = |name: &str| {
        let col = run.column(name).unwrap_or_default();
        col.iter().zip(&t).fold((0.0f64, 0.0f64), |m, (x, tt)| {
            if x.abs() > m.0 || x.is_nan() {
                (x.abs(), *tt)
            } else {
                m
            }
        })
    };
    let peaks = ["u", "v", "w", "p", "q", "r", "theta"].map(peak).to_vec();
    ObservedRate {
        window: [t[i1], t[i2]],
        endpoint_rate: endpoint,
        fitted_rate: -sxy / sxx,
        fitted_log_intercept: my - (sxy / sxx) * mx,
        max_velocity_fraction: vfrac,
        max_pitch_fraction: frac("theta", theta_max),
        peaks,
    }
}
