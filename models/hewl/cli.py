"""The ``hewl`` command: simulate the wheel loader, print its equations, write its report.

Every user mistake (a bad cycle file, an unknown ``--set`` name, a value out of range, an
``--out`` that is a file or cannot be written, a ``CC`` that is no compiler) and every
failure of the machine (a full disk) ends with one line ``hewl: error: …`` on stderr and
exit code 2, never a traceback; an output folder is checked before the run, not after it.
A reader that stops reading (``hewl equations full | head -1``) ends ``hewl`` quietly with
exit code 141, as it ends any Unix tool. Exit code 1 is a bug in hewl (``--traceback``
shows where).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import gc
import json
import os
import pathlib
import sys
import tempfile
import time
import traceback
import warnings
from typing import NoReturn, Sequence

import pog
from pog.cli import EXIT_BROKEN_PIPE, silence_stdout
from pog.io import atomic_write
from pog.progress import console_logging, logger

__all__ = ["main", "run", "SUBSYSTEMS"]

from .subsystems import SUBSYSTEMS

_log = logger("hewl")


def run() -> NoReturn:
    """The ``hewl`` command as a process (``python -m hewl``, the ``hewl`` script):
    :func:`main` on ``sys.argv``, then exit with its code. Before the interpreter's
    teardown, what the run made is moved out of the garbage collector's reach
    (``gc.freeze``): the teardown's collections walked every object of sympy, matplotlib and
    the run, 0.4 s of CPU of a warm ``hewl simulate`` (a tenth of it). The exit handlers
    still run and the streams are flushed; the process's memory goes back with its exit."""
    code = main()
    gc.freeze()
    sys.exit(code)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hewl`` with ``argv`` (default ``sys.argv[1:]``); return the exit code: 0 on
    success, 2 for a mistake of the user or a failure of the machine (one line on stderr),
    141 when the reader of the output went away, 130 on Ctrl-C, 1 for a bug in hewl."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings(), console_logging("hewl", quiet=args.quiet,
                                                        loggers=("hewl", "pog")):
            warnings.showwarning = _show_warning
            return args.func(args)
    except pog.ModelError as exc:
        return _error(str(exc))
    except BrokenPipeError:
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("hewl: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        return _error(_os_error(exc))
    except Exception as exc:  # a bug in hewl or pog, not a mistake of the user
        if args.traceback:
            traceback.print_exc()
        print(f"hewl: internal error: {type(exc).__name__}: {_one_line(str(exc))} (please "
              "report it; --traceback shows where)", file=sys.stderr)
        return 1


def _error(text: str) -> int:
    print(f"hewl: error: {_one_line(text)}", file=sys.stderr)
    return 2


def _os_error(exc: OSError) -> str:
    """One line for an error of the operating system: the C compiler of ``$CC`` that does
    not run, or a file that cannot be written (a full disk, a folder without permission)."""
    cc = os.environ.get("CC")
    what = exc.strerror or str(exc)
    if cc and exc.filename is not None and os.fsdecode(exc.filename) == cc:
        return (f"the C compiler CC={cc!r} cannot be run: {what} (set CC to an installed C "
                "compiler, e.g. CC=gcc, or unset it to use cc from the PATH)")
    full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
    if exc.filename is None:
        return f"cannot write the output: {what}" if full else what
    where = os.fsdecode(exc.filename)
    return f"{what}: {where}" + (" (free disk space or choose another --out folder)"
                                 if full else "")


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line ``hewl: warning: ...`` on stderr (no source path and line)."""
    print(f"hewl: warning: {_one_line(str(message))}", file=sys.stderr)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line (an argument may hold a newline), exit code 2
        self.print_usage(sys.stderr)
        print(f"hewl: error: {_one_line(message)}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hewl", description="The power-split hybrid electric "
                "wheel loader (HEWL) of the reference paper, built with pog.")
    p.add_argument("--version", action="version", version=f"hewl {pog.__version__}")
    p.add_argument("--traceback", action="store_true",
                   help="show the Python traceback of an internal error")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bars, and of the diagnostics only errors")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    quiet = _Parser(add_help=False)  # a parent: `hewl compare --quiet` as well as `hewl -q`
    quiet.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                       help="no progress bars, and of the diagnostics only errors")

    s = sub.add_parser("simulate", parents=[quiet],
                       help="simulate a work cycle; write results, summary, figures")
    s.add_argument("--cycle", default="paper",
                   help="a shipped cycle (paper, realistic) or a CSV file (default: paper)")
    s.add_argument("--model", default="elastic", choices=("elastic", "rigid"),
                   help="elastic: K_t, K_w, K_v elastic (default); rigid: also K_t rigid")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter (SI, or with a unit: st.C_s='40 F')")
    s.add_argument("--out", default="hewl-out", help="output folder (default: ./hewl-out)")
    s.add_argument("--force", action="store_true", help="write into an existing output folder")
    s.add_argument("--exact-qreq", action="store_true",
                   help="Q_req by inverting the path's power instead of the paper's linear fit")
    s.add_argument("--no-figures", action="store_true", help="skip fig7-9")
    s.add_argument("--strategy", default="rule7", choices=("rule7", "ecms", "aecms"),
                   help="energy management: rule (7) (default), ECMS or adaptive ECMS "
                        "(docs/ems.md)")
    s.add_argument("--s", type=float, default=None, metavar="G_PER_J",
                   help="the (A-)ECMS equivalence factor s0 [g/J] (default: the cycle's "
                        "median DP co-state)")
    s.set_defaults(func=_simulate)

    e = sub.add_parser("equations", parents=[quiet],
                       help="print a subsystem's POG model, or (control) the "
                                         "energy management and controllers, eqs. (7)-(11)")
    e.add_argument("subsystem", choices=(*SUBSYSTEMS, "control"))
    e.add_argument("--reduced", action="store_true",
                   help="after the rigid reduction (planetary: eq. (4); full: the elastic "
                        "variant's 14 states; transmission: K_t rigid)")
    e.add_argument("--format", default="text", choices=("text", "latex", "json"))
    e.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter of the subsystem (SI, or with a unit)")
    e.add_argument("--no-check-geometry", action="store_true",
                   help="accept planetary radii that violate the set's geometry, knowingly")
    e.add_argument("--standalone", action="store_true",
                   help="with --format latex: a complete document, ready for pdflatex")
    e.set_defaults(func=_equations)

    r = sub.add_parser("report", parents=[quiet],
                       help="write one document with every subsystem's equations, "
                                      "the reductions, Table I and the figures")
    r.add_argument("--out", default="hewl-report", help="output folder (default ./hewl-report)")
    r.add_argument("--force", action="store_true")
    r.add_argument("--figures", default=None,
                   help="a folder of a simulate run whose fig7-9 to include")
    r.set_defaults(func=_report)

    w = sub.add_parser("sweep", parents=[quiet],
                       help="a design study: the cycle over a grid or samples of "
                                     "parameters; table, best cases, plots")
    w.add_argument("--param", action="append", default=[], metavar="NAME=LO:HI:N",
                   help="a swept parameter (SI): N values from LO to HI (repeat for a grid)")
    w.add_argument("--samples", type=int, default=None, metavar="N",
                   help="N Latin-hypercube samples of the --param ranges instead of the grid")
    w.add_argument("--seed", type=int, default=0, help="seed of --samples (default 0)")
    w.add_argument("--cycle", default="paper", help="a shipped cycle or a CSV file")
    w.add_argument("--model", default="rigid", choices=("elastic", "rigid"),
                   help="model variant (default: rigid, the fast one)")
    w.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a fixed override of every case")
    g = w.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: every core; 1: in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler (tcp://host:8786); needs pip install -e \".[dask]\"")
    w.add_argument("--out", default="hewl-sweep",
                   help="output folder (default ./hewl-sweep); an unfinished study there "
                        "resumes, a finished one is kept (the new study goes to "
                        "hewl-sweep-2, ...) unless --force")
    w.add_argument("--force", action="store_true",
                   help="write into the output folder even if it holds a finished study")
    w.add_argument("--no-figures", action="store_true", help="skip the plots")
    w.set_defaults(func=_sweep)

    c = sub.add_parser("compare", parents=[quiet],
                       help="the hybrid against a conventional (torque-converter) "
                                       "wheel loader: fuel, operating points, energy flows")
    c.add_argument("--cycle", action="append", default=None, metavar="NAME|FILE",
                   help="a shipped cycle or a CSV file (repeatable; default: every "
                        "shipped cycle)")
    c.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter of both machines (SI, or with a unit)")
    c.add_argument("--out", default="hewl-compare", help="output folder (default ./hewl-compare)")
    c.add_argument("--force", action="store_true", help="write into an existing output folder")
    c.add_argument("--no-figures", action="store_true", help="skip the figures")
    c.add_argument("--no-losses", action="store_true",
                   help="skip the hybrid with the other electric path (Table I's "
                        "lossless machines, or the loss model if loss_model=0)")
    c.add_argument("--ems", action="store_true",
                   help="also rule (7), ECMS, A-ECMS, the DP optimum replayed and the DP "
                        "bound on each cycle, charge-sustaining (docs/ems.md; a DP per "
                        "cycle and three more closed loops)")
    c.add_argument("--sensitivity", action="store_true",
                   help="also the savings against pump_offset, st.C_s and Delta_T, one at a "
                        "time on the first cycle, and Delta_T on the paper cycle if the "
                        "first never enters REQ (sensitivity.csv/.md/.png)")
    c.add_argument("--jobs", "--workers", dest="workers", type=int, default=None, metavar="N",
                   help="processes for the runs (default: all cores; 1: one after the "
                        "other; the same numbers either way)")
    c.set_defaults(func=_compare)

    o = sub.add_parser("optimize", help="the optimal energy management of a cycle on the "
                                        "quasi-static model: DP fuel bound, ECMS")
    o.add_argument("--method", default="dp", choices=("dp", "ecms"))
    o.add_argument("--cycle", default="paper", help="a shipped cycle or a CSV file")
    o.add_argument("--grid", type=int, default=201, metavar="N",
                   help="stored-energy grid points (default 201)")
    o.add_argument("--engine-grid", default="50x20", metavar="NWxNT",
                   help="engine speeds x torques (default 50x20)")
    o.add_argument("--dt", type=float, default=0.1, help="time step [s] (default 0.1)")
    o.add_argument("--engine-off", action="store_true", help="let the engine be switched off")
    o.add_argument("--s", type=float, default=None, metavar="G_PER_J",
                   help="ECMS equivalence factor (g/J); default: tuned from the DP co-state")
    o.add_argument("--rule7", action="store_true",
                   help="also simulate rule (7) on the cycle and compare (--forward rule7)")
    o.add_argument("--forward", action="append", default=[], choices=("rule7", "ecms", "aecms"),
                   help="also simulate this closed-loop energy management on the cycle "
                        "(repeatable; ECMS and A-ECMS at the DP's co-state or --s)")
    o.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    o.add_argument("--out", default="hewl-optimize", help="output folder")
    o.add_argument("--force", action="store_true")
    o.add_argument("--no-figures", action="store_true")
    o.set_defaults(func=_optimize)
    f = sub.add_parser("export-fmu", help="the closed-loop HEWL with its work cycle as an FMI "
                                          "2.0 unit (Model Exchange and Co-Simulation)")
    f.add_argument("--model", default="elastic", choices=("elastic", "rigid"),
                   help="elastic: K_t, K_w, K_v elastic (default); rigid: also K_t rigid")
    f.add_argument("--cycle", default="paper",
                   help="the cycle built into the unit: a shipped cycle (paper, realistic) or "
                        "a CSV file (default: paper)")
    f.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter (SI, or with a unit): its start value in the unit")
    f.add_argument("--kind", default="both", choices=("me", "cs", "both"),
                   help="Model Exchange, Co-Simulation or both (default)")
    f.add_argument("--stop", type=float, default=None, metavar="SECONDS",
                   help="stop time of the unit's default experiment (default: the cycle's end)")
    f.add_argument("--out", default=None,
                   help="the unit's file (default: ./hewl_<model>.fmu)")
    f.add_argument("--force", action="store_true", help="overwrite an existing file")
    f.set_defaults(func=_export_fmu)
    return p


def output_folder(path: str, force: bool) -> pathlib.Path:
    """``path`` if it is new, empty or ``force``; otherwise the first free ``path-2``,
    ``path-3``…, so that a previous run is never overwritten. The folder is checked to be
    writable first (:func:`check_writable`), so that a run never ends unable to save."""
    out = pathlib.Path(path)
    check_writable(out)
    if force or not out.exists() or not _has_outputs(out):
        return out
    k = 2
    while pathlib.Path(f"{path}-{k}").exists():
        k += 1
    new = pathlib.Path(f"{path}-{k}")
    check_writable(new)
    _log.warning("%s exists; writing to %s (use --force to overwrite)", out, new)
    return new


def _has_outputs(out: pathlib.Path) -> bool:
    """Whether the folder ``out`` holds anything but the lock file of a hewl run (a run
    writing there now is refused by the lock; one killed left only the lock behind)."""
    from pog.io.lock import LOCK_NAME

    return any(p.name != LOCK_NAME for p in out.iterdir())


def sweep_folder(path: str, force: bool) -> pathlib.Path:
    """The folder of ``hewl sweep``: ``path`` itself when it is new, holds an unfinished
    study (``cases.csv`` without ``best.json``: it resumes) or ``force``; otherwise, a
    finished study being there, the first free ``path-2``, ``path-3``…"""
    out = pathlib.Path(path)
    check_writable(out)
    if force or not (out / "best.json").exists():
        return out
    return output_folder(path, False)


def check_writable(out: pathlib.Path) -> None:
    """A :class:`pog.ParameterError` (``--out``) unless files can be written into the folder
    ``out`` or, when it is new, into the folder it will be made in: ``out`` must not be a
    file, and a probe file is created and removed there."""
    try:
        probe = out.absolute()
        while not probe.exists():
            probe = probe.parent
        is_dir = probe.is_dir()
    except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL
        raise pog.ParameterError(f"--out {str(out)[:80]!r} is not a usable folder name: "
                                 f"{getattr(exc, 'strerror', None) or exc}",
                                 where="--out") from None
    if not is_dir:
        what = "is a file" if probe == out.absolute() else f"is inside the file {str(probe)!r}"
        raise pog.ParameterError(f"--out {str(out)!r} {what}, not a folder", where="--out",
                                 hint="give the name of a new or existing folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise pog.ParameterError(f"--out {str(out)!r}: cannot write into {str(probe)!r}: "
                                 f"{exc.strerror or exc}", where="--out",
                                 hint="choose a folder you may write to") from None


@contextlib.contextmanager
def locked(out: pathlib.Path):
    """Hold the writer lock of the output folder ``out`` for the block: a second ``hewl``
    writing into the same folder is refused with a :class:`pog.LockedError` naming the
    process that holds it (:func:`pog.io.writer_lock`). A folder made for the lock is
    removed again when the run ends having written nothing (a mistake found late)."""
    from pog.io import writer_lock
    from pog.io.lock import LOCK_NAME

    new = not out.exists()
    try:
        with writer_lock(out / LOCK_NAME, f"the output folder {str(out)!r}"):
            yield out
    finally:
        if new:
            with contextlib.suppress(OSError):  # not empty: it holds the run's files
                out.rmdir()


def _simulate(args) -> int:
    from .postprocess import default_solver, hewl_provenance
    from .simulation import parse_overrides, simulate_hewl, summary_table, write_outputs

    overrides = parse_overrides(args.set)
    out = output_folder(args.out, args.force)
    with locked(out):
        def record(**fields):
            return hewl_provenance(cycle=args.cycle, model=args.model, overrides=overrides,
                                   exact_qreq=args.exact_qreq, solver=default_solver(),
                                   **fields)

        try:
            run = simulate_hewl(args.cycle, kind=args.model, overrides=overrides,
                                exact_qreq=args.exact_qreq, strategy=args.strategy, s=args.s)
        except pog.SimulationInterruptedError as exc:
            return _keep_partial(exc, out, record)
        run.summary["provenance"] = record(method_run=run.result.stats.get("method"))
        files = write_outputs(run, out, figures=not args.no_figures)
        # the whole command: imports, figures and files included
        run.summary["timing_s"]["command"] = _command_seconds()
        atomic_write(out / "summary.json", json.dumps(run.summary, indent=2) + "\n")
    print(summary_table(run.summary))
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


#: the longest the interpreter's own start (before ``hewl`` is imported) is taken to
#: last; a longer gap is time of the process before this interpreter ran (s)
_INTERPRETER_START_MAX = 1.0


def _command_seconds() -> float:
    """Seconds since this command started, its imports included: from the process's start
    (``/proc``: Linux), unless the process ran something else before this interpreter —
    ``bash -c 'pip install … && hewl simulate'`` ``exec``-s its last command in the shell's
    own process, whose start is the shell's — then from the start of ``hewl``'s import
    (the interpreter's own start, tens of ms, left out; also where ``/proc`` is not)."""
    import hewl

    since_import = time.time() - hewl._IMPORT_STARTED
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        start = float(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: starttime
        with open("/proc/uptime", encoding="ascii") as f:
            since_start = max(float(f.read().split()[0]) - start, 0.0)
    except (OSError, ValueError, IndexError, AttributeError):
        return since_import
    return since_start if since_start <= since_import + _INTERPRETER_START_MAX else since_import


def _keep_partial(exc, out: pathlib.Path, record) -> int:
    """Ctrl-C during the integration: write what was computed (results.csv and a
    summary.json marked ``partial``, saying where the run stopped: ``exc.hewl_run`` of
    :func:`hewl.simulation.simulate_hewl`), say so in one line and return 130."""
    from .postprocess import results_csv

    t_stop = exc.time if exc.time is not None else 0.0
    where = f"t = {t_stop:.2f} s of {exc.hewl_cycle.duration:.2f} s"
    run = exc.hewl_run
    if run is None:
        print(f"hewl: interrupted at {where}; nothing computed to keep", file=sys.stderr)
        return 130
    run.summary["provenance"] = record(method_run=run.result.stats.get("method"))
    files = [atomic_write(out / "results.csv", results_csv(run.columns)),
             atomic_write(out / "summary.json", json.dumps(run.summary, indent=2) + "\n")]
    print(f"hewl: interrupted at {where}; wrote the partial "
          f"{', '.join(f.name for f in files)} to {out}", file=sys.stderr)
    return 130


def _equations(args) -> int:
    from .equations import subsystem_latex
    from .subsystems import subsystem_model

    if args.standalone and args.format != "latex":
        raise pog.ModelError("--standalone applies to --format latex only",
                             where="--standalone", hint="add --format latex")
    if args.subsystem == "control":
        return _control_equations(args)
    if args.format == "latex":
        print(subsystem_latex(args.subsystem, reduced=args.reduced, overrides=args.set,
                              check_geometry=not args.no_check_geometry,
                              standalone=args.standalone), end="")
        return 0
    model = subsystem_model(args.subsystem, reduced=args.reduced, overrides=args.set,
                            check_geometry=not args.no_check_geometry)
    if args.format == "json":
        print(json.dumps(model.to_json(), indent=2))
    else:
        print(model.to_text())
        report = getattr(model, "report", None)
        if report is not None:
            print()
            print(report)
    return 0


def _control_equations(args) -> int:
    """``hewl equations control``: rule (7) and the controllers (8)-(11) as LaTeX (their
    only form; ``--format text`` prints the same LaTeX)."""
    from .equations import controllers_latex

    for flag, given in (("--reduced", args.reduced), ("--set", bool(args.set)),
                        ("--no-check-geometry", args.no_check_geometry)):
        if given:
            raise pog.ModelError(f"{flag} does not apply to 'control'", where=flag,
                                 hint="hewl equations control [--format latex --standalone]")
    if args.format == "json":
        raise pog.ModelError("'control' has no JSON form", where="--format",
                             hint="use --format latex (or text: the same LaTeX)")
    print(controllers_latex(standalone=args.standalone), end="")
    return 0


def _report(args) -> int:
    from .report import write_report

    out = output_folder(args.out, args.force)
    with locked(out):
        files = write_report(out, figures=args.figures)
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


def _sweep(args) -> int:
    from .simulation import parse_overrides
    from .study import run_sweep

    if not args.param:
        raise pog.StudyError("hewl sweep needs at least one --param NAME=LO:HI:N",
                             where="--param", hint="e.g. --param st.C_s=30:70:5")
    base = parse_overrides(args.set)
    out = sweep_folder(args.out, args.force)
    with locked(out):
        files = run_sweep(args.param, out=out, samples=args.samples, seed=args.seed,
                          cycle=args.cycle, kind=args.model, base=base,
                          workers=args.workers, scheduler=args.scheduler,
                          figures=not args.no_figures, progress=None)
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


def _compare(args) -> int:
    from pog.study.workers import usable_cpus

    from .compare import DEFAULT_CYCLES, compare, table_md, write_comparison
    from .simulation import parse_overrides

    overrides = parse_overrides(args.set)
    workers = args.workers if args.workers is not None else usable_cpus()
    if workers < 1:
        raise pog.ParameterError(f"--jobs must be at least 1, not {workers}",
                                 where="--jobs")
    out = output_folder(args.out, args.force)
    cycles = args.cycle or DEFAULT_CYCLES
    with locked(out):
        result, runs = compare(cycles, overrides=overrides, losses=not args.no_losses,
                               ems=args.ems, jobs=workers)
        files = write_comparison(result, runs, out, figures=not args.no_figures)
        print(table_md(result))
        if args.sensitivity:
            from .compare import sensitivity_all, sensitivity_md, write_sensitivity

            rows = sensitivity_all(cycles[0], overrides=overrides,
                                   losses=not args.no_losses, workers=workers)
            files += write_sensitivity(rows, out, figures=not args.no_figures)
            print(sensitivity_md(rows))
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


def _optimize(args) -> int:
    from .optimize import optimize, summary_text, write_optimize
    from .simulation import parse_overrides

    n_w, n_T = _engine_grid(args.engine_grid)
    overrides = parse_overrides(args.set)
    out = output_folder(args.out, args.force)
    with locked(out):
        result = optimize(args.cycle, method=args.method, overrides=overrides, n_E=args.grid,
                          n_w=n_w, n_T=n_T, dt=args.dt, engine_off=args.engine_off,
                          s=args.s, rule7=args.rule7,
                          forward=tuple(args.forward))
        files = write_optimize(result, out, figures=not args.no_figures)
    print(summary_text(result["summary"]))
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


def _engine_grid(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        n_w, n_T = (int(p) for p in parts)
    except ValueError:
        raise pog.ParameterError(f"--engine-grid {text!r}: expected NWxNT, e.g. 50x20",
                                 where="--engine-grid") from None
    return n_w, n_T


def _export_fmu(args) -> int:
    from .fmu import export_hewl_fmu
    from .simulation import parse_overrides

    overrides = parse_overrides(args.set)
    out = pathlib.Path(args.out or f"hewl_{args.model}.fmu")
    if out.is_dir():
        raise pog.ParameterError(f"--out {str(out)!r} is a folder, not a file", where="--out",
                                 hint="give the name of the .fmu file to write")
    if out.exists() and not args.force:
        raise pog.ParameterError(f"--out {str(out)!r} exists", where="--out",
                                 hint="use --force to overwrite it, or another --out")
    check_writable(out.parent if str(out.parent) else pathlib.Path("."))
    path = export_hewl_fmu(out, cycle=args.cycle, kind=args.model, overrides=overrides,
                           fmu_kind=args.kind, stop_time=args.stop)
    what = {"me": "Model Exchange", "cs": "Co-Simulation",
            "both": "Model Exchange and Co-Simulation"}[args.kind]
    print(f"wrote {path} (FMI 2.0, {what})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
