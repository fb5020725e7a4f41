"""OpenCV's seven closed forms as baselines on the same detections: fit on training views,
predict the target's pose in the camera at any view from its flange pose.

Notation: ``H_i`` base -> flange (the robot's pose), ``Y_i`` target -> camera (PnP).

* ``calibrateHandEye`` (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS). Eye-in-hand: gripper poses
  ``H_i`` give ``X`` = camera -> flange; the target in the base is the mean of
  ``H_i X Y_i``; predicted ``Y = (H X)^-1 T_base``. Eye-to-hand (OpenCV's documented
  recipe): the inverse poses ``H_i^-1`` give ``X`` = camera -> base; the target on the flange
  is the mean of ``H_i^-1 X Y_i``; predicted ``Y = X^-1 H T_flange``.
* ``calibrateRobotWorldHandEye`` (SHAH, LI), ``cTw = cTg gTb bTw``. Eye-in-hand: world =
  target, ``cTw = Y_i``, ``gTb = H_i^-1``; predicted ``Y = cTg H^-1 wTb^-1``. Eye-to-hand:
  OpenCV's "camera" is our target and its "world" our camera: ``cTw = Y_i^-1``,
  ``gTb = H_i^-1``; predicted ``Y = (cTg H^-1 wTb^-1)^-1``.
Units: m, rad.
"""

from __future__ import annotations

import numpy as np

from common import inv, mean_pose

HAND_EYE = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")
ROBOT_WORLD = ("SHAH", "LI")
METHODS = HAND_EYE + ROBOT_WORLD


def _cv(t: np.ndarray):
    return ([np.ascontiguousarray(m[:3, :3]) for m in t],
            [np.ascontiguousarray(m[:3, 3].reshape(3, 1)) for m in t])


def _hom(r, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = np.asarray(r, float), np.asarray(t, float).reshape(3)
    return m


class Fit:
    """A fitted closed form: ``predict(H)`` -> (N, 4, 4) target in camera."""

    def __init__(self, method: str, setup: str, flanges: np.ndarray, poses: np.ndarray):
        import cv2

        self.method, self.setup = method, setup
        h, y = np.asarray(flanges, float), np.asarray(poses, float)
        if method in HAND_EYE:
            moving = h if setup == "eye-in-hand" else inv(h)
            r, t = cv2.calibrateHandEye(*_cv(moving), *_cv(y),
                                        method=getattr(cv2, f"CALIB_HAND_EYE_{method}"))
            self.x = _hom(r, t)
            self.fixed = mean_pose(moving @ self.x @ y)  # target in base / on the flange
        else:
            world2cam = y if setup == "eye-in-hand" else inv(y)
            rb, tb, rg, tg = cv2.calibrateRobotWorldHandEye(
                *_cv(world2cam), *_cv(inv(h)), method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{method}"))
            self.b2w, self.g2c = _hom(rb, tb), _hom(rg, tg)
        if not np.all(np.isfinite(self.predict(h[:1]))):
            raise ValueError(f"{method}: no finite solution")

    def predict(self, flanges: np.ndarray) -> np.ndarray:
        h = np.asarray(flanges, float)
        if self.method in HAND_EYE:
            if self.setup == "eye-in-hand":
                return inv(h @ self.x) @ self.fixed
            return inv(self.x) @ h @ self.fixed
        y = self.g2c @ inv(h) @ inv(self.b2w)
        return y if self.setup == "eye-in-hand" else inv(y)
