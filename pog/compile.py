"""Numeric compilation: a POG model → generated code for its right-hand side and Jacobian.

For a model ``L(t) ẋ = A x + B u + n(t, x, u)``, ``y = C x + D u + n_y`` this module writes
code (from sympy, with common subexpressions eliminated by :func:`sympy.cse`) for

* the residual ``r(t, x, u, p, w) = A x + B u + n`` and its exact Jacobian ``∂r/∂x``
  (sparse pattern, values only),
* the nonzero entries of ``L(t, p, w)``, never inverted symbolically: ``ẋ = L⁻¹ r`` is a
  numeric solve that uses ``L``'s structure (diagonal, block diagonal, sparse),
* the outputs ``y``, the power of every source, dissipative element and time-varying
  coefficient (W), and the stored energy of every store (J), for the energy balance.

``p`` is the vector of constant parameters (order :attr:`CompiledModel.parameter_names`),
so new values need no recompilation; ``w`` holds what is supplied at run time besides the
inputs ``u``: time-varying parameters ``f(t)``, their time derivatives and the discrete
variables of control blocks (order :attr:`CompiledModel.runtime_names`).

Two backends produce the same functions: ``"numpy"`` (generated Python, works everywhere)
and ``"c"`` (generated C built by the system ``cc`` into a shared library loaded with
:mod:`ctypes`, with compiled integration kernels used by :mod:`pog.simulate`). Generated code
is cached by a hash of the model's structure in :func:`cache_dir`, so that a second run in
a new process skips the symbolic work and the C build.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import ModelError, ParameterError
from .expr import TIME

__all__ = ["compile_model", "CompiledModel", "SystemSpec", "spec_from_model", "cache_dir",
           "CODEGEN_VERSION", "DiscreteEvent", "DiscreteSchedule", "Kernel", "RODAS_CALLBACK"]

#: Bumped whenever the generated code or the cache entry's layout changes, so that old cache
#: entries are not reused.
CODEGEN_VERSION = "10"

_SPARSE_FROM = 120  # from this many states on, Jacobians and L solves are sparse


# ----------------------------------------------------------------------------------------
# The system to compile
# ----------------------------------------------------------------------------------------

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
        h.update(hashlib.sha256((_C_HEADER + _C_KERNELS).encode()).digest())
        for part in (self.states, self.inputs, self.state_names, self.input_names,
                     self.output_names, list(self.parameter_symbols.items()),
                     self.runtime_symbols, list(self.powers), list(self.energies),
                     list(self.events)):
            h.update(sp.srepr(part).encode() if not isinstance(part, list) or not part
                     or isinstance(part[0], sp.Basic) else repr(part).encode())
            h.update(b"|")
        # discrete schedules and initial modes are baked into the metadata: part of the key
        h.update(json.dumps([self.runtime_defaults, self._discrete_json()], sort_keys=True,
                            default=str).encode())
        for M in (sp.ImmutableSparseMatrix(self.L),):
            h.update(sp.srepr(sorted(M.todok().items(), key=lambda kv: kv[0])).encode())
        for group in (self.rhs, self.outputs, [e for _, e in self.powers.values()],
                      list(self.energies.values()), list(self.events.values())):
            for e in group:
                h.update(sp.srepr(e).encode())
                h.update(b";")
            h.update(b"|")
        return h.hexdigest()[:32]

    def _discrete_json(self) -> dict:
        return dict(discrete_events=[e.to_json() for e in self.discrete_events],
                    schedules=[s.to_json() for s in self.schedules],
                    discrete_init={str(k): v for k, v in self.discrete_init.items()})


def spec_from_model(model) -> SystemSpec:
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

    rows: list[dict[int, sp.Expr]] = [dict() for _ in range(n)]
    rhs = [sp.Integer(0)] * n
    for (i, j), v in model.A.todok().items():
        rhs[i] += R(v) * states[j]
    for (i, j), v in model.B.todok().items():
        rhs[i] += R(v) * inputs[j]
    for i in range(n):
        if not model.nonlinear[i, 0].is_zero:
            rhs[i] += R(model.nonlinear[i, 0])
    del rows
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


# ----------------------------------------------------------------------------------------
# Code generation
# ----------------------------------------------------------------------------------------

def _symbol_map(spec: SystemSpec) -> tuple[dict[sp.Basic, sp.Symbol], dict[str, str]]:
    """Rename every symbol to a code identifier; returns (sympy map, identifier → access)."""
    mapping: dict[sp.Basic, sp.Symbol] = {}
    access: dict[str, str] = {}
    for i, s in enumerate(spec.states):
        mapping[s] = sp.Symbol(f"_x{i}")
        access[f"_x{i}"] = f"x[{i}]"
    for i, s in enumerate(spec.inputs):
        mapping[s] = sp.Symbol(f"_u{i}")
        access[f"_u{i}"] = f"u[{i}]"
    for i, s in enumerate(spec.parameter_symbols.values()):
        mapping[s] = sp.Symbol(f"_p{i}")
        access[f"_p{i}"] = f"p[{i}]"
    for i, s in enumerate(spec.runtime_symbols):
        mapping[s] = sp.Symbol(f"_w{i}")
        access[f"_w{i}"] = f"w[{i}]"
    mapping[TIME] = sp.Symbol("t")
    return mapping, access


def _check_symbols(spec: SystemSpec, exprs: Sequence[sp.Expr], mapping) -> None:
    allowed = set(mapping)
    for e in exprs:
        bad = [s for s in e.free_symbols if s not in allowed]
        bad += [f for f in e.atoms(sp.core.function.AppliedUndef)
                if not getattr(f, "_pog_numeric", False)]
        if bad:
            raise ModelError(f"model {spec.name!r}: cannot compile, unknown quantity "
                             f"{', '.join(sorted(map(str, bad)))}",
                             where=", ".join(sorted(map(str, bad))),
                             hint="declare it as a parameter (Graph.parameter), or as "
                                  "time_varying=True to supply it at run time")


class _PyPrinter:
    """Scalar (``math``) and vectorised (``numpy``) Python printers with pog's helpers."""

    def __init__(self, vector: bool):
        from sympy.printing.numpy import NumPyPrinter
        from sympy.printing.pycode import PythonCodePrinter

        base = NumPyPrinter if vector else PythonCodePrinter

        class P(base):  # type: ignore[misc, valid-type]
            def _print_sign(self, e):
                return f"_sign({self._print(e.args[0])})"

            def _print_Heaviside(self, e):
                return f"_heaviside({self._print(e.args[0])})"

            def _print_Function(self, e):
                if getattr(e, "_pog_numeric", False):
                    return e._pog_py(self, vector)
                return super()._print_Function(e)

            def _print_Min(self, e):
                return self._minmax(e, "min")

            def _print_Max(self, e):
                return self._minmax(e, "max")

            def _minmax(self, e, which):
                args = [self._print(a) for a in e.args]
                out = args[0]
                f = (f"_{which}v") if vector else which
                for a in args[1:]:
                    out = f"{f}({out}, {a})"
                return out

        self.printer = P({"fully_qualified_modules": True, "inline": True,
                          "allow_unknown_functions": False})

    def doprint(self, e) -> str:
        return self.printer.doprint(e)


_PY_HEADER = '''\
# generated by pog.compile (codegen {version}); do not edit
import math
import numpy

def _sign(v):
    if isinstance(v, float):
        return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    return numpy.sign(v)

def _heaviside(v):
    return numpy.heaviside(v, 0.5)

def _minv(a, b):
    return numpy.minimum(a, b)

def _maxv(a, b):
    return numpy.maximum(a, b)

'''

_CSE_MEMO: dict[int, tuple[list, list]] = {}


def _cse(exprs):
    """Common subexpressions of a group of expressions, computed once per group object
    (the Python and C printers of one generation share it: cse is most of the cost)."""
    hit = _CSE_MEMO.get(id(exprs))
    if hit is not None and hit[0] is exprs:
        return hit[1]
    out = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"), order="none")
    _CSE_MEMO[id(exprs)] = (exprs, out)
    return out


def _py_function(name: str, args: str, exprs: Sequence[sp.Expr], access: Mapping[str, str],
                 printer: _PyPrinter, *, vector: bool, out_shape: str) -> str:
    """A Python function computing ``exprs`` into a new array ``out`` (cse'd)."""
    lines = [f"def {name}({args}):"]
    if not exprs:
        lines.append(f"    return numpy.zeros({out_shape})")
        return "\n".join(lines) + "\n"
    repl, reduced = _cse(exprs)
    used: set[str] = set()
    for e in [v for _, v in repl] + list(reduced):
        used |= {s.name for s in e.free_symbols}
    for ident in sorted(used):
        if ident in access:
            lines.append(f"    {ident} = {access[ident]}")
    for s, v in repl:
        lines.append(f"    {s.name} = {printer.doprint(v)}")
    lines.append(f"    out = numpy.empty({out_shape})")
    for i, e in enumerate(reduced):
        lines.append(f"    out[{i}] = {printer.doprint(e)}")
    lines.append("    return out")
    return "\n".join(lines) + "\n"


class _CPrinter:
    def __init__(self):
        from sympy.printing.c import C99CodePrinter

        class P(C99CodePrinter):
            def _print_sign(self, e):
                return f"pog_sign({self._print(e.args[0])})"

            def _print_Heaviside(self, e):
                return f"pog_heaviside({self._print(e.args[0])})"

            def _print_Function(self, e):
                if getattr(e, "_pog_numeric", False):
                    return e._pog_c(self)
                return super()._print_Function(e)

            def _print_Pow(self, e):
                b, x = e.args
                if x.is_Integer and 1 < abs(int(x)) <= 4:
                    # the product is parenthesised as a whole: the Mul printer sees a
                    # Pow (tighter than * and /) and adds none, and a/(b)*(b) is a, not a/b²
                    s = "*".join([f"({self._print(b)})"] * abs(int(x)))
                    return f"({s})" if x > 0 else f"(1.0/({s}))"
                return super()._print_Pow(e)

        self.printer = P()

    def doprint(self, e) -> str:
        return self.printer.doprint(e)


def _c_function(name: str, exprs: Sequence[sp.Expr], access: Mapping[str, str],
                printer: _CPrinter) -> str:
    lines = [f"void {name}(double t, const double *x, const double *u, const double *p, "
             f"const double *w, double *out) {{"]
    lines.append("    (void)t; (void)x; (void)u; (void)p; (void)w;")
    if exprs:
        repl, reduced = _cse(exprs)
        # read x[i], p[i], ... in place: thousands of local copies make the C build of a
        # large model several times slower for no run-time gain
        direct = {sp.Symbol(k): sp.Symbol(v) for k, v in access.items()}
        for s, v in repl:
            lines.append(f"    const double {s.name} = {printer.doprint(v.xreplace(direct))};")
        for i, e in enumerate(reduced):
            lines.append(f"    out[{i}] = {printer.doprint(e.xreplace(direct))};")
    lines.append("}")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass
class _Generated:
    key: str
    meta: dict
    py_source: str
    c_source: str | None


