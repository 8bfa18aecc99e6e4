//! The filtered equations `Φ_f(t_k) Θ = τ_f(t_k)`, one per logged sample, from the
//! generated kernels (`RegressorSignals`, `FilteredRegressor`) exactly as the adaptive
//! law builds them (eqs 26–27, 38–39): every non-acceleration entry of `Φ` and the force
//! pass through `f(s) = λ_f/(s + λ_f)`, and the acceleration becomes `λ_f (v − w)` with
//! `ẇ = λ_f (v − w)`. Each filter starts at rest at a segment's first sample (`w = v`,
//! the rest zero), which makes the identity exact from there on.
//!
//! Between samples every filter input is the quadratic through three neighbouring
//! samples (the interval's two ends and the next sample, or the one before at a
//! segment's end; the force optionally held instead), and each filter step is the
//! exact solution for such an input. Linear interpolation would not do: the filtered
//! acceleration `λ_f(v − w)` then sees the chord slopes of `v` while the force carries
//! the true `M v̇`, an `O(h²)` mismatch that biased weakly excited parameters by 0.7 % at
//! 50 Hz; the quadratic's is `O(h³)`.
//! Rows are stored sparse: the regressor's structural zeros are found once from the
//! kernel and only the other entries are kept (what makes a 1-hour log fit in memory).

use sim::model::Model;

use crate::log::Log;
use crate::{ForceHold, IdentifyError, Options};

/// The filtered equations of a log.
#[derive(Clone, Debug)]
pub struct Equations {
    /// Number of parameters.
    pub n_theta: usize,
    /// Per axis, the columns of `Φ_f` that are not structurally zero.
    pub pattern: [Vec<usize>; 6],
    offsets: [usize; 7],
    /// Per sample, the entries of `Φ_f` on the pattern (axis by axis).
    values: Vec<f64>,
    /// `τ_f` per sample.
    pub tau_f: Vec<[f64; 6]>,
    /// Time of each sample.
    pub t: Vec<f64>,
}

impl Equations {
    /// Number of samples (each six equations).
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Row `axis` of `Φ_f` at sample `k`: its column indices and values.
    pub fn row(&self, k: usize, axis: usize) -> (&[usize], &[f64]) {
        let nnz = self.offsets[6];
        let v = &self.values[k * nnz + self.offsets[axis]..k * nnz + self.offsets[axis + 1]];
        (&self.pattern[axis], v)
    }

    /// `Φ_f(t_k) θ`.
    pub fn predict(&self, k: usize, theta: &[f64]) -> [f64; 6] {
        std::array::from_fn(|a| {
            let (cols, vals) = self.row(k, a);
            cols.iter().zip(vals).map(|(&j, &v)| v * theta[j]).sum()
        })
    }

    /// The filtered equations of `log` for `model`.
    pub fn from_log(
        log: &Log,
        model: &Model,
        options: &Options,
    ) -> Result<Equations, IdentifyError> {
        let model_error = |source| IdentifyError::Model {
            path: log.path.clone(),
            source,
        };
        let nt = model.n_theta();
        if log.segments.is_empty() {
            return Err(IdentifyError::TooShort {
                path: log.path.clone(),
                message: "no segment of three or more usable rows".into(),
            });
        }
        let ns = model.regressor_signal_count();
        let pattern = structural_pattern(model, ns, options.lambda_f).map_err(model_error)?;
        let mut offsets = [0; 7];
        for a in 0..6 {
            offsets[a + 1] = offsets[a] + pattern[a].len();
        }
        let samples = log.rows_used() - log.segments.len();
        let mut eq = Equations {
            n_theta: nt,
            pattern,
            offsets,
            values: Vec::with_capacity(samples * offsets[6]),
            tau_f: Vec::with_capacity(samples),
            t: Vec::with_capacity(samples),
        };
        let mut run = FilterRun::new(ns, nt);
        for seg in &log.segments {
            run.start(log, seg, model).map_err(model_error)?;
            for k in seg.start + 1..seg.end {
                run.step(log, seg, k, model, options).map_err(model_error)?;
                eq.push(log.t[k], &run.phi_f, run.tau_f);
            }
        }
        Ok(eq)
    }

    fn push(&mut self, t: f64, phi_f: &[f64], tau_f: [f64; 6]) {
        let nt = self.n_theta;
        for a in 0..6 {
            self.values
                .extend(self.pattern[a].iter().map(|&j| phi_f[a * nt + j]));
        }
        self.tau_f.push(tau_f);
        self.t.push(t);
    }
}

