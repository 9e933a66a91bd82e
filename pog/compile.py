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
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import ModelError, ParameterError
from .expr import TIME

__all__ = ["compile_model", "CompiledModel", "SystemSpec", "spec_from_model", "cache_dir",
           "CODEGEN_VERSION"]

#: Bumped whenever the generated code changes, so that old cache entries are not reused.
CODEGEN_VERSION = "3"

_SPARSE_FROM = 120  # from this many states on, Jacobians and L solves are sparse


# ----------------------------------------------------------------------------------------
# The system to compile
# ----------------------------------------------------------------------------------------

@dataclasses.dataclass
class SystemSpec:
    """What :func:`compile_model` compiles: ``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)``.

    ``states``/``inputs`` are sympy symbols with display names ``state_names``/``input_names``;
    ``parameters`` are the constant parameters (name → value or ``None``), ``runtime`` the
    names of the run-time quantities ``w`` with their symbols, ``powers`` maps a channel name
    to ``(kind, expression)`` with kind ``'supply'``, ``'dissipation'`` or ``'exchanged'``
    (W), ``energies`` maps each store to its stored energy (J). ``events`` are zero-crossing
    functions ``g(t, x, u, p, w)`` of control blocks, by name. A model and a closed loop of a
    model and control blocks (:mod:`pog.blocks`) both reduce to this.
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
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.states)

    def structure_key(self) -> str:
        """A hash of everything the generated code depends on (not of parameter values)."""
        h = hashlib.sha256()
        h.update(CODEGEN_VERSION.encode())
        for part in (self.states, self.inputs, self.state_names, self.input_names,
                     self.output_names, list(self.parameter_symbols.items()),
                     self.runtime_symbols, list(self.powers), list(self.energies),
                     list(self.events)):
            h.update(sp.srepr(part).encode() if not isinstance(part, list) or not part
                     or isinstance(part[0], sp.Basic) else repr(part).encode())
            h.update(b"|")
        # discrete schedules and initial modes are baked into the metadata: part of the key
        h.update(json.dumps([self.runtime_defaults, self.extra], sort_keys=True,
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


def spec_from_model(model) -> SystemSpec:
    """The :class:`SystemSpec` of a :class:`pog.Model`: ``r = A x + B u + n``.

    Time-varying parameters ``f(t)`` (and ``df/dt``, which appears in ``A`` for the
    ``momentum`` and ``energy`` readings of ``L(t)`` and in the exchanged power) become
    run-time entries of ``w``.
    """
    states = list(model.states)
    inputs = list(model.inputs)
    n, m = len(states), len(inputs)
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
        block_states={b.name: (b.start, b.stop) for b in model.blocks})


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


def _py_function(name: str, args: str, exprs: Sequence[sp.Expr], access: Mapping[str, str],
                 printer: _PyPrinter, *, vector: bool, out_shape: str) -> str:
    """A Python function computing ``exprs`` into a new array ``out`` (cse'd)."""
    lines = [f"def {name}({args}):"]
    if not exprs:
        lines.append(f"    return numpy.zeros({out_shape})")
        return "\n".join(lines) + "\n"
    repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"), order="none")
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
                    s = "*".join([f"({self._print(b)})"] * abs(int(x)))
                    return s if x > 0 else f"(1.0/({s}))"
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
        repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"), order="none")
        used: set[str] = set()
        for e in [v for _, v in repl] + list(reduced):
            used |= {s.name for s in e.free_symbols}
        for ident in sorted(used):
            if ident in access:
                lines.append(f"    const double {ident} = {access[ident]};")
        for s, v in repl:
            lines.append(f"    const double {s.name} = {printer.doprint(v)};")
        for i, e in enumerate(reduced):
            lines.append(f"    out[{i}] = {printer.doprint(e)};")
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
    L_const = not any(e.free_symbols & ({sp.Symbol("t")} | {mapping[s]
                                                            for s in spec.runtime_symbols})
                      for e in Lv)
    diagonal = all(i == j for i, j in zip(Lr, Lc)) and len(Lr) == n
    jac_const = not any(e.free_symbols & ({sp.Symbol("t")} | {mapping[s] for s in spec.states}
                                          | {mapping[s] for s in spec.inputs}
                                          | {mapping[s] for s in spec.runtime_symbols})
                        for e in jv)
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
                            ("pog_out", outs), ("pog_pow", pw), ("pog_events", ev)):
            parts.append(_c_function(name, exprs, access, cp))
        parts.append(_C_SIZES.format(n=n, m=len(spec.inputs), nnz=len(jv), nL=len(Lv),
                                     ny=len(outs), npw=len(pw), nev=len(ev)))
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
        extra=spec.extra,
    )
    return _Generated(key, meta, py_source, c_source)


