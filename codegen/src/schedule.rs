//! Emission graph of one kernel and the common-subexpression passes that run on it
//! before printing: multiplicative pair extraction across all products (so `cθ·cψ`
//! inside `u·cθ·cψ` and `τ·cθ·cψ` is computed once) and common-factor extraction inside
//! sums (`v·w·m22 − v·w·m33 → v·w·(m22 − m33)`). The canonical arena keeps flat n-ary
//! products and sums (that is what makes cancellation exact); these passes only decide
//! how the printed code groups them. Everything is deterministic: candidates are ranked
//! by count, ties by the smallest node indices.

use std::collections::{BTreeMap, HashMap};

use crate::expr::{Arena, Func, Node, NodeId};

/// A node of the emission graph.
#[derive(Clone, Debug, PartialEq)]
pub enum EmissionNode {
    /// A constant.
    Const(f64),
    /// An input symbol (arena id, for its name).
    Sym(NodeId),
    /// `constant + Σ c·term`.
    Add {
        /// Constant part.
        constant: f64,
        /// Terms.
        terms: Vec<(usize, f64)>,
    },
    /// `Π factor^e`.
    Mul(Vec<(usize, i32)>),
    /// Unary function.
    Func(Func, usize),
    /// `atan2(y, x)`.
    Atan2(usize, usize),
    /// The same value as another node (left behind by a rewrite).
    Alias(usize),
}

/// The emission graph: nodes in creation order (children before parents).
#[derive(Clone, Debug)]
pub struct EmissionGraph {
    /// Nodes.
    pub nodes: Vec<EmissionNode>,
    /// Output node of each kernel output.
    pub outputs: Vec<usize>,
}

impl EmissionGraph {
    /// Build from the arena nodes reachable from `outputs`.
    pub fn from_arena(arena: &Arena, outputs: &[NodeId]) -> EmissionGraph {
        let order = arena.reachable(outputs);
        let mut map: HashMap<NodeId, usize> = HashMap::with_capacity(order.len());
        let mut nodes = Vec::with_capacity(order.len());
        for id in order {
            let n = match arena.node(id) {
                Node::Const(b) => EmissionNode::Const(f64::from_bits(*b)),
                Node::Sym(_) => EmissionNode::Sym(id),
                Node::Add { constant, terms } => EmissionNode::Add {
                    constant: f64::from_bits(*constant),
                    terms: terms
                        .iter()
                        .map(|&(t, c)| (map[&t], f64::from_bits(c)))
                        .collect(),
                },
                Node::Mul(fs) => EmissionNode::Mul(fs.iter().map(|&(f, e)| (map[&f], e)).collect()),
                Node::Func(f, a) => EmissionNode::Func(*f, map[a]),
                Node::Atan2(y, x) => EmissionNode::Atan2(map[y], map[x]),
            };
            map.insert(id, nodes.len());
            nodes.push(n);
        }
        let outputs = outputs.iter().map(|o| map[o]).collect();
        EmissionGraph { nodes, outputs }
    }

    /// Follow aliases.
    pub fn resolve(&self, mut id: usize) -> usize {
        while let EmissionNode::Alias(t) = self.nodes[id] {
            id = t;
        }
        id
    }

    /// Children of a node (aliases resolved).
    pub fn children(&self, id: usize) -> Vec<usize> {
        match &self.nodes[id] {
            EmissionNode::Const(_) | EmissionNode::Sym(_) => vec![],
            EmissionNode::Add { terms, .. } => terms.iter().map(|t| self.resolve(t.0)).collect(),
            EmissionNode::Mul(fs) => fs.iter().map(|f| self.resolve(f.0)).collect(),
            EmissionNode::Func(_, a) => vec![self.resolve(*a)],
            EmissionNode::Atan2(y, x) => vec![self.resolve(*y), self.resolve(*x)],
            EmissionNode::Alias(t) => vec![self.resolve(*t)],
        }
    }

