"""Simulated pose measurements of a board (or a point target) for any hand-eye model.

A small kinematic generator for eye-in-hand and eye-to-hand set-ups built from a URDF
(``viscal model from-urdf``): the truth is the nominal model plus *known* errors -- a
mount error on named fixed joints (a translation of a given length in a random
direction, a rotation of a given angle about a random axis), joint offsets drawn
uniformly in ``±offset`` -- and the measurements are the true target pose in the eye
frame plus Gaussian noise. Configurations are drawn uniformly within the joint limits and
kept when a camera would see the board: in its field of view (:class:`viscal.sim.truth.View`),
its face turned towards the camera, and both chain ends above the base frame's xy plane
(the table the robot stands on).

Unlike :func:`viscal.sim.truth.as_built` (random errors on every parameter), the errors
here are few and named, so a benchmark knows which links of the robot must not move in a
calibrated, exported URDF. Units: m, rad.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.dataset import CalibrationSet
from viscal.errors import CalibrationError, ModelError
from viscal.kinematics.elements import FixedTransform
from viscal.kinematics.model import RobotModel
from viscal.sim.truth import View

DEG = math.pi / 180


def mount_error(model: RobotModel, joint: str, translation: float, rotation: float,
                rng: np.random.Generator) -> dict[str, float]:
    """Origin-correction values of URDF joint ``joint`` for a mount error of ``translation``
    m in a random direction and ``rotation`` rad about a random axis."""
    names = [f"{joint}.{f}" for f in ("dx", "dy", "dz", "drx", "dry", "drz")]
    missing = [n for n in names if n not in model.index]
    if missing:
        raise ModelError(f"model {model.name!r} has no parameter {missing[0]!r} (not a URDF "
                         "joint of its chains?)")
    d = rng.normal(size=3)
    d *= translation / np.linalg.norm(d)
    axis = rng.normal(size=3)
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * rotation).as_matrix()
    f = FixedTransform.from_matrix("e", t)
    return dict(zip(names, (*d, f.rx, f.ry, f.rz)))


def offset_errors(model: RobotModel, size: float, rng: np.random.Generator) -> dict[str, float]:
    """Joint offsets drawn uniformly in [-size, size] rad for every moving joint."""
    names = [i.name for i in model.infos if i.group == "offsets"]
    return dict(zip(names, rng.uniform(-size, size, len(names))))


def with_errors(nominal: RobotModel, errors: dict[str, float], name: str | None = None) -> RobotModel:
    """``nominal`` with the parameters in ``errors`` moved by the given amounts."""
    values = nominal.values.copy()
    for k, v in errors.items():
        values[nominal._idx(k)] += v
    return nominal.with_values(values, name=name or f"{nominal.name} (simulated truth)")


def visible(model: RobotModel, q: np.ndarray, view: View, facing: float = 60 * DEG,
            floor: float = 0.0) -> np.ndarray:
    """(N,) bool: the target is in ``view`` of the eye, its z axis (a board's normal) within
    ``facing`` rad of pointing at the camera (for oriented targets), and the camera and the
    target are above the base frame's z = ``floor`` plane."""
    arm, head = model.chain_frames(q, keep=False)
    pred = model.predict(q, orientation=model.fixture.oriented)
    tip = model.hand_point_base(q)
    ok = view.visible(pred.points, tip) & (tip[:, 2] > floor) & (head.pos[:, 2] > floor)
    if model.fixture.oriented:
        p = pred.points / np.linalg.norm(pred.points, axis=1, keepdims=True)
        ok &= np.einsum("ni,ni->n", pred.rotations[:, :, 2], p) < -math.cos(facing)
    return ok


def sample_configurations(model: RobotModel, n: int, rng: np.random.Generator,
                          view: View | None = None, facing: float = 60 * DEG,
                          margin: float = 0.05, max_draws: int = 2_000_000) -> np.ndarray:
    """``n`` configurations (n, J) rad within joint limits (less ``margin``) for which
    :func:`visible` holds; draws in batches, vectorised."""
    view = view or View(z_min=0.2, z_max=1.5, half_fov_x=30 * DEG, half_fov_y=23 * DEG,
                        front_min=-math.inf)
    lo, hi = model.joint_limits[:, 0] + margin, model.joint_limits[:, 1] - margin
    found, count, drawn = [], 0, 0
    while count < n:
        if drawn >= max_draws:
            raise CalibrationError(f"found only {count} of {n} configurations with the target "
                                   f"in view after {drawn} random draws")
        q = rng.uniform(lo, hi, size=(8192, len(lo)))
        drawn += len(q)
        keep = q[visible(model, q, view, facing)]
        found.append(keep)
        count += len(keep)
    return np.concatenate(found)[:n]


def measure(truth: RobotModel, q: np.ndarray, sigma_pos: float, sigma_rot: float,
            rng: np.random.Generator, meta: dict | None = None) -> CalibrationSet:
    """A calibration set: the true target position in the eye frame plus N(0, sigma_pos)
    per axis (m), and for an oriented target its orientation (rotation vector, columns
    ``rx, ry, rz``) turned by a rotation vector drawn N(0, sigma_rot) per axis (rad).
    ``meta`` adds to the set's metadata (its ``robot`` defaults to ``truth.name``)."""
    pred = truth.predict(q, orientation=truth.fixture.oriented)
    y = pred.points + rng.normal(0.0, sigma_pos, size=pred.points.shape)
    quality = {}
    if truth.fixture.oriented:
        noise = Rotation.from_rotvec(rng.normal(0.0, sigma_rot, size=(len(q), 3)))
        rv = (noise * Rotation.from_matrix(pred.rotations)).as_rotvec()
        quality = {"rx": rv[:, 0], "ry": rv[:, 1], "rz": rv[:, 2]}
    info = {"robot": truth.name, "generator": "viscal.sim.handeye", "noise": f"{sigma_pos:g} m per axis, "
            f"{sigma_rot:g} rad per axis"}
    info.update(meta or {})
    return CalibrationSet.from_arrays(truth.joint_names, q, y, quality=quality, meta=info,
                                      source=[f"sim:{i}" for i in range(len(q))])


CASES = ("camera", "camera+offsets", "camera+offsets+target")


def scenario(nominal: RobotModel, case: str, camera_joint: str, target_joint: str, n: int = 60,
             seed: int = 0, mount: tuple[float, float] = (0.008, 1.5 * DEG),
             offsets: float = 0.5 * DEG, noise: tuple[float, float] = (0.001, 0.2 * DEG),
             view: View | None = None) -> tuple[RobotModel, dict[str, float], CalibrationSet]:
    """(truth, its errors by parameter name, calibration set of ``n`` samples) for error
    ``case`` (one of :data:`CASES`): the camera mount (URDF joint ``camera_joint``) wrong by
    ``mount`` = (m, rad); also every joint offset uniform in ±``offsets`` rad; also the
    target mount (``target_joint``) wrong by ``mount``. Measurements: the target pose with
    ``noise`` = (m, rad) per axis, at configurations where the camera sees the target
    (drawn at the truth). Everything is fixed by ``seed``."""
    if case not in CASES:
        raise CalibrationError(f"unknown error case {case!r} ({', '.join(CASES)})")
    rng = np.random.default_rng([seed, 0x4E1])
    errors = mount_error(nominal, camera_joint, *mount, rng)
    if "offsets" in case:
        errors.update(offset_errors(nominal, offsets, rng))
    if "target" in case:
        errors.update(mount_error(nominal, target_joint, *mount, rng))
    truth = with_errors(nominal, errors, name=f"{nominal.name} (truth: {case}, seed {seed})")
    q = sample_configurations(truth, n, rng, view)
    cs = measure(truth, q, *noise, rng, meta={"robot": nominal.name, "case": case,
                                              "seed": str(seed)})
    return truth, errors, cs
