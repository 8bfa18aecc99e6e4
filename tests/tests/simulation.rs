//! Simulator acceptance tests: integrators agree, the pipeline identity holds, the
//! step loop does not allocate, divergence and bad scenarios stop with clear errors.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use sim::integrate::{Observer, Workspace, integrate};
use sim::{Scenario, SimError, simulate};

/// Counts allocations made by the current thread (tests run in parallel threads).
struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn shortened(name: &str, duration: f64, integrator: &str) -> Scenario {
    Scenario::from_str(
        &format!("base = \"{name}\"\nduration = {duration}\n{integrator}"),
        "test.toml",
    )
    .unwrap()
}

fn final_state(s: &Scenario) -> Vec<f64> {
    let r = simulate(s).unwrap();
    let n = r.n_cols();
    r.rows[r.rows.len() - n..].to_vec()
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / (1.0 + x.abs().max(y.abs())))
        .fold(0.0, f64::max)
}

#[test]
fn the_default_integrator_agrees_with_rk4_and_with_a_tight_run() {
    for name in ["paper-ideal", "paper-adaptive"] {
        let d = 3.0;
        let ros = final_state(&shortened(name, d, ""));
        let tight = final_state(&shortened(
            name,
            d,
            "[integrator]\nrtol = 1e-12\natol = 1e-12\n",
        ));
        let rk4 = final_state(&shortened(
            name,
            d,
            "[integrator]\nmethod = \"rk4\"\nstep = 2e-5\n",
        ));
        // columns 1..13 are η and v
        assert!(
            rel_diff(&ros[1..13], &tight[1..13]) < 1e-6,
            "{name}: default vs tight {}",
            rel_diff(&ros[1..13], &tight[1..13])
        );
        assert!(
            rel_diff(&ros[1..13], &rk4[1..13]) < 1e-6,
            "{name}: default vs rk4 {}",
            rel_diff(&ros[1..13], &rk4[1..13])
        );
    }
}

#[test]
fn ideal_scenario_tracks_after_sixty_seconds() {
    let r = simulate(&Scenario::load("paper-ideal").unwrap()).unwrap();
    let e = r.summary.tracking.max_abs_error_in_window;
    assert!(e[..3].iter().all(|x| *x < 1e-2), "{e:?}");
    assert!(e[3..].iter().all(|x| *x < 1e-3), "{e:?}");
}

#[test]
fn pipeline_identity_holds_along_an_adaptive_run() {
    let r = simulate(&shortened("paper-adaptive", 20.0, "")).unwrap();
    let a = r.summary.adaptive.unwrap();
    assert!(
        a.max_filter_identity_residual < 1e-6 * (1.0 + a.max_abs_tau_f),
        "{} vs {}",
        a.max_filter_identity_residual,
        a.max_abs_tau_f
    );
    // the buoyancy and vertical-current columns coincide: Z is singular
    assert!(
        a.final_z_eigenvalues[0].abs() < 1e-10,
        "{:?}",
        a.final_z_eigenvalues
    );
    let weak: Vec<&str> = a.least_excited[0]
        .combination
        .iter()
        .map(|c| c.0.as_str())
        .collect();
    assert!(
        weak.contains(&"neg_wb") && weak.contains(&"tc3"),
        "{weak:?}"
    );
}

struct Nop;
impl Observer for Nop {
    fn observe(&mut self, _t: f64, _x: &[f64]) -> Result<(), SimError> {
        Ok(())
    }
}

/// Allocations made while `integrate` runs `sys` over 1 s from `x0` (one right-hand side
/// first: the interpreter's and the tables' one-time set-up is not the loop).
fn allocations_in(
    sys: &mut impl sim::integrate::StiffSystem,
    method: sim::Method,
    x0: &[f64],
) -> (sim::Stats, usize) {
    let mut ws = Workspace::for_system(sys);
    let mut dx = vec![0.0; x0.len()];
    sys.rhs(0.0, x0, &mut dx).unwrap();
    let before = ALLOCS.with(Cell::get);
    let budget = sim::WorkBudget::UNLIMITED;
    let st = integrate(sys, method, budget, 0.0, 1.0, x0, 0.01, &mut Nop, &mut ws).unwrap();
    (st, ALLOCS.with(Cell::get) - before)
}

