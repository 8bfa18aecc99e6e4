//! Expression arena: immutable, hash-consed nodes in canonical form.
//!
//! Every node is built through [`Arena`], which applies cheap, local canonical forms
//! at construction: constant folding, n-ary sums with like-term collection (the sign
//! lives in the coefficient), n-ary products with integer exponents and exponent
//! collection, and arguments ordered by a *structural* key (symbol declaration order,
//! constant values, then recursively by children) — never by hash value or pointer.
//! Because children are always created before their parents, node ids are a
//! topological order of the DAG, which every traversal here exploits.

use std::cmp::Ordering;
use std::collections::HashMap;

/// Index of a node in an [`Arena`].
#[derive(Copy, Clone, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub struct NodeId(pub u32);

impl NodeId {
    /// The index as `usize`.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Unary elementary functions.
#[derive(Copy, Clone, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub enum Func {
    /// `sin`
    Sin,
    /// `cos`
    Cos,
    /// `|x|`
    Abs,
    /// `sign(x)` with `sign(0) = 0`
    Sign,
    /// `sqrt`
    Sqrt,
    /// `atan`
    Atan,
    /// `exp`
    Exp,
    /// natural logarithm `ln`
    Ln,
}

impl Func {
    /// Name used in model files and in messages.
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Abs => "abs",
            Func::Sign => "sign",
            Func::Sqrt => "sqrt",
            Func::Atan => "atan",
            Func::Exp => "exp",
            Func::Ln => "ln",
        }
    }

    /// Whether the emitter calls libm for it (counted and always `let`-bound).
    pub fn is_libm(self) -> bool {
        matches!(
            self,
            Func::Sin | Func::Cos | Func::Sqrt | Func::Atan | Func::Exp | Func::Ln
        )
    }

    /// Apply to a number (`sign(0) = 0`, unlike `f64::signum`).
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Func::Sin => x.sin(),
            Func::Cos => x.cos(),
            Func::Abs => x.abs(),
            Func::Sign => sign(x),
            Func::Sqrt => x.sqrt(),
            Func::Atan => x.atan(),
            Func::Exp => x.exp(),
            Func::Ln => x.ln(),
        }
    }
}

pub use kernel_api::sign;

/// A node. Floats are stored as bits so nodes can be hashed; `-0.0` is stored as `0.0`.
#[derive(Clone, PartialEq, Eq, Hash, Debug)]
pub enum Node {
    /// A numeric constant (bits of an `f64`).
    Const(u64),
    /// A symbol, by declaration index.
    Sym(u32),
    /// `constant + Σ coefficient·term`; terms are never constants or sums, sorted
    /// structurally, coefficients non-zero.
    Add {
        /// Bits of the constant part.
        constant: u64,
        /// `(term, bits of coefficient)`.
        terms: Vec<(NodeId, u64)>,
    },
    /// `Π factor^exponent` with non-zero integer exponents; factors are never
    /// constants, products or single scaled terms; sorted structurally.
    Mul(Vec<(NodeId, i32)>),
    /// A unary function.
    Func(Func, NodeId),
    /// `atan2(y, x)`.
    Atan2(NodeId, NodeId),
}

fn bits(x: f64) -> u64 {
    if x == 0.0 {
        0.0f64.to_bits()
    } else {
        x.to_bits()
    }
}

fn float(b: u64) -> f64 {
    f64::from_bits(b)
}

/// The arena of hash-consed nodes and the symbol table.
#[derive(Clone, Debug, Default)]
pub struct Arena {
    nodes: Vec<Node>,
    index: HashMap<Node, NodeId>,
    symbols: Vec<String>,
    symbol_ids: HashMap<String, NodeId>,
}

impl Arena {
    /// An empty arena.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the arena is empty.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The node behind an id.
    pub fn node(&self, id: NodeId) -> &Node {
        &self.nodes[id.index()]
    }

    /// Name of a symbol by its declaration index.
    pub fn symbol_name(&self, index: u32) -> &str {
        &self.symbols[index as usize]
    }

