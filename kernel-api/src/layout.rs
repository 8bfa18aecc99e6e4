//! The data a model's kernels come with, shared by the generator (which computes it),
//! the generated code (which embeds it as constants) and the code that runs any model:
//! the layout of the adaptive state, the structural facts the certificates rest on, the
//! actuators, and how an identifiable parameterisation's parameters combine the file's.

/// Layout of the adaptive closed-loop state vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdaptiveLayout {
    /// Number of identified parameters.
    pub n_theta: usize,
    /// Number of distinct filtered signals.
    pub n_signals: usize,
    /// Offset of `θ̂`.
    pub theta_hat: usize,
    /// Offset of `τ_f`.
    pub tau_f: usize,
    /// Offset of the velocity filter `w`.
    pub velocity_filter: usize,
    /// Offset of the signal filters.
    pub signals: usize,
    /// Offset of the packed upper triangle of `Z`.
    pub memory: usize,
    /// Offset of `q`.
    pub memory_q: usize,
    /// Total length.
    pub len: usize,
}

impl AdaptiveLayout {
    /// The layout for `n_theta` parameters and `n_signals` filtered signals:
    /// `[η; v; θ̂; τ_f; w; signals; Z (packed upper triangle); q]`.
    pub fn new(n_theta: usize, n_signals: usize) -> Self {
        let theta_hat = 12;
        let tau_f = theta_hat + n_theta;
        let velocity_filter = tau_f + 6;
        let signals = velocity_filter + 6;
        let memory = signals + n_signals;
        let memory_q = memory + n_theta * (n_theta + 1) / 2;
        let len = memory_q + n_theta;
        AdaptiveLayout {
            n_theta,
            n_signals,
            theta_hat,
            tau_f,
            velocity_filter,
            signals,
            memory,
            memory_q,
            len,
        }
    }

    /// Index of `Z[i][j]` in the packed upper triangle (row-major, `i ≤ j`).
    pub fn packed(n: usize, i: usize, j: usize) -> usize {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        i * n - i * (i + 1) / 2 + j
    }
}

/// What the generator proved about a model.
#[derive(Clone, Debug, PartialEq)]
pub struct StructuralFacts {
    /// `sym(J1)` depends on the state only through `|v_i|`, affinely (`Err`: why not).
    pub sym_ideal_affine_in_abs_v: Result<(), String>,
    /// `sym(J2)` depends on the state only through `|v_i|`, affinely (`Err`: why not).
    pub sym_adaptive_affine_in_abs_v: Result<(), String>,
    /// Every entry of `sym(J1)` and `sym(J2)` outside the diagonal blocks (η, v, θ) is
    /// structurally zero.
    pub sym_block_diagonal: bool,
    /// The θ block of `sym(J2)` is exactly `−½(K_θ Z + Z K_θ)` (diagonal `K_θ`) and no
    /// other entry depends on `Z` or `K_θ`.
    pub sym_adaptive_memory_block_exact: bool,
    /// `sym D(v)` is affine in `|v_i|` (so `D ⪰ 0` on the box follows from its vertices).
    pub damping_affine_in_abs_v: bool,
    /// `D(v)` is structurally diagonal.
    pub damping_diagonal: bool,
    /// `(j, k, c)`: regressor column `j` equals `c` times column `k` for every state.
    pub proportional_columns: Vec<(usize, usize, f64)>,
    /// Upper bounds on the 2-norms of the rows of `T⁻¹(η₂)` for every attitude, from
    /// `codegen::structure::magnitude_bound` (`|sin|, |cos| ≤ 1`); infinite when an entry is unbounded.
    pub euler_rate_inverse_row_bounds: [f64; 3],
}

/// What the generator proved about a model at build time, with the model file's
/// provenance: the constant `<model>::FACTS` of every generated model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelFacts {
    /// Model name.
    pub name: &'static str,
    /// Model file, relative to the workspace root.
    pub file: &'static str,
    /// SHA-256 of the model file's bytes (hex).
    pub sha256: &'static str,
    /// `sym(J1)` (eq 36) depends on the state only through `|v_i|`, affinely; `Err` says why not.
    pub sym_ideal_affine_in_abs_v: Result<(), &'static str>,
    /// `sym(J2)` (eq 50) depends on the state only through `|v_i|`, affinely; `Err` says why not.
    pub sym_adaptive_affine_in_abs_v: Result<(), &'static str>,
    /// Every entry of `sym(J1)`, `sym(J2)` outside the diagonal blocks (η, v, θ) is structurally zero.
    pub sym_block_diagonal: bool,
    /// The θ block of `sym(J2)` is exactly `−½(K_θ Z + Z K_θ)`, and no other entry depends on `Z` or `K_θ`.
    pub sym_adaptive_memory_block_exact: bool,
    /// `sym D(v)` is affine in `|v_i|`.
    pub damping_affine_in_abs_v: bool,
    /// `D(v)` is structurally diagonal.
    pub damping_diagonal: bool,
    /// `(j, k, c)`: regressor column `j` is `c` times column `k` for every state.
    pub proportional_regressor_columns: &'static [(usize, usize, f64)],
    /// Upper bounds on the 2-norms of the rows of `T⁻¹(η₂)` over every attitude (triangle
    /// inequality with `|sin|, |cos| ≤ 1`); `inf` when the generator could not bound an entry.
    pub euler_rate_inverse_row_bounds: [f64; 3],
}

