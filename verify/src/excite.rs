//! Excitation design (`auv excite`): a reference trajectory that excites every
//! identifiable direction of the adaptive law's memory `Z`.
//!
//! 1. The scenario runs with the identifiable parameterisation (proportional regressor
//!    columns merged), unexcited: `Z(T)` before.
//! 2. Candidates: one sinusoid `A sin(ω t)` added to one axis of the desired trajectory,
//!    for every axis and every frequency of a grid. Each runs in closed loop (in
//!    parallel); its `Z(T)` is its information matrix. A candidate is admissible when
//!    its velocities and pitch stay inside the model's region (or within what the
//!    unexcited run already reaches, for its initial transient) and no thruster
//!    saturates.
//! 3. E-optimal design over the admissible candidates' weights (time shares): maximise
//!    `λ_min(Σ w_c D^{-1/2} Z_c D^{-1/2})`, `Σ w = 1`, `w ≥ 0`, a Clarabel SDP, in the
//!    Jacobi scaling `D = diag(mean_c Z_c)` (so that no parameter's units decide the
//!    design). The solver's status is kept, and the value of its weights is re-checked
//!    with a verified lower bound on `λ_min`.
//! 4. The design trajectory adds every candidate with amplitude `√w_c·A_c` (the
//!    information of sinusoids at distinct frequencies adds with their power), scaled
//!    down until the run is admissible, and is simulated at the scenario's own
//!    tolerance: `Z(T)` after, and every estimate's final error.

pub mod gains;
pub mod scale;

use nalgebra::DMatrix;
use serde::Serialize;
use sim::scenario::spec::{IntegratorSpec, Numbers, Sinusoid, TrajectoryField, TrajectoryTable};

use crate::VerifyError;
use crate::sdp::{DEFAULT_MAX_ITER, DesignAnswer, e_optimal_design, status_usable};
use crate::verified::lambda_min_lower_bound;

/// The built-in trajectory's source (eq 52), to add excitations to.
const HELIX: &str = include_str!("../../models/trajectories/helix.toml");

/// Grid of candidate excitations.
#[derive(Clone, Debug, Serialize)]
pub struct ExciteOptions {
    /// Angular frequencies [rad/s] (`None`: per axis, sized to the vehicle; [`scale`]).
    pub frequencies: Option<Vec<f64>>,
    /// Amplitude on each axis of `η_d` (m for x, y, z; rad for φ, θ, ψ; `None`: per
    /// candidate, sized to the vehicle).
    pub amplitudes: Option<[f64; 6]>,
    /// Design the adaptation gains `K_θ` for convergence by the scenario's settle time
    /// when its own do not reach it ([`gains`]).
    pub design_gains: bool,
    /// When even the designed gains cannot reach the settle time (the bottleneck),
    /// lengthen the run: `settle_time` to 1.25× what the slowest direction needs, the
    /// window after it kept.
    pub design_horizon: bool,
    /// Tolerance of the candidate runs (`rtol = atol`): information matrices need not be
    /// integrated to the scenario's tolerance.
    pub candidate_tolerance: f64,
    /// Worker threads for the candidate runs.
    pub threads: usize,
}

impl Default for ExciteOptions {
    fn default() -> Self {
        ExciteOptions {
            frequencies: None,
            amplitudes: None,
            design_gains: true,
            design_horizon: true,
            candidate_tolerance: 1e-7,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

const AXES: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];

/// One candidate excitation and what its run showed.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Axis of `η_d` (`x` … `psi`).
    pub axis: &'static str,
    /// Angular frequency [rad/s].
    pub omega: f64,
    /// Amplitude.
    pub amplitude: f64,
    /// `λ_min(Z(T))` of its run (unscaled).
    pub lambda_min_z: f64,
    /// Largest `|v_i|` of its run.
    pub max_abs_velocity: [f64; 6],
    /// Largest `|θ|` of its run.
    pub max_abs_pitch: f64,
    /// Whether it respected every bound.
    pub admissible: bool,
    /// Why not, when it did not.
    pub rejected_because: Option<String>,
    /// Its weight in the design (0 when not admissible).
    pub weight: f64,
}

/// One parameter's final error, before and after.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterChange {
    /// Name (of the identifiable parameterisation).
    pub name: String,
    /// True value.
    pub true_value: f64,
    /// Final error without the designed excitation.
    pub error_before: f64,
    /// Final error with it.
    pub error_after: f64,
    /// With it: the time after which the error stays within 1 % (measured; null if never).
    pub within_1pct_after: Option<f64>,
}

