//! Certificates against known values and against inputs built to break them: λ1 on the
//! region, the paper's bound, the metric-search bracket, consistency with simulation; λ2's
//! null direction; λ_z round-off; a damping that turns negative at a vertex; a run that
//! leaves the box.

mod common;

use codegen::{Model, Tape};
use nalgebra::DMatrix;
use sim::{Scenario, simulate};

#[test]
fn lambda1_is_certified_on_the_region_and_below_the_observed_rate() {
    let s = Scenario::load("paper-ideal").unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    // K_p = 0.1 I limits the rate; D(v) ⪰ 0 and K_D/M ≫ 0.1 elsewhere
    assert!(c.region.certified.is_some(), "{}", c.region.reason);
    assert_eq!(c.scope, "on the region");
    assert!(
        (c.certified_rate - 0.1).abs() < 1e-6 && c.certified_rate < 0.1,
        "{}",
        c.certified_rate
    );
    // the whole run is proved as configured (exit 0 of `auv certify`)
    assert!(c.proves_this_run, "{:?}", c.not_proved_because);
    assert!(c.unmodelled.is_empty() && c.rate_holds_from == Some(0.0));
    // the kernels' rounding is inside the proof, enclosed by the generated interval kernels
    let [s_radius, m_radius] = c.region.kernel_rounding.expect("enclosed");
    assert!(
        s_radius > 0.0 && s_radius < 1e-9 && m_radius < 1e-12,
        "{s_radius} {m_radius}"
    );
    assert!(
        !c.hidden_assumptions
            .iter()
            .any(|h| h.contains("outside the proof")),
        "{:?}",
        c.hidden_assumptions
    );
    // the proof is the verified test, and it says how
    let proof = c.region.proof.as_ref().unwrap();
    assert!(proof.smallest_lower_bound > 0.0 && proof.matrices == 64);
    assert!(
        c.proofs
            .iter()
            .any(|p| p.quantity == "rate on the region" && p.how.contains("verified Cholesky"))
    );
    assert!(c.to_markdown().contains("## How this was checked"));
    assert!(c.sampled.solver_margin >= 0.0 && c.sampled.solver_margin < 1e-6);
    assert_eq!(c.sampled.vertices, 64);
    let theta = generated::remus::THETA_NOMINAL;
    assert!((c.paper_bound - 0.1 / theta[..6].iter().copied().fold(0.0, f64::max)).abs() < 1e-12);
    let ms = c.metric_search.as_ref().unwrap();
    assert!(ms.certified >= c.certified_rate - 1e-9);
    assert!(ms.infeasible.is_some_and(|h| h >= ms.certified));
    assert!(ms.metric_bounds.contains("I ⪯ P ⪯ 1e6·I"));
    // every solver call has its status recorded
    assert!(
        c.solver_calls.len() == 1 + ms.calls.len()
            && c.solver_calls.iter().all(|k| !k.status.is_empty())
    );
    let o = c.observed.as_ref().unwrap();
    assert!(
        o.endpoint_rate >= c.certified_rate,
        "observed {} < certified {}",
        o.endpoint_rate,
        c.certified_rate
    );
    // provenance
    let p = &c.provenance;
    assert_eq!(p.model, "remus");
    assert_eq!(p.model_sha256.len(), 64);
    // the version the build read from Cargo.lock is the one the workspace pins
    let manifest =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml")).unwrap();
    let pinned = manifest
        .lines()
        .find_map(|l| l.strip_prefix("clarabel = { version = \"="))
        .and_then(|rest| rest.split('"').next())
        .unwrap();
    assert_eq!(p.clarabel_version, pinned);
    assert_eq!(p.schema_version, verify::certify::SCHEMA_VERSION);
}

