"""Issue 11's invariance targets on real URDFs: pybullet's Franka Panda with an added camera
and board (eye-in-hand, eye-to-hand; ``tests/data/panda/``) and the real TIAGo data.

* The exported URDF moves no link the data did not see: with only the camera mount wrong,
  the tool centre point ``panda_grasptarget`` stays where it was (0.1 mm).
* The answer does not depend on which link of one rigid body names the target.
* A camera fixed in the world is the ``camera`` group.

Before issue 11's fix most of these failed (measured; ``bench/README.md``, "before the
fix"); they pass since.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import (PANDA, SETUPS, TCP, exported_vs_truth, panda, simulate,  # noqa: E402
                         strip_pose, unseen_links)
from viscal.calibrate.engine import calibrate_set  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.errors import ModelError  # noqa: E402
from viscal.robots import load_model, save_model  # noqa: E402
from viscal.robots.urdf import URDF, export_urdf, link_poses  # noqa: E402
from viscal.sim.handeye import DEG, mount_error  # noqa: E402

TIAGO = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago-eye-hand"
VISCAL = str(Path(sys.executable).with_name("viscal"))
ISSUE = "issue 11: "


# ----- the fixtures and the tools that measure ------------------------------------------------

def test_variants_are_the_original_urdf_plus_added_links():
    original = (PANDA / "panda.urdf").read_text()
    head = original[:original.rindex("</robot>")]
    for name in ("panda_eye_in_hand.urdf", "panda_eye_to_hand.urdf"):
        text = (PANDA / name).read_text()
        assert text.startswith(head) and text.endswith("</robot>\n")
        u = URDF(PANDA / name)
        assert {"camera_link", "camera_optical_frame", "board_link"} <= u.links
        assert u.links - URDF(PANDA / "panda.urdf").links == {"camera_link", "camera_optical_frame",
                                                              "board_link"}
    assert "Apache License" in (PANDA / "LICENSE.txt").read_text()


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_link_poses_reproduce_the_hand_eye_model(setup):
    """The whole-tree forward kinematics and the two-chain model agree on the board's pose
    in the camera's optical frame, at random configurations."""
    m = panda(setup)
    q = np.random.default_rng(3).uniform(m.joint_limits[:, 0], m.joint_limits[:, 1], (50, 7))
    p = link_poses(SETUPS[setup]["urdf"], dict(zip(m.joint_names, q.T)),
                   ["camera_optical_frame", "board_link"])
    rel = np.linalg.inv(p["camera_optical_frame"]) @ p["board_link"]
    pred = m.predict(q, orientation=True)
    np.testing.assert_allclose(rel[:, :3, 3], pred.points, atol=1e-12)
    np.testing.assert_allclose(rel[:, :3, :3], pred.rotations, atol=1e-12)


def test_link_poses_follow_mimic_and_prismatic_joints():
    urdf = PANDA / "panda.urdf"
    p = link_poses(urdf, {"panda_finger_joint1": np.array([0.0, 0.03])},
                   ["panda_leftfinger", "panda_rightfinger", "panda_hand"], root="panda_hand")
    gap = p["panda_leftfinger"][:, :3, 3] - p["panda_rightfinger"][:, :3, 3]
    np.testing.assert_allclose(gap[:, 1], [0.0, 0.06], atol=1e-15)  # the mimic finger follows
    np.testing.assert_allclose(p["panda_hand"], np.broadcast_to(np.eye(4), (2, 4, 4)))
    with pytest.raises(ModelError, match="no joint 'nope'"):
        link_poses(urdf, {"nope": np.zeros(1)})
    with pytest.raises(ModelError, match="not below"):
        link_poses(urdf, {}, ["panda_link0"], root="panda_hand")


@settings(max_examples=20, deadline=None)
@given(st.floats(0.0, 0.05), st.floats(0.0, 0.2), st.integers(0, 2**31))
def test_mount_error_has_the_asked_size(translation, rotation, seed):
    m = panda("eye-in-hand")
    e = mount_error(m, "camera_joint", translation, rotation, np.random.default_rng(seed))
    d = np.array([e[f"camera_joint.{k}"] for k in ("dx", "dy", "dz")])
    assert np.linalg.norm(d) == pytest.approx(translation, abs=1e-15)
    r = Rotation.from_euler("ZYX", [e[f"camera_joint.{k}"] for k in ("drz", "dry", "drx")])
    assert r.magnitude() == pytest.approx(rotation, abs=1e-12)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand", "eye-to-hand-link"])
def test_simulated_sets_see_the_board_with_the_stated_noise(setup):
    nominal, truth, errors, cs = simulate(setup, "camera+offsets+target", n=80, seed=2)
    assert len(cs) == 80 and cs.rotations() is not None
    lo, hi = nominal.joint_limits.T
    assert ((cs.joints > lo) & (cs.joints < hi)).all()
    pred = truth.predict(cs.joints, orientation=True)
    if "view_link" not in SETUPS[setup]:
        assert (pred.points[:, 2] > 0.2).all()
    noise = cs.measured - pred.points
    assert 0.0008 < noise.std() < 0.0012  # 1 mm per axis
    offsets = [v for k, v in errors.items() if k.endswith(".offset")]
    assert len(offsets) == 7 and max(map(abs, offsets)) <= 0.5 * DEG
    assert {"camera_joint.dx", "board_joint.dx"} <= set(errors)
    # the nominal model is measurably wrong; the truth explains the data to the noise
    assert np.sqrt(np.mean(np.sum((nominal.predict(cs.joints).points - cs.measured) ** 2, 1))) > 0.005


