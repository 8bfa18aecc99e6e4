//! The closed-loop check of an exported controller file (`auv export --scenario
//! remus100-lawnmower`, docs/export.md, "Controller files"): the scenario run with the
//! controller sampled at the package's period, as the package runs it
//! ([`sim::actuated::closed_loop::simulate_sampled`]), beside the continuous loop. The
//! sampled loop *tracks* when it completes and its settled position errors (depth,
//! cross-track) exceed the continuous loop's by at most the track bound.

use serde::Serialize;
use sim::actuated::closed_loop::{ActuatedScenario, ActuatedSummary, simulate, simulate_sampled};

use crate::VerifyError;

/// What the check found.
#[derive(Clone, Debug, Serialize)]
pub struct SampledCheck {
    /// Scenario.
    pub scenario: String,
    /// The controller's period [s].
    pub period: f64,
    /// Allowed growth of each settled position error over the continuous loop's [m].
    pub track_bound: f64,
    /// The continuous loop.
    pub continuous: ActuatedSummary,
    /// The sampled loop, when it completed.
    pub sampled: Option<ActuatedSummary>,
    /// Whether the sampled loop tracks.
    pub tracks: bool,
    /// Why not (empty when it tracks).
    pub reason: String,
}

/// `(name, continuous, sampled)` of each settled position error both runs have.
fn position_errors(c: &ActuatedSummary, s: &ActuatedSummary) -> Vec<(&'static str, f64, f64)> {
    let cross = |x: &ActuatedSummary| x.path.as_ref().and_then(|p| p.max_abs_cross_track_settled);
    let depth = |x: &ActuatedSummary| x.max_depth_error_settled.map(f64::abs);
    let mut out = Vec::new();
    if let (Some(a), Some(b)) = (depth(c), depth(s)) {
        out.push(("settled depth error", a, b));
    }
    if let (Some(a), Some(b)) = (cross(c), cross(s)) {
        out.push(("settled cross-track error", a, b));
    }
    out
}

/// Run the check at `period`.
pub fn check(
    s: &ActuatedScenario,
    period: f64,
    track_bound: f64,
) -> Result<SampledCheck, VerifyError> {
    let continuous = simulate(s)?.summary;
    let mut c = SampledCheck {
        scenario: s.spec.name.clone(),
        period,
        track_bound,
        continuous,
        sampled: None,
        tracks: false,
        reason: String::new(),
    };
    match simulate_sampled(s, period) {
        Err(sim::SimError::NonFinite { time, .. }) => {
            c.reason = format!(
                "the sampled loop diverged at t = {} s",
                sim::output::human(time)
            );
        }
        Err(e) => return Err(e.into()),
        Ok(run) => {
            let worse: Vec<String> = position_errors(&c.continuous, &run.summary)
                .into_iter()
                .filter(|(_, a, b)| *b > a + track_bound)
                .map(|(what, a, b)| format!("{what} {b:.3} m against {a:.3} m continuous"))
                .collect();
            c.tracks = worse.is_empty();
            c.reason = worse.join("; ");
            c.sampled = Some(run.summary);
        }
    }
    Ok(c)
}

impl SampledCheck {
    /// `closed-loop.md` of the package.
    pub fn markdown(&self) -> String {
        format!(
            "# Closed-loop check: `{}` at {} s\n\nThe scenario simulated with the controller sampled every {} s as the package runs it (commands held, internal states by forward Euler, the waypoint switch at each sample), beside the continuous loop. It tracks when it completes and no settled position error grows by more than {} m.\n\n{}",
            self.scenario,
            sim::output::human(self.period),
            sim::output::human(self.period),
            sim::output::human(self.track_bound),
            self.terminal()
        )
    }

    /// The verdict and both runs' lines, for the terminal.
    pub fn terminal(&self) -> String {
        let verdict = if self.tracks {
            "tracks"
        } else {
            "does not track"
        };
        let reason = match self.reason.is_empty() {
            true => String::new(),
            false => format!(": {}", self.reason),
        };
        let mut out = format!(
            "**{verdict}**{reason}\n\n- continuous: {}\n",
            self.continuous.terminal()
        );
        if let Some(s) = &self.sampled {
            out.push_str(&format!("- sampled: {}\n", s.terminal()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fine_period_tracks_and_a_coarse_one_does_not() {
        let s = ActuatedScenario::load("remus100-depth-step").unwrap();
        let fine = check(&s, 0.01, 0.05).unwrap();
        assert!(fine.tracks, "{}", fine.markdown());
        let coarse = check(&s, 2.0, 0.05).unwrap();
        assert!(!coarse.tracks, "{}", coarse.markdown());
        assert!(!coarse.reason.is_empty());
        assert!(coarse.markdown().contains("does not track"));
    }
}
