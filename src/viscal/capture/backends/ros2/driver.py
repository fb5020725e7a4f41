"""A :class:`~viscal.capture.driver.RobotDriver` over ROS 2 (DDS), from a ROBOT.yaml.

* Joints: ``sensor_msgs/JointState`` on the configured topic, merged by name (a robot may
  publish its arm and head in separate messages); a reading is the newest value of every
  joint, stamped with the newest header stamp (the robot's clock, s).
* Commands: one ``trajectory_msgs/JointTrajectory`` per controller, a single point with
  zero end velocities reached after ``T = 1.5 max|dq| / speed`` -- a JointTrajectoryController
  interpolates that point with a cubic whose peak speed is 1.5 times the mean, so no joint
  exceeds ``speed``. Before anything is published, :meth:`RobotDriver.command` checks the
  target (limits, speed, names) and :meth:`Ros2Robot._check_wire` checks the very
  messages again (every position within its limits, the implied peak speed within the
  limit, measured from a fresh joint reading); a failed check publishes nothing.
* Hold: an empty JointTrajectory (no points), which a JointTrajectoryController takes as
  "stop and hold the current position". Published when joint states go silent or stale
  during a move, when the robot does not settle in time, on Ctrl-C while moving, and on
  :meth:`close` while moving.
* Settled: once the planned move time has passed and, over the last ``settle.duration`` s
  of joint states, every joint stayed within ``still_speed * duration`` rad and their mean
  is within ``tolerance`` rad of the target.
* Frames: the first depth ``Image`` (32FC1 m or 16UC1 mm) or organised ``PointCloud2``
  stamped at or after the settled joint reading; the camera from ``CameraInfo``.
* Every wait has a timeout (``timeouts``) and ends in a :class:`RobotError` naming the
  topic (a silent camera with live joints: :class:`FrameTimeout`, a sample logged invalid); a domain with no robot fails at connection after ``timeouts.connect`` s.
"""

from __future__ import annotations

import time
from collections import deque
from types import SimpleNamespace

import numpy as np

from viscal.capture.backends.ros2 import dds
from viscal.capture.backends.ros2 import msgs as m
from viscal.capture.backends.ros2.config import RobotConfig
from viscal.capture.driver import Frame, FrameTimeout, JointReading, RobotDriver
from viscal.errors import RobotError, ViscalError

PEAK = 1.5            # peak / mean speed of a cubic with zero end velocities
MIN_DURATION = 0.2    # s, the shortest trajectory sent
POLL = 0.005          # s between polls of the readers while waiting


def discovery_hint(cfg: RobotConfig, domain: int) -> str:
    """What to set when no robot answered: depends on where DDS looked (loopback for a
    ``local`` robot with ``CYCLONEDDS_URI`` unset, else Cyclone's configuration)."""
    same = (f"the robot (e.g. `viscal sim ros2 --config-out {cfg.path}`) must run in domain "
            f"{domain} too (the same ROS_DOMAIN_ID, or domain_id in the file)")
    if dds.on_loopback(cfg.local):
        return (f"DDS looked on loopback only ({cfg.path} says local: true and CYCLONEDDS_URI "
                f"is unset): {same}; a robot on another machine needs local: false and "
                "CYCLONEDDS_URI naming the network interface")
    if not dds.uri():
        return (f"CYCLONEDDS_URI is unset, so DDS used its default interface with multicast "
                f"discovery: {same}; for a robot on this machine write local: true in "
                f"{cfg.path}, or set in both shells CYCLONEDDS_URI='{dds.LOOPBACK_URI}'")
    return (f"CYCLONEDDS_URI is set (it wins over local: true): {same}, and both sides' "
            f"CYCLONEDDS_URI must let them discover each other (the same interface; the "
            f"robot's address as a Peer where multicast is blocked); unset it in both shells "
            f"for loopback with a local: true robot")


