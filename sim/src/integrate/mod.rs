//! Time integrators for the closed loops, one file per method behind one `Stepper`
//! trait: Radau IIA 5 ([`radau`]; the default and the built-in scenarios' method,
//! measured in `benches/README.md`), the Rosenbrock methods ROS34PW2 (a W-method) and
//! RODAS4 (`rosenbrock.rs`), and classical RK4 with a fixed step (`rk4.rs`, the
//! baseline). This file holds what they share: the step loop ([`integrate`]), which owns
//! time, output, sample-instant breakpoints (held sensor samples end a step, and the
//! next piece starts afresh), the work budget and the workspace. The dense LU is in
//! `crate::dense_lu`.
//!
//! Why a W-method or a simplified Newton iteration: the adaptive loop has 348 states, of
//! which only `[η; v; θ̂]` (34) are stiff (`K_D/m₄₄ ≈ 2000 s⁻¹`, `Γ K_θ λ_max(Z)` in the
//! thousands); the memory `Z`, `q` and the filters are slow and linear. Both keep their
//! order for *any* matrix in place of the Jacobian, so they use the generated 34×34 stiff
//! block plus the exact diagonal of the slow linear states and ignore the weak slow→stiff
//! couplings: dense 34×34 LUs instead of a 348×348 one, with no loss of order. Steps are
//! controlled by the embedded error estimate; dense output is cubic Hermite between
//! accepted steps (using `f` at both ends, which the next step needs anyway).
//!
//! Nothing in the step loop allocates: the workspace is sized once for the system (any
//! model: the sizes are run-time values) and the LU works in place.

use crate::SimError;

pub use crate::system::StiffSystem;

pub mod radau;
mod rk4;
mod rosenbrock;

use radau::{Radau, RadauControl};
use rk4::Rk4;
use rosenbrock::Rosenbrock;
pub use rosenbrock::{MAX_STAGES, Scheme, Tableau};

/// Integrator choice.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Method {
    /// Adaptive ROS34PW2 with relative and absolute tolerances.
    Rosenbrock {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
        /// Largest step allowed.
        max_step: f64,
        /// Steps between Jacobian evaluations (1 = every step; W-method, so any is valid).
        /// Ignored by Rodas4, which needs the Jacobian of every step.
        jacobian_refresh: u32,
        /// Which Rosenbrock method.
        scheme: Scheme,
    },
    /// Radau IIA of order 5 (three stages, simplified Newton with the same structured
    /// Jacobian approximation; `radau`).
    Radau5 {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
        /// Largest step allowed.
        max_step: f64,
    },
    /// Classical RK4 with a fixed step.
    Rk4 {
        /// Step size.
        step: f64,
    },
}

impl std::fmt::Display for Method {
    /// The method and its settings in words, for reports.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Method::Radau5 {
                rtol,
                atol,
                max_step,
            } => write!(
                f,
                "Radau IIA order 5 (rtol = {rtol:e}, atol = {atol:e}, max step {max_step} s)"
            ),
            Method::Rosenbrock {
                rtol,
                atol,
                max_step,
                jacobian_refresh,
                scheme,
            } => {
                let name = match scheme {
                    Scheme::Ros34pw2 => "ROS34PW2",
                    Scheme::Rodas4 => "RODAS4",
                };
                write!(
                    f,
                    "{name} (rtol = {rtol:e}, atol = {atol:e}, max step {max_step} s"
                )?;
                if scheme.is_w_method() {
                    write!(f, ", Jacobian every {jacobian_refresh} steps")?;
                }
                write!(f, ")")
            }
            Method::Rk4 { step } => write!(f, "RK4 (fixed step {step} s)"),
        }
    }
}

/// Step statistics of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    /// Accepted steps.
    pub steps_accepted: u64,
    /// Rejected steps.
    pub steps_rejected: u64,
    /// Right-hand-side evaluations.
    pub rhs_evaluations: u64,
    /// Jacobian evaluations.
    pub jacobian_evaluations: u64,
    /// LU factorizations.
    pub lu_factorizations: u64,
    /// Smallest accepted step.
    pub min_step: f64,
    /// Largest accepted step.
    pub max_step: f64,
}

pub use crate::dense_lu::{lu_factor, lu_solve_transposed, transpose_in_place};

