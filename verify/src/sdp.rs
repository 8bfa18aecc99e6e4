//! Clarabel SDP programs of the certificates, and the exact re-check of their answers.
//!
//! * [`max_rate`]: maximize `λ` subject to `−S_k − λ·M ⪰ 0` for every sample `k`
//!   (`S_k` the symmetric part of the generalized Jacobian, `M` the metric).
//! * [`metric_feasible`]: is there `P ⪰ I` with `A_kᵀP + P A_k + 2λP ⪯ 0` for all `k`?
//!   Bisection on `λ` over it is the metric search.
//! * [`exact_rate`]: `min_k λ_min(L⁻¹(−S_k)L⁻ᵀ)` with `M = L Lᵀ` (Cholesky), which is
//!   the true optimum of the first program; the solver's number is never trusted alone.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;
use serde::Serialize;

use crate::VerifyError;

/// Index of `(i, j)`, `i ≤ j`, in Clarabel's `svec` (upper triangle, column-major).
fn svec_index(i: usize, j: usize) -> usize {
    j * (j + 1) / 2 + i
}

/// `svec(X)` with off-diagonal entries scaled by √2 (Clarabel's PSD triangle cone).
pub fn svec(x: &DMatrix<f64>) -> Vec<f64> {
    let n = x.nrows();
    let mut out = vec![0.0; n * (n + 1) / 2];
    for j in 0..n {
        for i in 0..=j {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            out[svec_index(i, j)] = if i == j {
                v
            } else {
                v * std::f64::consts::SQRT_2
            };
        }
    }
    out
}

fn svec_basis(n: usize, m: usize) -> DMatrix<f64> {
    // the symmetric matrix whose svec is the m-th unit vector
    let mut x = DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            if svec_index(i, j) == m {
                if i == j {
                    x[(i, i)] = 1.0;
                } else {
                    x[(i, j)] = std::f64::consts::FRAC_1_SQRT_2;
                    x[(j, i)] = std::f64::consts::FRAC_1_SQRT_2;
                }
            }
        }
    }
    x
}

/// The solver's answer to [`max_rate`].
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SdpRate {
    /// Optimal `λ` reported by Clarabel.
    pub lambda: f64,
    /// Solver status.
    pub status: String,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Seconds in the solver (timing field).
    pub solve_seconds: f64,
}

fn status_name(s: SolverStatus) -> String {
    format!("{s:?}")
}

fn sparse_from_dense_columns(rows: usize, cols: &[Vec<f64>]) -> CscMatrix<f64> {
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in cols {
        for (i, &v) in c.iter().enumerate() {
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols.len(), colptr, rowval, nzval)
}

fn settings() -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .expect("valid Clarabel settings")
}

/// Maximize `λ` with `−S_k − λ M ⪰ 0` for all samples.
pub fn max_rate(sym_parts: &[DMatrix<f64>], metric: &DMatrix<f64>) -> Result<SdpRate, VerifyError> {
    lapack_shim::link();
    let n = metric.nrows();
    let t = n * (n + 1) / 2;
    let mut b = Vec::with_capacity(t * sym_parts.len());
    let m_svec = svec(metric);
    let mut a_col = Vec::with_capacity(t * sym_parts.len());
    let mut cones = Vec::with_capacity(sym_parts.len());
    for s in sym_parts {
        b.extend(svec(&(-s)));
        a_col.extend_from_slice(&m_svec);
        cones.push(SupportedConeT::PSDTriangleConeT(n));
    }
    let rows = b.len();
    let a = sparse_from_dense_columns(rows, &[a_col]);
    let p = CscMatrix::zeros((1, 1));
    let q = [-1.0];
    let start = Instant::now();
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings())
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    Ok(SdpRate {
        lambda: sol.x[0],
        status: status_name(sol.status),
        iterations: sol.iterations,
        solve_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Exact optimum of [`max_rate`]: the smallest generalized eigenvalue of `(−S_k, M)` over
/// the samples, and the sample where it is attained. `None` if `M` is not positive definite.
pub fn exact_rate(sym_parts: &[DMatrix<f64>], metric: &DMatrix<f64>) -> Option<(f64, usize)> {
    let l = metric.clone().cholesky()?.l();
    let l_inv = l.clone().try_inverse()?;
    let mut best = (f64::INFINITY, 0);
    for (k, s) in sym_parts.iter().enumerate() {
        let g = &l_inv * (-s) * l_inv.transpose();
        let g = 0.5 * (&g + g.transpose());
        let e = g.symmetric_eigenvalues().min();
        if e < best.0 {
            best = (e, k);
        }
    }
    Some(best)
}

/// Largest `λ' ≤ λ` (rounded down) for which `−S_k − λ'M` has a Cholesky factorization at
/// every sample: a rate re-checked without the solver.
pub fn round_down_certified(
    sym_parts: &[DMatrix<f64>],
    metric: &DMatrix<f64>,
    lambda: f64,
) -> Option<f64> {
    if !lambda.is_finite() {
        return None;
    }
    let scale = lambda.abs().max(1e-12);
    for k in 0..60 {
        let lam = lambda - scale * 1e-9 * 2f64.powi(k);
        let ok = sym_parts.iter().all(|s| {
            let x = -s - metric * lam;
            let x = 0.5 * (&x + x.transpose());
            x.cholesky().is_some()
        });
        if ok {
            return Some(lam);
        }
    }
    None
}

/// Result of one feasibility problem of the metric search.
#[derive(Clone, Debug, PartialEq)]
pub enum Feasibility {
    /// A metric was found (and is returned).
    Feasible(DMatrix<f64>),
    /// Clarabel proved infeasibility.
    Infeasible,
    /// The solver stopped without a verdict.
    Inconclusive(String),
}

/// Is there `I ⪯ P ⪯ c·I` with `−(A_kᵀP + P A_k + 2λP) ⪰ 0` for all `k`?
pub fn metric_feasible(
    jacobians: &[DMatrix<f64>],
    lambda: f64,
    cap: f64,
) -> Result<Feasibility, VerifyError> {
    lapack_shim::link();
    let n = jacobians[0].nrows();
    let t = n * (n + 1) / 2;
    let basis: Vec<DMatrix<f64>> = (0..t).map(|m| svec_basis(n, m)).collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); t];
    let mut b: Vec<f64> = Vec::new();
    let mut cones = Vec::new();
    // P − I ⪰ 0: s = svec(P) − svec(I) = −(−x) − svec(I)  →  A = −I, b = −svec(I)
    let eye = DMatrix::<f64>::identity(n, n);
    let sv_eye = svec(&eye);
    for (m, col) in cols.iter_mut().enumerate() {
        let mut c = vec![0.0; t];
        c[m] = -1.0;
        col.extend(c);
    }
    b.extend(sv_eye.iter().map(|x| -x));
    cones.push(SupportedConeT::PSDTriangleConeT(n));
    // cI − P ⪰ 0
    for (m, col) in cols.iter_mut().enumerate() {
        let mut c = vec![0.0; t];
        c[m] = 1.0;
        col.extend(c);
    }
    b.extend(sv_eye.iter().map(|x| cap * x));
    cones.push(SupportedConeT::PSDTriangleConeT(n));
    // −L(P) ⪰ 0 with L(P) = AᵀP + PA + 2λP:  s = −svec(L(P)) = b − A x with A = svec(L(E_m)), b = 0
    for a in jacobians {
        for (m, col) in cols.iter_mut().enumerate() {
            let e = &basis[m];
            let l = a.transpose() * e + e * a + e * (2.0 * lambda);
            col.extend(svec(&l));
        }
        b.extend(std::iter::repeat_n(0.0, t));
        cones.push(SupportedConeT::PSDTriangleConeT(n));
    }
    let rows = b.len();
    let a = sparse_from_dense_columns(rows, &cols);
    // minimize trace(P) for a well-conditioned answer
    let q: Vec<f64> = (0..t)
        .map(|m| if sv_eye[m] != 0.0 { 1.0 } else { 0.0 })
        .collect();
    let p = CscMatrix::zeros((t, t));
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings())
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    Ok(match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let mut pm = DMatrix::zeros(n, n);
            for (m, bm) in basis.iter().enumerate() {
                pm += bm * sol.x[m];
            }
            Feasibility::Feasible(pm)
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Feasibility::Infeasible
        }
        other => Feasibility::Inconclusive(status_name(other)),
    })
}

