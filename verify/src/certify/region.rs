//! The metric search's samples and region: velocity vertices and random states, the
//! attitude grid, the rate proved on the samples and on the whole velocity box (the
//! vertex argument), and which block limits it.

use nalgebra::DMatrix;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Context, RegionCertificate, SampledCertificate, paper_terms, record_call};
use crate::VerifyError;
use crate::sdp;
use crate::verified;

/// The metric `blockdiag(I₆, M, extra)` of the virtual systems (M1 of eq 33 with `extra`
/// empty, M2 of eq 47 with `extra = Γ⁻¹`).
pub fn virtual_metric(m: &[f64; 36], extra_diagonal: &[f64]) -> DMatrix<f64> {
    let n = 12 + extra_diagonal.len();
    let mut g = DMatrix::<f64>::zeros(n, n);
    for i in 0..6 {
        g[(i, i)] = 1.0;
        for j in 0..6 {
            g[(6 + i, 6 + j)] = m[i * 6 + j];
        }
    }
    for (k, &e) in extra_diagonal.iter().enumerate() {
        g[(12 + k, 12 + k)] = e;
    }
    g
}

/// Every sign pattern of the velocity box: the 64 true vertices.
pub(super) fn velocity_vertices(vm: &[f64; 6]) -> Vec<[f64; 6]> {
    (0..64)
        .map(|k| std::array::from_fn(|i| if (k >> i) & 1 == 1 { vm[i] } else { -vm[i] }))
        .collect()
}

/// Vertices of the box of `|v_i| ∈ [0, v_max,i]` (the region argument's vertices).
pub(super) fn abs_velocity_vertices(vm: &[f64; 6]) -> Vec<[f64; 6]> {
    (0..64)
        .map(|k| std::array::from_fn(|i| if (k >> i) & 1 == 1 { vm[i] } else { 0.0 }))
        .collect()
}

/// Velocity samples: every vertex, `v = 0`, then `n_random` uniform points.
pub(super) fn velocity_samples(
    vm: &[f64; 6],
    n_random: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 6]> {
    let mut v = velocity_vertices(vm);
    v.push([0.0; 6]);
    for _ in 0..n_random {
        v.push(std::array::from_fn(|i| rng.gen_range(-vm[i]..=vm[i])));
    }
    v
}

/// Attitude samples spanning `|θ| ≤ θ_max`: a grid over φ, θ ∈ {−θ_max, −θ_max/2, 0, θ_max/2, θ_max}, ψ.
pub(super) fn attitude_grid(theta_max: f64) -> Vec<[f64; 3]> {
    let angles = [-3.0, -1.0, 1.0, 3.0];
    let pitches = [
        -theta_max,
        -0.5 * theta_max,
        0.0,
        0.5 * theta_max,
        theta_max,
    ];
    let mut out = Vec::new();
    for &th in &pitches {
        for (k, &ph) in angles.iter().enumerate() {
            out.push([ph, th, angles[(k + 1) % angles.len()]]);
        }
    }
    out
}

pub(super) fn sampled_certificate(
    ctx: &mut Context,
    syms: &[DMatrix<f64>],
    metric: &DMatrix<f64>,
    states: &[Vec<f64>],
    vertices: usize,
) -> Result<SampledCertificate, VerifyError> {
    let solver = sdp::max_rate(syms, metric)?;
    record_call(
        ctx,
        "max λ on the samples",
        &solver.status,
        solver.iterations,
    );
    let (exact, k) = sdp::exact_rate(syms, metric).ok_or(VerifyError::MetricNotPositiveDefinite)?;
    let start = if sdp::status_usable(&solver.status) {
        exact.min(solver.lambda)
    } else {
        exact
    };
    let proof = verified::proved_rate(syms, metric, start);
    let certified = proof.as_ref().map_or(f64::NEG_INFINITY, |p| p.rate);
    Ok(SampledCertificate {
        samples: syms.len(),
        vertices,
        solver_margin: solver.lambda - certified,
        solver,
        exact,
        binding_sample: k,
        binding_state: states[k].clone(),
        proof,
        certified,
    })
}

