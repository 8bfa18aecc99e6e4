//! The checks that turn a [`ScenarioSpec`] into a [`Scenario`]: values in range, vectors
//! of the model's lengths, parameter names of the model, settings that belong to the
//! chosen controller and integrator. Each error names the file and the dotted field.

use super::spec::{
    ActuatorsSpec, AdaptiveSpec, InitialSpec, IntegratorSpec, Numbers, ScenarioSpec,
    SensorNoiseSpec, TrajectoryField,
};
use super::{
    AdaptiveSettings, ControllerKind, DEFAULT_MAX_OUTPUT_ROWS, SensorNoise, TrajectorySpec,
    equivalent_gains,
};
use crate::SimError;
use crate::integrate::{Method, Scheme, WorkBudget};
use crate::model::Model;

/// Errors against one file.
pub(super) struct Check<'a> {
    pub(super) file: &'a str,
}

impl Check<'_> {
    pub(super) fn err(&self, field: &str, message: impl Into<String>) -> SimError {
        super::spec::scenario_error(self.file, field, message)
    }

    pub(super) fn required<T>(&self, field: &str, v: Option<T>) -> Result<T, SimError> {
        v.ok_or_else(|| self.err(field, "missing"))
    }

    fn finite(&self, field: &str, v: Option<f64>) -> Result<Option<f64>, SimError> {
        match v {
            Some(x) if !x.is_finite() => Err(self.err(field, format!("{x} is not finite"))),
            other => Ok(other),
        }
    }

    pub(super) fn positive(&self, field: &str, v: Option<f64>) -> Result<Option<f64>, SimError> {
        match self.finite(field, v)? {
            Some(x) if x <= 0.0 => Err(self.err(field, format!("{x} must be positive"))),
            other => Ok(other),
        }
    }

    pub(super) fn nonneg(&self, field: &str, v: Option<f64>) -> Result<Option<f64>, SimError> {
        match self.finite(field, v)? {
            Some(x) if x < 0.0 => Err(self.err(field, format!("{x} must not be negative"))),
            other => Ok(other),
        }
    }

    /// `n` numbers, from one number (that many copies) or a list of `n`; `gain`: every
    /// entry must be positive (the diagonal gain matrix is symmetric positive definite).
    pub(super) fn numbers(
        &self,
        field: &str,
        v: Option<&Numbers>,
        n: usize,
        gain: bool,
    ) -> Result<Option<Vec<f64>>, SimError> {
        let Some(v) = v else { return Ok(None) };
        let values = match v {
            Numbers::List(a) => {
                if a.len() != n {
                    let message = format!("expected {n} numbers, found {}", a.len());
                    return Err(self.err(field, message));
                }
                if let Some(i) = a.iter().position(|x| !x.is_finite()) {
                    return Err(self.err(&format!("{field}[{i}]"), "expected a finite number"));
                }
                a.clone()
            }
            Numbers::One(x) if x.is_finite() => vec![*x; n],
            Numbers::One(_) => {
                let message = format!("expected a number or a list of {n} numbers");
                return Err(self.err(field, message));
            }
        };
        if gain && let Some((i, x)) = values.iter().enumerate().find(|(_, x)| **x <= 0.0) {
            return Err(self.err(
                field,
                format!(
                    "the gain must be symmetric positive definite, but diagonal entry {i} is {x}"
                ),
            ));
        }
        Ok(Some(values))
    }

    pub(super) fn six(
        &self,
        field: &str,
        v: Option<&Numbers>,
        gain: bool,
    ) -> Result<Option<[f64; 6]>, SimError> {
        Ok(self
            .numbers(field, v, 6, gain)?
            .map(|v| std::array::from_fn(|i| v[i])))
    }

    /// A per-parameter vector for a model that may be a reduced (identifiable)
    /// parameterisation: a list of the reduced length is taken as it is (`false`); a
    /// number or a list of the model file's length is read for the full Θ (`true`), for
    /// the caller to map.
    fn parameter_vec(
        &self,
        field: &str,
        v: Option<&Numbers>,
        layout: &kernel_api::ModelLayout,
        gain: bool,
    ) -> Result<Option<(Vec<f64>, bool)>, SimError> {
        let n = layout.n_theta();
        let n_full = layout.plant_parameters().0.len();
        let reduced_list = matches!(v, Some(Numbers::List(a)) if a.len() == n);
        if layout.reduction.is_none() || reduced_list {
            return Ok(self.numbers(field, v, n, gain)?.map(|v| (v, false)));
        }
        Ok(self.numbers(field, v, n_full, gain)?.map(|v| (v, true)))
    }

    /// A whole number from 1 to `max` (written as any TOML number).
    fn count(&self, field: &str, v: Option<f64>, max: f64) -> Result<Option<u64>, SimError> {
        match self.positive(field, v)? {
            None => Ok(None),
            Some(x) if x.fract() == 0.0 && x <= max => Ok(Some(x as u64)),
            Some(x) => Err(self.err(
                field,
                format!("{x}: expected a whole number from 1 to {max:e}"),
            )),
        }
    }
}

