//! Simulation of an actuated vehicle (`kind = "actuated"`, docs/remus100.md): the
//! commanded inputs are clamped to their limits and pass through first-order lags, the
//! right-hand side sees the lagged (and clamped) inputs, and the kernels are the
//! generator's: compiled at build time for the files in `models/` (dispatched by the
//! file's SHA-256), evaluated on tapes (interpreted) for any other file.

use codegen::Tape;

use crate::SimError;

pub mod closed_loop;
pub mod controller;

pub use closed_loop::{ActuatedScenario, ClosedLoopRun};
pub use controller::Controller;

/// Actuated models built into the binary, by name (their files are embedded, so they
/// load from any folder).
pub const BUILTIN: &[(&str, &str)] = &[("remus100", include_str!("../../models/remus100.toml"))];

/// An actuated plant: its kernels, inputs and parameters.
#[derive(Clone, Debug)]
pub struct ActuatedPlant {
    model: std::sync::Arc<codegen::ActuatedModel>,
    name: String,
    file: String,
    sha256: String,
    rhs: Tape,
    state_jacobian: Tape,
    input_jacobian: Tape,
    input_names: Vec<String>,
    limits: Vec<[f64; 2]>,
    time_constants: Vec<f64>,
    theta_names: Vec<String>,
    theta: Vec<f64>,
    /// The build's compiled kernels of this very file (same SHA-256), when there are.
    compiled: Option<&'static generated::CompiledActuated>,
}

/// The state of an actuated run: `η`, `ν` and the actuators' positions.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatedState {
    /// `η = [x y z φ θ ψ]`.
    pub eta: [f64; 6],
    /// `ν = [u v w p q r]`.
    pub nu: [f64; 6],
    /// The actuators' positions (within their limits).
    pub actuators: Vec<f64>,
}

impl ActuatedPlant {
    /// Whether `name_or_path` is a built-in actuated model or a readable model file with
    /// `[model] kind = "actuated"`.
    pub fn is_actuated_model(name_or_path: &str) -> bool {
        BUILTIN.iter().any(|(n, _)| *n == name_or_path)
            || std::fs::read_to_string(name_or_path)
                .is_ok_and(|t| codegen::ActuatedModel::is_actuated(&t))
    }