    /// The symbol node with this name, if it was declared.
    pub fn find_symbol(&self, name: &str) -> Option<NodeId> {
        self.symbol_ids.get(name).copied()
    }

    fn intern(&mut self, node: Node) -> NodeId {
        if let Some(&id) = self.index.get(&node) {
            return id;
        }
        let id = NodeId(u32::try_from(self.nodes.len()).expect("arena exceeds u32 nodes"));
        self.nodes.push(node.clone());
        self.index.insert(node, id);
        id
    }

    /// A constant. Non-finite values are stored (so folding never panics) and rejected
    /// by the emitter.
    pub fn constant(&mut self, value: f64) -> NodeId {
        self.intern(Node::Const(bits(value)))
    }

    /// `0`
    pub fn zero(&mut self) -> NodeId {
        self.constant(0.0)
    }

    /// `1`
    pub fn one(&mut self) -> NodeId {
        self.constant(1.0)
    }

    /// The symbol `name`, declared on first use (declaration order is the structural
    /// order of symbols).
    pub fn symbol(&mut self, name: &str) -> NodeId {
        if let Some(&id) = self.symbol_ids.get(name) {
            return id;
        }
        let index = u32::try_from(self.symbols.len()).expect("too many symbols");
        self.symbols.push(name.to_string());
        let id = self.intern(Node::Sym(index));
        self.symbol_ids.insert(name.to_string(), id);
        id
    }

    /// The value of a constant node.
    pub fn as_const(&self, id: NodeId) -> Option<f64> {
        match self.node(id) {
            Node::Const(b) => Some(float(*b)),
            _ => None,
        }
    }

    /// Whether the node is the constant zero.
    pub fn is_zero(&self, id: NodeId) -> bool {
        self.as_const(id) == Some(0.0)
    }

    /// Split a node into `(coefficient, unit term)`: `c·t ↦ (c, t)`, a constant `c ↦ (c, 1)`.
    pub fn split_coefficient(&mut self, id: NodeId) -> (f64, NodeId) {
        match self.coefficient_of(id) {
            (c, Some(t)) => (c, t),
            (c, None) => (c, self.one()),
        }
    }

    /// Like [`Arena::split_coefficient`] without touching the arena: `c·t ↦ (c, Some(t))`,
    /// a constant `c ↦ (c, None)`.
    pub fn coefficient_of(&self, id: NodeId) -> (f64, Option<NodeId>) {
        match self.node(id) {
            Node::Const(b) => (float(*b), None),
            Node::Add { constant, terms } if *constant == bits(0.0) && terms.len() == 1 => {
                (float(terms[0].1), Some(terms[0].0))
            }
            _ => (1.0, Some(id)),
        }
    }

    /// `a + b`
    pub fn add(&mut self, a: NodeId, b: NodeId) -> NodeId {
        self.linear_combination(&[(a, 1.0), (b, 1.0)], 0.0)
    }

    /// `a − b`
    pub fn sub(&mut self, a: NodeId, b: NodeId) -> NodeId {
        self.linear_combination(&[(a, 1.0), (b, -1.0)], 0.0)
    }

    /// `−a`
    pub fn neg(&mut self, a: NodeId) -> NodeId {
        self.linear_combination(&[(a, -1.0)], 0.0)
    }

    /// `c·a`
    pub fn scale(&mut self, a: NodeId, c: f64) -> NodeId {
        self.linear_combination(&[(a, c)], 0.0)
    }

    /// `Σ items`
    pub fn sum(&mut self, items: &[NodeId]) -> NodeId {
        let items: Vec<(NodeId, f64)> = items.iter().map(|&i| (i, 1.0)).collect();
        self.linear_combination(&items, 0.0)
    }

    /// `a·b`
    pub fn mul(&mut self, a: NodeId, b: NodeId) -> NodeId {
        self.product(&[(a, 1), (b, 1)])
    }

    /// `a / b`
    pub fn div(&mut self, a: NodeId, b: NodeId) -> NodeId {
        self.product(&[(a, 1), (b, -1)])
    }

