//! Criterion benchmarks: generated kernels against hand-written nalgebra baselines in
//! the same process, batched evaluation, simulator steps and runs, certificates, and the
//! generator. `cargo bench -p auv-benches -- --quick` for a short run.

use std::hint::black_box;

use auv_benches as base;
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use generated::remus as k;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Pool {
    eta: Vec<[f64; 6]>,
    nu: Vec<[f64; 6]>,
    theta: [f64; 22],
    traj: Vec<[f64; 18]>,
}

fn pool() -> Pool {
    let mut r = ChaCha8Rng::seed_from_u64(0);
    let n = 256;
    let mut th = k::THETA_NOMINAL;
    th[16..].copy_from_slice(&[-10.0, -20.0, 8.0, 5.0, 10.0, 20.0]);
    Pool {
        eta: (0..n)
            .map(|_| {
                std::array::from_fn(|i| {
                    if i == 4 {
                        r.gen_range(-1.2..1.2)
                    } else {
                        r.gen_range(-3.0..3.0)
                    }
                })
            })
            .collect(),
        nu: (0..n)
            .map(|_| std::array::from_fn(|_| r.gen_range(-1.0..1.0)))
            .collect(),
        theta: th,
        traj: (0..n)
            .map(|_| generated::vehicle::helix(r.gen_range(0.0..100.0)))
            .collect(),
    }
}

/// One criterion entry evaluating `f` on pool entry `i`, cycling through `n` entries.
fn bench_pool<R>(
    g: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    n: usize,
    mut f: impl FnMut(usize) -> R,
) {
    let mut i = 0usize;
    g.bench_function(name, |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(f(i))
        })
    });
}

fn kernels(c: &mut Criterion) {
    let p = pool();
    let n = p.eta.len();
    let mut g = c.benchmark_group("kernels");
    let attitude = |i: usize| [p.eta[i][3], p.eta[i][4], p.eta[i][5]];
    let state = |i: usize| {
        let mut x = [0.0; 12];
        x[..6].copy_from_slice(&p.eta[i]);
        x[6..].copy_from_slice(&p.nu[i]);
        x
    };
    let (nu, nu1, nu2) = (|i| &p.nu[i], |i| &p.nu[(i + 1) % n], |i| &p.nu[(i + 2) % n]);
    bench_pool(&mut g, "plant_rhs/generated", n, |i| {
        k::plant_rhs(
            black_box(&p.eta[i]),
            black_box(nu(i)),
            black_box(nu1(i)),
            &p.theta,
        )
    });
    bench_pool(&mut g, "plant_rhs/nalgebra", n, |i| {
        base::plant_rhs(
            black_box(&p.eta[i]),
            black_box(nu(i)),
            black_box(nu1(i)),
            &p.theta,
        )
    });
    bench_pool(&mut g, "controller_regressor/generated", n, |i| {
        k::controller_regressor(black_box(&attitude(i)), black_box(nu(i)), nu1(i), nu2(i))
    });
    bench_pool(&mut g, "controller_regressor/nalgebra-by-columns", n, |i| {
        base::controller_regressor_by_columns(
            black_box(&attitude(i)),
            black_box(nu(i)),
            nu1(i),
            nu2(i),
        )
    });
    bench_pool(&mut g, "controller_regressor/nalgebra", n, |i| {
        base::controller_regressor(black_box(&attitude(i)), black_box(nu(i)), nu1(i), nu2(i))
    });
    bench_pool(&mut g, "kinematic_jacobian/generated", n, |i| {
        k::kinematic_jacobian(black_box(&attitude(i)))
    });
    bench_pool(&mut g, "kinematic_jacobian/nalgebra", n, |i| {
        base::jacobian(black_box(&attitude(i)))
    });
    bench_pool(&mut g, "coriolis/generated", n, |i| {
        k::coriolis(black_box(nu(i)), &p.theta)
    });
    bench_pool(&mut g, "coriolis/nalgebra", n, |i| {
        base::coriolis(
            &nalgebra::Vector6::from_column_slice(black_box(nu(i))),
            &p.theta,
        )
    });
    let (kp, kd) = ([0.1; 6], [500.0; 6]);
    bench_pool(&mut g, "ideal_closed_loop_rhs/generated", n, |i| {
        k::ideal_closed_loop_rhs(black_box(&state(i)), &p.traj[i], &kp, &kd, &p.theta)
    });
    bench_pool(&mut g, "ideal_closed_loop_rhs/nalgebra", n, |i| {
        base::ideal_closed_loop_rhs(black_box(&state(i)), &p.traj[i], &kp, &kd, &p.theta)
    });
    bench_pool(
        &mut g,
        "ideal_closed_loop_jacobian/nalgebra-central-differences",
        n,
        |i| base::ideal_closed_loop_jacobian(black_box(&state(i)), &p.traj[i], &kp, &kd, &p.theta),
    );
    bench_pool(&mut g, "ideal_closed_loop_jacobian/generated", n, |i| {
        k::ideal_closed_loop_jacobian(black_box(&state(i)), &p.traj[i], &kp, &kd, &p.theta)
    });
    g.finish();
}

