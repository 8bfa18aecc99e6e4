//! Radau IIA of order 5 (three stages; Hairer & Wanner, *Solving ODEs II*, §IV.8, the
//! algorithm of `radau5.f`, with its step-size and Jacobian control at the end of this
//! file): the collocation equations are solved by a simplified
//! Newton iteration whose matrix may be any approximation of the Jacobian — an
//! approximation costs iterations, never order. So the structured W of the closed loops
//! (generated stiff block, exact diagonal of the slow linear states) serves as it does
//! for the W-method. The 3n-dimensional Newton system splits, through the eigenvectors
//! of the collocation matrix, into one real system `(γ/h − W)` and one complex system
//! `((α + iβ)/h − W)`, each solved as a small dense LU of the stiff block (the complex one
//! in real form, twice its size) plus a closed form on the slow diagonal.

use super::{Attempt, Stats, Stepper, Workspace, retry_step};
use crate::SimError;
use crate::dense_lu::{lu_factor, lu_solve_transposed, transpose_in_place};
use crate::system::StiffSystem;

const SQ6: f64 = 2.449_489_742_783_178;
/// Collocation nodes `c₁ = (4 − √6)/10`, `c₂ = (4 + √6)/10`, `c₃ = 1`.
const C1: f64 = (4.0 - SQ6) / 10.0;
const C2: f64 = (4.0 + SQ6) / 10.0;
/// Eigenvector matrix `T` of the inverse collocation matrix and its inverse (radau5.f).
#[allow(clippy::excessive_precision)]
const T: [[f64; 3]; 3] = [
    [
        9.1232394870892942792e-02,
        -0.14125529502095420843,
        -3.0029194105147424492e-02,
    ],
    [
        0.24171793270710701896,
        0.20412935229379993199,
        0.38294211275726193779,
    ],
    [0.96604818261509293619, 1.0, 0.0],
];
#[allow(clippy::excessive_precision)]
const TI: [[f64; 3]; 3] = [
    [
        4.3255798900631553510,
        0.33919925181580986954,
        0.54177053993587487119,
    ],
    [
        -4.1787185915519047273,
        -0.32768282076106238708,
        0.47662355450055045196,
    ],
    [
        -0.50287263494578687595,
        2.5719269498556054292,
        -0.59603920482822492497,
    ],
];
/// Error-estimate weights `(−13 − 7√6)/3`, `(−13 + 7√6)/3`, `−1/3`.
const DD: [f64; 3] = [
    -(13.0 + 7.0 * SQ6) / 3.0,
    (-13.0 + 7.0 * SQ6) / 3.0,
    -1.0 / 3.0,
];
/// Most Newton iterations per step (radau5.f's default), and from a cold start (no
/// previous step to extrapolate: the first step, and after a breakpoint).
const MAX_NEWTON: usize = 7;
const MAX_NEWTON_COLD: usize = 14;

/// Eigenvalues of the inverse collocation matrix: `γ` (real), `α ± iβ`.
fn eigenvalues() -> (f64, f64, f64) {
    let (c81, c9) = (81f64.cbrt(), 9f64.cbrt());
    let u1 = 30.0 / (6.0 + c81 - c9);
    let (a, b) = ((12.0 - c81 + c9) / 60.0, (c81 + c9) * 3f64.sqrt() / 60.0);
    let cno = a * a + b * b;
    (u1, a / cno, b / cno)
}

