//! Scenario files (TOML): every setting of a simulation of section 5. Built-ins
//! `paper-ideal` and `paper-adaptive`; a user file may start from one with
//! `base = "paper-adaptive"` and override any field. Every error names the file and
//! the field.

use std::path::Path;

use crate::model::Model;
use toml::{Table, Value};

use crate::SimError;
use crate::integrate::{Method, WorkBudget};

/// Built-in scenarios, by name.
pub const BUILTIN: &[(&str, &str)] = &[
    ("paper-ideal", include_str!("../scenarios/paper-ideal.toml")),
    (
        "paper-adaptive",
        include_str!("../scenarios/paper-adaptive.toml"),
    ),
    (
        "bluerov2-ideal",
        include_str!("../scenarios/bluerov2-ideal.toml"),
    ),
    (
        "bluerov2-adaptive",
        include_str!("../scenarios/bluerov2-adaptive.toml"),
    ),
];

/// Default of `max_output_rows`: one million rows (a row of the adaptive run is 48
/// numbers, so about 0.4 GB of CSV text).
pub const DEFAULT_MAX_OUTPUT_ROWS: usize = 1_000_000;

/// How the adaptive law is parameterised (`[adaptive] parameterisation`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Parameterisation {
    /// The model file's Θ, as the paper (default).
    Full,
    /// Proportional regressor columns merged (`NAME_identifiable`): every column of the
    /// regressor independent, so `Z` can be non-singular.
    Identifiable,
}

/// The reduced law's gains that make it the same closed loop as the full law with `Γ`,
/// `K_θ`: for `θ_r = Σ_k T_rk θ_k` (disjoint rows), `γ_r = Σ_k T_rk² γ_k` and
/// `γ_r k_r = Σ_k T_rk² γ_k k_k` (the merged columns are proportional, so the full law
/// moves their combination exactly so).
fn equivalent_gains(
    r: &kernel_api::Reduction,
    gamma: &[f64],
    k_theta: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let n = gamma.len();
    r.map
        .chunks(n)
        .map(|row| {
            let g: f64 = row.iter().zip(gamma).map(|(t, g)| t * t * g).sum();
            let gk: f64 = row
                .iter()
                .zip(gamma.iter().zip(k_theta))
                .map(|(t, (g, k))| t * t * g * k)
                .sum();
            (g, gk / g)
        })
        .unzip()
}

/// Remove and read `[adaptive] parameterisation` (before the model's size is used).
fn take_parameterisation(table: &mut Table, file: &str) -> Result<Parameterisation, SimError> {
    let Some(Value::Table(a)) = table.get_mut("adaptive") else {
        return Ok(Parameterisation::Full);
    };
    match a.remove("parameterisation") {
        None => Ok(Parameterisation::Full),
        Some(Value::String(s)) if s == "full" => Ok(Parameterisation::Full),
        Some(Value::String(s)) if s == "identifiable" => Ok(Parameterisation::Identifiable),
        Some(other) => Err(SimError::Scenario {
            file: file.to_string(),
            field: "adaptive.parameterisation".into(),
            message: format!("{other}: expected \"full\" or \"identifiable\""),
        }),
    }
}

/// Which controller closes the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Ideal controller, eqs (28)-(31): parameters known.
    Ideal,
    /// Adaptive controller and law, eqs (38)-(41).
    Adaptive,
}

/// Settings of the adaptive law.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AdaptiveSettings {
    /// Diagonal of `Γ` (one entry per identified parameter of the model).
    pub gamma: Vec<f64>,
    /// Diagonal of `K_θ`.
    pub k_theta: Vec<f64>,
    /// Memory `ε_m`.
    pub eps_m: f64,
    /// Filter gain `λ_f`.
    pub lambda_f: f64,
    /// Initial estimate `θ̂(0)`.
    pub theta_hat0: Vec<f64>,
}

impl AdaptiveSettings {
    /// The settings in kernel form.
    pub fn gains(&self) -> crate::model::AdaptiveGains {
        crate::model::AdaptiveGains {
            gamma: self.gamma.clone(),
            k_theta: self.k_theta.clone(),
            lambda_f: self.lambda_f,
            eps_m: self.eps_m,
        }
    }
}

/// Where the desired trajectory comes from.
#[derive(Clone, Debug, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrajectorySpec {
    /// A generated built-in (`helix`).
    Builtin {
        /// Name.
        name: String,
    },
    /// Expressions in `t` given in the scenario, differentiated and interpreted at run time.
    Expressions {
        /// Name.
        name: String,
        /// `η_d` expressions as written.
        eta_d: Vec<String>,
        /// The TOML text of the trajectory (for re-parsing).
        #[serde(skip)]
        source: String,
    },
}

