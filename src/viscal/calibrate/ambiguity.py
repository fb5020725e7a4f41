"""Single-marker pose ambiguity resolved by the robot's motion.

The four corners of one square marker have two PnP solutions (IPPE): the view's tilt and
its mirror image about the line of sight fit the corners about equally well, and the one
with the lower residual is often the wrong one (15 of 162 views of one real eye-to-hand
set). The board ingesters keep both: the set's ``x .. rz`` hold the lower-residual
solution, its quality columns ``alt_x .. alt_rz`` the other (NaN where there is none). The
robot's motion decides between them:

* **the reference.** Whatever the setup (eye-in-hand, eye-to-hand, a head camera
  watching the hand), the measured target rotation in the eye frame is
  ``R_i = X P_i Z``, ``P_i`` the rotation the model predicts for view ``i`` (its current
  kinematics and mounts) and ``X``, ``Z`` the constant rotation errors of the camera and
  target mounts. Over a pair of views ``R_i R_j^T = X (P_i P_j^T) X^T``: the rotation axis of
  the measured relative rotation is ``X`` times the predicted one's (the closed-form
  hand-eye AX = XB, rotation part, as in :mod:`viscal.calibrate.closedform`), so ``X`` is
  the rotation best aligning the angle-weighted axes of all pairs (Kabsch), and ``Z`` the
  mean of ``P_i^T X^T R_i``;
* **consensus.** Hypotheses ``(X, Z)`` from random quadruples of views (their
  lower-residual solutions) are scored by the median over all views of the smaller of
  the two solutions' angles from ``X P_i Z`` (least median: no threshold, and it
  survives up to half the views flipped); the best is refitted twice on its
  consistent views, each with its consistent solution;
* **the choice.** A solution is consistent when its angle from the reference is within
  ``max(K * sigma, FLOOR)``, ``sigma`` the per-axis standard deviation the chosen
  solutions' angles imply robustly (their median over 1.538, the median of a chi
  distribution of 3 degrees of freedom). A view with exactly one consistent solution
  takes it; a view with both is *ambiguous* (its two solutions are closer than the noise can tell apart); a
  view with neither, but one within twice the threshold and the other beyond, takes that
  one (a noisy view, left to the calibration's outlier rejection); any other view with
  neither is *flipped or wrong*. Ambiguous and flipped views are rejected, with the
  reason, and listed with the calibration's other rejected samples.

Only rotations decide: the two solutions' positions differ far less than their
orientations. The kinematics are taken as the model has them (like the closed form):
joint offsets far off widen ``sigma`` and so make more views ambiguous.
Units: rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

ALT = ("alt_x", "alt_y", "alt_z", "alt_rx", "alt_ry", "alt_rz")
K = 5.0                       # consistency threshold in robust standard deviations
FLOOR = math.radians(0.25)    # the smallest threshold (rad): below it noise is not Gaussian
CEILING = math.radians(10.0)  # the largest: beyond it the kinematics are not the robot's
LOOSE = 2.0                   # a view's nearer solution within LOOSE x threshold, the
                              #   other beyond: still decided (module doc)
MIN_VIEWS = 6                 # fewer views: no consensus, the set is left as it is
TRIALS = 300                  # random quadruples of the consensus
CHI3_MEDIAN = 1.5382          # median of |e| / sigma for e ~ N(0, sigma^2 I_3)


@dataclass
class Resolution:
    """Per view (the order given): ``choice`` 0 = the set's solution, 1 = the other, -1 =
    ambiguous, -2 = flipped or wrong; ``errors`` (N, 2) rad: each solution's angle from the
    reference (NaN where there is no other solution); ``threshold`` rad; ``reasons``
    the rejection text of views with a negative choice."""

    choice: np.ndarray
    errors: np.ndarray
    threshold: float
    reasons: dict[int, str] = field(default_factory=dict)


def _project(m: np.ndarray) -> np.ndarray:
    """The nearest rotations (..., 3, 3) to matrices ``m`` (the chordal mean of a sum)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    return u @ (np.eye(3) * np.stack([np.ones_like(d), np.ones_like(d), d], -1)[..., None, :]) @ vt


