"""Is the board the size it is declared to be? A check the robot's motion can answer.

A pose measured from a board whose squares are declared ``k`` times their real size is
``k`` times too far from the camera in every component of its position (the image is the
same; PnP scales the whole pose), while its orientation is unchanged. The robot's own
motion knows the metre, so the data determine ``k``: the measurement model
``P_meas = s P_true`` with ``u = log s`` as one extra parameter is fitted together with
the calibration's free parameters, from the calibration's solution (a few Gauss-Newton
steps of the augmented MAP problem, with the calibration's weights, inliers and priors),
and its posterior standard deviation comes with it.

The check never changes the calibration; it reports ``s`` (and, where the board file is
known, the square size the data say: ``declared / s``) and warns when the data disagree
with the declared size by more than ``WARN_SIGMA`` standard deviations *and* more than
``WARN_FRACTION`` -- a board printed at the wrong scale, or a board file for another
board. Units: dimensionless scale; m for sizes.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

WARN_SIGMA = 3.0
WARN_FRACTION = 0.01
ITERATIONS = 8


def _augmented(prob, x, u):
    """Residuals and Jacobian of ``prob``'s MAP problem at ``x`` with the measured
    positions divided by ``exp(u)``, with the column of ``u`` appended."""
    from viscal.calibrate.problem import Problem

    d = prob.data
    scaled = replace(d, measured=d.measured * math.exp(-u))
    p = Problem(prob.model, prob.layout, scaled, prob.mask, prob.noise)
    r, j = p.residuals(x), p.jacobian(x)
    idx = np.flatnonzero(prob.mask)
    col = np.zeros((len(idx), d.width))
    col[:, :3] = scaled.measured[idx]  # d(pred - m e^-u)/du = m e^-u
    if d.white is not None:
        col = np.einsum("nij,nj->ni", d.white[idx], col)
    c = np.zeros(len(r))
    c[:col.size] = col.ravel()
    return r, np.column_stack([j, c])


def check(prob, x) -> dict | None:
    """The board scale ``s`` the data determine, with its standard deviation, for the
    calibration ``x`` of problem ``prob`` (pose measurements only; None otherwise or when
    the problem has no noise level)."""
    if prob.data.rot is None or not len(x):
        return None
    u = 0.0
    xk = np.asarray(x, dtype=float).copy()
    for _ in range(ITERATIONS):
        r, j = _augmented(prob, xk, u)
        norms = np.linalg.norm(j, axis=0)
        norms = np.where(norms > 0, norms, 1.0)
        step = -np.linalg.lstsq(j / norms, r, rcond=1e-12)[0] / norms
        xk, u = xk + step[:-1], u + float(step[-1])
        if abs(step[-1]) < 1e-9:
            break
    r, j = _augmented(prob, xk, u)
    n_data = prob.n_data()
    dof = max(n_data - j.shape[1], 1)
    s2 = float(r[:n_data] @ r[:n_data]) / dof
    try:
        cov = np.linalg.pinv(j.T @ j) * s2
    except np.linalg.LinAlgError:
        return None
    su = math.sqrt(max(float(cov[-1, -1]), 0.0))
    s = math.exp(u)
    sigma = s * su
    warn = abs(s - 1.0) > WARN_SIGMA * sigma and abs(s - 1.0) > WARN_FRACTION
    return {"scale": s, "sigma": sigma, "warning": bool(warn)}


def lines(scale: dict | None, square: float | None = None) -> list[str]:
    """Text of the check (``square``: the board file's declared square or marker size, m)."""
    if scale is None:
        return []
    s, sig = scale["scale"], scale["sigma"]
    text = (f"Board scale: the measured positions are {s:.4f} ± {sig:.4f} times what the "
            f"robot's motion says")
    if square:
        text += (f": squares {square / s * 1000:.2f} ± {square * sig / s ** 2 * 1000:.2f} mm; "
                 f"declared {square * 1000:.4g} mm")
    out = [text]
    if scale["warning"]:
        out.append("  warning: the board is not the size its file declares (more than "
                   f"{WARN_SIGMA:g} sigma and {WARN_FRACTION:.0%} off): measure the printed "
                   "squares and fix the board file")
    return out
