"""The calibration engine: estimate the selected parameters from joint angles and
measured fixture centres.

Residuals are ``r_i = P_e,i(params) - P_v,i`` (m, eye frame, 3 per sample). The default
solver is Levenberg-Marquardt (``scipy.optimize.least_squares``, method 'lm') with the
analytic Jacobian and Jacobian-based parameter scaling; a robust loss (Huber, soft-L1,
Cauchy) switches to the trust-region reflective method. Gross outliers are rejected
automatically: after each fit, samples whose residual distance exceeds ``reject_k``
robust per-axis standard deviations (1.4826 x MAD of the inliers' residual components)
are set aside and the fit is repeated until the inlier set is stable. The default, 8,
takes only gross errors (a wrong detection): on real data the tail of the residuals is
unmodelled kinematics, not outliers, and rejecting it costs held-out accuracy (TIAGo:
11.9 mm held-out at 4.5 sigma, 11.4 mm at 8, where nothing is rejected). Every rejected
sample is listed with its reason. The paper's method, Nelder-Mead on the sum of distances with restarts, is kept as
a reference solver.

Identifiability (see :mod:`viscal.calibrate.identify`): structurally unidentifiable
parameters are held at their prior values before solving; after solving, a parameter
whose standard deviation from the data exceeds its prior standard deviation (the data say
less about it than was known before) is held at its prior too, and the fit repeated. Both
are reported with the reason; no value is reported for a parameter the data cannot
determine.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize
from scipy.spatial.transform import Rotation

from viscal.calibrate import identify
from viscal.calibrate.evaluate import stats
from viscal.calibrate.selection import Selection, select
from viscal.errors import CalibrationError
from viscal.kinematics.elements import ANGLE
from viscal.kinematics.model import RobotModel

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
SOLVERS = ("lm", "trf", "nelder-mead")
MAD_TO_SIGMA = 1.4826
NOISE_FLOOR = 1e-4  # m; below this a residual spread is numerical, not measurement noise


@dataclass
class Options:
    """Solver settings. ``prior_sigma_angle`` (rad) / ``prior_sigma_length`` (m) are how
    well each parameter is known before calibrating: a parameter the data determine worse
    than that is held at its prior value."""

    solver: str = "lm"
    loss: str = "linear"
    reject: bool = True
    reject_k: float = 8.0
    max_reject_fraction: float = 0.3
    prior_sigma_angle: float = math.radians(10.0)
    prior_sigma_length: float = 0.05
    max_nfev: int | None = None
    nm_restarts: int = 3
    nm_maxfev: int = 20000
    seed: int = 0
    rotation_weight: float | None = None  # m per rad for pose measurements; None = from the data

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise CalibrationError(f"unknown solver {self.solver!r} ({', '.join(SOLVERS)})")
        if self.loss not in LOSSES:
            raise CalibrationError(f"unknown loss {self.loss!r} ({', '.join(LOSSES)})")
        if not self.reject_k > 0:
            raise CalibrationError(f"the outlier threshold must be positive, got {self.reject_k}")
        if not 0 <= self.max_reject_fraction < 1:
            raise CalibrationError("max_reject_fraction must be in [0, 1)")
        if self.solver == "nelder-mead" and self.loss != "linear":
            raise CalibrationError("the Nelder-Mead reference solver minimises the sum of "
                                   "distances; it takes no robust loss")


@dataclass
class ParameterEstimate:
    """One parameter after calibration (SI units). ``sigma`` is NaN unless estimated;
    ``status``: 'free', 'tied' (follows ``tied_to``), 'held' (selected but not
    determinable: held at prior) or 'fixed' (not selected)."""

    name: str
    value: float
    prior: float
    sigma: float
    status: str
    kind: str
    group: str
    tied_to: str | None = None

    @property
    def free(self) -> bool:
        return self.status in ("free", "tied")


@dataclass
class CalibrationResult:
    """Everything a calibration found, for printing, JSON and reports."""

    mode: str
    model: RobotModel
    initial: RobotModel
    parameters: list[ParameterEstimate]
    unidentifiable: list[tuple[str, str]]
    rejected: list[tuple[int, str]]
    inliers: np.ndarray
    observability: dict[str, float]
    correlated: list[tuple[str, str, float]]
    before: dict
    after: dict
    after_inliers: dict
    distances_before: np.ndarray
    distances_after: np.ndarray
    solver: str
    loss: str
    nfev: int
    seconds: float
    message: str = ""
    sample_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    rotation: dict | None = None  # pose measurements: angle errors (rad) before / after

    @property
    def n_free(self) -> int:
        return sum(p.status == "free" for p in self.parameters)


@dataclass
class _Data:
    """Measurements: configurations, target positions (N, 3) m and, for pose
    measurements, target rotations (N, 3, 3) with the weight ``w_rot`` (m per rad) that
    puts rotation residuals on the scale of position residuals (sigma_pos / sigma_rot)."""

    q: np.ndarray
    measured: np.ndarray
    rot: np.ndarray | None = None
    w_rot: float = 0.0

    @property
    def width(self) -> int:
        return 3 if self.rot is None else 6


def _rotvec(r: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(r).as_rotvec() if len(r) else np.zeros((0, 3))


class _Problem:
    """Residuals and Jacobian of a selection on the inlier samples, cached per x.

    Per sample: the position residual (3, m) and, for pose measurements, the eye-frame
    rotation residual ``log(R_pred R_meas^T)`` times ``w_rot`` (3); its Jacobian is the
    predicted rotation's eye-frame angular velocity per parameter (exact at zero residual,
    first-order otherwise)."""

    def __init__(self, model: RobotModel, sel: Selection, base: np.ndarray, data: _Data):
        self.model, self.sel, self.base, self.data = model, sel, base, data
        self.mask = np.ones(len(data.q), dtype=bool)
        self._x = self._r = self._j = None
        self.nfev = 0

    def _eval(self, x: np.ndarray, jacobian: bool):
        """Residuals (and, if asked, the Jacobian) at ``x``; the last result is cached, and a
        residual-only call (LM's trial steps) skips the Jacobian's frame bookkeeping."""
        fresh = self._x is not None and np.array_equal(x, self._x)
        if fresh and (self._j is not None or not jacobian):
            return self._r, self._j
        d, m = self.data, self.mask
        p = self.sel.expand(x, self.base)
        pose = d.rot is not None
        pred = self.model.predict(d.q[m], p, jacobian=jacobian, wrt=self.sel.moving,
                                  orientation=pose)
        r = pred.points - d.measured[m]
        if pose:
            r = np.concatenate([r, d.w_rot * _rotvec(pred.rotations @ np.swapaxes(d.rot[m], 1, 2))],
                               axis=1)
        self._r, self._j, self._x = r.ravel(), None, x.copy()
        if jacobian:
            sm = self.sel.matrix[self.sel.moving]
            j = pred.d_params @ sm
            if pose:
                j = np.concatenate([j, d.w_rot * (pred.d_rot_params @ sm)], axis=1)
            self._j = j.reshape(-1, len(self.sel))
        self.nfev += 1
        return self._r, self._j

    def residuals(self, x):
        return self._eval(x, False)[0]

    def jacobian(self, x):
        return self._eval(x, True)[1]

    def all_residuals(self, x) -> tuple[np.ndarray, np.ndarray | None]:
        """Position residuals (N, 3) m and rotation residuals (N, 3) rad (or None) of
        every sample, inlier or not."""
        return _residuals(self.model, self.sel.expand(x, self.base), self.data)


def _residuals(model: RobotModel, params: np.ndarray, data: _Data):
    pose = data.rot is not None
    pred = model.predict(data.q, params, orientation=pose)
    rot = _rotvec(pred.rotations @ np.swapaxes(data.rot, 1, 2)) if pose else None
    return pred.points - data.measured, rot


def _robust_sigma(r: np.ndarray) -> float:
    return max(MAD_TO_SIGMA * float(np.median(np.abs(r))), NOISE_FLOOR)


def _solve(prob: _Problem, x0: np.ndarray, opts: Options, f_scale: float | None) -> np.ndarray:
    if len(x0) == 0:
        return x0
    if opts.solver == "nelder-mead":
        return _nelder_mead(prob, x0, opts)
    method = "lm" if (opts.solver == "lm" and (opts.loss == "linear" or f_scale is None)) else "trf"
    loss = opts.loss if (method == "trf" and f_scale is not None) else "linear"
    kw = {}
    if loss != "linear":
        kw["f_scale"] = f_scale
    res = least_squares(prob.residuals, x0, jac=prob.jacobian, method=method, loss=loss,
                        x_scale="jac", max_nfev=opts.max_nfev, xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, **kw)
    return res.x


def _nelder_mead(prob: _Problem, x0: np.ndarray, opts: Options) -> np.ndarray:
    """The paper's reference: Nelder-Mead on the sum of distances, restarted from the best
    point with a fresh random simplex (the paper's 'random initial value')."""
    rng = np.random.default_rng(opts.seed)
    scale = np.where(np.array([prob.model.infos[prob.model.index[n]].kind == ANGLE
                               for n in prob.sel.free]), math.radians(2.0), 0.01)

    def objective(z):
        r = prob.residuals(x0 + z * scale).reshape(-1, prob.data.width)
        dist = np.linalg.norm(r[:, :3], axis=1).sum()
        return float(dist + np.linalg.norm(r[:, 3:], axis=1).sum())

    best = np.zeros(len(x0))
    for _ in range(max(opts.nm_restarts, 1)):
        simplex = best + np.vstack([np.zeros(len(x0)),
                                    np.diag(rng.choice([-1.0, 1.0], len(x0)))])
        res = minimize(objective, best, method="Nelder-Mead",
                       options={"maxfev": opts.nm_maxfev, "initial_simplex": simplex,
                                "xatol": 1e-6, "fatol": 1e-9, "adaptive": True})
        if res.fun <= objective(best):
            best = res.x
    return x0 + best * scale


def _inliers(r_pos: np.ndarray, r_rot: np.ndarray | None, mask: np.ndarray,
             k: float) -> tuple[np.ndarray, dict[int, str]]:
    """Samples whose residual distance (and rotation angle) stay within ``k`` robust
    per-axis standard deviations of the current inliers', and why each other one fails."""
    sig = _robust_sigma(r_pos[mask])
    dist = np.linalg.norm(r_pos, axis=1)
    keep = dist <= k * sig
    why = {int(i): f"residual {dist[i] * 100:.2f} cm > {k:g} x robust sigma "
                   f"{sig * 100:.2f} cm per axis" for i in np.flatnonzero(~keep)}
    if r_rot is not None:
        sig_r = _robust_sigma(r_rot[mask])
        ang = np.linalg.norm(r_rot, axis=1)
        bad = (ang > k * sig_r) & keep
        why.update({int(i): f"rotation residual {math.degrees(ang[i]):.2f} deg > {k:g} x "
                            f"robust sigma {math.degrees(sig_r):.2f} deg per axis"
                    for i in np.flatnonzero(bad)})
        keep &= ~bad
    return keep, why


def _prior_sigma(model: RobotModel, name: str, opts: Options) -> float:
    kind = model.infos[model.index[name]].kind
    return opts.prior_sigma_angle if kind == ANGLE else opts.prior_sigma_length


def _fmt_sigma(kind: str, s: float) -> str:
    return f"{math.degrees(s):.3g} deg" if kind == ANGLE else f"{s * 100:.3g} cm"


def calibrate(model: RobotModel, q: np.ndarray, measured: np.ndarray, mode: str = "full",
              selection: Selection | None = None, options: Options | None = None,
              sample_ids: np.ndarray | None = None,
              rotations: np.ndarray | None = None) -> CalibrationResult:
    """Calibrate ``model`` (its values are the priors and the starting point) on
    configurations ``q`` (N, J) rad and measured fixture centres ``measured`` (N, 3) m --
    and, for a target whose full pose is measured (a model with an oriented fixture),
    its measured orientation ``rotations`` (N, 3) rotation vectors, rad, eye frame."""
    t0 = time.perf_counter()
    opts = options or Options()
    q = model.check_joints(q)
    measured = np.asarray(measured, dtype=float)
    if measured.shape != (len(q), 3):
        raise CalibrationError(f"measured points must have shape ({len(q)}, 3), got {measured.shape}")
    if not (np.isfinite(q).all() and np.isfinite(measured).all()):
        raise CalibrationError("joint angles and measured points must be finite")
    rot = None
    if rotations is not None:
        rotations = np.asarray(rotations, dtype=float)
        if rotations.shape != (len(q), 3) or not np.isfinite(rotations).all():
            raise CalibrationError(f"measured rotations must be finite rotation vectors of shape "
                                   f"({len(q)}, 3)")
        if not model.fixture.oriented:
            raise CalibrationError(f"model {model.name!r} has a point target: its fixture has no "
                                   "orientation to compare measured rotations with")
        rot = Rotation.from_rotvec(rotations).as_matrix()
    data = _Data(q, measured, rot, opts.rotation_weight or 0.1)
    sel = selection or select(model, mode)
    fixture_rot = {f"{model.fixture.name}.{k}" for k in ("rx", "ry", "rz")}
    if rot is not None and fixture_rot & set(sel.free):
        # the target's orientation on the hand is a nuisance nobody knows beforehand: start
        # from the mean of what the measurements say (its correction parameters are then
        # small, far from the roll-pitch-yaw gimbal lock)
        r_pred = model.predict(q, orientation=True).rotations
        r_hand = r_pred @ model.target_rotation().T
        est = Rotation.from_matrix(np.swapaxes(r_hand, 1, 2) @ rot).mean().as_matrix()
        model = model.with_target_orientation(est)
        sel = Selection(model, list(sel.free), list(sel.ties))
    ids = np.arange(len(q)) if sample_ids is None else np.asarray(sample_ids)
    n_eq = data.width * len(q)
    if n_eq < len(sel) and mode != "complete":
        raise CalibrationError(f"{len(q)} samples give {n_eq} equations, fewer than the "
                               f"{len(sel)} parameters of a {mode} calibration")
    prior = model.values.copy()
    base = prior.copy()
    prob = _Problem(model, sel, base, data)
    x_prior = sel.x_of(prior)

    # 1. structural identifiability at the prior
    kept, dependent = identify.identifiable(prob.jacobian(x_prior), sel.free, sel.priority())
    held = {d.name: d.reason() for d in dependent}
    cur = sel.restrict([sel.free[k] for k in kept])
    if n_eq <= len(cur):
        # complete mode: its parameter count is what the data can identify, but a fit that
        # merely interpolates the samples says nothing about its errors
        raise CalibrationError(f"{len(q)} samples give {n_eq} equations, no more than the "
                               f"{len(cur)} identifiable parameters of a {mode} calibration")

    def run(current: Selection, x_start: np.ndarray, mask: np.ndarray):
        p = _Problem(model, current, base, data)
        p.mask = mask
        fs = None
        if opts.loss != "linear":
            x_start = _solve(p, x_start, Options(**{**vars(opts), "loss": "linear"}), None)
            fs = 3.0 * _robust_sigma(p.residuals(x_start))
        x = _solve(p, x_start, opts, fs)
        return p, x

    mask = np.ones(len(q), dtype=bool)
    rejected: dict[int, str] = {}
    nfev = 0
    message = ""
    weighted = rot is None or opts.rotation_weight is not None
    while True:
        x0 = cur.x_of(prior)
        prob, x = run(cur, x0, mask)
        nfev += prob.nfev
        if not weighted:
            # weigh rotations by the noise the first fit shows: w = sigma_pos / sigma_rot
            r_pos, r_rot = prob.all_residuals(x)
            data.w_rot = _robust_sigma(r_pos[mask]) / max(_robust_sigma(r_rot[mask]), 1e-6)
            weighted = True
            prob, x = run(cur, x, mask)
            nfev += prob.nfev
        # 2. outlier rejection, iterated to a stable inlier set
        for _ in range(10 if opts.reject else 0):
            new_mask, why = _inliers(*prob.all_residuals(x), mask, opts.reject_k)
            if new_mask.sum() < (1 - opts.max_reject_fraction) * len(q):
                message = (f"outlier rejection stopped: more than {opts.max_reject_fraction:.0%} "
                           "of the samples would be rejected")
                break
            if data.width * new_mask.sum() < len(cur):
                break
            if np.array_equal(new_mask, mask):
                break
            mask = new_mask
            rejected = why
            prob, x = run(cur, x, mask)
            nfev += prob.nfev
        # 3. weak observability: hold the worst parameter the data cannot pin down
        if len(cur) == 0:
            break
        jac = prob.jacobian(x)
        cov = identify.covariance(jac, prob.residuals(x))
        sig = np.sqrt(np.clip(np.diag(cov), 0, None))
        ratio = sig / np.array([_prior_sigma(model, n, opts) for n in cur.free])
        worst = int(np.argmax(ratio))
        if ratio[worst] <= 1.0:
            break
        name = cur.free[worst]
        kind = model.infos[model.index[name]].kind
        held[name] = (f"poorly observable: sigma = {_fmt_sigma(kind, sig[worst])} from these data, "
                      f"worse than its prior {_fmt_sigma(kind, _prior_sigma(model, name, opts))}; "
                      "held at its prior value")
        cur = cur.restrict([n for n in cur.free if n != name])

    values = cur.expand(x, base) if len(cur) else base.copy()
    final = _Problem(model, cur, base, data)
    final.mask = mask
    sigmas = np.full(model.n_params, np.nan)
    correlated: list[tuple[str, str, float]] = []
    obs = {"condition": float("nan")}
    if len(cur):
        jac = final.jacobian(x)
        cov = identify.covariance(jac, final.residuals(x))
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        sigmas[cur.free_index] = sd
        for t in cur.ties:
            sigmas[model.index[t.follower]] = abs(t.factor) * sd[cur.free.index(t.leader)]
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(sd, sd)
        iu = np.argwhere(np.triu(np.abs(corr) > 0.95, k=1))
        correlated = sorted(((cur.free[i], cur.free[j], float(corr[i, j])) for i, j in iu),
                            key=lambda t: -abs(t[2]))
        obs = identify.observability(jac)
    tied_to = {t.follower: t.leader for t in cur.ties}
    free_set = set(cur.free)
    selected = set(sel.free) | {t.follower for t in sel.ties}
    params = []
    for i, info in enumerate(model.infos):
        n = info.name
        if n in free_set:
            status = "free"
        elif n in tied_to:
            status = "tied"
        elif n in held or n in selected:
            status = "held"
        else:
            status = "fixed"
        params.append(ParameterEstimate(n, float(values[i]), float(prior[i]),
                                        float(sigmas[i]), status, info.kind, info.group,
                                        tied_to.get(n)))
    for t in sel.ties:  # followers of a held leader are held with it
        if t.leader in held and t.follower not in held:
            held[t.follower] = f"tied to {t.leader}, which is held"
    calibrated = model.with_values(values)
    pos_b, rot_b = _residuals(model, prior, data)
    pos_a, rot_a = _residuals(calibrated, values, data)
    d_before = np.linalg.norm(pos_b, axis=1)
    d_after = np.linalg.norm(pos_a, axis=1)
    rotation = None
    if rot is not None:
        a_b, a_a = np.linalg.norm(rot_b, axis=1), np.linalg.norm(rot_a, axis=1)
        rotation = {"before": stats(a_b), "after": stats(a_a), "after_inliers": stats(a_a[mask]),
                    "weight_m_per_rad": data.w_rot, "angles_before": a_b, "angles_after": a_a}
    return CalibrationResult(
        mode=mode, model=calibrated, initial=model, parameters=params,
        unidentifiable=[(n, held[n]) for n in model.names if n in held],
        rejected=[(int(ids[i]), rejected[i]) for i in sorted(rejected)], inliers=mask,
        observability=obs, correlated=correlated,
        before=stats(d_before), after=stats(d_after), after_inliers=stats(d_after[mask]),
        distances_before=d_before, distances_after=d_after,
        solver=opts.solver, loss=opts.loss, nfev=nfev,
        seconds=time.perf_counter() - t0, message=message, sample_ids=ids, rotation=rotation)


def calibrate_set(model: RobotModel, cs, mode: str = "full", selection: Selection | None = None,
                  options: Options | None = None) -> CalibrationResult:
    """Calibrate on the valid samples of a :class:`~viscal.dataset.CalibrationSet`;
    rejected sample indices refer to the set's rows."""
    idx = np.flatnonzero(cs.valid)
    if idx.size == 0:
        raise CalibrationError("the calibration set has no valid sample" +
                               (f" ({cs.path})" if cs.path else ""))
    q = cs.joint_matrix(model.joint_names)[idx]
    rot = cs.rotations()
    if rot is not None and not model.fixture.oriented:
        rot = None  # a point target: the set's orientations are not used
    return calibrate(model, q, cs.measured[idx], mode, selection, options, sample_ids=idx,
                     rotations=None if rot is None else rot[idx])