/// Working memory of the Radau steps (sized once).
pub struct RadauWorkspace {
    n: usize,
    s: usize,
    /// Eigenvalues `γ`, `α ± iβ` of the inverse collocation matrix (computed once).
    eig: (f64, f64, f64),
    /// Stage increments `zᵢ = Yᵢ − y` and their transforms `w = T⁻¹ z`.
    z: [Vec<f64>; 3],
    w: [Vec<f64>; 3],
    /// Stage right-hand sides.
    f: [Vec<f64>; 3],
    scratch: Vec<f64>,
    /// Inverse error weights `1 / (atol + rtol·|y|)`.
    scal: Vec<f64>,
    /// `γ/h − W` (stiff block, LU transposed) and its pivots.
    e1: Vec<f64>,
    p1: Vec<usize>,
    /// `[[α/h − A, −β/h], [β/h, α/h − A]]` (2s × 2s, LU transposed) and its pivots.
    e2: Vec<f64>,
    p2: Vec<usize>,
    rhs2: Vec<f64>,
    /// Newton iterations, all steps (statistics).
    pub newton_iterations: u64,
    /// Newton iterations of the last step.
    pub last_iterations: usize,
    /// Contraction rate θ of the last step's Newton iteration (radau5.f's `THETA`).
    pub last_theta: f64,
    /// Pairs of LU factorisations done (statistics).
    pub factorizations: u64,
    /// Step size the current factorisations belong to (NaN: none, or a new Jacobian).
    factored_h: f64,
    /// Stage increments of the last accepted step and its size (NaN: none usable), for
    /// the next step's starting values by extrapolating its collocation polynomial.
    z_accepted: [Vec<f64>; 3],
    h_accepted: f64,
}

impl RadauWorkspace {
    /// For `n` states, `s` of them stiff.
    pub fn new(n: usize, s: usize) -> RadauWorkspace {
        let v = || vec![0.0; n];
        RadauWorkspace {
            n,
            s,
            eig: eigenvalues(),
            z: [v(), v(), v()],
            w: [v(), v(), v()],
            f: [v(), v(), v()],
            scratch: v(),
            scal: v(),
            e1: vec![0.0; s * s],
            p1: vec![0; s],
            e2: vec![0.0; 4 * s * s],
            p2: vec![0; 2 * s],
            rhs2: vec![0.0; 2 * s],
            newton_iterations: 0,
            last_iterations: 0,
            last_theta: 0.0,
            factorizations: 0,
            factored_h: f64::NAN,
            z_accepted: [v(), v(), v()],
            h_accepted: f64::NAN,
        }
    }

    /// The step just computed was accepted: keep its stages for the next start.
    pub fn accept(&mut self, h: f64) {
        for k in 0..3 {
            self.z_accepted[k].copy_from_slice(&self.z[k]);
        }
        self.h_accepted = h;
    }

    /// The Jacobian approximation changed: the next step refactors.
    pub fn new_jacobian(&mut self) {
        self.factored_h = f64::NAN;
    }

    /// Forget the last step (the right-hand side jumps here: do not extrapolate).
    pub fn restart(&mut self) {
        self.h_accepted = f64::NAN;
    }

    /// Starting values for a step of size `h`: the last accepted step's collocation
    /// polynomial (through 0, z₁, z₂, z₃ at 0, c₁, c₂, 1) extrapolated to the new nodes,
    /// relative to the new start; zero without one (then `false`: a cold start).
    fn start(&mut self, h: f64) -> bool {
        if !self.h_accepted.is_finite() {
            for k in 0..3 {
                self.z[k].fill(0.0);
                self.w[k].fill(0.0);
            }
            return false;
        }
        let x = [0.0, C1, C2, 1.0];
        let lagrange = |k: usize, s: f64| -> f64 {
            (0..4)
                .filter(|&m| m != k)
                .map(|m| (s - x[m]) / (x[k] - x[m]))
                .product()
        };
        let r = h / self.h_accepted;
        let mut wts = [[0.0; 3]; 3];
        for (i, c) in [C1, C2, 1.0].into_iter().enumerate() {
            let s = 1.0 + c * r;
            for k in 0..3 {
                wts[i][k] = lagrange(k + 1, s);
            }
        }
        for j in 0..self.n {
            let (a1, a2, a3) = (
                self.z_accepted[0][j],
                self.z_accepted[1][j],
                self.z_accepted[2][j],
            );
            let z: [f64; 3] =
                std::array::from_fn(|i| wts[i][0] * a1 + wts[i][1] * a2 + wts[i][2] * a3 - a3);
            for i in 0..3 {
                self.z[i][j] = z[i];
                self.w[i][j] = TI[i][0] * z[0] + TI[i][1] * z[1] + TI[i][2] * z[2];
            }
        }
        true
    }