/// Receives the solution at each output time (dense output).
pub trait Observer {
    /// Called with `t` and `x(t)` for every output time, in order.
    fn observe(&mut self, t: f64, x: &[f64]) -> Result<(), SimError>;
    /// Called after every accepted step with its end point (before the output times it
    /// covers are observed); an error stops the run there. Default: nothing.
    fn accepted(&mut self, _t: f64, _x: &[f64]) -> Result<(), SimError> {
        Ok(())
    }
}

fn hermite(
    t0: f64,
    h: f64,
    y0: &[f64],
    f0: &[f64],
    y1: &[f64],
    f1: &[f64],
    t: f64,
    out: &mut [f64],
) {
    let s = (t - t0) / h;
    let h00 = (1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s);
    let h10 = s * (1.0 - s) * (1.0 - s);
    let h01 = s * s * (3.0 - 2.0 * s);
    let h11 = s * s * (s - 1.0);
    for i in 0..out.len() {
        out[i] = h00 * y0[i] + h10 * h * f0[i] + h01 * y1[i] + h11 * h * f1[i];
    }
}

fn check_finite(t: f64, x: &[f64]) -> Result<(), SimError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(SimError::NonFinite { time: t, index }),
        None => Ok(()),
    }
}

/// Working memory of the integrators (kept outside the step loop so it never allocates),
/// sized for a system of `n` states with `s` stiff ones.
pub struct Workspace {
    n: usize,
    s: usize,
    y: Vec<f64>,
    y1: Vec<f64>,
    f0: Vec<f64>,
    f1: Vec<f64>,
    ys: Vec<f64>,
    fs: Vec<f64>,
    u: Vec<Vec<f64>>,
    /// `∂f/∂t` (central difference; Rodas4 only).
    ft: Vec<f64>,
    err: Vec<f64>,
    out: Vec<f64>,
    diag: Vec<f64>,
    /// `1 / (1/(hγ) − diag)` of the slow linear states, for the current step.
    diag_inv: Vec<f64>,
    /// Row-major `s×s`.
    stiff: Vec<f64>,
    /// `I/(hγ) − J`, then its LU factors, transposed (for `lu_solve_transposed`).
    w: Vec<f64>,
    piv: Vec<usize>,
    /// Why the last rejected attempt failed, when a kernel refused a stage state.
    stage_error: Option<SimError>,
    /// Whether the last factorization succeeded.
    lu_ok: bool,
    /// `h / h_lu`: rescaling of solutions when the LU of another step size is reused.
    lu_scale: f64,
    /// Radau IIA's stages and factorisations.
    radau: radau::RadauWorkspace,
}

impl Workspace {
    /// A zeroed workspace for `n` states of which the first `s` are stiff.
    pub fn new(n: usize, s: usize) -> Workspace {
        let v = || vec![0.0; n];
        Workspace {
            n,
            s,
            y: v(),
            y1: v(),
            f0: v(),
            f1: v(),
            ys: v(),
            fs: v(),
            u: (0..MAX_STAGES).map(|_| v()).collect(),
            ft: v(),
            err: v(),
            out: v(),
            diag: v(),
            diag_inv: v(),
            stiff: vec![0.0; s * s],
            w: vec![0.0; s * s],
            piv: vec![0; s],
            stage_error: None,
            lu_ok: false,
            lu_scale: 1.0,
            radau: radau::RadauWorkspace::new(n, s),
        }
    }

    /// A workspace sized for `sys`.
    pub fn for_system(sys: &impl StiffSystem) -> Workspace {
        let (n, s) = sys.dims();
        Workspace::new(n, s)
    }
}

/// Output times `t0 + k·dt` up to `t_end` (the last one clamped to `t_end`).
fn output_time(t0: f64, dt: f64, k: u64, t_end: f64) -> f64 {
    (t0 + k as f64 * dt).min(t_end)
}

/// A deterministic limit on the work of one run (scenario fields
/// `integrator.max_steps` and `integrator.max_rhs_evaluations`; a sweep plan sets them
/// for every sample in `[scenario.integrator]`). Unlike a wall-time limit it stops a run
/// at the same point on any machine, so a sweep's table stays the same bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct WorkBudget {
    /// Most attempted steps (accepted and rejected).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<u64>,
    /// Most right-hand-side evaluations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_rhs_evaluations: Option<u64>,
}

impl WorkBudget {
    /// No limit.
    pub const UNLIMITED: WorkBudget = WorkBudget {
        max_steps: None,
        max_rhs_evaluations: None,
    };

