"""The state behind the web pages: one robot, the previous and updated calibrations, one
calibration set, and at most one background job (an active collection) at a time.

Everything here is SI (rad, m, s) and independent of HTTP; :mod:`viscal.ui.server` only
translates requests. Every robot access goes through one lock, so the live view, a
collection running in the background and a re-measurement never talk to the robot at the
same time.

Live frames: the simulator is rendered at a reduced *preview* resolution without noise
(the image a person looks at), while the visual measurement (red) comes from full-resolution
noisy frames searched by the BallFinder in a background worker, as fast as a share of one
core allows; a measurement taken before the robot last moved is marked stale.

Several arms (:mod:`viscal.ui.targets`): one target is measured at a time
(:meth:`Session.set_target`, ``viscal serve --target``): the live view's red measurement,
logged samples and the simulator's frames are of it, while every hand's prediction is drawn;
the summary and review use each sample's own target.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from viscal.capture.active import QUALITY, Progress, collect, measure, remeasure
from viscal.capture.configs import read_configs
from viscal.capture.driver import RobotDriver
from viscal.dataset import read_set, utc_session_label, write_set
from viscal.setwriter import SetWriter
from viscal.errors import DataError, RobotError, ViscalError
from viscal.kinematics.model import RobotModel
from viscal.ui import targets
from viscal.ui.common import ConflictError, Job, SetFile, _Locked, _backup, _num, _vec  # noqa: F401
from viscal.ui.render import Overlay, depth_to_bgr, encode_jpeg, preview_camera, split_view
from viscal.vision.ballfinder import BallResult

MOVED = 2e-3  # rad: a joint change beyond this makes an older measurement stale
RNG_SEED = 12345  # the live renders' noise: one generator per use, from (seed, counter)


@dataclass
class Detection:
    """The latest visual measurement of the live view."""

    result: BallResult
    q: np.ndarray          # joint angles (model order, rad) at which the frame was taken
    wall: float            # time.monotonic() when it was taken
    seconds: float         # what the grab + BallFinder took


@dataclass
class Session(SetFile, targets.MeasuredTarget):
    """A robot, two calibrations (previous = blue, updated = green) and a set file."""

    driver: RobotDriver
    previous: RobotModel
    data: str | None = None
    updated: RobotModel | None = None
    configs: str | None = None
    live_scale: float = 0.375        # preview render resolution (fraction of the camera's)
    display_scale: float = 0.75      # size of each half of the split view
    detect_share: float = 0.25       # at most this fraction of wall time in the live BallFinder
    realtime: bool = True            # the simulator's clock follows the wall clock
    seed_error: float = 0.25
    target: str | None = None        # several arms: the fixture measured (default the primary)
    lock: threading.RLock = field(default_factory=threading.RLock)

    def __post_init__(self):
        if self.updated is None:
            self.updated = self.previous
        self.updated_note = "no calibration in this session yet: the updated calibration is the previous one"
        self.robot = _Locked(self.driver, self.lock)
        self.t_index = int(self.previous.target_index([self.target])[0])
        self._target_changed()
        self.preview = preview_camera(self.driver.camera, self.live_scale)
        self.simulated = hasattr(self.driver, "scene") and hasattr(self.driver, "noise")
        self.detection: Detection | None = None
        self.set_version = 0
        self.model_version = 0
        self.job = Job()
        self.last_result = None
        self._wall = time.monotonic()
        self._rng_lock = threading.Lock()
        self._rng_count = 0
        self._stop = threading.Event()
        self._live_clients = 0
        self._live_cv = threading.Condition()
        self._detector = threading.Thread(target=self._detect_loop, name="viscal-live-detect",
                                          daemon=True)
        self._detector.start()
        self._set_cache: tuple | None = None
        self._img_cache: dict = {}

    # ----- lifecycle ---------------------------------------------------------------------
    def close(self) -> None:
        self._stop.set()
        with self._live_cv:
            self._live_cv.notify_all()
        self._detector.join(timeout=5)

    def live_client(self, delta: int) -> None:
        with self._live_cv:
            self._live_clients = max(0, self._live_clients + delta)
            self._live_cv.notify_all()

    def _new_rng(self) -> np.random.Generator:
        """A generator of its own for one render (a Generator is not thread-safe, and the
        detector thread and the request workers render at the same time)."""
        with self._rng_lock:
            self._rng_count += 1
            count = self._rng_count
        return np.random.default_rng([RNG_SEED, count])

    def _no_job(self) -> None:
        """Refuse while a collection runs (call it under :attr:`lock`, together with
        whatever touches the set, so a collection cannot start in between)."""
        if self.job.running:
            raise ConflictError("a collection is running; wait for it to finish")

    def _check_index(self, cs, index: int) -> None:
        if not 0 <= index < len(cs):
            raise DataError(f"sample {index} does not exist (the set has {len(cs)})",
                            path=self.data)

    # ----- robot -----------------------------------------------------------------------
    def _tick(self) -> None:
        """Let the simulator's virtual clock follow the wall clock (motion plays live)."""
        now = time.monotonic()
        dt, self._wall = now - self._wall, now
        if self.simulated and self.realtime and dt > 0:
            self.driver.sleep(min(dt, 1.0))

    def _joints(self) -> tuple[np.ndarray, float]:
        reading = self.driver.read_joints()
        where = {n: k for k, n in enumerate(self.driver.joint_names)}
        missing = [n for n in self.previous.joint_names if n not in where]
        if missing:
            raise RobotError(f"the robot does not report joints {missing}")
        q = np.asarray(reading.positions, float)[[where[n] for n in self.previous.joint_names]]
        return q, reading.stamp

    def _snapshot(self):
        """Under the lock: joint angles (model order), stamp and the simulator's scene."""
        with self.lock:
            self._tick()
            q, stamp = self._joints()
            scene = self.driver.scene() if self.simulated else None
            moving = self._moving()
        return q, stamp, scene, moving

    def _moving(self) -> bool:
        d = self.driver
        if self.simulated and hasattr(d, "actual"):
            q0 = d.actual()
            m = getattr(d, "_motion", None)
            tele = getattr(d, "_teleop", None)
            t = d.now()
            if tele is not None:
                return any(mm.t0 <= t <= mm.t1 and not np.allclose(mm.q0, mm.q1) for mm in tele)
            return m is not None and t < m.t1 and not np.allclose(q0, m.q1)
        moving = getattr(d, "moving", None)  # a live robot that knows (ROS 2)
        return bool(moving()) if callable(moving) else False

    def move(self, target: dict | list) -> dict:
        """Command the robot (checked by the driver) to a configuration (rad)."""
        if isinstance(target, dict):
            q = target
        else:
            q = np.asarray(target, dtype=float)
        with self.lock:
            self._no_job()
            self._tick()
            self.driver.command(q)
        return {"moving": True}

    def move_to_sample(self, index: int) -> dict:
        cs = self.read()
        self._check_index(cs, index)
        target = dict(zip(cs.joint_names, cs.joints[index]))
        if not all(np.isfinite(v) for v in target.values()):
            raise DataError(f"sample {index} has no joint angles", path=self.data)
        return self.move({n: target[n] for n in self.driver.joint_names})

    # ----- live view -------------------------------------------------------------------
    def _detect_loop(self) -> None:
        while not self._stop.is_set():
            with self._live_cv:
                while self._live_clients == 0 and not self._stop.is_set():
                    self._live_cv.wait(0.5)
            if self._stop.is_set():
                return
            t0 = time.perf_counter()
            try:
                det = self._detect_once()
            except ViscalError:
                det = None
            spent = time.perf_counter() - t0
            if det is not None:
                self.detection = det
            self._stop.wait(max(0.05, spent * (1 - self.detect_share) / self.detect_share))

    def _detect_once(self) -> Detection:
        from viscal.sim.scene import render_depth

        t0 = time.perf_counter()
        with self.lock:
            self._tick()
            q, _ = self._joints()
            if self.simulated:
                scene = self.driver.scene()
                noise = self.driver.noise
            else:
                frame = _live_frame(self.driver)
        if self.simulated:
            depth, _ = render_depth(scene, self.driver.camera, self._new_rng(), noise)
        elif frame is None:
            raise RobotError("no camera frame yet")
        else:
            depth = _depth_of(frame)
        seed = self.previous.predict(q[None], target=self.t_index).points[0]
        res = self.finder.find(depth, seed)
        return Detection(res, q, time.monotonic(), time.perf_counter() - t0)

    def live_frame(self) -> tuple[bytes, dict]:
        """The split view now (JPEG) and the numbers shown beside it (SI)."""
        t0 = time.perf_counter()
        q, stamp, scene, moving = self._snapshot()
        k = self.t_index
        prev = self.previous.predict(q[None], target=k).points[0]
        upd = self.updated.predict(q[None], target=k).points[0]
        others = targets.others(self.previous, self.updated, q, k) if self.several else ()
        if self.simulated:
            from viscal.sim.scene import render_depth
            depth, _ = render_depth(scene, self.preview, self._new_rng(), None)
        else:
            with self.lock:
                frame = _live_frame(self.driver)
            if frame is None:  # a live robot's camera has sent nothing yet: a blank view
                cam = self.driver.camera
                depth = np.full((cam.height, cam.width), np.nan, np.float32)
            else:
                depth = _depth_of(frame)
        base = depth_to_bgr(depth, float(prev[2]))
        det = self.detection
        measured, stale, reason, age = None, False, "no measurement yet", None
        if det is not None:
            age = time.monotonic() - det.wall
            stale = bool(np.max(np.abs(det.q - q)) > MOVED)
            if det.result.valid:
                measured, reason = det.result.center, ""
            else:
                reason = f"{det.result.reason}: {det.result.detail}"
        ov = Overlay(measured, prev, upd, self.previous.fixtures[k].radius, stale,
                     self.target_name if self.several else "", others)
        img = split_view(base, self.driver.camera, ov, scale=self.display_scale,
                         caption=f"t = {stamp:.2f} s" + ("  moving" if moving else ""))
        jpeg = encode_jpeg(img)
        err = lambda p: _num(np.linalg.norm(measured - p)) if measured is not None else None  # noqa: E731
        info = {
            "stamp": float(stamp), "moving": moving,
            "joints": {n: float(v) for n, v in zip(self.previous.joint_names, q)},
            "previous": _vec(prev), "updated": _vec(upd),
            "measured": _vec(measured) if measured is not None else None,
            "stale": stale, "reason": reason,
            "measurement_age": _num(age) if age is not None else None,
            "error_previous": err(prev), "error_updated": err(upd),
            "render_seconds": time.perf_counter() - t0,
            "set_version": self.set_version, "model_version": self.model_version,
        }
        info.update(self._live_targets(prev, upd, others, _vec))
        return jpeg, info

    def log_sample(self) -> dict:
        """GenVisCalData's "log": measure now (full resolution) and append to the set."""
        path = self._need_data()
        with self.lock:
            self._no_job()
            self._tick()
            q, stamp, frame, res = measure(self.robot, self.previous, self.finder,
                                           target=self.t_index)
            with SetWriter(path, self.previous.joint_names, {"robot": self.previous.name},
                           quality_names=QUALITY, resume=True, default_session=utc_session_label(),
                           target=self.target_name if self.several else None) as w:
                w.append(q, res.center if res.valid else None, valid=bool(res.valid),
                         reason="" if res.valid else f"{res.reason}: {res.detail}",
                         stamp=stamp, source=f"logged live; {frame.source}",
                         quality=res.quality())
                index = len(w) - 1
        self.detection = Detection(res, q, time.monotonic(), 0.0)
        self._changed()
        return {"index": index, "valid": bool(res.valid), "reason": res.reason,
                "measured": _vec(res.center)}

    # ----- the calibration set ---------------------------------------------------------
    def read(self):
        path = self._need_data()
        if not os.path.exists(path):
            raise ConflictError(f"{path}: no such calibration set yet (log a sample or "
                                "start a collection)")
        st = os.stat(path)
        key = (path, st.st_mtime_ns, st.st_size)
        if self._set_cache is None or self._set_cache[0] != key:
            self._set_cache = (key, read_set(path, self.previous.joint_names))
        return self._set_cache[1]

    def summary(self) -> dict:
        """SumVisCal: every sample's measurement and both predictions, in 3-D and in
        pixels, with the distance errors (m)."""
        cam = self.driver.camera
        info = {"path": self.data, "camera": {"width": cam.width, "height": cam.height},
                "set_version": self.set_version, "model_version": self.model_version,
                "updated_note": self.updated_note, "job": self.job.as_dict(), "samples": [],
                "n": 0, "n_valid": 0, "mean_previous": None, "mean_updated": None}
        if not self.data or not os.path.exists(self.data):
            return info
        cs = self.read()
        q = cs.joint_matrix(self.previous.joint_names)
        t = targets.of_set(self.previous, cs, self.data)
        ok = np.all(np.isfinite(q), axis=1)
        prev = np.full((len(cs), 3), np.nan)
        upd = np.full((len(cs), 3), np.nan)
        if ok.any():
            prev[ok] = targets.predict_each(self.previous, q[ok], t[ok])
            upd[ok] = targets.predict_each(self.updated, q[ok], t[ok])
        e_prev = np.linalg.norm(prev - cs.measured, axis=1)
        e_upd = np.linalg.norm(upd - cs.measured, axis=1)
        m_px, p_px, u_px = (_pixels(cam, p) for p in (cs.measured, prev, upd))
        for i in range(len(cs)):
            info["samples"].append({
                "index": i, "valid": bool(cs.valid[i]), "reason": cs.reason[i],
                "measured_px": m_px[i], "previous_px": p_px[i],
                "updated_px": u_px[i], "error_previous": _num(e_prev[i]),
                "error_updated": _num(e_upd[i]),
                **({"target": self.previous.fixtures[t[i]].name} if self.several else {})})
        info["by_target"] = targets.means(self.previous, t, cs.valid, e_prev, e_upd,
                                          lambda e: _num(e.mean()))
        v = cs.valid & np.isfinite(e_prev)
        info.update(n=len(cs), n_valid=int(cs.valid.sum()),
                    mean_previous=_num(e_prev[v].mean()) if v.any() else None,
                    mean_updated=_num(e_upd[v].mean()) if v.any() else None)
        return info

    def sample(self, index: int) -> dict:
        """RoboVisCal: one sample's numbers (SI)."""
        cs = self.read()
        self._check_index(cs, index)
        q = cs.joint_matrix(self.previous.joint_names)[index]
        k = int(targets.of_set(self.previous, cs.subset(np.array([index])), self.data)[0])
        has_q = bool(np.all(np.isfinite(q)))
        prev = self.previous.predict(q[None], target=k).points[0] if has_q else np.full(3, np.nan)
        upd = self.updated.predict(q[None], target=k).points[0] if has_q else np.full(3, np.nan)
        m = cs.measured[index]
        return {"index": index, "n": len(cs), "valid": bool(cs.valid[index]),
                "reason": cs.reason[index], "source": cs.source[index],
                "stamp": _num(cs.stamp[index]),
                "joints": {n: _num(v) for n, v in zip(self.previous.joint_names, q)},
                "measured": _vec(m), "previous": _vec(prev), "updated": _vec(upd),
                "error_previous": _num(np.linalg.norm(prev - m)),
                "error_updated": _num(np.linalg.norm(upd - m)),
                "quality": {n: _num(v[index]) for n, v in cs.quality.items()},
                "set_version": self.set_version,
                **({"target": self.previous.fixtures[k].name, "target_index": k}
                   if self.several else {})}

    def sample_image(self, index: int) -> bytes:
        """The split view of a stored sample: the simulator re-renders what the camera saw
        at the sample's joint angles (a real robot's sets hold no images: black)."""
        key = (index, self.set_version, self.model_version, self.data)
        if key in self._img_cache:
            return self._img_cache[key]
        s = self.sample(index)
        cam = self.driver.camera
        q = np.array([s["joints"][n] if s["joints"][n] is not None else np.nan
                      for n in self.previous.joint_names])
        if self.simulated and np.all(np.isfinite(q)):
            from viscal.sim.scene import render_depth
            where = {n: k for k, n in enumerate(self.previous.joint_names)}
            qd = np.array([q[where[n]] for n in self.driver.joint_names])
            with self.lock:
                scene = self.driver.scene(qd)  # the other arms too (occluders)
            depth, _ = render_depth(scene, self.preview, self._new_rng(), None)
            base = depth_to_bgr(depth, s["previous"][2] if s["previous"] else None)
            note = "image re-rendered by the simulator at this sample's joint angles"
        else:
            base = np.zeros((cam.height, cam.width, 3), np.uint8)
            note = "no image stored with the set"
        nan3 = np.full(3, np.nan)
        arr = lambda v: np.asarray(v, float) if v is not None else nan3  # noqa: E731
        k = s.get("target_index", 0)
        ov = Overlay(arr(s["measured"]) if s["measured"] else None, arr(s["previous"]),
                     arr(s["updated"]), self.previous.fixtures[k].radius,
                     label=s.get("target", ""), others=targets.others(
                         self.previous, self.updated, q, k) if self.several and np.all(
                         np.isfinite(q)) else ())
        state = "valid" if s["valid"] else f"INVALID: {s['reason']}"
        img = split_view(base, cam, ov, scale=self.display_scale,
                         caption=f"sample {index} of {s['n']}  {state}  ({note})")
        jpeg = encode_jpeg(img)
        if len(self._img_cache) > 64:
            self._img_cache.clear()
        self._img_cache[key] = jpeg
        return jpeg

    def set_valid(self, index: int, valid: bool, reason: str = "") -> dict:
        """Mark a sample invalid (with a reason) or valid again; the file is rewritten
        atomically and keeps every sample.

        The check for a collection, the read, the rewrite and the cache update hold
        :attr:`lock`, as every other writer of the set does (logging, re-measuring, starting
        a collection), so no appended row is lost to the rewrite. The cached set is changed
        only after the file was written: a failed write leaves the pages showing the disk."""
        reason = " ".join(str(reason).split())[:200]
        with self.lock:
            self._no_job()
            cached = self.read()
            cs = cached.subset(np.arange(len(cached)))  # a copy: the cache stays as on disk
            self._check_index(cs, index)
            if valid and not np.all(np.isfinite(cs.measured[index])):
                raise DataError(f"sample {index} has no measurement; re-measure it instead",
                                path=self.data)
            cs.valid[index] = bool(valid)
            cs.reason[index] = "" if valid else (f"marked invalid in review: {reason}" if reason
                                                 else "marked invalid in review")
            write_set(self.data, cs)
            self._changed()
            return self.sample(index)

    def remeasure(self, index: int) -> dict:
        """RoboVisCal: drive to the sample's configuration, measure again, replace it."""
        path = self._need_data()
        with self.lock:
            self._no_job()
            self._tick()
            res = remeasure(self.robot, self.previous, path, index, self.finder)
            if hasattr(self.driver, "target"):  # remeasure chose the sample's target
                self.robot.target = self.t_index
            q, _ = self._joints()
            self._changed()
        self.detection = Detection(res, q, time.monotonic(), 0.0)
        return self.sample(index)

    # ----- jobs ------------------------------------------------------------------------
    def start_collection(self, resume: bool = False) -> dict:
        """SumVisCal: drive through the configurations and (re)measure every one into the
        set, in the background; progress in :attr:`job`."""
        path = self._need_data()
        from viscal.demo import shipped_configs_path
        cfg = self.configs or str(shipped_configs_path())
        configs, cmeta = read_configs(cfg, self.driver.joint_names)
        target = self._collection_target(cfg, cmeta)
        with self.lock:
            self._no_job()
            msg = ""
            if os.path.exists(path) and not resume:
                backup = _backup(path)
                msg = f"previous set kept as {backup}"
            self.job = Job("collect", True, 0, len(configs), message=msg, started=time.time())
            self._changed()

        def on_sample(p: Progress) -> None:
            self.job.done, self.job.valid = p.done, p.valid
            self.job.mean_error = p.mean_error
            self._changed()

        def run() -> None:
            try:
                prog = collect(self.robot, self.previous, configs, path, self.finder,
                               resume=resume, meta={"configs": cfg, "source": "viscal serve"},
                               on_sample=on_sample, target=target)
                self.job.done = prog.done
            except (ViscalError, OSError) as exc:
                self.job.error = str(exc)
            finally:
                with self.lock:  # the set writer is closed: others may touch the set again
                    if hasattr(self.driver, "target"):  # the live view's target again
                        self.robot.target = self.t_index
                    self.job.running = False
                    self.job.finished = time.time()
                    self._changed()
        threading.Thread(target=run, name="viscal-collect", daemon=True).start()
        return self.job.as_dict()

    def calibrate(self, mode: str = "daily") -> dict:
        """A calibration on the valid samples, starting from the previous calibration;
        its result becomes the updated calibration (green)."""
        from viscal.calibrate.gates import calibrate_checked
        from viscal.report.summary import result_dict

        with self.lock:
            self._no_job()
            cs = self.read()
        res, _ = calibrate_checked(self.previous, cs, mode)  # the CLI's gates: GateError
        self.updated = res.model
        self.last_result = (res, cs)
        self.updated_note = f"updated = {mode} calibration on {int(cs.valid.sum())} samples"
        self.model_version += 1
        self._img_cache.clear()
        self._changed()
        from viscal.report.targets import target_errors
        out = result_dict(res)
        return {"mode": mode, "errors": out["errors"], "by_target": target_errors(res, cs),
                "n_free": out["n_free"],
                "rejected": out["rejected"], "unidentifiable": out["unidentifiable"],
                "seconds": out["seconds"], "note": self.updated_note}

    def state(self) -> dict:
        d = self.driver
        return {"robot": self.previous.name, "backend": type(d).__name__,
                "simulated": self.simulated, "data": self.data,
                "joint_names": list(self.previous.joint_names),
                "limits": {n: [float(lo), float(hi)] for n, (lo, hi)
                           in zip(d.joint_names, np.asarray(d.limits))},
                "camera": {"width": d.camera.width, "height": d.camera.height},
                "job": self.job.as_dict(), "set_version": self.set_version,
                "model_version": self.model_version, "updated_note": self.updated_note,
                **({"targets": targets.names(self.previous), "target": self.target_name}
                   if self.several else {})}


def _live_frame(driver):
    """A live robot's newest frame without waiting where the driver keeps one (ROS 2:
    ``latest_frame``, None before the first), else a frame grabbed now."""
    latest = getattr(driver, "latest_frame", None)
    return latest() if latest is not None else driver.grab_frame()


def _depth_of(frame) -> np.ndarray:
    """The depth map of a real robot's frame; a clear RobotError when it has none."""
    if frame.depth is None:
        raise RobotError("the robot's frames have no depth map (the live view and the "
                         "BallFinder need one)")
    return frame.depth


def _pixels(cam, points: np.ndarray) -> list:
    """Pixel positions of (N, 3) eye-frame points in one projection; None for a point that
    is not finite or not in front of the camera."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    ok = np.all(np.isfinite(points), axis=1)
    ok[ok] = points[ok, 2] > 0
    out: list = [None] * len(points)
    if ok.any():
        uv = np.asarray(cam.project(points[ok]), dtype=float).reshape(-1, 2)
        for i, p in zip(np.flatnonzero(ok), uv):
            out[i] = _vec(p)
    return out
