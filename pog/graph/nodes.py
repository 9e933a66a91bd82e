"""The blocks of a power-oriented graph: energy stores, static blocks, connections, sources
and ports.

* energy stores (:class:`Storage` and its physical aliases): the dynamic elaboration
  blocks of POG, each adding its co-energy state ``x_i`` and its block ``L_i`` of ``L``
  (stored energy ``½ x_iᵀ L_i x_i``, J);
* static elaboration blocks (:class:`Static`, :class:`NonlinearStatic`): dissipation,
  output ``= β · (sum of inputs)`` or ``f(v)``;
* connection blocks (:class:`Connection`): a gain ``K`` forward and ``Kᵀ`` backward,
  power conserving, possibly time-varying or modulated by a state;
* sources (:class:`EffortSource`, :class:`FlowSource`) and :class:`Port` (a section left
  open for composition).

Power variables are of two kinds, ``"flow"`` (velocity, angular velocity, current) and
``"effort"`` (force, torque, voltage). A store's state is one kind and its input the other;
a transformer passes a kind unchanged, a gyrator swaps it. Kinds are what lets the
validation say *why* a graph is wrong (two stores imposing the same variable are dependent).

Each block class a model file may name declares how it is written there (``model_file``,
a :class:`~pog.graph.registry.NodeFileType`); declaring it registers the class in
:data:`~pog.graph.registry.NODE_TYPES`.
"""

from __future__ import annotations

import copy
from typing import Any, Iterator, Mapping, Sequence

import sympy as sp

from ..errors import (CoefficientError, DimensionError, DuplicateNameError, ExpressionError,
                      ModelError)
from ..expr import parse_expression
from ..names import check_name
from .registry import NodeFileType, register_node_type

__all__ = [
    "Node",
    "Storage", "Inertia", "Mass", "Inductor", "Capacitor", "Spring",
    "Static", "Damper", "Resistor", "Conductor", "NonlinearStatic", "CoulombFriction", "QuadraticDrag",
    "Connection", "Transformer", "Gyrator",
    "Source", "EffortSource", "FlowSource", "Port",
    "FLOW", "EFFORT",
]

FLOW = "flow"
EFFORT = "effort"
_KINDS = (FLOW, EFFORT)
_TV_READINGS = ("state", "momentum", "energy")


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
        if dim is None or dim == 1:
            return [default]
        return [f"{default}_{i + 1}" for i in range(dim)]
    names = [value] if isinstance(value, str) else list(value)
    for n in names:
        check_name(n, f"{where} variable")
    if len(set(names)) != len(names):
        raise DuplicateNameError(f"{where}: repeated variable names {names}", where=where)
    return names


#: the model-file keys of every energy store besides its coefficient
_STORE_KEYS = ("state", "time_varying", "latex")


class Node:
    """Base class of every block of a power-oriented graph."""

    #: 'storage', 'static', 'connection', 'source' or 'port'
    role: str = ""
    #: the type name used in model files
    type_name: str = ""
    #: how the type is written in a model file; a class declaring one in its own body is
    #: registered in :data:`~pog.graph.registry.NODE_TYPES` (None: not in model files)
    model_file: NodeFileType | None = None
    #: at most this many sections (None: any number)
    max_sections: int | None = None

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        register_node_type(cls)

    def __init__(self, name: str, *, description: str = ""):
        self.name = check_name(name, "node")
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
    model_file = NodeFileType(coefficient=("coefficient",), keys=("kind", *_STORE_KEYS),
                              required=("coefficient", "kind"),
                              doc="energy store of either kind: coefficient L, "
                                  "kind = 'flow' | 'effort'")
    quantity = "energy store"

    def __init__(self, name: str, coefficient: Any, *, state: str | Sequence[str] | None = None,
                 kind: str, time_varying: str = "state", description: str = "",
                 latex: str | Sequence[str] | None = None):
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
        self.latex = _latex_names(latex, states, name)

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.states)

    def expressions(self) -> Iterator[sp.Basic]:
        yield from self.coefficient

    def variable_names(self) -> list[str]:
        return list(self.states)

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.coefficient = self.coefficient.xreplace(dict(mapping))
        new.states = [f"{prefix}.{s}" for s in self.states]
        return new


def _latex_names(latex: str | Sequence[str] | None, states: Sequence[str],
                 name: str) -> tuple[str, ...]:
    """The LaTeX of each state of a store (``""``: by the name mapping of
    :mod:`pog.export.latexnames`), from one text (one state) or one text per state."""
    if latex is None or latex == "":
        return ("",) * len(states)
    texts = [latex] if isinstance(latex, str) else list(latex)
    if len(texts) != len(states) or not all(isinstance(t, str) for t in texts):
        raise ModelError(f"node {name!r}: latex needs one text per state ({len(states)}), "
                         f"not {latex!r}", where=name,
                         hint='e.g. latex = "\\omega_c" for a store of one state')
    return tuple(texts)


