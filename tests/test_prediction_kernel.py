"""The compiled trajectory prediction against the numpy recursion it replaces.

:func:`flightsim.estimation.prediction.predict_trajectory` runs eqs. (16)-(20) in one numba
kernel; :func:`~flightsim.estimation.prediction.predict_trajectory_reference` is the numpy
recursion (itself checked against the literal sum of eq. 20 in ``tests/test_estimation.py``).
The kernel sums in another order than BLAS, so the two agree to rounding (1e-12 relative), not
bit for bit: on every shipped model, random states and covariances, every option the IMM uses
(per-step ``W_nl``, the hazard recursion ``W_extra`` / ``extra_scale``, the base mode's
``P_base`` / ``W_base`` / ``mix_scale``) and the IMM's own predictions.
"""

from pathlib import Path

import numpy as np
import pytest

from flightsim.estimation import imm as imm_module
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.imm import IMMConfig, ObjectIMM
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import predict_trajectory, predict_trajectory_reference
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("obstacle", "target", "uav", "c172p")
RTOL = 1e-12


def _motion(name: str) -> MotionModel:
    return MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=2.0))


def _spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    L = rng.standard_normal((n, n))
    return L @ L.T * scale + np.eye(n) * 1e-3


def _state(m: MotionModel, rng: np.random.Generator) -> np.ndarray:
    """A random state off steady flight: setpoints apart from the outputs, a turn under way."""
    y = np.array([rng.uniform(10.0, 60.0), rng.uniform(-np.pi, np.pi), rng.uniform(-800.0, -100.0)])
    r = y + rng.normal(0.0, [2.0, 0.5, 10.0])
    x = m.state(r, y, rng.uniform(-2000.0, 2000.0, 2))
    x[m.i_G] += rng.normal(0.0, 0.1, m.n_G)  # the loops in a transient
    return x


def _assert_close(got, ref):
    """Each array within RTOL of the largest entry of its reference (covariances: of their scale)."""
    for field in ("states", "position_m", "cov_m2"):
        a, b = getattr(got, field), getattr(ref, field)
        assert a.shape == b.shape, field
        np.testing.assert_allclose(a, b, rtol=0, atol=RTOL * np.max(np.abs(b)), err_msg=field)
    assert got.t0_s == ref.t0_s


def _options(m: MotionModel, rng: np.random.Generator, h_p: int) -> list[dict]:
    n = m.n
    W_steps = np.stack([_spd(rng, n, 0.01) for _ in range(h_p + 2)])  # more steps than the horizon needs
    base = {"P_base": _spd(rng, n, 0.05), "W_base": _spd(rng, n, 0.001), "mix_scale": rng.uniform(1.0, 3.0, h_p)}
    extra = {"W_extra": _spd(rng, n, 0.02), "extra_scale": rng.uniform(1.0, 4.0, h_p)}
    return [
        {},
        {"W_nl": _spd(rng, n, 0.01)},
        {"W_nl": W_steps},
        {"W_nl": W_steps[:max(h_p - 1, 0)]},
        {"W_extra": extra["W_extra"]},  # extra_scale defaults to ones
        extra,
        base,
        {"W_nl": W_steps, **base},
        {"W_nl": W_steps, **base, **extra},
    ]


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("h_p", [1, 2, 10, 20])
def test_kernel_equals_the_numpy_recursion_on_random_states(name, h_p):
    m = _motion(name)
    rng = np.random.default_rng(hash((name, h_p)) % 2**32)
    for _ in range(5):
        x1 = _state(m, rng)
        P1 = _spd(rng, m.n, rng.uniform(0.01, 10.0))
        for opt in _options(m, rng, h_p):
            got = predict_trajectory(m, x1, P1, h_p, t0_s=4.0, **opt)
            ref = predict_trajectory_reference(m, x1, P1, h_p, t0_s=4.0, **opt)
            _assert_close(got, ref)


