"""Loaders of public real hand-eye datasets into :class:`common.RealSet`, each reading the
dataset from the folder the user gives (nothing is copied into the repository).

* ``franka`` -- github kvasios/franka-handeye @ 0b9fe295adc20d3a147957f7d496f707aef46a32 (no
  licence file: read from the user's path only). Franka Panda, RealSense on the hand
  (eye-in-hand), 5x7 ChArUco (34 mm squares, 28 mm markers, DICT_6X6_250 -- its
  ``scripts/capture_data.py``), 12 views: ``data/captured-data/pose_*/{image.png,data.json}``
  with the 7 joint angles, ``O_T_EE`` (16 numbers), the factory intrinsics and distortion,
  and its own PnP pose ``T_cam_target_rvec/tvec`` (of OpenCV's board frame: at it, viscal's
  detected corners reproject to 0.72-0.83 px RMS per view, at viscal's own PnP 0.19-0.40). ``O_T_EE`` is Franka's base -> end
  effector; the capture script writes it row by row (``O_T_EE.extend(row)``), and the data
  say so too: read row-major it is the URDF's ``panda_link8 * Rz(-45 deg) * (0, 0,
  0.1034 m)`` at all 12 joint vectors to 6e-10 m and 1e-5 in the rotation matrix (read
  column-major its translation is 0), and TSAI on it fits the views to 3.4 mm / 0.48 deg
  where the inverse poses give 157 mm / 31 deg.
* ``ienebuse`` -- github ienebuse/hand-eye-calibration @
  ec88db07d09f659ee9124ea7a87cb871419945c2 (no licence file). An arm with an Azure Kinect
  (1280x720) on the flange and a chessboard on a machine's side (eye-in-hand: with 20 mm
  squares TSAI fits the views to 90 mm / 1.4 deg, the inverse poses to 219 mm / 33 deg); per
  folder ``ABpose_dataset.pickle`` (``robot_pos``: base -> flange 4x4 in mm, ``camera_pos``)
  and ``snapshot_K.png``; the intrinsics in ``dataset/camera_calibration_data/
  azureCam_params_720.npz`` (the images show 11 x 8 inner corners, 12 x 9 squares; its
  ``utility.py`` says 8 x 7, which no image has). The square size is nowhere in the
  repository (its ``camera_pos`` is not consistent with any one size); the robot's motion
  gives it: the square at which PARK's closed form fits each folder best is 33.3, 31.3,
  32.9, 33.3, 32.9 mm (data_set_78, dataset_100, highR_highT, highR_lowT, lowR_highT), so
  one board of 33 mm is declared for all. The folders are five captures of one rig. The
  pickle is read with an unpickler that admits numpy arrays only (no code can run).
* ``tabb`` -- Tabb & Ahmad Yousef's robot-world hand-eye dataset 1 (USDA Ag Data Commons), as
  OpenCV's tests ship it: github opencv/opencv ``testdata/cv/robot_world_hand_eye_calibration/
  {robot_cali.txt,cali.txt}`` (@ 635678b5 and 98fca8ca). 88 views, pose-only: per view the
  robot's ``B_i`` (4x4, mm; "the inverse of some other works", its README) and, per image, the
  intrinsics, the pattern's pose in the camera (R, t in mm) from the dataset's own PnP, and the
  distortion. Read as eye-in-hand with flange = ``B_i^-1`` and the poses as pattern -> camera:
  PARK fits the views to 7.7 mm / 0.41 deg, every other reading of the four (each transform or
  its inverse) to 14.7 mm or 272 mm. No images, so no corner score.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from common import RealSet, View, hom, inv

PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FRANKA_EE = hom(Rotation.from_euler("z", -np.pi / 4).as_matrix(), (0, 0, 0.1034))  # link8 -> EE


def _camera(k, dist, width, height, name):
    from viscal.vision.camera import PinholeCamera

    k = np.asarray(k, float)
    return PinholeCamera(int(width), int(height), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                         float(k[1, 2]), tuple(float(v) for v in np.ravel(dist)[:5]), name)


def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"{path}: not an image")
    return img.shape[1], img.shape[0]


def load_franka(root: str | Path) -> RealSet:
    """The Franka set (module doc) from ``root`` (the repository's extracted tree)."""
    root = Path(root)
    folders = sorted((root / "data" / "captured-data").glob("pose_*"))
    if not folders:
        raise FileNotFoundError(f"{root}: no data/captured-data/pose_* folders")
    views, cam = [], None
    for f in folders:
        d = json.loads((f / "data.json").read_text())
        if not d.get("charuco_detected", True):
            continue
        flange = np.asarray(d["O_T_EE"], float).reshape(4, 4)  # row-major (module doc)
        rv = np.asarray(d["T_cam_target_rvec"], float).reshape(3)
        tv = np.asarray(d["T_cam_target_tvec"], float).reshape(3)
        views.append(View(f.name, flange, np.asarray(d["joint_pose"], float), f / "image.png",
                          hom(Rotation.from_rotvec(rv).as_matrix(), tv)))
        if cam is None:
            cam = _camera(d["camera_intrinsics"], d["dist_coeffs"], *_image_size(f / "image.png"),
                          "franka-realsense")
    import yaml

    b = yaml.safe_load((root / "config" / "calibration_board_parameters.yaml").read_text())
    cols, rows = (int(v) for v in b["board_size"])  # OpenCV's CharucoBoard((5, 7)): 5 across
    board = dict(kind="charuco", rows=rows, cols=cols, square=float(b["square_length"]),
                 marker=float(b["marker_length"]), dictionary="DICT_6X6_250")
    from viscal.demo_board import panda_urdf

    return RealSet("franka", "eye-in-hand", views, cam, board,
                   "github kvasios/franka-handeye@0b9fe295adc20d3a147957f7d496f707aef46a32",
                   joint_names=PANDA_JOINTS, urdf=panda_urdf("panda.urdf"),
                   flange_link="panda_link8", flange_offset=FRANKA_EE, dataset_frame="opencv",
                   notes=["flange = O_T_EE (row-major; the end effector, 0.1034 m past link8)"])


class _NumpyOnly(pickle.Unpickler):
    """Admits numpy arrays and dtypes, nothing else (a pickle cannot run code through it)."""

    def find_class(self, module, name):
        if (module, name) in {("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer")}:
            from numpy._core.numeric import _frombuffer
            return _frombuffer
        if (module, name) == ("numpy", "dtype"):
            return np.dtype
        raise pickle.UnpicklingError(f"refused global {module}.{name}")


IENEBUSE_SETS = ("data_set_78", "dataset_100", "highR_highT", "highR_lowT", "lowR_highT")


def load_ienebuse(root: str | Path, folder: str = "data_set_78") -> RealSet:
    """One folder of the ienebuse sets (module doc); ``root`` holds ``dataset/``."""
    root = Path(root)
    base = root / "dataset" / folder if (root / "dataset").is_dir() else root
    with open(base / "ABpose_dataset.pickle", "rb") as fh:
        d = _NumpyOnly(fh).load()
    cal = np.load(root / "dataset" / "camera_calibration_data" / "azureCam_params_720.npz")
    robot = np.asarray(d["robot_pos"], float)
    index = list(d.get("index", range(len(robot))))
    views = []
    for k, i in enumerate(index):
        img = base / f"snapshot_{i}.png"
        if not img.exists():
            continue
        flange = robot[k].copy()
        flange[:3, 3] /= 1000.0  # mm -> m
        views.append(View(f"snapshot_{i}", flange, None, img, None))
    cam = _camera(cal["arr_1"], cal["arr_2"], *_image_size(views[0].image), "azure-kinect-720")
    board = dict(kind="chessboard", rows=9, cols=12, square=0.033)
    return RealSet(f"ienebuse-{folder}", "eye-in-hand", views, cam, board,
                   "github ienebuse/hand-eye-calibration@ec88db07d09f659ee9124ea7a87cb871419945c2", notes=[
                       "no joints (flange 4x4 in mm); square 33 mm, from the robot's motion"])


def _tabb_numbers(path: Path) -> np.ndarray:
    return np.array([float(x) for x in path.read_text().split()[1:]])


def load_tabb(root: str | Path) -> RealSet:
    """Tabb's robot-world hand-eye dataset 1 (module doc) from ``root`` holding its
    ``robot_cali.txt`` and ``cali.txt``: pose-only, the dataset's own PnP poses."""
    root = Path(root)
    robot = _tabb_numbers(root / "robot_cali.txt").reshape(-1, 4, 4)
    rows = [ln.split() for ln in (root / "cali.txt").read_text().splitlines()[1:] if ln.strip()]
    if len(rows) != len(robot):
        raise ValueError(f"{root}: {len(robot)} robot poses but {len(rows)} camera poses")
    views = []
    for k, (b, row) in enumerate(zip(robot, rows)):
        v = np.array([float(x) for x in row[1:]])
        cam = hom(v[9:18].reshape(3, 3), v[18:21] / 1000.0)  # the pattern in the camera, m
        flange = inv(hom(b[:3, :3], b[:3, 3] / 1000.0))        # B_i is base in the hand
        views.append(View(row[0], flange, None, None, cam))
    k = np.array([float(x) for x in rows[0][1:10]]).reshape(3, 3)
    dist = [float(x) for x in rows[0][22:27]]
    cam = _camera(k, dist, 640, 480, "tabb-dataset-1")
    return RealSet("tabb-1", "eye-in-hand", views, cam,
                   dict(kind="chessboard", rows=7, cols=9, square=0.0285),  # unused: no images
                   "opencv/opencv testdata/cv/robot_world_hand_eye_calibration @ 98fca8c",
                   notes=["pose-only, the dataset's own PnP (no images); robot B_i inverted"])


LOADERS = {"franka": load_franka, "ienebuse": load_ienebuse, "tabb": load_tabb}


def load(spec: str, path: str | Path) -> RealSet:
    """``spec`` = a loader name, optionally ``:folder`` (``ienebuse:dataset_100``)."""
    name, _, sub = spec.partition(":")
    if name not in LOADERS:
        raise KeyError(f"unknown dataset {name!r} (known: {', '.join(LOADERS)})")
    return LOADERS[name](path, sub) if sub else LOADERS[name](path)