/// A complete, validated scenario. Built only by [`Scenario::load`] / [`Scenario::from_str`],
/// which check every field, so its fields are read through accessors: a caller cannot
/// build an adaptive scenario without adaptive settings or with non-positive gains.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Scenario {
    /// Scenario name.
    pub(crate) name: String,
    /// Description.
    pub(crate) description: String,
    /// Where it came from (built-in name or file path).
    pub(crate) source: String,
    /// Controller.
    pub(crate) controller: ControllerKind,
    /// Desired trajectory.
    pub(crate) trajectory: TrajectorySpec,
    /// Simulated time [s].
    pub(crate) duration: f64,
    /// Output interval [s].
    pub(crate) output_interval: f64,
    /// Θ_c, earth-fixed current disturbance.
    pub(crate) disturbance: [f64; 6],
    /// Plant parameter overrides applied to the model's nominal Θ (name, value).
    pub(crate) plant_overrides: Vec<(String, f64)>,
    /// `[design]`: parameters the ideal controller was designed with where they differ
    /// from the plant's (name, value); empty: it knows the plant exactly.
    pub(crate) design_overrides: Vec<(String, f64)>,
    /// `[sensor_noise]`: noise on the measured η and v the controller runs on.
    pub(crate) sensor_noise: Option<SensorNoise>,
    /// `[actuators] limit_scale`: factor on every actuator's command limits.
    pub(crate) actuator_limit_scale: f64,
    /// `η(0)`.
    pub(crate) eta0: [f64; 6],
    /// `v(0)`.
    pub(crate) nu0: [f64; 6],
    /// Diagonal of `K_p`.
    pub(crate) kp: [f64; 6],
    /// Diagonal of `K_D`.
    pub(crate) kd: [f64; 6],
    /// Adaptive law settings (adaptive controller only).
    pub(crate) adaptive: Option<AdaptiveSettings>,
    /// Integrator.
    pub(crate) integrator: Method,
    /// Most work a run may take (`integrator.max_steps`, `integrator.max_rhs_evaluations`).
    #[serde(skip_serializing_if = "WorkBudget::is_unlimited")]
    pub(crate) work_budget: WorkBudget,
    /// Margin (rad) to `θ = ±π/2` inside which the run stops.
    pub(crate) singularity_margin: f64,
    /// Start of the window on which tracking errors are judged.
    pub(crate) settle_time: f64,
    /// Largest number of output rows a run may record (`max_output_rows`).
    pub(crate) max_output_rows: usize,
    /// How the adaptive law is parameterised.
    pub(crate) parameterisation: Parameterisation,
    /// The scenario's text as given (a built-in's own text).
    #[serde(skip)]
    pub(crate) text: String,
    /// The `model` field as written (a compiled model's name or a model file).
    #[serde(skip)]
    pub(crate) model_spec: String,
    /// Name of the model (`model`: a compiled model's name or a model file).
    pub(crate) model_name: String,
    /// SHA-256 of the model's file.
    pub(crate) model_sha256: String,
    /// Whether the model's kernels are compiled (else interpreted).
    pub(crate) model_compiled: bool,
    /// The model itself.
    #[serde(skip)]
    pub(crate) model: Model,
}

impl Scenario {
    /// Scenario name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Description.
    pub fn description(&self) -> &str {
        &self.description
    }
    /// Where it came from (built-in name or file path).
    pub fn source(&self) -> &str {
        &self.source
    }
    /// Controller.
    pub fn controller(&self) -> ControllerKind {
        self.controller
    }
    /// Desired trajectory.
    pub fn trajectory(&self) -> &TrajectorySpec {
        &self.trajectory
    }
    /// Simulated time [s].
    pub fn duration(&self) -> f64 {
        self.duration
    }
    /// Output interval [s].
    pub fn output_interval(&self) -> f64 {
        self.output_interval
    }
    /// Θ_c, earth-fixed current disturbance.
    pub fn disturbance(&self) -> [f64; 6] {
        self.disturbance
    }
    /// `η(0)`.
    pub fn eta0(&self) -> [f64; 6] {
        self.eta0
    }
    /// `v(0)`.
    pub fn nu0(&self) -> [f64; 6] {
        self.nu0
    }
    /// Diagonal of `K_p`.
    pub fn kp(&self) -> [f64; 6] {
        self.kp
    }
    /// Diagonal of `K_D`.
    pub fn kd(&self) -> [f64; 6] {
        self.kd
    }
    /// Adaptive law settings (adaptive controller only). `Some` exactly when the controller is adaptive.
    pub fn adaptive(&self) -> Option<&AdaptiveSettings> {
        self.adaptive.as_ref()
    }
    /// Integrator.
    pub fn integrator(&self) -> Method {
        self.integrator
    }
    /// Most work a run may take.
    pub fn work_budget(&self) -> WorkBudget {
        self.work_budget
    }
    /// Margin (rad) to `θ = ±π/2` inside which the run stops.
    pub fn singularity_margin(&self) -> f64 {
        self.singularity_margin
    }
    /// Start of the window on which tracking errors are judged.
    pub fn settle_time(&self) -> f64 {
        self.settle_time
    }
    /// Largest number of output rows a run may record (`max_output_rows`).
    pub fn max_output_rows(&self) -> usize {
        self.max_output_rows
    }

    /// Plant parameter overrides applied to the model's nominal Θ (name, value).
    pub fn plant_overrides(&self) -> &[(String, f64)] {
        &self.plant_overrides
    }

    /// The model the scenario runs.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The plant's true Θ (model nominal, the scenario's disturbance, and overrides).
    /// The disturbance `[Θ_c1 … Θ_c6]` sets the identified parameters named `tc1` … `tc6`
    /// (eq 20); a model without them ignores it.
    pub fn theta_true(&self) -> Vec<f64> {
        self.reduce(self.plant_theta_full().1)
    }

    /// The model file's plant parameters `(names, values)` of the true plant, before any
    /// reduction to the identifiable parameterisation.
    pub fn plant_theta_full(&self) -> (Vec<String>, Vec<f64>) {
        let layout = self.model.layout();
        let (names, nominal) = layout.plant_parameters();
        let mut th = nominal.to_vec();
        for (k, value) in self.disturbance.iter().enumerate() {
            let tc = format!("tc{}", k + 1);
            if let Some(i) = names.iter().position(|n| *n == tc) {
                th[i] = *value;
            }
        }
        set_named(names, &mut th, &self.plant_overrides);
        (names.to_vec(), th)
    }

    /// The Θ the ideal controller uses: the plant's, with the `[design]` values where
    /// given (a controller designed for another plant than the one it runs on).
    pub fn theta_design(&self) -> Vec<f64> {
        let (names, mut th) = self.plant_theta_full();
        set_named(&names, &mut th, &self.design_overrides);
        self.reduce(th)
    }

