//! Sensor noise as a force in the robust tube (docs/certificates.md, "Sensor noise"). The
//! controller computes its law from the measured state `x̂ = x + n`, the plant moves
//! with the true `x`; their difference `d = τ(x̂) − τ(x)` is a force beside the design
//! mismatch's. By the mean-value theorem, on each step of a candidate tube,
//! `d_i ∈ Σ_j ∂τ_i/∂x_j(X̂)·[−n̄_j, n̄_j]`, with `X̂` the step's states widened by the noise
//! bound `n̄` and `∂τ/∂[η; v]` the generated interval kernel `ideal_control_jacobian`.
//!
//! A Gaussian noise has no bound. It is bounded at `k·σ` per channel, with `k` the
//! smallest (to 0.01) for which a run of the scenario's length has any sample beyond it
//! with probability at most the one asked for: a union bound over the run's `N` draws and
//! the Gaussian tail `P(|Z| > k) ≤ √(2/π)·e^{−k²/2}/k`. The tube is proved for every run
//! whose noise stays within the bound; the probability that a run's does not is stated.

use kernel_api::{Interval, KernelId};
use serde::Serialize;

use super::search::{Problem, StateBox};
use crate::VerifyError;
use crate::certify::comparison::up;

/// Probability, unless asked otherwise, that a run's noise leaves the bound.
pub const NOISE_PROBABILITY: f64 = 1e-3;

/// The bound on the measurement noise the tube is proved for.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct NoiseBound {
    /// `|n_η,i| ≤` this (m, rad).
    pub eta: [f64; 6],
    /// `|n_v,i| ≤` this (m/s, rad/s).
    pub nu: [f64; 6],
    /// `k`: the bound is `k·σ` on every channel.
    pub sigmas: f64,
    /// Gaussian draws in one run: sample instants times channels with `σ > 0`.
    pub draws: u64,
    /// Upper bound on the probability that some draw of a run exceeds `k·σ`
    /// (`draws · √(2/π)·e^{−k²/2}/k`).
    pub exceed_probability: f64,
}

/// `P(|Z| > k) ≤ √(2/π)·e^{−k²/2}/k` for a standard normal `Z` (the Mills-ratio bound).
pub fn gaussian_tail_bound(k: f64) -> f64 {
    (2.0 / std::f64::consts::PI).sqrt() * (-0.5 * k * k).exp() / k
}

impl NoiseBound {
    /// The bound for `noise` over a run of `duration` s, at which a run exceeds it with
    /// probability at most `probability` (in (0, 1)).
    pub fn gaussian(noise: &sim::scenario::SensorNoise, duration: f64, probability: f64) -> Self {
        let instants = sim::measurement::NoiseSequence::instants(noise, duration) as u64;
        let channels = noise
            .eta_std
            .iter()
            .chain(&noise.nu_std)
            .filter(|s| **s > 0.0)
            .count();
        let draws = instants * channels as u64;
        let risk = |k: f64| up(draws as f64 * gaussian_tail_bound(k));
        // k from 1 in steps of 0.01: the first that meets the probability
        let sigmas = (100..=4000)
            .map(|c| f64::from(c) / 100.0)
            .find(|&k| risk(k) <= probability)
            .unwrap_or(40.0);
        // a channel without noise stays exact
        let bound = |std: f64| if std == 0.0 { 0.0 } else { up(sigmas * std) };
        NoiseBound {
            eta: std::array::from_fn(|i| bound(noise.eta_std[i])),
            nu: std::array::from_fn(|i| bound(noise.nu_std[i])),
            sigmas,
            draws,
            exceed_probability: if draws == 0 { 0.0 } else { risk(sigmas) },
        }
    }

