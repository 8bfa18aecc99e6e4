//! The generated BlueROV2 kernels (`models/bluerov2.toml`: rigid-body inertia by the
//! parallel-axis transform, Coriolis derived from M, restoring forces derived from W and
//! B) against an independent plain-f64 oracle written from the textbook formulas
//! (Fossen 2021, eqs 3.44, 3.46, 4.6) with the published values, not from the model file.

use generated::bluerov2 as k;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Published BlueROV2 Heavy values (von Benzon et al. 2022), SI units.
mod published {
    pub const M: f64 = 11.5;
    pub const W: f64 = 112.8;
    pub const B: f64 = 114.8;
    pub const Z_G: f64 = 0.02;
    pub const I_G: [f64; 3] = [0.16, 0.16, 0.16];
    pub const ADDED: [f64; 6] = [5.5, 12.7, 14.57, 0.12, 0.12, 0.12];
    pub const LINEAR: [f64; 6] = [4.03, 6.22, 5.18, 0.07, 0.07, 0.07];
    pub const QUADRATIC: [f64; 6] = [18.18, 21.66, 36.99, 1.55, 1.55, 1.55];
}

fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// `M = M_RB + M_A`, with `M_RB = [m I, −m S(r_g); m S(r_g), I_g − m S(r_g)²]`.
fn inertia() -> Matrix6<f64> {
    use published::*;
    let s = skew(&Vector3::new(0.0, 0.0, Z_G));
    let ig = Matrix3::from_diagonal(&Vector3::from(I_G));
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * M));
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-M * s));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(M * s));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&(ig - M * s * s));
    m + Matrix6::from_diagonal(&Vector6::from(ADDED))
}

/// `C(ν)` of a symmetric `M` (Fossen 2021, eq 3.46), as a 6×6 matrix.
fn coriolis(m: &Matrix6<f64>, nu: &Vector6<f64>) -> Matrix6<f64> {
    let (n1, n2) = (nu.fixed_rows::<3>(0), nu.fixed_rows::<3>(3));
    let a = m.fixed_view::<3, 3>(0, 0) * n1 + m.fixed_view::<3, 3>(0, 3) * n2;
    let b = m.fixed_view::<3, 3>(3, 0) * n1 + m.fixed_view::<3, 3>(3, 3) * n2;
    let mut c = Matrix6::zeros();
    c.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&a)));
    c.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-skew(&a)));
    c.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-skew(&b)));
    c
}

/// Fossen (2021) eq (4.6) with `r_g = (0, 0, z_g)`, `r_b = 0`.
fn restoring(phi: f64, theta: f64) -> Vector6<f64> {
    use published::*;
    let (sf, cf, st, ct) = (phi.sin(), phi.cos(), theta.sin(), theta.cos());
    Vector6::new(
        (W - B) * st,
        -(W - B) * ct * sf,
        -(W - B) * ct * cf,
        Z_G * W * ct * sf,
        Z_G * W * st,
        0.0,
    )
}

fn jacobian(phi: f64, theta: f64, psi: f64) -> Matrix6<f64> {
    let r = nalgebra::Rotation3::from_euler_angles(phi, theta, psi).into_inner();
    let (sf, cf, tt, ct) = (phi.sin(), phi.cos(), theta.tan(), theta.cos());
    let t = Matrix3::new(1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct);
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&t);
    j
}

/// `[η̇; v̇]` from the oracle.
fn plant_rhs(eta: &[f64; 6], nu: &[f64; 6], tau: &[f64; 6]) -> [f64; 12] {
    use published::*;
    let nu_v = Vector6::from(*nu);
    let m = inertia();
    let d = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| {
        LINEAR[i] + QUADRATIC[i] * nu[i].abs()
    }));
    let force =
        Vector6::from(*tau) - coriolis(&m, &nu_v) * nu_v - d * nu_v - restoring(eta[3], eta[4]);
    let nu_dot = m.lu().solve(&force).expect("M is invertible");
    let eta_dot = jacobian(eta[3], eta[4], eta[5]) * nu_v;
    std::array::from_fn(|i| if i < 6 { eta_dot[i] } else { nu_dot[i - 6] })
}

