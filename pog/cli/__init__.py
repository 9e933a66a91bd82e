"""The ``pog`` command: derive, list, draw, reduce, simulate, linearise and export models
written as model files (the last four in :mod:`pog.cli.workflow`).

::

    pog derive MODEL [--format text|latex|json] [--out FILE] [--set NAME=VALUE ...]
                     [--standalone] [--force]
    pog examples
    pog draw MODEL --out FILE.png|FILE.svg [--layout layered|spring] [--show-values]
             [--depth 1 | --subsystem NAME]
             [--set NAME=VALUE ...] [--force]
    pog draw MODEL --format tikz [--standalone] [--out FILE.tex] [--depth 1 | --subsystem NAME]
    pog reduce | simulate | linearize | export MODEL ...   (pog.cli.workflow)

``MODEL`` is the path of a TOML model file (``docs/model-files.md``) or the name of an
example shipped with pog (``pog examples`` lists them). ``--set`` gives a parameter a value
(with a unit if wanted: ``--set L_a="2 mH"``, of the dimension the model file declares for
it: ``docs/model-files.md``) before the model is derived. Every mistake in a
model, a file or an argument is reported on one line as ``pog: error: ...`` with exit code 2;
an existing output file is never overwritten without ``--force``. A reader that stops reading
(``pog derive pmsm | head -1``) ends ``pog`` quietly with exit code 141
(:data:`EXIT_BROKEN_PIPE`), as it ends any Unix tool.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import sys
import traceback
from typing import Sequence, TextIO

from ..errors import ModelError, ModelFileError, ParameterError
from ..io.files import atomic_path, atomic_write
from ..names import suggest
from ..progress import console_logging

__all__ = ["main", "build_parser", "silence_stdout", "EXIT_BROKEN_PIPE"]

_FORMATS = ("text", "latex", "json")
#: the exit code of a tool whose reader closed the pipe (128 + SIGPIPE)
EXIT_BROKEN_PIPE = 141


class _UsageError(Exception):
    """A bad command line that argparse itself did not catch."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2, like every other mistake
        self.print_usage(sys.stderr)
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pog`` (subcommands ``derive``, ``examples``, ``draw``, and
    the workflow commands of :mod:`pog.cli.workflow`)."""
    parser = _Parser(prog="pog", description="Power-Oriented Graphs: derive the POG state-space "
                                             "model L x' = A x + B u of a model file.")
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"pog {__version__}")
    parser.add_argument("--traceback", action="store_true",
                        help="show the Python traceback of an internal error")
    parser.add_argument("--quiet", "-q", action="store_true",
                        help="no progress bars, and of the diagnostics only errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    tb = _Parser(add_help=False)  # a parent: only its arguments are copied
    tb.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                    help="show the Python traceback of an internal error")
    tb.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                    help="no progress bars, and of the diagnostics only errors")

    d = sub.add_parser("derive", parents=[tb], help="derive the model and print L, A, B, C, D",
                       description="Derive the POG model of MODEL (a model file or a shipped "
                                   "example name) and write it as text, LaTeX or JSON.")
    d.add_argument("model", metavar="MODEL", help="model file (.toml) or example name")
    d.add_argument("--format", "-f", choices=_FORMATS, default="text",
                   help="output format (default: text)")
    d.add_argument("--out", "-o", metavar="FILE", help="write to FILE instead of stdout")
    d.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   dest="sets", help="give parameter NAME the value VALUE (SI, or with a unit: "
                                     "'2 mH'); may be repeated")
    d.add_argument("--standalone", action="store_true",
                   help="with --format latex: a complete document, ready for pdflatex")
    d.add_argument("--force", action="store_true", help="overwrite an existing --out file")

    sub.add_parser("examples", parents=[tb], help="list the example models shipped with pog",
                   description="List the example models shipped with pog.")

    w = sub.add_parser("draw", parents=[tb], help="draw the power-oriented graph to a PNG or SVG file",
                       description="Draw MODEL's graph: typed blocks, sections as arrows in "
                                   "the positive power direction.")
    w.add_argument("model", metavar="MODEL", help="model file (.toml) or example name")
    w.add_argument("--out", "-o", metavar="FILE",
                   help="output file: .png or .svg; with --format tikz a .tex file "
                        "(default: stdout)")
    w.add_argument("--format", "-f", choices=("png", "svg", "tikz"), default=None,
                   help="png or svg (default: by --out's extension), or tikz: the POG block "
                        "diagram as a TikZ picture for LaTeX")
    w.add_argument("--standalone", action="store_true",
                   help="with --format tikz: a complete document, ready for pdflatex")
    w.add_argument("--layout", choices=("layered", "spring"), default="layered",
                   help="block placement (default: layered, from the sources)")
    w.add_argument("--show-values", action="store_true",
                   help="print parameter values in the block labels")
    w.add_argument("--depth", type=int, default=None, metavar="N",
                   help="1: each included subsystem as one box with its ports")
    w.add_argument("--subsystem", default=None, metavar="NAME",
                   help="draw only this included subsystem, in detail")
    w.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], dest="sets",
                   help="give parameter NAME the value VALUE before drawing")
    w.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    from .workflow import add_parsers
    add_parsers(sub, tb)
    return parser


def resolve_model(arg: str) -> pathlib.Path:
    """The model file named by ``arg``: an existing path, else a shipped example's name."""
    from ..io import example_path, examples
    p = pathlib.Path(arg)
    try:
        is_file, exists = p.is_file(), p.exists()
    except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL
        raise ModelFileError(f"not a usable file name: {getattr(exc, 'strerror', None) or exc}",
                             file=arg[:80]) from None
    if is_file:
        return p
    if exists:
        raise ModelFileError("not a model file (a folder?)", file=arg)
    stem = arg[:-5] if arg.endswith(".toml") else arg
    if "/" not in arg and "\\" not in arg and stem in examples():
        return example_path(stem)
    raise ModelFileError("no such model file, and no shipped example of that name", file=arg,
                         hint=suggest(stem, examples(), what="examples", shown=15))


