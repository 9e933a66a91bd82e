r"""LaTeX of a POG model as the POG literature writes it, ready to paste into a paper.

For a model ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` (eq. (2) of the reference
paper) the output holds, in this order:

* for a reduced model, the congruence ``x = T1 x1`` with ``T1`` (``T1 = [Q1; 0]`` when the
  rigid elements' states leave ``x``, as in eq. (3)) and ``L1 = T1ᵀ L T1``,
  ``A1 = T1ᵀ A T1 − T1ᵀ L Ṫ1`` (the last term only when ``T1`` varies in time),
  ``B1 = T1ᵀ B``, ``C1 = C T1``;
* the state equation in block-matrix form, the matrices partitioned by subsystem (the
  scope of an included graph) or, in one subsystem, by energy domain (electrical |
  mechanical) or by store kind (the paper's ``x = [w; F]``), with partition lines;
* the state, input and output vectors, and the energy ``E = ½ xᵀ L x`` written out;
* entries too long for a matrix cell as named entries (``\ell_{12}``, ``a_{11}``, like the
  paper's ``J_1, J_3, b_1`` in eq. (4)), defined below the matrix and broken over lines
  at ``+``/``−``; matrices wider than :data:`BLOCK_COLUMNS` as named sub-blocks
  (``\mathbf{A}_{12}``); models above :data:`DENSE_LIMIT` states as lists of non-zero
  entries;
* the nonlinear vector ``n`` (``\operatorname{sgn}`` and the other functions by name),
  time-varying entries with their ``(t)`` and rates as dots (``\dot{R}_{q}(t)``);
* a table of symbols: each state with its meaning and unit, inputs, parameters in SI.

Names follow :mod:`pog.export.latexnames` (``w_c`` → ``\omega_{c}``) or the model's own
``latex``. The snippet needs ``amsmath`` and ``amssymb`` only; ``standalone=True`` gives a
complete ``article``. No source line is longer than :data:`LINE` characters.
"""

from __future__ import annotations

import functools
import re
import string
from typing import Any, Mapping, Sequence

import sympy as sp
from sympy.core.function import AppliedUndef
from sympy.printing.latex import LatexPrinter

from ..expr import TIME
from ..symbolic import Model
from .latexnames import latex_name
from .latextable import symbol_table as _symbol_table, text

__all__ = ["to_latex", "notebook_latex", "latex_expression", "latex_name", "wrap", "DENSE_LIMIT", "BLOCK_COLUMNS", "LINE", "PREAMBLE"]

#: Above this many states (or inputs, or outputs) matrices are listed by their non-zero
#: entries instead of being written out.
DENSE_LIMIT = 40
#: Matrices with more columns than this are written as named sub-blocks.
BLOCK_COLUMNS = 8
#: Vectors longer than this are listed entry by entry (a column of 16 fits a page).
VECTOR_ROWS = 16
#: Longest source line written.
LINE = 100
#: Widest matrix row, in printed characters (a page of an ``article`` holds about 70).
_ROW_WIDTH = 48
#: Widest line of a broken expression, in printed characters.
_EXPR_WIDTH = 60
#: The packages the snippet needs.
PREAMBLE = r"\usepackage{amsmath,amssymb}"

_DOCUMENT = string.Template(r"""\documentclass{article}
$preamble
\begin{document}
$body
\end{document}
""")

_SNIPPET = string.Template(r"""% POG model "$name" ($size), written by pog; needs $preamble
$body""")


class _Printer(LatexPrinter):
    """sympy's LaTeX printer with pog's names: ``sgn`` for sign, ``R_{q}(t)`` for a
    time-varying parameter, ``\\dot{R}_{q}(t)`` for its rate."""

    def __init__(self, symbol_names: Mapping[sp.Symbol, str], function_names: Mapping[str, str]):
        super().__init__({"symbol_names": dict(symbol_names)})
        self._functions = dict(function_names)

    def _fname(self, func) -> str:
        return self._functions.get(func.__name__) or latex_name(func.__name__)

    def _print_sign(self, expr, exp=None):
        sup = "" if exp is None else f"^{{{exp}}}"
        return rf"\operatorname{{sgn}}{sup}\left({self._print(expr.args[0])}\right)"

    def _print_AppliedUndef(self, expr, exp=None):
        args = ", ".join(self._print(a) for a in expr.args)
        tex = rf"{self._fname(expr.func)}({args})"
        return tex if exp is None else f"{{{tex}}}^{{{exp}}}"

    def _print_Function(self, expr, exp=None):
        if isinstance(expr, AppliedUndef):
            return self._print_AppliedUndef(expr, exp)
        return super()._print_Function(expr, exp)

    def _print_Derivative(self, expr):
        f = expr.expr
        if (isinstance(f, AppliedUndef) and f.args == (TIME,)
                and all(v == TIME for v, _ in expr.variable_count)):
            order = sum(c for _, c in expr.variable_count)
            if order <= 2:
                acc = "dot" if order == 1 else "ddot"
                name = self._fname(f.func)
                head, _, sub = name.partition("_")
                return rf"\{acc}{{{head}}}{'_' + sub if sub else ''}(t)"
        return super()._print_Derivative(expr)


