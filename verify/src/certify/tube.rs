//! The robust tube of the ideal controller: a proved bound on the tracking error for
//! **every plant in a parameter box**, when the controller was designed for one point of
//! it (docs/certificates.md, "Robust tube").
//!
//! With the controller's `Θ_d` and the plant's `Θ`, the error `z = (e, s) = (η − η_d,
//! v − v_r)` obeys `G_Θ ż = J1(x, Θ) z + (0, f)`, `G_Θ = diag(I, M_Θ)`, exactly: the nominal
//! identity of the coverage proof plus the force the controller gets wrong,
//! `f = Φ(η₂, v, v_r, v̇_r)(Θ_d − Θ)` (its law is affine in Θ, eq (37)). Two facts are proved
//! on the region for every plant of the box, from the generated interval kernels:
//! - **contraction with a margin on the velocities**: `−sym J1 − λ G_Θ − μ·diag(0, I) ⪰ 0`
//!   (the position block is `K_p − λI`; the velocity block is enclosed in interval
//!   arithmetic over the box at the 64 vertices of the `|v|` box, where `sym J1` is affine
//!   in `|v|`, and proved by the verified eigenvalue bound minus the enclosure's radius);
//! - **the force error** `‖f‖₂` over each step of a candidate tube (the kernels
//!   `reference_velocity`, `reference_acceleration`, `controller_regressor` on intervals).
//!
//! Then `V = zᵀG_Θz` obeys `V̇ ≤ −2λV − 2μ‖s‖² + 2‖s‖‖f‖ ≤ −2λV + ‖f‖²/(2μ)`, integrated
//! exactly step by step and rounded upwards; `‖e_lin‖, ‖e_ang‖ ≤ √V` and
//! `|s_i| ≤ √(V (M⁻¹)_ii)`. The force bound depends on the error (through `v_r`, `v̇_r`, `v`),
//! so it is taken over a candidate tube and the result accepted only if it stays strictly
//! inside that candidate on every step and the state bounds it implies strictly inside the
//! region: up to the first time the state could touch either, every bound is valid, so it
//! never does (the bootstrap of the coverage proof, on a tube).

use kernel_api::{Interval, KernelId};
use nalgebra::DMatrix;
use serde::Serialize;
use sim::Scenario;
use sim::closed_loop::TrajectoryEnclosure;

use std::cell::RefCell;

use super::comparison::{Comparison, Step, StepBounds, up};
use super::invariance::{self, Setting, Worst};
use crate::VerifyError;

/// One parameter's range in the box.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParameterRange {
    /// Name (the model's `[identified]` list).
    pub name: String,
    /// The value the controller was designed with.
    pub design: f64,
    /// Smallest plant value in the box.
    pub lo: f64,
    /// Largest plant value in the box.
    pub hi: f64,
}

/// A box of plants around the controller's design: every parameter of the kernels'
/// parameter vector within `[lo, hi]`, independently.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParameterBox {
    /// How the box was declared, in words.
    pub description: String,
    /// Every parameter, in the kernels' order.
    pub parameters: Vec<ParameterRange>,
}

impl ParameterBox {
    /// The parameters named in `names` (every identified parameter when empty) within
    /// `±relative·|Θ_d,i|` of the scenario's design values; the others exactly at them.
    pub fn relative(
        s: &Scenario,
        names: &[String],
        relative: f64,
    ) -> Result<ParameterBox, VerifyError> {
        if !(relative.is_finite() && relative >= 0.0) {
            return Err(VerifyError::Unsupported(format!(
                "the mismatch box needs a relative half-width ≥ 0, not {relative}"
            )));
        }
        let all = &s.model().layout().theta_names;
        for n in names {
            if !all.contains(n) {
                return Err(VerifyError::Unsupported(format!(
                    "parameter `{n}` of the mismatch box is not one of model `{}`'s identified parameters ({})",
                    s.model().name(),
                    all.join(", ")
                )));
            }
        }
        let design = s.theta_design();
        let parameters = all
            .iter()
            .zip(&design)
            .map(|(name, &d)| {
                let r = if names.is_empty() || names.contains(name) {
                    relative * d.abs()
                } else {
                    0.0
                };
                ParameterRange {
                    name: name.clone(),
                    design: d,
                    lo: (d - r).next_down().min(d),
                    hi: (d + r).next_up().max(d),
                }
            })
            .collect();
        let which = if names.is_empty() {
            "every identified parameter".to_string()
        } else {
            names.join(", ")
        };
        Ok(ParameterBox {
            description: format!(
                "{which} of the plant within ±{} % of the controller's design value",
                sim::output::human(100.0 * relative)
            ),
            parameters,
        })
    }

    /// The box a sweep plan's bounded variations span: every plant parameter and current
    /// component it varies uniformly, within its half-width of the base scenario's value,
    /// and what else the plan varies, which the box does not cover (initial states,
    /// actuator limits: their columns; a gain grid). A parameter drawn from a normal
    /// distribution has no box: refused, named.
    pub fn from_plan(plan: &sim::sweep::Plan) -> Result<(ParameterBox, Vec<String>), VerifyError> {
        let s = plan.base();
        let names = &s.model().layout().theta_names;
        let design = s.theta_design();
        let mut lo = design.clone();
        let mut hi = design.clone();
        let mut varied = Vec::new();
        let mut uncovered = Vec::new();
        for v in &plan.varied {
            let name = match (v.plant_parameter(), v.disturbance_component()) {
                (Some(n), _) => n.to_string(),
                (None, Some(i)) => format!("tc{}", i + 1),
                (None, None) => {
                    uncovered.push(format!("`{}`", v.column));
                    continue;
                }
            };
            let Some(w) = v.uniform_half_width() else {
                return Err(VerifyError::Unsupported(format!(
                    "{}: `{}` is drawn from a normal distribution, so no box holds every draw: use `distribution = \"uniform\"` to certify it",
                    plan.file, v.column
                )));
            };
            let Some(i) = names.iter().position(|n| *n == name) else {
                return Err(VerifyError::Unsupported(format!(
                    "{}: `{}` is not one of model `{}`'s identified parameters, which the box is on",
                    plan.file,
                    v.column,
                    s.model().name()
                )));
            };
            lo[i] = lo[i].min((v.base - w).next_down());
            hi[i] = hi[i].max((v.base + w).next_up());
            varied.push(name);
        }
        if !plan.grid.is_empty() {
            uncovered.push(format!("a grid of {} gain settings", plan.grid_points()));
        }
        let parameters = names
            .iter()
            .zip(&design)
            .enumerate()
            .map(|(i, (name, &d))| ParameterRange {
                name: name.clone(),
                design: d,
                lo: lo[i],
                hi: hi[i],
            })
            .collect();
        Ok((
            ParameterBox {
                description: format!(
                    "the uniform variations of plan `{}` ({})",
                    plan.name,
                    if varied.is_empty() {
                        "none".to_string()
                    } else {
                        varied.join(", ")
                    }
                ),
                parameters,
            },
            uncovered,
        ))
    }

