"""The simulated robot as a ROS 2 robot: ``viscal sim ros2``.

A :class:`~viscal.sim.robot.SimRobot` run in real time as a DDS participant that speaks
ROS 2 (:mod:`viscal.capture.backends.ros2`): it publishes ``sensor_msgs/JointState`` (the
encoders, with their noise) at ``joint_rate`` Hz, a ``CameraInfo`` twice a second, and
rendered depth (``sensor_msgs/Image``, 32FC1, m, NaN = no data) at up to ``fps``; and it
follows ``trajectory_msgs/JointTrajectory`` commands on one topic per controller like a
ros2_control JointTrajectoryController (a single point reached after its
``time_from_start``, an empty trajectory = hold here). With ``teleop`` it moves itself
along the simulator's teleoperation script (random visible poses with pauses), for
passive observation; commands are then refused, as a robot under another's control would.

Rendering a 640x480 frame takes most of a second of CPU here, so the simulated camera
renders only while the arm is still (a real camera publishes always); the frames are of
the true kinematics at their stamp. Rendering runs in its own thread so joint states keep
flowing. Stamps are the system clock (ROS time). With ``in_motion`` the camera renders
while the arm moves too (use the 320x240 ``era`` head to keep up), and a frame's stamp is
its exposure minus the robot's ``time_offset`` plus its ``stamp_jitter``
(:class:`~viscal.sim.robot.SimRobot`): the offset ``observe --in-motion`` estimates.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from viscal.capture.backends.ros2 import dds
from viscal.capture.backends.ros2 import msgs as m
from viscal.capture.backends.ros2.config import (SETTLE, TIMEOUTS, Controller, RobotConfig,
                                                 Topic)
from viscal.errors import RobotError
from viscal.sim.robot import SimRobot
from viscal.sim.scene import render_depth

JOINT_TOPIC = "/joint_states"
DEPTH_TOPIC = "/head/depth/image_rect"
INFO_TOPIC = "/head/depth/camera_info"


def ros_name(joint: str) -> str:
    """The simulated robot's own joint names: ``arm.shoulder_roll`` -> ``r2/arm/shoulder_roll``."""
    return "r2/" + joint.replace(".", "/")


def sim_config(robot: SimRobot, robot_spec: str, path: str = "") -> RobotConfig:
    """The ROBOT.yaml contents describing ``robot`` as this node publishes it."""
    chains: dict[str, list[str]] = {}
    for n in robot.joint_names:
        chains.setdefault(n.partition(".")[0], []).append(n)
    ctrls = [Controller(f"/{chain}_controller/joint_trajectory", names)
             for chain, names in chains.items()]
    return RobotConfig(path, robot_spec, list(robot.joint_names),
                       [ros_name(n) for n in robot.joint_names], robot.limits.copy(),
                       robot.max_speed, Topic(JOINT_TOPIC, "sensor_msgs/msg/JointState"),
                       Topic(DEPTH_TOPIC, "sensor_msgs/msg/Image"),
                       Topic(INFO_TOPIC, "sensor_msgs/msg/CameraInfo"), ctrls,
                       settle={**SETTLE, "duration": 0.3},
                       # a Python simulator: joint states may pause while the renderer runs
                       timeouts={**TIMEOUTS, "joint_states": 1.5, "frame": 10.0},
                       # the simulated head's matcher, for the BallFinder on the other side
                       depth_noise=dataclasses.asdict(robot.depth_noise),
                       # this process, on this machine: loopback DDS unless CYCLONEDDS_URI is set
                       local=True)


