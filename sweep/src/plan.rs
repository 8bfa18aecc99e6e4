//! Sweep plans (TOML): a base scenario, what varies between samples (plant parameters,
//! initial state, current, actuator limits, the sensor-noise seed, gain grids), how
//! many samples and one seed; and the scenario of sample `k`, built only from
//! `(plan, k)`.
//!
//! Sample `k` is grid point `g = k / samples` and replicate `r = k mod samples`. Its
//! random draws come from ChaCha8 stream `r` of the plan's seed, in plan order, so the
//! same replicate meets the same plant at every grid point (common random numbers:
//! differences between gain settings are not drowned by differences between plants),
//! and nothing depends on which thread or shard runs it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use toml::{Table, Value};

use super::SweepError;
use sim::Scenario;
use sim::run::AXES;
use sim::scenario::spec::Numbers;
use sim::scenario::{LoadedModels, ScenarioSpec, number, parse_toml};

/// Velocity axis names, for column names.
const VELOCITY_AXES: [&str; 6] = ["u", "v", "w", "p", "q", "r"];

/// A distribution of the offset from a base value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Spread {
    /// Gaussian with this standard deviation.
    Normal(f64),
    /// Uniform on `[−w, w]`.
    Uniform(f64),
}

impl Spread {
    fn draw(self, rng: &mut ChaCha8Rng) -> f64 {
        match self {
            Spread::Normal(s) => {
                let z: f64 = StandardNormal.sample(rng);
                s * z
            }
            Spread::Uniform(w) => w * Uniform::new_inclusive(-1.0, 1.0).sample(rng),
        }
    }
}

/// What one varied quantity sets in the sample's scenario.
#[derive(Clone, Debug, PartialEq)]
enum Target {
    /// `[plant] NAME` (and, for the ideal controller, `[design] NAME` = the base value,
    /// so the controller keeps the parameters it was designed with).
    Plant(String),
    /// `initial.eta[i]`.
    Eta(usize),
    /// `initial.nu[i]`.
    Nu(usize),
    /// `disturbance[i]`.
    Disturbance(usize),
    /// `actuators.limit_scale`.
    LimitScale,
}

/// One varied scalar: its column name, the base value and the spread of its offset.
#[derive(Clone, Debug, PartialEq)]
pub struct Varied {
    /// Column name in the results (`plant.m11`, `initial.eta.x`, …).
    pub column: String,
    target: Target,
    /// The base scenario's value.
    pub base: f64,
    /// Offset distribution (already multiplied by the base value when relative).
    spread: Spread,
    /// Draws shared within a group: index of the group's first member (whose draw, as a
    /// fraction of its spread, moves every member).
    shared_with: Option<usize>,
}

impl Varied {
    /// The plant parameter this varies (`[plant] NAME`), if it varies one.
    pub fn plant_parameter(&self) -> Option<&str> {
        match &self.target {
            Target::Plant(name) => Some(name),
            _ => None,
        }
    }

    /// The component `i` of the current `disturbance[i]` (Θ_c, eq 20) this varies, if any.
    pub fn disturbance_component(&self) -> Option<usize> {
        match self.target {
            Target::Disturbance(i) => Some(i),
            _ => None,
        }
    }

    /// The half-width of the offset when it is uniform (`None`: normal, so no box holds
    /// every draw).
    pub fn uniform_half_width(&self) -> Option<f64> {
        match self.spread {
            Spread::Uniform(w) => Some(w.abs()),
            Spread::Normal(_) => None,
        }
    }
}

/// One axis of the gain grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridAxis {
    /// Dotted scenario field (`gains.kd`, `adaptive.gamma`, …).
    pub field: String,
    /// Scale factors on the base value, or values that replace it.
    points: GridPoints,
}

#[derive(Clone, Debug, PartialEq)]
enum GridPoints {
    Scale(Vec<f64>),
    Values(Vec<Value>),
}

impl GridAxis {
    fn len(&self) -> usize {
        match &self.points {
            GridPoints::Scale(v) => v.len(),
            GridPoints::Values(v) => v.len(),
        }
    }

    /// The column value of point `i`: the scale factor, or the point's index.
    fn column_value(&self, i: usize) -> f64 {
        match &self.points {
            GridPoints::Scale(v) => v[i],
            GridPoints::Values(_) => i as f64,
        }
    }

    /// Column name in the results.
    pub fn column(&self) -> String {
        match &self.points {
            GridPoints::Scale(_) => format!("grid.{}.scale", self.field),
            GridPoints::Values(_) => format!("grid.{}.index", self.field),
        }
    }
}

/// Thresholds of the per-sample metrics.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MetricSettings {
    /// A run has converged once `|η₁ − η₁d|` stays below this [m].
    pub convergence_tolerance: f64,
    /// A run whose `|η₁ − η₁d|` exceeds this [m] is stopped as diverged.
    pub divergence_bound: f64,
}

