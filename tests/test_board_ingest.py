"""Board targets end to end (issue 15): ``viscal find-board``, board samples from an image
folder and from a bag, and rendered images -> detections -> set -> ``viscal calibrate`` on
the Panda eye-in-hand model."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viscal.capture.boards import board_poses_from_bag, detect_images, image_from_msg
from viscal.dataset import read_set
from viscal.errors import DataError
from viscal.sim.board import BoardRenderer, random_pose
from viscal.vision.camera import PinholeCamera, save_camera
from viscal.vision.targets import load_board

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

VISCAL = str(Path(sys.executable).with_name("viscal"))
CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
CHARUCO = ("kind: charuco\nrows: 5\ncols: 7\nsquare: 0.04\nmarker: 0.03\n"
           "dictionary: DICT_4X4_50\n")


def _png(path, img):
    import cv2

    assert cv2.imwrite(str(path), img)
    return path


def _files(tmp_path, text=CHARUCO):
    (tmp_path / "board.yaml").write_text(text)
    save_camera(tmp_path / "cam.yaml", CAM)
    return load_board(tmp_path / "board.yaml")


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


# ----- find-board ----------------------------------------------------------------------------

def test_find_board_cli_text_json_and_intrinsics(tmp_path):
    board = _files(tmp_path)
    rng = np.random.default_rng(3)
    t, R = random_pose(rng, board, CAM, distance=(0.6, 0.6), tilt=0.4)
    img = _png(tmp_path / "view.png", BoardRenderer(board, CAM, supersample=3).render(t, R, rng))
    r = run("find-board", img, "--board", tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml")
    assert r.returncode == 0, r.stderr
    assert "position" in r.stdout and "corners" in r.stdout
    r = run("find-board", img, "--board", tmp_path / "board.yaml", "--intrinsics",
            "500,500,319.5,239.5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["valid"] and out["n_corners"] == 24
    np.testing.assert_allclose(out["position"], t, atol=2e-3)
    cov = np.array(out["cov"])
    assert cov.shape == (6, 6) and np.allclose(cov, cov.T) and (np.linalg.eigvalsh(cov) > 0).all()
    rot = Rotation.from_rotvec(out["rotvec"]) * Rotation.from_matrix(R).inv()
    assert rot.magnitude() < math.radians(0.5)


def test_find_board_without_a_board_and_with_a_bad_board_file(tmp_path):
    board = _files(tmp_path)
    rng = np.random.default_rng(1)
    empty = _png(tmp_path / "empty.png",
                 BoardRenderer(board, CAM).render(np.array([0, 0, -1.0]), np.eye(3), rng))
    r = run("find-board", empty, "--board", tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "no board found (no_board" in r.stderr
    assert "empty.png" in r.stderr
    (tmp_path / "bad.yaml").write_text(CHARUCO.replace("marker: 0.03", "marker: 0.05"))
    r = run("find-board", empty, "--board", tmp_path / "bad.yaml", "--camera", tmp_path / "cam.yaml")
    assert r.returncode == 2 and "bad.yaml, line 5, column 'marker'" in r.stderr
    assert "smaller than the square" in r.stderr and r.stderr.count("\n") == 1
    r = run("find-board", empty, "--board", tmp_path / "board.yaml")
    assert r.returncode == 2 and "--camera" in r.stderr and "Traceback" not in r.stderr


# ----- ingest from images and from a bag -----------------------------------------------------

def _views(board, n, seed=5):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t, R = random_pose(rng, board, CAM, distance=(0.5, 0.9))
        out.append((t, R, BoardRenderer(board, CAM, supersample=3).render(t, R, rng)))
    return out


class _Model:
    """The two things the ingesters read of a model: its joint names and its name."""

    joint_names = ["j1", "j2"]
    name = "two-joint test rig"


def test_image_folder_and_joints_table_to_a_set(tmp_path):
    board = _files(tmp_path)
    views = _views(board, 3)
    rows = ["image,j1,j2,stamp"]
    for k, (_, _, img) in enumerate(views):
        _png(tmp_path / f"v{k}.png", img)
        rows.append(f"v{k}.png,{0.1 * k},{-0.2 * k},{k}")
    _png(tmp_path / "empty.png", np.full((480, 640, 3), 128, np.uint8))
    rows.append("empty.png,0.5,0.5,9")
    (tmp_path / "joints.csv").write_text("# a comment\n" + "\n".join(rows) + "\n")
    poses = detect_images(tmp_path / "joints.csv", _Model(), board, CAM, out=tmp_path / "s.csv")
    assert [p.valid for p in poses] == [True, True, True, False]
    cs = read_set(tmp_path / "s.csv")
    assert cs.valid.tolist() == [True, True, True, False]
    assert cs.reason[3].startswith("no_board")
    for k, (t, R, _) in enumerate(views):
        assert (np.abs(cs.measured[k] - t) < 5 * poses[k].sigma[:3]).all()
        rel = Rotation.from_rotvec(cs.rotations()[k]) * Rotation.from_matrix(R).inv()
        assert (np.abs(rel.as_rotvec()) < 5 * poses[k].sigma[3:]).all()
    np.testing.assert_allclose(cs.joints[2], [0.2, -0.4])
    assert (cs.quality["sigma_pos"][:3] > 0).all() and poses[0].cov.shape == (6, 6)
    cov = cs.covariances(6)                        # the set's covariance columns
    np.testing.assert_allclose(cov[:3], np.stack([p.cov for p in poses[:3]]), rtol=1e-9)
    _check_sidecar(cs, poses)


def _check_sidecar(cs, poses):
    """The set names its corner sidecar, which holds every valid detection's corners."""
    from viscal.corners import set_corners

    assert cs.meta["corners"] == "s.corners.csv"
    side = set_corners(cs)
    assert side.camera == CAM and side.distorted == CAM.has_distortion
    for k, p in enumerate(poses):
        rows = side.sample == k
        if p is None or not p.valid:
            assert not rows.any()
            continue
        np.testing.assert_allclose(side.uv[rows], p.image_points, rtol=0, atol=1e-9)
        np.testing.assert_allclose(side.board[rows], p.object_points, rtol=0, atol=1e-12)
        assert side.ids[rows].tolist() == list(p.ids)


