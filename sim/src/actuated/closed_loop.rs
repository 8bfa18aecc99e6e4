//! Closed loops of an actuated vehicle and a controller file: the scenario (TOML, serde),
//! the run (RK4 over the plant, its actuators' lags and the controller's states), its
//! tracking and actuator summary, and its files (`timeseries.csv`, `summary.json`,
//! written atomically).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::controller::Guidance;
use super::{ActuatedPlant, ActuatedState, Controller, rk4};
use crate::SimError;
use crate::output::{write_atomic, write_f64};

/// Closed-loop scenarios of actuated vehicles built into the binary, by name.
pub const BUILTIN: &[(&str, &str)] = &[
    (
        "remus100-depth-step",
        include_str!("../../scenarios/remus100-depth-step.toml"),
    ),
    (
        "remus100-depth-ccm",
        include_str!("../../scenarios/remus100-depth-ccm.toml"),
    ),
    (
        "remus100-depth-speed-range",
        include_str!("../../scenarios/remus100-depth-speed-range.toml"),
    ),
    (
        "remus100-heading-step",
        include_str!("../../scenarios/remus100-heading-step.toml"),
    ),
    (
        "remus100-heading-step-ismc",
        include_str!("../../scenarios/remus100-heading-step-ismc.toml"),
    ),
    (
        "remus100-lawnmower",
        include_str!("../../scenarios/remus100-lawnmower.toml"),
    ),
];

/// A closed-loop scenario as written.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatedScenarioSpec {
    /// Scenario name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// A built-in actuated model's name or a model file.
    pub model: String,
    /// A built-in controller's name or a controller file.
    pub controller: String,
    /// Simulated time [s].
    pub duration: f64,
    /// RK4 step [s] (default 0.01).
    #[serde(default)]
    pub step: Option<f64>,
    /// Output interval [s] (default 0.1).
    #[serde(default)]
    pub output_interval: Option<f64>,
    /// The model's kernel parameters set by the scenario (e.g. the current `V_c`,
    /// `beta_c`).
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// The initial state.
    pub initial: InitialSpec,
    /// The references the controller needs, by name.
    #[serde(default)]
    pub references: BTreeMap<String, f64>,
    /// Tracking errors are judged on `[settle_time, duration]` (default 0.6 × duration).
    #[serde(default)]
    pub settle_time: Option<f64>,
    /// `[certificate]`: the region `auv certify` proves a contraction rate on.
    #[serde(default)]
    pub certificate: Option<RegionSpec>,
    /// `[guidance]`: the waypoints, for a controller with waypoint guidance.
    #[serde(default)]
    pub guidance: Option<GuidanceSpec>,
    /// `[design]`: how `auv design` derives the controller's gains from a metric on the
    /// `[certificate]` box.
    #[serde(default)]
    pub design: Option<DesignSpec>,
}

/// `[design]`: one input's law `input = Σ gain · (its state − …)`, its gains parameters of
/// the controller file, each the law's derivative in one state of the `[certificate]` box
/// (docs/remus100.md, "A controller derived from the metric").
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSpec {
    /// The input whose command the law gives (a plant input; its position is a state of
    /// the box).
    pub input: String,
    /// `PARAMETER = "STATE"`: the controller-file parameter that is the law's gain on that
    /// state of the box.
    pub gains: BTreeMap<String, String>,
    /// The gains' bound: `‖Y‖₂ ≤ max_gain` for `K = Y·W⁻¹`, `W ⪰ I`, so `‖K‖₂ ≤ max_gain`.
    pub max_gain: f64,
}

/// `[guidance]`: the path a controller with waypoint guidance follows.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceSpec {
    /// The waypoints, each with as many coordinates as the controller's `[guidance]`
    /// names (`[x, y]` or `[x, y, z]`, NED, metres); at least two.
    pub waypoints: Vec<Vec<f64>>,
    /// The cross-track error of each leg is judged from this long after the leg starts
    /// (after the turn onto it) to its end [s] (default 60).
    #[serde(default)]
    pub settle_time: Option<f64>,
}

/// `[certificate]`: a box over some of the closed loop's states (by name: the plant's
/// states, its inputs' positions, `controller.NAME`); every other state is held at its
/// value at `t = 0`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// `name = [lo, hi]` for each state of the box.
    pub states: BTreeMap<String, [f64; 2]>,
    /// The rate to prove as a fraction of the rate found on the samples, in (0, 1)
    /// (default 0.8): a lower one leaves the proof more margin.
    #[serde(default)]
    pub rate_fraction: Option<f64>,
    /// Most boxes the branch-and-bound examines (default 20 000).
    #[serde(default)]
    pub max_boxes: Option<usize>,
    /// States of the box the metric depends on (at most three): the metric is then
    /// `M(x) = P₀ + Σₛ ξₛ·Pₛ`, affine in each such state scaled to `ξₛ ∈ [−1, 1]` over the
    /// box, instead of a constant `P` (default: none, a constant metric).
    #[serde(default)]
    pub metric_states: Option<Vec<String>>,
}

