//! Dense LU with partial pivoting, in place, for the integrators' Newton and W-matrices
//! (ROS34PW2, RODAS4 and Radau IIA 5 share it): factor, transpose the factors, and solve
//! with column-oriented substitution.

/// In-place LU with partial pivoting of a dense `n×n` row-major matrix; `None` if singular.
pub fn lu_factor(a: &mut [f64], n: usize, piv: &mut [usize]) -> Option<()> {
    for k in 0..n {
        let mut p = k;
        let mut best = a[k * n + k].abs();
        for i in k + 1..n {
            if a[i * n + k].abs() > best {
                best = a[i * n + k].abs();
                p = i;
            }
        }
        if best.is_nan() || best <= 0.0 || !best.is_finite() {
            return None;
        }
        piv[k] = p;
        if p != k {
            for j in 0..n {
                a.swap(p * n + j, k * n + j);
            }
        }
        let inv = 1.0 / a[k * n + k];
        // the pivot row and the rows below as separate borrows, so the row update
        // vectorises
        let (upper, lower) = a.split_at_mut((k + 1) * n);
        let pivot_row = &upper[k * n..(k + 1) * n];
        for row in lower.chunks_exact_mut(n) {
            let l = row[k] * inv;
            row[k] = l;
            if l != 0.0 {
                for (x, p) in row[k + 1..].iter_mut().zip(&pivot_row[k + 1..]) {
                    *x -= l * p;
                }
            }
        }
    }
    Some(())
}

/// Transpose a square `n×n` matrix in place (the factors of [`lu_factor`] become the
/// layout [`lu_solve_transposed`] reads).
pub fn transpose_in_place(a: &mut [f64], n: usize) {
    for i in 0..n {
        for j in i + 1..n {
            a.swap(i * n + j, j * n + i);
        }
    }
}

/// Solve `A x = b` in place with the *transposed* factors of [`lu_factor`]
/// (`lu_t[j][i] = lu[i][j]`, see [`transpose_in_place`]): column-oriented substitution,
/// so every update is a contiguous, independent `axpy` instead of a dependent dot
/// product. Forward substitution performs the same operations in the same order as
/// row-oriented substitution; back substitution subtracts in the opposite order
/// (last-bit differences; the row version is the test oracle).
pub fn lu_solve_transposed(lu_t: &[f64], n: usize, piv: &[usize], b: &mut [f64]) {
    for k in 0..n {
        if piv[k] != k {
            b.swap(k, piv[k]);
        }
    }
    for j in 0..n {
        let bj = b[j];
        let col = &lu_t[j * n..(j + 1) * n];
        for (bi, l) in b[j + 1..n].iter_mut().zip(&col[j + 1..]) {
            *bi -= l * bj;
        }
    }
    for j in (0..n).rev() {
        let col = &lu_t[j * n..(j + 1) * n];
        b[j] /= col[j];
        let bj = b[j];
        for (bi, u) in b[..j].iter_mut().zip(&col[..j]) {
            *bi -= u * bj;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Row-oriented substitution with the factors of [`lu_factor`]: the oracle of
    /// [`lu_solve_transposed`].
    fn lu_solve(lu: &[f64], n: usize, piv: &[usize], b: &mut [f64]) {
        for k in 0..n {
            if piv[k] != k {
                b.swap(k, piv[k]);
            }
        }
        for i in 0..n {
            let mut s = b[i];
            for j in 0..i {
                s -= lu[i * n + j] * b[j];
            }
            b[i] = s;
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..n {
                s -= lu[i * n + j] * b[j];
            }
            b[i] = s / lu[i * n + i];
        }
    }

    #[test]
    fn lu_solves_a_small_system() {
        let mut a = [0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let orig = a;
        let mut piv = [0; 3];
        lu_factor(&mut a, 3, &mut piv).unwrap();
        transpose_in_place(&mut a, 3);
        let mut b = [3.0, 2.0, 4.0];
        lu_solve_transposed(&a, 3, &piv, &mut b);
        for i in 0..3 {
            let r: f64 = (0..3).map(|j| orig[i * 3 + j] * b[j]).sum();
            assert!((r - [3.0, 2.0, 4.0][i]).abs() < 1e-14);
        }
        let mut s = [1.0, 2.0, 2.0, 4.0];
        assert!(lu_factor(&mut s, 2, &mut [0; 2]).is_none());
    }

    #[test]
    fn transposed_substitution_agrees_with_row_substitution() {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let n = 12;
        let mut a: Vec<f64> = (0..n * n).map(|_| next()).collect();
        let orig = a.clone();
        let mut piv = vec![0; n];
        lu_factor(&mut a, n, &mut piv).unwrap();
        let mut a_t = a.clone();
        transpose_in_place(&mut a_t, n);
        let rhs: Vec<f64> = (0..n).map(|_| next()).collect();
        let (mut x1, mut x2) = (rhs.clone(), rhs.clone());
        lu_solve(&a, n, &piv, &mut x1);
        lu_solve_transposed(&a_t, n, &piv, &mut x2);
        for i in 0..n {
            assert!(
                (x1[i] - x2[i]).abs() <= 1e-12 * (1.0 + x1[i].abs()),
                "x[{i}]"
            );
            let r: f64 = (0..n).map(|j| orig[i * n + j] * x2[j]).sum();
            assert!((r - rhs[i]).abs() < 1e-12, "residual row {i}");
        }
    }
}
