"""The one in-memory form every real-data loader produces, rigid-transform helpers, and the
held-out metrics (SI units inside: m, rad, px; the table prints mm and degrees).

A :class:`RealSet` is what a dataset gives: per view the robot's joints (rad) and/or its
flange pose (base -> flange, 4x4, m), the image (a path) and, when the dataset has one, its
own PnP pose of the target in the camera; the camera, the board (a viscal board-file dict)
and the setup (``eye-in-hand``: camera on the flange, target fixed in the base;
``eye-to-hand``: camera fixed, target on the flange). :func:`detect` adds viscal's own
detections (the same detector ``viscal ingest-images`` runs): per view the target pose in
the camera, the detected corners (px, raw image) and their board-frame points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

SETUPS = ("eye-in-hand", "eye-to-hand")


@dataclass
class View:
    """One robot pose and what the camera saw there."""

    name: str
    flange: np.ndarray                      # (4, 4) base -> flange (m)
    joints: np.ndarray | None = None        # (J,) rad, or None (a pose-only set)
    image: Path | None = None               # the image file, or None (a pose-only set)
    dataset_pose: np.ndarray | None = None  # (4, 4) the dataset's own target-in-camera PnP


@dataclass
class RealSet:
    """A public real hand-eye dataset in the common form (see the module doc)."""

    name: str
    setup: str
    views: list[View]
    camera: object                          # viscal.vision.camera.PinholeCamera
    board: dict                             # a viscal board file's fields
    source: str                             # repository + commit, as read
    joint_names: list[str] | None = None    # names of View.joints (a URDF's)
    urdf: Path | None = None                # the robot's URDF when there are joints
    flange_link: str | None = None          # the URDF link whose pose View.flange is
    flange_offset: np.ndarray = field(default_factory=lambda: np.eye(4))  # flange_link -> flange
    dataset_frame: str | None = None        # 'opencv': its own poses are of OpenCV's board frame
    notes: list[str] = field(default_factory=list)

    def __post_init__(self):
        if self.setup not in SETUPS:
            raise ValueError(f"{self.name}: setup must be one of {SETUPS}, got {self.setup!r}")

    @property
    def flanges(self) -> np.ndarray:
        return np.stack([v.flange for v in self.views])


@dataclass
class Detections:
    """Per view: ``valid`` (bool), ``poses`` (N, 4, 4) target in camera (NaN where not
    valid), ``corners`` / ``points`` lists of (K, 2) px and (K, 3) m (board frame)."""

    valid: np.ndarray
    poses: np.ndarray
    corners: list
    points: list
    kind: str = "viscal"   # 'viscal' (viscal's detector + PnP) or 'dataset' (its own PnP)


def hom(r, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.asarray(r, float).reshape(3, 3)
    m[:3, 3] = np.asarray(t, float).reshape(3)
    return m


def inv(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(t)
    r = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = r
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", r, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def mean_pose(ts: np.ndarray) -> np.ndarray:
    """The mean rigid transform of (N, 4, 4) (chordal rotation mean, mean translation)."""
    return hom(Rotation.from_matrix(ts[:, :3, :3]).mean().as_matrix(), ts[:, :3, 3].mean(axis=0))


def pose_errors(pred: np.ndarray, meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per view: translation error (m) and rotation angle (rad) between (N, 4, 4) poses."""
    dt = np.linalg.norm(pred[:, :3, 3] - meas[:, :3, 3], axis=1)
    rel = pred[:, :3, :3] @ np.swapaxes(meas[:, :3, :3], 1, 2)
    return dt, Rotation.from_matrix(rel).magnitude()


def corner_errors(pred: np.ndarray, corners: list, points: list, camera) -> list[np.ndarray]:
    """Per view: the distances (px) between the detected corners and the board points
    projected through the camera (with its distortion) at the predicted pose."""
    import cv2

    k = camera.K
    d = camera._dist5() if camera.has_distortion else np.zeros(5)
    out = []
    for t, uv, xyz in zip(pred, corners, points):
        if uv is None or len(uv) == 0:
            out.append(np.empty(0))
            continue
        rv = cv2.Rodrigues(np.ascontiguousarray(t[:3, :3]))[0]
        proj = cv2.projectPoints(np.asarray(xyz, float).reshape(-1, 1, 3), rv, t[:3, 3].copy(), k, d)[0]
        out.append(np.linalg.norm(proj.reshape(-1, 2) - np.asarray(uv, float).reshape(-1, 2), axis=1))
    return out


def rms(values) -> float:
    a = np.concatenate([np.atleast_1d(np.asarray(v, float)) for v in values]) if len(values) else np.empty(0)
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a ** 2))) if a.size else math.nan


def rounded_pose(t: np.ndarray, step_m: float = 0.1) -> tuple[tuple, tuple]:
    """(xyz, rpy) of a transform rounded as a person guesses a mount: translation to
    ``step_m``, each URDF roll-pitch-yaw angle to a multiple of 90 degrees."""
    xyz = tuple(float(round(v / step_m) * step_m) for v in t[:3, 3])
    yaw, pitch, roll = Rotation.from_matrix(t[:3, :3]).as_euler("ZYX")
    q = math.pi / 2
    return xyz, tuple(float(round(a / q) * q) for a in (roll, pitch, yaw))


def rpy_matrix(xyz, rpy) -> np.ndarray:
    """The URDF origin (xyz, rpy) as a 4x4 transform."""
    return hom(Rotation.from_euler("ZYX", [rpy[2], rpy[1], rpy[0]]).as_matrix(), xyz)


def detect(rs: RealSet, use: str = "viscal") -> Detections:
    """viscal's detections of the set's images (``use='viscal'``: the detector and PnP of
    ``viscal ingest-images``, :mod:`viscal.vision.targets`), or the dataset's own PnP poses
    (``use='dataset'``; the corners then are viscal's detections, their board points
    moved into the dataset's board frame when the loader names it -- ``opencv``: origin at
    the pattern's top-left corner, y down, z into the board -- else none, and no corner
    score)."""
    import cv2

    from viscal.vision.targets import board_from_dict, make_target

    n = len(rs.views)
    valid = np.zeros(n, bool)
    poses = np.full((n, 4, 4), np.nan)
    corners, points = [None] * n, [None] * n
    target = make_target(board_from_dict(dict(rs.board)), rs.camera) if any(
        v.image is not None for v in rs.views) else None
    for k, v in enumerate(rs.views):
        if v.image is not None and target is not None:
            img = cv2.imread(str(v.image), cv2.IMREAD_COLOR)
            bp = target.detect(img, str(v.image)) if img is not None else None
            if bp is not None and bp.valid:
                corners[k], points[k] = bp.image_points, bp.object_points
                if use == "viscal":
                    valid[k] = True
                    poses[k] = hom(Rotation.from_rotvec(bp.rotvec).as_matrix(), bp.position)
        if use == "dataset" and v.dataset_pose is not None:
            valid[k] = True
            poses[k] = v.dataset_pose
            if rs.dataset_frame == "opencv" and points[k] is not None:
                w, h = target.board.size
                p = points[k]
                points[k] = np.column_stack([p[:, 0] + w / 2, h / 2 - p[:, 1], -p[:, 2]])
            else:
                corners[k] = points[k] = None
    return Detections(valid, poses, corners, points, kind=use)