def _jacobian_entries(rhs: Sequence[sp.Expr], states: Sequence[sp.Symbol]):
    """Sparse ``∂r_i/∂x_j``: (rows, cols, expressions), differentiating each row only by
    the states that appear in it (linear cost in the size of the model)."""
    index = {s: j for j, s in enumerate(states)}
    rows, cols, vals = [], [], []
    for i, e in enumerate(rhs):
        e = sp.sympify(e)
        found = sorted((e.free_symbols & index.keys()), key=lambda s: index[s])
        if not found:
            continue
        # differentiate with real symbols so that |v|' = sgn v, sgn' = 2δ (then 0: the
        # derivative almost everywhere, what a Newton iteration can use)
        fwd = {s: sp.Symbol(s.name, real=True) for s in e.free_symbols
               if isinstance(s, sp.Symbol) and not s.is_real}
        back = {v: k for k, v in fwd.items()}
        er = e.xreplace(fwd)
        for s in found:
            d = sp.diff(er, fwd.get(s, s))
            if d.has(sp.DiracDelta):
                d = d.replace(sp.DiracDelta, lambda *a: sp.Integer(0))
            if d.has(sp.Derivative):
                d = d.replace(lambda a: isinstance(a, sp.Derivative) and a.expr.func in
                              (sp.sign, sp.Heaviside), lambda a: sp.Integer(0))
            d = d.xreplace(back)
            if d != 0:
                rows.append(i)
                cols.append(index[s])
                vals.append(d)
    return rows, cols, vals


def _time_derivatives(exprs: Sequence[sp.Expr], tsym: sp.Symbol) -> list[sp.Expr] | None:
    """``∂e/∂t`` of each expression (explicit time only; the same almost-everywhere rules as
    :func:`_jacobian_entries`: a Piecewise of a time table differentiates branch by branch,
    its breakpoints are solver restarts). ``None`` when some derivative cannot be written
    as code (the kernel then differences in t)."""
    out: list[sp.Expr] = []
    for e in exprs:
        e = sp.sympify(e)
        if tsym not in e.free_symbols:
            out.append(sp.Integer(0))
            continue
        try:
            _, _, d = _jacobian_entries([e], [tsym])
        except Exception:  # noqa: BLE001 - an expression sympy cannot differentiate
            return None
        d = d[0] if d else sp.Integer(0)
        if d.has(sp.Derivative, sp.Subs):
            return None
        out.append(d)
    return out


def _generate(spec: SystemSpec, key: str, want_c: bool) -> _Generated:
    mapping, access = _symbol_map(spec)
    n = spec.n
    rhs = [sp.sympify(e).xreplace(mapping) for e in spec.rhs]
    jr, jc, jv = _jacobian_entries(spec.rhs, spec.states)
    jv = [e.xreplace(mapping) for e in jv]
    Ldok = sorted(sp.SparseMatrix(spec.L).todok().items())
    Lr = [i for (i, _), _ in Ldok]
    Lc = [j for (_, j), _ in Ldok]
    Lv = [sp.sympify(v).xreplace(mapping) for _, v in Ldok]
    outs = [sp.sympify(e).xreplace(mapping) for e in spec.outputs]
    pw = [sp.sympify(e).xreplace(mapping) for _, e in spec.powers.values()]
    en = [sp.sympify(e).xreplace(mapping) for e in spec.energies.values()]
    ev = [sp.sympify(e).xreplace(mapping) for e in spec.events.values()]
    mapped = set(mapping.values())
    for group in (rhs, jv, Lv, outs, pw, en, ev):
        _check_symbols(spec, group, {s: 1 for s in mapped})
    tsym = sp.Symbol("t")
    runtime = {mapping[s] for s in spec.runtime_symbols}
    L_const = not any(e.free_symbols & ({tsym} | runtime) for e in Lv)
    # what L depends on besides constants: the solvers hold L fixed between events when it
    # reads only discrete run-time values (a vehicle mass switched at scheduled times)
    L_syms = set().union(*(e.free_symbols for e in Lv)) if Lv else set()
    L_t = tsym in L_syms
    L_runtime = [i for i, s in enumerate(spec.runtime_symbols) if mapping[s] in L_syms]
    diagonal = all(i == j for i, j in zip(Lr, Lc)) and len(Lr) == n
    varying = {tsym} | runtime | {mapping[s] for s in spec.states} | \
        {mapping[s] for s in spec.inputs}
    jac_const = not any(e.free_symbols & varying for e in jv)
    # explicit time in r or L (a time table, t in a block): the Rosenbrock method then
    # needs ∂F/∂t (the powers P are integrated after each step, not by the stages)
    t_explicit = any(tsym in e.free_symbols for e in (*rhs, *Lv))
    # ∂r/∂t and ∂L/∂t for the Rosenbrock stages: exact and two right-hand sides per step
    # cheaper than differences in t (each of which, with L(t), also factorises L)
    dt_exprs = _time_derivatives([*rhs, *Lv], tsym) if t_explicit else None
    dt_symbolic = dt_exprs is not None
    if dt_exprs is None:
        dt_exprs = []
    scalar = _PyPrinter(vector=False)
    vector = _PyPrinter(vector=True)
    src = [_PY_HEADER.format(version=CODEGEN_VERSION)]
    args = "t, x, u, p, w"
    src.append(_py_function("rhs", args, rhs, access, scalar, vector=False, out_shape=f"{n}"))
    src.append(_py_function("jac", args, jv, access, scalar, vector=False,
                            out_shape=f"{len(jv)}"))
    src.append(_py_function("Lvals", args, Lv, access, scalar, vector=False,
                            out_shape=f"{len(Lv)}"))
    # vectorised: x is (n, N), t is (N,); constant rows broadcast
    vshape = "(%d,) + numpy.shape(t)"
    src.append(_py_function("outputs_v", args, outs, access, vector, vector=True,
                            out_shape=vshape % len(outs)))
    src.append(_py_function("powers_v", args, pw, access, vector, vector=True,
                            out_shape=vshape % len(pw)))
    src.append(_py_function("energies_v", args, en, access, vector, vector=True,
                            out_shape=vshape % len(en)))
    src.append(_py_function("Lvals_v", args, Lv, access, vector, vector=True,
                            out_shape=vshape % len(Lv)))
    src.append(_py_function("events", args, ev, access, scalar, vector=False,
                            out_shape=f"{len(ev)}"))
    src.append(_py_function("powers", args, pw, access, scalar, vector=False,
                            out_shape=f"{len(pw)}"))
    py_source = "\n".join(src)
    c_source = None
    if want_c:
        cp = _CPrinter()
        parts = [_C_HEADER]
        for name, exprs in (("pog_rhs", rhs), ("pog_jac", jv), ("pog_L", Lv),
                            ("pog_out", outs), ("pog_pow", pw), ("pog_events", ev),
                            ("pog_dt", dt_exprs)):
            parts.append(_c_function(name, exprs, access, cp))
        parts.append(_C_SIZES.format(n=n, m=len(spec.inputs), nnz=len(jv), nL=len(Lv),
                                     ny=len(outs), npw=len(pw), nev=len(ev), 
                                     nen=len(en), nw=len(spec.runtime_symbols)))
        parts.append(_c_function("pog_en", en, access, cp))
        parts.append(_C_KERNELS)
        c_source = "\n".join(parts)
    meta = dict(
        key=key, name=spec.name, n=n, state_names=spec.state_names,
        input_names=spec.input_names, output_names=spec.output_names,
        parameter_names=list(spec.parameter_symbols), parameter_defaults=[
            spec.parameters.get(k) for k in spec.parameter_symbols],
        runtime_names=spec.runtime_names, runtime_defaults=list(spec.runtime_defaults),
        time_varying={k: list(v) for k, v in spec.time_varying.items()},
        power_names=list(spec.powers), power_kinds=[k for k, _ in spec.powers.values()],
        energy_names=list(spec.energies), event_names=list(spec.events),
        jac_rows=jr, jac_cols=jc, L_rows=Lr, L_cols=Lc, L_const=L_const, L_diagonal=diagonal,
        jac_const=jac_const, block_states={k: list(v) for k, v in spec.block_states.items()},
        discrete=spec._discrete_json(), t_explicit=t_explicit,
        L_t=L_t, L_runtime=L_runtime, dt_symbolic=dt_symbolic,
    )
    _CSE_MEMO.clear()
    return _Generated(key, meta, py_source, c_source)


# ----------------------------------------------------------------------------------------
# C sources
# ----------------------------------------------------------------------------------------

_C_HEADER = r"""/* generated by pog.compile; do not edit */
#include <math.h>
#include <stdlib.h>
#include <string.h>
static inline double pog_sign(double v) { return (double)((v > 0) - (v < 0)); }
static inline double pog_heaviside(double v) { return v > 0 ? 1.0 : (v < 0 ? 0.0 : 0.5); }
static double pog_interp1(const double *xs, const double *ys, int k, double v) {
    /* piecewise linear, clamped at the ends (the table's own extrapolation is generated) */
    if (v <= xs[0]) return ys[0];
    if (v >= xs[k - 1]) return ys[k - 1];
    int lo = 0, hi = k - 1;
    while (hi - lo > 1) { int mid = (lo + hi) / 2; if (xs[mid] <= v) lo = mid; else hi = mid; }
    double s = (v - xs[lo]) / (xs[hi] - xs[lo]);
    return ys[lo] + s * (ys[hi] - ys[lo]);
}
"""

_C_SIZES = r"""
int pog_n = {n}; int pog_m = {m}; int pog_nnz = {nnz}; int pog_nL = {nL};
int pog_ny = {ny}; int pog_npw = {npw}; int pog_nev = {nev};
#define POG_N {n}
#define POG_NNZ {nnz}
#define POG_NL {nL}
#define POG_NEV {nev}
#define POG_NPW {npw}
#define POG_NEN {nen}
#define POG_M {m}
#define POG_NW {nw}
#define POG_NY {ny}
#define POG_NDT ({n} + {nL})
"""

