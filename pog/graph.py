"""Power-oriented graphs: typed blocks joined by power sections, on networkx.

A :class:`Graph` holds blocks (the nodes) and power sections (the edges). A section
``a → b`` carries two power variables, one sent by each end; their product is the power
flowing from ``a`` to ``b`` (positive in the section's orientation). Blocks are

* energy stores (:class:`Storage` and its physical aliases): the dynamic elaboration
  blocks of POG, each adding its co-energy state and its block of ``L``;
* static elaboration blocks (:class:`Static`, :class:`NonlinearStatic`): dissipation;
* connection blocks (:class:`Connection`): a gain ``K`` forward and ``Kᵀ`` backward,
  power conserving, possibly time-varying or modulated by a state;
* sources (:class:`EffortSource`, :class:`FlowSource`) and :class:`Port` (a section left
  open for composition).

Power variables are of two kinds, ``"flow"`` (velocity, angular velocity, current) and
``"effort"`` (force, torque, voltage). A store's state is one kind and its input the other;
a transformer passes a kind unchanged, a gyrator swaps it. Kinds are what lets the
validation say *why* a graph is wrong (two stores imposing the same variable are dependent).

Structure only lives here: numbers are parameters (:class:`Parameter`), and the algebra is
done by :func:`pog.derive`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from typing import Any, Iterable, Iterator, Mapping, Sequence

import networkx as nx
import sympy as sp

from .errors import (AlgebraicLoopError, CoefficientError, DanglingSectionError,
                     DependentStatesError, DimensionError, DoubleConnectionError,
                     DuplicateNameError, ExpressionError, ModelError, OpenPortError,
                     OrientationError, ParameterError)
from .expr import TIME, parse_expression

__all__ = [
    "Graph", "Node", "Section", "Parameter",
    "Storage", "Inertia", "Mass", "Inductor", "Capacitor", "Spring",
    "Static", "Damper", "Resistor", "NonlinearStatic", "CoulombFriction", "QuadraticDrag",
    "Connection", "Transformer", "Gyrator",
    "Source", "EffortSource", "FlowSource", "Port",
    "FLOW", "EFFORT", "symbol_for",
]

FLOW = "flow"
EFFORT = "effort"
_KINDS = (FLOW, EFFORT)
_TV_READINGS = ("state", "momentum", "energy")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(\.[A-Za-z][A-Za-z0-9_]*)*$")
_SCOPE = "__"  # '.' of a scoped name, as it appears in a sympy symbol


def symbol_for(name: str) -> sp.Symbol:
    """The sympy symbol of a (possibly scoped) name: ``em2.I_q`` → ``Symbol('em2__I_q')``.

    Dots cannot appear in text that ``sympy.sympify`` parses, so scopes are joined by a
    double underscore in symbols; the display name keeps the dot.
    """
    return sp.Symbol(name.replace(".", _SCOPE))


def _check_name(name: Any, what: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name) or _SCOPE in name:
        raise ModelError(f"invalid {what} name {name!r}",
                         hint="a name starts with a letter and holds letters, digits and single "
                              "underscores, e.g. J_c or omega_r")
    if name == "t":
        raise ModelError(f"{what} name 't' is reserved for time", where=name)
    return name


def _kind(kind: str, where: str) -> str:
    if kind not in _KINDS:
        raise ModelError(f"{where}: kind {kind!r} is not a power-variable kind",
                         where=where, hint="use 'flow' (velocity, current) or 'effort' "
                                           "(force, torque, voltage)")
    return kind


def _as_matrix(value: Any, where: str, *, square: bool = False) -> sp.Matrix:
    """A coefficient or gain as a sympy matrix (a scalar becomes 1×1)."""
    try:
        if isinstance(value, sp.MatrixBase):
            m = sp.Matrix(value)
        elif isinstance(value, (list, tuple)):
            rows = [list(r) if isinstance(r, (list, tuple)) else [r] for r in value]
            if len({len(r) for r in rows}) > 1:
                raise DimensionError(f"{where}: matrix rows have different lengths "
                                     f"{[len(r) for r in rows]}", where=where)
            m = sp.Matrix([[parse_expression(v, where=where) for v in r] for r in rows])
        else:
            m = sp.Matrix([[parse_expression(value, where=where)]])
    except ExpressionError:
        raise
    except (TypeError, ValueError) as exc:
        raise CoefficientError(f"{where}: cannot read coefficient {value!r}: {exc}",
                               where=where) from None
    if m.rows == 0 or m.cols == 0:
        raise DimensionError(f"{where}: empty matrix", where=where)
    if square and m.rows != m.cols:
        raise DimensionError(f"{where}: coefficient must be square, got {m.rows}×{m.cols}",
                             where=where)
    return m


def _names(value: str | Sequence[str] | None, default: str, dim: int | None,
           where: str) -> list[str]:
    if value is None:
        if dim in (None, 1):
            return [default]
        return [f"{default}_{i + 1}" for i in range(dim)]
    names = [value] if isinstance(value, str) else list(value)
    for n in names:
        _check_name(n, f"{where} variable")
    if len(set(names)) != len(names):
        raise DuplicateNameError(f"{where}: repeated variable names {names}", where=where)
    return names


# ----------------------------------------------------------------------------------------
# Parameters and sections
# ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A named model parameter: its symbol, SI value (or ``None`` to stay symbolic), the unit
    it was written in, and a description. A time-varying parameter appears in expressions as
    ``name(t)``."""

    name: str
    value: float | None = None
    unit: str = ""
    description: str = ""
    time_varying: bool = False

    @property
    def symbol(self) -> sp.Basic:
        if self.time_varying:
            return sp.Function(self.name.replace(".", _SCOPE))(TIME)
        return symbol_for(self.name)