    /// Whether a plant's Θ (the kernels' order) lies in the box.
    pub fn contains(&self, theta: &[f64]) -> bool {
        theta.len() == self.parameters.len()
            && theta
                .iter()
                .zip(&self.parameters)
                .all(|(t, p)| p.lo <= *t && *t <= p.hi)
    }

    /// The plant's Θ as intervals.
    fn plant(&self) -> Vec<Interval> {
        self.parameters
            .iter()
            .map(|p| Interval::new(p.lo, p.hi))
            .collect()
    }

    /// `Θ_d − Θ` over the box, outward rounded.
    fn mismatch(&self) -> Vec<Interval> {
        self.parameters
            .iter()
            .map(|p| Interval::point(p.design) - Interval::new(p.lo, p.hi))
            .collect()
    }
}

/// What the robust tube proves (or why it does not).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RobustTube {
    /// "proved" or "not proved: …".
    pub status: String,
    /// The parameter box.
    #[serde(rename = "box")]
    pub parameter_box: ParameterBox,
    /// The disturbance bound `w̄` and its parts.
    pub disturbance: DisturbanceBound,
    /// `|p − p_d| ≤` this [m] on `[from_time, horizon]` (`None`: not proved).
    pub position_error_bound: Option<f64>,
    /// `‖(φ, θ, ψ) − (φ_d, θ_d, ψ_d)‖₂ ≤` this [rad] on `[from_time, horizon]`.
    pub attitude_error_bound: Option<f64>,
    /// Start of the window the two bounds are stated on (the scenario's settling time).
    pub from_time: f64,
    /// End of it (the scenario's duration).
    pub horizon: f64,
    /// The velocity box `|v_i| ≤` the Jacobian was enclosed on (inside the region).
    pub velocity_box: [f64; 6],
    /// Pitch bound of that box.
    pub theta_box: f64,
    /// Proved bounds on `|u| … |r|, |θ|` over `[0, horizon]` (inside the region).
    pub state_bounds: Vec<invariance::InvarianceBound>,
    /// Candidate tubes tried.
    pub rounds: usize,
    /// Steps of the rigorous integration.
    pub steps: usize,
    /// Whether this scenario's own plant lies in the box (and nothing else the tube does
    /// not model is configured): then the tube bounds this very run.
    pub covers_this_run: bool,
    /// What the argument is, in words.
    pub argument: String,
    /// What it assumes.
    pub assumptions: Vec<String>,
    /// This scenario's run against the bound, when it was simulated.
    pub observed: Option<ObservedTube>,
    /// Wall time of the proof [s] (not part of the claim).
    pub wall_seconds: f64,
}

/// A simulated run against the tube's bounds.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ObservedTube {
    /// Largest `|p − p_d|` on `[from_time, horizon]` [m].
    pub position_error_max: f64,
    /// Largest attitude error norm on the same window [rad].
    pub attitude_error_max: f64,
    /// Proved position bound over the observed error (how conservative the proof is).
    pub position_ratio: Option<f64>,
}

/// The disturbance the nominal loop is proved against, and the rates it is weighed with.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct DisturbanceBound {
    /// `sup |Φ(Θ_d − Θ)|` per axis over the tube [N, N·m]: the force the controller gets
    /// wrong (the current `tc1..tc6` is part of Θ, so a box on it is the current's part).
    /// `None`: not proved.
    pub mismatch_force: Option<[f64; 6]>,
    /// `sup ‖Φ(Θ_d − Θ)‖₂` over the tube.
    pub force_norm: Option<f64>,
    /// The proved rate `λ` of `V = zᵀG_Θz` (`−sym J1 − λG_Θ − μ·diag(0, I) ⪰ 0`).
    pub lambda: Option<f64>,
    /// The proved velocity margin `μ` of the same inequality.
    pub mu: Option<f64>,
    /// `sup ‖f‖₂ / (2√(λμ))`: the radius `√V` the tube settles to under the largest force.
    pub steady_radius: Option<f64>,
    /// What the argument does not bound (sensor noise, thruster saturation), named.
    pub not_included: Vec<String>,
}

/// The robust tube of the ideal controller of `s` for every plant of `pbox` on the model's
/// region (see the module doc); with `run` (the scenario's own simulation), the run is
/// checked against it: a run whose plant lies in the box and that exceeds a proved bound
/// is `VerifyError::Inconsistent`.
pub fn robust_tube(
    s: &Scenario,
    pbox: &ParameterBox,
    run: Option<&sim::RunOutput>,
) -> Result<RobustTube, VerifyError> {
    let mut tube = tube_with_factor(s, pbox, 1.0)?;
    if let Some(run) = run {
        let observed = tube.observe(run);
        tube.check_run(s, &observed)?;
        tube.observed = Some(observed);
    }
    Ok(tube)
}

/// The same argument with the disturbance bound multiplied by `factor`: a sensitivity
/// study (how much of the tube is the mismatch), and the test of the tests (a bound that
/// is too small must be caught by runs). For `factor ≠ 1` it is **not a proof**, and its
/// status says so.
pub fn robust_tube_scaled(
    s: &Scenario,
    pbox: &ParameterBox,
    factor: f64,
) -> Result<RobustTube, VerifyError> {
    let mut tube = tube_with_factor(s, pbox, factor)?;
    if factor != 1.0 && tube.status == "proved" {
        tube.status = format!(
            "not a proof: the disturbance bound was multiplied by {} (sensitivity study)",
            sim::output::human(factor)
        );
        tube.covers_this_run = false;
    }
    Ok(tube)
}

