//! Export of a model's sampled controller as a standalone package for the vehicle: a
//! `#![no_std]` Rust crate without dependencies, or one C99 header and source without
//! `libm`, in `f64` or `f32`.
//!
//! The kernel the controller evaluates (`ideal_control`, or `adaptive_law_terms` for the
//! adaptive controller) is printed from the same emission graph as the in-tree kernel
//! ([`crate::emit::emit_kernel_body`]), so the `f64` exports compute exactly what the
//! simulator computes; the controller around it (discretisation of the adaptive states,
//! thrust allocation and saturation, input checks) comes from the templates in
//! `codegen/templates/`, filled with the model's sizes and tables. `docs/export.md`
//! states the discretisation and its order.

use proc_macro2::{Ident, Literal, Span, TokenStream};
use quote::{format_ident, quote};

use crate::derive::{DeriveError, Derived};
use crate::emit::{Dialect, EmitError, Float, Kernel, KernelBody, Target, emit_kernel_body};
use crate::expr::{Func, Node};
use crate::model::Model;

pub use kernel_api::package::{ControllerKind, STRICT_C_FLAGS};

/// Gains and initial values baked into the package as its defaults (from a scenario).
#[derive(Clone, Debug, PartialEq)]
pub struct ExportDefaults {
    /// The scenario they come from (named in the package).
    pub scenario: String,
    /// The gains (`gamma`, `k_theta`, `lambda_f`, `eps_m` for the adaptive controller).
    pub gains: crate::sampled::SampledGains,
    /// Initial estimate (adaptive) or the parameters the ideal controller assumes.
    pub theta0: Vec<f64>,
}

/// One file of an exported package, relative to the package directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExportFile {
    /// Relative path (`/`-separated).
    pub path: String,
    /// Contents.
    pub text: String,
}

/// Why a controller cannot be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The model's kernels cannot be derived.
    #[error(transparent)]
    Derive(#[from] DeriveError),
    /// A kernel cannot be printed.
    #[error(transparent)]
    Emit(#[from] EmitError),
    /// The kernel needs a function the standalone targets do not provide.
    #[error(
        "{file}: kernel `{kernel}` uses {what}, which the standalone export does not provide (no std, no libm); only +, −, ×, ÷, sin, cos, abs and sign are exported"
    )]
    Unsupported {
        /// Model file.
        file: String,
        /// Kernel.
        kernel: String,
        /// What it uses.
        what: String,
    },
    /// A constant does not fit the float type.
    #[error("{file}: kernel `{kernel}` has the constant {value:e}, which is not a finite f32")]
    OutOfRange {
        /// Model file.
        file: String,
        /// Kernel.
        kernel: String,
        /// The constant.
        value: f64,
    },
    /// The printed Rust does not parse (a generator bug, reported rather than panicking).
    #[error("kernel `{kernel}`: the exported Rust does not parse: {message}")]
    Format {
        /// Kernel.
        kernel: String,
        /// The parser's message.
        message: String,
    },
    /// The thrusters do not span the six degrees of freedom.
    #[error(
        "{file}: field `actuators.configuration`: T W⁻¹ Tᵀ is singular, so there is no allocation to export"
    )]
    Allocation {
        /// Model file.
        file: String,
    },
    /// The defaults have the wrong number of entries.
    #[error(
        "defaults from `{scenario}`: `{field}` has {got} entries, the model has {want} parameters"
    )]
    Defaults {
        /// Scenario.
        scenario: String,
        /// Field.
        field: String,
        /// Entries given.
        got: usize,
        /// Entries needed.
        want: usize,
    },
}

/// The derived model and the one kernel its exported controller needs.
struct Source<'a> {
    model: &'a Model,
    derived: &'a Derived,
    kernel: &'a Kernel,
    kind: ControllerKind,
    float: Float,
}

