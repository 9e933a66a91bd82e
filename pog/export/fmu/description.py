"""The ``modelDescription.xml`` of a pog unit (FMI 2.0): its variables, units and structure.

Variables, in value-reference order (the unit's C side, ``fmi2_unit.c``, reads the same
layout from ``fmu_data.h``): the states ``x`` (continuous, start values exact), their
derivatives ``der(x)``, the inputs ``u``, the outputs ``y``, the constant parameters ``p``
(tunable) and the discrete values of the control blocks (modes, table segments; local,
discrete). ``ModelStructure`` lists the outputs and derivatives with the states and inputs
each depends on, and the initial unknowns (derivatives, outputs) with the states, inputs and
parameters they depend on, from the sparse Jacobian pattern ``∂r/∂x`` of the generated code
and the symbols of each expression; a derivative ``ẋ = L⁻¹ r`` reads every row of ``r`` in
its block of ``L`` (the connected components of ``L``'s pattern: an over-estimate where
``L⁻¹`` of a block has zeros, which FMI allows).
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from typing import TYPE_CHECKING, Any, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np
import sympy as sp

from ...units import dimension

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["Variable", "Layout", "layout", "model_description", "fmi_unit"]

# the SI base units as FMI 2.0 BaseUnit attributes, in the order of pog.units' exponents
_BASE_ATTRS = ("m", "kg", "s", "A", "K", "mol", "cd", "rad")


@dataclasses.dataclass
class Variable:
    """One ``ScalarVariable``: ``vr`` its value reference, ``kind`` one of ``state``,
    ``derivative``, ``input``, ``output``, ``parameter``, ``discrete``."""

    name: str
    vr: int
    kind: str
    description: str = ""
    start: float | None = None
    unit: str = ""
    derivative_of: int | None = None  # the 1-based index of the state (a derivative)


@dataclasses.dataclass
class Layout:
    """The unit's variables and the indices of the discrete values ``w`` it shows."""

    variables: list[Variable]
    w_local: list[int]

    def index(self, kind: str) -> list[int]:
        """The 1-based ``ScalarVariable`` indices of the variables of ``kind``."""
        return [i + 1 for i, v in enumerate(self.variables) if v.kind == kind]


#: the names of derived SI units, by their base-unit exponents (a torque and an energy share
#: theirs: N.m, the more common of the two in a POG)
_NAMED = {(("kg", 1), ("m", 2), ("s", -3), ("A", -1)): "V",
          (("kg", 1), ("m", 2), ("s", -3), ("A", -2)): "Ohm",
          (("kg", 1), ("m", 2), ("s", -2), ("A", -2)): "H",
          (("kg", -1), ("m", -2), ("s", 4), ("A", 2)): "F",
          (("kg", 1), ("m", 1), ("s", -2)): "N", (("kg", 1), ("m", 2), ("s", -2)): "N.m",
          (("kg", 1), ("m", 2), ("s", -3)): "W", (("kg", 1), ("m", -1), ("s", -2)): "Pa",
          (("m", 1), ("s", -1)): "m/s", (("s", -1),): "1/s"}


def fmi_unit(unit: str) -> tuple[str, dict[str, int]] | None:
    """The SI unit of pog's value of a quantity written in ``unit`` as an FMI unit: its
    name in Modelica's syntax (``V``, ``N.m``, else the base units ``kg.m2.s-2.A-2``) and
    its ``BaseUnit`` exponents; ``None`` for a blank or dimensionless unit (pog stores
    every value in SI)."""
    if not unit.strip():
        return None
    try:
        d = dimension(unit)
    except Exception:  # noqa: BLE001 - a unit pog read once; no FMI unit rather than fail
        return None
    exps = dict(zip(_BASE_ATTRS, d.exponents[:len(_BASE_ATTRS)]))
    exps = {k: v for k, v in exps.items() if v}
    if not exps:
        return None
    order = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    named = _NAMED.get(tuple((k, exps[k]) for k in order if k in exps))
    if named:
        return named, exps
    name = ".".join(k + ("" if exps[k] == 1 else str(exps[k])) for k in order if k in exps)
    return name, exps