/// One criterion entry per generated kernel of the default model, `every-kernel/NAME`,
/// with `(lengths of the argument arrays)` as in the generated signatures (a wrong length
/// does not compile). The kernels are branch-free, so their time does not depend on the
/// values; arguments are prefixes of seeded arrays with entries in [0.5, 1.5] (positive
/// masses, |θ| < π/2).
macro_rules! every_kernel {
    ($g:ident, $pool:ident; $($name:ident($($len:literal),*)),* $(,)?) => {
        $(
            bench_pool(&mut $g, stringify!($name), $pool.len(), |i| {
                let x = black_box(&$pool[i]);
                k::$name($(prefix::<$len>(x)),*)
            });
        )*
    };
}

/// The first `N` entries of `x` as an array reference.
fn prefix<const N: usize>(x: &[f64; 348]) -> &[f64; N] {
    x[..N].try_into().expect("N <= 348")
}

fn every_kernel(c: &mut Criterion) {
    let mut r = ChaCha8Rng::seed_from_u64(7);
    let pool: Vec<[f64; 348]> = (0..64)
        .map(|_| std::array::from_fn(|_| r.gen_range(0.5..1.5)))
        .collect();
    let mut g = c.benchmark_group("every-kernel");
    every_kernel!(g, pool;
        rotation(3),
        euler_rate(3),
        euler_rate_inverse(3),
        kinematic_jacobian(3),
        kinematic_jacobian_inverse(3),
        kinematic_jacobian_dot_times(3, 6, 6),
        inertia(22),
        inertia_inverse(22),
        coriolis(6, 22),
        damping(6, 22),
        restoring(3, 22),
        disturbance(3, 22),
        plant_rhs(6, 6, 6, 22),
        plant_regressor(3, 6, 6),
        controller_regressor(3, 6, 6, 6),
        regressor_signals(3, 6),
        filtered_regressor(27, 6, 6, 1),
        reference_velocity(6, 18, 6),
        reference_acceleration(6, 6, 18, 6),
        ideal_control(6, 6, 18, 6, 6, 22),
        adaptive_control(6, 6, 18, 6, 6, 22),
        ideal_closed_loop_rhs(12, 18, 6, 6, 22),
        ideal_closed_loop_jacobian(12, 18, 6, 6, 22),
        adaptive_closed_loop_rhs(348, 18, 6, 6, 22, 22, 2, 22),
        adaptive_closed_loop_stiff_jacobian(348, 18, 6, 6, 22, 22, 22),
        virtual_jacobian_ideal(3, 6, 6, 6, 22),
        virtual_jacobian_ideal_sym(6, 6, 6, 22),
        virtual_jacobian_adaptive(3, 6, 6, 6, 6, 6, 22, 253, 22),
        virtual_jacobian_adaptive_sym(6, 6, 6, 22, 253, 22),
    );
    g.finish();
}

fn batched(c: &mut Criterion) {
    const L: usize = 8;
    let p = pool();
    let n = p.eta.len() / L;
    let mut g = c.benchmark_group("batched (per 8 states)");
    let (kp, kd) = ([0.1; 6], [500.0; 6]);
    let lanes = |f: &dyn Fn(usize) -> f64| -> [f64; L] { std::array::from_fn(f) };
    let nus: Vec<[[f64; L]; 6]> = (0..n)
        .map(|b| std::array::from_fn(|j| lanes(&|l| p.nu[b * L + l][j])))
        .collect();
    let e2s: Vec<[[f64; L]; 3]> = (0..n)
        .map(|b| std::array::from_fn(|j| lanes(&|l| p.eta[b * L + l][3 + j])))
        .collect();
    let kp_l: [[f64; L]; 6] = std::array::from_fn(|j| [kp[j]; L]);
    let kd_l: [[f64; L]; 6] = std::array::from_fn(|j| [kd[j]; L]);
    let th_l: [[f64; L]; 22] = std::array::from_fn(|j| [p.theta[j]; L]);
    let mut i = 0usize;
    g.bench_function("virtual_jacobian_ideal_sym/scalar x8", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            for l in 0..L {
                black_box(k::virtual_jacobian_ideal_sym(
                    black_box(&p.nu[i * L + l]),
                    &kp,
                    &kd,
                    &p.theta,
                ));
            }
        })
    });
    g.bench_function("virtual_jacobian_ideal_sym/lanes", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(k::virtual_jacobian_ideal_sym_lanes::<L>(
                black_box(&nus[i]),
                &kp_l,
                &kd_l,
                &th_l,
            ))
        })
    });
    g.bench_function("controller_regressor/scalar x8", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            for l in 0..L {
                let e = [
                    p.eta[i * L + l][3],
                    p.eta[i * L + l][4],
                    p.eta[i * L + l][5],
                ];
                black_box(k::controller_regressor(
                    black_box(&e),
                    &p.nu[i * L + l],
                    &p.nu[(i * L + l + 1) % p.nu.len()],
                    &p.nu[i * L + l],
                ));
            }
        })
    });
    g.bench_function("controller_regressor/lanes", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(k::controller_regressor_lanes::<L>(
                black_box(&e2s[i]),
                &nus[i],
                &nus[(i + 1) % n],
                &nus[i],
            ))
        })
    });
    g.finish();
}

