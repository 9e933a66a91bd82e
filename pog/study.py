"""Design studies: one model (or one case function) run over a parameter space.

A study is a *case* — a function ``params -> {metric: scalar}`` that runs one simulation —
and a *space* of parameter points: a full grid (:func:`grid`), an explicit list
(:func:`points`) or random / Latin-hypercube samples with a seed (:func:`samples`).
:class:`ModelCase` makes a case of a :class:`pog.CompiledModel` and named metrics of its
run. :meth:`Study.run` runs the cases on an executor — ``"serial"``, local processes
(``"processes"``, the default, every core) or a Dask cluster (``"dask"``, optional:
``pip install -e ".[dask]"``) — and appends each finished case to a CSV result store as it
arrives (flushed and synced), so that:

* an interrupted study, run again on the same store, recomputes nothing already stored;
* a failing case records its error text next to its parameters, and the study goes on;
* the table read back is the same on every executor: rows in the order of the space,
  each identified by its case id, a hash of its parameter values (:func:`case_id`).

The case is shipped to each worker once, not once per case: a process pool receives it in
its initializer, a Dask cluster by one broadcast. A case with a ``setup()`` method has it
called once per worker process (a module-level cache keyed by the case's token), which is
where heavy state (a compiled model, a closed loop) is built.

A case with a ``batch`` size and a ``run_batch(list of params) -> list of (metrics or
exception)`` method (:class:`ModelCase` with ``batch=B``) is sent to the workers in units of
up to ``batch`` cases, each unit one task and one append to the store; every executor runs
the same units, and the table is the same as without batches.

A :class:`ModelCase` with ``channels={name: dt}`` also keeps those channels of each run,
resampled every ``dt`` seconds, in one ``.npz`` file per case in the folder
``<store>.channels`` beside the store; a case's file is written (atomically) before its
row, so every stored row has its channels, and :meth:`StudyResult.channels` reads them.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import pathlib
import pickle
import sys
import time
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .errors import ParameterError, StudyError

__all__ = ["Study", "StudyResult", "Space", "ModelCase", "grid", "points", "samples",
           "case_id", "case_seed", "read_store", "EXECUTORS", "FIXED_COLUMNS"]

#: the executors of :meth:`Study.run`
EXECUTORS = ("serial", "processes", "dask")
#: the columns of every result store, before the parameters and the metrics
FIXED_COLUMNS = ("case_id", "index", "status", "error", "wall_s")
_DASK_HINT = 'pip install -e ".[dask]"  (or: pip install "dask[distributed]")'

Value = float | int | str


# ----------------------------------------------------------------------------------------
# Parameter spaces
# ----------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Space:
    """An ordered list of parameter points (``name → value``, SI or a text such as a cycle
    name); every point has the same ``names``."""

    names: tuple[str, ...]
    points: tuple[dict[str, Value], ...]
    kind: str = "points"

    def __len__(self) -> int:
        return len(self.points)

    def __iter__(self) -> Iterator[dict[str, Value]]:
        return iter(dict(p) for p in self.points)

    def __add__(self, other: "Space") -> "Space":
        if set(other.names) != set(self.names):
            raise StudyError("spaces with different parameters cannot be joined",
                             where=", ".join(other.names), hint="expected " +
                             ", ".join(self.names))
        return Space(self.names, self.points + other.points, "points")


def _value(name: str, v: Any) -> Value:
    if isinstance(v, (str, bool)):
        return v if isinstance(v, str) else int(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"parameter {name!r}: value {v!r} is neither a number nor a text",
                             where=name) from None
    if not math.isfinite(f):
        raise ParameterError(f"parameter {name!r}: value {v!r} is not finite", where=name)
    return f


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or not name or any(c in name for c in ",\n\r\"") \
            or name in FIXED_COLUMNS:
        raise ParameterError(f"parameter name {name!r} cannot be a column of the result store",
                             where=str(name), hint="use a name without commas, quotes or "
                             "newlines, other than " + ", ".join(FIXED_COLUMNS))
    return name


def grid(axes: Mapping[str, Sequence[Any]] | None = None, **more: Sequence[Any]) -> Space:
    """The full grid (Cartesian product) of the axes, the last axis varying fastest.

    ``grid({"R": [1, 2], "C": [0.1, 0.2, 0.3]})`` has 6 points."""
    axes = {**(axes or {}), **more}
    if not axes:
        raise StudyError("a grid needs at least one axis", hint='e.g. grid({"R": [1, 2]})')
    names = tuple(_check_name(k) for k in axes)
    values = []
    for k in names:
        vs = [_value(k, v) for v in np.atleast_1d(np.asarray(axes[k], dtype=object))]
        if not vs:
            raise StudyError(f"grid axis {k!r} has no values", where=k)
        values.append(vs)
    pts = tuple(dict(zip(names, combo)) for combo in itertools.product(*values))
    return Space(names, pts, "grid")


def points(rows: Iterable[Mapping[str, Any]]) -> Space:
    """An explicit list of parameter points (each a mapping with the same names)."""
    rows = [dict(r) for r in rows]
    if not rows:
        raise StudyError("an explicit list of points is empty")
    names = tuple(_check_name(k) for k in rows[0])
    for i, r in enumerate(rows):
        if set(r) != set(names):
            raise StudyError(f"point {i} has parameters {sorted(r)}, point 0 has "
                             f"{sorted(names)}", where=f"point {i}")
    return Space(names, tuple({k: _value(k, r[k]) for k in names} for r in rows), "points")


def samples(bounds: Mapping[str, tuple[float, float]], n: int, *, seed: int,
            method: str = "lhs", log: Sequence[str] = ()) -> Space:
    """``n`` samples of the box ``bounds`` (``name → (low, high)``), reproducible from
    ``seed``: ``method="lhs"`` a Latin hypercube (each parameter's range cut into ``n``
    equal strata, one sample in each; ``scipy.stats.qmc.LatinHypercube``), ``"random"``
    independent uniform draws. Parameters in ``log`` are sampled uniformly in ``log10``."""
    if method not in ("lhs", "random"):
        raise StudyError(f"unknown sampling method {method!r}", where="method",
                         hint="use 'lhs' or 'random'")
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise StudyError(f"number of samples must be a positive integer, got {n!r}",
                         where="n")
    names = tuple(_check_name(k) for k in bounds)
    if not names:
        raise StudyError("samples need at least one parameter range")
    lo, hi = [], []
    for k in names:
        try:
            a, b = (float(v) for v in bounds[k])
        except (TypeError, ValueError):
            raise StudyError(f"range of {k!r} must be (low, high), got {bounds[k]!r}",
                             where=k) from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise StudyError(f"range of {k!r} must have low < high, got {bounds[k]!r}", where=k)
        if k in log:
            if a <= 0:
                raise StudyError(f"log-sampled {k!r} needs a positive range", where=k)
            a, b = math.log10(a), math.log10(b)
        lo.append(a)
        hi.append(b)
    unknown = [k for k in log if k not in names]
    if unknown:
        raise StudyError(f"log names unknown parameter(s) {unknown}", where=", ".join(unknown))
    d = len(names)
    if method == "lhs":
        from scipy.stats import qmc
        unit = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n)
    else:
        unit = np.random.default_rng(seed).random((n, d))
    x = np.asarray(lo) + unit * (np.asarray(hi) - np.asarray(lo))
    pts = []
    for row in x:
        pts.append({k: float(10 ** v if k in log else v) for k, v in zip(names, row)})
    return Space(names, tuple(pts), method)


def case_id(params: Mapping[str, Any]) -> str:
    """The stable id of a case: a hash (16 hex digits) of its parameter names and values,
    independent of their order, of the executor and of the process."""
    canon = json.dumps({k: (repr(float(v)) if not isinstance(v, str) else v)
                        for k, v in sorted(params.items())}, sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def case_seed(params: Mapping[str, Any]) -> int:
    """A deterministic seed (0 ≤ seed < 2³²) for a stochastic case, from its case id: the
    same on every executor and every re-run."""
    return int(case_id(params)[:8], 16)


# ----------------------------------------------------------------------------------------
# Cases
# ----------------------------------------------------------------------------------------

def _reduce(kind: str, channel: str, res) -> float:
    y = np.asarray(res[channel], dtype=float)
    if kind == "final":
        return float(y[-1])
    if kind == "max":
        return float(np.max(y))
    if kind == "min":
        return float(np.min(y))
    if kind == "mean":
        from scipy.integrate import trapezoid
        span = res.t[-1] - res.t[0]
        return float(trapezoid(y, res.t) / span) if span > 0 else float(y[0])
    if kind == "rms":
        from scipy.integrate import trapezoid
        span = res.t[-1] - res.t[0]
        return float(np.sqrt(trapezoid(y**2, res.t) / span)) if span > 0 else abs(float(y[0]))
    if kind == "absmax":
        return float(np.max(np.abs(y)))
    raise AssertionError(kind)  # checked in ModelCase


_REDUCTIONS = ("final", "max", "min", "mean", "rms", "absmax")


def _check_channels(channels: Mapping[str, Any] | None, names: set[str],
                    model: str) -> dict[str, float]:
    if channels is None:
        return {}
    if not isinstance(channels, Mapping):
        raise StudyError(f"channels must map a channel name to a sampling interval (s), "
                         f"got {type(channels).__name__}", where="channels",
                         hint='e.g. channels={"v": 0.1}')
    out = {}
    for ch, dt in channels.items():
        if ch not in names:
            raise StudyError(f"channels: model {model!r} has no channel {ch!r}",
                             where=str(ch), hint="channels: " + ", ".join(sorted(names)))
        try:
            f = float(dt) if not isinstance(dt, bool) else float("nan")
        except (TypeError, ValueError):
            f = float("nan")
        if not (math.isfinite(f) and f > 0):
            raise StudyError(f"channel {ch!r}: the sampling interval must be a positive "
                             f"number of seconds, got {dt!r}", where=str(ch),
                             hint=f'e.g. channels={{"{ch}": 0.1}}')
        out[ch] = f
    return out


def _channel_grid(t_span: tuple[float, float], dt: float) -> np.ndarray:
    """The uniform grid ``t0, t0 + dt, …`` up to ``t1`` (``t1`` included when ``dt``
    divides the span, to rounding) on which a study keeps a channel."""
    t0, t1 = float(t_span[0]), float(t_span[1])
    n = int(math.floor((t1 - t0) / dt * (1.0 + 1e-12) + 1e-9))
    return np.minimum(t0 + dt * np.arange(n + 1), t1)


def _decimate(channels: Mapping[str, float], t_span, res) -> dict[str, tuple]:
    t = np.asarray(res.t, dtype=float)
    out = {}
    for ch, dt in channels.items():
        tg = _channel_grid(t_span, dt)
        out[ch] = (tg, np.interp(tg, t, np.asarray(res[ch], dtype=float)))
    return out


class _WithChannels(dict):
    """A case's metrics, carrying its decimated channels (``name → (t, values)``)."""

    def __init__(self, metrics: Mapping[str, Any], channels: dict[str, tuple]):
        super().__init__(metrics)
        self.channels = channels

    def __reduce__(self):
        return (_WithChannels, (dict(self), self.channels))