class Inertia(Storage):
    """Rotational inertia ``J`` (kg m²); state: angular velocity (rad/s)."""

    type_name = "inertia"
    model_file = NodeFileType(coefficient=("coefficient", "J"), keys=_STORE_KEYS,
                              required=("coefficient",),
                              doc="rotational inertia J (kg m^2), state: angular velocity")
    quantity = "inertia"

    def __init__(self, name: str, J: Any, *, state: str | Sequence[str] | None = None,
                 time_varying: str = "state", description: str = "",
                 latex: str | Sequence[str] | None = None):
        super().__init__(name, J, state=state, kind=FLOW, time_varying=time_varying,
                         description=description, latex=latex)


class Mass(Storage):
    """Translational mass ``M`` (kg); state: velocity (m/s)."""

    type_name = "mass"
    model_file = NodeFileType(coefficient=("coefficient", "M"), keys=_STORE_KEYS,
                              required=("coefficient",), doc="mass M (kg), state: velocity")
    quantity = "mass"

    def __init__(self, name: str, M: Any, *, state: str | Sequence[str] | None = None,
                 time_varying: str = "state", description: str = "",
                 latex: str | Sequence[str] | None = None):
        super().__init__(name, M, state=state, kind=FLOW, time_varying=time_varying,
                         description=description, latex=latex)


class Inductor(Storage):
    """Inductance ``L`` (H); state: current (A)."""

    type_name = "inductor"
    model_file = NodeFileType(coefficient=("coefficient", "L"), keys=_STORE_KEYS,
                              required=("coefficient",), doc="inductance L (H), state: current")
    quantity = "inductance"

    def __init__(self, name: str, L: Any, *, state: str | Sequence[str] | None = None,
                 time_varying: str = "state", description: str = "",
                 latex: str | Sequence[str] | None = None):
        super().__init__(name, L, state=state, kind=FLOW, time_varying=time_varying,
                         description=description, latex=latex)


class Capacitor(Storage):
    """Capacitance ``C`` (F); state: voltage (V)."""

    type_name = "capacitor"
    model_file = NodeFileType(coefficient=("coefficient", "C"), keys=_STORE_KEYS,
                              required=("coefficient",),
                              doc="capacitance C (F), state: voltage")
    quantity = "capacitance"

    def __init__(self, name: str, C: Any, *, state: str | Sequence[str] | None = None,
                 time_varying: str = "state", description: str = "",
                 latex: str | Sequence[str] | None = None):
        super().__init__(name, C, state=state, kind=EFFORT, time_varying=time_varying,
                         description=description, latex=latex)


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
    model_file = NodeFileType(keys=("stiffness", "K", "compliance", *_STORE_KEYS),
                              doc="elastic element: stiffness K (or compliance 1/K), "
                                  "state: force/torque")
    quantity = "compliance"

    def __init__(self, name: str, stiffness: Any = None, *, compliance: Any = None,
                 state: str | Sequence[str] | None = None, time_varying: str = "state",
                 description: str = "", latex: str | Sequence[str] | None = None):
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
                         description=description, latex=latex)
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
    model_file = NodeFileType(coefficient=("coefficient",), keys=("dim",),
                              required=("coefficient",),
                              doc="linear static (dissipative) block beta")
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

    def expressions(self) -> Iterator[sp.Basic]:
        yield from self.coefficient

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.coefficient = self.coefficient.xreplace(dict(mapping))
        return new


class Damper(Static):
    """Linear damper or viscous friction ``b`` (N s/m, N m s/rad)."""

    type_name = "damper"
    model_file = NodeFileType(coefficient=("coefficient", "b"), keys=("dim",),
                              required=("coefficient",),
                              doc="linear damper / viscous friction b")


class Resistor(Static):
    """Electric resistance (Ω) next to a current state, or conductance (S) between voltages.

    The coefficient is ``β`` as it acts: a resistance ``R`` (``v = R i``) where the block
    receives currents, a conductance (``i = β v``) where it receives voltages. Across a
    capacitor write a :class:`Conductor` instead, so that the coefficient reads as what it is.
    """

    type_name = "resistor"
    model_file = NodeFileType(coefficient=("coefficient", "R"), keys=("dim",),
                              required=("coefficient",), doc="resistance (or conductance) R")


class Conductor(Static):
    """Electric conductance ``G`` (S) between voltages: it receives a voltage ``v`` (the
    difference of the voltages on its sections, e.g. across a capacitor) and sends the
    current ``i = G v``; dissipated power ``G v²`` (W). A resistance ``R`` across a capacitor
    is ``Conductor(name, "1/R")``.

    It is the same static block as ``Resistor(name, G)`` there; unlike a resistor it refuses
    to sit between currents, where its coefficient would act as a resistance (the graph's
    validation raises :class:`~pog.errors.CoefficientError`).
    """

    type_name = "conductor"
    model_file = NodeFileType(coefficient=("coefficient", "G"), keys=("dim",),
                              required=("coefficient",),
                              doc="conductance G (S) between voltages: i = G v")
    #: the kind of the power variables it must receive
    receives = EFFORT


