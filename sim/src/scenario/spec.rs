//! The scenario file's fields as typed data (serde): what scenario files, a sweep plan's
//! `[scenario]` and its samples, and the excitation design read, edit and write. Every
//! field is optional, so one type is both a whole scenario and an override of one:
//! [`ScenarioSpec::merge`] applies an override as `base = …` does, and
//! [`crate::Scenario::from_spec`] checks the result (the checks that need the model,
//! such as parameter names and vector lengths, are made there, each naming its field).

use std::collections::BTreeMap;

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use toml::{Table, Value};

use super::{ControllerKind, Parameterisation};
use crate::SimError;

/// A scenario as written: every field of a scenario file, each optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// A built-in scenario this one starts from (resolved by [`ScenarioSpec::resolve`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// Scenario name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Free text.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// A compiled model's name or a model file (default `remus`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// Which controller closes the loop.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerKind>,
    /// The desired trajectory: a built-in's name or expressions in `t`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<TrajectoryField>,
    /// Simulated time [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Output interval [s] (default 0.01).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub output_interval: Option<f64>,
    /// Largest number of output rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_output_rows: Option<f64>,
    /// Θ_c, the earth-fixed current (six numbers, or one for all).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<Numbers>,
    /// Margin (rad) to `θ = ±π/2`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub singularity_margin: Option<f64>,
    /// `[plant]`: the plant's parameters where they differ from the model file's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<BTreeMap<String, f64>>,
    /// `[design]`: the parameters the ideal controller was designed with, where they
    /// differ from the plant's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub design: Option<BTreeMap<String, f64>>,
    /// `[sensor_noise]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_noise: Option<SensorNoiseSpec>,
    /// `[actuators]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuators: Option<ActuatorsSpec>,
    /// `[initial]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial: Option<InitialSpec>,
    /// `[gains]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains: Option<GainsSpec>,
    /// `[adaptive]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<AdaptiveSpec>,
    /// `[integrator]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorSpec>,
    /// `[metrics]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<MetricsSpec>,
}

/// `[sensor_noise]` as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoiseSpec {
    /// Samples per second.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Standard deviations on `η`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta_std: Option<Numbers>,
    /// Standard deviations on `v`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nu_std: Option<Numbers>,
    /// Seed of the noise sequence (a TOML integer, so below 2⁶³).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// `[actuators]` as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorsSpec {
    /// Factor on every actuator's command limits.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit_scale: Option<f64>,
}

/// `[initial]` as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// `η(0)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta: Option<Numbers>,
    /// `v(0)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nu: Option<Numbers>,
    /// `θ̂(0)` (adaptive controller).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_hat: Option<Numbers>,
}

/// `[gains]` as written: the diagonals of `K_p` and `K_D`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsSpec {
    /// `K_p`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kp: Option<Numbers>,
    /// `K_D`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kd: Option<Numbers>,
}

/// `[adaptive]` as written (eqs (38)-(43)).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveSpec {
    /// How the law is parameterised (default `full`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parameterisation: Option<Parameterisation>,
    /// Diagonal of `Γ`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<Numbers>,
    /// Diagonal of `K_θ`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub k_theta: Option<Numbers>,
    /// Memory `ε_m`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eps_m: Option<f64>,
    /// Filter gain `λ_f`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda_f: Option<f64>,
}

/// `[integrator]` as written; which settings apply depends on `method` (checked by
/// [`crate::Scenario::from_spec`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorSpec {
    /// `radau5` (default), `rosenbrock`, `rodas4` or `rk4`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    /// Relative tolerance (adaptive methods).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Absolute tolerance (adaptive methods).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub atol: Option<f64>,
    /// Largest step (adaptive methods).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_step: Option<f64>,
    /// Steps between Jacobian updates (Rosenbrock methods).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jacobian_refresh: Option<f64>,
    /// Fixed step (`rk4`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
    /// Most steps a run may take.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<f64>,
    /// Most right-hand-side evaluations a run may take.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_rhs_evaluations: Option<f64>,
}

/// `[metrics]` as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsSpec {
    /// Start of the window on which tracking errors are judged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settle_time: Option<f64>,
}

