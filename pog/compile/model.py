"""The compiled model: numeric functions of ``(t, x, u, p, w)`` from the generated code,
for ``L(t) ẋ = r(t, x, u, p, w)``, ``y = h(t, x, u, p, w)``.

A :class:`CompiledModel` is built from a cache entry (metadata, Python source, C source):
it runs the generated Python (:mod:`pog.compile.numpy_backend`) and, with the C backend,
loads the compiled library (:mod:`pog.compile.c_backend`) whose kernels the solvers call.
It solves with ``L`` numerically (``ẋ = L⁻¹ r``: diagonal, sparse or dense LU) and gives
the ordering and band of the kernels' linear algebra (:mod:`pog.compile.sparsity`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..errors import ModelError, ParameterError
from ..names import suggest
from .c_backend import Kernel, address, load_kernel
from .cache import cache_dir, fall_back, library_path
from .numpy_backend import load_python, vectorised
from .sparsity import band_structure
from .spec import DiscreteEvent, DiscreteSchedule, SystemSpec

if TYPE_CHECKING:
    import scipy.sparse
    from numpy.typing import ArrayLike

__all__ = ["CompiledModel", "SPARSE_FROM"]

SPARSE_FROM = 120  # from this many states on, Jacobians and L solves are sparse


class CompiledModel:
    """A compiled model: numeric functions of ``(t, x, u, p, w)``.

    ``L(t) ẋ = r``: :meth:`rhs` gives ``ẋ`` (a numeric solve with ``L``), :meth:`jacobian`
    ``∂ẋ/∂x = L⁻¹ ∂r/∂x`` (dense, or ``scipy.sparse`` CSC for large models), :meth:`outputs`
    ``y``. Picklable: the generated sources travel with it, and the C library is reloaded
    from the cache (or rebuilt) in the receiving process.
    """

    def __init__(self, meta: dict, py_source: str, c_source: str | None, backend: str,
                 root: str):
        self.meta = meta
        self.py_source = py_source
        self.c_source = c_source
        self.backend = backend
        self.root = root
        self.cache_hit = False
        self.spec: SystemSpec | None = None
        self._setup()

    # -- pickling ----------------------------------------------------------------------
    def __getstate__(self):
        return dict(meta=self.meta, py_source=self.py_source, c_source=self.c_source,
                    backend=self.backend, root=self.root)

    def __setstate__(self, state):
        self.__init__(state["meta"], state["py_source"], state["c_source"], state["backend"],
                      state["root"])
        self.cache_hit = True

    def _setup(self) -> None:
        m = self.meta
        ns = load_python(self.py_source, m["name"], self.root)
        self._py = ns
        self.n = m["n"]
        self.state_names: list[str] = m["state_names"]
        self.input_names: list[str] = m["input_names"]
        self.output_names: list[str] = m["output_names"]
        self.parameter_names: list[str] = m["parameter_names"]
        self.runtime_names: list[str] = m["runtime_names"]
        self.power_names: list[str] = m["power_names"]
        self.power_kinds: list[str] = m["power_kinds"]
        self.energy_names: list[str] = m["energy_names"]
        self.event_names: list[str] = m["event_names"]
        self.time_varying: dict[str, tuple[int, int]] = {k: tuple(v) for k, v in
                                                         m["time_varying"].items()}
        self.block_states = {k: tuple(v) for k, v in m["block_states"].items()}
        d = m["discrete"]
        #: the control blocks' discrete events and schedules, and the discrete values at t0
        self.discrete_events: tuple[DiscreteEvent, ...] = tuple(
            DiscreteEvent.from_json(e) for e in d["discrete_events"])
        self.schedules: tuple[DiscreteSchedule, ...] = tuple(
            DiscreteSchedule.from_json(e) for e in d["schedules"])
        self.discrete_init: dict[int, float] = {int(k): float(v)
                                                for k, v in d["discrete_init"].items()}
        self._jr = np.asarray(m["jac_rows"], dtype=np.int32)
        self._jc = np.asarray(m["jac_cols"], dtype=np.int32)
        self._lr = np.asarray(m["L_rows"], dtype=np.int32)
        self._lc = np.asarray(m["L_cols"], dtype=np.int32)
        self.L_const = m["L_const"]
        self.L_diagonal = m["L_diagonal"]
        self.jac_const = m["jac_const"]
        self.sparse = self.n >= SPARSE_FROM
        self._rhs_py = ns["rhs"]
        self._jac_py = ns["jac"]
        self._L_py = ns["Lvals"]
        self._events_py = ns["events"]
        self.t_explicit = bool(m.get("t_explicit", True))
        #: the C library has ∂r/∂t, ∂L/∂t, ∂P/∂t (pog_dt) for the Rosenbrock stages
        self.dt_symbolic = bool(m.get("dt_symbolic", False))
        #: L reads t / these run-time values (None: unknown, an older cache entry)
        self.L_t = bool(m.get("L_t", True))
        self.L_runtime = m.get("L_runtime")
        self._band: dict | None = None
        #: the compiled C library as the solvers call it (None with the numpy backend)
        self.kernel: Kernel | None = None
        if self.backend == "c":
            self._load_c()
        self._L_cache: tuple | None = None

    def _load_c(self) -> None:
        """Load the C library from the cache, rebuilding it from :attr:`c_source` when it is
        not there (a new cache directory, another Python) or not the one recorded; in a
        private temporary cache when the cache folder cannot be used or written."""
        root = cache_dir(self.root)  # checked again: a pickled model may load elsewhere
        try:
            self.kernel = load_kernel(library_path(root, self.meta["key"]), self.c_source,
                                      self._lr, self._lc)
        except OSError as exc:  # the folder is full or went read-only since
            root = fall_back(root, f"cannot be written: {exc.strerror or exc}",
                             "free disk space, or set POG_CACHE_DIR to a writable folder")
            self.kernel = load_kernel(library_path(root, self.meta["key"]), self.c_source,
                                      self._lr, self._lc)
        self.root = str(root)

    # -- linear algebra of the compiled kernels ----------------------------------------------
    def band_structure(self) -> dict:
        """The ordering and band of the Newton / Rosenbrock matrix ``c L − ∂r/∂x`` used by the
        compiled kernels: a reverse Cuthill–McKee permutation when it narrows the band
        (a chain of stages becomes tridiagonal-like), else the natural order. Returns
        ``kl``, ``ku``, ``iperm`` (position of each state), ``jpos``/``lpos`` (band storage
        index of each Jacobian / ``L`` nonzero) and ``flops`` (≈ cost of one LU); and the
        same for ``L`` alone (``L_kl``, ``L_ku``, ``L_iperm``, ``L_lpos``), which the
        Rosenbrock kernel factorises at the stage times when ``L`` depends on ``t``: an
        energy matrix is mostly block diagonal, its own band much narrower than that of
        ``c L − ∂r/∂x``."""
        if self._band is None:
            self._band = band_structure(self.n, self._jr, self._jc, self._lr, self._lc)
        return self._band

    # -- parameters ---------------------------------------------------------------------
    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """The parameter vector ``p`` (order :attr:`parameter_names`) from the model's values,
        with ``overrides`` by name. Missing values raise :class:`~pog.errors.ParameterError`."""
        if not overrides:
            # the model's own values are checked once and kept (a run with them is common)
            # (kept with the values it was made of: a changed metadata list is new values)
            values = tuple(self.meta["parameter_defaults"])
            cached = self.__dict__.get("_default_p")
            if cached is None or cached[0] != values:
                cached = self.__dict__["_default_p"] = (values, self._parameter_vector({}))
            return cached[1].copy()
        return self._parameter_vector(dict(overrides))

    def _parameter_vector(self, overrides: dict[str, Any]) -> np.ndarray:
        names = self.parameter_names
        for k in overrides:
            if k not in names:
                if k in self.time_varying:
                    hint = f"{k!r} is time-varying: pass it in time_varying={{{k!r}: f}}"
                else:
                    hint = suggest(k, names, empty="the model has none")
                raise ParameterError(f"unknown parameter {k!r} for model "
                                     f"{self.meta['name']!r}", where=k, hint=hint)
        out = np.empty(len(names))
        missing = []
        for i, (k, v) in enumerate(zip(names, self.meta["parameter_defaults"])):
            v = overrides.get(k, v)
            if v is None:
                missing.append(k)
                continue
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"parameter {k!r}: value {v!r} is not a number",
                                     where=k) from None
            if not np.isfinite(out[i]):
                raise ParameterError(f"parameter {k!r}: value {v!r} is not finite", where=k)
        if missing:
            raise ParameterError(f"model {self.meta['name']!r}: parameters without a value: "
                                 f"{', '.join(missing)}", where=", ".join(missing),
                                 hint="pass params={name: value}")
        return out

    def runtime_vector(self) -> np.ndarray:
        return np.asarray(self.meta["runtime_defaults"], dtype=float)

    # -- numeric functions ----------------------------------------------------------------
    def residual(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                 w: ArrayLike = ()) -> np.ndarray:
        """``r = A x + B u + n`` (the right-hand side before the solve with ``L``)."""
        return self._rhs_py(t, x, u, p, w)

    def L(self, t: float, p: ArrayLike, w: ArrayLike = ()) -> np.ndarray | scipy.sparse.csc_matrix:
        """``L(t)`` as a dense array (sparse CSC for large models)."""
        vals = self._L_py(t, None, None, p, w)
        if self.sparse:
            import scipy.sparse as sps
            return sps.csc_matrix((vals, (self._lr, self._lc)), shape=(self.n, self.n))
        M = np.zeros((self.n, self.n))
        np.add.at(M, (self._lr, self._lc), vals)
        return M

    @property
    def L_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns (int32) of the nonzero entries of ``L``, in the order of the
        values the generated code returns."""
        return self._lr, self._lc

    @property
    def jacobian_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns (int32) of the nonzero entries of ``∂r/∂x``."""
        return self._jr, self._jc

    def factor_L(self, t: float, p: ArrayLike, w: ArrayLike = ()) -> tuple[str, Any]:
        """``L(t)`` factorised (diagonal, sparse or dense LU), for :meth:`solve`; computed
        once and kept when ``L`` is constant."""
        if self.L_const and self._L_cache is not None and self._L_cache[0] is p \
                and np.array_equal(self._L_cache[1], p):
            return self._L_cache[2]
        vals = np.asarray(self._L_py(t, None, None, p, w), dtype=float)
        if self.L_diagonal:
            d = np.empty(self.n)
            d[self._lr] = vals
            if np.any(d == 0) or not np.all(np.isfinite(d)):
                raise ModelError("energy matrix L is singular or not finite at t = "
                                 f"{t:g}", hint="check the parameter values (masses, "
                                                "inertias, compliances > 0)")
            inv = 1.0 / d
            solve: Any = ("diag", inv)
        elif self.sparse:
            import scipy.sparse as sps
            import scipy.sparse.linalg as spl
            M = sps.csc_matrix((vals, (self._lr, self._lc)), shape=(self.n, self.n))
            solve = ("splu", spl.splu(M))
        else:
            import scipy.linalg as sla
            M = np.zeros((self.n, self.n))
            np.add.at(M, (self._lr, self._lc), vals)
            solve = ("lu", sla.lu_factor(M))
        if self.L_const:
            self._L_cache = (p, np.array(p, copy=True), solve)
        return solve

    @staticmethod
    def solve(factor: tuple[str, Any], b: np.ndarray | scipy.sparse.spmatrix
              ) -> np.ndarray | scipy.sparse.spmatrix:
        """``M⁻¹ b`` for a factorisation ``factor`` of :meth:`factor_L` (or of a Newton
        matrix in the same form); ``b`` a vector, a dense or a sparse matrix."""
        kind, obj = factor
        if kind == "diag":
            if b.ndim == 1:
                return obj * b
            if hasattr(b, "multiply"):
                import scipy.sparse as sps
                return sps.diags(obj) @ b
            return obj[:, None] * b
        if kind == "splu":
            if hasattr(b, "toarray"):
                import scipy.sparse as sps
                return sps.csc_matrix(obj.solve(b.toarray()))
            return obj.solve(b)
        import scipy.linalg as sla
        return sla.lu_solve(obj, b)

    def rhs(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
            w: ArrayLike = ()) -> np.ndarray:
        """``ẋ = L(t)⁻¹ (A x + B u + n)``."""
        r = self._rhs_py(t, x, u, p, w)
        return self.solve(self.factor_L(t, p, w), r)

    def jacobian_residual(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                          w: ArrayLike = ()) -> np.ndarray | scipy.sparse.csc_matrix:
        """``∂r/∂x`` (dense, or CSC for large models)."""
        vals = self._jac_py(t, x, u, p, w)
        if self.sparse:
            import scipy.sparse as sps
            return sps.csc_matrix((vals, (self._jr, self._jc)), shape=(self.n, self.n))
        J = np.zeros((self.n, self.n))
        np.add.at(J, (self._jr, self._jc), vals)
        return J

    def jacobian(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                 w: ArrayLike = ()) -> np.ndarray | scipy.sparse.spmatrix:
        """Exact ``∂ẋ/∂x = L⁻¹ ∂r/∂x`` (``L`` does not depend on ``x``)."""
        return self.solve(self.factor_L(t, p, w), self.jacobian_residual(t, x, u, p, w))

    def events(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
               w: ArrayLike = ()) -> np.ndarray:
        """Values of the control blocks' zero-crossing functions."""
        return self._events_py(t, x, u, p, w)

    # vectorised post-processing: x is (n, N), u (m, N), w (nw, N), t (N,)
    def outputs(self, t: ArrayLike, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                w: ArrayLike = ()) -> np.ndarray:
        """``y = C x + D u + n_y`` (vectorised over columns of ``x``)."""
        return vectorised(self._py["outputs_v"], t, x, u, p, w)

    def powers(self, t: ArrayLike, x: ArrayLike, u: ArrayLike, p: ArrayLike,
               w: ArrayLike = ()) -> np.ndarray:
        """Power of every source, dissipative element and time-varying coefficient (W)."""
        return vectorised(self._py["powers_v"], t, x, u, p, w)

    def eval_many(self, which: int, t: np.ndarray, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                  w: np.ndarray) -> np.ndarray | None:
        """Outputs (0), powers (1) or energies (2) at the samples ``t`` (N,) in the compiled
        library (``x`` (n, N), ``u`` (m, N), ``w`` (nw, N)); ``None`` without it."""
        out = self.eval_all((which,), t, x, u, p, w)
        return None if out is None else out[0]

    def eval_all(self, which: Sequence[int], t: np.ndarray, x: np.ndarray, u: np.ndarray,
                 p: np.ndarray, w: np.ndarray) -> list[np.ndarray] | None:
        """:meth:`eval_many` of each of ``which`` on the same samples (their addresses are
        taken once); ``None`` without the compiled library."""
        if self.kernel is None:
            return None
        f = self.kernel.eval_many
        N = len(t)

        def arr(a):
            a = np.ascontiguousarray(a, dtype=float)
            if not a.size or not a.flags.writeable:
                a = a.copy() if a.size else np.zeros(1)
            return address(a), a

        (T, _t), (X, _x), (U, _u), (W, _w), (pv, _p) = arr(t), arr(x), arr(u), arr(w), arr(p)
        sizes = (len(self.output_names), len(self.power_names), len(self.energy_names))
        outs = []
        for k in which:
            out = np.empty((sizes[k], N))
            if sizes[k] and N:
                f(k, N, T, X, U, W, pv, address(out))
            outs.append(out)
        return outs

    def evaluate_many(self, which: int, t: np.ndarray, x: np.ndarray, u: np.ndarray,
                      p: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Outputs (0), powers (1) or energies (2) at the samples ``t``: in the compiled
        library when there is one (sample by sample, faster than the vectorised Python of a
        model full of Piecewise tables, which numpy.select evaluates branch by branch), else
        the vectorised Python."""
        return self.evaluate_all((which,), t, x, u, p, w)[0]

    def evaluate_all(self, which: Sequence[int], t: np.ndarray, x: np.ndarray, u: np.ndarray,
                     p: np.ndarray, w: np.ndarray) -> list[np.ndarray]:
        """:meth:`evaluate_many` of each of ``which`` (outputs 0, powers 1, energies 2) on
        the same samples, each ``(k, N)``."""
        out = self.eval_all(which, t, x, u, p, w)
        if out is not None:
            return out
        fns = (self.outputs, self.powers, self.energies)
        sizes = (len(self.output_names), len(self.power_names), len(self.energy_names))
        return [np.broadcast_to(fns[k](t, x, u, p, w), (sizes[k], len(t))) for k in which]

    def power_point(self, t: float, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                    w: ArrayLike = ()) -> np.ndarray:
        return self._py["powers"](t, x, u, p, w)

    def energies(self, t: ArrayLike, x: ArrayLike, u: ArrayLike, p: ArrayLike,
                 w: ArrayLike = ()) -> np.ndarray:
        """Stored energy of every store (J)."""
        return vectorised(self._py["energies_v"], t, x, u, p, w)

    def __repr__(self) -> str:
        return (f"CompiledModel({self.meta['name']!r}, {self.n} states, backend="
                f"{self.backend!r})")
