//! Scenarios, simulations, model checks, certificates, sweeps and excitation designs for
//! Python. Every long computation runs with the GIL released; a simulation calls back
//! for progress and stops on Ctrl-C. Reports cross as the JSON the CLI writes
//! (`certificate.json`, `summary.json`, `check --json`), so Python sees the same fields.

use std::time::{Duration, Instant};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::kernels::NativeModel;

pyo3::create_exception!(
    _native,
    SimulationError,
    PyRuntimeError,
    "A simulation that did not finish: it diverged, its step size collapsed, or a kernel refused a state along the run (the message names the time)."
);

/// A scenario, loaded and checked (`auv.Scenario`'s native half).
#[pyclass(module = "auv._native", frozen)]
pub struct NativeScenario {
    scenario: sim::Scenario,
}

fn invalid(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn json<T: serde::Serialize + ?Sized>(value: &T) -> PyResult<String> {
    sim::finite_json::to_string_pretty(value).map_err(PyRuntimeError::new_err)
}

/// A simulation error as Python sees it: bad input is a ValueError, a run that did not
/// finish a SimulationError.
fn sim_error(e: sim::SimError) -> PyErr {
    match e {
        sim::SimError::Scenario { .. } | sim::SimError::Io { .. } => invalid(e),
        _ => SimulationError::new_err(e.to_string()),
    }
}

#[pymethods]
impl NativeScenario {
    /// A built-in scenario by name, a scenario file, or (with `text`) scenario TOML,
    /// optionally on another model (`model`: a compiled name or a model file).
    #[new]
    #[pyo3(signature = (spec, model = None, text = false, file = "<dict>"))]
    fn new(spec: &str, model: Option<&str>, text: bool, file: &str) -> PyResult<Self> {
        let scenario = if text {
            sim::Scenario::from_str_with_model(spec, file, model).map_err(invalid)?
        } else {
            sim::Scenario::load_with_model(spec, model).map_err(invalid)?
        };
        Ok(NativeScenario { scenario })
    }

    /// Scenario name.
    #[getter]
    fn name(&self) -> &str {
        self.scenario.name()
    }

    /// The scenario's TOML text, as loaded.
    #[getter]
    fn text(&self) -> &str {
        self.scenario.text()
    }

    /// Simulated duration [s].
    #[getter]
    fn duration(&self) -> f64 {
        self.scenario.duration()
    }

    /// The model the scenario runs.
    #[getter]
    fn model(&self) -> NativeModel {
        NativeModel {
            model: self.scenario.model().clone(),
        }
    }
}

/// Scenario TOML from the JSON of a Python dict (tables, arrays, numbers, strings,
/// booleans; `None` has no TOML form and is refused by name).
#[pyfunction]
pub fn toml_from_json(json: &str) -> PyResult<String> {
    let table: toml::Table = serde_json::from_str(json).map_err(|e| {
        invalid(format!(
            "scenario dict: {e} (TOML has no null: drop the key instead of None)"
        ))
    })?;
    toml::to_string(&table).map_err(|e| invalid(format!("scenario dict: {e}")))
}

/// Wall time between progress callbacks (and checks for Ctrl-C).
const WATCH_EVERY: Duration = Duration::from_millis(100);

/// From a thread without the GIL: a pending signal (Ctrl-C) as its error, else
/// `progress(args)` (its error, should it raise).
fn poll_python<A>(progress: Option<&Py<PyAny>>, args: A) -> PyResult<()>
where
    A: for<'py> pyo3::call::PyCallArgs<'py>,
{
    Python::attach(|py| {
        py.check_signals()?;
        match progress {
            Some(f) => f.call1(py, args).map(|_| ()),
            None => Ok(()),
        }
    })
}

/// Run a scenario: `(columns, rows (n × columns), convergence (n × 3: t, metric
/// distance, ‖s‖), summary JSON)`. `progress(t, duration)` is called about ten times a
/// second; Ctrl-C (a pending signal) stops the run and raises KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (scenario, progress = None))]
pub fn simulate<'py>(
    py: Python<'py>,
    scenario: &NativeScenario,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &scenario.scenario;
    let duration = s.duration();
    let mut raised: Option<PyErr> = None;
    let mut last = Instant::now();
    let result = py.detach(|| {
        let mut watch = |t: f64| {
            if last.elapsed() < WATCH_EVERY {
                return true;
            }
            last = Instant::now();
            poll_python(progress.as_ref(), (t, duration))
                .map_err(|e| raised = Some(e))
                .is_ok()
        };
        sim::simulate_watched(s, &mut watch)
    });
    let run = match (result, raised) {
        (Err(sim::SimError::Cancelled { .. }), Some(e)) => return Err(e),
        (r, _) => r.map_err(sim_error)?,
    };
    if let Some(f) = &progress {
        f.call1(py, (duration, duration))?;
    }
    let d = PyDict::new(py);
    let n_cols = run.n_cols();
    let n_rows = run.rows.len() / n_cols.max(1);
    d.set_item("columns", run.columns.clone())?;
    d.set_item(
        "rows",
        PyArray1::from_slice(py, &run.rows).reshape([n_rows, n_cols])?,
    )?;
    let conv: Vec<f64> = run.convergence.iter().flatten().copied().collect();
    let n_conv = run.convergence.len();
    d.set_item(
        "convergence",
        PyArray1::from_vec(py, conv).reshape([n_conv, 3])?,
    )?;
    d.set_item("summary", json(&run.summary)?)?;
    d.set_item("final_state", PyArray1::from_slice(py, &run.final_state))?;
    d.set_item("files", NativeRun { run })?;
    Ok(d)
}

