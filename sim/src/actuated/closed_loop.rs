//! Closed loops of an actuated vehicle and a controller file: the scenario (TOML, serde),
//! the run (RK4 over the plant, its actuators' lags and the controller's states), its
//! tracking and actuator summary, and its files (`timeseries.csv`, `summary.json`,
//! written atomically).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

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
        "remus100-heading-step",
        include_str!("../../scenarios/remus100-heading-step.toml"),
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
}

/// `[certificate]`: a box over some of the closed loop's states (by name: the plant's
/// states, its inputs' positions, `controller.NAME`); every other state is held at its
/// value at `t = 0`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// `name = [lo, hi]` for each state of the box.
    pub states: BTreeMap<String, [f64; 2]>,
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
    /// The references, in the controller's order.
    pub references: Vec<f64>,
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
        let table =
            crate::scenario::parse_toml(text).map_err(|m| field_err(file, "(syntax)", m))?;
        let spec: ActuatedScenarioSpec =
            crate::scenario::spec::typed(toml::Value::Table(table), file, "")?;
        let mut plant = ActuatedPlant::load(&spec.model)
            .map_err(|e| field_err(file, "model", e.to_string()))?;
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
        let controller = Controller::load(&spec.controller, &plant)
            .map_err(|e| field_err(file, "controller", e.to_string()))?;
        let references = references(file, &spec, &controller)?;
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
            step,
            output_interval,
            settle_time,
        })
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

    /// The rate of the flat state, and the commands.
    fn rate(&self, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = self.plant.input_names().len();
        let (commands, own_rates) = self
            .controller
            .laws(&x[..12], &self.references, &x[12 + n..]);
        let s = ActuatedState::from_flat(&x[..12 + n]);
        let (f, lag) = self.plant.rate(&s, &commands);
        let mut dx: Vec<f64> = f.to_vec();
        dx.extend(lag);
        dx.extend(own_rates);
        (dx, commands)
    }
}

/// The references the controller needs, each given once, none extra.
fn references(
    file: &str,
    spec: &ActuatedScenarioSpec,
    controller: &Controller,
) -> Result<Vec<f64>, SimError> {
    let names = controller.reference_names();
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
        .map(|n| match spec.references.get(n) {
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
    /// What the run shows.
    pub summary: ActuatedSummary,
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
    /// Wall seconds of the run (timing field).
    pub wall_seconds: f64,
}

/// Run the closed loop by RK4 at the scenario's step. A state that stops being finite is
/// [`SimError::NonFinite`] at its time.
pub fn simulate(s: &ActuatedScenario) -> Result<ClosedLoopRun, SimError> {
    let start = std::time::Instant::now();
    let steps = (s.spec.duration / s.step).round() as usize;
    let every = ((s.output_interval / s.step).round() as usize).max(1);
    let mut x = s.initial_state();
    let mut time = Vec::new();
    let mut rows = Vec::new();
    let record = |t: f64, x: &[f64], time: &mut Vec<f64>, rows: &mut Vec<Vec<f64>>| {
        let (_, commands) = s.rate(x);
        time.push(t);
        rows.push(x.iter().chain(&commands).copied().collect());
    };
    record(0.0, &x, &mut time, &mut rows);
    for k in 1..=steps {
        x = rk4(&x, s.step, |y| s.rate(y).0);
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            let time = k as f64 * s.step;
            return Err(SimError::NonFinite { time, index });
        }
        if k % every == 0 || k == steps {
            record(k as f64 * s.step, &x, &mut time, &mut rows);
        }
    }
    let columns = columns(s);
    let summary = summarise(s, &columns, &time, &rows, start.elapsed().as_secs_f64());
    Ok(ClosedLoopRun {
        columns,
        time,
        rows,
        summary,
    })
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
        let mut csv = String::from("t");
        for c in &self.columns {
            csv.push(',');
            csv.push_str(c);
        }
        csv.push('\n');
        for (t, row) in self.time.iter().zip(&self.rows) {
            write_f64(&mut csv, *t);
            for x in row {
                csv.push(',');
                write_f64(&mut csv, *x);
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
        let s = &self.summary;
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
