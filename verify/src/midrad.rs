//! Midpoint–radius matrix arithmetic (Rump, "Fast and parallel interval arithmetic",
//! BIT 39 (1999) 534–554): a matrix ⟨M, R⟩ stands for every real matrix `X` with
//! `|X − M| ≤ R` entrywise. Products, sums and scalings are enclosed with the rounding of
//! the floating-point midpoint covered in the radius, so a proof that holds for every
//! matrix of the enclosure holds for the exact result. Used by the closed-loop
//! certificate to form `Tᵀ·Q·T` (a congruence into the metric's coordinates) over an
//! interval Jacobian.

use nalgebra::DMatrix;

use crate::verified::{UNIT_ROUNDOFF, gamma};

/// ⟨mid, rad⟩: every matrix within `rad` of `mid`, entrywise.
#[derive(Clone, Debug)]
pub struct MidRad {
    /// Midpoint.
    pub mid: DMatrix<f64>,
    /// Radius (non-negative).
    pub rad: DMatrix<f64>,
}

/// Inflate a radius computed in floating point from `terms` non-negative roundings, so
/// that it bounds the exact value (and an underflowed product).
pub fn round_up(r: DMatrix<f64>, terms: usize) -> DMatrix<f64> {
    let f = 1.0 + 4.0 * (terms as f64 + 4.0) * UNIT_ROUNDOFF;
    let floor = terms as f64 * f64::MIN_POSITIVE;
    r.map(|x| x * f + floor)
}

impl MidRad {
    /// The exact matrix `m` (radius 0).
    pub fn point(m: DMatrix<f64>) -> MidRad {
        let rad = DMatrix::zeros(m.nrows(), m.ncols());
        MidRad { mid: m, rad }
    }

    /// `self · other`.
    pub fn mul(&self, other: &MidRad) -> MidRad {
        let mid = &self.mid * &other.mid;
        let (am, bm) = (self.mid.abs(), other.mid.abs());
        let k = self.mid.ncols();
        let rad = &am * &other.rad + &self.rad * (&bm + &other.rad) + (&am * &bm) * gamma(k);
        MidRad {
            mid,
            rad: round_up(rad, k + 3),
        }
    }

    /// `self + other`.
    pub fn add(&self, other: &MidRad) -> MidRad {
        let mid = &self.mid + &other.mid;
        let rad = &self.rad + &other.rad + mid.abs() * UNIT_ROUNDOFF;
        MidRad {
            mid,
            rad: round_up(rad, 3),
        }
    }

    /// `s · self` for a floating-point `s`.
    pub fn scale(&self, s: f64) -> MidRad {
        let mid = &self.mid * s;
        let rad = &self.rad * s.abs() + mid.abs() * UNIT_ROUNDOFF;
        MidRad {
            mid,
            rad: round_up(rad, 2),
        }
    }

    /// `s · self` for every real `s` within `s_rad` of `s_mid`.
    pub fn scale_interval(&self, s_mid: f64, s_rad: f64) -> MidRad {
        let mid = &self.mid * s_mid;
        let rad =
            &self.rad * (s_mid.abs() + s_rad) + self.mid.abs() * s_rad + mid.abs() * UNIT_ROUNDOFF;
        MidRad {
            mid,
            rad: round_up(rad, 4),
        }
    }

    /// `selfᵀ` (exact).
    pub fn transpose(&self) -> MidRad {
        MidRad {
            mid: self.mid.transpose(),
            rad: self.rad.transpose(),
        }
    }

    /// For an enclosure of a *symmetric* matrix: a symmetric midpoint and a 2-norm bound
    /// on the distance from it to every symmetric matrix of the enclosure (the radius'
    /// Frobenius norm, rounded up).
    pub fn symmetric_part(&self) -> (DMatrix<f64>, f64) {
        let sym = (&self.mid + self.mid.transpose()) * 0.5;
        // |X − sym| ≤ (R + Rᵀ)/2 for symmetric X in both ⟨M, R⟩ and ⟨Mᵀ, Rᵀ⟩, plus the
        // rounding of sym
        let rad = round_up(
            (&self.rad + self.rad.transpose()) * 0.5 + sym.abs() * (2.0 * UNIT_ROUNDOFF),
            4,
        );
        let n = rad.len() as f64;
        let norm = rad.norm() * (1.0 + 2.0 * (n + 4.0) * UNIT_ROUNDOFF);
        (sym, norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Entries `k·2⁻¹⁰·scale` with `|k| ≤ 1024` and `scale` a power of two: products and
    /// short sums of them are exact in floating point, so a member's product below is the
    /// exact one and the containment check is itself exact.
    fn random(rng: &mut rand_chacha::ChaCha8Rng, n: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(n, n, |_, _| {
            scale * f64::from(rng.gen_range(-1024i32..=1024)) / 1024.0
        })
    }

    /// Every product of members is a member of the product's enclosure (sampled members
    /// at the corners of the radii, where the bound is tight), and the sum's too.
    #[test]
    fn products_and_sums_of_members_lie_in_the_enclosure() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 5;
        for _ in 0..200 {
            let a = MidRad {
                mid: random(&mut rng, n, 8.0),
                rad: random(&mut rng, n, 0.125).abs(),
            };
            let b = MidRad {
                mid: random(&mut rng, n, 2f64.powi(-10)),
                rad: random(&mut rng, n, 2f64.powi(-17)).abs(),
            };
            let pick = |m: &MidRad, rng: &mut rand_chacha::ChaCha8Rng| {
                DMatrix::from_fn(n, n, |r, c| {
                    m.mid[(r, c)] + if rng.gen_bool(0.5) { 1.0 } else { -1.0 } * m.rad[(r, c)]
                })
            };
            let (x, y) = (pick(&a, &mut rng), pick(&b, &mut rng));
            for (enc, val) in [
                (a.mul(&b), &x * &y),
                (a.add(&a.transpose()), &x + x.transpose()),
                (b.scale(-3.0), &y * -3.0),
                // −3 ± 0.5 at its corner −3.5
                (b.scale_interval(-3.0, 0.5), &y * -3.5),
            ] {
                let gap = (&val - &enc.mid).abs() - &enc.rad;
                assert!(gap.max() <= 0.0, "{gap}");
            }
        }
        // the product of two uncertain zeros: the members' product 1·1 = 1 needs the
        // radius' cross term Aᵣ·Bᵣ (without it the radius would be 0)
        let unit = MidRad {
            mid: DMatrix::zeros(1, 1),
            rad: DMatrix::from_element(1, 1, 1.0),
        };
        assert!(unit.mul(&unit).rad[(0, 0)] >= 1.0);
    }

    #[test]
    fn the_symmetric_part_bounds_every_symmetric_member() {
        let m = MidRad {
            mid: DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.3, 2.0]),
            rad: DMatrix::from_row_slice(2, 2, &[0.1, 0.2, 0.2, 0.0]),
        };
        let (sym, bound) = m.symmetric_part();
        assert_eq!(sym[(0, 1)], sym[(1, 0)]);
        // a symmetric member: off-diagonal 0.4 is within 0.2 of both 0.5 and 0.3
        let x = DMatrix::from_row_slice(2, 2, &[1.1, 0.4, 0.4, 2.0]);
        assert!((&x - &sym).norm() <= bound);
    }
}
