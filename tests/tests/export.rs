//! The exported controllers (their in-tree copies, compiled from exactly the text
//! `auv export` writes): kernels bit for bit equal to the host kernels in f64 and close
//! in f32, the f32 `sin_cos` accuracy, the ZOH coefficient, input refusals, and the
//! sampled closed loop of both paper scenarios against the continuous controller.

mod common;

use generated::{bluerov2, remus};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::sampled::SampledStatus;

fn uniform<const N: usize>(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> [f64; N] {
    std::array::from_fn(|_| rng.gen_range(lo..hi))
}

fn attitude_state(rng: &mut ChaCha8Rng) -> [f64; 6] {
    let mut eta = uniform::<6>(rng, -5.0, 5.0);
    eta[3] = rng.gen_range(-1.0..1.0);
    eta[4] = rng.gen_range(-1.2..1.2);
    eta[5] = rng.gen_range(-3.0..3.0);
    eta
}

fn to32<const N: usize>(x: &[f64; N]) -> [f32; N] {
    std::array::from_fn(|i| x[i] as f32)
}

/// Largest `|a − b| / (1 + |b|)`.
fn max_rel(a: &[f32], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - y).abs() / (1.0 + y.abs()))
        .fold(0.0, f64::max)
}

#[test]
fn exported_f64_kernels_equal_the_host_kernels_bit_for_bit_and_f32_is_close() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut worst_f32 = [0.0f64; 2];
    for _ in 0..200 {
        let eta = attitude_state(&mut rng);
        let nu = uniform::<6>(&mut rng, -1.0, 1.0);
        let traj = uniform::<18>(&mut rng, -2.0, 2.0);
        let kp = uniform::<6>(&mut rng, 0.1, 2.0);
        let kd = uniform::<6>(&mut rng, 1.0, 100.0);
        // REMUS: ideal control with the nominal parameters, the adaptive terms with an
        // arbitrary estimate and filter state
        let th = remus::THETA_NOMINAL;
        let host = remus::ideal_control(&eta, &nu, &traj, &kp, &kd, &th);
        let export = remus::export::ideal_f64::ideal_control(&eta, &nu, &traj, &kp, &kd, &th);
        assert_eq!(host.map(f64::to_bits), export.map(f64::to_bits));
        let single = remus::export::ideal_f32::ideal_control(
            &to32(&eta),
            &to32(&nu),
            &to32(&traj),
            &to32(&kp),
            &to32(&kd),
            &to32(&th),
        );
        worst_f32[0] = worst_f32[0].max(max_rel(&single, &host) / host_scale(&host));
        let hat: [f64; remus::N_THETA] = std::array::from_fn(|i| th[i] * rng.gen_range(0.5..1.5));
        let filters = uniform::<{ 12 + remus::N_SIGNALS }>(&mut rng, -1.0, 1.0);
        let lf = [rng.gen_range(0.5..2.0)];
        let host = remus::adaptive_law_terms(&eta, &nu, &traj, &kp, &kd, &hat, &filters, &lf);
        let export = remus::export::adaptive_f64::adaptive_law_terms(
            &eta, &nu, &traj, &kp, &kd, &hat, &filters, &lf,
        );
        assert!(
            host.iter()
                .zip(&export)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        let single = remus::export::adaptive_f32::adaptive_law_terms(
            &to32(&eta),
            &to32(&nu),
            &to32(&traj),
            &to32(&kp),
            &to32(&kd),
            &to32(&hat),
            &to32(&filters),
            &to32(&lf),
        );
        worst_f32[1] = worst_f32[1].max(max_rel(&single, &host) / host_scale(&host));
        // BlueROV2 (thrusters; abs in the damping)
        let thb = bluerov2::THETA_NOMINAL;
        let host = bluerov2::ideal_control(&eta, &nu, &traj, &kp, &kd, &thb);
        let export = bluerov2::export::ideal_f64::ideal_control(&eta, &nu, &traj, &kp, &kd, &thb);
        assert_eq!(host.map(f64::to_bits), export.map(f64::to_bits));
    }
    // f32: every output within 1e-5 of the f64 kernel, relative to the output vector's
    // scale (round-off of a few hundred f32 operations, ε₃₂ = 1.2e-7)
    assert!(worst_f32[0] < 1e-5 && worst_f32[1] < 1e-5, "{worst_f32:?}");
}

