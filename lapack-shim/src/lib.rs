//! Fortran-ABI BLAS/LAPACK symbols for Clarabel's dense SDP code, in pure Rust.
//!
//! Clarabel 0.11's PSD cones call `dgemm dgemv dsymv dsyrk dsyr2k dpotrf dpotrs dsyevr
//! dgesdd dgesvd dgesv` through the `blas`/`lapack` crates, which only declare the
//! symbols. Every provider crate downloads sources or needs system packages, so this
//! crate exports them (`#[no_mangle] extern "C"`, trailing underscore, all arguments by
//! pointer, column-major) with faer doing the factorizations (eigen, SVD, Cholesky) and
//! plain loops doing the small BLAS products. Workspace queries (`lwork = -1`) are
//! answered. Link it by naming the crate (`use lapack_shim as _;`) or calling [`link`].
//!
//! The LAPACK routines implement only the argument combinations Clarabel uses
//! (`dsyevr` with `range = 'A'`, `jobz = 'N'|'V'`; the SVDs with `jobz`/`jobu`/`jobvt` =
//! `'S'`); any other option, or a bad dimension, returns `info = −i` for argument `i`,
//! as LAPACK does, without touching the outputs. The BLAS routines implement every
//! option of their interface.
//!
//! # Safety
//! The exported functions are called by Fortran-convention callers that pass valid
//! pointers with the LAPACK dimension contracts; they trust those contracts.

#![allow(clippy::missing_safety_doc, clippy::too_many_arguments, non_snake_case)]

use std::os::raw::{c_char, c_int};

use faer::{Mat, Side};

/// Call once (it does nothing) to make sure the linker keeps this crate's symbols.
pub fn link() {}

/// Name of the provider, for reports.
pub const PROVIDER: &str = "lapack-shim (pure Rust, faer 0.22)";

#[inline]
unsafe fn ch(p: *const c_char) -> u8 {
    unsafe { (*p as u8).to_ascii_uppercase() }
}

/// LAPACK's argument check: the first failing condition names its argument (1-based)
/// as `info = −i`.
fn first_bad(checks: &[(bool, c_int)]) -> c_int {
    checks.iter().find(|(ok, _)| !ok).map_or(0, |(_, arg)| -arg)
}

#[inline]
unsafe fn is_uplo(p: *const c_char) -> bool {
    unsafe { matches!(ch(p), b'U' | b'L') }
}

#[inline]
unsafe fn idx(p: *const c_int) -> usize {
    unsafe { (*p).max(0) as usize }
}

/// `C = α op(A) op(B) + β C`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgemm_(
    transa: *const c_char,
    transb: *const c_char,
    m: *const c_int,
    n: *const c_int,
    k: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    b: *const f64,
    ldb: *const c_int,
    beta: *const f64,
    c: *mut f64,
    ldc: *const c_int,
) {
    unsafe {
        let (ta, tb) = (ch(transa) != b'N', ch(transb) != b'N');
        let (m, n, k) = (idx(m), idx(n), idx(k));
        let (lda, ldb, ldc) = (idx(lda), idx(ldb), idx(ldc));
        let (alpha, beta) = (*alpha, *beta);
        for j in 0..n {
            for i in 0..m {
                let mut s = 0.0;
                if alpha != 0.0 {
                    for l in 0..k {
                        let av = if ta {
                            *a.add(l + i * lda)
                        } else {
                            *a.add(i + l * lda)
                        };
                        let bv = if tb {
                            *b.add(j + l * ldb)
                        } else {
                            *b.add(l + j * ldb)
                        };
                        s += av * bv;
                    }
                }
                let cij = c.add(i + j * ldc);
                *cij = alpha * s + if beta == 0.0 { 0.0 } else { beta * *cij };
            }
        }
    }
}

