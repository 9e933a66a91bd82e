"""The quasi-static (backward) model of the HEWL, derived from its power-oriented graphs.

Nothing here is written again by hand: the relations come from the same subsystem graphs
as the dynamic plant (:mod:`hewl.planetary`, :mod:`hewl.transmission`, :mod:`hewl.pmsm`),
derived and reduced with pog's public API.

**Mechanics.** :func:`mechanical_graph` joins the planetary set (its radius matrix, eq. (2)),
the transmission and vehicle (Fig. 5), the machines' rotors ``J_M`` and torque sources on
the carrier (``T_ice``), sun (``T_em2``) and gear ``m`` (``T_em1``). :func:`mechanical_model`
makes every mesh, rotor shaft and driveline spring rigid (``pog.reduce_rigid``, keeping
``w_c`` and ``w_r`` as eq. (3) does): the reduced model

    L1(R_q, M_v) ẋ1 = A1 x1 + B1 u,   x1 = [w_c, w_r],   u = [T_ice, T_em2, T_em1, F_l]

is eq. (4) with the rigid driveline attached to the ring (``L1`` then carries the vehicle
mass seen through ``R_q``, ``R_d``, ``R_r``). It is evaluated numerically for each gear
ratio and mass the cycle uses (:meth:`pog.Model.numeric`). With the cycle's vehicle speed
the ring speed is ``w_r = v R_d/(R_q R_r)`` and its acceleration follows; the engine point
``(w_c, T_c)`` is the control, held over a step (``ẇ_c = 0``: the engine's speed changes
between steps without an inertia term, the usual quasi-static simplification); the two
rows of (4) then give ``T_em2`` and ``T_em1`` (``B1`` on them is invertible: eq. (5) with
inertia and friction), and ``y = C x1`` the machines' speeds.

**Machines.** With vector control (``I_d = 0``) and steady currents, the rotor row of the
PMSM's d-q model gives ``I_q`` from the torque the machine delivers, ``T`` (its rotor
inertia is in the mechanics above): ``K_q I_q = T + b_M w + b_c tanh(w/w_eps) +
b_Mq sgn(w) w²``; the machine's power balance gives the power drawn from the DC bus,
``P = T w + Σ dissipation`` with the dissipation of every loss element of the PMSM's graph
(stator resistances, ``R_sq``, frictions) evaluated at ``(0, I_q, w)``. With the loss model
on (``loss_model = 1``) the machines' ``R_s`` and ``b_M`` are those of
:func:`hewl.plant.apply_loss_model`.

**DC/DC and supercapacitor.** The bus at steady voltage: the supercapacitor's power
``V_s I_s = P_em2 + P_em1 + P_pp/η_pd + R_L I_s²`` with ``R_L`` the converter's series resistance
of the loss model (0 without it), so ``I_s = (V_s − √(V_s² − 4 R_L P_bus))/(2 R_L)``; the one
state is the stored energy ``E = C_s V_s²/2``, ``Ė = −V_s I_s``.

**Mechanical losses, tyre, brake** (like for like with the closed loop,
:mod:`hewl.control`; with ``mech_losses`` and ``tyre_slip`` as there): the pumps' electric
drive ``η_pd`` (``eta_pd_el``), the gearbox/axle efficiency ``η_gb`` as a load at the rim
(:func:`axle_loss_force`), the ring at the rim speed of the slip tyre for the force it
carries (:func:`rim_speed`), and EM1's regeneration capped at ``brk.P_regen``, the
service brake taking the rest.

**Limits.** A control is infeasible when the engine torque is above its full-load curve,
a machine is beyond its envelope (``lim.T_em*`` up to base speed, then constant power
``lim.P_em*``, and ``lim.w_em*``), the supercapacitor current beyond ``lim.I_s``, or the
stored energy outside the window ``st.V_min`` … ``st.V_max``. Each limit is read from the
parameter values when it is there; one that is not is not applied, and
:meth:`QuasiStaticModel.limits_report` says so.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Mapping

import numpy as np
import pog
import pog.compile
from pog.compile.cache import sha256
from pog.graph.fingerprint import code_version, digest, file_digest
from pog.io import atomic_write

from .control import GRAVITY, gear_ratio_table
from .cycle import Cycle
from .engine import EngineMaps
from .params import defaults
from .planetary import MESHES
from .plant import apply_loss_model, join_mechanics, loss_coefficients, planetary_graph
from .pmsm import pmsm
from .transmission import transmission

__all__ = ["mechanical_graph", "mechanical_model", "QuasiStaticModel", "CycleDemand",
           "machine_relations", "LIMITS", "INPUTS", "MAX_STEPS"]

#: the mechanical model's inputs, in this order (N m, N m, N m, N)
INPUTS = ("T_ice", "T_em2", "T_em1", "F_l")
#: the limits the quasi-static model applies when their parameter is there (name → meaning)
LIMITS = {
    "lim.T_em1": "EM1 torque up to base speed (N m)",
    "lim.P_em1": "EM1 power above base speed (W)",
    "lim.w_em1": "EM1 maximum speed (rad/s)",
    "lim.T_em2": "EM2 torque up to base speed (N m)",
    "lim.P_em2": "EM2 power above base speed (W)",
    "lim.w_em2": "EM2 maximum speed (rad/s)",
    "lim.I_s": "supercapacitor current (A)",
    "st.V_min": "supercapacitor voltage window, lower end (V)",
    "st.V_max": "supercapacitor voltage window, upper end (V)",
}
#: most steps a cycle is cut into (a 5.5-hour cycle at 0.1 s): beyond, a typo in dt
MAX_STEPS = 200_000
_RIGID = tuple(f"pg.K{k}" for k in MESHES) + ("pg.Ksh2", "pg.Ksh1", "tr.Kt", "tr.Kw", "tr.Kv")


def _rotor(name: str) -> pog.Graph:
    """A machine's rotor for the mechanics: inertia ``J_M`` (state ``w_m``) driven by the
    torque the machine delivers ``T`` (its d-q side is :func:`machine_relations`)."""
    g = pog.Graph(name, description="machine rotor driven by its delivered torque")
    g.parameter("J_M", None, unit="kg m^2", description="rotor inertia")
    g.add(pog.Inertia("J", "J_M", state="w_m", description="rotor inertia"),
          pog.EffortSource("T", input="T", description="torque the machine delivers"),
          pog.Port("shaft", description="rotor shaft"))
    g.connect("T", "J")
    g.connect("J", "shaft")
    return g


def mechanical_graph() -> pog.Graph:
    """The HEWL's mechanics as one graph: the planetary set of :func:`hewl.plant.planetary_graph`
    (meshes and rotor shafts elastic), the transmission of :func:`hewl.transmission.transmission`,
    the rotors of EM2 (on the sun) and EM1 (on gear m), and the engine torque on the carrier.
    Inputs ``T_ice``, ``em2.T``, ``em1.T`` (N m), ``tr.F_l`` (N); outputs ``w_em2``,
    ``w_em1`` (rad/s)."""
    g = pog.Graph("hewl_mechanics", description="HEWL mechanics for the quasi-static model")
    g.include(planetary_graph(), "pg")
    g.include(transmission(), "tr")
    g.include(_rotor("em2"), "em2")
    g.include(_rotor("em1"), "em1")
    join_mechanics(g)
    g.output("w_em2", "em2.w_m")
    g.output("w_em1", "em1.w_m")
    return g


@functools.lru_cache(maxsize=1)
def mechanical_model():
    """The rigid mechanics (eq. (4) with the rigid driveline on the ring): a
    :class:`pog.reduce.ReducedModel` of :func:`mechanical_graph` with every mesh, rotor
    shaft and driveline spring rigid, states ``w_c``, ``w_r``. Symbolic in every parameter
    (numbers enter at :meth:`pog.Model.numeric`), so derived once per process."""
    full = pog.derive(mechanical_graph())
    return pog.reduce_rigid(full, list(_RIGID), keep=["pg.w_c", "pg.w_r"],
                            name="hewl_quasistatic")


@functools.lru_cache(maxsize=1)
def _pmsm_model() -> pog.Model:
    return pog.derive(pmsm())


def machine_relations(values: Mapping[str, float], which: str):
    """The steady-state relations of one machine (``"em1"`` or ``"em2"``) from its d-q
    graph (:func:`hewl.pmsm.pmsm`), as vectorised functions of the delivered torque ``T``
    (N m) and speed ``w`` (rad/s), with ``I_d = 0``:

    ``current(T, w)``: ``I_q`` (A) solving the rotor row ``0 = K_q I_q − b_M w − n(w) − T``;
    ``losses(I_q, w)``: ``Σ dissipation`` of the graph's loss elements (W).

    Remembered by the machine's parameter values (every value named ``<which>.…``): in
    the process, since a run builds them for its closed loop's bus cap and again for its
    initial state, and in the compile cache (:func:`pog.compile.cache_dir`) as the code
    ``lambdify`` wrote for them, so that a new process finds them without deriving,
    solving or compiling anything (sympy's import and ``lambdify``'s first use, about
    0.3 s). The cached code is the same text run in the same namespace: the same numbers.
    """
    key = (which, tuple(sorted((k, float(v)) for k, v in values.items()
                               if k.startswith(f"{which}."))))
    if key not in _RELATIONS:
        _RELATIONS[key] = _cached_relations(values, which, key)
    return _RELATIONS[key]


#: :func:`machine_relations` by the machine's parameter values
_RELATIONS: dict[tuple, tuple] = {}
#: the layout of a cached relations record
_RELATIONS_FORMAT = 1


def _relations_namespace() -> dict:
    """The names the code of :func:`_solve_relations` runs with: ``lambdify``'s for its
    ``modules`` (``sign``, ``tanh`` of numpy first, then numpy's own names)."""
    return {**vars(np), "numpy": np, "sign": np.sign, "tanh": np.tanh}


def _cached_relations(values: Mapping[str, float], which: str, key: tuple):
    """:func:`machine_relations` from the compile cache's record of the code for ``key``
    (the machine's values and everything the code is made from: pog's code, the d-q graph's
    and this module's files; sympy's version is left out, as pog's own cache leaves it),
    or solved and recorded."""
    import json

    root = pog.compile.cache_dir()
    name = digest("hewl machine relations", _RELATIONS_FORMAT, key, code_version(),
                  file_digest(__file__), file_digest(_pmsm_file()), np.__version__)
    path = root / f"relations-{name}.json"
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
        texts = [rec["current"], rec["losses"]]
        if (rec.get("format") != _RELATIONS_FORMAT
                or rec.get("sha256") != sha256("\0".join(texts))):
            raise ValueError("not this layout, or not the text written")
        return tuple(_run_code(t) for t in texts)
    except (OSError, ValueError, KeyError, TypeError, SyntaxError):
        pass
    funcs = _solve_relations(_pmsm_model(), values, which)
    texts = [_code_of(f) for f in funcs]
    if all(t is not None for t in texts):
        try:
            atomic_write(path, json.dumps(
                {"format": _RELATIONS_FORMAT, "current": texts[0], "losses": texts[1],
                 "sha256": sha256("\0".join(texts))}))
        except OSError:  # a cache that cannot be written: the next process solves again
            pass
    return funcs


def _pmsm_file() -> str:
    import inspect
    return inspect.getsourcefile(pmsm) or ""


def _code_of(fn) -> str | None:
    """The source ``lambdify`` wrote for ``fn`` when every global name it reads is the
    same object in :func:`_relations_namespace`, else ``None`` (not cached)."""
    import builtins
    import inspect

    ns = _relations_namespace()
    for n in fn.__code__.co_names:
        used = fn.__globals__[n] if n in fn.__globals__ else getattr(builtins, n, None)
        if ns.get(n, getattr(builtins, n, None)) is not used:
            return None
    try:
        return inspect.getsource(fn)
    except (OSError, TypeError):
        return None


def _run_code(text: str):
    """The function defined by the recorded ``text`` (one ``def``), in the namespace of
    :func:`_relations_namespace`."""
    import ast

    tree = ast.parse(text)
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef):
        raise ValueError("not one function")
    ns = _relations_namespace()
    exec(compile(tree, "<hewl machine relations>", "exec"), ns)
    return ns[tree.body[0].name]


