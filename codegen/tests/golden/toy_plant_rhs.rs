// golden: toy model, kernel plant_rhs

/// Plant right-hand side `[η̇; v̇] = [J v; M⁻¹(τ − C v − D v − G − τ_c)]`.
///
/// Paper: eqs (11)-(12).
///
/// Output: 12×1 row-major `[f64; 12]`, 12 structural non-zeros.
/// Cost: 99 operations (96 arithmetic, 3 libm calls).
///
/// Inputs:
/// - `eta` (6): position and attitude `η = [x y z φ θ ψ]`
/// - `nu` (6): body velocity `v = [u v w p q r]`
/// - `tau` (6): control forces and torques `τ`
/// - `params` (4): parameter vector Θ (true values, or the estimate θ̂)
#[inline]
pub fn plant_rhs(
    eta: &[f64; 6],
    nu: &[f64; 6],
    tau: &[f64; 6],
    params: &[f64; 4],
) -> [f64; 12] {
    plant_rhs_portable(eta, nu, tau, params)
}
/// The body of [`plant_rhs`] for any CPU (always inlined).
#[doc(hidden)]
#[inline(always)]
pub fn plant_rhs_portable(
    eta: &[f64; 6],
    nu: &[f64; 6],
    tau: &[f64; 6],
    params: &[f64; 4],
) -> [f64; 12] {
    let phi = eta[3];
    let theta = eta[4];
    let psi = eta[5];
    let u = nu[0];
    let v = nu[1];
    let w = nu[2];
    let p = nu[3];
    let q = nu[4];
    let r = nu[5];
    let tau1 = tau[0];
    let tau2 = tau[1];
    let tau3 = tau[2];
    let tau4 = tau[3];
    let tau5 = tau[4];
    let tau6 = tau[5];
    let m11 = params[0];
    let inertia_rot = params[1];
    let d11 = params[2];
    let neg_wb = params[3];
    let (t0, t1) = sin_cos(psi);
    let (t2, t3) = sin_cos(theta);
    let t4 = u * t3;
    let (t5, t6) = sin_cos(phi);
    let t7 = t5 * t1;
    let t8 = t0 * t6;
    let t9 = t5 * t0;
    let t10 = t6 * t1;
    let t11 = q * t5 + r * t6;
    let t12 = 1.0 / m11;
    let t13 = neg_wb * t3;
    let t14 = 1.0 / inertia_rot;
    [
        t1 * t4 + v * (t2 * t7 - t8) + w * (t9 + t2 * t10),
        t0 * t4 + v * (t2 * t9 + t10) + w * (t2 * t8 - t7),
        t3 * (v * t5 + w * t6) - u * t2,
        p + t2 * t11 / t3,
        q * t6 - r * t5,
        t11 / t3,
        t12 * (tau1 - u * d11 * u.abs() + neg_wb * t2 + m11 * (v * r - w * q)),
        t12 * (tau2 - v * d11 * v.abs() - t5 * t13 - m11 * (u * r - w * p)),
        t12 * (tau3 - w * d11 * w.abs() - t6 * t13 + m11 * (u * q - v * p)),
        t14 * (tau4 - p * d11 * (p.abs() + 0.5)),
        t14 * (tau5 - q * d11 * (q.abs() + 0.5)),
        t14 * (tau6 - r * d11 * (r.abs() + 0.5)),
    ]
}
/// Shape `(rows, cols)` of [`plant_rhs`].
pub const PLANT_RHS_SHAPE: (usize, usize) = (12, 1);
/// Structural non-zeros `(row, col)` of [`plant_rhs`], row-major.
pub const PLANT_RHS_NONZEROS: [(usize, usize); 12] = [
    (0, 0),
    (1, 0),
    (2, 0),
    (3, 0),
    (4, 0),
    (5, 0),
    (6, 0),
    (7, 0),
    (8, 0),
    (9, 0),
    (10, 0),
    (11, 0),
];
/// Operation count of [`plant_rhs`].
pub const PLANT_RHS_OPS: usize = 99;
