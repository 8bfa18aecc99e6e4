//! The verdict table: each of the paper's claims against what this run measured. Every
//! measured text and verdict is computed from the run's numbers.

use serde::Serialize;
use sim::output::human;

/// One row of the verdict table.
#[derive(Serialize, Clone)]
pub struct Claim {
    /// The paper's claim.
    pub claim: String,
    /// Where in the paper.
    pub source: String,
    /// What this run measured.
    pub measured: String,
    /// reproduced / not reproduced / reproduced only under a reading.
    pub verdict: String,
    /// Anchor of the explanation.
    pub explanation: String,
}

/// Tracking thresholds on the window: position [m], attitude [rad].
pub const TRACKING_TOLERANCE: (f64, f64) = (1e-2, 1e-3);

/// Everything the claims are judged on.
pub struct Evidence<'a> {
    pub check: &'a crate::check::CheckReport,
    pub runs: &'a [sim::RunOutput],
    pub certs: &'a [crate::certify::Certificate],
    pub printed_rotation_error: f64,
    pub error_equations: ErrorEquations,
}

fn verdict(ok: bool) -> String {
    if ok { "reproduced" } else { "not reproduced" }.into()
}

/// All rows, in report order.
pub fn claims(ev: &Evidence) -> Vec<Claim> {
    let mut claims = Vec::new();
    for (run, cert) in ev.runs.iter().zip(ev.certs) {
        claims.push(tracking(run));
        if let Some(a) = &run.summary.adaptive {
            claims.push(estimates(run, a));
            claims.push(excitation(run, a, ev.check));
        }
        claims.push(rate(run, cert));
    }
    claims.push(remark_3_1(ev.check));
    claims.push(rotation(ev.check, ev.printed_rotation_error));
    claims.push(controller(&ev.error_equations));
    claims
}

fn tracking(run: &sim::RunOutput) -> Claim {
    let s = &run.summary.scenario;
    let tr = &run.summary.tracking;
    let max = |r: std::ops::Range<usize>| {
        tr.max_abs_error_in_window[r]
            .iter()
            .copied()
            .fold(0.0, f64::max)
    };
    let (pos, att) = (max(0..3), max(3..6));
    let (tol_p, tol_a) = TRACKING_TOLERANCE;
    let target = match s.trajectory() {
        sim::scenario::TrajectorySpec::Builtin { name } if name == "helix" => {
            "the spiral (eq 52)".to_string()
        }
        sim::scenario::TrajectorySpec::Builtin { name }
        | sim::scenario::TrajectorySpec::Expressions { name, .. } => {
            format!("the desired trajectory `{name}`")
        }
    };
    Claim {
        claim: format!(
            "{}: the vehicle tracks {target}, error ≈ 0 after about {} s",
            s.name(),
            human(s.settle_time())
        ),
        source: if s.adaptive().is_none() {
            "section 5.1, Figs 2-3"
        } else {
            "section 5.2, Figs 5-6"
        }
        .into(),
        measured: format!(
            "max |position error| on [{}, {}] s = {pos:.2e} m, max |attitude error| = {att:.2e} rad (judged against {tol_p:.0e} m and {tol_a:.0e} rad)",
            human(tr.window[0]),
            human(tr.window[1])
        ),
        verdict: verdict(pos < tol_p && att < tol_a),
        explanation: format!("#{}", s.name()),
    }
}

fn estimates(run: &sim::RunOutput, a: &sim::run::AdaptiveSummary) -> Claim {
    let s = &run.summary.scenario;
    let n = a.parameters.len();
    let within5 = n - a.not_converged_5pct.len();
    let by30 = a
        .parameters
        .iter()
        .filter(|p| p.within_5pct_after.is_some_and(|t| t <= 30.0))
        .count();
    Claim {
        claim: format!(
            "all {n} estimates converge to their true values, most before 30 s, a few around 50 s"
        ),
        source: "section 5.2, Fig. 8".into(),
        measured: format!(
            "{} of {n} within 1 % and {within5} within 5 % at t = {} s ({by30} within 5 % by 30 s); not within 5 %: {}",
            a.converged_1pct.len(),
            human(s.duration()),
            if a.not_converged_5pct.is_empty() {
                "none".into()
            } else {
                a.not_converged_5pct.join(", ")
            }
        ),
        verdict: verdict(a.not_converged_5pct.is_empty()),
        explanation: "#identifiability".into(),
    }
}