    /// Factor both iteration matrices for step `h` from the stiff block `stiff` (row
    /// major `s × s`); `false` if singular.
    fn factor(&mut self, stiff: &[f64], h: f64) -> bool {
        let (s, (g, a, b)) = (self.s, self.eig);
        let (g, a, b) = (g / h, a / h, b / h);
        for i in 0..s {
            for j in 0..s {
                let jij = stiff[i * s + j];
                let d = if i == j { 1.0 } else { 0.0 };
                self.e1[i * s + j] = g * d - jij;
                let m = 2 * s;
                self.e2[i * m + j] = a * d - jij;
                self.e2[(i + s) * m + j + s] = a * d - jij;
                self.e2[i * m + j + s] = -b * d;
                self.e2[(i + s) * m + j] = b * d;
            }
        }
        if lu_factor(&mut self.e1, s, &mut self.p1).is_none()
            || lu_factor(&mut self.e2, 2 * s, &mut self.p2).is_none()
        {
            return false;
        }
        transpose_in_place(&mut self.e1, s);
        transpose_in_place(&mut self.e2, 2 * s);
        true
    }

    /// Solve `(γ/h − W) x = r` in place (stiff block by LU, slow diagonal in closed form).
    fn solve_real(&self, x: &mut [f64], diag: &[f64], h: f64) {
        let (s, (g, _, _)) = (self.s, self.eig);
        lu_solve_transposed(&self.e1, s, &self.p1, &mut x[..s]);
        for i in s..self.n {
            x[i] /= g / h - diag[i];
        }
    }

    /// Solve `((α + iβ)/h − W)(u + iv) = r2 + i r3` in place.
    fn solve_complex(&mut self, u: &mut [f64], v: &mut [f64], diag: &[f64], h: f64) {
        let (s, (_, a, b)) = (self.s, self.eig);
        let (a, b) = (a / h, b / h);
        self.rhs2[..s].copy_from_slice(&u[..s]);
        self.rhs2[s..].copy_from_slice(&v[..s]);
        lu_solve_transposed(&self.e2, 2 * s, &self.p2, &mut self.rhs2);
        u[..s].copy_from_slice(&self.rhs2[..s]);
        v[..s].copy_from_slice(&self.rhs2[s..]);
        for i in s..self.n {
            // [[a − d, −b], [b, a − d]] [u; v] = [r2; r3]
            let (p, r2, r3) = (a - diag[i], u[i], v[i]);
            let det = p * p + b * b;
            u[i] = (p * r2 + b * r3) / det;
            v[i] = (p * r3 - b * r2) / det;
        }
    }
}

