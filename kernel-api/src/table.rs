//! One interface to a model's kernels, whether compiled in (`generated::<model>::TABLE`,
//! emitted by the generator) or interpreted from a model file at run time
//! (`codegen::InterpretedModel`): kernels by name, with their input and output lengths,
//! evaluated through slices. Lengths are checked; a wrong call is an error value, never a
//! panic.

use crate::interval::Interval;

/// Name, inputs and output length of one kernel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KernelSpec {
    /// Kernel (function) name.
    pub name: String,
    /// `(argument name, length)` in argument order.
    pub inputs: Vec<(String, usize)>,
    /// Length of the row-major output (`rows · cols`).
    pub outputs: usize,
    /// Output rows.
    pub rows: usize,
    /// Output columns.
    pub cols: usize,
    /// One-line summary the generator writes into the kernel's doc comment.
    pub summary: String,
    /// The paper's equation(s) the kernel implements.
    pub equation: String,
}

/// A kernel call that does not fit the kernel.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    /// No kernel has this index or name.
    #[error("model `{model}` has no kernel `{kernel}`")]
    UnknownKernel {
        /// Model name.
        model: String,
        /// The index or name asked for.
        kernel: String,
    },
    /// The kernel has no interval version.
    #[error("model `{model}` has no interval version of kernel `{kernel}`")]
    NoIntervalKernel {
        /// Model name.
        model: String,
        /// Kernel name.
        kernel: String,
    },
    /// Wrong number of input slices.
    #[error("kernel `{kernel}` takes {expected} inputs, got {got}")]
    Arity {
        /// Kernel name.
        kernel: String,
        /// Inputs it takes.
        expected: usize,
        /// Inputs given.
        got: usize,
    },
    /// An input or the output has the wrong length.
    #[error("kernel `{kernel}`: `{argument}` must have {expected} entries, got {got}")]
    Length {
        /// Kernel name.
        kernel: String,
        /// Argument name (`out` for the output).
        argument: String,
        /// Length it needs.
        expected: usize,
        /// Length given.
        got: usize,
    },
}

/// What code that handles any model needs to know besides the kernels: the parameters,
/// the layout of the adaptive state, the declared region, the structural facts used at
/// run time, and the actuators.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelLayout {
    /// Model file (relative, as compiled or as given).
    pub file: String,
    /// Names of Θ, in order.
    pub theta_names: Vec<String>,
    /// Nominal Θ from the file.
    pub theta_nominal: Vec<f64>,
    /// Layout of the adaptive closed-loop state.
    pub adaptive: crate::AdaptiveLayout,
    /// Declared velocity box.
    pub velocity_max: [f64; 6],
    /// Declared pitch bound.
    pub theta_max: f64,
    /// Thrusters, when the model has them.
    pub actuators: Option<crate::Actuators>,
    /// What the generator proves about the model's kernels (the certificates' region
    /// arguments rest on these): computed from the same derivation for compiled and
    /// interpreted models.
    pub facts: crate::StructuralFacts,
    /// For an identifiable parameterisation: how its parameters combine the model file's.
    pub reduction: Option<crate::Reduction>,
}

impl ModelLayout {
    /// Names and nominal values of the plant's parameters as the model file declares
    /// them (what a scenario's `[plant]` and `disturbance` refer to): the file's own for a
    /// reduced model, else this model's.
    pub fn plant_parameters(&self) -> (&[String], &[f64]) {
        match &self.reduction {
            Some(r) => (&r.full_names, &r.full_nominal),
            None => (&self.theta_names, &self.theta_nominal),
        }
    }

    /// Number of identified parameters.
    pub fn n_theta(&self) -> usize {
        self.theta_names.len()
    }

    /// Size of the stiff block `[η; v; θ̂]` of the adaptive loop.
    pub fn n_stiff(&self) -> usize {
        12 + self.n_theta()
    }

    /// Index of `Z[i][j]` (either order) in the packed memory.
    pub fn memory_index(&self, i: usize, j: usize) -> usize {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        crate::AdaptiveLayout::packed(self.n_theta(), i, j)
    }
}

/// A model's kernels behind one interface.
pub trait KernelTable: Send + Sync {
    /// Model name.
    fn model_name(&self) -> &str;
    /// Parameters, state layout, region, facts and actuators of the model.
    fn layout(&self) -> &ModelLayout;
    /// SHA-256 of the model file the kernels come from.
    fn source_sha256(&self) -> &str;
    /// Every kernel, in a fixed order (the index used by [`KernelTable::eval`]).
    fn specs(&self) -> &[KernelSpec];
    /// Whether the kernels are compiled Rust (`true`) or interpreted (`false`).
    fn compiled(&self) -> bool;
    /// Evaluate kernel `kernel` (an index into [`KernelTable::specs`]) into `out`.
    fn eval(&self, kernel: usize, inputs: &[&[f64]], out: &mut [f64]) -> Result<(), TableError>;

    /// Evaluate kernel `kernel` on `n` states: `inputs[i]` holds `n` rows of argument `i`
    /// back to back, or one row shared by every state; `out` receives `n` rows. Compiled
    /// tables evaluate the kernels in `codegen::generate::BATCHED` with their
    /// structure-of-arrays `_lanes` versions, [`LANES`] states at a time (bit-identical
    /// to row-by-row calls: the lanes are independent and Rust never fuses operations);
    /// this default calls [`KernelTable::eval`] row by row.
    fn eval_batch(
        &self,
        kernel: usize,
        inputs: &[&[f64]],
        n: usize,
        out: &mut [f64],
    ) -> Result<(), TableError> {
        let spec = check_batch(self.model_name(), self.specs(), kernel, inputs, n, out)?;
        eval_row_by_row(self, spec, kernel, inputs, out)
    }

