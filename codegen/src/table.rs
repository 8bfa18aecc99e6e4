//! The run-time kernel interface ([`kernel_api::table`], re-exported) and what only the
//! generator knows how to build for it: a derived model's layout and kernel specs.

pub use kernel_api::table::*;

/// The layout of a parsed and derived model.
pub fn layout_of(model: &crate::Model, derived: &crate::Derived) -> ModelLayout {
    ModelLayout {
        file: model.file.clone(),
        theta_names: model.theta_names.clone(),
        theta_nominal: model.theta_values.clone(),
        adaptive: derived.layout,
        velocity_max: model.region.velocity_max,
        theta_max: model.region.theta_max,
        actuators: model.actuators.clone(),
        facts: crate::structure::structural_facts(model, derived),
        reduction: model.reduction.clone(),
    }
}

/// Specs of a derived model's kernels, in emission order.
pub fn specs_of(kernels: &[crate::kernel::Kernel]) -> Vec<KernelSpec> {
    kernels
        .iter()
        .map(|k| KernelSpec {
            name: k.name.clone(),
            inputs: k
                .inputs
                .iter()
                .map(|i| (i.name.clone(), i.symbols.len()))
                .collect(),
            outputs: k.outputs.len(),
            rows: k.rows,
            cols: k.cols,
            summary: k.summary.clone(),
            equation: k.equation.clone(),
        })
        .collect()
}
