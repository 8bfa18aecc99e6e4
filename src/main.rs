//! `auv`: the command-line entry point. Thin: parses arguments, calls the libraries,
//! prints and writes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

mod export;
mod identify_cmd;
mod reproduce;
mod sweep_cmd;

#[derive(Parser)]
#[command(
    name = "auv",
    version,
    about = "Contraction-certified adaptive control of underwater vehicles"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct SweepArgs {
    #[command(subcommand)]
    action: Option<SweepAction>,
    /// The plan file (TOML; see docs/sweep.md).
    #[arg(required = true)]
    plan: Option<PathBuf>,
    /// Sweep folder: plan.toml, base.toml, one Parquet part and manifest per shard.
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Run only shard I of N (samples k with k mod N = I); default: from the scheduler's
    /// environment (SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX, AWS_BATCH_JOB_ARRAY_INDEX),
    /// else the whole sweep.
    #[arg(long)]
    shard: Option<String>,
    /// Threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// No progress bar and no summary line.
    #[arg(long)]
    quiet: bool,
    /// Check the merged samples against the robust tube of this certificate.json
    /// (`auv certify --plan`); a sample in its box above its bound exits 2.
    #[arg(long, value_name = "CERTIFICATE.json")]
    tube: Option<PathBuf>,
}

#[derive(Subcommand)]
enum SweepAction {
    /// Check that every shard's part is present and from one plan, merge them into
    /// sweep.parquet and write sweep.md and sweep.html.
    Merge {
        /// The sweep folder.
        dir: PathBuf,
        /// Print nothing.
        #[arg(long)]
        quiet: bool,
        /// Check the samples against the robust tube of this certificate.json
        /// (`auv certify --plan`); a sample in its box above its bound exits 2.
        #[arg(long, value_name = "CERTIFICATE.json")]
        tube: Option<PathBuf>,
    },
    /// Run one sample of a sweep in full (`simulate` output, its scenario.toml and its
    /// metrics, checked against the sweep's row).
    Replay {
        /// The sweep folder.
        dir: PathBuf,
        /// Sample index.
        #[arg(long)]
        sample: usize,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Print nothing.
        #[arg(long)]
        quiet: bool,
    },
}

