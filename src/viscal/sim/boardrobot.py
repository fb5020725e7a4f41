"""A simulated board hand-eye robot as a live robot (``--robot sim:panda-board``): the
Franka Panda of ``viscal demo --target board`` with a ChArUco board, its camera images
rendered by :mod:`viscal.sim.board` as the *true* robot sees the board.

The truth is the demo's: the nominal URDF model with the camera mount wrong by 8 mm /
1.5 deg and every joint offset uniform in +-0.5 deg (:func:`viscal.sim.handeye.scenario`,
fixed by ``seed``). ``views`` are configurations at which the true camera sees the board
(the simulator's suggestions for the pages' "next view" button). Motion is a straight
joint-space move at ``max_speed`` rad/s on the wall clock; every frame is a fresh render
(blur, uneven light, shot and read noise); ``render_preview`` is the quick one the live
page shows while the robot moves. Setups: ``panda-board`` (eye-in-hand, 640x480)
and ``panda-board-eye-to-hand`` (800x600). Units: rad, m, s.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from viscal.capture.driver import Frame, JointReading, RobotDriver
from viscal.errors import RobotError

PREVIEW = 0.75  # the moving robot's quick render: this fraction of the resolution
ROBOTS = {"panda-board": "eye-in-hand", "panda-board-eye-to-hand": "eye-to-hand"}


class SimBoardRobot(RobotDriver):
    """The simulated Panda with a board (see the module doc). ``nominal`` is the model
    viscal is given; ``truth`` the as-built one; ``board`` the board geometry."""

    def __init__(self, robot: str = "panda-board", seed: int = 0, *, max_speed: float = 1.0,
                 encoder_noise: float = 1e-5, n_views: int = 40, **_ignored):
        from viscal.demo_board import BOARD, SETUPS, panda_urdf
        from viscal.robots.urdf import model_from_urdf
        from viscal.sim.board import BoardRenderer
        from viscal.sim.handeye import DEG, scenario
        from viscal.sim.truth import View
        from viscal.vision.camera import PinholeCamera
        from viscal.vision.targets import board_from_dict

        if robot not in ROBOTS:
            raise RobotError(f"unknown simulated board robot {robot!r} ({', '.join(ROBOTS)})")
        setup = ROBOTS[robot]
        urdf_name, (w, h, f), (near, far) = SETUPS[setup]
        self.setup = setup
        self.camera = PinholeCamera(w, h, f, f, (w - 1) / 2, (h - 1) / 2)
        self.nominal = model_from_urdf(panda_urdf(urdf_name), "camera_optical_frame",
                                       "board_link", target_pose=True, setup=setup,
                                       camera_joint="camera_joint", target_joint="board_joint",
                                       name=f"panda-{setup}")
        self.model_name = self.nominal.name
        view = View(z_min=near, z_max=far, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                    front_min=-math.inf)
        self.truth, self.errors, sim = scenario(self.nominal, "camera+offsets", "camera_joint",
                                                "board_joint", n=n_views, seed=seed, view=view)
        self.views = sim.joints.copy()
        self.board = board_from_dict(BOARD)
        self.renderer = BoardRenderer(self.board, self.camera, supersample=2)
        pw, ph = int(w * PREVIEW), int(h * PREVIEW)
        self.preview = BoardRenderer(self.board, PinholeCamera(
            pw, ph, f * pw / w, f * ph / h, (pw - 1) / 2, (ph - 1) / 2), supersample=1)
        self.joint_names = list(self.nominal.joint_names)
        self.limits = self.nominal.joint_limits.copy()
        self.max_speed = float(max_speed)
        self.encoder_noise = float(encoder_noise)
        self.frames = 0
        self._rng = np.random.default_rng([seed, 0xB0A])
        self._rng_lock = threading.Lock()
        self._q0 = self._q1 = self.views[0].copy()
        self._t0 = self._t1 = time.monotonic()

    # ----- motion (wall clock) -----------------------------------------------------------
    def actual(self) -> np.ndarray:
        """The true joint angles now (rad)."""
        t = time.monotonic()
        if t >= self._t1:
            return self._q1.copy()
        s = (t - self._t0) / (self._t1 - self._t0)
        s = s * s * (3 - 2 * s)
        return self._q0 + s * (self._q1 - self._q0)

    def moving(self) -> bool:
        return time.monotonic() < self._t1

    def _move(self, q: np.ndarray, speed: float) -> None:
        q0 = self.actual()
        self._q0, self._q1 = q0, q.copy()
        self._t0 = time.monotonic()
        self._t1 = self._t0 + float(np.max(np.abs(q - q0))) / speed

    def wait_settled(self, timeout: float = 30.0) -> None:
        wait = self._t1 - time.monotonic()
        if wait > timeout:
            raise RobotError(f"the robot did not settle within {timeout:g} s")
        if wait > 0:
            time.sleep(wait)

    # ----- sensing -----------------------------------------------------------------------
    def _draw(self, size, scale=1.0):
        with self._rng_lock:
            return self._rng.normal(0.0, scale, size), int(self._rng.integers(2 ** 63))

    def read_joints(self) -> JointReading:
        noise, _ = self._draw(len(self.joint_names), self.encoder_noise)
        return JointReading(stamp=time.monotonic(), positions=self.actual() + noise)

    def board_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The true board pose in the camera optical frame at joints ``q`` (J,): position
        (3,) m and rotation (3, 3)."""
        pred = self.truth.predict(np.asarray(q, float)[None], orientation=True)
        return pred.points[0], pred.rotations[0]

    def render(self, q: np.ndarray) -> np.ndarray:
        """A fresh BGR image (H, W, 3) of what the true camera sees at joints ``q``."""
        t, R = self.board_pose(q)
        _, seed = self._draw(0)
        return self.renderer.render(t, R, np.random.default_rng(seed))

    def render_preview(self, q: np.ndarray) -> np.ndarray:
        """A quick image for a moving robot: rendered at :data:`PREVIEW` times the
        resolution without supersampling, scaled up to the camera's size."""
        import cv2

        t, R = self.board_pose(q)
        _, seed = self._draw(0)
        small = self.preview.render(t, R, np.random.default_rng(seed))
        return cv2.resize(small, (self.camera.width, self.camera.height),
                          interpolation=cv2.INTER_LINEAR)

    def grab_frame(self) -> Frame:
        self.frames += 1
        q = self.actual()
        stamp = time.monotonic()
        t, R = self.board_pose(q)
        img = self.render(q)
        return Frame(stamp, None, img, None, source=f"sim board frame {self.frames}",
                     truth={"board_position": t, "board_rotation": R})