@dataclasses.dataclass(frozen=True)
class Section:
    """A power section ``src → dst`` (positive power from ``src`` to ``dst``)."""

    name: str
    src: str
    dst: str


# ----------------------------------------------------------------------------------------
# Blocks
# ----------------------------------------------------------------------------------------


class Node:
    """Base class of every block of a power-oriented graph."""

    #: 'storage', 'static', 'connection', 'source' or 'port'
    role: str = ""
    #: the type name used in model files
    type_name: str = ""
    #: at most this many sections (None: any number)
    max_sections: int | None = None

    def __init__(self, name: str, *, description: str = ""):
        self.name = _check_name(name, "node")
        self.description = description

    # sizes of the power variables on the sections entering and leaving this block
    @property
    def dim_in(self) -> int:
        return self.dim

    @property
    def dim_out(self) -> int:
        return self.dim

    dim: int = 1

    def expressions(self) -> Iterator[sp.Basic]:
        """Every sympy expression held by the block (for symbol collection and renaming)."""
        return iter(())

    def variable_names(self) -> list[str]:
        """Names this block defines (states or inputs)."""
        return []

    def _rename(self, prefix: str, mapping: Mapping[sp.Basic, sp.Basic]) -> "Node":
        new = copy.copy(self)
        new.name = f"{prefix}.{self.name}"
        return new

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


def _subs(expr: sp.Basic, mapping: Mapping[sp.Basic, sp.Basic]) -> sp.Basic:
    return expr.xreplace(dict(mapping)) if mapping else expr


