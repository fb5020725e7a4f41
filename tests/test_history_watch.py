"""`viscal watch` end to end on the simulator: passive observation through the rendered
camera and the BallFinder, the sliding-window daily estimate, a 0.5 deg jump of the elbow
pitch offset -> one drift alarm naming the elbow, nothing before it.

* the ideal head, starting from the as-built kinematics as a perfect calibration (which the
  as-built head's rig error would spoil: docs/history.md); recordings land in the store;
* the as-built head (rig error, SGBM-like matcher), starting as a user would: a full
  calibration on the shipped configurations collected with that head.

Measured delays in docs/history.md."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from viscal.cli import main
from viscal.dataset import read_set

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
CONFIGS = Path(__file__).resolve().parents[1] / "src/viscal/data/robonaut-a-65.yaml"
JUMP_T = 700.0
JUMP = f"arm.elbow_pitch.theta={math.radians(0.5)}"


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_watch_detects_a_half_degree_jump(tmp_path):
    truth = tmp_path / "truth.yaml"  # the as-built robot: a perfect full calibration
    assert main(["simulate", "-n", "5", "-o", str(tmp_path / "x.csv"), "--truth", str(truth)]) == 0
    db = tmp_path / "h.sqlite"
    r = subprocess.run([VISCAL, "watch", "--robot", "sim:robonaut-a", "--initial", str(truth),
                        "--duration", "1000", "-o", str(tmp_path / "w.csv"), "--window", "30",
                        "--record-every", "300", "--db", str(db), "--robot-id", "sim-a",
                        "--sim-jump", f"{JUMP}@{JUMP_T}",
                        "--fail-on-drift", "--json", "--ideal-head"],
                       capture_output=True, text=True, timeout=1500)
    assert r.returncode == 3, r.stderr
    rep = json.loads(r.stdout)
    assert len(rep["alarms"]) == 1, rep["alarms"]
    alarm = rep["alarms"][0]
    assert alarm["joints"] == ["arm.elbow_pitch"] and alarm["t"] > JUMP_T
    at_jump = min(e["sample"] for e in rep["estimates"] if e["t"] >= JUMP_T)
    assert alarm["sample"] - at_jump <= 30
    assert not any(e.get("alarm") for e in rep["estimates"] if e["t"] < JUMP_T)
    r = subprocess.run([VISCAL, "history", "list", "--db", str(db), "--json"],
                       capture_output=True, text=True, timeout=300)
    rows = json.loads(r.stdout)
    assert [x["id"] for x in rows] == rep["recorded"] and rows[0]["robot"] == "sim-a"


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_watch_as_built_head_from_a_full_calibration(tmp_path):
    """The default as-built head: collect 40 of the shipped configurations, a full
    calibration, then watch from it (window 20) with the jump at t = 450 s -> one alarm
    naming the elbow within 25 logged samples (measured: 14, of which 10 valid), none
    before."""
    jump_t = 450.0
    cfg = yaml.safe_load(CONFIGS.read_text())
    cfg["configurations"] = cfg["configurations"][:40]
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    col, cal, w = tmp_path / "col.csv", tmp_path / "cal.yaml", tmp_path / "w.csv"
    assert main(["collect", "--robot", "sim:robonaut-a", "--configs", str(tmp_path / "c.yaml"),
                 "-o", str(col), "--quiet"]) == 0
    assert main(["calibrate", "--robot", "robonaut-a", "--mode", "full", str(col), "-o",
                 str(cal), "--no-record", "--folds", "0"]) == 0
    r = subprocess.run([VISCAL, "watch", "--robot", "sim:robonaut-a", "--initial", str(cal),
                        "--duration", "800", "-o", str(w), "--window", "20", "--no-record",
                        "--sim-jump", f"{JUMP}@{jump_t}", "--fail-on-drift", "--json"],
                       capture_output=True, text=True, timeout=1500)
    assert r.returncode == 3, r.stderr
    rep = json.loads(r.stdout)
    assert len(rep["alarms"]) == 1, rep["alarms"]
    alarm = rep["alarms"][0]
    assert alarm["joints"] == ["arm.elbow_pitch"] and alarm["t"] > jump_t
    cs = read_set(str(w), list(cfg["configurations"][0]))
    after = int((cs.stamp[:alarm["sample"]] > jump_t).sum())  # logged after the jump
    assert after <= 25, after
    assert not any(e.get("alarm") for e in rep["estimates"] if e["t"] < jump_t)


def _stream(jump_at: int | None, n: int = 70, noise: float = 1.5e-3, seed: int = 3):
    """The detector's input without rendering: the as-built Robonaut A (the model watch
    starts from), random visible poses, Gaussian noise of ``noise`` m per axis; from sample
    ``jump_at`` on, the elbow pitch offset 0.5 deg higher."""
    from viscal.robots import load_robot
    from viscal.sim.truth import as_built, measure, sample_configurations

    truth = as_built(load_robot("robonaut-a"), 0)
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    y = measure(truth, q, noise, rng)
    if jump_at is not None:
        v = truth.values.copy()
        v[truth.index["arm.elbow_pitch.theta"]] += math.radians(0.5)
        y[jump_at:] = measure(truth.with_values(v), q[jump_at:], noise, rng)
    return truth, q, y


def _run(truth, q, y, window=20):
    from viscal.history.watch import Detector
    det = Detector(truth, window)
    rows = [det.add(q[i], y[i], float(i), i + 1)[0] for i in range(len(q))]
    return [r for r in rows if r is not None]


def test_detector_no_alarm_without_a_jump_one_after_it():
    truth, q, y = _stream(None)
    rows = _run(truth, q, y)
    assert len(rows) == len(q) - 19 and not any(r.get("alarm") for r in rows)
    truth, q, y = _stream(35, n=60)
    rows = _run(truth, q, y)
    alarms = [r for r in rows if r.get("alarm")]
    # the joint test alone may raise it (no parameter named: the whole change's effect)
    assert len(alarms) == 1 and set(alarms[0]["joints"]) <= {"arm.elbow_pitch"}
    assert 35 < alarms[0]["sample"] <= 35 + 20  # within one window of the jump


def test_cross_covariance_of_a_window_with_itself_and_with_a_disjoint_one():
    """The same window twice: the change's covariance ``S + S - X - X^T`` is tiny against
    the ``2 S`` of independent windows (measured: 0.2 % of S; the prior's part ``2 S P S``
    and the linearisation); disjoint windows share nothing (None: independent)."""
    from viscal.history.watch import Rolling, cross_covariance
    truth, q, y = _stream(None, n=40)
    r1, r2 = Rolling(truth, 20), Rolling(truth, 20)
    fits1 = [r1.add(q[i], y[i]) for i in range(40)]
    fits2 = [r2.add(q[i], y[i]) for i in range(20)]
    a, b = fits1[19], fits2[19]
    names, x = cross_covariance(a, b)
    s = a.res.covariance
    assert names == list(a.res.covariance_names)
    change = s + b.res.covariance - x - x.T
    assert np.abs(change).max() < 1e-2 * np.abs(s).max()
    assert np.allclose(x, x.T, atol=1e-6 * np.abs(s).max())
    assert cross_covariance(a, fits1[39]) is None


def test_watch_head_option_is_for_the_simulator_only(tmp_path, capsys):
    """``watch --head`` picks the simulator's stereo head; on another backend it is a
    one-line error (exit 2) before anything connects."""
    assert main(["watch", "--robot", "ros2:robot.yaml", "--head", "era", "--duration", "1",
                 "-o", str(tmp_path / "w.csv"), "--no-record"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a sim: robot" in err[0]
