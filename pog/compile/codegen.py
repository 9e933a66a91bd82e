"""Code generation: the numeric functions of a :class:`~pog.compile.SystemSpec` as Python
and C source, from sympy, with common subexpressions eliminated once per group
(:func:`sympy.cse`) and shared by both printers.

Generated, for ``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)``: the residual ``r``
and the nonzeros of its exact Jacobian ``∂r/∂x`` (differentiated row by row, only by the
states in the row), the nonzeros of ``L``, the outputs ``y``, the powers ``P`` (W), the
stored energies (J), the control blocks' event functions ``g``, and for the C kernels
``∂r/∂t`` and ``∂L/∂t`` when time enters explicitly. Symbols are renamed to array reads
(``x[i]``, ``u[i]``, ``p[i]``, ``w[i]``, ``t``). :func:`generate` returns the sources with
the metadata (names, sparsity patterns, structure flags) that a
:class:`~pog.compile.CompiledModel` is built from; the C source gets the kernels pasted in
by :func:`pog.compile.sources.c_model_source`.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Mapping, Sequence

import sympy as sp

from ..errors import ModelError
from ..expr import TIME
from .derivative import Gradients, holds
from .held import held
from .sources import c_model_source

if TYPE_CHECKING:
    from .spec import SystemSpec

__all__ = ["CODEGEN_VERSION", "Generated", "generate", "jacobian_entries", "time_derivatives"]

#: Bumped whenever the generated code or the cache entry's layout changes, so that old cache
#: entries are not reused.
CODEGEN_VERSION = "14"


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


def _leaves(exprs: Sequence[sp.Basic]) -> tuple[set, set]:
    """The symbols and the applied undefined functions of ``exprs`` (one walk of every
    node, shared subexpressions once: ``free_symbols`` and ``atoms`` walk a shared
    subtree at each of its uses)."""
    seen: set[int] = set()
    syms: set = set()
    funcs: set = set()
    stack = list(exprs)
    while stack:
        e = stack.pop()
        if id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, sp.Symbol):
            syms.add(e)
        elif isinstance(e, sp.core.function.AppliedUndef):
            funcs.add(e)
        stack.extend(e.args)
    return syms, funcs


def _check_symbols(spec: SystemSpec, exprs: Sequence[sp.Expr], mapping) -> None:
    allowed = set(mapping)
    syms, funcs = _leaves(exprs)
    bad = [s for s in syms if s not in allowed]
    bad += [f for f in funcs if not getattr(f, "_pog_numeric", False)]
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

            def _print_HeldAbs(self, e):
                return self._print(sp.Abs(e.args[0], evaluate=False))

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
            def _print_NumberSymbol(self, e):
                # pi, E, EulerGamma, ... as literals: the M_PI macros are not C99 (-std=c99
                # hides them), and sympy's own fallback prints a declaration into the
                # expression
                return f"{float(e):.17g}"

            def _print_sign(self, e):
                return f"pog_sign({self._print(e.args[0])})"

            def _print_Heaviside(self, e):
                return f"pog_heaviside({self._print(e.args[0])})"

            def _print_Function(self, e):
                if getattr(e, "_pog_numeric", False):
                    return e._pog_c(self)
                return super()._print_Function(e)

            def _print_HeldAbs(self, e):
                return self._print(sp.Abs(e.args[0], evaluate=False))

            def _print_Pow(self, e):
                b, x = e.args
                if x.is_Integer and 1 < abs(int(x)) <= 4:
                    # the product is parenthesised as a whole: the Mul printer sees a
                    # Pow (tighter than * and /) and adds none, and a/(b)*(b) is a, not a/b²
                    s = "*".join([f"({self._print(b)})"] * abs(int(x)))
                    return f"({s})" if x > 0 else f"(1.0/({s}))"
                return super()._print_Pow(e)

        # no math macros (M_SQRT2, M_LN2, ...): plain C99 calls and literals; the held
        # Min/Max of pog.compile.held print as C99's fmin/fmax, as Min/Max do
        self.printer = P({"math_macros": {},
                          "user_functions": {"HeldMin": "fmin", "HeldMax": "fmax"}})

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


_C_BANNER = "/* generated by pog.compile (codegen {version}); do not edit */"

_C_SIZES = """\
#define POG_N {n}
#define POG_M {m}
#define POG_NNZ {nnz}
#define POG_NL {nL}
#define POG_NY {ny}
#define POG_NPW {npw}
#define POG_NEN {nen}
#define POG_NEV {nev}
#define POG_NW {nw}
int pog_n = {n}; int pog_m = {m}; int pog_nnz = {nnz}; int pog_nL = {nL};
int pog_ny = {ny}; int pog_npw = {npw}; int pog_nev = {nev};
"""


@dataclasses.dataclass
class Generated:
    """The generated code of one model: its structure ``key``, the metadata ``meta`` (a
    JSON-ready dict), the Python source and the C source (``None`` without C)."""

    key: str
    meta: dict
    py_source: str
    c_source: str | None


def jacobian_entries(rhs: Sequence[sp.Expr], states: Sequence[sp.Symbol]
                     ) -> tuple[list[int], list[int], list[sp.Expr]]:
    """Sparse ``∂r_i/∂x_j``: (rows, cols, expressions), differentiating each row only by
    the states that appear in it (linear cost in the size of the model)."""
    index = {s: j for j, s in enumerate(states)}
    rows, cols, vals = [], [], []
    exprs = [sp.sympify(e) for e in rhs]
    # differentiate with real symbols so that |v|' = sgn v, sgn' = 2δ (then 0: the
    # derivative almost everywhere, what a Newton iteration can use); one renaming for all
    # rows, whose shared subexpressions it rebuilds once (Min/Max/Abs held: see held())
    syms, _ = _leaves(exprs)
    fwd = {s: sp.Symbol(s.name, real=True) for s in syms if not s.is_real}
    back = {v: k for k, v in fwd.items()}
    fmemo: dict = {}
    bmemo: dict = {}
    # sympy's rules, each shared subexpression differentiated once for all rows and states
    grads = Gradients(fwd.get(s, s) for s in states)
    odd = (sp.re, sp.im, sp.DiracDelta, sp.Derivative)
    seen: dict = {}
    for i, (e, er) in enumerate(zip(exprs, held(exprs, fwd, fmemo))):
        grad = grads.gradient(er)
        for s in sorted((s for s in states if fwd.get(s, s) in grad), key=lambda s: index[s]):
            d = grad[fwd.get(s, s)]
            if holds(d, odd, seen):
                d = _almost_everywhere(d, er, fwd.get(s, s))
            d = held([d], back, bmemo)[0]
            if d != 0:
                rows.append(i)
                cols.append(index[s])
                vals.append(d)
    return rows, cols, vals


def _almost_everywhere(d: sp.Expr, er: sp.Expr, x: sp.Symbol) -> sp.Expr:
    """``d = ∂er/∂x`` without what sympy writes for a real quantity it cannot prove real
    (``re``, ``im``) and with the derivatives of steps and signs (``δ``) zero: the
    derivative almost everywhere, what a Newton iteration can use."""
    if d.has(sp.re, sp.im):
        # every quantity is real, but sympy cannot prove that of a quotient by a parameter
        # (it might be zero), and writes |f/p|' with re() and im(): take |f| = f sgn f,
        # whose derivative is sgn(f) f' almost everywhere
        d = sp.diff(er.replace(sp.Abs, lambda a: a * sp.sign(a)), x)
    if d.has(sp.DiracDelta):
        d = d.replace(sp.DiracDelta, lambda *a: sp.Integer(0))
    if d.has(sp.Derivative):
        d = d.replace(lambda a: isinstance(a, sp.Derivative) and a.expr.func in
                      (sp.sign, sp.Heaviside), lambda a: sp.Integer(0))
    return d


def time_derivatives(exprs: Sequence[sp.Expr], tsym: sp.Symbol) -> list[sp.Expr] | None:
    """``∂e/∂t`` of each expression (explicit time only; the same almost-everywhere rules as
    :func:`jacobian_entries`: a Piecewise of a time table differentiates branch by branch,
    its breakpoints are solver restarts). ``None`` when some derivative cannot be written
    as code (the kernel then differences in t)."""
    exprs = [sp.sympify(e) for e in exprs]
    # one pass for all: the expressions share subexpressions, differentiated once
    try:
        rows, _, entries = jacobian_entries(exprs, [tsym])
    except Exception:  # noqa: BLE001 - an expression sympy cannot differentiate
        return None
    out: list[sp.Expr] = [sp.Integer(0)] * len(exprs)
    for i, d in zip(rows, entries):
        if d.has(sp.Derivative, sp.Subs):
            return None
        out[i] = d
    return out


@dataclasses.dataclass
class _Groups:
    """The expression groups of one model in code symbols (each group one cse)."""

    rhs: list
    jac: list
    L: list
    outputs: list
    powers: list
    energies: list
    events: list
    dt: list  # ∂r/∂t then ∂L/∂t; empty when time is not explicit or not differentiable


def _python_source(g: _Groups, access: Mapping[str, str], n: int) -> str:
    scalar = _PyPrinter(vector=False)
    vector = _PyPrinter(vector=True)
    src = [_PY_HEADER.format(version=CODEGEN_VERSION)]
    args = "t, x, u, p, w"
    src.append(_py_function("rhs", args, g.rhs, access, scalar, vector=False,
                            out_shape=f"{n}"))
    src.append(_py_function("jac", args, g.jac, access, scalar, vector=False,
                            out_shape=f"{len(g.jac)}"))
    src.append(_py_function("Lvals", args, g.L, access, scalar, vector=False,
                            out_shape=f"{len(g.L)}"))
    # vectorised: x is (n, N), t is (N,); constant rows broadcast
    vshape = "(%d,) + numpy.shape(t)"
    src.append(_py_function("outputs_v", args, g.outputs, access, vector, vector=True,
                            out_shape=vshape % len(g.outputs)))
    src.append(_py_function("powers_v", args, g.powers, access, vector, vector=True,
                            out_shape=vshape % len(g.powers)))
    src.append(_py_function("energies_v", args, g.energies, access, vector, vector=True,
                            out_shape=vshape % len(g.energies)))
    src.append(_py_function("Lvals_v", args, g.L, access, vector, vector=True,
                            out_shape=vshape % len(g.L)))
    src.append(_py_function("events", args, g.events, access, scalar, vector=False,
                            out_shape=f"{len(g.events)}"))
    src.append(_py_function("powers", args, g.powers, access, scalar, vector=False,
                            out_shape=f"{len(g.powers)}"))
    return "\n".join(src)


# gcc spends twice the build time on the generated straight-line functions at -O2 as at
# -O1 (0.8 against 0.4 s CPU for the wheel loader's), and their run time is a small part of
# a run's (pog_jac 0.44 against 0.51 us a call; the paper run's simulation and results the
# same): the kernels after them keep the command line's level. Other compilers ignore it.
_C_QUICK = """\
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC optimize ("O1")
#endif"""
_C_QUICK_END = """\
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif"""


