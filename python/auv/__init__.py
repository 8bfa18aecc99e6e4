"""Contraction-certified adaptive control of underwater vehicles, from Python.

The toolkit's generated kernels, simulator, model checks, contraction certificates,
robustness sweeps and excitation design, on numpy arrays::

    import numpy as np
    import auv

    remus = auv.Model("remus")
    states = np.zeros((1000, 6)); states[:, 3] = 0.1
    R = remus.rotation(states[:, 3:])          # (1000, 3, 3), evaluated in Rust
    run = auv.simulate("paper-adaptive")       # arrays: run.t, run.eta, run.theta_hat
    cert = auv.certify("paper-ideal")          # the fields of certificate.json
    print(cert)                                # the verdict in one line

Everything is computed by the same Rust code as the ``auv`` command line; reports have the
same fields as the JSON files it writes. Bad input raises ``ValueError`` naming the kernel,
file or field; a run that does not finish raises :class:`SimulationError` naming the time.
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native as _rs
from ._native import SimulationError

__version__: str = _rs.__version__
COMPILED_MODELS: Tuple[str, ...] = tuple(_rs.COMPILED_MODELS)

__all__ = [
    "COMPILED_MODELS",
    "CheckReport",
    "Certificate",
    "ExciteReport",
    "Kernel",
    "Model",
    "Record",
    "Scenario",
    "SimulationError",
    "SimulationResult",
    "certify",
    "check",
    "excite",
    "simulate",
    "sweep",
]

ArrayLike = Union[np.ndarray, Sequence[float], Sequence[Sequence[float]]]
PathLike = Union[str, "os.PathLike[str]"]


class Record:
    """A report with the fields of the JSON file the command line writes.

    Fields are attributes (``cert.lambda_certified``) and items (``cert["scenario"]``);
    nested tables are records too, lists stay lists. :meth:`to_dict` gives the plain data.
    """

    # set in __init__ past the read-only __setattr__; declared so the type checker does not
    # take it for a field served by __getattr__
    _data: Dict[str, Any]

    def __init__(self, data: Mapping[str, Any]) -> None:
        object.__setattr__(self, "_data", dict(data))

    @staticmethod
    def _wrap(value: Any) -> Any:
        if isinstance(value, dict):
            return Record(value)
        if isinstance(value, list):
            return [Record._wrap(v) for v in value]
        return value

    def __getattr__(self, name: str) -> Any:
        data = object.__getattribute__(self, "_data")
        if name in data:
            return Record._wrap(data[name])
        raise AttributeError(f"{type(self).__name__} has no field {name!r} (fields: {', '.join(data)})")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __getitem__(self, name: str) -> Any:
        return Record._wrap(self._data[name])

    def __contains__(self, name: object) -> bool:
        return name in self._data

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __dir__(self) -> List[str]:
        return sorted(set(self._data) | set(type(self).__dict__) | {"to_dict", "keys"})

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Record) and self._data == other._data

    def keys(self) -> List[str]:
        """The field names, in the JSON file's order."""
        return list(self._data)

    def to_dict(self) -> Dict[str, Any]:
        """The plain data (dicts, lists, numbers, strings, None), as in the JSON file."""
        plain: Dict[str, Any] = json.loads(json.dumps(self._data))
        return plain

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self._data)})"


class Kernel(_rs.NativeKernel):
    """One generated kernel of a model, callable on numpy arrays.

    Call with one state (1-D arguments, one per input, positionally or by name) or a
    batch (2-D arguments, one row per state; a 1-D argument is shared by every row). The
    result has shape ``(rows, cols)`` (``(rows,)`` for a column vector) for one state and
    ``(n, rows, cols)`` for a batch. ``threads`` splits a batch over threads; the result
    does not depend on it. The GIL is released while a batch runs. ``name``, ``inputs``
    (``(argument, length)`` pairs), ``shape``, ``summary`` and ``equation`` describe it.
    """

    def __init__(self, native: _rs.NativeModel, index: int, model_name: str) -> None:
        self._model_name = model_name
        args = ", ".join(f"{n}[{k}]" for n, k in self.inputs)
        rows, cols = self.shape
        self.__doc__ = f"{self.name}({args}) -> {rows}×{cols}\n\n{self.summary}\n\nPaper: {self.equation}."

    def __repr__(self) -> str:
        args = ", ".join(f"{n}[{k}]" for n, k in self.inputs)
        return f"<kernel {self._model_name}.{self.name}({args}) -> {self.shape[0]}x{self.shape[1]}>"