class ModelCase:
    """A case of a compiled model: parameters by name → :func:`pog.simulate` → metrics.

    ``metrics`` maps a metric name to ``"KIND:CHANNEL"`` with KIND one of ``final``,
    ``max``, ``min``, ``absmax``, ``mean`` and ``rms`` (time averages over the run,
    trapezoidal), or to a function ``f(result) -> float`` (module-level, so that it can be
    pickled for a process pool or a cluster). A study parameter that names a state
    (``x0:NAME``) sets its initial value; the others are parameter overrides
    (:meth:`pog.CompiledModel.parameter_vector`). ``simulate_options`` go to
    :func:`pog.simulate` (``inputs``, ``method``, ``rtol``…; picklable values).

    ``batch=B`` runs up to ``B`` cases per task in one call of the compiled kernel
    (:func:`pog.simulate_batch`, same results as one :func:`pog.simulate` per case); the
    model and the options must be batchable (else :class:`~pog.errors.BatchError` here),
    and the output grid (``t_eval`` or ``dt_out``) is required.

    ``channels`` maps a channel (state, input or output) to a sampling interval ``dt`` (s):
    each case keeps that channel on the uniform grid ``t0, t0 + dt, …`` up to ``t1``
    (linear interpolation of the run's output), stored beside the study's table
    (:meth:`StudyResult.channels`).
    """

    def __init__(self, compiled, t_span: tuple[float, float], metrics: Mapping[str, Any], *,
                 x0: Mapping[str, float] | None = None, batch: int | None = None,
                 channels: Mapping[str, float] | None = None,
                 **simulate_options: Any):
        from .compile import CompiledModel

        if not isinstance(compiled, CompiledModel):
            raise StudyError(f"ModelCase takes a pog.CompiledModel, got "
                             f"{type(compiled).__name__}", hint="use pog.compile_model(model)")
        if not metrics:
            raise StudyError("a model study needs at least one metric",
                             hint='e.g. metrics={"v_end": "final:v"}')
        names = set(compiled.state_names) | set(compiled.output_names) | \
            set(compiled.input_names)
        self.metrics: dict[str, Any] = {}
        for k, spec in metrics.items():
            _check_name(k)
            if isinstance(spec, str):
                kind, _, ch = spec.partition(":")
                if kind not in _REDUCTIONS or not ch:
                    raise StudyError(f"metric {k!r}: {spec!r} is not KIND:CHANNEL", where=k,
                                     hint="KIND is one of " + ", ".join(_REDUCTIONS))
                if ch not in names:
                    raise StudyError(f"metric {k!r}: model {compiled.meta['name']!r} has no "
                                     f"channel {ch!r}", where=k,
                                     hint="channels: " + ", ".join(sorted(names)))
                self.metrics[k] = (kind, ch)
            elif callable(spec):
                self.metrics[k] = spec
            else:
                raise StudyError(f"metric {k!r}: {spec!r} is neither KIND:CHANNEL nor a "
                                 "function of the result", where=k)
        #: the channels kept per case, name → sampling interval (s)
        self.channels: dict[str, float] = _check_channels(channels, names,
                                                          compiled.meta['name'])
        self.compiled = compiled
        self.t_span = tuple(float(v) for v in t_span)
        self.x0 = dict(x0 or {})
        self.options = simulate_options
        if batch is not None:
            from .simulation import check_batchable

            if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or \
                    batch < 1:
                raise StudyError(f"batch must be a positive integer (cases per task), got "
                                 f"{batch!r}", where="batch")
            check_batchable(compiled, method=simulate_options.get("method", "auto"),
                            inputs=simulate_options.get("inputs"), options=simulate_options)
            batch = int(batch)
        #: cases per task (None: one :func:`pog.simulate` per case)
        self.batch = batch

    @property
    def metric_names(self) -> list[str]:
        return list(self.metrics)

    def _split(self, params: Mapping[str, Any]) -> tuple[dict, dict]:
        x0 = dict(self.x0)
        over = {}
        for k, v in params.items():
            if k.startswith("x0:"):
                x0[k[3:]] = float(v)
            else:
                over[k] = v
        return x0, over

    def _metrics(self, res, full) -> dict[str, float]:
        out = {}
        for k, m in self.metrics.items():
            out[k] = _reduce(m[0], m[1], res) if isinstance(m, tuple) else float(m(full()))
        if self.channels:
            return _WithChannels(out, _decimate(self.channels, self.t_span, res))
        return out

    def __call__(self, params: Mapping[str, Any]) -> dict[str, float]:
        from .simulation import simulate

        x0, over = self._split(params)
        p = self.compiled.parameter_vector(over)
        res = simulate(self.compiled, self.t_span, x0 or None, p=p, progress=False,
                       **self.options)
        return self._metrics(res, lambda: res)

    def run_batch(self, cases: Sequence[Mapping[str, Any]]) -> list[dict | Exception]:
        """The metrics of each case (or the exception that ended it), the cases run in one
        :func:`pog.simulate_batch`: the same values as :meth:`__call__` case by case."""
        from .simulation import initial_state, simulate_batch

        cm = self.compiled
        sindex = {name: i for i, name in enumerate(cm.state_names)}
        out: list[Any] = [None] * len(cases)
        ps, xs, where = [], [], []
        for j, params in enumerate(cases):
            try:
                x0, over = self._split(params)
                ps.append(cm.parameter_vector(over))
                xs.append(initial_state(cm, x0 or None))
                where.append(j)
            except Exception as exc:  # this case only: as __call__ would raise it
                out[j] = exc
        if where:
            options = {k: v for k, v in self.options.items() if k != "progress"}
            try:
                br = simulate_batch(cm, self.t_span, np.array(ps), np.array(xs), **options)
            except Exception as exc:  # the whole batch (a bad option): every case
                for j in where:
                    out[j] = exc
                return out
            for k, j in enumerate(where):
                if br.errors[k] is not None:
                    out[j] = br.errors[k]
                    continue
                try:
                    out[j] = self._metrics(br.view(k), lambda k=k: br.case(k))
                except Exception as exc:
                    out[j] = exc
        return out