# -- names ---------------------------------------------------------------------------------


def _printer(model: Model) -> _Printer:
    overrides = dict(model.latex_names)
    names: dict[sp.Symbol, str] = {}
    functions: dict[str, str] = {}
    for p in model.parameters.values():
        if p.latex:
            overrides[p.name] = p.latex
    for M in (model.L, model.A, model.B, model.C, model.D, model.nonlinear,
              model.output_nonlinear):
        for s in M.free_symbols:
            if isinstance(s, sp.Symbol):
                names.setdefault(s, latex_name(s.name, overrides))
    for s in (*model.states, *model.inputs):
        names[s] = latex_name(s.name, overrides)
    for p in model.parameters.values():
        if isinstance(p.symbol, sp.Symbol):
            names[p.symbol] = latex_name(p.name, overrides)
        else:
            functions[p.symbol.func.__name__] = latex_name(p.name, overrides)
    parent = getattr(model, "parent", None)
    if parent is not None:
        for s in parent.states:
            names.setdefault(s, latex_name(s.name, {**overrides, **parent.latex_names}))
    return _Printer(names, functions)


def _output_name(name: str, model: Model, pr: _Printer) -> str:
    """``y_V_a``, the conjugate output of input ``V_a``, as ``y_{V_{a}}``."""
    inputs = {model.symbols.get(u, u.name): u for u in model.inputs}
    scope, _, local = name.rpartition(".")
    if local.startswith("y_"):
        conj = f"{scope}.{local[2:]}" if scope else local[2:]
        if conj in inputs:
            return "y_{" + pr.doprint(inputs[conj]) + "}"
    return latex_name(name)


# -- partitions ------------------------------------------------------------------------------

_DOMAIN = {"inertia": "mechanical", "mass": "mechanical", "spring": "mechanical",
           "inductor": "electrical", "capacitor": "electrical"}


def _runs(keys: Sequence[Any]) -> set[int]:
    return {i for i in range(1, len(keys)) if keys[i] != keys[i - 1]}


def _scope_cuts(names: Sequence[str]) -> set[int]:
    scopes = [n.split(".")[0] if "." in n else "" for n in names]
    return _runs(scopes) if len(set(scopes)) > 1 else set()


def _state_cuts(model: Model) -> set[int]:
    """Where the state vector is partitioned: between subsystems, else between energy
    domains, else between flow and effort stores when they form at most two runs each
    (``x = [w; F]``), else around stores of several states."""
    names = [model.symbols.get(s, s.name) for s in model.states]
    cuts = _scope_cuts(names)
    if cuts:
        return cuts
    owner = {i: b for b in model.slots for i in b.indices}
    domains = [_DOMAIN.get(owner[i].type_name, "") if i in owner else "" for i in
               range(model.n_states)]
    if len(set(domains)) > 1 and len(_runs(domains)) <= 3:
        return _runs(domains)
    kinds = [owner[i].kind if i in owner else "" for i in range(model.n_states)]
    if len(set(kinds)) > 1 and len(_runs(kinds)) <= 2:
        return _runs(kinds)
    cuts = set()
    for b in model.slots:
        if b.stop - b.start > 1:
            cuts.update((b.start, b.stop))
    return {c for c in cuts if 0 < c < model.n_states}


def _parts(n: int, cuts: set[int]) -> list[range]:
    edges = [0, *sorted(c for c in cuts if 0 < c < n), n]
    return [range(a, b) for a, b in zip(edges, edges[1:]) if b > a]


# -- printing entries, breaking lines ---------------------------------------------------------

