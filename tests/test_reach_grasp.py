"""The paper's IV-D in simulation (viscal.demo_grasp): the ordering of the methods on a
small seeded run, and reaching with a calibration recorded in the history."""

from __future__ import annotations

import json

import numpy as np
import pytest

from viscal.calibrate.engine import calibrate_set
from viscal.cli import main
from viscal.demo_grasp import TOLERANCE, experiment, table, workspace
from viscal.robots import load_robot
from viscal.sim.cli import simulate_set


@pytest.fixture(scope="module")
def run():
    nominal = load_robot("robonaut-a")
    _, truth0, cs0 = simulate_set("robonaut-a", 67, 0.01, 3, 0, 1)
    full = calibrate_set(nominal, cs0, "full").model
    _, truth1, cs1 = simulate_set("robonaut-a", 150, 0.01, 3, 1, 3)
    daily = calibrate_set(full, cs1, "daily").model
    res = experiment(nominal, {1: (truth1, {"nominal": nominal, "correction": "correction",
                                            "daily": daily, "full, a day old": full}),
                               0: (truth0, {"full": full})}, seed=3, n_random=15)
    return res, truth0


def test_full_beats_nominal_and_the_correction_only_helps_where_taught(run):
    res, _ = run
    key = f"{100 * TOLERANCE:g}cm"
    nom, corr, full, daily = res["nominal"], res["correction"], res["full"], res["daily"]
    assert full["random"]["mean_m"] < 0.2 * nom["random"]["mean_m"]
    assert full["random"]["success"][key] >= 0.9 and nom["random"]["success"][key] == 0.0
    assert daily["random"]["success"][key] >= 0.9
    # the correction is good where it was taught, worse away from it
    assert corr["taught"]["mean_m"] < 0.3 * nom["taught"]["mean_m"]
    assert corr["random"]["mean_m"] > 2 * corr["taught"]["mean_m"]
    assert corr["random"]["mean_m"] > 2 * full["random"]["mean_m"]
    # a full calibration a day old has lost the joint offsets
    assert res["full, a day old"]["random"]["mean_m"] > 3 * full["random"]["mean_m"]
    assert res["nominal"]["random"]["n"] == 15 and res["nominal"]["taught"]["n"] == 9
    lines = table(res)
    assert len(lines) == 2 + len(res) and "within 2 cm" in lines[1]


def test_the_taught_grid_is_reached_by_the_true_arm(run):
    _, truth0 = run
    ws = workspace(truth0, 3)
    got = truth0.predict(ws.taught_q).points
    assert np.abs(got - ws.taught).max() < 1e-6  # teleoperation put the hand on each
    assert ws.taught.shape == (9, 3) and len(ws.points) >= 50


def test_reach_with_a_calibration_from_the_history(tmp_path, capsys):
    db = tmp_path / "history.sqlite"
    assert main(["simulate", "-n", "67", "--seed", "0", "-o", str(tmp_path / "s.csv")]) == 0
    assert main(["calibrate", str(tmp_path / "s.csv"), "--robot", "robonaut-a", "--mode",
                 "full", "--db", str(db), "-o", str(tmp_path / "full.yaml")]) == 0
    capsys.readouterr()
    assert main(["history", "show", "1", "--db", str(db), "--json"]) == 0
    (tmp_path / "cal.json").write_text(capsys.readouterr().out)
    args = ["--point", "0.05,-0.1,0.6", "--json"]
    assert main(["reach", "--history", "1", "--db", str(db), *args]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["reach", "--robot", str(tmp_path / "full.yaml"), "--covariance",
                 str(tmp_path / "cal.json"), *args]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["sigma_m"] is not None and 1e-4 < a["sigma_m"] < 0.05
    assert a["sigma_m"] == pytest.approx(b["sigma_m"], rel=1e-6)
    assert a["joints"] == pytest.approx(b["joints"], abs=1e-9)
    assert main(["reach", "--robot", "robonaut-a", "--history", "1", *args]) == 2
    assert "--robot MODEL or --history ID" in capsys.readouterr().err