def _solve_relations(m: pog.Model, values: Mapping[str, float], which: str):
    """:func:`machine_relations` of the derived d-q model ``m`` at the ``values`` of the
    machine ``which``."""
    import sympy as sp

    pv = {p.symbol: float(values[f"{which}.{name}"]) for name, p in m.parameters.items()}
    sym = {m.symbols[s]: s for s in m.states}
    Id, Iq, w = sym["I_d"], sym["I_q"], sym["w_m"]
    T = m.inputs[2]
    row = (m.A * m.x + m.B * m.u + m.nonlinear)[2].xreplace(pv).subs(Id, 0)
    slope = sp.diff(row, Iq)
    if slope.free_symbols or sp.diff(row, Iq, 2) != 0:  # pragma: no cover - the graph's form
        raise pog.ModelError("the rotor row is not affine in I_q", where=f"{which}")
    Iq_expr = -row.subs(Iq, 0) / slope
    loss = sum(m.dissipation.values(), sp.Integer(0)).xreplace(pv).subs(Id, 0)
    mods = [{"sign": np.sign, "tanh": np.tanh}, "numpy"]
    current = sp.lambdify((T, w), Iq_expr, modules=mods)
    losses = sp.lambdify((Iq, w), loss, modules=mods)
    return current, losses