/// One Radau IIA step of size `h` from `(t, y)` with `f0 = f(t, y)` and the Jacobian
/// approximation `(stiff, diag)`. The factorisations of the last call are reused while `h`
/// is the same and [`RadauWorkspace::new_jacobian`] has not been called: a caller that
/// changes `stiff` calls it first. Returns the new state in `y1` and the scaled error norm
/// (`∞` when the Newton iteration diverges or a stage is refused — the refusal is kept in
/// `stage_error` — so the step is retried smaller). `refine`: the step is a first one
/// (start of the run or of a piece) or follows a rejection, where an estimate above 1
/// is computed again as radau5.f does.
#[allow(clippy::too_many_arguments)]
pub fn radau_step(
    sys: &mut impl StiffSystem,
    rw: &mut RadauWorkspace,
    t: f64,
    h: f64,
    y: &[f64],
    f0: &[f64],
    stiff: &[f64],
    diag: &[f64],
    rtol: f64,
    atol: f64,
    y1: &mut [f64],
    rhs_evaluations: &mut u64,
    stage_error: &mut Option<SimError>,
    refine: bool,
) -> Result<f64, SimError> {
    let n = rw.n;
    // the factorisations of the same Jacobian and step are reused (radau5.f)
    if rw.factored_h != h {
        rw.factored_h = f64::NAN;
        if !rw.factor(stiff, h) {
            return Ok(f64::INFINITY);
        }
        rw.factored_h = h;
        rw.factorizations += 1;
    }
    let (g, a, b) = rw.eig;
    let (g, a, b) = (g / h, a / h, b / h);
    for (sc, yi) in rw.scal.iter_mut().zip(y) {
        *sc = 1.0 / (atol + rtol * yi.abs());
    }
    let fnewt = (10.0 * f64::EPSILON / rtol).max(0.03f64.min(rtol.sqrt()));
    let max_newton = if rw.start(h) {
        MAX_NEWTON
    } else {
        MAX_NEWTON_COLD
    };
    let nodes = [C1, C2, 1.0];
    let (mut dyno_old, mut theta_old, mut faccon) = (0.0f64, 0.0f64, 1.0f64);
    rw.last_theta = 0.0;
    let mut converged = false;
    for newt in 0..max_newton {
        for k in 0..3 {
            for ((p, yi), zi) in rw.scratch.iter_mut().zip(y).zip(&rw.z[k]) {
                *p = yi + zi;
            }
            let tk = t + nodes[k] * h;
            if !stage_rhs(
                sys,
                tk,
                &rw.scratch,
                &mut rw.f[k],
                rhs_evaluations,
                stage_error,
            )? {
                return Ok(f64::INFINITY);
            }
        }
        transformed_residuals(&mut rw.f, &rw.w, g, a, b);
        let mut f = std::mem::take(&mut rw.f);
        rw.solve_real(&mut f[0], diag, h);
        let (f1, f23) = f.split_at_mut(2);
        rw.solve_complex(&mut f1[1], &mut f23[0], diag, h);
        rw.f = f;
        let dyno = scaled_rms(&rw.f, &rw.scal);
        rw.newton_iterations += 1;
        if newt >= 1 {
            let thq = dyno / dyno_old.max(f64::MIN_POSITIVE);
            let theta = if newt == 1 {
                thq
            } else {
                (thq * theta_old).sqrt()
            };
            theta_old = thq;
            rw.last_theta = theta;
            if theta >= 0.99 {
                return Ok(f64::INFINITY);
            }
            faccon = theta / (1.0 - theta);
        }
        dyno_old = dyno;
        apply_increments(&mut rw.w, &mut rw.z, &rw.f);
        if newt >= 1 && faccon * dyno <= fnewt {
            converged = true;
            rw.last_iterations = newt + 1;
            break;
        }
    }
    if !converged {
        return Ok(f64::INFINITY);
    }
    for i in 0..n {
        y1[i] = y[i] + rw.z[2][i];
    }
    // error estimate (radau5.f, ESTRAD): (γ/h − W)⁻¹ (f0 + Σ ddᵢ zᵢ / h)
    let mut est = std::mem::take(&mut rw.scratch);
    estimate_residual(&rw.z, f0, h, &mut est);
    rw.solve_real(&mut est, diag, h);
    let mut err = norm(&est, &rw.scal);
    if err >= 1.0 && refine {
        // radau5.f: on a first step (the start, after a breakpoint) or after a rejection
        // the estimate overstates the stiff components; estimate again from
        // f(t, y + err₁) in place of f₀ (Hairer & Wanner, §IV.8, as radau5.f's ESTRAD)
        let [perturbed, f_perturbed, _] = &mut rw.f;
        for ((p, yi), ei) in perturbed.iter_mut().zip(y).zip(&est) {
            *p = yi + ei;
        }
        if !stage_rhs(sys, t, perturbed, f_perturbed, rhs_evaluations, stage_error)? {
            rw.scratch = est;
            return Ok(f64::INFINITY);
        }
        estimate_residual(&rw.z, f_perturbed, h, &mut est);
        rw.solve_real(&mut est, diag, h);
        err = norm(&est, &rw.scal);
    }
    rw.scratch = est;
    Ok(err.max(1e-10))
}

/// `f(t, x)` into `f`, counted; `Ok(false)` when a kernel refused the stage state (θ
/// near ±π/2), kept in `stage_error`: a failed attempt, not a failed run.
fn stage_rhs(
    sys: &mut impl StiffSystem,
    t: f64,
    x: &[f64],
    f: &mut [f64],
    rhs_evaluations: &mut u64,
    stage_error: &mut Option<SimError>,
) -> Result<bool, SimError> {
    match sys.rhs(t, x, f) {
        Ok(()) => {
            *rhs_evaluations += 1;
            Ok(true)
        }
        Err(e @ SimError::Kernel { .. }) => {
            *stage_error = Some(e);
            Ok(false)
        }
        Err(e) => Err(e),
    }
}

