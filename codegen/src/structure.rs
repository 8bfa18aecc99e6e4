//! Structural facts of a model, proved on its symbolic expressions at generation time and
//! emitted as constants next to the kernels, so that the verifier never re-derives (or
//! re-parses) what the generator knew: which symmetric parts are affine in `|v_i|` (the
//! region argument), which blocks are structurally zero, the exact form of the memory
//! block of `sym(J2)`, the damping's structure, and the regressor columns that are
//! proportional for every state (structurally unidentifiable combinations).

use std::collections::HashMap;

use crate::derive::{AdaptiveLayout, Derived};
use crate::expr::{Arena, NodeId};
use crate::model::Model;

use kernel_api::KernelId;
pub use kernel_api::StructuralFacts;

/// An upper bound on `|e|` for every value of the symbols, by the triangle inequality:
/// constants by their magnitude, `sin`/`cos` by 1, sums by the sum of bounds, products by
/// the product of bounds (non-negative powers only), `abs` by its argument's bound,
/// anything else (a free symbol, a quotient, `sqrt`, `atan`) by `+∞`, except `atan` by π/2.
pub fn magnitude_bound(arena: &Arena, id: NodeId) -> f64 {
    use crate::expr::{Func, Node};
    match arena.node(id) {
        Node::Const(b) => f64::from_bits(*b).abs(),
        Node::Sym(_) => f64::INFINITY,
        Node::Add { constant, terms } => terms
            .iter()
            .fold(f64::from_bits(*constant).abs(), |acc, (t, c)| {
                acc + f64::from_bits(*c).abs() * magnitude_bound(arena, *t)
            }),
        Node::Mul(factors) => factors.iter().fold(1.0, |acc, (f, e)| {
            if *e < 0 {
                f64::INFINITY
            } else {
                acc * magnitude_bound(arena, *f).powi(*e)
            }
        }),
        Node::Func(Func::Sin | Func::Cos | Func::Sign, _) => 1.0,
        Node::Func(Func::Abs, x) => magnitude_bound(arena, *x),
        Node::Func(Func::Atan, _) | Node::Atan2(..) => std::f64::consts::PI,
        Node::Func(Func::Sqrt | Func::Exp | Func::Ln, _) => f64::INFINITY,
    }
}

/// Show that `outputs` depend on the model's state (η, v) only through `|v_i|`, affinely.
pub fn affine_in_abs_velocity(
    arena: &Arena,
    model: &Model,
    outputs: &[NodeId],
) -> Result<(), String> {
    let mut a = arena.clone();
    let mut map = HashMap::new();
    let mut atoms = Vec::new();
    for (i, &v) in model.velocity.iter().enumerate() {
        let abs = a.abs(v);
        let s = a.symbol(&format!("__abs_v{i}"));
        map.insert(abs, s);
        atoms.push(s);
    }
    let outs = a.substitute(outputs, &map);
    let state: Vec<NodeId> = model
        .position
        .iter()
        .chain(&model.velocity)
        .copied()
        .collect();
    if a.depends_on(&outs, &state) {
        return Err("depends on the state other than through |v_i|".into());
    }
    for &o in &outs {
        if let Err(e) = a.linear_coefficients(o, &atoms) {
            return Err(format!("not affine in |v_i|: {}", e.coefficient));
        }
    }
    Ok(())
}

/// Whether `sym D(v) = (D + Dᵀ)/2` depends on the state only through `|v_i|`, affinely.
pub fn damping_affine_in_abs_velocity(arena: &Arena, model: &Model) -> Result<(), String> {
    let mut a = arena.clone();
    let dsym: Vec<NodeId> = (0..36)
        .map(|k| {
            let (i, j) = (k / 6, k % 6);
            let s = a.add(model.damping[i * 6 + j], model.damping[j * 6 + i]);
            a.scale(s, 0.5)
        })
        .collect();
    affine_in_abs_velocity(&a, model, &dsym)
}

fn block_of(i: usize, starts: &[usize]) -> usize {
    starts.iter().filter(|&&b| i >= b).count()
}

/// Structural non-zeros of an `n×n` kernel outside the diagonal blocks that start at `starts`.
pub fn off_block_nonzeros(
    arena: &Arena,
    outputs: &[NodeId],
    n: usize,
    starts: &[usize],
) -> Vec<(usize, usize)> {
    let mut bad = Vec::new();
    for i in 0..n {
        for j in 0..n {
            if block_of(i, starts) != block_of(j, starts) && !arena.is_zero(outputs[i * n + j]) {
                bad.push((i, j));
            }
        }
    }
    bad
}

/// Is the θ block of `sym(J2)` exactly `−½(K_θ Z + Z K_θ)`, with `Z` and `K_θ` nowhere else?
fn memory_block_exact(arena: &Arena, k: &crate::kernel::Kernel, nt: usize) -> bool {
    let input = |name: &str| {
        k.inputs
            .iter()
            .find(|i| i.name == name)
            .map(|i| i.symbols.clone())
    };
    let (Some(kt), Some(z)) = (input("k_theta"), input("z")) else {
        return false;
    };
    let n = 12 + nt;
    let mut a = arena.clone();
    let mut zk: Vec<NodeId> = kt.clone();
    zk.extend(&z);
    for i in 0..n {
        for j in 0..n {
            let out = k.outputs[i * n + j];
            if i < 12 || j < 12 {
                if a.depends_on(&[out], &zk) {
                    return false;
                }
                continue;
            }
            let (p, q) = (i - 12, j - 12);
            let zij = z[AdaptiveLayout::packed(nt, p, q)];
            let t1 = a.mul(kt[p], zij);
            let t2 = a.mul(kt[q], zij);
            let expected = a.linear_combination(&[(t1, -0.5), (t2, -0.5)], 0.0);
            let diff = a.sub(out, expected);
            if !a.is_zero(diff) {
                return false;
            }
        }
    }
    true
}