#[derive(Subcommand)]
enum Command {
    /// Write the generated kernels of every model file (and trajectories) into DIR for reading.
    Codegen {
        /// Output folder.
        #[arg(long, default_value = "out/codegen")]
        out: PathBuf,
        /// Folder of model files (and `trajectories/`) [default: the files the compiled
        /// models were built from, embedded in this binary].
        #[arg(long)]
        models: Option<PathBuf>,
        /// Only this model: a compiled model's name or a model file.
        #[arg(long)]
        model: Option<String>,
    },
    /// Parse a model file and check every property the proofs rely on (no compilation).
    Check {
        /// A model file, or a compiled model's name.
        #[arg(long, default_value = "remus")]
        model: String,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Simulate a built-in scenario (paper-ideal, paper-adaptive, bluerov2-ideal,
    /// bluerov2-adaptive; the REMUS 100 torpedo under its autopilot file:
    /// remus100-depth-step, remus100-depth-speed-range, remus100-heading-step,
    /// remus100-heading-step-ismc, remus100-lawnmower) or a scenario file.
    Simulate {
        /// Built-in name or file.
        scenario: String,
        /// Run the scenario on another model: a compiled model's name (remus, bluerov2,
        /// toy) or a model file (interpreted unless it is a compiled model's file).
        #[arg(long)]
        model: Option<String>,
        /// Output folder.
        #[arg(long, default_value = "out/simulate")]
        out: PathBuf,
    },
    /// Certify the contraction rates λ1 and λ2 with Clarabel SDP/LMI programs. Exits 0 only
    /// when every certificate proves its run as configured (a positive rate on the region
    /// without assumptions, nothing the proofs do not model, the run covered), 1 otherwise,
    /// and 2 when a simulation contradicts a bound called proved.
    Certify {
        /// Scenarios to certify (default: both paper scenarios).
        #[arg(long)]
        scenario: Vec<String>,
        /// Output folder.
        #[arg(long, default_value = "out/certify")]
        out: PathBuf,
        /// Print the certificates (`certificate.json` contents, one array) instead of one line each.
        #[arg(long)]
        json: bool,
        /// Run the scenarios on this model (a compiled model's name; default: each
        /// scenario's own).
        #[arg(long)]
        model: Option<String>,
        /// Also prove a robust tube (ideal controller): a bound on the tracking error for
        /// every plant whose parameters lie within ± this many percent of the controller's
        /// design values (`robust_tube` in certificate.json).
        #[arg(long, value_name = "PERCENT")]
        mismatch: Option<f64>,
        /// The parameters the mismatch box varies (comma-separated; default: every
        /// identified parameter).
        #[arg(long, value_delimiter = ',', requires = "mismatch")]
        mismatch_parameters: Vec<String>,
        /// Also prove the sampled-data tube (ideal controller): the controller computed
        /// at this period [s] and held (zero-order hold, as `auv export` runs it), for the
        /// scenario's plant (or every plant of `--mismatch`'s box), and search the largest
        /// period that is proved (`sampled_data` in certificate.json).
        #[arg(long, value_name = "SECONDS")]
        period: Option<f64>,
        /// Certify a sweep plan's base scenario and prove the robust tube for the box its
        /// uniform plant and current variations span (what else it varies is named as not
        /// covered).
        #[arg(long, value_name = "PLAN.toml", conflicts_with_all = ["mismatch", "scenario", "model"])]
        plan: Option<PathBuf>,
    },
    /// Derive a controller file's gains from a control contraction metric on the scenario's
    /// `[certificate]` box (its `[design]` table names the law's input and gains), and
    /// write the file with the gains in; `auv certify` then proves the designed loop.
    Design {
        /// A closed-loop scenario of an actuated vehicle (built-in name or file).
        #[arg(long)]
        scenario: String,
        /// The controller file to write (default: print it).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the design (gains, rate, metric) as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export a model's sampled controller for the vehicle (no_std Rust crate or C99
    /// source, f64 or f32), then close the loop through the exported code and compare
    /// it with the continuous-time controller (closed-loop.md in the package).
    Export {
        /// A compiled model's name or a model file.
        #[arg(long, default_value = "remus")]
        model: String,
        /// Which controller.
        #[arg(long, value_enum, default_value = "adaptive")]
        controller: ControllerArg,
        /// Language of the package.
        #[arg(long, value_enum, default_value = "rust")]
        lang: LangArg,
        /// Float type.
        #[arg(long, value_enum, default_value = "f64")]
        float: FloatArg,
        /// Package folder (replaced only once the new package is complete).
        #[arg(long)]
        out: PathBuf,
        /// Scenario for the default gains and the check (default: paper-CONTROLLER for
        /// remus, MODEL-CONTROLLER otherwise).
        #[arg(long)]
        scenario: Option<String>,
        /// Control period of the check [s].
        #[arg(long, default_value_t = 0.01)]
        period: f64,
        /// Periods [s] tried for the largest one at which the run still tracks.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "0.01,0.02,0.05,0.1,0.2,0.5"
        )]
        periods: Vec<f64>,
        /// RMS position error [m] on the scenario's window below which a run tracks.
        #[arg(long, default_value_t = 0.1)]
        track_bound: f64,
        /// Write the package only (no closed-loop check).
        #[arg(long)]
        no_check: bool,
    },
    /// Design a reference excitation that makes every identifiable direction of the
    /// adaptive law's memory Z excited (E-optimal, Clarabel SDP), simulate it and write
    /// a runnable scenario with a report.
    Excite {
        /// The adaptive scenario to design for (built-in name or file).
        #[arg(long, default_value = "paper-adaptive")]
        scenario: String,
        /// Output folder: scenario.toml, excite.md, excite.json.
        #[arg(long, default_value = "out/excite")]
        out: PathBuf,
        /// Candidate angular frequencies [rad/s] (default: per axis, {0.5, 1, 2, 4} over
        /// the vehicle's time constant M_ii/D_ii).
        #[arg(long, value_delimiter = ',')]
        frequencies: Vec<f64>,
        /// Candidate amplitude per axis of η_d (x, y, z in m; φ, θ, ψ in rad) (default:
        /// per candidate, the largest within half the region's velocity bound and 30 % of
        /// the axis's thrust).
        #[arg(long, value_delimiter = ',')]
        amplitudes: Vec<f64>,
        /// Keep the scenario's adaptation gains (default: design K_θ for convergence by
        /// the scenario's settle time when they do not reach it).
        #[arg(long)]
        keep_gains: bool,
        /// Keep the scenario's duration and settle time when even the designed gains
        /// cannot reach it (default: lengthen the run to what the slowest direction needs).
        #[arg(long)]
        keep_horizon: bool,
    },
    /// Identify a model's parameters from a logged experiment (CSV or Parquet with the
    /// columns of `auv simulate`'s timeseries.csv): filtered regressor, Huber batch least
    /// squares, standard errors and 95 % intervals; writes identify.json, identify.md,
    /// figures and the identified model file (docs/identify.md).
    Identify {
        /// The log.
        log: PathBuf,
        /// The model: a compiled model's name or a model file.
        #[arg(long)]
        model: String,
        /// Output folder.
        #[arg(long, default_value = "out/identify")]
        out: PathBuf,
        /// Replay the identified and the nominal model open-loop on this second log.
        #[arg(long, value_name = "LOG2")]
        validate: Option<PathBuf>,
        /// Length [s] of the validation's open-loop replay windows, each started from the
        /// logged state.
        #[arg(long, default_value_t = 2.0)]
        horizon: f64,
        /// Filter gain λ_f [1/s] of f(s) = λ_f/(s + λ_f).
        #[arg(long, default_value_t = 1.0)]
        lambda_f: f64,
        /// How the logged force is taken between samples.
        #[arg(long, value_enum, default_value = "smooth")]
        force_hold: HoldArg,
        /// Identify the model file's full parameterisation (default: the identifiable one).
        #[arg(long)]
        full: bool,
        /// Print identify.json instead of the summary.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo robustness sweep: run a plan's samples on every core (or one shard of
    /// an array job: --shard I/N, or Slurm / Kubernetes / AWS Batch variables), then
    /// `sweep merge DIR` for the table and report, `sweep replay` for one sample in full.
    Sweep(SweepArgs),
    /// Reproduce and check the paper: model checks, both scenarios, certificates, report.
    Reproduce {
        /// Output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Scenario files to run instead of the paper's.
        #[arg(long)]
        scenario: Vec<String>,
        /// The model: a compiled model's name or a model file (its built-in scenarios
        /// `NAME-ideal` and `NAME-adaptive` run unless --scenario is given).
        #[arg(long, default_value = "remus")]
        model: String,
        /// No progress bars or tables.
        #[arg(long)]
        quiet: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ControllerArg {
    Ideal,
    Adaptive,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum HoldArg {
    /// Interpolated like the states (quadratic through neighbouring samples).
    Smooth,
    /// Held from each sample to the next (a sampled controller).
    Zoh,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum LangArg {
    Rust,
    C,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum FloatArg {
    F64,
    F32,
}

fn main() -> ExitCode {
    // a closed pipe (`auv codegen | head`) ends the program quietly instead of panicking
    std::panic::set_hook(Box::new(|info| {
        let msg = info.to_string();
        if msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        eprintln!("{msg}");
    }));
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            // a simulation that contradicts a proved bound is a bug, not a failed proof
            let inconsistent = e.chain().any(|c| {
                c.downcast_ref::<verify::VerifyError>()
                    .is_some_and(verify::VerifyError::is_inconsistent)
            });
            if inconsistent {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Codegen { out, models, model } => {
            codegen_cmd(&out, models.as_deref(), model.as_deref())
        }
        Command::Check { model, json } => check_cmd(&model, json),
        Command::Simulate {
            scenario,
            out,
            model,
        } => simulate_cmd(&scenario, model.as_deref(), &out),
        Command::Certify {
            scenario,
            out,
            json,
            model,
            mismatch,
            mismatch_parameters,
            period,
            plan,
        } => match plan {
            Some(plan) => certify_plan_cmd(&plan, &out, json),
            None => certify_cmd(
                scenario,
                model.as_deref(),
                &out,
                json,
                verify::certify::Tubes {
                    mismatch: mismatch.map(|m| (m, mismatch_parameters)),
                    period,
                },
            ),
        },
        Command::Design {
            scenario,
            out,
            json,
        } => design_cmd(&scenario, out.as_deref(), json),
        Command::Reproduce {
            out,
            scenario,
            model,
            quiet,
            json,
        } => reproduce::reproduce(&out, &scenario, &model, quiet, json),
        Command::Sweep(a) => match a.action {
            Some(SweepAction::Merge { dir, quiet, tube }) => {
                sweep_cmd::merge(&dir, quiet, tube.as_deref())
            }
            Some(SweepAction::Replay {
                dir,
                sample,
                out,
                quiet,
            }) => sweep_cmd::replay(&dir, sample, &out, quiet),
            None => sweep_cmd::run(&sweep_cmd::RunRequest {
                plan: a.plan.as_deref().context("a plan file is required")?,
                out: &a.out,
                shard: a.shard.as_deref(),
                threads: a.threads,
                quiet: a.quiet,
                tube: a.tube.as_deref(),
            }),
        },
        Command::Identify {
            log,
            model,
            out,
            validate,
            horizon,
            lambda_f,
            force_hold,
            full,
            json,
        } => identify_cmd::identify(&identify_cmd::IdentifyRequest {
            log: &log,
            model: &model,
            out: &out,
            validate: validate.as_deref(),
            horizon,
            options: identify::Options {
                lambda_f,
                force_hold: match force_hold {
                    HoldArg::Smooth => identify::ForceHold::Smooth,
                    HoldArg::Zoh => identify::ForceHold::Zoh,
                },
                full_parameterisation: full,
                ..identify::Options::default()
            },
            json,
        }),
        Command::Excite {
            scenario,
            out,
            frequencies,
            amplitudes,
            keep_gains,
            keep_horizon,
        } => excite_cmd(
            &scenario,
            &out,
            frequencies,
            &amplitudes,
            [keep_gains, keep_horizon],
        ),
        Command::Export {
            model,
            controller,
            lang,
            float,
            out,
            scenario,
            period,
            periods,
            track_bound,
            no_check,
        } => export::export(&export::ExportRequest {
            model,
            kind: match controller {
                ControllerArg::Ideal => codegen::export::ControllerKind::Ideal,
                ControllerArg::Adaptive => codegen::export::ControllerKind::Adaptive,
            },
            dialect: match lang {
                LangArg::Rust => codegen::emit::Dialect::Rust,
                LangArg::C => codegen::emit::Dialect::C,
            },
            float: match float {
                FloatArg::F64 => codegen::emit::Float::F64,
                FloatArg::F32 => codegen::emit::Float::F32,
            },
            out,
            scenario,
            period,
            periods,
            track_bound,
            no_check,
        }),
    }
}

/// `auv check`: exit 0 when every property holds.
fn check_cmd(model: &str, json: bool) -> Result<ExitCode> {
    if sim::actuated::ActuatedPlant::is_actuated_model(model) {
        return check_actuated_cmd(model, json);
    }
    let (text, file) = model_source(model)?;
    let report = verify::check::check_model_text(&text, &file)?;
    print_check(&report, report.to_text(), report.all_passed(), json)
}

/// Print a check report (JSON or text); exit 0 when every property holds.
fn print_check<T: serde::Serialize>(
    report: &T,
    text: String,
    passed: bool,
    json: bool,
) -> Result<ExitCode> {
    if json {
        println!("{}", json_text(report)?);
    } else {
        print!("{text}");
    }
    Ok(if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `auv check` of an actuated model: what holds for a torpedo (docs/remus100.md,
/// "Checks"), the input Jacobian's rank followed along the model's first built-in
/// closed-loop scenario when it has one.
fn check_actuated_cmd(model: &str, json: bool) -> Result<ExitCode> {
    let plant = sim::actuated::ActuatedPlant::load(model)?;
    let scenarios = verify::torpedo::load_scenarios(model, &[]).ok();
    let run = match scenarios.as_ref().and_then(|s| s.first()) {
        Some(s) => Some((
            s.spec.name.clone(),
            sim::actuated::closed_loop::simulate(s)?.rows,
        )),
        None => None,
    };
    let report = verify::torpedo::check_actuated(
        &plant,
        run.as_ref().map(|(n, r)| (n.as_str(), r.as_slice())),
    );
    print_check(&report, report.to_text(), report.all_passed(), json)
}

/// `auv simulate`: one scenario into `out`, with a summary on the terminal.
fn simulate_cmd(scenario: &str, model: Option<&str>, out: &Path) -> Result<ExitCode> {
    if sim::actuated::ActuatedScenario::is_actuated(scenario) {
        return simulate_actuated_cmd(scenario, model, out);
    }
    let s = sim::Scenario::load_with_model(scenario, model)?;
    note_if_interpreted(s.model());
    // rows are streamed to timeseries.csv; nothing in `out` changes unless the run succeeds
    let summary = sim::simulate_into(&s, out)
        .with_context(|| format!("simulating `{}` (nothing was written)", s.name()))?;
    print!("{}", summary.terminal());
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// `auv simulate` of an actuated vehicle under a controller file: the whole run in memory,
/// then `timeseries.csv` and `summary.json` (nothing is written if the run fails).
fn simulate_actuated_cmd(scenario: &str, model: Option<&str>, out: &Path) -> Result<ExitCode> {
    if model.is_some() {
        anyhow::bail!(
            "--model: `{scenario}` is a closed loop of an actuated vehicle; its file names the model and the controller"
        );
    }
    let s = sim::actuated::ActuatedScenario::load(scenario)?;
    let run = sim::actuated::closed_loop::simulate(&s)
        .with_context(|| format!("simulating `{}` (nothing was written)", s.spec.name))?;
    run.write(out)?;
    println!("{}", run.terminal());
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// `auv design`: the controller file with gains derived from a contraction metric
/// ([`verify::ccm::design`]), written atomically (or printed), and a line with the gains.
fn design_cmd(scenario: &str, out: Option<&Path>, json: bool) -> Result<ExitCode> {
    let s = sim::actuated::ActuatedScenario::load(scenario)?;
    let d = verify::ccm::design(&s)?;
    match out {
        Some(path) => sim::output::write_atomic(path, d.controller_text.as_bytes())?,
        None if !json => print!("{}", d.controller_text),
        None => {}
    }
    if json {
        print!("{}", json_text(&d)?);
        return Ok(ExitCode::SUCCESS);
    }
    let gains = d
        .gains
        .iter()
        .map(|(k, v)| format!("{k} = {v:.4}"))
        .collect::<Vec<_>>()
        .join(", ");
    let line = format!(
        "{}: {} from a contraction metric on the box, rate {:.4e} /s on {} samples (sampled; `auv certify --scenario {}` proves the designed loop): {gains}",
        d.scenario, d.input, d.sampled_rate, d.samples, scenario
    );
    match out {
        Some(path) => println!("{line}\nwrote {}", path.display()),
        None => eprintln!("{line}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `auv certify` of an actuated vehicle's closed loop on its scenario's `[certificate]` box:
/// `certificate.json` and `certificate.md`; exit 0 only when the rate is proved.
fn certify_actuated_cmd(
    scenario: &str,
    model: Option<&str>,
    out: &Path,
    json: bool,
) -> Result<ExitCode> {
    if model.is_some() {
        anyhow::bail!("--model: `{scenario}` names its actuated model and controller");
    }
    let s = sim::actuated::ActuatedScenario::load(scenario)?;
    let c = verify::actuated::certify(&s)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let text = json_text(&c)?;
    sim::output::write_atomic(&out.join("certificate.json"), text.as_bytes())?;
    sim::output::write_atomic(&out.join("certificate.md"), c.markdown().as_bytes())?;
    if json {
        print!("{text}");
    } else {
        let rate = match (c.proved_rate, c.sampled_rate) {
            (Some(r), _) => format!("rate {r:.4e} /s proved on the box"),
            (None, Some(r)) => format!("rate {r:.4e} /s on the samples only (sampled)"),
            (None, None) => "no rate".into(),
        };
        let why = if c.reason.is_empty() {
            String::new()
        } else {
            format!(": {}", c.reason)
        };
        println!("{}: {}{why}; {rate}", c.scenario, c.status);
        println!("wrote {}", out.display());
    }
    Ok(if c.status == "proved" {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `auv certify`: exit 0 only when every certificate proves its run as configured (by
/// itself, or by the robust tube asked for), and every tube asked for is proved.
fn certify_cmd(
    scenario: Vec<String>,
    model: Option<&str>,
    out: &Path,
    json: bool,
    tubes: verify::certify::Tubes,
) -> Result<ExitCode> {
    if scenario.len() == 1 && sim::actuated::ActuatedScenario::is_actuated(&scenario[0]) {
        return certify_actuated_cmd(&scenario[0], model, out, json);
    }
    let names = if scenario.is_empty() {
        vec!["paper-ideal".to_string(), "paper-adaptive".to_string()]
    } else {
        scenario
    };
    let mut all = Vec::new();
    for name in &names {
        let s = sim::Scenario::load_with_model(name, model)?;
        note_if_interpreted(s.model());
        let run = sim::simulate(&s).with_context(|| format!("simulating `{}`", s.name()))?;
        let cert = verify::certify::certify_with_tubes(&s, &run, &tubes)?;
        cert.write(&out.join(s.name()))?;
        if !json {
            println!("{}", cert.one_line());
        }
        all.push(cert);
    }
    if json {
        println!("{}", json_text(&all)?);
    }
    let unproved: Vec<String> = all.iter().filter_map(|c| c.unproved()).collect();
    if !unproved.is_empty() {
        bail!(
            "not proved for the run as configured — {} (the certificates were written to {})",
            unproved.join(" | "),
            out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `auv certify --plan`: the plan's base scenario, with the robust tube of its box.
fn certify_plan_cmd(plan: &Path, out: &Path, json: bool) -> Result<ExitCode> {
    let plan = sweep::Plan::load(plan)?;
    note_if_interpreted(plan.base().model());
    let cert = verify::certify::certify_plan(&plan)?;
    let dir = out.join(&plan.name);
    cert.write(&dir)?;
    if json {
        println!("{}", json_text(&cert)?);
    } else {
        println!("{}", cert.one_line());
        println!("certificate written to {}", dir.display());
    }
    let tube = cert.robust_tube.as_ref().expect("certify_plan sets it");
    if tube.status != "proved" {
        bail!(
            "plan `{}`: robust tube {} (the certificate was written to {})",
            plan.name,
            tube.status,
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Pretty JSON of `value` (non-finite numbers refused by name).
fn json_text<T: serde::Serialize + ?Sized>(value: &T) -> Result<String> {
    sim::finite_json::to_string_pretty(value).map_err(anyhow::Error::msg)
}

fn excite_cmd(
    scenario: &str,
    out: &Path,
    frequencies: Vec<f64>,
    amplitudes: &[f64],
    [keep_gains, keep_horizon]: [bool; 2],
) -> Result<ExitCode> {
    let s = sim::Scenario::load(scenario)?;
    note_if_interpreted(s.model());
    let amplitudes = if amplitudes.is_empty() {
        None
    } else {
        let Ok(a) = <[f64; 6]>::try_from(amplitudes) else {
            bail!(
                "--amplitudes: expected 6 numbers (x, y, z, φ, θ, ψ), got {}",
                amplitudes.len()
            );
        };
        Some(a)
    };
    if frequencies
        .iter()
        .chain(amplitudes.iter().flatten())
        .any(|x| !(x.is_finite() && *x > 0.0))
    {
        bail!("--frequencies and --amplitudes must be positive finite numbers");
    }
    let opts = verify::excite::ExciteOptions {
        frequencies: (!frequencies.is_empty()).then_some(frequencies),
        amplitudes,
        design_gains: !keep_gains,
        design_horizon: !keep_horizon,
        ..Default::default()
    };
    let report = verify::excite::design(&s, &opts).with_context(|| {
        format!(
            "designing an excitation for `{}` (nothing was written)",
            s.name()
        )
    })?;
    let json = json_text(&report)?;
    sim::output::write_atomic(&out.join("scenario.toml"), report.scenario_toml.as_bytes())?;
    sim::output::write_atomic(&out.join("excite.md"), report.markdown().as_bytes())?;
    sim::output::write_atomic(&out.join("excite.json"), json.as_bytes())?;
    print!("{}", report.terminal(s.name()));
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// Say once per run that a model is interpreted, and how to compile it.
pub fn note_if_interpreted(model: &sim::model::Model) {
    static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if !model.compiled() && !SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
        eprintln!(
            "note: model `{}` is interpreted (16–30× slower per kernel call than compiled); to compile it, put its file in models/ and rebuild",
            model.name()
        );
    }
}

/// A model argument's text and the name of its file: a file as given, or a compiled
/// model's embedded source by its name (from any working folder).
fn model_source(model: &str) -> Result<(String, String)> {
    let path = Path::new(model);
    if !path.is_file() {
        if let Some(m) = sim::model::Model::compiled_by_name(model) {
            return Ok((m.source_text().to_string(), m.layout().file.clone()));
        }
        if !model.ends_with(".toml") && !model.contains('/') {
            let compiled: Vec<&str> = generated::MODELS.iter().map(|t| t.model_name()).collect();
            bail!(
                "`{model}` is neither a compiled model ({}) nor a model file",
                compiled.join(", ")
            );
        }
    }
    // reading it reports a missing file with its name
    Ok((codegen::model::read_source(path)?, model.to_string()))
}

/// Source files as `(text, file name)`.
type Sources = Vec<(String, String)>;

/// The model and trajectory files `auv codegen` generates from: one model, a folder's
/// files, or the compiled models' embedded files.
fn codegen_sources(models: Option<&Path>, model: Option<&str>) -> Result<(Sources, Sources)> {
    if let Some(m) = model {
        return Ok((vec![model_source(m)?], Vec::new()));
    }
    let Some(dir) = models else {
        let (trajs, models): (Vec<_>, Vec<_>) = generated::SOURCES
            .iter()
            .map(|(f, t)| (t.to_string(), f.to_string()))
            .partition(|(_, f)| f.starts_with("models/trajectories/"));
        return Ok((models, trajs));
    };
    let read = |files: Vec<PathBuf>| -> Result<Sources> {
        files
            .iter()
            .map(|p| {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                Ok((text, p.display().to_string()))
            })
            .collect()
    };
    let traj_dir = dir.join("trajectories");
    let trajs = if traj_dir.is_dir() {
        read(toml_files(&traj_dir)?)?
    } else {
        Vec::new()
    };
    Ok((read(toml_files(dir)?)?, trajs))
}

/// The `.toml` files of a folder, sorted (deterministic order).
fn toml_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    Ok(files)
}

fn codegen_cmd(out: &Path, models: Option<&Path>, model: Option<&str>) -> Result<ExitCode> {
    let (files, traj_files) = codegen_sources(models, model)?;
    println!("{}", codegen::KernelReport::header());
    for (text, rel) in files {
        let model = codegen::Model::from_str(&text, &rel)?;
        let g = codegen::generate_model_source(&model, &rel)?;
        sim::output::write_atomic(&out.join(format!("{}.rs", g.module)), g.source.as_bytes())?;
        if let Some(glue) = &g.glue {
            sim::output::write_atomic(&out.join(format!("{}_glue.rs", g.module)), glue.as_bytes())?;
        }
        println!(
            "model {} ({rel}): generated in {:.3} s, {} kernels, {} bytes / {} lines of Rust",
            g.module,
            g.wall_seconds,
            g.kernels.len(),
            g.source.len(),
            g.source.lines().count()
        );
        for k in &g.kernels {
            println!("{}", k.row(&k.name));
        }
    }
    if !traj_files.is_empty() {
        let mut trajs = Vec::new();
        let mut rels = Vec::new();
        for (text, rel) in traj_files {
            trajs.push(codegen::Trajectory::from_str(&text, &rel)?);
            rels.push(rel);
        }
        let g = codegen::generate_trajectories_source(&mut trajs, &rels)?;
        sim::output::write_atomic(&out.join("trajectories.rs"), g.source.as_bytes())?;
        for k in &g.kernels {
            println!("{}", k.row(&format!("trajectory {}", k.name)));
        }
    }
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}
