"""The power-oriented graph: blocks joined by power sections, on networkx, validated before
any algebra.

A :class:`Graph` holds blocks (the nodes, :mod:`pog.graph.nodes`) and power sections (the
edges). A section ``a → b`` carries two power variables, one sent by each end; their
product is the power flowing from ``a`` to ``b`` (positive in the section's orientation, W).
Graphs are built with :meth:`Graph.add`, :meth:`Graph.connect` and :meth:`Graph.chain`,
composed with :meth:`Graph.include` and :meth:`Graph.join`, and checked by
:meth:`Graph.validate`.

Structure only lives here: numbers are parameters (:class:`Parameter`), and the algebra is
done by :func:`pog.derive`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping, cast

import networkx as nx
import sympy as sp

from ..errors import (AlgebraicLoopError, CoefficientError, DanglingSectionError,
                      DependentStatesError, DimensionError, DoubleConnectionError, DuplicateNameError, ModelError,
                      OpenPortError, OrientationError, ParameterError)
from ..expr import TIME, parse_expression
from ..names import SCOPE, check_name, suggest
from ..units import parse_quantity, unit_factor
from .nodes import EFFORT, FLOW, Connection, Node, Source, Storage

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Graph", "Section", "Parameter", "symbol_for"]


def symbol_for(name: str) -> sp.Symbol:
    """The sympy symbol of a (possibly scoped) name: ``em2.I_q`` → ``Symbol('em2__I_q')``.

    Dots cannot appear in text that ``sympy.sympify`` parses, so scopes are joined by a
    double underscore in symbols; the display name keeps the dot.
    """
    return sp.Symbol(name.replace(".", SCOPE))



# ----------------------------------------------------------------------------------------
# Parameters and sections
# ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A named model parameter: its symbol, SI value (or ``None`` to stay symbolic), the unit
    it was written in, and a description. A time-varying parameter appears in expressions as
    ``name(t)``. ``latex`` is its own LaTeX (``""``: by the name mapping of
    :mod:`pog.export.latexnames`)."""

    name: str
    value: float | None = None
    unit: str = ""
    description: str = ""
    time_varying: bool = False
    latex: str = ""

    @property
    def symbol(self) -> sp.Basic:
        if self.time_varying:
            return sp.Function(self.name.replace(".", SCOPE))(TIME)
        return symbol_for(self.name)


@dataclasses.dataclass(frozen=True)
class Section:
    """A power section ``src → dst`` (positive power from ``src`` to ``dst``)."""

    name: str
    src: str
    dst: str

def _subs(expr: sp.Basic, mapping: Mapping[sp.Basic, sp.Basic]) -> sp.Basic:
    return expr.xreplace(dict(mapping)) if mapping else expr


# ----------------------------------------------------------------------------------------
# The graph
# ----------------------------------------------------------------------------------------