    /// Whether neither limit is set.
    pub fn is_unlimited(&self) -> bool {
        *self == Self::UNLIMITED
    }

    /// `Err` once the work done so far (`stats`, at time `t`) has reached a limit.
    fn check(&self, t: f64, stats: &Stats) -> Result<(), SimError> {
        let steps = stats.steps_accepted + stats.steps_rejected;
        let over = |used: u64, limit: Option<u64>, field: &'static str| match limit {
            Some(l) if used >= l => Err(SimError::WorkBudgetExceeded {
                time: t,
                field,
                limit: l,
            }),
            _ => Ok(()),
        };
        over(steps, self.max_steps, "integrator.max_steps")?;
        over(
            stats.rhs_evaluations,
            self.max_rhs_evaluations,
            "integrator.max_rhs_evaluations",
        )
    }
}

/// Integrate from `t0` to `t_end`, reporting every `dt_out` to `obs`, within `budget`.
#[allow(clippy::too_many_arguments)]
pub fn integrate(
    sys: &mut impl StiffSystem,
    method: Method,
    budget: WorkBudget,
    t0: f64,
    t_end: f64,
    x0: &[f64],
    dt_out: f64,
    obs: &mut impl Observer,
    ws: &mut Workspace,
) -> Result<Stats, SimError> {
    let (n, s) = sys.dims();
    if (ws.n, ws.s) != (n, s) || x0.len() != n || s > n {
        return Err(SimError::Io {
            path: "(integrator)".into(),
            message: format!(
                "workspace for {} states ({} stiff) and an initial state of {} entries do not fit a system of {n} states ({s} stiff)",
                ws.n,
                ws.s,
                x0.len()
            ),
        });
    }
    let (h0, max_step) = match method {
        Method::Rk4 { step } => (step, step),
        Method::Radau5 { rtol, max_step, .. } | Method::Rosenbrock { rtol, max_step, .. } => (
            (rtol.powf(1.0 / 3.0) * 0.01).min(max_step).min(1e-3),
            max_step,
        ),
    };
    let span = Span {
        t0,
        t_end,
        dt_out,
        h0,
        max_step,
        budget,
    };
    match method {
        Method::Rk4 { step } => drive(sys, &mut Rk4 { step }, &span, x0, obs, ws),
        Method::Radau5 { rtol, atol, .. } => {
            let mut radau = Radau {
                rtol,
                atol,
                control: RadauControl::default(),
            };
            drive(sys, &mut radau, &span, x0, obs, ws)
        }
        Method::Rosenbrock {
            rtol,
            atol,
            jacobian_refresh,
            scheme,
            ..
        } => {
            let w_method = scheme.is_w_method();
            let mut ros = Rosenbrock {
                tab: Tableau::of(scheme),
                rtol,
                atol,
                w_method,
                refresh: if w_method { jacobian_refresh.max(1) } else { 1 },
                jac_age: u32::MAX,
                lu_step: f64::NAN,
            };
            drive(sys, &mut ros, &span, x0, obs, ws)
        }
    }
}

/// The interval of a run, its output spacing, the first and largest step, and the work
/// it may take.
struct Span {
    t0: f64,
    t_end: f64,
    dt_out: f64,
    h0: f64,
    max_step: f64,
    budget: WorkBudget,
}

/// What one attempted step did, with the step to try next.
enum Attempt {
    /// `ws.y1` holds the solution at `t + step`.
    Accepted { next: f64 },
    /// The error was too large (or the stages failed): retry from `t`.
    Rejected { next: f64 },
}

/// One integration method: attempt a step of size `step` from `(t, ws.y, ws.f0)` into
/// `ws.y1`. The driver ([`drive`]) owns time, breakpoints and output.
trait Stepper {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError>;

    /// A new smooth piece starts (the start of a run, or a breakpoint where `f` jumps):
    /// forget what depends on the last one.
    fn restart(&mut self, _ws: &mut Workspace) {}
}

