"""Import a foreign CSV table (e.g. another tool's eye-hand data) as a calibration set.

Columns map to the set's columns by ``mapping`` (set column -> foreign column, e.g.
``x=x1``); columns already named like the model's joints, or ``x, y, z`` (m), ``rx, ry,
rz`` (rotation vector or roll-pitch-yaw, rad) and ``qx, qy, qz, qw`` (a quaternion, scalar
last, as easy_handeye and MoveIt write it) of a pose target, map themselves. The
orientation is read as ``orientation`` says (:data:`ORIENTATIONS`); without it
(``None``), from the columns the table has: a quaternion if it has (or maps) ``qx, qy,
qz, qw``, a rotation vector if ``rx, ry, rz``, none if neither -- a table with both is
refused, so an orientation is never silently dropped or chosen. Session labels come from
``session`` (one label for every row) or from a foreign column mapped with
``session=COLUMN`` (never by name alone). A trailing comma on every line (an empty last
column) is tolerated. Every number and label is checked; a bad cell is reported with its
file, line and column. Refused: duplicate or empty column names, missing columns (all
listed at once), a partial orientation, an orientation angle beyond 2 pi rad (degrees), a
quaternion of zero norm or more than :data:`QUAT_TOL` from unit norm, a file with a
header and no rows, one foreign column feeding two set columns (``--map x=y`` while the
table also has a ``y`` that maps itself: map ``y`` elsewhere, or swap with ``x=y,y=x``).
Quaternions are normalised; q and -q are the same rotation.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.dataset import SESSION_COLUMN, CalibrationSet, check_session_label
from viscal.errors import DataError
from viscal.kinematics.model import RobotModel

POSE = ("rx", "ry", "rz")
QUAT = ("qx", "qy", "qz", "qw")
ORIENTATIONS = ("rotvec", "rpy", "quaternion", "none")
# |norm - 1| a written unit quaternion may have: 4 printed decimals give < 1e-4, so 1 %
# is never round-off -- a quaternion that far off is other columns (or a scaled one)
QUAT_TOL = 0.01
MAX_ANGLE = 2 * math.pi + 0.01  # rad, as for joint angles: anything larger is degrees


def column_text(table: np.ndarray, i: int, j: int) -> str:
    return repr(str(table[i, j]).strip())


def parse_mapping(text: str | None) -> dict[str, str]:
    """``"x=x1,y=y1"`` -> {"x": "x1", "y": "y1"}."""
    out = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        if "=" not in item:
            raise DataError(f"--map item {item!r} is not COLUMN=FOREIGN_COLUMN")
        k, v = (s.strip() for s in item.split("=", 1))
        out[k] = v
    return out


def import_csv(path: str | Path, model: RobotModel, mapping: dict[str, str] | None = None,
               robot: str | None = None, orientation: str | None = None,
               session: str | None = None,
               flange_orientation: str | None = None) -> CalibrationSet:
    """The foreign table at ``path`` as a calibration set for ``model``.

    ``orientation`` says what the foreign orientation columns hold: ``rotvec`` (rx, ry, rz:
    a rotation vector, rad), ``rpy`` (rx, ry, rz: roll, pitch, yaw, rad: R = Rz(yaw)
    Ry(pitch) Rx(roll), as URDF and FIGAROH write them), ``quaternion`` (qx, qy, qz, qw),
    ``none`` (position only, orientation columns ignored), or ``None``: from the columns
    (see the module doc); the set always stores rotation vectors. ``session``
    labels every row (e.g. the day the table was recorded); ``mapping["session"]`` takes
    each row's label from a foreign column instead. For a pose-only model the flange
    pose is read as ``flange_orientation`` says (:mod:`viscal.capture.flangecsv`)."""
    from viscal.capture import flangecsv
    if orientation is not None and orientation not in ORIENTATIONS:
        raise DataError(f"orientation must be one of {', '.join(ORIENTATIONS)}, not "
                        f"{orientation!r}")
    path = str(path)
    if session is not None:
        if SESSION_COLUMN in (mapping or {}):
            raise DataError("give either a session label or --map session=COLUMN, not both",
                            path=path)
        check_session_label(session, "--session", path)
    import io

    from viscal.fileio import read_input
    raw = read_input(path, DataError, "table")
    try:
        rows = list(csv.reader(io.StringIO(raw.decode("utf-8-sig"), newline="")))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"not a readable CSV file: {exc}", path=path) from None
    lines = [i + 1 for i, r in enumerate(rows) if r and not r[0].lstrip().startswith("#")]
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise DataError("empty file", path=path)
    header = [h.strip() for h in rows[0]]
    if header and header[-1] == "":
        header = header[:-1]
    for k, h in enumerate(header):
        if not h:
            raise DataError(f"column {k + 1} has no name", path=path, line=lines[0])
        if h in header[:k]:
            raise DataError("duplicate column name", path=path, line=lines[0], column=h)
    where = {h: k for k, h in enumerate(header)}
    mapping = dict(mapping or {})
    pose_only = getattr(model, "pose_only", False)
    own = flangecsv.ALL if pose_only else model.joint_names
    unknown = [k for k in mapping
               if k not in (*own, "x", "y", "z", *POSE, *QUAT, SESSION_COLUMN)]
    if unknown:
        raise DataError(f"--map names {unknown}, which are neither "
                        + ("flange columns (flange.x .. flange.rz, flange.qx .. flange.qw, "
                           "flange.m00 .. flange.m33)" if pose_only else f"joints of {model.name!r}")
                        + " nor x, y, z, rx, ry, rz, qx, qy, qz, qw, session", path=path)
    if flange_orientation is not None and not pose_only:
        raise DataError(f"--flange-orientation is for pose-only models (viscal model from-poses); "
                        f"{model.name!r} has joint angles", path=path)
    kind = _orientation(orientation, mapping, where, path, lines[0])
    joint_cols = list(model.joint_names)
    flange_kind = None
    if pose_only:
        present = {k for k in flangecsv.ALL if mapping.get(k, k) in where}
        flange_kind = flangecsv.infer(flange_orientation, present, path, lines[0])
        joint_cols = list(flangecsv.columns(flange_kind))
        if flange_kind == "matrix" and present & set(flangecsv.LAST_ROW):
            joint_cols += list(flangecsv.LAST_ROW)
    wanted = [*joint_cols, "x", "y", "z"]
    rot_cols = QUAT if kind == "quaternion" else POSE if kind in ("rotvec", "rpy") else ()
    wanted += list(rot_cols)
    missing = [(name, mapping.get(name, name)) for name in wanted
               if mapping.get(name, name) not in where]
    if SESSION_COLUMN in mapping and mapping[SESSION_COLUMN] not in where:
        missing.append((SESSION_COLUMN, mapping[SESSION_COLUMN]))
    if missing:
        shown = ", ".join(f"{src!r}" + (f" (for {name})" if src != name else "")
                          for name, src in missing)
        why = f" ({kind} orientation)" if rot_cols and any(n in rot_cols for n, _ in missing) else ""
        if flange_kind is not None and any(n in joint_cols for n, _ in missing):
            why += f" (flange pose as {flange_kind}; --flange-orientation rotvec|rpy|quaternion|matrix)"
        raise DataError(f"missing column{'s' if len(missing) > 1 else ''} {shown}{why} (map "
                        "with --map NAME=COLUMN)", path=path, line=lines[0],
                        column=missing[0][1])
    cols = {name: where[mapping.get(name, name)] for name in wanted}
    fed = {}  # one foreign column feeds one set column: --map x=y must not feed y to both
    for name in [*wanted, *([SESSION_COLUMN] if SESSION_COLUMN in mapping else [])]:
        src = mapping.get(name, name)
        if src in fed:
            first = fed[src]
            fix = (f"map {src} elsewhere too (--map {src}=COLUMN)" if src in (first, name)
                   else "map one of them to another column")
            raise DataError(f"column {src!r} would feed both {first} and {name}: {fix}",
                            path=path, line=lines[0], column=src)
        fed[src] = name
    body = []
    for i, row in enumerate(rows[1:]):
        cells = row[:len(header)] if len(row) > len(header) and not any(c.strip() for c in row[len(header):]) else row
        if len(cells) != len(header):
            raise DataError(f"{len(cells)} fields, the header has {len(header)}", path=path,
                            line=lines[i + 1])
        body.append(cells)
    if not body:
        raise DataError("no data rows (only a header)", path=path, line=lines[0])
    table = np.array(body, dtype=object).reshape(len(body), len(header))
    data = np.empty((len(body), len(wanted)))
    for j, name in enumerate(wanted):
        column = table[:, cols[name]]
        try:
            data[:, j] = np.char.strip(column.astype(str)).astype(float)
        except ValueError:  # find the bad cell only when the column does not convert
            for i, text in enumerate(column):
                try:
                    float(text)
                except ValueError:
                    raise DataError(f"{text.strip()!r} is not a number", path=path,
                                    line=lines[i + 1], column=header[cols[name]]) from None
        bad = ~np.isfinite(data[:, j])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"value {column[i].strip()!r} is not finite", path=path,
                            line=lines[i + 1], column=header[cols[name]])
    nj = len(joint_cols)
    joints = data[:, :nj]
    if flange_kind is not None:
        n_pose = len(flangecsv.columns(flange_kind))
        joints = flangecsv.flange_poses(
            flange_kind, data[:, :n_pose], [header[cols[k]] for k in joint_cols[:n_pose]], path,
            lines[1:], data[:, n_pose:nj] if nj > n_pose else None)
    quality = None
    if kind == "quaternion":
        rot = _quaternion_rotvecs(data[:, nj + 3:nj + 7], [header[cols[k]] for k in QUAT],
                                  path, lines)
        quality = {k: rot[:, m] for m, k in enumerate(POSE)}
    elif rot_cols:
        rot = data[:, nj + 3:nj + 6]
        big = np.abs(rot) > MAX_ANGLE
        if big.any():
            i, m = (int(v[0]) for v in np.nonzero(big))
            raise DataError(f"orientation {column_text(table, i, cols[POSE[m]])} looks like "
                            f"degrees ({kind} angles are in radians, at most "
                            "2 pi in magnitude)", path=path, line=lines[i + 1],
                            column=header[cols[POSE[m]]])
        if kind == "rpy":
            rot = Rotation.from_euler("xyz", rot).as_rotvec()
        quality = {k: rot[:, m] for m, k in enumerate(POSE)}
    sessions = session
    if SESSION_COLUMN in mapping:
        sessions = _labels(table, header, where, mapping[SESSION_COLUMN], path, lines)
    try:
        return CalibrationSet.from_arrays(
            model.joint_names, joints, data[:, nj:nj + 3], quality=quality,
            source=[f"{Path(path).name}:{lines[i + 1]}" for i in range(len(data))],
            meta={"robot": robot or model.name, "imported-from": Path(path).name,
                  **({"imported-orientation": kind} if rot_cols else {}),
                  **({"imported-flange": flange_kind} if flange_kind else {})},
            sessions=sessions)
    except DataError as exc:
        raise DataError(exc.detail, path=path, column=exc.column) from None


def _labels(table, header, where, column: str, path: str, lines) -> list[str]:
    """Each row's session label from the foreign ``column`` (trimmed), checked with the
    file line of the first bad one."""
    if column not in where:
        raise DataError(f"missing column {column!r} for 'session'", path=path, line=lines[0],
                        column=column)
    labels = [str(c).strip() for c in table[:, where[column]]]
    for i, label in enumerate(labels):
        try:
            check_session_label(label, "session label", path)
        except DataError as exc:
            raise DataError(exc.detail, path=path, line=lines[i + 1], column=column) from None
    return labels


def _orientation(orientation: str | None, mapping: dict[str, str], where: dict[str, int],
                 path: str, line: int) -> str:
    """What the table's orientation is: the given ``orientation``, or (None) from the
    columns it has or maps -- ``quaternion`` (any of qx, qy, qz, qw), ``rotvec`` (any of
    rx, ry, rz), ``none``; both kinds at once is refused (say which with --orientation)."""
    has_q = any(k in mapping for k in QUAT) or any(k in where for k in QUAT)
    has_r = any(k in mapping for k in POSE) or any(k in where for k in POSE)
    if orientation is not None:
        mapped = [k for k in mapping if k in QUAT + POSE]
        wrong = [k for k in mapped if (k in QUAT) != (orientation == "quaternion")]
        if wrong and orientation != "none":
            raise DataError(f"--map {wrong[0]}=... does not go with --orientation {orientation} "
                            f"({'qx, qy, qz, qw' if orientation != 'quaternion' else 'rx, ry, rz'} "
                            "columns are for another kind)", path=path)
        return orientation
    if has_q and has_r:
        raise DataError("the table has both quaternion (qx, qy, qz, qw) and rx, ry, rz "
                        "columns: say which to read with --orientation quaternion|rotvec|rpy "
                        "(or none)", path=path, line=line)
    return "quaternion" if has_q else "rotvec" if has_r else "none"


def _quaternion_rotvecs(q: np.ndarray, names: list[str], path: str, lines) -> np.ndarray:
    """(N, 3) rotation vectors (rad) of (N, 4) quaternions (x, y, z, w; finite, checked
    before): refused when the norm is zero or more than QUAT_TOL from 1, naming the
    file, line and the quaternion's columns; normalised; q and -q give the same rotation."""
    norm = np.linalg.norm(q, axis=1)
    bad = ~(np.abs(norm - 1.0) <= QUAT_TOL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        cells = ", ".join(f"{v:g}" for v in q[i])
        what = "zero norm" if norm[i] == 0 else f"norm {norm[i]:.6g}, not 1 (within {QUAT_TOL:g})"
        raise DataError(f"quaternion ({cells}) has {what}: not a rotation (columns "
                        f"{', '.join(names)})", path=path, line=lines[i + 1], column=names[0])
    return Rotation.from_quat(q / norm[:, None]).as_rotvec()