/// A finished run, kept to write the command line's files.
#[pyclass(module = "auv._native", frozen)]
pub struct NativeRun {
    run: sim::RunOutput,
}

#[pymethods]
impl NativeRun {
    /// Write `timeseries.csv`, `convergence.csv` and `summary.json` into `dir` (made if
    /// missing), with the same code and bytes as `auv simulate` (wall-time fields aside);
    /// each file is written to a temporary name and renamed.
    fn write(&self, dir: std::path::PathBuf) -> PyResult<()> {
        std::fs::create_dir_all(&dir).map_err(|e| invalid(format!("{}: {e}", dir.display())))?;
        self.run.write(&dir).map_err(invalid)
    }
}

/// A certificate, kept to write the command line's files.
#[pyclass(module = "auv._native", frozen)]
pub struct NativeCertificate {
    certificate: verify::certify::Certificate,
}

#[pymethods]
impl NativeCertificate {
    /// Write `certificate.json` and `certificate.md` into `dir` (made if missing), with the
    /// same code and bytes as `auv certify` (wall-time fields aside), atomically.
    fn write(&self, dir: std::path::PathBuf) -> PyResult<()> {
        std::fs::create_dir_all(&dir).map_err(|e| invalid(format!("{}: {e}", dir.display())))?;
        self.certificate.write(&dir).map_err(invalid)
    }
}

/// `auv check`: the model property checks as JSON, and whether all passed.
#[pyfunction]
pub fn check(py: Python<'_>, model: &NativeModel) -> PyResult<(String, bool, String)> {
    let m = &model.model;
    let report = py
        .detach(|| verify::check::check_model_text(m.source_text(), &m.layout().file))
        .map_err(invalid)?;
    Ok((json(&report)?, report.all_passed(), report.to_text()))
}

/// `auv certify`: simulate the scenario, certify it (and its robust tube for
/// `mismatch = (percent, parameters)`, its sampled-data tube at `period`), returning
/// `(certificate JSON, one-line verdict, proves the run as configured, the certificate
/// to write its files)`.
#[pyfunction]
#[pyo3(signature = (scenario, mismatch = None, period = None))]
pub fn certify(
    py: Python<'_>,
    scenario: &NativeScenario,
    mismatch: Option<(f64, Vec<String>)>,
    period: Option<f64>,
) -> PyResult<(String, String, bool, NativeCertificate)> {
    let s = &scenario.scenario;
    let cert = py.detach(|| -> Result<verify::certify::Certificate, String> {
        let run = sim::simulate(s).map_err(|e| format!("simulating `{}`: {e}", s.name()))?;
        let mut cert = verify::certify::certify(s, Some(&run)).map_err(|e| e.to_string())?;
        if mismatch.is_none() && period.is_none() {
            return Ok(cert);
        }
        // the mismatch box, or the design point alone for a sampled-data tube without one
        let (percent, names) = mismatch.clone().unwrap_or((0.0, Vec::new()));
        let pbox = verify::certify::ParameterBox::relative(s, &names, percent / 100.0)
            .map_err(|e| format!("mismatch: {e}"))?;
        if mismatch.is_some() {
            cert.robust_tube = Some(
                verify::certify::robust_tube(s, &pbox, Some(&run)).map_err(|e| e.to_string())?,
            );
        }
        if let Some(h) = period {
            cert.sampled_data = Some(
                verify::certify::sampled_data(s, &pbox, h, true)
                    .map_err(|e| format!("period: {e}"))?,
            );
        }
        Ok(cert)
    });
    let cert = cert.map_err(invalid)?;
    let proved = cert.run_is_proved()
        && cert
            .robust_tube
            .as_ref()
            .is_none_or(|t| t.status == "proved")
        && cert
            .sampled_data
            .as_ref()
            .is_none_or(|d| d.tube.status == "proved");
    Ok((
        json(&cert)?,
        cert.one_line(),
        proved,
        NativeCertificate { certificate: cert },
    ))
}

