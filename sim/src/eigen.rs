//! Eigenvalues of small dense symmetric matrices, without allocation after the first
//! call: Householder tridiagonalisation of the lower triangle (eigenvalues only, no
//! transformation kept) and the implicit QL method with Wilkinson-type shifts (EISPACK's
//! `tred1`/`tql1`, as in Numerical Recipes' `tred2`/`tqli` without eigenvectors). Both
//! steps are backward stable, so every eigenvalue is within a small multiple of
//! `ε·‖Z‖₂` of the exact one, like LAPACK's `dsyev`.
//!
//! The recorder computes `λ_min(Z)` of the 22×22 memory on every output row; there this
//! takes about two thirds of the time of `nalgebra`'s `symmetric_eigenvalues` and a third
//! of `faer`'s (criterion group `memory_eigenvalues_22x22`, figures in `benches/README.md`).

/// Reusable workspace for [`SymmetricEigenvalues::compute`].
#[derive(Clone, Debug, Default)]
pub struct SymmetricEigenvalues {
    n: usize,
    /// Row-major copy of the matrix (lower triangle used and overwritten).
    a: Vec<f64>,
    /// Diagonal, then the eigenvalues.
    d: Vec<f64>,
    /// Sub-diagonal.
    e: Vec<f64>,
}

/// Why the QL iteration stopped without converging (not seen on finite input).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("symmetric eigenvalues: QL iteration did not converge for eigenvalue {index}")]
pub struct NoConvergence {
    /// Index of the eigenvalue being isolated.
    pub index: usize,
}

impl SymmetricEigenvalues {
    /// The eigenvalues of the symmetric `n×n` matrix whose entry `(i, j)` is
    /// `entry(i, j)` (only `j ≤ i` is read), in ascending order.
    pub fn compute(
        &mut self,
        n: usize,
        entry: impl Fn(usize, usize) -> f64,
    ) -> Result<&[f64], NoConvergence> {
        self.n = n;
        self.a.clear();
        self.a.resize(n * n, 0.0);
        for i in 0..n {
            for j in 0..=i {
                self.a[i * n + j] = entry(i, j);
            }
        }
        self.d.clear();
        self.d.resize(n, 0.0);
        self.e.clear();
        self.e.resize(n, 0.0);
        self.tridiagonalise();
        self.ql()?;
        self.d.sort_by(f64::total_cmp);
        Ok(&self.d)
    }

    /// Householder reduction of the lower triangle to tridiagonal form: `d` the diagonal,
    /// `e[i]` the entry `(i, i−1)`. Rows are traversed contiguously (the product with the
    /// symmetric leading block is formed from its lower triangle row by row).
    fn tridiagonalise(&mut self) {
        let n = self.n;
        for i in (1..n).rev() {
            let (top, rest) = self.a.split_at_mut(i * n);
            let u = &mut rest[..i];
            let (p, e_i) = self.e.split_at_mut(i);
            let scale: f64 = u.iter().map(|x| x.abs()).sum();
            if i == 1 || scale == 0.0 {
                e_i[0] = u[i - 1];
                continue;
            }
            let mut h = 0.0;
            for x in u.iter_mut() {
                *x /= scale;
                h += *x * *x;
            }
            let f = u[i - 1];
            let g = if f >= 0.0 { -h.sqrt() } else { h.sqrt() };
            e_i[0] = scale * g;
            h -= f * g;
            u[i - 1] = f - g;
            // p = A u / h (A the leading i×i block, lower triangle stored)
            p.fill(0.0);
            for j in 0..i {
                let row = &top[j * n..j * n + j + 1];
                let uj = u[j];
                let mut acc = 0.0;
                for ((r, uk), pk) in row[..j].iter().zip(&u[..j]).zip(&mut p[..j]) {
                    acc += r * uk;
                    *pk += r * uj;
                }
                p[j] += acc + row[j] * uj;
            }
            let mut f = 0.0;
            for (pj, uj) in p.iter_mut().zip(u.iter()) {
                *pj /= h;
                f += *pj * uj;
            }
            // q = p − K u with K = uᵀp / 2h, then A ← A − u qᵀ − q uᵀ
            let hh = f / (h + h);
            for (pj, uj) in p.iter_mut().zip(u.iter()) {
                *pj -= hh * uj;
            }
            for j in 0..i {
                let (uj, qj) = (u[j], p[j]);
                let row = &mut top[j * n..j * n + j + 1];
                for ((r, qk), uk) in row.iter_mut().zip(&p[..=j]).zip(&u[..=j]) {
                    *r -= uj * qk + qj * uk;
                }
            }
        }
        for i in 0..n {
            self.d[i] = self.a[i * n + i];
        }
    }

