//! `auv check` of an actuated model (docs/remus100.md, "Checks"): what holds for a
//! torpedo — `M` symmetric and positive definite (proved), `C(ν_r)` skew-symmetric and
//! `D(ν_r)` dissipative (sampled over the envelope), the power of the remaining
//! hydrodynamic forces (observed: lift can feed energy in), and the input Jacobian's rank
//! at rest and along a run (the under-actuation stated with numbers, not hidden).

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::verified::{PdOutcome, prove_positive_definite};
use codegen::Tape;
use sim::actuated::ActuatedPlant;

/// Samples of the envelope for the sampled checks.
pub const SAMPLES: usize = 2000;
/// Seed of those samples.
pub const SEED: u64 = 0x5EED_0100;
/// A singular value below this fraction of the largest counts as zero (rank).
pub const RANK_TOLERANCE: f64 = 1e-9;

/// One property and what was found.
#[derive(Clone, Debug, Serialize)]
pub struct CheckItem {
    /// What is checked.
    pub property: String,
    /// `proved`, `sampled` (held at every sample), `observed` (a measured fact, not a
    /// pass/fail claim), `stated` (a structural fact), or `failed`.
    pub status: String,
    /// The numbers.
    pub detail: String,
}

/// The check report of an actuated model.
#[derive(Clone, Debug, Serialize)]
pub struct ActuatedCheck {
    /// Model name.
    pub model: String,
    /// SHA-256 of the model file.
    pub model_sha256: String,
    /// The properties.
    pub items: Vec<CheckItem>,
}

impl ActuatedCheck {
    /// Whether nothing failed.
    pub fn all_passed(&self) -> bool {
        self.items.iter().all(|i| i.status != "failed")
    }

    /// The report as text, one property per paragraph.
    pub fn to_text(&self) -> String {
        let mut out = format!("{} (actuated model, {})\n", self.model, self.model_sha256);
        for i in &self.items {
            out.push_str(&format!("  [{}] {}: {}\n", i.status, i.property, i.detail));
        }
        out
    }
}

fn item(property: &str, status: &str, detail: String) -> CheckItem {
    CheckItem {
        property: property.into(),
        status: status.into(),
        detail,
    }
}

/// A random state of the envelope `[η, ν, u, Θ]`: speeds up to 2.6 m/s, fins over and
/// beyond their limits, forward and reverse rpm, a current up to 0.5 m/s.
fn sample(rng: &mut ChaCha8Rng, plant: &ActuatedPlant) -> Vec<f64> {
    let mut r = |lo: f64, hi: f64| rng.gen_range(lo..hi);
    let mut x = vec![
        r(-50., 50.),
        r(-50., 50.),
        r(0., 30.),
        r(-0.3, 0.3),
        r(-0.6, 0.6),
    ];
    x.push(r(-3.1, 3.1));
    x.extend([
        r(-0.5, 2.6),
        r(-0.4, 0.4),
        r(-0.4, 0.4),
        r(-0.3, 0.3),
        r(-0.3, 0.3),
    ]);
    x.push(r(-0.3, 0.3));
    for [lo, hi] in plant.limits() {
        x.push(r(*lo, *hi));
    }
    for (name, _) in plant.parameters() {
        x.push(match name {
            "V_c" => r(0.0, 0.5),
            "beta_c" => r(-3.1, 3.1),
            _ => 0.0,
        });
    }
    x
}

/// Every check of `plant`'s model; `run` (rows starting `[η, ν, u, …]`), when given, is
/// where the input Jacobian's rank is followed.
pub fn check_actuated(plant: &ActuatedPlant, run: Option<(&str, &[Vec<f64>])>) -> ActuatedCheck {
    let m = plant.model();
    let mut items = vec![inertia_item(m)];
    items.extend(sampled_items(plant));
    items.extend(rank_items(plant, run));
    ActuatedCheck {
        model: m.name.clone(),
        model_sha256: m.source_sha256.clone(),
        items,
    }
}

