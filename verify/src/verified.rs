//! Proofs in floating point: a verified positive-definiteness test (floating-point
//! Cholesky of `A − c·I` with a rigorous shift `c`), rigorous lower bounds on the
//! smallest eigenvalue, and the one rank tolerance used everywhere (`n·ε·σ_max`).
//!
//! # The positive-definiteness test
//! Let `A` be a symmetric matrix of floating-point numbers, `u = 2⁻⁵³` the unit round-off
//! and `γ_k = k·u / (1 − k·u)`. Form `A' = fl(A − c·I)` (only the diagonal changes, each
//! entry with one rounding: `a'_ii = (a_ii − c)(1 + δ_i)`, `|δ_i| ≤ u`) and run the
//! plain Cholesky recurrence on `A'` in IEEE double precision (round to nearest, no fused
//! multiply-add: Rust never contracts). If every pivot is positive, the computed factor
//! `R̂` satisfies `R̂ᵀR̂ = A' + ΔA` with `|ΔA| ≤ γ_{n+1}|R̂ᵀ||R̂|` (Demmel 1989; Higham,
//! *Accuracy and Stability of Numerical Algorithms*, 2nd ed., Thm 10.3), valid for any
//! order of the inner products, provided no product or quotient underflows. Then
//! - `A' + ΔA = R̂ᵀR̂ ⪰ 0`, so `λ_min(A') ≥ −‖ΔA‖₂ ≥ −γ_{n+1}‖R̂‖_F²`;
//! - the diagonal of the same identity gives `‖r̂_i‖²(1 − γ_{n+1}) ≤ a'_ii`, so
//!   `‖R̂‖_F² ≤ tr(A') / (1 − γ_{n+1})`;
//! - `A − c·I = A' − E` with `|E_ii| ≤ u/(1 − u)·|a'_ii|`.
//!
//! Hence `λ_min(A) ≥ c − γ_{n+1}/(1 − γ_{n+1})·tr(A') − u/(1 − u)·max|a'_ii|`, and `A ≻ 0`
//! whenever that right-hand side is positive. This is the argument of Rump, "Verification
//! of positive definiteness", BIT 46 (2006) 433–452, with underflow excluded by a check
//! instead of an extra term: the test refuses (returns "not proved") if any product or
//! quotient of the factorisation is not a normal number while its operands are non-zero,
//! if the error bound itself falls below `2⁻¹⁰²²/u` (its evaluation would underflow), or if
//! anything overflows. The bound itself is evaluated in floating point and then
//! inflated by `1 + 64·n·u`, which dominates the few roundings of its own evaluation.
//!
//! The matrices tested here are formed from kernel outputs (`X = −S − λ·Metric`); the
//! rounding of that formation is bounded the same way ([`lmi_is_proved`]). The kernels'
//! own rounding enters through [`Radii`]: the certificate encloses each exact matrix with
//! the generated interval kernels and adds the radius to the shift
//! ([`lmi_is_proved_within`]), so the statement proved is about the exact matrices.

use nalgebra::DMatrix;
use serde::Serialize;

/// Unit round-off of IEEE double precision, `2⁻⁵³`.
pub const UNIT_ROUNDOFF: f64 = f64::EPSILON / 2.0;

/// `γ_k = k·u / (1 − k·u)`.
pub fn gamma(k: usize) -> f64 {
    let ku = k as f64 * UNIT_ROUNDOFF;
    ku / (1.0 - ku)
}

/// How one verified test ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum PdOutcome {
    /// `A ≻ 0` is proved: `λ_min(A) ≥ lower_bound > 0`.
    Proved {
        /// A rigorous lower bound on `λ_min(A)`.
        lower_bound: f64,
    },
    /// A pivot of the shifted Cholesky was not positive: nothing is proved.
    PivotNotPositive,
    /// The shift did not exceed the rounding-error bound: nothing is proved.
    ShiftTooSmall,
    /// An intermediate underflowed or overflowed: the error model does not apply.
    OutOfRange,
}

impl PdOutcome {
    /// Whether positive definiteness was proved.
    pub fn is_proved(&self) -> bool {
        matches!(self, PdOutcome::Proved { .. })
    }
}

/// Whether a non-zero exact result `x` of a product or quotient is a normal number.
fn normal_or_exact_zero(x: f64, operands_nonzero: bool) -> bool {
    if !x.is_finite() {
        return false;
    }
    !operands_nonzero || x.is_normal()
}

