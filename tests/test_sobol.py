"""The search's Sobol sequence: scipy's points unscrambled, a net's balance scrambled."""

import numpy as np
import pytest
from scipy.stats import qmc

from metagen.search.sobol import MAX_DIM, sobol


@pytest.mark.parametrize("d", range(1, MAX_DIM + 1))
def test_unscrambled_it_is_scipys_sequence(d):
    for m in (1, 5, 11):
        ours = sobol(2**m, d)
        theirs = qmc.Sobol(d, scramble=False).random(2**m)
        # scipy walks the points in Gray-code order, this in index order: the same 2^m points
        assert np.array_equal(np.unique(ours, axis=0), np.unique(theirs, axis=0))


def _worst_square(x: np.ndarray, j: int, k: int, m: int) -> int:
    """The most points of the first 4^m in one of the 4^m squares of side 2^-m of (j, k)."""
    pts = x[: 4**m]
    cell = (pts[:, j] * 2**m).astype(int) * 2**m + (pts[:, k] * 2**m).astype(int)
    return int(np.bincount(cell, minlength=4**m).max())


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_scrambled_every_prefix_of_2_to_the_m_is_balanced(seed):
    d = MAX_DIM
    x = sobol(4096, d, np.random.default_rng(seed))
    assert x.shape == (4096, d) and x.min() >= 0.0 and x.max() < 1.0
    for m in range(1, 13):
        cells = (x[: 2**m] * 2**m).astype(int)
        for j in range(d):  # one point in each of the 2^m intervals of every variable
            assert np.array_equal(np.sort(cells[:, j]), np.arange(2**m))
    # the scrambling keeps each pair's net quality (how unevenly the squares fill)
    plain = sobol(4096, d)
    for m in (2, 3, 5):
        for j in range(d):
            for k in range(j + 1, d):
                assert _worst_square(x, j, k, m) == _worst_square(plain, j, k, m)


def test_the_scrambling_depends_on_the_seed_only():
    a = sobol(100, 4, np.random.default_rng(3))
    assert np.array_equal(a, sobol(100, 4, np.random.default_rng(3)))
    assert not np.array_equal(a, sobol(100, 4, np.random.default_rng(4)))
    with pytest.raises(ValueError, match="dimensions"):
        sobol(8, MAX_DIM + 1)