    /// `a^n` for an integer `n`.
    pub fn powi(&mut self, a: NodeId, n: i32) -> NodeId {
        self.product(&[(a, n)])
    }

    /// `constant + Σ cᵢ·xᵢ`, canonicalised.
    pub fn linear_combination(&mut self, items: &[(NodeId, f64)], constant: f64) -> NodeId {
        let mut constant = constant;
        let mut terms: Vec<(NodeId, f64)> = Vec::with_capacity(items.len());
        for &(id, c) in items {
            if c == 0.0 {
                continue;
            }
            match self.node(id) {
                Node::Const(b) => constant += c * float(*b),
                Node::Add {
                    constant: k,
                    terms: ts,
                } => {
                    constant += c * float(*k);
                    for &(t, tc) in ts {
                        terms.push((t, c * float(tc)));
                    }
                }
                _ => terms.push((id, c)),
            }
        }
        terms.sort_by(|a, b| self.cmp_nodes(a.0, b.0));
        let mut merged: Vec<(NodeId, f64)> = Vec::with_capacity(terms.len());
        for (t, c) in terms {
            match merged.last_mut() {
                Some(last) if last.0 == t => last.1 += c,
                _ => merged.push((t, c)),
            }
        }
        merged.retain(|&(_, c)| c != 0.0);
        if merged.is_empty() {
            return self.constant(constant);
        }
        if constant == 0.0 && merged.len() == 1 && merged[0].1 == 1.0 {
            return merged[0].0;
        }
        let terms = merged.into_iter().map(|(t, c)| (t, bits(c))).collect();
        self.intern(Node::Add {
            constant: bits(constant),
            terms,
        })
    }

    fn push_factor(&self, id: NodeId, e: i32, coeff: &mut f64, factors: &mut Vec<(NodeId, i32)>) {
        match self.node(id) {
            Node::Const(b) => *coeff *= float(*b).powi(e),
            Node::Mul(fs) => {
                for &(f, fe) in fs {
                    factors.push((f, fe * e));
                }
            }
            Node::Add { constant, terms } if *constant == bits(0.0) && terms.len() == 1 => {
                *coeff *= float(terms[0].1).powi(e);
                self.push_factor(terms[0].0, e, coeff, factors);
            }
            _ => factors.push((id, e)),
        }
    }

    /// `Π xᵢ^eᵢ`, canonicalised (the numeric coefficient moves into a sum node).
    pub fn product(&mut self, items: &[(NodeId, i32)]) -> NodeId {
        let mut coeff = 1.0;
        let mut factors: Vec<(NodeId, i32)> = Vec::with_capacity(items.len());
        for &(id, e) in items {
            if e != 0 {
                self.push_factor(id, e, &mut coeff, &mut factors);
            }
        }
        factors.sort_by(|a, b| self.cmp_nodes(a.0, b.0));
        let mut merged: Vec<(NodeId, i32)> = Vec::with_capacity(factors.len());
        for (f, e) in factors {
            match merged.last_mut() {
                Some(last) if last.0 == f => last.1 += e,
                _ => merged.push((f, e)),
            }
        }
        merged.retain(|&(_, e)| e != 0);
        if coeff == 0.0 {
            return self.zero();
        }
        let core = match merged.len() {
            0 => return self.constant(coeff),
            1 if merged[0].1 == 1 => merged[0].0,
            _ => self.intern(Node::Mul(merged)),
        };
        if coeff == 1.0 {
            core
        } else {
            self.linear_combination(&[(core, coeff)], 0.0)
        }
    }

    /// A unary function, constant-folded.
    pub fn func(&mut self, f: Func, a: NodeId) -> NodeId {
        if let Some(x) = self.as_const(a) {
            return self.constant(f.apply(x));
        }
        match (f, self.node(a).clone()) {
            // |c·t| = |c|·|t|, sign(c·t) = sign(c)·sign(t)
            (Func::Abs, Node::Add { constant, terms })
                if constant == bits(0.0) && terms.len() == 1 =>
            {
                let inner = self.func(Func::Abs, terms[0].0);
                self.scale(inner, float(terms[0].1).abs())
            }
            (Func::Sign, Node::Add { constant, terms })
                if constant == bits(0.0) && terms.len() == 1 =>
            {
                let inner = self.func(Func::Sign, terms[0].0);
                self.scale(inner, sign(float(terms[0].1)))
            }
            (Func::Abs, Node::Func(Func::Abs, _)) => a,
            (Func::Sign, Node::Func(Func::Sign, _)) => a,
            _ => self.intern(Node::Func(f, a)),
        }
    }