class Ros2Robot(RobotDriver):
    """A robot over ROS 2 as described by ``cfg`` (:mod:`.config`); connects at once."""

    def __init__(self, cfg: RobotConfig, *, connect: bool = True, record_bag: str | None = None):
        self.cfg = cfg
        if cfg.depth_noise:  # the camera's declared noise model (viscal.vision.driver_noise)
            from viscal.vision.ballfinder import DepthNoiseModel
            self.depth_noise = DepthNoiseModel(**cfg.depth_noise)
        self.model_name = cfg.robot
        self.joint_names = list(cfg.joint_names)
        self.limits = np.asarray(cfg.limits, dtype=float).copy()
        self.max_speed = float(cfg.max_speed)
        self.camera = None
        self.holds = 0                      # hold messages published
        self.published: list = []           # (monotonic time, controller topic, message)
        self._where = {r: k for k, r in enumerate(cfg.ros_names)}
        J = len(self.joint_names)
        self._q = np.full(J, np.nan)
        self._rx = np.full(J, -np.inf)      # monotonic receipt time per joint
        self._stamp = 0.0                   # newest header stamp (robot clock)
        self._history: deque = deque(maxlen=2000)  # (rx, stamp, q) of complete readings
        self._move_state: tuple | None = None      # (t0, duration, target) while moving
        self._last_depth = None             # (receipt ns, message) of the newest depth frame
        self._last_frame = None             # (message, Frame) converted for the live view
        self._info_msg = None               # the CameraInfo the camera model came from
        self.recorder = None                # a BagRecorder (record_bag): raw topics per sample
        self._raw_joints: deque = deque(maxlen=5000)  # (receipt ns, JointState) if recording
        if record_bag is not None:
            from viscal.capture.backends.ros2.record import BagRecorder
            self.recorder = BagRecorder(record_bag, cfg)
        self._domain = cfg.domain()
        self._dp = dds.participant(self._domain, local=cfg.local)
        self._joints = dds.reader(self._dp, cfg.joint_states.topic, m.JointState,
                                  dds.sensor_qos(depth=100))
        depth_type = m.ROS2_TYPES[cfg.depth.type]
        self._depth_type = depth_type
        self._depth = dds.reader(self._dp, cfg.depth.topic, depth_type,
                                 dds.sensor_qos(1, cfg.camera_reliable))
        self._info = dds.reader(self._dp, cfg.info.topic, m.CameraInfo,
                                dds.sensor_qos(1, cfg.camera_reliable))
        self._ctrl = [(c, [self._where[cfg.ros_names[self.joint_names.index(n)]] for n in c.joints],
                       dds.writer(self._dp, c.topic, m.JointTrajectory, dds.command_qos()))
                      for c in cfg.controllers]
        if connect:
            self.connect(cfg.timeouts["connect"])

    # ----- connection ---------------------------------------------------------------------
    def connect(self, timeout: float) -> None:
        """Wait for joint states of every joint, a CameraInfo and a subscriber on every
        command topic; RobotError naming what is missing after ``timeout`` s."""
        end = time.monotonic() + timeout
        while True:
            self._pump_joints()
            if self.camera is None:
                infos = dds.take(self._info, m.CameraInfo, 4)
                if infos:
                    self.camera = self._camera(infos[-1])
                    self._info_msg = infos[-1]
            missing = []
            unseen = [self.cfg.ros_names[k] for k in np.flatnonzero(~np.isfinite(self._q))]
            if unseen:
                missing.append(f"joint states of {', '.join(unseen[:4])}"
                               f"{' ...' if len(unseen) > 4 else ''} on {self.cfg.joint_states.topic}")
            if self.camera is None:
                missing.append(f"a CameraInfo on {self.cfg.info.topic}")
            missing += [f"a subscriber (the controller) on {c.topic}"
                        for c, _, w in self._ctrl if dds.matched(w) == 0]
            if not missing:
                return
            if time.monotonic() > end:
                # what to set first, what was missing last (a one-line error keeps its
                # start and its end: viscal.errors.one_line)
                more = f" and {len(missing) - 2} more" if len(missing) > 2 else ""
                raise RobotError(
                    f"{self.cfg.path}: no robot answered in DDS domain {self._domain} within "
                    f"{timeout:g} s (timeouts.connect). " + discovery_hint(self.cfg, self._domain)
                    + f". Missing: {'; '.join(missing[:2])}{more}")
            time.sleep(0.02)

    def _camera(self, info):
        from viscal.vision.camera import from_camera_info

        try:
            cam, _ = from_camera_info(list(info.k), list(info.d), list(info.r), list(info.p),
                                      int(info.width), int(info.height), name=self.cfg.info.topic)
        except ViscalError as exc:
            raise RobotError(f"CameraInfo on {self.cfg.info.topic}: {exc}") from None
        return cam

    # ----- joints -------------------------------------------------------------------------
    def _pump_joints(self) -> None:
        while True:
            got = dds.take(self._joints, m.JointState, 100)
            if not got:
                return
            now = time.monotonic()
            if self.recorder is not None:
                ns = time.time_ns()
                self._raw_joints.extend((ns, msg) for msg in got)
            for msg in got:
                idx = [(self._where[n], k) for k, n in enumerate(msg.name) if n in self._where]
                if not idx or len(msg.position) < len(msg.name):
                    continue
                ours, theirs = np.array(idx).T
                self._q[ours] = np.asarray(msg.position, dtype=float)[theirs]
                self._rx[ours] = now
                stamp = msg.header.stamp.seconds()
                self._stamp = max(self._stamp, stamp if stamp > 0 else time.time())
                if np.isfinite(self._q).all():
                    self._history.append((now, self._stamp, self._q.copy()))

    def joint_stream(self) -> tuple[np.ndarray, np.ndarray]:
        """(header stamps (M,) s, positions (M, J) rad) of the recent complete joint
        readings, oldest first: every message, not one per poll, for pairing frames taken
        in motion by their stamps (``observe --in-motion``, viscal.capture.pairing)."""
        self._pump_joints()
        hist = list(self._history)
        if not hist:
            return np.zeros(0), np.zeros((0, len(self.joint_names)))
        return np.array([h[1] for h in hist]), np.array([h[2] for h in hist])

    def joint_age(self) -> float:
        """Seconds since the oldest joint's newest state arrived (inf if never)."""
        return float(time.monotonic() - self._rx.min())

    def read_joints(self) -> JointReading:
        self._pump_joints()
        age = self.joint_age()
        if age > self.cfg.timeouts["joint_states"]:
            if self._move_state is not None:
                self.hold()
            raise RobotError(self._stale_text(age))
        return JointReading(stamp=self._stamp, positions=self._q.copy())

    def _stale_text(self, age: float) -> str:
        held = " (a hold was published)" if self._move_state is not None or self.holds else ""
        when = "never received" if not np.isfinite(age) else f"last received {age:.1f} s ago"
        return (f"joint states on {self.cfg.joint_states.topic} stale: {when} (limit "
                f"timeouts.joint_states = {self.cfg.timeouts['joint_states']:g} s){held}")

    # ----- commands -----------------------------------------------------------------------
    def _move(self, q: np.ndarray, speed: float) -> None:
        current = self.read_joints().positions  # fresh, or RobotError before publishing
        duration = max(PEAK * float(np.max(np.abs(q - current))) / speed, MIN_DURATION)
        msgs = []
        for c, idx, _ in self._ctrl:
            point = m.JointTrajectoryPoint(positions=[float(v) for v in q[idx]],
                                           velocities=[0.0] * len(idx),
                                           time_from_start=m.Duration.from_seconds(duration))
            msgs.append(m.JointTrajectory(m.Header(m.Time(), ""),
                                          [self.cfg.ros_names[k] for k in idx], [point]))
        self._check_wire(msgs, current)
        t0 = time.monotonic()
        self._move_state = (t0, duration, q.copy())
        for (c, _, w), msg in zip(self._ctrl, msgs):
            w.write(msg)
            self.published.append((t0, c.topic, msg))

    def _check_wire(self, msgs: list, current: np.ndarray) -> None:
        """The messages about to be published, checked again from their own contents: every
        joint known, every position finite and within its limits, the peak speed within
        the limit. RobotError (nothing published) otherwise."""
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        for msg in msgs:
            for pt in msg.points:
                t = pt.time_from_start.seconds()
                for name, v in zip(msg.joint_names, pt.positions):
                    k = self._where.get(name)
                    if k is None:
                        raise RobotError(f"refused before publishing: unknown joint {name!r}")
                    if not (np.isfinite(v) and lo[k] - 1e-12 <= v <= hi[k] + 1e-12):
                        raise RobotError(f"refused before publishing: joint {self.joint_names[k]} "
                                         f"target {v:.4f} rad outside [{lo[k]:.4f}, {hi[k]:.4f}]")
                    peak = PEAK * abs(v - current[k]) / t if t > 0 else np.inf
                    if abs(v - current[k]) > 0 and peak > self.max_speed * (1 + 1e-6):
                        raise RobotError(f"refused before publishing: joint {self.joint_names[k]} "
                                         f"would move at {peak:.3g} rad/s (limit {self.max_speed:g})")

    def hold(self) -> None:
        """Publish a hold (an empty trajectory) on every controller and wait briefly for
        the controllers to acknowledge it."""
        for c, idx, w in self._ctrl:
            msg = m.JointTrajectory(m.Header(m.Time(), ""), [self.cfg.ros_names[k] for k in idx], [])
            w.write(msg)
            self.published.append((time.monotonic(), c.topic, msg))
        for _, _, w in self._ctrl:
            dds.wait_acks(w, 1.0)
        self.holds += 1
        self._move_state = None

    def wait_settled(self, timeout: float | None = None) -> None:
        timeout = self.cfg.settle["timeout"] if timeout is None else float(timeout)
        st = self.cfg.settle
        start = time.monotonic()
        try:
            while True:
                self._pump_joints()
                now = time.monotonic()
                age = self.joint_age()
                if age > self.cfg.timeouts["joint_states"]:
                    moving = self._move_state is not None
                    if moving:
                        self.hold()
                    raise RobotError(self._stale_text(age) + (" during a move" if moving else ""))
                if self._settled(now):
                    self._move_state = None
                    return
                if now - start > timeout:
                    gap = ""
                    if self._move_state is not None:
                        gap = (f"; {float(np.max(np.abs(self._q - self._move_state[2]))):.4f} rad "
                               "from the target")
                        self.hold()
                    raise RobotError(f"the robot did not settle within {timeout:g} s "
                                     f"(settle.timeout){gap}; a hold was published")
                time.sleep(POLL)
        except KeyboardInterrupt:
            if self._move_state is not None:
                self.hold()
            raise

    def _settled(self, now: float) -> bool:
        st = self.cfg.settle
        if self._move_state is not None:
            t0, duration, _ = self._move_state
            if now < t0 + duration:
                return False
        window = [h for h in self._history if h[0] >= now - st["duration"]]
        if len(window) < 3 or not self._history or now - st["duration"] < self._history[0][0]:
            return False
        if self._move_state is not None and window[0][0] < self._move_state[0] + self._move_state[1]:
            return False  # the still window must lie after the planned move
        q = np.array([h[2] for h in window])
        if float(np.max(q.max(axis=0) - q.min(axis=0))) > st["still_speed"] * st["duration"]:
            return False
        if self._move_state is not None:
            if float(np.max(np.abs(q.mean(axis=0) - self._move_state[2]))) > st["tolerance"]:
                return False
        return True

    # ----- camera -------------------------------------------------------------------------
    def grab_frame(self) -> Frame:
        """The first depth frame stamped at or after the newest joint state (the robot's
        clock). After ``timeouts.frame`` s without one: :class:`FrameTimeout` (the sample
        is logged invalid, ``no_frame``) while the joint states still arrive, else a
        RobotError (the robot is gone)."""
        self._pump_joints()
        after = self._stamp
        return self._wait_frame(lambda stamp, rx_ns, t_call_ns:
                                (stamp >= after) if stamp > 0 else (rx_ns >= t_call_ns))

    def grab_next_frame(self) -> Frame:
        """The next depth frame received after the call, whatever its stamp: frames taken
        in motion are paired with the joint stream by their stamps (``observe
        --in-motion``), and a camera whose stamps lag the joints' must not time out.
        Timeouts as :meth:`grab_frame`."""
        return self._wait_frame(lambda stamp, rx_ns, t_call_ns: rx_ns >= t_call_ns)

    def _wait_frame(self, accept) -> Frame:
        t_call = time.monotonic()
        t_call_ns = time.time_ns()
        limit = self.cfg.timeouts["frame"]
        while True:
            if self._pump_depth():
                rx_ns, msg = self._last_depth
                stamp = msg.header.stamp.seconds()
                if accept(stamp, rx_ns, t_call_ns):
                    frame = self._frame(msg)
                    if self.recorder is not None:
                        self._record(msg, rx_ns, frame.stamp)
                    return frame
            if time.monotonic() - t_call > limit:
                self._pump_joints()
                age = self.joint_age()
                text = f"no depth frame on {self.cfg.depth.topic} within {limit:g} s (timeouts.frame)"
                if age > self.cfg.timeouts["joint_states"]:  # the whole robot is gone
                    raise RobotError(f"{text}, and {self._stale_text(age)}")
                raise FrameTimeout(f"{text}; the joint states still arrive")
            time.sleep(POLL)

    def _pump_depth(self) -> bool:
        """Keep the newest depth message received; True if there is one."""
        got = dds.take(self._depth, self._depth_type, 8)
        if got:
            self._last_depth = (time.time_ns(), got[-1])
        return self._last_depth is not None

    def _frame(self, msg) -> Frame:
        if self._last_frame is not None and self._last_frame[0] is msg:
            return self._last_frame[1]
        stamp = msg.header.stamp.seconds()
        frame = Frame(stamp if stamp > 0 else self._stamp, self._depth_map(msg),
                      source=f"ros2 {self.cfg.depth.topic} at {stamp:.3f} s")
        self._last_frame = (msg, frame)
        return frame

    def latest_frame(self) -> Frame | None:
        """The newest depth frame received, of any age, without waiting (None before the
        first): what the live view shows. Its ``stamp`` tells how old it is."""
        return self._frame(self._last_depth[1]) if self._pump_depth() else None

    def moving(self) -> bool:
        """Whether viscal's last command is still under way (planned time not over, not
        settled); a robot moved by someone else reads as not moving here."""
        if self._move_state is None:
            return False
        t0, duration, _ = self._move_state
        return time.monotonic() < t0 + duration or not self._settled(time.monotonic())

    def _record(self, msg, rx_ns: int, stamp: float) -> None:
        """Write the sample's raw messages into the bag: the joint states stamped in the
        ``record.BEFORE`` s before the frame's stamp and until one stamped after it (up to
        1 s more), the CameraInfo, the frame. The window is in the robot's clock (header
        stamps), not in receipt time: the frame arrives however long after its stamp the
        camera took to send it (a loaded simulator renders for seconds), and the still
        period it was taken in must be in the bag whatever that delay."""
        from viscal.capture.backends.ros2.record import BEFORE

        end = time.monotonic() + 1.0
        while self._stamp <= stamp + 0.05 and time.monotonic() < end:
            time.sleep(POLL)
            self._pump_joints()
        first, first_ns = stamp - BEFORE, rx_ns - int(BEFORE * 1e9)
        joints = [(t, j) for t, j in self._raw_joints
                  if ((s := j.header.stamp.seconds()) > 0 and s >= first)
                  or (s <= 0 and t >= first_ns)]  # unstamped: by receipt
        self.recorder.sample(joints, self._info_msg, rx_ns - 1, msg, rx_ns)

    def _depth_map(self, msg) -> np.ndarray:
        from viscal.capture.ingest import depth_from_cloud, depth_from_image

        raw = np.frombuffer(msg.data, dtype=np.uint8)
        view = SimpleNamespace(**{k: getattr(msg, k) for k in msg.__dataclass_fields__})
        view.data = raw
        try:
            if isinstance(msg, m.PointCloud2):
                return depth_from_cloud(view, self.camera, self.cfg.depth.topic)
            depth = depth_from_image(view, self.cfg.depth.topic)
        except (ValueError, ViscalError) as exc:
            raise RobotError(f"depth frame on {self.cfg.depth.topic}: {exc}") from None
        if depth.shape != self.camera.shape:
            raise RobotError(f"depth frame on {self.cfg.depth.topic} is {depth.shape[1]}x"
                             f"{depth.shape[0]}, the CameraInfo says {self.camera.width}x"
                             f"{self.camera.height}")
        return depth

    # ----- clock, release -----------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic()

    def close(self) -> None:
        """Hold the robot if a move is under way, then leave the DDS domain."""
        if getattr(self, "_dp", None) is None:
            return
        try:
            if self._move_state is not None:
                self.hold()
        finally:
            if self.recorder is not None:
                self.recorder.close()
            self._ctrl, self._joints, self._depth, self._info = [], None, None, None
            self._dp = None
