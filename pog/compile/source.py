"""Finding a compiled model by its source, before any symbolic work.

The structure key of :mod:`pog.compile.spec` hashes the derived system, so finding the
code of a model that way costs its derivation and reduction. A :class:`ModelSource` (a
graph, the function that derives it and the recipe of that function) and a
:class:`~pog.blocks.ClosedLoop` around one have a *source key* instead, computed from the
graph's structure (:meth:`pog.Graph.fingerprint`), the recipe, the building function's
code, the control blocks' structure and pog's code version, and the numbers of a run
(parameter values, the blocks' run-time values, the schedules' times and values) apart.

:func:`compile_model` keeps, beside the cache entry, a record ``<source key>.source.json``
naming the entry's structure key. On a hit the compiled model is rebuilt from the entry
and the numbers alone: no derivation. A record is written only after a full build whose
numbers, taken the cheap way, equal those of the derivation, so a way of taking them that
disagrees with the derivation is never used.
"""

from __future__ import annotations

import functools
import inspect
import json
import pathlib
from typing import Any, Callable, Mapping, cast

from ..graph import Graph, Source, symbol_for
from ..graph.fingerprint import digest, file_digest
from ..io import atomic_write

__all__ = ["ModelSource", "source_numbers", "read_source_record", "write_source_record"]

#: the layout of ``<source key>.source.json``
SOURCE_FORMAT = 1


class ModelSource:
    """A model before its derivation: ``graph``, ``build`` (graph → :class:`pog.Model`,
    default :func:`pog.derive`; a reduction goes in here) and ``recipe``, everything else
    ``build`` depends on that changes the model's structure (the elements reduced, the
    states kept, a variant's name). ``values`` gives the values of parameters the graph
    does not declare (those its expressions name only implicitly).

    Usable where a plant model is (:class:`~pog.blocks.ClosedLoop` reads its ``name``,
    ``parameters``, ``inputs`` and ``symbols`` from the graph; any other attribute, ``A``,
    ``states``, is the derived model's, derived when first asked) and by
    :func:`~pog.compile.compile_model`, which derives it (:meth:`model`) only on a miss.
    ``build`` must be deterministic in the graph and ``recipe``: a reduction that chooses
    its states by parameter values (``reduce_rigid`` without ``keep``) must name them in
    ``keep`` or put the values that decide into ``recipe``.
    """

    def __init__(self, graph: Graph, build: Callable[[Graph], Any] | None = None, *,
                 recipe: Any = (), name: str | None = None,
                 values: Mapping[str, float] | None = None):
        self.graph = graph
        self.build = build
        self.recipe = recipe
        self.name = name or graph.name
        self.values = {k: float(v) for k, v in (values or {}).items()}
        self._model: Any = None
        self._parameters: dict | None = None

    @property
    def parameters(self) -> dict:
        """The graph's parameters by name: the declared ones and, as :func:`pog.derive`
        adds them, every other symbol its blocks' coefficients name (symbolic, or
        time-varying when applied to ``t``)."""
        if self._parameters is None:
            self._parameters = _parameters(self.graph)
        return self._parameters

    @property
    def inputs(self) -> list:
        """The input symbols, in the order :func:`pog.derive` gives them (sources in the
        order they were added)."""
        return [symbol_for(s) for b in self.graph.blocks if b.role == "source"
                for s in cast(Source, b).inputs]

    @property
    def symbols(self) -> dict:
        """Input symbol → display name."""
        return {symbol_for(s): s for b in self.graph.blocks if b.role == "source"
                for s in cast(Source, b).inputs}

    def __getattr__(self, name: str) -> Any:
        # anything else is the derived model's (L, A, states, ...): derived when first asked
        if name.startswith("_") or name in ("graph", "build", "recipe", "values"):
            raise AttributeError(name)
        return getattr(self.model(), name)

    def model(self) -> Any:
        """The derived model (built once)."""
        if self._model is None:
            if self.build is None:
                from ..symbolic import derive
                self._model = derive(self.graph)
            else:
                self._model = self.build(self.graph)
        return self._model

    def source_key(self) -> str:
        """The digest of the graph's structure, the recipe, the name and the code of
        ``build`` (its module's file): no derivation."""
        code = None
        if self.build is not None:
            fn = self.build
            while isinstance(fn, functools.partial):
                fn = fn.func
            path = inspect.getsourcefile(inspect.unwrap(fn))
            code = file_digest(path) if path else None
            if code is None:
                raise TypeError(f"ModelSource {self.name!r}: the code of {fn!r} cannot be read")
        return digest("model source", self.graph.fingerprint(), self.name, self.recipe, code)

    def numeric_context(self) -> dict:
        """The numbers of a run: the parameters' values by name (the graph's, then
        ``values`` for the names it does not declare)."""
        params: dict[str, float | None] = {k: v for k, v in self.values.items()
                                           if k not in self.graph.parameters}
        params.update({k: p.value for k, p in self.graph.parameters.items()})
        return {"parameters": params, "runtime": {}, "schedules": []}

    def compile_source(self) -> tuple[str, dict]:
        """``(source key, numbers)`` for :func:`~pog.compile.compile_model`, after the
        checks :func:`pog.derive` makes of the graph and its values
        (:func:`pog.symbolic.check_graph`): a hit, which derives nothing, must not let a
        value through that the derivation refuses."""
        from ..symbolic import check_graph

        check_graph(self.graph)
        return self.source_key(), self.numeric_context()