    /// Whether the ideal controller's Θ differs from the plant's.
    pub fn has_design_mismatch(&self) -> bool {
        !self.design_overrides.is_empty()
    }

    /// `[sensor_noise]`, if the controller runs on noisy measurements.
    pub fn sensor_noise(&self) -> Option<&SensorNoise> {
        self.sensor_noise.as_ref()
    }

    /// Factor on every actuator's command limits (`[actuators] limit_scale`, default 1).
    pub fn actuator_limit_scale(&self) -> f64 {
        self.actuator_limit_scale
    }

    fn reduce(&self, th: Vec<f64>) -> Vec<f64> {
        match &self.model.layout().reduction {
            Some(r) => r.reduce(&th),
            None => th,
        }
    }

    /// The scenario's TOML text as it was given (for a built-in, its own text; a
    /// `base = …` line is kept, so the text loads the same scenario again).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// How the adaptive law is parameterised (`[adaptive] parameterisation`).
    pub fn parameterisation(&self) -> Parameterisation {
        self.parameterisation
    }

    /// [`Scenario::load`] with the scenario's `model` replaced (a compiled model's name or
    /// a model file; `None` keeps the scenario's own).
    pub fn load_with_model(name_or_path: &str, model: Option<&str>) -> Result<Scenario, SimError> {
        let Some(model) = model else {
            return Scenario::load(name_or_path);
        };
        let (text, file) = match BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            Some(_) => (
                format!("base = {name_or_path:?}\n"),
                name_or_path.to_string(),
            ),
            None => (
                std::fs::read_to_string(name_or_path).map_err(|e| SimError::Scenario {
                    file: name_or_path.to_string(),
                    field: "(file)".into(),
                    message: format!("cannot read: {e}"),
                })?,
                name_or_path.to_string(),
            ),
        };
        Scenario::from_str_with_model(&text, &file, Some(model))
    }

    /// [`Scenario::from_str`] with the scenario's `model` replaced (a compiled model's name
    /// or a model file; `None` keeps the scenario's own).
    pub fn from_str_with_model(
        text: &str,
        file: &str,
        model: Option<&str>,
    ) -> Result<Scenario, SimError> {
        let Some(model) = model else {
            return Scenario::from_str(text, file);
        };
        let mut table: Table = text
            .parse()
            .map_err(|e: toml::de::Error| SimError::Scenario {
                file: file.to_string(),
                field: "(syntax)".into(),
                message: e.message().trim().to_string(),
            })?;
        table.insert("model".into(), Value::String(model.to_string()));
        let text = toml::to_string(&table).map_err(|e| SimError::Scenario {
            file: file.to_string(),
            field: "model".into(),
            message: e.to_string(),
        })?;
        Scenario::from_str(&text, file)
    }

    /// Load a built-in by name or a file by path.
    pub fn load(name_or_path: &str) -> Result<Scenario, SimError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Scenario::from_str(text, name_or_path);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| SimError::Scenario {
            file: name_or_path.to_string(),
            field: "(file)".into(),
            message: if path.exists() {
                format!("cannot read: {e}")
            } else {
                format!(
                    "no such file, and not a built-in scenario (built-ins: {})",
                    BUILTIN.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
                )
            },
        })?;
        Scenario::from_str(&text, name_or_path)
    }

    /// Parse scenario text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Scenario, SimError> {
        Scenario::from_table(Scenario::resolve(text, file)?, text, file)
    }

    /// The scenario's fields as one table: the TOML text parsed and, with `base = …`,
    /// merged over the built-in it names (the table `from_table` reads; sweeps edit it).
    pub fn resolve(text: &str, file: &str) -> Result<Table, SimError> {
        let err = |field: &str, message: String| SimError::Scenario {
            file: file.to_string(),
            field: field.to_string(),
            message,
        };
        let mut table = parse_toml(text).map_err(|m| err("(syntax)", m))?;
        if let Some(base) = table.remove("base") {
            let Value::String(b) = base else {
                return Err(err(
                    "base",
                    "must be the name of a built-in scenario".into(),
                ));
            };
            let Some((_, btext)) = BUILTIN.iter().find(|(n, _)| *n == b) else {
                return Err(err("base", format!("`{b}` is not a built-in scenario")));
            };
            let mut merged: Table = btext.parse().expect("built-in scenarios parse");
            merge_overrides(&mut merged, table);
            table = merged;
        }
        Ok(table)
    }

    /// Read a resolved table (see [`Scenario::resolve`]); `text` is kept as the
    /// scenario's text, `file` names it in errors.
    pub fn from_table(table: Table, text: &str, file: &str) -> Result<Scenario, SimError> {
        Scenario::from_table_with(table, text, file, &LoadedModels::default())
    }

    /// [`Scenario::from_table`], taking the model from `models` when it holds the one the
    /// table names (same `model` field and parameterisation): no file is read, hashed,
    /// parsed or derived again. A sweep gives every sample its base's models.
    pub fn from_table_with(
        mut table: Table,
        text: &str,
        file: &str,
        models: &LoadedModels,
    ) -> Result<Scenario, SimError> {
        let err = |field: &str, message: String| scenario_error(file, field, message);
        let mut f = Fields {
            file,
            table: &mut table,
            prefix: String::new(),
        };
        let name = f.string("name")?;
        let model_spec = f
            .opt_string("model")?
            .unwrap_or_else(|| "remus".to_string());
        // its error is reported after the model's, as when the model is loaded
        let parameterisation = take_parameterisation(f.table, file);
        let loaded = parameterisation
            .as_ref()
            .ok()
            .and_then(|p| models.get(&model_spec, *p));
        let model = match loaded {
            Some(m) => m,
            None => {
                let model = Model::load(&model_spec, file)?;
                match parameterisation.clone()? {
                    Parameterisation::Full => model,
                    Parameterisation::Identifiable => model.identifiable(file)?.unwrap_or(model),
                }
            }
        };
        let parameterisation = parameterisation?;
        let description = f.opt_string("description")?.unwrap_or_default();
        let controller = match f.string("controller")?.as_str() {
            "ideal" => ControllerKind::Ideal,
            "adaptive" => ControllerKind::Adaptive,
            other => {
                return Err(err(
                    "controller",
                    format!("`{other}`: expected \"ideal\" or \"adaptive\""),
                ));
            }
        };
        let trajectory = trajectory_spec(&mut f)?;
        let duration = f.positive("duration")?;
        let (output_interval, max_output_rows) = output_settings(&mut f, duration)?;
        let disturbance = f.vec6("disturbance", false)?.unwrap_or([0.0; 6]);
        let singularity_margin = f
            .opt_positive("singularity_margin")?
            .unwrap_or(generated::vehicle::DEFAULT_SINGULARITY_MARGIN);
        let plant_overrides = parameter_table(&mut f, "plant", &model)?;
        let design_overrides = parameter_table(&mut f, "design", &model)?;
        let sensor_noise = sensor_noise(&mut f)?;
        let actuator_limit_scale = actuator_limit_scale(&mut f, &model)?;
        let InitialState {
            eta0,
            nu0,
            theta_hat0,
        } = initial_state(&mut f, &model, singularity_margin)?;
        let mut gains = f.sub("gains")?;
        let kp = gains
            .vec6("kp", true)?
            .ok_or_else(|| err("gains.kp", "missing".into()))?;
        let kd = gains
            .vec6("kd", true)?
            .ok_or_else(|| err("gains.kd", "missing".into()))?;
        gains.finish()?;
        let adaptive = adaptive_settings(
            &mut f,
            controller,
            &model,
            !design_overrides.is_empty(),
            theta_hat0,
        )?;
        let (integrator, work_budget) = integrator_method(&mut f)?;
        let mut metrics = f.sub("metrics")?;
        let settle_time = metrics.opt_nonneg("settle_time")?.unwrap_or(0.6 * duration);
        metrics.finish()?;
        if settle_time >= duration {
            return Err(err(
                "metrics.settle_time",
                format!("{settle_time} must be below the duration {duration}"),
            ));
        }
        f.finish()?;
        Ok(Scenario {
            name,
            description,
            source: file.to_string(),
            controller,
            trajectory,
            duration,
            output_interval,
            disturbance,
            plant_overrides,
            design_overrides,
            sensor_noise,
            actuator_limit_scale,
            eta0,
            nu0,
            kp,
            kd,
            adaptive,
            integrator,
            work_budget,
            singularity_margin,
            settle_time,
            max_output_rows,
            parameterisation,
            text: text.to_string(),
            model_spec,
            model_name: model.name().to_string(),
            model_sha256: model.sha256().to_string(),
            model_compiled: model.compiled(),
            model: model.with_margin(singularity_margin),
        })
    }
}

