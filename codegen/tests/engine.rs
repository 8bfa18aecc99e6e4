//! Property tests of the symbolic engine (random expression trees): canonical forms and
//! the interpreter preserve value, derivatives equal central differences; golden files of
//! emitted kernels (re-record with `UPDATE_GOLDEN=1`); malformed model files never panic.

use codegen::{Arena, Model, NodeId, Tape};
use proptest::prelude::*;

/// A plain expression tree evaluated directly: the independent reference.
#[derive(Clone, Debug)]
enum Tree {
    Var(usize),
    Const(f64),
    Add(Box<Tree>, Box<Tree>),
    Sub(Box<Tree>, Box<Tree>),
    Mul(Box<Tree>, Box<Tree>),
    /// a / (1 + b²)
    DivSafe(Box<Tree>, Box<Tree>),
    Sin(Box<Tree>),
    Cos(Box<Tree>),
    /// sqrt(1 + a²)
    SqrtSafe(Box<Tree>),
    Atan(Box<Tree>),
    Pow(Box<Tree>, i32),
}

impl Tree {
    fn eval(&self, x: &[f64]) -> f64 {
        match self {
            Tree::Var(i) => x[*i],
            Tree::Const(c) => *c,
            Tree::Add(a, b) => a.eval(x) + b.eval(x),
            Tree::Sub(a, b) => a.eval(x) - b.eval(x),
            Tree::Mul(a, b) => a.eval(x) * b.eval(x),
            Tree::DivSafe(a, b) => a.eval(x) / (1.0 + b.eval(x).powi(2)),
            Tree::Sin(a) => a.eval(x).sin(),
            Tree::Cos(a) => a.eval(x).cos(),
            Tree::SqrtSafe(a) => (1.0 + a.eval(x).powi(2)).sqrt(),
            Tree::Atan(a) => a.eval(x).atan(),
            Tree::Pow(a, n) => a.eval(x).powi(*n),
        }
    }

    fn build(&self, a: &mut Arena, vars: &[NodeId]) -> NodeId {
        match self {
            Tree::Var(i) => vars[*i],
            Tree::Const(c) => a.constant(*c),
            Tree::Add(p, q) => {
                let (p, q) = (p.build(a, vars), q.build(a, vars));
                a.add(p, q)
            }
            Tree::Sub(p, q) => {
                let (p, q) = (p.build(a, vars), q.build(a, vars));
                a.sub(p, q)
            }
            Tree::Mul(p, q) => {
                let (p, q) = (p.build(a, vars), q.build(a, vars));
                a.mul(p, q)
            }
            Tree::DivSafe(p, q) => {
                let (p, q) = (p.build(a, vars), q.build(a, vars));
                let q2 = a.powi(q, 2);
                let den = a.linear_combination(&[(q2, 1.0)], 1.0);
                a.div(p, den)
            }
            Tree::Sin(p) => {
                let p = p.build(a, vars);
                a.sin(p)
            }
            Tree::Cos(p) => {
                let p = p.build(a, vars);
                a.cos(p)
            }
            Tree::SqrtSafe(p) => {
                let p = p.build(a, vars);
                let p2 = a.powi(p, 2);
                let s = a.linear_combination(&[(p2, 1.0)], 1.0);
                a.sqrt(s)
            }
            Tree::Atan(p) => {
                let p = p.build(a, vars);
                a.atan(p)
            }
            Tree::Pow(p, n) => {
                let p = p.build(a, vars);
                a.powi(p, *n)
            }
        }
    }
}

fn tree() -> impl Strategy<Value = Tree> {
    let leaf = prop_oneof![
        (0usize..3).prop_map(Tree::Var),
        (-8i32..8).prop_map(|c| Tree::Const(c as f64 / 4.0))
    ];
    leaf.prop_recursive(5, 48, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Tree::Add(Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Tree::Sub(Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Tree::Mul(Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone())
                .prop_map(|(a, b)| Tree::DivSafe(Box::new(a), Box::new(b))),
            inner.clone().prop_map(|a| Tree::Sin(Box::new(a))),
            inner.clone().prop_map(|a| Tree::Cos(Box::new(a))),
            inner.clone().prop_map(|a| Tree::SqrtSafe(Box::new(a))),
            inner.clone().prop_map(|a| Tree::Atan(Box::new(a))),
            (inner, 2i32..4).prop_map(|(a, n)| Tree::Pow(Box::new(a), n)),
        ]
    })
}