#[test]
fn lambda2_is_zero_with_a_null_direction_and_round_off_does_not_change_it() {
    let s = Scenario::from_str(
        "base = \"paper-adaptive\"\nduration = 3.0\n[metrics]\nsettle_time = 1.0\n",
        "short.toml",
    )
    .unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    assert_eq!(c.certified_rate, 0.0);
    assert!(c.verdict.starts_with("semi-contraction"), "{}", c.verdict);
    assert_eq!(c.lambda_z.as_ref().unwrap().used, 0.0);
    assert!(!c.invariance.covered);
    let nd = c.null_direction.as_ref().expect("null direction");
    let names: Vec<&str> = nd.direction.iter().map(|d| d.0.as_str()).collect();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(
        names.contains(&"xi_theta.neg_wb") && names.contains(&"xi_theta.tc3"),
        "{names:?}"
    );
    assert!(nd.relative_singular_value <= nd.relative_tolerance);
    // λ2 grows with λ_z until K_p limits it (kernel evaluations, proved)
    let last = c.lambda2_vs_lambda_z.last().unwrap();
    assert!((last.1 - 0.2).abs() < 1e-6 && last.1 < 0.2, "{last:?}");
    assert_eq!(c.lambda2_vs_lambda_z[0].1, 0.0);
    // +1e-17 of round-off in λ_min(Z) changes nothing
    let mut bumped = run.clone();
    bumped
        .summary
        .adaptive
        .as_mut()
        .unwrap()
        .lambda_min_z_after_settle = 1e-17;
    let c2 = verify::certify::certify(&s, Some(&bumped)).unwrap();
    assert_eq!(c2.certified_rate, c.certified_rate);
    assert_eq!(c2.verdict.split(" (").next(), c.verdict.split(" (").next());
    assert_eq!(c2.lambda_z.as_ref().unwrap().used, 0.0);
}

/// `virtual_jacobian_ideal_sym` of a model file, by the interpreter, at `|v|` vertices.
fn interpreted_sym_parts(
    model: &Model,
    kd: f64,
    verts: &[[f64; 6]],
) -> (Vec<DMatrix<f64>>, Result<(), String>) {
    let d = codegen::derive(model).unwrap();
    let k = d
        .kernels
        .iter()
        .find(|k| k.name == "virtual_jacobian_ideal_sym")
        .unwrap();
    let inputs: Vec<codegen::NodeId> = k.inputs.iter().flat_map(|i| i.symbols.clone()).collect();
    let tape = Tape::new(&d.arena, &inputs, &k.outputs).unwrap();
    let syms = verts
        .iter()
        .map(|v| {
            let mut x = v.to_vec();
            x.extend([1.0; 6]); // K_p
            x.extend([kd; 6]); // K_D
            x.extend(&model.theta_values);
            DMatrix::from_row_slice(12, 12, &tape.eval(&x))
        })
        .collect();
    let facts = codegen::structural_facts(model, &d);
    (syms, facts.sym_ideal_affine_in_abs_v)
}

#[test]
fn a_damping_that_turns_negative_at_large_speed_fails_the_region_certificate_at_that_vertex() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/toy.toml"))
        .unwrap();
    let verts: Vec<[f64; 6]> = (0..64)
        .map(|k| std::array::from_fn(|i| if (k >> i) & 1 == 1 { 1.0 } else { 0.0 }))
        .collect();
    let region = |syms: &[DMatrix<f64>], verts: &[[f64; 6]], applicable| {
        let metric = DMatrix::<f64>::identity(12, 12);
        let radii = verify::verified::Radii::default();
        verify::certify::region_certificate(syms, &radii, &metric, verts, applicable, Vec::new())
            .unwrap()
    };
    let good = Model::from_str(&text, "toy.toml").unwrap();
    let (syms, applicable) = interpreted_sym_parts(&good, 1.0, &verts);
    let r = region(&syms, &verts, applicable);
    assert!(r.certified.is_some_and(|x| x > 0.0), "{}", r.reason);
    // roll damping d11·(lin − 4|p|): 2 at rest, −14 at |p| = 1
    let bad_text = text.replace("\"d11*(abs(p) + lin)\"", "\"d11*(lin - 4*abs(p))\"");
    assert_ne!(bad_text, text);
    let bad = Model::from_str(&bad_text, "toy-negative-roll-damping.toml").unwrap();
    let (syms, applicable) = interpreted_sym_parts(&bad, 1.0, &verts);
    let r = region(&syms, &verts, applicable);
    assert!(r.certified.is_none_or(|x| x <= 0.0), "{r:?}");
    assert_eq!(r.binding_vertex[3], 1.0, "{:?}", r.binding_vertex);
    assert!(
        r.reason.contains("fails at the vertex abs(v) = [") && r.reason.contains("1.0"),
        "{}",
        r.reason
    );
}

fn ideal_with_initial(eta: [f64; 6], nu: [f64; 6]) -> Scenario {
    let text = format!(
        "base = \"paper-ideal\"\nname = \"start\"\nduration = 20.0\n[initial]\neta = {eta:?}\nnu = {nu:?}\n"
    );
    Scenario::from_str(&text, "start.toml").unwrap()
}

