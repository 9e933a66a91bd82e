"""What went wrong in a run, located: non-finite values, the states that change fastest, the
spent budgets, and the progress bar of a long run."""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np

from ..errors import SolverError
from ..progress import enabled as progress_enabled, new_bar

__all__ = ["nonfinite", "offending", "Probe", "Progress", "BUDGET_HINT", "Budget"]

BUDGET_HINT = "raise max_steps / max_wall_time, or check for a chattering event"

NONFINITE_HINT = ("an input or time-varying parameter function returns NaN/inf, a parameter "
                  "value is invalid (zero mass, negative root, division by zero), or the "
                  "solution blows up (check signs and values)")


class Budget(Exception):
    """A budget of the run (right-hand-side evaluations, wall time) is spent.

    A solver raises it with the located ``error`` once the samples computed so far are in
    its trajectory; the driver then raises ``error`` with them as its ``partial`` result."""

    def __init__(self, message: str, error: SolverError | None = None):
        super().__init__(message)
        self.error = error if error is not None else SolverError(
            f"simulation stopped: {message}", hint=BUDGET_HINT)


def offending(compiled: Any, t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray,
              w: np.ndarray) -> dict[str, float]:
    """The states that are not finite, else the four that change fastest relative to their
    size ``|ẋ_i| / (|x_i| + 10⁻³ max|x|)``, with their values."""
    n = compiled.n
    names = compiled.state_names
    bad = [i for i in range(n) if not np.isfinite(x[i])]
    if bad:
        return {names[i]: float(x[i]) for i in bad}
    try:
        d = np.asarray(compiled.rhs(t, x, u, p, w))
    except Exception:  # noqa: BLE001 - diagnosis only, the solver error is raised anyway
        return {names[i]: float(x[i]) for i in range(min(n, 4))}
    score = np.abs(d) / (np.abs(x) + 1e-3 * (np.abs(x).max() + 1e-12))
    score[~np.isfinite(score)] = np.inf
    return {names[i]: float(x[i]) for i in np.argsort(-score)[:4]}


def nonfinite(compiled: Any, t: float, x: Any, u_of: Callable[[float], np.ndarray],
              p: np.ndarray, w_of: Callable[[float], np.ndarray]) -> SolverError | None:
    """A :class:`~pog.errors.SolverError` naming what is not finite at ``(t, x)`` (states,
    inputs, run-time values, derivatives), or None when everything is."""
    t = float(t)
    x = np.asarray(x, dtype=float)
    n = compiled.n
    parts, states = [], {}
    bad_x = [i for i in range(n) if not np.isfinite(x[i])]
    if bad_x:
        parts.append("state " + ", ".join(compiled.state_names[i] for i in bad_x))
        states = {compiled.state_names[i]: float(x[i]) for i in bad_x}
    try:
        u = np.asarray(u_of(t), dtype=float).reshape(-1)
        w = np.asarray(w_of(t), dtype=float).reshape(-1)
    except Exception:  # noqa: BLE001 - diagnosis only
        return None
    for what, values, names in (("input", u, compiled.input_names),
                                ("time-varying value", w, compiled.runtime_names)):
        bad = [names[i] for i in range(min(len(values), len(names)))
               if not np.isfinite(values[i])]
        if bad:
            parts.append(f"{what} " + ", ".join(bad))
    if not bad_x:
        try:
            with np.errstate(all="ignore"):
                d = np.asarray(compiled.rhs(t, x, u, p, w), dtype=float).reshape(-1)
        except Exception:  # noqa: BLE001 - diagnosis only
            d = np.zeros(n)
        bad_d = [i for i in range(min(n, len(d))) if not np.isfinite(d[i])]
        if bad_d:
            parts.append("derivative of " + ", ".join(compiled.state_names[i] for i in bad_d))
            states = {compiled.state_names[i]: float(x[i]) for i in bad_d}
    if not parts:
        return None
    return SolverError("non-finite values (NaN or inf): " + "; ".join(parts), time=t,
                       states=states, hint=NONFINITE_HINT)


@dataclasses.dataclass(frozen=True)
class Probe:
    """The model with the run's parameters and signals, evaluated at a point ``(t, x)`` to
    say what went wrong there."""

    compiled: Any
    p: np.ndarray
    u_of: Callable[[float], np.ndarray]
    w_of: Callable[[float], np.ndarray]

    def offending(self, t: float, x: np.ndarray) -> dict[str, float]:
        """:func:`offending` at ``(t, x)``."""
        return offending(self.compiled, t, x, self.u_of(t), self.p, self.w_of(t))

    def nonfinite(self, t: float, x: Any) -> SolverError | None:
        """:func:`nonfinite` at ``(t, x)``."""
        return nonfinite(self.compiled, t, x, self.u_of, self.p, self.w_of)


class Progress:
    """A tqdm bar, shown only if tqdm is installed, stderr is a terminal, nothing asked for
    quiet (:func:`pog.progress.set_quiet`, ``POG_QUIET``) and the run has lasted more than
    ``after`` seconds; ``enabled`` forces it on or off."""

    def __init__(self, t0: float, t1: float, enabled: bool | None, after: float = 3.0):
        self.t0, self.t1 = t0, t1
        self.start = time.perf_counter()
        self.after = after
        self.bar: Any = None
        self.requested = enabled

    @property
    def enabled(self) -> bool:
        return progress_enabled(self.requested)

    def update(self, t: float) -> None:
        if self.bar is None:
            # decided only once the run lasts (a short run asks nothing of the terminal)
            if time.perf_counter() - self.start < self.after or not self.enabled:
                return
            self.bar = new_bar(self.t1 - self.t0, "simulating", unit="s(sim)", show=True)
        self.bar.n = min(t - self.t0, self.t1 - self.t0)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