/// `[initial]`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// `η(0)`.
    pub eta: [f64; 6],
    /// `ν(0)`.
    pub nu: [f64; 6],
    /// The actuators' positions at `t = 0` (default 0).
    #[serde(default)]
    pub actuators: Option<Vec<f64>>,
}

/// A checked closed-loop scenario with its plant and controller.
#[derive(Clone, Debug)]
pub struct ActuatedScenario {
    /// The fields as written.
    pub spec: ActuatedScenarioSpec,
    /// Where it came from.
    pub source: String,
    /// The plant, with the scenario's parameters set.
    pub plant: ActuatedPlant,
    /// The controller.
    pub controller: Controller,
    /// The references at `t = 0`, in the controller's order (with guidance: the first
    /// leg's ends).
    pub references: Vec<f64>,
    /// The checked waypoints (empty without guidance).
    pub waypoints: Vec<Vec<f64>>,
    step: f64,
    output_interval: f64,
    settle_time: f64,
}

use crate::scenario::spec::scenario_error as field_err;

impl ActuatedScenario {
    /// Whether `name_or_path` is a built-in closed-loop scenario of an actuated vehicle, or
    /// a file that names a controller file rather than `ideal`/`adaptive`.
    pub fn is_actuated(name_or_path: &str) -> bool {
        BUILTIN.iter().any(|(n, _)| *n == name_or_path)
            || std::fs::read_to_string(name_or_path).is_ok_and(|t| {
                t.parse::<toml::Table>().is_ok_and(|t| {
                    t.get("controller")
                        .and_then(|c| c.as_str())
                        .is_some_and(|c| c != "ideal" && c != "adaptive")
                })
            })
    }

    /// The text of the built-in scenario `name` (empty when there is none).
    pub fn builtin_text(name: &str) -> &'static str {
        BUILTIN.iter().find(|(n, _)| *n == name).map_or("", |b| b.1)
    }

    /// A built-in by name, or a file.
    pub fn load(name_or_path: &str) -> Result<ActuatedScenario, SimError> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return ActuatedScenario::from_str(text, name);
        }
        let text = std::fs::read_to_string(name_or_path)
            .map_err(|e| field_err(name_or_path, "(file)", format!("cannot read: {e}")))?;
        ActuatedScenario::from_str(&text, name_or_path)
    }

    /// Parse and check scenario text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<ActuatedScenario, SimError> {
        ActuatedScenario::build(text, file, None)
    }

    /// Like [`ActuatedScenario::from_str`], but the plant and the controller of `base` are
    /// reused (not loaded and taped again) when the text names the same files: what a
    /// sweep's samples, each the base with some fields changed, need.
    pub fn from_str_like(
        text: &str,
        file: &str,
        base: &ActuatedScenario,
    ) -> Result<ActuatedScenario, SimError> {
        ActuatedScenario::build(text, file, Some(base))
    }

    fn build(
        text: &str,
        file: &str,
        base: Option<&ActuatedScenario>,
    ) -> Result<ActuatedScenario, SimError> {
        let table =
            crate::scenario::parse_toml(text).map_err(|m| field_err(file, "(syntax)", m))?;
        let spec: ActuatedScenarioSpec =
            crate::scenario::spec::typed(toml::Value::Table(table), file, "")?;
        let same_model = base.filter(|b| b.spec.model == spec.model);
        let mut plant = match same_model {
            Some(b) => b.plant.with_model_parameters(),
            None => ActuatedPlant::load(&spec.model)
                .map_err(|e| field_err(file, "model", e.to_string()))?,
        };
        for (name, value) in &spec.parameters {
            if !value.is_finite() {
                return Err(field_err(
                    file,
                    &format!("parameters.{name}"),
                    "must be finite",
                ));
            }
            plant
                .set_parameter(name, *value)
                .map_err(|e| field_err(file, &format!("parameters.{name}"), e.to_string()))?;
        }
        let controller = match same_model.filter(|b| b.spec.controller == spec.controller) {
            Some(b) => b.controller.clone(),
            None => Controller::load(&spec.controller, &plant)
                .map_err(|e| field_err(file, "controller", e.to_string()))?,
        };
        let waypoints = waypoints(file, &spec, &controller)?;
        let mut references = references(file, &spec, &controller)?;
        if let Some(g) = controller.guidance() {
            set_leg(g, &waypoints, 0, &mut references);
        }
        let positive = |field: &str, v: f64| match v.is_finite() && v > 0.0 {
            true => Ok(v),
            false => Err(field_err(
                file,
                field,
                format!("{v} must be a positive number"),
            )),
        };
        let duration = positive("duration", spec.duration)?;
        let step = positive("step", spec.step.unwrap_or(0.01))?;
        let output_interval = positive("output_interval", spec.output_interval.unwrap_or(0.1))?;
        if step > output_interval || output_interval > duration {
            return Err(field_err(
                file,
                "output_interval",
                "need step ≤ output_interval ≤ duration",
            ));
        }
        let settle_time = spec.settle_time.unwrap_or(0.6 * duration);
        if !(0.0..duration).contains(&settle_time) {
            return Err(field_err(file, "settle_time", "must lie in [0, duration)"));
        }
        check_initial(file, &spec.initial, &plant)?;
        Ok(ActuatedScenario {
            spec,
            source: file.to_string(),
            plant,
            controller,
            references,
            waypoints,
            step,
            output_interval,
            settle_time,
        })
    }

    /// How long after a leg starts its cross-track error is judged [s].
    pub fn leg_settle_time(&self) -> f64 {
        let g = self.spec.guidance.as_ref();
        g.and_then(|g| g.settle_time).unwrap_or(60.0)
    }

    /// The flat state at `t = 0`: `η`, `ν`, the actuators, the controller's states.
    pub fn initial_state(&self) -> Vec<f64> {
        let i = &self.spec.initial;
        let n = self.plant.input_names().len();
        let mut x: Vec<f64> = i.eta.iter().chain(&i.nu).copied().collect();
        x.extend(i.actuators.clone().unwrap_or_else(|| vec![0.0; n]));
        let own = self.controller.initial_states(&x[..12], &self.references);
        x.extend(own);
        x
    }

    /// The rate of the flat state, and the commands, under `references`.
    fn rate(&self, x: &[f64], references: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = self.plant.input_names().len();
        let (commands, own_rates) = self.controller.laws(&x[..12], references, &x[12 + n..]);
        let s = ActuatedState::from_flat(&x[..12 + n]);
        let (f, lag) = self.plant.rate(&s, &commands);
        let mut dx: Vec<f64> = f.to_vec();
        dx.extend(lag);
        dx.extend(own_rates);
        (dx, commands)
    }
}

