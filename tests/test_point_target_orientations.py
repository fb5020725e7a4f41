"""Orientations are never dropped silently (issue 24, item 6): a set with ``rx, ry, rz``
and a model whose target is a point -- calibrate (and report) use them, giving the target
an orientation, and say so in one line; ``--position-only`` keeps the point and says the
orientations are not used; ``evaluate`` says they are not evaluated."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import PANDA  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.robots import load_model, save_model  # noqa: E402
from viscal.robots.urdf import model_from_urdf  # noqa: E402
from viscal.sim.handeye import scenario  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("point")
    urdf = PANDA / "panda_eye_in_hand.urdf"
    pose = model_from_urdf(urdf, "camera_optical_frame", "board_link", target_pose=True,
                           setup="eye-in-hand")
    _, _, cs = scenario(pose, "camera+offsets+target", "camera_joint", "board_joint", n=40, seed=2)
    write_set(d / "set.csv", cs)
    point = model_from_urdf(urdf, "camera_optical_frame", "board_link", setup="eye-in-hand")
    assert not point.fixture.oriented and cs.rotations() is not None
    save_model(point, d / "point.yaml")
    save_model(pose, d / "pose.yaml")
    return d


def test_calibrate_uses_the_orientations_and_says_so(files):
    d = files
    r = run("calibrate", d / "set.csv", "--robot", d / "point.yaml", "--mode", "custom",
            "--free", "offsets,camera,target", "--no-record", "--json", "-o", d / "cal.yaml")
    assert r.returncode == 0, r.stderr
    same = run("calibrate", d / "set.csv", "--robot", d / "pose.yaml", "--mode", "custom",
               "--free", "offsets,camera,target", "--no-record", "--json")
    assert "note:" not in same.stderr
    notes = [t for t in r.stderr.splitlines() if "note:" in t]
    assert len(notes) == 1 and "has target orientations (rx, ry, rz)" in notes[0]
    assert "calibrating with them" in notes[0] and "--position-only" in notes[0]
    out = json.loads(r.stdout)
    assert "rotation" in out["errors"]["after"]["train"]
    assert out["errors"]["after"]["train"]["rotation"]["rms"] < np.radians(0.5)
    assert load_model(d / "cal.yaml").fixture.oriented
    # the board joint's rotation is now determined by the data (it was not from points alone)
    free = {p["name"]: p for p in out["parameters"] if p["free"]}
    assert free["board_joint.drz"]["decided_by"] == "data"
    # the same calibration as with the model made with --target-pose
    ref = {p["name"]: p["value"] for p in json.loads(same.stdout)["parameters"]}
    for name, p in free.items():
        assert p["value"] == pytest.approx(ref[name], abs=1e-9), name


def test_position_only_keeps_the_point_and_says_so(files):
    d = files
    r = run("calibrate", d / "set.csv", "--robot", d / "point.yaml", "--mode", "custom",
            "--free", "camera,target", "--no-record", "--json", "--position-only")
    assert r.returncode == 0, r.stderr
    notes = [t for t in r.stderr.splitlines() if "note:" in t]
    assert len(notes) == 1 and "--position-only: they are not used" in notes[0]
    assert "rotation" not in json.loads(r.stdout)["errors"]["after"]["train"]


def test_report_says_so_and_evaluate_says_they_are_not_evaluated(files):
    d = files
    r = run("report", d / "set.csv", "--robot", d / "point.yaml", "--mode", "custom",
            "--free", "camera,target", "-o", d / "rep")
    assert r.returncode == 0, r.stderr
    assert "viscal report: note:" in r.stderr and "calibrating with them" in r.stderr
    r = run("evaluate", d / "set.csv", "--robot", d / "point.yaml")
    assert r.returncode == 0, r.stderr
    assert "target orientations are not evaluated" in r.stdout
