//! A certificate as `auv certify` asks for it: the run's certificate with the tubes that
//! were requested (a robust tube for a parameter box, a sampled-data tube at a period),
//! the certificate of the box a sweep plan spans, and the reasons a run is not proved.

use sim::{RunOutput, Scenario};

use super::{Certificate, ParameterBox, certify, robust_tube, sampled_data};
use crate::{During, VerifyError};

/// The tubes asked for besides the certificate.
#[derive(Clone, Debug, Default)]
pub struct Tubes {
    /// The robust tube's box: ±`percent` % on `parameters` (empty: every parameter).
    pub mismatch: Option<(f64, Vec<String>)>,
    /// The sampled-data tube's period [s].
    pub period: Option<f64>,
}

/// The certificate of `run` (a simulation of `s`) with the tubes in `tubes`.
pub fn certify_with_tubes(
    s: &Scenario,
    run: &RunOutput,
    tubes: &Tubes,
) -> Result<Certificate, VerifyError> {
    let mut cert = certify(s, Some(run))?;
    let pbox = match &tubes.mismatch {
        Some((percent, names)) => {
            Some(ParameterBox::relative(s, names, percent / 100.0).during(|| "--mismatch".into())?)
        }
        None => None,
    };
    if let Some(pbox) = &pbox {
        cert.robust_tube = Some(robust_tube(s, pbox, Some(run))?);
    }
    if let Some(h) = tubes.period {
        let pbox = match pbox {
            Some(b) => b,
            None => ParameterBox::relative(s, &[], 0.0)?,
        };
        cert.sampled_data = Some(sampled_data(s, &pbox, h, true).during(|| "--period".into())?);
    }
    Ok(cert)
}

/// The certificate of a sweep plan's base scenario with the robust tube of the box its
/// bounded variations span; what the plan varies beyond the box is listed in the tube's
/// `not_included`.
pub fn certify_plan(plan: &sweep::Plan) -> Result<Certificate, VerifyError> {
    let (pbox, uncovered) = ParameterBox::from_plan(plan)?;
    let s = plan.base();
    let run = sim::simulate(s).during(|| format!("simulating `{}`", s.name()))?;
    let mut cert = certify(s, Some(&run))?;
    let mut tube = robust_tube(s, &pbox, Some(&run))?;
    if !uncovered.is_empty() {
        tube.disturbance.not_included.push(format!(
            "the plan also varies {}, which the box does not cover (the tube is for the base scenario's initial state and gains)",
            uncovered.join(", ")
        ));
    }
    cert.robust_tube = Some(tube);
    Ok(cert)
}

impl Certificate {
    /// Why the run as configured is not proved (`None`: it is): the certificate's own
    /// reasons, and every tube asked for that is not proved.
    pub fn unproved(&self) -> Option<String> {
        let mut why = Vec::new();
        if !self.run_is_proved() {
            why.extend(self.not_proved_because.iter().cloned());
        }
        if let Some(t) = self.robust_tube.as_ref().filter(|t| t.status != "proved") {
            why.push(format!("robust tube {}", t.status));
        }
        if let Some(d) = self
            .sampled_data
            .as_ref()
            .filter(|d| d.tube.status != "proved")
        {
            why.push(format!(
                "sampled-data tube at {} s {}",
                sim::output::human(d.period),
                d.tube.status
            ));
        }
        (!why.is_empty()).then(|| format!("`{}`: {}", self.scenario, why.join("; ")))
    }
}