#[test]
fn bluerov2_plant_matches_the_textbook_oracle_on_200_states() {
    let theta = k::THETA_NOMINAL;
    let m = k::inertia(&theta);
    let want_m = inertia();
    for i in 0..6 {
        for j in 0..6 {
            assert!(
                (m[i * 6 + j] - want_m[(i, j)]).abs() < 1e-12,
                "M[{i}][{j}] = {} vs {}",
                m[i * 6 + j],
                want_m[(i, j)]
            );
        }
    }
    // the parallel-axis couplings survive: M[0][4] = m z_g, M[1][3] = −m z_g
    let mzg = published::M * published::Z_G;
    assert!((m[4] - mzg).abs() < 1e-15 && (m[4 * 6] - mzg).abs() < 1e-15);
    assert!((m[6 + 3] + mzg).abs() < 1e-15 && (m[3 * 6 + 1] + mzg).abs() < 1e-15);
    let mut r = ChaCha8Rng::seed_from_u64(2);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let eta: [f64; 6] = std::array::from_fn(|i| match i {
            4 => r.gen_range(-1.2..1.2),
            _ => r.gen_range(-3.0..3.0),
        });
        let nu: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.5..1.5));
        let tau: [f64; 6] = std::array::from_fn(|_| r.gen_range(-50.0..50.0));
        let got = k::plant_rhs(&eta, &nu, &tau, &theta);
        let want = plant_rhs(&eta, &nu, &tau);
        for i in 0..12 {
            let e = (got[i] - want[i]).abs() / (1.0 + want[i].abs());
            worst = worst.max(e);
            assert!(
                e < 1e-12,
                "entry {i}: {} vs {} at η {eta:?}, v {nu:?}",
                got[i],
                want[i]
            );
        }
    }
    assert!(worst > 0.0, "the comparison compared something");
}

