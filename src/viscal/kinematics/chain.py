"""Serial kinematic chains as sequences of elementary motions, batched over configurations.

Every element of a chain (a Denavit-Hartenberg joint in standard or modified convention,
with optional Hayati beta, a fixed rigid transform, a URDF joint) expands into a sequence of
*elementary operations*: a rotation about, or a translation along, one local axis (x, y, z)
by a value that is a named model parameter, a constant, or a parameter plus a joint
variable. Operations whose value is the same for every sample compose into one 3x3
rotation and translation in scalar arithmetic; only a joint's motion touches the (N, ...)
frames (two of its rotation's columns mix), so forward kinematics over N configurations
costs a handful of array operations per joint, with no Python loop over samples.

Because every elementary operation is a rotation about, or translation along, an axis of
the frame it leaves behind, the derivative of any point carried by the chain with respect
to that operation's value is the geometric Jacobian column ``z x (p - o)`` (rotation) or
``z`` (translation), with ``z`` the operation's axis and ``o`` its origin in the base frame.
That gives the analytic Jacobian with respect to every parameter and joint at once.

Units: metres and radians throughout.
"""

from __future__ import annotations

import dataclasses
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


_PROGRAMS: dict[int, tuple] = {}  # id of an operation list -> (it, a copy, its _Program)
_PROGRAMS_MAX = 64


@dataclass(frozen=True)
class _Program:
    """What :func:`forward` needs of an operation list, worked out once per list: the
    operations' constant values, which take a parameter (indices), which carry a joint
    (their positions, joint indices and scales) and each operation's (kind, axis, joint
    slot or -1)."""

    consts: np.ndarray
    has_param: np.ndarray
    param_idx: np.ndarray
    joint_ops: np.ndarray
    joint_idx: np.ndarray
    joint_scale: np.ndarray
    steps: tuple[tuple[bool, int, int], ...]  # (rotation?, axis, joint slot or -1)
    layouts: dict = dataclasses.field(default_factory=dict)  # keep -> _recorded's layout


def _program(ops: list[Op]) -> _Program:
    """The :class:`_Program` of ``ops``, remembered per list (a list equal to the one it
    was built for: same operations, same order)."""
    hit = _PROGRAMS.get(id(ops))
    if hit is not None and hit[0] is ops and hit[1] == ops:
        return hit[2]
    joint_ops = [k for k, op in enumerate(ops) if op.joint is not None]
    slot = {k: s for s, k in enumerate(joint_ops)}
    prog = _Program(
        consts=np.array([op.const for op in ops], dtype=float),
        has_param=np.array([op.param is not None for op in ops], dtype=bool),
        param_idx=np.array([op.param for op in ops if op.param is not None], dtype=int),
        joint_ops=np.array(joint_ops, dtype=int),
        joint_idx=np.array([ops[k].joint for k in joint_ops], dtype=int),
        joint_scale=np.array([ops[k].scale for k in joint_ops], dtype=float),
        steps=tuple((op.kind == "r", op.axis, slot.get(k, -1)) for k, op in enumerate(ops)))
    if len(_PROGRAMS) >= _PROGRAMS_MAX:
        _PROGRAMS.pop(next(iter(_PROGRAMS)))
    # the entry holds the list itself, so its id cannot be reused while it is remembered,
    # and a copy of it, so a list changed in place is seen as a new one
    _PROGRAMS[id(ops)] = (ops, list(ops), prog)
    return prog


def op_values(ops: list[Op], params: np.ndarray, q: np.ndarray) -> list:
    """Value of every operation: a float where it does not depend on the configuration,
    else an (N,) array."""
    vals = []
    for op in ops:
        v = float(params[op.param]) if op.param is not None else op.const
        vals.append(v + op.scale * q[:, op.joint] if op.joint is not None else v)
    return vals