/// `y = α op(A) x + β y`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgemv_(
    trans: *const c_char,
    m: *const c_int,
    n: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    x: *const f64,
    incx: *const c_int,
    beta: *const f64,
    y: *mut f64,
    incy: *const c_int,
) {
    unsafe {
        let t = ch(trans) != b'N';
        let (m, n, lda) = (idx(m), idx(n), idx(lda));
        let (incx, incy) = (*incx as isize, *incy as isize);
        let (rows, cols) = if t { (n, m) } else { (m, n) };
        let xs = |l: usize| {
            *x.offset(if incx > 0 {
                l as isize * incx
            } else {
                (cols as isize - 1 - l as isize) * -incx
            })
        };
        for i in 0..rows {
            let mut s = 0.0;
            for l in 0..cols {
                let av = if t {
                    *a.add(l + i * lda)
                } else {
                    *a.add(i + l * lda)
                };
                s += av * xs(l);
            }
            let yi = y.offset(if incy > 0 {
                i as isize * incy
            } else {
                (rows as isize - 1 - i as isize) * -incy
            });
            *yi = *alpha * s + if *beta == 0.0 { 0.0 } else { *beta * *yi };
        }
    }
}

unsafe fn sym_get(a: *const f64, lda: usize, upper: bool, i: usize, j: usize) -> f64 {
    let (r, c) = if (i <= j) == upper { (i, j) } else { (j, i) };
    unsafe { *a.add(r + c * lda) }
}

/// `y = α A x + β y`, `A` symmetric stored in one triangle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dsymv_(
    uplo: *const c_char,
    n: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    x: *const f64,
    incx: *const c_int,
    beta: *const f64,
    y: *mut f64,
    incy: *const c_int,
) {
    unsafe {
        let upper = ch(uplo) == b'U';
        let (n, lda) = (idx(n), idx(lda));
        let (incx, incy) = (*incx as isize, *incy as isize);
        let xo = |l: usize| {
            if incx > 0 {
                l as isize * incx
            } else {
                (n as isize - 1 - l as isize) * -incx
            }
        };
        let yo = |l: usize| {
            if incy > 0 {
                l as isize * incy
            } else {
                (n as isize - 1 - l as isize) * -incy
            }
        };
        for i in 0..n {
            let mut s = 0.0;
            for l in 0..n {
                s += sym_get(a, lda, upper, i, l) * *x.offset(xo(l));
            }
            let yi = y.offset(yo(i));
            *yi = *alpha * s + if *beta == 0.0 { 0.0 } else { *beta * *yi };
        }
    }
}

/// `C = α A Aᵀ + β C` (or `α AᵀA + β C`), one triangle of `C` updated.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dsyrk_(
    uplo: *const c_char,
    trans: *const c_char,
    n: *const c_int,
    k: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    beta: *const f64,
    c: *mut f64,
    ldc: *const c_int,
) {
    unsafe {
        let upper = ch(uplo) == b'U';
        let t = ch(trans) != b'N';
        let (n, k, lda, ldc) = (idx(n), idx(k), idx(lda), idx(ldc));
        let at = |i: usize, l: usize| {
            if t {
                *a.add(l + i * lda)
            } else {
                *a.add(i + l * lda)
            }
        };
        for j in 0..n {
            let (lo, hi) = if upper { (0, j + 1) } else { (j, n) };
            for i in lo..hi {
                let mut s = 0.0;
                for l in 0..k {
                    s += at(i, l) * at(j, l);
                }
                let cij = c.add(i + j * ldc);
                *cij = *alpha * s + if *beta == 0.0 { 0.0 } else { *beta * *cij };
            }
        }
    }
}

/// `C = α (A Bᵀ + B Aᵀ) + β C` (or with transposes), one triangle updated.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dsyr2k_(
    uplo: *const c_char,
    trans: *const c_char,
    n: *const c_int,
    k: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    b: *const f64,
    ldb: *const c_int,
    beta: *const f64,
    c: *mut f64,
    ldc: *const c_int,
) {
    unsafe {
        let upper = ch(uplo) == b'U';
        let t = ch(trans) != b'N';
        let (n, k, lda, ldb, ldc) = (idx(n), idx(k), idx(lda), idx(ldb), idx(ldc));
        let at = |i: usize, l: usize| {
            if t {
                *a.add(l + i * lda)
            } else {
                *a.add(i + l * lda)
            }
        };
        let bt = |i: usize, l: usize| {
            if t {
                *b.add(l + i * ldb)
            } else {
                *b.add(i + l * ldb)
            }
        };
        for j in 0..n {
            let (lo, hi) = if upper { (0, j + 1) } else { (j, n) };
            for i in lo..hi {
                let mut s = 0.0;
                for l in 0..k {
                    s += at(i, l) * bt(j, l) + bt(i, l) * at(j, l);
                }
                let cij = c.add(i + j * ldc);
                *cij = *alpha * s + if *beta == 0.0 { 0.0 } else { *beta * *cij };
            }
        }
    }
}