fn simulator(c: &mut Criterion) {
    let mut g = c.benchmark_group("simulator");
    g.sample_size(10);
    for name in ["paper-ideal", "paper-adaptive"] {
        let s = sim::Scenario::load(name).unwrap();
        g.bench_function(format!("{name}/100s/default-method"), |b| {
            b.iter(|| black_box(sim::simulate(&s).unwrap().summary.stats))
        });
    }
    // one closed-loop right-hand side + stiff Jacobian (the work of one W-method stage set)
    let ideal = sim::Scenario::load("paper-ideal").unwrap();
    let adaptive = sim::Scenario::load("paper-adaptive").unwrap();
    // the simulator's path: the scenario's model through its kernel table, with checks
    let (mi, ma) = (ideal.model().clone(), adaptive.model().clone());
    let gi = sim::closed_loop::control_gains(&ideal);
    let ga = sim::closed_loop::control_gains(&adaptive);
    let aa = adaptive.adaptive().unwrap().gains();
    let thi = ideal.theta_true();
    let tha = adaptive.theta_true();
    let mut xi = [0.0; 12];
    xi[..6].copy_from_slice(&ideal.eta0());
    let mut xa = sim::closed_loop::adaptive_initial_state(&adaptive);
    for (k, x) in xa.iter_mut().enumerate().skip(12) {
        *x = 0.01 * (k % 7) as f64;
    }
    let traj = generated::vehicle::helix(10.0);
    let (mut dxi, mut ji) = (vec![0.0; 12], vec![0.0; 144]);
    let ns = ma.layout().n_stiff();
    let (mut dxa, mut ja) = (vec![0.0; xa.len()], vec![0.0; ns * ns]);
    g.bench_function("ideal/rhs+jacobian", |b| {
        b.iter(|| {
            mi.ideal_closed_loop_rhs(0.0, black_box(&xi), &traj, &gi, &thi, &mut dxi)
                .unwrap();
            mi.ideal_closed_loop_jacobian(0.0, black_box(&xi), &traj, &gi, &thi, &mut ji)
                .unwrap();
            black_box(ji[0])
        })
    });
    g.bench_function("adaptive/rhs", |b| {
        b.iter(|| {
            ma.adaptive_closed_loop_rhs(0.0, black_box(&xa), &traj, &ga, &aa, &tha, &mut dxa)
                .unwrap();
            black_box(dxa[0])
        })
    });
    // the same kernel through the typed, fixed-size API (what the simulator used before it
    // took any model): the cost of the model-generic path is the difference
    let v = generated::Vehicle::default();
    let tha_fixed: generated::vehicle::Theta = tha.clone().try_into().unwrap();
    let aa_fixed = generated::AdaptiveGains {
        gamma: aa.gamma.clone().try_into().unwrap(),
        k_theta: aa.k_theta.clone().try_into().unwrap(),
        lambda_f: aa.lambda_f,
        eps_m: aa.eps_m,
    };
    let xa_fixed: [f64; generated::vehicle::ADAPTIVE_STATE_LEN] = xa.clone().try_into().unwrap();
    g.bench_function("adaptive/rhs-typed-fixed-size", |b| {
        b.iter(|| {
            black_box(
                v.adaptive_closed_loop_rhs(black_box(&xa_fixed), &traj, &ga, &aa_fixed, &tha_fixed)
                    .unwrap()[0],
            )
        })
    });
    g.bench_function("adaptive/stiff-jacobian", |b| {
        b.iter(|| {
            ma.adaptive_closed_loop_stiff_jacobian(
                0.0,
                black_box(&xa),
                &traj,
                &ga,
                &aa,
                &tha,
                &mut ja,
            )
            .unwrap();
            black_box(ja[0])
        })
    });
    let rk4_adaptive = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\n[integrator]\nmethod = \"rk4\"\nstep = 4e-5\n",
        "bench",
    )
    .unwrap();
    let ros_1e7 = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\n[integrator]\nrtol = 1e-7\natol = 1e-7\n",
        "bench",
    )
    .unwrap();
    g.bench_function("paper-adaptive/100s/rosenbrock-1e-7 (1e-6 accurate)", |b| {
        b.iter(|| black_box(sim::simulate(&ros_1e7).unwrap().summary.stats))
    });
    g.bench_function("paper-adaptive/100s/rk4-4e-5 (largest stable step)", |b| {
        b.iter(|| black_box(sim::simulate(&rk4_adaptive).unwrap().summary.stats))
    });
    let rk4 = sim::Scenario::from_str(
        "base = \"paper-ideal\"\n[integrator]\nmethod = \"rk4\"\nstep = 1e-3\n",
        "bench",
    )
    .unwrap();
    g.bench_function("paper-ideal/100s/rk4-1ms", |b| {
        b.iter(|| black_box(sim::simulate(&rk4).unwrap().summary.stats))
    });
    g.finish();
}

