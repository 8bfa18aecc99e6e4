//! The closed-loop check of an exported controller (`auv export`): the package's
//! controller, run once a period against the continuous plant (zero-order hold), set
//! against the continuous-time controller; the periods that still track; the
//! sampled-data certificate at the requested period (ideal controller); and, for a C
//! package, the C build driven through its pipe harness and compared with the Rust
//! export to the ulp. Written to `closed-loop.md` and `closed-loop.json`.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use kernel_api::package::{ControllerKind, Dialect, Float, STRICT_C_FLAGS};
use kernel_api::sampled::{SampledCommand, SampledController};
use serde::Serialize;
use sim::sampled::{SampledOptions, SampledRun, run_sampled, sampled_gains, sampled_theta0};

use crate::{During, VerifyError};

type Result<T> = std::result::Result<T, VerifyError>;

/// What the check runs: the exported controller and the periods to try.
pub struct ExportCheck<'a> {
    /// Ideal or adaptive.
    pub kind: ControllerKind,
    /// The package's language (C: the package's C is compiled and run too).
    pub dialect: Dialect,
    /// The package's float type.
    pub float: Float,
    /// Control period of the check [s].
    pub period: f64,
    /// Periods of the sweep for the largest period that still tracks.
    pub periods: &'a [f64],
    /// Window RMS position error [m] below which a sampled run "tracks".
    pub track_bound: f64,
}

/// RK4 sub-steps of the plant per control period in the check.
pub const SUBSTEPS: usize = 10;

/// One row of the comparison.
#[derive(Serialize)]
pub struct Row {
    what: String,
    max_abs_error_in_window: Option<[f64; 6]>,
    rms_position_error_in_window: Option<f64>,
    /// Largest relative error of the final estimate against the continuous run's.
    max_estimate_difference: Option<f64>,
    status: String,
}

/// The closed-loop check of an export.
#[derive(Serialize)]
pub struct CheckReport {
    scenario: String,
    model: String,
    controller: &'static str,
    /// The requested control period [s].
    pub period: f64,
    substeps: usize,
    window: [f64; 2],
    rows: Vec<Row>,
    /// Largest distance in ulps between the C build's and the Rust export's `τ`, over
    /// every step of the run (same float type).
    c_vs_rust_max_ulps: Option<u64>,
    /// `K_D,i · dt / M_ii` per axis at the check's period (true parameters): a first-order
    /// estimate of how far the held command overshoots (a sampled first-order loop is
    /// unstable beyond 2).
    hold_ratio: [f64; 6],
    sweep: Vec<(f64, Option<f64>, String)>,
    /// Window RMS position error [m] below which a run tracks.
    pub track_bound: f64,
    /// The largest period tried that tracks.
    pub largest_tracking_period: Option<f64>,
    /// Whether the exported controller (the requested language and float type) tracks at
    /// the requested period (`None`: it could not be run here).
    pub requested: Option<Verdict>,
    /// The sampled-data tube at the requested period and the largest proved period
    /// (docs/certificates.md, "Sampled-data tube"); ideal controller only.
    sampled_data: Option<crate::certify::SampledData>,
    notes: Vec<String>,
}

/// The closed-loop check's verdict on the controller that was exported.
#[derive(Serialize)]
pub struct Verdict {
    /// Which run it is (`exported C f32`, …).
    pub what: String,
    /// Completed with the window's RMS position error within the bound.
    pub tracks: bool,
    /// Its status and error, in words.
    pub detail: String,
}

