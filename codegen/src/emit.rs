//! Rust emitter: schedules a kernel's DAG (common subexpressions as `let`s) and prints
//! one pure, branch-free, allocation-free `pub fn` per kernel with `quote!` token trees
//! formatted by `prettyplease`.
//!
//! Schedule: a deterministic depth-first post-order from the outputs. A node is bound
//! with `let` when it is used twice or more, when it is a libm call, or when it is the
//! base of a square; every other node is inlined into its single parent. Operation
//! counts are measured on exactly the code that is printed.

use std::collections::HashMap;

use proc_macro2::{Ident, Literal, Span, TokenStream};
use quote::{format_ident, quote};

use crate::expr::{Arena, Func, Node, NodeId};
use crate::schedule::{EmissionGraph, EmissionNode};

pub use crate::kernel::{Kernel, KernelInput};

/// Operation counts of an emitted kernel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpCount {
    /// `+ - * /` and negations (plus `abs`, `sign`).
    pub arithmetic: usize,
    /// `sin cos sqrt atan atan2 powi`.
    pub libm: usize,
}

impl OpCount {
    /// Total operations.
    pub fn total(&self) -> usize {
        self.arithmetic + self.libm
    }
}

/// Kernels with at least this many printed operations dispatch at run time to a copy
/// compiled for AVX (below it, the branch and the call cost more than they save). AVX,
/// not AVX2: on the closed-loop right-hand side AVX2 made LLVM's straight-line
/// vectoriser emit more shuffles and the kernel slower (71.8 ns against 62.7 ns).
pub const DISPATCH_MIN_OPS: usize = 100;

pub use kernel_api::package::{Dialect, Float};

/// Where a kernel body is printed for: the host kernels (Rust, `f64`, `std`) or a
/// standalone export (Rust `core` only, or C99 without `math.h`; `f64` or `f32`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Target {
    /// Language.
    pub dialect: Dialect,
    /// Float type.
    pub float: Float,
    /// Only `core` (no `f64::abs`, `sqrt`, …): helpers `abs` and `sign` instead.
    pub core_only: bool,
}

impl Target {
    /// The in-tree kernels: Rust, `f64`, `std`.
    pub const HOST: Target = Target {
        dialect: Dialect::Rust,
        float: Float::F64,
        core_only: false,
    };
}

/// A kernel printed as tokens, with its measured cost.
#[derive(Clone, Debug)]
pub struct EmittedKernel {
    /// Kernel name.
    pub name: String,
    /// Token stream of the function and its constants.
    pub tokens: TokenStream,
    /// Counted operations.
    pub ops: OpCount,
    /// Structural non-zeros.
    pub nonzeros: usize,
    /// Output shape.
    pub shape: (usize, usize),
}

/// Errors that stop code generation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EmitError {
    /// A constant in the kernel is NaN or infinite.
    #[error("kernel `{kernel}`: output {index} contains the non-finite constant {value}")]
    NonFinite {
        /// Kernel.
        kernel: String,
        /// Row-major output index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The kernel depends on a symbol that none of its inputs provides.
    #[error("kernel `{kernel}`: output {index} depends on `{symbol}`, which is not an input")]
    Unbound {
        /// Kernel.
        kernel: String,
        /// Output index.
        index: usize,
        /// Symbol name.
        symbol: String,
    },
    /// The same symbol appears in two inputs.
    #[error("kernel `{kernel}`: symbol `{symbol}` appears in two inputs")]
    DuplicateInput {
        /// Kernel.
        kernel: String,
        /// Symbol.
        symbol: String,
    },
}

const KEYWORDS: &[&str] = &[
    "as", "async", "await", "break", "const", "continue", "crate", "dyn", "else", "enum", "extern",
    "false", "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub",
    "ref", "return", "self", "Self", "static", "struct", "super", "trait", "true", "type",
    "unsafe", "use", "where", "while", "abstract", "become", "box", "do", "final", "macro",
    "override", "priv", "typeof", "unsized", "virtual", "yield", "try", "gen", "sign", "f64",
    "abs", "sin_cos", "Real",
];

fn local_name(symbol: &str, input: &str, index: usize, taken: &[String]) -> String {
    let valid = symbol
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && symbol
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_');
    let temp_like = symbol.len() > 1
        && symbol.starts_with('t')
        && symbol[1..].chars().all(|c| c.is_ascii_digit());
    let mut name = if valid && !temp_like && !KEYWORDS.contains(&symbol) {
        symbol.to_string()
    } else {
        format!("{input}_{index}")
    };
    while taken.contains(&name) {
        name.push('_');
    }
    name
}