    /// How many times each node is referenced from the outputs (a node used by a live
    /// parent counts once per reference). Passes append nodes, so a child may have a
    /// larger index than its parent: liveness is a traversal, not an index sweep.
    pub fn use_counts(&self) -> Vec<usize> {
        let mut uses = vec![0usize; self.nodes.len()];
        let mut live = vec![false; self.nodes.len()];
        let mut stack: Vec<usize> = Vec::new();
        for &o in &self.outputs {
            let o = self.resolve(o);
            uses[o] += 1;
            stack.push(o);
        }
        while let Some(id) = stack.pop() {
            if live[id] {
                continue;
            }
            live[id] = true;
            for c in self.children(id) {
                uses[c] += 1;
                if !live[c] {
                    stack.push(c);
                }
            }
        }
        uses
    }

    fn live(&self) -> Vec<bool> {
        self.use_counts().iter().map(|&u| u > 0).collect()
    }

    fn push(&mut self, n: EmissionNode) -> usize {
        self.nodes.push(n);
        self.nodes.len() - 1
    }

    /// Multiplicative pair extraction: repeatedly give the factor pair that occurs in
    /// the most live products its own node.
    pub fn extract_product_pairs(&mut self) {
        type Atom = (usize, i32);
        // normalise factor lists (aliases resolved, merged)
        let live = self.live();
        let mut muls: Vec<usize> = Vec::new();
        for id in 0..self.nodes.len() {
            if !live[id] {
                continue;
            }
            if let EmissionNode::Mul(fs) = &self.nodes[id] {
                let fs: Vec<Atom> = fs.iter().map(|&(f, e)| (self.resolve(f), e)).collect();
                self.nodes[id] = EmissionNode::Mul(fs);
                muls.push(id);
            }
        }
        // existing two-factor products can be reused as the pair's node
        let mut existing: HashMap<(Atom, Atom), usize> = HashMap::new();
        for &m in &muls {
            if let EmissionNode::Mul(fs) = &self.nodes[m]
                && fs.len() == 2
            {
                let key = if fs[0] <= fs[1] {
                    (fs[0], fs[1])
                } else {
                    (fs[1], fs[0])
                };
                existing.entry(key).or_insert(m);
            }
        }
        let pairs_of = |fs: &[Atom]| -> Vec<(Atom, Atom)> {
            let mut v = Vec::new();
            for i in 0..fs.len() {
                for j in i + 1..fs.len() {
                    let (a, b) = if fs[i] <= fs[j] {
                        (fs[i], fs[j])
                    } else {
                        (fs[j], fs[i])
                    };
                    v.push((a, b));
                }
            }
            v
        };
        let mut counts: BTreeMap<(Atom, Atom), usize> = BTreeMap::new();
        let mut holders: HashMap<(Atom, Atom), Vec<usize>> = HashMap::new();
        for &m in &muls {
            if let EmissionNode::Mul(fs) = &self.nodes[m]
                && fs.len() >= 3
            {
                for p in pairs_of(fs) {
                    *counts.entry(p).or_insert(0) += 1;
                    holders.entry(p).or_default().push(m);
                }
            }
        }
        // a 2-factor product equal to the pair is already computed: it counts as a use
        for (key, &m) in &existing {
            if let Some(c) = counts.get_mut(key) {
                *c += 1;
                let _ = m;
            }
        }
        for _ in 0..100_000 {
            let best = counts
                .iter()
                .filter(|(_, c)| **c >= 2)
                .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
                .map(|(k, _)| *k);
            let Some(key) = best else { break };
            let node = match existing.get(&key) {
                Some(&m) => m,
                None => {
                    let id = self.push(EmissionNode::Mul(vec![key.0, key.1]));
                    existing.insert(key, id);
                    id
                }
            };
            let users = holders.remove(&key).unwrap_or_default();
            for m in users {
                let EmissionNode::Mul(fs) = self.nodes[m].clone() else {
                    continue;
                };
                if fs.len() < 3 || !fs.contains(&key.0) || !fs.contains(&key.1) || m == node {
                    continue;
                }
                for p in pairs_of(&fs) {
                    if let Some(c) = counts.get_mut(&p) {
                        *c = c.saturating_sub(1);
                    }
                }
                let mut rest: Vec<Atom> = Vec::with_capacity(fs.len() - 1);
                let (mut took_a, mut took_b) = (false, false);
                for &f in &fs {
                    if !took_a && f == key.0 {
                        took_a = true;
                    } else if !took_b && f == key.1 {
                        took_b = true;
                    } else {
                        rest.push(f);
                    }
                }
                rest.push((node, 1));
                if rest.len() >= 3 {
                    for p in pairs_of(&rest) {
                        *counts.entry(p).or_insert(0) += 1;
                        holders.entry(p).or_default().push(m);
                    }
                } else if rest.len() == 2 {
                    let k2 = if rest[0] <= rest[1] {
                        (rest[0], rest[1])
                    } else {
                        (rest[1], rest[0])
                    };
                    if let Some(c) = counts.get_mut(&k2) {
                        *c += 1;
                    }
                    existing.entry(k2).or_insert(m);
                }
                self.nodes[m] = EmissionNode::Mul(rest);
            }
            counts.remove(&key);
        }
    }