/// The design and its re-measurement.
#[derive(Clone, Debug, Serialize)]
pub struct ExciteReport {
    /// Scenario designed for.
    pub scenario: String,
    /// Model (identifiable parameterisation).
    pub model: String,
    /// The merged parameters.
    pub combinations: Vec<String>,
    /// Grid.
    pub options: ExciteOptions,
    /// How the candidates were sized to the vehicle (when they were).
    pub vehicle: Option<Vec<scale::AxisScale>>,
    /// The adaptation gains of the designed run and the predicted convergence times.
    pub gains: Option<gains::GainDesign>,
    /// Every candidate.
    pub candidates: Vec<Candidate>,
    /// Clarabel's answer.
    pub design: DesignAnswer,
    /// Verified lower bound on `λ_min` of the scaled design information at the weights
    /// used (`None`: the verified test did not succeed).
    pub design_lambda_verified: Option<f64>,
    /// Factor the amplitudes were scaled by to keep the design run admissible.
    pub amplitude_scale: f64,
    /// `λ_min(Z(T))` of the unexcited and the designed run.
    pub lambda_min_z_before: f64,
    /// After.
    pub lambda_min_z_after: f64,
    /// Smallest `λ_min(Z(t))` over `[settle_time, T]`, before.
    pub lambda_z_before: f64,
    /// After.
    pub lambda_z_after: f64,
    /// Every parameter, before and after.
    pub parameters: Vec<ParameterChange>,
    /// The velocity bounds every admitted run kept: the region's, or what the unexcited
    /// run reaches anyway (its initial transient), whichever is larger.
    pub velocity_bound: [f64; 6],
    /// The pitch bound, likewise.
    pub pitch_bound: f64,
    /// Largest thruster command of the designed run over its limit (the smaller side's
    /// magnitude); `None` without `[actuators]`.
    pub peak_thrust_fraction: Option<f64>,
    /// Largest `|v_i|` and `|θ|` of the designed run.
    pub design_max_abs_velocity: [f64; 6],
    /// Pitch.
    pub design_max_abs_pitch: f64,
    /// The scenario file written (TOML).
    #[serde(skip)]
    pub scenario_toml: String,
    /// The unexcited run (identifiable parameterisation), for before/after figures.
    #[serde(skip)]
    pub unexcited: Option<sim::RunOutput>,
    /// Wall seconds of the whole design (timing field).
    pub wall_seconds: f64,
}

/// The scenario's trajectory as a table of expressions (the built-in `helix` from the
/// trajectory file its kernel was generated from).
fn trajectory_table(s: &sim::Scenario) -> Result<TrajectoryTable, VerifyError> {
    match s.spec().trajectory.as_ref() {
        Some(TrajectoryField::Table(t)) => Ok(t.clone()),
        _ => Ok(TrajectoryTable::from_file_text(
            HELIX,
            "models/trajectories/helix.toml",
        )?),
    }
}

/// What a variant changes besides the trajectory.
#[derive(Default)]
struct Overrides<'a> {
    /// Another tolerance (`rtol = atol`, ROS34PW2) for the candidate runs.
    tolerance: Option<f64>,
    /// Other adaptation gains `(Γ, K_θ)` (diagonals of the identifiable length).
    gains: Option<(&'a [f64], &'a [f64])>,
    /// Another `(duration, settle_time)`.
    horizon: Option<(f64, f64)>,
}

