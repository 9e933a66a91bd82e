"""Energy management (the paper's Sec. III): where the ICE runs, and when.

Rule (7) is a latched state machine on the supercapacitor voltage ``V_s`` (notes §1):

* ``OPT`` while ``V_s,low < V_s < V_s,up``: the ICE at ``Q_opt``;
* ``V_s ≤ V_s,low`` enters ``REQ`` (``Q_req``, computed once on entry), ``V_s ≤ V_s,min``
  enters ``MAX`` (``Q_max``; it has priority over ``REQ``), ``V_s ≥ V_s,up`` enters ``MIN``
  (``Q_min``); each is held until ``V_s`` comes back to ``V_s,ref``, then ``OPT``;
* ``V_s ≥ V_s,full`` (from ``OPT`` or ``MIN``) enters ``FULL``, the store full: the ICE
  glides to the path's zero-power end ``Q_full`` (``T_path(w) = 0``, 907 rpm), so that it
  stops charging, and the pumps live on the store until ``V_s`` is back at ``V_s,ref``.
  Not in the paper, whose rule (7) lets ``Q_min`` charge without bound (``docs/hewl.md``).

``Q_req`` by the paper's steps 1–4: the extra power ``Δ_P = ½ C_s (V_ref² − V_low²) / Δ_T``
recharges the supercapacitor in ``Δ_T``; ``P_req = P_opt + Δ_P``; its speed by the paper's
linear fit ``w_req = k1 P_req + k2`` (or, with ``exact=True``, by inverting the path's power
``P(w) = w T_path(w)``); its torque on the path, eq. (6). A ``Q_req`` outside
``[Q_min, Q_max]`` is clamped to that part of the path, and the clamp is reported.
"""

from __future__ import annotations

import dataclasses
import warnings

from .engine import RPM, EngineMaps

__all__ = ["MODES", "OperatingPoint", "Strategy", "RuleSeven"]

MODES = ("OPT", "REQ", "MAX", "MIN", "FULL")


@dataclasses.dataclass(frozen=True)
class OperatingPoint:
    """An ICE operating point: speed (rad/s) and torque (N m) on the path."""

    w: float
    T: float

    @property
    def P(self) -> float:
        """Power (W)."""
        return self.w * self.T


