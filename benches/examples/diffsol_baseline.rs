//! A well-kept Rust ODE library as the simulator's baseline: `diffsol`'s BDF and ESDIRK34
//! solvers on the same generated right-hand side and the same structured Jacobian (the
//! dense stiff block and the exact slow diagonal, given as a Jacobian-vector product whose
//! sparsity diffsol finds by colouring), with faer's sparse LU. Every output group (η and
//! v, θ̂, τ) at t = 10, 30, 60, 100 s against the accuracy study's reference (ROS34PW2 at
//! 1e-12), next to the project's Radau IIA 5, at the same tolerances, in one process.
//!
//! Behind a feature, so CI and the test build do not compile diffsol and its own faer and
//! nalgebra versions:
//! `cargo run --release -p auv-benches --features diffsol-baseline --example diffsol_baseline -- paper-adaptive --svg benches/work-precision-diffsol-paper-adaptive.svg`
use std::cell::RefCell;
use std::time::Instant;

use diffsol::{FaerSparseLU, FaerSparseMat, OdeBuilder, OdeSolverMethod};
use plot::{WorkPrecisionLine as Line, work_precision_diagram};
use sim::accuracy::{Groups, group_errors, groups_at};
use sim::integrate::StiffSystem;

type M = FaerSparseMat<f64>;
type LS = FaerSparseLU<f64>;

const TIMES: [f64; 4] = [10.0, 30.0, 60.0, 100.0];

/// The loop of a scenario, behind the integrators' interface.
fn system(s: &sim::Scenario) -> Box<dyn StiffSystem> {
    match sim::closed_loop::AdaptiveLoop::new(s).unwrap() {
        Some(a) => Box::new(a),
        None => Box::new(sim::closed_loop::IdealLoop::new(s).unwrap()),
    }
}

fn initial_state(s: &sim::Scenario) -> Vec<f64> {
    if s.controller() == sim::ControllerKind::Adaptive {
        sim::closed_loop::adaptive_initial_state(s)
    } else {
        let mut x = s.eta0().to_vec();
        x.extend_from_slice(&s.nu0());
        x
    }
}

/// The structured Jacobian at the last `(t, x)` it was asked for (diffsol asks for one
/// product per colour at the same point).
struct Jacobian {
    /// The `(t, x)` it was evaluated at (`t` NaN: never).
    at_t: f64,
    at_x: Vec<f64>,
    stiff: Vec<f64>,
    diag: Vec<f64>,
}

fn groups_of(s: &sim::Scenario, states: &[Vec<f64>]) -> Groups {
    let mut force = sim::closed_loop::CommandedForce::new(s);
    let mut traj =
        sim::closed_loop::TrajectorySource::from_spec(s.trajectory(), s.source()).unwrap();
    let adaptive = s.controller() == sim::ControllerKind::Adaptive;
    let l = s.model().layout().adaptive;
    let mut g: Groups = Default::default();
    for (x, &t) in states.iter().zip(&TIMES) {
        g[0].push(x[..12].to_vec());
        g[1].push(if adaptive {
            x[l.theta_hat..l.theta_hat + l.n_theta].to_vec()
        } else {
            Vec::new()
        });
        let tau = force.at(t, x, &traj.sample(t)).unwrap();
        g[2].push(tau.to_vec());
    }
    g
}

/// The project's own run (recorded outputs every 1 s), at the four times.
fn project(s: &sim::Scenario) -> (Groups, f64, u64) {
    let t0 = Instant::now();
    let r = sim::simulate(s).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    (groups_at(&r, &TIMES), wall, r.summary.stats.steps_accepted)
}