/// A model already loaded, under the scenario `model` field and parameterisation it was
/// loaded for ([`Scenario::from_table_with`]). Cloning shares the kernels.
#[derive(Clone, Default)]
pub struct LoadedModels {
    entry: Option<(String, Parameterisation, Model)>,
}

impl std::fmt::Debug for LoadedModels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let e = self.entry.as_ref().map(|(s, p, m)| (s, p, m.name()));
        f.debug_struct("LoadedModels").field("entry", &e).finish()
    }
}

impl LoadedModels {
    /// The model `s` runs on, under its `model` field and parameterisation.
    pub fn of(s: &Scenario) -> LoadedModels {
        let model = s
            .model
            .clone()
            .with_margin(generated::vehicle::DEFAULT_SINGULARITY_MARGIN);
        LoadedModels {
            entry: Some((s.model_spec.clone(), s.parameterisation, model)),
        }
    }

    /// The model loaded for `spec` under `parameterisation`, if it is the one held.
    fn get(&self, spec: &str, parameterisation: Parameterisation) -> Option<Model> {
        self.entry
            .as_ref()
            .filter(|(s, p, _)| s == spec && *p == parameterisation)
            .map(|(_, _, m)| m.clone())
    }
}

/// A scenario error naming the file and the field.
fn scenario_error(file: &str, field: &str, message: String) -> SimError {
    SimError::Scenario {
        file: file.to_string(),
        field: field.to_string(),
        message,
    }
}

/// `trajectory`: a built-in name, or a table with `eta_d` (and `definitions`), checked
/// by parsing it as a trajectory file.
fn trajectory_spec(f: &mut Fields) -> Result<TrajectorySpec, SimError> {
    let file = f.file;
    let err = |field: &str, message: String| scenario_error(file, field, message);
    let trajectory = match f.table.remove("trajectory") {
        None => return Err(err("trajectory", "missing".into())),
        Some(Value::String(s)) => {
            if s != "helix" {
                return Err(err(
                    "trajectory",
                    format!(
                        "`{s}` is not a built-in trajectory (built-ins: helix); give a table with `eta_d` for your own"
                    ),
                ));
            }
            TrajectorySpec::Builtin { name: s }
        }
        Some(Value::Table(t)) => {
            let mut t = t;
            let defs = t.remove("definitions");
            let mut doc = Table::new();
            let eta_d: Vec<String> = match t.get("eta_d") {
                Some(Value::Array(a)) => a.iter().map(|v| v.to_string()).collect(),
                _ => {
                    return Err(err(
                        "trajectory.eta_d",
                        "expected a list of 6 expressions".into(),
                    ));
                }
            };
            let tname = t
                .get("name")
                .and_then(|v| v.as_str())
                .unwrap_or("custom")
                .to_string();
            t.entry("name")
                .or_insert_with(|| Value::String("custom".into()));
            doc.insert("trajectory".into(), Value::Table(t));
            if let Some(d) = defs {
                doc.insert("definitions".into(), d);
            }
            let source = toml::to_string(&doc).map_err(|e| err("trajectory", e.to_string()))?;
            // parsed here only to report errors against the scenario's fields
            codegen::Trajectory::from_str(&source, file).map_err(|e| {
                err(
                    &format!("trajectory.{}", e.field.trim_start_matches("trajectory.")),
                    e.message,
                )
            })?;
            TrajectorySpec::Expressions {
                name: tname,
                eta_d,
                source,
            }
        }
        Some(_) => {
            return Err(err(
                "trajectory",
                "expected a built-in name or a table".into(),
            ));
        }
    };
    Ok(trajectory)
}