class Storage(Node):
    """Dynamic elaboration block: an energy store ``L_i ẋ_i = (sum of inputs)``.

    ``coefficient`` is the energy coefficient ``L_i`` (inertia, mass, inductance,
    capacitance, or compliance ``1/K``; a symmetric matrix for a vector store), ``state`` the
    co-energy variable(s) ``x_i`` and ``kind`` their power-variable kind. The stored energy is
    ``½ x_iᵀ L_i x_i``.

    ``time_varying`` chooses the reading of a coefficient that changes in time
    (``L_i(t)``): ``"state"`` keeps ``x`` continuous (``L ẋ = A x + B u``; the change
    exchanges energy with the outside), ``"momentum"`` integrates ``d(L x)/dt`` (momentum
    continuous) and ``"energy"`` uses ``L ẋ = (A − ½ L̇) x + B u`` (no energy exchanged).
    """

    role = "storage"
    type_name = "storage"
    quantity = "energy store"

    def __init__(self, name: str, coefficient: Any, *, state: str | Sequence[str] | None = None,
                 kind: str, time_varying: str = "state", description: str = ""):
        super().__init__(name, description=description)
        self.kind = _kind(kind, f"node {name!r}")
        where = f"node {name!r} coefficient"
        L = _as_matrix(coefficient, where, square=True)
        states = _names(state, f"x_{name}", None if state is not None else L.rows, f"node {name!r}")
        if L.rows == 1 and len(states) > 1:
            L = L[0, 0] * sp.eye(len(states))
        if L.rows != len(states):
            raise DimensionError(f"node {name!r}: coefficient is {L.rows}×{L.cols} but there "
                                 f"are {len(states)} states {states}", where=name)
        if time_varying not in _TV_READINGS:
            raise ModelError(f"node {name!r}: unknown time_varying reading {time_varying!r}",
                             where=name, hint="use 'state', 'momentum' or 'energy'")
        self.coefficient = L
        self.states = states
        self.time_varying = time_varying

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.states)

    def expressions(self):
        yield from self.coefficient

    def variable_names(self):
        return list(self.states)

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.coefficient = self.coefficient.xreplace(dict(mapping))
        new.states = [f"{prefix}.{s}" for s in self.states]
        return new


class Inertia(Storage):
    """Rotational inertia ``J`` (kg m²); state: angular velocity (rad/s)."""

    type_name = "inertia"
    quantity = "inertia"

    def __init__(self, name: str, J: Any, *, state=None, time_varying: str = "state",
                 description: str = ""):
        super().__init__(name, J, state=state, kind=FLOW, time_varying=time_varying,
                         description=description)


class Mass(Storage):
    """Translational mass ``M`` (kg); state: velocity (m/s)."""

    type_name = "mass"
    quantity = "mass"

    def __init__(self, name: str, M: Any, *, state=None, time_varying: str = "state",
                 description: str = ""):
        super().__init__(name, M, state=state, kind=FLOW, time_varying=time_varying,
                         description=description)


class Inductor(Storage):
    """Inductance ``L`` (H); state: current (A)."""

    type_name = "inductor"
    quantity = "inductance"

    def __init__(self, name: str, L: Any, *, state=None, time_varying: str = "state",
                 description: str = ""):
        super().__init__(name, L, state=state, kind=FLOW, time_varying=time_varying,
                         description=description)


class Capacitor(Storage):
    """Capacitance ``C`` (F); state: voltage (V)."""

    type_name = "capacitor"
    quantity = "capacitance"

    def __init__(self, name: str, C: Any, *, state=None, time_varying: str = "state",
                 description: str = ""):
        super().__init__(name, C, state=state, kind=EFFORT, time_varying=time_varying,
                         description=description)


def _compliance(K: sp.Matrix, name: str) -> sp.Matrix:
    """``K⁻¹`` of a spring's stiffness, or a located error where it has none (a zero
    stiffness on the diagonal, a singular matrix)."""
    if K.rows == 1:
        return sp.Matrix([[1 / K[0, 0]]])
    if K.is_diagonal():
        zero = [i for i in range(K.rows) if K[i, i].is_zero]
        if zero:
            raise CoefficientError(f"node {name!r}: stiffness entry {zero[0]} is zero "
                                   f"(of {K.rows})", where=name,
                                   hint="every spring of a vector needs K > 0; remove a "
                                        "rigid one or reduce it with pog.reduce_rigid")
    try:
        return K.inv()
    except (ValueError, ZeroDivisionError):  # sympy's NonInvertibleMatrixError is a ValueError
        raise CoefficientError(f"node {name!r}: the stiffness matrix is singular "
                               "(det K = 0), so it has no compliance K^-1", where=name,
                               hint="a stiffness matrix must be positive definite") from None


