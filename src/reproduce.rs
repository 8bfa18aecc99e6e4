//! `auv reproduce`: runs [`verify::paper::reproduce`] with a progress bar per stage, then
//! prints the verdict table (at most 100 columns) or the JSON summary.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use verify::paper::{Claim, Plan, Progress};

/// One progress bar per stage (hidden when quiet).
struct Bars {
    quiet: bool,
    bar: Option<ProgressBar>,
}

impl Progress for Bars {
    fn stage(&mut self, label: &str, steps: usize) {
        let b = if self.quiet {
            ProgressBar::hidden()
        } else {
            let b = ProgressBar::new(steps as u64);
            b.set_style(
                ProgressStyle::with_template(
                    "{spinner} {msg:<44} [{bar:30}] {pos}/{len} {elapsed}",
                )
                .expect("style")
                .progress_chars("=> "),
            );
            b
        };
        b.set_message(label.to_string());
        self.bar = Some(b);
    }

    fn message(&mut self, text: &str) {
        if let Some(b) = &self.bar {
            b.set_message(text.to_string());
        }
    }

    fn step_done(&mut self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }

    fn stage_done(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
    }
}

/// Run the whole pipeline into `out`.
pub fn reproduce(
    out: &Path,
    scenarios: &[String],
    model: &str,
    quiet: bool,
    json: bool,
) -> Result<ExitCode> {
    if sim::actuated::ActuatedPlant::is_actuated_model(model) {
        return reproduce_actuated(out, scenarios, model, quiet, json);
    }
    let plan = Plan::new(model, scenarios)?;
    crate::note_if_interpreted(&plan.model);
    let mut bars = Bars {
        quiet: quiet || json,
        bar: None,
    };
    let summary = verify::paper::reproduce(&plan, out, &mut bars)?;
    if json {
        print!("{}", summary.to_json()?);
    } else if !quiet {
        println!();
        print!("{}", verdict_table(&summary.claims));
        println!(
            "\nreport: {} (and report.html) in {:.2} s",
            summary.report, summary.wall_time_seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `auv reproduce --model remus100` (an actuated model): its checks, built-in closed-loop
/// runs and certificates ([`verify::torpedo::reproduce`]), a line per step.
fn reproduce_actuated(
    out: &Path,
    scenarios: &[String],
    model: &str,
    quiet: bool,
    json: bool,
) -> Result<ExitCode> {
    let spinner = match quiet || json {
        true => ProgressBar::hidden(),
        false => ProgressBar::new_spinner(),
    };
    let mut progress = |step: &str| spinner.set_message(step.to_string());
    let summary = verify::torpedo::reproduce(model, scenarios, out, &mut progress)?;
    spinner.finish_and_clear();
    if json {
        println!("{}", crate::json_text(&summary)?);
    } else if !quiet {
        print!("{}", summary.check.to_text());
        for run in &summary.runs {
            println!("{}", run.terminal());
        }
        for c in &summary.certificates {
            let metric = match c.metric_states.is_empty() {
                true => "constant metric".to_string(),
                false => format!("metric affine in {}", c.metric_states.join(", ")),
            };
            let rate = c
                .proved_rate
                .map_or(String::new(), |r| format!(", {r:.4e} /s"));
            println!("certificate {} ({metric}): {}{rate}", c.scenario, c.status);
        }
        println!(
            "\nreport: {} in {:.2} s",
            out.join("report.md").display(),
            summary.wall_seconds
        );
    }
    Ok(match summary.check.all_passed() {
        true => ExitCode::SUCCESS,
        false => ExitCode::FAILURE,
    })
}

/// Width of the terminal summary: every line fits in it.
const TERMINAL_COLUMNS: usize = 100;

/// The terminal table, at most [`TERMINAL_COLUMNS`] wide: the verdict's head ("reproduced",
/// "not reproduced", … — the text before its first `:` or ` (`) in a column as wide as the
/// widest head, the claim beside it, and the rest of the verdict under the claim; long
/// text wraps at word boundaries and nothing is cut.
fn verdict_table(claims: &[Claim]) -> String {
    let split = |v: &str| -> (String, String) {
        let cut = [v.find(": "), v.find(" (")].into_iter().flatten().min();
        match cut {
            Some(k) => (
                v[..k].to_string(),
                v[k..].trim_start_matches(':').trim().to_string(),
            ),
            None => (v.to_string(), String::new()),
        }
    };
    let parts: Vec<(String, String)> = claims.iter().map(|c| split(&c.verdict)).collect();
    let width = parts
        .iter()
        .map(|(h, _)| h.chars().count())
        .max()
        .unwrap_or(0)
        .min(TERMINAL_COLUMNS / 3);
    let text_width = TERMINAL_COLUMNS - width - 2;
    let mut out = String::new();
    for (c, (head, detail)) in claims.iter().zip(&parts) {
        let mut lines = wrap(&c.claim, text_width);
        if !detail.is_empty() {
            let detail = if detail.starts_with('(') {
                detail.clone()
            } else {
                format!("({detail})")
            };
            lines.extend(wrap(&detail, text_width));
        }
        let heads = wrap(head, width);
        for k in 0..lines.len().max(heads.len()) {
            let h = heads.get(k).map_or("", String::as_str);
            let l = lines.get(k).map_or("", String::as_str);
            let pad = width - h.chars().count();
            out.push_str(format!("{h}{}  {l}", " ".repeat(pad)).trim_end());
            out.push('\n');
        }
    }
    out
}

/// `text` in lines of at most `width` characters, broken at spaces (a word longer than
/// `width` stays whole on its own line).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let n = line.chars().count();
        if n > 0 && n + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_table_never_cuts_a_verdict_and_fits_the_terminal() {
        let claim = |claim: &str, verdict: &str| Claim {
            claim: claim.into(),
            source: String::new(),
            measured: String::new(),
            verdict: verdict.into(),
            explanation: String::new(),
        };
        let long = "reproduced (the paper's bound holds and is conservative)";
        let wordy = "the paper's identification claim, that every parameter converges to its true value under the adaptive law, on the model as given";
        let t = verdict_table(&[
            claim("c1", "reproduced"),
            claim("c2", long),
            claim(wordy, "not reproduced: semi-contraction only"),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert!(
            lines.iter().all(|l| l.chars().count() <= TERMINAL_COLUMNS),
            "{t}"
        );
        // every word of every verdict and claim is there
        let words: Vec<&str> = t.split_whitespace().collect();
        for w in long.split_whitespace().chain(wordy.split_whitespace()) {
            let w = w.trim_matches(|c| c == '(' || c == ')');
            assert!(words.iter().any(|x| x.contains(w)), "{w} missing from\n{t}");
        }
        // the claims start in one column
        let col = |l: &str, c: &str| l.find(c).map(|k| l[..k].chars().count());
        assert_eq!(col(lines[0], "c1"), col(lines[1], "c2"));
        assert_eq!(col(lines[0], "c1"), col(lines[3], "the paper's"));
        assert!(
            lines[2].trim_start().starts_with("(the paper's bound"),
            "{t}"
        );
        assert!(t.contains("(semi-contraction only)"), "{t}");
    }
}
