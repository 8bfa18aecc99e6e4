//! The generated REMUS kernels against an independent plain-f64 implementation written
//! from docs/model.md, against the symbolic engine's interpreter, against identities of the
//! model, and (Jacobians) against central finite differences.

use generated::remus as k;
use generated::vehicle::{self, N_THETA, Theta};
use kernel_api::KernelId;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Independent oracle written from docs/model.md (not generated).
mod oracle {
    pub fn rotation(e: &[f64; 3]) -> [[f64; 3]; 3] {
        let (sf, cf) = e[0].sin_cos();
        let (st, ct) = e[1].sin_cos();
        let (sp, cp) = e[2].sin_cos();
        [
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
            [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ]
    }
    pub fn euler_rate(e: &[f64; 3]) -> [[f64; 3]; 3] {
        let (sf, cf) = e[0].sin_cos();
        let (_, ct) = e[1].sin_cos();
        let tt = e[1].tan();
        [
            [1.0, sf * tt, cf * tt],
            [0.0, cf, -sf],
            [0.0, sf / ct, cf / ct],
        ]
    }
    pub fn inertia(th: &[f64]) -> [f64; 6] {
        [th[0], th[1], th[2], th[3], th[4], th[5]]
    }
    pub fn coriolis(v: &[f64; 6], th: &[f64]) -> [[f64; 6]; 6] {
        let (m11, m22, m33, m44, m55, m66) = (th[0], th[1], th[2], th[3], th[4], th[5]);
        let (u, vv, w, p, q, r) = (v[0], v[1], v[2], v[3], v[4], v[5]);
        let c12 = [
            [0.0, m33 * w, -m22 * vv],
            [-m33 * w, 0.0, m11 * u],
            [m22 * vv, -m11 * u, 0.0],
        ];
        let c22 = [
            [0.0, m66 * r, -m55 * q],
            [-m66 * r, 0.0, m44 * p],
            [m55 * q, -m44 * p, 0.0],
        ];
        let mut c = [[0.0; 6]; 6];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j + 3] = c12[i][j];
                c[i + 3][j] = c12[i][j];
                c[i + 3][j + 3] = c22[i][j];
            }
        }
        c
    }
    pub fn damping(v: &[f64; 6], th: &[f64]) -> [f64; 6] {
        std::array::from_fn(|i| th[6 + i] * v[i].abs())
    }
    pub fn restoring(e: &[f64; 3], th: &[f64]) -> [f64; 6] {
        let wb = -th[12]; // W - B
        let (bx, by, bz) = (th[13], th[14], th[15]);
        let (sf, cf) = e[0].sin_cos();
        let (st, ct) = e[1].sin_cos();
        [
            wb * st,
            -wb * ct * sf,
            -wb * ct * cf,
            -by * ct * cf + bz * ct * sf,
            bz * st + bx * ct * cf,
            -bx * ct * sf - by * st,
        ]
    }
    pub fn disturbance(e: &[f64; 3], th: &[f64]) -> [f64; 6] {
        let r = rotation(e);
        let mut out = [0.0; 6];
        for i in 0..3 {
            for k in 0..3 {
                out[i] += r[k][i] * th[16 + k];
                out[i + 3] += r[k][i] * th[19 + k];
            }
        }
        out
    }
}

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(0)
}

fn random_attitude(r: &mut ChaCha8Rng) -> [f64; 3] {
    loop {
        let e: [f64; 3] = [
            r.gen_range(-3.0..3.0),
            r.gen_range(-1.3..1.3),
            r.gen_range(-3.0..3.0),
        ];
        if (e[0] - e[1]).abs() > 1e-3 {
            return e;
        }
    }
}

fn random_velocity(r: &mut ChaCha8Rng) -> [f64; 6] {
    // away from zero: |x| has a kink there
    std::array::from_fn(|_| {
        let m: f64 = r.gen_range(0.05..2.0);
        if r.gen_bool(0.5) { m } else { -m }
    })
}

/// Adaptive-law settings of the adaptive-kernel tests: Γ, K_θ and `[λ_f, 1/ε_m]`.
const GAMMA: [f64; N_THETA] = [100.0; N_THETA];
const K_THETA: [f64; N_THETA] = [500.0; N_THETA];
const FILTER: [f64; 2] = [1.0, 0.01];

/// An adaptive-loop state: `η, v` in [-1, 1], the slow states in [-0.5, 1.5].
fn random_adaptive_state(r: &mut ChaCha8Rng) -> [f64; vehicle::ADAPTIVE_STATE_LEN] {
    let mut x = [0.0; vehicle::ADAPTIVE_STATE_LEN];
    for (i, xi) in x.iter_mut().enumerate() {
        *xi = r.gen_range(-1.0..1.0) + if i < 12 { 0.0 } else { 0.5 };
    }
    x
}

