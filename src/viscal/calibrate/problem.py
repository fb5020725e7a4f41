"""The least-squares problem of a calibration and its solvers.

Per sample the residual is the predicted minus the measured target position (3, m) and,
for pose measurements, the eye-frame rotation residual ``log(R_pred R_meas^T)`` times a
weight ``w_rot`` (m per rad) that puts it on the position scale. Each free parameter with
a finite prior standard deviation ``sigma`` adds the prior residual
``s (x - x0) / sigma``, ``s`` (m) being the measurement noise: the sum of squares is then
``s^2`` times the negative log posterior, and its minimum the maximum a posteriori
estimate.

When the measurements carry their own covariance ``C_i`` (a BallFinder fit, a board's PnP),
each sample's residual is whitened instead: ``s0 L_i^-1 r_i`` with ``C_i = L_i L_i^T`` and
``s0`` (m) the median position standard deviation of the set, so a sample counts by its
own uncertainty (stereo depth error grows with z^2) and the residuals keep the scale of
metres; the fitted noise ``s`` is then ``s0`` times how far the stated covariances are off.

Samples may belong to *sessions* that each carry their own copy of some mount
parameters (the fixture re-grasped); the :class:`Layout` maps the free vector ``x`` to
one full parameter vector per session.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize
from scipy.spatial.transform import Rotation

from viscal.kinematics.elements import ANGLE
from viscal.kinematics.model import RobotModel

MAD_TO_SIGMA = 1.4826
NOISE_FLOOR = 1e-4  # m; below this a residual spread is numerical, not measurement noise


@dataclass
class Data:
    """Measurements: configurations (N, J) rad, target positions (N, 3) m and, for pose
    measurements, target rotations (N, 3, 3) with the weight ``w_rot`` (m per rad) that
    puts rotation residuals on the scale of position residuals (sigma_pos / sigma_rot);
    ``session`` (N,) the session index of each sample (all 0 without sessions); ``target``
    (N,) the index of the target each sample measures (several arms); ``white``
    (N, w, w) each sample's whitening matrix (:func:`whitening`) when the measurements
    carry covariances, which then replace ``w_rot``."""

    q: np.ndarray
    measured: np.ndarray
    rot: np.ndarray | None = None
    w_rot: float = 0.0
    session: np.ndarray | None = None
    white: np.ndarray | None = None
    s0: float = 1.0  # m, the scale of ``white``
    target: np.ndarray | None = None  # (N,) each sample's target index (None: all the primary)
    # the noise model (viscal.calibrate.noisemodel): each sample's own covariance (N, w, w)
    # as measured, the weighting in use, and the noise floor estimated with the fit
    cov: np.ndarray | None = None
    weights: str = "covariance"
    floor: object | None = None
    dq: np.ndarray | None = None  # (N, J) rad/s joint velocities (samples in motion), or None

    def __post_init__(self):
        if self.session is None:
            self.session = np.zeros(len(self.q), dtype=int)

    @property
    def width(self) -> int:
        return 3 if self.rot is None else 6

    def subset(self, idx: np.ndarray) -> "Data":
        return Data(self.q[idx], self.measured[idx], None if self.rot is None else self.rot[idx],
                    self.w_rot, self.session[idx],
                    None if self.white is None else self.white[idx], self.s0,
                    None if self.target is None else self.target[idx],
                    None if self.cov is None else self.cov[idx], self.weights, self.floor,
                    None if self.dq is None else self.dq[idx])

    def targets(self, idx: np.ndarray) -> np.ndarray | None:
        """The target indices of samples ``idx`` (None: every sample the primary's)."""
        return None if self.target is None else self.target[idx]

    def whitened(self, r_pos: np.ndarray, r_rot: np.ndarray | None) -> np.ndarray:
        """Residuals (N, w) in units of each sample's own standard deviation, ``L^-1 r``:
        their norm is the Mahalanobis distance ``sqrt(r^T C^-1 r)`` (requires ``white``)."""
        r = r_pos if r_rot is None else np.concatenate([r_pos, r_rot], axis=1)
        return np.einsum("nij,nj->ni", self.white, r) / self.s0


def whitening(cov: np.ndarray) -> tuple[np.ndarray, float]:
    """Whitening matrices (N, w, w) ``s0 L^-1`` of measurement covariances ``cov`` (N, w, w)
    (position block first, m^2; then rotation, rad^2), and ``s0`` (m), the median position
    standard deviation ``sqrt(trace(C_pos) / 3)``: ``s0 L^-1 r`` has covariance ``s0^2 I``."""
    cov = np.asarray(cov, dtype=float)
    s0 = float(np.median(np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2) / 3.0)))
    low = np.linalg.cholesky(cov)
    eye = np.broadcast_to(np.eye(cov.shape[1]), cov.shape)
    return s0 * np.linalg.solve(low, eye), s0