    /// Common-factor extraction inside sums: `Σ cᵢ·f·gᵢ → f·Σ cᵢ·gᵢ` for products used
    /// only by that sum.
    pub fn extract_sum_factors(&mut self) {
        // use counts, kept up to date for the nodes this pass creates
        let mut uses = self.use_counts();
        let mut tables = self.factor_tables(&uses);
        let mut work: Vec<usize> = (0..self.nodes.len())
            .filter(|&i| uses[i] > 0 && matches!(self.nodes[i], EmissionNode::Add { .. }))
            .collect();
        let mut guard = 0usize;
        while let Some(id) = work.pop() {
            guard += 1;
            if guard > 1_000_000 {
                break;
            }
            let EmissionNode::Add { constant, terms } = self.nodes[id].clone() else {
                continue;
            };
            let Some(atom) = self.best_common_factor(&terms, &uses) else {
                continue;
            };
            let (mut inner, mut outer) = self.split_on_factor(&terms, atom, &mut uses, &mut tables);
            // sign-normalise the inner sum (first coefficient positive) so that
            // `f·(a + b)` and `g·(−a − b)` share `a + b`
            inner.sort_by_key(|t| t.0);
            let sign = if inner.first().is_some_and(|t| t.1 < 0.0) {
                -1.0
            } else {
                1.0
            };
            for t in &mut inner {
                t.1 *= sign;
            }
            let inner_id = self.intern_sum(inner, &mut uses, &mut tables, &mut work);
            let prod = self.intern_factor_product(atom, inner_id, &mut uses, &mut tables);
            outer.push((prod, sign));
            self.nodes[id] = if outer.len() == 1 && constant == 0.0 && sign > 0.0 {
                EmissionNode::Alias(prod)
            } else {
                EmissionNode::Add {
                    constant,
                    terms: outer,
                }
            };
            if matches!(self.nodes[id], EmissionNode::Add { .. }) {
                work.push(id);
            }
        }
    }

    /// The hash-consing tables of [`EmissionGraph::extract_sum_factors`], seeded with the
    /// live nodes so that rewrites find what earlier passes built.
    fn factor_tables(&self, uses: &[usize]) -> FactorTables {
        let mut sums: HashMap<Vec<(usize, u64)>, usize> = HashMap::new();
        let mut prods: HashMap<((usize, i32), usize), usize> = HashMap::new();
        let mut reduced_products: HashMap<Vec<(usize, i32)>, usize> = HashMap::new();
        for i in 0..self.nodes.len() {
            if uses[i] == 0 {
                continue;
            }
            match &self.nodes[i] {
                EmissionNode::Add { constant, terms } if *constant == 0.0 => {
                    let mut key: Vec<(usize, u64)> = terms
                        .iter()
                        .map(|t| (self.resolve(t.0), t.1.to_bits()))
                        .collect();
                    key.sort_unstable();
                    sums.entry(key).or_insert(i);
                }
                EmissionNode::Mul(fs) => {
                    let mut key: Vec<(usize, i32)> =
                        fs.iter().map(|&(f, e)| (self.resolve(f), e)).collect();
                    key.sort_unstable();
                    if let [a, (b, 1)] = key.as_slice() {
                        prods.entry((*a, *b)).or_insert(i);
                    }
                    reduced_products.entry(key).or_insert(i);
                }
                _ => {}
            }
        }
        FactorTables {
            sums,
            prods,
            reduced_products,
        }
    }