class Spring(Storage):
    """Elastic element of stiffness ``K`` (N/m or N m/rad); energy coefficient ``1/K``;
    state: its force or torque. Give ``stiffness`` (``K``) or ``compliance`` (``1/K``).

    The stiffness is kept (:attr:`stiffness`) so that a rigid reduction (``K → ∞``) can find it.
    """

    type_name = "spring"
    quantity = "compliance"

    def __init__(self, name: str, stiffness: Any = None, *, compliance: Any = None, state=None,
                 time_varying: str = "state", description: str = ""):
        if (stiffness is None) == (compliance is None):
            raise CoefficientError(f"node {name!r}: give exactly one of stiffness or compliance",
                                   where=name)
        if stiffness is not None:
            K = _as_matrix(stiffness, f"node {name!r} stiffness", square=True)
            if K.rows == 1 and K[0, 0].is_zero:
                raise CoefficientError(f"node {name!r}: stiffness is zero", where=name,
                                       hint="a spring needs K > 0")
            coefficient = _compliance(K, name)
        else:
            coefficient = compliance
            K = None
        super().__init__(name, coefficient, state=state, kind=EFFORT, time_varying=time_varying,
                         description=description)
        if K is not None and K.rows == 1 and self.dim > 1:
            K = K[0, 0] * sp.eye(self.dim)
        self.stiffness = K

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        if self.stiffness is not None:
            new.stiffness = self.stiffness.xreplace(dict(mapping))
        return new


class Static(Node):
    """Linear static elaboration block: output ``= β · (sum of inputs)``.

    ``β`` (``coefficient``) is a friction, damping, resistance or conductance, or a symmetric
    matrix of them; it must be positive (semi)definite for the block to dissipate. Which of
    ``R`` or ``1/R`` is meant follows from what the block receives: next to an inductor
    (current in) it is a resistance, between two capacitors (voltages in) a conductance.
    Connected on the same sections as a spring it is a damper in parallel with that spring.
    """

    role = "static"
    type_name = "static"
    quantity = "dissipation"

    def __init__(self, name: str, coefficient: Any, *, dim: int | None = None,
                 description: str = ""):
        super().__init__(name, description=description)
        beta = _as_matrix(coefficient, f"node {name!r} coefficient", square=True)
        if dim is not None and beta.rows == 1 and dim > 1:
            beta = beta[0, 0] * sp.eye(dim)
        self.coefficient = beta

    @property
    def dim(self) -> int:  # type: ignore[override]
        return self.coefficient.rows

    def expressions(self):
        yield from self.coefficient

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.coefficient = self.coefficient.xreplace(dict(mapping))
        return new


class Damper(Static):
    """Linear damper or viscous friction ``b`` (N s/m, N m s/rad)."""

    type_name = "damper"


class Resistor(Static):
    """Electric resistance (Ω) next to a current state, or conductance (S) between voltages."""

    type_name = "resistor"


class NonlinearStatic(Node):
    """Nonlinear static map: output ``= f(v)`` with ``v`` the sum of the block's inputs.

    ``function`` is an expression in the symbol named ``input`` (default ``v``), for instance
    ``"b_c*sign(v)"``. The term is kept explicit in the model's nonlinear vector, never
    linearised. For the block to dissipate, ``v · f(v) ≥ 0``.
    """

    role = "static"
    type_name = "nonlinear"
    quantity = "nonlinear dissipation"

    def __init__(self, name: str, function: Any, *, input: str | sp.Symbol = "v",
                 description: str = ""):
        super().__init__(name, description=description)
        if isinstance(input, sp.Symbol):  # a placeholder of the library's own maps
            self.input, self._v = input.name, input
        else:
            self.input = _check_name(input, f"node {name!r} input")
            self._v = sp.Symbol(self.input)
        self.function = parse_expression(function, symbols={self.input: self._v},
                                         where=f"node {name!r} function")

    dim = 1

    def output(self, v: sp.Basic) -> sp.Basic:
        """``f(v)`` for an input expression ``v``."""
        return self.function.xreplace({self._v: v})

    def expressions(self):
        # the input symbol is a placeholder, not a parameter
        yield self.function.xreplace({self._v: sp.Dummy()})

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        mapping = {k: v for k, v in mapping.items() if k != self._v}
        new.function = self.function.xreplace(mapping)
        return new


