//! A controller file (`models/controllers/`) compiled to tapes against its plant: the
//! commands, the internal states' rates and their initial values, evaluated by the
//! build's compiled kernels when the file is one in `models/controllers/` (same SHA-256),
//! else by the interpreter (docs/remus100.md, "Controllers as files").

use codegen::Tape;

use super::ActuatedPlant;
use crate::SimError;

/// Controller files built into the binary, by name.
pub const BUILTIN: &[(&str, &str)] = &[
    (
        "remus100-autopilot",
        include_str!("../../../models/controllers/remus100-autopilot.toml"),
    ),
    (
        "remus100-alos",
        include_str!("../../../models/controllers/remus100-alos.toml"),
    ),
    (
        "remus100-ismc",
        include_str!("../../../models/controllers/remus100-ismc.toml"),
    ),
    (
        "remus100-ccm",
        include_str!("../../../models/controllers/remus100-ccm.toml"),
    ),
];

/// A controller's waypoint guidance: which references the active leg's ends are, and when
/// the leg is done.
#[derive(Clone, Debug)]
pub struct Guidance {
    /// Indices into the references of the leg's start (one per coordinate).
    pub previous: Vec<usize>,
    /// Indices into the references of the leg's end.
    pub next: Vec<usize>,
    switch: Tape,
}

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
    guidance: Option<Guidance>,
    /// The build's compiled kernels of this very file for this very plant, when there are.
    compiled: Option<&'static generated::CompiledController>,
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
            .map_err(super::model_error)?;
        let tape = |outputs: &[codegen::NodeId]| {
            Tape::new(&c.arena, &c.arguments, outputs)
                .map_err(|e| err("(laws)".into(), e.to_string()))
        };
        let guidance = match &c.guidance {
            Some(g) => Some(Guidance {
                previous: g.previous.clone(),
                next: g.next.clone(),
                switch: tape(&[g.switch])?,
            }),
            None => None,
        };
        Ok(Controller {
            guidance,
            commands: tape(&c.outputs)?,
            rates: tape(&c.rates)?,
            initial: tape(&c.initial)?,
            name: c.name.clone(),
            file: file.to_string(),
            text: text.to_string(),
            sha256: c.source_sha256.clone(),
            reference_names: c.reference_names.clone(),
            state_names: c.state_names.clone(),
            compiled: plant.compiled().and_then(|m| {
                let mut all = m.controllers.iter();
                all.find(|k| k.sha256 == c.source_sha256)
            }),
        })
    }

    /// The same controller evaluated by the interpreter only (the compiled kernels'
    /// oracle).
    pub fn interpreted(mut self) -> Controller {
        self.compiled = None;
        self
    }

    /// Whether its laws run compiled.
    pub fn is_compiled(&self) -> bool {
        self.compiled.is_some()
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

    /// Its waypoint guidance, when the file has `[guidance]`.
    pub fn guidance(&self) -> Option<&Guidance> {
        self.guidance.as_ref()
    }

    /// Whether the guidance's active leg is done at this state (`switch ≥ 0`); false for a
    /// controller without guidance.
    pub fn leg_done(&self, plant_state: &[f64], references: &[f64], own: &[f64]) -> bool {
        let Some(g) = &self.guidance else {
            return false;
        };
        if let Some(f) = self.compiled.and_then(|c| c.switch) {
            let mut out = [0.0];
            if f(plant_state, references, own, &mut out).is_some() {
                return out[0] >= 0.0;
            }
        }
        g.switch
            .eval(&Self::arguments(plant_state, references, own))[0]
            >= 0.0
    }

    /// The internal states at `t = 0`.
    pub fn initial_states(&self, plant_state: &[f64], references: &[f64]) -> Vec<f64> {
        let zeros = vec![0.0; self.state_names.len()];
        if let Some(c) = self.compiled {
            let mut out = zeros.clone();
            if (c.initial)(plant_state, references, &mut out).is_some() {
                return out;
            }
        }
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
        if let Some(c) = self.compiled {
            let mut out = vec![0.0; self.commands.n_outputs() + own.len()];
            if (c.laws)(plant_state, references, own, &mut out).is_some() {
                let rates = out.split_off(self.commands.n_outputs());
                return (out, rates);
            }
        }
        let x = Self::arguments(plant_state, references, own);
        (self.commands.eval(&x), self.rates.eval(&x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_guidance_tables_name_file_line_and_field() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        let text = BUILTIN[1].1;
        let err = |t: &str| match Controller::from_str(t, "c.toml", &plant) {
            Err(SimError::Scenario { field, message, .. }) => (field, message),
            other => panic!("expected an error, got {other:?}"),
        };
        let (f, m) = err(&text.replacen("abs(within + to_go)", "abs(within + to_gone)", 1));
        assert_eq!(f, "guidance.switch");
        assert!(m.contains("to_gone") && m.contains("line"), "{m}");
        let short = text.replacen(
            "next = [\"x_next\", \"y_next\", \"z_next\"]",
            "next = [\"x_next\", \"y_next\"]",
            1,
        );
        assert_eq!(err(&short).0, "guidance.next");
        let clash = text.replacen("names = [\"n_ref\"]", "names = [\"n_ref\", \"x_k\"]", 1);
        assert_eq!(err(&clash).0, "guidance.previous");
        let unknown = text.replacen("n = \"n_ref\"", "n = \"n_ref\"\nthrust = \"1\"", 1);
        assert_eq!(err(&unknown).0, "outputs.thrust");
    }

    #[test]
    fn compiled_and_interpreted_controller_files_agree() {
        let plant = ActuatedPlant::load("remus100").unwrap();
        for (name, _) in BUILTIN {
            let compiled = Controller::load(name, &plant).unwrap();
            assert!(compiled.is_compiled(), "{name} is compiled");
            let interpreted = compiled.clone().interpreted();
            let n = compiled.reference_names().len();
            let m = compiled.state_names().len();
            for k in 0..100 {
                let v = |i: usize| ((k * 31 + i * 17) % 97) as f64 / 97.0 - 0.5;
                let x: Vec<f64> = (0..12).map(|i| 3.0 * v(i)).collect();
                let r: Vec<f64> = (0..n).map(|i| 20.0 * v(12 + i)).collect();
                let own: Vec<f64> = (0..m).map(|i| v(40 + i)).collect();
                let (a, b) = (compiled.laws(&x, &r, &own), interpreted.laws(&x, &r, &own));
                let all_a = a.0.iter().chain(&a.1);
                for (p, q) in all_a.zip(b.0.iter().chain(&b.1)) {
                    assert!(
                        (p - q).abs() <= 1e-10 * (1.0 + q.abs()),
                        "{name} {k}: {p} {q}"
                    );
                }
                let (ia, ib) = (
                    compiled.initial_states(&x, &r),
                    interpreted.initial_states(&x, &r),
                );
                assert_eq!(ia.len(), m);
                for (p, q) in ia.iter().zip(&ib) {
                    assert!((p - q).abs() <= 1e-10 * (1.0 + q.abs()), "{name} {k}");
                }
            }
        }
    }
}
