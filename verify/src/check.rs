//! Model property checks (`auv check --model FILE`): every property the paper's proofs
//! rely on, checked on a model file at run time (parse, derive symbolically, evaluate
//! with the interpreter; nothing is compiled), plus structural identifiability.

use std::path::Path;

use codegen::{Arena, Model, NodeId, Tape};
use kernel_api::KernelId;
use nalgebra::{DMatrix, DVector, SMatrix};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::VerifyError;

/// Outcome of one property.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Property {
    /// Stable identifier (`inertia_spd`, `coriolis_skew`, `damping_psd`,
    /// `rotation_orthogonal`, `euler_rate_inverse`, `linear_in_theta`,
    /// `regressor_identity`, `skew_coupling_cancels`).
    pub id: &'static str,
    /// Short name.
    pub name: String,
    /// Which part of the paper relies on it.
    pub used_by: String,
    /// Whether it holds (a sampled property: whether every sample satisfies it).
    pub passed: bool,
    /// How it was established: a proof, or samples only.
    pub evidence: Evidence,
    /// What was checked and the worst case found.
    pub detail: String,
}

/// How a property was established.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Evidence {
    /// Symbolically, structurally, or by a verified floating-point test: it holds everywhere
    /// it is stated.
    Proved,
    /// On samples only: nothing is known between them (`[sampled]` in the report).
    Sampled,
}

/// A parameter combination that no trajectory can identify.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Unidentifiable {
    /// Unit null vector of the stacked regressor, `(parameter, weight)` with |weight| ≥ 0.05.
    pub combination: Vec<(String, f64)>,
    /// Smallest singular value of the stacked regressor along it (relative to the largest).
    pub relative_singular_value: f64,
    /// Symbolic confirmation, when the generator can state it exactly.
    pub symbolic: Option<String>,
}

/// The full check report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CheckReport {
    /// Model file.
    pub file: String,
    /// Model name.
    pub model: String,
    /// Properties, in order.
    pub properties: Vec<Property>,
    /// Identifiability findings (warnings, not failures).
    pub unidentifiable: Vec<Unidentifiable>,
    /// Rank of the regressor stacked over the samples, and its column count.
    pub regressor_rank: (usize, usize),
    /// Samples used.
    pub samples: usize,
    /// Seed of the sampler.
    pub seed: u64,
}

impl CheckReport {
    /// Whether every property holds.
    pub fn all_passed(&self) -> bool {
        self.properties.iter().all(|p| p.passed)
    }

    /// Human-readable report.
    pub fn to_text(&self) -> String {
        let mut s = format!("model `{}` ({})\n", self.model, self.file);
        for p in &self.properties {
            s.push_str(&format!(
                "  [{}] {}: {}\n",
                match (p.passed, p.evidence) {
                    (false, _) => "FAIL",
                    (true, Evidence::Proved) => "ok",
                    (true, Evidence::Sampled) => "sampled",
                },
                p.name,
                p.detail
            ));
        }
        s.push_str(&format!(
            "  regressor rank {} of {} over {} random states (seed {}; SVD of the column-scaled stacked regressor, tolerance max(rows, cols)·ε·σ_max)\n",
            self.regressor_rank.0, self.regressor_rank.1, self.samples, self.seed
        ));
        for u in &self.unidentifiable {
            let comb: Vec<String> = u
                .combination
                .iter()
                .map(|(n, w)| format!("{w:+.4}·{n}"))
                .collect();
            s.push_str(&format!(
                "  warning: not identifiable by any trajectory: {} (relative singular value {:.1e}){}\n",
                comb.join(" "),
                u.relative_singular_value,
                u.symbolic.as_ref().map(|x| format!("; {x}")).unwrap_or_default()
            ));
        }
        s
    }
}

fn prop(id: &'static str, name: &str, used_by: &str, passed: bool, detail: String) -> Property {
    Property {
        id,
        name: name.into(),
        used_by: used_by.into(),
        passed,
        evidence: Evidence::Proved,
        detail,
    }
}

