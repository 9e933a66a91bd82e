"""The ICE's maps: full-load torque, motoring torque, minimum-consumption path, BSFC.

The paper gives only the minimum-specific-consumption path, eq. (6),
``T_path(w) = a0 + a1 w + a2 w²`` (``w`` rad/s, ``T`` N m). The rest follows the
project's reference notes §5.1 (a ~205 kW, 8.5 L diesel; full-load curve and motoring
torque from public engine data), built so that the map's minimum-consumption path *is*
eq. (6): for a point ``(w, T)`` of power ``P = w T``, ``w*(P)`` is the path speed of that
power and ``Δ = (w − w*)/w*``;

    BSFC(w, T) = b_path(w*(P)) · (1 + 1.8 Δ² / (1 + 18 Δ²))      (g/kWh)

with ``b_path`` a monotone cubic through the path's consumption. Below 150 N m the fuel
*rate* is interpolated linearly in ``T`` between the motoring rate at ``T = 0`` and the map
at 150 N m. All functions take SI units (rad/s, N m, W) and return SI or g/s.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import numpy as np

__all__ = ["EngineMaps", "RPM"]

RPM = 2 * np.pi / 60  # rad/s per rpm


class _Pchip:
    """The monotone piecewise cubic through ``(x_k, y_k)`` (Fritsch–Carlson: the slopes
    ``d_k`` are the weighted harmonic mean ``(w1 + w2)/d_k = w1/m_{k-1} + w2/m_k`` of the
    neighbouring secants ``m``, ``w1 = 2h_k + h_{k-1}``, ``w2 = h_k + 2h_{k-1}``, zero where
    the secants change sign; the ends by the shape-preserving three-point formula), the
    Hermite cubic on each interval, extrapolated by the end intervals' cubics. The same
    coefficients and evaluation order as scipy's ``PchipInterpolator`` (whose import costs
    half a second of every ``hewl`` command: the engine maps are all it was needed for)."""

    def __init__(self, x: Sequence[float], y: Sequence[float]):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        h = np.diff(x)
        m = np.diff(y) / h
        d = np.zeros_like(y)
        sm = np.sign(m)
        flat = (sm[1:] != sm[:-1]) | (m[1:] == 0) | (m[:-1] == 0)
        w1 = 2 * h[1:] + h[:-1]
        w2 = h[1:] + 2 * h[:-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            whmean = (w1 / m[:-1] + w2 / m[1:]) / (w1 + w2)
        d[1:-1][~flat] = 1.0 / whmean[~flat]
        d[0] = self._edge(h[0], h[1], m[0], m[1])
        d[-1] = self._edge(h[-1], h[-2], m[-1], m[-2])
        t = (d[:-1] + d[1:] - 2 * m) / h
        # power basis per interval: c0 s³ + c1 s² + c2 s + c3, s = x − x_k
        self._c = (t / h, (m - d[:-1]) / h - t, d[:-1], y[:-1])
        self._x = x

    @staticmethod
    def _edge(h0: float, h1: float, m0: float, m1: float) -> float:
        d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if np.sign(d) != np.sign(m0):
            return 0.0
        if np.sign(m0) != np.sign(m1) and abs(d) > 3.0 * abs(m0):
            return 3.0 * m0
        return d

    def __call__(self, xq):
        xq = np.asarray(xq, dtype=float)
        k = np.clip(np.searchsorted(self._x, xq, side="right") - 1, 0, len(self._x) - 2)
        s = xq - self._x[k]
        c0, c1, c2, c3 = (c[k] for c in self._c)
        z = s * s
        return c3 + c2 * s + c1 * z + c0 * (z * s)


def _bisect(f, lo: float, hi: float) -> float:
    """The root of ``f`` in ``[lo, hi]`` (``f(lo)``, ``f(hi)`` of opposite signs), halved
    down to the floating-point resolution of the interval."""
    f_lo = f(lo) > 0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if (f(mid) > 0) == f_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclasses.dataclass(frozen=True)
class EngineMaps:
    """Engine data (defaults: notes §5.1; eq. (6) coefficients from the paper)."""

    a0: float = -4.01e3
    a1: float = 57.41
    a2: float = -0.16
    #: full-load torque: (rpm, N m)
    full_load_rpm: Sequence[float] = (700, 800, 1000, 1200, 1350, 1500, 1650, 1800, 1900,
                                      2000, 2100, 2250)
    full_load_Nm: Sequence[float] = (650, 760, 1050, 1205, 1176, 1149, 1118, 1088, 1031, 979,
                                     932, 0)
    #: motoring torque T_f(w) = f0 + f2 w² (N m, w in rad/s)
    friction_f0: float = 71.9
    friction_f2: float = 1.78e-3
    #: BSFC along the path: (rpm, g/kWh)
    path_rpm: Sequence[float] = (950, 1000, 1100, 1200, 1306, 1400, 1500, 1600, 1700, 1800)
    path_g_per_kWh: Sequence[float] = (420, 248, 212, 198, 192, 193, 195, 198, 202, 207)
    #: path speeds over which P(w) = w T_path(w) is inverted (rad/s)
    path_w_min: float = 95.0
    path_w_max: float = 187.9
    lhv_J_per_g: float = 43.0e3
    fuel_density_g_per_L: float = 850.0
    #: below this torque the fuel rate is interpolated towards motoring (N m)
    low_torque_Nm: float = 150.0
    #: motoring fuel rate: T_f w / (this efficiency · LHV)
    motoring_efficiency: float = 0.42
    idle_rpm: float = 700.0

    # -- curves -------------------------------------------------------------------------
    def path_torque(self, w):
        """Eq. (6): torque on the minimum-consumption path at speed ``w`` (N m)."""
        w = np.asarray(w, dtype=float)
        return self.a0 + self.a1 * w + self.a2 * w**2

    def path_power(self, w):
        """Power on the path at speed ``w`` (W)."""
        return np.asarray(w, dtype=float) * self.path_torque(w)

    def path_speed(self, P: float) -> float:
        """``w*(P)``: the path speed delivering power ``P`` (rad/s), clamped to the path's
        speed range."""
        lo, hi = self.path_w_min, self.path_w_max
        if P <= self.path_power(lo):
            return lo
        if P >= self.path_power(hi):
            return hi
        return _bisect(lambda w: float(self.path_power(w)) - P, lo, hi)

    def full_load_torque(self, w):
        """Maximum torque at speed ``w`` (N m), linear in the table, 0 outside it."""
        return np.interp(np.asarray(w, dtype=float) / RPM, self.full_load_rpm,
                         self.full_load_Nm, left=0.0, right=0.0)

    def motoring_torque(self, w):
        """Friction torque of the unfuelled engine ``T_f(w)`` (N m)."""
        w = np.asarray(w, dtype=float)
        return self.friction_f0 + self.friction_f2 * w**2

    def path_bsfc(self, w):
        """BSFC on the path at path speed ``w`` (g/kWh)."""
        return self._b_path(np.asarray(w, dtype=float) / RPM)

    @functools.cached_property
    def _b_path(self):
        # built once per engine (a frozen dataclass: its fields never change)
        return _Pchip(self.path_rpm, self.path_g_per_kWh)

    # -- the map --------------------------------------------------------------------------
    def bsfc(self, w: float, T: float) -> float:
        """Brake-specific fuel consumption at ``(w, T)`` (g/kWh), for ``T ≥ 150 N m``."""
        P = w * T
        ws = self.path_speed(P)
        d = (w - ws) / ws
        return float(self._b_path(ws / RPM) * (1 + 1.8 * d**2 / (1 + 18 * d**2)))

    def bsfc_v(self, w, T) -> np.ndarray:
        """:meth:`bsfc` over arrays of speeds (rad/s) and torques (N m), in g/kWh."""
        w, T = np.broadcast_arrays(np.asarray(w, dtype=float), np.asarray(T, dtype=float))
        ws = self.path_speed_v(w * T)
        d = (w - ws) / ws
        return self._b_path(ws / RPM) * (1 + 1.8 * d**2 / (1 + 18 * d**2))

    def fuel_rate(self, w: float, T: float) -> float:
        """Fuel mass flow at ``(w, T)`` (g/s); ``T`` is the brake torque, clipped to the
        full-load curve. At ``T = 0`` the engine burns the motoring rate (the fuel that
        overcomes its friction ``T_f(w)``); driven below it, ``−T_f(w) < T < 0``, the fuel
        falls linearly to zero at ``T = −T_f(w)``, the fuel cut of an engine driven by the
        machine (its brake torque is then the drag ``−T_f``)."""
        w = max(float(w), 1e-6)
        T = min(float(T), float(self.full_load_torque(w)))
        motoring = float(self.motoring_torque(w)) * w / (self.motoring_efficiency *
                                                          self.lhv_J_per_g)
        if T <= 0:
            return motoring * max(0.0, 1.0 + T / float(self.motoring_torque(w)))
        T0 = self.low_torque_Nm
        if T < T0:
            at_T0 = self.bsfc(w, T0) * w * T0 / 3.6e6
            return motoring + (at_T0 - motoring) * T / T0
        return self.bsfc(w, T) * w * T / 3.6e6

    def path_speed_v(self, P) -> np.ndarray:
        """:meth:`path_speed` for an array of powers (W → rad/s): bisection on the path's
        speed range, which ``P(w) = w T_path(w)`` crosses once (60 halvings: 1e-16 of it)."""
        P = np.asarray(P, dtype=float)
        lo = np.full(P.shape, self.path_w_min)
        hi = np.full(P.shape, self.path_w_max)
        rising = self.path_power(self.path_w_max) > self.path_power(self.path_w_min)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = (self.path_power(mid) < P) == rising
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        out = 0.5 * (lo + hi)
        out = np.where(P <= self.path_power(self.path_w_min), self.path_w_min, out)
        return np.where(P >= self.path_power(self.path_w_max), self.path_w_max, out)

    def fuel_rate_v(self, w, T) -> np.ndarray:
        """:meth:`fuel_rate` over arrays of speeds and torques (g/s), the same formulas
        evaluated for all samples at once (a run's 10 ms samples)."""
        w = np.maximum(np.asarray(w, dtype=float), 1e-6)
        T = np.minimum(np.asarray(T, dtype=float), self.full_load_torque(w))
        motoring = self.motoring_torque(w) * w / (self.motoring_efficiency * self.lhv_J_per_g)
        T0 = self.low_torque_Nm
        Tm = np.maximum(T, T0)  # the map's torque: T itself, or 150 N m below it

        mapped = self.bsfc_v(w, Tm) * w * Tm / 3.6e6
        low = motoring + (mapped - motoring) * T / T0
        driven = motoring * np.maximum(0.0, 1.0 + T / self.motoring_torque(w))
        return np.where(T <= 0, driven, np.where(T < T0, low, mapped))

    def fuel_rate_grid(self, w: np.ndarray, T: np.ndarray) -> np.ndarray:
        """:meth:`fuel_rate` on a grid (g/s); NaN above the full-load curve."""
        W, TT = np.meshgrid(w, T)
        out = self.fuel_rate_v(W, TT)
        out[TT > self.full_load_torque(W)] = np.nan
        return out

    def minimum_consumption_path(self, powers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Recompute the minimum-consumption path from the map, numerically: for each power,
        the speed of least fuel rate along the iso-power curve ``T = P/w`` (within full load).

        Returns speeds (rad/s) and torques (N m); for a map consistent with eq. (6) these
        lie on ``T_path``.
        """
        from scipy.optimize import minimize_scalar  # a check of the map, not run by hewl

        ws, Ts = [], []
        lo, hi = self.idle_rpm * RPM, float(self.full_load_rpm[-2]) * RPM
        for P in np.atleast_1d(powers):
            def cost(w, P=P):
                T = P / w
                if T > self.full_load_torque(w) or T < self.low_torque_Nm:
                    return 1e9 + abs(T)
                return self.fuel_rate(w, T)
            grid = np.linspace(lo, hi, 400)
            w0 = grid[np.argmin([cost(w) for w in grid])]
            step = grid[1] - grid[0]
            res = minimize_scalar(cost, bounds=(max(lo, w0 - step), min(hi, w0 + step)),
                                  method="bounded", options={"xatol": 1e-8})
            ws.append(res.x)
            Ts.append(P / res.x)
        return np.array(ws), np.array(Ts)

    def path_meets_full_load(self) -> float:
        """Speed where eq. (6) meets the full-load curve (rad/s): the ``Q_max`` point."""
        return _bisect(lambda w: float(self.path_torque(w) - self.full_load_torque(w)),
                       1300 * RPM, 1900 * RPM)
