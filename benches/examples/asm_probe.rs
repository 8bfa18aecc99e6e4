//! Disassembly probe (not a benchmark): `#[inline(never)]` wrappers around generated
//! kernels so `objdump -d` shows what one call compiles to.
//! `cargo build --release -p auv-benches --example asm_probe && objdump -dC target/release/examples/asm_probe`
use std::hint::black_box;

#[inline(never)]
pub fn probe_regressor(
    e: &[f64; 3],
    v: &[f64; 6],
    vr: &[f64; 6],
    ar: &[f64; 6],
    out: &mut [f64; 132],
) {
    *out = generated::remus::controller_regressor(e, v, vr, ar);
}

#[inline(never)]
pub fn probe_closed_loop_rhs(
    x: &[f64; 12],
    traj: &[f64; 18],
    kp: &[f64; 6],
    kd: &[f64; 6],
    th: &[f64; 22],
    out: &mut [f64; 12],
) {
    *out = generated::remus::ideal_closed_loop_rhs(x, traj, kp, kd, th);
}

#[inline(never)]
pub fn probe_regressor_lanes(
    e: &[[f64; 8]; 3],
    v: &[[f64; 8]; 6],
    vr: &[[f64; 8]; 6],
    ar: &[[f64; 8]; 6],
    out: &mut [[f64; 8]; 57],
) {
    *out = generated::remus::controller_regressor_lanes::<8>(e, v, vr, ar);
}

fn main() {
    let mut o = [0.0; 132];
    let mut f = [0.0; 12];
    let v = black_box([0.3; 6]);
    probe_regressor(black_box(&[0.1, 0.2, 0.3]), &v, &v, &v, &mut o);
    let x = black_box([0.2; 12]);
    let traj = black_box([0.1; 18]);
    probe_closed_loop_rhs(&x, &traj, &v, &v, &black_box([1.0; 22]), &mut f);
    let mut l = [[0.0; 8]; 57];
    let e8 = black_box([[0.1; 8]; 3]);
    let v8 = black_box([[0.2; 8]; 6]);
    probe_regressor_lanes(&e8, &v8, &v8, &v8, &mut l);
    println!("{} {} {}", o[3], f[7], l[5][3]);
}