fn mul_checked(a: f64, b: f64, ok: &mut bool) -> f64 {
    let p = a * b;
    *ok &= normal_or_exact_zero(p, a != 0.0 && b != 0.0);
    p
}

/// Plain Cholesky `A' = R̂ᵀR̂` (upper `R̂`, column by column) on the upper triangle of a
/// symmetric matrix: `Ok` when every pivot is positive and nothing left the normal range.
fn cholesky_runs(a: &DMatrix<f64>) -> Result<(), PdOutcome> {
    let n = a.nrows();
    let mut r = DMatrix::<f64>::zeros(n, n);
    let mut ok = true;
    for j in 0..n {
        for i in 0..j {
            let mut s = a[(i, j)];
            for k in 0..i {
                s -= mul_checked(r[(k, i)], r[(k, j)], &mut ok);
            }
            let q = s / r[(i, i)];
            ok &= normal_or_exact_zero(q, s != 0.0);
            r[(i, j)] = q;
        }
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= mul_checked(r[(k, j)], r[(k, j)], &mut ok);
        }
        if !ok {
            return Err(PdOutcome::OutOfRange);
        }
        if d.is_nan() || d <= 0.0 {
            return Err(PdOutcome::PivotNotPositive);
        }
        r[(j, j)] = d.sqrt();
    }
    if ok {
        Ok(())
    } else {
        Err(PdOutcome::OutOfRange)
    }
}

/// The error bound `γ_{n+1}/(1 − γ_{n+1})·tr(A') + u/(1 − u)·max|a'_ii|`, inflated to
/// cover its own evaluation.
fn cholesky_error_bound(shifted: &DMatrix<f64>) -> f64 {
    let n = shifted.nrows();
    let g = gamma(n + 1);
    let (mut trace, mut dmax) = (0.0f64, 0.0f64);
    for i in 0..n {
        let d = shifted[(i, i)].abs();
        trace += d;
        dmax = dmax.max(d);
    }
    let u1 = UNIT_ROUNDOFF / (1.0 - UNIT_ROUNDOFF);
    let bound = g / (1.0 - g) * trace + u1 * dmax;
    bound * (1.0 + 64.0 * (n as f64 + 2.0) * UNIT_ROUNDOFF)
}

/// Prove `A ≻ 0` for the symmetric floating-point matrix `A` (its lower and upper triangles
/// must agree; the upper one is read) by Cholesky of `A − c·I`, where `extra` is an
/// additional perturbation the caller must cover (e.g. the rounding of forming `A`):
/// positive definiteness of every matrix within `extra` of `A` in the 2-norm is proved.
pub fn prove_positive_definite(a: &DMatrix<f64>, extra: f64) -> PdOutcome {
    let n = a.nrows();
    if n == 0 || a.iter().any(|x| !x.is_finite()) || !extra.is_finite() {
        return PdOutcome::OutOfRange;
    }
    // first guess of the shift from A itself; re-checked against A' below
    let mut c = 2.0 * cholesky_error_bound(a) + 2.0 * extra;
    if c == 0.0 {
        c = f64::MIN_POSITIVE;
    }
    let mut shifted = a.clone();
    for i in 0..n {
        shifted[(i, i)] = a[(i, i)] - c;
    }
    if let Err(e) = cholesky_runs(&shifted) {
        return e;
    }
    let needed = cholesky_error_bound(&shifted) + extra;
    // the bound's own evaluation must not underflow (its relative error model would fail)
    if needed < f64::MIN_POSITIVE / UNIT_ROUNDOFF {
        return PdOutcome::OutOfRange;
    }
    if c > needed {
        // λ_min(A) ≥ c − needed, evaluated with one rounding: scale down to stay below
        PdOutcome::Proved {
            lower_bound: (c - needed) * (1.0 - 4.0 * UNIT_ROUNDOFF),
        }
    } else {
        PdOutcome::ShiftTooSmall
    }
}

/// Prove `X = −S − λ·Metric ⪰ 0` strictly (`X ≻ 0`) for the exact real `λ` and the
/// floating-point matrices `S`, `Metric`. The rounding of forming `X` in floating point is
/// bounded by `2u(|S| + |λ||Metric|)` entrywise and covered via the Frobenius norm.
pub fn lmi_is_proved(sym: &DMatrix<f64>, metric: &DMatrix<f64>, lambda: f64) -> PdOutcome {
    lmi_is_proved_within(sym, metric, lambda, 0.0, 0.0)
}

