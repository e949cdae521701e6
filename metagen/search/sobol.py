"""A scrambled Sobol sequence in numpy, for the search's first sample.

scipy's ``qmc.Sobol`` is what the search used; importing ``scipy.stats`` for it took 1.1 s
here, a quarter of a `metagen design --verify none`. This is the same construction in a
few lines: Joe and Kuo's direction numbers (``new-joe-kuo-6.21201``, the set scipy ships;
:data:`DIRECTIONS` holds the first dimensions, as many as the search has variables), points
as the XOR of the direction numbers of their index's bits, scrambled by a random lower-
triangular linear matrix and a random digital shift (Matousek's "LMS + shift", as scipy's
default). Without the scrambling the points are scipy's unscrambled ones exactly
(``tests/test_sobol.py``); scrambled, every 2^m points keep the net's balance (each of the
2^m intervals of a variable's range holds one point), which is what a space-filling start
needs.
"""

from __future__ import annotations

import numpy as np

BITS = 32
# dimension 2 on: (degree s of the primitive polynomial, its inner coefficients a as an
# integer, the initial m_1 .. m_s); dimension 1 is the van der Corput sequence
DIRECTIONS = (
    (1, 0, (1,)),
    (2, 1, (1, 3)),
    (3, 1, (1, 3, 1)),
    (3, 2, (1, 1, 1)),
    (4, 1, (1, 1, 3, 3)),
    (4, 4, (1, 3, 5, 13)),
    (5, 2, (1, 1, 5, 5, 17)),
)
MAX_DIM = len(DIRECTIONS) + 1


def direction_numbers(d: int) -> np.ndarray:
    """(d, BITS) uint64: v[j, k] is dimension j's k-th direction number, scaled by 2^BITS."""
    if not 1 <= d <= MAX_DIM:
        raise ValueError(f"a Sobol sequence of {d} dimensions: this one has 1 to {MAX_DIM}")
    v = np.zeros((d, BITS), dtype=np.uint64)
    v[0] = [1 << (BITS - 1 - k) for k in range(BITS)]
    for j in range(1, d):
        s, a, m0 = DIRECTIONS[j - 1]
        m = list(m0)
        for k in range(s, BITS):
            new = m[k - s] ^ (m[k - s] << s)
            for i in range(1, s):
                if (a >> (s - 1 - i)) & 1:
                    new ^= m[k - i] << i
            m.append(new)
        v[j] = [m[k] << (BITS - 1 - k) for k in range(BITS)]
    return v


def _scramble(v: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each dimension's direction numbers times a random lower-triangular binary matrix with
    a unit diagonal (over GF(2), on the bits from the most significant), and a random shift."""
    d = v.shape[0]
    lower = np.tril(rng.integers(0, 2, size=(d, BITS, BITS), dtype=np.uint64), -1)
    lower[:, np.arange(BITS), np.arange(BITS)] = 1
    weights = np.array([1 << (BITS - 1 - b) for b in range(BITS)], dtype=np.uint64)
    # bits[j, k, b]: bit b (the most significant first) of v[j, k]; the scrambled bit c is
    # the parity of sum_b L[j, c, b] bits[j, k, b]
    bits = (v[:, :, None] >> np.arange(BITS - 1, -1, -1, dtype=np.uint64)) & np.uint64(1)
    flipped = np.einsum("jcb,jkb->jkc", lower, bits) & np.uint64(1)
    scrambled = (flipped * weights).sum(axis=2, dtype=np.uint64)
    shift = rng.integers(0, 1 << BITS, size=d, dtype=np.uint64)
    return scrambled, shift


def sobol(n: int, d: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """(n, d) points in [0, 1): the first n of the sequence (in index order, so every 2^m
    of them from the start form a net), scrambled with ``rng`` (None: unscrambled)."""
    v = direction_numbers(d)
    shift = np.zeros(d, dtype=np.uint64)
    if rng is not None:
        v, shift = _scramble(v, rng)
    idx = np.arange(n, dtype=np.uint64)
    x = np.broadcast_to(shift, (n, d)).copy()
    for k in range(max(1, int(n - 1).bit_length())):
        on = ((idx >> np.uint64(k)) & np.uint64(1)).astype(bool)
        x[on] ^= v[:, k]
    return x.astype(np.float64) / float(1 << BITS)
