"""The band ordering of the kernels' linear algebra (``pog.compile.sparsity``).

The reverse Cuthill–McKee order is pog's own (scipy's import cost a third of a second of
every process running a cached model); it must be scipy's order exactly, so that the band,
and with it every trajectory's rounding, stays what it was.
"""

import numpy as np
import pytest

from pog.compile.sparsity import band_order, reverse_cuthill_mckee

sps = pytest.importorskip("scipy.sparse")
csgraph = pytest.importorskip("scipy.sparse.csgraph")


def _scipy_rcm(n, rows, cols):
    P = sps.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return np.asarray(csgraph.reverse_cuthill_mckee((P + P.T).tocsr(), symmetric_mode=True))


@pytest.mark.parametrize("seed", range(4))
def test_rcm_is_scipys_order(seed):
    rng = np.random.default_rng(seed)
    for _ in range(150):
        n = int(rng.integers(1, 50))
        m = int(rng.integers(0, 3 * n + 1))
        rows, cols = rng.integers(0, n, m), rng.integers(0, n, m)
        if rng.random() < 0.5:  # with the diagonal, as band_order passes it
            rows = np.concatenate([rows, np.arange(n)])
            cols = np.concatenate([cols, np.arange(n)])
        assert np.array_equal(reverse_cuthill_mckee(n, rows, cols), _scipy_rcm(n, rows, cols))


def test_rcm_narrows_a_shuffled_chain():
    """A tridiagonal chain numbered at random has a wide band; its RCM order is a chain
    again (kl = ku = 1), and the order is a permutation."""
    n = 40
    label = np.random.default_rng(7).permutation(n)
    rows = np.concatenate([label[:-1], label[1:]])
    cols = np.concatenate([label[1:], label[:-1]])
    perm = reverse_cuthill_mckee(n, rows, cols)
    assert sorted(perm.tolist()) == list(range(n))
    kl, ku, _ = band_order(n, rows, cols)
    assert (kl, ku) == (1, 1)
