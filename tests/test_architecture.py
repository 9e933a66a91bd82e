"""Guard rails of the architecture: what may import what, how large a module or a function
of the simulation core may grow, and that every public function taking options refuses an
unknown one. These read the source (ast) and the public API; they fail on a regression of
the layout, not of the physics."""

from __future__ import annotations

import ast
import importlib
import inspect
import pathlib
import re
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
POG = ROOT / "pog"
HEWL = ROOT / "models" / "hewl"

#: package → packages it must never import (directly or lazily inside a function)
FORBIDDEN = {
    "pog.graph": ("pog.symbolic", "pog.reduce", "pog.compile", "pog.simulation", "pog.study"),
    "pog.symbolic": ("pog.compile", "pog.simulation", "pog.study"),
    "pog.reduce": ("pog.compile", "pog.simulation", "pog.study"),
    "pog.compile": ("pog.simulation", "pog.study"),
    "pog.export": ("pog.compile", "pog.simulation", "pog.study"),
    "pog.simulation": ("pog.study",),
}

#: a sub-package allowed what its layer is not: the FMU export builds the model's compiled C
#: code into a unit and takes a run's start values as pog.simulate does
ALLOWED = {"pog.export.fmu": ("pog.compile", "pog.simulation")}


def _module_name(path: pathlib.Path, base: pathlib.Path, top: str) -> str:
    rel = path.relative_to(base).with_suffix("")
    parts = [top, *rel.parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: pathlib.Path, module: str) -> list[tuple[str, list[str], int]]:
    """``(imported module, imported names, line)`` of every import in the file, relative
    imports resolved, those inside functions included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((target, [a.name for a in node.names], node.lineno))
    return out


def _sources(base: pathlib.Path, top: str):
    for path in sorted(base.rglob("*.py")):
        yield path, _module_name(path, base, top)


def _package_of(module: str) -> str:
    """The layer a module belongs to: ``pog.simulation.rodas`` → ``pog.simulation``."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_layers_import_only_downwards():
    bad = []
    for path, module in _sources(POG, "pog"):
        for target, names, line in _imports(path, module):
            if target == "hewl" or target.startswith("hewl."):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {target} (pog never "
                           "imports hewl)")
            for layer, forbidden in FORBIDDEN.items():
                if not _within(module, layer):
                    continue
                for f in forbidden:
                    # `from pog import simulation` names the package too
                    hit = _within(target, f) or (target == "pog" and
                                                 any(f == f"pog.{n}" for n in names))
                    if hit and not any(_within(module, sub) and f in ok
                                       for sub, ok in ALLOWED.items()):
                        bad.append(f"{path.relative_to(ROOT)}:{line} ({layer}) imports {f}")
    assert not bad, "\n".join(bad)


def test_no_private_names_across_packages():
    """A module may use the private (underscore) names of its own package only; hewl uses
    only pog's public API."""
    bad = []
    for base, top in ((POG, "pog"), (HEWL, "hewl")):
        for path, module in _sources(base, top):
            for target, names, line in _imports(path, module):
                if not target.startswith("pog"):
                    continue
                private_module = any(p.startswith("_") and not p.startswith("__")
                                     for p in target.split("."))
                private_names = [n for n in names if n.startswith("_") and not n.startswith("__")]
                same = top == "pog" and _package_of(target) == _package_of(module)
                if (private_module or private_names) and not same:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports "
                               f"{target} {private_names or ''}")
    assert not bad, "\n".join(bad)


def test_no_module_is_too_long():
    long = [f"{p.relative_to(ROOT)}: {n} lines" for p in sorted(POG.rglob("*.py"))
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 800]
    assert not long, "modules over 800 lines:\n" + "\n".join(long)


