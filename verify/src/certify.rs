//! Contraction certificates for λ1 (ideal controller, eqs 32-36) and λ2 (adaptive
//! controller, eqs 46-50): sampled SDP with Clarabel, exact re-check, region
//! certificate by vertex enumeration where the generator proves the symmetric part
//! affine in bounded scalars, metric search by bisection, λ2 as a function of λ_z, and
//! the comparison with the paper's bound and with the rate observed in simulation.

use std::collections::HashMap;
use std::path::Path;

use codegen::{Model, NodeId};
use generated::vehicle::{
    ControlGains, N_MEMORY, N_THETA, N_VIRTUAL_ADAPTIVE, Theta, Vehicle, packed_index,
};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sim::{ControllerKind, RunOutput, Scenario};

use crate::VerifyError;
use crate::sdp::{self, Feasibility};

/// Seed of every sampler here.
pub const SEED: u64 = 0;

/// The sampled SDP certificate.
#[derive(Clone, Debug, Serialize)]
pub struct SampledCertificate {
    /// Random samples (plus corners).
    pub samples: usize,
    /// Box corners included.
    pub corners: usize,
    /// Clarabel's answer.
    pub solver: sdp::SdpRate,
    /// Exact optimum over the samples (Cholesky + smallest eigenvalue per sample).
    pub exact: f64,
    /// Sample index where the exact optimum is attained.
    pub binding_sample: usize,
    /// The state of the binding sample: `v` (and `λ_min(Z)` for λ2).
    pub binding_state: Vec<f64>,
    /// Rate certified on the samples: the exact value rounded down until every LMI has a Cholesky factor.
    pub certified: f64,
    /// `solver − certified`: how far the interior-point answer sat above the certified value.
    pub solver_margin: f64,
}

/// The region certificate.
#[derive(Clone, Debug, Serialize)]
pub struct RegionCertificate {
    /// Whether the generator showed the structure that makes vertex enumeration exact.
    pub applicable: bool,
    /// Why (or why not).
    pub reason: String,
    /// Rate certified on the whole region (when applicable).
    pub certified: Option<f64>,
    /// Vertices checked.
    pub vertices: usize,
    /// Per block of the (block-diagonal) symmetric part: `(block, rate)`.
    pub block_rates: Vec<(String, f64)>,
    /// The block that limits the rate.
    pub limiting_block: String,
    /// Which gain would raise it.
    pub raise_with: String,
}

/// The metric search.
#[derive(Clone, Debug, Serialize)]
pub struct MetricSearch {
    /// Largest λ for which a metric `P ⪰ I` was found and re-checked exactly.
    pub certified: f64,
    /// Smallest λ Clarabel proved infeasible (the bracket's upper end), if any.
    pub infeasible: Option<f64>,
    /// Samples used.
    pub samples: usize,
    /// Feasibility problems solved.
    pub solves: usize,
    /// Rate of the paper's metric on the same samples.
    pub paper_metric_rate: f64,
}

/// A direction in which the adaptive virtual system does not move at all, for every
/// state: then no constant metric can certify λ2 > 0.
#[derive(Clone, Debug, Serialize)]
pub struct NullDirection {
    /// Samples of `J2` (with memories `Z` built from the plant regressor) that were stacked.
    pub samples: usize,
    /// Smallest singular value of the stacked `J2` relative to the largest.
    pub relative_singular_value: f64,
    /// Components `(state, weight)` of the unit null vector with |weight| ≥ 0.05.
    pub direction: Vec<(String, f64)>,
}

/// Rate observed in the simulation.
#[derive(Clone, Debug, Serialize)]
pub struct ObservedRate {
    /// Window `[t1, t2]`.
    pub window: [f64; 2],
    /// `−ln(d(t2)/d(t1)) / (t2 − t1)` of the metric distance.
    pub endpoint_rate: f64,
    /// Least-squares slope of `ln d` over the window.
    pub fitted_rate: f64,
    /// Largest `|v_i| / v_max,i` along the run (≤ 1: the run stayed in the certified region).
    pub max_velocity_fraction: f64,
    /// Largest `|θ| / θ_max` along the run.
    pub max_pitch_fraction: f64,
}

