"""LaTeX of a POG model in block-matrix form, for a paper.

The model ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` is written as in eqs. (2) and (4)
of the reference paper: the compact equation, then the vectors ``x``, ``u``, ``y`` and the
matrices ``L``, ``A``, ``B``, ``C``, ``D`` entry by entry, partitioned by the energy stores
(a rule between stores with more than one state, as ``x = [w; F]`` in eq. (2)), the
nonlinear vector when it is not zero, and a table of symbols (meaning, value in SI).

Only base-LaTeX constructs are used (``equation``, ``array``, ``\\left[ \\right]``,
``\\mathbf``, ``\\dot``, ``tabular``), so the snippet compiles as it is inside
``\\begin{document} … \\end{document}`` of a standard ``article`` without amsmath;
``\\operatorname`` (for ``sgn``) is provided when amsmath does not define it.

Entries are printed as they are: nothing is simplified, and models of more than
:data:`DENSE_LIMIT` states list the non-zero entries ``A_{i,j} = …`` instead of the full
matrices, so the output stays linear in the number of non-zero entries.
"""

from __future__ import annotations

import math
import re
import string
import unicodedata
from typing import Mapping, Sequence

import sympy as sp
from sympy.core.function import AppliedUndef
from sympy.printing.latex import LatexPrinter

from ..errors import UnitError
from ..symbolic import Model
from ..units import same_dimension, unit_factor

__all__ = ["to_latex", "latex_name", "DENSE_LIMIT"]

#: Above this many states (or inputs, or outputs) matrices are listed by their non-zero
#: entries instead of being written out in full.
DENSE_LIMIT = 40

# -- templates ---------------------------------------------------------------------------

_DOCUMENT = string.Template(r"""\documentclass{article}
\begin{document}
$body
\end{document}
""")

_SNIPPET = string.Template(r"""% POG model "$name" ($size), written by pog
\providecommand{\operatorname}[1]{\mathop{\mathrm{#1}}\nolimits}
$body""")

_EQUATION = string.Template(r"""\begin{equation}
$body
\end{equation}""")

_MATRIX = string.Template(r"""\left[\begin{array}{$columns}
$rows
\end{array}\right]""")

_TABLE = string.Template(r"""\begin{center}
\begin{tabular}{lll}
\hline
Symbol & Meaning & Value \\
\hline
$rows
\hline
\end{tabular}
\end{center}""")

_ENTRY_LIST = string.Template(r"""\medskip\noindent Non-zero entries of $$$symbol$$
($rows$$\times$$$cols; $count non-zero, indices as in the vectors above):
$entries.\par""")

_VECTOR_LIST = string.Template(r"""\medskip\noindent $$$symbol$$ ($size entries): $entries.\par""")

# -- names -------------------------------------------------------------------------------

# Greek letters that base LaTeX defines (no amssymb): name -> command
_GREEK = {g: "\\" + g for g in (
    "alpha beta gamma delta epsilon varepsilon zeta eta theta vartheta iota kappa lambda mu "
    "nu xi pi varpi rho varrho sigma varsigma tau upsilon phi varphi chi psi omega "
    "Gamma Delta Theta Lambda Xi Pi Sigma Upsilon Phi Psi Omega").split()}
_GREEK.update({"Alpha": "A", "Beta": "B", "Epsilon": "E", "Zeta": "Z", "Eta": "H", "Iota": "I",
               "Kappa": "K", "Mu": "M", "Nu": "N", "Omicron": "O", "omicron": "o", "Rho": "P",
               "Tau": "T", "Chi": "X"})
# accents that base LaTeX defines in math mode, written as a suffix (xdot -> \dot{x})
_ACCENTS = ("ddot", "dot", "hat", "bar", "tilde", "vec", "check", "breve", "acute", "grave")
_TRAILING_DIGITS = re.compile(r"^([A-Za-z]+?)([0-9]+)$")


def _part(text: str) -> str:
    """One part of a name: a Greek letter, an accented letter, or the text itself."""
    if text in _GREEK:
        return _GREEK[text]
    for acc in _ACCENTS:
        if text.endswith(acc) and len(text) > len(acc):
            return f"\\{acc}{{{_part(text[:-len(acc)])}}}"
    return text


