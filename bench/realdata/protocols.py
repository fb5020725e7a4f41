"""The held-out protocols and the scores: every method is fitted on the training views of a
fold and predicts the target's pose in the camera at the held-out views from their robot
poses; the prediction is compared with the measured pose (translation, rotation) and, where
the detected corners are known, reprojected onto them.

* ``loo``: leave-one-out over all valid views (N folds of N - 1 training views).
* ``every4``: one split, the held-out views every 4th valid view (positions 3, 7, 11, ...
  among the valid views, counted from 0), the rest for training.

Scores of a method on a set: ``t_mm`` / ``r_deg`` the RMS over all held-out views of the
translation error (mm; of the board frame's origin, so it depends on where the frame has it:
compare methods within one run, whose frame is shared) and of the rotation angle (deg); ``px`` the RMS over all held-out
corners of their distance (px) to the projection of the board point at the predicted pose
(through the camera, distortion included); ``ms`` the mean wall time of one calibration;
``refused`` how many folds the method gave no answer in (a gate, a failed solver);
``n_test`` how many held-out views were predicted.
"""

from __future__ import annotations

import math
import time

import numpy as np

from common import corner_errors, pose_errors, rms
from opencv_methods import METHODS, Fit

PROTOCOLS = ("loo", "every4")


def folds(n: int, protocol: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) positions into the n valid views."""
    idx = np.arange(n)
    if protocol == "loo":
        return [(np.delete(idx, i), idx[i:i + 1]) for i in idx]
    if protocol == "every4":
        test = idx[3::4]
        return [(np.setdiff1d(idx, test), test)]
    raise ValueError(f"unknown protocol {protocol!r} (known: {', '.join(PROTOCOLS)})")


def score(pred: np.ndarray, meas: np.ndarray, corners, points, camera, times, refused) -> dict:
    ok = np.all(np.isfinite(pred.reshape(len(pred), -1)), axis=1)
    out = {"n_test": int(ok.sum()), "refused": int(refused), "ms": 1000 * float(np.mean(times)) if times else math.nan}
    if not ok.any():
        return {**out, "t_mm": math.nan, "r_deg": math.nan, "px": math.nan}
    dt, dr = pose_errors(pred[ok], meas[ok])
    px = corner_errors(pred[ok], [c for c, k in zip(corners, ok) if k],
                       [p for p, k in zip(points, ok) if k], camera)
    return {**out, "t_mm": 1000 * rms(dt), "r_deg": math.degrees(rms(dr)), "px": rms(px)}


def run_opencv(setup, flanges, meas, corners, points, camera, protocol, methods=METHODS) -> dict:
    """Scores of each OpenCV method (:mod:`opencv_methods`) on the valid views."""
    out = {}
    for m in methods:
        pred = np.full_like(meas, np.nan)
        times, refused = [], 0
        for train, test in folds(len(meas), protocol):
            t0 = time.perf_counter()
            try:
                fit = Fit(m, setup, flanges[train], meas[train])
            except Exception:  # noqa: BLE001 -- a method that fails is scored as refused
                refused += 1
                continue
            times.append(time.perf_counter() - t0)
            pred[test] = fit.predict(flanges[test])
        out[m] = score(pred, meas, corners, points, camera, times, refused)
    return out


def run_viscal(runner, rows, meas, corners, points, camera, protocol, free) -> dict:
    """Scores of viscal (``runner``: :class:`viscal_runner.Runner`) freeing ``free``; set
    rows ``rows`` are the valid views."""
    pred = np.full_like(meas, np.nan)
    times, refused, why = [], 0, []
    for train, test in folds(len(meas), protocol):
        res, dt, text = runner.calibrate(rows[train], free)
        times.append(dt)
        if res is None:
            refused += 1
            why.append(text)
            continue
        pred[test] = runner.predict(res, rows[test])
    out = score(pred, meas, corners, points, camera, times, refused)
    if why:
        out["why"] = why[0]
    return out


def gmean(values) -> float:
    a = np.asarray([v for v in values if np.isfinite(v) and v > 0], float)
    return float(np.exp(np.mean(np.log(a)))) if a.size else math.nan
