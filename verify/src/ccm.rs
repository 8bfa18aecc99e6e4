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
                let comment = line
                    .find('#')
                    .map_or(String::new(), |k| format!("  {}", line[k..].trim_end()));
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
        setup
            .box_names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| {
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
    let a: Vec<DMatrix<f64>> = jacobians
        .iter()
        .map(|j| j.select_rows(&rows).select_columns(&rows))
        .collect();
    let b: Vec<DMatrix<f64>> = jacobians
        .iter()
        .map(|j| j.select_rows(&rows).select_columns(&[input]))
        .collect();
    let Some((rate, (w, k))) = search(&a, &b, d.max_gain)? else {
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
        states: design_states
            .iter()
            .map(|(i, _)| setup.box_names[*i].clone())
            .collect(),
        gains,
        sampled_rate: rate,
        dual_metric: w.iter().copied().collect(),
        samples: points.len(),
        linearity_gap,
        controller_text: text,
    })
}

/// A sampled rate, and the dual metric `W` with the gains `K`.
type Designed = (f64, (DMatrix<f64>, DMatrix<f64>));

/// Bisection on `λ` for `(W, K)` ([`sdp::ccm_feasible`]), each answer re-checked: the exact
/// rate of every `A_k + B_k·K` in `M = W⁻¹` on the samples.
fn search(
    a: &[DMatrix<f64>],
    b: &[DMatrix<f64>],
    max_gain: f64,
) -> Result<Option<Designed>, VerifyError> {
    let feasible = |lambda: f64, floor: f64| -> Result<Option<Designed>, VerifyError> {
        let Some((w, y)) = sdp::ccm_feasible(
            a,
            b,
            lambda,
            (crate::actuated::METRIC_CAP, max_gain),
            sdp::DEFAULT_MAX_ITER,
        )?
        else {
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
            .map(|r| (r.min(lambda), (w, k))))
    };
    crate::actuated::bisect_rate(feasible, None, 12)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ccm_scenario() -> ActuatedScenario {
        ActuatedScenario::load("remus100-depth-ccm").unwrap()
    }

    #[test]
    fn parameters_are_set_in_their_table_with_their_comments_and_a_missing_one_is_named() {
        let text = "[parameters]\nK_z = 0.0   # depth\nK_q = 1\n[states]\nK_z = \"x\"\n";
        let values = BTreeMap::from([("K_z".to_string(), -0.5), ("K_q".to_string(), 2.0)]);
        let out = set_parameters(text, &values, "f.toml").unwrap();
        assert_eq!(
            out,
            "[parameters]\nK_z = -0.5  # depth\nK_q = 2.0\n[states]\nK_z = \"x\"\n"
        );
        let missing = BTreeMap::from([("K_w".to_string(), 1.0)]);
        let e = set_parameters(text, &missing, "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.toml") && e.contains("`K_w = …`"), "{e}");
    }

    /// The shipped controller file is what `auv design` writes (generated, not typed), and
    /// its loop is proved on the box three times the depth step's at a rate no constant
    /// metric can prove for the autopilot there (the autopilot's slowest mode bounds it).
    #[test]
    fn the_designed_depth_law_is_the_shipped_file_and_beats_the_autopilots_bound() {
        let s = ccm_scenario();
        let d = design(&s).unwrap();
        assert_eq!(
            d.controller_text,
            s.controller.text(),
            "refresh: auv design --scenario remus100-depth-ccm --out models/controllers/remus100-ccm.toml"
        );
        assert!(d.linearity_gap < 1e-12, "{}", d.linearity_gap);
        assert!(
            d.gains.values().all(|k| k.is_finite() && *k != 0.0),
            "{:?}",
            d.gains
        );
        let norm = DMatrix::from_row_slice(
            1,
            d.gains.len(),
            &d.gains.values().copied().collect::<Vec<_>>(),
        )
        .norm();
        assert!(norm <= s.spec.design.as_ref().unwrap().max_gain * (1.0 + 1e-6));
        let c = crate::actuated::certify(&s).unwrap();
        assert_eq!(c.status, "proved", "{}", c.markdown());
        // the autopilot on the same box, where its own proof stays undecided
        let full_box = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/certify/remus100-depth-full-box.toml"
        );
        let autopilot =
            crate::actuated::slowest_mode_at_centre(&ActuatedScenario::load(full_box).unwrap())
                .unwrap()
                .unwrap();
        assert!(
            c.proved_rate.unwrap() > autopilot.rate_bound,
            "{} {autopilot:?}",
            c.proved_rate.unwrap()
        );
    }

    #[test]
    fn a_design_that_names_what_is_not_there_or_is_not_linear_is_refused() {
        type Edit = fn(&mut sim::actuated::closed_loop::DesignSpec);
        let cases: [(&str, Edit, &str); 4] = [
            (
                "gain",
                |d| {
                    d.gains.insert("K_x".into(), "z".into());
                },
                "no line `K_x = …`",
            ),
            (
                "state",
                |d| {
                    d.gains.insert("K_z".into(), "psi".into());
                },
                "design.gains.K_z: `psi` is not a state",
            ),
            ("gain bound", |d| d.max_gain = 0.0, "design.max_gain = 0"),
            (
                "swapped",
                |d| {
                    d.gains.insert("K_z".into(), "theta".into());
                    d.gains.insert("K_theta".into(), "z".into());
                },
                "not linear in the gains",
            ),
        ];
        for (what, edit, expect) in cases {
            let mut s = ccm_scenario();
            edit(s.spec.design.as_mut().unwrap());
            let e = design(&s)
                .err()
                .unwrap_or_else(|| panic!("{what}"))
                .to_string();
            assert!(e.contains(expect), "{what}: {e}");
        }
    }
}