@pytest.mark.parametrize("name", MODELS)
def test_kernel_equals_the_numpy_recursion_inside_the_imm(name):
    """The IMM's own predictions (its per-step W_nl, hazard and base-mode terms) through a turn."""
    m = _motion(name)
    rng = np.random.default_rng(7)
    r = np.array([25.0, 0.3, -400.0])
    x0 = m.state(r, r, np.zeros(2))
    imm = ObjectIMM.from_config(m, IMMConfig(), x0, np.eye(m.n))
    truth = x0.copy()
    compared = 0
    for k in range(30):
        if k == 12:
            truth[1] += 1.0  # a heading setpoint change of 1 rad (x_r = [r_s, r_theta, r_z])
        truth = m.f(truth)
        imm.update([Measurement(2.0 * k, m.S @ truth + rng.standard_normal(3) * 3.0, np.eye(3) * 9.0)])
        imm.predict()
        got = imm.predict_horizon(20, t0_s=2.0 * k)
        saved = imm_module.predict_trajectory
        imm_module.predict_trajectory = predict_trajectory_reference
        try:
            ref = imm.predict_horizon(20, t0_s=2.0 * k)
        finally:
            imm_module.predict_trajectory = saved
        _assert_close(got, ref)
        compared += 1
    assert compared == 30 and max(imm.mode_probabilities) < 1.0


def test_wrong_shapes_are_refused_before_the_kernel():
    """The kernel does not check bounds: a wrong shape must raise, not read past an array."""
    m = _motion("obstacle")
    x1 = m.state(np.array([20.0, 0.0, -400.0]), np.array([20.0, 0.0, -400.0]), np.zeros(2))
    P1 = np.eye(m.n)
    with pytest.raises(ValueError):
        predict_trajectory(m, x1[:-1], P1, 5)
    with pytest.raises(ValueError):
        predict_trajectory(m, x1, P1[:-1], 5)
    with pytest.raises(ValueError):
        predict_trajectory(m, x1, P1, 5, W_nl=np.zeros((3, m.n, m.n)))  # 3 steps for a horizon of 5
    with pytest.raises(ValueError):
        predict_trajectory(m, x1, P1, 5, W_extra=np.eye(m.n), extra_scale=np.ones(4))
    with pytest.raises(ValueError):
        predict_trajectory(m, x1, P1, 5, P_base=P1, W_base=np.eye(m.n), mix_scale=np.ones(6))
    with pytest.raises(ValueError):
        predict_trajectory(m, x1, P1, 5, P_base=P1)


def test_a_motion_model_without_a_compiled_form_takes_the_reference():
    """A duck-typed model (a test's linear one) has no ``kernel_args``: the numpy recursion runs."""

    class Linear:
        n = 4
        F = np.array([[1.0, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]])
        W_nl = np.eye(4) * 0.1
        S = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]])

        def f(self, x):
            return self.F @ x

        def jacobian(self, x):
            return self.F

    lin = Linear()
    x1 = np.array([0.0, 0.0, 1.0, 2.0])
    got = predict_trajectory(lin, x1, np.eye(4), 4)
    ref = predict_trajectory_reference(lin, x1, np.eye(4), 4)
    np.testing.assert_array_equal(got.position_m[:, :2], [[0, 0], [1, 2], [2, 4], [3, 6]])
    for field in ("states", "position_m", "cov_m2"):
        np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
    # var p by hand, p' = p + v with 0.1 on both per step: 1 -> 2.1 -> 5.3 -> 10.8 (cov p v 1 -> 2.1, var v 1.1 -> 1.2)
    assert got.cov_m2[3, 0, 0] == pytest.approx(10.8)


@pytest.mark.parametrize("name", MODELS)
def test_compiled_f_equals_numpys(name):
    """:meth:`MotionModel.f` (compiled, the EKF's and IMM's predict) against its numpy form."""
    m = _motion(name)
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = _state(m, rng)
        ref = m.f_reference(x)
        np.testing.assert_allclose(m.f(x), ref, rtol=0, atol=RTOL * np.max(np.abs(ref)))
    # a list or an integer array goes through as a float64 array, the same state
    xi = np.arange(m.n)
    np.testing.assert_array_equal(m.f(list(xi)), m.f(xi.astype(float)))