impl Property {
    /// `holds`, `holds on samples (not proved)` or `FAILS`: the words of reports.
    pub fn outcome(&self) -> &'static str {
        match (self.passed, self.evidence) {
            (false, _) => "FAILS",
            (true, Evidence::Proved) => "holds",
            (true, Evidence::Sampled) => "holds on samples (not proved)",
        }
    }
}

/// A property checked on samples only.
fn sampled(mut p: Property) -> Property {
    p.evidence = Evidence::Sampled;
    p
}

/// Check a model file. Parse errors are returned as `Err`; failed properties are in the report.
pub fn check_model_file(path: &Path) -> Result<CheckReport, VerifyError> {
    let model = Model::from_file(path).map_err(VerifyError::Model)?;
    Ok(check_model(&model, 0))
}

/// Check a model file's text (a compiled model's embedded source, or a file already
/// read); `file` names it in the report and in errors.
pub fn check_model_text(text: &str, file: &str) -> Result<CheckReport, VerifyError> {
    let model = Model::from_str(text, file).map_err(VerifyError::Model)?;
    Ok(check_model(&model, 0))
}

fn attitude_samples(r: &mut ChaCha8Rng, theta_max: f64) -> [f64; 3] {
    loop {
        let e: [f64; 3] = [
            r.gen_range(-3.1..3.1),
            r.gen_range(-theta_max..theta_max),
            r.gen_range(-3.1..3.1),
        ];
        if (e[0] - e[1]).abs() > 1e-3 {
            return e;
        }
    }
}

/// Check a parsed model with a seeded sampler.
pub fn check_model(model: &Model, seed: u64) -> CheckReport {
    let mut a = model.arena.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nt = model.theta.len();
    let mut props = vec![
        inertia_property(model, &a),
        coriolis_property(model, &mut a),
        damping_property(model, &a, &mut rng),
    ];
    props.extend(kinematics_properties(model, &mut a, &mut rng));
    let mut report = CheckReport {
        file: model.file.clone(),
        model: model.name.clone(),
        properties: Vec::new(),
        unidentifiable: Vec::new(),
        regressor_rank: (0, nt),
        samples: 0,
        seed,
    };
    // Linearity in Θ, regressor identity, structure of the symmetric parts.
    match codegen::derive(model) {
        Err(e) => props.push(prop(
            "linear_in_theta",
            "dynamics linear in Θ",
            "eq (22); the adaptive law",
            false,
            e.to_string(),
        )),
        Ok(d) => {
            props.push(prop(
                "linear_in_theta",
                "dynamics linear in Θ",
                "eq (22); the adaptive law",
                true,
                format!("every row of M a + C v + D v + G + τ_c is linear in the {nt} declared parameters and fully parameterized"),
            ));
            let (identity, stacked) = regressor_identity(model, &d, &mut rng);
            props.push(identity);
            props.push(skew_coupling_property(&d, nt));
            if let Some(a) = &model.actuators {
                props.push(actuator_property(model, a));
            }
            // Identifiability.
            let phi = d
                .kernel(KernelId::PlantRegressor)
                .expect("derive emits every kernel");
            let (rank, unident) = identifiability(&stacked, model, &d.arena, &phi.outputs);
            report.unidentifiable = unident;
            report.regressor_rank = (rank, nt);
            report.samples = REGRESSOR_SAMPLES;
        }
    }
    report.properties = props;
    report
}

/// States at which the regressor identity is checked (and the rank is taken).
const REGRESSOR_SAMPLES: usize = 200;

