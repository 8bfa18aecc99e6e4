//! The native half of the Python package `auv` (`auv._native`): models and their generated
//! kernels on numpy arrays ([`kernels`]), and scenarios, simulations, checks, certificates,
//! sweeps and excitation designs ([`runs`]). The pure-Python package (`python/auv/`) wraps
//! these in the documented API; nothing here panics into Python — every refusal is a
//! `ValueError` (bad input) or `auv.SimulationError` (a run that did not finish).

use pyo3::prelude::*;

pub mod eval;
pub mod kernels;
pub mod runs;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<kernels::NativeModel>()?;
    m.add_class::<kernels::NativeKernel>()?;
    m.add_class::<runs::NativeScenario>()?;
    m.add_class::<runs::NativeRun>()?;
    m.add_class::<runs::NativeCertificate>()?;
    m.add(
        "SimulationError",
        m.py().get_type::<runs::SimulationError>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("COMPILED_MODELS", kernels::compiled_models())?;
    m.add_function(wrap_pyfunction!(runs::toml_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(runs::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(runs::check, m)?)?;
    m.add_function(wrap_pyfunction!(runs::certify, m)?)?;
    m.add_function(wrap_pyfunction!(runs::excite, m)?)?;
    m.add_function(wrap_pyfunction!(runs::sweep, m)?)?;
    Ok(())
}