class Model:
    """A vehicle model: a compiled one by name (``auv.COMPILED_MODELS``) or a model file.

    A model file with the bytes of a compiled model uses the compiled kernels; any other
    file is parsed, derived and interpreted (the same kernels, slower).
    """

    _native: _rs.NativeModel
    _kernels: Dict[str, Kernel]

    def __init__(self, name: str) -> None:
        self._attach(_rs.NativeModel(str(name)))

    def _attach(self, native: _rs.NativeModel) -> None:
        self._native = native
        self._kernels = {
            spec["name"]: Kernel(native, i, native.name) for i, spec in enumerate(native.kernel_specs())
        }
        # every kernel is also an attribute (`model.plant_rhs`), found in the instance's
        # dict (properties of the class keep their names)
        for name, kernel in self._kernels.items():
            self.__dict__.setdefault(name, kernel)

    @classmethod
    def from_file(cls, path: PathLike) -> "Model":
        """A model from a TOML model file (compiled kernels when its bytes match a built-in)."""
        return cls(os.fspath(path))

    @classmethod
    def _of(cls, native: _rs.NativeModel) -> "Model":
        m = cls.__new__(cls)
        m._attach(native)
        return m

    @property
    def name(self) -> str:
        """Model name."""
        return str(self._native.name)

    @property
    def file(self) -> str:
        """The model file the kernels come from."""
        return str(self._native.file)

    @property
    def compiled(self) -> bool:
        """Whether the kernels are compiled Rust (else interpreted from the file)."""
        return bool(self._native.compiled)

    @property
    def source(self) -> str:
        """The model file's text."""
        return str(self._native.source)

    @property
    def singularity_margin(self) -> float:
        """Margin (rad) to θ = ±π/2 inside which a kernel refuses a state."""
        return float(self._native.singularity_margin)

    @property
    def parameters(self) -> Dict[str, float]:
        """The identified parameters Θ: name → nominal value, in kernel order."""
        names, values = self._native.parameters()
        return dict(zip(names, values))

    @property
    def theta(self) -> np.ndarray:
        """The nominal Θ as an array (what the kernels' `params` argument takes)."""
        return np.array(self._native.parameters()[1], dtype=np.float64)

    @property
    def kernels(self) -> Dict[str, Kernel]:
        """Every generated kernel by name, with its inputs, output shape and documentation."""
        return dict(self._kernels)

    def kernel(self, name: str) -> Kernel:
        """One kernel by name (``ValueError`` naming the model's kernels if it has none)."""
        try:
            return self._kernels[name]
        except KeyError:
            raise ValueError(
                f"model `{self.name}` has no kernel `{name}` (kernels: {', '.join(self._kernels)})"
            ) from None

    def __getattr__(self, name: str) -> Kernel:
        kernels: Dict[str, Kernel] = self.__dict__.get("_kernels", {})
        if name in kernels:
            return kernels[name]
        raise AttributeError(f"model has no attribute or kernel {name!r}")

    def __dir__(self) -> List[str]:
        return sorted(set(super().__dir__()) | set(self._kernels))

    def __repr__(self) -> str:
        kind = "compiled" if self.compiled else "interpreted"
        return f"<auv.Model {self.name!r} ({kind}, {len(self._kernels)} kernels, {len(self.parameters)} parameters)>"


ScenarioLike = Union[str, "os.PathLike[str]", Mapping[str, Any], "Scenario"]