fn random_theta(r: &mut ChaCha8Rng) -> Theta {
    let nominal = vehicle::Vehicle::default().theta_nominal();
    std::array::from_fn(|i| nominal[i] * r.gen_range(0.5..1.5) + r.gen_range(-3.0..3.0))
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn kernels_match_the_independent_oracle_on_200_states() {
    let mut r = rng();
    for sample in 0..200 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let rot = k::rotation(&e);
        let ro = oracle::rotation(&e);
        let t = k::euler_rate(&e);
        let to = oracle::euler_rate(&e);
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    close(rot[i * 3 + j], ro[i][j], 1e-12),
                    "R[{i},{j}] sample {sample}"
                );
                assert!(
                    close(t[i * 3 + j], to[i][j], 1e-12),
                    "T[{i},{j}] sample {sample}"
                );
            }
        }
        let m = k::inertia(&th);
        let c = k::coriolis(&v, &th);
        let d = k::damping(&v, &th);
        let co = oracle::coriolis(&v, &th);
        for i in 0..6 {
            for j in 0..6 {
                let mo = if i == j { oracle::inertia(&th)[i] } else { 0.0 };
                let dd = if i == j {
                    oracle::damping(&v, &th)[i]
                } else {
                    0.0
                };
                assert!(close(m[i * 6 + j], mo, 1e-12), "M[{i},{j}]");
                assert!(
                    close(c[i * 6 + j], co[i][j], 1e-12),
                    "C[{i},{j}] = {} (expect {})",
                    c[i * 6 + j],
                    co[i][j]
                );
                assert!(close(d[i * 6 + j], dd, 1e-12), "D[{i},{j}]");
            }
        }
        let g = k::restoring(&e, &th);
        let go = oracle::restoring(&e, &th);
        let tc = k::disturbance(&e, &th);
        let tco = oracle::disturbance(&e, &th);
        for i in 0..6 {
            assert!(
                close(g[i], go[i], 1e-12),
                "G[{i}] = {} (expect {})",
                g[i],
                go[i]
            );
            assert!(
                close(tc[i], tco[i], 1e-12),
                "tau_c[{i}] = {} (expect {})",
                tc[i],
                tco[i]
            );
        }
    }
}

fn matmul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            for l in 0..n {
                out[i * n + j] += a[i * n + l] * b[l * n + j];
            }
        }
    }
    out
}

#[test]
fn model_identities_hold_on_random_states() {
    let mut r = rng();
    for _ in 0..200 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let rot = k::rotation(&e);
        let mut rt = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                rt[i * 3 + j] = rot[j * 3 + i];
            }
        }
        let rtr = matmul(&rt, &rot, 3);
        for i in 0..3 {
            for j in 0..3 {
                let expect = if i == j { 1.0 } else { 0.0 };
                assert!((rtr[i * 3 + j] - expect).abs() < 1e-14, "RᵀR[{i},{j}]");
            }
        }
        let det = rot[0] * (rot[4] * rot[8] - rot[5] * rot[7])
            - rot[1] * (rot[3] * rot[8] - rot[5] * rot[6])
            + rot[2] * (rot[3] * rot[7] - rot[4] * rot[6]);
        assert!((det - 1.0).abs() < 1e-14, "det R = {det}");
        let jj = matmul(
            &k::kinematic_jacobian(&e),
            &k::kinematic_jacobian_inverse(&e),
            6,
        );
        for i in 0..6 {
            for j in 0..6 {
                let expect = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (jj[i * 6 + j] - expect).abs() < 1e-12,
                    "J J⁻¹[{i},{j}] = {}",
                    jj[i * 6 + j]
                );
            }
        }
        let c = k::coriolis(&v, &th);
        for i in 0..6 {
            for j in 0..6 {
                assert_eq!(c[i * 6 + j] + c[j * 6 + i], 0.0, "C + Cᵀ at [{i},{j}]");
            }
        }
        // D(v) ⪰ 0 (Remark 3.1) holds exactly when the damping parameters are ≥ 0: with
        // them made non-negative D is diagonal with non-negative entries, and flipping the
        // sign of one makes its entry negative wherever that velocity is non-zero.
        let mut th_pos = th;
        for i in 0..6 {
            th_pos[6 + i] = th[6 + i].abs();
        }
        let d_pos = k::damping(&v, &th_pos);
        for i in 0..6 {
            for j in 0..6 {
                if i == j {
                    assert!(d_pos[i * 6 + i] >= 0.0, "D[{i},{i}] = {}", d_pos[i * 6 + i]);
                } else {
                    assert_eq!(d_pos[i * 6 + j], 0.0, "D[{i},{j}]");
                }
            }
            let mut th_neg = th_pos;
            th_neg[6 + i] = -th_pos[6 + i];
            let dn = k::damping(&v, &th_neg);
            if v[i] != 0.0 && th_pos[6 + i] > 0.0 {
                assert!(dn[i * 6 + i] < 0.0, "D[{i},{i}] with d < 0");
            }
        }
        let d = k::damping(&v, &th);
        // Regressor identities.
        let nu_r = random_velocity(&mut r);
        let a_r = random_velocity(&mut r);
        let phi = k::controller_regressor(&e, &v, &nu_r, &a_r);
        let m = k::inertia(&th);
        let g = k::restoring(&e, &th);
        let tc = k::disturbance(&e, &th);
        for i in 0..6 {
            let lhs: f64 = (0..N_THETA).map(|j| phi[i * N_THETA + j] * th[j]).sum();
            let rhs = m[i * 6 + i] * a_r[i]
                + (0..6)
                    .map(|j| c[i * 6 + j] * nu_r[j] + d[i * 6 + j] * nu_r[j])
                    .sum::<f64>()
                + g[i]
                + tc[i];
            assert!(
                close(lhs, rhs, 1e-12),
                "Φ(η₂,v,v_r,a_r)Θ row {i}: {lhs} vs {rhs}"
            );
        }
        let phi_p = k::plant_regressor(&e, &v, &a_r);
        for i in 0..6 {
            let lhs: f64 = (0..N_THETA).map(|j| phi_p[i * N_THETA + j] * th[j]).sum();
            let rhs = m[i * 6 + i] * a_r[i]
                + (0..6)
                    .map(|j| (c[i * 6 + j] + d[i * 6 + j]) * v[j])
                    .sum::<f64>()
                + g[i]
                + tc[i];
            assert!(close(lhs, rhs, 1e-12), "Φ(η₂,v,a)Θ row {i}: {lhs} vs {rhs}");
        }
    }
}

