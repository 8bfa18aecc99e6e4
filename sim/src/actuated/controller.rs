//! A controller file (`models/controllers/`) compiled to tapes against its plant: the
//! commands, the internal states' rates and their initial values, evaluated by the
//! interpreter (docs/remus100.md, "Controllers as files").

use codegen::Tape;

use super::ActuatedPlant;
use crate::SimError;

/// Controller files built into the binary, by name.
pub const BUILTIN: &[(&str, &str)] = &[(
    "remus100-autopilot",
    include_str!("../../../models/controllers/remus100-autopilot.toml"),
)];

/// A controller ready to run: its laws as tapes over `[plant state, references, own
/// states]`.
#[derive(Clone, Debug)]
pub struct Controller {
    name: String,
    file: String,
    text: String,
    sha256: String,
    reference_names: Vec<String>,
    state_names: Vec<String>,
    commands: Tape,
    rates: Tape,
    initial: Tape,
}

impl Controller {
    /// A built-in controller by name, or a controller file, for `plant`.
    pub fn load(name_or_path: &str, plant: &ActuatedPlant) -> Result<Controller, SimError> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Controller::from_str(text, &format!("models/controllers/{name}.toml"), plant);
        }
        let text = std::fs::read_to_string(name_or_path).map_err(|e| SimError::Scenario {
            file: name_or_path.to_string(),
            field: "(file)".into(),
            message: format!(
                "neither a built-in controller ({}) nor a readable file: {e}",
                BUILTIN.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
            ),
        })?;
        Controller::from_str(&text, name_or_path, plant)
    }

    /// Parse controller text for `plant`; `file` names it in errors.
    pub fn from_str(text: &str, file: &str, plant: &ActuatedPlant) -> Result<Controller, SimError> {
        let err = |field: String, message: String| SimError::Scenario {
            file: file.to_string(),
            field,
            message,
        };
        let c = codegen::ControllerModel::from_str(text, file, plant.model())
            .map_err(|e| err(e.field.clone(), e.message.clone()))?;
        let tape = |outputs: &[codegen::NodeId]| {
            Tape::new(&c.arena, &c.arguments, outputs)
                .map_err(|e| err("(laws)".into(), e.to_string()))
        };
        Ok(Controller {
            commands: tape(&c.outputs)?,
            rates: tape(&c.rates)?,
            initial: tape(&c.initial)?,
            name: c.name.clone(),
            file: file.to_string(),
            text: text.to_string(),
            sha256: c.source_sha256.clone(),
            reference_names: c.reference_names.clone(),
            state_names: c.state_names.clone(),
        })
    }

    /// Controller name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file it came from.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The controller file's text (what a certificate parses again into expressions).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// SHA-256 of the controller file.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// The references it needs, by name.
    pub fn reference_names(&self) -> &[String] {
        &self.reference_names
    }

    /// Its internal states, by name.
    pub fn state_names(&self) -> &[String] {
        &self.state_names
    }

    fn arguments(plant_state: &[f64], references: &[f64], own: &[f64]) -> Vec<f64> {
        let mut x = Vec::with_capacity(plant_state.len() + references.len() + own.len());
        x.extend_from_slice(plant_state);
        x.extend_from_slice(references);
        x.extend_from_slice(own);
        x
    }

    /// The internal states at `t = 0`.
    pub fn initial_states(&self, plant_state: &[f64], references: &[f64]) -> Vec<f64> {
        let zeros = vec![0.0; self.state_names.len()];
        self.initial
            .eval(&Self::arguments(plant_state, references, &zeros))
    }

    /// The commands (one per plant input) and the internal states' rates.
    pub fn laws(
        &self,
        plant_state: &[f64],
        references: &[f64],
        own: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let x = Self::arguments(plant_state, references, own);
        (self.commands.eval(&x), self.rates.eval(&x))
    }
}
