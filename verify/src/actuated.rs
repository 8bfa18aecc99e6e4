//! Contraction certificates for any closed loop of an actuated vehicle and a controller
//! file (docs/remus100.md, "Certificates"): a constant metric found by the SDP on
//! sampled Jacobians of the loop restricted to a declared box of states, then **proved on
//! the whole box** by interval branch-and-bound with the generator's interval Jacobian:
//! a box is proved when `−(JᵀP + PJ + 2λP) ≻ 0` holds for every `J` in its enclosure
//! (verified Cholesky of the midpoint's matrix, the enclosure's radius and the rounding
//! covered by the 2-norm) and every command's enclosure lies inside its limits (so the
//! clamp is the identity there); otherwise it is split along its widest side, down to a
//! depth limit, where a box still undecided is either a counterexample (the inequality
//! fails at its centre, at a point) or left undecided. The box's other states are held at
//! their values at `t = 0`: the claim is about that slice of the loop, and says so.

use std::collections::BTreeMap;

use codegen::{Interval, Tape};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};

mod affine;

use crate::VerifyError;
use crate::midrad::MidRad;
use crate::sdp::{self, Feasibility};
use crate::verified::{PdOutcome, UNIT_ROUNDOFF, gamma, prove_positive_definite};

/// Largest depth of the branch-and-bound (a box is split at most this many times).
pub const MAX_DEPTH: usize = 48;
/// Most boxes the branch-and-bound examines, unless the scenario's `max_boxes` says.
pub const MAX_BOXES: usize = 20_000;
/// Random samples of the box (beside its vertices and centre) for the metric search.
pub const SAMPLES: usize = 32;
/// The metric is searched among `I ⪯ P ⪯ cap·I`.
pub const METRIC_CAP: f64 = 1e4;
/// Most states of a box for the centred (vertex) test: it checks `2ⁿ` vertices.
pub const MAX_VERTEX_STATES: usize = 12;
/// Seeded random points of the box at which the sampled metric's inequality is checked
/// before the proof (a failure there is a counterexample, and no proof is attempted).
pub const FALSIFY_POINTS: usize = 4096;
/// Rounds of the metric search: after each, the worst points where the metric fails are
/// added to its samples (cutting planes) and the metric is searched again.
pub const CUT_ROUNDS: usize = 12;
/// Most points added to the samples in a round.
pub const CUTS_PER_ROUND: usize = 16;
/// The rate proved on the box is this fraction of the rate found on the samples (the
/// margin the box's enclosures use up), unless the scenario's `rate_fraction` says.
pub const RATE_MARGIN: f64 = 0.8;

/// What `auv certify` reports for a closed loop of an actuated vehicle.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ClosedLoopCertificate {
    /// Scenario name.
    pub scenario: String,
    /// Model name.
    pub model: String,
    /// SHA-256 of the model file.
    pub model_sha256: String,
    /// Controller name.
    pub controller: String,
    /// SHA-256 of the controller file.
    pub controller_sha256: String,
    /// `proved`, or `not proved` with the reason in `reason`.
    pub status: String,
    /// Why it is not proved (empty when proved).
    pub reason: String,
    /// The box: state name → `[lo, hi]`.
    pub region: BTreeMap<String, [f64; 2]>,
    /// Every other state, held at its value at `t = 0`.
    pub held: BTreeMap<String, f64>,
    /// The references and kernel parameters.
    pub parameters: BTreeMap<String, f64>,
    /// The largest rate for which a metric was found on the samples (sampled, not proved).
    pub sampled_rate: Option<f64>,
    /// Points of the box the metric was searched on (the initial samples and the cuts).
    pub metric_samples: usize,
    /// Rounds of the search (each adds the worst failing points as cuts).
    pub cut_rounds: usize,
    /// The rate proved on the whole box (the scenario's `rate_fraction`, default
    /// [`RATE_MARGIN`], × the sampled one), when proved.
    pub proved_rate: Option<f64>,
    /// The states a state-dependent metric depends on (empty: a constant metric).
    pub metric_states: Vec<String>,
    /// The metric `P` (row-major), in the box's state order; for a state-dependent metric
    /// `M(x) = P₀ + Σₛ ξₛ·Pₛ` its `P₀`, with `ξₛ = (xₛ − cₛ)/hₛ` scaled by the box's centre
    /// `c` and half-width `h`.
    pub metric: Vec<f64>,
    /// `Pₛ` (row-major) for each of `metric_states`, in order.
    pub metric_slopes: Vec<Vec<f64>>,
    /// Its condition number bound on the box (`λ_max/λ_min` ≤ this; for a state-dependent
    /// metric over the vertices of the `ξ`-cube, which bound it there), computed.
    pub metric_condition: Option<f64>,
    /// Boxes proved, and the deepest split.
    pub boxes_proved: usize,
    /// Deepest split used.
    pub max_depth_used: usize,
    /// On the whole box: `λ_min(−(JcᵀP + PJc + 2λP))` at the enclosure's midpoint `Jc`
    /// (computed, not proved) and the 2-norm bound on what the enclosure's radius and the
    /// rounding may take from it; a box is proved when the first exceeds the second.
    pub whole_box_margin: Option<[f64; 2]>,
    /// The slowest mode at the box's centre (computed): no constant metric contracts the
    /// loop faster than its `rate_bound` anywhere near the centre.
    pub slowest_mode: Option<SlowestMode>,
    /// A point of the box where the inequality fails, if one was found.
    pub counterexample: Option<BTreeMap<String, f64>>,
    /// When a state's rate keeps one sign on the whole box, the box holds no equilibrium
    /// and every trajectory leaves it within this time (proved): a rate proved on such a
    /// box says nothing about longer times.
    pub exit_time: Option<ExitTime>,
    /// The inequality at the rate to prove, checked at [`FALSIFY_POINTS`] seeded random
    /// points of the box (computed, not proved).
    pub sampled_margin: Option<SampledMargin>,
    /// How the claim was checked.
    pub how: String,
    /// Wall seconds (timing field).
    pub wall_seconds: f64,
}

/// `min λ_min(−(J(x)ᵀP + PJ(x) + 2λP))` over seeded random points `x` of the box: where it
/// is negative the metric fails there, a counterexample; where positive it is evidence,
/// not a proof (the branch-and-bound proves).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SampledMargin {
    /// Points checked.
    pub points: usize,
    /// The smallest eigenvalue found.
    pub smallest_eigenvalue: f64,
    /// Where (the box's states).
    pub at: BTreeMap<String, f64>,
}

/// Proved from the enclosure of the loop's rates on the box: `state`'s rate is at least
/// `min_speed` in magnitude, of one sign, everywhere in the box, so a trajectory crosses
/// the box's side of width `w` within `seconds` ≥ `w / min_speed`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExitTime {
    /// The state.
    pub state: String,
    /// The smallest magnitude of its rate on the box (rounded down).
    pub min_speed: f64,
    /// The box's width in that state over `min_speed` (rounded up) [s].
    pub seconds: f64,
}

/// The shortest [`ExitTime`] over the box's states, from the rates' enclosure on it.
fn exit_time(problem: &Problem<'_>, bounds: &[[f64; 2]], names: &[String]) -> Option<ExitTime> {
    let rates = problem
        .tapes
        .rates
        .eval_interval(&problem.box_arguments(bounds));
    let round = 1.0 + 4.0 * UNIT_ROUNDOFF;
    (0..bounds.len())
        .filter_map(|i| {
            let r = rates[i];
            let speed = match (r.lo > 0.0, r.hi < 0.0) {
                (true, _) => r.lo,
                (_, true) => -r.hi,
                _ => return None,
            } / round;
            let width = (bounds[i][1] - bounds[i][0]) * round;
            Some(ExitTime {
                state: names[i].clone(),
                min_speed: speed,
                seconds: width / speed * round,
            })
        })
        .min_by(|a, b| a.seconds.total_cmp(&b.seconds))
}

/// The eigenvalue of the box-centre Jacobian with the largest real part. A constant
/// metric `P ≻ 0` with `JᵀP + PJ ⪯ −2λP` forces every eigenvalue of `J` to have real part
/// `≤ −λ`, so `−real` bounds the rate any constant metric can give (a computed, not a
/// proved, number: it explains a failed search).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SlowestMode {
    /// Real part of the eigenvalue [1/s].
    pub real: f64,
    /// Its imaginary part [rad/s] (0 for a real mode).
    pub imaginary: f64,
    /// `−real`: the largest rate a constant metric can certify at the centre.
    pub rate_bound: f64,
    /// For a real mode, the state with the largest entry of its eigenvector.
    pub mostly_in: Option<String>,
}