def test_imm_algebra_kernels_equal_their_numpy_forms():
    """The IMM's combine (bit for bit), propagate (to rounding), the scalar coverage scale (bit for
    bit) and the position trace (bit for bit) against the numpy code they replace."""
    rng = np.random.default_rng(5)
    for M in (1, 2, 3):
        for n in (6, 12, 15):
            w = rng.dirichlet(np.ones(M))
            xs = [rng.normal(0.0, 100.0, n) for _ in range(M)]
            Ps = [_spd(rng, n, rng.uniform(0.1, 10.0)) for _ in range(M)]
            x, P = imm_module.combine(w, xs, Ps)
            xr, Pr = imm_module.combine_reference(w, xs, Ps)
            assert x.tobytes() == xr.tobytes() and P.tobytes() == Pr.tobytes()
            Pi = rng.dirichlet(np.ones(M), size=M)
            np.testing.assert_allclose(imm_module.propagate(w, Pi, 25), imm_module.propagate_reference(w, Pi, 25),
                                       rtol=1e-14, atol=1e-15)
    for p in np.r_[0.0, 0.01, 0.0455, 0.046, rng.uniform(0.0, 1.0, 200), 1.0]:
        assert imm_module.coverage_scale1(float(p)) == imm_module.coverage_scale(np.array([p]))[0]
    m = _motion("uav")
    imm = ObjectIMM.from_config(m, IMMConfig(), m.state(np.array([20.0, 0, -300]), np.array([20.0, 0, -300]),
                                                        np.zeros(2)), np.eye(m.n))
    for _ in range(20):
        P = _spd(rng, m.n, 3.0)
        assert imm._position_trace(P) == np.trace(m.S @ P @ m.S.T)


def test_gauss_loglik_equals_numpys_and_refuses_what_is_not_positive_definite():
    from flightsim.estimation import _kernels
    from flightsim.estimation.ekf import loglik_reference

    rng = np.random.default_rng(2)
    for m in (3, 4, 6, 7, 9):
        for _ in range(30):
            scale = rng.uniform(0.1, 100.0)
            S = _spd(rng, m, scale) + np.eye(m) * scale  # an innovation covariance: H P H^T + R, R >= sigma^2 I
            nu = rng.normal(0.0, 10.0, m)
            ref = loglik_reference(S, nu)
            assert _kernels.gauss_loglik(S, nu) == pytest.approx(ref, rel=1e-12, abs=1e-12)
    assert np.isnan(_kernels.gauss_loglik(-np.eye(3), np.ones(3)))
    # and the EKF still raises as numpy's cholesky does on such an S (through the reference)
    with pytest.raises(np.linalg.LinAlgError):
        loglik_reference(-np.eye(3), np.ones(3))


def test_mix_equals_its_numpy_form_bit_for_bit():
    """The IMM's mixing (compiled) against mix_reference, with and without entry jumps and with a mode of
    zero prior probability."""
    rng = np.random.default_rng(9)
    n = 12
    for M in (1, 2, 3):
        for trial in range(10):
            mu = rng.dirichlet(np.ones(M))
            Pi = rng.dirichlet(np.ones(M), size=M)
            if trial == 0 and M > 1:
                Pi[:, -1] = 0.0  # nobody enters the last mode: c = 0, it mixes evenly
                Pi /= Pi.sum(axis=1, keepdims=True)
            xs = [rng.normal(0.0, 50.0, n) for _ in range(M)]
            Ps = [_spd(rng, n, 1.0) for _ in range(M)]
            for entry in (None, [None] * M, [_spd(rng, n, 0.5) if j % 2 else None for j in range(M)]):
                c, x0s, P0s = imm_module.mix(mu, Pi, xs, Ps, entry)
                cr, x0r, P0r = imm_module.mix_reference(mu, Pi, xs, Ps, entry)
                assert c.tobytes() == cr.tobytes()
                for a, b in zip(x0s + P0s, x0r + P0r, strict=True):
                    assert a.tobytes() == b.tobytes()