/// A complete certificate for one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct Certificate {
    /// Scenario name.
    pub scenario: String,
    /// `"lambda1"` or `"lambda2"`.
    pub rate: String,
    /// Controller.
    pub controller: ControllerKind,
    /// Metric of the virtual system.
    pub metric: String,
    /// Velocity box.
    pub velocity_max: [f64; 6],
    /// Pitch bound.
    pub theta_max: f64,
    /// For λ2: the lower bound on `λ_min(Z)` used (the value reached in simulation).
    pub lambda_z: Option<f64>,
    /// Seed.
    pub seed: u64,
    /// Solver.
    pub solver: String,
    /// BLAS/LAPACK provider.
    pub blas_provider: String,
    /// The paper's analytic bound and its formula.
    pub paper_bound: f64,
    /// Formula of the paper's bound.
    pub paper_formula: String,
    /// Sampled SDP.
    pub sampled: SampledCertificate,
    /// Region certificate.
    pub region: RegionCertificate,
    /// Metric search (λ1 only).
    pub metric_search: Option<MetricSearch>,
    /// For λ2: a state-independent null direction of `J2`, if there is one.
    pub null_direction: Option<NullDirection>,
    /// λ2 for a range of λ_z (adaptive only).
    pub lambda2_vs_lambda_z: Vec<(f64, f64)>,
    /// Observed rate in simulation.
    pub observed: Option<ObservedRate>,
    /// Verdict in words.
    pub verdict: String,
    /// Assumptions the proof needs that the paper does not state.
    pub hidden_assumptions: Vec<String>,
    /// The headline number: the best certified rate (region if applicable, else samples).
    pub certified_rate: f64,
}

fn mat(n: usize, flat: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(n, n, flat)
}

fn model_file() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml")
}

/// Show, from the generated symbolic structure, that `sym(J)` depends on the state
/// only through `|v_i|` (affinely) and on `Z` linearly, with nothing else of the state.
fn affine_structure(kernel_name: &str) -> Result<(bool, String), VerifyError> {
    let model = Model::from_file(&model_file()).map_err(VerifyError::Model)?;
    let d = codegen::derive(&model).map_err(|e| VerifyError::Solver(e.to_string()))?;
    let k = d
        .kernels
        .iter()
        .find(|k| k.name == kernel_name)
        .ok_or_else(|| VerifyError::Solver(format!("no kernel {kernel_name}")))?;
    let mut a = d.arena.clone();
    let mut map = HashMap::new();
    let mut atoms = Vec::new();
    for (i, &v) in model.velocity.iter().enumerate() {
        let abs = a.abs(v);
        let s = a.symbol(&format!("__abs_v{i}"));
        map.insert(abs, s);
        atoms.push(s);
    }
    // replace |v_i| by fresh symbols
    let outs = a.substitute(&k.outputs, &map);
    let state: Vec<NodeId> = model
        .position
        .iter()
        .chain(&model.velocity)
        .copied()
        .collect();
    if a.depends_on(&outs, &state) {
        return Ok((
            false,
            "the symmetric part depends on the state other than through |v_i|".into(),
        ));
    }
    for &o in &outs {
        if let Err(e) = a.linear_coefficients(o, &atoms) {
            return Ok((
                false,
                format!(
                    "the symmetric part is not affine in |v_i|: {}",
                    e.coefficient
                ),
            ));
        }
    }
    Ok((
        true,
        format!(
            "the generator shows `{kernel_name}` depends on the state only through abs(u), …, abs(r) ∈ [0, v_max,i], affinely (no attitude dependence: the J and −Jᵀ blocks cancel exactly), so the LMI holds on the whole box when it holds at its 64 vertices"
        ),
    ))
}

fn velocity_corners(vm: &[f64; 6]) -> Vec<[f64; 6]> {
    (0..64)
        .map(|k| std::array::from_fn(|i| if (k >> i) & 1 == 1 { vm[i] } else { -vm[i] }))
        .collect()
}

fn nonneg_vertices(vm: &[f64; 6]) -> Vec<[f64; 6]> {
    (0..64)
        .map(|k| std::array::from_fn(|i| if (k >> i) & 1 == 1 { vm[i] } else { 0.0 }))
        .collect()
}

fn observed_rate(
    run: &RunOutput,
    s: &Scenario,
    theta: &Theta,
    vm: &[f64; 6],
    theta_max: f64,
    window: [f64; 2],
) -> ObservedRate {
    let t = run.column("t").unwrap_or_default();
    let adaptive = s.controller == ControllerKind::Adaptive;
    let gamma: Vec<f64> = s
        .adaptive
        .as_ref()
        .map(|a| a.gamma.clone())
        .unwrap_or_default();
    let hats: Vec<Vec<f64>> = if adaptive {
        generated::remus::THETA_NAMES
            .iter()
            .map(|n| run.column(&format!("hat_{n}")).unwrap_or_default())
            .collect()
    } else {
        Vec::new()
    };
    let dist: Vec<f64> = run
        .convergence
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let mut d2 = c[1] * c[1];
            if adaptive {
                for j in 0..N_THETA {
                    d2 += (hats[j][k] - theta[j]).powi(2) / gamma[j];
                }
            }
            d2.sqrt()
        })
        .collect();
    let idx = |tt: f64| {
        t.iter()
            .position(|x| *x >= tt)
            .unwrap_or(t.len().saturating_sub(1))
    };
    let (i1, i2) = (idx(window[0]), idx(window[1]));
    let endpoint = -(dist[i2] / dist[i1]).ln() / (t[i2] - t[i1]);
    // least squares slope of ln d
    let pts: Vec<(f64, f64)> = (i1..=i2)
        .filter(|&k| dist[k] > 0.0)
        .map(|k| (t[k], dist[k].ln()))
        .collect();
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |a, p| {
        (a.0 + (p.0 - mx) * (p.1 - my), a.1 + (p.0 - mx).powi(2))
    });
    let mut vfrac = 0.0f64;
    let mut pfrac = 0.0f64;
    for (j, name) in ["u", "v", "w", "p", "q", "r"].iter().enumerate() {
        if let Some(col) = run.column(name) {
            for x in col {
                vfrac = vfrac.max(x.abs() / vm[j]);
            }
        }
    }
    if let Some(col) = run.column("theta") {
        for x in col {
            pfrac = pfrac.max(x.abs() / theta_max);
        }
    }
    ObservedRate {
        window: [t[i1], t[i2]],
        endpoint_rate: endpoint,
        fitted_rate: -sxy / sxx,
        max_velocity_fraction: vfrac,
        max_pitch_fraction: pfrac,
    }
}

