//! Sensor noise in the loop (`[sensor_noise]`): a seeded sequence of Gaussian samples on
//! the measured `η` and `v`, each held for one sample period (zero-order hold). The
//! controller and the adaptive law's filters run on the measurements; the plant moves
//! with the true state. The held samples make the right-hand side piecewise smooth, so
//! the loops report the sample instants as breakpoints and the integrators end a step
//! on each one instead of stepping across the jump.

use std::sync::Arc;

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::scenario::SensorNoise;

/// The noise samples of one run, drawn once from the seed: sample `k` holds on
/// `[k/rate, (k+1)/rate)`.
#[derive(Debug)]
pub struct NoiseSequence {
    rate: f64,
    /// `[n_η; n_v]` per sample.
    samples: Vec<[f64; 12]>,
}

impl NoiseSequence {
    /// How many samples cover `[0, duration]`.
    pub fn instants(spec: &SensorNoise, duration: f64) -> usize {
        (duration * spec.rate).ceil() as usize + 1
    }

    /// The samples covering `[0, duration]`.
    pub fn new(spec: &SensorNoise, duration: f64) -> NoiseSequence {
        let n = NoiseSequence::instants(spec, duration);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
        let std: [f64; 12] = std::array::from_fn(|i| {
            if i < 6 {
                spec.eta_std[i]
            } else {
                spec.nu_std[i - 6]
            }
        });
        let samples = (0..n)
            .map(|_| {
                std::array::from_fn(|i| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    std[i] * z
                })
            })
            .collect();
        NoiseSequence {
            rate: spec.rate,
            samples,
        }
    }

    /// The sample in force at `t` (a time on a sample instant, up to round-off, belongs
    /// to the sample that starts there).
    pub fn piece_at(&self, t: f64) -> usize {
        let k = (t * self.rate * (1.0 + 1e-12) + 1e-9).floor().max(0.0) as usize;
        k.min(self.samples.len() - 1)
    }

    /// Start of sample `k + 1`: the next breakpoint after sample `k`.
    pub fn piece_end(&self, k: usize) -> f64 {
        (k + 1) as f64 / self.rate
    }

    /// `[n_η; n_v]` of sample `k`.
    pub fn sample(&self, k: usize) -> &[f64; 12] {
        &self.samples[k]
    }

    /// The largest `|n_i|` of each channel over the run.
    pub fn largest(&self) -> [f64; 12] {
        self.samples.iter().fold([0.0; 12], |m, s| {
            std::array::from_fn(|i| m[i].max(s[i].abs()))
        })
    }
}

/// A loop's view of the noise: the sequence and the sample the current step is in.
#[derive(Clone, Debug)]
pub struct Measurement {
    noise: Arc<NoiseSequence>,
    piece: usize,
}

impl Measurement {
    /// Measurements from `noise`, starting in its first sample.
    pub fn new(noise: Arc<NoiseSequence>) -> Measurement {
        Measurement { noise, piece: 0 }
    }

    /// The loop's state `x` as measured in the current sample: `[η + n_η; v + n_v]`.
    pub fn measure(&self, x: &[f64]) -> [f64; 12] {
        let n = self.noise.sample(self.piece);
        std::array::from_fn(|i| x[i] + n[i])
    }

    /// The state as measured at time `t` (for recording, outside the step loop).
    pub fn measure_at(&self, t: f64, x: &[f64]) -> [f64; 12] {
        let n = self.noise.sample(self.noise.piece_at(t));
        std::array::from_fn(|i| x[i] + n[i])
    }

    /// Enter the sample in force at `t`.
    pub fn enter(&mut self, t: f64) {
        self.piece = self.noise.piece_at(t);
    }

    /// The next sample instant after the current sample starts.
    pub fn next_breakpoint(&self) -> f64 {
        self.noise.piece_end(self.piece)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(seed: u64) -> SensorNoise {
        SensorNoise {
            rate: 10.0,
            eta_std: [0.1, 0.1, 0.1, 0.01, 0.01, 0.01],
            nu_std: [0.0; 6],
            seed,
        }
    }

    #[test]
    fn the_sequence_depends_only_on_the_seed() {
        let (a, b, c) = (
            NoiseSequence::new(&spec(3), 2.0),
            NoiseSequence::new(&spec(3), 2.0),
            NoiseSequence::new(&spec(4), 2.0),
        );
        assert_eq!(a.samples, b.samples);
        assert_ne!(a.samples, c.samples);
        assert_eq!(a.samples.len(), 21);
        // zero standard deviation: no noise on v
        assert!(a.samples.iter().all(|s| s[6..].iter().all(|x| *x == 0.0)));
    }

    #[test]
    fn samples_are_held_between_instants() {
        let a = NoiseSequence::new(&spec(1), 1.0);
        assert_eq!(a.piece_at(0.0), 0);
        assert_eq!(a.piece_at(0.099_999), 0);
        assert_eq!(a.piece_at(0.1), 1);
        assert_eq!(a.piece_at(0.3), 3); // 0.3·10 = 2.9999999999999996 in floating point
        assert_eq!(a.piece_at(5.0), a.samples.len() - 1);
        assert_eq!(a.piece_end(2), 0.3);
    }

    #[test]
    fn standard_deviations_are_those_asked_for() {
        let mut s = spec(9);
        s.rate = 1000.0;
        let a = NoiseSequence::new(&s, 100.0);
        let n = a.samples.len() as f64;
        let var: f64 = a.samples.iter().map(|x| x[0] * x[0]).sum::<f64>() / n;
        assert!((var.sqrt() - 0.1).abs() < 0.002, "σ = {}", var.sqrt());
    }
}