/// `C(v)` skew-symmetric, symbolically (Remark 3.1(2)).
fn coriolis_property(model: &Model, a: &mut Arena) -> Property {
    // C(v) skew-symmetric, symbolically.
    let mut offending = Vec::new();
    for i in 0..6 {
        for j in i..6 {
            let s = a.add(model.coriolis[i * 6 + j], model.coriolis[j * 6 + i]);
            if !a.is_zero(s) {
                offending.push(format!("({i},{j}): C+Cᵀ = {}", a.describe(s)));
            }
        }
    }
    prop(
        "coriolis_skew",
        "C(v) skew-symmetric",
        "Remark 3.1(2); cancellation in eqs (35), (49)",
        offending.is_empty(),
        if offending.is_empty() {
            "C + Cᵀ canonicalises to exact zero in all 36 entries".into()
        } else {
            format!("non-zero entries of C + Cᵀ: {}", offending.join("; "))
        },
    )
}

/// `D(v) ⪰ 0` on the declared box (Remark 3.1(3)): by the vertex argument when `sym D` is
/// affine in `|v_i|` (then exactly at the 64 vertices of the `|v|` box), sampled otherwise.
fn damping_property(model: &Model, a: &Arena, rng: &mut ChaCha8Rng) -> Property {
    let th = &model.theta;
    let th_val = &model.theta_values;
    let vel = model.velocity.clone();
    let vm = model.region.velocity_max;
    let mut inputs: Vec<NodeId> = vel.clone();
    inputs.extend(th);
    let d_tape = Tape::new(a, &inputs, &model.damping).expect("damping depends on v and Θ");
    let affine = codegen::structure::damping_affine_in_abs_velocity(a, model);
    let n_random = if affine.is_ok() { 0 } else { 200 };
    let mut worst = f64::INFINITY;
    let mut worst_at = [0.0; 6];
    let mut all_proved = true;
    for k in 0..(64 + n_random) {
        let v: [f64; 6] = if k < 64 {
            let lo = if affine.is_ok() { 0.0 } else { -1.0 };
            std::array::from_fn(|i| if (k >> i) & 1 == 1 { vm[i] } else { lo * vm[i] })
        } else {
            std::array::from_fn(|i| rng.gen_range(-vm[i]..vm[i]))
        };
        let mut x: Vec<f64> = v.to_vec();
        x.extend(th_val);
        let dv = d_tape.eval(&x);
        let dm = DMatrix::from_fn(6, 6, |i, j| 0.5 * (dv[i * 6 + j] + dv[j * 6 + i]));
        // rigorous lower bound (exact for a diagonal D); None: not provable here
        let lb = crate::verified::lambda_min_lower_bound(&dm);
        let e = lb.unwrap_or_else(|| dm.clone().symmetric_eigenvalues().min());
        all_proved &= lb.is_some_and(|l| l >= 0.0);
        if e < worst {
            worst = e;
            worst_at = v;
        }
    }
    let (passed, how) = match &affine {
        Ok(()) => (
            worst >= 0.0 && all_proved,
            format!(
                "sym D is affine in abs(v_i) (generator), so D ⪰ 0 on the box iff at the 64 vertices of the abs(v) box; smallest eigenvalue there {worst:.6e} at abs(v) = {worst_at:?} ({})",
                if worst < 0.0 {
                    "violated at that vertex"
                } else if all_proved {
                    "proved: exact for a diagonal D, verified Cholesky otherwise"
                } else {
                    "not proved"
                }
            ),
        ),
        Err(e) => (
            worst >= 0.0,
            format!(
                "sampled, not proved (sym D {e}): smallest eigenvalue over 64 sign-pattern vertices and {n_random} random velocities {worst:.6e} at v = {worst_at:?}{}",
                if worst < 0.0 {
                    " (violated at that sample)"
                } else {
                    "; nothing is known between the samples"
                }
            ),
        ),
    };
    let damping = prop(
        "damping_psd",
        "D(v) positive semidefinite on the box",
        "Remark 3.1(3); eqs (36), (50)",
        passed,
        how,
    );
    if affine.is_ok() {
        damping
    } else {
        sampled(damping)
    }
}

