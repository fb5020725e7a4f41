"""The simulated robot's truth: as-built kinematics, daily joint offsets, configurations.

* As-built errors are fixed by a seed. For Robonaut the as-built DH values are the
  paper's Table II (what Unit A's full calibration found), plus small seeded errors in
  everything the paper did not calibrate (DH angles, base transforms, camera mounting,
  fixture offset: ``unmodelled_length`` / ``unmodelled_angle``). Other models get seeded
  errors of the size seen between Tables I and II on every parameter.
* Every power cycle (``day``) re-draws the joint offsets of the joints with encoders:
  day 0 is the as-built robot; on day d >= 1 each offset moves by 1 to 4 degrees with a
  random sign (the drift the paper's daily calibration absorbs).
* Configurations are drawn uniformly within joint limits and kept when the fixture is in
  front of the eyes: inside the camera's field of view with a margin, at a usable
  distance, and in front of the chest.

Units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.elements import ANGLE, COMPLIANCE
from viscal.kinematics.model import RobotModel

DEG = math.pi / 180


@dataclass
class View:
    """Where the fixture must be for a measurement: eye-frame distance along the optical
    axis (m), half field of view (rad) horizontally / vertically, and the minimum
    forward distance (m) of the fixture in front of the base frame's origin."""

    z_min: float = 0.35
    z_max: float = 1.2
    half_fov_x: float = 28 * DEG
    half_fov_y: float = 21 * DEG
    front_min: float = 0.10

    def visible(self, eye_points: np.ndarray, base_points: np.ndarray) -> np.ndarray:
        x, y, z = eye_points.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return ((z > self.z_min) & (z < self.z_max)
                    & (np.abs(x / z) < math.tan(self.half_fov_x))
                    & (np.abs(y / z) < math.tan(self.half_fov_y))
                    & (base_points[:, 0] > self.front_min))


def as_built(nominal: RobotModel, seed: int, unmodelled_length: float = 0.001,
             unmodelled_angle: float = 0.1 * DEG) -> RobotModel:
    """The true robot's kinematics (day 0) for ``seed`` (joint compliances, if modelled,
    stay at the nominal model's values)."""
    rng = np.random.default_rng([seed, 0x5EED])
    values = nominal.values.copy()
    if nominal.name.startswith("robonaut"):
        from viscal.robots.robonaut import robonaut
        unit = nominal.name.split("+")[0][-1]
        table2 = robonaut(unit, table="II")
        calibrated = {n for n in table2.names if n.startswith(("arm.", "neck."))}
        for i, n in enumerate(nominal.names):
            mirror = n.startswith("left_arm.") and n[5:] in calibrated
            if nominal.infos[i].group == "time":
                continue  # the camera's clock is the SimRobot's (time_offset), not a build error
            if n in calibrated and not n.endswith((".alpha", ".beta")):
                values[i] = table2.values[table2.index[n]]
            elif mirror and not n.endswith((".alpha", ".beta")):
                # the left arm (assumed the right's mirror image): Table II's errors mirrored
                # (theta negated, lengths equal), plus the unmodelled errors of its own
                v = table2.values[table2.index[n[5:]]]
                values[i] = (-v if n.endswith(".theta") else v) + rng.normal(
                    0.0, unmodelled_angle if nominal.infos[i].kind == ANGLE else unmodelled_length)
            else:
                kind = nominal.infos[i].kind
                values[i] += rng.normal(0.0, unmodelled_angle if kind == ANGLE else unmodelled_length)
    else:
        for i, info in enumerate(nominal.infos):
            if info.kind != COMPLIANCE and info.group != "time":
                values[i] += rng.normal(0.0, 2 * DEG if info.kind == ANGLE else 0.01)
    return nominal.with_values(values, name=f"{nominal.name} (simulated truth, seed {seed})")


def drift_offsets(truth: RobotModel, seed: int, day: int) -> RobotModel:
    """The truth after power cycle ``day``: encoder offsets moved by 1-4 deg each."""
    if day == 0:
        return truth
    rng = np.random.default_rng([seed, day, 0xDA7])
    values = truth.values.copy()
    active = {op.param for chain in (*truth.arms, truth.head) for op in truth.ops(chain)
              if op.joint is not None and op.kind == "r"}
    for i in sorted(active):
        values[i] += rng.choice([-1.0, 1.0]) * rng.uniform(1 * DEG, 4 * DEG)
    return truth.with_values(values, name=f"{truth.name}, day {day}")


def sample_configurations(model: RobotModel, n: int, rng: np.random.Generator,
                          view: View | None = None, margin: float = 0.05,
                          max_draws: int = 2_000_000, target: int = 0) -> np.ndarray:
    """``n`` configurations (n, J) rad within joint limits (less ``margin`` rad) for which
    ``model`` puts the fixture (of target ``target``, for several arms) in view."""
    if getattr(model, "pose_only", False) and target == 0:
        from viscal.sim.poses import views  # flange poses in view, not uniform ones
        return views(model, n, rng)
    view = view or View()
    lo = model.joint_limits[:, 0] + margin
    hi = model.joint_limits[:, 1] - margin
    found: list[np.ndarray] = []
    count = drawn = 0
    batch = max(4 * n, 4096)
    while count < n:
        if drawn >= max_draws:
            raise CalibrationError(f"found only {count} of {n} configurations with the fixture "
                                   f"in view after {drawn} random draws: check the model's "
                                   "joint limits and camera direction")
        q = rng.uniform(lo, hi, size=(batch, len(lo)))
        drawn += batch
        ok = view.visible(model.predict(q, target=target).points,
                          model.hand_point_base(q, target=target))
        found.append(q[ok])
        count += int(ok.sum())
    return np.concatenate(found)[:n]


def measure(truth: RobotModel, q: np.ndarray, noise: float,
            rng: np.random.Generator) -> np.ndarray:
    """What the eyes measure at configurations ``q``: the true fixture centre (eye frame)
    plus Gaussian noise of ``noise`` m per axis."""
    return truth.predict(q).points + rng.normal(0.0, noise, size=(len(q), 3))