# ----------------------------------------------------------------------------------------
# One case on a worker (module-level: picklable, and the per-process cache lives here)
# ----------------------------------------------------------------------------------------

#: cases made ready in this process (their ``setup()`` done), by token
_READY: dict[str, Any] = {}


def _ready(token: str, case: Any) -> Any:
    """The case of ``token``, set up once in this process."""
    got = _READY.get(token)
    if got is None:
        setup = getattr(case, "setup", None)
        if callable(setup):
            setup()
        _READY[token] = got = case
    return got


def _init_worker(token: str, payload: bytes) -> None:
    """Process-pool initializer: receive the case once, and set it up."""
    _ready(token, pickle.loads(payload))


def _scalar(k: str, v: Any) -> float | str:
    if isinstance(v, str):
        return v
    if v is None:
        return float("nan")
    arr = np.asarray(v)
    if arr.shape != ():
        raise StudyError(f"metric {k!r} is not a scalar (shape {arr.shape})", where=k,
                         hint="return one number per metric (reduce channels in the case)")
    return float(arr)


def _outcome(out: Any, wall: float) -> dict[str, Any]:
    """A case's row outcome from what it returned (or the exception that ended it)."""
    try:
        if isinstance(out, BaseException):
            raise out
        if not isinstance(out, Mapping):
            raise StudyError(f"the case returned {type(out).__name__}, not a mapping of "
                             "metrics", hint="return {metric name: number}")
        metrics = {str(k): _scalar(str(k), v) for k, v in out.items()}
        done = {"status": "ok", "error": "", "wall_s": wall, "metrics": metrics}
        channels = out.channels if isinstance(out, _WithChannels) else None
        if channels:
            done["channels"] = {str(k): (np.asarray(t, dtype=float),
                                         np.asarray(y, dtype=float))
                                for k, (t, y) in channels.items()}
        return done
    except Exception as exc:  # the case failed: record it, go on
        text = f"{type(exc).__name__}: {exc}".replace("\r", " ").replace("\n", " ")
        return {"status": "error", "error": text, "wall_s": wall, "metrics": {}}