/// The closed loop with the controller sampled at `period` (a whole number of the
/// scenario's steps), as the exported package runs it (docs/export.md, "Controller
/// files"): at each sample the switch is checked at the measured state, the commands are
/// computed and held until the next sample, and the controller's states advance by
/// forward Euler over the period; the plant and the actuators integrate by RK4 at the
/// scenario's step in between. Rows record the held commands.
pub fn simulate_sampled(s: &ActuatedScenario, period: f64) -> Result<ClosedLoopRun, SimError> {
    let start = std::time::Instant::now();
    let per = (period / s.step).round() as usize;
    if !(period.is_finite() && per >= 1 && (per as f64 * s.step - period).abs() <= 1e-9 * period) {
        let message = format!(
            "{period} s must be a positive whole number of the scenario's step, {} s",
            s.step
        );
        return Err(field_err(&s.source, "period", message));
    }
    let steps = (s.spec.duration / s.step).round() as usize;
    let every = ((s.output_interval / s.step).round() as usize).max(1);
    let n = s.plant.input_names().len();
    let x0 = s.initial_state();
    let (mut plant, mut own) = (x0[..12 + n].to_vec(), x0[12 + n..].to_vec());
    let mut references = s.references.clone();
    let (mut leg, mut commands) = (0, Vec::new());
    let (mut time, mut rows, mut legs) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..=steps {
        if k % per == 0 && k < steps {
            if let Some(g) = s.controller.guidance()
                && leg + 2 < s.waypoints.len()
                && s.controller.leg_done(&plant[..12], &references, &own)
            {
                leg += 1;
                set_leg(g, &s.waypoints, leg, &mut references);
            }
            let (c, rates) = s.controller.laws(&plant[..12], &references, &own);
            own.iter_mut()
                .zip(&rates)
                .for_each(|(o, r)| *o += period * r);
            commands = c;
        }
        if k % every == 0 || k == steps {
            time.push(k as f64 * s.step);
            rows.push(plant.iter().chain(&own).chain(&commands).copied().collect());
            legs.push(leg);
        }
        if k < steps {
            plant = rk4(&plant, s.step, |y| {
                let (f, lag) = s.plant.rate(&ActuatedState::from_flat(y), &commands);
                f.into_iter().chain(lag).collect()
            });
        }
        let bad = plant.iter().chain(&own).position(|v| !v.is_finite());
        if let Some(index) = bad {
            return Err(SimError::NonFinite {
                time: (k + 1) as f64 * s.step,
                index,
            });
        }
    }
    Ok(ClosedLoopRun::new(s, start, time, rows, legs))
}

impl ClosedLoopRun {
    /// The run of `s` from its recorded rows, with its summary.
    fn new(
        s: &ActuatedScenario,
        start: std::time::Instant,
        time: Vec<f64>,
        rows: Vec<Vec<f64>>,
        legs: Vec<usize>,
    ) -> ClosedLoopRun {
        let columns = columns(s);
        let mut summary = summarise(s, &columns, &time, &rows, start.elapsed().as_secs_f64());
        summary.path = (!s.waypoints.is_empty()).then(|| path_summary(s, &time, &rows, &legs));
        ClosedLoopRun {
            columns,
            time,
            rows,
            legs,
            summary,
        }
    }
}

/// Put leg `leg` (waypoint `leg` to `leg + 1`) into the guidance's references.
fn set_leg(g: &Guidance, waypoints: &[Vec<f64>], leg: usize, references: &mut [f64]) {
    for (c, (&p, &n)) in g.previous.iter().zip(&g.next).enumerate() {
        references[p] = waypoints[leg][c];
        references[n] = waypoints[leg + 1][c];
    }
}

