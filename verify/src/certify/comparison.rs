//! Componentwise bounds on the error of a linear(ised) system through a Metzler comparison
//! system: if `ż = F(t) z` with `F_ii(t) ≤ a_ii` and `|F_ij(t)| ≤ a_ij` (i ≠ j) for all
//! `t`, then `D⁺|z_i| ≤ a_ii |z_i| + Σ_j a_ij |z_j|`, and a vector `w(t)` that satisfies the
//! same inequality with equality from `w(0) ≥ |z(0)|` bounds `|z(t)|` componentwise
//! (Müller–Kamke; the off-diagonal coefficients are non-negative). Any other valid bound
//! (`caps`, e.g. from a contraction metric) may be taken in with `min` at every step.
//!
//! The integration is rigorous, not approximate: on each step the forcing
//! `f_i = Σ_j a_ij |z_j|` is bounded with an *enclosure* `B ≥ |z|` of the whole step,
//! obtained by starting from the caps (valid by assumption) and tightening with the exact
//! solution of the scalar comparison `y' = a_ii y + f_i` (monotone in τ, so its supremum is
//! at an end of the step). Every quantity is non-negative and rounded upwards.

use crate::verified::UNIT_ROUNDOFF;

/// `x` rounded up past the error of a compound of at most a few dozen roundings.
pub fn up(x: f64) -> f64 {
    (x * (1.0 + 64.0 * UNIT_ROUNDOFF)).next_up()
}

/// The comparison system `w' = A w`: `diag[i]` bounds `F_ii` from above, `off[i][j]`
/// bounds `|F_ij|` (`off[i][i]` is ignored).
#[derive(Clone, Debug)]
pub struct Comparison {
    /// Upper bounds of the diagonal entries.
    pub diag: Vec<f64>,
    /// Bounds of the magnitudes of the off-diagonal entries (row-major, n×n).
    pub off: Vec<Vec<f64>>,
}

/// What [`Comparison::integrate_forced`] takes on one step.
pub struct StepBounds {
    /// The comparison matrix on this step (`None`: the integrator's own).
    pub system: Option<Comparison>,
    /// An additive forcing `g ≥ 0` (`None`: none).
    pub forcing: Option<Vec<f64>>,
    /// A bound of `|z|` over the whole step.
    pub cap_over: Vec<f64>,
    /// A bound of `|z|` at its end.
    pub cap_end: Vec<f64>,
}

/// One step of the bound: the enclosure of the step and the bound at its end.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Start time.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// `B_i ≥ |z_i(τ)|` for every τ in `[t0, t1]`.
    pub enclosure: Vec<f64>,
}

/// `(e^{a h}, (e^{a h} − 1)/a)` rounded up (both non-negative for `h ≥ 0`). The product
/// `a·h` is itself rounded: the exact `x = ah(1 + δ)`, `|δ| ≤ u`, so `e^x ≤ e^{fl(ah)}·e^{u|ah|}`
/// and, since `g(x) = (e^x − 1)/x` has `0 < (ln g)' < 1`, `g(x) ≤ g(fl(ah))·e^{u|ah|}`; both
/// take the factor `1 + 2u|ah| ≥ e^{u|ah|}` (valid while `u|ah| ≤ 1`; beyond that the
/// bound is infinite).
pub(super) fn propagators(a: f64, h: f64) -> (f64, f64) {
    let ah = a * h;
    let spread = UNIT_ROUNDOFF * ah.abs();
    let factor = if spread <= 1.0 {
        1.0 + 2.0 * spread
    } else {
        f64::INFINITY
    };
    let decay = up(up(ah.exp()) * factor);
    // (e^{ah} − 1)/a = h·(e^{ah} − 1)/(ah), and (e^x − 1)/x ∈ (0, ∞) is increasing
    let phi = if ah == 0.0 {
        h
    } else {
        up(up(ah.exp_m1() / a) * factor)
    };
    (decay, phi.max(0.0))
}

impl Comparison {
    /// Dimension.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// Forcing `f_i = Σ_{j≠i} a_ij B_j`, rounded up.
    fn forcing(&self, b: &[f64]) -> Vec<f64> {
        (0..self.len())
            .map(|i| {
                up((0..self.len())
                    .filter(|&j| j != i)
                    .map(|j| self.off[i][j] * b[j])
                    .sum())
            })
            .collect()
    }