/// `trajectory`: a built-in's name, or a table of expressions.
#[derive(Clone, Debug, PartialEq)]
pub enum TrajectoryField {
    /// A built-in trajectory (`helix`).
    Builtin(String),
    /// `η_d(t)` as expressions.
    Table(TrajectoryTable),
}

/// A trajectory given in the scenario (the form of a trajectory file, with its
/// `definitions` inside).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryTable {
    /// Name (a lower-case identifier; default `custom`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Free text.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// `η_d(t)`: six expressions in `t` and the definitions.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta_d: Option<Vec<Expression>>,
    /// Named expressions `eta_d` may use.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub definitions: Option<BTreeMap<String, Expression>>,
    /// `A sin(ω t)` terms added to axes of `η_d` (what an excitation design adds).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sinusoids: Option<Vec<Sinusoid>>,
}

/// `A sin(ω t)` added to axis `axis` of `η_d`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sinusoid {
    /// Index into `η_d` (0 = x … 5 = ψ).
    pub axis: usize,
    /// Amplitude `A` (m or rad).
    pub amplitude: f64,
    /// Angular frequency `ω` [rad/s].
    pub omega: f64,
}

/// One expression of `t` as written: text, or a number.
#[derive(Clone, Debug, PartialEq)]
pub enum Expression {
    /// An expression such as `"0.5*t"`.
    Text(String),
    /// A whole number.
    Integer(i64),
    /// A number.
    Float(f64),
}

/// A vector field as written: one number (that number for every entry) or a list.
#[derive(Clone, Debug, PartialEq)]
pub enum Numbers {
    /// One number for every entry.
    One(f64),
    /// One number per entry.
    List(Vec<f64>),
}

impl Numbers {
    /// The list, `n` long (one number repeated), or `None` when its length is not `n`.
    pub fn of_length(&self, n: usize) -> Option<Vec<f64>> {
        match self {
            Numbers::One(x) => Some(vec![*x; n]),
            Numbers::List(v) => (v.len() == n).then(|| v.clone()),
        }
    }

    /// Six numbers.
    pub fn six(&self) -> Option<[f64; 6]> {
        self.of_length(6).map(|v| std::array::from_fn(|i| v[i]))
    }
}

impl Expression {
    /// As a TOML value.
    fn value(&self) -> Value {
        match self {
            Expression::Text(s) => Value::String(s.clone()),
            Expression::Integer(i) => Value::Integer(*i),
            Expression::Float(x) => Value::Float(*x),
        }
    }

    /// As written in TOML (text quoted).
    pub fn written(&self) -> String {
        self.value().to_string()
    }
}

impl TrajectoryTable {
    /// A trajectory file's text (`[trajectory]` with `name`, `eta_d`; `[definitions]`)
    /// as a table.
    pub fn from_file_text(text: &str, file: &str) -> Result<TrajectoryTable, SimError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            trajectory: TrajectoryTable,
            definitions: Option<BTreeMap<String, Expression>>,
        }
        let table = super::parse_toml(text).map_err(|m| scenario_error(file, "(syntax)", m))?;
        let f: File = typed(Value::Table(table), file, "")?;
        Ok(TrajectoryTable {
            definitions: f.definitions.or(f.trajectory.definitions),
            ..f.trajectory
        })
    }

    /// The trajectory file it is (what [`codegen::Trajectory::from_str`] reads).
    pub fn file_text(&self) -> Result<String, SimError> {
        let mut meta = Table::new();
        meta.insert(
            "name".into(),
            Value::String(self.name.clone().unwrap_or_else(|| "custom".into())),
        );
        if let Some(d) = &self.description {
            meta.insert("description".into(), Value::String(d.clone()));
        }
        if let Some(e) = &self.eta_d {
            meta.insert(
                "eta_d".into(),
                Value::Array(e.iter().map(Expression::value).collect()),
            );
        }
        if let Some(s) = &self.sinusoids {
            meta.insert("sinusoids".into(), to_value(s)?);
        }
        let mut doc = Table::new();
        doc.insert("trajectory".into(), Value::Table(meta));
        if let Some(d) = &self.definitions {
            let defs = d.iter().map(|(k, e)| (k.clone(), e.value())).collect();
            doc.insert("definitions".into(), Value::Table(defs));
        }
        toml::to_string(&doc)
            .map_err(|e| scenario_error("(trajectory)", "trajectory", e.to_string()))
    }
}