/// Region certificate from symmetric parts `syms[k]` evaluated at the `|v|` vertices
/// `verts[k]`; `applicable` is the generator's affine-in-`|v|` fact; `radii` bound how far
/// the exact matrices lie from `syms` and `metric` (empty: not enclosed, and the
/// certificate then lists the kernels' rounding as an assumption).
pub fn region_certificate(
    syms: &[DMatrix<f64>],
    radii: &verified::Radii,
    metric: &DMatrix<f64>,
    verts: &[[f64; 6]],
    applicable: Result<(), String>,
    mut assumptions: Vec<String>,
) -> Result<RegionCertificate, VerifyError> {
    let (exact, k) = sdp::exact_rate(syms, metric).ok_or(VerifyError::MetricNotPositiveDefinite)?;
    let proof = if applicable.is_ok() {
        verified::proved_rate_within(syms, radii, metric, exact)
    } else {
        None
    };
    if radii.sym.is_empty() {
        assumptions.push("the kernels' own rounding (a few ulp per entry) is outside the proof: the symmetric part or M has no interval version to enclose it".into());
    }
    let reason = match &applicable {
        Ok(()) => format!(
            "the generator shows the symmetric part depends on the state only through abs(v_i) ∈ [0, v_max,i], affinely, so −S(v) − λ·Metric is a convex combination of its values at the {} vertices of that box: positive definite at every vertex ⇒ on the whole region",
            verts.len()
        ),
        Err(e) => format!("the vertex argument does not apply: the symmetric part {e}"),
    };
    let reason = if exact <= 0.0 {
        format!(
            "{reason}; it fails at the vertex abs(v) = {:?}: −S − λ·Metric is not positive definite there for any λ > 0 (exact optimum {exact:.6e})",
            verts[k]
        )
    } else {
        reason
    };
    Ok(RegionCertificate {
        applicable: applicable.is_ok(),
        reason,
        assumptions,
        certified: proof.as_ref().map(|p| p.rate),
        proof,
        exact,
        vertices: verts.len(),
        binding_vertex: verts[k],
        block_rates: Vec::new(),
        limiting_block: String::new(),
        raise_with: String::new(),
        kernel_rounding: (!radii.sym.is_empty())
            .then(|| [radii.sym.iter().copied().fold(0.0, f64::max), radii.metric]),
    })
}

pub(super) fn limiting(blocks: &[(String, f64)]) -> (String, String) {
    blocks
        .iter()
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .map(|b| {
            let raise = if b.0.starts_with("eta") {
                "raise λ_min(K_p)"
            } else if b.0.starts_with("v ") {
                "raise λ_min(K_D) relative to the largest m_ii"
            } else {
                "raise λ_z (richer excitation: it is 0 when the regressor is rank-deficient, whatever the gains) or K_θ·Γ"
            };
            (b.0.clone(), raise.to_string())
        })
        .unwrap_or_default()
}

/// Set the per-block rates of `region` (η and v, plus `extra` blocks) and the limiting one.
pub(super) fn set_block_rates(
    ctx: &Context,
    region: &mut RegionCertificate,
    extra: Option<(String, f64)>,
) {
    let (kp_min, _, _) = paper_terms(ctx);
    let v_rate = (0..6)
        .map(|i| ctx.gains.kd[i] / ctx.inertia[i * 7])
        .fold(f64::INFINITY, f64::min);
    region.block_rates = vec![
        ("eta (K_p)".into(), kp_min),
        ("v ((D + K_D) / M at v = 0)".into(), v_rate),
    ];
    region.block_rates.extend(extra);
    (region.limiting_block, region.raise_with) = limiting(&region.block_rates);
}

/// Where the headline rate holds. Only the region proof makes a headline; a rate proved
/// on samples alone is "sampled (not proved)".
pub(super) fn scope_of(region: &RegionCertificate, sampled: &SampledCertificate) -> String {
    match region.certified.filter(|r| *r > 0.0) {
        Some(_) if region.assumptions.is_empty() => "on the region".into(),
        Some(_) => format!("on the region, assuming {}", region.assumptions.join("; ")),
        None if sampled.certified > 0.0 => format!(
            "no positive rate proved on the region (sampled, not proved: {:.6e} on {} samples)",
            sampled.certified, sampled.samples
        ),
        None => "no positive rate proved".into(),
    }
}