/// `output_interval` and `max_output_rows`, checked against the duration.
fn output_settings(f: &mut Fields, duration: f64) -> Result<(f64, usize), SimError> {
    let file = f.file;
    let err = |field: &str, message: String| scenario_error(file, field, message);
    let output_interval = f.opt_positive("output_interval")?.unwrap_or(0.01);
    if output_interval > duration {
        return Err(err(
            "output_interval",
            format!("{output_interval} exceeds the duration {duration}"),
        ));
    }
    let max_output_rows = match f.opt_positive("max_output_rows")? {
        None => DEFAULT_MAX_OUTPUT_ROWS,
        Some(x) if x.fract() == 0.0 && x <= 1e12 => x as usize,
        Some(x) => {
            return Err(err(
                "max_output_rows",
                format!("{x}: expected a whole number of rows"),
            ));
        }
    };
    let rows = (duration / output_interval).ceil() + 1.0;
    if rows > max_output_rows as f64 {
        return Err(err(
            "output_interval",
            format!(
                "duration {duration} s / output_interval {output_interval} s is {rows} output rows, above max_output_rows = {max_output_rows}; raise output_interval, or max_output_rows if the memory and disk are there"
            ),
        ));
    }
    Ok((output_interval, max_output_rows))
}

/// `[initial]`: `η(0)` (away from the singularity), `v(0)` and `θ̂(0)` (reduced to the
/// identifiable parameterisation when given for the model file's parameters).
fn initial_state(
    f: &mut Fields,
    model: &Model,
    singularity_margin: f64,
) -> Result<InitialState, SimError> {
    let file = f.file;
    let err = |field: &str, message: String| scenario_error(file, field, message);
    let mut init = f.sub("initial")?;
    let eta0 = init
        .vec6("eta", false)?
        .ok_or_else(|| err("initial.eta", "missing".into()))?;
    let nu0 = init.vec6("nu", false)?.unwrap_or([0.0; 6]);
    let theta_hat0 =
        init.parameter_vec("theta_hat", model.layout(), false)?
            .map(|(v, full)| match (&model.layout().reduction, full) {
                (Some(r), true) => r.reduce(&v),
                _ => v,
            });
    init.finish()?;
    if generated::vehicle::check_pitch(eta0[4], singularity_margin).is_err() {
        return Err(err(
            "initial.eta",
            format!(
                "θ(0) = {} rad is within {singularity_margin} rad of the singularity θ = ±π/2",
                eta0[4]
            ),
        ));
    }
    Ok(InitialState {
        eta0,
        nu0,
        theta_hat0,
    })
}

/// `[initial]`, read.
struct InitialState {
    eta0: [f64; 6],
    nu0: [f64; 6],
    theta_hat0: Option<Vec<f64>>,
}

/// `[adaptive]` for the adaptive controller (refused for the ideal one, as are
/// `initial.theta_hat`; `[design]` is refused for the adaptive one).
fn adaptive_settings(
    f: &mut Fields,
    controller: ControllerKind,
    model: &Model,
    has_design: bool,
    theta_hat0: Option<Vec<f64>>,
) -> Result<Option<AdaptiveSettings>, SimError> {
    let file = f.file;
    let err = |field: &str, message: String| scenario_error(file, field, message);
    let n_theta = model.n_theta();
    let adaptive = match controller {
        ControllerKind::Ideal => {
            if f.table.contains_key("adaptive") {
                return Err(err("adaptive", "only for controller = \"adaptive\"".into()));
            }
            if theta_hat0.is_some() {
                return Err(err(
                    "initial.theta_hat",
                    "only for controller = \"adaptive\"".into(),
                ));
            }
            None
        }
        ControllerKind::Adaptive => {
            if has_design {
                return Err(err(
                    "design",
                    "only for controller = \"ideal\" (the adaptive controller starts from initial.theta_hat)".into(),
                ));
            }
            let mut a = f.sub("adaptive")?;
            let gamma = a
                .parameter_vec("gamma", model.layout(), true)?
                .ok_or_else(|| err("adaptive.gamma", "missing".into()))?;
            let k_theta = a
                .parameter_vec("k_theta", model.layout(), true)?
                .ok_or_else(|| err("adaptive.k_theta", "missing".into()))?;
            let (gamma, k_theta) = match (&model.layout().reduction, gamma, k_theta) {
                (_, (g, false), (k, false)) => (g, k),
                (Some(r), (g, true), (k, true)) => equivalent_gains(r, &g, &k),
                _ => {
                    return Err(err(
                        "adaptive.k_theta",
                        format!(
                            "give gamma and k_theta both for the model file's {} parameters (numbers count as such) or both for the {n_theta} of the identifiable parameterisation",
                            model.layout().plant_parameters().0.len()
                        ),
                    ));
                }
            };
            let eps_m = a.positive("eps_m")?;
            let lambda_f = a.positive("lambda_f")?;
            a.finish()?;
            Some(AdaptiveSettings {
                gamma,
                k_theta,
                eps_m,
                lambda_f,
                theta_hat0: theta_hat0.unwrap_or_else(|| vec![0.0; n_theta]),
            })
        }
    };
    Ok(adaptive)
}