unsafe fn read_sym(a: *const f64, n: usize, lda: usize, upper: bool) -> Mat<f64> {
    unsafe { Mat::from_fn(n, n, |i, j| sym_get(a, lda, upper, i, j)) }
}

/// Cholesky factorization `A = UᵀU` or `L Lᵀ` in place.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dpotrf_(
    uplo: *const c_char,
    n: *const c_int,
    a: *mut f64,
    lda: *const c_int,
    info: *mut c_int,
) {
    unsafe {
        *info = first_bad(&[(is_uplo(uplo), 1), (*n >= 0, 2), (*lda >= (*n).max(1), 4)]);
        if *info != 0 {
            return;
        }
        let upper = ch(uplo) == b'U';
        let (n, lda) = (idx(n), idx(lda));
        let m = read_sym(a, n, lda, upper);
        match m.llt(Side::Lower) {
            Ok(llt) => {
                let l = llt.L();
                for j in 0..n {
                    for i in j..n {
                        if upper {
                            *a.add(j + i * lda) = l[(i, j)];
                        } else {
                            *a.add(i + j * lda) = l[(i, j)];
                        }
                    }
                }
                *info = 0;
            }
            Err(_) => {
                // report the first non-positive pivot like LAPACK (1-based)
                let mut col = n;
                let mut l = vec![0.0; n * n];
                'outer: for j in 0..n {
                    let mut d = m[(j, j)];
                    for k in 0..j {
                        d -= l[j + k * n] * l[j + k * n];
                    }
                    if d.is_nan() || d <= 0.0 {
                        col = j;
                        break 'outer;
                    }
                    let d = d.sqrt();
                    l[j + j * n] = d;
                    for i in j + 1..n {
                        let mut s = m[(i, j)];
                        for k in 0..j {
                            s -= l[i + k * n] * l[j + k * n];
                        }
                        l[i + j * n] = s / d;
                    }
                }
                *info = (col + 1) as c_int;
            }
        }
    }
}

/// Solve `A X = B` with the factor from [`dpotrf_`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dpotrs_(
    uplo: *const c_char,
    n: *const c_int,
    nrhs: *const c_int,
    a: *const f64,
    lda: *const c_int,
    b: *mut f64,
    ldb: *const c_int,
    info: *mut c_int,
) {
    unsafe {
        *info = first_bad(&[
            (is_uplo(uplo), 1),
            (*n >= 0, 2),
            (*nrhs >= 0, 3),
            (*lda >= (*n).max(1), 5),
            (*ldb >= (*n).max(1), 7),
        ]);
        if *info != 0 {
            return;
        }
        let upper = ch(uplo) == b'U';
        let (n, nrhs, lda, ldb) = (idx(n), idx(nrhs), idx(lda), idx(ldb));
        // L[i][j] for i >= j
        let l = |i: usize, j: usize| {
            if upper {
                *a.add(j + i * lda)
            } else {
                *a.add(i + j * lda)
            }
        };
        for c in 0..nrhs {
            let col = b.add(c * ldb);
            for i in 0..n {
                let mut s = *col.add(i);
                for k in 0..i {
                    s -= l(i, k) * *col.add(k);
                }
                *col.add(i) = s / l(i, i);
            }
            for i in (0..n).rev() {
                let mut s = *col.add(i);
                for k in i + 1..n {
                    s -= l(k, i) * *col.add(k);
                }
                *col.add(i) = s / l(i, i);
            }
        }
        *info = 0;
    }
}

