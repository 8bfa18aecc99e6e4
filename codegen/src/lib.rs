//! Symbolic engine, model-file parser and Rust kernel generator of the AUV toolkit.
//!
//! Used at build time by `generated/build.rs` (model files → unrolled kernels) and at
//! run time by `auv check` (parse and check a model without compiling it).
//!
//! Load a model file, derive its kernels and generate their Rust source:
//!
//! ```
//! let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/toy.toml");
//! let model = codegen::Model::from_file(&path)?;
//! assert_eq!(model.theta_names.len(), model.theta_values.len());
//! let generated = codegen::generate_model_source(&model, "models/toy.toml")?;
//! assert!(generated.source.contains("pub fn plant_rhs("));
//! // every kernel reports its shape and its operation count, measured on the printed code
//! let rhs = generated.kernels.iter().find(|k| k.name == "plant_rhs").unwrap();
//! assert_eq!((rhs.rows, rhs.cols), (12, 1));
//! assert!(rhs.ops.total() > 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A broken file is an error naming the file, the line and the field:
//!
//! ```
//! let err = codegen::Model::from_str("[model]\nname = \"x\"\n", "mine.toml").unwrap_err();
//! assert_eq!(err.file, "mine.toml");
//! assert!(err.to_string().starts_with("mine.toml"));
//! ```

pub mod actuators;
pub mod derive;
#[cfg(feature = "emit")]
pub mod emit;
pub mod eval;
#[cfg(feature = "emit")]
pub mod export;
#[cfg(feature = "emit")]
pub mod export_actuated;
#[cfg(feature = "emit")]
pub mod export_actuated_c;
pub mod expr;
#[cfg(feature = "emit")]
pub mod generate;
#[cfg(feature = "emit")]
pub mod generate_actuated;
pub mod interpret;
pub mod kernel;
pub mod model;
pub mod parse;
pub mod reparameterise;
pub mod rigid_body;
#[cfg(feature = "emit")]
pub mod schedule;
pub mod structure;
pub mod table;
#[cfg(feature = "emit")]
pub mod testgen;

pub use kernel_api::{interval, sampled};

pub use actuators::Actuators;
pub use derive::{AdaptiveLayout, DeriveError, Derived, derive};
pub use eval::Tape;
pub use expr::{Arena, Func, Node, NodeId};
#[cfg(feature = "emit")]
pub use generate::{
    GenerateError, GeneratedSource, KernelReport, generate_model_source,
    generate_trajectories_source,
};
#[cfg(feature = "emit")]
pub use generate_actuated::generate_actuated_source;
pub use interpret::{InterpretError, InterpretedModel};
pub use interval::Interval;
pub use model::{
    ActuatedKernels, ActuatedModel, ClosedLoopExpressions, ControllerModel, GuidanceLaw, Model,
    ModelError, Trajectory, hex, sha256_hex,
};
pub use reparameterise::Reduction;
pub use structure::{StructuralFacts, structural_facts};
pub use table::{KernelSpec, KernelTable, ModelLayout, TableError};
