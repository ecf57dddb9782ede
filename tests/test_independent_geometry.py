"""Ellipsoids against hand-worked facts and independent computations: the rotation convention,
shapes turned with a heading, Minkowski outer bounds of non-spheres (support functions),
random centres and shapes under translation and rotation, bounds against exact clearances."""

import math

import numpy as np
import pytest

from flightsim.geometry.ellipsoid import (
    Body,
    Ellipsoid,
    body_clearance,
    body_intersects,
    clearance,
    closest_point,
    intersects,
    minkowski_outer,
    rotation,
    separation_bound,
    touch_scale,
)
from flightsim.planning.tcu import enlarged


def support(Q, u):
    """Support function of the centred ellipsoid ``Q`` in direction ``u`` (unit)."""
    return math.sqrt(float(u @ Q @ u))


def random_shape(rng):
    return Ellipsoid(rng.uniform(3.0, 120.0, 3), rng.uniform(-math.pi, math.pi, 3))


def unit(rng, n=None):
    v = rng.normal(size=(3,) if n is None else (n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_rotation_is_the_aerospace_zyx_sequence_in_ned():
    # yaw: the body x axis (the nose) points along the heading, north = 0, east = pi/2
    for psi in (0.0, 0.3, math.pi / 2, -2.0):
        np.testing.assert_allclose(rotation([0, 0, psi]) @ [1, 0, 0], [math.cos(psi), math.sin(psi), 0], atol=1e-15)
    # pitch up: the nose rises, i.e. goes to negative z (down is positive)
    th = 0.4
    np.testing.assert_allclose(rotation([0, th, 0]) @ [1, 0, 0], [math.cos(th), 0, -math.sin(th)], atol=1e-15)
    # roll right: the right wing (body y) goes down
    ph = 0.5
    np.testing.assert_allclose(rotation([ph, 0, 0]) @ [0, 1, 0], [0, math.cos(ph), math.sin(ph)], atol=1e-15)
    # the sequence: R = Rz(psi) Ry(theta) Rx(phi)
    rng = np.random.default_rng(0)
    for _ in range(10):
        ph, th, ps = rng.uniform(-math.pi, math.pi, 3)
        Rx = np.array([[1, 0, 0], [0, math.cos(ph), -math.sin(ph)], [0, math.sin(ph), math.cos(ph)]])
        Ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
        Rz = np.array([[math.cos(ps), -math.sin(ps), 0], [math.sin(ps), math.cos(ps), 0], [0, 0, 1]])
        np.testing.assert_allclose(rotation([ph, th, ps]), Rz @ Ry @ Rx, atol=1e-14)


def test_shape_has_the_semi_axes_along_the_turned_body_axes():
    rng = np.random.default_rng(1)
    for _ in range(20):
        e = random_shape(rng)
        yaw = rng.uniform(-math.pi, math.pi)
        Q = e.shape(yaw_offset_rad=yaw)
        R = rotation(np.asarray(e.euler_rad) + [0, 0, yaw])
        for i in range(3):  # each turned body axis is an eigenvector, with the squared semi-axis
            np.testing.assert_allclose(Q @ R[:, i], e.semi_axes_m[i] ** 2 * R[:, i], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(Q, Q.T, atol=1e-9)
        assert e.radii == (pytest.approx(min(e.semi_axes_m)), pytest.approx(max(e.semi_axes_m)))
        c = rng.uniform(-1e4, 1e4, 3)
        # the end of each semi-axis is on the surface: just inside, and just outside past it
        for i in range(3):
            tip = c + R[:, i] * e.semi_axes_m[i]
            assert e.contains(c, c + (tip - c) * 0.999, yaw)
            assert not e.contains(c, c + (tip - c) * 1.001, yaw)
    # a 60 x 10 x 10 m ellipsoid turned to the east is long east-west
    Q = Ellipsoid(np.array([60.0, 10.0, 10.0])).shape(math.pi / 2)
    np.testing.assert_allclose(np.diag(Q), [100.0, 3600.0, 100.0], atol=1e-9)
    assert Ellipsoid.sphere(7.0).is_sphere and not Ellipsoid(np.array([7.0, 7.0, 7.5])).is_sphere


def test_minkowski_outer_of_non_spheres_holds_the_sum_and_is_trace_minimal():
    rng = np.random.default_rng(2)
    for _ in range(30):
        Q1, Q2 = random_shape(rng).shape(), random_shape(rng).shape()
        Q = minkowski_outer(Q1, Q2)
        # the Minkowski sum's support is the sum of the supports: an outer bound has at least that
        for u in unit(rng, 200):
            assert support(Q, u) >= support(Q1, u) + support(Q2, u) - 1e-9
        # (1 + 1/p) Q1 + (1 + p) Q2: its trace is smallest at the p it took
        p = math.sqrt(np.trace(Q1) / np.trace(Q2))
        np.testing.assert_allclose(Q, (1 + 1 / p) * Q1 + (1 + p) * Q2, rtol=1e-12)
        for f in (0.8, 1.25):
            assert np.trace(Q) < np.trace((1 + 1 / (f * p)) * Q1 + (1 + f * p) * Q2)
        # symmetric in its arguments
        np.testing.assert_allclose(minkowski_outer(Q2, Q1), Q, rtol=1e-12)


def test_enlargement_along_a_direction_is_exact_contact_there_and_outside_elsewhere():
    rng = np.random.default_rng(3)
    for _ in range(30):
        Q1, Q2 = random_shape(rng).shape(), random_shape(rng).shape()
        ls = unit(rng, 4) * rng.uniform(1.0, 500.0, (4, 1))
        E = enlarged(Q1, Q2, ls)
        assert E.shape == (4, 3, 3)
        for Ek, lk in zip(E, ls):
            u = lk / np.linalg.norm(lk)
            assert support(Ek, u) == pytest.approx(support(Q1, u) + support(Q2, u), rel=1e-9)
            for v in unit(rng, 100):
                assert support(Ek, v) >= support(Q1, v) + support(Q2, v) - 1e-9
    # no direction: the trace-minimal bound
    Q1, Q2 = random_shape(rng).shape(), random_shape(rng).shape()
    np.testing.assert_allclose(enlarged(Q1, Q2), minkowski_outer(Q1, Q2), rtol=1e-12)
    # spheres: radius r1 + r2 whatever the direction
    np.testing.assert_allclose(enlarged(np.eye(3) * 9.0, np.eye(3) * 16.0, [[1.0, 2.0, 3.0]])[0], np.eye(3) * 49.0)


def test_random_pairs_keep_their_clearance_and_contact_under_translation_and_rotation():
    rng = np.random.default_rng(4)
    for _ in range(40):
        e1, e2 = random_shape(rng), random_shape(rng)
        Q1, Q2 = e1.shape(), e2.shape()
        c1 = rng.uniform(-3e4, 3e4, 3)
        c2 = c1 + unit(rng) * rng.uniform(0.0, 300.0)
        cl = clearance(c1, Q1, c2, Q2)
        hit = intersects(c1, Q1, c2, Q2)
        alpha = touch_scale(c1, Q1, c2, Q2)
        assert hit == (cl <= 1e-9) == (alpha <= 1.0)
        # scaled by alpha about their centres they just touch
        if alpha > 0:
            assert clearance(c1, Q1 * (0.995 * alpha) ** 2, c2, Q2 * (0.995 * alpha) ** 2) > 0
            assert clearance(c1, Q1 * (1.005 * alpha) ** 2, c2, Q2 * (1.005 * alpha) ** 2) < 0
        # the same pair moved, and turned about any point
        shift = rng.uniform(-5e4, 5e4, 3)
        R = rotation(rng.uniform(-math.pi, math.pi, 3))
        k1, k2 = R @ c1 + shift, R @ c2 + shift
        P1, P2 = R @ Q1 @ R.T, R @ Q2 @ R.T
        assert clearance(k1, P1, k2, P2) == pytest.approx(cl, rel=1e-6, abs=1e-5)
        assert intersects(k1, P1, k2, P2) == hit
        assert body_intersects(k1, Body.of(P1), k2, Body.of(P2)) == hit
        assert body_clearance(k1, Body.of(P1), k2, Body.of(P2)) == pytest.approx(cl, rel=1e-6, abs=1e-5)
        # radii handed in give the same answer as radii computed
        assert intersects(c1, Q1, c2, Q2, e1.radii, e2.radii) == hit
        # the centre-line bound never exceeds the clearance, and both are symmetric
        b = float(separation_bound(c1, Q1, c2, Q2))
        assert b <= cl + 1e-6
        assert float(separation_bound(c2, Q2, c1, Q1)) == pytest.approx(b, rel=1e-9, abs=1e-9)
        assert clearance(c2, Q2, c1, Q1) == pytest.approx(cl, rel=1e-6, abs=1e-3)  # the solver's tolerance
        # the closest point of ellipsoid 1 to a point far outside lies on its surface, toward the point
        p = c1 + unit(rng) * 1000.0
        x = closest_point(c1, Q1, p)
        assert float((x - c1) @ np.linalg.solve(Q1, x - c1)) == pytest.approx(1.0, abs=1e-6)
        assert np.linalg.norm(p - x) <= np.linalg.norm(p - c1) - min(e1.semi_axes_m) + 1e-6
        # moved and turned with the ellipsoid
        np.testing.assert_allclose(closest_point(R @ c1 + shift, P1, R @ p + shift), R @ x + shift, atol=1e-5)


def test_spheres_worked_by_hand():
    c1, c2 = np.array([1e4, -2e4, -300.0]), np.array([1e4 + 30.0, -2e4 + 40.0, -300.0])  # 50 m apart
    Q1, Q2 = np.eye(3) * 10.0**2, np.eye(3) * 15.0**2
    assert clearance(c1, Q1, c2, Q2) == pytest.approx(25.0, abs=1e-9)
    assert touch_scale(c1, Q1, c2, Q2) == pytest.approx(2.0, rel=1e-6)  # scaled x2 they touch: 20 + 30 = 50
    assert float(separation_bound(c1, Q1, c2, Q2)) == pytest.approx(25.0, abs=1e-9)
    assert not intersects(c1, Q1, c2, Q2)
    assert intersects(c1, Q1 * 4.01, c2, Q2 * 4.01) and not intersects(c1, Q1 * 3.99, c2, Q2 * 3.99)
    b = Body.of(Q2)
    assert b.sphere == pytest.approx(15.0) and b.r_in == pytest.approx(15.0) and b.r_out == pytest.approx(15.0)
    assert Body.of(np.diag([100.0, 100.0, 101.0])).sphere is None
    # overlapping: minus the depth along the centre line
    assert clearance(c1, Q1 * 16.0, c2, Q2) == pytest.approx(50.0 - 40.0 - 15.0, abs=1e-9)
    np.testing.assert_allclose(closest_point(c1, Q1, c2), c1 + (c2 - c1) / 50.0 * 10.0, atol=1e-6)
    np.testing.assert_allclose(closest_point(c1, Q1, c1 + [1.0, 2.0, 3.0]), c1 + [1.0, 2.0, 3.0], atol=1e-9)


def test_a_long_ellipsoid_beside_a_sphere_away_from_the_origin():
    # 80 x 10 x 5 m, yawed 30 degrees, at (5 km, -7 km, -500 m); a sphere of 20 m along its long axis
    e = Ellipsoid(np.array([80.0, 10.0, 5.0]), np.array([0.0, 0.0, math.radians(30.0)]))
    c = np.array([5000.0, -7000.0, -500.0])
    ax = np.array([math.cos(math.radians(30.0)), math.sin(math.radians(30.0)), 0.0])
    side = np.array([-ax[1], ax[0], 0.0])
    Qs = np.eye(3) * 400.0
    assert clearance(c, e.shape(), c + ax * 150.0, Qs) == pytest.approx(150.0 - 80.0 - 20.0, abs=1e-6)
    assert clearance(c, e.shape(), c + side * 150.0, Qs) == pytest.approx(150.0 - 10.0 - 20.0, abs=1e-6)
    assert clearance(c, e.shape(), c + [0, 0, 150.0], Qs) == pytest.approx(150.0 - 5.0 - 20.0, abs=1e-6)
    assert float(separation_bound(c, e.shape(), c + ax * 150.0, Qs)) == pytest.approx(50.0, abs=1e-6)
    # turned with a yaw offset of 90 degrees the long axis lies along `side`
    assert clearance(c, e.shape(math.pi / 2), c + side * 150.0, Qs) == pytest.approx(50.0, abs=1e-6)