def _run_one(token: str, params: dict[str, Value], case: Any = None) -> dict[str, Any]:
    """Run one case; never raises for the case's own errors: they become the row's
    ``error`` (its type and message)."""
    fn = _ready(token, case) if case is not None else _READY[token]
    t0 = time.perf_counter()
    try:
        out = fn(dict(params))
    except Exception as exc:  # the case failed: record it, go on
        out = exc
    return _outcome(out, time.perf_counter() - t0)


def _run_unit(token: str, unit: list[dict[str, Value]], case: Any = None) -> list[dict]:
    """Run a unit of cases: one by one, or in one ``run_batch`` call when the case has
    a ``batch`` size (each case's ``wall_s`` is then its share of the batch)."""
    fn = _ready(token, case) if case is not None else _READY[token]
    if not getattr(fn, "batch", None) or not callable(getattr(fn, "run_batch", None)):
        return [_run_one(token, p, case) for p in unit]
    t0 = time.perf_counter()
    try:
        outs = list(fn.run_batch([dict(p) for p in unit]))
        if len(outs) != len(unit):
            raise StudyError(f"run_batch returned {len(outs)} results for {len(unit)} "
                             "cases", hint="return one result (or exception) per case")
    except Exception as exc:  # the batch itself failed: every case of it records why
        outs = [exc] * len(unit)
    share = (time.perf_counter() - t0) / len(unit)
    return [_outcome(o, share) for o in outs]