def latex_name(name: str) -> str:
    r"""The LaTeX of a (possibly scoped) display or symbol name.

    ``J_c`` → ``J_{c}``, ``omega_r`` → ``\omega_{r}``, ``V_s_ref`` → ``V_{s,ref}``,
    ``J1`` → ``J_{1}``, scoped ``em2.I_q`` (symbol ``em2__I_q``) → ``I_{q}^{(\mathrm{em2})}``.
    """
    *scopes, base = name.replace("__", ".").split(".")
    head, *subs = base.split("_")
    if not subs:
        m = _TRAILING_DIGITS.match(head)
        if m and m.group(1) in _GREEK or (m and len(m.group(1)) == 1):
            head, subs = m.group(1), [m.group(2)]
    tex = _part(head)
    subs = [s for s in subs if s]
    if subs:
        tex += "_{" + ",".join(_part(s) for s in subs) + "}"
    if scopes:
        tex += r"^{(\mathrm{" + ".".join(scopes).replace("_", r"\_") + "})}"
    return tex


class _Printer(LatexPrinter):
    """sympy's LaTeX printer with pog's names: ``sgn`` for sign, ``R_{q}(t)`` for a
    time-varying parameter, and no command outside base LaTeX for the functions pog parses."""

    def __init__(self, symbol_names: Mapping[sp.Symbol, str]):
        super().__init__({"symbol_names": dict(symbol_names)})

    def _print_sign(self, expr, exp=None):
        sup = "" if exp is None else f"^{{{exp}}}"
        return rf"\operatorname{{sgn}}{sup}\left({self._print(expr.args[0])}\right)"

    def _print_AppliedUndef(self, expr, exp=None):
        args = ", ".join(self._print(a) for a in expr.args)
        tex = rf"{latex_name(expr.func.__name__)}\left({args}\right)"
        return tex if exp is None else f"{{{tex}}}^{{{exp}}}"

    def _print_Function(self, expr, exp=None):
        if isinstance(expr, AppliedUndef):
            return self._print_AppliedUndef(expr, exp)
        return super()._print_Function(expr, exp)


def _symbol_names(model: Model) -> dict[sp.Symbol, str]:
    names: dict[sp.Symbol, str] = {}
    for M in (model.L, model.A, model.B, model.C, model.D, model.nonlinear,
              model.output_nonlinear):
        for s in M.free_symbols:
            if isinstance(s, sp.Symbol):
                names.setdefault(s, latex_name(s.name))
    for s in (*model.states, *model.inputs):
        names[s] = latex_name(s.name)
    for p in model.parameters.values():
        if isinstance(p.symbol, sp.Symbol):
            names[p.symbol] = latex_name(p.name)
    return names


def _output_name(name: str, model: Model) -> str:
    """``y_V_a``, the conjugate output of input ``V_a``, as ``y_{V_{a}}`` (and the scoped
    ``em2.y_V_q`` as ``y_{V_{q}^{(\\mathrm{em2})}}``); other outputs by :func:`latex_name`."""
    inputs = {model.symbols.get(u, u.name) for u in model.inputs}
    scope, _, local = name.rpartition(".")
    if local.startswith("y_"):
        conj = f"{scope}.{local[2:]}" if scope else local[2:]
        if conj in inputs:
            return "y_{" + latex_name(conj) + "}"
    return latex_name(name)


# -- matrices ------------------------------------------------------------------------------


def _cuts(model: Model) -> set[int]:
    """Indices of x before which a rule is drawn: around every store with several states."""
    cuts: set[int] = set()
    for b in model.slots:
        if b.stop - b.start > 1:
            cuts.update((b.start, b.stop))
    return {c for c in cuts if 0 < c < model.n_states}


def _columns(n: int, cuts: set[int]) -> str:
    return "".join(("|" if j in cuts else "") + "c" for j in range(n))


def _array(entries: Sequence[Sequence[str]], n_cols: int, row_cuts: set[int],
           col_cuts: set[int]) -> str:
    lines = []
    for i, row in enumerate(entries):
        end = r" \\ \hline" if (i + 1) in row_cuts else r" \\"
        lines.append(" & ".join(row) + (end if i + 1 < len(entries) else ""))
    return _MATRIX.substitute(columns=_columns(n_cols, col_cuts), rows="\n".join(lines))


def _dense(M: sp.MatrixBase, pr: _Printer, row_cuts: set[int], col_cuts: set[int]) -> str:
    grid = [["0"] * M.cols for _ in range(M.rows)]
    for (i, j), v in _nonzero(M):
        grid[i][j] = pr.doprint(v)
    return _array(grid, M.cols, row_cuts, col_cuts)


