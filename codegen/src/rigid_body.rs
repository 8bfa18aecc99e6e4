//! Rigid-body building blocks of a model, derived symbolically so that a model file can
//! state physics instead of typing matrices (Fossen 2021, ch. 3–4):
//!
//! - `M_RB = H(r_g)ᵀ diag(m I₃, I_g) H(r_g)` with `H(r) = [I₃ S(r)ᵀ; 0 I₃]`
//!   (the parallel-axis transform to the body origin), i.e.
//!   `[m I₃, −m S(r_g); m S(r_g), I_g − m S(r_g)²]`;
//! - the Coriolis–centripetal matrix of any symmetric `M`:
//!   `C(ν) = [0, −S(M₁₁ν₁ + M₁₂ν₂); −S(M₁₁ν₁ + M₁₂ν₂), −S(M₂₁ν₁ + M₂₂ν₂)]`;
//! - the restoring forces of weight `W` at `r_g` and buoyancy `B` at `r_b`:
//!   `g(η) = −[f_g + f_b; r_g × f_g + r_b × f_b]`, `f_g = Rᵀ(0, 0, W)`, `f_b = −Rᵀ(0, 0, B)`;
//! - `M⁻¹` of a symmetric positive-definite `M` by a symbolic LDLᵀ factorisation, which
//!   keeps every structural zero (a diagonal `M` gives the six reciprocals).
//!
//! Matrices are row-major `Vec<NodeId>`.

use crate::expr::{Arena, NodeId};

/// `S(a)` with `S(a) b = a × b`, row-major 3×3.
pub fn skew(a: &mut Arena, v: &[NodeId]) -> Vec<NodeId> {
    let z = a.zero();
    let n = |a: &mut Arena, x: NodeId| a.neg(x);
    let (nx, ny, nz) = (n(a, v[0]), n(a, v[1]), n(a, v[2]));
    vec![z, nz, v[1], v[2], z, nx, ny, v[0], z]
}

fn matmul(a: &mut Arena, x: &[NodeId], y: &[NodeId], n: usize) -> Vec<NodeId> {
    let mut out = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let mut s = a.zero();
            for k in 0..n {
                let p = a.mul(x[i * n + k], y[k * n + j]);
                s = a.add(s, p);
            }
            out.push(s);
        }
    }
    out
}

fn matvec(a: &mut Arena, m: &[NodeId], v: &[NodeId]) -> Vec<NodeId> {
    let n = v.len();
    (0..m.len() / n)
        .map(|i| {
            let mut s = a.zero();
            for (j, &x) in v.iter().enumerate() {
                let p = a.mul(m[i * n + j], x);
                s = a.add(s, p);
            }
            s
        })
        .collect()
}

fn cross(a: &mut Arena, x: &[NodeId], y: &[NodeId]) -> Vec<NodeId> {
    let s = skew(a, x);
    matvec(a, &s, y)
}

/// `M_RB` about the body origin from the mass, the centre of gravity `r_g` and the 3×3
/// inertia `I_g` about the centre of gravity (row-major).
pub fn rigid_body_inertia(
    a: &mut Arena,
    mass: NodeId,
    r_g: &[NodeId],
    inertia_cg: &[NodeId],
) -> Vec<NodeId> {
    let s = skew(a, r_g);
    let s2 = matmul(a, &s, &s, 3);
    let z = a.zero();
    let mut m = vec![z; 36];
    for i in 0..3 {
        m[i * 6 + i] = mass;
        for j in 0..3 {
            let ms = a.mul(mass, s[i * 3 + j]);
            m[i * 6 + 3 + j] = a.neg(ms);
            m[(3 + i) * 6 + j] = ms;
            let ms2 = a.mul(mass, s2[i * 3 + j]);
            m[(3 + i) * 6 + 3 + j] = a.sub(inertia_cg[i * 3 + j], ms2);
        }
    }
    m
}

/// `C(ν)` of a symmetric `M` by the cross-product formula (skew-symmetric by construction).
pub fn coriolis_from_inertia(a: &mut Arena, m: &[NodeId], nu: &[NodeId]) -> Vec<NodeId> {
    let block = |r: usize, c: usize| -> Vec<NodeId> {
        (0..9).map(|k| m[(r + k / 3) * 6 + c + k % 3]).collect()
    };
    let (m11, m12, m21, m22) = (block(0, 0), block(0, 3), block(3, 0), block(3, 3));
    let (nu1, nu2) = (&nu[..3], &nu[3..]);
    let lin = |a: &mut Arena, p: &[NodeId], q: &[NodeId]| -> Vec<NodeId> {
        let x = matvec(a, p, nu1);
        let y = matvec(a, q, nu2);
        (0..3).map(|i| a.add(x[i], y[i])).collect()
    };
    let top = lin(a, &m11, &m12);
    let bottom = lin(a, &m21, &m22);
    let (st, sb) = (skew(a, &top), skew(a, &bottom));
    let z = a.zero();
    let mut c = vec![z; 36];
    for i in 0..3 {
        for j in 0..3 {
            let t = a.neg(st[i * 3 + j]);
            c[i * 6 + 3 + j] = t;
            c[(3 + i) * 6 + j] = t;
            c[(3 + i) * 6 + 3 + j] = a.neg(sb[i * 3 + j]);
        }
    }
    c
}