/// `max(1, max |x|)`: errors are judged relative to the output vector's scale.
fn host_scale(x: &[f64]) -> f64 {
    x.iter().fold(1.0f64, |m, v| m.max(v.abs()))
}

#[test]
fn the_f32_sin_cos_is_accurate_to_a_few_f32_ulps() {
    // stated in the export's README: absolute error below 2.4e-7 for |x| ≤ 100
    let mut worst = 0.0f64;
    let n = 400_000;
    for k in 0..=n {
        let x = -100.0 + 200.0 * f64::from(k) / f64::from(n);
        let (s, c) = remus::export::ideal_f32::sin_cos(x as f32);
        let xr = f64::from(x as f32);
        worst = worst
            .max((f64::from(s) - xr.sin()).abs())
            .max((f64::from(c) - xr.cos()).abs());
    }
    assert!(worst < 2.4e-7, "worst absolute error {worst:e}");
    assert!(remus::export::ideal_f32::sin_cos(f32::NAN).0.is_nan());
}

#[test]
fn the_zoh_coefficient_matches_the_exponential() {
    use remus::export::{adaptive_f32, adaptive_f64};
    for k in 0..2000 {
        let x = 1e-8 * 1.02f64.powi(k);
        if x > 800.0 {
            break;
        }
        let want = -(-x).exp_m1();
        let got = adaptive_f64::one_minus_exp_neg(x);
        assert!(
            (got - want).abs() <= 4.0 * f64::EPSILON * want,
            "x = {x}: {got} vs {want}"
        );
        let got32 = f64::from(adaptive_f32::one_minus_exp_neg(x as f32));
        let want32 = -(-f64::from(x as f32)).exp_m1();
        assert!(
            (got32 - want32).abs() <= 4.0 * f64::from(f32::EPSILON) * want32,
            "x = {x}: {got32} vs {want32}"
        );
    }
}

#[test]
fn bad_inputs_are_refused_and_leave_the_state_unchanged() {
    use remus::export::adaptive_f64::{Controller, Error, Gains, N_THETA};
    let gains = Gains {
        kp: [0.2; 6],
        kd: [100.0; 6],
        gamma: [100.0; N_THETA],
        k_theta: [500.0; N_THETA],
        lambda_f: 1.0,
        eps_m: 100.0,
    };
    let mut bad = gains;
    bad.k_theta[3] = 0.0;
    assert_eq!(
        Controller::new(bad, [0.0; N_THETA]).unwrap_err(),
        Error::BadGains
    );
    bad = gains;
    bad.eps_m = f64::NAN;
    assert_eq!(
        Controller::new(bad, [0.0; N_THETA]).unwrap_err(),
        Error::BadGains
    );
    let mut c = Controller::new(gains, remus::THETA_NOMINAL).unwrap();
    let eta = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3];
    let nu = [0.5, 0.0, 0.1, 0.0, 0.0, 0.02];
    let z = [0.0; 6];
    c.step(0.01, &eta, &nu, &eta, &z, &z).unwrap();
    let before = c.clone();
    let mut nan = nu;
    nan[2] = f64::NAN;
    assert_eq!(
        c.step(0.01, &eta, &nan, &eta, &z, &z).unwrap_err(),
        Error::NonFinite
    );
    let mut pitched = eta;
    pitched[4] = 1.53;
    assert_eq!(
        c.step(0.01, &pitched, &nu, &eta, &z, &z).unwrap_err(),
        Error::NearSingular
    );
    assert_eq!(
        c.step(-0.01, &eta, &nu, &eta, &z, &z).unwrap_err(),
        Error::BadPeriod
    );
    assert_eq!(
        c.step(f64::INFINITY, &eta, &nu, &eta, &z, &z).unwrap_err(),
        Error::BadPeriod
    );
    assert_eq!(c.estimate(), before.estimate());
    assert_eq!(c.memory(), before.memory());
    // and the thruster export saturates every command to its limits
    let g = bluerov2::export::ideal_f64::Gains {
        kp: [1.0; 6],
        kd: [50.0; 6],
    };
    let mut b = bluerov2::export::ideal_f64::Controller::new(g, bluerov2::THETA_NOMINAL).unwrap();
    let far = [100.0, -50.0, 30.0, 0.5, 0.5, 2.0];
    let cmd = b.step(0.01, &far, &nu, &z, &z, &z).unwrap();
    assert!(cmd.saturated.iter().any(|s| *s));
    for (u, l) in cmd.thrust.iter().zip(bluerov2::export::ideal_f64::LIMITS) {
        assert!(*u >= l[0] && *u <= l[1]);
    }
}

