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
        let scratch = self.interval_values(inputs);
        self.outputs.iter().map(|&s| scratch[s]).collect()
    }

    /// Whether every output is continuous on the box `inputs` as far as the tape can tell:
    /// every `sign(a)` whose argument's enclosure holds 0 (where it jumps) is used only as
    /// a factor of products that also hold `a` (so `sign(a)·a^k`, `k ≥ 1`, which is
    /// continuous: the `|a|·a` of a drag term differentiates to such products), and no
    /// `atan2` may reach its branch cut (`x ≤ 0` with `y` holding 0). With the other
    /// elementary functions finite on the box, the outputs are then Lipschitz there, and
    /// the interval extension of their symbolic derivatives encloses their generalized
    /// gradients (a `sign` that straddles 0 encloses `[−1, 1]`, the generalized gradient of
    /// `|x|` at 0) — what a mean-value argument over the box needs.
    pub fn continuous_on(&self, inputs: &[Interval]) -> bool {
        self.eval_interval_and_continuity(inputs).1
    }

    /// [`Tape::eval_interval`] and [`Tape::continuous_on`] from one interval evaluation.
    pub fn eval_interval_and_continuity(&self, inputs: &[Interval]) -> (Vec<Interval>, bool) {
        let scratch = self.interval_values(inputs);
        // the jumping signs: slot → the slot of their argument
        let jumps: std::collections::HashMap<usize, usize> = self
            .ops
            .iter()
            .enumerate()
            .filter_map(|(i, op)| match op {
                Op::Func(Func::Sign, a) => {
                    let x = scratch[*a];
                    (x.lo <= 0.0 && x.hi >= 0.0).then_some((i, *a))
                }
                _ => None,
            })
            .collect();
        let jumping = |s: &usize| jumps.contains_key(s);
        let damped = |fs: &[(usize, i32)]| {
            fs.iter().all(|(f, _)| {
                jumps
                    .get(f)
                    .is_none_or(|a| fs.iter().any(|(g, e)| g == a && *e >= 1))
            })
        };
        let continuous = jumps.is_empty()
            || (!self.outputs.iter().any(jumping)
                && self.ops.iter().all(|op| match op {
                    Op::Mul(fs) => damped(fs),
                    Op::Add { terms, .. } => !terms.iter().any(|(t, _)| jumping(t)),
                    Op::Func(_, a) => !jumping(a),
                    Op::Atan2(y, x) => !jumping(y) && !jumping(x),
                    Op::Const(_) | Op::Input(_) => true,
                }));
        let no_cut = self.ops.iter().all(|op| match op {
            Op::Atan2(y, x) => {
                let (yi, xi) = (scratch[*y], scratch[*x]);
                xi.lo > 0.0 || yi.lo > 0.0 || yi.hi < 0.0
            }
            _ => true,
        });
        let values = self.outputs.iter().map(|&s| scratch[s]).collect();
        (values, continuous && no_cut)
    }

    /// The interval value of every instruction.
    fn interval_values(&self, inputs: &[Interval]) -> Vec<Interval> {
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
        scratch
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
    fn continuity_on_a_box_sees_jumping_signs_and_the_atan2_cut() {
        let mut a = Arena::new();
        let (x, y) = (a.symbol("x"), a.symbol("y"));
        let iv = |lo: f64, hi: f64| Interval { lo, hi };
        // d(|x|·x)/dx = sign(x)·x + |x|: continuous, its sign damped by x
        let ax = a.abs(x);
        let drag = a.mul(ax, x);
        let d = a.jacobian(&[drag], &[x]);
        let t = Tape::new(&a, &[x, y], &d).unwrap();
        assert!(t.continuous_on(&[iv(-1.0, 1.0), iv(0.0, 0.0)]));
        // sign(x) + x jumps at 0; away from 0 it does not
        let sx = a.sign(x);
        let jump = a.add(sx, x);
        let t = Tape::new(&a, &[x, y], &[jump]).unwrap();
        assert!(!t.continuous_on(&[iv(-1.0, 1.0), iv(0.0, 0.0)]));
        assert!(t.continuous_on(&[iv(0.5, 1.0), iv(0.0, 0.0)]));
        // sign(x)·y is not damped by x
        let undamped = a.mul(sx, y);
        let t = Tape::new(&a, &[x, y], &[undamped]).unwrap();
        assert!(!t.continuous_on(&[iv(-1.0, 1.0), iv(1.0, 2.0)]));
        // atan2 is continuous unless the box may reach x ≤ 0 with y = 0
        let angle = a.atan2(y, x);
        let t = Tape::new(&a, &[x, y], &[angle]).unwrap();
        assert!(t.continuous_on(&[iv(0.1, 1.0), iv(-1.0, 1.0)]));
        assert!(t.continuous_on(&[iv(-1.0, 1.0), iv(0.5, 1.0)]));
        assert!(!t.continuous_on(&[iv(-1.0, 1.0), iv(-1.0, 1.0)]));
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
