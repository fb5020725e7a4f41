"""The simulated stereo head as built: its true rig differs from the nominal calibration.

A real stereo head is calibrated once (at the factory or with a checkerboard); viscal is
given that *nominal* rectified rig (:class:`~viscal.vision.camera.StereoRig`: one pinhole
camera and a baseline). The physical cameras differ from it by the calibration's own errors:
focal lengths, principal points, baseline, and a small rotation of the right camera. The
pipeline still rectifies with the nominal rig and turns disparity into depth with it, so the
rig error becomes a systematic, configuration-dependent error of every measured point:

* the left camera's true intrinsics decide which ray a pixel sees (focal: a lateral scale
  error; principal point: a pointing error of ``dc / f`` rad);
* the disparity the matcher finds is the *true* one, ``u_left - u_right`` with the right
  pixel of the true right camera (its own intrinsics, pose ``(B_true, 0, 0)`` and rotation);
  depth ``z = f_nom B_nom / d`` then carries a baseline scale error and a disparity offset
  (right principal point and right-camera yaw) whose depth error grows as ``z^2``;
* the right camera's vertical misalignment (pitch, roll, ``cy``) leaves the rows not quite
  epipolar; the matcher's error grows with it (:func:`true_disparity` returns it).

:class:`RigError` holds the errors, :func:`draw_rig_error` draws them per robot seed with
the sizes of a good factory calibration (see ``docs/vision.md``, *The simulated head*), and
:class:`AsBuiltHead` computes, for rays of the true left camera hitting points ``X`` (eye
frame = the true left camera's optical frame, m), the disparity the matcher sees. Units: m,
rad, px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from viscal.errors import VisionError
from viscal.vision.camera import PinholeCamera, StereoRig

__all__ = ["RigError", "AsBuiltHead", "draw_rig_error", "TYPICAL_RIG_ERROR"]

DEG = math.pi / 180


@dataclass(frozen=True)
class RigError:
    """The as-built rig minus the nominal one.

    ``focal``: relative error of the left focal lengths (``fx``, ``fy``; 0.003 = +0.3 %);
    ``aspect``: relative error of ``fy`` on top of it; ``principal``: left ``(cx, cy)``
    error, px; ``right_focal``: relative focal error of the right camera *relative to the
    left*; ``right_principal``: right ``(cx, cy)`` error relative to the left's, px;
    ``baseline``: relative baseline error; ``right_rotation``: rotation vector (rad) of the
    right camera relative to the nominal (parallel) orientation, axes of the eye frame.
    """

    focal: float = 0.0
    aspect: float = 0.0
    principal: tuple[float, float] = (0.0, 0.0)
    right_focal: float = 0.0
    right_principal: tuple[float, float] = (0.0, 0.0)
    baseline: float = 0.0
    right_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def as_dict(self) -> dict:
        return {"focal": self.focal, "aspect": self.aspect, "principal_px": list(self.principal),
                "right_focal": self.right_focal,
                "right_principal_px": list(self.right_principal), "baseline": self.baseline,
                "right_rotation_rad": list(self.right_rotation)}


# one standard deviation of each error (Gaussian, clipped at 2.5 sigma); docs/vision.md
TYPICAL_RIG_ERROR = RigError(focal=0.003, aspect=0.0005, principal=(1.5, 1.5),
                             right_focal=0.0005, right_principal=(0.3, 0.3), baseline=0.003,
                             right_rotation=(0.03 * DEG, 0.03 * DEG, 0.03 * DEG))


def draw_rig_error(seed: int, sigma: RigError = TYPICAL_RIG_ERROR) -> RigError:
    """A rig error for robot ``seed``: every component Gaussian with ``sigma``'s value as
    its standard deviation, clipped at 2.5 sigma (a calibration that far off is redone)."""
    rng = np.random.default_rng([int(seed), 0x4EAD])

    def g(s):
        s = np.asarray(s, dtype=float)
        return np.clip(rng.standard_normal(s.shape), -2.5, 2.5) * s

    return RigError(float(g(sigma.focal)), float(g(sigma.aspect)),
                    tuple(float(x) for x in g(sigma.principal)),
                    float(g(sigma.right_focal)),
                    tuple(float(x) for x in g(sigma.right_principal)),
                    float(g(sigma.baseline)),
                    tuple(float(x) for x in g(sigma.right_rotation)))


def _rotvec(w) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


class AsBuiltHead:
    """The head's true cameras for a nominal rig and a :class:`RigError`.

    ``nominal``: the rig viscal is given; ``left`` / ``right``: the true (distortion-free)
    cameras; ``baseline``: the true baseline (m); ``right_rotation``: 3x3, columns the right
    camera's axes in the eye frame. The eye frame is the true left camera's optical frame.
    """

    def __init__(self, nominal: StereoRig, error: RigError = RigError()):
        if not isinstance(nominal, StereoRig):
            raise VisionError("nominal must be a viscal.vision.StereoRig")
        c = nominal.left
        self.nominal = nominal
        self.error = error
        fx = c.fx * (1 + error.focal)
        fy = c.fy * (1 + error.focal) * (1 + error.aspect)
        self.left = PinholeCamera(c.width, c.height, fx, fy, c.cx + error.principal[0],
                                  c.cy + error.principal[1], name=(c.name or "left") + "-true")
        self.right = PinholeCamera(c.width, c.height, fx * (1 + error.right_focal),
                                   fy * (1 + error.right_focal),
                                   self.left.cx + error.right_principal[0],
                                   self.left.cy + error.right_principal[1],
                                   name=(c.name or "left") + "-right-true")
        self.baseline = nominal.baseline * (1 + error.baseline)
        self.right_rotation = _rotvec(error.right_rotation)

    @property
    def ideal(self) -> bool:
        e = self.error
        return not any([e.focal, e.aspect, *e.principal, e.right_focal, *e.right_principal,
                        e.baseline, *e.right_rotation])

    def right_pixels(self, points: np.ndarray) -> np.ndarray:
        """``(..., 2)`` pixels of eye-frame points ``(..., 3)`` (m) in the true right image
        (as the nominal rectification leaves it: identity for a nominally parallel rig)."""
        p = np.asarray(points, dtype=float)
        q = (p - np.array([self.baseline, 0.0, 0.0])) @ self.right_rotation
        return self.right.project(q)

    def true_disparity(self, points: np.ndarray, u: np.ndarray,
                       v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Disparity ``u - u_right`` (px) the matcher sees at left pixels ``(u, v)`` whose
        rays hit ``points`` (eye frame, m), and the rows' vertical misalignment
        ``v - v_right`` (px)."""
        uv = self.right_pixels(points)
        return np.asarray(u, float) - uv[..., 0], np.asarray(v, float) - uv[..., 1]

    def depth_error(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)``: the measured minus the true eye-frame point (m) for noise-free
        matching, for points ``(N, 3)`` (m) seen by the head: the rig error's systematic part."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        uv = self.left.project(p)
        d, _ = self.true_disparity(p, uv[:, 0], uv[:, 1])
        z = self.nominal.fB / d
        meas = self.nominal.left.backproject(uv[:, 0], uv[:, 1], z)
        return meas - p


def rig_parameters(head: AsBuiltHead) -> dict[str, float]:
    """The as-built head as the 9 rig errors of :class:`viscal.kinematics.elements.StereoRig`
    (the calibration's vision group): exact but for the right camera's own focal error,
    which that model folds into the left's (0.05 % here; see :mod:`viscal.kinematics.stereo`)."""
    from scipy.spatial.transform import Rotation

    c, e = head.nominal.left, head.error
    rz, ry, rx = Rotation.from_matrix(head.right_rotation).as_euler("ZYX")
    return {"sfx": head.left.fx / c.fx - 1.0, "sfy": head.left.fy / c.fy - 1.0,
            "ocx": (head.left.cx - c.cx) / c.fx, "ocy": (head.left.cy - c.cy) / c.fy,
            "sb": head.baseline / head.nominal.baseline - 1.0,
            "dcx": e.right_principal[0] / c.fx, "rx": float(rx), "ry": float(ry), "rz": float(rz)}