fn shortened(base: &str, duration: f64, settle: f64) -> sim::Scenario {
    sim::Scenario::from_str(
        &format!("base = \"{base}\"\nduration = {duration}\n[metrics]\nsettle_time = {settle}\n"),
        "short.toml",
    )
    .unwrap()
}

fn sampled(s: &sim::Scenario, single: bool, period: f64) -> sim::sampled::SampledRun {
    common::exported_run(s, single, period)
}

#[test]
fn paper_scenarios_sampled_at_100_hz_diverge_and_track_at_2_khz() {
    // The paper's K_D (500 ideal, 100 adaptive) on the roll axis (m44 = 0.247 kg m²) makes
    // K_D·dt/m44 = 20 and 4 at 100 Hz: the zero-order hold destabilises the loop, and the
    // gains, not the discretisation, are the limit. At 2 kHz both scenarios track within
    // 2× of the continuous controller.
    for base in ["paper-ideal", "paper-adaptive"] {
        let s = shortened(base, 20.0, 10.0);
        let at_100 = sampled(&s, false, 0.01);
        // it either stops (pitch reaches the singularity) or spins about the roll axis
        let roll_error = at_100
            .max_abs_error_in_window
            .map_or(f64::INFINITY, |e| e[3]);
        assert!(
            matches!(at_100.status, SampledStatus::Diverged { .. }) || roll_error > 1.0,
            "{base} at 100 Hz: {:?}, roll error {roll_error}",
            at_100.status
        );
        let at_2k = sampled(&s, false, 0.0005);
        assert_eq!(at_2k.status, SampledStatus::Completed, "{base}");
        let continuous = sim::simulate(&s).unwrap().summary.tracking;
        let sampled = at_2k.rms_position_error_in_window.unwrap();
        assert!(
            sampled <= 2.0 * continuous.rms_position_error_in_window,
            "{base}: sampled {sampled:e} vs continuous {:e}",
            continuous.rms_position_error_in_window
        );
    }
}

#[test]
fn with_a_lower_roll_gain_the_paper_ideal_scenario_tracks_at_100_hz() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/export/remus-100hz-ideal.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let s = sim::Scenario::from_str(
        &format!("duration = 20.0\n{text}\n[metrics]\nsettle_time = 10.0\n"),
        "remus-100hz-ideal.toml",
    )
    .unwrap();
    let run = sampled(&s, false, 0.01);
    assert_eq!(run.status, SampledStatus::Completed);
    let continuous = sim::simulate(&s).unwrap().summary.tracking;
    let e = run.rms_position_error_in_window.unwrap();
    assert!(
        e <= 2.0 * continuous.rms_position_error_in_window,
        "{e:e} vs {:e}",
        continuous.rms_position_error_in_window
    );
}

#[test]
fn the_bluerov2_exports_track_at_100_hz_like_the_continuous_controller() {
    for base in ["bluerov2-ideal", "bluerov2-adaptive"] {
        let s = shortened(base, 40.0, 20.0);
        let continuous = sim::simulate(&s).unwrap().summary.tracking;
        for single in [false, true] {
            let run = sampled(&s, single, 0.01);
            assert_eq!(run.status, SampledStatus::Completed, "{base} f32={single}");
            let e = run.rms_position_error_in_window.unwrap();
            assert!(
                e <= 2.0 * continuous.rms_position_error_in_window,
                "{base} f32={single}: {e:e} vs {:e}",
                continuous.rms_position_error_in_window
            );
        }
    }
}
