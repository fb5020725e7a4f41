"""The calibration on board corners: the maximum a posteriori fit of the corner residual
(:mod:`viscal.calibrate.residuals.corners`) with a per-view nuisance pose and, freed on
request, the camera's ``intrinsics``.

Unknowns: the model's free parameters ``x`` (the pose-residual calibration's identifiable
set and its start), the free intrinsics ``c`` (:data:`~viscal.calibrate.residuals.corners.
INTRINSICS`; held by default) and one nuisance pose ``n_i = (dt_i, w_i)`` per view (m, rad,
eye frame). Every residual is in units of its own standard deviation, so the sum of squares
is twice the negative log posterior:

* corners: ``(uv_pred - uv) / sigma_px``;
* nuisance priors: ``dt_i / sigma_t``, ``w_i / sigma_r`` per axis -- the robot's per-view
  error, shared by every corner of a view;
* model priors: ``(x - x0) / sigma`` (:mod:`viscal.calibrate.priors`);
* intrinsics priors: ``(c - c0) / sigma_c`` from the camera file's ``sigma`` mapping, or
  :data:`INTRINSIC_SIGMA` (stated defaults).

The corner noise ``sigma_px`` is estimated with the fit, ``sigma_px^2 = RSS / (m - dof)``
over the corners (dof the trace of their hat matrix), the fit repeated until it settles;
the nuisance sigmas are given (the pose fit's floor, :func:`viscal.calibrate.cornerset.
pose_floor`) or, with ``floor='all'``, estimated too (variance components,
``sigma_t^2 = (sum dt^2 + trace Cov(dt)) / 3N``, likewise ``sigma_r``; on the Franka set
that predicted held-out corners worse, 1.08 px against 1.05). The Jacobian is sparse --
each view's corners see only their own six nuisance columns: ``solver='schur'`` (the
default) eliminates them per view in a Levenberg-Marquardt of its own, ``'dense'`` is
scipy's ``lm`` on the whole Jacobian, ``'sparse'`` scipy's ``trf``/``lsmr`` on a
``scipy.sparse`` one (docs/calibration.md measures them).

Held-out prediction (:func:`held_out`): each fold is left out, the fit repeated on the
rest, and each held-out view predicted with its nuisance at zero (what a new view gets):
its board pose against the detected one (translation m, rotation rad) and its corners'
reprojection RMS (px). The same folds give the pose-residual fit's numbers, so
``--residual auto`` can take the corner fit only where it predicts better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from viscal.calibrate.problem import Layout
from viscal.calibrate.residuals.corners import INTRINSICS, CornerResidual
from viscal.errors import CalibrationError
from viscal.vision.camera import PinholeCamera

# stated default prior sigmas of the intrinsics: focal lengths 1 % of their value,
# principal point 1 % of the image size, radial terms 0.05, tangential 0.001
INTRINSIC_SIGMA = {"fx": 0.01, "fy": 0.01, "cx": 0.01, "cy": 0.01, "k1": 0.05, "k2": 0.05,
                   "p1": 0.001, "p2": 0.001, "k3": 0.05}
DEFAULT_NUISANCE = (0.002, math.radians(0.2))  # m, rad: when no floor is estimated


def intrinsics_vector(camera: PinholeCamera) -> np.ndarray:
    """``(fx, fy, cx, cy, k1, k2, p1, p2, k3)`` of ``camera`` (px; distortion unitless)."""
    return np.array([camera.fx, camera.fy, camera.cx, camera.cy, *camera._dist5()])


def intrinsic_sigmas(camera: PinholeCamera, given: dict | None = None) -> np.ndarray:
    """Prior sigmas (9,) of the intrinsics: ``given`` (name -> sigma, px or unitless, from the
    camera file's ``sigma`` mapping) over the stated defaults :data:`INTRINSIC_SIGMA`."""
    size = {"fx": camera.fx, "fy": camera.fy, "cx": camera.width, "cy": camera.height}
    out = np.array([INTRINSIC_SIGMA[n] * size.get(n, 1.0) for n in INTRINSICS])
    for n, s in (given or {}).items():
        if n not in INTRINSICS:
            raise CalibrationError(f"unknown intrinsic {n!r} in the camera's sigma "
                                   f"({', '.join(INTRINSICS)})", column="sigma")
        if not (isinstance(s, (int, float)) and s > 0 and math.isfinite(s)):
            raise CalibrationError(f"the sigma of {n} must be a positive number, got {s!r}",
                                   column="sigma")
        out[INTRINSICS.index(n)] = float(s)
    return out


def free_intrinsics(camera: PinholeCamera) -> np.ndarray:
    """Indices into :data:`INTRINSICS` of what the camera file uses: fx, fy, cx, cy and,
    with distortion, its five plumb_bob coefficients."""
    return np.arange(9 if camera.has_distortion else 4)


@dataclass
class CornerFit:
    """A corner-residual fit: ``x`` the model's free vector (``layout`` names it), ``intr``
    (9,) the intrinsics, ``nuisance`` (N, 6) each view's (m, rad), the noise levels
    ``sigma_px`` (px), ``sigma_t`` (m), ``sigma_r`` (rad), ``rms_px`` the training corners'
    reprojection RMS per coordinate with the nuisances (px), ``cov`` the posterior
    covariance of ``[x, free intrinsics]``, ``nfev`` and the ``solver``."""

    x: np.ndarray
    intr: np.ndarray
    nuisance: np.ndarray
    sigma_px: float
    sigma_t: float
    sigma_r: float
    rms_px: float
    layout: Layout
    intr_free: np.ndarray
    cov: np.ndarray | None = None
    nfev: int = 0
    solver: str = "schur"
    iterations: int = 0
    extra: dict = field(default_factory=dict)


class CornerProblem:
    """The stacked, whitened residuals and sparse Jacobian of a corner fit (module doc) on
    views ``q`` (N, J) with corners ``res`` (views 0..N-1)."""

    def __init__(self, model, layout: Layout, q: np.ndarray, res: CornerResidual,
                 intr0: np.ndarray, intr_sigma: np.ndarray, intr_free: np.ndarray,
                 sigma_px: float, sigma_n: np.ndarray):
        order = np.argsort(res.view, kind="stable")  # each view's corners contiguous
        res = CornerResidual(res.view[order], res.board[order], res.uv[order])
        if len(q) and not np.array_equal(np.unique(res.view), np.arange(len(q))):
            raise CalibrationError("every view of a corner fit needs corners")
        self._starts = 2 * np.searchsorted(res.view, np.arange(len(q)))
        self.model, self.layout, self.q, self.res = model, layout, q, res
        self.intr0, self.intr_free = intr0, np.asarray(intr_free, dtype=int)
        self.intr_sigma = intr_sigma
        self.sigma_px, self.sigma_n = float(sigma_px), np.asarray(sigma_n, dtype=float)
        self.nv, self.nf, self.ni = len(q), len(layout), len(self.intr_free)
        self.n_unknown = self.nf + self.ni + 6 * self.nv
        self.prior_use = np.flatnonzero(np.isfinite(layout.sigma))
        m = len(res.view)
        self.n_corner_rows = 2 * m
        # the sparsity pattern: corner rows x (model, intrinsics, own view's nuisance)
        g = self.nf + self.ni
        rows = np.repeat(np.arange(2 * m), g + 6)
        dense_cols = np.tile(np.arange(g), 2 * m).reshape(2 * m, g)
        own = g + 6 * np.repeat(res.view, 2)[:, None] + np.arange(6)
        self._cols_c = np.concatenate([dense_cols, own], axis=1).ravel()
        self._rows_c = rows
        self.nfev = 0

    def split(self, z: np.ndarray):
        x = z[:self.nf]
        intr = self.intr0.copy()
        intr[self.intr_free] = z[self.nf:self.nf + self.ni]
        return x, intr, z[self.nf + self.ni:].reshape(self.nv, 6)

    def start(self, x0: np.ndarray, nuisance: np.ndarray | None = None,
              intr: np.ndarray | None = None) -> np.ndarray:
        intr = self.intr0 if intr is None else intr
        n = np.zeros((self.nv, 6)) if nuisance is None else nuisance
        return np.concatenate([x0, intr[self.intr_free], n.ravel()])

    def poses(self, x: np.ndarray, jacobian: bool):
        lay = self.layout
        mv = lay.moving[0]
        pred = self.model.predict(self.q, lay.params(x, 0), jacobian=jacobian, wrt=mv,
                                  orientation=True)
        if not jacobian:
            return pred.rotations, pred.points, None, None
        sm = lay.matrices[0][mv]
        return pred.rotations, pred.points, pred.d_rot_params @ sm, pred.d_params @ sm

    def parts(self, z: np.ndarray, jacobian: bool = True):
        """Whitened residuals (R,) and, with ``jacobian``, the corner rows' blocks: ``jg``
        (M, 2, G) on ``[x, free intrinsics]`` and ``jn`` (M, 2, 6) on each corner's own
        view's nuisance (the prior rows' Jacobians are diagonal: :meth:`evaluate`)."""
        x, intr, nu = self.split(z)
        rot, pos, drot, dpos = self.poses(x, jacobian)
        r, jac = self.res.evaluate(rot, pos, intr, nu, drot, dpos, jacobian=jacobian)
        self.nfev += 1
        lay = self.layout
        pu = self.prior_use
        parts = [r.ravel() / self.sigma_px, (nu / self.sigma_n).ravel(),
                 (x[pu] - lay.prior[pu]) / lay.sigma[pu],
                 (intr[self.intr_free] - self.intr0[self.intr_free]) / self.intr_sigma[self.intr_free]]
        out = np.concatenate(parts)
        if not np.isfinite(out).all():
            out = np.where(np.isfinite(out), out, 1e6)  # a corner behind the camera
        if not jacobian:
            return out, None, None
        m = self.n_corner_rows // 2
        jm = jac.get("model", np.zeros((m, 2, 0)))
        jg = np.nan_to_num(np.concatenate([jm, jac["intrinsics"][:, :, self.intr_free]],
                                          axis=2) / self.sigma_px)
        return out, jg, np.nan_to_num(jac["nuisance"] / self.sigma_px)

    def evaluate(self, z: np.ndarray, jacobian: bool = True):
        """Whitened residuals (R,) and, with ``jacobian``, the CSR Jacobian (R, U)."""
        out, jg, jn = self.parts(z, jacobian)
        if not jacobian:
            return out, None
        lay, pu = self.layout, self.prior_use
        m2 = self.n_corner_rows
        blocks = np.concatenate([jg, jn], axis=2).reshape(m2, -1)
        vals = [blocks.ravel()]
        rows, cols = [self._rows_c], [self._cols_c]
        g = self.nf + self.ni
        k = m2
        nn = 6 * self.nv
        rows.append(k + np.arange(nn))
        cols.append(g + np.arange(nn))
        vals.append(np.tile(1.0 / self.sigma_n, self.nv))
        k += nn
        rows.append(k + np.arange(len(pu)))
        cols.append(pu)
        vals.append(1.0 / lay.sigma[pu])
        k += len(pu)
        rows.append(k + np.arange(self.ni))
        cols.append(self.nf + np.arange(self.ni))
        vals.append(1.0 / self.intr_sigma[self.intr_free])
        jmat = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                     np.concatenate(cols))),
                             shape=(len(out), self.n_unknown))
        return out, jmat

    def _normal(self, z: np.ndarray):
        """The normal equations ``J^T J``, ``J^T r`` in blocks: ``hgg`` (G, G), ``hgn``
        (N, G, 6), ``hnn`` (N, 6, 6), ``bg`` (G,), ``bn`` (N, 6); and the residuals."""
        r, jg, jn = self.parts(z, True)
        nv, g = self.nv, self.nf + self.ni
        m2 = self.n_corner_rows
        rc = r[:m2]
        jg2, jn2 = jg.reshape(m2, g), jn.reshape(m2, 6)
        hgg = jg2.T @ jg2
        bg = jg2.T @ rc
        # per-view sums over each view's rows (contiguous: the corners are sorted by view)
        at = self._starts
        hgn = np.add.reduceat(jg2[:, :, None] * jn2[:, None, :], at, axis=0)
        hnn = np.add.reduceat(jn2[:, :, None] * jn2[:, None, :], at, axis=0)
        hnn += np.eye(6) / self.sigma_n ** 2
        bn = np.add.reduceat(jn2 * rc[:, None], at, axis=0)
        bn += r[m2:m2 + 6 * nv].reshape(nv, 6) / self.sigma_n
        pu, k = self.prior_use, m2 + 6 * nv
        w = 1.0 / self.layout.sigma[pu]
        hgg[pu, pu] += w ** 2
        bg[pu] += w * r[k:k + len(pu)]
        k += len(pu)
        wi = 1.0 / self.intr_sigma[self.intr_free]
        idx = self.nf + np.arange(self.ni)
        hgg[idx, idx] += wi ** 2
        bg[idx] += wi * r[k:k + self.ni]
        return r, hgg, hgn, hnn, bg, bn

    def _schur(self, z0: np.ndarray, max_iter: int = 200) -> np.ndarray:
        """Levenberg-Marquardt with the nuisance poses eliminated per view (Schur
        complement): each iteration solves one (G, G) system and N (6, 6) ones."""
        z = z0.copy()
        g = self.nf + self.ni
        lam = 1e-3
        r, hgg, hgn, hnn, bg, bn = self._normal(z)
        cost = float(r @ r)
        for _ in range(max_iter):
            dg_h, dn_h = np.diag(hgg).copy(), np.diagonal(hnn, axis1=1, axis2=2).copy()
            improved = False
            for _ in range(30):
                a = hgg + np.diag(lam * np.maximum(dg_h, 1e-12))
                c = hnn + lam * np.einsum("nk,kl->nkl", np.maximum(dn_h, 1e-12), np.eye(6))
                ci = np.linalg.inv(c)
                bc = np.einsum("ngk,nkl->ngl", hgn, ci)  # H_gn C^-1
                s_mat = a - np.einsum("ngl,nhl->gh", bc, hgn)
                rhs = bg - np.einsum("ngl,nl->g", bc, bn)
                dg = -np.linalg.solve(s_mat, rhs) if g else np.zeros(0)
                dn = -np.einsum("nkl,nl->nk", ci, bn + np.einsum("ngk,g->nk", hgn, dg))
                step = np.concatenate([dg, dn.ravel()])
                z_new = z + step
                r_new = self.parts(z_new, False)[0]
                cost_new = float(r_new @ r_new)
                if cost_new < cost:
                    improved = True
                    lam = max(lam / 10.0, 1e-12)
                    break
                lam *= 10.0
            if not improved:
                break
            rel = (cost - cost_new) / max(cost, 1e-300)
            z, cost = z_new, cost_new
            r, hgg, hgn, hnn, bg, bn = self._normal(z)
            if rel < 1e-12 or np.linalg.norm(step) < 1e-12 * (1 + np.linalg.norm(z)):
                break
        return z

    def solve(self, z0: np.ndarray, solver: str = "schur", max_nfev: int | None = None):
        cache: dict = {}

        def fun(z):
            r, j = self.evaluate(z, True)
            cache["z"], cache["j"] = z.copy(), j
            return r

        def jac(z):
            if "z" in cache and np.array_equal(cache["z"], z):
                j = cache["j"]
            else:
                j = self.evaluate(z, True)[1]
            return j if solver == "sparse" else j.toarray()

        kw = dict(xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=max_nfev)
        if solver == "sparse":
            out = least_squares(fun, z0, jac=jac, method="trf", tr_solver="lsmr",
                                x_scale="jac", **kw)
        elif solver == "schur":
            return self._schur(z0)
        elif solver == "dense":
            out = least_squares(fun, z0, jac=jac, method="lm", x_scale="jac", **kw)
        else:
            raise CalibrationError(f"unknown corner solver {solver!r} (sparse, dense, schur)")
        return out.x

    def posterior(self, z: np.ndarray):
        """The posterior at ``z`` with the nuisance poses eliminated (Schur): covariance
        (G, G) of ``[x, free intrinsics]``, each nuisance's variances (N, 6), and the
        effective number of parameters the corners fit (the trace of their hat matrix,
        ``U - trace(Cov H_prior)``). Whitened residuals: ``Cov = (J^T J)^-1``."""
        _, hgg, hgn, hnn, _, _ = self._normal(z)
        ci = np.linalg.inv(hnn)
        bc = np.einsum("ngk,nkl->ngl", hgn, ci)
        cov = np.linalg.pinv(hgg - np.einsum("ngl,nhl->gh", bc, hgn))
        var = np.diagonal(ci, axis1=1, axis2=2) + np.einsum("ngk,gh,nhk->nk", bc, cov, bc)
        hp = np.zeros(self.nf + self.ni)
        hp[self.prior_use] = 1.0 / self.layout.sigma[self.prior_use] ** 2
        hp[self.nf:] = 1.0 / self.intr_sigma[self.intr_free] ** 2
        dof = self.n_unknown - float(np.diag(cov) @ hp) - float(np.sum(var / self.sigma_n ** 2))
        return cov, var, dof


