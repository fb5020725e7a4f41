"""`viscal watch` end to end on the simulator: passive observation through the rendered
camera and the BallFinder, the sliding-window daily estimate, a 0.5 deg jump of the elbow
pitch offset at t = 700 s -> one drift alarm naming the elbow within 30 logged samples
(measured: 22, of which 15 valid), nothing before it; recordings land in the store. The
simulator's ideal head: the test starts from the as-built kinematics as a perfect
calibration, which the as-built head's rig error would spoil."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

from viscal.cli import main

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
JUMP_T = 700.0


def test_watch_detects_a_half_degree_jump(tmp_path):
    truth = tmp_path / "truth.yaml"  # the as-built robot: a perfect full calibration
    assert main(["simulate", "-n", "5", "-o", str(tmp_path / "x.csv"), "--truth", str(truth)]) == 0
    db = tmp_path / "h.sqlite"
    r = subprocess.run([VISCAL, "watch", "--robot", "sim:robonaut-a", "--initial", str(truth),
                        "--duration", "1000", "-o", str(tmp_path / "w.csv"), "--window", "30",
                        "--record-every", "300", "--db", str(db), "--robot-id", "sim-a",
                        "--sim-jump", f"arm.elbow_pitch.theta={math.radians(0.5)}@{JUMP_T}",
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
