//! Findings stated in prose, each computed from this run or printed only when its
//! condition holds: what the structural null directions mean for the estimates of a run.

use sim::output::human;

/// A pair of parameters whose regressor columns are proportional for every state:
/// column `a` = `ratio` · column `b`, so only `ratio·Θ_a + Θ_b` enters the dynamics.
pub struct ProportionalPair {
    pub a: usize,
    pub b: usize,
    pub ratio: f64,
}

/// The pairs the generator proved for a model.
pub fn proportional_pairs(model: &sim::model::Model) -> Vec<ProportionalPair> {
    model
        .layout()
        .facts
        .proportional_columns
        .iter()
        .map(|&(a, b, ratio)| ProportionalPair { a, b, ratio })
        .collect()
}

/// `c·a + b` (or `a + b`) as text.
fn combination(n: &[String], p: &ProportionalPair) -> String {
    if p.ratio == 1.0 {
        format!("{} + {}", n[p.a], n[p.b])
    } else {
        format!("{}·{} + {}", human(p.ratio), n[p.a], n[p.b])
    }
}

/// What the structure implies, for the model.
pub fn structural_sentence(model: &sim::model::Model, p: &ProportionalPair) -> String {
    let n = &model.layout().theta_names;
    let mut s = format!(
        "The regressor columns of `{}` and `{}` are proportional at every state (column `{}` = {} × column `{}`, proved symbolically by the generator), so only `{}` is identifiable and the split between the two is invisible to every trajectory.",
        n[p.a],
        n[p.b],
        n[p.a],
        human(p.ratio),
        n[p.b],
        combination(n, p)
    );
    if n[p.a] == "neg_wb" && n[p.b] == "tc3" {
        s.push_str(" Physically: −(W − B) (net buoyancy) and Θ_c3 (the vertical current force in the earth frame) both enter as a constant vertical earth-frame force rotated into the body frame, Rᵀe_z.");
    }
    s
}

/// What happened to the pair's estimates in one adaptive run.
pub fn run_sentence(run: &sim::RunOutput, p: &ProportionalPair) -> Option<String> {
    let s = &run.summary.scenario;
    let settings = s.adaptive()?;
    let summary = run.summary.adaptive.as_ref()?;
    let n = &s.model().layout().theta_names;
    let (pa, pb) = (&summary.parameters[p.a], &summary.parameters[p.b]);
    let c = p.ratio;
    let truth = c * pa.true_value + pb.true_value;
    let fin = c * pa.final_estimate + pb.final_estimate;
    let comb_err = (fin - truth).abs() / truth.abs().max(1.0);
    let (h0a, h0b) = (settings.theta_hat0[p.a], settings.theta_hat0[p.b]);
    let mut text = format!(
        "In {}: true values {} = {} and {} = {} ({} = {}); the estimates start at {} and {} and end at {:.6} and {:.6}, so `{}` ends at {:.6} (error {:.1e}).",
        s.name(),
        n[p.a],
        human(pa.true_value),
        n[p.b],
        human(pb.true_value),
        combination(n, p),
        human(truth),
        human(h0a),
        human(h0b),
        pa.final_estimate,
        pb.final_estimate,
        combination(n, p),
        fin,
        comb_err
    );
    let same_gains = settings.gamma[p.a] == settings.gamma[p.b]
        && settings.k_theta[p.a] == settings.k_theta[p.b]
        && c == 1.0;
    if same_gains {
        let drift = difference_drift(run, p).unwrap_or(f64::NAN);
        text.push_str(&format!(
            " With equal Γ and K_θ for both, the adaptive law moves them equally (their columns, filtered columns and rows of Z are identical), so the difference {} − {} stays at its initial value {} (largest drift along the run {:.1e}).",
            n[p.a],
            n[p.b],
            human(h0a - h0b),
            drift
        ));
    }
    let ok = |e: f64| e <= 0.05;
    text.push(' ');
    text.push_str(&if ok(pa.final_error) && ok(pb.final_error) && same_gains {
        format!(
            "Both look identified only because this run's true difference {} − {} = {} is close to the initial difference {}, which the adaptation never changes: the split is set by θ̂(0), not measured.",
            n[p.a],
            n[p.b],
            human(pa.true_value - pb.true_value),
            human(h0a - h0b)
        )
    } else if ok(pa.final_error) && ok(pb.final_error) {
        format!(
            "Both look identified, but the data determine only `{}`: the split comes from the initial estimates and the gains, not from the measurements.",
            combination(n, p)
        )
    } else {
        format!(
            "Individually they are not identified: final errors {:.1e} ({}) and {:.1e} ({}).",
            pa.final_error, n[p.a], pb.final_error, n[p.b]
        )
    });
    Some(text)
}

/// Largest `|(θ̂_a − θ̂_b)(t) − (θ̂_a − θ̂_b)(0)|` over the recorded rows.
fn difference_drift(run: &sim::RunOutput, p: &ProportionalPair) -> Option<f64> {
    let n = &run.summary.scenario.model().layout().theta_names;
    let a = run.column(&format!("hat_{}", n[p.a]))?;
    let b = run.column(&format!("hat_{}", n[p.b]))?;
    let d0 = a.first()? - b.first()?;
    Some(
        a.iter()
            .zip(&b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y - d0).abs())),
    )
}
