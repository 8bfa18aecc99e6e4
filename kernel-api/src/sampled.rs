//! The interface the simulator closes a sampled loop through: one call per control
//! period, whatever runs behind it (an exported controller compiled in-tree, in `f64` or
//! `f32`, or the C export through its pipe harness).

/// Gains of a sampled controller (`gamma`, `k_theta`, `lambda_f`, `eps_m` are read by the
/// adaptive controller only).
#[derive(Clone, Debug, PartialEq)]
pub struct SampledGains {
    /// Diagonal of `K_p`.
    pub kp: [f64; 6],
    /// Diagonal of `K_D`.
    pub kd: [f64; 6],
    /// Diagonal of `Γ`.
    pub gamma: Vec<f64>,
    /// Diagonal of `K_θ`.
    pub k_theta: Vec<f64>,
    /// `λ_f`.
    pub lambda_f: f64,
    /// `ε_m`.
    pub eps_m: f64,
}

impl SampledGains {
    /// The gains in the order of the C harness's init frame: `kp, kd` (ideal), then
    /// `gamma, k_theta, lambda_f, eps_m` (adaptive).
    pub fn harness_frame(&self, adaptive: bool) -> Vec<f64> {
        let mut v: Vec<f64> = self.kp.iter().chain(&self.kd).copied().collect();
        if adaptive {
            v.extend(&self.gamma);
            v.extend(&self.k_theta);
            v.push(self.lambda_f);
            v.push(self.eps_m);
        }
        v
    }
}

/// One period's command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledCommand {
    /// The control law's `τ`.
    pub tau: [f64; 6],
    /// What the vehicle receives (`T u` with thrusters, else `τ`).
    pub applied: [f64; 6],
}

/// A controller advanced once per control period.
pub trait SampledController {
    /// What runs (for reports), e.g. `exported Rust f32`.
    fn label(&self) -> String;
    /// One period: the command for the measurement and `[η_d, η̇_d, η̈_d]`; an error is
    /// the controller's refusal, as text.
    fn step(
        &mut self,
        dt: f64,
        eta: &[f64; 6],
        nu: &[f64; 6],
        traj: &[f64; 18],
    ) -> Result<SampledCommand, String>;
    /// The current estimate (adaptive) or the parameters used (ideal).
    fn estimate(&self) -> Vec<f64>;
}
