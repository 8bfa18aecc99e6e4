//! Where a certificate's inputs came from (model, scenario, solver and BLAS versions,
//! seed) and every Clarabel call with what was done with its answer.

use serde::Serialize;
use sim::Scenario;

use super::{SCHEMA_VERSION, SEED};

/// Where every input came from.
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    /// Layout version of `certificate.json`.
    pub schema_version: u32,
    /// Version of this toolkit.
    pub tool_version: String,
    /// Model name.
    pub model: String,
    /// Model file (relative to the workspace).
    pub model_file: String,
    /// SHA-256 of the model file the kernels were generated from.
    pub model_sha256: String,
    /// Scenario name.
    pub scenario: String,
    /// SHA-256 of the scenario as the run used it (canonical JSON).
    pub scenario_sha256: String,
    /// Clarabel version, read from the build's `Cargo.lock`.
    pub clarabel_version: String,
    /// BLAS/LAPACK provider linked into Clarabel.
    pub blas_provider: String,
    /// Seed of every sampler.
    pub seed: u64,
}

/// One Clarabel call and what was done with its answer.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SolverCall {
    /// What the call was for.
    pub purpose: String,
    /// Clarabel's status, verbatim.
    pub status: String,
    /// Interior-point iterations.
    pub iterations: u32,
    /// What the status means for the claim.
    pub interpretation: String,
}

/// One line of "How this was checked".
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ProofNote {
    /// The number.
    pub quantity: String,
    /// Its value.
    pub value: f64,
    /// How it was proved (or that it was not).
    pub how: String,
}

pub(super) fn scenario_hash(s: &Scenario) -> String {
    codegen::sha256_hex(serde_json::to_string(s).unwrap_or_default().as_bytes())
}

pub(super) fn provenance(s: &Scenario) -> Provenance {
    let m = s.model();
    Provenance {
        schema_version: SCHEMA_VERSION,
        tool_version: env!("CARGO_PKG_VERSION").into(),
        model: m.name().into(),
        model_file: m.layout().file.clone(),
        model_sha256: m.sha256().into(),
        scenario: s.name().to_string(),
        scenario_sha256: scenario_hash(s),
        clarabel_version: env!("AUV_CLARABEL_VERSION").into(),
        blas_provider: lapack_shim::PROVIDER.into(),
        seed: SEED,
    }
}