/// `value` as a TOML value.
fn to_value<T: Serialize>(value: &T) -> Result<Value, SimError> {
    Value::try_from(value).map_err(|e| scenario_error("(scenario)", "(fields)", e.to_string()))
}

/// A scenario error naming the file and the field.
pub(crate) fn scenario_error(file: &str, field: &str, message: impl Into<String>) -> SimError {
    SimError::Scenario {
        file: file.to_string(),
        field: field.to_string(),
        message: message.into(),
    }
}

/// Read a TOML value as `T`; an error names the field by its dotted path (after
/// `prefix`).
pub fn typed<T: for<'de> Deserialize<'de>>(
    value: Value,
    file: &str,
    prefix: &str,
) -> Result<T, SimError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = match (prefix.is_empty(), path.as_str()) {
            (true, ".") => "(fields)".to_string(),
            (false, ".") => prefix.trim_end_matches('.').to_string(),
            (_, p) => format!("{prefix}{p}"),
        };
        scenario_error(file, &field, e.into_inner().message().trim().to_string())
    })
}

impl ScenarioSpec {
    /// Scenario text as typed fields, `base = …` not yet resolved; `file` names it in
    /// errors.
    pub fn parse(text: &str, file: &str) -> Result<ScenarioSpec, SimError> {
        let table = super::parse_toml(text).map_err(|m| scenario_error(file, "(syntax)", m))?;
        ScenarioSpec::from_table(table, file, "")
    }

    /// A table of scenario fields as typed fields; errors name the field after `prefix`
    /// (a plan's `[scenario]` is read with `prefix = "scenario."`).
    pub fn from_table(table: Table, file: &str, prefix: &str) -> Result<ScenarioSpec, SimError> {
        typed(Value::Table(table), file, prefix)
    }

    /// Scenario text with `base = …` resolved: the fields merged over the built-in named.
    pub fn resolve(text: &str, file: &str) -> Result<ScenarioSpec, SimError> {
        ScenarioSpec::parse(text, file)?.resolved(file)
    }

    /// This spec with `base = …` resolved.
    pub fn resolved(mut self, file: &str) -> Result<ScenarioSpec, SimError> {
        let Some(b) = self.base.take() else {
            return Ok(self);
        };
        let Some((_, btext)) = super::BUILTIN.iter().find(|(n, _)| *n == b) else {
            return Err(scenario_error(
                file,
                "base",
                format!("`{b}` is not a built-in scenario"),
            ));
        };
        let mut merged = ScenarioSpec::parse(btext, &b)?;
        merged.merge(self);
        Ok(merged)
    }

    /// The fields as a TOML table (keys sorted).
    pub fn to_table(&self) -> Result<Table, SimError> {
        match to_value(self)? {
            Value::Table(t) => Ok(t),
            _ => Err(scenario_error("(scenario)", "(fields)", "not a table")),
        }
    }

    /// The fields as scenario text (keys sorted), read back to the same spec.
    pub fn to_toml(&self) -> Result<String, SimError> {
        toml::to_string(&self.to_table()?)
            .map_err(|e| scenario_error("(scenario)", "(fields)", e.to_string()))
    }

    /// Apply the override `over` as `base = …` does: tables merge field by field, any
    /// other value is replaced; another integrator `method` drops the base's settings of
    /// its own method (its work budget stays); a shorter `duration` without its own
    /// `metrics.settle_time` drops an inherited window that no longer fits.
    pub fn merge(&mut self, over: ScenarioSpec) {
        let user_settle = over
            .metrics
            .as_ref()
            .is_some_and(|m| m.settle_time.is_some());
        if let (Some(m), Some(bi)) = (
            over.integrator.as_ref().and_then(|i| i.method.as_ref()),
            self.integrator.as_mut(),
        ) && bi.method.as_ref() != Some(m)
        {
            *bi = IntegratorSpec {
                max_steps: bi.max_steps,
                max_rhs_evaluations: bi.max_rhs_evaluations,
                ..IntegratorSpec::default()
            };
        }
        let user_duration = over.duration;
        self.merge_fields(over);
        if !user_settle
            && let (Some(d), Some(m)) = (user_duration, self.metrics.as_mut())
            && m.settle_time.is_some_and(|st| st >= d)
        {
            m.settle_time = None;
        }
    }