fn certification(c: &mut Criterion) {
    let mut g = c.benchmark_group("certification");
    g.sample_size(10);
    let s = sim::Scenario::load("paper-ideal").unwrap();
    let v = generated::Vehicle::default();
    let gains = generated::ControlGains {
        kp: s.kp(),
        kd: s.kd(),
    };
    let th: generated::vehicle::Theta = s.theta_true().try_into().unwrap();
    let mut r = ChaCha8Rng::seed_from_u64(0);
    for n in [10usize, 100, 1000] {
        let syms: Vec<nalgebra::DMatrix<f64>> = (0..n)
            .map(|_| {
                let nu: [f64; 6] = std::array::from_fn(|_| r.gen_range(-3.0..3.0));
                nalgebra::DMatrix::from_row_slice(
                    12,
                    12,
                    &v.virtual_jacobian_ideal_sym(&nu, &gains, &th).unwrap(),
                )
            })
            .collect();
        let m = k::inertia(&th);
        let metric = verify::certify::virtual_metric(&m, &[]);
        g.bench_function(format!("lambda1/{n}/clarabel"), |b| {
            b.iter(|| black_box(verify::sdp::max_rate(&syms, &metric).unwrap()))
        });
        g.bench_function(format!("lambda1/{n}/exact"), |b| {
            b.iter(|| black_box(verify::sdp::exact_rate(&syms, &metric)))
        });
    }
    let adaptive = sim::Scenario::load("paper-adaptive").unwrap();
    g.bench_function("lambda2/structured-certificate", |b| {
        b.iter(|| {
            black_box(
                verify::certify::certify(&adaptive, None)
                    .unwrap()
                    .certified_rate,
            )
        })
    });
    // one feasibility problem of the metric-search bisection (30 samples of M1⁻¹J1)
    let mut r2 = ChaCha8Rng::seed_from_u64(1);
    let jacs: Vec<nalgebra::DMatrix<f64>> = (0..30)
        .map(|_| {
            let e: [f64; 3] = [
                r2.gen_range(-3.0..3.0),
                r2.gen_range(-1.3..1.3),
                r2.gen_range(-3.0..3.0),
            ];
            let nu: [f64; 6] = std::array::from_fn(|_| r2.gen_range(-3.0..3.0));
            let j1 = nalgebra::DMatrix::from_row_slice(
                12,
                12,
                &v.virtual_jacobian_ideal(&e, &nu, &gains, &th).unwrap(),
            );
            let m = k::inertia(&th);
            let minv = verify::certify::virtual_metric(&m, &[])
                .try_inverse()
                .expect("M1 is invertible");
            minv * j1
        })
        .collect();
    g.bench_function("metric-search/one-feasibility-problem", |b| {
        b.iter(|| {
            black_box(
                verify::sdp::metric_feasible(&jacs, 0.1, 1e6, verify::sdp::DEFAULT_MAX_ITER)
                    .unwrap(),
            )
        })
    });
    g.finish();
}

fn generator(c: &mut Criterion) {
    let mut g = c.benchmark_group("generator");
    g.sample_size(10);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml");
    g.bench_function("remus/all-kernels", |b| {
        b.iter(|| {
            let m = codegen::Model::from_file(&path).unwrap();
            black_box(
                codegen::generate_model_source(&m, "models/remus.toml")
                    .unwrap()
                    .source
                    .len(),
            )
        })
    });
    g.finish();
}