    /// `sin a`
    pub fn sin(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Sin, a)
    }

    /// `cos a`
    pub fn cos(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Cos, a)
    }

    /// `tan a`, written as `sin a / cos a` so the kernel shares one sin and one cos per angle.
    pub fn tan(&mut self, a: NodeId) -> NodeId {
        let s = self.sin(a);
        let c = self.cos(a);
        self.div(s, c)
    }

    /// `|a|`
    pub fn abs(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Abs, a)
    }

    /// `sign a`, with `sign(0) = 0`.
    pub fn sign(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Sign, a)
    }

    /// `sqrt a`
    pub fn sqrt(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Sqrt, a)
    }

    /// `exp a`
    pub fn exp(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Exp, a)
    }

    /// `ln a`
    pub fn ln(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Ln, a)
    }

    /// `atan a`
    pub fn atan(&mut self, a: NodeId) -> NodeId {
        self.func(Func::Atan, a)
    }

    /// `atan2(y, x)`
    pub fn atan2(&mut self, y: NodeId, x: NodeId) -> NodeId {
        if let (Some(a), Some(b)) = (self.as_const(y), self.as_const(x)) {
            return self.constant(a.atan2(b));
        }
        self.intern(Node::Atan2(y, x))
    }

    fn rank(node: &Node) -> u8 {
        match node {
            Node::Const(_) => 0,
            Node::Sym(_) => 1,
            Node::Func(..) => 2,
            Node::Atan2(..) => 3,
            Node::Mul(_) => 4,
            Node::Add { .. } => 5,
        }
    }

    /// Structural total order of nodes: by kind, then symbol declaration order or
    /// constant value, then recursively by children. Independent of hashing and of
    /// the order in which unrelated nodes were created.
    pub fn cmp_nodes(&self, a: NodeId, b: NodeId) -> Ordering {
        if a == b {
            return Ordering::Equal;
        }
        let (na, nb) = (self.node(a), self.node(b));
        let r = Self::rank(na).cmp(&Self::rank(nb));
        if r != Ordering::Equal {
            return r;
        }
        match (na, nb) {
            (Node::Const(x), Node::Const(y)) => float(*x).total_cmp(&float(*y)),
            (Node::Sym(x), Node::Sym(y)) => x.cmp(y),
            (Node::Func(f, x), Node::Func(g, y)) => f.cmp(g).then_with(|| self.cmp_nodes(*x, *y)),
            (Node::Atan2(y1, x1), Node::Atan2(y2, x2)) => self
                .cmp_nodes(*y1, *y2)
                .then_with(|| self.cmp_nodes(*x1, *x2)),
            (Node::Mul(f1), Node::Mul(f2)) => {
                for (p, q) in f1.iter().zip(f2) {
                    let o = self.cmp_nodes(p.0, q.0).then(p.1.cmp(&q.1));
                    if o != Ordering::Equal {
                        return o;
                    }
                }
                f1.len().cmp(&f2.len())
            }
            (
                Node::Add {
                    constant: c1,
                    terms: t1,
                },
                Node::Add {
                    constant: c2,
                    terms: t2,
                },
            ) => {
                for (p, q) in t1.iter().zip(t2) {
                    let o = self
                        .cmp_nodes(p.0, q.0)
                        .then_with(|| float(p.1).total_cmp(&float(q.1)));
                    if o != Ordering::Equal {
                        return o;
                    }
                }
                t1.len()
                    .cmp(&t2.len())
                    .then_with(|| float(*c1).total_cmp(&float(*c2)))
            }
            _ => Ordering::Equal,
        }
    }

    /// Children of a node, in order.
    pub fn children(&self, id: NodeId) -> Vec<NodeId> {
        match self.node(id) {
            Node::Const(_) | Node::Sym(_) => vec![],
            Node::Add { terms, .. } => terms.iter().map(|t| t.0).collect(),
            Node::Mul(fs) => fs.iter().map(|f| f.0).collect(),
            Node::Func(_, a) => vec![*a],
            Node::Atan2(y, x) => vec![*y, *x],
        }
    }

    /// All nodes reachable from `roots`, in increasing id (= topological) order.
    pub fn reachable(&self, roots: &[NodeId]) -> Vec<NodeId> {
        let max = roots.iter().map(|r| r.index() + 1).max().unwrap_or(0);
        let mut mark = vec![false; max];
        for r in roots {
            mark[r.index()] = true;
        }
        for i in (0..max).rev() {
            if mark[i] {
                for c in self.children(NodeId(i as u32)) {
                    mark[c.index()] = true;
                }
            }
        }
        (0..max)
            .filter(|&i| mark[i])
            .map(|i| NodeId(i as u32))
            .collect()
    }

    /// Symbols (by node id) that the expressions depend on, in structural order.
    pub fn free_symbols(&self, roots: &[NodeId]) -> Vec<NodeId> {
        let mut syms: Vec<NodeId> = self
            .reachable(roots)
            .into_iter()
            .filter(|&id| matches!(self.node(id), Node::Sym(_)))
            .collect();
        syms.sort_by(|a, b| self.cmp_nodes(*a, *b));
        syms
    }

    /// Whether any of `roots` depends on any of `symbols`.
    pub fn depends_on(&self, roots: &[NodeId], symbols: &[NodeId]) -> bool {
        self.reachable(roots).iter().any(|id| symbols.contains(id))
    }

    /// Rebuild `roots` with nodes replaced by the given nodes (memoized over the DAG). Keys
    /// are usually symbols, but any node may be replaced (e.g. `|v|` by a fresh symbol).
    pub fn substitute(&mut self, roots: &[NodeId], map: &HashMap<NodeId, NodeId>) -> Vec<NodeId> {
        let order = self.reachable(roots);
        let mut new: HashMap<NodeId, NodeId> = HashMap::with_capacity(order.len());
        for &id in &order {
            if let Some(&r) = map.get(&id) {
                new.insert(id, r);
                continue;
            }
            let rebuilt = match self.node(id).clone() {
                Node::Const(_) | Node::Sym(_) => id,
                Node::Add { constant, terms } => {
                    let items: Vec<(NodeId, f64)> =
                        terms.iter().map(|&(t, c)| (new[&t], float(c))).collect();
                    self.linear_combination(&items, float(constant))
                }
                Node::Mul(fs) => {
                    let items: Vec<(NodeId, i32)> = fs.iter().map(|&(f, e)| (new[&f], e)).collect();
                    self.product(&items)
                }
                Node::Func(f, a) => {
                    let a = new[&a];
                    self.func(f, a)
                }
                Node::Atan2(y, x) => {
                    let (y, x) = (new[&y], new[&x]);
                    self.atan2(y, x)
                }
            };
            new.insert(id, rebuilt);
        }
        roots.iter().map(|r| new[r]).collect()
    }

    /// Forward-mode derivative of `roots` where each seeded symbol `s` has derivative
    /// `seeds[s]` and every other symbol is constant. With a single seed `x ↦ 1` this is
    /// `∂/∂x`; with several it is a directional derivative.
    pub fn derivative(&mut self, roots: &[NodeId], seeds: &HashMap<NodeId, NodeId>) -> Vec<NodeId> {
        let order = self.reachable(roots);
        let zero = self.zero();
        let mut d: HashMap<NodeId, NodeId> = HashMap::with_capacity(order.len());
        for &id in &order {
            let dn = match self.node(id).clone() {
                Node::Const(_) => zero,
                Node::Sym(_) => *seeds.get(&id).unwrap_or(&zero),
                Node::Add { terms, .. } => {
                    let items: Vec<(NodeId, f64)> =
                        terms.iter().map(|&(t, c)| (d[&t], float(c))).collect();
                    self.linear_combination(&items, 0.0)
                }
                Node::Mul(fs) => {
                    let mut items = Vec::new();
                    for j in 0..fs.len() {
                        let dj = d[&fs[j].0];
                        if self.is_zero(dj) {
                            continue;
                        }
                        let mut factors: Vec<(NodeId, i32)> = fs.clone();
                        factors[j].1 -= 1;
                        factors.push((dj, 1));
                        let term = self.product(&factors);
                        items.push((term, f64::from(fs[j].1)));
                    }
                    self.linear_combination(&items, 0.0)
                }
                Node::Func(f, a) => {
                    let da = d[&a];
                    if self.is_zero(da) {
                        zero
                    } else {
                        let outer = match f {
                            Func::Sin => self.cos(a),
                            Func::Cos => {
                                let s = self.sin(a);
                                self.neg(s)
                            }
                            Func::Abs => self.sign(a),
                            Func::Sign => zero,
                            Func::Sqrt => {
                                let r = self.sqrt(a);
                                let inv = self.powi(r, -1);
                                self.scale(inv, 0.5)
                            }
                            Func::Atan => {
                                let sq = self.powi(a, 2);
                                let den = self.linear_combination(&[(sq, 1.0)], 1.0);
                                self.powi(den, -1)
                            }
                            Func::Exp => self.exp(a),
                            Func::Ln => self.powi(a, -1),
                        };
                        self.mul(outer, da)
                    }
                }
                Node::Atan2(y, x) => {
                    let (dy, dx) = (d[&y], d[&x]);
                    if self.is_zero(dy) && self.is_zero(dx) {
                        zero
                    } else {
                        // (x dy − y dx) / (x² + y²)
                        let xdy = self.mul(x, dy);
                        let ydx = self.mul(y, dx);
                        let num = self.sub(xdy, ydx);
                        let x2 = self.powi(x, 2);
                        let y2 = self.powi(y, 2);
                        let den = self.add(x2, y2);
                        self.div(num, den)
                    }
                }
            };
            d.insert(id, dn);
        }
        roots.iter().map(|r| d[r]).collect()
    }

    /// `∂ roots / ∂ x` for one symbol.
    pub fn diff(&mut self, roots: &[NodeId], x: NodeId) -> Vec<NodeId> {
        let one = self.one();
        let seeds = HashMap::from([(x, one)]);
        self.derivative(roots, &seeds)
    }

    /// Jacobian `∂fᵢ/∂xⱼ`, row-major (`rows = f.len()`, `cols = x.len()`).
    pub fn jacobian(&mut self, f: &[NodeId], x: &[NodeId]) -> Vec<NodeId> {
        let mut cols: Vec<Vec<NodeId>> = Vec::with_capacity(x.len());
        for &xj in x {
            cols.push(self.diff(f, xj));
        }
        let mut out = Vec::with_capacity(f.len() * x.len());
        for i in 0..f.len() {
            for col in &cols {
                out.push(col[i]);
            }
        }
        out
    }

    /// Coefficients of `expr` in `symbols` and the remainder at `symbols = 0`, checking
    /// that `expr` is affine in them (every partial derivative free of `symbols`).
    pub fn linear_coefficients(
        &mut self,
        expr: NodeId,
        symbols: &[NodeId],
    ) -> Result<(Vec<NodeId>, NodeId), NonLinear> {
        let mut coeffs = Vec::with_capacity(symbols.len());
        for (k, &s) in symbols.iter().enumerate() {
            let c = self.diff(&[expr], s)[0];
            if self.depends_on(&[c], symbols) {
                let culprits = self
                    .free_symbols(&[c])
                    .into_iter()
                    .filter(|x| symbols.contains(x))
                    .map(|x| self.describe(x))
                    .collect();
                return Err(NonLinear {
                    symbol_index: k,
                    coefficient: self.describe(c),
                    culprits,
                });
            }
            coeffs.push(c);
        }
        let zero = self.zero();
        let map: HashMap<NodeId, NodeId> = symbols.iter().map(|&s| (s, zero)).collect();
        let rest = self.substitute(&[expr], &map)[0];
        Ok((coeffs, rest))
    }

    /// Count of distinct non-constant, non-symbol nodes reachable (a size measure).
    pub fn size(&self, roots: &[NodeId]) -> usize {
        self.reachable(roots)
            .into_iter()
            .filter(|&id| !matches!(self.node(id), Node::Const(_) | Node::Sym(_)))
            .count()
    }

    /// A readable infix rendering (for messages and tests; not for code generation).
    pub fn describe(&self, id: NodeId) -> String {
        match self.node(id) {
            Node::Const(b) => format!("{}", float(*b)),
            Node::Sym(i) => self.symbols[*i as usize].clone(),
            Node::Add { constant, terms } => {
                let mut s = String::new();
                for (k, &(t, c)) in terms.iter().enumerate() {
                    let c = float(c);
                    let body = self.describe_factor(t);
                    let mag = if c.abs() == 1.0 {
                        body
                    } else {
                        format!("{}*{}", c.abs(), body)
                    };
                    if k == 0 {
                        if c < 0.0 {
                            s.push('-');
                        }
                        s.push_str(&mag);
                    } else {
                        s.push_str(if c < 0.0 { " - " } else { " + " });
                        s.push_str(&mag);
                    }
                }
                let k = float(*constant);
                if k != 0.0 {
                    s.push_str(&format!(" {} {}", if k < 0.0 { "-" } else { "+" }, k.abs()));
                }
                format!("({s})")
            }
            Node::Mul(fs) => {
                let parts: Vec<String> = fs
                    .iter()
                    .map(|&(f, e)| {
                        if e == 1 {
                            self.describe_factor(f)
                        } else {
                            format!("{}^{}", self.describe_factor(f), e)
                        }
                    })
                    .collect();
                parts.join("*")
            }
            Node::Func(f, a) => format!("{}({})", f.name(), self.describe_bare(*a)),
            Node::Atan2(y, x) => format!(
                "atan2({}, {})",
                self.describe_bare(*y),
                self.describe_bare(*x)
            ),
        }
    }

    fn describe_factor(&self, id: NodeId) -> String {
        match self.node(id) {
            Node::Mul(_) => format!("({})", self.describe(id)),
            _ => self.describe(id),
        }
    }

    fn describe_bare(&self, id: NodeId) -> String {
        let s = self.describe(id);
        if matches!(self.node(id), Node::Add { .. }) {
            s[1..s.len() - 1].to_string()
        } else {
            s
        }
    }
}

