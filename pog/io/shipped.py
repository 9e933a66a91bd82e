"""The example model files shipped with pog: their names, descriptions and paths.

The examples are TOML model files (``docs/model-files.md``) kept as package data in
``pog/examples/``; ``pog examples`` lists them and every ``MODEL`` argument of the ``pog``
command may name one.
"""

from __future__ import annotations

import pathlib

from ..errors import ModelFileError
from ..names import suggest

__all__ = ["EXAMPLES_DIR", "examples", "example_path"]

#: Folder of the example model files shipped with pog.
EXAMPLES_DIR = pathlib.Path(__file__).resolve().parent.parent / "examples"
#: names listed at most in the hint for an unknown example
_SHOWN = 15


def examples() -> dict[str, str]:
    """The example models shipped with pog: ``{name: one-line description}``."""
    from .modelfile import toml_parser  # the model-file reader only when listing

    out = {}
    for f in sorted(EXAMPLES_DIR.glob("*.toml")):
        try:
            data = toml_parser().loads(f.read_text(encoding="utf-8"))
            desc = str(data.get("model", {}).get("description", ""))
        except Exception as exc:  # a broken example must not break the listing
            desc = f"(unreadable: {exc})"
        out[f.stem] = desc.strip().splitlines()[0] if desc.strip() else ""
    return out


def example_path(name: str) -> pathlib.Path:
    """The path of the shipped example ``name`` (with or without ``.toml``)."""
    stem = name[:-5] if name.endswith(".toml") else name
    p = EXAMPLES_DIR / f"{stem}.toml"
    if "/" in stem or "\\" in stem or not p.is_file():
        raise ModelFileError(f"no shipped example named {name!r}", file=name,
                             hint=suggest(stem, examples(), what="examples", shown=_SHOWN))
    return p