def fit_corners(*args, **kw) -> CornerFit:
    """:func:`_fit_corners` with one BLAS thread (small matrices; a shared machine)."""
    from viscal.calibrate.problem import one_blas_thread

    with one_blas_thread():
        return _fit_corners(*args, **kw)


def _fit_corners(model, layout: Layout, x0: np.ndarray, q: np.ndarray, res: CornerResidual,
                camera: PinholeCamera, free_intr: bool = False, intr_sigma=None,
                sigma_px: float = 0.5, sigma_n=None, estimate_floor: bool = True,
                solver: str = "sparse", start: CornerFit | None = None,
                iterations: int = 6, floor: str = "px") -> CornerFit:
    """The corner fit (module doc) from model vector ``x0`` (``layout``'s free parameters,
    e.g. the pose-residual calibration's solution); ``sigma_n`` (6,) or (2,) the nuisance
    prior sigmas (m, rad) to start from (default :data:`DEFAULT_NUISANCE`); with
    ``estimate_floor`` the noise levels are re-estimated from the fit until they settle."""
    intr0 = intrinsics_vector(camera)
    isig = intrinsic_sigmas(camera) if intr_sigma is None else np.asarray(intr_sigma, float)
    ifree = free_intrinsics(camera) if free_intr else np.zeros(0, dtype=int)
    sn = np.asarray(DEFAULT_NUISANCE if sigma_n is None else sigma_n, dtype=float)
    sn = np.repeat(sn, 3) if sn.shape == (2,) else sn
    if len(res.view) * 2 <= len(x0) + len(ifree):
        raise CalibrationError(f"{len(res.view)} corners are too few for {len(x0) + len(ifree)} "
                               "parameters")
    z = None
    nfev = 0
    it = 0
    if solver == "auto":
        solver = "schur"
    for it in range(1, iterations + 1):
        prob = CornerProblem(model, layout, q, res, intr0, isig, ifree, sigma_px, sn)
        if z is None:
            z = prob.start(x0) if start is None else prob.start(start.x, start.nuisance,
                                                                start.intr)
        z = prob.solve(z, solver)
        nfev += prob.nfev
        if not estimate_floor:
            break
        x, intr, nu = prob.split(z)
        _, var, dof = prob.posterior(z)
        r = prob.parts(z, False)[0][:prob.n_corner_rows] * sigma_px
        new_px = math.sqrt(float(r @ r) / max(len(r) - dof, 1.0))
        new_t = math.sqrt(max((np.sum(nu[:, :3] ** 2) + np.sum(var[:, :3])) / (3 * len(nu)), 1e-12))
        new_r = math.sqrt(max((np.sum(nu[:, 3:] ** 2) + np.sum(var[:, 3:])) / (3 * len(nu)), 1e-14))
        if floor != "all":  # only the corner noise: the robot's error prior as given
            new_t, new_r = sn[0], sn[3]
        change = max(abs(new_px / sigma_px - 1), abs(new_t / sn[0] - 1), abs(new_r / sn[3] - 1))
        sigma_px, sn = new_px, np.array([new_t] * 3 + [new_r] * 3)
        if change < 0.02:
            break
    prob = CornerProblem(model, layout, q, res, intr0, isig, ifree, sigma_px, sn)
    x, intr, nu = prob.split(z)
    r = prob.parts(z, False)[0][:prob.n_corner_rows] * sigma_px
    cov = prob.posterior(z)[0]
    return CornerFit(x, intr, nu, sigma_px, float(sn[0]), float(sn[3]),
                     float(np.sqrt(np.mean(r ** 2))), layout, ifree, cov, nfev, solver, it)


