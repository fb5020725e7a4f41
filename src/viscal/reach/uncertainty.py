"""How well a calibration knows where the hand goes: the posterior covariance of its
parameters propagated to the reached point.

A calibration (``viscal calibrate``) ends with the posterior covariance ``S`` (F, F) of
its F free parameters (SI units; recorded in the calibration history:
``viscal history show ID --json`` prints it as ``covariance: {names, matrix}``). At the
reached configuration ``q`` the model predicts the target at ``y(q, theta)`` in the eye
frame; with ``J = d y / d theta`` over those parameters (the model's analytic parameter
Jacobian), the predicted point's covariance is ``J S J^T`` (3, 3) m^2: where the real hand
may be, around the goal, when the robot reaches with this calibration. The measurement of
the goal itself (the head's noise on the object) is not in it. Parameters of the
covariance the model does not have (a session's own target mount, ``name@label``; a board
when reaching with a tool point) are left out and listed.
"""

from __future__ import annotations

import math

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.model import RobotModel


def point_covariance(model: RobotModel, q: np.ndarray, names: list[str], cov: np.ndarray,
                     target: int = 0, skip: tuple[str, ...] = ()) -> tuple[np.ndarray, list[str]]:
    """(the reached point's covariance (3, 3) m^2 in the eye frame, the covariance's names
    left out). ``q`` (J,) rad; ``names`` (F,) and ``cov`` (F, F) the posterior; ``skip``:
    name prefixes to leave out (e.g. ``fixture.`` for a tool point)."""
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (len(names), len(names)):
        raise ModelError(f"a covariance of {len(names)} names must be {len(names)} x "
                         f"{len(names)}, got {cov.shape}")
    keep = [k for k, n in enumerate(names) if n in model.index and not n.startswith(skip)]
    left = [n for k, n in enumerate(names) if k not in set(keep)]
    if not keep:
        return np.zeros((3, 3)), left
    sub = cov[np.ix_(keep, keep)]
    if not np.isfinite(sub).all():
        raise ModelError("the covariance has non-finite entries")
    wrt = np.array([model.index[names[k]] for k in keep])
    jac = model.predict(np.asarray(q, dtype=float)[None], jacobian=True, wrt=wrt,
                        target=target).d_params[0]
    return jac @ sub @ jac.T, left


def sigmas(c: np.ndarray) -> tuple[float, np.ndarray]:
    """(the predicted RMS distance of the hand from the goal, sqrt(trace), m; per-axis
    standard deviations (3,) m) of a point covariance (3, 3)."""
    d = np.sqrt(np.clip(np.diag(c), 0.0, None))
    return math.sqrt(max(float(np.trace(c)), 0.0)), d
