//! λ1 of the ideal controller (eqs 32-36): the sampled and the region certificate in the
//! paper's metric, and the metric search that looks for a better one (every Clarabel
//! status kept, the found rate proved on the samples).
use super::*;

pub(super) fn certify_ideal(
    s: &Scenario,
    run: Option<&RunOutput>,
    ctx: &mut Context,
) -> Result<Certificate, VerifyError> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let metric = virtual_metric(&ctx.inertia, &[]);
    let vels = velocity_samples(&ctx.vm, 200, &mut rng);
    let sym_at = |ctx: &Context, v: &[f64; 6]| -> Result<DMatrix<f64>, VerifyError> {
        Ok(mat(12, &ctx.j1_sym(v)?))
    };
    let syms: Vec<DMatrix<f64>> = vels
        .iter()
        .map(|v| sym_at(ctx, v))
        .collect::<Result<_, _>>()?;
    let states: Vec<Vec<f64>> = vels.iter().map(|v| v.to_vec()).collect();
    let sampled = sampled_certificate(ctx, &syms, &metric, &states, 64)?;
    let verts = abs_velocity_vertices(&ctx.vm);
    let (vsyms, radii) = ctx.enclosed_parts(&verts, &[], |c, v| c.j1_sym_enclosed(v))?;
    let applicable = ctx.facts.sym_ideal_affine_in_abs_v.clone();
    let mut region = region_certificate(&vsyms, &radii, &metric, &verts, applicable, Vec::new())?;
    set_block_rates(ctx, &mut region, None);
    let metric_search = Some(metric_search(ctx, &metric)?);
    let (kp_min, kd_min, m_max) = paper_terms(ctx);
    let paper = kp_min.min(kd_min) / m_max.max(1.0);
    let parts = RateParts {
        rate: "lambda1",
        metric_name: "M1 = diag(I6, M)",
        metric,
        lambda_z: None,
        paper_bound: paper,
        paper_formula: "min(λmin(K_D), λmin(K_p)) / λmax(M1)",
        sampled,
        region,
        metric_search,
        null_direction: None,
        lambda2_vs_lambda_z: Vec::new(),
        theta_err: Vec::new(),
    };
    assemble(ctx, s, run, parts, |rate, scope| {
        if rate > 0.0 {
            format!(
                "contracting with rate {rate:.6} 1/s {scope} (the paper's bound {paper:.6} is {:.1}× smaller)",
                rate / paper
            )
        } else {
            format!("no positive rate certified: {scope}")
        }
    })
}

/// Jacobians of the ideal virtual system relative to the metric, `M1⁻¹ J1`, at attitudes
/// spanning `|θ| ≤ θ_max` and velocities at every box vertex, `v = 0` and random points.
pub(super) fn metric_search_samples(
    ctx: &Context,
    metric: &DMatrix<f64>,
) -> Result<Vec<DMatrix<f64>>, VerifyError> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 1);
    let verts = velocity_vertices(&ctx.vm);
    let minv = metric
        .clone()
        .try_inverse()
        .ok_or(VerifyError::MetricNotPositiveDefinite)?;
    let mut jacs = Vec::new();
    for (k, e) in attitude_grid(ctx.theta_max).iter().enumerate() {
        let v = match k % 3 {
            0 => verts[(k * 7) % verts.len()],
            1 => [0.0; 6],
            _ => std::array::from_fn(|i| rng.gen_range(-ctx.vm[i]..=ctx.vm[i])),
        };
        let j1 = mat(12, &ctx.j1(e, &v)?);
        jacs.push(&minv * j1);
    }
    Ok(jacs)
}

pub(super) fn metric_search(
    ctx: &mut Context,
    paper_metric: &DMatrix<f64>,
) -> Result<MetricSearch, VerifyError> {
    let jacs = metric_search_samples(ctx, paper_metric)?;
    let paper_rate = sdp::exact_rate_for_metric(&jacs, paper_metric).unwrap_or(f64::NAN);
    let mut lo = paper_rate.max(0.0);
    let mut certified = proved_metric_rate(&jacs, paper_metric).unwrap_or(f64::NEG_INFINITY);
    let mut hi: Option<(f64, bool)> = None;
    let mut calls = Vec::new();
    let ask = |lambda: f64, calls: &mut Vec<SolverCall>| -> Result<Feasibility, VerifyError> {
        let ans = sdp::metric_feasible(&jacs, lambda, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?;
        calls.push(SolverCall {
            purpose: format!("metric with rate {lambda:.6e}"),
            status: ans.status.clone(),
            iterations: ans.iterations,
            interpretation: match &ans.verdict {
                Feasibility::Feasible(_) => {
                    "metric returned; its rate re-derived and proved by the verified test".into()
                }
                Feasibility::Infeasible { verified: true } => {
                    "infeasible, proved from the dual certificate".into()
                }
                Feasibility::Infeasible { verified: false } => {
                    "solver says infeasible (not verified)".into()
                }
                Feasibility::Unknown => "unknown: no verdict".into(),
            },
        });
        Ok(ans.verdict)
    };
    let mut upper = (lo * 4.0).max(1.0);
    let mut unknown_upper = None;
    for _ in 0..8 {
        match ask(upper, &mut calls)? {
            Feasibility::Feasible(p) => {
                certified =
                    certified.max(proved_metric_rate(&jacs, &p).unwrap_or(f64::NEG_INFINITY));
                lo = upper;
                upper *= 4.0;
            }
            Feasibility::Infeasible { verified } => {
                hi = Some((upper, verified));
                break;
            }
            // unknown: no claim, but bisect below it
            Feasibility::Unknown => {
                unknown_upper = Some(upper);
                break;
            }
        }
    }
    // bisection: `h` is the smallest λ not shown feasible; only "infeasible" answers make a claim
    if let Some(mut h) = hi.map(|x| x.0).or(unknown_upper) {
        for _ in 0..10 {
            let mid = 0.5 * (lo + h);
            match ask(mid, &mut calls)? {
                Feasibility::Feasible(p) => {
                    certified =
                        certified.max(proved_metric_rate(&jacs, &p).unwrap_or(f64::NEG_INFINITY));
                    lo = mid;
                }
                Feasibility::Infeasible { verified } => {
                    h = mid;
                    hi = Some((mid, verified));
                }
                Feasibility::Unknown => h = mid,
            }
        }
    }
    ctx.calls.extend(calls.iter().cloned());
    Ok(MetricSearch {
        certified,
        infeasible: hi.map(|h| h.0),
        infeasible_verified: hi.is_some_and(|h| h.1),
        metric_bounds: format!("constant metrics P with I ⪯ P ⪯ {METRIC_CAP:e}·I"),
        samples: jacs.len(),
        calls,
        paper_metric_rate: paper_rate,
    })
}

/// The rate of metric `P` on the samples `A_k`, proved: `−sym(P A_k) − λP ≻ 0` for all `k`.
pub(super) fn proved_metric_rate(jacs: &[DMatrix<f64>], p: &DMatrix<f64>) -> Option<f64> {
    let p = 0.5 * (p + p.transpose());
    let syms = sdp::metric_sym_parts(jacs, &p);
    let (exact, _) = sdp::exact_rate(&syms, &p)?;
    verified::proved_rate(&syms, &p, exact).map(|r| r.rate)
}