#[test]
fn ideal_and_adaptive_laws_agree_when_the_estimate_is_exact() {
    let mut r = rng();
    let gains = vehicle::ControlGains {
        kp: [0.1; 6],
        kd: [500.0; 6],
    };
    for _ in 0..50 {
        let e = random_attitude(&mut r);
        let eta = [r.gen_range(-5.0..5.0), 1.0, -2.0, e[0], e[1], e[2]];
        let nu = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let a = k::ideal_control(&eta, &nu, &traj, &gains.kp, &gains.kd, &th);
        let b = k::adaptive_control(&eta, &nu, &traj, &gains.kp, &gains.kd, &th);
        for i in 0..6 {
            assert!(close(a[i], b[i], 1e-11), "τ[{i}] {} vs {}", a[i], b[i]);
        }
    }
}

/// Central differences of `f` at `x`, column `j`.
fn central<const N: usize, const M: usize>(
    f: impl Fn(&[f64; N]) -> [f64; M],
    x: &[f64; N],
    j: usize,
    h: f64,
) -> [f64; M] {
    let mut xp = *x;
    let mut xm = *x;
    xp[j] += h;
    xm[j] -= h;
    let (fp, fm) = (f(&xp), f(&xm));
    std::array::from_fn(|i| (fp[i] - fm[i]) / (2.0 * h))
}

fn check_jacobian<const N: usize, const M: usize>(
    name: &str,
    f: impl Fn(&[f64; N]) -> [f64; M],
    jac: &[f64],
    x: &[f64; N],
    cols: usize,
) {
    for j in 0..cols {
        let h = 1e-6 * (1.0 + x[j].abs());
        let fd = central(&f, x, j, h);
        for i in 0..M {
            let scale = 1.0 + fd[i].abs().max(jac[i * cols + j].abs());
            assert!(
                (jac[i * cols + j] - fd[i]).abs() <= 1e-5 * scale,
                "{name}: jac[{i}, {j}] = {} (expect {})",
                jac[i * cols + j],
                fd[i]
            );
        }
    }
}

#[test]
fn ideal_closed_loop_jacobian_matches_finite_differences() {
    let mut r = rng();
    let (kp, kd) = ([0.1; 6], [500.0; 6]);
    for _ in 0..20 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let x: [f64; 12] = [
            1.0,
            -2.0,
            0.5,
            e[0],
            e[1] * 0.8,
            e[2],
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
            v[5],
        ];
        let jac = k::ideal_closed_loop_jacobian(&x, &traj, &kp, &kd, &th);
        check_jacobian(
            "ideal_closed_loop_jacobian",
            |s| k::ideal_closed_loop_rhs(s, &traj, &kp, &kd, &th),
            &jac,
            &x,
            12,
        );
    }
}

#[test]
fn adaptive_stiff_jacobian_matches_finite_differences() {
    let mut r = rng();
    let (kp, kd) = ([0.2; 6], [100.0; 6]);
    let (gamma, kt, filter) = (GAMMA, K_THETA, FILTER);
    for _ in 0..5 {
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let mut x = random_adaptive_state(&mut r);
        let v = random_velocity(&mut r);
        x[6..12].copy_from_slice(&v);
        let jac = k::adaptive_closed_loop_stiff_jacobian(&x, &traj, &kp, &kd, &gamma, &kt, &th);
        let n = vehicle::N_STIFF;
        for j in 0..n {
            let h = 1e-6 * (1.0 + x[j].abs());
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let fp = k::adaptive_closed_loop_rhs(&xp, &traj, &kp, &kd, &gamma, &kt, &filter, &th);
            let fm = k::adaptive_closed_loop_rhs(&xm, &traj, &kp, &kd, &gamma, &kt, &filter, &th);
            for i in 0..n {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                let scale = 1.0 + fd.abs().max(jac[i * n + j].abs());
                // rounding in the differences: a few ulps of |f| divided by the step
                let rounding = 1e-14 * fp[i].abs().max(fm[i].abs()) / h;
                assert!(
                    (jac[i * n + j] - fd).abs() <= 1e-5 * scale + rounding,
                    "stiff jac[{i}, {j}] = {} (expect {fd})",
                    jac[i * n + j]
                );
            }
        }
    }
}

