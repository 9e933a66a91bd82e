"""Design studies: one model (or one case function) run over a parameter space.

A study is a *case* — a function ``params -> {metric: scalar}`` that runs one simulation —
and a *space* of parameter points: a full grid (:func:`grid`), an explicit list
(:func:`points`) or random / Latin-hypercube samples with a seed (:func:`samples`).
:class:`ModelCase` makes a case of a :class:`pog.CompiledModel` and named metrics of its
run. :meth:`Study.run` runs the cases on an executor — ``"serial"``, local processes
(``"processes"``, the default, every core) or a Dask cluster (``"dask"``, optional:
``pip install -e ".[dask]"``) — and appends each finished case to a CSV result store as it
arrives (flushed and synced), so that:

* an interrupted study, run again on the same store, recomputes nothing already stored;
* a failing case records its error text next to its parameters, and the study goes on;
* the table read back is the same on every executor: rows in the order of the space,
  each identified by its case id, a hash of its parameter values (:func:`case_id`);
* a store holds one study: what defines a case besides its swept values
  (:attr:`Study.definition`: the pog version, the model, the options) is recorded beside
  it, and a resume with another definition is refused, naming what differs;
* a store has one writer: :meth:`Study.run` holds its lock file (another run on it is
  refused with :class:`~pog.errors.LockedError`), and the worker processes of a study end
  when its process dies, even by ``kill -9``.

The case is shipped to each worker once, not once per case: a process pool receives it in
its initializer, a Dask cluster by one broadcast. A case with a ``setup()`` method has it
called once per worker process (a module-level cache keyed by the case's token), which is
where heavy state (a compiled model, a closed loop) is built.

A case with a ``batch`` size and a ``run_batch(list of params) -> list of (metrics or
exception)`` method (:class:`ModelCase` with ``batch=B``) is sent to the workers in units of
up to ``batch`` cases, each unit one task and one append to the store; every executor runs
the same units, and the table is the same as without batches.

A :class:`ModelCase` with ``channels={name: dt}`` also keeps those channels of each run,
resampled every ``dt`` seconds, in one ``.npz`` file per case in the folder
``<store>.channels`` beside the store; a case's file is written (atomically) before its
row, so every stored row has its channels, and :meth:`StudyResult.channels` reads them.

The package, one concept per module: :mod:`~pog.study.space` (parameter spaces, case ids),
:mod:`~pog.study.case` (:class:`ModelCase`, the metric reductions, kept channels),
:mod:`~pog.study.workers` (the executors and what runs on a worker),
:mod:`~pog.study.store` (the CSV result store and the channel files),
:mod:`~pog.study.result` (:class:`StudyResult`) and :mod:`~pog.study.runner` (:class:`Study`).
"""

from .case import REDUCTIONS, ModelCase
from .result import StudyResult
from .runner import Study
from .space import Space, case_id, case_seed, grid, points, samples
from .store import FIXED_COLUMNS, StudyWarning, read_store, study_differences
from .workers import EXECUTORS

__all__ = ["Study", "StudyResult", "Space", "ModelCase", "grid", "points", "samples",
           "case_id", "case_seed", "read_store", "EXECUTORS", "FIXED_COLUMNS", "REDUCTIONS",
           "StudyWarning", "study_differences"]
