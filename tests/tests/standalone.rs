//! The generated kernel files stand on their own: each model's `<model>.rs` (and the
//! trajectories' file) compiles with bare `rustc` — no crates, no `crate::` paths — so a
//! user can drop it into firmware or an estimator; the glue that binds it to the run-time
//! crate is the separate `<model>_glue.rs`.

use std::path::Path;
use std::process::Command;

/// `rustc` as cargo found it (`RUSTC`), else from `PATH`.
fn rustc() -> Command {
    Command::new(std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into()))
}

fn compiles_alone(file: &Path, dir: &Path) -> Result<(), String> {
    let o = rustc()
        .args([
            "--edition",
            "2024",
            "--crate-type",
            "lib",
            "--emit=metadata",
        ])
        .args(["-A", "warnings", "--out-dir"])
        .arg(dir)
        .arg(file)
        .output()
        .map_err(|e| format!("cannot run rustc: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&o.stderr).into_owned())
    }
}

/// The source without its comment lines (`//`, `///`).
fn code_of(source: &str) -> String {
    source
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn every_generated_kernel_file_compiles_with_rustc_alone() {
    if rustc().arg("--version").output().is_err() {
        println!("skipped: no `rustc` on PATH and RUSTC unset");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut trajectories = Vec::new();
    let mut names = Vec::new();
    for (file, text) in generated::SOURCES {
        if file.starts_with("models/trajectories/") {
            trajectories.push(codegen::Trajectory::from_str(text, file).unwrap());
            names.push(file.to_string());
            continue;
        }
        let model = codegen::Model::from_str(text, file).unwrap();
        let g = codegen::generate_model_source(&model, file).unwrap();
        for (what, source) in [("kernels", &g.source), ("glue", g.glue.as_ref().unwrap())] {
            // the kernel file names nothing outside itself; the glue names the run-time
            // crate only, never the generator (comments aside)
            let code = code_of(source);
            assert!(
                !code.contains("codegen::"),
                "{file}: {what} names the generator"
            );
            assert!(
                !code.contains("crate::"),
                "{file}: {what} has a crate:: path"
            );
        }
        assert!(!code_of(&g.source).contains("kernel_api::"), "{file}");
        assert!(
            g.glue
                .as_ref()
                .unwrap()
                .contains("impl kernel_api::KernelTable for Table")
        );
        let path = dir.path().join(format!("{}.rs", g.module));
        std::fs::write(&path, &g.source).unwrap();
        compiles_alone(&path, dir.path()).unwrap_or_else(|e| panic!("{file}: {e}"));
    }
    let g = codegen::generate_trajectories_source(&mut trajectories, &names).unwrap();
    assert!(g.glue.is_none());
    let path = dir.path().join("trajectories.rs");
    std::fs::write(&path, &g.source).unwrap();
    compiles_alone(&path, dir.path()).unwrap_or_else(|e| panic!("trajectories: {e}"));
}

#[test]
fn a_broken_kernel_file_does_not_compile_alone() {
    // the check above can fail: the same rustc call refuses a file that needs a crate
    if rustc().arg("--version").output().is_err() {
        println!("skipped: no `rustc` on PATH and RUSTC unset");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("needs_a_crate.rs");
    std::fs::write(
        &path,
        "pub fn f(x: kernel_api::Interval) -> kernel_api::Interval { x }\n",
    )
    .unwrap();
    assert!(compiles_alone(&path, dir.path()).is_err());
}

#[test]
fn the_run_time_crates_do_not_link_the_code_printer() {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for package in [
        "kernel-api",
        "generated",
        "sim",
        "sweep",
        "verify",
        "identify",
    ] {
        let o = Command::new(&cargo)
            .current_dir(&root)
            .args([
                "tree",
                "--offline",
                "--prefix",
                "none",
                "-e",
                "normal,no-proc-macro",
            ])
            .args(["-p", package])
            .output()
            .expect("cargo");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let tree = String::from_utf8_lossy(&o.stdout);
        let crates: Vec<&str> = tree.lines().filter_map(|l| l.split(' ').next()).collect();
        assert!(crates.contains(&"kernel-api"), "{package}: {tree}");
        for printer in ["syn", "quote", "prettyplease", "proc-macro2"] {
            assert!(
                !crates.contains(&printer),
                "{package} links {printer}:\n{tree}"
            );
        }
    }
}