#[test]
fn jdot_times_is_the_time_derivative_of_j_along_the_motion() {
    let mut r = rng();
    for _ in 0..50 {
        let e = random_attitude(&mut r);
        let nu = random_velocity(&mut r);
        let x = random_velocity(&mut r);
        let t = k::euler_rate(&e);
        let e_dot: [f64; 3] =
            std::array::from_fn(|i| (0..3).map(|j| t[i * 3 + j] * nu[3 + j]).sum());
        let h = 1e-6;
        let jx = |s: f64| {
            let ee: [f64; 3] = std::array::from_fn(|i| e[i] + s * e_dot[i]);
            let j = k::kinematic_jacobian(&ee);
            std::array::from_fn::<f64, 6, _>(|i| (0..6).map(|l| j[i * 6 + l] * x[l]).sum())
        };
        let (p, m) = (jx(h), jx(-h));
        let got = k::kinematic_jacobian_dot_times(&e, &nu, &x);
        for i in 0..6 {
            let fd = (p[i] - m[i]) / (2.0 * h);
            assert!(
                (got[i] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                "J̇x[{i}] = {} (expect {fd})",
                got[i]
            );
        }
    }
}

#[test]
fn virtual_jacobians_have_the_paper_structure() {
    // eq (36): the symmetric part of J1 is the 12-entry diagonal −blockdiag(K_p, D + K_D).
    let diag12: Vec<(usize, usize)> = (0..12).map(|i| (i, i)).collect();
    assert_eq!(k::VIRTUAL_JACOBIAN_IDEAL_SYM_NONZEROS.to_vec(), diag12);
    // eq (50): diagonal for [ξ_η; ξ_v], dense sym(K_θ Z) block, every off-diagonal block zero.
    let n = 12 + N_THETA;
    let mut expect: Vec<(usize, usize)> = Vec::new();
    for i in 0..n {
        for j in 0..n {
            if (i < 12 && i == j) || (i >= 12 && j >= 12) {
                expect.push((i, j));
            }
        }
    }
    assert_eq!(k::VIRTUAL_JACOBIAN_ADAPTIVE_SYM_NONZEROS.to_vec(), expect);
    // Values: J1 = [−Kp, J; −Jᵀ, −(C + D + KD)].
    let mut r = rng();
    let kp = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    let kd = [500.0, 400.0, 300.0, 200.0, 100.0, 50.0];
    for _ in 0..20 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let j1 = k::virtual_jacobian_ideal(&e, &v, &kp, &kd, &th);
        let jac = k::kinematic_jacobian(&e);
        let c = k::coriolis(&v, &th);
        let d = k::damping(&v, &th);
        for i in 0..6 {
            for j in 0..6 {
                let kpe = if i == j { -kp[i] } else { 0.0 };
                let kde = if i == j { kd[i] } else { 0.0 };
                assert_eq!(j1[i * 12 + j], kpe);
                assert!(close(j1[i * 12 + 6 + j], jac[i * 6 + j], 1e-14));
                assert!(close(j1[(6 + i) * 12 + j], -jac[j * 6 + i], 1e-14));
                assert!(close(
                    j1[(6 + i) * 12 + 6 + j],
                    -(c[i * 6 + j] + d[i * 6 + j] + kde),
                    1e-14
                ));
            }
        }
        let js = k::virtual_jacobian_ideal_sym(&v, &kp, &kd, &th);
        for i in 0..6 {
            assert_eq!(js[i * 12 + i], -kp[i]);
            assert!(close(
                js[(6 + i) * 12 + 6 + i],
                -(d[i * 6 + i] + kd[i]),
                1e-14
            ));
        }
    }
}

#[test]
fn generated_kernels_match_the_interpreter() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let model = codegen::Model::from_file(&root.join("models/remus.toml")).unwrap();
    let derived = codegen::derive(&model).unwrap();
    let mut r = rng();
    let find = |name: &str| derived.kernels.iter().find(|k| k.name == name).unwrap();
    let tape_of = |name: &str| {
        let kern = find(name);
        let inputs: Vec<codegen::NodeId> =
            kern.inputs.iter().flat_map(|i| i.symbols.clone()).collect();
        codegen::Tape::new(&derived.arena, &inputs, &kern.outputs).unwrap()
    };
    let ideal = tape_of("ideal_closed_loop_rhs");
    let adaptive = tape_of("adaptive_closed_loop_rhs");
    let j2 = tape_of("virtual_jacobian_adaptive");
    for _ in 0..20 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let (kp, kd) = ([0.1; 6], [500.0; 6]);
        let x: [f64; 12] = [
            1.0, -2.0, 0.5, e[0], e[1], e[2], v[0], v[1], v[2], v[3], v[4], v[5],
        ];
        let flat: Vec<f64> = x
            .iter()
            .chain(&traj)
            .chain(&kp)
            .chain(&kd)
            .chain(&th)
            .copied()
            .collect();
        let want = ideal.eval(&flat);
        let got = k::ideal_closed_loop_rhs(&x, &traj, &kp, &kd, &th);
        for i in 0..12 {
            assert!(close(got[i], want[i], 1e-12), "ideal rhs[{i}]");
        }
        let mut s = [0.0; vehicle::ADAPTIVE_STATE_LEN];
        for si in s.iter_mut() {
            *si = r.gen_range(-1.0..1.0);
        }
        s[4] = e[1];
        let (gamma, kt, filter) = (GAMMA, K_THETA, FILTER);
        let flat: Vec<f64> = s
            .iter()
            .chain(&traj)
            .chain(&kp)
            .chain(&kd)
            .chain(&gamma)
            .chain(&kt)
            .chain(&filter)
            .chain(&th)
            .copied()
            .collect();
        let want = adaptive.eval(&flat);
        let got = k::adaptive_closed_loop_rhs(&s, &traj, &kp, &kd, &gamma, &kt, &filter, &th);
        for i in 0..got.len() {
            assert!(
                close(got[i], want[i], 1e-12),
                "adaptive rhs[{i}]: {} vs {}",
                got[i],
                want[i]
            );
        }
        let z: [f64; vehicle::N_MEMORY] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
        let nu_r = random_velocity(&mut r);
        let a_r = random_velocity(&mut r);
        let flat: Vec<f64> = e
            .iter()
            .chain(&v)
            .chain(&nu_r)
            .chain(&a_r)
            .chain(&kp)
            .chain(&kd)
            .chain(&kt)
            .chain(&z)
            .chain(&th)
            .copied()
            .collect();
        let want = j2.eval(&flat);
        let got = k::virtual_jacobian_adaptive(&e, &v, &nu_r, &a_r, &kp, &kd, &kt, &z, &th);
        for i in 0..got.len() {
            assert!(close(got[i], want[i], 1e-12), "J2[{i}]");
        }
    }
}

