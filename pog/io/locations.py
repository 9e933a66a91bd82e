"""Source locations in a model file's TOML text, and errors that carry them.

``tomllib`` gives no positions for a valid document, so :class:`Locator` finds the line and
column of a table header, a key or a string value by scanning the text itself. An error the
graph layer raises while a file is read, or later (:func:`pog.derive` on a graph read from a
file), is turned into a :class:`~pog.errors.ModelFileError` at that position that keeps its
own class too (:func:`located_class`, :func:`locate_error`).
"""

from __future__ import annotations

import pathlib
import re

from ..errors import ModelError, ModelFileError

__all__ = ["Locator", "located_class", "locate_error"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*(.+?)\s*(\]\]?)\s*(?:#.*)?$")
_BARE_KEY = r"[A-Za-z0-9_-]+"
_KEY_PATH = re.compile(rf"^\s*(?:{_BARE_KEY}|\"[^\"]*\"|'[^']*')"
                       rf"(?:\s*\.\s*(?:{_BARE_KEY}|\"[^\"]*\"|'[^']*'))*\s*$")


def _split_key(text: str) -> tuple[str, ...]:
    parts, cur, quote = [], "", None
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
            else:
                cur += ch
        elif ch in "\"'":
            quote = ch
        elif ch == ".":
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    parts.append(cur.strip())
    return tuple(parts)


class Locator:
    """Finds the line (and column) of a table header, a key or a value by scanning the text.

    Only lines outside multi-line arrays and strings are read as headers or keys.
    :meth:`locate` and :meth:`find_literal` give 1-based positions; :meth:`region` and
    :meth:`key_in` 0-based line indices.
    """

    def __init__(self, text: str):
        self.lines = text.splitlines()
        self.toplevel: list[bool] = []  # line starts outside any bracket / multi-line string
        self.headers: list[tuple[int, tuple[str, ...], bool]] = []  # (index, path, is_array)
        depth, in_ml = 0, None
        for i, line in enumerate(self.lines):
            top = depth == 0 and in_ml is None
            self.toplevel.append(top)
            if top:
                m = _HEADER.match(line)
                if m and _KEY_PATH.match(m.group(2)) and len(m.group(1)) == len(m.group(3)):
                    self.headers.append((i, _split_key(m.group(2)), m.group(1) == "[["))
                    continue
            depth, in_ml = self._scan(line, depth, in_ml)

    @staticmethod
    def _scan(line: str, depth: int, in_ml: str | None) -> tuple[int, str | None]:
        i, n = 0, len(line)
        while i < n:
            if in_ml:
                j = line.find(in_ml, i)
                if j < 0:
                    return depth, in_ml
                i, in_ml = j + 3, None
                continue
            ch = line[i]
            if ch == "#":
                break
            if line.startswith('"""', i) or line.startswith("'''", i):
                in_ml = line[i:i + 3]
                i += 3
                continue
            if ch in "\"'":
                j = i + 1
                while j < n and line[j] != ch:
                    j += 2 if (ch == '"' and line[j] == "\\") else 1
                i = j + 1
                continue
            if ch in "[{":
                depth += 1
            elif ch in "]}":
                depth = max(0, depth - 1)
            i += 1
        return depth, in_ml

    def region(self, path: tuple[str, ...], index: int | None) -> tuple[int, int] | None:
        """(first line after the header, end) of table ``path`` (its index-th if an array)."""
        found = [k for k, (_, p, _) in enumerate(self.headers) if p == path]
        if not path:
            end = self.headers[0][0] if self.headers else len(self.lines)
            return (0, end)
        if not found:
            return None
        k = found[index if index is not None and index < len(found) else 0]
        start = self.headers[k][0]
        end = self.headers[k + 1][0] if k + 1 < len(self.headers) else len(self.lines)
        return (start, end)

    def key_in(self, lo: int, hi: int, key: str) -> tuple[int, int] | None:
        """(line index, indent) of the first ``key = ...`` (or ``key.sub = ...``) written at
        the top level of lines ``lo`` to ``hi``."""
        pat = re.compile(rf"^(\s*)(?:{re.escape(key)}|\"{re.escape(key)}\"|'{re.escape(key)}')"
                         r"\s*[=.]")
        for i in range(lo, hi):
            if self.toplevel[i]:
                m = pat.match(self.lines[i])
                if m:
                    return i, len(m.group(1))
        return None

    def locate(self, path: tuple[str, ...], key: str | None = None,
               index: int | None = None) -> tuple[int | None, int | None]:
        """1-based (line, column) of ``key`` in table ``path``, or of the table itself."""
        region = self.region(path, index)
        if region is not None:
            lo, hi = region
            if key is None:
                if not path:
                    return None, None
                return lo + 1, len(self.lines[lo]) - len(self.lines[lo].lstrip()) + 1
            start = lo + 1 if path else lo
            hit = self.key_in(start, hi, key)
            if hit:
                return hit[0] + 1, hit[1] + 1
            # a sub-table written as its own header: [path.key] or [path.key.more]
            n = len(path) + 1
            sub = [i for i, p, _ in self.headers if p[:n] == (*path, key)]
            if sub:
                return sub[0] + 1, 1
            if path:
                return lo + 1, 1
            return None, None
        if not path:
            return None, None
        # the table may be written inline (``La = {type = ...}``) or with dotted keys
        line, col = self.locate(path[:-1], path[-1])
        if line is None or key is None:
            return line, col
        m = re.search(rf"(?<![A-Za-z0-9_\"']){re.escape(key)}\s*=", self.lines[line - 1])
        return (line, m.start() + 1) if m else (line, col)

    def find_literal(self, text: str, line: int | None) -> tuple[int, int] | None:
        """1-based (line, column of the first character inside the quotes) of the string
        literal ``text``, searched from ``line`` over the next lines of the same statement."""
        if line is None:
            return None
        for quote in ('"', "'"):
            lit = quote + text + quote
            for i in range(line - 1, min(len(self.lines), line + 40)):
                if i > line - 1 and self.toplevel[i] and _HEADER.match(self.lines[i]):
                    break
                j = self.lines[i].find(lit)
                if j >= 0:
                    return i + 1, j + 2
        return None


# ----------------------------------------------------------------------------------------
# Errors at a position
# ----------------------------------------------------------------------------------------

_LOCATED: dict[type, type] = {}


def located_class(cls: type) -> type:
    """A class that is both a ModelFileError and ``cls`` (e.g. a DanglingSectionError)."""
    if issubclass(cls, ModelFileError) or not issubclass(cls, ModelError) or cls is ModelError:
        return ModelFileError
    if cls not in _LOCATED:
        _LOCATED[cls] = type(f"ModelFile{cls.__name__}", (ModelFileError, cls),
                             {"__module__": __name__,
                              "__doc__": f"A {cls.__name__} found while reading a model file."})
    return _LOCATED[cls]


def locate_error(exc: ModelError, path: str | pathlib.Path) -> ModelError:
    """``exc`` (raised later, e.g. by :func:`pog.derive` on a graph read from ``path``) with
    the model file's position of the node it names, when that node is written in the file.

    The result is a :class:`ModelFileError` that is also of ``exc``'s class; ``exc`` itself is
    returned when it is already located or names no node of the file.
    """
    if isinstance(exc, ModelFileError) or not exc.where:
        return exc
    try:
        text = pathlib.Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return exc
    loc = Locator(text)
    for name in (w.strip() for w in str(exc.where).split(",")):
        if not name:
            continue
        line = None
        if loc.region(("nodes", name), None) is not None:
            line = loc.locate(("nodes", name))[0]
        else:
            region = loc.region(("nodes",), None)
            hit = loc.key_in(region[0] + 1, region[1], name) if region else None
            line = hit[0] + 1 if hit else None
        if line is not None:
            return located_class(type(exc))(exc.message, file=str(path), line=line,
                                             hint=exc.hint)
    return located_class(type(exc))(exc.message, file=str(path), hint=exc.hint)
