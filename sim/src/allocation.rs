//! Thrust allocation: the controller's body force and moment `τ` to actuator commands
//! `u` by the weighted pseudo-inverse `T_W⁺ = W⁻¹Tᵀ(T W⁻¹ Tᵀ)⁻¹` (the least-`uᵀWu`
//! solution of `T u = τ`, defined because the model loader requires rank `T` = 6), then
//! saturation to each actuator's limits; the plant receives `T u`.

use kernel_api::Actuators;

use crate::SimError;

/// A configured allocator.
#[derive(Clone, Debug)]
pub struct Allocation {
    /// `T`, row-major 6×n.
    t: Vec<f64>,
    /// `T_W⁺`, row-major n×6.
    pinv: Vec<f64>,
    limits: Vec<[f64; 2]>,
}

/// One allocation: the commands after saturation, and which actuators saturated.
#[derive(Clone, Debug, PartialEq)]
pub struct Allocated {
    /// Saturated commands.
    pub u: Vec<f64>,
    /// Whether each actuator hit a limit.
    pub saturated: Vec<bool>,
    /// The body force and moment the actuators produce, `T u`.
    pub applied: [f64; 6],
}

impl Allocation {
    /// Build from a model's actuators; `file` names the model in errors.
    pub fn new(a: &Actuators, file: &str) -> Result<Allocation, SimError> {
        let pinv = a
            .weighted_pseudo_inverse()
            .ok_or_else(|| SimError::Scenario {
                file: file.to_string(),
                field: "actuators.configuration".into(),
                message: "T W⁻¹ Tᵀ is singular: the actuators do not span the 6 degrees of freedom"
                    .into(),
            })?;
        Ok(Allocation {
            t: a.configuration.clone(),
            pinv,
            limits: a.limits.clone(),
        })
    }

    /// Number of actuators.
    pub fn count(&self) -> usize {
        self.limits.len()
    }

    /// `τ ↦ u`, saturated, with the force and moment actually produced.
    pub fn allocate(&self, tau: &[f64; 6]) -> Allocated {
        let n = self.count();
        let (mut u, mut saturated) = (vec![0.0; n], vec![false; n]);
        let applied = self.allocate_into(tau, &mut u, &mut saturated);
        Allocated {
            u,
            saturated,
            applied,
        }
    }

    /// [`Allocation::allocate`] into caller-owned buffers (no allocation: used in the
    /// step loop); returns `T u`.
    pub fn allocate_into(&self, tau: &[f64; 6], u: &mut [f64], saturated: &mut [bool]) -> [f64; 6] {
        let n = self.count();
        for i in 0..n {
            let x: f64 = (0..6).map(|j| self.pinv[i * 6 + j] * tau[j]).sum();
            let l = self.limits[i];
            saturated[i] = x < l[0] || x > l[1];
            u[i] = x.clamp(l[0], l[1]);
        }
        std::array::from_fn(|r| (0..n).map(|i| self.t[r * n + i] * u[i]).sum())
    }

    /// `T u`: the force and moment of actuator outputs `u`.
    pub fn apply(&self, u: &[f64]) -> [f64; 6] {
        let n = self.count();
        std::array::from_fn(|r| (0..n).map(|i| self.t[r * n + i] * u[i]).sum())
    }

    /// Largest `|τ_i|` along each body axis alone that the actuators produce without
    /// saturating (positive and negative direction: the smaller of the two).
    pub fn axis_authority(&self) -> [f64; 6] {
        let n = self.count();
        std::array::from_fn(|i| {
            let col: Vec<f64> = (0..n).map(|k| self.pinv[k * 6 + i]).collect();
            let reach = |sign: f64| {
                col.iter()
                    .zip(&self.limits)
                    .map(|(&p, l)| {
                        let p = sign * p;
                        if p > 0.0 {
                            l[1] / p
                        } else if p < 0.0 {
                            l[0] / p
                        } else {
                            f64::INFINITY
                        }
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            reach(1.0).min(reach(-1.0))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bluerov2() -> Actuators {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/bluerov2.toml");
        codegen::Model::from_file(&path)
            .unwrap()
            .actuators
            .expect("bluerov2 has thrusters")
    }

    #[test]
    fn unsaturated_allocation_reproduces_tau() {
        let a = Allocation::new(&bluerov2(), "bluerov2.toml").unwrap();
        assert_eq!(a.count(), 8);
        for k in 0..50 {
            let tau: [f64; 6] = std::array::from_fn(|i| {
                let x = ((k * 7 + i * 13) % 17) as f64 / 17.0 - 0.5;
                x * if i < 3 { 20.0 } else { 2.0 }
            });
            let r = a.allocate(&tau);
            assert!(r.saturated.iter().all(|s| !s), "{tau:?} saturated");
            for i in 0..6 {
                assert!(
                    (r.applied[i] - tau[i]).abs() < 1e-12,
                    "T pinv(T) τ ≠ τ at {i}"
                );
            }
        }
    }

    #[test]
    fn saturation_respects_every_limit() {
        let act = bluerov2();
        let a = Allocation::new(&act, "bluerov2.toml").unwrap();
        let r = a.allocate(&[500.0, -300.0, 400.0, 30.0, -20.0, 40.0]);
        assert!(r.saturated.iter().any(|s| *s));
        for (u, l) in r.u.iter().zip(&act.limits) {
            assert!(*u >= l[0] && *u <= l[1], "{u} outside {l:?}");
        }
        // authority along surge: allocating it exactly does not saturate, 1 % more does
        let surge = a.axis_authority()[0];
        assert!(surge > 50.0 && surge.is_finite(), "{surge}");
        let at = a.allocate(&[surge * 0.999, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(at.saturated.iter().all(|s| !s));
        let over = a.allocate(&[surge * 1.01, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(over.saturated.iter().any(|s| *s));
    }
}
