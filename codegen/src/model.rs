//! Vehicle model files (TOML) and trajectory files: parsing into symbolic matrices.
//!
//! A model declares its states, numeric parameters (a value may be an expression of
//! other parameters), the ordered identified parameters Θ, named state-dependent
//! definitions, and the matrices of eqs (11)-(21) as expressions. Every error names the
//! file, the line and the field. Identified parameters stay symbolic in the dynamics
//! (that is how regressors are derived); every other parameter becomes a constant.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::ops::Range;
use std::path::Path;

use serde::Deserialize;
use serde::de::{self, Visitor};
use toml::Spanned;

use crate::expr::{Arena, NodeId};
use crate::parse::{ParseError, parse_expr, referenced_names};

/// An error in a model or trajectory file, with its location.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct ModelError {
    /// The file (as given by the caller).
    pub file: String,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// Dotted path of the field, e.g. `dynamics.coriolis.rows[1][2]`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(
                f,
                "{}:{}: field `{}`: {}",
                self.file, l, self.field, self.message
            ),
            None => write!(f, "{}: field `{}`: {}", self.file, self.field, self.message),
        }
    }
}

/// Text of an expression in a file: a number or a string.
#[derive(Clone, Debug, PartialEq)]
pub enum ExprText {
    /// A literal number.
    Number(f64),
    /// An expression string.
    Text(String),
}

impl ExprText {
    fn text(&self) -> String {
        match self {
            ExprText::Number(v) => format!("{v:?}"),
            ExprText::Text(s) => s.clone(),
        }
    }
}