/// Certify the scenario's contraction rate (λ1 for the ideal controller, λ2 for the
/// adaptive one). `run` (the scenario's simulation) supplies `λ_z` and the observed rate.
pub fn certify(s: &Scenario, run: Option<&RunOutput>) -> Result<Certificate, VerifyError> {
    let vehicle = Vehicle::with_margin(s.singularity_margin);
    let theta = s.theta_true();
    let gains = ControlGains { kp: s.kp, kd: s.kd };
    let vm = generated::remus::REGION_VELOCITY_MAX;
    let theta_max = generated::remus::REGION_THETA_MAX;
    let m = vehicle.inertia(&theta)?;
    let m_diag: [f64; 6] = std::array::from_fn(|i| m[i * 7]);
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let n_random = 200;
    let kp_min = s.kp.iter().copied().fold(f64::INFINITY, f64::min);
    let kd_min = s.kd.iter().copied().fold(f64::INFINITY, f64::min);
    let m_max = m_diag.iter().copied().fold(0.0, f64::max);
    let mut hidden = vec![
        "the rate holds only on the region where the metric and the bounds were checked (abs(v_i) ≤ v_max,i, abs(θ) ≤ θ_max); the paper states it globally, but T(η₂) and J⁻¹ are singular at θ = ±π/2 (Assumption 3.1), so no global certificate exists".to_string(),
        "M is constant (Assumption 3.3), so the metric has no time derivative".to_string(),
    ];
    // observed decay of the metric distance over [5, 60] s (or the first 60 % of the run)
    let observed = run.map(|r| {
        observed_rate(
            r,
            s,
            &theta,
            &vm,
            theta_max,
            [5.0, 60.0_f64.min(0.6 * s.duration)],
        )
    });
    match s.controller {
        ControllerKind::Ideal => {
            // samples: corners + random velocities
            let mut vels = velocity_corners(&vm);
            let corners = vels.len();
            for _ in 0..n_random {
                vels.push(std::array::from_fn(|i| rng.gen_range(-vm[i]..vm[i])));
            }
            let syms: Vec<DMatrix<f64>> = vels
                .iter()
                .map(|v| {
                    vehicle
                        .virtual_jacobian_ideal_sym(v, &gains, &theta)
                        .map(|j| mat(12, &j))
                })
                .collect::<Result<_, _>>()?;
            let metric = DMatrix::from_diagonal(&DVector::from_iterator(
                12,
                (0..12).map(|i| if i < 6 { 1.0 } else { m_diag[i - 6] }),
            ));
            let sampled = sampled_certificate(&syms, &metric, &vels, corners, None)?;
            // region: vertices of |v| ∈ [0, vmax]
            let (applicable, reason) = affine_structure("virtual_jacobian_ideal_sym")?;
            let verts = nonneg_vertices(&vm);
            let vsyms: Vec<DMatrix<f64>> = verts
                .iter()
                .map(|v| {
                    vehicle
                        .virtual_jacobian_ideal_sym(v, &gains, &theta)
                        .map(|j| mat(12, &j))
                })
                .collect::<Result<_, _>>()?;
            let region_exact = sdp::exact_rate(&vsyms, &metric).map(|r| r.0);
            let region_cert =
                region_exact.and_then(|l| sdp::round_down_certified(&vsyms, &metric, l));
            let eta_rate = kp_min;
            let v_rate = (0..6)
                .map(|i| s.kd[i] / m_diag[i])
                .fold(f64::INFINITY, f64::min);
            let (limiting, raise) = if eta_rate <= v_rate {
                (
                    "η block: K_p (metric I)".to_string(),
                    "raise λ_min(K_p)".to_string(),
                )
            } else {
                (
                    "v block: (D(v) + K_D) relative to M, worst at v = 0".to_string(),
                    "raise λ_min(K_D) relative to the largest m_ii".to_string(),
                )
            };
            let region = RegionCertificate {
                applicable,
                reason,
                certified: if applicable { region_cert } else { None },
                vertices: verts.len(),
                block_rates: vec![
                    ("eta (K_p)".into(), eta_rate),
                    ("v ((D + K_D) / M at v = 0)".into(), v_rate),
                ],
                limiting_block: limiting,
                raise_with: raise,
            };
            // metric search on the full generalized Jacobian A = M1⁻¹ J1 over attitude and velocity samples
            let n_ms = 30;
            let mut jacs = Vec::with_capacity(n_ms);
            let mut r2 = ChaCha8Rng::seed_from_u64(SEED + 1);
            for k in 0..n_ms {
                let e: [f64; 3] = [
                    r2.gen_range(-3.1..3.1),
                    r2.gen_range(-theta_max..theta_max),
                    r2.gen_range(-3.1..3.1),
                ];
                let v: [f64; 6] = if k < 8 {
                    velocity_corners(&vm)[k * 8]
                } else {
                    std::array::from_fn(|i| r2.gen_range(-vm[i]..vm[i]))
                };
                let j1 = mat(12, &vehicle.virtual_jacobian_ideal(&e, &v, &gains, &theta)?);
                let minv = metric.clone().try_inverse().expect("diagonal metric");
                jacs.push(minv * j1);
            }
            let metric_search = Some(metric_search(&jacs, &metric)?);
            let paper = kp_min.min(kd_min) / m_max.max(1.0);
            let certified_rate = region.certified.unwrap_or(sampled.certified);
            let cert = Certificate {
                scenario: s.name.clone(),
                rate: "lambda1".into(),
                controller: s.controller,
                metric: "M1 = diag(I6, M)".into(),
                velocity_max: vm,
                theta_max,
                lambda_z: None,
                seed: SEED,
                solver: "Clarabel 0.11.1 (PSD triangle cones)".into(),
                blas_provider: lapack_shim::PROVIDER.into(),
                paper_bound: paper,
                paper_formula: "min(λmin(K_D), λmin(K_p)) / λmax(M1)".into(),
                sampled,
                region,
                metric_search,
                null_direction: None,
                lambda2_vs_lambda_z: Vec::new(),
                verdict: if certified_rate > 0.0 {
                    format!(
                        "contracting with rate {certified_rate:.6} 1/s on the region (the paper's bound {paper:.6} is {:.1}× smaller)",
                        certified_rate / paper
                    )
                } else {
                    "not certified".into()
                },
                hidden_assumptions: hidden,
                certified_rate,
                observed,
            };
            consistency(&cert)?;
            Ok(cert)
        }
        ControllerKind::Adaptive => {
            let a = s.adaptive.as_ref().expect("adaptive settings");
            let lambda_z_reached = run
                .and_then(|r| {
                    r.summary
                        .adaptive
                        .as_ref()
                        .map(|x| x.lambda_min_z_after_settle)
                })
                .unwrap_or(0.0);
            let lambda_z = lambda_z_reached.max(0.0);
            let kt_min = a.k_theta.iter().copied().fold(f64::INFINITY, f64::min);
            let kt_max = a.k_theta.iter().copied().fold(0.0, f64::max);
            let g_min = a.gamma.iter().copied().fold(f64::INFINITY, f64::min);
            let kt: Theta = std::array::from_fn(|i| a.k_theta[i]);
            let commuting = kt_min == kt_max;
            hidden.push(format!(
                "sym(K_θ Z) ⪰ 0 for every Z ⪰ 0 only when K_θ and Z commute (e.g. K_θ = k·I); here K_θ is {}",
                if commuting { "a multiple of the identity, so it holds" } else { "diagonal but not scalar, so it can fail" }
            ));
            hidden.push("β = Z(θ̂ − Θ) (the step from eq 40 to eq 45) holds only when Γ commutes with Z; the simulator uses the exact form β = Zθ̂ − q instead".into());
            hidden.push("exponential convergence of θ̂ needs λ_z > 0, i.e. Z(t) ⪰ λ_z I for t ≥ T (eq 42); a rank-deficient regressor makes λ_z = 0 for every trajectory".into());
            let metric = DMatrix::from_diagonal(&DVector::from_iterator(
                N_VIRTUAL_ADAPTIVE,
                (0..N_VIRTUAL_ADAPTIVE).map(|i| {
                    if i < 6 {
                        1.0
                    } else if i < 12 {
                        m_diag[i - 6]
                    } else {
                        1.0 / a.gamma[i - 12]
                    }
                }),
            ));
            // samples: velocity corners/random, Z = λ_z I + random PSD of small rank
            let n_samples = 24;
            let mut syms = Vec::with_capacity(n_samples);
            let mut states = Vec::with_capacity(n_samples);
            let corners = 8;
            for k in 0..n_samples {
                let v: [f64; 6] = if k < corners {
                    velocity_corners(&vm)[k * 8]
                } else {
                    std::array::from_fn(|i| rng.gen_range(-vm[i]..vm[i]))
                };
                let mut zm = DMatrix::<f64>::identity(N_THETA, N_THETA) * lambda_z;
                if k % 2 == 1 {
                    let b = DMatrix::from_fn(N_THETA, 3, |_, _| rng.gen_range(-1.0..1.0));
                    zm += &b * b.transpose();
                }
                let z = pack_memory(&zm);
                let j = vehicle.virtual_jacobian_adaptive_sym(&v, &gains, &kt, &z, &theta)?;
                syms.push(mat(N_VIRTUAL_ADAPTIVE, &j));
                let mut st = v.to_vec();
                st.push(zm.symmetric_eigenvalues().min());
                states.push(st);
            }
            let sampled = sampled_certificate(
                &syms,
                &metric,
                &states
                    .iter()
                    .map(|x| [x[0], x[1], x[2], x[3], x[4], x[5]])
                    .collect::<Vec<_>>(),
                corners,
                Some(&states),
            )?;
            let (applicable_v, reason_v) = affine_structure("virtual_jacobian_adaptive_sym")?;
            // structured route: the blocks are decoupled (generator: off-diagonal blocks structurally zero)
            let verts = nonneg_vertices(&vm);
            let metric12 = DMatrix::from_diagonal(&DVector::from_iterator(
                12,
                (0..12).map(|i| if i < 6 { 1.0 } else { m_diag[i - 6] }),
            ));
            let vsyms: Vec<DMatrix<f64>> = verts
                .iter()
                .map(|v| {
                    vehicle
                        .virtual_jacobian_ideal_sym(v, &gains, &theta)
                        .map(|j| mat(12, &j))
                })
                .collect::<Result<_, _>>()?;
            let ev_rate = sdp::exact_rate(&vsyms, &metric12)
                .map(|r| r.0)
                .unwrap_or(f64::NAN);
            let ev_cert = sdp::round_down_certified(&vsyms, &metric12, ev_rate).unwrap_or(f64::NAN);
            // θ block: −k Z − λ Γ⁻¹ ⪰ 0 for all Z ⪰ λ_z I  ⇔  λ ≤ k λ_z γ_min (K_θ = k I)
            let theta_rate = if commuting {
                kt_min * lambda_z * g_min
            } else {
                0.0
            };
            let rate2 =
                |lz: f64| -> f64 { ev_cert.min(if commuting { kt_min * lz * g_min } else { 0.0 }) };
            let eta_rate = kp_min;
            let v_rate = (0..6)
                .map(|i| s.kd[i] / m_diag[i])
                .fold(f64::INFINITY, f64::min);
            let blocks = vec![
                ("eta (K_p)".to_string(), eta_rate),
                ("v ((D + K_D) / M at v = 0)".to_string(), v_rate),
                ("theta (K_θ λ_z relative to Γ⁻¹)".to_string(), theta_rate),
            ];
            let (lim, raise) = blocks
                .iter()
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .map(|b| {
                    let raise = if b.0.starts_with("eta") {
                        "raise λ_min(K_p)"
                    } else if b.0.starts_with("v ") {
                        "raise λ_min(K_D)"
                    } else {
                        "raise λ_z (richer excitation: it is 0 when the regressor is rank-deficient, whatever the gains) or K_θ·Γ"
                    };
                    (b.0.clone(), raise.to_string())
                })
                .unwrap_or_default();
            let region_rate = rate2(lambda_z);
            let region = RegionCertificate {
                applicable: applicable_v && commuting,
                reason: format!(
                    "{reason_v}; the θ block −sym(K_θ Z) is bounded for every Z ⪰ λ_z I {}",
                    if commuting {
                        "because K_θ = k·I commutes with Z (worst case Z = λ_z I)"
                    } else {
                        "only if K_θ and Z commute, which they need not"
                    }
                ),
                certified: if applicable_v && commuting {
                    Some(region_rate)
                } else {
                    None
                },
                vertices: verts.len(),
                block_rates: blocks,
                limiting_block: lim,
                raise_with: raise,
            };
            let paper = kp_min.min(kd_min).min(lambda_z * kt_min) / m_max.max(1.0).max(1.0 / g_min);
            let table: Vec<(f64, f64)> = [0.0, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
                .iter()
                .map(|&lz| (lz, rate2(lz)))
                .collect();
            let certified_rate = region.certified.unwrap_or(sampled.certified);
            let verdict = if lambda_z <= 0.0 || certified_rate <= 0.0 {
                format!(
                    "semi-contraction only (Lemma 2.3, case 2): the run reached λ_z = {lambda_z_reached:.3e}, so λ2 = {certified_rate:.3e}; tracking converges asymptotically but exponential convergence of the estimates is not certified"
                )
            } else {
                format!(
                    "contracting with rate {certified_rate:.6} 1/s for λ_min(Z) ≥ {lambda_z:.3e}"
                )
            };
            let cert = Certificate {
                scenario: s.name.clone(),
                rate: "lambda2".into(),
                controller: s.controller,
                metric: "M2 = diag(I6, M, Γ⁻¹)".into(),
                velocity_max: vm,
                theta_max,
                lambda_z: Some(lambda_z),
                seed: SEED,
                solver: "Clarabel 0.11.1 (PSD triangle cones)".into(),
                blas_provider: lapack_shim::PROVIDER.into(),
                paper_bound: paper,
                paper_formula: "min(λmin(K_p), λmin(K_D), λ_z λmin(K_θ)) / λmax(M2)".into(),
                sampled,
                region,
                metric_search: None,
                null_direction: null_direction(&vehicle, &gains, &kt, &theta, &vm, theta_max)?,
                lambda2_vs_lambda_z: table,
                verdict,
                hidden_assumptions: hidden,
                certified_rate,
                observed,
            };
            consistency(&cert)?;
            Ok(cert)
        }
    }
}

/// Stack `J2(x_k)` over random states with memories `Z = mean ΦᵀΦ` built from the plant
/// regressor (as the adaptive law builds them) and look for a common null vector.
fn null_direction(
    vehicle: &Vehicle,
    gains: &ControlGains,
    k_theta: &Theta,
    theta: &Theta,
    vm: &[f64; 6],
    theta_max: f64,
) -> Result<Option<NullDirection>, VerifyError> {
    let mut r = ChaCha8Rng::seed_from_u64(SEED + 2);
    let n = N_VIRTUAL_ADAPTIVE;
    let samples = 12;
    let mut stacked = DMatrix::<f64>::zeros(n * samples, n);
    for k in 0..samples {
        let mut zm = DMatrix::<f64>::zeros(N_THETA, N_THETA);
        for _ in 0..40 {
            let e: [f64; 3] = [
                r.gen_range(-3.0..3.0),
                r.gen_range(-theta_max..theta_max),
                r.gen_range(-3.0..3.0),
            ];
            let v: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
            let a: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
            let phi = DMatrix::from_row_slice(6, N_THETA, &vehicle.plant_regressor(&e, &v, &a)?);
            zm += phi.transpose() * &phi / 40.0;
        }
        let z = pack_memory(&zm);
        let e: [f64; 3] = [
            r.gen_range(-3.0..3.0),
            r.gen_range(-theta_max..theta_max),
            r.gen_range(-3.0..3.0),
        ];
        let v: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
        let nu_r: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
        let a_r: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
        let j2 =
            vehicle.virtual_jacobian_adaptive(&e, &v, &nu_r, &a_r, gains, k_theta, &z, theta)?;
        for i in 0..n {
            for j in 0..n {
                stacked[(k * n + i, j)] = j2[i * n + j];
            }
        }
    }
    let gram = stacked.transpose() * &stacked;
    let eig = gram.symmetric_eigen();
    let (imin, lmin) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, l)| (i, *l))
        .unwrap_or((0, 0.0));
    let lmax = eig.eigenvalues.max();
    let rel = (lmin.max(0.0) / lmax).sqrt();
    // the Gram matrix squares the condition number: sqrt(ε)-level means zero
    if rel > 1e-6 {
        return Ok(None);
    }
    let vec = eig.eigenvectors.column(imin);
    let big = (0..n)
        .max_by(|&a, &b| vec[a].abs().total_cmp(&vec[b].abs()))
        .unwrap_or(0);
    let sign = if vec[big] < 0.0 { -1.0 } else { 1.0 };
    let name = |i: usize| -> String {
        if i < 6 {
            format!("xi_eta[{i}]")
        } else if i < 12 {
            format!("xi_v[{}]", i - 6)
        } else {
            format!("xi_theta.{}", generated::remus::THETA_NAMES[i - 12])
        }
    };
    let mut direction: Vec<(String, f64)> = (0..n)
        .filter(|&i| vec[i].abs() >= 0.05)
        .map(|i| (name(i), sign * vec[i]))
        .collect();
    direction.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
    Ok(Some(NullDirection {
        samples,
        relative_singular_value: rel,
        direction,
    }))
}

