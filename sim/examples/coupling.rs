//! How large are the couplings the adaptive loop's W-approximation leaves out?
//!
//! The integrators solve with `W = [A 0; 0 diag(D)]` (the generated 34×34 stiff block
//! and the slow states' exact diagonal). The full Jacobian is `J = [A B; C D]`
//! (`B`: θ̂ ← memory Z, q; `C`: filters ← η, v, θ̂; `D`: memory ← filters). Eliminating the
//! slow block exactly changes the stiff system `M − A` (`M = I/(hγ)`) by the Schur term
//! `E = B (M − D)⁻¹ C`; `‖(M − A)⁻¹ E‖` says how far the W-approximation is from the
//! exact linear solve at step `h` (≪ 1: close; ≳ 1: a method that needs the exact
//! Jacobian cannot take that step). `J` by central differences of the right-hand side.
//!
//! `cargo run --release -p sim --example coupling -- [T]` (state of paper-adaptive at T s)
use nalgebra::DMatrix;
use sim::integrate::StiffSystem;

fn main() {
    let t: f64 = std::env::args()
        .nth(1)
        .map_or(50.0, |a| a.parse().expect("T"));
    let s = sim::Scenario::from_str(
        &format!("base = \"paper-adaptive\"\nduration = {t}\noutput_interval = {t}\n[metrics]\nsettle_time = 0.0\n"),
        "coupling.toml",
    )
    .expect("scenario");
    let x = sim::simulate(&s).expect("run").final_state;
    let mut sys = sim::closed_loop::AdaptiveLoop::new(&s)
        .expect("loop")
        .expect("adaptive");
    let (n, ns) = sys.dims();
    let mut j = DMatrix::zeros(n, n);
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    for c in 0..n {
        let d = 1e-6 * (1.0 + x[c].abs());
        let mut xp = x.clone();
        xp[c] += d;
        sys.rhs(t, &xp, &mut fp).expect("rhs");
        xp[c] -= 2.0 * d;
        sys.rhs(t, &xp, &mut fm).expect("rhs");
        for r in 0..n {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * d);
        }
    }
    let a = j.view((0, 0), (ns, ns)).into_owned();
    let b = j.view((0, ns), (ns, n - ns)).into_owned();
    let c = j.view((ns, 0), (n - ns, ns)).into_owned();
    let d = j.view((ns, ns), (n - ns, n - ns)).into_owned();
    let off_diag = {
        let mut o = d.clone();
        o.fill_diagonal(0.0);
        o.norm()
    };
    println!("state of paper-adaptive at t = {t} s; {n} states, {ns} stiff");
    println!(
        "‖A‖ = {:.3e}, ‖B‖ = {:.3e}, ‖C‖ = {:.3e}, ‖D − diag D‖ = {off_diag:.3e} (Frobenius)",
        a.norm(),
        b.norm(),
        c.norm()
    );
    let gamma = sim::integrate::Tableau::ros34pw2().gamma;
    println!("| h [s] | ‖(M − A)⁻¹ E‖₂ | ‖(M − A)⁻¹ B‖‖(M − D)⁻¹ C‖ |\n|---|---|---|");
    for h in [1e-4, 1e-3, 1.5e-3, 1e-2, 1e-1] {
        let m = 1.0 / (h * gamma);
        let ma = DMatrix::identity(ns, ns) * m - &a;
        let md = DMatrix::identity(n - ns, n - ns) * m - &d;
        let md_c = md.lu().solve(&c).expect("M − D");
        let e = &b * &md_c;
        let lu = ma.lu();
        let k = lu.solve(&e).expect("M − A");
        let kb = lu.solve(&b).expect("M − A");
        let norm2 = |x: &DMatrix<f64>| x.singular_values().max();
        println!(
            "| {h:e} | {:.3e} | {:.3e} |",
            norm2(&k),
            norm2(&kb) * norm2(&md_c)
        );
    }
}
