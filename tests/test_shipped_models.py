"""The model database in identification/: it loads, meets its fit targets, and is
what the shipped plans produce today (re-flown in JSBSim, re-fitted).

Tolerance of the regeneration check: same order and delay per channel, unit-step
responses within 0.005 (0.5 % of the step) over 120 s, fits within 0.3 points.
JSBSim is deterministic, so on the pinned version the difference is nil; the
tolerance leaves room for a patch release that moves the last digits of a trim.
"""

import json
from pathlib import Path

import control
import numpy as np
import pytest

from flightsim.identification.model import load_model
from flightsim.identification.plan import identify_plan, load_identification_plan

ROOT = Path(__file__).resolve().parents[1]
DB = ROOT / "identification"
TARGET_FIT = {"uav": 95.0, "c172p": 90.0}


@pytest.mark.parametrize("name", ["uav", "c172p", "target", "obstacle"])
def test_shipped_models_load_at_the_tcu_period(name):
    m = load_model(DB / f"{name}.json", ts_s=2.0)
    assert m.ts_s == 2.0 and m.G.dt == 2.0
    assert m.A_G.shape == (m.n_states, m.n_states) and m.B_G.shape == (m.n_states, 3)
    assert np.all(np.abs(np.linalg.eigvals(m.A_G)) < 1.0)
    for ch in m.channels:
        assert ch.dc_gain == pytest.approx(1.0, abs=0.01)  # the autopilots hold their setpoints


@pytest.mark.parametrize("name", sorted(TARGET_FIT))
def test_identified_models_meet_their_validation_fit(name):
    m = load_model(DB / f"{name}.json")
    for ch in m.channels:
        assert ch.fit_validation_pct >= TARGET_FIT[name], ch.name
    prov = m.meta["provenance"]
    assert prov["plan"]["file"] == f"identification/plans/{name}.toml"
    for d in prov["data"]:
        assert (DB / d["file"]).is_file(), d["file"]


def _step(tf, t):
    return control.step_response(tf, T=t).outputs.reshape(-1)


@pytest.mark.parametrize("name", sorted(TARGET_FIT))
def test_shipped_models_match_what_the_shipped_plans_produce(name, tmp_path):
    plan = load_identification_plan(ROOT / "identification" / "plans" / f"{name}.toml")
    fresh, _, _, _ = identify_plan(plan, tmp_path, log=lambda *_: None)
    shipped = load_model(DB / f"{name}.json")
    t = np.arange(0.0, 120.0 + 1e-9, 2.0)
    for a, b in zip(shipped.channels, fresh.channels):
        assert (a.order, a.delay) == (b.order, b.delay), a.name
        np.testing.assert_allclose(_step(b.tf_delayed, t), _step(a.tf_delayed, t), atol=0.005, err_msg=a.name)
        assert b.fit_validation_pct == pytest.approx(a.fit_validation_pct, abs=0.3), a.name
        assert b.fit_estimation_pct == pytest.approx(a.fit_estimation_pct, abs=0.3), a.name
    # The plan itself is unchanged since the model was made.
    assert json.loads((DB / f"{name}.json").read_text())["provenance"]["plan"]["sha256"] == plan.sha256
