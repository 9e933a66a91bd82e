"""The workflow commands of ``pog``: reduce, simulate, linearise and export a model file.

::

    pog reduce MODEL --rigid shaft[,...] | --above RAD_S [--keep w_2]
               [--format text|latex|json] [--out F]
    pog simulate MODEL --t-end 5 [--input V_a=12 --input "T_L=step(1, 0.01)"]
                 [--inputs FILE.csv] [--x0 NAME=V] [--rigid ...] [--solver METHOD]
                 [--plot CH,...] [--out DIR]
    pog linearize MODEL [--at NAME=V ...] [--steady] [--format text|latex|json] [--out F]
    pog export MODEL --to json|scipy|control [--at NAME=V ...] [--out F]

Every command takes ``--set NAME=VALUE`` and ``--rigid``/``--above``/``--keep`` (a rigid
reduction before the rest), and reports a mistake on one line, exit code 2, as ``pog derive`` does.
``pog export --to`` is a table of formats (:data:`EXPORTERS`): a new format is one entry.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
from typing import Any, Callable, TextIO

import numpy as np

from ..errors import LinearityError
from . import _FORMATS, _UsageError, _write, derive_model
from .signals import (channel_units, check_channels, input_signals, pairs, read_input_table)

__all__ = ["add_parsers", "COMMANDS", "EXPORTERS", "Exporter"]


def _common(p: argparse.ArgumentParser, *, out: str = "FILE") -> None:
    p.add_argument("model", metavar="MODEL", help="model file (.toml) or example name")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], dest="sets",
                   help="give parameter NAME the value VALUE (SI, or with a unit); may be "
                        "repeated")
    p.add_argument("--rigid", metavar="ELEMENTS", default=None,
                   help="first make these elastic elements rigid (K → ∞), comma-separated")
    p.add_argument("--above", type=float, default=None, metavar="RAD_S",
                   help="first make rigid every elastic element whose local mode lies above "
                        "RAD_S rad/s (instead of naming them with --rigid)")
    p.add_argument("--keep", metavar="STATES", default=None,
                   help="with --rigid: the states to keep, comma-separated")
    p.add_argument("--out", "-o", metavar=out, help=f"write to {out} instead of stdout"
                   if out == "FILE" else f"write the results into the folder {out}")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")


def _point_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--at", metavar="NAME=VALUE", action="append", default=[],
                   help="operating point: a state or input value (SI; others 0); repeated")
    p.add_argument("--steady", action="store_true",
                   help="find the states of the steady state at the inputs of --at (the "
                        "states of --at are the first guess)")
    p.add_argument("--t0", type=float, default=0.0, metavar="T",
                   help="time of the operating point (s, default 0)")


@dataclasses.dataclass(frozen=True)
class Exporter:
    """One format of ``pog export --to``: ``text(model, args)`` returns what is written
    (to ``--out`` or stdout), or ``file(model, path, args)`` writes ``--out`` itself (a
    binary format such as an FMU, which then needs ``--out``)."""

    help: str
    text: Callable[[Any, Any], str] | None = None
    file: Callable[[Any, pathlib.Path, Any], None] | None = None
    suffix: str = ""


def _json(model: Any, args: Any) -> str:
    return json.dumps(model.to_json(), indent=2)


def _scipy(model: Any, args: Any) -> str:
    from ..export.lti import signal_names
    ss = model.to_scipy()
    data = {"model": model.name, **signal_names(model),
            "A": ss.A.tolist(), "B": ss.B.tolist(), "C": ss.C.tolist(), "D": ss.D.tolist(),
            "usage": "scipy.signal.StateSpace(A, B, C, D)"}
    return json.dumps(data, indent=2)


def _control(model: Any, args: Any) -> str:
    sys = model.to_control()
    lines = [str(sys), "", "poles: " + _complex_list(sys.poles())]
    return "\n".join(lines)


def _fmu(model: Any, path: pathlib.Path, args: Any) -> None:
    from ..export.fmu import to_fmu
    to_fmu(model, path, kind="both")


#: the formats of ``pog export --to``
EXPORTERS: dict[str, Exporter] = {
    "json": Exporter("the symbolic model as JSON (pog.model_from_json reads it)", text=_json),
    "scipy": Exporter("the numeric LTI ẋ = A x + B u (L solved) as JSON matrices with the "
                      "signal names", text=_scipy),
    "control": Exporter("the python-control StateSpace with the signal names, and its poles",
                        text=_control),
    "fmu": Exporter("an FMI 2.0 unit, Model Exchange and Co-Simulation (docs/fmu.md)",
                    file=_fmu, suffix=".fmu"),
}


def add_parsers(sub: Any, parent: argparse.ArgumentParser) -> None:
    """The parsers of ``reduce``, ``simulate``, ``linearize`` and ``export``."""
    r = sub.add_parser("reduce", parents=[parent], help="make elastic elements rigid and print "
                       "the reduced model", description="Make the elastic elements of "
                       "--rigid rigid (K → ∞) and write the reduced model and its report.")
    _common(r)
    r.add_argument("--format", "-f", choices=_FORMATS, default="text",
                   help="output format (default: text)")

    s = sub.add_parser("simulate", parents=[parent], help="simulate the model; write the "
                       "table, a plot and the energy balance", description="Simulate MODEL "
                       "from t = 0 to --t-end; print the energy balance and, with --out DIR, "
                       "write DIR/result.csv (units in the header), DIR/plot.png and "
                       "DIR/energy.json.")
    _common(s, out="DIR")
    s.add_argument("--t-end", type=float, required=True, metavar="T", help="end time (s)")
    s.add_argument("--input", metavar="NAME=EXPR", action="append", default=[], dest="inputs",
                   help="an input as a number or an expression of t (SI), e.g. V_a=12, "
                        "'T_L=step(1, 0.01)', 'V_a=12*sin(2*pi*t)'; repeated")
    s.add_argument("--inputs", metavar="FILE.csv", dest="table", default=None,
                   help="inputs as a table: header 't,NAME,...', rows of numbers (SI)")
    s.add_argument("--x0", metavar="NAME=VALUE", action="append", default=[],
                   help="initial value of a state (SI; others 0); repeated")
    from ..simulation.problem import METHODS
    s.add_argument("--solver", choices=METHODS, default="auto", help="integration method")
    s.add_argument("--dt-out", type=float, default=None, metavar="DT",
                   help="output step (s; default: 500 samples over the run)")
    s.add_argument("--plot", metavar="CHANNELS", default=None,
                   help="channels to plot, comma-separated (default: the states)")

    lz = sub.add_parser("linearize", parents=[parent], help="linearise at an operating point "
                        "and print the linear model and its poles", description="Linearise "
                        "MODEL at the operating point of --at (or the steady state with "
                        "--steady): L δx' = A δx + B δu in the deviation variables.")
    _common(lz)
    _point_options(lz)
    lz.add_argument("--format", "-f", choices=_FORMATS, default="text",
                    help="output format (default: text)")

    e = sub.add_parser("export", parents=[parent], help="export the model for scipy, "
                       "python-control or as JSON", description="Export MODEL in the format "
                       "of --to; a nonlinear model is linearised first at --at.")
    _common(e)
    e.add_argument("--to", required=True, choices=sorted(EXPORTERS),
                   help="; ".join(f"{k}: {v.help}" for k, v in EXPORTERS.items()))
    _point_options(e)


# -- the model a command works on ----------------------------------------------------------
def _model(args: Any) -> Any:
    """Load, derive and (with ``--rigid``) reduce the model of the command line."""
    from ..reduce import reduce_rigid
    if args.out and getattr(args, "command", "") != "simulate" and \
            pathlib.Path(args.out).exists() and not args.force:
        raise _UsageError(f"{args.out}: the file exists; pass --force to overwrite it")
    if args.keep and not (args.rigid or args.above is not None):
        raise _UsageError("--keep applies with --rigid or --above only")
    if args.rigid and args.above is not None:
        raise _UsageError("give the elements to make rigid by --rigid or by --above, not both")
    model = derive_model(args.model, args.sets)
    if args.rigid or args.above is not None:
        elements = [e.strip() for e in args.rigid.split(",") if e.strip()] if args.rigid \
            else None
        keep = [k.strip() for k in args.keep.split(",") if k.strip()] if args.keep else None
        model = reduce_rigid(model, elements, above=args.above, keep=keep)
    return model


def _operating_point(model: Any, args: Any) -> tuple[dict, dict]:
    """``(x0, u0)`` by name from ``--at`` (and ``--steady``)."""
    at = pairs(args.at, "--at", "e.g. --at w_m=100 --at V_q=10")
    names = model.symbols
    states = [names.get(s, s.name) for s in model.states]
    inputs = [names.get(s, s.name) for s in model.inputs]
    x0, u0 = {}, {}
    for k, v in at.items():
        try:
            value = float(v)
        except ValueError:
            raise _UsageError(f"--at {k}={v}: not a number (SI)") from None
        if k in states:
            x0[k] = value
        elif k in inputs:
            u0[k] = value
        else:
            from ..names import suggest
            raise _UsageError(f"--at {k}: model {model.name!r} has no state or input {k!r} "
                              f"({suggest(k, states + inputs, what='states and inputs')})")
    _checked(model, x0, "state", "--at")
    _checked(model, u0, "input", "--at")
    if not np.isfinite(args.t0):
        raise _UsageError(f"--t0 {args.t0:g}: the time of the operating point must be finite")
    if args.steady:
        x0 = model.steady_state(u0, guess=x0, t=args.t0)
    return x0, u0


def _checked(model: Any, values: dict, kind: str, option: str) -> None:
    """The names and values of ``option`` checked, the error naming the option."""
    from ..errors import ParameterError
    from ..symbolic.linearize import point
    try:
        point(model, values, kind)
    except ParameterError as exc:
        raise ParameterError(f"{option}: {exc.message}", where=exc.where,
                             hint=exc.hint) from None


def _linearised(model: Any, args: Any) -> tuple[Any, dict, dict]:
    x0, u0 = _operating_point(model, args)
    return model.linearize(x0, u0, args.t0), x0, u0


def _complex_list(values: Any) -> str:
    """Poles as text; parts below 1e-12 of the largest pole are rounding (a rigid-body
    mode's 1e-16 is 0)."""
    z = np.sort_complex(np.asarray(values, dtype=complex))
    tiny = 1e-12 * max([1.0, *np.abs(z)])
    re = np.where(np.abs(z.real) < tiny, 0.0, z.real)
    im = np.where(np.abs(z.imag) < tiny, 0.0, z.imag)
    return ", ".join(f"{a:.6g}" if b == 0 else f"{a:.6g}{b:+.6g}j" for a, b in zip(re, im)) \
        or "none"


def _poles(model: Any) -> np.ndarray:
    L, A, _, _, _ = model.numeric()
    return np.linalg.eigvals(np.linalg.solve(L, A)) if L.size else np.zeros(0)


# -- the commands ------------------------------------------------------------------------------
def _reduce(args: Any, stdout: TextIO) -> int:
    if not args.rigid and args.above is None:
        raise _UsageError("reduce needs --rigid ELEMENTS (the elastic elements to make "
                          "rigid, comma-separated) or --above RAD_S")
    model = _model(args)
    if args.format == "text":
        text = model.to_text() + "\n" + str(model.report)
    elif args.format == "latex":
        text = model.to_latex()
    else:
        text = json.dumps(model.to_json(), indent=2)
    _write(text, args.out, args.force, stdout)
    return 0


def _linearize(args: Any, stdout: TextIO) -> int:
    model = _model(args)
    lin, x0, u0 = _linearised(model, args)
    poles = _poles(lin)
    point = {**x0, **u0}
    if args.format == "text":
        text = (lin.to_text() + "\n" + lin.history[-1] + "\n"
                + "operating point: " + (", ".join(f"{k} = {v:.9g}" for k, v in point.items())
                                         or "the origin") + "\npoles (1/s): "
                + _complex_list(poles))
    elif args.format == "latex":
        text = lin.to_latex()
    else:
        data = lin.to_json()
        data["operating_point"] = {"states": x0, "inputs": u0, "t": args.t0}
        data["poles"] = [[float(z.real), float(z.imag)] for z in np.sort_complex(poles)]
        text = json.dumps(data, indent=2)
    _write(text, args.out, args.force, stdout)
    return 0


def _export(args: Any, stdout: TextIO) -> int:
    fmt = EXPORTERS[args.to]
    if fmt.file is not None and not args.out:
        raise _UsageError(f"--to {args.to} writes a file: give --out FILE{fmt.suffix}")
    model = _model(args)
    if args.at or args.steady:
        model, _, _ = _linearised(model, args)
    if fmt.file is not None:
        from ..io.files import atomic_path
        with atomic_path(args.out, suffix=fmt.suffix) as tmp:
            fmt.file(model, tmp, args)
        stdout.write(f"wrote {args.out}\n")
        return 0
    assert fmt.text is not None
    try:
        text = fmt.text(model, args)
    except LinearityError as exc:
        raise LinearityError(exc.message, where=exc.where,
                             hint=f"linearise it first: pog export {args.model} --to {args.to} "
                                  "--at NAME=VALUE ... [--steady], see pog linearize") from None
    _write(text, args.out, args.force, stdout)
    return 0


def _simulate(args: Any, stdout: TextIO) -> int:
    import sys

    from ..simulation import simulate
    if not np.isfinite(args.t_end) or args.t_end <= 0:
        raise _UsageError(f"--t-end {args.t_end:g}: the end time must be a positive number (s)")
    if args.dt_out is not None and not (np.isfinite(args.dt_out) and args.dt_out > 0):
        raise _UsageError(f"--dt-out {args.dt_out:g}: the output step must be a positive "
                          "number (s)")
    out = pathlib.Path(args.out) if args.out else None
    files = ("result.csv", "plot.png", "energy.json")
    if out is not None:
        if out.exists() and not out.is_dir():
            raise _UsageError(f"{args.out}: not a folder (--out names the folder of the results)")
        there = [f for f in files if (out / f).exists()]
        if there and not args.force:
            raise _UsageError(f"{args.out}: {', '.join(there)} exist(s); pass --force to "
                              "overwrite")
    if out is not None:
        try:
            import matplotlib  # noqa: F401  (before the run, not after it)
        except ImportError:
            raise _UsageError("--out writes a plot, which needs matplotlib (pip install "
                              "matplotlib)") from None
    model = _model(args)
    given = pairs(args.inputs, "--input", "e.g. --input V_a=12 or --input 'T_L=step(1, 0.01)'")
    table = read_input_table(args.table) if args.table else {}
    inputs, missing = input_signals(model, given, table)
    x0 = pairs(args.x0, "--x0", "e.g. --x0 omega=10")
    values = {}
    for k, v in x0.items():
        try:
            values[k] = float(v)
        except ValueError:
            raise _UsageError(f"--x0 {k}={v}: not a number (SI)") from None
    _checked(model, values, "state", "--x0")  # before the compilation
    if missing:
        getattr(args, "stderr", sys.stderr).write(f"pog: note: no --input for {', '.join(missing)}: held at 0\n")
    dt_out = args.dt_out if args.dt_out is not None else args.t_end / 500
    result = simulate(model, (0.0, args.t_end), values, inputs=inputs, method=args.solver,
                      dt_out=dt_out)
    names = model.symbols
    plotted = [c.strip() for c in args.plot.split(",") if c.strip()] if args.plot else \
        [names.get(s, s.name) for s in model.states]
    check_channels(result, plotted, "--plot")
    balance = result.energy_balance
    stdout.write(f"simulated {model.name!r} over 0 … {args.t_end:g} s: {len(result.t)} samples"
                 f", {len(model.states)} states\n")
    units = channel_units(model)
    for name in [names.get(s, s.name) for s in model.states]:
        stdout.write(f"  {name}(t_end) = {result[name][-1]:.6g} {units.get(name, '')}\n")
    if balance is not None:
        stdout.write(str(balance) + "\n")
    if out is not None:
        _write_results(out, model, result, plotted, units, args.force)
        stdout.write(f"wrote {out / 'result.csv'}, {out / 'plot.png'}, {out / 'energy.json'}\n")
    return 0


def _write_results(out: pathlib.Path, model: Any, result: Any, plotted: list[str],
                   units: dict[str, str], force: bool) -> None:
    from ..io.files import atomic_path, atomic_write
    out.mkdir(parents=True, exist_ok=True)
    names = result.names
    header = ["t [s]"] + [f"{n} [{units[n]}]" if n in units else n for n in names]
    data = np.column_stack([result.t] + [np.asarray(result[n], dtype=float) for n in names])
    with atomic_path(out / "result.csv", suffix=".csv") as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(header), comments="", fmt="%.12g")
    b = result.energy_balance
    summary = {"model": model.name, "t_end": float(result.t[-1])}
    if b is not None:
        summary.update({"supplied_J": dict(b.supplied), "dissipated_J": dict(b.dissipated),
                        "exchanged_J": dict(b.exchanged), "stored_change_J": dict(b.stored_change),
                        "at_events_J": dict(b.at_events), "error_J": b.error,
                        "relative_error": b.relative_error})
    atomic_write(out / "energy.json", json.dumps(summary, indent=2) + "\n")
    _plot(out / "plot.png", model, result, plotted, units)


def _plot(path: pathlib.Path, model: Any, result: Any, channels: list[str],
          units: dict[str, str]) -> None:
    """One panel per channel over time, with the channel's unit on its axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.files import atomic_path
    fig, axes = plt.subplots(len(channels), 1, sharex=True,
                             figsize=(7, 1.8 + 1.6 * len(channels)), squeeze=False)
    for ax, ch in zip(axes[:, 0], channels):
        ax.plot(result.t, result[ch], lw=1.4)
        ax.set_ylabel(f"{ch} [{units[ch]}]" if ch in units else ch)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{model.name}")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


#: the handlers of the workflow commands, by name
COMMANDS: dict[str, Callable[[Any, TextIO], int]] = {
    "reduce": _reduce, "simulate": _simulate, "linearize": _linearize, "export": _export}
