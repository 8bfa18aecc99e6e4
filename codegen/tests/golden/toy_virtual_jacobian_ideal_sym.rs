// golden: toy model, kernel virtual_jacobian_ideal_sym

/// Symmetric part `(J1 + J1ᵀ)/2`; structurally `−blockdiag(K_p, D(v) + K_D)`.
///
/// Paper: eq (36).
///
/// Output: 12×12 row-major `[f64; 144]`, 12 structural non-zeros.
/// Cost: 33 operations (33 arithmetic, 0 libm calls).
///
/// Inputs:
/// - `nu` (6): body velocity `v = [u v w p q r]`
/// - `kp` (6): diagonal of the position gain `K_p`
/// - `kd` (6): diagonal of the velocity gain `K_D`
/// - `params` (4): parameter vector Θ (true values, or the estimate θ̂)
#[inline]
pub fn virtual_jacobian_ideal_sym(
    nu: &[f64; 6],
    kp: &[f64; 6],
    kd: &[f64; 6],
    params: &[f64; 4],
) -> [f64; 144] {
    virtual_jacobian_ideal_sym_portable(nu, kp, kd, params)
}
/// The body of [`virtual_jacobian_ideal_sym`] for any CPU (always inlined).
#[doc(hidden)]
#[inline(always)]
pub fn virtual_jacobian_ideal_sym_portable(
    nu: &[f64; 6],
    kp: &[f64; 6],
    kd: &[f64; 6],
    params: &[f64; 4],
) -> [f64; 144] {
    let u = nu[0];
    let v = nu[1];
    let w = nu[2];
    let p = nu[3];
    let q = nu[4];
    let r = nu[5];
    let kp_x = kp[0];
    let kp_y = kp[1];
    let kp_z = kp[2];
    let kp_phi = kp[3];
    let kp_theta = kp[4];
    let kp_psi = kp[5];
    let kd_u = kd[0];
    let kd_v = kd[1];
    let kd_w = kd[2];
    let kd_p = kd[3];
    let kd_q = kd[4];
    let kd_r = kd[5];
    let d11 = params[2];
    [
        -kp_x,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kp_y,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kp_z,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kp_phi,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kp_theta,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kp_psi,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_u - d11 * u.abs(),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_v - d11 * v.abs(),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_w - d11 * w.abs(),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_p - d11 * (p.abs() + 0.5),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_q - d11 * (q.abs() + 0.5),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        -kd_r - d11 * (r.abs() + 0.5),
    ]
}
/// Shape `(rows, cols)` of [`virtual_jacobian_ideal_sym`].
pub const VIRTUAL_JACOBIAN_IDEAL_SYM_SHAPE: (usize, usize) = (12, 12);
/// Structural non-zeros `(row, col)` of [`virtual_jacobian_ideal_sym`], row-major.
pub const VIRTUAL_JACOBIAN_IDEAL_SYM_NONZEROS: [(usize, usize); 12] = [
    (0, 0),
    (1, 1),
    (2, 2),
    (3, 3),
    (4, 4),
    (5, 5),
    (6, 6),
    (7, 7),
    (8, 8),
    (9, 9),
    (10, 10),
    (11, 11),
];
/// Operation count of [`virtual_jacobian_ideal_sym`].
pub const VIRTUAL_JACOBIAN_IDEAL_SYM_OPS: usize = 33;