class CoulombFriction(NonlinearStatic):
    """Coulomb friction ``b sgn(w)`` (``b`` in N m or N).

    ``smoothing`` (a speed, or a parameter name) replaces ``sgn(w)`` by ``tanh(w/smoothing)``:
    a friction that is linear below that speed. Give it when the speed dwells at zero (a
    vehicle at rest): no step-size control can cross a sign discontinuity again and again.
    Without it the term stays ``b sgn(w)``, exactly.
    """

    type_name = "coulomb"

    def __init__(self, name: str, b: Any, *, smoothing: Any = None, description: str = ""):
        b = parse_expression(b, where=f"node {name!r} coefficient")
        v = sp.Dummy("v")  # cannot clash with a parameter named v
        if smoothing is None:
            f = b * sp.sign(v)
        else:
            f = b * sp.tanh(v / parse_expression(smoothing, where=f"node {name!r} smoothing"))
        super().__init__(name, f, input=v, description=description)


class QuadraticDrag(NonlinearStatic):
    """Quadratic drag ``b sgn(w) w²`` (air friction; also the PMSM's ``R_sq sgn(I_q) I_q²``)."""

    type_name = "quadratic"

    def __init__(self, name: str, b: Any, *, description: str = ""):
        b = parse_expression(b, where=f"node {name!r} coefficient")
        v = sp.Dummy("v")
        super().__init__(name, b * sp.sign(v) * v**2, input=v, description=description)


class Connection(Node):
    """Connection block: gain ``K`` from its in-port to its out-port, ``Kᵀ`` back.

    Sections entering the block attach to its in-port, sections leaving it to its out-port
    (so power passes through it, in at one port and out at the other, and it neither stores
    nor dissipates). ``K`` is ``m×n`` (out × in, rectangular allowed), constant, time-varying
    (``R_q(t)``) or modulated by a state (``p**2*w_m*L_se``). A ``gyrator`` swaps the kind of
    the power variables (current → torque), a transformer keeps it (a gear ratio).
    Several sections on one port share its variable: a junction.
    """

    role = "connection"
    type_name = "connection"

    def __init__(self, name: str, gain: Any, *, gyrator: bool = False, description: str = ""):
        super().__init__(name, description=description)
        self.gain = _as_matrix(gain, f"node {name!r} gain")
        self.gyrator = bool(gyrator)

    @property
    def dim_in(self) -> int:  # type: ignore[override]
        return self.gain.cols

    @property
    def dim_out(self) -> int:  # type: ignore[override]
        return self.gain.rows

    def expressions(self):
        yield from self.gain

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.gain = self.gain.xreplace(dict(mapping))
        return new


class Transformer(Connection):
    """Transformer (gear ratio, lever, electric transformer): keeps the variables' kind."""

    type_name = "transformer"

    def __init__(self, name: str, gain: Any, *, description: str = ""):
        super().__init__(name, gain, gyrator=False, description=description)


class Gyrator(Connection):
    """Gyrator (motor constant ``K_q``, ``p² w_m L_se``): swaps flow and effort."""

    type_name = "gyrator"

    def __init__(self, name: str, gain: Any, *, description: str = ""):
        super().__init__(name, gain, gyrator=True, description=description)


