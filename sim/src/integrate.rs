//! Time integrators for the closed loops: classical RK4 (fixed step, the baseline), the
//! adaptive Rosenbrock-W method ROS34PW2 (Rang & Angermann 2005: 4 stages, order 3,
//! embedded order 2, L-stable, stiffly accurate), RODAS4 (Hairer & Wanner: 6 stages,
//! order 4, embedded 3), which needs the exact Jacobian and so wins only where the loop's
//! Jacobian is exact (the ideal loop), and Radau IIA 5 (`crate::radau`; the built-in
//! scenarios' method, measured in `benches/README.md`). Any system may end its smooth pieces at breakpoints (held
//! sensor samples), where a step ends and the next starts afresh.
//!
//! Why a W-method: the adaptive loop has 348 states, of which only `[η; v; θ̂]` (34) are
//! stiff (`K_D/m₄₄ ≈ 2000 s⁻¹`, `Γ K_θ λ_max(Z)` in the thousands); the memory `Z`, `q`
//! and the filters are slow and linear. A W-method keeps its order for *any* matrix in
//! place of the Jacobian, so we use the generated 34×34 stiff block plus the exact
//! diagonal of the slow linear states and ignore the weak slow→stiff couplings: one
//! dense 34×34 LU per step instead of a 348×348 one, with no loss of order. Steps are
//! controlled by the embedded error estimate; dense output is cubic Hermite between
//! accepted steps (using `f` at both ends, which the next step needs anyway).
//!
//! Nothing in the step loop allocates: the workspace is sized once for the system (any
//! model: the sizes are run-time values) and the LU works in place.

use crate::SimError;

pub use crate::system::StiffSystem;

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
    /// Jacobian approximation; `crate::radau`).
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

/// The Rosenbrock methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// ROS34PW2 (Rang & Angermann 2005): 4 stages, order 3, embedded 2, a W-method — its
    /// order holds for any matrix in place of the Jacobian (stale, structured, approximate).
    Ros34pw2,
    /// RODAS4 (Hairer & Wanner, `rodas.f`): 6 stages, order 4, embedded 3, stiffly
    /// accurate, L-stable. Not a W-method: its order needs the exact Jacobian and `∂f/∂t`
    /// (a central difference here), so the Jacobian is evaluated and factored every step;
    /// with the structured approximation of the adaptive loop its order drops.
    Rodas4,
}

