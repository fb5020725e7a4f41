"""End to end: a simulated week in the history (power cycles, a slowly drifting joint, a
camera knock) -- the diff names the drifting joint and the knock and nothing else, the
drift alarm fires on the knock only; 50 noise-only day pairs give at most 5 % false
alarms; a recording killed with SIGKILL leaves the store whole and the calibration absent."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest


VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
DEG = math.pi / 180
DRIFTING = "arm.elbow_pitch.theta"
RATE = 0.15 * DEG     # rad per day
KNOCK_DAY = 6
NOISE = 0.002         # m per axis
N = 80                # samples per day


def _changes():
    from viscal.sim.drift import Changes
    return Changes(homing=0.005 * DEG, rates={DRIFTING: RATE},
                   jumps=[(KNOCK_DAY, "eye_mount.ry", 1.0 * DEG)])


def _day_set(nominal, truth, seed):
    from viscal.dataset import CalibrationSet
    from viscal.sim.truth import measure, sample_configurations
    rng = np.random.default_rng([seed, 0xC0F])
    q = sample_configurations(truth, N, rng)
    return CalibrationSet.from_arrays(nominal.joint_names, q, measure(truth, q, NOISE, rng),
                                      meta={"generator": "viscal simulate (kinematic)",
                                            "seed": str(seed)})


def _daily(store, base, nominal, truth, seed, robot="unit-a"):
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.history.record import SetInfo, record
    cs = _day_set(nominal, truth, seed)
    res = calibrate_set(base, cs, "daily", options=Options(folds=0))
    return record(store, res, robot_id=robot, sets=[SetInfo.of_set(cs)])


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_week(db):
    """Days 0-6 with a power cycle each; the elbow pitch offset creeps by 0.15 deg a day;
    the camera is knocked (1 deg) on day 6. Each day a daily calibration from the as-built
    model (standing in for the full calibration) on 80 samples at 2 mm noise."""
    from viscal.history.compare import diff
    from viscal.history.query import get, list_calibrations
    from viscal.history.recorder import check
    from viscal.history.store import open_store
    from viscal.robots import load_robot
    from viscal.sim.drift import truth_on
    from viscal.sim.truth import as_built

    nominal = load_robot("robonaut-a")
    base = as_built(nominal, 0)
    with open_store(db) as st:
        ids = [_daily(st, base, nominal, truth_on(base, day, _changes()), 100 + day)
               for day in range(7)]
        assert [c.id for c in list_calibrations(st, "unit-a")] == ids
        cal = [get(st, i) for i in ids]
        # before the knock: only the drifting joint is ever named
        for a, b in zip(range(KNOCK_DAY - 1), range(1, KNOCK_DAY)):
            assert set(diff(cal[a], cal[b])["changed"]) <= {DRIFTING}, (a, b)
        for a, b in ((0, 3), (2, 5)):
            rep = diff(cal[a], cal[b])
            assert rep["significant"] and rep["changed"] == [DRIFTING], (a, b, rep["changed"])
            k = [p["name"] for p in rep["parameters"]].index(DRIFTING)
            est = rep["parameters"][k]["change"]
            assert abs(est - RATE * (b - a)) < 4 * rep["parameters"][k]["sigma"]
        # the knock: significant, named on the neck, and the drift alarm fires
        rep = diff(cal[KNOCK_DAY - 1], cal[KNOCK_DAY])
        assert rep["significant"] and rep["p"] < 1e-6
        assert any(n.startswith("neck.") for n in rep["changed"])
        alarm = check(st, cal[KNOCK_DAY], 2e-3)
        assert alarm["alarm"] and alarm["joints"][0].startswith("neck.")
        for day in range(1, KNOCK_DAY):  # a day's creep stays under the 2 mm threshold
            assert not check(st, cal[day], 2e-3)["alarm"], day
    # the same through the command line, for scripts
    r = subprocess.run([VISCAL, "history", "check", "--db", db, "--robot-id", "unit-a",
                        "--fail-on-drift"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 3, r.stderr
    assert "neck." in r.stdout and "drift on unit-a" in r.stdout
    r = subprocess.run([VISCAL, "history", "check", "--db", db, "--robot-id", "unit-a"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "warning: drift" in r.stdout
    r = subprocess.run([VISCAL, "history", "diff", str(ids[0]), str(ids[3]), "--db", db,
                        "--json"], capture_output=True, text=True, timeout=300)
    rep = json.loads(r.stdout)
    assert rep["significant"] is True
    assert [p["name"] for p in rep["parameters"] if p["significant"]] == [DRIFTING]


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_false_alarm_rate_of_noise_only_pairs(tmp_path):
    """50 day pairs, each two calibrations of the same truth on fresh samples and noise:
    the joint test and the per-parameter tests each call at most 5 % of them changed
    (alpha 0.01; measured: 0 of 50)."""
    from viscal.history.compare import diff
    from viscal.history.query import get
    from viscal.history.store import open_store
    from viscal.robots import load_robot
    from viscal.sim.drift import Changes, truth_on
    from viscal.sim.truth import as_built

    nominal = load_robot("robonaut-a")
    base = as_built(nominal, 0)
    significant = named = 0
    with open_store(str(tmp_path / "fa.sqlite")) as st:
        for k in range(50):
            truth = truth_on(base, k + 1, Changes(homing=0.005 * DEG))
            a, b = (get(st, _daily(st, base, nominal, truth, 1000 + 2 * k + s)) for s in (0, 1))
            rep = diff(a, b, n_configs=100)
            significant += rep["significant"]
            named += bool(rep["changed"])
    assert significant <= 2 and named <= 2, (significant, named)


def _sets(tmp_path):
    from viscal.cli import main
    p = tmp_path / "day.csv"
    assert main(["simulate", "-n", "60", "--noise", "0.002", "--day", "1", "-o", str(p)]) == 0
    return p


def test_kill_9_during_recording_leaves_the_store_whole(db, tmp_path):
    """A calibrate killed (SIGKILL) inside its recording transaction: the store opens, its
    integrity check passes, the calibration is absent; the next one records whole."""
    from sqlalchemy import func, select
    from viscal.history import schema as S
    from viscal.history.query import get, list_calibrations
    from viscal.history.record import PAUSE_ENV
    from viscal.history.store import open_store

    data = _sets(tmp_path)
    args = [VISCAL, "calibrate", str(data), "--robot", "robonaut-a", "--mode", "daily",
            "--db", db, "--folds", "0"]
    first = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    marker = tmp_path / "in-transaction"
    proc = subprocess.Popen(args, env={**os.environ, PAUSE_ENV: str(marker)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while not marker.exists():
        assert proc.poll() is None and time.monotonic() - t0 < 240, "never reached the recording"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    with open_store(db) as st:
        with st.read() as conn:
            count = lambda t: conn.execute(select(func.count()).select_from(t)).scalar()
            assert count(S.calibrations) == 1
            assert count(S.parameters) == len(get(st, 1).params)
            assert count(S.covariances) == 1 and count(S.calibration_sets) == 1
            if st.dialect == "sqlite":
                assert conn.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    with open_store(db) as st:
        rows = list_calibrations(st)
        assert len(rows) == 2
        assert len(get(st, rows[-1].id).params) == len(get(st, rows[0].id).params)