@dataclasses.dataclass(frozen=True)
class CycleDemand:
    """What the cycle asks of the machine at the midpoints of steps of ``dt`` (s): per step
    the ring speed ``w_r`` (rad/s) and acceleration ``a_r`` (rad/s²), the load force ``F_l``
    (N, the axle loss included), the pumps' shaft power ``P_pp`` (W), the vehicle speed
    ``v`` (m/s), its acceleration
    (m/s²), the gear ratio ``R_q`` and the mass ``M_v`` (kg); ``t`` is each step's start (s)."""

    t: np.ndarray
    dt: float
    v: np.ndarray
    a: np.ndarray
    R_q: np.ndarray
    M_v: np.ndarray
    F_l: np.ndarray
    P_pp: np.ndarray
    w_r: np.ndarray
    a_r: np.ndarray
    #: the wheels' rim speed ``R_r w_w`` (m/s): ``v`` and the slip (:func:`rim_speed`)
    u: np.ndarray | None = None


def cycle_demand(cycle: Cycle, values: Mapping[str, float], dt: float) -> CycleDemand:
    """The cycle on steps of ``dt`` (s): speeds at the step ends, the rest at midpoints (the
    kinetic energy then changes by exactly ``M (v₁² − v₀²)/2`` per step). Gear ratios as
    the closed loop drives them (:func:`hewl.control.gear_ratio_table`: shifts ramped);
    load ``F_l = F_dig + C_rr M g tanh(v/v_eps)`` as in the closed loop, plus the axle loss
    (:func:`axle_loss_force`); the ring turns with the wheels' rim speed of the slip tyre
    (:func:`rim_speed`) when ``tyre_slip`` is on (the vehicle's acceleration is kept for
    the ring's: the slip changes slowly)."""
    if not (np.isfinite(dt) and dt > 0):
        raise pog.ParameterError(f"the time step must be a positive number of seconds, "
                                 f"not {dt!r}", where="dt", hint="e.g. dt=0.1")
    n = int(round(cycle.duration / dt)) if cycle.duration / dt < 10 * MAX_STEPS else -1
    if n > MAX_STEPS or n < 0:
        raise pog.ParameterError(f"a time step of {dt:g} s cuts the cycle's "
                                 f"{cycle.duration:g} s into more than {MAX_STEPS} steps",
                                 where="dt",
                                 hint=f"choose dt >= {cycle.duration / MAX_STEPS:.3g} s")
    if n < 1 or abs(n * dt - cycle.duration) > 1e-6 * max(1.0, cycle.duration):
        raise pog.ParameterError(f"the time step {dt:g} s does not divide the cycle's "
                                 f"{cycle.duration:g} s", where="dt",
                                 hint=f"choose dt = {cycle.duration:g}/N for a whole N")
    t = np.arange(n + 1) * dt
    v_end = np.asarray(cycle.value("v", t), dtype=float)
    tm = t[:-1] + dt / 2
    v = 0.5 * (v_end[1:] + v_end[:-1])
    a = np.diff(v_end) / dt
    ratios = {k: 1.0 / values[f"r_{k}f"] for k in (1, 2, 3, 4)}
    ratios.update({-k: -1.0 / values[f"r_{k}b"] for k in (1, 2, 3)})
    rq_t, rq_v = gear_ratio_table(cycle, ratios, ramp=values["shift_ramp"])
    R_q = np.interp(tm, rq_t, rq_v)
    M = np.asarray(cycle.value("M", tm), dtype=float)
    F_l = (np.asarray(cycle.value("F_dig", tm), dtype=float)
           + values["C_rr"] * GRAVITY * M * np.tanh(v / values["v_eps"]))
    P_pp = np.asarray(cycle.value("P_pp", tm), dtype=float) + values.get("pump_offset", 0.0)
    # through a shuttle shift the ratio passes zero at standstill: the ring is at rest
    k = values["tr.R_d"] / values["tr.R_r"]
    safe = np.abs(R_q) >= 0.05
    inv = np.where(safe, 1.0 / np.where(safe, R_q, 1.0), 0.0)
    # the tyres' slip: the wheels' rim speed u for the tyre force F_t = M a + F_l
    u = rim_speed(values, v, M * a + F_l, M) if values.get("tyre_slip", 1.0) else v
    # the gearbox and axle loss on the wheels' shaft, as a load force at the rim
    F_l = F_l + axle_loss_force(values, u, M * a + F_l, a)
    return CycleDemand(t=t[:-1], dt=dt, v=v, a=a, R_q=R_q, M_v=M, F_l=F_l, P_pp=P_pp,
                       w_r=k * u * inv, a_r=k * a * inv, u=u)


