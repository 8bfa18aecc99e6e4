//! λ2 of the adaptive controller (eqs 46-50): the sampled certificate over states and
//! memories `Z`, the region certificate, and the structural null direction in which no
//! constant metric can certify a positive rate.
use super::*;

pub(super) fn certify_adaptive(
    s: &Scenario,
    run: Option<&RunOutput>,
    ctx: &mut Context,
) -> Result<Certificate, VerifyError> {
    let a = s.adaptive().ok_or_else(|| {
        VerifyError::Solver(format!(
            "scenario `{}` is adaptive but has no [adaptive] settings",
            s.name()
        ))
    })?;
    let (measured, z_norm) = run
        .and_then(|r| r.summary.adaptive.as_ref())
        .map(|x| {
            let norm = x
                .final_z_eigenvalues
                .iter()
                .fold(0.0f64, |m, e| m.max(e.abs()));
            (x.lambda_min_z_after_settle, norm)
        })
        .unwrap_or((f64::NAN, 0.0));
    let null_pair = structural_null_pair(&ctx.model);
    let lz = decide_lambda_z(measured, z_norm, ctx.nt, null_pair.as_deref());
    let lambda_z = lz.used;
    let kt: Vec<f64> = a.k_theta.clone();
    let kt_min = kt.iter().copied().fold(f64::INFINITY, f64::min);
    let kt_max = kt.iter().copied().fold(0.0, f64::max);
    let g_min = a.gamma.iter().copied().fold(f64::INFINITY, f64::min);
    let scalar_kt = kt_min == kt_max;
    ctx.hidden.push(format!(
        "sym(K_θ Z) ⪰ 0 for every Z ⪰ 0 only when K_θ and Z commute (e.g. K_θ = k·I); here K_θ is {}",
        if scalar_kt { "a multiple of the identity, so it holds" } else { "diagonal but not scalar, so it can fail" }
    ));
    ctx.hidden.push("β = Z(θ̂ − Θ) (the step from eq 40 to eq 45) holds only when Γ commutes with Z; the simulator uses the exact form β = Zθ̂ − q instead".into());
    ctx.hidden.push("exponential convergence of θ̂ needs λ_z > 0, i.e. Z(t) ⪰ λ_z I for t ≥ T (eq 42); a rank-deficient regressor makes λ_z = 0 for every trajectory".into());
    let inv_gamma: Vec<f64> = a.gamma.iter().map(|g| 1.0 / g).collect();
    let metric = virtual_metric(&ctx.inertia, &inv_gamma);
    let sampled = adaptive_samples(ctx, &kt, lambda_z, &metric)?;
    // region: kernel at the |v| vertices with Z = λ_z I (the worst case, see reason)
    let verts = abs_velocity_vertices(&ctx.vm);
    let region_syms = |ctx: &Context, lz: f64| {
        let z = ctx.pack_memory(&(DMatrix::<f64>::identity(ctx.nt, ctx.nt) * lz));
        ctx.enclosed_parts(&verts, &inv_gamma, |c, v| c.j2_sym_enclosed(v, &kt, &z))
    };
    let f = &ctx.facts;
    let applicable = match (
        &f.sym_adaptive_affine_in_abs_v,
        f.sym_adaptive_memory_block_exact,
    ) {
        (Ok(()), true) => Ok(()),
        (Err(e), _) => Err(e.clone()),
        (Ok(()), false) => Err("depends on Z other than through the block −½(K_θZ + ZK_θ)".into()),
    };
    let mut assumptions = if scalar_kt {
        Vec::new()
    } else {
        vec![
            "sym(K_θ (Z − λ_z I)) ⪰ 0 along the run (K_θ is not a multiple of the identity)"
                .to_string(),
        ]
    };
    if lambda_z > 0.0 {
        assumptions.push(format!(
            "Z(t) ⪰ λ_z I with λ_z = {lambda_z:.3e} on [{}, {}] s (measured in the simulation, not proved; before {} s no positive rate is proved)",
            s.settle_time(),
            s.duration(),
            s.settle_time()
        ));
    }
    let (syms0, radii0) = region_syms(ctx, lambda_z)?;
    let mut region = region_certificate(
        &syms0,
        &radii0,
        &metric,
        &verts,
        applicable.clone(),
        assumptions,
    )?;
    region.reason = format!(
        "{}; Z enters only through the θ block −½(K_θZ + ZK_θ) (generator), which for K_θ = k·I is −kZ ⪯ −kλ_z I whenever Z ⪰ λ_z I, so Z = λ_z I is the worst case",
        region.reason
    );
    let theta_rate = if scalar_kt {
        kt_min * lambda_z * g_min
    } else {
        0.0
    };
    set_block_rates(
        ctx,
        &mut region,
        Some(("theta (K_θ λ_z relative to Γ⁻¹)".into(), theta_rate)),
    );
    let mut table = Vec::new();
    for lz_k in [0.0, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0] {
        let (syms, radii) = region_syms(ctx, lz_k)?;
        let rate = sdp::exact_rate(&syms, &metric)
            .filter(|_| applicable.is_ok())
            .and_then(|(e, _)| verified::proved_rate_within(&syms, &radii, &metric, e))
            .map_or(0.0, |p| p.rate.max(0.0));
        table.push((lz_k, rate));
    }
    let (kp_min, kd_min, m_max) = paper_terms(ctx);
    let paper = kp_min.min(kd_min).min(lambda_z * kt_min) / m_max.max(1.0).max(1.0 / g_min);
    let null_direction = null_direction(ctx, &kt)?;
    let theta_err: Vec<f64> = (0..ctx.nt)
        .map(|i| a.theta_hat0[i] - ctx.theta[i])
        .collect();
    let reason = lz.reason.clone();
    let parts = RateParts {
        rate: "lambda2",
        metric_name: "M2 = diag(I6, M, Γ⁻¹)",
        metric,
        lambda_z: Some(lz),
        paper_bound: paper,
        paper_formula: "min(λmin(K_p), λmin(K_D), λ_z λmin(K_θ)) / λmax(M2)",
        sampled,
        region,
        metric_search: None,
        null_direction,
        lambda2_vs_lambda_z: table,
        theta_err,
    };
    assemble(ctx, s, run, parts, |rate, scope| {
        if rate <= 0.0 {
            format!(
                "semi-contraction only (Lemma 2.3, case 2): λ_z = {lambda_z} ({reason}), so no positive λ2 is certified; tracking converges asymptotically but exponential convergence of the estimates is not certified"
            )
        } else {
            format!("contracting with rate {rate:.6} 1/s {scope} for λ_min(Z) ≥ {lambda_z:.3e}")
        }
    })
}

