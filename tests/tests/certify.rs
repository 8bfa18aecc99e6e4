//! Certificates against known values: λ1 on the region, the paper's bound, the metric
//! search bracket, consistency with simulation; λ2 has a state-independent null direction.

use sim::{Scenario, simulate};

#[test]
fn lambda1_is_certified_on_the_region_and_below_the_observed_rate() {
    let s = Scenario::load("paper-ideal").unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    // K_p = 0.1 I limits the rate; D(v) ⪰ 0 and K_D/M ≫ 0.1 elsewhere
    assert!(c.region.certified.is_some(), "{}", c.region.reason);
    assert!(
        (c.certified_rate - 0.1).abs() < 1e-6 && c.certified_rate <= 0.1,
        "{}",
        c.certified_rate
    );
    assert!(c.sampled.solver_margin >= 0.0 && c.sampled.solver_margin < 1e-6);
    assert!(
        (c.paper_bound
            - 0.1
                / generated::remus::THETA_NOMINAL[..6]
                    .iter()
                    .copied()
                    .fold(0.0, f64::max))
        .abs()
            < 1e-12,
        "{}",
        c.paper_bound
    );
    let ms = c.metric_search.as_ref().unwrap();
    assert!(ms.certified >= c.certified_rate - 1e-9);
    assert!(ms.infeasible.is_some_and(|h| h >= ms.certified));
    let o = c.observed.as_ref().unwrap();
    assert!(
        o.endpoint_rate >= c.certified_rate,
        "observed {} < certified {}",
        o.endpoint_rate,
        c.certified_rate
    );
    assert!(o.max_velocity_fraction <= 1.0 && o.max_pitch_fraction <= 1.0);
}

#[test]
fn lambda2_has_a_null_direction_along_the_unidentifiable_parameters() {
    let s = Scenario::load("paper-adaptive").unwrap();
    let c = verify::certify::certify(&s, None).unwrap();
    assert_eq!(c.certified_rate, 0.0);
    assert!(c.verdict.starts_with("semi-contraction"), "{}", c.verdict);
    let nd = c.null_direction.as_ref().expect("null direction");
    let names: Vec<&str> = nd.direction.iter().map(|d| d.0.as_str()).collect();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(
        names.contains(&"xi_theta.neg_wb") && names.contains(&"xi_theta.tc3"),
        "{names:?}"
    );
    // λ2 grows with λ_z until K_p limits it
    let last = c.lambda2_vs_lambda_z.last().unwrap();
    assert!((last.1 - 0.2).abs() < 1e-6, "{last:?}");
}
