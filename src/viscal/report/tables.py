"""Plain-text tables in the paper's layout: the model's (from :mod:`viscal.robots.tables`,
re-exported here) and the error summaries. Displays only: every API and file stays SI."""

from __future__ import annotations

import numpy as np

from viscal.robots.tables import (DH_ROWS, dh_columns, dh_table, group_summary,  # noqa: F401
                                  other_parameters, parameter_table, urdf_table)


def error_line(label: str, st: dict) -> str:
    """One line of distance-error statistics, in cm (the paper's unit)."""
    if not st or st.get("n", 0) == 0:
        return f"{label:<34} (no samples)"
    return (f"{label:<34} mean {st['mean'] * 100:6.2f} cm   median {st['median'] * 100:6.2f}   "
            f"rms {st['rms'] * 100:6.2f}   max {st['max'] * 100:6.2f}   (n = {st['n']})")


def rotation_line(label: str, st: dict) -> str:
    """One line of rotation-error statistics (angles, rad in ``st``) in degrees."""
    if not st or st.get("n", 0) == 0:
        return f"{label:<34} (no samples)"
    d = 180.0 / np.pi
    return (f"{label:<34} mean {st['mean'] * d:6.3f} deg  median {st['median'] * d:6.3f}  "
            f"rms {st['rms'] * d:6.3f}   max {st['max'] * d:6.3f}   (n = {st['n']})")