/// `R` orthogonal with `det R = 1`, and the declared `T⁻¹` inverts `T`: on 500 sampled
/// attitudes.
fn kinematics_properties(model: &Model, a: &mut Arena, rng: &mut ChaCha8Rng) -> [Property; 2] {
    let att = model.attitude().to_vec();
    let r_tape = Tape::new(a, &att, &model.rotation).expect("R depends on η₂");
    let mut t_prod = Vec::new();
    for i in 0..3 {
        for j in 0..3 {
            let terms: Vec<NodeId> = (0..3)
                .map(|k| {
                    a.mul(
                        model.euler_rate[i * 3 + k],
                        model.euler_rate_inverse[k * 3 + j],
                    )
                })
                .collect();
            t_prod.push(a.sum(&terms));
        }
    }
    let t_tape = Tape::new(a, &att, &t_prod).expect("T depends on η₂");
    let (mut orth, mut det_err, mut tinv_err) = (0.0f64, 0.0f64, 0.0f64);
    let mut orth_at = [0.0; 3];
    for _ in 0..500 {
        let e = attitude_samples(rng, model.region.theta_max);
        let r = r_tape.eval(&e);
        let rm = SMatrix::<f64, 3, 3>::from_fn(|i, j| r[i * 3 + j]);
        let o = (rm.transpose() * rm - SMatrix::<f64, 3, 3>::identity())
            .abs()
            .max();
        if o > orth {
            orth = o;
            orth_at = e;
        }
        det_err = det_err.max((rm.determinant() - 1.0).abs());
        let tp = t_tape.eval(&e);
        for (k, v) in tp.iter().enumerate() {
            tinv_err = tinv_err.max((v - if k % 4 == 0 { 1.0 } else { 0.0 }).abs());
        }
    }
    let orthogonal = sampled(prop(
        "rotation_orthogonal",
        "R orthogonal with det R = 1",
        "eq (14); J⁻¹ = blockdiag(Rᵀ, T⁻¹); Φ_c of eq (21)",
        orth < 1e-12 && det_err < 1e-12,
        format!(
            "over 500 attitudes with φ ≠ θ: max |RᵀR − I| = {orth:.3e} (at η₂ = {orth_at:.3?}), max |det R − 1| = {det_err:.3e}"
        ),
    ));
    let inverse = sampled(prop(
        "euler_rate_inverse",
        "declared T⁻¹ inverts T",
        "eq (15); reference velocity eq (29)",
        tinv_err < 1e-12,
        format!("over 500 attitudes: max |T T⁻¹ − I| = {tinv_err:.3e}"),
    ));
    [orthogonal, inverse]
}

