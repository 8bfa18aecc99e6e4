// golden: toy model, kernel coriolis

/// Coriolis and centripetal matrix `C(v)`.
///
/// Paper: eq (17).
///
/// Output: 6×6 row-major `[f64; 36]`, 18 structural non-zeros.
/// Cost: 12 operations (12 arithmetic, 0 libm calls).
///
/// Inputs:
/// - `nu` (6): body velocity `v = [u v w p q r]`
/// - `params` (4): parameter vector Θ (true values, or the estimate θ̂)
#[inline]
pub fn coriolis(nu: &[f64; 6], params: &[f64; 4]) -> [f64; 36] {
    coriolis_portable(nu, params)
}
/// The body of [`coriolis`] for any CPU (always inlined).
#[doc(hidden)]
#[inline(always)]
pub fn coriolis_portable(nu: &[f64; 6], params: &[f64; 4]) -> [f64; 36] {
    let u = nu[0];
    let v = nu[1];
    let w = nu[2];
    let p = nu[3];
    let q = nu[4];
    let r = nu[5];
    let m11 = params[0];
    let inertia_rot = params[1];
    let t0 = w * m11;
    let t1 = v * m11;
    let t2 = -t1;
    let t3 = -t0;
    let t4 = u * m11;
    let t5 = -t4;
    let t6 = r * inertia_rot;
    let t7 = q * inertia_rot;
    let t8 = p * inertia_rot;
    [
        0.0,
        0.0,
        0.0,
        0.0,
        t0,
        t2,
        0.0,
        0.0,
        0.0,
        t3,
        0.0,
        t4,
        0.0,
        0.0,
        0.0,
        t1,
        t5,
        0.0,
        0.0,
        t0,
        t2,
        0.0,
        t6,
        -t7,
        t3,
        0.0,
        t4,
        -t6,
        0.0,
        t8,
        t1,
        t5,
        0.0,
        t7,
        -t8,
        0.0,
    ]
}
/// Shape `(rows, cols)` of [`coriolis`].
pub const CORIOLIS_SHAPE: (usize, usize) = (6, 6);
/// Structural non-zeros `(row, col)` of [`coriolis`], row-major.
pub const CORIOLIS_NONZEROS: [(usize, usize); 18] = [
    (0, 4),
    (0, 5),
    (1, 3),
    (1, 5),
    (2, 3),
    (2, 4),
    (3, 1),
    (3, 2),
    (3, 4),
    (3, 5),
    (4, 0),
    (4, 2),
    (4, 3),
    (4, 5),
    (5, 0),
    (5, 1),
    (5, 3),
    (5, 4),
];
/// Operation count of [`coriolis`].
pub const CORIOLIS_OPS: usize = 12;
