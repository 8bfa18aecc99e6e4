//! Source of the compiled kernels of an actuated model (`kind = "actuated"`,
//! docs/remus100.md) and of the controller files written for it: the plant's right-hand
//! side and its two Jacobians, each controller's laws (commands, then its states' rates)
//! and its states' initial values, and a table of slice-taking entry points the simulator
//! dispatches through when a loaded file's SHA-256 matches the compiled one.

use proc_macro2::TokenStream;
use quote::{format_ident, quote};

use crate::emit::{emit_kernel, format_file, sign_helper};
use crate::kernel::{Kernel, KernelInput};
use crate::{ActuatedModel, Arena, ControllerModel, GenerateError, NodeId};

fn input(name: &str, doc: &str, symbols: &[NodeId]) -> KernelInput {
    KernelInput {
        name: name.into(),
        doc: doc.into(),
        symbols: symbols.to_vec(),
    }
}

fn kernel(
    name: &str,
    summary: &str,
    inputs: Vec<KernelInput>,
    rows: usize,
    cols: usize,
    outputs: Vec<NodeId>,
) -> Kernel {
    Kernel {
        name: name.into(),
        summary: summary.into(),
        equation: "docs/remus100.md".into(),
        inputs,
        rows,
        cols,
        outputs,
    }
}

/// `name_slices(a, b, …, out)`: the kernel `name` called on slices (each of its input's
/// length) with the result copied into `out`.
fn slice_entry(k: &Kernel) -> TokenStream {
    let name = format_ident!("{}", k.name);
    let entry = format_ident!("{}_slices", k.name);
    let args: Vec<_> = k
        .inputs
        .iter()
        .map(|i| format_ident!("{}", i.name))
        .collect();
    let lens: Vec<_> = k.inputs.iter().map(|i| i.symbols.len()).collect();
    let doc = format!(
        " [`{}`] on slices of lengths {lens:?}, its {} outputs written into `out`; `None` when a length differs.",
        k.name,
        k.rows * k.cols
    );
    quote! {
        #[doc = #doc]
        pub fn #entry(#(#args: &[f64],)* out: &mut [f64]) -> Option<()> {
            let value = #name(#(#args.try_into().ok()?),*);
            out.get_mut(..value.len())?.copy_from_slice(&value);
            Some(())
        }
    }
}

fn emit_all(arena: &Arena, kernels: &[Kernel]) -> Result<TokenStream, GenerateError> {
    let mut items = sign_helper();
    for k in kernels {
        items.extend(emit_kernel(arena, k)?.tokens);
        items.extend(slice_entry(k));
    }
    Ok(items)
}

/// The plant's kernels: `plant_rhs_actuated(η, ν, u, Θ)` (u after clamping) and its
/// Jacobians in `[η; ν]` and in `u`.
fn plant_kernels(model: &mut ActuatedModel) -> Vec<Kernel> {
    let k = model.kernels();
    let n = model.inputs.len();
    let args = || {
        vec![
            input("eta", "η = [x, y, z, φ, θ, ψ]", &model.position),
            input("nu", "ν = [u, v, w, p, q, r]", &model.velocity),
            input("u", "the inputs' positions, after clamping", &model.inputs),
            input("theta", "the kernel parameters Θ", &model.theta),
        ]
    };
    vec![
        kernel(
            "plant_rhs_actuated",
            "[η̇; ν̇] of the actuated plant",
            args(),
            12,
            1,
            k.rhs,
        ),
        kernel(
            "plant_state_jacobian",
            "∂[η̇; ν̇]/∂[η; ν], row-major",
            args(),
            12,
            12,
            k.state_jacobian,
        ),
        kernel(
            "plant_input_jacobian",
            "∂[η̇; ν̇]/∂u, row-major",
            args(),
            12,
            n,
            k.input_jacobian,
        ),
    ]
}

/// A controller's kernels: `laws(plant, references, own)` → the commands then the rates
/// of its states, and `initial(plant, references)`.
pub(crate) fn controller_kernels(c: &ControllerModel) -> Vec<Kernel> {
    let plant = || input("plant", "the plant's state [η; ν]", &c.plant_states);
    let references = || input("references", "the references, in order", &c.references);
    let own = || input("own", "the controller's states", &c.states);
    let outputs: Vec<NodeId> = c.outputs.iter().chain(&c.rates).copied().collect();
    let rows = outputs.len();
    let laws_doc = "the commands (one per plant input), then the rates of the controller's states";
    let mut kernels = vec![
        kernel(
            "laws",
            laws_doc,
            vec![plant(), references(), own()],
            rows,
            1,
            outputs,
        ),
        kernel(
            "initial",
            "the controller's states at t = 0",
            vec![plant(), references()],
            c.initial.len(),
            1,
            c.initial.clone(),
        ),
    ];
    if let Some(g) = &c.guidance {
        let summary = "the waypoint guidance's switch: the leg is done when it is ≥ 0";
        let args = vec![plant(), references(), own()];
        kernels.push(kernel("switch", summary, args, 1, 1, vec![g.switch]));
    }
    kernels
}

/// The source of `model`'s compiled module, with one submodule per controller.
pub fn generate_actuated_source(
    model: &mut ActuatedModel,
    controllers: &[ControllerModel],
    display_path: &str,
) -> Result<String, GenerateError> {
    let kernels = plant_kernels(model);
    let mut items = emit_all(&model.arena, &kernels)?;
    let mut tables = Vec::new();
    for c in controllers {
        let module = format_ident!("{}", c.name);
        let body = emit_all(&c.arena, &controller_kernels(c))?;
        let (name, sha) = (&c.name, &c.source_sha256);
        let (nr, ns) = (c.references.len(), c.states.len());
        let switch = match c.guidance {
            Some(_) => quote!(Some(#module::switch_slices)),
            None => quote!(None),
        };
        items.extend(quote! {
            #[doc = concat!(" Kernels of the controller file `", #name, "`.")]
            pub mod #module { #body }
        });
        tables.push(quote! {
            crate::CompiledController {
                name: #name,
                sha256: #sha,
                references: #nr,
                states: #ns,
                laws: #module::laws_slices,
                initial: #module::initial_slices,
                switch: #switch,
            }
        });
    }
    let (name, sha) = (&model.name, &model.source_sha256);
    let (ni, nt) = (model.inputs.len(), model.theta.len());
    items.extend(quote! {
        /// This model's compiled kernels and its controllers', for the simulator's dispatch.
        pub static TABLE: crate::CompiledActuated = crate::CompiledActuated {
            name: #name,
            sha256: #sha,
            inputs: #ni,
            parameters: #nt,
            rhs: plant_rhs_actuated_slices,
            state_jacobian: plant_state_jacobian_slices,
            input_jacobian: plant_input_jacobian_slices,
            controllers: &[#(#tables),*],
        };
    });
    format_file(
        &format!("@generated by generated/build.rs from {display_path}: actuated-model kernels."),
        items,
    )
    .map_err(GenerateError::Format)
}