    /// The factor (node, exponent) shared by the most products used only by this sum
    /// (at least two; ties to the smallest), if any.
    fn best_common_factor(&self, terms: &[(usize, f64)], uses: &[usize]) -> Option<(usize, i32)> {
        // candidate terms: products used once (here)
        let mut factor_count: BTreeMap<(usize, i32), usize> = BTreeMap::new();
        for &(t, _) in terms {
            let t = self.resolve(t);
            if uses.get(t).copied().unwrap_or(2) != 1 {
                continue;
            }
            if let EmissionNode::Mul(fs) = &self.nodes[t] {
                let mut seen: Vec<(usize, i32)> = Vec::new();
                for &(f, e) in fs {
                    let a = (self.resolve(f), e);
                    if !seen.contains(&a) {
                        seen.push(a);
                        *factor_count.entry(a).or_insert(0) += 1;
                    }
                }
            }
        }
        factor_count
            .iter()
            .filter(|(_, c)| **c >= 2)
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(k, _)| *k)
    }

    /// The terms that contain `atom` (with it removed: the inner sum) and the rest.
    fn split_on_factor(
        &mut self,
        terms: &[(usize, f64)],
        atom: (usize, i32),
        uses: &mut Vec<usize>,
        tables: &mut FactorTables,
    ) -> (Terms, Terms) {
        let mut inner: Vec<(usize, f64)> = Vec::new();
        let mut outer: Vec<(usize, f64)> = Vec::new();
        for &(t, c) in terms {
            let tr = self.resolve(t);
            let takes = uses.get(tr).copied().unwrap_or(2) == 1
                && matches!(&self.nodes[tr], EmissionNode::Mul(fs) if fs.iter().any(|&(f, e)| (self.resolve(f), e) == atom));
            if !takes {
                outer.push((t, c));
                continue;
            }
            let EmissionNode::Mul(fs) = self.nodes[tr].clone() else {
                unreachable!()
            };
            let mut rest: Vec<(usize, i32)> = Vec::new();
            let mut removed = false;
            for (f, e) in fs {
                if !removed && (self.resolve(f), e) == atom {
                    removed = true;
                } else {
                    rest.push((f, e));
                }
            }
            // a fresh node (never mutate in place: interned keys must stay valid)
            let reduced = match rest.as_slice() {
                [(f, 1)] => self.resolve(*f),
                _ => {
                    let mut key: Vec<(usize, i32)> =
                        rest.iter().map(|&(f, e)| (self.resolve(f), e)).collect();
                    key.sort_unstable();
                    match tables.reduced_products.get(&key) {
                        Some(&r) => {
                            uses[r] += 1;
                            r
                        }
                        None => {
                            self.nodes.push(EmissionNode::Mul(key.clone()));
                            uses.push(1);
                            let r = self.nodes.len() - 1;
                            tables.reduced_products.insert(key, r);
                            r
                        }
                    }
                }
            };
            inner.push((reduced, c));
        }
        (inner, outer)
    }

    /// The sum `Σ cᵢ·tᵢ`, shared with an equal one already built (a new one goes on the
    /// work list).
    fn intern_sum(
        &mut self,
        inner: Vec<(usize, f64)>,
        uses: &mut Vec<usize>,
        tables: &mut FactorTables,
        work: &mut Vec<usize>,
    ) -> usize {
        let mut key: Vec<(usize, u64)> = inner
            .iter()
            .map(|t| (self.resolve(t.0), t.1.to_bits()))
            .collect();
        key.sort_unstable();
        match tables.sums.get(&key) {
            Some(&i) => {
                uses[i] += 1;
                i
            }
            None => {
                let i = self.push(EmissionNode::Add {
                    constant: 0.0,
                    terms: inner,
                });
                uses.push(1);
                tables.sums.insert(key, i);
                work.push(i);
                i
            }
        }
    }

    /// The product `atom · inner`, shared with an equal one already built.
    fn intern_factor_product(
        &mut self,
        atom: (usize, i32),
        inner_id: usize,
        uses: &mut Vec<usize>,
        tables: &mut FactorTables,
    ) -> usize {
        match tables.prods.get(&(atom, inner_id)) {
            Some(&p) => {
                uses[p] += 1;
                p
            }
            None => {
                let p = self.push(EmissionNode::Mul(vec![atom, (inner_id, 1)]));
                uses.push(1);
                tables.prods.insert((atom, inner_id), p);
                p
            }
        }
    }
}

