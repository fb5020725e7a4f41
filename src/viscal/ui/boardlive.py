"""The board session's live part: the camera image with the detected corners and the
board's axes, the detection's status, and "take sample" -- the robot's joints (or flange
pose), the image and the detection recorded into the set together.

A sample is recorded only when the board is found (:class:`NoBoard` otherwise, nothing
written). Recording, under the session's robot lock: the image file first
(``<set stem>.images/NNNN.png``, atomically), then the corners into the sidecar
(:class:`viscal.corners.CornerWriter`, fsynced), then the set's row
(:class:`viscal.setwriter.SetWriter`, fsynced) -- so a set row never lacks its corners
or image, and both writers resume the files (a restarted server continues the set);
corners left by a row that was never written are dropped before the next sample.
Units: m, rad, px.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from viscal.errors import RobotError
from viscal.ui.common import ConflictError, _num, _vec

MOVED = 1e-4  # rad: a joint change beyond this between frames means the robot moves


def _trim_sidecar(path: Path, n: int) -> None:
    """Drop the sidecar's rows of samples ``>= n`` (atomically): corners written for a set
    row whose own write then failed (a crash between the two), so the next sample can
    take that index."""
    from viscal.corners import read_corners, write_corners

    if not path.exists():
        return
    c = read_corners(path)
    if len(c) and c.sample.max() >= n:
        keep = c.sample < n
        rows = [(int(s), c.ids[keep & (c.sample == s)], c.uv[keep & (c.sample == s)],
                 c.board[keep & (c.sample == s)]) for s in np.unique(c.sample[keep])]
        write_corners(path, c.camera, rows)


class NoBoard(ConflictError):
    """Take sample with no board found in the view: nothing is recorded."""


class BoardLive:
    """Mixed into :class:`viscal.ui.boardsession.BoardSession` (uses its driver, lock,
    previous / updated models, target detector and set path)."""

    def _live_init(self) -> None:
        self._frame_lock = threading.Lock()
        self._cache: tuple | None = None  # (joints bytes, image) of the last still render
        self.last_pose = None

    def _image(self, q_true: np.ndarray | None = None) -> tuple[np.ndarray, float, str]:
        """A camera image now: (BGR image, stamp s, source). The simulator re-renders
        when the robot moved and adds fresh sensor noise to a still view; while the robot
        moves it shows the simulator's quick preview render."""
        d = self.driver
        if not hasattr(d, "render"):
            latest = getattr(d, "latest_frame", None)
            frame = latest() if latest is not None else d.grab_frame()
            if frame is None or frame.left is None:
                raise RobotError("no camera image yet")
            return frame.left, frame.stamp, frame.source
        q = d.actual()
        if d.moving() and hasattr(d, "render_preview"):  # quick frames while it moves
            return d.render_preview(q), time.monotonic(), "sim board preview (moving)"
        key = q.tobytes()
        with self._frame_lock:
            if self._cache is None or self._cache[0] != key:
                self._cache = (key, d.render(q))
            img = self._cache[1]
        noise, _ = d._draw(img.shape, 1.0)
        out = np.clip(img + noise, 0, 255).astype(np.uint8)
        return out, time.monotonic(), "sim board render"

    def _joints(self) -> tuple[np.ndarray, float]:
        reading = self.driver.read_joints()
        where = {n: k for k, n in enumerate(self.driver.joint_names)}
        missing = [n for n in self.previous.joint_names if n not in where]
        if missing:
            raise RobotError(f"the robot does not report joints {missing}")
        return np.asarray(reading.positions, float)[[where[n] for n in
                                                     self.previous.joint_names]], reading.stamp

    def _status(self, pose) -> dict:
        ok = bool(pose.valid)
        reason = "" if ok else f"{pose.reason}: {pose.detail}".rstrip(": ")
        return {"found": ok, "reason": reason, "detector": pose.kind,
                "n_corners": int(pose.n_corners), "rms_px": _num(pose.rms_px),
                "position": _vec(pose.position) if ok else None,
                "rotvec": _vec(pose.rotvec) if ok else None,
                "detect_ms": _num(sum(pose.timings.values()))}

    def live_frame(self) -> tuple[bytes, dict]:
        """The live view now (JPEG) and its numbers: detection status, reason, detector,
        corners, reprojection RMS (px), the board pose (m, rad)."""
        from viscal.ui import boarddraw
        from viscal.ui.render import encode_jpeg

        t0 = time.perf_counter()
        with self.lock:
            q, stamp = self._joints()
            moving = bool(getattr(self.driver, "moving", lambda: False)())
        img, _, _ = self._image()
        pose = self.target.detect(img)
        self.last_pose = pose
        st = self._status(pose)
        text = (f"board found by the {pose.kind} detector: {pose.n_corners} corners, "
                f"RMS {pose.rms_px:.2f} px" if pose.valid else f"no board: {st['reason']}")
        view = boarddraw.live_view(img, self.camera, pose, 2 * self.board_square,
                                   [text + ("  (moving)" if moving else "")],
                                   scale=self.display_scale)
        jpeg = encode_jpeg(view)
        info = {"stamp": float(stamp), "moving": moving,
                "joints": {n: float(v) for n, v in zip(self.previous.joint_names, q)},
                "detection": st, "render_seconds": time.perf_counter() - t0,
                "set_version": self.set_version, "model_version": self.model_version}
        return jpeg, info

    def log_sample(self) -> dict:
        """Take sample: detect in a fresh image and record joints, image and detection
        (module doc); :class:`NoBoard` with the reason, nothing recorded, when the board
        is not found; ConflictError while the robot moves."""
        import cv2

        from viscal.capture.boards import QUALITY, _row
        from viscal.corners import CornerWriter, default_name
        from viscal.dataset import utc_session_label
        from viscal.fileio import atomic_write_bytes
        from viscal.setwriter import SetWriter

        path = self._need_data()
        with self.lock:
            if getattr(self.driver, "moving", lambda: False)():
                raise ConflictError("the robot is moving: take the sample when it is still")
            q, stamp = self._joints()
            img, _, source = self._image()
            pose = self.target.detect(img)
            self.last_pose = pose
            if not pose.valid:
                raise NoBoard(f"no sample taken: the board was not found "
                              f"({pose.reason}: {pose.detail})".replace(": )", ")"))
            folder = Path(path).parent
            meta = {"robot": self.previous.name, "capture": "viscal serve (board)",
                    "board": self.board_name, "corners": default_name(path),
                    "images": self.images_dir.name}
            with SetWriter(path, self.previous.joint_names, meta, quality_names=QUALITY,
                           resume=True, default_session=utc_session_label()) as w:
                index = len(w)
                _trim_sidecar(folder / default_name(path), index)
                cw = CornerWriter(folder / default_name(path), self.camera, resume=True)
                self.images_dir.mkdir(exist_ok=True)
                ok, png = cv2.imencode(".png", img)
                atomic_write_bytes(self.images_dir / f"{index:04d}.png", png.tobytes())
                y, qual, reason = _row(pose)
                with cw:
                    cw.append(index, pose.ids, pose.image_points, pose.object_points)
                w.append(q, y, valid=True, reason="", stamp=stamp,
                         source=f"taken live; {source}; image {self.images_dir.name}/"
                                f"{index:04d}.png", quality=qual)
            self._changed()
        return {"index": index, "valid": True, "detection": self._status(pose)}
