"""The result store of a study: an append-only CSV table, its column list, kept channels.

``<store>`` (CSV) has the columns :data:`FIXED_COLUMNS`, then the parameters, then the
metrics; one line per finished case, appended whole, flushed and synced, so that a study
killed at any moment leaves a table that a re-run resumes (a line cut by the kill is
dropped and its case runs again). ``<store>.json`` says which columns are parameters.
``<store>.channels/<case_id>.npz`` holds a case's kept channels (``names``, ``t<j>``,
``y<j>``), written atomically before the case's row. :func:`read_store` reads a store back.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pathlib
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..errors import StudyError
from ..io.files import atomic_path, atomic_write

if TYPE_CHECKING:
    from .result import StudyResult

__all__ = ["FIXED_COLUMNS", "read_store"]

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

    def __init__(self, path: pathlib.Path, params: Sequence[str], metrics: Sequence[str] | None):
        self.path = path
        self.params = list(params)
        self.metrics = list(metrics) if metrics is not None else None
        self.header: list[str] | None = None
        self.done: dict[str, dict[str, Any]] = {}
        self._held: list[tuple[dict, dict]] = []
        if path.exists() and path.stat().st_size > 0:
            self._load()

    def _load(self) -> None:
        header, rows = _read_csv(self.path, repair=True)
        stored = _stored_parameters(self.path, header)
        if header[:len(FIXED_COLUMNS)] != list(FIXED_COLUMNS) or stored != self.params:
            raise StudyError(f"result store {self.path.name} belongs to another study "
                             f"(its columns: {', '.join(header)})", where=str(self.path),
                             hint="use a new store, or the same parameters as before")
        self.header = header
        self.metrics = header[len(FIXED_COLUMNS) + len(self.params):]
        for r in rows:
            self.done[r["case_id"]] = r

    def _write_header(self) -> None:
        self.header = list(FIXED_COLUMNS) + self.params + list(self.metrics or [])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # which columns are parameters: the CSV alone cannot say where they end
        atomic_write(_meta_path(self.path), json.dumps(
            {"parameters": self.params, "metrics": list(self.metrics or [])}) + "\n")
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


def _stored_parameters(path: pathlib.Path, header: list[str]) -> list[str] | None:
    try:
        names = json.loads(_meta_path(path).read_text(encoding="utf-8"))["parameters"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    n = len(FIXED_COLUMNS)
    return list(names) if header[n:n + len(names)] == list(names) else None


def _quote(text: str) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow([text])
    return buf.getvalue()


def _read_csv(path: pathlib.Path, *, repair: bool = False) -> tuple[list[str], list[dict]]:
    raw = path.read_text(encoding="utf-8")
    if raw and not raw.endswith("\n"):
        # a line cut by a kill in the middle of its write: drop it (its case runs again)
        raw = raw[:raw.rfind("\n") + 1]
        if repair:
            with open(path, "r+", encoding="utf-8") as f:
                f.truncate(len(raw.encode("utf-8")))
    reader = csv.reader(io.StringIO(raw))
    try:
        header = next(reader)
    except StopIteration:
        raise StudyError(f"result store {path.name} has no header", where=str(path),
                         hint="delete the file and run the study again") from None
    rows = []
    for line in reader:
        if len(line) != len(header):
            continue
        r = dict(zip(header, line))
        out: dict[str, Any] = {}
        for k, v in r.items():
            if k in ("case_id", "status", "error"):
                out[k] = v
            elif k == "index":
                out[k] = int(v)
            else:
                out[k] = _parse(v)
        rows.append(out)
    return header, rows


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

