"""Results of a run: named channels, the energy balance, and the trajectory a solver fills.

A solver appends what it computes to a :class:`Trajectory` (sample times, states with the
running power integrals ``∫P dt`` beside them, and the discrete values during each sample);
:func:`make_result` turns it into a :class:`Result`: every state, input, output, power
``P_<element>`` (W), its integral ``W_<element>`` (J), stored energy ``E_<store>`` (J) and
the balance ``∫P_in dt + ∫P_exch dt = ΔE + ∫P_diss dt`` of the run.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import ModelError, SignalError
from ..names import suggest
from .events import EventRecord
from .problem import time_derivative

if TYPE_CHECKING:
    import pandas
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["Result", "EnergyBalance", "Trajectory", "make_result", "resample"]


@dataclasses.dataclass(frozen=True)
class EnergyBalance:
    """``∫P_in dt + ∫P_exch dt = ΔE + ∫P_diss dt`` over a run (J), with its closure error.

    ``supplied`` (by the sources), ``dissipated`` and ``exchanged`` (taken in through
    time-varying energy coefficients ``L(t)``, :meth:`pog.Model.power_balance`) are per
    element (J); ``stored_change`` is ``E(t_end) − E(t_0)`` per store (J). ``error`` is
    ``Σ supplied + Σ exchanged + Σ at_events − ΔE − Σ dissipated`` and ``relative_error``
    divides it by the largest of the terms. ``at_events`` is the stored energy events added,
    by event name (J): a state reset, or a coefficient switched at an event (a mass step:
    ``½ ΔM v²`` with no power flowing).
    """

    supplied: Mapping[str, float]
    dissipated: Mapping[str, float]
    exchanged: Mapping[str, float]
    stored_change: Mapping[str, float]
    error: float
    relative_error: float
    at_events: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __str__(self) -> str:
        rows = [f"  supplied   {k:>20s}: {v: .9g} J" for k, v in self.supplied.items()]
        rows += [f"  dissipated {k:>20s}: {v: .9g} J" for k, v in self.dissipated.items()]
        rows += [f"  exchanged  {k:>20s}: {v: .9g} J" for k, v in self.exchanged.items()]
        rows += [f"  at events  {k:>20s}: {v: .9g} J" for k, v in self.at_events.items()]
        rows += [f"  ΔE         {k:>20s}: {v: .9g} J" for k, v in self.stored_change.items()]
        rows.append(f"  closure error: {self.error:.3g} J (relative {self.relative_error:.3g})")
        return "energy balance\n" + "\n".join(rows)


class Result:
    """Named channels of a run, all sampled at :attr:`t` (s).

    Channels: states by display name, inputs, outputs, the power of every source and
    dissipative element (``P_<element>``, W), its running integral (``W_<element>``, J),
    the stored energy of every store (``E_<store>``, J) and ``E_total``. ``result[name]``
    gives one channel; :attr:`energy_balance` the balance of the whole run.
    """

    def __init__(self, t: np.ndarray, channels: dict[str, np.ndarray], *,
                 units: Mapping[str, str] | None = None,
                 energy_balance: EnergyBalance | None = None,
                 events: Sequence[EventRecord] = (), stats: Mapping[str, Any] | None = None,
                 state_names: Sequence[str] = ()):
        self.t = t
        self._channels = channels
        self._balance = energy_balance
        self._assemble: Callable[[], tuple[dict, EnergyBalance | None]] | None = None
        self.events = list(events)
        self.stats = dict(stats or {})
        self.state_names = list(state_names)
        self.units = dict(units or {})

    @classmethod
    def deferred(cls, t: np.ndarray, assemble: Callable[[], tuple[dict, EnergyBalance | None]],
                 *, events: Sequence[EventRecord] = (), stats: Mapping[str, Any] | None = None,
                 state_names: Sequence[str] = ()) -> "Result":
        """A result whose channels and energy balance ``assemble()`` computes when they
        are first asked for (a run that is only looked at in part, or not at all, pays
        for no post-processing it does not read)."""
        r = cls(t, {}, events=events, stats=stats, state_names=state_names)
        r._assemble = assemble
        return r

    def _ready(self) -> None:
        if self._assemble is not None:
            assemble, self._assemble = self._assemble, None
            self._channels, self._balance = assemble()

    @property
    def channels(self) -> dict[str, np.ndarray]:
        """Every channel by name (arrays over :attr:`t`)."""
        self._ready()
        return self._channels

    @channels.setter
    def channels(self, value: dict[str, np.ndarray]) -> None:
        self._ready()
        self._channels = value

    @property
    def energy_balance(self) -> EnergyBalance | None:
        """The :class:`EnergyBalance` of the whole run (None when run with
        ``energy=False`` on a model without stores)."""
        self._ready()
        return self._balance

    @energy_balance.setter
    def energy_balance(self, value: EnergyBalance | None) -> None:
        self._ready()
        self._balance = value

    def __getstate__(self) -> dict:
        self._ready()
        return self.__dict__.copy()

    @property
    def names(self) -> list[str]:
        return list(self.channels)

    @property
    def x(self) -> np.ndarray:
        """The states as an ``(n, N)`` array."""
        return np.array([self.channels[k] for k in self.state_names])

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            raise SignalError(f"no channel {name!r} in the result", where=name,
                              hint=suggest(name, self.names, what="channels",
                                           shown=20)) from None

    def __contains__(self, name: str) -> bool:
        return name in self.channels or name == "t"

    def __repr__(self) -> str:
        return (f"Result({len(self.t)} samples, t = {self.t[0]:g}…{self.t[-1]:g} s, "
                f"{len(self.channels)} channels)")

    def _repr_html_(self) -> str:
        """Jupyter's view: samples and channels, the energy balance, events, solver
        statistics (:func:`pog.simulation.display.result_html`)."""
        from .display import result_html
        return result_html(self)

    def plot(self, *channels: str, ax: Axes | None = None, title: str | None = None
             ) -> Figure:
        """Plot channels against ``t`` (s): one panel each, sharing the time axis, labelled
        with the channel's unit where known; all in the one ``ax`` when given (with a
        legend). No channel names: the states. An unknown name raises
        :class:`~pog.errors.SignalError` naming the closest channels. Returns the
        matplotlib figure (made with pyplot, so that Jupyter shows it)."""
        from .display import plot_channels
        return plot_channels(self, channels, ax=ax, title=title)

    @staticmethod
    def _target(path, overwrite: bool) -> pathlib.Path:
        p = pathlib.Path(path)
        if p.exists() and not overwrite:
            raise ModelError(f"file {str(p)!r} exists already", where=str(p),
                             hint="pass overwrite=True to replace it, or choose another name")
        return p

    def to_csv(self, path: str | os.PathLike, *, overwrite: bool = False,
               channels: Sequence[str] | None = None) -> pathlib.Path:
        """Write ``t`` and the channels as CSV (header line of names); never replaces an
        existing file unless ``overwrite``."""
        from ..io import atomic_path

        p = self._target(path, overwrite)
        names = list(channels or self.names)
        data = np.column_stack([self.t] + [self[k] for k in names])
        with atomic_path(p, suffix=".csv") as tmp:
            np.savetxt(tmp, data, delimiter=",", header=",".join(["t"] + names), comments="",
                       fmt="%.17g")
        return p

    def to_npz(self, path: str | os.PathLike, *, overwrite: bool = False) -> pathlib.Path:
        """Write ``t`` and every channel to a NumPy ``.npz`` archive (names as keys)."""
        from ..io import atomic_path

        p = self._target(path, overwrite)
        if p.suffix != ".npz":
            raise ModelError(f"{str(p)!r}: an npz archive needs the suffix .npz",
                             where=str(p), hint="e.g. run.npz")
        with atomic_path(p, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, t=self.t, **self.channels)  # type: ignore[arg-type]
        return p

    def to_pandas(self) -> pandas.DataFrame:
        """The channels as a ``pandas.DataFrame`` indexed by ``t`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ModelError("to_pandas needs pandas", hint="pip install pandas, or use "
                                                            "to_csv / to_npz") from None
        return pd.DataFrame(self.channels, index=pd.Index(self.t, name="t"))


class Trajectory:
    """The samples a solver has computed: times ``t`` (s), the states with the power
    integrals beside them (``z``: ``n + npw`` rows), and the discrete run-time values that
    held during each sample. Filled piece by piece; an interrupted run keeps what it has."""

    def __init__(self, n: int):
        self.n = n
        self._t: list[np.ndarray] = []
        self._z: list[np.ndarray] = []
        self._w: list[np.ndarray] = []

    def __len__(self) -> int:
        return sum(len(t) for t in self._t)

    def add(self, t: np.ndarray, z: np.ndarray, w: np.ndarray) -> None:
        """Samples at the times ``t`` (k,), states ``z`` (N, k), all with the discrete
        values ``w`` (nw,) or one column of them per sample (nw, k)."""
        t = np.array(t, dtype=float).reshape(-1)  # copies: the solvers reuse their buffers
        k = len(t)
        if k == 0:
            return
        self._t.append(t)
        self._z.append(np.array(z, dtype=float).reshape(-1, k))
        w = np.array(w, dtype=float)
        # one column for all k samples is repeated only when the arrays are asked for
        self._w.append(w.reshape(-1, 1) if w.ndim == 1 else w)

    def add_point(self, t: float, z: np.ndarray, w: np.ndarray) -> None:
        self.add(np.array([t]), np.asarray(z, dtype=float).reshape(-1, 1), w)

    @property
    def last_time(self) -> float | None:
        return float(self._t[-1][-1]) if self._t else None

    def arrays(self, t0: float, z0: np.ndarray, w0: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(T, X, Q, W)``: times, states (n, N), power integrals (npw, N) and discrete
        values (nw, N); the initial point alone when nothing was computed."""
        if not self._t:
            T, Z, W = np.array([t0]), np.asarray(z0, dtype=float)[:, None], w0[:, None]
        else:
            T = np.concatenate(self._t)
            Z = np.concatenate(self._z, axis=1)
            W = np.concatenate([w if w.shape[1] == len(t) else
                                np.repeat(w, len(t), axis=1)
                                for t, w in zip(self._t, self._w)], axis=1)
        return T, Z[:self.n], Z[self.n:], W


def resample(T: np.ndarray, X: np.ndarray, Q: np.ndarray, W: np.ndarray,
             grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """States and power integrals interpolated linearly at ``grid``; the discrete values
    held from the last sample at or before each grid time."""
    Xi = np.array([np.interp(grid, T, row) for row in X]).reshape(len(X), len(grid))
    Qi = np.array([np.interp(grid, T, row) for row in Q]).reshape(len(Q), len(grid))
    idx = np.clip(np.searchsorted(T, grid, side="right") - 1, 0, len(T) - 1)
    return grid, Xi, Qi, W[:, idx]


def _sampled(f: Callable[[float], np.ndarray], T: np.ndarray, rows: int,
             constant: bool) -> np.ndarray:
    """``f`` at every time of ``T`` as a (rows, N) array (one call when it is constant)."""
    N = len(T)
    if not rows:
        return np.zeros((0, N))
    if constant:
        return np.repeat(np.asarray(f(T[0]), dtype=float).reshape(rows, 1), N, axis=1)
    return np.array([f(t) for t in T]).T.reshape(rows, N)


def make_result(problem: Any, T: np.ndarray, X: np.ndarray, Q: np.ndarray,
                history: np.ndarray | None, records: Sequence[EventRecord],
                stats: Mapping[str, Any], jumps: Mapping[str, float] | None = None) -> Result:
    """The :class:`Result` of ``problem`` from its samples: ``T`` (N,) s, states ``X``
    (n, N), power integrals ``Q`` (npw, N) from ``t0``, ``history`` the discrete run-time
    values during each sample (nw, N), and ``jumps`` the stored energy added at events (J)."""
    cm = problem.compiled
    T = np.asarray(T, dtype=float)
    # the signals now (the user's functions of t are called during the run's call, and
    # raise there); the compiled post-processing when the result is first read
    U, W = _signals(problem, T, history)
    jumps = dict(jumps or {})

    def assemble() -> tuple[dict, EnergyBalance | None]:
        return _channels(problem, T, X, Q, U, W, jumps)

    return Result.deferred(T, assemble, events=records, stats=stats,
                           state_names=cm.state_names)


def _signals(problem: Any, T: np.ndarray, history: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """The inputs ``U`` (m, N) and run-time values ``W`` (nw, N) at the samples ``T``."""
    cm = problem.compiled
    sig = problem.signals
    N = len(T)
    U = _sampled(sig.u_of, T, len(cm.input_names), sig.u_constant)
    nw = len(cm.runtime_names)
    W = np.repeat(np.asarray(problem.w0, dtype=float).reshape(nw, 1), N, axis=1) if nw \
        else np.zeros((0, N))
    if nw and history is not None and history.shape == (nw, N):
        W = np.array(history, dtype=float)
    for iv, idv, f in sig.time_varying:
        W[iv] = [f(t) for t in T]
        W[idv] = [time_derivative(f, t) for t in T]
    return U, W


def _channels(problem: Any, T: np.ndarray, X: np.ndarray, Q: np.ndarray, U: np.ndarray,
              W: np.ndarray, jumps: dict[str, float]
              ) -> tuple[dict[str, np.ndarray], EnergyBalance | None]:
    """The channels of :func:`make_result` and the energy balance."""
    cm = problem.compiled
    sig = problem.signals
    p = problem.p
    channels: dict[str, np.ndarray] = {}
    for i, name in enumerate(cm.state_names):
        channels[name] = X[i]
    for i, name in enumerate(cm.input_names):
        channels.setdefault(name, U[i])
    # contiguous once; outputs, powers and energies in one pass over the samples
    Tc, Xc, Uc, Wc = (np.ascontiguousarray(a, dtype=float) for a in (T, X, U, W))
    Y, P, E = cm.evaluate_all((0, 1, 2), Tc, Xc, Uc, p, Wc)
    for i, name in enumerate(cm.output_names):
        channels.setdefault(name, Y[i] if Y.flags.writeable else np.array(Y[i], dtype=float))
    for k, name in enumerate(cm.runtime_names):
        if not name.startswith("d") or "/dt" not in name:
            channels.setdefault(name, W[k])
    for i, name in enumerate(cm.power_names):
        channels[name] = P[i] if P.flags.writeable else np.array(P[i], dtype=float)
    for i, name in enumerate(cm.energy_names):
        channels[name] = E[i] if E.flags.writeable else np.array(E[i], dtype=float)
    if len(cm.energy_names):
        channels["E_total"] = E.sum(axis=0)
    if not len(cm.energy_names):
        E0 = np.zeros(0)
    elif T[0] > problem.t0:  # the grid starts late: the balance still covers [t0, t_end]
        t0 = np.array([problem.t0])
        x0, u0 = problem.x0.reshape(-1, 1), sig.u_of(problem.t0).reshape(-1, 1)
        w0 = sig.w_of(np.asarray(problem.w0, dtype=float), problem.t0).reshape(-1, 1)
        E0 = cm.evaluate_all((2,), t0, x0, u0, p, w0)[0][:, 0]
    else:
        E0 = E[:, 0]
    balance = _balance(cm, Q, E, E0, channels, jumps) if problem.energy else None
    return channels, balance


def _balance(cm: Any, Q: np.ndarray, E: np.ndarray, E0: np.ndarray,
             channels: dict[str, np.ndarray], jumps: dict[str, float]) -> EnergyBalance | None:
    """The energy balance of the whole run, ``[t0, t_end]``, and the running integrals
    ``W_*`` (J) from ``t0``: the power integrals ``Q`` start at 0 at ``t0`` (whatever the
    first output time), and ``E0`` are the stored energies at ``t0``."""
    dE_v = (E[:, -1] - E0).tolist() if len(cm.energy_names) else []
    dE = {name[2:]: v for name, v in zip(cm.energy_names, dE_v)}
    scale_E = float(np.abs(channels["E_total"]).max()) if "E_total" in channels else 0.0
    if len(Q):
        Qc = np.array(Q, dtype=float)  # the result's own copy of the integrals
        for i, name in enumerate(cm.power_names):
            channels["W" + name[1:]] = Qc[i]
        terms: dict[str, dict[str, float]] = {"supply": {}, "dissipation": {},
                                              "exchanged": {}}
        for name, kind, v in zip(cm.power_names, cm.power_kinds, Qc[:, -1].tolist()):
            terms[kind][name[2:]] = v
        sup, dis, exc = terms["supply"], terms["dissipation"], terms["exchanged"]
        err = sum(sup.values()) + sum(exc.values()) + sum(jumps.values()) - \
            sum(dE.values()) - sum(dis.values())
        scale = max([abs(v) for v in (*sup.values(), *dis.values(), *exc.values(),
                                      *dE.values(), *jumps.values())] +
                    [abs(sum(dE.values())), scale_E, 1e-300])
        return EnergyBalance(sup, dis, exc, dE, float(err), float(abs(err) / scale), jumps)
    if len(cm.energy_names):
        err = sum(jumps.values()) - sum(dE.values())
        scale = max([abs(v) for v in (*dE.values(), *jumps.values())] + [1e-300])
        return EnergyBalance({}, {}, {}, dE, float(err), float(abs(err) / scale), jumps)
    return None
