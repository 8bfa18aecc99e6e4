//! Export of a controller file (docs/export.md, "Controller files") as a C99 package in
//! `f64` or `f32`: the laws, initial states and waypoint switch printed from the same
//! expressions as the Rust export, the math the package's own (`sin`/`cos`, `sqrt`,
//! `atan`, `atan2`, `fabs`, `sign`; no libm, so it builds freestanding), and a
//! `controller_init`/`controller_step` pair that holds the references, the internal
//! states and, with guidance, the active leg, exactly as the Rust `Controller` does.
//!
//! In `f64` the C build is the Rust export operation for operation (the toolkit's test
//! compares them bit for bit on a recorded survey); in `f32` every literal is a `float`
//! and nothing promotes to `double` (it builds with `-Wdouble-promotion -Wconversion`).

use crate::ControllerModel;
use crate::emit::{Dialect, Float, Target, emit_kernel_body};
use crate::export::{
    C_BITS, C_FABS, ExportError, ExportFile, c_kernel, c_literal, c_package_files,
    check_exportable, fill,
};
use crate::export_actuated::{ControllerExport, NO_LIBM, names};
use crate::expr::{Func, Node};
use crate::generate_actuated::controller_kernels;

/// Which of the package's math functions the kernels call.
#[derive(Default)]
struct Uses {
    sin_cos: bool,
    fabs: bool,
    sign: bool,
    sqrt: bool,
    atan: bool,
    atan2: bool,
}

/// The kernels' C text and declarations, and the functions they call. Refuses `exp` and
/// `ln` (no libm), and in `f32` constants that overflow it.
fn c_kernels(
    c: &ControllerModel,
    prefix: &str,
    float: Float,
) -> Result<(String, Vec<String>, Uses), ExportError> {
    let target = Target {
        dialect: Dialect::C,
        float,
        core_only: false,
    };
    let (mut text, mut decls, mut uses) = (String::new(), Vec::new(), Uses::default());
    for k in controller_kernels(c) {
        check_exportable(&c.arena, &k, &c.file, float, NO_LIBM)?;
        for id in c.arena.reachable(&k.outputs) {
            match c.arena.node(id) {
                Node::Func(Func::Sin | Func::Cos, _) => uses.sin_cos = true,
                Node::Func(Func::Abs, _) => uses.fabs = true,
                Node::Func(Func::Sign, _) => uses.sign = true,
                Node::Func(Func::Sqrt, _) => uses.sqrt = true,
                Node::Func(Func::Atan, _) => uses.atan = true,
                Node::Atan2(..) => uses.atan2 = true,
                _ => {}
            }
        }
        let body = emit_kernel_body(&c.arena, &k, target)?;
        let (decl, kernel_text) = c_kernel(prefix, &k, &body);
        text.push_str(&kernel_text);
        decls.push(decl);
    }
    // atan2 calls atan; sqrt and atan call fabs
    uses.atan |= uses.atan2;
    uses.fabs |= uses.sqrt || uses.atan;
    Ok((text, decls, uses))
}

/// The math functions the kernels call, in dependency order.
fn c_math(uses: &Uses, float: Float, pairs: &[(&str, String)]) -> String {
    let mut s = String::new();
    if uses.fabs {
        s.push_str(&fill(C_FABS, pairs));
    }
    if uses.sin_cos {
        s.push_str(match float {
            Float::F64 => include_str!("../templates/c_sincos_f64.c.in"),
            Float::F32 => include_str!("../templates/c_sincos_f32.c.in"),
        });
    }
    if uses.sign {
        s.push_str(include_str!("../templates/c_sign.c.in"));
    }
    let core = match float {
        Float::F64 => include_str!("../templates/c_core_math_f64.c.in"),
        Float::F32 => include_str!("../templates/c_core_math_f32.c.in"),
    };
    let sections: Vec<&str> = core.split("/*@@*/\n").collect();
    for (used, section) in [uses.sqrt, uses.atan, uses.atan2].into_iter().zip(sections) {
        if used {
            s.push_str(section);
        }
    }
    s
}