/// Run the check of the package in `package` (as written for `s`).
pub fn check(req: &ExportCheck, s: &sim::Scenario, package: &Path) -> Result<CheckReport> {
    let continuous = sim::simulate(s).during(|| format!("simulating `{}`", s.name()))?;
    let cont_est: Vec<f64> = match &continuous.summary.adaptive {
        Some(a) => a.parameters.iter().map(|p| p.final_estimate).collect(),
        None => s.theta_true(),
    };
    let tr = &continuous.summary.tracking;
    let mut rows = vec![Row {
        what: "continuous-time controller (the simulator)".into(),
        max_abs_error_in_window: Some(tr.max_abs_error_in_window),
        rms_position_error_in_window: Some(tr.rms_position_error_in_window),
        max_estimate_difference: None,
        status: "completed".into(),
    }];
    let adaptive = req.kind == ControllerKind::Adaptive;
    let gains = sampled_gains(s);
    let theta0 = sampled_theta0(s);
    let opts = SampledOptions {
        period: req.period,
        substeps: SUBSTEPS,
        record_commands: true,
    };
    let mut notes = Vec::new();
    let model_name = s.model().name().to_string();
    let mut rust_runs: Vec<(Float, SampledRun)> = Vec::new();
    // the in-tree copy of the exported Rust (compiled models only)
    let in_tree = |single: bool| -> Result<Option<Box<dyn SampledController>>> {
        generated::exported_controller(&model_name, adaptive, single, &gains, &theta0)
            .transpose()
            .map_err(VerifyError::Unsupported)
    };
    let has_in_tree = in_tree(false)?.is_some();
    if !has_in_tree {
        notes.push(format!(
            "model `{model_name}` is not compiled, so the Rust export was not run in-tree (put its file in models/ and rebuild)"
        ));
    }
    let mut requested = None;
    for float in [Float::F64, Float::F32] {
        let Some(mut c) = in_tree(float == Float::F32)? else {
            break;
        };
        let run = run_sampled(s, c.as_mut(), opts)?;
        let what = format!("exported Rust {}", float.name());
        if req.dialect == Dialect::Rust && float == req.float {
            requested = Some(verdict(&run, &what, req.track_bound));
        }
        rows.push(row(&run, &cont_est, &what));
        rust_runs.push((float, run));
    }
    let mut c_vs_rust_max_ulps = None;
    if req.dialect == Dialect::C {
        match CHarness::build(package, req, &gains, &theta0, adaptive) {
            Ok(mut h) => {
                let run = run_sampled(s, &mut h, opts)?;
                let what = format!("exported C {}", req.float.name());
                requested = Some(verdict(&run, &what, req.track_bound));
                rows.push(row(&run, &cont_est, &what));
                if let Some((_, r)) = rust_runs.iter().find(|(f, _)| *f == req.float) {
                    c_vs_rust_max_ulps = Some(max_ulps(&run.commands, &r.commands, req.float));
                }
            }
            Err(e) => notes.push(format!("the C build was not run: {e}")),
        }
    }
    let mut sweep = Vec::new();
    let mut largest = None;
    if has_in_tree {
        let mut try_period = |p: f64| -> Result<bool> {
            let mut c = in_tree(false)?.expect("checked above");
            let run = run_sampled(
                s,
                c.as_mut(),
                SampledOptions {
                    period: p,
                    substeps: SUBSTEPS,
                    record_commands: false,
                },
            )?;
            let tracks = run.tracks(req.track_bound);
            if tracks {
                largest = Some(largest.map_or(p, |l: f64| l.max(p)));
            }
            sweep.push((p, run.rms_position_error_in_window, status_text(&run)));
            Ok(tracks)
        };
        for &p in req.periods {
            try_period(p)?;
        }
        // the requested period does not track: halve it until a period does (or give up
        // at 1/64 of it), so the failure says what would work
        if requested.as_ref().is_some_and(|v| !v.tracks) {
            let below = (1..=6).map(|k| req.period / f64::from(1u32 << k));
            for p in below.filter(|p| req.periods.iter().all(|q| q != p)) {
                if try_period(p)? {
                    break;
                }
            }
        }
        sweep.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let inertia = s.model().eval_kernel(
        kernel_api::KernelId::Inertia,
        0.0,
        &[("params", &s.theta_true())],
    )?;
    let hold_ratio = std::array::from_fn(|i| gains.kd[i] * req.period / inertia[i * 7]);
    let sampled_data = if adaptive {
        notes.push(
            "the sampled-data certificate is for the ideal controller; the adaptive one has none"
                .into(),
        );
        None
    } else {
        let pbox = crate::certify::ParameterBox::relative(s, &[], 0.0)?;
        Some(crate::certify::sampled_data(s, &pbox, req.period, true)?)
    };
    Ok(CheckReport {
        sampled_data,
        hold_ratio,
        scenario: s.name().to_string(),
        model: model_name,
        controller: req.kind.name(),
        period: req.period,
        substeps: SUBSTEPS,
        window: tr.window,
        rows,
        c_vs_rust_max_ulps,
        sweep,
        track_bound: req.track_bound,
        largest_tracking_period: largest,
        requested,
        notes,
    })
}

fn verdict(run: &SampledRun, what: &str, bound: f64) -> Verdict {
    Verdict {
        what: what.to_string(),
        tracks: run.tracks(bound),
        detail: format!(
            "{}, RMS position error in the window {}",
            status_text(run),
            metres(run.rms_position_error_in_window)
        ),
    }
}

fn metres(e: Option<f64>) -> String {
    e.map_or("— (stopped before the window)".into(), |e| {
        format!("{e:.3e} m")
    })
}

fn status_text(run: &SampledRun) -> String {
    match &run.status {
        sim::sampled::SampledStatus::Completed => "completed".into(),
        sim::sampled::SampledStatus::Refused { time, message } => {
            format!("refused at t = {} s ({message})", sim::output::human(*time))
        }
        sim::sampled::SampledStatus::Diverged { time, message } => {
            format!(
                "diverged at t = {} s ({message})",
                sim::output::human(*time)
            )
        }
    }
}

fn row(run: &SampledRun, cont_est: &[f64], what: &str) -> Row {
    let diff = run
        .final_estimate
        .iter()
        .zip(cont_est)
        .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
        .fold(0.0f64, f64::max);
    Row {
        what: what.to_string(),
        max_abs_error_in_window: run.max_abs_error_in_window,
        rms_position_error_in_window: run.rms_position_error_in_window,
        max_estimate_difference: Some(diff),
        status: status_text(run),
    }
}

/// Largest ulp distance between two command sequences (as the float type's bits); a
/// length mismatch counts as infinitely far.
fn max_ulps(a: &[[f64; 6]], b: &[[f64; 6]], float: Float) -> u64 {
    if a.len() != b.len() {
        return u64::MAX;
    }
    let key = |x: f64| -> i64 {
        match float {
            Float::F64 => {
                let b = x.to_bits() as i64;
                if b < 0 { i64::MIN - b } else { b }
            }
            Float::F32 => {
                let b = i64::from((x as f32).to_bits() as i32);
                if b < 0 { i64::from(i32::MIN) - b } else { b }
            }
        }
    };
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| key(*x).abs_diff(key(*y)))
        .max()
        .unwrap_or(0)
}

