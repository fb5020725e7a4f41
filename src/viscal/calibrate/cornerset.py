"""The corner residual on a calibration set: from a board set with its corner sidecar
(:mod:`viscal.corners`) and its pose-residual calibration to the corner fit
(:mod:`viscal.calibrate.cornerfit`), the cross-validated comparison of the two, and the
choice ``--residual corners|pose|auto``.

The corner fit frees what the pose-residual calibration found identifiable (its free
parameters) and starts from its solution; its views are that calibration's inliers. Both
fits are cross-validated on the same folds (leave-one-out up to ``LOO_VIEWS`` views,
random k-folds beyond: k-means regions of a dozen views leave too few to train on); each
fold's pose fit is a
full calibration of the training views (:func:`viscal.calibrate.engine.calibrate_set`)
started, like each fold's corner fit, from its own fit on all views (a fold of a few views
started from scratch can fall into another minimum: on the Franka set's 3 folds the pose
fit then predicted 228 mm / 30 deg).
``auto`` takes the corner fit only where it predicts held-out board poses better: where
the mean of its held-out translation-RMS and rotation-RMS ratios to the pose fit's is
below one. With ``free_intrinsics`` the intrinsics are freed (group ``intrinsics``) and the
same folds say whether that predicts held-out corners better than holding them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.calibrate.cornerfit import (INTRINSICS, CornerFit, fit_corners, held_out,
                                        intrinsic_sigmas)
from viscal.calibrate.residuals.corners import CornerResidual
from viscal.errors import CalibrationError

LOO_VIEWS = 20  # up to this many views the residuals are compared by leave-one-out
# 'auto' considers corners only when views have at least this many (median): each view's
# 6-DOF robot error is fitted from its corners, and a single tag's 4 corners (8 numbers)
# leave it 2 -- measured on a rendered single AprilTag: the corner fit's camera frame 0.33 mm
# from the truth, the pose fit's 0.034 mm, while cross-validation could not tell them apart
MIN_AUTO_CORNERS = 12
RESIDUALS = ("auto", "corners", "pose")


@dataclass
class CornerReport:
    """What the corner stage did: ``used`` the residual the result is from ('pose' or
    'corners'), ``fit`` the corner fit, ``heldout`` the cross-validated comparison
    (:func:`viscal.calibrate.cornerfit.held_out` summaries, SI units and px), ``folds``
    their count, ``intrinsics`` (with ``free_intrinsics``) the held-out corner RMS with the
    intrinsics held and freed and the estimates, ``why`` one line on the choice."""

    used: str
    fit: CornerFit
    heldout: dict
    folds: int
    why: str
    intrinsics: dict | None = None
    seconds: float = math.nan
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        def clean(d):
            return {k: v for k, v in d.items() if k != "per_view"}

        f = self.fit
        out = {"used": self.used, "why": self.why, "folds": self.folds,
               "heldout": clean(self.heldout),
               "noise": {"corner_px": f.sigma_px, "robot_translation_m": f.sigma_t,
                         "robot_rotation_rad": f.sigma_r},
               "train_corner_rms_px": f.rms_px, "solver": f.solver, "nfev": f.nfev}
        if self.intrinsics is not None:
            out["intrinsics"] = self.intrinsics
        return out

    def lines(self) -> list[str]:
        h, f = self.heldout, self.fit

        def row(name, s):
            return (f"  {name:<8} {s['translation_rms'] * 1e3:7.2f} mm {math.degrees(s['rotation_rms']):7.3f} "
                    f"deg {s['corner_rms_px']:7.2f} px")
        out = [f"Residual: {self.used} ({self.why})",
               f"  held-out over {self.folds} folds: board pose translation RMS / rotation "
               "RMS / corner reprojection RMS", row("pose", h["pose"]), row("corners", h["corners"]),
               f"  corner fit: corner noise {f.sigma_px:.3f} px, robot error per view "
               f"{f.sigma_t * 1e3:.2f} mm / {math.degrees(f.sigma_r):.3f} deg per axis (estimated), "
               f"training corner RMS {f.rms_px:.3f} px"]
        if self.intrinsics is not None:
            i = self.intrinsics
            out.append(f"  intrinsics: held-out corner RMS {i['held_corner_rms_px']:.2f} px held, "
                       f"{i['free_corner_rms_px']:.2f} px freed -> freeing them "
                       f"{'predicts better' if i['freeing_helps'] else 'does not predict better'}")
            out.append("    " + ", ".join(f"{n} {v:.6g} +- {s:.2g}" for n, v, s in
                                          zip(i["names"], i["values"], i["sigmas"])))
        return out


def _layout(res, sel, opts):
    """The layout of the pose calibration's free parameters on its (oriented) model, and
    their values there."""
    from viscal.calibrate import sessions as sess
    from viscal.calibrate.engine import _sigmas
    from viscal.calibrate.selection import Selection

    model = res.initial
    sel2 = Selection(model, list(sel.free), list(sel.ties))
    full = sess.plan(model, sel2, None, (), 1).layout(model, sel2, model.values.copy(),
                                                      _sigmas(model, opts))
    names = [n for n in res.covariance_names if n in full.names]
    lay = full.restrict([full.names.index(n) for n in names])
    x = np.array([res.model.values[model.index[n]] for n in names])
    return model, lay, x


def pose_floor(model, params, q, rot, pos) -> tuple[float, float]:
    """Per-axis robust standard deviations (m, rad) of a pose fit's residuals: where the
    robot's per-view error prior starts."""
    from viscal.calibrate.problem import robust_sigma

    pred = model.predict(q, params, orientation=True)
    dr = Rotation.from_matrix(pred.rotations @ np.swapaxes(rot, 1, 2)).as_rotvec()
    return robust_sigma(pred.points - pos), max(robust_sigma(dr), 1e-5)


