//! The proof of a robust tube: the contraction margin over the box, one pass of the
//! energy bound and the forced comparison system, and the search for a candidate tube
//! that the bound stays strictly inside.

use std::cell::RefCell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicUsize, Ordering};

use kernel_api::{Interval, KernelId};
use nalgebra::DMatrix;
use sim::Scenario;
use sim::closed_loop::TrajectoryEnclosure;

use super::super::comparison::{Comparison, Step, StepBounds, up};
use super::super::invariance::{self, Setting, Worst};
use super::saturation::AllocationBound;
use super::{
    NOISE_PROBABILITY, NoiseBound, ParameterBox, RobustTube, empty_tube, other_deviations,
};
use crate::VerifyError;

/// Step of the tube's integration [s].
const H_MAX: f64 = 0.02;
/// Candidate tubes tried before giving up.
const MAX_ROUNDS: usize = 40;

/// Everything one round needs that does not change between rounds.
pub(super) struct Problem<'a> {
    pub(super) set: Setting<'a>,
    pub(super) traj: TrajectoryEnclosure,
    /// The plant's Θ over the box.
    pub(super) plant: Vec<Interval>,
    /// `Θ_d − Θ` over the box.
    mismatch: Vec<Interval>,
    /// `M⁻¹` over the parameter box (6×6, row-major).
    pub(super) m_inv: Vec<Interval>,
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
    /// The controller's period (zero-order hold), `None`: continuous.
    hold: Option<f64>,
    /// The bound on the measurement noise the controller runs on (`None`: none).
    noise: Option<NoiseBound>,
    /// The thrust allocation with its limits (`None`: τ is applied directly).
    allocation: Option<AllocationBound>,
    /// `K_p`, `K_D` and the design's `Θ_d` as point intervals (built once, not per step).
    pub(super) kp: Vec<Interval>,
    pub(super) kd: Vec<Interval>,
    pub(super) design: Vec<Interval>,
}

/// The states a candidate tube allows over a time interval.
pub(super) struct StateBox {
    /// `η = η_d + e`, the pitch also inside the region.
    pub(super) eta: Vec<Interval>,
    /// `v_r` on them.
    pub(super) v_r: Vec<Interval>,
    /// `v = v_r + s`, also inside the region.
    pub(super) nu: Vec<Interval>,
    /// `[η_d, η̇_d, η̈_d]` over the interval.
    pub(super) traj: Vec<Interval>,
}

impl Problem<'_> {
    /// The states with `|e_i| ≤ w_i`, `|s_i| ≤ w_{6+i}` over `[t0, t1]`, inside the region
    /// (the bootstrap keeps them there).
    pub(super) fn state_box(&self, w: &[f64], t0: f64, t1: f64) -> Result<StateBox, VerifyError> {
        let traj = self.traj.over(t0, t1);
        let mut eta: Vec<Interval> = (0..6)
            .map(|i| traj[i] + Interval::symmetric(w[i]))
            .collect();
        eta[4] = intersect(eta[4], Interval::symmetric(self.set.theta_max));
        let v_r = self.set.model.eval_kernel_interval(
            KernelId::ReferenceVelocity,
            &[("eta", &eta), ("traj", &traj), ("kp", &self.kp)],
        )?;
        let nu = (0..6)
            .map(|i| {
                intersect(
                    v_r[i] + Interval::symmetric(w[6 + i]),
                    Interval::symmetric(self.set.vm[i]),
                )
            })
            .collect();
        Ok(StateBox { eta, v_r, nu, traj })
    }

    /// A kernel of the ideal law (inputs `eta, nu, traj, kp, kd, params`) in interval
    /// arithmetic, at the given states, with the scenario's gains and the design's Θ.
    pub(super) fn control_kernel(
        &self,
        id: KernelId,
        eta: &[Interval],
        nu: &[Interval],
        traj: &[Interval],
    ) -> Result<Vec<Interval>, VerifyError> {
        Ok(self.set.model.eval_kernel_interval(
            id,
            &[
                ("eta", eta),
                ("nu", nu),
                ("traj", traj),
                ("kp", &self.kp),
                ("kd", &self.kd),
                ("params", &self.design),
            ],
        )?)
    }

    /// On `b`'s states, `v̇_r` and the force the controller gets wrong, `Φ(Θ_d − Θ)`.
    pub(super) fn mismatch_force(
        &self,
        b: &StateBox,
    ) -> Result<(Vec<Interval>, Vec<Interval>), VerifyError> {
        let model = self.set.model;
        let a_r = model.eval_kernel_interval(
            KernelId::ReferenceAcceleration,
            &[
                ("eta", &b.eta),
                ("nu", &b.nu),
                ("traj", &b.traj),
                ("kp", &self.kp),
            ],
        )?;
        let phi = model.eval_kernel_interval(
            KernelId::ControllerRegressor,
            &[
                ("eta2", &b.eta[3..6]),
                ("nu", &b.nu),
                ("nu_r", &b.v_r),
                ("a_r", &a_r),
            ],
        )?;
        let nt = self.mismatch.len();
        let f = (0..6)
            .map(|i| {
                (0..nt).fold(Interval::point(0.0), |acc, j| {
                    acc + phi[i * nt + j] * self.mismatch[j]
                })
            })
            .collect();
        Ok((a_r, f))
    }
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
    /// `sup |f_i|` per axis over the whole run (the mismatch's part).
    force: [f64; 6],
    /// `sup |τ(t_k) − τ(t)|` per axis over the whole run (the hold's part).
    hold: [f64; 6],
    /// `sup |τ(x + n) − τ(x)|` per axis over the whole run (the sensor noise's part).
    noise: [f64; 6],
    /// `sup |T·sat(T⁺τ) − τ|` per axis over the whole run (the allocation's part), and
    /// whether every command stayed within its limits on every step.
    saturation: [f64; 6],
    within_limits: bool,
    /// The first step where the hold was too slow for the loop: `(t0, q)`.
    too_slow: Option<(f64, f64)>,
    /// `sup ‖f‖₂` over the whole run.
    force_norm: f64,
}