/// The scenario with the identifiable parameterisation, the sinusoids `extra` added to
/// `η_d`, and the `overrides`; and its fields as a scenario file.
fn variant(
    s: &sim::Scenario,
    name: &str,
    extra: &[Sinusoid],
    overrides: &Overrides,
) -> Result<(sim::Scenario, String), VerifyError> {
    let mut spec = s.spec().clone();
    let mut trajectory = trajectory_table(s)?;
    let ident: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    trajectory.name = Some(format!("{ident}_trajectory"));
    if !extra.is_empty() {
        trajectory
            .sinusoids
            .get_or_insert_default()
            .extend_from_slice(extra);
    }
    spec.name = Some(name.to_string());
    spec.trajectory = Some(TrajectoryField::Table(trajectory));
    let adaptive = spec.adaptive.get_or_insert_default();
    adaptive.parameterisation = Some(sim::scenario::Parameterisation::Identifiable);
    if let Some((gamma, k)) = overrides.gains {
        adaptive.gamma = Some(Numbers::List(gamma.to_vec()));
        adaptive.k_theta = Some(Numbers::List(k.to_vec()));
    }
    let m = s.model();
    spec.model = Some(if m.compiled() {
        m.name().trim_end_matches("_identifiable").to_string()
    } else {
        m.layout().file.clone()
    });
    if let Some((duration, settle)) = overrides.horizon {
        spec.duration = Some(duration);
        spec.metrics.get_or_insert_default().settle_time = Some(settle);
    }
    if let Some(tol) = overrides.tolerance {
        spec.integrator = Some(IntegratorSpec {
            method: Some("rosenbrock".into()),
            rtol: Some(tol),
            atol: Some(tol),
            ..IntegratorSpec::default()
        });
    }
    let text = spec.to_toml()?;
    let file = format!("{name} (designed from {})", s.source());
    let scenario = sim::Scenario::from_spec(spec, &text, &file, &Default::default())?;
    Ok((scenario, text))
}

/// What one run showed: `Z(T)`, bounds reached, saturation, and the summary.
struct RunFacts {
    z: DMatrix<f64>,
    max_abs_velocity: [f64; 6],
    max_abs_pitch: f64,
    saturated: bool,
    run: sim::RunOutput,
}

