//! Interpreter of expression DAGs, in f64 and in interval arithmetic: the reference
//! evaluator in tests, the interval enclosures of the verifier, and the
//! way to evaluate a model (or a user trajectory) that has not been compiled.

use crate::expr::{Arena, Func, Node, NodeId};
use crate::interval::Interval;

/// `f` over an interval.
fn apply_interval(f: Func, x: Interval) -> Interval {
    match f {
        Func::Sin => x.sin(),
        Func::Cos => x.cos(),
        Func::Abs => x.abs(),
        Func::Sign => x.sign(),
        Func::Sqrt => x.sqrt(),
        Func::Atan => x.atan(),
        Func::Exp => x.exp(),
        Func::Ln => x.ln(),
    }
}

/// One instruction of a compiled tape.
#[derive(Clone, Debug)]
enum Op {
    Const(f64),
    Input(usize),
    Add {
        constant: f64,
        terms: Vec<(usize, f64)>,
    },
    Mul(Vec<(usize, i32)>),
    Func(crate::expr::Func, usize),
    Atan2(usize, usize),
}

/// A straight-line program evaluating some outputs from some input symbols.
#[derive(Clone, Debug)]
pub struct Tape {
    ops: Vec<Op>,
    outputs: Vec<usize>,
    n_inputs: usize,
}

/// Error building a tape.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TapeError {
    /// The outputs depend on a symbol that is not among the inputs.
    #[error("expression depends on symbol `{0}`, which is not an input")]
    UnboundSymbol(String),
}

impl Tape {
    /// Compile `outputs` as functions of the symbols `inputs` (in that order).
    pub fn new(arena: &Arena, inputs: &[NodeId], outputs: &[NodeId]) -> Result<Tape, TapeError> {
        let order = arena.reachable(outputs);
        let mut slot = vec![usize::MAX; order.last().map_or(0, |l| l.index() + 1)];
        let mut ops = Vec::with_capacity(order.len());
        for &id in &order {
            let op = match arena.node(id) {
                Node::Const(b) => Op::Const(f64::from_bits(*b)),
                Node::Sym(i) => match inputs.iter().position(|&s| s == id) {
                    Some(k) => Op::Input(k),
                    None => {
                        return Err(TapeError::UnboundSymbol(arena.symbol_name(*i).to_string()));
                    }
                },
                Node::Add { constant, terms } => Op::Add {
                    constant: f64::from_bits(*constant),
                    terms: terms
                        .iter()
                        .map(|&(t, c)| (slot[t.index()], f64::from_bits(c)))
                        .collect(),
                },
                Node::Mul(fs) => Op::Mul(fs.iter().map(|&(f, e)| (slot[f.index()], e)).collect()),
                Node::Func(f, a) => Op::Func(*f, slot[a.index()]),
                Node::Atan2(y, x) => Op::Atan2(slot[y.index()], slot[x.index()]),
            };
            slot[id.index()] = ops.len();
            ops.push(op);
        }
        Ok(Tape {
            outputs: outputs.iter().map(|o| slot[o.index()]).collect(),
            ops,
            n_inputs: inputs.len(),
        })
    }

    /// Number of inputs expected.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// Number of outputs produced.
    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Evaluate; `scratch` is reused between calls to avoid allocation.
    pub fn eval_into(&self, inputs: &[f64], scratch: &mut Vec<f64>, out: &mut [f64]) {
        assert_eq!(inputs.len(), self.n_inputs, "tape input length");
        assert_eq!(out.len(), self.outputs.len(), "tape output length");
        scratch.clear();
        for op in &self.ops {
            let v = match op {
                Op::Const(c) => *c,
                Op::Input(k) => inputs[*k],
                Op::Add { constant, terms } => terms
                    .iter()
                    .fold(*constant, |acc, &(t, c)| acc + c * scratch[t]),
                Op::Mul(fs) => fs.iter().fold(1.0, |acc, &(f, e)| {
                    let x = scratch[f];
                    acc * if e == 1 { x } else { x.powi(e) }
                }),
                Op::Func(f, a) => f.apply(scratch[*a]),
                Op::Atan2(y, x) => scratch[*y].atan2(scratch[*x]),
            };
            scratch.push(v);
        }
        for (o, &s) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[s];
        }
    }

    /// Evaluate in interval arithmetic: every output encloses the exact (real) value of its
    /// expression for every choice of inputs inside `inputs` (see [`crate::interval`]).
    pub fn eval_interval(&self, inputs: &[Interval]) -> Vec<Interval> {
        assert_eq!(inputs.len(), self.n_inputs, "tape input length");
        let mut scratch: Vec<Interval> = Vec::with_capacity(self.ops.len());
        for op in &self.ops {
            let v = match op {
                Op::Const(c) => Interval::from(*c),
                Op::Input(k) => inputs[*k],
                Op::Add { constant, terms } => terms
                    .iter()
                    .fold(Interval::from(*constant), |acc, &(t, c)| {
                        acc + c * scratch[t]
                    }),
                Op::Mul(fs) => fs.iter().fold(Interval::point(1.0), |acc, &(f, e)| {
                    acc * scratch[f].powi(e)
                }),
                Op::Func(f, a) => apply_interval(*f, scratch[*a]),
                Op::Atan2(y, x) => scratch[*y].atan2(scratch[*x]),
            };
            scratch.push(v);
        }
        self.outputs.iter().map(|&s| scratch[s]).collect()
    }

    /// Evaluate into a new vector.
    pub fn eval(&self, inputs: &[f64]) -> Vec<f64> {
        let mut scratch = Vec::with_capacity(self.ops.len());
        let mut out = vec![0.0; self.outputs.len()];
        self.eval_into(inputs, &mut scratch, &mut out);
        out
    }
}

/// Evaluate expressions once with a symbol-value lookup (convenience for tests).
pub fn evaluate(
    arena: &Arena,
    outputs: &[NodeId],
    inputs: &[NodeId],
    values: &[f64],
) -> Result<Vec<f64>, TapeError> {
    Ok(Tape::new(arena, inputs, outputs)?.eval(values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluates_a_small_expression() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let s = a.sin(x);
        let p = a.mul(s, y);
        let q = a.powi(y, -2);
        let e = a.add(p, q);
        let v = evaluate(&a, &[e], &[x, y], &[0.5, 2.0]).unwrap();
        assert!((v[0] - (0.5f64.sin() * 2.0 + 0.25)).abs() < 1e-15);
    }

    #[test]
    fn unbound_symbol_is_an_error() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let e = a.add(x, y);
        assert_eq!(
            Tape::new(&a, &[x], &[e]).unwrap_err(),
            TapeError::UnboundSymbol("y".into())
        );
    }
}