/// `[integrator]`: the method and its settings (Radau IIA 5 at 1e-8 by default), and
/// the work budget (no limit by default).
fn integrator_method(f: &mut Fields) -> Result<(Method, WorkBudget), SimError> {
    let file = f.file;
    let err = |field: &str, message: String| scenario_error(file, field, message);
    let mut integ = f.sub("integrator")?;
    let integrator = match integ.opt_string("method")?.as_deref().unwrap_or("radau5") {
        m @ ("rosenbrock" | "rodas4") => Method::Rosenbrock {
            scheme: if m == "rodas4" {
                crate::integrate::Scheme::Rodas4
            } else {
                crate::integrate::Scheme::Ros34pw2
            },
            rtol: integ.opt_positive("rtol")?.unwrap_or(1e-9),
            atol: integ.opt_positive("atol")?.unwrap_or(1e-9),
            max_step: integ.opt_positive("max_step")?.unwrap_or(0.5),
            jacobian_refresh: match integ.opt_positive("jacobian_refresh")? {
                None => 2,
                Some(x) if x.fract() == 0.0 && x <= 1000.0 => x as u32,
                Some(x) => {
                    return Err(err(
                        "integrator.jacobian_refresh",
                        format!("{x}: expected a whole number of steps from 1 to 1000"),
                    ));
                }
            },
        },
        "radau5" => Method::Radau5 {
            rtol: integ.opt_positive("rtol")?.unwrap_or(1e-8),
            atol: integ.opt_positive("atol")?.unwrap_or(1e-8),
            max_step: integ.opt_positive("max_step")?.unwrap_or(0.5),
        },
        "rk4" => Method::Rk4 {
            step: integ.opt_positive("step")?.unwrap_or(1e-4),
        },
        other => {
            return Err(err(
                "integrator.method",
                format!("`{other}`: expected \"rosenbrock\", \"rodas4\", \"radau5\" or \"rk4\""),
            ));
        }
    };
    let mut count = |field: &str| -> Result<Option<u64>, SimError> {
        match integ.opt_positive(field)? {
            None => Ok(None),
            Some(x) if x.fract() == 0.0 && x <= 1e15 => Ok(Some(x as u64)),
            Some(x) => Err(err(
                &format!("integrator.{field}"),
                format!("{x}: expected a whole number from 1 to 1e15"),
            )),
        }
    };
    let budget = WorkBudget {
        max_steps: count("max_steps")?,
        max_rhs_evaluations: count("max_rhs_evaluations")?,
    };
    integ.finish()?;
    Ok((integrator, budget))
}

/// Seeded Gaussian noise on the measured `η` and `v` (`[sensor_noise]`): the controller
/// (and the adaptive law's filters) run on `η + n_η`, `v + n_v`, where each noise sample
/// is drawn at `rate` Hz and held until the next (zero-order hold); the plant moves with
/// the true state.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SensorNoise {
    /// Samples per second.
    pub rate: f64,
    /// Standard deviation per axis of `η` (m, rad).
    pub eta_std: [f64; 6],
    /// Standard deviation per axis of `v` (m/s, rad/s).
    pub nu_std: [f64; 6],
    /// Seed of the noise sequence (ChaCha8).
    pub seed: u64,
}

fn set_named(names: &[String], th: &mut [f64], values: &[(String, f64)]) {
    for (name, value) in values {
        if let Some(i) = names.iter().position(|n| n == name) {
            th[i] = *value;
        }
    }
}

/// A table `key` of `parameter = value` over the model file's plant parameters.
fn parameter_table(
    f: &mut Fields,
    key: &str,
    model: &Model,
) -> Result<Vec<(String, f64)>, SimError> {
    let Some(v) = f.table.remove(key) else {
        return Ok(Vec::new());
    };
    let Value::Table(t) = v else {
        return Err(f.err(key, "expected a table of parameter = value"));
    };
    let names = model.layout().plant_parameters().0;
    let mut out = Vec::new();
    for (k, v) in t {
        let field = format!("{key}.{k}");
        if !names.contains(&k) {
            return Err(f.err(
                &field,
                format!(
                    "`{k}` is not an identified parameter of the model ({})",
                    names.join(", ")
                ),
            ));
        }
        let x = number(&v)
            .filter(|x| x.is_finite())
            .ok_or_else(|| f.err(&field, "expected a finite number"))?;
        out.push((k, x));
    }
    Ok(out)
}

/// Largest number of noise samples a run may draw (rate × duration).
pub const MAX_NOISE_SAMPLES: f64 = 1e7;

fn sensor_noise(f: &mut Fields) -> Result<Option<SensorNoise>, SimError> {
    if !f.table.contains_key("sensor_noise") {
        return Ok(None);
    }
    let mut n = f.sub("sensor_noise")?;
    let rate = n.positive("rate")?;
    let mut std = |key: &str| -> Result<[f64; 6], SimError> {
        let v = n.vec6(key, false)?.unwrap_or([0.0; 6]);
        match v.iter().position(|x| *x < 0.0) {
            Some(i) => Err(n.err(
                &format!("{key}[{i}]"),
                format!("{}: a standard deviation must not be negative", v[i]),
            )),
            None => Ok(v),
        }
    };
    let (eta_std, nu_std) = (std("eta_std")?, std("nu_std")?);
    let seed = match n.table.remove("seed") {
        None => 0,
        Some(Value::Integer(i)) if i >= 0 => i as u64,
        Some(_) => return Err(n.err("seed", "expected a whole number ≥ 0")),
    };
    n.finish()?;
    Ok(Some(SensorNoise {
        rate,
        eta_std,
        nu_std,
        seed,
    }))
}

