"""The result store of a study: an append-only CSV table, its column list, kept channels.

``<store>`` (CSV) has the columns :data:`FIXED_COLUMNS`, then the parameters, then the
metrics; one line per finished case, appended whole, flushed and synced, so that a study
killed at any moment leaves a table that a re-run resumes (a line cut by the kill is
dropped and its case runs again). ``<store>.json`` says which columns are parameters.
``<store>.channels/<case_id>.npz`` holds a case's kept channels (``names``, ``t<j>``,
``y<j>``), written atomically before the case's row. :func:`read_store` reads a store back.

``<store>.json`` also records the *study*: everything besides the swept values that defines
a case (the pog version, the case's own ``definition`` — a model, its fixed overrides, its
cycle's content hash, its solver and tolerances), and the provenance of the run that began
the store (:func:`pog.io.provenance`). A store is resumed only by the same study: another
one is refused, naming what differs (:class:`~pog.errors.StudyError` with ``differences``).

A damaged store: a row that cannot be read (cut, garbled, an unknown status) is skipped
with a warning and its case runs again; a store whose ``.json`` is missing or unreadable
cannot say which study it holds and is refused (one error, never a traceback).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pathlib
import warnings
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..errors import StudyError
from ..io.files import atomic_path, atomic_write

if TYPE_CHECKING:
    from .result import StudyResult

__all__ = ["FIXED_COLUMNS", "read_store", "study_differences", "StudyWarning"]

#: the columns of every result store, before the parameters and the metrics
FIXED_COLUMNS = ("case_id", "index", "status", "error", "wall_s")


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("" if math.isnan(v) else repr(v))
    return str(v)


def _parse(text: str) -> float | str:
    if text == "":
        return float("nan")
    try:
        return float(text)
    except ValueError:
        return text


class _Store:
    """An append-only CSV file: a header line, then one line per finished case, each
    written whole, flushed and synced before the next case is taken."""

    def __init__(self, path: pathlib.Path, params: Sequence[str], metrics: Sequence[str] | None,
                 study: Mapping[str, Any] | None = None,
                 provenance: Mapping[str, Any] | None = None):
        self.path = path
        self.params = list(params)
        self.metrics = list(metrics) if metrics is not None else None
        # JSON round trip: the definition compares as it is stored
        self.study = json.loads(json.dumps(study, default=repr)) if study is not None else None
        self.provenance = dict(provenance or {})
        self.header: list[str] | None = None
        self.done: dict[str, dict[str, Any]] = {}
        self._held: list[tuple[dict, dict]] = []
        if path.exists() and path.stat().st_size > 0:
            self._load()

    def _load(self) -> None:
        header, rows = _read_csv(self.path, repair=True)
        meta = _read_meta(self.path)
        stored = _stored_parameters(self.path, header, meta)
        if header[:len(FIXED_COLUMNS)] != list(FIXED_COLUMNS) or stored != self.params:
            raise StudyError(f"result store {self.path.name} belongs to another study "
                             f"(its columns: {', '.join(header)})", where=str(self.path),
                             hint="use a new store, or the same parameters as before")
        differences = study_differences(meta.get("study"), self.study)
        if differences:
            err = StudyError(f"result store {self.path.name} holds another study: " +
                             "; ".join(f"{k}: stored {_short(a)}, now {_short(b)}"
                                       for k, (a, b) in differences.items()),
                             where=str(self.path),
                             hint="start the new study in a new store, or resume this one "
                                  "with the settings it was begun with")
            err.differences = differences  # type: ignore[attr-defined]
            raise err
        self.header = header
        self.metrics = header[len(FIXED_COLUMNS) + len(self.params):]
        for r in rows:
            self.done[r["case_id"]] = r

    def _write_header(self) -> None:
        self.header = list(FIXED_COLUMNS) + self.params + list(self.metrics or [])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # which columns are parameters (the CSV alone cannot say where they end), which
        # study the rows belong to, and what began the store
        atomic_write(_meta_path(self.path), json.dumps(
            {"parameters": self.params, "metrics": list(self.metrics or []),
             "study": self.study, "provenance": self.provenance}, indent=1,
            default=repr) + "\n")
        self._append(",".join(_quote(h) for h in self.header) + "\n", mode="w")

    def _append(self, text: str, mode: str = "a") -> None:
        with open(self.path, mode, encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    def add(self, cid: str, index: int, params: dict, outcome: dict) -> dict[str, Any]:
        return self.add_many([(cid, index, params, outcome)])[0]

    def add_many(self, items: Sequence[tuple[str, int, dict, dict]]) -> list[dict[str, Any]]:
        """Store finished cases ``(case id, index, params, outcome)``: one append (flushed
        and synced) for all of them."""
        lines: list[str] = []
        rows = [self._add(cid, i, p, o, lines) for cid, i, p, o in items]
        if lines:
            self._append("".join(lines))
        return rows

    def _add(self, cid: str, index: int, params: dict, outcome: dict,
             lines: list[str]) -> dict[str, Any]:
        if outcome["status"] == "ok":
            if self.metrics is None:
                self.metrics = list(outcome["metrics"])
            extra = [k for k in outcome["metrics"] if k not in self.metrics]
            if extra:
                outcome = {"status": "error", "wall_s": outcome["wall_s"], "metrics": {},
                           "error": f"StudyError: the case returned metric(s) {extra} not "
                                    f"in the store's columns {self.metrics}"}
        if self.header is None:
            if self.metrics is None:
                # no metric names yet (only failures so far): hold the row until a success
                # fixes the columns; a held failure lost to a kill is just run again
                self._held.append((dict(cid=cid, index=index, params=params), outcome))
                return self._row(cid, index, params, outcome)
            self._write_header()
            held, self._held = self._held, []
            for h, o in held:
                self._write_row(h["cid"], h["index"], h["params"], o, lines)
        return self._write_row(cid, index, params, outcome, lines)

    def _row(self, cid, index, params, outcome) -> dict[str, Any]:
        row = {"case_id": cid, "index": index, "status": outcome["status"],
               "error": outcome["error"], "wall_s": outcome["wall_s"]}
        row.update(params)
        for k in self.metrics or []:
            row[k] = outcome["metrics"].get(k, float("nan"))
        return row

    def _write_row(self, cid, index, params, outcome, lines: list[str]) -> dict[str, Any]:
        assert self.header is not None, "the header is written before any row"
        row = self._row(cid, index, params, outcome)
        lines.append(",".join(_quote(_cell(row[h])) for h in self.header) + "\n")
        self.done[cid] = row
        return row

    def close(self) -> None:
        if self._held:
            self.metrics = []
            self._write_header()
            lines: list[str] = []
            for h, o in self._held:
                self._write_row(h["cid"], h["index"], h["params"], o, lines)
            self._held = []
            self._append("".join(lines))


def _channels_dir(path: pathlib.Path) -> pathlib.Path:
    """The folder of a store's kept channels: one ``<case_id>.npz`` per case."""
    return path.with_name(path.name + ".channels")