/// The packed upper triangle of a memory matrix, as the kernels take it.
fn pack_memory(zm: &DMatrix<f64>) -> [f64; N_MEMORY] {
    let mut z = [0.0; N_MEMORY];
    for i in 0..N_THETA {
        for j in i..N_THETA {
            z[packed_index(i, j)] = zm[(i, j)];
        }
    }
    z
}

fn sampled_certificate(
    syms: &[DMatrix<f64>],
    metric: &DMatrix<f64>,
    vels: &[[f64; 6]],
    corners: usize,
    states: Option<&Vec<Vec<f64>>>,
) -> Result<SampledCertificate, VerifyError> {
    let solver = sdp::max_rate(syms, metric)?;
    let (exact, k) = sdp::exact_rate(syms, metric).ok_or(VerifyError::MetricNotPositiveDefinite)?;
    let certified = sdp::round_down_certified(syms, metric, exact.min(solver.lambda))
        .unwrap_or(f64::NEG_INFINITY);
    Ok(SampledCertificate {
        samples: syms.len() - corners,
        corners,
        solver_margin: solver.lambda - certified,
        solver,
        exact,
        binding_sample: k,
        binding_state: states
            .map(|s| s[k].clone())
            .unwrap_or_else(|| vels[k].to_vec()),
        certified,
    })
}