    fn merge_fields(&mut self, o: ScenarioSpec) {
        replace(&mut self.base, o.base);
        replace(&mut self.name, o.name);
        replace(&mut self.description, o.description);
        replace(&mut self.model, o.model);
        replace(&mut self.controller, o.controller);
        merge_opt(&mut self.trajectory, o.trajectory);
        replace(&mut self.duration, o.duration);
        replace(&mut self.output_interval, o.output_interval);
        replace(&mut self.max_output_rows, o.max_output_rows);
        replace(&mut self.disturbance, o.disturbance);
        replace(&mut self.singularity_margin, o.singularity_margin);
        merge_opt(&mut self.plant, o.plant);
        merge_opt(&mut self.design, o.design);
        merge_opt(&mut self.sensor_noise, o.sensor_noise);
        merge_opt(&mut self.actuators, o.actuators);
        merge_opt(&mut self.initial, o.initial);
        merge_opt(&mut self.gains, o.gains);
        merge_opt(&mut self.adaptive, o.adaptive);
        merge_opt(&mut self.integrator, o.integrator);
        merge_opt(&mut self.metrics, o.metrics);
    }
}

/// Merging an override into a table of fields.
trait Merge {
    fn merge_from(&mut self, over: Self);
}

fn replace<T>(base: &mut Option<T>, over: Option<T>) {
    if over.is_some() {
        *base = over;
    }
}

fn merge_opt<T: Merge>(base: &mut Option<T>, over: Option<T>) {
    match (base.as_mut(), over) {
        (Some(b), Some(o)) => b.merge_from(o),
        (None, Some(o)) => *base = Some(o),
        (_, None) => {}
    }
}

impl<V> Merge for BTreeMap<String, V> {
    fn merge_from(&mut self, over: Self) {
        self.extend(over);
    }
}

impl Merge for TrajectoryField {
    fn merge_from(&mut self, over: Self) {
        match (self, over) {
            (TrajectoryField::Table(b), TrajectoryField::Table(o)) => {
                replace(&mut b.name, o.name);
                replace(&mut b.description, o.description);
                replace(&mut b.eta_d, o.eta_d);
                merge_opt(&mut b.definitions, o.definitions);
                replace(&mut b.sinusoids, o.sinusoids);
            }
            (b, o) => *b = o,
        }
    }
}

impl Merge for SensorNoiseSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.rate, o.rate);
        replace(&mut self.eta_std, o.eta_std);
        replace(&mut self.nu_std, o.nu_std);
        replace(&mut self.seed, o.seed);
    }
}

impl Merge for ActuatorsSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.limit_scale, o.limit_scale);
    }
}

impl Merge for InitialSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.eta, o.eta);
        replace(&mut self.nu, o.nu);
        replace(&mut self.theta_hat, o.theta_hat);
    }
}

impl Merge for GainsSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.kp, o.kp);
        replace(&mut self.kd, o.kd);
    }
}

impl Merge for AdaptiveSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.parameterisation, o.parameterisation);
        replace(&mut self.gamma, o.gamma);
        replace(&mut self.k_theta, o.k_theta);
        replace(&mut self.eps_m, o.eps_m);
        replace(&mut self.lambda_f, o.lambda_f);
    }
}

impl Merge for IntegratorSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.method, o.method);
        replace(&mut self.rtol, o.rtol);
        replace(&mut self.atol, o.atol);
        replace(&mut self.max_step, o.max_step);
        replace(&mut self.jacobian_refresh, o.jacobian_refresh);
        replace(&mut self.step, o.step);
        replace(&mut self.max_steps, o.max_steps);
        replace(&mut self.max_rhs_evaluations, o.max_rhs_evaluations);
    }
}

impl Merge for MetricsSpec {
    fn merge_from(&mut self, o: Self) {
        replace(&mut self.settle_time, o.settle_time);
    }
}