@dataclasses.dataclass(frozen=True)
class Strategy:
    """The strategy's data (defaults: paper and notes §5.2)."""

    V_min: float = 620.0
    V_low: float = 670.0
    V_ref: float = 700.0
    V_up: float = 730.0
    #: the store is full: charging stops (mode ``FULL``)
    V_full: float = 740.0
    Delta_T: float = 30.0
    C_s: float = 50.0
    w_opt: float = 1306 * RPM
    w_min: float = 1050 * RPM
    #: ``None``: where eq. (6) meets the full-load curve (1619 rpm)
    w_max: float | None = None
    k1: float = 0.43e-3
    k2: float = 93.16
    exact: bool = False
    engine: EngineMaps = dataclasses.field(default_factory=EngineMaps)

    def __post_init__(self):
        if not (self.V_min < self.V_low < self.V_ref < self.V_up < self.V_full):
            raise ValueError("thresholds must satisfy V_min < V_low < V_ref < V_up < V_full, "
                             f"got {self.V_min}, {self.V_low}, {self.V_ref}, {self.V_up}, "
                             f"{self.V_full}")
        if self.Delta_T <= 0:
            raise ValueError(f"Delta_T must be positive, got {self.Delta_T}")

    def point(self, w: float) -> OperatingPoint:
        """The path point at speed ``w``: ``(w, T_path(w))``."""
        return OperatingPoint(float(w), float(self.engine.path_torque(w)))

    @property
    def Q_opt(self) -> OperatingPoint:
        return self.point(self.w_opt)

    @property
    def Q_min(self) -> OperatingPoint:
        return self.point(self.w_min)

    @property
    def Q_max(self) -> OperatingPoint:
        w = self.engine.path_meets_full_load() if self.w_max is None else self.w_max
        return self.point(w)

    @property
    def Q_full(self) -> OperatingPoint:
        """The path's low end, where eq. (6) gives no torque: ``a0 + a1 w + a2 w² = 0``
        (95.0 rad/s, 907 rpm), the engine unloaded at a speed it can hold."""
        e = self.engine
        disc = (e.a1**2 - 4 * e.a2 * e.a0) ** 0.5
        w = min((-e.a1 + disc) / (2 * e.a2), (-e.a1 - disc) / (2 * e.a2))
        return OperatingPoint(float(w), 0.0)

    @property
    def Delta_P(self) -> float:
        """Step 1: the extra power ``½ C_s (V_ref² − V_low²) / Δ_T`` (W) that recharges the
        supercapacitor from ``V_low`` to ``V_ref`` in ``Δ_T``."""
        return 0.5 * self.C_s * (self.V_ref**2 - self.V_low**2) / self.Delta_T

    def Q_req(self) -> tuple[OperatingPoint, bool]:
        """``Q_req`` by steps 1–4, and whether it had to be clamped to ``[Q_min, Q_max]``."""
        P = self.Q_opt.P + self.Delta_P
        w = self.engine.path_speed(P) if self.exact else self.k1 * P + self.k2
        lo, hi = self.Q_min.w, self.Q_max.w
        clamped = not (lo <= w <= hi)
        return self.point(min(max(w, lo), hi)), clamped

    def initial_mode(self, V_s0: float) -> str:
        """The mode rule (7) is in at the start, from ``OPT`` and the initial voltage
        ``V_s0`` (V): ``MAX`` at or below ``V_min``, ``REQ`` at or below ``V_low``, ``MIN``
        at or above ``V_up``, ``FULL`` at or above ``V_full``, else ``OPT`` (a run that starts outside the ``OPT`` band
        crosses no threshold, so the latch must start in the mode the voltage asks for)."""
        rule = RuleSeven(self)
        return rule.next_mode(rule.next_mode("OPT", float(V_s0)), float(V_s0))

    def point_of(self, mode: str) -> OperatingPoint:
        """The operating point a mode asks for."""
        if mode == "REQ":
            q, clamped = self.Q_req()
            if clamped:
                warnings.warn(f"Q_req for Delta_T = {self.Delta_T:g} s and C_s = "
                              f"{self.C_s:g} F (P_req = P_opt + "
                              f"{self.Delta_P / 1e3:.1f} kW) lies outside [Q_min, Q_max]: "
                              f"clamped to the path's end, {q.w / RPM:.0f} rpm", stacklevel=2)
            return q
        return {"OPT": self.Q_opt, "MAX": self.Q_max, "MIN": self.Q_min,
                "FULL": self.Q_full}[mode]


class RuleSeven:
    """Rule (7) as a latched state machine; :meth:`update` gives the mode after a sample of
    ``V_s`` (V). The transitions are the events a simulation locates: the thresholds
    ``V_low``, ``V_min``, ``V_up`` from ``OPT``, ``V_full`` from ``OPT`` and ``MIN``, and
    ``V_ref`` back to ``OPT``."""

    def __init__(self, strategy: Strategy, mode: str = "OPT"):
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; modes: {MODES}")
        self.s = strategy
        self.mode = mode

    def next_mode(self, mode: str, V_s: float) -> str:
        """The transition function (pure)."""
        s = self.s
        if V_s <= s.V_min and mode in ("OPT", "REQ"):
            return "MAX"                       # MAX has priority over REQ
        if V_s >= s.V_full and mode in ("OPT", "MIN"):
            return "FULL"                      # the store is full: stop charging
        if mode == "OPT":
            if V_s <= s.V_low:
                return "REQ"
            if V_s >= s.V_up:
                return "MIN"
            return "OPT"
        if mode in ("REQ", "MAX") and V_s >= s.V_ref:
            return "OPT"
        if mode in ("MIN", "FULL") and V_s <= s.V_ref:
            return "OPT"
        return mode

    def update(self, V_s: float) -> str:
        self.mode = self.next_mode(self.mode, V_s)
        return self.mode