/// A checked sweep plan.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Plan name.
    pub name: String,
    /// The plan's text.
    pub text: String,
    /// The base scenario, resolved (no `base =`), as TOML text.
    pub base_text: String,
    /// SHA-256 of the plan text and the resolved base: the identity every shard checks.
    pub hash: String,
    /// Samples per grid point.
    pub samples: usize,
    /// The plan's seed.
    pub seed: u64,
    /// Varied scalars, in draw order.
    pub varied: Vec<Varied>,
    /// Gain grid axes (Cartesian product).
    pub grid: Vec<GridAxis>,
    /// Metric thresholds.
    pub metrics: MetricSettings,
    /// Where the plan came from (errors name it).
    pub file: String,
    /// The resolved base scenario's fields.
    base_spec: ScenarioSpec,
    /// The fields of each grid point (the base with the grid's values), built and
    /// checked once when the plan loads; a sample adds its draws to its point's.
    grid_specs: Vec<ScenarioSpec>,
    /// The base scenario itself.
    base: Scenario,
    /// The base's model, loaded once and shared by every sample.
    models: LoadedModels,
}

/// The scenario of one sample and the values that describe it.
#[derive(Clone, Debug)]
pub struct SampleSpec {
    /// Sample index.
    pub index: usize,
    /// Grid point.
    pub grid_point: usize,
    /// Replicate within the grid point.
    pub replicate: usize,
    /// The varied values, in [`Plan::varied`] order, then one per grid axis.
    pub values: Vec<f64>,
    /// Seed of the sensor noise (when the scenario has `[sensor_noise]`).
    pub noise_seed: Option<u64>,
    /// The sample's scenario fields (resolved).
    pub spec: ScenarioSpec,
    /// The plan's loaded models (the sample's model is not loaded again).
    models: LoadedModels,
}

impl SampleSpec {
    /// The sample's scenario as TOML text (`auv simulate` runs it as it is).
    pub fn scenario_text(&self) -> Result<String, SweepError> {
        Ok(self.spec.to_toml()?)
    }

    /// The sample's scenario; `file` names it in errors.
    pub fn scenario(&self, file: &str) -> Result<Scenario, sim::SimError> {
        Scenario::from_spec(self.spec.clone(), "", file, &self.models)
    }
}

fn plan_err(file: &str, field: &str, message: impl Into<String>) -> SweepError {
    SweepError::Plan {
        file: file.to_string(),
        field: field.to_string(),
        message: message.into(),
    }
}

