//! Verification of the paper's claims: model property checks and identifiability
//! ([`check`]), Clarabel SDP/LMI programs ([`sdp`]), contraction certificates for λ1 and
//! λ2 and the robust and sampled-data tubes ([`certify`]), the floating-point proofs
//! behind every number called certified ([`verified`]), the excitation design
//! ([`excite`]), the paper's reproduction and its report ([`paper`]), and the closed-loop
//! check of an exported controller ([`export_check`]), and the torpedo's checks and
//! report ([`torpedo`]).
//!
//! Check a model and certify a scenario's contraction rate:
//!
//! ```
//! let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml");
//! let report = verify::check::check_model_file(&path)?;
//! assert_eq!(report.regressor_rank, (21, 22)); // −(W − B) and Θ_c3 cannot be told apart
//!
//! let s = sim::Scenario::from_str(
//!     "base = \"paper-ideal\"\nduration = 10.0\n",
//!     "short.toml",
//! )?;
//! let cert = verify::certify::certify(&s, None)?;
//! // λ1 = min(K_p, K_D)/... is limited by K_p = 0.1 here; certified means proved
//! assert!(cert.certified_rate > 0.0999 && cert.certified_rate <= 0.1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod actuated;
pub mod ccm;
pub mod certify;
pub mod check;
pub mod excite;
pub mod export_check;
pub mod midrad;
pub mod paper;
pub mod sdp;
pub mod torpedo;
pub mod verified;

/// Errors of the verifier (an uncertified rate is a result, not an error).
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// The model file is invalid.
    #[error(transparent)]
    Model(codegen::ModelError),
    /// A kernel refused its input.
    #[error(transparent)]
    Kernel(#[from] generated::KernelError),
    /// A model call failed (a refused input, with the time, or a shape error).
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// The solver could not be set up.
    #[error("solver: {0}")]
    Solver(String),
    /// The metric is not positive definite.
    #[error("the metric is not positive definite")]
    MetricNotPositiveDefinite,
    /// The simulation contradicts a bound the certificate calls proved: a bug somewhere
    /// (`auv certify` exits 2 on it).
    #[error(
        "scenario `{scenario}`: internal inconsistency: {claim} is proved to be at most {claimed:.9e}, but the simulation gives {observed:.9e} at t = {at} s — a proved bound cannot be violated, so this is a bug in the certificate or the simulator"
    )]
    Inconsistent {
        /// Scenario.
        scenario: String,
        /// The bound, in words.
        claim: String,
        /// Its proved value.
        claimed: f64,
        /// What the simulation gives.
        observed: f64,
        /// Where.
        at: f64,
    },
    /// Writing output failed.
    #[error("{0}")]
    Io(String),
    /// What was asked is not supported (yet) for this input; the message says what is.
    #[error("{0}")]
    Unsupported(String),
    /// An error met while doing something, named (`simulating `paper-ideal``).
    #[error("{during}")]
    During {
        /// What was being done.
        during: String,
        /// The error.
        #[source]
        source: Box<VerifyError>,
    },
}

impl VerifyError {
    /// Whether this error, or one it wraps, is [`VerifyError::Inconsistent`] (a bug, not
    /// a failed proof: `auv` exits 2 on it).
    pub fn is_inconsistent(&self) -> bool {
        match self {
            VerifyError::Inconsistent { .. } => true,
            VerifyError::During { source, .. } => source.is_inconsistent(),
            _ => false,
        }
    }
}

/// Name what was being done when an error happened (like `anyhow::Context`, typed).
pub trait During<T> {
    /// Wrap the error with `what` (evaluated only on error).
    fn during(self, what: impl FnOnce() -> String) -> Result<T, VerifyError>;
}

impl<T, E: Into<VerifyError>> During<T> for Result<T, E> {
    fn during(self, what: impl FnOnce() -> String) -> Result<T, VerifyError> {
        self.map_err(|e| VerifyError::During {
            during: what(),
            source: Box::new(e.into()),
        })
    }
}
