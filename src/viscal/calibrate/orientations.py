"""Measured orientations are never dropped silently (issue 24, item 6).

A set whose samples carry the target's orientation (``rx, ry, rz``) calibrated with a model
whose target is a point (a model made without ``--target-pose``) used to fit the positions
alone without a word. Decided: the orientations are *used* -- the model's targets become
pose targets (``fixture.rx, .ry, .rz``, zero correction from a nominal orientation the
calibration takes from the measurements, in the fixture's own group) -- and one line says
so; ``--position-only`` keeps the point target and says that the orientations are not used.
"""

from __future__ import annotations

import dataclasses

from viscal.kinematics.model import RobotModel, Target


def with_pose_targets(model: RobotModel) -> RobotModel:
    """A copy of ``model`` whose point targets have an orientation (zero correction)."""
    def oriented(f):
        return f if f.oriented else dataclasses.replace(f, rx=0.0, ry=0.0, rz=0.0,
                                                         rpy0=(0.0, 0.0, 0.0))
    new = model.with_values(model.values)
    new.fixture = oriented(new.fixture)
    new.more_targets = [Target(t.chain, oriented(t.fixture)) for t in new.more_targets]
    new._compile()
    return new


def use_orientations(model: RobotModel, sets, paths, note, position_only: bool = False) -> RobotModel:
    """``model``, or -- when a set of ``sets`` (read from ``paths``) carries target
    orientations and a target of ``model`` is a point -- the model with pose targets
    (:func:`with_pose_targets`); ``note(text)`` is told either way. ``position_only``: keep
    the point targets (the orientations are then not used, and ``note`` says so)."""
    with_rot = [p for cs, p in zip(sets, paths) if cs.rotations() is not None]
    points = [f.name for f in model.fixtures if not f.oriented]
    if not with_rot or not points:
        return model
    where = ", ".join(map(str, with_rot))
    if position_only:
        note(f"{where} has target orientations (rx, ry, rz); --position-only: they are not "
             f"used, the target of {model.name!r} stays a point")
        return model
    note(f"{where} has target orientations (rx, ry, rz) and the target of {model.name!r} is a "
         f"point: calibrating with them, the target ({', '.join(points)}) gets an orientation "
         "(fixture.rx, ry, rz); --position-only fits the positions alone")
    return with_pose_targets(model)