/// The slowest mode of `j` (its states named by `names`).
fn slowest_mode(j: &DMatrix<f64>, names: &[String]) -> Option<SlowestMode> {
    let eigenvalues = j.clone().complex_eigenvalues();
    let top = eigenvalues.iter().max_by(|a, b| a.re.total_cmp(&b.re))?;
    let scale = j.norm().max(1.0);
    let mostly_in = (top.im.abs() <= 1e-9 * scale).then(|| {
        // the null vector of J − λI: the right singular vector of its smallest singular value
        let shifted = j - DMatrix::identity(j.nrows(), j.ncols()) * top.re;
        let svd = shifted.svd(false, true);
        let v_t = svd.v_t?;
        let k = svd.singular_values.imin();
        let row = v_t.row(k);
        let i = (0..row.len()).max_by(|&a, &b| row[a].abs().total_cmp(&row[b].abs()))?;
        names.get(i).cloned()
    });
    Some(SlowestMode {
        real: top.re,
        imaginary: top.im.abs(),
        rate_bound: -top.re,
        mostly_in: mostly_in.flatten(),
    })
}

/// The loop's tapes over `[state, parameters]`: the box block of its Jacobian and the
/// commands.
struct LoopTapes {
    jacobian: Tape,
    /// `∂J_rc/∂x_k` at output `(r·n + c)·n + k`: the Jacobian's slopes, for the centred
    /// (vertex) test.
    slopes: Tape,
    /// The box's states' rates (what a state-dependent metric's `Ṁ` needs).
    rates: Tape,
    commands: Tape,
    n: usize,
}

/// The box block of the closed loop's Jacobian and its commands, as tapes.
fn loop_tapes(
    s: &sim::actuated::ActuatedScenario,
    chosen: &[usize],
) -> Result<LoopTapes, VerifyError> {
    let plant = s.plant.model();
    let c = codegen::ControllerModel::from_str(s.controller.text(), s.controller.file(), plant)
        .map_err(VerifyError::Model)?;
    let mut cl = c.closed_loop(plant).map_err(VerifyError::Model)?;
    let rates: Vec<_> = chosen.iter().map(|&i| cl.rates[i]).collect();
    let vars: Vec<_> = chosen.iter().map(|&i| cl.state[i]).collect();
    let jac = cl.arena.jacobian(&rates, &vars);
    let slopes = cl.arena.jacobian(&jac, &vars);
    let inputs: Vec<_> = cl.state.iter().chain(&cl.parameters).copied().collect();
    let tape = |outs: &[codegen::NodeId]| {
        Tape::new(&cl.arena, &inputs, outs).map_err(|e| VerifyError::Solver(e.to_string()))
    };
    let tapes = LoopTapes {
        jacobian: tape(&jac)?,
        slopes: tape(&slopes)?,
        rates: tape(&rates)?,
        commands: tape(&cl.commands)?,
        n: chosen.len(),
    };
    Ok(tapes)
}

/// The certificate's `rate_fraction` (in (0, 1)) and `max_boxes` (≥ 1), or their defaults.
fn proof_settings(s: &sim::actuated::ActuatedScenario) -> Result<(f64, usize), VerifyError> {
    let r = s.spec.certificate.as_ref();
    let fraction = r.and_then(|r| r.rate_fraction).unwrap_or(RATE_MARGIN);
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(VerifyError::Io(format!(
            "{}: certificate.rate_fraction = {fraction}: expected a number in (0, 1)",
            s.source
        )));
    }
    let max_boxes = r.and_then(|r| r.max_boxes).unwrap_or(MAX_BOXES);
    if max_boxes == 0 {
        return Err(VerifyError::Io(format!(
            "{}: certificate.max_boxes = 0: expected at least 1",
            s.source
        )));
    }
    Ok((fraction, max_boxes))
}

/// The box's state indices and bounds, checked: known names, `lo ≤ hi`, inputs' positions
/// within their limits.
fn region(
    s: &sim::actuated::ActuatedScenario,
    names: &[String],
) -> Result<(Vec<usize>, Vec<[f64; 2]>), VerifyError> {
    let Some(r) = &s.spec.certificate else {
        return Err(VerifyError::Io(format!(
            "{}: no [certificate] states = {{ NAME = [lo, hi], … }}: the box to certify",
            s.source
        )));
    };
    let mut idx = Vec::new();
    let mut bounds = Vec::new();
    for (name, [lo, hi]) in &r.states {
        let Some(i) = names.iter().position(|n| n == name) else {
            return Err(VerifyError::Io(format!(
                "{}: certificate.states.{name}: not a state of the loop ({})",
                s.source,
                names.join(", ")
            )));
        };
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(VerifyError::Io(format!(
                "{}: certificate.states.{name}: expected [lo, hi] with lo ≤ hi",
                s.source
            )));
        }
        let inputs = s.plant.input_names();
        if let Some(k) = inputs.iter().position(|n| n == name) {
            let [a, b] = s.plant.limits()[k];
            if *lo < a || *hi > b {
                return Err(VerifyError::Io(format!(
                    "{}: certificate.states.{name}: the input's position never leaves [{a}, {b}]",
                    s.source
                )));
            }
        }
        idx.push(i);
        bounds.push([*lo, *hi]);
    }
    if idx.is_empty() {
        return Err(VerifyError::Io(format!(
            "{}: certificate.states is empty",
            s.source
        )));
    }
    Ok((idx, bounds))
}

/// Most states a state-dependent metric may depend on (its vertex checks grow as `2ᵐ`).
pub const MAX_METRIC_STATES: usize = 3;

/// The states a metric `M(x) = P₀ + Σₛ ξₛ·Pₛ` depends on (none: a constant metric), with
/// `ξₛ = (xₛ − cₛ)/hₛ ∈ [−1, 1]` scaled by the box's centre `c` and half-width `h`.
struct MetricShape {
    /// Their indices among the box's states.
    states: Vec<usize>,
    centre: Vec<f64>,
    half: Vec<f64>,
}

impl MetricShape {
    /// `ξ` at the box point `y`.
    fn xi(&self, y: &[f64]) -> Vec<f64> {
        self.states
            .iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(&i, (c, h))| (y[i] - c) / h)
            .collect()
    }
}

/// The scenario's `metric_states`, checked: states of the box, distinct, at most
/// [`MAX_METRIC_STATES`], each with a box side of positive width.
fn metric_shape(
    s: &sim::actuated::ActuatedScenario,
    box_names: &[String],
    bounds: &[[f64; 2]],
) -> Result<MetricShape, VerifyError> {
    let asked = s
        .spec
        .certificate
        .as_ref()
        .and_then(|r| r.metric_states.clone())
        .unwrap_or_default();
    let field =
        |what: String| VerifyError::Io(format!("{}: certificate.metric_states: {what}", s.source));
    if asked.len() > MAX_METRIC_STATES {
        return Err(field(format!(
            "{} states, at most {MAX_METRIC_STATES} allowed",
            asked.len()
        )));
    }
    let mut shape = MetricShape {
        states: Vec::new(),
        centre: Vec::new(),
        half: Vec::new(),
    };
    for name in &asked {
        let Some(i) = box_names.iter().position(|n| n == name) else {
            return Err(field(format!(
                "`{name}` is not a state of the box ({})",
                box_names.join(", ")
            )));
        };
        if shape.states.contains(&i) {
            return Err(field(format!("`{name}` is named twice")));
        }
        let [lo, hi] = bounds[i];
        if hi <= lo {
            return Err(field(format!(
                "`{name}`'s side of the box has no width ([{lo}, {hi}])"
            )));
        }
        shape.states.push(i);
        shape.centre.push(0.5 * (lo + hi));
        shape.half.push(0.5 * (hi - lo));
    }
    Ok(shape)
}

/// What a closed loop's certificate is computed from: the loop's state names, the box
/// (its states' indices and bounds), the tapes, the held state and the parameters.
pub(crate) struct LoopSetup {
    names: Vec<String>,
    chosen: Vec<usize>,
    pub(crate) bounds: Vec<[f64; 2]>,
    tapes: LoopTapes,
    x0: Vec<f64>,
    params: Vec<f64>,
    limits: Vec<[f64; 2]>,
    /// The rate to prove as a fraction of the sampled one, and the box budget.
    fraction: f64,
    max_boxes: usize,
    shape: MetricShape,
    pub(crate) box_names: Vec<String>,
}

impl LoopSetup {
    pub(crate) fn new(s: &sim::actuated::ActuatedScenario) -> Result<LoopSetup, VerifyError> {
        let mut names = s.plant.model().state_names.clone();
        names.extend(s.plant.input_names().iter().cloned());
        names.extend(
            s.controller
                .state_names()
                .iter()
                .map(|n| format!("controller.{n}")),
        );
        let (chosen, bounds) = region(s, &names)?;
        let (fraction, max_boxes) = proof_settings(s)?;
        let box_names: Vec<String> = chosen.iter().map(|&i| names[i].clone()).collect();
        let shape = metric_shape(s, &box_names, &bounds)?;
        let tapes = loop_tapes(s, &chosen)?;
        let params: Vec<f64> = s
            .references
            .iter()
            .copied()
            .chain(s.plant.parameters().map(|(_, v)| v))
            .collect();
        Ok(LoopSetup {
            names,
            chosen,
            bounds,
            tapes,
            x0: s.initial_state(),
            params,
            limits: s.plant.limits().to_vec(),
            fraction,
            max_boxes,
            shape,
            box_names,
        })
    }

