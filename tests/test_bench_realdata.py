"""The real-data bench's harness (bench/realdata) on synthetic sets, so that it keeps
working without the public data: the OpenCV baselines' conventions (exact data are
predicted exactly, both setups), the metrics, the held-out protocols, the loaders' readers,
and viscal as a new user runs it -- the files, the CLI commands and the calibration --
end to end on rendered board images (viscal's detector) and on a pose-only set."""

from __future__ import annotations

import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench" / "realdata"))

from common import RealSet, View, corner_errors, hom, inv, pose_errors, rounded_pose, rpy_matrix  # noqa: E402
from opencv_methods import METHODS, Fit  # noqa: E402
from protocols import folds, gmean, run_opencv  # noqa: E402

BOARD = dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03, dictionary="DICT_4X4_50")


def _camera():
    from viscal.vision.camera import PinholeCamera

    return PinholeCamera(640, 480, 520.0, 520.0, 319.5, 239.5, (0.02, -0.01, 0, 0, 0))


def synthetic(setup: str, n: int, seed: int, noise=(0.0, 0.0), images: Path | None = None) -> RealSet:
    """A set with known mounts: board poses facing the camera drawn by the renderer's
    ``random_pose``, flange poses made to agree with them; ``noise`` = (m, rad) per axis on
    the robot's poses; with ``images`` the boards are rendered there (no dataset poses)."""
    import cv2

    from viscal.sim.board import BoardRenderer, random_pose
    from viscal.vision.targets import board_from_dict

    rng = np.random.default_rng(seed)
    cam, board = _camera(), board_from_dict(dict(BOARD))
    x = hom(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), (0.03, -0.02, 0.08))
    # (not a half turn: TSAI's rotation parameters are singular at 180 degrees, and in
    # eye-to-hand its X is this mount)
    fixed = hom(Rotation.from_euler("xyz", [150, 10, 80], degrees=True).as_matrix(), (0.6, 0.1, 0.0))
    renderer = BoardRenderer(board, cam, supersample=2) if images else None
    views = []
    for k in range(n):
        pos, rot = random_pose(rng, board, cam, distance=(0.5, 0.9), tilt=0.6)
        y = hom(rot, pos)
        # x: the mount on the flange (the camera, or the board), fixed: the one in the base;
        # eye-in-hand: H x Y = fixed; eye-to-hand: Y = fixed^-1 H x
        h = fixed @ inv(y) @ inv(x) if setup == "eye-in-hand" else fixed @ y @ inv(x)
        dn = hom(Rotation.from_rotvec(rng.normal(0, noise[1], 3)).as_matrix(), rng.normal(0, noise[0], 3))
        image = None
        if images:
            image = images / f"v{k:02d}.png"
            cv2.imwrite(str(image), renderer.render(pos, rot, rng))
        views.append(View(f"v{k}", h @ dn, None, image, None if images else y))
    return RealSet(f"synthetic-{setup}", setup, views, cam, dict(BOARD), "synthetic")


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_opencv_methods_predict_exact_data_exactly(setup):
    rs = synthetic(setup, 10, 1)
    h, y = rs.flanges, np.stack([v.dataset_pose for v in rs.views])
    for m in METHODS:
        fit = Fit(m, setup, h[:8], y[:8])
        dt, dr = pose_errors(fit.predict(h[8:]), y[8:])
        assert dt.max() < 1e-6 and dr.max() < 1e-6, m
    # the other setup's reading of the same data does not fit: the conventions matter
    other = "eye-to-hand" if setup == "eye-in-hand" else "eye-in-hand"
    dt, _ = pose_errors(Fit("TSAI", other, h[:8], y[:8]).predict(h[8:]), y[8:])
    assert dt.max() > 1e-3