#[test]
fn the_step_loop_does_not_allocate() {
    // the default (Radau IIA) and ROS34PW2 on the adaptive loop
    for integ in ["", "[integrator]\nmethod = \"rosenbrock\"\n"] {
        let s = shortened("paper-adaptive", 1.0, integ);
        let mut sys = sim::closed_loop::AdaptiveLoop::new(&s).unwrap().unwrap();
        let x0 = sim::closed_loop::adaptive_initial_state(&s);
        let (st, allocs) = allocations_in(&mut sys, s.integrator(), &x0);
        assert!(st.steps_accepted > 100);
        assert_eq!(
            allocs, 0,
            "{integ:?}: allocations in {} steps",
            st.steps_accepted
        );
    }
}

#[test]
fn divergence_stops_with_the_time_and_writes_nothing() {
    let s = shortened(
        "paper-ideal",
        5.0,
        "[integrator]\nmethod = \"rk4\"\nstep = 0.01\n",
    );
    // a folder holding the outputs of an earlier run: a failed run must not touch them
    let dir = tempfile::tempdir().unwrap();
    let earlier = shortened("paper-ideal", 0.5, "");
    sim::simulate_into(&earlier, dir.path()).unwrap();
    let before = folder_bytes(dir.path());
    assert_eq!(before.len(), 3, "{before:?}");
    let err = sim::simulate_into(&s, dir.path()).unwrap_err();
    match &err {
        SimError::NonFinite { time, .. } | SimError::Kernel { time, .. } => {
            assert!(*time > 0.0 && *time < 5.0)
        }
        other => panic!("expected divergence, got {other:?}"),
    }
    assert!(err.to_string().contains("t = "), "{err}");
    assert_eq!(
        folder_bytes(dir.path()),
        before,
        "the failed run changed the folder"
    );
    // and into an empty folder it writes nothing at all
    let empty = tempfile::tempdir().unwrap();
    sim::simulate_into(&s, empty.path()).unwrap_err();
    assert_eq!(folder_bytes(empty.path()), vec![]);
}

/// The regular files of a folder with their bytes, and the names of its folders.
fn folder_bytes(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let name = e.file_name().to_string_lossy().to_string();
            let bytes = if e.path().is_dir() {
                b"(folder)".to_vec()
            } else {
                std::fs::read(e.path()).unwrap()
            };
            (name, bytes)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn pitching_into_the_singularity_is_refused_with_the_time() {
    let s = Scenario::from_str(
        "base = \"paper-ideal\"\nduration = 30.0\n[trajectory]\nname = \"pitch_up\"\neta_d = [0, 0, 0, 0, \"0.1*t\", 0]\n",
        "pitch.toml",
    )
    .unwrap();
    let err = simulate(&s).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("singularity"), "{msg}");
    assert!(
        matches!(err, SimError::Kernel { time, .. } if time > 10.0 && time < 20.0),
        "{msg}"
    );
}

#[test]
fn wrong_vectors_and_gains_name_the_field() {
    for (text, field) in [
        (
            "base = \"paper-adaptive\"\n[adaptive]\ngamma = [1, 2, 3]\n",
            "adaptive.gamma",
        ),
        (
            "base = \"paper-adaptive\"\n[adaptive]\nk_theta = 0\n",
            "adaptive.k_theta",
        ),
        (
            "base = \"paper-ideal\"\n[initial]\neta = [0, 0, 0, 0, -1.57, 0]\n",
            "initial.eta",
        ),
        (
            "base = \"paper-ideal\"\n[integrator]\nmethod = \"euler\"\n",
            "integrator.method",
        ),
    ] {
        match Scenario::from_str(text, "bad.toml") {
            Err(SimError::Scenario { field: f, file, .. }) => {
                assert_eq!(f, field);
                assert_eq!(file, "bad.toml");
            }
            other => panic!("{text}: {other:?}"),
        }
    }
}