/// `auv excite`: the excitation design for an adaptive scenario, as JSON.
#[pyfunction]
#[pyo3(signature = (scenario, frequencies = None, amplitudes = None, threads = 0))]
pub fn excite(
    py: Python<'_>,
    scenario: &NativeScenario,
    frequencies: Option<Vec<f64>>,
    amplitudes: Option<[f64; 6]>,
    threads: usize,
) -> PyResult<String> {
    let mut opts = verify::excite::ExciteOptions {
        frequencies,
        amplitudes,
        ..Default::default()
    };
    if threads > 0 {
        opts.threads = threads;
    }
    let s = &scenario.scenario;
    let report = py
        .detach(|| verify::excite::design(s, &opts))
        .map_err(invalid)?;
    json(&report)
}

/// Every sample of `plan`, run on a worker thread with the GIL released while this
/// thread watches: `progress(done, total)` and a check for Ctrl-C every 100 ms. On a
/// signal no new sample starts, the running ones finish, and the signal is raised.
fn watched_samples(
    py: Python<'_>,
    plan: &::sweep::Plan,
    threads: usize,
    progress: Option<&Py<PyAny>>,
) -> PyResult<Vec<::sweep::SampleRecord>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let samples: Vec<usize> = (0..plan.total()).collect();
    let (stop, count) = (AtomicBool::new(false), AtomicUsize::new(0));
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                let done = |_: &::sweep::SampleRecord| {
                    count.fetch_add(1, Ordering::Relaxed);
                };
                ::sweep::run_samples_until(plan, &samples, threads, &done, &|| {
                    stop.load(Ordering::Relaxed)
                })
            });
            let mut last = Instant::now();
            while !worker.is_finished() {
                std::thread::sleep(Duration::from_millis(5));
                if last.elapsed() < WATCH_EVERY || raised.is_some() {
                    continue;
                }
                last = Instant::now();
                let n = count.load(Ordering::Relaxed);
                if let Err(e) = poll_python(progress, (n, samples.len())) {
                    stop.store(true, Ordering::Relaxed);
                    raised = Some(e);
                }
            }
            worker.join()
        })
    });
    match (result, raised) {
        (_, Some(e)) => Err(e),
        (Ok(r), None) => {
            let records = r.map_err(invalid)?;
            if let Some(f) = progress {
                f.call1(py, (records.len(), records.len()))?;
            }
            Ok(records)
        }
        (Err(_), None) => Err(PyRuntimeError::new_err("a sweep thread panicked")),
    }
}

/// One column of the sweep table: `(name, kind, values)`.
type SweepColumn<'py> = (String, String, Bound<'py, PyAny>);

/// `auv sweep`: every sample of a plan on `threads` threads (0: one per core), as the
/// columns of `sweep.parquet` (`{name: (kind, values)}` with kind `f64`, `i64` or
/// `str`, missing values as None) and the Parquet bytes themselves.
#[pyfunction]
#[pyo3(signature = (plan, threads = 0, progress = None))]
pub fn sweep<'py>(
    py: Python<'py>,
    plan: std::path::PathBuf,
    threads: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<(Vec<SweepColumn<'py>>, Vec<u8>)> {
    use ::sweep::ColumnData;
    let plan = ::sweep::Plan::load(&plan).map_err(invalid)?;
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    let records = watched_samples(py, &plan, threads, progress.as_ref())?;
    let table = ::sweep::records_table(&plan, &records);
    let bytes = table
        .to_parquet()
        .map_err(|e| PyRuntimeError::new_err(e.0))?;
    let cols = table
        .columns
        .iter()
        .map(|(name, data)| {
            let (kind, values) = match data {
                ColumnData::F64(v) => ("f64", v.clone().into_pyobject(py)?.into_any()),
                ColumnData::I64(v) => ("i64", v.clone().into_pyobject(py)?.into_any()),
                ColumnData::Str(v) => ("str", v.clone().into_pyobject(py)?.into_any()),
                ColumnData::Bool(v) => ("bool", v.clone().into_pyobject(py)?.into_any()),
            };
            Ok((name.clone(), kind.to_string(), values))
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ok((cols, bytes))
}
