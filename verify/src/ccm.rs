//! A tracking controller derived from a contraction metric (docs/remus100.md, "A
//! controller derived from the metric"): a control contraction metric in its dual form
//! with a constant `W` (Manchester & Slotine, IEEE TAC 2017) on samples of a scenario's
//! `[certificate]` box, and the differential feedback `δu = K·δx`, `K = Y·W⁻¹`, which for a
//! constant metric integrates along straight lines to the law
//! `u = Σⱼ Kⱼ·(xⱼ − x_{d,j})` (plus what the file's law adds): the controller file's gains.
//!
//! The open loop is the scenario's closed loop with the designed gains set to 0 (so the
//! law's input is 0 and the rest of the controller — reference filters, the other laws —
//! is as written): `A` is its Jacobian in the gains' states, `B` its column in the input's
//! position (the actuator's lag is left to the certificate of the designed loop, which
//! `auv certify` then proves or not like any other). The file with the gains written in is
//! checked: its closed-loop Jacobian's row of the input's position must be the open loop's
//! plus `K/T` (the lag `δ̇ = (δ_c − δ)/T`) at every sample, or the law is not linear in its
//! gains as `[design]` declares them.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use sim::actuated::{ActuatedScenario, Controller};

use crate::VerifyError;
use crate::actuated::LoopSetup;
use crate::sdp;

/// What `auv design` derived.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CcmDesign {
    /// Scenario name.
    pub scenario: String,
    /// The controller file designed.
    pub controller_file: String,
    /// The input of the law.
    pub input: String,
    /// The design's states (the gains' states, in the box's order).
    pub states: Vec<String>,
    /// Gain parameter → value, as written into the file.
    pub gains: BTreeMap<String, f64>,
    /// The largest rate with a metric and gains on the samples (sampled, not proved: the
    /// designed loop's certificate proves what holds).
    pub sampled_rate: f64,
    /// The dual metric `W` (row-major, the design's states); `M = W⁻¹`.
    pub dual_metric: Vec<f64>,
    /// Points of the box sampled.
    pub samples: usize,
    /// The largest gap between the designed loop's Jacobian row of the input's position
    /// and the open loop's plus `K/T`, over the samples, relative to the largest entry
    /// (the law's linearity in its gains, checked).
    pub linearity_gap: f64,
    /// The controller file with the gains written in.
    #[serde(skip)]
    pub controller_text: String,
}

/// `text` with each `NAME = value` line of its `[parameters]` table set to `values[NAME]`
/// (the line's comment kept); an error names a gain that has no such line.
pub fn set_parameters(
    text: &str,
    values: &BTreeMap<String, f64>,
    file: &str,
) -> Result<String, VerifyError> {
    let mut section = String::new();
    let mut found = std::collections::BTreeSet::new();
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            section = trimmed.trim_end().to_string();
        }
        let key = trimmed.split('=').next().unwrap_or("").trim();
        match values.get(key) {
            Some(v) if section == "[parameters]" && trimmed.contains('=') => {
                let comment = line.find('#').map_or(String::new(), |k| {
                    format!("  {}", line[k..].trim_end())
                });
                out.push_str(&format!("{key} = {v:?}{comment}\n"));
                found.insert(key.to_string());
            }
            _ => out.push_str(line),
        }
    }
    if let Some(missing) = values.keys().find(|k| !found.contains(*k)) {
        return Err(VerifyError::Io(format!(
            "{file}: [parameters]: no line `{missing} = …` for the gain the scenario's [design] names"
        )));
    }
    Ok(out)
}

/// The scenario with its controller file replaced by `text`.
fn with_controller(s: &ActuatedScenario, text: &str) -> Result<ActuatedScenario, VerifyError> {
    let mut t = s.clone();
    t.controller = Controller::from_str(text, s.controller.file(), &s.plant)?;
    Ok(t)
}