def load(arg: str, sets: Sequence[str] = ()):
    """Load the model file named by ``arg`` and apply ``--set NAME=VALUE`` overrides."""
    from ..io import load_model
    from ..io.modelfile import NO_NODES_HINT
    graph = load_model(resolve_model(arg))
    if not graph.blocks:  # parameters only: nothing to derive or draw
        raise ModelFileError("the model file defines no nodes: nothing to derive or draw",
                             file=arg, hint=NO_NODES_HINT)
    for item in sets:
        name, eq, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE", hint="e.g. --set "
                                                                           "R_a=0.5 or "
                                                                           "--set 'L_a=2 mH'")
        if name not in graph.parameters:
            raise ParameterError(f"--set: unknown parameter {name!r} of model {graph.name!r}",
                                 where=name, hint=suggest(name, graph.parameters,
                                                          what="parameters", shown=15))
        # checked against the dimension of the unit the model file declares
        graph.set_value(name, value, where=f"--set {name}")
    return graph


def _write(text: str, out: str | None, force: bool, stdout: TextIO) -> None:
    if not text.endswith("\n"):
        text += "\n"
    if out is None:
        stdout.write(text)
        return
    p = pathlib.Path(out)
    if p.exists() and not force:
        raise _UsageError(f"{out}: the file exists; pass --force to overwrite it")
    try:
        atomic_write(p, text)
    except OSError as exc:
        raise _UsageError(f"{out}: cannot write: {exc.strerror or exc}") from None


def derive_model(arg: str, sets: Sequence[str] = ()):
    """The model of the model file or example ``arg`` with the ``--set`` overrides, a
    mistake in the file reported at its line (:func:`pog.io.locate_error`)."""
    from ..io import locate_error
    from ..symbolic import derive
    path = resolve_model(arg)
    graph = load(str(path), sets)
    try:
        return derive(graph)
    except ModelError as exc:
        raise locate_error(exc, path) from exc


def _derive(args, stdout: TextIO) -> int:
    if args.standalone and args.format != "latex":
        raise _UsageError("--standalone applies to --format latex only")
    if args.out and pathlib.Path(args.out).exists() and not args.force:
        raise _UsageError(f"{args.out}: the file exists; pass --force to overwrite it")
    model = derive_model(args.model, args.sets)
    if args.format == "text":
        text = model.to_text()
    elif args.format == "latex":
        text = model.to_latex(standalone=args.standalone)
    else:
        text = json.dumps(model.to_json(), indent=2)
    _write(text, args.out, args.force, stdout)
    return 0


