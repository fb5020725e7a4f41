"""Which weighting a calibration uses, chosen by the error it predicts on held-out samples.

Candidates (``Options.weights``; :mod:`viscal.calibrate.noisemodel` defines them):

* ``covariance`` -- each sample by its own measured covariance (a PnP or BallFinder fit);
* ``covariance+floor`` -- its covariance plus a noise floor per residual kind estimated
  with the fit;
* ``floor`` -- the estimated floor alone (every sample alike, rotation against translation
  at the ratio the data show);
* ``none`` -- no measured covariance; rotations weighed against positions by the ratio of
  the first fit's robust residual spreads (viscal's behaviour before the floor existed).

``auto`` (the default) fits the first candidate that applies (``covariance+floor``, or
``floor`` without covariances), re-fits its solution lightly under each other one (same
parameters and inliers, a few solves), and keeps the first unless another predicts a
held-out error at least 5 % smaller (``MARGIN``), which it then fits fully. For pose measurements that error is the geometric mean of the
held-out translation RMS and rotation RMS (a scale-free product: no metre-per-radian
exchange rate is assumed), predicted by leave-one-out (up to 60 inliers, else 10 random
folds) with one Gauss-Newton step per fold from the full fit, evaluated with the nonlinear
model on the raw (unweighted) errors. So no weighting is kept that predicts clearly
(5 %) worse than another tried, the plain one (``floor``: all views alike) among them.
For point measurements ``auto`` keeps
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
# another weighting replaces the first (the most general noise model: the covariance
# plus a floor by maximum likelihood, which becomes the covariance alone when that is
# right) only when it predicts held-out samples clearly better: differences of a few per
# cent between predictions from a dozen views are noise (rendered single tags: 1 %)
MARGIN = 0.95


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
    # without covariances the floor alone is the plain weighting (all samples alike, the
    # rotation-to-translation ratio the data show), by maximum likelihood
    return ["covariance+floor", "floor", "covariance"] if has_cov else ["floor"]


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


def _light(prob, x, d, name: str):
    """Candidate ``name``'s fit from another candidate's solution (``prob``, ``x``): the
    same parameters and inliers, a few Levenberg-Marquardt solves with ``d``'s weighting
    (its floor re-estimated between them) -- enough to predict its held-out error."""
    from viscal.calibrate.engine import _noise
    from viscal.calibrate.problem import Problem, solve

    noise = prob.noise
    p = prob
    for _ in range(3):
        if name in ("floor", "covariance+floor"):
            r_pos, r_rot = all_residuals(prob.model, prob.layout, x, d)
            r = r_pos if r_rot is None else np.concatenate([r_pos, r_rot], axis=1)
            update_floor(d, r, prob.mask, len(x))
        p = Problem(prob.model, prob.layout, d, prob.mask, noise)
        x = solve(p, x, "lm", "linear", None)
        if noise is not None:
            noise = _noise(p, x)
            p = Problem(prob.model, prob.layout, d, prob.mask, noise)
    return p, x


def choose(data, weights: str, run, seed: int = 0):
    """Fit with the first candidate weighting (``run(data, start) -> CalibrationResult``,
    the result carrying its final problem and free vector as ``_fit``), predict every other
    candidate's held-out error from a light re-fit of that solution (:func:`_light`), and
    return the full fit of the one with the smallest prediction; its ``noise_model`` says
    what was chosen, the floor, and every candidate's prediction."""
    names = candidates(data, weights)
    first = configured(data, names[0])
    res = run(first, None)
    fit = getattr(res, "_fit", None)
    if len(names) == 1 or fit is None or res.sessions:
        pred = {}
        chosen, d = names[0], first
    else:
        pred = {names[0]: held_out(*fit, seed=seed)}
        for name in names[1:]:
            d = configured(data, name)
            pred[name] = held_out(*_light(*fit, d, name), seed=seed)
        scored = {k: v for k, v in pred.items() if v is not None}
        chosen = min(scored, key=lambda k: scored[k]["score"]) if scored else names[0]
        if (chosen != names[0] and names[0] in scored
                and scored[chosen]["score"] > MARGIN * scored[names[0]]["score"]):
            chosen = names[0]
        d = first
        if chosen != names[0]:
            d = configured(data, chosen)
            res = run(d, res.model.values)
    res.noise_model = {
        "weights": chosen, "asked": weights,
        "floor": d.floor.as_dict() if d.floor is not None else None,
        "candidates": {k: v for k, v in pred.items() if v is not None},
    }
    return res  # still carrying its ``_fit`` (the caller's checks use it, then drop it)