    /// `Ok` when every noise sample of `s`'s own run (its seeded sequence) lies within the
    /// bound; else the first channel that leaves it, in words.
    pub fn covers_run_of(&self, s: &sim::Scenario) -> Result<(), String> {
        let Some(spec) = s.sensor_noise() else {
            return Ok(());
        };
        let w = self.widths();
        match first_beyond(spec, s.duration(), &w) {
            None => Ok(()),
            Some((i, largest)) => Err(format!(
                "this run's noise leaves the bound: |n| reaches {largest:.3e} on channel {i} of [η; v], beyond {:.3e} ({}σ)",
                w[i], self.sigmas
            )),
        }
    }

    /// `[n̄_η; n̄_v]`.
    fn widths(&self) -> [f64; 12] {
        std::array::from_fn(|i| if i < 6 { self.eta[i] } else { self.nu[i - 6] })
    }

    /// The bound in words, for the tube's assumptions.
    pub fn assumption(&self) -> String {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "every measurement error stays within {}σ (|n_η| ≤ [{}], |n_v| ≤ [{}]): a run of {} Gaussian draws exceeds it with probability at most {:.1e}; the noise need not be Gaussian, only bounded by this",
            self.sigmas,
            list(&self.eta),
            list(&self.nu),
            self.draws,
            self.exceed_probability
        )
    }
}

/// The first channel of `[η; v]` where the seeded noise of `spec` over `[0, duration]`
/// goes beyond `bound`, with its largest `|n|` there (`None`: it stays within).
pub fn first_beyond(
    spec: &sim::scenario::SensorNoise,
    duration: f64,
    bound: &[f64; 12],
) -> Option<(usize, f64)> {
    let largest = sim::measurement::NoiseSequence::new(spec, duration).largest();
    (0..12)
        .find(|&i| largest[i] > bound[i])
        .map(|i| (i, largest[i]))
}

/// `τ(x̂) − τ(x)` per axis over the states of `b` and every measurement error within `n`,
/// for every plant of the box (the law uses the design's parameters).
pub(super) fn noise_force(
    p: &Problem<'_>,
    b: &StateBox,
    n: &NoiseBound,
) -> Result<Vec<Interval>, VerifyError> {
    let w = n.widths();
    let eta: Vec<Interval> = (0..6)
        .map(|i| b.eta[i] + Interval::symmetric(w[i]))
        .collect();
    let nu: Vec<Interval> = (0..6)
        .map(|i| b.nu[i] + Interval::symmetric(w[6 + i]))
        .collect();
    let jac = p.control_kernel(KernelId::IdealControlJacobian, &eta, &nu, &b.traj)?;
    Ok((0..6)
        .map(|i| {
            (0..12).fold(Interval::point(0.0), |acc, j| {
                acc + jac[i * 12 + j] * Interval::symmetric(w[j])
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_bound_is_above_the_true_tail_and_k_meets_the_probability() {
        // P(|Z| > 3) = 2.6998e-3, P(|Z| > 6) = 1.9732e-9
        assert!(gaussian_tail_bound(3.0) >= 2.6998e-3);
        assert!(gaussian_tail_bound(6.0) >= 1.9732e-9 && gaussian_tail_bound(6.0) < 2.1e-9);
        let noise = sim::scenario::SensorNoise {
            rate: 50.0,
            eta_std: [0.01, 0.01, 0.01, 0.0, 0.0, 0.0],
            nu_std: [0.0; 6],
            seed: 0,
        };
        let b = NoiseBound::gaussian(&noise, 100.0, 1e-3);
        assert_eq!(b.draws, 5001 * 3);
        assert!(b.exceed_probability <= 1e-3);
        // 0.01 less would not do
        let smaller = b.draws as f64 * gaussian_tail_bound(b.sigmas - 0.01);
        assert!(smaller > 1e-3, "{} {smaller}", b.sigmas);
        // kσ, rounded upwards
        let k_sigma = b.sigmas * 0.01;
        assert!(
            b.eta[0] >= k_sigma && b.eta[0] - k_sigma < 1e-12 * k_sigma,
            "{}",
            b.eta[0]
        );
        assert_eq!(b.eta[3], 0.0);
    }
}