def _parameters(graph: Graph) -> dict:
    import sympy as sp

    from ..expr import TIME
    from ..graph import Parameter

    params = dict(graph.parameters)
    declared = {p.symbol for p in params.values()} | {symbol_for(p.name) for p in params.values()}
    skip = {TIME} | declared
    used: set = set()
    for b in graph.blocks:
        skip.update(symbol_for(v) for v in b.variable_names())
        if b.role == "source":
            skip.update(symbol_for(v) for v in cast(Source, b).inputs)
        for v in vars(b).values():
            if isinstance(v, (sp.Basic, sp.MatrixBase)):
                used |= v.free_symbols
                used |= v.atoms(sp.core.function.AppliedUndef)
    for s in sorted(used - skip, key=str):
        if isinstance(s, sp.core.function.AppliedUndef):
            name = s.func.__name__.replace("__", ".")
            params.setdefault(name, Parameter(name, None, "", "", True))
        elif isinstance(s, sp.Symbol):
            name = s.name.replace("__", ".")
            params.setdefault(name, Parameter(name))
    return params


def _record_path(root: pathlib.Path, source_key: str) -> pathlib.Path:
    return pathlib.Path(root) / f"{source_key}.source.json"


def read_source_record(root: pathlib.Path, source_key: str) -> dict | None:
    """The record of ``source_key`` (``key``: the structure key, ``n``: the states), or
    ``None`` when there is none or it is not of this layout."""
    try:
        rec = json.loads(_record_path(root, source_key).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(rec, dict) and rec.get("format") == SOURCE_FORMAT
            and isinstance(rec.get("key"), str) and isinstance(rec.get("n"), int)):
        return None
    return rec


def write_source_record(root: pathlib.Path, source_key: str, key: str, n: int) -> None:
    atomic_write(_record_path(root, source_key),
                 json.dumps({"format": SOURCE_FORMAT, "key": key, "n": n}))


def source_numbers(meta: Mapping[str, Any], numbers: Mapping[str, Any]) -> dict | None:
    """The numeric entries of the metadata ``meta`` (``parameter_defaults``,
    ``runtime_defaults``, ``discrete``) from the ``numbers`` of a source
    (:meth:`ModelSource.numeric_context`); ``None`` when they do not fit its structure."""
    params = numbers["parameters"]
    runtime = numbers["runtime"]
    names = list(meta["runtime_names"])
    index = {k: i for i, k in enumerate(names)}
    if any(k not in index for k in runtime):
        return None
    cached = meta["discrete"]
    queue: dict[str, list] = {}
    for name, times, sets in numbers["schedules"]:
        queue.setdefault(name, []).append((times, sets))
    schedules = []
    for s in cached["schedules"]:
        pending = queue.get(s["name"])
        if not pending:
            return None
        times, sets = pending.pop(0)
        if any(k not in index for st in sets for k in st):
            return None
        schedules.append(dict(name=s["name"], times=[float(t) for t in times],
                              sets=[{str(index[k]): float(v) for k, v in st.items()}
                                    for st in sets]))
    if any(queue.values()):
        return None
    init = {index[k]: float(v) for k, v in runtime.items()}
    if sorted(init) != sorted(int(k) for k in cached["discrete_init"]):
        return None
    return dict(parameter_defaults=[params.get(k) for k in meta["parameter_names"]],
                runtime_defaults=[float(runtime.get(k, 0.0)) for k in names],
                discrete=dict(discrete_events=cached["discrete_events"], schedules=schedules,
                              discrete_init={str(k): init[k] for k in sorted(init)}))


def same_numbers(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two sets of metadata numbers (:func:`source_numbers`) are equal."""
    keys = ("parameter_defaults", "runtime_defaults", "discrete")
    return all(json.dumps(a[k], sort_keys=True) == json.dumps(b[k], sort_keys=True)
               for k in keys)
