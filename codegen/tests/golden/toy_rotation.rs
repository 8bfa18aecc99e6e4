// golden: toy model, kernel rotation

/// Rotation `R(η₂)` from body to earth frame.
///
/// Paper: eq (14), docs/model.md reading.
///
/// Output: 3×3 row-major `[f64; 9]`, 9 structural non-zeros.
/// Cost: 20 operations (17 arithmetic, 3 libm calls).
///
/// Inputs:
/// - `eta2` (3): attitude `η₂ = [φ θ ψ]` (ZYX Euler angles)
#[inline]
pub fn rotation(eta2: &[f64; 3]) -> [f64; 9] {
    rotation_portable(eta2)
}
/// The body of [`rotation`] for any CPU (always inlined).
#[doc(hidden)]
#[inline(always)]
pub fn rotation_portable(eta2: &[f64; 3]) -> [f64; 9] {
    let phi = eta2[0];
    let theta = eta2[1];
    let psi = eta2[2];
    let (t0, t1) = sin_cos(theta);
    let (t2, t3) = sin_cos(psi);
    let (t4, t5) = sin_cos(phi);
    let t6 = t4 * t3;
    let t7 = t2 * t5;
    let t8 = t4 * t2;
    let t9 = t5 * t3;
    [
        t1 * t3,
        t0 * t6 - t7,
        t8 + t0 * t9,
        t2 * t1,
        t0 * t8 + t9,
        t0 * t7 - t6,
        -t0,
        t4 * t1,
        t5 * t1,
    ]
}
/// Shape `(rows, cols)` of [`rotation`].
pub const ROTATION_SHAPE: (usize, usize) = (3, 3);
/// Structural non-zeros `(row, col)` of [`rotation`], row-major.
pub const ROTATION_NONZEROS: [(usize, usize); 9] = [
    (0, 0),
    (0, 1),
    (0, 2),
    (1, 0),
    (1, 1),
    (1, 2),
    (2, 0),
    (2, 1),
    (2, 2),
];
/// Operation count of [`rotation`].
pub const ROTATION_OPS: usize = 20;