# ----- (a) the exported URDF moves no link the data did not see -------------------------------

def _fit(model, cs, free):
    mode = "complete" if free is None else "custom"
    return calibrate_set(model, cs, mode, select(model, mode, free=free))


SETUP_PARAMS = ["eye-in-hand", "eye-to-hand", "eye-to-hand-link"]


@pytest.mark.parametrize("setup", SETUP_PARAMS)
def test_mount_calibration_leaves_the_tcp_where_it_was(setup):
    """Only the camera mount wrong, mounts calibrated (camera, target): the exported URDF's
    tool centre point in the base frame, at 20 configurations, is the truth's to 0.1 mm."""
    nominal, truth, _, cs = simulate(setup, "camera", n=60, seed=0)
    res = _fit(nominal, cs, ["camera", "target"])
    assert res.after["rms"] < 0.0025
    vs_truth, vs_original = exported_vs_truth(res.model, truth, setup)
    assert vs_truth[TCP][0] < 1e-4 and vs_original[TCP][0] < 1e-4
    assert max(v[0] for v in vs_truth.values()) < 1e-4  # every link off the two paths


@pytest.mark.parametrize("pose", [True, False], ids=["pose", "point"])
@pytest.mark.parametrize("setup", SETUP_PARAMS)
def test_level_a_puts_no_correction_on_the_grippers_joints(setup, pose):
    """Level a (offsets, camera, target) with only the camera wrong: the joint-offset
    estimates move the TCP in the base frame by their noise, but nothing else may move it
    -- in the frame of the last moving link (panda_link7) it is the truth's to 0.1 mm."""
    nominal, truth, _, cs = simulate(setup, "camera", n=60, seed=0)
    model = nominal if pose else panda(setup, pose=False)
    res = _fit(model, cs if pose else strip_pose(cs), ["offsets", "camera", "target"])
    hand, _ = exported_vs_truth(res.model, truth, setup, links=[TCP], root="panda_link7")
    assert hand[TCP][0] < 1e-4 and hand[TCP][1] < 1e-4


def test_unseen_links_are_off_both_paths():
    assert unseen_links("eye-in-hand") == ["panda_grasptarget", "panda_hand", "panda_leftfinger",
                                           "panda_rightfinger"]
    assert unseen_links("eye-to-hand") == ["panda_grasptarget", "panda_leftfinger",
                                           "panda_rightfinger"]


# ----- (c) a camera fixed in the world is the camera group -----------------------------------

def test_world_camera_mount_is_the_camera_group():
    m = panda("eye-to-hand")
    groups = {i.name: i.group for i in m.infos}
    assert groups["camera_joint.dx"] == "camera" and groups["camera_joint.drz"] == "camera"


def _write_case(tmp_path, setup, case="camera"):
    nominal, _, _, cs = simulate(setup, case, n=60, seed=0)
    point = panda(setup, pose=False)
    save_model(point, tmp_path / "m.yaml")
    cs = strip_pose(cs)
    cs.meta["robot"] = str(tmp_path / "m.yaml")
    write_set(tmp_path / "s.csv", cs)
    return tmp_path / "m.yaml", tmp_path / "s.csv"


def _calibrate(model, data, free, tmp_path):
    return subprocess.run([VISCAL, "calibrate", str(data), "--robot", str(model), "--mode",
                           "custom", "--free", free, "-o", str(tmp_path / "cal.yaml")],
                          capture_output=True, text=True)


def test_cli_level_a_on_eye_to_hand_with_an_optical_frame(tmp_path):
    model, data = _write_case(tmp_path, "eye-to-hand")
    r = _calibrate(model, data, "offsets,camera,target", tmp_path)
    assert r.returncode == 0, r.stderr
    edited = export_urdf(load_model(tmp_path / "cal.yaml"), SETUPS["eye-to-hand"]["urdf"],
                         tmp_path / "cal.urdf")
    assert {"camera_joint", "camera_optical_joint"} & set(edited)
    assert "panda_joint8" not in edited and "panda_hand_joint" not in edited


def test_cli_level_a_accepted_for_eye_to_hand_without_an_optical_frame(tmp_path):
    model, data = _write_case(tmp_path, "eye-to-hand-link")
    r = _calibrate(model, data, "offsets,camera,target", tmp_path)
    assert r.returncode == 0, r.stderr


def test_mount_keeps_priority_over_joint_offsets_with_a_glob():
    """Data with zero joint offsets; the world camera's yaw about the base z axis and the
    joint-1 offset are confounded: the mount must be kept, the offset held."""
    nominal = panda("eye-to-hand-link", pose=False)
    _, truth, _, cs = simulate("eye-to-hand-link", "camera", n=60, seed=0)
    res = _fit(nominal, strip_pose(cs), ["offsets", "camera_joint.*", "target"])
    status = {p.name: p.status for p in res.parameters}
    assert status["panda_joint1.offset"] == "held"
    assert all(status[f"camera_joint.{k}"] == "free" for k in ("dx", "dy", "dz", "drx", "dry", "drz"))


# ----- (b) the target's link name does not matter (real TIAGo data) ---------------------------

@pytest.mark.skipif(not TIAGO.exists() and not os.environ.get("CI"),
                    reason="shared/ (the TIAGo data) is not beside this checkout")
def test_tiago_heldout_error_does_not_depend_on_the_target_link_name():
    from invariance import tiago_heldout
    a7 = tiago_heldout("arm_7_link", "a", pose=False, only_fold=0)[0]
    ht = tiago_heldout("hand_tool_link", "a", pose=False, only_fold=0)[0]
    assert abs(a7 - ht) < 1e-4, (a7, ht)
