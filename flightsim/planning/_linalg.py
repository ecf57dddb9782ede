"""The LAPACK gufuncs behind ``np.linalg.inv`` and ``np.linalg.det``, called directly.

For the small float64 matrices of the planning bookkeeping (2 x 2, 3 x 3, stacks of them) the
wrappers' checks and error-state context cost more than the factorisation; the gufunc is the
same call, so the results are the same bits (``tests/test_tcu_fast.py``). Only for matrices
known to be invertible (shape matrices, covariances plus a positive definite term): a singular
one gives a warning and infinities or NaN rather than ``LinAlgError``.
"""

from __future__ import annotations

import numpy as np

try:
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover - a numpy without it
    _umath_linalg = None


def inv(a: np.ndarray) -> np.ndarray:
    """``np.linalg.inv`` of a float64 matrix (or stack) known to be invertible."""
    if _umath_linalg is None:  # pragma: no cover
        return np.linalg.inv(a)
    return _umath_linalg.inv(a, signature="d->d")


def det(a: np.ndarray) -> np.ndarray:
    """``np.linalg.det`` of a float64 matrix (or stack)."""
    if _umath_linalg is None:  # pragma: no cover
        return np.linalg.det(a)
    return _umath_linalg.det(a, signature="d->d")
