"""The board-target interface: an image in, the board pose in the camera frame with its 6x6
covariance out -- or a typed failure saying why.

Every member (:mod:`.chessboard`, :mod:`.charuco`, :mod:`.grid`; a single marker is a 1 x 1
grid) implements one method, ``_corners(gray) -> (image_points (N, 2) px, object_points
(N, 3) m, ids (N,)) or a failure``, or, with several detectors to try in turn,
``_candidates(gray)`` yielding ``(detector name, that)``; :meth:`BoardTarget.detect` does
the rest (grey conversion, checks, PnP, the covariance; :mod:`.pnp`) and keeps the first
detector whose board is valid (``BoardPose.detector`` names it). Bad *input* (an image of the wrong size or type) is a
:class:`~viscal.errors.VisionError`; an image in which the board is not found is a result
with ``valid = False`` and a ``reason``:

=====================  =====================================================================
reason                 meaning
=====================  =====================================================================
``no_board``           the detector found no board (no corners, no markers)
``too_few_corners``    fewer than ``min_corners`` corners (4 at least), or all on one line
``pnp_failed``         no finite pose, or the board seen from behind
``poor_fit``           reprojection RMS above ``max_rms_px`` (a wrong match or a bad camera)
=====================  =====================================================================
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import VisionError
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets.geometry import BoardGeometry
from viscal.vision.targets.pnp import solve_pose

REASONS = ("no_board", "too_few_corners", "pnp_failed", "poor_fit")
STAGES = REASONS  # how far a failed detection got, least first


@dataclass
class BoardPose:
    """A board detection. ``position`` (3,) m and ``rotvec`` (3,) rad: the board frame in
    the camera optical frame (``x_cam = R x_board + position``, ``R = exp(rotvec)``);
    ``cov`` (6, 6): covariance of the position error and of the rotation error
    ``log(R R_true^T)`` in (m, rad), both in the camera frame; ``cov_rotvec``: of the six
    numbers ``(position, rotvec)`` themselves (:mod:`.pnp`). NaN where not valid."""

    valid: bool
    reason: str | None = None
    detail: str = ""
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    rotvec: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cov: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan))
    cov_rotvec: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan))
    n_corners: int = 0
    rms_px: float = math.nan        # reprojection RMS per image coordinate
    sigma_px: float = math.nan      # corner noise the covariance assumes
    image_points: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    object_points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    ids: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    kind: str = ""
    timings: dict = field(default_factory=dict)  # ms per stage
    detector: str = ""              # which detector found the board (e.g. "sb+exhaustive")
    # the other planar PnP solution where it also fits (a single square marker), else NaN
    alt_position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alt_rotvec: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alt_rms_px: float = math.nan

    @property
    def rotation(self) -> np.ndarray:
        """R (3, 3) of ``rotvec``."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_rotvec(self.rotvec).as_matrix()

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations (6,) of the position (m) and rotation (rad) errors, camera
        frame (from ``cov``)."""
        return np.sqrt(np.diag(self.cov))

    def quality(self) -> dict[str, float]:
        """The calibration set's columns of this sample: ``rx, ry, rz`` and the quality
        columns ``n_points`` (corners), ``rms`` (px), ``sigma_pos`` (m), ``sigma_rot``
        (rad; root-mean-square of the three standard deviations each)."""
        s = self.sigma
        return {"rx": float(self.rotvec[0]), "ry": float(self.rotvec[1]),
                "rz": float(self.rotvec[2]), "n_points": float(self.n_corners),
                "rms": self.rms_px, "sigma_pos": float(np.sqrt(np.mean(s[:3] ** 2))),
                "sigma_rot": float(np.sqrt(np.mean(s[3:] ** 2)))}

    def alt_quality(self) -> dict[str, float]:
        """The set's quality columns ``alt_x .. alt_rz`` of the other PnP solution (NaN
        where there is none)."""
        return dict(zip(("alt_x", "alt_y", "alt_z", "alt_rx", "alt_ry", "alt_rz"),
                        map(float, np.concatenate([self.alt_position, self.alt_rotvec]))))

    def as_dict(self) -> dict:
        """JSON-ready (NaN -> null); pixel arrays left out."""
        def clean(a):
            a = np.asarray(a, float)
            return [clean(x) for x in a] if a.ndim else (float(a) if np.isfinite(a) else None)

        return {"valid": self.valid, "reason": self.reason, "detail": self.detail,
                "kind": self.kind, "position": clean(self.position),
                "rotvec": clean(self.rotvec), "cov": clean(self.cov),
                "sigma": clean(self.sigma), "n_corners": self.n_corners,
                "rms_px": clean(self.rms_px), "sigma_px": clean(self.sigma_px),
                "detector": self.detector, "alt_position": clean(self.alt_position),
                "alt_rotvec": clean(self.alt_rotvec), "alt_rms_px": clean(self.alt_rms_px),
                "timings": {k: round(v, 3) for k, v in self.timings.items()}}


def to_gray(image: np.ndarray, path: str | None = None) -> np.ndarray:
    """An 8-bit grey image from a grey (H, W), colour (H, W, 3, BGR) or BGRA image."""
    import cv2

    img = np.asarray(image)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise VisionError(f"a board image must be 8-bit (or 16-bit), got {img.dtype}", path=path)
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    raise VisionError(f"a board image must be grey or colour, got shape {img.shape}", path=path)


class BoardTarget:
    """A board detector for one :class:`BoardGeometry` and one camera (see module doc).

    ``min_corners``: fewest corners for a pose (default 6, 4 for marker grids: one marker;
    at least 4); ``max_rms_px``: largest reprojection RMS of a valid pose (px)."""

    def __init__(self, board: BoardGeometry, camera: PinholeCamera, min_corners: int = 6,
                 max_rms_px: float = 2.0):
        self.board = board
        self.camera = camera
        self.min_corners = max(4, int(min_corners))
        self.max_rms_px = float(max_rms_px)
        if not (math.isfinite(self.max_rms_px) and self.max_rms_px > 0):
            raise VisionError("the largest reprojection RMS (max_rms_px, --max-rms) must be a "
                              f"positive number of px, got {max_rms_px!r}")

    def _corners(self, gray: np.ndarray):
        """(image_points (N, 2), object_points (N, 3), ids (N,)) or a str: the reason
        (one of ``no_board``, ``too_few_corners``) and a detail after ': '."""
        raise NotImplementedError

    def _candidates(self, gray: np.ndarray):
        """``(detector name, corners or failure)`` for each detector to try, in order (one
        by default: :meth:`_corners` under the name :attr:`detector_name`)."""
        yield self.detector_name, self._corners(gray)

    detector_name = ""

    def _fail(self, reason: str, detail: str, **kw) -> BoardPose:
        return BoardPose(False, reason, detail, kind=self.board.kind, **kw)

    def detect(self, image: np.ndarray, path: str | None = None) -> BoardPose:
        """The board pose in ``image`` (grey or BGR colour, of the camera's size): the first
        detector (:meth:`_candidates`) whose board gives a valid pose; else the failure
        that went furthest (a poor fit before no board)."""
        self.camera.check_image(np.asarray(image).shape[:2], path=path, what="board image")
        t0 = time.perf_counter()
        gray = to_gray(image, path)
        failures, tried = [], []
        for name, found in self._candidates(gray):
            tried.append(name)
            out = self._pose(found, name, t0)
            if out.valid:
                return out
            failures.append(out)
        best = max(failures, key=lambda f: STAGES.index(f.reason))
        if len(tried) > 1 and best.reason == "no_board":
            best.detail += f" (tried {', '.join(tried)})"
            best.detector = ""  # none found a board
        return best

    def _pose(self, found, name: str, t0: float) -> BoardPose:
        t1 = time.perf_counter()
        timings = {"detect": (t1 - t0) * 1e3}
        if isinstance(found, str):
            reason, _, detail = found.partition(": ")
            return self._fail(reason, detail, timings=timings, detector=name)
        img, obj, ids = found
        if len(img) < self.min_corners:
            return self._fail("too_few_corners", f"{len(img)} corners (at least "
                              f"{self.min_corners})", n_corners=len(img), timings=timings,
                              detector=name)
        centred = obj[:, :2] - obj[:, :2].mean(axis=0)
        if np.linalg.svd(centred, compute_uv=False)[-1] < 1e-6 * max(self.board.size):
            return self._fail("too_few_corners", f"the {len(img)} corners lie on one line",
                              n_corners=len(img), timings=timings, detector=name)
        sol = solve_pose(obj, img, self.camera, self.board.corner_sigma)
        timings["pose"] = (time.perf_counter() - t1) * 1e3
        out = BoardPose(True, None, "", sol["position"], sol["rotvec"], sol["cov"],
                        sol["cov_rotvec"], len(img), sol["rms"], sol["sigma"], img, obj,
                        np.asarray(ids), self.board.kind, timings, name)
        if sol["alt_ok"] and sol["alt_rms"] <= self.max_rms_px:
            out.alt_position, out.alt_rotvec = sol["alt_position"], sol["alt_rotvec"]
            out.alt_rms_px = sol["alt_rms"]
        if not sol["ok"]:
            out.valid, out.reason = False, "pnp_failed"
            out.detail = ("the board is seen from behind" if not sol["facing"]
                          else "no finite pose with a regular covariance")
        elif sol["rms"] > self.max_rms_px:
            out.valid, out.reason = False, "poor_fit"
            out.detail = f"reprojection RMS {sol['rms']:.2f} px > {self.max_rms_px:g} px"
        return out


def make_target(board: BoardGeometry, camera: PinholeCamera, **options) -> BoardTarget:
    """The detector of ``board.kind`` (options: see :class:`BoardTarget` and the member)."""
    if board.kind == "chessboard":
        from viscal.vision.targets.chessboard import Chessboard as cls
    elif board.kind == "charuco":
        from viscal.vision.targets.charuco import Charuco as cls
    else:  # grid, marker (a 1 x 1 grid)
        from viscal.vision.targets.grid import MarkerGrid as cls
    return cls(board, camera, **options)
