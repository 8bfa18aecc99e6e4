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

use crate::VerifyError;
use crate::sdp::{self, Feasibility};
use crate::verified::{PdOutcome, gamma, prove_positive_definite};

/// Largest depth of the branch-and-bound (a box is split at most this many times).
pub const MAX_DEPTH: usize = 24;
/// Most boxes the branch-and-bound examines.
pub const MAX_BOXES: usize = 20_000;
/// Random samples of the box (beside its vertices and centre) for the metric search.
pub const SAMPLES: usize = 32;
/// The metric is searched among `I ⪯ P ⪯ cap·I`.
pub const METRIC_CAP: f64 = 1e4;
/// The rate proved on the box is this fraction of the rate found on the samples (the
/// margin the box's enclosures use up).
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
    /// The rate proved on the whole box (`RATE_MARGIN` × the sampled one), when proved.
    pub proved_rate: Option<f64>,
    /// The metric `P` (row-major), in the box's state order.
    pub metric: Vec<f64>,
    /// Its condition number bound (`λ_max/λ_min` ≤ this).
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
    /// How the claim was checked.
    pub how: String,
    /// Wall seconds (timing field).
    pub wall_seconds: f64,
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
    let inputs: Vec<_> = cl.state.iter().chain(&cl.parameters).copied().collect();
    let tape = |outs: &[codegen::NodeId]| {
        Tape::new(&cl.arena, &inputs, outs).map_err(|e| VerifyError::Solver(e.to_string()))
    };
    let tapes = LoopTapes {
        jacobian: tape(&jac)?,
        commands: tape(&cl.commands)?,
        n: chosen.len(),
    };
    Ok(tapes)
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

/// Certify the scenario's closed loop on its `[certificate]` box.
pub fn certify(s: &sim::actuated::ActuatedScenario) -> Result<ClosedLoopCertificate, VerifyError> {
    let start = std::time::Instant::now();
    let mut names = s.plant.model().state_names.clone();
    names.extend(s.plant.input_names().iter().cloned());
    names.extend(
        s.controller
            .state_names()
            .iter()
            .map(|n| format!("controller.{n}")),
    );
    let (chosen, bounds) = region(s, &names)?;
    let tapes = loop_tapes(s, &chosen)?;
    let x0 = s.initial_state();
    let params: Vec<f64> = s
        .references
        .iter()
        .copied()
        .chain(s.plant.parameters().map(|(_, v)| v))
        .collect();
    let problem = Problem {
        tapes: &tapes,
        chosen: &chosen,
        x0: &x0,
        params: &params,
        limits: s.plant.limits().to_vec(),
    };
    let mut cert = ClosedLoopCertificate {
        scenario: s.spec.name.clone(),
        model: s.plant.name().to_string(),
        model_sha256: s.plant.sha256().to_string(),
        controller: s.controller.name().to_string(),
        controller_sha256: s.controller.sha256().to_string(),
        status: "not proved".into(),
        reason: String::new(),
        region: chosen
            .iter()
            .zip(&bounds)
            .map(|(&i, b)| (names[i].clone(), *b))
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
        proved_rate: None,
        metric: Vec::new(),
        metric_condition: None,
        whole_box_margin: None,
        boxes_proved: 0,
        max_depth_used: 0,
        slowest_mode: None,
        counterexample: None,
        how: String::new(),
        wall_seconds: 0.0,
    };
    let jacs = problem.samples(&bounds);
    let box_names: Vec<String> = chosen.iter().map(|&i| names[i].clone()).collect();
    cert.slowest_mode = slowest_mode(&jacs[0], &box_names);
    let found = search_metric(&jacs)?;
    match found {
        None => cert.reason = "no metric with a positive rate on the samples (SDP)".into(),
        Some((rate, p)) => {
            cert.sampled_rate = Some(rate);
            cert.metric = p.iter().copied().collect::<Vec<_>>();
            cert.metric_condition = condition(&p);
            let lambda = RATE_MARGIN * rate;
            cert.whole_box_margin = problem.margin(&bounds, &p, lambda);
            let outcome = problem.branch_and_bound(&bounds, &p, lambda);
            cert.boxes_proved = outcome.proved;
            cert.max_depth_used = outcome.depth;
            match outcome.failure {
                None => {
                    cert.status = "proved".into();
                    cert.proved_rate = Some(lambda);
                }
                Some(Failure::Counterexample(x)) => {
                    cert.reason = "the inequality fails at a point of the box".into();
                    cert.counterexample = Some(
                        chosen
                            .iter()
                            .zip(&x)
                            .map(|(&i, v)| (names[i].clone(), *v))
                            .collect(),
                    );
                }
                Some(Failure::Saturation(x)) => {
                    cert.reason = format!(
                        "a command leaves its limits in the box (near {}): the clamp's kink is not covered",
                        describe(&names, &chosen, &x)
                    );
                }
                Some(Failure::Undecided(x, deep)) => {
                    let limit = match deep {
                        true => format!("a box split {MAX_DEPTH} times"),
                        false => format!("after {MAX_BOXES} boxes, a box"),
                    };
                    cert.reason = format!(
                        "undecided: {limit} is still not proved and no point of it violates the inequality (near {})",
                        describe(&names, &chosen, &x)
                    );
                }
            }
        }
    }
    cert.how = format!(
        "metric: Clarabel SDP on the Jacobians at the box's centre, the centre moved to both ends of each side ({} points) and {SAMPLES} seeded random points (I ⪯ P ⪯ {METRIC_CAP:e}·I, bisection on λ); proof: interval branch-and-bound over the box with the generator's interval Jacobian of the closed loop (outward rounded), each box proved by a verified Cholesky of −(JcᵀP + PJc + 2λP) with the enclosure's radius and the rounding of forming it bounded in the 2-norm, and the commands' enclosures inside their limits; rate proved = {RATE_MARGIN} × the sampled one; states outside the box held at their values at t = 0",
        2 * chosen.len(),
    );
    cert.wall_seconds = start.elapsed().as_secs_f64();
    Ok(cert)
}

