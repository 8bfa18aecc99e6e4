//! Thrust allocation and saturation as a force in the robust tube (docs/certificates.md,
//! "Thruster saturation"). A model with `[actuators]` turns the commanded `τ` into
//! thruster commands `u = T⁺τ` (the weighted pseudo-inverse), clamps each to its limits,
//! and the plant receives `T·sat(u)`. The difference from the commanded force is
//! `d = T(sat(u) − u) + (T T⁺ − I)τ`: the excess of every saturated command mapped back,
//! plus the allocation's own residual (`T T⁺` is `I` only up to the rounding of the stored
//! `T⁺`). On each step of a candidate tube, `τ` is enclosed in error coordinates,
//! `τ = τ_ff − K_D s`, with `τ_ff` in centred form (its value at the box's centre from the
//! interval `ideal_control` and `reference_velocity`, plus `ideal_feedforward_jacobian`
//! over the box times the box's radius), plus the noise's force when the controller
//! measures with noise; `u = T⁺τ` by interval products, and `sat(u) − u ∈
//! [min(0, u_max − ū), max(0, u_min − u̲)]`. When every command's enclosure lies within its limits on every
//! step, saturation is excluded by the proof and only the residual remains.

use kernel_api::{Actuators, Interval, KernelId};

use super::search::{Problem, StateBox};
use crate::VerifyError;

/// The allocation as the tube uses it: `T`, `T⁺`, the limits (scaled as the scenario
/// scales them) and `T T⁺ − I`, all as intervals.
pub(super) struct AllocationBound {
    count: usize,
    t: Vec<Interval>,
    pinv: Vec<Interval>,
    limits: Vec<[f64; 2]>,
    residual: Vec<Interval>,
}

impl AllocationBound {
    /// The bound for `a` with its limits times `limit_scale`; `None` when the actuators
    /// have lags (a first-order lag is not a force the tube bounds) or `T W⁻¹ Tᵀ` is
    /// singular.
    pub(super) fn new(a: &Actuators, limit_scale: f64) -> Option<AllocationBound> {
        if a.time_constants.iter().any(|t| *t > 0.0) {
            return None;
        }
        let n = a.count;
        let pinv: Vec<Interval> = a
            .weighted_pseudo_inverse()?
            .into_iter()
            .map(Interval::point)
            .collect();
        let t: Vec<Interval> = a
            .configuration
            .iter()
            .copied()
            .map(Interval::point)
            .collect();
        let residual = (0..36)
            .map(|rc| {
                let (r, c) = (rc / 6, rc % 6);
                let tt = (0..n).fold(Interval::point(0.0), |acc, k| {
                    acc + t[r * n + k] * pinv[k * 6 + c]
                });
                tt - Interval::point(if r == c { 1.0 } else { 0.0 })
            })
            .collect();
        Some(AllocationBound {
            count: n,
            t,
            pinv,
            limits: a.with_limit_scale(limit_scale).limits,
            residual,
        })
    }
}