def predict_views(model, params: np.ndarray, intr: np.ndarray, q: np.ndarray,
                  res: CornerResidual, rot_meas: np.ndarray, pos_meas: np.ndarray):
    """For views ``q`` (N, J) predicted at model parameters ``params`` (P,) with no
    nuisance: each view's translation error (m)
    and rotation error (rad) against the detected pose (``rot_meas`` (N, 3, 3), ``pos_meas``
    (N, 3)), and its corners' squared reprojection errors summed with their counts
    (``(sum (N,), count (N,))`` px^2, per coordinate)."""
    from scipy.spatial.transform import Rotation

    pred = model.predict(q, params, orientation=True)
    dt = np.linalg.norm(pred.points - pos_meas, axis=1)
    dr = np.linalg.norm(Rotation.from_matrix(pred.rotations @ np.swapaxes(rot_meas, 1, 2))
                        .as_rotvec(), axis=1)
    r, _ = res.evaluate(pred.rotations, pred.points, intr)
    sq = np.bincount(res.view, weights=np.sum(np.nan_to_num(r, nan=1e3) ** 2, axis=1),
                     minlength=len(q))
    cnt = np.bincount(res.view, minlength=len(q)) * 2
    return dt, dr, sq, cnt


def subset(res: CornerResidual, views: np.ndarray) -> CornerResidual:
    """The corners of views ``views`` (indices), renumbered 0..len(views)-1."""
    where = -np.ones(int(res.view.max(initial=-1)) + 1, dtype=int)
    where[views] = np.arange(len(views))
    keep = where[res.view] >= 0
    return CornerResidual(where[res.view[keep]], res.board[keep], res.uv[keep])


