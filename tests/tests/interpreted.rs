//! Interpreted ≡ compiled: for every model compiled into `generated` (every file in
//! `models/`), the kernels derived from the same file at run time and evaluated by the
//! f64 interpreter agree with the compiled kernels to 1e-12 relative, on seeded inputs,
//! through the one `KernelTable` interface.

use codegen::{InterpretedModel, KernelTable};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn every_shipped_model_interpreted_equals_compiled() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    assert!(
        generated::MODELS.len() >= 3,
        "remus, toy and bluerov2 at least"
    );
    for compiled in generated::MODELS {
        let name = compiled.model_name();
        let file = root.join("models").join(format!("{name}.toml"));
        let interpreted = InterpretedModel::from_file(&file).unwrap();
        assert!(compiled.compiled() && !interpreted.compiled());
        assert_eq!(
            interpreted.source_sha256(),
            compiled.source_sha256(),
            "{name}"
        );
        assert_eq!(interpreted.specs(), compiled.specs(), "{name}");
        // the same layout and structural facts, derived at run time or at build time
        let (li, lc) = (interpreted.layout(), compiled.layout());
        assert_eq!(li.facts, lc.facts, "{name}");
        assert_eq!(li.theta_names, lc.theta_names);
        assert_eq!(li.theta_nominal, lc.theta_nominal);
        assert_eq!(li.adaptive, lc.adaptive);
        assert_eq!(li.actuators, lc.actuators);
        assert_eq!(li.facts.proportional_columns, lc.facts.proportional_columns);
        let mut r = ChaCha8Rng::seed_from_u64(7);
        let mut compared = 0usize;
        for (k, spec) in compiled.specs().iter().enumerate() {
            for _ in 0..5 {
                // positive inputs away from the kinks of |x| at 0 and the pitch singularity
                let inputs: Vec<Vec<f64>> = spec
                    .inputs
                    .iter()
                    .map(|(_, n)| (0..*n).map(|_| r.gen_range(0.2..1.2)).collect())
                    .collect();
                let slices: Vec<&[f64]> = inputs.iter().map(|v| v.as_slice()).collect();
                let mut a = vec![0.0; spec.outputs];
                let mut b = vec![0.0; spec.outputs];
                compiled.eval(k, &slices, &mut a).unwrap();
                interpreted.eval(k, &slices, &mut b).unwrap();
                let scale = a.iter().fold(1.0f64, |m, x| m.max(x.abs()));
                for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-12 * scale,
                        "{name}::{}[{i}]: compiled {x} vs interpreted {y}",
                        spec.name
                    );
                }
                compared += a.len();
            }
        }
        assert!(compared > 1000, "{name}: {compared} values compared");
    }
}

#[test]
fn a_wrong_call_through_the_table_is_an_error_not_a_panic() {
    let t = generated::MODELS[0];
    let k = t.index("plant_rhs").unwrap();
    let mut out = vec![0.0; 12];
    let e = t.eval(k, &[&[0.0; 6], &[0.0; 6]], &mut out).unwrap_err();
    assert!(e.to_string().contains("takes 4 inputs"), "{e}");
    assert!(t.eval(999, &[], &mut out).is_err());
}