# ----------------------------------------------------------------------------------------
# C sources
# ----------------------------------------------------------------------------------------

_C_HEADER = r"""/* generated by pog.compile; do not edit */
#include <math.h>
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
"""

# Compiled integration kernels (dense linear algebra; used for models up to a few hundred
# states). The fixed-step trapezoidal rule
#     L (x1 − x0) = h/2 (r(t0, x0) + r(t1, x1))
# is solved by Newton's method with the exact Jacobian; the adaptive Rosenbrock method is
# ROS3PW-free Rodas3 (Sandu et al. 1997): L-stable, stiffly accurate, order 3, embedded 2.
_C_KERNELS = r"""
static const int *g_jr, *g_jc, *g_lr, *g_lc;

static void build_L(double t, const double *p, const double *w, double *Ld) {
    double lv[POG_NL > 0 ? POG_NL : 1];
    pog_L(t, 0, 0, p, w, lv);
    memset(Ld, 0, sizeof(double) * POG_N * POG_N);
    for (int k = 0; k < POG_NL; k++) Ld[g_lr[k] * POG_N + g_lc[k]] = lv[k];
}

static void build_J(double t, const double *x, const double *u, const double *p,
                    const double *w, double *Jd) {
    double jv[POG_NNZ > 0 ? POG_NNZ : 1];
    pog_jac(t, x, u, p, w, jv);
    memset(Jd, 0, sizeof(double) * POG_N * POG_N);
    for (int k = 0; k < POG_NNZ; k++) Jd[g_jr[k] * POG_N + g_jc[k]] += jv[k];
}

/* LU with partial pivoting in place (row-major); returns 0, or 1 if singular */
static int lu_factor(double *a, int *piv, int n) {
    for (int k = 0; k < n; k++) {
        int pr = k; double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; i++) { double v = fabs(a[i * n + k]); if (v > best) { best = v; pr = i; } }
        piv[k] = pr;
        if (best == 0.0 || !isfinite(best)) return 1;
        if (pr != k) for (int j = 0; j < n; j++) { double tmp = a[k * n + j]; a[k * n + j] = a[pr * n + j]; a[pr * n + j] = tmp; }
        double d = 1.0 / a[k * n + k];
        for (int i = k + 1; i < n; i++) {
            double f = a[i * n + k] * d;
            if (f == 0.0) continue;
            a[i * n + k] = f;
            for (int j = k + 1; j < n; j++) a[i * n + j] -= f * a[k * n + j];
        }
    }
    return 0;
}

static void lu_solve(const double *a, const int *piv, double *b, int n) {
    for (int k = 0; k < n; k++) { if (piv[k] != k) { double tmp = b[k]; b[k] = b[piv[k]]; b[piv[k]] = tmp; } }
    for (int i = 0; i < n; i++) { double s = b[i]; for (int j = 0; j < i; j++) s -= a[i * n + j] * b[j]; b[i] = s; }
    for (int i = n - 1; i >= 0; i--) { double s = b[i]; for (int j = i + 1; j < n; j++) s -= a[i * n + j] * b[j]; b[i] = s / a[i * n + i]; }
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
   Returns the number of steps done (fewer than nsteps if flags&4 and an event function
   changed sign: the state after that step is the last one in X), or -(k+1) if step k failed
   (info[0]: 1 singular matrix, 2 non-finite state, 3 no convergence). */
int pog_trap(double t0, double h, int nsteps, const double *x0, const double *U, int m,
             const double *W, int nw, const double *p, double *X, double *Q,
             const int *jr, const int *jc, const int *lr, const int *lc,
             int max_newton, double tol, int flags, int *info) {
    g_jr = jr; g_jc = jc; g_lr = lr; g_lc = lc;
    static double Ld[POG_N * POG_N], M[POG_N * POG_N], Jd[POG_N * POG_N];
    static int piv[POG_N];
    double r0[POG_N], r1[POG_N], res[POG_N], dx[POG_N], x1[POG_N];
    double g0[POG_NEV > 0 ? POG_NEV : 1], g1[POG_NEV > 0 ? POG_NEV : 1];
    const int n = POG_N;
    const int reuse = flags & 1, affine = flags & 2, with_events = (flags & 4) && POG_NEV > 0;
    (void)Q;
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
            build_L(tb, p, wb, Ld);
            build_J(tb, xa, ub, p, wb, Jd);
            for (int k = 0; k < n * n; k++) M[k] = Ld[k] - 0.5 * h * Jd[k];
            if (lu_factor(M, piv, n)) { info[0] = 1; return -(s + 1); }
            have = 1;
        }
        memcpy(x1, xa, sizeof(double) * n);
        int converged = 0;
        for (int it = 0; it < max_newton; it++) {
            pog_rhs(tb, x1, ub, p, wb, r1);
            for (int i = 0; i < n; i++) {
                double s1 = 0;
                for (int j = 0; j < n; j++) s1 += Ld[i * n + j] * (x1[j] - xa[j]);
                dx[i] = 0.5 * h * (r0[i] + r1[i]) - s1;
            }
            lu_solve(M, piv, dx, n);
            double nrm = 0, scale = 0;
            for (int i = 0; i < n; i++) {
                x1[i] += dx[i];
                double a = fabs(dx[i]), b = fabs(x1[i]);
                if (a > nrm) nrm = a;
                if (b > scale) scale = b;
            }
            if (!isfinite(nrm) || !isfinite(scale)) { info[0] = 2; return -(s + 1); }
            if (affine || nrm <= tol * (1.0 + scale)) { converged = 1; break; }
        }
        (void)res;
        if (!converged) { info[0] = 3; return -(s + 1); }
        double *xb = X + (size_t)(s + 1) * n;
        memcpy(xb, x1, sizeof(double) * n);
        pog_rhs(tb, x1, ub, p, wb, r0);
        if (with_events) {
            pog_events(tb, x1, ub, p, wb, g1);
            if (events_changed(g0, g1)) return s + 1;
            memcpy(g0, g1, sizeof(g0));
        }
    }
    return nsteps;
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
    cmd = [cc, "-O2", "-shared", "-fPIC", "-std=c99", "-o", tmp, str(c_path), "-lm"]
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


_C_BENEFIT_MAX_N = 400  # dense compiled kernels: beyond this the sparse numpy route wins


def compile_model(model, *, backend: str = "auto",
                  cache_dir: str | os.PathLike | None = None) -> "CompiledModel":
    """Compile ``model`` (a :class:`pog.Model`, a :class:`SystemSpec` or a closed loop of
    :mod:`pog.blocks`) into a :class:`CompiledModel`.

    ``backend``: ``"numpy"`` (generated Python, always available), ``"c"`` (generated C
    through the system compiler, plus compiled integration kernels) or ``"auto"`` (C when a
    compiler is found and the model has at most a few hundred states, else numpy). Code is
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