/// `[guidance]` against the controller's: present exactly when it has guidance, at
/// least two finite waypoints with its number of coordinates, no two in a row equal.
fn waypoints(
    file: &str,
    spec: &ActuatedScenarioSpec,
    controller: &Controller,
) -> Result<Vec<Vec<f64>>, SimError> {
    let (g, c) = match (&spec.guidance, controller.guidance()) {
        (None, None) => return Ok(Vec::new()),
        (Some(_), None) => {
            let message = format!("`{}` has no waypoint guidance", controller.name());
            return Err(field_err(file, "guidance", message));
        }
        (None, Some(_)) => {
            let message = format!("`{}` follows waypoints: give them", controller.name());
            return Err(field_err(file, "guidance.waypoints", message));
        }
        (Some(g), Some(c)) => (g, c),
    };
    let w = &g.waypoints;
    if w.len() < 2 {
        let message = format!("{} waypoint(s): a path needs at least two", w.len());
        return Err(field_err(file, "guidance.waypoints", message));
    }
    let dims = c.previous.len();
    for (i, p) in w.iter().enumerate() {
        let field = format!("guidance.waypoints[{i}]");
        if p.len() != dims {
            let message = format!(
                "{} coordinates; the controller's waypoints have {dims}",
                p.len()
            );
            return Err(field_err(file, &field, message));
        }
        if p.iter().any(|v| !v.is_finite()) {
            return Err(field_err(file, &field, "must be finite"));
        }
        if i > 0 && p[..2] == w[i - 1][..2] {
            return Err(field_err(
                file,
                &field,
                "repeats the previous waypoint's x, y",
            ));
        }
    }
    if let Some(t) = g.settle_time
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(field_err(file, "guidance.settle_time", "must be ≥ 0"));
    }
    Ok(w.clone())
}

/// The references the controller needs, each given once, none extra (the guidance's are
/// the waypoints').
fn references(
    file: &str,
    spec: &ActuatedScenarioSpec,
    controller: &Controller,
) -> Result<Vec<f64>, SimError> {
    let names = controller.reference_names();
    let guided: Vec<usize> = controller
        .guidance()
        .map(|g| g.previous.iter().chain(&g.next).copied().collect())
        .unwrap_or_default();
    if let Some(k) = guided
        .iter()
        .find(|&&k| spec.references.contains_key(&names[k]))
    {
        let message = "set by the leg of [guidance] waypoints, not here";
        return Err(field_err(
            file,
            &format!("references.{}", names[*k]),
            message,
        ));
    }
    if let Some(extra) = spec.references.keys().find(|k| !names.contains(k)) {
        return Err(field_err(
            file,
            &format!("references.{extra}"),
            format!(
                "not a reference of `{}` ({})",
                controller.name(),
                names.join(", ")
            ),
        ));
    }
    names
        .iter()
        .enumerate()
        .map(|(k, n)| match spec.references.get(n) {
            None if guided.contains(&k) => Ok(0.0),
            Some(v) if v.is_finite() => Ok(*v),
            Some(_) => Err(field_err(
                file,
                &format!("references.{n}"),
                "must be finite",
            )),
            None => Err(field_err(file, &format!("references.{n}"), "missing")),
        })
        .collect()
}

/// `[initial]`: finite, away from `θ = ±π/2`, actuators within their limits.
fn check_initial(file: &str, i: &InitialSpec, plant: &ActuatedPlant) -> Result<(), SimError> {
    if let Some(k) = i.eta.iter().chain(&i.nu).position(|x| !x.is_finite()) {
        return Err(field_err(
            file,
            "initial",
            format!("entry {k} is not finite"),
        ));
    }
    let margin = generated::vehicle::DEFAULT_SINGULARITY_MARGIN;
    if generated::vehicle::check_pitch(i.eta[4], margin).is_err() {
        return Err(field_err(
            file,
            "initial.eta",
            format!(
                "θ(0) = {} rad is within {margin} rad of the singularity θ = ±π/2",
                i.eta[4]
            ),
        ));
    }
    if let Some(a) = &i.actuators {
        let limits = plant.limits();
        if a.len() != limits.len() {
            let message = format!("expected {} values, one per input", limits.len());
            return Err(field_err(file, "initial.actuators", message));
        }
        if let Some(k) = (0..a.len()).find(|&k| !(limits[k][0]..=limits[k][1]).contains(&a[k])) {
            return Err(field_err(
                file,
                &format!("initial.actuators[{k}]"),
                "outside its limits",
            ));
        }
    }
    Ok(())
}

/// A closed-loop run: times, flat states (`η`, `ν`, actuators, controller states) and
/// the commands, at every output time.
#[derive(Clone, Debug)]
pub struct ClosedLoopRun {
    /// Column names of [`ClosedLoopRun::rows`] after `t`.
    pub columns: Vec<String>,
    /// Output times [s].
    pub time: Vec<f64>,
    /// One row per output time: the flat state, then the commands.
    pub rows: Vec<Vec<f64>>,
    /// The guidance's active leg at every output time (0 without guidance).
    pub legs: Vec<usize>,
    /// What the run shows.
    pub summary: ActuatedSummary,
}