_INVISIBLE = {"left", "right", "mathrm", "operatorname", "mathbf", "dot", "ddot", "hat", "bar",
              "quad", "qquad", "tfrac"}


def _group(tex: str, i: int) -> tuple[str, int]:
    """The brace group (or single character) of ``tex`` at ``i`` and the index after it."""
    while i < len(tex) and tex[i] == " ":
        i += 1
    if i >= len(tex) or tex[i] != "{":
        return tex[i:i + 1], i + 1
    depth, k = 0, i
    while k < len(tex):
        depth += {"{": 1, "}": -1}.get(tex[k], 0)
        if depth == 0:
            return tex[i + 1:k], k + 1
        k += 1
    return tex[i + 1:], len(tex)


@functools.lru_cache(maxsize=4096)
def _width(tex: str) -> int:
    """An estimate of the printed width of ``tex`` in characters (a fraction counts its
    wider part, a Greek letter or a command one character, spacing and braces nothing);
    one linear scan."""
    width, i = 0, 0
    while i < len(tex):
        ch = tex[i]
        if ch == "\\":
            k = i + 1
            while k < len(tex) and tex[k].isalpha():
                k += 1
            word = tex[i + 1:k] or tex[i + 1:i + 2]
            i = max(k, i + 2)
            if word == "frac":
                num, i = _group(tex, i)
                den, i = _group(tex, i)
                width += max(_width(num), _width(den))
            elif word not in _INVISIBLE and word.isalpha():
                width += 1
        else:
            width += 0 if ch in "{}^_ " else 1
            i += 1
    return width


def _terms(tex: str) -> list[str]:
    """``tex`` split before each ``+``/``−`` at the top level (outside braces and
    ``\\left … \\right``)."""
    out, depth, start, i = [], 0, 0, 0
    while i < len(tex):
        if tex.startswith(r"\left", i):
            depth += 1
            i += 5
            continue
        if tex.startswith(r"\right", i):
            depth -= 1
            i += 6
            continue
        ch = tex[i]
        if ch == "\\":
            i += 2
            continue
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif ch in "+-" and depth == 0 and i > 0 and tex[i - 1] == " ":
            out.append(tex[start:i].strip())
            start = i
        i += 1
    out.append(tex[start:].strip())
    return [t for t in out if t]


def _broken(tex: str, width: int = _EXPR_WIDTH) -> list[str]:
    """``tex`` as lines of at most ``width`` printed characters, broken at ``+``/``−``."""
    lines: list[str] = []
    for term in _terms(tex):
        if lines and _width(lines[-1]) + _width(term) <= width:
            lines[-1] += " " + term
        else:
            lines.append(term)
    return lines or ["0"]


def wrap(tex: str, limit: int = LINE) -> str:
    """Every source line of ``tex`` at most ``limit`` characters, broken at spaces (a newline
    is a space to TeX; a comment is continued as a comment)."""
    out = []
    for line in tex.splitlines():
        prefix = "% " if line.lstrip().startswith("%") else ""
        while len(line) > limit:
            cut = line.rfind(" ", len(prefix) + 1, limit)
            if cut <= len(prefix):
                break
            out.append(line[:cut])
            line = prefix + line[cut + 1:]
        out.append(line)
    return "\n".join(out)


# -- matrices ---------------------------------------------------------------------------------


