//! Models and their generated kernels for Python: a model by compiled name or file, its
//! parameters and kernel specs, and each kernel as a callable object (evaluation:
//! [`crate::eval`]).

use numpy::PyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// A model loaded from its compiled name or a model file (`auv.Model`'s native half).
#[pyclass(module = "auv._native", frozen)]
pub struct NativeModel {
    pub(crate) model: sim::model::Model,
}

#[pymethods]
impl NativeModel {
    /// A compiled model by name (`remus`, `bluerov2`, `toy`, …), or a model file (a file
    /// with a compiled model's bytes uses the compiled kernels, any other is interpreted).
    #[new]
    fn new(name_or_path: &str) -> PyResult<Self> {
        let model = sim::model::Model::load(name_or_path, name_or_path)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(NativeModel { model })
    }

    /// Model name.
    #[getter]
    fn name(&self) -> &str {
        self.model.name()
    }

    /// Model file the kernels come from.
    #[getter]
    fn file(&self) -> &str {
        &self.model.layout().file
    }

    /// Whether the kernels are compiled Rust (else interpreted from the file).
    #[getter]
    fn compiled(&self) -> bool {
        self.model.compiled()
    }

    /// SHA-256 of the model file.
    #[getter]
    fn sha256(&self) -> &str {
        self.model.sha256()
    }

    /// The model file's text.
    #[getter]
    fn source(&self) -> &str {
        self.model.source_text()
    }

    /// Margin (rad) to `θ = ±π/2` inside which a state is refused.
    #[getter]
    fn singularity_margin(&self) -> f64 {
        self.model.singularity_margin()
    }

    /// `(names, nominal values)` of the identified parameters Θ.
    fn parameters(&self) -> (Vec<String>, Vec<f64>) {
        let l = self.model.layout();
        (l.theta_names.clone(), l.theta_nominal.clone())
    }

    /// Every kernel as a dict: `name`, `inputs` (`[(argument, length)]`), `rows`,
    /// `cols`, `summary`, `equation`.
    fn kernel_specs<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.model
            .kernel_specs()
            .iter()
            .map(|s| {
                let d = PyDict::new(py);
                d.set_item("name", &s.name)?;
                d.set_item("inputs", s.inputs.clone())?;
                d.set_item("rows", s.rows)?;
                d.set_item("cols", s.cols)?;
                d.set_item("summary", &s.summary)?;
                d.set_item("equation", &s.equation)?;
                Ok(d)
            })
            .collect()
    }
}

/// One kernel of a model, callable on numpy arrays (`auv.Kernel`'s native half): the
/// call goes straight to Rust, without a Python frame.
#[pyclass(module = "auv._native", subclass, frozen)]
pub struct NativeKernel {
    model: sim::model::Model,
    index: usize,
}

#[pymethods]
impl NativeKernel {
    /// Kernel `index` of `model` (further arguments are for subclasses' `__init__`).
    #[new]
    #[pyo3(signature = (model, index, *_rest))]
    fn new(model: &NativeModel, index: usize, _rest: &Bound<'_, PyTuple>) -> PyResult<Self> {
        if index >= model.model.kernel_specs().len() {
            return Err(PyValueError::new_err(format!(
                "model `{}` has no kernel #{index}",
                model.model.name()
            )));
        }
        Ok(NativeKernel {
            model: model.model.clone(),
            index,
        })
    }

    /// Kernel (function) name.
    #[getter]
    fn name(&self) -> &str {
        &self.spec().name
    }

    /// `(argument, length)` in argument order.
    #[getter]
    fn inputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.spec().inputs.iter().map(|(n, l)| (n.as_str(), *l)))
    }

    /// `(rows, cols)` of the output.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.spec().rows, self.spec().cols)
    }

    /// The generator's one-line summary.
    #[getter]
    fn summary(&self) -> &str {
        &self.spec().summary
    }

    /// The paper's equation(s).
    #[getter]
    fn equation(&self) -> &str {
        &self.spec().equation
    }

    /// Evaluate on one state (1-D arguments) or a batch (2-D, one row per state; a 1-D
    /// argument is shared by every row), positionally or by argument name.
    #[pyo3(signature = (*args, threads = 1, **kwargs))]
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        args: &Bound<'py, PyTuple>,
        threads: usize,
        kwargs: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let spec = self.spec();
        let keywords = kwargs.filter(|k| !k.is_empty());
        let inputs: Vec<Bound<'py, PyAny>> =
            if keywords.is_none() && args.len() == spec.inputs.len() {
                args.iter().collect()
            } else {
                positional(spec, args, keywords)?
            };
        crate::eval::call(&self.model, py, self.index, &inputs, threads)
    }
}

impl NativeKernel {
    fn spec(&self) -> &kernel_api::KernelSpec {
        &self.model.kernel_specs()[self.index]
    }
}

/// Positional and keyword arguments in argument order, or a ValueError naming what is
/// unknown, given twice or missing.
fn positional<'py>(
    spec: &kernel_api::KernelSpec,
    args: &Bound<'py, PyTuple>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let names: Vec<&str> = spec.inputs.iter().map(|(n, _)| n.as_str()).collect();
    let bad = |why: String| PyValueError::new_err(format!("{}: {why}", spec.name));
    if args.len() > names.len() {
        return Err(bad(format!(
            "takes {} arguments ({}), got {}",
            names.len(),
            names.join(", "),
            args.len()
        )));
    }
    let mut values: Vec<Option<Bound<'py, PyAny>>> = args.iter().map(Some).collect();
    values.resize(names.len(), None);
    for (key, value) in kwargs.into_iter().flat_map(|k| k.iter()) {
        let key: String = key.extract()?;
        let Some(i) = names.iter().position(|n| *n == key) else {
            return Err(bad(format!(
                "has no argument `{key}` (arguments: {})",
                names.join(", ")
            )));
        };
        if values[i].is_some() {
            return Err(bad(format!("argument `{key}` given twice")));
        }
        values[i] = Some(value);
    }
    let missing: Vec<&str> = names
        .iter()
        .zip(&values)
        .filter(|(_, v)| v.is_none())
        .map(|(n, _)| *n)
        .collect();
    if !missing.is_empty() {
        return Err(bad(format!("missing argument(s) {}", missing.join(", "))));
    }
    Ok(values.into_iter().flatten().collect())
}

/// Names of the models compiled into this build.
pub fn compiled_models() -> Vec<String> {
    sim::model::Model::compiled_names()
}
