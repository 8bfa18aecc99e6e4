use nalgebra::DMatrix;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let duration: f64 = args.get(1).map_or(200.0, |s| s.parse().unwrap());
    let c: f64 = args.get(2).map_or(0.0, |s| s.parse().unwrap());
    let gamma0: f64 = args.get(3).map_or(10.0, |s| s.parse().unwrap());
    let zdiag_file = args.get(4).cloned();
    let eta = r#"eta_d = ["3*sin(0.1*t) + 0.6*sin(0.7*t) + 0.3*sin(1.9*t)",
         "3*(1 - cos(0.1*t)) + 0.6*sin(0.9*t) + 0.3*sin(2.3*t)",
         "0.05*t + 0.5*sin(0.8*t) + 0.2*sin(2.1*t)",
         "0.25*sin(0.6*t) + 0.1*sin(1.7*t)",
         "0.25*sin(0.5*t) + 0.1*sin(1.3*t)",
         "0.1*t + 0.5*sin(0.4*t) + 0.2*sin(1.5*t)"]"#;
    let mut gains = String::new();
    if let Some(f) = &zdiag_file {
        let d: Vec<f64> = std::fs::read_to_string(f).unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect();
        // k_j = c / (gamma Z_jj)
        let k: Vec<String> = d.iter().map(|z| format!("{:?}", c / (gamma0 * z))).collect();
        gains = format!("gamma = {gamma0:?}\nk_theta = [{}]\n", k.join(", "));
    } else {
        gains = format!("gamma = {gamma0:?}\n");
    }
    let text = format!("base = \"bluerov2-adaptive\"\nduration = {duration:?}\n[metrics]\nsettle_time = {:?}\n[trajectory]\nname = \"x\"\n{eta}\n[adaptive]\n{gains}\n", duration * 0.6);
    let s = sim::Scenario::from_str(&text, "scratch.toml").unwrap();
    let t0 = std::time::Instant::now();
    let run = sim::simulate(&s).unwrap();
    let l = s.model().layout();
    let z = sim::run::memory_matrix(l, &run.final_state);
    let d: Vec<f64> = (0..z.nrows()).map(|i| z[(i, i)]).collect();
    let zhat = DMatrix::from_fn(z.nrows(), z.nrows(), |i, j| z[(i, j)] / (d[i] * d[j]).sqrt());
    let e = zhat.symmetric_eigenvalues();
    println!("wall {:.2}s steps {} ; λ(Ẑ) min {:.3e} max {:.3e}", t0.elapsed().as_secs_f64(), run.summary.stats.steps_accepted, e.min(), e.max());
    std::fs::write("/tmp/scratch/zdiag.txt", d.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(" ")).unwrap();
    let a = run.summary.adaptive.as_ref().unwrap();
    let mut line = String::new();
    for p in &a.parameters { line += &format!("{}:{:.1e} ", p.name, p.final_error); }
    println!("{line}");
    println!("within 1%: {} ; sat {:?}", a.converged_1pct.len(), run.summary.actuators.as_ref().map(|x| x.saturated_fraction.clone()));
    println!("zdiag {:?}", d.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>());
}