/// Path following of a run with waypoint guidance.
#[derive(Clone, Debug, Serialize)]
pub struct PathSummary {
    /// Number of waypoints.
    pub waypoints: usize,
    /// Legs the run started (of `waypoints − 1`).
    pub legs_started: usize,
    /// Each leg's error is judged from this long after its start [s].
    pub leg_settle_time: f64,
    /// Largest judged `|cross-track error|` over every leg [m].
    pub max_abs_cross_track_settled: Option<f64>,
    /// Each leg started.
    pub legs: Vec<LegSummary>,
}

/// One leg of a guided run.
#[derive(Clone, Debug, Serialize)]
pub struct LegSummary {
    /// Leg index (waypoint `leg` to `leg + 1`).
    pub leg: usize,
    /// First output time on it [s].
    pub start_time: f64,
    /// Last output time on it [s].
    pub end_time: f64,
    /// Largest `|cross-track error|` on the whole leg, the turn onto it included [m].
    pub max_abs_cross_track: f64,
    /// Largest `|cross-track error|` from the settle time after its start to its end
    /// [m] (`None` when the leg was shorter than that).
    pub max_abs_cross_track_settled: Option<f64>,
    /// Largest `|z − z_path|` on the same window, for 3-D waypoints [m].
    pub max_abs_depth_error_settled: Option<f64>,
}

/// Tracking and actuator use of a closed-loop run.
#[derive(Clone, Debug, Serialize)]
pub struct ActuatedSummary {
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
    /// Simulated time [s].
    pub duration: f64,
    /// Start of the judged window [s].
    pub settle_time: f64,
    /// `z − z_ref` at the end [m] (when the controller has `z_ref`).
    pub final_depth_error: Option<f64>,
    /// Largest `|z − z_ref|` on the judged window [m].
    pub max_depth_error_settled: Option<f64>,
    /// Wrapped `ψ − ψ_ref` at the end [rad] (when the controller has `psi_ref`).
    pub final_heading_error: Option<f64>,
    /// Largest wrapped `|ψ − ψ_ref|` on the judged window [rad].
    pub max_heading_error_settled: Option<f64>,
    /// Largest `|actuator position|` of each input.
    pub max_abs_actuator: BTreeMap<String, f64>,
    /// Fraction of output times at which each command lay outside its limits (clamped).
    pub saturated_fraction: BTreeMap<String, f64>,
    /// Surge speed at the end [m/s].
    pub final_surge: f64,
    /// Path following, for a controller with waypoint guidance.
    pub path: Option<PathSummary>,
    /// Wall seconds of the run (timing field).
    pub wall_seconds: f64,
}

/// Run the closed loop by RK4 at the scenario's step. With waypoint guidance the leg
/// advances after the step at which its switch becomes ≥ 0 (the last leg is followed on
/// past its end). A state that stops being finite is [`SimError::NonFinite`] at its time.
pub fn simulate(s: &ActuatedScenario) -> Result<ClosedLoopRun, SimError> {
    let start = std::time::Instant::now();
    let steps = (s.spec.duration / s.step).round() as usize;
    let every = ((s.output_interval / s.step).round() as usize).max(1);
    let n = s.plant.input_names().len();
    let mut x = s.initial_state();
    let mut references = s.references.clone();
    let mut leg = 0;
    let mut time = Vec::new();
    let mut rows = Vec::new();
    let mut legs = Vec::new();
    let record = |t: f64, x: &[f64], r: &[f64], time: &mut Vec<f64>, rows: &mut Vec<Vec<f64>>| {
        let (_, commands) = s.rate(x, r);
        time.push(t);
        rows.push(x.iter().chain(&commands).copied().collect());
    };
    record(0.0, &x, &references, &mut time, &mut rows);
    legs.push(leg);
    for k in 1..=steps {
        x = rk4(&x, s.step, |y| s.rate(y, &references).0);
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            let time = k as f64 * s.step;
            return Err(SimError::NonFinite { time, index });
        }
        if let Some(g) = s.controller.guidance()
            && leg + 2 < s.waypoints.len()
            && s.controller.leg_done(&x[..12], &references, &x[12 + n..])
        {
            leg += 1;
            set_leg(g, &s.waypoints, leg, &mut references);
        }
        if k % every == 0 || k == steps {
            record(k as f64 * s.step, &x, &references, &mut time, &mut rows);
            legs.push(leg);
        }
    }
    Ok(ClosedLoopRun::new(s, start, time, rows, legs))
}

/// The signed cross-track error of `(x, y)` from the line through the leg's ends `a`, `b`
/// (positive to the right of the direction of travel), the along-track distance, and
/// the leg's length [m].
pub fn cross_track(a: &[f64], b: &[f64], x: f64, y: f64) -> (f64, f64, f64) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let length = dx.hypot(dy);
    let (c, s) = (dx / length, dy / length);
    let (ex, ey) = (x - a[0], y - a[1]);
    (-ex * s + ey * c, ex * c + ey * s, length)
}