fn tube_with_factor(
    s: &Scenario,
    pbox: &ParameterBox,
    factor: f64,
) -> Result<RobustTube, VerifyError> {
    let model = s.model();
    let layout = model.layout();
    let gains = generated::vehicle::ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    };
    let (rotation_ok, rotation_check) = super::scope::rotation_check(model)?;
    let design = s.theta_design();
    let set = Setting {
        model,
        gains: &gains,
        vm: layout.velocity_max,
        theta_max: layout.theta_max,
        row_bounds: layout.facts.euler_rate_inverse_row_bounds,
        params: &design,
        rotation_check,
        metric_radius: 0.0,
    };
    if rotation_ok {
        prove(s, set, pbox, factor)
    } else {
        let mut t = empty_tube(s, pbox);
        t.status = format!(
            "not proved: the argument needs RᵀR = I, and {}",
            set.rotation_check
        );
        Ok(t)
    }
}

impl RobustTube {
    /// A run's largest errors on the tube's window (`[from_time, horizon]`).
    pub fn observe(&self, run: &sim::RunOutput) -> ObservedTube {
        let col = |n: &str| run.column(n).unwrap_or_default();
        let t = col("t");
        let names = ["x", "y", "z", "phi", "theta", "psi"];
        let err: Vec<Vec<f64>> = names
            .iter()
            .map(|n| {
                col(n)
                    .iter()
                    .zip(col(&format!("{n}_d")))
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect();
        let (mut pos, mut att) = (0.0f64, 0.0f64);
        for (k, &tk) in t.iter().enumerate() {
            if tk < self.from_time {
                continue;
            }
            let norm = |r: std::ops::Range<usize>| r.map(|i| err[i][k].powi(2)).sum::<f64>().sqrt();
            pos = pos.max(norm(0..3));
            att = att.max(norm(3..6));
        }
        ObservedTube {
            position_error_max: pos,
            attitude_error_max: att,
            position_ratio: self
                .position_error_bound
                .filter(|_| pos > 0.0)
                .map(|b| b / pos),
        }
    }

    /// `Err(Inconsistent)` when a run the tube covers exceeds a proved bound (beyond the
    /// integration's own error): a bug, as for every proved bound.
    pub fn check_run(&self, s: &Scenario, o: &ObservedTube) -> Result<(), VerifyError> {
        if !self.covers_this_run {
            return Ok(());
        }
        let slack = super::scope::integration_slack(s);
        let pairs = [
            ("position", self.position_error_bound, o.position_error_max),
            ("attitude", self.attitude_error_bound, o.attitude_error_max),
        ];
        for (what, bound, observed) in pairs {
            if let Some(b) = bound
                && observed > b + slack * b.max(1.0)
            {
                return Err(VerifyError::Inconsistent {
                    scenario: s.name().to_string(),
                    claim: format!(
                        "the robust tube's {what} error on [{}, {}] s",
                        self.from_time, self.horizon
                    ),
                    claimed: b,
                    observed,
                    at: self.from_time,
                });
            }
        }
        Ok(())
    }
}

/// Step of the tube's integration [s].
const H_MAX: f64 = 0.02;
/// Candidate tubes tried before giving up.
const MAX_ROUNDS: usize = 40;

/// Everything one round needs that does not change between rounds.
struct Problem<'a> {
    set: Setting<'a>,
    traj: TrajectoryEnclosure,
    /// The plant's Θ over the box.
    plant: Vec<Interval>,
    /// `Θ_d − Θ` over the box.
    mismatch: Vec<Interval>,
    /// `M⁻¹` over the parameter box (6×6, row-major).
    m_inv: Vec<Interval>,
    /// `diag(I, M)⁻¹` over the parameter box (12×12).
    g_inv: Vec<Interval>,
    /// The proved rate and velocity margin.
    lambda: f64,
    mu: f64,
    /// `|z(0)|` and `V(0)` for every plant of the box, rounded up.
    w0: Vec<f64>,
    v0: f64,
    /// First step of the grid.
    h0: f64,
    /// Factor on the disturbance bound (1 for the proof).
    factor: f64,
}

/// One round's result.
struct Round {
    /// Enclosure of `|z|` on each step.
    enclosures: Vec<Vec<f64>>,
    /// `sup V` on each step.
    energy: Vec<f64>,
    /// `[t0, t1]` of each step.
    steps: Vec<(f64, f64)>,
    worst: Worst,
    /// `sup |f_i|` per axis over the whole run.
    force: [f64; 6],
    /// `sup ‖f‖₂` over the whole run.
    force_norm: f64,
}

/// Prove the robust tube of the ideal controller of `s` for the plants of `pbox`, on the
/// region `set.vm`, `set.theta_max`. `set` carries the model, gains and row bounds (its
/// `params` are the design's).
fn prove(
    s: &Scenario,
    set: Setting<'_>,
    pbox: &ParameterBox,
    factor: f64,
) -> Result<RobustTube, VerifyError> {
    let clock = std::time::Instant::now();
    let mut tube = empty_tube(s, pbox);
    if s.controller() != sim::ControllerKind::Ideal {
        tube.status = "not proved: the robust tube is for the ideal controller".into();
        return Ok(tube);
    }
    let others = other_deviations(s);
    tube.covers_this_run = others.is_empty() && pbox.contains(&s.theta_true());
    tube.disturbance.not_included = others;
    let p = match problem(s, set, pbox, factor)? {
        Ok(p) => p,
        Err(why) => {
            tube.status = format!("not proved: {why}");
            return Ok(tube);
        }
    };
    tube.disturbance.lambda = Some(p.lambda);
    tube.disturbance.mu = Some(p.mu);
    let (bv, theta_b) = (p.set.vm, p.set.theta_max);
    // the region's comparison matrix, for the first round (no candidate tube yet)
    let region_system =
        match invariance::comparison_on_box(&p.set, &p.g_inv, &p.plant, &bv, theta_b)? {
            Ok(c) => c,
            Err(why) => {
                tube.status = format!("not proved: {why}");
                return Ok(tube);
            }
        };
    let mut search = Search::new();
    let stop = loop {
        tube.rounds += 1;
        if tube.rounds > MAX_ROUNDS {
            break None;
        }
        let r = tube_round(
            &p,
            &region_system,
            search.candidate.as_deref(),
            search.forced,
            s.duration(),
        )?;
        if let Some(stop) = search.after(r, &bv, theta_b, tube.from_time) {
            break Some(stop);
        }
    };
    tube.rounds = tube.rounds.min(MAX_ROUNDS);
    match (search.closed.take(), stop) {
        (Some(r), _) => {
            tube.velocity_box = bv;
            tube.theta_box = theta_b;
            conclude(&mut tube, &p, &r);
        }
        (None, Some(Err(why))) => tube.status = format!("not proved: {why}"),
        (None, _) if !search.forced => {
            tube.status = "not proved: even without the force error the bound does not stay in the region (the coverage argument does not close for this box of plants)".into();
        }
        (None, _) => {
            tube.status = format!(
                "not proved: no candidate tube closed ({} rounds, candidates grown up to {}×): the force error grows with the tube faster than the loop contracts it on this box",
                tube.rounds, search.growth
            );
        }
    }
    tube.wall_seconds = clock.elapsed().as_secs_f64();
    Ok(tube)
}

/// The search for a candidate tube that the bound stays inside.
struct Search {
    /// The candidate of the next round (`None`: none yet).
    candidate: Option<Vec<Vec<f64>>>,
    /// Whether the force error is on (once an unforced bound stays in the region).
    forced: bool,
    /// Factor the next candidate is grown by.
    growth: f64,
    /// The tightest round that closed.
    closed: Option<Round>,
    refinements: usize,
    /// Forced rounds in a row whose bound left the region.
    outside: usize,
    /// Forced rounds that did not close, inside the region.
    stalled: usize,
    /// How the first of the current run of outside rounds left the region.
    left_region: Option<String>,
}

impl Search {
    fn new() -> Search {
        Search {
            candidate: None,
            forced: false,
            growth: GROWTH[0],
            closed: None,
            refinements: 0,
            outside: 0,
            stalled: 0,
            left_region: None,
        }
    }