#[test]
fn the_run_is_proved_to_stay_in_the_region_only_when_it_does() {
    // start on the desired trajectory: d(0) = 0, the bounds are the trajectory's own
    let tr = generated::vehicle::helix(0.0);
    let eta0: [f64; 6] = std::array::from_fn(|i| tr[i]);
    let v = generated::Vehicle::default();
    let gains = generated::ControlGains {
        kp: [0.1; 6],
        kd: [500.0; 6],
    };
    let nu0 = v.reference_velocity(&eta0, &tr, &gains).unwrap();
    let s = ideal_with_initial(eta0, nu0);
    let c = verify::certify::certify(&s, None).unwrap();
    assert!(c.invariance.covered, "{}", c.invariance.status);
    assert_eq!(c.invariance.status, "proved");
    assert!(c.invariance.bounds.iter().all(|b| b.margin > 0.0));
    // 2.5 m/s of surge error at the start: the bound on |u| exceeds 3 m/s
    let mut nu_bad = nu0;
    nu_bad[0] += 2.5;
    let c = verify::certify::certify(&ideal_with_initial(eta0, nu_bad), None).unwrap();
    assert!(!c.invariance.covered);
    assert!(
        c.invariance.status.starts_with("not proved") && c.invariance.status.contains("|u|"),
        "{}",
        c.invariance.status
    );
    assert!(c.invariance.needed_region.is_some());
    // the paper's own start is too far from the trajectory for the metric ball (its |θ|
    // bound is d(0) ≈ 7.9 rad), but the comparison system closes on a smaller box
    let s = Scenario::load("paper-ideal").unwrap();
    let run = simulate(&s).unwrap();
    let paper = verify::certify::certify(&s, Some(&run)).unwrap();
    let inv = &paper.invariance;
    assert!(inv.covered, "{}", inv.status);
    assert!(
        inv.argument.starts_with("comparison system"),
        "{}",
        inv.argument
    );
    let cmp = inv.comparison.as_ref().unwrap();
    assert!(cmp.proved && cmp.reason.is_empty());
    assert!(
        (0..6).all(|i| cmp.velocity_box[i] <= paper.velocity_max[i])
            && cmp.theta_box <= paper.theta_max
    );
    // a proved bound is a bound: the simulated run stays below every one of them
    let obs = paper.observed.as_ref().unwrap();
    let max_v = inv.bounds[..6]
        .iter()
        .map(|b| b.bound / b.limit)
        .fold(0.0, f64::max);
    assert!(
        obs.max_velocity_fraction <= max_v,
        "{} > {max_v}",
        obs.max_velocity_fraction
    );
    assert!(obs.max_pitch_fraction * paper.theta_max <= inv.bounds[6].bound);
    for (k, name) in ["u", "v", "w", "p", "q", "r", "theta"].iter().enumerate() {
        let peak = run
            .column(name)
            .unwrap()
            .iter()
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        assert!(
            peak <= inv.bounds[k].bound,
            "{name}: {peak} > {:?}",
            inv.bounds[k]
        );
    }
    // and it is tight enough to mean something: within 2× of what the run reached
    assert!(
        inv.bounds[6].bound < 2.0 * obs.max_pitch_fraction * paper.theta_max,
        "{}",
        inv.bounds[6].bound
    );
}

