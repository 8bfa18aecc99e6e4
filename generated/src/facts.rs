//! What the generator proved about a model at build time (`codegen::structure`), as a
//! constant per generated model (`<model>::FACTS`): see [`kernel_api::ModelFacts`].

pub use kernel_api::ModelFacts;