    /// An enclosure of the step found from below: iterate `B ← max(w, end(B))` from `w`,
    /// inflate, and accept it only if it is strictly self-bounding (`max(w, end(B)) < B`
    /// in every component). Then `|z|` cannot reach `B` inside the step: up to the first
    /// touching time the comparison keeps every `|z_i|` at or below `max(w_i, end_i(B))`.
    fn a_priori_enclosure(
        &self,
        w: &[f64],
        end_of: &impl Fn(&[f64]) -> Vec<f64>,
    ) -> Option<Vec<f64>> {
        let mut g = w.to_vec();
        for _ in 0..60 {
            let next: Vec<f64> = end_of(&g).iter().zip(w).map(|(e, w)| e.max(*w)).collect();
            let done = next.iter().zip(&g).all(|(a, b)| *a <= b * (1.0 + 1e-12));
            g = next;
            if done {
                break;
            }
        }
        // inflate relatively and by a share of the largest component: a component with no
        // start value of its own (`w_i = 0`) is all forcing, and only the additive part
        // makes it strictly self-bounding when the step's coupling `h·Σ_j a_ij` is below 1
        let largest = g.iter().copied().fold(f64::MIN_POSITIVE, f64::max);
        let cand: Vec<f64> = g
            .iter()
            .map(|x| x * (1.0 + 1e-9) + 1e-9 * largest)
            .collect();
        let end = end_of(&cand);
        let ok = (0..w.len()).all(|i| cand[i].is_finite() && w[i].max(end[i]) < cand[i]);
        ok.then_some(cand)
    }

    /// Bound `|z(t)|` on `[0, horizon]` from `w0 ≥ |z(0)|`. `caps(t)` must bound `|z(t)|`
    /// and be non-increasing in `t`; `steps` gives the step sizes (until the horizon is
    /// reached, the last one repeated). Calls `visit` with each step's enclosure.
    pub fn integrate(
        &self,
        w0: &[f64],
        horizon: f64,
        caps: impl Fn(f64) -> Vec<f64>,
        step_size: impl FnMut(usize) -> f64,
        visit: impl FnMut(&Step),
    ) {
        self.integrate_forced(
            w0,
            horizon,
            step_size,
            |_, t0, t1| StepBounds {
                system: None,
                forcing: None,
                cap_over: caps(t0),
                cap_end: caps(t1),
            },
            visit,
        );
    }

