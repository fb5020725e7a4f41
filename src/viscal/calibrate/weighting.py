"""Which weighting a calibration uses, chosen by the error it predicts on held-out samples.

Candidates (``Options.weights``; :mod:`viscal.calibrate.noisemodel` defines them):

* ``covariance`` -- each sample by its own measured covariance (a PnP or BallFinder fit);
* ``covariance+floor`` -- its covariance plus a noise floor per residual kind estimated
  with the fit;
* ``floor`` -- the estimated floor alone (every sample alike, rotation against translation
  at the ratio the data show);
* ``none`` -- no measured covariance; rotations weighed against positions by the ratio of
  the first fit's robust residual spreads (viscal's behaviour before the floor existed).

``auto`` (the default) fits each candidate that applies and keeps the one whose predicted
held-out error is smallest. For pose measurements that error is the geometric mean of the
held-out translation RMS and rotation RMS (a scale-free product: no metre-per-radian
exchange rate is assumed), predicted by leave-one-out (up to 60 inliers, else 10 random
folds) with one Gauss-Newton step per fold from the full fit, evaluated with the nonlinear
model on the raw (unweighted) errors. So no weighting can be chosen that predicts worse
than the others tried, the plain one among them. For point measurements ``auto`` keeps
the measured covariance when there is one (the stereo head's covariances model their
depth-dependent noise, `docs/calibration.md`), else ``none``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from viscal.calibrate import noisemodel
from viscal.calibrate.crossval import fit_parts, fold_fits
from viscal.calibrate.problem import all_residuals, whitening
from viscal.errors import CalibrationError

LOO_MAX = 60
FOLDS = 10


def candidates(data, weights: str) -> list[str]:
    """The weightings ``auto`` tries on ``data`` (or the one asked for)."""
    if weights not in noisemodel.WEIGHTS:
        raise CalibrationError(f"unknown weighting {weights!r} ({', '.join(noisemodel.WEIGHTS)})")
    has_cov = data.cov is not None
    if weights != "auto":
        if weights in ("covariance", "covariance+floor") and not has_cov:
            raise CalibrationError(f"--weights {weights} needs measurement covariances "
                                   "(the set's cov_* columns); the set has none")
        return [weights]
    if data.rot is None:
        return ["covariance" if has_cov else "none"]
    return ["covariance", "covariance+floor", "floor"] if has_cov else ["floor", "none"]


def configured(data, weights: str):
    """A copy of ``data`` set up for weighting ``weights`` before its first fit (a floor
    mode starts unweighted; the fit then estimates its floor)."""
    d = replace(data, weights=weights, floor=None, w_rot=data.w_rot)
    if weights == "covariance":
        d.white, d.s0 = whitening(d.cov)
    else:
        d.white, d.s0 = None, 1.0
    return d


def update_floor(data, r: np.ndarray, mask: np.ndarray, n_params: int) -> bool:
    """Re-estimate ``data``'s noise floor from residuals ``r`` (N, w) (raw: m, rad) of its
    inliers ``mask`` and re-weight it; True when the floor moved by more than 5 %."""
    use_cov = data.weights == "covariance+floor"
    fl = noisemodel.estimate(r[mask], data.cov[mask] if use_cov else None, n_params, data.floor)
    moved = noisemodel.changed(data.floor, fl)
    data.floor = fl
    data.white, data.s0 = whitening(noisemodel.combined(data.cov, fl, len(r), data.width, use_cov))
    return moved


def held_out(prob, x, seed: int = 0) -> dict | None:
    """Predicted held-out errors of fit ``x`` of ``prob``: translation and rotation RMS (m,
    rad) over its inliers, each left out in turn (or in one of 10 random folds)."""
    inl = np.flatnonzero(prob.mask)
    n = len(inl)
    if n < 4 or not len(x):
        return None
    k = n if n <= LOO_MAX else FOLDS
    folds = np.arange(n) if n <= LOO_MAX else np.random.default_rng(seed).permutation(n) % k
    data = prob.data
    pos = np.full((len(data.q), 3), np.nan)
    rot = np.full((len(data.q), 3), np.nan) if data.rot is not None else None
    for test, xf in fold_fits(prob, x, folds, k, inl, fit_parts(prob, x)):
        p, r = all_residuals(prob.model, prob.layout, xf, data.subset(test))
        pos[test] = p
        if rot is not None:
            rot[test] = r
    t = float(np.sqrt(np.nanmean(np.sum(pos[inl] ** 2, axis=1))))
    out = {"translation_rms": t, "folds": int(k)}
    if rot is not None:
        a = float(np.sqrt(np.nanmean(np.sum(rot[inl] ** 2, axis=1))))
        out["rotation_rms"] = a
        out["score"] = math.sqrt(t * a)
    else:
        out["score"] = t
    return out


def choose(data, weights: str, run, seed: int = 0):
    """Fit with each candidate weighting (``run(data) -> CalibrationResult``, the result
    carrying its final problem and free vector as ``_fit``) and return the result with the
    smallest predicted held-out error; its ``noise_model`` says what was chosen, the floor,
    and every candidate's prediction."""
    names = candidates(data, weights)
    results = []
    for name in names:
        d = configured(data, name) if (name != "covariance" or data.cov is not None) else data
        res = run(d)
        fit = getattr(res, "_fit", None)
        pred = held_out(*fit, seed=seed) if (fit is not None and len(names) > 1) else None
        results.append((name, res, d, pred))
    scored = [t for t in results if t[3] is not None]
    name, res, d, _ = min(scored, key=lambda t: t[3]["score"]) if scored else results[0]
    res.noise_model = {
        "weights": name, "asked": weights,
        "floor": d.floor.as_dict() if d.floor is not None else None,
        "candidates": {n: p for n, _, _, p in results if p is not None},
    }
    for _, r, _, _ in results:
        if r is not res and hasattr(r, "_fit"):
            del r._fit
    return res  # still carrying its ``_fit`` (the caller's checks use it, then drop it)
