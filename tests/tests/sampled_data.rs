//! The sampled-data tube (issue 26): the ideal controller computed at `t_k = k·h` and held
//! (what `auv export` runs). Its bound tends to the continuous tube's as `h → 0` and grows
//! with `h`; the exported controller run at a proved period stays inside it (and outside the
//! continuous-time tube, so a hold bound of zero would be caught); at the period where the
//! exported paper controller diverges in simulation, nothing is proved, with the reason.

mod common;

use sim::Scenario;
use sim::sampled::SampledStatus;
use verify::certify::{ParameterBox, RobustTube, robust_tube, sampled_data, sampled_data_tube};

/// BlueROV2 surging at 0.3 m/s while heaving sinusoidally (a time-varying force in the
/// body frame, so the hold has something to miss), started on the path, 30 s.
fn rov_on_trajectory() -> Scenario {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/certify/bluerov2-surge-heave.toml"
    );
    Scenario::load(file).unwrap()
}

/// The scenario's own plant only.
fn point_box(s: &Scenario) -> ParameterBox {
    ParameterBox::relative(s, &[], 0.0).unwrap()
}

fn bound(t: &RobustTube) -> f64 {
    assert_eq!(t.status, "proved", "{}", t.status);
    t.position_error_bound.unwrap()
}

#[test]
fn the_bound_tends_to_the_continuous_one_and_grows_with_the_period() {
    let s = rov_on_trajectory();
    let pbox = point_box(&s);
    let continuous = bound(&robust_tube(&s, &pbox, None).unwrap());
    let periods = [0.0005, 0.001, 0.002];
    let bounds: Vec<f64> = periods
        .iter()
        .map(|&h| bound(&sampled_data_tube(&s, &pbox, h).unwrap()))
        .collect();
    println!("continuous {continuous:.3e} m; sampled {periods:?} s: {bounds:?} m");
    for w in bounds.windows(2) {
        assert!(
            w[0] < w[1],
            "the bound must grow with the period: {bounds:?}"
        );
    }
    // first order in h: halving the period at least nearly halves what the hold adds
    for w in bounds.windows(2) {
        assert!(
            w[0] - continuous < 0.6 * (w[1] - continuous),
            "{bounds:?} against {continuous}"
        );
    }
    assert!(continuous <= bounds[0]);
}

#[test]
fn the_exported_controller_at_a_proved_period_stays_in_the_tube() {
    let s = rov_on_trajectory();
    let pbox = point_box(&s);
    let h = 0.002;
    let tube = sampled_data_tube(&s, &pbox, h).unwrap();
    let proved = bound(&tube);
    let run = common::exported_run(&s, false, h);
    assert_eq!(run.status, SampledStatus::Completed);
    let e = run.max_abs_error_in_window.unwrap();
    let observed = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    let continuous = bound(&robust_tube(&s, &pbox, None).unwrap());
    println!(
        "h = {h} s: proved {proved:.3e} m, exported run {observed:.3e} m (ratio {:.1}); continuous tube {continuous:.3e} m",
        proved / observed
    );
    assert!(observed <= proved, "{observed} > {proved}");
    // the hold's error is what the tube must add: without it the run leaves the bound
    assert!(observed > continuous, "{observed} ≤ {continuous}");
    assert!(
        tube.assumptions
            .iter()
            .any(|a| a.contains("zero-order hold"))
    );
    assert!(tube.disturbance.hold_force.is_some());
}

#[test]
fn the_tube_is_the_same_bytes_on_one_thread_and_on_three() {
    // helpers compute the steps' terms ahead of the pass on a pool of more than one
    // thread: who computed a step must not change a bit of the proof
    let s = rov_on_trajectory();
    let pbox = point_box(&s);
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut t = pool.install(|| sampled_data_tube(&s, &pbox, 0.002).unwrap());
        t.wall_seconds = 0.0;
        serde_json::to_string(&t).unwrap()
    };
    let one = on(1);
    assert!(one.contains("\"proved\""), "{one}");
    assert_eq!(one, on(3));
}

#[test]
fn the_paper_gains_at_100_hz_diverge_and_get_no_proof() {
    let s = Scenario::from_str(
        "base = \"paper-ideal\"\nduration = 60.0\n[metrics]\nsettle_time = 30.0\n",
        "short.toml",
    )
    .unwrap();
    let run = common::exported_run(&s, false, 0.01);
    assert!(
        matches!(run.status, SampledStatus::Diverged { .. }),
        "{:?}",
        run.status
    );
    let d = sampled_data(&s, &point_box(&s), 0.01, false).unwrap();
    assert!(
        d.tube.status.contains("too slow for the loop"),
        "{}",
        d.tube.status
    );
    assert_eq!(d.largest_proved_period, None);
    assert!(d.tube.position_error_bound.is_none());
}

#[test]
fn the_period_search_brackets_the_largest_proved_period() {
    let s = rov_on_trajectory();
    let d = sampled_data(&s, &point_box(&s), 0.01, true).unwrap();
    let good = d.largest_proved_period.expect("a proved period");
    let bad = d.smallest_unproved_period.expect("an unproved period");
    println!(
        "largest proved {good} s, smallest unproved {bad} s, {} periods in {:.1} s",
        d.periods.len(),
        d.wall_seconds
    );
    assert!(good < bad && bad <= 0.01);
    for p in &d.periods {
        assert_eq!(p.proved, p.period <= good, "{:?}", d.periods);
    }
    assert!(d.one_line().contains("largest proved period"));
}

#[test]
fn a_bad_period_is_refused() {
    let s = rov_on_trajectory();
    for h in [0.0, -1.0, f64::NAN] {
        assert!(sampled_data_tube(&s, &point_box(&s), h).is_err());
    }
}

/// Sensor noise and thrust allocation in the sampled-data tube: the sampled command is
/// computed from a noisy sample inside the window `[t − h, t]` and goes through the
/// thrusters, so both forces are bounded over the window's states and enter the hold's
/// error dynamics. The tube at 0.5 ms carries them (nothing left out), lies above the
/// continuous noise tube, and every command stays within the thrusters' limits.
#[test]
fn the_sampled_tube_carries_the_noise_and_the_allocation() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/certify/bluerov2-surge-heave.toml"
    );
    let text = std::fs::read_to_string(file).unwrap()
        + "\n[sensor_noise]\nrate = 50.0\neta_std = [0.001, 0.001, 0.001, 0.0001, 0.0001, 0.0001]\nnu_std = [0.001, 0.001, 0.001, 0.0001, 0.0001, 0.0001]\n";
    let s = Scenario::from_str(&text, "noisy-surge-heave.toml").unwrap();
    let pbox = point_box(&s);
    let continuous = robust_tube(&s, &pbox, None).unwrap();
    let sampled = sampled_data_tube(&s, &pbox, 0.0005).unwrap();
    let (c, h) = (bound(&continuous), bound(&sampled));
    let d = &sampled.disturbance;
    assert!(d.not_included.is_empty(), "{:?}", d.not_included);
    assert!(d.noise_force.is_some() && d.hold_force.is_some());
    assert_eq!(d.commands_within_limits, Some(true));
    assert!(h >= c, "sampled {h} < continuous {c}");
    println!("noise and thrusters: continuous tube {c:.4e} m, sampled at 0.5 ms {h:.4e} m");
}