    pub(crate) fn problem(&self) -> Problem<'_> {
        Problem {
            tapes: &self.tapes,
            chosen: &self.chosen,
            x0: &self.x0,
            params: &self.params,
            limits: &self.limits,
            shape: &self.shape,
            box_names: &self.box_names,
        }
    }
}

/// Certify the scenario's closed loop on its `[certificate]` box.
pub fn certify(s: &sim::actuated::ActuatedScenario) -> Result<ClosedLoopCertificate, VerifyError> {
    let start = std::time::Instant::now();
    let setup = LoopSetup::new(s)?;
    let problem = setup.problem();
    let (names, chosen, bounds, x0) = (&setup.names, &setup.chosen, &setup.bounds, &setup.x0);
    let box_names: Vec<String> = chosen.iter().map(|&i| names[i].clone()).collect();
    let mut cert = ClosedLoopCertificate {
        scenario: s.spec.name.clone(),
        model: s.plant.name().to_string(),
        model_sha256: s.plant.sha256().to_string(),
        controller: s.controller.name().to_string(),
        controller_sha256: s.controller.sha256().to_string(),
        status: "not proved".into(),
        reason: String::new(),
        region: box_names
            .iter()
            .cloned()
            .zip(bounds.iter().copied())
            .collect(),
        held: (0..names.len())
            .filter(|i| !chosen.contains(i))
            .map(|i| (names[i].clone(), x0[i]))
            .collect(),
        parameters: s
            .controller
            .reference_names()
            .iter()
            .cloned()
            .zip(s.references.iter().copied())
            .chain(s.plant.parameters().map(|(n, v)| (n.to_string(), v)))
            .collect(),
        sampled_rate: None,
        metric_samples: 0,
        cut_rounds: 0,
        proved_rate: None,
        metric_states: setup
            .shape
            .states
            .iter()
            .map(|&i| box_names[i].clone())
            .collect(),
        metric: Vec::new(),
        metric_slopes: Vec::new(),
        metric_condition: None,
        whole_box_margin: None,
        boxes_proved: 0,
        max_depth_used: 0,
        slowest_mode: None,
        counterexample: None,
        exit_time: None,
        sampled_margin: None,
        how: String::new(),
        wall_seconds: 0.0,
    };
    let centre: Vec<f64> = bounds.iter().map(|[a, b]| 0.5 * (a + b)).collect();
    cert.slowest_mode = slowest_mode(&problem.jacobian_at(&centre), &box_names);
    cert.exit_time = exit_time(&problem, bounds, &box_names);
    let search = problem.search_with_cuts(bounds, setup.fraction)?;
    cert.metric_samples = search.samples;
    cert.cut_rounds = search.rounds;
    match search.found {
        None => {
            cert.reason = format!(
                "the search found no metric with a positive rate on the samples (SDP, {} points after {} round(s) of cuts): {}",
                search.samples, search.rounds, search.why_none
            )
        }
        Some((rate, parts, (smallest, at))) => {
            cert.sampled_rate = Some(rate);
            cert.metric = parts[0].iter().copied().collect();
            cert.metric_slopes = parts[1..]
                .iter()
                .map(|p| p.iter().copied().collect())
                .collect();
            cert.metric_condition = affine::condition_on_box(&parts);
            let lambda = setup.fraction * rate;
            let frame = (parts.len() == 1).then(|| Frame::new(&parts[0])).flatten();
            let definite = match parts.len() {
                1 => frame.is_some(),
                _ => affine::definite_on_box(&parts),
            };
            let judge = match &frame {
                Some(f) => Judge::Constant(f),
                None => Judge::Affine(&parts),
            };
            cert.whole_box_margin = definite
                .then(|| problem.margin(bounds, judge, lambda))
                .flatten();
            cert.sampled_margin = Some(SampledMargin {
                points: FALSIFY_POINTS,
                smallest_eigenvalue: smallest,
                at: box_names.iter().cloned().zip(at.iter().copied()).collect(),
            });
            // a point where the inequality fails ends it: no proof can succeed
            let stop = |failure| Outcome {
                proved: 0,
                depth: 0,
                failure: Some(failure),
            };
            let outcome = match (smallest < 0.0, definite) {
                (true, _) => stop(Failure::Counterexample(at)),
                (false, false) => stop(Failure::MetricNotDefinite),
                (false, true) => {
                    problem.branch_and_bound(bounds, (&parts, judge), lambda, setup.max_boxes)
                }
            };
            cert.boxes_proved = outcome.proved;
            cert.max_depth_used = outcome.depth;
            match outcome.failure {
                None => {
                    cert.status = "proved".into();
                    cert.proved_rate = Some(lambda);
                }
                Some(failure) => cert.explain(failure, &box_names, setup.max_boxes),
            }
        }
    }
    cert.how = how(&setup, &cert);
    cert.wall_seconds = start.elapsed().as_secs_f64();
    Ok(cert)
}

/// The slowest mode of the scenario's loop at its box's centre ([`SlowestMode`],
/// computed): what bounds any constant metric's rate there, without the certificate's
/// search and proof.
pub fn slowest_mode_at_centre(
    s: &sim::actuated::ActuatedScenario,
) -> Result<Option<SlowestMode>, VerifyError> {
    let setup = LoopSetup::new(s)?;
    let centre: Vec<f64> = setup.bounds.iter().map(|[a, b]| 0.5 * (a + b)).collect();
    Ok(slowest_mode(
        &setup.problem().jacobian_at(&centre),
        &setup.box_names,
    ))
}

/// `certificate.json`'s `how`: what was searched and how it was proved.
fn how(setup: &LoopSetup, cert: &ClosedLoopCertificate) -> String {
    let metric = match cert.metric_states.is_empty() {
        true => format!("a constant metric I ⪯ P ⪯ {METRIC_CAP:e}·I"),
        false => format!(
            "a metric M(x) = P₀ + Σₛ ξₛ·Pₛ affine in {} (ξₛ the state scaled to [−1, 1] over the box), I ⪯ M ⪯ {METRIC_CAP:e}·I at the 2ᵐ vertices of the ξ-cube, with Ṁ = Σₛ ξ̇ₛ·Pₛ from the loop's rates",
            cert.metric_states.join(", ")
        ),
    };
    let frame = match cert.metric_states.is_empty() {
        true => {
            "in the metric's coordinates (the congruence TᵀQT, T ≈ L⁻ᵀ for P = LLᵀ, exactly triangular)"
        }
        false => {
            "in each box's metric coordinates (the congruence TᵀQT, T ≈ L⁻ᵀ for M(box centre) = LLᵀ, exactly triangular; M ≻ 0 on the box proved by a verified Cholesky at each vertex of the ξ-cube, M being affine), with the metric's and the rates' enclosures on the box"
        }
    };
    format!(
        "metric: {metric}, found by a Clarabel SDP on the Jacobians at the box's centre, the centre moved to both ends of each side ({} points) and {SAMPLES} seeded random points (bisection on λ), then checked at {FALSIFY_POINTS} other seeded points and searched again with the worst failing points added, up to {CUT_ROUNDS} rounds ({} points in the end); proof: level-by-level interval branch-and-bound over the box (at most {} boxes) with the generator's interval Jacobian of the closed loop (outward rounded), {frame}; a box is proved when every command's enclosure lies inside its limits and either −(Ṁ + JᵀM + MJ + 2λM) over the box's enclosure passes a verified Cholesky at its midpoint with the radius and the rounding bounded in the 2-norm, or the centred test does: its value at the box's centre plus its derivatives there times the offsets, at each of the box's 2ⁿ vertices, the mean-value remainder from the interval slopes ∂J/∂xₖ over the box (J continuous there) and the rounding as the radius, each vertex by a verified Cholesky; rate proved = {} × the sampled one; states outside the box held at their values at t = 0",
        2 * setup.chosen.len(),
        cert.metric_samples,
        setup.max_boxes,
        setup.fraction,
    )
}

