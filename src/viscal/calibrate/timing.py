"""The camera-to-joints time offset in a calibration: which sets can see it, when it is
free, and why it is held otherwise.

The parameter ``time.offset`` (s, group ``time``; :mod:`viscal.kinematics.timing`) moves a
sample's prediction by its joint velocities ``dq`` (rad/s) times the offset, so only
samples taken in motion determine it. A set carries the velocities at each sample's stamp
in quality columns ``dq_<joint>`` (rad/s; docs/calibration-set.md). Then

* ``daily`` and ``full`` estimate the offset with their own parameters (unless the
  selection holds it: ``--fixed time``);
* ``complete`` considers it in every rung of its ladder;
* ``custom`` frees it when asked (``--free offsets,time``).

Without velocities (a still set, or all ``dq`` zero) ``daily`` and ``full`` leave the
offset out altogether; ``complete`` and ``custom`` hold it at its prior value and name it
with :func:`reason`.
"""

from __future__ import annotations

import numpy as np

from viscal.errors import DataError
from viscal.kinematics.timing import NAME

PREFIX = "dq_"
STILL = 1e-9  # rad/s: a set whose every |dq| is below this does not move


def set_velocities(cs, joint_names: list[str]) -> np.ndarray | None:
    """Joint velocities (N, J) rad/s of a calibration set, from its ``dq_<joint>`` quality
    columns in ``joint_names`` order; None when it has none. A set with some of them must
    have all (a missing column is a DataError naming it); NaN in a valid sample is one too
    (invalid samples' NaN stay: calibration does not use them)."""
    cols = [PREFIX + j for j in joint_names]
    have = [c for c in cols if c in cs.quality]
    if not have:
        return None
    missing = [c for c in cols if c not in cs.quality]
    if missing:
        raise DataError(f"the set gives joint velocities for some joints but not "
                        f"{', '.join(missing)} (give all or none)", path=cs.path,
                        column=missing[0])
    dq = np.column_stack([cs.quality[c] for c in cols]).astype(float)
    bad = ~np.isfinite(dq) & cs.valid[:, None]
    if bad.any():
        i, j = np.argwhere(bad)[0]
        line = None if cs.lines is None else int(cs.lines[i])
        raise DataError("joint velocity is not a number in a valid sample", path=cs.path,
                        line=line, column=cols[j])
    return dq


def moving(dq: np.ndarray | None) -> bool:
    """Do velocities ``dq`` (N, J) rad/s say that any sample was taken in motion?"""
    return dq is not None and bool(np.any(np.abs(dq) > STILL))


def reason(dq: np.ndarray | None) -> str:
    """Why the offset is held on samples with velocities ``dq``."""
    if dq is None:
        return ("not identifiable: the set has no joint velocities (dq_* columns), so no "
                "sample was taken in motion; held at its prior value")
    return ("not identifiable: every sample was taken still (all dq_* zero); held at its "
            "prior value")


def with_offset(model, sel, mode: str, dq: np.ndarray | None):
    """The selection a calibration of ``mode`` uses on samples with velocities ``dq``:
    ``sel`` with ``time.offset`` added (daily and full on samples in motion; complete
    always, so that still data name it held) unless ``sel`` holds it (``fixed``)."""
    from viscal.calibrate.selection import Selection
    if NAME in sel.free or NAME in getattr(sel, "fixed", ()) or NAME not in model.index:
        return sel
    if mode == "complete" or (mode in ("daily", "full") and moving(dq)):
        return Selection(model, [*sel.free, NAME], list(sel.ties), fixed=sel.fixed)
    return sel