/// Sampled λ2 certificate: velocities at every vertex, `v = 0`, random; `Z = λ_z I` plus a
/// random low-rank PSD term on every other sample.
pub(super) fn adaptive_samples(
    ctx: &mut Context,
    kt: &[f64],
    lambda_z: f64,
    metric: &DMatrix<f64>,
) -> Result<SampledCertificate, VerifyError> {
    let nt = ctx.nt;
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let vels = velocity_samples(&ctx.vm, 16, &mut rng);
    let mut syms = Vec::with_capacity(vels.len());
    let mut states = Vec::with_capacity(vels.len());
    for (k, v) in vels.iter().enumerate() {
        let mut zm = DMatrix::<f64>::identity(nt, nt) * lambda_z;
        if k % 2 == 1 {
            let b = DMatrix::from_fn(nt, 3, |_, _| rng.gen_range(-1.0..1.0));
            zm += &b * b.transpose();
        }
        let z = ctx.pack_memory(&zm);
        let j = ctx.j2_sym(v, kt, &z)?;
        syms.push(mat(12 + nt, &j));
        let mut st = v.to_vec();
        st.push(zm.symmetric_eigenvalues().min());
        states.push(st);
    }
    sampled_certificate(ctx, &syms, metric, &states, 64)
}

/// Stack `J2(x_k)` over random states with memories `Z = mean ΦᵀΦ` built from the plant
/// regressor (as the adaptive law builds them) and look for a common null vector (SVD,
/// with the shared rank tolerance).
pub(super) fn null_direction(
    ctx: &Context,
    k_theta: &[f64],
) -> Result<Option<NullDirection>, VerifyError> {
    let mut r = ChaCha8Rng::seed_from_u64(SEED + 2);
    let (vm, theta_max) = (ctx.vm, ctx.theta_max);
    let nt = ctx.nt;
    let n = 12 + nt;
    let samples = 12;
    let mut stacked = DMatrix::<f64>::zeros(n * samples, n);
    let attitude = |r: &mut ChaCha8Rng| -> [f64; 3] {
        [
            r.gen_range(-3.0..3.0),
            r.gen_range(-theta_max..theta_max),
            r.gen_range(-3.0..3.0),
        ]
    };
    for k in 0..samples {
        let mut zm = DMatrix::<f64>::zeros(nt, nt);
        for _ in 0..40 {
            let e = attitude(&mut r);
            let v: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
            let acc: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
            let phi = DMatrix::from_row_slice(6, nt, &ctx.plant_regressor(&e, &v, &acc)?);
            zm += phi.transpose() * &phi / 40.0;
        }
        let z = ctx.pack_memory(&zm);
        let e = attitude(&mut r);
        let v: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
        let nu_r: [f64; 6] = std::array::from_fn(|i| r.gen_range(-vm[i]..vm[i]));
        let a_r: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
        let j2 = ctx.j2(&e, &v, &nu_r, &a_r, k_theta, &z)?;
        for i in 0..n {
            for j in 0..n {
                stacked[(k * n + i, j)] = j2[i * n + j];
            }
        }
    }
    let (rank, vecs) = verified::numerical_rank(&stacked);
    if rank.rank == n {
        return Ok(None);
    }
    let last = rank.singular_values.len() - 1;
    let rel = rank.singular_values[last] / rank.sigma_max;
    let vec = vecs.column(last);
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
            format!("xi_theta.{}", ctx.model.layout().theta_names[i - 12])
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
        relative_tolerance: rank.tolerance / rank.sigma_max,
        direction,
    }))
}