/// `g(η)` of weight `W` acting at `r_g` and buoyancy `B` at `r_b`, with the model's
/// rotation `R` (body to earth, row-major 3×3).
pub fn restoring_forces(
    a: &mut Arena,
    rotation: &[NodeId],
    weight: NodeId,
    buoyancy: NodeId,
    r_g: &[NodeId],
    r_b: &[NodeId],
) -> Vec<NodeId> {
    // Rᵀ e_z is the third row of R
    let k = [rotation[6], rotation[7], rotation[8]];
    let f_g: Vec<NodeId> = k.iter().map(|&x| a.mul(x, weight)).collect();
    let f_b: Vec<NodeId> = k
        .iter()
        .map(|&x| {
            let p = a.mul(x, buoyancy);
            a.neg(p)
        })
        .collect();
    let (mg, mb) = (cross(a, r_g, &f_g), cross(a, r_b, &f_b));
    let mut g = Vec::with_capacity(6);
    for i in 0..3 {
        let s = a.add(f_g[i], f_b[i]);
        g.push(a.neg(s));
    }
    for i in 0..3 {
        let s = a.add(mg[i], mb[i]);
        g.push(a.neg(s));
    }
    g
}

/// `M⁻¹` of a symmetric positive-definite 6×6 `M` as expressions: `M = L D Lᵀ` with unit
/// lower-triangular `L`, then `M⁻¹ = L⁻ᵀ D⁻¹ L⁻¹`. Entries that are structurally zero in
/// `M` stay zero wherever the elimination does not fill them in.
pub fn symmetric_inverse(a: &mut Arena, m: &[NodeId], n: usize) -> Vec<NodeId> {
    let z = a.zero();
    let one = a.constant(1.0);
    let mut l = vec![z; n * n];
    let mut d = vec![z; n];
    for j in 0..n {
        let mut dj = m[j * n + j];
        for k in 0..j {
            let t = a.mul(l[j * n + k], l[j * n + k]);
            let t = a.mul(t, d[k]);
            dj = a.sub(dj, t);
        }
        d[j] = dj;
        l[j * n + j] = one;
        let inv = a.powi(dj, -1);
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                let t = a.mul(l[i * n + k], l[j * n + k]);
                let t = a.mul(t, d[k]);
                s = a.sub(s, t);
            }
            l[i * n + j] = if a.is_zero(s) { z } else { a.mul(s, inv) };
        }
    }
    // X = L⁻¹ (unit lower triangular) by forward substitution
    let mut x = vec![z; n * n];
    for c in 0..n {
        for i in 0..n {
            let mut s = if i == c { one } else { z };
            for k in 0..i {
                let t = a.mul(l[i * n + k], x[k * n + c]);
                s = a.sub(s, t);
            }
            x[i * n + c] = s;
        }
    }
    // M⁻¹ = Xᵀ D⁻¹ X
    let dinv: Vec<NodeId> = d.iter().map(|&v| a.powi(v, -1)).collect();
    let mut out = vec![z; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = z;
            for k in 0..n {
                let t = a.mul(x[k * n + i], dinv[k]);
                let t = a.mul(t, x[k * n + j]);
                s = a.add(s, t);
            }
            out[i * n + j] = s;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Tape;

    fn eval(a: &Arena, inputs: &[NodeId], values: &[f64], outs: &[NodeId]) -> Vec<f64> {
        let tape = Tape::new(a, inputs, outs).unwrap();
        let mut scratch = Vec::new();
        let mut out = vec![0.0; outs.len()];
        tape.eval_into(values, &mut scratch, &mut out);
        out
    }

    #[test]
    fn the_inverse_of_a_coupled_inertia_is_the_inverse() {
        // BlueROV2-like: diagonal plus the ±m z_g couplings (0,4), (1,3)
        let mut a = Arena::new();
        let syms: Vec<NodeId> = ["m", "zg", "ix", "iy", "iz"]
            .iter()
            .map(|s| a.symbol(s))
            .collect();
        let (m, zg) = (syms[0], syms[1]);
        let r_g = [a.zero(), a.zero(), zg];
        let z = a.zero();
        let ig = vec![syms[2], z, z, z, syms[3], z, z, z, syms[4]];
        let mrb = rigid_body_inertia(&mut a, m, &r_g, &ig);
        let inv = symmetric_inverse(&mut a, &mrb, 6);
        let mut outs = mrb.clone();
        outs.extend(&inv);
        let v = eval(&a, &syms, &[11.5, 0.02, 0.16, 0.16, 0.16], &outs);
        let (mm, mi) = v.split_at(36);
        assert!((mm[4] - 11.5 * 0.02).abs() < 1e-15, "M[0][4] = m z_g");
        assert!((mm[6 + 3] + 11.5 * 0.02).abs() < 1e-15, "M[1][3] = −m z_g");
        assert!((mm[3 * 6 + 3] - (0.16 + 11.5 * 0.0004)).abs() < 1e-15);
        for i in 0..6 {
            for j in 0..6 {
                let p: f64 = (0..6).map(|k| mm[i * 6 + k] * mi[k * 6 + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((p - want).abs() < 1e-12, "(M M⁻¹)[{i}][{j}] = {p}");
            }
        }
        // structure kept: (0,1) and (2,*) couplings stay structurally zero
        assert!(a.is_zero(inv[1]) && a.is_zero(inv[2 * 6 + 4]));
    }

    #[test]
    fn coriolis_from_a_diagonal_inertia_is_eq_17_and_skew() {
        let mut a = Arena::new();
        let ms: Vec<NodeId> = (1..=6).map(|i| a.symbol(&format!("m{i}"))).collect();
        let nu: Vec<NodeId> = ["u", "v", "w", "p", "q", "r"]
            .iter()
            .map(|s| a.symbol(s))
            .collect();
        let z = a.zero();
        let mut m = vec![z; 36];
        for i in 0..6 {
            m[i * 7] = ms[i];
        }
        let c = coriolis_from_inertia(&mut a, &m, &nu);
        // eq (17): C[0][4] = m33 w, C[0][5] = −m22 v, C[3][4] = m66 r
        let m33w = a.mul(ms[2], nu[2]);
        assert_eq!(c[4], m33w);
        let m22v = a.mul(ms[1], nu[1]);
        assert_eq!(c[5], a.neg(m22v));
        let m66r = a.mul(ms[5], nu[5]);
        assert_eq!(c[3 * 6 + 4], m66r);
        for i in 0..6 {
            for j in 0..6 {
                let s = a.add(c[i * 6 + j], c[j * 6 + i]);
                assert!(a.is_zero(s), "C + Cᵀ at ({i},{j})");
            }
        }
    }

    #[test]
    fn restoring_forces_match_the_written_out_form() {
        let mut a = Arena::new();
        let att: Vec<NodeId> = ["phi", "theta", "psi"]
            .iter()
            .map(|s| a.symbol(s))
            .collect();
        let (sf, cf) = (a.sin(att[0]), a.cos(att[0]));
        let (st, ct) = (a.sin(att[1]), a.cos(att[1]));
        let z = a.zero();
        // only the third row of R matters: [−sθ, cθ sφ, cθ cφ]
        let nst = a.neg(st);
        let r = vec![z, z, z, z, z, z, nst, a.mul(ct, sf), a.mul(ct, cf)];
        let (w, b) = (a.constant(300.0), a.constant(308.0));
        let rg = [a.constant(0.1), a.constant(0.2), a.constant(0.3)];
        let rb = [a.constant(-0.05), a.zero(), a.constant(0.01)];
        let g = restoring_forces(&mut a, &r, w, b, &rg, &rb);
        let (phi, th) = (0.3f64, -0.4f64);
        let v = eval(&a, &att, &[phi, th, 0.7], &g);
        let (sf, cf, st, ct) = (phi.sin(), phi.cos(), th.sin(), th.cos());
        let (xg, yg, zg, xb, yb, zb) = (0.1, 0.2, 0.3, -0.05, 0.0, 0.01);
        let (w, b) = (300.0, 308.0);
        // Fossen (2021) eq (4.6)
        let want = [
            (w - b) * st,
            -(w - b) * ct * sf,
            -(w - b) * ct * cf,
            -(yg * w - yb * b) * ct * cf + (zg * w - zb * b) * ct * sf,
            (zg * w - zb * b) * st + (xg * w - xb * b) * ct * cf,
            -(xg * w - xb * b) * ct * sf - (yg * w - yb * b) * st,
        ];
        for i in 0..6 {
            assert!(
                (v[i] - want[i]).abs() < 1e-12,
                "g[{i}] = {} vs {}",
                v[i],
                want[i]
            );
        }
    }
}