#[test]
fn operation_counts_regression_guard() {
    // A regression guard on this generator's own counts: the limits are the targets the
    // project set when the emitter was written (issue 3). This test compares nothing
    // with other generators; it fails if a change makes the kernels bigger.
    let ops = |x: usize| std::hint::black_box(x);
    assert!(
        ops(k::CONTROLLER_REGRESSOR_OPS) <= 64,
        "{}",
        k::CONTROLLER_REGRESSOR_OPS
    );
    assert!(ops(k::IDEAL_CONTROL_OPS) <= 417, "{}", k::IDEAL_CONTROL_OPS);
    assert!(
        ops(k::IDEAL_CLOSED_LOOP_RHS_OPS) <= 443,
        "{}",
        k::IDEAL_CLOSED_LOOP_RHS_OPS
    );
    assert!(
        ops(k::IDEAL_CLOSED_LOOP_JACOBIAN_OPS) <= 1703,
        "{}",
        k::IDEAL_CLOSED_LOOP_JACOBIAN_OPS
    );
    assert!(ops(k::PLANT_RHS_OPS) <= 167, "{}", k::PLANT_RHS_OPS);
}

#[test]
fn lane_kernels_equal_the_scalar_kernels() {
    const L: usize = 8;
    let mut r = rng();
    let th = random_theta(&mut r);
    let (kp, kd) = ([0.1; 6], [500.0; 6]);
    type State = ([f64; 3], [f64; 6], [f64; 6], [f64; 6]);
    let states: Vec<State> = (0..L)
        .map(|_| {
            (
                random_attitude(&mut r),
                random_velocity(&mut r),
                random_velocity(&mut r),
                random_velocity(&mut r),
            )
        })
        .collect();
    let soa3 = |f: &dyn Fn(usize) -> [f64; 3]| -> [[f64; L]; 3] {
        std::array::from_fn(|j| std::array::from_fn(|l| f(l)[j]))
    };
    let soa6 = |f: &dyn Fn(usize) -> [f64; 6]| -> [[f64; L]; 6] {
        std::array::from_fn(|j| std::array::from_fn(|l| f(l)[j]))
    };
    let e2 = soa3(&|l| states[l].0);
    let nu = soa6(&|l| states[l].1);
    let nr = soa6(&|l| states[l].2);
    let ar = soa6(&|l| states[l].3);
    let reg = k::controller_regressor_lanes::<L>(&e2, &nu, &nr, &ar);
    // the run-time dispatched path (AVX-512F or AVX2 where the CPU has it), each SIMD
    // copy and the portable loop agree bit for bit
    assert_eq!(
        reg,
        k::controller_regressor_lanes_portable::<L>(&e2, &nu, &nr, &ar)
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked).
            let avx2 = unsafe { k::controller_regressor_lanes_avx2::<L>(&e2, &nu, &nr, &ar) };
            assert_eq!(reg, avx2);
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked).
            let avx512 = unsafe { k::controller_regressor_lanes_avx512::<L>(&e2, &nu, &nr, &ar) };
            assert_eq!(reg, avx512);
        }
    }
    let rot = k::rotation_lanes::<L>(&e2);
    assert_eq!(rot, k::rotation_lanes_portable::<L>(&e2));
    let kp_l: [[f64; L]; 6] = std::array::from_fn(|j| [kp[j]; L]);
    let kd_l: [[f64; L]; 6] = std::array::from_fn(|j| [kd[j]; L]);
    let th_l: [[f64; L]; N_THETA] = std::array::from_fn(|j| [th[j]; L]);
    let js = k::virtual_jacobian_ideal_sym_lanes::<L>(&nu, &kp_l, &kd_l, &th_l);
    for l in 0..L {
        let (e, v, vr, a) = states[l];
        let s = k::controller_regressor(&e, &v, &vr, &a);
        for (j, &(row, col)) in k::CONTROLLER_REGRESSOR_NONZEROS.iter().enumerate() {
            assert_eq!(
                reg[j][l],
                s[row * N_THETA + col],
                "regressor non-zero {j} lane {l}"
            );
        }
        let s = k::rotation(&e);
        for (j, &(row, col)) in k::ROTATION_NONZEROS.iter().enumerate() {
            assert_eq!(
                rot[j][l],
                s[row * 3 + col],
                "rotation non-zero {j} lane {l}"
            );
        }
        let s = k::virtual_jacobian_ideal_sym(&v, &kp, &kd, &th);
        assert_eq!(js.len(), 12);
        for (j, &(row, col)) in k::VIRTUAL_JACOBIAN_IDEAL_SYM_NONZEROS.iter().enumerate() {
            assert_eq!(js[j][l], s[row * 12 + col], "sym J1 non-zero {j} lane {l}");
        }
    }
}