/// Each leg's tracking: its time span and, from [`ActuatedScenario::leg_settle_time`]
/// after its start to its end, the largest cross-track (and, for 3-D waypoints, depth)
/// error.
fn path_summary(
    s: &ActuatedScenario,
    time: &[f64],
    rows: &[Vec<f64>],
    legs: &[usize],
) -> PathSummary {
    let settle = s.leg_settle_time();
    let mut out: Vec<LegSummary> = Vec::new();
    for (k, (&t, row)) in time.iter().zip(rows).enumerate() {
        let leg = legs[k];
        if out.last().is_none_or(|l| l.leg != leg) {
            out.push(LegSummary {
                leg,
                start_time: t,
                end_time: t,
                max_abs_cross_track: 0.0,
                max_abs_cross_track_settled: None,
                max_abs_depth_error_settled: None,
            });
        }
        let l = out.last_mut().expect("pushed");
        l.end_time = t;
        let (a, b) = (&s.waypoints[leg], &s.waypoints[leg + 1]);
        let (e, along, length) = cross_track(a, b, row[0], row[1]);
        l.max_abs_cross_track = l.max_abs_cross_track.max(e.abs());
        if t - l.start_time < settle {
            continue;
        }
        let worst = |m: Option<f64>, v: f64| Some(m.unwrap_or(0.0).max(v.abs()));
        l.max_abs_cross_track_settled = worst(l.max_abs_cross_track_settled, e);
        if a.len() == 3 {
            let z = a[2] + (b[2] - a[2]) * (along / length).clamp(0.0, 1.0);
            l.max_abs_depth_error_settled = worst(l.max_abs_depth_error_settled, row[2] - z);
        }
    }
    let judged = out.iter().filter_map(|l| l.max_abs_cross_track_settled);
    PathSummary {
        legs_started: out.len(),
        waypoints: s.waypoints.len(),
        leg_settle_time: settle,
        max_abs_cross_track_settled: judged
            .clone()
            .fold(None, |m, v| Some(v.max(m.unwrap_or(0.0)))),
        legs: out,
    }
}

fn columns(s: &ActuatedScenario) -> Vec<String> {
    let names = &s.plant.model().state_names;
    let mut c: Vec<String> = names.clone();
    c.extend(s.plant.input_names().iter().cloned());
    c.extend(
        s.controller
            .state_names()
            .iter()
            .map(|n| format!("controller.{n}")),
    );
    c.extend(s.plant.input_names().iter().map(|n| format!("{n}_cmd")));
    c
}

fn summarise(
    s: &ActuatedScenario,
    columns: &[String],
    time: &[f64],
    rows: &[Vec<f64>],
    wall_seconds: f64,
) -> ActuatedSummary {
    let reference = |n: &str| {
        let names = s.controller.reference_names();
        names.iter().position(|r| r == n).map(|i| s.references[i])
    };
    let settled = |e: &dyn Fn(&[f64]) -> f64| {
        time.iter()
            .zip(rows)
            .filter(|(t, _)| **t >= s.settle_time)
            .fold(0.0f64, |m, (_, r)| m.max(e(r).abs()))
    };
    let last = rows.last().expect("a run has its initial row");
    let depth = reference("z_ref").map(|z| move |r: &[f64]| r[2] - z);
    let heading = reference("psi_ref").map(|p| move |r: &[f64]| wrap(r[5] - p));
    let n = s.plant.input_names().len();
    let command_col = |i: usize| columns.len() - n + i;
    let mut max_abs_actuator = BTreeMap::new();
    let mut saturated_fraction = BTreeMap::new();
    for (i, name) in s.plant.input_names().iter().enumerate() {
        let [lo, hi] = s.plant.limits()[i];
        let peak = rows.iter().fold(0.0f64, |m, r| m.max(r[12 + i].abs()));
        let beyond = rows
            .iter()
            .filter(|r| !(lo..=hi).contains(&r[command_col(i)]))
            .count();
        max_abs_actuator.insert(name.clone(), peak);
        saturated_fraction.insert(name.clone(), beyond as f64 / rows.len() as f64);
    }
    ActuatedSummary {
        scenario: s.spec.name.clone(),
        model: s.plant.name().to_string(),
        model_sha256: s.plant.sha256().to_string(),
        controller: s.controller.name().to_string(),
        controller_sha256: s.controller.sha256().to_string(),
        duration: s.spec.duration,
        settle_time: s.settle_time,
        final_depth_error: depth.map(|e| e(last)),
        max_depth_error_settled: depth.map(|e| settled(&e)),
        final_heading_error: heading.map(|e| e(last)),
        max_heading_error_settled: heading.map(|e| settled(&e)),
        max_abs_actuator,
        saturated_fraction,
        final_surge: last[6],
        path: None,
        wall_seconds,
    }
}

/// An angle wrapped to `(−π, π]`.
fn wrap(a: f64) -> f64 {
    a.sin().atan2(a.cos())
}