class NonlinearStatic(Node):
    """Nonlinear static map: output ``= f(v)`` with ``v`` the sum of the block's inputs.

    ``function`` is an expression in the symbol named ``input`` (default ``v``), for instance
    ``"b_c*sign(v)"``. The term is kept explicit in the model's nonlinear vector, never
    linearised. For the block to dissipate, ``v · f(v) ≥ 0``.
    """

    role = "static"
    type_name = "nonlinear"
    model_file = NodeFileType(keys=("function", "input"), required=("function",),
                              doc="nonlinear static map f(v), v named by input")
    quantity = "nonlinear dissipation"

    def __init__(self, name: str, function: Any, *, input: str | sp.Symbol = "v",
                 description: str = ""):
        super().__init__(name, description=description)
        if isinstance(input, sp.Symbol):  # a placeholder of the library's own maps
            self.input, self._v = input.name, input
        else:
            self.input = check_name(input, f"node {name!r} input")
            self._v = sp.Symbol(self.input)
        self.function = parse_expression(function, symbols={self.input: self._v},
                                         where=f"node {name!r} function")

    dim = 1

    def output(self, v: sp.Basic) -> sp.Basic:
        """``f(v)`` for an input expression ``v``."""
        return self.function.xreplace({self._v: v})

    def expressions(self) -> Iterator[sp.Basic]:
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
    model_file = NodeFileType(coefficient=("coefficient", "b"), required=("coefficient",),
                              doc="Coulomb friction b sgn(v)")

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
    model_file = NodeFileType(coefficient=("coefficient", "b"), required=("coefficient",),
                              doc="quadratic drag b sgn(v) v^2")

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
    model_file = NodeFileType(coefficient=("gain", "K"), keys=("gyrator",), required=("gain",),
                              doc="connection block: gain K (out x in), gyrator = true|false")

    def __init__(self, name: str, gain: Any, *, gyrator: bool = False, description: str = ""):
        super().__init__(name, description=description)
        self.gain = _as_matrix(gain, f"node {name!r} gain")
        self.gyrator = bool(gyrator)

    @property
    def dim_in(self) -> int:
        return self.gain.cols

    @property
    def dim_out(self) -> int:
        return self.gain.rows

    def expressions(self) -> Iterator[sp.Basic]:
        yield from self.gain

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.gain = self.gain.xreplace(dict(mapping))
        return new


class Transformer(Connection):
    """Transformer (gear ratio, lever, electric transformer): keeps the variables' kind."""

    type_name = "transformer"
    model_file = NodeFileType(coefficient=("gain", "K"), required=("gain",),
                              doc="transformer (gear ratio): keeps the variables' kind")

    def __init__(self, name: str, gain: Any, *, description: str = ""):
        super().__init__(name, gain, gyrator=False, description=description)


class Gyrator(Connection):
    """Gyrator (motor constant ``K_q``, ``p² w_m L_se``): swaps flow and effort."""

    type_name = "gyrator"
    model_file = NodeFileType(coefficient=("gain", "K"), required=("gain",),
                              doc="gyrator (motor constant): swaps flow and effort")

    def __init__(self, name: str, gain: Any, *, description: str = ""):
        super().__init__(name, gain, gyrator=True, description=description)


class Source(Node):
    """Power source: an input ``u`` of the given ``kind`` on its sections.

    Its power-conjugate output ``y`` is defined so that ``uᵀ y`` is the power the source
    delivers into the graph (``y = Bᵀ x + D u``). A source on several sections imposes ``u``
    on each of them (a flow source driving a spring and a damper in parallel, a voltage
    source feeding two branches) and ``y`` is the signed sum of what they send back, so
    ``uᵀ y`` is the total power through them: the model of a unit connection block between
    the source and those sections.
    """

    role = "source"
    type_name = "source"
    # a source may drive several sections: its variable is common to all of them and its
    # conjugate output is their (signed) sum, as at a connection block's port
    max_sections = None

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

    def variable_names(self) -> list[str]:
        return list(self.inputs)

    def _rename(self, prefix, mapping):
        new = super()._rename(prefix, mapping)
        new.inputs = [f"{prefix}.{u}" for u in self.inputs]
        return new


class EffortSource(Source):
    """Effort source: force, torque or voltage input."""

    type_name = "effort_source"
    model_file = NodeFileType(keys=("input", "dim"),
                              doc="effort source (force, torque, voltage) input")

    def __init__(self, name: str, *, input: str | Sequence[str] | None = None,
                 dim: int | None = None, description: str = ""):
        super().__init__(name, kind=EFFORT, input=input, dim=dim, description=description)


class FlowSource(Source):
    """Flow source: velocity or current input."""

    type_name = "flow_source"
    model_file = NodeFileType(keys=("input", "dim"),
                              doc="flow source (velocity, current) input")

    def __init__(self, name: str, *, input: str | Sequence[str] | None = None,
                 dim: int | None = None, description: str = ""):
        super().__init__(name, kind=FLOW, input=input, dim=dim, description=description)


class Port(Node):
    """A power section left open, to be joined to another graph's port by composition."""

    role = "port"
    type_name = "port"
    model_file = NodeFileType(keys=("dim",),
                              doc="open section, joined to another graph's port by [[joins]]")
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