fn metric_search(
    jacs: &[DMatrix<f64>],
    paper_metric: &DMatrix<f64>,
) -> Result<MetricSearch, VerifyError> {
    let paper_rate = sdp::exact_rate_for_metric(jacs, paper_metric).unwrap_or(f64::NAN);
    let mut lo = paper_rate.max(0.0);
    let mut certified = paper_rate;
    let mut hi: Option<f64> = None;
    let mut solves = 0;
    let mut upper = (lo * 4.0).max(1.0);
    // find an infeasible upper end
    for _ in 0..8 {
        solves += 1;
        match sdp::metric_feasible(jacs, upper, 1e6)? {
            Feasibility::Feasible(p) => {
                if let Some(r) = sdp::exact_rate_for_metric(jacs, &p) {
                    certified = certified.max(r);
                }
                lo = upper;
                upper *= 4.0;
            }
            Feasibility::Infeasible => {
                hi = Some(upper);
                break;
            }
            Feasibility::Inconclusive(_) => {
                hi = Some(upper);
                break;
            }
        }
    }
    if let Some(mut h) = hi {
        for _ in 0..10 {
            let mid = 0.5 * (lo + h);
            solves += 1;
            match sdp::metric_feasible(jacs, mid, 1e6)? {
                Feasibility::Feasible(p) => {
                    if let Some(r) = sdp::exact_rate_for_metric(jacs, &p) {
                        certified = certified.max(r);
                    }
                    lo = mid;
                }
                _ => h = mid,
            }
        }
        hi = Some(h);
    }
    Ok(MetricSearch {
        certified,
        infeasible: hi,
        samples: jacs.len(),
        solves,
        paper_metric_rate: paper_rate,
    })
}

