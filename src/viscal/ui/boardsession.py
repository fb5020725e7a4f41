"""The state behind the web pages for board hand-eye: a robot with a camera image, the
board detector, the previous (blue) and updated (green) calibrations, a board set with
its corner sidecar and images, and the result of the last calibration as a TF.

It answers the same calls as :class:`viscal.ui.session.Session` (the server does not
know which it has) -- live frame, take sample, summary, sample, sample image, valid /
invalid, calibrate, state -- plus the board's own: thumbnails, coverage, the TF texts.
The live part is :mod:`viscal.ui.boardlive`, the calibration :mod:`viscal.ui.boardcal`.

Per sample (summary, review): the detected corners (red), those the previous
calibration predicts (blue) and the updated one (green), the translation (m), rotation
(rad) and corner RMS (px) errors of both, and the calibration's outlier reasons.
Units: m, rad, px.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.capture.driver import RobotDriver
from viscal.errors import DataError
from viscal.kinematics.model import RobotModel
from viscal.ui.boardcal import BoardCalibration
from viscal.ui.boardlive import BoardLive
from viscal.ui.common import ConflictError, Job, SetFile, _num, _vec

PAGES = {"live": "board-live.html", "summary": "board-summary.html",
         "review": "board-review.html", "history": "history.html"}


def project_board(camera, model: RobotModel, q: np.ndarray, board_pts: np.ndarray) -> np.ndarray:
    """(K, 2) px: board-frame points (K, 3) m where ``model`` predicts them at joints q (J,)."""
    p = model.predict(np.asarray(q, float)[None], orientation=True)
    return np.asarray(camera.project(board_pts @ p.rotations[0].T + p.points[0]), float)


def pose_errors(model: RobotModel, q: np.ndarray, pos: np.ndarray, rotvec: np.ndarray):
    """(N,) translation (m) and rotation (rad) errors of measured board poses against the
    prediction of ``model`` at joints ``q`` (N, J)."""
    p = model.predict(q, orientation=True)
    dt = np.linalg.norm(p.points - pos, axis=1)
    dr = (Rotation.from_matrix(p.rotations) * Rotation.from_rotvec(rotvec).inv()).magnitude()
    return dt, dr


@dataclass
class BoardSession(SetFile, BoardLive, BoardCalibration):
    """A board robot (``driver.camera``; ``driver.board`` or ``board``), two calibrations
    and a set file (see the module doc)."""

    driver: RobotDriver
    previous: RobotModel
    data: str | None = None
    updated: RobotModel | None = None
    board: object | None = None          # a BoardGeometry (default: the driver's)
    display_scale: float = 1.0
    history_db: str | None = None
    robot_id: str | None = None
    lock: threading.RLock = field(default_factory=threading.RLock)

    pages = PAGES

    def __post_init__(self):
        from viscal.vision.targets import make_target

        if self.updated is None:
            self.updated = self.previous
        self.updated_note = "no calibration in this session yet: the updated calibration is the previous one"
        if self.board is None:
            self.board = getattr(self.driver, "board", None)
        if self.board is None:
            raise ConflictError("a board robot needs a board file")
        self.camera = self.driver.camera
        self.target = make_target(self.board, self.camera)
        self.board_square = float(self.board.square or self.board.marker)
        self.board_name = Path(self.board.path).name if self.board.path else self.board.kind
        self.simulated = hasattr(self.driver, "render")
        self.set_version = 0
        self.model_version = 0
        self.job = Job()
        self._set_cache = None
        self._img_cache: dict = {}
        self._live_init()
        self._cal_init()

    @property
    def images_dir(self) -> Path:
        p = Path(self._need_data())
        return p.parent / f"{p.stem}.images"

    # ----- what the server calls and the board session does not need -----------------------
    def close(self) -> None:
        pass

    def live_client(self, delta: int) -> None:
        pass

    def move(self, target) -> dict:
        with self.lock:
            self.driver.command(target if isinstance(target, dict) else np.asarray(target, float))
        return {"moving": True}

    def move_to_sample(self, index: int) -> dict:
        cs = self.read()
        self._check_index(cs, index)
        return self.move(dict(zip(cs.joint_names, cs.joints[index])))

    def remeasure(self, index: int) -> dict:
        raise ConflictError("a board sample is not re-measured: remove it and take a new one")

    def start_collection(self, resume: bool = False) -> dict:
        raise ConflictError("board sets are taken sample by sample (take sample)")

    def set_target(self, name: str) -> dict:
        raise ConflictError("a board robot has one target")

    # ----- the set ------------------------------------------------------------------------
    def _check_index(self, cs, index: int) -> None:
        if not 0 <= index < len(cs):
            raise DataError(f"sample {index} does not exist (the set has {len(cs)})",
                            path=self.data)

    def read(self):
        """(set, corners) as on disk, cached by file identity."""
        from viscal.corners import set_corners
        from viscal.dataset import read_set

        path = self._need_data()
        if not os.path.exists(path):
            raise ConflictError(f"{path}: no samples yet (take a sample)")
        st = os.stat(path)
        key = (path, st.st_mtime_ns, st.st_size)
        if self._set_cache is None or self._set_cache[0] != key:
            cs = read_set(path, self.previous.joint_names)
            self._set_cache = (key, cs, set_corners(cs))
        return self._set_cache[1]

    def corners(self):
        self.read()
        return self._set_cache[2]

    def _sample_corners(self, index: int):
        c = self.corners()
        if c is None:
            return np.empty((0, 2)), np.empty((0, 3))
        k = c.sample == index
        return c.uv[k], c.board[k]

    def _rows(self, cs, rows: np.ndarray | None = None) -> dict:
        """Per-sample arrays of set ``cs`` (its rows ``rows`` of the whole set, default
        all): the errors of both calibrations (m, rad, px)."""
        rows = np.arange(len(cs)) if rows is None else np.asarray(rows, int)
        n = len(cs)
        q = cs.joint_matrix(self.previous.joint_names)
        rot = cs.rotations()
        ok = np.isfinite(cs.measured).all(axis=1) & np.isfinite(q).all(axis=1)
        out = {k: np.full(n, np.nan) for k in ("t_prev", "t_upd", "r_prev", "r_upd",
                                               "c_prev", "c_upd")}
        if ok.any():
            out["t_prev"][ok], out["r_prev"][ok] = pose_errors(self.previous, q[ok],
                                                               cs.measured[ok], rot[ok])
            out["t_upd"][ok], out["r_upd"][ok] = pose_errors(self.updated, q[ok],
                                                             cs.measured[ok], rot[ok])
        for i in np.flatnonzero(ok):
            uv, bp = self._sample_corners(int(rows[i]))
            if len(uv):
                for m, key in ((self.previous, "c_prev"), (self.updated, "c_upd")):
                    d = project_board(self.camera, m, q[i], bp) - uv
                    out[key][i] = math.sqrt(float(np.mean(np.sum(d ** 2, axis=1))))
        return out

    def summary(self) -> dict:
        """Every sample: valid, reason, outlier reason, and the translation (m), rotation
        (rad) and corner RMS (px) errors of the previous and the updated calibration."""
        info = {"path": self.data, "kind": "board", "set_version": self.set_version,
                "model_version": self.model_version, "updated_note": self.updated_note,
                "job": self.job.as_dict(), "samples": [], "n": 0, "n_valid": 0,
                "camera": {"width": self.camera.width, "height": self.camera.height},
                "calibration": self.result_info()}
        if not self.data or not os.path.exists(self.data):
            return info
        cs = self.read()
        e = self._rows(cs)
        outl = self.outliers()
        for i in range(len(cs)):
            info["samples"].append({
                "index": i, "valid": bool(cs.valid[i]), "reason": cs.reason[i],
                "outlier": outl.get(i), **{k: _num(v[i]) for k, v in e.items()}})
        v = cs.valid & np.isfinite(e["t_prev"])
        mean = lambda a: _num(np.mean(a[v])) if v.any() else None  # noqa: E731
        rms = lambda a: _num(np.sqrt(np.mean(a[v] ** 2))) if v.any() else None  # noqa: E731
        info.update(n=len(cs), n_valid=int(cs.valid.sum()),
                    mean_previous=mean(e["t_prev"]), mean_updated=mean(e["t_upd"]),
                    corner_rms_previous=rms(e["c_prev"]), corner_rms_updated=rms(e["c_upd"]))
        return info

    def sample(self, index: int) -> dict:
        cs = self.read()
        self._check_index(cs, index)
        e = self._rows(cs.subset(np.array([index])), np.array([index]))
        q = cs.joint_matrix(self.previous.joint_names)[index]
        uv, _ = self._sample_corners(index)
        return {"index": index, "n": len(cs), "valid": bool(cs.valid[index]),
                "reason": cs.reason[index], "source": cs.source[index],
                "outlier": self.outliers().get(index), "n_corners": int(len(uv)),
                "joints": {n: _num(v) for n, v in zip(self.previous.joint_names, q)},
                "measured": _vec(cs.measured[index]),
                "quality": {n: _num(v[index]) for n, v in cs.quality.items()
                            if not n.startswith("cov_")},
                **{k: _num(v[0]) for k, v in e.items()}, "set_version": self.set_version}

    def _stored_image(self, index: int):
        from viscal.vision.depth import read_image

        p = self.images_dir / f"{index:04d}.png"
        return read_image(p) if p.is_file() else None

    def sample_image(self, index: int) -> bytes:
        """The paper's split view on this sample's corners (module doc)."""
        from viscal.ui import boarddraw
        from viscal.ui.render import encode_jpeg

        key = ("split", index, self.set_version, self.model_version)
        if key not in self._img_cache:
            s = self.sample(index)
            q = np.array([np.nan if s["joints"][n] is None else s["joints"][n]
                          for n in self.previous.joint_names])
            uv, bp = self._sample_corners(index)
            prev = upd = None
            if len(bp) and np.isfinite(q).all():
                prev = project_board(self.camera, self.previous, q, bp)
                upd = project_board(self.camera, self.updated, q, bp)
            f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
            text = (f"sample {index}: corner RMS previous {f(s['c_prev'])} px, new "
                    f"{f(s['c_upd'])} px" + ("" if s["valid"] else f"  ({s['reason']})"))
            img = boarddraw.split_corners(self._stored_image(index),
                                          (self.camera.width, self.camera.height), uv, prev,
                                          upd, text, scale=0.75 * self.display_scale)
            self._cache_put(key, encode_jpeg(img))
        return self._img_cache[key]

    def thumbnail(self, index: int) -> bytes:
        from viscal.ui import boarddraw
        from viscal.ui.render import encode_jpeg

        key = ("thumb", index, self.set_version)
        if key not in self._img_cache:
            cs = self.read()
            self._check_index(cs, index)
            img = self._stored_image(index)
            if img is None:
                img = np.zeros((self.camera.height, self.camera.width, 3), np.uint8)
            self._cache_put(key, encode_jpeg(boarddraw.thumbnail(img, self._sample_corners(index)[0])))
        return self._img_cache[key]

    def _cache_put(self, key, value) -> None:
        if len(self._img_cache) > 256:
            self._img_cache.clear()
        self._img_cache[key] = value

    def set_valid(self, index: int, valid: bool, reason: str = "") -> dict:
        """Remove a sample (invalid, with a reason) or restore it; the set is rewritten
        atomically, its corners and image stay (restore needs them)."""
        from viscal.dataset import write_set

        reason = " ".join(str(reason).split())[:200]
        with self.lock:
            cached = self.read()
            cs = cached.subset(np.arange(len(cached)))
            self._check_index(cs, index)
            if valid and not np.all(np.isfinite(cs.measured[index])):
                raise DataError(f"sample {index} has no measurement", path=self.data)
            cs.valid[index] = bool(valid)
            cs.reason[index] = "" if valid else (f"removed: {reason}" if reason else "removed")
            write_set(self.data, cs)
            self._changed()
            return self.sample(index)

    def coverage(self) -> dict:
        """The live page's coverage display (:mod:`viscal.ui.boardcoverage`)."""
        from viscal.ui.boardcoverage import MOUNT, coverage

        if not self.data or not os.path.exists(self.data):
            return coverage(self.previous, np.empty((0, len(self.previous.joint_names))),
                            np.empty((0, 3)), MOUNT)
        cs = self.read()
        v = np.flatnonzero(cs.valid)
        return coverage(self.previous, cs.joint_matrix(self.previous.joint_names)[v],
                        cs.rotations()[v] if len(v) else np.empty((0, 3)), MOUNT)

    def state(self) -> dict:
        d = self.driver
        out = {"robot": self.previous.name, "kind": "board", "backend": type(d).__name__,
               "simulated": self.simulated, "data": self.data,
               "setup": self.previous.meta.get("setup", ""), "board": self.board_name,
               "detector": self.board.kind, "joint_names": list(self.previous.joint_names),
               "limits": {n: [float(lo), float(hi)] for n, (lo, hi)
                          in zip(d.joint_names, np.asarray(d.limits))},
               "camera": {"width": self.camera.width, "height": self.camera.height},
               "modes": list(self.modes), "job": self.job.as_dict(),
               "set_version": self.set_version, "model_version": self.model_version,
               "updated_note": self.updated_note}
        views = getattr(d, "views", None)
        if views is not None:  # the simulator's suggested views (rad, the driver's order)
            out["views"] = [[float(v) for v in row] for row in views]
        return out
