"""Is the board the size it is declared to be? A check the robot's motion can answer.

A pose measured from a board whose squares are declared ``k`` times their real size is
``k`` times too far from the camera in every component of its position (the image is the
same; PnP scales the whole pose), while its orientation is unchanged. The robot's own
motion knows the metre, so the data determine ``k``: the measurement model
``P_meas = s P_true`` with ``u = log s`` as one extra parameter is fitted together with
the calibration's free parameters, from the calibration's solution (Levenberg-Marquardt on
the augmented MAP problem, with the calibration's weights, inliers and priors; its sigma
with a noise floor re-estimated at the scaled fit),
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


def _solve(prob, xk, u):
    """The augmented MAP problem solved for (x, u) from (``xk``, ``u``) by
    Levenberg-Marquardt with its analytic Jacobian."""
    from scipy.optimize import least_squares

    cache = {}

    def both(z):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _augmented(prob, z[:-1], float(z[-1]))
        return cache[key]

    z0 = np.append(np.asarray(xk, dtype=float), u)
    sol = least_squares(lambda z: both(z)[0], z0, jac=lambda z: both(z)[1], method="lm",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return sol.x[:-1], float(sol.x[-1])


def _refloored(prob, x, u):
    """``prob`` with its noise floor re-estimated at the scaled fit (a floor estimated
    under a wrong scale holds the scale's misfit and would inflate sigma)."""
    from viscal.calibrate.problem import Problem, all_residuals
    from viscal.calibrate.weighting import update_floor

    d = replace(prob.data)
    scaled = replace(d, measured=d.measured * math.exp(-u))
    r_pos, r_rot = all_residuals(prob.model, prob.layout, x, scaled)
    update_floor(d, np.concatenate([r_pos, r_rot], axis=1), prob.mask, len(x) + 1)
    return Problem(prob.model, prob.layout, d, prob.mask, prob.noise)


def check(prob, x) -> dict | None:
    """The board scale ``s`` the data determine, with its standard deviation, for the
    calibration ``x`` of problem ``prob`` (pose measurements only; None otherwise). The
    estimate uses the calibration's weights; with a floor weighting its sigma uses the floor
    re-estimated at the scaled fit."""
    if prob.data.rot is None or not len(x):
        return None
    xk, u = _solve(prob, np.asarray(x, dtype=float).copy(), 0.0)
    if prob.data.weights in ("floor", "covariance+floor"):
        prob = _refloored(prob, xk, u)  # sigma under the floor of the scaled fit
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