    /// [`Comparison::integrate`] of `D⁺|z_i| ≤ a_ii|z_i| + Σ_j a_ij|z_j| + g_i` with what
    /// [`StepBounds`] gives on each step `k` (`[t0, t1]`): its own comparison matrix, an
    /// additive forcing and the caps. All must hold for as long as the bound itself does (a
    /// bootstrap on the bound is the caller's).
    pub fn integrate_forced(
        &self,
        w0: &[f64],
        horizon: f64,
        mut step_size: impl FnMut(usize) -> f64,
        mut per_step: impl FnMut(usize, f64, f64) -> StepBounds,
        mut visit: impl FnMut(&Step),
    ) {
        let n = self.len();
        let mut w: Vec<f64> = w0.to_vec();
        let mut t = 0.0;
        let mut k = 0;
        while t < horizon {
            let h = step_size(k).min(horizon - t).max(0.0);
            let t1 = if horizon - t <= h { horizon } else { t + h };
            let h = (t1 - t).next_up();
            let bounds = per_step(k, t, t1);
            let sys = bounds.system.as_ref().unwrap_or(self);
            let props: Vec<(f64, f64)> = (0..n).map(|i| propagators(sys.diag[i], h)).collect();
            let extra = bounds.forcing;
            let end_of = |b: &[f64]| -> Vec<f64> {
                let mut f = sys.forcing(b);
                if let Some(g) = &extra {
                    for (f, g) in f.iter_mut().zip(g) {
                        *f = up(*f + g);
                    }
                }
                (0..n)
                    .map(|i| up(w[i] * props[i].0 + f[i] * props[i].1))
                    .collect()
            };
            let (cap0, cap1) = (bounds.cap_over, bounds.cap_end);
            let mut b: Vec<f64> = (0..n).map(|i| cap0[i].max(w[i])).collect();
            if let Some(a_priori) = sys.a_priori_enclosure(&w, &end_of) {
                for i in 0..n {
                    b[i] = b[i].min(a_priori[i]);
                }
            }
            let mut end = end_of(&b);
            for _ in 0..40 {
                let mut changed = false;
                for i in 0..n {
                    let sup = w[i].max(end[i]);
                    if sup < b[i] {
                        changed |= sup < b[i] * (1.0 - 1e-12);
                        b[i] = sup;
                    }
                }
                end = end_of(&b);
                if !changed {
                    break;
                }
            }
            // `end` was computed with the last enclosure, which is valid at every sweep
            for i in 0..n {
                w[i] = end[i].min(cap1[i]).min(b[i]);
            }
            visit(&Step {
                t0: t,
                t1,
                enclosure: b,
            });
            t = t1;
            k += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ż = A z with A Metzler and z(0) ≥ 0 stays non-negative, so the comparison system
    /// is the system itself: the bound must contain the exact solution and be close to it.
    #[test]
    fn the_bound_contains_and_nearly_equals_a_metzler_solution() {
        // A = [[-2, 1], [1, -2]]: z(t) = ½e^{−t}(1, 1) + ½e^{−3t}(1, −1) from z(0) = (1, 0)
        let c = Comparison {
            diag: vec![-2.0, -2.0],
            off: vec![vec![0.0, 1.0], vec![1.0, 0.0]],
        };
        let z0 = [1.0, 0.0];
        let exact = |t: f64| {
            let (e1, e3) = ((-t).exp(), (-3.0 * t).exp());
            [0.5 * (e1 + e3), 0.5 * (e1 - e3)]
        };
        let mut worst_ratio = 0.0f64;
        c.integrate(
            &z0,
            5.0,
            |_| vec![f64::INFINITY; 2],
            |_| 1e-3,
            |s| {
                let z = exact(s.t1);
                for i in 0..2 {
                    assert!(
                        s.enclosure[i] >= z[i],
                        "t = {}: {} < {}",
                        s.t1,
                        s.enclosure[i],
                        z[i]
                    );
                    worst_ratio = worst_ratio.max(s.enclosure[i] / z[i].max(1e-300));
                }
            },
        );
        // the enclosure of a step lags by at most one step of growth
        assert!(worst_ratio < 1.01, "{worst_ratio}");
    }

    /// `ż₁ = −2z₁ + 1`, `ż₂ = −z₂ + z₁` from 0: the forced bound contains
    /// `z₁ = ½(1 − e^{−2t})` and is close to it, and `z₂` tends to ½.
    #[test]
    fn a_constant_forcing_is_bounded_by_its_exact_response() {
        let c = Comparison {
            diag: vec![-2.0, -1.0],
            off: vec![vec![0.0, 0.0], vec![1.0, 0.0]],
        };
        let mut worst_ratio = 0.0f64;
        let mut last = vec![];
        let inf = || vec![f64::INFINITY; 2];
        c.integrate_forced(
            &[0.0, 0.0],
            8.0,
            |_| 1e-3,
            |_, _, _| StepBounds {
                system: None,
                forcing: Some(vec![1.0, 0.0]),
                cap_over: inf(),
                cap_end: inf(),
            },
            |s| {
                let z = 0.5 * (1.0 - (-2.0 * s.t1).exp());
                assert!(
                    s.enclosure[0] >= z,
                    "t = {}: {} < {z}",
                    s.t1,
                    s.enclosure[0]
                );
                worst_ratio = worst_ratio.max(s.enclosure[0] / z);
                last = s.enclosure.clone();
            },
        );
        assert!(worst_ratio < 1.01, "{worst_ratio}");
        assert!(last[1] > 0.49 && last[1] < 0.51, "{last:?}");
    }

    #[test]
    fn propagators_cover_the_rounding_of_a_h_for_large_products() {
        // |ah| = 600: the rounding of a·h alone moves e^{ah} by up to 600u relative, more
        // than the 64u of `up`; the factor 1 + 2u|ah| covers it
        for (a, h) in [(-600.0, 1.0), (600.0, 1.0), (-3.0e5, 1.0e-3), (0.7, 0.3)] {
            let (decay, phi) = propagators(a, h);
            let ah = a * h;
            let need = (ah.exp() * (1.0 + UNIT_ROUNDOFF * ah.abs())).max(ah.exp());
            assert!(decay >= need, "{a}·{h}: {decay} < {need}");
            let phi_need = ah.exp_m1() / a * (1.0 + UNIT_ROUNDOFF * ah.abs());
            assert!(phi >= phi_need, "{a}·{h}: {phi} < {phi_need}");
        }
        // beyond u·|ah| = 1 nothing is claimed
        assert_eq!(propagators(-1e300, 1e300).0, f64::INFINITY);
    }

    #[test]
    fn caps_are_taken_in_and_a_growing_system_is_bounded_by_them() {
        // unstable comparison system (loop gain 4): only the caps keep the bound finite
        let c = Comparison {
            diag: vec![-1.0, -1.0],
            off: vec![vec![0.0, 2.0], vec![2.0, 0.0]],
        };
        let mut last = vec![];
        c.integrate(
            &[1.0, 1.0],
            10.0,
            |t| vec![3.0 * (-0.1 * t).exp(); 2],
            |_| 0.01,
            |s| {
                last = s.enclosure.clone();
            },
        );
        assert!(
            last.iter()
                .all(|&b| b <= 3.0 * (-0.1 * 9.99f64).exp() * (1.0 + 1e-12)),
            "{last:?}"
        );
    }
}
