//! One kernel evaluated for Python: on one state (1-D float64 arrays read in place with the
//! GIL held) or a batch of states (rows; converted from anything numpy takes), checked first
//! (shapes, NaN, pitch near ±π/2), then computed with the GIL released, through the
//! table's batch evaluation, on one or several threads.

use std::borrow::Cow;

use numpy::{AllowTypeChange, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// Where an argument carries the pitch `θ` (checked against the singularity margin).
fn pitch_index(argument: &str, len: usize) -> Option<usize> {
    match (argument, len) {
        ("eta" | "state", n) if n >= 6 => Some(4),
        ("eta2", 3) => Some(1),
        _ => None,
    }
}

/// Evaluate kernel `kernel` (an index into `kernel_specs`) on one state (every
/// input 1-D) or a batch (2-D inputs, one row per state; a 1-D input is shared by
/// every row). Anything numpy can turn into float64 is taken. The result has the
/// kernel's shape (`(rows,)` for a column), with the batch's length in front.
/// Refuses (ValueError, naming the kernel, the argument and the row) a wrong shape,
/// a non-finite entry or a pitch inside the singularity margin.
/// `inputs` are in argument order, one per argument (the caller maps keywords and
/// refuses a wrong count).
pub fn call<'py>(
    model: &sim::model::Model,
    py: Python<'py>,
    kernel: usize,
    inputs: &[Bound<'py, PyAny>],
    threads: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let spec = &model.kernel_specs()[kernel];
    debug_assert_eq!(inputs.len(), spec.inputs.len());
    if let Some(out) = call_one(model, py, kernel, spec, inputs)? {
        return Ok(out);
    }
    let arrays = spec
        .inputs
        .iter()
        .zip(inputs)
        .map(|((name, _), x)| {
            x.extract::<PyArrayLikeDyn<'py, f64, AllowTypeChange>>()
                .map_err(|e| {
                    PyValueError::new_err(format!(
                        "{}: argument `{name}`: not an array of numbers ({e})",
                        spec.name
                    ))
                })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let batch = batch_rows(spec, &arrays)?;
    let rows = batch.unwrap_or(1);
    let mut args: Vec<Arg<'_>> = Vec::with_capacity(arrays.len());
    for (x, (name, len)) in arrays.iter().zip(&spec.inputs) {
        args.push(checked_arg(model, spec, name, *len, x, rows)?);
    }
    let n_out = spec.outputs;
    let out = py.detach(|| evaluate(model, kernel, &args, rows, n_out, threads.max(1)));
    let out = out.map_err(|e| PyValueError::new_err(format!("{}: {e}", spec.name)))?;
    output(py, spec, batch, out)
}

/// The kernel's result as an array of its shape (`(rows,)` for a column, `(rows, cols)`
/// for a matrix), with the batch's length in front.
fn output<'py>(
    py: Python<'py>,
    spec: &kernel_api::KernelSpec,
    batch: Option<usize>,
    out: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let array = numpy::ndarray::ArrayD::from_shape_vec(output_shape(spec, batch), out)
        .map_err(|e| PyValueError::new_err(format!("{}: {e}", spec.name)))?;
    Ok(PyArrayDyn::from_owned_array(py, array))
}

/// `(rows,)` for a column, `(rows, cols)` for a matrix, with the batch's length in front.
fn output_shape(spec: &kernel_api::KernelSpec, batch: Option<usize>) -> numpy::ndarray::IxDyn {
    let mut shape: Vec<usize> = batch.into_iter().collect();
    shape.push(spec.rows);
    if spec.cols != 1 {
        shape.push(spec.cols);
    }
    numpy::ndarray::IxDyn(&shape)
}

/// One state given as 1-D C-contiguous float64 arrays (the common single call): read
/// in place and evaluated with the GIL held (`None`: another form, for the general
/// path). Nothing here calls into Python, so no other code can write the arrays while
/// they are read; releasing the GIL would cost more than the kernel.
fn call_one<'py>(
    model: &sim::model::Model,
    py: Python<'py>,
    kernel: usize,
    spec: &kernel_api::KernelSpec,
    inputs: &[Bound<'py, PyAny>],
) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
    let mut slices: [&[f64]; 12] = [&[]; 12];
    if inputs.len() > slices.len() {
        return Ok(None);
    }
    for ((slot, x), (name, len)) in slices.iter_mut().zip(inputs).zip(&spec.inputs) {
        let Ok(a) = x.cast::<numpy::PyArray1<f64>>() else {
            return Ok(None);
        };
        if !a.is_c_contiguous() {
            return Ok(None);
        }
        // SAFETY: the GIL is held from here until the kernel has run, and nothing in
        // between calls into Python, so the array cannot be resized or written meanwhile
        let values = unsafe { a.as_slice() }.map_err(|e| PyValueError::new_err(e.to_string()))?;
        if values.len() != *len {
            return Ok(None); // the general path names the argument and the shape
        }
        check_values(model, spec, name, *len, values)?;
        *slot = values;
    }
    // straight into a new numpy array of the kernel's shape. SAFETY: the array is
    // uninitialised until the kernel writes every entry (or it is dropped on an error,
    // unread); f64 has no invalid bit patterns
    let array = unsafe { PyArrayDyn::<f64>::new(py, output_shape(spec, None), false) };
    // SAFETY: the array was just created here and nothing else refers to it yet
    let out = unsafe { array.as_slice_mut() }.map_err(|e| PyValueError::new_err(e.to_string()))?;
    model
        .eval_index(kernel, &slices[..inputs.len()], out)
        .map_err(|e| PyValueError::new_err(format!("{}: {e}", spec.name)))?;
    Ok(Some(array))
}

/// The batch length (`None`: every input is 1-D, one state), or a ValueError naming the
/// argument whose shape does not fit.
fn batch_rows(
    spec: &kernel_api::KernelSpec,
    arrays: &[PyArrayLikeDyn<'_, f64, AllowTypeChange>],
) -> PyResult<Option<usize>> {
    let mut batch: Option<usize> = None;
    for ((name, len), x) in spec.inputs.iter().zip(arrays) {
        match x.shape() {
            [_] => {}
            [n, _] => match batch {
                Some(b) if b != *n => {
                    return Err(PyValueError::new_err(format!(
                        "{}: argument `{name}` has {n} rows, another argument has {b}",
                        spec.name
                    )));
                }
                _ => batch = Some(*n),
            },
            other => {
                return Err(PyValueError::new_err(format!(
                    "{}: argument `{name}` must be 1-D ({len},) or 2-D (n, {len}), got shape {other:?}",
                    spec.name
                )));
            }
        }
    }
    Ok(batch)
}

/// A validated input: its values (row-major), its length, and whether one row is shared
/// by all.
struct Arg<'a> {
    values: Cow<'a, [f64]>,
    len: usize,
    shared: bool,
}

/// Every entry finite, and the pitch (when the argument carries one) outside the
/// singularity margin; a ValueError naming the kernel, the argument and the row.
fn check_values(
    model: &sim::model::Model,
    spec: &kernel_api::KernelSpec,
    name: &str,
    len: usize,
    values: &[f64],
) -> PyResult<()> {
    let bad =
        |why: String| PyValueError::new_err(format!("{}: argument `{name}` {why}", spec.name));
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!(
            "row {} entry {} is {} (every entry must be finite)",
            k / len,
            k % len,
            values[k]
        )));
    }
    if let Some(i) = pitch_index(name, len) {
        let margin = model.singularity_margin();
        for (r, row) in values.chunks_exact(len).enumerate() {
            let theta = row[i];
            if std::f64::consts::FRAC_PI_2 - theta.abs() < margin {
                return Err(bad(format!(
                    "row {r}: pitch θ = {theta} is within {margin} rad of ±π/2, where the Euler-angle kinematics are singular"
                )));
            }
        }
    }
    Ok(())
}