/// The regressor identity `Φ(η₂,v,a)Θ = M a + C v + D v + g + τ_c` on sampled states
/// (evaluated with the interpreter), and the stacked regressor of those states (for the
/// rank).
fn regressor_identity(
    model: &Model,
    d: &codegen::Derived,
    rng: &mut ChaCha8Rng,
) -> (Property, DMatrix<f64>) {
    let th = &model.theta;
    let th_val = &model.theta_values;
    let att = model.attitude().to_vec();
    let vel = model.velocity.clone();
    let phi = d
        .kernel(KernelId::PlantRegressor)
        .expect("derive emits every kernel");
    let acc = phi.inputs[2].symbols.clone();
    // the derived arena extends the model's, so model node ids stay valid in it
    let mut a = d.arena.clone();
    let ma = mat_vec(&mut a, &model.inertia, &acc);
    let cv = mat_vec(&mut a, &model.coriolis, &vel);
    let dv = mat_vec(&mut a, &model.damping, &vel);
    let mut direct = Vec::new();
    for i in 0..6 {
        direct.push(a.sum(&[
            ma[i],
            cv[i],
            dv[i],
            model.restoring[i],
            model.disturbance[i],
        ]));
    }
    let mut ins: Vec<NodeId> = att.clone();
    ins.extend(&vel);
    ins.extend(&acc);
    let phi_tape = Tape::new(&d.arena, &ins, &phi.outputs).expect("regressor inputs");
    let mut ins2 = ins.clone();
    ins2.extend(th);
    let dir_tape = Tape::new(&a, &ins2, &direct).expect("dynamics inputs");
    let nt = th.len();
    let mut ident_err = 0.0f64;
    let samples = REGRESSOR_SAMPLES;
    let mut stacked = DMatrix::<f64>::zeros(6 * samples, nt);
    for k in 0..samples {
        let e = attitude_samples(rng, model.region.theta_max);
        let mut x: Vec<f64> = e.to_vec();
        x.extend((0..12).map(|_| rng.gen_range(-2.0..2.0)));
        let p = phi_tape.eval(&x);
        let mut x2 = x.clone();
        x2.extend(th_val);
        let dvv = dir_tape.eval(&x2);
        for i in 0..6 {
            let lhs: f64 = (0..nt).map(|j| p[i * nt + j] * th_val[j]).sum();
            ident_err = ident_err.max((lhs - dvv[i]).abs() / (1.0 + dvv[i].abs()));
            for j in 0..nt {
                stacked[(6 * k + i, j)] = p[i * nt + j];
            }
        }
    }
    let identity = sampled(prop(
        "regressor_identity",
        "regressor identity Φ(η₂,v,a)Θ = M a + C v + D v + G + τ_c",
        "eqs (22)-(25)",
        ident_err < 1e-12,
        format!("largest relative difference over {samples} random states: {ident_err:.3e}"),
    ));
    (identity, stacked)
}

/// Skew coupling cancels in the symmetric parts: every off-diagonal block of `sym(J1)`,
/// `sym(J2)` structurally zero (`J` against `−Jᵀ`, `Φ` against `−Φᵀ`; eqs (36), (50)).
fn skew_coupling_property(d: &codegen::Derived, nt: usize) -> Property {
    let kernel = |id: KernelId| d.kernel(id).expect("derive emits every kernel");
    let off_nonzero = |id: KernelId, n: usize, blocks: &[usize]| -> Vec<String> {
        codegen::structure::off_block_nonzeros(&d.arena, &kernel(id).outputs, n, blocks)
            .iter()
            .map(|(i, j)| format!("({i},{j})"))
            .collect()
    };
    let b1 = off_nonzero(KernelId::VirtualJacobianIdealSym, 12, &[6]);
    let b2 = off_nonzero(KernelId::VirtualJacobianAdaptiveSym, 12 + nt, &[6, 12]);
    prop(
        "skew_coupling_cancels",
        "skew coupling cancels in the symmetric parts",
        "eqs (36), (50); Theorem 2.2",
        b1.is_empty() && b2.is_empty(),
        if b1.is_empty() && b2.is_empty() {
            "every off-diagonal block of sym(J1) and sym(J2) is structurally zero in the generated code".into()
        } else {
            format!("structural non-zeros off the diagonal blocks: J1s {b1:?}, J2s {b2:?}")
        },
    )
}

/// `M` symmetric positive definite (Remark 3.1(1)), proved: symbolic symmetry, and a
/// verified lower bound on `λ_min` of the f64 `M` at the nominal Θ less how far the exact
/// `M` can lie from it (interval evaluation of the same expressions, Frobenius norm).
fn inertia_property(model: &Model, a: &Arena) -> Property {
    let (th, th_val) = (&model.theta, &model.theta_values);
    let m_sym =
        (0..6).all(|i| (0..6).all(|j| model.inertia[i * 6 + j] == model.inertia[j * 6 + i]));
    let m_tape = Tape::new(a, th, &model.inertia).expect("inertia depends on Θ only");
    let mv = m_tape.eval(th_val);
    let m_mat = SMatrix::<f64, 6, 6>::from_fn(|i, j| mv[i * 6 + j]);
    let m_min = m_mat.symmetric_eigenvalues().min();
    let points: Vec<kernel_api::Interval> = th_val
        .iter()
        .map(|&v| kernel_api::Interval::point(v))
        .collect();
    let m_radius = crate::certify::enclosure_radius(&mv, &m_tape.eval_interval(&points));
    let m_dm = DMatrix::from_fn(6, 6, |i, j| mv[i * 6 + j]);
    let m_lb = crate::verified::lambda_min_lower_bound(&m_dm).map(|l| l - m_radius);
    prop(
        "inertia_spd",
        "M symmetric positive definite",
        "Remark 3.1(1); the metrics M1, M2",
        m_sym && m_lb.is_some_and(|l| l > 0.0),
        format!(
            "symbolically symmetric: {m_sym}; smallest eigenvalue at the nominal Θ: {m_min:.6e} (proved ≥ {})",
            m_lb.map_or("nothing".to_string(), |l| format!("{l:.6e}"))
        ),
    )
}

