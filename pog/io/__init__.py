"""Files in and out: model files, source locations in them, the shipped examples, and the
one atomic file writer that every output of pog and hewl goes through.

:mod:`pog.io.files` (the atomic writer) imports nothing of pog but the standard library, so
every layer may use it; :mod:`pog.io.modelfile` builds graphs (:mod:`pog.graph`), which in
turn never import :mod:`pog.io`.
"""

from typing import TYPE_CHECKING

from .files import atomic_write, atomic_path
from .locations import locate_error
from .lock import writer_lock
from .origin import content_hash, provenance
from .shipped import EXAMPLES_DIR, example_path, examples

__all__ = ["atomic_write", "atomic_path", "load_model", "loads_model", "locate_error",
           "NODE_TYPES", "EXAMPLES_DIR", "examples", "example_path", "writer_lock",
           "provenance", "content_hash"]

if TYPE_CHECKING:
    from .modelfile import NODE_TYPES, load_model, loads_model


def __getattr__(name: str):
    # the model-file reader (and the graph it builds) on first use: a run of a cached model
    # writes files but reads none
    if name in ("NODE_TYPES", "load_model", "loads_model"):
        from . import modelfile

        return getattr(modelfile, name)
    raise AttributeError(f"module 'pog.io' has no attribute {name!r}")