/// Prove the robust tube of the ideal controller of `s` for the plants of `pbox`, on the
/// region `set.vm`, `set.theta_max`. `set` carries the model, gains and row bounds (its
/// `params` are the design's).
pub(super) fn prove(
    s: &Scenario,
    set: Setting<'_>,
    pbox: &ParameterBox,
    factor: f64,
    hold: Option<f64>,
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
    let p = match problem(s, set, pbox, factor, hold)? {
        Ok(p) => p,
        Err(why) => {
            tube.status = format!("not proved: {why}");
            return Ok(tube);
        }
    };
    if let Some(Err(why)) = p.noise.as_ref().map(|n| n.covers_run_of(s)) {
        tube.covers_this_run = false;
        tube.disturbance.not_included.push(why);
    }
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
    let mut last_grid: Option<Vec<(f64, f64)>> = None;
    let stop = loop {
        tube.rounds += 1;
        if tube.rounds > MAX_ROUNDS {
            break None;
        }
        let r = tube_round(
            &p,
            &region_system,
            search.candidate.as_deref(),
            last_grid.as_deref(),
            search.forced,
            s.duration(),
        )?;
        last_grid = Some(r.steps.clone());
        if let Some(stop) = search.after(r, &bv, theta_b, tube.from_time) {
            break Some(stop);
        }
    };
    tube.rounds = tube.rounds.min(MAX_ROUNDS);
    match (search.closed.take(), stop) {
        (Some(r), _) => conclude(&mut tube, &p, &r),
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
    /// Unforced rounds: the smallest `max_i bound_i / limit_i` so far, and the rounds since
    /// it last fell by 1 %.
    unforced_best: (f64, usize),
    /// Forced rounds: the last bound's largest component, and the rounds in a row it grew
    /// by the factor `DIVERGING`.
    last_sup: f64,
    growing: usize,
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
            unforced_best: (f64::INFINITY, 0),
            last_sup: f64::INFINITY,
            growing: 0,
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
        if let (Some((t, q)), true) = (
            r.too_slow,
            r.enclosures.iter().flatten().any(|x| !x.is_finite()),
        ) {
            return Some(Err(format!(
                "the zero-order hold is too slow for the loop: from t = {} s on the candidate tube, ρ(h·|(∂τ_ff/∂v − K_D)M⁻¹|) < 1 is not proved (its Collatz–Wielandt bound is {q:.3}); a shorter period, or a smaller K_D relative to M, may close",
                sim::output::human((t * 100.0).round() / 100.0),
            )));
        }
        if r.enclosures.iter().flatten().any(|x| !x.is_finite()) {
            return Some(Err("the bound is not finite (the force error is unbounded on the candidate tube: it leaves the region)".into()));
        }
        if self.forced {
            // a bound that grows by a quarter every round is the force growing with the
            // tube faster than the loop contracts it: larger candidates only feed it
            let sup = r.enclosures.iter().flatten().copied().fold(0.0, f64::max);
            self.growing = if sup >= DIVERGING * self.last_sup {
                self.growing + 1
            } else {
                0
            };
            self.last_sup = sup;
            if self.growing >= DIVERGING_ROUNDS {
                return Some(Err(format!(
                    "the bound grows by ≥ {} % a round for {DIVERGING_ROUNDS} rounds in a row (to {}): the force error grows with the tube faster than the loop contracts it",
                    ((DIVERGING - 1.0) * 100.0).round(),
                    sim::output::human(sup)
                )));
            }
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
                "with the force error of the box the bound leaves the region ({}, on the first round with the force); a smaller box or larger gains may close",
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
        if !self.forced && !inside_box {
            // the unforced bound does not shrink into the region any more: it never will
            let limit = |i: usize| if i < 6 { bv[i] } else { theta_b };
            let ratio = (0..7).map(|i| r.worst[i].0 / limit(i)).fold(0.0, f64::max);
            let (best, since) = self.unforced_best;
            self.unforced_best = if ratio < 0.99 * best {
                (ratio, 0)
            } else {
                (best, since + 1)
            };
            if self.unforced_best.1 >= UNFORCED_PATIENCE {
                return Some(Err(format!(
                    "even without the force error the bound does not stay in the region: it stays at {:.2}× its limit ({}); the coverage argument does not close for this box of plants",
                    self.unforced_best.0,
                    leaves_region(&r.worst, bv, theta_b)
                )));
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
            .is_none_or(|c| error_sups(&r, from).0 < 0.99 * error_sups(c, from).0);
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
/// A forced round's bound that exceeds the last one's by this factor is growing …
const DIVERGING: f64 = 1.25;
/// … and this many such rounds in a row end the search.
const DIVERGING_ROUNDS: usize = 4;
/// Unforced rounds without progress into the region before giving up.
const UNFORCED_PATIENCE: usize = 4;
/// Rounds at one growth factor before the next.
const ROUNDS_PER_GROWTH: usize = 4;
/// Forced rounds in a row whose bound leaves the region before giving up.
const MAX_OUTSIDE: usize = 3;
/// Factor of a candidate taken from a closed round's bound (tightening from above).
const REFINE: f64 = 1.01;
/// Tightening rounds after the first proof.
const MAX_REFINEMENTS: usize = 6;

/// The bound of `worst` farthest beyond the box (relative to its limit), in words.
fn leaves_region(worst: &Worst, bv: &[f64; 6], theta_b: f64) -> String {
    let limit = |i: usize| if i < 6 { bv[i] } else { theta_b };
    worst
        .iter()
        .enumerate()
        .filter(|(i, (b, _))| *b >= limit(*i))
        .max_by(|(i, (a, _)), (j, (b, _))| (a / limit(*i)).total_cmp(&(b / limit(*j))))
        .map(|(i, (b, t))| {
            format!(
                "{} ≤ {:.4} reaches its limit {} at t = {} s",
                invariance::quantity_name(i),
                b,
                sim::output::human(limit(i)),
                sim::output::human((t * 100.0).round() / 100.0)
            )
        })
        .unwrap_or_default()
}

/// A round's proved `(‖e_lin‖, ‖e_ang‖)` bounds on `[from, T]`: on each step the smaller of
/// `√V` and the norm of the step's enclosure, rounded up.
fn error_sups(r: &Round, from: f64) -> (f64, f64) {
    let (mut pos, mut att) = (0.0f64, 0.0f64);
    for ((b, v), &(_, t1)) in r.enclosures.iter().zip(&r.energy).zip(&r.steps) {
        if t1 > from {
            let root = up(v.sqrt());
            let norm = |r: std::ops::Range<usize>| up(r.map(|i| b[i] * b[i]).sum::<f64>().sqrt());
            pos = pos.max(norm(0..3).min(root));
            att = att.max(norm(3..6).min(root));
        }
    }
    (pos, att)
}

/// Whether every step's enclosure is strictly inside the candidate's.
fn strictly_inside(enclosures: &[Vec<f64>], candidate: &[Vec<f64>]) -> bool {
    enclosures.len() == candidate.len()
        && enclosures
            .iter()
            .zip(candidate)
            .all(|(b, w)| b.iter().zip(w).all(|(b, w)| b < w))
}

/// The fixed parts: `M⁻¹` over the box, the proved `λ` and `μ`, `|z(0)|` and `V(0)`.
fn problem<'a>(
    s: &'a Scenario,
    set: Setting<'a>,
    pbox: &ParameterBox,
    factor: f64,
    hold: Option<f64>,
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
        hold,
        noise: s
            .sensor_noise()
            .map(|n| NoiseBound::gaussian(n, s.duration(), NOISE_PROBABILITY)),
        allocation: s
            .model()
            .layout()
            .actuators
            .as_ref()
            .and_then(|a| AllocationBound::new(a, s.actuator_limit_scale())),
        kp: points(&set.gains.kp),
        kd: points(&set.gains.kd),
        design: points(set.params),
        set,
    }))
}

/// `(λ, μ)` with `−sym J1 − λ G_Θ − μ·diag(0, I) ⪰ 0` on the region for every plant of the
/// box, `λ` the largest of `λ_min(K_p)·{1, ½, ¼}` that leaves the best `λ·μ`.
fn contraction_margin(
    set: &Setting<'_>,
    plant: &[Interval],
    m: &[Interval],
) -> Result<Result<(f64, f64), String>, VerifyError> {
    // the vertex argument below needs the generator's fact; without it, nothing is proved
    if let Err(why) = &set.model.layout().facts.sym_ideal_affine_in_abs_v {
        return Ok(Err(format!(
            "the vertex argument needs sym J1 affine in |v| (generator fact), and {why}"
        )));
    }
    let kp_min = set.gains.kp.iter().copied().fold(f64::INFINITY, f64::min);
    let mut syms = Vec::with_capacity(64);
    let pts = |x: &[f64]| x.iter().map(|&v| Interval::point(v)).collect::<Vec<_>>();
    for vertex in super::super::abs_velocity_vertices(&set.vm) {
        let nu = pts(&vertex);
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
        // the position block is diagonal (checked above): −sym_ii − λ ≥ 0 at every vertex,
        // on the enclosure's worst end (K_p − λI ⪰ 0 for the paper's structure, exactly)
        let position_ok = syms
            .iter()
            .all(|sym| (0..6).all(|i| sym[i * 12 + i].hi <= -lambda));
        if !position_ok {
            continue;
        }
        let mu = syms
            .iter()
            .map(|sym| velocity_margin(sym, m, lambda))
            .fold(f64::INFINITY, f64::min);
        if mu > 0.0 && best.is_none_or(|(l, m)| lambda * mu > l * m) {
            best = Some((lambda, mu));
        }
    }
    Ok(best.ok_or_else(|| {
        "−sym J1 − λG is not proved positive definite over the box at any λ tried (λ_min(K_p) and its half and quarter: the box's damping or inertia is too far from the design)".to_string()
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
    hold: [f64; 6],
    noise: [f64; 6],
    saturation: [f64; 6],
    within_limits: bool,
    force_norm: f64,
    energy: Vec<f64>,
    failed: Option<VerifyError>,
    /// `[t0, t1]` of every step so far (the hold looks back over them).
    grid: Vec<(f64, f64)>,
    /// `sup |τ(t_k) − τ(t)|` on every step so far (sampled controller).
    hold_history: Vec<[f64; 6]>,
    /// The first step where the hold was too slow for the loop: `(t0, q)`.
    too_slow: Option<(f64, f64)>,
}

impl Pass {
    /// Record one step's forces (their sups and `‖f‖₂²`) and return the comparison
    /// system's forcing `|M⁻¹f|` (scaled by the study's factor) for `f` their sum.
    fn take_forces(
        &mut self,
        f: &StepForces,
        p: &Problem<'_>,
        scale: impl Fn(f64) -> f64,
    ) -> Vec<f64> {
        let mut total = f.mismatch.clone();
        let m = &f.measured;
        for extra in [&f.hold, &m.noise, &m.saturation].into_iter().flatten() {
            for (t, e) in total.iter_mut().zip(extra) {
                *t = *t + *e;
            }
        }
        let mags: Vec<f64> = total.iter().map(|x| magnitude(*x)).collect();
        self.norm2 = up(mags.iter().map(|x| x * x).sum::<f64>());
        for i in 0..6 {
            self.force[i] = self.force[i].max(magnitude(f.mismatch[i]));
            if let Some(h) = &f.hold {
                self.hold[i] = self.hold[i].max(magnitude(h[i]));
            }
            if let Some(n) = &m.noise {
                self.noise[i] = self.noise[i].max(magnitude(n[i]));
            }
            if let Some(a) = &m.saturation {
                self.saturation[i] = self.saturation[i].max(magnitude(a[i]));
            }
        }
        self.within_limits &= m.saturation.is_none() || m.within_limits;
        if let (None, Some(q)) = (self.too_slow, f.too_slow) {
            self.too_slow = self.grid.last().map(|g| (g.0, q));
        }
        if p.hold.is_some() {
            // aligned with the steps: a step without a bound has an unbounded one
            let h: [f64; 6] = match &f.hold {
                Some(h) => std::array::from_fn(|i| magnitude(h[i])),
                None => [f64::INFINITY; 6],
            };
            self.hold_history.push(h);
        }
        self.force_norm = self.force_norm.max(up(self.norm2.sqrt()));
        let mut g = vec![0.0; 12];
        for i in 0..6 {
            let a = (0..6).fold(Interval::point(0.0), |acc, j| {
                acc + p.m_inv[i * 6 + j] * total[j]
            });
            g[6 + i] = scale(magnitude(a));
        }
        g
    }
}

/// The forces on one step: the mismatch's `Φ(Θ_d − Θ)` and the zero-order hold's error.
struct StepForces {
    mismatch: Vec<Interval>,
    hold: Option<Vec<Interval>>,
    /// The noise's and the allocation's forces.
    measured: MeasuredForces,
    /// `q ≥ 1`: the hold is too slow for the loop on this step (no bound).
    too_slow: Option<f64>,
}

impl StepForces {
    fn unbounded() -> StepForces {
        StepForces {
            mismatch: vec![Interval::ENTIRE; 6],
            hold: None,
            measured: MeasuredForces {
                noise: None,
                saturation: None,
                within_limits: false,
            },
            too_slow: None,
        }
    }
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
    last_grid: Option<&[(f64, f64)]>,
    forced: bool,
    horizon: f64,
) -> Result<Round, VerifyError> {
    let ahead = match (candidate, last_grid) {
        (Some(ws), Some(grid)) if grid.len() == ws.len() => Some(TermsAhead::new(ws, grid, forced)),
        _ => None,
    };
    let Some(ahead) = ahead else {
        return run_pass(p, region_system, candidate, forced, horizon, None);
    };
    // helpers compute the steps' terms ahead of the pass, in step order; the pass takes
    // them, or computes a step itself when it catches up (so it never waits for a helper
    // that has not started, and a busy pool only slows it down)
    rayon::scope(|sc| {
        for _ in 1..rayon::current_num_threads() {
            sc.spawn(|_| ahead.help(p));
        }
        let r = run_pass(p, region_system, candidate, forced, horizon, Some(&ahead));
        ahead.stop.store(true, Ordering::Relaxed);
        r
    })
}

/// [`tube_round`]'s pass over the steps, in order.
fn run_pass(
    p: &Problem<'_>,
    region_system: &Comparison,
    candidate: Option<&[Vec<f64>]>,
    forced: bool,
    horizon: f64,
    ahead: Option<&TermsAhead<'_>>,
) -> Result<Round, VerifyError> {
    let mut on_grid = true;
    let m_inv_diag: [f64; 6] = std::array::from_fn(|i| p.m_inv[i * 7].hi.max(0.0));
    let pass = RefCell::new(Pass {
        v: p.v0,
        norm2: 0.0,
        force: [0.0; 6],
        hold: [0.0; 6],
        noise: [0.0; 6],
        saturation: [0.0; 6],
        within_limits: true,
        force_norm: 0.0,
        grid: Vec::new(),
        hold_history: Vec::new(),
        too_slow: None,
        energy: Vec::new(),
        failed: None,
    });
    let (mut enclosures, mut worst) = (Vec::new(), [(0.0f64, 0.0f64); 7]);
    // × 1 is exact, so the proof's own factor changes nothing
    let scale = |x: f64| x * p.factor;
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
            st.grid.push((t0, t1));
            if let Some(ws) = candidate {
                let model = if k < ws.len() {
                    // the step's terms computed ahead, while the grid is the one they were
                    // computed on (it is: the steps depend on k only), else now
                    on_grid &= ahead.is_some_and(|a| a.grid.get(k) == Some(&(t0, t1)));
                    let terms = match ahead {
                        Some(a) if on_grid => a.take(p, k),
                        _ => step_terms(p, ws, &st.grid, k, forced),
                    };
                    terms.map(|t| t.finish(&st.hold_history, &st.grid, k))
                } else {
                    // cannot happen on the same grid; unbounded, so nothing is claimed
                    Ok((None, Some(StepForces::unbounded())))
                };
                match model {
                    Ok((sys, f)) => {
                        system = sys;
                        if let Some(f) = f {
                            forcing = Some(st.take_forces(&f, p, scale));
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
            let decay =
                super::super::comparison::propagators(-2.0 * p.lambda, h.next_down().max(0.0)).0;
            let phi = super::super::comparison::propagators(-2.0 * p.lambda, h.next_up()).1;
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
        },
    );
    let st = pass.into_inner();
    if let Some(e) = st.failed {
        return Err(e);
    }
    Ok(Round {
        enclosures,
        energy: st.energy,
        steps: st.grid,
        worst,
        force: st.force,
        hold: st.hold,
        noise: st.noise,
        saturation: st.saturation,
        within_limits: st.within_limits,
        too_slow: st.too_slow,
        force_norm: st.force_norm,
    })
}

/// Every step's [`StepTerms`] over the candidate tube `ws` on the last round's grid (the
/// same as this round's: the steps depend on `k` only), computed by helpers ahead of the
/// pass: each step is claimed once (`state`: free, claimed, done), by a helper or by the
/// pass itself.
struct TermsAhead<'a> {
    ws: &'a [Vec<f64>],
    grid: &'a [(f64, f64)],
    forced: bool,
    next: AtomicUsize,
    state: Vec<AtomicU8>,
    slots: Vec<Mutex<Option<Result<StepTerms, VerifyError>>>>,
    stop: AtomicBool,
}

const FREE: u8 = 0;
const CLAIMED: u8 = 1;
const DONE: u8 = 2;

impl<'a> TermsAhead<'a> {
    fn new(ws: &'a [Vec<f64>], grid: &'a [(f64, f64)], forced: bool) -> TermsAhead<'a> {
        TermsAhead {
            ws,
            grid,
            forced,
            next: AtomicUsize::new(0),
            state: (0..grid.len()).map(|_| AtomicU8::new(FREE)).collect(),
            slots: (0..grid.len()).map(|_| Mutex::new(None)).collect(),
            stop: AtomicBool::new(false),
        }
    }

    fn claim(&self, k: usize) -> bool {
        self.state[k]
            .compare_exchange(FREE, CLAIMED, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
    }

    fn compute(&self, p: &Problem<'_>, k: usize) -> Result<StepTerms, VerifyError> {
        step_terms(p, self.ws, self.grid, k, self.forced)
    }

    /// A helper: claim and compute the next free steps until the last or the pass ends.
    fn help(&self, p: &Problem<'_>) {
        loop {
            if self.stop.load(Ordering::Relaxed) || !self.compute_next(p) {
                return;
            }
        }
    }

    /// Claim the next free step and compute it into its slot; `false` when none is left.
    fn compute_next(&self, p: &Problem<'_>) -> bool {
        let k = self.next.fetch_add(1, Ordering::Relaxed);
        if k >= self.grid.len() {
            return false;
        }
        if self.claim(k) {
            let r = self.compute(p, k);
            *self.slots[k].lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
            self.state[k].store(DONE, Ordering::Release);
        }
        true
    }

    /// Step `k`'s terms for the pass: computed now if no helper has claimed it, else the
    /// helper's; while a helper computes them, the pass computes later steps.
    fn take(&self, p: &Problem<'_>, k: usize) -> Result<StepTerms, VerifyError> {
        if self.claim(k) {
            return self.compute(p, k);
        }
        while self.state[k].load(Ordering::Acquire) != DONE {
            if !self.compute_next(p) {
                std::thread::yield_now();
            }
        }
        let taken = self.slots[k]
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        taken.unwrap_or_else(|| self.compute(p, k))
    }
}

/// `|x|` of an interval, `∞` for a NaN end.
pub(super) fn magnitude(x: Interval) -> f64 {
    let m = x.magnitude();
    if m.is_nan() { f64::INFINITY } else { m }
}

/// On step `k` (`grid[k] = [t0, t1]`), for every plant of the box and every state with
/// `|e_i| ≤ w_i`, `|s_i| ≤ w_{6+i}` (`w = ws[k]`) inside the region: the comparison matrix
/// (`None`: not bounded there, the region's is used) and, when `forced`, the force error
/// `Φ(Θ_d − Θ)` and, for a sampled controller, the terms of the hold's error. What the
/// kernels give on one step: it depends on the candidate tube and the grid only, so the
/// steps' terms are computed in parallel ([`StepTerms::finish`] runs in step order).
fn step_terms(
    p: &Problem<'_>,
    ws: &[Vec<f64>],
    grid: &[(f64, f64)],
    k: usize,
    forced: bool,
) -> Result<StepTerms, VerifyError> {
    let (t0, t1) = grid[k];
    let b = p.state_box(&ws[k], t0, t1)?;
    let system = invariance::comparison_of(&p.set, &p.g_inv, &p.plant, &b.eta[3..6], &b.nu)?.ok();
    if !forced {
        return Ok(StepTerms {
            system,
            forces: None,
        });
    }
    let (_, mismatch) = p.mismatch_force(&b)?;
    // sampled: the command of step k is computed at a sample inside the window
    // [t0 − h, t1], so the noise and the allocation are bounded over the window's states
    let measured = match p.hold {
        Some(h) => Measured::Sampled(super::hold::hold_terms(p, ws, grid, k, h)?, h),
        None => Measured::Continuous(measured_forces(p, &b, &ws[k], None)?),
    };
    Ok(StepTerms {
        system,
        forces: Some((mismatch, measured)),
    })
}

/// [`step_terms`]' result: the comparison matrix, and when forced the mismatch force with
/// what the controller's measurement adds.
struct StepTerms {
    system: Option<Comparison>,
    forces: Option<(Vec<Interval>, Measured)>,
}

/// The measured forces of a continuous controller, or the hold's terms of a sampled one
/// at its period.
enum Measured {
    Continuous(MeasuredForces),
    Sampled(super::hold::HoldTerms, f64),
}

impl StepTerms {
    /// The step's comparison matrix and forces, given the hold's bounds `history` of the
    /// steps before it.
    fn finish(
        self,
        history: &[[f64; 6]],
        grid: &[(f64, f64)],
        k: usize,
    ) -> (Option<Comparison>, Option<StepForces>) {
        let Some((mismatch, measured)) = self.forces else {
            return (self.system, None);
        };
        let (hold, too_slow, measured) = match measured {
            Measured::Continuous(m) => (None, None, m),
            Measured::Sampled(terms, h) => {
                let (bound, q, m) = terms.bound(history, grid, k, h);
                (Some(bound), q, m)
            }
        };
        (
            self.system,
            Some(StepForces {
                mismatch,
                hold,
                measured,
                too_slow,
            }),
        )
    }
}

/// The forces of what the controller measures and what its command becomes: the
/// sensor noise's `τ(x + n) − τ(x)` and the allocation's `T·sat(T⁺τ) − τ`.
pub(super) struct MeasuredForces {
    pub(super) noise: Option<Vec<Interval>>,
    pub(super) saturation: Option<Vec<Interval>>,
    /// Whether no command can saturate (true without an allocation).
    pub(super) within_limits: bool,
}

/// [`MeasuredForces`] over `b`'s states (`w` the candidate tube's bound on them; `jff` the
/// feedforward Jacobian over `b` when the caller has it).
pub(super) fn measured_forces(
    p: &Problem<'_>,
    b: &StateBox,
    w: &[f64],
    jff: Option<&[Interval]>,
) -> Result<MeasuredForces, VerifyError> {
    let noise = match &p.noise {
        Some(n) => Some(super::noise::noise_force(p, b, n)?),
        None => None,
    };
    let (saturation, within_limits) = match &p.allocation {
        Some(a) => {
            let (f, within) =
                super::saturation::allocation_force(p, b, w, noise.as_deref(), a, jff)?;
            (Some(f), within)
        }
        None => (None, true),
    };
    Ok(MeasuredForces {
        noise,
        saturation,
        within_limits,
    })
}

/// Point intervals.
fn points(x: &[f64]) -> Vec<Interval> {
    x.iter().map(|&v| Interval::point(v)).collect()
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
    let (pos, att) = error_sups(r, tube.from_time);
    tube.position_error_bound = Some(pos);
    tube.attitude_error_bound = Some(att);
    tube.steps = r.enclosures.len();
    let d = &mut tube.disturbance;
    d.mismatch_force = Some(r.force);
    d.hold_force = p.hold.map(|_| r.hold);
    d.noise_force = p.noise.as_ref().map(|_| r.noise);
    d.saturation_force = p.allocation.as_ref().map(|_| r.saturation);
    d.commands_within_limits = p.allocation.as_ref().map(|_| r.within_limits);
    d.sensor_noise = p.noise.clone();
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
        "V = zᵀG_Θz with −sym J1 − λG_Θ − μ·diag(0, I) ⪰ 0 proved for every plant of the box at the 64 vertices of the region's |v| box (λ = {}, μ = {}; interval kernels, verified eigenvalue bound minus the enclosure radius), so V̇ ≤ −2λV + ‖f‖²/(2μ) with the force error f = Φ(Θ_d − Θ); under it, the comparison system of G_Θ·ż = J1(x, Θ)·z + (0, f) with J1 and M enclosed over the box and each step's states inside the region |v_i| ≤ {:?}, |θ| ≤ {}, forced by |M⁻¹f| and capped by √V; f enclosed by the generated interval kernels on each of {} steps (≤ {} s, rounded upwards) over a candidate tube that the bound stays strictly inside ({} candidates tried), and the state bounds strictly inside the region",
        sim::output::human(p.lambda),
        sim::output::human(p.mu),
        p.set.vm,
        p.set.theta_max,
        tube.steps,
        H_MAX,
        tube.rounds
    );
    let how = if p.noise.is_some() {
        "up to the noise bound"
    } else {
        "exactly"
    };
    let reaches = if p.allocation.is_some() {
        "its force reaches the plant through the thrust allocation and the thrusters' limits (no lag)"
    } else {
        "its force reaches the plant unchanged"
    };
    let measures = match p.hold {
        None => format!("the controller measures the state {how} and continuously, and {reaches}"),
        Some(h) => {
            tube.argument.push_str(&format!(
                "; the controller is sampled: f also holds the zero-order hold's error τ(x(t_k), t_k) − τ(x(t), t) = −∫τ̇ over less than one period h = {} s, with τ̇ = ∂τ/∂[η; v; traj]·[J v; v̇; traj̇] enclosed with the generated ideal_feedforward_jacobian (τ = τ_ff − K_D s) on the tube's states over the window [t − h, t], v̇ from the exact error dynamics under the held force and traj̇ the trajectory's symbolic rates",
                sim::output::human(h)
            ));
            format!(
                "the controller measures the state {how} at t_k = k·{} s, computes the law without delay, and holds its force until the next sample (zero-order hold); {reaches}",
                sim::output::human(h)
            )
        }
    };
    tube.assumptions = vec![
        p.set.rotation_check.clone(),
        "the plant is one fixed Θ of the box for the whole run (not a time-varying one)".into(),
        measures,
    ];
    if p.allocation.is_some() {
        tube.argument.push_str(&format!(
            "; the force reaches the plant through the thrust allocation T·sat(T⁺τ): f also holds T(sat(u) − u) + (T T⁺ − I)τ, with τ = τ_ff − K_D s enclosed on each step's states (the hold's window, when sampled; τ_ff in centred form: the generated interval ideal_control and reference_velocity at the box's centre, ideal_feedforward_jacobian over the box){} and u = T⁺τ in interval arithmetic; {}",
            if p.noise.is_some() { ", plus the noise's force" } else { "" },
            if r.within_limits {
                "every command's enclosure stays within its limits on every step, so saturation is excluded by the proof"
            } else {
                "some command's enclosure reaches past its limits, and the excess is part of the force"
            }
        ));
    }
    if let Some(n) = &p.noise {
        tube.argument.push_str("; the controller runs on measurements x + n: f also holds τ(x + n) − τ(x), enclosed by the generated interval ideal_control_jacobian ∂τ/∂[η; v] over each step's states (the hold's window, when sampled) widened by the noise bound, times the bound (mean-value theorem)");
        tube.assumptions.push(n.assumption());
    }
}