impl Serialize for Numbers {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Numbers::One(x) => s.serialize_f64(*x),
            Numbers::List(v) => v.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Numbers {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Numbers;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or a list of numbers")
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<Numbers, E> {
                Ok(Numbers::One(x as f64))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<Numbers, E> {
                Ok(Numbers::One(x as f64))
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<Numbers, E> {
                Ok(Numbers::One(x))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Numbers, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(Numbers::List(v))
            }
        }
        d.deserialize_any(V)
    }
}

impl Serialize for Expression {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Expression::Text(t) => s.serialize_str(t),
            Expression::Integer(i) => s.serialize_i64(*i),
            Expression::Float(x) => s.serialize_f64(*x),
        }
    }
}

impl<'de> Deserialize<'de> for Expression {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Expression;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an expression in t (a string) or a number")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Expression, E> {
                Ok(Expression::Text(s.to_string()))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<Expression, E> {
                Ok(Expression::Integer(x))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<Expression, E> {
                i64::try_from(x)
                    .map(Expression::Integer)
                    .map_err(|_| E::custom("number too large"))
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<Expression, E> {
                Ok(Expression::Float(x))
            }
        }
        d.deserialize_any(V)
    }
}

impl Serialize for TrajectoryField {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            TrajectoryField::Builtin(name) => s.serialize_str(name),
            TrajectoryField::Table(t) => t.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for TrajectoryField {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = TrajectoryField;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a built-in name or a table")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<TrajectoryField, E> {
                Ok(TrajectoryField::Builtin(s.to_string()))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<TrajectoryField, A::Error> {
                TrajectoryTable::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(TrajectoryField::Table)
            }
        }
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_field(text: &str) -> (String, String) {
        match ScenarioSpec::parse(text, "my.toml") {
            Err(SimError::Scenario { field, message, .. }) => (field, message),
            other => panic!("expected an error, got {other:?}"),
        }
    }

    #[test]
    fn a_field_of_the_wrong_type_is_named_by_its_path() {
        assert_eq!(error_field("dration = 3\n").0, "dration");
        assert_eq!(error_field("[gains]\nkd = [1, \"x\"]\n").0, "gains.kd[1]");
        assert_eq!(error_field("[gains]\nkx = 1\n").0, "gains.kx");
        assert_eq!(error_field("duration = \"long\"\n").0, "duration");
        let (f, m) = error_field("[trajectory]\neta_d = 3\n");
        assert_eq!(f, "trajectory.eta_d");
        assert!(m.contains("sequence"), "{m}");
        assert_eq!(
            error_field("[sensor_noise]\nseed = -1\n").0,
            "sensor_noise.seed"
        );
        assert_eq!(error_field("controller = \"pid\"\n").0, "controller");
    }

    #[test]
    fn every_builtin_reads_and_writes_back_to_the_same_spec() {
        for (name, text) in super::super::BUILTIN {
            let spec = ScenarioSpec::resolve(text, name).unwrap();
            let again = ScenarioSpec::parse(&spec.to_toml().unwrap(), name).unwrap();
            assert_eq!(again, spec, "{name}");
        }
    }

    #[test]
    fn an_override_merges_tables_and_drops_what_no_longer_applies() {
        let mut base = ScenarioSpec::parse(
            "duration = 100\n[metrics]\nsettle_time = 60\n[integrator]\nmethod = \"radau5\"\nrtol = 1e-6\nmax_steps = 10\n[gains]\nkp = 1\nkd = 2\n",
            "b.toml",
        )
        .unwrap();
        let over = ScenarioSpec::parse(
            "duration = 10\n[integrator]\nmethod = \"rk4\"\n[gains]\nkd = [1, 2, 3, 4, 5, 6]\n",
            "o.toml",
        )
        .unwrap();
        base.merge(over);
        assert_eq!(base.duration, Some(10.0));
        assert_eq!(base.metrics.as_ref().unwrap().settle_time, None);
        let i = base.integrator.as_ref().unwrap();
        assert_eq!(
            (i.method.as_deref(), i.rtol, i.max_steps),
            (Some("rk4"), None, Some(10.0))
        );
        let g = base.gains.as_ref().unwrap();
        assert_eq!(g.kp, Some(Numbers::One(1.0)));
        assert_eq!(
            g.kd.as_ref().unwrap().six(),
            Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        );
    }
}