/// Entries of `Φ_f` that are not structurally zero: those nonzero at either of two
/// generic inputs (a structural zero is a constant 0 of the kernel).
fn structural_pattern(
    model: &Model,
    ns: usize,
    lambda_f: f64,
) -> Result<[Vec<usize>; 6], sim::SimError> {
    let nt = model.n_theta();
    let mut nonzero = vec![false; 6 * nt];
    let mut out = vec![0.0; 6 * nt];
    for seed in [0.3713_f64, 0.6189] {
        let g = |i: usize| ((i as f64 + 1.0) * seed * 7.31).sin() + 0.1;
        let sig: Vec<f64> = (0..ns).map(g).collect();
        let nu: Vec<f64> = (0..6).map(|i| g(ns + i)).collect();
        let w: Vec<f64> = (0..6).map(|i| g(ns + 6 + i)).collect();
        model.filtered_regressor(0.0, &sig, &nu, &w, lambda_f, &mut out)?;
        for (z, v) in nonzero.iter_mut().zip(&out) {
            *z |= *v != 0.0;
        }
    }
    Ok(std::array::from_fn(|a| {
        (0..nt).filter(|&j| nonzero[a * nt + j]).collect()
    }))
}

/// `J_n = ∫₀¹ x e^{−x(1−σ)} σⁿ dσ` for `n = 0, 1, 2` and `x = λh`: the filter's weights
/// of `1, s/h, (s/h)²` over one step (series for small `x`, where the recurrence
/// `J_n = 1 − n J_{n−1}/x` cancels).
fn moments(x: f64) -> [f64; 3] {
    if x < 1.0 {
        // J_n = x Σ_m (−x)^m n!/(n+m+1)!
        std::array::from_fn(|n| {
            let (mut sum, mut term) = (0.0, 1.0);
            let fact_n = [1.0, 1.0, 2.0][n];
            let mut denom: f64 = (1..=n + 1).map(|i| i as f64).product();
            for m in 0..25 {
                sum += term * fact_n / denom;
                term *= -x;
                denom *= (n + m + 2) as f64;
            }
            x * sum
        })
    } else {
        let j0 = -(-x).exp_m1();
        let j1 = 1.0 - j0 / x;
        [j0, j1, 1.0 - 2.0 * j1 / x]
    }
}

/// `x(t + h)` of `ẋ = λ(g − x)` for `g` the quadratic through `(0, g0)`, `(h, g1)` and
/// `(s2, g2)` (`s2` outside `[0, h]`): `(a, [c0, c1, c2])` with
/// `x₁ = a x₀ + c0 g0 + c1 g1 + c2 g2`.
pub fn filter_coefficients(lambda: f64, h: f64, s2: f64) -> (f64, [f64; 3]) {
    let j = moments(lambda * h);
    let nodes = [0.0, 1.0, s2 / h];
    let c = std::array::from_fn(|i| {
        // the Lagrange basis polynomial of node i, in σ = s/h: (σ − p)(σ − q)/D
        let (p, q) = (nodes[(i + 1) % 3], nodes[(i + 2) % 3]);
        let d = (nodes[i] - p) * (nodes[i] - q);
        (p * q * j[0] - (p + q) * j[1] + j[2]) / d
    });
    (1.0 - j[0], c)
}

/// Interpolation nodes of the step ending at row `k` of `seg`: rows `k − 1`, `k` and the
/// third (`k + 1`, or `k − 2` at the segment's end), with the third's offset from
/// `t_{k−1}`.
fn third_node(log: &Log, seg: &std::ops::Range<usize>, k: usize) -> (usize, f64) {
    let third = if k + 1 < seg.end { k + 1 } else { k - 2 };
    (third, log.t[third] - log.t[k - 1])
}

/// The filter states along one segment.
struct FilterRun {
    /// Filtered signals.
    sig_f: Vec<f64>,
    /// Signals of every row of the segment (row-major, `ns` per row).
    sig: Vec<f64>,
    /// Number of signals.
    ns: usize,
    /// Velocity filter `w`.
    w: [f64; 6],
    /// Filtered force.
    tau_f: [f64; 6],
    /// Scratch: `Φ_f` (6×nΘ).
    phi_f: Vec<f64>,
}

impl FilterRun {
    fn new(ns: usize, nt: usize) -> FilterRun {
        FilterRun {
            sig_f: vec![0.0; ns],
            sig: Vec::new(),
            ns,
            w: [0.0; 6],
            tau_f: [0.0; 6],
            phi_f: vec![0.0; 6 * nt],
        }
    }

