//! Scenario files (TOML): every setting of a simulation of section 5. Built-ins
//! `paper-ideal` and `paper-adaptive`; a user file may start from one with
//! `base = "paper-adaptive"` and override any field. Every error names the file and
//! the field.

use std::path::Path;

use crate::model::Model;
use toml::{Table, Value};

mod check;
pub mod spec;

pub use spec::ScenarioSpec;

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
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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

/// Which controller closes the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
        /// `A sin(ω t)` terms added to `η_d` (`[[trajectory.sinusoids]]`).
        #[serde(skip_serializing_if = "Vec::is_empty")]
        sinusoids: Vec<spec::Sinusoid>,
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
    /// The fields it was read from, `base = …` resolved (what sweeps and the
    /// excitation design start from).
    #[serde(skip)]
    pub(crate) spec: ScenarioSpec,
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

    /// The fields the scenario was read from, `base = …` resolved: edit them and check
    /// them again with [`Scenario::from_spec`].
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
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
        let mut spec = ScenarioSpec::parse(text, file)?;
        spec.model = Some(model.to_string());
        Scenario::from_str(&spec.to_toml()?, file)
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
        let spec = ScenarioSpec::resolve(text, file)?;
        Scenario::from_spec(spec, text, file, &LoadedModels::default())
    }

    /// Check a scenario's fields (`base = …` is resolved first); `text` is kept as the
    /// scenario's text, `file` names it in errors. The model comes from `models` when it
    /// holds the one the spec names (same `model` field and parameterisation): no file
    /// is read, hashed, parsed or derived again. A sweep gives every sample its base's.
    pub fn from_spec(
        spec: ScenarioSpec,
        text: &str,
        file: &str,
        models: &LoadedModels,
    ) -> Result<Scenario, SimError> {
        let spec = spec.resolved(file)?;
        let c = check::Check { file };
        let name = c.required("name", spec.name.clone())?;
        let model_spec = spec.model.clone().unwrap_or_else(|| "remus".to_string());
        let parameterisation = spec
            .adaptive
            .as_ref()
            .and_then(|a| a.parameterisation)
            .unwrap_or(Parameterisation::Full);
        let model = match models.get(&model_spec, parameterisation) {
            Some(m) => m,
            None => {
                let model = Model::load(&model_spec, file)?;
                match parameterisation {
                    Parameterisation::Full => model,
                    Parameterisation::Identifiable => model.identifiable(file)?.unwrap_or(model),
                }
            }
        };
        let controller = c.required("controller", spec.controller)?;
        let trajectory = check::trajectory_spec(&c, spec.trajectory.as_ref())?;
        let duration = c.required("duration", c.positive("duration", spec.duration)?)?;
        let (output_interval, max_output_rows) = check::output_settings(&c, &spec, duration)?;
        let disturbance = c
            .six("disturbance", spec.disturbance.as_ref(), false)?
            .unwrap_or([0.0; 6]);
        let singularity_margin = c
            .positive("singularity_margin", spec.singularity_margin)?
            .unwrap_or(generated::vehicle::DEFAULT_SINGULARITY_MARGIN);
        let plant_overrides = check::parameter_table(&c, "plant", spec.plant.as_ref(), &model)?;
        let design_overrides = check::parameter_table(&c, "design", spec.design.as_ref(), &model)?;
        let sensor_noise = check::sensor_noise(&c, spec.sensor_noise.as_ref())?;
        let actuator_limit_scale =
            check::actuator_limit_scale(&c, spec.actuators.as_ref(), &model)?;
        let check::InitialState {
            eta0,
            nu0,
            theta_hat0,
        } = check::initial_state(&c, spec.initial.as_ref(), &model, singularity_margin)?;
        let gains = spec.gains.clone().unwrap_or_default();
        let kp = c.required("gains.kp", c.six("gains.kp", gains.kp.as_ref(), true)?)?;
        let kd = c.required("gains.kd", c.six("gains.kd", gains.kd.as_ref(), true)?)?;
        let adaptive = check::adaptive_settings(
            &c,
            spec.adaptive.as_ref(),
            controller,
            &model,
            !design_overrides.is_empty(),
            theta_hat0,
        )?;
        let (integrator, work_budget) = check::integrator_method(&c, spec.integrator.as_ref())?;
        let settle_time = c
            .nonneg(
                "metrics.settle_time",
                spec.metrics.as_ref().and_then(|m| m.settle_time),
            )?
            .unwrap_or(0.6 * duration);
        if settle_time >= duration {
            return Err(c.err(
                "metrics.settle_time",
                format!("{settle_time} must be below the duration {duration}"),
            ));
        }
        Ok(Scenario {
            name,
            description: spec.description.clone().unwrap_or_default(),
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
            spec,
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

/// Largest number of noise samples a run may draw (rate × duration).
pub const MAX_NOISE_SAMPLES: f64 = 1e7;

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

/// A TOML number (integer or float) as `f64`.
pub fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Float(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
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
