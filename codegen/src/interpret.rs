//! A model file that is not compiled in, run through the f64 interpreter: the same
//! kernels the generator would emit, derived at run time and evaluated on [`Tape`]s,
//! behind the same [`KernelTable`] interface as the compiled ones.

use std::cell::RefCell;
use std::path::Path;

use crate::derive::{DeriveError, derive};
use crate::eval::{Tape, TapeError};
use crate::interval::Interval;
use crate::model::{Model, ModelError};
use crate::table::{KernelSpec, KernelTable, ModelLayout, TableError, check, layout_of, specs_of};

/// Why a model could not be prepared for interpretation.
#[derive(Debug, thiserror::Error)]
pub enum InterpretError {
    /// The file did not parse.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The model cannot be turned into kernels.
    #[error(transparent)]
    Derive(#[from] DeriveError),
    /// A kernel could not be compiled to a tape (a generator bug).
    #[error("kernel `{kernel}`: {source}")]
    Tape {
        /// Kernel name.
        kernel: String,
        /// Why.
        source: TapeError,
    },
}

/// Every kernel of a model, interpreted.
pub struct InterpretedModel {
    name: String,
    sha256: String,
    specs: Vec<KernelSpec>,
    tapes: Vec<Tape>,
    layout: ModelLayout,
}

thread_local! {
    static SCRATCH: RefCell<(Vec<f64>, Vec<f64>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

impl InterpretedModel {
    /// Parse, derive and compile to tapes.
    pub fn from_model(model: &Model) -> Result<InterpretedModel, InterpretError> {
        let derived = derive(model)?;
        let mut tapes = Vec::with_capacity(derived.kernels.len());
        for k in &derived.kernels {
            let inputs: Vec<_> = k.inputs.iter().flat_map(|i| i.symbols.clone()).collect();
            let tape = Tape::new(&derived.arena, &inputs, &k.outputs).map_err(|source| {
                InterpretError::Tape {
                    kernel: k.name.clone(),
                    source,
                }
            })?;
            tapes.push(tape);
        }
        Ok(InterpretedModel {
            name: model.name.clone(),
            sha256: model.source_sha256.clone(),
            specs: specs_of(&derived.kernels),
            tapes,
            layout: layout_of(model, &derived),
        })
    }

    /// [`InterpretedModel::from_model`] of a file.
    pub fn from_file(path: &Path) -> Result<InterpretedModel, InterpretError> {
        InterpretedModel::from_model(&Model::from_file(path)?)
    }
}

impl KernelTable for InterpretedModel {
    fn model_name(&self) -> &str {
        &self.name
    }
    fn layout(&self) -> &ModelLayout {
        &self.layout
    }
    fn source_sha256(&self) -> &str {
        &self.sha256
    }
    fn specs(&self) -> &[KernelSpec] {
        &self.specs
    }
    fn compiled(&self) -> bool {
        false
    }
    fn eval(&self, kernel: usize, inputs: &[&[f64]], out: &mut [f64]) -> Result<(), TableError> {
        check(&self.name, &self.specs, kernel, inputs, out)?;
        SCRATCH.with(|s| {
            let (flat, scratch) = &mut *s.borrow_mut();
            flat.clear();
            for x in inputs {
                flat.extend_from_slice(x);
            }
            self.tapes[kernel].eval_into(flat, scratch, out);
        });
        Ok(())
    }
    fn eval_interval(
        &self,
        kernel: usize,
        inputs: &[&[Interval]],
        out: &mut [Interval],
    ) -> Result<(), TableError> {
        check(&self.name, &self.specs, kernel, inputs, out)?;
        let flat: Vec<Interval> = inputs.iter().flat_map(|x| x.iter().copied()).collect();
        out.copy_from_slice(&self.tapes[kernel].eval_interval(&flat));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interprets_the_toy_model_and_refuses_wrong_lengths() {
        let m = Model::from_str(include_str!("../../models/toy.toml"), "toy.toml").unwrap();
        let t = InterpretedModel::from_model(&m).unwrap();
        assert!(!t.compiled());
        let k = t.index("rotation").unwrap();
        let mut out = [0.0; 9];
        t.eval(k, &[&[0.0, 0.0, 0.0]], &mut out).unwrap();
        assert_eq!(out, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let e = t.eval(k, &[&[0.0, 0.0]], &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                TableError::Length {
                    expected: 3,
                    got: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = t.eval(k, &[], &mut out).unwrap_err();
        assert!(matches!(e, TableError::Arity { .. }));
        let e = t.eval(k, &[&[0.0; 3]], &mut [0.0; 4]).unwrap_err();
        assert!(e.to_string().contains("`out` must have 9 entries"), "{e}");
        assert!(t.index("no_such_kernel").is_err());
    }

    #[test]
    fn interval_evaluation_encloses_every_kernel_at_points_of_its_box() {
        let m = Model::from_str(include_str!("../../models/toy.toml"), "toy.toml").unwrap();
        let t = InterpretedModel::from_model(&m).unwrap();
        for (k, spec) in t.specs().iter().enumerate() {
            // a box around 0.3 in every input, and points at its ends and centre
            let boxes: Vec<Vec<Interval>> = spec
                .inputs
                .iter()
                .map(|(_, n)| vec![Interval::new(0.2, 0.4); *n])
                .collect();
            let refs: Vec<&[Interval]> = boxes.iter().map(|b| b.as_slice()).collect();
            let mut enclosure = vec![Interval::ENTIRE; spec.outputs];
            t.eval_interval(k, &refs, &mut enclosure).unwrap();
            for x in [0.2, 0.3, 0.4] {
                let points: Vec<Vec<f64>> = spec.inputs.iter().map(|(_, n)| vec![x; *n]).collect();
                let prefs: Vec<&[f64]> = points.iter().map(|p| p.as_slice()).collect();
                let mut out = vec![0.0; spec.outputs];
                t.eval(k, &prefs, &mut out).unwrap();
                for (v, iv) in out.iter().zip(&enclosure) {
                    let slack = 1e-12 * (1.0 + v.abs());
                    assert!(
                        !v.is_finite() || (iv.lo - slack <= *v && *v <= iv.hi + slack),
                        "{}: {v} outside {iv:?}",
                        spec.name
                    );
                }
            }
        }
    }
}