/// Pairs of regressor columns `(j, k, c)` with `Φ[:, j] = c·Φ[:, k]` structurally (for every
/// state): the same monomial in every row, coefficients in one ratio.
pub fn proportional_columns(arena: &Arena, phi: &[NodeId], nt: usize) -> Vec<(usize, usize, f64)> {
    let mut out = Vec::new();
    for j in 0..nt {
        for k in j + 1..nt {
            let mut ratio: Option<f64> = None;
            let mut ok = true;
            for i in 0..phi.len() / nt {
                let (x, y) = (phi[i * nt + j], phi[i * nt + k]);
                match (arena.is_zero(x), arena.is_zero(y)) {
                    (true, true) => continue,
                    (false, false) => {}
                    _ => {
                        ok = false;
                        break;
                    }
                }
                let (cx, ux) = arena.coefficient_of(x);
                let (cy, uy) = arena.coefficient_of(y);
                let r = cx / cy;
                if ux != uy || ratio.is_some_and(|q| q != r) {
                    ok = false;
                    break;
                }
                ratio = Some(r);
            }
            if let (true, Some(r)) = (ok, ratio) {
                out.push((j, k, r));
            }
        }
    }
    out
}

/// Everything in [`StructuralFacts`], for a derived model.
pub fn structural_facts(model: &Model, d: &Derived) -> StructuralFacts {
    let nt = model.theta.len();
    let missing = |n: &str| Err(format!("no kernel {n}"));
    let sym1 = d.kernel(KernelId::VirtualJacobianIdealSym);
    let sym2 = d.kernel(KernelId::VirtualJacobianAdaptiveSym);
    let sym_ideal_affine_in_abs_v = sym1.map_or_else(
        || missing("virtual_jacobian_ideal_sym"),
        |k| affine_in_abs_velocity(&d.arena, model, &k.outputs),
    );
    let sym_adaptive_affine_in_abs_v = sym2.map_or_else(
        || missing("virtual_jacobian_adaptive_sym"),
        |k| affine_in_abs_velocity(&d.arena, model, &k.outputs),
    );
    let sym_block_diagonal = sym1
        .is_some_and(|k| off_block_nonzeros(&d.arena, &k.outputs, 12, &[6]).is_empty())
        && sym2.is_some_and(|k| {
            off_block_nonzeros(&d.arena, &k.outputs, 12 + nt, &[6, 12]).is_empty()
        });
    let sym_adaptive_memory_block_exact = sym2.is_some_and(|k| memory_block_exact(&d.arena, k, nt));
    let damping_affine_in_abs_v = damping_affine_in_abs_velocity(&d.arena, model).is_ok();
    let damping_diagonal = (0..36).all(|k| k / 6 == k % 6 || d.arena.is_zero(model.damping[k]));
    let proportional = d
        .kernel(KernelId::PlantRegressor)
        .map(|k| proportional_columns(&d.arena, &k.outputs, nt))
        .unwrap_or_default();
    let euler_rate_inverse_row_bounds = std::array::from_fn(|i| {
        let sq: f64 = (0..3)
            .map(|j| magnitude_bound(&model.arena, model.euler_rate_inverse[i * 3 + j]).powi(2))
            .sum();
        // the sum and root are rounded: inflate by a few ulp
        sq.sqrt() * (1.0 + 4.0 * f64::EPSILON)
    });
    StructuralFacts {
        euler_rate_inverse_row_bounds,
        sym_ideal_affine_in_abs_v,
        sym_adaptive_affine_in_abs_v,
        sym_block_diagonal,
        sym_adaptive_memory_block_exact,
        damping_affine_in_abs_v,
        damping_diagonal,
        proportional_columns: proportional,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(path: &str) -> StructuralFacts {
        let m =
            Model::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap();
        let d = crate::derive(&m).unwrap();
        structural_facts(&m, &d)
    }

    #[test]
    fn remus_has_the_structure_the_certificates_use() {
        let f = facts("../models/remus.toml");
        assert_eq!(f.sym_ideal_affine_in_abs_v, Ok(()));
        assert_eq!(f.sym_adaptive_affine_in_abs_v, Ok(()));
        assert!(f.sym_block_diagonal);
        assert!(f.sym_adaptive_memory_block_exact);
        assert!(f.damping_affine_in_abs_v && f.damping_diagonal);
        // neg_wb (12) and tc3 (18): identical columns
        assert_eq!(f.proportional_columns, vec![(12, 18, 1.0)]);
        // rows of T⁻¹: (1, 0, −sθ), (0, cφ, sφcθ), (0, −sφ, cφcθ): two entries bounded by 1 each
        for b in f.euler_rate_inverse_row_bounds {
            assert!(b >= 2f64.sqrt() && b < 2f64.sqrt() * (1.0 + 1e-14), "{b}");
        }
    }

    #[test]
    fn a_damping_that_is_not_affine_in_abs_v_is_detected() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/toy.toml"),
        )
        .unwrap()
        .replace(
            "\"d11*abs(u)\", \"d11*abs(v)\"",
            "\"d11*u*u\", \"d11*abs(v)\"",
        );
        let m = Model::from_str(&text, "mutated-toy.toml").unwrap();
        let d = crate::derive(&m).unwrap();
        let f = structural_facts(&m, &d);
        assert!(!f.damping_affine_in_abs_v);
        assert!(f.sym_ideal_affine_in_abs_v.is_err());
    }
}
