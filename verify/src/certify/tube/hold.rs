//! The zero-order hold's error as a force in the robust tube: the sampled controller
//! applies `τ(x(t_k), t_k)` on `[t_k, t_k + h)`, the continuous law would apply
//! `τ(x(t), t)`; their difference `d = τ(t_k) − τ(t)` is bounded on each step of a
//! candidate tube from the generated interval kernels (docs/certificates.md,
//! "Sampled-data tube").
//!
//! `d(t) = −∫_{t_k}^{t} τ̇ ds` with `0 ≤ t − t_k < h`. Split the law as
//! `τ = τ_ff − K_D s` (`τ_ff = M v̇_r + C v_r + D v_r + G + τ_c − Jᵀe`), so that the large
//! velocity feedback is differentiated in error coordinates, where it is small:
//! `τ̇ = ∂τ_ff/∂[η; v; traj]·[J v; v̇_r + ṡ; traj̇] − K_D ṡ` (`ideal_feedforward_jacobian`,
//! `traj̇ = [η̇_d, η̈_d, η⃛_d]` the trajectory's symbolic rates) with the exact error
//! dynamics `M ṡ = [J1 z]_s + Φ(Θ_d − Θ) + d` (the tube's own identity). So
//! `τ̇ = A + B d` with `B = (∂τ_ff/∂v − K_D) M⁻¹`, and on step `k`, with `P` the bound of the
//! steps before it in the window `[t0 − h, t0]` and `Y` the step's own,
//! `Y ≤ h(|A| + |B|(P + Y))`: when `ρ(h|B|) < 1` (proved by `‖h|B|‖_∞ < 1`) the iteration
//! `Y ← h(|A| + |B|(P + Y))` from `‖h(|A| + |B|P)‖_∞ / (1 − ‖h|B|‖_∞)` only tightens it.
//! Every state is taken over the candidate tube on the steps that meet `[t0 − h, t1]`, so
//! the bound is valid for as long as the tube is. `‖h|B|‖_∞ ≥ 1` is the hold being too slow
//! for the velocity loop (`h K_D / m ≳ 1`): no bound, nothing proved.

use kernel_api::{Interval, KernelId};

use super::search::{MeasuredForces, Problem, magnitude, measured_forces};
use crate::VerifyError;
use crate::certify::comparison::up;

/// Fixed-point iterations that tighten the step's bound.
const TIGHTENINGS: usize = 6;
/// Power iterations towards the Perron vector of `h|B|`.
const POWER_ITERATIONS: usize = 12;

/// What the hold's bound on step `k` needs from the kernels: `|A|`, `h|B|` and the noise's
/// and the allocation's forces over the window. They depend on the candidate tube and the
/// grid only, not on the bounds of the steps before (so the steps' terms can be computed
/// in parallel, and [`HoldTerms::bound`] run in step order).
pub(super) struct HoldTerms {
    a: Vec<f64>,
    hb: Vec<f64>,
    measured: MeasuredForces,
}

impl HoldTerms {
    /// From step `k`'s terms: `sup |τ(x(t_k), t_k) − τ(x(t), t)|` per axis as 6 symmetric
    /// intervals, for every `t` of the step (`grid[k] = (t0, t1)`), every plant of the box
    /// and every state the candidate tube the terms were computed on allows; `history[j]`
    /// is the same bound on the earlier steps `j < k`, `period` is `h` (all `∞`, with the
    /// Collatz–Wielandt bound `q ≥ 1` beside them, when the hold is too slow for the
    /// loop).
    pub(super) fn bound(
        self,
        history: &[[f64; 6]],
        grid: &[(f64, f64)],
        k: usize,
        period: f64,
    ) -> (Vec<Interval>, Option<f64>, MeasuredForces) {
        let before = window_sup(history, grid, k, grid[k].0 - period);
        match self_bounded(&self.a, &self.hb, &before, period) {
            Ok(y) => (
                y.into_iter().map(Interval::symmetric).collect(),
                None,
                self.measured,
            ),
            Err(q) => (
                vec![Interval::ENTIRE; 6],
                q.is_finite().then_some(q),
                self.measured,
            ),
        }
    }
}