impl<'a> Source<'a> {
    fn new(
        model: &'a Model,
        derived: &'a Derived,
        kind: ControllerKind,
        float: Float,
    ) -> Result<Source<'a>, ExportError> {
        let kernel = derived
            .kernel(kind.kernel())
            .expect("derive emits the controller kernels of every model");
        let s = Source {
            model,
            derived,
            kernel,
            kind,
            float,
        };
        s.check_supported()?;
        Ok(s)
    }

    /// Refuse kernels using `sqrt`, `atan`, `atan2` or powers above 2 (not in `core`, and
    /// would need libm in C), and constants that overflow `f32`.
    fn check_supported(&self) -> Result<(), ExportError> {
        check_exportable(
            &self.derived.arena,
            self.kernel,
            &self.model.file,
            self.float,
            &["sqrt", "atan", "exp", "ln", "atan2"],
        )
    }

    fn body(&self, dialect: Dialect) -> Result<KernelBody, ExportError> {
        let target = Target {
            dialect,
            float: self.float,
            core_only: true,
        };
        let body = emit_kernel_body(&self.derived.arena, self.kernel, target)?;
        let printed = body
            .body
            .iter()
            .chain(&body.outputs)
            .map(|t| t.to_string())
            .collect::<String>();
        if printed.contains("powi") {
            return Err(ExportError::Unsupported {
                file: self.model.file.clone(),
                kernel: self.kernel.name.clone(),
                what: "a power above 2".into(),
            });
        }
        Ok(body)
    }

    fn uses_sign(&self) -> bool {
        let a = &self.derived.arena;
        a.reachable(&self.kernel.outputs)
            .into_iter()
            .any(|id| matches!(a.node(id), Node::Func(Func::Sign, _)))
    }

    fn header_lines(&self, lang: &str) -> String {
        format!(
            "@generated by `auv export` from {} (model `{}`, sha256 {}); do not edit.\nRegenerate: auv export --model {} --controller {} --lang {lang} --float {}",
            self.model.file,
            self.model.name,
            self.model.source_sha256,
            self.model.name,
            self.kind.name(),
            self.float.name()
        )
    }
}

/// Refuse `kernel` (of a file's `arena`) when its outputs use one of the functions named
/// in `refused` (`atan2` among them), or, in `f32`, a constant that overflows it; the
/// error names `file` and the kernel. What every export checks before printing a kernel.
pub(crate) fn check_exportable(
    arena: &crate::expr::Arena,
    kernel: &Kernel,
    file: &str,
    float: Float,
    refused: &[&str],
) -> Result<(), ExportError> {
    for id in arena.reachable(&kernel.outputs) {
        let what = match arena.node(id) {
            Node::Func(f, _) => f.name(),
            Node::Atan2(..) => "atan2",
            Node::Const(bits) if float == Float::F32 => {
                let v = f64::from_bits(*bits);
                if !(v as f32).is_finite() {
                    return Err(ExportError::OutOfRange {
                        file: file.to_string(),
                        kernel: kernel.name.clone(),
                        value: v,
                    });
                }
                continue;
            }
            _ => continue,
        };
        if refused.contains(&what) {
            return Err(ExportError::Unsupported {
                file: file.to_string(),
                kernel: kernel.name.clone(),
                what: what.to_string(),
            });
        }
    }
    Ok(())
}

/// Replace every `@KEY@` of `template`; a key left over is a bug in the exporter.
pub(crate) fn fill(template: &str, pairs: &[(&str, String)]) -> String {
    let mut s = template.to_string();
    for (k, v) in pairs {
        s = s.replace(&format!("@{k}@"), v);
    }
    debug_assert!(
        unfilled_key(&s).is_none(),
        "unfilled {:?}",
        unfilled_key(&s)
    );
    s
}

/// The first `@KEY@` (upper case and `_`) left in `s`.
fn unfilled_key(s: &str) -> Option<&str> {
    s.match_indices('@').find_map(|(i, _)| {
        let rest = &s[i + 1..];
        let end = rest.find(|c: char| !(c.is_ascii_uppercase() || c == '_'))?;
        (end > 0 && rest[end..].starts_with('@')).then(|| &rest[..end])
    })
}

/// The shortest text that parses back to `v` in `float` (Rust syntax, also valid C for
/// `f64`; C `f32` literals get an `f` suffix from [`c_literal`]).
fn number(v: f64, float: Float) -> String {
    match float {
        Float::F64 => format!("{v:?}"),
        Float::F32 => format!("{:?}", v as f32),
    }
}

pub(crate) fn c_literal(v: f64, float: Float) -> String {
    let suffix = if float == Float::F32 { "f" } else { "" };
    format!("{}{suffix}", number(v, float))
}

fn list(values: &[f64], f: impl Fn(f64) -> String) -> String {
    values.iter().map(|&v| f(v)).collect::<Vec<_>>().join(", ")
}

/// Per-float constants of the templates.
pub(crate) fn float_pairs(float: Float) -> Vec<(&'static str, String)> {
    let (bits, uint, bias, mantissa, limit, series, terms) = match float {
        Float::F64 => ("64", "u64", "1023", "52", "700.0", "17", "16"),
        Float::F32 => ("32", "u32", "127", "23", "80.0", "9", "8"),
    };
    vec![
        ("FLOAT", float.name().to_string()),
        ("BITS", bits.to_string()),
        ("UINT", uint.to_string()),
        ("EXP_BIAS", bias.to_string()),
        ("MANTISSA", mantissa.to_string()),
        ("EXP_LIMIT", limit.to_string()),
        ("SERIES_TERMS", series.to_string()),
        ("EXP_TERMS", terms.to_string()),
    ]
}

