//! Size and speed of the exported controllers (issue 17): for REMUS and the BlueROV2,
//! ideal and adaptive, Rust and C, f64 and f32 — the machine code (`.text`, summed over
//! the object's `.text*` sections, from `size -A`), the controller's state (bytes), and
//! the time per `step`: the Rust export through its in-tree copy (this process) and the C
//! export through its harness's `--time` mode, both stepping from the same state.
//!
//! `cargo run --release -p auv-benches --example export_size` (needs `cc`, `rustc` and
//! binutils' `size` on the PATH; prints a markdown table).

use std::hint::black_box;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use codegen::emit::{Dialect, Float};
use codegen::export::{ControllerKind, ExportDefaults, export_package};
use sim::sampled::{sampled_gains, sampled_theta0};

fn text_bytes(object: &Path) -> usize {
    let out = Command::new("size")
        .arg("-A")
        .arg(object)
        .output()
        .expect("binutils `size`");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with(".text"))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse::<usize>().ok())
        .sum()
}

fn run(cmd: &mut Command) {
    let out = cmd.output().expect("compiler");
    assert!(
        out.status.success(),
        "{:?}: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The first step frame of scenario `s`: `dt, η(0), v(0), [η_d, η̇_d, η̈_d](0)`.
fn frame(s: &sim::Scenario, dt: f64) -> Vec<f64> {
    let mut traj = sim::closed_loop::TrajectorySource::from_spec(s.trajectory(), s.source())
        .expect("trajectory");
    let mut v = vec![dt];
    v.extend(s.eta0());
    v.extend(s.nu0());
    v.extend(traj.sample(0.0));
    v
}

/// Nanoseconds per step of the in-tree Rust export, stepping `n` times from `frame`.
fn rust_ns_per_step(s: &sim::Scenario, adaptive: bool, single: bool, frame: &[f64], n: u32) -> f64 {
    let model = s.model().name().to_string();
    let mut c = generated::exported_controller(
        &model,
        adaptive,
        single,
        &sampled_gains(s),
        &sampled_theta0(s),
    )
    .expect("compiled")
    .expect("valid gains");
    let a = |r: std::ops::Range<usize>| -> [f64; 6] { frame[r].try_into().unwrap() };
    let (eta, nu) = (a(1..7), a(7..13));
    let traj: [f64; 18] = frame[13..31].try_into().unwrap();
    let start = Instant::now();
    for _ in 0..n {
        black_box(c.step(frame[0], black_box(&eta), &nu, &traj).expect("step"));
    }
    start.elapsed().as_secs_f64() * 1e9 / f64::from(n)
}

fn c_ns_per_step(dir: &Path, init: &[f64], frame: &[f64], n: u32) -> f64 {
    let exe = dir.join("harness");
    let sources: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "c"))
        .collect();
    run(Command::new("cc")
        .args(codegen::export::STRICT_C_FLAGS)
        .arg("-I")
        .arg(dir)
        .arg(dir.join("test/harness.c"))
        .args(&sources)
        .arg("-o")
        .arg(&exe));
    let mut child = Command::new(&exe)
        .args(["--time", &n.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let bytes: Vec<u8> = init
        .iter()
        .chain(frame)
        .flat_map(|x| x.to_le_bytes())
        .collect();
    std::io::Write::write_all(child.stdin.as_mut().unwrap(), &bytes).unwrap();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    text.split_whitespace()
        .next()
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("harness said {text:?}"))
}

fn state_bytes(model: &str, adaptive: bool, single: bool) -> usize {
    use generated::{bluerov2, remus};
    use std::mem::size_of;
    match (model, adaptive, single) {
        ("remus", false, false) => size_of::<remus::export::ideal_f64::Controller>(),
        ("remus", false, true) => size_of::<remus::export::ideal_f32::Controller>(),
        ("remus", true, false) => size_of::<remus::export::adaptive_f64::Controller>(),
        ("remus", true, true) => size_of::<remus::export::adaptive_f32::Controller>(),
        ("bluerov2", false, false) => size_of::<bluerov2::export::ideal_f64::Controller>(),
        ("bluerov2", false, true) => size_of::<bluerov2::export::ideal_f32::Controller>(),
        ("bluerov2", true, false) => size_of::<bluerov2::export::adaptive_f64::Controller>(),
        _ => size_of::<bluerov2::export::adaptive_f32::Controller>(),
    }
}

fn main() {
    let tmp = tempfile::tempdir().unwrap();
    println!(
        "| model | controller | float | Rust `.text` [bytes] | C `.text` [bytes] | state [bytes] | Rust step [ns] | C step [ns] |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (model_name, scenario_prefix) in [("remus", "paper"), ("bluerov2", "bluerov2")] {
        for kind in [ControllerKind::Ideal, ControllerKind::Adaptive] {
            let s = sim::Scenario::load_with_model(
                &format!("{scenario_prefix}-{}", kind.name()),
                Some(model_name),
            )
            .unwrap();
            let model = codegen::Model::from_file(Path::new(&s.model().layout().file)).unwrap();
            let derived = codegen::derive(&model).unwrap();
            let g = sampled_gains(&s);
            let defaults = ExportDefaults {
                scenario: s.name().to_string(),
                gains: g.clone(),
                theta0: sampled_theta0(&s),
            };
            let adaptive = kind == ControllerKind::Adaptive;
            let mut init = g.harness_frame(adaptive);
            init.extend(sampled_theta0(&s));
            let fr = frame(&s, 0.01);
            for float in [Float::F64, Float::F32] {
                let mut text = [0usize; 2];
                let mut c_ns = 0.0;
                for (i, dialect) in [Dialect::Rust, Dialect::C].into_iter().enumerate() {
                    let dir = tmp.path().join(format!(
                        "{model_name}-{}-{i}-{}",
                        kind.name(),
                        float.name()
                    ));
                    for f in
                        export_package(&model, &derived, kind, dialect, float, &defaults).unwrap()
                    {
                        let p = dir.join(&f.path);
                        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
                        std::fs::write(p, f.text).unwrap();
                    }
                    let obj = dir.join("out.o");
                    if dialect == Dialect::Rust {
                        run(Command::new("rustc")
                            .args(["--edition", "2024", "--crate-type", "lib", "--emit", "obj"])
                            .args(["-C", "opt-level=3", "-C", "panic=abort", "-o"])
                            .arg(&obj)
                            .arg(dir.join("src/lib.rs")));
                    } else {
                        let c = std::fs::read_dir(&dir)
                            .unwrap()
                            .filter_map(|e| e.ok().map(|e| e.path()))
                            .find(|p| p.extension().is_some_and(|x| x == "c"))
                            .unwrap();
                        run(Command::new("cc")
                            .args(["-std=c99", "-O2", "-c", "-o"])
                            .arg(&obj)
                            .arg(&c));
                        c_ns = c_ns_per_step(&dir, &init, &fr, 200_000);
                    }
                    text[i] = text_bytes(&obj);
                }
                let single = float == Float::F32;
                let rust_ns = rust_ns_per_step(&s, adaptive, single, &fr, 200_000);
                println!(
                    "| {model_name} | {} | {} | {} | {} | {} | {:.0} | {:.0} |",
                    kind.name(),
                    float.name(),
                    text[0],
                    text[1],
                    state_bytes(model_name, adaptive, single),
                    rust_ns,
                    c_ns
                );
            }
        }
    }
}
