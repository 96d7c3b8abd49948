"""numpy's solve and clip for the tiny systems of the inner loops (IK's 6x6, the glove fit's 9x9),
without the wrappers' per-call checks, which cost more than the algebra: the same LAPACK gufunc and
the same clip ufunc, so the same bits."""
from __future__ import annotations

import numpy as np

try:
    from numpy.linalg._umath_linalg import solve1 as _solve1
except ImportError:  # pragma: no cover - numpy without the private module
    def _solve1(A, b, signature=None):
        return np.linalg.solve(A, b)

try:  # the ufunc np.clip calls (numpy >= 2 keeps it in numpy._core)
    from numpy._core.umath import clip
except ImportError:  # pragma: no cover
    clip = np.clip


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.linalg.solve(A, b) of a square float64 A and a vector b; a singular A goes through
    np.linalg.solve, which raises."""
    x = _solve1(A, b, signature="dd->d")
    if not np.isfinite(x).all():
        return np.linalg.solve(A, b)
    return x


def absmax(x: np.ndarray) -> float:
    return float(np.maximum.reduce(np.abs(x)))
