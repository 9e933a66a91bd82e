"""Sparsity of the kernels' linear algebra: the band ordering (reverse Cuthill–McKee), the
minimum-degree elimination order, the sparse LU plan, and the band structure of the
Newton / Rosenbrock matrix ``c L − ∂r/∂x`` and of ``L`` alone.

The kernels (``csrc/band_lu.h``, ``csrc/sparse_lu.h``) factorise in place in the layouts
these functions compute: the band storage of LAPACK's ``dgbtrf`` (entry ``(i, j)`` at
``j ld + kl + ku + i − j``, ``ld = 2 kl + ku + 1``) in a permuted order, whose LU costs
≈ ``n kl (kl + ku)`` flops, or a sparse LU with diagonal pivots when that is cheaper.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["band_order", "reverse_cuthill_mckee", "min_degree_order", "sparse_lu_plan", "band_structure",
           "SPARSE_LU_MAX_N"]

def reverse_cuthill_mckee(n: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The reverse Cuthill–McKee order of the symmetric pattern ``(rows, cols) ∪ (cols,
    rows)`` of an ``n × n`` matrix: a breadth-first search from a node of least degree
    (each component in turn), each node's unvisited neighbours appended in increasing
    degree, the whole reversed. The same order as ``scipy.sparse.csgraph``'s (the same
    degrees, a stored diagonal counting twice, the same seeds and ties), without its import:
    a third of a second of every process that runs a cached model."""
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    pairs = np.unique(np.concatenate([rows * n + cols, cols * n + rows]))
    pr, pc = np.divmod(pairs, n)  # the symmetric pattern, row by row, columns ascending
    degree = np.bincount(pr, minlength=n) + np.bincount(pr[pr == pc], minlength=n)
    start = np.searchsorted(pr, np.arange(n + 1))
    neighbours = [pc[start[i]:start[i + 1]].tolist() for i in range(n)]
    deg = degree.tolist()
    visited = [False] * n
    order: list[int] = []
    for seed in np.argsort(degree).tolist():
        if visited[seed]:
            continue
        visited[seed] = True
        order.append(seed)
        head = len(order) - 1
        while head < len(order):
            new = [j for j in neighbours[order[head]] if not visited[j]]
            for j in new:
                visited[j] = True
            order.extend(sorted(new, key=deg.__getitem__))  # stable: ties keep their order
            head += 1
        if len(order) == n:
            break
    return np.asarray(order[::-1], dtype=np.int64)


def band_order(n: int, r: np.ndarray, c: np.ndarray) -> tuple[int, int, np.ndarray]:
    """(kl, ku, iperm) of the pattern (r, c) plus the diagonal: a reverse Cuthill–McKee
    ordering when it narrows the band (LU cost ≈ n kl (kl + ku)), else the natural one."""
    rows = np.concatenate([r, np.arange(n)]).astype(np.int64)
    cols = np.concatenate([c, np.arange(n)]).astype(np.int64)

    def bands(iperm):
        d = iperm[rows] - iperm[cols]
        return int(max(d.max(), 0)), int(max((-d).max(), 0))

    best = np.arange(n)
    kl, ku = bands(best)
    if n > 2 and kl + ku > 0:
        perm = reverse_cuthill_mckee(n, rows, cols)
        iperm = np.empty(n, dtype=np.int64)
        iperm[perm] = np.arange(n)
        kl2, ku2 = bands(iperm)
        if kl2 * (kl2 + ku2) < kl * (kl + ku):
            best, kl, ku = iperm, kl2, ku2
    return kl, ku, best


SPARSE_LU_MAX_N = 400  # the elimination plan is built in Python: O(n²) sets


def min_degree_order(n: int, rows: np.ndarray, cols: np.ndarray) -> list[int]:
    """A minimum-degree elimination order of the symmetric pattern of (rows, cols)."""
    adj: list[set[int]] = [set() for _ in range(n)]
    for i, j in zip(rows.tolist(), cols.tolist()):
        if i != j:
            adj[i].add(j)
            adj[j].add(i)
    alive = set(range(n))
    order = []
    for _ in range(n):
        k = min(alive, key=lambda v: (len(adj[v]), v))
        nb = adj[k]
        for a in nb:
            adj[a] |= nb
            adj[a].discard(a)
            adj[a].discard(k)
        alive.discard(k)
        order.append(k)
        adj[k] = set()
    return order