/// The comparison argument rests on the error `z = (η − η_d, v − v_r)` of the ideal closed
/// loop obeying `Metric·ż = J1(x)·z` exactly; checked here by central differences of `z`
/// along the closed-loop vector field, at random states of every compiled model.
#[test]
fn the_ideal_error_obeys_the_generalized_jacobian() {
    use rand::{Rng, SeedableRng};
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let gains = generated::ControlGains {
        kp: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
        kd: [50.0, 40.0, 30.0, 20.0, 10.0, 5.0],
    };
    for name in ["remus", "bluerov2", "toy"] {
        let m = sim::model::Model::compiled_by_name(name).unwrap();
        let th = m.layout().theta_nominal.clone();
        let inertia = m.inertia(&th).unwrap();
        for _ in 0..20 {
            let t: f64 = r.gen_range(0.0..100.0);
            let x: Vec<f64> = (0..12)
                .map(|i| match i {
                    4 => r.gen_range(-1.0..1.0),
                    0..6 => r.gen_range(-3.0..3.0),
                    _ => r.gen_range(-1.5..1.5),
                })
                .collect();
            let z = |x: &[f64], t: f64| -> Vec<f64> {
                let tr = generated::vehicle::helix(t);
                let mut v_r = [0.0; 6];
                m.reference_velocity(t, &x[..6], &tr, &gains, &mut v_r)
                    .unwrap();
                (0..12)
                    .map(|i| {
                        if i < 6 {
                            x[i] - tr[i]
                        } else {
                            x[i] - v_r[i - 6]
                        }
                    })
                    .collect()
            };
            let mut dx = vec![0.0; 12];
            let tr = generated::vehicle::helix(t);
            m.ideal_closed_loop_rhs(t, &x, &tr, &gains, &th, &mut dx)
                .unwrap();
            let h = 1e-5;
            let shifted =
                |s: f64| -> Vec<f64> { x.iter().zip(&dx).map(|(a, d)| a + s * h * d).collect() };
            let (zp, zm) = (z(&shifted(1.0), t + h), z(&shifted(-1.0), t - h));
            let zdot: Vec<f64> = zp
                .iter()
                .zip(&zm)
                .map(|(a, b)| (a - b) / (2.0 * h))
                .collect();
            let z0 = z(&x, t);
            let eta2 = [x[3], x[4], x[5]];
            let nu: [f64; 6] = std::array::from_fn(|i| x[6 + i]);
            let j1 = m
                .eval_kernel(
                    kernel_api::KernelId::VirtualJacobianIdeal,
                    x[4],
                    &[
                        ("eta2", &eta2),
                        ("nu", &nu),
                        ("kp", &gains.kp),
                        ("kd", &gains.kd),
                        ("params", &th),
                    ],
                )
                .unwrap();
            for i in 0..12 {
                let lhs: f64 = if i < 6 {
                    zdot[i]
                } else {
                    (0..6).map(|j| inertia[(i - 6) * 6 + j] * zdot[6 + j]).sum()
                };
                let rhs: f64 = (0..12).map(|j| j1[i * 12 + j] * z0[j]).sum();
                assert!(
                    (lhs - rhs).abs() <= 1e-5 * (1.0 + lhs.abs().max(rhs.abs())),
                    "{name}, row {i}: Metric·ż = {lhs}, J1·z = {rhs}"
                );
            }
        }
    }
}

/// Certify a scenario text with its run; the certificate must never be an error here.
fn certify_text(
    text: &str,
    file: &str,
) -> (Scenario, sim::RunOutput, verify::certify::Certificate) {
    let s = Scenario::from_str(text, file).unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    (s, run, c)
}

/// Nothing called proved for this run: no coverage, no "proves this run", and a reason
/// that names `what`.
fn assert_not_proved_for_the_run(c: &verify::certify::Certificate, what: &str) {
    assert!(!c.invariance.covered, "{}", c.invariance.status);
    assert!(!c.proves_this_run);
    let why = c.not_proved_because.join("; ");
    assert!(why.contains(what), "{why}");
    assert!(
        !c.one_line().contains("covers this run: proved"),
        "{}",
        c.one_line()
    );
}

#[test]
fn design_mismatch_and_sensor_noise_are_never_proved_for_the_run() {
    // the controller designed for a surge inertia ten times the plant's
    let (_, _, c) = certify_text(
        "base = \"paper-ideal\"\nname = \"mismatch\"\nduration = 20.0\n[design]\nm11 = 300.0\n",
        "mismatch.toml",
    );
    assert_not_proved_for_the_run(&c, "design mismatch");
    assert!(c.unmodelled[0].contains("m11 = 300"), "{:?}", c.unmodelled);
    assert!(c.invariance.status.contains("nominal continuous-time loop"));
    assert!(c.scope.contains("not this run"), "{}", c.scope);
    assert_eq!(c.rate_holds_from, None);
    // strong sensor noise: the observed rate is negative, and nothing claims otherwise
    let (_, _, c) = certify_text(
        "base = \"paper-ideal\"\nname = \"noise\"\nduration = 10.0\n[sensor_noise]\nrate = 50.0\neta_std = [0.5, 0.5, 0.5, 0.1, 0.1, 0.1]\nnu_std = [0.5, 0.5, 0.5, 0.1, 0.1, 0.1]\nseed = 1\n",
        "noise.toml",
    );
    assert_not_proved_for_the_run(&c, "sensor noise");
    // thrusters with limits (BlueROV2): the nominal rate stands, the run is not proved
    let (_, _, c) = certify_text(
        "base = \"bluerov2-ideal\"\nduration = 10.0\n[metrics]\nsettle_time = 5.0\n",
        "rov.toml",
    );
    assert_not_proved_for_the_run(&c, "thrust allocation");
    assert!(c.certified_rate > 0.4999 && c.certified_rate <= 0.5);
}