class Source(Node):
    """Power source: an input ``u`` of the given ``kind`` on its one section.

    Its power-conjugate output ``y`` is defined so that ``uᵀ y`` is the power the source
    delivers into the graph (``y = Bᵀ x + D u``).
    """

    role = "source"
    type_name = "source"
    max_sections = 1

    def __init__(self, name: str, *, kind: str, input: str | Sequence[str] | None = None,
                 dim: int | None = None, description: str = ""):
        super().__init__(name, description=description)
        self.kind = _kind(kind, f"node {name!r}")
        self.inputs = _names(input, name, dim, f"node {name!r}")
        if dim is not None and dim != len(self.inputs):
            raise DimensionError(f"node {name!r}: dim={dim} but inputs {self.inputs}", where=name)

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.inputs)

    def variable_names(self):
        return list(self.inputs)

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.inputs = [f"{prefix}.{u}" for u in self.inputs]
        return new


class EffortSource(Source):
    """Effort source: force, torque or voltage input."""

    type_name = "effort_source"

    def __init__(self, name: str, *, input=None, dim=None, description: str = ""):
        super().__init__(name, kind=EFFORT, input=input, dim=dim, description=description)


class FlowSource(Source):
    """Flow source: velocity or current input."""

    type_name = "flow_source"

    def __init__(self, name: str, *, input=None, dim=None, description: str = ""):
        super().__init__(name, kind=FLOW, input=input, dim=dim, description=description)


