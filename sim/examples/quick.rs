//! Run a scenario and print its step statistics (development aid).
fn main() {
    let name = std::env::args().nth(1).unwrap_or("paper-ideal".into());
    let s = sim::Scenario::load(&name).unwrap();
    let r = sim::simulate(&s).unwrap();
    println!("{:?}", r.summary.stats);
    println!("wall {:.3}s", r.summary.wall_time_seconds);
    println!("tracking {:?}", r.summary.tracking);
    if let Some(a) = &r.summary.adaptive {
        for p in &a.parameters {
            println!(
                "{} {} {} {:?}",
                p.name, p.final_estimate, p.final_error, p.within_1pct_after
            );
        }
        println!("eig {:?}", a.final_z_eigenvalues);
        println!("weak {:?}", a.least_excited);
        println!(
            "resid {} tauf {} lmin {}",
            a.max_filter_identity_residual, a.max_abs_tau_f, a.lambda_min_z_after_settle
        );
    }
}
