"""Where the cases run: in this process, on a local process pool, or on a Dask cluster.

Each executor takes the cases still to run in *units* (one case, or a batch for a case
with ``batch`` and ``run_batch``: :func:`_units`), runs each unit as one task and stores
its rows as the unit comes back. The case is shipped to each worker once (a pool's
initializer, a Dask broadcast) and made ready there once (its ``setup()``, cached by the
study's token in :data:`_READY`). On the worker, a case never raises: what it returns, or
the exception that ended it, becomes its row's outcome (:func:`_outcome`).
"""

from __future__ import annotations

import math
import os
import pickle
import time
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from ..errors import StudyError
from .case import _WithChannels
from .space import Value
from .store import _channels_dir, _Store, _write_channels

if TYPE_CHECKING:
    from .runner import _Progress

__all__ = ["EXECUTORS", "RUNNERS", "run_serial", "run_processes", "run_dask",
           "exit_with_parent", "usable_cpus"]

#: the executors of :meth:`Study.run`
EXECUTORS = ("serial", "processes", "dask")
_DASK_HINT = 'pip install -e ".[dask]"  (or: pip install "dask[distributed]")'

#: a case to run: (case id, index in the space, params)
Item = tuple[str, int, dict]


# ----------------------------------------------------------------------------------------
# One case on a worker (module-level: picklable, and the per-process cache lives here)
# ----------------------------------------------------------------------------------------

#: cases made ready in this process (their ``setup()`` done), by token
_READY: dict[str, Any] = {}


def _ready(token: str, case: Any) -> Any:
    """The case of ``token``, set up once in this process."""
    got = _READY.get(token)
    if got is None:
        setup = getattr(case, "setup", None)
        if callable(setup):
            setup()
        _READY[token] = got = case
    return got


def _init_worker(token: str, payload: bytes, parent: int | None = None) -> None:
    """Process-pool initializer: end with the study's process ``parent`` (if given,
    :func:`exit_with_parent`), receive the case once, and set it up."""
    if parent is not None:
        exit_with_parent(parent)
    _ready(token, pickle.loads(payload))


#: seconds between two looks of the watchdog at the parent process
WATCH_INTERVAL = 0.5


