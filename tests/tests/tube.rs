//! The robust tube of the ideal controller (issue 26): proved for a design-mismatch box,
//! it contains every simulated run whose plant is drawn from the box; a plant outside the
//! box may leave it; a tube computed with half the disturbance bound is exceeded by the
//! same runs (so the test sees a bound that is too small); a box the argument cannot
//! close is "not proved", with the reason; and sensor noise, bounded at kσ, is a force the
//! tube carries: noisy runs stay inside it and exceed the noiseless one.

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Scenario, simulate};
use verify::certify::{ParameterBox, RobustTube, robust_tube, robust_tube_scaled};

/// The paper's spiral and gains, started on the trajectory (η(0) = η_d(0), v(0) ≈ v_r(0)),
/// so the tube is what the mismatch does, not the paper's 3.5 m initial error.
const ON_TRAJECTORY: &str = "base = \"paper-ideal\"\n[initial]\neta = [20.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nnu = [0.0, 1.0, -0.1, 0.0, 0.0, 0.05]\n";

fn on_trajectory() -> Scenario {
    Scenario::from_str(ON_TRAJECTORY, "on-trajectory.toml").unwrap()
}

const VARIED: [&str; 9] = [
    "m11", "m22", "m33", "m44", "m55", "m66", "d11", "d22", "d33",
];

/// A ±`r` box on mass, inertia and the translational damping.
fn mismatch_box(s: &Scenario, r: f64) -> ParameterBox {
    let names: Vec<String> = VARIED.iter().map(|n| n.to_string()).collect();
    ParameterBox::relative(s, &names, r).unwrap()
}

/// `base` run on a plant with the given parameter factors, the controller keeping the
/// base's design values.
fn with_plant(base: &Scenario, factors: &[(String, f64)]) -> Scenario {
    let layout = base.model().layout();
    let design = base.theta_design();
    let mut plant = String::from("[plant]\n");
    let mut designed = String::from("[design]\n");
    for (name, f) in factors {
        let i = layout.theta_names.iter().position(|n| n == name).unwrap();
        plant.push_str(&format!("{name} = {:?}\n", design[i] * f));
        designed.push_str(&format!("{name} = {:?}\n", design[i]));
    }
    let head = if base.name() == "paper-ideal" {
        "base = \"paper-ideal\"\n"
    } else {
        ON_TRAJECTORY
    };
    let text = format!("{head}{plant}{designed}");
    Scenario::from_str(&text, "tube-sample.toml").unwrap()
}

fn proved_bound(t: &RobustTube) -> f64 {
    assert_eq!(t.status, "proved", "{}", t.status);
    t.position_error_bound.unwrap()
}