/// The step loop every method shares: steps end on breakpoints and on `t_end`, accepted
/// steps are checked finite and observed, output times between them are interpolated
/// (cubic Hermite), and at a breakpoint the next piece starts afresh.
fn drive<S: StiffSystem, M: Stepper>(
    sys: &mut S,
    stepper: &mut M,
    span: &Span,
    x0: &[f64],
    obs: &mut impl Observer,
    ws: &mut Workspace,
) -> Result<Stats, SimError> {
    let Span {
        t0,
        t_end,
        dt_out,
        h0,
        max_step,
        budget,
    } = *span;
    let mut stats = Stats {
        min_step: f64::INFINITY,
        ..Stats::default()
    };
    let n_out = ((t_end - t0) / dt_out - 1e-9).ceil().max(0.0) as u64;
    ws.y.copy_from_slice(x0);
    check_finite(t0, &ws.y)?;
    obs.observe(t0, &ws.y)?;
    let mut next_out = 1u64;
    let mut t = t0;
    let mut h = h0;
    // the first step of the current piece is still to be taken, and the size of the
    // step proposed after the last piece's first
    let (mut piece_start, mut first_step) = (true, h0);
    // nothing of an earlier run in the same workspace carries over
    stepper.restart(ws);
    sys.enter_piece(t);
    sys.rhs(t, &ws.y, &mut ws.f0)?;
    stats.rhs_evaluations += 1;
    while t < t_end {
        budget.check(t, &stats)?;
        // a step ends on the end of the run or of the current smooth piece
        let breakpoint = sys.next_breakpoint();
        let stop = if breakpoint > t {
            t_end.min(breakpoint)
        } else {
            t_end
        };
        let remaining = stop - t;
        let mut step = h.min(remaining).min(max_step);
        if remaining - step < 1e-12 * remaining.max(1.0) {
            step = remaining;
        } else if stop < t_end {
            // land on the breakpoint in equal steps rather than with a short last one
            step = remaining / (remaining / step).ceil();
        }
        match stepper.attempt(sys, t, step, ws, &mut stats)? {
            Attempt::Rejected { next } => {
                h = next;
                continue;
            }
            Attempt::Accepted { next } => {
                h = next;
                if piece_start {
                    // what the first step of this piece allows is the best guess for
                    // the first step of the next (a jump of the same kind)
                    first_step = next;
                    piece_start = false;
                }
            }
        }
        let t1 = if step == remaining { stop } else { t + step };
        if step != remaining && step < 1e-12 * (1.0 + t.abs()) {
            // accepted, but only because the step shrank to nothing: the solution runs off
            return Err(SimError::StepSizeTooSmall { time: t, step });
        }
        check_finite(t1, &ws.y1)?;
        sys.rhs(t1, &ws.y1, &mut ws.f1)?;
        stats.rhs_evaluations += 1;
        stats.steps_accepted += 1;
        stats.min_step = stats.min_step.min(step);
        stats.max_step = stats.max_step.max(step);
        obs.accepted(t1, &ws.y1)?;
        while next_out <= n_out {
            let to = output_time(t0, dt_out, next_out, t_end);
            if to > t1 + 1e-12 * t1.abs().max(1.0) {
                break;
            }
            if (to - t1).abs() <= 1e-12 * t1.abs().max(1.0) {
                ws.out.copy_from_slice(&ws.y1);
            } else {
                let (y0, f0, y1, f1) = (&ws.y, &ws.f0, &ws.y1, &ws.f1);
                hermite(t, step, y0, f0, y1, f1, to, &mut ws.out);
            }
            obs.observe(to, &ws.out)?;
            next_out += 1;
        }
        t = t1;
        ws.stage_error = None;
        std::mem::swap(&mut ws.y, &mut ws.y1);
        std::mem::swap(&mut ws.f0, &mut ws.f1);
        if t == stop && t < t_end {
            // f jumps here: the next step starts from f of the new piece
            sys.enter_piece(t);
            stepper.restart(ws);
            sys.rhs(t, &ws.y, &mut ws.f0)?;
            stats.rhs_evaluations += 1;
            h = first_step;
            piece_start = true;
        }
    }
    if stats.min_step == f64::INFINITY {
        stats.min_step = 0.0;
    }
    Ok(stats)
}

