//! Build script: runs the symbolic generator on every model file in `models/` and every
//! trajectory file in `models/trajectories/`, writing the kernels into `OUT_DIR`.
//! Set `AUV_GENERATED_DIR=DIR` to also write a copy for reading.
//!
//! An invalid file stops the build with the same message `auv check` gives (file, line,
//! field) and no panic. `AUV_SKIP_INVALID_MODELS=1` instead leaves an invalid model out
//! of the build with a warning, so that `auv check --model models/that.toml` can be built
//! and run to diagnose it (the default model `remus` cannot be left out: the simulator
//! and the verifier are compiled against it).

use std::fs;
use std::path::{Path, PathBuf};

fn toml_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = fs::read_dir(dir)
        .unwrap_or_else(|e| fail(&format!("cannot read {}: {e}", dir.display())))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

fn write_if_changed(path: &Path, text: &str) {
    if fs::read_to_string(path).ok().as_deref() != Some(text) {
        fs::write(path, text)
            .unwrap_or_else(|e| fail(&format!("cannot write {}: {e}", path.display())));
    }
}

/// Stop the build with a message cargo shows as it is (no panic, no backtrace).
fn fail(message: &str) -> ! {
    eprintln!("error: {message}");
    println!("cargo:warning={message}");
    std::process::exit(1)
}

/// The exported controllers' Rust sources (ideal and adaptive, f64 and f32), named
/// `ideal_f64` etc.
fn exported_controllers(model: &codegen::Model) -> Result<Vec<(String, String)>, String> {
    use codegen::emit::Float;
    use codegen::export::{ControllerKind, rust_controller};
    let derived = codegen::derive(model).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for kind in [ControllerKind::Ideal, ControllerKind::Adaptive] {
        for float in [Float::F64, Float::F32] {
            let text = rust_controller(model, &derived, kind, float).map_err(|e| e.to_string())?;
            out.push((format!("{}_{}", kind.name(), float.name()), text));
        }
    }
    Ok(out)
}

/// The registry of embedded source files: each model and trajectory file's text, by its
/// path relative to the workspace root, so that the binary can check, re-derive and
/// export its compiled models from any folder.
fn embedded_sources(rels: &[String]) -> String {
    let items: Vec<String> = rels
        .iter()
        .map(|rel| {
            format!(
                "    (\"{rel}\", include_str!(concat!(env!(\"CARGO_MANIFEST_DIR\"), \"/../{rel}\"))),\n"
            )
        })
        .collect();
    format!(
        "/// The model and trajectory files this build was generated from, embedded: `(path\n/// relative to the workspace root, text)`, models first, in file order.\npub static SOURCES: &[(&str, &str)] = &[\n{}];\n",
        items.concat()
    )
}

