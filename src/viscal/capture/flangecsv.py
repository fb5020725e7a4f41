"""A foreign table's flange poses as a pose-only robot's joint columns.

A pose-only model (``viscal model from-poses``) has the joint columns ``flange.x, .y,
.z`` (m) and ``flange.rx, .ry, .rz`` (rad, a rotation vector) -- the flange pose in the
robot's base frame. Controllers and tools write it in other forms; ``import-csv
--flange-orientation KIND`` reads them (:data:`KINDS`), each from the columns named here
(map others with ``--map flange.qw=w,...``):

* ``rotvec``: ``flange.x, .y, .z, .rx, .ry, .rz`` -- a rotation vector (axis times angle,
  rad), as UR controllers and OpenCV write it;
* ``rpy``: the same columns, ``rx, ry, rz`` read as roll, pitch, yaw (rad) about the
  *fixed* base axes, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF, ROS ``tf``; KUKA's A, B, C
  are yaw, pitch, roll: map ``flange.rx=C,flange.ry=B,flange.rz=A``);
* ``quaternion``: ``flange.x, .y, .z, .qx, .qy, .qz, .qw`` (scalar last, as ROS writes
  it); normalised, q and -q alike, refused beyond :data:`QUAT_TOL` from unit norm;
* ``matrix``: ``flange.m00 .. flange.m23`` (and optionally ``m30 .. m33``), the 4x4
  homogeneous transform base -> flange *row-major* (``m03, m13, m23`` the position, m);
  refused unless its rotation is orthonormal with determinant +1 to :data:`RIGID_TOL`
  and its last row (when given) is 0 0 0 1. Franka's ``O_T_EE`` is column-major: map
  its element k to ``m{k % 4}{k // 4}``.

Every error names the file, the line and the column; angles beyond 2 pi + 0.01 rad say
they look like degrees, positions beyond 20 m like millimetres.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.errors import DataError

KINDS = ("rotvec", "rpy", "quaternion", "matrix")
QUAT_TOL = 0.01     # |norm - 1| a written unit quaternion may have (as for target poses)
RIGID_TOL = 1e-3    # |R^T R - I| and |det R - 1| of a written rotation matrix
MAX_ANGLE = 2 * math.pi + 0.01  # rad: anything larger is degrees
MAX_LENGTH = 20.0   # m: anything larger is millimetres
PREFIX = "flange."
XYZ = tuple(PREFIX + k for k in ("x", "y", "z"))
ROT = tuple(PREFIX + k for k in ("rx", "ry", "rz"))
QUAT = tuple(PREFIX + k for k in ("qx", "qy", "qz", "qw"))
MATRIX = tuple(f"{PREFIX}m{i}{j}" for i in range(3) for j in range(4))
LAST_ROW = tuple(f"{PREFIX}m3{j}" for j in range(4))
ALL = XYZ + ROT + QUAT + MATRIX + LAST_ROW


def columns(kind: str) -> tuple[str, ...]:
    """The columns (set names) a flange pose of ``kind`` is read from."""
    return {"rotvec": XYZ + ROT, "rpy": XYZ + ROT, "quaternion": XYZ + QUAT,
            "matrix": MATRIX}[kind]


def infer(kind: str | None, present: set[str], path: str, line: int) -> str:
    """The kind given, or the one the columns name (``present``: set names that the
    table has or maps); roll-pitch-yaw cannot be told from a rotation vector by its
    columns, so ``rx, ry, rz`` read as a rotation vector unless ``rpy`` is given."""
    if kind is not None:
        if kind not in KINDS:
            raise DataError(f"--flange-orientation must be one of {', '.join(KINDS)}, not "
                            f"{kind!r}", path=path)
        return kind
    has = [k for k, cols in (("quaternion", QUAT), ("matrix", MATRIX), ("rotvec", ROT))
           if any(c in present for c in cols)]
    if len(has) > 1:
        raise DataError(f"the table has flange columns of several kinds ({', '.join(has)}): say "
                        "which to read with --flange-orientation rotvec|rpy|quaternion|matrix",
                        path=path, line=line)
    return has[0] if has else "rotvec"


def flange_poses(kind: str, values: np.ndarray, names: list[str], path: str, lines: list[int],
                 extra: np.ndarray | None = None) -> np.ndarray:
    """(N, 6) flange poses (x, y, z m; rotation vector rad) of the (N, len(columns(kind)))
    ``values`` (finite, checked before; ``names`` their foreign column names, ``lines``
    each row's file line). ``extra``: a matrix table's last-row cells (N, 4), if given."""
    def fail(i, j, message):
        raise DataError(message, path=path, line=lines[i], column=names[j])

    if kind == "matrix":
        m = values.reshape(-1, 3, 4)
        rot, pos = m[:, :, :3], m[:, :, 3]
        if extra is not None:
            off = np.abs(extra - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > RIGID_TOL
            if off.any():
                i = int(np.flatnonzero(off)[0])
                raise DataError(f"last row {' '.join(f'{v:g}' for v in extra[i])} of the 4x4 "
                                "flange transform is not 0 0 0 1 (row-major, base -> flange)",
                                path=path, line=lines[i], column=PREFIX + "m30")
        ortho = np.abs(np.swapaxes(rot, 1, 2) @ rot - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(rot)
        bad = (ortho > RIGID_TOL) | (np.abs(det - 1.0) > RIGID_TOL)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"the 4x4 flange transform is not rigid (|R^T R - I| = "
                            f"{ortho[i]:.3g}, det R = {det[i]:.6g}; row-major, rotation in "
                            f"m00..m22 within {RIGID_TOL:g}): a column-major matrix, scaled "
                            "or other columns?", path=path, line=lines[i], column=names[0])
        u, _, vt = np.linalg.svd(rot)  # the nearest rotation (the cells' round-off)
        rv = Rotation.from_matrix(u @ vt).as_rotvec()
        pos_names = [names[3], names[7], names[11]]
    else:
        pos = values[:, :3]
        pos_names = names[:3]
        if kind == "quaternion":
            q = values[:, 3:7]
            norm = np.linalg.norm(q, axis=1)
            bad = ~(np.abs(norm - 1.0) <= QUAT_TOL)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                what = "zero norm" if norm[i] == 0 else f"norm {norm[i]:.6g}, not 1 (within {QUAT_TOL:g})"
                fail(i, 3, f"flange quaternion ({', '.join(f'{v:g}' for v in q[i])}) has {what}: "
                           f"not a rotation (columns {', '.join(names[3:7])}, scalar last)")
            rv = Rotation.from_quat(q / norm[:, None]).as_rotvec()
        else:
            ang = values[:, 3:6]
            big = np.abs(ang) > MAX_ANGLE
            if kind == "rotvec" and not big.any():  # each within 2 pi, the angle beyond
                long = np.linalg.norm(ang, axis=1) > MAX_ANGLE
                big = long[:, None] & (np.abs(ang) == np.abs(ang).max(axis=1, keepdims=True))
            if big.any():
                i, j = (int(v[0]) for v in np.nonzero(big))
                fail(i, 3 + j, f"flange {kind} angle {float(ang[i, j])!r} looks like degrees "
                               f"({'a rotation vector' if kind == 'rotvec' else 'roll, pitch, yaw'} "
                               "in radians is at most 2 pi in magnitude)")
            rv = ang if kind == "rotvec" else Rotation.from_euler("xyz", ang).as_rotvec()
    big = np.abs(pos) > MAX_LENGTH
    if big.any():
        i, j = (int(v[0]) for v in np.nonzero(big))
        raise DataError(f"flange position {float(pos[i, j])!r} looks like millimetres (metres, at most "
                        f"{MAX_LENGTH:g})", path=path, line=lines[i], column=pos_names[j])
    # one rotation vector per rotation: the canonical one (norm at most pi)
    rv = Rotation.from_rotvec(rv).as_rotvec()
    return np.column_stack([pos, rv])