def corner_stage(res, cs, sel, opts, residual: str = "auto", camera=None,
                 camera_path: str | None = None, free_intrinsics: bool = False,
                 folds: int | None = None, solver: str = "auto",
                 intrinsic_sigma: dict | None = None,
                 split: np.ndarray | None = None) -> tuple[object, CornerReport | None]:
    """Run the corner stage on pose-residual result ``res`` of set ``cs`` (selection
    ``sel``, engine options ``opts``). ``residual``: 'pose' (nothing done), 'corners' or
    'auto' (module doc); ``camera`` (with its file ``camera_path``) overrides the sidecar's;
    ``folds``: k of the cross-validation (default the engine's ``opts.folds``, at least
    2; 0 or None with a negative count: leave-one-out). Returns the result to use (``res``,
    or it with the corner fit's model) and the report (None when the set has no corners
    and ``residual`` is 'auto'). ``split``: a boolean (N_inliers,) mask of the views to
    hold out once instead of the folds (e.g. every 4th)."""
    import time

    from viscal.calibrate.engine import calibrate_set
    from viscal.corners import set_corners

    if residual not in RESIDUALS:
        raise CalibrationError(f"--residual must be one of {', '.join(RESIDUALS)}, not "
                               f"{residual!r}")
    if residual == "pose" and not free_intrinsics:
        return res, None
    t0 = time.perf_counter()
    corners = set_corners(cs)
    if corners is None:
        if residual == "corners" or free_intrinsics:
            raise CalibrationError("the set names no corner sidecar ('# corners: FILE'): "
                                   "corner residuals and --free intrinsics need one (ingest "
                                   "the images again)", path=cs.path, column="corners")
        return res, None
    if res.sessions or not res.initial.fixture.oriented:
        raise CalibrationError("corner residuals need a board (oriented target) calibration "
                               "without per-session mounts", path=cs.path)
    cam = corners.camera if camera is None else camera
    corners.check_camera(cam, camera_path or corners.camera_path or corners.path)
    model, lay, x_pose = _layout(res, sel, opts)
    rows = np.asarray(res.sample_ids)[np.asarray(res.inliers, bool)]
    q = cs.joint_matrix(model.joint_names)[rows]
    rot = Rotation.from_rotvec(cs.rotations()[rows]).as_matrix()
    pos = cs.measured[rows]
    view, sub = corners.select(rows)
    if residual == "auto" and not free_intrinsics and \
            np.median(np.bincount(view, minlength=len(rows))) < MIN_AUTO_CORNERS:
        return res, None  # a single tag's 4 corners: the per-view robot error absorbs them
    cres = CornerResidual(view, sub.board, sub.uv)
    isig = intrinsic_sigmas(cam, intrinsic_sigma)
    floor = pose_floor(model, res.model.values, q, rot, pos)
    kw = dict(intr_sigma=isig, solver=solver)
    fit = fit_corners(model, lay, x_pose, q, cres, cam, sigma_n=floor, **kw)
    k = opts.folds if folds is None else folds
    # leave-one-out on small sets (k-means regions of a dozen views leave 5 to train on, a
    # contest of extrapolation no calibration wins), random folds otherwise
    labels = (np.arange(len(q)) if k is None or k < 2 or k >= len(q) or len(q) <= LOO_VIEWS
              else np.random.default_rng(opts.seed).permutation(len(q)) % k)
    fold_opts = replace(opts, folds=0)
    pose_model = res.initial

    done: dict = {}

    def pose_fit(train):  # each fold's pose calibration, once (intrinsics reuse them)
        key = tuple(int(t) for t in train)
        if key not in done:
            done[key] = calibrate_set(pose_model, cs.subset(rows[train]), res.mode, sel,
                                      fold_opts, start=res.model).model.values
        return done[key]

    only = None
    if split is not None:
        labels, only = np.asarray(split, dtype=int), {1}
    h = held_out(model, lay, pose_fit, q, cres, rot, pos, cam, labels, kw, fit, only)
    n_folds = len(np.unique(labels)) if only is None else 1
    ratio = 0.5 * (h["corners"]["translation_rms"] / max(h["pose"]["translation_rms"], 1e-12)
                   + h["corners"]["rotation_rms"] / max(h["pose"]["rotation_rms"], 1e-12))
    if residual == "corners":
        used, why = "corners", "--residual corners"
    elif residual == "pose":
        used, why = "pose", "--residual pose"
    else:
        used = "corners" if ratio < 1.0 else "pose"
        why = (f"auto: the corner fit's held-out pose errors are {ratio:.2f} x the pose fit's "
               f"(mean of the translation and rotation ratios; corners where < 1)")
    intr = None
    if free_intrinsics:
        fit_i = fit_corners(model, lay, fit.x, q, cres, cam, free_intr=True, start=fit,
                            sigma_n=(fit.sigma_t, fit.sigma_r), sigma_px=fit.sigma_px, **kw)
        hi = held_out(model, lay, pose_fit, q, cres, rot, pos, cam, labels,
                      dict(kw, free_intr=True), fit_i, only)
        nf = len(lay)
        sig = np.sqrt(np.clip(np.diag(fit_i.cov)[nf:], 0, None))
        intr = {"names": [INTRINSICS[i] for i in fit_i.intr_free],
                "values": [float(fit_i.intr[i]) for i in fit_i.intr_free],
                "sigmas": [float(s) for s in sig],
                "held_corner_rms_px": h["corners"]["corner_rms_px"],
                "free_corner_rms_px": hi["corners"]["corner_rms_px"],
                "freeing_helps": bool(hi["corners"]["corner_rms_px"] <
                                      h["corners"]["corner_rms_px"])}
        if used == "corners":
            fit = fit_i
    rep = CornerReport(used, fit, h, n_folds, why, intr, time.perf_counter() - t0)
    if used == "pose":
        return res, rep
    return with_corner_fit(res, model, lay, fit), rep


def with_corner_fit(res, model, lay, fit: CornerFit):
    """``res`` with the corner fit's parameter values and posterior sigmas (the errors
    after it recomputed at the new model)."""
    from viscal.calibrate.engine import ParameterEstimate

    values = lay.params(fit.x, 0)
    sd = np.sqrt(np.clip(np.diag(fit.cov)[:len(lay)], 0, None))
    sig = {n: s for n, s in zip(lay.names, sd)}
    params = [replace(p, value=float(values[model.index[p.name]]),
                      sigma=float(sig.get(p.name, p.sigma))) if isinstance(p, ParameterEstimate)
              else p for p in res.parameters]
    calibrated = res.model.with_values(values)
    return replace(res, model=calibrated, parameters=params,
                   message=(res.message + "; " if res.message else "") +
                   "estimates from the corner residual")