/// [`HoldTerms`] of step `k` over the candidate tube `ws`.
pub(super) fn hold_terms(
    p: &Problem<'_>,
    ws: &[Vec<f64>],
    grid: &[(f64, f64)],
    k: usize,
    period: f64,
) -> Result<HoldTerms, VerifyError> {
    let (t0, t1) = grid[k];
    let from = (t0 - period).max(0.0);
    let w = hull(ws, grid, k, from);
    let b = p.state_box(&w, from, t1)?;
    let model = p.set.model;
    let (kp, kd) = (&p.kp, &p.kd);
    let (a_r, mismatch) = p.mismatch_force(&b)?;
    // ∂τ_ff/∂[η; v; traj] over the window, for the hold's rate and the allocation's command
    let jff = p.control_kernel(KernelId::IdealFeedforwardJacobian, &b.eta, &b.nu, &b.traj)?;
    // the noise's and the allocation's forces over the window: the step's command comes
    // from a sample inside it
    let measured = measured_forces(p, &b, &w, Some(&jff))?;
    let extra = |i: usize| -> Interval {
        [&measured.noise, &measured.saturation]
            .into_iter()
            .flatten()
            .fold(Interval::point(0.0), |acc, f| acc + f[i])
    };
    // M ṡ₀ = [J1 z]_s + Φ(Θ_d − Θ) (+ the noise's and the allocation's forces): the error
    // dynamics without the hold's error
    let j1 = model.eval_kernel_interval(
        KernelId::VirtualJacobianIdeal,
        &[
            ("eta2", &b.eta[3..6]),
            ("nu", &b.nu),
            ("kp", kp),
            ("kd", kd),
            ("params", &p.plant),
        ],
    )?;
    let z: Vec<Interval> = w.iter().map(|&x| Interval::symmetric(x)).collect();
    let force: Vec<Interval> = (0..6)
        .map(|i| dot(&j1[(6 + i) * 12..(7 + i) * 12], &z) + mismatch[i] + extra(i))
        .collect();
    let s_dot = mat_vec(&p.m_inv, &force);
    let kin = model.eval_kernel_interval(KernelId::KinematicJacobian, &[("eta2", &b.eta[3..6])])?;
    // ė = J v − η̇_d = J s − K_p e, exactly (v_r = J⁻¹(η̇_d − K_p e))
    let js = mat_vec(&kin, &z[6..12]);
    let e_dot: Vec<Interval> = (0..6).map(|i| js[i] - kp[i] * z[i]).collect();
    let nu_dot: Vec<Interval> = (0..6).map(|i| a_r[i] + s_dot[i]).collect();
    let traj_dot = p.traj.rates_over(from, t1);
    // in error coordinates, η = η_d + e: ∂τ_ff/∂η·ė + (∂τ_ff/∂η + ∂τ_ff/∂η_d)·η̇_d, so that
    // the large, cancelling parts of η̇ and η̇_d are not added as magnitudes
    let ff_rate = |i: usize| -> Interval {
        let row = &jff[i * 30..(i + 1) * 30];
        let at_fixed_error: Vec<Interval> = (0..6).map(|j| row[j] + row[12 + j]).collect();
        dot(&row[0..6], &e_dot)
            + dot(&at_fixed_error, &traj_dot[0..6])
            + dot(&row[6..12], &nu_dot)
            + dot(&row[18..30], &traj_dot[6..18])
    };
    let a: Vec<f64> = (0..6)
        .map(|i| magnitude(ff_rate(i) - kd[i] * s_dot[i]))
        .collect();
    // B = (∂τ_ff/∂v − K_D) M⁻¹, in magnitudes times h
    let hb: Vec<f64> = (0..36)
        .map(|ij| {
            let (i, j) = (ij / 6, ij % 6);
            let bij = (0..6).fold(Interval::point(0.0), |acc, l| {
                let dv = jff[i * 30 + 6 + l] - if l == i { kd[i] } else { Interval::point(0.0) };
                acc + dv * p.m_inv[l * 6 + j]
            });
            up(period * magnitude(bij))
        })
        .collect();
    Ok(HoldTerms { a, hb, measured })
}