    /// Take one round's result: `Some(Ok)` to stop (a proof is kept, or the growth is
    /// exhausted), `Some(Err(why))` to stop without one, `None` to go on.
    fn after(
        &mut self,
        r: Round,
        bv: &[f64; 6],
        theta_b: f64,
        from: f64,
    ) -> Option<Result<(), String>> {
        let inside_tube = self
            .candidate
            .as_ref()
            .is_some_and(|w| strictly_inside(&r.enclosures, w));
        let inside_box = (0..6).all(|i| r.worst[i].0 < bv[i]) && r.worst[6].0 < theta_b;
        if self.forced && inside_tube && inside_box {
            return self.closed_round(r, from);
        }
        if self.closed.is_some() {
            // a refinement that did not close: the last proof stands
            return Some(Ok(()));
        }
        if r.enclosures.iter().flatten().any(|x| !x.is_finite()) {
            return Some(Err("the bound is not finite (the force error is unbounded on the candidate tube: it leaves the region)".into()));
        }
        self.outside = if self.forced && !inside_box {
            self.outside + 1
        } else {
            0
        };
        if self.outside == 1 {
            self.left_region = Some(leaves_region(&r.worst, bv, theta_b));
        }
        if self.outside > MAX_OUTSIDE {
            // with the force error the bound keeps leaving the region: a larger candidate
            // only makes the force bound larger
            return Some(Err(format!(
                "with the force error of the box the bound leaves the region ({}); a smaller box or larger gains may close",
                self.left_region.take().unwrap_or_default()
            )));
        }
        if self.forced && inside_box {
            // a candidate that the bound exceeds: after a few rounds at one factor, grow
            // it faster (a larger candidate that the bound stays inside is as much a proof)
            self.stalled += 1;
            if self.stalled.is_multiple_of(ROUNDS_PER_GROWTH) {
                match GROWTH.iter().copied().find(|g| *g > self.growth) {
                    Some(g) => self.growth = g,
                    None => return Some(Ok(())),
                }
            }
        }
        // the forcing is switched on once the unforced bound stays in the region (before,
        // the candidate can reach outside it, where the force error is unbounded)
        self.forced |= inside_box;
        let factor = if self.forced { self.growth } else { GROWTH[0] };
        self.candidate = Some(inflate(&r.enclosures, factor));
        None
    }