def rms_summary(dt, dr, sq, cnt) -> dict:
    """Translation RMS (m), rotation RMS (rad) and corner RMS per coordinate (px)."""
    return {"translation_rms": float(np.sqrt(np.mean(dt ** 2))),
            "rotation_rms": float(np.sqrt(np.mean(dr ** 2))),
            "corner_rms_px": float(np.sqrt(sq.sum() / max(cnt.sum(), 1)))}


def held_out(model, layout: Layout, pose_fit, q, res, rot_meas, pos_meas,
             camera: PinholeCamera, folds: np.ndarray, corner_kw: dict,
             full: CornerFit, only=None) -> dict:
    """Cross-validated held-out errors of the pose-residual and the corner-residual fit on
    the same ``folds`` (N,) labels (module doc). ``pose_fit(train)`` returns the
    pose-residual calibration's parameter vector (P,) on views ``train``; the corner fit of
    each fold starts from ``full``. Returns ``{"pose": summary, "corners": summary}``
    (:func:`rms_summary`) and ``"per_view"``: each method's (dt, dr, sq, cnt) arrays.
    ``only``: the fold labels to hold out (default all; e.g. one train/test split)."""
    n = len(q)
    out = {k: [np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)] for k in ("pose", "corners")}
    intr0 = intrinsics_vector(camera)
    tested = np.zeros(n, dtype=bool)
    for f in np.unique(folds) if only is None else sorted(only):
        test = np.flatnonzero(folds == f)
        tested[test] = True
        train = np.flatnonzero(folds != f)
        cres = subset(res, test)
        vals = predict_views(model, pose_fit(train), intr0, q[test], cres, rot_meas[test],
                             pos_meas[test])
        for a, v in zip(out["pose"], vals):
            a[test] = v
        st = CornerFit(full.x, full.intr, full.nuisance[train], full.sigma_px, full.sigma_t,
                       full.sigma_r, full.rms_px, layout, full.intr_free)
        kw = dict(corner_kw, sigma_px=full.sigma_px, estimate_floor=False,
                  sigma_n=(full.sigma_t, full.sigma_r))
        cf = fit_corners(model, layout, full.x, q[train], subset(res, train), camera,
                         start=st, **kw)
        vals = predict_views(model, layout.params(cf.x, 0), cf.intr, q[test], cres,
                             rot_meas[test], pos_meas[test])
        for a, v in zip(out["corners"], vals):
            a[test] = v
    return {k: rms_summary(*(a[tested] for a in v)) for k, v in out.items()} | {"per_view": out}
