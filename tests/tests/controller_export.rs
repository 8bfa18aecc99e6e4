//! The exported controller files (`auv export` of a controller file: `src/kernels.rs` and
//! `src/controller.rs`, compiled in-tree by `generated/build.rs`): the exported kernels
//! equal the interpreter's laws, and the sampled `Controller` — 50 Hz, zero-order hold,
//! forward Euler for its states — flies the REMUS 100's lawnmower survey in the current
//! as the continuous loop does.

use generated::remus100_actuated::export::{remus100_alos, remus100_autopilot, remus100_ismc};
use sim::actuated::closed_loop::{ActuatedScenario, cross_track, simulate};
use sim::actuated::{ActuatedPlant, ActuatedState, Controller};

fn point(k: usize, i: usize, scale: f64) -> f64 {
    scale * (((k * 31 + i * 17) % 97) as f64 / 97.0 - 0.5)
}

macro_rules! exported_laws_agree {
    ($module:ident, $name:literal) => {{
        let plant = ActuatedPlant::load("remus100").unwrap();
        let interpreted = Controller::load($name, &plant).unwrap().interpreted();
        let (r, s) = (
            interpreted.reference_names().len(),
            interpreted.state_names().len(),
        );
        assert_eq!((r, s), ($module::REFERENCES.len(), $module::STATES.len()));
        let mut worst = 0.0f64;
        for k in 0..500 {
            let x: [f64; 12] = std::array::from_fn(|i| point(k, i, 3.0));
            let refs: Vec<f64> = (0..r).map(|i| point(k, 12 + i, 40.0)).collect();
            let own: Vec<f64> = (0..s).map(|i| point(k, 40 + i, 1.0)).collect();
            let exported = $module::kernels::laws(
                &x,
                &refs.clone().try_into().unwrap(),
                &own.clone().try_into().unwrap(),
            );
            let (commands, rates) = interpreted.laws(&x, &refs, &own);
            for (a, b) in exported.iter().zip(commands.iter().chain(&rates)) {
                worst = worst.max((a - b).abs() / (1.0 + b.abs()));
            }
            let init = $module::kernels::initial(&x, &refs.clone().try_into().unwrap());
            for (a, b) in init.iter().zip(&interpreted.initial_states(&x, &refs)) {
                worst = worst.max((a - b).abs() / (1.0 + b.abs()));
            }
        }
        assert!(worst <= 1e-12, "{}: {worst:e}", $name);
        worst
    }};
}

#[test]
fn exported_kernels_equal_the_interpreter() {
    // the package's own atan/atan2/sqrt differ from std by ulps, not more
    for (name, worst) in [
        (
            "autopilot",
            exported_laws_agree!(remus100_autopilot, "remus100-autopilot"),
        ),
        ("ismc", exported_laws_agree!(remus100_ismc, "remus100-ismc")),
        ("alos", exported_laws_agree!(remus100_alos, "remus100-alos")),
    ] {
        println!("{name}: largest relative difference {worst:.2e}");
    }
}

#[test]
fn the_exported_alos_controller_flies_the_survey_at_50_hz() {
    let s = ActuatedScenario::load("remus100-lawnmower").unwrap();
    let continuous = simulate(&s).unwrap().summary;
    let waypoints: Vec<[f64; 3]> = s.waypoints.iter().map(|w| [w[0], w[1], w[2]]).collect();
    let x0 = s.initial_state();
    let mut state = ActuatedState::from_flat(&x0[..15]);
    let plant_of = |st: &ActuatedState| -> [f64; 12] {
        std::array::from_fn(|i| if i < 6 { st.eta[i] } else { st.nu[i - 6] })
    };
    let refs: [f64; 7] = s.references.clone().try_into().unwrap();
    let mut c = remus100_alos::Controller::new(&plant_of(&state), &refs, &waypoints).unwrap();
    // the scenario's own step, 0.02 s: the controller at 50 Hz
    let h = s.spec.step.unwrap();
    let steps = (s.spec.duration / h).round() as usize;
    let mut worst_settled = vec![0.0f64; waypoints.len() - 1];
    let mut leg_start = 0.0;
    let mut leg = 0;
    for k in 0..steps {
        let t = k as f64 * h;
        let command = c.step(h, &plant_of(&state)).unwrap();
        if c.leg() != leg {
            (leg, leg_start) = (c.leg(), t);
        }
        state = s.plant.step(&state, &command, h);
        if t - leg_start >= 60.0 {
            let (e, _, _) = cross_track(
                &waypoints[leg],
                &waypoints[leg + 1],
                state.eta[0],
                state.eta[1],
            );
            worst_settled[leg] = worst_settled[leg].max(e.abs());
        }
    }
    assert_eq!(c.leg(), waypoints.len() - 2, "every leg flown");
    // the simulator's sampled loop (`auv export`'s check) is this loop, to rounding
    let sampled = sim::actuated::closed_loop::simulate_sampled(&s, h).unwrap();
    let last = sampled.rows.last().unwrap();
    let gap = (0..12)
        .map(|i| (plant_of(&state)[i] - last[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "exported against simulate_sampled after {} s: {gap:.2e}",
        s.spec.duration
    );
    assert!(gap < 1e-6, "{gap}");
    let worst = worst_settled.iter().copied().fold(0.0, f64::max);
    let continuous_worst = continuous
        .path
        .unwrap()
        .max_abs_cross_track_settled
        .unwrap();
    println!(
        "cross-track after each turn: sampled at 50 Hz {worst:.3} m, continuous {continuous_worst:.3} m"
    );
    assert!(worst < 1.0, "sampled: {worst_settled:?}");
    assert!(
        (worst - continuous_worst).abs() < 0.1,
        "sampled {worst}, continuous {continuous_worst}"
    );
    // a bad period, a NaN state or one waypoint are refused and change nothing
    let before = c.clone();
    assert_eq!(
        c.step(0.0, &plant_of(&state)),
        Err(remus100_alos::Error::BadPeriod)
    );
    let mut nan = plant_of(&state);
    nan[3] = f64::NAN;
    assert_eq!(c.step(h, &nan), Err(remus100_alos::Error::NonFinite));
    assert_eq!(c, before);
    let one = [waypoints[0]];
    assert_eq!(
        remus100_alos::Controller::new(&plant_of(&state), &refs, &one).unwrap_err(),
        remus100_alos::Error::BadWaypoints
    );
}
