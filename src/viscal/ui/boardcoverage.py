"""Coverage of a board set for the live page: how far the views' rotations spread, and the
standard deviation of the mounts that the current views predict.

Rotation spread: the board's orientation in the camera frame of every valid view, as the
rotation vector of ``R_mean^T R_i`` (``R_mean`` the chordal mean), summarised per axis of
the camera frame as the standard deviation (rad) -- hand-eye needs rotations about at
least two non-parallel axes, and a small spread about one axis is the hint "add views
turned about x".

Predicted mount sigma: the linearised covariance ``(J^T W J)^-1`` of the free parameters
(groups ``groups``: the live page frees the camera mount alone, :data:`MOUNT` -- with
the joint offsets freed too, the last joint's offset and the mount's turn about its axis
trade, and the prior alone decides that direction) at the views' joint
angles, ``J`` the finite-difference Jacobian of the predicted board pose (position m and
rotation rad, camera frame), with the engine's priors on those parameters (joint offsets
5 deg, mounts 10 cm / 10 deg, :mod:`viscal.calibrate.priors`), ``W`` from an assumed per-view noise ``sigma`` (m, rad per
axis; default 1 mm and 0.2 deg, the board demo's). Reported: the root-sum-square of the
mount's translation (m) and rotation (rad) standard deviations.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

AXES = "xyz"
SIGMA = (1e-3, 0.2 * math.pi / 180)  # m, rad per axis: the board demo's view noise
MOUNT = ("camera",)                  # the live page's display: the hand-eye mount alone freed
SPREAD_HINT = 10 * math.pi / 180     # rad: a spread below this about an axis gets a hint


def rotation_spread(rotvecs: np.ndarray) -> np.ndarray:
    """(3,) standard deviation (rad) of the views' rotations about the camera's x, y, z."""
    rv = np.asarray(rotvecs, float).reshape(-1, 3)
    if len(rv) < 2:
        return np.zeros(3)
    R = Rotation.from_rotvec(rv)
    mean = R.mean()
    d = (R * mean.inv()).as_rotvec()  # rotations in the camera frame, about the mean
    return np.sqrt(np.mean(d ** 2, axis=0))


def _pose(model, q):
    p = model.predict(q, orientation=True)
    return p.points, p.rotations


def mount_sigma(model, q: np.ndarray, role: str = "camera", groups=("offsets", "camera"),
                sigma=SIGMA, step: float = 1e-6) -> dict:
    """Predicted standard deviations of the ``role`` mount's corrections at joint angles
    ``q`` (N, J) (see the module doc): ``translation`` m, ``rotation`` rad (None when
    the views cannot determine them), ``names``, and ``n_free``."""
    names = [i.name for i in model.infos if i.group in groups]
    mount = [n for n in names if n.split(".")[-1] in ("dx", "dy", "dz", "drx", "dry", "drz")
             and any(i.name == n and i.group == role for i in model.infos)]
    q = np.asarray(q, float).reshape(-1, len(model.joint_names))
    out = {"translation": None, "rotation": None, "n_free": len(names), "n_views": len(q),
           "assumed_sigma": list(sigma)}
    if len(q) == 0 or not mount:
        return out
    p0, r0 = _pose(model, q)
    cols = []
    for n in names:
        v = model.values.copy()
        v[model._idx(n)] += step
        p1, r1 = _pose(model.with_values(v), q)
        dp = (p1 - p0) / step
        dr = Rotation.from_matrix(np.einsum("nij,nkj->nik", r1, r0)).as_rotvec() / step
        cols.append(np.concatenate([dp / sigma[0], dr / sigma[1]], axis=1).ravel())
    J = np.stack(cols, axis=1)
    from viscal.calibrate.priors import prior_sigmas
    prior = prior_sigmas(model, [])[[model._idx(n) for n in names]]
    info = J.T @ J + np.diag(1.0 / np.square(prior))  # the engine's priors, as in its fit
    cov = np.linalg.inv(info)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    where = {n: k for k, n in enumerate(names)}
    t = [sd[where[n]] for n in mount if n.split(".")[-1] in ("dx", "dy", "dz")]
    r = [sd[where[n]] for n in mount if n.split(".")[-1] in ("drx", "dry", "drz")]
    out["translation"] = float(np.sqrt(np.sum(np.square(t))))
    out["rotation"] = float(np.sqrt(np.sum(np.square(r))))
    return out


def coverage(model, q: np.ndarray, rotvecs: np.ndarray, groups=("offsets", "camera")) -> dict:
    """The live page's coverage display (module doc) for the valid views' joints ``q``
    (N, J) and measured board rotation vectors (N, 3); ``hints``: what to add."""
    spread = rotation_spread(rotvecs)
    ms = mount_sigma(model, q, groups=groups)
    hints = []
    if len(q) < 3:
        hints.append(f"take at least 3 views ({len(q)} so far); 15 or more spread over the "
                     "workspace")
    else:
        for k in np.argsort(spread):
            if spread[k] < SPREAD_HINT:
                hints.append(f"add views turned about {AXES[k]} (spread "
                             f"{math.degrees(spread[k]):.1f} deg)")
        if ms["translation"] is not None and ms["translation"] > 1e-3:
            hints.append(f"the camera mount is predicted to {ms['translation'] * 1e3:.1f} mm: "
                         "add views from other positions and orientations")
    return {"n": int(len(q)), "spread": [float(v) for v in spread],
            "mount_sigma": ms, "hints": hints}