impl ClosedLoopCertificate {
    /// The reason (and the counterexample) of a proof that stopped short.
    fn explain(&mut self, failure: Failure, box_names: &[String], max_boxes: usize) {
        let describe = |x: &[f64]| {
            box_names
                .iter()
                .zip(x)
                .map(|(n, v)| format!("{n} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        self.reason = match failure {
            Failure::Counterexample(x) => {
                self.counterexample = Some(box_names.iter().cloned().zip(x).collect());
                "the inequality fails at a point of the box".into()
            }
            Failure::MetricNotDefinite => "the metric found is not proved positive definite on the box (a verified Cholesky factorisation fails)".into(),
            Failure::Saturation(x) => format!(
                "a command leaves its limits in the box (near {}): the clamp's kink is not covered",
                describe(&x)
            ),
            Failure::Undecided(x, deep) => {
                let limit = match deep {
                    true => format!("a box split {MAX_DEPTH} times"),
                    false => format!("after {max_boxes} boxes, a box"),
                };
                format!(
                    "undecided: {limit} is still not proved and no point of it violates the inequality (near {})",
                    describe(&x)
                )
            }
        };
    }
}

/// `λ_max/λ_min` of a symmetric positive-definite matrix.
fn condition(p: &DMatrix<f64>) -> Option<f64> {
    let e = p.clone().symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    (lo > 0.0).then(|| hi / lo)
}

/// A metric `[P₀, P₁, …, Pₘ]`: `M(x) = P₀ + Σₛ ξₛ·Pₛ` ([`MetricShape`]); `[P]` for a
/// constant one.
type MetricParts = Vec<DMatrix<f64>>;

/// Bisection on `λ` for a metric on the samples (constant for `m = 0`, else affine in
/// `m` scaled states); `None` when none has a positive rate. With the rate known to be at
/// most `upper` (a search on fewer samples found it), `upper` itself is tried first, then
/// the bisection runs below it.
fn search_metric_at_most(
    samples: &[sdp::AffineSample],
    m: usize,
    upper: Option<f64>,
) -> Result<Option<(f64, MetricParts)>, VerifyError> {
    let jacs: Vec<DMatrix<f64>> = match m {
        0 => samples.iter().map(|s| s.jacobian.clone()).collect(),
        _ => Vec::new(),
    };
    // a metric for λ, kept when its exact sampled rate (re-derived, the solver's answer is
    // not trusted) is at least `floor`; with the rate it has, at most λ
    let feasible = |lambda: f64, floor: f64| -> Result<Option<(f64, MetricParts)>, VerifyError> {
        let found = match m {
            0 => match sdp::metric_feasible(&jacs, lambda, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?
                .verdict
            {
                Feasibility::Feasible(p) => Some(vec![p]),
                _ => None,
            },
            _ => {
                sdp::affine_metric_feasible(samples, m, lambda, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?
            }
        };
        Ok(found.and_then(|p| {
            let rate = match m {
                0 => sdp::exact_rate_for_metric(&jacs, &p[0]),
                _ => sdp::exact_rate_for_affine_metric(&p, samples),
            }?;
            (rate >= floor).then_some((rate.min(lambda), p))
        }))
    };
    if let Some(u) = upper
        && let Some(found) = feasible(u, 0.999 * u)?
    {
        return Ok(Some(found));
    }
    bisect_rate(feasible, upper, 10)
}

/// The bisection on `λ` of a metric search: `feasible(λ, floor)` is an answer for `λ`
/// with its re-checked rate (kept when at least `floor`, reported at most `λ`). Starts at
/// 1e-4 with any positive rate (an inexact solve, Clarabel's `AlmostSolved`, may fall
/// short of 1e-4 and still have a positive rate); without an `upper` bound, doubles from 1
/// while feasible; then `steps` halvings.
pub(crate) fn bisect_rate<T>(
    feasible: impl Fn(f64, f64) -> Result<Option<(f64, T)>, VerifyError>,
    upper: Option<f64>,
    steps: usize,
) -> Result<Option<(f64, T)>, VerifyError> {
    let Some(mut best) = feasible(1e-4, f64::MIN_POSITIVE)? else {
        return Ok(None);
    };
    let (mut lo, mut hi) = (best.0, upper.unwrap_or(1.0));
    while upper.is_none()
        && let Some(found) = feasible(hi, 0.999 * hi)?
    {
        (lo, best) = (hi, found);
        hi *= 2.0;
        if hi > 1e3 {
            break;
        }
    }
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        match feasible(mid, 0.999 * mid)? {
            Some(found) => (lo, best) = (mid, found),
            None => hi = mid,
        }
    }
    Ok(Some(best))
}

/// A state-dependent metric found at the sampled `rate` varies as much as the samples
/// let it, which the proof pays for (its `Ṁ` and its slopes enter every box's radius): the
/// least-varying metric ([`sdp::affine_metric_feasible`]'s objective) at the rate halfway
/// between the one to prove (`fraction · rate`) and `rate` keeps half the margin and varies
/// less. `None` when the solver finds none there (then the first metric is kept).
fn least_varying_metric(
    samples: &[sdp::AffineSample],
    m: usize,
    rate: f64,
    fraction: f64,
) -> Result<Option<MetricParts>, VerifyError> {
    let lambda = 0.5 * (1.0 + fraction) * rate;
    let p = sdp::affine_metric_feasible(samples, m, lambda, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?;
    Ok(p.filter(|p| {
        sdp::exact_rate_for_affine_metric(p, samples).is_some_and(|r| r >= 0.999 * lambda)
    }))
}

/// A computed smallest eigenvalue and the point where it was found.
type Margin = (f64, Vec<f64>);

/// What the metric search with cuts found: the sampled rate, the metric and its smallest
/// margin at the falsification points (with where), or nothing; and its size.
struct MetricSearch {
    found: Option<(f64, MetricParts, Margin)>,
    /// Why none was found, when none was (the solver's verdict, the samples' spectra).
    why_none: String,
    samples: usize,
    rounds: usize,
}

/// Why the branch-and-bound stopped short.
enum Failure {
    Counterexample(Vec<f64>),
    /// The metric's Cholesky factorisation fails: there is no frame to prove in.
    MetricNotDefinite,
    Saturation(Vec<f64>),
    /// Still open: split `MAX_DEPTH` times (`true`) or `MAX_BOXES` examined (`false`).
    Undecided(Vec<f64>, bool),
}

struct Outcome {
    proved: usize,
    depth: usize,
    failure: Option<Failure>,
}

/// What the proof evaluates.
pub(crate) struct Problem<'a> {
    tapes: &'a LoopTapes,
    chosen: &'a [usize],
    x0: &'a [f64],
    params: &'a [f64],
    limits: &'a [[f64; 2]],
    shape: &'a MetricShape,
    box_names: &'a [String],
}

impl Problem<'_> {
    fn point_arguments(&self, y: &[f64]) -> Vec<f64> {
        let mut x = self.x0.to_vec();
        for (&i, v) in self.chosen.iter().zip(y) {
            x[i] = *v;
        }
        x.extend_from_slice(self.params);
        x
    }

    pub(crate) fn jacobian_at(&self, y: &[f64]) -> DMatrix<f64> {
        let n = self.tapes.n;
        DMatrix::from_row_slice(n, n, &self.tapes.jacobian.eval(&self.point_arguments(y)))
    }

    /// The Jacobian at the box point `y` with the metric's scaled states and their rates.
    fn sample_at(&self, y: &[f64]) -> sdp::AffineSample {
        let shape = self.shape;
        let xi_dot = match shape.states.is_empty() {
            true => Vec::new(),
            false => {
                let rates = self.tapes.rates.eval(&self.point_arguments(y));
                shape
                    .states
                    .iter()
                    .zip(&shape.half)
                    .map(|(&i, h)| rates[i] / h)
                    .collect()
            }
        };
        sdp::AffineSample {
            jacobian: self.jacobian_at(y),
            xi: shape.xi(y),
            xi_dot,
        }
    }

    /// The centre, the centre moved to each side's ends (one side at a time), and
    /// seeded random points of the box.
    pub(crate) fn sample_points(&self, bounds: &[[f64; 2]]) -> Vec<Vec<f64>> {
        let centre: Vec<f64> = bounds.iter().map(|[a, b]| 0.5 * (a + b)).collect();
        let mut points = vec![centre.clone()];
        for (i, [a, b]) in bounds.iter().enumerate() {
            for end in [*a, *b] {
                let mut y = centre.clone();
                y[i] = end;
                points.push(y);
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for _ in 0..SAMPLES {
            points.push(bounds.iter().map(|[a, b]| rng.gen_range(*a..=*b)).collect());
        }
        points
    }

    /// The metric search with cuts: a metric on the samples ([`search_metric`]), checked
    /// at [`FALSIFY_POINTS`] points at the rate to prove; while it fails somewhere, the
    /// worst [`CUTS_PER_ROUND`] failing points join the samples and the search runs again,
    /// for at most [`CUT_ROUNDS`] rounds. The last metric found is returned with its
    /// smallest margin (negative: it still fails somewhere).
    fn search_with_cuts(
        &self,
        bounds: &[[f64; 2]],
        fraction: f64,
    ) -> Result<MetricSearch, VerifyError> {
        let mut points = self.sample_points(bounds);
        let mut samples: Vec<sdp::AffineSample> =
            points.iter().map(|y| self.sample_at(y)).collect();
        let (mut rounds, mut upper) = (0, None);
        loop {
            rounds += 1;
            let Some((rate, p)) = search_metric_at_most(&samples, self.shape.states.len(), upper)?
            else {
                return Ok(MetricSearch {
                    found: None,
                    why_none: self.why_no_metric(&points, &samples)?,
                    samples: points.len(),
                    rounds,
                });
            };
            let lambda = fraction * rate;
            let p = match self.shape.states.is_empty() {
                true => p,
                false => least_varying_metric(&samples, self.shape.states.len(), rate, fraction)?
                    .unwrap_or(p),
            };
            let mut margins = self.margins(bounds, &p, lambda);
            margins.sort_by(|a, b| a.0.total_cmp(&b.0));
            let worst = margins[0].clone();
            if worst.0 >= 0.0 || rounds == CUT_ROUNDS {
                return Ok(MetricSearch {
                    found: Some((rate, p, worst)),
                    why_none: String::new(),
                    samples: points.len(),
                    rounds,
                });
            }
            upper = Some(rate);
            for (_, y) in margins
                .into_iter()
                .take_while(|m| m.0 < 0.0)
                .take(CUTS_PER_ROUND)
            {
                samples.push(self.sample_at(&y));
                points.push(y);
            }
        }
    }

    /// What the solver said at the search's first rate (`1e-4`) and, computed, how many
    /// samples' Jacobians have an eigenvalue in the closed right half-plane (where no
    /// constant metric has a positive rate; a state-dependent one may, through `Ṁ`).
    fn why_no_metric(
        &self,
        points: &[Vec<f64>],
        samples: &[sdp::AffineSample],
    ) -> Result<String, VerifyError> {
        let verdict = match self.shape.states.is_empty() {
            false => "the solver returned no metric at λ = 1e-4".to_string(),
            true => {
                let jacs: Vec<_> = samples.iter().map(|s| s.jacobian.clone()).collect();
                let ans = sdp::metric_feasible(&jacs, 1e-4, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?;
                match ans.verdict {
                    Feasibility::Infeasible { verified: true } => "at λ = 1e-4 the SDP is infeasible, proved from Clarabel's dual certificate (for these samples and I ⪯ P ⪯ cap·I)".to_string(),
                    Feasibility::Infeasible { verified: false } => format!("at λ = 1e-4 Clarabel says infeasible ({}; its certificate not verified)", ans.status),
                    Feasibility::Unknown => format!("at λ = 1e-4 Clarabel gave no verdict ({})", ans.status),
                    Feasibility::Feasible(_) => "at λ = 1e-4 Clarabel's metric has no positive rate when re-checked".to_string(),
                }
            }
        };
        let spectra: Vec<f64> = samples
            .iter()
            .map(|s| {
                let e = s.jacobian.clone().complex_eigenvalues();
                e.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        let unstable = spectra.iter().filter(|re| **re >= 0.0).count();
        let Some(k) = (0..spectra.len()).max_by(|&a, &b| spectra[a].total_cmp(&spectra[b])) else {
            return Ok(verdict);
        };
        let at = points[k]
            .iter()
            .zip(self.box_names)
            .map(|(v, n)| format!("{n} = {v:.4}"))
            .collect::<Vec<_>>()
            .join(", ");
        Ok(format!(
            "{verdict}; computed: {unstable} of {} samples' Jacobians have an eigenvalue with real part ≥ 0, where no constant metric has a positive rate (the largest real part {:.4e} /s, at {at})",
            samples.len(),
            spectra[k],
        ))
    }

    /// Prove the box, splitting it until every piece is proved or one fails.
    fn branch_and_bound(
        &self,
        bounds: &[[f64; 2]],
        (p, judge): (&[DMatrix<f64>], Judge<'_>),
        lambda: f64,
        max_boxes: usize,
    ) -> Outcome {
        use rayon::prelude::*;
        let width: Vec<f64> = bounds
            .iter()
            .map(|[a, b]| (b - a).max(f64::MIN_POSITIVE))
            .collect();
        let (weight, command_weight) = self.side_weights(bounds, judge, lambda);
        let centre =
            |b: &[[f64; 2]]| -> Vec<f64> { b.iter().map(|[l, h]| 0.5 * (l + h)).collect() };
        let mut out = Outcome {
            proved: 0,
            depth: 0,
            failure: None,
        };
        // level by level: the boxes of a level are judged in parallel, then taken in order,
        // so the outcome does not depend on the thread count
        let (mut level, mut examined) = (vec![bounds.to_vec()], 0usize);
        for depth in 0.. {
            let Some(first) = level.first() else {
                return out;
            };
            out.depth = depth;
            if examined + level.len() > max_boxes {
                out.failure = Some(Failure::Undecided(centre(first), false));
                return out;
            }
            examined += level.len();
            let judged: Vec<(BoxVerdict, bool)> = level
                .par_iter()
                .map(|b| {
                    let v = self.check_box(b, judge, lambda);
                    let fails =
                        !matches!(v, BoxVerdict::Proved) && self.fails_at(&centre(b), p, lambda);
                    (v, fails)
                })
                .collect();
            let mut next = Vec::new();
            for (b, (verdict, fails)) in level.into_iter().zip(judged) {
                let suggested = match verdict {
                    BoxVerdict::Proved => {
                        out.proved += 1;
                        continue;
                    }
                    _ if fails => {
                        out.failure = Some(Failure::Counterexample(centre(&b)));
                        return out;
                    }
                    BoxVerdict::Saturated if depth >= MAX_DEPTH => {
                        out.failure = Some(Failure::Saturation(centre(&b)));
                        return out;
                    }
                    _ if depth >= MAX_DEPTH => {
                        out.failure = Some(Failure::Undecided(centre(&b), true));
                        return out;
                    }
                    BoxVerdict::Open(k) => k,
                    BoxVerdict::Saturated => None,
                };
                // the side the centred test says adds most to its remainder; else, for a box
                // whose commands may leave their limits, where they vary most, and otherwise
                // the side that adds most to the midpoint test's radius
                let w = match verdict {
                    BoxVerdict::Saturated => &command_weight,
                    _ => &weight,
                };
                let score = |i: usize| w[i] * (b[i][1] - b[i][0]) / width[i];
                let k = suggested.unwrap_or_else(|| {
                    (0..b.len())
                        .max_by(|&i, &j| score(i).total_cmp(&score(j)))
                        .expect("a box has a side")
                });
                let mid = 0.5 * (b[k][0] + b[k][1]);
                let (mut left, mut right) = (b.clone(), b);
                left[k][1] = mid;
                right[k][0] = mid;
                next.push(left);
                next.push(right);
            }
            level = next;
        }
        out
    }

    /// How much each side of the box adds on its own (the others at the centre) to the
    /// midpoint test's radius term ([`Problem::margin`]) and to the commands' widths
    /// relative to their limits, plus a little so that a side that adds nothing still gets
    /// split last. A side's weight times its relative width is what the branch-and-bound
    /// splits by, when the centred test does not say.
    fn side_weights(
        &self,
        bounds: &[[f64; 2]],
        judge: Judge<'_>,
        lambda: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let centre: Vec<[f64; 2]> = bounds.iter().map(|[a, b]| [0.5 * (a + b); 2]).collect();
        let base = self.margin(&centre, judge, lambda).map_or(0.0, |[_, e]| e);
        let spread = |b: &[[f64; 2]]| -> f64 {
            let c = self.tapes.commands.eval_interval(&self.box_arguments(b));
            c.iter()
                .zip(self.limits)
                .map(|(c, [lo, hi])| (c.hi - c.lo) / (hi - lo).max(f64::MIN_POSITIVE))
                .sum()
        };
        let command_base = spread(&centre);
        (0..bounds.len())
            .map(|k| {
                let mut b = centre.clone();
                b[k] = bounds[k];
                let e = self
                    .margin(&b, judge, lambda)
                    .map_or(f64::INFINITY, |[_, e]| e);
                let c = spread(&b);
                (
                    (e - base).max(0.0) + 1e-9 * base.max(f64::MIN_POSITIVE),
                    (c - command_base).max(0.0) + 1e-12,
                )
            })
            .unzip()
    }

    /// Whether `−(Ṁ + JᵀM + MJ + 2λM)` is not positive definite at the point `y` (its
    /// smallest eigenvalue computed below zero).
    fn fails_at(&self, y: &[f64], p: &[DMatrix<f64>], lambda: f64) -> bool {
        self.margin_at(y, p, lambda) < 0.0
    }

    /// `λ_min(−(Ṁ + J(y)ᵀM + MJ(y) + 2λM))` with `M = M(y)` (`Ṁ = 0`, `M = P` for a
    /// constant metric), computed.
    fn margin_at(&self, y: &[f64], p: &[DMatrix<f64>], lambda: f64) -> f64 {
        let q = -sdp::affine_condition(p, &self.sample_at(y), lambda);
        q.symmetric_eigenvalues().min()
    }

    /// [`Problem::margin_at`] at [`FALSIFY_POINTS`] seeded random points of the box (seed
    /// 1: other points than the metric's samples), with the points.
    fn margins(&self, bounds: &[[f64; 2]], p: &[DMatrix<f64>], lambda: f64) -> Vec<Margin> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        (0..FALSIFY_POINTS)
            .map(|_| {
                let y: Vec<f64> = bounds.iter().map(|[a, b]| rng.gen_range(*a..=*b)).collect();
                (self.margin_at(&y, p, lambda), y)
            })
            .collect()
    }

    /// The midpoint matrix's smallest eigenvalue and the bound a box must beat (see
    /// [`ClosedLoopCertificate::whole_box_margin`]); `None` when the enclosure is not finite.
    fn margin(&self, b: &[[f64; 2]], judge: Judge<'_>, lambda: f64) -> Option<[f64; 2]> {
        let x = self.box_arguments(b);
        let (enclosure, _) = self.jacobian_on(&x);
        let (q, extra) = match judge {
            Judge::Constant(f) => self.box_matrix(&enclosure, f, lambda)?,
            Judge::Affine(p) => {
                affine::affine_box_matrix(&self.affine_box((b, &x), &enclosure, p)?, lambda)
            }
        };
        Some([q.symmetric_eigenvalues().min(), extra])
    }

    /// The Jacobian's enclosure on the interval arguments `x`, and whether it is continuous
    /// there (what the centred test needs): one interval evaluation for both.
    fn jacobian_on(&self, x: &[Interval]) -> (Vec<Interval>, bool) {
        self.tapes.jacobian.eval_interval_and_continuity(x)
    }

    /// The interval arguments of box `b`.
    fn box_arguments(&self, b: &[[f64; 2]]) -> Vec<Interval> {
        let mut x: Vec<Interval> = self.x0.iter().map(|v| Interval::point(*v)).collect();
        for (&i, [lo, hi]) in self.chosen.iter().zip(b) {
            x[i] = Interval { lo: *lo, hi: *hi };
        }
        x.extend(self.params.iter().map(|v| Interval::point(*v)));
        x
    }

    /// `−(JcᵀP + PJc + 2λP)` in the metric's coordinates (see [`congruent_matrix`]) over
    /// the Jacobian's `enclosure`: its symmetric midpoint and the 2-norm bound on what the
    /// enclosure's radius and the rounding may take from it.
    fn box_matrix(
        &self,
        enclosure: &[Interval],
        f: &Frame,
        lambda: f64,
    ) -> Option<(DMatrix<f64>, f64)> {
        let n = self.tapes.n;
        Some(congruent_matrix(&mid_rad(enclosure, n, n)?, f, lambda))
    }

    /// The centred test of box `b`: every `J(x)` on the box lies in
    /// `J(c) + Σₖ Hₖ(c)·δₖ + E`, `δ = x − c`, where `Hₖ = ∂J/∂xₖ` and `|E|` is bounded by the
    /// enclosure of `J(c)` and `Σₖ |Hₖ(box) − Hₖ(c)|·rₖ` (mean value theorem, entry by entry,
    /// for `J` continuous on the box; second order in the box's size). The affine part is a
    /// convex combination of its values at the box's vertices and `Q` is affine in `J`, so
    /// `Q ≻ 0` on the box follows from `Q ≻ 0` for every `J` within `|E|` (and the rounding)
    /// of each vertex's affine value — each checked in the metric's coordinates by the
    /// verified Cholesky. Tried for boxes of at most [`MAX_VERTEX_STATES`] states (2ⁿ
    /// vertices). Also says which side adds most to `E` (where to split). `x` is the box's
    /// interval arguments, `continuous` whether `J` is continuous there
    /// ([`Problem::jacobian_on`]).
    fn vertices_prove(
        &self,
        (b, x): (&[[f64; 2]], &[Interval]),
        continuous: bool,
        f: &Frame,
        lambda: f64,
    ) -> VertexTest {
        let n = self.tapes.n;
        let none = VertexTest {
            proved: false,
            split: None,
        };
        // the mean value theorem needs J continuous on the box
        if n > MAX_VERTEX_STATES || !continuous {
            return none;
        }
        let centre: Vec<[f64; 2]> = b.iter().map(|[lo, hi]| [0.5 * (lo + hi); 2]).collect();
        let at_centre = self.box_arguments(&centre);
        let (Some(jc), Some(hc), Some(hx)) = (
            mid_rad(&self.tapes.jacobian.eval_interval(&at_centre), n, n),
            mid_rad(&self.tapes.slopes.eval_interval(&at_centre), n * n, n),
            mid_rad(&self.tapes.slopes.eval_interval(x), n * n, n),
        ) else {
            return none;
        };
        // |δₖ| ≤ rₖ (rounded up)
        let r: Vec<f64> = b
            .iter()
            .zip(&centre)
            .map(|([lo, hi], [c, _])| (hi - c).max(c - lo) * (1.0 + 4.0 * UNIT_ROUNDOFF))
            .collect();
        let slope = |k: usize, m: &DMatrix<f64>| DMatrix::from_fn(n, n, |i, j| m[(i * n + j, k)]);
        // in the metric's coordinates: Cₖ = G·Hₖ(c)·T, C₀ = G·J(c)·T (G = TᵀP, K = G·T)
        let (g, tm, k_mat) = (&f.g, &f.t, &f.k);
        let c0 = g.mul(&jc).mul(tm);
        let mut cs = Vec::with_capacity(n);
        let mut remainder = Vec::with_capacity(n);
        for k in 0..n {
            let m = slope(k, &hc.mid);
            // |Hₖ(box) − Hₖ(c)mid| ≤ |Hₖ(box)mid − Hₖ(c)mid| + Hₖ(box)rad
            let gap = (slope(k, &hx.mid) - &m).abs() + slope(k, &hx.rad);
            let e = MidRad {
                mid: DMatrix::zeros(n, n),
                rad: gap * r[k],
            };
            remainder.push(g.mul(&e).mul(tm).rad);
            cs.push(g.mul(&MidRad::point(m)).mul(tm));
        }
        let split = (0..n).max_by(|&a, &b| remainder[a].norm().total_cmp(&remainder[b].norm()));
        // a vertex's X = C₀ + Σ ±rₖCₖ; Q = −(X + Xᵀ) − λ(K + Kᵀ): one radius for all vertices
        let mut x_abs = c0.mid.abs();
        let mut x_rad = c0.rad.clone();
        for k in 0..n {
            x_abs += cs[k].mid.abs() * r[k];
            x_rad += &cs[k].rad * r[k] + &remainder[k];
        }
        let x_rad = crate::midrad::round_up(x_rad + &x_abs * gamma(n + 2), 2 * n + 4);
        let k_sym = (&k_mat.mid + k_mat.mid.transpose()) * lambda;
        let q_rad = (&x_rad + x_rad.transpose())
            + (&k_mat.rad + k_mat.rad.transpose()) * lambda
            + (&x_abs * 2.0 + k_sym.abs()) * (4.0 * UNIT_ROUNDOFF);
        let q_rad = crate::midrad::round_up(q_rad, 8);
        let extra = q_rad.norm() * (1.0 + 2.0 * (q_rad.len() as f64 + 4.0) * UNIT_ROUNDOFF);
        let proved = (0..1usize << n).all(|v| {
            let mut x = c0.mid.clone();
            for (k, c) in cs.iter().enumerate() {
                let sign = if v >> k & 1 == 1 { 1.0 } else { -1.0 };
                x += &c.mid * (sign * r[k]);
            }
            let q = -(&x + x.transpose()) - &k_sym;
            matches!(prove_positive_definite(&q, extra), PdOutcome::Proved { .. })
        });
        VertexTest { proved, split }
    }

    fn check_box(&self, b: &[[f64; 2]], judge: Judge<'_>, lambda: f64) -> BoxVerdict {
        let x = self.box_arguments(b);
        let commands = self.tapes.commands.eval_interval(&x);
        let inside = commands
            .iter()
            .zip(self.limits)
            .all(|(c, [lo, hi])| c.lo >= *lo && c.hi <= *hi);
        if !inside {
            return BoxVerdict::Saturated;
        }
        let (enclosure, continuous) = self.jacobian_on(&x);
        // the affine metric's frame and enclosures serve both of its tests
        let on_box = match judge {
            Judge::Constant(_) => None,
            Judge::Affine(p) => self.affine_box((b, &x), &enclosure, p),
        };
        let midpoint = match (judge, &on_box) {
            (Judge::Constant(f), _) => self.box_matrix(&enclosure, f, lambda),
            (Judge::Affine(_), a) => a.as_ref().map(|a| affine::affine_box_matrix(a, lambda)),
        }
        .map(|(q, extra)| prove_positive_definite(&q, extra));
        if let Some(PdOutcome::Proved { .. }) = midpoint {
            return BoxVerdict::Proved;
        }
        let centred = match (judge, &on_box) {
            (Judge::Constant(f), _) => self.vertices_prove((b, &x), continuous, f, lambda),
            (Judge::Affine(p), Some(a)) => {
                self.affine_vertices_prove((b, &x), continuous, (p, a), lambda)
            }
            (Judge::Affine(_), None) => VertexTest {
                proved: false,
                split: None,
            },
        };
        match centred {
            VertexTest { proved: true, .. } => BoxVerdict::Proved,
            VertexTest { split, .. } => BoxVerdict::Open(split),
        }
    }
}

/// An interval enclosure (`rows × cols`, row-major) as ⟨midpoint, radius⟩, the radius
/// rounded up; `None` when an entry is not finite.
fn mid_rad(e: &[Interval], rows: usize, cols: usize) -> Option<MidRad> {
    if e.iter().any(|x| !(x.lo.is_finite() && x.hi.is_finite())) {
        return None;
    }
    let mid = DMatrix::from_fn(rows, cols, |r, c| {
        let x = e[r * cols + c];
        0.5 * (x.lo + x.hi)
    });
    let rad = DMatrix::from_fn(rows, cols, |r, c| {
        let (x, m) = (e[r * cols + c], mid[(r, c)]);
        (x.hi - m).max(m - x.lo) * (1.0 + 4.0 * UNIT_ROUNDOFF) + f64::MIN_POSITIVE
    });
    Some(MidRad { mid, rad })
}

/// `−(JᵀP + PJ + 2λP)` for every `J` of `j`, in the metric's coordinates: `TᵀQT` with
/// `T ≈ L⁻ᵀ` (the frame's); `Q ≻ 0` iff `TᵀQT ≻ 0` for a nonsingular `T`, and there a
/// radius of `J` costs about `√cond(P)` times less than in the states' own coordinates.
/// Returns the symmetric midpoint and the 2-norm bound of [`MidRad::symmetric_part`].
fn congruent_matrix(j: &MidRad, f: &Frame, lambda: f64) -> (DMatrix<f64>, f64) {
    let h = f.g.mul(j).mul(&f.t);
    let q = h
        .transpose()
        .add(&h)
        .add(&f.k.scale(2.0 * lambda))
        .scale(-1.0);
    q.symmetric_part()
}

/// `T ≈ L⁻ᵀ` for the Cholesky factor `L` of `P`, made exactly upper triangular: its
/// diagonal is non-zero, so `T` is nonsingular whatever the rounding (the congruence
/// needs no more). `None` when `P` is not numerically positive definite.
fn congruence(p: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = p.nrows();
    let l = p.clone().cholesky()?.l();
    let mut t = l
        .transpose()
        .solve_upper_triangular(&DMatrix::identity(n, n))?;
    for r in 0..n {
        for c in 0..r {
            t[(r, c)] = 0.0;
        }
    }
    (0..n)
        .all(|i| t[(i, i)].is_finite() && t[(i, i)] != 0.0)
        .then_some(t)
}

/// The metric `P` and what every box's test in the metric's coordinates needs from it,
/// computed once: `T ≈ L⁻ᵀ` ([`congruence`]), `G = TᵀP` and `K = G·T` as enclosures.
struct Frame {
    t: MidRad,
    g: MidRad,
    k: MidRad,
}

impl Frame {
    /// `None` when `P` is not numerically positive definite.
    fn new(p: &DMatrix<f64>) -> Option<Frame> {
        let t = congruence(p)?;
        let g = MidRad::point(t.transpose()).mul(&MidRad::point(p.clone()));
        let t = MidRad::point(t);
        let k = g.mul(&t);
        Some(Frame { t, g, k })
    }
}

/// How a box's inequality is checked: in the constant metric's coordinates (its frame
/// computed once), or with a metric affine in some states ([`affine`]: a frame per box,
/// `Ṁ` from the rates' enclosure).
#[derive(Clone, Copy)]
enum Judge<'a> {
    Constant(&'a Frame),
    Affine(&'a [DMatrix<f64>]),
}

#[derive(Clone, Copy)]
enum BoxVerdict {
    Proved,
    Saturated,
    /// Not proved; the side to split when the centred test says which.
    Open(Option<usize>),
}

/// What the centred test found: proved, and else the side that adds most to its remainder.
struct VertexTest {
    proved: bool,
    split: Option<usize>,
}

impl ClosedLoopCertificate {
    /// `certificate.md`.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Contraction certificate: `{}` ({} with {})\n\nStatus: **{}**{}.\n\n",
            self.scenario,
            self.model,
            self.controller,
            self.status,
            if self.reason.is_empty() {
                String::new()
            } else {
                format!(": {}", self.reason)
            }
        );
        if let Some(r) = self.proved_rate {
            let metric = match self.metric_states.is_empty() {
                true => "the constant metric P".to_string(),
                false => format!(
                    "the metric M(x) = P₀ + Σₛ ξₛ·Pₛ affine in {} (ξₛ the state scaled to [−1, 1] over the box)",
                    self.metric_states
                        .iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            };
            s.push_str(&format!(
                "Proved: the closed loop restricted to the box below contracts at rate λ = {r:.4e} /s in {metric}, for every state in the box, with the other states held as listed, while a trajectory stays in the box. Boxes proved: {}; deepest split: {}.\n\n",
                self.boxes_proved, self.max_depth_used
            ));
            if let Some(k) = self.metric_condition {
                s.push_str(&format!(
                    "Computed (not proved): the metric's condition number on the box is at most {k:.3e}, so two trajectories in the box approach as ‖δx(t)‖ ≤ √κ·e^(−λt)·‖δx(0)‖ in the states' own units: the bound falls below ‖δx(0)‖ only after ln(√κ)/λ = {:.1} s.\n\n",
                    0.5 * k.ln() / r
                ));
            }
        }
        if let Some(e) = &self.exit_time {
            s.push_str(&format!(
                "Proved: the box holds no equilibrium: `{}`'s rate keeps one sign on the whole box, at least {:.3e} in magnitude (interval enclosure of the loop's rates), so every trajectory leaves the box within {:.4} s, and a rate proved here says nothing about longer times.\n\n",
                e.state, e.min_speed, e.seconds
            ));
        }
        if let Some([q, e]) = self.whole_box_margin {
            s.push_str(&format!("On the whole box, in the metric's coordinates, the midpoint test's matrix has smallest eigenvalue {q:.3e} against {e:.3e} that the enclosure's radius and the rounding may take (the midpoint test proves a box when the first is larger; otherwise the centred test at the box's vertices may, or the box is split).\n\n"));
        }
        if let Some(r) = self.sampled_rate {
            s.push_str(&format!(
                "Sampled (not proved): a metric with rate {r:.4e} /s exists on the samples ({} points, after {} round(s) of the search with cuts).\n\n",
                self.metric_samples, self.cut_rounds
            ));
        }
        if let Some(m) = &self.sampled_margin {
            let verdict = match m.smallest_eigenvalue < 0.0 {
                true => "negative: the metric fails there, a counterexample (no proof attempted)",
                false => {
                    "positive: no point checked violates the inequality (evidence, not a proof)"
                }
            };
            s.push_str(&format!(
                "Computed (not proved): at {} seeded random points of the box the smallest eigenvalue of {} is {:.3e}, {verdict}.\n\n",
                m.points,
                match self.metric_states.is_empty() {
                    true => "−(JᵀP + PJ + 2λP)",
                    false => "−(Ṁ + JᵀM + MJ + 2λM)",
                },
                m.smallest_eigenvalue
            ));
        }
        if let Some(m) = &self.slowest_mode {
            let kind = match &m.mostly_in {
                Some(state) => format!("a real mode, mostly in `{state}`"),
                None => format!("an oscillatory mode, ±{:.3e} rad/s", m.imaginary),
            };
            s.push_str(&format!(
                "Computed (not proved): at the box's centre the loop's slowest eigenvalue has real part {:.4e} /s ({kind}), so no constant metric contracts it faster than {:.4e} /s there.\n\n",
                m.real, m.rate_bound
            ));
        }
        s.push_str("| state | box |\n|---|---|\n");
        for (n, [a, b]) in &self.region {
            s.push_str(&format!("| `{n}` | [{a}, {b}] |\n"));
        }
        s.push_str("\nHeld at their values at t = 0: ");
        s.push_str(
            &self
                .held
                .iter()
                .map(|(n, v)| format!("`{n}` = {v}"))
                .collect::<Vec<_>>()
                .join(", "),
        );
        s.push_str(&format!(
            "\n\nModel SHA-256 {}; controller SHA-256 {}.\n\nHow this was checked: {}.\n",
            self.model_sha256, self.controller_sha256, self.how
        ));
        s
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    #[test]
    fn the_heading_loop_is_limited_by_its_nearly_undamped_sway() {
        // straight running at 2 m/s: the sway's linear damping has faded to
        // d2·exp(−3U) and the cross-flow drag is quadratic, so v barely decays
        let s = sim::actuated::ActuatedScenario::load("remus100-heading-step").unwrap();
        let c = certify(&s).unwrap();
        let m = c.slowest_mode.as_ref().unwrap();
        assert_eq!(m.mostly_in.as_deref(), Some("v"), "{m:?}");
        assert!(m.rate_bound > 0.0 && m.rate_bound < 1e-3, "{m:?}");
        assert_eq!(m.imaginary, 0.0);
        // the search finds nothing faster than the spectrum allows, and nothing is proved
        assert!(
            c.sampled_rate
                .is_none_or(|r| r <= m.rate_bound * (1.0 + 1e-6)),
            "{c:?}"
        );
        assert_eq!(c.status, "not proved");
        assert!(c.markdown().contains("mostly in `v`"));
    }

    /// The depth-plane scenario with its box shrunk `factor` times about its centre.
    pub(super) fn depth_box_shrunk(factor: f64) -> sim::actuated::ActuatedScenario {
        let mut s = sim::actuated::ActuatedScenario::load("remus100-depth-step").unwrap();
        let r = s.spec.certificate.as_mut().unwrap();
        for b in r.states.values_mut() {
            let (c, h) = (0.5 * (b[0] + b[1]), 0.5 * (b[1] - b[0]) / factor);
            *b = [c - h, c + h];
        }
        s
    }

    #[test]
    fn the_depth_plane_loop_is_proved_on_a_third_of_its_box_by_the_centred_test() {
        let s = depth_box_shrunk(3.0);
        let fraction = s.spec.certificate.as_ref().unwrap().rate_fraction.unwrap();
        let c = certify(&s).unwrap();
        assert_eq!(c.status, "proved", "{}", c.markdown());
        let bound = c.slowest_mode.as_ref().unwrap().rate_bound;
        let (rate, sampled) = (c.proved_rate.unwrap(), c.sampled_rate.unwrap());
        assert!(sampled <= bound * (1.0 + 1e-6), "{bound}");
        // the scenario asks for half the sampled rate
        assert_eq!(fraction, 0.5);
        assert!(rate > 0.0 && (rate - fraction * sampled).abs() < 1e-15);
        // the midpoint test alone cannot prove the box: it took the centred test and splits
        let [q, e] = c.whole_box_margin.unwrap();
        assert!(q < e, "{q} {e}");
        assert!(c.boxes_proved > 1, "{}", c.boxes_proved);
        // the metric holds at every falsification point (evidence the search is right)
        assert!(c.sampled_margin.as_ref().unwrap().smallest_eigenvalue > 0.0);
        assert!(
            c.markdown()
                .contains("Proved: the closed loop restricted to the box")
        );
    }

    /// `examples/certify/remus100-depth-speed-1-3.toml`: the depth-plane box a tenth of
    /// the scenario's, but over the speed range `u ∈ [1, 3]` m/s, its metric affine in `u`
    /// as the file says or constant (`affine = false`).
    fn speed_range(affine: bool) -> sim::actuated::ActuatedScenario {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/certify/remus100-depth-speed-1-3.toml"
        );
        let mut s = sim::actuated::ActuatedScenario::load(file).unwrap();
        let r = s.spec.certificate.as_mut().unwrap();
        assert_eq!(r.metric_states.as_deref(), Some(&["u".to_string()][..]));
        if !affine {
            r.metric_states = None;
        }
        s
    }

    /// Over the speed range the loop's slow modes change with `u`: a metric affine in `u`
    /// proves a faster rate than the best constant one (both proved on the whole box).
    #[test]
    fn a_metric_affine_in_speed_proves_a_faster_rate_over_the_speed_range() {
        let constant = certify(&speed_range(false)).unwrap();
        let affine = certify(&speed_range(true)).unwrap();
        for c in [&constant, &affine] {
            assert_eq!(c.status, "proved", "{}", c.markdown());
            // the box holds the trim: no state's rate keeps one sign on it
            assert!(c.exit_time.is_none(), "{:?}", c.exit_time);
        }
        let (rc, ra) = (constant.proved_rate.unwrap(), affine.proved_rate.unwrap());
        assert!(ra > 1.1 * rc, "affine {ra} constant {rc}");
        assert_eq!(affine.metric_states, ["u"]);
        assert_eq!(affine.metric_slopes.len(), 1);
        assert!(constant.metric_slopes.is_empty());
        assert!(affine.markdown().contains("affine in `u`"));
        // the slope is used: the metric is not constant
        let slope = affine.metric_slopes[0]
            .iter()
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        assert!(slope > 1e-3, "{slope}");
    }

    /// On a box the loop crosses (a hundredth of the scenario's: the speed at 1 200 rpm is
    /// not in it) a metric affine in `u` can take its `Ṁ` from the crossing and prove a
    /// rate far above the slowest mode's; the certificate then says how soon every
    /// trajectory leaves the box.
    #[test]
    fn a_box_without_an_equilibrium_says_how_soon_every_trajectory_leaves_it() {
        let mut s = depth_box_shrunk(100.0);
        s.spec.certificate.as_mut().unwrap().metric_states = Some(vec!["u".into()]);
        let c = certify(&s).unwrap();
        assert_eq!(c.status, "proved", "{}", c.markdown());
        let bound = c.slowest_mode.as_ref().unwrap().rate_bound;
        assert!(c.proved_rate.unwrap() > 10.0 * bound, "{c:?}");
        let e = c.exit_time.as_ref().expect("an exit time");
        let [lo, hi] = c.region[&e.state];
        assert!(
            e.seconds > 0.0 && e.seconds >= (hi - lo) / e.min_speed,
            "{e:?}"
        );
        assert!(e.seconds < 10.0, "{e:?}");
        assert!(c.markdown().contains("holds no equilibrium"));
    }

    #[test]
    fn the_metric_states_must_be_a_few_distinct_states_of_the_box() {
        for (states, expect) in [
            (vec!["psi"], "`psi` is not a state of the box"),
            (vec!["u", "u"], "`u` is named twice"),
            (vec!["u", "w", "q", "theta"], "4 states, at most 3 allowed"),
        ] {
            let mut s = depth_box_shrunk(1.0);
            let r = s.spec.certificate.as_mut().unwrap();
            r.metric_states = Some(states.iter().map(|n| n.to_string()).collect());
            let e = certify(&s).err().unwrap().to_string();
            assert!(
                e.contains("certificate.metric_states") && e.contains(expect),
                "{e}"
            );
        }
        let mut s = depth_box_shrunk(1.0);
        let r = s.spec.certificate.as_mut().unwrap();
        r.states.insert("u".into(), [2.0, 2.0]);
        r.metric_states = Some(vec!["u".into()]);
        let e = certify(&s).err().unwrap().to_string();
        assert!(e.contains("side of the box has no width"), "{e}");
    }

    #[test]
    fn a_rate_fraction_outside_0_1_and_an_empty_box_budget_are_named() {
        for (field, value, expect) in [
            ("rate_fraction", "1.5", "certificate.rate_fraction = 1.5"),
            ("rate_fraction", "0", "certificate.rate_fraction = 0"),
            ("max_boxes", "0", "certificate.max_boxes = 0"),
        ] {
            let mut s = depth_box_shrunk(1.0);
            let r = s.spec.certificate.as_mut().unwrap();
            match field {
                "rate_fraction" => r.rate_fraction = Some(value.parse().unwrap()),
                _ => r.max_boxes = Some(value.parse().unwrap()),
            }
            let e = certify(&s).err().unwrap().to_string();
            assert!(
                e.contains(expect) && e.contains("remus100-depth-step"),
                "{e}"
            );
        }
    }

    /// The metric the SDP finds on the first samples fails elsewhere in a box three times
    /// the scenario's; the cuts repair it.
    #[test]
    fn the_metric_search_adds_the_points_where_its_metric_fails() {
        // three times the scenario's box, at the default fraction of the sampled rate
        let mut s = depth_box_shrunk(1.0 / 3.0);
        s.spec.certificate.as_mut().unwrap().rate_fraction = None;
        let setup = LoopSetup::new(&s).unwrap();
        let problem = setup.problem();
        let points = problem.sample_points(&setup.bounds);
        let samples: Vec<_> = points.iter().map(|y| problem.sample_at(y)).collect();
        let (rate, p) = search_metric_at_most(&samples, 0, None).unwrap().unwrap();
        let lambda = setup.fraction * rate;
        let first = problem.margins(&setup.bounds, &p, lambda);
        assert!(
            first.iter().any(|(m, _)| *m < 0.0),
            "the first metric holds everywhere"
        );
        let search = problem
            .search_with_cuts(&setup.bounds, setup.fraction)
            .unwrap();
        let (_, _, (smallest, _)) = search.found.unwrap();
        assert!(
            smallest > 0.0 && search.rounds >= 2,
            "{smallest} {}",
            search.rounds
        );
        assert!(search.samples > points.len());
    }

    /// No rate above the slowest mode holds at the box's centre, so neither test may prove
    /// it on any box around the centre, however small.
    #[test]
    fn a_rate_above_the_slowest_mode_is_proved_by_neither_test() {
        let s = depth_box_shrunk(1e4);
        let setup = LoopSetup::new(&s).unwrap();
        let problem = setup.problem();
        let c = certify(&s).unwrap();
        assert_eq!(c.status, "proved");
        let p = DMatrix::from_row_slice(setup.chosen.len(), setup.chosen.len(), &c.metric);
        let f = Frame::new(&p).unwrap();
        let bound = c.slowest_mode.as_ref().unwrap().rate_bound;
        let centre: Vec<[f64; 2]> = setup
            .bounds
            .iter()
            .map(|[a, b]| [0.5 * (a + b); 2])
            .collect();
        for b in [setup.bounds.clone(), centre] {
            let x = problem.box_arguments(&b);
            let (_, continuous) = problem.jacobian_on(&x);
            for lambda in [1.5 * bound, 1.01 * bound] {
                assert!(!matches!(
                    problem.check_box(&b, Judge::Constant(&f), lambda),
                    BoxVerdict::Proved
                ));
                assert!(
                    !problem
                        .vertices_prove((&b, &x), continuous, &f, lambda)
                        .proved
                );
            }
            // and the rate it proved is proved again on the same box
            assert!(matches!(
                problem.check_box(&b, Judge::Constant(&f), c.proved_rate.unwrap()),
                BoxVerdict::Proved
            ));
        }
    }
}