def _c_source(g: _Groups, access: Mapping[str, str], n: int, m: int, nw: int) -> str:
    cp = _CPrinter()
    functions = [_c_function(name, exprs, access, cp) for name, exprs in (
        ("pog_rhs", g.rhs), ("pog_jac", g.jac), ("pog_L", g.L), ("pog_out", g.outputs),
        ("pog_pow", g.powers), ("pog_events", g.events), ("pog_dt", g.dt),
        ("pog_en", g.energies))]
    functions = [_C_QUICK, *functions, _C_QUICK_END]
    sizes = _C_SIZES.format(n=n, m=m, nnz=len(g.jac), nL=len(g.L), ny=len(g.outputs),
                            npw=len(g.powers), nen=len(g.energies), nev=len(g.events),
                            nw=nw)
    return c_model_source(_C_BANNER.format(version=CODEGEN_VERSION), sizes, functions)


def _structure(spec: SystemSpec, g: _Groups, mapping, Lr, Lc) -> dict:
    """What the solvers may assume: which of L and ∂r/∂x are constant, what L reads,
    whether time enters r or L explicitly."""
    tsym = sp.Symbol("t")
    runtime = {mapping[s] for s in spec.runtime_symbols}
    L_const = not any(e.free_symbols & ({tsym} | runtime) for e in g.L)
    # what L depends on besides constants: the solvers hold L fixed between events when it
    # reads only discrete run-time values (a vehicle mass switched at scheduled times)
    L_syms = set().union(*(e.free_symbols for e in g.L)) if g.L else set()
    varying = {tsym} | runtime | {mapping[s] for s in spec.states} | \
        {mapping[s] for s in spec.inputs}
    return dict(
        L_const=L_const,
        L_diagonal=all(i == j for i, j in zip(Lr, Lc)) and len(Lr) == spec.n,
        jac_const=not any(e.free_symbols & varying for e in g.jac),
        # explicit time in r or L (a time table, t in a block): the Rosenbrock method then
        # needs ∂F/∂t (the powers P are integrated after each step, not by the stages)
        t_explicit=any(tsym in e.free_symbols for e in (*g.rhs, *g.L)),
        L_t=tsym in L_syms,
        L_runtime=[i for i, s in enumerate(spec.runtime_symbols) if mapping[s] in L_syms])