# Compiled integration kernels. Linear algebra: band LU with partial pivoting of the matrix
# permuted to a small bandwidth (reverse Cuthill-McKee, chosen in Python), so that a chain
# of stages costs O(n) per factorisation and a small dense model is the band kl = ku = n-1.
# Integrators: the fixed-step trapezoidal rule (Newton) and the adaptive Rosenbrock method
# Rodas4 (Hairer & Wanner), whole loops in C calling the generated pog_rhs / pog_jac / pog_L.
_C_KERNELS = r"""
/* ---- banded LU with partial pivoting (LAPACK dgbtf2 layout, column-major) ----------
   Entry (i, j) of the (permuted) matrix lives at ab[j*ld + kv + i - j], kv = kl + ku,
   ld = 2 kl + ku + 1: the extra kl diagonals above hold the fill of row exchanges. After
   band_factor the diagonal holds the reciprocals of the pivots of U.
   A dense matrix is the band kl = ku = n - 1. */
#define AB(i, j) ab[(size_t)(j) * ld + kv + (i) - (j)]

static int band_factor(double *ab, int *piv, int n, int kl, int ku) {
    const int kv = kl + ku, ld = 2 * kl + ku + 1;
    for (int k = 0; k < n; k++) {
        int km = kl < n - 1 - k ? kl : n - 1 - k;
        int pr = k; double best = fabs(AB(k, k));
        for (int i = k + 1; i <= k + km; i++) { double v = fabs(AB(i, k)); if (v > best) { best = v; pr = i; } }
        piv[k] = pr;
        if (best == 0.0 || !isfinite(best)) return 1;
        int jl = k + kv < n - 1 ? k + kv : n - 1;
        if (pr != k) for (int j = k; j <= jl; j++) { double tmp = AB(k, j); AB(k, j) = AB(pr, j); AB(pr, j) = tmp; }
        double d = 1.0 / AB(k, k);
        AB(k, k) = d;  /* the solves multiply by the reciprocal pivots: no division chain */
        for (int i = k + 1; i <= k + km; i++) AB(i, k) *= d;
        for (int j = k + 1; j <= jl; j++) {
            double akj = AB(k, j);
            if (akj == 0.0) continue;
            double *col = &AB(0, j);  /* AB(i, j) = col[i] */
            const double *lk = &AB(0, k);
            for (int i = k + 1; i <= k + km; i++) col[i] -= lk[i] * akj;
        }
    }
    return 0;
}

static void band_solve(const double *ab, const int *piv, double *b, int n, int kl, int ku) {
    const int kv = kl + ku, ld = 2 * kl + ku + 1;
    for (int k = 0; k < n; k++) {
        int pr = piv[k];
        if (pr != k) { double tmp = b[k]; b[k] = b[pr]; b[pr] = tmp; }
        int km = kl < n - 1 - k ? kl : n - 1 - k;
        double bk = b[k];
        if (bk != 0.0) for (int i = k + 1; i <= k + km; i++) b[i] -= AB(i, k) * bk;
    }
    for (int j = n - 1; j >= 0; j--) {
        b[j] *= AB(j, j);
        double bj = b[j];
        int i0 = j - kv > 0 ? j - kv : 0;
        if (bj != 0.0) for (int i = i0; i < j; i++) b[i] -= AB(i, j) * bj;
    }
}
#undef AB

/* ---- sparse LU with diagonal pivots in a fixed fill-reducing order ---------------------
   The plan (pattern with fill, update targets in loop order) is built in Python
   (_sparse_lu_plan); sp[0] = number of values, sp[1..11] offsets of its parts. Threshold
   pivoting on the matrix scaled by D = diag(|a_ii|)^(-1/2) (the stiff, badly scaled stores
   of a model: a compliance of 1e-8 next to a mass of 1e4; elimination without pivoting is
   invariant under that scaling): a pivot smaller than SP_TAU times the largest scaled entry
   below it fails the factorisation, and the caller uses the band LU with partial
   pivoting. s: n doubles of scratch. */
#define SP_TAU 0.01  /* the default threshold of HSL MA48 */
static int sp_factor(const int *sp, double *v, int n, double *s) {
    const int *diag = sp + sp[1], *ls = sp + sp[2], *lrow = sp + sp[3], *lpos = sp + sp[4];
    const int *us = sp + sp[5], *upos = sp + sp[7], *upd = sp + sp[8];
    int c = 0;
    for (int k = 0; k < n; k++) {
        s[k] = sqrt(fabs(v[diag[k]]));
        if (!(s[k] > 0.0) || !isfinite(s[k])) return 1;
    }
    for (int k = 0; k < n; k++) {
        /* |a_kk| / s_k >= SP_TAU |a_ik| / s_i */
        double piv = v[diag[k]], cmax = 0.0;
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            double q = fabs(v[lpos[a]]) / s[lrow[a]];
            if (q > cmax) cmax = q;
        }
        if (!(fabs(piv) >= SP_TAU * cmax * s[k]) || piv == 0.0 || !isfinite(piv)) return 1;
        double d = 1.0 / piv;
        v[diag[k]] = d;  /* reciprocal pivots, as in band_factor */
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            double l = (v[lpos[a]] *= d);
            if (l == 0.0) { c += us[k + 1] - us[k]; continue; }
            for (int b = us[k]; b < us[k + 1]; b++) v[upd[c++]] -= l * v[upos[b]];
        }
    }
    return 0;
}

static void sp_solve(const int *sp, const double *v, double *x, int n) {
    const int *diag = sp + sp[1], *ls = sp + sp[2], *lrow = sp + sp[3], *lpos = sp + sp[4];
    const int *us = sp + sp[5], *ucol = sp + sp[6], *upos = sp + sp[7];
    for (int k = 0; k < n; k++) {
        double xk = x[k];
        if (xk != 0.0) for (int a = ls[k]; a < ls[k + 1]; a++) x[lrow[a]] -= v[lpos[a]] * xk;
    }
    for (int k = n - 1; k >= 0; k--) {
        double acc = x[k];
        for (int b = us[k]; b < us[k + 1]; b++) acc -= v[upos[b]] * x[ucol[b]];
        x[k] = acc * v[diag[k]];
    }
}

/* the linear solver of one model: band LU of a permuted matrix (fill-reducing order), or
   the sparse LU of a plan when `sparse` is set */
typedef struct {
    int n, kl, ku, ld;
    const int *iperm;       /* iperm[original index] = position in the band ordering */
    double *ab, *tmp;
    int *piv;
    const int *sp;          /* sparse plan (or NULL) and its values */
    double *spv;
    int sparse;
} pog_lin;

static void lin_solve(pog_lin *s, double *b) {
    if (s->sparse) {
        const int *ip = s->sp + s->sp[11];
        for (int i = 0; i < s->n; i++) s->tmp[ip[i]] = b[i];
        sp_solve(s->sp, s->spv, s->tmp, s->n);
        for (int i = 0; i < s->n; i++) b[i] = s->tmp[ip[i]];
        return;
    }
    for (int i = 0; i < s->n; i++) s->tmp[s->iperm[i]] = b[i];
    band_solve(s->ab, s->piv, s->tmp, s->n, s->kl, s->ku);
    for (int i = 0; i < s->n; i++) b[i] = s->tmp[s->iperm[i]];
}

/* y += L x for the nonzeros lv of L */
static void L_mul_add(const double *lv, const int *lr, const int *lc, const double *x, double *y) {
    for (int k = 0; k < POG_NL; k++) y[lr[k]] += lv[k] * x[lc[k]];
}

static int events_changed(const double *g0, const double *g1) {
    for (int k = 0; k < POG_NEV; k++)
        if ((g0[k] < 0 && g1[k] >= 0) || (g0[k] > 0 && g1[k] <= 0)) return 1;
    return 0;
}

/* Fixed-step trapezoidal rule from t0 with step h for nsteps steps:
       L(t1) (x1 - x0) = h/2 (r(t0, x0) + r(t1, x1)),
   solved by Newton's method with the exact Jacobian (simplified Newton: one factorisation
   per step; once per run when flags&1, i.e. constant L and constant Jacobian; a single
   Newton step is exact when flags&2, i.e. r affine in x).
   U, W: inputs and run-time values at the nsteps+1 grid points (row-major).
   X: out, states at the grid points ((nsteps+1) x n).
   band = {kl, ku}; iperm, jpos, lpos: the band ordering and the band positions of the
   Jacobian and L nonzeros.
   Returns the number of steps done (fewer than nsteps if flags&4 and an event function
   changed sign: the state after that step is the last one in X), or -(k+1) if step k failed
   (info[0]: 1 singular matrix, 2 non-finite state, 3 no convergence, 4 out of memory). */
int pog_trap(double t0, double h, int nsteps, const double *x0, const double *U, int m,
             const double *W, int nw, const double *p, double *X,
             const int *lr, const int *lc, const int *band, const int *iperm,
             const int *jpos, const int *lpos,
             int max_newton, double tol, int flags, int *info) {
    const int n = POG_N, kl = band[0], ku = band[1], ld = 2 * kl + ku + 1;
    const int reuse = flags & 1, affine = flags & 2, with_events = (flags & 4) && POG_NEV > 0;
    double *mem = (double *)malloc(sizeof(double) * ((size_t)ld * n + 6 * (size_t)n + POG_NL + POG_NNZ + 2 * POG_NEV + 8));
    int *piv = (int *)malloc(sizeof(int) * (size_t)(n + 1));
    if (!mem || !piv) { free(mem); free(piv); info[0] = 4; return -1; }
    pog_lin S = {n, kl, ku, ld, iperm, mem, mem + (size_t)ld * n, piv};
    double *r0 = S.tmp + n, *r1 = r0 + n, *dx = r1 + n, *x1 = dx + n, *diff = x1 + n;
    double *lv = diff + n, *jv = lv + POG_NL, *g0 = jv + POG_NNZ, *g1 = g0 + POG_NEV;
    int ret = nsteps;
    memcpy(X, x0, sizeof(double) * n);
    pog_rhs(t0, x0, U, p, W, r0);
    if (with_events) pog_events(t0, x0, U, p, W, g0);
    info[0] = 0;
    int have = 0;
    for (int s = 0; s < nsteps; s++) {
        double tb = t0 + (s + 1) * h;
        const double *xa = X + (size_t)s * n;
        const double *ub = U + (size_t)(s + 1) * m, *wb = W + (size_t)(s + 1) * nw;
        if (!reuse || !have) {
            pog_L(tb, 0, 0, p, wb, lv);
            pog_jac(tb, xa, ub, p, wb, jv);
            memset(S.ab, 0, sizeof(double) * (size_t)ld * n);
            for (int k = 0; k < POG_NL; k++) S.ab[lpos[k]] += lv[k];
            for (int k = 0; k < POG_NNZ; k++) S.ab[jpos[k]] -= 0.5 * h * jv[k];
            if (band_factor(S.ab, S.piv, n, kl, ku)) { info[0] = 1; ret = -(s + 1); goto done; }
            have = 1;
        }
        memcpy(x1, xa, sizeof(double) * n);
        int converged = 0;
        for (int it = 0; it < max_newton; it++) {
            pog_rhs(tb, x1, ub, p, wb, r1);
            for (int i = 0; i < n; i++) { diff[i] = x1[i] - xa[i]; dx[i] = 0.5 * h * (r0[i] + r1[i]); }
            for (int k = 0; k < POG_NL; k++) dx[lr[k]] -= lv[k] * diff[lc[k]];
            lin_solve(&S, dx);
            double nrm = 0, scale = 0;
            for (int i = 0; i < n; i++) {
                x1[i] += dx[i];
                double a = fabs(dx[i]), b = fabs(x1[i]);
                if (a > nrm) nrm = a;
                if (b > scale) scale = b;
            }
            if (!isfinite(nrm) || !isfinite(scale)) { info[0] = 2; ret = -(s + 1); goto done; }
            if (affine || nrm <= tol * (1.0 + scale)) { converged = 1; break; }
        }
        if (!converged) { info[0] = 3; ret = -(s + 1); goto done; }
        double *xb = X + (size_t)(s + 1) * n;
        memcpy(xb, x1, sizeof(double) * n);
        pog_rhs(tb, x1, ub, p, wb, r0);
        if (with_events) {
            pog_events(tb, x1, ub, p, wb, g1);
            if (events_changed(g0, g1)) { ret = s + 1; goto done; }
            memcpy(g0, g1, sizeof(double) * POG_NEV);
        }
    }
done:
    free(mem); free(piv);
    return ret;
}

/* ---- Rodas4: adaptive Rosenbrock method for L(t) x' = r(t, x) -------------------------
   Hairer & Wanner, Solving ODEs II, §IV.7 (coefficients of their code RODAS, order 4 with
   an embedded order-3 solution): L-stable, stiffly accurate, exact Jacobian, one LU of
   E = L/(h γ) − ∂r/∂x per step. With the stage increments k_i (all at (t0, x0)):
       E k_i = L̂ F(t0 + α_i h, x0 + Σ_j a_ij k_j) + L0 Σ_j (c_ij / h) k_j + γ_i h L0 ∂F/∂t,
   where F = L(t)⁻¹ r and L̂ F = r when L is constant. x1 = x0 + Σ a_6j k_j + k_6 and the
   error estimate is k_6. Quadratures q' = P(t, x) (powers, for the energy balance) follow
   each accepted step by Simpson's rule on the dense output (quad_at): they need no stages
   and take no part in the step size control.
   Dense output: x(t0 + θh) = (1−θ) x0 + θ (x1 + (1−θ)(d2 + θ d3)).
   Events: sign changes of the active event functions between accepted steps, located by
   the Illinois method on the dense output; the run stops just past the zero.

   iopt: kl, ku, npw, nonautonomous (0 no, 1 ∂F/∂t by differences, 2 from the generated
         pog_dt: ∂F/∂t = L⁻¹ (∂r/∂t − L̇ F)), jac_const, L_const (constant within this call),
         L_diagonal, max accepted steps in this call, grid output (1) or every step (0),
         number of internal event functions in use (0 or POG_NEV), kl and ku of L alone in
         its ordering iperm_L (band positions lpos_L). spl: the sparse LU plan of
         E (spl[0] = 0: none; stats[5] counts its fallbacks to the band LU).
   dopt: rtol, atol, atol of the quadratures, hmax, budget of r evaluations.
   Returns 0 at t_end, 1 at an event (evout = time, index), 2 output buffer full, 3 step
   limit of this call; -1 step size too small, -2 repeatedly singular E, -3 budget of
   evaluations spent, -4 out of memory, -5 a callback failed. */
typedef int (*pog_cb)(double t);

typedef struct {
    double *u, *w;
    pog_cb uwcb;
    const double *p;
    int L_const, L_diag;
    const int *lr, *lc;
    const double *lv0;   /* L at the step start t0 */
    double *lvt;         /* L at the time t_L (values, and its LU in SL) */
    pog_lin *SL;         /* for L(t) solves when L is not constant: L's own band ordering */
    const int *lposL;    /* band positions of the L nonzeros in SL */
    double *nfev;
    int failed;
    int L_ok;            /* lvt / SL hold L(t_L) */
    double t_L, t0;
} pog_ctx;

static void uw_at(pog_ctx *c, double t) {
    if (c->uwcb && c->uwcb(t)) c->failed = 1;
}

/* L(t) (values, and the band LU of a full L in its own, usually much narrower, ordering),
   kept while t repeats: t + h is the time of the last two stages and the start of the next
   step. Run-time values are functions of t within one kernel call. Returns 1 if singular. */
static int L_at(pog_ctx *c, double t) {
    if (c->L_ok && c->t_L == t) return 0;
    pog_L(t, 0, 0, c->p, c->w, c->lvt);
    c->L_ok = 0;
    if (!c->L_diag) {
        pog_lin *S = c->SL;
        memset(S->ab, 0, sizeof(double) * (size_t)S->ld * S->n);
        for (int k = 0; k < POG_NL; k++) S->ab[c->lposL[k]] += c->lvt[k];
        if (band_factor(S->ab, S->piv, S->n, S->kl, S->ku)) { c->failed = 2; return 1; }
    }
    c->L_ok = 1; c->t_L = t;
    return 0;
}

/* b ← L(t_L)⁻¹ b */
static void L_solve(pog_ctx *c, double *b) {
    if (c->L_diag) { for (int k = 0; k < POG_NL; k++) b[c->lr[k]] /= c->lvt[k]; }
    else lin_solve(c->SL, b);
}

/* out = L̂ F(t, x): r when L is constant or t = t0, else L0 L(t)⁻¹ r; q = P(t, x) */
static void eval_F(pog_ctx *c, double t, const double *x, double *out, double *q, int npw,
                   double *tmp) {
    uw_at(c, t);
    pog_rhs(t, x, c->u, c->p, c->w, out);
    if (npw) pog_pow(t, x, c->u, c->p, c->w, q);
    c->nfev[0] += 1;
    if (c->L_const || t == c->t0) return;
    const int n = POG_N;
    if (L_at(c, t)) return;
    L_solve(c, out);
    memset(tmp, 0, sizeof(double) * n);
    L_mul_add(c->lv0, c->lr, c->lc, out, tmp);
    memcpy(out, tmp, sizeof(double) * n);
}

/* outputs (which = 0), powers (1) or stored energies (2) at N samples: X (n x N), U (m x N),
   W (nw x N) and out (k x N) row-major, one row per channel (the post-processing of a run) */
void pog_eval_many(int which, int N, const double *T, const double *X, const double *U,
                   const double *W, const double *p, double *out) {
    const int k = which == 0 ? POG_NY : (which == 1 ? POG_NPW : POG_NEN);
    double *buf = (double *)malloc(sizeof(double) * (POG_N + POG_M + POG_NW + (size_t)k + 4));
    if (!buf) return;
    double *x = buf, *u = x + POG_N + 1, *w = u + POG_M + 1, *o = w + POG_NW + 1;
    for (size_t s = 0; s < (size_t)N; s++) {
        for (int i = 0; i < POG_N; i++) x[i] = X[(size_t)i * N + s];
        for (int i = 0; i < POG_M; i++) u[i] = U[(size_t)i * N + s];
        for (int i = 0; i < POG_NW; i++) w[i] = W[(size_t)i * N + s];
        if (which == 0) pog_out(T[s], x, u, p, w, o);
        else if (which == 1) pog_pow(T[s], x, u, p, w, o);
        else pog_en(T[s], x, u, p, w, o);
        for (int i = 0; i < k; i++) out[(size_t)i * N + s] = o[i];
    }
    free(buf);
}

static double pog_max(double a, double b) { return a > b ? a : b; }
static double pog_min(double a, double b) { return a < b ? a : b; }

static int crossed(double g0, double g1, double dir) {
    if (dir > 0) return g0 < 0 && g1 >= 0;
    if (dir < 0) return g0 > 0 && g1 <= 0;
    return (g0 < 0 && g1 >= 0) || (g0 > 0 && g1 <= 0);
}

/* Q(t0 + θh) for the quadratures (out[n..n+npw)): Q0 + h ∫₀^θ of the parabola through
   (0, P0), (1/2, Pm), (1, P1); θ = 1 is Simpson's rule */
static void quad_at(double th, double h, int n, int npw, const double *y0, const double *p0,
                    const double *pm, const double *p1, double *out) {
    const double t2 = th * th, t3 = t2 * th;
    const double w0 = h * (2.0 / 3.0 * t3 - 1.5 * t2 + th);
    const double wm = h * (-4.0 / 3.0 * t3 + 2.0 * t2);
    const double w1 = h * (2.0 / 3.0 * t3 - 0.5 * t2);
    for (int i = 0; i < npw; i++) out[n + i] = y0[n + i] + w0 * p0[i] + wm * pm[i] + w1 * p1[i];
}

/* dense output of the last step at θ into out (N values) */
static void dense_at(double th, int N, const double *y0, const double *y1, const double *d2,
                     const double *d3, double *out) {
    for (int i = 0; i < N; i++)
        out[i] = (1 - th) * y0[i] + th * (y1[i] + (1 - th) * (d2[i] + th * d3[i]));
}

/* all event functions (internal ones, then the user's through evcb) at (t, x) */
static void eval_g(pog_ctx *c, double t, const double *x, pog_cb evcb, double *xbuf,
                   const double *gbuf, int nint, int nuev, double *g) {
    uw_at(c, t);
    if (nint) pog_events(t, x, c->u, c->p, c->w, g);
    if (nuev) {
        memcpy(xbuf, x, sizeof(double) * POG_N);
        if (evcb(t)) c->failed = 1;
        for (int k = 0; k < nuev; k++) g[nint + k] = gbuf[k];
    }
}

int pog_rodas(double t_end, double *tio, double *z, double *u, double *w, pog_cb uwcb,
              pog_cb evcb, double *xbuf, double *gbuf, int nuev, const double *p,
              const int *iopt, const double *dopt, const int *iperm, const int *jpos,
              const int *lpos, const int *lr, const int *lc,
              const double *evdir, const int *evact, const double *grid, int ngrid,
              int *gidx, double *Tout, double *Zout, int cap, int *count, double *stats,
              double *evout, const int *iperm_L, const int *lpos_L, const int *spl) {
    static const double
        A21 = 1.544, A31 = 0.9466785280815826, A32 = 0.2557011698983284,
        A41 = 3.314825187068521, A42 = 2.896124015972201, A43 = 0.9986419139977817,
        A51 = 1.221224509226641, A52 = 6.019134481288629, A53 = 12.53708332932087,
        A54 = -0.687886036105895,
        C21 = -5.6688, C31 = -2.430093356833875, C32 = -0.2063599157091915,
        C41 = -0.1073529058151375, C42 = -9.594562251023355, C43 = -20.47028614809616,
        C51 = 7.496443313967647, C52 = -10.24680431464352, C53 = -33.99990352819905,
        C54 = 11.70890893206160, C61 = 8.083246795921522, C62 = -7.981132988064893,
        C63 = -31.52159432874371, C64 = 16.31930543123136, C65 = -6.058818238834054,
        GAMMA = 0.25, AL2 = 0.386, AL3 = 0.21, AL4 = 0.63,
        GM1 = 0.25, GM2 = -0.1043, GM3 = 0.1035, GM4 = -0.3620000000000023e-01,
        D21 = 10.12623508344586, D22 = -7.487995877610167, D23 = -34.80091861555747,
        D24 = -7.992771707568823, D25 = 1.025137723295662,
        D31 = -0.6762803392801253, D32 = 6.087714651680015, D33 = 16.43084320892478,
        D34 = 24.76722511418386, D35 = -6.594389125716872;
    const double SAFE = 0.9, FACMIN = 0.2, FACMAX = 6.0, EPS = 2.220446049250313e-16;
    const int n = POG_N, kl = iopt[0], ku = iopt[1], npw = iopt[2], nonauto = iopt[3];
    const int jac_const = iopt[4], L_const = iopt[5], L_diag = iopt[6], max_acc = iopt[7];
    const int grid_mode = iopt[8], nint = iopt[9], klL = iopt[10], kuL = iopt[11];
    const int N = n + npw, ld = 2 * kl + ku + 1, nev = nint + nuev, ldL = 2 * klL + kuL + 1;
    const double rtol = dopt[0], atol = dopt[1], hmax = dopt[3];
    const double budget = dopt[4];
    int status = 0;
    size_t nd = (size_t)ld * n + (L_const || L_diag ? 0 : (size_t)ldL * n) + 22 * (size_t)N
        + 2 * (size_t)n + 2 * (size_t)POG_NL + POG_NNZ + POG_NDT
        + 3 * (size_t)nev + (size_t)spl[0] + 3 * (size_t)npw + 16;
    double *mem = (double *)calloc(nd, sizeof(double));
    int *piv = (int *)malloc(sizeof(int) * 2 * (size_t)(n + 1));
    if (!mem || !piv) { free(mem); free(piv); return -4; }
    double *q = mem;
    pog_lin S = {n, kl, ku, ld, iperm, q, NULL, piv}; q += (size_t)ld * n;
    pog_lin SLt = {n, klL, kuL, ldL, iperm_L, NULL, NULL, piv + n + 1};
    if (!(L_const || L_diag)) { SLt.ab = q; q += (size_t)ldL * n; }
    S.tmp = q; q += n; SLt.tmp = q; q += n;
    double *y0 = q; q += N; double *y1 = q; q += N; double *ys = q; q += N;
    double *dy1 = q; q += N; double *dy = q; q += N; double *fx = q; q += N;
    double *k1 = q; q += N; double *k2 = q; q += N; double *k3 = q; q += N;
    double *k4 = q; q += N; double *k5 = q; q += N; double *k6 = q; q += N;
    double *cs = q; q += N; double *rb = q; q += N; double *d2 = q; q += N;
    double *d3 = q; q += N; double *zi = q; q += N; double *tmpn = q; q += N;
    double *ftmp = q; q += N; double *g0 = q; q += nev + 1; double *g1 = q; q += nev + 1;
    double *gt = q; q += nev + 1;
    double *lv0 = q; q += POG_NL; double *lvt = q; q += POG_NL;
    double *jv = q; q += POG_NNZ;
    double *dtv = q; q += POG_NDT;
    double *pq0 = q; q += npw; double *pqm = q; q += npw; double *pq1 = q; q += npw;
    int p0_ok = 0;  /* pq0 = P(t, y0) */
    const int spon = spl[0] > 0;
    if (spon) { S.sp = spl; S.spv = q; q += spl[0]; }
    (void)zi; (void)q;
    pog_ctx c = {u, w, uwcb, p, L_const, L_diag, lr, lc, lv0, lvt, &SLt, lpos_L, &stats[0], 0,
                 0, 0.0, 0.0};
    double t = tio[0], h = tio[1];
    const double span = fabs(t_end - t);
    memcpy(y0, z, sizeof(double) * N);
    if (!(h > 0)) h = 1e-6 * pog_max(span, 1e-300);
    h = pog_min(h, hmax);
    int have_jac = 0, have_lu = 0, reject = 0, nacc_call = 0, nsing = 0, last = 0;
    double h_lu = -1.0, hacc = 0.0, erracc = 1.0;
    double hopt = h;
    uw_at(&c, t);
    pog_L(t, 0, 0, p, w, lv0);
    c.t0 = t;
    if (nev) eval_g(&c, t, y0, evcb, xbuf, gbuf, nint, nuev, g0);
    if (c.failed) { status = -5; goto out; }
    while (1) {
        if (t >= t_end) { status = 0; break; }
        if (!grid_mode && *count + 2 > cap) { status = 2; break; }
        if (nacc_call >= max_acc) { status = 3; break; }
        if (stats[0] > budget) { status = -3; break; }
        double hmin = 10.0 * EPS * pog_max(fabs(t), fabs(t_end));
        if (h <= hmin) { status = -1; break; }
        last = 0;
        hopt = h;
        if (t + 1.0001 * h >= t_end) { h = t_end - t; last = 1; }
        if (!reject) {
            /* Jacobian, L and the powers P at the step start; ∂F/∂t */
            uw_at(&c, t);
            if (!jac_const || !have_jac) {
                pog_jac(t, y0, u, p, w, jv);
                stats[1] += 1;
                have_jac = 1;
                have_lu = 0;
            }
            if (!L_const) { pog_L(t, 0, 0, p, w, lv0); have_lu = 0; }
            c.t0 = t;
            eval_F(&c, t, y0, dy1, NULL, 0, ftmp);
            if (npw && !p0_ok) { pog_pow(t, y0, u, p, w, pq0); p0_ok = 1; }
            if (nonauto == 2) {
                /* L0 ∂F/∂t = ∂r/∂t − L̇ L0⁻¹ r at (t0, x0); dy1 = r there */
                pog_dt(t, y0, u, p, w, dtv);
                memcpy(fx, dtv, sizeof(double) * n);
                if (!L_const && !L_at(&c, t)) {
                    memcpy(ftmp, dy1, sizeof(double) * n);
                    L_solve(&c, ftmp);
                    for (int k = 0; k < POG_NL; k++) fx[lr[k]] -= dtv[n + k] * ftmp[lc[k]];
                }
            } else if (nonauto) {
                /* one-sided (a restart sits on a kink of the inputs), second order, with
                   a step tied to h: inputs given as Python functions carry rounding noise
                   (~1e-11 relative, from their own differences) that a sqrt(eps) step
                   would amplify into the stages */
                double delt = pog_max(1e-3 * h, sqrt(EPS) * pog_max(1e-5, fabs(t)));
                eval_F(&c, t + delt, y0, fx, NULL, 0, ftmp);
                eval_F(&c, t + 2 * delt, y0, k1, NULL, 0, ftmp);
                for (int i = 0; i < n; i++) fx[i] = (4 * fx[i] - 3 * dy1[i] - k1[i]) / (2 * delt);
            }
            if (c.failed) { status = c.failed == 2 ? -2 : -5; break; }
        }
        const double fac = 1.0 / (h * GAMMA);
        if (!have_lu || h != h_lu) {
            stats[4] += 1;
            S.sparse = 0;
            if (spon) {
                const int *sj = spl + spl[9], *sl = spl + spl[10];
                memset(S.spv, 0, sizeof(double) * (size_t)spl[0]);
                for (int k = 0; k < POG_NL; k++) S.spv[sl[k]] += fac * lv0[k];
                for (int k = 0; k < POG_NNZ; k++) S.spv[sj[k]] -= jv[k];
                S.sparse = !sp_factor(spl, S.spv, n, S.tmp);
                if (!S.sparse) stats[5] += 1;
            }
            if (!S.sparse) {
                memset(S.ab, 0, sizeof(double) * (size_t)ld * n);
                for (int k = 0; k < POG_NL; k++) S.ab[lpos[k]] += fac * lv0[k];
                for (int k = 0; k < POG_NNZ; k++) S.ab[jpos[k]] -= jv[k];
            }
            if (!S.sparse && band_factor(S.ab, S.piv, n, kl, ku)) {
                have_lu = 0;
                if (++nsing >= 6) { status = -2; break; }
                h *= 0.5; reject = 1; continue;
            }
            have_lu = 1; h_lu = h;
        }
        /* stage solve: k = E⁻¹ (F_i + hd fx + L0 cs/h...) with cs the Σ c_ij k_j (scaled) */
#define STAGE(K, F, HD, WITHC)                                                          \
        do {                                                                            \
            for (int i = 0; i < n; i++) rb[i] = (F)[i] + ((HD) != 0.0 ? (HD) * fx[i] : 0.0); \
            if (WITHC) L_mul_add(lv0, lr, lc, cs, rb);                                  \
            memcpy(K, rb, sizeof(double) * n);                                          \
            lin_solve(&S, K);                                                           \
        } while (0)
        const double hd1 = nonauto ? h * GM1 : 0.0, hd2 = nonauto ? h * GM2 : 0.0;
        const double hd3 = nonauto ? h * GM3 : 0.0, hd4 = nonauto ? h * GM4 : 0.0;
        STAGE(k1, dy1, hd1, 0);
        for (int i = 0; i < n; i++) ys[i] = y0[i] + A21 * k1[i];
        eval_F(&c, t + AL2 * h, ys, dy, NULL, 0, ftmp);
        for (int i = 0; i < n; i++) cs[i] = (C21 / h) * k1[i];
        STAGE(k2, dy, hd2, 1);
        for (int i = 0; i < n; i++) ys[i] = y0[i] + A31 * k1[i] + A32 * k2[i];
        eval_F(&c, t + AL3 * h, ys, dy, NULL, 0, ftmp);
        for (int i = 0; i < n; i++) cs[i] = (C31 * k1[i] + C32 * k2[i]) / h;
        STAGE(k3, dy, hd3, 1);
        for (int i = 0; i < n; i++) ys[i] = y0[i] + A41 * k1[i] + A42 * k2[i] + A43 * k3[i];
        eval_F(&c, t + AL4 * h, ys, dy, NULL, 0, ftmp);
        for (int i = 0; i < n; i++) cs[i] = (C41 * k1[i] + C42 * k2[i] + C43 * k3[i]) / h;
        STAGE(k4, dy, hd4, 1);
        for (int i = 0; i < n; i++)
            ys[i] = y0[i] + A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i];
        eval_F(&c, t + h, ys, dy, NULL, 0, ftmp);
        for (int i = 0; i < n; i++)
            cs[i] = (C51 * k1[i] + C52 * k2[i] + C53 * k3[i] + C54 * k4[i]) / h;
        STAGE(k5, dy, 0.0, 1);
        for (int i = 0; i < n; i++) ys[i] += k5[i];        /* embedded solution */
        eval_F(&c, t + h, ys, dy, NULL, 0, ftmp);
        for (int i = 0; i < n; i++)
            cs[i] = (C61 * k1[i] + C62 * k2[i] + C63 * k3[i] + C64 * k4[i] + C65 * k5[i]) / h;
        STAGE(k6, dy, 0.0, 1);
#undef STAGE
        if (c.failed) { status = c.failed == 2 ? -2 : -5; break; }
        double err = 0.0;
        for (int i = 0; i < n; i++) {
            y1[i] = ys[i] + k6[i];
            double sk = atol + rtol * pog_max(fabs(y0[i]), fabs(y1[i]));
            double e = k6[i] / sk;
            err += e * e;
        }
        err = sqrt(err / n);
        if (!isfinite(err)) err = 1e10;
        double f = pog_max(1.0 / FACMAX, pog_min(1.0 / FACMIN, pow(err, 0.25) / SAFE));
        double hnew = h / f;
        if (err <= 1.0) {
            /* accepted; predictive controller of Gustafsson */
            if (hacc > 0) {
                double fg = (hacc / h) * pow(err * err / erracc, 0.25) / SAFE;
                fg = pog_max(1.0 / FACMAX, pog_min(1.0 / FACMIN, fg));
                f = pog_max(f, fg);
                hnew = h / f;
            }
            hacc = h; erracc = pog_max(1e-2, err);
            for (int i = 0; i < n; i++) {
                d2[i] = D21 * k1[i] + D22 * k2[i] + D23 * k3[i] + D24 * k4[i] + D25 * k5[i];
                d3[i] = D31 * k1[i] + D32 * k2[i] + D33 * k3[i] + D34 * k4[i] + D35 * k5[i];
            }
            double t1 = last ? t_end : t + h;
            if (npw) {
                /* the quadratures Q' = P: Simpson's rule on the dense output over the step,
                   and within it the integral of the parabola through P(t0), P(t0 + h/2),
                   P(t1) (grid points, events) */
                dense_at(0.5, n, y0, y1, d2, d3, tmpn);
                uw_at(&c, t + 0.5 * h);
                pog_pow(t + 0.5 * h, tmpn, u, p, w, pqm);
                uw_at(&c, t1);
                pog_pow(t1, y1, u, p, w, pq1);
                quad_at(1.0, h, n, npw, y0, pq0, pqm, pq1, y1);
            }
            double th_stop = 1.0;
            int fired = -1;
            if (nev) {
                eval_g(&c, t1, y1, evcb, xbuf, gbuf, nint, nuev, g1);
                for (int k = 0; k < nev; k++) {
                    if (!evact[k] || !crossed(g0[k], g1[k], evdir[k])) continue;
                    /* Illinois on θ ∈ [lo, hi], g(lo) of the old sign, g(hi) of the new */
                    double lo = 0.0, hi = 1.0, glo = g0[k], ghi = g1[k];
                    int side = 0;
                    for (int it = 0; it < 100 && (hi - lo) * h > 4 * EPS * pog_max(1.0, fabs(t1)); it++) {
                        double th = (ghi != glo) ? (lo * ghi - hi * glo) / (ghi - glo) : 0.5 * (lo + hi);
                        if (!(th > lo && th < hi)) th = 0.5 * (lo + hi);
                        dense_at(th, n, y0, y1, d2, d3, tmpn);
                        eval_g(&c, t + th * h, tmpn, evcb, xbuf, gbuf, nint, nuev, gt);
                        double gm = gt[k];
                        if (crossed(glo, gm, evdir[k]) || gm == 0.0) {
                            hi = th; ghi = gm;
                            if (side == 1) glo *= 0.5;
                            side = 1;
                        } else {
                            lo = th; glo = gm;
                            if (side == -1) ghi *= 0.5;
                            side = -1;
                        }
                    }
                    if (hi < th_stop) { th_stop = hi; fired = k; }
                    else if (fired < 0) { fired = k; }
                }
                if (c.failed) { status = -5; break; }
            }
            double tlim = fired >= 0 ? (th_stop >= 1.0 ? t1 : t + th_stop * h) : t1;
            if (fired >= 0 && th_stop < 1.0) {
                dense_at(th_stop, n, y0, y1, d2, d3, ys);
                quad_at(th_stop, h, n, npw, y0, pq0, pqm, pq1, ys);
            } else memcpy(ys, y1, sizeof(double) * N);
            /* output */
            if (grid_mode) {
                while (*gidx < ngrid && grid[*gidx] <= tlim) {
                    double tg = grid[*gidx];
                    double *dst = Zout + (size_t)(*count) * N;
                    if (tg == tlim) memcpy(dst, ys, sizeof(double) * N);
                    else {
                        double th = (tg - t) / h;
                        dense_at(th, n, y0, y1, d2, d3, dst);
                        quad_at(th, h, n, npw, y0, pq0, pqm, pq1, dst);
                    }
                    Tout[*count] = tg;
                    (*count)++; (*gidx)++;
                }
            } else {
                Tout[*count] = tlim;
                memcpy(Zout + (size_t)(*count) * N, ys, sizeof(double) * N);
                (*count)++;
            }
            stats[2] += 1;
            nacc_call++;
            memcpy(y0, ys, sizeof(double) * N);
            /* P at the new step start is P(t1, y1) unless an event cut the step */
            p0_ok = npw && tlim == t1 && !(fired >= 0 && th_stop < 1.0);
            if (p0_ok) memcpy(pq0, pq1, sizeof(double) * npw);
            t = tlim;
            if (hnew > hmax) hnew = hmax;
            if (reject && hnew > h) hnew = h;
            reject = 0; nsing = 0;
            h = hnew;
            if (fired >= 0) {
                evout[0] = tlim; evout[1] = fired;
                status = 1;
                break;
            }
            if (nev) memcpy(g0, g1, sizeof(double) * nev);
            if (last) { t = t_end; h = pog_max(h, hopt); }
        } else {
            reject = 1;
            stats[3] += 1;
            h = hnew;
        }
    }
out:
    tio[0] = t; tio[1] = h;
    memcpy(z, y0, sizeof(double) * N);
    free(mem); free(piv);
    return status;
}

/* K runs of pog_rodas over (t0, t_end], one per parameter vector, each with its own
   adaptive step control, calling the kernel exactly as the Python driver does for a run
   without events and without callbacks (constant inputs and run-time values): repeated
   calls of at most iopt[7] accepted steps until it returns 0 (t_end) or fails.
   Z0 (K x N), U (K x m), P (K x np): the initial states (with the quadratures, N = n +
   iopt[2]), inputs and parameter vectors of the cases, row-major; w: the run-time values
   (the same for every case). grid (ngrid): the output times after t0; tg (nt = at0 +
   ngrid): all output times, t0 first when at0 = 1.
   Out, per case k: Zout[k] (nt x N) the samples (t0's from Z0 when at0), Yout[k] (nt x ny,
   when with_y) the outputs at the samples, status[k] (0 or pog_rodas' failure code),
   count[k] the samples written, tend[k] / zend[k] (N) the time and state reached, stats[k]
   (6) as pog_rodas'. A failing case ends only its own run. Returns the number of failed
   cases, or -4 when out of memory. */
int pog_rodas_batch(int K, double t0, double t_end, double h0, const double *Z0,
                    const double *U, const double *w0, const double *P, int np_,
                    const int *iopt, const double *dopt, const int *iperm, const int *jpos,
                    const int *lpos, const int *lr, const int *lc, const double *grid,
                    int ngrid, const double *tg, int at0, const int *iperm_L,
                    const int *lpos_L, const int *spl, double *Zout, double *Yout,
                    int with_y, int *status, int *count, double *tend, double *zend,
                    double *stats) {
    const int N = POG_N + iopt[2], nt = at0 + ngrid, cap = ngrid > 0 ? ngrid : 1;
    double *mem = (double *)malloc(sizeof(double) *
        ((size_t)POG_M + POG_NW + POG_N + POG_NY + (size_t)cap + 10));
    if (!mem) return -4;
    double *u = mem, *w = u + POG_M + 1, *xbuf = w + POG_NW + 1, *Tout = xbuf + POG_N + 1;
    double gbuf[1] = {0.0}, evdir[1] = {0.0}, evout[2] = {0.0, 0.0};
    int evact[1] = {0};
    int nfail = 0;
    for (int k = 0; k < K; k++) {
        const double *p = P + (size_t)k * np_;
        double *Zk = Zout + (size_t)k * nt * N, *z = zend + (size_t)k * N;
        double tio[2] = {t0, h0};
        int gidx = 0, cnt = 0, s;
        memcpy(u, U + (size_t)k * POG_M, sizeof(double) * POG_M);
        memcpy(w, w0, sizeof(double) * POG_NW);
        memcpy(z, Z0 + (size_t)k * N, sizeof(double) * N);
        if (at0) memcpy(Zk, z, sizeof(double) * N);
        do {
            s = pog_rodas(t_end, tio, z, u, w, NULL, NULL, xbuf, gbuf, 0, p, iopt, dopt,
                          iperm, jpos, lpos, lr, lc, evdir, evact, grid, ngrid, &gidx, Tout,
                          Zk + (size_t)at0 * N, cap, &cnt, stats + (size_t)k * 6, evout,
                          iperm_L, lpos_L, spl);
        } while (s == 3);
        status[k] = s;
        count[k] = at0 + cnt;
        tend[k] = tio[0];
        if (s != 0) nfail++;
        if (with_y && POG_NY > 0) {
            double *Yk = Yout + (size_t)k * nt * POG_NY;
            for (int j = 0; j < at0 + cnt; j++)
                pog_out(tg[j], Zk + (size_t)j * N, u, p, w, Yk + (size_t)j * POG_NY);
        }
    }
    free(mem);
    return nfail;
}
"""