/// [`lmi_is_proved`] for every pair of exact matrices within `sym_radius` of `S` and
/// `metric_radius` of `Metric` in the 2-norm (e.g. the enclosures of the kernels that
/// computed them): `‖ΔX‖₂ ≤ sym_radius + |λ|·metric_radius` joins the verified shift.
pub fn lmi_is_proved_within(
    sym: &DMatrix<f64>,
    metric: &DMatrix<f64>,
    lambda: f64,
    sym_radius: f64,
    metric_radius: f64,
) -> PdOutcome {
    let x = lmi_matrix(sym, metric, lambda);
    let mut frob = 0.0f64;
    for (s, m) in sym.iter().zip(metric.iter()) {
        let e = 2.0 * UNIT_ROUNDOFF * (s.abs() + lambda.abs() * m.abs());
        frob += e * e;
    }
    let enclosed = (sym_radius + lambda.abs() * metric_radius) * (1.0 + 4.0 * UNIT_ROUNDOFF);
    let extra = (frob.sqrt() + enclosed) * (1.0 + 8.0 * UNIT_ROUNDOFF) + f64::MIN_POSITIVE;
    prove_positive_definite(&x, extra)
}

/// `−S − λ·Metric`, symmetrised from the upper triangle.
pub fn lmi_matrix(sym: &DMatrix<f64>, metric: &DMatrix<f64>, lambda: f64) -> DMatrix<f64> {
    let n = sym.nrows();
    DMatrix::from_fn(n, n, |i, j| {
        let (r, c) = if i <= j { (i, j) } else { (j, i) };
        -sym[(r, c)] - lambda * metric[(r, c)]
    })
}

/// The largest `λ' ≤ λ` (found by backing off geometrically from `λ`) for which every LMI
/// `−S_k − λ'·Metric ≻ 0` is proved by [`lmi_is_proved`], with the largest shift used.
/// `None` when no back-off within 60 doublings proves it.
pub fn proved_rate(
    sym_parts: &[DMatrix<f64>],
    metric: &DMatrix<f64>,
    lambda: f64,
) -> Option<ProvedRate> {
    proved_rate_within(sym_parts, &Radii::default(), metric, lambda)
}

/// How far the exact matrices may lie from the floating-point ones a proof is run on
/// (2-norm bounds; empty `sym`: zero for every matrix).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Radii {
    /// One bound per symmetric part.
    pub sym: Vec<f64>,
    /// The metric's.
    pub metric: f64,
}

/// [`proved_rate`] for every exact matrix within `radii` of the floating-point ones.
pub fn proved_rate_within(
    sym_parts: &[DMatrix<f64>],
    radii: &Radii,
    metric: &DMatrix<f64>,
    lambda: f64,
) -> Option<ProvedRate> {
    if !lambda.is_finite() || sym_parts.is_empty() {
        return None;
    }
    if !radii.sym.is_empty() && radii.sym.len() != sym_parts.len() {
        return None;
    }
    let radius = |k: usize| radii.sym.get(k).copied().unwrap_or(0.0);
    // back-off scale: the rounding level of the matrices involved
    let scale = sym_parts
        .iter()
        .map(|s| s.abs().max())
        .fold(metric.abs().max() * lambda.abs(), f64::max)
        .max(f64::MIN_POSITIVE);
    let n = metric.nrows() as f64;
    let mmin = (0..metric.nrows())
        .map(|i| metric[(i, i)])
        .fold(f64::INFINITY, f64::min)
        .max(f64::MIN_POSITIVE);
    let step0 = 4.0 * n * n * UNIT_ROUNDOFF * scale / mmin;
    for k in 0..60 {
        let back = step0 * 2f64.powi(k);
        let lam = lambda - back;
        let mut worst = f64::INFINITY;
        let all = sym_parts.iter().enumerate().all(|(k, s)| {
            match lmi_is_proved_within(s, metric, lam, radius(k), radii.metric) {
                PdOutcome::Proved { lower_bound } => {
                    worst = worst.min(lower_bound);
                    true
                }
                _ => false,
            }
        });
        if all {
            return Some(ProvedRate {
                rate: lam,
                back_off: back,
                smallest_lower_bound: worst,
                matrices: sym_parts.len(),
            });
        }
    }
    None
}

