//! Accuracy and speed study of the integrators on a paper scenario: states at
//! t = 10, 30, 60, 100 s against a tight-tolerance reference, and wall time.
//! `cargo run --release -p sim --example accuracy -- paper-adaptive 2e-4 1e-4`
use std::time::Instant;

fn states(s: &sim::Scenario) -> (Vec<Vec<f64>>, f64, u64) {
    let t0 = Instant::now();
    let r = sim::simulate(s).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let n = r.n_cols();
    let t = r.column("t").unwrap();
    let picks: Vec<Vec<f64>> = [10.0, 30.0, 60.0, 100.0]
        .iter()
        .map(|tt| {
            let k = t.iter().position(|x| (x - tt).abs() < 1e-9).unwrap();
            r.rows[k * n + 1..k * n + 13].to_vec()
        })
        .collect();
    (picks, wall, r.summary.stats.steps_accepted)
}

fn rel(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            x.iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs() / (1.0 + p.abs().max(q.abs())))
        })
        .fold(0.0, f64::max)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or("paper-adaptive".into());
    let steps: Vec<f64> = args.map(|a| a.parse().unwrap()).collect();
    let scen = |extra: &str| {
        sim::Scenario::from_str(&format!("base = \"{name}\"\n{extra}"), "study").unwrap()
    };
    let (reference, wall_ref, n_ref) = states(&scen("[integrator]\nrtol = 1e-12\natol = 1e-12\n"));
    println!("reference rtol=atol=1e-12: {n_ref} steps, {wall_ref:.3} s");
    let (def, wall_def, n_def) = states(&scen(""));
    println!(
        "default (rtol=atol=1e-9): {n_def} steps, {wall_def:.3} s, max rel diff at 10/30/60/100 s = {:.2e}",
        rel(&def, &reference)
    );
    for tol in [1e-6, 1e-7, 1e-8] {
        let (x, w, n) = states(&scen(&format!(
            "[integrator]\nrtol = {tol:e}\natol = {tol:e}\n"
        )));
        println!(
            "rosenbrock tol {tol:e}: {n} steps, {w:.3} s, max rel diff {:.2e}",
            rel(&x, &reference)
        );
    }
    if name == "paper-adaptive" {
        let (w, n) = integrate_only(&scen("[integrator]\nrtol = 1e-7\natol = 1e-7\n"));
        println!("integration only, rosenbrock 1e-7: {n} steps, {w:.3} s");
        for &h in &steps {
            let (w, n) = integrate_only(&scen(&format!(
                "[integrator]\nmethod = \"rk4\"\nstep = {h:e}\n"
            )));
            println!("integration only, rk4 h = {h:e}: {n} steps, {w:.3} s");
        }
    }
    for h in steps {
        let s = scen(&format!("[integrator]\nmethod = \"rk4\"\nstep = {h:e}\n"));
        let t0 = Instant::now();
        match sim::simulate(&s) {
            Ok(_) => {
                let (x, w, n) = states(&s);
                println!(
                    "rk4 h = {h:e}: {n} steps, {w:.3} s, max rel diff {:.2e}",
                    rel(&x, &reference)
                );
            }
            Err(e) => println!("rk4 h = {h:e}: {e} ({:.3} s)", t0.elapsed().as_secs_f64()),
        }
    }
}

/// Integration alone (no recording): the same loop with an observer that does nothing.
#[allow(dead_code)]
pub fn integrate_only(s: &sim::Scenario) -> (f64, u64) {
    struct Nop;
    impl<const N: usize> sim::integrate::Observer<N> for Nop {
        fn observe(&mut self, _t: f64, _x: &[f64; N]) -> Result<(), sim::SimError> {
            Ok(())
        }
    }
    let mut sys = sim::closed_loop::AdaptiveLoop {
        vehicle: generated::Vehicle::default(),
        gains: sim::closed_loop::control_gains(s),
        adaptive: sim::closed_loop::adaptive_gains(s).unwrap(),
        theta: s.theta_true(),
        trajectory: sim::closed_loop::TrajectorySource::Helix,
    };
    let x0 = sim::closed_loop::adaptive_initial_state(s);
    let mut ws = sim::integrate::Workspace::<
        { sim::closed_loop::N_ADAPTIVE },
        { generated::vehicle::N_STIFF },
    >::new();
    let t0 = Instant::now();
    let st = sim::integrate::integrate(
        &mut sys,
        s.integrator(),
        0.0,
        s.duration(),
        &x0,
        s.output_interval(),
        &mut Nop,
        &mut ws,
    )
    .unwrap();
    (t0.elapsed().as_secs_f64(), st.steps_accepted)
}