def rim_speed(values: Mapping[str, float], v, F_t, M) -> np.ndarray:
    """The wheels' rim speed ``u = R_r w_w`` (m/s) at which the slip tyre of the dynamic
    plant (:mod:`hewl.transmission`: ``F_t = M g D sin(C atan(B s))``,
    ``s = (u − v)/max(|v|, |u|, v_0)``) carries the force ``F_t`` (N) at vehicle speed
    ``v``: ``s`` from the curve's rising branch (clipped below its peak), then ``u`` by
    the fixed point of ``u = v + s max(|v|, |u|, v_0)`` (a contraction: ``|s| < 1``)."""
    D, B, C = values["tr.mu_D"], values["tr.mu_B"], values["tr.mu_C"]
    mu = np.clip(np.asarray(F_t, dtype=float) / (np.asarray(M, dtype=float) * GRAVITY * D),
                 -0.999, 0.999)
    slip = np.tan(np.arcsin(mu) / C) / B
    v = np.asarray(v, dtype=float)
    u = v.copy()
    for _ in range(60):
        u = v + slip * np.maximum(np.maximum(np.abs(v), np.abs(u)), values["tyre.v_0"])
    return u


def axle_loss_force(values: Mapping[str, float], u, F_t, a) -> np.ndarray:
    """The closed loop's gearbox/axle loss (:func:`hewl.control.axle_loss`,
    ``T_gl = (1 − η_gb)|T_w| tanh(w_w/w_eps)`` against the wheels' rotation) as a force at
    the rim (N), 0 without the mechanical losses. With the driveline rigid, the wheels'
    shaft carries ``X = R_r F_t + J_w ẇ_w + b_w w_w`` without the loss, ``w_w = u/R_r``; so
    ``T_w = X/(1 − (1 − η) τ sgn X)`` with ``τ = tanh(w_w/w_eps)``, and the loss is
    ``(T_w − X)/R_r``."""
    from .control import mechanical_constants

    eta = mechanical_constants(values)["eta_gb"]
    R_r = values["tr.R_r"]
    w_w = np.asarray(u, dtype=float) / R_r
    X = R_r * np.asarray(F_t, dtype=float) + values["tr.J_w"] * np.asarray(a) / R_r \
        + values["tr.b_w"] * w_w
    tau = np.tanh(w_w / values["gb.w_eps"])
    T_w = X / (1.0 - (1.0 - eta) * tau * np.sign(X))
    return (T_w - X) / R_r


