//! The identifiable parameterisation of a model: every group of regressor columns that
//! are structurally proportional (`Φ[:, j] = c·Φ[:, k]` for every state) is merged into
//! its first column, `θ_j' = θ_j + θ_k / c`, and `θ_k` is eliminated by substituting 0
//! for it in every model expression. The dynamics are linear in Θ with `Φ_j θ_j + Φ_k θ_k
//! = Φ_j (θ_j + θ_k / c)`, so the reduced model describes exactly the same plant, with one
//! parameter fewer per eliminated column, and its kernels come from the same generator.

use std::collections::HashMap;

use crate::derive::{DeriveError, derive};
use crate::expr::NodeId;
use crate::model::Model;

pub use kernel_api::Reduction;

fn coefficient_text(c: f64) -> String {
    if c == 1.0 {
        String::new()
    } else {
        format!("{c}·")
    }
}

/// The identifiable parameterisation of `model` (named `NAME_identifiable`), or `None`
/// when no two regressor columns are proportional.
pub fn identifiable(model: &Model) -> Result<Option<Model>, DeriveError> {
    let derived = derive(model)?;
    let nt = model.theta.len();
    let phi = &derived
        .kernel(kernel_api::KernelId::PlantRegressor)
        .expect("derive emits the plant regressor")
        .outputs;
    let pairs = crate::structure::proportional_columns(&derived.arena, phi, nt);
    if pairs.is_empty() {
        return Ok(None);
    }
    // parent[k] = (j, 1/c): θ_k is folded into θ_j with weight 1/c
    let mut parent: Vec<Option<(usize, f64)>> = vec![None; nt];
    for &(j, k, c) in &pairs {
        if parent[j].is_none() && parent[k].is_none() {
            parent[k] = Some((j, 1.0 / c));
        }
    }
    let kept: Vec<usize> = (0..nt).filter(|&i| parent[i].is_none()).collect();
    let mut reduced = model.clone();
    let zero = reduced.arena.constant(0.0);
    let map: HashMap<NodeId, NodeId> = (0..nt)
        .filter(|&k| parent[k].is_some())
        .map(|k| (model.theta[k], zero))
        .collect();
    for field in [
        &mut reduced.inertia,
        &mut reduced.coriolis,
        &mut reduced.damping,
        &mut reduced.restoring,
        &mut reduced.disturbance,
    ] {
        *field = reduced.arena.substitute(field, &map);
    }
    let mut t = vec![0.0; kept.len() * nt];
    let mut names = Vec::with_capacity(kept.len());
    let mut values = Vec::with_capacity(kept.len());
    let mut combinations = Vec::new();
    for (r, &j) in kept.iter().enumerate() {
        t[r * nt + j] = 1.0;
        let merged: Vec<(usize, f64)> = (0..nt)
            .filter_map(|k| parent[k].filter(|p| p.0 == j).map(|p| (k, p.1)))
            .collect();
        let mut value = model.theta_values[j];
        let mut name = model.theta_names[j].clone();
        let mut text = model.theta_names[j].clone();
        for &(k, w) in &merged {
            t[r * nt + k] = w;
            value += w * model.theta_values[k];
            name.push_str(&format!("_plus_{}", model.theta_names[k]));
            if w != 1.0 {
                name.push_str("_scaled");
            }
            text.push_str(&format!(
                " + {}{}",
                coefficient_text(w),
                model.theta_names[k]
            ));
        }
        if !merged.is_empty() {
            combinations.push(format!("{name} = {text}"));
        }
        names.push(name);
        values.push(value);
    }
    reduced.name = format!("{}_identifiable", model.name);
    reduced.description = format!(
        "{} — identifiable parameterisation ({})",
        model.description,
        combinations.join("; ")
    );
    reduced.theta = kept.iter().map(|&i| model.theta[i]).collect();
    reduced.theta_names = names;
    reduced.theta_values = values;
    reduced.reduction = Some(Reduction {
        full_names: model.theta_names.clone(),
        full_nominal: model.theta_values.clone(),
        map: t,
        combinations,
    });
    Ok(Some(reduced))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn remus() -> Model {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml");
        Model::from_file(&path).unwrap()
    }

    #[test]
    fn remus_merges_tc3_into_neg_wb_and_the_plant_is_unchanged() {
        let full = remus();
        let reduced = identifiable(&full)
            .unwrap()
            .expect("remus has a proportional pair");
        assert_eq!(reduced.theta.len(), full.theta.len() - 1);
        let i = full.theta_names.iter().position(|n| n == "neg_wb").unwrap();
        assert_eq!(reduced.theta_names[i], "neg_wb_plus_tc3");
        let r = reduced.reduction.as_ref().unwrap();
        assert_eq!(r.combinations, ["neg_wb_plus_tc3 = neg_wb + tc3"]);
        // reduced plant at T·Θ = full plant at Θ, for Θ with neg_wb ≠ tc3
        let mut theta = full.theta_values.clone();
        let k = full.theta_names.iter().position(|n| n == "tc3").unwrap();
        theta[i] = 3.0;
        theta[k] = 2.0;
        let theta_r = r.reduce(&theta);
        assert_eq!(theta_r[i], 5.0);
        let df = crate::derive(&full).unwrap();
        let dr = crate::derive(&reduced).unwrap();
        let rhs = |d: &crate::Derived, th: &[f64]| {
            let k = d.kernels.iter().find(|k| k.name == "plant_rhs").unwrap();
            let tape = crate::Tape::new(
                &d.arena,
                &k.inputs
                    .iter()
                    .flat_map(|i| i.symbols.clone())
                    .collect::<Vec<_>>(),
                &k.outputs,
            )
            .unwrap();
            let mut x = vec![
                1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.5, -0.1, 0.2, 0.01, 0.02, -0.03,
            ];
            x.extend([5.0, 1.0, -2.0, 0.3, 0.1, 0.2]);
            x.extend(th);
            let mut out = vec![0.0; 12];
            tape.eval_into(&x, &mut Vec::new(), &mut out);
            out
        };
        let (a, b) = (rhs(&df, &theta), rhs(&dr, &theta_r));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() <= 1e-12 * (1.0 + x.abs()), "{a:?} vs {b:?}");
        }
        // and nothing proportional is left
        assert!(identifiable(&reduced).unwrap().is_none());
    }
}
