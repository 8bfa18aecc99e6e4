//! `certificate.md` and the one-line summary: every number with a sentence saying what it
//! means and how it was proved.

use super::Certificate;

use sim::output::{human, human_list};

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.9e}")
    } else {
        "not proved".into()
    }
}

/// A bound for people: four decimals between 0.01 and 1000, else three significant
/// digits in exponent form.
fn short(x: f64) -> String {
    if !x.is_finite() {
        "not proved".into()
    } else if (0.01..1000.0).contains(&x.abs()) {
        format!("{x:.4}")
    } else {
        format!("{x:.3e}")
    }
}

impl Certificate {
    /// One-line summary.
    pub fn one_line(&self) -> String {
        format!(
            "{} {}: certified {:.6e} ({}), paper bound {:.6e}, observed {}; covers this run: {}; proves this run as configured: {}",
            self.scenario,
            self.rate,
            self.certified_rate,
            self.scope,
            self.paper_bound,
            self.observed
                .as_ref()
                .map(|o| format!("{:.6e}", o.endpoint_rate))
                .unwrap_or_else(|| "n/a".into()),
            self.invariance.status,
            if self.proves_this_run { "yes" } else { "no" }
        ) + &self.robust_tube.as_ref().map_or(String::new(), |t| {
            format!(
                "; robust tube ({}): {}",
                t.parameter_box.description,
                t.one_line()
            )
        }) + &self
            .sampled_data
            .as_ref()
            .map_or(String::new(), |d| format!("; {}", d.one_line()))
    }