fn excitation(
    run: &sim::RunOutput,
    a: &sim::run::AdaptiveSummary,
    check: &crate::check::CheckReport,
) -> Claim {
    let s = &run.summary.scenario;
    let decided = crate::certify::decide_lambda_z(
        a.lambda_min_z_after_settle,
        a.final_z_eigenvalues
            .iter()
            .fold(0.0f64, |m, e| m.max(e.abs())),
        s.model().n_theta(),
        crate::certify::structural_null_pair(s.model()).as_deref(),
    );
    let identifiable = if a.structural_null_directions > 0 {
        format!(
            "; on the identifiable subspace λ_min ≥ {:.3e}",
            a.lambda_min_z_identifiable_after_settle
        )
    } else {
        String::new()
    };
    Claim {
        claim: "the regressor is sufficiently exciting (λ_z > 0), so θ̂ → Θ exponentially (Theorem 4.2 (1))".into(),
        source: "eqs (42)-(43), Theorem 4.2".into(),
        measured: format!(
            "λ_min(Z(t)) for t ≥ {} s: {:.3e}, taken as λ_z = {} ({}){identifiable}; regressor rank {} of {}",
            human(s.settle_time()),
            a.lambda_min_z_after_settle,
            human(decided.used),
            decided.reason,
            check.regressor_rank.0,
            check.regressor_rank.1
        ),
        verdict: verdict(decided.used > 0.0),
        explanation: "#identifiability".into(),
    }
}

fn rate(run: &sim::RunOutput, cert: &crate::certify::Certificate) -> Claim {
    let s = &run.summary.scenario;
    let lambda1 = cert.rate == "lambda1";
    let observed = cert
        .observed
        .as_ref()
        .map_or("not measured".to_string(), |o| {
            format!("{:.4e}", o.endpoint_rate)
        });
    Claim {
        claim: format!(
            "contraction rate {} = {}",
            if lambda1 { "λ1" } else { "λ2" },
            cert.paper_formula
        ),
        source: if lambda1 {
            "eq (36), Theorem 4.1"
        } else {
            "eq (50), Theorem 4.2"
        }
        .into(),
        measured: format!(
            "paper's bound {:.4e}; certified {:.4e} ({}); observed {observed}",
            cert.paper_bound, cert.certified_rate, cert.scope,
        ),
        verdict: if cert.certified_rate > 0.0 && cert.certified_rate >= cert.paper_bound {
            "reproduced (the paper's bound holds and is conservative)".into()
        } else if cert.certified_rate <= 0.0 {
            "not reproduced: semi-contraction only".into()
        } else {
            "not reproduced".into()
        },
        explanation: format!("#cert-{}", s.name()),
    }
}

/// Ids of the three properties of Remark 3.1 in the check report.
const REMARK_3_1: [&str; 3] = ["inertia_spd", "coriolis_skew", "damping_psd"];

fn remark_3_1(check: &crate::check::CheckReport) -> Claim {
    let found: Vec<&crate::check::Property> = REMARK_3_1
        .iter()
        .filter_map(|id| check.properties.iter().find(|p| p.id == *id))
        .collect();
    let all = found.len() == REMARK_3_1.len();
    Claim {
        claim: "Remark 3.1: M = Mᵀ > 0, C(v) skew-symmetric, D(v) ⪰ 0".into(),
        source: "Remark 3.1".into(),
        measured: if all {
            found
                .iter()
                .map(|p| format!("{}: {}", p.name, p.outcome()))
                .collect::<Vec<_>>()
                .join("; ")
        } else {
            "the check report does not contain all three properties".into()
        },
        verdict: verdict(all && found.iter().all(|p| p.passed)),
        explanation: "#checks".into(),
    }
}

fn rotation(check: &crate::check::CheckReport, printed: f64) -> Claim {
    let standard = check
        .properties
        .iter()
        .find(|p| p.id == "rotation_orthogonal");
    let ok = standard.is_some_and(|p| p.passed);
    Claim {
        claim: "R(η₂) of eq (14) is the rotation from body to earth frame".into(),
        source: "eq (14)".into(),
        measured: format!(
            "the printed matrix has max |RᵀR − I| = {printed:.3} over 50 attitudes; the model's ZYX matrix: {}",
            standard.map_or("not checked".to_string(), |p| p.detail.clone())
        ),
        verdict: if printed > 1e-6 && ok {
            "reproduced only under a reading of the text".into()
        } else if printed <= 1e-6 {
            "reproduced".into()
        } else {
            "not reproduced".into()
        },
        explanation: "#readings".into(),
    }
}

fn controller(ee: &ErrorEquations) -> Claim {
    let ok = ee.kinematic <= ERROR_EQUATION_TOLERANCE && ee.dynamic <= ERROR_EQUATION_TOLERANCE;
    Claim {
        claim: "controller (28)-(30)".into(),
        source: "eqs (28)-(31)".into(),
        measured: format!(
            "as printed, (28) omits −Jᵀe − K_D(v − v_r) and (29)-(30) are garbled; the simulated reading (docs/model.md) satisfies the error equations (31) at {} states: max relative residual {:.1e} of ė + K_p e = J s and {:.1e} of M ṡ + (C + D + K_D)s + Jᵀe = 0",
            ee.states, ee.kinematic, ee.dynamic
        ),
        verdict: if ok {
            "reproduced only under a reading of the text".into()
        } else {
            "not reproduced: the simulated controller does not satisfy eq (31)".into()
        },
        explanation: "#readings".into(),
    }
}