def camera_info(cam, stamp: float) -> m.CameraInfo:
    k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
    p = [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m.CameraInfo(m.Header(m.Time.from_seconds(stamp), "head_depth_optical"),
                        cam.height, cam.width, "plumb_bob", [0.0] * 5, k,
                        [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], p)


def depth_image(depth: np.ndarray, stamp: float) -> m.Image:
    d = np.ascontiguousarray(depth, dtype="<f4")
    h, w = d.shape
    return m.Image(m.Header(m.Time.from_seconds(stamp), "head_depth_optical"), h, w, "32FC1",
                   0, 4 * w, d)


@dataclass
class NodeStats:
    joint_states: int = 0
    frames: int = 0
    commands: int = 0
    refused: int = 0
    holds: int = 0


class SimNode:
    """The node: ``run()`` until ``stop()`` (or SIGTERM / Ctrl-C in the CLI)."""

    def __init__(self, robot: SimRobot, cfg: RobotConfig, *, joint_rate: float = 50.0,
                 fps: float = 10.0, freeze_joints_after: int | None = None,
                 freeze_camera_after: int | None = None, log=sys.stderr,
                 in_motion: bool = False):
        self.robot, self.cfg = robot, cfg
        self.in_motion = bool(in_motion)
        self.joint_rate, self.fps = float(joint_rate), float(fps)
        self.freeze_joints_after = freeze_joints_after
        self.freeze_camera_after = freeze_camera_after  # frames, then the camera is silent
        self.log = log
        self.stats = NodeStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._dp = dds.participant(cfg.domain(), local=cfg.local)
        self._js = dds.writer(self._dp, cfg.joint_states.topic, m.JointState, dds.sensor_qos(10))
        self._img = dds.writer(self._dp, cfg.depth.topic, m.Image, dds.sensor_qos(1))
        self._info = dds.writer(self._dp, cfg.info.topic, m.CameraInfo, dds.sensor_qos(1))
        self._cmd = [(c, dds.reader(self._dp, c.topic, m.JointTrajectory, dds.command_qos()))
                     for c in cfg.controllers]
        self._index = {r: k for k, r in enumerate(cfg.ros_names)}
        self._rng = np.random.default_rng([robot.seed, robot.day, 0xD05])

    def _say(self, text: str) -> None:
        print(f"viscal sim ros2: {text}", file=self.log, flush=True)

    def _clock(self) -> None:
        """Bring the simulator's virtual clock to the wall clock (under the lock)."""
        dt = (time.monotonic() - self._t0) - self.robot.now()
        if dt > 0:
            self.robot.sleep(dt)

    def _follow(self, msg: m.JointTrajectory) -> None:
        self.stats.commands += 1
        r = self.robot
        if not msg.points:
            r.stop()
            self.stats.holds += 1
            return
        idx = [self._index.get(n) for n in msg.joint_names]
        pt = msg.points[-1]
        if None in idx or len(pt.positions) != len(idx):
            self._say(f"refused a trajectory naming unknown joints {msg.joint_names}")
            self.stats.refused += 1
            return
        target = r._motion.q1.copy() if r._teleop is None else r.actual()
        target[idx] = pt.positions
        duration = pt.time_from_start.seconds()
        step = float(np.max(np.abs(target - r.actual())))
        try:
            if step == 0:
                return
            if duration <= 0:
                raise RobotError("time_from_start must be positive")
            r.command(target, speed=min(step / duration, r.max_speed * (1 + 1e-9)))
        except RobotError as exc:
            self.stats.refused += 1
            self._say(f"refused a trajectory: {exc}")

    def _render_loop(self) -> None:
        period = 1.0 / self.fps if self.fps > 0 else float("inf")
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            with self._lock:
                self._clock()
                r = self.robot
                # stamped at the instant the scene is taken (building it takes ms: a stamp
                # taken after it was 4.4 ms late, and calibration measured exactly that)
                stamp = dds.wall_stamp() - r.time_offset + (
                    r._jitter_rng.normal(0.0, r.stamp_jitter) if r.stamp_jitter > 0 else 0.0)
                still = self.in_motion or not self.robot.moving()
                scene = self.robot.scene() if still else None
            frozen = (self.freeze_camera_after is not None
                      and self.stats.frames >= self.freeze_camera_after)
            if scene is None or frozen or dds.matched(self._img) == 0:
                next_t = time.monotonic() + 0.02
                continue
            depth, _ = render_depth(scene, self.robot.camera, self._rng, self.robot.noise)
            self._img.write(depth_image(depth, stamp))
            self.stats.frames += 1
            next_t = max(next_t + period, time.monotonic())

    def run(self, duration: float | None = None) -> NodeStats:
        render = threading.Thread(target=self._render_loop, name="sim-render", daemon=True)
        render.start()
        period = 1.0 / self.joint_rate
        next_js = next_info = time.monotonic()
        end = None if duration is None else time.monotonic() + duration
        names = list(self.cfg.ros_names)
        self._say(f"simulated {self.cfg.robot} on DDS domain {self.cfg.domain()} "
                  f"({'loopback only' if dds.on_loopback(self.cfg.local) else 'CYCLONEDDS_URI'}): "
                  f"{self.cfg.joint_states.topic}, {self.cfg.depth.topic}, "
                  + ", ".join(c.topic for c in self.cfg.controllers))
        try:
            while not self._stop.is_set() and (end is None or time.monotonic() < end):
                with self._lock:
                    self._clock()
                    t_wall = dds.wall_stamp()  # the joints' stamp: the clock's instant
                    for c, rd in self._cmd:
                        for msg in dds.take(rd, m.JointTrajectory, 16):
                            self._follow(msg)
                    now = time.monotonic()
                    frozen = (self.freeze_joints_after is not None
                              and self.stats.commands >= self.freeze_joints_after)
                    if now >= next_js and not frozen:
                        q = self.robot.read_joints().positions
                        self._js.write(m.JointState(m.Header(m.Time.from_seconds(t_wall), ""),
                                                    names, [float(v) for v in q], [], []))
                        self.stats.joint_states += 1
                    if now >= next_info:
                        self._info.write(camera_info(self.robot.camera, dds.wall_stamp()))
                        next_info = now + 0.5
                if time.monotonic() >= next_js:
                    next_js = max(next_js + period, time.monotonic() - period)
                self._stop.wait(max(0.0, min(next_js, next_info) - time.monotonic()))
        finally:
            self._stop.set()
            render.join(timeout=5.0)
        return self.stats

    def stop(self) -> None:
        self._stop.set()