#[test]
fn a_wiggle_between_output_points_is_seen_by_the_trajectory_enclosure() {
    // started on the desired trajectory: covered without the wiggle
    let helix = "[trajectory]\nname = \"h\"\neta_d = [\"20*cos(0.05*t)\", \"20*sin(0.05*t)\", \"-0.1*t\", 0, \"atan(0.1*t/20)\", \"0.05*t\"]\n";
    // 0.012·sin²(100πt): zero with zero slope at every multiple of 0.01 s (the old grid),
    // up to 3.8 m/s of sway rate between them
    let wiggle = helix.replace(
        "20*sin(0.05*t)",
        "20*sin(0.05*t) + 0.012*sin(314.1592653589793*t)^2",
    );
    let start = |traj: &str| -> Scenario {
        let base = format!("base = \"paper-ideal\"\nname = \"w\"\nduration = 20.0\n{traj}");
        let s = Scenario::from_str(&base, "w.toml").unwrap();
        let mut src =
            sim::closed_loop::TrajectorySource::from_spec(s.trajectory(), "w.toml").unwrap();
        let tr = src.sample(0.0);
        let eta0: [f64; 6] = std::array::from_fn(|i| tr[i]);
        let gains = generated::ControlGains {
            kp: [0.1; 6],
            kd: [500.0; 6],
        };
        let nu0 = generated::Vehicle::default()
            .reference_velocity(&eta0, &tr, &gains)
            .unwrap();
        let text = format!("{base}[initial]\neta = {eta0:?}\nnu = {nu0:?}\n");
        Scenario::from_str(&text, "w.toml").unwrap()
    };
    let smooth = verify::certify::certify(&start(helix), None).unwrap();
    assert!(smooth.invariance.covered, "{}", smooth.invariance.status);
    // at the old grid points the wiggle is invisible: position and rate equal the helix's
    let s = start(&wiggle);
    let mut src = sim::closed_loop::TrajectorySource::from_spec(s.trajectory(), "w.toml").unwrap();
    let mut plain =
        sim::closed_loop::TrajectorySource::from_spec(start(helix).trajectory(), "h").unwrap();
    for k in [0, 7, 100] {
        let t = k as f64 * 0.01;
        let (a, b) = (src.sample(t), plain.sample(t));
        assert!(
            (a[1] - b[1]).abs() < 1e-9 && (a[7] - b[7]).abs() < 1e-6,
            "{t}: {a:?}"
        );
    }
    let c = verify::certify::certify(&s, None).unwrap();
    assert!(!c.invariance.covered, "{}", c.invariance.status);
    assert!(!c.proves_this_run);
    assert!(
        c.invariance.status.contains("|v|"),
        "{}",
        c.invariance.status
    );
}

#[test]
fn adaptive_coverage_is_not_proved_from_a_measured_lambda_z_and_the_conditional_bound_holds() {
    // a richly excited identifiable run: λ_z > 0 is measured after the settling time
    let text = "base = \"paper-adaptive\"\nname = \"excited\"\nduration = 30.0\n[adaptive]\nparameterisation = \"identifiable\"\n[metrics]\nsettle_time = 20.0\n[trajectory]\nname = \"rich\"\neta_d = [\"20*cos(0.05*t) + sin(t)\", \"20*sin(0.05*t) + sin(1.3*t)\", \"-0.1*t + sin(0.7*t)\", \"0.3*sin(0.9*t)\", \"0.2*sin(1.1*t)\", \"0.05*t + 0.2*sin(0.8*t)\"]\n";
    let (s, run, c) = certify_text(text, "excited.toml");
    let lz = c.lambda_z.as_ref().unwrap();
    assert!(lz.used > 0.0, "{lz:?}");
    assert!(c.certified_rate > 0.0, "{}", c.verdict);
    // the λ2 headline says it rests on the measurement, from the settling time on
    assert!(c.scope.contains("measured"), "{}", c.scope);
    assert!(c.verdict.contains("measured"), "{}", c.verdict);
    assert_eq!(c.rate_holds_from, Some(20.0));
    assert_not_proved_for_the_run(&c, "measured");
    // no bound is called proved from t = 0; the conditional one holds on its window
    let d = verify::certify::observed_distance(&run, &s);
    let t: Vec<f64> = run.convergence.iter().map(|r| r[0]).collect();
    let k1 = t.iter().position(|x| *x >= s.settle_time()).unwrap();
    for k in k1..t.len() {
        let bound = d[k1] * (-c.certified_rate * (t[k] - t[k1])).exp();
        assert!(
            d[k] <= bound * (1.0 + 1e-6) + 1e-7 * d[k1],
            "t = {}: {} > {bound}",
            t[k],
            d[k]
        );
    }
}