/// A rate proved by the verified test.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProvedRate {
    /// The proved rate `λ'`: `−S_k − λ'·Metric ≻ 0` for every matrix.
    pub rate: f64,
    /// `λ_found − λ'`: how far below the found value the proof needed to go.
    pub back_off: f64,
    /// Smallest rigorous lower bound on `λ_min(−S_k − λ'·Metric)` over the matrices.
    pub smallest_lower_bound: f64,
    /// Matrices proved.
    pub matrices: usize,
}

/// A rigorous lower bound on `λ_min(A)`: exact for diagonal matrices, otherwise the best
/// of a few shifts below the computed eigenvalue that the verified test proves.
pub fn lambda_min_lower_bound(a: &DMatrix<f64>) -> Option<f64> {
    let n = a.nrows();
    let diagonal = (0..n).all(|i| (0..n).all(|j| i == j || a[(i, j)] == 0.0));
    if diagonal {
        return (0..n).map(|i| a[(i, i)]).reduce(f64::min);
    }
    let est = a.clone().symmetric_eigenvalues().min();
    let scale = a.abs().max().max(f64::MIN_POSITIVE);
    for k in 0..40 {
        let c = est - scale * 1e-15 * 4f64.powi(k);
        let mut shifted = a.clone();
        for i in 0..n {
            shifted[(i, i)] -= c;
        }
        // A − cI is formed with one rounding per diagonal entry: cover it
        let extra = 2.0
            * UNIT_ROUNDOFF
            * (0..n)
                .map(|i| a[(i, i)].abs() + c.abs())
                .fold(0.0, f64::max);
        if let PdOutcome::Proved { lower_bound } = prove_positive_definite(&shifted, extra) {
            return Some(
                c + lower_bound * (1.0 - 4.0 * UNIT_ROUNDOFF) - c.abs() * 4.0 * UNIT_ROUNDOFF,
            );
        }
    }
    None
}

/// Numerical rank by SVD with the one tolerance used by `auv check` and `auv certify`:
/// singular values at most `max(rows, cols)·ε·σ_max` count as zero.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NumericalRank {
    /// Rank.
    pub rank: usize,
    /// Tolerance used (absolute).
    pub tolerance: f64,
    /// Largest singular value.
    pub sigma_max: f64,
    /// Singular values, descending.
    pub singular_values: Vec<f64>,
}

/// See [`NumericalRank`]. Also returns the right singular vectors (columns of `V`),
/// ordered like the singular values.
pub fn numerical_rank(a: &DMatrix<f64>) -> (NumericalRank, DMatrix<f64>) {
    let svd = a.clone().svd(false, true);
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&x, &y| svd.singular_values[y].total_cmp(&svd.singular_values[x]));
    let sv: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    let vt = svd.v_t.expect("requested V");
    let v = DMatrix::from_fn(a.ncols(), order.len(), |r, c| vt[(order[c], r)]);
    let sigma_max = sv.first().copied().unwrap_or(0.0);
    let tolerance = rank_tolerance(a.nrows(), a.ncols(), sigma_max);
    let rank = sv.iter().filter(|&&s| s > tolerance).count();
    (
        NumericalRank {
            rank,
            tolerance,
            sigma_max,
            singular_values: sv,
        },
        v,
    )
}

/// `max(rows, cols)·ε·σ_max`: the rank tolerance.
pub fn rank_tolerance(rows: usize, cols: usize, sigma_max: f64) -> f64 {
    rows.max(cols) as f64 * f64::EPSILON * sigma_max
}