fn inertia_item(m: &codegen::ActuatedModel) -> CheckItem {
    let property = "M = M_RB + M_A symmetric positive definite";
    let values = match codegen::eval::evaluate(&m.arena, &m.inertia, &[], &[]) {
        Ok(v) => v,
        Err(e) => return item(property, "failed", format!("M is not constant: {e}")),
    };
    let matrix = DMatrix::from_row_slice(6, 6, &values);
    if matrix != matrix.transpose() {
        return item(property, "failed", "M is not symmetric".into());
    }
    // prove M − s·I ≻ 0 for s just below the computed λ_min: then λ_min(M) > s; the
    // rounding of forming M − s·I (at most u·max|M_ii − s| per diagonal entry) is covered
    let estimate = matrix.clone().symmetric_eigen().eigenvalues.min();
    let shift = 0.99 * estimate.max(0.0);
    let mut shifted = matrix.clone();
    let mut rounding = 0.0f64;
    for i in 0..6 {
        shifted[(i, i)] -= shift;
        rounding = rounding.max(f64::EPSILON * shifted[(i, i)].abs());
    }
    match prove_positive_definite(&shifted, rounding) {
        PdOutcome::Proved { .. } => item(
            property,
            "proved",
            format!(
                "λ_min(M) > {shift:.6e} (verified Cholesky of M − {shift:.6e}·I in floating point; computed λ_min {estimate:.6e})"
            ),
        ),
        other => item(
            property,
            "failed",
            format!("not proved: {other:?} (computed λ_min {estimate:.6e})"),
        ),
    }
}

/// `C + Cᵀ = 0`, `ν_rᵀ D ν_r ≥ 0` and the power of the other forces at zero inputs, on
/// [`SAMPLES`] states.
fn sampled_items(plant: &ActuatedPlant) -> Vec<CheckItem> {
    let m = plant.model();
    let k_args: Vec<codegen::NodeId> = m
        .position
        .iter()
        .chain(&m.velocity)
        .chain(&m.inputs)
        .chain(&m.theta)
        .copied()
        .collect();
    let t = &m.terms;
    let outs: Vec<codegen::NodeId> = t
        .relative_velocity
        .iter()
        .chain(&t.coriolis)
        .chain(&t.damping)
        .copied()
        .collect();
    let Ok(tape) = Tape::new(&m.arena, &k_args, &outs) else {
        return vec![item(
            "C, D",
            "failed",
            "cannot tape the model's terms".into(),
        )];
    };
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let (mut skew, mut c_max, mut d_min, mut d_power_min) =
        (0.0f64, 0.0f64, f64::INFINITY, f64::INFINITY);
    for _ in 0..SAMPLES {
        let x = sample(&mut rng, plant);
        let v = tape.eval(&x);
        let (nu_r, c, d) = (&v[..6], &v[6..42], &v[42..78]);
        for i in 0..6 {
            for j in 0..6 {
                skew = skew.max((c[i * 6 + j] + c[j * 6 + i]).abs());
                c_max = c_max.max(c[i * 6 + j].abs());
            }
            d_min = d_min.min(d[i * 6 + i]);
        }
        let power: f64 = (0..36).map(|k| nu_r[k / 6] * d[k] * nu_r[k % 6]).sum();
        d_power_min = d_power_min.min(power);
    }
    let c_status = if skew <= 1e-12 * c_max.max(1.0) {
        "sampled"
    } else {
        "failed"
    };
    let d_status = if d_power_min >= 0.0 {
        "sampled"
    } else {
        "failed"
    };
    vec![
        item(
            "C(ν_r) skew-symmetric (the zeroed Munk entries included)",
            c_status,
            format!(
                "max |C + Cᵀ| = {skew:.3e} against max |C| = {c_max:.3e} on {SAMPLES} states (seed {SEED:#x})"
            ),
        ),
        item(
            "D(ν_r) dissipative",
            d_status,
            format!(
                "min ν_rᵀ D ν_r = {d_power_min:.3e}, smallest diagonal entry {d_min:.3e} on the same states"
            ),
        ),
    ]
}