/// One diffsol run: `(groups, wall, steps)`, or why it failed.
fn diffsol_run(s: &sim::Scenario, method: &str, tol: f64) -> Result<(Groups, f64, usize), String> {
    let sys = RefCell::new(system(s));
    let (n, ns) = sys.borrow().dims();
    let x0 = initial_state(s);
    let jac = RefCell::new(Jacobian {
        at_t: f64::NAN,
        at_x: vec![0.0; n],
        stiff: vec![0.0; ns * ns],
        diag: vec![0.0; n],
    });
    let failure = RefCell::new(None::<String>);
    let rhs = |x: &[f64], _p: &[f64], t: f64, y: &mut [f64]| {
        if let Err(e) = sys.borrow_mut().rhs(t, x, y) {
            failure.borrow_mut().get_or_insert(e.to_string());
            y.fill(f64::NAN);
        }
    };
    let jvp = |x: &[f64], _p: &[f64], t: f64, v: &[f64], y: &mut [f64]| {
        let mut j = jac.borrow_mut();
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        if !same(j.at_t, t) || !j.at_x.iter().zip(x).all(|(a, b)| same(*a, *b)) {
            let Jacobian { stiff, diag, .. } = &mut *j;
            if let Err(e) = sys.borrow_mut().jacobian(t, x, stiff, diag) {
                failure.borrow_mut().get_or_insert(e.to_string());
            }
            j.at_t = t;
            j.at_x.copy_from_slice(x);
        }
        // structural: only the stiff block's columns enter its rows, only the diagonal
        // elsewhere, so diffsol's colouring sees the true sparsity
        for i in 0..ns {
            y[i] = (0..ns).map(|k| j.stiff[i * ns + k] * v[k]).sum();
        }
        for i in ns..n {
            y[i] = j.diag[i] * v[i];
        }
    };
    // timed like `sim::simulate`: setting up (here the colouring) included
    let t0 = Instant::now();
    let problem = OdeBuilder::<M>::new()
        .rtol(tol)
        .atol([tol])
        .use_coloring(true)
        .rhs_implicit(rhs, jvp)
        .init(move |_p, _t, y| y.copy_from_slice(&x0), n)
        .build()
        .map_err(|e| e.to_string())?;
    let (ys, steps) = match method {
        "bdf" => {
            let mut solver = problem.bdf::<LS>().map_err(|e| e.to_string())?;
            let (ys, _) = solver.solve_dense(&TIMES).map_err(|e| e.to_string())?;
            (ys, solver.get_statistics().number_of_steps)
        }
        _ => {
            let mut solver = problem.esdirk34::<LS>().map_err(|e| e.to_string())?;
            let (ys, _) = solver.solve_dense(&TIMES).map_err(|e| e.to_string())?;
            (ys, solver.get_statistics().number_of_steps)
        }
    };
    let wall = t0.elapsed().as_secs_f64();
    if let Some(e) = failure.borrow_mut().take() {
        return Err(e);
    }
    let states: Vec<Vec<f64>> = (0..TIMES.len())
        .map(|c| (0..n).map(|i| ys[(i, c)]).collect())
        .collect();
    Ok((groups_of(s, &states), wall, steps))
}

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "paper-adaptive".into());
    let svg = match (args.next().as_deref(), args.next()) {
        (Some("--svg"), Some(path)) => Some(path),
        _ => None,
    };
    let scen = |extra: &str| {
        sim::Scenario::from_str(
            &format!("base = \"{name}\"\noutput_interval = 1.0\n{extra}"),
            "study",
        )
        .unwrap()
    };
    let plain = scen("");
    let (reference, _, _) = project(&scen(
        "[integrator]\nmethod = \"rosenbrock\"\nrtol = 1e-12\natol = 1e-12\n",
    ));
    let show = |label: &str, tol: f64, g: &Groups, wall: f64, steps: usize| -> f64 {
        let e = group_errors(g, &reference);
        println!(
            "| {label} | {tol:e} | {steps} | {wall:.3} s | {:.1e} | {} | {:.1e} |",
            e[0],
            if g[1].iter().all(|r| r.is_empty()) {
                "—".into()
            } else {
                format!("{:.1e}", e[1])
            },
            e[2]
        );
        e.into_iter().fold(0.0, f64::max)
    };
    println!("{name}, outputs at t = 10, 30, 60, 100 s against ROS34PW2 at 1e-12\n");
    println!(
        "| method | rtol = atol | steps | wall | η, v | θ̂ | τ |\n|---|---|---|---|---|---|---|"
    );
    let tols = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10];
    let range = format!("rtol = atol = {:e} … {:e}", tols[0], tols[tols.len() - 1]);
    let mut lines = vec![
        Line {
            name: format!("Radau IIA 5, this project ({range})"),
            color: "#9467bd",
            points: vec![],
        },
        Line {
            name: format!("diffsol BDF ({range})"),
            color: "#ff7f0e",
            points: vec![],
        },
        Line {
            name: format!("diffsol ESDIRK34 ({range})"),
            color: "#8c564b",
            points: vec![],
        },
    ];
    for tol in tols {
        let (g, w, n) = project(&scen(&format!(
            "[integrator]\nmethod = \"radau5\"\nrtol = {tol:e}\natol = {tol:e}\n"
        )));
        let e = show("Radau IIA 5 (this project)", tol, &g, w, n as usize);
        lines[0].points.push((w, e));
        for (k, (method, label)) in [("bdf", "diffsol BDF"), ("esdirk34", "diffsol ESDIRK34")]
            .into_iter()
            .enumerate()
        {
            match diffsol_run(&plain, method, tol) {
                Ok((g, w, n)) => {
                    let e = show(label, tol, &g, w, n);
                    lines[1 + k].points.push((w, e));
                }
                Err(e) => println!("| {label} | {tol:e} | — | — | failed: {e} | | |"),
            }
        }
    }
    if let Some(path) = svg {
        std::fs::write(&path, work_precision_diagram(&name, &lines)).expect("write the diagram");
        println!("\nwrote {path}");
    }
}