fn run_facts(s: &sim::Scenario) -> Result<RunFacts, VerifyError> {
    let run = sim::simulate(s)?;
    let layout = s.model().layout();
    let z = sim::run::memory_matrix(layout, &run.final_state);
    let max_abs = |c: &str| {
        run.column(c)
            .unwrap_or_default()
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let names = ["u", "v", "w", "p", "q", "r"];
    let max_abs_velocity = std::array::from_fn(|i| max_abs(names[i]));
    let saturated = run
        .summary
        .actuators
        .as_ref()
        .is_some_and(|a| a.saturated_fraction.iter().any(|f| *f > 0.0));
    Ok(RunFacts {
        z,
        max_abs_velocity,
        max_abs_pitch: max_abs("theta"),
        saturated,
        run,
    })
}

fn lambda_min(z: &DMatrix<f64>) -> f64 {
    z.clone().symmetric_eigenvalues().min()
}

/// Why a run breaks a bound (`None`: admissible). Bounds: the model's region, or what the
/// unexcited run already reaches (its initial transient), whichever is larger.
fn violation(f: &RunFacts, base: &RunFacts, layout: &kernel_api::ModelLayout) -> Option<String> {
    if f.saturated {
        return Some("a thruster saturates".into());
    }
    for i in 0..6 {
        let bound = layout.velocity_max[i].max(base.max_abs_velocity[i]);
        if f.max_abs_velocity[i] > bound {
            return Some(format!(
                "|{}| reaches {:.3} > {:.3}",
                ["u", "v", "w", "p", "q", "r"][i],
                f.max_abs_velocity[i],
                bound
            ));
        }
    }
    let pitch = layout.theta_max.max(base.max_abs_pitch);
    (f.max_abs_pitch > pitch).then(|| format!("|θ| reaches {:.3} > {pitch:.3}", f.max_abs_pitch))
}

/// Design, simulate and re-measure (see the module documentation).
pub fn design(s: &sim::Scenario, opts: &ExciteOptions) -> Result<ExciteReport, VerifyError> {
    let start = std::time::Instant::now();
    if s.adaptive().is_none() {
        return Err(VerifyError::Io(format!(
            "scenario `{}` runs the ideal controller: excitation design is for the adaptive law",
            s.name()
        )));
    }
    let (unexcited, _) = variant(
        s,
        &format!("{}-unexcited", s.name()),
        &[],
        &Overrides::default(),
    )?;
    let layout = unexcited.model().layout().clone();
    let before = run_facts(&unexcited)?;
    // the bounds candidates are held to: the region, or what the unexcited run reaches
    let base = &before;
    let (grid, vehicle) = candidate_grid(s, opts)?;
    let results = parallel_map(&grid, opts.threads.max(1), |&(axis, omega, amplitude)| {
        let extra = [Sinusoid {
            axis,
            amplitude,
            omega,
        }];
        let tolerance = Some(opts.candidate_tolerance);
        let overrides = Overrides {
            tolerance,
            ..Default::default()
        };
        let (c, _) = variant(s, "candidate", &extra, &overrides)?;
        run_facts(&c)
    });
    let mut candidates = Vec::new();
    let mut infos = Vec::new();
    let mut admissible_idx = Vec::new();
    for (k, (&(axis, omega, amplitude), r)) in grid.iter().zip(results).enumerate() {
        let (f, why) = match r {
            Ok(f) => {
                let why = violation(&f, base, &layout);
                (Some(f), why)
            }
            Err(e) => (None, Some(format!("the run failed: {e}"))),
        };
        if why.is_none()
            && let Some(f) = &f
        {
            infos.push(f.z.clone());
            admissible_idx.push(k);
        }
        candidates.push(Candidate {
            axis: AXES[axis],
            omega,
            amplitude,
            lambda_min_z: f.as_ref().map_or(f64::NAN, |f| lambda_min(&f.z)),
            max_abs_velocity: f.as_ref().map_or([f64::NAN; 6], |f| f.max_abs_velocity),
            max_abs_pitch: f.as_ref().map_or(f64::NAN, |f| f.max_abs_pitch),
            admissible: why.is_none(),
            rejected_because: why,
            weight: 0.0,
        });
    }
    if infos.is_empty() {
        return Err(VerifyError::Io(
            "no candidate excitation respects the bounds: lower the amplitudes".into(),
        ));
    }
    let scaled = jacobi_scaled(&infos);
    let answer = e_optimal_design(&scaled, DEFAULT_MAX_ITER)?;
    let design_lambda_verified = status_usable(&answer.status)
        .then(|| {
            let mix = mixture(&scaled, &answer.weights);
            lambda_min_lower_bound(&mix)
        })
        .flatten();
    for (w, &k) in answer.weights.iter().zip(&admissible_idx) {
        candidates[k].weight = *w;
    }
    let designed = designed_run(s, &candidates, base, &layout, opts)?;
    let (design_scenario, text, facts, amplitude_scale) = (
        designed.scenario,
        designed.text,
        designed.facts,
        designed.scale,
    );
    let parameters = parameter_changes(&before.run, &facts.run);
    let velocity_bound =
        std::array::from_fn(|i| layout.velocity_max[i].max(before.max_abs_velocity[i]));
    let pitch_bound = layout.theta_max.max(before.max_abs_pitch);
    let adaptive_after = facts.run.summary.adaptive.as_ref();
    let adaptive_before = before.run.summary.adaptive.as_ref();
    Ok(ExciteReport {
        scenario: s.name().to_string(),
        model: design_scenario.model().name().to_string(),
        combinations: layout
            .reduction
            .as_ref()
            .map(|r| r.combinations.clone())
            .unwrap_or_default(),
        options: opts.clone(),
        vehicle,
        gains: designed.gains,
        candidates,
        design: answer,
        design_lambda_verified,
        amplitude_scale,
        lambda_min_z_before: lambda_min(&before.z),
        lambda_min_z_after: lambda_min(&facts.z),
        lambda_z_before: adaptive_before.map_or(f64::NAN, |a| a.lambda_min_z_after_settle),
        lambda_z_after: adaptive_after.map_or(f64::NAN, |a| a.lambda_min_z_after_settle),
        parameters,
        velocity_bound,
        pitch_bound,
        peak_thrust_fraction: peak_thrust_fraction(&facts.run, &layout),
        design_max_abs_velocity: facts.max_abs_velocity,
        design_max_abs_pitch: facts.max_abs_pitch,
        scenario_toml: text,
        unexcited: Some(before.run),
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Largest `|u_i| / limit_i` of a run (the limit: the smaller of `|min|` and `max`).
fn peak_thrust_fraction(run: &sim::RunOutput, layout: &kernel_api::ModelLayout) -> Option<f64> {
    let (a, limits) = (
        run.summary.actuators.as_ref()?,
        &layout.actuators.as_ref()?.limits,
    );
    Some(
        a.peak_abs_command
            .iter()
            .zip(limits)
            .map(|(p, l)| p / l[0].abs().min(l[1].abs()))
            .fold(0.0, f64::max),
    )
}

/// The designed run: its scenario (and TOML), what it showed, the amplitude scale and
/// the gains.
struct Designed {
    scenario: sim::Scenario,
    text: String,
    facts: RunFacts,
    scale: f64,
    gains: Option<gains::GainDesign>,
}

/// The design trajectory at the scenario's tolerance, amplitudes halved until admissible;
/// with `design_gains`, `K_θ` designed from that run's memory ([`gains::design`]) and the
/// run repeated with it (halving on if the new gains break a bound); with
/// `design_horizon`, a bottleneck lengthens the run to what its slowest direction needs.
fn designed_run(
    s: &sim::Scenario,
    candidates: &[Candidate],
    base: &RunFacts,
    layout: &kernel_api::ModelLayout,
    opts: &ExciteOptions,
) -> Result<Designed, VerifyError> {
    let mut scale = 1.0;
    let name = format!("{}-excited", s.name());
    for _ in 0..8 {
        // by axis, then in candidate order: the order the terms are added in
        let mut extra: Vec<Sinusoid> = candidates
            .iter()
            .filter(|c| c.weight > 1e-6)
            .map(|c| Sinusoid {
                axis: AXES.iter().position(|a| *a == c.axis).expect("axis"),
                amplitude: scale * c.weight.sqrt() * c.amplitude,
                omega: c.omega,
            })
            .collect();
        extra.sort_by_key(|x| x.axis);
        let (scenario, text) = variant(s, &name, &extra, &Overrides::default())?;
        let facts = run_facts(&scenario)?;
        if violation(&facts, base, layout).is_some() {
            scale *= 0.5;
            continue;
        }
        let mut g = match opts
            .design_gains
            .then(|| gains::design(&facts.z, &scenario))
            .flatten()
        {
            Some(g) if g.designed => g,
            other => {
                return Ok(Designed {
                    scenario,
                    text,
                    facts,
                    scale,
                    gains: other,
                });
            }
        };
        let horizon = opts
            .design_horizon
            .then(|| g.lengthen(s.duration(), s.settle_time()))
            .flatten();
        let gains = Some((&g.gamma[..], &g.k_theta[..]));
        let (scenario, text) = variant(
            s,
            &name,
            &extra,
            &Overrides {
                gains,
                horizon,
                ..Default::default()
            },
        )?;
        let facts = run_facts(&scenario)?;
        if violation(&facts, base, layout).is_none() {
            return Ok(Designed {
                scenario,
                text,
                facts,
                scale,
                gains: Some(g),
            });
        }
        scale *= 0.5;
    }
    Err(VerifyError::Io(
        "the designed excitation leaves the bounds even at 1/128 of its amplitude".into(),
    ))
}

/// One candidate before its run: `(axis index, ω, A)`.
type CandidateSpec = (usize, f64, f64);

/// The candidates `(axis, ω, A)`: the options' frequencies and amplitudes where given,
/// sized to the vehicle where not (with the sizing, for the report).
fn candidate_grid(
    s: &sim::Scenario,
    opts: &ExciteOptions,
) -> Result<(Vec<CandidateSpec>, Option<Vec<scale::AxisScale>>), VerifyError> {
    let vehicle = scale::vehicle_grid(s)?;
    let grid = (0..6)
        .flat_map(|a| {
            let freqs: Vec<f64> = match &opts.frequencies {
                Some(f) => f.clone(),
                None => vehicle[a].candidates.iter().map(|(w, _)| *w).collect(),
            };
            let v = &vehicle[a];
            freqs.into_iter().map(move |w| {
                let amp = opts.amplitudes.map_or_else(|| v.amplitude(w), |x| x[a]);
                (a, w, amp)
            })
        })
        .collect();
    let sized = opts.frequencies.is_none() || opts.amplitudes.is_none();
    Ok((grid, sized.then_some(vehicle)))
}

fn parameter_changes(before: &sim::RunOutput, after: &sim::RunOutput) -> Vec<ParameterChange> {
    let (Some(b), Some(a)) = (&before.summary.adaptive, &after.summary.adaptive) else {
        return Vec::new();
    };
    b.parameters
        .iter()
        .zip(&a.parameters)
        .map(|(pb, pa)| ParameterChange {
            name: pb.name.clone(),
            true_value: pb.true_value,
            error_before: pb.final_error,
            error_after: pa.final_error,
            within_1pct_after: pa.within_1pct_after,
        })
        .collect()
}

/// `D^{-1/2} F_c D^{-1/2}` with `D = diag(mean_c F_c)` (entries at zero are left as 1).
fn jacobi_scaled(infos: &[DMatrix<f64>]) -> Vec<DMatrix<f64>> {
    let n = infos[0].nrows();
    let d: Vec<f64> = (0..n)
        .map(|i| {
            let m = infos.iter().map(|f| f[(i, i)]).sum::<f64>() / infos.len() as f64;
            if m > 0.0 { 1.0 / m.sqrt() } else { 1.0 }
        })
        .collect();
    infos
        .iter()
        .map(|f| DMatrix::from_fn(n, n, |i, j| f[(i, j)] * d[i] * d[j]))
        .collect()
}

fn mixture(infos: &[DMatrix<f64>], w: &[f64]) -> DMatrix<f64> {
    let n = infos[0].nrows();
    infos
        .iter()
        .zip(w)
        .fold(DMatrix::zeros(n, n), |acc, (f, w)| acc + f * *w)
}

/// `f` of every item, in order, on a pool of `threads` threads (the pool's scheduling
/// does not change the result: each item is run on its own).
fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    use rayon::prelude::*;
    match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool.install(|| items.par_iter().map(&f).collect()),
        // no threads to be had: run them here, one after another
        Err(_) => items.iter().map(f).collect(),
    }
}

impl ExciteReport {
    /// The lines `auv excite` prints: the design's outcome, then (with designed gains) the
    /// slowest direction, the bottleneck and a lengthened horizon.
    pub fn terminal(&self, name: &str) -> String {
        let mut lines = Vec::new();
        let admissible = self.candidates.iter().filter(|c| c.admissible).count();
        lines.push(format!(
            "{}: {} candidates ({admissible} admissible), design {} (t = {:.3e}); λ_min(Z(T)) {:.3e} → {:.3e}, λ_z {:.3e} → {:.3e}; {} of {} parameters within 1 % (before: {}); {:.1} s",
            name,
            self.candidates.len(),
            self.design.status,
            self.design.t,
            self.lambda_min_z_before,
            self.lambda_min_z_after,
            self.lambda_z_before,
            self.lambda_z_after,
            self
                .parameters
                .iter()
                .filter(|p| p.error_after <= 0.01)
                .count(),
            self.parameters.len(),
            self
                .parameters
                .iter()
                .filter(|p| p.error_before <= 0.01)
                .count(),
            self.wall_seconds
        ));
        if let Some(g) = &self.gains {
            let slowest = &g.predicted[0];
            lines.push(format!(
                "adaptation gains: {}; slowest direction predicted to reach 1 % at {:.1} s (target settle_time {:.1} s)",
                if g.designed {
                    "K_θ designed"
                } else {
                    "the scenario's"
                },
                slowest.time_to_1pct,
                g.target_time
            ));
            if let Some(line) = self.bottleneck_line() {
                lines.push(format!("bottleneck: {line}"));
            }
            if let Some(h) = &g.horizon {
                lines.push(format!(
                    "horizon lengthened for it: duration {} s → {} s, settle_time {} s → {} s (--keep-horizon to keep the scenario's)",
                    h.duration[0], h.duration[1], h.settle_time[0], h.settle_time[1]
                ));
            }
        }
        lines.iter().map(|l| format!("{l}\n")).collect()
    }

    /// The markdown report.
    pub fn markdown(&self) -> String {
        let h = sim::output::human;
        let mut m = format!(
            "# Excitation design for `{}`\n\nModel `{}` (identifiable parameterisation: {}). Candidates: one sinusoid `A sin(ω t)` added to one axis of the desired trajectory ({}), each run in closed loop at rtol = atol = {}. A candidate is admissible when its velocities and pitch stay within the model's region (or within what the unexcited run reaches anyway) and no thruster saturates. Design: E-optimal, maximise λ_min(Σ w_c D^-1/2 Z_c D^-1/2) over the admissible candidates' weights (Σ w = 1, w ≥ 0, D = diag of the mean Z_c), a Clarabel SDP: status {}, {} iterations, t = {:.4e}; verified lower bound at the weights used: {}. The design adds every candidate with amplitude √w_c·A_c{}.\n\n",
            self.scenario,
            self.model,
            if self.combinations.is_empty() {
                "no merged parameters".to_string()
            } else {
                self.combinations.join("; ")
            },
            match (&self.options.frequencies, &self.options.amplitudes) {
                (Some(f), Some(a)) => format!(
                    "ω ∈ {{{}}} rad/s, A = {} (x, y, z in m; φ, θ, ψ in rad)",
                    f.iter().map(|w| h(*w)).collect::<Vec<_>>().join(", "),
                    a.map(h).join(", ")
                ),
                _ => "frequencies and amplitudes sized to the vehicle: see \"Vehicle sizing\""
                    .to_string(),
            },
            h(self.options.candidate_tolerance),
            self.design.status,
            self.design.iterations,
            self.design.t,
            self.design_lambda_verified
                .map_or("not proved".into(), |v| format!("{v:.4e}")),
            if self.amplitude_scale < 1.0 {
                format!(", scaled by {} to stay admissible", h(self.amplitude_scale))
            } else {
                String::new()
            },
        );
        m.push_str(&format!(
            "| quantity | unexcited | designed |\n|---|---|---|\n| λ_min(Z(T)) | {:.4e} | {:.4e} |\n| λ_z = min λ_min(Z(t)) on the window | {:.4e} | {:.4e} |\n\n",
            self.lambda_min_z_before, self.lambda_min_z_after, self.lambda_z_before, self.lambda_z_after
        ));
        m.push_str("| parameter | true value | final error, unexcited | final error, designed |\n|---|---|---|---|\n");
        for p in &self.parameters {
            m.push_str(&format!(
                "| {} | {} | {:.2e} | {:.2e} |\n",
                p.name,
                h(p.true_value),
                p.error_before,
                p.error_after
            ));
        }
        let within = self
            .parameters
            .iter()
            .filter(|p| p.error_after <= 0.01)
            .count();
        m.push_str(&format!(
            "\n{within} of {} parameters end within 1 % with the design ({} without).\n\n",
            self.parameters.len(),
            self.parameters
                .iter()
                .filter(|p| p.error_before <= 0.01)
                .count()
        ));
        self.gains_markdown(&mut m);
        self.vehicle_markdown(&mut m);
        m.push_str("## Candidates\n\n| axis | ω [rad/s] | A | λ_min(Z(T)) | admissible | weight |\n|---|---|---|---|---|---|\n");
        for c in &self.candidates {
            m.push_str(&format!(
                "| {} | {} | {} | {:.3e} | {} | {:.4} |\n",
                c.axis,
                h(c.omega),
                h(c.amplitude),
                c.lambda_min_z,
                c.rejected_because.as_deref().unwrap_or("yes"),
                c.weight
            ));
        }
        m
    }

    /// The bottleneck in words with the thrust it would take (`None`: no bottleneck).
    pub fn bottleneck_line(&self) -> Option<String> {
        let g = self.gains.as_ref()?;
        let b = g.bottleneck.as_ref()?;
        let thrust = self.peak_thrust_fraction.map_or(String::new(), |f| {
            let verdict = g
                .thrust_verdict(f)
                .map_or(String::new(), |v| format!("; {v}"));
            format!(
                "; the designed run's thrusters peak at {:.0} % of their limits{verdict}",
                100.0 * f
            )
        });
        Some(format!("{b}{thrust}"))
    }

    fn gains_markdown(&self, m: &mut String) {
        let h = sim::output::human;
        let Some(g) = &self.gains else { return };
        m.push_str(&format!(
            "## Adaptation gains\n\nPredicted from the designed run's memory Z̄ (Γ K_θ Z̄ θ̃ decay from θ̂(0) = 0 while the memory builds up as 1 − e^(−t/ε_m); a direction of rate r reaches 1 % when r (t − ε_m(1 − e^(−t/ε_m))) = ln 100, ε_m = {} s), against the target settle_time = {} s. {}\n\n",
            h(g.memory),
            h(g.target_time),
            if g.designed {
                format!(
                    "The scenario's gains would need {} s: K_θ,j = c/(γ_j Z̄_jj) with c = {:.4e} (the Jacobi-scaled memory Ẑ has eigenvalues in [{:.3e}, {:.3e}]).",
                    h(g.predicted_with_scenario_gains[0].time_to_1pct),
                    g.rate_scale.unwrap_or(f64::NAN),
                    g.scaled_memory_range[0],
                    g.scaled_memory_range[1]
                )
            } else {
                "The scenario's gains reach it: kept.".to_string()
            }
        ));
        m.push_str("| direction (slowest first) | rate [1/s] | predicted time to 1 % [s] |\n|---|---|---|\n");
        for d in g.predicted.iter().take(6) {
            let c: Vec<String> = d
                .combination
                .iter()
                .map(|(n, w)| format!("{w:+.2}·{n}"))
                .collect();
            m.push_str(&format!(
                "| {} | {:.3e} | {} |\n",
                c.join(" "),
                d.rate,
                h(d.time_to_1pct)
            ));
        }
        let measured = self
            .parameters
            .iter()
            .map(|p| p.within_1pct_after.unwrap_or(f64::INFINITY))
            .fold(0.0, f64::max);
        m.push_str(&format!(
            "\nMeasured on the designed run: the last parameter stays within 1 % from t = {} s on (predicted for the slowest direction: {} s).\n",
            h(measured),
            h(g.predicted[0].time_to_1pct)
        ));
        if let Some(change) = &g.horizon {
            m.push_str(&format!(
                "\n**Horizon lengthened** for the bottleneck below: duration {} s → {} s, settle_time {} s → {} s (1.25× what the slowest direction needs, the window after it kept); the parameters above are at the end of the lengthened run.\n",
                h(change.duration[0]),
                h(change.duration[1]),
                h(change.settle_time[0]),
                h(change.settle_time[1])
            ));
        }
        if let Some(line) = self.bottleneck_line() {
            m.push_str(&format!("\n**Bottleneck**: {line}.\n"));
        }
        m.push('\n');
    }

    fn vehicle_markdown(&self, m: &mut String) {
        let h = sim::output::human;
        let Some(v) = &self.vehicle else { return };
        m.push_str("## Vehicle sizing\n\nPer axis: M_ii (with added mass), D_ii at 30 % of the region's velocity bound, τ = M_ii/D_ii, the thrust the allocation gives the axis alone without saturating; candidate frequencies {0.5, 1, 2, 4}/τ (0.05–5 rad/s), amplitude the largest within half the velocity bound, 30 % of the thrust and the motion cap.\n\n| axis | M_ii | D_ii | τ [s] | thrust | candidates (ω rad/s: A) |\n|---|---|---|---|---|---|\n");
        for a in v {
            let c: Vec<String> = a
                .candidates
                .iter()
                .map(|(w, amp)| format!("{}: {}", h(*w), h(*amp)))
                .collect();
            m.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                a.axis,
                h(a.inertia),
                h(a.damping),
                h(a.time_constant),
                a.thrust.map_or("no limit".to_string(), h),
                c.join(", ")
            ));
        }
        m.push('\n');
    }
}