/// A literal printed round-trip exact for `f64` (the shortest representation that parses
/// back to the same bits); the value must be finite and non-negative (signs are
/// operators). For a target: `f32` literals are the shortest text of `v as f32` (rounded
/// once), and C `float` literals carry the `f` suffix.
pub fn literal_for(v: f64, target: Target) -> TokenStream {
    debug_assert!(v.is_finite() && v >= 0.0);
    match (target.dialect, target.float) {
        (_, Float::F64) => {
            let lit = Literal::f64_unsuffixed(v);
            quote!(#lit)
        }
        (Dialect::Rust, Float::F32) => {
            let lit = Literal::f32_unsuffixed(v as f32);
            quote!(#lit)
        }
        (Dialect::C, Float::F32) => {
            let text = format!("{}f", Literal::f32_unsuffixed(v as f32));
            text.parse()
                .expect("a float literal with an `f` suffix is one token")
        }
    }
}

struct Emitter<'a> {
    arena: &'a Arena,
    g: EmissionGraph,
    uses: Vec<usize>,
    /// Nodes bound with `let` to keep inlined expressions shallow.
    forced: Vec<bool>,
    bound: HashMap<usize, TokenStream>,
    locals: HashMap<usize, Ident>,
    ops: OpCount,
    target: Target,
}

/// Precedence of an emitted expression: 1 sum, 2 product, 3 unary, 4 atom.
type Prec = u8;

impl Emitter<'_> {
    fn emission_children(&self, id: usize) -> Vec<(usize, usize)> {
        match &self.g.nodes[id] {
            EmissionNode::Mul(fs) => fs
                .iter()
                .map(|&(f, e)| (self.g.resolve(f), if e.abs() == 2 { 2 } else { 1 }))
                .collect(),
            _ => self.g.children(id).into_iter().map(|c| (c, 1)).collect(),
        }
    }

    fn needs_binding(&self, id: usize) -> bool {
        match &self.g.nodes[id] {
            EmissionNode::Const(_) | EmissionNode::Sym(_) | EmissionNode::Alias(_) => false,
            EmissionNode::Func(f, _) if f.is_libm() => true,
            EmissionNode::Atan2(..) => true,
            _ => self.uses[id] >= 2 || self.forced[id],
        }
    }

    fn lit(&self, v: f64) -> TokenStream {
        literal_for(v, self.target)
    }

    fn wrap(e: (TokenStream, Prec), min: Prec) -> TokenStream {
        let (t, p) = e;
        if p >= min { t } else { quote!((#t)) }
    }

    /// A call of `f` on an argument (`arg` as printed, `arg4` parenthesised as an atom).
    fn call(&self, f: Func, arg: TokenStream, arg4: TokenStream) -> TokenStream {
        let c = self.target.dialect == Dialect::C;
        let std = self.target == Target::HOST;
        match f {
            Func::Sin if c => quote!(auv_sin_cos(#arg).s),
            Func::Cos if c => quote!(auv_sin_cos(#arg).c),
            Func::Sin => quote!(sin_cos(#arg).0),
            Func::Cos => quote!(sin_cos(#arg).1),
            Func::Abs if c => quote!(auv_fabs(#arg)),
            Func::Sign if c => quote!(auv_sign(#arg)),
            Func::Abs if !std => quote!(abs(#arg)),
            Func::Abs => quote!(#arg4.abs()),
            Func::Sign => quote!(sign(#arg)),
            // C: the packages' own (no libm), by names that do not clash with <math.h>
            Func::Sqrt if c => quote!(auv_sqrt(#arg)),
            Func::Atan if c => quote!(auv_atan(#arg)),
            Func::Exp if c => quote!(exp(#arg)),
            Func::Ln if c => quote!(log(#arg)),
            Func::Sqrt if !std => quote!(sqrt(#arg)),
            Func::Atan if !std => quote!(atan(#arg)),
            Func::Sqrt => quote!(#arg4.sqrt()),
            Func::Atan => quote!(#arg4.atan()),
            Func::Exp => quote!(#arg4.exp()),
            Func::Ln => quote!(#arg4.ln()),
        }
    }

    fn reference(&mut self, id: usize) -> (TokenStream, Prec) {
        let id = self.g.resolve(id);
        if let Some(i) = self.bound.get(&id) {
            return (i.clone(), 4);
        }
        if let Some(i) = self.locals.get(&id) {
            return (quote!(#i), 4);
        }
        if let EmissionNode::Const(v) = self.g.nodes[id] {
            if v < 0.0 {
                let l = self.lit(-v);
                return (quote!(-#l), 3);
            }
            return (self.lit(v), 4);
        }
        self.build(id)
    }

    fn product_tokens(&mut self, items: &[(usize, i32)]) -> Option<(TokenStream, Prec)> {
        if let [(f, e)] = items
            && e.abs() == 1
        {
            return Some(self.reference(*f));
        }
        let mut acc: Option<TokenStream> = None;
        for &(f, e) in items {
            let e = e.unsigned_abs();
            let base = self.reference(f);
            let piece = match e {
                1 => Self::wrap(base, 2),
                2 => {
                    let b = Self::wrap(base, 3);
                    self.ops.arithmetic += 1;
                    quote!(#b * #b)
                }
                _ => {
                    let n = Literal::i32_unsuffixed(e as i32);
                    self.ops.libm += 1;
                    if self.target == Target::HOST {
                        let b = Self::wrap(base, 4);
                        quote!(#b.powi(#n))
                    } else {
                        // exports refuse these kernels before printing (see
                        // `unsupported_functions`); printed for completeness
                        let b = base.0;
                        quote!(powi(#b, #n))
                    }
                }
            };
            acc = Some(match acc {
                None => piece,
                Some(a) => {
                    self.ops.arithmetic += 1;
                    quote!(#a * #piece)
                }
            });
        }
        acc.map(|t| (t, 2))
    }

    fn build(&mut self, id: usize) -> (TokenStream, Prec) {
        let id = self.g.resolve(id);
        match self.g.nodes[id].clone() {
            EmissionNode::Const(_) | EmissionNode::Sym(_) | EmissionNode::Alias(_) => {
                self.reference(id)
            }
            EmissionNode::Add { constant, terms } => {
                let mut pieces: Vec<(bool, TokenStream)> = Vec::new();
                for &(t, c) in &terms {
                    let base = self.reference(t);
                    let mag = if c.abs() == 1.0 {
                        Self::wrap(base, 2)
                    } else {
                        let l = self.lit(c.abs());
                        let b = Self::wrap(base, 3);
                        self.ops.arithmetic += 1;
                        quote!(#l * #b)
                    };
                    pieces.push((c < 0.0, mag));
                }
                if constant != 0.0 {
                    pieces.push((constant < 0.0, self.lit(constant.abs())));
                }
                if pieces.is_empty() {
                    return (self.lit(0.0), 4);
                }
                let head_index = pieces.iter().position(|p| !p.0);
                let (mut acc, mut prec) = match head_index {
                    Some(i) => {
                        let (_, t) = pieces.remove(i);
                        (t, 2)
                    }
                    None => {
                        let (_, t) = pieces.remove(0);
                        self.ops.arithmetic += 1;
                        // `-x` where x is a product: the unary minus binds to the first
                        // factor, which is numerically identical; keep product precedence.
                        // A product that already starts with a minus (a negative constant
                        // factor) is parenthesised rather than printed as `--`.
                        let starts_negative = matches!(
                            t.clone().into_iter().next(),
                            Some(proc_macro2::TokenTree::Punct(p)) if p.as_char() == '-'
                        );
                        if starts_negative {
                            (quote!(-(#t)), 2)
                        } else {
                            (quote!(-#t), 2)
                        }
                    }
                };
                for (neg, t) in pieces {
                    self.ops.arithmetic += 1;
                    acc = if neg {
                        quote!(#acc - #t)
                    } else {
                        quote!(#acc + #t)
                    };
                    prec = 1;
                }
                (acc, prec)
            }
            EmissionNode::Mul(fs) => {
                let num: Vec<(usize, i32)> = fs.iter().copied().filter(|f| f.1 > 0).collect();
                let den: Vec<(usize, i32)> = fs.iter().copied().filter(|f| f.1 < 0).collect();
                let n = self.product_tokens(&num);
                match self.product_tokens(&den) {
                    None => n.unwrap_or_else(|| (self.lit(1.0), 4)),
                    Some(d) => {
                        self.ops.arithmetic += 1;
                        let d = Self::wrap(d, 3);
                        match n {
                            Some(n) => {
                                let n = Self::wrap(n, 2);
                                (quote!(#n / #d), 2)
                            }
                            None => {
                                let one = self.lit(1.0);
                                (quote!(#one / #d), 2)
                            }
                        }
                    }
                }
            }
            EmissionNode::Func(f, a) => {
                let arg = self.reference(a);
                let arg4 = Self::wrap(arg.clone(), 4);
                if f.is_libm() {
                    self.ops.libm += 1;
                } else {
                    self.ops.arithmetic += 1;
                }
                let t = self.call(f, arg.0, arg4);
                (t, 4)
            }
            EmissionNode::Atan2(y, x) => {
                let y = self.reference(y);
                let x = self.reference(x).0;
                self.ops.libm += 1;
                match (self.target.dialect, self.target.core_only) {
                    (Dialect::C, _) => {
                        let y = y.0;
                        (quote!(auv_atan2(#y, #x)), 4)
                    }
                    (Dialect::Rust, true) => {
                        let y = y.0;
                        (quote!(atan2(#y, #x)), 4)
                    }
                    _ => {
                        let y = Self::wrap(y, 4);
                        (quote!(#y.atan2(#x)), 4)
                    }
                }
            }
        }
    }
}

/// For every sine or cosine node in `order`: its argument and the sine and cosine nodes
/// of that argument (either may be absent), so both come from one `sin_cos` call.
fn trig_pairs(
    g: &EmissionGraph,
    order: &[usize],
) -> HashMap<usize, (usize, Option<usize>, Option<usize>)> {
    let mut by_arg: HashMap<usize, (Option<usize>, Option<usize>)> = HashMap::new();
    for &id in order {
        match g.nodes[id] {
            EmissionNode::Func(Func::Sin, a) => {
                by_arg.entry(g.resolve(a)).or_default().0 = Some(id)
            }
            EmissionNode::Func(Func::Cos, a) => {
                by_arg.entry(g.resolve(a)).or_default().1 = Some(id)
            }
            _ => {}
        }
    }
    let mut out = HashMap::new();
    for (arg, (sin, cos)) in by_arg {
        for id in [sin, cos].into_iter().flatten() {
            out.insert(id, (arg, sin, cos));
        }
    }
    out
}

impl Emitter<'_> {
    /// `let (s, c) = sin_cos(arg);` binding the sine and the cosine node (an absent one
    /// is `_`): one libm call per angle.
    fn bind_sin_cos(
        &mut self,
        arg: usize,
        sin: Option<usize>,
        cos: Option<usize>,
        temp: &mut usize,
    ) -> TokenStream {
        let a = self.reference(arg).0;
        self.ops.libm += 1;
        if self.target.dialect == Dialect::C {
            let ident = format_ident!("t{}", *temp);
            *temp += 1;
            if let Some(id) = sin {
                self.bound.insert(id, quote!(#ident.s));
            }
            if let Some(id) = cos {
                self.bound.insert(id, quote!(#ident.c));
            }
            return quote!(const auv_sc #ident = auv_sin_cos(#a););
        }
        let mut names = Vec::new();
        for node in [sin, cos] {
            names.push(match node {
                Some(id) => {
                    let ident = format_ident!("t{}", *temp);
                    *temp += 1;
                    self.bound.insert(id, quote!(#ident));
                    quote!(#ident)
                }
                None => quote!(_),
            });
        }
        let (s, c) = (&names[0], &names[1]);
        quote!(let (#s, #c) = sin_cos(#a);)
    }

    /// `let name = value;` (Rust) or `const double name = value;` (C).
    fn bind(&self, name: &Ident, value: TokenStream) -> TokenStream {
        match self.target.dialect {
            Dialect::Rust => quote!(let #name = #value;),
            Dialect::C => {
                let ty = format_ident!("{}", self.target.float.type_name(Dialect::C));
                quote!(const #ty #name = #value;)
            }
        }
    }
}

/// Refuse kernels with duplicate inputs, unbound symbols or non-finite constants.
fn validate(arena: &Arena, kernel: &Kernel) -> Result<(), EmitError> {
    let mut sym_input: HashMap<NodeId, (usize, usize)> = HashMap::new();
    for (g, input) in kernel.inputs.iter().enumerate() {
        for (i, &s) in input.symbols.iter().enumerate() {
            if sym_input.insert(s, (g, i)).is_some() {
                return Err(EmitError::DuplicateInput {
                    kernel: kernel.name.clone(),
                    symbol: arena.describe(s),
                });
            }
        }
    }
    for (index, &o) in kernel.outputs.iter().enumerate() {
        for id in arena.reachable(&[o]) {
            let bad = match arena.node(id) {
                Node::Const(b) => Some(*b),
                Node::Add { constant, terms } => std::iter::once(*constant)
                    .chain(terms.iter().map(|t| t.1))
                    .find(|b| !f64::from_bits(*b).is_finite()),
                _ => None,
            };
            if let Some(b) = bad
                && !f64::from_bits(b).is_finite()
            {
                return Err(EmitError::NonFinite {
                    kernel: kernel.name.clone(),
                    index,
                    value: f64::from_bits(b),
                });
            }
            if matches!(arena.node(id), Node::Sym(_)) && !sym_input.contains_key(&id) {
                return Err(EmitError::Unbound {
                    kernel: kernel.name.clone(),
                    index,
                    symbol: arena.describe(id),
                });
            }
        }
    }
    Ok(())
}

/// The emission graph a kernel is printed from: deterministic pass orders, keeping the
/// first that prints the fewest operations (the same graph for every [`Target`], so an
/// export computes exactly what the host kernel computes).
fn best_graph(arena: &Arena, kernel: &Kernel) -> Result<(EmissionGraph, KernelBody), EmitError> {
    validate(arena, kernel)?;
    // P = product pairs, S = sum factors, B = (scaled) sub-sums of sums computed
    // anyway. Value numbering and shared reciprocals run last in every order. These
    // four are the ones that win on the bundled models (a variant restricted to common
    // denominators never did once B existed, and was removed).
    const ORDERS: [&str; 4] = ["PSP", "SPSP", "PSPB", "PSPBSP"];
    let mut best: Option<(EmissionGraph, KernelBody)> = None;
    for (variant, order) in ORDERS.iter().enumerate() {
        let mut g = EmissionGraph::from_arena(arena, &kernel.outputs);
        for pass in order.chars() {
            match pass {
                'P' => g.extract_product_pairs(),
                'S' => g.extract_sum_factors(),
                _ => g.extract_scaled_subsums(),
            }
        }
        g.merge_duplicates();
        g.extract_reciprocals();
        assert!(
            !g.has_cycle(),
            "pass order {variant} made a cycle in kernel {}",
            kernel.name
        );
        let body = emit_body(arena, kernel, g.clone(), Target::HOST);
        if best
            .as_ref()
            .is_none_or(|b| body.ops.total() < b.1.ops.total())
        {
            best = Some((g, body));
        }
    }
    Ok(best.expect("every pass order was emitted"))
}

/// Emit one kernel (function and its `SHAPE`, `NONZEROS` and `OPS` constants).
pub fn emit_kernel(arena: &Arena, kernel: &Kernel) -> Result<EmittedKernel, EmitError> {
    let (_, body) = best_graph(arena, kernel)?;
    Ok(host_kernel(arena, kernel, body))
}

/// A kernel's printed body for a target: input bindings, intermediate bindings, and one
/// expression per output (structural zeros as `0.0`).
#[derive(Clone, Debug)]
pub struct KernelBody {
    /// `let name = input[i];` per used input symbol.
    pub prologue: Vec<TokenStream>,
    /// Intermediate bindings, in evaluation order.
    pub body: Vec<TokenStream>,
    /// Output expressions, row-major.
    pub outputs: Vec<TokenStream>,
    /// Operations printed.
    pub ops: OpCount,
}

/// The body of `kernel` printed for `target`, from the same graph as the host kernel.
pub fn emit_kernel_body(
    arena: &Arena,
    kernel: &Kernel,
    target: Target,
) -> Result<KernelBody, EmitError> {
    let (g, host) = best_graph(arena, kernel)?;
    Ok(if target == Target::HOST {
        host
    } else {
        emit_body(arena, kernel, g, target)
    })
}

fn emit_body(arena: &Arena, kernel: &Kernel, g: EmissionGraph, target: Target) -> KernelBody {
    let uses = g.use_counts();
    let forced = vec![false; g.nodes.len()];
    let mut em = Emitter {
        arena,
        g,
        uses,
        forced,
        bound: HashMap::new(),
        locals: HashMap::new(),
        ops: OpCount::default(),
        target,
    };
    // Deterministic post-order from the outputs (squares count as two uses).
    let mut order: Vec<usize> = Vec::new();
    let mut visited = vec![false; em.g.nodes.len()];
    let mut weighted = vec![0usize; em.g.nodes.len()];
    for &o in &em.g.outputs {
        weighted[em.g.resolve(o)] += 1;
    }
    let mut stack: Vec<(usize, bool)> =
        em.g.outputs
            .iter()
            .rev()
            .map(|&o| (em.g.resolve(o), false))
            .collect();
    while let Some((id, expanded)) = stack.pop() {
        if expanded {
            order.push(id);
            continue;
        }
        if visited[id] {
            continue;
        }
        visited[id] = true;
        let children = em.emission_children(id);
        for &(c, w) in &children {
            weighted[c] += w;
        }
        stack.push((id, true));
        for &(c, _) in children.iter().rev() {
            if !visited[c] {
                stack.push((c, false));
            }
        }
    }
    em.uses = weighted;
    // Bound the depth of inlined expressions (deep nesting overflows printers and rustc).
    let mut depth = vec![0usize; em.g.nodes.len()];
    for &id in &order {
        let d = em
            .emission_children(id)
            .iter()
            .map(|&(c, _)| if em.needs_binding(c) { 0 } else { depth[c] })
            .max()
            .unwrap_or(0)
            + 1;
        if d > 32
            && !matches!(
                em.g.nodes[id],
                EmissionNode::Const(_) | EmissionNode::Sym(_) | EmissionNode::Alias(_)
            )
        {
            em.forced[id] = true;
            depth[id] = 0;
        } else {
            depth[id] = d;
        }
    }
    // Input bindings.
    let sym_eid: HashMap<NodeId, usize> =
        em.g.nodes
            .iter()
            .enumerate()
            .filter_map(|(e, n)| {
                if let EmissionNode::Sym(s) = n {
                    Some((*s, e))
                } else {
                    None
                }
            })
            .collect();
    let mut taken: Vec<String> = kernel.inputs.iter().map(|i| i.name.clone()).collect();
    let mut prologue = Vec::new();
    for input in &kernel.inputs {
        let arr = format_ident!("{}", input.name);
        for (i, &s) in input.symbols.iter().enumerate() {
            let Some(&e) = sym_eid.get(&s) else { continue };
            if !visited[e] {
                continue;
            }
            let Node::Sym(si) = em.arena.node(s) else {
                continue;
            };
            let name = local_name(em.arena.symbol_name(*si), &input.name, i, &taken);
            taken.push(name.clone());
            let ident = Ident::new(&name, Span::call_site());
            let idx = Literal::usize_unsuffixed(i);
            prologue.push(em.bind(&ident, quote!(#arr[#idx])));
            em.locals.insert(e, ident);
        }
    }
    let mut body = Vec::new();
    let mut temp = 0usize;
    let trig = trig_pairs(&em.g, &order);
    for &id in &order {
        if em.bound.contains_key(&id) {
            // the partner of a sine or cosine already bound by one `sin_cos` call
            continue;
        }
        if let Some(&(arg, sin, cos)) = trig.get(&id) {
            body.push(em.bind_sin_cos(arg, sin, cos, &mut temp));
        } else if em.needs_binding(id) {
            let (t, _) = em.build(id);
            let ident = format_ident!("t{}", temp);
            temp += 1;
            body.push(em.bind(&ident, t));
            em.bound.insert(id, quote!(#ident));
        }
    }
    let mut outs = Vec::with_capacity(kernel.outputs.len());
    for (k, &o) in kernel.outputs.iter().enumerate() {
        if arena.is_zero(o) {
            outs.push(em.lit(0.0));
        } else {
            let e = em.g.outputs[k];
            outs.push(em.reference(e).0);
        }
    }
    KernelBody {
        prologue,
        body,
        outputs: outs,
        ops: em.ops,
    }
}

/// The host kernel around a body: public entry with run-time dispatch, the portable body,
/// and the `SHAPE`, `NONZEROS` and `OPS` constants.
fn host_kernel(arena: &Arena, kernel: &Kernel, b: KernelBody) -> EmittedKernel {
    let KernelBody {
        prologue,
        body,
        outputs: outs,
        ops,
    } = b;
    let nonzeros = kernel.nonzeros(arena);
    let nnz = nonzeros.len();
    let n_out = kernel.outputs.len();
    let fname = format_ident!("{}", kernel.name);
    let upper = kernel.name.to_uppercase();
    let shape_c = format_ident!("{}_SHAPE", upper);
    let nz_c = format_ident!("{}_NONZEROS", upper);
    let ops_c = format_ident!("{}_OPS", upper);
    let args: Vec<TokenStream> = kernel
        .inputs
        .iter()
        .map(|i| {
            let n = format_ident!("{}", i.name);
            let len = Literal::usize_unsuffixed(i.symbols.len());
            quote!(#n: &[f64; #len])
        })
        .collect();
    let n_out_l = Literal::usize_unsuffixed(n_out);
    let mut doc = vec![
        kernel.summary.clone(),
        String::new(),
        format!("Paper: {}.", kernel.equation),
        String::new(),
        format!(
            "Output: {}×{} row-major `[f64; {}]`, {} structural non-zeros.",
            kernel.rows, kernel.cols, n_out, nnz
        ),
        format!(
            "Cost: {} operations ({} arithmetic, {} libm calls).",
            ops.total(),
            ops.arithmetic,
            ops.libm
        ),
        String::new(),
        "Inputs:".to_string(),
    ];
    for i in &kernel.inputs {
        doc.push(format!("- `{}` ({}): {}", i.name, i.symbols.len(), i.doc));
    }
    let doc_attrs: Vec<TokenStream> = doc
        .iter()
        .map(|d| {
            let s = if d.is_empty() {
                String::new()
            } else {
                format!(" {d}")
            };
            quote!(#[doc = #s])
        })
        .collect();
    let rows_l = Literal::usize_unsuffixed(kernel.rows);
    let cols_l = Literal::usize_unsuffixed(kernel.cols);
    let nnz_l = Literal::usize_unsuffixed(nnz);
    let nz_items: Vec<TokenStream> = nonzeros
        .iter()
        .map(|&(r, c)| {
            let r = Literal::usize_unsuffixed(r);
            let c = Literal::usize_unsuffixed(c);
            quote!((#r, #c))
        })
        .collect();
    let ops_l = Literal::usize_unsuffixed(ops.total());
    let shape_doc = format!(" Shape `(rows, cols)` of [`{}`].", kernel.name);
    let nz_doc = format!(
        " Structural non-zeros `(row, col)` of [`{}`], row-major.",
        kernel.name
    );
    let ops_doc = format!(" Operation count of [`{}`].", kernel.name);
    let portable = format_ident!("{}_portable", kernel.name);
    let features = if ops.total() >= DISPATCH_MIN_OPS {
        vec![("avx", format_ident!("{}_avx", kernel.name))]
    } else {
        Vec::new()
    };
    let dispatch_doc = if features.is_empty() {
        quote!()
    } else {
        quote! {
            ///
            /// On x86-64 CPUs with AVX (detected at run time) this calls a copy compiled
            /// for AVX: three-operand instructions, fewer register copies, the same IEEE
            /// operations (Rust never fuses multiplies and adds), so the results are
            /// bit-identical to the portable path.
        }
    };
    let entry = dispatch(&Dispatch {
        docs: quote! {
            #(#doc_attrs)*
            #dispatch_doc
        },
        entry: &fname,
        portable: &portable,
        generics: quote!(),
        turbofish: quote!(),
        args: &args,
        ret: quote!([f64; #n_out_l]),
        names: &input_idents(kernel),
        features: &features,
    });
    let portable_doc = format!(
        " The body of [`{}`] for any CPU (always inlined).",
        kernel.name
    );
    let tokens = quote! {
        #entry

        #[doc = #portable_doc]
        #[doc(hidden)]
        #[inline(always)]
        pub fn #portable(#(#args),*) -> [f64; #n_out_l] {
            #(#prologue)*
            #(#body)*
            [#(#outs),*]
        }
        #[doc = #shape_doc]
        pub const #shape_c: (usize, usize) = (#rows_l, #cols_l);
        #[doc = #nz_doc]
        pub const #nz_c: [(usize, usize); #nnz_l] = [#(#nz_items),*];
        #[doc = #ops_doc]
        pub const #ops_c: usize = #ops_l;
    };
    EmittedKernel {
        name: kernel.name.clone(),
        tokens,
        ops,
        nonzeros: nnz,
        shape: (kernel.rows, kernel.cols),
    }
}

/// A structure-of-arrays version `NAME_lanes::<L>` of a kernel for sampling and Monte
/// Carlo use: entry `k` of every argument is a `[f64; L]` of `L` states, and the result
/// holds only the structural non-zeros (in the order of `NAME_NONZEROS`), one `[f64; L]`
/// each. The body is a loop over lanes around the inlined scalar kernel, so dead
/// (structurally zero) outputs vanish and the compiler can vectorise across lanes.
pub fn emit_kernel_lanes(arena: &Arena, kernel: &Kernel) -> TokenStream {
    let fname = format_ident!("{}_lanes", kernel.name);
    let scalar = format_ident!("{}_portable", kernel.name);
    let nz: Vec<usize> = kernel
        .outputs
        .iter()
        .enumerate()
        .filter(|(_, o)| !arena.is_zero(**o))
        .map(|(k, _)| k)
        .collect();
    let args: Vec<TokenStream> = kernel
        .inputs
        .iter()
        .map(|i| {
            let n = format_ident!("{}", i.name);
            let len = Literal::usize_unsuffixed(i.symbols.len());
            quote!(#n: &[[f64; L]; #len])
        })
        .collect();
    let gathers: Vec<TokenStream> = kernel
        .inputs
        .iter()
        .map(|inp| {
            let n = format_ident!("{}", inp.name);
            let idx = (0..inp.symbols.len()).map(Literal::usize_unsuffixed);
            quote!(&[#(#n[#idx][lane]),*])
        })
        .collect();
    let stores = nz.iter().enumerate().map(|(j, &k)| {
        let j = Literal::usize_unsuffixed(j);
        let k = Literal::usize_unsuffixed(k);
        quote!(out[#j][lane] = r[#k];)
    });
    let n_nz = Literal::usize_unsuffixed(nz.len());
    let doc = format!(
        " Structure-of-arrays version of [`{}`] for `L` states at once; returns the {} structural non-zeros in the order of `{}_NONZEROS`.",
        kernel.name,
        nz.len(),
        kernel.name.to_uppercase()
    );
    let portable = format_ident!("{}_lanes_portable", kernel.name);
    let ret = quote!([[f64; L]; #n_nz]);
    let entry = dispatch(&Dispatch {
        docs: quote! {
            #[doc = #doc]
            ///
            /// On x86-64 CPUs with AVX-512F or AVX2 (detected at run time) the same loop is
            /// compiled for 512- or 256-bit vectors. Rust never fuses multiplies and adds, so
            /// every path gives bit-identical results, equal to `L` calls of the scalar kernel.
        },
        entry: &fname,
        portable: &portable,
        generics: quote!(<const L: usize>),
        turbofish: quote!(::<L>),
        args: &args,
        ret: ret.clone(),
        names: &input_idents(kernel),
        features: &[
            ("avx512f", format_ident!("{}_lanes_avx512", kernel.name)),
            ("avx2", format_ident!("{}_lanes_avx2", kernel.name)),
        ],
    });
    quote! {
        #entry

        #[doc(hidden)]
        #[inline(always)]
        pub fn #portable<const L: usize>(#(#args),*) -> #ret {
            let mut out = [[0.0; L]; #n_nz];
            for lane in 0..L {
                let r = #scalar(#(#gathers),*);
                #(#stores)*
            }
            out
        }
    }
}

/// The argument names of a kernel, in order.
fn input_idents(kernel: &Kernel) -> Vec<Ident> {
    kernel
        .inputs
        .iter()
        .map(|i| format_ident!("{}", i.name))
        .collect()
}

/// What [`dispatch`] needs: the public entry, the always-inlined portable body it falls
/// back to, and the `(target feature, copy name)` pairs tried first, in order.
struct Dispatch<'a> {
    docs: TokenStream,
    entry: &'a Ident,
    portable: &'a Ident,
    generics: TokenStream,
    turbofish: TokenStream,
    args: &'a [TokenStream],
    ret: TokenStream,
    names: &'a [Ident],
    features: &'a [(&'a str, Ident)],
}

/// Run-time SIMD dispatch shared by the scalar and the lane kernels: the public entry
/// tries each feature on x86-64 and calls the copy of the portable body compiled with
/// `#[target_feature(enable = …)]` (hidden, public so tests can compare it), else the
/// portable body itself.
fn dispatch(d: &Dispatch) -> TokenStream {
    let Dispatch {
        docs,
        entry,
        portable,
        generics,
        turbofish,
        args,
        ret,
        names,
        features,
    } = d;
    let branches = features.iter().map(|(feature, copy)| {
        let lit = Literal::string(feature);
        quote! {
            if std::arch::is_x86_feature_detected!(#lit) {
                return unsafe { #copy #turbofish (#(#names),*) };
            }
        }
    });
    let copies = features.iter().map(|(feature, copy)| {
        let lit = Literal::string(feature);
        quote! {
            #[cfg(target_arch = "x86_64")]
            #[doc(hidden)]
            #[target_feature(enable = #lit)]
            pub fn #copy #generics (#(#args),*) -> #ret {
                #portable #turbofish (#(#names),*)
            }
        }
    });
    let check = if features.is_empty() {
        quote!()
    } else {
        quote! {
            #[cfg(target_arch = "x86_64")]
            {
                #(#branches)*
            }
        }
    };
    quote! {
        #docs
        #[inline]
        pub fn #entry #generics (#(#args),*) -> #ret {
            #check
            #portable #turbofish (#(#names),*)
        }

        #(#copies)*
    }
}

/// Format a token stream as a Rust source file with a leading comment.
pub fn format_file(header: &str, items: TokenStream) -> Result<String, String> {
    let file: syn::File =
        syn::parse2(items).map_err(|e| format!("generated tokens do not parse: {e}"))?;
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("// ");
        out.push_str(line);
        out.push('\n');
    }
    out.push('\n');
    out.push_str(&prettyplease::unparse(&file));
    Ok(out)
}

/// The branch-free helpers every generated file includes: `sign` (`sign(0) = 0`) and
/// `sin_cos` (fdlibm's kernel polynomials after a Cody–Waite reduction by π/2).
pub fn sign_helper() -> TokenStream {
    let sin_cos = sin_cos_helper();
    quote! {
        /// `sign(x)` with `sign(0) = 0` (unlike `f64::signum`), without branches.
        #[inline(always)]
        fn sign(x: f64) -> f64 {
            f64::from(u8::from(x > 0.0)) - f64::from(u8::from(x < 0.0))
        }

        #sin_cos
    }
}

/// `sin_cos` alone (fdlibm's kernel polynomials after a Cody–Waite reduction by π/2):
/// only `core` operations, shared by the host kernels and the `f64` exports.
pub fn sin_cos_helper() -> TokenStream {
    quote! {

        /// `(sin x, cos x)` without branches or calls: reduction `x = kπ/2 + r` with
        /// π/2 split in three 33-bit parts (exact products for |k| < 2²⁰, i.e. |x| below
        /// about 1.6e6), then fdlibm's minimax polynomials on |r| ≤ π/4 (within a couple
        /// of ulps of `f64::sin`/`f64::cos`) and a bitwise quadrant select. NaN and ±∞
        /// give NaN. Sine and cosine of the same angle share one reduction after inlining.
        #[doc(hidden)]
        #[inline(always)]
        pub fn sin_cos(x: f64) -> (f64, f64) {
            const FRAC_2_PI: f64 = 6.366_197_723_675_814e-1;
            const PIO2_1: f64 = 1.570_796_326_734_125_6;
            const PIO2_2: f64 = 6.077_100_506_303_966e-11;
            const PIO2_3: f64 = 2.022_266_248_711_166_5e-21;
            const ROUND: f64 = 6_755_399_441_055_744.0;
            const S1: f64 = -1.666_666_666_666_663_2e-1;
            const S2: f64 = 8.333_333_333_322_49e-3;
            const S3: f64 = -1.984_126_982_985_795e-4;
            const S4: f64 = 2.755_731_370_707_006_8e-6;
            const S5: f64 = -2.505_076_025_340_686_3e-8;
            const S6: f64 = 1.589_690_995_211_55e-10;
            const C1: f64 = 4.166_666_666_666_66e-2;
            const C2: f64 = -1.388_888_888_887_411e-3;
            const C3: f64 = 2.480_158_728_947_673e-5;
            const C4: f64 = -2.755_731_435_139_066_3e-7;
            const C5: f64 = 2.087_572_321_298_175e-9;
            const C6: f64 = -1.135_964_755_778_819_5e-11;
            // `t` holds k in the low bits of its mantissa (two's complement mod 2⁵¹), so
            // the quadrant comes from integer bit operations on `t` without a float to
            // integer conversion (which keeps the lane versions vectorisable).
            let t = x * FRAC_2_PI + ROUND;
            let kf = t - ROUND;
            let q = t.to_bits();
            let r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3;
            // Estrin's scheme (pairs, then z²): the same polynomials as fdlibm in about
            // half the dependent operations of Horner's rule.
            let z = r * r;
            let z2 = z * z;
            let ps = (S1 + z * S2) + z2 * ((S3 + z * S4) + z2 * (S5 + z * S6));
            let pc = (C1 + z * C2) + z2 * ((C3 + z * C4) + z2 * (C5 + z * C6));
            let s = r + (r * z) * ps;
            let c = (1.0 - 0.5 * z) + z2 * pc;
            let swap = 0u64.wrapping_sub(q & 1);
            let (sb, cb) = (s.to_bits(), c.to_bits());
            let sin_bits = (sb & !swap) | (cb & swap);
            let cos_bits = (cb & !swap) | (sb & swap);
            let sin_sign = (q & 2) << 62;
            let cos_sign = (q.wrapping_add(1) & 2) << 62;
            (f64::from_bits(sin_bits ^ sin_sign), f64::from_bits(cos_bits ^ cos_sign))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emits_and_counts_a_small_kernel() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let s = a.sin(x);
        let sy = a.mul(s, y);
        let e0 = a.add(sy, s);
        let e1 = a.scale(sy, -2.0);
        let k = Kernel {
            name: "demo".into(),
            summary: "Demo.".into(),
            equation: "none".into(),
            inputs: vec![KernelInput {
                name: "xs".into(),
                doc: "x and y".into(),
                symbols: vec![x, y],
            }],
            rows: 1,
            cols: 3,
            outputs: vec![e0, e1, a.zero()],
        };
        let em = emit_kernel(&a, &k).unwrap();
        let src = format_file("test", em.tokens).unwrap();
        assert!(src.contains("let (t0, _) = sin_cos(x);"), "{src}");
        assert!(src.contains("let t1 = y * t0;"), "{src}");
        // sin, t0*y, t1 + t0, 2*t1, negation
        assert_eq!(em.ops.total(), 5, "{src}");
        assert_eq!(em.nonzeros, 2);
    }

    #[test]
    fn the_sine_and_cosine_of_one_angle_are_one_call() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let (s, c) = (a.func(Func::Sin, x), a.func(Func::Cos, x));
        let sum = a.add(s, c);
        let k = Kernel {
            name: "trig".into(),
            summary: "Demo.".into(),
            equation: "none".into(),
            inputs: vec![KernelInput {
                name: "xs".into(),
                doc: "x".into(),
                symbols: vec![x],
            }],
            rows: 1,
            cols: 3,
            outputs: vec![s, c, sum],
        };
        let em = emit_kernel(&a, &k).unwrap();
        let src = format_file("test", em.tokens).unwrap();
        assert_eq!(src.matches("sin_cos(").count(), 1, "{src}");
        assert!(src.contains("let (t0, t1) = sin_cos(x);"), "{src}");
        assert_eq!(em.ops.libm, 1, "{src}");
        assert_eq!(em.ops.total(), 2, "{src}");
    }

    #[test]
    fn a_sum_computed_anyway_is_reused_inside_a_larger_sum() {
        // u + w − (x + y + z) and x + y + z: the inner sum once, then one subtraction
        let mut a = Arena::new();
        let [u, w, x, y, z] = ["u", "w", "x", "y", "z"].map(|n| a.symbol(n));
        let xy = a.add(x, y);
        let inner = a.add(xy, z);
        let uw = a.add(u, w);
        let neg = a.scale(inner, -1.0);
        let outer = a.add(uw, neg);
        let k = Kernel {
            name: "sums".into(),
            summary: String::new(),
            equation: String::new(),
            inputs: vec![KernelInput {
                name: "xs".into(),
                doc: String::new(),
                symbols: vec![u, w, x, y, z],
            }],
            rows: 1,
            cols: 2,
            outputs: vec![outer, inner],
        };
        let em = emit_kernel(&a, &k).unwrap();
        let src = format_file("test", em.tokens).unwrap();
        // x + y + z (2), u + w (1), minus the sum (1)
        assert_eq!(em.ops.total(), 4, "{src}");
    }

    #[test]
    fn duplicate_nodes_are_merged() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let mut g = EmissionGraph::from_arena(&a, &[x, y]);
        let s1 = g.nodes.len();
        g.nodes.push(EmissionNode::Add {
            constant: 0.0,
            terms: vec![(0, 1.0), (1, 2.0)],
        });
        g.nodes.push(EmissionNode::Add {
            constant: 0.0,
            terms: vec![(1, 2.0), (0, 1.0)],
        });
        g.outputs = vec![s1, s1 + 1];
        g.merge_duplicates();
        assert_eq!(g.resolve(s1 + 1), s1);
        assert!(!g.has_cycle());
    }

    #[test]
    fn a_shared_denominator_is_divided_once() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let c = a.symbol("c");
        let inv = a.powi(c, -1);
        let inv2 = a.powi(c, -2);
        let e0 = a.mul(x, inv);
        let e1 = a.mul(y, inv);
        let e2 = a.mul(x, inv2);
        let k = Kernel {
            name: "ratios".into(),
            summary: String::new(),
            equation: String::new(),
            inputs: vec![KernelInput {
                name: "xs".into(),
                doc: String::new(),
                symbols: vec![x, y, c],
            }],
            rows: 1,
            cols: 3,
            outputs: vec![e0, e1, e2],
        };
        let src = format_file("test", emit_kernel(&a, &k).unwrap().tokens).unwrap();
        assert_eq!(src.matches(" / ").count(), 1, "{src}");
        assert!(src.contains("1.0 / c"), "{src}");
        let mut g = EmissionGraph::from_arena(&a, &k.outputs);
        g.merge_duplicates();
        g.extract_reciprocals();
        assert!(!g.has_cycle());
    }

    #[test]
    fn rejects_non_finite_and_unbound() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let inf = a.constant(f64::INFINITY);
        let e = a.add(x, inf);
        let k = Kernel {
            name: "bad".into(),
            summary: String::new(),
            equation: String::new(),
            inputs: vec![KernelInput {
                name: "xs".into(),
                doc: String::new(),
                symbols: vec![x],
            }],
            rows: 1,
            cols: 1,
            outputs: vec![e],
        };
        assert!(matches!(
            emit_kernel(&a, &k),
            Err(EmitError::NonFinite { .. })
        ));
        let y = a.symbol("y");
        let k2 = Kernel {
            outputs: vec![y],
            ..k
        };
        assert!(matches!(
            emit_kernel(&a, &k2),
            Err(EmitError::Unbound { .. })
        ));
    }

    #[test]
    fn literals_round_trip() {
        for v in [
            0.1,
            31.51,
            1e-300,
            1.7976931348623157e308,
            2.0f64.powi(-1074),
            18.8188,
        ] {
            let t = literal_for(v, Target::HOST).to_string();
            assert_eq!(t.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{t}");
        }
    }
}