impl Scheme {
    /// Whether the order holds for an approximate Jacobian.
    pub fn is_w_method(self) -> bool {
        matches!(self, Scheme::Ros34pw2)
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

/// ROS34PW2 in the Hairer–Wanner form (α, γ, b, b̂).
const GAMMA: f64 = 0.435_866_521_508_459;
const ALPHA: [[f64; 4]; 4] = [
    [0.0, 0.0, 0.0, 0.0],
    [0.871_733_043_016_918, 0.0, 0.0, 0.0],
    [0.844_570_600_153_694_2, -0.112_990_642_364_841_85, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
];
const GAMMA_OFF: [[f64; 4]; 4] = [
    [0.0, 0.0, 0.0, 0.0],
    [-0.871_733_043_016_918, 0.0, 0.0, 0.0],
    [
        -0.903_380_570_130_440_8,
        0.054_180_672_388_095_326,
        0.0,
        0.0,
    ],
    [
        0.242_123_807_060_953_46,
        -1.223_250_583_904_514_7,
        0.545_260_255_335_102_1,
        0.0,
    ],
];
const B: [f64; 4] = [
    0.242_123_807_060_953_46,
    -1.223_250_583_904_514_7,
    1.545_260_255_335_102,
    GAMMA,
];
const B_HAT: [f64; 4] = [
    0.378_109_031_458_193_7,
    -0.096_042_292_212_423_18,
    0.5,
    0.217_933_260_754_229_5,
];

/// Most stages of a tableau.
pub const MAX_STAGES: usize = 6;

/// A Rosenbrock method in transformed variables `uᵢ = Σⱼ γᵢⱼ kⱼ`, which avoids
/// products with the Jacobian: `(I/(hγ) − W) uᵢ = f(t + αᵢh, y + Σ aᵢⱼ uⱼ) + Σ cᵢⱼ uⱼ / h
/// + h dᵢ ∂f/∂t`, `y₁ = y + Σ mᵢ uᵢ`, error `Σ eᵢ uᵢ`.
#[derive(Clone, Copy, Debug)]
pub struct Tableau {
    /// Number of stages.
    pub stages: usize,
    /// `γ`.
    pub gamma: f64,
    /// `A = α Γ⁻¹` (strictly lower).
    pub a: [[f64; MAX_STAGES]; MAX_STAGES],
    /// `C = −Γ⁻¹` off the diagonal (strictly lower).
    pub c: [[f64; MAX_STAGES]; MAX_STAGES],
    /// `m = bᵀ Γ⁻¹`.
    pub m: [f64; MAX_STAGES],
    /// `e = (b − b̂)ᵀ Γ⁻¹`.
    pub e: [f64; MAX_STAGES],
    /// Stage times `αᵢ = Σⱼ αᵢⱼ`.
    pub alpha: [f64; MAX_STAGES],
    /// `dᵢ = Σⱼ γᵢⱼ`, the weights of `∂f/∂t` (zero for a W-method, which treats `t` as
    /// a state whose Jacobian column is approximated by zero).
    pub d: [f64; MAX_STAGES],
    /// Order of the embedded solution plus one: the error is `O(h^q)`.
    pub error_order: f64,
}

impl Tableau {
    /// The tableau of `scheme`.
    pub fn of(scheme: Scheme) -> Tableau {
        match scheme {
            Scheme::Ros34pw2 => Tableau::ros34pw2(),
            Scheme::Rodas4 => Tableau::rodas4(),
        }
    }

    /// ROS34PW2, transformed.
    pub fn ros34pw2() -> Tableau {
        let mut g = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                g[i][j] = if i == j { GAMMA } else { GAMMA_OFF[i][j] };
            }
        }
        // inverse of the lower-triangular Γ
        let mut gi = [[0.0; 4]; 4];
        for col in 0..4 {
            for i in 0..4 {
                let rhs = if i == col { 1.0 } else { 0.0 };
                let s: f64 = (0..i).map(|k| g[i][k] * gi[k][col]).sum();
                gi[i][col] = (rhs - s) / g[i][i];
            }
        }
        let mut t = Tableau {
            stages: 4,
            gamma: GAMMA,
            a: [[0.0; MAX_STAGES]; MAX_STAGES],
            c: [[0.0; MAX_STAGES]; MAX_STAGES],
            m: [0.0; MAX_STAGES],
            e: [0.0; MAX_STAGES],
            alpha: [0.0; MAX_STAGES],
            d: [0.0; MAX_STAGES],
            error_order: 3.0,
        };
        for i in 0..4 {
            t.alpha[i] = ALPHA[i].iter().sum();
            for j in 0..i {
                t.a[i][j] = (0..4).map(|k| ALPHA[i][k] * gi[k][j]).sum();
                t.c[i][j] = -gi[i][j];
            }
            t.m[i] = (0..4).map(|k| B[k] * gi[k][i]).sum();
            t.e[i] = (0..4).map(|k| (B[k] - B_HAT[k]) * gi[k][i]).sum();
        }
        t
    }

    /// RODAS4 (Hairer & Wanner, *Solving ODEs II*, §VI.4; the coefficients of `rodas.f`,
    /// `METH = 1`), already in transformed form. Stiffly accurate: stage 6's input is the
    /// embedded solution and `u₆` the error.
    #[allow(clippy::excessive_precision)]
    pub fn rodas4() -> Tableau {
        let mut t = Tableau {
            stages: 6,
            gamma: 0.25,
            a: [[0.0; MAX_STAGES]; MAX_STAGES],
            c: [[0.0; MAX_STAGES]; MAX_STAGES],
            m: [0.0; MAX_STAGES],
            e: [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            alpha: [0.0, 0.386, 0.21, 0.63, 1.0, 1.0],
            d: [0.25, -0.1043, 0.1035, -0.3620000000000023e-01, 0.0, 0.0],
            error_order: 4.0,
        };
        let a5 = [
            0.1221224509226641e+01,
            0.6019134481288629e+01,
            0.1253708332932087e+02,
            -0.6878860361058950e+00,
        ];
        t.a[1][0] = 0.1544000000000000e+01;
        t.a[2][..2].copy_from_slice(&[0.9466785280815826e+00, 0.2557011698983284e+00]);
        t.a[3][..3].copy_from_slice(&[
            0.3314825187068521e+01,
            0.2896124015972201e+01,
            0.9986419139977817e+00,
        ]);
        t.a[4][..4].copy_from_slice(&a5);
        t.a[5][..4].copy_from_slice(&a5);
        t.a[5][4] = 1.0;
        t.c[1][0] = -0.5668800000000000e+01;
        t.c[2][..2].copy_from_slice(&[-0.2430093356833875e+01, -0.2063599157091915e+00]);
        t.c[3][..3].copy_from_slice(&[
            -0.1073529058151375e+00,
            -0.9594562251023355e+01,
            -0.2047028614809616e+02,
        ]);
        t.c[4][..4].copy_from_slice(&[
            0.7496443313967647e+01,
            -0.1024680431464352e+02,
            -0.3399990352819905e+02,
            0.1170890893206160e+02,
        ]);
        t.c[5][..5].copy_from_slice(&[
            0.8083246795921522e+01,
            -0.7981132988064893e+01,
            -0.3152159432874371e+02,
            0.1631930543123136e+02,
            -0.6058818238834054e+01,
        ]);
        t.m[..4].copy_from_slice(&a5);
        t.m[4] = 1.0;
        t.m[5] = 1.0;
        t
    }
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
    radau: crate::radau::RadauWorkspace,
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
            radau: crate::radau::RadauWorkspace::new(n, s),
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

    /// `f` jumps at `t` (a breakpoint): forget what depends on the old piece.
    fn restart(&mut self, _ws: &mut Workspace) {}
}

/// Classical RK4 with a fixed step.
struct Rk4 {
    step: f64,
}

impl Stepper for Rk4 {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError> {
        rk4_step(sys, t, step, ws)?;
        stats.rhs_evaluations += 4;
        Ok(Attempt::Accepted { next: self.step })
    }
}

/// Radau IIA of order 5 ([`crate::radau`]) with radau5.f's step and Jacobian control.
struct Radau {
    rtol: f64,
    atol: f64,
    control: RadauControl,
}

impl Stepper for Radau {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError> {
        if self.control.need_jacobian {
            sys.jacobian(t, &ws.y, &mut ws.stiff, &mut ws.diag)?;
            stats.jacobian_evaluations += 1;
            ws.radau.new_jacobian();
            self.control.need_jacobian = false;
            self.control.fresh = true;
        }
        let factored = ws.radau.factorizations;
        let err = crate::radau::radau_step(
            sys,
            &mut ws.radau,
            t,
            step,
            &ws.y,
            &ws.f0,
            &ws.stiff,
            &ws.diag,
            self.rtol,
            self.atol,
            &mut ws.y1,
            &mut stats.rhs_evaluations,
            &mut ws.stage_error,
            self.control.first || self.control.rejected,
        )?;
        stats.lu_factorizations += 2 * (ws.radau.factorizations - factored);
        // radau5.f's safety factor: smaller after many Newton iterations
        let iters = ws.radau.last_iterations as f64;
        let safe = (0.9 * 15.0 / (iters + 15.0)).min(0.9);
        if !err.is_finite() || err > 1.0 {
            stats.steps_rejected += 1;
            self.control.rejected = true;
            // a Jacobian kept from earlier steps is renewed; a fresh one is only
            // refactored for the smaller step
            self.control.need_jacobian |= !self.control.fresh;
            // an outright failure is the Newton iteration not converging
            return Ok(Attempt::Rejected {
                next: retry_step(step, err, safe, 4.0, 0.5, t, &mut ws.stage_error)?,
            });
        }
        ws.radau.accept(step);
        self.control.first = false;
        let grow = if self.control.rejected { 1.0 } else { 5.0 };
        let next = self.control.next_step(
            step,
            (safe * err.powf(-0.25)).clamp(0.2, grow),
            ws.radau.last_theta,
        );
        self.control.rejected = false;
        Ok(Attempt::Accepted { next })
    }

    fn restart(&mut self, ws: &mut Workspace) {
        ws.radau.restart();
        self.control.first = true;
    }
}

/// The Rosenbrock methods (ROS34PW2, a W-method, and RODAS4). W-method: the Jacobian may
/// be stale, so it is refreshed every few steps (scenario field
/// `integrator.jacobian_refresh`, default 2), and the LU of I/(hγ) − W is reused while
/// the step size stays the same (small increases are held back so that it does).
struct Rosenbrock {
    tab: Tableau,
    rtol: f64,
    atol: f64,
    w_method: bool,
    /// Steps between Jacobian evaluations (1 for RODAS4).
    refresh: u32,
    jac_age: u32,
    /// The step the current LU was factored for (`NaN`: none).
    lu_step: f64,
}

impl Stepper for Rosenbrock {
    fn attempt<S: StiffSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        step: f64,
        ws: &mut Workspace,
        stats: &mut Stats,
    ) -> Result<Attempt, SimError> {
        if self.jac_age >= self.refresh {
            sys.jacobian(t, &ws.y, &mut ws.stiff, &mut ws.diag)?;
            stats.jacobian_evaluations += 1;
            self.jac_age = 0;
            self.lu_step = f64::NAN;
            if !self.w_method {
                time_derivative(sys, t, ws)?;
                stats.rhs_evaluations += 2;
            }
        }
        // W-method: an LU of I/(h'γ) − J also serves step h as I/(hγ) − (h'/h)J
        // (rescaled solutions), so it is refactored only when h drifts by > 30 %.
        let refactor = !(self.w_method
            && self.lu_step.is_finite()
            && (step / self.lu_step - 1.0).abs() <= 0.3);
        ws.lu_scale = if refactor { 1.0 } else { step / self.lu_step };
        let err = ros_step(
            sys, &self.tab, t, step, self.rtol, self.atol, ws, stats, refactor,
        )?;
        self.lu_step = if refactor && ws.lu_ok {
            step
        } else if refactor {
            f64::NAN
        } else {
            self.lu_step
        };
        if !err.is_finite() || err > 1.0 {
            stats.steps_rejected += 1;
            // retry with a fresh Jacobian
            self.jac_age = u32::MAX;
            return Ok(Attempt::Rejected {
                next: retry_step(
                    step,
                    err,
                    0.9,
                    self.tab.error_order,
                    0.1,
                    t,
                    &mut ws.stage_error,
                )?,
            });
        }
        let factor = if err > 0.0 {
            (0.9 * err.powf(-1.0 / self.tab.error_order)).clamp(0.2, 5.0)
        } else {
            5.0
        };
        let next = if (1.0..=1.3).contains(&factor) {
            step
        } else {
            step * factor
        };
        self.jac_age = self.jac_age.saturating_add(1);
        Ok(Attempt::Accepted { next })
    }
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

/// Radau IIA's reuse of the Jacobian and of the factorisations between steps (radau5.f):
/// the Jacobian is kept while the simplified Newton iteration contracts fast
/// (θ ≤ [`RadauControl::THETA_KEEP`]), and then also the step, and with it the LU, when
/// the new step would be within `[1, 1.2]` times the old. The order is that of the
/// collocation method whatever Jacobian the Newton iteration uses (it only changes how
/// fast the iteration converges).
struct RadauControl {
    need_jacobian: bool,
    /// The Jacobian was computed at the start of the current step.
    fresh: bool,
    /// The last attempt was rejected: no growth on the next step.
    rejected: bool,
    /// No step accepted yet in this piece (the start of the run, or a breakpoint).
    first: bool,
}

impl Default for RadauControl {
    fn default() -> Self {
        RadauControl {
            need_jacobian: true,
            fresh: false,
            rejected: false,
            first: true,
        }
    }
}

impl RadauControl {
    /// radau5.f's `THET`.
    const THETA_KEEP: f64 = 0.1;

    /// The step after an accepted step of size `step`, whose error proposed `factor`, and
    /// whether the next step needs a new Jacobian.
    fn next_step(&mut self, step: f64, factor: f64, theta: f64) -> f64 {
        self.fresh = false;
        if theta > Self::THETA_KEEP {
            self.need_jacobian = true;
            return step * factor;
        }
        if (1.0..=1.2).contains(&factor) {
            step
        } else {
            step * factor
        }
    }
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

fn rk4_step(
    sys: &mut impl StiffSystem,
    t: f64,
    h: f64,
    ws: &mut Workspace,
) -> Result<(), SimError> {
    let n = ws.n;
    // k1 = f0 (already known)
    for i in 0..n {
        ws.ys[i] = ws.y[i] + 0.5 * h * ws.f0[i];
    }
    sys.rhs(t + 0.5 * h, &ws.ys, &mut ws.u[1])?;
    for i in 0..n {
        ws.ys[i] = ws.y[i] + 0.5 * h * ws.u[1][i];
    }
    sys.rhs(t + 0.5 * h, &ws.ys, &mut ws.u[2])?;
    for i in 0..n {
        ws.ys[i] = ws.y[i] + h * ws.u[2][i];
    }
    sys.rhs(t + h, &ws.ys, &mut ws.u[3])?;
    for i in 0..n {
        ws.y1[i] =
            ws.y[i] + h / 6.0 * (ws.f0[i] + 2.0 * ws.u[1][i] + 2.0 * ws.u[2][i] + ws.u[3][i]);
    }
    Ok(())
}

/// One ROS34PW2 attempt; returns the scaled error norm.
#[allow(clippy::too_many_arguments)]
/// `∂f/∂t` at `(t, y)` into `ws.ft` by a central difference (error `O(ε^{2/3})`: a
/// forward difference's `O(√ε)` would cap the accuracy at tight tolerances); two
/// right-hand sides, `ws.ys` as scratch.
fn time_derivative(sys: &mut impl StiffSystem, t: f64, ws: &mut Workspace) -> Result<(), SimError> {
    let dt = f64::EPSILON.cbrt() * (1.0 + t.abs());
    sys.rhs(t + dt, &ws.y, &mut ws.ft)?;
    sys.rhs(t - dt, &ws.y, &mut ws.ys)?;
    for (d, b) in ws.ft.iter_mut().zip(&ws.ys) {
        *d = (*d - b) / (2.0 * dt);
    }
    Ok(())
}

fn ros_step(
    sys: &mut impl StiffSystem,
    tab: &Tableau,
    t: f64,
    h: f64,
    rtol: f64,
    atol: f64,
    ws: &mut Workspace,
    stats: &mut Stats,
    refactor: bool,
) -> Result<f64, SimError> {
    let (n, s) = (ws.n, ws.s);
    let inv_hg = 1.0 / (h * tab.gamma);
    if refactor {
        for (w, j) in ws.w.iter_mut().zip(&ws.stiff) {
            *w = -j;
        }
        for i in 0..s {
            ws.w[i * s + i] += inv_hg;
        }
        ws.lu_ok = lu_factor(&mut ws.w, s, &mut ws.piv).is_some();
        if !ws.lu_ok {
            return Ok(f64::INFINITY);
        }
        transpose_in_place(&mut ws.w, s);
        stats.lu_factorizations += 1;
    }
    // one division per slow state and step instead of one per stage
    for i in s..n {
        ws.diag_inv[i] = 1.0 / (inv_hg - ws.diag[i]);
    }
    for stage in 0..tab.stages {
        if stage == 0 {
            ws.fs.copy_from_slice(&ws.f0);
        } else {
            // y + Σ a_j u_j, one vectorisable pass per j (same order of operations)
            ws.ys.copy_from_slice(&ws.y);
            for j in 0..stage {
                let a = tab.a[stage][j];
                for (y, u) in ws.ys.iter_mut().zip(&ws.u[j]) {
                    *y += a * u;
                }
            }
            if ws.ys.iter().any(|v| !v.is_finite()) {
                return Ok(f64::INFINITY);
            }
            match sys.rhs(t + tab.alpha[stage] * h, &ws.ys, &mut ws.fs) {
                Ok(()) => {}
                // A stage outside the valid region (e.g. near θ = ±π/2) is a failed attempt.
                Err(e @ SimError::Kernel { .. }) => {
                    ws.stage_error = Some(e);
                    return Ok(f64::INFINITY);
                }
                Err(e) => return Err(e),
            }
            stats.rhs_evaluations += 1;
        }
        let (done, rest) = ws.u.split_at_mut(stage);
        let ui = &mut rest[0];
        ui.copy_from_slice(&ws.fs);
        let hd = h * tab.d[stage];
        if hd != 0.0 {
            for (x, d) in ui.iter_mut().zip(&ws.ft) {
                *x += hd * d;
            }
        }
        for (j, uj) in done.iter().enumerate() {
            let c = tab.c[stage][j] / h;
            for (x, u) in ui.iter_mut().zip(uj) {
                *x += c * u;
            }
        }
        lu_solve_transposed(&ws.w, s, &ws.piv, &mut ui[..s]);
        if ws.lu_scale != 1.0 {
            for x in &mut ui[..s] {
                *x *= ws.lu_scale;
            }
        }
        for i in s..n {
            ui[i] *= ws.diag_inv[i];
        }
    }
    let mut acc = 0.0;
    for i in 0..n {
        let mut y1 = ws.y[i];
        let mut e = 0.0;
        for s in 0..tab.stages {
            y1 += tab.m[s] * ws.u[s][i];
            e += tab.e[s] * ws.u[s][i];
        }
        ws.y1[i] = y1;
        ws.err[i] = e;
        let sc = atol + rtol * ws.y[i].abs().max(y1.abs());
        acc += (e / sc) * (e / sc);
    }
    Ok((acc / n as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_problems::{Known, error_at};

    #[test]
    fn transformed_tableau_reproduces_the_original_coefficients() {
        let t = Tableau::ros34pw2();
        let mut g = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                g[i][j] = if i == j { GAMMA } else { GAMMA_OFF[i][j] };
            }
        }
        for i in 0..4 {
            for j in 0..4 {
                // A Γ = α and mᵀ Γ = bᵀ
                let ag: f64 = (0..4).map(|k| t.a[i][k] * g[k][j]).sum();
                assert!((ag - ALPHA[i][j]).abs() < 1e-14, "A Γ [{i},{j}]");
            }
            let mg: f64 = (0..4).map(|k| t.m[k] * g[k][i]).sum();
            assert!((mg - B[i]).abs() < 1e-14, "m Γ [{i}]");
        }
        // order conditions of the underlying method: Σ b = 1, Σ b̂ = 1
        assert!((B.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((B_HAT.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((t.alpha[1] - 0.871_733_043_016_918).abs() < 1e-15);
    }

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
        let unlimited = integrate(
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
        let steps = unlimited.steps_accepted + unlimited.steps_rejected;
        let run = |budget: WorkBudget, obs: &mut Last, ws: &mut Workspace| {
            integrate(&mut Stiff, m, budget, 0.0, 10.0, &[1.0, 1.0], 0.5, obs, ws)
        };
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