impl EmissionGraph {
    /// Whether the graph reachable from the outputs has a cycle (a pass bug).
    pub fn has_cycle(&self) -> bool {
        let n = self.nodes.len();
        let mut color = vec![0u8; n];
        for &o in &self.outputs {
            let mut stack = vec![(o, 0usize)];
            while let Some(&mut (id, ref mut k)) = stack.last_mut() {
                if *k == 0 {
                    if color[id] == 2 {
                        stack.pop();
                        continue;
                    }
                    color[id] = 1;
                }
                let ch = match &self.nodes[id] {
                    EmissionNode::Add { terms, .. } => terms.iter().map(|t| t.0).collect(),
                    EmissionNode::Mul(fs) => fs.iter().map(|f| f.0).collect(),
                    EmissionNode::Func(_, a) => vec![*a],
                    EmissionNode::Atan2(y, x) => vec![*y, *x],
                    EmissionNode::Alias(t) => vec![*t],
                    _ => vec![],
                };
                if *k < ch.len() {
                    let c = ch[*k];
                    *k += 1;
                    if color[c] == 1 {
                        return true;
                    }
                    if color[c] == 0 {
                        stack.push((c, 0));
                    }
                } else {
                    color[id] = 2;
                    stack.pop();
                }
            }
        }
        false
    }
}

impl EmissionGraph {
    /// Atoms of a term: its product factors, with nested products flattened.
    fn expanded_atoms(&self, id: usize) -> Vec<(usize, i32)> {
        let id = self.resolve(id);
        let mut out = Vec::new();
        let mut stack = vec![(id, 1i32)];
        while let Some((n, e)) = stack.pop() {
            let n = self.resolve(n);
            match &self.nodes[n] {
                EmissionNode::Mul(fs) => {
                    for &(f, fe) in fs {
                        stack.push((f, fe * e));
                    }
                }
                _ => out.push((n, e)),
            }
        }
        out.sort_unstable();
        // merge equal atoms
        let mut merged: Vec<(usize, i32)> = Vec::new();
        for (a, e) in out {
            match merged.last_mut() {
                Some(l) if l.0 == a => l.1 += e,
                _ => merged.push((a, e)),
            }
        }
        merged.retain(|x| x.1 != 0);
        merged
    }

    /// Scaled sub-sums: where a sum contains `λ·f·b` (or `λ·b`) for every term `b` of
    /// another live sum `B`, replace those terms by one term `λ·f·B` (`B` is computed
    /// anyway).
    pub fn extract_scaled_subsums(&mut self) {
        let uses = self.use_counts();
        let adds: Vec<usize> = (0..self.nodes.len())
            .filter(|&i| {
                uses[i] > 0
                    && matches!(&self.nodes[i], EmissionNode::Add { terms, .. } if terms.len() >= 2)
            })
            .collect();
        if adds.len() > 400 {
            return;
        }
        let sig = |g: &EmissionGraph, id: usize| -> Vec<(Vec<(usize, i32)>, f64)> {
            match &g.nodes[id] {
                EmissionNode::Add { terms, .. } => terms
                    .iter()
                    .map(|&(t, c)| (g.expanded_atoms(t), c))
                    .collect(),
                _ => Vec::new(),
            }
        };
        for &b in &adds {
            let EmissionNode::Add { constant: bc, .. } = self.nodes[b] else {
                continue;
            };
            if bc != 0.0 {
                continue;
            }
            let bs = sig(self, b);
            for &a in &adds {
                if a == b {
                    continue;
                }
                let EmissionNode::Add { constant, terms } = self.nodes[a].clone() else {
                    continue;
                };
                if terms.len() < bs.len() {
                    continue;
                }
                let at: Vec<(Vec<(usize, i32)>, f64)> = terms
                    .iter()
                    .map(|&(t, c)| (self.expanded_atoms(t), c))
                    .collect();
                // candidate extra atom f (none: B itself is a sub-sum) and scale λ from
                // the first term of B; a match is (f, λ, indices of the replaced terms)
                type Match = (Option<(usize, i32)>, f64, Vec<usize>);
                let mut found: Option<Match> = None;
                'cand: for (i, (atoms, c)) in at.iter().enumerate() {
                    let extra = if *atoms == bs[0].0 {
                        None
                    } else {
                        match single_extra(atoms, &bs[0].0) {
                            Some(e) => Some(e),
                            None => continue,
                        }
                    };
                    let lambda = c / bs[0].1;
                    let mut picked = vec![i];
                    for (batoms, bcoef) in &bs[1..] {
                        let mut want = batoms.clone();
                        want.extend(extra);
                        want.sort_unstable();
                        let want = merge_atoms(want);
                        match at.iter().enumerate().find(|(k, (x, cx))| {
                            !picked.contains(k) && *x == want && *cx == lambda * bcoef
                        }) {
                            Some((k, _)) => picked.push(k),
                            None => continue 'cand,
                        }
                    }
                    found = Some((extra, lambda, picked));
                    break;
                }
                let Some((extra, lambda, picked)) = found else {
                    continue;
                };
                let prod = match extra {
                    Some(extra) => self.push(EmissionNode::Mul(vec![extra, (b, 1)])),
                    None => b,
                };
                let mut new_terms: Vec<(usize, f64)> = terms
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| !picked.contains(k))
                    .map(|(_, t)| *t)
                    .collect();
                new_terms.push((prod, lambda));
                self.nodes[a] = if constant == 0.0 && new_terms == [(prod, 1.0)] {
                    EmissionNode::Alias(prod)
                } else {
                    EmissionNode::Add {
                        constant,
                        terms: new_terms,
                    }
                };
            }
        }
    }
}