@dataclass
class Layout:
    """How the free vector ``x`` (F,) becomes each session's parameter vector:
    ``p_s = base + M_s x`` on the rows the matrices move. ``names`` labels the columns of
    ``x``; ``prior`` (F,) is their prior mean and ``sigma`` (F,) their prior standard
    deviation (inf: no prior)."""

    names: list[str]
    matrices: list[np.ndarray]  # one (P, F) per session
    base: np.ndarray
    prior: np.ndarray
    sigma: np.ndarray
    sigma_generic: np.ndarray  # (F,) default prior sigma: the scale of generic perturbations
    model_sigma: np.ndarray  # (P,) prior sigma of every model parameter
    moving: list[np.ndarray] = field(init=False)

    def __post_init__(self):
        self.moving = [np.flatnonzero(m.any(axis=1)) for m in self.matrices]

    def __len__(self) -> int:
        return len(self.names)

    def restrict(self, keep) -> "Layout":
        """The layout with only the columns ``keep`` (indices) free; the others stay at
        their base values (and their tied followers with them)."""
        k = np.asarray(keep, dtype=int)
        return Layout([self.names[i] for i in k], [m[:, k] for m in self.matrices], self.base,
                      self.prior[k], self.sigma[k], self.sigma_generic[k], self.model_sigma)

    def embed(self, sub: "Layout", x: np.ndarray) -> np.ndarray:
        """This layout's free vector with ``sub``'s columns at ``x``, the rest at prior."""
        out = self.prior.copy()
        pos = {n: i for i, n in enumerate(self.names)}
        out[[pos[n] for n in sub.names]] = x
        return out

    def params(self, x: np.ndarray, s: int = 0) -> np.ndarray:
        p = self.base.copy()
        mv = self.moving[s]
        p[mv] = (self.matrices[s] @ x)[mv]
        return p


def rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) rad of rotation matrices ``r`` (N, 3, 3): the log map,
    ``theta / (2 sin theta) * vee(R - R^T)``, in numpy (residual rotations are near the
    identity); rows within 1e-3 rad of half a turn, where that formula loses its axis, go
    through scipy's quaternion route."""
    r = np.asarray(r, dtype=float)
    c = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(c)
    v = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    s = np.sin(theta)
    small = theta < 1e-4
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(small, 0.5 + theta ** 2 / 12.0, theta / (2.0 * np.where(small, 1.0, s)))
    out = v * k[:, None]
    far = theta > np.pi - 1e-3
    if far.any():
        out[far] = Rotation.from_matrix(r[far]).as_rotvec()
    return out


