//! Clarabel SDP programs of the certificates, and the exact re-check of their answers.
//!
//! * [`max_rate`]: maximize `λ` subject to `−S_k − λ·M ⪰ 0` for every sample `k`
//!   (`S_k` the symmetric part of the generalized Jacobian, `M` the metric).
//! * [`metric_feasible`]: is there `P ⪰ I` with `A_kᵀP + P A_k + 2λP ⪯ 0` for all `k`?
//!   Bisection on `λ` over it is the metric search.
//! * [`exact_rate`]: `min_k λ_min(L⁻¹(−S_k)L⁻ᵀ)` with `M = L Lᵀ` (Cholesky), which is
//!   the true optimum of the first program; the solver's number is never trusted alone.
//!
//! These programs *find* rates; only [`crate::verified`] *proves* them. Every solver
//! status is returned as data: an iteration limit is "unknown", never "infeasible", and an
//! infeasibility claim is re-verified from Clarabel's dual certificate
//! ([`verify_infeasibility`]) or reported as the solver's word alone.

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

/// Iteration limit of every Clarabel call unless a caller sets another.
pub const DEFAULT_MAX_ITER: u32 = 200;

fn settings(max_iter: u32) -> Result<clarabel::solver::DefaultSettings<f64>, VerifyError> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(max_iter)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .map_err(|e| VerifyError::Solver(format!("settings: {e:?}")))
}

/// Whether a status means the solver's primal answer may be used (and then re-checked).
pub fn status_usable(status: &str) -> bool {
    status == "Solved" || status == "AlmostSolved"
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
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings(DEFAULT_MAX_ITER)?)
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

/// The solver's answer to [`e_optimal_design`].
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct DesignAnswer {
    /// Weights of the candidates as returned (clipped at 0 and renormalised to sum 1).
    pub weights: Vec<f64>,
    /// The optimal `t = λ_min(Σ w_c F_c)` reported by Clarabel.
    pub t: f64,
    /// Solver status.
    pub status: String,
    /// Interior-point iterations.
    pub iterations: u32,
}