def test_metrics():
    rs = synthetic("eye-in-hand", 3, 2)
    y = np.stack([v.dataset_pose for v in rs.views])
    turn = hom(Rotation.from_rotvec([0, 0, math.radians(2)]).as_matrix(), (0.003, 0.004, 0))
    dt, dr = pose_errors(y @ turn, y)
    assert np.allclose(dt, 0.005) and np.allclose(np.degrees(dr), 2.0)
    shift = hom(np.eye(3), (0.0, 0.0, 0.012))
    dt, dr = pose_errors(shift[None] @ y, y)
    assert np.allclose(dt, 0.012) and np.allclose(dr, 0.0)
    pts = [np.array([[0.0, 0, 0], [0.05, 0.02, 0]])] * 3
    import cv2
    uv = []
    for t, p in zip(y, pts):
        rv = cv2.Rodrigues(t[:3, :3])[0]
        uv.append(cv2.projectPoints(p.reshape(-1, 1, 3), rv, t[:3, 3].copy(), rs.camera.K,
                                    rs.camera._dist5())[0].reshape(-1, 2))
    assert max(e.max() for e in corner_errors(y, uv, pts, rs.camera)) < 1e-9
    shifted = [u + [3.0, 4.0] for u in uv]
    assert np.allclose(np.concatenate(corner_errors(y, shifted, pts, rs.camera)), 5.0)
    assert gmean([1.0, 4.0]) == pytest.approx(2.0)
    xyz, rpy = rounded_pose(rpy_matrix((0.43, -0.06, 0.71), (0.2, -1.4, 3.0)))
    assert xyz == pytest.approx((0.4, -0.1, 0.7)) and rpy == pytest.approx((0, -math.pi / 2, math.pi))


def test_protocols_split_every_view_once():
    loo = folds(9, "loo")
    assert len(loo) == 9 and all(len(tr) == 8 and t[0] not in tr for tr, t in loo)
    ((train, test),) = folds(9, "every4")
    assert list(test) == [3, 7] and sorted([*train, *test]) == list(range(9))
    with pytest.raises(ValueError):
        folds(9, "kfold")


def test_opencv_scores_on_noisy_data():
    rs = synthetic("eye-in-hand", 16, 3, noise=(0.002, math.radians(0.2)))
    y = np.stack([v.dataset_pose for v in rs.views])
    s = run_opencv(rs.setup, rs.flanges, y, [None] * 16, [None] * 16, rs.camera, "every4")
    for m in ("TSAI", "PARK", "SHAH"):
        assert 0.5 < s[m]["t_mm"] < 15 and 0.05 < s[m]["r_deg"] < 2, (m, s[m])
        assert s[m]["n_test"] == 4 and s[m]["refused"] == 0 and math.isnan(s[m]["px"])


def test_numpy_only_unpickler_refuses_code(tmp_path):
    from loaders import _NumpyOnly

    good = tmp_path / "good.pickle"
    good.write_bytes(pickle.dumps({"robot_pos": [np.eye(4)]}, protocol=5))
    with open(good, "rb") as fh:
        assert np.allclose(_NumpyOnly(fh).load()["robot_pos"][0], np.eye(4))
    bad = tmp_path / "bad.pickle"
    bad.write_bytes(pickle.dumps(Path("x")))
    with open(bad, "rb") as fh, pytest.raises(pickle.UnpicklingError):
        _NumpyOnly(fh).load()


def test_franka_loader_reads_row_major_poses(tmp_path):
    import cv2

    from loaders import FRANKA_EE, load_franka

    folder = tmp_path / "data" / "captured-data" / "pose_00"
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "image.png"), np.zeros((48, 64), np.uint8))
    t = hom(Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix(), (0.4, -0.1, 0.3))
    (folder / "data.json").write_text(json.dumps({
        "joint_pose": [0.0] * 7, "O_T_EE": t.reshape(-1).tolist(),
        "camera_intrinsics": [[600, 0, 32], [0, 600, 24], [0, 0, 1]], "dist_coeffs": [0] * 5,
        "charuco_detected": True, "T_cam_target_rvec": [[0], [0], [0]],
        "T_cam_target_tvec": [[0], [0], [0.5]]}))
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "calibration_board_parameters.yaml").write_text(
        "board_size: [5, 7]\nsquare_length: 0.034\nmarker_length: 0.028\n")
    rs = load_franka(tmp_path)
    assert np.allclose(rs.views[0].flange, t) and rs.board["rows"] == 7 and rs.board["cols"] == 5
    assert rs.camera.width == 64 and np.allclose(rs.flange_offset, FRANKA_EE)