    /// Filters at rest at the segment's first row; the signals of all its rows.
    fn start(
        &mut self,
        log: &Log,
        seg: &std::ops::Range<usize>,
        model: &Model,
    ) -> Result<(), sim::SimError> {
        self.sig_f.fill(0.0);
        self.sig.resize(seg.len() * self.ns, 0.0);
        for (k, out) in seg.clone().zip(self.sig.chunks_mut(self.ns)) {
            // the kernels stamp their errors with the log time
            model.regressor_signals(log.t[k], &log.eta[k], &log.nu[k], out)?;
        }
        self.w = log.nu[seg.start];
        self.tau_f = [0.0; 6];
        Ok(())
    }

    /// Advance every filter from row `k − 1` to row `k` of `seg` and evaluate `Φ_f` there.
    fn step(
        &mut self,
        log: &Log,
        seg: &std::ops::Range<usize>,
        k: usize,
        model: &Model,
        o: &Options,
    ) -> Result<(), sim::SimError> {
        let h = log.t[k] - log.t[k - 1];
        let (third, s2) = third_node(log, seg, k);
        let (a, c) = filter_coefficients(o.lambda_f, h, s2);
        let quad = |x: f64, g0: f64, g1: f64, g2: f64| a * x + c[0] * g0 + c[1] * g1 + c[2] * g2;
        let ns = self.ns;
        let row = |r: usize| (r - seg.start) * ns;
        let (r0, r1, r2) = (row(k - 1), row(k), row(third));
        for i in 0..ns {
            self.sig_f[i] = quad(
                self.sig_f[i],
                self.sig[r0 + i],
                self.sig[r1 + i],
                self.sig[r2 + i],
            );
        }
        let (f0, f1, f2) = (&log.force[k - 1], &log.force[k], &log.force[third]);
        let (n0, n1, n2) = (&log.nu[k - 1], &log.nu[k], &log.nu[third]);
        for i in 0..6 {
            self.w[i] = quad(self.w[i], n0[i], n1[i], n2[i]);
            self.tau_f[i] = match o.force_hold {
                ForceHold::Smooth => quad(self.tau_f[i], f0[i], f1[i], f2[i]),
                ForceHold::Zoh => a * self.tau_f[i] + (1.0 - a) * f0[i],
            };
        }
        model.filtered_regressor(
            log.t[k],
            &self.sig_f,
            &log.nu[k],
            &self.w,
            o.lambda_f,
            &mut self.phi_f,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_step_is_exact_for_a_quadratic_input() {
        // ẋ = λ(g − x), g = 2 + 3t − 5t², x(0) = 0, integrated finely as the reference
        for (lambda, h) in [(1.7, 0.05), (1.0, 1e-3), (3.0, 0.9)] {
            let g = |t: f64| 2.0 + 3.0 * t - 5.0 * t * t;
            let mut x = 0.0;
            let mut reference = 0.0;
            for k in 0..8 {
                let t0 = k as f64 * h;
                // the third node after the step, or before it
                let s2 = if k % 2 == 0 { 2.0 * h } else { -h };
                let (a, c) = filter_coefficients(lambda, h, s2);
                x = a * x + c[0] * g(t0) + c[1] * g(t0 + h) + c[2] * g(t0 + s2);
                let n = 20_000;
                let dt = h / n as f64;
                for i in 0..n {
                    let t = t0 + i as f64 * dt;
                    // RK4 on the reference
                    let f = |t: f64, y: f64| lambda * (g(t) - y);
                    let k1 = f(t, reference);
                    let k2 = f(t + dt / 2.0, reference + dt / 2.0 * k1);
                    let k3 = f(t + dt / 2.0, reference + dt / 2.0 * k2);
                    let k4 = f(t + dt, reference + dt * k3);
                    reference += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                }
                assert!(
                    (x - reference).abs() < 1e-11 * (1.0 + reference.abs()),
                    "λ {lambda} h {h} step {k}: {x} vs {reference}"
                );
            }
        }
        // the series and the recurrence agree where they meet
        let (lo, hi) = (moments(1.0 - 1e-12), moments(1.0));
        for n in 0..3 {
            assert!(
                (lo[n] - hi[n]).abs() < 1e-12,
                "J_{n}: {} vs {}",
                lo[n],
                hi[n]
            );
        }
    }
}