class Graph:
    """A power-oriented graph.

    The networkx graph is :attr:`nx` (a ``DiGraph``: node attribute ``block``, edge attribute
    ``section``), available to users who want graph algorithms; change the graph through
    the methods here so that it stays valid.
    """

    def __init__(self, name: str = "model", *, description: str = ""):
        self.name = name
        self.description = description
        self.nx = nx.DiGraph()
        self.parameters: dict[str, Parameter] = {}
        self.outputs: dict[str, sp.Basic] = {}
        self._var_owner: dict[str, str] = {}
        self._section_names: set[str] = set()

    # -- parameters -------------------------------------------------------------------
    def parameter(self, name: str, value: Any = None, *, unit: str | None = None,
                  description: str = "", time_varying: bool = False,
                  replace: bool = False, latex: str = "") -> sp.Basic:
        """Declare a parameter and return its symbol.

        ``value`` is a number in SI, a text with a unit (``"32.68 uH"``, converted to SI
        here, once), or ``None`` to keep it symbolic. ``unit`` names the unit of a bare
        numeric ``value`` and declares the parameter's dimension (``"1"``: dimensionless);
        a text with a unit must then have that dimension (``value="1306 rpm",
        unit="rad/s"``). Without ``unit``, the unit of the text declares it. Later values
        with a unit (:meth:`set_value`) are checked against it. ``latex`` is how a paper
        writes it (``r"\\omega_c"``), in place of the name mapping of
        :mod:`pog.export.latexnames`.

        Raises :class:`~pog.errors.UnitError` if a unit is unknown or of another dimension.
        """
        check_name(name, "parameter")
        if name in self.parameters and not replace:
            raise DuplicateNameError(f"parameter {name!r} is declared twice", where=name,
                                     hint="pass replace=True to change its value")
        where = f"parameter {name!r}"
        si, written = _parse_value(value, unit, where, name=name)
        if not isinstance(latex, str):
            raise ParameterError(f"{where}: latex must be a text, not {latex!r}", where=name)
        p = Parameter(name, si, written, description, bool(time_varying), latex)
        self.parameters[name] = p
        return p.symbol

    def set_value(self, name: str, value: Any, *, where: str | None = None) -> None:
        """Change the numeric value of a declared parameter (SI, or a text with a unit).

        A text's unit must have the dimension of the parameter's declared unit (a
        parameter declared without a unit takes any): else a :class:`~pog.errors.UnitError`
        naming both dimensions. ``where`` (default ``"parameter 'NAME'"``) says where the
        value comes from in that error, e.g. ``"--set R_a"``."""
        if name not in self.parameters:
            raise ParameterError(f"unknown parameter {name!r}", where=name,
                                 hint=suggest(name, self.parameters, shown=10,
                                              empty="the graph is empty"))
        declared = self.parameters[name].unit
        si, written = _parse_value(value, None, where or f"parameter {name!r}",
                                   declared=declared or None, name=name)
        # the declared unit stays: it is the dimension later values are checked against
        self.parameters[name] = dataclasses.replace(self.parameters[name], value=si,
                                                    unit=declared or written)

    # -- blocks and sections ----------------------------------------------------------
    def add(self, *nodes: Node) -> Node:
        """Add blocks; returns the last one."""
        if not nodes:
            raise ModelError("add() needs at least one block")
        for node in nodes:
            if not isinstance(node, Node):
                raise ModelError(f"add() takes pog blocks, got {node!r}",
                                 hint="e.g. pog.Inertia('J1', 'J_1')")
            if node.name in self.nx:
                raise DuplicateNameError(f"node {node.name!r} already exists in graph "
                                         f"{self.name!r}", where=node.name)
            for v in node.variable_names():
                if v in self._var_owner:
                    raise DuplicateNameError(
                        f"variable {v!r} of node {node.name!r} is already defined by node "
                        f"{self._var_owner[v]!r}", where=node.name)
                if v in self.parameters:
                    raise DuplicateNameError(f"variable {v!r} of node {node.name!r} is also a "
                                             "parameter", where=node.name)
            for v in node.variable_names():
                self._var_owner[v] = node.name
            self.nx.add_node(node.name, block=node)
        return nodes[-1]

    def connect(self, src: str | Node, dst: str | Node, *, name: str | None = None) -> Section:
        """Add the power section ``src → dst`` (positive power flows from ``src`` to ``dst``)."""
        a = src.name if isinstance(src, Node) else src
        b = dst.name if isinstance(dst, Node) else dst
        for end in (a, b):
            if end not in self.nx:
                raise DanglingSectionError(
                    f"section {a!r} → {b!r}: node {end!r} does not exist",
                    where=str(end), hint=suggest(end, self.nx.nodes, shown=10,
                                                 empty="the graph is empty"))
        if a == b:
            raise DoubleConnectionError(f"section {a!r} → {b!r} joins a node to itself",
                                        where=a)
        if self.nx.has_edge(a, b) or self.nx.has_edge(b, a):
            raise DoubleConnectionError(
                f"nodes {a!r} and {b!r} are already joined by a section", where=f"{a}->{b}",
                hint="for two parallel paths, put the second through its own block")
        sname = name or f"{a}->{b}"
        if sname in self._section_names:
            raise DuplicateNameError(f"section name {sname!r} is used twice", where=sname)
        for end in (a, b):
            block = self.block(end)
            if block.max_sections is not None and self.nx.degree(end) >= block.max_sections:
                raise DoubleConnectionError(
                    f"{block.role} {end!r} already has its section; it takes exactly "
                    f"{block.max_sections}", where=end,
                    hint="a port is one open section, joined to one other port; "
                         "branch inside the graph (several sections may leave a block)")
        section = Section(sname, a, b)
        self.nx.add_edge(a, b, section=section)
        self._section_names.add(sname)
        return section

    def chain(self, *names: str | Node) -> list[Section]:
        """Connect ``names[0] → names[1] → …`` (each pair a section)."""
        return [self.connect(a, b) for a, b in zip(names, names[1:])]

    def parallel(self, a: str | Node, b: str | Node, *blocks: Node | str) -> list[Section]:
        """Put ``blocks`` in parallel between ``a`` and ``b``: ``a → block → b`` for each
        (blocks not yet in the graph are added). Each block then receives the relative
        variable of ``a`` and ``b``, and ``a`` and ``b`` receive the sum of what the blocks
        send: a spring and a damper so placed are a Kelvin–Voigt element, whose force is
        ``F = F_K + d (v_a − v_b)`` with ``K⁻¹ Ḟ_K = v_a − v_b``.

        ``a`` may be a source (a tyre between a road-velocity input and the wheel)."""
        if len(blocks) < 1:
            raise ModelError("parallel() needs at least one block between its two ends",
                             hint="e.g. g.parallel('road', 'wheel', pog.Spring('K', 'k_t'), "
                                  "pog.Damper('d', 'c_t'))")
        sections: list[Section] = []
        for block in blocks:
            if isinstance(block, Node) and block.name not in self.nx:
                self.add(block)
            sections.extend(self.chain(a, block, b))
        return sections

    def output(self, name: str, expression: Any) -> None:
        """Add an output ``y = expression`` (in states, inputs and parameters)."""
        check_name(name, "output")
        if name in self.outputs:
            raise DuplicateNameError(f"output {name!r} is defined twice", where=name)
        self.outputs[name] = parse_expression(expression, where=f"output {name!r}")

    def block(self, name: str) -> Node:
        """The block named ``name``."""
        try:
            return self.nx.nodes[name]["block"]
        except KeyError:
            raise DanglingSectionError(f"no node {name!r} in graph {self.name!r}", where=name,
                                       hint=suggest(name, self.nx.nodes, shown=10,
                                                    empty="the graph is empty")) from None

    @property
    def blocks(self) -> list[Node]:
        """The blocks, in the order they were added."""
        return [d["block"] for _, d in self.nx.nodes(data=True)]

    @property
    def sections(self) -> list[Section]:
        """The power sections, in the order they were added."""
        return [d["section"] for _, _, d in self.nx.edges(data=True)]

    def fingerprint(self) -> str:
        """A digest of the graph's structure (:mod:`pog.graph.fingerprint`): its name, every
        block with all its attributes, the sections in order, the outputs, the parameters'
        names, units and time dependence, and pog's code version; not the parameters'
        values. Two graphs with the same fingerprint derive the same model up to values."""
        from .fingerprint import code_version, digest

        params = [(p.name, p.unit, p.time_varying) for p in self.parameters.values()]
        return digest("graph", code_version(), self.name, self.blocks,
                      [(s.name, s.src, s.dst) for s in self.sections],
                      list(self.outputs.items()), params)

    def sections_of(self, name: str) -> list[Section]:
        """Sections touching ``name``: entering ones first, then leaving ones."""
        ins = [d["section"] for _, _, d in self.nx.in_edges(name, data=True)]
        outs = [d["section"] for _, _, d in self.nx.out_edges(name, data=True)]
        return ins + outs

    def __contains__(self, name: str) -> bool:
        return name in self.nx

    def __len__(self) -> int:
        return self.nx.number_of_nodes()

    def _picture(self, fmt: str) -> bytes | None:
        """The drawing of :meth:`draw` as ``fmt`` (``"svg"``, ``"png"``); ``None`` for an
        empty graph, which has nothing to draw."""
        if not len(self):
            return None
        import io

        from ..export.draw import draw
        buf = io.BytesIO()
        draw(self).savefig(buf, format=fmt)
        return buf.getvalue()

    def _repr_svg_(self) -> str | None:
        """Jupyter's view: the graph as :meth:`draw` draws it, as SVG."""
        svg = self._picture("svg")
        return svg.decode("utf-8") if svg is not None else None

    def _repr_png_(self) -> bytes | None:
        """Jupyter's view for front ends without SVG: the same drawing as PNG."""
        return self._picture("png")

    def __repr__(self) -> str:
        return (f"Graph({self.name!r}, {self.nx.number_of_nodes()} blocks, "
                f"{self.nx.number_of_edges()} sections)")

    # -- composition ------------------------------------------------------------------
    def include(self, other: "Graph", prefix: str, *, shared: Iterable[str] = ()) -> None:
        """Copy ``other`` into this graph, every name scoped as ``prefix.name``.

        Parameters named in ``shared`` keep their names (and must then be declared here or in
        ``other``, with one value); all other parameters, states, inputs and outputs of
        ``other`` are renamed, so that ``em2`` and ``em1`` can both hold a ``L_se``.
        """
        check_name(prefix, "prefix")
        shared = set(shared)
        mapping: dict[sp.Basic, sp.Basic] = {}
        for p in other.parameters.values():
            if p.name in shared:
                continue
            old = p.symbol
            mapping[old] = dataclasses.replace(p, name=f"{prefix}.{p.name}").symbol
            if p.time_varying:
                mapping[symbol_for(p.name)] = symbol_for(f"{prefix}.{p.name}")
        for block in other.blocks:
            for v in block.variable_names():
                mapping[symbol_for(v)] = symbol_for(f"{prefix}.{v}")
        # symbols used but never declared as parameters are scoped too
        for block in other.blocks:
            for e in block.expressions():
                for s in e.free_symbols:
                    if s != TIME and s not in mapping and s.name not in shared:
                        mapping[s] = symbol_for(f"{prefix}.{s.name.replace(SCOPE, '.')}")
                for f in e.atoms(sp.core.function.AppliedUndef):
                    name = f.func.__name__
                    if name not in shared and f not in mapping:
                        mapping[f] = sp.Function(f"{prefix}{SCOPE}{name}")(*f.args)
        for p in other.parameters.values():
            new = p if p.name in shared else dataclasses.replace(p, name=f"{prefix}.{p.name}")
            if new.name in self.parameters:
                if p.name in shared and self.parameters[new.name].value in (None, new.value):
                    if self.parameters[new.name].value is None:
                        self.parameters[new.name] = new
                    continue
                raise DuplicateNameError(f"parameter {new.name!r} exists already", where=new.name)
            self.parameters[new.name] = new
        renamed = [b._rename(prefix, mapping) for b in other.blocks]
        if renamed:
            self.add(*renamed)
        for s in other.sections:
            self.connect(f"{prefix}.{s.src}", f"{prefix}.{s.dst}", name=f"{prefix}.{s.name}")
        for oname, expr in other.outputs.items():
            self.output(_scoped_output(prefix, oname), _subs(expr, mapping))

    def join(self, port_a: str, port_b: str, *, name: str | None = None) -> Section:
        """Join two open ports into one power section (both port nodes disappear).

        The orientation must agree: power leaving through ``port_a`` enters through
        ``port_b`` (or the reverse).
        """
        ends = []
        for p in (port_a, port_b):
            block = self.block(p)
            if block.role != "port":
                raise OrientationError(f"join: {p!r} is a {block.role}, not a port", where=p)
            secs = self.sections_of(p)
            if len(secs) != 1:
                raise DanglingSectionError(f"join: port {p!r} is not attached to any block",
                                           where=p, hint="connect it to a block first")
            ends.append(secs[0])
        (sa, sb) = ends
        out_a, out_b = sa.dst == port_a, sb.dst == port_b  # power flows out through the port
        if out_a == out_b:
            way = "out of" if out_a else "into"
            raise OrientationError(
                f"join: power flows {way} its graph at both ports {port_a!r} and {port_b!r}",
                where=f"{port_a}, {port_b}",
                hint="a joined section carries power out of one side and into the other; "
                     "reverse one of the two sections")
        da, db = self.block(port_a).dim, self.block(port_b).dim
        if da != db:
            raise DimensionError(f"join: port {port_a!r} has dim {da}, {port_b!r} has {db}",
                                 where=f"{port_a}, {port_b}")
        if out_a:
            src, dst = sa.src, sb.dst
        else:
            src, dst = sb.src, sa.dst
        for s in (sa, sb):
            self._section_names.discard(s.name)
        self.nx.remove_node(port_a)
        self.nx.remove_node(port_b)
        return self.connect(src, dst, name=name or f"{port_a}~{port_b}")

    # -- validation -------------------------------------------------------------------
    def validate(self, *, allow_open_ports: bool = False) -> None:
        """Check the graph before any algebra; raise the first :class:`ModelError` found.

        Checks: sections at every block that needs them, port orientation through connection
        blocks, open ports, section dimensions, loops of connection blocks, algebraic loops
        between static blocks, and dependent states (two stores, or a store and a source,
        imposing the same power variable).
        """
        for block in self.blocks:
            n_in = self.nx.in_degree(block.name)
            n_out = self.nx.out_degree(block.name)
            if block.role == "connection":
                if n_in == 0 or n_out == 0:
                    missing = "entering" if n_in == 0 else "leaving"
                    raise DanglingSectionError(
                        f"connection block {block.name!r} has no section {missing} it",
                        where=block.name,
                        hint="power enters a connection block at its in-port and leaves at its "
                             "out-port: connect(a, K) and connect(K, b)")
            elif block.role == "port":
                if not allow_open_ports:
                    raise OpenPortError(f"port {block.name!r} is still open", where=block.name,
                                        hint="join it to another graph's port with "
                                             "Graph.join, or replace it by a source")
                if n_in + n_out == 0:
                    raise DanglingSectionError(f"port {block.name!r} has no section",
                                               where=block.name)
            elif block.role in ("source", "static") and n_in + n_out == 0:
                raise DanglingSectionError(f"{block.role} {block.name!r} has no section",
                                           where=block.name,
                                           hint="connect it to the block it acts on")
        for s in self.sections:
            a, b = self.block(s.src), self.block(s.dst)
            if a.dim_out != b.dim_in:
                raise DimensionError(
                    f"section {s.name!r}: {s.src!r} sends {a.dim_out} variable(s) but "
                    f"{s.dst!r} takes {b.dim_in}", where=s.name,
                    hint="match the sizes (a gain K of a connection block is out × in)")
        conn = self.nx.subgraph([b.name for b in self.blocks if b.role == "connection"])
        try:
            cycle = nx.find_cycle(conn.to_undirected(as_view=True))
        except nx.NetworkXNoCycle:
            cycle = None
        if cycle:
            names = sorted({n for e in cycle for n in e[:2]})
            raise AlgebraicLoopError(f"connection blocks {names} form a loop with no block "
                                     "between them", where=", ".join(names),
                                     hint="put an energy store or a static block in the loop")
        self._check_kinds()

    def neighbours(self, name: str) -> list[tuple[Section, str, bool]]:
        """The elaboration blocks, sources and ports reached from ``name`` through connection
        blocks: ``(section at name, reached block, kind flipped on the way)``."""
        result: list[tuple[Section, str, bool]] = []
        for s in self.sections_of(name):
            other = s.dst if s.src == name else s.src
            result.extend((s, end, flip) for end, flip in self._walk(other, s, False, {name}))
        return result

    def _walk(self, node: str, via: Section, flip: bool, seen: set[str]
              ) -> Iterator[tuple[str, bool]]:
        block = self.block(node)
        if block.role != "connection":
            yield node, flip
            return
        flip ^= cast(Connection, block).gyrator
        entering = via.dst == node  # arrived at the in-port: continue out of the out-port
        nxt = self.nx.out_edges(node, data=True) if entering else self.nx.in_edges(node, data=True)
        for u, v, d in nxt:
            other = v if entering else u
            if other in seen:
                continue
            yield from self._walk(other, d["section"], flip, seen | {node})

    def _check_kinds(self) -> None:
        def imposed(block: Node) -> str | None:
            return getattr(block, "kind", None)

        for block in self.blocks:
            if block.role not in ("storage", "source", "static"):
                continue
            seen_kinds: dict[str, str] = {}
            for s, other, flip in self.neighbours(block.name):
                ob = self.block(other)
                if block.role == "static" and ob.role == "static":
                    raise AlgebraicLoopError(
                        f"static blocks {block.name!r} and {other!r} are joined with no energy "
                        "store between them (an algebraic loop)",
                        where=f"{block.name}, {other}",
                        hint="merge them into one static block (e.g. series resistances add) or "
                             "put a store between them")
                k = imposed(ob)
                if k is None:
                    continue
                if flip:
                    k = EFFORT if k == FLOW else FLOW
                if block.role in ("storage", "source") and k == cast("Storage | Source", block).kind:
                    what = "source" if ob.role == "source" or block.role == "source" else "store"
                    raise DependentStatesError(
                        f"{block.role} {block.name!r} and {ob.role} {other!r} both impose the "
                        f"{k} on section {s.name!r}: their states are dependent (a rigid "
                        "connection)",
                        where=f"{block.name}, {other}",
                        hint="put an elastic element (spring, capacitor) or a static block "
                             "between them, or merge them by a rigid reduction "
                             "(pog.reduce_rigid)" if what == "store" else
                             "a source of this kind must drive a block whose state is of the "
                             "other kind, or drive it through a static block")
                if block.role == "static":
                    seen_kinds.setdefault(k, other)
            receives = getattr(block, "receives", None)
            if block.role == "static" and receives and len(seen_kinds) == 1 \
                    and receives not in seen_kinds:
                got = next(iter(seen_kinds))
                article = {FLOW: "a flow", EFFORT: "an effort"}
                raise CoefficientError(
                    f"{type(block).__name__.lower()} {block.name!r} receives {article[got]} "
                    f"(from {seen_kinds[got]!r}), but its coefficient acts on "
                    f"{article[receives]}",
                    where=block.name,
                    hint="a Conductor (G, S) sits between voltages (across a capacitor); "
                         "between currents (in series with an inductor) use "
                         "Resistor(name, R)")
            if block.role == "static" and len(seen_kinds) > 1:
                raise DependentStatesError(
                    f"static block {block.name!r} receives both a flow (from "
                    f"{seen_kinds[FLOW]!r}) and an effort (from {seen_kinds[EFFORT]!r})",
                    where=block.name,
                    hint="a static block relates one kind of variable to the other; all its "
                         "neighbours must send the same kind")

    # -- convenience ------------------------------------------------------------------
    def draw(self, path: str | None = None, **options: Any) -> Figure:
        """Draw the graph (blocks typed and labelled, sections as arrows in the positive power
        direction) to a PNG or SVG file, or return the figure; see :func:`pog.export.draw`."""
        from ..export.draw import draw
        return draw(self, path, **options)

    def copy(self) -> "Graph":
        """A deep copy (blocks are copied, so the copy can be changed freely)."""
        return copy.deepcopy(self)


