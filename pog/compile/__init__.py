"""Numeric compilation: a POG model → generated code for its right-hand side and Jacobian.

For a model ``L(t) ẋ = A x + B u + n(t, x, u)``, ``y = C x + D u + n_y`` this package writes
code (from sympy, with common subexpressions eliminated by :func:`sympy.cse`) for

* the residual ``r(t, x, u, p, w) = A x + B u + n`` and its exact Jacobian ``∂r/∂x``
  (sparse pattern, values only),
* the nonzero entries of ``L(t, p, w)``, never inverted symbolically: ``ẋ = L⁻¹ r`` is a
  numeric solve that uses ``L``'s structure (diagonal, block diagonal, sparse),
* the outputs ``y``, the power of every source, dissipative element and time-varying
  coefficient (W), and the stored energy of every store (J), for the energy balance.

``p`` is the vector of constant parameters (order :attr:`CompiledModel.parameter_names`),
so new values need no recompilation; ``w`` holds what is supplied at run time besides the
inputs ``u``: time-varying parameters ``f(t)``, their time derivatives and the discrete
variables of control blocks (order :attr:`CompiledModel.runtime_names`).

Two backends produce the same functions: ``"numpy"`` (generated Python, works everywhere)
and ``"c"`` (generated C built by the system ``cc`` into a shared library loaded with
:mod:`ctypes`, with compiled integration kernels used by :mod:`pog.simulate`). Generated code
is cached by a hash of the model's structure in :func:`cache_dir`, so that a second run in
a new process skips the symbolic work and the C build; nothing from the cache is run
unless it is the file pog wrote (SHA-256), and a cache folder others could write is not
used (:mod:`~pog.compile.cache`).

Modules, one step each: :mod:`~pog.compile.spec` (the system to compile, its structure
key), :mod:`~pog.compile.codegen` (the generated Python and C), :mod:`~pog.compile.sources`
(the C kernels of ``csrc/`` and a model's complete C source), :mod:`~pog.compile.cache`,
:mod:`~pog.compile.numpy_backend` and :mod:`~pog.compile.c_backend` (running the generated
code), :mod:`~pog.compile.sparsity` (band and sparse LU orderings of the kernels),
:mod:`~pog.compile.model` (:class:`CompiledModel`), :mod:`~pog.compile.pipeline`
(:func:`compile_model`) and :mod:`~pog.compile.timefunc` (time-varying parameters given as
expressions of ``t``, compiled into the model).

The C kernels (band and sparse LU, the trapezoidal rule, Rodas4 with events and dense
output, the batch driver, the post-processing) are real C files in ``csrc/``, shipped as
package data; only the model functions and sizes are generated. The kernels are *pasted*
into each model's source at generation time, not included at build time (``-I``): they
read the model's sizes as compile-time constants, so each model is one translation unit
anyway; the source stored in the cache entry and carried by a pickled
:class:`CompiledModel` (``c_source``) is then complete, so that another process, another
cache directory or a later version of pog rebuilds exactly the library it was generated
for, with no include path and no risk of pairing a model with kernels of another version.
The structure key hashes the kernel files, so that an edited kernel is a new cache entry.
"""

from .c_backend import RODAS_CALLBACK, Kernel, address, find_c_compiler
from .cache import CompileWarning, cache_dir
from .codegen import CODEGEN_VERSION
from .model import CompiledModel
from .pipeline import compile_model
from .source import ModelSource
from .spec import DiscreteEvent, DiscreteSchedule, SystemSpec, spec_from_model
from .timefunc import compile_time_functions, with_time_functions

__all__ = ["compile_model", "CompiledModel", "ModelSource", "SystemSpec", "spec_from_model", "cache_dir",
           "CODEGEN_VERSION", "DiscreteEvent", "DiscreteSchedule", "Kernel", "RODAS_CALLBACK",
           "find_c_compiler", "CompileWarning", "with_time_functions", "address",
           "compile_time_functions"]