class Scenario:
    """A simulation scenario: a built-in name (``paper-ideal``, ``paper-adaptive``, …), a
    scenario file, or a dict with the scenario file's fields (``{"base": "paper-ideal",
    "duration": 10.0}``), optionally on another model (a compiled name or a model file)."""

    _native: _rs.NativeScenario

    def __init__(self, scenario: ScenarioLike, model: Optional[PathLike] = None) -> None:
        m = None if model is None else os.fspath(model)
        if isinstance(scenario, Scenario):
            self._native = scenario._native if m is None else _rs.NativeScenario(scenario.text, m, True)
        elif isinstance(scenario, Mapping):
            text = _rs.toml_from_json(json.dumps(dict(scenario), allow_nan=False))
            self._native = _rs.NativeScenario(text, m, True, "<dict>")
        else:
            self._native = _rs.NativeScenario(os.fspath(scenario), m)

    @property
    def name(self) -> str:
        """Scenario name."""
        return str(self._native.name)

    @property
    def text(self) -> str:
        """The scenario's TOML, as loaded."""
        return str(self._native.text)

    @property
    def duration(self) -> float:
        """Simulated duration [s]."""
        return float(self._native.duration)

    @property
    def model(self) -> Model:
        """The model the scenario runs."""
        return Model._of(self._native.model)

    def __repr__(self) -> str:
        return f"<auv.Scenario {self.name!r} on {self._native.model.name!r}, {self.duration:g} s>"


def _scenario(scenario: ScenarioLike, model: Optional[PathLike]) -> Scenario:
    if isinstance(scenario, Scenario) and model is None:
        return scenario
    return Scenario(scenario, model)


_ETA = ["x", "y", "z", "phi", "theta", "psi"]
_NU = ["u", "v", "w", "p", "q", "r"]


class SimulationResult:
    """One simulated run: the time series as numpy arrays and the summary as a dict.

    ``t`` (n,), ``eta`` and ``eta_d`` (n, 6: x, y, z, φ, θ, ψ), ``nu`` (n, 6: u … r),
    ``tau`` (n, 6), ``theta_hat`` (n, Θ; ``None`` for the ideal controller), ``data``
    (n, columns) with ``columns`` the names of ``timeseries.csv``, ``convergence`` (m, 3:
    t, metric distance, ‖s‖), and ``summary`` (the fields of ``summary.json``).
    """

    def __init__(self, raw: Mapping[str, Any]) -> None:
        self.columns: List[str] = list(raw["columns"])
        self.data: np.ndarray = raw["rows"]
        self.convergence: np.ndarray = raw["convergence"]
        self.summary: Dict[str, Any] = json.loads(raw["summary"])
        self.final_state: np.ndarray = raw["final_state"]
        hats = [i for i, c in enumerate(self.columns) if c.startswith("hat_")]
        self.parameter_names: List[str] = [self.columns[i][4:] for i in hats]
        self.theta_hat: Optional[np.ndarray] = self.data[:, hats] if hats else None
        self._files: _rs.NativeRun = raw["files"]

    def write(self, out: PathLike) -> None:
        """Write ``timeseries.csv``, ``convergence.csv`` and ``summary.json`` into ``out`` —
        the bytes ``auv simulate`` writes (wall-time fields aside), each file atomically."""
        self._files.write(os.fspath(out))

    def column(self, name: str) -> np.ndarray:
        """One column of ``timeseries.csv`` by name."""
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise ValueError(f"no column `{name}` (columns: {', '.join(self.columns)})") from None

    def _block(self, names: Sequence[str]) -> np.ndarray:
        return self.data[:, [self.columns.index(n) for n in names]]

    @property
    def t(self) -> np.ndarray:
        """Output times [s]."""
        return self.data[:, 0]

    @property
    def eta(self) -> np.ndarray:
        """Pose η = (x, y, z, φ, θ, ψ)."""
        return self._block(_ETA)

    @property
    def eta_d(self) -> np.ndarray:
        """Desired pose η_d."""
        return self._block([n + "_d" for n in _ETA])

    @property
    def nu(self) -> np.ndarray:
        """Body velocity ν = (u, v, w, p, q, r)."""
        return self._block(_NU)

    @property
    def tau(self) -> np.ndarray:
        """Commanded generalised force τ."""
        return self._block([f"tau{i}" for i in range(1, 7)])

    def to_pandas(self) -> Any:
        """The time series as a pandas DataFrame with the columns of ``timeseries.csv``."""
        import pandas as pd

        return pd.DataFrame(self.data, columns=self.columns)

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"<auv.SimulationResult {s['scenario']['name']!r}: {len(self.t)} rows, "
            f"rms position error {s['tracking']['rms_position_error']:.3g} m>"
        )


