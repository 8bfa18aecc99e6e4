//! Certificates against known values and against inputs built to break them: λ1 on the
//! region, the paper's bound, the metric-search bracket, consistency with simulation; λ2's
//! null direction; λ_z round-off; a damping that turns negative at a vertex; a run that
//! leaves the box.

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
    let metric = DMatrix::<f64>::identity(12, 12);
    let good = Model::from_str(&text, "toy.toml").unwrap();
    let (syms, applicable) = interpreted_sym_parts(&good, 1.0, &verts);
    let r = verify::certify::region_certificate(&syms, &metric, &verts, applicable, Vec::new())
        .unwrap();
    assert!(r.certified.is_some_and(|x| x > 0.0), "{}", r.reason);
    // roll damping d11·(lin − 4|p|): 2 at rest, −14 at |p| = 1
    let bad_text = text.replace("\"d11*(abs(p) + lin)\"", "\"d11*(lin - 4*abs(p))\"");
    assert_ne!(bad_text, text);
    let bad = Model::from_str(&bad_text, "toy-negative-roll-damping.toml").unwrap();
    let (syms, applicable) = interpreted_sym_parts(&bad, 1.0, &verts);
    let r = verify::certify::region_certificate(&syms, &metric, &verts, applicable, Vec::new())
        .unwrap();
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
                .eval_named(
                    "virtual_jacobian_ideal",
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
