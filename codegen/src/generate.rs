//! Top level of the generator: a model (or trajectory) file in, one formatted Rust
//! source file out, plus a report of every kernel's shape, sparsity and cost.

use std::time::Instant;

use proc_macro2::{Literal, TokenStream};
use quote::quote;

use crate::derive::{DeriveError, derive, derive_trajectory};
use crate::emit::{EmitError, OpCount, emit_kernel, format_file, sign_helper};
use crate::model::{Model, ModelError, Trajectory};

/// Kernels that also get a structure-of-arrays `NAME_lanes::<L>` version (for sampling
/// and Monte Carlo use).
pub const BATCHED: &[&str] = &[
    "rotation",
    "plant_rhs",
    "controller_regressor",
    "ideal_closed_loop_rhs",
    "virtual_jacobian_ideal",
    "virtual_jacobian_ideal_sym",
];

/// Kernels that also get an interval-arithmetic version `interval::NAME` (the verifier's
/// enclosures over a region, and the rounding of the kernels themselves inside its proofs):
/// the same printed body, on [`crate::Interval`]s.
pub const INTERVAL: &[&str] = &[
    "inertia",
    "rotation",
    "reference_velocity",
    "reference_acceleration",
    "controller_regressor",
    "kinematic_jacobian",
    "ideal_control",
    "ideal_feedforward_jacobian",
    "ideal_control_jacobian",
    "virtual_jacobian_ideal",
    "virtual_jacobian_ideal_sym",
    "virtual_jacobian_adaptive_sym",
];

/// Shape, sparsity and cost of one generated kernel.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelReport {
    /// Kernel name.
    pub name: String,
    /// Output rows.
    pub rows: usize,
    /// Output columns.
    pub cols: usize,
    /// Structural non-zeros.
    pub nonzeros: usize,
    /// Operation count.
    pub ops: OpCount,
    /// Paper equation.
    pub equation: String,
}

impl KernelReport {
    /// The header of [`KernelReport::row`]'s table (`auv codegen` prints it).
    pub fn header() -> String {
        format!(
            "{:<40} {:>9} {:>8} {:>8} {:>6}",
            "kernel", "shape", "nonzero", "ops", "libm"
        )
    }

    /// One row of the kernel table: `label` (the name, or `trajectory NAME`), shape,
    /// structural non-zeros, operations and libm calls, indented by two spaces.
    pub fn row(&self, label: &str) -> String {
        format!(
            "  {label:<38} {:>9} {:>8} {:>8} {:>6}",
            format!("{}x{}", self.rows, self.cols),
            self.nonzeros,
            self.ops.total(),
            self.ops.libm
        )
    }

    fn of(k: &crate::emit::Kernel, em: &crate::emit::EmittedKernel) -> KernelReport {
        KernelReport {
            name: k.name.clone(),
            rows: k.rows,
            cols: k.cols,
            nonzeros: em.nonzeros,
            ops: em.ops,
            equation: k.equation.clone(),
        }
    }
}

/// A generated source file.
#[derive(Clone, Debug)]
pub struct GeneratedSource {
    /// Module (and file stem) name.
    pub module: String,
    /// Formatted Rust source of the kernels (`<module>.rs`): constants and pure functions
    /// on `f64` arrays, no crates and no `crate::` paths, so it compiles with `rustc` alone.
    pub source: String,
    /// Formatted Rust source of the glue (`<module>_glue.rs`) that binds the kernels to
    /// the run-time crate `kernel-api`: the structural facts, the interval versions and
    /// the kernel table. Included in the same module as the kernels. `None` for
    /// trajectories (plain kernels only).
    pub glue: Option<String>,
    /// Per-kernel report.
    pub kernels: Vec<KernelReport>,
    /// Seconds spent deriving and emitting (not part of the output bytes).
    pub wall_seconds: f64,
}

