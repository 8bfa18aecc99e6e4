//! Actuated models (`[model] kind = "actuated"`): vehicles whose inputs are not body
//! forces but actuator settings (fin angles, propeller speed), entering the dynamics
//! through expressions that need not be affine in them — the torpedo AUVs of
//! `docs/remus100.md`. The file states the physics; this module builds the right-hand side
//!
//! `η̇ = [R(η₂) ν₁; T(η₂) ν₂]`,
//! `ν̇ = ν̇_c + M⁻¹ (τ(η, ν, u) − C(ν_r) ν_r − D(ν_r) ν_r − g(η))`
//!
//! symbolically, with `u` the inputs *after* their limits (the clamps belong to the
//! actuator model, applied by the simulator, not inside the right-hand side), and its exact
//! Jacobians in the state and in `u`. Rules at the kinks (tested in `docs/remus100.md`'s
//! terms): `d|x| = sign(x) dx` with `sign(0) = 0`, so `d(|x| x) = 2|x| dx` holds at 0 too;
//! `max(x, 0)`, written `(x + |x|)/2`, has derivative `1/2` at 0, the mean of its one-sided
//! derivatives; `sqrt` and `atan2` are not differentiable where their argument is 0, and
//! the Jacobian there is not finite (NaN or ∞), never a made-up number.

use std::collections::{BTreeMap, HashMap};

use serde::Deserialize;
use toml::Spanned;

