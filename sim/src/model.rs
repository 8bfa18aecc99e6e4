//! The model a scenario runs: a compiled model (`generated::MODELS`) or a model file read
//! at run time and interpreted, behind [`kernel_api::KernelTable`], with every call checked
//! the way the typed API checks it (finite inputs, pitch outside the margin of
//! `θ = ±π/2`). Sizes (Θ, the adaptive state) are the model's, known at run time.

use std::path::Path;
use std::sync::Arc;

use generated::{ControlGains, KernelError};
use kernel_api::{KernelId, KernelTable, ModelLayout};

use crate::SimError;

/// A compiled or interpreted model, shared cheaply.
#[derive(Clone)]
pub struct Model {
    table: Arc<dyn KernelTable>,
    /// The model file's text: embedded in the binary for a compiled model, as read for
    /// an interpreted one (checks and re-derivations never re-read a file by path).
    source: Arc<str>,
    /// Kernel indices, looked up once.
    idx: Indices,
    margin: f64,
}

#[derive(Clone, Copy, Debug)]
struct Indices {
    ideal_rhs: usize,
    ideal_jacobian: usize,
    adaptive_rhs: usize,
    adaptive_rhs_applied: usize,
    adaptive_jacobian: usize,
    ideal_control: usize,
    adaptive_control: usize,
    reference_velocity: usize,
    filtered_regressor: usize,
    regressor_signals: usize,
    inertia: usize,
    plant_rhs: usize,
}

/// A `&'static` compiled table behind an `Arc`.
struct Compiled(&'static dyn KernelTable);

impl KernelTable for Compiled {
    fn model_name(&self) -> &str {
        self.0.model_name()
    }
    fn layout(&self) -> &ModelLayout {
        self.0.layout()
    }
    fn source_sha256(&self) -> &str {
        self.0.source_sha256()
    }
    fn specs(&self) -> &[kernel_api::KernelSpec] {
        self.0.specs()
    }
    fn compiled(&self) -> bool {
        true
    }
    fn eval(
        &self,
        k: usize,
        inputs: &[&[f64]],
        out: &mut [f64],
    ) -> Result<(), kernel_api::TableError> {
        self.0.eval(k, inputs, out)
    }
    fn eval_batch(
        &self,
        k: usize,
        inputs: &[&[f64]],
        n: usize,
        out: &mut [f64],
    ) -> Result<(), kernel_api::TableError> {
        self.0.eval_batch(k, inputs, n, out)
    }
    fn eval_interval(
        &self,
        k: usize,
        inputs: &[&[kernel_api::Interval]],
        out: &mut [kernel_api::Interval],
    ) -> Result<(), kernel_api::TableError> {
        self.0.eval_interval(k, inputs, out)
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Model({}, {})",
            self.name(),
            if self.compiled() {
                "compiled"
            } else {
                "interpreted"
            }
        )
    }
}

impl Model {
    fn from_table(
        table: Arc<dyn KernelTable>,
        source: Arc<str>,
        file: &str,
    ) -> Result<Model, SimError> {
        let find = |id: KernelId| {
            table.kernel_index(id).map_err(|e| SimError::Scenario {
                file: file.to_string(),
                field: "model".into(),
                message: e.to_string(),
            })
        };
        let idx = Indices {
            ideal_rhs: find(KernelId::IdealClosedLoopRhs)?,
            ideal_jacobian: find(KernelId::IdealClosedLoopJacobian)?,
            adaptive_rhs: find(KernelId::AdaptiveClosedLoopRhs)?,
            adaptive_rhs_applied: find(KernelId::AdaptiveClosedLoopRhsApplied)?,
            adaptive_jacobian: find(KernelId::AdaptiveClosedLoopStiffJacobian)?,
            ideal_control: find(KernelId::IdealControl)?,
            adaptive_control: find(KernelId::AdaptiveControl)?,
            reference_velocity: find(KernelId::ReferenceVelocity)?,
            filtered_regressor: find(KernelId::FilteredRegressor)?,
            regressor_signals: find(KernelId::RegressorSignals)?,
            inertia: find(KernelId::Inertia)?,
            plant_rhs: find(KernelId::PlantRhs)?,
        };
        Ok(Model {
            table,
            source,
            idx,
            margin: generated::vehicle::DEFAULT_SINGULARITY_MARGIN,
        })
    }