/// The names as C string literals (one empty string for none: C99 has no empty arrays).
fn quoted(v: &[String]) -> String {
    match v.is_empty() {
        true => "\"\"".into(),
        false => names(v),
    }
}

fn literals(values: &[f64], float: Float) -> String {
    match values.is_empty() {
        true => c_literal(0.0, float),
        false => values
            .iter()
            .map(|&v| c_literal(v, float))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// The template keys of the package: sizes, names and the guided or plain pieces.
fn keys(e: &ControllerExport, float: Float, prefix: &str) -> Vec<(&'static str, String)> {
    let c = e.controller;
    let upper = prefix.to_uppercase();
    let (m, r, s) = (
        e.plant.input_names.len(),
        c.references.len(),
        c.states.len(),
    );
    let mut pairs: Vec<(&str, String)> = crate::export::float_pairs(float)
        .into_iter()
        .filter(|(k, _)| *k != "UINT")
        .collect();
    pairs.extend([
        ("FILE", c.file.clone()),
        ("NAME", c.name.clone()),
        ("SHA", c.source_sha256.clone()),
        ("PLANT", e.plant.name.clone()),
        ("PLANT_FILE", e.plant.file.clone()),
        ("PLANT_SHA", e.plant.source_sha256.clone()),
        ("SCENARIO", e.scenario.clone()),
        ("FLOATNAME", float.name().to_string()),
        ("CFLOAT", float.type_name(Dialect::C).to_string()),
        ("P", prefix.to_string()),
        ("PU", upper.clone()),
        (
            "UINT",
            format!("uint{}_t", if float == Float::F64 { 64 } else { 32 }),
        ),
        (
            "EXP_MASK",
            match float {
                Float::F64 => "0x7ff0000000000000u".to_string(),
                Float::F32 => "0x7f800000u".to_string(),
            },
        ),
        ("N_INPUTS", m.to_string()),
        ("N_REFERENCES", r.to_string()),
        ("N_STATES", s.to_string()),
        // C99 has no empty arrays
        ("DIM_REFERENCES", r.max(1).to_string()),
        ("DIM_STATES", s.max(1).to_string()),
        ("ZERO", c_literal(0.0, float)),
    ]);
    let zero = c_literal(0.0, float);
    pairs.extend(guidance_keys(e, prefix, &upper, &zero));
    pairs
}

/// The keys that differ between a controller with waypoint guidance and one without.
fn guidance_keys(
    e: &ControllerExport,
    p: &str,
    pu: &str,
    zero: &str,
) -> Vec<(&'static str, String)> {
    let Some(g) = &e.controller.guidance else {
        return [
            "GUIDED_DEFINES",
            "GUIDED_WHAT",
            "GUIDED_FIELDS",
            "GUIDED_DEFAULTS",
            "GUIDED_INIT_DOC",
            "GUIDED_INIT_ARGS",
            "GUIDED_INIT_ARGS_REAL",
            "GUIDED_STEP_DOC",
            "GUIDED_SET_LEG",
            "GUIDED_INIT_CHECK",
            "GUIDED_INIT_LEG",
            "GUIDED_INIT_STORE",
            "GUIDED_STEP_LOCALS",
            "GUIDED_STEP_SWITCH",
            "GUIDED_STEP_STORE",
            "GUIDED_HARNESS_ARGS",
        ]
        .into_iter()
        .map(|k| (k, String::new()))
        .chain([("LEG", "-1.0".to_string())])
        .collect();
    };
    let d = g.previous.len();
    let ints = |v: &[usize]| {
        v.iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    vec![
        ("GUIDED_DEFINES", format!("/* Coordinates of a waypoint ([x, y] or [x, y, z], NED, metres). */\n#define {pu}_WAYPOINT_DIM {d}\n")),
        ("GUIDED_WHAT", ", waypoints, active leg".into()),
        ("GUIDED_FIELDS", format!("\n    const {p}_real (*waypoints)[{pu}_WAYPOINT_DIM];\n    int n_waypoints;\n    int leg;")),
        ("GUIDED_DEFAULTS", format!("/* The waypoints of scenario `{}`. */\n#define {pu}_N_DEFAULT_WAYPOINTS {}\nextern const {p}_real {pu}_DEFAULT_WAYPOINTS[{pu}_N_DEFAULT_WAYPOINTS][{pu}_WAYPOINT_DIM];\n", e.scenario, e.waypoints.len())),
        ("GUIDED_INIT_DOC", ",\n * on the first leg of `n_waypoints` (at least two) waypoints (the leg's references are\n * overwritten; the waypoints must outlive the controller)".into()),
        ("GUIDED_INIT_ARGS", format!(",\n    const {p}_real (*waypoints)[{pu}_WAYPOINT_DIM], int n_waypoints")),
        ("GUIDED_INIT_ARGS_REAL", format!(",\n    const real (*waypoints)[{pu}_WAYPOINT_DIM], int n_waypoints")),
        ("GUIDED_STEP_DOC", "the next leg when the\n * switch is >= 0 at it (and a next leg exists), then ".into()),
        ("GUIDED_SET_LEG", format!("\nstatic const int PREVIOUS[{pu}_WAYPOINT_DIM] = {{{}}};\nstatic const int NEXT[{pu}_WAYPOINT_DIM] = {{{}}};\n\nstatic void set_leg(real refs[], const real (*waypoints)[{pu}_WAYPOINT_DIM], int leg) {{\n    int i;\n    for (i = 0; i < {pu}_WAYPOINT_DIM; ++i) {{\n        refs[PREVIOUS[i]] = waypoints[leg][i];\n        refs[NEXT[i]] = waypoints[leg + 1][i];\n    }}\n}}\n", ints(&g.previous), ints(&g.next))),
        ("GUIDED_INIT_CHECK", format!("    int k;\n    if (waypoints == 0 || n_waypoints < 2) {{\n        return {pu}_BAD_WAYPOINTS;\n    }}\n    for (k = 0; k < n_waypoints; ++k) {{\n        if (!all_finite(waypoints[k], {pu}_WAYPOINT_DIM)) {{\n            return {pu}_BAD_WAYPOINTS;\n        }}\n    }}\n")),
        ("GUIDED_INIT_LEG", "    set_leg(refs, waypoints, 0);\n".into()),
        ("GUIDED_INIT_STORE", "    c->waypoints = waypoints;\n    c->n_waypoints = n_waypoints;\n    c->leg = 0;\n".into()),
        ("GUIDED_STEP_LOCALS", "    real sw[1];\n    int leg = c->leg;\n".into()),
        ("GUIDED_STEP_SWITCH", format!("    if (leg + 2 < c->n_waypoints) {{\n        {p}_switch(plant, refs, c->own, sw);\n        if (sw[0] >= {zero}) {{\n            leg += 1;\n            set_leg(refs, c->waypoints, leg);\n        }}\n    }}\n")),
        ("GUIDED_STEP_STORE", "    c->leg = leg;\n".into()),
        ("GUIDED_HARNESS_ARGS", format!(", {pu}_DEFAULT_WAYPOINTS,\n            {pu}_N_DEFAULT_WAYPOINTS")),
        ("LEG", "(double)c.leg".into()),
    ]
}

/// The names, limits and defaults, defined at the end of the source.
fn c_tables(e: &ControllerExport, float: Float, p: &str, pu: &str) -> String {
    let c = e.controller;
    let limits = e
        .plant
        .input_limits
        .iter()
        .map(|l| format!("{{{}}}", literals(l, float)))
        .collect::<Vec<_>>()
        .join(", ");
    let mut s = format!(
        "\nconst char *const {pu}_INPUT_NAMES[{pu}_N_INPUTS] = {{{}}};\nconst char *const {pu}_REFERENCE_NAMES[{}] = {{{}}};\nconst char *const {pu}_STATE_NAMES[{}] = {{{}}};\nconst {p}_real {pu}_LIMITS[{pu}_N_INPUTS][2] = {{{limits}}};\nconst {p}_real {pu}_DEFAULT_REFERENCES[{}] = {{{}}};\n",
        quoted(&e.plant.input_names),
        c.references.len().max(1),
        quoted(&c.reference_names),
        c.states.len().max(1),
        quoted(&c.state_names),
        c.references.len().max(1),
        literals(&e.references, float),
    );
    if c.guidance.is_some() {
        let points = e
            .waypoints
            .iter()
            .map(|w| format!("{{{}}}", literals(w, float)))
            .collect::<Vec<_>>()
            .join(", ");
        s.push_str(&format!(
            "const {p}_real {pu}_DEFAULT_WAYPOINTS[{pu}_N_DEFAULT_WAYPOINTS][{pu}_WAYPOINT_DIM] = {{{points}}};\n"
        ));
    }
    s
}

/// Every file of the C package of `e` in `float`: `README.md`, `PREFIX_controller.c` and
/// `.h`, and `test/harness.c`.
pub fn export_controller_c(
    e: &ControllerExport,
    float: Float,
) -> Result<Vec<ExportFile>, ExportError> {
    let c = e.controller;
    let name: String = c
        .name
        .chars()
        .map(|ch| {
            if ch.is_ascii_alphanumeric() {
                ch.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    let prefix = format!("auv_{name}");
    let upper = prefix.to_uppercase();
    let (kernels, decls, uses) = c_kernels(c, &prefix, float)?;
    let mut pairs = keys(e, float, &prefix);
    pairs.push((
        "KERNEL_DECLS",
        decls.iter().map(|d| format!("{d};\n")).collect(),
    ));
    let header = fill(include_str!("../templates/c_actuated.h.in"), &pairs);
    let mut source = fill(
        &format!(
            "/* @generated by `auv export` from @FILE@ (controller `@NAME@`, sha256 @SHA@); do not edit. */\n#include <stdint.h>\n#include \"@P@_controller.h\"\n\n{C_BITS}"
        ),
        &pairs,
    );
    source.push_str(&c_math(&uses, float, &pairs));
    source.push_str(&kernels);
    source.push_str(&fill(include_str!("../templates/c_actuated.c.in"), &pairs));
    source.push_str(&c_tables(e, float, &prefix, &upper));
    let harness = fill(include_str!("../templates/c_actuated_harness.c.in"), &pairs);
    let readme = readme(e, float, &prefix);
    Ok(c_package_files(&prefix, readme, source, header, harness))
}

fn readme(e: &ControllerExport, float: Float, p: &str) -> String {
    let c = e.controller;
    let pu = p.to_uppercase();
    let init = match c.guidance {
        Some(_) => format!(
            "{p}_controller_init(&c, plant, {pu}_DEFAULT_REFERENCES,\n    {pu}_DEFAULT_WAYPOINTS, {pu}_N_DEFAULT_WAYPOINTS);"
        ),
        None => format!("{p}_controller_init(&c, plant, {pu}_DEFAULT_REFERENCES);"),
    };
    let precision = match float {
        Float::F64 => {
            "In `double` it is the Rust export operation for operation: the toolkit's test runs both on a\nrecorded run and compares the commands bit for bit."
        }
        Float::F32 => {
            "In `float` every literal is single precision and nothing promotes to `double` (it builds\nwith `-Wdouble-promotion -Wconversion -Werror` and, for a Cortex-M4F, freestanding with only\n`memcpy`/`memset` undefined); its commands differ from the `double` build's by rounding."
        }
    };
    format!(
        "# Controller `{name}` for `{plant}` ({cfloat}, C99)\n\nExported by `auv export` from `{file}` (sha256 `{sha}`); defaults from scenario\n`{scenario}`. No allocation, no libm, no global state.\n\n```c\n#include \"{p}_controller.h\"\n{p}_controller c;\n{init}\n/* every control period dt, with the measured [x, y, z, phi, theta, psi, u, v, w, p, q, r]: */\n{p}_controller_step(&c, dt, plant, command); /* [{inputs}], clamped to {pu}_LIMITS */\n```\n\nBuild: `gcc -std=c99 -O2 -Wall -Wextra -Werror -pedantic -c {p}_controller.c`;\n`test/harness.c` closes a loop through the build over stdin/stdout (see its comment).\n\n## Discretisation\n\nThe laws are the controller file's, evaluated at the measured state; the command is\nheld until the next call (zero-order hold). The internal states ({states}) advance by\nforward Euler over the period: `x_{{k+1}} = x_k + dt·rate(plant_k, x_k)`. With waypoint\nguidance the switch is evaluated first, at the measured state; when it is ≥ 0 and a next\nleg exists, the references move to the next leg. A NaN or infinite input, a bad period or\nbad waypoints return a status other than `{pu}_OK` and leave the controller as it was.\n\n{precision}\n\nThe math is the package's own: `sin`/`cos` (one reduction, Taylor polynomials), `sqrt`\n(Newton, within 1 ulp), `atan` and `atan2` (reduction to |t| ≤ tan(π/8) and the series).\n",
        name = c.name,
        plant = e.plant.name,
        cfloat = float.type_name(Dialect::C),
        file = c.file,
        sha = c.source_sha256,
        scenario = e.scenario,
        inputs = e.plant.input_names.join(", "),
        states = c.state_names.join(", "),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ActuatedModel;

    const PLANT: &str = include_str!("../../models/remus100.toml");
    const AUTOPILOT: &str = include_str!("../../models/controllers/remus100-autopilot.toml");

    fn package(controller_text: &str, float: Float) -> Result<Vec<ExportFile>, ExportError> {
        let plant = ActuatedModel::from_str(PLANT, "models/remus100.toml").unwrap();
        let c = ControllerModel::from_str(controller_text, "autopilot.toml", &plant).unwrap();
        let e = ControllerExport {
            plant: &plant,
            controller: &c,
            scenario: "test".into(),
            references: vec![10.0, 0.5, 1200.0],
            waypoints: Vec::new(),
        };
        export_controller_c(&e, float)
    }

    #[test]
    fn the_package_is_the_same_bytes_twice_and_calls_only_its_own_math() {
        for float in [Float::F64, Float::F32] {
            let a = package(AUTOPILOT, float).unwrap();
            assert_eq!(a, package(AUTOPILOT, float).unwrap());
            assert!(a[1].text.contains("static real auv_atan2(real y, real x)"));
            // the code without its comments
            let source: String = a[1]
                .text
                .split("/*")
                .map(|part| part.split_once("*/").map_or(part, |(_, code)| code))
                .collect::<String>()
                .replace("auv_sin_cos(", "auv_trig(");
            // no libm name is called: every call is of the package's own function
            for f in ["atan2(", "sqrt(", "atan(", "sin(", "cos(", "fabs("] {
                let own = format!("auv_{f}");
                assert_eq!(
                    source.matches(f).count(),
                    source.matches(&own).count(),
                    "{f}"
                );
            }
            assert!(!source.contains("@"), "an unfilled template key");
            assert!(a[2].text.contains(&format!(
                "typedef {} auv_remus100_autopilot_real;",
                float.type_name(Dialect::C)
            )));
        }
    }

    #[test]
    fn exp_and_ln_are_refused_with_the_kernel_named() {
        let law = "n = \"n_ref\"";
        assert!(AUTOPILOT.contains(law));
        let text = AUTOPILOT.replace(law, "n = \"n_ref*exp(-z)\"");
        let e = package(&text, Float::F32).unwrap_err().to_string();
        assert!(e.contains("exp") && e.contains("laws"), "{e}");
    }
}