impl CheckReport {
    /// `closed-loop.md`.
    pub fn markdown(&self) -> String {
        let mut m = format!(
            "# Closed-loop check of the export\n\nScenario `{}` on model `{}`, {} controller. The exported controller runs once every\n{} s against the continuous plant (true parameters and current; RK4 with {} sub-steps per\nperiod), its command held over the period (zero-order hold). Errors are measured at\nthe samples on the window [{}, {}] s; the continuous-time row is the simulator's own\nrun of the same scenario.\n\n| controller | max abs(η − η_d) in window (x, y, z, φ, θ, ψ) | RMS position error in window | final estimate vs continuous (max rel.) | status |\n|---|---|---|---|---|\n",
            self.scenario,
            self.model,
            self.controller,
            sim::output::human(self.period),
            self.substeps,
            sim::output::human(self.window[0]),
            sim::output::human(self.window[1]),
        );
        for r in &self.rows {
            m.push_str(&format!(
                "| {} | {} | {} | {} | {} |\n",
                r.what,
                r.max_abs_error_in_window.map_or("—".into(), |e| e
                    .iter()
                    .map(|e| format!("{e:.2e}"))
                    .collect::<Vec<_>>()
                    .join(", ")),
                metres(r.rms_position_error_in_window),
                r.max_estimate_difference
                    .map_or("—".into(), |d| format!("{d:.2e}")),
                r.status
            ));
        }
        m.push_str(&format!(
            "\nK_D,i·dt/M_ii at this period (x, y, z, φ, θ, ψ): {} — a first-order estimate of the hold: the sampled velocity loop of an axis is unstable beyond about 2{}.\n",
            self.hold_ratio
                .iter()
                .map(|r| format!("{r:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            match self.hold_ratio.iter().cloned().fold(0.0f64, f64::max) {
                r if r > 2.0 => format!(
                    "; here the largest is {r:.2}: lower that axis's K_D or shorten the period"
                ),
                _ => String::new(),
            }
        ));
        m.push_str(&match &self.requested {
            Some(v) => format!(
                "\n**Verdict:** the {} controller {} at this period ({}; a run tracks when it completes with an RMS position error of at most {} m).\n",
                v.what,
                if v.tracks { "tracks" } else { "does not track" },
                v.detail,
                sim::output::human(self.track_bound)
            ),
            None => "\n**Verdict:** none — the exported controller could not be run here (see the notes).\n".into(),
        });
        if let Some(u) = self.c_vs_rust_max_ulps {
            m.push_str(&format!(
                "\nThe C build's τ differs from the Rust export's by at most {u} ulp over every step of the run.\n"
            ));
        }
        if !self.sweep.is_empty() {
            m.push_str(&format!(
                "\n## Control period\n\nThe Rust f64 export at other periods. A run *tracks* when it completes with an RMS\nposition error in the window of at most {} m.\n\n| period [s] | RMS position error in window [m] | status |\n|---|---|---|\n",
                sim::output::human(self.track_bound)
            ));
            for (p, e, st) in &self.sweep {
                m.push_str(&format!(
                    "| {} | {} | {st} |\n",
                    sim::output::human(*p),
                    metres(*e)
                ));
            }
            m.push_str(&match self.largest_tracking_period {
                Some(p) => format!(
                    "\nLargest period that tracks: {} s.\n",
                    sim::output::human(p)
                ),
                None => "\nNo period of the sweep tracks.\n".into(),
            });
        }
        if let Some(d) = &self.sampled_data {
            m.push_str(&sampled_data_section(d, self.largest_tracking_period));
        }
        for n in &self.notes {
            m.push_str(&format!("\nNote: {n}\n"));
        }
        m
    }

    /// The lines `auv export` prints.
    pub fn terminal(&self) -> String {
        let mut t = String::new();
        for r in &self.rows {
            t.push_str(&format!(
                "  {:<46} RMS position error on [{}, {}] s: {}{}  ({})\n",
                r.what,
                sim::output::human(self.window[0]),
                sim::output::human(self.window[1]),
                metres(r.rms_position_error_in_window),
                r.max_estimate_difference.map_or(String::new(), |d| format!(
                    ", estimate vs continuous {d:.2e}"
                )),
                r.status
            ));
        }
        if let Some(u) = self.c_vs_rust_max_ulps {
            t.push_str(&format!("  C vs Rust τ: at most {u} ulp apart\n"));
        }
        let worst = self.hold_ratio.iter().cloned().fold(0.0f64, f64::max);
        if worst > 2.0 {
            t.push_str(&format!(
                "  note: K_D·dt/M reaches {worst:.2} on one axis at this period (a sampled first-order loop is unstable beyond 2): lower that axis's K_D or shorten the period\n"
            ));
        }
        if let Some(p) = self.largest_tracking_period {
            t.push_str(&format!(
                "  largest period that tracks (RMS ≤ {} m): {} s\n",
                sim::output::human(self.track_bound),
                sim::output::human(p)
            ));
        }
        for n in &self.notes {
            t.push_str(&format!("  note: {n}\n"));
        }
        t
    }
}

/// The C export, compiled with the system C compiler (`$CC`, else `cc`) together with
/// its pipe harness, driven one frame per step.
struct CHarness {
    child: Child,
    stdin: ChildStdin,
    stdout: ChildStdout,
    label: String,
    estimate: Vec<f64>,
    /// Reused frame and reply buffers (no allocation per step).
    frame: Vec<u8>,
    reply: Vec<u8>,
    _dir: tempfile::TempDir,
}

impl CHarness {
    fn build(
        package: &Path,
        req: &ExportCheck,
        gains: &kernel_api::sampled::SampledGains,
        theta0: &[f64],
        adaptive: bool,
    ) -> Result<CHarness> {
        let io = |what: &str, e: std::io::Error| VerifyError::Io(format!("{what}: {e}"));
        let dir = tempfile::tempdir().map_err(|e| io("a folder for the C build", e))?;
        let exe = dir.path().join("harness");
        let sources: Vec<PathBuf> = std::fs::read_dir(package)
            .map_err(|e| io(&package.display().to_string(), e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "c"))
            .collect();
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let out = Command::new(&cc)
            .args(STRICT_C_FLAGS)
            .arg("-I")
            .arg(package)
            .arg(package.join("test/harness.c"))
            .args(&sources)
            .arg("-o")
            .arg(&exe)
            .output()
            .map_err(|e| {
                io(
                    &format!("running the C compiler `{cc}` (set CC to use another)"),
                    e,
                )
            })?;
        if !out.status.success() {
            return Err(VerifyError::Io(format!(
                "`{cc}` refused the export:\n{}",
                String::from_utf8_lossy(&out.stderr)
            )));
        }
        let mut child = Command::new(&exe)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| io("starting the C harness", e))?;
        let mut stdin = child.stdin.take().expect("piped");
        let stdout = child.stdout.take().expect("piped");
        let mut init = gains.harness_frame(adaptive);
        init.extend(theta0);
        write_doubles(&mut stdin, &init).map_err(|e| io("the C harness's init frame", e))?;
        Ok(CHarness {
            child,
            stdin,
            stdout,
            label: format!("exported C {}", req.float.name()),
            estimate: theta0.to_vec(),
            frame: Vec::with_capacity(8 * 31),
            reply: vec![0u8; 8 * (13 + theta0.len())],
            _dir: dir,
        })
    }
}

