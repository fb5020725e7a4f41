"""Export a calibration set as a plain CSV table for other tools (the reverse of import-csv).

One header row and one row per valid sample (``all_samples``: every sample, with the
``valid`` and ``reason`` columns): the joint angles (rad) under the set's joint names,
``x, y, z`` (m, eye frame), the target orientation as ``orientation`` says -- ``quaternion``
(``qx, qy, qz, qw``, scalar last as easy_handeye and MoveIt write it, unit norm, ``qw >= 0``),
``rotvec`` (``rx, ry, rz``, rad, as the set stores it), ``rpy`` (``rx, ry, rz`` = roll,
pitch, yaw, rad: R = Rz(yaw) Ry(pitch) Rx(roll)) or ``none`` -- and the ``session`` label
when the set has one. ``mapping`` renames columns (set column -> output column, as
``--map`` does for import-csv), so ``import-csv --map`` with the same items and the same
``--orientation`` reads the table back. No comment lines: a foreign reader need not
understand them. Numbers are written with ``repr`` (exact float64).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.dataset import SESSION_COLUMN, CalibrationSet
from viscal.errors import DataError
from viscal.fileio import atomic_write_text

ORIENTATIONS = ("quaternion", "rotvec", "rpy", "none")
COLUMNS = {"quaternion": ("qx", "qy", "qz", "qw"), "rotvec": ("rx", "ry", "rz"),
           "rpy": ("rx", "ry", "rz"), "none": ()}


def quaternions(rotvecs: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) with w >= 0 of (N, 3) rotation vectors (rad)."""
    q = Rotation.from_rotvec(rotvecs).as_quat()
    return q * np.where(q[:, 3:4] < 0, -1.0, 1.0)


def orientation_columns(cs: CalibrationSet, orientation: str) -> dict[str, np.ndarray]:
    """The set's target orientations as output columns (name -> (N,) values); empty for
    ``none``. Refused when the set has no orientations (a point target) and one is asked."""
    if orientation not in ORIENTATIONS:
        raise DataError(f"orientation must be one of {', '.join(ORIENTATIONS)}, not "
                        f"{orientation!r}", path=cs.path)
    if orientation == "none":
        return {}
    rot = cs.rotations()
    if rot is None:
        raise DataError(f"the set has no target orientations (no rx, ry, rz columns): "
                        f"--orientation {orientation} cannot be written; use --orientation none",
                        path=cs.path)
    out = np.full((len(cs), len(COLUMNS[orientation])), np.nan)
    ok = np.isfinite(rot).all(axis=1)
    if orientation == "quaternion":
        out[ok] = quaternions(rot[ok])
    elif orientation == "rpy":
        out[ok] = Rotation.from_rotvec(rot[ok]).as_euler("xyz")
    else:
        out[ok] = rot[ok]
    return {k: out[:, m] for m, k in enumerate(COLUMNS[orientation])}


def export_text(cs: CalibrationSet, orientation: str | None = None,
                mapping: dict[str, str] | None = None, all_samples: bool = False) -> str:
    """The CSV text of :func:`export_csv` (see the module doc); ``orientation`` None:
    ``quaternion`` if the set has target orientations, else ``none``."""
    if orientation is None:
        orientation = "quaternion" if "rx" in cs.quality else "none"
    rows = np.arange(len(cs)) if all_samples else np.flatnonzero(cs.valid)
    if len(rows) == 0:
        raise DataError("the set has no valid sample to export (--all writes every sample)",
                        path=cs.path)
    columns: dict[str, list[str]] = {}
    for j, name in enumerate(cs.joint_names):
        columns[name] = [repr(float(v)) for v in cs.joints[rows, j]]
    for m, name in enumerate(("x", "y", "z")):
        columns[name] = [repr(float(v)) for v in cs.measured[rows, m]]
    for name, values in orientation_columns(cs, orientation).items():
        columns[name] = [repr(float(v)) for v in values[rows]]
    if cs.sessions is not None:
        columns[SESSION_COLUMN] = [str(cs.sessions[i]) for i in rows]
    if all_samples:
        columns["valid"] = ["1" if cs.valid[i] else "0" for i in rows]
        columns["reason"] = [cs.reason[i] for i in rows]
    mapping = dict(mapping or {})
    unknown = [k for k in mapping if k not in columns]
    if unknown:
        raise DataError(f"--map names {unknown}, which the export has no column for (its "
                        f"columns: {', '.join(columns)})", path=cs.path)
    header = [mapping.get(k, k) for k in columns]
    dup = next((h for k, h in enumerate(header) if h in header[:k]), None)
    if dup is not None or any(not h.strip() for h in header):
        raise DataError(f"--map gives two columns the name {dup!r}" if dup is not None
                        else "--map gives a column an empty name", path=cs.path)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(zip(*columns.values()))
    return buf.getvalue()


def export_csv(cs: CalibrationSet, path: str | Path, orientation: str | None = None,
               mapping: dict[str, str] | None = None, all_samples: bool = False) -> int:
    """Write ``cs`` as a plain CSV table to ``path`` (atomically); returns the row count."""
    text = export_text(cs, orientation, mapping, all_samples)
    atomic_write_text(path, text, DataError)
    return text.count("\n") - 1