/// Relative residual below which the error equations (31) count as satisfied.
pub const ERROR_EQUATION_TOLERANCE: f64 = 1e-9;

/// How well the simulated ideal controller satisfies the closed-loop error equations
/// (31): `ė + K_p e = J s` and `M ṡ + (C + D + K_D) s + Jᵀ e = 0` with `s = v − v_r`.
pub struct ErrorEquations {
    /// Number of states evaluated.
    pub states: usize,
    /// Largest relative residual of the kinematic equation.
    pub kinematic: f64,
    /// Largest relative residual of the dynamic equation.
    pub dynamic: f64,
}

/// Evaluate the error equations of the ideal controller at deterministic states along
/// the helix, with the scenario's gains and plant.
pub fn error_equations(s: &sim::Scenario) -> super::Result<ErrorEquations> {
    let m = s.model();
    let theta = s.theta_true();
    let g = generated::ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    };
    let (kp, kd) = (&g.kp[..], &g.kd[..]);
    let (mut kin, mut dyn_) = (0.0f64, 0.0f64);
    let states = 50;
    for k in 0..states {
        let x = k as f64;
        let tr = generated::vehicle::helix(1.3 * x);
        let eta: [f64; 6] = std::array::from_fn(|i| tr[i] + 0.3 * (0.7 * x + i as f64).sin());
        let nu: [f64; 6] = std::array::from_fn(|i| 0.5 * (1.1 * x + 2.0 * i as f64).cos());
        let eta2 = [eta[3], eta[4], eta[5]];
        let pitch = eta[4];
        let tau = m.eval_kernel(
            kernel_api::KernelId::IdealControl,
            pitch,
            &[
                ("eta", &eta),
                ("nu", &nu),
                ("traj", &tr),
                ("kp", kp),
                ("kd", kd),
                ("params", &theta),
            ],
        )?;
        let rhs = m.eval_kernel(
            kernel_api::KernelId::PlantRhs,
            pitch,
            &[
                ("eta", &eta),
                ("nu", &nu),
                ("tau", &tau),
                ("params", &theta),
            ],
        )?;
        let nu_r = m.eval_kernel(
            kernel_api::KernelId::ReferenceVelocity,
            pitch,
            &[("eta", &eta), ("traj", &tr), ("kp", kp)],
        )?;
        let a_r = m.eval_kernel(
            kernel_api::KernelId::ReferenceAcceleration,
            pitch,
            &[("eta", &eta), ("nu", &nu), ("traj", &tr), ("kp", kp)],
        )?;
        let j = m.eval_kernel(
            kernel_api::KernelId::KinematicJacobian,
            pitch,
            &[("eta2", &eta2)],
        )?;
        let mm = m.eval_kernel(kernel_api::KernelId::Inertia, 0.0, &[("params", &theta)])?;
        let c = m.eval_kernel(
            kernel_api::KernelId::Coriolis,
            0.0,
            &[("nu", &nu), ("params", &theta)],
        )?;
        let d = m.eval_kernel(
            kernel_api::KernelId::Damping,
            0.0,
            &[("nu", &nu), ("params", &theta)],
        )?;
        let sv: [f64; 6] = std::array::from_fn(|i| nu[i] - nu_r[i]);
        let e: [f64; 6] = std::array::from_fn(|i| eta[i] - tr[i]);
        for i in 0..6 {
            let edot = rhs[i] - tr[6 + i];
            let js: f64 = (0..6).map(|l| j[i * 6 + l] * sv[l]).sum();
            let terms = [edot, g.kp[i] * e[i], -js];
            kin = kin.max(relative(&terms));
            let ms: f64 = (0..6).map(|l| mm[i * 6 + l] * (rhs[6 + l] - a_r[l])).sum();
            let cds: f64 = (0..6).map(|l| (c[i * 6 + l] + d[i * 6 + l]) * sv[l]).sum();
            let jte: f64 = (0..6).map(|l| j[l * 6 + i] * e[l]).sum();
            let terms = [ms, cds, g.kd[i] * sv[i], jte];
            dyn_ = dyn_.max(relative(&terms));
        }
    }
    Ok(ErrorEquations {
        states,
        kinematic: kin,
        dynamic: dyn_,
    })
}

/// `|Σ terms| / max |term|` (0 when every term is 0).
fn relative(terms: &[f64]) -> f64 {
    let scale = terms.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    if scale == 0.0 {
        0.0
    } else {
        terms.iter().sum::<f64>().abs() / scale
    }
}