#[test]
fn branch_free_sin_cos_matches_libm() {
    let ulps = |a: f64, b: f64| {
        let m = b.abs().max(f64::MIN_POSITIVE);
        (a - b).abs() / (f64::from_bits(m.to_bits() + 1) - m)
    };
    let mut r = rng();
    let mut worst = 0.0f64;
    let mut worst_ulps = 0.0f64;
    for k in 0..200_000 {
        let x: f64 = match k % 4 {
            0 => r.gen_range(-4.0..4.0),
            1 => r.gen_range(-1e3..1e3),
            2 => r.gen_range(-1e5..1e5),
            _ => (k as f64) * std::f64::consts::FRAC_PI_4 * if k % 8 == 3 { -1.0 } else { 1.0 },
        };
        let (s, c) = k::sin_cos(x);
        worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        if k % 4 != 3 {
            worst_ulps = worst_ulps.max(ulps(s, x.sin())).max(ulps(c, x.cos()));
        }
    }
    assert!(worst <= 4.0 * f64::EPSILON, "max |error| = {worst:e}");
    // relative to libm's result, on the random angles
    assert!(worst_ulps <= 2.0, "max error {worst_ulps} ulp");
    let (s, c) = k::sin_cos(f64::NAN);
    assert!(s.is_nan() && c.is_nan());
    let (s, c) = k::sin_cos(f64::INFINITY);
    assert!(s.is_nan() && c.is_nan());
    assert_eq!(k::sin_cos(0.0), (0.0, 1.0));
}

#[test]
fn the_hand_written_benchmark_baseline_agrees_with_the_generated_closed_loop() {
    // keeps the benchmark comparison honest: both compute the same quantity
    let mut r = rng();
    let (kp, kd) = ([0.1; 6], [500.0; 6]);
    for _ in 0..20 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let x: [f64; 12] = [
            1.0, -2.0, 0.5, e[0], e[1], e[2], v[0], v[1], v[2], v[3], v[4], v[5],
        ];
        let a = k::ideal_closed_loop_rhs(&x, &traj, &kp, &kd, &th);
        let b = auv_benches::ideal_closed_loop_rhs(&x, &traj, &kp, &kd, &th);
        for i in 0..12 {
            assert!(
                (a[i] - b[i]).abs() <= 1e-5 * (1.0 + a[i].abs()),
                "rhs[{i}]: {} vs {}",
                a[i],
                b[i]
            );
        }
        let p = auv_benches::plant_rhs(&[x[0], x[1], x[2], x[3], x[4], x[5]], &v, &v, &th);
        let q = k::plant_rhs(&[x[0], x[1], x[2], x[3], x[4], x[5]], &v, &v, &th);
        for i in 0..12 {
            assert!(
                (p[i] - q[i]).abs() <= 1e-12 * (1.0 + q[i].abs()),
                "plant[{i}]"
            );
        }
    }
}

#[test]
fn both_regressor_benchmark_baselines_agree_with_the_generated_regressor() {
    let mut r = rng();
    for _ in 0..50 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let vr = random_velocity(&mut r);
        let ar = random_velocity(&mut r);
        let g = k::controller_regressor(&e, &v, &vr, &ar);
        let by_hand = auv_benches::controller_regressor(&e, &v, &vr, &ar);
        let by_columns = auv_benches::controller_regressor_by_columns(&e, &v, &vr, &ar);
        for i in 0..6 {
            for j in 0..22 {
                let want = g[i * 22 + j];
                let tol = 1e-12 * (1.0 + want.abs());
                assert!((by_hand[i][j] - want).abs() <= tol, "hand ({i},{j})");
                assert!((by_columns[i][j] - want).abs() <= tol, "columns ({i},{j})");
            }
        }
    }
}

#[test]
fn the_avx_copies_of_the_big_kernels_are_bit_identical_to_the_portable_bodies() {
    // what `k::NAME` runs depends on the CPU; the results must not
    let mut r = rng();
    let (kp, kd) = ([0.2; 6], [100.0; 6]);
    let (gamma, kt, filter) = (GAMMA, K_THETA, FILTER);
    let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    for _ in 0..20 {
        let th = random_theta(&mut r);
        let traj = vehicle::helix(r.gen_range(0.0..100.0));
        let mut x = random_adaptive_state(&mut r);
        x[3..6].copy_from_slice(&random_attitude(&mut r));
        let x12: [f64; 12] = x[..12].try_into().unwrap();
        let portable = [
            bits(&k::ideal_closed_loop_rhs_portable(
                &x12, &traj, &kp, &kd, &th,
            )),
            bits(&k::ideal_closed_loop_jacobian_portable(
                &x12, &traj, &kp, &kd, &th,
            )),
            bits(&k::adaptive_closed_loop_rhs_portable(
                &x, &traj, &kp, &kd, &gamma, &kt, &filter, &th,
            )),
            bits(&k::adaptive_closed_loop_stiff_jacobian_portable(
                &x, &traj, &kp, &kd, &gamma, &kt, &th,
            )),
        ];
        let dispatched = [
            bits(&k::ideal_closed_loop_rhs(&x12, &traj, &kp, &kd, &th)),
            bits(&k::ideal_closed_loop_jacobian(&x12, &traj, &kp, &kd, &th)),
            bits(&k::adaptive_closed_loop_rhs(
                &x, &traj, &kp, &kd, &gamma, &kt, &filter, &th,
            )),
            bits(&k::adaptive_closed_loop_stiff_jacobian(
                &x, &traj, &kp, &kd, &gamma, &kt, &th,
            )),
        ];
        assert_eq!(dispatched, portable);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX (checked).
            let copies = unsafe {
                [
                    bits(&k::ideal_closed_loop_rhs_avx(&x12, &traj, &kp, &kd, &th)),
                    bits(&k::ideal_closed_loop_jacobian_avx(
                        &x12, &traj, &kp, &kd, &th,
                    )),
                    bits(&k::adaptive_closed_loop_rhs_avx(
                        &x, &traj, &kp, &kd, &gamma, &kt, &filter, &th,
                    )),
                    bits(&k::adaptive_closed_loop_stiff_jacobian_avx(
                        &x, &traj, &kp, &kd, &gamma, &kt, &th,
                    )),
                ]
            };
            assert_eq!(copies, portable);
        }
    }
}