def forward(ops: list[Op], params: np.ndarray, q: np.ndarray,
            rot0: np.ndarray | None = None, pos0: np.ndarray | None = None,
            keep: bool | list[int] = True) -> Frames:
    """Forward kinematics of a chain for configurations ``q`` (N, J).

    Starts from the base frame (``rot0`` (3, 3) / ``pos0`` (3,), identity by default; or
    one start frame per sample, ``rot0`` (N, 3, 3) / ``pos0`` (N, 3)) and
    applies every operation in order. With ``keep`` the axis and origin of every operation
    are recorded (needed for Jacobians); ``keep`` may instead list the (increasing) indices
    of the operations to record, in which case ``Frames.axis``/``origin`` hold only those.

    Operations whose value is the same for every sample (constants, parameters) are
    composed into one pending 3x3 rotation and translation -- scalar arithmetic on Python
    floats, their cosines and sines taken for all operations at once -- and applied to the
    frames only where a joint moves (its value differs per sample) or at the end, as one
    (4, 3) @ (3, 3N) product. The number of array operations is then set by the joints,
    not by the dozens of constant origin and correction operations between them. Inside,
    the frames are kept column-major over the samples, ``(column, row, N)``, so a joint's
    rotation mixes two contiguous (3, N) blocks; every recorded axis and origin comes out
    of one matrix product over the frames they were recorded in."""
    n = q.shape[0]
    prog = _program(ops)
    vals = prog.consts
    if prog.param_idx.size:
        vals = vals.copy()
        vals[prog.has_param] = np.asarray(params, dtype=float)[prog.param_idx]
    vl, cs, sn = vals.tolist(), np.cos(vals).tolist(), np.sin(vals).tolist()
    if prog.joint_ops.size:
        # (joints, N): every joint's value, then its cosine and sine, in one go
        qv = vals[prog.joint_ops, None] + prog.joint_scale[:, None] * q[:, prog.joint_idx].T
        cq = np.cos(qv)
        # (joints, 2, 1, N): (s, -s), so a rotation's two column updates are one expression
        sq = np.sin(qv)[:, None, None, :] * _SIGNS
    at_identity = rot0 is None and pos0 is None  # the frames are still the base's identity
    r_base = np.eye(3) if rot0 is None else np.asarray(rot0, dtype=float)
    if r_base.ndim == 3:  # a start frame per sample (a pose-only robot's flange)
        cols = np.ascontiguousarray(r_base.transpose(2, 1, 0))
    else:
        cols = np.repeat(r_base.T[:, :, None], n, axis=2)  # (column, row, N)
    p_base = None if pos0 is None else np.asarray(pos0, dtype=float)
    pos = (np.zeros((3, n)) if p_base is None
           else np.ascontiguousarray(p_base.T) if p_base.ndim == 2
           else np.repeat(p_base[:, None], n, axis=1))
    if keep is True:
        keep = range(len(ops))
    kept = set(keep or ())
    # the pending constant transform (row-major rotation, translation), applied after the frames
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0 = t1 = t2 = 0.0
    pending = fresh = False
    states: list[tuple[np.ndarray, np.ndarray]] = [(cols, pos)]
    rec_state: list[int] = []
    rec_axis: list[tuple[float, float, float]] = []
    rec_origin: list[tuple[float, float, float]] = []
    for k, (is_rot, a, js) in enumerate(prog.steps):
        if js < 0:
            v = vl[k]
            if v != 0.0:
                if is_rot:
                    c, s = cs[k], sn[k]
                    if a == 2:
                        r00, r01 = c * r00 + s * r01, c * r01 - s * r00
                        r10, r11 = c * r10 + s * r11, c * r11 - s * r10
                        r20, r21 = c * r20 + s * r21, c * r21 - s * r20
                    elif a == 0:
                        r01, r02 = c * r01 + s * r02, c * r02 - s * r01
                        r11, r12 = c * r11 + s * r12, c * r12 - s * r11
                        r21, r22 = c * r21 + s * r22, c * r22 - s * r21
                    else:
                        r02, r00 = c * r02 + s * r00, c * r00 - s * r02
                        r12, r10 = c * r12 + s * r10, c * r10 - s * r12
                        r22, r20 = c * r22 + s * r20, c * r20 - s * r22
                elif a == 0:
                    t0, t1, t2 = t0 + v * r00, t1 + v * r10, t2 + v * r20
                elif a == 1:
                    t0, t1, t2 = t0 + v * r01, t1 + v * r11, t2 + v * r21
                else:
                    t0, t1, t2 = t0 + v * r02, t1 + v * r12, t2 + v * r22
                pending = True
        else:
            if pending:
                cols, pos = _apply(cols, pos, (r00, r10, r20, r01, r11, r21, r02, r12, r22,
                                               t0, t1, t2), at_identity)
                r00, r01, r02, r10, r11, r12, r20, r21, r22 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
                                                               0.0, 0.0, 1.0)
                t0 = t1 = t2 = 0.0
                pending, fresh = False, True
            at_identity = False
            if is_rot:
                if not fresh:
                    cols = cols.copy()
                # columns (i, j) <- (c i + s j, c j - s i), both at once
                pair, swapped = _PAIRS[a]
                cols[pair] = cols[pair] * cq[js] + cols[swapped] * sq[js]
            else:
                pos = pos + qv[js] * cols[a]
            fresh = False
            states.append((cols, pos))
        if k in kept:
            rec_state.append(len(states) - 1)
            rec_axis.append((r00, r10, r20) if a == 0 else (r01, r11, r21) if a == 1
                            else (r02, r12, r22))
            rec_origin.append((t0, t1, t2))
    if pending:
        cols, pos = _apply(cols, pos, (r00, r10, r20, r01, r11, r21, r02, r12, r22,
                                       t0, t1, t2), at_identity)
    axis = origin = None
    if rec_state:
        key = tuple(kept)
        layout = prog.layouts.get(key)
        if layout is None:
            layout = prog.layouts[key] = _record_layout(rec_state)
        axis, origin = _recorded(states, layout, rec_axis, rec_origin, n)
    elif kept:
        axis = origin = np.empty((n, 0, 3))
    return Frames(rot=np.ascontiguousarray(cols.transpose(2, 1, 0)), pos=pos.T.copy(),
                  axis=axis, origin=origin)