fn actuator_limit_scale(f: &mut Fields, model: &Model) -> Result<f64, SimError> {
    if !f.table.contains_key("actuators") {
        return Ok(1.0);
    }
    let mut a = f.sub("actuators")?;
    let scale = a.opt_positive("limit_scale")?.unwrap_or(1.0);
    a.finish()?;
    if model.layout().actuators.is_none() {
        return Err(a.err(
            "limit_scale",
            format!("the model `{}` has no [actuators]", model.name()),
        ));
    }
    Ok(scale)
}

/// A TOML document as a table, or the syntax error with its line.
pub fn parse_toml(text: &str) -> Result<Table, String> {
    text.parse::<Table>().map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        match line {
            Some(l) => format!("line {l}: {}", e.message().trim()),
            None => e.message().trim().to_string(),
        }
    })
}

/// Apply a scenario's fields `over` to the fields of the scenario it starts from (a
/// built-in, or a sweep's base): tables merge recursively; another integrator method
/// drops the base's settings of its own method; a shorter `duration` without its own
/// `metrics.settle_time` drops an inherited window that no longer fits.
pub fn merge_overrides(base: &mut Table, over: Table) {
    let user_settle =
        matches!(over.get("metrics"), Some(Value::Table(m)) if m.contains_key("settle_time"));
    let user_method = match over.get("integrator") {
        Some(Value::Table(i)) => i.get("method").cloned(),
        _ => None,
    };
    if let (Some(m), Some(Value::Table(bi))) = (&user_method, base.get_mut("integrator"))
        && bi.get("method") != Some(m)
    {
        // another method: the base's settings of its own method do not apply (its work
        // budget does)
        bi.retain(|k, _| k == "max_steps" || k == "max_rhs_evaluations");
    }
    let user_duration = over.get("duration").and_then(number);
    merge(base, over);
    if !user_settle
        && let (Some(d), Some(Value::Table(m))) = (user_duration, base.get_mut("metrics"))
        && m.get("settle_time")
            .and_then(number)
            .is_some_and(|st| st >= d)
    {
        // the inherited window does not fit the shortened run: use the default
        m.remove("settle_time");
    }
}

/// Merge `over` into `base`: tables recursively, any other value replaced.
fn merge(base: &mut Table, over: Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A TOML number (integer or float) as `f64`.
pub fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Float(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

struct Fields<'a> {
    file: &'a str,
    table: &'a mut Table,
    prefix: String,
}

struct SubFields {
    file: String,
    table: Table,
    prefix: String,
}

trait FieldAccess {
    fn file(&self) -> &str;
    fn table(&mut self) -> &mut Table;
    fn prefix(&self) -> &str;

    fn err(&self, key: &str, message: impl Into<String>) -> SimError {
        SimError::Scenario {
            file: self.file().to_string(),
            field: format!("{}{key}", self.prefix()),
            message: message.into(),
        }
    }

    fn string(&mut self, key: &str) -> Result<String, SimError> {
        self.opt_string(key)?
            .ok_or_else(|| self.err(key, "missing"))
    }

    fn opt_string(&mut self, key: &str) -> Result<Option<String>, SimError> {
        match self.table().remove(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s)),
            Some(_) => Err(self.err(key, "expected a string")),
        }
    }

    fn opt_number(&mut self, key: &str) -> Result<Option<f64>, SimError> {
        match self.table().remove(key) {
            None => Ok(None),
            Some(v) => match number(&v) {
                Some(x) if x.is_finite() => Ok(Some(x)),
                Some(x) => Err(self.err(key, format!("{x} is not finite"))),
                None => Err(self.err(key, "expected a number")),
            },
        }
    }

    fn opt_positive(&mut self, key: &str) -> Result<Option<f64>, SimError> {
        match self.opt_number(key)? {
            Some(x) if x <= 0.0 => Err(self.err(key, format!("{x} must be positive"))),
            other => Ok(other),
        }
    }

    fn opt_nonneg(&mut self, key: &str) -> Result<Option<f64>, SimError> {
        match self.opt_number(key)? {
            Some(x) if x < 0.0 => Err(self.err(key, format!("{x} must not be negative"))),
            other => Ok(other),
        }
    }

    fn positive(&mut self, key: &str) -> Result<f64, SimError> {
        self.opt_positive(key)?
            .ok_or_else(|| self.err(key, "missing"))
    }

    /// A list of `n` numbers, or one number meaning that multiple of the identity
    /// (`gain = true`: every entry must be positive, i.e. the diagonal gain matrix is
    /// symmetric positive definite).
    /// A per-parameter vector for a model that may be a reduced (identifiable)
    /// parameterisation: a list of the reduced length is taken as it is (`false`); a
    /// number or a list of the model file's length is read for the full Θ (`true`), for
    /// the caller to map.
    fn parameter_vec(
        &mut self,
        key: &str,
        layout: &kernel_api::ModelLayout,
        gain: bool,
    ) -> Result<Option<(Vec<f64>, bool)>, SimError> {
        let n = layout.n_theta();
        let n_full = layout.plant_parameters().0.len();
        let reduced_list = matches!(self.table().get(key), Some(Value::Array(a)) if a.len() == n);
        if layout.reduction.is_none() || reduced_list {
            return Ok(self.vec_n(key, n, gain)?.map(|v| (v, false)));
        }
        Ok(self.vec_n(key, n_full, gain)?.map(|v| (v, true)))
    }

    fn vec_n(&mut self, key: &str, n: usize, gain: bool) -> Result<Option<Vec<f64>>, SimError> {
        let Some(v) = self.table().remove(key) else {
            return Ok(None);
        };
        let values: Vec<f64> = match &v {
            Value::Array(a) => {
                if a.len() != n {
                    return Err(self.err(key, format!("expected {n} numbers, found {}", a.len())));
                }
                let mut out = Vec::with_capacity(n);
                for (i, x) in a.iter().enumerate() {
                    match number(x) {
                        Some(x) if x.is_finite() => out.push(x),
                        _ => {
                            return Err(
                                self.err(&format!("{key}[{i}]"), "expected a finite number")
                            );
                        }
                    }
                }
                out
            }
            other => match number(other) {
                Some(x) if x.is_finite() => vec![x; n],
                _ => {
                    return Err(
                        self.err(key, format!("expected a number or a list of {n} numbers"))
                    );
                }
            },
        };
        if gain
            && let Some((i, x)) = values
                .iter()
                .enumerate()
                .find(|(_, x)| x.is_nan() || **x <= 0.0)
        {
            return Err(self.err(
                key,
                format!(
                    "the gain must be symmetric positive definite, but diagonal entry {i} is {x}"
                ),
            ));
        }
        Ok(Some(values))
    }

    fn vec6(&mut self, key: &str, gain: bool) -> Result<Option<[f64; 6]>, SimError> {
        Ok(self
            .vec_n(key, 6, gain)?
            .map(|v| [v[0], v[1], v[2], v[3], v[4], v[5]]))
    }

    fn sub(&mut self, key: &str) -> Result<SubFields, SimError> {
        let file = self.file().to_string();
        match self.table().remove(key) {
            None => Ok(SubFields {
                file,
                table: Table::new(),
                prefix: format!("{}{key}.", self.prefix()),
            }),
            Some(Value::Table(t)) => Ok(SubFields {
                file,
                table: t,
                prefix: format!("{}{key}.", self.prefix()),
            }),
            Some(_) => Err(self.err(key, "expected a table")),
        }
    }

    fn finish(&mut self) -> Result<(), SimError> {
        if let Some(k) = self.table().keys().next().cloned() {
            return Err(self.err(&k, "unknown field"));
        }
        Ok(())
    }
}