#[test]
fn the_matrix_benchmark_baselines_agree_with_the_generated_kernels() {
    let mut r = rng();
    for _ in 0..50 {
        let e = random_attitude(&mut r);
        let v = random_velocity(&mut r);
        let th = random_theta(&mut r);
        let j = auv_benches::jacobian(&e);
        let jg = k::kinematic_jacobian(&e);
        let c = auv_benches::coriolis(&nalgebra::Vector6::from_column_slice(&v), &th);
        let cg = k::coriolis(&v, &th);
        for row in 0..6 {
            for col in 0..6 {
                assert!(
                    (j[(row, col)] - jg[row * 6 + col]).abs() <= 1e-12,
                    "J ({row},{col})"
                );
                assert!(
                    (c[(row, col)] - cg[row * 6 + col]).abs()
                        <= 1e-12 * (1.0 + cg[row * 6 + col].abs()),
                    "C ({row},{col})"
                );
            }
        }
    }
}

#[test]
fn the_interval_kernel_encloses_the_f64_kernel_on_random_boxes() {
    use codegen::Interval;
    let mut r = rng();
    let kp = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    let kd = [500.0, 400.0, 300.0, 200.0, 100.0, 50.0];
    let pts = |x: &[f64]| -> Vec<Interval> { x.iter().map(|&v| Interval::point(v)).collect() };
    let (kpi, kdi) = (pts(&kp), pts(&kd));
    for _ in 0..50 {
        let th = random_theta(&mut r);
        let thi = pts(&th);
        let (c, v) = (random_attitude(&mut r), random_velocity(&mut r));
        let width: f64 = r.gen_range(0.0..0.3);
        let eta_box: [Interval; 3] =
            std::array::from_fn(|i| Interval::new(c[i] - width, c[i] + width));
        let nu_box: [Interval; 6] =
            std::array::from_fn(|i| Interval::new(v[i] - width, v[i] + width));
        let enclosure = k::interval::virtual_jacobian_ideal(
            &eta_box,
            &nu_box,
            &kpi.clone().try_into().unwrap(),
            &kdi.clone().try_into().unwrap(),
            &thi.clone().try_into().unwrap(),
        );
        for _ in 0..20 {
            let e: [f64; 3] = std::array::from_fn(|i| c[i] + width * r.gen_range(-1.0..=1.0));
            let n: [f64; 6] = std::array::from_fn(|i| v[i] + width * r.gen_range(-1.0..=1.0));
            let value = k::virtual_jacobian_ideal(&e, &n, &kp, &kd, &th);
            for (x, iv) in value.iter().zip(&enclosure) {
                // the f64 kernel's own rounding: a few ulp
                let slack = 1e-13 * (1.0 + x.abs());
                assert!(
                    iv.lo - slack <= *x && *x <= iv.hi + slack,
                    "{x} outside {iv:?} at η₂ = {e:?}, v = {n:?}"
                );
            }
        }
        // a point box gives (almost) the point value: the enclosure is not vacuous
        let at = k::interval::virtual_jacobian_ideal(
            &c.map(Interval::point),
            &v.map(Interval::point),
            &kpi.clone().try_into().unwrap(),
            &kdi.clone().try_into().unwrap(),
            &thi.clone().try_into().unwrap(),
        );
        let value = k::virtual_jacobian_ideal(&c, &v, &kp, &kd, &th);
        for (x, iv) in value.iter().zip(&at) {
            assert!(
                iv.hi - iv.lo <= 1e-12 * (1.0 + x.abs()),
                "{iv:?} around {x}"
            );
        }
    }
    // the same through the model table, and the kernels without an interval version refuse
    let m = sim::model::Model::compiled_by_name("remus").unwrap();
    let th = vehicle::Vehicle::default().theta_nominal();
    let got = m
        .eval_kernel_interval(
            KernelId::VirtualJacobianIdeal,
            &[
                (
                    "eta2",
                    &[Interval::ENTIRE, Interval::symmetric(1.3), Interval::ENTIRE],
                ),
                ("nu", &[Interval::symmetric(3.0); 6]),
                ("kp", &kpi),
                ("kd", &kdi),
                ("params", &pts(&th)),
            ],
        )
        .unwrap();
    // J1[(θ row), (ψ̇ from r)]: the entry cos φ / cos θ, at most 1/cos 1.3
    let sec = 1.0 / 1.3f64.cos();
    let entry = got[5 * 12 + 11];
    assert!(
        entry.hi >= sec && entry.hi < sec * (1.0 + 1e-12),
        "{entry:?}"
    );
    // the rotation has one (the certificate's R enclosure), and encloses the identity at 0
    let r = m
        .eval_kernel_interval(KernelId::Rotation, &[("eta2", &[Interval::point(0.0); 3])])
        .unwrap();
    for (k, iv) in r.iter().enumerate() {
        assert!(
            iv.contains(if k % 4 == 0 { 1.0 } else { 0.0 }),
            "{k}: {iv:?}"
        );
    }
    let x = [Interval::point(0.0); 6];
    let err = m
        .eval_kernel_interval(
            KernelId::PlantRhs,
            &[("eta", &x), ("nu", &x), ("tau", &x), ("params", &pts(&th))],
        )
        .unwrap_err();
    assert!(err.to_string().contains("no interval version"), "{err}");
}

