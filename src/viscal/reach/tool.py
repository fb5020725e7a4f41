"""Reaching with a URDF tool link: the point a gripper closes on, not the calibration target.

A URDF model (``viscal model from-urdf``) is calibrated with a target on the arm -- a board,
a sphere -- but a grasp needs the arm to bring its *tool* (``panda_grasptarget``, a TCP
link) to the goal. :func:`tool_model` rebuilds the model from the same URDF with the tool
link as the target (same camera link, setup and mount joints), then carries every
calibrated value over by name: the joint offsets, the URDF origin corrections, the
camera mount, the camera's strain. The calibration target's own offset (``fixture.*``)
is not carried: it is where the board was, not the tool. The tool point is the tool
link's origin (plus ``offset`` (3,) m in the tool link's frame, 0 by default).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.model import RobotModel

FIXTURE_PREFIX = "fixture."


def tool_model(model: RobotModel, tool_link: str, urdf: str | Path | None = None,
               offset=(0.0, 0.0, 0.0), model_path: str | Path | None = None) -> RobotModel:
    """``model`` with its target replaced by URDF link ``tool_link`` (see the module doc).
    ``urdf``: the URDF file (default: the model's ``meta.urdf``, looked for as written and
    then beside ``model_path``, the model file)."""
    from viscal.robots.urdf import model_from_urdf

    meta = model.meta or {}
    if "camera_link" not in meta or (urdf is None and "urdf" not in meta):
        raise ModelError(f"model {model.name!r} was not made from a URDF (no meta.urdf / "
                         "meta.camera_link): a tool link needs one (viscal model from-urdf)")
    path = Path(urdf if urdf is not None else meta["urdf"])
    if not path.exists() and model_path is not None and not path.is_absolute():
        beside = Path(model_path).parent / path
        if beside.exists():
            path = beside
    if not path.exists():
        raise ModelError(f"the model's URDF {str(path)!r} is not there (give it with --urdf)")
    tool = model_from_urdf(path, meta["camera_link"], tool_link, setup=meta.get("setup", "head"),
                           camera_joint=meta.get("camera_joint"),
                           vision=model.strain is not None, arm=model.arm, head=model.head)
    values = tool.values.copy()
    for k, name in enumerate(tool.names):
        if name in model.index and not name.startswith(FIXTURE_PREFIX):
            values[k] = model.values[model.index[name]]
    off = np.asarray(offset, dtype=float).reshape(-1)
    if off.shape != (3,) or not np.isfinite(off).all():
        raise ModelError(f"the tool offset must be 3 finite numbers (m), got {offset}")
    for axis, v in zip("xyz", off):
        values[tool.index[f"{FIXTURE_PREFIX}{axis}"]] = v
    out = tool.with_values(values, name=f"{model.name} (tool {tool_link})")
    out.meta = {**tool.meta, "tool_link": tool_link}
    return out
