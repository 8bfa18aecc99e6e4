//! Actuators of a model (`[actuators]`): the 6×n configuration matrix `T` (thrust of each
//! actuator to body forces and moments), per-actuator limits and optional first-order
//! time constants, evaluated to numbers at load time. A vehicle whose `T` does not have
//! rank 6 cannot realise an arbitrary 6-DOF `τ`; that is refused when the file is loaded.

pub use kernel_api::Actuators;

/// Numerical rank of a row-major `rows × cols` matrix by Gaussian elimination with
/// complete pivoting, with the tolerance `max(rows, cols) · ε · max |a_ij|`; also the
/// smallest pivot kept (a lower estimate of how far from rank-deficient it is).
pub fn numerical_rank(a: &[f64], rows: usize, cols: usize) -> (usize, f64) {
    let mut m = a.to_vec();
    let scale = m.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    let tol = rows.max(cols) as f64 * f64::EPSILON * scale;
    let mut rank = 0;
    let mut smallest = f64::INFINITY;
    let (mut used_r, mut used_c) = (vec![false; rows], vec![false; cols]);
    for _ in 0..rows.min(cols) {
        let mut best = (0.0, 0, 0);
        for i in (0..rows).filter(|&i| !used_r[i]) {
            for j in (0..cols).filter(|&j| !used_c[j]) {
                if m[i * cols + j].abs() > best.0 {
                    best = (m[i * cols + j].abs(), i, j);
                }
            }
        }
        let (p, pi, pj) = best;
        if p <= tol {
            break;
        }
        rank += 1;
        smallest = smallest.min(p);
        used_r[pi] = true;
        used_c[pj] = true;
        for i in (0..rows).filter(|&i| !used_r[i]) {
            let f = m[i * cols + pj] / m[pi * cols + pj];
            for j in 0..cols {
                m[i * cols + j] -= f * m[pi * cols + j];
            }
        }
    }
    (rank, if rank == 0 { 0.0 } else { smallest })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_pseudo_inverse_is_a_right_inverse_with_the_least_weighted_norm() {
        // 6 axes, 7 actuators: identity plus one redundant surge thruster
        let n = 7;
        let mut configuration = vec![0.0; 6 * n];
        for i in 0..6 {
            configuration[i * n + i] = 1.0;
        }
        configuration[6] = 1.0;
        let a = Actuators {
            count: n,
            configuration: configuration.clone(),
            limits: vec![[-1.0, 1.0]; n],
            time_constants: vec![0.0; n],
            weights: vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 3.0],
        };
        let p = a.weighted_pseudo_inverse().unwrap();
        for i in 0..6 {
            for j in 0..6 {
                let tp: f64 = (0..n)
                    .map(|k| configuration[i * n + k] * p[k * 6 + j])
                    .sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((tp - want).abs() < 1e-14, "T T⁺ ({i},{j}) = {tp}");
            }
        }
        // surge splits in inverse proportion to the weights: 3/4 and 1/4
        assert!((p[0] - 0.75).abs() < 1e-14 && (p[6 * 6] - 0.25).abs() < 1e-14);
        let mut rank_deficient = a.clone();
        rank_deficient.configuration = vec![0.0; 6 * n];
        assert!(rank_deficient.weighted_pseudo_inverse().is_none());
    }

    #[test]
    fn rank_of_full_and_deficient_matrices() {
        assert_eq!(numerical_rank(&[1.0, 0.0, 0.0, 1.0], 2, 2).0, 2);
        assert_eq!(numerical_rank(&[1.0, 2.0, 2.0, 4.0], 2, 2).0, 1);
        assert_eq!(numerical_rank(&[0.0; 6], 2, 3).0, 0);
        // 2×3 with a dependent row
        assert_eq!(numerical_rank(&[1.0, 2.0, 3.0, 2.0, 4.0, 6.0], 2, 3).0, 1);
    }
}