_LOAD_LOCK = threading.Lock()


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
        self.extra = m.get("extra", {})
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
        self._lib = None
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
        for name in ("pog_rhs", "pog_jac", "pog_L", "pog_out", "pog_pow", "pog_events"):
            f = getattr(lib, name)
            f.restype = None
            f.argtypes = [ctypes.c_double, dp, dp, dp, dp, dp]
        lib.pog_trap.restype = ctypes.c_int
        lib.pog_trap.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.c_int, dp, dp,
                                 ctypes.c_int, dp, ctypes.c_int, dp, dp, dp, ip, ip, ip, ip,
                                 ctypes.c_int, ctypes.c_double, ctypes.c_int, ip]
        if hasattr(lib, "pog_rodas"):
            lib.pog_rodas.restype = ctypes.c_int
        self._lib = lib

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

    def _solver_L(self, t, p, w):
        """A function ``b → L⁻¹ b`` for the current ``L``, factorised once when constant."""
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
    def _apply(solve, b):
        kind, obj = solve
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
        return self._apply(self._solver_L(t, p, w), r)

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
        return self._apply(self._solver_L(t, p, w), self.jacobian_residual(t, x, u, p, w))

    def events(self, t: float, x, u, p, w=()) -> np.ndarray:
        """Values of the control blocks' zero-crossing functions."""
        return self._events_py(t, x, u, p, w)

    # vectorised post-processing: x is (n, N), u (m, N), w (nw, N), t (N,)
    def outputs(self, t, x, u, p, w=()) -> np.ndarray:
        """``y = C x + D u + n_y`` (vectorised over columns of ``x``)."""
        return self._py["outputs_v"](t, x, u, p, w)

    def powers(self, t, x, u, p, w=()) -> np.ndarray:
        """Power of every source, dissipative element and time-varying coefficient (W)."""
        return self._py["powers_v"](t, x, u, p, w)

    def power_point(self, t, x, u, p, w=()) -> np.ndarray:
        return self._py["powers"](t, x, u, p, w)

    def energies(self, t, x, u, p, w=()) -> np.ndarray:
        """Stored energy of every store (J)."""
        return self._py["energies_v"](t, x, u, p, w)

    def __repr__(self) -> str:
        return (f"CompiledModel({self.meta['name']!r}, {self.n} states, backend="
                f"{self.backend!r})")
