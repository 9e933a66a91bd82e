"""What produced an output: the one provenance record of every summary, comparison, study
store and report that pog and hewl write.

:func:`provenance` returns a JSON-ready dict: the pog version, the git commit of the
checkout pog runs from (``None`` when pog is installed from a wheel, or git is missing or
slow), the versions of Python, numpy, scipy and sympy, the platform, the command line, the
time (UTC) and whatever the caller adds as keyword fields (its overrides, cycle name and
content hash, model variant, solver and tolerances). :func:`content_hash` is the SHA-256
of a file's bytes, or of a value's canonical JSON: the hash that says two inputs are the
same.

Standard library only (numpy, scipy and sympy are read from the modules already loaded,
else from the installed distributions), so that every layer may use it.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import pathlib
import platform
import subprocess
import sys
from typing import Any

__all__ = ["provenance", "content_hash", "git_commit", "library_versions"]

#: the libraries whose versions a provenance record lists
LIBRARIES = ("numpy", "scipy", "sympy")


def content_hash(data: Any) -> str:
    """``sha256:<hex>`` of ``data``: the bytes of a file (a :class:`pathlib.Path`), of
    ``bytes``, or of the canonical JSON of any other value (keys sorted, floats by
    ``repr``), so that equal contents give equal hashes whatever their order."""
    if isinstance(data, pathlib.Path):
        raw = data.read_bytes()
    elif isinstance(data, (bytes, bytearray)):
        raw = bytes(data)
    else:
        raw = json.dumps(data, sort_keys=True, separators=(",", ":"), default=repr).encode()
    return "sha256:" + hashlib.sha256(raw).hexdigest()


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit (``git rev-parse HEAD``, with ``+dirty`` when tracked files differ from
    it) of the checkout pog is imported from, or ``None``: not a checkout, no ``git`` on
    the machine, or git not answering within 5 s. Never raises."""
    # the checkout's root holds the package folder pog/ (this file: pog/io/origin.py); a
    # repository further up (an installed pog in a venv inside some project) is not ours
    top = pathlib.Path(__file__).resolve().parent.parent.parent
    if not (top / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(top), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        commit = head.stdout.strip()
        dirty = subprocess.run(["git", "-C", str(top), "diff", "--quiet", "HEAD", "--"],
                               capture_output=True, timeout=5).returncode == 1
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return commit + ("+dirty" if dirty else "")


def library_versions() -> dict[str, str | None]:
    """``{"python": …, "numpy": …, "scipy": …, "sympy": …}`` (``None``: not installed)."""
    from importlib import metadata

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        mod = sys.modules.get(name)
        version = getattr(mod, "__version__", None)
        if version is None:
            try:
                version = metadata.version(name)
            except metadata.PackageNotFoundError:
                version = None
        out[name] = str(version) if version is not None else None
    return out


def _program() -> str:
    """The program's name: ``hewl`` for ``python -m hewl`` (whose ``argv[0]`` is the
    package's ``__main__.py``), else the base name of ``argv[0]``."""
    first = pathlib.Path(sys.argv[0]) if sys.argv and sys.argv[0] else pathlib.Path("python")
    return first.parent.name if first.name == "__main__.py" else first.name


def provenance(**fields: Any) -> dict[str, Any]:
    """The record of what produced an output (module docstring): ``pog`` (version),
    ``git_commit``, ``versions`` (:func:`library_versions`), ``platform``, ``command``
    (``sys.argv``), ``created_utc`` (ISO 8601), then ``fields`` as given (e.g.
    ``overrides=…, cycle={"name": …, "sha256": …}, model=…, solver={"method": …,
    "rtol": …, "atol": …}``)."""
    from .. import __version__

    record: dict[str, Any] = {
        "pog": __version__,
        "git_commit": git_commit(),
        "versions": library_versions(),
        "platform": platform.platform(),
        "command": [_program(), *sys.argv[1:]],
        "created_utc": datetime.datetime.now(datetime.timezone.utc)
        .isoformat(timespec="seconds"),
    }
    record.update(fields)
    return record