/// The region proof's vertex matrices and `M` are enclosed by the generated interval kernels:
/// the f64 kernel's value lies inside every entry's interval (same printed body, every
/// operation rounded outwards), and the intervals are a few ulp wide, not vacuous.
#[test]
fn interval_kernel_vertex_matrices_enclose_the_f64_ones() {
    use codegen::Interval;
    let m = sim::model::Model::compiled_by_name("remus").unwrap();
    let th = vehicle::Vehicle::default().theta_nominal();
    let nt = th.len();
    let pts = |x: &[f64]| -> Vec<Interval> { x.iter().map(|&v| Interval::point(v)).collect() };
    let (kp, kd, kt) = ([0.1; 6], [500.0; 6], vec![1.0; nt]);
    let mut z = vec![0.0; nt * (nt + 1) / 2];
    for i in 0..nt {
        z[m.layout().memory_index(i, i)] = 1e-3 * (i + 1) as f64;
    }
    let check = |name: &str, f: Vec<f64>, e: Vec<Interval>| {
        assert_eq!(f.len(), e.len());
        for (k, (x, iv)) in f.iter().zip(&e).enumerate() {
            assert!(iv.contains(*x), "{name}[{k}]: {x} ∉ {iv:?}");
            assert!(
                iv.hi - iv.lo <= 1e-13 * (1.0 + x.abs()),
                "{name}[{k}]: {iv:?}"
            );
        }
    };
    // one kernel in f64 and in interval arithmetic at the same point
    let both = |id: KernelId, inputs: &[(&'static str, &[f64])]| {
        let name = id.name();
        let f = m.eval_kernel(id, 0.0, inputs).unwrap();
        let boxes: Vec<Vec<Interval>> = inputs.iter().map(|(_, x)| pts(x)).collect();
        let named: Vec<(&'static str, &[Interval])> = inputs
            .iter()
            .zip(&boxes)
            .map(|((n, _), b)| (*n, &b[..]))
            .collect();
        check(name, f, m.eval_kernel_interval(id, &named).unwrap());
    };
    for k in 0..64 {
        let nu: [f64; 6] = std::array::from_fn(|i| if (k >> i) & 1 == 1 { 3.0 } else { 0.0 });
        both(
            KernelId::VirtualJacobianIdealSym,
            &[("nu", &nu), ("kp", &kp), ("kd", &kd), ("params", &th)],
        );
        both(
            KernelId::VirtualJacobianAdaptiveSym,
            &[
                ("nu", &nu),
                ("kp", &kp),
                ("kd", &kd),
                ("k_theta", &kt),
                ("z", &z),
                ("params", &th),
            ],
        );
    }
    let f = m.inertia(&th).unwrap().to_vec();
    check(
        "inertia",
        f,
        m.eval_kernel_interval(KernelId::Inertia, &[("params", &pts(&th))])
            .unwrap(),
    );
}

/// `eval_batch` (the `_lanes` kernels for the batched ones, row by row for the rest) equals
/// `eval` state by state, bit for bit, for every kernel of every compiled model and of the
/// interpreter — with a batch that is not a multiple of the lane count and one argument
/// shared by every state — and refuses inputs of the wrong length.
#[test]
fn batch_evaluation_equals_row_by_row_bit_for_bit() {
    let interpreted = codegen::InterpretedModel::from_model(
        &codegen::Model::from_str(
            generated::embedded_source("models/toy.toml").unwrap(),
            "models/toy.toml",
        )
        .unwrap(),
    )
    .unwrap();
    let tables: Vec<&dyn kernel_api::KernelTable> = generated::MODELS
        .iter()
        .copied()
        .chain(std::iter::once(
            &interpreted as &dyn kernel_api::KernelTable,
        ))
        .collect();
    let n = 2 * kernel_api::table::LANES + 3;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut batched = 0;
    for table in tables {
        for (k, spec) in table.specs().iter().enumerate() {
            // the last argument is shared (one row for every state)
            let inputs: Vec<Vec<f64>> = spec
                .inputs
                .iter()
                .enumerate()
                .map(|(i, (_, len))| {
                    let rows = if i + 1 == spec.inputs.len() { 1 } else { n };
                    (0..rows * len).map(|_| rng.gen_range(-0.4..0.4)).collect()
                })
                .collect();
            let slices: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
            let mut out = vec![f64::NAN; n * spec.outputs];
            table.eval_batch(k, &slices, n, &mut out).unwrap();
            for r in 0..n {
                let row: Vec<&[f64]> = slices
                    .iter()
                    .zip(&spec.inputs)
                    .map(|(x, (_, len))| kernel_api::table::batch_row(x, *len, r))
                    .collect();
                let mut one = vec![0.0; spec.outputs];
                table.eval(k, &row, &mut one).unwrap();
                let got = &out[r * spec.outputs..(r + 1) * spec.outputs];
                assert!(
                    got.iter()
                        .zip(&one)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{}::{} state {r}",
                    table.model_name(),
                    spec.name
                );
            }
            if table.compiled() && codegen::generate::BATCHED.contains(&spec.name.as_str()) {
                batched += 1;
            }
            let mut short = slices.clone();
            short[0] = &inputs[0][..inputs[0].len() - 1];
            assert!(matches!(
                table.eval_batch(k, &short, n, &mut out),
                Err(kernel_api::TableError::Length { .. })
            ));
        }
    }
    assert!(batched >= 3 * 6, "{batched} batched kernels checked");
}
