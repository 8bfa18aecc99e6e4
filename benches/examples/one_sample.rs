//! One paper-adaptive sample, metrics only, for instruction counts under callgrind:
//! `valgrind --tool=callgrind target/release/examples/one_sample RTOL JACOBIAN_REFRESH [METHOD]`
//! (METHOD: rosenbrock, the default, radau5 or rodas4; the refresh applies to rosenbrock).
fn main() {
    let mut a = std::env::args().skip(1);
    let tol: f64 = a.next().map_or(1e-7, |x| x.parse().expect("RTOL"));
    let refresh: u32 = a.next().map_or(2, |x| x.parse().expect("JACOBIAN_REFRESH"));
    let method = a.next().unwrap_or_else(|| "rosenbrock".into());
    let refresh_line = if method == "rosenbrock" {
        format!("jacobian_refresh = {refresh}\n")
    } else {
        String::new()
    };
    let text = format!(
        "base = \"paper-adaptive\"\n[integrator]\nmethod = \"{method}\"\nrtol = {tol:e}\natol = {tol:e}\n{refresh_line}"
    );
    let s = sim::Scenario::from_str(&text, "one_sample.toml").expect("scenario");
    let settings = sweep::plan::MetricSettings {
        convergence_tolerance: 0.05,
        divergence_bound: 100.0,
    };
    let t = std::time::Instant::now();
    let m = sweep::run_metrics(&s, settings);
    let c = m.completed.as_ref().expect("completed");
    println!(
        "{method} rtol {tol:e} refresh {refresh}: {:.3} s, {:?} steps, RMS error {:.6e} m, max estimate error {:.6e}",
        t.elapsed().as_secs_f64(),
        m.steps_accepted,
        c.rms_position_error,
        c.estimate_errors
            .as_ref()
            .map_or(0.0, |e| e.iter().copied().fold(0.0, f64::max))
    );
}