impl<'de> Deserialize<'de> for ExprText {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ExprText;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an expression string")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ExprText, E> {
                Ok(ExprText::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ExprText, E> {
                Ok(ExprText::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ExprText, E> {
                Ok(ExprText::Number(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ExprText, E> {
                Ok(ExprText::Text(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

type SExpr = Spanned<ExprText>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMatrix {
    rows: Option<Vec<Vec<SExpr>>>,
    diagonal: Option<Vec<SExpr>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeta {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStates {
    position: Spanned<Vec<Spanned<String>>>,
    velocity: Spanned<Vec<Spanned<String>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawIdentified {
    parameters: Spanned<Vec<Spanned<String>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKinematics {
    rotation: Spanned<RawMatrix>,
    euler_rate: Spanned<RawMatrix>,
    euler_rate_inverse: Spanned<RawMatrix>,
}

/// `M`: a matrix (`rows` or `diagonal`), or a rigid body plus an optional added mass.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInertia {
    rows: Option<Vec<Vec<SExpr>>>,
    diagonal: Option<Vec<SExpr>>,
    rigid_body: Option<Spanned<RawRigidBody>>,
    added_mass: Option<Spanned<RawMatrix>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRigidBody {
    mass: SExpr,
    r_g: Spanned<Vec<SExpr>>,
    inertia_cg: Spanned<RawMatrix>,
}

/// `C(v)`: a matrix, or `derived = true` (cross-product formula from `M`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoriolis {
    rows: Option<Vec<Vec<SExpr>>>,
    diagonal: Option<Vec<SExpr>>,
    derived: Option<bool>,
}

/// `g(η)`: six expressions, or weight and buoyancy with their points of action.
enum RawRestoring {
    Rows(Vec<SExpr>),
    Derived(RawRestoringDerived),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRestoringDerived {
    weight: SExpr,
    buoyancy: SExpr,
    r_g: Spanned<Vec<SExpr>>,
    r_b: Spanned<Vec<SExpr>>,
}

impl<'de> Deserialize<'de> for RawRestoring {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawRestoring;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a list of 6 expressions, or a table with weight, buoyancy, r_g and r_b",
                )
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, seq: A) -> Result<RawRestoring, A::Error> {
                Vec::<SExpr>::deserialize(de::value::SeqAccessDeserializer::new(seq))
                    .map(RawRestoring::Rows)
            }
            fn visit_map<A: de::MapAccess<'de>>(self, map: A) -> Result<RawRestoring, A::Error> {
                RawRestoringDerived::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(RawRestoring::Derived)
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDynamics {
    inertia: Spanned<RawInertia>,
    coriolis: Spanned<RawCoriolis>,
    damping: Spanned<RawMatrix>,
    restoring: Spanned<RawRestoring>,
    disturbance: Spanned<Vec<SExpr>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRegion {
    velocity_max: Spanned<Vec<f64>>,
    theta_max: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawActuators {
    configuration: Spanned<RawMatrixRows>,
    limits: Spanned<Vec<[f64; 2]>>,
    #[serde(default)]
    time_constant: Option<Spanned<Vec<f64>>>,
    #[serde(default)]
    weights: Option<Spanned<Vec<f64>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMatrixRows {
    rows: Vec<Vec<SExpr>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    model: RawMeta,
    states: RawStates,
    parameters: BTreeMap<String, SExpr>,
    identified: RawIdentified,
    #[serde(default)]
    definitions: BTreeMap<String, SExpr>,
    kinematics: RawKinematics,
    dynamics: RawDynamics,
    region: RawRegion,
    #[serde(default)]
    actuators: Option<RawActuators>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrajectoryMeta {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    eta_d: Spanned<Vec<SExpr>>,
    #[serde(default)]
    sinusoids: Vec<Spanned<RawSinusoid>>,
}

/// `A sin(ω t)` added to one axis of `η_d` (`[[trajectory.sinusoids]]`): what an
/// excitation design adds, kept apart from the expressions it is added to.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSinusoid {
    /// Index into `η_d` (0 = x … 5 = ψ).
    axis: usize,
    amplitude: f64,
    /// Angular frequency [rad/s].
    omega: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrajectory {
    trajectory: RawTrajectoryMeta,
    #[serde(default)]
    definitions: BTreeMap<String, SExpr>,
}

/// State box used by property checks and certificates.
#[derive(Clone, Debug, PartialEq)]
pub struct Region {
    /// Bound on `|v_i|` for each body velocity.
    pub velocity_max: [f64; 6],
    /// Bound on `|θ|` (pitch); must be below π/2.
    pub theta_max: f64,
}

/// A parsed vehicle model: symbols and the symbolic matrices of eqs (11)-(21).
#[derive(Clone, Debug)]
pub struct Model {
    /// Model name (a Rust identifier; names the generated module).
    pub name: String,
    /// SHA-256 of the model file's bytes (hex): names the exact model in every output.
    pub source_sha256: String,
    /// Free-text description.
    pub description: String,
    /// File the model came from.
    pub file: String,
    /// The expression arena holding everything below.
    pub arena: Arena,
    /// Position/attitude symbols `η = [x y z φ θ ψ]`.
    pub position: Vec<NodeId>,
    /// Body velocity symbols `v = [u v w p q r]`.
    pub velocity: Vec<NodeId>,
    /// Identified parameter symbols Θ, in declared order.
    pub theta: Vec<NodeId>,
    /// Names of Θ.
    pub theta_names: Vec<String>,
    /// Nominal (true) values of Θ.
    pub theta_values: Vec<f64>,
    /// Every numeric parameter, evaluated.
    pub parameters: BTreeMap<String, f64>,
    /// `R(η₂)` row-major 3×3, eq (14).
    pub rotation: Vec<NodeId>,
    /// `T(η₂)` row-major 3×3, eq (15).
    pub euler_rate: Vec<NodeId>,
    /// Closed-form `T⁻¹(η₂)` row-major 3×3.
    pub euler_rate_inverse: Vec<NodeId>,
    /// `M` row-major 6×6, eq (16).
    pub inertia: Vec<NodeId>,
    /// `C(v)` row-major 6×6, eq (17).
    pub coriolis: Vec<NodeId>,
    /// `D(v)` row-major 6×6, eq (18).
    pub damping: Vec<NodeId>,
    /// `G(η₂)`, eq (19).
    pub restoring: Vec<NodeId>,
    /// `τ_c(η₂)`, eq (20).
    pub disturbance: Vec<NodeId>,
    /// Declared state box.
    pub region: Region,
    /// Thrusters or other actuators (`None`: `τ` acts directly, as in the paper).
    pub actuators: Option<crate::actuators::Actuators>,
    /// Set on an identifiable parameterisation ([`crate::reparameterise::identifiable`]):
    /// how its parameters combine the file's.
    pub reduction: Option<kernel_api::Reduction>,
}

mod actuated;
mod controller;
pub use actuated::{ActuatedKernels, ActuatedModel, Terms};
pub use controller::{ClosedLoopExpressions, ControllerModel, GuidanceLaw};

/// A desired trajectory `η_d(t)` given as expressions of `t`.
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// Name (a Rust identifier).
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// The arena.
    pub arena: Arena,
    /// The time symbol `t`.
    pub time: NodeId,
    /// `η_d(t)`, six expressions.
    pub eta_d: Vec<NodeId>,
}

const FUNCTIONS: &[&str] = &[
    "sin", "cos", "tan", "abs", "sign", "sqrt", "atan", "atan2", "exp", "ln",
];
const RESERVED: &[&str] = &["pi", "t"];

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .bytes()
            .filter(|&b| b == b'\n')
            .count()
            + 1
    }

    fn err(
        &self,
        span: Option<Range<usize>>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> ModelError {
        ModelError {
            file: self.file.to_string(),
            line: span.map(|s| self.line_of(s.start)),
            field: field.into(),
            message: message.into(),
        }
    }

    fn parse_err(&self, e: &ParseError, span: Range<usize>, field: &str, text: &str) -> ModelError {
        self.err(
            Some(span),
            field,
            format!("cannot parse expression `{text}`: {e}"),
        )
    }

    fn toml_err(&self, e: toml::de::Error) -> ModelError {
        let msg = e.message().trim().to_string();
        let field = msg
            .split('`')
            .nth(1)
            .map(str::to_string)
            .unwrap_or_else(|| "(file)".to_string());
        self.err(e.span(), field, msg)
    }
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Parse a table of named expressions in dependency order. `known` maps names already
/// bound; each entry of `table` may reference those and other entries (no cycles).
fn resolve_table(
    ctx: &Ctx,
    section: &str,
    table: &BTreeMap<String, SExpr>,
    arena: &mut Arena,
    known: &mut HashMap<String, NodeId>,
) -> Result<Vec<String>, ModelError> {
    for (name, v) in table {
        let field = format!("{section}.{name}");
        if !is_identifier(name)
            || FUNCTIONS.contains(&name.as_str())
            || RESERVED.contains(&name.as_str())
        {
            return Err(ctx.err(
                Some(v.span()),
                field,
                format!("`{name}` is not a usable name"),
            ));
        }
        if known.contains_key(name) {
            return Err(ctx.err(Some(v.span()), field, format!("`{name}` is declared twice")));
        }
    }
    // Depth-first topological order with cycle detection.
    let mut order: Vec<String> = Vec::new();
    let mut state: HashMap<&str, u8> = HashMap::new();
    fn visit<'t>(
        ctx: &Ctx,
        section: &str,
        name: &'t str,
        table: &'t BTreeMap<String, SExpr>,
        state: &mut HashMap<&'t str, u8>,
        order: &mut Vec<String>,
        depth: usize,
    ) -> Result<(), ModelError> {
        match state.get(name) {
            Some(2) => return Ok(()),
            Some(1) => {
                return Err(ctx.err(
                    Some(table[name].span()),
                    format!("{section}.{name}"),
                    format!("`{name}` is defined in terms of itself"),
                ));
            }
            _ => {}
        }
        if depth > 10_000 {
            return Err(ctx.err(
                Some(table[name].span()),
                format!("{section}.{name}"),
                "definitions nest too deeply",
            ));
        }
        state.insert(name, 1);
        let (key, value) = table.get_key_value(name).expect("name from table");
        for dep in referenced_names(&value.get_ref().text()) {
            if let Some((k, _)) = table.get_key_value(dep.as_str()) {
                visit(ctx, section, k, table, state, order, depth + 1)?;
            }
        }
        state.insert(key, 2);
        order.push(key.clone());
        Ok(())
    }
    for name in table.keys() {
        visit(ctx, section, name, table, &mut state, &mut order, 0)?;
    }
    for name in &order {
        let v = &table[name];
        let text = v.get_ref().text();
        let field = format!("{section}.{name}");
        let node = parse_expr(arena, &text, |n| known.get(n).copied())
            .map_err(|e| ctx.parse_err(&e, v.span(), &field, &text))?;
        known.insert(name.clone(), node);
    }
    Ok(order)
}

fn names_list(
    ctx: &Ctx,
    field: &str,
    list: &Spanned<Vec<Spanned<String>>>,
    len: Option<usize>,
) -> Result<Vec<String>, ModelError> {
    if let Some(n) = len
        && list.get_ref().len() != n
    {
        return Err(ctx.err(
            Some(list.span()),
            field,
            format!("expected {n} names, found {}", list.get_ref().len()),
        ));
    }
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for (i, s) in list.get_ref().iter().enumerate() {
        let name = s.get_ref();
        if !is_identifier(name)
            || FUNCTIONS.contains(&name.as_str())
            || RESERVED.contains(&name.as_str())
        {
            return Err(ctx.err(
                Some(s.span()),
                format!("{field}[{i}]"),
                format!("`{name}` is not a usable name"),
            ));
        }
        if !seen.insert(name.clone()) {
            return Err(ctx.err(
                Some(s.span()),
                format!("{field}[{i}]"),
                format!("`{name}` is listed twice"),
            ));
        }
        out.push(name.clone());
    }
    Ok(out)
}

fn parse_cell(
    ctx: &Ctx,
    field: &str,
    cell: &SExpr,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<NodeId, ModelError> {
    let text = cell.get_ref().text();
    parse_expr(arena, &text, |n| scope.get(n).copied())
        .map_err(|e| ctx.parse_err(&e, cell.span(), field, &text))
}

fn parse_vector(
    ctx: &Ctx,
    field: &str,
    v: &Spanned<Vec<SExpr>>,
    n: usize,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<Vec<NodeId>, ModelError> {
    if v.get_ref().len() != n {
        return Err(ctx.err(
            Some(v.span()),
            field,
            format!("expected {n} entries, found {}", v.get_ref().len()),
        ));
    }
    v.get_ref()
        .iter()
        .enumerate()
        .map(|(i, c)| parse_cell(ctx, &format!("{field}[{i}]"), c, arena, scope))
        .collect()
}

fn parse_matrix(
    ctx: &Ctx,
    field: &str,
    m: &Spanned<RawMatrix>,
    n: usize,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<Vec<NodeId>, ModelError> {
    let raw = m.get_ref();
    let parts = MatrixParts {
        span: m.span(),
        rows: &raw.rows,
        diagonal: &raw.diagonal,
    };
    parse_matrix_parts(ctx, field, &parts, n, arena, scope)
}

/// The `rows` / `diagonal` fields of any matrix-valued table.
struct MatrixParts<'a> {
    span: Range<usize>,
    rows: &'a Option<Vec<Vec<SExpr>>>,
    diagonal: &'a Option<Vec<SExpr>>,
}

fn parse_matrix_parts(
    ctx: &Ctx,
    field: &str,
    parts: &MatrixParts,
    n: usize,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<Vec<NodeId>, ModelError> {
    let span = parts.span.clone();
    let zero = arena.zero();
    match (parts.rows, parts.diagonal) {
        (Some(rows), None) => {
            if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                return Err(ctx.err(
                    Some(span.clone()),
                    format!("{field}.rows"),
                    format!("expected {n} rows of {n} entries"),
                ));
            }
            let mut out = Vec::with_capacity(n * n);
            for (i, row) in rows.iter().enumerate() {
                for (j, c) in row.iter().enumerate() {
                    out.push(parse_cell(
                        ctx,
                        &format!("{field}.rows[{i}][{j}]"),
                        c,
                        arena,
                        scope,
                    )?);
                }
            }
            Ok(out)
        }
        (None, Some(diag)) => {
            if diag.len() != n {
                return Err(ctx.err(
                    Some(span.clone()),
                    format!("{field}.diagonal"),
                    format!("expected {n} entries, found {}", diag.len()),
                ));
            }
            let mut out = vec![zero; n * n];
            for (i, c) in diag.iter().enumerate() {
                out[i * n + i] =
                    parse_cell(ctx, &format!("{field}.diagonal[{i}]"), c, arena, scope)?;
            }
            Ok(out)
        }
        _ => Err(ctx.err(
            Some(span.clone()),
            field,
            "give exactly one of `rows` or `diagonal`",
        )),
    }
}

/// `M` from `rows` / `diagonal`, or `M_RB(m, r_g, I_g)` (parallel-axis transform), plus
/// `added_mass` when given.
fn parse_inertia(
    ctx: &Ctx,
    raw: &Spanned<RawInertia>,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<Vec<NodeId>, ModelError> {
    let (base, added) = inertia_parts(ctx, raw, arena, scope)?;
    Ok(inertia_total(arena, &base, added.as_deref()))
}

/// `M` from its parts: the matrix or rigid body plus the added mass (if any).
fn inertia_total(arena: &mut Arena, base: &[NodeId], added: Option<&[NodeId]>) -> Vec<NodeId> {
    match added {
        Some(ma) => base
            .iter()
            .zip(ma)
            .map(|(&x, &y)| arena.add(x, y))
            .collect(),
        None => base.to_vec(),
    }
}

/// `M`'s two parts: the matrix or rigid body, and the added mass (if given).
fn inertia_parts(
    ctx: &Ctx,
    raw: &Spanned<RawInertia>,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<(Vec<NodeId>, Option<Vec<NodeId>>), ModelError> {
    let field = "dynamics.inertia";
    let r = raw.get_ref();
    let base = match (&r.rigid_body, r.rows.is_some() || r.diagonal.is_some()) {
        (Some(rb), false) => {
            let rb_field = "dynamics.inertia.rigid_body";
            let b = rb.get_ref();
            let mass = parse_cell(ctx, &format!("{rb_field}.mass"), &b.mass, arena, scope)?;
            let r_g = parse_vector(ctx, &format!("{rb_field}.r_g"), &b.r_g, 3, arena, scope)?;
            let inertia_cg = parse_matrix(
                ctx,
                &format!("{rb_field}.inertia_cg"),
                &b.inertia_cg,
                3,
                arena,
                scope,
            )?;
            crate::rigid_body::rigid_body_inertia(arena, mass, &r_g, &inertia_cg)
        }
        (None, true) => parse_matrix_parts(
            ctx,
            field,
            &MatrixParts {
                span: raw.span(),
                rows: &r.rows,
                diagonal: &r.diagonal,
            },
            6,
            arena,
            scope,
        )?,
        _ => {
            return Err(ctx.err(
                Some(raw.span()),
                field,
                "give exactly one of `rows`, `diagonal` or `rigid_body` (with an optional `added_mass`)",
            ));
        }
    };
    let Some(added) = &r.added_mass else {
        return Ok((base, None));
    };
    let ma = parse_matrix(ctx, &format!("{field}.added_mass"), added, 6, arena, scope)?;
    Ok((base, Some(ma)))
}

/// `g(η)` as six expressions, or derived from weight and buoyancy with the model's `R`.
fn parse_restoring(
    ctx: &Ctx,
    raw: &Spanned<RawRestoring>,
    rotation: &[NodeId],
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<Vec<NodeId>, ModelError> {
    let field = "dynamics.restoring";
    match raw.get_ref() {
        RawRestoring::Rows(rows) => {
            let v = Spanned::new(raw.span(), rows.clone());
            parse_vector(ctx, field, &v, 6, arena, scope)
        }
        RawRestoring::Derived(d) => {
            let w = parse_cell(ctx, &format!("{field}.weight"), &d.weight, arena, scope)?;
            let b = parse_cell(ctx, &format!("{field}.buoyancy"), &d.buoyancy, arena, scope)?;
            let r_g = parse_vector(ctx, &format!("{field}.r_g"), &d.r_g, 3, arena, scope)?;
            let r_b = parse_vector(ctx, &format!("{field}.r_b"), &d.r_b, 3, arena, scope)?;
            Ok(crate::rigid_body::restoring_forces(
                arena, rotation, w, b, &r_g, &r_b,
            ))
        }
    }
}

/// `[actuators]`: `T` must be numeric and of rank 6 (a 6-DOF controller needs every
/// direction), limits `min < max`, time constants and weights finite, one per actuator.
fn parse_actuators(
    ctx: &Ctx,
    raw: &RawActuators,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<crate::actuators::Actuators, ModelError> {
    let field = "actuators.configuration";
    let rows = &raw.configuration.get_ref().rows;
    let span = || Some(raw.configuration.span());
    let n = rows.first().map_or(0, Vec::len);
    if rows.len() != 6 || n == 0 || rows.iter().any(|r| r.len() != n) {
        return Err(ctx.err(
            span(),
            format!("{field}.rows"),
            "expected 6 rows (X Y Z K M N) of one entry per actuator",
        ));
    }
    let mut t = Vec::with_capacity(6 * n);
    for (i, row) in rows.iter().enumerate() {
        for (j, c) in row.iter().enumerate() {
            let f = format!("{field}.rows[{i}][{j}]");
            let node = parse_cell(ctx, &f, c, arena, scope)?;
            match arena.as_const(node) {
                Some(x) if x.is_finite() => t.push(x),
                _ => {
                    return Err(ctx.err(
                        Some(c.span()),
                        f,
                        "must be a number (numeric parameters allowed, not states or identified parameters)",
                    ));
                }
            }
        }
    }
    let (rank, _) = crate::actuators::numerical_rank(&t, 6, n);
    if rank < 6 {
        return Err(ctx.err(
            span(),
            field,
            format!(
                "the configuration matrix has rank {rank} < 6: the {n} actuators cannot produce every body force and moment, so the vehicle is under-actuated for the 6-DOF controller"
            ),
        ));
    }
    let per_actuator = |name: &str, v: &Option<Spanned<Vec<f64>>>, default: f64| match v {
        None => Ok(vec![default; n]),
        Some(s)
            if s.get_ref().len() == n && s.get_ref().iter().all(|x| x.is_finite() && *x >= 0.0) =>
        {
            Ok(s.get_ref().clone())
        }
        Some(s) => Err(ctx.err(
            Some(s.span()),
            format!("actuators.{name}"),
            format!("expected {n} finite non-negative numbers, one per actuator"),
        )),
    };
    let limits = raw.limits.get_ref().clone();
    if limits.len() != n
        || limits
            .iter()
            .any(|l| !(l[0].is_finite() && l[1].is_finite() && l[0] < l[1]))
    {
        return Err(ctx.err(
            Some(raw.limits.span()),
            "actuators.limits",
            format!("expected {n} pairs [min, max] with min < max, one per actuator"),
        ));
    }
    let weights = per_actuator("weights", &raw.weights, 1.0)?;
    if weights.iter().any(|w| *w <= 0.0) {
        return Err(ctx.err(
            raw.weights.as_ref().map(|w| w.span()),
            "actuators.weights",
            "weights must be positive",
        ));
    }
    Ok(crate::actuators::Actuators {
        count: n,
        configuration: t,
        limits,
        time_constants: per_actuator("time_constant", &raw.time_constant, 0.0)?,
        weights,
    })
}

fn check_free(
    ctx: &Ctx,
    arena: &Arena,
    field: &str,
    span: Range<usize>,
    exprs: &[NodeId],
    allowed: &[NodeId],
) -> Result<(), ModelError> {
    for s in arena.free_symbols(exprs) {
        if !allowed.contains(&s) {
            return Err(ctx.err(
                Some(span),
                field,
                format!("may not depend on `{}` here", arena.describe(s)),
            ));
        }
    }
    Ok(())
}

/// `model.name`: a lower-case identifier (it names the generated module).
fn model_name(ctx: &Ctx, meta: &RawMeta) -> Result<String, ModelError> {
    let name = meta.name.get_ref().clone();
    if !is_identifier(&name)
        || name.starts_with('_')
        || name.chars().any(|c| c.is_ascii_uppercase())
    {
        return Err(ctx.err(
            Some(meta.name.span()),
            "model.name",
            "must be a lower-case identifier (it names the generated module)",
        ));
    }
    Ok(name)
}

/// `[states]`: the six position and six velocity symbols, in scope from here on.
fn declare_states(
    ctx: &Ctx,
    states: &RawStates,
    arena: &mut Arena,
    scope: &mut HashMap<String, NodeId>,
) -> Result<(Vec<NodeId>, Vec<NodeId>), ModelError> {
    let pos_names = names_list(ctx, "states.position", &states.position, Some(6))?;
    let vel_names = names_list(ctx, "states.velocity", &states.velocity, Some(6))?;
    let mut position = Vec::new();
    let mut velocity = Vec::new();
    for (i, n) in pos_names.iter().enumerate() {
        position.push(arena.symbol(n));
        scope.insert(n.clone(), position[i]);
    }
    for (i, n) in vel_names.iter().enumerate() {
        if scope.contains_key(n) {
            return Err(ctx.err(
                Some(states.velocity.span()),
                format!("states.velocity[{i}]"),
                format!("`{n}` is also a position name"),
            ));
        }
        velocity.push(arena.symbol(n));
        scope.insert(n.clone(), velocity[i]);
    }
    Ok((position, velocity))
}

/// `[parameters]`: numbers (expressions of numbers), evaluated with the states out of
/// scope; a name that is also a state's is refused.
fn numeric_parameters(
    ctx: &Ctx,
    raw: &BTreeMap<String, SExpr>,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<BTreeMap<String, f64>, ModelError> {
    // Numeric parameters: evaluated with the states out of scope.
    let mut param_scope: HashMap<String, NodeId> = HashMap::new();
    for (pname, v) in raw {
        if scope.contains_key(pname) {
            return Err(ctx.err(
                Some(v.span()),
                format!("parameters.{pname}"),
                format!("`{pname}` is also a state name"),
            ));
        }
    }
    resolve_table(ctx, "parameters", raw, arena, &mut param_scope)?;
    let mut parameters = BTreeMap::new();
    for (pname, v) in raw {
        let node = param_scope[pname];
        match arena.as_const(node) {
            Some(x) if x.is_finite() => {
                parameters.insert(pname.clone(), x);
            }
            Some(x) => {
                return Err(ctx.err(
                    Some(v.span()),
                    format!("parameters.{pname}"),
                    format!("value is not finite ({x})"),
                ));
            }
            None => {
                return Err(ctx.err(
                    Some(v.span()),
                    format!("parameters.{pname}"),
                    "value must be a number",
                ));
            }
        }
    }
    Ok(parameters)
}

/// `[identified] parameters`: Θ, each a declared parameter, as symbols with their values.
fn identified_parameters(
    ctx: &Ctx,
    identified: &RawIdentified,
    parameters: &BTreeMap<String, f64>,
    arena: &mut Arena,
) -> Result<Identified, ModelError> {
    let theta_names = names_list(ctx, "identified.parameters", &identified.parameters, None)?;
    if theta_names.is_empty() {
        return Err(ctx.err(
            Some(identified.parameters.span()),
            "identified.parameters",
            "declare at least one identified parameter",
        ));
    }
    let mut theta = Vec::new();
    let mut theta_values = Vec::new();
    for (i, n) in theta_names.iter().enumerate() {
        let Some(&value) = parameters.get(n) else {
            return Err(ctx.err(
                Some(identified.parameters.get_ref()[i].span()),
                format!("identified.parameters[{i}]"),
                format!("`{n}` is not a declared parameter"),
            ));
        };
        theta_values.push(value);
        let s = arena.symbol(n);
        theta.push(s);
    }
    Ok(Identified {
        names: theta_names,
        symbols: theta,
        values: theta_values,
    })
}

/// Θ: names, symbols and nominal values, in the order of `[identified] parameters`.
struct Identified {
    names: Vec<String>,
    symbols: Vec<NodeId>,
    values: Vec<f64>,
}

/// `[kinematics]`: `R`, `T` and `T⁻¹`, each a function of the attitude only.
fn parse_kinematics(
    ctx: &Ctx,
    kin: &RawKinematics,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
    attitude: &[NodeId],
) -> Result<[Vec<NodeId>; 3], ModelError> {
    let rotation = parse_matrix(ctx, "kinematics.rotation", &kin.rotation, 3, arena, scope)?;
    let euler_rate = parse_matrix(
        ctx,
        "kinematics.euler_rate",
        &kin.euler_rate,
        3,
        arena,
        scope,
    )?;
    let euler_rate_inverse = parse_matrix(
        ctx,
        "kinematics.euler_rate_inverse",
        &kin.euler_rate_inverse,
        3,
        arena,
        scope,
    )?;
    for (f, m, e) in [
        ("kinematics.rotation", &kin.rotation, &rotation),
        ("kinematics.euler_rate", &kin.euler_rate, &euler_rate),
        (
            "kinematics.euler_rate_inverse",
            &kin.euler_rate_inverse,
            &euler_rate_inverse,
        ),
    ] {
        check_free(ctx, arena, f, m.span(), e, attitude)?;
    }
    Ok([rotation, euler_rate, euler_rate_inverse])
}

/// The symbols each dynamics term may depend on.
struct StateSymbols<'a> {
    velocity: &'a [NodeId],
    attitude: &'a [NodeId],
    theta: &'a [NodeId],
}

/// The parsed `[dynamics]`.
struct ParsedDynamics {
    inertia: Vec<NodeId>,
    coriolis: Vec<NodeId>,
    damping: Vec<NodeId>,
    restoring: Vec<NodeId>,
    disturbance: Vec<NodeId>,
}

/// `[dynamics]`: `M` (of Θ only), `C` and `D` (of v and Θ), restoring forces and the
/// disturbance (of the attitude and Θ).
fn parse_dynamics(
    ctx: &Ctx,
    dy: &RawDynamics,
    rotation: &[NodeId],
    symbols: &StateSymbols,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
) -> Result<ParsedDynamics, ModelError> {
    let StateSymbols {
        velocity,
        attitude,
        theta,
    } = *symbols;
    let inertia = parse_inertia(ctx, &dy.inertia, arena, scope)?;
    check_free(
        ctx,
        arena,
        "dynamics.inertia",
        dy.inertia.span(),
        &inertia,
        theta,
    )?;
    let raw_c = dy.coriolis.get_ref();
    let coriolis = match raw_c.derived {
        Some(true) if raw_c.rows.is_none() && raw_c.diagonal.is_none() => {
            crate::rigid_body::coriolis_from_inertia(arena, &inertia, velocity)
        }
        Some(_) => {
            return Err(ctx.err(
                Some(dy.coriolis.span()),
                "dynamics.coriolis.derived",
                "give `derived = true` alone, or `rows` / `diagonal`",
            ));
        }
        None => parse_matrix_parts(
            ctx,
            "dynamics.coriolis",
            &MatrixParts {
                span: dy.coriolis.span(),
                rows: &raw_c.rows,
                diagonal: &raw_c.diagonal,
            },
            6,
            arena,
            scope,
        )?,
    };
    let damping = parse_matrix(ctx, "dynamics.damping", &dy.damping, 6, arena, scope)?;
    let vel_theta: Vec<NodeId> = velocity.iter().chain(theta).copied().collect();
    check_free(
        ctx,
        arena,
        "dynamics.coriolis",
        dy.coriolis.span(),
        &coriolis,
        &vel_theta,
    )?;
    check_free(
        ctx,
        arena,
        "dynamics.damping",
        dy.damping.span(),
        &damping,
        &vel_theta,
    )?;
    let restoring = parse_restoring(ctx, &dy.restoring, rotation, arena, scope)?;
    let disturbance = parse_vector(
        ctx,
        "dynamics.disturbance",
        &dy.disturbance,
        6,
        arena,
        scope,
    )?;
    let att_theta: Vec<NodeId> = attitude.iter().chain(theta).copied().collect();
    check_free(
        ctx,
        arena,
        "dynamics.restoring",
        dy.restoring.span(),
        &restoring,
        &att_theta,
    )?;
    check_free(
        ctx,
        arena,
        "dynamics.disturbance",
        dy.disturbance.span(),
        &disturbance,
        &att_theta,
    )?;

    Ok(ParsedDynamics {
        inertia,
        coriolis,
        damping,
        restoring,
        disturbance,
    })
}

/// `[region]`: the velocity box and the pitch bound the certificates cover.
fn parse_region(ctx: &Ctx, raw: &RawRegion) -> Result<Region, ModelError> {
    let vm = raw.velocity_max.get_ref();
    if vm.len() != 6 || vm.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
        return Err(ctx.err(
            Some(raw.velocity_max.span()),
            "region.velocity_max",
            "expected 6 positive finite bounds",
        ));
    }
    let tm = *raw.theta_max.get_ref();
    if !(tm > 0.0 && tm < std::f64::consts::FRAC_PI_2) {
        return Err(ctx.err(
            Some(raw.theta_max.span()),
            "region.theta_max",
            "must lie in (0, π/2)",
        ));
    }
    let region = Region {
        velocity_max: [vm[0], vm[1], vm[2], vm[3], vm[4], vm[5]],
        theta_max: tm,
    };
    Ok(region)
}

/// The text of a model or trajectory file; a file that cannot be read is an error naming
/// it (field `(file)`).
pub fn read_source(path: &Path) -> Result<String, ModelError> {
    std::fs::read_to_string(path).map_err(|e| ModelError {
        file: path.display().to_string(),
        line: None,
        field: "(file)".into(),
        message: format!("cannot read: {e}"),
    })
}

impl Model {
    /// Parse a model file from disk.
    pub fn from_file(path: &Path) -> Result<Model, ModelError> {
        let file = path.display().to_string();
        Model::from_str(&read_source(path)?, &file)
    }

    /// Parse model text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Model, ModelError> {
        let ctx = Ctx { file, text };
        let raw: RawModel = toml::from_str(text).map_err(|e| {
            if ActuatedModel::is_actuated(text) {
                return ctx.err(
                    None,
                    "model.kind",
                    "an actuated model (inputs through fins and a propeller, docs/remus100.md): the paper's fully actuated controller and its kernels do not apply; read it with codegen::ActuatedModel",
                );
            }
            ctx.toml_err(e)
        })?;
        let name = model_name(&ctx, &raw.model)?;
        let mut arena = Arena::new();
        let mut scope: HashMap<String, NodeId> = HashMap::new();
        let (position, velocity) = declare_states(&ctx, &raw.states, &mut arena, &mut scope)?;
        let parameters = numeric_parameters(&ctx, &raw.parameters, &mut arena, &scope)?;
        let Identified {
            names: theta_names,
            symbols: theta,
            values: theta_values,
        } = identified_parameters(&ctx, &raw.identified, &parameters, &mut arena)?;
        for (pname, &value) in &parameters {
            let node = if theta_names.contains(pname) {
                arena.symbol(pname)
            } else {
                arena.constant(value)
            };
            scope.insert(pname.clone(), node);
        }
        resolve_table(
            &ctx,
            "definitions",
            &raw.definitions,
            &mut arena,
            &mut scope,
        )?;
        let attitude = position[3..6].to_vec();
        let [rotation, euler_rate, euler_rate_inverse] =
            parse_kinematics(&ctx, &raw.kinematics, &mut arena, &scope, &attitude)?;
        let symbols = StateSymbols {
            velocity: &velocity,
            attitude: &attitude,
            theta: &theta,
        };
        let dynamics =
            parse_dynamics(&ctx, &raw.dynamics, &rotation, &symbols, &mut arena, &scope)?;
        let region = parse_region(&ctx, &raw.region)?;
        let actuators = match &raw.actuators {
            None => None,
            Some(a) => Some(parse_actuators(&ctx, a, &mut arena, &scope)?),
        };
        Ok(Model {
            source_sha256: sha256_hex(text.as_bytes()),
            name,
            description: raw.model.description.clone(),
            file: file.to_string(),
            arena,
            position,
            velocity,
            theta,
            theta_names,
            theta_values,
            parameters,
            rotation,
            euler_rate,
            euler_rate_inverse,
            inertia: dynamics.inertia,
            coriolis: dynamics.coriolis,
            damping: dynamics.damping,
            restoring: dynamics.restoring,
            disturbance: dynamics.disturbance,
            region,
            actuators,
            reduction: None,
        })
    }

    /// The attitude symbols `η₂ = [φ θ ψ]`.
    pub fn attitude(&self) -> &[NodeId] {
        &self.position[3..6]
    }

    /// Index of a Θ entry by name.
    pub fn theta_index(&self, name: &str) -> Option<usize> {
        self.theta_names.iter().position(|n| n == name)
    }
}

impl Trajectory {
    /// Parse a trajectory file from disk.
    pub fn from_file(path: &Path) -> Result<Trajectory, ModelError> {
        let file = path.display().to_string();
        Trajectory::from_str(&read_source(path)?, &file)
    }

    /// Parse trajectory text (a `[trajectory]` table with `name` and `eta_d`, plus optional
    /// `[definitions]` in `t`).
    pub fn from_str(text: &str, file: &str) -> Result<Trajectory, ModelError> {
        let ctx = Ctx { file, text };
        let raw: RawTrajectory = toml::from_str(text).map_err(|e| ctx.toml_err(e))?;
        Self::from_raw(&ctx, raw)
    }

    fn from_raw(ctx: &Ctx, raw: RawTrajectory) -> Result<Trajectory, ModelError> {
        let name = raw.trajectory.name.get_ref().clone();
        if !is_identifier(&name) || name.chars().any(|c| c.is_ascii_uppercase()) {
            return Err(ctx.err(
                Some(raw.trajectory.name.span()),
                "trajectory.name",
                "must be a lower-case identifier",
            ));
        }
        let mut arena = Arena::new();
        let time = arena.symbol("t");
        let mut scope = HashMap::from([("t".to_string(), time)]);
        resolve_table(ctx, "definitions", &raw.definitions, &mut arena, &mut scope)?;
        let mut eta_d = parse_vector(
            ctx,
            "trajectory.eta_d",
            &raw.trajectory.eta_d,
            6,
            &mut arena,
            &scope,
        )?;
        add_sinusoids(ctx, &raw.trajectory.sinusoids, &mut arena, time, &mut eta_d)?;
        check_free(
            ctx,
            &arena,
            "trajectory.eta_d",
            raw.trajectory.eta_d.span(),
            &eta_d,
            &[time],
        )?;
        Ok(Trajectory {
            name,
            description: raw.trajectory.description,
            arena,
            time,
            eta_d,
        })
    }

    /// `[η_d, η̇_d, η̈_d]` (18 expressions of `t`), differentiated symbolically.
    pub fn with_derivatives(&mut self) -> Vec<NodeId> {
        let d1 = self.arena.diff(&self.eta_d, self.time);
        let d2 = self.arena.diff(&d1, self.time);
        self.eta_d.iter().chain(&d1).chain(&d2).copied().collect()
    }

    /// `[η̇_d, η̈_d, η⃛_d]`: the time derivative of [`Trajectory::with_derivatives`]'s
    /// outputs (what a bound on the change of the reference over a hold needs).
    pub fn rates(&mut self) -> Vec<NodeId> {
        let d1 = self.arena.diff(&self.eta_d, self.time);
        let d2 = self.arena.diff(&d1, self.time);
        let d3 = self.arena.diff(&d2, self.time);
        d1.iter().chain(&d2).chain(&d3).copied().collect()
    }
}

/// `η_d[axis] + A sin(ω t)` for each of `sinusoids`, in order (the nodes `(e) + A*sin(ω*t)`
/// parses to).
fn add_sinusoids(
    ctx: &Ctx,
    sinusoids: &[Spanned<RawSinusoid>],
    arena: &mut Arena,
    time: NodeId,
    eta_d: &mut [NodeId],
) -> Result<(), ModelError> {
    for (k, s) in sinusoids.iter().enumerate() {
        let field = format!("trajectory.sinusoids[{k}]");
        let r = s.get_ref();
        if r.axis >= eta_d.len() {
            let message = format!("axis {} is not an axis of η_d (0 to 5)", r.axis);
            return Err(ctx.err(Some(s.span()), format!("{field}.axis"), message));
        }
        if !(r.amplitude.is_finite() && r.omega.is_finite()) {
            let message = "amplitude and omega must be finite numbers";
            return Err(ctx.err(Some(s.span()), field, message));
        }
        let amplitude = arena.constant(r.amplitude);
        let omega = arena.constant(r.omega);
        let phase = arena.mul(omega, time);
        let wave = arena.sin(phase);
        let term = arena.mul(amplitude, wave);
        eta_d[r.axis] = arena.add(eta_d[r.axis], term);
    }
    Ok(())
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex(&Sha256::digest(bytes))
}

/// Lower-case hex of a digest's bytes.
pub fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const SMALL: &str = include_str!("../../models/toy.toml");

    #[test]
    fn parses_the_small_test_model() {
        let m = Model::from_str(SMALL, "toy.toml").unwrap();
        assert_eq!(m.name, "toy");
        assert_eq!(m.theta_names.len(), m.theta_values.len());
        assert_eq!(m.inertia.len(), 36);
    }

    fn err_of(text: &str) -> ModelError {
        Model::from_str(text, "bad.toml").unwrap_err()
    }

    #[test]
    fn unknown_symbol_names_line_and_field() {
        let bad = SMALL.replace("\"d11*abs(u)\"", "\"d11*abs(uu)\"");
        let e = err_of(&bad);
        assert_eq!(e.field, "dynamics.damping.diagonal[0]");
        assert!(e.message.contains("unknown symbol `uu`"), "{e}");
        let line = SMALL
            .lines()
            .position(|l| l.contains("d11*abs(u)"))
            .unwrap()
            + 1;
        assert_eq!(e.line, Some(line));
        assert!(e.to_string().starts_with("bad.toml:"));
    }

    #[test]
    fn cycles_and_duplicates_are_errors() {
        let bad = SMALL.replace("m11 = \"m - X_udot\"", "m11 = \"m11 + 1\"");
        assert!(err_of(&bad).message.contains("in terms of itself"));
        let bad = SMALL.replace("parameters = [\"m11\"", "parameters = [\"m11\", \"m11\"");
        assert!(err_of(&bad).message.contains("listed twice"));
        let bad = SMALL.replace("parameters = [\"m11\"", "parameters = [\"nope\"");
        assert!(err_of(&bad).message.contains("not a declared parameter"));
    }

    #[test]
    fn missing_and_unknown_fields() {
        let bad = SMALL.replace("[region]", "[regio]");
        let e = err_of(&bad);
        assert!(e.line.is_some(), "{e}");
        let bad = SMALL.replace("theta_max = 1.2", "theta_max = 1.2\nextra = 1");
        assert!(err_of(&bad).to_string().contains("extra"));
    }

    #[test]
    fn rigid_body_and_derived_forms_parse_and_bad_combinations_name_the_field() {
        let m = Model::from_file(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/bluerov2.toml"
        )))
        .unwrap();
        // M[0][4] = m z_g with m identified: an expression, not zero
        assert!(!m.arena.is_zero(m.inertia[4]));
        assert!(m.arena.is_zero(m.inertia[1]));
        // both a matrix and a rigid body
        let both = "inertia = { diagonal = [\"m11\", \"m11\", \"m11\", \"inertia_rot\", \"inertia_rot\", \"inertia_rot\"], rigid_body = { mass = \"m11\", r_g = [0, 0, 0], inertia_cg = { diagonal = [1, 1, 1] } } }";
        let bad = SMALL.replace(
            SMALL.lines().find(|l| l.starts_with("inertia =")).unwrap(),
            both,
        );
        let e = err_of(&bad);
        assert_eq!(e.field, "dynamics.inertia");
        assert!(e.message.contains("exactly one"), "{e}");
        // a derived Coriolis matrix with rows as well
        let bad = SMALL.replacen(
            "coriolis = { rows = [",
            "coriolis = { derived = true, rows = [",
            1,
        );
        assert_eq!(err_of(&bad).field, "dynamics.coriolis.derived");
        // a derived restoring vector with a 2-vector
        let start = SMALL.find("restoring =").unwrap();
        let end = start + SMALL[start..].find(']').unwrap() + 1;
        let mut bad = SMALL.to_string();
        bad.replace_range(
            start..end,
            "restoring = { weight = \"neg_wb\", buoyancy = 0, r_g = [0, 0], r_b = [0, 0, 0] }",
        );
        let e = err_of(&bad);
        assert_eq!(e.field, "dynamics.restoring.r_g");
        assert!(e.message.contains("expected 3"), "{e}");
    }

    #[test]
    fn an_under_actuated_configuration_is_refused_with_the_file_and_the_rank() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/bluerov2.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let m = Model::from_str(&text, "bluerov2.toml").unwrap();
        let a = m.actuators.expect("thrusters");
        assert_eq!((a.count, a.limits[0]), (8, [-40.0, 50.0]));
        // the four vertical thrusters removed: no heave force at all
        let start = text.find("[actuators]").unwrap();
        let horizontal = format!(
            "{}[actuators]\nconfiguration = {{ rows = [[0.707, 0.707, -0.707, -0.707], [-0.707, 0.707, -0.707, 0.707], [0, 0, 0, 0], [0.06, -0.06, 0.06, -0.06], [0.06, 0.06, -0.06, -0.06], [-0.1888, 0.1888, 0.1888, -0.1888]] }}\nlimits = [[-40, 50], [-40, 50], [-40, 50], [-40, 50]]\n",
            &text[..start]
        );
        let e = Model::from_str(&horizontal, "rov4.toml").unwrap_err();
        assert_eq!(e.file, "rov4.toml");
        assert_eq!(e.field, "actuators.configuration");
        assert!(
            e.message.contains("rank 3 < 6") || e.message.contains("rank 4 < 6"),
            "{e}"
        );
        assert!(e.to_string().starts_with("rov4.toml:"), "{e}");
        // limits the wrong way round
        let bad = text.replacen("[-40, 50], [-40, 50]]", "[50, -40], [-40, 50]]", 1);
        assert_eq!(err_of(&bad).field, "actuators.limits");
    }

    #[test]
    fn parses_a_trajectory() {
        let mut t = Trajectory::from_str(
            "[trajectory]\nname = \"line\"\neta_d = [\"t\", 0, 0, 0, 0, \"sin(t)\"]\n",
            "line.toml",
        )
        .unwrap();
        let all = t.with_derivatives();
        assert_eq!(all.len(), 18);
        let e = Trajectory::from_str(
            "[trajectory]\nname = \"x\"\neta_d = [\"t\", \"u\", 0, 0, 0, 0]\n",
            "x.toml",
        )
        .unwrap_err();
        assert_eq!(e.field, "trajectory.eta_d[1]");
    }

    #[test]
    fn sinusoids_add_the_terms_the_same_text_would() {
        let head = "[trajectory]\nname = \"w\"\n";
        let typed = format!(
            "{head}eta_d = [\"0.5*t\", 0, 0, 0, 0, \"cos(t)\"]\nsinusoids = [{{ axis = 0, amplitude = 0.3, omega = 0.7 }}, {{ axis = 0, amplitude = 0.1, omega = 2.5 }}, {{ axis = 5, amplitude = 0.2, omega = 0.4 }}]\n"
        );
        let text = format!(
            "{head}eta_d = [\"(0.5*t) + 0.3*sin(0.7*t) + 0.1*sin(2.5*t)\", 0, 0, 0, 0, \"(cos(t)) + 0.2*sin(0.4*t)\"]\n"
        );
        let values = |src: &str| {
            let mut t = Trajectory::from_str(src, "w.toml").unwrap();
            let outs = t.with_derivatives();
            let tape = crate::eval::Tape::new(&t.arena, &[t.time], &outs).unwrap();
            [0.0, 0.37, 4.2, 31.0].map(|x| tape.eval(&[x]))
        };
        let (a, b) = (values(&typed), values(&text));
        for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
        assert!(a[1][0] != 0.5 * 0.37, "the sinusoids were added");
        let bad = typed.replacen("axis = 5", "axis = 6", 1);
        let e = Trajectory::from_str(&bad, "w.toml").unwrap_err();
        assert_eq!(e.field, "trajectory.sinusoids[2].axis");
    }
}