class _Matrices:
    """Writes the matrices of one model: names long entries, keeps a list of definitions."""

    def __init__(self, pr: _Printer):
        self.pr = pr
        self.definitions: list[tuple[str, str]] = []
        self._named: dict[tuple[str, int, int], str] = {}

    def entry(self, M: sp.MatrixBase, i: int, j: int) -> str:
        v = M[i, j]
        return "0" if v == 0 else self.pr.doprint(v)

    def grid(self, letter: str, M: sp.MatrixBase, rows: range, cols: range) -> list[list[str]]:
        """The entries of ``M[rows, cols]``; the widest are replaced by named entries
        until a row fits in :data:`_ROW_WIDTH` printed characters."""
        grid = [[self.entry(M, i, j) for j in cols] for i in rows]
        budget = _ROW_WIDTH - 2 * len(cols)
        symmetric = M.rows == M.cols and all(M[i, j] == M[j, i] for i in rows for j in cols
                                             if j < M.cols and i < M.rows)
        for r, i in enumerate(rows):
            for c, j in enumerate(cols):  # a wide entry, or a sum of three terms or more
                if _width(grid[r][c]) > _ROW_WIDTH // 2 or (
                        len(cols) > 1 and len(_terms(grid[r][c])) > 2):
                    grid[r][c] = self.name(letter, M, i, j, symmetric)
        # a column is as wide as its widest entry: name the widest until the columns fit
        named = set(self._named.values())
        while sum(max(_width(row[c]) for row in grid) for c in range(len(cols))) > budget:
            open_ = [(r, c) for r in range(len(rows)) for c in range(len(cols))
                     if grid[r][c] not in named and _width(grid[r][c]) > 3]
            if not open_:
                break
            r, c = max(open_, key=lambda rc: (_width(grid[rc[0]][rc[1]]), -rc[0], -rc[1]))
            grid[r][c] = self.name(letter, M, rows[r], cols[c], symmetric)
            named.add(grid[r][c])
        if symmetric and any(t in self._named.values() for row in grid for t in row):
            for r, i in enumerate(rows):  # as eq. (4): every sum of a symmetric matrix named
                for c, j in enumerate(cols):
                    if len(_terms(grid[r][c])) > 1:
                        grid[r][c] = self.name(letter, M, i, j, symmetric)
        return grid

    def name(self, letter: str, M: sp.MatrixBase, i: int, j: int, symmetric: bool) -> str:
        a, b = (min(i, j), max(i, j)) if symmetric else (i, j)
        key = (letter, a, b)
        if key not in self._named:
            sep = "," if max(M.rows, M.cols) > 9 else ""
            sub = f"{a + 1}{sep}{b + 1}" if M.cols > 1 else f"{a + 1}"
            tex = (letter[:-1] + "," + sub + "}" if letter.endswith("}") and "_{" in letter
                   else f"{letter}_{{{sub}}}")
            self._named[key] = tex
            self.definitions.append((tex, self.pr.doprint(M[a, b])))
        return self._named[key]

    def array(self, grid: list[list[str]], row_cuts: set[int], col_cuts: set[int]) -> str:
        cols = "".join(("|" if j in col_cuts else "") + "c" for j in range(len(grid[0])))
        lines = []
        for r, row in enumerate(grid):
            end = " \\\\ \\hline" if (r + 1) in row_cuts else " \\\\"
            lines.append(" & ".join(row) + (end if r + 1 < len(grid) else ""))
        tex = ("\\left[\\begin{array}{" + cols + "}\n" + "\n".join(lines)
               + "\n\\end{array}\\right]")
        if any("\\frac" in t for row in grid for t in row):  # room for the fractions
            tex = "{\\renewcommand{\\arraystretch}{1.5}\n" + tex + "}"
        if len(grid[0]) > 8:  # a wide block: columns closer, so that it fits the page
            tex = "{\\setlength{\\arraycolsep}{1.5pt}\n" + tex + "}"
        return tex

    def matrix(self, symbol: str, letter: str, M: sp.MatrixBase, row_cuts: set[int],
               col_cuts: set[int]) -> list[str]:
        """Equations that write ``symbol = M``: the whole matrix, or its named sub-blocks."""
        if M.rows == 0 or M.cols == 0:
            return []
        if M.cols <= BLOCK_COLUMNS or not (row_cuts or col_cuts):
            grid = self.grid(letter, M, range(M.rows), range(M.cols))
            return [f"{symbol} = " + self.array(grid, row_cuts, col_cuts)]
        rparts, cparts = _parts(M.rows, row_cuts), _parts(M.cols, col_cuts)
        if max(len(c) for c in cparts) > BLOCK_COLUMNS:
            return []
        head = symbol if "_" not in symbol else "{" + symbol + "}"
        names = [[("\\mathbf{0}" if all(M[i, j] == 0 for i in rp for j in cp)
                   else f"{head}_{{{a + 1}{b + 1}}}") for b, cp in enumerate(cparts)]
                 for a, rp in enumerate(rparts)]
        out = [f"{symbol} = " + self.array(names, set(), set())]
        for a, rp in enumerate(rparts):
            for b, cp in enumerate(cparts):
                if names[a][b] != "\\mathbf{0}":
                    out.append(f"{names[a][b]} = " + self.array(
                        self.grid(letter, M, rp, cp), set(), set()))
        return out


