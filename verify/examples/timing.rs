//! Timing of the certificate programs (development aid; criterion benches in benches/).
use std::time::Instant;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};

fn main() {
    let s = sim::Scenario::load("paper-ideal").unwrap();
    let v = generated::Vehicle::default();
    let gains = generated::ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    };
    let th: generated::vehicle::Theta = s.theta_true().try_into().unwrap();
    let m = generated::remus::inertia(&th);
    let metric = verify::certify::virtual_metric(&m, &[]);
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for n in [10, 100, 1000] {
        let syms: Vec<DMatrix<f64>> = (0..n)
            .map(|_| {
                let nu: [f64; 6] = std::array::from_fn(|_| r.gen_range(-3.0..3.0));
                DMatrix::from_row_slice(
                    12,
                    12,
                    &v.virtual_jacobian_ideal_sym(&nu, &gains, &th).unwrap(),
                )
            })
            .collect();
        let t = Instant::now();
        let sol = verify::sdp::max_rate(&syms, &metric).unwrap();
        let t_sdp = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let ex = verify::sdp::exact_rate(&syms, &metric).unwrap();
        let t_ex = t.elapsed().as_secs_f64();
        println!(
            "lambda1 N={n}: clarabel {:.6} ({}, {} it) in {t_sdp:.4} s; exact {:.6} in {t_ex:.5} s",
            sol.lambda, sol.status, sol.iterations, ex.0
        );
    }
    let a = sim::Scenario::load("paper-adaptive").unwrap();
    let t = Instant::now();
    let c = verify::certify::certify(&a, None).unwrap();
    println!(
        "lambda2 certificate (structured + 40-sample 34x34 SDP, no simulation): {:.4} s; certified {:e}",
        t.elapsed().as_secs_f64(),
        c.certified_rate
    );
    let t = Instant::now();
    let c1 = verify::certify::certify(&s, None).unwrap();
    println!(
        "lambda1 certificate (samples + region + metric search): {:.4} s; certified {}",
        t.elapsed().as_secs_f64(),
        c1.certified_rate
    );
}