class Problem:
    """Residuals and Jacobian of a layout on the masked samples, cached per x; with
    ``noise`` set, the prior residuals are appended."""

    def __init__(self, model: RobotModel, layout: Layout, data: Data,
                 mask: np.ndarray | None = None, noise: float | None = None):
        self.model, self.layout, self.data = model, layout, data
        self.mask = np.ones(len(data.q), dtype=bool) if mask is None else mask
        self.noise = noise
        self._x = self._r = self._j = None
        self.nfev = 0
        # eager: compute the Jacobian with every new residual evaluation (see _eval)
        self.eager = False
        self._eager_pending = False
        self._eager_misses = self._eager_hits = 0

    @property
    def prior_weights(self) -> np.ndarray:
        """s / sigma per free parameter (0 where there is no prior or no noise level)."""
        if self.noise is None:
            return np.zeros(len(self.layout))
        with np.errstate(divide="ignore"):
            return np.where(np.isfinite(self.layout.sigma), self.noise / self.layout.sigma, 0.0)

    def _eval(self, x: np.ndarray, jacobian: bool):
        """Residuals and (if asked) Jacobian at ``x``. With ``eager`` set (during a
        Levenberg-Marquardt or trust-region solve, whose Jacobians are asked for at the
        points just evaluated when a step is accepted) a new point's Jacobian is computed
        with its residuals: the two share one forward pass, and the residuals are the same
        numbers either way. It stops being eager when most such Jacobians go unused
        (rejected steps)."""
        fresh = self._x is not None and np.array_equal(x, self._x)
        if fresh and (self._j is not None or not jacobian):
            if jacobian and self._eager_pending:
                self._eager_hits += 1
                self._eager_pending = False
                self.nfev += 1  # counted as the evaluation it saves, as before
            return self._r, self._j
        if self._eager_pending:
            self._eager_misses += 1
        self._eager_pending = False
        if not jacobian and self.eager and self._eager_misses <= self._eager_hits + 2:
            jacobian = self._eager_pending = True
        d, lay = self.data, self.layout
        m = self.mask
        rows_r, rows_j = [], []
        order = []
        for s in range(len(lay.matrices)):
            idx = np.flatnonzero(m & (d.session == s))
            if not len(idx):
                continue
            order.append(idx)
            r, j = sample_residuals(self.model, lay.params(x, s), d, idx, jacobian,
                                    lay.moving[s], lay.matrices[s])
            rows_r.append(r)
            rows_j.append(j)
        perm = np.argsort(np.concatenate(order)) if order else np.zeros(0, dtype=int)
        r = np.concatenate(rows_r)[perm] if rows_r else np.zeros((0, d.width))
        w = self.prior_weights
        use = w > 0
        self._r = np.concatenate([r.ravel(), w[use] * (x[use] - lay.prior[use])])
        self._j = None
        if jacobian:
            jd = (np.concatenate(rows_j)[perm] if rows_j else np.zeros((0, d.width, len(x))))
            jd = jd.reshape(-1, len(x))
            jp = np.zeros((int(use.sum()), len(x)))
            jp[np.arange(int(use.sum())), np.flatnonzero(use)] = w[use]
            self._j = np.vstack([jd, jp])
        self._x = x.copy()
        self.nfev += 1
        return self._r, self._j

    def residuals(self, x):
        return self._eval(x, False)[0]

    def jacobian(self, x):
        return self._eval(x, True)[1]

    def n_data(self) -> int:
        return int(self.mask.sum()) * self.data.width

    def data_part(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (m) and Jacobian of the measurements only (no prior rows)."""
        n = self.n_data()
        return self.residuals(x)[:n], self.jacobian(x)[:n]

    def all_residuals(self, x) -> tuple[np.ndarray, np.ndarray | None]:
        """Position residuals (N, 3) m and rotation residuals (N, 3) rad (or None) of
        every sample, inlier or not."""
        return all_residuals(self.model, self.layout, x, self.data)


def sample_residuals(model: RobotModel, p: np.ndarray, d: Data, idx: np.ndarray,
                     jacobian: bool, moving: np.ndarray, matrix: np.ndarray):
    """Residuals (n, w) of samples ``idx`` at parameters ``p`` and, if asked, their
    Jacobian (n, w, F) with respect to the free vector through ``matrix``."""
    pose = d.rot is not None
    w = 1.0 if d.white is not None else d.w_rot
    pred = model.predict(d.q[idx], p, jacobian=jacobian, wrt=moving, orientation=pose,
                         target=d.targets(idx), dq=None if d.dq is None else d.dq[idx])
    r = pred.points - d.measured[idx]
    if pose:
        r = np.concatenate([r, w * rotvec(pred.rotations @ np.swapaxes(d.rot[idx], 1, 2))],
                           axis=1)
    if d.white is not None:
        r = np.einsum("nij,nj->ni", d.white[idx], r)
    if not jacobian:
        return r, None
    sm = matrix[moving]
    j = pred.d_params @ sm
    if pose:
        j = np.concatenate([j, w * (pred.d_rot_params @ sm)], axis=1)
    if d.white is not None:
        j = np.einsum("nij,njf->nif", d.white[idx], j)
    return r, j


def all_residuals(model: RobotModel, layout: Layout, x: np.ndarray, data: Data):
    """Position (N, 3) m and rotation (N, 3) rad residuals of every sample."""
    pos = np.empty((len(data.q), 3))
    rot = np.empty((len(data.q), 3)) if data.rot is not None else None
    for s in range(len(layout.matrices)):
        idx = np.flatnonzero(data.session == s)
        if not len(idx):
            continue
        pred = model.predict(data.q[idx], layout.params(x, s), orientation=rot is not None,
                             target=data.targets(idx),
                             dq=None if data.dq is None else data.dq[idx])
        pos[idx] = pred.points - data.measured[idx]
        if rot is not None:
            rot[idx] = rotvec(pred.rotations @ np.swapaxes(data.rot[idx], 1, 2))
    return pos, rot


def robust_sigma(r: np.ndarray) -> float:
    return max(MAD_TO_SIGMA * float(np.median(np.abs(r))), NOISE_FLOOR)


def solve(prob: Problem, x0: np.ndarray, solver: str, loss: str, f_scale: float | None,
          max_nfev: int | None = None, nm: tuple[int, int, int] = (3, 20000, 0)) -> np.ndarray:
    """Minimise the problem from ``x0``: Levenberg-Marquardt (linear loss) or trust-region
    reflective (robust loss; the prior residuals pass through the loss too, which leaves
    them untouched within 3 prior sigma), or the paper's Nelder-Mead reference."""
    if len(x0) == 0:
        return x0
    if solver == "nelder-mead":
        return nelder_mead(prob, x0, *nm)
    method = "lm" if (solver == "lm" and (loss == "linear" or f_scale is None)) else "trf"
    loss = loss if (method == "trf" and f_scale is not None) else "linear"
    kw = {"f_scale": f_scale} if loss != "linear" else {}
    n_residuals = prob.n_data() + int((prob.prior_weights > 0).sum())
    if method == "lm" and n_residuals < len(x0):
        method = "trf"  # lm needs at least as many residuals as parameters
    prob.eager = True
    try:
        res = least_squares(prob.residuals, x0, jac=prob.jacobian, method=method, loss=loss,
                            x_scale="jac", max_nfev=max_nfev, xtol=1e-12, ftol=1e-12,
                            gtol=1e-12, **kw)
    finally:
        prob.eager = False
    return res.x


def nelder_mead(prob: Problem, x0: np.ndarray, restarts: int, maxfev: int, seed: int) -> np.ndarray:
    """The paper's reference: Nelder-Mead on the sum of distances (plus the prior's
    squared terms), restarted from the best point with a fresh random simplex (the paper's
    'random initial value')."""
    rng = np.random.default_rng(seed)
    model = prob.model
    scale = np.array([math.radians(2.0) if n in model.index and
                      model.infos[model.index[n]].kind == ANGLE else 0.01
                      for n in prob.layout.names])
    w = prob.data.width
    n_data = prob.n_data()

    def objective(z):
        r = prob.residuals(x0 + z * scale)
        rd = r[:n_data].reshape(-1, w)
        dist = np.linalg.norm(rd[:, :3], axis=1).sum() + np.linalg.norm(rd[:, 3:], axis=1).sum()
        return float(dist + 0.5 * np.sum(r[n_data:] ** 2) / max(prob.noise or 1.0, 1e-9))

    best = np.zeros(len(x0))
    for _ in range(max(restarts, 1)):
        simplex = best + np.vstack([np.zeros(len(x0)),
                                    np.diag(rng.choice([-1.0, 1.0], len(x0)))])
        res = minimize(objective, best, method="Nelder-Mead",
                       options={"maxfev": maxfev, "initial_simplex": simplex,
                                "xatol": 1e-6, "fatol": 1e-9, "adaptive": True})
        if res.fun <= objective(best):
            best = res.x
    return x0 + best * scale


def posterior(jac_data: np.ndarray, r_data: np.ndarray, sigma: np.ndarray,
              noise: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """Posterior covariance (F, F) of the free parameters, the prior's share of each
    posterior variance (F,) (0: decided by the data, 1: by the prior alone), and the
    effective number of parameters the data fit (trace of the hat matrix).

    Without a noise level (no priors) this is the classical ``s^2 (J^T J)^-1`` with
    ``s^2 = RSS / (m - F)``; directions the data do not determine get no variance."""
    m, f = jac_data.shape
    if f == 0:
        return np.zeros((0, 0)), np.zeros(0), 0.0
    norms = np.linalg.norm(jac_data, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    js = jac_data / norms
    jtj = js.T @ js
    if noise is None:
        s2 = float(r_data @ r_data) / max(m - f, 1)
        ev, vec = np.linalg.eigh(jtj)
        inv = np.where(ev > ev.max(initial=0.0) * 1e-12, 1.0 / np.where(ev > 0, ev, 1.0), 0.0)
        cov = (vec * inv) @ vec.T * s2 / np.outer(norms, norms)
        return cov, np.zeros(f), float(np.sum(ev > ev.max(initial=0.0) * 1e-12))
    prec_prior = np.where(np.isfinite(sigma), 1.0 / np.square(sigma), 0.0) * noise ** 2
    a = jtj + np.diag(prec_prior / norms ** 2)
    ev, vec = np.linalg.eigh(a)
    inv = np.where(ev > ev.max(initial=0.0) * 1e-12, 1.0 / np.where(ev > 0, ev, 1.0), 0.0)
    a_inv = (vec * inv) @ vec.T
    cov = a_inv * noise ** 2 / np.outer(norms, norms)
    share = np.clip(np.diag(a_inv) * prec_prior / norms ** 2, 0.0, 1.0)
    dof = float(np.sum(a_inv * jtj))  # trace(A^-1 J^T J)
    return cov, share, dof


_CONTROLLER = None


def one_blas_thread():
    """A context with one BLAS thread: the matrices of a calibration are small (F <= ~100),
    where one thread is 5-10x faster than several on a shared 2-core machine (FIELD-NOTES).
    One threadpoolctl controller per process: building it scans the loaded libraries
    (~2 ms), which a calibration of ~100 ms should not pay every time."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