fn mat_vec(a: &mut Arena, m: &[NodeId], v: &[NodeId]) -> Vec<NodeId> {
    (0..6)
        .map(|i| {
            let p: Vec<NodeId> = (0..6).map(|j| a.mul(m[i * 6 + j], v[j])).collect();
            a.sum(&p)
        })
        .collect()
}

/// The actuators: the loader has already refused a configuration of rank below 6; this
/// reports the allocation's authority along each body axis before any actuator saturates.
fn actuator_property(model: &Model, a: &kernel_api::Actuators) -> Property {
    let (rank, pivot) = codegen::actuators::numerical_rank(&a.configuration, 6, a.count);
    match sim::allocation::Allocation::new(a, &model.file) {
        Ok(alloc) => {
            let auth = alloc.axis_authority();
            prop(
                "actuators_span_6dof",
                "actuators span the 6 degrees of freedom",
                "thrust allocation (weighted pseudo-inverse, then saturation)",
                rank == 6,
                format!(
                    "{} actuators, T has rank {rank} (smallest pivot {pivot:.3e}); largest |τ| along X Y Z K M N before a thruster saturates: {}",
                    a.count,
                    auth.iter()
                        .map(|x| format!("{x:.2}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        }
        Err(e) => prop(
            "actuators_span_6dof",
            "actuators span the 6 degrees of freedom",
            "thrust allocation (weighted pseudo-inverse, then saturation)",
            false,
            e.to_string(),
        ),
    }
}

/// Groups of parameters whose regressor columns are proportional for every state:
/// `column(member) = ratio · column(reference)`, so only `reference + Σ ratio·member`
/// enters the dynamics.
fn proportional_groups(
    pairs: &[(usize, usize, f64)],
    nt: usize,
) -> Vec<(usize, Vec<(usize, f64)>)> {
    // ratio[j] relative to the group's reference (its lowest index), by breadth-first search
    let mut ratio: Vec<Option<(usize, f64)>> = vec![None; nt];
    let mut groups = Vec::new();
    for root in 0..nt {
        if ratio[root].is_some() || !pairs.iter().any(|p| p.0 == root || p.1 == root) {
            continue;
        }
        ratio[root] = Some((root, 1.0));
        let mut queue = vec![root];
        let mut members = Vec::new();
        while let Some(x) = queue.pop() {
            let rx = ratio[x].map_or(1.0, |r| r.1);
            for &(j, k, c) in pairs {
                // column j = c · column k
                let (other, r) = if j == x {
                    (k, rx / c)
                } else if k == x {
                    (j, rx * c)
                } else {
                    continue;
                };
                if ratio[other].is_none() {
                    ratio[other] = Some((root, r));
                    members.push((other, r));
                    queue.push(other);
                }
            }
        }
        members.sort_by_key(|m| m.0);
        groups.push((root, members));
    }
    groups
}

fn unit_combination(model: &Model, w: &[f64]) -> Vec<(String, f64)> {
    let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
    let big = (0..w.len())
        .max_by(|&x, &y| w[x].abs().total_cmp(&w[y].abs()))
        .unwrap_or(0);
    let sign = if w[big] < 0.0 { -1.0 } else { 1.0 };
    let mut comb: Vec<(String, f64)> = (0..w.len())
        .filter(|&j| (w[j] / norm).abs() >= 0.05)
        .map(|j| (model.theta_names[j].clone(), sign * w[j] / norm))
        .collect();
    comb.sort_by(|x, y| y.1.abs().total_cmp(&x.1.abs()));
    comb
}

/// Null space of the stacked regressor: first the directions proved symbolically
/// (proportional columns, named as the one identifiable combination of each group), then
/// whatever the SVD finds beyond them (numerical, with its relative singular value).
fn identifiability(
    stacked: &DMatrix<f64>,
    model: &Model,
    arena: &Arena,
    phi: &[NodeId],
) -> (usize, Vec<Unidentifiable>) {
    let nt = model.theta.len();
    // column scaling so that the rank test is not fooled by units
    let scale: Vec<f64> = (0..nt)
        .map(|j| stacked.column(j).norm().max(1e-300))
        .collect();
    let normed = DMatrix::from_fn(stacked.nrows(), nt, |i, j| stacked[(i, j)] / scale[j]);
    let (rank, v) = crate::verified::numerical_rank(&normed);
    let pairs = codegen::structure::proportional_columns(arena, phi, nt);
    let names = &model.theta_names;
    let mut out = Vec::new();
    // symbolic: one null direction per non-reference member, e_member − ratio·e_reference
    let mut symbolic_dirs: Vec<Vec<f64>> = Vec::new();
    for (root, members) in proportional_groups(&pairs, nt) {
        let combination = std::iter::once(names[root].clone())
            .chain(members.iter().map(|&(j, r)| {
                if r == 1.0 {
                    names[j].clone()
                } else {
                    format!("{r}·{}", names[j])
                }
            }))
            .collect::<Vec<_>>()
            .join(" + ");
        for &(j, r) in &members {
            let mut w = vec![0.0; nt];
            w[j] = 1.0;
            w[root] = -r;
            let rel = (0..stacked.nrows())
                .map(|i| (stacked[(i, j)] - r * stacked[(i, root)]).abs())
                .fold(0.0f64, f64::max)
                / rank.sigma_max.max(1e-300);
            out.push(Unidentifiable {
                combination: unit_combination(model, &w),
                relative_singular_value: rel,
                symbolic: Some(format!(
                    "confirmed symbolically: the regressor column of `{}` equals {r} times that of `{}` for every state, so only `{combination}` enters the dynamics",
                    names[j], names[root]
                )),
            });
            symbolic_dirs.push((0..nt).map(|i| w[i] * scale[i]).collect());
        }
    }
    // numerical: the SVD null space with the symbolic directions projected out (the left
    // singular vectors of the projected basis with singular value ≈ 1 span what is left)
    let d = nt - rank.rank;
    if d > 0 {
        let null = DMatrix::from_fn(nt, d, |i, k| v[(i, rank.rank + k)]);
        let mut projected = null.clone();
        for x in &symbolic_dirs {
            let x = DVector::from_column_slice(x).normalize();
            let xt_null = x.transpose() * &projected;
            projected -= &x * xt_null;
        }
        // re-orthogonalise against several symbolic directions at once
        let svd = projected.svd(true, false);
        if let Some(u) = svd.u {
            for (k, &sv) in svd.singular_values.iter().enumerate() {
                if sv < 0.5 {
                    continue;
                }
                let x = u.column(k);
                let residual = (&normed * x).norm() / rank.sigma_max.max(1e-300);
                let w: Vec<f64> = (0..nt).map(|j| x[j] / scale[j]).collect();
                out.push(Unidentifiable {
                    combination: unit_combination(model, &w),
                    relative_singular_value: residual,
                    symbolic: None,
                });
            }
        }
    }
    (rank.rank, out)
}
