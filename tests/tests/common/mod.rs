//! Inputs shared by several cross-crate test files.

use std::path::PathBuf;

/// The toy model with a roll damping `4·(|p| + 0.1 − 1/(1 + 10⁶(p − 0.537)²))`: negative only
/// for `|p − 0.537| < 7.5e-4`, which no vertex and few random samples hit, and not affine in
/// `|v|`. Written into a temporary folder: `(folder, file, text)`.
#[allow(dead_code)] // not every test file that shares this module uses it
pub fn toy_with_damping_dip() -> (tempfile::TempDir, PathBuf, String) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/toy.toml"))
        .unwrap();
    let dip = text.replace(
        "\"d11*(abs(p) + lin)\"",
        "\"d11*(abs(p) + 0.1 - 1/(1 + 1000000*(p - 0.537)^2))\"",
    );
    assert_ne!(
        dip, text,
        "the toy model's roll damping changed: update the dip"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dip.toml");
    std::fs::write(&path, &dip).unwrap();
    (dir, path, dip)
}

/// Scenario `s` through the in-tree copy of its model's exported controller (`single`:
/// the f32 one) at `period`, 10 RK4 sub-steps of the plant per period.
#[allow(dead_code)] // not every test file that shares this module runs exports
pub fn exported_run(s: &sim::Scenario, single: bool, period: f64) -> sim::sampled::SampledRun {
    let mut c = generated::exported_controller(
        s.model().name(),
        s.adaptive().is_some(),
        single,
        &sim::sampled::sampled_gains(s),
        &sim::sampled::sampled_theta0(s),
    )
    .expect("a compiled model")
    .expect("valid gains");
    let opts = sim::sampled::SampledOptions {
        period,
        substeps: 10,
        record_commands: false,
    };
    sim::sampled::run_sampled(s, c.as_mut(), opts).unwrap()
}