/// The actuators of a model (`[actuators]`): the 6×n configuration matrix `T` (thrust of
/// each actuator to body forces and moments), per-actuator limits and optional
/// first-order time constants, evaluated to numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct Actuators {
    /// Number of actuators `n`.
    pub count: usize,
    /// `T`, row-major 6×n: `τ = T u`.
    pub configuration: Vec<f64>,
    /// `[min, max]` of each actuator's command.
    pub limits: Vec<[f64; 2]>,
    /// First-order time constant of each actuator (0: instantaneous).
    pub time_constants: Vec<f64>,
    /// Weights of the weighted pseudo-inverse (larger = used less).
    pub weights: Vec<f64>,
}

impl Actuators {
    /// The same actuators with every command limit multiplied by `scale` (a scenario's
    /// `[actuators] limit_scale`).
    pub fn with_limit_scale(&self, scale: f64) -> Actuators {
        Actuators {
            limits: self
                .limits
                .iter()
                .map(|l| [l[0] * scale, l[1] * scale])
                .collect(),
            ..self.clone()
        }
    }

    /// The weighted pseudo-inverse `T_W⁺ = W⁻¹Tᵀ(T W⁻¹ Tᵀ)⁻¹`, row-major `n × 6` (the
    /// least-`uᵀWu` solution of `T u = τ`), by a Cholesky factorisation of the 6×6 Gram
    /// matrix; `None` when that matrix is not numerically positive definite (the
    /// actuators do not span the six degrees of freedom).
    pub fn weighted_pseudo_inverse(&self) -> Option<Vec<f64>> {
        let n = self.count;
        let t = &self.configuration;
        let mut g = [[0.0f64; 6]; 6];
        for (i, row) in g.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..n)
                    .map(|k| t[i * n + k] * t[j * n + k] / self.weights[k])
                    .sum();
            }
        }
        // G = L Lᵀ
        let scale = (0..6).map(|i| g[i][i]).fold(0.0f64, f64::max);
        let mut l = [[0.0f64; 6]; 6];
        for j in 0..6 {
            let d = g[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
            if d.is_nan() || d <= 64.0 * f64::EPSILON * scale {
                return None;
            }
            l[j][j] = d.sqrt();
            for i in j + 1..6 {
                l[i][j] = (g[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
            }
        }
        // row k of T_W⁺ is G⁻¹ (W⁻¹Tᵀ)ᵀ's column: solve G x = t_k / w_k for every actuator
        let mut pinv = vec![0.0; n * 6];
        for k in 0..n {
            let mut x: [f64; 6] = std::array::from_fn(|i| t[i * n + k] / self.weights[k]);
            for i in 0..6 {
                x[i] = (x[i] - (0..i).map(|m| l[i][m] * x[m]).sum::<f64>()) / l[i][i];
            }
            for i in (0..6).rev() {
                x[i] = (x[i] - (i + 1..6).map(|m| l[m][i] * x[m]).sum::<f64>()) / l[i][i];
            }
            pinv[k * 6..k * 6 + 6].copy_from_slice(&x);
        }
        Some(pinv)
    }
}

/// How a reduced model's parameters are built from the full model's: `Θ_r = T Θ`.
#[derive(Clone, Debug, PartialEq)]
pub struct Reduction {
    /// The full model's parameter names (what a scenario's `[plant]` and `disturbance`
    /// refer to).
    pub full_names: Vec<String>,
    /// The full model's nominal values.
    pub full_nominal: Vec<f64>,
    /// `T`, row-major `n_r × n`.
    pub map: Vec<f64>,
    /// One readable line per merged parameter, e.g. `neg_wb_plus_tc3 = neg_wb + tc3`.
    pub combinations: Vec<String>,
}

impl Reduction {
    /// `Θ_r = T Θ`.
    pub fn reduce(&self, full: &[f64]) -> Vec<f64> {
        let n = self.full_names.len();
        self.map
            .chunks(n)
            .map(|row| row.iter().zip(full).map(|(t, x)| t * x).sum())
            .collect()
    }
}