/// `trajectory`: a built-in name, or a table with `eta_d` (and `definitions`), checked
/// by parsing it as a trajectory file.
pub(super) fn trajectory_spec(
    c: &Check,
    t: Option<&TrajectoryField>,
) -> Result<TrajectorySpec, SimError> {
    match c.required("trajectory", t)? {
        TrajectoryField::Builtin(s) if s == "helix" => Ok(TrajectorySpec::Builtin { name: s.clone() }),
        TrajectoryField::Builtin(s) => Err(c.err(
            "trajectory",
            format!(
                "`{s}` is not a built-in trajectory (built-ins: helix); give a table with `eta_d` for your own"
            ),
        )),
        TrajectoryField::Table(t) => {
            let Some(eta_d) = &t.eta_d else {
                return Err(c.err("trajectory.eta_d", "expected a list of 6 expressions"));
            };
            let source = t.file_text()?;
            // parsed here only to report errors against the scenario's fields
            codegen::Trajectory::from_str(&source, c.file).map_err(|e| {
                c.err(
                    &format!("trajectory.{}", e.field.trim_start_matches("trajectory.")),
                    e.message,
                )
            })?;
            Ok(TrajectorySpec::Expressions {
                name: t.name.clone().unwrap_or_else(|| "custom".into()),
                eta_d: eta_d.iter().map(|e| e.written()).collect(),
                sinusoids: t.sinusoids.clone().unwrap_or_default(),
                source,
            })
        }
    }
}

/// `output_interval` and `max_output_rows`, checked against the duration.
pub(super) fn output_settings(
    c: &Check,
    spec: &ScenarioSpec,
    duration: f64,
) -> Result<(f64, usize), SimError> {
    let output_interval = c
        .positive("output_interval", spec.output_interval)?
        .unwrap_or(0.01);
    if output_interval > duration {
        return Err(c.err(
            "output_interval",
            format!("{output_interval} exceeds the duration {duration}"),
        ));
    }
    let max_output_rows = match c.positive("max_output_rows", spec.max_output_rows)? {
        None => DEFAULT_MAX_OUTPUT_ROWS,
        Some(x) if x.fract() == 0.0 && x <= 1e12 => x as usize,
        Some(x) => {
            return Err(c.err(
                "max_output_rows",
                format!("{x}: expected a whole number of rows"),
            ));
        }
    };
    let rows = (duration / output_interval).ceil() + 1.0;
    if rows > max_output_rows as f64 {
        return Err(c.err(
            "output_interval",
            format!(
                "duration {duration} s / output_interval {output_interval} s is {rows} output rows, above max_output_rows = {max_output_rows}; raise output_interval, or max_output_rows if the memory and disk are there"
            ),
        ));
    }
    Ok((output_interval, max_output_rows))
}

/// `[initial]`, read.
pub(super) struct InitialState {
    pub(super) eta0: [f64; 6],
    pub(super) nu0: [f64; 6],
    pub(super) theta_hat0: Option<Vec<f64>>,
}

