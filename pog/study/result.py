"""The table of a study: one row per case, columns by name, and the channels it kept."""

from __future__ import annotations

import csv
import math
import os
import pathlib
from typing import TYPE_CHECKING, Any, Iterator, Mapping, Sequence

import numpy as np

from ..errors import StudyError
from ..io.files import atomic_path
from .store import FIXED_COLUMNS, _cell, _channels_dir, _read_channels

if TYPE_CHECKING:
    import pandas

__all__ = ["StudyResult"]

#: rows shown by the HTML view
_HTML_ROWS = 20


class StudyResult:
    """The table of a study: one row per case (a dict by column), in the space's order.

    ``computed`` is how many cases this run computed (the others came from the store)."""

    def __init__(self, columns: Sequence[str], rows: list[dict], *,
                 parameters: Sequence[str] | None, computed: int,
                 path: pathlib.Path | None, n_fixed: int = len(FIXED_COLUMNS)):
        self.columns = list(columns)
        self.rows = rows
        self.parameters = list(parameters) if parameters is not None else None
        self.metrics = (self.columns[n_fixed + len(self.parameters):]
                        if self.parameters is not None else None)
        self.computed = computed
        self.path = path

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self) -> Iterator[dict]:
        return iter(self.rows)

    def __getitem__(self, column: str) -> np.ndarray:
        """A column as an array (numbers as floats, texts as objects)."""
        if column not in self.columns:
            raise StudyError(f"no column {column!r}", where=column,
                             hint="columns: " + ", ".join(self.columns))
        vals = [r.get(column) for r in self.rows]
        try:
            return np.asarray(vals, dtype=float)
        except (TypeError, ValueError):
            return np.asarray(vals, dtype=object)

    @property
    def ok(self) -> list[dict]:
        return [r for r in self.rows if r["status"] == "ok"]

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != "ok"]

    def table(self, *, timing: bool = False) -> list[tuple]:
        """The rows as tuples in column order; without ``timing`` the ``wall_s`` column is
        left out, so that the same study gives the same table on every executor."""
        cols = [c for c in self.columns if timing or c != "wall_s"]
        return [tuple(_cell(r.get(c)) if isinstance(r.get(c), float) else r.get(c)
                      for c in cols) for r in self.rows]

    def best(self, metric: str, *, minimize: bool = True) -> dict | None:
        """The successful row with the smallest (or largest) finite ``metric``."""
        ok = [r for r in self.ok if isinstance(r.get(metric), float)
              and math.isfinite(r[metric])]
        if not ok:
            return None
        return (min if minimize else max)(ok, key=lambda r: r[metric])

    def channels(self, case: str | int | Mapping[str, Any]) -> dict[str, tuple[np.ndarray,
                                                                             np.ndarray]]:
        """The channels kept for one case (``ModelCase(..., channels=...)``), ``name →
        (t, values)``; ``case`` is a case id, a row of the table or a row number."""
        if isinstance(case, Mapping):
            cid = case.get("case_id")
        elif isinstance(case, (int, np.integer)) and not isinstance(case, bool):
            if not -len(self.rows) <= case < len(self.rows):
                raise StudyError(f"no row {case} in a table of {len(self.rows)} rows",
                                 where=str(case))
            cid = self.rows[case]["case_id"]
        else:
            cid = case
        row = next((r for r in self.rows if r["case_id"] == cid), None)
        if row is None:
            raise StudyError(f"no case {cid!r} in this table", where=str(cid),
                             hint="pass a case id, a row of the table or a row number")
        if self.path is None:
            raise StudyError("this table has no result store, hence no channels",
                             where=str(cid))
        f = _channels_dir(self.path) / f"{cid}.npz"
        if not f.exists():
            why = (f"it failed ({row['error']})" if row["status"] != "ok" else
                   "its study kept no channels (ModelCase(..., channels={name: dt}))")
            raise StudyError(f"case {cid} has no stored channels: {why}", where=str(f))
        return _read_channels(f)

    def to_csv(self, path: str | os.PathLike) -> pathlib.Path:
        """The table, in order, as a new CSV file."""
        path = pathlib.Path(path)
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for r in self.rows:
                w.writerow([_cell(r.get(c)) for c in self.columns])
        return path

    def to_pandas(self) -> pandas.DataFrame:
        """The table as a ``pandas.DataFrame``: one row per case in the space's order, the
        columns in order (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise StudyError("to_pandas needs pandas", hint="pip install pandas, or use "
                                                            "to_csv / table()") from None
        return pd.DataFrame([[r.get(c) for c in self.columns] for r in self.rows],
                            columns=self.columns)

    def _repr_html_(self) -> str:
        """Jupyter's view: the counts and the first rows of the table."""
        from ..simulation.display import html_table

        shown = self.rows[:_HTML_ROWS]
        rows: list[list[Any]] = [[r.get(c) for c in self.columns] for r in shown]
        if len(self.rows) > len(shown):
            rows.append([f"… and {len(self.rows) - len(shown)} more"] +
                        [""] * (len(self.columns) - 1))
        caption = (f"pog.StudyResult: {len(self.rows)} cases, {len(self.failed)} failed, "
                   f"{self.computed} computed now" + (f", store {self.path}" if self.path
                                                      else ""))
        return html_table(rows, self.columns, caption=caption)

    def __repr__(self) -> str:
        return (f"<StudyResult {len(self.rows)} cases, {len(self.failed)} failed, "
                f"{self.computed} computed now>")
