"""ECMS and A-ECMS as real-time energy management in the closed-loop (forward) simulation.

The equivalent-consumption minimisation chooses, at every instant, the engine operating
point ``u`` that minimises the equivalent fuel rate

    H(u) = ṁ_f(u) + s(t) P_s(u)                                            (g/s)

with ``P_s`` the power taken from the supercapacitor (W) and ``s`` the equivalence factor
(g/J, quoted in g/kWh). The candidates are ``N`` points ``(w_i, T_path(w_i))`` of the
minimum-consumption path, eq. (6), from its zero-torque end ``Q_full`` (907 rpm) to where it
meets the full-load curve (``Q_max``, 1619 rpm): the engine's full load holds on every
one of them, and the loop keeps the engine on the path as it does for rule (7).

**The minimisation as a table.** ``P_s = P_d − P_g(u)``: the demand ``P_d`` (EM1's power,
the pumps', the losses of the split) is common to every candidate and drops out of the
argmin, which leaves ``min_i ṁ_i − s P_g,i``, ``P_g,i`` the electric power the candidate
makes on the bus. ``P_g,i`` is evaluated with EM2 reacting the engine's torque at rest,
``T_s = −r_s T_c/(2 r_c)`` at ``w_s = 2 r_c w_c/r_s`` (eq. (5)), its losses from its d-q
graph (:func:`hewl.quasistatic.machine_relations`); how the split's losses move with the
vehicle speed is not in the choice. The minimiser of a family of lines is a vertex of the
lower convex hull of the points ``(P_g,i, ṁ_i)``: vertex ``j`` for ``s`` between the
slopes of its two hull edges. :func:`candidates` computes the hull once; in the loop the
choice is a piecewise-linear formula ``w_ecms(s)`` (:func:`hewl.buscap.ramps`; each jump between vertices a ramp
of ±0.5 g/kWh, so the set point is continuous and no solver event is needed): compiled,
no Python per step. Its inputs (``s`` and the electric limit below) pass through
first-order measurement filters of 0.1 s and so does the chosen speed (a decision at
about 10 Hz): the choice is then a function of two states, whose derivative the
compiler writes out cheaply, and the set point does not chatter.

**The electric limits.** The engine may not make more electric power than the bus can use
and the DC/DC pass to the store: ``P_g ≤ K_q,1 I_q,1 w_em1 + V_dc I_pp + V_dc,m I_L,max``
(EM1's and the pumps' power from the bus, plus the most the converter passes to the
store, :func:`hewl.control.add_dcdc_control`: ``lim.P_dcdc``, ``lim.I_dcdc``,
``lim.I_s``; plant states only, so that the choice closes no loop of blocks); this
caps the speed on the path (``w_cap``, the inverse of ``P_g(w)``): the law of
:mod:`hewl.buscap`, which rule (7) shares. EM2's envelope caps the
torque set point as for rule (7) (:func:`hewl.control.closed_loop`).

**The equivalence factor.**

* ECMS: ``s = s_0 g(V_s)``, ``s_0`` constant (by default the median DP co-state of the
  cycle, :func:`dp_costate`; or given);
* A-ECMS: ``s = s_0 (1 + u) g(V_s)`` with ``u`` a PI on the normalised energy deficit
  ``e = (V_ref² − V_s²)/(V_up² − V_low²)`` = ``(E_ref − E)/ΔE_band``:
  ``u = k_p e + (k_p/T_i) ∫ e dt``, clipped to ``[−0.9, 2]`` (back-calculation
  anti-windup); defaults ``k_p = 1``, ``T_i = 60 s`` (:data:`AECMS_GAINS`);
* both: the window guard ``g(V) = max(0, 1 + k_w (max(V_low − V, 0) − max(V − V_up, 0))/
  (V_up − V_low))``, ``k_w = 4``, which leaves ``s`` alone inside rule (7)'s band
  ``V_s,low … V_s,up`` and drives it up (charge) below, down (stop charging) above.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

import pog
from pog.blocks import PI, ClosedLoop, Constant, Expression, FirstOrderLag

from .buscap import DECISION_TAU, cap_at_rest, cap_power_blocks, cap_speed_blocks, path_power, ramps
from .strategy import Strategy

__all__ = ["Candidates", "candidates", "EcmsControl", "dp_costate", "STRATEGIES",
           "AECMS_GAINS", "GUARD_GAIN", "G_PER_KWH"]

#: the energy-management strategies of ``hewl simulate --strategy``
STRATEGIES = ("rule7", "ecms", "aecms")
#: g/J → g/kWh
G_PER_KWH = 3.6e6
#: A-ECMS: proportional gain (per unit of the band's energy) and integral time (s)
AECMS_GAINS = {"k_p": 1.0, "T_i": 60.0}
#: the window guard's gain (per band width beyond the band)
GUARD_GAIN = 4.0
#: half-width of the ramp between two hull vertices in the table w_ecms(s) (g/kWh)
RAMP_G_PER_KWH = 0.5


@dataclasses.dataclass(frozen=True)
class Candidates:
    """The engine points the ECMS chooses from: speeds ``w`` (rad/s), torques ``T`` (N m),
    fuel rates ``fuel`` (g/s), the electric power each makes ``P_g`` (W); ``hull`` the
    indices of the lower convex hull of ``(P_g, fuel)`` by increasing ``P_g``, ``slopes``
    its edges' slopes (g/J, increasing)."""

    w: np.ndarray
    T: np.ndarray
    fuel: np.ndarray
    P_g: np.ndarray
    hull: np.ndarray
    slopes: np.ndarray

    def choose(self, s: float) -> int:
        """The candidate minimising ``fuel − s P_g`` (``s`` in g/J): the brute-force
        minimisation the table stands for."""
        return int(np.argmin(self.fuel - s * self.P_g))

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """Breakpoints ``s`` (g/kWh) and speeds of ``w_ecms(s)``: vertex ``j`` between its
        edges' slopes, a linear ramp of ±:data:`RAMP_G_PER_KWH` across each slope."""
        x = self.slopes * G_PER_KWH
        w = self.w[self.hull]
        if len(x) == 0:
            return np.array([0.0, 1.0]), np.array([w[0], w[0]])
        gaps = np.diff(x)
        xs, ys = [], []
        for j, xj in enumerate(x):
            room = min([RAMP_G_PER_KWH] + [0.4 * g for g in gaps[max(j - 1, 0):j + 1]])
            xs += [xj - room, xj + room]
            ys += [w[j], w[j + 1]]
        return np.array(xs), np.array(ys)