fn checked_arg<'a>(
    model: &sim::model::Model,
    spec: &kernel_api::KernelSpec,
    name: &str,
    len: usize,
    x: &'a PyArrayLikeDyn<'_, f64, AllowTypeChange>,
    rows: usize,
) -> PyResult<Arg<'a>> {
    let shape = x.shape();
    let bad =
        |why: String| PyValueError::new_err(format!("{}: argument `{name}` {why}", spec.name));
    let per_row = *shape.last().unwrap_or(&0);
    if per_row != len {
        return Err(bad(format!(
            "must have {len} entries per state, got shape {shape:?}"
        )));
    }
    // a C-contiguous array is read in place, any other layout copied in row-major order
    let values: Cow<'a, [f64]> = match x.as_slice() {
        Ok(v) => Cow::Borrowed(v),
        Err(_) => Cow::Owned(x.as_array().iter().copied().collect()),
    };
    check_values(model, spec, name, len, &values)?;
    Ok(Arg {
        values,
        len,
        shared: shape.len() == 1 && rows != 1,
    })
}

/// Rows `from .. from + out.len() / n_out` of the kernel into `out`, through the table's
/// batch evaluation (the `_lanes` kernels where they exist).
fn eval_rows(
    model: &sim::model::Model,
    kernel: usize,
    args: &[Arg<'_>],
    from: usize,
    out: &mut [f64],
    n_out: usize,
) -> Result<(), kernel_api::TableError> {
    let n = out.len() / n_out;
    let slices: Vec<&[f64]> = args
        .iter()
        .map(|a| {
            if a.shared {
                &a.values[..]
            } else {
                &a.values[from * a.len..(from + n) * a.len]
            }
        })
        .collect();
    model.eval_batch_index(kernel, &slices, n, out)
}

/// Every row, split into contiguous blocks over `threads` threads: each row is
/// independent, so the result does not depend on the thread count.
fn evaluate(
    model: &sim::model::Model,
    kernel: usize,
    args: &[Arg<'_>],
    rows: usize,
    n_out: usize,
    threads: usize,
) -> Result<Vec<f64>, String> {
    let mut out = vec![0.0; rows * n_out];
    if n_out == 0 || rows == 0 {
        return Ok(out);
    }
    let per = rows.div_ceil(threads.min(rows));
    if per == rows {
        eval_rows(model, kernel, args, 0, &mut out, n_out).map_err(|e| e.to_string())?;
        return Ok(out);
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = out
            .chunks_mut(per * n_out)
            .enumerate()
            .map(|(b, block)| {
                scope.spawn(move || eval_rows(model, kernel, args, b * per, block, n_out))
            })
            .collect();
        // a kernel thread cannot panic (lengths are checked before, the kernels are
        // branch-free arithmetic); should one, it is an error here, not an unwind into Python
        handles.into_iter().try_for_each(|h| match h.join() {
            Ok(r) => r.map_err(|e| e.to_string()),
            Err(_) => Err("a kernel thread panicked".to_string()),
        })
    })?;
    Ok(out)
}