    /// A round that closed: a proof. Keep it if it is tighter, and try to tighten it from
    /// above (the bound of a closed round is itself a candidate below the last one).
    fn closed_round(&mut self, r: Round, from: f64) -> Option<Result<(), String>> {
        let tighter = self
            .closed
            .as_ref()
            .is_none_or(|c| position_sup(&r, from) < 0.99 * position_sup(c, from));
        let improved = tighter && self.closed.is_some();
        if tighter {
            self.candidate = Some(inflate(&r.enclosures, REFINE));
            self.closed = Some(r);
        }
        self.refinements += 1;
        ((!improved && self.refinements > 1) || self.refinements > MAX_REFINEMENTS)
            .then_some(Ok(()))
    }
}

/// Factors a candidate tube is grown by, in turn, while the bound does not stay inside it.
const GROWTH: [f64; 7] = [1.05, 1.3, 1.6, 2.0, 2.5, 3.0, 4.0];
/// Rounds at one growth factor before the next.
const ROUNDS_PER_GROWTH: usize = 4;
/// Forced rounds in a row whose bound leaves the region before giving up.
const MAX_OUTSIDE: usize = 3;
/// Factor of a candidate taken from a closed round's bound (tightening from above).
const REFINE: f64 = 1.01;
/// Tightening rounds after the first proof.
const MAX_REFINEMENTS: usize = 6;

/// The first bound of `worst` that reaches the box, in words.
fn leaves_region(worst: &Worst, bv: &[f64; 6], theta_b: f64) -> String {
    let limit = |i: usize| if i < 6 { bv[i] } else { theta_b };
    worst
        .iter()
        .enumerate()
        .find(|(i, (b, _))| *b >= limit(*i))
        .map(|(i, (b, t))| {
            format!(
                "{} ≤ {:.4} reaches its limit {} at t = {} s, on the first round with the force",
                invariance::quantity_name(i),
                b,
                sim::output::human(limit(i)),
                sim::output::human((t * 100.0).round() / 100.0)
            )
        })
        .unwrap_or_default()
}

/// Largest `‖e_lin‖` bound of a round on `[from, T]`.
fn position_sup(r: &Round, from: f64) -> f64 {
    r.enclosures
        .iter()
        .zip(&r.energy)
        .zip(&r.steps)
        .filter(|(_, (_, t1))| *t1 > from)
        .map(|((b, v), _)| {
            (b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
                .sqrt()
                .min(v.sqrt())
        })
        .fold(0.0, f64::max)
}

/// Whether every step's enclosure is strictly inside the candidate's.
fn strictly_inside(enclosures: &[Vec<f64>], candidate: &[Vec<f64>]) -> bool {
    enclosures.len() == candidate.len()
        && enclosures
            .iter()
            .zip(candidate)
            .all(|(b, w)| b.iter().zip(w).all(|(b, w)| b < w))
}

/// What this scenario configures besides a design mismatch that the tube does not model.
fn other_deviations(s: &Scenario) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(n) = s.sensor_noise() {
        out.push(format!(
            "sensor noise ({} Hz, held): not bounded by this argument",
            sim::output::human(n.rate)
        ));
    }
    if let Some(a) = &s.model().layout().actuators {
        out.push(format!(
            "thrust allocation onto {} actuators with limits: saturation is not excluded by this argument",
            a.count
        ));
    }
    out
}

fn empty_tube(s: &Scenario, pbox: &ParameterBox) -> RobustTube {
    RobustTube {
        status: String::new(),
        parameter_box: pbox.clone(),
        disturbance: DisturbanceBound {
            mismatch_force: None,
            force_norm: None,
            lambda: None,
            mu: None,
            steady_radius: None,
            not_included: Vec::new(),
        },
        position_error_bound: None,
        attitude_error_bound: None,
        from_time: s.settle_time(),
        horizon: s.duration(),
        velocity_box: [0.0; 6],
        theta_box: 0.0,
        state_bounds: Vec::new(),
        rounds: 0,
        steps: 0,
        covers_this_run: false,
        argument: String::new(),
        assumptions: Vec::new(),
        observed: None,
        wall_seconds: 0.0,
    }
}

/// The fixed parts: `M⁻¹` over the box, the proved `λ` and `μ`, `|z(0)|` and `V(0)`.
fn problem<'a>(
    s: &'a Scenario,
    set: Setting<'a>,
    pbox: &ParameterBox,
    factor: f64,
) -> Result<Result<Problem<'a>, String>, VerifyError> {
    let plant = pbox.plant();
    let m = set
        .model
        .eval_kernel_interval(KernelId::Inertia, &[("params", &plant)])?;
    let Some(m_inv) = invariance::interval_inverse(&m, 6) else {
        return Ok(Err(
            "M could not be inverted over the parameter box (an interval inverse was not enclosed)"
                .into(),
        ));
    };
    let (lambda, mu) = match contraction_margin(&set, &plant, &m)? {
        Ok(x) => x,
        Err(why) => return Ok(Err(why)),
    };
    let traj = TrajectoryEnclosure::from_spec(s.trajectory(), s.source())?;
    // the metric only sets the start's distance, recomputed here for every plant
    let st = invariance::start(s, &set, &traj, &DMatrix::identity(12, 12), &[])?;
    let e0: Vec<f64> = st.error.iter().map(|e| up(e.abs())).collect();
    let v0 = up((0..6).map(|i| e0[i] * e0[i]).sum::<f64>()
        + (0..6)
            .flat_map(|i| (0..6).map(move |j| (i, j)))
            .map(|(i, j)| e0[6 + i] * m[i * 6 + j].magnitude() * e0[6 + j])
            .sum::<f64>());
    let mut g_inv = vec![Interval::point(0.0); 144];
    for i in 0..6 {
        g_inv[i * 12 + i] = Interval::point(1.0);
        for j in 0..6 {
            g_inv[(6 + i) * 12 + 6 + j] = m_inv[i * 6 + j];
        }
    }
    // resolve the fastest mode of the region at the start, then grow to H_MAX
    let h0 = match invariance::comparison_on_box(&set, &g_inv, &plant, &set.vm, set.theta_max)? {
        Ok(c) => (0.02 / c.diag.iter().map(|a| a.abs()).fold(1e-9, f64::max)).min(H_MAX),
        Err(why) => return Ok(Err(why)),
    };
    Ok(Ok(Problem {
        set,
        traj,
        mismatch: pbox.mismatch(),
        plant,
        m_inv,
        g_inv,
        lambda,
        mu,
        w0: e0,
        v0,
        h0,
        factor,
    }))
}

/// `(λ, μ)` with `−sym J1 − λ G_Θ − μ·diag(0, I) ⪰ 0` on the region for every plant of the
/// box, `λ` the largest of `λ_min(K_p)·{1, ½, ¼}` that leaves the best `λ·μ`.
fn contraction_margin(
    set: &Setting<'_>,
    plant: &[Interval],
    m: &[Interval],
) -> Result<Result<(f64, f64), String>, VerifyError> {
    let kp_min = set.gains.kp.iter().copied().fold(f64::INFINITY, f64::min);
    let mut syms = Vec::with_capacity(64);
    for mask in 0..64u32 {
        let nu: Vec<Interval> = (0..6)
            .map(|i| Interval::point(if mask >> i & 1 == 1 { set.vm[i] } else { 0.0 }))
            .collect();
        let pts = |x: &[f64]| x.iter().map(|&v| Interval::point(v)).collect::<Vec<_>>();
        let sym = set.model.eval_kernel_interval(
            KernelId::VirtualJacobianIdealSym,
            &[
                ("nu", &nu),
                ("kp", &pts(&set.gains.kp)),
                ("kd", &pts(&set.gains.kd)),
                ("params", plant),
            ],
        )?;
        if let Some(why) = block_structure(&sym) {
            return Ok(Err(why));
        }
        syms.push(sym);
    }
    let mut best: Option<(f64, f64)> = None;
    for lambda in [kp_min, 0.5 * kp_min, 0.25 * kp_min] {
        // the position block −sym = K_p: K_p − λI ⪰ 0 for these λ, exactly
        let mu = syms
            .iter()
            .map(|sym| velocity_margin(sym, m, lambda))
            .fold(f64::INFINITY, f64::min);
        if mu > 0.0 && best.is_none_or(|(l, m)| lambda * mu > l * m) {
            best = Some((lambda, mu));
        }
    }
    Ok(best.ok_or_else(|| {
        "the velocity block −sym J1_vv − λM is not proved positive definite over the box at any λ tried (the box's damping or inertia is too far from the design)".to_string()
    }))
}

/// Why `sym J1` (12×12 intervals) is not `diag(−K_p, ·)` with exactly zero off-blocks.
fn block_structure(sym: &[Interval]) -> Option<String> {
    let zero = Interval::point(0.0);
    for i in 0..12 {
        for j in 0..12 {
            let pos_off = i < 6 && j < 6 && i != j;
            let off_block = (i < 6) != (j < 6);
            if (pos_off || off_block) && sym[i * 12 + j] != zero {
                return Some(format!(
                    "the tube needs sym J1 = diag(−K_p, ·) with zero off-blocks, and entry ({i}, {j}) is {:?}",
                    [sym[i * 12 + j].lo, sym[i * 12 + j].hi]
                ));
            }
        }
    }
    None
}

