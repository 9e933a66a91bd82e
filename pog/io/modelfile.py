"""Model files: a power-oriented graph written as TOML text.

A model file declares parameters (with units, converted to SI once, here), typed blocks,
the power sections between them, outputs, and other model files to include::

    [model]
    name = "dc_motor"
    description = "DC motor: armature R-L, torque constant, rotor inertia with friction"

    [parameters]
    R_a = {value = "0.5 Ohm", description = "armature resistance"}
    L_a = "1.2 mH"
    K_t = 0.05                      # a bare number is SI
    R_q = {time_varying = true}     # appears as R_q(t)
    M = {}                          # symbolic: no value

    [nodes.La]
    type = "inductor"
    L = "L_a"                       # or coefficient = "L_a"
    state = "I_a"

    [[sections]]                    # positive power from "from" to "to"
    from = "V"
    to = "La"

    [outputs]
    omega_rpm = "omega*30/pi"

The node types and the keys each takes are declared by the block classes themselves
(``model_file``, collected in :data:`pog.graph.NODE_TYPES`). Nodes are created in the order
they are written, so the state vector ``x`` lists the stores' states in file order. Expressions (coefficients, gains, nonlinear functions,
outputs) are parsed by :func:`pog.parse_expression` with only the declared names allowed:
the parameters (a time-varying one as ``name(t)``), every state and input declared by any
node of the file or of an included file, and the time ``t``. Nothing is ever evaluated.

Composition: ``[include.NAME] file = "other.toml"`` copies another model file in, every
name scoped as ``NAME.name`` (``shared = [...]`` keeps some parameters unscoped; ``set =
{...}`` overrides values of the included file); ``[[joins]] a = "em2.dc" b = "bus.em2"``
joins two open ports into one section.

Every mistake raises a :class:`pog.ModelFileError` whose message starts with
``file:line:column`` (where known) and says what would be valid. Errors that the graph
layer detects while the file is read keep their class too (a section to a missing node is
both a ``ModelFileError`` and a ``DanglingSectionError``; positions come from
:mod:`pog.io.locations`). The full format is described in ``docs/model-files.md``.
"""

from __future__ import annotations

import math
import pathlib
import re
import sys
import types
from typing import Any, Mapping, Sequence

import sympy as sp

from ..errors import (DanglingSectionError, ExpressionError, ModelError, ModelFileError,
                      UnitError, UnknownNodeTypeError)
from ..expr import TIME, parse_expression
from ..graph import (NODE_TYPES, Connection, CoulombFriction, EffortSource, FlowSource, Graph,
                     Node, NodeFileType, NonlinearStatic, Port, QuadraticDrag, Spring, Static,
                     Storage, symbol_for)
from ..names import suggest
from ..units import dimension, same_dimension, to_si
from .locations import Locator, located_class
from .reading import ReadBudget, Refused, read_model_text

if sys.version_info >= (3, 11):
    import tomllib as _toml
else:  # pragma: no cover - Python 3.10
    try:
        import tomli as _toml
    except ModuleNotFoundError:
        _toml = None

__all__ = ["load_model", "loads_model", "toml_parser", "NODE_TYPES", "NO_NODES_HINT"]

_TOP_KEYS = ("model", "parameters", "include", "nodes", "sections", "joins", "outputs")
_MODEL_KEYS = ("name", "description")
_PARAMETER_KEYS = ("value", "unit", "description", "time_varying", "latex")
_INCLUDE_KEYS = ("file", "shared", "set")
_SECTION_KEYS = ("from", "to", "name", "chain")
_JOIN_KEYS = ("a", "b", "name")
_READINGS = ("state", "momentum", "energy")
#: names listed at most in a hint ("valid keys: ...")
_SHOWN = 15

# A text that starts like a number followed by a unit ("1.2 mH", "5mm"): a quantity, not an
# expression, when it does not parse as one.
# (written so that matching is linear in the length: "\d+\.?\d*" backtracks quadratically)
_QUANTITY = re.compile(r"^\s*[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?\s*[^\W\d_]")


# ----------------------------------------------------------------------------------------
# The loader
# ----------------------------------------------------------------------------------------

def toml_parser() -> types.ModuleType:
    """The TOML parser (``tomllib``, or ``tomli`` on Python 3.10), or a
    :class:`~pog.errors.ModelFileError` saying how to get one."""
    if _toml is None:  # pragma: no cover - Python 3.10 without tomli
        raise ModelFileError("reading model files needs the TOML parser of Python 3.11+ or the "
                             "'tomli' package on Python 3.10", hint="pip install tomli")
    return _toml