fn point() -> impl Strategy<Value = [f64; 3]> {
    [0.5f64..1.5, 0.5f64..1.5, 0.5f64..1.5]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn canonical_forms_and_interpreter_preserve_value(t in tree(), x in point()) {
        let mut a = Arena::new();
        let vars: Vec<NodeId> = ["a", "b", "c"].iter().map(|n| a.symbol(n)).collect();
        let e = t.build(&mut a, &vars);
        let got = Tape::new(&a, &vars, &[e]).unwrap().eval(&x)[0];
        let want = t.eval(&x);
        prop_assert!((got - want).abs() <= 1e-9 * (1.0 + want.abs()), "{} vs {}", got, want);
    }

    #[test]
    fn derivatives_equal_central_differences(t in tree(), x in point(), k in 0usize..3) {
        let mut a = Arena::new();
        let vars: Vec<NodeId> = ["a", "b", "c"].iter().map(|n| a.symbol(n)).collect();
        let e = t.build(&mut a, &vars);
        let d = a.diff(&[e], vars[k])[0];
        let got = Tape::new(&a, &vars, &[d]).unwrap().eval(&x)[0];
        let h = 1e-5;
        let (mut xp, mut xm) = (x, x);
        xp[k] += h;
        xm[k] -= h;
        let fd = (t.eval(&xp) - t.eval(&xm)) / (2.0 * h);
        let scale = 1.0 + fd.abs() + t.eval(&x).abs();
        prop_assert!((got - fd).abs() <= 1e-5 * scale, "d/d{}: {} vs {}", k, got, fd);
    }

    #[test]
    fn substitution_then_evaluation_commutes(t in tree(), x in point()) {
        let mut a = Arena::new();
        let vars: Vec<NodeId> = ["a", "b", "c"].iter().map(|n| a.symbol(n)).collect();
        let e = t.build(&mut a, &vars);
        // a ↦ b + c
        let bc = a.add(vars[1], vars[2]);
        let map = std::collections::HashMap::from([(vars[0], bc)]);
        let s = a.substitute(&[e], &map)[0];
        let got = Tape::new(&a, &vars, &[s]).unwrap().eval(&x)[0];
        let want = t.eval(&[x[1] + x[2], x[1], x[2]]);
        prop_assert!((got - want).abs() <= 1e-9 * (1.0 + want.abs()));
    }

    #[test]
    fn malformed_model_text_is_an_error_never_a_panic(cut in 0usize..4000, flip in 0usize..4000, byte in 0u8..128) {
        let text = include_str!("../../models/toy.toml");
        let truncated: String = text.chars().take(cut).collect();
        if let Err(e) = Model::from_str(&truncated, "toy.toml") {
            prop_assert!(e.to_string().starts_with("toy.toml"));
            prop_assert!(!e.field.is_empty());
        }
        let mut bytes = text.as_bytes().to_vec();
        let i = flip % bytes.len();
        bytes[i] = byte;
        if let Ok(s) = String::from_utf8(bytes)
            && let Err(e) = Model::from_str(&s, "toy.toml")
        {
            prop_assert!(e.to_string().starts_with("toy.toml"));
        }
    }

    #[test]
    fn garbage_is_an_error(s in "\\PC{0,200}") {
        prop_assert!(Model::from_str(&s, "g.toml").is_err());
    }
}

#[test]
fn nonlinear_identified_parameter_fails_generation_with_its_name() {
    let text =
        include_str!("../../models/toy.toml").replace("\"d11*abs(u)\"", "\"d11*d11*abs(u)\"");
    let m = Model::from_str(&text, "toy.toml").unwrap();
    let e = codegen::derive(&m).unwrap_err().to_string();
    assert!(
        e.contains("not linear in the identified parameter `d11`"),
        "{e}"
    );
    assert!(e.contains("row 0"), "{e}");
}

#[test]
fn unparameterized_dynamics_fail_generation() {
    let text = include_str!("../../models/toy.toml").replace(
        "restoring = [\"-neg_wb*stheta\"",
        "restoring = [\"-lin*stheta\"",
    );
    let m = Model::from_str(&text, "toy.toml").unwrap();
    let e = codegen::derive(&m).unwrap_err().to_string();
    assert!(e.contains("no identified parameter multiplies"), "{e}");
}

fn golden(name: &str, actual: &str) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, actual).unwrap();
        return;
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_else(|_| {
        panic!(
            "missing golden file {} (run with UPDATE_GOLDEN=1)",
            path.display()
        )
    });
    assert_eq!(
        actual,
        expected,
        "generated code differs from {}; re-record with UPDATE_GOLDEN=1 if intended",
        path.display()
    );
}

#[test]
fn golden_small_kernels() {
    let m = Model::from_str(include_str!("../../models/toy.toml"), "models/toy.toml").unwrap();
    let d = codegen::derive(&m).unwrap();
    for name in [
        "rotation",
        "coriolis",
        "virtual_jacobian_ideal_sym",
        "plant_rhs",
    ] {
        let k = d.kernels.iter().find(|k| k.name == name).unwrap();
        let em = codegen::emit::emit_kernel(&d.arena, k).unwrap();
        let src =
            codegen::emit::format_file(&format!("golden: toy model, kernel {name}"), em.tokens)
                .unwrap();
        golden(&format!("toy_{name}.rs"), &src);
    }
}

#[test]
fn generating_twice_gives_identical_bytes() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml");
    let a = codegen::generate_model_source(&Model::from_file(&path).unwrap(), "models/remus.toml")
        .unwrap();
    let b = codegen::generate_model_source(&Model::from_file(&path).unwrap(), "models/remus.toml")
        .unwrap();
    assert_eq!(a.source, b.source);
    assert!(a.source.starts_with("// @generated"));
}
