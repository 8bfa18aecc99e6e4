//! Controllers written as data (`docs/remus100.md`, "Controllers as files"): a TOML file
//! whose laws are expressions in the plant's states, the references a scenario gives,
//! the controller's own states (integrators, reference filters) and its parameters. This
//! module parses one against an actuated model (names must match the model's states and
//! inputs) into expressions: one command per plant input, the rate of each internal state,
//! and each internal state's initial value (an expression of the plant's state and the
//! references at `t = 0`).

use std::collections::{BTreeMap, HashMap};

use serde::Deserialize;
use toml::Spanned;

use super::{
    ActuatedModel, Ctx, ModelError, SExpr, check_free, is_identifier, names_list,
    numeric_parameters, parse_cell, resolve_table, sha256_hex,
};
use crate::expr::{Arena, NodeId};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeta {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    /// The model it is written for.
    plant: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReferences {
    names: Spanned<Vec<Spanned<String>>>,
}

/// `[guidance]`: the references a scenario's waypoint list sets (the active leg's two
/// ends), and when the leg is done.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGuidance {
    /// The leg's start, one name per coordinate (`[x_k, y_k]` or `[x_k, y_k, z_k]`).
    previous: Spanned<Vec<Spanned<String>>>,
    /// The leg's end, as many names.
    next: Spanned<Vec<Spanned<String>>>,
    /// The leg is done (the next one starts) when this is ≥ 0.
    switch: SExpr,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawState {
    initial: SExpr,
    rate: SExpr,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawController {
    controller: RawMeta,
    #[serde(default)]
    references: Option<RawReferences>,
    #[serde(default)]
    guidance: Option<RawGuidance>,
    #[serde(default)]
    parameters: BTreeMap<String, SExpr>,
    #[serde(default)]
    states: BTreeMap<String, RawState>,
    #[serde(default)]
    definitions: BTreeMap<String, SExpr>,
    outputs: BTreeMap<String, SExpr>,
}

/// Waypoint guidance: which references a scenario's waypoint list sets, and when a leg is
/// done (docs/remus100.md, "Guidance").
#[derive(Clone, Debug)]
pub struct GuidanceLaw {
    /// Indices into the references of the leg's start, one per coordinate.
    pub previous: Vec<usize>,
    /// Indices into the references of the leg's end.
    pub next: Vec<usize>,
    /// The leg is done when this is ≥ 0 (of the same arguments as every law).
    pub switch: NodeId,
}

/// A parsed controller: its symbols and laws.
#[derive(Clone, Debug)]
pub struct ControllerModel {
    /// Controller name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// File it came from.
    pub file: String,
    /// SHA-256 of the file's bytes.
    pub source_sha256: String,
    /// The arena.
    pub arena: Arena,
    /// The plant's twelve state symbols (`η`, `ν`).
    pub plant_states: Vec<NodeId>,
    /// Reference symbols, and their names.
    pub references: Vec<NodeId>,
    /// Reference names.
    pub reference_names: Vec<String>,
    /// Internal state symbols, and their names.
    pub states: Vec<NodeId>,
    /// Internal state names.
    pub state_names: Vec<String>,
    /// Each internal state's value at `t = 0` (of the plant's state and the references).
    pub initial: Vec<NodeId>,
    /// Each internal state's rate.
    pub rates: Vec<NodeId>,
    /// The command for each plant input, in the model's input order.
    pub outputs: Vec<NodeId>,
    /// Every law's inputs, in order: the plant's state, the references, the internal
    /// states.
    pub arguments: Vec<NodeId>,
    /// Waypoint guidance, when the file has a `[guidance]` table.
    pub guidance: Option<GuidanceLaw>,
}

impl ControllerModel {
    /// Parse controller text for `plant`; `file` names it in errors.
    pub fn from_str(
        text: &str,
        file: &str,
        plant: &ActuatedModel,
    ) -> Result<ControllerModel, ModelError> {
        let ctx = Ctx { file, text };
        let raw: RawController = toml::from_str(text).map_err(|e| ctx.toml_err(e))?;
        let name = raw.controller.name.get_ref().clone();
        if !is_identifier(&name) {
            let span = Some(raw.controller.name.span());
            return Err(ctx.err(span, "controller.name", "must be an identifier"));
        }
        if raw.controller.plant.get_ref() != &plant.name {
            return Err(ctx.err(
                Some(raw.controller.plant.span()),
                "controller.plant",
                format!(
                    "written for `{}`, not for the model `{}`",
                    raw.controller.plant.get_ref(),
                    plant.name
                ),
            ));
        }
        // the plant's arena: its state and input symbols are the controller's, so the two
        // compose into one closed loop ([`ControllerModel::closed_loop`])
        let mut arena = plant.arena.clone();
        let mut scope: HashMap<String, NodeId> = HashMap::new();
        let declare = |arena: &mut Arena, scope: &mut HashMap<String, NodeId>, n: &str| {
            let s = arena.symbol(n);
            scope.insert(n.to_string(), s);
            s
        };
        let plant_states: Vec<NodeId> = plant
            .state_names
            .iter()
            .map(|n| declare(&mut arena, &mut scope, n))
            .collect();
        let mut reference_names = match &raw.references {
            Some(r) => names_list(&ctx, "references.names", &r.names, None)?,
            None => Vec::new(),
        };
        let guided = guidance_names(&ctx, raw.guidance.as_ref(), &mut reference_names)?;
        declared(&ctx, "references.names", &reference_names, &scope, &arena)?;
        let references: Vec<NodeId> = reference_names
            .iter()
            .map(|n| declare(&mut arena, &mut scope, n))
            .collect();
        let state_names: Vec<String> = raw.states.keys().cloned().collect();
        declared(&ctx, "states", &state_names, &scope, &arena)?;
        let states: Vec<NodeId> = state_names
            .iter()
            .map(|n| declare(&mut arena, &mut scope, n))
            .collect();
        let parameters = numeric_parameters(&ctx, &raw.parameters, &mut arena, &scope)?;
        for (n, v) in &parameters {
            let c = arena.constant(*v);
            scope.insert(n.clone(), c);
        }
        resolve_table(
            &ctx,
            "definitions",
            &raw.definitions,
            &mut arena,
            &mut scope,
        )?;
        let arguments: Vec<NodeId> = plant_states
            .iter()
            .chain(&references)
            .chain(&states)
            .copied()
            .collect();
        let mut initial = Vec::new();
        let mut rates = Vec::new();
        let at_start: Vec<NodeId> = plant_states.iter().chain(&references).copied().collect();
        for (n, s) in &raw.states {
            let field = format!("states.{n}.initial");
            let i = parse_cell(&ctx, &field, &s.initial, &mut arena, &scope)?;
            check_free(&ctx, &arena, &field, s.initial.span(), &[i], &at_start)?;
            initial.push(i);
            let field = format!("states.{n}.rate");
            let r = parse_cell(&ctx, &field, &s.rate, &mut arena, &scope)?;
            check_free(&ctx, &arena, &field, s.rate.span(), &[r], &arguments)?;
            rates.push(r);
        }
        let outputs = outputs(&ctx, &raw.outputs, plant, &mut arena, &scope, &arguments)?;
        let guidance = match (&raw.guidance, guided) {
            (Some(g), Some((previous, next))) => {
                let field = "guidance.switch";
                let switch = parse_cell(&ctx, field, &g.switch, &mut arena, &scope)?;
                check_free(&ctx, &arena, field, g.switch.span(), &[switch], &arguments)?;
                Some(GuidanceLaw {
                    previous,
                    next,
                    switch,
                })
            }
            _ => None,
        };
        Ok(ControllerModel {
            name,
            description: raw.controller.description.clone(),
            file: file.to_string(),
            source_sha256: sha256_hex(text.as_bytes()),
            arena,
            plant_states,
            references,
            reference_names,
            states,
            state_names,
            initial,
            rates,
            outputs,
            arguments,
            guidance,
        })
    }
}

/// The indices among the references of a leg's start and of its end.
type LegEnds = (Vec<usize>, Vec<usize>);

/// `[guidance]`'s names appended to the references; the indices of the leg's start and
/// end among them.
fn guidance_names(
    ctx: &Ctx,
    raw: Option<&RawGuidance>,
    references: &mut Vec<String>,
) -> Result<Option<LegEnds>, ModelError> {
    let Some(g) = raw else { return Ok(None) };
    let previous = names_list(ctx, "guidance.previous", &g.previous, None)?;
    let next = names_list(ctx, "guidance.next", &g.next, Some(previous.len()))?;
    if !(2..=3).contains(&previous.len()) {
        return Err(ctx.err(
            Some(g.previous.span()),
            "guidance.previous",
            "a waypoint has 2 (x, y) or 3 (x, y, z) coordinates",
        ));
    }
    let mut index = |field: &str, names: Vec<String>| {
        let mut out = Vec::new();
        for n in names {
            if references.contains(&n) {
                let message = format!("`{n}` is already a reference (or repeated here)");
                return Err(ctx.err(None, field, message));
            }
            references.push(n);
            out.push(references.len() - 1);
        }
        Ok(out)
    };
    let p = index("guidance.previous", previous)?;
    let n = index("guidance.next", next)?;
    Ok(Some((p, n)))
}

/// New names may not repeat a plant state's, input's or parameter's, or a reference's.
fn declared(
    ctx: &Ctx,
    field: &str,
    names: &[String],
    scope: &HashMap<String, NodeId>,
    arena: &Arena,
) -> Result<(), ModelError> {
    let taken = |n: &String| scope.contains_key(n) || arena.find_symbol(n).is_some();
    match names.iter().find(|n| taken(n) || !is_identifier(n)) {
        Some(n) => Err(ctx.err(
            None,
            format!("{field}.{n}"),
            format!("`{n}` is not a usable name here (a plant state's or already declared)"),
        )),
        None => Ok(()),
    }
}

/// `[outputs]`: one command per plant input, in the model's input order.
fn outputs(
    ctx: &Ctx,
    raw: &BTreeMap<String, SExpr>,
    plant: &ActuatedModel,
    arena: &mut Arena,
    scope: &HashMap<String, NodeId>,
    arguments: &[NodeId],
) -> Result<Vec<NodeId>, ModelError> {
    if let Some(extra) = raw.keys().find(|k| !plant.input_names.contains(k)) {
        return Err(ctx.err(
            Some(raw[extra].span()),
            format!("outputs.{extra}"),
            format!(
                "`{extra}` is not an input of `{}` ({})",
                plant.name,
                plant.input_names.join(", ")
            ),
        ));
    }
    let mut out = Vec::new();
    for input in &plant.input_names {
        let Some(e) = raw.get(input) else {
            let message = format!("missing: the command for the input `{input}`");
            return Err(ctx.err(None, format!("outputs.{input}"), message));
        };
        let field = format!("outputs.{input}");
        let node = parse_cell(ctx, &field, e, arena, scope)?;
        check_free(ctx, arena, &field, e.span(), &[node], arguments)?;
        out.push(node);
    }
    Ok(out)
}

/// The closed loop of an actuated plant and a controller, as expressions in one arena.
#[derive(Clone, Debug)]
pub struct ClosedLoopExpressions {
    /// The arena (the controller's, with the lags added).
    pub arena: Arena,
    /// The state: `η`, `ν`, the inputs' positions (the plant's input symbols), the
    /// controller's states.
    pub state: Vec<NodeId>,
    /// Its names, in order.
    pub state_names: Vec<String>,
    /// The rate of each state: the plant's right-hand side at the inputs' positions, the
    /// lags `(command − position)/T`, the controller's rates. The commands enter
    /// unclamped: the expressions are the loop's where every command lies within its
    /// limits.
    pub rates: Vec<NodeId>,
    /// The commands, one per input.
    pub commands: Vec<NodeId>,
    /// Every expression's other inputs, in order: the references, then the plant's
    /// kernel parameters (`Θ`).
    pub parameters: Vec<NodeId>,
}

impl ControllerModel {
    /// The closed loop with `plant` (the model this controller was parsed against). An
    /// input without a lag (time constant 0) is refused: its position would be the
    /// command itself, not a state.
    pub fn closed_loop(&self, plant: &ActuatedModel) -> Result<ClosedLoopExpressions, ModelError> {
        let mut arena = self.arena.clone();
        let mut rates: Vec<NodeId> = plant.rhs.clone();
        for (i, &t) in plant.input_time_constants.iter().enumerate() {
            if t <= 0.0 {
                return Err(ModelError {
                    file: plant.file.clone(),
                    line: None,
                    field: format!("inputs.time_constants[{i}]"),
                    message: "a closed loop needs every input lagged (time constant > 0)".into(),
                });
            }
            let diff = arena.sub(self.outputs[i], plant.inputs[i]);
            rates.push(arena.scale(diff, 1.0 / t));
        }
        rates.extend(&self.rates);
        let mut state_names = plant.state_names.clone();
        state_names.extend(plant.input_names.iter().cloned());
        state_names.extend(self.state_names.iter().map(|n| format!("controller.{n}")));
        Ok(ClosedLoopExpressions {
            arena,
            state: self
                .plant_states
                .iter()
                .chain(&plant.inputs)
                .chain(&self.states)
                .copied()
                .collect(),
            state_names,
            rates,
            commands: self.outputs.clone(),
            parameters: self
                .references
                .iter()
                .chain(&plant.theta)
                .copied()
                .collect(),
        })
    }
}
