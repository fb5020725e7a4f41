"""Predicted held-out error: k-fold cross-validation of a calibration, in milliseconds.

Two predictions. With *random folds* (rows dealt out at random), the error on new
configurations like the training ones -- what a robot meets in the workspace it was
calibrated in. With folds that hold out *regions of the workspace*: the inlier samples'
configurations are clustered (k-means in joint space, each joint scaled by its spread) into
``k`` groups (3 by default: each a third of the workspace the data cover) and each group
is held out in turn, so a sample never has a near-copy of itself in its training part. That predicts the error on configurations unlike the
training ones -- what a robot meets when it reaches somewhere new -- and is what exposes
a rich model that only fits the poses it was trained on. (Random rows would not: on
clustered data every held-out row has neighbours in training.) With per-session mounts,
folds are drawn within each session instead, so every session keeps samples for its own
mount.

Each fold is re-fitted by one Gauss-Newton step of the same MAP problem from the full
solution (exact for a linear problem, and within a few per cent of a full re-fit here:
see ``bench/README.md``); the held-out samples are then evaluated with the full nonlinear
model. Errors are distances in metres over the held-out inliers.
"""

from __future__ import annotations

import numpy as np
from scipy.cluster.vq import ClusterError, kmeans2

from viscal.calibrate.evaluate import stats
from viscal.calibrate.problem import Problem, all_residuals


def fold_labels(q: np.ndarray, sessions: np.ndarray, k: int, seed: int,
                per_session: bool) -> np.ndarray:
    """Fold index (0..k-1) of each sample: k-means clusters of the configurations, or,
    with per-session mounts, a random split within each session."""
    n = len(q)
    rng = np.random.default_rng(seed)
    if per_session:
        out = np.empty(n, dtype=int)
        for s in np.unique(sessions):
            idx = np.flatnonzero(sessions == s)
            out[idx] = rng.permutation(len(idx)) % k
        return out
    spread = q.std(axis=0)
    z = q / np.where(spread > 1e-9, spread, 1.0)
    # cluster the distinct configurations (a repeated one is one point, in one fold)
    uniq, back = np.unique(np.round(z, 6), axis=0, return_inverse=True)
    back = back.ravel()
    if len(uniq) <= k:
        return rng.permutation(len(uniq))[back] % k
    try:
        _, lab = kmeans2(uniq, k, seed=seed, minit="++", missing="raise")
    except ClusterError:  # an empty cluster: distinct configurations dealt out at random
        lab = rng.permutation(len(uniq)) % k
    return np.asarray(lab, dtype=int)[back]


def fold_fits(prob: Problem, x: np.ndarray, folds: np.ndarray, k: int, inl: np.ndarray,
              parts):
    """For each fold f of the inliers ``inl`` (``folds`` (len(inl),) in 0..k-1): the
    held-out sample indices and the free vector re-fitted without them (one Gauss-Newton
    step of the MAP problem from ``x``)."""
    rd, jd, rp, jp, norms = parts
    nx = len(x)
    for f in range(k):
        test = folds == f
        if not test.any() or test.all():
            continue
        jt = jd[~test].reshape(-1, nx) / norms
        rt = rd[~test].ravel()
        a = jt.T @ jt + (jp / norms).T @ (jp / norms)
        g = jt.T @ rt + (jp / norms).T @ rp
        step = -np.linalg.lstsq(a, g, rcond=1e-10)[0] / norms
        yield inl[test], x + step


def fit_parts(prob: Problem, x: np.ndarray):
    """The residual and Jacobian pieces :func:`fold_fits` needs, per inlier sample."""
    r, j = prob.residuals(x), prob.jacobian(x)
    n_data = prob.n_data()
    w = prob.data.width
    norms = np.linalg.norm(j, axis=0)
    return (r[:n_data].reshape(-1, w), j[:n_data].reshape(-1, w, len(x)), r[n_data:],
            j[n_data:], np.where(norms > 0, norms, 1.0))


def _held_out(prob: Problem, x: np.ndarray, folds: np.ndarray, k: int, inl: np.ndarray,
              parts) -> np.ndarray:
    """Predicted held-out distance (m) of every inlier, its fold left out in turn."""
    data = prob.data
    pred = np.full(len(data.q), np.nan)
    for test, xf in fold_fits(prob, x, folds, k, inl, parts):
        pos, _ = all_residuals(prob.model, prob.layout, xf, data.subset(test))
        pred[test] = np.linalg.norm(pos, axis=1)
    return pred


def _stats(pred: np.ndarray, k: int, method: str) -> dict | None:
    got = np.isfinite(pred)
    if not got.any():
        return None
    out = stats(pred[got])
    out.update({"folds": k, "method": method, "per_sample": pred})
    return out


def predict(prob: Problem, x: np.ndarray, k: int = 3, seed: int = 0,
            per_session: bool = False) -> dict | None:
    """Cross-validated held-out error of the fit ``x`` of ``prob`` (its inliers, priors and
    noise level): stats of the predicted held-out distances (m) with random folds (new
    configurations like the training ones), and under ``regions`` the same with
    workspace-region folds (configurations unlike the training ones: what complete mode
    chooses by); ``per_sample`` (N,) with NaN for samples not predicted (outliers)."""
    data, mask = prob.data, prob.mask
    inl = np.flatnonzero(mask)
    if len(inl) < 2 * k:
        return None
    parts = fit_parts(prob, x)
    rng = np.random.default_rng(seed)
    random_folds = rng.permutation(len(inl)) % k
    out = _stats(_held_out(prob, x, random_folds, k, inl, parts), k, "random folds")
    if out is None:
        return None
    region_folds = fold_labels(data.q[inl], data.session[inl], k, seed, per_session)
    out["regions"] = _stats(_held_out(prob, x, region_folds, k, inl, parts), k,
                            "per-session random folds" if per_session else
                            "k-means regions of the configurations")
    return out
