//! A kernel as the derivation produces it: a named, documented function from input
//! arrays of symbols to a row-major matrix of expressions. The emitter prints it as Rust
//! or C; the interpreter evaluates it on a tape.

use crate::expr::{Arena, NodeId};

/// One input argument of a kernel: a fixed-size `&[f64; N]` array of symbols.
#[derive(Clone, Debug)]
pub struct KernelInput {
    /// Argument name.
    pub name: String,
    /// What it is (documented on the kernel).
    pub doc: String,
    /// The symbols, in array order.
    pub symbols: Vec<NodeId>,
}

/// A kernel: a named, documented function from input arrays to a row-major matrix.
#[derive(Clone, Debug)]
pub struct Kernel {
    /// Function name.
    pub name: String,
    /// One-line summary.
    pub summary: String,
    /// Paper equation(s) implemented.
    pub equation: String,
    /// Inputs, in argument order.
    pub inputs: Vec<KernelInput>,
    /// Output rows.
    pub rows: usize,
    /// Output columns.
    pub cols: usize,
    /// Output expressions, row-major.
    pub outputs: Vec<NodeId>,
}

impl Kernel {
    /// Row-major `(row, col)` of every structurally non-zero output.
    pub fn nonzeros(&self, arena: &Arena) -> Vec<(usize, usize)> {
        self.outputs
            .iter()
            .enumerate()
            .filter(|(_, o)| !arena.is_zero(**o))
            .map(|(k, _)| (k / self.cols, k % self.cols))
            .collect()
    }
}