    /// Evaluate kernel `kernel` in interval arithmetic: every output encloses the kernel's
    /// exact value for every input inside `inputs` ([`crate::interval`]). Compiled models
    /// have interval versions of the kernels in `codegen::generate::INTERVAL` only.
    fn eval_interval(
        &self,
        kernel: usize,
        inputs: &[&[Interval]],
        out: &mut [Interval],
    ) -> Result<(), TableError> {
        let _ = (inputs, out);
        Err(TableError::NoIntervalKernel {
            model: self.model_name().to_string(),
            kernel: self
                .specs()
                .get(kernel)
                .map_or_else(|| format!("#{kernel}"), |s| s.name.clone()),
        })
    }

    /// Index of a kernel (an error when this model has no such kernel).
    fn kernel_index(&self, id: crate::KernelId) -> Result<usize, TableError> {
        self.index(id.name())
    }

    /// Index of a kernel by name.
    fn index(&self, name: &str) -> Result<usize, TableError> {
        self.specs()
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| TableError::UnknownKernel {
                model: self.model_name().to_string(),
                kernel: name.to_string(),
            })
    }
}

/// Check a call against its spec: the kernel exists, and every length matches.
pub fn check<'a, T>(
    model: &str,
    specs: &'a [KernelSpec],
    kernel: usize,
    inputs: &[&[T]],
    out: &[T],
) -> Result<&'a KernelSpec, TableError> {
    check_batch(model, specs, kernel, inputs, 1, out)
}

/// A checked slice as a fixed-size array reference (used by the emitted tables).
pub fn arg<'a, T, const N: usize>(
    kernel: &str,
    argument: &str,
    x: &'a [T],
) -> Result<&'a [T; N], TableError> {
    x.try_into().map_err(|_| TableError::Length {
        kernel: kernel.to_string(),
        argument: argument.to_string(),
        expected: N,
        got: x.len(),
    })
}

/// States per structure-of-arrays call in [`KernelTable::eval_batch`].
pub const LANES: usize = 8;

/// Row `r` of a batch argument (`x` itself when it is one shared row of length `len`).
pub fn batch_row(x: &[f64], len: usize, r: usize) -> &[f64] {
    if x.len() == len {
        x
    } else {
        &x[r * len..(r + 1) * len]
    }
}

/// A checked batch call (see [`check_batch`]) one state at a time through
/// [`KernelTable::eval`].
pub fn eval_row_by_row<T: KernelTable + ?Sized>(
    table: &T,
    spec: &KernelSpec,
    kernel: usize,
    inputs: &[&[f64]],
    out: &mut [f64],
) -> Result<(), TableError> {
    if spec.outputs == 0 {
        return Ok(());
    }
    let mut rows: Vec<&[f64]> = Vec::with_capacity(inputs.len());
    for (r, o) in out.chunks_exact_mut(spec.outputs).enumerate() {
        rows.clear();
        rows.extend(
            inputs
                .iter()
                .zip(&spec.inputs)
                .map(|(x, (_, len))| batch_row(x, *len, r)),
        );
        table.eval(kernel, &rows, o)?;
    }
    Ok(())
}

/// Check a batch call: the kernel exists, every input has `n` rows or one, `out` `n` rows.
pub fn check_batch<'a, T>(
    model: &str,
    specs: &'a [KernelSpec],
    kernel: usize,
    inputs: &[&[T]],
    n: usize,
    out: &[T],
) -> Result<&'a KernelSpec, TableError> {
    let spec = specs.get(kernel).ok_or_else(|| TableError::UnknownKernel {
        model: model.to_string(),
        kernel: format!("#{kernel}"),
    })?;
    if inputs.len() != spec.inputs.len() {
        return Err(TableError::Arity {
            kernel: spec.name.clone(),
            expected: spec.inputs.len(),
            got: inputs.len(),
        });
    }
    let length = |argument: &str, expected: usize, got: usize| TableError::Length {
        kernel: spec.name.clone(),
        argument: argument.to_string(),
        expected,
        got,
    };
    for ((name, len), x) in spec.inputs.iter().zip(inputs) {
        if x.len() != len * n && x.len() != *len {
            return Err(length(name, len * n, x.len()));
        }
    }
    if out.len() != spec.outputs * n {
        return Err(length("out", spec.outputs * n, out.len()));
    }
    Ok(spec)
}

/// Argument `x` of states `first .. first + count` as `N` lanes-wide rows (lanes past
/// `count` repeat the last state; their results are dropped by [`scatter_lanes`]).
pub fn gather_lanes<const L: usize, const N: usize>(
    x: &[f64],
    first: usize,
    count: usize,
) -> [[f64; L]; N] {
    let mut a = [[0.0; L]; N];
    for lane in 0..L {
        let row = batch_row(x, N, first + lane.min(count - 1));
        for (j, v) in row.iter().enumerate() {
            a[j][lane] = *v;
        }
    }
    a
}

/// The structural non-zeros `r` of `count` states (in the order of `nonzeros`, `(row,
/// col)` pairs of a `cols`-wide output) into their rows of `out` (zero elsewhere).
pub fn scatter_lanes<const L: usize, const K: usize>(
    r: &[[f64; L]; K],
    nonzeros: &[(usize, usize)],
    cols: usize,
    n_out: usize,
    count: usize,
    out: &mut [f64],
) {
    for lane in 0..count {
        let o = &mut out[lane * n_out..(lane + 1) * n_out];
        o.fill(0.0);
        for (m, (row, col)) in nonzeros.iter().enumerate() {
            o[row * cols + col] = r[m][lane];
        }
    }
}