/// `[initial]`: `η(0)` (away from the singularity), `v(0)` and `θ̂(0)` (reduced to the
/// identifiable parameterisation when given for the model file's parameters).
pub(super) fn initial_state(
    c: &Check,
    init: Option<&InitialSpec>,
    model: &Model,
    singularity_margin: f64,
) -> Result<InitialState, SimError> {
    let none = InitialSpec::default();
    let init = init.unwrap_or(&none);
    let eta0 = c.required(
        "initial.eta",
        c.six("initial.eta", init.eta.as_ref(), false)?,
    )?;
    let nu0 = c
        .six("initial.nu", init.nu.as_ref(), false)?
        .unwrap_or([0.0; 6]);
    let layout = model.layout();
    let theta_hat0 = c
        .parameter_vec("initial.theta_hat", init.theta_hat.as_ref(), layout, false)?
        .map(|(v, full)| match (&layout.reduction, full) {
            (Some(r), true) => r.reduce(&v),
            _ => v,
        });
    if generated::vehicle::check_pitch(eta0[4], singularity_margin).is_err() {
        return Err(c.err(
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

/// `[adaptive]` for the adaptive controller (refused for the ideal one, as are
/// `initial.theta_hat`; `[design]` is refused for the adaptive one).
pub(super) fn adaptive_settings(
    c: &Check,
    spec: Option<&AdaptiveSpec>,
    controller: ControllerKind,
    model: &Model,
    has_design: bool,
    theta_hat0: Option<Vec<f64>>,
) -> Result<Option<AdaptiveSettings>, SimError> {
    match controller {
        ControllerKind::Ideal => {
            if spec.is_some() {
                return Err(c.err("adaptive", "only for controller = \"adaptive\""));
            }
            if theta_hat0.is_some() {
                return Err(c.err("initial.theta_hat", "only for controller = \"adaptive\""));
            }
            Ok(None)
        }
        ControllerKind::Adaptive => {
            if has_design {
                return Err(c.err(
                    "design",
                    "only for controller = \"ideal\" (the adaptive controller starts from initial.theta_hat)",
                ));
            }
            let none = AdaptiveSpec::default();
            let a = spec.unwrap_or(&none);
            let layout = model.layout();
            let gamma = c.parameter_vec("adaptive.gamma", a.gamma.as_ref(), layout, true)?;
            let gamma = c.required("adaptive.gamma", gamma)?;
            let k_theta = c.parameter_vec("adaptive.k_theta", a.k_theta.as_ref(), layout, true)?;
            let k_theta = c.required("adaptive.k_theta", k_theta)?;
            let n_theta = model.n_theta();
            let (gamma, k_theta) = match (&layout.reduction, gamma, k_theta) {
                (_, (g, false), (k, false)) => (g, k),
                (Some(r), (g, true), (k, true)) => equivalent_gains(r, &g, &k),
                _ => {
                    return Err(c.err(
                        "adaptive.k_theta",
                        format!(
                            "give gamma and k_theta both for the model file's {} parameters (numbers count as such) or both for the {n_theta} of the identifiable parameterisation",
                            layout.plant_parameters().0.len()
                        ),
                    ));
                }
            };
            let eps_m = c.required("adaptive.eps_m", c.positive("adaptive.eps_m", a.eps_m)?)?;
            let lambda_f = c.required(
                "adaptive.lambda_f",
                c.positive("adaptive.lambda_f", a.lambda_f)?,
            )?;
            Ok(Some(AdaptiveSettings {
                gamma,
                k_theta,
                eps_m,
                lambda_f,
                theta_hat0: theta_hat0.unwrap_or_else(|| vec![0.0; n_theta]),
            }))
        }
    }
}

/// `[integrator]`: the method and its settings (Radau IIA 5 at 1e-8 by default), and
/// the work budget (no limit by default). A setting of another method is refused.
pub(super) fn integrator_method(
    c: &Check,
    spec: Option<&IntegratorSpec>,
) -> Result<(Method, WorkBudget), SimError> {
    let none = IntegratorSpec::default();
    let i = spec.unwrap_or(&none);
    let method = i.method.as_deref().unwrap_or("radau5");
    let positive = |key: &str, v: Option<f64>, default: f64| -> Result<f64, SimError> {
        Ok(c.positive(&format!("integrator.{key}"), v)?
            .unwrap_or(default))
    };
    let (integrator, settings): (Method, &[&str]) = match method {
        "rosenbrock" | "rodas4" => {
            let refresh = c.count("integrator.jacobian_refresh", i.jacobian_refresh, 1000.0)?;
            let method = Method::Rosenbrock {
                scheme: if method == "rodas4" {
                    Scheme::Rodas4
                } else {
                    Scheme::Ros34pw2
                },
                rtol: positive("rtol", i.rtol, 1e-9)?,
                atol: positive("atol", i.atol, 1e-9)?,
                max_step: positive("max_step", i.max_step, 0.5)?,
                jacobian_refresh: refresh.map_or(2, |n| n as u32),
            };
            (method, &["rtol", "atol", "max_step", "jacobian_refresh"])
        }
        "radau5" => {
            let method = Method::Radau5 {
                rtol: positive("rtol", i.rtol, 1e-8)?,
                atol: positive("atol", i.atol, 1e-8)?,
                max_step: positive("max_step", i.max_step, 0.5)?,
            };
            (method, &["rtol", "atol", "max_step"])
        }
        "rk4" => {
            let step = positive("step", i.step, 1e-4)?;
            (Method::Rk4 { step }, &["step"])
        }
        other => {
            return Err(c.err(
                "integrator.method",
                format!("`{other}`: expected \"rosenbrock\", \"rodas4\", \"radau5\" or \"rk4\""),
            ));
        }
    };
    let given = [
        ("rtol", i.rtol.is_some()),
        ("atol", i.atol.is_some()),
        ("max_step", i.max_step.is_some()),
        ("jacobian_refresh", i.jacobian_refresh.is_some()),
        ("step", i.step.is_some()),
    ];
    if let Some((key, _)) = given.iter().find(|(k, set)| *set && !settings.contains(k)) {
        return Err(c.err(
            &format!("integrator.{key}"),
            format!("not a setting of method `{method}`"),
        ));
    }
    let budget = WorkBudget {
        max_steps: c.count("integrator.max_steps", i.max_steps, 1e15)?,
        max_rhs_evaluations: c.count(
            "integrator.max_rhs_evaluations",
            i.max_rhs_evaluations,
            1e15,
        )?,
    };
    Ok((integrator, budget))
}

/// `[sensor_noise]`: a positive rate and standard deviations that are not negative.
pub(super) fn sensor_noise(
    c: &Check,
    spec: Option<&SensorNoiseSpec>,
) -> Result<Option<SensorNoise>, SimError> {
    let Some(n) = spec else { return Ok(None) };
    let rate = c.required(
        "sensor_noise.rate",
        c.positive("sensor_noise.rate", n.rate)?,
    )?;
    let std = |key: &str, v: Option<&Numbers>| -> Result<[f64; 6], SimError> {
        let field = format!("sensor_noise.{key}");
        let v = c.six(&field, v, false)?.unwrap_or([0.0; 6]);
        match v.iter().position(|x| *x < 0.0) {
            Some(i) => Err(c.err(
                &format!("{field}[{i}]"),
                format!("{}: a standard deviation must not be negative", v[i]),
            )),
            None => Ok(v),
        }
    };
    Ok(Some(SensorNoise {
        rate,
        eta_std: std("eta_std", n.eta_std.as_ref())?,
        nu_std: std("nu_std", n.nu_std.as_ref())?,
        seed: n.seed.unwrap_or(0),
    }))
}

/// `[actuators] limit_scale` (default 1), only for a model with actuators.
pub(super) fn actuator_limit_scale(
    c: &Check,
    spec: Option<&ActuatorsSpec>,
    model: &Model,
) -> Result<f64, SimError> {
    let Some(a) = spec else { return Ok(1.0) };
    let scale = c
        .positive("actuators.limit_scale", a.limit_scale)?
        .unwrap_or(1.0);
    if model.layout().actuators.is_none() {
        return Err(c.err(
            "actuators.limit_scale",
            format!("the model `{}` has no [actuators]", model.name()),
        ));
    }
    Ok(scale)
}

/// A table `key` of `parameter = value` over the model file's plant parameters.
pub(super) fn parameter_table(
    c: &Check,
    key: &str,
    table: Option<&std::collections::BTreeMap<String, f64>>,
    model: &Model,
) -> Result<Vec<(String, f64)>, SimError> {
    let Some(t) = table else {
        return Ok(Vec::new());
    };
    let names = model.layout().plant_parameters().0;
    let mut out = Vec::new();
    for (k, x) in t {
        let field = format!("{key}.{k}");
        if !names.contains(k) {
            return Err(c.err(
                &field,
                format!(
                    "`{k}` is not an identified parameter of the model ({})",
                    names.join(", ")
                ),
            ));
        }
        if !x.is_finite() {
            return Err(c.err(&field, "expected a finite number"));
        }
        out.push((k.clone(), *x));
    }
    Ok(out)
}