def _examples(args, stdout: TextIO) -> int:
    from ..io import examples
    listing = examples()
    width = max((len(n) for n in listing), default=0)
    for name, desc in listing.items():
        stdout.write(f"{name:<{width}}  {desc}\n")
    return 0


def _draw(args, stdout: TextIO) -> int:
    if args.standalone and args.format != "tikz":
        raise _UsageError("--standalone applies to --format tikz only")
    if args.format == "tikz":
        return _draw_tikz(args, stdout)
    if args.out is None:
        raise _UsageError("draw needs --out FILE.png or FILE.svg (or --format tikz)")
    suffix = pathlib.Path(args.out).suffix.lower()
    if args.format is not None and suffix != "." + args.format:
        raise _UsageError(f"{args.out}: --format {args.format} writes a .{args.format} file")
    if suffix not in (".png", ".svg"):
        what = repr(suffix) if suffix else "a file without extension"
        raise _UsageError(f"{args.out}: draw writes .png or .svg files, not {what}")
    if pathlib.Path(args.out).exists() and not args.force:
        raise _UsageError(f"{args.out}: the file exists; pass --force to overwrite it")
    graph = load(args.model, args.sets)
    from ..export.draw import draw
    try:
        with atomic_path(args.out, suffix=suffix) as tmp:
            draw(graph, tmp, layout=args.layout, show_values=args.show_values,
                 depth=args.depth, subsystem=args.subsystem)
    except OSError as exc:
        raise _UsageError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    stdout.write(f"wrote {args.out}\n")
    return 0


def _draw_tikz(args, stdout: TextIO) -> int:
    """``pog draw --format tikz``: the picture (or with ``--standalone`` a document) as text."""
    if args.out and pathlib.Path(args.out).exists() and not args.force:
        raise _UsageError(f"{args.out}: the file exists; pass --force to overwrite it")
    if args.show_values:
        raise _UsageError("--show-values applies to png and svg pictures only")
    graph = load(args.model, args.sets)
    from ..export.tikz import to_tikz
    text = to_tikz(graph, depth=args.depth, subsystem=args.subsystem,
                   standalone=args.standalone, layout=args.layout)
    _write(text, args.out, args.force, stdout)
    return 0


def main(argv: Sequence[str] | None = None, *, stdout: TextIO | None = None,
         stderr: TextIO | None = None) -> int:
    """Run ``pog`` with the arguments ``argv`` (default: ``sys.argv[1:]``); return the exit
    code: 0 on success, 2 for a mistake in the model, a file or the arguments (one line on
    stderr, no traceback), 1 for an internal error."""
    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    traceback_wanted = "--traceback" in argv
    try:
        # argparse prints help and version on sys.stdout, usage on sys.stderr
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            args = parser.parse_args(argv)
    except _UsageError as exc:
        stderr.write(f"pog: error: {_one_line(str(exc))}\n")
        return 2
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if args.command is None:
        parser.print_help(stderr)
        return 2
    from .workflow import COMMANDS
    run = {"derive": _derive, "examples": _examples, "draw": _draw, **COMMANDS}[args.command]
    args.stderr = stderr  # for the notes of the workflow commands
    try:
        with contextlib.redirect_stderr(stderr), console_logging("pog", quiet=args.quiet):
            return run(args, stdout)
    except (ModelError, _UsageError) as exc:
        stderr.write(f"pog: error: {_one_line(str(exc))}\n")
        return 2
    except BrokenPipeError:
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        stderr.write("pog: interrupted\n")
        return 130
    except OSError as exc:  # the machine: a full disk, a folder without permission
        where = f": {os.fsdecode(exc.filename)}" if exc.filename is not None else ""
        stderr.write(f"pog: error: cannot write the output: {exc.strerror or exc}{where}\n")
        return 2
    except Exception as exc:  # a bug in pog, not a mistake of the user
        if traceback_wanted:
            traceback.print_exc(file=stderr)
        stderr.write(f"pog: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
                     "(please report it; --traceback shows where)\n")
        return 1


def _one_line(text: str) -> str:
    return " ".join(text.split())


def silence_stdout() -> None:
    """After the reader of stdout closed the pipe, point stdout at ``/dev/null`` so that
    Python's own flush at exit does not report the broken pipe again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout is no file (a test's capture)
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
