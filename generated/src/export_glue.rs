// Glue between the in-tree copies of the exported controllers (modules `ideal_f64`,
// `ideal_f32`, `adaptive_f64`, `adaptive_f32` next to this file, compiled from exactly
// the text `auv export` writes) and the simulator's `SampledController` interface.
// Included once per model by `generated/build.rs`.

use kernel_api::{SampledCommand, SampledController, SampledGains};

fn to_array<R: Copy + Default, const N: usize>(v: &[f64], f: impl Fn(f64) -> R) -> Result<[R; N], String> {
    if v.len() != N {
        return Err(format!("expected {N} values, got {}", v.len()));
    }
    let mut out = [R::default(); N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = f(*x);
    }
    Ok(out)
}

macro_rules! glue {
    ($wrapper:ident, $m:ident, $real:ty, $label:literal, $gains:expr) => {
        struct $wrapper($m::Controller);

        impl SampledController for $wrapper {
            fn label(&self) -> String {
                $label.to_string()
            }

            fn step(
                &mut self,
                dt: f64,
                eta: &[f64; 6],
                nu: &[f64; 6],
                traj: &[f64; 18],
            ) -> Result<SampledCommand, String> {
                let c = |x: &[f64]| -> [$real; 6] { core::array::from_fn(|i| x[i] as $real) };
                let cmd = self
                    .0
                    .step(dt as $real, &c(eta), &c(nu), &c(&traj[..6]), &c(&traj[6..12]), &c(&traj[12..]))
                    .map_err(|e| format!("{e:?}"))?;
                let applied = cmd.applied();
                Ok(SampledCommand {
                    tau: core::array::from_fn(|i| f64::from(cmd.tau[i])),
                    applied: core::array::from_fn(|i| f64::from(applied[i])),
                })
            }

            fn estimate(&self) -> Vec<f64> {
                self.0.estimate().iter().map(|x| f64::from(*x)).collect()
            }
        }

        impl $wrapper {
            fn boxed(g: &SampledGains, theta0: &[f64]) -> Result<Box<dyn SampledController>, String> {
                #[allow(clippy::redundant_closure_call)]
                let gains = ($gains)(g)?;
                let theta0 = to_array(theta0, |x| x as $real)?;
                let c = $m::Controller::new(gains, theta0).map_err(|e| format!("{e:?}"))?;
                Ok(Box::new($wrapper(c)))
            }
        }
    };
}

macro_rules! ideal_gains {
    ($m:ident, $real:ty) => {
        |g: &SampledGains| -> Result<$m::Gains, String> {
            Ok($m::Gains {
                kp: to_array(&g.kp, |x| x as $real)?,
                kd: to_array(&g.kd, |x| x as $real)?,
            })
        }
    };
}

macro_rules! adaptive_gains {
    ($m:ident, $real:ty) => {
        |g: &SampledGains| -> Result<$m::Gains, String> {
            Ok($m::Gains {
                kp: to_array(&g.kp, |x| x as $real)?,
                kd: to_array(&g.kd, |x| x as $real)?,
                gamma: to_array(&g.gamma, |x| x as $real)?,
                k_theta: to_array(&g.k_theta, |x| x as $real)?,
                lambda_f: g.lambda_f as $real,
                eps_m: g.eps_m as $real,
            })
        }
    };
}

glue!(IdealF64, ideal_f64, f64, "exported Rust f64", ideal_gains!(ideal_f64, f64));
glue!(IdealF32, ideal_f32, f32, "exported Rust f32", ideal_gains!(ideal_f32, f32));
glue!(AdaptiveF64, adaptive_f64, f64, "exported Rust f64", adaptive_gains!(adaptive_f64, f64));
glue!(AdaptiveF32, adaptive_f32, f32, "exported Rust f32", adaptive_gains!(adaptive_f32, f32));

/// The in-tree copy of this model's exported controller (`adaptive` or not, `f32` or
/// `f64`), behind the simulator's interface.
pub fn sampled(
    adaptive: bool,
    single: bool,
    gains: &SampledGains,
    theta0: &[f64],
) -> Result<Box<dyn SampledController>, String> {
    match (adaptive, single) {
        (false, false) => IdealF64::boxed(gains, theta0),
        (false, true) => IdealF32::boxed(gains, theta0),
        (true, false) => AdaptiveF64::boxed(gains, theta0),
        (true, true) => AdaptiveF32::boxed(gains, theta0),
    }
}