impl FieldAccess for Fields<'_> {
    fn file(&self) -> &str {
        self.file
    }
    fn table(&mut self) -> &mut Table {
        self.table
    }
    fn prefix(&self) -> &str {
        &self.prefix
    }
}

impl FieldAccess for SubFields {
    fn file(&self) -> &str {
        &self.file
    }
    fn table(&mut self) -> &mut Table {
        &mut self.table
    }
    fn prefix(&self) -> &str {
        &self.prefix
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(text: &str) -> (String, String) {
        match Scenario::from_str(text, "my.toml") {
            Err(SimError::Scenario {
                file,
                field,
                message,
            }) => {
                assert_eq!(file, "my.toml");
                (field, message)
            }
            other => panic!("expected a scenario error, got {other:?}"),
        }
    }

    #[test]
    fn builtins_parse() {
        let s = Scenario::load("paper-ideal").unwrap();
        assert_eq!(s.kp, [0.1; 6]);
        assert_eq!(s.controller, ControllerKind::Ideal);
        let a = Scenario::load("paper-adaptive").unwrap();
        let ad = a.adaptive.as_ref().unwrap();
        assert_eq!(ad.gamma, vec![100.0; 22]);
        assert_eq!(a.theta_true()[16], -10.0);
        assert!((a.theta_true()[0] - 31.51).abs() < 1e-12);
    }

    #[test]
    fn overrides_start_from_a_builtin() {
        let s = Scenario::from_str(
            "base = \"paper-adaptive\"\nduration = 5.0\n[gains]\nkd = [1, 2, 3, 4, 5, 6]\n",
            "my.toml",
        )
        .unwrap();
        assert_eq!(s.duration, 5.0);
        assert_eq!(s.kd, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(s.kp, [0.2; 6]);
    }

    #[test]
    fn bad_fields_are_named() {
        let base = "base = \"paper-adaptive\"\n";
        assert_eq!(field_of(&format!("{base}dration = 3\n")).0, "dration");
        assert_eq!(
            field_of(&format!("{base}[gains]\nkd = [1, 2]\n")).0,
            "gains.kd"
        );
        let (f, m) = field_of(&format!("{base}[gains]\nkp = -0.2\n"));
        assert_eq!(f, "gains.kp");
        assert!(m.contains("positive definite"), "{m}");
        assert_eq!(
            field_of(&format!("{base}[initial]\neta = [0, 0, 0, 0, 1.56, 0]\n")).0,
            "initial.eta"
        );
        assert_eq!(
            field_of(&format!("{base}[adaptive]\neps_m = nan\n")).0,
            "adaptive.eps_m"
        );
        assert_eq!(
            field_of(&format!("{base}[plant]\nnope = 1.0\n")).0,
            "plant.nope"
        );
        assert_eq!(
            field_of("base = \"paper-ideal\"\n[adaptive]\ngamma = 1\n").0,
            "adaptive"
        );
        assert_eq!(field_of("name = [\n").0, "(syntax)");
        assert_eq!(
            field_of(&format!(
                "{base}[trajectory]\neta_d = [\"t\", \"u\", 0, 0, 0, 0]\n"
            ))
            .0,
            "trajectory.eta_d[1]"
        );
    }

    #[test]
    fn user_trajectories_parse() {
        let s = Scenario::from_str(
            "base = \"paper-ideal\"\n[trajectory]\nname = \"line\"\neta_d = [\"0.5*t\", 0, \"-0.1*t\", 0, 0, 0]\n",
            "my.toml",
        )
        .unwrap();
        assert!(matches!(s.trajectory, TrajectorySpec::Expressions { .. }));
    }
}