#[test]
fn outputs_are_deterministic_and_atomic() {
    let s = shortened("paper-ideal", 2.0, "");
    let dir = tempfile::tempdir().unwrap();
    let a = simulate(&s).unwrap();
    a.write(dir.path()).unwrap();
    let first = folder_bytes(dir.path());
    // streaming the rows gives the same bytes as writing them from memory
    let streamed = tempfile::tempdir().unwrap();
    sim::simulate_into(&s, streamed.path()).unwrap();
    let same = |x: &[(String, Vec<u8>)], y: &[(String, Vec<u8>)]| {
        x.iter()
            .zip(y)
            .filter(|(p, _)| p.0 != "summary.json")
            .all(|(p, q)| p == q)
            && x.len() == y.len()
    };
    assert!(same(&first, &folder_bytes(streamed.path())));
    let b = simulate(&s).unwrap();
    b.write(dir.path()).unwrap();
    assert!(same(&first, &folder_bytes(dir.path())));
    // a write that fails at its first rename (a folder is in the way of timeseries.csv)
    // leaves the other files of the earlier run whole and no temporary file behind
    let blocked = tempfile::tempdir().unwrap();
    a.write(blocked.path()).unwrap();
    std::fs::remove_file(blocked.path().join("timeseries.csv")).unwrap();
    std::fs::create_dir(blocked.path().join("timeseries.csv")).unwrap();
    std::fs::write(blocked.path().join("timeseries.csv/keep"), "x").unwrap();
    let before = folder_bytes(blocked.path());
    let err = b.write(blocked.path()).unwrap_err();
    assert!(err.to_string().contains("timeseries.csv"), "{err}");
    assert_eq!(folder_bytes(blocked.path()), before);
    let mut rdr = csv::Reader::from_path(dir.path().join("timeseries.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header[..7], ["t", "x", "y", "z", "phi", "theta", "psi"]);
    assert_eq!(header.len(), 25);
    assert_eq!(rdr.records().count(), 201);
}

#[test]
fn a_run_longer_than_the_row_limit_is_refused_naming_the_field() {
    let text = "base = \"paper-ideal\"\nduration = 1000.0\noutput_interval = 0.001\n";
    match Scenario::from_str(text, "long.toml") {
        Err(SimError::Scenario { field, message, .. }) => {
            assert_eq!(field, "output_interval");
            assert!(message.contains("max_output_rows = 1000000"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let raised = format!("{text}max_output_rows = 2000000\n");
    assert!(Scenario::from_str(&raised, "long.toml").is_ok());
}

#[test]
fn the_bluerov2_runs_compiled_and_interpreted_with_the_same_result() {
    // compiled
    let s = Scenario::from_str(
        "base = \"bluerov2-ideal\"\nduration = 40.0\n[metrics]\nsettle_time = 30.0\n",
        "rov.toml",
    )
    .unwrap();
    assert!(s.model().compiled());
    assert_eq!(s.model().name(), "bluerov2");
    assert_eq!(s.model().n_theta(), 21);
    let a = simulate(&s).unwrap();
    let err = &a.summary.tracking.max_abs_error_in_window;
    assert!(err[..3].iter().all(|e| *e < 1e-5), "{err:?}");
    // the same file under another name is interpreted (its bytes differ by a comment)
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("myrov.toml");
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/bluerov2.toml"),
    )
    .unwrap();
    std::fs::write(&copy, text + "# a copy\n").unwrap();
    let scenario = dir.path().join("rov.toml");
    std::fs::write(
        &scenario,
        "base = \"bluerov2-ideal\"\nduration = 40.0\n[metrics]\nsettle_time = 30.0\n",
    )
    .unwrap();
    let si = Scenario::load_with_model(scenario.to_str().unwrap(), copy.to_str()).unwrap();
    assert!(!si.model().compiled());
    assert_ne!(si.model().sha256(), s.model().sha256());
    let b = simulate(&si).unwrap();
    let (ea, eb) = (a.summary.tracking.final_eta, b.summary.tracking.final_eta);
    for i in 0..6 {
        assert!(
            (ea[i] - eb[i]).abs() < 1e-7,
            "η[{i}]: {} vs {}",
            ea[i],
            eb[i]
        );
    }
    // an unknown model names the field and the compiled ones
    let e = Scenario::load_with_model("bluerov2-ideal", Some("no-such-model")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("field `model`") && msg.contains("remus"),
        "{msg}"
    );
    // certificates: the compiled BlueROV2 gets λ1 = min(K_p, …) = 0.5 proved on its region,
    // and the interpreted copy the same rate (its structural facts derived at run time)
    let c = verify::certify::certify(&s, Some(&a)).unwrap();
    assert!(
        c.certified_rate > 0.4999 && c.certified_rate <= 0.5,
        "{}",
        c.certified_rate
    );
    assert_eq!(c.provenance.model, "bluerov2");
    let ci = verify::certify::certify(&si, Some(&b)).unwrap();
    assert!((ci.certified_rate - c.certified_rate).abs() <= 1e-9 * c.certified_rate);
    assert_ne!(ci.provenance.model_sha256, c.provenance.model_sha256);
}

#[test]
fn thrusters_saturate_in_the_loop_and_the_summary_says_how_much() {
    let text = "base = \"bluerov2-ideal\"\nduration = 20.0\n[initial]\neta = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n[gains]\nkp = 2.0\nkd = 200.0\n[metrics]\nsettle_time = 15.0\n";
    let s = Scenario::from_str(text, "hard.toml").unwrap();
    let run = simulate(&s).unwrap();
    let act = run
        .summary
        .actuators
        .as_ref()
        .expect("the BlueROV2 has thrusters");
    assert!(act.in_loop && act.count == 8);
    assert!(act.saturated_fraction.iter().any(|f| *f > 0.0), "{act:?}");
    assert!(
        act.max_position_error_while_saturated
            .is_some_and(|e| e > 1.0)
    );
    // commands stay within −40 … 50 N, and the u columns are recorded
    for i in 1..=8 {
        let u = run.column(&format!("u{i}")).unwrap();
        assert!(u.iter().all(|x| (-40.0..=50.0).contains(x)), "u{i}");
    }
    assert!(
        act.peak_abs_command
            .iter()
            .any(|p| (*p - 50.0).abs() < 1e-9 || (*p - 40.0).abs() < 1e-9)
    );
    // the same vehicle without thrust limits (τ applied directly) moves differently
    let dir = tempfile::tempdir().unwrap();
    let model = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/bluerov2.toml"),
    )
    .unwrap();
    let free = dir.path().join("free.toml");
    std::fs::write(&free, &model[..model.find("[actuators]").unwrap()]).unwrap();
    let f = dir.path().join("scenario.toml");
    std::fs::write(&f, text).unwrap();
    let sf = Scenario::load_with_model(f.to_str().unwrap(), free.to_str()).unwrap();
    assert!(sf.model().layout().actuators.is_none());
    let free_run = simulate(&sf).unwrap();
    assert!(free_run.summary.actuators.is_none());
    let x_sat = run.column("x").unwrap();
    let x_free = free_run.column("x").unwrap();
    let k = x_sat.len() / 10; // t = 2 s
    assert!(
        (x_sat[k] - x_free[k]).abs() > 0.1,
        "{} vs {}",
        x_sat[k],
        x_free[k]
    );
}

#[test]
fn the_adaptive_loop_runs_through_the_thrusters_and_keeps_its_filter_identity() {
    let s = Scenario::from_str(
        "base = \"bluerov2-adaptive\"\nduration = 10.0\n[initial]\neta = [6.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n[gains]\nkp = 2.0\nkd = 200.0\n[metrics]\nsettle_time = 5.0\n",
        "hard-adaptive.toml",
    )
    .unwrap();
    let run = simulate(&s).unwrap();
    let act = run.summary.actuators.as_ref().unwrap();
    assert!(act.in_loop);
    assert!(act.saturated_fraction.iter().any(|f| *f > 0.0), "{act:?}");
    for i in 1..=8 {
        let u = run.column(&format!("u{i}")).unwrap();
        assert!(u.iter().all(|x| (-40.0..=50.0).contains(x)), "u{i}");
    }
    // the torque filter takes the applied force, so Φ_f Θ = τ_f still holds
    let a = run.summary.adaptive.as_ref().unwrap();
    assert!(
        a.max_filter_identity_residual <= 1e-6 * a.max_abs_tau_f.max(1.0),
        "{} against {}",
        a.max_filter_identity_residual,
        a.max_abs_tau_f
    );
}

#[test]
fn thrusters_with_time_constants_lag_their_commands() {
    let model = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/bluerov2.toml"),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let lagged = dir.path().join("lagged.toml");
    std::fs::write(
        &lagged,
        format!("{model}time_constant = [0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]\n"),
    )
    .unwrap();
    let scenario = dir.path().join("s.toml");
    std::fs::write(
        &scenario,
        "base = \"bluerov2-ideal\"\nduration = 30.0\n[initial]\neta = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n[metrics]\nsettle_time = 25.0\n",
    )
    .unwrap();
    let s = Scenario::load_with_model(scenario.to_str().unwrap(), lagged.to_str()).unwrap();
    let run = simulate(&s).unwrap();
    let u1 = run.column("u1").unwrap();
    assert_eq!(u1[0], 0.0, "the thrusters start at rest");
    // the instantaneous thrusters jump to the command at once
    let s0 = Scenario::load(scenario.to_str().unwrap()).unwrap();
    let run0 = simulate(&s0).unwrap();
    let u1_0 = run0.column("u1").unwrap();
    assert!(u1_0[0].abs() > 0.1, "{}", u1_0[0]);
    // after 0.1 s the lag has covered about 1 − e^(−0.5) of the way, not all of it
    assert!(
        u1[10].abs() < 0.6 * u1_0[10].abs(),
        "{} vs {}",
        u1[10],
        u1_0[10]
    );
    // and it still tracks
    let err = &run.summary.tracking.max_abs_error_in_window;
    assert!(err[..3].iter().all(|e| *e < 1e-3), "{err:?}");
    // time constants for some actuators only are refused, naming the field
    let mixed = dir.path().join("mixed.toml");
    std::fs::write(
        &mixed,
        format!("{model}time_constant = [0.2, 0, 0, 0, 0, 0, 0, 0]\n"),
    )
    .unwrap();
    let e = Scenario::load_with_model(scenario.to_str().unwrap(), mixed.to_str())
        .and_then(|s| simulate(&s).map(|_| ()))
        .unwrap_err();
    assert!(e.to_string().contains("actuators.time_constant"), "{e}");
}

/// Every recorded output of a run: η, v, τ and θ̂ columns, row by row.
fn recorded_outputs(s: &Scenario) -> Vec<(String, Vec<f64>)> {
    let r = simulate(s).unwrap();
    r.columns
        .iter()
        .filter(|c| {
            [
                "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
            ]
            .contains(&c.as_str())
                || c.starts_with("tau")
                || c.starts_with("hat_")
        })
        .map(|c| (c.clone(), r.column(c).unwrap()))
        .collect()
}

#[test]
fn every_output_is_within_1e_6_of_an_independent_reference() {
    // the reference is another method: RK4 at a step 70× inside its stability limit
    for (name, methods) in [
        (
            "paper-ideal",
            vec!["", "[integrator]\nmethod = \"rodas4\"\n"],
        ),
        ("paper-adaptive", vec![""]),
    ] {
        let with = |integ: &str| shortened(name, 5.0, &format!("output_interval = 0.5\n{integ}"));
        let reference = recorded_outputs(&with("[integrator]\nmethod = \"rk4\"\nstep = 2e-5\n"));
        for m in methods {
            let got = recorded_outputs(&with(m));
            let mut worst = (0.0f64, String::new());
            for ((c, a), (_, b)) in got.iter().zip(&reference) {
                let e = rel_diff(a, b);
                if e > worst.0 {
                    worst = (e, c.clone());
                }
            }
            assert!(
                worst.0 <= 1e-6,
                "{name} {m:?}: worst output {} off by {:.2e}",
                worst.1,
                worst.0
            );
            assert!(got.iter().any(|(c, _)| c == "tau1"));
        }
    }
}

#[test]
fn rodas4_keeps_the_step_loop_allocation_free() {
    let s = shortened("paper-ideal", 1.0, "[integrator]\nmethod = \"rodas4\"\n");
    let mut sys = sim::closed_loop::IdealLoop::new(&s).unwrap();
    let mut x0 = vec![0.0; 12];
    x0[..6].copy_from_slice(&s.eta0());
    let (st, allocs) = allocations_in(&mut sys, s.integrator(), &x0);
    assert!(
        st.steps_accepted > 10 && st.jacobian_evaluations == st.steps_accepted + st.steps_rejected
    );
    assert_eq!(allocs, 0, "allocations in {} steps", st.steps_accepted);
}