/// E-optimal experiment design: maximise `t` subject to `Σ_c w_c F_c − t I ⪰ 0`,
/// `Σ w_c = 1`, `w ≥ 0` over the weights of the candidates' information matrices `F_c`.
pub fn e_optimal_design(
    infos: &[DMatrix<f64>],
    max_iter: u32,
) -> Result<DesignAnswer, VerifyError> {
    lapack_shim::link();
    let c = infos.len();
    let n = infos.first().map_or(0, |f| f.nrows());
    let t_len = n * (n + 1) / 2;
    // rows: 1 equality, c non-negativity, one PSD block; columns: w_1..w_c, t
    let rows = 1 + c + t_len;
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(c + 1);
    for (k, f) in infos.iter().enumerate() {
        let mut col = vec![0.0; rows];
        col[0] = 1.0;
        col[1 + k] = -1.0;
        for (i, v) in svec(f).into_iter().enumerate() {
            col[1 + c + i] = -v;
        }
        cols.push(col);
    }
    let mut t_col = vec![0.0; rows];
    for (i, v) in svec(&DMatrix::identity(n, n)).into_iter().enumerate() {
        t_col[1 + c + i] = v;
    }
    cols.push(t_col);
    let a = sparse_from_dense_columns(rows, &cols);
    let mut b = vec![0.0; rows];
    b[0] = 1.0;
    let cones = [
        SupportedConeT::ZeroConeT(1),
        SupportedConeT::NonnegativeConeT(c),
        SupportedConeT::PSDTriangleConeT(n),
    ];
    let p = CscMatrix::zeros((c + 1, c + 1));
    let mut q = vec![0.0; c + 1];
    q[c] = -1.0;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings(max_iter)?)
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    let clipped: Vec<f64> = sol.x[..c].iter().map(|w| w.max(0.0)).collect();
    let total: f64 = clipped.iter().sum();
    let weights = if total > 0.0 {
        clipped.iter().map(|w| w / total).collect()
    } else {
        vec![1.0 / c.max(1) as f64; c]
    };
    Ok(DesignAnswer {
        weights,
        t: sol.x[c],
        status: status_name(sol.status),
        iterations: sol.iterations,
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

/// Result of one feasibility problem of the metric search.
#[derive(Clone, Debug, PartialEq)]
pub enum Feasibility {
    /// The solver returned a metric (`Solved` or `AlmostSolved`; re-check it before use).
    Feasible(DMatrix<f64>),
    /// The solver says infeasible; `verified` when the dual certificate was re-checked
    /// rigorously ([`verify_infeasibility`]).
    Infeasible {
        /// Whether the infeasibility was proved from the dual certificate.
        verified: bool,
    },
    /// No verdict (iteration limit, numerical trouble, `AlmostPrimalInfeasible`, …).
    Unknown,
}

/// One feasibility problem's answer with the solver's status.
#[derive(Clone, Debug, PartialEq)]
pub struct FeasibilityAnswer {
    /// What it means.
    pub verdict: Feasibility,
    /// Clarabel's status, verbatim.
    pub status: String,
    /// Interior-point iterations.
    pub iterations: u32,
}

/// Is there `I ⪯ P ⪯ c·I` with `−(A_kᵀP + P A_k + 2λP) ⪰ 0` for all `k`? `max_iter` is
/// Clarabel's iteration limit ([`DEFAULT_MAX_ITER`] normally).
pub fn metric_feasible(
    jacobians: &[DMatrix<f64>],
    lambda: f64,
    cap: f64,
    max_iter: u32,
) -> Result<FeasibilityAnswer, VerifyError> {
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
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings(max_iter)?)
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    let verdict = match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let mut pm = DMatrix::zeros(n, n);
            for (m, bm) in basis.iter().enumerate() {
                pm += bm * sol.x[m];
            }
            Feasibility::Feasible(pm)
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            // bounds on the traces of the slacks of a feasible point, cone by cone
            let nf = n as f64;
            // every bound rounded upward: n² roundings in ‖A‖_F, a few more around it
            let up = |x: f64| {
                (x * (1.0 + 4.0 * (nf * nf + 8.0) * crate::verified::UNIT_ROUNDOFF)).next_up()
            };
            let mut trace_bounds = vec![up(nf * (cap - 1.0)), up(nf * (cap - 1.0))];
            for a in jacobians {
                trace_bounds.push(up(
                    2.0 * a.norm() * nf.sqrt() * cap + 2.0 * lambda.abs() * nf * cap
                ));
            }
            let proof = InfeasibilityData {
                columns: &cols,
                b: &b,
                cone_dims: &vec![n; cones.len()],
                x_norm_bound: up(nf.sqrt() * cap),
                slack_trace_bounds: &trace_bounds,
            };
            let verified = verify_infeasibility(&proof, &sol.z);
            // a reduced-accuracy infeasibility answer counts only when its certificate is proved
            if verified || sol.status == SolverStatus::PrimalInfeasible {
                Feasibility::Infeasible { verified }
            } else {
                Feasibility::Unknown
            }
        }
        _ => Feasibility::Unknown,
    };
    Ok(FeasibilityAnswer {
        verdict,
        status: status_name(sol.status),
        iterations: sol.iterations,
    })
}

/// A sample of a loop for a metric affine in some of its states:
/// `M(ξ) = P₀ + Σₛ ξₛ·Pₛ` with `ξ` the scaled states at the sample and `ξ̇` their rates.
#[derive(Clone, Debug)]
pub struct AffineSample {
    /// The loop's Jacobian at the sample.
    pub jacobian: DMatrix<f64>,
    /// The metric's scaled states `ξₛ ∈ [−1, 1]` at the sample.
    pub xi: Vec<f64>,
    /// Their rates `ξ̇ₛ` along the loop at the sample.
    pub xi_dot: Vec<f64>,
}

