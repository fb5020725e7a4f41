"""The board pages' parts without a browser: the simulated board robot, the coverage
display, outliers flagged in the summary after a calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from viscal.capture.backends import open_robot
from viscal.errors import RobotError
from viscal.sim.boardrobot import SimBoardRobot
from viscal.ui.boardcoverage import MOUNT, coverage, rotation_spread
from viscal.vision.targets import make_target


@pytest.fixture(scope="module")
def robot():
    return SimBoardRobot("panda-board", seed=0, max_speed=50.0)


def test_backend_names_and_refusals(robot):
    assert isinstance(open_robot("sim:panda-board"), SimBoardRobot)
    with pytest.raises(RobotError, match="unknown simulated board robot"):
        SimBoardRobot("panda-nothing")
    with pytest.raises(RobotError, match="outside its limits"):
        robot.command(robot.limits[:, 1] + 0.1)


def test_rendered_views_are_detected_at_the_true_pose(robot):
    tg = make_target(robot.board, robot.camera)
    for q in robot.views[:3]:
        robot.command(q)
        robot.wait_settled()
        f = robot.grab_frame()
        pose = tg.detect(f.left)
        assert pose.valid
        assert np.linalg.norm(pose.position - f.truth["board_position"]) < 2e-3
        ang = Rotation.from_matrix(pose.rotation @ f.truth["board_rotation"].T).magnitude()
        assert ang < math.radians(0.5)
        # the nominal model is off: its prediction is not the truth
        p = robot.nominal.predict(q[None], orientation=True).points[0]
        assert np.linalg.norm(p - f.truth["board_position"]) > 2e-3


@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, 1.0), st.integers(3, 12), st.sampled_from([0, 1, 2]))
def test_spread_about_one_axis_only(amplitude, n, axis):
    """Rotations about one camera axis only: the spread is there, the others are zero."""
    ang = np.linspace(-amplitude, amplitude, n)
    rv = np.zeros((n, 3))
    rv[:, axis] = ang
    base = Rotation.from_rotvec([0.3, -0.2, 0.1])
    R = Rotation.from_rotvec(rv) * base
    s = rotation_spread(R.as_rotvec())
    others = [k for k in range(3) if k != axis]
    assert s[axis] > 0.3 * amplitude and np.all(s[others] < 1e-6)


def test_coverage_hints_and_sigma_falls_with_views(robot):
    m = robot.nominal
    q = robot.views[:12]
    rv = Rotation.from_matrix(m.predict(q, orientation=True).rotations).as_rotvec()
    few, many = coverage(m, q[:3], rv[:3], MOUNT), coverage(m, q, rv, MOUNT)
    assert many["mount_sigma"]["translation"] < few["mount_sigma"]["translation"]
    assert "take at least 3" in coverage(m, q[:2], rv[:2], MOUNT)["hints"][0]
    # the same orientation everywhere: a hint for every axis
    same = coverage(m, q[:4], np.repeat(rv[:1], 4, axis=0), MOUNT)
    assert sum("turned about" in h for h in same["hints"]) == 3


def test_outlier_flagged_with_its_reason(tmp_path, robot):
    """A sample whose joints are wrong (a bad reading) is rejected by the calibration and
    the summary flags it with the reason."""
    from viscal.dataset import read_set, write_set
    from viscal.ui.boardsession import BoardSession

    s = BoardSession(robot, robot.nominal, data=str(tmp_path / "b.csv"),
                     history_db=str(tmp_path / "h.sqlite"))
    for q in robot.views[:16]:
        robot.command(q)
        robot.wait_settled()
        s.log_sample()
    cs = read_set(s.data)
    cs.joints[5, 0] += 0.05  # rad: joint 1 misread on sample 5
    write_set(s.data, cs)
    out = s.calibrate("camera+offsets")
    assert 5 in [i for i, _ in out["rejected"]]
    rows = s.summary()["samples"]
    assert rows[5]["outlier"] and all(r["outlier"] is None for r in rows if r["index"] != 5)


def test_cli_serve_board_robot(tmp_path):
    """``viscal serve --robot sim:panda-board`` serves the board pages (a real process)."""
    import json
    import os
    import subprocess
    import sys
    import urllib.request

    from pathlib import Path

    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-m", "viscal.cli", "serve", "--robot", "sim:panda-board",
                          "--data", str(tmp_path / "v.csv"), "--db", str(tmp_path / "h.sqlite"),
                          "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    try:
        line = p.stdout.readline()
        assert line.startswith("viscal serve: http://127.0.0.1:"), (line, p.stderr.read())
        base = line.split()[2].rsplit("/live", 1)[0]
        state = json.load(urllib.request.urlopen(base + "/api/state", timeout=30))
        assert state["kind"] == "board" and state["setup"] == "eye-in-hand"
        assert "board live" in urllib.request.urlopen(base + "/live", timeout=30).read().decode()
    finally:
        p.terminate()
        p.wait(timeout=30)


def test_corners_of_a_row_never_written_are_dropped(tmp_path, robot):
    """A crash after the corners but before the set's row: the next sample takes the
    index and the set reads with its sidecar."""
    from viscal.corners import CornerWriter, read_corners, set_corners
    from viscal.dataset import read_set
    from viscal.ui.boardsession import BoardSession

    s = BoardSession(robot, robot.nominal, data=str(tmp_path / "b.csv"))
    robot.command(robot.views[0])
    robot.wait_settled()
    s.log_sample()
    with CornerWriter(tmp_path / "b.corners.csv", robot.camera, resume=True) as cw:
        cw.append(1, [0, 1, 2, 3], np.ones((4, 2)), np.zeros((4, 3)))  # the orphan
    assert s.log_sample()["index"] == 1
    cs = read_set(s.data)
    c = set_corners(cs)
    assert len(cs) == 2 and sorted(set(c.sample.tolist())) == [0, 1]
    assert not np.any(read_corners(tmp_path / "b.corners.csv").uv == 1.0)
