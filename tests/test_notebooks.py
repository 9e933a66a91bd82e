"""The notebooks of docs/notebooks run top to bottom, and are stored without outputs.

Each runs in a fresh kernel (nbclient, ipykernel) in a temporary folder, with this checkout
first on the path; a cell that raises fails the test (the notebooks assert what they
claim). The wheel loader's notebook costs most: its compiles are cache hits after the first
run of the suite (the cache is shared)."""

from __future__ import annotations

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "docs" / "notebooks").glob("*.ipynb"))


def _read(path):
    nbformat = pytest.importorskip("nbformat")
    return nbformat.read(path, as_version=4)


def test_there_are_the_three_notebooks_and_the_readme_links_them():
    names = {p.stem for p in NOTEBOOKS}
    assert {"first_model", "stiff_gear_train", "wheel_loader"} <= names
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for p in NOTEBOOKS:
        assert f"docs/notebooks/{p.name}" in readme, p.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nb = _read(path)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} hold outputs (clear them before committing)"


def execute(path: pathlib.Path, cwd: pathlib.Path, timeout: int = 600):
    """``path`` executed in a new kernel in ``cwd``; returns the notebook with outputs."""
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = _read(path)
    paths = [str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")]
    # the kernel's own backend (the suite may run with MPLBACKEND=Agg, which shows nothing)
    env = {"PYTHONPATH": os.pathsep.join(p for p in paths if p), "POG_QUIET": "1",
           "MPLBACKEND": "module://matplotlib_inline.backend_inline"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the kernel is a child process: it inherits these
    try:
        client = nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                                         resources={"metadata": {"path": str(cwd)}})
        client.execute()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return nb


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    nb = execute(path, tmp_path)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    # what the notebooks are for: the rich views and the plots show
    kinds = {k for o in outputs for k in o.get("data", {})}
    assert "image/png" in kinds, f"{path.name} shows no plot"
    if path.stem == "first_model":
        assert {"image/svg+xml", "text/latex", "text/html"} <= kinds, kinds