def _entry_list(symbol: str, letter: str, M: sp.MatrixBase, pr: _Printer) -> str:
    items = sorted(((k, v) for k, v in M.todok().items() if v != 0), key=lambda kv: kv[0])
    head = letter if "_" not in letter else "{" + letter + "}"
    entries = ",\n".join(f"${head}_{{{i + 1},{j + 1}}} = {pr.doprint(v)}$"
                         for (i, j), v in items)
    return (f"{{\\raggedright\\medskip\\noindent Non-zero entries of ${symbol}$ "
            f"({M.rows}$\\times${M.cols}; {len(items)} non-zero, indices as in the vectors "
            f"above):\n{entries or 'none'}.\\par}}")


def _vector_list(symbol: str, letter: str, texts: Sequence[str]) -> str:
    head = letter if "_" not in letter else "{" + letter + "}"
    entries = ",\n".join(f"${head}_{{{i + 1}}} = {t}$" for i, t in enumerate(texts))
    return (f"{{\\raggedright\\medskip\\noindent ${symbol}$ ({len(texts)} entries): "
            f"{entries or 'none'}.\\par}}")


def _equation(body: str, tag: str | None = None, *, numbered: bool = True) -> str:
    """An ``equation``: tagged with ``tag`` (the paper's number), else numbered by LaTeX
    or, when ``numbered`` is false (a document that uses the paper's numbers), not at all."""
    if tag:
        return f"\\begin{{equation}}\n{body}\n\\tag{{{tag}}}\n\\end{{equation}}"
    env = "equation" if numbered else "equation*"
    return f"\\begin{{{env}}}\n{body}\n\\end{{{env}}}"


def _definitions(defs: Sequence[tuple[str, str]]) -> str:
    """``name = expression`` for each named entry, broken at ``+``/``−``."""
    lines = []
    for name, tex in defs:
        first, *rest = _broken(tex)
        lines.append(f"{name} &= {first}")
        lines.extend(f"&\\quad {t}" for t in rest)
    return "where\n\\begin{align*}\n" + " \\\\\n".join(lines) + "\n\\end{align*}"


def _is_zero(M: sp.MatrixBase) -> bool:
    return all(v == 0 for v in M.values()) if hasattr(M, "values") else M.is_zero_matrix


def _energy(model: Model, pr: _Printer, x_tex: Sequence[str], L: str, x: str,
            entries: Mapping[tuple[int, int], str]) -> str:
    """``E = ½ xᵀ L x`` written out: ``½ L_ii x_i²`` and ``L_ij x_i x_j`` (named entries
    as in the matrix)."""
    terms = []
    for (i, j), v in sorted(model.L.todok().items()):
        if j < i or v == 0:
            continue
        coef = entries.get((i, j)) or pr.doprint(v)
        if len(_terms(coef)) > 1:
            coef = f"\\left({coef}\\right)"
        if i == j:
            terms.append(f"\\tfrac{{1}}{{2}} {coef} {{{x_tex[i]}}}^{{2}}")
        else:
            terms.append(f"{coef} {x_tex[i]} {x_tex[j]}")
    expr = " + ".join(terms) or "0"
    lines = _broken(expr)
    body = "\n".join(("&= " if k == 0 else "&\\quad ") + t + (" \\\\" if k < len(lines) - 1
                                                               else "")
                     for k, t in enumerate(lines))
    return ("\\begin{align*}\nE &= \\tfrac{1}{2}\\," + x + "^{\\top} " + L + "\\," + x
            + " \\\\\n" + body + "\n\\end{align*}")


# -- the reduction ----------------------------------------------------------------------------