impl EmissionGraph {
    /// Value numbering: nodes with the same operation and the same (resolved)
    /// children become aliases of the first of them. Rewrites by the other passes can
    /// rebuild a sum or product that already exists (`u + t35 − t38 − t41` turned into
    /// `u − t56`, which is already a node); this computes it once.
    pub fn merge_duplicates(&mut self) {
        #[derive(Hash, PartialEq, Eq)]
        enum Key {
            Const(u64),
            Sym(NodeId),
            Add(u64, Vec<(usize, u64)>),
            Mul(Vec<(usize, i32)>),
            Func(Func, usize),
            Atan2(usize, usize),
        }
        // Dead nodes take part too (harmless: nothing uses them); a round repeats when
        // an alias made two parents equal.
        loop {
            let mut seen: HashMap<Key, usize> = HashMap::with_capacity(self.nodes.len());
            let mut changed = false;
            for id in 0..self.nodes.len() {
                let key = match &self.nodes[id] {
                    EmissionNode::Alias(_) => continue,
                    EmissionNode::Const(v) => Key::Const(v.to_bits()),
                    EmissionNode::Sym(s) => Key::Sym(*s),
                    EmissionNode::Add { constant, terms } => {
                        let mut t: Vec<(usize, u64)> = terms
                            .iter()
                            .map(|&(x, c)| (self.resolve(x), c.to_bits()))
                            .collect();
                        t.sort_unstable();
                        Key::Add(constant.to_bits(), t)
                    }
                    EmissionNode::Mul(fs) => {
                        let mut f: Vec<(usize, i32)> =
                            fs.iter().map(|&(x, e)| (self.resolve(x), e)).collect();
                        f.sort_unstable();
                        Key::Mul(f)
                    }
                    EmissionNode::Func(f, a) => Key::Func(*f, self.resolve(*a)),
                    EmissionNode::Atan2(y, x) => Key::Atan2(self.resolve(*y), self.resolve(*x)),
                };
                match seen.get(&key) {
                    Some(&first) => {
                        self.nodes[id] = EmissionNode::Alias(first);
                        changed = true;
                    }
                    None => {
                        seen.insert(key, id);
                    }
                }
            }
            if !changed {
                break;
            }
        }
    }
}