/// Symmetric eigen-decomposition (all eigenvalues, optionally vectors), ascending.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dsyevr_(
    jobz: *const c_char,
    range: *const c_char,
    uplo: *const c_char,
    n: *const c_int,
    a: *mut f64,
    lda: *const c_int,
    _vl: *const f64,
    _vu: *const f64,
    _il: *const c_int,
    _iu: *const c_int,
    _abstol: *const f64,
    m: *mut c_int,
    w: *mut f64,
    z: *mut f64,
    ldz: *const c_int,
    _isuppz: *mut c_int,
    work: *mut f64,
    lwork: *const c_int,
    iwork: *mut c_int,
    liwork: *const c_int,
    info: *mut c_int,
) {
    unsafe {
        let vectors = ch(jobz) == b'V';
        *info = first_bad(&[
            (matches!(ch(jobz), b'N' | b'V'), 1),
            // 'V' (a value interval) and 'I' (an index range) are not implemented
            (ch(range) == b'A', 2),
            (is_uplo(uplo), 3),
            (*n >= 0, 4),
            (*lda >= (*n).max(1), 6),
            (!vectors || *ldz >= (*n).max(1), 15),
        ]);
        if *info != 0 {
            return;
        }
        let nn = idx(n);
        if *lwork == -1 || *liwork == -1 {
            *work = (26 * nn.max(1)) as f64;
            *iwork = (10 * nn.max(1)) as c_int;
            *info = 0;
            return;
        }
        let upper = ch(uplo) == b'U';
        let lda = idx(lda);
        let mat = read_sym(a, nn, lda, upper);
        match mat.self_adjoint_eigen(Side::Lower) {
            Ok(e) => {
                let s = e.S().column_vector();
                let u = e.U();
                for i in 0..nn {
                    *w.add(i) = s[i];
                }
                if vectors {
                    let ldz = idx(ldz);
                    for j in 0..nn {
                        for i in 0..nn {
                            *z.add(i + j * ldz) = u[(i, j)];
                        }
                    }
                }
                *m = nn as c_int;
                *info = 0;
            }
            Err(_) => *info = 1,
        }
    }
}

unsafe fn svd_into(
    m: usize,
    n: usize,
    a: *const f64,
    lda: usize,
    s: *mut f64,
    u: *mut f64,
    ldu: usize,
    vt: *mut f64,
    ldvt: usize,
) -> c_int {
    unsafe {
        let mat = Mat::from_fn(m, n, |i, j| *a.add(i + j * lda));
        match mat.thin_svd() {
            Ok(svd) => {
                let k = m.min(n);
                let sv = svd.S().column_vector();
                let (uu, vv) = (svd.U(), svd.V());
                for i in 0..k {
                    *s.add(i) = sv[i];
                }
                for j in 0..k {
                    for i in 0..m {
                        *u.add(i + j * ldu) = uu[(i, j)];
                    }
                    for i in 0..n {
                        *vt.add(j + i * ldvt) = vv[(i, j)];
                    }
                }
                0
            }
            Err(_) => 1,
        }
    }
}

/// Argument check shared by the SVDs: `m, n ≥ 0`, `lda ≥ max(1, m)`, `ldu ≥ max(1, m)`,
/// `ldvt ≥ max(1, min(m, n))`, with the argument positions of the caller.
unsafe fn svd_dims(
    m: *const c_int,
    n: *const c_int,
    lda: *const c_int,
    ldu: *const c_int,
    ldvt: *const c_int,
    positions: [c_int; 5],
) -> [(bool, c_int); 5] {
    unsafe {
        let (mm, nn) = (*m, *n);
        [
            (mm >= 0, positions[0]),
            (nn >= 0, positions[1]),
            (*lda >= mm.max(1), positions[2]),
            (*ldu >= mm.max(1), positions[3]),
            (*ldvt >= mm.min(nn).max(1), positions[4]),
        ]
    }
}

/// Thin SVD (`jobz = 'S'`), divide-and-conquer interface.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgesdd_(
    jobz: *const c_char,
    m: *const c_int,
    n: *const c_int,
    a: *mut f64,
    lda: *const c_int,
    s: *mut f64,
    u: *mut f64,
    ldu: *const c_int,
    vt: *mut f64,
    ldvt: *const c_int,
    work: *mut f64,
    lwork: *const c_int,
    _iwork: *mut c_int,
    info: *mut c_int,
) {
    unsafe {
        let mut checks = vec![(ch(jobz) == b'S', 1)];
        checks.extend(svd_dims(m, n, lda, ldu, ldvt, [2, 3, 5, 8, 10]));
        *info = first_bad(&checks);
        if *info != 0 {
            return;
        }
        if *lwork == -1 {
            *work = (4 * idx(m).max(idx(n)).max(1) * 8) as f64;
            return;
        }
        *info = svd_into(idx(m), idx(n), a, idx(lda), s, u, idx(ldu), vt, idx(ldvt));
    }
}