def _lower_hull(P: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Indices of the lower convex hull of the points ``(P, f)``, ``P`` increasing
    (Andrew's monotone chain)."""
    order = np.argsort(P, kind="stable")
    hull: list[int] = []
    for i in order:
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            cross = (P[b] - P[a]) * (f[i] - f[a]) - (f[b] - f[a]) * (P[i] - P[a])
            if cross <= 0:  # b lies on or above the chord a–i
                hull.pop()
            else:
                break
        hull.append(int(i))
    return np.array(hull, dtype=np.intp)


def candidates(values: Mapping[str, float], strategy: Strategy, n: int = 41) -> Candidates:
    """``n`` points of the path from ``Q_full`` to ``Q_max`` with their fuel rate (the BSFC
    map, :class:`hewl.engine.EngineMaps`) and the electric power EM2 makes reacting the
    engine's torque at rest (module docstring); the machines those of the loss model when
    ``loss_model`` is on, as in the plant."""
    if int(n) != n or n < 2:
        raise pog.ParameterError(f"the ECMS needs at least 2 candidate points, not {n!r}",
                                 where="candidates")
    w, T, P_g = path_power(values, strategy, int(n))
    fuel = np.asarray(strategy.engine.fuel_rate_v(w, T), dtype=float)
    hull = _lower_hull(P_g, fuel)
    slopes = np.diff(fuel[hull]) / np.diff(P_g[hull])
    return Candidates(w=w, T=T, fuel=fuel, P_g=P_g, hull=hull, slopes=slopes)


@dataclasses.dataclass
class EcmsControl:
    """The ECMS (``adaptive=False``) or A-ECMS of the module docstring for
    :func:`hewl.control.closed_loop` (its ``energy``): ``s0`` the equivalence factor (g/J),
    ``k_p``, ``T_i`` the A-ECMS's gains, ``guard`` the window guard's gain."""

    s0: float
    adaptive: bool = False
    k_p: float = AECMS_GAINS["k_p"]
    T_i: float = AECMS_GAINS["T_i"]
    guard: float = GUARD_GAIN
    n: int = 41
    cand: Candidates | None = None

    def __post_init__(self):
        if not (np.isfinite(self.s0) and self.s0 > 0):
            raise pog.ParameterError(f"the equivalence factor must be a positive number "
                                     f"(g/J), not {self.s0!r}", where="--s",
                                     hint="e.g. --s 5.4e-5 (195 g/kWh)")
        if not (self.T_i > 0 and self.k_p >= 0 and self.guard >= 0):
            raise pog.ParameterError("the A-ECMS needs k_p >= 0, T_i > 0 and guard >= 0",
                                     where="EcmsControl")

    @property
    def name(self) -> str:
        return "aecms" if self.adaptive else "ecms"

    def prepare(self, values: Mapping[str, float], strategy: Strategy) -> Candidates:
        if self.cand is None:
            self.cand = candidates(values, strategy, self.n)
        return self.cand

    def add_set_point(self, loop: ClosedLoop, strategy: Strategy,
                      values: Mapping[str, float]) -> None:
        """The blocks of ``w_ice_target`` (module docstring); ``mode`` a constant 0 (no
        rule-(7) modes); the torque stays on the path (returns ``None``)."""
        c = self.prepare(values, strategy)
        s = strategy
        loop.add(Constant("mode", 0.0),
                 Constant("ecms_s0", self.s0 * G_PER_KWH),
                 Constant("ecms_guard", self.guard),
                 Constant("ecms_V_low", s.V_low), Constant("ecms_V_up", s.V_up))
        ins = {"V": "st.V_s", "s0": "ecms_s0", "kw": "ecms_guard", "a": "ecms_V_low",
               "b": "ecms_V_up"}
        # g = max(0, 1 + kw (max(a − V, 0) − max(V − b, 0))/(b − a)), by absolute values
        inner = "(1 + kw*((a - V + abs(a - V)) - (V - b + abs(V - b)))/(2*(b - a)))"
        guard = f"({inner} + abs({inner}))/2"
        if self.adaptive:
            loop.add(Constant("ecms_V_ref", s.V_ref),
                     Expression("ecms_e", {"V": "st.V_s", "r": "ecms_V_ref", "a": "ecms_V_low",
                                           "b": "ecms_V_up"}, "(r**2 - V**2)/(b**2 - a**2)"),
                     PI("ecms_u", "ecms_e", K_P=self.k_p, K_I=self.T_i, u_min=-0.9,
                        u_max=2.0))
            ins["u"] = "ecms_u"
            loop.add(Expression("s_ecms", ins, f"s0*(1 + u)*{guard}"))
        else:
            loop.add(Expression("s_ecms", ins, f"s0*{guard}"))
        xs, ws = c.table()
        # the decision's two inputs through measurement filters of DECISION_TAU (the
        # decision is then a function of two states: its Jacobian stays small to derive);
        # the electric limit is hewl.buscap's, as for rule (7)
        loop.add(FirstOrderLag("s_ecms_m", "s_ecms", tau=DECISION_TAU),
                 *cap_power_blocks(),
                 Expression("w_ecms", {"s": "s_ecms_m"}, ramps("s", xs, ws)),
                 *cap_speed_blocks(c.w, c.P_g, "w_ecms", "w_ice_choice"),
                 FirstOrderLag("w_ice_target", "w_ice_choice", tau=DECISION_TAU))
        return None

    def runtime_parameters(self) -> dict[str, float]:
        """The run-time parameters of its blocks (changed without compiling again)."""
        out = {"ecms_s0.value": self.s0 * G_PER_KWH, "ecms_guard.value": self.guard}
        if self.adaptive:
            out.update({"ecms_u.K_P": self.k_p, "ecms_u.K_I": self.T_i})
        return out

    def initial_point(self, values: Mapping[str, float], strategy: Strategy) -> tuple[float, float]:
        """The engine point the table gives at ``s0`` and ``V_s0`` (rad/s, N m)."""
        c = self.prepare(values, strategy)
        V = values["V_s0"]
        g = max(0.0, 1 + self.guard * (max(strategy.V_low - V, 0) - max(V - strategy.V_up, 0))
                / (strategy.V_up - strategy.V_low))
        u = 0.0
        if self.adaptive:
            u = float(np.clip(self.k_p * (strategy.V_ref**2 - V**2)
                              / (strategy.V_up**2 - strategy.V_low**2), -0.9, 2.0))
        xs, ws = c.table()
        self._s_start = self.s0 * G_PER_KWH * (1 + u) * g
        w = float(np.interp(self._s_start, xs, ws))
        return w, float(strategy.engine.path_torque(w))

    def initial_states(self, values: Mapping[str, float], strategy: Strategy,
                       cycle) -> dict[str, float]:
        """The filters' states at the start: the factor and the chosen speed of
        :meth:`initial_point`, the electric limit at rest
        (:func:`hewl.buscap.cap_at_rest`)."""
        w, _ = self.initial_point(values, strategy)
        return {"s_ecms_m.y": self._s_start, "w_ice_target.y": w,
                "P_g_cap_m.y": cap_at_rest(values, cycle)}

    def describe(self) -> dict[str, Any]:
        c = self.cand
        out = {"strategy": self.name, "s0_g_per_kWh": self.s0 * G_PER_KWH,
               "guard_gain": self.guard, "candidates": int(len(c.w)) if c else self.n,
               "hull_vertices": int(len(c.hull)) if c else None}
        if self.adaptive:
            out.update({"k_p": self.k_p, "T_i_s": self.T_i})
        return out


def dp_costate(cycle, values: Mapping[str, float], *, n_E: int = 101, n_w: int = 25,
               n_T: int = 10, dt: float = 0.1) -> float:
    """The median co-state ``−∂J/∂E`` (g/J) of the DP on the cycle's quasi-static model
    (:func:`hewl.optimal.dynamic_programming`, coarse grids: the factor, not the bound):
    the ECMS's default equivalence factor."""
    from .optimal import dynamic_programming
    from .quasistatic import QuasiStaticModel

    vals = dict(values)
    vals["pump_offset"] = 0.0  # the cycle given carries it already
    qs = QuasiStaticModel(cycle, vals, dt=_step(cycle.duration, dt))
    res = dynamic_programming(qs, n_E=n_E, n_w=n_w, n_T=n_T)
    return float(res.info["costate_g_per_J"]["median"])


def _step(duration: float, dt: float) -> float:
    """The step nearest ``dt`` that divides ``duration`` (s)."""
    return duration / max(1, round(duration / dt))