def _quadratic_dissipation(spec: SystemSpec) -> list[bool]:
    """For each power: whether it is a dissipation that is a quadratic form ``zᵀ R z`` of the
    states and inputs ``z`` (a linear static element). Such a power must be ≥ 0 for every
    ``z``, which the run-time check of new parameter values probes."""
    z = {*spec.states, *spec.inputs}
    out = []
    for kind, e in spec.powers.values():
        quadratic = False
        # the generators are the few states and inputs the element's power reads (a linear
        # element's power is small): never every state of a large model
        gens = sorted(e.free_symbols & z, key=str)
        if kind == "dissipation" and gens and sp.count_ops(e) <= 400:
            try:
                poly = sp.Poly(sp.expand(e), *gens)
                quadratic = poly.is_homogeneous and poly.total_degree() == 2
            except (sp.PolynomialError, sp.GeneratorsNeeded, ValueError):
                quadratic = False
        out.append(bool(quadratic))
    return out


def generate(spec: SystemSpec, key: str, want_c: bool) -> Generated:
    """The generated Python source (always), the C source (when ``want_c``) and the
    metadata of ``spec``, whose structure key is ``key``."""
    mapping, access = _symbol_map(spec)
    n = spec.n

    memo: dict = {}

    def code(exprs):
        # renamed, and Min/Max/Abs held (pog.compile.held): differentiating and cse rebuild
        # them, and sympy would compare a Min's arguments pairwise at each rebuild
        return held(exprs, mapping, memo)

    rhs = held(spec.rhs)
    jr, jc, jv = jacobian_entries(rhs, spec.states)
    Ldok = sorted(sp.SparseMatrix(spec.L).todok().items())
    Lr = [i for (i, _), _ in Ldok]
    Lc = [j for (_, j), _ in Ldok]
    g = _Groups(rhs=code(rhs), jac=code(jv), L=code(v for _, v in Ldok),
                outputs=code(spec.outputs), powers=code(e for _, e in spec.powers.values()),
                energies=code(spec.energies.values()), events=code(spec.events.values()),
                dt=[])
    mapped = {s: 1 for s in mapping.values()}
    for group in (g.rhs, g.jac, g.L, g.outputs, g.powers, g.energies, g.events):
        _check_symbols(spec, group, mapped)
    flags = _structure(spec, g, mapping, Lr, Lc)
    # ∂r/∂t and ∂L/∂t for the Rosenbrock stages: exact and two right-hand sides per step
    # cheaper than differences in t (each of which, with L(t), also factorises L)
    dt_exprs = time_derivatives([*g.rhs, *g.L], sp.Symbol("t")) \
        if flags["t_explicit"] else None
    g.dt = dt_exprs or []
    py_source = _python_source(g, access, n)
    c_source = _c_source(g, access, n, len(spec.inputs), len(spec.runtime_symbols)) \
        if want_c else None
    meta = dict(
        key=key, name=spec.name, n=n, state_names=spec.state_names,
        input_names=spec.input_names, output_names=spec.output_names,
        parameter_names=list(spec.parameter_symbols), parameter_defaults=[
            spec.parameters.get(k) for k in spec.parameter_symbols],
        runtime_names=spec.runtime_names, runtime_defaults=list(spec.runtime_defaults),
        time_varying={k: list(v) for k, v in spec.time_varying.items()},
        power_names=list(spec.powers), power_kinds=[k for k, _ in spec.powers.values()],
        energy_names=list(spec.energies), event_names=list(spec.events),
        jac_rows=jr, jac_cols=jc, L_rows=Lr, L_cols=Lc,
        block_states={k: list(v) for k, v in spec.block_states.items()},
        discrete=spec.discrete_json(), dt_symbolic=dt_exprs is not None,
        quadratic_dissipation=_quadratic_dissipation(spec), **flags)
    _CSE_MEMO.clear()
    return Generated(key, meta, py_source, c_source)