use super::{
    Ctx, Identified, ModelError, RawIdentified, RawInertia, RawKinematics, RawRestoring, RawStates,
    SExpr, check_free, declare_states, identified_parameters, inertia_parts, inertia_total,
    is_identifier, names_list, numeric_parameters, parse_cell, parse_kinematics, parse_matrix,
    parse_restoring, parse_vector, resolve_table, sha256_hex,
};
use crate::expr::{Arena, NodeId};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeta {
    name: Spanned<String>,
    kind: Spanned<String>,
    #[serde(default)]
    description: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInputs {
    names: Spanned<Vec<Spanned<String>>>,
    /// `[min, max]` per input, expressions of the numeric parameters.
    limits: Spanned<Vec<Vec<SExpr>>>,
    /// First-order lag of each input [s] (0: none).
    time_constants: Spanned<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoriolis {
    /// `C(M_RB, ν_r) + C(M_A, ν_r)` by the cross-product formula.
    derived: bool,
    /// Entries of `C(M_A, ν_r)` set to zero (1-based `[row, column]`).
    #[serde(default)]
    added_mass_zero: Vec<[usize; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDynamics {
    inertia: Spanned<RawInertia>,
    /// `ν_r`, the velocity relative to the water.
    relative_velocity: Spanned<Vec<SExpr>>,
    /// `ν̇_c`, the rate of the current's body-frame velocity.
    current_acceleration: Spanned<Vec<SExpr>>,
    coriolis: Spanned<RawCoriolis>,
    /// `D(ν_r)`.
    damping: Spanned<super::RawMatrix>,
    restoring: Spanned<RawRestoring>,
    /// `τ(η, ν, u)`: every other generalised force (inputs, lift, cross-flow drag).
    forces: Spanned<Vec<SExpr>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    model: RawMeta,
    states: RawStates,
    inputs: RawInputs,
    parameters: BTreeMap<String, SExpr>,
    #[serde(default)]
    identified: Option<RawIdentified>,
    #[serde(default)]
    definitions: BTreeMap<String, SExpr>,
    kinematics: RawKinematics,
    dynamics: RawDynamics,
}

/// A parsed actuated model: its symbols and right-hand side.
#[derive(Clone, Debug)]
pub struct ActuatedModel {
    /// Model name (a lower-case identifier).
    pub name: String,
    /// SHA-256 of the file's bytes.
    pub source_sha256: String,
    /// Free text.
    pub description: String,
    /// File it came from.
    pub file: String,
    /// The arena.
    pub arena: Arena,
    /// `η` symbols.
    pub position: Vec<NodeId>,
    /// `ν` symbols (earth-relative body velocity).
    pub velocity: Vec<NodeId>,
    /// The twelve state names (`η` then `ν`), as the file declares them.
    pub state_names: Vec<String>,
    /// Input symbols `u` (after the limits).
    pub inputs: Vec<NodeId>,
    /// Input names.
    pub input_names: Vec<String>,
    /// `[min, max]` of each input.
    pub input_limits: Vec<[f64; 2]>,
    /// First-order lag of each input [s] (0: none).
    pub input_time_constants: Vec<f64>,
    /// Parameters kept as symbols (`[identified] parameters`), a kernel's `params`.
    pub theta: Vec<NodeId>,
    /// Their names.
    pub theta_names: Vec<String>,
    /// Their nominal values.
    pub theta_values: Vec<f64>,
    /// Every numeric parameter's value.
    pub parameters: BTreeMap<String, f64>,
    /// `M`, row-major 6×6 (constant).
    pub inertia: Vec<NodeId>,
    /// `[η̇; ν̇]`, twelve expressions.
    pub rhs: Vec<NodeId>,
    /// `ν_r`, `C(ν_r)` and `D(ν_r)` as the right-hand side uses them (of `η`, `ν`, `u`, `Θ`).
    pub terms: Terms,
}

/// The kernels of an actuated model: the right-hand side and its Jacobians.
#[derive(Clone, Debug)]
pub struct ActuatedKernels {
    /// `plant_rhs_actuated(η, ν, u, Θ)`: `[η̇; ν̇]` (12).
    pub rhs: Vec<NodeId>,
    /// `∂[η̇; ν̇]/∂[η; ν]`, row-major 12×12.
    pub state_jacobian: Vec<NodeId>,
    /// `∂[η̇; ν̇]/∂u`, row-major 12×(number of inputs).
    pub input_jacobian: Vec<NodeId>,
    /// The kernels' inputs, in order: `η`, `ν`, `u`, `Θ`.
    pub arguments: Vec<NodeId>,
}

impl ActuatedModel {
    /// Whether model text declares `[model] kind = "actuated"`.
    pub fn is_actuated(text: &str) -> bool {
        text.parse::<toml::Table>().is_ok_and(|t| {
            t.get("model")
                .and_then(|m| m.get("kind"))
                .and_then(|k| k.as_str())
                == Some("actuated")
        })
    }

    /// Parse model text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<ActuatedModel, ModelError> {
        let ctx = Ctx { file, text };
        let raw: RawModel = toml::from_str(text).map_err(|e| ctx.toml_err(e))?;
        let name = meta_name(&ctx, &raw.model)?;
        let mut arena = Arena::new();
        let mut scope: HashMap<String, NodeId> = HashMap::new();
        let (position, velocity) = declare_states(&ctx, &raw.states, &mut arena, &mut scope)?;
        let parameters = numeric_parameters(&ctx, &raw.parameters, &mut arena, &scope)?;
        let Identified {
            names: theta_names,
            symbols: theta,
            values: theta_values,
        } = match &raw.identified {
            Some(i) => identified_parameters(&ctx, i, &parameters, &mut arena)?,
            None => Identified {
                names: Vec::new(),
                symbols: Vec::new(),
                values: Vec::new(),
            },
        };
        for (pname, &value) in &parameters {
            let node = match theta_names.iter().position(|n| n == pname) {
                Some(i) => theta[i],
                None => arena.constant(value),
            };
            scope.insert(pname.clone(), node);
        }
        let inputs = declare_inputs(&ctx, &raw.inputs, &mut arena, &mut scope)?;
        resolve_table(
            &ctx,
            "definitions",
            &raw.definitions,
            &mut arena,
            &mut scope,
        )?;
        let attitude = position[3..6].to_vec();
        let [rotation, euler_rate, _] =
            parse_kinematics(&ctx, &raw.kinematics, &mut arena, &scope, &attitude)?;
        let symbols: Vec<NodeId> = position
            .iter()
            .chain(&velocity)
            .chain(&inputs.symbols)
            .chain(&theta)
            .copied()
            .collect();
        let dynamics = Dynamics {
            rotation: &rotation,
            symbols: &symbols,
        };
        let (inertia, nu_dot, terms) = dynamics.parse(&ctx, &raw.dynamics, &mut arena, &scope)?;
        let eta_dot = kinematics(&mut arena, &rotation, &euler_rate, &velocity);
        Ok(ActuatedModel {
            name,
            source_sha256: sha256_hex(text.as_bytes()),
            description: raw.model.description.clone(),
            file: file.to_string(),
            arena,
            state_names: raw
                .states
                .position
                .get_ref()
                .iter()
                .chain(raw.states.velocity.get_ref())
                .map(|s| s.get_ref().clone())
                .collect(),
            position,
            velocity,
            inputs: inputs.symbols,
            input_names: inputs.names,
            input_limits: inputs.limits,
            input_time_constants: inputs.time_constants,
            theta,
            theta_names,
            theta_values,
            parameters,
            inertia,
            terms,
            rhs: eta_dot.into_iter().chain(nu_dot).collect(),
        })
    }

    /// The right-hand side and its Jacobians, differentiated symbolically.
    pub fn kernels(&mut self) -> ActuatedKernels {
        let state: Vec<NodeId> = self
            .position
            .iter()
            .chain(&self.velocity)
            .copied()
            .collect();
        let rhs = self.rhs.clone();
        let state_jacobian = self.arena.jacobian(&rhs, &state);
        let input_jacobian = self.arena.jacobian(&rhs, &self.inputs.clone());
        let arguments = state
            .iter()
            .chain(&self.inputs)
            .chain(&self.theta)
            .copied()
            .collect();
        ActuatedKernels {
            rhs,
            state_jacobian,
            input_jacobian,
            arguments,
        }
    }
}

/// `[model]`: a lower-case identifier name and `kind = "actuated"`.
fn meta_name(ctx: &Ctx, meta: &RawMeta) -> Result<String, ModelError> {
    if meta.kind.get_ref() != "actuated" {
        return Err(ctx.err(
            Some(meta.kind.span()),
            "model.kind",
            format!("`{}`: expected \"actuated\"", meta.kind.get_ref()),
        ));
    }
    let name = meta.name.get_ref().clone();
    if !is_identifier(&name) || name.chars().any(|c| c.is_ascii_uppercase()) {
        return Err(ctx.err(
            Some(meta.name.span()),
            "model.name",
            "must be a lower-case identifier",
        ));
    }
    Ok(name)
}

/// `[inputs]`, read.
struct Inputs {
    names: Vec<String>,
    symbols: Vec<NodeId>,
    limits: Vec<[f64; 2]>,
    time_constants: Vec<f64>,
}

/// `[inputs]`: names (in scope from here on), numeric limits `min < max`, lags ≥ 0.
fn declare_inputs(
    ctx: &Ctx,
    raw: &RawInputs,
    arena: &mut Arena,
    scope: &mut HashMap<String, NodeId>,
) -> Result<Inputs, ModelError> {
    let names = names_list(ctx, "inputs.names", &raw.names, None)?;
    let n = names.len();
    if n == 0 {
        return Err(ctx.err(
            Some(raw.names.span()),
            "inputs.names",
            "declare at least one input",
        ));
    }
    let mut limits = Vec::with_capacity(n);
    let rows = raw.limits.get_ref();
    if rows.len() != n || rows.iter().any(|r| r.len() != 2) {
        return Err(ctx.err(
            Some(raw.limits.span()),
            "inputs.limits",
            format!("expected {n} pairs [min, max], one per input"),
        ));
    }
    for (i, row) in rows.iter().enumerate() {
        let mut pair = [0.0; 2];
        for (j, c) in row.iter().enumerate() {
            let field = format!("inputs.limits[{i}][{j}]");
            let node = parse_cell(ctx, &field, c, arena, scope)?;
            pair[j] = match arena.as_const(node) {
                Some(x) if x.is_finite() => x,
                _ => return Err(ctx.err(Some(c.span()), field, "must be a finite number")),
            };
        }
        if !(pair[0] <= 0.0 && 0.0 <= pair[1] && pair[0] < pair[1]) {
            return Err(ctx.err(
                Some(raw.limits.span()),
                format!("inputs.limits[{i}]"),
                format!(
                    "[{}, {}]: need min < max with 0 (the input at rest) inside, e.g. a fin's [-δ_max, δ_max] with δ_max > 0",
                    pair[0], pair[1]
                ),
            ));
        }
        limits.push(pair);
    }
    let tc = raw.time_constants.get_ref();
    if tc.len() != n || tc.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
        return Err(ctx.err(
            Some(raw.time_constants.span()),
            "inputs.time_constants",
            format!("expected {n} finite numbers ≥ 0, one per input"),
        ));
    }
    let mut symbols = Vec::with_capacity(n);
    for (i, name) in names.iter().enumerate() {
        if scope.contains_key(name) {
            return Err(ctx.err(
                Some(raw.names.span()),
                format!("inputs.names[{i}]"),
                format!("`{name}` is already a state or parameter name"),
            ));
        }
        let s = arena.symbol(name);
        scope.insert(name.clone(), s);
        symbols.push(s);
    }
    Ok(Inputs {
        names,
        symbols,
        limits,
        time_constants: tc.clone(),
    })
}

/// `[η̇₁; η̇₂] = [R ν₁; T ν₂]`.
fn kinematics(
    arena: &mut Arena,
    rotation: &[NodeId],
    euler_rate: &[NodeId],
    velocity: &[NodeId],
) -> Vec<NodeId> {
    let mut out = Vec::with_capacity(6);
    for (m, v) in [(rotation, &velocity[0..3]), (euler_rate, &velocity[3..6])] {
        for i in 0..3 {
            let terms: Vec<NodeId> = (0..3).map(|j| arena.mul(m[i * 3 + j], v[j])).collect();
            out.push(arena.sum(&terms));
        }
    }
    out
}

/// The terms of `ν̇` that `auv check` examines (docs/remus100.md, "Checks").
#[derive(Clone, Debug)]
pub struct Terms {
    /// `ν_r = ν − ν_c` (6).
    pub relative_velocity: Vec<NodeId>,
    /// `C(ν_r)`, row-major 6×6, the zeroed added-mass entries included.
    pub coriolis: Vec<NodeId>,
    /// `D(ν_r)`, row-major 6×6.
    pub damping: Vec<NodeId>,
}

/// What `[dynamics]` may refer to.
struct Dynamics<'a> {
    rotation: &'a [NodeId],
    /// Every symbol an expression may contain: `η`, `ν`, `u`, `Θ`.
    symbols: &'a [NodeId],
}

impl Dynamics<'_> {
    /// `M` (constant) and `ν̇ = ν̇_c + M⁻¹ (τ − C(ν_r) ν_r − D(ν_r) ν_r − g(η))`.
    fn parse(
        &self,
        ctx: &Ctx,
        dy: &RawDynamics,
        arena: &mut Arena,
        scope: &HashMap<String, NodeId>,
    ) -> Result<(Vec<NodeId>, Vec<NodeId>, Terms), ModelError> {
        let (base, added) = inertia_parts(ctx, &dy.inertia, arena, scope)?;
        let inertia = inertia_total(arena, &base, added.as_deref());
        check_free(
            ctx,
            arena,
            "dynamics.inertia",
            dy.inertia.span(),
            &inertia,
            &[],
        )?;
        let vector = |arena: &mut Arena, field: &str, v: &Spanned<Vec<SExpr>>| {
            let e = parse_vector(ctx, field, v, 6, arena, scope)?;
            check_free(ctx, arena, field, v.span(), &e, self.symbols)?;
            Ok::<_, ModelError>(e)
        };
        let nu_r = vector(arena, "dynamics.relative_velocity", &dy.relative_velocity)?;
        let nu_c_dot = vector(
            arena,
            "dynamics.current_acceleration",
            &dy.current_acceleration,
        )?;
        let forces = vector(arena, "dynamics.forces", &dy.forces)?;
        let coriolis = self.coriolis(ctx, dy, &base, added.as_deref(), &nu_r, arena)?;
        let damping = parse_matrix(ctx, "dynamics.damping", &dy.damping, 6, arena, scope)?;
        check_free(
            ctx,
            arena,
            "dynamics.damping",
            dy.damping.span(),
            &damping,
            self.symbols,
        )?;
        let restoring = parse_restoring(ctx, &dy.restoring, self.rotation, arena, scope)?;
        check_free(
            ctx,
            arena,
            "dynamics.restoring",
            dy.restoring.span(),
            &restoring,
            self.symbols,
        )?;
        let m_inv = crate::rigid_body::symmetric_inverse(arena, &inertia, 6);
        let mut net = Vec::with_capacity(6);
        for i in 0..6 {
            let mut terms = vec![forces[i]];
            for j in 0..6 {
                let c = arena.mul(coriolis[i * 6 + j], nu_r[j]);
                let d = arena.mul(damping[i * 6 + j], nu_r[j]);
                terms.push(arena.neg(c));
                terms.push(arena.neg(d));
            }
            terms.push(arena.neg(restoring[i]));
            net.push(arena.sum(&terms));
        }
        let nu_dot = (0..6)
            .map(|i| {
                let mut terms: Vec<NodeId> = (0..6)
                    .map(|j| arena.mul(m_inv[i * 6 + j], net[j]))
                    .collect();
                terms.push(nu_c_dot[i]);
                arena.sum(&terms)
            })
            .collect();
        let terms = Terms {
            relative_velocity: nu_r,
            coriolis,
            damping,
        };
        Ok((inertia, nu_dot, terms))
    }

    /// `C(M_RB, ν_r) + C(M_A, ν_r)` with the listed entries of the added-mass part zeroed.
    fn coriolis(
        &self,
        ctx: &Ctx,
        dy: &RawDynamics,
        base: &[NodeId],
        added: Option<&[NodeId]>,
        nu_r: &[NodeId],
        arena: &mut Arena,
    ) -> Result<Vec<NodeId>, ModelError> {
        let raw = dy.coriolis.get_ref();
        let span = Some(dy.coriolis.span());
        if !raw.derived {
            let message = "only `derived = true` (C from M by the cross-product formula)";
            return Err(ctx.err(span, "dynamics.coriolis.derived", message));
        }
        let mut c = crate::rigid_body::coriolis_from_inertia(arena, base, nu_r);
        let Some(ma) = added else {
            if raw.added_mass_zero.is_empty() {
                return Ok(c);
            }
            let message = "zeroing entries of C_A needs `added_mass` in `dynamics.inertia`";
            return Err(ctx.err(span, "dynamics.coriolis.added_mass_zero", message));
        };
        let mut ca = crate::rigid_body::coriolis_from_inertia(arena, ma, nu_r);
        let zero = arena.zero();
        for (k, [i, j]) in raw.added_mass_zero.iter().enumerate() {
            if !(1..=6).contains(i) || !(1..=6).contains(j) {
                let field = format!("dynamics.coriolis.added_mass_zero[{k}]");
                return Err(ctx.err(span, field, "entries are [row, column], each 1 to 6"));
            }
            ca[(i - 1) * 6 + (j - 1)] = zero;
        }
        for (x, y) in c.iter_mut().zip(ca) {
            *x = arena.add(*x, y);
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Tape;

    const REMUS100: &str = include_str!("../../../models/remus100.toml");

    fn remus100() -> ActuatedModel {
        ActuatedModel::from_str(REMUS100, "models/remus100.toml").unwrap()
    }

    /// `[η, ν, u, Θ]` at a turning, diving state with the current on.
    fn state(n: f64) -> Vec<f64> {
        let eta = [3.0, -2.0, 5.0, 0.05, -0.1, 0.7];
        let nu = [1.6, 0.12, -0.08, 0.03, -0.04, 0.09];
        let u = [0.1, -0.05, n];
        let theta = [0.3, 0.9];
        eta.iter()
            .chain(&nu)
            .chain(&u)
            .chain(&theta)
            .copied()
            .collect()
    }

    #[test]
    fn the_mass_matrix_is_the_specifications() {
        let m = remus100();
        let tape = Tape::new(&m.arena, &[], &m.inertia).unwrap();
        let mass = tape.eval(&[]);
        // the values docs/remus100.md prints, to their six decimals (half a unit of the
        // last printed digit)
        let diagonal = [
            31.868294, 60.467022, 60.467022, 0.158033, 7.466391, 7.453979,
        ];
        for (i, d) in diagonal.iter().enumerate() {
            assert!(
                (mass[i * 7] - d).abs() <= 5e-7,
                "M[{i}][{i}] = {}",
                mass[i * 7]
            );
        }
        assert!((mass[4] - 0.620588).abs() < 1e-6 && (mass[24] - 0.620588).abs() < 1e-6);
        assert!((mass[9] + 0.620588).abs() < 1e-6 && (mass[19] + 0.620588).abs() < 1e-6);
        let p = &m.parameters;
        let damping = [1.593415, 3.023351, 3.023351, 0.588519, 10.787267, 7.453979];
        for (i, d) in damping.iter().enumerate() {
            let v = p[&format!("d{}", i + 1)];
            assert!((v - d).abs() <= 5e-7, "d{} = {v}", i + 1);
        }
        assert!((p["Cd_2D"] - 1.1977288).abs() <= 5e-8);
        assert!((p["CL_alpha"] - 0.265997).abs() <= 5e-7);
        assert_eq!(m.input_names, ["delta_r", "delta_s", "n"]);
        assert!((m.input_limits[0][1] - 0.261799).abs() < 1e-6);
    }

    #[test]
    fn the_jacobians_are_those_of_the_right_hand_side() {
        let mut m = remus100();
        let k = m.kernels();
        let rhs = Tape::new(&m.arena, &k.arguments, &k.rhs).unwrap();
        let jx = Tape::new(&m.arena, &k.arguments, &k.state_jacobian).unwrap();
        let ju = Tape::new(&m.arena, &k.arguments, &k.input_jacobian).unwrap();
        let x = state(1200.0);
        let (jx, ju) = (jx.eval(&x), ju.eval(&x));
        for col in 0..15 {
            let h = 1e-6 * x[col].abs().max(1.0);
            let (mut up, mut down) = (x.clone(), x.clone());
            up[col] += h;
            down[col] -= h;
            let (fu, fd) = (rhs.eval(&up), rhs.eval(&down));
            for row in 0..12 {
                let fd_value = (fu[row] - fd[row]) / (2.0 * h);
                let exact = if col < 12 {
                    jx[row * 12 + col]
                } else {
                    ju[row * 3 + col - 12]
                };
                let scale = exact.abs().max(1e-3);
                assert!(
                    (fd_value - exact).abs() < 1e-5 * scale.max(1.0),
                    "d rhs[{row}] / d x[{col}]: {exact} against {fd_value}"
                );
            }
        }
    }

    #[test]
    fn at_zero_rpm_the_derivative_is_the_mean_of_the_one_sided_ones() {
        let mut m = remus100();
        let k = m.kernels();
        let rhs = Tape::new(&m.arena, &k.arguments, &k.rhs).unwrap();
        let ju = Tape::new(&m.arena, &k.arguments, &k.input_jacobian).unwrap();
        let x = state(0.0);
        let h = 1e-4;
        let at = |n: f64| {
            let mut y = x.clone();
            y[14] = n;
            rhs.eval(&y)[6]
        };
        let right = (at(h) - at(0.0)) / h;
        let left = (at(0.0) - at(-h)) / h;
        assert!(
            (right - left).abs() > 1e-6,
            "the advance-ratio term kinks at n = 0"
        );
        let exact = ju.eval(&x)[6 * 3 + 2];
        assert!(
            (exact - 0.5 * (left + right)).abs() < 1e-6 * right.abs(),
            "{exact}"
        );
    }

    #[test]
    fn a_bad_actuated_file_names_its_field() {
        let err = |text: &str| ActuatedModel::from_str(text, "t.toml").unwrap_err().field;
        let wrong_kind = REMUS100.replacen("kind = \"actuated\"", "kind = \"paper\"", 1);
        assert_eq!(err(&wrong_kind), "model.kind");
        let bad_limits = REMUS100.replacen("[-1525, 1525]", "[1525, -1525]", 1);
        assert_eq!(err(&bad_limits), "inputs.limits[2]");
        let zero_fin = REMUS100.replacen("[\"-15*pi/180\", \"15*pi/180\"]", "[0, 0]", 1);
        assert_eq!(err(&zero_fin), "inputs.limits[0]");
        let negative_fin = REMUS100.replacen("\"15*pi/180\"]", "\"-5*pi/180\"]", 1);
        assert_eq!(err(&negative_fin), "inputs.limits[0]");
        let bad_zero = REMUS100.replacen("[[5, 1],", "[[7, 1],", 1);
        assert_eq!(err(&bad_zero), "dynamics.coriolis.added_mass_zero[0]");
        let e = crate::Model::from_str(REMUS100, "models/remus100.toml").unwrap_err();
        assert_eq!(e.field, "model.kind");
    }
}