def _functions(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def test_simulation_core_functions_are_small():
    """In the simulation core no function is longer than 80 lines, and none takes more than
    8 positional parameters (the public entry points take their options by keyword)."""
    bad = []
    for path in sorted((POG / "simulation").glob("*.py")):
        for f in _functions(ast.parse(path.read_text(encoding="utf-8"))):
            length = f.end_lineno - f.lineno + 1
            positional = [a.arg for a in (*f.args.posonlyargs, *f.args.args)
                          if a.arg not in ("self", "cls")]
            total = len(positional) + len(f.args.kwonlyargs)
            if length > 80:
                bad.append(f"{path.name}:{f.lineno} {f.name}: {length} lines")
            private = f.name.startswith("_") and not f.name.startswith("__")
            if len(positional) > 8 or ((private or f.name == "__init__") and total > 8):
                bad.append(f"{path.name}:{f.lineno} {f.name}: {total} parameters")
    assert not bad, "\n".join(bad)


def test_every_package_is_installed():
    """Every folder of pog with an ``__init__.py`` is listed in pyproject.toml (else a
    non-editable install lacks it), and the package says it is typed."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    listed = set(re.findall(r'"(pog(?:\.[a-z_]+)*)"', text))
    packages = {_module_name(p, POG, "pog") for p in POG.rglob("__init__.py")}
    assert packages <= listed, f"not in pyproject.toml: {sorted(packages - listed)}"
    assert (POG / "py.typed").exists()
    assert '"py.typed"' in text


# -- the public API refuses unknown options ----------------------------------------------------

def _public_callables():
    import pog
    for name in pog.__all__:
        obj = getattr(pog, name)
        if inspect.isclass(obj):
            if issubclass(obj, BaseException):
                continue
            yield f"{name}.__init__", obj.__init__
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and inspect.isfunction(member):
                    yield f"{name}.{attr}", member
        elif inspect.isfunction(obj):
            yield name, obj


def _takes_any_keyword(f) -> bool:
    try:
        sig = inspect.signature(f)
    except (TypeError, ValueError):
        return False
    return any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


#: public callables whose ``**`` collects names that are data, not options
# grid(R=[1, 2], C=[...]): the axes of a study; GearSet.declare(J_c=0.047, ...): parameters
KEYWORDS_ARE_DATA = {"grid", "GearSet.declare"}


def _compiled():
    import canned

    import pog
    return pog.compile_model(pog.derive(canned.rc_graph()), backend="numpy")


def _calls():
    """One call per public callable that takes ``**options``, with an unknown option."""
    import canned

    import pog
    graph = canned.two_inertia_shaft()
    model = pog.derive(graph)
    gs = pog.GearSet("ps")
    return {
        "Graph.draw": lambda: graph.draw(None, colour_scheme="x"),
        "Model.to_latex": lambda: model.to_latex(dense_limit_typo=3),
        "Model.to_json": lambda: model.to_json(indentation=2),
        "Model.to_text": lambda: model.to_text(widht=80),
        "Model.to_scipy": lambda: model.to_scipy(discrete=True),
        "GearSet.carrier": lambda: gs.carrier("c", 1.0, radious=0.1),
        "GearSet.sun": lambda: gs.sun("s", 1.0, radious=0.1),
        "GearSet.ring": lambda: gs.ring("r", 1.0, radious=0.1),
        "GearSet.planet": lambda: gs.planet("p", 1.0, carrier="c", radious=0.1),
        "GearSet.gear": lambda: gs.gear("g", 1.0, radious=0.1),
        "GearSet.reduced": lambda: gs.reduced(simplfy=True),
        "ClosedLoop.compile": lambda: pog.ClosedLoop(model).compile(backendd="c"),
        "Problem.replace": lambda: pog.Problem.build(_compiled(), (0, 1))
        .replace(rtoll=1e-3),
        "ModelCase.__init__": lambda: pog.ModelCase(_compiled(), (0, 1), {"v": "final:v"},
                                                    rtoll=1e-3),
    }


def test_every_option_taking_function_refuses_an_unknown_keyword():
    import pog

    calls = _calls()
    missing = [name for name, f in _public_callables()
               if _takes_any_keyword(f) and name not in calls and name not in KEYWORDS_ARE_DATA]
    assert not missing, f"public callables taking **options with no check here: {missing}"
    accepted, unnamed = [], []
    for name, call in calls.items():
        try:
            call()
        except (TypeError, pog.ModelError) as exc:
            # the error names the unknown keyword
            if not re.search(r"typo|indentation|widht|discrete|colour_scheme|radious|simplfy|"
                             r"backendd|rtoll", str(exc)):
                unnamed.append(f"{name}: {exc}")
        else:
            accepted.append(name)
    assert not accepted, f"accept an unknown keyword silently: {accepted}"
    assert not unnamed, "refuse an unknown keyword without naming it:\n" + "\n".join(unnamed)


def test_explicit_keywords_are_checked_by_python():
    """The others take no ``**``: Python itself refuses an unknown keyword."""
    for name, f in _public_callables():
        if _takes_any_keyword(f):
            continue
        sig = inspect.signature(f)
        with pytest.raises(TypeError):
            sig.bind_partial(no_such_option=1)


def test_simulate_refuses_bad_option_values_before_compiling():
    import canned

    import pog
    model = pog.derive(canned.rc_graph())
    for bad, where in (({"rtol": 0.0}, "rtol"), ({"rtol": float("nan")}, "rtol"),
                       ({"atol": -1.0}, "atol"), ({"dt_out": 0.0}, "dt_out"),
                       ({"max_steps": -5}, "max_steps"), ({"max_events": 0}, "max_events"),
                       ({"max_wall_time": -1.0}, "max_wall_time"),
                       ({"method": "Euler"}, "method"), ({"first_step": 0.0}, "first_step"),
                       ({"t_eval": [0.0, float("inf")]}, "t_eval")):
        with pytest.raises(pog.ModelError) as info:
            pog.simulate(model, (0.0, 1.0), backend="numpy", **bad)
        assert info.value.where == where, (bad, info.value)


def test_model_case_refuses_an_unknown_option_naming_the_closest():
    import pog
    with pytest.raises(pog.ModelError) as info:
        pog.ModelCase(_compiled(), (0, 1), {"v": "final:v"}, rtoll=1e-3)
    assert info.value.where == "rtoll" and "rtol" in str(info.value)


def test_no_name_is_both_a_module_and_what_its_package_exports():
    """``pog.simulate`` is a function, ``pog.simulation`` the package; no package exports a
    function or class under the name of one of its own modules (where ``import pog.x.y as m``
    would give the function, not the module)."""
    clashes = []
    for init in sorted(POG.rglob("__init__.py")):
        package = _module_name(init, POG, "pog")
        mod = importlib.import_module(package)
        children = {p.stem for p in init.parent.glob("*.py") if p.stem != "__init__"} | \
            {p.parent.name for p in init.parent.glob("*/__init__.py")}
        for name in set(getattr(mod, "__all__", [])) & children:
            if not inspect.ismodule(getattr(mod, name)):
                clashes.append(f"{package}.{name}")
    assert not clashes, clashes