/// An eigenvalue of a symmetric `n×n` matrix with 2-norm `norm` that lies within
/// `n·ε·norm` of zero is zero: returns the eigenvalue, or exactly `0.0` inside that band.
pub fn eigenvalue_or_zero(lambda: f64, n: usize, norm: f64) -> f64 {
    if lambda.abs() <= n as f64 * f64::EPSILON * norm.abs() {
        0.0
    } else {
        lambda
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `ac − b²` exactly, for floats in [1, 2) given by their integer mantissas
    /// (`x = m·2⁻⁵²`): the sign of the determinant of `[[a, b], [b, c]]`.
    fn exact_det_sign(a: f64, b: f64, c: f64) -> i32 {
        let m = |x: f64| (x * 2f64.powi(52)) as i128;
        let d = m(a) * m(c) - m(b) * m(b);
        d.signum() as i32
    }

    #[test]
    fn refuses_an_indefinite_matrix_on_which_naive_cholesky_succeeds() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let eps = f64::EPSILON;
        let mut found = 0;
        for _ in 0..200_000 {
            let a = 1.0 + eps * rng.gen_range(0..1u64 << 40) as f64;
            let b = 1.0 + eps * rng.gen_range(0..1u64 << 40) as f64;
            // c just below b²/a, so that ac − b² < 0 exactly
            let c = (b * b / a).max(1.0);
            for dc in -3i32..=0 {
                let c = c + dc as f64 * eps;
                if !(1.0..2.0).contains(&c) || exact_det_sign(a, b, c) >= 0 {
                    continue;
                }
                let m = DMatrix::from_row_slice(2, 2, &[a, b, b, c]);
                if m.clone().cholesky().is_some() {
                    // nalgebra's Cholesky accepts an indefinite matrix; the verified test must not
                    found += 1;
                    assert!(!prove_positive_definite(&m, 0.0).is_proved(), "{m}");
                }
            }
        }
        assert!(found > 0, "no false positive of naive Cholesky found");
    }

    #[test]
    fn proves_well_conditioned_matrices_with_a_tight_bound() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let exact = a.clone().symmetric_eigenvalues().min();
        match prove_positive_definite(&a, 0.0) {
            PdOutcome::Proved { lower_bound } => {
                assert!(lower_bound > 0.0 && lower_bound < exact)
            }
            other => panic!("{other:?}"),
        }
        let lb = lambda_min_lower_bound(&a).unwrap();
        assert!(lb <= exact && exact - lb < 1e-12, "{lb} vs {exact}");
        // a singular PSD matrix is not proved positive definite
        let s = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        assert!(!prove_positive_definite(&s, 0.0).is_proved());
        // an `extra` perturbation larger than λ_min defeats the proof
        assert!(!prove_positive_definite(&a, 2.0 * exact).is_proved());
    }

    #[test]
    fn underflow_is_refused_not_trusted() {
        let tiny = 1e-300;
        let a = DMatrix::from_row_slice(2, 2, &[tiny, 0.5 * tiny, 0.5 * tiny, tiny]);
        assert_eq!(prove_positive_definite(&a, 0.0), PdOutcome::OutOfRange);
    }

    #[test]
    fn an_enclosure_radius_joins_the_shift() {
        // −S − λ·I with S = −I: λ_min = 1 − λ; at λ = 0.5 the margin is 0.5
        let s = -DMatrix::<f64>::identity(4, 4);
        let m = DMatrix::<f64>::identity(4, 4);
        // the shift is taken as twice what it must cover, so a radius well inside proves it
        assert!(lmi_is_proved_within(&s, &m, 0.5, 0.1, 0.1).is_proved());
        // a radius of 0.5 + λ·0.1 = 0.55 exceeds the margin: refused
        assert!(!lmi_is_proved_within(&s, &m, 0.5, 0.5, 0.1).is_proved());
        // the rate backs off until the radius fits: at least 1 − λ > 0.1 + 0.1·λ
        let radii = Radii {
            sym: vec![0.1],
            metric: 0.1,
        };
        let r = proved_rate_within(std::slice::from_ref(&s), &radii, &m, 1.0).unwrap();
        assert!(r.rate < 0.9 / 1.1 && r.rate > 0.0, "{r:?}");
        // radii that do not match the matrices prove nothing
        let wrong = Radii {
            sym: vec![0.0, 0.0],
            metric: 0.0,
        };
        assert!(proved_rate_within(&[s], &wrong, &m, 0.5).is_none());
    }

    #[test]
    fn proved_rate_backs_off_below_the_exact_optimum() {
        // −S = diag(1, 4), Metric = diag(1, 2): exact rate 1
        let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-1.0, -4.0]));
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 2.0]));
        let p = proved_rate(std::slice::from_ref(&s), &m, 1.0).unwrap();
        assert!(p.rate < 1.0 && 1.0 - p.rate < 1e-12, "{p:?}");
        assert!(!lmi_is_proved(&s, &m, 1.0).is_proved());
    }

    #[test]
    fn rank_and_zero_band() {
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 2.0, 2.0, 3.0, 3.0]);
        let (r, v) = numerical_rank(&a);
        assert_eq!(r.rank, 1);
        assert!((v[(0, 1)].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!(eigenvalue_or_zero(1e-17, 22, 10.0), 0.0);
        assert_eq!(eigenvalue_or_zero(-1e-17, 22, 10.0), 0.0);
        assert_eq!(eigenvalue_or_zero(1e-6, 22, 10.0), 1e-6);
    }
}
