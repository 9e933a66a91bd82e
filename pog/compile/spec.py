"""The system to compile: ``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)`` as a
:class:`SystemSpec`, the discrete events and schedules of control blocks, and the
structure key that names a model's generated code in the cache.

A :class:`pog.Model` becomes a :class:`SystemSpec` by :func:`spec_from_model`
(``r = A x + B u + n``, time-varying parameters ``f(t)`` and their derivatives as run-time
values ``w``); a closed loop of :mod:`pog.blocks` builds its own.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import ModelError
from ..expr import TIME
from .codegen import CODEGEN_VERSION
from .sources import kernel_digest

__all__ = ["DiscreteEvent", "DiscreteSchedule", "SystemSpec", "spec_from_model", "as_spec"]


@dataclasses.dataclass(frozen=True)
class DiscreteEvent:
    """A zero crossing of a control block that changes discrete run-time values.

    When the event function ``function`` (an index into :attr:`SystemSpec.events`) crosses
    zero in ``direction`` (+1 rising, −1 falling, 0 either) while every discrete value
    ``w[i] == when[i]``, the values ``w[i] = set[i]`` are assigned (indices into ``w``). A
    :class:`~pog.blocks.StateMachine` transition or a hysteresis switch is one of these.
    """

    name: str
    function: int
    direction: int
    when: Mapping[int, float]
    set: Mapping[int, float]

    def active(self, w: Sequence[float]) -> bool:
        """Whether the guard ``w[i] == when[i]`` holds for the discrete values ``w``."""
        return all(w[i] == v for i, v in self.when.items())

    def to_json(self) -> dict:
        return dict(name=self.name, function=self.function, direction=self.direction,
                    when={str(k): v for k, v in self.when.items()},
                    set={str(k): v for k, v in self.set.items()})

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "DiscreteEvent":
        return cls(str(d["name"]), int(d["function"]), int(d["direction"]),
                   {int(k): float(v) for k, v in d["when"].items()},
                   {int(k): float(v) for k, v in d["set"].items()})


@dataclasses.dataclass(frozen=True)
class DiscreteSchedule:
    """Discrete values assigned at fixed times by a control block (a gear schedule, a step
    of a sampled table): at ``times[k]`` (s) the values ``w[i] = sets[k][i]``."""

    name: str
    times: tuple[float, ...]
    sets: tuple[Mapping[int, float], ...]

    def to_json(self) -> dict:
        return dict(name=self.name, times=list(self.times),
                    sets=[{str(k): v for k, v in s.items()} for s in self.sets])

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "DiscreteSchedule":
        return cls(str(d["name"]), tuple(float(t) for t in d["times"]),
                   tuple({int(k): float(v) for k, v in s.items()} for s in d["sets"]))


@dataclasses.dataclass
class SystemSpec:
    """What :func:`compile_model` compiles: ``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)``.

    ``states``/``inputs`` are sympy symbols with display names ``state_names``/``input_names``;
    ``parameters`` are the constant parameters (name → value or ``None``), ``runtime`` the
    names of the run-time quantities ``w`` with their symbols, ``powers`` maps a channel name
    to ``(kind, expression)`` with kind ``'supply'``, ``'dissipation'`` or ``'exchanged'``
    (W), ``energies`` maps each store to its stored energy (J). ``events`` are zero-crossing
    functions ``g(t, x, u, p, w)`` of control blocks, by name; ``discrete_events`` and
    ``schedules`` say which discrete run-time values they (and fixed times) change, and
    ``discrete_init`` gives those values at the start (index into ``w`` → value). A model
    and a closed loop of a model and control blocks (:mod:`pog.blocks`) both reduce to this.
    """

    name: str
    states: list[sp.Symbol]
    state_names: list[str]
    inputs: list[sp.Symbol]
    input_names: list[str]
    L: sp.SparseMatrix
    rhs: list[sp.Expr]
    output_names: list[str]
    outputs: list[sp.Expr]
    parameters: dict[str, float | None]
    parameter_symbols: dict[str, sp.Symbol]
    runtime_names: list[str]
    runtime_symbols: list[sp.Symbol]
    runtime_defaults: list[float]
    time_varying: dict[str, tuple[int, int]]  # name → (index of value, index of derivative) in w
    powers: dict[str, tuple[str, sp.Expr]]
    energies: dict[str, sp.Expr]
    events: dict[str, sp.Expr] = dataclasses.field(default_factory=dict)
    block_states: dict[str, tuple[int, int]] = dataclasses.field(default_factory=dict)
    discrete_events: list[DiscreteEvent] = dataclasses.field(default_factory=list)
    schedules: list[DiscreteSchedule] = dataclasses.field(default_factory=list)
    discrete_init: dict[int, float] = dataclasses.field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.states)

    def structure_key(self) -> str:
        """A hash of everything the generated code depends on (not of parameter values)."""
        h = hashlib.sha256()
        h.update(CODEGEN_VERSION.encode())
        # the kernels' text too: an edited kernel never meets a library built from the old one
        h.update(kernel_digest())
        for part in (self.states, self.inputs, self.state_names, self.input_names,
                     self.output_names, list(self.parameter_symbols.items()),
                     self.runtime_symbols, list(self.powers), list(self.energies),
                     list(self.events)):
            h.update(sp.srepr(part).encode() if not isinstance(part, list) or not part
                     or isinstance(part[0], sp.Basic) else repr(part).encode())
            h.update(b"|")
        # which discrete values each event and schedule sets is structure; the times and
        # values of schedules (a cycle's tables) and the initial values are run-time data
        h.update(json.dumps(self.discrete_structure(), sort_keys=True).encode())
        for M in (sp.ImmutableSparseMatrix(self.L),):
            h.update(sp.srepr(sorted(M.todok().items(), key=lambda kv: kv[0])).encode())
        for group in (self.rhs, self.outputs, [e for _, e in self.powers.values()],
                      list(self.energies.values()), list(self.events.values())):
            for e in group:
                h.update(sp.srepr(e).encode())
                h.update(b";")
            h.update(b"|")
        return h.hexdigest()[:32]

    def discrete_structure(self) -> dict:
        """What of the discrete side the generated code depends on: the block events (their
        functions, directions and the modes they test and set) and, per schedule, which
        discrete values it sets, but not its times or values."""
        return dict(discrete_events=[e.to_json() for e in self.discrete_events],
                    schedules=[[s.name, sorted({i for v in s.sets for i in v})]
                               for s in self.schedules],
                    discrete=sorted(self.discrete_init))

    def discrete_json(self) -> dict:
        """The discrete events, schedules and initial values as JSON-ready dicts (the
        ``discrete`` entry of the generated metadata)."""
        return dict(discrete_events=[e.to_json() for e in self.discrete_events],
                    schedules=[s.to_json() for s in self.schedules],
                    discrete_init={str(k): v for k, v in self.discrete_init.items()})


def spec_from_model(model: Any) -> SystemSpec:
    """The :class:`SystemSpec` of a :class:`pog.Model`: ``r = A x + B u + n``.

    Time-varying parameters ``f(t)`` (and ``df/dt``, which appears in ``A`` for the
    ``momentum`` and ``energy`` readings of ``L(t)`` and in the exchanged power) become
    run-time entries of ``w``.
    """
    states = list(model.states)
    inputs = list(model.inputs)
    n = len(states)
    const_params: dict[str, float | None] = {}
    psyms: dict[str, sp.Symbol] = {}
    tv_names: list[str] = []
    tv_funcs: list[sp.Basic] = []
    for name, par in model.parameters.items():
        if par.time_varying:
            tv_names.append(name)
            tv_funcs.append(par.symbol)
        else:
            const_params[name] = par.value
            psyms[name] = par.symbol
    # undeclared time-varying quantities f(t) used in the matrices
    known = set(tv_funcs)
    for f in sorted(model.free_symbols, key=str):
        if isinstance(f, sp.core.function.AppliedUndef) and f not in known:
            tv_names.append(f.func.__name__.replace("__", "."))
            tv_funcs.append(f)
            known.add(f)
    runtime_names: list[str] = []
    runtime_symbols: list[sp.Symbol] = []
    tv_index: dict[str, tuple[int, int]] = {}
    sub: dict[sp.Basic, sp.Basic] = {}
    for k, (name, f) in enumerate(zip(tv_names, tv_funcs)):
        val = sp.Symbol(f"_tv{k}")
        der = sp.Symbol(f"_dtv{k}")
        sub[sp.Derivative(f, TIME)] = der
        sub[f] = val
    for k, name in enumerate(tv_names):
        runtime_names.append(name)
        runtime_symbols.append(sp.Symbol(f"_tv{k}"))
    for k, name in enumerate(tv_names):
        runtime_names.append(f"d{name}/dt")
        runtime_symbols.append(sp.Symbol(f"_dtv{k}"))
        tv_index[name] = (k, len(tv_names) + k)

    def R(e):
        # derivatives first: Derivative(f(t), t) contains f(t)
        e = e.xreplace({k: v for k, v in sub.items() if isinstance(k, sp.Derivative)})
        return e.xreplace({k: v for k, v in sub.items() if not isinstance(k, sp.Derivative)})

    rhs = [sp.Integer(0)] * n
    for (i, j), v in model.A.todok().items():
        rhs[i] += R(v) * states[j]
    for (i, j), v in model.B.todok().items():
        rhs[i] += R(v) * inputs[j]
    for i in range(n):
        if not model.nonlinear[i, 0].is_zero:
            rhs[i] += R(model.nonlinear[i, 0])
    p_out = len(model.outputs)
    outs = [sp.Integer(0)] * p_out
    for (i, j), v in model.C.todok().items():
        outs[i] += R(v) * states[j]
    for (i, j), v in model.D.todok().items():
        outs[i] += R(v) * inputs[j]
    for i in range(p_out):
        if not model.output_nonlinear[i, 0].is_zero:
            outs[i] += R(model.output_nonlinear[i, 0])
    L = sp.SparseMatrix(n, n, {k: R(v) for k, v in model.L.todok().items()})
    powers: dict[str, tuple[str, sp.Expr]] = {}
    for name, e in model.supply.items():
        powers[f"P_{name}"] = ("supply", R(e))
    for name, e in model.dissipation.items():
        powers[f"P_{name}"] = ("dissipation", R(e))
    if tv_names:
        exch = model.power_balance().exchanged
        if not sp.sympify(exch).is_zero:
            powers["P_exchanged"] = ("exchanged", R(exch))
    energies = {f"E_{k}": R(v) for k, v in model.stored_energy().items()}
    names = model.symbols
    return SystemSpec(
        name=model.name, states=states, state_names=[names[s] for s in states],
        inputs=inputs, input_names=[names[s] for s in inputs], L=L, rhs=rhs,
        output_names=list(model.outputs), outputs=outs, parameters=const_params,
        parameter_symbols=psyms, runtime_names=runtime_names, runtime_symbols=runtime_symbols,
        runtime_defaults=[0.0] * len(runtime_names), time_varying=tv_index, powers=powers,
        energies=energies,
        block_states={b.name: (b.start, b.stop) for b in model.slots})



def as_spec(model: Any) -> SystemSpec:
    """The :class:`SystemSpec` of what :func:`~pog.compile.compile_model` accepts: a
    :class:`SystemSpec`, anything with ``to_spec()`` (a closed loop of :mod:`pog.blocks`) or a
    :class:`pog.Model`."""
    if isinstance(model, SystemSpec):
        return model
    if hasattr(model, "compile_source") and hasattr(model, "model"):  # a ModelSource
        model = model.model()
    if hasattr(model, "to_spec"):
        return model.to_spec()
    if hasattr(model, "A") and hasattr(model, "L") and hasattr(model, "states"):
        return spec_from_model(model)
    raise ModelError(f"cannot compile {type(model).__name__}",
                     hint="pass a pog.Model (pog.derive(graph)) or a pog.blocks.ClosedLoop")