/// The error estimate's right-hand side `f + Σ ddᵢ zᵢ / h` (radau5.f, ESTRAD) into `out`.
fn estimate_residual(z: &[Vec<f64>; 3], f: &[f64], h: f64, out: &mut [f64]) {
    for (i, o) in out.iter_mut().enumerate() {
        *o = f[i] + (DD[0] * z[0][i] + DD[1] * z[1][i] + DD[2] * z[2][i]) / h;
    }
}

/// RMS of `x` scaled by the inverse weights `inv_scal`.
fn norm(x: &[f64], inv_scal: &[f64]) -> f64 {
    let s: f64 = x.iter().zip(inv_scal).map(|(v, s)| (v * s) * (v * s)).sum();
    (s / x.len() as f64).sqrt()
}

/// RMS over the three stages of the Newton increments, scaled by `inv_scal`.
fn scaled_rms(f: &[Vec<f64>; 3], inv_scal: &[f64]) -> f64 {
    let [f0, f1, f2] = f;
    let s: f64 = f0
        .iter()
        .zip(f1)
        .zip(f2)
        .zip(inv_scal)
        .map(|(((a, b), c), s)| (a * s) * (a * s) + (b * s) * (b * s) + (c * s) * (c * s))
        .sum();
    (s / (3 * f0.len()) as f64).sqrt()
}

/// The right-hand sides of the transformed Newton system, in place of the stage values:
/// `T⁻¹ F − Λ w` with `Λ` the (real, complex-pair) eigenvalues over `h`.
fn transformed_residuals(f: &mut [Vec<f64>; 3], w: &[Vec<f64>; 3], g: f64, a: f64, b: f64) {
    let [f0, f1, f2] = f;
    let [w0, w1, w2] = w;
    for (((((f0, f1), f2), w1), w2), w3) in f0
        .iter_mut()
        .zip(f1.iter_mut())
        .zip(f2.iter_mut())
        .zip(w0)
        .zip(w1)
        .zip(w2)
    {
        let (x1, x2, x3) = (*f0, *f1, *f2);
        let t1 = TI[0][0] * x1 + TI[0][1] * x2 + TI[0][2] * x3;
        let t2 = TI[1][0] * x1 + TI[1][1] * x2 + TI[1][2] * x3;
        let t3 = TI[2][0] * x1 + TI[2][1] * x2 + TI[2][2] * x3;
        *f0 = t1 - g * w1;
        *f1 = t2 - a * w2 + b * w3;
        *f2 = t3 - a * w3 - b * w2;
    }
}

/// `w += Δw` and `z = T w` for the Newton increments `dw`.
fn apply_increments(w: &mut [Vec<f64>; 3], z: &mut [Vec<f64>; 3], dw: &[Vec<f64>; 3]) {
    let [w0, w1, w2] = w;
    let [z0, z1, z2] = z;
    let [d0, d1, d2] = dw;
    for ((((((w0, w1), w2), z0), z1), z2), ((d0, d1), d2)) in w0
        .iter_mut()
        .zip(w1.iter_mut())
        .zip(w2.iter_mut())
        .zip(z0.iter_mut())
        .zip(z1.iter_mut())
        .zip(z2.iter_mut())
        .zip(d0.iter().zip(d1).zip(d2))
    {
        let (a, b, c) = (*w0 + d0, *w1 + d1, *w2 + d2);
        (*w0, *w1, *w2) = (a, b, c);
        *z0 = T[0][0] * a + T[0][1] * b + T[0][2] * c;
        *z1 = T[1][0] * a + T[1][1] * b + T[1][2] * c;
        *z2 = T[2][0] * a + b;
    }
}