def _scoped_output(prefix: str, name: str) -> str:
    return f"{prefix}.{name}"


def _parse_value(value: Any, unit: str | None, where: str, *, declared: str | None = None,
                 name: str | None = None) -> tuple[float | None, str]:
    """``(value in SI or None, its unit)`` of a parameter's ``value``: a number (in ``unit``
    if given, else SI), a text with a unit (of the dimension of ``unit`` or ``declared``,
    if given), or ``None``. The unit returned is ``unit`` if given, else the text's."""
    if value is None:
        return None, unit or ""
    if isinstance(value, bool):
        raise ParameterError(f"{where}: a boolean is not a value", where=where)
    if isinstance(value, (int, float)):
        try:
            v = float(value)
        except OverflowError:  # an integer of hundreds of digits
            v = math.inf
        if unit:
            v *= unit_factor(unit, where=where)
        if not math.isfinite(v):
            raise ParameterError(f"{where}: value {value!r} is not finite", where=where)
        return v, unit or ""
    if isinstance(value, str):
        if unit:
            unit_factor(unit, where=where)  # an unknown declared unit is named first
        v, written = parse_quantity(value, where=where, expect=unit or declared, name=name)
        if unit and not written:
            v *= unit_factor(unit, where=where)
        return v, unit or written
    raise ParameterError(f"{where}: cannot use {value!r} as a value",
                         where=where, hint="a number, a text such as '7.5 cm', or None")