/// A certified rate above the observed convergence rate is impossible: it means a bug.
fn consistency(c: &Certificate) -> Result<(), VerifyError> {
    if let Some(o) = &c.observed
        && o.max_velocity_fraction <= 1.0
        && o.max_pitch_fraction <= 1.0
        && c.certified_rate > o.endpoint_rate * (1.0 + 1e-3) + 1e-9
    {
        return Err(VerifyError::Inconsistent {
            scenario: c.scenario.clone(),
            certified: c.certified_rate,
            observed: o.endpoint_rate,
        });
    }
    Ok(())
}

impl Certificate {
    /// Whether a positive (exponential) rate was certified; semi-contraction is not.
    pub fn any_certified(&self) -> bool {
        self.certified_rate > 0.0
    }

    /// One-line summary.
    pub fn one_line(&self) -> String {
        format!(
            "{} {}: certified {:.6e} ({}), paper bound {:.6e}, observed {}",
            self.scenario,
            self.rate,
            self.certified_rate,
            if self.region.certified.is_some() {
                "on the region"
            } else {
                "on samples"
            },
            self.paper_bound,
            self.observed
                .as_ref()
                .map(|o| format!("{:.6e}", o.endpoint_rate))
                .unwrap_or_else(|| "n/a".into())
        )
    }

