//! Inputs shared by several cross-crate test files.

use std::path::PathBuf;

/// The toy model with a roll damping `4·(|p| + 0.1 − 1/(1 + 10⁶(p − 0.537)²))`: negative only
/// for `|p − 0.537| < 7.5e-4`, which no vertex and few random samples hit, and not affine in
/// `|v|`. Written into a temporary folder: `(folder, file, text)`.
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
