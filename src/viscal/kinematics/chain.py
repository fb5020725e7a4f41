"""Serial kinematic chains as sequences of elementary motions, batched over configurations.

Every element of a chain (a Denavit-Hartenberg joint in standard or modified convention,
with optional Hayati beta, a fixed rigid transform, a URDF joint) expands into a sequence of
*elementary operations*: a rotation about, or a translation along, one local axis (x, y, z)
by a value that is a named model parameter, a constant, or a parameter plus a joint
variable. Right-multiplying a frame by an elementary operation only mixes two columns of
its rotation (or adds a multiple of one column to its origin), so forward kinematics over
N configurations costs a handful of (N, 3) array operations per operation, with no 4x4
matrix products and no Python loop over samples.

Because every elementary operation is a rotation about, or translation along, an axis of
the frame it leaves behind, the derivative of any point carried by the chain with respect
to that operation's value is the geometric Jacobian column ``z x (p - o)`` (rotation) or
``z`` (translation), with ``z`` the operation's axis and ``o`` its origin in the base frame.
That gives the analytic Jacobian with respect to every parameter and joint at once.

Units: metres and radians throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Op:
    """One elementary operation: ``kind`` is 'r' (rotation) or 't' (translation) about or
    along local ``axis`` (0, 1, 2) by ``param`` value (index into the model's parameter
    vector, or None for a constant ``const``) plus ``scale`` times joint ``joint`` (index
    into the configuration vector, or None)."""

    kind: str
    axis: int
    param: int | None = None
    const: float = 0.0
    joint: int | None = None
    scale: float = 1.0


@dataclass
class Frames:
    """The frames after every operation of a chain, for N configurations.

    ``rot``: (N, 3, 3) rotation of the chain's end in the base frame; ``pos``: (N, 3) its
    origin; ``axis``: (N, K, 3) the K operations' axes in the base frame; ``origin``:
    (N, K, 3) the frame origins at each operation (in the base frame)."""

    rot: np.ndarray
    pos: np.ndarray
    axis: np.ndarray
    origin: np.ndarray


def op_values(ops: list[Op], params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Values of every operation for every configuration: (N, K)."""
    n = q.shape[0]
    vals = np.empty((n, len(ops)))
    for k, op in enumerate(ops):
        v = params[op.param] if op.param is not None else op.const
        if op.joint is not None:
            vals[:, k] = v + op.scale * q[:, op.joint]
        else:
            vals[:, k] = v
    return vals


def forward(ops: list[Op], params: np.ndarray, q: np.ndarray,
            rot0: np.ndarray | None = None, pos0: np.ndarray | None = None,
            keep: bool = True) -> Frames:
    """Forward kinematics of a chain for configurations ``q`` (N, J).

    Starts from the base frame (``rot0`` (3, 3) / ``pos0`` (3,), identity by default) and
    applies every operation in order. With ``keep`` the axis and origin of every operation
    are recorded (needed for Jacobians)."""
    n = q.shape[0]
    vals = op_values(ops, params, q)
    rot = np.empty((n, 3, 3))
    rot[:] = np.eye(3) if rot0 is None else rot0
    pos = np.zeros((n, 3))
    if pos0 is not None:
        pos[:] = pos0
    k_ops = len(ops)
    axis = np.empty((n, k_ops, 3)) if keep else None
    origin = np.empty((n, k_ops, 3)) if keep else None
    for k, op in enumerate(ops):
        v = vals[:, k]
        a = op.axis
        if op.kind == "r":
            i, j = (a + 1) % 3, (a + 2) % 3
            c = np.cos(v)[:, None]
            s = np.sin(v)[:, None]
            ci = rot[:, :, i].copy()
            cj = rot[:, :, j]
            rot[:, :, i] = c * ci + s * cj
            rot[:, :, j] = c * cj - s * ci
        else:
            pos += v[:, None] * rot[:, :, a]
        if keep:
            axis[:, k] = rot[:, :, a]
            origin[:, k] = pos
    return Frames(rot=rot, pos=pos, axis=axis, origin=origin)


def point_jacobian(frames: Frames, ops: list[Op], point: np.ndarray) -> np.ndarray:
    """Derivative of ``point`` (N, 3) (a point rigidly attached after the chain's end,
    expressed in the base frame) with respect to every operation's value: (N, 3, K)."""
    jac = np.empty(frames.axis.shape)
    rot_mask = np.array([op.kind == "r" for op in ops])
    if rot_mask.any():
        lever = point[:, None, :] - frames.origin[:, rot_mask]
        jac[:, rot_mask] = np.cross(frames.axis[:, rot_mask], lever)
    if (~rot_mask).any():
        jac[:, ~rot_mask] = frames.axis[:, ~rot_mask]
    return np.swapaxes(jac, 1, 2)


def rotation_matrix(axis: int, angle: float) -> np.ndarray:
    """3x3 rotation about a coordinate axis (0, 1, 2) by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    r = np.eye(3)
    r[i, i] = c
    r[j, j] = c
    r[j, i] = s
    r[i, j] = -s
    return r


def transform_from_ops(ops: list[Op], params: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """4x4 homogeneous transforms (N, 4, 4) of a chain; a convenience for export and tests."""
    if q is None:
        q = np.zeros((1, max([op.joint for op in ops if op.joint is not None], default=-1) + 1))
    fr = forward(ops, params, q, keep=False)
    t = np.zeros((q.shape[0], 4, 4))
    t[:, :3, :3] = fr.rot
    t[:, :3, 3] = fr.pos
    t[:, 3, 3] = 1.0
    return t