def _transformation(model: Model, pr: _Printer, tags: Mapping[str, str],
                    _eq=_equation) -> list[str]:
    """Eq. (3) and the congruence formulas of a reduced model (``model.parent``, ``T1``)."""
    parent, T1 = getattr(model, "parent", None), getattr(model, "T1", None)
    if parent is None or T1 is None:
        return []
    T = sp.Matrix(T1)
    xs = [pr.doprint(s) for s in parent.states]
    x1 = [pr.doprint(s) for s in model.states]
    removed = [i for i in range(T.rows) if all(v == 0 for v in T.row(i))]
    kept = [i for i in range(T.rows) if i not in removed]
    mats = _Matrices(pr)
    out = [f"The model is the reduction of ``{text(parent.name)}'' ({parent.n_states} states) "
           f"by the congruence $\\mathbf{{x}} = \\mathbf{{T}}_{{1}}\\,\\mathbf{{x}}_{{1}}$"
           + (f" (the states ${', '.join(xs[i] for i in removed)}$ of the elements made rigid "
              "leave the state vector)" if removed else "") + ":"]
    split = removed and kept == list(range(len(kept)))
    if T.rows <= 12 and T.cols <= BLOCK_COLUMNS:
        vec_x = mats.array([[t] for t in xs], {len(kept)} if split else set(), set())
        vec_x1 = mats.array([[t] for t in x1], set(), set())
        if split:
            Q1 = T.extract(kept, list(range(T.cols)))
            q = mats.grid("q", Q1, range(Q1.rows), range(Q1.cols))
            body = (f"\\mathbf{{x}} = {vec_x} = \\mathbf{{T}}_{{1}}\\,\\mathbf{{x}}_{{1}}, \\quad "
                    "\\mathbf{T}_{1} = \\left[\\begin{array}{c} \\mathbf{Q}_{1} \\\\ "
                    "\\mathbf{0} \\end{array}\\right], \\quad "
                    f"\\mathbf{{x}}_{{1}} = {vec_x1},")
            out.append(_eq(body, tags.get("transformation")))
            out.append(_eq("\\mathbf{Q}_{1} = " + mats.array(q, set(), set())))
        else:
            t = mats.grid("t", T, range(T.rows), range(T.cols))
            body = (f"\\mathbf{{x}} = {vec_x} = \\mathbf{{T}}_{{1}}\\,\\mathbf{{x}}_{{1}}, \\quad "
                    f"\\mathbf{{x}}_{{1}} = {vec_x1}, \\quad "
                    f"\\mathbf{{T}}_{{1}} = {mats.array(t, set(), set())}")
            out.append(_eq(body, tags.get("transformation")))
        if mats.definitions:
            out.append(_definitions(mats.definitions))
    else:
        out.append(_vector_list("\\mathbf{x}", "x", xs))
        out.append(_vector_list("\\mathbf{x}_{1}", "x_{1}", x1))
        out.append(_entry_list("\\mathbf{T}_{1}", "T", T, pr))
    varying = any(v.has(TIME) for v in T)
    a1 = "\\mathbf{T}_{1}^{\\top}\\mathbf{A}\\,\\mathbf{T}_{1}"
    if varying:
        a1 += " - \\mathbf{T}_{1}^{\\top}\\mathbf{L}\\,\\dot{\\mathbf{T}}_{1}"
    out.append("and the reduced matrices are\n" + _eq(
        "\\mathbf{L}_{1} = \\mathbf{T}_{1}^{\\top}\\mathbf{L}\\,\\mathbf{T}_{1}, \\quad "
        f"\\mathbf{{A}}_{{1}} = {a1}, \\quad "
        "\\mathbf{B}_{1} = \\mathbf{T}_{1}^{\\top}\\mathbf{B}, \\quad "
        "\\mathbf{C}_{1} = \\mathbf{C}\\,\\mathbf{T}_{1}."))
    if varying:
        Tdot = T.diff(TIME)
        term = -(T.T * sp.Matrix(parent.L) * Tdot)
        rows = [f"\\dot{{T}}_{{1,{i + 1}{j + 1}}} &= {pr.doprint(Tdot[i, j])}"
                for i in range(Tdot.rows) for j in range(Tdot.cols) if Tdot[i, j] != 0]
        rows += [f"\\left(-\\mathbf{{T}}_{{1}}^{{\\top}}\\mathbf{{L}}\\,\\dot{{\\mathbf{{T}}}}_{{1}}"
                 f"\\right)_{{{x1[i]},\\,{x1[j]}}} &= {pr.doprint(term[i, j])}"
                 for i in range(term.rows) for j in range(term.cols) if term[i, j] != 0]
        out.append("The transformation varies in time; the non-zero entries of "
                   "$\\dot{\\mathbf{T}}_{1}$ and of the term $-\\mathbf{T}_{1}^{\\top}\\mathbf{L}"
                   "\\,\\dot{\\mathbf{T}}_{1}$ of $\\mathbf{A}_{1}$ (by row and column state) are\n"
                   "\\begin{align*}\n" + " \\\\\n".join(rows[:40]) + "\n\\end{align*}")
    return out


# -- the document ---------------------------------------------------------------------------


