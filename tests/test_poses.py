"""Pose-only robots (issue 24): a model whose arm is the flange pose each sample reports.

The Jacobians with respect to the mount parameters and the pose columns are analytic and
equal central differences; ``model from-poses`` writes a model whose mounts are a URDF
setup model's (groups, priors, round trip); what pose-only data cannot have is refused
with its reason; and the whole CLI -- gates, closed-form start, cross-validation, outlier
rejection, ``--tf-yaml``, the report and the history -- recovers a simulated eye-in-hand
and eye-to-hand set's mounts within 3 sigma."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from viscal.dataset import read_set, write_set
from viscal.errors import CalibrationError, ModelError
from viscal.kinematics.elements import FixedTransform, left_jacobians, pose_matrices
from viscal.robots import load_model, save_model
from viscal.robots.poses import model_from_poses
from viscal.sim.poses import hom, simulate

VISCAL = str(Path(sys.executable).with_name("viscal"))
SETUPS = ("eye-in-hand", "eye-to-hand")


def run(*args, cwd=None):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, cwd=cwd)


def truth_mounts(setup):
    """(camera mount, target mount) of the simulated set-ups, 4x4."""
    rot = lambda *deg: Rotation.from_euler("xyz", deg, degrees=True).as_matrix()  # noqa: E731
    if setup == "eye-in-hand":
        return hom(rot(2, -3, 92), [0.05, -0.03, 0.08]), hom(rot(0, 0, 30), [0.6, 0.1, 0.02])
    return hom(rot(-110, 0, -90), [1.3, 0.1, 0.5]), hom(rot(0, 0, 45), [0.0, 0.02, 0.12])


def with_mounts(model, cam, tgt):
    """``model`` with its mount corrections set to the transforms ``cam`` and ``tgt``."""
    v = model.values.copy()
    for joint, t in (("camera_joint", cam), ("target_joint", tgt)):
        f = FixedTransform.from_matrix("m", t)
        for k, val in zip(("dx", "dy", "dz", "drx", "dry", "drz"), (f.x, f.y, f.z, f.rx, f.ry, f.rz)):
            v[model.index[f"{joint}.{k}"]] = val
    return model.with_values(v)


# ----- kinematics ----------------------------------------------------------------------------

rotvecs = st.tuples(*(st.floats(-1.0, 1.0),) * 3, st.floats(0.0, np.pi - 1e-3)).map(
    lambda t: np.array(t[:3]) / max(np.linalg.norm(t[:3]), 1e-9) * t[3])


@settings(max_examples=40, deadline=None)
@given(st.lists(rotvecs, min_size=1, max_size=4))
def test_flange_rotations_and_left_jacobians_are_exact(ws):
    w = np.array(ws)
    rot, _ = pose_matrices(np.column_stack([np.zeros((len(w), 3)), w]))
    np.testing.assert_allclose(rot, Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    jl = left_jacobians(w)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        rp = Rotation.from_rotvec(w + e).as_matrix()
        rm = Rotation.from_rotvec(w - e).as_matrix()
        omega = Rotation.from_matrix(rp @ np.swapaxes(rm, 1, 2)).as_rotvec() / (2 * h)
        np.testing.assert_allclose(jl[:, :, k], omega, atol=1e-8)


@pytest.mark.parametrize("setup", SETUPS)
def test_mount_and_pose_jacobians_equal_central_differences(setup):
    model = with_mounts(model_from_poses(setup), *truth_mounts(setup))
    cs, _ = simulate(setup, *truth_mounts(setup), 6, seed=2)
    q = cs.joint_matrix(model.joint_names)
    q[0, 3:] = [1e-7, 0.0, 0.0]  # a flange at (almost) the identity rotation: the series
    pred = model.predict(q, jacobian=True, orientation=True)
    h = 1e-6
    for k in range(model.n_params):
        a, b = model.values.copy(), model.values.copy()
        a[k] += h
        b[k] -= h
        pa, pb = model.predict(q, a, orientation=True), model.predict(q, b, orientation=True)
        np.testing.assert_allclose(pred.d_params[:, :, k], (pa.points - pb.points) / (2 * h),
                                   atol=2e-9)
        dr = Rotation.from_matrix(pa.rotations @ np.swapaxes(pb.rotations, 1, 2)).as_rotvec()
        np.testing.assert_allclose(pred.d_rot_params[:, :, k], dr / (2 * h), atol=2e-9)
    for j in range(6):
        a, b = q.copy(), q.copy()
        a[:, j] += h
        b[:, j] -= h
        num = (model.predict(a).points - model.predict(b).points) / (2 * h)
        np.testing.assert_allclose(pred.d_joints[:, :, j], num, atol=2e-9)
    wrt = np.array([model.index[n] for n in ("camera_joint.drz", "target_joint.dx")])
    part = model.predict(q, jacobian=True, wrt=wrt, orientation=True)
    np.testing.assert_allclose(part.d_params, pred.d_params[:, :, wrt], atol=1e-15)


@pytest.mark.parametrize("setup", SETUPS)
def test_the_prediction_is_the_simulated_truth(setup):
    cam, tgt = truth_mounts(setup)
    model = with_mounts(model_from_poses(setup), cam, tgt)
    cs, flange = simulate(setup, cam, tgt, 8, sigma_position=0.0, sigma_rotation=0.0, seed=4)
    pred = model.predict(cs.joint_matrix(model.joint_names), orientation=True)
    np.testing.assert_allclose(pred.points, cs.measured, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_matrix(pred.rotations).as_rotvec(), cs.rotations(),
                               atol=1e-10)
    base, _ = model.start_frames(model.head if setup == "eye-in-hand" else model.arm,
                                 cs.joint_matrix(model.joint_names))
    np.testing.assert_allclose(base, flange[:, :3, :3], atol=1e-12)


# ----- the model file ---------------------------------------------------------------------------

@pytest.mark.parametrize("setup", SETUPS)
def test_from_poses_writes_a_setup_model_with_mount_groups(tmp_path, setup):
    r = run("model", "from-poses", "--setup", setup, "--flange-frame", "panda_hand_tcp",
            "--base-frame", "panda_link0", "-o", tmp_path / "m.yaml")
    assert r.returncode == 0, r.stderr
    assert "camera mount camera_joint; target mount target_joint" in r.stdout
    m = load_model(tmp_path / "m.yaml")
    assert m.joint_names == ["flange.x", "flange.y", "flange.z", "flange.rx", "flange.ry",
                             "flange.rz"]
    groups = {}
    for i in m.infos:
        groups.setdefault(i.group, set()).add(i.element)
    assert groups == {"camera": {"camera_joint"}, "target": {"target_joint"},
                      "geometry": {"fixture"}, "vision": {"vision"}, "time": {"time"}}
    assert m.meta["setup"] == setup and m.pose_only
    from viscal.calibrate.priors import default_sigmas
    s = dict(zip(m.names, default_sigmas(m)))
    assert s["camera_joint.dx"] == 0.10 and s["target_joint.drz"] == pytest.approx(np.radians(10))
    save_model(m, tmp_path / "again.yaml")
    assert (tmp_path / "again.yaml").read_text() == (tmp_path / "m.yaml").read_text()


def test_a_flange_pose_that_is_not_first_is_refused(tmp_path):
    save_model(model_from_poses("eye-to-hand"), tmp_path / "m.yaml")
    doc = yaml.safe_load((tmp_path / "m.yaml").read_text())
    doc["chains"]["arm"].reverse()
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ModelError, match="must be the first element"):
        load_model(tmp_path / "bad.yaml")


@pytest.mark.parametrize("extra, words", [
    (["--mode", "custom", "--free", "offsets,camera"], ["--free offsets", "pose-only",
                                                        "no joint offsets"]),
    (["--mode", "custom", "--free", "camera,geometry"], ["--free geometry", "no link geometry"]),
    (["--mode", "custom", "--free", "compliance"], ["--free compliance", "no joints to deflect"]),
    (["--mode", "daily"], ["--mode daily", "pose-only", "custom --free camera,target"]),
])
def test_what_pose_only_data_cannot_have_is_refused_in_one_line(tmp_path, extra, words):
    cs, _ = simulate("eye-in-hand", *truth_mounts("eye-in-hand"), 20, seed=1)
    write_set(tmp_path / "set.csv", cs)
    save_model(model_from_poses("eye-in-hand"), tmp_path / "m.yaml")
    r = run("calibrate", tmp_path / "set.csv", "--robot", tmp_path / "m.yaml", *extra,
            "--no-record", "-o", tmp_path / "out.yaml")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    for w in words:
        assert w in line
    assert not (tmp_path / "out.yaml").exists()


# ----- the whole CLI on simulated sets -----------------------------------------------------------

@pytest.mark.parametrize("setup", SETUPS)
def test_cli_recovers_simulated_mounts_within_3_sigma(tmp_path, setup):
    cam, tgt = truth_mounts(setup)
    cs, _ = simulate(setup, cam, tgt, 50, sigma_position=0.001, sigma_rotation=0.002, seed=7)
    y = cs.measured.copy()
    y[[5, 17]] += [[0.05, -0.04, 0.03], [-0.06, 0.02, 0.05]]  # two gross outliers
    cs.measured[:] = y
    write_set(tmp_path / "set.csv", cs)
    test, _ = simulate(setup, cam, tgt, 20, sigma_position=0.001, sigma_rotation=0.002, seed=8)
    write_set(tmp_path / "test.csv", test)
    assert run("model", "from-poses", "--setup", setup, "-o", tmp_path / "m.yaml").returncode == 0
    db = tmp_path / "history.sqlite"
    r = run("calibrate", tmp_path / "set.csv", "--robot", tmp_path / "m.yaml", "--mode", "custom",
            "--free", "camera,target", "--test", tmp_path / "test.csv", "--json", "--tf-yaml",
            tmp_path / "tf.yaml", "--report", tmp_path / "report", "--db", db,
            "-o", tmp_path / "cal.yaml")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert sorted(r["index"] for r in out["rejected"]) == [5, 17]  # the gross outliers go
    held_out = out["errors"]["after"]["test"]
    assert held_out["n"] == 20 and held_out["rms"] < 0.003  # m: the noise, 1 mm per axis
    est = {p["name"]: (p["value"], p["sigma"]) for p in out["parameters"] if p["free"]}
    assert len(est) == 12
    for joint, t in (("camera_joint", cam), ("target_joint", tgt)):
        f = FixedTransform.from_matrix("m", t)
        for k, true in zip(("dx", "dy", "dz", "drx", "dry", "drz"), (f.x, f.y, f.z, f.rx, f.ry, f.rz)):
            v, s = est[f"{joint}.{k}"]
            assert abs(v - true) < 3 * s, (joint, k, v, true, s)
    assert out["predicted"] and out["closed_form"]["setup"] == setup
    tf = yaml.safe_load((tmp_path / "tf.yaml").read_text())
    frames = {t["role"]: (t["parent"], t["child"]) for t in tf["transforms"]}
    if setup == "eye-in-hand":
        assert frames == {"camera": ("tool0", "camera_optical_frame"),
                          "target": ("base_link", "target")}
    else:
        assert frames == {"camera": ("base_link", "camera_optical_frame"),
                          "target": ("tool0", "target")}
    assert (tmp_path / "report" / "report.html").exists()
    h = run("history", "list", "--db", db)
    assert h.returncode == 0 and "pose-only" in h.stdout, h.stderr
    rep = run("report", tmp_path / "set.csv", "--robot", tmp_path / "m.yaml", "--mode", "custom",
              "--free", "camera,target", "-o", tmp_path / "rep")
    assert rep.returncode == 0, rep.stderr


# ----- rendered images through ingest-images -----------------------------------------------------

def test_ingest_images_takes_a_poses_table(tmp_path):
    """Flange poses + rendered ChArUco images -> ``ingest-images`` with a poses table (the
    flange columns as a joints table's) -> ``calibrate``: the camera mount within 1 mm /
    0.2 deg of the truth, the board mount within 2 mm / 0.3 deg."""
    import cv2

    from viscal.sim.board import BoardRenderer
    from viscal.vision.camera import PinholeCamera, save_camera
    from viscal.vision.targets import load_board

    (tmp_path / "board.yaml").write_text("kind: charuco\nrows: 5\ncols: 7\nsquare: 0.04\n"
                                         "marker: 0.03\ndictionary: DICT_4X4_50\n")
    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
    save_camera(tmp_path / "cam.yaml", cam)
    board = load_board(tmp_path / "board.yaml")
    rot = Rotation.from_euler("xyz", [0, 0, 20], degrees=True).as_matrix()  # face up
    mc = hom(Rotation.from_euler("xyz", [0, 0, 90], degrees=True).as_matrix(), [0.04, 0.0, 0.06])
    mt = hom(rot, [0.55, 0.05, 0.01])
    cs, _ = simulate("eye-in-hand", mc, mt, 14, sigma_position=0.0, sigma_rotation=0.0, seed=5)
    rng = np.random.default_rng(0)
    renderer = BoardRenderer(board, cam, supersample=2)
    q = cs.joint_matrix(model_from_poses("eye-in-hand").joint_names)
    rows = ["image," + ",".join(f"flange.{k}" for k in ("x", "y", "z", "rx", "ry", "rz"))]
    for k in range(len(cs)):
        img = renderer.render(cs.measured[k], Rotation.from_rotvec(cs.rotations()[k]).as_matrix(), rng)
        assert cv2.imwrite(str(tmp_path / f"view{k:02d}.png"), img)
        rows.append(f"view{k:02d}.png," + ",".join(repr(float(v)) for v in q[k]))
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    assert run("model", "from-poses", "--setup", "eye-in-hand", "-o", tmp_path / "m.yaml").returncode == 0
    r = run("ingest-images", tmp_path / "poses.csv", "--robot", tmp_path / "m.yaml", "--board",
            tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml", "-o", tmp_path / "set.csv")
    assert r.returncode == 0, r.stderr
    got = read_set(tmp_path / "set.csv")
    assert got.valid.sum() >= 12, got.reason
    r = run("calibrate", tmp_path / "set.csv", "--robot", tmp_path / "m.yaml", "--mode", "custom",
            "--free", "camera,target", "--no-record", "--json", "-o", tmp_path / "cal.yaml")
    assert r.returncode == 0, r.stderr
    ms = json.loads(r.stdout)["mounts"]
    for role, truth, tol in (("camera", mc, (1e-3, 0.2)), ("target", mt, (2e-3, 0.3))):
        m = hom(Rotation.from_quat(ms[role]["quaternion"]).as_matrix(), ms[role]["xyz"])
        d = np.linalg.norm(m[:3, 3] - truth[:3, 3])
        a = np.degrees(Rotation.from_matrix(m[:3, :3].T @ truth[:3, :3]).magnitude())
        assert d < tol[0] and a < tol[1], (role, d, a)


def test_a_pose_only_model_is_not_converted_to_dh():
    from viscal.robots.convert import dh_from_urdf
    with pytest.raises(ModelError, match="pose-only: its arm is the flange pose"):
        dh_from_urdf(model_from_poses("eye-to-hand"))


def test_to_urdf_points_a_pose_only_model_at_tf_yaml(tmp_path):
    save_model(model_from_poses("eye-in-hand"), tmp_path / "m.yaml")
    r = run("model", "to-urdf", tmp_path / "m.yaml", "-o", tmp_path / "out.urdf")
    assert r.returncode == 2 and "pose-only model has no URDF" in r.stderr
    assert "--tf-yaml" in r.stderr and not (tmp_path / "out.urdf").exists()


@pytest.mark.parametrize("setup", SETUPS)
def test_random_configurations_of_a_pose_only_model_see_its_target(setup):
    """What the history's effect-at-the-hand and the planners draw: flange poses from which
    the model's own camera sees its target (uniform ones within +-5 m almost never do)."""
    from viscal.sim.truth import sample_configurations
    model = with_mounts(model_from_poses(setup), *truth_mounts(setup))
    q = sample_configurations(model, 30, np.random.default_rng(0))
    assert q.shape == (30, 6)
    y = model.predict(q).points
    assert (y[:, 2] > 0.3).all() and (np.hypot(y[:, 0], y[:, 1]) < 0.8 * y[:, 2]).all()