/// The step after a rejected attempt of size `step` with scaled error `err` (`safety ·
/// err^(−1/order)`, within [0.1, 0.9]; `∞`, an attempt that failed outright, retries at
/// `fallback · step`). A step collapsed below `1e-12 (1 + |t|)` ends the run, naming the
/// kernel that refused the stages when one did (e.g. θ at the singular margin).
fn retry_step(
    step: f64,
    err: f64,
    safety: f64,
    order: f64,
    fallback: f64,
    t: f64,
    stage_error: &mut Option<SimError>,
) -> Result<f64, SimError> {
    let factor = if err.is_finite() {
        (safety * err.powf(-1.0 / order)).clamp(0.1, 0.9)
    } else {
        fallback
    };
    let h = step * factor;
    if h < 1e-12 * (1.0 + t.abs()) {
        return Err(stage_error
            .take()
            .unwrap_or(SimError::StepSizeTooSmall { time: t, step: h }));
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stiff linear test problem: y' = -1000 (y - cos t) - sin t, y = cos t.
    struct Stiff;
    impl StiffSystem for Stiff {
        fn dims(&self) -> (usize, usize) {
            (2, 1)
        }
        fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), SimError> {
            dx[0] = -1000.0 * (x[0] - t.cos()) - t.sin();
            dx[1] = -0.5 * x[1];
            Ok(())
        }
        fn jacobian(
            &mut self,
            _t: f64,
            _x: &[f64],
            s: &mut [f64],
            d: &mut [f64],
        ) -> Result<(), SimError> {
            s[0] = -1000.0;
            d[1] = -0.5;
            Ok(())
        }
    }
    struct Last(f64, [f64; 2]);
    impl Observer for Last {
        fn observe(&mut self, t: f64, x: &[f64]) -> Result<(), SimError> {
            self.0 = t;
            self.1.copy_from_slice(x);
            Ok(())
        }
    }
    use crate::test_problems::{Known, error_at};

    #[test]
    fn rosenbrock_solves_a_stiff_problem_accurately_with_few_steps() {
        let mut ws = Workspace::for_system(&Stiff);
        let mut obs = Last(0.0, [0.0; 2]);
        let m = Method::Rosenbrock {
            rtol: 1e-8,
            atol: 1e-10,
            max_step: 1.0,
            jacobian_refresh: 1,
            scheme: Scheme::Ros34pw2,
        };
        let st = integrate(
            &mut Stiff,
            m,
            WorkBudget::UNLIMITED,
            0.0,
            10.0,
            &[1.0, 1.0],
            0.5,
            &mut obs,
            &mut ws,
        )
        .unwrap();
        assert_eq!(obs.0, 10.0);
        assert!((obs.1[0] - 10f64.cos()).abs() < 1e-7, "{}", obs.1[0]);
        assert!((obs.1[1] - (-5.0f64).exp()).abs() < 1e-7);
        assert!(st.steps_accepted < 2000, "{st:?}");
        // RK4 at a step above its stability limit (2.8/1000) blows up: detected, not written.
        let r = integrate(
            &mut Stiff,
            Method::Rk4 { step: 0.01 },
            WorkBudget::UNLIMITED,
            0.0,
            10.0,
            &[1.0, 1.0],
            0.5,
            &mut obs,
            &mut ws,
        );
        assert!(matches!(r, Err(SimError::NonFinite { .. })), "{r:?}");
        // a workspace of another size is an error, not a panic
        let mut small = Workspace::new(1, 1);
        assert!(
            integrate(
                &mut Stiff,
                m,
                WorkBudget::UNLIMITED,
                0.0,
                1.0,
                &[1.0, 1.0],
                0.5,
                &mut obs,
                &mut small
            )
            .is_err()
        );
    }

    #[test]
    fn a_work_budget_stops_the_run_where_it_runs_out() {
        let mut ws = Workspace::for_system(&Stiff);
        let mut obs = Last(0.0, [0.0; 2]);
        let m = Method::Radau5 {
            rtol: 1e-8,
            atol: 1e-8,
            max_step: 1.0,
        };
        let run = |budget: WorkBudget, obs: &mut Last, ws: &mut Workspace| {
            integrate(&mut Stiff, m, budget, 0.0, 10.0, &[1.0, 1.0], 0.5, obs, ws)
        };
        let unlimited = run(WorkBudget::UNLIMITED, &mut obs, &mut ws).unwrap();
        let steps = unlimited.steps_accepted + unlimited.steps_rejected;
        // a budget of exactly the work needed is enough; one step less is not
        let exact = WorkBudget {
            max_steps: Some(steps + 1),
            max_rhs_evaluations: None,
        };
        assert_eq!(run(exact, &mut obs, &mut ws).unwrap(), unlimited);
        let short = WorkBudget {
            max_steps: Some(steps / 2),
            max_rhs_evaluations: None,
        };
        match run(short, &mut obs, &mut ws) {
            Err(SimError::WorkBudgetExceeded { time, field, limit }) => {
                assert!(time > 0.0 && time < 10.0, "{time}");
                assert_eq!((field, limit), ("integrator.max_steps", steps / 2));
            }
            other => panic!("{other:?}"),
        }
        // the same budget stops at the same time: deterministic
        let again = run(short, &mut obs, &mut ws).unwrap_err();
        assert_eq!(again, run(short, &mut obs, &mut ws).unwrap_err());
        let rhs = WorkBudget {
            max_steps: None,
            max_rhs_evaluations: Some(unlimited.rhs_evaluations / 3),
        };
        let e = run(rhs, &mut obs, &mut ws).unwrap_err();
        assert!(
            e.to_string()
                .contains("`integrator.max_rhs_evaluations` = "),
            "{e}"
        );
    }

    /// Global error at t = 2 with fixed steps h (tolerances so loose that no step is
    /// rejected and every step is `max_step`).
    fn global_error(scheme: Scheme, sys: &mut Known, h: f64, refresh: u32) -> f64 {
        let mut ws = Workspace::for_system(sys);
        let mut obs = Last(0.0, [0.0; 2]);
        let m = Method::Rosenbrock {
            rtol: 1e9,
            atol: 1e9,
            max_step: h,
            jacobian_refresh: refresh,
            scheme,
        };
        let budget = WorkBudget::UNLIMITED;
        integrate(
            sys,
            m,
            budget,
            0.0,
            2.0,
            &[0.0, 0.0],
            2.0,
            &mut obs,
            &mut ws,
        )
        .unwrap();
        assert_eq!(obs.0, 2.0);
        error_at(2.0, &obs.1)
    }

    /// The measured order over h = 0.04 … 0.005.
    fn order(scheme: Scheme, jac_factor: f64, coupled: bool, refresh: u32) -> f64 {
        let pts: Vec<(f64, f64)> = [0.04, 0.02, 0.01, 0.005]
            .iter()
            .map(|&h| {
                let mut sys = Known {
                    lambda: -2.0,
                    jac_factor,
                    coupled,
                };
                (h, global_error(scheme, &mut sys, h, refresh))
            })
            .collect();
        crate::test_problems::order(&pts)
    }

    #[test]
    fn measured_orders_are_the_nominal_ones() {
        // exact Jacobian
        let ros = order(Scheme::Ros34pw2, 1.0, false, 1);
        let rodas = order(Scheme::Rodas4, 1.0, false, 1);
        assert!((ros - 3.0).abs() <= 0.3, "ROS34PW2 order {ros}");
        assert!((rodas - 4.0).abs() <= 0.3, "RODAS4 order {rodas}");
        // ROS34PW2 is a W-method: a wrong (half) Jacobian, refreshed every third step,
        // with the stiff→slow coupling ignored, leaves its order at 3
        let ros_w = order(Scheme::Ros34pw2, 0.5, true, 3);
        assert!(
            (ros_w - 3.0).abs() <= 0.3,
            "ROS34PW2, approximate Jacobian: order {ros_w}"
        );
        // RODAS4 is not: the ignored coupling alone costs it its order
        let rodas_w = order(Scheme::Rodas4, 1.0, true, 1);
        assert!(rodas_w < 2.0, "RODAS4, coupling ignored: order {rodas_w}");
        eprintln!(
            "measured orders: ROS34PW2 {ros:.3} (approximate Jacobian {ros_w:.3}), RODAS4 {rodas:.3} (coupling ignored {rodas_w:.3})"
        );
    }

    #[test]
    fn methods_describe_themselves_in_words() {
        let r = Method::Radau5 {
            rtol: 1e-8,
            atol: 1e-8,
            max_step: 0.5,
        };
        assert_eq!(
            r.to_string(),
            "Radau IIA order 5 (rtol = 1e-8, atol = 1e-8, max step 0.5 s)"
        );
        let w = Method::Rosenbrock {
            rtol: 1e-9,
            atol: 1e-9,
            max_step: 0.5,
            jacobian_refresh: 2,
            scheme: Scheme::Ros34pw2,
        };
        assert_eq!(
            w.to_string(),
            "ROS34PW2 (rtol = 1e-9, atol = 1e-9, max step 0.5 s, Jacobian every 2 steps)"
        );
    }
}
