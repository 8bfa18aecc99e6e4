//! Emitted-and-compiled code equals the interpreter: the build script compiled 24 random
//! expression kernels (seed 0x5EED); the same expressions are rebuilt here and
//! evaluated with the interpreter on random inputs.

use codegen::Tape;
use codegen::testgen::{SplitMix, random_kernels};
use generated::random_kernels as rk;

#[test]
fn compiled_random_kernels_match_the_interpreter() {
    let (arena, kernels, vars) = random_kernels(0x5EED, 24);
    type Kernel = fn(&[f64; 3]) -> [f64; 3];
    let compiled: [Kernel; 24] = [
        rk::random_0,
        rk::random_1,
        rk::random_2,
        rk::random_3,
        rk::random_4,
        rk::random_5,
        rk::random_6,
        rk::random_7,
        rk::random_8,
        rk::random_9,
        rk::random_10,
        rk::random_11,
        rk::random_12,
        rk::random_13,
        rk::random_14,
        rk::random_15,
        rk::random_16,
        rk::random_17,
        rk::random_18,
        rk::random_19,
        rk::random_20,
        rk::random_21,
        rk::random_22,
        rk::random_23,
    ];
    let mut r = SplitMix(7);
    for (k, f) in kernels.iter().zip(compiled) {
        let tape = Tape::new(&arena, &vars, &k.outputs).unwrap();
        for _ in 0..100 {
            let x = [
                r.uniform(0.5, 1.5),
                r.uniform(0.5, 1.5),
                r.uniform(0.5, 1.5),
            ];
            let want = tape.eval(&x);
            let got = f(&x);
            for i in 0..3 {
                assert!(
                    (got[i] - want[i]).abs() <= 1e-12 * (1.0 + want[i].abs()),
                    "{}[{i}] at {x:?}: {} vs {}",
                    k.name,
                    got[i],
                    want[i]
                );
            }
        }
    }
}
