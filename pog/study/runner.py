"""The study: a case over a space, run into a resumable result store.

:meth:`Study.run` opens the store, leaves out every case already in it (by case id; a
failed case too, unless ``retry_failed``; an ``ok`` row missing the channels the case
keeps runs again), runs the rest on the chosen executor (:mod:`pog.study.workers`) with a
progress bar, and returns the whole table in the space's order.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import StudyError
from ..io.lock import writer_lock
from ..io.origin import provenance
from ..progress import new_bar
from .case import ModelCase
from .result import StudyResult
from .space import Space, case_id
from .store import FIXED_COLUMNS, _channels_dir, _has_channels, _Store
from .workers import _READY, EXECUTORS, RUNNERS

__all__ = ["Study"]


class _Progress:
    """A bar of ``done/total cases``, rate and time left on stderr
    (:func:`pog.progress.new_bar`; a callback may replace it)."""

    def __init__(self, total: int, already: int, enabled: bool | Callable | None):
        self.total, self.done, self.fresh = total, already, 0
        self.start = time.perf_counter()
        self.callback = enabled if callable(enabled) else None
        self.bar = new_bar(total, "cases", unit="case", initial=already, leave=True,
                           show=None if enabled is None else
                           (bool(enabled) and self.callback is None))

    def step(self) -> None:
        self.done += 1
        self.fresh += 1
        if self.callback is not None:
            el = time.perf_counter() - self.start
            rate = self.fresh / el if el > 0 else float("inf")
            left = (self.total - self.done) / rate if rate > 0 else float("inf")
            self.callback(self.done, self.total, rate, left)
        else:
            self.bar.update()

    def close(self) -> None:
        self.bar.close()


class Study:
    """A case (``params -> {metric: scalar}``; e.g. a :class:`ModelCase`) over a
    :class:`Space`.

    ``metrics``: the metric names (the store's columns); default: those of a
    :class:`ModelCase`, else those the first successful case returns.
    """

    def __init__(self, case: Callable[[dict], Mapping[str, Any]], space: Space, *,
                 metrics: Sequence[str] | None = None, name: str | None = None,
                 definition: Mapping[str, Any] | None = None):
        if not callable(case):
            raise StudyError(f"a study's case must be callable, got {type(case).__name__}",
                             hint="pass a function params -> {metric: value}, or a "
                                  "pog.study.ModelCase")
        if not isinstance(space, Space):
            raise StudyError(f"a study's space must be a pog.study.Space, got "
                             f"{type(space).__name__}",
                             hint="use pog.study.grid, points or samples")
        self.case = case
        self.space = space
        self.metrics = list(metrics) if metrics is not None else \
            getattr(case, "metric_names", None)
        self.name = name or getattr(case, "__name__", type(case).__name__)
        if definition is None:
            got = getattr(case, "definition", None)
            definition = got() if callable(got) else got
        if definition is not None and not isinstance(definition, Mapping):
            raise StudyError(f"a study's definition must be a mapping, got "
                             f"{type(definition).__name__}", where="definition")
        self._definition = dict(definition) if definition is not None else None

    @property
    def definition(self) -> dict[str, Any]:
        """Everything besides the swept values that defines this study's cases: the pog
        version, the metric names and the case's ``definition`` (``Study(definition=…)``,
        else the case's own ``definition`` attribute or method: a :class:`ModelCase` gives
        its model, time span, initial values and solver options). A store holds one study:
        resuming it with another definition is refused."""
        from .. import __version__

        return {"pog": __version__,
                "metrics": list(self.metrics) if self.metrics is not None else None,
                **(self._definition or {})}

    def cases(self) -> list[tuple[str, int, dict]]:
        """``(case id, index, params)`` of every point; duplicates run once."""
        seen, out = set(), []
        for i, p in enumerate(self.space.points):
            cid = case_id(p)
            if cid not in seen:
                seen.add(cid)
                out.append((cid, i, dict(p)))
        return out

    def run(self, store: str | os.PathLike, *, executor: str = "processes",
            workers: int | None = None, client: Any = None, scheduler: str | None = None,
            retry_failed: bool = False, progress: bool | Callable | None = False,
            mp_context: Any = None) -> StudyResult:
        """Run every case not already in ``store`` (a CSV path) and return the whole table.

        ``executor``: ``"serial"`` (this process), ``"processes"`` (a local process pool of
        ``workers`` processes, default every core) or ``"dask"`` (a ``distributed.Client``
        given as ``client``, or the ``scheduler`` address ``"tcp://host:8786"``).
        ``retry_failed`` runs the cases stored as failed again. ``progress``: ``True`` for a
        bar on stderr, ``None`` for one only on a terminal (:func:`pog.progress.enabled`),
        or a function ``(done, total, rate /s, seconds left)``.
        """
        if executor not in EXECUTORS:
            raise StudyError(f"unknown executor {executor!r}", where="executor",
                             hint="use " + ", ".join(EXECUTORS))
        if (client is not None or scheduler is not None) and executor != "dask":
            executor = "dask"
        if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
            raise StudyError(f"workers must be a positive integer, got {workers!r}",
                             where="workers")
        path = pathlib.Path(store)
        with writer_lock(path.with_name(path.name + ".lock"), f"result store {path}"):
            return self._run(path, executor=executor, workers=workers, client=client,
                             scheduler=scheduler, retry_failed=retry_failed,
                             progress=progress, mp_context=mp_context)

    def _run(self, path: pathlib.Path, *, executor: str, workers: int | None, client: Any,
             scheduler: str | None, retry_failed: bool, progress: bool | Callable | None,
             mp_context: Any) -> StudyResult:
        st = _Store(path, self.space.names, self.metrics, self.definition,
                    provenance(study=self.name, executor=executor))
        keeps: list[str] = list(getattr(self.case, "channels", None) or ()) \
            if isinstance(self.case, ModelCase) else []

        def stored(cid: str) -> bool:
            row = st.done.get(cid)
            if row is None or (retry_failed and row["status"] != "ok"):
                return False
            # a row without the channels this study keeps (a store of an earlier study
            # without them) runs again
            return not (keeps and row["status"] == "ok" and
                        not _has_channels(_channels_dir(path), cid, keeps))

        todo = [c for c in self.cases() if not stored(c[0])]
        bar = _Progress(len(self.cases()), len(self.cases()) - len(todo), progress)
        token = hashlib.sha256(f"{id(self.case)}:{time.time_ns()}:{os.getpid()}"
                               .encode()).hexdigest()[:16]
        try:
            if todo:
                RUNNERS[executor](self.case, todo, st, bar, token, workers=workers,
                                  client=client, scheduler=scheduler, mp_context=mp_context)
        finally:
            st.close()
            bar.close()
            _READY.pop(token, None)
        rows = []
        for cid, i, p in self.cases():
            r = dict(st.done[cid])
            r["index"] = i
            rows.append(r)
        return StudyResult(st.header or list(FIXED_COLUMNS) + list(self.space.names),
                           rows, parameters=self.space.names, computed=len(todo), path=path)
