"""Issue 15's outputs on the Panda (``tests/data/panda/``): rotation errors for training and
held-out samples, the mounts as transforms in their parent links, ``--tf-yaml``, the
closed-form hand-eye estimate, and ``viscal report --mode custom --free ... --test``."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import SETUPS, panda, simulate  # noqa: E402
from viscal.calibrate import closedform  # noqa: E402
from viscal.calibrate.mounts import difference, mount_elements, mounts, segment  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.robots import load_model, save_model  # noqa: E402
from viscal.robots.urdf import link_poses  # noqa: E402
from viscal.sim.handeye import DEG, scenario  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))
FREE = "offsets,camera,target"


def run(*args, cwd=None):
    out = subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, cwd=cwd)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture(scope="module", params=["eye-in-hand", "eye-to-hand"])
def panda_sets(request, tmp_path_factory):
    """(setup, folder) with the nominal model, a training and a test set of board poses
    (camera, offsets and board wrong; 1 mm, 0.2 deg noise)."""
    setup = request.param
    d = tmp_path_factory.mktemp(setup)
    nominal, truth, _, cs = simulate(setup, "camera+offsets+target", n=60, seed=4)
    save_model(nominal, d / "nominal.yaml")
    write_set(d / "train.csv", cs.subset(np.arange(40)))
    write_set(d / "test.csv", cs.subset(np.arange(40, 60)))
    return setup, d, truth


def _angles(model, cs):
    """Rotation angles by the trace formula (independent of viscal.calibrate.evaluate)."""
    pred = model.predict(cs.joints, orientation=True).rotations
    meas = Rotation.from_rotvec(cs.rotations()).as_matrix()
    cos = (np.einsum("nij,nij->n", pred, meas) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def test_rotation_errors_for_training_and_held_out_samples(panda_sets):
    setup, d, _ = panda_sets
    out = json.loads(run("calibrate", d / "train.csv", "--robot", d / "nominal.yaml", "--mode",
                         "custom", "--free", FREE, "--test", d / "test.csv", "-o", d / "cal.yaml",
                         "--json"))
    cal = load_model(d / "cal.yaml")
    from viscal.dataset import read_set
    for part, name in (("train", "train.csv"), ("test", "test.csv")):
        ang = _angles(cal, read_set(d / name, cal.joint_names))
        rot = out["errors"]["after"][part]["rotation"]
        assert rot["n"] == len(ang)
        assert rot["rms"] == pytest.approx(np.sqrt(np.mean(ang ** 2)), rel=1e-6, abs=1e-9)
        assert rot["mean"] == pytest.approx(ang.mean(), rel=1e-6, abs=1e-9)
        assert rot["median"] == pytest.approx(np.median(ang), rel=1e-6, abs=1e-9)
        assert rot["max"] == pytest.approx(ang.max(), rel=1e-6, abs=1e-9)
        # the position statistics stay where they were, beside it
        assert {"n", "mean", "median", "rms", "max"} <= set(out["errors"]["after"][part])
        before = out["errors"]["before"][part]["rotation"]
        assert before["n"] == len(ang) and before["rms"] > 2 * rot["rms"]
    # 0.2 deg per axis of noise: the calibrated rotation error is at that level
    assert 0.1 * DEG < out["errors"]["after"]["test"]["rotation"]["rms"] < 0.6 * DEG
    text = run("calibrate", d / "train.csv", "--robot", d / "nominal.yaml", "--mode", "custom",
               "--free", FREE, "--test", d / "test.csv")
    assert "Rotation errors" in text and "after,  held-out samples" in text.split("Rotation errors")[1]
    ev = json.loads(run("evaluate", d / "test.csv", "--robot", d / "cal.yaml", "--json"))
    assert ev["errors"]["rotation"]["rms"] == pytest.approx(
        out["errors"]["after"]["test"]["rotation"]["rms"], rel=1e-9)
    assert "rotation_error" in ev["per_sample"][0]


def test_mount_printout_matches_the_exported_urdf(panda_sets):
    setup, d, truth = panda_sets
    out = json.loads(run("calibrate", d / "train.csv", "--robot", d / "nominal.yaml", "--mode",
                         "custom", "--free", FREE, "-o", d / "cal2.yaml", "--json"))
    run("model", "to-urdf", d / "cal2.yaml", "-o", d / "cal2.urdf")
    cam = out["mounts"]["camera"]
    assert cam["child"] == "camera_optical_frame"
    assert cam["parent"] == ("panda_link8" if setup == "eye-in-hand" else "panda_link0")
    pose = link_poses(d / "cal2.urdf", {}, [cam["child"]], root=cam["parent"])[cam["child"]][0]
    np.testing.assert_allclose(pose[:3, 3], cam["xyz"], atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(cam["quaternion"]).as_matrix(), pose[:3, :3],
                               atol=1e-12)
    np.testing.assert_allclose(Rotation.from_euler("xyz", cam["rpy"]).as_matrix(), pose[:3, :3],
                               atol=1e-12)
    # and the calibrated mount is the true one to within the noise (mm, tenths of a degree)
    tm = mounts(truth)["camera"]
    t, r = difference(tm.matrix, pose) if tm.parent == cam["parent"] else (0.0, 0.0)
    assert t < 0.003 and r < 0.7 * DEG  # up to the unseparable last-joint offset (0.5 deg)
    text = run("calibrate", d / "train.csv", "--robot", d / "nominal.yaml", "--mode", "custom",
               "--free", FREE)
    assert f"camera: camera_optical_frame in {cam['parent']}" in text
    assert "Closed-form hand-eye cross-check" in text
    cf = out["closed_form"]
    assert cf["setup"] == setup and cf["method"] in closedform.METHODS
    assert cf["from_calibrated"]["camera"]["translation"] < 0.02


def test_tf_yaml_parses_and_matches_the_mounts(panda_sets):
    setup, d, _ = panda_sets
    out = json.loads(run("calibrate", d / "train.csv", "--robot", d / "nominal.yaml", "--mode",
                         "custom", "--free", FREE, "-o", d / "cal3.yaml", "--tf-yaml",
                         d / "tf-calibrate.yaml", "--json"))
    run("model", "to-urdf", d / "cal3.yaml", "-o", d / "cal3.urdf", "--tf-yaml", d / "tf.yaml")
    for name in ("tf.yaml", "tf-calibrate.yaml"):
        doc = yaml.safe_load((d / name).read_text())
        assert doc["viscal-tf"] == 1
        by_role = {t["role"]: t for t in doc["transforms"]}
        assert set(by_role) == {"camera", "target"}
        cam = by_role["camera"]
        np.testing.assert_allclose(cam["xyz"], out["mounts"]["camera"]["xyz"], atol=1e-12)
        np.testing.assert_allclose(cam["quaternion"], out["mounts"]["camera"]["quaternion"],
                                   atol=1e-12)
        ros1 = cam["ros1"].split()
        assert ros1[:3] == ["rosrun", "tf2_ros", "static_transform_publisher"]
        np.testing.assert_allclose([float(v) for v in ros1[3:10]], cam["xyz"] + cam["quaternion"])
        assert ros1[10:] == [cam["parent"], cam["child"]]
        assert f"--frame-id {cam['parent']} --child-frame-id {cam['child']}" in cam["ros2"]
        launch = yaml.safe_load(doc["launch_yaml"])["launch"]
        assert [n["node"]["exec"] for n in launch] == ["static_transform_publisher"] * 2
        tree = ast.parse(doc["launch_py"])
        assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
                   for n in tree.body)


def test_report_custom_free_test_end_to_end(panda_sets):
    setup, d, _ = panda_sets
    rep = d / "report"
    line = run("report", d / "train.csv", "--robot", d / "nominal.yaml", "--mode", "custom",
               "--free", FREE, "--test", d / "test.csv", "-o", rep)
    assert "held-out" in line
    html = (rep / "report.html").read_text()
    for needle in ("id='rotation-errors'", "after, held-out samples", "Joints: offsets",
                   "Mounts: camera and target", "id='mounts'", "id='closed-form'",
                   "fig-correlation", "fig-rotation"):
        assert needle in html, needle
    assert "<h2>DH parameters</h2>" not in html
    assert (rep / "correlation.png").stat().st_size > 1000
    assert (rep / "rotation.png").stat().st_size > 1000


@settings(max_examples=8, deadline=None)
@given(st.sampled_from(["eye-in-hand", "eye-to-hand"]), st.integers(0, 2**16),
       st.floats(0.0, 0.03), st.floats(0.0, 5 * DEG))
def test_closed_form_is_exact_on_noise_free_data(setup, seed, size, angle):
    """Without noise and with the nominal joints right, every OpenCV method gives the true
    mounts, and the start it makes reproduces them through the model's parameters."""
    nominal = panda(setup)
    s = SETUPS[setup]
    truth, _, cs = scenario(nominal, "camera+offsets+target", s["camera_joint"], s["target_joint"],
                            n=12, seed=seed, mount=(size, angle), offsets=0.0, noise=(0.0, 0.0))
    cf = closedform.estimate(nominal, cs.joints, cs.measured, cs.rotations())
    assert cf.setup == setup and not cf.failed
    assert len(cf.estimates) == len(closedform.METHODS)
    true_c = segment(truth, "camera", cf.starts[0])
    true_t = segment(truth, "target", cf.starts[1])
    for e in cf.estimates:
        for got, want in ((e.camera, true_c), (e.target, true_t)):
            t, r = difference(got, want)
            assert t < 1e-6 and r < 1e-6, (e.method, t, r)
    free = [n for n in nominal.names if nominal.infos[nominal.index[n]].group in ("camera", "target")]
    values, _ = closedform.start_values(nominal, cs.joints, cs.measured, cs.rotations(), free, cf)
    if size > 1e-4 or angle > 1e-4:
        assert values is not None
        start = nominal.with_values(values)
        np.testing.assert_allclose(start.predict(cs.joints).points, cs.measured, atol=1e-6)


def test_closed_form_setup_detection():
    assert closedform.setup_of(panda("eye-in-hand")) == "eye-in-hand"
    assert closedform.setup_of(panda("eye-to-hand")) == "eye-to-hand"
    m = panda("eye-in-hand")
    m.meta = {**m.meta, "setup": "eye-to-hand"}
    assert closedform.setup_of(m) == "eye-to-hand"  # an explicit setup wins
    from viscal.robots import load_robot
    assert closedform.setup_of(load_robot("robonaut-a")) is None  # both chains move
    assert mount_elements(panda("eye-in-hand"), "camera")
