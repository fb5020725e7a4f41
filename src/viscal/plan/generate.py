"""Generate prerecorded configuration sets for a model.

Candidates are drawn uniformly within the joint limits (less a margin) and kept when, by
the model's own kinematics, the fixture is

* in front of the eyes at a usable distance and inside the central part of the field of
  view (by default +-20 x +-15 deg of a 640x480, f = 525 px camera's +-31 x +-25 deg), which
  leaves room for the model's own error -- an uncalibrated Robonaut is ~13 cm off -- and
* not occluded: rays from the eye to points spread over the half of the sphere facing the
  camera must not hit the hand or an arm link (the solids of
  :func:`viscal.sim.robot.robot_scene`: capsules around the links, a box for the hand) --
  at most ``max_occluded`` of them may.

Configurations closer than ``min_separation`` (rad, largest joint difference) to one
already chosen are skipped, so a set does not measure the same pose twice.

With several arms, configurations are for one ``target`` (its arm brings its fixture into
view); every other arm is parked at :func:`park`, out of the camera's way.
"""

from __future__ import annotations

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.model import RobotModel
from viscal.sim.robot import robot_scene
from viscal.sim.truth import DEG, View, sample_configurations

CENTRAL_VIEW = View(half_fov_x=20 * DEG, half_fov_y=15 * DEG)


def _cap_points(center: np.ndarray, radius: float, n: int = 48) -> np.ndarray:
    """Points on the half of the sphere that faces the eye (origin), (n, 3)."""
    k = np.arange(n) + 0.5
    polar = np.arccos(1 - k / n)           # uniform over the hemisphere
    azim = np.pi * (1 + 5 ** 0.5) * k
    local = np.stack([np.sin(polar) * np.cos(azim), np.sin(polar) * np.sin(azim),
                      np.cos(polar)], axis=1)
    toward = -center / np.linalg.norm(center)
    a = np.array([1.0, 0, 0]) if abs(toward[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(toward, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(toward, e1)
    basis = np.stack([e1, e2, toward], axis=1)
    return center + 0.98 * radius * local @ basis.T


def park(model: RobotModel, q: np.ndarray, target: int) -> np.ndarray:
    """``q`` (N, J) rad with the joints of every arm but ``target``'s at their parking
    angle: 0 (Robonaut's arms straight out to the side, out of view), clipped to the limits."""
    q = np.array(q, dtype=float)
    own = set(model.joints_of(model.arms[target])) | set(model.joints_of(model.head))
    lo, hi = model.joint_limits.T
    for k, n in enumerate(model.joint_names):
        if n not in own:
            q[:, k] = np.clip(0.0, lo[k], hi[k])
    return q


def occluded_fraction(model: RobotModel, q: np.ndarray, target: int = 0) -> float:
    """Share of the fixture's camera-facing half hidden by a hand or an arm at ``q``."""
    scene = robot_scene(model, q, target=target)
    pts = _cap_points(scene.fixture_center, scene.fixture_radius)
    dist = np.linalg.norm(pts, axis=1)
    dirs = pts / pts[:, 2:3]               # rays with unit z, as the renderer casts them
    t_hit = np.full(len(pts), np.inf)
    for solid in (*scene.links, scene.hand, *scene.occluders):
        if solid is not None:
            t_hit = np.minimum(t_hit, solid.intersect(np.zeros(3), dirs))
    return float(np.mean(t_hit * np.linalg.norm(dirs, axis=1) < dist - 1e-6))


def generate_configs(model: RobotModel, n: int, rng: np.random.Generator,
                     view: View | None = None, max_occluded: float = 0.05,
                     min_separation: float = 0.15, max_candidates: int = 200_000,
                     target: int = 0) -> np.ndarray:
    """``n`` configurations (n, J) rad for an active collection with ``model`` (of target
    ``target``'s arm, the other arms parked)."""
    if n < 1:
        raise CalibrationError(f"the number of configurations must be at least 1, got {n}")
    view = view or CENTRAL_VIEW
    chosen: list[np.ndarray] = []
    tried = 0
    while len(chosen) < n:
        if tried >= max_candidates:
            raise CalibrationError(f"found only {len(chosen)} of {n} usable configurations in "
                                   f"{tried} candidates: relax the view, occlusion or "
                                   "separation limits")
        batch = sample_configurations(model, max(4 * (n - len(chosen)), 64), rng, view,
                                      target=target)
        if len(model.fixtures) > 1:
            batch = park(model, batch, target)
        tried += len(batch)
        for q in batch:
            if chosen and np.min(np.max(np.abs(np.array(chosen) - q), axis=1)) < min_separation:
                continue
            if occluded_fraction(model, q, target) <= max_occluded:
                chosen.append(q)
                if len(chosen) == n:
                    break
    return np.array(chosen)