    /// `certificate.md`.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "# Contraction certificate: {} ({})\n\n",
            self.rate, self.scenario
        );
        s.push_str(&format!("**Verdict:** {}.\n\n", self.verdict));
        s.push_str(&format!(
            "**The certificate covers this run:** {}.\n\n",
            self.invariance.status
        ));
        if self.proves_this_run {
            s.push_str("**Proves this run as configured:** yes.\n\n");
        } else {
            s.push_str("**Proves this run as configured:** no —\n\n");
            for w in &self.not_proved_because {
                s.push_str(&format!("- {w}\n"));
            }
            s.push('\n');
        }
        let p = &self.provenance;
        s.push_str(&format!(
            "Model `{}` (`{}`, SHA-256 {}); scenario `{}` (SHA-256 {}); tool {}; Clarabel {}; BLAS/LAPACK {}; seed {}; schema {}.\n\n",
            p.model, p.model_file, p.model_sha256, p.scenario, p.scenario_sha256, p.tool_version, p.clarabel_version, p.blas_provider, p.seed, p.schema_version
        ));
        s.push_str(&format!(
            "Virtual-system metric {}; region |v_i| ≤ {}, |θ| ≤ {}{}.\n\n",
            self.metric,
            human_list(&self.velocity_max),
            human(self.theta_max),
            self.lambda_z
                .as_ref()
                .map(|l| format!(", λ_min(Z) ≥ λ_z = {} ({})", human(l.used), l.reason))
                .unwrap_or_default(),
        ));
        self.push_table(&mut s);
        self.push_proofs(&mut s);
        self.push_invariance(&mut s);
        if let Some(t) = &self.robust_tube {
            push_tube(&mut s, "Robust tube", t);
        }
        if let Some(d) = &self.sampled_data {
            push_sampled(&mut s, d);
        }
        if !self.lambda2_vs_lambda_z.is_empty() {
            s.push_str("\n## λ2 as a function of λ_z\n\nEach row: `virtual_jacobian_adaptive_sym` evaluated at the 64 vertices with Z = λ_z I, rate found by exact eigenvalues and proved by the verified test (0: no positive rate proved).\n\n| λ_z | proved λ2 |\n|---|---|\n");
            for (lz, r) in &self.lambda2_vs_lambda_z {
                s.push_str(&format!("| {lz:.1e} | {r:.6e} |\n"));
            }
        }
        s.push_str(
            "\n## Solver calls\n\n| purpose | status | iterations | meaning |\n|---|---|---|---|\n",
        );
        for c in &self.solver_calls {
            s.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                c.purpose, c.status, c.iterations, c.interpretation
            ));
        }
        s.push_str("\n## Assumptions the proof needs\n\n");
        for h in &self.hidden_assumptions {
            s.push_str(&format!("- {h}\n"));
        }
        s
    }

    fn push_table(&self, s: &mut String) {
        s.push_str("| quantity | value | what it means |\n|---|---|---|\n");
        s.push_str(&format!(
            "| paper's bound | {:.6e} | {} — valid but loose: divides by the largest metric eigenvalue |\n",
            self.paper_bound, self.paper_formula
        ));
        let sm = &self.sampled;
        s.push_str(&format!(
            "| SDP optimum (Clarabel, found) | {:.9e} | max λ with −J_s(x_k) − λ·Metric ⪰ 0 on {} samples (all {} sign patterns of the velocity box, v = 0, random states); status {}, {} iterations |\n",
            sm.solver.lambda, sm.samples, sm.vertices, sm.solver.status, sm.solver.iterations
        ));
        s.push_str(&format!(
            "| exact optimum on the samples (found) | {:.9e} | smallest generalized eigenvalue of (−J_s, Metric) over the samples; binding sample {} at {:?} |\n",
            sm.exact, sm.binding_sample, sm.binding_state
        ));
        s.push_str(&format!(
            "| rate at the {} samples (sampled, not proved on the region) | {} | the LMI at each sample passed the verified test (see How this was checked), which says nothing between samples; the solver sat {:.2e} above it |\n",
            sm.samples, num(sm.certified), sm.solver_margin
        ));
        match self.region.certified {
            Some(r) => s.push_str(&format!(
                "| **certified {}** | **{r:.9e}** | {} ({} vertices; binding vertex abs(v) = {:?}) |\n",
                self.scope, self.region.reason, self.region.vertices, self.region.binding_vertex
            )),
            None => s.push_str(&format!(
                "| region certificate | not proved | {}; exact optimum at the vertices {:.6e} (binding vertex abs(v) = {:?}) |\n",
                self.region.reason, self.region.exact, self.region.binding_vertex
            )),
        }
        for (b, r) in &self.region.block_rates {
            s.push_str(&format!("| block rate: {b} | {r:.6e} | rate of this diagonal block alone (formula, not proved) |\n"));
        }
        s.push_str(&format!(
            "| limiting block | {} | {} would raise the rate |\n",
            self.region.limiting_block, self.region.raise_with
        ));
        if let Some(m) = &self.metric_search {
            let upper = match (m.infeasible, m.infeasible_verified) {
                (Some(x), true) => {
                    format!("{x:.6e} (infeasible, proved from the dual certificate)")
                }
                (Some(x), false) => format!("{x:.6e} (solver says infeasible, not verified)"),
                (None, _) => "none found".into(),
            };
            s.push_str(&format!(
                "| best constant metric on {} samples (bracket) | [{}, {}] | bisection over {}: AᵀP + PA + 2λP ⪯ 0 at attitudes spanning abs(θ) ≤ θ_max; the lower end is a metric proved by the verified test; {} solver calls |\n",
                m.samples, num(m.certified), upper, m.metric_bounds, m.calls.len()
            ));
            s.push_str(&format!(
                "| paper's metric on the same samples (found) | {:.6e} | rate of M1 itself on the full generalized Jacobian samples |\n",
                m.paper_metric_rate
            ));
        }
        if let Some(o) = &self.observed {
            let adaptive = self.rate == "lambda2";
            s.push_str(&format!(
                "| observed rate (simulation) | {:.6e} | −ln(d(t₂)/d(t₁))/(t₂−t₁) of the metric distance between (η, v{}) and (η_d, v_r{}) over [{}, {}] s (the window ends at 60 s, at 60 % of the run or where the distance has fallen by 10⁶, below which integration error sets the decay); least-squares slope {:.6e}; observed max abs(v_i)/v_max = {:.3}, max abs(θ)/θ_max = {:.3} |\n",
                o.endpoint_rate,
                if adaptive { ", θ̂" } else { "" },
                if adaptive { ", Θ" } else { "" },
                human(o.window[0]), human(o.window[1]), o.fitted_rate, o.max_velocity_fraction, o.max_pitch_fraction
            ));
        }
        if let Some(nd) = &self.null_direction {
            s.push_str(&format!(
                "| state-independent null direction of J2 | {} | J2 stacked over {} random states with memories Z = mean ΦᵀΦ has relative singular value {:.1e} (rank tolerance {:.1e}) along it: the virtual system does not move in this direction, so **no constant metric certifies λ2 > 0** |\n",
                nd.direction.iter().map(|(n, w)| format!("{w:+.4}·{n}")).collect::<Vec<_>>().join(" "),
                nd.samples, nd.relative_singular_value, nd.relative_tolerance
            ));
        }
    }

    fn push_proofs(&self, s: &mut String) {
        s.push_str("\n## How this was checked\n\nNumbers called *certified* passed a test that is a proof in IEEE double precision: a Cholesky factorisation of −S − λ·Metric − c·I with a rigorous shift c (Demmel's backward-error bound of floating-point Cholesky, as in Rump, BIT 46 (2006)); underflow and overflow are refused, not trusted. Clarabel and exact eigenvalues only *find* candidate rates.\n\n| proved statement | value | how |\n|---|---|---|\n");
        for p in &self.proofs {
            s.push_str(&format!(
                "| {} | {} | {} |\n",
                p.quantity,
                num(p.value),
                p.how
            ));
        }
    }

    fn push_invariance(&self, s: &mut String) {
        let inv = &self.invariance;
        if inv.bounds.is_empty() {
            s.push_str(&format!(
                "\n## Does the certificate cover this run?\n\n{}.\n",
                inv.status
            ));
            return;
        }
        s.push_str(&format!(
            "\n## Does the certificate cover this run?\n\n{}. From the rate {:.6e} proved on the region, over [0, {}] s, by the {}:\n\n| quantity | proved bound | limit | margin | largest at t [s] |\n|---|---|---|---|---|\n",
            inv.status, inv.rate, human(inv.horizon), inv.argument
        ));
        for b in &inv.bounds {
            s.push_str(&format!(
                "| {} | {:.6} | {} | {:.6} | {} |\n",
                b.quantity,
                b.bound,
                human(b.limit),
                b.margin,
                human(b.at_time)
            ));
        }
        if let Some(c) = inv.comparison.as_ref().filter(|c| !c.proved) {
            s.push_str(&format!(
                "\nThe comparison-system argument was tried and did not close: {}.\n",
                c.reason
            ));
        }
        if let Some(n) = &inv.needed_region {
            s.push_str(&format!("\nTo be covered, {n}.\n"));
        }
        s.push_str("\nThis argument assumes:\n\n");
        for a in &inv.assumptions {
            s.push_str(&format!("- {a}\n"));
        }
    }
}