    /// A compiled model by name (`remus`, `bluerov2`, `toy`, …).
    pub fn compiled_by_name(name: &str) -> Option<Model> {
        let t = generated::MODELS.iter().find(|t| t.model_name() == name)?;
        Model::compiled_table(*t, name).ok()
    }

    /// Names of the models compiled into this build (`remus`, `bluerov2`, …).
    pub fn compiled_names() -> Vec<String> {
        generated::MODELS
            .iter()
            .map(|t| t.model_name().to_string())
            .collect()
    }

    /// A compiled table with its embedded source text.
    fn compiled_table(t: &'static dyn KernelTable, file: &str) -> Result<Model, SimError> {
        let source =
            generated::embedded_source(&t.layout().file).ok_or_else(|| SimError::Scenario {
                file: file.to_string(),
                field: "model".into(),
                message: format!(
                    "compiled model `{}` has no embedded source `{}`",
                    t.model_name(),
                    t.layout().file
                ),
            })?;
        Model::from_table(Arc::new(Compiled(t)), source.into(), file)
    }

    /// A model by compiled name, or a model file: a file with the bytes of a compiled
    /// model uses the compiled kernels, any other file is interpreted.
    pub fn load(name_or_path: &str, file: &str) -> Result<Model, SimError> {
        if let Some(m) = Model::compiled_by_name(name_or_path) {
            return Ok(m);
        }
        let err = |message: String| SimError::Scenario {
            file: file.to_string(),
            field: "model".into(),
            message,
        };
        let path = Path::new(name_or_path);
        let bytes = std::fs::read(path).map_err(|e| {
            let compiled: Vec<&str> = generated::MODELS.iter().map(|t| t.model_name()).collect();
            err(format!(
                "`{name_or_path}` is neither a compiled model ({}) nor a readable model file ({e})",
                compiled.join(", ")
            ))
        })?;
        let sha = codegen::sha256_hex(&bytes);
        if let Some(t) = generated::MODELS.iter().find(|t| t.source_sha256() == sha) {
            return Model::compiled_table(*t, file);
        }
        let text = String::from_utf8(bytes)
            .map_err(|e| err(format!("{name_or_path}: not UTF-8 text: {e}")))?;
        let parsed =
            codegen::Model::from_str(&text, name_or_path).map_err(|e| err(e.to_string()))?;
        let interpreted =
            codegen::InterpretedModel::from_model(&parsed).map_err(|e| err(e.to_string()))?;
        Model::from_table(Arc::new(interpreted), text.into(), file)
    }

    /// The identifiable parameterisation of this model (proportional regressor columns
    /// merged, see `codegen::reparameterise`): compiled when the build generated it for
    /// this exact file, else derived from the model file and interpreted. `None` when the
    /// model has no proportional columns (it is its own identifiable parameterisation).
    pub fn identifiable(&self, file: &str) -> Result<Option<Model>, SimError> {
        if self.layout().reduction.is_some() {
            return Ok(Some(self.clone()));
        }
        if self.layout().facts.proportional_columns.is_empty() {
            return Ok(None);
        }
        let name = format!("{}_identifiable", self.name());
        if let Some(t) = generated::IDENTIFIABLE
            .iter()
            .find(|t| t.model_name() == name && t.source_sha256() == self.sha256())
        {
            return Model::from_table(Arc::new(Compiled(*t)), self.source.clone(), file)
                .map(|m| Some(m.with_margin(self.margin)));
        }
        let err = |message: String| SimError::Scenario {
            file: file.to_string(),
            field: "adaptive.parameterisation".into(),
            message,
        };
        let full = self.parsed().map_err(|e| err(e.to_string()))?;
        let reduced = codegen::reparameterise::identifiable(&full)
            .map_err(|e| err(e.to_string()))?
            .ok_or_else(|| err("the model file has no proportional regressor columns".into()))?;
        let interpreted =
            codegen::InterpretedModel::from_model(&reduced).map_err(|e| err(e.to_string()))?;
        Model::from_table(Arc::new(interpreted), self.source.clone(), file)
            .map(|m| Some(m.with_margin(self.margin)))
    }

    /// The same model with another singularity margin.
    pub fn with_margin(mut self, margin: f64) -> Model {
        self.margin = margin;
        self
    }

    /// Model name.
    pub fn name(&self) -> &str {
        self.table.model_name()
    }

    /// SHA-256 of the model file.
    pub fn sha256(&self) -> &str {
        self.table.source_sha256()
    }