/// `M(ξ) = P₀ + Σₛ ξₛ·Pₛ` for `metric = [P₀, P₁, …]`.
pub fn affine_metric_at(metric: &[DMatrix<f64>], xi: &[f64]) -> DMatrix<f64> {
    let mut m = metric[0].clone();
    for (p, x) in metric[1..].iter().zip(xi) {
        m += p * *x;
    }
    m
}

/// `Ṁ + JᵀM + MJ + 2λM` at a sample, `Ṁ = Σₛ ξ̇ₛ·Pₛ` (the contraction condition
/// with a state-dependent metric is that this is `⪯ 0`).
pub fn affine_condition(metric: &[DMatrix<f64>], s: &AffineSample, lambda: f64) -> DMatrix<f64> {
    let m = affine_metric_at(metric, &s.xi);
    let mut l = s.jacobian.transpose() * &m + &m * &s.jacobian + &m * (2.0 * lambda);
    for (p, v) in metric[1..].iter().zip(&s.xi_dot) {
        l += p * *v;
    }
    l
}

/// Is there a metric `M(ξ) = P₀ + Σₛ ξₛ·Pₛ` (`m` scaled states, `ξ ∈ [−1, 1]ᵐ`) with
/// `I ⪯ M(ξ) ⪯ c·I` at the `2ᵐ` vertices of `[−1, 1]ᵐ` (hence on the whole cube, `M`
/// being affine) and `−(Ṁ + JᵀM + MJ + 2λM) ⪰ 0` at every sample? Returns
/// `[P₀, P₁, …, Pₘ]` when the solver finds one (re-check it before use), minimising
/// `trace P₀ + Σₛ trace Sₛ` over `−Sₛ ⪯ Pₛ ⪯ Sₛ`: the least-varying metric, whose `Ṁ` and
/// slopes cost a proof least; `None` for any other status.
pub fn affine_metric_feasible(
    samples: &[AffineSample],
    m: usize,
    lambda: f64,
    cap: f64,
    max_iter: u32,
) -> Result<Option<Vec<DMatrix<f64>>>, VerifyError> {
    lapack_shim::link();
    let n = samples[0].jacobian.nrows();
    let t = n * (n + 1) / 2;
    let basis: Vec<DMatrix<f64>> = (0..t).map(|k| svec_basis(n, k)).collect();
    // column (j, k): the k-th basis matrix of P_j (j ≤ m), then of S_1 … S_m
    let unknowns = (2 * m + 1) * t;
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); unknowns];
    let mut b: Vec<f64> = Vec::new();
    let mut cones = Vec::new();
    let sv_eye = svec(&DMatrix::<f64>::identity(n, n));
    for v in 0..1usize << m {
        let coefficient = |j: usize| match j {
            0 => 1.0,
            _ if v >> (j - 1) & 1 == 1 => 1.0,
            _ => -1.0,
        };
        // M(v) − I ⪰ 0: A = −coefficient·I, b = −svec(I); then c·I − M(v) ⪰ 0
        for sign in [-1.0, 1.0] {
            for (col_index, col) in cols.iter_mut().enumerate() {
                let (j, k) = (col_index / t, col_index % t);
                let mut c = vec![0.0; t];
                if j <= m {
                    c[k] = sign * coefficient(j);
                }
                col.extend(c);
            }
            let rhs = if sign < 0.0 { -1.0 } else { cap };
            b.extend(sv_eye.iter().map(|x| rhs * x));
            cones.push(SupportedConeT::PSDTriangleConeT(n));
        }
    }
    // Sₛ ∓ Pₛ ⪰ 0: s = svec(Sₛ ∓ Pₛ) = b − A x with b = 0
    for s in 1..=m {
        for sign in [-1.0, 1.0] {
            for (col_index, col) in cols.iter_mut().enumerate() {
                let (j, k) = (col_index / t, col_index % t);
                let mut c = vec![0.0; t];
                if j == s {
                    c[k] = -sign;
                } else if j == m + s {
                    c[k] = -1.0;
                }
                col.extend(c);
            }
            b.extend(std::iter::repeat_n(0.0, t));
            cones.push(SupportedConeT::PSDTriangleConeT(n));
        }
    }
    // −L(x) ⪰ 0, L linear in the unknowns: s = −svec(L) = b − A x with A = svec(L(E)), b = 0
    for s in samples {
        let a = &s.jacobian;
        for (col_index, col) in cols.iter_mut().enumerate() {
            let (j, k) = (col_index / t, col_index % t);
            let e = &basis[k];
            let l = match j {
                _ if j > m => DMatrix::zeros(n, n),
                0 => a.transpose() * e + e * a + e * (2.0 * lambda),
                _ => {
                    (a.transpose() * e + e * a + e * (2.0 * lambda)) * s.xi[j - 1]
                        + e * s.xi_dot[j - 1]
                }
            };
            col.extend(svec(&l));
        }
        b.extend(std::iter::repeat_n(0.0, t));
        cones.push(SupportedConeT::PSDTriangleConeT(n));
    }
    let a = sparse_from_dense_columns(b.len(), &cols);
    // trace P₀ + Σ trace Sₛ
    let q: Vec<f64> = (0..unknowns)
        .map(|c| {
            let (j, k) = (c / t, c % t);
            if (j == 0 || j > m) && sv_eye[k] != 0.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let p = CscMatrix::zeros((unknowns, unknowns));
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings(max_iter)?)
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    Ok(match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Some(
            (0..=m)
                .map(|j| {
                    let mut pm = DMatrix::zeros(n, n);
                    for (k, bm) in basis.iter().enumerate() {
                        pm += bm * sol.x[j * t + k];
                    }
                    pm
                })
                .collect(),
        ),
        _ => None,
    })
}

