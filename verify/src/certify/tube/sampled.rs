//! The sampled-data certificate: the robust tube of the ideal controller run at a period
//! `h` with a zero-order hold (what `auv export` writes), and the largest period for which
//! that tube is proved (docs/certificates.md, "Sampled-data tube").

use serde::Serialize;
use sim::Scenario;

use super::{ParameterBox, RobustTube, sampled_data_tube};
use crate::VerifyError;

/// Periods tried above and below the requested one, as factors of it.
const LARGEST_FACTOR: f64 = 16.0;
const SMALLEST_FACTOR: f64 = 1.0 / 64.0;
/// Bisection steps between the last proved and the first unproved period.
const BISECTIONS: usize = 4;

/// The sampled loop at one period, and the search for the largest proved one.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SampledData {
    /// The requested period [s].
    pub period: f64,
    /// The tube at it (`status` "proved" or "not proved: …").
    pub tube: RobustTube,
    /// The largest period tried whose tube is proved [s] (`None`: none down to 1/64 of the
    /// requested one). Between it and the smallest unproved period tried, nothing is known.
    pub largest_proved_period: Option<f64>,
    /// The smallest period tried whose tube is not proved [s].
    pub smallest_unproved_period: Option<f64>,
    /// Every period tried, in order, with its verdict.
    pub periods: Vec<PeriodTried>,
    /// Wall time of all proofs [s] (not part of the claim).
    pub wall_seconds: f64,
}

/// One period of the search.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PeriodTried {
    /// The period [s].
    pub period: f64,
    /// Whether its tube is proved.
    pub proved: bool,
    /// Its proved position bound on the scenario's window [m].
    pub position_error_bound: Option<f64>,
    /// Its tube's status ("proved" or why not).
    pub status: String,
}

impl SampledData {
    /// The verdict in one line.
    pub fn one_line(&self) -> String {
        let h = sim::output::human;
        format!(
            "sampled at {} s (zero-order hold): {}; largest proved period {}",
            h(self.period),
            self.tube.one_line(),
            self.largest_proved_period
                .map_or("none tried".to_string(), |p| format!("{} s", h(p)))
        )
    }
}

/// The sampled-data tube of `s`'s ideal controller at `period` for the plants of `pbox`
/// and, with `search`, the largest proved period: doubling (up to 16×) from a proved
/// period or halving (down to 1/64) from an unproved one, then bisecting geometrically.
pub fn sampled_data(
    s: &Scenario,
    pbox: &ParameterBox,
    period: f64,
    search: bool,
) -> Result<SampledData, VerifyError> {
    let clock = std::time::Instant::now();
    let tube = sampled_data_tube(s, pbox, period)?;
    let mut periods = vec![tried(period, &tube)];
    let proved = |h: f64, periods: &mut Vec<PeriodTried>| -> Result<bool, VerifyError> {
        let t = sampled_data_tube(s, pbox, h)?;
        periods.push(tried(h, &t));
        Ok(t.status == "proved")
    };
    let (mut good, mut bad) = if tube.status == "proved" {
        (Some(period), None)
    } else {
        (None, Some(period))
    };
    if search {
        // bracket
        while good.is_none() && bad.is_some_and(|b| b > period * SMALLEST_FACTOR * 1.5) {
            let h = bad.unwrap() / 2.0;
            if proved(h, &mut periods)? {
                good = Some(h)
            } else {
                bad = Some(h)
            }
        }
        while bad.is_none() && good.is_some_and(|g| g < period * LARGEST_FACTOR / 1.5) {
            let h = good.unwrap() * 2.0;
            if proved(h, &mut periods)? {
                good = Some(h)
            } else {
                bad = Some(h)
            }
        }
        if let (Some(_), Some(_)) = (good, bad) {
            for _ in 0..BISECTIONS {
                let h = (good.unwrap() * bad.unwrap()).sqrt();
                if proved(h, &mut periods)? {
                    good = Some(h)
                } else {
                    bad = Some(h)
                }
            }
        }
    }
    Ok(SampledData {
        period,
        tube,
        largest_proved_period: good,
        smallest_unproved_period: bad,
        periods,
        wall_seconds: clock.elapsed().as_secs_f64(),
    })
}

fn tried(period: f64, t: &RobustTube) -> PeriodTried {
    PeriodTried {
        period,
        proved: t.status == "proved",
        position_error_bound: t.position_error_bound,
        status: t.status.clone(),
    }
}