def _progress(
    progress: Union[bool, Callable[[Any, Any], Any], None], name: str, unit: str
) -> Optional[Callable[[Any, Any], Any]]:
    """A callable ``update(done, total)`` for ``progress=``: the caller's own, a tqdm bar
    when tqdm is installed, else one line on stderr; ``None`` for no progress."""
    if progress is None or progress is False:
        return None
    if callable(progress):
        return progress
    try:
        from tqdm.auto import tqdm
    except ImportError:

        def line(done: Any, total: Any) -> None:
            end = "\n" if done >= total else "\r"
            sys.stderr.write(f"{name}: {done:g} / {total:g} {unit}{end}")
            sys.stderr.flush()

        return line
    bar = tqdm(desc=name, unit=unit)

    def update(done: Any, total: Any) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return update


def simulate(
    scenario: ScenarioLike,
    model: Optional[PathLike] = None,
    progress: Union[bool, Callable[[float, float], Any], None] = None,
) -> SimulationResult:
    """Simulate a scenario (name, file, dict or :class:`Scenario`).

    ``progress=True`` shows a bar (tqdm when installed, else a line on stderr); a callable
    is called as ``progress(t, duration)`` about ten times a second. Ctrl-C (a notebook's
    interrupt) stops the run and raises ``KeyboardInterrupt``. A run that does not finish
    raises :class:`SimulationError` naming the time.
    """
    s = _scenario(scenario, model)
    return SimulationResult(_rs.simulate(s._native, _progress(progress, s.name, "s")))


class CheckReport(Record):
    """``auv check``: the model property checks (the fields of ``auv check --json``)."""

    passed: bool
    text: str

    def __init__(self, data: Mapping[str, Any], passed: bool, text: str) -> None:
        super().__init__(data)
        object.__setattr__(self, "passed", passed)
        object.__setattr__(self, "text", text)

    def __repr__(self) -> str:
        return f"<auv.CheckReport {'all checks passed' if self.passed else 'some checks FAILED'}>"


def check(model: Union[Model, PathLike]) -> CheckReport:
    """Check a model (``auv check``): M = Mᵀ ≻ 0, C skew-symmetric, D ⪰ 0 on the region, …"""
    m = model if isinstance(model, Model) else Model(os.fspath(model))
    data, passed, text = _rs.check(m._native)
    return CheckReport(json.loads(data), passed, text)


class Certificate(Record):
    """``auv certify``: the fields of ``certificate.json``; ``repr`` is the verdict line,
    ``proved`` whether it proves the run as configured (and every tube asked for)."""

    proved: bool
    verdict: str
    _files: _rs.NativeCertificate

    def __init__(self, data: Mapping[str, Any], verdict: str, proved: bool, files: _rs.NativeCertificate) -> None:
        super().__init__(data)
        object.__setattr__(self, "verdict", verdict)
        object.__setattr__(self, "proved", proved)
        object.__setattr__(self, "_files", files)

    def write(self, out: PathLike) -> None:
        """Write ``certificate.json`` and ``certificate.md`` into ``out`` — the bytes
        ``auv certify`` writes (wall-time fields aside), atomically."""
        self._files.write(os.fspath(out))

    def __repr__(self) -> str:
        return self.verdict