/// The exact rate of an affine metric over samples: `min` over the samples of
/// `λ_min(L⁻¹(−(Ṁ + JᵀM + MJ)/2)L⁻ᵀ)` with `M(ξ) = LLᵀ` at each; `None` when `M` is not
/// positive definite at a sample.
pub fn exact_rate_for_affine_metric(
    metric: &[DMatrix<f64>],
    samples: &[AffineSample],
) -> Option<f64> {
    samples
        .iter()
        .map(|s| {
            let sym = affine_condition(metric, s, 0.0) * 0.5;
            let sym = (&sym + sym.transpose()) * 0.5;
            exact_rate(&[sym], &affine_metric_at(metric, &s.xi)).map(|r| r.0)
        })
        .try_fold(f64::INFINITY, |acc, r| r.map(|r| acc.min(r)))
}

/// A dual metric `W` and the gains' numerator `Y` (`K = Y·W⁻¹`).
pub type DualMetric = (DMatrix<f64>, DMatrix<f64>);

/// A control contraction metric's SDP (the dual form, Manchester & Slotine 2017, with a
/// constant metric): is there `I ⪯ W ⪯ c·I` and `Y` (`m × n`) with
/// `A_k W + W A_kᵀ + B_k Y + Yᵀ B_kᵀ + 2λW ⪯ 0` at every sample and `‖Y‖₂ ≤ g`? Then
/// `K = Y W⁻¹` (`‖K‖₂ ≤ g`) makes every `A_k + B_k K` contract at `λ` in `M = W⁻¹`.
/// Returns `(W, Y)` when the solver finds them (re-check before use), minimising
/// `trace W`; `None` otherwise.
pub fn ccm_feasible(
    a: &[DMatrix<f64>],
    b: &[DMatrix<f64>],
    lambda: f64,
    (cap, g): (f64, f64),
    max_iter: u32,
) -> Result<Option<DualMetric>, VerifyError> {
    lapack_shim::link();
    let (n, m) = (a[0].nrows(), b[0].ncols());
    let t = n * (n + 1) / 2;
    let basis: Vec<DMatrix<f64>> = (0..t).map(|k| svec_basis(n, k)).collect();
    let unit = |r: usize, c: usize| {
        let mut e = DMatrix::zeros(m, n);
        e[(r, c)] = 1.0;
        e
    };
    // unknowns: svec(W), then Y column-major
    let unknowns = t + m * n;
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); unknowns];
    let mut rhs: Vec<f64> = Vec::new();
    let mut cones = Vec::new();
    let sv_eye = svec(&DMatrix::<f64>::identity(n, n));
    // W − I ⪰ 0 and c·I − W ⪰ 0
    for sign in [-1.0, 1.0] {
        for (j, col) in cols.iter_mut().enumerate() {
            let mut c = vec![0.0; t];
            if j < t {
                c[j] = sign;
            }
            col.extend(c);
        }
        let level = if sign < 0.0 { -1.0 } else { cap };
        rhs.extend(sv_eye.iter().map(|x| level * x));
        cones.push(SupportedConeT::PSDTriangleConeT(n));
    }
    // [[g·I_m, Y], [Yᵀ, g·I_n]] ⪰ 0, i.e. ‖Y‖₂ ≤ g
    let big = m + n;
    let embed = |y: &DMatrix<f64>| {
        let mut e = DMatrix::zeros(big, big);
        for r in 0..m {
            for c in 0..n {
                e[(r, m + c)] = y[(r, c)];
                e[(m + c, r)] = y[(r, c)];
            }
        }
        e
    };
    for (j, col) in cols.iter_mut().enumerate() {
        match j < t {
            true => col.extend(vec![0.0; big * (big + 1) / 2]),
            false => col.extend(
                svec(&embed(&unit((j - t) % m, (j - t) / m)))
                    .iter()
                    .map(|v| -v),
            ),
        }
    }
    rhs.extend(svec(&(DMatrix::<f64>::identity(big, big) * g)));
    cones.push(SupportedConeT::PSDTriangleConeT(big));
    // −L ⪰ 0 at each sample, L = A W + W Aᵀ + B Y + Yᵀ Bᵀ + 2λW
    for (ak, bk) in a.iter().zip(b) {
        for (j, col) in cols.iter_mut().enumerate() {
            let l = match j < t {
                true => {
                    let e = &basis[j];
                    ak * e + e * ak.transpose() + e * (2.0 * lambda)
                }
                false => {
                    let by = bk * unit((j - t) % m, (j - t) / m);
                    &by + by.transpose()
                }
            };
            col.extend(svec(&l));
        }
        rhs.extend(std::iter::repeat_n(0.0, t));
        cones.push(SupportedConeT::PSDTriangleConeT(n));
    }
    let matrix = sparse_from_dense_columns(rhs.len(), &cols);
    let q: Vec<f64> = (0..unknowns)
        .map(|j| if j < t && sv_eye[j] != 0.0 { 1.0 } else { 0.0 })
        .collect();
    let p = CscMatrix::zeros((unknowns, unknowns));
    let mut solver = DefaultSolver::new(&p, &q, &matrix, &rhs, &cones, settings(max_iter)?)
        .map_err(|e| VerifyError::Solver(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    Ok(match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let w = unsvec(&sol.x[..t], n);
            let y = DMatrix::from_fn(m, n, |r, c| sol.x[t + c * m + r]);
            Some((w, y))
        }
        _ => None,
    })
}