    /// A built-in actuated model by name, or an actuated model file.
    pub fn load(name_or_path: &str) -> Result<ActuatedPlant, SimError> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return ActuatedPlant::from_str(text, &format!("models/{name}.toml"));
        }
        let text = std::fs::read_to_string(name_or_path).map_err(|e| SimError::Scenario {
            file: name_or_path.to_string(),
            field: "(file)".into(),
            message: format!(
                "neither a built-in actuated model ({}) nor a readable file: {e}",
                BUILTIN.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
            ),
        })?;
        ActuatedPlant::from_str(&text, name_or_path)
    }

    /// Parse an actuated model file's text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<ActuatedPlant, SimError> {
        let mut m = codegen::ActuatedModel::from_str(text, file).map_err(model_error)?;
        let k = m.kernels();
        let tape = |outputs: &[codegen::NodeId]| {
            Tape::new(&m.arena, &k.arguments, outputs).map_err(|e| SimError::Scenario {
                file: file.to_string(),
                field: "(kernels)".into(),
                message: e.to_string(),
            })
        };
        Ok(ActuatedPlant {
            model: std::sync::Arc::new(m.clone()),
            rhs: tape(&k.rhs)?,
            state_jacobian: tape(&k.state_jacobian)?,
            input_jacobian: tape(&k.input_jacobian)?,
            name: m.name.clone(),
            file: file.to_string(),
            sha256: m.source_sha256.clone(),
            input_names: m.input_names.clone(),
            limits: m.input_limits.clone(),
            time_constants: m.input_time_constants.clone(),
            theta_names: m.theta_names.clone(),
            theta: m.theta_values.clone(),
            compiled: generated::compiled_actuated(&m.source_sha256),
        })
    }

    /// The same plant evaluated by the interpreter only (the compiled kernels' oracle).
    pub fn interpreted(mut self) -> ActuatedPlant {
        self.compiled = None;
        self
    }

    /// The compiled kernels this plant dispatches to, when its file is one the build
    /// compiled.
    pub fn compiled(&self) -> Option<&'static generated::CompiledActuated> {
        self.compiled
    }

    /// The parsed model (what a controller file is checked against).
    pub fn model(&self) -> &codegen::ActuatedModel {
        &self.model
    }

    /// Model name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file it came from.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// SHA-256 of the model file.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// Input names, in kernel order.
    pub fn input_names(&self) -> &[String] {
        &self.input_names
    }

    /// `[min, max]` of each input.
    pub fn limits(&self) -> &[[f64; 2]] {
        &self.limits
    }

    /// The parameters the kernels take (`[identified]`), with their values.
    pub fn parameters(&self) -> impl Iterator<Item = (&str, f64)> {
        self.theta_names
            .iter()
            .map(String::as_str)
            .zip(self.theta.iter().copied())
    }

    /// The same plant with every kernel parameter at the model file's value.
    pub fn with_model_parameters(&self) -> ActuatedPlant {
        let mut p = self.clone();
        p.theta = self.model.theta_values.clone();
        p
    }

    /// Set one of the kernels' parameters (e.g. the current `V_c`, `beta_c`).
    pub fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), SimError> {
        let Some(i) = self.theta_names.iter().position(|n| n == name) else {
            return Err(SimError::Scenario {
                file: self.file.clone(),
                field: name.to_string(),
                message: format!(
                    "not a parameter of the model's kernels ({})",
                    self.theta_names.join(", ")
                ),
            });
        };
        self.theta[i] = value;
        Ok(())
    }

    /// `u` clamped to the limits.
    pub fn clamp(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .zip(&self.limits)
            .map(|(x, [lo, hi])| x.clamp(*lo, *hi))
            .collect()
    }

    fn arguments(&self, eta: &[f64; 6], nu: &[f64; 6], u: &[f64]) -> Vec<f64> {
        let mut x: Vec<f64> = eta.iter().chain(nu).copied().collect();
        x.extend(self.clamp(u));
        x.extend(&self.theta);
        x
    }

    /// `plant_rhs_actuated`: `[η̇; ν̇]` at `u` (clamped to the limits first).
    pub fn rhs(&self, eta: &[f64; 6], nu: &[f64; 6], u: &[f64]) -> [f64; 12] {
        if let Some(c) = self.compiled {
            let mut out = [0.0; 12];
            if (c.rhs)(eta, nu, &self.clamp(u), &self.theta, &mut out).is_some() {
                return out;
            }
        }
        let out = self.rhs.eval(&self.arguments(eta, nu, u));
        std::array::from_fn(|i| out[i])
    }

    /// `∂[η̇; ν̇]/∂[η; ν]` (12×12) and `∂[η̇; ν̇]/∂u` (12×inputs), row-major, at `u`
    /// clamped (the derivative in `u` is the right-hand side's at the clamped value; the
    /// clamp's own derivative, 0 outside the limits, is the actuator model's).
    pub fn jacobians(&self, eta: &[f64; 6], nu: &[f64; 6], u: &[f64]) -> (Vec<f64>, Vec<f64>) {
        if let Some(c) = self.compiled {
            let (mut a, mut b) = (vec![0.0; 144], vec![0.0; 12 * u.len()]);
            let v = self.clamp(u);
            if (c.state_jacobian)(eta, nu, &v, &self.theta, &mut a)
                .and((c.input_jacobian)(eta, nu, &v, &self.theta, &mut b))
                .is_some()
            {
                return (a, b);
            }
        }
        let x = self.arguments(eta, nu, u);
        (self.state_jacobian.eval(&x), self.input_jacobian.eval(&x))
    }

    /// The rate of the whole state: the plant's, and the actuators' lags
    /// `ȧ = (clamp(command) − a)/T` (an actuator without a lag follows its command, so
    /// its position is the clamped command and its rate is not used).
    pub(crate) fn rate(&self, s: &ActuatedState, command: &[f64]) -> ([f64; 12], Vec<f64>) {
        let target = self.clamp(command);
        let used: Vec<f64> = s
            .actuators
            .iter()
            .zip(&target)
            .zip(&self.time_constants)
            .map(|((a, c), t)| if *t > 0.0 { *a } else { *c })
            .collect();
        let f = self.rhs(&s.eta, &s.nu, &used);
        let lag = used
            .iter()
            .zip(&target)
            .zip(&self.time_constants)
            .map(|((a, c), t)| if *t > 0.0 { (c - a) / t } else { 0.0 })
            .collect();
        (f, lag)
    }

    /// One classical Runge–Kutta step of `h` with the command held.
    pub fn step(&self, s: &ActuatedState, command: &[f64], h: f64) -> ActuatedState {
        let x = rk4(&s.flat(), h, |y| {
            let (f, lag) = self.rate(&ActuatedState::from_flat(y), command);
            f.iter().copied().chain(lag).collect()
        });
        let mut next = ActuatedState::from_flat(&x);
        let target = self.clamp(command);
        for (i, t) in self.time_constants.iter().enumerate() {
            if *t <= 0.0 {
                next.actuators[i] = target[i];
            }
        }
        next
    }
}

