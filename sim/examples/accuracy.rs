//! Accuracy and speed study of the integrators on a paper scenario: every recorded output
//! (η and v, the estimates θ̂, the control τ) at t = 10, 30, 60, 100 s against a
//! reference (ROS34PW2 at 1e-12), cross-checked by a second method (RODAS4 at 1e-12 for
//! the ideal loop, whose Jacobian is exact; RK4 at the smallest step given for the
//! adaptive loop), per group, with steps and wall time, for ROS34PW2 and RODAS4.
//! `cargo run --release -p sim --example accuracy -- paper-adaptive 2e-4 1e-4 5e-5`
//! `cargo run --release -p sim --example accuracy -- paper-ideal`
use std::time::Instant;

use sim::accuracy::{Groups, group_errors, groups_at};

fn states(s: &sim::Scenario) -> (Groups, f64, u64) {
    let t0 = Instant::now();
    let r = sim::simulate(s).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let groups = groups_at(&r, &[10.0, 30.0, 60.0, 100.0]);
    (groups, wall, r.summary.stats.steps_accepted)
}

/// [`group_errors`] in words.
fn rel(a: &Groups, b: &Groups) -> String {
    let e = group_errors(a, b);
    let hat = if a[1].iter().all(|r| r.is_empty()) {
        "—".to_string()
    } else {
        format!("{:.1e}", e[1])
    };
    format!("η,v {:.1e}  θ̂ {hat}  τ {:.1e}", e[0], e[2])
}

/// The worst of the three groups: the error on every output.
fn worst(a: &Groups, b: &Groups) -> f64 {
    group_errors(a, b).into_iter().fold(0.0, f64::max)
}

use plot::{WorkPrecisionLine as Line, work_precision_diagram as diagram};

fn main() {
    let mut name = "paper-adaptive".to_string();
    let mut steps: Vec<f64> = Vec::new();
    let mut svg: Option<String> = None;
    let mut args = std::env::args().skip(1);
    let mut first = true;
    while let Some(a) = args.next() {
        if a == "--svg" {
            svg = args.next();
        } else if first && a.parse::<f64>().is_err() {
            name = a;
        } else {
            steps.push(a.parse().expect("an RK4 step"));
        }
        first = false;
    }
    // outputs every 1 s (the study reads t = 10, 30, 60, 100 s)
    let scen = |extra: &str| {
        sim::Scenario::from_str(
            &format!("base = \"{name}\"\noutput_interval = 1.0\n{extra}"),
            "study",
        )
        .unwrap()
    };
    // the reference: two different methods, and how far apart they are
    let (reference, wall_ref, n_ref) = states(&scen(
        "[integrator]\nmethod = \"rosenbrock\"\nrtol = 1e-12\natol = 1e-12\n",
    ));
    println!("reference ROS34PW2 rtol=atol=1e-12: {n_ref} steps, {wall_ref:.3} s");
    let adaptive = scen("").controller() == sim::ControllerKind::Adaptive;
    // RODAS4 needs an exact Jacobian, which the ideal loop has; for the adaptive loop
    // the cross-check is RK4 at the smallest step given
    let h_min = steps.iter().copied().fold(f64::INFINITY, f64::min);
    let cross = if adaptive {
        assert!(
            h_min.is_finite(),
            "give RK4 steps for the adaptive cross-check"
        );
        format!("[integrator]\nmethod = \"rk4\"\nstep = {h_min:e}\n")
    } else {
        "[integrator]\nmethod = \"rodas4\"\nrtol = 1e-12\natol = 1e-12\n".to_string()
    };
    let (cross_ref, wall_cr, n_cr) = states(&scen(&cross));
    println!(
        "cross-check {}: {n_cr} steps, {wall_cr:.3} s, max rel diff from the reference {}",
        cross.lines().skip(1).collect::<Vec<_>>().join(" "),
        rel(&cross_ref, &reference)
    );
    let mut lines = Vec::new();
    for (method, label, color) in [
        ("rosenbrock", "ROS34PW2", "#1f77b4"),
        ("rodas4", "RODAS4", "#d62728"),
        ("radau5", "Radau IIA 5", "#9467bd"),
    ] {
        let tols: &[f64] = if adaptive && method == "rodas4" {
            &[1e-5, 1e-6] // its order is lost to the structured Jacobian: two points show it
        } else {
            &[1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]
        };
        let name = format!(
            "{label} (rtol = atol = {:e} … {:e})",
            tols[0],
            tols[tols.len() - 1]
        );
        let mut line = Line {
            name,
            color,
            points: Vec::new(),
        };
        for &tol in tols {
            let (x, w, n) = states(&scen(&format!(
                "[integrator]\nmethod = \"{method}\"\nrtol = {tol:e}\natol = {tol:e}\n"
            )));
            println!(
                "{method} tol {tol:e}: {n} steps, {w:.3} s, max rel diff {}",
                rel(&x, &reference)
            );
            line.points.push((w, worst(&x, &reference)));
        }
        lines.push(line);
    }
    let mut rk4 = Line {
        name: "RK4 (fixed steps that are stable)".into(),
        color: "#2ca02c",
        points: Vec::new(),
    };
    for h in steps {
        let s = scen(&format!("[integrator]\nmethod = \"rk4\"\nstep = {h:e}\n"));
        let run = if adaptive && h == h_min {
            Ok((cross_ref.clone(), wall_cr, n_cr))
        } else {
            sim::simulate(&s).map(|_| states(&s))
        };
        match run {
            Ok((x, w, n)) => {
                println!(
                    "rk4 h = {h:e}: {n} steps, {w:.3} s, max rel diff {}",
                    rel(&x, &reference)
                );
                rk4.points.push((w, worst(&x, &reference)));
            }
            Err(e) => println!("rk4 h = {h:e}: {e}"),
        }
    }
    lines.push(rk4);
    if let Some(path) = svg {
        std::fs::write(&path, diagram(&name, &lines)).expect("write the diagram");
        println!("wrote {path}");
    }
}

/// Integration alone (no recording): the same loop with an observer that does nothing.
#[allow(dead_code)]
pub fn integrate_only(s: &sim::Scenario) -> (f64, u64) {
    struct Nop;
    impl sim::integrate::Observer for Nop {
        fn observe(&mut self, _t: f64, _x: &[f64]) -> Result<(), sim::SimError> {
            Ok(())
        }
    }
    let mut sys = sim::closed_loop::AdaptiveLoop::new(s)
        .unwrap()
        .expect("an adaptive scenario");
    let x0 = sim::closed_loop::adaptive_initial_state(s);
    let mut ws = sim::integrate::Workspace::for_system(&sys);
    let t0 = Instant::now();
    let st = sim::integrate::integrate(
        &mut sys,
        s.integrator(),
        s.work_budget(),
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