/// A proved lower bound on `λ_min(−sym J1_vv − λ M)` for every matrix of the enclosure
/// (`−∞` when none): the verified bound at the midpoint minus the Frobenius norm of the
/// radius.
fn velocity_margin(sym: &[Interval], m: &[Interval], lambda: f64) -> f64 {
    let l = Interval::point(lambda);
    let x: Vec<Interval> = (0..36)
        .map(|k| {
            let (i, j) = (k / 6, k % 6);
            Interval::point(0.0) - sym[(6 + i) * 12 + 6 + j] - l * m[k]
        })
        .collect();
    if x.iter().any(|v| !v.is_bounded()) {
        return f64::NEG_INFINITY;
    }
    let mid = DMatrix::from_fn(6, 6, |i, j| 0.5 * x[i * 6 + j].lo + 0.5 * x[i * 6 + j].hi);
    let radius = up((0..36)
        .map(|k| {
            let c = mid[(k / 6, k % 6)];
            let r = up((x[k].hi - c).max(c - x[k].lo));
            r * r
        })
        .sum::<f64>()
        .sqrt());
    match crate::verified::lambda_min_lower_bound(&mid) {
        Some(lb) => (lb - radius).next_down(),
        None => f64::NEG_INFINITY,
    }
}

/// What the step being integrated hands from the forcing to the caps.
struct Pass {
    /// `V` at the start of the step.
    v: f64,
    /// `‖f‖₂²` on the step.
    norm2: f64,
    force: [f64; 6],
    force_norm: f64,
    energy: Vec<f64>,
    failed: Option<VerifyError>,
}

/// One pass over the run. On each step, from the candidate tube (none on the first round):
/// the comparison matrix over the step's states, and when `forced`, the force error on
/// them; the energy bound `V̇ ≤ −2λV + ‖f‖²/(2μ)` as caps; and the comparison system with
/// `|M⁻¹f|` as forcing. Unforced rounds only seed the candidate (nothing is claimed from
/// them).
fn tube_round(
    p: &Problem<'_>,
    region_system: &Comparison,
    candidate: Option<&[Vec<f64>]>,
    forced: bool,
    horizon: f64,
) -> Result<Round, VerifyError> {
    let m_inv_diag: [f64; 6] = std::array::from_fn(|i| p.m_inv[i * 7].hi.max(0.0));
    let pass = RefCell::new(Pass {
        v: p.v0,
        norm2: 0.0,
        force: [0.0; 6],
        force_norm: 0.0,
        energy: Vec::new(),
        failed: None,
    });
    let (mut enclosures, mut steps, mut worst) = (Vec::new(), Vec::new(), [(0.0f64, 0.0f64); 7]);
    let scale = |x: f64| if p.factor == 1.0 { x } else { x * p.factor };
    let caps_of = |v: f64| -> Vec<f64> {
        let root = up(v.sqrt());
        (0..6)
            .map(|_| root)
            .chain(m_inv_diag.iter().map(|m| up((v * m).sqrt())))
            .collect()
    };
    region_system.integrate_forced(
        &p.w0,
        horizon,
        |k| (p.h0 * 1.05f64.powi(k as i32)).min(H_MAX),
        |k, t0, t1| {
            let mut st = pass.borrow_mut();
            let (mut system, mut forcing) = (None, None);
            st.norm2 = 0.0;
            if let Some(ws) = candidate {
                let model = match ws.get(k) {
                    // cannot happen on the same grid; unbounded, so nothing is claimed
                    None => Ok((None, Some(vec![Interval::ENTIRE; 6]))),
                    Some(w) => step_model(p, w, t0, t1, forced),
                };
                match model {
                    Ok((sys, f)) => {
                        system = sys;
                        if let Some(f) = f {
                            let mags: Vec<f64> = f.iter().map(|x| magnitude(*x)).collect();
                            st.norm2 = up(mags.iter().map(|x| x * x).sum::<f64>());
                            for i in 0..6 {
                                st.force[i] = st.force[i].max(mags[i]);
                            }
                            st.force_norm = st.force_norm.max(up(st.norm2.sqrt()));
                            let mut g = vec![0.0; 12];
                            for i in 0..6 {
                                let a = (0..6).fold(Interval::point(0.0), |acc, j| {
                                    acc + p.m_inv[i * 6 + j] * f[j]
                                });
                                g[6 + i] = scale(magnitude(a));
                            }
                            forcing = Some(g);
                        }
                    }
                    Err(e) => {
                        st.failed.get_or_insert(e);
                        st.norm2 = f64::INFINITY;
                        forcing = Some(vec![f64::INFINITY; 12]);
                    }
                }
            }
            let g = if st.norm2 > 0.0 {
                scale(up(st.norm2 / (2.0 * p.mu).next_down()))
            } else {
                0.0
            };
            // V(t) = V∞ + (V₀ − V∞)e^{−2λτ}: the decay at the shortest and the forced part
            // at the longest step the rounding of t1 − t0 allows
            let h = t1 - t0;
            let decay = super::comparison::propagators(-2.0 * p.lambda, h.next_down().max(0.0)).0;
            let phi = super::comparison::propagators(-2.0 * p.lambda, h.next_up()).1;
            let next = up(st.v * decay + g * phi);
            let sup = st.v.max(next);
            st.v = next;
            st.energy.push(sup);
            StepBounds {
                system,
                forcing,
                cap_over: caps_of(sup),
                cap_end: caps_of(next),
            }
        },
        |step: &Step| {
            let bounds = invariance::enclosure_state_bounds(&p.set, &p.traj, step);
            invariance::fold_worst(&mut worst, &bounds, step.t0);
            enclosures.push(step.enclosure.clone());
            steps.push((step.t0, step.t1));
        },
    );
    let st = pass.into_inner();
    if let Some(e) = st.failed {
        return Err(e);
    }
    Ok(Round {
        enclosures,
        energy: st.energy,
        steps,
        worst,
        force: st.force,
        force_norm: st.force_norm,
    })
}

/// `|x|` of an interval, `∞` for a NaN end.
fn magnitude(x: Interval) -> f64 {
    let m = x.magnitude();
    if m.is_nan() { f64::INFINITY } else { m }
}