def to_latex(model: Model, *, values: Mapping[str, float] | None = None,
             standalone: bool = False, symbol_table: bool = True,
             tags: Mapping[str, str] | None = None,
             extra: Sequence[tuple[str, str, str | None]] = (),
             title: str | None = None) -> str:
    r"""LaTeX of ``model`` (see the module docstring).

    Parameters
    ----------
    model:
        The model (:class:`pog.Model`, or a reduced model with ``parent`` and ``T1``).
    values:
        Parameter values (SI) by name, overriding the model's own in the symbol table; the
        matrices stay symbolic (use :meth:`pog.Model.subs` for numeric matrices).
    standalone:
        Wrap the snippet in a complete ``article`` document (amsmath, amssymb).
    symbol_table:
        Append the table of symbols (meaning, unit, value in SI).
    tags:
        Equation numbers to print, by role: ``"model"`` (the state equation),
        ``"transformation"`` (``x = T1 x1``), e.g. ``{"model": "4", "transformation": "3"}``;
        when given (even empty), the other equations are not numbered.
    extra:
        Further equations ``(text before, LaTeX of the equation, tag or None)`` after the
        matrices (the paper's eq. (5)).
    title:
        A heading (``\section*``) for a standalone document.

    Returns
    -------
    str
        LaTeX; the snippet needs ``\usepackage{amsmath,amssymb}``.
    """
    vals = dict(values or {})
    model.values(vals, strict=False)  # unknown names raise ParameterError here
    numbered = tags is None  # a document that uses the paper's numbers numbers nothing else
    tags = dict(tags or {})

    def _eq(body: str, tag: str | None = None) -> str:
        return _equation(body, tag, numbered=numbered)
    pr = _printer(model)
    n, m, p = model.n_states, len(model.inputs), len(model.outputs)
    reduced = getattr(model, "parent", None) is not None and getattr(model, "T1", None) is not None
    one = "_{1}" if reduced else ""
    Ls, As, Bs, Cs, Ds = (f"\\mathbf{{{k}}}{one}" for k in "LABCD")
    Ds = "\\mathbf{D}"
    xs, xdot = f"\\mathbf{{x}}{one}", f"\\dot{{\\mathbf{{x}}}}{one}"
    has_n = not _is_zero(model.nonlinear)
    has_ny = p > 0 and not _is_zero(model.output_nonlinear)
    has_d = p > 0 and m > 0 and not _is_zero(model.D)
    nsym = f"\\mathbf{{n}}{one}"

    eq = f"{Ls}\\,{xdot} = {As}\\,{xs}" + (f" + {Bs}\\,\\mathbf{{u}}" if m else "") + \
        (f" + {nsym}" if has_n else "")
    if p:
        eq += (f", \\qquad \\mathbf{{y}} = {Cs}\\,{xs}" + (f" + {Ds}\\,\\mathbf{{u}}" if has_d
                                                           else "")
               + (" + \\mathbf{n}_{y}" if has_ny else ""))
    parts = []
    if title and standalone:
        parts.append(f"\\section*{{{text(title)}}}")
    parts += _transformation(model, pr, tags, _eq)
    parts.append(_eq(eq, tags.get("model")))

    cuts = _state_cuts(model)
    in_cuts = _scope_cuts([model.symbols.get(u, u.name) for u in model.inputs])
    out_cuts = _scope_cuts(list(model.outputs))
    x_tex = [pr.doprint(s) for s in model.states]
    u_tex = [pr.doprint(s) for s in model.inputs]
    y_tex = [_output_name(o, model, pr) for o in model.outputs]
    mats = _Matrices(pr)
    dense = max(n, m, p) <= DENSE_LIMIT
    matrices = [(Ls, "\\ell", model.L, cuts, cuts), (As, "a", model.A, cuts, cuts)]
    if m:
        matrices.append((Bs, "b", model.B, cuts, in_cuts))
    if p:
        matrices.append((Cs, "c", model.C, out_cuts, cuts))
    if has_d:
        matrices.append((Ds, "d", model.D, out_cuts, in_cuts))
    if has_n:
        matrices.append((nsym, "n", model.nonlinear, cuts, set()))
    if has_ny:
        matrices.append(("\\mathbf{n}_{y}", "n_{y}", model.output_nonlinear, out_cuts, set()))

    if dense and n <= VECTOR_ROWS:
        vecs = [f"{xs} = " + mats.array([[t] for t in x_tex], cuts, set())]
        if m and m <= VECTOR_ROWS:
            vecs.append("\\mathbf{u} = " + mats.array([[t] for t in u_tex], in_cuts, set()))
        if p and p <= VECTOR_ROWS:
            vecs.append("\\mathbf{y} = " + mats.array([[t] for t in y_tex], out_cuts, set()))
        parts.append("with\n" + _eq(",\n\\qquad ".join(vecs)))
        if m > VECTOR_ROWS:
            parts.append(_vector_list("\\mathbf{u}", "u", u_tex))
        if p > VECTOR_ROWS:
            parts.append(_vector_list("\\mathbf{y}", "y", y_tex))
    else:
        parts.append(_vector_list(xs, "x", x_tex))
        if m:
            parts.append(_vector_list("\\mathbf{u}", "u", u_tex))
        if p:
            parts.append(_vector_list("\\mathbf{y}", "y", y_tex))
    for sym, letter, M, rc, cc in matrices:
        eqs = mats.matrix(sym, letter, M, rc, cc) if dense else []
        if eqs:
            parts.extend(_eq(e) for e in eqs)
        else:
            capital = {"\\ell": "L", "a": "A", "b": "B", "c": "C", "d": "D"}.get(letter, letter)
            parts.append(_entry_list(sym, capital, M, pr))
    if mats.definitions:
        order = {letter: k for k, (_, letter, *_r) in enumerate(matrices)}
        keys = {tex: (order.get(key[0], 99), key[1], key[2]) for key, tex in mats._named.items()}
        parts.append(_definitions(sorted(mats.definitions, key=lambda d: keys[d[0]])))
    if n <= VECTOR_ROWS:
        named = {key[1:]: tex for key, tex in mats._named.items() if key[0] == "\\ell"}
        parts.append("The stored energy is\n" + _energy(model, pr, x_tex, Ls, xs, named))
    else:
        parts.append(f"The stored energy is $E = \\tfrac{{1}}{{2}}\\,{xs}^{{\\top}} {Ls}\\,{xs}$.")
    for before, body, tag in extra:
        parts.append((before + "\n" if before else "") + _eq(body, tag))
    if symbol_table:
        parts.append(_symbol_table(model, x_tex, u_tex, pr.doprint, vals))

    size = ", ".join(f"{k} {w}{'' if k == 1 else 's'}"
                     for k, w in ((n, "state"), (m, "input"), (p, "output")))
    name = re.sub(r"[\r\n]+", " ", str(model.name))[:60]
    body = wrap(_SNIPPET.substitute(name=name, size=size, preamble=PREAMBLE,
                                    body="\n\n".join(parts)))
    if standalone:
        return _DOCUMENT.substitute(preamble=PREAMBLE, body=body)
    return body + "\n"