# ----------------------------------------------------------------------------------------
# Cache and build
# ----------------------------------------------------------------------------------------

def cache_dir(path: str | os.PathLike | None = None) -> pathlib.Path:
    """The directory of compiled models: ``path``, else ``$POG_CACHE_DIR``, else a ``pog``
    folder in the user cache directory (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    if path is None:
        path = os.environ.get("POG_CACHE_DIR")
    if path is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                 ".cache")
        path = os.path.join(base, "pog")
    p = pathlib.Path(path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _find_cc() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _build_c(source: str, so_path: pathlib.Path) -> None:
    cc = _find_cc()
    if cc is None:
        raise ModelError("no C compiler found for backend='c'",
                         hint="install a C compiler (cc) or use backend='numpy'")
    c_path = so_path.with_suffix(".c")
    _write_atomic(c_path, source.encode())
    fd, tmp = tempfile.mkstemp(dir=so_path.parent, suffix=".so")
    os.close(fd)
    # -O1 for large generated sources: -O2 doubles the build time of straight-line code of
    # a 1000-stage model for little run-time gain
    opt = "-O2" if len(source) < 200_000 else "-O1"
    cmd = [cc, opt, "-shared", "-fPIC", "-std=c99", "-o", tmp, str(c_path), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        os.unlink(tmp)
        raise ModelError(f"C build of {so_path.name} took more than 10 minutes",
                         hint="use backend='numpy' for very large models") from None
    if proc.returncode != 0:
        os.unlink(tmp)
        raise ModelError(f"C build failed: {proc.stderr[-2000:]}",
                         hint="use backend='numpy'; please report the model")
    os.replace(tmp, so_path)


# Beyond this size the C build of the generated functions takes longer than it saves (the
# kernels themselves are banded and scale linearly).
_C_BENEFIT_MAX_N = 5000


def compile_model(model, *, backend: str = "auto",
                  cache_dir: str | os.PathLike | None = None) -> "CompiledModel":
    """Compile ``model`` (a :class:`pog.Model`, a :class:`SystemSpec` or a closed loop of
    :mod:`pog.blocks`) into a :class:`CompiledModel`.

    ``backend``: ``"numpy"`` (generated Python, always available), ``"c"`` (generated C
    through the system compiler, plus compiled integration kernels: the Rosenbrock method
    ``"rodas"`` and the fixed-step trapezoidal rule) or ``"auto"`` (C when a compiler is
    found and the model has at most a few thousand states, else numpy). Code is
    cached under :func:`cache_dir` by a hash of the model's structure, not of its values.
    """
    if backend not in ("auto", "numpy", "c"):
        raise ModelError(f"unknown backend {backend!r}", where="backend",
                         hint="use 'auto', 'numpy' or 'c'")
    spec = _as_spec(model)
    if backend == "auto":
        backend = "c" if (_find_cc() and spec.n <= _C_BENEFIT_MAX_N) else "numpy"
    key = spec.structure_key()
    root = globals()["cache_dir"](cache_dir)
    meta_path = root / f"{key}.json"
    py_path = root / f"{key}.py"
    c_path = root / f"{key}.c"
    gen: _Generated | None = None
    if meta_path.exists() and py_path.exists() and (backend == "numpy" or c_path.exists()):
        try:
            meta = json.loads(meta_path.read_text())
            gen = _Generated(key, meta, py_path.read_text(),
                             c_path.read_text() if c_path.exists() else None)
        except (OSError, ValueError):
            gen = None
    cache_hit = gen is not None
    if cache_hit:
        # values are not part of the structure: take them from this model, not the cache
        gen.meta["parameter_defaults"] = [spec.parameters.get(k) for k in spec.parameter_symbols]
    if gen is None:
        gen = _generate(spec, key, want_c=(backend == "c"))
        _write_atomic(py_path, gen.py_source.encode())
        if gen.c_source is not None:
            _write_atomic(c_path, gen.c_source.encode())
        _write_atomic(meta_path, json.dumps(gen.meta).encode())
    cm = CompiledModel(gen.meta, gen.py_source, gen.c_source, backend, str(root))
    cm.cache_hit = cache_hit
    cm.spec = spec
    return cm


def _as_spec(model) -> SystemSpec:
    if isinstance(model, SystemSpec):
        return model
    if hasattr(model, "to_spec"):
        return model.to_spec()
    if hasattr(model, "A") and hasattr(model, "L") and hasattr(model, "states"):
        return spec_from_model(model)
    raise ModelError(f"cannot compile {type(model).__name__}",
                     hint="pass a pog.Model (pog.derive(graph)) or a pog.blocks.ClosedLoop")


def _band_order(n: int, r: np.ndarray, c: np.ndarray) -> tuple[int, int, np.ndarray]:
    """(kl, ku, iperm) of the pattern (r, c) plus the diagonal: a reverse Cuthill–McKee
    ordering when it narrows the band (LU cost ≈ n kl (kl + ku)), else the natural one."""
    rows = np.concatenate([r, np.arange(n)]).astype(np.int64)
    cols = np.concatenate([c, np.arange(n)]).astype(np.int64)

    def bands(iperm):
        d = iperm[rows] - iperm[cols]
        return int(max(d.max(), 0)), int(max((-d).max(), 0))

    best = np.arange(n)
    kl, ku = bands(best)
    if n > 2 and kl + ku > 0:
        import scipy.sparse as sps
        from scipy.sparse.csgraph import reverse_cuthill_mckee
        P = sps.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        perm = np.asarray(reverse_cuthill_mckee((P + P.T).tocsr(), symmetric_mode=True))
        iperm = np.empty(n, dtype=np.int64)
        iperm[perm] = np.arange(n)
        kl2, ku2 = bands(iperm)
        if kl2 * (kl2 + ku2) < kl * (kl + ku):
            best, kl, ku = iperm, kl2, ku2
    return kl, ku, best


_SPARSE_LU_MAX_N = 400  # the elimination plan is built in Python: O(n²) sets


def _min_degree_order(n: int, rows: np.ndarray, cols: np.ndarray) -> list[int]:
    """A minimum-degree elimination order of the symmetric pattern of (rows, cols)."""
    adj = [set() for _ in range(n)]
    for i, j in zip(rows.tolist(), cols.tolist()):
        if i != j:
            adj[i].add(j)
            adj[j].add(i)
    alive = set(range(n))
    order = []
    for _ in range(n):
        k = min(alive, key=lambda v: (len(adj[v]), v))
        nb = adj[k]
        for a in nb:
            adj[a] |= nb
            adj[a].discard(a)
            adj[a].discard(k)
        alive.discard(k)
        order.append(k)
        adj[k] = set()
    return order


def _sparse_lu_plan(n: int, rows: np.ndarray, cols: np.ndarray, kl: int, ku: int,
                    jr: np.ndarray, jc: np.ndarray, lr: np.ndarray, lc: np.ndarray):
    """The elimination plan of a sparse LU with diagonal pivots in a minimum-degree order
    (the kernels check each pivot against its column and fall back to the band LU with
    partial pivoting when it is small), packed into one int32 array; ``None`` when it would
    not be cheaper than the band LU. Layout: a header of 12 offsets, then ``diag`` (n),
    ``lstart``/``ustart`` (n + 1), ``lrow``/``lpos``, ``ucol``/``upos``, ``upd`` (the
    update targets in loop order), the positions of the Jacobian and ``L`` nonzeros, and
    ``iperm``."""
    if n < 2 or n > _SPARSE_LU_MAX_N:
        return None
    order = _min_degree_order(n, rows, cols)
    iperm = np.empty(n, dtype=np.int64)
    iperm[order] = np.arange(n)
    pat = [set() for _ in range(n)]  # row i of the permuted matrix: its column indices
    for i, j in zip(iperm[rows].tolist(), iperm[cols].tolist()):
        pat[i].add(j)
    for i in range(n):
        pat[i].add(i)
    colpat = [set() for _ in range(n)]
    for i in range(n):
        for j in pat[i]:
            colpat[j].add(i)
    Lk, Uk = [], []
    ops = 0
    for k in range(n):
        below = sorted(i for i in colpat[k] if i > k)
        right = sorted(j for j in pat[k] if j > k)
        for i in below:
            for j in right:
                if j not in pat[i]:
                    pat[i].add(j)
                    colpat[j].add(i)
        Lk.append(below)
        Uk.append(right)
        ops += len(below) * (len(right) + 1)
    solve_ops = sum(len(b) + len(r) for b, r in zip(Lk, Uk))
    # a Rosenbrock step: one factorisation and six solves
    if ops + 6 * solve_ops >= 0.7 * n * (kl * (kl + ku) + 6 * (2 * kl + ku)):
        return None
    posmap: dict[tuple[int, int], int] = {}
    for i in range(n):
        for j in sorted(pat[i]):
            posmap[(i, j)] = len(posmap)
    diag = [posmap[(k, k)] for k in range(n)]
    lstart, lrow, lpos, ustart, ucol, upos, upd = [0], [], [], [0], [], [], []
    for k in range(n):
        for i in Lk[k]:
            lrow.append(i)
            lpos.append(posmap[(i, k)])
            for j in Uk[k]:
                upd.append(posmap[(i, j)])
        for j in Uk[k]:
            ucol.append(j)
            upos.append(posmap[(k, j)])
        lstart.append(len(lrow))
        ustart.append(len(ucol))
    jpos = [posmap[(int(iperm[i]), int(iperm[j]))] for i, j in zip(jr, jc)]
    Lpos = [posmap[(int(iperm[i]), int(iperm[j]))] for i, j in zip(lr, lc)]
    parts = [diag, lstart, lrow, lpos, ustart, ucol, upos, upd, jpos, Lpos,
             iperm.tolist()]
    head = [len(posmap)]
    off = 12
    for part in parts:
        head.append(off)
        off += len(part)
    flat = head + [v for part in parts for v in part]
    return dict(plan=np.ascontiguousarray(flat, dtype=np.int32), ops=ops,
                solve_ops=solve_ops, nv=len(posmap))


_LOAD_LOCK = threading.Lock()

#: ``int callback(double t)`` of the compiled Rosenbrock kernel (inputs, user events)
RODAS_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double)


class Kernel:
    """The compiled C library of one model, as the solvers call it.

    ``rodas`` (``pog_rodas``: Rodas4 with events and dense output from one time to the
    next), ``trap`` (``pog_trap``: fixed-step trapezoidal rule), ``rodas_batch``
    (``pog_rodas_batch``: K parameter vectors in one call) and ``eval_many``
    (``pog_eval_many``: outputs, powers or energies at many samples) are the ctypes
    functions with their argument types set; ``L_rows``/``L_cols`` the pattern of ``L``
    that the kernels take. The C signatures are documented in the kernel sources.
    """

    def __init__(self, lib: ctypes.CDLL, L_rows: np.ndarray, L_cols: np.ndarray):
        self.lib = lib
        self.rodas = lib.pog_rodas
        self.trap = lib.pog_trap
        self.rodas_batch = getattr(lib, "pog_rodas_batch", None)
        self.eval_many = lib.pog_eval_many
        self.L_rows, self.L_cols = L_rows, L_cols

    def __repr__(self) -> str:
        return f"<pog kernel {self.lib._name}>"


class CompiledModel:
    """A compiled model: numeric functions of ``(t, x, u, p, w)``.

    ``L(t) ẋ = r``: :meth:`rhs` gives ``ẋ`` (a numeric solve with ``L``), :meth:`jacobian`
    ``∂ẋ/∂x = L⁻¹ ∂r/∂x`` (dense, or ``scipy.sparse`` CSC for large models), :meth:`outputs`
    ``y``. Picklable: the generated sources travel with it, and the C library is reloaded
    from the cache (or rebuilt) in the receiving process.
    """

    def __init__(self, meta: dict, py_source: str, c_source: str | None, backend: str,
                 root: str):
        self.meta = meta
        self.py_source = py_source
        self.c_source = c_source
        self.backend = backend
        self.root = root
        self.cache_hit = False
        self.spec: SystemSpec | None = None
        self._setup()

    # -- pickling ----------------------------------------------------------------------
    def __getstate__(self):
        return dict(meta=self.meta, py_source=self.py_source, c_source=self.c_source,
                    backend=self.backend, root=self.root)

    def __setstate__(self, state):
        self.__init__(state["meta"], state["py_source"], state["c_source"], state["backend"],
                      state["root"])
        self.cache_hit = True

    def _setup(self) -> None:
        m = self.meta
        ns: dict[str, Any] = {}
        exec(compile(self.py_source, f"<pog compiled {m['name']}>", "exec"), ns)
        self._py = ns
        self.n = m["n"]
        self.state_names: list[str] = m["state_names"]
        self.input_names: list[str] = m["input_names"]
        self.output_names: list[str] = m["output_names"]
        self.parameter_names: list[str] = m["parameter_names"]
        self.runtime_names: list[str] = m["runtime_names"]
        self.power_names: list[str] = m["power_names"]
        self.power_kinds: list[str] = m["power_kinds"]
        self.energy_names: list[str] = m["energy_names"]
        self.event_names: list[str] = m["event_names"]
        self.time_varying: dict[str, tuple[int, int]] = {k: tuple(v) for k, v in
                                                         m["time_varying"].items()}
        self.block_states = {k: tuple(v) for k, v in m["block_states"].items()}
        d = m["discrete"]
        #: the control blocks' discrete events and schedules, and the discrete values at t0
        self.discrete_events: tuple[DiscreteEvent, ...] = tuple(
            DiscreteEvent.from_json(e) for e in d["discrete_events"])
        self.schedules: tuple[DiscreteSchedule, ...] = tuple(
            DiscreteSchedule.from_json(e) for e in d["schedules"])
        self.discrete_init: dict[int, float] = {int(k): float(v)
                                                for k, v in d["discrete_init"].items()}
        self._jr = np.asarray(m["jac_rows"], dtype=np.int32)
        self._jc = np.asarray(m["jac_cols"], dtype=np.int32)
        self._lr = np.asarray(m["L_rows"], dtype=np.int32)
        self._lc = np.asarray(m["L_cols"], dtype=np.int32)
        self.L_const = m["L_const"]
        self.L_diagonal = m["L_diagonal"]
        self.jac_const = m["jac_const"]
        self.sparse = self.n >= _SPARSE_FROM
        self._rhs_py = ns["rhs"]
        self._jac_py = ns["jac"]
        self._L_py = ns["Lvals"]
        self._events_py = ns["events"]
        self.t_explicit = bool(m.get("t_explicit", True))
        #: the C library has ∂r/∂t, ∂L/∂t, ∂P/∂t (pog_dt) for the Rosenbrock stages
        self.dt_symbolic = bool(m.get("dt_symbolic", False))
        #: L reads t / these run-time values (None: unknown, an older cache entry)
        self.L_t = bool(m.get("L_t", True))
        self.L_runtime = m.get("L_runtime")
        self._band: dict | None = None
        #: the compiled C library as the solvers call it (None with the numpy backend)
        self.kernel: Kernel | None = None
        if self.backend == "c":
            self._load_c()
        self._L_cache: tuple | None = None

    def _load_c(self) -> None:
        so = pathlib.Path(self.root) / f"{self.meta['key']}.{sys.implementation.cache_tag}.so"
        with _LOAD_LOCK:
            if not so.exists():
                if self.c_source is None:
                    raise ModelError("compiled C model has no source to rebuild from",
                                     hint="compile it again with backend='c'")
                so.parent.mkdir(parents=True, exist_ok=True)
                _build_c(self.c_source, so)
            lib = ctypes.CDLL(str(so))
        dp = ctypes.POINTER(ctypes.c_double)
        ip = ctypes.POINTER(ctypes.c_int)
        for name in ("pog_rhs", "pog_jac", "pog_L", "pog_out", "pog_pow", "pog_events",
                     "pog_dt", "pog_en"):
            f = getattr(lib, name)
            f.restype = None
            f.argtypes = [ctypes.c_double, dp, dp, dp, dp, dp]
        ci, cd = ctypes.c_int, ctypes.c_double
        lib.pog_trap.restype = ci
        lib.pog_trap.argtypes = [cd, cd, ci, dp, dp, ci, dp, ci, dp, dp, ip, ip, ip, ip, ip, ip,
                                 ci, cd, ci, ip]
        lib.pog_rodas.restype = ci
        lib.pog_rodas.argtypes = [cd, dp, dp, dp, dp, RODAS_CALLBACK, RODAS_CALLBACK, dp, dp, ci,
                                  dp, ip, dp, ip, ip, ip, ip, ip, dp, ip, dp, ci, ip, dp,
                                  dp, ci, ip, dp, dp, ip, ip, ip]
        lib.pog_eval_many.restype = None
        lib.pog_eval_many.argtypes = [ci, ci, dp, dp, dp, dp, dp, dp]
        if hasattr(lib, "pog_rodas_batch"):  # absent from a library built before version 9
            lib.pog_rodas_batch.restype = ci
            lib.pog_rodas_batch.argtypes = [ci, cd, cd, cd, dp, dp, dp, dp, ci, ip, dp, ip,
                                            ip, ip, ip, ip, dp, ci, dp, ci, ip, ip, ip, dp,
                                            dp, ci, ip, ip, dp, dp, dp]
        self.kernel = Kernel(lib, self._lr, self._lc)

    # -- linear algebra of the compiled kernels ----------------------------------------------
    def band_structure(self) -> dict:
        """The ordering and band of the Newton / Rosenbrock matrix ``c L − ∂r/∂x`` used by the
        compiled kernels: a reverse Cuthill–McKee permutation when it narrows the band
        (a chain of stages becomes tridiagonal-like), else the natural order. Returns
        ``kl``, ``ku``, ``iperm`` (position of each state), ``jpos``/``lpos`` (band storage
        index of each Jacobian / ``L`` nonzero) and ``flops`` (≈ cost of one LU); and the
        same for ``L`` alone (``L_kl``, ``L_ku``, ``L_iperm``, ``L_lpos``), which the
        Rosenbrock kernel factorises at the stage times when ``L`` depends on ``t``: an
        energy matrix is mostly block diagonal, its own band much narrower than that of
        ``c L − ∂r/∂x``."""
        if self._band is not None:
            return self._band
        n = self.n
        kl, ku, best = _band_order(n, np.concatenate([self._jr, self._lr]),
                                   np.concatenate([self._jc, self._lc]))
        klL, kuL, bestL = _band_order(n, self._lr, self._lc)

        def pos(r, c, order, kl, ku):
            ld, kv = 2 * kl + ku + 1, kl + ku
            i, j = order[r], order[c]
            return np.ascontiguousarray(j * ld + kv + i - j, dtype=np.int32)

        self._band = dict(kl=kl, ku=ku, iperm=np.ascontiguousarray(best, dtype=np.int32),
                          jpos=pos(self._jr, self._jc, best, kl, ku),
                          lpos=pos(self._lr, self._lc, best, kl, ku),
                          flops=float(n) * (kl + 1) * (kl + ku + 1),
                          L_kl=klL, L_ku=kuL,
                          L_iperm=np.ascontiguousarray(bestL, dtype=np.int32),
                          L_lpos=pos(self._lr, self._lc, bestL, klL, kuL))
        rows = np.concatenate([self._jr, self._lr]).astype(np.int64)
        cols = np.concatenate([self._jc, self._lc]).astype(np.int64)
        sp_plan = _sparse_lu_plan(n, rows, cols, kl, ku, self._jr, self._jc, self._lr,
                                  self._lc)
        #: sparse LU plan of the Rosenbrock matrix (pog_rodas), an int32 array ([0] = no plan)
        self._band["sparse"] = sp_plan["plan"] if sp_plan else np.zeros(1, dtype=np.int32)
        return self._band

    # -- parameters ---------------------------------------------------------------------
    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """The parameter vector ``p`` (order :attr:`parameter_names`) from the model's values,
        with ``overrides`` by name. Missing values raise :class:`~pog.errors.ParameterError`."""
        overrides = dict(overrides or {})
        names = self.parameter_names
        for k in overrides:
            if k not in names:
                import difflib
                near = difflib.get_close_matches(k, names, n=3)
                if k in self.time_varying:
                    hint = f"{k!r} is time-varying: pass it in time_varying={{{k!r}: f}}"
                else:
                    hint = ("did you mean " + " or ".join(near) + "?") if near else \
                        ("known: " + ", ".join(names)) if names else "the model has none"
                raise ParameterError(f"unknown parameter {k!r} for model "
                                     f"{self.meta['name']!r}", where=k, hint=hint)
        out = np.empty(len(names))
        missing = []
        for i, (k, v) in enumerate(zip(names, self.meta["parameter_defaults"])):
            v = overrides.get(k, v)
            if v is None:
                missing.append(k)
                continue
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"parameter {k!r}: value {v!r} is not a number",
                                     where=k) from None
            if not np.isfinite(out[i]):
                raise ParameterError(f"parameter {k!r}: value {v!r} is not finite", where=k)
        if missing:
            raise ParameterError(f"model {self.meta['name']!r}: parameters without a value: "
                                 f"{', '.join(missing)}", where=", ".join(missing),
                                 hint="pass params={name: value}")
        return out

    def runtime_vector(self) -> np.ndarray:
        return np.asarray(self.meta["runtime_defaults"], dtype=float)

    # -- numeric functions ----------------------------------------------------------------
    def residual(self, t: float, x, u, p, w=()) -> np.ndarray:
        """``r = A x + B u + n`` (the right-hand side before the solve with ``L``)."""
        return self._rhs_py(t, x, u, p, w)

    def L(self, t: float, p, w=()):
        """``L(t)`` as a dense array (sparse CSC for large models)."""
        vals = self._L_py(t, None, None, p, w)
        if self.sparse:
            import scipy.sparse as sps
            return sps.csc_matrix((vals, (self._lr, self._lc)), shape=(self.n, self.n))
        M = np.zeros((self.n, self.n))
        np.add.at(M, (self._lr, self._lc), vals)
        return M

    @property
    def L_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns (int32) of the nonzero entries of ``L``, in the order of the
        values the generated code returns."""
        return self._lr, self._lc

    @property
    def jacobian_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns (int32) of the nonzero entries of ``∂r/∂x``."""
        return self._jr, self._jc

    def factor_L(self, t: float, p, w=()):
        """``L(t)`` factorised (diagonal, sparse or dense LU), for :meth:`solve`; computed
        once and kept when ``L`` is constant."""
        if self.L_const and self._L_cache is not None and self._L_cache[0] is p \
                and np.array_equal(self._L_cache[1], p):
            return self._L_cache[2]
        vals = np.asarray(self._L_py(t, None, None, p, w), dtype=float)
        if self.L_diagonal:
            d = np.empty(self.n)
            d[self._lr] = vals
            if np.any(d == 0) or not np.all(np.isfinite(d)):
                raise ModelError("energy matrix L is singular or not finite at t = "
                                 f"{t:g}", hint="check the parameter values (masses, "
                                                "inertias, compliances > 0)")
            inv = 1.0 / d
            solve: Any = ("diag", inv)
        elif self.sparse:
            import scipy.sparse as sps
            import scipy.sparse.linalg as spl
            M = sps.csc_matrix((vals, (self._lr, self._lc)), shape=(self.n, self.n))
            solve = ("splu", spl.splu(M))
        else:
            import scipy.linalg as sla
            M = np.zeros((self.n, self.n))
            np.add.at(M, (self._lr, self._lc), vals)
            solve = ("lu", sla.lu_factor(M))
        if self.L_const:
            self._L_cache = (p, np.array(p, copy=True), solve)
        return solve

    @staticmethod
    def solve(factor, b):
        """``M⁻¹ b`` for a factorisation ``factor`` of :meth:`factor_L` (or of a Newton
        matrix in the same form); ``b`` a vector, a dense or a sparse matrix."""
        kind, obj = factor
        if kind == "diag":
            if b.ndim == 1:
                return obj * b
            if hasattr(b, "multiply"):
                import scipy.sparse as sps
                return sps.diags(obj) @ b
            return obj[:, None] * b
        if kind == "splu":
            if hasattr(b, "toarray"):
                import scipy.sparse as sps
                return sps.csc_matrix(obj.solve(b.toarray()))
            return obj.solve(b)
        import scipy.linalg as sla
        return sla.lu_solve(obj, b)

    def rhs(self, t: float, x, u, p, w=()) -> np.ndarray:
        """``ẋ = L(t)⁻¹ (A x + B u + n)``."""
        r = self._rhs_py(t, x, u, p, w)
        return self.solve(self.factor_L(t, p, w), r)

    def jacobian_residual(self, t: float, x, u, p, w=()):
        """``∂r/∂x`` (dense, or CSC for large models)."""
        vals = self._jac_py(t, x, u, p, w)
        if self.sparse:
            import scipy.sparse as sps
            return sps.csc_matrix((vals, (self._jr, self._jc)), shape=(self.n, self.n))
        J = np.zeros((self.n, self.n))
        np.add.at(J, (self._jr, self._jc), vals)
        return J

    def jacobian(self, t: float, x, u, p, w=()):
        """Exact ``∂ẋ/∂x = L⁻¹ ∂r/∂x`` (``L`` does not depend on ``x``)."""
        return self.solve(self.factor_L(t, p, w), self.jacobian_residual(t, x, u, p, w))

    def events(self, t: float, x, u, p, w=()) -> np.ndarray:
        """Values of the control blocks' zero-crossing functions."""
        return self._events_py(t, x, u, p, w)

    # vectorised post-processing: x is (n, N), u (m, N), w (nw, N), t (N,). A Piecewise is
    # evaluated branch by branch over all samples (numpy.select); the branches not selected
    # may divide by zero there, which is no error of the selected values
    def outputs(self, t, x, u, p, w=()) -> np.ndarray:
        """``y = C x + D u + n_y`` (vectorised over columns of ``x``)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._py["outputs_v"](t, x, u, p, w)

    def powers(self, t, x, u, p, w=()) -> np.ndarray:
        """Power of every source, dissipative element and time-varying coefficient (W)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._py["powers_v"](t, x, u, p, w)

    def eval_many(self, which: int, t, x, u, p, w) -> np.ndarray | None:
        """Outputs (0), powers (1) or energies (2) at the samples ``t`` (N,) in the compiled
        library (``x`` (n, N), ``u`` (m, N), ``w`` (nw, N)); ``None`` without it."""
        if self.kernel is None:
            return None
        lib = self.kernel.lib
        k = (len(self.output_names), len(self.power_names), len(self.energy_names))[which]
        N = len(t)
        dp = ctypes.POINTER(ctypes.c_double)

        def arr(a):
            a = np.ascontiguousarray(a, dtype=float)
            return a if a.size else np.zeros(1)

        T, X, U, W, pv = arr(t), arr(x), arr(u), arr(w), arr(p)
        out = np.empty((k, N))
        if k and N:
            lib.pog_eval_many(which, N, T.ctypes.data_as(dp), X.ctypes.data_as(dp),
                              U.ctypes.data_as(dp), W.ctypes.data_as(dp),
                              pv.ctypes.data_as(dp), out.ctypes.data_as(dp))
        return out

    def power_point(self, t, x, u, p, w=()) -> np.ndarray:
        return self._py["powers"](t, x, u, p, w)

    def energies(self, t, x, u, p, w=()) -> np.ndarray:
        """Stored energy of every store (J)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._py["energies_v"](t, x, u, p, w)

    def __repr__(self) -> str:
        return (f"CompiledModel({self.meta['name']!r}, {self.n} states, backend="
                f"{self.backend!r})")