impl ActuatedState {
    /// `[η, ν, actuators]` as one vector.
    pub fn flat(&self) -> Vec<f64> {
        self.eta
            .iter()
            .chain(&self.nu)
            .chain(&self.actuators)
            .copied()
            .collect()
    }

    /// From `[η, ν, actuators, …]` (anything after the actuators is not read).
    pub fn from_flat(x: &[f64]) -> ActuatedState {
        ActuatedState {
            eta: std::array::from_fn(|i| x[i]),
            nu: std::array::from_fn(|i| x[6 + i]),
            actuators: x[12..].to_vec(),
        }
    }
}

/// One classical Runge–Kutta step of `h` for `ẋ = f(x)`.
/// A model or controller file's error as a [`SimError`], its line (when known) leading
/// the message.
pub(crate) fn model_error(e: codegen::ModelError) -> SimError {
    SimError::Scenario {
        message: match e.line {
            Some(line) => format!("line {line}: {}", e.message),
            None => e.message.clone(),
        },
        file: e.file,
        field: e.field,
    }
}

pub(crate) fn rk4(x: &[f64], h: f64, f: impl Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let moved =
        |k: &[f64], c: f64| -> Vec<f64> { x.iter().zip(k).map(|(a, b)| a + c * b).collect() };
    let k1 = f(x);
    let k2 = f(&moved(&k1, h / 2.0));
    let k3 = f(&moved(&k2, h / 2.0));
    let k4 = f(&moved(&k3, h));
    (0..x.len())
        .map(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
        .collect()
}

/// An open-loop run: the state at every output time.
#[derive(Clone, Debug)]
pub struct OpenLoopRun {
    /// Output times [s].
    pub time: Vec<f64>,
    /// The state at each output time.
    pub states: Vec<ActuatedState>,
}

/// Run `plant` from `start` for `duration` seconds with the commands `command(t)`, by RK4
/// at step `step`, recording every `every` steps. A state that stops being finite is
/// [`SimError::NonFinite`] at its time.
pub fn simulate_open_loop(
    plant: &ActuatedPlant,
    start: ActuatedState,
    command: &dyn Fn(f64) -> Vec<f64>,
    duration: f64,
    step: f64,
    every: usize,
) -> Result<OpenLoopRun, SimError> {
    let steps = (duration / step).round() as usize;
    let mut run = OpenLoopRun {
        time: vec![0.0],
        states: vec![start.clone()],
    };
    let mut s = start;
    for k in 1..=steps {
        let t0 = (k - 1) as f64 * step;
        s = plant.step(&s, &command(t0), step);
        let values = s.eta.iter().chain(&s.nu).chain(&s.actuators);
        if let Some(index) = values.clone().position(|x| !x.is_finite()) {
            return Err(SimError::NonFinite {
                time: k as f64 * step,
                index,
            });
        }
        if k % every.max(1) == 0 || k == steps {
            run.time.push(k as f64 * step);
            run.states.push(s.clone());
        }
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_rest(n_inputs: usize) -> ActuatedState {
        ActuatedState {
            eta: [0.0; 6],
            nu: [0.0; 6],
            actuators: vec![0.0; n_inputs],
        }
    }

    /// A random state of the REMUS 100 envelope (and beyond: saturated fins, reverse
    /// thrust), from a fixed seed.
    fn random_state(k: u64) -> ([f64; 6], [f64; 6], [f64; 3], [f64; 2]) {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k + 1);
        let mut r = |lo: f64, hi: f64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            lo + (hi - lo) * (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let eta = [
            r(-50., 50.),
            r(-50., 50.),
            r(0., 30.),
            r(-0.3, 0.3),
            r(-0.6, 0.6),
            r(-3.1, 3.1),
        ];
        let nu = [
            r(-0.5, 2.6),
            r(-0.4, 0.4),
            r(-0.4, 0.4),
            r(-0.3, 0.3),
            r(-0.3, 0.3),
            r(-0.3, 0.3),
        ];
        let u = [r(-0.4, 0.4), r(-0.4, 0.4), r(-1600., 1600.)];
        (eta, nu, u, [r(0., 0.5), r(-3.1, 3.1)])
    }

    #[test]
    fn compiled_plant_kernels_agree_with_the_interpreter() {
        let compiled = ActuatedPlant::load("remus100").unwrap();
        assert!(
            compiled.compiled().is_some(),
            "models/remus100.toml is compiled"
        );
        for k in 0..200 {
            let (eta, nu, u, current) = random_state(k);
            let mut a = compiled.clone();
            a.set_parameter("V_c", current[0]).unwrap();
            a.set_parameter("beta_c", current[1]).unwrap();
            let b = a.clone().interpreted();
            let close = |x: &[f64], y: &[f64]| {
                x.iter()
                    .zip(y)
                    .all(|(p, q)| (p - q).abs() <= 1e-10 * (1.0 + q.abs()))
            };
            assert!(close(&a.rhs(&eta, &nu, &u), &b.rhs(&eta, &nu, &u)), "{k}");
            let (ja, jb) = (a.jacobians(&eta, &nu, &u), b.jacobians(&eta, &nu, &u));
            assert!(close(&ja.0, &jb.0) && close(&ja.1, &jb.1), "{k}");
        }
    }

    #[test]
    fn full_rpm_with_zero_fins_settles_near_the_specifications_speed() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        let full = |_t: f64| vec![0.0, 0.0, 1525.0];
        let run = simulate_open_loop(&plant, at_rest(3), &full, 200.0, 0.02, 50).unwrap();
        let last = run.states.last().unwrap();
        let before = &run.states[run.states.len() - 11]; // 10 s earlier
        // docs/remus100.md: "with full rpm and zero fins, surge settles near 2.55 m/s"
        assert!((last.nu[0] - 2.55).abs() < 0.02, "surge {}", last.nu[0]);
        assert!(
            (last.nu[0] - before.nu[0]).abs() < 1e-4,
            "still accelerating"
        );
        assert!((last.actuators[2] - 1525.0).abs() < 1e-6);
        // the propeller's torque rolls it to a small steady angle (balanced by the
        // CG's restoring moment), which through M's roll–sway coupling leaves a slight
        // sway; no turn without fins
        let roll_change = (last.eta[3] - before.eta[3]).abs();
        assert!(last.eta[3].abs() < 0.05 && roll_change < 1e-6, "{last:?}");
        assert!(
            last.nu[1].abs() < 1e-3 && last.nu[5].abs() < 1e-9,
            "{last:?}"
        );
    }

    #[test]
    fn commands_beyond_the_limits_are_clamped_and_lagged() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        let hard_over = |_t: f64| vec![1.0, -1.0, 5000.0];
        let run = simulate_open_loop(&plant, at_rest(3), &hard_over, 1.0, 0.01, 10).unwrap();
        let limit = 15f64.to_radians();
        let after = |t: f64| &run.states[(t / 0.1).round() as usize];
        // a first-order lag of 0.1 s: 1 − e^{-1} of the way after 0.1 s
        let frac = after(0.1).actuators[0] / limit;
        assert!((frac - (1.0 - (-1f64).exp())).abs() < 1e-6, "{frac}");
        assert!(after(1.0).actuators[0] <= limit && after(1.0).actuators[1] >= -limit);
        assert!(after(1.0).actuators[2] <= 1525.0);
        let e = plant.clone().set_parameter("nope", 1.0).unwrap_err();
        assert!(e.to_string().contains("V_c, beta_c"), "{e}");
    }
}
