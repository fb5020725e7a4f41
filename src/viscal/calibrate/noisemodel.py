"""The measurement noise of pose (and point) samples, estimated from the data.

A board's per-view PnP covariance describes only the corner noise of that one image: on
real robots the held-out errors are millimetres and tenths of a degree, 3-50 times larger
(`FIELD-NOTES.md`), because the robot's own pose error, the camera model and the board's
flatness add to every view. Weighting by the PnP covariance alone then trusts some views
hundreds of times more than others and puts rotation against translation at a ratio no
real data show. So the covariance is treated as a lower bound: each sample's covariance is

    S_i = c * C_i + F,      F = diag(sigma_t^2 I_3, sigma_r^2 I_3)

with ``C_i`` its own (PnP) covariance (``c`` = 1, or 0 for "floor only") and ``F`` an
additive *noise floor* per residual kind (translation in m, rotation in rad), estimated
with the fit by maximum likelihood (variance components): for fixed residuals ``r_i``,
``sum_i log det S_i + r_i^T S_i^-1 r_i`` is minimised over ``log sigma_t^2, log
sigma_r^2``. Residuals of a least-squares fit are smaller than the errors by the
parameters they absorbed, so they are scaled by ``sqrt(m / (m - p))`` first (m equations,
p free parameters), the usual degrees-of-freedom correction.

Which weighting to use -- the covariance alone, covariance plus floor, the floor alone --
is chosen by the predicted held-out error (:func:`held_out`, cross-validation inside the
training data) in :mod:`viscal.calibrate.weighting`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

WEIGHTS = ("auto", "covariance", "covariance+floor", "floor", "none")
MIN_SIGMA_T = 1e-6   # m: a floor below a micrometre is no floor
MIN_SIGMA_R = 1e-6   # rad


@dataclass
class Floor:
    """An additive noise floor: ``sigma`` (w,) standard deviations per residual component
    (m for the three position components, rad for the three rotation components of a pose).
    ``kinds`` says which components share one sigma (translation, rotation)."""

    sigma: np.ndarray

    @property
    def translation(self) -> float:
        return float(self.sigma[0])

    @property
    def rotation(self) -> float | None:
        return float(self.sigma[3]) if len(self.sigma) > 3 else None

    def as_dict(self) -> dict:
        out = {"translation_m": self.translation}
        if self.rotation is not None:
            out["rotation_rad"] = self.rotation
            out["m_per_rad"] = self.translation / max(self.rotation, 1e-12)
        return out


def combined(cov: np.ndarray | None, floor: Floor | None, n: int, width: int,
             use_cov: bool = True) -> np.ndarray | None:
    """The covariances (n, w, w) ``c C_i + F`` of the weighting, or None when there is
    neither a covariance used nor a floor."""
    if floor is None:
        return cov if (use_cov and cov is not None) else None
    f = np.diag(np.asarray(floor.sigma, dtype=float) ** 2)
    if use_cov and cov is not None:
        return cov[:, :width, :width] + f
    return np.broadcast_to(f, (n, width, width)).copy()


def _split(width: int) -> list[slice]:
    return [slice(0, 3)] if width == 3 else [slice(0, 3), slice(3, 6)]


def estimate(r: np.ndarray, cov: np.ndarray | None, n_params: int,
             start: Floor | None = None) -> Floor:
    """The maximum-likelihood noise floor of residuals ``r`` (n, w) -- position (m), then
    rotation (rad) -- given each sample's own covariance ``cov`` (n, w, w) or None
    (floor only: then in closed form, the RMS per kind), with the degrees-of-freedom
    correction for ``n_params`` fitted parameters."""
    r = np.asarray(r, dtype=float)
    n, w = r.shape
    m = n * w
    r = r * math.sqrt(m / max(m - n_params, 1.0))
    parts = _split(w)
    lows = np.array([MIN_SIGMA_T, MIN_SIGMA_R][:len(parts)])
    if cov is None:
        s = np.array([math.sqrt(float(np.mean(r[:, p] ** 2))) for p in parts])
        s = np.maximum(s, lows)
        return Floor(np.repeat(s, 3))
    cov = np.asarray(cov, dtype=float)[:, :w, :w]

    def nll(z):
        var = np.exp(z)
        s = cov + np.diag(np.repeat(var, 3))[None]
        sign, logdet = np.linalg.slogdet(s)
        if np.any(sign <= 0):
            return 1e300
        sol = np.linalg.solve(s, r[..., None])[..., 0]
        return float(np.sum(logdet) + np.sum(r * sol))

    if start is not None:
        z0 = np.log(np.maximum(start.sigma[[p.start for p in parts]], lows) ** 2)
    else:
        z0 = np.log(np.maximum([float(np.mean(r[:, p] ** 2)) for p in parts], lows ** 2))
    zlow = np.log(lows ** 2)
    best = minimize(lambda z: nll(np.maximum(z, zlow)), z0, method="Nelder-Mead",
                    options={"xatol": 1e-2, "fatol": 1e-4, "maxiter": 200})
    s = np.sqrt(np.exp(np.maximum(best.x, zlow)))
    return Floor(np.repeat(s, 3))


def changed(a: Floor | None, b: Floor | None, tol: float = 0.05) -> bool:
    """Whether two floors differ by more than ``tol`` (relative) in any sigma."""
    if a is None or b is None:
        return (a is None) != (b is None)
    return bool(np.any(np.abs(b.sigma / a.sigma - 1.0) > tol))