def _write_channels(folder: pathlib.Path, cid: str, channels: Mapping[str, tuple]) -> None:
    """One case's channels, written whole or not at all (a temporary file, synced, then
    renamed over the final name)."""
    folder.mkdir(parents=True, exist_ok=True)
    names = list(channels)
    arrays: dict[str, Any] = {"names": np.array(names, dtype=str)}  # np.savez's keywords
    for j, k in enumerate(names):
        arrays[f"t{j}"], arrays[f"y{j}"] = channels[k]
    with atomic_path(folder / f"{cid}.npz", suffix=".npz", fsync=True) as tmp:
        np.savez(tmp, **arrays)


def _read_channels(path: pathlib.Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        names = [str(k) for k in z["names"]]
        return {k: (z[f"t{j}"], z[f"y{j}"]) for j, k in enumerate(names)}


def _has_channels(folder: pathlib.Path, cid: str, names: Sequence[str]) -> bool:
    f = folder / f"{cid}.npz"
    if not f.exists():
        return False
    try:
        with np.load(f, allow_pickle=False) as z:
            return set(names) <= {str(k) for k in z["names"]}
    except Exception:  # noqa: BLE001 - an unreadable file: the case runs again
        return False


def _meta_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(path.name + ".json")


def _read_meta(path: pathlib.Path) -> dict[str, Any]:
    """The store's ``.json``; a :class:`StudyError` when it is missing or damaged (the
    store then cannot say which study its rows belong to)."""
    meta = _meta_path(path)
    try:
        data = json.loads(meta.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("parameters"), list):
            raise ValueError("no list of parameters")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        why = "is missing" if isinstance(exc, FileNotFoundError) else \
            f"is damaged ({getattr(exc, 'strerror', None) or exc})"
        raise StudyError(f"result store {path.name}: its description {meta.name} {why}, so "
                         "it cannot tell which study its rows belong to", where=str(meta),
                         hint=f"start the study in a new store (or restore {meta.name})"
                         ) from None
    return data


def _stored_parameters(path: pathlib.Path, header: list[str],
                       meta: Mapping[str, Any] | None = None) -> list[str] | None:
    try:
        names = (meta if meta is not None else _read_meta(path))["parameters"]
    except StudyError:
        return None
    n = len(FIXED_COLUMNS)
    return list(names) if header[n:n + len(names)] == list(names) else None


def study_differences(stored: Any, now: Any) -> dict[str, tuple[Any, Any]]:
    """What differs between two study definitions (dicts of JSON values): key → (stored,
    now), a missing key as ``None``; an empty dict when they are the same study."""
    if stored == now:
        return {}
    # a store begun before studies were recorded: every key of the definition differs
    stored = {} if stored is None and isinstance(now, Mapping) else stored
    if not isinstance(stored, Mapping) or not isinstance(now, Mapping):
        return {"study": (stored, now)}
    return {k: (stored.get(k), now.get(k)) for k in sorted(set(stored) | set(now), key=str)
            if stored.get(k) != now.get(k)}


def _short(value: Any, n: int = 60) -> str:
    text = json.dumps(value, sort_keys=True, default=repr) if not isinstance(value, str) \
        else repr(value)
    return text if len(text) <= n else text[:n - 1] + "…"


def _quote(text: str) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow([text])
    return buf.getvalue()


def _read_csv(path: pathlib.Path, *, repair: bool = False) -> tuple[list[str], list[dict]]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StudyError(f"result store {path.name} cannot be read: {exc.strerror or exc}",
                         where=str(path)) from None
    if data and not data.endswith(b"\n"):
        # a line cut by a kill in the middle of its write: drop it (its case runs again)
        data = data[:data.rfind(b"\n") + 1]
        if repair:
            with open(path, "r+b") as f:
                f.truncate(len(data))
    lines = data.decode("utf-8", errors="replace").splitlines(keepends=True)
    try:
        header = next(csv.reader(lines[:1]))
    except (StopIteration, csv.Error):
        raise StudyError(f"result store {path.name} has no header", where=str(path),
                         hint="delete the file and run the study again") from None
    rows, damaged = [], []
    for number, text in enumerate(lines[1:], start=2):
        row = _parse_row(header, text)
        if row is None:
            damaged.append(number)
        else:
            rows.append(row)
    if damaged:
        shown = ", ".join(map(str, damaged[:5])) + (", …" if len(damaged) > 5 else "")
        warnings.warn(f"result store {path.name}: {len(damaged)} damaged line(s) skipped "
                      f"(line {shown}); their cases run again", StudyWarning, stacklevel=3)
    return header, rows


class StudyWarning(UserWarning):
    """A result store's rows were damaged and are skipped: their cases run again."""


_STATUSES = ("ok", "error")


def _parse_row(header: list[str], text: str) -> dict[str, Any] | None:
    """One stored row, or ``None`` when it is damaged (not one CSV line of the header's
    length, an index that is no integer, an unknown status, an empty case id)."""
    try:
        line = next(csv.reader([text]))
        if len(line) != len(header) or "\ufffd" in text:
            return None
        out: dict[str, Any] = {}
        for k, v in zip(header, line):
            if k in ("case_id", "status", "error"):
                out[k] = v
            elif k == "index":
                out[k] = int(v)
            else:
                out[k] = _parse(v)
    except (StopIteration, csv.Error, ValueError):
        return None
    if not out.get("case_id") or out.get("status") not in _STATUSES:
        return None
    return out


def read_store(path: str | os.PathLike) -> StudyResult:
    """The table of a result store (``path``, with its column list ``path.json``), rows
    ordered by case index then case id (one row per case: the last one written wins)."""
    from .result import StudyResult  # result.py reads the files of this module

    path = pathlib.Path(path)
    if not path.exists():
        raise StudyError(f"no result store {path}", where=str(path))
    header, rows = _read_csv(path)
    last = {r["case_id"]: r for r in rows}
    ordered = sorted(last.values(), key=lambda r: (r["index"], r["case_id"]))
    return StudyResult(header, ordered, parameters=_stored_parameters(path, header),
                       computed=0, path=path)