def latex_expression(model: Model, expr: Any) -> str:
    """LaTeX of an expression (or a relation such as ``sp.Eq``) in the symbols of ``model``,
    with the model's names (the same as in :func:`to_latex`)."""
    return _printer(model).doprint(sp.sympify(expr))


#: a region of math in a LaTeX text: inline ``$…$`` or a display environment
_MATH = re.compile(r"(\$[^$]*\$|\\begin\{([a-z]+\*?)\}.*?\\end\{\2\})", re.S)
#: text-mode LaTeX that a notebook shows literally, and what it means
_TEXT_MODE = (("``", "\u201c"), ("''", "\u201d"), ("\\_", "_"), ("\\&", "&"),
              ("\\%", "%"), ("\\#", "#"))


def notebook_latex(model: Model) -> str:
    """:func:`to_latex` for a notebook (Jupyter's MathJax): without the symbol table (a
    ``tabular``), the ``%`` comment lines and, in the prose between the equations, the
    text-mode escapes (``\\_``, quotes) that MathJax would show literally."""
    tex = to_latex(model, symbol_table=False)
    tex = "\n".join(line for line in tex.splitlines() if not line.startswith("%"))
    pieces = _MATH.split(tex)
    out = []
    # split() yields text, math, the environment's name, text, …
    for k, piece in enumerate(pieces):
        if k % 3 == 0:
            for a, b in _TEXT_MODE:
                piece = piece.replace(a, b)
            out.append(piece)
        elif k % 3 == 1:
            out.append(piece)
    return "".join(out).strip() + "\n"
