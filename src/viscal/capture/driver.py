"""The robot driver interface: the only way collection code talks to a robot.

A backend (the simulator, a ROS bridge, a vendor SDK) implements :class:`RobotDriver`:
read the joint angles with a time stamp, command a configuration (checked against joint
limits and a speed limit before anything moves), wait until the robot has settled, grab a
camera frame, and keep time. Units: rad, rad/s, s, m.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import RobotError


@dataclass
class JointReading:
    """Joint angles (J,) rad in the driver's ``joint_names`` order, at ``stamp`` (s)."""

    stamp: float
    positions: np.ndarray


@dataclass
class Frame:
    """What the head camera saw at ``stamp`` (s): a depth map (H, W) float32 m in the eye
    frame (NaN = no data) and/or a rectified stereo pair (uint8); ``source`` names it."""

    stamp: float
    depth: np.ndarray | None = None
    left: np.ndarray | None = None
    right: np.ndarray | None = None
    source: str = ""
    truth: dict = field(default_factory=dict)  # simulators may fill in ground truth


class FrameTimeout(RobotError):
    """No camera frame arrived in time while the joints still answer: the camera stopped
    publishing. Collection logs the sample invalid (reason ``no_frame``) and goes on;
    a robot that stops answering altogether raises a plain :class:`RobotError`."""


class RobotDriver(abc.ABC):
    """A robot with a head camera. Subclasses implement the ``_``-prefixed primitives;
    :meth:`command` performs the safety checks every backend shares."""

    joint_names: list[str]
    limits: np.ndarray        # (J, 2) rad
    max_speed: float          # rad/s, the fastest any joint may be commanded to move
    camera: object            # viscal.vision.PinholeCamera of the depth / left image

    def command(self, target: np.ndarray | dict, speed: float | None = None) -> None:
        """Move to ``target`` (J,) rad (or joint name -> rad) at ``speed`` rad/s (default
        the speed limit). Refused with :class:`RobotError` before anything moves if a
        joint is outside its limits, unknown or missing, or the speed exceeds the limit."""
        q = self._as_vector(target)
        speed = self.max_speed if speed is None else float(speed)
        if not np.isfinite(q).all():
            raise RobotError("commanded configuration is not finite")
        if not 0 < speed <= self.max_speed:
            raise RobotError(f"commanded speed {speed:g} rad/s is outside (0, {self.max_speed:g}]")
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        bad = np.flatnonzero((q < lo - 1e-12) | (q > hi + 1e-12))
        if bad.size:
            j = bad[0]
            raise RobotError(f"joint {self.joint_names[j]} target {q[j]:.4f} rad is outside its "
                             f"limits [{lo[j]:.4f}, {hi[j]:.4f}]")
        self._move(q, speed)

    def _as_vector(self, target) -> np.ndarray:
        if isinstance(target, dict):
            missing = [n for n in self.joint_names if n not in target]
            unknown = [n for n in target if n not in self.joint_names]
            if missing or unknown:
                raise RobotError(f"commanded configuration: missing joints {missing}, "
                                 f"unknown joints {unknown}")
            return np.array([float(target[n]) for n in self.joint_names])
        q = np.asarray(target, dtype=float)
        if q.shape != (len(self.joint_names),):
            raise RobotError(f"commanded configuration has shape {q.shape}, "
                             f"expected ({len(self.joint_names)},)")
        return q

    @abc.abstractmethod
    def read_joints(self) -> JointReading:
        """The current joint angles and their time stamp."""

    @abc.abstractmethod
    def _move(self, q: np.ndarray, speed: float) -> None:
        """Start moving to ``q`` (already checked)."""

    @abc.abstractmethod
    def wait_settled(self, timeout: float = 30.0) -> None:
        """Return once the robot is still; RobotError after ``timeout`` s."""

    @abc.abstractmethod
    def grab_frame(self) -> Frame:
        """A camera frame taken now; :class:`FrameTimeout` if the camera sends none in time."""

    def now(self) -> float:
        """The robot's clock (s); the simulator's is virtual."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def close(self) -> None:
        """Release the robot (optional)."""
