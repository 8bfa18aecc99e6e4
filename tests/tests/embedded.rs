//! The C export as a firmware engineer builds it (issue 26): cross-compiled for a
//! Cortex-M4F (`arm-none-eabi-gcc`, single-precision FPU, freestanding) with the strict
//! flags, only `memcpy`/`memset` left undefined and no double-precision helper; and built
//! for ARM Linux (`arm-linux-gnueabihf-gcc`) and run under `qemu-arm` on a recorded
//! trajectory, its outputs bit-identical to the host build's.
//!
//! The tools are Debian packages (`gcc-arm-none-eabi`, `gcc-arm-linux-gnueabihf`,
//! `qemu-user`) that `.ci/run` installs; where one is missing the test prints why it
//! skipped, and fails instead when `AUV_REQUIRE_CROSS=1` (set by `.ci/run` once they are
//! installed) — a skip never passes silently in CI.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use codegen::emit::{Dialect, Float};
use codegen::export::{ControllerKind, ExportDefaults, STRICT_C_FLAGS, export_package};
use sim::Scenario;
use sim::actuated::closed_loop::ActuatedScenario;
use sim::sampled::{sampled_gains, sampled_theta0};

/// Whether `tool` runs; otherwise the reason to skip (or a failure under
/// `AUV_REQUIRE_CROSS=1`).
fn have(tool: &str, package: &str) -> bool {
    let ok = Command::new(tool)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        let why = format!("`{tool}` not found (Debian package {package}; `.ci/run` installs it)");
        assert!(
            std::env::var("AUV_REQUIRE_CROSS").as_deref() != Ok("1"),
            "AUV_REQUIRE_CROSS=1 but {why}"
        );
        println!("skipped: {why}");
    }
    ok
}

/// `files` written into `dir/SCENARIO-FLOAT`, that folder.
fn write_files(
    dir: &Path,
    scenario: &str,
    float: Float,
    files: Vec<codegen::export::ExportFile>,
) -> PathBuf {
    let out = dir.join(format!("{scenario}-{}", float.name()));
    for f in files {
        let p = out.join(&f.path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, f.text).unwrap();
    }
    out
}

/// The exported C package of `scenario`'s controller, written into `dir`.
fn package(dir: &Path, scenario: &str, kind: ControllerKind, float: Float) -> (PathBuf, Scenario) {
    let s = Scenario::load(scenario).unwrap();
    let model = s.model().parsed().unwrap();
    let derived = codegen::derive(&model).unwrap();
    let defaults = ExportDefaults {
        scenario: s.name().to_string(),
        gains: sampled_gains(&s),
        theta0: sampled_theta0(&s),
    };
    let files = export_package(&model, &derived, kind, Dialect::C, float, &defaults).unwrap();
    (write_files(dir, scenario, float, files), s)
}

fn controller_source(pkg: &Path) -> PathBuf {
    std::fs::read_dir(pkg)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "c"))
        .unwrap()
}