impl super::RobustTube {
    /// The tube's verdict in one line.
    pub fn one_line(&self) -> String {
        match (self.position_error_bound, self.attitude_error_bound) {
            (Some(p), Some(a)) => format!(
                "proved: |p − p_d| ≤ {} m and ‖η₂ − η₂d‖ ≤ {} rad for t in [{}, {}] s, for every plant in the box{}",
                short(p),
                short(a),
                human(self.from_time),
                human(self.horizon),
                self.observed.as_ref().map_or(String::new(), |o| format!(
                    " (this run: {} m, {} rad)",
                    short(o.position_error_max),
                    short(o.attitude_error_max)
                ))
            ),
            _ => self.status.clone(),
        }
    }
}

/// The `## Robust tube` section of `certificate.md`.
pub(crate) fn push_tube(s: &mut String, title: &str, t: &super::RobustTube) {
    s.push_str(&format!(
        "\n## {title}\n\nBox: {}. {}.\n\n",
        t.parameter_box.description,
        t.one_line()
    ));
    let d = &t.disturbance;
    if !d.not_included.is_empty() {
        s.push_str(&format!("Not included: {}.\n\n", d.not_included.join("; ")));
    }
    let (Some(f), Some(norm), Some(lambda), Some(mu), Some(radius)) = (
        d.mismatch_force,
        d.force_norm,
        d.lambda,
        d.mu,
        d.steady_radius,
    ) else {
        return;
    };
    if let Some(h) = d.hold_force {
        s.push_str(&format!(
            "Zero-order hold at {} s: |τ(x(t_k), t_k) − τ(x(t), t)| ≤ [{}] [N, N·m] per axis.\n\n",
            human(t.period.unwrap_or(f64::NAN)),
            h.iter().map(|x| short(*x)).collect::<Vec<_>>().join(", ")
        ));
    }
    if let (Some(nf), Some(nb)) = (d.noise_force, &d.sensor_noise) {
        let list = |v: &[f64]| v.iter().map(|x| short(*x)).collect::<Vec<_>>().join(", ");
        s.push_str(&format!(
            "Sensor noise bounded at {}σ: |n_η| ≤ [{}], |n_v| ≤ [{}]; a run of {} Gaussian draws exceeds it with probability ≤ {:.1e} (union bound, tail ≤ √(2/π)e^(−k²/2)/k). Its force |τ(x + n) − τ(x)| ≤ [{}] [N, N·m] per axis.\n\n",
            nb.sigmas,
            list(&nb.eta),
            list(&nb.nu),
            nb.draws,
            nb.exceed_probability,
            list(&nf)
        ));
    }
    s.push_str(&format!(
        "Disturbance: the force the controller gets wrong, |Φ(Θ_d − Θ)| ≤ [{}] [N, N·m] per axis (x, y, z, φ, θ, ψ), ‖f‖₂ ≤ {} (f with the hold's error and the noise's force, where they are included); proved rate λ = {} and velocity margin μ = {}, so the tube settles to √V ≤ ‖f‖/(2√(λμ)) = {}.\n\nHow: {}.\n\nAssumes: {}. This run's plant {} the box.\n\n| quantity | proved bound on [0, T] | limit |\n|---|---|---|\n",
        f.iter().map(|x| short(*x)).collect::<Vec<_>>().join(", "),
        short(norm),
        short(lambda),
        short(mu),
        short(radius),
        t.argument,
        t.assumptions.join("; "),
        if t.covers_this_run { "lies in" } else { "is outside" }
    ));
    for b in &t.state_bounds {
        s.push_str(&format!(
            "| {} | {:.6} | {} |\n",
            b.quantity,
            b.bound,
            human(b.limit)
        ));
    }
}

/// The `## Sampled-data tube` section: the tube at the period and the periods tried.
fn push_sampled(s: &mut String, d: &super::SampledData) {
    push_tube(
        s,
        &format!("Sampled-data tube at {} s", human(d.period)),
        &d.tube,
    );
    s.push_str(&format!(
        "\nLargest proved period: {}; smallest unproved period tried: {}.\n\n| period [s] | tube | proved position bound [m] |\n|---|---|---|\n",
        d.largest_proved_period.map_or("none".into(), |p| format!("{} s", human(p))),
        d.smallest_unproved_period.map_or("none".into(), |p| format!("{} s", human(p)))
    ));
    for p in &d.periods {
        s.push_str(&format!(
            "| {} | {} | {} |\n",
            human(p.period),
            p.status,
            p.position_error_bound.map_or("—".into(), short)
        ));
    }
}