def layout(compiled: Any, x0: ArrayLike, u0: ArrayLike, p0: ArrayLike,
           descriptions: dict[str, str], units: dict[str, str]) -> Layout:
    """The variables of the unit of ``compiled`` with their start values."""
    n = compiled.n
    x0, u0, p0 = (np.asarray(a, dtype=float) for a in (x0, u0, p0))
    vs: list[Variable] = []
    for i, name in enumerate(compiled.state_names):
        vs.append(Variable(name, i, "state", descriptions.get(name, "state"), float(x0[i]),
                           units.get(name, "")))
    for i, name in enumerate(compiled.state_names):
        unit = units.get(name, "")
        vs.append(Variable(f"der({name})", n + i, "derivative", f"time derivative of {name}",
                           unit=f"{unit} s^-1" if unit else "", derivative_of=i + 1))
    vr = 2 * n
    for i, name in enumerate(compiled.input_names):
        vs.append(Variable(name, vr, "input", descriptions.get(name, "input"), float(u0[i])))
        vr += 1
    for name in compiled.output_names:
        vs.append(Variable(name, vr, "output", descriptions.get(name, "output")))
        vr += 1
    for i, name in enumerate(compiled.parameter_names):
        vs.append(Variable(name, vr, "parameter", descriptions.get(name, ""), float(p0[i]),
                           units.get(name, "")))
        vr += 1
    taken = {v.name for v in vs}
    shown = sorted(set(compiled.discrete_init) | {i for s in compiled.schedules
                                                  for v in s.sets for i in v}
                   | {i for d in compiled.discrete_events for i in d.set})
    w_local = []
    for i in shown:
        name = compiled.runtime_names[i]
        if name in taken:
            continue
        vs.append(Variable(name, vr, "discrete", "discrete value of a control block"))
        taken.add(name)
        w_local.append(i)
        vr += 1
    return Layout(vs, w_local)


def _components(n: int, rows: Sequence[int], cols: Sequence[int]) -> list[int]:
    """The connected component of each index 0..n-1 in the pattern (rows, cols)."""
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in zip(rows, cols):
        a, b = find(int(i)), find(int(j))
        if a != b:
            parent[a] = b
    return [find(i) for i in range(n)]


def dependencies(compiled: Any, spec: Any, lay: Layout) -> dict[str, list[list[list[int]]]]:
    """For each derivative and output, the 1-based indices of the states and inputs it
    depends on (``"continuous"``) and of the states, inputs and parameters
    (``"initial"``)."""
    n = compiled.n
    states = lay.index("state")
    inputs = lay.index("input")
    params = lay.index("parameter")
    sym_index: dict[sp.Basic, tuple[str, int]] = {}
    for k, s in enumerate(spec.inputs):
        sym_index[s] = ("u", inputs[k])
    for k, s in enumerate(spec.parameter_symbols.values()):
        sym_index[s] = ("p", params[k])
    for k, s in enumerate(spec.states):
        sym_index[s] = ("x", states[k])

    def reads(e: Any) -> set[tuple[str, int]]:
        return {sym_index[s] for s in sp.sympify(e).free_symbols if s in sym_index}

    row_x: list[set[tuple[str, int]]] = [set() for _ in range(n)]
    for i, j in zip(compiled.meta["jac_rows"], compiled.meta["jac_cols"]):
        row_x[i].add(("x", states[j]))
    row = [row_x[i] | {r for r in reads(e) if r[0] != "x"} for i, e in enumerate(spec.rhs)]
    L = sp.SparseMatrix(spec.L).todok()
    comp = _components(n, [i for i, _ in L], [j for _, j in L])
    block: dict[int, set[tuple[str, int]]] = {}
    for i in range(n):
        block.setdefault(comp[i], set()).update(row[i])
    for (i, _), e in L.items():
        block[comp[i]].update(reads(e))
    der = [block[comp[i]] for i in range(n)]
    out = [reads(e) for e in spec.outputs]

    def split(s: set[tuple[str, int]]) -> list[list[int]]:
        cont = sorted(k for kind, k in s if kind in ("x", "u"))
        return [cont, sorted(k for _, k in s)]

    return dict(derivatives=[split(s) for s in der], outputs=[split(s) for s in out])


def _attrs(**kv: Any) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in kv.items() if v is not None)


