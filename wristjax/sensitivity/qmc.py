"""Scrambled Sobol' sequences (NumPy; the design of the Saltelli scheme, not a traced computation).

The digital construction of Bratley & Fox (1988) with the direction numbers of Joe & Kuo (2008,
``new-joe-kuo-6.21201``; the first 64 dimensions, in ``sobol_directions.txt``), points in Gray-code
order (the order SciPy's ``qmc.Sobol`` uses), and Owen-type scrambling by a random linear matrix
scramble plus a digital shift (Matoušek 1998): each scrambled sequence keeps the net property of
the unscrambled one (every elementary interval of volume 2^-m holds its share of the first 2^m
points) and is unbiased.  Written here because SciPy is only a test dependency of wristjax.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["MAX_DIM", "sobol_directions", "sobol_points"]

_BITS = 30


def _table():
    rows = []
    for line in (Path(__file__).with_name("sobol_directions.txt")).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            rows.append([int(x) for x in line.split()])
    return rows


_TABLE = _table()
#: the number of dimensions the embedded direction numbers cover
MAX_DIM = len(_TABLE)


def sobol_directions(d: int) -> np.ndarray:
    """(d, 30) direction numbers V[j, i] (integers scaled by 2^30) of the first d dimensions."""
    if not 1 <= d <= MAX_DIM:
        raise ValueError(f"d must lie in [1, {MAX_DIM}] (dimensions of the embedded direction numbers), got {d}")
    V = np.zeros((d, _BITS), dtype=np.int64)
    V[0] = 1 << np.arange(_BITS - 1, -1, -1)
    for j in range(1, d):
        poly, m = _TABLE[j][0], _TABLE[j][1:]
        s = poly.bit_length() - 1
        a = (poly >> 1) & ((1 << (s - 1)) - 1)
        for i in range(_BITS):
            if i < s:
                V[j, i] = m[i] << (_BITS - 1 - i)
                continue
            v = V[j, i - s] ^ (V[j, i - s] >> s)
            for k in range(1, s):
                if (a >> (s - 1 - k)) & 1:
                    v ^= V[j, i - k]
            V[j, i] = v
    return V


def _scramble(V, rng):
    """Linear matrix scramble: each dimension's generator matrix times a random unit lower-triangular one."""
    d = V.shape[0]
    bits = (V[:, :, None] >> np.arange(_BITS - 1, -1, -1)[None, None, :]) & 1  # (d, cols, rows), row 0 = MSB
    L = np.tril(rng.integers(0, 2, size=(d, _BITS, _BITS)), -1) + np.eye(_BITS, dtype=np.int64)[None]
    new_bits = np.einsum("drc,dic->dir", L, bits) % 2
    return (new_bits << np.arange(_BITS - 1, -1, -1)[None, None, :]).sum(-1)


def sobol_points(n: int, d: int, *, seed: int | None = None) -> np.ndarray:
    """The first ``n`` points of the ``d``-dimensional Sobol' sequence in [0, 1)^d, (n, d) float64.

    ``seed=None``: the unscrambled sequence (its first point is 0); an int: the scrambled sequence
    of that seed (linear matrix scramble + digital shift).  Use a power of two for ``n``.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    V = sobol_directions(d)
    shift = np.zeros(d, dtype=np.int64)
    if seed is not None:
        rng = np.random.default_rng(seed)
        V = _scramble(V, rng)
        shift = rng.integers(0, 1 << _BITS, size=d)
    if n > (1 << _BITS):
        raise ValueError(f"n must be at most 2^{_BITS}")
    idx = np.arange(n, dtype=np.int64)
    gray = idx ^ (idx >> 1)
    X = np.zeros((n, d), dtype=np.int64)
    for b in range(int(n - 1).bit_length()):
        on = ((gray >> b) & 1).astype(bool)
        X[on] ^= V[:, b]
    return (X ^ shift[None, :]) / float(1 << _BITS)