def certify(
    scenario: ScenarioLike,
    model: Optional[PathLike] = None,
    mismatch: Optional[Tuple[float, Sequence[str]]] = None,
    period: Optional[float] = None,
) -> Certificate:
    """Simulate and certify a scenario (``auv certify``).

    ``mismatch=(percent, names)`` adds the robust tube for every plant within ±percent of
    the named parameters (all of them for an empty list); ``period`` adds the
    sampled-data tube of the controller run with a zero-order hold at that period [s].
    """
    s = _scenario(scenario, model)
    box = None if mismatch is None else (float(mismatch[0]), [str(n) for n in mismatch[1]])
    data, verdict, proved, files = _rs.certify(s._native, box, None if period is None else float(period))
    return Certificate(json.loads(data), verdict, proved, files)


class ExciteReport(Record):
    """``auv excite``: the excitation design (the fields of ``excite.json``)."""

    def parameters_frame(self) -> Any:
        """The parameters before and after the design, as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.to_dict()["parameters"])

    def candidates_frame(self) -> Any:
        """Every candidate excitation and what its run showed, as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.to_dict()["candidates"])

    def __repr__(self) -> str:
        d = self.to_dict()
        return (
            f"<auv.ExciteReport {d['scenario']!r}: λ_min(Z(T)) {d['lambda_min_z_before']:.3g} → "
            f"{d['lambda_min_z_after']:.3g}>"
        )


def excite(
    scenario: ScenarioLike,
    model: Optional[PathLike] = None,
    frequencies: Optional[Sequence[float]] = None,
    amplitudes: Optional[Sequence[float]] = None,
    threads: int = 0,
) -> ExciteReport:
    """Design an excitation for an adaptive scenario (``auv excite``)."""
    s = _scenario(scenario, model)
    f = None if frequencies is None else [float(x) for x in frequencies]
    a = None if amplitudes is None else [float(x) for x in amplitudes]
    if a is not None and len(a) != 6:
        raise ValueError(f"amplitudes: one per axis of η_d (6), got {len(a)}")
    return ExciteReport(json.loads(_rs.excite(s._native, f, a, int(threads))))


def sweep(
    plan: PathLike,
    threads: int = 0,
    arrow: bool = False,
    parquet: Optional[PathLike] = None,
    progress: Union[bool, Callable[[int, int], Any], None] = None,
) -> Any:
    """Run every sample of a sweep plan (``auv sweep``) on ``threads`` threads (0: one per
    core) and return the table of ``sweep.parquet``: a pandas DataFrame, or with
    ``arrow=True`` a ``pyarrow.Table`` read from the same Parquet bytes the command line
    writes. ``parquet=path`` also writes those bytes (to a temporary name, then renamed).
    The rows and the bytes do not depend on the thread count. ``progress=True`` shows a
    bar (tqdm, else a stderr line), a callable is called as ``progress(done, total)``
    about ten times a second; Ctrl-C starts no new sample, lets the running ones finish
    and raises ``KeyboardInterrupt``."""
    columns, data_bytes = _rs.sweep(os.fspath(plan), int(threads), _progress(progress, os.fspath(plan), "samples"))
    if parquet is not None:
        target = os.fspath(parquet)
        partial = f"{target}.partial-{os.getpid()}"
        with open(partial, "wb") as f:
            f.write(data_bytes)
        os.replace(partial, target)
    if arrow:
        import pyarrow as pa
        import pyarrow.parquet as pq

        return pq.read_table(pa.BufferReader(data_bytes))
    import pandas as pd

    data: Dict[str, Any] = {}
    for name, kind, values in columns:
        if kind == "f64":
            data[name] = np.array([math.nan if v is None else v for v in values], dtype=np.float64)
        elif kind == "i64":
            data[name] = pd.array(values, dtype="Int64")
        elif kind == "bool":
            data[name] = np.array(values, dtype=bool)
        else:
            data[name] = pd.array(values, dtype=object)
    return pd.DataFrame(data)