def _run_task(token: str, unit: list[dict[str, Value]]) -> list[dict]:
    return _run_unit(token, unit)


def _run_remote(case: Any, token: str, unit: list[dict[str, Value]]) -> list[dict]:
    return _run_unit(token, unit, case)


def _units(todo: list, case: Any, workers: int) -> list[list]:
    """The cases in task-sized units: one case each, or batches of at most the case's
    ``batch`` size, made smaller so that each of ``workers`` workers gets about four."""
    size = getattr(case, "batch", None)
    if not size or not callable(getattr(case, "run_batch", None)):
        return [[c] for c in todo]
    if workers > 1:
        size = max(1, min(int(size), math.ceil(len(todo) / (4 * workers))))
    return [todo[i:i + size] for i in range(0, len(todo), size)]


# ----------------------------------------------------------------------------------------
# The result store
# ----------------------------------------------------------------------------------------

def _cell(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("" if math.isnan(v) else repr(v))
    return str(v)


def _parse(text: str) -> float | str:
    if text == "":
        return float("nan")
    try:
        return float(text)
    except ValueError:
        return text


class _Store:
    """An append-only CSV file: a header line, then one line per finished case, each
    written whole, flushed and synced before the next case is taken."""

    def __init__(self, path: pathlib.Path, params: Sequence[str], metrics: Sequence[str] | None):
        self.path = path
        self.params = list(params)
        self.metrics = list(metrics) if metrics is not None else None
        self.header: list[str] | None = None
        self.done: dict[str, dict[str, Any]] = {}
        self._held: list[tuple[dict, dict]] = []
        if path.exists() and path.stat().st_size > 0:
            self._load()

    def _load(self) -> None:
        header, rows = _read_csv(self.path, repair=True)
        stored = _stored_parameters(self.path, header)
        if header[:len(FIXED_COLUMNS)] != list(FIXED_COLUMNS) or stored != self.params:
            raise StudyError(f"result store {self.path.name} belongs to another study "
                             f"(its columns: {', '.join(header)})", where=str(self.path),
                             hint="use a new store, or the same parameters as before")
        self.header = header
        self.metrics = header[len(FIXED_COLUMNS) + len(self.params):]
        for r in rows:
            self.done[r["case_id"]] = r

    def _write_header(self) -> None:
        self.header = list(FIXED_COLUMNS) + self.params + list(self.metrics or [])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # which columns are parameters: the CSV alone cannot say where they end
        _meta_path(self.path).write_text(json.dumps(
            {"parameters": self.params, "metrics": list(self.metrics or [])}) + "\n",
            encoding="utf-8")
        self._append(",".join(_quote(h) for h in self.header) + "\n", mode="w")

    def _append(self, text: str, mode: str = "a") -> None:
        with open(self.path, mode, encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    def add(self, cid: str, index: int, params: dict, outcome: dict) -> dict[str, Any]:
        return self.add_many([(cid, index, params, outcome)])[0]

    def add_many(self, items: Sequence[tuple[str, int, dict, dict]]) -> list[dict[str, Any]]:
        """Store finished cases ``(case id, index, params, outcome)``: one append (flushed
        and synced) for all of them."""
        lines: list[str] = []
        rows = [self._add(cid, i, p, o, lines) for cid, i, p, o in items]
        if lines:
            self._append("".join(lines))
        return rows

    def _add(self, cid: str, index: int, params: dict, outcome: dict,
             lines: list[str]) -> dict[str, Any]:
        if outcome["status"] == "ok":
            if self.metrics is None:
                self.metrics = list(outcome["metrics"])
            extra = [k for k in outcome["metrics"] if k not in self.metrics]
            if extra:
                outcome = {"status": "error", "wall_s": outcome["wall_s"], "metrics": {},
                           "error": f"StudyError: the case returned metric(s) {extra} not "
                                    f"in the store's columns {self.metrics}"}
        if self.header is None:
            if self.metrics is None:
                # no metric names yet (only failures so far): hold the row until a success
                # fixes the columns; a held failure lost to a kill is just run again
                self._held.append((dict(cid=cid, index=index, params=params), outcome))
                return self._row(cid, index, params, outcome)
            self._write_header()
            held, self._held = self._held, []
            for h, o in held:
                self._write_row(h["cid"], h["index"], h["params"], o, lines)
        return self._write_row(cid, index, params, outcome, lines)

    def _row(self, cid, index, params, outcome) -> dict[str, Any]:
        row = {"case_id": cid, "index": index, "status": outcome["status"],
               "error": outcome["error"], "wall_s": outcome["wall_s"]}
        row.update(params)
        for k in self.metrics or []:
            row[k] = outcome["metrics"].get(k, float("nan"))
        return row

    def _write_row(self, cid, index, params, outcome, lines: list[str]) -> dict[str, Any]:
        row = self._row(cid, index, params, outcome)
        lines.append(",".join(_quote(_cell(row[h])) for h in self.header) + "\n")
        self.done[cid] = row
        return row

    def close(self) -> None:
        if self._held:
            self.metrics = []
            self._write_header()
            lines: list[str] = []
            for h, o in self._held:
                self._write_row(h["cid"], h["index"], h["params"], o, lines)
            self._held = []
            self._append("".join(lines))


def _channels_dir(path: pathlib.Path) -> pathlib.Path:
    """The folder of a store's kept channels: one ``<case_id>.npz`` per case."""
    return path.with_name(path.name + ".channels")


def _write_channels(folder: pathlib.Path, cid: str, channels: Mapping[str, tuple]) -> None:
    """One case's channels, written whole or not at all (a temporary file, synced, then
    renamed over the final name)."""
    folder.mkdir(parents=True, exist_ok=True)
    names = list(channels)
    arrays: dict[str, np.ndarray] = {"names": np.array(names, dtype=str)}
    for j, k in enumerate(names):
        arrays[f"t{j}"], arrays[f"y{j}"] = channels[k]
    final = folder / f"{cid}.npz"
    tmp = folder / f".{cid}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_channels(path: pathlib.Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        names = [str(k) for k in z["names"]]
        return {k: (z[f"t{j}"], z[f"y{j}"]) for j, k in enumerate(names)}


def _has_channels(folder: pathlib.Path, cid: str, names: Sequence[str]) -> bool:
    f = folder / f"{cid}.npz"
    if not f.exists():
        return False
    try:
        with np.load(f, allow_pickle=False) as z:
            return set(names) <= {str(k) for k in z["names"]}
    except Exception:  # noqa: BLE001 - an unreadable file: the case runs again
        return False


def _meta_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(path.name + ".json")


def _stored_parameters(path: pathlib.Path, header: list[str]) -> list[str] | None:
    try:
        names = json.loads(_meta_path(path).read_text(encoding="utf-8"))["parameters"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    n = len(FIXED_COLUMNS)
    return list(names) if header[n:n + len(names)] == list(names) else None


def _quote(text: str) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow([text])
    return buf.getvalue()


def _read_csv(path: pathlib.Path, *, repair: bool = False) -> tuple[list[str], list[dict]]:
    raw = path.read_text(encoding="utf-8")
    if raw and not raw.endswith("\n"):
        # a line cut by a kill in the middle of its write: drop it (its case runs again)
        raw = raw[:raw.rfind("\n") + 1]
        if repair:
            with open(path, "r+", encoding="utf-8") as f:
                f.truncate(len(raw.encode("utf-8")))
    reader = csv.reader(io.StringIO(raw))
    try:
        header = next(reader)
    except StopIteration:
        raise StudyError(f"result store {path.name} has no header", where=str(path),
                         hint="delete the file and run the study again") from None
    rows = []
    for line in reader:
        if len(line) != len(header):
            continue
        r = dict(zip(header, line))
        out = {}
        for k, v in r.items():
            if k in ("case_id", "status", "error"):
                out[k] = v
            elif k == "index":
                out[k] = int(v)
            else:
                out[k] = _parse(v)
        rows.append(out)
    return header, rows


def read_store(path: str | os.PathLike) -> "StudyResult":
    """The table of a result store (``path``, with its column list ``path.json``), rows
    ordered by case index then case id (one row per case: the last one written wins)."""
    path = pathlib.Path(path)
    if not path.exists():
        raise StudyError(f"no result store {path}", where=str(path))
    header, rows = _read_csv(path)
    last = {r["case_id"]: r for r in rows}
    ordered = sorted(last.values(), key=lambda r: (r["index"], r["case_id"]))
    return StudyResult(header, ordered, parameters=_stored_parameters(path, header),
                       computed=0, path=path)


# ----------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------

class StudyResult:
    """The table of a study: one row per case (a dict by column), in the space's order.

    ``computed`` is how many cases this run computed (the others came from the store)."""

    def __init__(self, columns: Sequence[str], rows: list[dict], *, parameters, computed: int,
                 path: pathlib.Path | None, n_fixed: int = len(FIXED_COLUMNS)):
        self.columns = list(columns)
        self.rows = rows
        self.parameters = list(parameters) if parameters is not None else None
        self.metrics = (self.columns[n_fixed + len(self.parameters):]
                        if self.parameters is not None else None)
        self.computed = computed
        self.path = path

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, column: str) -> np.ndarray:
        """A column as an array (numbers as floats, texts as objects)."""
        if column not in self.columns:
            raise StudyError(f"no column {column!r}", where=column,
                             hint="columns: " + ", ".join(self.columns))
        vals = [r.get(column) for r in self.rows]
        try:
            return np.asarray(vals, dtype=float)
        except (TypeError, ValueError):
            return np.asarray(vals, dtype=object)

    @property
    def ok(self) -> list[dict]:
        return [r for r in self.rows if r["status"] == "ok"]

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != "ok"]

    def table(self, *, timing: bool = False) -> list[tuple]:
        """The rows as tuples in column order; without ``timing`` the ``wall_s`` column is
        left out, so that the same study gives the same table on every executor."""
        cols = [c for c in self.columns if timing or c != "wall_s"]
        return [tuple(_cell(r.get(c)) if isinstance(r.get(c), float) else r.get(c)
                      for c in cols) for r in self.rows]

    def best(self, metric: str, *, minimize: bool = True) -> dict | None:
        """The successful row with the smallest (or largest) finite ``metric``."""
        ok = [r for r in self.ok if isinstance(r.get(metric), float)
              and math.isfinite(r[metric])]
        if not ok:
            return None
        return (min if minimize else max)(ok, key=lambda r: r[metric])

    def channels(self, case: str | int | Mapping[str, Any]) -> dict[str, tuple[np.ndarray,
                                                                             np.ndarray]]:
        """The channels kept for one case (``ModelCase(..., channels=...)``), ``name →
        (t, values)``; ``case`` is a case id, a row of the table or a row number."""
        if isinstance(case, Mapping):
            cid = case.get("case_id")
        elif isinstance(case, (int, np.integer)) and not isinstance(case, bool):
            if not -len(self.rows) <= case < len(self.rows):
                raise StudyError(f"no row {case} in a table of {len(self.rows)} rows",
                                 where=str(case))
            cid = self.rows[case]["case_id"]
        else:
            cid = case
        row = next((r for r in self.rows if r["case_id"] == cid), None)
        if row is None:
            raise StudyError(f"no case {cid!r} in this table", where=str(cid),
                             hint="pass a case id, a row of the table or a row number")
        if self.path is None:
            raise StudyError("this table has no result store, hence no channels",
                             where=str(cid))
        f = _channels_dir(self.path) / f"{cid}.npz"
        if not f.exists():
            why = (f"it failed ({row['error']})" if row["status"] != "ok" else
                   "its study kept no channels (ModelCase(..., channels={name: dt}))")
            raise StudyError(f"case {cid} has no stored channels: {why}", where=str(f))
        return _read_channels(f)

    def to_csv(self, path: str | os.PathLike) -> pathlib.Path:
        """The table, in order, as a new CSV file."""
        path = pathlib.Path(path)
        with open(path, "w", encoding="utf-8", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for r in self.rows:
                w.writerow([_cell(r.get(c)) for c in self.columns])
        return path

    def __repr__(self) -> str:
        return (f"<StudyResult {len(self.rows)} cases, {len(self.failed)} failed, "
                f"{self.computed} computed now>")


# ----------------------------------------------------------------------------------------
# Progress
# ----------------------------------------------------------------------------------------

class _Progress:
    """``done/total cases, rate, time left`` on one stderr line (a callback may replace it)."""

    def __init__(self, total: int, already: int, enabled: bool | Callable):
        self.total, self.done, self.fresh = total, already, 0
        self.start = time.perf_counter()
        self.callback = enabled if callable(enabled) else None
        self.enabled = bool(enabled)
        self.last = 0.0

    def step(self) -> None:
        self.done += 1
        self.fresh += 1
        el = time.perf_counter() - self.start
        rate = self.fresh / el if el > 0 else float("inf")
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        if self.callback is not None:
            self.callback(self.done, self.total, rate, left)
        elif self.enabled and (el - self.last > 0.5 or self.done == self.total):
            self.last = el
            sys.stderr.write(f"\r{self.done}/{self.total} cases, {rate:.2f} cases/s, "
                             f"{left:.0f} s left   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.callback is None and self.fresh:
            sys.stderr.write("\n")
            sys.stderr.flush()


# ----------------------------------------------------------------------------------------
# The study
# ----------------------------------------------------------------------------------------

class Study:
    """A case (``params -> {metric: scalar}``; e.g. a :class:`ModelCase`) over a
    :class:`Space`.

    ``metrics``: the metric names (the store's columns); default: those of a
    :class:`ModelCase`, else those the first successful case returns.
    """

    def __init__(self, case: Callable[[dict], Mapping[str, Any]], space: Space, *,
                 metrics: Sequence[str] | None = None, name: str | None = None):
        if not callable(case):
            raise StudyError(f"a study's case must be callable, got {type(case).__name__}",
                             hint="pass a function params -> {metric: value}, or a "
                                  "pog.study.ModelCase")
        if not isinstance(space, Space):
            raise StudyError(f"a study's space must be a pog.study.Space, got "
                             f"{type(space).__name__}",
                             hint="use pog.study.grid, points or samples")
        self.case = case
        self.space = space
        self.metrics = list(metrics) if metrics is not None else \
            getattr(case, "metric_names", None)
        self.name = name or getattr(case, "__name__", type(case).__name__)

    def cases(self) -> list[tuple[str, int, dict]]:
        """``(case id, index, params)`` of every point; duplicates run once."""
        seen, out = set(), []
        for i, p in enumerate(self.space.points):
            cid = case_id(p)
            if cid not in seen:
                seen.add(cid)
                out.append((cid, i, dict(p)))
        return out

    def run(self, store: str | os.PathLike, *, executor: str = "processes",
            workers: int | None = None, client: Any = None, scheduler: str | None = None,
            retry_failed: bool = False, progress: bool | Callable = False,
            mp_context: Any = None) -> StudyResult:
        """Run every case not already in ``store`` (a CSV path) and return the whole table.

        ``executor``: ``"serial"`` (this process), ``"processes"`` (a local process pool of
        ``workers`` processes, default every core) or ``"dask"`` (a ``distributed.Client``
        given as ``client``, or the ``scheduler`` address ``"tcp://host:8786"``).
        ``retry_failed`` runs the cases stored as failed again. ``progress``: ``True`` for a
        line on stderr, or a function ``(done, total, rate /s, seconds left)``.
        """
        if executor not in EXECUTORS:
            raise StudyError(f"unknown executor {executor!r}", where="executor",
                             hint="use " + ", ".join(EXECUTORS))
        if (client is not None or scheduler is not None) and executor != "dask":
            executor = "dask"
        if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
            raise StudyError(f"workers must be a positive integer, got {workers!r}",
                             where="workers")
        path = pathlib.Path(store)
        st = _Store(path, self.space.names, self.metrics)
        keeps = list(getattr(self.case, "channels", None) or ()) \
            if isinstance(self.case, ModelCase) else []

        def stored(cid: str) -> bool:
            row = st.done.get(cid)
            if row is None or (retry_failed and row["status"] != "ok"):
                return False
            # a row without the channels this study keeps (a store of an earlier study
            # without them) runs again
            return not (keeps and row["status"] == "ok" and
                        not _has_channels(_channels_dir(path), cid, keeps))

        todo = [c for c in self.cases() if not stored(c[0])]
        bar = _Progress(len(self.cases()), len(self.cases()) - len(todo), progress)
        token = hashlib.sha256(f"{id(self.case)}:{time.time_ns()}:{os.getpid()}"
                               .encode()).hexdigest()[:16]
        try:
            if todo:
                runner = {"serial": self._serial, "processes": self._processes,
                          "dask": self._dask}[executor]
                runner(todo, st, bar, token, workers=workers, client=client,
                       scheduler=scheduler, mp_context=mp_context)
        finally:
            st.close()
            bar.close()
            _READY.pop(token, None)
        rows = []
        for cid, i, p in self.cases():
            r = dict(st.done[cid])
            r["index"] = i
            rows.append(r)
        return StudyResult(st.header or list(FIXED_COLUMNS) + list(self.space.names),
                           rows, parameters=self.space.names, computed=len(todo), path=path)

    # -- executors --------------------------------------------------------------------
    @staticmethod
    def _store_unit(st, bar, unit, outcomes) -> None:
        for (cid, _, _), o in zip(unit, outcomes):
            if o.get("channels"):  # before the row: a stored row always has its channels
                _write_channels(_channels_dir(st.path), cid, o.pop("channels"))
        st.add_many([(cid, i, p, o) for (cid, i, p), o in zip(unit, outcomes)])
        for _ in unit:
            bar.step()

    def _serial(self, todo, st, bar, token, **_):
        _ready(token, self.case)
        for unit in _units(todo, self.case, 1):
            self._store_unit(st, bar, unit, _run_task(token, [p for _, _, p in unit]))

    def _processes(self, todo, st, bar, token, *, workers, mp_context, **_):
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        try:
            payload = pickle.dumps(self.case)
        except Exception as exc:
            raise StudyError(f"the case cannot be sent to worker processes: {exc}",
                             hint="define the case function at module level (not a lambda "
                                  "or a closure), or use executor='serial'") from None
        n = min(workers or os.cpu_count() or 1, len(todo))
        units = _units(todo, self.case, n)
        n = min(n, len(units))
        pool = ProcessPoolExecutor(max_workers=n, initializer=_init_worker,
                                   initargs=(token, payload), mp_context=mp_context)
        try:
            futures = {pool.submit(_run_task, token, [p for _, _, p in u]): u for u in units}
            for fut in as_completed(futures):
                try:
                    outcomes = fut.result()
                except BrokenProcessPool:
                    raise StudyError("a worker process died (killed, or out of memory); the "
                                     "finished cases are stored", where=str(st.path),
                                     hint="run the study again to resume") from None
                self._store_unit(st, bar, futures[fut], outcomes)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)

    def _dask(self, todo, st, bar, token, *, client, scheduler, **_):
        try:
            import distributed
        except ImportError:
            raise StudyError("executor 'dask' needs dask.distributed, which is not installed",
                             where="executor", hint=_DASK_HINT) from None
        own = client is None
        if own:
            if scheduler is None:
                raise StudyError("executor 'dask' needs a client or a scheduler address",
                                 where="scheduler",
                                 hint="pass client=distributed.Client(...) or "
                                      "scheduler='tcp://host:8786'")
            client = distributed.Client(scheduler)
        try:
            # one copy of the case per worker, not one per task
            remote = client.scatter(self.case, broadcast=True, hash=False)
            try:
                n = max(1, sum(client.nthreads().values()))
            except Exception:  # noqa: BLE001 - the batch size only balances the load
                n = 1
            futures = {}
            for unit in _units(todo, self.case, n):
                f = client.submit(_run_remote, remote, token, [p for _, _, p in unit],
                                  pure=False, key=f"pog-case-{token}-{unit[0][0]}")
                futures[f] = unit
            try:
                for fut in distributed.as_completed(list(futures)):
                    unit = futures[fut]
                    try:
                        outcomes = fut.result()
                    except Exception as exc:  # the worker itself was lost
                        outcomes = [{"status": "error", "wall_s": float("nan"),
                                     "metrics": {}, "error": f"{type(exc).__name__}: {exc}"}
                                    for _ in unit]
                    self._store_unit(st, bar, unit, outcomes)
            except BaseException:
                client.cancel(list(futures))
                raise
        finally:
            if own:
                client.close()