def usable_cpus() -> int:
    """The number of cores this process may run on: its CPU affinity where the platform
    tells it (``taskset``, a container's cpuset), else ``os.cpu_count()`` (which counts
    the whole machine's cores), at least 1. The default number of worker processes."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # no affinity on this platform
        return os.cpu_count() or 1


def exit_with_parent(parent: int) -> None:
    """Make this worker process end when the process ``parent`` (the study's) ends, even
    by ``kill -9``, which gives the pool no chance to stop its workers: on Linux the kernel
    sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon
    thread looks every :data:`WATCH_INTERVAL` s and ends the process when its parent
    changed (it was re-parented: the parent died) or ``parent`` no longer runs."""
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl here: the watchdog alone
            pass
    first = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(WATCH_INTERVAL)
            if os.getppid() != first or not _alive(parent):
                os._exit(1)

    threading.Thread(target=watch, name="pog-parent-watchdog", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists (another user's: PermissionError)
        return True
    return True


def _scalar(k: str, v: Any) -> float | str:
    if isinstance(v, str):
        return v
    if v is None:
        return float("nan")
    arr = np.asarray(v)
    if arr.shape != ():
        raise StudyError(f"metric {k!r} is not a scalar (shape {arr.shape})", where=k,
                         hint="return one number per metric (reduce channels in the case)")
    return float(arr)


def _outcome(out: Any, wall: float) -> dict[str, Any]:
    """A case's row outcome from what it returned (or the exception that ended it)."""
    try:
        if isinstance(out, BaseException):
            raise out
        if not isinstance(out, Mapping):
            raise StudyError(f"the case returned {type(out).__name__}, not a mapping of "
                             "metrics", hint="return {metric name: number}")
        metrics = {str(k): _scalar(str(k), v) for k, v in out.items()}
        done = {"status": "ok", "error": "", "wall_s": wall, "metrics": metrics}
        channels = out.channels if isinstance(out, _WithChannels) else None
        if channels:
            done["channels"] = {str(k): (np.asarray(t, dtype=float),
                                         np.asarray(y, dtype=float))
                                for k, (t, y) in channels.items()}
        return done
    except Exception as exc:  # the case failed: record it, go on
        text = f"{type(exc).__name__}: {exc}".replace("\r", " ").replace("\n", " ")
        return {"status": "error", "error": text, "wall_s": wall, "metrics": {}}


def _run_one(token: str, params: dict[str, Value], case: Any = None) -> dict[str, Any]:
    """Run one case; never raises for the case's own errors: they become the row's
    ``error`` (its type and message)."""
    fn = _ready(token, case) if case is not None else _READY[token]
    t0 = time.perf_counter()
    try:
        out = fn(dict(params))
    except Exception as exc:  # the case failed: record it, go on
        out = exc
    return _outcome(out, time.perf_counter() - t0)


def _run_unit(token: str, unit: list[dict[str, Value]], case: Any = None) -> list[dict]:
    """Run a unit of cases: one by one, or in one ``run_batch`` call when the case has
    a ``batch`` size (each case's ``wall_s`` is then its share of the batch)."""
    fn = _ready(token, case) if case is not None else _READY[token]
    if not getattr(fn, "batch", None) or not callable(getattr(fn, "run_batch", None)):
        return [_run_one(token, p, case) for p in unit]
    t0 = time.perf_counter()
    try:
        outs = list(fn.run_batch([dict(p) for p in unit]))
        if len(outs) != len(unit):
            raise StudyError(f"run_batch returned {len(outs)} results for {len(unit)} "
                             "cases", hint="return one result (or exception) per case")
    except Exception as exc:  # the batch itself failed: every case of it records why
        outs = [exc] * len(unit)
    share = (time.perf_counter() - t0) / len(unit)
    return [_outcome(o, share) for o in outs]


def _run_task(token: str, unit: list[dict[str, Value]]) -> list[dict]:
    return _run_unit(token, unit)


def _run_remote(case: Any, token: str, unit: list[dict[str, Value]]) -> list[dict]:
    return _run_unit(token, unit, case)


def _units(todo: list, case: Any, workers: int) -> list[list]:
    """The cases in task-sized units: one case each, or batches of at most the case's
    ``batch`` size, made smaller so that each of ``workers`` workers gets about four."""
    size = getattr(case, "batch", None)
    if not size or not callable(getattr(case, "run_batch", None)):
        return [[c] for c in todo]
    if workers > 1:
        size = max(1, min(int(size), math.ceil(len(todo) / (4 * workers))))
    return [todo[i:i + size] for i in range(0, len(todo), size)]


# ----------------------------------------------------------------------------------------
# The executors
# ----------------------------------------------------------------------------------------

def _store_unit(st: _Store, bar: _Progress, unit: list[Item], outcomes: list[dict]) -> None:
    """Store a finished unit: each case's channels file, then the rows in one append."""
    for (cid, _, _), o in zip(unit, outcomes):
        if o.get("channels"):  # before the row: a stored row always has its channels
            _write_channels(_channels_dir(st.path), cid, o.pop("channels"))
    st.add_many([(cid, i, p, o) for (cid, i, p), o in zip(unit, outcomes)])
    for _ in unit:
        bar.step()


def run_serial(case: Any, todo: list[Item], st: _Store, bar: _Progress, token: str,
               **_: Any) -> None:
    """Run the cases ``todo`` one unit after the other in this process."""
    _ready(token, case)
    for unit in _units(todo, case, 1):
        _store_unit(st, bar, unit, _run_task(token, [p for _, _, p in unit]))


def run_processes(case: Any, todo: list[Item], st: _Store, bar: _Progress, token: str, *,
                  workers: int | None, mp_context: Any, **_: Any) -> None:
    """Run the cases ``todo`` on a local pool of ``workers`` processes (default: every
    core), the case sent to each process once, by the pool's initializer."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    try:
        payload = pickle.dumps(case)
    except Exception as exc:
        raise StudyError(f"the case cannot be sent to worker processes: {exc}",
                         hint="define the case function at module level (not a lambda "
                              "or a closure), or use executor='serial'") from None
    n = min(workers or usable_cpus(), len(todo))
    units = _units(todo, case, n)
    n = min(n, len(units))
    pool = ProcessPoolExecutor(max_workers=n, initializer=_init_worker,
                               initargs=(token, payload, os.getpid()),
                               mp_context=mp_context)
    try:
        futures = {pool.submit(_run_task, token, [p for _, _, p in u]): u for u in units}
        for fut in as_completed(futures):
            try:
                outcomes = fut.result()
            except BrokenProcessPool:
                raise StudyError("a worker process died (killed, or out of memory); the "
                                 "finished cases are stored", where=str(st.path),
                                 hint="run the study again to resume") from None
            _store_unit(st, bar, futures[fut], outcomes)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def run_dask(case: Any, todo: list[Item], st: _Store, bar: _Progress, token: str, *,
             client: Any, scheduler: str | None, **_: Any) -> None:
    """Run the cases ``todo`` on a Dask cluster (``client``, or a new client of
    ``scheduler``), the case broadcast to every worker once."""
    try:
        import distributed
    except ImportError:
        raise StudyError("executor 'dask' needs dask.distributed, which is not installed",
                         where="executor", hint=_DASK_HINT) from None
    own = client is None
    if own:
        if scheduler is None:
            raise StudyError("executor 'dask' needs a client or a scheduler address",
                             where="scheduler",
                             hint="pass client=distributed.Client(...) or "
                                  "scheduler='tcp://host:8786'")
        try:
            client = distributed.Client(scheduler)
        except (OSError, ValueError, TypeError) as exc:  # nobody there, a malformed address
            raise StudyError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}",
                             where="scheduler",
                             hint="is a scheduler running there? start one with 'dask "
                                  "scheduler' and give its address, tcp://host:8786") from None
    try:
        # one copy of the case per worker, not one per task
        remote = client.scatter(case, broadcast=True, hash=False)
        try:
            n = max(1, sum(client.nthreads().values()))
        except Exception:  # noqa: BLE001 - the batch size only balances the load
            n = 1
        futures = {}
        for unit in _units(todo, case, n):
            f = client.submit(_run_remote, remote, token, [p for _, _, p in unit],
                              pure=False, key=f"pog-case-{token}-{unit[0][0]}")
            futures[f] = unit
        try:
            for fut in distributed.as_completed(list(futures)):
                unit = futures[fut]
                try:
                    outcomes = fut.result()
                except Exception as exc:  # the worker itself was lost
                    outcomes = [{"status": "error", "wall_s": float("nan"),
                                 "metrics": {}, "error": f"{type(exc).__name__}: {exc}"}
                                for _ in unit]
                _store_unit(st, bar, unit, outcomes)
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        if own:
            client.close()


#: the executor functions, by name
RUNNERS: dict[str, Callable[..., None]] = {"serial": run_serial, "processes": run_processes,
                                           "dask": run_dask}