    /// The model file's text (embedded for a compiled model): what `auv check`, the
    /// export and the identifiable parameterisation parse, from any working folder.
    pub fn source_text(&self) -> &str {
        &self.source
    }

    /// The parsed model file (for checks and re-derivation), named by its file.
    pub fn parsed(&self) -> Result<codegen::Model, codegen::ModelError> {
        codegen::Model::from_str(&self.source, &self.layout().file)
    }

    /// Whether the kernels are compiled (else interpreted).
    pub fn compiled(&self) -> bool {
        self.table.compiled()
    }

    /// Parameters, layout, region, actuators.
    pub fn layout(&self) -> &ModelLayout {
        self.table.layout()
    }

    /// Number of identified parameters.
    pub fn n_theta(&self) -> usize {
        self.layout().n_theta()
    }

    fn call(
        &self,
        t: f64,
        k: usize,
        pitch: f64,
        inputs: &[(&'static str, &[f64])],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let kernel = |source| SimError::Kernel { time: t, source };
        // gains and parameters were checked finite when the scenario was loaded; the
        // states and the trajectory are checked on every call
        for (name, x) in inputs
            .iter()
            .filter(|(n, _)| matches!(*n, "state" | "eta" | "nu" | "traj" | "signals" | "w"))
        {
            if let Some(index) = x.iter().position(|v| !v.is_finite()) {
                return Err(kernel(KernelError::NonFinite {
                    input: name,
                    index,
                    value: x[index],
                }));
            }
        }
        generated::vehicle::check_pitch(pitch, self.margin).map_err(kernel)?;
        // at most twelve arguments: no allocation in the step loop
        let mut slices: [&[f64]; 12] = [&[]; 12];
        for (slot, (_, x)) in slices.iter_mut().zip(inputs) {
            *slot = x;
        }
        let n = inputs.len().min(12);
        self.table
            .eval(k, &slices[..n], out)
            .map_err(|e| SimError::Io {
                path: format!("model `{}`", self.name()),
                message: e.to_string(),
            })
    }

    /// `[η̇; v̇]` of the ideal closed loop at `x = [η; v]`.
    pub fn ideal_closed_loop_rhs(
        &self,
        t: f64,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        theta: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let inputs = [
            ("state", x),
            ("traj", &traj[..]),
            ("kp", &g.kp[..]),
            ("kd", &g.kd[..]),
            ("params", theta),
        ];
        self.call(t, self.idx.ideal_rhs, x[4], &inputs, out)
    }

    /// `∂[η̇; v̇]/∂[η; v]` (row-major 12×12).
    pub fn ideal_closed_loop_jacobian(
        &self,
        t: f64,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        theta: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let inputs = [
            ("state", x),
            ("traj", &traj[..]),
            ("kp", &g.kp[..]),
            ("kd", &g.kd[..]),
            ("params", theta),
        ];
        self.call(t, self.idx.ideal_jacobian, x[4], &inputs, out)
    }

    /// One of the adaptive loop's kernels: they share `[state, traj, kp, kd, gamma, k_theta,
    /// (filter = [λ_f, 1/ε_m]), params, (tau_applied)]`, the bracketed ones where the
    /// kernel takes them. A fixed array, so the step loop does not allocate.
    #[allow(clippy::too_many_arguments)]
    fn call_adaptive(
        &self,
        t: f64,
        k: usize,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        a: &AdaptiveGains,
        theta: &[f64],
        with_filter: bool,
        tau_applied: Option<&[f64; 6]>,
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let filter = [a.lambda_f, 1.0 / a.eps_m];
        let mut inputs: [(&'static str, &[f64]); 9] = [
            ("state", x),
            ("traj", &traj[..]),
            ("kp", &g.kp[..]),
            ("kd", &g.kd[..]),
            ("gamma", &a.gamma[..]),
            ("k_theta", &a.k_theta[..]),
            ("filter", &filter[..]),
            ("params", theta),
            ("tau_applied", tau_applied.map_or(&[][..], |t| &t[..])),
        ];
        let mut n = 9;
        if tau_applied.is_none() {
            n -= 1;
        }
        if !with_filter {
            inputs.copy_within(7..n, 6);
            n -= 1;
        }
        self.call(t, k, x[4], &inputs[..n], out)
    }

    /// Adaptive closed-loop right-hand side.
    #[allow(clippy::too_many_arguments)]
    pub fn adaptive_closed_loop_rhs(
        &self,
        t: f64,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        a: &AdaptiveGains,
        theta: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let k = self.idx.adaptive_rhs;
        self.call_adaptive(t, k, x, traj, g, a, theta, true, None, out)
    }

    /// Adaptive closed-loop right-hand side when the plant receives `tau_applied` (the
    /// thrusters' `T u`) instead of the controller's `τ`.
    #[allow(clippy::too_many_arguments)]
    pub fn adaptive_closed_loop_rhs_applied(
        &self,
        t: f64,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        a: &AdaptiveGains,
        theta: &[f64],
        tau_applied: &[f64; 6],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let k = self.idx.adaptive_rhs_applied;
        self.call_adaptive(t, k, x, traj, g, a, theta, true, Some(tau_applied), out)
    }

    /// The stiff `[η; v; θ̂]` block of the adaptive loop's Jacobian (row-major).
    #[allow(clippy::too_many_arguments)]
    pub fn adaptive_closed_loop_stiff_jacobian(
        &self,
        t: f64,
        x: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        a: &AdaptiveGains,
        theta: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let k = self.idx.adaptive_jacobian;
        self.call_adaptive(t, k, x, traj, g, a, theta, false, None, out)
    }

    /// The control law with parameters `theta` (the true Θ for the ideal controller, θ̂
    /// for the adaptive one: both are `Φ(η₂, v, v_r, v̇_r) θ − Jᵀe − K_D s`).
    #[allow(clippy::too_many_arguments)]
    pub fn control(
        &self,
        t: f64,
        adaptive: bool,
        eta: &[f64],
        nu: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        theta: &[f64],
        out: &mut [f64; 6],
    ) -> Result<(), SimError> {
        let k = if adaptive {
            self.idx.adaptive_control
        } else {
            self.idx.ideal_control
        };
        let inputs = [
            ("eta", eta),
            ("nu", nu),
            ("traj", &traj[..]),
            ("kp", &g.kp[..]),
            ("kd", &g.kd[..]),
            ("params", theta),
        ];
        self.call(t, k, eta[4], &inputs, out)
    }

    /// `v_r`, eq (29).
    pub fn reference_velocity(
        &self,
        t: f64,
        eta: &[f64],
        traj: &[f64; 18],
        g: &ControlGains,
        out: &mut [f64; 6],
    ) -> Result<(), SimError> {
        let inputs = [("eta", eta), ("traj", &traj[..]), ("kp", &g.kp[..])];
        self.call(t, self.idx.reference_velocity, eta[4], &inputs, out)
    }

    /// `Φ_f` (6×Θ, row-major) from the filter states.
    pub fn filtered_regressor(
        &self,
        t: f64,
        signals: &[f64],
        nu: &[f64],
        w: &[f64],
        lambda_f: f64,
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let inputs = [
            ("signals", signals),
            ("nu", nu),
            ("w", w),
            ("lambda_f", &[lambda_f][..]),
        ];
        self.call(t, self.idx.filtered_regressor, 0.0, &inputs, out)
    }

    /// Number of distinct regressor signals (the filters' inputs besides `v` and `τ`).
    pub fn regressor_signal_count(&self) -> usize {
        self.table.specs()[self.idx.regressor_signals].outputs
    }

    /// The regressor signals at `(η, v)` into `out`
    /// ([`Model::regressor_signal_count`] long), eqs (26)-(27).
    pub fn regressor_signals(
        &self,
        t: f64,
        eta: &[f64],
        nu: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let inputs = [("eta", &eta[3..6]), ("nu", nu)];
        self.call(t, self.idx.regressor_signals, eta[4], &inputs, out)
    }

    /// Plant right-hand side `[η̇; v̇]` for a given `τ`, eqs (11)-(12).
    #[allow(clippy::too_many_arguments)]
    pub fn plant_rhs(
        &self,
        t: f64,
        eta: &[f64],
        nu: &[f64],
        tau: &[f64; 6],
        theta: &[f64],
        out: &mut [f64],
    ) -> Result<(), SimError> {
        let inputs = [
            ("eta", eta),
            ("nu", nu),
            ("tau", &tau[..]),
            ("params", theta),
        ];
        self.call(t, self.idx.plant_rhs, eta[4], &inputs, out)
    }

    /// Every kernel of the model, in table order: names, argument lengths, output shape
    /// and the generator's summary (what bindings list and call by index).
    pub fn kernel_specs(&self) -> &[kernel_api::KernelSpec] {
        self.table.specs()
    }

    /// Margin (rad) to `θ = ±π/2` inside which the checked kernels refuse a state.
    pub fn singularity_margin(&self) -> f64 {
        self.margin
    }

    /// Kernel `k` on `n` states ([`kernel_api::KernelTable::eval_batch`]: inputs of `n`
    /// rows or one shared row; the compiled `_lanes` kernels where they exist), with only
    /// the lengths checked, like [`Model::eval_index`].
    pub fn eval_batch_index(
        &self,
        k: usize,
        inputs: &[&[f64]],
        n: usize,
        out: &mut [f64],
    ) -> Result<(), kernel_api::TableError> {
        self.table.eval_batch(k, inputs, n, out)
    }

    /// Kernel `k` (an index into [`Model::kernel_specs`]) with only its lengths checked:
    /// for callers that validate the values themselves (the Python bindings check every
    /// entry for NaN and the pitch against [`Model::singularity_margin`] first).
    pub fn eval_index(
        &self,
        k: usize,
        inputs: &[&[f64]],
        out: &mut [f64],
    ) -> Result<(), kernel_api::TableError> {
        self.table.eval(k, inputs, out)
    }

    /// Any kernel with checked inputs (`(name, values)` in argument order), into a new
    /// vector; `pitch` is checked against the singularity margin. For analyses outside the
    /// step loop (certificates), where one allocation per call does not matter.
    pub fn eval_kernel(
        &self,
        kernel: KernelId,
        pitch: f64,
        inputs: &[(&'static str, &[f64])],
    ) -> Result<Vec<f64>, SimError> {
        let k = self.table.kernel_index(kernel).map_err(|e| SimError::Io {
            path: format!("model `{}`", self.name()),
            message: e.to_string(),
        })?;
        let mut out = vec![0.0; self.table.specs()[k].outputs];
        self.call(0.0, k, pitch, inputs, &mut out)?;
        Ok(out)
    }

    /// Any kernel in interval arithmetic (`(name, boxes)` in argument order): every output
    /// encloses the kernel's exact value for every input in the boxes. Compiled models
    /// have interval versions of `codegen::generate::INTERVAL` only.
    pub fn eval_kernel_interval(
        &self,
        kernel: KernelId,
        inputs: &[(&'static str, &[kernel_api::Interval])],
    ) -> Result<Vec<kernel_api::Interval>, SimError> {
        let io = |e: kernel_api::TableError| SimError::Io {
            path: format!("model `{}`", self.name()),
            message: e.to_string(),
        };
        let k = self.table.kernel_index(kernel).map_err(io)?;
        let spec = &self.table.specs()[k];
        let mut out = vec![kernel_api::Interval::ENTIRE; spec.outputs];
        let slices: Vec<&[kernel_api::Interval]> = inputs.iter().map(|(_, x)| *x).collect();
        self.table.eval_interval(k, &slices, &mut out).map_err(io)?;
        Ok(out)
    }

    /// `M` (row-major 6×6).
    pub fn inertia(&self, theta: &[f64]) -> Result<[f64; 36], SimError> {
        let mut m = [0.0; 36];
        self.call(0.0, self.idx.inertia, 0.0, &[("params", theta)], &mut m)?;
        Ok(m)
    }
}

/// Settings of the adaptive law in kernel form (model-sized).
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptiveGains {
    /// Diagonal of `Γ`.
    pub gamma: Vec<f64>,
    /// Diagonal of `K_θ`.
    pub k_theta: Vec<f64>,
    /// Filter gain `λ_f`.
    pub lambda_f: f64,
    /// Memory `ε_m`.
    pub eps_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_compiled_model_carries_the_text_it_was_built_from() {
        let m = Model::compiled_by_name("remus").unwrap();
        assert_eq!(m.source_text(), include_str!("../../models/remus.toml"));
        assert_eq!(codegen::sha256_hex(m.source_text().as_bytes()), m.sha256());
        // parsed from the embedded text, not from a path relative to the working folder
        let parsed = m.parsed().unwrap();
        assert_eq!(parsed.file, "models/remus.toml");
        assert_eq!(parsed.theta_names, m.layout().theta_names);
        // the identifiable parameterisation is derived from the same text
        let reduced = m.identifiable("test").unwrap().unwrap();
        assert_eq!(reduced.source_text(), m.source_text());
        for (file, text) in generated::SOURCES {
            assert_eq!(generated::embedded_source(file), Some(*text));
        }
    }
}