fn run(cmd: &mut Command) -> std::process::Output {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

const CASES: [(&str, ControllerKind); 4] = [
    ("paper-ideal", ControllerKind::Ideal),
    ("paper-adaptive", ControllerKind::Adaptive),
    ("bluerov2-ideal", ControllerKind::Ideal),
    ("bluerov2-adaptive", ControllerKind::Adaptive),
];

#[test]
fn the_f32_export_builds_for_a_cortex_m4f_with_only_memcpy_and_memset_undefined() {
    if !have("arm-none-eabi-gcc", "gcc-arm-none-eabi") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (scenario, kind) in CASES {
        let (pkg, _) = package(dir.path(), scenario, kind, Float::F32);
        let (obj, undefined) = cortex_m4f_object(&pkg);
        // a double-precision helper (__aeabi_dadd, …) would be a software double
        assert!(
            undefined.iter().all(|u| u == "memcpy" || u == "memset"),
            "{scenario}: undefined {undefined:?}"
        );
        let size = run(Command::new("arm-none-eabi-size").arg(&obj));
        let text = String::from_utf8_lossy(&size.stdout)
            .lines()
            .nth(1)
            .and_then(|l| l.split_whitespace().next().map(str::to_string))
            .unwrap();
        println!("{scenario} f32 on Cortex-M4F: text {text} bytes, undefined {undefined:?}");
    }
}

/// The package's controller compiled for a Cortex-M4F (single-precision FPU, hard float,
/// freestanding, the strict flags) and its undefined symbols.
fn cortex_m4f_object(pkg: &Path) -> (PathBuf, Vec<String>) {
    let obj = pkg.join("controller.o");
    run(Command::new("arm-none-eabi-gcc")
        .args(["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16"])
        .args(["-mfloat-abi=hard", "-ffreestanding"])
        .args(STRICT_C_FLAGS)
        .arg("-c")
        .arg(controller_source(pkg))
        .arg("-o")
        .arg(&obj));
    let nm = run(Command::new("arm-none-eabi-nm").arg("-u").arg(&obj));
    let undefined = String::from_utf8_lossy(&nm.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().last().map(str::to_string))
        .collect();
    (obj, undefined)
}

/// The harness input of a recorded run: the init frame, then one step frame per 10 ms of
/// the scenario's continuous simulation (its states, and the desired trajectory there).
fn recorded_frames(s: &Scenario, adaptive: bool, seconds: f64) -> Vec<u8> {
    let mut frames = sampled_gains(s).harness_frame(adaptive);
    frames.extend(sampled_theta0(s));
    let short = Scenario::from_str(
        &format!(
            "base = \"{}\"\nduration = {seconds}\noutput_interval = 0.01\n[metrics]\nsettle_time = 0.0\n",
            s.name()
        ),
        "recorded.toml",
    )
    .unwrap();
    let out = sim::simulate(&short).unwrap();
    let traj = sim::closed_loop::TrajectoryEnclosure::from_spec(short.trajectory(), short.source())
        .unwrap();
    let col = |n: &str| out.column(n).unwrap();
    let t = col("t");
    let state: Vec<Vec<f64>> = [
        "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
    ]
    .iter()
    .map(|n| col(n))
    .collect();
    for (k, &tk) in t.iter().enumerate() {
        frames.push(0.01);
        frames.extend(state.iter().map(|c| c[k]));
        // η_d, η̇_d, η̈_d at t (the lower end of the point enclosure: any fixed input will do)
        frames.extend(traj.over(tk, tk).iter().map(|iv| iv.lo));
    }
    frames.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The package's test harness built for this machine and, static, for ARM Linux.
fn host_and_arm_harness(pkg: &Path) -> (PathBuf, PathBuf) {
    let sources = [pkg.join("test/harness.c"), controller_source(pkg)];
    let (host, arm) = (pkg.join("host"), pkg.join("arm"));
    run(
        Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
            .args(STRICT_C_FLAGS)
            .arg("-I")
            .arg(pkg)
            .args(&sources)
            .arg("-o")
            .arg(&host),
    );
    run(Command::new("arm-linux-gnueabihf-gcc")
        .args(STRICT_C_FLAGS)
        .arg("-static")
        .arg("-I")
        .arg(pkg)
        .args(&sources)
        .arg("-o")
        .arg(&arm));
    (host, arm)
}

fn replies(exe: &mut Command, input: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut child = exe
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let bytes = input.to_vec();
    let writer = std::thread::spawn(move || stdin.write_all(&bytes));
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(o.status.success(), "{exe:?} exited {:?}", o.status);
    o.stdout
}

#[test]
fn the_arm_linux_build_under_qemu_equals_the_host_build_bit_for_bit() {
    if !have("arm-linux-gnueabihf-gcc", "gcc-arm-linux-gnueabihf") || !have("qemu-arm", "qemu-user")
    {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (scenario, kind) in [CASES[1], CASES[2]] {
        for float in [Float::F32, Float::F64] {
            let (pkg, s) = package(dir.path(), scenario, kind, float);
            let (host, arm) = host_and_arm_harness(&pkg);
            let input = recorded_frames(&s, kind == ControllerKind::Adaptive, 5.0);
            let on_host = replies(&mut Command::new(&host), &input);
            let on_arm = replies(Command::new("qemu-arm").arg(&arm), &input);
            let width = 8 * (13 + s.theta_true().len());
            let steps = on_host.len() / width;
            assert!(steps > 400, "{scenario}: {steps} replies");
            // the controller ran (status OK) on the recorded states, not refused them
            let ok = on_host
                .chunks(width)
                .filter(|r| f64::from_le_bytes(r[..8].try_into().unwrap()) == 0.0)
                .count();
            assert_eq!(ok, steps, "{scenario}: {ok} of {steps} steps OK");
            assert!(
                on_host == on_arm,
                "{scenario} {}: the ARM build's outputs differ from the host's",
                float.name()
            );
            println!(
                "{scenario} {}: {steps} steps, ARM (qemu) = host bit for bit",
                float.name()
            );
        }
    }
}

/// The C package of the controller file of the actuated scenario `scenario`.
fn controller_file_package(
    dir: &Path,
    scenario: &str,
    float: Float,
) -> (PathBuf, ActuatedScenario) {
    let s = ActuatedScenario::load(scenario).unwrap();
    let controller = codegen::ControllerModel::from_str(
        s.controller.text(),
        s.controller.file(),
        s.plant.model(),
    )
    .unwrap();
    let export = codegen::export_actuated::ControllerExport {
        plant: s.plant.model(),
        controller: &controller,
        scenario: s.spec.name.clone(),
        references: s.references.clone(),
        waypoints: s.waypoints.clone(),
    };
    let files = codegen::export_actuated_c::export_controller_c(&export, float).unwrap();
    (write_files(dir, scenario, float, files), s)
}

/// The harness input of a recorded run of an actuated scenario: its first plant state,
/// then a step of the run's output interval at every output time with the plant state
/// there. Returns the states, the interval and the input.
fn recorded_plant_frames(s: &ActuatedScenario) -> (Vec<[f64; 12]>, f64, Vec<u8>) {
    let run = sim::actuated::closed_loop::simulate(s).unwrap();
    let dt = run.time[1] - run.time[0];
    let states: Vec<[f64; 12]> = run
        .rows
        .iter()
        .map(|r| std::array::from_fn(|i| r[i]))
        .collect();
    let mut frames: Vec<f64> = states[0].to_vec();
    for x in &states {
        frames.push(dt);
        frames.extend(x);
    }
    let input = frames.iter().flat_map(|x| x.to_le_bytes()).collect();
    (states, dt, input)
}

/// The in-tree Rust export stepped on `states` every `dt`: per step the commands, the
/// internal states and the leg (−1 without guidance).
macro_rules! rust_export_replies {
    ($module:ident, $s:expr, $states:expr, $dt:expr, guided) => {{
        let waypoints: Vec<[f64; $module::WAYPOINT_DIM]> = $s
            .waypoints
            .iter()
            .map(|w| w.clone().try_into().unwrap())
            .collect();
        let refs = $s.references.clone().try_into().unwrap();
        let mut c = $module::Controller::new(&$states[0], &refs, &waypoints).unwrap();
        let mut out = Vec::new();
        for x in $states {
            let cmd = c.step($dt, x).unwrap();
            out.push((cmd.to_vec(), c.states().to_vec(), c.leg() as f64));
        }
        out
    }};
    ($module:ident, $s:expr, $states:expr, $dt:expr, plain) => {{
        let refs = $s.references.clone().try_into().unwrap();
        let mut c = $module::Controller::new(&$states[0], &refs).unwrap();
        let mut out = Vec::new();
        for x in $states {
            let cmd = c.step($dt, x).unwrap();
            out.push((cmd.to_vec(), c.states().to_vec(), -1.0));
        }
        out
    }};
}

/// [`rust_export_replies`] for the in-tree f32 export: the frames, the period, the
/// references and the waypoints rounded to f32 as the C harness rounds them, the replies
/// widened back to f64 (exactly).
macro_rules! rust_f32_export_replies {
    ($module:ident, $s:expr, $states:expr, $dt:expr, $guided:tt) => {{
        let states: Vec<[f32; 12]> = $states.iter().map(|x| x.map(|v| v as f32)).collect();
        let refs: Vec<f32> = $s.references.iter().map(|v| *v as f32).collect();
        let refs = refs.try_into().unwrap();
        let widen = |v: &[f32]| v.iter().map(|x| f64::from(*x)).collect::<Vec<f64>>();
        let mut out = Vec::new();
        rust_f32_export_replies!(@run $module, $s, states, refs, $dt, widen, out, $guided);
        out
    }};
    (@run $module:ident, $s:expr, $states:ident, $refs:ident, $dt:expr, $widen:ident, $out:ident, guided) => {
        let waypoints: Vec<[f32; $module::WAYPOINT_DIM]> = $s
            .waypoints
            .iter()
            .map(|w| std::array::from_fn(|i| w[i] as f32))
            .collect();
        let mut c = $module::Controller::new(&$states[0], &$refs, &waypoints).unwrap();
        for x in &$states {
            let cmd = c.step($dt as f32, x).unwrap();
            $out.push(($widen(&cmd), $widen(c.states()), c.leg() as f64));
        }
    };
    (@run $module:ident, $s:expr, $states:ident, $refs:ident, $dt:expr, $widen:ident, $out:ident, plain) => {
        let mut c = $module::Controller::new(&$states[0], &$refs).unwrap();
        for x in &$states {
            let cmd = c.step($dt as f32, x).unwrap();
            $out.push(($widen(&cmd), $widen(c.states()), -1.0));
        }
    };
}

#[test]
fn controller_files_export_as_c_equal_to_the_rust_export_in_f64_and_in_f32() {
    use generated::remus100_actuated::export::{remus100_alos, remus100_autopilot};
    use generated::remus100_actuated::export_f32::{
        remus100_alos as alos32, remus100_autopilot as autopilot32,
    };
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if !have(&cc, "gcc") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for scenario in ["remus100-lawnmower", "remus100-depth-step"] {
        let s = ActuatedScenario::load(scenario).unwrap();
        let (states, dt, input) = recorded_plant_frames(&s);
        let rust = match scenario {
            "remus100-lawnmower" => rust_export_replies!(remus100_alos, s, &states, dt, guided),
            _ => rust_export_replies!(remus100_autopilot, s, &states, dt, plain),
        };
        let rust32 = match scenario {
            "remus100-lawnmower" => rust_f32_export_replies!(alos32, s, &states, dt, guided),
            _ => rust_f32_export_replies!(autopilot32, s, &states, dt, plain),
        };
        for float in [Float::F64, Float::F32] {
            let (pkg, _) = controller_file_package(dir.path(), scenario, float);
            let exe = pkg.join("harness");
            run(Command::new(&cc)
                .args(STRICT_C_FLAGS)
                .arg("-I")
                .arg(&pkg)
                .arg(pkg.join("test/harness.c"))
                .arg(controller_source(&pkg))
                .arg("-o")
                .arg(&exe));
            let bytes = replies(&mut Command::new(&exe), &input);
            let values: Vec<f64> = bytes
                .chunks(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            let (m, n) = (rust[0].0.len(), rust[0].1.len());
            let replies: Vec<&[f64]> = values.chunks(2 + m + n).collect();
            assert_eq!(replies.len(), rust.len(), "{scenario}: one reply a step");
            let (mut worst, mut legs_differ) = (0.0f64, 0usize);
            for (k, (c, (cmd, own, leg))) in replies.iter().zip(&rust).enumerate() {
                assert_eq!(c[0], 0.0, "{scenario} step {k}: status {}", c[0]);
                let theirs = cmd.iter().chain(own).chain([leg]);
                if float == Float::F64 {
                    for (a, b) in c[1..].iter().zip(theirs) {
                        assert_eq!(a.to_bits(), b.to_bits(), "{scenario} step {k}: {a} vs {b}");
                    }
                } else {
                    for (a, b) in c[1..1 + m].iter().zip(cmd) {
                        worst = worst.max((a - b).abs() / (1.0 + b.abs()));
                    }
                    legs_differ += usize::from(c[1 + m + n] != *leg);
                    // the Rust f32 export is the C float build, bit for bit
                    let (cmd32, own32, leg32) = &rust32[k];
                    for (a, b) in c[1..].iter().zip(cmd32.iter().chain(own32).chain([leg32])) {
                        assert_eq!(
                            a.to_bits(),
                            b.to_bits(),
                            "{scenario} f32 step {k}: C {a} vs Rust {b}"
                        );
                    }
                }
            }
            println!(
                "{scenario} {}: {} steps of {dt} s, equal to the Rust export in the same type bit for bit; largest relative command difference from the Rust f64 export {worst:.2e}, {legs_differ} steps on another leg",
                float.name(),
                rust.len()
            );
            // f32 rounding, and the integrators' forward Euler accumulating it: commands
            // within 1e-3 of the f64 ones (relative to 1 + |u|; 3.1e-4 measured), the
            // legs switching within a step of each other
            assert!(worst < 1e-3, "{scenario} f32: {worst:e}");
            assert!(legs_differ <= 2, "{scenario} f32: {legs_differ}");
        }
    }
}

#[test]
fn a_controller_file_built_for_arm_linux_under_qemu_equals_the_host_build_bit_for_bit() {
    if !have("arm-linux-gnueabihf-gcc", "gcc-arm-linux-gnueabihf") || !have("qemu-arm", "qemu-user")
    {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for float in [Float::F32, Float::F64] {
        let (pkg, s) = controller_file_package(dir.path(), "remus100-lawnmower", float);
        let (host, arm) = host_and_arm_harness(&pkg);
        let (states, _, input) = recorded_plant_frames(&s);
        let on_host = replies(&mut Command::new(&host), &input);
        let on_arm = replies(Command::new("qemu-arm").arg(&arm), &input);
        assert_eq!(
            on_host.len(),
            states.len() * 8 * (2 + 3 + s.controller.state_names().len())
        );
        assert!(
            on_host == on_arm,
            "{}: the ARM build's outputs differ from the host's",
            float.name()
        );
        println!(
            "remus100-lawnmower {}: {} steps, ARM (qemu) = host bit for bit",
            float.name(),
            states.len()
        );
    }
}

#[test]
fn controller_files_build_for_a_cortex_m4f_with_nothing_undefined_but_memcpy_and_memset() {
    if !have("arm-none-eabi-gcc", "gcc-arm-none-eabi") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for scenario in [
        "remus100-lawnmower",
        "remus100-depth-step",
        "remus100-heading-step-ismc",
    ] {
        let (pkg, _) = controller_file_package(dir.path(), scenario, Float::F32);
        let (obj, undefined) = cortex_m4f_object(&pkg);
        assert!(
            undefined.iter().all(|u| u == "memcpy" || u == "memset"),
            "{scenario}: undefined {undefined:?}"
        );
        let size = run(Command::new("arm-none-eabi-size").arg(&obj));
        println!(
            "{scenario} controller file, f32 on Cortex-M4F: {}",
            String::from_utf8_lossy(&size.stdout)
                .lines()
                .nth(1)
                .unwrap_or("")
                .trim()
        );
    }
}