impl ClosedLoopRun {
    /// Write `timeseries.csv` and `summary.json` into `dir` (each to a temporary file,
    /// then renamed).
    pub fn write(&self, dir: &Path) -> Result<(), SimError> {
        std::fs::create_dir_all(dir).map_err(|e| SimError::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
        let guided = self.summary.path.is_some();
        let mut csv = String::from("t");
        for c in &self.columns {
            csv.push(',');
            csv.push_str(c);
        }
        if guided {
            csv.push_str(",leg");
        }
        csv.push('\n');
        for ((t, row), leg) in self.time.iter().zip(&self.rows).zip(&self.legs) {
            write_f64(&mut csv, *t);
            for x in row {
                csv.push(',');
                write_f64(&mut csv, *x);
            }
            if guided {
                csv.push_str(&format!(",{leg}"));
            }
            csv.push('\n');
        }
        write_atomic(&dir.join("timeseries.csv"), csv.as_bytes())?;
        let json = serde_json::to_string_pretty(&self.summary).map_err(|e| SimError::Io {
            path: dir.join("summary.json").display().to_string(),
            message: e.to_string(),
        })?;
        write_atomic(&dir.join("summary.json"), (json + "\n").as_bytes())
    }

    /// The lines `auv simulate` prints.
    pub fn terminal(&self) -> String {
        self.summary.terminal()
    }
}

impl ActuatedSummary {
    /// One line for the terminal.
    pub fn terminal(&self) -> String {
        let s = self;
        let mut out = format!(
            "{} ({} with {}): {} s simulated, final surge {:.3} m/s",
            s.scenario, s.model, s.controller, s.duration, s.final_surge
        );
        if let (Some(f), Some(m)) = (s.final_depth_error, s.max_depth_error_settled) {
            out.push_str(&format!(
                "; depth error {f:.3} m at the end, ≤ {m:.3} m after {} s",
                s.settle_time
            ));
        }
        if let (Some(f), Some(m)) = (s.final_heading_error, s.max_heading_error_settled) {
            out.push_str(&format!(
                "; heading error {:.2}° at the end, ≤ {:.2}° after {} s",
                f.to_degrees(),
                m.to_degrees(),
                s.settle_time
            ));
        }
        if let Some(p) = &s.path {
            out.push_str(&format!(
                "; {} of {} legs started",
                p.legs_started,
                p.waypoints - 1
            ));
            if let Some(m) = p.max_abs_cross_track_settled {
                out.push_str(&format!(
                    ", cross-track error ≤ {m:.2} m from {} s after each turn",
                    p.leg_settle_time
                ));
            }
        }
        for (name, f) in &s.saturated_fraction {
            if *f > 0.0 {
                out.push_str(&format!(
                    "; {name} saturated {:.1} % of the time",
                    100.0 * f
                ));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_depth_autopilot_reaches_the_commanded_depth() {
        let s = ActuatedScenario::load("remus100-depth-step").unwrap();
        let run = simulate(&s).unwrap();
        let m = &run.summary;
        assert!(m.final_depth_error.unwrap().abs() < 0.01, "{m:?}");
        assert!(m.max_depth_error_settled.unwrap() < 0.05, "{m:?}");
        assert!(m.max_abs_actuator["delta_s"] <= 15f64.to_radians() + 1e-12);
    }

    #[test]
    fn the_heading_autopilot_turns_onto_the_commanded_heading() {
        let s = ActuatedScenario::load("remus100-heading-step").unwrap();
        let run = simulate(&s).unwrap();
        let m = &run.summary;
        assert!(
            m.final_heading_error.unwrap().abs() < 1f64.to_radians(),
            "{m:?}"
        );
        // the depth is held while it turns
        assert!(m.max_depth_error_settled.unwrap() < 0.2, "{m:?}");
    }

    #[test]
    fn the_lawnmower_survey_holds_each_leg_within_a_metre_in_the_current() {
        let s = ActuatedScenario::load("remus100-lawnmower").unwrap();
        assert!(s.plant.compiled().is_some() && s.controller.is_compiled());
        let run = simulate(&s).unwrap();
        let p = run.summary.path.as_ref().unwrap();
        assert_eq!(p.legs_started, p.waypoints - 1, "every leg is sailed");
        let long: Vec<&LegSummary> = p
            .legs
            .iter()
            .filter(|l| l.end_time - l.start_time > 150.0)
            .collect();
        assert_eq!(long.len(), 9, "the nine survey legs");
        for l in &long {
            assert!(l.max_abs_cross_track_settled.unwrap() < 1.0, "{l:?}");
            assert!(l.max_abs_depth_error_settled.unwrap() < 0.3, "{l:?}");
        }
        // the current pushes it off the track while it turns: the turns are not free
        assert!(p.legs.iter().any(|l| l.max_abs_cross_track > 2.0), "{p:?}");
        // the last leg is followed to the end: it reaches the last waypoint's x
        let last = run.rows.last().unwrap();
        assert!(last[0] > 390.0 && (last[1] - 320.0).abs() < 2.0, "{last:?}");
    }

    #[test]
    fn integral_sliding_mode_settles_the_heading_step_without_the_pids_slow_tail() {
        let ismc =
            simulate(&ActuatedScenario::load("remus100-heading-step-ismc").unwrap()).unwrap();
        let pid = simulate(&ActuatedScenario::load("remus100-heading-step").unwrap()).unwrap();
        let (a, b) = (&ismc.summary, &pid.summary);
        assert_eq!(a.controller, "remus100_ismc");
        let settled = a.max_heading_error_settled.unwrap().abs();
        assert!(settled < 0.1f64.to_radians(), "{a:?}");
        assert!(
            settled < 0.1 * b.max_heading_error_settled.unwrap().abs(),
            "{b:?}"
        );
        assert!(a.max_depth_error_settled.unwrap().abs() < 0.01, "{a:?}");
    }

    #[test]
    fn the_sampled_loop_approaches_the_continuous_one_as_the_period_shrinks() {
        let s = ActuatedScenario::load("remus100-heading-step").unwrap();
        let continuous = simulate(&s).unwrap();
        let end = |r: &ClosedLoopRun| r.rows.last().unwrap()[5];
        let gap = |p: f64| (end(&simulate_sampled(&s, p).unwrap()) - end(&continuous)).abs();
        let (coarse, fine) = (gap(0.1), gap(0.01));
        assert!(fine < coarse && fine < 1e-3, "{coarse} {fine}");
        let r = simulate_sampled(&s, 0.01).unwrap();
        assert_eq!(r.rows.len(), continuous.rows.len());
        assert!(r.summary.max_heading_error_settled.unwrap().abs() < 2f64.to_radians());
        // a period that is not a whole number of steps is refused, naming the field
        let e = simulate_sampled(&s, 0.015).unwrap_err().to_string();
        assert!(e.contains("period"), "{e}");
    }

    #[test]
    fn without_the_crab_angle_estimate_the_current_pushes_it_off_the_track() {
        // ALOS with γ = 0 is plain LOS: the current's crab angle is not compensated
        let text = ActuatedScenario::builtin_text("remus100-lawnmower");
        let controller = super::super::controller::BUILTIN[1]
            .1
            .replace("gamma_h = 0.002", "gamma_h = 0.0");
        let dir = std::env::temp_dir().join(format!("auv-los-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("los.toml");
        std::fs::write(&file, controller).unwrap();
        let t = text.replace(
            "controller = \"remus100-alos\"",
            &format!("controller = {:?}", file.display().to_string()),
        );
        let s = ActuatedScenario::from_str(&t, "lawnmower-los.toml").unwrap();
        assert!(!s.controller.is_compiled(), "an edited file is interpreted");
        let run = simulate(&s).unwrap();
        let worst = run
            .summary
            .path
            .unwrap()
            .max_abs_cross_track_settled
            .unwrap();
        assert!(worst > 1.0, "plain LOS: {worst}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_waypoints_name_the_field() {
        let text = ActuatedScenario::builtin_text("remus100-lawnmower");
        let field = |t: &str| match ActuatedScenario::from_str(t, "s.toml") {
            Err(SimError::Scenario { field, .. }) => field,
            other => panic!("expected a scenario error, got {other:?}"),
        };
        let start = text.find("waypoints = [").unwrap();
        let one = format!("{}waypoints = [[0.0, 0.0, 10.0]]\n", &text[..start]);
        assert_eq!(field(&one), "guidance.waypoints");
        assert_eq!(
            field(&text.replacen("[400.0, 0.0, 10.0]", "[400.0, 0.0]", 1)),
            "guidance.waypoints[1]"
        );
        assert_eq!(
            field(&text.replacen("[400.0, 0.0, 10.0]", "[0.0, 0.0, 12.0]", 1)),
            "guidance.waypoints[1]"
        );
        let without = &text[..text.find("[guidance]").unwrap()];
        assert_eq!(field(without), "guidance.waypoints");
        assert_eq!(
            field(&text.replacen("n_ref = 1200.0", "n_ref = 1200.0\nx_k = 3.0", 1)),
            "references.x_k"
        );
        let unguided =
            BUILTIN[0].1.to_string() + "\n[guidance]\nwaypoints = [[0.0, 0.0], [1.0, 0.0]]\n";
        assert_eq!(field(&unguided), "guidance");
    }

    #[test]
    fn bad_scenarios_name_the_field() {
        let text = BUILTIN[0].1;
        let field = |t: &str| match ActuatedScenario::from_str(t, "s.toml") {
            Err(SimError::Scenario { field, .. }) => field,
            other => panic!("expected a scenario error, got {other:?}"),
        };
        assert_eq!(
            field(&text.replacen("z_ref", "z_rfe", 1)),
            "references.z_rfe"
        );
        assert_eq!(
            field(&text.replacen("duration = ", "duraton = ", 1)),
            "duraton"
        );
        assert_eq!(
            field(&text.replacen(
                "controller = \"remus100-autopilot\"",
                "controller = \"none\"",
                1
            )),
            "controller"
        );
    }
}