def _nonzero(M: sp.MatrixBase):
    items = M.todok().items() if hasattr(M, "todok") else \
        (((i, j), M[i, j]) for i in range(M.rows) for j in range(M.cols))
    return sorted(((k, v) for k, v in items if v != 0), key=lambda kv: kv[0])


def _vector(texts: Sequence[str], cuts: set[int]) -> str:
    return _array([[t] for t in texts], 1, cuts, set())


def _entry_list(symbol: str, letter: str, M: sp.MatrixBase, pr: _Printer) -> str:
    items = _nonzero(M)
    entries = ",\n".join(f"${letter}_{{{i + 1},{j + 1}}} = {pr.doprint(v)}$" for (i, j), v in items)
    return _ENTRY_LIST.substitute(symbol=symbol, rows=M.rows, cols=M.cols, count=len(items),
                                  entries=entries or "none")


def _vector_list(symbol: str, letter: str, texts: Sequence[str]) -> str:
    entries = ",\n".join(f"${letter}_{{{i + 1}}} = {t}$" for i, t in enumerate(texts))
    return _VECTOR_LIST.substitute(symbol=symbol, size=len(texts), entries=entries or "none")


def _is_zero(M: sp.MatrixBase) -> bool:
    return all(v == 0 for _, v in _nonzero(M))


# -- the symbol table ---------------------------------------------------------------------

_NON_SI = {"min": "s", "h": "s", "t": "kg", "L": "m^3", "l": "m^3", "bar": "Pa", "Wh": "J",
           "rev": "rad", "rpm": "rad/s", "deg": "rad", "g": "kg", "Ah": "C"}
_SEP = re.compile(r"\s*[*\u00b7]\s*|\s+")


def _si_token(name: str) -> str | None:
    """The coherent SI unit of one unit name: prefix dropped, non-SI unit replaced."""
    candidates = [name] + ([name[1:]] if len(name) > 1 else [])
    for candidate in candidates:
        if candidate in _NON_SI:
            return _NON_SI[candidate]
        try:
            if unit_factor(candidate) == 1.0:
                return candidate
        except UnitError:
            continue
    return None


def _si_unit(unit: str) -> str | None:
    """The SI unit of a unit as written (``"mH"`` → ``"H"``, ``"rpm"`` → ``"rad/s"``,
    ``"kg m^2"`` unchanged), or ``None`` when it cannot be told for sure. The result is
    checked: its factor to SI must be 1 and its dimension that of ``unit``."""
    text = re.sub(r"\s*(\*\*|\^)\s*", "^", unit.strip())
    if not text:
        return ""
    num: list[str] = []
    den: list[str] = []
    for index, group in enumerate(text.split("/")):
        for token in (_SEP.split(group.strip()) if group.strip() else []):
            name, _, exp = token.partition("^")
            si = _si_token(name)
            if si is None or (exp and ("/" in si or "^" in si)):
                return None
            top, _, bottom = si.partition("/")
            if exp:
                top = f"{top}^{exp}"
            into_num, into_den = (num, den) if index == 0 else (den, num)
            if top != "1":
                into_num.append(top)
            if bottom:
                into_den.append(bottom)
    result = " ".join(num) or "1"
    if den:
        result += "/" + " ".join(den)
    if result == "1":
        return ""
    try:
        # factor 1 and the same dimension: "Ah" is not "A" with the hour's SI unit
        return (result if math.isclose(unit_factor(result), 1.0)
                and same_dimension(result, unit) else None)
    except UnitError:
        return None


def _latex_unit(unit: str) -> str:
    tex = unit.strip()
    tex = re.sub(r"\s*(\*\*|\^)\s*(-?[0-9]+)", r"^{\2}", tex)
    tex = re.sub(r"\s*[*\u00b7]\s*|\s+", r"\\,", tex)
    tex = re.sub("Ohm|ohm|\u03a9|\u2126", r"\\Omega ", tex)
    tex = tex.replace("\u00b5", r"\mu ").replace("\u03bc", r"\mu ")
    tex = tex.replace("%", r"\%")  # a bare % would comment out the rest of the line
    return rf"\mathrm{{{tex.strip()}}}"


def _latex_number(v: float) -> str:
    if v == 0:
        return "0"
    text = f"{v:.6g}"
    if "e" in text:
        mant, exp = text.split("e")
        exp_i = int(exp)
        return (f"{mant}\\times10^{{{exp_i}}}" if mant not in ("1", "-1")
                else f"{'-' if mant == '-1' else ''}10^{{{exp_i}}}")
    return text