/// Derive the gains of the scenario's `[design]` law and write them into its controller file.
pub fn design(s: &ActuatedScenario) -> Result<CcmDesign, VerifyError> {
    let Some(d) = &s.spec.design else {
        return Err(VerifyError::Io(format!(
            "{}: no [design] table: input, gains = {{ PARAMETER = \"STATE\", … }}, max_gain",
            s.source
        )));
    };
    if !(d.max_gain.is_finite() && d.max_gain > 0.0) {
        return Err(VerifyError::Io(format!(
            "{}: design.max_gain = {}: expected a positive number",
            s.source, d.max_gain
        )));
    }
    let zero: BTreeMap<String, f64> = d.gains.keys().map(|k| (k.clone(), 0.0)).collect();
    let file = s.controller.file().to_string();
    let open = with_controller(s, &set_parameters(s.controller.text(), &zero, &file)?)?;
    let setup = LoopSetup::new(&open)?;
    let position = |name: &str, field: &str| {
        setup.box_names.iter().position(|n| n == name).ok_or_else(|| {
            VerifyError::Io(format!(
                "{}: design.{field}: `{name}` is not a state of the [certificate] box ({})",
                s.source,
                setup.box_names.join(", ")
            ))
        })
    };
    let input = position(&d.input, "input")?;
    let mut design_states = Vec::new();
    for (gain, state) in &d.gains {
        design_states.push((position(state, &format!("gains.{gain}"))?, gain.clone()));
    }
    design_states.sort();
    let rows: Vec<usize> = design_states.iter().map(|(i, _)| *i).collect();
    let problem = setup.problem();
    let points = problem.sample_points(&setup.bounds);
    let jacobians: Vec<DMatrix<f64>> = points.iter().map(|y| problem.jacobian_at(y)).collect();
    let a: Vec<DMatrix<f64>> = jacobians.iter().map(|j| j.select_rows(&rows).select_columns(&rows)).collect();
    let b: Vec<DMatrix<f64>> = jacobians.iter().map(|j| j.select_rows(&rows).select_columns(&[input])).collect();
    let Some((rate, w, k)) = search(&a, &b, d.max_gain)? else {
        return Err(VerifyError::Solver(format!(
            "{}: no metric and gains with a positive rate on the samples ({} points, ‖K‖ ≤ {})",
            s.source,
            points.len(),
            d.max_gain
        )));
    };
    let gains: BTreeMap<String, f64> = design_states
        .iter()
        .enumerate()
        .map(|(j, (_, g))| (g.clone(), k[(0, j)]))
        .collect();
    let text = set_parameters(s.controller.text(), &gains, &file)?;
    let designed = with_controller(s, &text)?;
    let check = LoopSetup::new(&designed)?;
    let check = check.problem();
    // the law moves the input's command, which its position follows with the lag
    // δ̇ = (δ_c − δ)/T: the designed loop's row of δ in the design's states is the open
    // loop's plus K/T, with 1/T = −∂δ̇/∂δ of the open loop
    let mut gap: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for (y, open_j) in points.iter().zip(&jacobians) {
        let designed_j = check.jacobian_at(y);
        let lag_rate = -open_j[(input, input)];
        for (c, &col) in rows.iter().enumerate() {
            let expect = open_j[(input, col)] + lag_rate * k[(0, c)];
            gap = gap.max((designed_j[(input, col)] - expect).abs());
            scale = scale.max(expect.abs());
        }
    }
    let linearity_gap = gap / scale.max(f64::MIN_POSITIVE);
    if linearity_gap > 1e-9 {
        return Err(VerifyError::Io(format!(
            "{file}: the law of `{}` is not linear in the gains [design] names, with each gain the law's derivative in its state (the designed loop's Jacobian differs from A + B·K by {linearity_gap:.3e} relative)",
            d.input
        )));
    }
    Ok(CcmDesign {
        scenario: s.spec.name.clone(),
        controller_file: file,
        input: d.input.clone(),
        states: design_states.iter().map(|(i, _)| setup.box_names[*i].clone()).collect(),
        gains,
        sampled_rate: rate,
        dual_metric: w.iter().copied().collect(),
        samples: points.len(),
        linearity_gap,
        controller_text: text,
    })
}

/// Bisection on `λ` for `(W, K)` ([`sdp::ccm_feasible`]), each answer re-checked: the exact
/// rate of every `A_k + B_k·K` in `M = W⁻¹` on the samples.
fn search(
    a: &[DMatrix<f64>],
    b: &[DMatrix<f64>],
    max_gain: f64,
) -> Result<Option<(f64, DMatrix<f64>, DMatrix<f64>)>, VerifyError> {
    let feasible = |lambda: f64, floor: f64| -> Result<Option<(f64, DMatrix<f64>, DMatrix<f64>)>, VerifyError> {
        let Some((w, y)) = sdp::ccm_feasible(a, b, lambda, (crate::actuated::METRIC_CAP, max_gain), sdp::DEFAULT_MAX_ITER)? else {
            return Ok(None);
        };
        let Some(m) = w.clone().try_inverse() else {
            return Ok(None);
        };
        let m = (&m + m.transpose()) * 0.5;
        let k = &y * &m;
        let closed: Vec<DMatrix<f64>> = a.iter().zip(b).map(|(ak, bk)| ak + bk * &k).collect();
        Ok(sdp::exact_rate_for_metric(&closed, &m)
            .filter(|r| *r >= floor)
            .map(|r| (r.min(lambda), w, k)))
    };
    let Some(mut best) = feasible(1e-4, f64::MIN_POSITIVE)? else {
        return Ok(None);
    };
    let (mut lo, mut hi) = (best.0, 1.0);
    while let Some(found) = feasible(hi, 0.999 * hi)? {
        (lo, best) = (hi, found);
        hi *= 2.0;
        if hi > 1e3 {
            break;
        }
    }
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        match feasible(mid, 0.999 * mid)? {
            Some(found) => (lo, best) = (mid, found),
            None => hi = mid,
        }
    }
    Ok(Some(best))
}