impl Plan {
    /// Load a plan file; a `base` that is not a built-in scenario is a scenario file,
    /// relative to the plan's folder.
    pub fn load(path: &std::path::Path) -> Result<Plan, SweepError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SweepError::Io {
            path: file.clone(),
            message: e.to_string(),
        })?;
        let table: Table = parse(&text, &file)?;
        let base = match table.get("base") {
            Some(Value::String(b)) => b.clone(),
            Some(_) => return Err(plan_err(&file, "base", "expected a scenario name or file")),
            None => return Err(plan_err(&file, "base", "missing")),
        };
        let base_text = if sim::scenario::BUILTIN.iter().any(|(n, _)| *n == base) {
            format!("base = \"{base}\"\n")
        } else {
            let p = path
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join(&base);
            std::fs::read_to_string(&p)
                .map_err(|e| plan_err(&file, "base", format!("{}: {e}", p.display())))?
        };
        let resolved = ScenarioSpec::resolve(&base_text, &base)?;
        Plan::from_parts(&text, &resolved, &file)
    }

    /// A plan from its text and its base scenario's resolved fields (what a sweep's
    /// folder keeps: `plan.toml` and `base.toml`).
    pub fn from_parts(text: &str, base: &ScenarioSpec, file: &str) -> Result<Plan, SweepError> {
        let mut t: Table = parse(text, file)?;
        t.remove("base");
        let name = match t.remove("name") {
            None => "sweep".to_string(),
            Some(Value::String(s)) => s,
            Some(_) => return Err(plan_err(file, "name", "expected a string")),
        };
        let samples = match t.remove("samples") {
            Some(Value::Integer(n)) if (1..=100_000_000).contains(&n) => n as usize,
            Some(v) => {
                return Err(plan_err(
                    file,
                    "samples",
                    format!("{v}: expected a whole number of samples ≥ 1"),
                ));
            }
            None => return Err(plan_err(file, "samples", "missing")),
        };
        let seed = match t.remove("seed") {
            Some(Value::Integer(n)) if n >= 0 => n as u64,
            Some(v) => {
                return Err(plan_err(
                    file,
                    "seed",
                    format!("{v}: expected a whole number ≥ 0"),
                ));
            }
            None => return Err(plan_err(file, "seed", "missing")),
        };
        let mut base_spec = base.clone();
        if let Some(over) = t.remove("scenario") {
            let Value::Table(over) = over else {
                return Err(plan_err(
                    file,
                    "scenario",
                    "expected a table of scenario fields",
                ));
            };
            // as for a scenario file over its built-in
            base_spec.merge(ScenarioSpec::from_table(over, file, "scenario.")?);
        }
        let base_text = base_spec.to_toml()?;
        let base = Scenario::from_spec(
            base_spec.clone(),
            &base_text,
            file,
            &LoadedModels::default(),
        )?;
        let metrics = metric_settings(&mut t, file)?;
        let mut varied = Vec::new();
        if let Some(v) = t.remove("vary") {
            let Value::Table(v) = v else {
                return Err(plan_err(file, "vary", "expected a table"));
            };
            varied = variations(v, &base, file)?;
        }
        let grid = match t.remove("grid") {
            None => Vec::new(),
            Some(Value::Array(a)) => grid_axes(a, &base_spec.to_table()?, file)?,
            Some(_) => return Err(plan_err(file, "grid", "expected [[grid]] entries")),
        };
        if let Some(k) = t.keys().next() {
            return Err(plan_err(file, k, "unknown field"));
        }
        let hash = codegen::sha256_hex(format!("{text}\n--- base ---\n{base_text}").as_bytes());
        let mut plan = Plan {
            name,
            text: text.to_string(),
            base_text,
            hash,
            samples,
            seed,
            varied,
            grid,
            metrics,
            file: file.to_string(),
            base_spec,
            grid_specs: Vec::new(),
            models: LoadedModels::of(&base),
            base,
        };
        plan.check_overlap()?;
        // every grid point must make a valid scenario (checked once, not per sample)
        for g in 0..plan.grid_points() {
            let spec = plan.grid_spec(g)?;
            let point_err = |e| match e {
                sim::SimError::Scenario { field, message, .. } => {
                    plan_err(file, &format!("grid (point {g}): {field}"), message)
                }
                other => SweepError::Scenario(other),
            };
            Scenario::from_spec(spec.clone(), "", file, &plan.models).map_err(point_err)?;
            plan.grid_specs.push(spec);
        }
        Ok(plan)
    }

    /// The fields of grid point `g`: the grid's values put into the base's fields by
    /// their dotted names, and read back as typed fields.
    fn grid_spec(&self, g: usize) -> Result<ScenarioSpec, SweepError> {
        if self.grid.is_empty() {
            return Ok(self.base_spec.clone());
        }
        let mut table = self.base_spec.to_table()?;
        self.apply_grid(g, &mut table)?;
        ScenarioSpec::from_table(table, &self.file, "").map_err(|e| match e {
            sim::SimError::Scenario { field, message, .. } => {
                plan_err(&self.file, &format!("grid (point {g}): {field}"), message)
            }
            other => SweepError::Scenario(other),
        })
    }

    /// A grid axis may not set a field a varied quantity (or the noise seed) sets: the
    /// grid's value and the draw would each overwrite the other.
    fn check_overlap(&self) -> Result<(), SweepError> {
        let ideal = self.base.controller() == sim::ControllerKind::Ideal;
        let mut drawn: Vec<String> = self
            .varied
            .iter()
            .flat_map(|v| v.target.fields(ideal))
            .collect();
        if self.has_noise() {
            drawn.push("sensor_noise.seed".into());
        }
        let within = |a: &str, b: &str| a == b || a.starts_with(&format!("{b}."));
        for (i, axis) in self.grid.iter().enumerate() {
            let f = &axis.field;
            if let Some(d) = drawn.iter().find(|d| within(d, f) || within(f, d)) {
                return Err(plan_err(
                    &self.file,
                    &format!("grid[{i}].field"),
                    format!(
                        "`{f}` is also set by the plan's draws (`{d}`): vary it or put it on the grid, not both"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The base scenario (every field the plan sets for all samples applied).
    pub fn base(&self) -> &Scenario {
        &self.base
    }

    /// Number of grid points (1 without a grid).
    pub fn grid_points(&self) -> usize {
        self.grid.iter().map(GridAxis::len).product()
    }

    /// Total number of samples.
    pub fn total(&self) -> usize {
        self.samples * self.grid_points()
    }

    /// Column names of the varied values, in [`SampleSpec::values`] order.
    pub fn value_columns(&self) -> Vec<String> {
        let mut c: Vec<String> = self.varied.iter().map(|v| v.column.clone()).collect();
        c.extend(self.grid.iter().map(GridAxis::column));
        c
    }

    /// Whether samples carry a sensor-noise seed.
    pub fn has_noise(&self) -> bool {
        self.base.sensor_noise().is_some()
    }

    /// The scenario of sample `k`.
    pub fn sample(&self, k: usize) -> Result<SampleSpec, SweepError> {
        if k >= self.total() {
            return Err(plan_err(
                &self.file,
                "samples",
                format!(
                    "sample {k} does not exist: the plan has {} samples",
                    self.total()
                ),
            ));
        }
        let (g, r) = (k / self.samples, k % self.samples);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(r as u64);
        let mut spec = self.grid_specs[g].clone();
        let mut values = Vec::with_capacity(self.varied.len() + self.grid.len());
        let mut unit_draws: Vec<f64> = Vec::with_capacity(self.varied.len());
        for v in &self.varied {
            let unit = match v.shared_with {
                Some(first) => unit_draws[first],
                None => unit_draw(v.spread, &mut rng),
            };
            unit_draws.push(unit);
            let x = v.base + unit * spread_width(v.spread);
            values.push(x);
            self.set(&v.target, x, v.base, &mut spec);
        }
        let noise_seed = self.has_noise().then(|| {
            let s = rand::Rng::r#gen::<u64>(&mut rng) >> 1; // TOML integers are i64
            if let Some(n) = spec.sensor_noise.as_mut() {
                n.seed = Some(s);
            }
            s
        });
        values.extend(self.grid_values(g));
        Ok(SampleSpec {
            index: k,
            grid_point: g,
            replicate: r,
            values,
            noise_seed,
            spec,
            models: self.models.clone(),
        })
    }

    fn grid_index(&self, mut g: usize) -> Vec<usize> {
        // the last axis varies fastest
        let mut idx = vec![0; self.grid.len()];
        for (a, axis) in self.grid.iter().enumerate().rev() {
            idx[a] = g % axis.len();
            g /= axis.len();
        }
        idx
    }

    fn grid_values(&self, g: usize) -> Vec<f64> {
        let idx = self.grid_index(g);
        self.grid
            .iter()
            .zip(idx)
            .map(|(a, i)| a.column_value(i))
            .collect()
    }

    fn apply_grid(&self, g: usize, table: &mut Table) -> Result<(), SweepError> {
        for (axis, i) in self.grid.iter().zip(self.grid_index(g)) {
            let slot = field_mut(table, &axis.field).ok_or_else(|| {
                plan_err(
                    &self.file,
                    "grid.field",
                    format!("`{}` is not a field of the base scenario", axis.field),
                )
            })?;
            *slot = match &axis.points {
                GridPoints::Scale(s) => scaled(slot, s[i]).ok_or_else(|| {
                    plan_err(
                        &self.file,
                        "grid.scale",
                        format!("`{}` is not numeric", axis.field),
                    )
                })?,
                GridPoints::Values(v) => v[i].clone(),
            };
        }
        Ok(())
    }

    /// Put the draw `x` of `target` (base value `base`) into the sample's fields.
    fn set(&self, target: &Target, x: f64, base: f64, spec: &mut ScenarioSpec) {
        let ideal = self.base.controller() == sim::ControllerKind::Ideal;
        match target {
            Target::Plant(name) => {
                spec.plant.get_or_insert_default().insert(name.clone(), x);
                if ideal {
                    // the ideal controller keeps the parameters it was designed with
                    let design = spec.design.get_or_insert_default();
                    design.entry(name.clone()).or_insert(base);
                }
            }
            Target::Eta(i) | Target::Nu(i) => {
                let init = spec.initial.get_or_insert_default();
                let (slot, base_v) = match target {
                    Target::Eta(_) => (&mut init.eta, self.base.eta0()),
                    _ => (&mut init.nu, self.base.nu0()),
                };
                let mut v = slot.as_ref().and_then(Numbers::six).unwrap_or(base_v);
                v[*i] = x;
                *slot = Some(Numbers::List(v.to_vec()));
            }
            Target::Disturbance(i) => {
                let base_d = self.base.disturbance();
                let mut v = spec
                    .disturbance
                    .as_ref()
                    .and_then(Numbers::six)
                    .unwrap_or(base_d);
                v[*i] = x;
                spec.disturbance = Some(Numbers::List(v.to_vec()));
                if ideal {
                    // the ideal controller keeps the current it was designed for
                    let design = spec.design.get_or_insert_default();
                    design.entry(format!("tc{}", i + 1)).or_insert(base_d[*i]);
                }
            }
            Target::LimitScale => {
                spec.actuators.get_or_insert_default().limit_scale = Some(x);
            }
        }
    }
}

impl Target {
    /// The dotted scenario fields a draw of this target sets.
    fn fields(&self, ideal: bool) -> Vec<String> {
        let mut out = match self {
            Target::Plant(n) => vec![format!("plant.{n}")],
            Target::Eta(_) => vec!["initial.eta".to_string()],
            Target::Nu(_) => vec!["initial.nu".to_string()],
            Target::Disturbance(_) => vec!["disturbance".to_string()],
            Target::LimitScale => vec!["actuators.limit_scale".to_string()],
        };
        match self {
            Target::Plant(n) if ideal => out.push(format!("design.{n}")),
            Target::Disturbance(i) if ideal => out.push(format!("design.tc{}", i + 1)),
            _ => {}
        }
        out
    }
}

/// A draw as a multiple of the spread's width.
fn unit_draw(s: Spread, rng: &mut ChaCha8Rng) -> f64 {
    let w = spread_width(s);
    if w == 0.0 {
        // still consume the draw, so that later draws do not shift
        let _ = s.draw(rng);
        return 0.0;
    }
    s.draw(rng) / w
}

fn spread_width(s: Spread) -> f64 {
    match s {
        Spread::Normal(w) | Spread::Uniform(w) => w,
    }
}

fn parse(text: &str, file: &str) -> Result<Table, SweepError> {
    parse_toml(text).map_err(|m| plan_err(file, "(syntax)", m))
}

fn field_mut<'a>(table: &'a mut Table, dotted: &str) -> Option<&'a mut Value> {
    let mut parts = dotted.split('.');
    let first = parts.next()?;
    let mut v = table.get_mut(first)?;
    for p in parts {
        v = match v {
            Value::Table(t) => t.get_mut(p)?,
            _ => return None,
        };
    }
    Some(v)
}

/// `v` times `s`: numbers, lists of numbers and tables of numbers.
fn scaled(v: &Value, s: f64) -> Option<Value> {
    match v {
        Value::Array(a) => a
            .iter()
            .map(|e| scaled(e, s))
            .collect::<Option<Vec<_>>>()
            .map(Value::Array),
        Value::Table(t) => {
            let mut out = Table::new();
            for (k, e) in t {
                out.insert(k.clone(), scaled(e, s)?);
            }
            Some(Value::Table(out))
        }
        other => number(other).map(|x| Value::Float(x * s)),
    }
}

fn metric_settings(t: &mut Table, file: &str) -> Result<MetricSettings, SweepError> {
    let mut m = match t.remove("metrics") {
        None => Table::new(),
        Some(Value::Table(m)) => m,
        Some(_) => return Err(plan_err(file, "metrics", "expected a table")),
    };
    let mut positive = |key: &str, default: f64| -> Result<f64, SweepError> {
        match m.remove(key) {
            None => Ok(default),
            Some(v) => match number(&v) {
                Some(x) if x > 0.0 && x.is_finite() => Ok(x),
                _ => Err(plan_err(
                    file,
                    &format!("metrics.{key}"),
                    format!("{v}: expected a positive number"),
                )),
            },
        }
    };
    let s = MetricSettings {
        convergence_tolerance: positive("convergence_tolerance", 0.05)?,
        divergence_bound: positive("divergence_bound", 100.0)?,
    };
    if let Some(k) = m.keys().next() {
        return Err(plan_err(file, &format!("metrics.{k}"), "unknown field"));
    }
    Ok(s)
}

/// A spread from `{ distribution, relative | absolute }`: per component (`n` of them),
/// each relative spread multiplied by its base value.
fn spreads(v: &Value, field: &str, base: &[f64], file: &str) -> Result<Vec<Spread>, SweepError> {
    let Value::Table(t) = v else {
        return Err(plan_err(
            file,
            field,
            "expected { distribution = \"normal\" | \"uniform\", relative = … | absolute = … }",
        ));
    };
    let mut t = t.clone();
    let dist = match t.remove("distribution") {
        Some(Value::String(s)) if s == "normal" || s == "uniform" => s,
        Some(v) => {
            return Err(plan_err(
                file,
                &format!("{field}.distribution"),
                format!("{v}: expected \"normal\" or \"uniform\""),
            ));
        }
        None => return Err(plan_err(file, &format!("{field}.distribution"), "missing")),
    };
    let (key, width) = match (t.remove("relative"), t.remove("absolute")) {
        (Some(r), None) => ("relative", r),
        (None, Some(a)) => ("absolute", a),
        (Some(_), Some(_)) => {
            return Err(plan_err(file, field, "give relative or absolute, not both"));
        }
        (None, None) => {
            return Err(plan_err(
                file,
                field,
                "give relative (a fraction of the base value) or absolute (in its unit)",
            ));
        }
    };
    t.remove("parameters");
    t.remove("shared");
    if let Some(k) = t.keys().next() {
        return Err(plan_err(file, &format!("{field}.{k}"), "unknown field"));
    }
    let n = base.len();
    let widths: Vec<f64> = match &width {
        Value::Array(a) if a.len() == n => a
            .iter()
            .map(number)
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| plan_err(file, &format!("{field}.{key}"), "expected numbers"))?,
        Value::Array(a) => {
            return Err(plan_err(
                file,
                &format!("{field}.{key}"),
                format!("expected {n} numbers, found {}", a.len()),
            ));
        }
        other => vec![
            number(other).ok_or_else(|| plan_err(
                file,
                &format!("{field}.{key}"),
                "expected a number or a list"
            ))?;
            n
        ],
    };
    widths
        .iter()
        .zip(base)
        .enumerate()
        .map(|(i, (&w, &b))| {
            if !w.is_finite() || w < 0.0 {
                let what = if dist == "normal" {
                    "standard deviation"
                } else {
                    "half-width"
                };
                return Err(plan_err(
                    file,
                    &format!("{field}.{key}"),
                    format!("{w}: a {what} must be a finite number ≥ 0 (entry {i})"),
                ));
            }
            let w = if key == "relative" { w * b.abs() } else { w };
            Ok(if dist == "normal" {
                Spread::Normal(w)
            } else {
                Spread::Uniform(w)
            })
        })
        .collect()
}

fn variations(mut v: Table, base: &Scenario, file: &str) -> Result<Vec<Varied>, SweepError> {
    let mut out = Vec::new();
    if let Some(p) = v.remove("plant") {
        let Value::Array(groups) = p else {
            return Err(plan_err(
                file,
                "vary.plant",
                "expected [[vary.plant]] entries",
            ));
        };
        plant_variations(&groups, base, file, &mut out)?;
    }
    if let Some(init) = v.remove("initial") {
        let Value::Table(init) = init else {
            return Err(plan_err(
                file,
                "vary.initial",
                "expected a table with eta and/or nu",
            ));
        };
        initial_variations(init, base, file, &mut out)?;
    }
    if let Some(spec) = v.remove("disturbance") {
        disturbance_variations(&spec, base, file, &mut out)?;
    }
    if let Some(a) = v.remove("actuators") {
        let Value::Table(a) = a else {
            return Err(plan_err(
                file,
                "vary.actuators",
                "expected a table with limit_scale",
            ));
        };
        actuator_variations(a, base, file, &mut out)?;
    }
    if let Some(k) = v.keys().next() {
        return Err(plan_err(
            file,
            &format!("vary.{k}"),
            "unknown field (plant, initial, disturbance, actuators)",
        ));
    }
    Ok(out)
}

/// `[[vary.plant]]`: groups of plant parameters (or `"all"`), each with its spread,
/// optionally `shared` (one draw for the whole group).
fn plant_variations(
    groups: &[Value],
    base: &Scenario,
    file: &str,
    out: &mut Vec<Varied>,
) -> Result<(), SweepError> {
    let (names, values) = base.plant_theta_full();
    for (gi, g) in groups.iter().enumerate() {
        let field = format!("vary.plant[{gi}]");
        let Value::Table(gt) = g else {
            return Err(plan_err(file, &field, "expected a table"));
        };
        let members: Vec<String> = match gt.get("parameters") {
            Some(Value::String(s)) if s == "all" => names.clone(),
            Some(Value::Array(a)) if !a.is_empty() => a
                .iter()
                .map(|x| x.as_str().map(str::to_string))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| {
                    plan_err(
                        file,
                        &format!("{field}.parameters"),
                        "expected parameter names",
                    )
                })?,
            Some(Value::Array(_)) => {
                return Err(plan_err(file, &format!("{field}.parameters"), "empty list"));
            }
            _ => {
                return Err(plan_err(
                    file,
                    &format!("{field}.parameters"),
                    "expected a list of parameter names or \"all\"",
                ));
            }
        };
        let shared = match gt.get("shared") {
            None => false,
            Some(Value::Boolean(b)) => *b,
            Some(_) => {
                return Err(plan_err(
                    file,
                    &format!("{field}.shared"),
                    "expected true or false",
                ));
            }
        };
        let idx: Vec<usize> = members
            .iter()
            .map(|m| {
                names.iter().position(|n| n == m).ok_or_else(|| {
                    plan_err(
                        file,
                        &format!("{field}.parameters"),
                        format!(
                            "`{m}` is not a plant parameter of the model ({})",
                            names.join(", ")
                        ),
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        let b: Vec<f64> = idx.iter().map(|&i| values[i]).collect();
        let sp = spreads(g, &field, &b, file)?;
        let first = out.len();
        for (j, (&i, s)) in idx.iter().zip(sp).enumerate() {
            push_unique(
                out,
                Varied {
                    column: format!("plant.{}", names[i]),
                    target: Target::Plant(names[i].clone()),
                    base: values[i],
                    spread: s,
                    shared_with: (shared && j > 0).then_some(first),
                },
                file,
                &field,
            )?;
        }
    }
    Ok(())
}

/// `[vary.initial]`: spreads of `η(0)` and `v(0)`.
fn initial_variations(
    mut init: Table,
    base: &Scenario,
    file: &str,
    out: &mut Vec<Varied>,
) -> Result<(), SweepError> {
    for (key, base6, axes) in [
        ("eta", base.eta0(), AXES),
        ("nu", base.nu0(), VELOCITY_AXES),
    ] {
        if let Some(spec) = init.remove(key) {
            let field = format!("vary.initial.{key}");
            for (i, s) in spreads(&spec, &field, &base6, file)?
                .into_iter()
                .enumerate()
            {
                let target = if key == "eta" {
                    Target::Eta(i)
                } else {
                    Target::Nu(i)
                };
                push_unique(
                    out,
                    Varied {
                        column: format!("initial.{key}.{}", axes[i]),
                        target,
                        base: base6[i],
                        spread: s,
                        shared_with: None,
                    },
                    file,
                    &field,
                )?;
            }
        }
    }
    if let Some(k) = init.keys().next() {
        return Err(plan_err(
            file,
            &format!("vary.initial.{k}"),
            "unknown field (eta, nu)",
        ));
    }
    Ok(())
}

/// `vary.disturbance`: spreads of the six disturbance components.
fn disturbance_variations(
    spec: &Value,
    base: &Scenario,
    file: &str,
    out: &mut Vec<Varied>,
) -> Result<(), SweepError> {
    let d = base.disturbance();
    for (i, s) in spreads(spec, "vary.disturbance", &d, file)?
        .into_iter()
        .enumerate()
    {
        push_unique(
            out,
            Varied {
                column: format!("disturbance.{}", i + 1),
                target: Target::Disturbance(i),
                base: d[i],
                spread: s,
                shared_with: None,
            },
            file,
            "vary.disturbance",
        )?;
    }
    Ok(())
}

/// `[vary.actuators]`: the spread of the thrust-limit scale (models with `[actuators]`).
fn actuator_variations(
    mut a: Table,
    base: &Scenario,
    file: &str,
    out: &mut Vec<Varied>,
) -> Result<(), SweepError> {
    if base.model().layout().actuators.is_none() {
        return Err(plan_err(
            file,
            "vary.actuators",
            format!("the model `{}` has no [actuators]", base.model().name()),
        ));
    }
    if let Some(spec) = a.remove("limit_scale") {
        let b = base.actuator_limit_scale();
        let s = spreads(&spec, "vary.actuators.limit_scale", &[b], file)?[0];
        out.push(Varied {
            column: "actuators.limit_scale".into(),
            target: Target::LimitScale,
            base: b,
            spread: s,
            shared_with: None,
        });
    }
    if let Some(k) = a.keys().next() {
        return Err(plan_err(
            file,
            &format!("vary.actuators.{k}"),
            "unknown field (limit_scale)",
        ));
    }
    Ok(())
}

fn push_unique(
    out: &mut Vec<Varied>,
    v: Varied,
    file: &str,
    field: &str,
) -> Result<(), SweepError> {
    if out.iter().any(|o| o.column == v.column) {
        return Err(plan_err(
            file,
            field,
            format!("`{}` is varied twice", v.column),
        ));
    }
    out.push(v);
    Ok(())
}

fn grid_axes(a: Vec<Value>, base: &Table, file: &str) -> Result<Vec<GridAxis>, SweepError> {
    let mut out: Vec<GridAxis> = Vec::new();
    for (i, e) in a.into_iter().enumerate() {
        let field = format!("grid[{i}]");
        let Value::Table(mut e) = e else {
            return Err(plan_err(file, &field, "expected a table"));
        };
        let target = match e.remove("field") {
            Some(Value::String(s)) => s,
            _ => {
                return Err(plan_err(
                    file,
                    &format!("{field}.field"),
                    "expected a dotted scenario field such as \"gains.kd\"",
                ));
            }
        };
        let mut probe = base.clone();
        if field_mut(&mut probe, &target).is_none() {
            return Err(plan_err(
                file,
                &format!("{field}.field"),
                format!("`{target}` is not a field of the base scenario"),
            ));
        }
        if out.iter().any(|g| g.field == target) {
            return Err(plan_err(
                file,
                &format!("{field}.field"),
                format!("`{target}` has two grid axes"),
            ));
        }
        let points = match (e.remove("scale"), e.remove("values")) {
            (Some(Value::Array(s)), None) => {
                if s.is_empty() {
                    return Err(plan_err(file, &format!("{field}.scale"), "empty grid"));
                }
                let v = s
                    .iter()
                    .map(number)
                    .collect::<Option<Vec<f64>>>()
                    .filter(|v| v.iter().all(|x| x.is_finite() && *x > 0.0))
                    .ok_or_else(|| {
                        plan_err(file, &format!("{field}.scale"), "expected positive numbers")
                    })?;
                GridPoints::Scale(v)
            }
            (None, Some(Value::Array(v))) => {
                if v.is_empty() {
                    return Err(plan_err(file, &format!("{field}.values"), "empty grid"));
                }
                GridPoints::Values(v)
            }
            (None, None) => {
                return Err(plan_err(
                    file,
                    &field,
                    "give scale = [factors] or values = [values]",
                ));
            }
            _ => {
                return Err(plan_err(
                    file,
                    &field,
                    "give one of scale or values, as a list",
                ));
            }
        };
        if let Some(k) = e.keys().next() {
            return Err(plan_err(file, &format!("{field}.{k}"), "unknown field"));
        }
        out.push(GridAxis {
            field: target,
            points,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"
name = "t"
base = "paper-ideal"
samples = 4
seed = 7
[scenario]
duration = 2.0
[[vary.plant]]
parameters = ["m11", "d11"]
distribution = "uniform"
relative = 0.2
[[vary.plant]]
parameters = ["neg_wb", "bx"]
distribution = "normal"
relative = 0.1
shared = true
[vary.initial]
eta = { distribution = "normal", absolute = [0.1, 0.1, 0.1, 0.0, 0.0, 0.0] }
[vary.disturbance]
distribution = "uniform"
absolute = 1.0
[[grid]]
field = "gains.kd"
scale = [0.5, 2.0]
"#;

    fn plan(text: &str) -> Result<Plan, SweepError> {
        let base = ScenarioSpec::resolve("base = \"paper-ideal\"\n", "paper-ideal")?;
        Plan::from_parts(text, &base, "plan.toml")
    }

    fn field_of(e: SweepError) -> String {
        match e {
            SweepError::Plan { field, .. } => field,
            other => panic!("not a plan error: {other}"),
        }
    }

    #[test]
    fn samples_depend_only_on_the_plan_and_their_index() {
        let p = plan(PLAN).unwrap();
        assert_eq!((p.total(), p.grid_points()), (8, 2));
        let forward: Vec<Vec<f64>> = (0..8).map(|k| p.sample(k).unwrap().values).collect();
        let backward: Vec<Vec<f64>> = (0..8).rev().map(|k| p.sample(k).unwrap().values).collect();
        assert_eq!(forward, backward.into_iter().rev().collect::<Vec<_>>());
        // common random numbers: replicate r draws the same plant at every grid point
        let n = p.varied.len();
        assert_eq!(forward[1][..n], forward[5][..n]);
        assert_ne!(forward[1][..n], forward[2][..n]);
        assert_eq!((forward[1][n], forward[5][n]), (0.5, 2.0));
        // a shared group moves together: the same relative offset
        let col = |c: &str| p.value_columns().iter().position(|x| x == c).unwrap();
        let (w, b) = (col("plant.neg_wb"), col("plant.bx"));
        let rel = |j: usize, v: &[f64]| v[j] / p.varied[j].base - 1.0;
        assert!((rel(w, &forward[3]) - rel(b, &forward[3])).abs() < 1e-12);
        // uniform within ±20 %
        let m = col("plant.m11");
        assert!(forward.iter().all(|v| rel(m, v).abs() <= 0.2));
    }

    #[test]
    fn a_sample_is_a_scenario_file_that_loads_and_keeps_the_design() {
        let p = plan(PLAN).unwrap();
        let s = p.sample(6).unwrap();
        let text = s.scenario_text().unwrap();
        let from_text = Scenario::from_str(&text, "sample.toml").unwrap();
        let direct = s.scenario("sample").unwrap();
        assert_eq!(from_text.theta_true(), direct.theta_true());
        assert_eq!(from_text.kd(), direct.kd());
        assert_eq!(direct.kd(), p.base().kd().map(|k| 2.0 * k));
        // the ideal controller keeps the base plant it was designed for
        assert_eq!(direct.theta_design(), p.base().theta_true());
        assert_ne!(direct.theta_true(), p.base().theta_true());
        assert!(direct.has_design_mismatch());
    }

    #[test]
    fn bad_plans_name_the_field() {
        let cases = [
            (PLAN.replace("samples = 4", "samples = 0"), "samples"),
            (
                PLAN.replace("[\"m11\", \"d11\"]", "[\"m11\", \"nope\"]"),
                "vary.plant[0].parameters",
            ),
            (
                PLAN.replace("relative = 0.1", "relative = -0.1"),
                "vary.plant[1].relative",
            ),
            (
                PLAN.replace("scale = [0.5, 2.0]", "scale = []"),
                "grid[0].scale",
            ),
            (
                PLAN.replace("field = \"gains.kd\"", "field = \"gains.kq\""),
                "grid[0].field",
            ),
            (
                PLAN.replace(
                    "distribution = \"uniform\"\nabsolute",
                    "distribution = \"cauchy\"\nabsolute",
                ),
                "vary.disturbance.distribution",
            ),
            (PLAN.replace("seed = 7", "seed = 7\nsamplez = 3"), "samplez"),
            (
                PLAN.replace("[vary.initial]\neta", "[vary.initial]\nomega"),
                "vary.initial.omega",
            ),
        ];
        for (text, field) in cases {
            assert_eq!(field_of(plan(&text).unwrap_err()), field, "{text}");
        }
        // a grid axis on a field the draws set would overwrite them (or they it)
        let both = PLAN.replace("field = \"gains.kd\"", "field = \"disturbance\"");
        match plan(&both).unwrap_err() {
            SweepError::Plan { field, message, .. } => {
                assert_eq!(field, "grid[0].field");
                assert!(
                    message.contains("also set by the plan's draws"),
                    "{message}"
                );
            }
            other => panic!("not a plan error: {other}"),
        }
        // a grid value the scenario refuses is named with the grid point
        let bad = PLAN.replace(
            "field = \"gains.kd\"\nscale = [0.5, 2.0]",
            "field = \"gains.kd\"\nvalues = [100.0, -1.0]",
        );
        let f = field_of(plan(&bad).unwrap_err());
        assert!(
            f.starts_with("grid (point 1)") && f.ends_with("gains.kd"),
            "{f}"
        );
    }

    #[test]
    fn noise_seeds_are_drawn_per_sample() {
        let text = PLAN.replace(
            "[scenario]\nduration = 2.0",
            "[scenario]\nduration = 2.0\nsensor_noise = { rate = 10.0, eta_std = 0.01 }",
        );
        let p = plan(&text).unwrap();
        let seeds: Vec<u64> = (0..4)
            .map(|k| p.sample(k).unwrap().noise_seed.unwrap())
            .collect();
        assert!(seeds.windows(2).all(|w| w[0] != w[1]));
        let s = p.sample(2).unwrap().scenario("s").unwrap();
        assert_eq!(s.sensor_noise().unwrap().seed, seeds[2]);
    }
}