/// A conic feasibility problem `s = b − A x ∈ K` (`K` a product of PSD triangle cones of
/// the given dimensions) with what is known about every feasible point: `‖x‖₂` and the
/// trace of each slack block are bounded.
pub struct InfeasibilityData<'a> {
    /// Columns of `A` (dense).
    pub columns: &'a [Vec<f64>],
    /// `b`.
    pub b: &'a [f64],
    /// Matrix size of each PSD cone, in order.
    pub cone_dims: &'a [usize],
    /// `‖x‖₂ ≤ x_norm_bound` for every feasible `x`.
    pub x_norm_bound: f64,
    /// `tr(mat(s_k)) ≤ slack_trace_bounds[k]` for every feasible point.
    pub slack_trace_bounds: &'a [f64],
}

/// Re-check a Farkas certificate `z` of primal infeasibility rigorously. For feasible `x`,
/// `s = b − Ax ∈ K`, and for `z̃_k = z_k + t_k·I ⪰ 0` (with `t_k` from a verified lower
/// bound on `λ_min(mat z_k)`) `0 ≤ ⟨z̃, s⟩ = bᵀz − (Aᵀz)ᵀx + Σ t_k tr(s_k)
/// ≤ bᵀz + ‖Aᵀz‖₂‖x‖₂ + Σ t_k tr(s_k)`. If the right-hand side, with every rounding of its
/// evaluation bounded, is negative, no feasible `x` exists.
pub fn verify_infeasibility(p: &InfeasibilityData<'_>, z: &[f64]) -> bool {
    let u = crate::verified::UNIT_ROUNDOFF;
    if z.len() != p.b.len() || z.iter().any(|x| !x.is_finite()) {
        return false;
    }
    let m = z.len();
    let g = crate::verified::gamma(m + 1);
    // bᵀz, with its rounding
    let (mut bz, mut bz_abs) = (0.0f64, 0.0f64);
    for (bi, zi) in p.b.iter().zip(z) {
        bz += bi * zi;
        bz_abs += (bi * zi).abs();
    }
    let bz_upper = bz + g * bz_abs * (1.0 + 4.0 * u);
    // ‖Aᵀz‖₂ upper bound
    let mut r2 = 0.0f64;
    for col in p.columns {
        let (mut r, mut ra) = (0.0f64, 0.0f64);
        for (ai, zi) in col.iter().zip(z) {
            r += ai * zi;
            ra += (ai * zi).abs();
        }
        let up = r.abs() + g * ra * (1.0 + 4.0 * u);
        r2 += up * up;
    }
    let r_upper = r2.sqrt() * (1.0 + 8.0 * (p.columns.len() as f64 + 2.0) * u);
    // lift each cone block into the PSD cone
    let mut lift = 0.0f64;
    let mut offset = 0;
    for (k, &n) in p.cone_dims.iter().enumerate() {
        let t = n * (n + 1) / 2;
        if offset + t > m {
            return false;
        }
        let block = unsvec(&z[offset..offset + t], n);
        offset += t;
        let Some(lb) = crate::verified::lambda_min_lower_bound(&block) else {
            return false;
        };
        // unsvec rounds the off-diagonal entries (×1/√2): the exact block is within
        // 2u·‖Z‖_F of the one tested (with a generous factor n)
        let err = 2.0 * u * block.norm() * (n as f64);
        if lb < err {
            let t_k = err - lb;
            lift += t_k
                * p.slack_trace_bounds
                    .get(k)
                    .copied()
                    .unwrap_or(f64::INFINITY);
        }
    }
    if offset != m {
        return false;
    }
    let total = bz_upper + r_upper * p.x_norm_bound * (1.0 + 4.0 * u) + lift * (1.0 + 4.0 * u);
    total.is_finite() && total < 0.0
}

