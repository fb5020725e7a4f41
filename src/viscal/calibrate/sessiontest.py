"""Held-out distances of a per-session calibration: a session seen in training keeps its
mount; a new one refits only its mount on its first samples. Above :mod:`.engine` (it
calibrates each new session's mount), beside :mod:`.sessions`, which plans the sessions'
parameters for the engine."""

from __future__ import annotations

import numpy as np

from viscal.errors import CalibrationError


REFIT_SAMPLES = 5  # samples of a session never seen in training used to refit its mount


def test_distances(result, q: np.ndarray, measured: np.ndarray, labels: np.ndarray | None,
                   n_refit: int = REFIT_SAMPLES,
                   target: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Held-out distances (m) of a per-session calibration ``result`` on samples ``q``,
    ``measured`` labelled ``labels``: a session seen in training uses its own mount; a new
    session refits only its mount (the per-session parameters, with their priors) on its
    first ``n_refit`` samples and is tested on the rest. Returns the distances, a mask of
    the samples tested, and per new session the number of samples its mount took."""
    from viscal.calibrate.engine import Options, calibrate
    from viscal.calibrate.selection import Selection
    model = result.model
    sessions = result.sessions or {}
    if target is None:
        target = np.zeros(len(q), dtype=int)
    tested = np.ones(len(q), dtype=bool)
    dist = np.full(len(q), np.nan)
    refits: dict[str, int] = {}
    if not sessions or labels is None:
        dist[:] = np.linalg.norm(model.predict(q, target=target).points - measured, axis=1)
        return dist, tested, refits
    names = sorted({n for m in sessions.values() for n in m}, key=model.names.index)
    for lab in dict.fromkeys(np.asarray(labels).tolist()):
        idx = np.flatnonzero(np.asarray(labels) == lab)
        if lab in sessions:
            vals = model.values.copy()
            for n, v in sessions[lab].items():
                vals[model.index[n]] = v
            pred = model.predict(q[idx], vals, target=target[idx]).points
            dist[idx] = np.linalg.norm(pred - measured[idx], axis=1)
            continue
        if len(idx) * 3 < len(names) or len(idx) <= n_refit:
            raise CalibrationError(f"new session {lab!r} has {len(idx)} samples: too few to "
                                   f"refit its mount on {n_refit} and test on the rest",
                                   column="session")
        fit_idx, test_idx = idx[:n_refit], idx[n_refit:]
        res = calibrate(model, q[fit_idx], measured[fit_idx], "custom", Selection(model, names),
                        Options(folds=0, reject=False), targets=target[fit_idx])
        tested[fit_idx] = False
        pred = res.model.predict(q[test_idx], target=target[test_idx]).points
        dist[test_idx] = np.linalg.norm(pred - measured[test_idx],
                                        axis=1)
        refits[lab] = n_refit
    return dist, tested, refits