/// The registries over every compiled model, in file order: `MODELS`, `IDENTIFIABLE`
/// and `exported_controller`.
fn registries(names: &[String], identifiable_names: &[String]) -> String {
    // registries over every compiled model, in file order
    let registry = |doc: &str, name: &str, ty: &str, item: &str| {
        let items: Vec<String> = names.iter().map(|m| format!("&{m}::{item}")).collect();
        format!(
            "/// {doc}\npub static {name}: &[{ty}] = &[{}];\n",
            items.join(", ")
        )
    };
    let mut modules = registry(
        "Every compiled model's kernel table, in file order.",
        "MODELS",
        "&dyn kernel_api::KernelTable",
        "TABLE",
    );
    modules.push_str(&format!(
        "/// The identifiable parameterisations of the compiled models that have proportional\n/// regressor columns (`NAME_identifiable`), in file order.\npub static IDENTIFIABLE: &[&dyn kernel_api::KernelTable] = &[{}];\n",
        identifiable_names
            .iter()
            .map(|m| format!("&{m}::TABLE"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let arms: Vec<String> = names
        .iter()
        .map(|m| {
            format!(
                "        \"{m}\" => Some({m}::export::sampled(adaptive, single, gains, theta0)),\n"
            )
        })
        .collect();
    modules.push_str(&format!(
        "/// The in-tree copy of compiled model `model`'s exported controller (adaptive or ideal,\n/// `f32` or `f64`), or `None` when the model is not compiled.\npub fn exported_controller(\n    model: &str,\n    adaptive: bool,\n    single: bool,\n    gains: &kernel_api::SampledGains,\n    theta0: &[f64],\n) -> Option<Result<Box<dyn kernel_api::SampledController>, String>> {{\n    match model {{\n{}        _ => None,\n    }}\n}}\n",
        arms.concat()
    ));
    modules
}

/// The compiled module of the actuated model at `path` (its module name and source), with
/// every controller file in `controllers_dir` written for it (`plant = NAME`).
/// One exported controller's in-tree texts: name, then `src/kernels.rs` and
/// `src/controller.rs` in f64 and in f32.
type ExportedController = (String, [(String, String); 2]);

fn actuated_module(
    path: &Path,
    rel: &str,
    controllers_dir: &Path,
) -> (String, String, Vec<ExportedController>) {
    let text = fs::read_to_string(path).unwrap_or_else(|e| fail(&format!("{rel}: {e}")));
    let mut model = codegen::ActuatedModel::from_str(&text, rel)
        .unwrap_or_else(|e| fail(&format!("{e}\n(`auv check --model {rel}` reports it)")));
    println!("cargo:rerun-if-changed={}", controllers_dir.display());
    let mut controllers = Vec::new();
    for file in toml_files(controllers_dir) {
        println!("cargo:rerun-if-changed={}", file.display());
        let crel = format!(
            "models/controllers/{}",
            file.file_name().expect("file").display()
        );
        let ctext = fs::read_to_string(&file).unwrap_or_else(|e| fail(&format!("{crel}: {e}")));
        let plant = ctext.parse::<toml::Table>().ok().and_then(|t| {
            t.get("controller")?
                .get("plant")?
                .as_str()
                .map(String::from)
        });
        if plant.as_deref() == Some(model.name.as_str()) {
            let c = codegen::ControllerModel::from_str(&ctext, &crel, &model)
                .unwrap_or_else(|e| fail(&e.to_string()));
            controllers.push(c);
        }
    }
    let module = format!("{}_actuated", model.name);
    let source = codegen::generate_actuated_source(&mut model, &controllers, rel)
        .unwrap_or_else(|e| fail(&format!("{rel}: cannot generate kernels: {e}")));
    let exported = controllers
        .iter()
        .map(|c| {
            let texts = [codegen::emit::Float::F64, codegen::emit::Float::F32].map(|float| {
                let kernels = codegen::export_actuated::controller_kernels_source_in(c, float)
                    .unwrap_or_else(|e| fail(&format!("{}: cannot export: {e}", c.file)));
                let runtime =
                    codegen::export_actuated::controller_runtime_source_in(&model, c, float);
                (kernels, runtime)
            });
            (c.name.clone(), texts)
        })
        .collect();
    (module, source, exported)
}

/// The `lib.rs` text of an actuated model's module, with its exported controllers'
/// in-tree copies (their files pushed onto `outputs`).
fn actuated_module_text(
    rel: &str,
    module: &str,
    exported: Vec<ExportedController>,
    outputs: &mut Vec<(String, String)>,
) -> String {
    let mut export = [String::new(), String::new()];
    for (name, texts) in exported {
        for ((float, (kernels, runtime)), text) in ["f64", "f32"].iter().zip(texts).zip(&mut export)
        {
            let (k, c) = (
                format!("{module}_export_{name}_{float}_kernels.rs"),
                format!("{module}_export_{name}_{float}_controller.rs"),
            );
            text.push_str(&format!(
                "#[doc = \"In-tree copy of the exported controller `{name}` in {float}: the `src/kernels.rs` and `src/controller.rs` that `auv export` writes.\"]\npub mod {name} {{ pub mod kernels {{ include!(concat!(env!(\"OUT_DIR\"), \"/{k}\")); }}\ninclude!(concat!(env!(\"OUT_DIR\"), \"/{c}\"));\n/// The exported `src/kernels.rs` text.\npub const KERNELS_SOURCE: &str = include_str!(concat!(env!(\"OUT_DIR\"), \"/{k}\"));\n/// The exported `src/controller.rs` text.\npub const CONTROLLER_SOURCE: &str = include_str!(concat!(env!(\"OUT_DIR\"), \"/{c}\")); }}\n"
            ));
            outputs.push((k, kernels));
            outputs.push((c, runtime));
        }
    }
    let [export, export_f32] = export;
    format!(
        "#[doc = \"Compiled kernels of the actuated model `{rel}` and its controller files.\"]\n#[allow(unused_variables, dead_code, non_snake_case, clippy::all, clippy::pedantic)]\npub mod {module} {{ include!(concat!(env!(\"OUT_DIR\"), \"/{module}.rs\"));\n/// The exported controllers (`auv export` of a controller file), compiled in-tree.\npub mod export {{\n{export}}}\n/// The same in f32.\npub mod export_f32 {{\n{export_f32}}} }}\n"
    )
}

/// Random expression kernels for the emitted-code property test.
fn random_kernels_source() -> String {
    let (arena, kernels, _) = codegen::testgen::random_kernels(0x5EED, 24);
    let mut items = String::new();
    for k in &kernels {
        let em = codegen::emit::emit_kernel(&arena, k).expect("random kernels emit");
        items.push_str(&em.tokens.to_string());
        items.push('\n');
    }
    let tokens: proc_macro2::TokenStream = items.parse().expect("tokens");
    let mut all = codegen::emit::sign_helper();
    all.extend(tokens);
    codegen::emit::format_file(
        "@generated by generated/build.rs: random kernels for property tests.",
        all,
    )
    .expect("format")
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let root = manifest.parent().expect("workspace root").to_path_buf();
    let models_dir = root.join("models");
    let traj_dir = models_dir.join("trajectories");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    println!("cargo:rerun-if-changed={}", models_dir.display());
    println!("cargo:rerun-if-changed={}", traj_dir.display());
    println!("cargo:rerun-if-env-changed=AUV_GENERATED_DIR");
    println!("cargo:rerun-if-env-changed=AUV_SKIP_INVALID_MODELS");
    let skip_invalid = std::env::var_os("AUV_SKIP_INVALID_MODELS").is_some_and(|v| v == "1");
    let copy_dir = std::env::var_os("AUV_GENERATED_DIR").map(PathBuf::from);

    let mut modules =
        String::from("// @generated by generated/build.rs: one module per model file.\n");
    let mut outputs: Vec<(String, String)> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut identifiable_names: Vec<String> = Vec::new();
    // model and trajectory files, embedded in the binary (`SOURCES`)
    let mut sources: Vec<String> = Vec::new();
    let mut actuated: Vec<String> = Vec::new();
    for path in toml_files(&models_dir) {
        println!("cargo:rerun-if-changed={}", path.display());
        let rel = path
            .strip_prefix(&root)
            .unwrap_or(&path)
            .display()
            .to_string();
        if fs::read_to_string(&path).is_ok_and(|t| codegen::ActuatedModel::is_actuated(&t)) {
            // an actuated model (docs/remus100.md): compiled into its own module and
            // `ACTUATED` (the paper's kernel table does not apply to it)
            let (module, source, exported) =
                actuated_module(&path, &rel, &models_dir.join("controllers"));
            modules.push_str(&actuated_module_text(&rel, &module, exported, &mut outputs));
            actuated.push(module.clone());
            outputs.push((format!("{module}.rs"), source));
            continue;
        }
        let generated = codegen::Model::from_file(&path)
            .map_err(|e| e.to_string())
            .and_then(|mut model| {
                // name the file as the repository does (not this machine's absolute path)
                model.file = rel.clone();
                let source = codegen::generate_model_source(&model, &rel)
                    .map_err(|e| format!("{rel}: cannot generate kernels: {e}"))?;
                let exports = exported_controllers(&model)
                    .map_err(|e| format!("{rel}: cannot export its controllers: {e}"))?;
                let identifiable = codegen::reparameterise::identifiable(&model)
                    .map_err(|e| format!("{rel}: {e}"))?
                    .map(|reduced| {
                        codegen::generate_model_source(&reduced, &rel).map_err(|e| {
                            format!("{rel}: cannot generate its identifiable parameterisation: {e}")
                        })
                    })
                    .transpose()?;
                Ok((source, exports, identifiable))
            });
        let (generated, exports, identifiable) = match generated {
            Ok(g) => g,
            Err(e) if skip_invalid && !rel.ends_with("remus.toml") => {
                println!("cargo:warning={e} (left out of the build: AUV_SKIP_INVALID_MODELS=1)");
                continue;
            }
            Err(e) => fail(&format!(
                "{e}\n(`auv check --model {rel}` reports every problem of the file; to build `auv` while it is broken, set AUV_SKIP_INVALID_MODELS=1)"
            )),
        };
        let m = &generated.module;
        names.push(m.clone());
        sources.push(rel.clone());
        let mut export_modules = String::new();
        for (variant, text) in exports {
            let file = format!("{m}_export_{variant}.rs");
            export_modules.push_str(&format!(
                "#[doc = \"In-tree copy of the exported controller ({variant}): the text `auv export` writes as `src/controller.rs`.\"]\npub mod {variant} {{ include!(concat!(env!(\"OUT_DIR\"), \"/{file}\"));\n/// The exported source text this module was compiled from.\npub const SOURCE: &str = include_str!(concat!(env!(\"OUT_DIR\"), \"/{file}\")); }}\n"
            ));
            outputs.push((file, text));
        }
        modules.push_str(&format!(
            "#[doc = \"Kernels generated from `{rel}`.\"]\n#[allow(unused_variables, dead_code, non_snake_case, clippy::all, clippy::pedantic)]\npub mod {m} {{ include!(concat!(env!(\"OUT_DIR\"), \"/{m}.rs\"));\ninclude!(concat!(env!(\"OUT_DIR\"), \"/{m}_glue.rs\"));\n/// Typed, validated API over this model's kernels.\n#[allow(non_snake_case)]\npub mod vehicle {{ include!(concat!(env!(\"CARGO_MANIFEST_DIR\"), \"/src/vehicle_api.rs\")); }}\n/// The exported sampled controllers, compiled in-tree.\npub mod export {{\n{export_modules}include!(concat!(env!(\"CARGO_MANIFEST_DIR\"), \"/src/export_glue.rs\")); }} }}\n"
        ));
        outputs.push((format!("{m}.rs"), generated.source));
        outputs.extend(generated.glue.map(|g| (format!("{m}_glue.rs"), g)));
        if let Some(reduced) = identifiable {
            let r = &reduced.module;
            modules.push_str(&format!(
                "#[doc = \"Kernels of the identifiable parameterisation of `{rel}` (proportional regressor columns merged).\"]\n#[allow(unused_variables, dead_code, non_snake_case, clippy::all, clippy::pedantic)]\npub mod {r} {{ include!(concat!(env!(\"OUT_DIR\"), \"/{r}.rs\"));\ninclude!(concat!(env!(\"OUT_DIR\"), \"/{r}_glue.rs\"));\n/// Typed, validated API over this model's kernels.\n#[allow(non_snake_case)]\npub mod vehicle {{ include!(concat!(env!(\"CARGO_MANIFEST_DIR\"), \"/src/vehicle_api.rs\")); }} }}\n"
            ));
            identifiable_names.push(r.clone());
            outputs.push((format!("{r}.rs"), reduced.source));
            outputs.extend(reduced.glue.map(|g| (format!("{r}_glue.rs"), g)));
        }
    }
    modules.push_str(&registries(&names, &identifiable_names));
    modules.push_str(&format!(
        "/// Every compiled actuated model, in file order.\npub static ACTUATED: &[&CompiledActuated] = &[{}];\n",
        actuated
            .iter()
            .map(|m| format!("&{m}::TABLE"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let mut trajectories = Vec::new();
    let mut rels = Vec::new();
    for path in toml_files(&traj_dir) {
        println!("cargo:rerun-if-changed={}", path.display());
        let rel = path
            .strip_prefix(&root)
            .unwrap_or(&path)
            .display()
            .to_string();
        let t = codegen::Trajectory::from_file(&path)
            .unwrap_or_else(|e| fail(&format!("trajectory file {rel} is invalid: {e}")));
        trajectories.push(t);
        sources.push(rel.clone());
        rels.push(rel);
    }
    modules.push_str(&embedded_sources(&sources));
    let generated = codegen::generate_trajectories_source(&mut trajectories, &rels)
        .unwrap_or_else(|e| fail(&format!("cannot generate trajectory kernels: {e}")));
    modules.push_str(
        "#[doc = \"Desired-trajectory kernels generated from `models/trajectories/`.\"]\n#[allow(unused_variables, dead_code, clippy::all, clippy::pedantic)]\npub mod trajectories { include!(concat!(env!(\"OUT_DIR\"), \"/trajectories.rs\")); }\n",
    );
    outputs.push(("trajectories.rs".into(), generated.source));
    modules.push_str(
        "#[doc(hidden)]\n#[allow(unused_variables, clippy::all, clippy::pedantic, dead_code, missing_docs)]\npub mod random_kernels { include!(concat!(env!(\"OUT_DIR\"), \"/random_kernels.rs\")); }\n",
    );
    let src = random_kernels_source();
    outputs.push(("random_kernels.rs".into(), src));
    outputs.push(("models.rs".into(), modules));
    for (name, text) in &outputs {
        write_if_changed(&out.join(name), text);
        if let Some(dir) = &copy_dir {
            fs::create_dir_all(dir).expect("AUV_GENERATED_DIR");
            write_if_changed(&dir.join(name), text);
        }
    }
}