class Port(Node):
    """A power section left open, to be joined to another graph's port by composition."""

    role = "port"
    type_name = "port"
    max_sections = 1

    def __init__(self, name: str, *, dim: int = 1, description: str = ""):
        super().__init__(name, description=description)
        if not isinstance(dim, int) or dim < 1:
            raise DimensionError(f"port {name!r}: dim must be a positive integer, got {dim!r}",
                                 where=name)
        self._dim = dim

    @property
    def dim(self) -> int:  # type: ignore[override]
        return self._dim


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
                  replace: bool = False) -> sp.Basic:
        """Declare a parameter and return its symbol.

        ``value`` is a number in SI, a text with a unit (``"32.68 uH"``, converted to SI
        here, once), or ``None`` to keep it symbolic. ``unit`` names the unit of a bare
        numeric ``value``.
        """
        _check_name(name, "parameter")
        if name in self.parameters and not replace:
            raise DuplicateNameError(f"parameter {name!r} is declared twice", where=name,
                                     hint="pass replace=True to change its value")
        where = f"parameter {name!r}"
        si, written = _parse_value(value, unit, where)
        p = Parameter(name, si, written, description, bool(time_varying))
        self.parameters[name] = p
        return p.symbol

    def set_value(self, name: str, value: Any) -> None:
        """Change the numeric value of a declared parameter (SI, or a text with a unit)."""
        if name not in self.parameters:
            raise ParameterError(f"unknown parameter {name!r}", where=name,
                                 hint=_closest(name, self.parameters))
        si, written = _parse_value(value, None, f"parameter {name!r}")
        self.parameters[name] = dataclasses.replace(self.parameters[name], value=si,
                                                    unit=written or self.parameters[name].unit)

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
                    where=str(end), hint=_closest(str(end), self.nx.nodes))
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
                    hint="a source or port drives one section; branch through a block")
        section = Section(sname, a, b)
        self.nx.add_edge(a, b, section=section)
        self._section_names.add(sname)
        return section

    def chain(self, *names: str | Node) -> list[Section]:
        """Connect ``names[0] → names[1] → …`` (each pair a section)."""
        return [self.connect(a, b) for a, b in zip(names, names[1:])]

    def output(self, name: str, expression: Any) -> None:
        """Add an output ``y = expression`` (in states, inputs and parameters)."""
        _check_name(name, "output")
        if name in self.outputs:
            raise DuplicateNameError(f"output {name!r} is defined twice", where=name)
        self.outputs[name] = parse_expression(expression, where=f"output {name!r}")

    def block(self, name: str) -> Node:
        """The block named ``name``."""
        try:
            return self.nx.nodes[name]["block"]
        except KeyError:
            raise DanglingSectionError(f"no node {name!r} in graph {self.name!r}", where=name,
                                       hint=_closest(name, self.nx.nodes)) from None

    @property
    def blocks(self) -> list[Node]:
        """The blocks, in the order they were added."""
        return [d["block"] for _, d in self.nx.nodes(data=True)]

    @property
    def sections(self) -> list[Section]:
        """The power sections, in the order they were added."""
        return [d["section"] for _, _, d in self.nx.edges(data=True)]

    def sections_of(self, name: str) -> list[Section]:
        """Sections touching ``name``: entering ones first, then leaving ones."""
        ins = [d["section"] for _, _, d in self.nx.in_edges(name, data=True)]
        outs = [d["section"] for _, _, d in self.nx.out_edges(name, data=True)]
        return ins + outs

    def __contains__(self, name: str) -> bool:
        return name in self.nx

    def __len__(self) -> int:
        return self.nx.number_of_nodes()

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
        _check_name(prefix, "prefix")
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
                        mapping[s] = symbol_for(f"{prefix}.{s.name.replace(_SCOPE, '.')}")
                for f in e.atoms(sp.core.function.AppliedUndef):
                    name = f.func.__name__
                    if name not in shared and f not in mapping:
                        mapping[f] = sp.Function(f"{prefix}{_SCOPE}{name}")(*f.args)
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
        result = []
        for s in self.sections_of(name):
            other = s.dst if s.src == name else s.src
            result.extend((s, end, flip) for end, flip in self._walk(other, s, False, {name}))
        return result

    def _walk(self, node: str, via: Section, flip: bool, seen: set[str]):
        block = self.block(node)
        if block.role != "connection":
            yield node, flip
            return
        flip ^= block.gyrator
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
                if block.role in ("storage", "source") and k == block.kind:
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
            if block.role == "static" and len(seen_kinds) > 1:
                raise DependentStatesError(
                    f"static block {block.name!r} receives both a flow (from "
                    f"{seen_kinds[FLOW]!r}) and an effort (from {seen_kinds[EFFORT]!r})",
                    where=block.name,
                    hint="a static block relates one kind of variable to the other; all its "
                         "neighbours must send the same kind")

    # -- convenience ------------------------------------------------------------------
    def draw(self, path: str | None = None, **options: Any):
        """Draw the graph (blocks typed and labelled, sections as arrows in the positive power
        direction) to a PNG or SVG file, or return the figure; see :func:`pog.export.draw`."""
        from .export.draw import draw
        return draw(self, path, **options)

    def copy(self) -> "Graph":
        """A deep copy (blocks are copied, so the copy can be changed freely)."""
        return copy.deepcopy(self)


def _scoped_output(prefix: str, name: str) -> str:
    return f"{prefix}.{name}"


def _parse_value(value: Any, unit: str | None, where: str) -> tuple[float | None, str]:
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
            from .units import unit_factor
            v *= unit_factor(unit, where=where)
        if not math.isfinite(v):
            raise ParameterError(f"{where}: value {value!r} is not finite", where=where)
        return v, unit or ""
    if isinstance(value, str):
        from .units import parse_quantity
        v, written = parse_quantity(value, where=where)
        if unit and written:
            raise ParameterError(f"{where}: unit given twice ({value!r} and unit={unit!r})",
                                 where=where)
        if unit:
            from .units import unit_factor
            v *= unit_factor(unit, where=where)
        return v, written or (unit or "")
    raise ParameterError(f"{where}: cannot use {value!r} as a value",
                         where=where, hint="a number, a text such as '7.5 cm', or None")


def _closest(name: str, candidates: Iterable[str]) -> str:
    import difflib
    cands = [str(c) for c in candidates]
    near = difflib.get_close_matches(str(name), cands, n=3)
    if near:
        return "did you mean " + " or ".join(repr(n) for n in near) + "?"
    return ("known: " + ", ".join(sorted(cands)[:10])) if cands else "the graph is empty"