def test_viscal_runner_end_to_end_on_rendered_images(tmp_path):
    """Rendered boards -> viscal's detector (ingest-images) -> a six-virtual-joint model ->
    calibrations in the every-4th split, scored beside OpenCV's on the same detections."""
    from run import bench_set

    img = tmp_path / "img"
    img.mkdir()
    rs = synthetic("eye-in-hand", 16, 4, noise=(0.001, math.radians(0.1)), images=img)
    out = bench_set(rs, tmp_path / "work", ("every4",), "viscal")
    assert out["valid"] >= 14 and out["model"] in ("virtual-urdf", "from-poses")
    s = out["protocols"]["every4"]
    v, best = s["viscal mounts"], min(s[m]["t_mm"] for m in METHODS)
    assert v["refused"] == 0, v.get("why")
    assert v["t_mm"] < 3 * best + 1.0 and v["r_deg"] < 1.0 and v["px"] < 10, (v, best)
    assert all(np.isfinite(s[m]["px"]) for m in METHODS)


def test_viscal_runner_on_a_pose_only_set_with_its_own_poses(tmp_path):
    """No images: the dataset's poses through ``viscal import-csv``; eye-to-hand."""
    from run import bench_set

    rs = synthetic("eye-to-hand", 12, 5, noise=(0.001, math.radians(0.1)))
    out = bench_set(rs, tmp_path / "work", ("every4",), "dataset")
    s = out["protocols"]["every4"]
    assert out["valid"] == 12 and s["viscal mounts"]["refused"] == 0, s["viscal mounts"].get("why")
    assert s["viscal mounts"]["t_mm"] < 3 * min(s[m]["t_mm"] for m in METHODS) + 1.0


def test_dataset_poses_of_opencv_board_frame_score_viscal_corners(tmp_path):
    """``--pnp dataset`` with poses of OpenCV's board frame (top-left origin, y down, z into
    the board): the corners viscal detects reproject at those poses as at viscal's own."""
    from viscal.vision.targets import board_from_dict

    from run import bench_set

    img = tmp_path / "img"
    img.mkdir()
    rs = synthetic("eye-in-hand", 8, 6, images=img)
    w, h = board_from_dict(dict(BOARD)).size
    cv_to_ours = np.array([[1.0, 0, 0, -w / 2], [0, -1, 0, h / 2], [0, 0, -1, 0], [0, 0, 0, 1]])
    from common import detect
    det = detect(rs)
    for v, ok, pose in zip(rs.views, det.valid, det.poses):
        v.dataset_pose = pose @ cv_to_ours if ok else None
    rs.dataset_frame = "opencv"
    ours = bench_set(rs, tmp_path / "a", ("every4",), "viscal")["protocols"]["every4"]["TSAI"]
    theirs = bench_set(rs, tmp_path / "b", ("every4",), "dataset")["protocols"]["every4"]["TSAI"]
    # (not exactly equal: the fixed mount is a mean over views, whose translation part moves
    # with the board frame's origin; the translation error itself is the origin's, so it
    # differs between the frames -- only rotation and corners compare across them)
    assert np.isfinite(theirs["px"]) and theirs["px"] == pytest.approx(ours["px"], rel=0.01)
    assert theirs["r_deg"] == pytest.approx(ours["r_deg"], rel=0.01)
    rs.dataset_frame = None  # a frame the bench does not know: no corner score
    none = bench_set(rs, tmp_path / "c", ("every4",), "dataset")["protocols"]["every4"]["TSAI"]
    assert math.isnan(none["px"])


def test_tabb_loader_reads_its_two_files(tmp_path):
    from loaders import load_tabb

    rs = synthetic("eye-in-hand", 3, 7)
    robot, cali = ["3"], ["3"]
    for k, v in enumerate(rs.views):
        b = inv(v.flange)
        b[:3, 3] *= 1000.0
        robot += [" ".join(f"{x:.9f}" for x in row) for row in b] + [""]
        y = v.dataset_pose
        nums = [600, 0, 320, 0, 601, 240, 0, 0, 1, *y[:3, :3].ravel(), *(1000 * y[:3, 3]),
                -0.2, 0.1, 0, 0, 0.01, 0, 0, 0]
        cali.append(f"image{k}.png  " + " ".join(f"{x:.12g}" for x in nums))
    (tmp_path / "robot_cali.txt").write_text("\n".join(robot) + "\n")
    (tmp_path / "cali.txt").write_text("\n".join(cali) + "\n")
    got = load_tabb(tmp_path)
    assert np.allclose(got.flanges, rs.flanges, atol=1e-9)
    assert np.allclose([v.dataset_pose for v in got.views], [v.dataset_pose for v in rs.views])
    assert got.camera.fx == 600 and got.camera.distortion[0] == -0.2 and got.setup == "eye-in-hand"