def _num(v: float) -> str:
    if math.isinf(v):
        return "1e308" if v > 0 else "-1e308"
    return repr(float(v))


def _unknown(index: int, deps: list[int]) -> str:
    return f'      <Unknown index="{index}" dependencies="{" ".join(map(str, deps))}"/>\n'


def model_description(*, name: str, identifier: str, guid: str, description: str,
                      version: str, lay: Layout, deps: dict, n_events: int, me: bool,
                      cs: bool, sources: Sequence[str], start: float, stop: float,
                      tolerance: float) -> str:
    """The text of ``modelDescription.xml``."""
    units: dict[str, dict[str, int]] = {}
    for v in lay.variables:
        u = fmi_unit(v.unit) if v.unit else None
        v.unit = ""
        if u is not None:
            units[u[0]] = u[1]
            v.unit = u[0]
    files = "".join(f'      <File name="{f}"/>\n' for f in sources)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    out = ['<?xml version="1.0" encoding="UTF-8"?>\n',
           f'<fmiModelDescription{_attrs(fmiVersion="2.0", modelName=name, guid=guid)}'
           f'{_attrs(description=description or None, generationTool=f"pog {version}")}'
           f'{_attrs(generationDateAndTime=stamp, variableNamingConvention="flat")}'
           f' numberOfEventIndicators="{n_events}">\n']
    common = _attrs(modelIdentifier=identifier, canGetAndSetFMUstate="false",
                    canSerializeFMUstate="false", providesDirectionalDerivative="false")
    if me:
        out.append(f"  <ModelExchange{common}>\n    <SourceFiles>\n{files}"
                   "    </SourceFiles>\n  </ModelExchange>\n")
    if cs:
        out.append(f'  <CoSimulation{common} canHandleVariableCommunicationStepSize="true">\n'
                   f"    <SourceFiles>\n{files}    </SourceFiles>\n  </CoSimulation>\n")
    if units:
        out.append("  <UnitDefinitions>\n")
        for uname, exps in sorted(units.items()):
            out.append(f'    <Unit name="{uname}">\n      <BaseUnit'
                       f'{_attrs(**exps)}/>\n    </Unit>\n')
        out.append("  </UnitDefinitions>\n")
    out.append(f'  <DefaultExperiment startTime="{_num(start)}" stopTime="{_num(stop)}" '
               f'tolerance="{_num(tolerance)}"/>\n')
    out.append("  <ModelVariables>\n")
    for k, v in enumerate(lay.variables, start=1):
        causality, variability, start_kind = {
            "state": ("local", "continuous", "exact"),
            "derivative": ("local", "continuous", None),
            "input": ("input", "continuous", None),
            "output": ("output", "continuous", None),
            "parameter": ("parameter", "tunable", "exact"),
            "discrete": ("local", "discrete", "calculated"),
        }[v.kind]
        real = _attrs(unit=v.unit or None,
                      start=_num(v.start) if v.start is not None else None,
                      derivative=v.derivative_of)
        out.append(f"    <!-- {k} -->\n    <ScalarVariable{_attrs(name=v.name)}"
                   f'{_attrs(valueReference=v.vr, description=v.description or None)}'
                   f'{_attrs(causality=causality, variability=variability, initial=start_kind)}'
                   f">\n      <Real{real}/>\n    </ScalarVariable>\n")
    out.append("  </ModelVariables>\n  <ModelStructure>\n")
    outputs, ders = lay.index("output"), lay.index("derivative")
    if outputs:
        out.append("    <Outputs>\n")
        out += [_unknown(i, d[0]) for i, d in zip(outputs, deps["outputs"])]
        out.append("    </Outputs>\n")
    if ders:
        out.append("    <Derivatives>\n")
        out += [_unknown(i, d[0]) for i, d in zip(ders, deps["derivatives"])]
        out.append("    </Derivatives>\n")
    unknowns = sorted([*zip(ders, deps["derivatives"]), *zip(outputs, deps["outputs"])])
    if unknowns:
        out.append("    <InitialUnknowns>\n")
        out += [_unknown(i, d[1]) for i, d in unknowns]
        out.append("    </InitialUnknowns>\n")
    out.append("  </ModelStructure>\n</fmiModelDescription>\n")
    return "".join(out)
