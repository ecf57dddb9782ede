"""Bit-identity pins of the planning bookkeeping's shortcuts (each replaces a numpy expression whose
exact rounding the mission outputs depend on: these tests fail if a numpy or BLAS changes that)."""

import numpy as np
import pytest

from flightsim.planning import _linalg

RNG_SEED = 20240607


def _bits(a) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


def test_stacked_matvec_is_each_matvec():
    """MixtureObserver: ``U @ w`` of many estimates as one stacked product (a matrix-matrix product of
    all of them rounds differently)."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(3000):
        U = rng.normal(size=(2, 3)) * rng.uniform(0.1, 10.0)
        ws = [rng.normal(size=3) * rng.uniform(0.01, 10.0) for _ in range(int(rng.integers(1, 12)))]
        one = np.array([U @ w for w in ws])
        stacked = (U[None] @ np.array(ws)[:, :, None])[:, :, 0]
        assert _bits(one) == _bits(stacked)


def test_identity_less_gain_columns():
    """WindObserver: ``I - K [I_2 0]`` as the identity less ``K`` in its first two columns."""
    rng = np.random.default_rng(RNG_SEED + 1)
    eye = np.eye(5)
    for _ in range(3000):
        K = rng.normal(size=(5, 2)) * rng.uniform(1e-6, 10.0)
        K[rng.random(size=(5, 2)) < 0.1] = 0.0
        IK = eye.copy()
        IK[:, :2] -= K
        assert _bits(IK) == _bits(eye - K[:, :2] @ eye[:2])


@pytest.mark.parametrize("n", [2, 3])
def test_inv_is_numpy_inv(n):
    rng = np.random.default_rng(RNG_SEED + n)
    for _ in range(2000):
        A = rng.normal(size=(n, n))
        A = A @ A.T + rng.uniform(0.01, 10.0) * np.eye(n)
        assert _bits(_linalg.inv(A)) == _bits(np.linalg.inv(A))
        assert _bits(_linalg.det(A)) == _bits(np.linalg.det(A))
    M = rng.normal(size=(4, 10, 3, 3))
    M = M @ np.swapaxes(M, -1, -2) + np.eye(3)
    assert _bits(_linalg.inv(M)) == _bits(np.linalg.inv(M))
    assert _bits(_linalg.det(M)) == _bits(np.linalg.det(M))