/// A model file that is not compiled in, through the interpreter, against the compiled
/// kernels of the same file, both called through `KernelTable` (same inputs, same process).
fn interpreter(c: &mut Criterion) {
    use codegen::KernelTable;
    let mut g = c.benchmark_group("interpreter");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for model in ["remus", "bluerov2"] {
        let compiled: &dyn KernelTable = *generated::MODELS
            .iter()
            .find(|t| t.model_name() == model)
            .expect("compiled model");
        let interpreted =
            codegen::InterpretedModel::from_file(&root.join(format!("models/{model}.toml")))
                .expect("model file");
        for kernel in ["plant_rhs", "adaptive_closed_loop_rhs"] {
            let k = compiled.index(kernel).unwrap();
            let spec = &compiled.specs()[k];
            let mut r = ChaCha8Rng::seed_from_u64(3);
            let inputs: Vec<Vec<f64>> = spec
                .inputs
                .iter()
                .map(|(_, n)| (0..*n).map(|_| r.gen_range(0.2..1.2)).collect())
                .collect();
            let slices: Vec<&[f64]> = inputs.iter().map(|v| v.as_slice()).collect();
            let mut out = vec![0.0; spec.outputs];
            for (label, table) in [
                ("compiled", compiled),
                ("interpreted", &interpreted as &dyn KernelTable),
            ] {
                g.bench_function(format!("{model}/{kernel}/{label}"), |b| {
                    b.iter(|| {
                        table.eval(k, black_box(&slices), &mut out).unwrap();
                        black_box(out[0])
                    })
                });
            }
        }
    }
    g.finish();
}

/// `λ_min(Z)` of the paper-adaptive memory at t = 30 s (22×22), as the recorder computes it
/// on every output row: the project's tridiagonal-QL routine against `nalgebra` and `faer`.
fn memory_eigenvalues(c: &mut Criterion) {
    let s = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\nduration = 30.0\noutput_interval = 1.0\n",
        "bench.toml",
    )
    .unwrap();
    let run = sim::simulate(&s).unwrap();
    let z = sim::run::memory_matrix(s.model().layout(), &run.final_state);
    let n = z.nrows();
    let zf = faer::Mat::<f64>::from_fn(n, n, |i, j| z[(i, j)]);
    let mut w = sim::eigen::SymmetricEigenvalues::default();
    let mut g = c.benchmark_group("memory_eigenvalues_22x22");
    g.bench_function("sim::eigen (tridiagonal QL)", |b| {
        b.iter(|| black_box(w.compute(n, |i, j| z[(i, j)]).unwrap()[0]))
    });
    g.bench_function("nalgebra symmetric_eigenvalues", |b| {
        b.iter(|| black_box(z.clone().symmetric_eigenvalues().min()))
    });
    g.bench_function("faer self_adjoint_eigenvalues", |b| {
        b.iter(|| black_box(zf.self_adjoint_eigenvalues(faer::Side::Lower).unwrap()[0]))
    });
    g.finish();
}

/// The REMUS 100 survey (`auv simulate remus100-lawnmower`, 2100 s simulated) with the
/// compiled plant and controller kernels, against the same run interpreted on tapes.
fn torpedo(c: &mut Criterion) {
    use sim::actuated::closed_loop::{ActuatedScenario, simulate};
    let mut g = c.benchmark_group("torpedo");
    g.sample_size(10);
    let compiled = ActuatedScenario::load("remus100-lawnmower").unwrap();
    assert!(compiled.plant.compiled().is_some() && compiled.controller.is_compiled());
    let mut interpreted = compiled.clone();
    interpreted.plant = interpreted.plant.interpreted();
    interpreted.controller = interpreted.controller.interpreted();
    for (label, s) in [("compiled", &compiled), ("interpreted", &interpreted)] {
        g.bench_function(format!("remus100-lawnmower/{label}"), |b| {
            b.iter(|| black_box(simulate(s).unwrap().summary.final_surge))
        });
    }
    let plant = compiled.plant.clone();
    g.bench_function("check_actuated (2000 sampled states)", |b| {
        b.iter(|| black_box(verify::torpedo::check_actuated(&plant, None).items.len()))
    });
    g.finish();
}

criterion_group!(
    benches,
    torpedo,
    memory_eigenvalues,
    kernels,
    every_kernel,
    batched,
    simulator,
    certification,
    generator,
    interpreter
);
criterion_main!(benches);
