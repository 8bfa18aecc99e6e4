//! Actuators of a model (`[actuators]`): the 6×n configuration matrix `T` (thrust of each
//! actuator to body forces and moments), per-actuator limits and optional first-order
//! time constants, evaluated to numbers at load time. A vehicle whose `T` does not have
//! rank 6 cannot realise an arbitrary 6-DOF `τ`; that is refused when the file is loaded.

/// Numeric actuator description.
#[derive(Clone, Debug, PartialEq)]
pub struct Actuators {
    /// Number of actuators `n`.
    pub count: usize,
    /// `T`, row-major 6×n: `τ = T u`.
    pub configuration: Vec<f64>,
    /// `[min, max]` of each actuator's command.
    pub limits: Vec<[f64; 2]>,
    /// First-order time constant of each actuator (0: instantaneous).
    pub time_constants: Vec<f64>,
    /// Weights of the weighted pseudo-inverse (larger = used less).
    pub weights: Vec<f64>,
}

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
    fn rank_of_full_and_deficient_matrices() {
        assert_eq!(numerical_rank(&[1.0, 0.0, 0.0, 1.0], 2, 2).0, 2);
        assert_eq!(numerical_rank(&[1.0, 2.0, 2.0, 4.0], 2, 2).0, 1);
        assert_eq!(numerical_rank(&[0.0; 6], 2, 3).0, 0);
        // 2×3 with a dependent row
        assert_eq!(numerical_rank(&[1.0, 2.0, 3.0, 2.0, 4.0, 6.0], 2, 3).0, 1);
    }
}