def _value(value: float | None, unit: str, time_varying: bool) -> str:
    if value is None:
        return "time-varying" if time_varying else "symbolic"
    si = _si_unit(unit)
    if si is None:  # unit we cannot restate in SI: give it as written
        written = value / unit_factor(unit)
        return f"${_latex_number(written)}\\,{_latex_unit(unit)}$"
    return f"${_latex_number(value)}" + (f"\\,{_latex_unit(si)}$" if si else "$")


_TEXT_ESCAPES = {"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "$": r"\$", "&": r"\&",
                 "#": r"\#", "^": r"\^{}", "_": r"\_", "%": r"\%", "~": r"\~{}",
                 "<": r"$<$", ">": r"$>$", "|": r"$|$"}


def _text(text: str) -> str:
    """Plain text for a table cell: special characters escaped, non-ASCII made ASCII."""
    out = []
    for ch in text:
        if ch in _TEXT_ESCAPES:
            out.append(_TEXT_ESCAPES[ch])
        elif ord(ch) < 128:
            out.append(ch if ch.isprintable() else " ")
        else:
            uname = unicodedata.name(ch, "")
            greek = uname.split()[-1].lower() if uname.startswith("GREEK") else ""
            if uname.startswith("GREEK CAPITAL"):
                greek = greek.capitalize()
            if greek in _GREEK:
                out.append(f"${_GREEK[greek]}$")
            elif ch in "\u00b5":
                out.append(r"$\mu$")
            elif ch in "\u2126":
                out.append(r"$\Omega$")
            else:
                plain = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
                out.append("".join(_TEXT_ESCAPES.get(c, c) for c in plain))
    return "".join(out)


def _table(model: Model, names: Mapping[sp.Symbol, str], pr: _Printer,
           values: Mapping[str, float]) -> str:
    # a parameter that is a store's coefficient (or a spring's stiffness) is named by it
    quantity_of: dict[sp.Basic, str] = {}
    for b in model.slots:
        for e in b.coefficient:
            if isinstance(e, (sp.Symbol, AppliedUndef)):
                quantity_of.setdefault(e, f"{b.quantity} of {b.name}")
        for e in (b.stiffness if b.stiffness is not None else ()):
            if isinstance(e, (sp.Symbol, AppliedUndef)):
                quantity_of.setdefault(e, f"stiffness of {b.name}")
    # otherwise, the stores and static blocks whose coefficients hold it
    users: dict[sp.Basic, list[str]] = {}
    for b in model.slots:
        for e in set().union(*(c.free_symbols | c.atoms(AppliedUndef) for c in b.coefficient)):
            users.setdefault(e, []).append(b.name)
    for bname, power in model.dissipation.items():
        for e in power.free_symbols | power.atoms(AppliedUndef):
            users.setdefault(e, []).append(bname)
    for e, where in users.items():
        quantity_of.setdefault(e, "in " + ", ".join(dict.fromkeys(where)))
    rows = []
    display = model.symbols
    owner = {i: b for b in model.slots for i in b.indices}
    for i, s in enumerate(model.states):
        slot = owner.get(i)
        meaning = model.descriptions.get(slot.name, "") if slot else ""
        meaning = meaning or (f"state of {slot.name} ({slot.quantity})" if slot else "state")
        rows.append((f"${names[s]}$", _text(meaning), "state"))
    for s in model.inputs:
        rows.append((f"${names[s]}$", _text(f"input {display.get(s, s.name)}"), "input"))
    for pname, p in model.parameters.items():
        sym = p.symbol
        tex = pr.doprint(sym)
        meaning = model.descriptions.get(pname, "") or quantity_of.get(sym, "")
        if p.time_varying:
            meaning = (meaning + ", " if meaning else "") + "varies in time"
        v = values.get(pname, p.value)
        rows.append((f"${tex}$", _text(meaning) or "---",
                     _value(None if v is None else float(v), p.unit, p.time_varying)))
    return _TABLE.substitute(rows="\n".join(" & ".join(r) + r" \\" for r in rows))


# -- the document ---------------------------------------------------------------------------