/// Radau IIA of order 5 (the step above) with radau5.f's step and Jacobian control.
pub(super) struct Radau {
    pub(super) rtol: f64,
    pub(super) atol: f64,
    pub(super) control: RadauControl,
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
        let err = radau_step(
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

/// Radau IIA's reuse of the Jacobian and of the factorisations between steps (radau5.f):
/// the Jacobian is kept while the simplified Newton iteration contracts fast
/// (θ ≤ [`RadauControl::THETA_KEEP`]), and then also the step, and with it the LU, when
/// the new step would be within `[1, 1.2]` times the old. The order is that of the
/// collocation method whatever Jacobian the Newton iteration uses (it only changes how
/// fast the iteration converges).
pub(super) struct RadauControl {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_problems::{Known, error_at};

    /// Global error at t = 2 with fixed steps `h`, the Newton iteration converged tightly.
    fn global_error(h: f64, off: bool) -> f64 {
        let mut sys = Known {
            lambda: -2.0,
            jac_factor: if off { 0.8 } else { 1.0 },
            coupled: true,
        };
        let mut rw = RadauWorkspace::new(2, 1);
        let (mut y, mut y1, mut f0) = (vec![0.0, 0.0], vec![0.0; 2], vec![0.0; 2]);
        let (mut stiff, mut diag) = (vec![0.0], vec![0.0; 2]);
        let mut evals = 0;
        let steps = (2.0 / h).round() as usize;
        for k in 0..steps {
            let t = k as f64 * h;
            sys.rhs(t, &y, &mut f0).unwrap();
            sys.jacobian(t, &y, &mut stiff, &mut diag).unwrap();
            let tol = 1e-12;
            let err = radau_step(
                &mut sys, &mut rw, t, h, &y, &f0, &stiff, &diag, tol, tol, &mut y1, &mut evals,
                &mut None, false,
            )
            .unwrap();
            assert!(err.is_finite(), "Newton failed at t = {t}");
            rw.accept(h);
            y.copy_from_slice(&y1);
        }
        error_at(2.0, &y)
    }

    fn order(off: bool) -> f64 {
        let pts: Vec<(f64, f64)> = [0.1, 0.05, 0.025, 0.0125]
            .iter()
            .map(|&h| (h, global_error(h, off)))
            .collect();
        crate::test_problems::order(&pts)
    }

    #[test]
    fn the_transformation_diagonalises_the_inverse_collocation_matrix() {
        // Radau IIA (order 5) collocation matrix, from its nodes
        let c = [C1, C2, 1.0];
        let mut a = nalgebra::Matrix3::<f64>::zeros();
        for i in 0..3 {
            for j in 0..3 {
                // ∫₀^{cᵢ} ℓⱼ(s) ds for the Lagrange basis on the nodes, by 3-point Gauss on [0, cᵢ]
                let l = |s: f64| {
                    (0..3)
                        .filter(|&m| m != j)
                        .map(|m| (s - c[m]) / (c[j] - c[m]))
                        .product::<f64>()
                };
                let (g, w) = (
                    [-(0.6f64.sqrt()), 0.0, 0.6f64.sqrt()],
                    [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0],
                );
                a[(i, j)] = (0..3)
                    .map(|q| w[q] * l(c[i] * (g[q] + 1.0) / 2.0))
                    .sum::<f64>()
                    * c[i]
                    / 2.0;
            }
        }
        let ainv = a.try_inverse().unwrap();
        let t = nalgebra::Matrix3::from_fn(|i, j| T[i][j]);
        let ti = nalgebra::Matrix3::from_fn(|i, j| TI[i][j]);
        let d = ti * ainv * t;
        let (g, al, be) = eigenvalues();
        let want = nalgebra::Matrix3::new(g, 0.0, 0.0, 0.0, al, -be, 0.0, be, al);
        assert!((d - want).abs().max() < 1e-12, "{d}");
        assert!((ti * t - nalgebra::Matrix3::identity()).abs().max() < 1e-14);
    }

    #[test]
    fn order_five_holds_with_an_approximate_jacobian() {
        let exact_stiff = order(false);
        let off = order(true);
        eprintln!(
            "Radau IIA measured order: {exact_stiff:.3} (coupling ignored), {off:.3} (and the stiff entry 20 % off)"
        );
        assert!((exact_stiff - 5.0).abs() <= 0.3, "order {exact_stiff}");
        assert!((off - 5.0).abs() <= 0.3, "order {off}");
    }
}