impl Drop for CHarness {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn write_doubles(w: &mut impl Write, v: &[f64]) -> std::io::Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    w.write_all(&bytes)?;
    w.flush()
}

fn double_at(bytes: &[u8], i: usize) -> f64 {
    f64::from_le_bytes(bytes[8 * i..8 * i + 8].try_into().expect("8 bytes"))
}

const C_STATUS: [&str; 6] = [
    "Ok",
    "NonFinite",
    "NearSingular",
    "BadGains",
    "BadPeriod",
    "NotPositiveDefinite",
];

impl SampledController for CHarness {
    fn label(&self) -> String {
        self.label.clone()
    }

    fn step(
        &mut self,
        dt: f64,
        eta: &[f64; 6],
        nu: &[f64; 6],
        traj: &[f64; 18],
    ) -> std::result::Result<SampledCommand, String> {
        self.frame.clear();
        for x in std::iter::once(&dt).chain(eta).chain(nu).chain(traj) {
            self.frame.extend_from_slice(&x.to_le_bytes());
        }
        let io = |e: std::io::Error| format!("harness: {e}");
        self.stdin.write_all(&self.frame).map_err(io)?;
        self.stdin.flush().map_err(io)?;
        self.stdout.read_exact(&mut self.reply).map_err(io)?;
        let status = double_at(&self.reply, 0) as usize;
        if status != 0 {
            return Err(C_STATUS.get(status).unwrap_or(&"unknown").to_string());
        }
        for (i, e) in self.estimate.iter_mut().enumerate() {
            *e = double_at(&self.reply, 13 + i);
        }
        Ok(SampledCommand {
            tau: std::array::from_fn(|i| double_at(&self.reply, 1 + i)),
            applied: std::array::from_fn(|i| double_at(&self.reply, 7 + i)),
        })
    }

