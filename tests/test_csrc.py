"""The C kernel sources of ``pog/compile/csrc/``: each compiles on its own with the system
compiler and no warning, a generated model source is complete (no include path) and
compiles without warnings, a pickled model rebuilds its library from its source alone,
and the structure key follows the kernel files."""

from __future__ import annotations

import ctypes
import pickle
import re
import shutil
import subprocess

import numpy as np
import pytest

import pog
from pog.compile import compile_model, find_c_compiler, spec_from_model
from pog.compile import sources
from test_compile import coupled_model

CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found ($CC, cc or gcc)")

FLAGS = ["-std=c99", "-O2", "-Wall", "-Wpedantic", "-Werror"]
# the sizes a generated model source #defines before the kernels
STUB_SIZES = dict(POG_N=3, POG_M=1, POG_NNZ=5, POG_NL=3, POG_NY=2, POG_NPW=2, POG_NEN=1,
                  POG_NEV=1, POG_NW=2)
KERNEL_FILES = sorted(p.name for p in sources.CSRC.iterdir() if p.suffix in (".c", ".h"))


def _cc(args, cwd):
    proc = subprocess.run([CC, *args], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert proc.returncode == 0, proc.stderr


def test_the_kernel_files_are_there():
    assert {"pog_runtime.h", "pog_model.h", "band_lu.h", "sparse_lu.h", "linear.h",
            "trapezoidal.c", "rodas.h", "rodas.c", "rodas_batch.c",
            "eval_many.c"} <= set(KERNEL_FILES)
    for name in KERNEL_FILES:
        assert sources.read_source(name).startswith(f"/* {name} - "), \
            f"{name} starts with a header comment saying what it implements"


@needs_cc
@pytest.mark.parametrize("name", KERNEL_FILES)
def test_kernel_source_compiles_alone(name, tmp_path):
    # a small unit: the stub sizes, then the file. The headers hold static functions for
    # the kernels that include them, which a file alone does not all use: unused functions
    # are no warning here (the whole model source below is compiled with that warning on)
    (tmp_path / "stub_sizes.h").write_text(
        "".join(f"#define {k} {v}\n" for k, v in STUB_SIZES.items()))
    (tmp_path / "unit.c").write_text(f'#include "stub_sizes.h"\n#include "{name}"\n')
    _cc([*FLAGS, "-Wno-unused-function", "-I", str(sources.CSRC), "-c", "unit.c",
         "-o", "unit.o"], tmp_path)


@needs_cc
def test_a_model_source_is_complete_and_compiles_without_warnings(tmp_path):
    cm = compile_model(pog.derive(coupled_model()), backend="c", cache_dir=tmp_path / "cache")
    src = cm.c_source
    assert not re.search(r'^\s*#\s*include\s+"', src, re.MULTILINE), "no local include left"
    for name in sources.KERNELS:
        assert f"/* ---- pog/compile/csrc/{name} ---- */" in src
    (tmp_path / "model.c").write_text(src)
    _cc([*FLAGS, "-c", "model.c", "-o", "model.o"], tmp_path)


@needs_cc
def test_a_pickled_model_rebuilds_its_library_from_its_source(tmp_path):
    root = tmp_path / "cache"
    cm = compile_model(pog.derive(coupled_model()), backend="c", cache_dir=root)
    blob = pickle.dumps(cm)
    shutil.rmtree(root)  # neither the library nor any source left on disk
    cm2 = pickle.loads(blob)
    assert list(root.glob("*.so"))
    x = np.array([0.4, -0.2, 3.0, 0.7])
    u, w, p = np.array([1.5]), np.array([3.0, 0.1]), cm2.parameter_vector()
    out = np.empty(4)
    dp = ctypes.POINTER(ctypes.c_double)
    cm2.kernel.lib.pog_rhs(0.0, *(a.ctypes.data_as(dp) for a in (x, u, p, w, out)))
    np.testing.assert_allclose(out, cm2.residual(0.0, x, u, p, w), rtol=1e-14)


def test_the_structure_key_follows_the_kernel_files(tmp_path, monkeypatch):
    spec = spec_from_model(pog.derive(coupled_model()))
    key = spec.structure_key()
    copy = tmp_path / "csrc"
    shutil.copytree(sources.CSRC, copy)

    def key_with(csrc):
        monkeypatch.setattr(sources, "CSRC", csrc)
        sources.read_source.cache_clear()
        sources.kernel_digest.cache_clear()
        return spec.structure_key()

    try:
        assert key_with(copy) == key
        with open(copy / "band_lu.h", "a") as f:
            f.write("/* edited */\n")
        assert key_with(copy) != key
    finally:
        monkeypatch.undo()
        sources.read_source.cache_clear()
        sources.kernel_digest.cache_clear()
    assert spec.structure_key() == key
