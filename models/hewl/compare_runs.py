"""The runs of ``hewl compare`` as independent tasks, in this process or on a process pool.

A cycle's comparison (:func:`hewl.compare.compare_cycle`) is five independent pieces of
work, each a chain of runs that shares its compiled loops:

* ``hybrid``: the hybrid on the cycle and, with ``fair``, rule (7)'s charge-sustaining
  search from it (:func:`hewl.fair.charge_sustaining`; the run is the search's first);
* ``conventional``: the conventional machine at 1800 rpm and, with ``fair``, at each
  work speed of the band (:func:`hewl.fair.work_speed_band`, the same compiled loop);
* ``repeated``: the hybrid over :data:`hewl.compare.REPEATS` cycles back to back;
* ``variant`` and ``variant_repeated``: the same two of the hybrid with the other
  electric path (:func:`hewl.compare.variant_key`), with ``losses``.

:func:`run_tasks` runs them in order (``jobs=1``) or on ``jobs`` processes; every run
is deterministic (the same compiled code, start and parameters give the same numbers),
so the comparison is the same, digit for digit, however many processes ran it. What
comes back from a process is what the comparison reads of its runs (:class:`RunView`:
the columns, the summary, the parameters, the signals the loss check reads); a user's
error in a process comes back as that error, its warnings as warnings here.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .compare import _hybrid_metrics, _savings, machine_metrics, repeated_hybrid, variant_key
from .conventional import simulate_conventional
from .cycle import Cycle
from .engine import EngineMaps
from .params import defaults
from .simulation import simulate_hewl

__all__ = ["RunView", "cycle_tasks", "assemble", "schedule", "run_tasks", "TASK_ORDER", "LOOPS"]

#: the pieces of a cycle's comparison, the longest chains first (a pool starts them first)
TASK_ORDER = ("hybrid", "repeated", "variant_repeated", "conventional", "variant")
#: the compiled loop each piece runs on (the cycle is run-time data: every cycle's alike)
LOOPS = {"hybrid": "hybrid", "repeated": "hybrid", "variant_repeated": "variant",
         "variant": "variant", "conventional": "conventional"}
#: the signals of a run :func:`hewl.fair.loss_symmetry` reads (their first value)
_LOSS_SIGNALS = ("eta_gb", "fuel_cut", "eta_pd")


@dataclasses.dataclass(frozen=True)
class RunView:
    """What the comparison reads of a run (a :class:`hewl.simulation.HewlRun` or
    :class:`hewl.conventional.ConventionalRun`): its ``columns``, ``summary`` and
    ``values`` (the hybrid's parameters; empty for the conventional machine), and as ``result`` the first samples of the signals the loss check reads
    (:func:`hewl.fair.loss_symmetry`). Small enough to travel back from a process."""

    columns: Mapping[str, np.ndarray]
    summary: Mapping[str, Any]
    values: Mapping[str, float]
    result: Mapping[str, np.ndarray]

    @classmethod
    def of(cls, run) -> "RunView":
        return cls(run.columns, run.summary, dict(getattr(run, "values", {})),
                   {k: np.asarray(run.result[k][:1]) for k in _LOSS_SIGNALS
                    if k in run.result})


def _hybrid(cyc: Cycle, kind: str, overrides: Mapping[str, float] | None, fair: bool,
            view: bool) -> dict[str, Any]:
    from .fair import charge_sustaining

    hyb = simulate_hewl(cyc, kind=kind, overrides=overrides)
    out: dict[str, Any] = {"metrics": _hybrid_metrics(hyb, EngineMaps())}
    if fair:
        out["charge_sustaining"] = charge_sustaining(cyc, kind=kind, overrides=overrides,
                                                     run=hyb)
    out["run"] = RunView.of(hyb) if view else hyb
    return out


def _conventional(cyc: Cycle, overrides: Mapping[str, float] | None, fair: bool,
                  view: bool) -> dict[str, Any]:
    from .fair import work_speed_band

    conv = simulate_conventional(cyc, overrides=overrides)
    cm = machine_metrics(conv.columns, conv.summary["fuel_g"], EngineMaps())
    cm["energy_balance"] = conv.summary["energy_balance"]
    band = work_speed_band(cyc, overrides=overrides, compiled=conv.compiled) if fair else None
    return {"metrics": cm, "band": band, "run": RunView.of(conv) if view else conv}


def _repeated(cyc: Cycle, kind: str, overrides: Mapping[str, float] | None
              ) -> dict[str, Any]:
    return repeated_hybrid(cyc, kind=kind, overrides=overrides, eng=EngineMaps())


def _variant(cyc: Cycle, kind: str, overrides: Mapping[str, float]) -> dict[str, Any]:
    return _hybrid_metrics(simulate_hewl(cyc, kind=kind, overrides=overrides), EngineMaps())


def cycle_tasks(cyc: Cycle, *, overrides: Mapping[str, float] | None = None,
                kind: str = "elastic", losses: bool = True, repeated: bool = True,
                fair: bool = True, view: bool = False) -> dict[str, tuple]:
    """The pieces of ``cyc``'s comparison (module docstring) as ``name → (function,
    *arguments)``, in :data:`TASK_ORDER`; ``view``: the runs come back as
    :class:`RunView` (for a process pool)."""
    tasks: dict[str, tuple] = {"hybrid": (_hybrid, cyc, kind, overrides, fair, view)}
    if repeated:
        tasks["repeated"] = (_repeated, cyc, kind, overrides)
    if losses:
        ov = {**(overrides or {}), "loss_model": variant_key(overrides)[1]}
        if repeated:
            tasks["variant_repeated"] = (_repeated, cyc, kind, ov)
    tasks["conventional"] = (_conventional, cyc, overrides, fair, view)
    if losses:
        tasks["variant"] = (_variant, cyc, kind, ov)
    assert list(tasks) == [k for k in TASK_ORDER if k in tasks]
    return tasks


def schedule(per: Sequence[Mapping[str, tuple]]) -> tuple[list[tuple[int, str]], list]:
    """The order of the pieces of every cycle (``per[i]``: cycle ``i``'s
    :func:`cycle_tasks`) on a pool, as ``(cycle, piece)``, and what each waits for
    (:func:`run_tasks`' ``after``): first one run of each compiled loop (:data:`LOOPS`,
    its shortest piece), which on an empty cache generates and builds the loop once;
    then the rest, the longest chains first (:data:`TASK_ORDER`)."""
    order = [(i, k) for k in TASK_ORDER for i, t in enumerate(per) if k in t]
    gates: dict[str, int] = {}
    for pos, (i, k) in sorted(enumerate(order), key=lambda e: _SHORTEST.index(e[1][1])):
        gates.setdefault(LOOPS[k], pos)
    first = sorted(gates.values())
    order = [order[p] for p in first] + [o for p, o in enumerate(order) if p not in first]
    at = {LOOPS[order[p][1]]: p for p in range(len(first))}
    after = [None if p < len(first) else at[LOOPS[k]] for p, (_, k) in enumerate(order)]
    return order, after


#: the pieces by their length, the shortest first (a loop's first run)
_SHORTEST = ("variant", "conventional", "repeated", "variant_repeated", "hybrid")


def assemble(cyc: Cycle, done: Mapping[str, Any], *,
             overrides: Mapping[str, float] | None = None) -> tuple[dict[str, Any], Any, Any]:
    """The comparison entry of ``cyc`` from its pieces ``done`` (name → what the task of
    :func:`cycle_tasks` returned), and its hybrid and conventional runs."""
    h, c = done["hybrid"], done["conventional"]
    hyb, conv = h["run"], c["run"]
    hm, cm = h["metrics"], c["metrics"]
    entry = {"hybrid": hm, "conventional": cm,
             "savings_pct": _savings(cm["fuel_g"], hm["fuel_g"]),
             "savings_uncorrected_pct": _savings(cm["fuel_g"], hm["fuel_burnt_g"]),
             "duration_s": float(hyb.columns["t"][-1])}
    if "repeated" in done:
        hm["repeated"] = rep = done["repeated"]
        entry["savings_repeated_pct"] = _savings(cm["fuel_g"], rep["fuel_g"])
    if "charge_sustaining" in h:
        _fair(entry, h["charge_sustaining"], c["band"], overrides, cm["fuel_g"], hyb, conv)
    if "variant" in done:
        key = variant_key(overrides)[0]
        tag = key.removeprefix("hybrid_")
        entry[key] = lm = done["variant"]
        entry[f"savings_{tag}_pct"] = _savings(cm["fuel_g"], lm["fuel_g"])
        entry[f"savings_{tag}_uncorrected_pct"] = _savings(cm["fuel_g"], lm["fuel_burnt_g"])
        if "variant_repeated" in done:
            lm["repeated"] = rep = done["variant_repeated"]
            entry[f"savings_{tag}_repeated_pct"] = _savings(cm["fuel_g"], rep["fuel_g"])
    return entry, hyb, conv


def _fair(entry: dict[str, Any], cs: dict[str, Any], band: dict[str, Any],
          overrides: Mapping[str, float] | None, conv_g: float, hyb, conv) -> None:
    """The like-for-like entries of a cycle (:func:`hewl.compare.compare_cycle`, ``fair``;
    :mod:`hewl.compare`'s docstring), the conventional machine at 1800 rpm being ``conv``."""
    from .fair import cycle_following, following_note, loss_symmetry, savings_range

    vals = {**defaults(), **(overrides or {})}
    if "1800" not in band:
        band["1800"] = {"fuel_g": conv_g, "speed_max_error": conv.summary["speed_max_error"],
                        "pump_shortfall_pct": conv.summary["pump_shortfall_pct"],
                        "following": cycle_following(conv.columns, vals)}
    band = dict(sorted(band.items(), key=lambda kv: float(kv[0])))
    entry["charge_sustaining"] = cs
    entry["work_speed_band"] = band
    entry["savings_fair"] = savings_range(cs["fuel_g"], {k: b["fuel_g"]
                                                         for k, b in band.items()})
    entry["following"] = {"hybrid": cs["following"],
                          "conventional": {k: b["following"] for k, b in band.items()},
                          "notes": following_note(cs["following"],
                                                  {k: b["following"] for k, b in band.items()})}
    entry["loss_symmetry"] = loss_symmetry(hyb, conv, vals)


# ----------------------------------------------------------------------------------------
# Running the tasks
# ----------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Failed:
    """A user's error (:class:`pog.ModelError`) in a process, to be raised here as itself."""

    kind: type
    text: str
    attributes: dict

    def error(self) -> BaseException:
        exc = self.kind.__new__(self.kind)
        Exception.__init__(exc, self.text)
        exc.__dict__.update(self.attributes)
        return exc


def _in_process(f: Callable, args: Sequence) -> tuple[Any, list[tuple[str, type]]]:
    """``f(*args)`` on a worker: its value (or its :class:`_Failed` error) and the warnings
    it gave, as ``(message, category)``."""
    import pickle

    from pog.errors import ModelError

    with warnings.catch_warnings(record=True) as caught:
        try:
            value = f(*args)
        except ModelError as exc:
            attrs = {k: v for k, v in vars(exc).items() if _picklable(v, pickle)}
            value = _Failed(type(exc), str(exc), attrs)
    return value, [(str(w.message), w.category) for w in caught]


def _picklable(x: Any, pickle) -> bool:
    try:
        pickle.dumps(x)
    except Exception:  # noqa: BLE001 - what cannot travel stays behind
        return False
    return True


def _quiet_worker(parent: int) -> None:
    """Pool initializer: end with the process ``parent``, draw no progress bars."""
    from pog.progress import set_quiet
    from pog.study.workers import exit_with_parent

    exit_with_parent(parent)
    set_quiet(True)


def run_tasks(tasks: Sequence[tuple], jobs: int = 1,
              done: Callable[[int], None] | None = None,
              after: Sequence[int | None] | None = None) -> list[Any]:
    """``[f(*args) for f, *args in tasks]``, on ``jobs`` processes when more than one: this
    one and ``jobs − 1`` workers (started in the order given; a worker's warnings are
    given again here, its user's error raised here). ``done(i)`` is called as task ``i`` ends. ``after[i]``: a task
    (an earlier one) that task ``i`` waits for on the pool, or ``None``: the first run of
    a compiled loop, which on an empty cache generates and builds it, before the runs
    that would otherwise generate the same loop at the same time."""
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for i, (f, *args) in enumerate(tasks):
            out.append(f(*args))
            if done is not None:
                done(i)
        return out
    import collections
    import concurrent.futures as cf
    import multiprocessing as mp

    results: list[Any] = [None] * len(tasks)
    after = list(after) if after is not None else [None] * len(tasks)
    waiting: dict[int, list[int]] = {}
    for i, j in enumerate(after):
        if j is not None:
            waiting.setdefault(j, []).append(i)
    ready = collections.deque(i for i, j in enumerate(after) if j is None)
    futures: dict[Any, int] = {}
    # this process is one of the ``jobs``: it runs a task whenever the pool has enough
    # (one running and one queued per worker, so that none waits for this process)
    workers = min(jobs, len(tasks)) - 1
    # the platform's way, as pog.study's pool: on Linux a fork of this process, whose
    # imports the workers share (a new interpreter, elsewhere, imports pog, sympy and scipy
    # again: about 3 s of CPU per worker)
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(),
                                  initializer=_quiet_worker, initargs=(os.getpid(),))

    def finish(i: int, value: Any) -> None:
        results[i] = value
        ready.extend(waiting.pop(i, ()))
        if done is not None:
            done(i)

    def harvest(block: bool) -> None:
        if not futures:
            return
        ended, _ = cf.wait(futures, timeout=None if block else 0,
                           return_when=cf.FIRST_COMPLETED)
        for fu in ended:
            i = futures.pop(fu)
            value, caught = fu.result()
            for message, category in caught:
                warnings.warn(message, category, stacklevel=1)
            if isinstance(value, _Failed):
                raise value.error()
            finish(i, value)

    try:
        while ready or futures:
            while ready and len(futures) < 2 * workers:
                i = ready.popleft()
                f, *args = tasks[i]
                futures[pool.submit(_in_process, f, args)] = i
            if ready:
                i = ready.popleft()
                f, *args = tasks[i]
                finish(i, f(*args))
                harvest(block=False)
            else:
                harvest(block=True)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results