/// On the step `[t0, t1]`, for every plant of the box and every state with `|e_i| ≤ w_i`,
/// `|s_i| ≤ w_{6+i}` inside the region: the comparison matrix (`None`: not bounded there,
/// the region's is used) and, when `forced`, the force error `Φ(Θ_d − Θ)` (6 intervals).
fn step_model(
    p: &Problem<'_>,
    w: &[f64],
    t0: f64,
    t1: f64,
    forced: bool,
) -> Result<(Option<Comparison>, Option<Vec<Interval>>), VerifyError> {
    let model = p.set.model;
    let tr = p.traj.over(t0, t1);
    let kp: Vec<Interval> = p.set.gains.kp.iter().map(|&x| Interval::point(x)).collect();
    // η = η_d + e with |e| ≤ w; the pitch and the velocity also inside the region (the
    // bootstrap keeps them there)
    let mut eta: Vec<Interval> = (0..6).map(|i| tr[i] + Interval::symmetric(w[i])).collect();
    eta[4] = intersect(eta[4], Interval::symmetric(p.set.theta_max));
    let v_r = model.eval_kernel_interval(
        KernelId::ReferenceVelocity,
        &[("eta", &eta), ("traj", &tr), ("kp", &kp)],
    )?;
    let nu: Vec<Interval> = (0..6)
        .map(|i| {
            intersect(
                v_r[i] + Interval::symmetric(w[6 + i]),
                Interval::symmetric(p.set.vm[i]),
            )
        })
        .collect();
    let system = invariance::comparison_of(&p.set, &p.g_inv, &p.plant, &eta[3..6], &nu)?.ok();
    if !forced {
        return Ok((system, None));
    }
    let a_r = model.eval_kernel_interval(
        KernelId::ReferenceAcceleration,
        &[("eta", &eta), ("nu", &nu), ("traj", &tr), ("kp", &kp)],
    )?;
    let phi = model.eval_kernel_interval(
        KernelId::ControllerRegressor,
        &[
            ("eta2", &eta[3..6]),
            ("nu", &nu),
            ("nu_r", &v_r),
            ("a_r", &a_r),
        ],
    )?;
    let nt = p.mismatch.len();
    let f = (0..6)
        .map(|i| {
            (0..nt).fold(Interval::point(0.0), |acc, j| {
                acc + phi[i * nt + j] * p.mismatch[j]
            })
        })
        .collect();
    Ok((system, Some(f)))
}

/// The intersection of two intervals that are known to overlap (the second is a box the
/// state is proved to stay in); the first when they do not.
fn intersect(a: Interval, b: Interval) -> Interval {
    let (lo, hi) = (a.lo.max(b.lo), a.hi.min(b.hi));
    if lo <= hi { Interval::new(lo, hi) } else { a }
}

/// The next candidate: each step's enclosure grown by `factor` and by a thousandth of its
/// component's largest value (so a component that is all forcing can be self-bounding).
fn inflate(enclosures: &[Vec<f64>], factor: f64) -> Vec<Vec<f64>> {
    let n = enclosures.first().map_or(0, Vec::len);
    let largest: Vec<f64> = (0..n)
        .map(|i| enclosures.iter().map(|b| b[i]).fold(1e-12, f64::max))
        .collect();
    enclosures
        .iter()
        .map(|b| (0..n).map(|i| factor * b[i] + 1e-3 * largest[i]).collect())
        .collect()
}

/// Fill the tube from the round that closed.
fn conclude(tube: &mut RobustTube, p: &Problem<'_>, r: &Round) {
    let from = tube.from_time;
    let (mut pos, mut att) = (0.0f64, 0.0f64);
    for ((b, v), &(_, t1)) in r.enclosures.iter().zip(&r.energy).zip(&r.steps) {
        if t1 > from {
            // ‖e_lin‖ and ‖e_ang‖ are at most √V, and at most the norm of their enclosures
            let root = up(v.sqrt());
            let norm = |r: std::ops::Range<usize>| up(r.map(|i| b[i] * b[i]).sum::<f64>().sqrt());
            pos = pos.max(norm(0..3).min(root));
            att = att.max(norm(3..6).min(root));
        }
    }
    tube.position_error_bound = Some(pos);
    tube.attitude_error_bound = Some(att);
    tube.steps = r.enclosures.len();
    let d = &mut tube.disturbance;
    d.mismatch_force = Some(r.force);
    d.force_norm = Some(r.force_norm);
    d.steady_radius = Some(up(
        r.force_norm / (2.0 * (p.lambda * p.mu).sqrt()).next_down()
    ));
    let limit = |i: usize| if i < 6 { p.set.vm[i] } else { p.set.theta_max };
    tube.state_bounds = r
        .worst
        .iter()
        .enumerate()
        .map(|(i, &(b, t))| invariance::InvarianceBound {
            quantity: invariance::quantity_name(i),
            bound: b,
            limit: limit(i),
            margin: limit(i) - b,
            at_time: t,
        })
        .collect();
    tube.status = "proved".into();
    tube.argument = format!(
        "V = zᵀG_Θz with −sym J1 − λG_Θ − μ·diag(0, I) ⪰ 0 proved for every plant of the box at the 64 vertices of the region's |v| box (λ = {}, μ = {}; interval kernels, verified eigenvalue bound minus the enclosure radius), so V̇ ≤ −2λV + ‖f‖²/(2μ) with the force error f = Φ(Θ_d − Θ); under it, the comparison system of G_Θ·ż = J1(x, Θ)·z + (0, f) with J1 and M enclosed over the box and the state box |v_i| ≤ {:?}, |θ| ≤ {:.4}, forced by |M⁻¹f| and capped by √V; f enclosed by the generated interval kernels on each of {} steps (≤ {} s, rounded upwards) over a candidate tube that the bound stays strictly inside ({} candidates tried), and the state bounds strictly inside the box, which lies inside the region",
        sim::output::human(p.lambda),
        sim::output::human(p.mu),
        tube.velocity_box.map(|b| (b * 1e4).ceil() / 1e4),
        tube.theta_box,
        tube.steps,
        H_MAX,
        tube.rounds
    );
    tube.assumptions = vec![
        p.set.rotation_check.clone(),
        "the plant is one fixed Θ of the box for the whole run (not a time-varying one)".into(),
        "the controller measures the state exactly and continuously and its force reaches the plant unchanged".into(),
    ];
}

/// A proved robust tube read back from a `certificate.json`: what a sweep's samples are
/// checked against (`auv sweep merge DIR --tube CERT`).
#[derive(Clone, Debug, PartialEq)]
pub struct TubeClaim {
    /// The certificate file.
    pub file: String,
    /// The box: `(name, lo, hi)` per parameter.
    pub parameters: Vec<(String, f64, f64)>,
    /// The proved `|p − p_d|` bound on `[from_time, horizon]`.
    pub position_error_bound: f64,
    /// Start of its window.
    pub from_time: f64,
    /// The box in words.
    pub description: String,
}