def test_joints_table_errors_name_line_and_column(tmp_path):
    board = _files(tmp_path)
    (tmp_path / "j.csv").write_text("image,j1\nv0.png,0.1\n")
    with pytest.raises(DataError, match="missing columns 'j2'"):
        detect_images(tmp_path / "j.csv", _Model(), board, CAM)
    (tmp_path / "j.csv").write_text("image,j1,j2\nv0.png,0.1,abc\n")
    with pytest.raises(DataError, match=r"line 2, column 'j2'"):
        detect_images(tmp_path / "j.csv", _Model(), board, CAM)


def _write_bag(path, views, camera, encoding="rgb8", names=("j1", "j2"), nan_view=None):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types

    def header(t):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="camera")

    with Writer(Path(path), version=8) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        ci = w.add_connection("/camera/color/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        ck = w.add_connection("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        k = [camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1]
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(1.0), height=camera.height, width=camera.width,
            distortion_model="plumb_bob", d=np.zeros(5), k=np.array(k, float), r=np.eye(3).ravel(),
            p=np.array([camera.fx, 0, camera.cx, 0, 0, camera.fy, camera.cy, 0, 0, 0, 1, 0], float),
            binning_x=0, binning_y=0, roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        w.write(ck, int(1e9), ts.serialize_cdr(info, ck.msgtype))
        t = 1.0
        for k, (_, _, img) in enumerate(views):
            q = np.array([0.3 * k, -0.1 * k, *[0.05] * (len(names) - 2)])
            if k == nan_view:
                q[0] = np.nan
            for step in range(40):  # 2 s still at 20 Hz, then a move
                js = T["sensor_msgs/msg/JointState"](header=header(t), name=list(names),
                                                     position=q + 1e-5 * step, velocity=np.zeros(0),
                                                     effort=np.zeros(0))
                w.write(cj, int(t * 1e9), ts.serialize_cdr(js, cj.msgtype))
                if step == 20:
                    data = img[:, :, ::-1] if encoding == "rgb8" else img
                    msg = T["sensor_msgs/msg/Image"](header=header(t), height=img.shape[0],
                                                     width=img.shape[1], encoding=encoding,
                                                     is_bigendian=0, step=img.shape[1] * 3,
                                                     data=np.ascontiguousarray(data).ravel())
                    w.write(ci, int(t * 1e9), ts.serialize_cdr(msg, ci.msgtype))
                t += 0.05
            for step in range(10):  # moving
                t += 0.05
                js = T["sensor_msgs/msg/JointState"](header=header(t), name=list(names),
                                                     position=q + 0.03 * (step + 1),
                                                     velocity=np.zeros(0), effort=np.zeros(0))
                w.write(cj, int(t * 1e9), ts.serialize_cdr(js, cj.msgtype))


def test_bag_with_a_colour_image_topic_to_board_samples(tmp_path):
    pytest.importorskip("rosbags")
    board = _files(tmp_path)
    views = _views(board, 3, seed=8)
    _write_bag(tmp_path / "bag", views, CAM)
    rep, poses = board_poses_from_bag(str(tmp_path / "bag"), _Model(), board, str(tmp_path / "s.csv"))
    assert rep.still_periods == 3 and rep.valid == 3
    cs = read_set(tmp_path / "s.csv")
    for k, (t, R, _) in enumerate(views):
        assert (np.abs(cs.measured[k] - t) < 5 * poses[k].sigma[:3]).all()
        np.testing.assert_allclose(cs.joints[k], [0.3 * k, -0.1 * k], atol=1e-3)
    assert all(p.valid for p in poses)
    _check_sidecar(cs, poses)


def test_ingest_images_and_ingest_board_bag_commands(tmp_path):
    pytest.importorskip("rosbags")
    from handeye_sim import panda
    from viscal.robots import save_model

    board = _files(tmp_path)
    model = panda("eye-in-hand")
    save_model(model, tmp_path / "m.yaml")
    views = _views(board, 2, seed=4)
    rows = ["image," + ",".join(model.joint_names)]
    for k, (_, _, img) in enumerate(views):
        _png(tmp_path / f"v{k}.png", img)
        rows.append(f"v{k}.png," + ",".join(["0.1"] * len(model.joint_names)))
    (tmp_path / "j.csv").write_text("\n".join(rows) + "\n")
    r = run("ingest-images", tmp_path / "j.csv", "--robot", tmp_path / "m.yaml", "--board",
            tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml", "-o", tmp_path / "a.csv")
    assert r.returncode == 0, r.stderr
    assert "2 board samples (2 valid)" in r.stdout
    assert read_set(tmp_path / "a.csv").rotations().shape == (2, 3)
    _write_bag(tmp_path / "bag", views, CAM, names=model.joint_names)
    r = run("ingest", tmp_path / "bag", "--robot", tmp_path / "m.yaml", "--board",
            tmp_path / "board.yaml", "-o", tmp_path / "b.csv")
    assert r.returncode == 0, r.stderr
    assert "2 board samples (2 valid)" in r.stdout
    cs = read_set(tmp_path / "b.csv")
    for k, (t, _, _) in enumerate(views):
        np.testing.assert_allclose(cs.measured[k], t, atol=5e-3)
    r = run("ingest-images", tmp_path / "j.csv", "--robot", tmp_path / "m.yaml", "--board",
            tmp_path / "nope.yaml", "--camera", tmp_path / "cam.yaml", "-o", tmp_path / "c.csv")
    assert r.returncode == 2 and "nope.yaml" in r.stderr and r.stderr.count("\n") == 1


def test_image_messages_decode_every_encoding():
    class Msg:
        pass

    img = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    for enc, data, want in [("bgr8", img, img), ("rgb8", img[:, :, ::-1], img),
                            ("mono8", img[:, :, 0], img[:, :, 0]),
                            ("bgra8", np.dstack([img, img[:, :, :1]]), img)]:
        m = Msg()
        m.height, m.width, m.encoding, m.is_bigendian = 4, 5, enc, 0
        m.step = data.shape[1] * (data.shape[2] if data.ndim == 3 else 1)
        m.data = np.ascontiguousarray(data).ravel()
        np.testing.assert_array_equal(image_from_msg(m), want)
    m.encoding = "yuv422"
    with pytest.raises(DataError, match="yuv422"):
        image_from_msg(m)


# ----- rendered images -> calibration of the Panda eye-in-hand ------------------------------

E2E = {  # setup: (camera, distances of the board in view, m)
    "eye-in-hand": (CAM, (0.35, 0.9)),
    "eye-to-hand": (PinholeCamera(800, 600, 700.0, 700.0, 399.5, 299.5), (0.5, 1.2)),
}


@pytest.mark.parametrize("setup", list(E2E))
def test_rendered_board_images_calibrate_the_panda_camera_mount(tmp_path, setup):
    """Panda eye-in-hand (the board on the table) and eye-to-hand (the board on the hand),
    the camera mount wrong by 8 mm / 1.5 deg: 30 configurations, the board (a ChArUco, its
    centre at board_link) rendered as the true camera sees it, detected, written as a set
    of 6-D samples by the image ingester, calibrated with ``viscal calibrate --free
    camera``: the optical frame within 1 mm and 0.1 deg of the truth."""
    from handeye_sim import exported_vs_truth, panda
    from viscal.robots import load_model, save_model
    from viscal.sim.handeye import DEG, scenario
    from viscal.sim.truth import View

    camera, (near, far) = E2E[setup]
    board = _files(tmp_path)
    save_camera(tmp_path / "cam.yaml", camera)
    nominal = panda(setup)
    view = View(z_min=near, z_max=far, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                front_min=-math.inf)
    truth, errors, sim = scenario(nominal, "camera", "camera_joint", "board_joint", n=30,
                                  seed=2, view=view)
    pred = truth.predict(sim.joints, orientation=True)
    rng = np.random.default_rng(9)
    renderer = BoardRenderer(board, camera, supersample=2)
    rows = ["image," + ",".join(nominal.joint_names)]
    for k, q in enumerate(sim.joints):
        _png(tmp_path / f"f{k:02d}.png", renderer.render(pred.points[k], pred.rotations[k], rng))
        rows.append(f"f{k:02d}.png," + ",".join(f"{v:.12g}" for v in q))
    (tmp_path / "joints.csv").write_text("\n".join(rows) + "\n")
    save_model(nominal, tmp_path / "m.yaml")
    r = run("ingest-images", tmp_path / "joints.csv", "--robot", tmp_path / "m.yaml", "--board",
            tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml", "-o", tmp_path / "s.csv")
    assert r.returncode == 0, r.stderr
    assert read_set(tmp_path / "s.csv").valid.sum() >= 25, r.stdout
    r = run("calibrate", tmp_path / "s.csv", "--robot", tmp_path / "m.yaml", "--mode", "custom",
            "--free", "camera", "-o", tmp_path / "cal.yaml")
    assert r.returncode == 0, r.stderr
    cal = load_model(tmp_path / "cal.yaml")
    # wherever the correction landed (camera_joint or camera_optical_joint), the optical
    # frame must be where the truth has it, at random configurations
    after, _ = exported_vs_truth(cal, truth, setup, links=["camera_optical_frame"],
                                 workdir=str(tmp_path))
    before, _ = exported_vs_truth(nominal, truth, setup, links=["camera_optical_frame"],
                                  workdir=str(tmp_path))
    assert before["camera_optical_frame"][0] > 7e-3              # the error to find: 8 mm
    assert after["camera_optical_frame"][0] < 1e-3               # found within 1 mm
    assert after["camera_optical_frame"][1] < 0.1 * DEG


def test_board_bag_reads_joints_like_the_depth_ingester(tmp_path):
    """The board path shares the depth ingester's JointState reader: a renaming map is
    honoured, and a non-finite joint position is refused naming the bag."""
    pytest.importorskip("rosbags")
    board = _files(tmp_path)
    views = _views(board, 2, seed=8)
    _write_bag(tmp_path / "bag", views, CAM, names=("robot_j1", "robot_j2"))
    rep, _ = board_poses_from_bag(str(tmp_path / "bag"), _Model(), board, str(tmp_path / "s.csv"),
                                  rename={"robot_j1": "j1", "robot_j2": "j2"})
    assert rep.still_periods == 2 and rep.valid == 2
    with pytest.raises(DataError, match="names all of the model's joints"):
        board_poses_from_bag(str(tmp_path / "bag"), _Model(), board, str(tmp_path / "t.csv"))
    _write_bag(tmp_path / "nan", views, CAM, nan_view=1)
    with pytest.raises(DataError, match="non-finite position") as exc:
        board_poses_from_bag(str(tmp_path / "nan"), _Model(), board, str(tmp_path / "u.csv"))
    assert str(tmp_path / "nan") in str(exc.value)