/// An expression that is not affine in the requested symbols.
#[derive(Clone, Debug, PartialEq)]
pub struct NonLinear {
    /// Index (into the requested symbols) of the first symbol whose coefficient is not constant.
    pub symbol_index: usize,
    /// That coefficient, rendered.
    pub coefficient: String,
    /// The requested symbols it still depends on.
    pub culprits: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (Arena, NodeId, NodeId, NodeId) {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let w = a.symbol("w");
        (a, x, y, w)
    }

    #[test]
    fn exp_and_ln_differentiate_to_themselves_and_the_reciprocal() {
        let (mut a, x, _, _) = setup();
        let sq = a.powi(x, 2);
        let e = a.exp(sq);
        let l = a.ln(sq);
        let d = a.diff(&[e, l], x);
        let at =
            |a: &Arena, n: NodeId, v: f64| crate::eval::evaluate(a, &[n], &[x], &[v]).unwrap()[0];
        for v in [0.3, 1.7, -2.2] {
            let h = 1e-6;
            for (f, df) in [(e, d[0]), (l, d[1])] {
                let fd = (at(&a, f, v + h) - at(&a, f, v - h)) / (2.0 * h);
                let exact = at(&a, df, v);
                assert!(
                    (fd - exact).abs() <= 1e-6 * exact.abs().max(1.0),
                    "{v}: {fd} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn opposite_terms_cancel_to_exact_zero() {
        let (mut a, x, _, w) = setup();
        let c = a.symbol("c");
        let cw = a.mul(c, w);
        let neg = a.neg(cw);
        let s = a.add(cw, neg);
        assert!(a.is_zero(s));
        let g = a.sin(x);
        let minus_g = a.neg(g);
        let t = a.sum(&[g, w, minus_g]);
        assert_eq!(t, w);
    }

    #[test]
    fn order_of_arguments_does_not_matter() {
        let (mut a, x, y, w) = setup();
        let p = a.sum(&[x, y, w]);
        let q = a.sum(&[w, x, y]);
        assert_eq!(p, q);
        let m = a.product(&[(w, 1), (x, 2), (y, 1)]);
        let n = a.product(&[(y, 1), (x, 1), (w, 1), (x, 1)]);
        assert_eq!(m, n);
    }

    #[test]
    fn product_collects_exponents_and_folds_constants() {
        let (mut a, x, _, _) = setup();
        let two = a.constant(2.0);
        let p = a.product(&[(x, 1), (two, 1), (x, -1)]);
        assert_eq!(a.as_const(p), Some(2.0));
        let three_x = a.scale(x, 3.0);
        let sq = a.powi(three_x, 2);
        assert_eq!(a.describe(sq), "(9*(x^2))");
    }

    #[test]
    fn scaling_distributes_over_sums() {
        let (mut a, x, y, _) = setup();
        let s = a.add(x, y);
        let twice = a.scale(s, 2.0);
        let x2 = a.scale(x, 2.0);
        let y2 = a.scale(y, 2.0);
        let direct = a.add(x2, y2);
        assert_eq!(twice, direct);
    }

    #[test]
    fn sign_of_zero_is_zero() {
        let mut a = Arena::new();
        let z = a.zero();
        let s = a.sign(z);
        assert_eq!(a.as_const(s), Some(0.0));
        assert_eq!(sign(-0.0), 0.0);
        assert_eq!(sign(-2.0), -1.0);
    }

    #[test]
    fn derivatives_of_elementary_functions() {
        let (mut a, x, y, _) = setup();
        let s = a.sin(x);
        let d = a.diff(&[s], x)[0];
        assert_eq!(d, a.cos(x));
        let xy = a.mul(x, y);
        let d = a.diff(&[xy], x)[0];
        assert_eq!(d, y);
        let ab = a.abs(x);
        let d = a.diff(&[ab], x)[0];
        assert_eq!(d, a.sign(x));
        let t = a.tan(x);
        let d = a.diff(&[t], x)[0];
        // d tan = 1 + tan²  ⇔  cos^-2 · (cos² + sin²); the canonical form is sin²/cos² + 1
        assert_eq!(a.describe(d), "((sin(x)^2*cos(x)^-2) + 1)");
    }

    #[test]
    fn linear_coefficients_and_nonlinearity() {
        let (mut a, x, y, w) = setup();
        let wx = a.mul(w, x);
        let sy = a.sin(y);
        let e = a.sum(&[wx, sy]);
        let (c, rest) = a.linear_coefficients(e, &[w]).unwrap();
        assert_eq!(c[0], x);
        assert_eq!(rest, sy);
        let w2 = a.powi(w, 2);
        let err = a.linear_coefficients(w2, &[w]).unwrap_err();
        assert_eq!(err.culprits, vec!["w".to_string()]);
    }

    #[test]
    fn any_node_can_be_substituted() {
        let (mut a, x, y, _) = setup();
        let ax = a.abs(x);
        let e = a.mul(ax, y);
        let s = a.symbol("s");
        let r = a.substitute(&[e], &HashMap::from([(ax, s)]))[0];
        assert_eq!(r, a.mul(s, y));
    }

    #[test]
    fn substitution_recanonicalises() {
        let (mut a, x, y, _) = setup();
        let e = a.sub(x, y);
        let map = HashMap::from([(x, y)]);
        let s = a.substitute(&[e], &map)[0];
        assert!(a.is_zero(s));
    }
}
