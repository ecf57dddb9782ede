"""Ellipsoid geometry against independent computations, away from the origin and for non-spheres."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from flightsim.geometry.ellipsoid import (
    Body,
    Ellipsoid,
    body_clearance,
    body_intersects,
    clearance,
    closest_point,
    intersects,
    rotation,
    touch_scale,
)


def _random_pair(rng, scale_m=150.0):
    e1 = Ellipsoid(rng.uniform(5.0, 100.0, 3), rng.uniform(-math.pi, math.pi, 3))
    e2 = Ellipsoid(rng.uniform(5.0, 100.0, 3), rng.uniform(-math.pi, math.pi, 3))
    c1 = rng.uniform(-2e4, 2e4, 3)
    return c1, e1.shape(), c1 + rng.normal(0.0, scale_m, 3), e2.shape()


def _distance_by_optimizer(c1, Q1, c2, Q2) -> float:
    """Shortest distance between two ellipsoids by SLSQP over both points (independent of the code)."""
    Q1i, Q2i = np.linalg.inv(Q1), np.linalg.inv(Q2)
    cons = [{"type": "ineq", "fun": lambda v: 1.0 - (v[:3] - c1) @ Q1i @ (v[:3] - c1)},
            {"type": "ineq", "fun": lambda v: 1.0 - (v[3:] - c2) @ Q2i @ (v[3:] - c2)}]
    best = math.inf
    for x0 in (np.r_[c1, c2], np.r_[0.7 * c1 + 0.3 * c2, 0.3 * c1 + 0.7 * c2]):
        r = minimize(lambda v: float(np.sum((v[:3] - v[3:]) ** 2)), x0, constraints=cons, method="SLSQP",
                     options={"ftol": 1e-14, "maxiter": 500})
        best = min(best, math.sqrt(r.fun))
    return best


def test_clearance_of_disjoint_ellipsoids_equals_the_optimizers_distance():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(60):
        c1, Q1, c2, Q2 = _random_pair(rng)
        cl = clearance(c1, Q1, c2, Q2)
        if cl <= 0.5:
            continue
        assert cl == pytest.approx(_distance_by_optimizer(c1, Q1, c2, Q2), rel=1e-4, abs=1e-3)
        checked += 1
    assert checked >= 20


def _common_scale_by_optimizer(c1, Q1, c2, Q2) -> float:
    """min over points v of max_k (v - c_k)^T Q_k^-1 (v - c_k): <= 1 iff the ellipsoids share a point."""
    Q1i, Q2i = np.linalg.inv(Q1), np.linalg.inv(Q2)
    cons = [{"type": "ineq", "fun": lambda v: v[3] - (v[:3] - c1) @ Q1i @ (v[:3] - c1)},
            {"type": "ineq", "fun": lambda v: v[3] - (v[:3] - c2) @ Q2i @ (v[:3] - c2)}]
    m = 0.5 * (c1 + c2)
    x0 = np.r_[m, 1.0 + max((m - c1) @ Q1i @ (m - c1), (m - c2) @ Q2i @ (m - c2))]
    r = minimize(lambda v: v[3], x0, constraints=cons, method="SLSQP", options={"ftol": 1e-12, "maxiter": 1000})
    return float(r.fun)


def test_intersection_agrees_with_an_optimizers_common_point_and_the_sign_of_clearance():
    rng = np.random.default_rng(5)
    for _ in range(150):
        c1, Q1, c2, Q2 = _random_pair(rng, scale_m=80.0)
        touching = intersects(c1, Q1, c2, Q2)
        cl = clearance(c1, Q1, c2, Q2)
        scale = _common_scale_by_optimizer(c1, Q1, c2, Q2)
        if abs(scale - 1.0) > 1e-4:  # away from grazing contact, where either answer is right
            assert touching == (scale < 1.0)
        assert touching == (cl <= 0.0) or abs(cl) < 1e-3
        b1, b2 = Body.of(Q1), Body.of(Q2)
        assert body_intersects(c1, b1, c2, b2) == touching
        assert body_clearance(c1, b1, c2, b2) == pytest.approx(cl, abs=1e-9)
        # the touching scale is the square root of the optimizer's common scale along scaled ellipsoids
        assert touch_scale(c1, Q1, c2, Q2) == pytest.approx(math.sqrt(scale), rel=1e-3)


def test_closest_point_satisfies_the_optimality_conditions():
    rng = np.random.default_rng(2)
    for _ in range(100):
        e = Ellipsoid(rng.uniform(1.0, 300.0, 3), rng.uniform(-3.0, 3.0, 3))
        Q, c = e.shape(), rng.uniform(-1e4, 1e4, 3)
        p = c + rng.normal(0.0, 500.0, 3)
        x = closest_point(c, Q, p)
        g = np.linalg.solve(Q, x - c)
        if (p - c) @ np.linalg.solve(Q, p - c) <= 1.0:
            assert np.array_equal(x, p)
            continue
        assert (x - c) @ g == pytest.approx(1.0, abs=1e-9)  # on the surface
        # p - x along the outward normal Q^-1 (x - c)
        n = g / np.linalg.norm(g)
        assert np.linalg.norm(np.cross(p - x, n)) <= 1e-6 * max(1.0, np.linalg.norm(p - x))
        assert (p - x) @ n > 0


def test_tests_are_translation_and_rotation_invariant():
    rng = np.random.default_rng(9)
    for _ in range(40):
        c1, Q1, c2, Q2 = _random_pair(rng, scale_m=120.0)
        shift = rng.uniform(-5e4, 5e4, 3)
        R = rotation(rng.uniform(-math.pi, math.pi, 3))
        cl = clearance(c1, Q1, c2, Q2)
        assert clearance(c1 + shift, Q1, c2 + shift, Q2) == pytest.approx(cl, rel=1e-7, abs=1e-6)
        assert clearance(R @ c1, R @ Q1 @ R.T, R @ c2, R @ Q2 @ R.T) == pytest.approx(cl, rel=1e-7, abs=1e-6)
        assert touch_scale(R @ c1 + shift, R @ Q1 @ R.T, R @ c2 + shift, R @ Q2 @ R.T) == pytest.approx(
            touch_scale(c1, Q1, c2, Q2), rel=1e-7)


def test_a_turned_ellipsoid_beside_a_sphere_has_its_exact_contact_distance():
    # A 60 x 10 x 10 m safety ellipsoid heading east touches a 300 m sphere east of it at 360 m,
    # north of it at 310 m.
    safety = Ellipsoid(np.array([60.0, 10.0, 10.0]))
    Qs = np.eye(3) * 300.0**2
    east = safety.shape(yaw_offset_rad=math.pi / 2)
    assert clearance([0, 0, 0], east, [0, 400.0, 0], Qs) == pytest.approx(40.0, abs=1e-6)
    assert clearance([0, 0, 0], east, [400.0, 0, 0], Qs) == pytest.approx(90.0, abs=1e-6)
    assert touch_scale([0, 0, 0], east, [0, 360.0, 0], Qs) == pytest.approx(1.0, abs=1e-6)


def test_separation_bounds_of_all_pairs_are_separation_bound_bit_for_bit():
    # The compiled all-pairs bound must give the numbers of the numpy one on gathered pairs, to the
    # last bit (the mission picks the pairs that need an exact clearance by it): random shapes and
    # scales, coincident centres, degenerate and non-finite shapes.
    from flightsim.geometry.ellipsoid import separation_bound, separation_bounds

    rng = np.random.default_rng(11)
    for k in range(150):
        n, m = rng.integers(1, 9), rng.integers(1, 17)
        c1 = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-1, 4)
        c2 = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-1, 4)
        A, B = rng.normal(size=(n, 3, 3)), rng.normal(size=(m, 3, 3))
        Q1 = A @ A.transpose(0, 2, 1) * 10.0 ** rng.uniform(0, 4)
        Q2 = B @ B.transpose(0, 2, 1) * 10.0 ** rng.uniform(0, 4)
        if k % 10 == 0:
            c2[0] = c1[0]  # coincident centres: -inf
            Q2[-1] = np.diag([1.0, 0.0, -1e-12])  # degenerate, slightly negative
            Q1[0, 0, 0] = np.nan
        ii, jj = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(m), indexing="ij"))
        ref = separation_bound(c1[ii], Q1[ii], c2[jj], Q2[jj]).reshape(n, m)
        got = separation_bounds(c1, Q1, c2, Q2)
        assert got.tobytes() == ref.tobytes()


def test_centre_distances_are_numpys_bit_for_bit():
    # The mission's instant distances and gaps, compiled: the numbers of numpy's broadcast
    # expression to the last bit, far and near, with NaN and inf positions among them.
    from flightsim.geometry import _kernels as gk

    rng = np.random.default_rng(5)
    for k in range(100):
        n, m = rng.integers(1, 7), rng.integers(0, 12)
        pu = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-2, 5)
        po = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-2, 5)
        if k % 9 == 0 and m:
            po[0, 1] = np.nan
            pu[-1, 2] = np.inf
        ru, ro = rng.uniform(1, 50, n), rng.uniform(1, 90, m)
        P = np.concatenate((pu, po))
        with np.errstate(invalid="ignore"):  # inf - inf among the cases
            ref = np.sqrt(((pu[:, None, :] - P[None, :, :]) ** 2).sum(axis=2))
        d, gap = np.empty((n, n + m)), np.empty((n, m))
        gk.centre_distances(pu, P, ru, ro, d, gap)
        assert d.tobytes() == ref.tobytes()
        assert gap.tobytes() == (ref[:, n:] - ru[:, None] - ro[None, :]).tobytes()