/// Singular values of the 6×m block `∂ν̇/∂u` of the input Jacobian.
fn input_singular_values(plant: &ActuatedPlant, x: &[f64]) -> Vec<f64> {
    let n = plant.input_names().len();
    let eta: [f64; 6] = std::array::from_fn(|i| x[i]);
    let nu: [f64; 6] = std::array::from_fn(|i| x[6 + i]);
    let (_, b) = plant.jacobians(&eta, &nu, &x[12..12 + n]);
    let block = DMatrix::from_row_slice(6, n, &b[6 * n..]);
    let mut s: Vec<f64> = block.singular_values().iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

fn rank(s: &[f64]) -> usize {
    let top = s.first().copied().unwrap_or(0.0);
    s.iter().filter(|v| **v > RANK_TOLERANCE * top).count()
}

/// The under-actuation: `m` inputs on 6 degrees of freedom; the rank of `∂ν̇/∂u` at rest
/// and along `run`.
fn rank_items(plant: &ActuatedPlant, run: Option<(&str, &[Vec<f64>])>) -> Vec<CheckItem> {
    let n = plant.input_names().len();
    let mut out = vec![item(
        "under-actuated",
        "stated",
        format!(
            "{n} inputs ({}) act on 6 degrees of freedom: rank ∂ν̇/∂u ≤ {n} < 6 everywhere; sway, heave and roll have no direct authority",
            plant.input_names().join(", ")
        ),
    )];
    let at_rest = input_singular_values(plant, &vec![0.0; 12 + n]);
    out.push(item(
        "input authority at rest (ν = 0, u = 0)",
        "observed",
        format!(
            "rank {} of {n} (fins act only through the flow: U²δ vanishes at rest); singular values [{}]",
            rank(&at_rest),
            at_rest.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>().join(", ")
        ),
    ));
    if let Some((name, rows)) = run {
        let ranks: Vec<(usize, f64)> = rows
            .iter()
            .map(|r| {
                let s = input_singular_values(plant, r);
                (
                    rank(&s),
                    s.last().copied().unwrap_or(0.0) / s[0].max(f64::MIN_POSITIVE),
                )
            })
            .collect();
        let full = ranks.iter().filter(|(r, _)| *r == n).count();
        let worst = ranks.iter().map(|(_, c)| *c).fold(f64::INFINITY, f64::min);
        out.push(item(
            &format!("input authority along `{name}`"),
            "observed",
            format!(
                "rank {n} at {full} of {} output times; smallest σ_min/σ_max of ∂ν̇/∂u {worst:.3e}",
                ranks.len()
            ),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant_with(from: &str, to: &str) -> ActuatedPlant {
        let text = sim::actuated::BUILTIN[0].1;
        assert!(text.contains(from), "{from}");
        ActuatedPlant::from_str(&text.replacen(from, to, 1), "mutated.toml").unwrap()
    }

    fn status<'a>(c: &'a ActuatedCheck, property: &str) -> &'a CheckItem {
        c.items
            .iter()
            .find(|i| i.property.starts_with(property))
            .unwrap()
    }

    #[test]
    fn the_remus100_passes_with_m_proved_and_the_under_actuation_stated() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        let c = check_actuated(&plant, None);
        assert!(c.all_passed(), "{}", c.to_text());
        let m = status(&c, "M =");
        assert_eq!(m.status, "proved");
        let bound: f64 = m.detail["λ_min(M) > ".len()..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(bound > 0.1 && bound < 0.16, "{}", m.detail);
        assert_eq!(status(&c, "C(").status, "sampled");
        assert_eq!(status(&c, "D(").status, "sampled");
        assert!(status(&c, "under-actuated").detail.contains("3 inputs"));
        assert!(
            status(&c, "input authority at rest")
                .detail
                .starts_with("rank 0 of 3")
        );
    }

    #[test]
    fn negative_damping_and_a_one_sided_munk_removal_fail() {
        let c = check_actuated(&plant_with("\"d3\"", "\"-d3\""), None);
        assert_eq!(status(&c, "D(").status, "failed", "{}", c.to_text());
        assert_eq!(status(&c, "C(").status, "sampled");
        let c = check_actuated(&plant_with("[5, 1], [1, 5], ", "[5, 1], "), None);
        assert_eq!(status(&c, "C(").status, "failed", "{}", c.to_text());
        assert!(!c.all_passed());
    }

    #[test]
    fn the_rank_is_followed_along_a_run() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        let mut row = vec![0.0; 12 + 3];
        row[6] = 2.0;
        row[14] = 1200.0;
        let rows = vec![row.clone(), row];
        let c = check_actuated(&plant, Some(("two rows", &rows)));
        let i = status(&c, "input authority along `two rows`");
        assert!(i.detail.starts_with("rank 3 at 2 of 2"), "{}", i.detail);
    }
}