    /// Implicit QL on the tridiagonal `(d, e)`; the eigenvalues replace `d`.
    fn ql(&mut self) -> Result<(), NoConvergence> {
        let n = self.n;
        let (d, e) = (&mut self.d, &mut self.e);
        if n == 0 {
            return Ok(());
        }
        for i in 1..n {
            e[i - 1] = e[i];
        }
        e[n - 1] = 0.0;
        for l in 0..n {
            let mut iterations = 0;
            loop {
                let mut m = l;
                while m + 1 < n {
                    let dd = d[m].abs() + d[m + 1].abs();
                    if e[m].abs() <= f64::EPSILON * dd {
                        break;
                    }
                    m += 1;
                }
                if m == l {
                    break;
                }
                iterations += 1;
                if iterations > 60 {
                    return Err(NoConvergence { index: l });
                }
                let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
                let mut r = (g * g + 1.0).sqrt();
                g = d[m] - d[l] + e[l] / (g + r.copysign(g));
                let (mut s, mut c, mut p) = (1.0f64, 1.0f64, 0.0f64);
                let mut deflated = false;
                for i in (l..m).rev() {
                    let f = s * e[i];
                    let b = c * e[i];
                    r = (f * f + g * g).sqrt();
                    e[i + 1] = r;
                    if r == 0.0 {
                        // underflow: the split is found, restart on the smaller problem
                        d[i + 1] -= p;
                        e[m] = 0.0;
                        deflated = true;
                        break;
                    }
                    s = f / r;
                    c = g / r;
                    g = d[i + 1] - p;
                    r = (d[i] - g) * s + 2.0 * c * b;
                    p = s * r;
                    d[i + 1] = g + p;
                    g = c * r - b;
                }
                if deflated {
                    continue;
                }
                d[l] -= p;
                e[l] = g;
                e[m] = 0.0;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};

    fn check(z: &DMatrix<f64>) {
        let n = z.nrows();
        let mut reference: Vec<f64> = z.clone().symmetric_eigenvalues().iter().copied().collect();
        reference.sort_by(f64::total_cmp);
        let mut w = SymmetricEigenvalues::default();
        let got = w.compute(n, |i, j| z[(i, j)]).unwrap();
        let norm = reference.iter().map(|x| x.abs()).fold(0.0, f64::max);
        for (a, b) in got.iter().zip(&reference) {
            assert!(
                (a - b).abs() <= 1e-13 * norm.max(f64::MIN_POSITIVE) * n as f64,
                "n = {n}: {a} vs {b} (‖Z‖ = {norm})"
            );
        }
    }

    #[test]
    fn agrees_with_nalgebra_on_random_and_structured_matrices() {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in 1..=30 {
            // symmetric indefinite, SPD, rank-deficient (two equal columns in B)
            let a = DMatrix::<f64>::from_fn(n, n, |_, _| r.gen_range(-1.0..1.0));
            check(&(&a + a.transpose()));
            let mut b = DMatrix::<f64>::from_fn(n, n + 2, |_, _| r.gen_range(-3.0..3.0));
            check(&(&b * b.transpose()));
            if n > 1 {
                let col = b.row(0).clone_owned();
                b.set_row(1, &col);
                check(&(&b * b.transpose()));
            }
            // widely spread scales, as in the memory Z (d44 is tiny beside m22)
            let s = DMatrix::<f64>::from_fn(n, n, |i, j| {
                if i == j {
                    10f64.powi(i as i32 % 9 - 4)
                } else {
                    0.0
                }
            });
            check(&(&s * (&a + a.transpose()) * &s));
        }
        check(&DMatrix::zeros(22, 22));
        check(&DMatrix::identity(22, 22));
        let mut w = SymmetricEigenvalues::default();
        assert!(w.compute(0, |_, _| 0.0).unwrap().is_empty());
    }
}