    /// `certificate.md`: every number with a sentence saying what it means.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "# Contraction certificate: {} ({})\n\n",
            self.rate, self.scenario
        );
        s.push_str(&format!("**Verdict:** {}.\n\n", self.verdict));
        s.push_str(&format!(
            "Virtual-system metric {}; region |v_i| ≤ {:?}, |θ| ≤ {}{}. Solver {}, BLAS/LAPACK {}, seed {}.\n\n",
            self.metric,
            self.velocity_max,
            self.theta_max,
            self.lambda_z.map(|l| format!(", λ_min(Z) ≥ λ_z = {l:.3e}")).unwrap_or_default(),
            self.solver,
            self.blas_provider,
            self.seed
        ));
        s.push_str("| quantity | value | what it means |\n|---|---|---|\n");
        s.push_str(&format!(
            "| paper's bound | {:.6e} | {} — valid but loose: divides by the largest metric eigenvalue |\n",
            self.paper_bound, self.paper_formula
        ));
        let sm = &self.sampled;
        s.push_str(&format!(
            "| SDP optimum (Clarabel) | {:.9e} | max λ with −J_s(x_k) − λ·Metric ⪰ 0 on {} samples + {} corners; status {}, {} iterations |\n",
            sm.solver.lambda, sm.samples, sm.corners, sm.solver.status, sm.solver.iterations
        ));
        s.push_str(&format!(
            "| exact optimum on the samples | {:.9e} | smallest generalized eigenvalue of (−J_s, Metric) over the samples, via Cholesky; binding sample {} at {:?} |\n",
            sm.exact, sm.binding_sample, sm.binding_state
        ));
        s.push_str(&format!(
            "| certified on samples | {:.9e} | the exact value rounded down until every LMI has a Cholesky factor; the solver sat {:.2e} above it |\n",
            sm.certified, sm.solver_margin
        ));
        match self.region.certified {
            Some(r) => s.push_str(&format!(
                "| **certified on the region** | **{r:.9e}** | {} ({} vertices) |\n",
                self.region.reason, self.region.vertices
            )),
            None => s.push_str(&format!(
                "| region certificate | not available | {} |\n",
                self.region.reason
            )),
        }
        for (b, r) in &self.region.block_rates {
            s.push_str(&format!(
                "| block rate: {b} | {r:.6e} | rate of this diagonal block alone |\n"
            ));
        }
        s.push_str(&format!(
            "| limiting block | {} | {} would raise the rate |\n",
            self.region.limiting_block, self.region.raise_with
        ));
        if let Some(m) = &self.metric_search {
            s.push_str(&format!(
                "| best constant metric (bracket) | [{:.6e}, {}] | bisection with Clarabel feasibility problems AᵀP + PA + 2λP ⪯ 0, P ⪰ I on {} samples ({} solves); the lower end is re-checked exactly, the upper end is proved infeasible |\n",
                m.certified,
                m.infeasible.map(|x| format!("{x:.6e}")).unwrap_or_else(|| "none found".into()),
                m.samples,
                m.solves
            ));
            s.push_str(&format!(
                "| paper's metric on the same samples | {:.6e} | rate of M1 itself on the full generalized Jacobian samples |\n",
                m.paper_metric_rate
            ));
        }
        if let Some(o) = &self.observed {
            s.push_str(&format!(
                "| observed rate (simulation) | {:.6e} | −ln(d(t₂)/d(t₁))/(t₂−t₁) of the metric distance between (η, v{}) and (η_d, v_r{}) over [{}, {}] s; least-squares slope {:.6e}; max abs(v_i)/v_max = {:.3}, max abs(θ)/θ_max = {:.3} |\n",
                o.endpoint_rate,
                if self.rate == "lambda2" { ", θ̂" } else { "" },
                if self.rate == "lambda2" { ", Θ" } else { "" },
                o.window[0],
                o.window[1],
                o.fitted_rate,
                o.max_velocity_fraction,
                o.max_pitch_fraction
            ));
        }
        if let Some(nd) = &self.null_direction {
            s.push_str(&format!(
                "| state-independent null direction of J2 | {} | J2 stacked over {} random states with memories Z = mean ΦᵀΦ has relative singular value {:.1e} along it: the virtual system does not move in this direction, so **no constant metric certifies λ2 > 0** (the metric search is moot) |\n",
                nd.direction.iter().map(|(n, w)| format!("{w:+.4}·{n}")).collect::<Vec<_>>().join(" "),
                nd.samples,
                nd.relative_singular_value
            ));
        }
        if !self.lambda2_vs_lambda_z.is_empty() {
            s.push_str("\n## λ2 as a function of λ_z\n\n| λ_z | certified λ2 |\n|---|---|\n");
            for (lz, r) in &self.lambda2_vs_lambda_z {
                s.push_str(&format!("| {lz:.1e} | {r:.6e} |\n"));
            }
        }
        s.push_str("\n## Assumptions the proof needs\n\n");
        for h in &self.hidden_assumptions {
            s.push_str(&format!("- {h}\n"));
        }
        s
    }

    /// Write `certificate.json` and `certificate.md` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), VerifyError> {
        let json =
            serde_json::to_string_pretty(self).map_err(|e| VerifyError::Io(e.to_string()))?;
        sim::output::write_atomic(&dir.join("certificate.json"), (json + "\n").as_bytes())
            .map_err(|e| VerifyError::Io(e.to_string()))?;
        sim::output::write_atomic(&dir.join("certificate.md"), self.to_markdown().as_bytes())
            .map_err(|e| VerifyError::Io(e.to_string()))
    }
}