/// Exact rate of a given metric `P` over the Jacobian samples:
/// `min_k λ_min` of `−(A_kᵀP + P A_k)/2` relative to `P`.
pub fn exact_rate_for_metric(jacobians: &[DMatrix<f64>], p: &DMatrix<f64>) -> Option<f64> {
    let syms: Vec<DMatrix<f64>> = jacobians
        .iter()
        .map(|a| 0.5 * (a.transpose() * p + p * a))
        .collect();
    exact_rate(&syms, p).map(|r| r.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svec_round_trip_and_scaling() {
        let x = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 3.0]);
        let s = svec(&x);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0], 1.0);
        assert!((s[1] - 2.0 * std::f64::consts::SQRT_2).abs() < 1e-15);
        assert_eq!(s[2], 3.0);
        let mut back = DMatrix::zeros(2, 2);
        for m in 0..3 {
            back += svec_basis(2, m) * s[m];
        }
        assert!((back - x).abs().max() < 1e-15);
    }

    #[test]
    fn max_rate_matches_the_generalized_eigenvalue() {
        // S = −diag(1, 4), M = diag(1, 2): rate = min(1/1, 4/2) = 1
        let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-1.0, -4.0]));
        let s2 = DMatrix::from_row_slice(2, 2, &[-3.0, 0.5, 0.5, -2.0]);
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 2.0]));
        let r = max_rate(&[s.clone(), s2.clone()], &m).unwrap();
        let (exact, k) = exact_rate(&[s.clone(), s2.clone()], &m).unwrap();
        assert_eq!(r.status, "Solved");
        assert!((r.lambda - exact).abs() < 1e-6, "{} vs {exact}", r.lambda);
        // second sample: eigenvalues of M^(-1/2)(−S2)M^(-1/2) = [[3, −0.5/√2], [−0.5/√2, 1]]
        assert!(
            (exact - (2.0 - 1.125f64.sqrt())).abs() < 1e-12 && k == 1,
            "{exact} at {k}"
        );
        let c = round_down_certified(&[s, s2], &m, exact).unwrap();
        assert!(c <= exact && exact - c < 1e-6);
    }

    #[test]
    fn metric_search_finds_a_better_metric_than_identity() {
        // A = [[-1, 10], [0, -2]]: with P = I the rate is negative; some P gives nearly 1.
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 10.0, 0.0, -2.0]);
        let eye = DMatrix::<f64>::identity(2, 2);
        assert!(exact_rate_for_metric(std::slice::from_ref(&a), &eye).unwrap() < 0.0);
        match metric_feasible(std::slice::from_ref(&a), 0.9, 1e6).unwrap() {
            Feasibility::Feasible(p) => {
                assert!(exact_rate_for_metric(std::slice::from_ref(&a), &p).unwrap() > 0.89)
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            metric_feasible(&[a], 1.1, 1e6).unwrap(),
            Feasibility::Infeasible
        );
    }
}
