"""``viscal model from-urdf --setup head|eye-in-hand|eye-to-hand`` and the mount joints, on
the Panda fixtures (tests/data/panda/): the groups each setup gives, the checks against the
URDF (exit 2 naming the URDF and the joint), the model file round trip, ``model show``, and
a calibration through the CLI per setup whose correction lands on the named mounts."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import PANDA, SETUPS, TCP, exported_vs_truth, panda  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.errors import ModelError  # noqa: E402
from viscal.robots import load_model, save_model  # noqa: E402
from viscal.robots.urdf import export_urdf, model_from_urdf  # noqa: E402
from viscal.sim.handeye import scenario  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))
EIH, ETH = PANDA / "panda_eye_in_hand.urdf", PANDA / "panda_eye_to_hand.urdf"
FILES = {"eye-in-hand": EIH, "eye-to-hand": ETH}


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


def groups(model):
    out = {}
    for i in model.infos:
        out.setdefault(i.group, set()).add(i.element)
    return out


def from_urdf(urdf, *extra, out):
    return run("model", "from-urdf", urdf, "--camera-link", "camera_optical_frame",
               "--target-link", "board_link", "--target-pose", *extra, "-o", out)


# ----- groups ---------------------------------------------------------------------------------

@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_a_named_setup_has_one_mount_joint_per_chain(setup):
    m = model_from_urdf(FILES[setup], "camera_optical_frame", "board_link", target_pose=True,
                        setup=setup)
    g = groups(m)
    assert g["camera"] == {"camera_joint"} and g["target"] == {"board_joint"}
    # the optical frame's fixed rotation, the flange and the hand are geometry; the fixture
    # offset is the board joint's correction twice, so it is geometry too
    assert {"camera_optical_joint", "fixture"} <= g["geometry"]
    assert m.meta["setup"] == setup
    assert (m.meta["camera_joint"], m.meta["target_joint"]) == ("camera_joint", "board_joint")


def test_the_head_setup_is_the_automatic_assignment():
    for setup in ("eye-in-hand", "eye-to-hand"):
        m = model_from_urdf(FILES[setup], "camera_optical_frame", "board_link",
                            target_pose=True)
        assert [i.group for i in m.infos] == [i.group for i in panda(setup).infos]
        assert m.meta["setup"] == "head" and "camera_joint" not in m.meta
    g = groups(panda("eye-in-hand"))
    assert g["camera"] == {"panda_joint8", "camera_joint", "camera_optical_joint"}
    assert g["target"] == {"board_joint", "fixture"}


def test_an_eye_named_by_the_camera_link_has_the_same_mount():
    m = model_from_urdf(ETH, "camera_link", "board_link", setup="eye-to-hand")
    assert groups(m)["camera"] == {"camera_joint"}


def test_a_named_mount_joint_in_the_head_setup():
    m = model_from_urdf(EIH, "camera_optical_frame", "board_link", camera_joint="camera_joint")
    g = groups(m)
    assert g["camera"] == {"camera_joint"} and g["target"] == {"board_joint", "fixture"}
    assert m.meta == {**m.meta, "setup": "head", "camera_joint": "camera_joint"}
    assert "target_joint" not in m.meta


def test_model_file_round_trip_keeps_setup_mounts_and_groups(tmp_path):
    r = from_urdf(ETH, "--setup", "eye-to-hand", out=tmp_path / "m.yaml")
    assert r.returncode == 0, r.stderr
    assert "camera mount camera_joint; target mount board_joint" in r.stdout
    m = load_model(tmp_path / "m.yaml")
    assert m.meta["setup"] == "eye-to-hand" and m.meta["target_joint"] == "board_joint"
    assert m.fixture.group == "geometry"
    direct = model_from_urdf(ETH, "camera_optical_frame", "board_link", target_pose=True,
                             setup="eye-to-hand")
    assert [(i.name, i.group) for i in m.infos] == [(i.name, i.group) for i in direct.infos]
    save_model(m, tmp_path / "again.yaml")
    assert (tmp_path / "again.yaml").read_text() == (tmp_path / "m.yaml").read_text()


def test_a_bad_fixture_group_in_a_model_file_is_refused(tmp_path):
    save_model(panda("eye-in-hand"), tmp_path / "m.yaml")
    text = (tmp_path / "m.yaml").read_text().replace("  name: fixture\n", "  name: fixture\n  group: camera\n")
    assert "group: camera" in text
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(ModelError, match="fixture group 'camera'"):
        load_model(tmp_path / "bad.yaml")


# ----- checks against the URDF ------------------------------------------------------------------

@pytest.mark.parametrize("urdf, extra, words", [
    (EIH, ["--setup", "eye-to-hand"], ["--setup eye-to-hand", "target chain", "board_joint",
                                       "no moving joint"]),
    (ETH, ["--setup", "eye-in-hand"], ["--setup eye-in-hand", "camera chain", "camera_joint",
                                       "no moving joint", "--setup eye-to-hand?"]),
    (EIH, ["--camera-joint", "panda_joint7"], ["--camera-joint 'panda_joint7'", "revolute",
                                               "fixed joint"]),
    (EIH, ["--camera-joint", "board_joint"], ["'board_joint' is not on the camera chain",
                                              "camera_optical_joint"]),
    (EIH, ["--target-joint", "nope"], ["--target-joint 'nope'", "no joint 'nope'"]),
    (ETH, ["--setup", "eye-to-hand", "--target-joint", "camera_joint"],
     ["'camera_joint' is not on the target chain"]),
])
def test_setup_and_mount_joint_errors_exit_2_naming_urdf_and_joint(tmp_path, urdf, extra, words):
    r = from_urdf(urdf, *extra, out=tmp_path / "m.yaml")
    assert r.returncode == 2 and not (tmp_path / "m.yaml").exists()
    msg = r.stderr.strip()
    assert len(msg.splitlines()) == 1 and "Traceback" not in msg
    assert str(urdf) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_a_mount_before_the_last_moving_joint_is_refused(tmp_path):
    urdf = tmp_path / "r.urdf"
    link = "".join(f'<link name="{n}"/>' for n in ("base", "l1", "l2", "l3", "cam", "board",
                                                     "l4", "held"))
    joints = [("j1", "revolute", "base", "l1"), ("mid", "fixed", "l1", "l2"),
              ("j2", "revolute", "l2", "l3"), ("cam_joint", "fixed", "l3", "cam"),
              ("board_joint", "fixed", "base", "board"), ("j4", "revolute", "base", "l4"),
              ("held_joint", "fixed", "l4", "held")]
    body = "".join(f'<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/>'
                   '<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>'
                   + ('<limit lower="-1" upper="1"/>' if t != "fixed" else "") + "</joint>"
                   for n, t, p, c in joints)
    urdf.write_text(f'<robot name="r">{link}{body}</robot>')
    with pytest.raises(ModelError, match="'mid' comes before the camera chain's last moving "
                                         "joint 'j2'") as e:
        model_from_urdf(urdf, "cam", "board", camera_joint="mid")
    assert e.value.path == str(urdf)
    # the link of the camera the child of a moving joint: no mount to calibrate
    with pytest.raises(ModelError, match="'l3' is the child of the moving joint 'j2'"):
        model_from_urdf(urdf, "l3", "board", setup="eye-in-hand")
    assert groups(model_from_urdf(urdf, "cam", "board", setup="eye-in-hand"))["camera"] == {"cam_joint"}
    # both chains move (a head camera and a target in the hand): not eye-in-hand
    with pytest.raises(ModelError, match="the target chain \\(base -> held\\) has moving joint "
                                         "'j4'; in eye-in-hand the target is fixed"):
        model_from_urdf(urdf, "cam", "held", setup="eye-in-hand")
    r = run("model", "from-urdf", urdf, "--camera-link", "cam", "--target-link", "held",
            "--setup", "eye-to-hand", "-o", tmp_path / "m.yaml")
    assert r.returncode == 2 and str(urdf) in r.stderr and "'j1', 'j2'" in r.stderr
    assert groups(model_from_urdf(urdf, "cam", "held"))["target"] == {"held_joint", "fixture"}


def test_a_mount_something_else_hangs_from_is_accepted_with_a_warning(tmp_path):
    r = from_urdf(EIH, "--setup", "eye-in-hand", "--camera-joint", "panda_joint8",
                  out=tmp_path / "m.yaml")
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "'panda_hand_joint' also hangs from 'panda_link8'" in r.stderr
    assert groups(load_model(tmp_path / "m.yaml"))["camera"] == {"panda_joint8"}


# ----- model show ---------------------------------------------------------------------------------

def _show_rows(text):
    rows = {}
    for line in text.splitlines():
        cells = line.split()
        if len(cells) == 6 and cells[2].replace(".", "").replace("-", "").isdigit():
            rows[(cells[0], cells[1])] = cells[4]
    return rows


def test_model_show_lists_every_parameter_with_its_group(tmp_path):
    from_urdf(EIH, "--setup", "eye-in-hand", out=tmp_path / "m.yaml")
    r = run("model", "show", tmp_path / "m.yaml")
    assert r.returncode == 0, r.stderr
    assert "D-H" not in r.stdout  # no empty DH table for a URDF model
    assert "setup eye-in-hand, camera mount camera_joint, target mount board_joint" in r.stdout
    rows = _show_rows(r.stdout)
    m = load_model(tmp_path / "m.yaml")
    assert len(rows) == m.n_params
    assert all(rows[("camera_joint", f)] == "camera" for f in ("dx", "dy", "dz", "drx", "dry", "drz"))
    assert rows[("board_joint", "drz")] == "target" and rows[("fixture", "x")] == "geometry"
    assert rows[("camera_optical_joint", "dx")] == "geometry"
    assert rows[("panda_joint3", "offset")] == "offsets"
    r = run("model", "show", "robonaut-a")
    assert "D-H PARAMETERS" in r.stdout and "eye_mount" in r.stdout
    assert _show_rows(r.stdout)[("eye_mount", "x")] == "camera"


# ----- calibration through the CLI, per setup ---------------------------------------------------

@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_cli_calibration_per_setup_lands_on_the_mount_joints(tmp_path, setup):
    """from-urdf --setup -> a simulated set (camera and board mounts 8 mm / 1.5 deg off,
    joint offsets within 0.5 deg, noise 1 mm / 0.2 deg) -> calibrate --free
    offsets,camera,target: the exported URDF changes the two mount joints and the joint
    offsets only, the mount that moves with the hand is the truth's to 1.5 mm / 0.2 deg in
    the frame of the last moving link, and the tool centre point has not moved there."""
    model_path = tmp_path / "m.yaml"
    assert from_urdf(FILES[setup], "--setup", setup, out=model_path).returncode == 0
    nominal = load_model(model_path)
    truth, errors, cs = scenario(nominal, "camera+offsets+target", "camera_joint",
                                 "board_joint", n=60, seed=0)
    cs.meta["robot"] = str(model_path)
    write_set(tmp_path / "s.csv", cs)
    r = run("calibrate", tmp_path / "s.csv", "--robot", model_path, "--mode", "custom",
            "--free", "offsets,camera,target", "-o", tmp_path / "cal.yaml")
    assert r.returncode == 0, r.stderr
    cal = load_model(tmp_path / "cal.yaml")
    assert cal.meta["setup"] == setup
    edited = set(export_urdf(cal, FILES[setup], tmp_path / "cal.urdf"))
    assert {"camera_joint", "board_joint"} <= edited
    assert not edited & {"panda_joint8", "panda_hand_joint", "camera_optical_joint"}
    assert np.allclose([cal.value(f"fixture.{k}") for k in ("x", "y", "z", "rx", "ry", "rz")], 0)
    hand = "camera_optical_frame" if setup == "eye-in-hand" else "board_link"
    key = "eye-in-hand" if setup == "eye-in-hand" else "eye-to-hand"
    assert SETUPS[key]["urdf"] == FILES[setup]
    vs, _ = exported_vs_truth(cal, truth, key, links=[hand, TCP], root="panda_link7",
                              workdir=str(tmp_path))
    assert vs[hand][0] < 1.5e-3 and vs[hand][1] < np.radians(0.2), vs
    assert vs[TCP][0] < 1e-4 and vs[TCP][1] < 1e-6, vs