/// Why generation failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GenerateError {
    /// The file did not parse.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The model cannot be turned into kernels.
    #[error(transparent)]
    Derive(#[from] DeriveError),
    /// A kernel could not be emitted.
    #[error(transparent)]
    Emit(#[from] EmitError),
    /// The emitted tokens did not form valid Rust (a generator bug).
    #[error("{0}")]
    Format(String),
}

fn f64_array(values: &[f64]) -> TokenStream {
    let items = values.iter().map(|&v| {
        let l = Literal::f64_unsuffixed(v.abs());
        if v < 0.0 { quote!(-#l) } else { quote!(#l) }
    });
    quote!([#(#items),*])
}

fn usize_lit(n: usize) -> Literal {
    Literal::usize_unsuffixed(n)
}

/// Generate the kernel module for a model. `display_path` is the path written into the
/// header (relative, so the bytes do not depend on the machine).
pub fn generate_model_source(
    model: &Model,
    display_path: &str,
) -> Result<GeneratedSource, GenerateError> {
    let start = Instant::now();
    let derived = derive(model)?;
    let mut items = vec![sign_helper()];
    let mut reports = Vec::new();
    for k in &derived.kernels {
        let em = emit_kernel(&derived.arena, k)?;
        reports.push(KernelReport::of(k, &em));
        items.push(em.tokens);
        if BATCHED.contains(&k.name.as_str()) {
            items.push(crate::emit::emit_kernel_lanes(&derived.arena, k));
        }
    }
    let nt = model.theta.len();
    let l = derived.layout;
    let name = &model.name;
    let names = &model.theta_names;
    let nominal = f64_array(&model.theta_values);
    let sigs = &derived.signal_descriptions;
    let vmax = f64_array(&model.region.velocity_max);
    let tmax = Literal::f64_unsuffixed(model.region.theta_max);
    let (nt_l, ns_l) = (usize_lit(nt), usize_lit(l.n_signals));
    let offs = [
        l.theta_hat,
        l.tau_f,
        l.velocity_filter,
        l.signals,
        l.memory,
        l.memory_q,
        l.len,
    ]
    .map(usize_lit);
    let [o_th, o_tf, o_w, o_s, o_z, o_q, o_len] = offs;
    let n_stiff = usize_lit(12 + nt);
    let n_z = usize_lit(nt * (nt + 1) / 2);
    let memory_rows = (0..nt).map(|i| {
        let row = (0..nt).map(|j| usize_lit(crate::derive::AdaptiveLayout::packed(nt, i, j)));
        quote!([#(#row),*])
    });
    let sig_doc = format!(
        " Rendered expressions of the {} filtered signals.",
        l.n_signals
    );
    let constants = quote! {
        /// Model name.
        pub const MODEL_NAME: &str = #name;
        /// Number of identified parameters Θ.
        pub const N_THETA: usize = #nt_l;
        /// Names of Θ, in order.
        pub const THETA_NAMES: [&str; #nt_l] = [#(#names),*];
        /// Nominal (true) values of Θ from the model file.
        pub const THETA_NOMINAL: [f64; #nt_l] = #nominal;
        /// Number of distinct filtered regressor signals.
        pub const N_SIGNALS: usize = #ns_l;
        #[doc = #sig_doc]
        pub const SIGNALS: [&str; #ns_l] = [#(#sigs),*];
        /// Entries of the packed memory `Z`.
        pub const N_MEMORY: usize = #n_z;
        /// `MEMORY_INDEX[i][j]`: index of `Z[i][j]` (either order) in the packed memory.
        pub const MEMORY_INDEX: [[usize; #nt_l]; #nt_l] = [#(#memory_rows),*];
        /// Size of the stiff block `[η; v; θ̂]` of the adaptive loop.
        pub const N_STIFF: usize = #n_stiff;
        /// Offset of `θ̂` in the adaptive state.
        pub const OFFSET_THETA_HAT: usize = #o_th;
        /// Offset of `τ_f` in the adaptive state.
        pub const OFFSET_TAU_F: usize = #o_tf;
        /// Offset of the velocity filter `w` in the adaptive state.
        pub const OFFSET_VELOCITY_FILTER: usize = #o_w;
        /// Offset of the signal filters in the adaptive state.
        pub const OFFSET_SIGNALS: usize = #o_s;
        /// Offset of the packed memory `Z` in the adaptive state.
        pub const OFFSET_MEMORY: usize = #o_z;
        /// Offset of `q` in the adaptive state.
        pub const OFFSET_MEMORY_Q: usize = #o_q;
        /// Length of the adaptive state.
        pub const ADAPTIVE_STATE_LEN: usize = #o_len;
        /// Declared velocity box of the model.
        pub const REGION_VELOCITY_MAX: [f64; 6] = #vmax;
        /// Declared pitch bound of the model.
        pub const REGION_THETA_MAX: f64 = #tmax;
    };
    items.insert(0, constants);
    let glue = [
        facts_tokens(model, &derived, display_path),
        interval_module(&derived)?,
        table_tokens(&derived.kernels, model),
    ];
    let header = format!(
        "@generated by generated/build.rs (codegen crate) from {display_path}. Do not edit.\n\
         A readable copy is written by `auv codegen --out DIR`.\n\
         Model `{name}`: {} kernels. This file is self-contained: constants and pure functions\n\
         on f64 arrays, no crates and no `crate::` paths; it compiles with `rustc` alone\n\
         (`include!` it, or make it a module). `{name}_glue.rs` binds these kernels to the\n\
         run-time crate `kernel-api` (facts, interval versions, kernel table).",
        reports.len()
    );
    let source = format_file(&header, quote!(#(#items)*)).map_err(GenerateError::Format)?;
    let glue_header = format!(
        "@generated by generated/build.rs (codegen crate) from {display_path}. Do not edit.\n\
         Glue of model `{name}`: binds the kernels of `{name}.rs` (include both files in one\n\
         module) to the run-time crate `kernel-api`: the structural facts `FACTS`, the\n\
         interval versions `interval::*` and the kernel table `TABLE`."
    );
    let glue = format_file(&glue_header, quote!(#(#glue)*)).map_err(GenerateError::Format)?;
    Ok(GeneratedSource {
        module: name.clone(),
        source,
        glue: Some(glue),
        kernels: reports,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// `pub mod interval`: the kernels of [`INTERVAL`] with the host kernel's printed body on
/// [`crate::Interval`]s (its operators and `sin_cos`/`sign` helpers are overloaded), so the
/// enclosure is of the same formula, operation for operation.
fn interval_module(derived: &crate::Derived) -> Result<TokenStream, GenerateError> {
    let mut fns = Vec::new();
    for k in derived
        .kernels
        .iter()
        .filter(|k| INTERVAL.contains(&k.name.as_str()))
    {
        let b = crate::emit::emit_kernel_body(&derived.arena, k, crate::emit::Target::HOST)?;
        let (prologue, body) = (&b.prologue, &b.body);
        let outputs = b.outputs.iter().map(|o| quote!(Interval::from(#o)));
        let name = quote::format_ident!("{}", k.name);
        let args = k.inputs.iter().map(|i| {
            let a = quote::format_ident!("{}", i.name);
            let n = usize_lit(i.symbols.len());
            quote!(#a: &[Interval; #n])
        });
        let n_out = usize_lit(k.outputs.len());
        let doc = format!(
            " [`super::{}`] in interval arithmetic: encloses its exact value for every input in the boxes.",
            k.name
        );
        fns.push(quote! {
            #[doc = #doc]
            #[allow(unused_variables, clippy::all)]
            pub fn #name(#(#args),*) -> [Interval; #n_out] {
                #(#prologue)*
                #(#body)*
                [#(#outputs),*]
            }
        });
    }
    Ok(quote! {
        /// Interval versions of some kernels (see `codegen::generate::INTERVAL`).
        pub mod interval {
            #[allow(unused_imports)]
            use kernel_api::interval::{Interval, sin_cos, sign};
            #(#fns)*
        }
    })
}

/// `TABLE`: every kernel of the module behind [`kernel_api::KernelTable`], so code that handles
/// any model (compiled or interpreted) calls them by name through slices.
fn table_tokens(kernels: &[crate::emit::Kernel], model: &Model) -> TokenStream {
    let actuators = actuator_tokens(model);
    let reduction = reduction_tokens(model);
    let specs = crate::table::specs_of(kernels);
    let spec_items = specs.iter().map(|s| {
        let name = &s.name;
        let outputs = usize_lit(s.outputs);
        let (rows, cols) = (usize_lit(s.rows), usize_lit(s.cols));
        let (summary, equation) = (&s.summary, &s.equation);
        let inputs = s.inputs.iter().map(|(n, len)| {
            let len = usize_lit(*len);
            quote!((#n.to_string(), #len))
        });
        quote!(kernel_api::KernelSpec {
            name: #name.to_string(),
            inputs: vec![#(#inputs),*],
            outputs: #outputs,
            rows: #rows,
            cols: #cols,
            summary: #summary.to_string(),
            equation: #equation.to_string(),
        })
    });
    let arms = specs.iter().enumerate().map(|(k, s)| {
        let idx = usize_lit(k);
        let f = quote::format_ident!("{}", s.name);
        let args = s.inputs.iter().enumerate().map(|(i, (n, len))| {
            let (i, len) = (usize_lit(i), usize_lit(*len));
            quote!(kernel_api::table::arg::<f64, #len>(k, #n, inputs[#i])?)
        });
        quote!(#idx => out.copy_from_slice(&#f(#(#args),*)),)
    });
    let batch_arms = batch_arm_tokens(&specs);
    let interval_arms = specs
        .iter()
        .enumerate()
        .filter(|(_, s)| INTERVAL.contains(&s.name.as_str()))
        .map(|(k, s)| {
            let idx = usize_lit(k);
            let f = quote::format_ident!("{}", s.name);
            let args = s.inputs.iter().enumerate().map(|(i, (n, len))| {
                let (i, len) = (usize_lit(i), usize_lit(*len));
                quote!(kernel_api::table::arg::<kernel_api::Interval, #len>(k, #n, inputs[#i])?)
            });
            quote!(#idx => out.copy_from_slice(&interval::#f(#(#args),*)),)
        });
    quote! {
        /// This module's kernels behind [`kernel_api::KernelTable`] (by name, through slices).
        pub struct Table;
        /// The kernel table of this model.
        pub static TABLE: Table = Table;
        impl kernel_api::KernelTable for Table {
            fn model_name(&self) -> &str {
                MODEL_NAME
            }
            fn layout(&self) -> &kernel_api::ModelLayout {
                static LAYOUT: std::sync::OnceLock<kernel_api::ModelLayout> = std::sync::OnceLock::new();
                LAYOUT.get_or_init(|| kernel_api::ModelLayout {
                    file: FACTS.file.to_string(),
                    theta_names: THETA_NAMES.iter().map(|s| s.to_string()).collect(),
                    theta_nominal: THETA_NOMINAL.to_vec(),
                    adaptive: kernel_api::AdaptiveLayout {
                        n_theta: N_THETA,
                        n_signals: N_SIGNALS,
                        theta_hat: OFFSET_THETA_HAT,
                        tau_f: OFFSET_TAU_F,
                        velocity_filter: OFFSET_VELOCITY_FILTER,
                        signals: OFFSET_SIGNALS,
                        memory: OFFSET_MEMORY,
                        memory_q: OFFSET_MEMORY_Q,
                        len: ADAPTIVE_STATE_LEN,
                    },
                    velocity_max: REGION_VELOCITY_MAX,
                    theta_max: REGION_THETA_MAX,
                    actuators: #actuators,
                    facts: kernel_api::StructuralFacts {
                        sym_ideal_affine_in_abs_v: FACTS.sym_ideal_affine_in_abs_v.map_err(String::from),
                        sym_adaptive_affine_in_abs_v: FACTS.sym_adaptive_affine_in_abs_v.map_err(String::from),
                        sym_block_diagonal: FACTS.sym_block_diagonal,
                        sym_adaptive_memory_block_exact: FACTS.sym_adaptive_memory_block_exact,
                        damping_affine_in_abs_v: FACTS.damping_affine_in_abs_v,
                        damping_diagonal: FACTS.damping_diagonal,
                        proportional_columns: FACTS.proportional_regressor_columns.to_vec(),
                        euler_rate_inverse_row_bounds: FACTS.euler_rate_inverse_row_bounds,
                    },
                    reduction: #reduction,
                })
            }
            fn source_sha256(&self) -> &str {
                FACTS.sha256
            }
            fn specs(&self) -> &[kernel_api::KernelSpec] {
                static SPECS: std::sync::OnceLock<Vec<kernel_api::KernelSpec>> = std::sync::OnceLock::new();
                SPECS.get_or_init(|| vec![#(#spec_items),*])
            }
            fn compiled(&self) -> bool {
                true
            }
            fn eval(&self, kernel: usize, inputs: &[&[f64]], out: &mut [f64]) -> Result<(), kernel_api::TableError> {
                let k = kernel_api::table::check(MODEL_NAME, self.specs(), kernel, inputs, out)?.name.as_str();
                match kernel {
                    #(#arms)*
                    _ => unreachable!("checked above"),
                }
                Ok(())
            }
            fn eval_batch(&self, kernel: usize, inputs: &[&[f64]], n: usize, out: &mut [f64]) -> Result<(), kernel_api::TableError> {
                let spec = kernel_api::table::check_batch(MODEL_NAME, self.specs(), kernel, inputs, n, out)?;
                if n == 0 || spec.outputs == 0 {
                    return Ok(());
                }
                match kernel {
                    #(#batch_arms)*
                    _ => return kernel_api::table::eval_row_by_row(self, spec, kernel, inputs, out),
                }
                Ok(())
            }
            fn eval_interval(&self, kernel: usize, inputs: &[&[kernel_api::Interval]], out: &mut [kernel_api::Interval]) -> Result<(), kernel_api::TableError> {
                let k = kernel_api::table::check(MODEL_NAME, self.specs(), kernel, inputs, out)?.name.as_str();
                match kernel {
                    #(#interval_arms)*
                    _ => return Err(kernel_api::TableError::NoIntervalKernel { model: MODEL_NAME.to_string(), kernel: k.to_string() }),
                }
                Ok(())
            }
        }
    }
}

/// The `eval_batch` match arms of the kernels in [`BATCHED`]: groups of
/// `kernel_api::table::LANES` states through the structure-of-arrays `NAME_lanes` kernel,
/// the last group padded with its last state and only its real states stored.
fn batch_arm_tokens(specs: &[kernel_api::KernelSpec]) -> Vec<TokenStream> {
    specs
        .iter()
        .enumerate()
        .filter(|(_, s)| BATCHED.contains(&s.name.as_str()))
        .map(|(k, s)| {
            let idx = usize_lit(k);
            let lanes = quote::format_ident!("{}_lanes", s.name);
            let nonzeros = quote::format_ident!("{}_NONZEROS", s.name.to_uppercase());
            let (cols, n_out) = (usize_lit(s.cols), usize_lit(s.outputs));
            let args = s.inputs.iter().enumerate().map(|(i, (_, len))| {
                let (i, len) = (usize_lit(i), usize_lit(*len));
                quote!(&kernel_api::table::gather_lanes::<{ kernel_api::table::LANES }, #len>(inputs[#i], first, count))
            });
            quote!(#idx => {
                for (g, block) in out.chunks_mut(kernel_api::table::LANES * #n_out).enumerate() {
                    let (first, count) = (g * kernel_api::table::LANES, block.len() / #n_out);
                    let r = #lanes::<{ kernel_api::table::LANES }>(#(#args),*);
                    kernel_api::table::scatter_lanes(&r, &#nonzeros, #cols, #n_out, count, block);
                }
            })
        })
        .collect()
}

/// The model's reduction as a `kernel_api::Reduction` expression (or `None`).
fn reduction_tokens(model: &Model) -> TokenStream {
    let Some(r) = &model.reduction else {
        return quote!(None);
    };
    let names = &r.full_names;
    let nominal = f64_array(&r.full_nominal);
    let map = f64_array(&r.map);
    let combinations = &r.combinations;
    quote!(Some(kernel_api::Reduction {
        full_names: vec![#(#names.to_string()),*],
        full_nominal: #nominal.to_vec(),
        map: #map.to_vec(),
        combinations: vec![#(#combinations.to_string()),*],
    }))
}

/// The model's actuators as a `kernel_api::Actuators` expression (or `None`).
fn actuator_tokens(model: &Model) -> TokenStream {
    let Some(a) = &model.actuators else {
        return quote!(None);
    };
    let count = usize_lit(a.count);
    let configuration = f64_array(&a.configuration);
    let limits = a.limits.iter().map(|l| f64_array(l));
    let time_constants = f64_array(&a.time_constants);
    let weights = f64_array(&a.weights);
    quote!(Some(kernel_api::Actuators {
        count: #count,
        configuration: #configuration.to_vec(),
        limits: vec![#(#limits),*],
        time_constants: #time_constants.to_vec(),
        weights: #weights.to_vec(),
    }))
}

fn facts_tokens(model: &Model, derived: &crate::Derived, display_path: &str) -> TokenStream {
    let f = crate::structure::structural_facts(model, derived);
    let result = |r: &Result<(), String>| match r {
        Ok(()) => quote!(Ok(())),
        Err(e) => quote!(Err(#e)),
    };
    let (s1, s2) = (
        result(&f.sym_ideal_affine_in_abs_v),
        result(&f.sym_adaptive_affine_in_abs_v),
    );
    let (bd, mb, da, dd) = (
        f.sym_block_diagonal,
        f.sym_adaptive_memory_block_exact,
        f.damping_affine_in_abs_v,
        f.damping_diagonal,
    );
    let pairs = f.proportional_columns.iter().map(|&(j, k, c)| {
        let (j, k) = (usize_lit(j), usize_lit(k));
        let l = Literal::f64_unsuffixed(c.abs());
        let c = if c < 0.0 { quote!(-#l) } else { quote!(#l) };
        quote!((#j, #k, #c))
    });
    let (name, hash) = (&model.name, &model.source_sha256);
    let rows = f.euler_rate_inverse_row_bounds.map(|b| {
        if b.is_finite() {
            let l = Literal::f64_unsuffixed(b);
            quote!(#l)
        } else {
            quote!(f64::INFINITY)
        }
    });
    quote! {
        /// What the generator proved about this model on its symbolic expressions
        /// (`codegen::structure`); the verifier reads these instead of re-deriving them.
        pub const FACTS: kernel_api::ModelFacts = kernel_api::ModelFacts {
            name: #name,
            file: #display_path,
            sha256: #hash,
            sym_ideal_affine_in_abs_v: #s1,
            sym_adaptive_affine_in_abs_v: #s2,
            sym_block_diagonal: #bd,
            sym_adaptive_memory_block_exact: #mb,
            damping_affine_in_abs_v: #da,
            damping_diagonal: #dd,
            proportional_regressor_columns: &[#(#pairs),*],
            euler_rate_inverse_row_bounds: [#(#rows),*],
        };
    }
}

/// Generate one module holding a kernel per trajectory.
pub fn generate_trajectories_source(
    trajectories: &mut [Trajectory],
    display_paths: &[String],
) -> Result<GeneratedSource, GenerateError> {
    let start = Instant::now();
    let mut items = vec![sign_helper()];
    let mut reports = Vec::new();
    for t in trajectories.iter_mut() {
        let k = derive_trajectory(t);
        let em = emit_kernel(&t.arena, &k)?;
        reports.push(KernelReport::of(&k, &em));
        items.push(em.tokens);
    }
    let header = format!(
        "@generated by generated/build.rs (codegen crate) from {}. Do not edit.",
        display_paths.join(", ")
    );
    let source = format_file(&header, quote!(#(#items)*)).map_err(GenerateError::Format)?;
    Ok(GeneratedSource {
        module: "trajectories".into(),
        source,
        glue: None,
        kernels: reports,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}
