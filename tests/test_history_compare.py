"""Properties of the comparison of two calibrations (no store: calibrations in memory)."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings, strategies as st

from viscal.history.compare import diff, drift
from viscal.history.query import Calibration
from viscal.robots import load_robot

MODEL = load_robot("robonaut-a")
FREE = [n for n in MODEL.index if n.endswith(".theta") and n.split(".")[0] in ("arm", "neck")][:6]
Q = np.random.default_rng(0).uniform(MODEL.joint_limits[:, 0], MODEL.joint_limits[:, 1],
                                     size=(30, len(MODEL.joint_names)))


def _cal(cid, delta, cov):
    values = MODEL.values.copy()
    for n, d in zip(FREE, delta):
        values[MODEL.index[n]] += d
    m = MODEL.with_values(values)
    cal = Calibration(cid, "r", "", float(cid), "daily", FREE, "", MODEL.name, 50, {}, None)
    cal.params = {i.name: {"value": float(values[k]), "sigma": None, "status": "fixed",
                           "kind": i.kind, "group": i.group} for k, i in enumerate(MODEL.infos)}
    for k, n in enumerate(FREE):
        cal.params[n].update(status="free", sigma=float(np.sqrt(cov[k, k])))
    cal.cov_names, cal.cov, cal._model = list(FREE), cov, m
    return cal


def _spd(rng, scale):
    a = rng.normal(size=(len(FREE), len(FREE)))
    return (a @ a.T + np.eye(len(FREE))) * scale ** 2


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31), st.floats(1e-4, 1e-2))
def test_chi2_and_z(seed, scale):
    rng = np.random.default_rng(seed)
    sa, sb = _spd(rng, scale), _spd(rng, scale)
    da, db = rng.normal(0, 0.01, len(FREE)), rng.normal(0, 0.01, len(FREE))
    a, b = _cal(1, da, sa), _cal(2, db, sb)
    ab, ba = diff(a, b, configs=Q), diff(b, a, configs=Q)
    d = db - da
    s = sa + sb
    assert np.isclose(ab["chi2"], d @ np.linalg.solve(s, d), rtol=1e-6)
    assert np.isclose(ab["chi2"], ba["chi2"], rtol=1e-9) and ab["dof"] == len(FREE)
    z = d / np.sqrt(np.diag(s))
    assert np.allclose([p["z"] for p in ab["parameters"]], z, rtol=1e-9)
    assert np.allclose([p["z"] for p in ba["parameters"]], -z, rtol=1e-9)
    assert ab["hand"]["mean"] == ba["hand"]["mean"]
    json.dumps(ab, allow_nan=False)
    # a calibration against itself: no change, not significant, no alarm
    aa = drift(a, a, 1e-3, configs=Q)
    assert aa["chi2"] == 0 and not aa["significant"] and not aa["alarm"]
    assert aa["hand"]["max"] == 0 and aa["changed"] == []


def test_larger_sigma_hides_the_same_change():
    rng = np.random.default_rng(3)
    s = _spd(rng, 1e-4)
    d = np.zeros(len(FREE))
    d[2] = 0.005
    a, b = _cal(1, np.zeros(len(FREE)), s), _cal(2, d, s)
    tight = diff(a, b, configs=Q)
    assert tight["significant"] and tight["changed"] == [FREE[2]]
    loose = diff(_cal(1, np.zeros(len(FREE)), s * 1e4), _cal(2, d, s * 1e4), configs=Q)
    assert not loose["significant"] and loose["changed"] == []
    assert np.isclose(loose["chi2"], tight["chi2"] / 1e4)
    assert tight["hand_changed"]["mean"] > 0 and loose["hand_changed"]["mean"] == 0