/// `τ` over `b`'s states, in error coordinates and centred: `τ = τ_ff − K_D s` with
/// `|s_i| ≤ w_{6+i}` (the candidate tube's), and
/// `τ_ff(x) ∈ τ_ff(x_c) + ∂τ_ff/∂[η; v; traj](B)·(B − x_c)` (`ideal_feedforward_jacobian`
/// over the box, `x_c` its centre), so that the large velocity feedback and the
/// correlation of `v` with `v_r(η)` are not lost to the box.
fn commanded_force(
    p: &Problem<'_>,
    b: &StateBox,
    w: &[f64],
    jff: Option<&[Interval]>,
) -> Result<Vec<Interval>, VerifyError> {
    let model = p.set.model;
    let box_: Vec<Interval> = b.eta.iter().chain(&b.nu).chain(&b.traj).copied().collect();
    let mid: Vec<Interval> = box_
        .iter()
        .map(|x| Interval::point(0.5 * (x.lo + x.hi)))
        .collect();
    let (eta_c, rest) = mid.split_at(6);
    let (nu_c, traj_c) = rest.split_at(6);
    let tau_c = p.control_kernel(KernelId::IdealControl, eta_c, nu_c, traj_c)?;
    let vr_c = model.eval_kernel_interval(
        KernelId::ReferenceVelocity,
        &[("eta", eta_c), ("traj", traj_c), ("kp", &p.kp)],
    )?;
    let computed;
    let jff = match jff {
        Some(j) => j,
        None => {
            computed =
                p.control_kernel(KernelId::IdealFeedforwardJacobian, &b.eta, &b.nu, &b.traj)?;
            &computed[..]
        }
    };
    Ok((0..6)
        .map(|i| {
            // τ_ff at the centre: τ + K_D (v − v_r) there
            let ff_c = tau_c[i] + p.kd[i] * (nu_c[i] - vr_c[i]);
            let spread = (0..30).fold(Interval::point(0.0), |acc, j| {
                acc + jff[i * 30 + j] * (box_[j] - mid[j])
            });
            ff_c + spread - p.kd[i] * Interval::symmetric(w[6 + i])
        })
        .collect())
}

/// On `b`'s states (`|s_i| ≤ w_{6+i}`), the command measured with the noise's force
/// `noise` added: the force `T·sat(T⁺τ) − τ` the allocation adds, and whether every
/// command's enclosure lies within its limits.
pub(super) fn allocation_force(
    p: &Problem<'_>,
    b: &StateBox,
    w: &[f64],
    noise: Option<&[Interval]>,
    a: &AllocationBound,
    jff: Option<&[Interval]>,
) -> Result<(Vec<Interval>, bool), VerifyError> {
    let mut tau = commanded_force(p, b, w, jff)?;
    if let Some(n) = noise {
        for (t, e) in tau.iter_mut().zip(n) {
            *t = *t + *e;
        }
    }
    let mut within = true;
    let excess: Vec<Interval> = (0..a.count)
        .map(|k| {
            let u = (0..6).fold(Interval::point(0.0), |acc, j| {
                acc + a.pinv[k * 6 + j] * tau[j]
            });
            let [lo, hi] = a.limits[k];
            // sat(u) − u is non-increasing in u
            let below = (Interval::point(hi) - Interval::point(u.hi)).lo.min(0.0);
            let above = (Interval::point(lo) - Interval::point(u.lo)).hi.max(0.0);
            if !(u.lo >= lo && u.hi <= hi) {
                within = false;
            }
            if below.is_nan() || above.is_nan() {
                Interval::ENTIRE
            } else {
                Interval::new(below, above)
            }
        })
        .collect();
    let n = a.count;
    let force = (0..6)
        .map(|r| {
            let sat = (0..n).fold(Interval::point(0.0), |acc, k| {
                acc + a.t[r * n + k] * excess[k]
            });
            (0..6).fold(sat, |acc, j| acc + a.residual[r * 6 + j] * tau[j])
        })
        .collect();
    Ok((force, within))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_allocation_residual_is_at_rounding_level_and_lags_are_refused() {
        let a = Actuators {
            count: 2,
            configuration: vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            limits: vec![[-1.0, 1.0]; 2],
            time_constants: vec![0.0; 2],
            weights: vec![1.0; 2],
        };
        // two actuators do not span six axes
        assert!(AllocationBound::new(&a, 1.0).is_none());
        let mut six = Actuators {
            count: 6,
            configuration: (0..36)
                .map(|k| if k % 7 == 0 { 2.0 } else { 0.1 })
                .collect(),
            limits: vec![[-1.0, 1.0]; 6],
            time_constants: vec![0.0; 6],
            weights: vec![1.0; 6],
        };
        let b = AllocationBound::new(&six, 2.0).unwrap();
        assert_eq!(b.limits[0], [-2.0, 2.0]);
        assert!(
            b.residual.iter().all(|r| r.magnitude() < 1e-14),
            "{:?}",
            b.residual
        );
        six.time_constants = vec![0.05; 6];
        assert!(AllocationBound::new(&six, 1.0).is_none());
    }
}