class QuasiStaticModel:
    """The HEWL's quasi-static model on a cycle (module docstring).

    Build it with the parameter ``values`` (SI, by name; :func:`hewl.params.defaults` for
    what is not given) and a cycle on steps of ``dt``; :meth:`evaluate` gives, for engine
    operating points at every step, the machines' torques and speeds, the power drawn
    from the supercapacitor and the fuel rate, and which points are feasible.
    """

    def __init__(self, cycle: Cycle, values: Mapping[str, float] | None = None, *,
                 dt: float = 0.1, engine: EngineMaps | None = None):
        vals = defaults()
        vals.update(values or {})
        self.losses = bool(vals.get("loss_model", 0.0))
        if self.losses:
            vals = apply_loss_model(vals)
        self.values = vals
        self.cycle = cycle
        self.engine = engine or EngineMaps()
        self.demand = cycle_demand(cycle, vals, dt)
        self.C_s = float(vals["st.C_s"])
        self.R_L = loss_coefficients(vals)["R_L"] if self.losses else 0.0
        self.limits = {k: float(vals[k]) for k in LIMITS if k in vals}
        from .control import mechanical_constants
        # the pumps' electric drive (hewl.control.pump_drive): P_pp/η_pd from the bus
        self.eta_pd = mechanical_constants(vals)["eta_pd_el"]
        self.P_pp_bus = self.demand.P_pp / self.eta_pd
        # what EM1 may regenerate; the service brake takes the rest (hewl.control.regen_limit)
        self.P_regen = float(vals.get("brk.P_regen", np.inf))
        self._machines = {em: machine_relations(vals, em) for em in ("em2", "em1")}
        self._affine = self._mechanics()

    # -- mechanics -----------------------------------------------------------------------
    def _mechanics(self) -> dict[str, np.ndarray]:
        """Per step the affine maps ``T_em = τ0 + τ1 T_c`` and ``w_em = ω0 + ω1 w_c`` from
        eq. (4) of the rigid mechanics, evaluated at each step's ratio and mass."""
        model = mechanical_model()
        names = [model.symbols[u] for u in model.inputs]
        order = [names.index(key) for key in ("T_ice", "em2.T", "em1.T", "tr.F_l")]
        rows = [model.outputs.index(key) for key in ("w_em2", "w_em1")]
        states = [model.symbols[s] for s in model.states]
        if states != ["pg.w_c", "pg.w_r"]:  # pragma: no cover - the reduction's contract
            raise pog.ModelError(f"unexpected reduced states {states}", where="quasistatic")
        missing = [k for k, p in model.parameters.items()
                   if k not in self.values and not p.time_varying]
        if missing:  # pragma: no cover - hewl.params holds every plant parameter
            raise pog.ParameterError(f"no value for {', '.join(missing)}", where="values")
        fixed = {k: self.values[k] for k, p in model.parameters.items() if not p.time_varying}
        d = self.demand
        n = len(d.t)
        out = {k: np.zeros((n, 2)) for k in ("tau0", "tau1", "tau_w", "om0", "om1")}
        cache: dict[tuple[float, float], tuple] = {}
        for k in range(n):
            key = (round(float(d.R_q[k]), 12), float(d.M_v[k]))
            if key not in cache:
                L, A, B, C, _ = model.numeric({**fixed, "tr.R_q": key[0], "tr.M_v": key[1]})
                B, C = B[:, order], C[rows, :]
                cache[key] = (L, A, B, np.linalg.inv(B[:, 1:3]), C)
            L, A, B, Minv, C = cache[key]
            # L1 [0, a_r] = A1 [w_c, w_r] + B1 u, solved for the machines' torques: affine
            # in the engine point (w_c, T_c)
            base = L[:, 1] * d.a_r[k] - A[:, 1] * d.w_r[k] - B[:, 3] * d.F_l[k]
            out["tau0"][k] = Minv @ base
            out["tau1"][k] = -Minv @ B[:, 0]
            out["tau_w"][k] = -Minv @ A[:, 0]
            out["om0"][k] = C[:, 1] * d.w_r[k]
            out["om1"][k] = C[:, 0]
        return out

    def electric_power(self, T, w, which: str):
        """Power a machine draws from the DC bus (W) delivering ``T`` (N m) at ``w``
        (rad/s), and its electromagnetic torque ``K_q I_q`` (N m)."""
        current, losses = self._machines[which]
        Iq = current(T, w)
        return T * w + losses(Iq, w), self.values[f"{which}.K_q"] * Iq

    def evaluate(self, k: int, w_c, T_c) -> dict[str, np.ndarray]:
        """Everything at step ``k`` for engine points ``(w_c, T_c)`` (arrays of one shape,
        rad/s and N m): ``fuel`` (g/s), ``P_bus`` (W, drawn from the bus by the machines and
        pumps), ``T_em2``, ``T_em1`` (electromagnetic torques ``K_q I_q``, N m), ``w_em2``,
        ``w_em1`` (rad/s), ``P_em2``, ``P_em1`` (W), ``engine_ok`` (within full load) and
        ``feasible`` (also the machines' envelopes; the supercapacitor's limits depend on
        the state: :meth:`supercap`)."""
        aff = {name: v[k] for name, v in self._affine.items()}
        return self._evaluate(aff, self.P_pp_bus[k], np.asarray(w_c, dtype=float),
                              np.asarray(T_c, dtype=float))

    def evaluate_all(self, w_c, T_c) -> dict[str, np.ndarray]:
        """:meth:`evaluate` for every step at once: the engine points ``(w_c, T_c)`` (1-D
        arrays of one length ``m``) give arrays of shape ``(steps, m)``."""
        aff = {name: v[:, None, :] for name, v in self._affine.items()}
        return self._evaluate(aff, self.P_pp_bus[:, None],
                              np.asarray(w_c, dtype=float)[None, :],
                              np.asarray(T_c, dtype=float)[None, :])

    def delivered(self, k: int, w_c, T_c):
        """The torques EM2 and EM1 deliver to their gears at step ``k`` (N m; their rotors'
        inertia included, their own losses not) for engine points ``(w_c, T_c)``: the two
        rows of eq. (4) solved for them."""
        aff = {name: v[k] for name, v in self._affine.items()}
        return self._delivered(aff, np.asarray(w_c, dtype=float), np.asarray(T_c, dtype=float))

    @staticmethod
    def _delivered(aff, w_c, T_c):
        return tuple(aff["tau0"][..., i] + aff["tau1"][..., i] * T_c
                     + aff["tau_w"][..., i] * w_c for i in (0, 1))

    def _evaluate(self, aff, P_pp, w_c, T_c) -> dict[str, np.ndarray]:
        # the machines' delivered torques and speeds, affine in (w_c, T_c) (eq. (4))
        T2, T1 = self._delivered(aff, w_c, T_c)
        w2, w1 = (aff["om0"][..., i] + aff["om1"][..., i] * w_c for i in (0, 1))
        P2, Te2 = self.electric_power(T2, w2, "em2")
        P1, Te1 = self.electric_power(T1, w1, "em1")
        # braking beyond what EM1 may regenerate: the service brake takes the rest (its
        # torque is not EM1's), EM1 sends P_regen
        over = P1 < -self.P_regen
        if np.any(over):
            scale = np.where(over, -self.P_regen / np.where(over, P1, -1.0), 1.0)
            P1, Te1 = np.where(over, -self.P_regen, P1), Te1 * scale
        engine_ok = (T_c >= 0.0) & (T_c <= self.engine.full_load_torque(w_c) + 1e-9)
        feasible = engine_ok & self.within_envelope("em2", Te2, w2)
        feasible &= self.within_envelope("em1", Te1, w1)
        # the engine off (w_c = 0) burns nothing
        fuel = np.where(w_c > 0, self.engine.fuel_rate_v(w_c, T_c), 0.0)
        shape = feasible.shape
        return {"fuel": np.broadcast_to(fuel, shape), "P_bus": P1 + P2 + P_pp,
                "T_em2": Te2, "T_em1": Te1, "w_em2": w2, "w_em1": w1, "P_em2": P2,
                "P_em1": P1, "feasible": feasible,
                "engine_ok": np.broadcast_to(engine_ok, shape)}

    def within_envelope(self, em: str, T, w):
        """Whether machine ``em`` (``"em1"``, ``"em2"``) at electromagnetic torque ``T``
        (N m) and speed ``w`` (rad/s) is within its envelope: ``|w| ≤ lim.w``,
        ``|T| ≤ min(lim.T, lim.P/|w|)`` (each bound only where its parameter is given)."""
        lim = self.limits
        ok = np.ones(np.shape(T), dtype=bool)
        if f"lim.w_{em}" in lim:
            ok &= np.abs(w) <= lim[f"lim.w_{em}"]
        T_max = np.full(np.shape(T), np.inf)
        if f"lim.T_{em}" in lim:
            T_max = np.minimum(T_max, lim[f"lim.T_{em}"])
        if f"lim.P_{em}" in lim:
            T_max = np.minimum(T_max, lim[f"lim.P_{em}"] / np.maximum(np.abs(w), 1e-9))
        return ok & (np.abs(T) <= T_max * (1 + 1e-12))

    def supercap(self, E, P_bus):
        """The supercapacitor at stored energy ``E`` (J) feeding the bus with ``P_bus`` (W):
        ``(dE/dt, I_s, ok)``: ``Ė = −V_s I_s`` (W), the current (A) from
        ``V_s I_s = P_bus + R_L I_s²``, and whether the current limit holds and the
        converter can pass that power (``V_s² ≥ 4 R_L P_bus``)."""
        V = np.sqrt(2.0 * np.maximum(E, 0.0) / self.C_s)
        if self.R_L > 0:
            disc = V**2 - 4.0 * self.R_L * P_bus
            ok = disc >= 0
            I = 2.0 * P_bus / (V + np.sqrt(np.maximum(disc, 0.0)))  # the small root, stably
        else:
            ok = V > 0
            I = P_bus / np.maximum(V, 1e-9)
        if "lim.I_s" in self.limits:
            ok = ok & (np.abs(I) <= self.limits["lim.I_s"])
        return -V * I, I, np.broadcast_to(ok, np.shape(I))

    def energy_window(self) -> tuple[float | None, float | None]:
        """The stored-energy window (J) from ``st.V_min``/``st.V_max`` (``None`` where the
        parameter is not there)."""
        lo = self.limits.get("st.V_min")
        hi = self.limits.get("st.V_max")
        f = lambda V: None if V is None else 0.5 * self.C_s * V**2  # noqa: E731
        return f(lo), f(hi)

    def limits_report(self) -> dict[str, object]:
        """Which limits were applied (with their values, SI) and which were not because
        their parameter is not in the values."""
        return {"applied": dict(self.limits),
                "not_applied": {k: f"{text}: no parameter {k}, not applied"
                                for k, text in LIMITS.items() if k not in self.limits},
                "engine_full_load": "applied (hewl.engine)",
                "loss_model": self.losses}