/// The symmetric matrix of an `svec` (inverse of [`svec`]).
pub fn unsvec(v: &[f64], n: usize) -> DMatrix<f64> {
    let mut x = DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let e = v[svec_index(i, j)];
            if i == j {
                x[(i, i)] = e;
            } else {
                x[(i, j)] = e * std::f64::consts::FRAC_1_SQRT_2;
                x[(j, i)] = x[(i, j)];
            }
        }
    }
    x
}

/// The symmetric parts `(A_kᵀP + P A_k)/2` of the Jacobian samples under metric `P`.
pub fn metric_sym_parts(jacobians: &[DMatrix<f64>], p: &DMatrix<f64>) -> Vec<DMatrix<f64>> {
    jacobians
        .iter()
        .map(|a| 0.5 * (a.transpose() * p + p * a))
        .collect()
}

/// Exact rate of a given metric `P` over the Jacobian samples:
/// `min_k λ_min` of `−(A_kᵀP + P A_k)/2` relative to `P`.
pub fn exact_rate_for_metric(jacobians: &[DMatrix<f64>], p: &DMatrix<f64>) -> Option<f64> {
    exact_rate(&metric_sym_parts(jacobians, p), p).map(|r| r.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear loop (eigenvalues −1, −3) seen at three values of a metric state that does
    /// not move (`ξ̇ = 0`): an affine metric exists for λ below 1, none above, and what
    /// the solver returns is re-checked exactly and is ⪰ I at both ends of the `ξ` range.
    #[test]
    fn an_affine_metric_is_found_below_the_slowest_mode_and_not_above() {
        let j = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 0.0, -3.0]);
        let samples: Vec<AffineSample> = [-1.0, 0.0, 1.0]
            .iter()
            .map(|&xi| AffineSample {
                jacobian: j.clone(),
                xi: vec![xi],
                xi_dot: vec![0.0],
            })
            .collect();
        let p = affine_metric_feasible(&samples, 1, 0.5, 1e4, DEFAULT_MAX_ITER)
            .unwrap()
            .expect("a metric at 0.5");
        assert_eq!(p.len(), 2);
        let rate = exact_rate_for_affine_metric(&p, &samples).unwrap();
        assert!(rate >= 0.499, "{rate}");
        for end in [-1.0, 1.0] {
            let m = affine_metric_at(&p, &[end]);
            assert!(m.symmetric_eigenvalues().min() >= 1.0 - 1e-6, "{m}");
        }
        // the condition at a sample is −(JᵀM + MJ + 2λM) ⪰ 0 (Ṁ = 0 here)
        let q = -affine_condition(&p, &samples[2], 0.5);
        assert!(q.symmetric_eigenvalues().min() >= -1e-7);
        assert!(
            affine_metric_feasible(&samples, 1, 1.5, 1e4, DEFAULT_MAX_ITER)
                .unwrap()
                .is_none_or(|p| exact_rate_for_affine_metric(&p, &samples).unwrap() < 1.5)
        );
    }

    /// With the metric state moving (`ξ̇ ≠ 0`), `Ṁ` enters the condition: a metric that
    /// shrinks along the motion contracts the scalar loop `ẋ = 0` at a positive rate.
    #[test]
    fn the_metrics_rate_of_change_enters_the_condition() {
        let samples: Vec<AffineSample> = [-1.0, 0.0, 1.0]
            .iter()
            .map(|&xi| AffineSample {
                jacobian: DMatrix::zeros(1, 1),
                xi: vec![xi],
                xi_dot: vec![1.0],
            })
            .collect();
        // M(ξ) = 2 − ξ/2 ∈ [1.5, 2.5]: Ṁ = −1/2, rate = min over ξ of (1/2)/(2·M(ξ)) = 0.1
        let p = vec![
            DMatrix::from_element(1, 1, 2.0),
            DMatrix::from_element(1, 1, -0.5),
        ];
        let rate = exact_rate_for_affine_metric(&p, &samples).unwrap();
        assert!((rate - 0.1).abs() < 1e-12, "{rate}");
        // a constant metric cannot: J = 0 has rate 0
        let constant = [DMatrix::from_element(1, 1, 2.0)];
        let jacs: Vec<_> = samples.iter().map(|s| s.jacobian.clone()).collect();
        assert_eq!(exact_rate_for_metric(&jacs, &constant[0]), Some(0.0));
        assert!(
            affine_metric_feasible(&samples, 1, 0.05, 1e4, DEFAULT_MAX_ITER)
                .unwrap()
                .is_some()
        );
    }

    #[test]
    fn e_optimal_design_balances_two_complementary_experiments() {
        // F1 informs parameter 1, F2 parameter 2: the best mixture is half-half (t = 1),
        // a third candidate informing both a little is not worth any weight
        let f1 = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![2.0, 0.0]));
        let f2 = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.0, 2.0]));
        let f3 = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.5, 0.5]));
        let d = e_optimal_design(&[f1, f2, f3], DEFAULT_MAX_ITER).unwrap();
        assert!(status_usable(&d.status), "{}", d.status);
        assert!((d.t - 1.0).abs() < 1e-6, "{}", d.t);
        assert!((d.weights[0] - 0.5).abs() < 1e-5 && (d.weights[1] - 0.5).abs() < 1e-5);
        assert!(d.weights[2] < 1e-5, "{:?}", d.weights);
    }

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
        let c = crate::verified::proved_rate(&[s, s2], &m, exact)
            .unwrap()
            .rate;
        assert!(c <= exact && exact - c < 1e-6);
    }

    #[test]
    fn metric_search_finds_a_better_metric_than_identity() {
        // A = [[-1, 10], [0, -2]]: with P = I the rate is negative; some P gives nearly 1.
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 10.0, 0.0, -2.0]);
        let eye = DMatrix::<f64>::identity(2, 2);
        assert!(exact_rate_for_metric(std::slice::from_ref(&a), &eye).unwrap() < 0.0);
        let ans = metric_feasible(std::slice::from_ref(&a), 0.9, 1e6, DEFAULT_MAX_ITER).unwrap();
        match ans.verdict {
            Feasibility::Feasible(p) => {
                assert!(exact_rate_for_metric(std::slice::from_ref(&a), &p).unwrap() > 0.89)
            }
            other => panic!("{other:?}"),
        }
        // rate 1.1 > 1 = −max Re(eig A) is impossible for any metric: infeasible, and the
        // dual certificate proves it
        let ans = metric_feasible(std::slice::from_ref(&a), 1.1, 1e6, DEFAULT_MAX_ITER).unwrap();
        assert_eq!(ans.status, "PrimalInfeasible");
        assert_eq!(ans.verdict, Feasibility::Infeasible { verified: true });
        // two iterations are not enough for a verdict: unknown, never infeasible
        let ans = metric_feasible(&[a], 1.1, 1e6, 2).unwrap();
        assert_eq!(ans.verdict, Feasibility::Unknown, "{}", ans.status);
        assert_eq!(ans.status, "MaxIterations");
    }

    #[test]
    fn a_wrong_infeasibility_certificate_is_not_verified() {
        // s = b − A x ∈ PSD(1) with A = [1], b = [0]: x = −1 is feasible, so no z proves
        // infeasibility; z = [1] gives bᵀz = 0, Aᵀz = 1 ≠ 0
        let cols = vec![vec![1.0]];
        let data = InfeasibilityData {
            columns: &cols,
            b: &[0.0],
            cone_dims: &[1],
            x_norm_bound: 1.0,
            slack_trace_bounds: &[2.0],
        };
        assert!(!verify_infeasibility(&data, &[1.0]));
        // b = [−1], A = [0]: s = −1 is never PSD, and z = [1] proves it
        let cols = vec![vec![0.0]];
        let data = InfeasibilityData {
            columns: &cols,
            b: &[-1.0],
            cone_dims: &[1],
            x_norm_bound: 1.0,
            slack_trace_bounds: &[2.0],
        };
        assert!(verify_infeasibility(&data, &[1.0]));
        assert!(!verify_infeasibility(&data, &[-1.0]));
    }
}
