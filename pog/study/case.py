"""Cases of a compiled model: parameters by name → one run → named scalar metrics.

:class:`ModelCase` runs :func:`pog.simulate` (or, ``batch=B``, :func:`pog.simulate_batch`
for up to ``B`` cases at once) and reduces the run's channels to metrics ``KIND:CHANNEL``:

* ``final``: ``y(t1)``; ``max``, ``min``, ``absmax``: over the output samples;
* ``mean``: ``(1/(t1 − t0)) ∫ y dt``; ``rms``: ``sqrt((1/(t1 − t0)) ∫ y² dt)``
  (trapezoidal rule on the output grid; both in the unit of ``y``).

Kept channels (``channels={name: dt}``) are decimated to the uniform grid
``t0, t0 + dt, …, ≤ t1`` by linear interpolation of the run's output.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping, Sequence, cast

import numpy as np

from ..errors import StudyError
from .space import _check_name

if TYPE_CHECKING:
    from ..compile import CompiledModel

__all__ = ["ModelCase", "REDUCTIONS"]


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


#: the metric reductions ``KIND`` of ``"KIND:CHANNEL"``
REDUCTIONS = ("final", "max", "min", "mean", "rms", "absmax")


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


def _plain(value: Any) -> Any:
    """``value`` as JSON values: arrays as lists, functions by their qualified name."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if callable(value):
        return f"{getattr(value, '__module__', '?')}.{getattr(value, '__qualname__', '?')}"
    return repr(value)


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

    def __init__(self, compiled: CompiledModel, t_span: tuple[float, float],
                 metrics: Mapping[str, Any], *, x0: Mapping[str, float] | None = None,
                 batch: int | None = None, channels: Mapping[str, float] | None = None,
                 **simulate_options: Any):
        from ..compile import CompiledModel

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
                if kind not in REDUCTIONS or not ch:
                    raise StudyError(f"metric {k!r}: {spec!r} is not KIND:CHANNEL", where=k,
                                     hint="KIND is one of " + ", ".join(REDUCTIONS))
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
        # the length is checked by Problem.build below
        self.t_span = cast("tuple[float, float]", tuple(float(v) for v in t_span))
        self.x0 = dict(x0 or {})
        self.options = simulate_options
        # every option is checked here, once, by the constructor each run goes through
        # (an unknown or invalid one would otherwise fail every row of the study)
        from ..simulation import Problem
        Problem.build(compiled, self.t_span, self.x0 or None, **simulate_options)
        if batch is not None:
            from ..simulation import check_batchable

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

    def definition(self) -> dict[str, Any]:
        """What defines this case besides the swept values (the study's store records it,
        :attr:`pog.study.Study.definition`): the model (name and a content hash of its
        compiled structure and default parameter values), the time span, the initial
        values, the metrics and the solver options (not the kept channels: a stored row
        without them runs again)."""
        from ..io.origin import content_hash

        meta = self.compiled.meta
        model = {k: meta.get(k) for k in ("key", "parameter_defaults", "runtime_defaults")}
        return {"model": meta.get("name"), "model_hash": content_hash(_plain(model)),
                "t_span": list(self.t_span), "x0": _plain(self.x0),
                "metrics": {k: ":".join(m) if isinstance(m, tuple) else _plain(m)
                            for k, m in self.metrics.items()},
                "options": _plain(self.options)}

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
        from ..simulation import simulate

        x0, over = self._split(params)
        p = self.compiled.parameter_vector(over)
        res = simulate(self.compiled, self.t_span, x0 or None, p=p, progress=False,
                       **self.options)
        return self._metrics(res, lambda: res)

    def run_batch(self, cases: Sequence[Mapping[str, Any]]) -> list[dict | Exception]:
        """The metrics of each case (or the exception that ended it), the cases run in one
        :func:`pog.simulate_batch`: the same values as :meth:`__call__` case by case."""
        from ..simulation import initial_state, simulate_batch

        cm = self.compiled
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