fn describe(names: &[String], chosen: &[usize], x: &[f64]) -> String {
    chosen
        .iter()
        .zip(x)
        .map(|(&i, v)| format!("{} = {v:.4}", names[i]))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `λ_max/λ_min` of a symmetric positive-definite matrix.
fn condition(p: &DMatrix<f64>) -> Option<f64> {
    let e = p.clone().symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    (lo > 0.0).then(|| hi / lo)
}

/// Bisection on `λ` for a metric on the samples; `None` when none has a positive rate.
fn search_metric(jacs: &[DMatrix<f64>]) -> Result<Option<(f64, DMatrix<f64>)>, VerifyError> {
    let feasible = |lambda: f64| -> Result<Option<DMatrix<f64>>, VerifyError> {
        let ans = sdp::metric_feasible(jacs, lambda, METRIC_CAP, sdp::DEFAULT_MAX_ITER)?;
        Ok(match ans.verdict {
            Feasibility::Feasible(p) => {
                // the solver's answer is re-derived: its exact sampled rate
                sdp::exact_rate_for_metric(jacs, &p)
                    .filter(|r| *r >= lambda * 0.999)
                    .map(|_| p)
            }
            _ => None,
        })
    };
    let Some(mut best) = feasible(1e-4)? else {
        return Ok(None);
    };
    let (mut lo, mut hi) = (1e-4, 1.0);
    while let Some(p) = feasible(hi)? {
        (lo, best) = (hi, p);
        hi *= 2.0;
        if hi > 1e3 {
            break;
        }
    }
    for _ in 0..10 {
        let mid = 0.5 * (lo + hi);
        match feasible(mid)? {
            Some(p) => (lo, best) = (mid, p),
            None => hi = mid,
        }
    }
    Ok(Some((lo, best)))
}

/// Why the branch-and-bound stopped short.
enum Failure {
    Counterexample(Vec<f64>),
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
struct Problem<'a> {
    tapes: &'a LoopTapes,
    chosen: &'a [usize],
    x0: &'a [f64],
    params: &'a [f64],
    limits: Vec<[f64; 2]>,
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

    fn jacobian_at(&self, y: &[f64]) -> DMatrix<f64> {
        let n = self.tapes.n;
        DMatrix::from_row_slice(n, n, &self.tapes.jacobian.eval(&self.point_arguments(y)))
    }

    /// The centre, the centre moved to each side's ends (one side at a time), and
    /// seeded random points of the box.
    fn samples(&self, bounds: &[[f64; 2]]) -> Vec<DMatrix<f64>> {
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
        points.iter().map(|y| self.jacobian_at(y)).collect()
    }

    /// Prove the box, splitting it until every piece is proved or one fails.
    fn branch_and_bound(&self, bounds: &[[f64; 2]], p: &DMatrix<f64>, lambda: f64) -> Outcome {
        let width: Vec<f64> = bounds
            .iter()
            .map(|[a, b]| (b - a).max(f64::MIN_POSITIVE))
            .collect();
        let mut stack = vec![(bounds.to_vec(), 0usize)];
        let mut out = Outcome {
            proved: 0,
            depth: 0,
            failure: None,
        };
        let mut examined = 0usize;
        while let Some((b, depth)) = stack.pop() {
            examined += 1;
            out.depth = out.depth.max(depth);
            let centre: Vec<f64> = b.iter().map(|[l, h]| 0.5 * (l + h)).collect();
            match self.check_box(&b, p, lambda) {
                BoxVerdict::Proved => {
                    out.proved += 1;
                    continue;
                }
                BoxVerdict::Saturated if depth >= MAX_DEPTH => {
                    out.failure = Some(Failure::Saturation(centre));
                    return out;
                }
                _ if depth >= MAX_DEPTH || examined >= MAX_BOXES => {
                    out.failure = Some(if self.fails_at(&centre, p, lambda) {
                        Failure::Counterexample(centre)
                    } else {
                        Failure::Undecided(centre, depth >= MAX_DEPTH)
                    });
                    return out;
                }
                _ => {}
            }
            if self.fails_at(&centre, p, lambda) {
                out.failure = Some(Failure::Counterexample(centre));
                return out;
            }
            let k = (0..b.len())
                .max_by(|&i, &j| {
                    ((b[i][1] - b[i][0]) / width[i]).total_cmp(&((b[j][1] - b[j][0]) / width[j]))
                })
                .expect("a box has a side");
            let mid = 0.5 * (b[k][0] + b[k][1]);
            let (mut left, mut right) = (b.clone(), b);
            left[k][1] = mid;
            right[k][0] = mid;
            stack.push((left, depth + 1));
            stack.push((right, depth + 1));
        }
        out
    }

    /// Whether `−(JᵀP + PJ + 2λP)` is not positive definite at the point `y` (its
    /// smallest eigenvalue computed below zero).
    fn fails_at(&self, y: &[f64], p: &DMatrix<f64>, lambda: f64) -> bool {
        let j = self.jacobian_at(y);
        let q = -(j.transpose() * p + p * &j + p * (2.0 * lambda));
        q.symmetric_eigenvalues().min() < 0.0
    }

    /// The midpoint matrix's smallest eigenvalue and the bound a box must beat (see
    /// [`ClosedLoopCertificate::whole_box_margin`]); `None` when the enclosure is not finite.
    fn margin(&self, b: &[[f64; 2]], p: &DMatrix<f64>, lambda: f64) -> Option<[f64; 2]> {
        let (q, extra) = self.box_matrix(&self.box_arguments(b), p, lambda)?;
        Some([q.symmetric_eigenvalues().min(), extra])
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

    /// `−(JcᵀP + PJc + 2λP)` at the midpoint of the Jacobian's enclosure over the interval
    /// arguments `x`, and the 2-norm bound on the enclosure's radius and the rounding of
    /// forming it.
    fn box_matrix(
        &self,
        x: &[Interval],
        p: &DMatrix<f64>,
        lambda: f64,
    ) -> Option<(DMatrix<f64>, f64)> {
        let n = self.tapes.n;
        let enclosure = self.tapes.jacobian.eval_interval(x);
        if enclosure
            .iter()
            .any(|e| !(e.lo.is_finite() && e.hi.is_finite()))
        {
            return None;
        }
        let jc = DMatrix::from_fn(n, n, |r, c| {
            0.5 * (enclosure[r * n + c].lo + enclosure[r * n + c].hi)
        });
        // the radius, rounded up, so that every J in the enclosure is within it of jc
        let radius = DMatrix::from_fn(n, n, |r, c| {
            let e = enclosure[r * n + c];
            let m = jc[(r, c)];
            (e.hi - m).max(m - e.lo) * (1.0 + 4.0 * f64::EPSILON) + f64::MIN_POSITIVE
        });
        let q = -(jc.transpose() * p + p * &jc + p * (2.0 * lambda));
        let pa = p.abs();
        let spread = radius.transpose() * &pa + &pa * &radius;
        let forming = jc.abs().transpose() * &pa + &pa * jc.abs() + &pa * (2.0 * lambda.abs());
        let extra = (spread.norm() + gamma(2 * n + 4) * forming.norm()) * (1.0 + 1e-12);
        Some((q, extra))
    }

    fn check_box(&self, b: &[[f64; 2]], p: &DMatrix<f64>, lambda: f64) -> BoxVerdict {
        let x = self.box_arguments(b);
        let commands = self.tapes.commands.eval_interval(&x);
        let inside = commands
            .iter()
            .zip(&self.limits)
            .all(|(c, [lo, hi])| c.lo >= *lo && c.hi <= *hi);
        if !inside {
            return BoxVerdict::Saturated;
        }
        match self.box_matrix(&x, p, lambda) {
            Some((q, extra)) => match prove_positive_definite(&q, extra) {
                PdOutcome::Proved { .. } => BoxVerdict::Proved,
                _ => BoxVerdict::Open,
            },
            None => BoxVerdict::Open,
        }
    }
}

enum BoxVerdict {
    Proved,
    Saturated,
    Open,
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
            s.push_str(&format!(
                "Proved: the closed loop restricted to the box below contracts at rate λ = {r:.4e} /s in the constant metric P (condition number ≤ {:.3e}), for every state in the box, with the other states held as listed. Boxes proved: {}; deepest split: {}.\n\n",
                self.metric_condition.unwrap_or(f64::NAN),
                self.boxes_proved,
                self.max_depth_used
            ));
        }
        if let Some([q, e]) = self.whole_box_margin {
            s.push_str(&format!("On the whole box the midpoint matrix's smallest eigenvalue is {q:.3e} against {e:.3e} that the enclosure's radius and the rounding may take (a box is proved when the first is larger).\n\n"));
        }
        if let Some(r) = self.sampled_rate {
            s.push_str(&format!(
                "Sampled (not proved): a metric with rate {r:.4e} /s exists on the samples.\n\n"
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
mod tests {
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

    #[test]
    fn a_small_box_of_the_depth_plane_loop_is_proved() {
        let mut s = sim::actuated::ActuatedScenario::load("remus100-depth-step").unwrap();
        // the scenario's box shrunk 1e5 times about its centre: small enough for the
        // enclosures (docs/remus100.md gives the full box's margin)
        let r = s.spec.certificate.as_mut().unwrap();
        for b in r.states.values_mut() {
            let (c, h) = (0.5 * (b[0] + b[1]), 0.5e-5 * (b[1] - b[0]));
            *b = [c - h, c + h];
        }
        let c = certify(&s).unwrap();
        assert_eq!(c.status, "proved", "{}", c.markdown());
        let bound = c.slowest_mode.as_ref().unwrap().rate_bound;
        assert!(c.sampled_rate.unwrap() <= bound * (1.0 + 1e-6), "{bound}");
        let (rate, sampled) = (c.proved_rate.unwrap(), c.sampled_rate.unwrap());
        assert!(rate > 0.0 && (rate - RATE_MARGIN * sampled).abs() < 1e-15);
        let [q, e] = c.whole_box_margin.unwrap();
        assert!(q > e, "{q} {e}");
        assert!(
            c.markdown()
                .contains("Proved: the closed loop restricted to the box")
        );
    }
}
