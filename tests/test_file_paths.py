"""Paths inside a file are the file's (issue 24, item 5): a model file's ``meta.urdf``
resolves against the model file's folder, so ``calibrate --tf-yaml`` and ``model
to-urdf`` give the same result from any working directory -- the ROS commands name the
URDF's links (``--frame-id panda_link8``), never a joint (``panda_hand_joint (child
frame)``, what a URDF not found used to give); a ROS 2 robot file's model is found
beside it; a model whose URDF really moved refuses ``--tf-yaml`` instead of naming frames
after joints."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import PANDA  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.robots import load_model  # noqa: E402
from viscal.sim.handeye import scenario  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))


def run(*args, cwd):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def franka(tmp_path_factory):
    """A folder ``franka/`` with robot.urdf, model.yaml (made inside it), a set and a
    calibration made from inside it."""
    root = tmp_path_factory.mktemp("paths")
    d = root / "franka"
    d.mkdir()
    shutil.copy(PANDA / "panda_eye_in_hand.urdf", d / "robot.urdf")
    r = run("model", "from-urdf", "robot.urdf", "--camera-link", "camera_optical_frame",
            "--target-link", "board_link", "--target-pose", "--setup", "eye-in-hand",
            "-o", "model.yaml", cwd=d)
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load((d / "model.yaml").read_text())["meta"]["urdf"] == "robot.urdf"
    nominal = load_model(d / "model.yaml")
    _, _, cs = scenario(nominal, "camera+offsets+target", "camera_joint", "board_joint", n=30, seed=1)
    cs.meta["robot"] = "model.yaml"
    write_set(d / "set.csv", cs)
    return root


def test_calibrate_tf_yaml_is_the_same_from_any_directory(franka):
    outs = {}
    for cwd, prefix in ((franka / "franka", ""), (franka, "franka/"), (franka.parent, None)):
        pre = prefix if prefix is not None else str(franka / "franka") + "/"
        r = run("calibrate", f"{pre}set.csv", "--robot", f"{pre}model.yaml", "--mode", "custom",
                "--free", "camera,target", "--no-record", "--tf-yaml", cwd / "tf.yaml",
                "-o", cwd / "cal.yaml", cwd=cwd)
        assert r.returncode == 0, r.stderr
        outs[cwd] = (cwd / "tf.yaml").read_text()
        doc = yaml.safe_load(outs[cwd])
        parents = {t["role"]: t["parent"] for t in doc["transforms"]}
        assert parents == {"camera": "panda_link8", "target": "panda_link0"}, parents
        assert "(child frame)" not in outs[cwd]
        # the calibrated model names the URDF relative to its own folder
        meta = yaml.safe_load((cwd / "cal.yaml").read_text())["meta"]
        assert (cwd / meta["urdf"]).resolve() == (franka / "franka" / "robot.urdf").resolve()
    assert len(set(outs.values())) == 1


def test_to_urdf_is_the_same_from_any_directory(franka):
    d = franka / "franka"
    r = run("calibrate", "set.csv", "--robot", "model.yaml", "--mode", "custom", "--free",
            "camera,target", "--no-record", "-o", "cal.yaml", cwd=d)
    assert r.returncode == 0, r.stderr
    texts = set()
    for cwd, path in ((d, "cal.yaml"), (franka, "franka/cal.yaml"), (franka.parent, d / "cal.yaml")):
        r = run("model", "to-urdf", path, "-o", cwd / "out.urdf", "--tf-yaml", cwd / "tf2.yaml",
                cwd=cwd)
        assert r.returncode == 0, r.stderr
        assert "camera_joint" in r.stdout
        texts.add(((cwd / "out.urdf").read_text(), (cwd / "tf2.yaml").read_text()))
    assert len(texts) == 1


def test_a_model_whose_urdf_moved_refuses_tf_yaml(franka, tmp_path):
    shutil.copy(franka / "franka" / "model.yaml", tmp_path / "model.yaml")  # robot.urdf not beside
    shutil.copy(franka / "franka" / "set.csv", tmp_path / "set.csv")
    r = run("calibrate", "set.csv", "--robot", "model.yaml", "--mode", "custom", "--free",
            "camera,target", "--no-record", "--tf-yaml", "tf.yaml", "-o", "cal.yaml", cwd=tmp_path)
    assert r.returncode == 2
    assert "cannot read the model's URDF" in r.stderr and "relative to its own folder" in r.stderr
    assert not (tmp_path / "tf.yaml").exists() and not (tmp_path / "cal.yaml").exists()


def test_a_ros2_robot_file_finds_its_model_beside_it(tmp_path, monkeypatch):
    pytest.importorskip("cyclonedds")
    from viscal.capture.backends.ros2.config import read_robot_config, write_robot_config
    from viscal.robots import load_robot, save_model
    from viscal.sim.robot import SimRobot
    from viscal.capture.backends.ros2.simnode import sim_config
    d = tmp_path / "robot"
    d.mkdir()
    save_model(load_robot("robonaut-a"), d / "model.yaml")
    write_robot_config(d / "R.yaml", sim_config(SimRobot("robonaut-a", surroundings=False),
                                                "robonaut-a"))
    text = (d / "R.yaml").read_text()
    line = next(t for t in text.splitlines() if t.startswith("robot:"))
    (d / "R.yaml").write_text(text.replace(line, "robot: model.yaml"))
    (tmp_path / "model.yaml").write_text("not the model\n")  # one in the working directory
    monkeypatch.chdir(tmp_path)
    cfg = read_robot_config("robot/R.yaml")
    assert Path(cfg.robot).resolve() == (d / "model.yaml").resolve()
