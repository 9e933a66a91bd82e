"""Gear sets from the radius matrix: bodies and meshes → ``R`` → the POG model and its rigid
reduction.

A gear set is a set of bodies (carriers, suns, rings, planets, fixed-axis gears; a compound
body carries one radius per mesh) joined by meshes. Each mesh ``k`` has a stiffness
``K_k`` and a damping ``b_k`` in parallel and deflects at the relative tangential speed of
its contact, row ``k`` of the **radius matrix** ``R`` (meshes × bodies). For a mesh between
bodies ``i`` and ``j`` whose axes are held by carrier ``c`` (or fixed), with ``s = +1`` for an
external mesh and ``s = −1`` for an internal one (``j`` the ring)::

    R[k, i] += r_i,   R[k, j] += s r_j,   R[k, c] += −(r_i + s r_j)

(times an optional row sign ``±1``, free: it fixes the sign of the mesh force). When a planet
is given its axis distance ("arm", the paper's ``r_c``) the carrier entry of its sun and ring
meshes is ``−s·arm`` instead, as in the paper's printed ``R``; then the geometry must agree:
``arm = r_p + r_s``, ``arm = r_r − r_p``. The model is the paper's eq. (2)::

    [J 0; 0 K⁻¹] [ẇ; Ḟ] = [−B_J − Rᵀ B_K R, −Rᵀ; R, 0] [w; F] + [I; 0] T,   y = w

and its rigid limit ``K → ∞`` (eq. (4)) is :func:`pog.reduce.reduce_rigid` of every mesh:
``L1 = Q1ᵀ J Q1``, ``A1 = −Q1ᵀ B_J Q1``, ``B1 = Q1ᵀ``, ``R Q1 = 0``.

Geometric consistency is checked before any algebra (:meth:`GearSet.geometry`): a planet's
axis distance must be one number whichever of its meshes with a sun or a ring defines it
(``r_r1 = 2 r_p + r_s``), an explicit arm must match it, two meshing planets must fit
(``|a_1 − a_2| ≤ r_p1 + r_p2 ≤ a_1 + a_2``), and with a user-given ``R`` the locked motion
must be a solution on every carrier mesh (``R 1 = 0``). A violation raises
:class:`~pog.errors.GeometryError` naming the relation and both values, unless
``check_geometry=False`` (or ``"warn"``).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from typing import Any, Iterable, Mapping, Sequence

import sympy as sp

from ..errors import GeometryError, ModelError, ParameterError, ReductionError
from ..expr import parse_expression
from ..graph import (Damper, EffortSource, Graph, Inertia, Parameter, Port, Spring,
                     Transformer)
from ..names import suggest
from ..symbolic import Model, derive
from .gear_geometry import (GeometryRelation, GeometryWarning, equality, fmt_rel, solved,
                            triangle, txt)
from .transform import ReducedModel
from .rigid import reduce_rigid

__all__ = ["GearSet", "GearBody", "Mesh", "GeometryRelation", "GeometryWarning"]

_ROLES = ("carrier", "sun", "ring", "planet", "gear")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*")
_AUTO: Any = object()


@dataclasses.dataclass(frozen=True)
class GearBody:
    """A rigid body of a gear set: inertia ``J`` (kg m²), bearing friction ``b``
    (N m s/rad, or ``None``), its radii (m; one per mesh for a compound body), the carrier
    holding its axis (planets) and, optionally, that axis's distance from the carrier's
    axis (``arm``, m). ``count`` identical planets on equally spaced axes share this one
    column: they turn alike, so their inertia and friction are ``count`` times one planet's."""

    name: str
    role: str
    J: sp.Expr
    b: sp.Expr | None
    radii: tuple[sp.Expr, ...]
    carrier: str | None = None
    arm: sp.Expr | None = None
    input: bool = True
    state: str = ""
    description: str = ""
    count: int = 1


@dataclasses.dataclass(frozen=True)
class Mesh:
    """A tooth contact between ``first`` and ``second`` with stiffness ``K`` (N/m) and damping
    ``b`` (N s/m, or ``None``); ``radii`` are the two bodies' radii at this mesh (m),
    ``carrier`` the body holding both axes (``None``: fixed axes), ``sign`` the row sign.
    A mesh of a planet set of ``count`` planets stands for ``count`` identical contacts in
    parallel: stiffness and damping ``count`` times one contact's, force the sum of theirs."""

    name: str
    first: str
    second: str
    internal: bool
    radii: tuple[sp.Expr, sp.Expr]
    carrier: str | None
    stiffness: sp.Expr
    damping: sp.Expr | None
    sign: int = 1
    count: int = 1