#[test]
fn a_simulation_that_contradicts_a_proved_bound_is_an_inconsistency() {
    let s = Scenario::load("paper-ideal").unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    assert!(c.invariance.covered);
    let t: Vec<f64> = run.convergence.iter().map(|r| r[0]).collect();
    let distance: Vec<(f64, f64)> = t
        .iter()
        .copied()
        .zip(verify::certify::observed_distance(&run, &s))
        .collect();
    let floor = verify::certify::integration_floor(&s, &run);
    assert!(floor > 0.0 && floor < 1e-3 * distance[0].1, "{floor}");
    verify::certify::check_consistency(&c, &distance, 1e-6, floor).unwrap();
    // a distance that flattens at the integration's error floor while the proved decay
    // goes on below it is the integrator's accuracy, not a contradiction
    let mut flat = distance.clone();
    let last = flat.len() - 1;
    let bound_last = flat[0].1 * (-c.certified_rate * flat[last].0).exp();
    flat[last].1 = bound_last + 1e-6 * (flat[0].1 + bound_last) + 0.5 * floor;
    verify::certify::check_consistency(&c, &flat, 1e-6, floor).unwrap();
    assert!(verify::certify::check_consistency(&c, &flat, 1e-6, 0.0).is_err());
    // a run that leaves the box (velocity fraction > 1) while coverage says proved
    let mut left = c.clone();
    let o = left.observed.as_mut().unwrap();
    o.max_velocity_fraction = 1.2;
    o.peaks[0] = (3.6, 42.0);
    match verify::certify::check_consistency(&left, &distance, 1e-6, floor) {
        Err(verify::VerifyError::Inconsistent {
            claimed,
            observed,
            at,
            ..
        }) => {
            assert_eq!((observed, at), (3.6, 42.0));
            assert_eq!(claimed, c.invariance.bounds[0].bound);
        }
        other => panic!("{other:?}"),
    }
    // a distance above d(0)·e^(−λt) inside the region
    let mut slow = distance.clone();
    let k = slow.len() / 2;
    slow[k].1 = slow[0].1 * (-0.5 * c.certified_rate * slow[k].0).exp();
    let err = verify::certify::check_consistency(&c, &slow, 1e-6, floor).unwrap_err();
    assert!(err.to_string().contains("internal inconsistency"), "{err}");
    // no claim about this run (coverage not proved, rate not for this loop): nothing to contradict
    let mut unclaimed = left.clone();
    unclaimed.invariance.covered = false;
    unclaimed.rate_holds_from = None;
    verify::certify::check_consistency(&unclaimed, &slow, 1e-6, floor).unwrap();
}

#[test]
fn a_damping_that_dips_negative_between_samples_is_never_proved() {
    // roll damping negative only in a narrow dip between the vertices
    let (_dir, path, dip) = common::toy_with_damping_dip();
    let model = Model::from_str(&dip, "dip.toml").unwrap();
    let report = verify::check::check_model(&model, 0);
    let damping = report
        .properties
        .iter()
        .find(|p| p.id == "damping_psd")
        .unwrap();
    assert!(
        !damping.passed || damping.evidence == verify::check::Evidence::Sampled,
        "{damping:?}"
    );
    let line = report.to_text();
    assert!(
        line.contains("[sampled] D(v)") || line.contains("[FAIL] D(v)"),
        "{line}"
    );
    assert!(!line.contains("[ok] D(v)"), "{line}");
    let s = Scenario::load_with_model("paper-ideal", Some(path.to_str().unwrap())).unwrap();
    let run = simulate(&s).unwrap();
    let c = verify::certify::certify(&s, Some(&run)).unwrap();
    assert!(c.region.certified.is_none(), "{}", c.region.reason);
    assert_eq!(c.certified_rate, 0.0);
    assert!(!c.proves_this_run && !c.invariance.covered);
    assert!(
        c.scope.starts_with("no positive rate proved"),
        "{}",
        c.scope
    );
    assert!(
        !c.to_markdown().contains("**certified on"),
        "sampled is never certified"
    );
}
