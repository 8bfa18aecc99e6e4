//! `auv reproduce`: the one command that reproduces and checks the paper.
use std::path::Path;
use std::process::ExitCode;

pub fn reproduce(_out: &Path, _scenarios: &[String], _model: &Path, _quiet: bool, _json: bool) -> anyhow::Result<ExitCode> {
    anyhow::bail!("reproduce is being built")
}