/// The Rust source of the exported controller (`src/controller.rs` of the crate): the
/// same text is compiled in-tree by `generated/build.rs`, so the simulator runs exactly
/// the exported code. It has no inner attributes, so it can be `include!`d.
pub fn rust_controller(
    model: &Model,
    derived: &Derived,
    kind: ControllerKind,
    float: Float,
) -> Result<String, ExportError> {
    let src = Source::new(model, derived, kind, float)?;
    let body = src.body(Dialect::Rust)?;
    let real = Ident::new("Real", Span::call_site());
    let mut items = vec![rust_kernel(src.kernel, &body, &real)];
    items.push(match float {
        Float::F64 => crate::emit::sin_cos_helper(),
        Float::F32 => quote!(),
    });
    let kernel_text = crate::emit::format_file(&src.header_lines("rust"), quote!(#(#items)*))
        .map_err(|message| ExportError::Format {
            kernel: src.kernel.name.clone(),
            message,
        })?;
    let mut pairs = float_pairs(float);
    pairs.extend(model_pairs(model, derived, float));
    pairs.push(("COMMAND", rust_command(model, float)?));
    let mut out = kernel_text;
    out.push_str(&fill(
        include_str!("../templates/rust_common.rs.in"),
        &pairs,
    ));
    if src.uses_sign() {
        out.push_str(&fill(include_str!("../templates/rust_sign.rs.in"), &pairs));
    }
    if float == Float::F32 {
        out.push_str(include_str!("../templates/rust_sincos_f32.rs.in"));
    }
    out.push_str(&fill(
        match kind {
            ControllerKind::Ideal => include_str!("../templates/rust_ideal.rs.in"),
            ControllerKind::Adaptive => include_str!("../templates/rust_adaptive.rs.in"),
        },
        &pairs,
    ));
    Ok(out)
}

/// The kernel as a `pub fn` over `&[Real; N]` arrays (no dispatch: `core` only).
pub(crate) fn rust_kernel(kernel: &Kernel, body: &KernelBody, real: &Ident) -> TokenStream {
    let name = format_ident!("{}", kernel.name);
    let args = kernel.inputs.iter().map(|i| {
        let n = format_ident!("{}", i.name);
        let len = Literal::usize_unsuffixed(i.symbols.len());
        quote!(#n: &[#real; #len])
    });
    let n_out = Literal::usize_unsuffixed(kernel.outputs.len());
    let (prologue, stmts, outs) = (&body.prologue, &body.body, &body.outputs);
    let doc = format!(
        " {} Generated from the model ({}); {} operations.",
        kernel.summary,
        kernel.equation,
        body.ops.total()
    );
    quote! {
        #[doc = #doc]
        #[must_use]
        pub fn #name(#(#args),*) -> [#real; #n_out] {
            #(#prologue)*
            #(#stmts)*
            [#(#outs),*]
        }
    }
}

fn model_pairs(model: &Model, derived: &Derived, float: Float) -> Vec<(&'static str, String)> {
    let nt = model.theta.len();
    let names = model
        .theta_names
        .iter()
        .map(|n| format!("{n:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    vec![
        ("N_THETA", nt.to_string()),
        ("N_SIGNALS", derived.layout.n_signals.to_string()),
        ("N_MEMORY", (nt * (nt + 1) / 2).to_string()),
        ("PARAMETER_NAMES", names),
        ("NOMINAL", list(&model.theta_values, |v| number(v, float))),
    ]
}

/// `(T, T_W⁺, limits)`: the allocation tables of a model with thrusters.
type AllocationTables = (Vec<f64>, Vec<f64>, Vec<[f64; 2]>);

/// The allocation tables of a model with thrusters.
fn allocation(model: &Model) -> Result<Option<AllocationTables>, ExportError> {
    let Some(a) = &model.actuators else {
        return Ok(None);
    };
    let pinv = a
        .weighted_pseudo_inverse()
        .ok_or_else(|| ExportError::Allocation {
            file: model.file.clone(),
        })?;
    Ok(Some((a.configuration.clone(), pinv, a.limits.clone())))
}

fn rows(values: &[f64], cols: usize, open: &str, close: &str, f: impl Fn(f64) -> String) -> String {
    values
        .chunks(cols)
        .map(|r| format!("{open}{}{close}", list(r, &f)))
        .collect::<Vec<_>>()
        .join(", ")
}

fn rust_command(model: &Model, float: Float) -> Result<String, ExportError> {
    Ok(match allocation(model)? {
        None => include_str!("../templates/rust_command.rs.in").to_string(),
        Some((t, pinv, limits)) => {
            let n = limits.len();
            let flat: Vec<f64> = limits.iter().flatten().copied().collect();
            fill(
                include_str!("../templates/rust_command_thrusters.rs.in"),
                &[
                    ("N_THRUSTERS", n.to_string()),
                    ("CONFIGURATION", rows(&t, n, "[", "]", |v| number(v, float))),
                    ("ALLOCATION", rows(&pinv, 6, "[", "]", |v| number(v, float))),
                    ("LIMITS", rows(&flat, 2, "[", "]", |v| number(v, float))),
                ],
            )
        }
    })
}

/// The C kernel: `void PREFIX_name(const real in[N], ..., real out[M])`, one statement
/// per line.
pub(crate) fn c_kernel(prefix: &str, kernel: &Kernel, body: &KernelBody) -> (String, String) {
    let args: Vec<String> = kernel
        .inputs
        .iter()
        // C99 has no empty arrays: an input without symbols is one unread element
        .map(|i| format!("const {prefix}_real {}[{}]", i.name, i.symbols.len().max(1)))
        .chain([format!("{prefix}_real out[{}]", kernel.outputs.len())])
        .collect();
    let decl = format!("void {prefix}_{}({})", kernel.name, args.join(", "));
    let mut s = format!(
        "\n/* {} Generated from the model ({}); {} operations. */\n{decl} {{\n",
        kernel.summary,
        kernel.equation,
        body.ops.total()
    );
    for i in &kernel.inputs {
        s.push_str(&format!("    (void){};\n", i.name));
    }
    for t in body.prologue.iter().chain(&body.body) {
        s.push_str(&format!("    {}\n", c_text(t)));
    }
    for (k, o) in body.outputs.iter().enumerate() {
        s.push_str(&format!("    out[{k}] = {};\n", c_text(o)));
    }
    s.push_str("}\n");
    (decl, s)
}

/// C text of a token stream without the spaces `to_string` puts around every token
/// (`t0 . s` → `t0.s`, `eta [0] ;` → `eta[0];`); operators keep theirs.
fn c_text(t: &TokenStream) -> String {
    let mut s = t.to_string();
    for (from, to) in [
        (" . ", "."),
        (" [", "["),
        ("[ ", "["),
        (" ]", "]"),
        (" ;", ";"),
        ("( ", "("),
        (" )", ")"),
        (" (", "("),
        (" ,", ","),
    ] {
        s = s.replace(from, to);
    }
    // `x - (a)` lost its space before the parenthesis above: put operators' back
    for op in ['+', '-', '*', '/', '='] {
        s = s.replace(&format!("{op}("), &format!("{op} ("));
    }
    s
}

/// Every file of an exported package, in a fixed order (deterministic bytes).
pub fn export_package(
    model: &Model,
    derived: &Derived,
    kind: ControllerKind,
    dialect: Dialect,
    float: Float,
    defaults: &ExportDefaults,
) -> Result<Vec<ExportFile>, ExportError> {
    check_defaults(model, kind, defaults)?;
    match dialect {
        Dialect::Rust => rust_package(model, derived, kind, float, defaults),
        Dialect::C => c_package(model, derived, kind, float, defaults),
    }
}

fn check_defaults(
    model: &Model,
    kind: ControllerKind,
    d: &ExportDefaults,
) -> Result<(), ExportError> {
    let nt = model.theta.len();
    let mut fields = vec![("theta0", d.theta0.len())];
    if kind == ControllerKind::Adaptive {
        fields.push(("gamma", d.gains.gamma.len()));
        fields.push(("k_theta", d.gains.k_theta.len()));
    }
    for (field, got) in fields {
        if got != nt {
            return Err(ExportError::Defaults {
                scenario: d.scenario.clone(),
                field: field.into(),
                got,
                want: nt,
            });
        }
    }
    Ok(())
}

fn rust_defaults(kind: ControllerKind, float: Float, d: &ExportDefaults) -> String {
    let n = |v: &[f64]| list(v, |x| number(x, float));
    let gains = match kind {
        ControllerKind::Ideal => format!(
            "Gains {{\n    kp: [{}],\n    kd: [{}],\n}}",
            n(&d.gains.kp),
            n(&d.gains.kd)
        ),
        ControllerKind::Adaptive => format!(
            "Gains {{\n    kp: [{}],\n    kd: [{}],\n    gamma: [{}],\n    k_theta: [{}],\n    lambda_f: {},\n    eps_m: {},\n}}",
            n(&d.gains.kp),
            n(&d.gains.kd),
            n(&d.gains.gamma),
            n(&d.gains.k_theta),
            number(d.gains.lambda_f, float),
            number(d.gains.eps_m, float)
        ),
    };
    format!(
        "//! The gains and initial values of scenario `{scenario}`, as constants.\n\nuse crate::{{Gains, N_THETA, Real}};\n\n/// The gains of scenario `{scenario}`.\npub const DEFAULT_GAINS: Gains = {gains};\n\n/// The initial {what} of scenario `{scenario}`.\npub const DEFAULT_ESTIMATE: [Real; N_THETA] = [{theta}];\n",
        scenario = d.scenario,
        what = match kind {
            ControllerKind::Ideal => "parameters",
            ControllerKind::Adaptive => "estimate",
        },
        theta = n(&d.theta0),
    )
}

fn rust_package(
    model: &Model,
    derived: &Derived,
    kind: ControllerKind,
    float: Float,
    defaults: &ExportDefaults,
) -> Result<Vec<ExportFile>, ExportError> {
    let crate_name = format!(
        "{}-{}-controller",
        model.name.replace('_', "-"),
        kind.name()
    );
    let cargo = format!(
        "[package]\nname = \"{crate_name}\"\nversion = \"0.1.0\"\nedition = \"2024\"\ndescription = \"The sampled {} controller of `{}`, exported by `auv export` ({})\"\npublish = false\n\n[dependencies]\n\n[lib]\npath = \"src/lib.rs\"\n",
        kind.name(),
        model.name,
        float.name()
    );
    let lib = format!(
        "//! The sampled {kind} controller of `{model}` ({float}), exported by `auv export` from\n//! `{file}` (sha256 {sha}). No dependencies, no allocation, no `std`; see README.md\n//! for the discretisation and its order.\n#![no_std]\n#![forbid(unsafe_code)]\n// Generated kernels: long argument lists, constants printed to the last digit, and the\n// model file's parameter names (`W`, `B`, `I4`, …) as local names.\n#![allow(\n    non_snake_case,\n    clippy::too_many_arguments,\n    clippy::excessive_precision,\n    clippy::approx_constant,\n    clippy::needless_range_loop,\n    clippy::unnecessary_cast\n)]\n\nmod controller;\nmod defaults;\n\npub use controller::*;\npub use defaults::*;\n",
        kind = kind.name(),
        model = model.name,
        float = float.name(),
        file = model.file,
        sha = model.source_sha256,
    );
    Ok(vec![
        ExportFile {
            path: "Cargo.toml".into(),
            text: cargo,
        },
        ExportFile {
            path: "README.md".into(),
            text: readme(model, kind, Dialect::Rust, float, defaults),
        },
        ExportFile {
            path: "src/controller.rs".into(),
            text: rust_controller(model, derived, kind, float)?,
        },
        ExportFile {
            path: "src/defaults.rs".into(),
            text: rust_defaults(kind, float, defaults),
        },
        ExportFile {
            path: "src/lib.rs".into(),
            text: lib,
        },
    ])
}

/// The C exports' bit access and finiteness checks (`to_bits`, `is_finite`, `all_finite`).
pub(crate) const C_BITS: &str = include_str!("../templates/c_bits.c.in");
/// `auv_fabs`.
pub(crate) const C_FABS: &str = include_str!("../templates/c_fabs.c.in");

fn c_package(
    model: &Model,
    derived: &Derived,
    kind: ControllerKind,
    float: Float,
    defaults: &ExportDefaults,
) -> Result<Vec<ExportFile>, ExportError> {
    let src = Source::new(model, derived, kind, float)?;
    let prefix = format!("auv_{}", model.name.to_lowercase());
    let upper = prefix.to_uppercase();
    let body = src.body(Dialect::C)?;
    let (decl, kernel_text) = c_kernel(&prefix, src.kernel, &body);
    let nt = model.theta.len();
    let alloc = allocation(model)?;
    let lit = |v: f64| c_literal(v, float);
    let mut pairs: Vec<(&str, String)> = float_pairs(float)
        .into_iter()
        .filter(|(k, _)| *k != "UINT")
        .collect();
    pairs.extend([
        ("FILE", model.file.clone()),
        ("MODEL", model.name.clone()),
        ("SHA", model.source_sha256.clone()),
        ("KIND", kind.name().to_string()),
        ("FLOATNAME", float.name().to_string()),
        ("P", prefix.clone()),
        ("PU", upper.clone()),
        ("CFLOAT", float.type_name(Dialect::C).to_string()),
        (
            "UINT",
            format!("uint{}_t", if float == Float::F64 { 64 } else { 32 }),
        ),
        ("N_THETA", nt.to_string()),
        ("N_SIGNALS", derived.layout.n_signals.to_string()),
        ("N_MEMORY", (nt * (nt + 1) / 2).to_string()),
        ("MARGIN", lit(0.05)),
        ("FRAC_PI_2", lit(std::f64::consts::FRAC_PI_2)),
        ("SCENARIO", defaults.scenario.clone()),
        ("KERNEL_DECL", decl),
        (
            "FSUFFIX",
            if float == Float::F32 { "f" } else { "" }.to_string(),
        ),
        (
            "EXP_MASK",
            match float {
                Float::F64 => "0x7ff0000000000000u".to_string(),
                Float::F32 => "0x7f800000u".to_string(),
            },
        ),
        ("C_SIZES", String::new()),
    ]);
    let command_h = match &alloc {
        None => include_str!("../templates/c_command.h.in").to_string(),
        Some((_, _, limits)) => fill(
            include_str!("../templates/c_command_thrusters.h.in"),
            &[("N_THRUSTERS", limits.len().to_string())],
        ),
    };
    let types = fill(
        match kind {
            ControllerKind::Ideal => include_str!("../templates/c_ideal_types.h.in"),
            ControllerKind::Adaptive => include_str!("../templates/c_adaptive_types.h.in"),
        },
        &[("C_COMMAND_TYPE", command_h)],
    );
    pairs.push(("C_TYPES", fill(&types, &pairs)));
    pairs.push(("C_BITS", fill(C_BITS, &pairs)));
    pairs.push(("C_FABS", fill(C_FABS, &pairs)));
    pairs.push((
        "C_SINCOS",
        match float {
            Float::F64 => include_str!("../templates/c_sincos_f64.c.in").to_string(),
            Float::F32 => include_str!("../templates/c_sincos_f32.c.in").to_string(),
        },
    ));
    let header = fill(include_str!("../templates/c_header.h.in"), &pairs);
    let mut source = fill(include_str!("../templates/c_common.c.in"), &pairs);
    if src.uses_sign() {
        source.push_str(&fill(include_str!("../templates/c_sign.c.in"), &pairs));
    }
    source.push_str(&kernel_text);
    source.push_str(&match &alloc {
        None => fill(include_str!("../templates/c_command.c.in"), &pairs),
        Some((t, pinv, limits)) => {
            let n = limits.len();
            let flat: Vec<f64> = limits.iter().flatten().copied().collect();
            let mut p = pairs.clone();
            p.extend([
                ("CONFIGURATION", rows(t, n, "{", "}", lit)),
                ("ALLOCATION", rows(pinv, 6, "{", "}", lit)),
                ("LIMITS", rows(&flat, 2, "{", "}", lit)),
            ]);
            fill(include_str!("../templates/c_command_thrusters.c.in"), &p)
        }
    });
    source.push_str(&fill(
        match kind {
            ControllerKind::Ideal => include_str!("../templates/c_ideal.c.in"),
            ControllerKind::Adaptive => include_str!("../templates/c_adaptive.c.in"),
        },
        &pairs,
    ));
    source.push_str(&c_tables(model, kind, float, defaults, &prefix, &upper));
    let harness = c_harness(kind, nt, &pairs);
    let readme = readme(model, kind, Dialect::C, float, defaults);
    Ok(c_package_files(&prefix, readme, source, header, harness))
}

/// A C package's files, in their fixed order: `README.md`, `PREFIX_controller.c` and `.h`,
/// `test/harness.c`.
pub(crate) fn c_package_files(
    prefix: &str,
    readme: String,
    source: String,
    header: String,
    harness: String,
) -> Vec<ExportFile> {
    [
        ("README.md".to_string(), readme),
        (format!("{prefix}_controller.c"), source),
        (format!("{prefix}_controller.h"), header),
        ("test/harness.c".to_string(), harness),
    ]
    .into_iter()
    .map(|(path, text)| ExportFile { path, text })
    .collect()
}

fn c_tables(
    model: &Model,
    kind: ControllerKind,
    float: Float,
    d: &ExportDefaults,
    prefix: &str,
    upper: &str,
) -> String {
    let n = |v: &[f64]| list(v, |x| c_literal(x, float));
    let names = model
        .theta_names
        .iter()
        .map(|s| format!("\"{s}\""))
        .collect::<Vec<_>>()
        .join(", ");
    let gains = match kind {
        ControllerKind::Ideal => format!("{{{{{}}}, {{{}}}}}", n(&d.gains.kp), n(&d.gains.kd)),
        ControllerKind::Adaptive => format!(
            "{{{{{}}}, {{{}}}, {{{}}}, {{{}}}, {}, {}}}",
            n(&d.gains.kp),
            n(&d.gains.kd),
            n(&d.gains.gamma),
            n(&d.gains.k_theta),
            c_literal(d.gains.lambda_f, float),
            c_literal(d.gains.eps_m, float)
        ),
    };
    format!(
        "\nconst char *const {upper}_PARAMETER_NAMES[{upper}_N_THETA] = {{{names}}};\nconst {prefix}_real {upper}_NOMINAL_PARAMETERS[{upper}_N_THETA] = {{{nominal}}};\nconst {prefix}_gains {upper}_DEFAULT_GAINS = {gains};\nconst {prefix}_real {upper}_DEFAULT_ESTIMATE[{upper}_N_THETA] = {{{theta}}};\n",
        nominal = n(&model.theta_values),
        theta = n(&d.theta0),
    )
}

/// Order of the gains in the harness's init frame (shared with the simulator's side).
pub fn harness_gain_count(kind: ControllerKind, n_theta: usize) -> usize {
    match kind {
        ControllerKind::Ideal => 12,
        ControllerKind::Adaptive => 12 + 2 * n_theta + 2,
    }
}

fn c_harness(kind: ControllerKind, nt: usize, pairs: &[(&str, String)]) -> String {
    let p = &pairs.iter().find(|(k, _)| *k == "P").expect("prefix").1;
    let mut fill_lines = vec![format!(
        "    for (i = 0; i < 6; ++i) {{\n        g.kp[i] = ({p}_real)init[i];\n        g.kd[i] = ({p}_real)init[6 + i];\n    }}"
    )];
    let (order, estimate) = match kind {
        ControllerKind::Ideal => ("kp[6], kd[6]", "params"),
        ControllerKind::Adaptive => {
            fill_lines.push(format!(
                "    for (i = 0; i < {nt}; ++i) {{\n        g.gamma[i] = ({p}_real)init[12 + i];\n        g.k_theta[i] = ({p}_real)init[12 + {nt} + i];\n    }}\n    g.lambda_f = ({p}_real)init[12 + 2 * {nt}];\n    g.eps_m = ({p}_real)init[13 + 2 * {nt}];"
            ));
            ("kp[6], kd[6], gamma, k_theta, lambda_f, eps_m", "theta_hat")
        }
    };
    let mut all: Vec<(&str, String)> = pairs.to_vec();
    all.extend([
        ("N_GAINS", harness_gain_count(kind, nt).to_string()),
        ("GAIN_ORDER", order.to_string()),
        ("GAIN_FILL", fill_lines.join("\n")),
        ("ESTIMATE", estimate.to_string()),
    ]);
    fill(include_str!("../templates/c_harness.c.in"), &all)
}

fn readme(
    model: &Model,
    kind: ControllerKind,
    dialect: Dialect,
    float: Float,
    d: &ExportDefaults,
) -> String {
    let prefix = format!("auv_{}", model.name.to_lowercase());
    let usage = match dialect {
        Dialect::Rust => format!(
            "A `#![no_std]` crate without dependencies. Add it as a path dependency, then\n\n```rust,ignore\nlet mut c = Controller::new(DEFAULT_GAINS, DEFAULT_ESTIMATE)?;\n// every control period dt:\nlet command = c.step(dt, &eta, &nu, &eta_d, &eta_d_dot, &eta_d_ddot)?;\n// command.tau{}\n```\n\nNo call panics on any input; NaN or infinite inputs, a pitch within 0.05 rad of ±π/2,\nbad gains or a bad period return an `Error` and leave the state unchanged.\n",
            if model.actuators.is_some() {
                ", command.thrust (saturated), command.applied = T·thrust"
            } else {
                ""
            }
        ),
        Dialect::C => format!(
            "One header and one source, C99, no libm and no allocation:\n\n```sh\ngcc -std=c99 -O2 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wconversion -c {prefix}_controller.c\n```\n\n```c\n{prefix}_controller c;\n{prefix}_command cmd;\n{prefix}_controller_init(&c, &{up}_DEFAULT_GAINS, {up}_DEFAULT_ESTIMATE);\n/* every control period dt: */\nif ({prefix}_controller_step(&c, dt, eta, nu, eta_d, eta_d_dot, eta_d_ddot, &cmd) != {up}_OK) {{ /* refused: state unchanged */ }}\n```\n\n`test/harness.c` is the pipe harness the toolkit's simulator closes the loop through\n(not needed on the vehicle). Do not compile with `-ffp-contract=fast` if you want\nresults bit-identical to the Rust export.\n",
            up = prefix.to_uppercase()
        ),
    };
    let discretisation = match kind {
        ControllerKind::Ideal => {
            "The ideal controller has no state: each step evaluates the control law (28)-(31) at the\nmeasurement and the command is held over the period (zero-order hold). The only\ndiscretisation error is that hold: first order in the period.\n"
        }
        ControllerKind::Adaptive => {
            "Each step evaluates the control law (38) and the adaptive-law terms at the measurement\n(one generated kernel), holds the command over the period, then advances the states:\n\n- filters `ẋ = λ_f(u − x)` and memory `ε_m Ż = Φ_fᵀΦ_f − Z`, `ε_m q̇ = Φ_fᵀτ_f − q`: exact\n  zero-order-hold solution `x ← x + (1 − e^{−λ dt})(u − x)` (exact for inputs held over the\n  period, as the applied force is; first order for inputs varying within it);\n- estimate: linearly implicit Euler, `((Γ K_θ)⁻¹ + dt Z) θ̂⁺ = (Γ K_θ)⁻¹ θ̂ − dt(K_θ⁻¹ Φᵀ s − q)`,\n  a symmetric positive definite system solved by LDLᵀ: first order and L-stable in\n  the memory term;\n- overall first order in the period.\n"
        }
    };
    format!(
        "# Sampled {kind} controller of `{model}` ({float}, {lang})\n\nExported by `auv export` from `{file}` (sha256 `{sha}`). Default gains and\ninitial values: scenario `{scenario}`.\n\n## Use\n\n{usage}\n## Discretisation\n\n{discretisation}\nThe sine and cosine are the package's own branch-free `sin_cos` ({trig}).\n",
        kind = kind.name(),
        model = model.name,
        float = float.name(),
        lang = match dialect {
            Dialect::Rust => "Rust",
            Dialect::C => "C99",
        },
        file = model.file,
        sha = model.source_sha256,
        scenario = d.scenario,
        trig = match float {
            Float::F64 => "fdlibm's polynomials: within 2 ulp of libm",
            Float::F32 =>
                "Taylor polynomials of degree 9/10 after a three-part reduction: absolute error below 2.4e-7 for |x| ≤ 100, tested",
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy(text_edit: impl Fn(&str) -> String) -> (Model, Derived) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/toy.toml");
        let text = text_edit(&std::fs::read_to_string(&path).unwrap());
        let model = Model::from_str(&text, "toy.toml").unwrap();
        let derived = crate::derive(&model).unwrap();
        (model, derived)
    }

    fn defaults(nt: usize) -> ExportDefaults {
        ExportDefaults {
            scenario: "test".into(),
            gains: crate::sampled::SampledGains {
                kp: [1.0; 6],
                kd: [10.0; 6],
                gamma: vec![1.0; nt],
                k_theta: vec![1.0; nt],
                lambda_f: 1.0,
                eps_m: 10.0,
            },
            theta0: vec![0.0; nt],
        }
    }

    #[test]
    fn every_combination_exports_with_every_template_key_filled_and_the_same_bytes_twice() {
        let (model, derived) = toy(str::to_string);
        let d = defaults(model.theta.len());
        for kind in [ControllerKind::Ideal, ControllerKind::Adaptive] {
            for dialect in [Dialect::Rust, Dialect::C] {
                for float in [Float::F64, Float::F32] {
                    let a = export_package(&model, &derived, kind, dialect, float, &d).unwrap();
                    let b = export_package(&model, &derived, kind, dialect, float, &d).unwrap();
                    assert_eq!(a, b, "deterministic");
                    for f in &a {
                        assert_eq!(unfilled_key(&f.text), None, "{}", f.path);
                    }
                    let c_source = a.iter().find(|f| f.path.ends_with(".c"));
                    if let Some(c) = c_source {
                        assert!(!c.text.contains("math.h") && !c.text.contains(" . "));
                    }
                }
            }
        }
    }

    #[test]
    fn functions_outside_core_and_libm_free_c_are_refused_with_the_kernel_named() {
        let (model, derived) = toy(|t| t.replace("d11*abs(u)", "d11*sqrt(u*u + 1)"));
        let d = defaults(model.theta.len());
        let err = export_package(
            &model,
            &derived,
            ControllerKind::Ideal,
            Dialect::C,
            Float::F64,
            &d,
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("toy.toml") && msg.contains("ideal_control") && msg.contains("sqrt"),
            "{msg}"
        );
        let mut short = d.clone();
        short.theta0.pop();
        let err = export_package(
            &model,
            &derived,
            ControllerKind::Ideal,
            Dialect::Rust,
            Float::F64,
            &short,
        );
        assert!(matches!(err, Err(ExportError::Defaults { .. })));
    }

    #[test]
    fn c_text_removes_token_spacing_but_keeps_operators_apart() {
        let t: TokenStream = "const double t0 = t1 . s * eta [0] - (a + b) ;"
            .parse()
            .unwrap();
        assert_eq!(c_text(&t), "const double t0 = t1.s * eta[0] - (a + b);");
        assert_eq!(unfilled_key("a @KEY@ b @generated"), Some("KEY"));
        assert_eq!(unfilled_key("@generated by x; mail@host"), None);
    }
}