    fn estimate(&self) -> Vec<f64> {
        self.estimate.clone()
    }
}

/// The `## Sampled-data certificate` section of `closed-loop.md`.
fn sampled_data_section(d: &crate::certify::SampledData, tracking: Option<f64>) -> String {
    let h = sim::output::human;
    let mut m = format!(
        "\n## Sampled-data certificate\n\nThe robust tube of the ideal controller computed at each sample and held over the period (docs/certificates.md, \"Sampled-data tube\"), for the scenario's design plant. At {} s: {}.\n\n| period [s] | tube | proved position bound [m] |\n|---|---|---|\n",
        h(d.period),
        d.tube.one_line()
    );
    for p in &d.periods {
        m.push_str(&format!(
            "| {} | {} | {} |\n",
            h(p.period),
            p.status,
            p.position_error_bound
                .map_or("—".into(), |b| format!("{b:.3e}"))
        ));
    }
    m.push_str(&format!(
        "\nLargest proved period: {}; largest period that tracks in simulation: {}.{}\n",
        d.largest_proved_period.map_or("none".into(), |p| format!("{} s", h(p))),
        tracking.map_or("none".into(), |p| format!("{} s", h(p))),
        match (d.largest_proved_period, tracking) {
            (Some(p), Some(t)) if t > p => format!(
                " The proof is {:.0}× short of the simulation: it bounds the held feedback as a disturbance (a small-gain argument), not as the discrete-time loop it is.",
                t / p
            ),
            _ => String::new(),
        }
    ));
    m
}