def _check(name: Any, what: str) -> None:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ModelError(f"invalid {what} name {name!r}", where=str(name),
                         hint="a name starts with a letter and holds letters, digits and single "
                              "underscores, e.g. ps or p2r")


def _near(name: str, candidates: Iterable[str]) -> str:
    """The "did you mean" hint for a name of this gear set."""
    return suggest(name, candidates, empty="known: none yet")


class GearSet:
    """Builder of a gear set: bodies, meshes, their parameters → ``R``, eq. (2), eq. (4).

    A simple set (columns ``c, s, r, p``)::

        gs = GearSet("simple")
        gs.carrier("c"); gs.sun("s"); gs.ring("r"); gs.planet("p", carrier="c")
        gs.mesh("sp", "p", "s"); gs.mesh("pr", "p", "r", internal=True)
        gs.radius_matrix()   # [[-r_p - r_s, r_s, 0, r_p], [r_r - r_p, 0, -r_r, r_p]]
        gs.reduced(keep=["c", "r"])

    Names default from the body or mesh name ``x``: ``J_x``, ``b_x``, ``r_x``, state
    ``omega_x``, input ``T_x``; mesh ``k``: ``K_k``, ``b_k``, state ``F_k``. Parameter values
    (SI, or text with a unit) are declared with :meth:`parameter`, many at once with
    :meth:`declare` or ``parameters=``. ``planet(..., count=n)`` is a set of ``n`` identical
    planets; ``graph(ports=[...])`` leaves body shafts open to join a driveline.
    """

    def __init__(self, name: str = "gear_set", *, check_geometry: bool | str = True,
                 description: str = "", parameters: Mapping[str, Any] | None = None):
        if check_geometry not in (True, False, "warn"):
            raise ModelError(f"check_geometry={check_geometry!r}",
                             hint="True (raise), 'warn' or False")
        self.name = name
        self.description = description
        self.check = check_geometry
        self.bodies: dict[str, GearBody] = {}
        self.meshes: dict[str, Mesh] = {}
        self.parameters: dict[str, Parameter] = {}
        self._explicit_R: sp.Matrix | None = None
        self._carrier_cols: tuple[str, ...] = ()
        self._violations: list[GeometryRelation] = []
        if parameters:
            self.declare(parameters)

    # -- parameters ---------------------------------------------------------------------
    def parameter(self, name: str, value: Any = None, *, unit: str | None = None,
                  description: str = "", replace: bool = False) -> sp.Symbol:
        """Declare a parameter (value in SI, text with a unit such as ``"7.6 cm"``, or
        ``None``) and return its symbol."""
        scratch = Graph("scratch")
        if name in self.parameters and not replace:
            raise ParameterError(f"parameter {name!r} is declared twice", where=name,
                                 hint="pass replace=True to change it, or use set_value")
        sym = scratch.parameter(name, value, unit=unit, description=description)
        self.parameters[name] = scratch.parameters[name]
        return sym

    def declare(self, values: Mapping[str, Any] | None = None, /, *, unit: str | None = None,
                **more: Any) -> dict[str, sp.Symbol]:
        """Declare several parameters at once, ``{name: value}`` and/or by keyword, all in
        ``unit`` if given (``gs.declare(J_c=0.047, J_p=0.63e-3, unit="kg m^2")``,
        ``gs.declare(r_p="3.4 cm", r_s="4.2 cm")``); returns their symbols by name."""
        items = {**dict(values or {}), **more}
        return {k: self.parameter(k, v, unit=unit) for k, v in items.items()}

    def set_value(self, name: str, value: Any) -> None:
        """Change a declared parameter's value (SI, or text with a unit)."""
        if name not in self.parameters:
            raise ParameterError(f"unknown parameter {name!r} of gear set {self.name!r}",
                                 where=name, hint=_near(name, self.parameters))
        scratch = Graph("scratch")
        scratch.parameters[name] = self.parameters[name]
        scratch.set_value(name, value)
        self.parameters[name] = scratch.parameters[name]

    # -- bodies ---------------------------------------------------------------------------
    def body(self, name: str, role: str, J: Any = None, *, radius: Any = None,
             radii: Sequence[Any] | None = None, b: Any = _AUTO, carrier: str | None = None,
             arm: Any = None, input: bool = True, state: str | None = None,
             description: str = "", count: int = 1) -> GearBody:
        """Add a body. ``role`` is ``carrier``, ``sun``, ``ring``, ``planet`` (needs
        ``carrier=``) or ``gear`` (a fixed-axis gear). A compound body (the paper's ring with
        inner ``r_r1`` and outer ``r_r2`` teeth, a stepped planet) takes ``radii=[...]``;
        each mesh then says which radius it uses. ``b=None`` drops the bearing friction,
        ``input=False`` the body's torque input (no source ``T_x``: a planet, an idler, a
        body driven only through its meshes). ``count=n`` (planets only) makes the body a set
        of ``n`` identical planets turning alike: inertia ``n J``, friction ``n b``, and each
        of its meshes ``n`` contacts in parallel."""
        _check(name, "body")
        if role not in _ROLES:
            raise ModelError(f"body {name!r}: unknown role {role!r}", where=name,
                             hint="one of " + ", ".join(_ROLES))
        if name in self.bodies:
            raise ModelError(f"body {name!r} is defined twice", where=name)
        if self._explicit_R is not None:
            raise ModelError("this gear set was given its radius matrix directly",
                             hint="build it either from bodies and meshes or from R")
        where = f"body {name!r}"
        Jx = parse_expression(J if J is not None else f"J_{name}", where=where)
        bx = None if b is None or b is False else parse_expression(
            f"b_{name}" if b is _AUTO else b, where=where)
        if role == "carrier":
            if radius is not None or radii is not None:
                raise ModelError(f"{where}: a carrier has no teeth, so no radius", where=name,
                                 hint="give the planet's axis distance as arm= of the planet")
            rs: tuple[sp.Expr, ...] = ()
        else:
            if radius is not None and radii is not None:
                raise ModelError(f"{where}: give radius= or radii=, not both", where=name)
            if radii is not None:
                rs = tuple(parse_expression(r, where=where) for r in radii)
                if not rs:
                    raise ModelError(f"{where}: radii=[] is empty", where=name)
            else:
                rs = (parse_expression(radius if radius is not None else f"r_{name}",
                                       where=where),)
        if role == "planet":
            if carrier is None:
                raise ModelError(f"{where}: a planet needs carrier=", where=name,
                                 hint="name the carrier that holds its axis")
            if carrier not in self.bodies or self.bodies[carrier].role != "carrier":
                raise ModelError(f"{where}: carrier {carrier!r} is not a carrier of this set",
                                 where=name, hint=_near(carrier, [k for k, v in
                                                                     self.bodies.items()
                                                                     if v.role == "carrier"]))
        elif carrier is not None or arm is not None:
            raise ModelError(f"{where}: only planets have carrier= and arm=", where=name)
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ModelError(f"{where}: count must be a positive whole number, got {count!r}",
                             where=name, hint="the number of identical planets, e.g. count=3")
        if count != 1 and role != "planet":
            raise ModelError(f"{where}: only a planet set has count=", where=name,
                             hint="count=n is n identical planets on one carrier")
        body = GearBody(name, role, Jx, bx, rs, carrier,
                        parse_expression(arm, where=where) if arm is not None else None,
                        bool(input), state or f"omega_{name}", description, count)
        self.bodies[name] = body
        return body

    def carrier(self, name: str, J: Any = None, **kw: Any) -> GearBody:
        """A carrier (holds planet axes, no teeth)."""
        return self.body(name, "carrier", J, **kw)

    def sun(self, name: str, J: Any = None, **kw: Any) -> GearBody:
        """A sun gear (external teeth, on the central axis)."""
        return self.body(name, "sun", J, **kw)

    def ring(self, name: str, J: Any = None, **kw: Any) -> GearBody:
        """A ring gear (internal teeth on the central axis; outer teeth as a second radius)."""
        return self.body(name, "ring", J, **kw)

    def planet(self, name: str, J: Any = None, *, carrier: str, **kw: Any) -> GearBody:
        """A planet (its axis on ``carrier``; ``arm=`` its distance from the central axis)."""
        return self.body(name, "planet", J, carrier=carrier, **kw)

    def gear(self, name: str, J: Any = None, **kw: Any) -> GearBody:
        """A gear on a fixed axis."""
        return self.body(name, "gear", J, **kw)

    # -- meshes ---------------------------------------------------------------------------
    def mesh(self, name: str, first: str, second: str, *, internal: bool = False,
             radii: Sequence[Any] | Mapping[str, Any] | None = None, stiffness: Any = None,
             damping: Any = _AUTO, sign: int = 1) -> Mesh:
        """Add a mesh between two bodies. ``internal=True`` for a ring's internal teeth (the
        ring is then ``j`` in the rule, whichever order is given). ``radii`` picks the radius
        of a compound body (``{"r": "r_r2"}`` or ``(r_first, r_second)``). The axes are held
        by the planets' carrier, or fixed. ``sign=-1`` flips the row (and the force)."""
        if self._explicit_R is not None:
            raise ModelError("this gear set was given its radius matrix directly")
        _check(name, "mesh")
        where = f"mesh {name!r}"
        if name in self.meshes:
            raise ModelError(f"{where} is defined twice", where=name)
        for b in (first, second):
            if b not in self.bodies:
                raise ModelError(f"{where}: no body {b!r}", where=name,
                                 hint=_near(b, self.bodies))
        if first == second:
            raise ModelError(f"{where}: a body cannot mesh with itself", where=name)
        if sign not in (1, -1):
            raise ModelError(f"{where}: sign must be +1 or -1, got {sign!r}", where=name)
        bi, bj = self.bodies[first], self.bodies[second]
        for bb in (bi, bj):
            if bb.role == "carrier":
                raise ModelError(f"{where}: {bb.name!r} is a carrier, which has no teeth",
                                 where=name, hint="mesh the planets it holds instead")
        if isinstance(radii, Mapping):
            unknown = set(radii) - {first, second}
            if unknown:
                raise ModelError(f"{where}: radii names bodies {sorted(unknown)} not in this mesh",
                                 where=name)
            pick = [radii.get(first), radii.get(second)]
        elif radii is not None:
            if len(radii) != 2:
                raise ModelError(f"{where}: radii=(r_{first}, r_{second}) takes two entries",
                                 where=name)
            pick = list(radii)
        else:
            pick = [None, None]
        rr = []
        for bb, p in zip((bi, bj), pick):
            if p is None:
                if len(bb.radii) > 1:
                    raise ModelError(
                        f"{where}: body {bb.name!r} has several radii "
                        f"({', '.join(map(str, bb.radii))}); say which one meshes here",
                        where=name, hint=f"radii={{{bb.name!r}: {str(bb.radii[0])!r}}}")
                rr.append(bb.radii[0])
            else:
                e = parse_expression(p, where=where)
                if e not in bb.radii:
                    raise ModelError(f"{where}: {e} is not a radius of body {bb.name!r}",
                                     where=name, hint="its radii: " +
                                     ", ".join(map(str, bb.radii)))
                rr.append(e)
        if internal:
            rings = [bb for bb in (bi, bj) if bb.role == "ring"]
            if len(rings) != 1:
                raise ModelError(f"{where}: an internal mesh joins a ring and one other body",
                                 where=name, hint="a ring's internal teeth mesh a planet (or a "
                                                  "pinion on a fixed axis)")
            if bi.role == "ring":  # the ring is j in the rule
                bi, bj = bj, bi
                rr = rr[::-1]
        carriers = {bb.carrier for bb in (bi, bj) if bb.role == "planet"}
        if len(carriers) > 1:
            raise ModelError(f"{where}: planets {bi.name!r} and {bj.name!r} sit on different "
                             f"carriers {sorted(carriers, key=str)}", where=name)
        carrier = carriers.pop() if carriers else None
        if carrier is not None:
            other = bj if bi.role == "planet" else bi
            if other.role == "gear":
                raise ModelError(f"{where}: planet axes move with carrier {carrier!r}, so a "
                                 f"planet cannot mesh with the fixed-axis gear {other.name!r}",
                                 where=name)
        else:
            central = [bb for bb in (bi, bj) if bb.role in ("sun", "ring")]
            if len(central) == 2:
                raise ModelError(f"{where}: {bi.name!r} and {bj.name!r} share the central axis "
                                 "and cannot mesh directly", where=name,
                                 hint="put planets between them")
        K = parse_expression(stiffness if stiffness is not None else f"K_{name}", where=where)
        d = None if damping is None or damping is False else parse_expression(
            f"b_{name}" if damping is _AUTO else damping, where=where)
        counts = {bb.count for bb in (bi, bj) if bb.role == "planet"}
        if len(counts) > 1:
            raise ModelError(f"{where}: planet sets {bi.name!r} (count={bi.count}) and "
                             f"{bj.name!r} (count={bj.count}) mesh but differ in number",
                             where=name, hint="meshing planets come in pairs: give both "
                                              "the same count")
        m = Mesh(name, bi.name, bj.name, bool(internal), (rr[0], rr[1]), carrier, K, d, sign,
                 counts.pop() if counts else 1)
        self.meshes[name] = m
        return m

    # -- the direct form ----------------------------------------------------------------------
    @classmethod
    def from_radius_matrix(cls, R: Any, bodies: Sequence[str], meshes: Sequence[str], *,
                           carriers: Sequence[str] = (), name: str = "gear_set",
                           check_geometry: bool | str = True,
                           parameters: Mapping[str, Any] | None = None,
                           inputs: Sequence[str] | None = None) -> "GearSet":
        """A gear set from a user-given radius matrix ``R`` (rows ``meshes``, columns
        ``bodies``; entries numbers, symbols or text). ``inputs`` names the bodies that get a
        torque input ``T_x`` (default: all). ``carriers`` names the carrier columns:
        on their rows the locked motion must solve ``R 1 = 0`` (the paper's ``r_c = r_p + r_s``
        and ``r_c = r_r1 − r_p``, hence ``r_r1 = 2 r_p + r_s``). Body ``x`` gets ``J_x``,
        ``b_x``, ``omega_x``, ``T_x``; mesh ``k`` gets ``K_k``, ``b_k``, ``F_k``."""
        gs = cls(name, check_geometry=check_geometry)
        try:
            M = sp.Matrix([[parse_expression(v, where="R") for v in row] for row in R]) \
                if not isinstance(R, sp.MatrixBase) else sp.Matrix(R)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"cannot read the radius matrix: {exc}", where="R") from None
        if M.shape != (len(meshes), len(bodies)):
            raise ModelError(f"R is {M.rows}×{M.cols} but there are {len(meshes)} meshes and "
                             f"{len(bodies)} bodies", where="R",
                             hint="rows are meshes, columns are bodies")
        for c in carriers:
            if c not in bodies:
                raise ModelError(f"carrier {c!r} is not one of the bodies", where=c,
                                 hint=_near(c, bodies))
        for p, v in (parameters or {}).items():
            gs.parameter(p, v)
        for b in bodies:
            _check(b, "body")
        for k in meshes:
            _check(k, "mesh")
        if len(set(bodies)) != len(bodies) or len(set(meshes)) != len(meshes):
            raise ModelError("repeated body or mesh names", where="R")
        for b in inputs or ():
            if b not in bodies:
                raise ModelError(f"inputs: {b!r} is not one of the bodies", where=str(b),
                                 hint=_near(b, bodies))
        for b in bodies:
            role = "carrier" if b in carriers else "gear"
            gs.bodies[b] = GearBody(b, role, sp.Symbol(f"J_{b}"), sp.Symbol(f"b_{b}"), (),
                                    None, None, inputs is None or b in inputs, f"omega_{b}")
        for k in meshes:
            gs.meshes[k] = Mesh(k, "", "", False, (sp.Integer(0), sp.Integer(0)), None,
                                sp.Symbol(f"K_{k}"), sp.Symbol(f"b_{k}"), 1)
        gs._explicit_R = M
        gs._carrier_cols = tuple(carriers)
        return gs

    # -- matrices -------------------------------------------------------------------------
    @property
    def body_names(self) -> list[str]:
        return list(self.bodies)

    @property
    def mesh_names(self) -> list[str]:
        return list(self.meshes)

    def radius_matrix(self) -> sp.Matrix:
        """``R`` (meshes × bodies, in the order they were added), by the rule above."""
        if self._explicit_R is not None:
            return sp.Matrix(self._explicit_R)
        if not self.meshes:
            raise ModelError(f"gear set {self.name!r} has no mesh", hint="add meshes with mesh()")
        col = {b: k for k, b in enumerate(self.bodies)}
        R = sp.zeros(len(self.meshes), len(self.bodies))
        for k, m in enumerate(self.meshes.values()):
            s = -1 if m.internal else 1
            ri, rj = m.radii
            R[k, col[m.first]] += m.sign * ri
            R[k, col[m.second]] += m.sign * s * rj
            if m.carrier is not None:
                R[k, col[m.carrier]] += m.sign * self._carrier_coefficient(m)
        return R

    def _carrier_coefficient(self, m: Mesh) -> sp.Expr:
        s = -1 if m.internal else 1
        ri, rj = m.radii
        planet = self._radial_planet(m)
        if planet is not None and planet.arm is not None:
            return -s * planet.arm
        return -(ri + s * rj)

    def _radial_planet(self, m: Mesh) -> GearBody | None:
        """The planet of a mesh between a planet and a body on the central axis (sun, ring)."""
        bi, bj = self.bodies[m.first], self.bodies[m.second]
        if bi.role == "planet" and bj.role in ("sun", "ring"):
            return bi
        if bj.role == "planet" and bi.role in ("sun", "ring"):
            return bj
        return None

    def _diag(self, attr: str, of: str) -> sp.Matrix:
        items = self.bodies.values() if of == "bodies" else self.meshes.values()
        return sp.diag(*[x.count * getattr(x, attr) if getattr(x, attr) is not None else 0
                         for x in items])

    @property
    def J(self) -> sp.Matrix:
        """Inertia matrix ``diag(J_c, …)`` (kg m²; a planet set of ``n``: ``n J_p``)."""
        return self._diag("J", "bodies")

    @property
    def B_J(self) -> sp.Matrix:
        """Bearing friction ``diag(b_c, …)`` (N m s/rad)."""
        return self._diag("b", "bodies")

    @property
    def K(self) -> sp.Matrix:
        """Mesh stiffness ``diag(K_ps, …)`` (N/m; ``n K`` on the meshes of a planet set)."""
        return self._diag("stiffness", "meshes")

    @property
    def B_K(self) -> sp.Matrix:
        """Mesh damping ``diag(b_ps, …)`` (N s/m)."""
        return self._diag("damping", "meshes")

    # -- geometry -------------------------------------------------------------------------
    def geometry(self) -> list[GeometryRelation]:
        """Every geometric relation the radii must satisfy, evaluated with the parameter
        values (see the module docstring)."""
        vals = {p.symbol: p.value for p in self.parameters.values() if p.value is not None}
        units = {p.symbol: p.unit for p in self.parameters.values()}
        rels: list[GeometryRelation] = []
        if self._explicit_R is not None:
            rels.extend(self._locked_motion_relations(vals, units))
            return rels
        for m in self.meshes.values():
            planet = self._radial_planet(m)
            if planet is None or planet.arm is None:
                continue
            implied = self._implied_arm(m, planet)
            rels.append(equality(sp.Eq(planet.arm, implied, evaluate=False),
                                  f"mesh {m.name}: the axis of planet {planet.name!r} lies at "
                                  f"{txt(implied)} from the central axis", vals, units))
        by_planet: dict[str, list[Mesh]] = {}
        for m in self.meshes.values():
            planet = self._radial_planet(m)
            if planet is not None:
                by_planet.setdefault(planet.name, []).append(m)
        for pname, ms in by_planet.items():
            planet = self.bodies[pname]
            for a, b in zip(ms, ms[1:]):
                e1, e2 = self._implied_arm(a, planet), self._implied_arm(b, planet)
                if sp.expand(e1 - e2) == 0:
                    continue
                eq = solved(sp.Eq(e2, e1, evaluate=False), self._other_radius(b, planet))
                rels.append(equality(eq, f"meshes {a.name}, {b.name}: planet {pname!r} "
                                          "meshes both at one axis distance", vals, units))
        for m in self.meshes.values():
            bi, bj = self.bodies[m.first], self.bodies[m.second]
            if bi.role == "planet" and bj.role == "planet":
                a1, a2 = self._arm_of(bi), self._arm_of(bj)
                if a1 is None or a2 is None:
                    continue
                d = m.radii[0] + m.radii[1]
                rels.append(triangle(a1, a2, d, f"mesh {m.name}: planets {bi.name!r} and "
                                                  f"{bj.name!r} must fit between their axes",
                                      vals, units))
        return rels

    def _implied_arm(self, m: Mesh, planet: GearBody) -> sp.Expr:
        s = -1 if m.internal else 1
        r_planet = m.radii[0] if m.first == planet.name else m.radii[1]
        r_other = m.radii[1] if m.first == planet.name else m.radii[0]
        return r_planet + s * r_other if s == 1 else r_other - r_planet

    def _other_radius(self, m: Mesh, planet: GearBody) -> sp.Expr:
        return m.radii[1] if m.first == planet.name else m.radii[0]

    def _arm_of(self, planet: GearBody) -> sp.Expr | None:
        if planet.arm is not None:
            return planet.arm
        for m in self.meshes.values():
            if self._radial_planet(m) is planet:
                return self._implied_arm(m, planet)
        return None

    def _locked_motion_relations(self, vals, units) -> list[GeometryRelation]:
        R = self._explicit_R
        assert R is not None, "called for an explicit R only"
        cols = list(self.bodies)
        rels = []
        per_carrier: dict[str, list[tuple[int, sp.Expr, sp.Expr]]] = {}
        for c in self._carrier_cols:
            jc = cols.index(c)
            for k, mname in enumerate(self.meshes):
                rc = R[k, jc]
                if rc == 0:
                    continue
                rest = sum((R[k, j] for j in range(R.cols) if j != jc), sp.Integer(0))
                lhs, rhs = rc, -rest
                if lhs.could_extract_minus_sign():
                    lhs, rhs = -lhs, -rhs
                rhs = sp.expand(rhs)
                if sp.expand(lhs - rhs) == 0:
                    continue
                rels.append(equality(sp.Eq(lhs, rhs, evaluate=False), f"mesh {mname}: locked motion on "
                                      f"carrier {c!r} (R·1 = 0)", vals, units))
                per_carrier.setdefault(c, []).append((k, lhs, rhs))
        for c, items in per_carrier.items():
            for (k1, l1, r1), (k2, l2, r2) in zip(items, items[1:]):
                if sp.expand(l1 - l2) != 0:
                    continue
                only = sorted(r2.free_symbols - r1.free_symbols, key=str)
                if not only:
                    continue
                eq = solved(sp.Eq(r2, r1, evaluate=False), only[0])
                names = list(self.meshes)
                rels.append(equality(eq, f"meshes {names[k1]}, {names[k2]}: one axis "
                                          f"distance {txt(l1)} for both", vals, units))
        return rels

    def check_geometry(self) -> list[GeometryRelation]:
        """Raise :class:`~pog.errors.GeometryError` (or warn, per ``check_geometry``) if a
        relation is violated; return all relations."""
        rels = self.geometry()
        bad = [r for r in rels if r.holds is False]
        if bad and self.check:
            text = "; ".join(r.describe() for r in bad)
            msg = f"gear set {self.name!r}: inconsistent geometry: {text}"
            hint = ("fix the radii, or build with check_geometry=False (or 'warn') to use "
                    "them anyway: the locked motion is then not a solution of R w = 0, and "
                    "GearSet.residuals() and the model's history report the residuals")
            if self.check == "warn":
                warnings.warn(f"{msg} ({hint})", GeometryWarning, stacklevel=3)
            else:
                raise GeometryError(msg, where=", ".join(fmt_rel(r.relation) for r in bad),
                                    hint=hint)
        return rels

    # -- models -------------------------------------------------------------------------
    def graph(self, *, ports: Sequence[str] | Mapping[str, str] | bool = ()) -> Graph:
        """The power-oriented graph of the elastic gear set (eq. (2)): per body an inertia
        (``count`` planets: ``count·J``), its bearing damper and a torque source; per mesh a
        spring and a damper in parallel (``count`` contacts: ``count·K``, ``count·b``),
        joined to the bodies by connection blocks of gain ``R[k, i]``.

        ``ports`` names bodies whose shaft is left open as a :class:`~pog.graph.Port`
        ``<body>_shaft`` (instead of their torque source), to join a driveline to them with
        :meth:`Graph.include` and :meth:`Graph.join` (``True``: every body). Power enters the
        set through such a port; ``{"r": "out"}`` orients it out of the set (``"in"``, the
        default, into it). A port's section ends at the body's inertia, which imposes a
        speed: the joined side must send a torque (an elastic shaft, a torque source)."""
        check = self.check_geometry()
        R = self.radius_matrix()
        shafts = self._ports(ports)
        g = Graph(self.name, description=self.description)
        for p in self.parameters.values():
            g.parameters[p.name] = p
        for b in self.bodies.values():
            n = b.count
            g.add(Inertia(b.name, n * b.J, state=b.state, description=b.description or
                          f"{b.role} {b.name}" + (f" ({n} planets)" if n > 1 else "")))
            if b.b is not None and b.b != 0:
                g.add(Damper(f"{b.name}_bearing", n * b.b,
                             description=f"bearing friction of {b.name}"))
                g.connect(b.name, f"{b.name}_bearing")
            if b.name in shafts:
                g.add(Port(f"{b.name}_shaft", description=f"shaft of {b.name}"))
                ends = (f"{b.name}_shaft", b.name)
                g.connect(*(ends if shafts[b.name] == "in" else ends[::-1]))
            elif b.input:
                g.add(EffortSource(f"T_{b.name}", input=f"T_{b.name}",
                                   description=f"torque on {b.name}"))
                g.connect(f"T_{b.name}", b.name)
        cols = list(self.bodies)
        for k, m in enumerate(self.meshes.values()):
            n = m.count
            g.add(Spring(m.name, n * m.stiffness, state=f"F_{m.name}",
                         description=f"mesh {m.name} stiffness" +
                                     (f" ({n} contacts)" if n > 1 else "")))
            damper = None
            if m.damping is not None and m.damping != 0:
                damper = g.add(Damper(f"{m.name}_damping", n * m.damping,
                                      description=f"mesh {m.name} damping")).name
            for j, bname in enumerate(cols):
                if R[k, j] == 0:
                    continue
                tname = f"{m.name}_{bname}"
                g.add(Transformer(tname, R[k, j], description=f"radius of {bname} at mesh "
                                                              f"{m.name}"))
                g.chain(bname, tname, m.name)
                if damper:
                    g.connect(tname, damper)
        self._violations = [r for r in check if r.holds is False]
        return g

    def _ports(self, ports: Sequence[str] | Mapping[str, str] | bool) -> dict[str, str]:
        if ports is True:
            return {b: "in" for b in self.bodies}
        if ports is False or ports is None:
            return {}
        out = dict(ports) if isinstance(ports, Mapping) else {b: "in" for b in ports}
        for b, way in out.items():
            if b not in self.bodies:
                raise ModelError(f"ports: {b!r} is not a body of gear set {self.name!r}",
                                 where=str(b), hint=_near(str(b), self.bodies))
            if way not in ("in", "out"):
                raise ModelError(f"ports: {b!r} is oriented {way!r}", where=str(b),
                                 hint="'in' (power enters the set there) or 'out'")
        return out

    def model(self) -> Model:
        """The elastic model, eq. (2) (``pog.derive(self.graph())``). Built with
        ``check_geometry=False`` or ``"warn"`` from radii that contradict each other, its
        ``history`` says which relations are violated and by how much (their residuals)."""
        m = derive(self.graph())
        if self._violations:
            note = "geometry not consistent (built anyway): " + "; ".join(
                r.describe() for r in self._violations)
            m = dataclasses.replace(m, history=(*m.history, note))
        return m

    def residuals(self) -> dict[str, float | None]:
        """Each geometric relation's residual ``lhs − rhs`` (m; 0 where it holds, ``None``
        without values), by its text: what an opt-out (``check_geometry=False``) accepts,
        e.g. ``{"r_c = r_p + r_s": -0.001}`` for the paper's printed ``r_c = 7.5 cm``."""
        return {fmt_rel(r.relation): r.residual for r in self.geometry()}

    def _keep_states(self, keep) -> list[str] | None:
        if keep is None:
            return None
        out = []
        for k in keep:
            if k in self.bodies:
                out.append(self.bodies[k].state)
            else:
                out.append(k)
        return out

    def reduced(self, keep: Sequence[str] | None = None, *,
                values: Mapping[str, float] | None = None, name: str | None = None,
                simplify: bool | None = None) -> ReducedModel:
        """The rigid model ``K → ∞`` (eq. (4)) keeping the bodies (or states) ``keep`` as
        independent speeds; ``values``, ``name`` and ``simplify`` as in
        :func:`pog.reduce.reduce_rigid`."""
        return reduce_rigid(self.model(), list(self.meshes), keep=self._keep_states(keep),
                            values=values, name=name, simplify=simplify)

    def degrees_of_freedom(self) -> int:
        """Bodies − rank ``R`` (generic values)."""
        R = self.radius_matrix()
        return R.cols - _generic_rank(R)

    def Q1(self, keep: Sequence[str] | None = None, *, reduced: ReducedModel | None = None
           ) -> sp.Matrix:
        """``Q1`` (bodies × degrees of freedom) with ``w = Q1 w_keep``: the kinematics."""
        red = reduced if reduced is not None else self.reduced(keep)
        return red.Q1

    def steady_state(self, keep: Sequence[str] | None = None, *,
                     unloaded: Sequence[str] = (), reduced: ReducedModel | None = None
                     ) -> list[sp.Eq]:
        """The steady-state torque relations ``Q1ᵀ T = 0`` (eq. (5)): friction neglected, no
        acceleration. ``unloaded`` names bodies with no torque applied (the paper's planet and
        gear a), whose ``T`` is set to zero."""
        for u in unloaded:
            if u not in self.bodies:
                raise ModelError(f"steady_state: no body {u!r}", where=u,
                                 hint=_near(u, self.bodies))
        Q = self.Q1(keep, reduced=reduced)
        T = sp.Matrix([0 if (b in unloaded or not self.bodies[b].input)
                       else sp.Symbol(f"T_{b}") for b in self.bodies])
        return [sp.Eq(sp.expand(e), 0) for e in (Q.T * T)]

    def speed_ratio(self, output: str, input: str, *, fixed: str) -> sp.Expr:
        """``w_output / w_input`` with body ``fixed`` held (``w_fixed = 0``), exact; for a
        two-degree-of-freedom set with ``fixed`` the carrier this is the Willis ratio
        ``(w_out − w_c)/(w_in − w_c)``."""
        for b in (output, input, fixed):
            if b not in self.bodies:
                raise ModelError(f"speed_ratio: no body {b!r}", where=b,
                                 hint=_near(b, self.bodies))
        dof = self.degrees_of_freedom()
        if dof != 2:
            raise ReductionError(f"speed_ratio: gear set {self.name!r} has {dof} degree(s) of "
                                 "freedom; holding one body leaves a ratio only with 2",
                                 hint="for other sets read the kinematics off Q1()")
        red = self.reduced([fixed, input])
        row = list(self.bodies).index(output)
        T1 = red.Q1
        jin = [s.name for s in red.states].index(self.bodies[input].state)
        return sp.factor(sp.cancel(T1[row, jin]))

    def __repr__(self) -> str:
        return f"GearSet({self.name!r}, {len(self.bodies)} bodies, {len(self.meshes)} meshes)"


def _generic_rank(M: sp.Matrix) -> int:
    import numpy as np
    import random
    rng = random.Random(7)
    vals = {}
    for s in M.free_symbols:
        vals[s] = rng.uniform(0.7, 1.9)
    A = np.array(M.xreplace(vals).evalf(), dtype=float)
    return int(np.linalg.matrix_rank(A))