impl EmissionGraph {
    /// Shared reciprocals: a base that divides three or more live products gets one node
    /// `1/b` and those products multiply by it (`x/b, y/b → r = 1/b; x·r, y·r`). One
    /// division replaces several: a division costs several multiplications in
    /// throughput, so the printed operation count may rise by one per shared base
    /// while the kernel gets faster.
    pub fn extract_reciprocals(&mut self) {
        let live = self.live();
        // base -> number of live products dividing by it; base -> an existing `1/base`
        let mut count: BTreeMap<usize, usize> = BTreeMap::new();
        let mut existing: BTreeMap<usize, usize> = BTreeMap::new();
        for id in 0..self.nodes.len() {
            if !live[id] {
                continue;
            }
            if let EmissionNode::Mul(fs) = &self.nodes[id] {
                if let [(f, -1)] = fs[..] {
                    existing.entry(self.resolve(f)).or_insert(id);
                }
                for &(f, e) in fs {
                    if e < 0 {
                        *count.entry(self.resolve(f)).or_default() += 1;
                    }
                }
            }
        }
        // two divisions become one division and two multiplications: not worth a
        // printed operation; three or more are
        let mut inv_of: BTreeMap<usize, usize> = BTreeMap::new();
        for (base, n) in count {
            if n >= 3 {
                let inv = match existing.get(&base) {
                    Some(&i) => i,
                    None => self.push(EmissionNode::Mul(vec![(base, -1)])),
                };
                inv_of.insert(base, inv);
            }
        }
        if inv_of.is_empty() {
            return;
        }
        let invs: Vec<usize> = inv_of.values().copied().collect();
        for id in 0..live.len() {
            if !live[id] || invs.contains(&id) {
                continue;
            }
            let EmissionNode::Mul(fs) = &self.nodes[id] else {
                continue;
            };
            let mut out: Vec<(usize, i32)> = Vec::with_capacity(fs.len());
            let mut changed = false;
            for &(f, e) in fs {
                let (f, e) = match inv_of.get(&self.resolve(f)) {
                    Some(&inv) if e < 0 => {
                        changed = true;
                        (inv, -e)
                    }
                    _ => (f, e),
                };
                match out
                    .iter_mut()
                    .find(|x| self.resolve(x.0) == self.resolve(f))
                {
                    Some(x) => x.1 += e,
                    None => out.push((f, e)),
                }
            }
            if !changed {
                continue;
            }
            out.retain(|x| x.1 != 0);
            self.nodes[id] = match out[..] {
                [] => EmissionNode::Const(1.0),
                [(f, 1)] => EmissionNode::Alias(f),
                _ => EmissionNode::Mul(out),
            };
        }
    }
}

fn merge_atoms(v: Vec<(usize, i32)>) -> Vec<(usize, i32)> {
    let mut merged: Vec<(usize, i32)> = Vec::new();
    for (a, e) in v {
        match merged.last_mut() {
            Some(l) if l.0 == a => l.1 += e,
            _ => merged.push((a, e)),
        }
    }
    merged.retain(|x| x.1 != 0);
    merged
}

/// `Some(f)` when `big` is `small` times exactly one more atom `f` with exponent 1.
fn single_extra(big: &[(usize, i32)], small: &[(usize, i32)]) -> Option<(usize, i32)> {
    if big.len() != small.len() + 1 && big.len() != small.len() {
        return None;
    }
    let mut extra: Option<(usize, i32)> = None;
    let (mut i, mut j) = (0, 0);
    while i < big.len() {
        if j < small.len() && big[i].0 == small[j].0 {
            let d = big[i].1 - small[j].1;
            if d != 0 {
                if d != 1 || extra.is_some() {
                    return None;
                }
                extra = Some((big[i].0, 1));
            }
            i += 1;
            j += 1;
        } else {
            if big[i].1 != 1 || extra.is_some() {
                return None;
            }
            extra = Some(big[i]);
            i += 1;
        }
    }
    if j != small.len() {
        return None;
    }
    extra
}

/// Terms `(node, coefficient)` of a sum.
type Terms = Vec<(usize, f64)>;

/// Hash-consing tables of the sum-factor pass: sums by their sorted terms, products
/// `factor · sum`, and reduced products by their sorted factors.
struct FactorTables {
    sums: HashMap<Vec<(usize, u64)>, usize>,
    prods: HashMap<((usize, i32), usize), usize>,
    reduced_products: HashMap<Vec<(usize, i32)>, usize>,
}