# the two columns (i, j) a rotation about axis a mixes, and the same swapped: slices where
# they are neighbours (views), index lists otherwise
_PAIRS = ((slice(1, 3), slice(2, 0, -1)), ([2, 0], [0, 2]), (slice(0, 2), slice(1, None, -1)))
_SIGNS = np.array([1.0, -1.0])[:, None, None]


def _apply(cols: np.ndarray, pos: np.ndarray, w: tuple, at_identity: bool):
    """Frames -- columns (3, 3, N), origins (3, N) -- followed by a constant transform:
    ``w`` is its rotation's columns then its translation (12 floats). New arrays; from
    the identity that is the transform itself (exactly what the products would give)."""
    n = pos.shape[1]
    m = np.array(w).reshape(4, 3)
    if at_identity:
        return np.repeat(m[:3, :, None], n, axis=2), np.repeat(m[3, :, None], n, axis=1)
    out = (m @ cols.reshape(3, 3 * n)).reshape(4, 3, n)
    return out[:3], pos + out[3]


def _record_layout(rec_state: list[int]):
    """Where :func:`_recorded` puts K records made in the frames of states ``rec_state``
    (K,): the U states used, and the flat indices into its (2K, 4U) matrix of the records'
    axis and origin components and of the origins' 1 -- the same for every call with the
    same operations recorded, so worked out once."""
    used = sorted(set(rec_state))
    where = {s: u for u, s in enumerate(used)}
    k_rec, width = len(rec_state), 4 * len(used)
    u = np.array([where[s] for s in rec_state]) * 4
    rows = np.arange(k_rec)
    comp = np.arange(3)
    axes = (rows[:, None] * width + u[:, None] + comp).ravel()
    origins = ((rows[:, None] + k_rec) * width + u[:, None] + comp).ravel()
    ones = (rows + k_rec) * width + u + 3
    return used, np.concatenate([axes, origins]), ones


def _recorded(states, layout, rec_axis, rec_origin, n):
    """Axes and origins (N, K, 3) in the base frame of K records, each an axis and an
    origin in the frame of one state (``layout``: :func:`_record_layout`): one
    (2K, 4U) @ (4U, 3N) product over the U states they use (the columns and origin of
    each, times the records' ``(axis, 0)`` and ``(origin, 1)``). The results are views of
    one (N, 2K, 3) array."""
    used, at, ones = layout
    blocks = []
    for s in used:
        blocks.append(states[s][0])
        blocks.append(states[s][1][None])
    w = np.concatenate(blocks).reshape(4 * len(used), 3 * n)
    k_rec = len(rec_axis)
    v = np.zeros((2 * k_rec, 4 * len(used)))
    v.flat[at] = np.array(rec_axis + rec_origin).ravel()
    v.flat[ones] = 1.0
    out = np.ascontiguousarray((v @ w).reshape(2 * k_rec, 3, n).transpose(2, 0, 1))
    return out[:, :k_rec], out[:, k_rec:]


def point_jacobian(frames: Frames, ops: list[Op], point: np.ndarray,
                   is_rot: np.ndarray | None = None) -> np.ndarray:
    """Derivative of ``point`` (N, 3) (a point rigidly attached after the chain's end,
    expressed in the base frame) with respect to the value of each of ``ops`` (the
    operations whose frames were recorded, in order): (N, 3, K). ``is_rot`` (K,) bool:
    which of them rotate (default: from ``ops``). The cross products ``z x (p - o)`` are
    written out on (N, K) components."""
    if is_rot is None:
        is_rot = np.array([op.kind == "r" for op in ops], dtype=bool)
    ax = np.swapaxes(frames.axis, 1, 2)  # (N, 3, K)
    lever = point[:, :, None] - np.swapaxes(frames.origin, 1, 2)
    jac = np.empty(ax.shape)
    a0, a1, a2 = ax[:, 0], ax[:, 1], ax[:, 2]
    l0, l1, l2 = lever[:, 0], lever[:, 1], lever[:, 2]
    jac[:, 0] = a1 * l2 - a2 * l1
    jac[:, 1] = a2 * l0 - a0 * l2
    jac[:, 2] = a0 * l1 - a1 * l0
    if not is_rot.all():
        shift = ~is_rot
        jac[:, :, shift] = ax[:, :, shift]
    return jac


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
