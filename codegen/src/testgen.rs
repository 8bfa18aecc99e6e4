//! Deterministic random expression DAGs for property tests of the engine and of the
//! emitted code (the build script of `generated` compiles the same expressions).

use crate::expr::{Arena, NodeId};
use crate::kernel::{Kernel, KernelInput};

/// SplitMix64: a tiny deterministic generator (no dependency, same stream everywhere).
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, n)`.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A random expression over `vars`, defined and smooth on `vars ∈ [0.5, 1.5]`
/// (divisions and square roots only of expressions kept positive there).
pub fn random_expr(a: &mut Arena, r: &mut SplitMix, vars: &[NodeId], depth: u32) -> NodeId {
    if depth == 0 || r.below(4) == 0 {
        return if r.below(3) == 0 {
            a.constant((r.uniform(-2.0, 2.0) * 8.0).round() / 8.0)
        } else {
            vars[r.below(vars.len() as u64) as usize]
        };
    }
    let x = random_expr(a, r, vars, depth - 1);
    match r.below(10) {
        0 | 1 => {
            let y = random_expr(a, r, vars, depth - 1);
            a.add(x, y)
        }
        2 => {
            let y = random_expr(a, r, vars, depth - 1);
            a.sub(x, y)
        }
        3 | 4 => {
            let y = random_expr(a, r, vars, depth - 1);
            a.mul(x, y)
        }
        5 => {
            // x / (1 + y²) stays defined
            let y = random_expr(a, r, vars, depth - 1);
            let y2 = a.powi(y, 2);
            let den = a.linear_combination(&[(y2, 1.0)], 1.0);
            a.div(x, den)
        }
        6 => a.sin(x),
        7 => a.cos(x),
        8 => {
            let x2 = a.powi(x, 2);
            let pos = a.linear_combination(&[(x2, 1.0)], 1.0);
            a.sqrt(pos)
        }
        _ => a.atan(x),
    }
}

/// The kernels the property test compiles: `count` random expressions of three inputs.
pub fn random_kernels(seed: u64, count: usize) -> (Arena, Vec<Kernel>, Vec<NodeId>) {
    let mut a = Arena::new();
    let vars: Vec<NodeId> = ["a", "b", "c"].iter().map(|n| a.symbol(n)).collect();
    let mut r = SplitMix(seed);
    let mut kernels = Vec::new();
    for k in 0..count {
        let outs: Vec<NodeId> = (0..3)
            .map(|_| random_expr(&mut a, &mut r, &vars, 5))
            .collect();
        kernels.push(Kernel {
            name: format!("random_{k}"),
            summary: format!("Random expression set {k} (property test)."),
            equation: "none (test)".into(),
            inputs: vec![KernelInput {
                name: "x".into(),
                doc: "inputs a, b, c".into(),
                symbols: vars.clone(),
            }],
            rows: 3,
            cols: 1,
            outputs: outs,
        });
    }
    (a, kernels, vars)
}