/// The smallest bound this argument gives on `Y ≤ h|A| + h|B|(P + Y)` (`hb = h|B|`,
/// row-major), or `Err(q)` when `ρ(h|B|) < 1` is not proved (`q` its bound, `∞` for a
/// bound that is not finite). `ρ` is bounded by the
/// Collatz–Wielandt quotient `q = max_i (h|B| v)_i / v_i` at a positive `v` (a few power
/// iterations towards the Perron vector): `h|B| v ≤ q v`, so `Y ≤ (max_i c_i/v_i)/(1 − q)·v`.
fn self_bounded(a: &[f64], hb: &[f64], before: &[f64; 6], period: f64) -> Result<Vec<f64>, f64> {
    let c: Vec<f64> = (0..6)
        .map(|i| up(period * a[i] + (0..6).map(|j| up(hb[i * 6 + j] * before[j])).sum::<f64>()))
        .collect();
    if c.iter().chain(hb).any(|x| !x.is_finite()) {
        return Err(f64::INFINITY);
    }
    let apply = |v: &[f64]| -> Vec<f64> {
        (0..6)
            .map(|i| up((0..6).map(|j| up(hb[i * 6 + j] * v[j])).sum::<f64>()))
            .collect()
    };
    let mut v = vec![1.0; 6];
    for _ in 0..POWER_ITERATIONS {
        let next = apply(&v);
        let top = next.iter().copied().fold(0.0, f64::max);
        if top <= 0.0 {
            break;
        }
        // a floor keeps v positive (the quotient needs it), and the weights of weakly
        // coupled axes sensible
        v = next.iter().map(|x| (x / top).max(1e-6)).collect();
    }
    let hv = apply(&v);
    let q = (0..6).map(|i| up(hv[i] / v[i])).fold(0.0, f64::max);
    if q.is_nan() || q >= 1.0 {
        return Err(q);
    }
    let scale = up((0..6).map(|i| up(c[i] / v[i])).fold(0.0, f64::max) / (1.0 - q).next_down());
    let mut y: Vec<f64> = v.iter().map(|vi| up(scale * vi)).collect();
    for _ in 0..TIGHTENINGS {
        let next: Vec<f64> = apply(&y).iter().zip(&c).map(|(b, c)| up(b + c)).collect();
        y = y.iter().zip(next).map(|(a, b)| a.min(b)).collect();
    }
    Ok(y)
}

/// The componentwise largest candidate radius over the steps `j ≤ k` that end at or after
/// `from` (the steps a window `[from, t]` with `t` in step `k` meets).
fn hull(ws: &[Vec<f64>], grid: &[(f64, f64)], k: usize, from: f64) -> Vec<f64> {
    let mut out = ws[k].clone();
    for j in (0..k).rev() {
        if grid[j].1 < from {
            break;
        }
        for (o, w) in out.iter_mut().zip(&ws[j]) {
            *o = o.max(*w);
        }
    }
    out
}

/// The largest hold bound of the steps `j < k` that end at or after `from`.
fn window_sup(history: &[[f64; 6]], grid: &[(f64, f64)], k: usize, from: f64) -> [f64; 6] {
    let mut out = [0.0f64; 6];
    for j in (0..k).rev() {
        if grid[j].1 < from {
            break;
        }
        let h = history.get(j).copied().unwrap_or([f64::INFINITY; 6]);
        for (o, x) in out.iter_mut().zip(h) {
            *o = o.max(x);
        }
    }
    out
}

fn mat_vec(m: &[Interval], x: &[Interval]) -> Vec<Interval> {
    let n = x.len();
    (0..m.len() / n)
        .map(|i| dot(&m[i * n..(i + 1) * n], x))
        .collect()
}

fn dot(a: &[Interval], b: &[Interval]) -> Interval {
    a.iter()
        .zip(b)
        .fold(Interval::point(0.0), |acc, (x, y)| acc + *x * *y)
}
