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


# ----- issue 24: image files in messages and sources, --resume, marker ids, detectors ------

TAG = "kind: marker\ndictionary: DICT_APRILTAG_36h11\nid: 3\nsize: 0.08\n"


def _tag_folder(tmp_path, n=3, seed=6):
    """n rendered views of one AprilTag in sub-folders (every file named image.png, as a
    real set had them), an empty image at the end; the joints table."""
    board = _files(tmp_path, TAG)
    rng = np.random.default_rng(seed)
    rows = ["image,j1,j2"]
    for k in range(n):
        t, R = random_pose(rng, board, CAM, distance=(0.5, 0.7), tilt=0.6)
        (tmp_path / f"{k}").mkdir()
        _png(tmp_path / f"{k}" / "image.png", BoardRenderer(board, CAM, supersample=2).render(t, R, rng))
        rows.append(f"{k}/image.png,{0.1 * k},0.2")
    _png(tmp_path / "images9.jpg", np.full((480, 640, 3), 128, np.uint8))
    rows.append("images9.jpg,0.5,0.5")
    (tmp_path / "j.csv").write_text("\n".join(rows) + "\n")
    return board


def test_single_tag_set_names_each_image_file_and_keeps_both_solutions(tmp_path):
    """Before: a 1x1 board gave "too_few_corners: 4 corners (at least 6)" and 0 valid;
    messages said "image 3" for images9.jpg; every source read "image image.png". Now one
    tag is a target, its other PnP solution is in alt_*, each source is the image file as
    the table names it, and the failure names the file."""
    board = _tag_folder(tmp_path)
    poses = detect_images(tmp_path / "j.csv", _Model(), board, CAM, out=tmp_path / "s.csv")
    assert [p.valid for p in poses] == [True, True, True, False]
    cs = read_set(tmp_path / "s.csv")
    assert cs.source == ["0/image.png", "1/image.png", "2/image.png", "images9.jpg"]
    assert all(f"alt_{c}" in cs.quality for c in ("x", "y", "z", "rx", "ry", "rz"))
    assert np.isfinite(cs.quality["alt_rx"][:3]).any()
    r = run("ingest-images", tmp_path / "j.csv", "--robot", _model_file(tmp_path), "--board",
            tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml", "-o", tmp_path / "t.csv")
    assert r.returncode == 0, r.stderr
    assert "4 board samples (3 valid)" in r.stdout
    assert "  images9.jpg: no_board: no marker of the board's dictionary found" in r.stdout
    assert "image 3" not in r.stdout


def _model_file(tmp_path):
    """A two-joint URDF model file (joints j1, j2) for the CLI."""
    from viscal.robots import save_model
    from viscal.robots.urdf import model_from_urdf

    urdf = tmp_path / "rig.urdf"
    urdf.write_text("""<robot name="rig">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="cam"/><link name="tag"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="cam_joint" type="fixed"><parent link="l2"/><child link="cam"/><origin xyz="0.1 0 0"/></joint>
  <joint name="tag_joint" type="fixed"><parent link="base"/><child link="tag"/><origin xyz="1 0 0"/></joint>
</robot>""")
    model = model_from_urdf(urdf, "cam", "tag", target_pose=True, name="two-joint rig")
    save_model(model, tmp_path / "rig.yaml")
    return tmp_path / "rig.yaml"


def test_ingest_images_onto_an_existing_set_says_use_resume_and_resumes(tmp_path):
    """Before: "file exists; pass resume=True to continue it" (the Python argument; the
    command had no --resume). Now the message names --resume, a folder is called a
    folder, and --resume detects only the images not yet in the set."""
    _tag_folder(tmp_path)
    model = _model_file(tmp_path)
    args = ["ingest-images", tmp_path / "j.csv", "--robot", model, "--board",
            tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml", "-o"]
    lines = (tmp_path / "j.csv").read_text().splitlines()
    (tmp_path / "j2.csv").write_text("\n".join(lines[:3]) + "\n")   # the first two images
    r = run(*args[:1], tmp_path / "j2.csv", *args[2:], tmp_path / "s.csv")
    assert r.returncode == 0 and "2 board samples (2 valid)" in r.stdout, r.stderr
    r = run(*args, tmp_path / "s.csv")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "s.csv" in r.stderr and "use --resume to continue it" in r.stderr
    assert "resume=True" not in r.stderr
    r = run(*args, tmp_path / "0")
    assert r.returncode == 2 and "is a folder, not a calibration set file" in r.stderr
    assert "file exists" not in r.stderr
    r = run(*args, tmp_path / "s.csv", "--resume")
    assert r.returncode == 0, r.stderr
    assert "2 images -> 2 board samples (1 valid)" in r.stdout and "2 already there" in r.stdout
    cs = read_set(tmp_path / "s.csv")
    assert cs.source == ["0/image.png", "1/image.png", "2/image.png", "images9.jpg"]
    assert cs.valid.tolist() == [True, True, True, False]
    (tmp_path / "j3.csv").write_text("\n".join([lines[0], lines[2], lines[1], *lines[3:]]) + "\n")
    r = run(*args[:1], tmp_path / "j3.csv", *args[2:], tmp_path / "s.csv", "--resume")
    assert r.returncode == 2 and "sample 0 of the set is image '0/image.png'" in r.stderr
    assert "resume with the table the set was made from" in r.stderr


def test_find_board_with_the_wrong_marker_id_names_the_ids_it_saw(tmp_path):
    """Before: "markers found, none of them on this board". Now the ids seen and the
    board's are named; a right board prints its other PnP solution and the detector."""
    _tag_folder(tmp_path, n=1)
    (tmp_path / "other.yaml").write_text(TAG.replace("id: 3", "id: 12"))
    img = tmp_path / "0" / "image.png"
    r = run("find-board", img, "--board", tmp_path / "other.yaml", "--camera", tmp_path / "cam.yaml")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "image.png" in r.stderr and "marker 3 found, none on this board (id 12)" in r.stderr
    r = run("find-board", img, "--board", tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml")
    assert r.returncode == 0, r.stderr
    assert "found by aruco" in r.stdout and "4 corners" in r.stdout
    r = run("find-board", img, "--board", tmp_path / "board.yaml", "--camera",
            tmp_path / "cam.yaml", "--json")
    out = json.loads(r.stdout)
    assert out["detector"] == "aruco" and len(out["alt_rotvec"]) == 3


def test_chessboard_set_records_which_detector_found_each_board(tmp_path):
    board = _files(tmp_path, "kind: chessboard\nrows: 6\ncols: 9\nsquare: 0.04\n")
    rng = np.random.default_rng(2)
    rows = ["image,j1,j2"]
    for k in range(2):
        t, R = random_pose(rng, board, CAM, distance=(0.6, 0.8), tilt=0.5)
        _png(tmp_path / f"c{k}.png", BoardRenderer(board, CAM, supersample=2).render(t, R, rng))
        rows.append(f"c{k}.png,0.1,0.2")
    (tmp_path / "j.csv").write_text("\n".join(rows) + "\n")
    poses = detect_images(tmp_path / "j.csv", _Model(), board, CAM, out=tmp_path / "s.csv")
    cs = read_set(tmp_path / "s.csv")
    assert cs.meta["detectors"] == "0 sb, 1 sb+exhaustive, 2 sb+normalize+exhaustive, 3 classic"
    names = ["sb", "sb+exhaustive", "sb+normalize+exhaustive", "classic"]
    assert [names[int(d)] for d in cs.quality["detector"]] == [p.detector for p in poses]
    assert "alt_x" not in cs.quality
