"""The EKF's own predict and update reproduce filterpy's ``ExtendedKalmanFilter`` bit for bit.

:class:`flightsim.estimation.ekf.ObjectEKF` does filterpy's algebra itself (same products in the
same order) to skip the copies filterpy makes on every step; these tests hold it to filterpy's
numbers exactly, not to a tolerance, on position and course measurements, several sensors and
a bias correlation ``R_extra``.
"""

from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from flightsim.estimation.ekf import Measurement, ObjectEKF
from flightsim.estimation.motion import MotionModel
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]


class _FilterpyEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the state transition (13) instead of ``F x`` (the former core)."""

    def __init__(self, motion: MotionModel) -> None:
        super().__init__(dim_x=motion.n, dim_z=3)
        self._motion = motion

    def predict_x(self, u=0) -> None:
        self.x = self._motion.f(self.x.reshape(-1)).reshape(-1, 1)


def _reference_step(ref: _FilterpyEKF, ekf: ObjectEKF, used: list[Measurement], R_extra) -> None:
    """One update with filterpy as the former ``ObjectEKF.apply`` called it, then the predict."""
    z, H, R, mask = ekf.stacked(used, R_extra)
    ref.update(z, HJacobian=lambda _x: H, Hx=lambda x: H @ x, R=R,
               residual=lambda a, b: ObjectEKF._residual(a.reshape(-1), b.reshape(-1), mask).reshape(-1, 1))
    ref.P = 0.5 * (ref.P + ref.P.T)
    ref.F = ekf.motion.jacobian(ref.x.reshape(-1))
    ref.Q = ekf.motion.W_l
    ref.predict()
    ref.P = 0.5 * (ref.P + ref.P.T)


@pytest.mark.parametrize("name", ["obstacle", "uav", "c172p"])
@pytest.mark.parametrize("course", [False, True])
def test_predict_and_update_equal_filterpys_bit_for_bit(name, course):
    m = MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=2.0))
    rng = np.random.default_rng(3)
    r = np.array([20.0, 0.4, -300.0])
    x0 = m.state(r + [1.0, 0.5, 3.0], r, np.array([5.0, -8.0]))
    L = rng.standard_normal((m.n, m.n))
    P0 = L @ L.T * 0.05 + np.eye(m.n)
    ekf = ObjectEKF(m, x0, P0, detector=False, gate=False)
    ref = _FilterpyEKF(m)
    ref.x = x0.reshape(-1, 1).copy()
    ref.P = P0.copy()
    for k in range(12):
        pos = (m.S @ ekf.x_prior) + rng.standard_normal(3) * 3.0
        used = [Measurement(2.0 * k, pos + rng.standard_normal(3), np.diag(rng.uniform(2.0, 9.0, 3)), src,
                            heading_rad=(float(rng.uniform(-np.pi, np.pi)) if course and src == "a" else None))
                for src in ("a", "b")[:1 + k % 2]]
        R_extra = None
        if not course and k % 3 == 2:  # a bias correction's covariance, correlated across sensors
            G = rng.standard_normal((3 * len(used), 3 * len(used)))
            R_extra = G @ G.T * 0.1
        _reference_step(ref, ekf, used, R_extra)
        ekf.apply(used, R_extra)
        assert ekf.x_filt.tobytes() == ref.x_post.reshape(-1).tobytes()
        ekf.predict()
        assert ekf.x_prior.tobytes() == ref.x.reshape(-1).tobytes()
        assert ekf.P_prior.tobytes() == ref.P.tobytes()


@pytest.mark.parametrize("course", [False, True])
def test_the_gates_nis_of_several_measurements_are_each_ones_bit_for_bit(course):
    # the gate solves the position-only measurements' S nu' = nu in one call (ObjectEKF._nis_all):
    # each NIS must be what nis() gives the measurement alone, with and without a bias block
    m = MotionModel(load_model(ROOT / "identification/obstacle.json", ts_s=2.0))
    rng = np.random.default_rng(8)
    r = np.array([20.0, 0.4, -300.0])
    for trial in range(40):
        L = rng.standard_normal((m.n, m.n))
        ekf = ObjectEKF(m, m.state(r, r, rng.standard_normal(2) * 100.0), L @ L.T * 10.0 ** rng.uniform(-2, 2))
        k = 1 + trial % 12
        ms = []
        for i in range(k):
            G = rng.standard_normal((3, 3))
            ms.append(Measurement(0.0, m.S @ ekf.x_prior + rng.standard_normal(3) * 10.0 ** rng.uniform(-1, 2),
                                  G @ G.T + np.eye(3) * rng.uniform(0.1, 9.0), f"u{i}",
                                  heading_rad=0.3 if course and i == k - 1 else None))
        blocks = [None] * k
        if trial % 2:
            blocks = [None if i % 3 == 0 else np.diag(rng.uniform(0.0, 4.0, 3)) for i in range(k)]
        got = ekf._nis_all(ms, blocks)
        assert got == [ekf.nis(x, b) for x, b in zip(ms, blocks)]
        assert all(type(v) is float for v in got)


def test_stacked_rows_of_position_measurements_are_the_block_rows_of_each():
    # the filterpy tests take stacked() as given: it must be each measurement's rows (eq. 15) one under
    # the other, R block-diagonal, whichever path builds them (position-only, or with a course report)
    m = MotionModel(load_model(ROOT / "identification/obstacle.json", ts_s=2.0))
    ekf = ObjectEKF(m, np.zeros(m.n), np.eye(m.n))
    rng = np.random.default_rng(2)
    for k in range(1, 7):
        for course in (False, True):
            ms = [Measurement(0.0, rng.standard_normal(3) * 100.0, np.diag(rng.uniform(1.0, 9.0, 3)), f"u{i}",
                              heading_rad=0.5 if course and i == 0 else None) for i in range(k)]
            z, H, R, mask = ekf.stacked(ms)
            rows = [ekf._rows(x) for x in ms]
            sizes = [len(r[0]) for r in rows]
            assert z.shape == (sum(sizes), 1) and z.reshape(-1).tobytes() == np.concatenate([r[0] for r in rows]).tobytes()
            assert H.flags.c_contiguous and H.tobytes() == np.vstack([r[1] for r in rows]).tobytes()
            assert mask.tolist() == np.concatenate([r[3] for r in rows]).tolist()
            at = np.cumsum([0] + sizes)
            for i, r in enumerate(rows):
                blk = R[at[i]:at[i + 1]]
                assert blk[:, at[i]:at[i + 1]].tobytes() == np.asarray(r[2], dtype=float).tobytes()
                assert not np.delete(blk, np.s_[at[i]:at[i + 1]], axis=1).any()