def _fit(meas: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X, Z) (T, 3, 3) of ``meas_i = X pred_i Z`` from T sets of M rotations (T, M, 3, 3)
    (module doc): X aligns the angle-weighted axes of every pair (Kabsch), Z is the
    chordal mean of ``pred_i^T X^T meas_i``."""
    t, m = meas.shape[:2]
    i, j = np.triu_indices(m, 1)
    rel = np.concatenate([meas[:, i] @ np.swapaxes(meas[:, j], -1, -2),
                          pred[:, i] @ np.swapaxes(pred[:, j], -1, -2)], axis=1)
    v = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(t, 2, len(i), 3)
    a, b = v[:, 0], v[:, 1]
    la, lb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    w = np.where((la > 1e-3) & (lb > 1e-3), np.minimum(la, lb), 0.0)  # small: no axis
    h = np.einsum("tp,tpi,tpj->tij", w, b / np.maximum(lb, 1e-12)[..., None],
                  a / np.maximum(la, 1e-12)[..., None])
    x = _project(np.swapaxes(h, -1, -2))  # argmin sum w |a - X b|^2
    z = _project(np.einsum("tmji,tkj,tmkl->til", pred, x, meas))
    return x, z


def _angles(x, z, pred, sols) -> np.ndarray:
    """(T, N, S) angles between ``X_t P_i Z_t`` and each solution (S of (N, 3, 3); NaN
    rows: none)."""
    ref = np.einsum("tij,njk,tkl->tnil", x, pred, z)
    out = []
    for r in sols:
        tr = np.einsum("tnij,nij->tn", ref, np.nan_to_num(r))
        ang = np.arccos(np.clip((tr - 1) / 2, -1, 1))
        out.append(np.where(np.isfinite(r).all(axis=(1, 2)), ang, np.nan))
    return np.stack(out, axis=-1)


def resolve(predicted: np.ndarray, rotvec: np.ndarray, alt_rotvec: np.ndarray,
            seed: int = 0) -> Resolution | None:
    """Choose per view between the measured rotation vectors ``rotvec`` (N, 3) and
    ``alt_rotvec`` (N, 3; NaN rows: no other solution) against the model's predicted
    rotations ``predicted`` (N, 3, 3), eye frame (module doc). None with fewer than
    :data:`MIN_VIEWS` views."""
    n = len(rotvec)
    if n < MIN_VIEWS:
        return None
    main = Rotation.from_rotvec(rotvec).as_matrix()
    has = np.isfinite(alt_rotvec).all(axis=1)
    alt = np.full((n, 3, 3), np.nan)
    if has.any():
        alt[has] = Rotation.from_rotvec(alt_rotvec[has]).as_matrix()
    sols = (main, alt)
    rng = np.random.default_rng(seed)
    picks = np.stack([rng.choice(n, 4, replace=False) for _ in range(TRIALS)])
    x, z = _fit(main[picks], predicted[picks])
    score = np.median(np.nanmin(_angles(x, z, predicted, sols), axis=2), axis=1)
    best = int(np.argmin(score))
    x, z = x[best:best + 1], z[best:best + 1]
    for _ in range(2):  # refit on the consistent views, each with its nearer solution
        err = _angles(x, z, predicted, sols)[0]
        near = np.where(np.nan_to_num(err[:, 1], nan=np.inf) < err[:, 0], 1, 0)
        e = err[np.arange(n), near]
        sigma = float(np.median(e)) / CHI3_MEDIAN
        keep = e <= min(max(K * sigma, FLOOR), CEILING)
        if keep.sum() < 4:
            break
        chosen = np.where(near[:, None, None] == 1, alt, main)
        x, z = _fit(chosen[keep][None], predicted[keep][None])
    err = _angles(x, z, predicted, sols)[0]
    near = np.where(np.nan_to_num(err[:, 1], nan=np.inf) < err[:, 0], 1, 0)
    sigma = float(np.median(err[np.arange(n), near])) / CHI3_MEDIAN
    thr = min(max(K * sigma, FLOOR), CEILING)
    ok = err <= thr  # NaN (no other solution) is never consistent
    choice = np.where(ok[:, 0] & ok[:, 1], -1, np.where(ok[:, 0], 0, np.where(ok[:, 1], 1, -2)))
    # neither within the threshold, but one within LOOSE times it and the other beyond:
    # a noisy view that still tells its solution (the calibration's outlier rejection
    # judges it like any other sample)
    loose = np.nan_to_num(err, nan=np.inf) <= LOOSE * thr
    choice = np.where((choice == -2) & (loose[:, 0] != loose[:, 1]), np.where(loose[:, 0], 0, 1),
                      choice)
    reasons = {}
    for i in np.flatnonzero(choice < 0):
        a = f"{math.degrees(err[i, 0]):.2f}"
        b = "none" if not has[i] else f"{math.degrees(err[i, 1]):.2f}"
        if choice[i] == -1:
            reasons[int(i)] = (f"ambiguous marker pose: both PnP solutions agree with the "
                               f"robot's motion ({a} and {b} deg from it, threshold "
                               f"{math.degrees(thr):.2f} deg)")
        else:
            reasons[int(i)] = (f"flipped marker pose: no PnP solution agrees with the "
                               f"robot's motion ({a} and {b} deg from it, threshold "
                               f"{math.degrees(thr):.2f} deg)")
    return Resolution(choice, err, thr, reasons)


def resolve_set(model, cs, seed: int = 0):
    """``(cs', rejected)``: the set with each valid view's solution chosen by the robot's
    motion (the other one swapped into ``alt_*``) and the ambiguous or flipped views made
    invalid with their reason; ``rejected`` lists those as ``(row, reason)``, like the
    calibration's rejected samples. A set without ``alt_*`` columns, a point target, a set
    of several targets or too few views: the set itself and ``[]``."""
    qual = cs.quality
    if not all(k in qual for k in ALT) or not model.fixture.oriented:
        return cs, []
    targets = getattr(cs, "targets", None)
    if targets is not None and any(t for t in targets):
        return cs, []  # several targets: each has its own mount, not handled here
    rot = cs.rotations()
    idx = np.flatnonzero(cs.valid)
    if rot is None or len(idx) < MIN_VIEWS:
        return cs, []
    alt = np.column_stack([qual[k] for k in ALT])
    if not np.isfinite(alt[idx]).all(axis=1).any():
        return cs, []
    predicted = model.predict(cs.joint_matrix(model.joint_names)[idx], orientation=True).rotations
    res = resolve(predicted, rot[idx], alt[idx, 3:], seed)
    if res is None:
        return cs, []
    out = cs.subset(np.arange(len(cs)))  # a copy
    out.quality = {k: np.array(v, dtype=float) for k, v in out.quality.items()}
    out.measured = out.measured.copy()
    out.valid = out.valid.copy()
    swap = idx[res.choice == 1]
    pose = np.column_stack([out.measured, *(out.quality[k] for k in ("rx", "ry", "rz"))])
    pose[swap], alt[swap] = alt[swap], pose[swap].copy()
    out.measured = pose[:, :3]
    for k, name in enumerate(("rx", "ry", "rz")):
        out.quality[name] = pose[:, 3 + k]
    for k, name in enumerate(ALT):
        out.quality[name] = alt[:, k]
    rejected = []
    for i, why in res.reasons.items():
        row = int(idx[i])
        out.valid[row] = False
        out.reason[row] = why
        rejected.append((row, why))
    return out, rejected