#[test]
fn bluerov2_inverse_inertia_inverts_the_coupled_matrix() {
    let theta = k::THETA_NOMINAL;
    let (m, minv) = (k::inertia(&theta), k::inertia_inverse(&theta));
    for i in 0..6 {
        for j in 0..6 {
            let p: f64 = (0..6).map(|l| m[i * 6 + l] * minv[l * 6 + j]).sum();
            assert!(
                (p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12,
                "({i},{j}) = {p}"
            );
        }
    }
    // the coupling is there in the inverse too, and nothing else is filled in
    assert!(minv[4] != 0.0 && minv[6 + 3] != 0.0);
    assert_eq!(minv[1], 0.0);
    assert_eq!(minv[2 * 6 + 4], 0.0);
}

#[test]
fn bluerov2_thrusters_are_the_published_configuration_and_t_u_drives_the_plant() {
    // von Benzon et al. (2022), rows X Y Z K M N, columns thrusters 1-8
    #[rustfmt::skip]
    let published: [f64; 48] = [
        0.707, 0.707, -0.707, -0.707, 0.0, 0.0, 0.0, 0.0,
        -0.707, 0.707, -0.707, 0.707, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, -1.0, 1.0, 1.0, -1.0,
        0.06, -0.06, 0.06, -0.06, -0.218, -0.218, 0.218, 0.218,
        0.06, 0.06, -0.06, -0.06, 0.120, -0.120, 0.120, -0.120,
        -0.1888, 0.1888, 0.1888, -0.1888, 0.0, 0.0, 0.0, 0.0,
    ];
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/bluerov2.toml");
    let a = codegen::Model::from_file(&path).unwrap().actuators.unwrap();
    assert_eq!(a.count, 8);
    assert_eq!(a.configuration, published.to_vec());
    assert!(a.limits.iter().all(|l| *l == [-40.0, 50.0]));
    // thrust u through T into the generated plant, against the oracle with T u by hand
    let mut r = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..50 {
        let u: [f64; 8] = std::array::from_fn(|_| r.gen_range(-40.0..50.0));
        let tau: [f64; 6] =
            std::array::from_fn(|i| (0..8).map(|j| published[i * 8 + j] * u[j]).sum());
        let eta: [f64; 6] =
            std::array::from_fn(|i| if i == 4 { 0.3 } else { r.gen_range(-1.0..1.0) });
        let nu: [f64; 6] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
        let got = k::plant_rhs(&eta, &nu, &tau, &k::THETA_NOMINAL);
        let want = plant_rhs(&eta, &nu, &tau);
        for i in 0..12 {
            assert!(
                (got[i] - want[i]).abs() <= 1e-12 * (1.0 + want[i].abs()),
                "entry {i}"
            );
        }
    }
}

/// `auv excite --scenario bluerov2-adaptive`: candidates sized to the vehicle and `K_θ`
/// designed make every parameter converge within 1 %, with no thruster saturated; the
/// written scenario runs as it is and shows the same.
#[test]
fn the_designed_bluerov2_experiment_identifies_every_parameter_without_saturating() {
    let s = sim::Scenario::load("bluerov2-adaptive").unwrap();
    let r = verify::excite::design(&s, &verify::excite::ExciteOptions::default()).unwrap();
    assert!(r.vehicle.is_some(), "candidates sized to the vehicle");
    let g = r.gains.as_ref().expect("gain design");
    assert!(g.designed && g.bottleneck.is_none(), "{:?}", g.bottleneck);
    assert!(g.predicted[0].time_to_1pct <= s.settle_time());
    for p in &r.parameters {
        assert!(p.error_after <= 0.01, "{}: {:.3e}", p.name, p.error_after);
    }
    // before the design almost nothing converged
    assert!(
        r.parameters
            .iter()
            .filter(|p| p.error_before <= 0.01)
            .count()
            <= 2
    );
    assert!(r.peak_thrust_fraction.unwrap() < 1.0);
    let written = sim::Scenario::from_str(&r.scenario_toml, "designed.toml").unwrap();
    let run = sim::simulate(&written).unwrap();
    let a = run.summary.adaptive.as_ref().unwrap();
    assert_eq!(a.converged_1pct.len(), 21, "{:?}", a.not_converged_5pct);
    let act = run.summary.actuators.as_ref().unwrap();
    assert!(
        act.saturated_fraction.iter().all(|f| *f == 0.0),
        "{:?}",
        act.saturated_fraction
    );
}

/// A target the thrusters cannot meet is named with numbers: the slowest direction, the
/// settle time it needs, and the thrust a larger amplitude would take; by default the run
/// is lengthened to that settle time and converges.
#[test]
fn an_unreachable_convergence_target_names_its_bottleneck_with_numbers() {
    let s = sim::Scenario::from_str(
        "base = \"bluerov2-adaptive\"\nduration = 30.0\n[metrics]\nsettle_time = 10.0\n",
        "short.toml",
    )
    .unwrap();
    let keep = verify::excite::ExciteOptions {
        design_horizon: false,
        ..Default::default()
    };
    let r = verify::excite::design(&s, &keep).unwrap();
    let g = r.gains.as_ref().unwrap();
    assert!(g.horizon.is_none());
    let b = g.bottleneck.as_ref().expect("a bottleneck");
    let needed = g.needed_settle_time.unwrap();
    assert!(
        needed > 10.0 && b.contains("settle_time ≥") && b.contains('W'),
        "{b}"
    );
    let verdict = g.thrust_verdict(r.peak_thrust_fraction.unwrap()).unwrap();
    assert!(verdict.contains("the thrusters cannot"), "{verdict}");
    let md = r.markdown();
    assert!(
        md.contains("**Bottleneck**") && md.contains("the thrusters cannot"),
        "{md}"
    );
}