def to_latex(model: Model, *, values: Mapping[str, float] | None = None,
             standalone: bool = False, symbol_table: bool = True) -> str:
    r"""LaTeX of ``model``: ``\mathbf{L}\,\dot{\mathbf{x}} = \mathbf{A}\,\mathbf{x} +
    \mathbf{B}\,\mathbf{u} (+ \mathbf{n})``, ``\mathbf{y} = \mathbf{C}\,\mathbf{x} +
    \mathbf{D}\,\mathbf{u} (+ \mathbf{n}_y)``, its vectors and matrices, and a table of symbols.

    Parameters
    ----------
    model:
        The model (:class:`pog.Model`).
    values:
        Parameter values (SI) by name, overriding the model's own in the symbol table; the
        matrices stay symbolic (use :meth:`pog.Model.subs` for numeric matrices).
    standalone:
        Wrap the snippet in a complete ``article`` document.
    symbol_table:
        Append the table of symbols (meaning, and value in SI or "symbolic").

    Returns
    -------
    str
        LaTeX that compiles in a plain ``article`` (no package needed).
    """
    vals = dict(values or {})
    model.values(vals, strict=False)  # unknown names raise ParameterError here
    names = _symbol_names(model)
    pr = _Printer(names)
    n, m, p = model.n_states, len(model.inputs), len(model.outputs)
    dense = max(n, m, p) <= DENSE_LIMIT
    cuts = _cuts(model)
    has_n = not _is_zero(model.nonlinear)
    has_ny = p > 0 and not _is_zero(model.output_nonlinear)
    has_d = p > 0 and m > 0 and not _is_zero(model.D)

    state_eq = r"\mathbf{L}\,\dot{\mathbf{x}} = \mathbf{A}\,\mathbf{x}"
    if m:
        state_eq += r" + \mathbf{B}\,\mathbf{u}"
    if has_n:
        state_eq += r" + \mathbf{n}"
    eq = state_eq
    if p:
        out_eq = r"\mathbf{y} = \mathbf{C}\,\mathbf{x}"
        if has_d:
            out_eq += r" + \mathbf{D}\,\mathbf{u}"
        if has_ny:
            out_eq += r" + \mathbf{n}_{y}"
        eq += ",\n\\qquad " + out_eq
    parts = [_EQUATION.substitute(body=eq)]

    x_tex = [names[s] for s in model.states]
    u_tex = [names[s] for s in model.inputs]
    y_tex = [_output_name(o, model) for o in model.outputs]
    matrices: list[tuple[str, str, sp.MatrixBase, set[int], set[int]]] = [
        (r"\mathbf{L}", "L", model.L, cuts, cuts), (r"\mathbf{A}", "A", model.A, cuts, cuts)]
    if m:
        matrices.append((r"\mathbf{B}", "B", model.B, cuts, set()))
    if p:
        matrices.append((r"\mathbf{C}", "C", model.C, set(), cuts))
    if has_d:
        matrices.append((r"\mathbf{D}", "D", model.D, set(), set()))

    if dense:
        vecs = [r"\mathbf{x} = " + _vector(x_tex, cuts)]
        if m:
            vecs.append(r"\mathbf{u} = " + _vector(u_tex, set()))
        if p:
            vecs.append(r"\mathbf{y} = " + _vector(y_tex, set()))
        parts.append("with\n" + _EQUATION.substitute(body=",\n\\qquad ".join(vecs)))
        for sym, _, M, rc, cc in matrices:
            parts.append(_EQUATION.substitute(body=f"{sym} = {_dense(M, pr, rc, cc)}"))
        if has_n:
            parts.append(_EQUATION.substitute(
                body=r"\mathbf{n} = " + _dense(model.nonlinear, pr, cuts, set())))
        if has_ny:
            parts.append(_EQUATION.substitute(
                body=r"\mathbf{n}_{y} = " + _dense(model.output_nonlinear, pr, set(), set())))
    else:
        parts.append(_vector_list(r"\mathbf{x}", "x", x_tex))
        if m:
            parts.append(_vector_list(r"\mathbf{u}", "u", u_tex))
        if p:
            parts.append(_vector_list(r"\mathbf{y}", "y", y_tex))
        for sym, letter, M, _, _ in matrices:
            parts.append(_entry_list(sym, letter, M, pr))
        if has_n:
            parts.append(_entry_list(r"\mathbf{n}", "n", model.nonlinear, pr))
        if has_ny:
            parts.append(_entry_list(r"\mathbf{n}_{y}", "n_{y}", model.output_nonlinear, pr))
    if symbol_table:
        parts.append(_table(model, names, pr, vals))

    size = ", ".join(f"{k} {w}{'' if k == 1 else 's'}"
                     for k, w in ((n, "state"), (m, "input"), (p, "output")))
    name = re.sub(r"[\r\n]+", " ", str(model.name))
    body = _SNIPPET.substitute(name=name, size=size, body="\n\n".join(parts))
    return _DOCUMENT.substitute(body=body) if standalone else body + "\n"
