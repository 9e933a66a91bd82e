"""FMU export: a pog model, reduced model or closed loop as an FMI 2.0 unit.

:func:`to_fmu` writes a Functional Mock-up Unit (a zip archive, ``.fmu``) for Model
Exchange, Co-Simulation or both, built on pog's generated C code: the model
``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)`` of :mod:`pog.compile`, with
``ẋ = L⁻¹ r`` solved by the band LU of pog's kernels (Model Exchange) or integrated by pog's
compiled Rodas4 inside the unit (Co-Simulation). The archive holds ``modelDescription.xml``
(:mod:`~pog.export.fmu.description`), the Linux x86-64 binary and its C sources
(:mod:`~pog.export.fmu.build`), so that it can be rebuilt on another platform.

What the unit can represent is checked before anything is written: every input is an FMI
input (a start value may be given; a Python function of time cannot run in the unit), every
time-varying parameter is given as an expression of ``t`` (compiled in), and the unit's
events are the control blocks' zero crossings and schedules and the run's zero crossings
written as expressions (a Python event function or reset is refused). See ``docs/fmu.md``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pathlib
import re
import tempfile
import uuid
import zipfile
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from ...errors import FMUError, ParameterError
from ...io import atomic_path
from ...names import suggest
from .build import SOURCE_FILES, build_binary, data_header, unit_sources
from .description import dependencies, layout, model_description

__all__ = ["to_fmu", "KINDS"]

#: the kinds of unit :func:`to_fmu` writes
KINDS = ("me", "cs", "both")


def _identifier(name: str) -> str:
    """A C identifier from a model name (the unit's ``modelIdentifier``)."""
    ident = re.sub(r"\W", "_", name, flags=re.ASCII) or "pog_model"
    return ident if not ident[0].isdigit() else f"m_{ident}"


def _state_unit(slot: Any, parameters: Mapping[str, Any]) -> str:
    """The SI unit of a store's state from its energy ``E = ½ c x²`` (J) and the unit of
    its coefficient ``c`` (a product of powers of parameters): ``[x] = (J / [c])^½``, e.g.
    A for an inductance (H), V for a capacitance (F), N for a compliance (m/N); ``""``
    when the coefficient is not such a product or the root is not a unit (angles are
    counted as 1, as in SI)."""
    from ...units import Dimension, dimension

    c = slot.coefficient
    if c.shape != (1, 1):
        return ""
    exps = [0] * 9
    factors = sp.Mul.make_args(sp.sympify(c[0, 0]))
    by_symbol = {p.symbol: p for p in parameters.values() if not p.time_varying}
    for f in factors:
        base, power = f.as_base_exp()
        if base.is_Number:
            continue
        par = by_symbol.get(base)
        if par is None or not power.is_Integer:
            return ""
        try:
            d = dimension(par.unit or "")
        except Exception:  # noqa: BLE001 - a unit pog read once; no unit rather than fail
            return ""
        exps = [a + int(power) * b for a, b in zip(exps, d.exponents)]
    joule = (2, 1, -2, 0, 0, 0, 0)
    half = [joule[i] - exps[i] for i in range(7)]
    if any(v % 2 for v in half) or not any(exps[:7]):
        return ""
    return Dimension(tuple(v // 2 for v in half) + (0, 0)).base_form


def _descriptions(model: Any, spec: Any) -> tuple[dict[str, str], dict[str, str]]:
    """(descriptions, units) by variable name, from the model (or the closed loop's
    plant): a parameter's own, a state's store (its type, name and description, and the
    unit from its energy)."""
    plant = getattr(model, "plant", model)
    desc: dict[str, str] = {}
    units: dict[str, str] = {}
    parameters = getattr(plant, "parameters", None) or {}
    for name, p in parameters.items():
        if getattr(p, "description", ""):
            desc[name] = p.description
        units[name] = getattr(p, "unit", "") or ""
    for slot in getattr(plant, "slots", ()):
        what = plant.descriptions.get(slot.name, "")
        unit = _state_unit(slot, parameters)
        for i in slot.indices:
            if i < len(spec.state_names):
                name = spec.state_names[i]
                desc[name] = f"state of the {slot.type_name} {slot.name}" + \
                    (f" ({what})" if what else "")
                if unit:
                    units[name] = unit
    return desc, units


def _check_inputs(spec: Any, inputs: Mapping[str, Any] | None) -> np.ndarray:
    """The start values of the inputs; a Python function (or a table called as one) is
    refused: the unit's inputs come from the importing tool."""
    u0 = np.zeros(len(spec.input_names))
    for name, value in (inputs or {}).items():
        if name not in spec.input_names:
            raise FMUError(f"unknown input {name!r} of model {spec.name!r}", where=name,
                           hint=suggest(name, spec.input_names, what="inputs",
                                        empty="the model has no input"))
        if callable(value) or not isinstance(value, (int, float, np.floating, np.integer)):
            what = "a Python function" if callable(value) else type(value).__name__
            raise FMUError(f"input {name!r} is given as {what}, which cannot run inside an "
                           "FMU", where=name,
                           hint="leave it an FMI input, driven by the importing tool, with a "
                                "number here as its start value; or build the signal into the "
                                "model with pog.blocks (TimeTable, Expression) in a ClosedLoop")
        u0[spec.input_names.index(name)] = float(value)
    return u0


def _time_functions(spec: Any, params: Mapping[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The system with the time-varying parameters of ``params`` compiled in as expressions
    of ``t``, and the constant parameters' values; a Python function is refused, and so is a
    time-varying parameter left without an expression."""
    from ...compile import with_time_functions

    exprs: dict[str, Any] = {}
    consts: dict[str, Any] = {}
    for name, value in params.items():
        if name in spec.time_varying:
            if callable(value):
                raise FMUError(f"time-varying parameter {name!r} is a Python function: it "
                               "cannot run inside an FMU", where=name,
                               hint="give it as an expression of t, such as "
                                    "'1 + 0.1*sin(t)', or drive it by a block "
                                    "(pog.blocks.TimeTable) in a ClosedLoop")
            exprs[name] = sp.Float(float(value)) if isinstance(value, (int, float)) else value
        else:
            consts[name] = value
    spec = with_time_functions(spec, exprs)
    if spec.time_varying:
        names = ", ".join(sorted(spec.time_varying))
        raise FMUError(f"time-varying parameter(s) {names} of model {spec.name!r} have no "
                       "value the unit can compute", where=names,
                       hint="give each as an expression of t in params=, such as "
                            "'0.5 + 0.1*t', or drive it by a block in a pog.blocks.ClosedLoop")
    return spec, consts


def _user_events(spec: Any, events: Sequence[Any] | None) -> tuple[Any, list[tuple]]:
    """The system with the zero-crossing functions of the run's events (``events=`` of
    :func:`pog.simulate`) added, and ``(function index, direction, terminal)`` of each. A
    :class:`~pog.ZeroCrossing` given as an expression text of the state names and ``t``,
    without a reset, is an event indicator of the unit (a terminal one ends the run); a
    Python event function or reset cannot run in the unit and is refused."""
    import dataclasses

    from ...expr import TIME, parse_expression
    from ...simulation.events import Scheduled, ZeroCrossing

    hint = ("give a ZeroCrossing as an expression text of the state names and t, such as "
            "'w - 1', without a reset; or model the switching as a control block of a "
            "pog.blocks.ClosedLoop, a StateMachine, Hysteresis or ScheduledSwitch, whose zero "
            "crossings become event indicators and schedules time events")
    added: dict[str, sp.Expr] = {}
    out: list[tuple] = []
    symbols: dict[str, Any] = dict(zip(spec.state_names, spec.states))
    symbols["t"] = TIME
    for e in events or ():
        name = str(getattr(e, "name", repr(e)))
        if not isinstance(e, (ZeroCrossing, Scheduled)):
            raise FMUError(f"event {name!r} is a {type(e).__name__}, not a pog.ZeroCrossing",
                           where=name, hint=hint)
        if e.reset is not None:
            raise FMUError(f"event {name!r} has a reset, a Python function, which cannot run "
                           "inside an FMU", where=name, hint=hint)
        if isinstance(e, Scheduled):
            continue  # without a reset it changes nothing: the unit has nothing to do
        if not isinstance(e.function, str):
            raise FMUError(f"event {name!r} is a Python event function, which cannot run "
                           "inside an FMU", where=name, hint=hint)
        expr = parse_expression(e.function, symbols=symbols, allow_unknown=False,
                                where=f"event {name!r}")
        out.append((len(spec.events) + len(added), int(e.direction), bool(e.terminal)))
        added[f"event:{name}"] = expr
    if added:
        spec = dataclasses.replace(spec, events={**spec.events, **added})
    return spec, out


def _number(name: str, value: Any, *, infinite: bool = False) -> float:
    """``value`` as a float, finite unless ``infinite``; else an :class:`FMUError`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FMUError(f"{name} must be a number, got {value!r}", where=name) from None
    if v != v or (math.isinf(v) and not infinite):
        raise FMUError(f"{name} must be a finite number, got {value!r}", where=name)
    return v


def _add(z: zipfile.ZipFile, name: str, data: bytes, mode: int = 0o644) -> None:
    """One member of the archive, readable by all (and the binary executable)."""
    info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o100000 | mode) << 16
    z.writestr(info, data)


def to_fmu(model: Any, path: str | os.PathLike, *, kind: str = "both",
           params: Mapping[str, Any] | None = None, x0: Any = None,
           inputs: Mapping[str, Any] | None = None, events: Sequence[Any] | None = None,
           start_time: float = 0.0, stop_time: float = 1.0, rtol: float = 1e-6,
           atol: float = 1e-9, max_step: float = float("inf"),
           cache_dir: str | os.PathLike | None = None) -> pathlib.Path:
    """Write ``model`` (a :class:`pog.Model`, a reduced model, a
    :class:`pog.blocks.ClosedLoop` or a :class:`~pog.compile.SystemSpec`) as an FMI 2.0
    unit at ``path`` (``.fmu``) and return the path.

    ``kind``: ``"me"`` (Model Exchange: the importing tool integrates ``ẋ = L⁻¹ r``), ``"cs"``
    (Co-Simulation: each communication step is integrated inside the unit by pog's compiled
    Rodas4 with ``rtol``/``atol`` and ``max_step`` (s), the inputs held over the step) or
    ``"both"``. ``params`` gives parameter values (the start values of the unit's tunable
    parameters) and time-varying parameters as expressions of ``t``; ``x0`` the initial
    state (a mapping by name or all values; 0 otherwise), ``inputs`` the start values of the
    inputs (numbers). ``start_time``/``stop_time`` (s) and ``rtol`` form the unit's default
    experiment. The unit's events are its control blocks' (zero crossings: event
    indicators; schedules: time events) and ``events``, the events of :func:`pog.simulate`
    that a unit can hold: a :class:`~pog.ZeroCrossing` given as an expression text of the
    state names and ``t``, without a reset (a terminal one ends the run).

    Refused before anything is written, with :class:`~pog.errors.FMUError` naming the
    element: an input or a time-varying parameter given as a Python function, a
    time-varying parameter without an expression, an event with a Python function or
    reset.
    Missing parameter values raise :class:`~pog.errors.ParameterError`; a missing C
    compiler :class:`~pog.errors.CompilerError`."""
    from ... import __version__
    from ...compile import compile_model
    from ...compile.spec import as_spec
    from ...simulation.problem import discrete_start, initial_state

    if kind not in KINDS:
        raise FMUError(f"unknown kind of unit {kind!r}", where="kind",
                       hint="use 'me' (Model Exchange), 'cs' (Co-Simulation) or 'both'")
    start_time, stop_time = _number("start_time", start_time), _number("stop_time", stop_time)
    if not stop_time > start_time:
        raise FMUError(f"stop_time {stop_time!r} must be after start_time {start_time!r}",
                       where="stop_time")
    for opt, v in (("rtol", rtol), ("atol", atol), ("max_step", max_step)):
        if not _number(opt, v, infinite=opt == "max_step") > 0:
            raise FMUError(f"{opt} must be > 0, got {v!r}", where=opt)
    path = pathlib.Path(path)
    if path.is_dir():
        raise FMUError(f"{str(path)!r} is a folder, not a file", where=str(path),
                       hint="give the name of the .fmu file to write")
    spec = as_spec(model)
    spec, user_events = _user_events(spec, events)
    spec, consts = _time_functions(spec, dict(params or {}))
    u0 = _check_inputs(spec, inputs)
    compiled = compile_model(spec, backend="c", cache_dir=cache_dir)
    p0 = compiled.parameter_vector(consts)
    if not np.all(np.isfinite(p0)):
        bad = compiled.parameter_names[int(np.flatnonzero(~np.isfinite(p0))[0])]
        raise ParameterError(f"parameter {bad!r} is not finite", where=bad)
    xs = initial_state(compiled, x0)
    w0 = discrete_start(compiled, -np.inf)  # the blocks' initial values; the unit applies
    # the schedule up to its start time itself
    desc, units = _descriptions(model, spec)
    lay = layout(compiled, xs, u0, p0, desc, units)
    deps = dependencies(compiled, spec, lay)
    ident = _identifier(spec.name)
    key = json.dumps([compiled.meta["key"], list(map(float, p0)), list(map(float, xs)),
                      list(map(float, u0)), kind, rtol, atol], sort_keys=True)
    guid = "{" + str(uuid.UUID(hashlib.sha256(key.encode()).hexdigest()[:32])) + "}"
    me, cs = kind in ("me", "both"), kind in ("cs", "both")
    xml = model_description(
        name=spec.name, identifier=ident, guid=guid,
        description=f"{spec.name}: POG model exported by pog", version=__version__,
        lay=lay, deps=deps, n_events=len(compiled.event_names) if me else 0, me=me, cs=cs,
        sources=["fmu.c"], start=float(start_time), stop=float(stop_time),
        tolerance=float(rtol))
    data = data_header(compiled=compiled, guid=guid, x0=xs, u0=u0, p0=p0, w0=w0,
                       w_local=lay.w_local, user_events=user_events, me=me, cs=cs,
                       rtol=float(rtol), atol=float(atol), max_step=float(max_step))
    if compiled.c_source is None:  # pragma: no cover - backend="c" always carries it
        raise FMUError(f"model {spec.name!r} has no C source", where=spec.name)
    sources = unit_sources(compiled.c_source, data)
    with tempfile.TemporaryDirectory(prefix="pog-fmu-") as tmp:
        so = build_binary(sources, pathlib.Path(tmp), ident,
                          cache=pathlib.Path(compiled.root))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".fmu") as out:
            with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
                _add(z, "modelDescription.xml", xml.encode("utf-8"))
                _add(z, f"binaries/linux64/{ident}.so", so.read_bytes(), 0o755)
                for name in SOURCE_FILES:
                    _add(z, f"sources/{name}", sources[name].encode("utf-8"))
    return path