/// A sweep's samples against a [`TubeClaim`].
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAgainstTube {
    /// The claim.
    pub claim: TubeClaim,
    /// Samples that reached the end.
    pub finished: usize,
    /// Of those, the ones whose plant lies in the box (and that vary nothing else).
    pub in_box: usize,
    /// Largest position error on the window among them: `(sample, error)`.
    pub worst: Option<(i64, f64)>,
    /// Samples in the box above the bound (each an inconsistency).
    pub exceeded: Vec<(i64, f64)>,
    /// Why no sample is covered, when none is (the plan varies what the box does not).
    pub uncovered: Option<String>,
}

impl TubeClaim {
    /// Read the `robust_tube` of a `certificate.json` (`file` names it in errors); refused
    /// unless it is proved.
    pub fn from_certificate(text: &str, file: &str) -> Result<TubeClaim, VerifyError> {
        let bad = |what: &str| VerifyError::Unsupported(format!("{file}: {what}"));
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(&format!("not JSON: {e}")))?;
        let t = v
            .get("robust_tube")
            .ok_or_else(|| bad("no `robust_tube` (certify with --mismatch or --plan)"))?;
        if t["status"] != "proved" {
            return Err(bad(&format!("its robust tube is {}", t["status"])));
        }
        let num = |x: &serde_json::Value, field: &str| {
            x[field]
                .as_f64()
                .ok_or_else(|| bad(&format!("`robust_tube.{field}` is not a number")))
        };
        let parameters = t["box"]["parameters"]
            .as_array()
            .ok_or_else(|| bad("`robust_tube.box.parameters` is missing"))?
            .iter()
            .map(|p| {
                let name = p["name"].as_str().unwrap_or_default().to_string();
                Ok((name, num(p, "lo")?, num(p, "hi")?))
            })
            .collect::<Result<_, VerifyError>>()?;
        Ok(TubeClaim {
            file: file.to_string(),
            parameters,
            position_error_bound: num(t, "position_error_bound")?,
            from_time: num(t, "from_time")?,
            description: t["box"]["description"].as_str().unwrap_or_default().into(),
        })
    }

    /// Check a merged sweep: a sample is covered when every drawn plant parameter and
    /// current component lies in the box and the plan varies nothing else (initial states,
    /// limits, gains); each covered sample's largest position error on the window must
    /// stay within the bound.
    pub fn check_sweep(
        &self,
        plan: &sim::sweep::Plan,
        table: &sim::sweep::Table,
    ) -> SweepAgainstTube {
        let mut out = SweepAgainstTube {
            claim: self.clone(),
            finished: 0,
            in_box: 0,
            worst: None,
            exceeded: Vec::new(),
            uncovered: None,
        };
        let other: Vec<&str> = plan
            .varied
            .iter()
            .filter(|v| v.plant_parameter().is_none() && v.disturbance_component().is_none())
            .map(|v| v.column.as_str())
            .collect();
        if !other.is_empty() || !plan.grid.is_empty() {
            out.uncovered = Some(format!(
                "the plan varies {}{}, which the tube (for the base's initial state and gains) does not cover",
                other.join(", "),
                if plan.grid.is_empty() {
                    ""
                } else {
                    " and a gain grid"
                }
            ));
        }
        if (plan.base().settle_time() - self.from_time).abs() > 1e-12 {
            out.uncovered = Some(format!(
                "the sweep judges errors from t = {} s, the tube from t = {} s",
                plan.base().settle_time(),
                self.from_time
            ));
        }
        let samples = table.i64s("sample").unwrap_or_default();
        let errors = table.f64s("max_position_error").unwrap_or_default();
        for (row, (&sample, error)) in samples.iter().zip(errors).enumerate() {
            let (Some(sample), Some(error)) = (sample, *error) else {
                continue;
            };
            out.finished += 1;
            if out.uncovered.is_some() || !self.row_in_box(plan, table, row) {
                continue;
            }
            out.in_box += 1;
            if out.worst.is_none_or(|(_, w)| error > w) {
                out.worst = Some((sample, error));
            }
            if error > self.position_error_bound {
                out.exceeded.push((sample, error));
            }
        }
        out
    }

    fn row_in_box(&self, plan: &sim::sweep::Plan, table: &sim::sweep::Table, row: usize) -> bool {
        plan.varied.iter().all(|v| {
            let name = match (v.plant_parameter(), v.disturbance_component()) {
                (Some(n), _) => n.to_string(),
                (None, Some(i)) => format!("tc{}", i + 1),
                (None, None) => return false,
            };
            let value = table
                .f64s(&v.column)
                .and_then(|c| c.get(row).copied().flatten());
            let range = self.parameters.iter().find(|(n, _, _)| *n == name);
            matches!((value, range), (Some(x), Some((_, lo, hi))) if *lo <= x && x <= *hi)
        })
    }
}

impl SweepAgainstTube {
    /// The `## Against the robust tube` section of `sweep.md`.
    pub fn markdown(&self) -> String {
        let c = &self.claim;
        let mut m = format!(
            "\n## Against the robust tube\n\n`{}` proves |p − p_d| ≤ {} m from t = {} s for every plant of its box ({}).\n\n",
            c.file,
            sim::output::human(c.position_error_bound),
            sim::output::human(c.from_time),
            c.description
        );
        if let Some(why) = &self.uncovered {
            m.push_str(&format!("No sample is covered: {why}.\n"));
            return m;
        }
        m.push_str(&format!(
            "{} of the {} samples that reached the end lie in the box.",
            self.in_box, self.finished
        ));
        if let Some((k, w)) = self.worst {
            m.push_str(&format!(
                " Their largest position error on the window is {} m (sample {k}): the proved bound is {:.2}× it.",
                sim::output::human(w),
                c.position_error_bound / w.max(f64::MIN_POSITIVE)
            ));
        }
        if self.exceeded.is_empty() {
            m.push_str(" None exceeds the bound.\n");
        } else {
            m.push_str(&format!(
                "\n\n**Inconsistent:** {} sample(s) in the box exceed the proved bound: {}.\n",
                self.exceeded.len(),
                self.exceeded
                    .iter()
                    .map(|(k, e)| format!("sample {k} ({} m)", sim::output::human(*e)))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        m
    }
}