def sparse_lu_plan(n: int, rows: np.ndarray, cols: np.ndarray, kl: int, ku: int,
                    jr: np.ndarray, jc: np.ndarray, lr: np.ndarray, lc: np.ndarray
                    ) -> dict[str, Any] | None:
    """The elimination plan of a sparse LU with diagonal pivots in a minimum-degree order
    (the kernels check the growth of each pivot's updates against their rows and fall back
    to the band LU with partial pivoting when it is too large: ``csrc/sparse_lu.h``),
    packed into one int32 array; ``None`` when it would not be cheaper than the band LU.
    Layout: a header of 12 offsets, then ``diag`` (n), ``lstart``/``ustart`` (n + 1),
    ``lrow``/``lpos``, ``ucol``/``upos``, ``upd`` (the update targets in loop order), the
    positions of the Jacobian and ``L`` nonzeros, and ``iperm``."""
    if n < 2 or n > SPARSE_LU_MAX_N:
        return None
    order = min_degree_order(n, rows, cols)
    iperm = np.empty(n, dtype=np.int64)
    iperm[order] = np.arange(n)
    pat: list[set[int]] = [set() for _ in range(n)]  # row i of the permuted matrix: its column indices
    for i, j in zip(iperm[rows].tolist(), iperm[cols].tolist()):
        pat[i].add(j)
    for i in range(n):
        pat[i].add(i)
    colpat: list[set[int]] = [set() for _ in range(n)]
    for i in range(n):
        for j in pat[i]:
            colpat[j].add(i)
    Lk, Uk = [], []
    ops = 0
    for k in range(n):
        below = sorted(i for i in colpat[k] if i > k)
        right = sorted(j for j in pat[k] if j > k)
        for i in below:
            for j in right:
                if j not in pat[i]:
                    pat[i].add(j)
                    colpat[j].add(i)
        Lk.append(below)
        Uk.append(right)
        ops += len(below) * (len(right) + 1)
    solve_ops = sum(len(b) + len(r) for b, r in zip(Lk, Uk))
    # a Rosenbrock step: one factorisation and six solves
    if ops + 6 * solve_ops >= 0.7 * n * (kl * (kl + ku) + 6 * (2 * kl + ku)):
        return None
    posmap: dict[tuple[int, int], int] = {}
    for i in range(n):
        for j in sorted(pat[i]):
            posmap[(i, j)] = len(posmap)
    diag = [posmap[(k, k)] for k in range(n)]
    lstart, lrow, lpos, ustart, ucol, upos, upd = [0], [], [], [0], [], [], []
    for k in range(n):
        for i in Lk[k]:
            lrow.append(i)
            lpos.append(posmap[(i, k)])
            for j in Uk[k]:
                upd.append(posmap[(i, j)])
        for j in Uk[k]:
            ucol.append(j)
            upos.append(posmap[(k, j)])
        lstart.append(len(lrow))
        ustart.append(len(ucol))
    jpos = [posmap[(int(iperm[i]), int(iperm[j]))] for i, j in zip(jr, jc)]
    Lpos = [posmap[(int(iperm[i]), int(iperm[j]))] for i, j in zip(lr, lc)]
    parts = [diag, lstart, lrow, lpos, ustart, ucol, upos, upd, jpos, Lpos,
             iperm.tolist()]
    head = [len(posmap)]
    off = 12
    for part in parts:
        head.append(off)
        off += len(part)
    flat = head + [v for part in parts for v in part]
    return dict(plan=np.ascontiguousarray(flat, dtype=np.int32), ops=ops,
                solve_ops=solve_ops, nv=len(posmap))



def _band_positions(r: np.ndarray, c: np.ndarray, order: np.ndarray, kl: int,
                    ku: int) -> np.ndarray:
    """The band storage index ``j ld + kv + i − j`` of each nonzero ``(r, c)`` in ``order``."""
    ld, kv = 2 * kl + ku + 1, kl + ku
    i, j = order[r], order[c]
    return np.ascontiguousarray(j * ld + kv + i - j, dtype=np.int32)


def band_structure(n: int, jr: np.ndarray, jc: np.ndarray, lr: np.ndarray,
                   lc: np.ndarray) -> dict:
    """The ordering and band of ``c L − ∂r/∂x`` for the Jacobian pattern ``(jr, jc)`` and the
    ``L`` pattern ``(lr, lc)``: ``kl``, ``ku``, ``iperm`` (position of each state),
    ``jpos``/``lpos`` (band storage index of each Jacobian / ``L`` nonzero), ``flops``
    (≈ cost of one LU); the same for ``L`` alone (``L_kl``, ``L_ku``, ``L_iperm``,
    ``L_lpos``); and ``sparse``, the sparse LU plan of ``c L − ∂r/∂x`` (an int32 array,
    ``[0]`` when the band LU is cheaper)."""
    kl, ku, best = band_order(n, np.concatenate([jr, lr]), np.concatenate([jc, lc]))
    klL, kuL, bestL = band_order(n, lr, lc)
    band = dict(kl=kl, ku=ku, iperm=np.ascontiguousarray(best, dtype=np.int32),
                jpos=_band_positions(jr, jc, best, kl, ku),
                lpos=_band_positions(lr, lc, best, kl, ku),
                flops=float(n) * (kl + 1) * (kl + ku + 1),
                L_kl=klL, L_ku=kuL,
                L_iperm=np.ascontiguousarray(bestL, dtype=np.int32),
                L_lpos=_band_positions(lr, lc, bestL, klL, kuL))
    rows = np.concatenate([jr, lr]).astype(np.int64)
    cols = np.concatenate([jc, lc]).astype(np.int64)
    plan = sparse_lu_plan(n, rows, cols, kl, ku, jr, jc, lr, lc)
    band["sparse"] = plan["plan"] if plan else np.zeros(1, dtype=np.int32)
    return band