/// Plants of the ±`r` box: the two corners (every parameter low, every parameter high),
/// the alternating corner, and random plants.
fn plants(r: f64, n_random: usize) -> Vec<Vec<(String, f64)>> {
    let all = |f: &dyn Fn(usize) -> f64| -> Vec<(String, f64)> {
        VARIED
            .iter()
            .enumerate()
            .map(|(i, n)| (n.to_string(), f(i)))
            .collect()
    };
    let mut out = vec![
        all(&|_| 1.0 - r),
        all(&|_| 1.0 + r),
        all(&|i| if i % 2 == 0 { 1.0 - r } else { 1.0 + r }),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(26);
    for _ in 0..n_random {
        let draws: Vec<f64> = (0..VARIED.len())
            .map(|_| rng.gen_range(1.0 - r..1.0 + r))
            .collect();
        out.push(all(&|i| draws[i]));
    }
    out
}

#[test]
fn the_tube_contains_every_run_with_a_plant_from_the_box() {
    let base = on_trajectory();
    let r = 0.05;
    let pbox = mismatch_box(&base, r);
    let tube = robust_tube(&base, &pbox, None).unwrap();
    let bound = proved_bound(&tube);
    assert!(bound.is_finite() && bound < 1.0, "{bound}");
    assert!(tube.covers_this_run, "the nominal plant is in the box");
    let halved = robust_tube_scaled(&base, &pbox, 0.5).unwrap();
    assert!(
        halved.status.starts_with("not a proof"),
        "{}",
        halved.status
    );
    let halved_bound = halved.position_error_bound.unwrap();
    assert!(halved_bound < bound);
    let mut worst = 0.0f64;
    let samples = plants(r, 3);
    for plant in &samples {
        let s = with_plant(&base, plant);
        assert_eq!(
            mismatch_box(&s, r),
            pbox,
            "the sample's design is the base's"
        );
        let run = simulate(&s).unwrap();
        // the tube is checked against the run inside: Err(Inconsistent) if it leaves it
        let observed = tube.observe(&run);
        let mut covering = tube.clone();
        covering.covers_this_run = pbox.contains(&s.theta_true());
        assert!(covering.covers_this_run, "{plant:?}");
        covering.check_run(&s, &observed).unwrap();
        assert!(observed.position_error_max <= bound);
        worst = worst.max(observed.position_error_max);
    }
    println!(
        "±{} % box: |p − p_d| ≤ {bound:.4} m on [{}, {}] s; worst of {} plants {worst:.4} m (proved/observed {:.2}); with w̄ halved {halved_bound:.4} m",
        100.0 * r,
        tube.from_time,
        tube.horizon,
        samples.len(),
        bound / worst
    );
    // a disturbance bound half as large as the proof's no longer contains the runs
    assert!(
        worst > halved_bound,
        "halving w̄ went unnoticed: worst {worst} ≤ {halved_bound}"
    );
}

#[test]
fn a_plant_outside_the_box_is_not_covered_and_leaves_the_tube() {
    let base = on_trajectory();
    let pbox = mismatch_box(&base, 0.05);
    let tube = robust_tube(&base, &pbox, None).unwrap();
    let bound = proved_bound(&tube);
    // every varied parameter 60 % too small: outside the box, so the tube says nothing
    let factors: Vec<(String, f64)> = VARIED.iter().map(|n| (n.to_string(), 0.4)).collect();
    let s = with_plant(&base, &factors);
    let run = simulate(&s).unwrap();
    let own = robust_tube(&s, &pbox, Some(&run)).unwrap();
    assert!(!own.covers_this_run);
    let observed = own.observed.unwrap().position_error_max;
    println!("plant outside the box: {observed:.4} m against the box's bound {bound:.4} m");
    assert!(observed > bound, "{observed} ≤ {bound}");
}

#[test]
fn the_paper_start_is_proved_for_a_small_box_and_not_for_ten_percent() {
    let paper = Scenario::load("paper-ideal").unwrap();
    let run = simulate(&paper).unwrap();
    let small = robust_tube(&paper, &mismatch_box(&paper, 0.01), Some(&run)).unwrap();
    let bound = proved_bound(&small);
    assert!(small.covers_this_run && bound < 0.2, "{bound}");
    // the run of the nominal plant is inside (checked in robust_tube), and reported
    assert!(small.observed.as_ref().unwrap().position_error_max <= bound);
    let large = robust_tube(&paper, &mismatch_box(&paper, 0.1), Some(&run)).unwrap();
    assert!(large.status.starts_with("not proved"), "{}", large.status);
    assert!(large.position_error_bound.is_none() && large.disturbance.force_norm.is_none());
    println!("±1 %: {}; ±10 %: {}", small.one_line(), large.status);
}

#[test]
fn a_bad_box_is_refused_with_its_name() {
    let base = Scenario::load("paper-ideal").unwrap();
    let e = ParameterBox::relative(&base, &["m77".to_string()], 0.1).unwrap_err();
    assert!(e.to_string().contains("m77"), "{e}");
    let e = ParameterBox::relative(&base, &[], -0.1).unwrap_err();
    assert!(e.to_string().contains("-0.1"), "{e}");
    // the adaptive controller has no tube (yet): said, not proved
    let adaptive = Scenario::load("paper-adaptive").unwrap();
    let t = robust_tube(&adaptive, &mismatch_box(&adaptive, 0.01), None).unwrap();
    assert!(t.status.contains("ideal controller"), "{}", t.status);
}

#[test]
fn a_damping_that_is_not_affine_in_abs_v_gets_no_tube() {
    // the vertex argument of the contraction margin needs the generator's fact; a damping
    // with a narrow dip between the vertices has no such fact, so nothing is proved
    let (_dir, path, _) = common::toy_with_damping_dip();
    let s = Scenario::load_with_model("paper-ideal", Some(path.to_str().unwrap())).unwrap();
    let t = robust_tube(&s, &ParameterBox::relative(&s, &[], 0.01).unwrap(), None).unwrap();
    assert!(
        t.status.starts_with("not proved") && t.status.contains("affine in |v|"),
        "{}",
        t.status
    );
    assert!(t.position_error_bound.is_none());
}

/// Sensor noise as a part of w̄ (issue 26): the paper's loop started on the spiral, its
/// controller fed measurements with held Gaussian noise at 50 Hz. The tube bounds the noise
/// at kσ (k for a run exceeding it with probability ≤ 10⁻³) and its force through the
/// interval `ideal_control_jacobian`. Every run, each with its own noise seed, stays inside
/// it; the tube of the same loop without the noise's force is exceeded by those runs, so a
/// noise force of zero would be caught.
#[test]
fn a_noise_tube_contains_every_noisy_run_and_without_its_noise_force_is_exceeded() {
    let noisy = |seed: u64| {
        let text = format!(
            "duration = 30.0\n{ON_TRAJECTORY}[sensor_noise]\nrate = 50.0\nseed = {seed}\neta_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\nnu_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\n"
        );
        Scenario::from_str(&text, "noisy.toml").unwrap()
    };
    let s = noisy(1);
    let point = ParameterBox::relative(&s, &[], 0.0).unwrap();
    let tube = robust_tube(&s, &point, None).unwrap();
    let bound = proved_bound(&tube);
    let nb = tube
        .disturbance
        .sensor_noise
        .clone()
        .expect("the noise is bounded");
    assert!(nb.exceed_probability <= 1e-3 && nb.sigmas > 5.0, "{nb:?}");
    let force = tube.disturbance.noise_force.expect("its force");
    assert!(force.iter().all(|f| *f > 0.0), "{force:?}");
    // the same loop without noise: its tube has no noise force
    let quiet =
        Scenario::from_str(&format!("duration = 30.0\n{ON_TRAJECTORY}"), "quiet.toml").unwrap();
    let quiet_bound = proved_bound(&robust_tube(&quiet, &point, None).unwrap());
    let mut worst = 0.0f64;
    for seed in 1..=4 {
        let s = noisy(seed);
        let run = simulate(&s).unwrap();
        let own = robust_tube(&s, &point, Some(&run)).unwrap();
        assert!(
            own.covers_this_run,
            "seed {seed}: {:?}",
            own.disturbance.not_included
        );
        let observed = tube.observe(&run).position_error_max;
        assert!(observed <= bound, "seed {seed}: {observed} > {bound}");
        assert!(
            observed > quiet_bound,
            "seed {seed}: {observed} ≤ {quiet_bound}"
        );
        worst = worst.max(observed);
    }
    println!(
        "noise tube: |p − p_d| ≤ {bound:.4e} m on [{}, {}] s at {}σ (P ≤ {:.1e}); worst of 4 noisy runs {worst:.4e} m (proved/observed {:.0}); the noiseless tube {quiet_bound:.3e} m",
        tube.from_time,
        tube.horizon,
        nb.sigmas,
        nb.exceed_probability,
        bound / worst
    );
}

/// A noisy sweep plan's box (issue 26): the plan's tube bounds the noise, every sample
/// whose own noise lies within the bound is covered and stays inside; the same samples
/// against a tube for exact measurements are covered by none, with the reason.
#[test]
fn a_noisy_plans_samples_are_covered_only_by_a_tube_that_bounds_the_noise() {
    let tmp = tempfile::tempdir().unwrap();
    let plan_text = "name = \"noisy-box\"\nbase = \"paper-ideal\"\nsamples = 4\nseed = 7\n[scenario]\nduration = 30.0\n[scenario.initial]\neta = [20.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nnu = [0.0, 1.0, -0.1, 0.0, 0.0, 0.05]\n[scenario.sensor_noise]\nrate = 50.0\neta_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\nnu_std = [0.002, 0.002, 0.002, 0.0002, 0.0002, 0.0002]\n[[vary.plant]]\nparameters = [\"m11\", \"m22\", \"d11\", \"d22\"]\ndistribution = \"uniform\"\nrelative = 0.02\n";
    let path = tmp.path().join("plan.toml");
    std::fs::write(&path, plan_text).unwrap();
    let plan = sweep::Plan::load(&path).unwrap();
    let cert = verify::certify::certify_plan(&plan).unwrap();
    cert.write(tmp.path()).unwrap();
    let text = std::fs::read_to_string(tmp.path().join("certificate.json")).unwrap();
    let claim = verify::certify::TubeClaim::from_certificate(&text, "certificate.json").unwrap();
    assert!(claim.noise_bound.is_some());
    let all: Vec<usize> = (0..plan.total()).collect();
    let records = sweep::run_samples(&plan, &all, 2, &|_| {}).unwrap();
    let table = sweep::records_table(&plan, &records);
    let against = claim.check_sweep(&plan, &table);
    assert_eq!(
        (against.in_box, against.exceeded.len()),
        (4, 0),
        "{against:?}"
    );
    let worst = against.worst.unwrap().1;
    assert!(worst <= claim.position_error_bound);
    let exact = verify::certify::TubeClaim {
        noise_bound: None,
        ..claim.clone()
    };
    let none = exact.check_sweep(&plan, &table);
    assert_eq!(none.in_box, 0);
    assert!(none.uncovered.unwrap().contains("sensor noise"));
    println!(
        "noisy plan: {} of 4 samples covered, worst {worst:.4e} m against {:.4e} m",
        against.in_box, claim.position_error_bound
    );
}

/// Thrust allocation and saturation as a part of w̄ (issue 26): the BlueROV2 surging and
/// heaving on its path needs little thrust. With the thrusters' limits at 5 % the tube
/// proves every command's enclosure inside them (saturation excluded, only the
/// allocation's rounding residual left), and the run is proved. At 2 % the run saturates
/// and runs off; the tube is not proved, and the run is far outside the tube that holds
/// while no thruster saturates (so a tube that ignored the limits would be caught).
#[test]
fn saturation_is_excluded_where_the_commands_fit_and_never_proved_where_they_do_not() {
    let scenario = |scale: f64| {
        let text = format!(
            "base = \"bluerov2-ideal\"\nname = \"surge-heave-{scale}\"\nduration = 30.0\n[metrics]\nsettle_time = 15.0\n[trajectory]\nname = \"surge_heave\"\neta_d = [\"0.3*t\", 0, \"0.5*sin(0.2*t)\", 0, 0, 0]\n[initial]\neta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nnu = [0.3, 0.0, 0.1, 0.0, 0.0, 0.0]\n[actuators]\nlimit_scale = {scale}\n"
        );
        Scenario::from_str(&text, "surge-heave.toml").unwrap()
    };
    let fits = scenario(0.05);
    let point = ParameterBox::relative(&fits, &[], 0.0).unwrap();
    let run = simulate(&fits).unwrap();
    let mut cert = verify::certify::certify(&fits, Some(&run)).unwrap();
    let tube = robust_tube(&fits, &point, Some(&run)).unwrap();
    let bound = proved_bound(&tube);
    assert_eq!(tube.disturbance.commands_within_limits, Some(true));
    let residual = tube.disturbance.saturation_force.unwrap();
    assert!(residual.iter().all(|f| *f < 1e-12), "{residual:?}");
    assert!(tube.covers_this_run);
    assert!(
        !cert.run_is_proved(),
        "the allocation is unmodelled without the tube"
    );
    cert.robust_tube = Some(tube);
    assert!(cert.run_is_proved());
    let saturates = scenario(0.02);
    let run = simulate(&saturates).unwrap();
    let tube = robust_tube(&saturates, &point, Some(&run)).unwrap();
    assert_ne!(tube.status, "proved");
    let observed = tube.observe(&run).position_error_max;
    assert!(observed > 1e3 * bound.max(1e-9), "{observed} vs {bound}");
    println!(
        "limits at 5 %: proved {bound:.3e} m, commands within limits, residual ≤ {:.1e} N; at 2 %: {} (the run reaches {observed:.3} m)",
        residual.iter().copied().fold(0.0, f64::max),
        tube.status.chars().take(60).collect::<String>()
    );
}