/// Thin SVD (`jobu = jobvt = 'S'`), QR interface.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgesvd_(
    jobu: *const c_char,
    jobvt: *const c_char,
    m: *const c_int,
    n: *const c_int,
    a: *mut f64,
    lda: *const c_int,
    s: *mut f64,
    u: *mut f64,
    ldu: *const c_int,
    vt: *mut f64,
    ldvt: *const c_int,
    work: *mut f64,
    lwork: *const c_int,
    info: *mut c_int,
) {
    unsafe {
        let mut checks = vec![(ch(jobu) == b'S', 1), (ch(jobvt) == b'S', 2)];
        checks.extend(svd_dims(m, n, lda, ldu, ldvt, [3, 4, 6, 9, 11]));
        *info = first_bad(&checks);
        if *info != 0 {
            return;
        }
        if *lwork == -1 {
            *work = (4 * idx(m).max(idx(n)).max(1) * 8) as f64;
            return;
        }
        *info = svd_into(idx(m), idx(n), a, idx(lda), s, u, idx(ldu), vt, idx(ldvt));
    }
}

/// Solve `A X = B` by LU with partial pivoting; `A` is overwritten by its factors.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgesv_(
    n: *const c_int,
    nrhs: *const c_int,
    a: *mut f64,
    lda: *const c_int,
    ipiv: *mut c_int,
    b: *mut f64,
    ldb: *const c_int,
    info: *mut c_int,
) {
    unsafe {
        *info = first_bad(&[
            (*n >= 0, 1),
            (*nrhs >= 0, 2),
            (*lda >= (*n).max(1), 4),
            (*ldb >= (*n).max(1), 7),
        ]);
        if *info != 0 {
            return;
        }
        let (n, nrhs, lda, ldb) = (idx(n), idx(nrhs), idx(lda), idx(ldb));
        let at = |i: usize, j: usize| a.add(i + j * lda);
        for k in 0..n {
            let mut p = k;
            for i in k + 1..n {
                if (*at(i, k)).abs() > (*at(p, k)).abs() {
                    p = i;
                }
            }
            *ipiv.add(k) = (p + 1) as c_int;
            if *at(p, k) == 0.0 {
                *info = (k + 1) as c_int;
                return;
            }
            if p != k {
                for j in 0..n {
                    std::ptr::swap(at(p, j), at(k, j));
                }
                for c in 0..nrhs {
                    std::ptr::swap(b.add(p + c * ldb), b.add(k + c * ldb));
                }
            }
            for i in k + 1..n {
                let l = *at(i, k) / *at(k, k);
                *at(i, k) = l;
                for j in k + 1..n {
                    *at(i, j) -= l * *at(k, j);
                }
                for c in 0..nrhs {
                    *b.add(i + c * ldb) -= l * *b.add(k + c * ldb);
                }
            }
        }
        for c in 0..nrhs {
            for i in (0..n).rev() {
                let mut s = *b.add(i + c * ldb);
                for j in i + 1..n {
                    s -= *at(i, j) * *b.add(j + c * ldb);
                }
                *b.add(i + c * ldb) = s / *at(i, i);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(x: u8) -> c_char {
        x as c_char
    }

    #[test]
    fn gemm_matches_a_direct_product() {
        // A 2x3, B 3x2, column-major
        let a = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        let b = [7.0, 9.0, 11.0, 8.0, 10.0, 12.0];
        let mut cm = [1.0; 4];
        unsafe {
            dgemm_(
                &c(b'N'),
                &c(b'N'),
                &2,
                &2,
                &3,
                &1.0,
                a.as_ptr(),
                &2,
                b.as_ptr(),
                &3,
                &0.5,
                cm.as_mut_ptr(),
                &2,
            );
        }
        assert_eq!(cm, [58.5, 139.5, 64.5, 154.5]);
    }

    #[test]
    fn cholesky_solve_and_failure() {
        let mut a = [4.0, 2.0, 2.0, 3.0];
        let mut info = -1;
        unsafe { dpotrf_(&c(b'U'), &2, a.as_mut_ptr(), &2, &mut info) };
        assert_eq!(info, 0);
        let mut b = [2.0, 1.0];
        unsafe {
            dpotrs_(
                &c(b'U'),
                &2,
                &1,
                a.as_ptr(),
                &2,
                b.as_mut_ptr(),
                &2,
                &mut info,
            )
        };
        // [4 2; 2 3] x = [2; 1] → x = [0.5, 0]
        assert!((b[0] - 0.5).abs() < 1e-15 && b[1].abs() < 1e-15, "{b:?}");
        let mut bad = [1.0, 2.0, 2.0, 1.0];
        unsafe { dpotrf_(&c(b'L'), &2, bad.as_mut_ptr(), &2, &mut info) };
        assert_eq!(info, 2);
    }

    #[test]
    fn eigen_matches_faer_and_answers_queries() {
        let s = [
            3.0, 2.0, 4.0, 0.0, 2.0, 0.0, 2.0, 0.0, 4.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 9.0,
        ];
        let mut a = s;
        let (mut m, mut info) = (0, 0);
        let mut w = [0.0; 4];
        let mut z = [0.0; 16];
        let mut work = [0.0; 1];
        let mut iwork = [0; 1];
        let mut isuppz = [0; 8];
        unsafe {
            dsyevr_(
                &c(b'V'),
                &c(b'A'),
                &c(b'U'),
                &4,
                a.as_mut_ptr(),
                &4,
                &0.0,
                &0.0,
                &0,
                &0,
                &-1.0,
                &mut m,
                w.as_mut_ptr(),
                z.as_mut_ptr(),
                &4,
                isuppz.as_mut_ptr(),
                work.as_mut_ptr(),
                &-1,
                iwork.as_mut_ptr(),
                &-1,
                &mut info,
            );
            assert!(work[0] >= 4.0 && iwork[0] >= 4);
            let mut work = vec![0.0; work[0] as usize];
            let mut iwork = vec![0; iwork[0] as usize];
            dsyevr_(
                &c(b'V'),
                &c(b'A'),
                &c(b'U'),
                &4,
                a.as_mut_ptr(),
                &4,
                &0.0,
                &0.0,
                &0,
                &0,
                &-1.0,
                &mut m,
                w.as_mut_ptr(),
                z.as_mut_ptr(),
                &4,
                isuppz.as_mut_ptr(),
                work.as_mut_ptr(),
                &(work.len() as c_int),
                iwork.as_mut_ptr(),
                &(iwork.len() as c_int),
                &mut info,
            );
        }
        assert_eq!(info, 0);
        // eigenvalues of that matrix: -1, -1, 8, 9
        for (got, want) in w.iter().zip([-1.0, -1.0, 8.0, 9.0]) {
            assert!((got - want).abs() < 1e-12, "{w:?}");
        }
        // A z = λ z for each column
        for j in 0..4 {
            for i in 0..4 {
                let az: f64 = (0..4).map(|k| s[i + 4 * k] * z[k + 4 * j]).sum();
                assert!((az - w[j] * z[i + 4 * j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn svd_reconstructs() {
        let a0 = [1.0, 3.0, 5.0, 2.0, 4.0, 6.0]; // 3x2
        let mut a = a0;
        let mut s = [0.0; 2];
        let mut u = [0.0; 6];
        let mut vt = [0.0; 4];
        let mut work = [0.0; 64];
        let mut info = -1;
        unsafe {
            dgesdd_(
                &c(b'S'),
                &3,
                &2,
                a.as_mut_ptr(),
                &3,
                s.as_mut_ptr(),
                u.as_mut_ptr(),
                &3,
                vt.as_mut_ptr(),
                &2,
                work.as_mut_ptr(),
                &64,
                [0; 16].as_mut_ptr(),
                &mut info,
            );
        }
        assert_eq!(info, 0);
        for i in 0..3 {
            for j in 0..2 {
                let r: f64 = (0..2).map(|k| u[i + 3 * k] * s[k] * vt[k + 2 * j]).sum();
                assert!((r - a0[i + 3 * j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn options_it_does_not_implement_are_refused_with_the_argument_number() {
        let mut info = 0;
        let mut a = [4.0, 2.0, 2.0, 3.0];
        let a0 = a;
        let (mut work, mut iwork) = ([0.0; 64], [0; 32]);
        let syevr = |jobz: u8, range: u8, uplo: u8, n: c_int, a: &mut [f64; 4]| {
            let mut info = 0;
            let (mut w, mut z, mut m) = ([0.0; 2], [0.0; 4], 0);
            let (mut work, mut iwork, mut isuppz) = ([0.0; 64], [0; 32], [0; 4]);
            unsafe {
                dsyevr_(
                    &c(jobz),
                    &c(range),
                    &c(uplo),
                    &n,
                    a.as_mut_ptr(),
                    &2,
                    &0.0,
                    &1.0,
                    &1,
                    &1,
                    &0.0,
                    &mut m,
                    w.as_mut_ptr(),
                    z.as_mut_ptr(),
                    &2,
                    isuppz.as_mut_ptr(),
                    work.as_mut_ptr(),
                    &64,
                    iwork.as_mut_ptr(),
                    &32,
                    &mut info,
                )
            };
            info
        };
        assert_eq!(syevr(b'V', b'A', b'U', 2, &mut a), 0);
        let mut a = a0;
        assert_eq!(syevr(b'V', b'I', b'U', 2, &mut a), -2, "index range");
        assert_eq!(syevr(b'V', b'V', b'U', 2, &mut a), -2, "value interval");
        assert_eq!(syevr(b'X', b'A', b'U', 2, &mut a), -1);
        assert_eq!(syevr(b'N', b'A', b'Q', 2, &mut a), -3);
        assert_eq!(syevr(b'N', b'A', b'U', -1, &mut a), -4);
        assert_eq!(a, a0, "a refused call leaves its arguments alone");
        unsafe {
            let mut s = [0.0; 2];
            let (mut u, mut vt) = ([0.0; 4], [0.0; 4]);
            dgesdd_(
                &c(b'A'),
                &2,
                &2,
                a.as_mut_ptr(),
                &2,
                s.as_mut_ptr(),
                u.as_mut_ptr(),
                &2,
                vt.as_mut_ptr(),
                &2,
                work.as_mut_ptr(),
                &64,
                iwork.as_mut_ptr(),
                &mut info,
            );
            assert_eq!(info, -1, "jobz = 'A' is not implemented");
            dgesvd_(
                &c(b'S'),
                &c(b'N'),
                &2,
                &2,
                a.as_mut_ptr(),
                &2,
                s.as_mut_ptr(),
                u.as_mut_ptr(),
                &2,
                vt.as_mut_ptr(),
                &2,
                work.as_mut_ptr(),
                &64,
                &mut info,
            );
            assert_eq!(info, -2, "jobvt = 'N' is not implemented");
            dgesvd_(
                &c(b'S'),
                &c(b'S'),
                &2,
                &2,
                a.as_mut_ptr(),
                &1,
                s.as_mut_ptr(),
                u.as_mut_ptr(),
                &2,
                vt.as_mut_ptr(),
                &2,
                work.as_mut_ptr(),
                &64,
                &mut info,
            );
            assert_eq!(info, -6, "lda < m");
            dpotrf_(&c(b'X'), &2, a.as_mut_ptr(), &2, &mut info);
            assert_eq!(info, -1);
            dpotrf_(&c(b'U'), &2, a.as_mut_ptr(), &1, &mut info);
            assert_eq!(info, -4);
            let mut b = [1.0, 1.0];
            dpotrs_(
                &c(b'U'),
                &2,
                &-1,
                a.as_ptr(),
                &2,
                b.as_mut_ptr(),
                &2,
                &mut info,
            );
            assert_eq!(info, -3);
            let mut ipiv = [0; 2];
            dgesv_(
                &2,
                &1,
                a.as_mut_ptr(),
                &2,
                ipiv.as_mut_ptr(),
                b.as_mut_ptr(),
                &1,
                &mut info,
            );
            assert_eq!(info, -7);
        }
    }

    #[test]
    fn gesv_solves() {
        let mut a = [0.0, 1.0, 2.0, 1.0]; // [[0, 2], [1, 1]]
        let mut b = [4.0, 3.0];
        let mut ipiv = [0; 2];
        let mut info = -1;
        unsafe {
            dgesv_(
                &2,
                &1,
                a.as_mut_ptr(),
                &2,
                ipiv.as_mut_ptr(),
                b.as_mut_ptr(),
                &2,
                &mut info,
            )
        };
        assert_eq!(info, 0);
        assert!((b[0] - 1.0).abs() < 1e-15 && (b[1] - 2.0).abs() < 1e-15);
    }
}