class _Loader:
    def __init__(self, text: str, source: str, base: pathlib.Path, stack: tuple[str, ...],
                 budget: ReadBudget | None = None, chain: tuple[str, ...] | None = None):
        self.text = text
        self.source = source
        self.base = base
        self.stack = stack
        # the files read for this model so far, and the names from the top file down here
        self.budget = budget if budget is not None else ReadBudget()
        self.chain = chain if chain is not None else (source,)
        self.loc = Locator(text)
        self.symbols: dict[str, sp.Basic] = {"t": TIME}

    # -- errors -----------------------------------------------------------------------
    def error(self, message: str, path: tuple[str, ...] = (), key: str | None = None, *,
              index: int | None = None, hint: str | None = None, cls: type = ModelFileError,
              line: int | None = None, column: int | None = None) -> ModelFileError:
        if line is None:
            line, column = self.loc.locate(path, key, index)
        return located_class(cls)(message, file=self.source, line=line, column=column,
                                   hint=hint)

    def rewrap(self, exc: ModelError, path: tuple[str, ...] = (), key: str | None = None,
               index: int | None = None) -> ModelFileError:
        if isinstance(exc, ModelFileError):
            return exc
        return self.error(exc.message, path, key, index=index, hint=exc.hint, cls=type(exc))

    # -- entry ------------------------------------------------------------------------
    def load(self) -> Graph:
        toml = toml_parser()
        try:
            data = toml.loads(self.text)
        except toml.TOMLDecodeError as exc:
            msg = str(exc)
            m = re.search(r"\s*\(at line (\d+), column (\d+)\)\s*$", msg)
            line = column = None
            if m:
                line, column = int(m.group(1)), int(m.group(2))
                msg = msg[:m.start()]
            elif msg.endswith("(at end of document)"):
                line = max(1, len(self.loc.lines))
                msg = msg[: -len("(at end of document)")].rstrip() + " at the end of the file"
            raise ModelFileError(f"TOML syntax error: {msg}", file=self.source, line=line,
                                 column=column,
                                 hint="see docs/model-files.md for the format") from None
        except (ValueError, RecursionError, MemoryError) as exc:
            # tomllib's own limits: integers of over 4300 digits, arrays or tables nested
            # thousands deep
            why = str(exc) if isinstance(exc, ValueError) else "values nested too deeply"
            raise ModelFileError(f"TOML value cannot be read: {why.split(';')[0]}",
                                 file=self.source,
                                 hint="see docs/model-files.md for the format") from None
        self.check_keys(data, _TOP_KEYS, (), "the top level")

        model = self.table(data, "model", ())
        self.check_keys(model, _MODEL_KEYS, ("model",), "[model]")
        name = model.get("name", pathlib.Path(self.source).stem if not
                         self.source.startswith("<") else "model")
        description = model.get("description", "")
        for key, value in (("name", name), ("description", description)):
            if not isinstance(value, str):
                raise self.error(f"[model] {key} must be a text, not {type(value).__name__}",
                                 ("model",), key)
        g = Graph(name, description=description)

        self.parameters(g, self.table(data, "parameters", ()))
        self.includes(g, self.table(data, "include", ()))
        nodes = self.table(data, "nodes", ())
        specs = self.first_pass(g, nodes)
        for p in g.parameters.values():
            self.symbols[p.name] = p.symbol
        for block in g.blocks:  # included ones
            for v in block.variable_names():
                self.symbols[v] = symbol_for(v)
        for node_name, (_, _, variables) in specs.items():
            for v in variables:
                self.symbols[v] = symbol_for(v)
        for node_name, (typ, table, variables) in specs.items():
            node = self.build_node(node_name, typ, table, variables)
            try:
                g.add(node)
            except ModelError as exc:
                raise self.rewrap(exc, ("nodes", node_name)) from exc
        self.sections(g, data.get("sections", []))
        self.joins(g, data.get("joins", []))
        outputs = self.table(data, "outputs", ())
        for oname, expr in outputs.items():
            value = self.expression(expr, ("outputs",), oname, f"output {oname!r}")
            try:
                g.output(oname, value)
            except ModelError as exc:
                raise self.rewrap(exc, ("outputs",), oname) from exc
        return g

    # -- small readers ----------------------------------------------------------------------
    def table(self, parent: Mapping[str, Any], key: str, path: tuple[str, ...]) -> dict:
        value = parent.get(key, {})
        if not isinstance(value, dict):
            raise self.error(f"{key!r} must be a table ([{'.'.join((*path, key))}]), "
                             f"not {type(value).__name__}", path, key)
        return value

    def check_keys(self, table: Mapping[str, Any], valid: Sequence[str],
                   path: tuple[str, ...], what: str, index: int | None = None) -> None:
        for key in table:
            if key not in valid:
                hint = suggest(key, valid, what="valid keys", shown=_SHOWN)
                if not hint.startswith("valid"):
                    hint += "; valid keys: " + ", ".join(valid)
                raise self.error(f"unknown key {key!r} in {what}", path, key, index=index,
                                 hint=hint)

    def text_value(self, value: Any, path, key, what, index=None) -> str:
        if not isinstance(value, str):
            raise self.error(f"{what} must be a text, not {type(value).__name__} {value!r}",
                             path, key, index=index)
        return value

    def names_value(self, value: Any, path, key, what) -> list[str]:
        if isinstance(value, str):
            return [value]
        if (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
            return list(value)
        raise self.error(f"{what} must be a name or a non-empty array of names, not {value!r}",
                         path, key)

    # -- parameters -------------------------------------------------------------------
    def parameters(self, g: Graph, params: Mapping[str, Any]) -> None:
        for name, spec in params.items():
            what = f"parameter {name!r}"
            options: dict[str, Any] = {}
            path: tuple[str, ...]
            if isinstance(spec, dict):
                # a table, inline (R_a = {value = ...}) or not ([parameters.R_a])
                path, vkey = ("parameters", name), "value"
                self.check_keys(spec, _PARAMETER_KEYS, path, what)
                value = spec.get("value")
                if "unit" in spec:
                    options["unit"] = self.text_value(spec["unit"], path, "unit",
                                                      f"{what} unit")
                options["description"] = self.text_value(spec.get("description", ""), path,
                                                         "description", f"{what} description")
                tv = spec.get("time_varying", False)
                if not isinstance(tv, bool):
                    raise self.error(f"{what}: time_varying must be true or false, not {tv!r}",
                                     path, "time_varying")
                options["time_varying"] = tv
                if "latex" in spec:
                    options["latex"] = self.text_value(spec["latex"], path, "latex",
                                                       f"{what} latex")
            else:
                path, vkey = ("parameters",), name
                value = spec
            if value is not None and (isinstance(value, bool)
                                      or not isinstance(value, (str, int, float))):
                raise self.error(f"{what}: cannot use {value!r} as a value", path, vkey,
                                 hint='a number (SI), a text with a unit such as "7.5 cm", or '
                                      'a table {value = ..., unit = ..., description = ..., '
                                      'time_varying = ...}; {} keeps it symbolic')
            try:
                g.parameter(name, value, **options)
            except ModelError as exc:
                line, col = self.loc.locate(path, vkey)
                if isinstance(value, str):
                    hit = self.loc.find_literal(value, line)
                    if hit:
                        line, col = hit
                raise self.error(exc.message, hint=exc.hint, cls=type(exc), line=line,
                                 column=col) from exc

    # -- includes ---------------------------------------------------------------------
    def includes(self, g: Graph, includes: Mapping[str, Any]) -> None:
        for prefix, spec in includes.items():
            path = ("include", prefix)
            if not isinstance(spec, dict):
                raise self.error(f"include {prefix!r} must be a table with file = \"...\"",
                                 ("include",), prefix)
            self.check_keys(spec, _INCLUDE_KEYS, path, f"[include.{prefix}]")
            if "file" not in spec:
                raise self.error(f"include {prefix!r} has no 'file' key", path,
                                 hint='file = "other.toml" (relative to this file)')
            rel = self.text_value(spec["file"], path, "file", f"include {prefix!r} file")
            target = (self.base / rel).resolve()
            if str(target) in self.stack:
                raise self.error(f"include {prefix!r}: {rel!r} includes itself (a cycle of "
                                 "includes)", path, "file")
            shown = _display_path(target, self.source, rel)
            try:
                self.budget.enter(self.chain + (shown,))
            except Refused as exc:  # too deep, or too many files
                raise self.error(f"include {prefix!r}: {exc.message}", path, "file",
                                 hint=exc.hint) from None
            try:
                sub_text = read_model_text(target, self.budget)
            except Refused as exc:  # not a regular file, or too large: refused unread
                raise self.error(f"include {prefix!r}: {rel!r} {exc.message}", path, "file",
                                 hint=exc.hint) from None
            except (OSError, UnicodeDecodeError) as exc:
                raise self.error(f"include {prefix!r}: cannot read {rel!r}: "
                                 f"{getattr(exc, 'strerror', None) or exc}", path, "file",
                                 hint="the path is relative to the including file") from None
            sub = _Loader(sub_text, shown, target.parent, self.stack + (str(target),),
                          self.budget, self.chain + (shown,))
            subgraph = sub.load()
            raw_shared = spec.get("shared", [])
            shared = [] if raw_shared == [] else self.names_value(
                raw_shared, path, "shared", f"include {prefix!r} shared")
            for s in shared:
                if s not in subgraph.parameters:
                    raise self.error(f"include {prefix!r}: shared parameter {s!r} is not "
                                     f"declared in {rel!r}", path, "shared",
                                     hint=suggest(s, subgraph.parameters,
                                                  what="its parameters", shown=_SHOWN))
                mine = g.parameters.get(s)
                theirs = subgraph.parameters[s].unit
                if (mine is not None and mine.unit and theirs
                        and not same_dimension(mine.unit, theirs)):
                    raise self.error(f"include {prefix!r}: shared parameter {s!r} is "
                                     f"{dimension(mine.unit)} here, but "
                                     f"{dimension(theirs)} in {rel!r}", path, "shared",
                                     cls=UnitError, hint="a shared parameter is one quantity: "
                                                         "declare it in units of one dimension")
                if mine is not None and mine.value is not None:
                    subgraph.set_value(s, mine.value)
            overrides = spec.get("set", {})
            if not isinstance(overrides, dict):
                raise self.error(f"include {prefix!r}: set must be a table of values", path,
                                 "set")
            for pname, value in overrides.items():
                if pname not in subgraph.parameters:
                    raise self.error(f"include {prefix!r}: set names unknown parameter "
                                     f"{pname!r} of {rel!r}", path, "set",
                                     hint=suggest(pname, subgraph.parameters,
                                                  what="its parameters", shown=_SHOWN))
                try:
                    subgraph.set_value(pname, value, where=f"include {prefix!r} set {pname}")
                except ModelError as exc:
                    raise self.rewrap(exc, path + ("set",), pname) from exc
            try:
                g.include(subgraph, prefix, shared=shared)
            except ModelError as exc:
                raise self.rewrap(exc, path) from exc

    # -- nodes ------------------------------------------------------------------------
    def first_pass(self, g: Graph, nodes: Mapping[str, Any]) -> dict:
        """Check every node's type and keys and collect the state and input names."""
        specs: dict[str, tuple[NodeFileType, dict, list[str]]] = {}
        owner: dict[str, str] = {}
        for name, table in nodes.items():
            path = ("nodes", name)
            if not isinstance(table, dict):
                raise self.error(f"node {name!r} must be a table ([nodes.{name}])", ("nodes",),
                                 name)
            if "type" not in table:
                raise self.error(f"node {name!r} has no 'type'", path,
                                 hint="valid types: " + ", ".join(NODE_TYPES))
            tname = table["type"]
            if not isinstance(tname, str) or tname not in NODE_TYPES:
                hint = suggest(str(tname), NODE_TYPES, what="valid types", shown=_SHOWN)
                if not hint.startswith("valid"):
                    hint += "; valid types: " + ", ".join(NODE_TYPES)
                raise self.error(f"node {name!r}: unknown node type {tname!r}", path, "type",
                                 hint=hint, cls=UnknownNodeTypeError)
            typ = NODE_TYPES[tname]
            self.check_keys(table, typ.valid_keys, path, f"node {name!r} (type {tname!r})")
            coef_keys = [k for k in table if k in typ.coefficient]  # in file order
            if len(coef_keys) > 1:
                raise self.error(f"node {name!r}: {' and '.join(map(repr, coef_keys))} give the "
                                 "same coefficient twice", path, coef_keys[1])
            for req in typ.required:
                present = bool(coef_keys) if req in typ.coefficient else req in table
                if not present:
                    alias = (" (or " + " or ".join(typ.coefficient[1:]) + ")"
                             if req in typ.coefficient and len(typ.coefficient) > 1 else "")
                    raise self.error(f"node {name!r} (type {tname!r}) needs the key "
                                     f"{req!r}{alias}", path, hint=typ.doc)
            assert typ.cls is not None, "NODE_TYPES holds registered types only"
            if issubclass(typ.cls, Spring):
                given = [k for k in ("stiffness", "K", "compliance") if k in table]
                if len(given) != 1:
                    raise self.error(f"node {name!r} (spring) needs exactly one of stiffness "
                                     f"(or K) and compliance, got {given or 'none'}", path,
                                     given[1] if len(given) > 1 else None)
            variables = self.variable_names(name, tname, typ, table, coef_keys)
            for v in variables:
                if v in owner:
                    raise self.error(f"node {name!r}: variable {v!r} is already defined by node "
                                     f"{owner[v]!r}", path, _var_key(typ))
                if v in g.parameters:
                    raise self.error(f"node {name!r}: variable {v!r} is also declared as a "
                                     "parameter", path, _var_key(typ),
                                     hint="a state or input name must differ from every "
                                          "parameter name")
                owner[v] = name
            specs[name] = (typ, table, variables)
        return specs

    def variable_names(self, name, tname, typ, table, coef_keys) -> list[str]:
        path = ("nodes", name)
        if issubclass(typ.cls, (Port, Static, NonlinearStatic, Connection)):
            return []
        if issubclass(typ.cls, Storage):
            if "state" in table:
                return self.names_value(table["state"], path, "state", f"node {name!r} state")
            raw = table.get(coef_keys[0]) if coef_keys else next(
                (table[k] for k in ("stiffness", "K", "compliance") if k in table), None)
            n = len(raw) if isinstance(raw, list) else 1
            return [f"x_{name}"] if n == 1 else [f"x_{name}_{i + 1}" for i in range(n)]
        # sources
        if "input" in table:
            return self.names_value(table["input"], path, "input", f"node {name!r} input")
        dim = self.dim(table, path, name)
        return [name] if dim is None or dim == 1 else [f"{name}_{i + 1}" for i in range(dim)]

    def dim(self, table, path, name) -> int | None:
        if "dim" not in table:
            return None
        d = table["dim"]
        if isinstance(d, bool) or not isinstance(d, int) or d < 1:
            raise self.error(f"node {name!r}: dim must be a positive integer, not {d!r}", path,
                             "dim")
        return d

    def build_node(self, name: str, typ: NodeFileType, table: dict, variables: list[str]) -> Node:
        path = ("nodes", name)
        opts: dict[str, Any] = {}
        desc = table.get("description", "")
        opts["description"] = self.text_value(desc, path, "description",
                                              f"node {name!r} description")
        coef = None
        coef_key = next((k for k in typ.coefficient if k in table), None)
        cls = typ.cls
        assert cls is not None, "NODE_TYPES holds registered types only"
        if issubclass(cls, Storage):
            opts["state"] = variables
            if "time_varying" in table:
                tv = table["time_varying"]
                if tv not in _READINGS:
                    raise self.error(f"node {name!r}: time_varying is the reading of a "
                                     f"coefficient that changes in time, not {tv!r}", path,
                                     "time_varying",
                                     hint="use \"state\", \"momentum\" or \"energy\"; to make "
                                          "a coefficient vary, declare its parameter with "
                                          "time_varying = true")
                opts["time_varying"] = tv
            if "latex" in table:
                opts["latex"] = self.names_value(table["latex"], path, "latex",
                                                 f"node {name!r} latex")
            if "kind" in typ.keys:
                opts["kind"] = self.text_value(table["kind"], path, "kind",
                                               f"node {name!r} kind")
            if issubclass(cls, Spring):
                if "compliance" in table:
                    opts["compliance"] = self.matrix(table["compliance"], path, "compliance",
                                                     f"node {name!r} compliance", diagonal=True)
                else:
                    key = "stiffness" if "stiffness" in table else "K"
                    opts["stiffness"] = self.matrix(table[key], path, key,
                                                    f"node {name!r} stiffness", diagonal=True)
            else:
                coef = self.matrix(table[coef_key], path, coef_key,
                                   f"node {name!r} coefficient", diagonal=True)
        elif issubclass(cls, (Static,)):
            coef = self.matrix(table[coef_key], path, coef_key, f"node {name!r} coefficient",
                               diagonal=True)
            d = self.dim(table, path, name)
            if d is not None:
                opts["dim"] = d
        elif issubclass(cls, (CoulombFriction, QuadraticDrag)):
            coef = self.expression(table[coef_key], path, coef_key,
                                   f"node {name!r} coefficient")
            if sp.Symbol("v") in coef.free_symbols:
                # these blocks write their argument as the symbol v
                raise self.error(f"node {name!r}: its coefficient may not use a name 'v'",
                                 path, coef_key, hint="rename it, or write the block as "
                                                      "type = \"nonlinear\" with input = ...")
        elif issubclass(cls, NonlinearStatic):
            var = table.get("input", "v")
            var = self.text_value(var, path, "input", f"node {name!r} input")
            if var in self.symbols:
                raise self.error(f"node {name!r}: input name {var!r} is also a parameter, state "
                                 "or input of the model", path, "input" if "input" in table
                                 else "function",
                                 hint="choose another name for the function's argument, e.g. "
                                      "input = \"v_in\"")
            opts["input"] = var
            try:
                placeholder = {var: sp.Symbol(var)}
            except Exception:  # pragma: no cover - sympy accepts any text
                placeholder = {}
            coef = self.expression(table["function"], path, "function",
                                   f"node {name!r} function", extra=placeholder)
        elif issubclass(cls, Connection):
            coef = self.matrix(table[coef_key], path, coef_key, f"node {name!r} gain",
                               diagonal=False)
            if "gyrator" in typ.keys and "gyrator" in table:
                gy = table["gyrator"]
                if not isinstance(gy, bool):
                    raise self.error(f"node {name!r}: gyrator must be true or false, not {gy!r}",
                                     path, "gyrator")
                opts["gyrator"] = gy
        elif issubclass(cls, (EffortSource, FlowSource)):
            opts["input"] = variables
        elif issubclass(cls, Port):
            d = self.dim(table, path, name)
            if d is not None:
                opts["dim"] = d
        try:
            return typ.build(name, coef, opts)
        except ModelError as exc:
            raise self.rewrap(exc, path, coef_key) from exc

    # -- expressions ------------------------------------------------------------------
    def expression(self, value: Any, path: tuple[str, ...], key: str | None, what: str, *,
                   extra: Mapping[str, sp.Basic] | None = None, index=None) -> sp.Basic:
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise self.error(f"{what}: expected a number or an expression text, not "
                             f"{type(value).__name__} {value!r}", path, key, index=index)
        if isinstance(value, (int, float)):
            if (not math.isfinite(value) if isinstance(value, float)
                    else abs(value) > sys.float_info.max):
                raise self.error(f"{what}: {value!r} is not a finite number", path, key,
                                 index=index)
            return sp.Integer(value) if isinstance(value, int) else sp.Float(value)
        symbols = dict(self.symbols)
        if extra:
            symbols.update(extra)
        try:
            expr = parse_expression(value, symbols=symbols, allow_unknown=False)
        except ExpressionError as exc:
            if _QUANTITY.match(value):
                return sp.Float(self.quantity(value, path, key, what, index))
            raise self.expression_error(exc, value, path, key, what, symbols, index) from None
        for f in expr.atoms(sp.core.function.AppliedUndef):
            fname = f.func.__name__
            if fname.replace("__", ".") not in self.tv_names_of(symbols):
                line, col = self.value_position(value, path, key, index,
                                                value.find(fname.split("__")[-1]) + 1)
                raise self.error(f"{what}: unknown time-varying quantity {fname}(t) in "
                                 f"{value!r}", hint="declare it under [parameters] with "
                                                    "time_varying = true", line=line,
                                 column=col)
        return expr

    def tv_names_of(self, symbols: Mapping[str, sp.Basic]) -> set[str]:
        return {n for n, s in symbols.items()
                if isinstance(s, sp.core.function.AppliedUndef)}

    def quantity(self, value: str, path, key, what, index) -> float:
        try:
            return to_si(value, where=what)
        except ModelError as exc:
            line, col = self.value_position(value, path, key, index, 1)
            raise self.error(exc.message, hint=exc.hint, cls=type(exc), line=line,
                             column=col) from None

    def value_position(self, value: str, path, key, index, offset: int):
        line, col = self.loc.locate(path, key, index)
        hit = self.loc.find_literal(value, line)
        if hit:
            lead = len(value) - len(value.lstrip())
            return hit[0], hit[1] + lead + max(offset, 1) - 1
        return line, col

    def expression_error(self, exc: ExpressionError, value: str, path, key, what, symbols,
                         index) -> ModelFileError:
        m = re.search(r"at column (\d+)", exc.message)
        offset = int(m.group(1)) if m else 1
        line, col = self.value_position(value, path, key, index, offset)
        unknown = re.search(r"unknown name '([^']+)'", exc.message)
        if unknown:
            bad = unknown.group(1)
            cands = [k for k in symbols if k != "t"]
            near = suggest(bad, cands, what="known names", shown=_SHOWN)
            hint = (near + " Or declare it under [parameters]" if near.startswith("did")
                    else "declare it under [parameters]; " + near)
            return self.error(f"{what}: unknown name {bad!r} in {value!r}", hint=hint,
                              cls=ExpressionError, line=line, column=col)
        text = exc.message
        return self.error(f"{what}: {text}", hint=exc.hint, cls=ExpressionError, line=line,
                          column=col)

    def matrix(self, value: Any, path, key, what, *, diagonal: bool):
        """A scalar expression, an array of rows, or (for stores and static blocks) a flat
        array meaning the diagonal."""
        if not isinstance(value, list):
            return self.expression(value, path, key, what)
        if not value:
            raise self.error(f"{what}: empty array", path, key)
        if all(isinstance(r, list) for r in value):
            lengths = [len(r) for r in value]
            if len(set(lengths)) > 1 or 0 in lengths:
                raise self.error(f"{what}: matrix rows have different lengths {lengths}", path,
                                 key, hint="every row of a matrix has the same number of "
                                           "entries")
            return sp.Matrix([[self.expression(v, path, key, what) for v in r] for r in value])
        if any(isinstance(r, list) for r in value):
            raise self.error(f"{what}: mixes rows and scalars", path, key,
                             hint="a matrix is an array of rows: [[a, b], [c, d]]")
        if not diagonal:
            raise self.error(f"{what}: a flat array is ambiguous for a gain", path, key,
                             hint="write a matrix as an array of rows: [[a, b]] for a row, "
                                  "[[a], [b]] for a column")
        return sp.diag(*[self.expression(v, path, key, what) for v in value])

    # -- sections and joins -----------------------------------------------------------
    def entries(self, value: Any, key: str) -> list[dict]:
        if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
            raise self.error(f"{key!r} must be an array of tables ([[{key}]])", (), key)
        return value

    def sections(self, g: Graph, value: Any) -> None:
        for i, entry in enumerate(self.entries(value, "sections")):
            path = ("sections",)
            self.check_keys(entry, _SECTION_KEYS, path, f"section {i + 1}", index=i)
            pairs: list[tuple[str, str, str | None, str, str]]
            if "chain" in entry:
                if {"from", "to", "name"} & set(entry):
                    raise self.error(f"section {i + 1}: chain replaces from/to and takes no "
                                     "name", path, "chain", index=i)
                ends = entry["chain"]
                if (not isinstance(ends, list) or len(ends) < 2
                        or not all(isinstance(e, str) for e in ends)):
                    raise self.error(f"section {i + 1}: chain must be an array of at least two "
                                     "node names", path, "chain", index=i)
                pairs = [(a, b, None, "chain", "chain") for a, b in zip(ends, ends[1:])]
            else:
                for req in ("from", "to"):
                    if req not in entry:
                        raise self.error(f"section {i + 1} has no {req!r}", path, index=i,
                                         hint="a section is from = \"A\", to = \"B\" (positive "
                                              "power from A to B), optionally name = \"...\"")
                a = self.text_value(entry["from"], path, "from", f"section {i + 1} from", i)
                b = self.text_value(entry["to"], path, "to", f"section {i + 1} to", i)
                name = entry.get("name")
                if name is not None:
                    name = self.text_value(name, path, "name", f"section {i + 1} name", i)
                pairs = [(a, b, name, "from", "to")]
            for a, b, name, ka, kb in pairs:
                for end, k in ((a, ka), (b, kb)):
                    if end not in g:
                        line, col = self.loc.locate(path, k, i)
                        hit = self.loc.find_literal(end, line)
                        if hit:
                            line, col = hit[0], hit[1] - 1
                        raise self.error(f"section {i + 1} names unknown node {end!r}",
                                         hint=suggest(end, g.nx.nodes, what="nodes", shown=_SHOWN),
                                         cls=DanglingSectionError, line=line, column=col)
                try:
                    g.connect(a, b, name=name)
                except ModelError as exc:
                    raise self.rewrap(exc, path, None, index=i) from exc

    def joins(self, g: Graph, value: Any) -> None:
        for i, entry in enumerate(self.entries(value, "joins")):
            path = ("joins",)
            self.check_keys(entry, _JOIN_KEYS, path, f"join {i + 1}", index=i)
            for req in ("a", "b"):
                if req not in entry:
                    raise self.error(f"join {i + 1} has no {req!r}", path, index=i,
                                     hint='a join is a = "inc1.port", b = "inc2.port"')
            a = self.text_value(entry["a"], path, "a", f"join {i + 1} a", i)
            b = self.text_value(entry["b"], path, "b", f"join {i + 1} b", i)
            for end, k in ((a, "a"), (b, "b")):
                if end not in g:
                    ports = [blk.name for blk in g.blocks if blk.role == "port"]
                    raise self.error(f"join {i + 1} names unknown port {end!r}", path, k,
                                     index=i, hint=suggest(end, ports, what="ports", shown=_SHOWN),
                                     cls=DanglingSectionError)
            name = entry.get("name")
            if name is not None:
                name = self.text_value(name, path, "name", f"join {i + 1} name", i)
            try:
                g.join(a, b, name=name)
            except ModelError as exc:
                raise self.rewrap(exc, path, None, index=i) from exc


def _var_key(typ: NodeFileType) -> str:
    assert typ.cls is not None, "NODE_TYPES holds registered types only"
    return "state" if issubclass(typ.cls, Storage) else "input"


def _display_path(target: pathlib.Path, including: str, rel: str) -> str:
    """How messages name an included file: as seen from where the including file is named."""
    if including.startswith("<") or pathlib.Path(rel).is_absolute():
        return str(target) if pathlib.Path(rel).is_absolute() else rel
    return str(pathlib.Path(including).parent / rel)


# ----------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------

#: how to write the first node of a model file (the hint of a file that has none)
NO_NODES_HINT = ("add a [nodes.NAME] table with a type, e.g. [nodes.R] with type = "
                 "\"resistor\"; docs/model-files.md has the format")


def loads_model(text: str, *, source: str = "<string>") -> Graph:
    """Read a model from TOML ``text`` into a :class:`pog.Graph`.

    ``source`` names the text in error messages (``source:line:column: ...``); files named by
    ``[include.*]`` are found relative to the folder of ``source`` (the current folder when
    ``source`` is ``"<string>"``).

    Raises
    ------
    ModelFileError
        On any mistake in the text (syntax, unknown type or key, missing key, bad expression
        or unit, unknown name or node), with the position where it was found; also when the
        text defines nothing (an empty file, or one of comments or ``[model]`` only).
    """
    if not isinstance(text, str):
        raise ModelFileError(f"model text must be a str, not {type(text).__name__}",
                             file=source)
    base = pathlib.Path.cwd() if source.startswith("<") else \
        pathlib.Path(source).resolve().parent
    stack = () if source.startswith("<") else (str(pathlib.Path(source).resolve()),)
    graph = _Loader(text, source, base, stack).load()
    if not (graph.blocks or graph.parameters or graph.outputs):  # empty, or comments only
        raise ModelFileError("the model file defines no nodes and no parameters", file=source,
                             hint=NO_NODES_HINT)
    return graph


def load_model(path: str | pathlib.Path) -> Graph:
    """Read the model file at ``path`` (TOML) into a :class:`pog.Graph`.

    The graph's name is ``[model] name`` (default: the file's stem). See
    :func:`loads_model` for the errors raised.
    """
    p = pathlib.Path(path)
    try:
        text = read_model_text(p)
    except Refused as exc:  # not a regular file, or too large: refused before reading
        raise ModelFileError(f"the model file {exc.message}", file=str(path),
                             hint=exc.hint) from None
    except FileNotFoundError:
        raise ModelFileError("no such model file", file=str(path),
                             hint="give the path of a .toml model file, or the name of a "
                                  "shipped example (pog examples)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"cannot read the model file: "
                             f"{getattr(exc, 'strerror', None) or exc}", file=str(path)) from None
    return loads_model(text, source=str(path))
