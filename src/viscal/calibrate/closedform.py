"""A closed-form hand-eye estimate (AX = XB) of the mounts with OpenCV's solvers: a
starting point for the calibration and a cross-check of its answer.

The model predicts the target pose in the eye frame as ``Y = (H M_c)^-1 A M_t``: ``H(q)``
the camera chain up to its mount (the pose of the mount's parent frame in the base),
``M_c`` the camera mount, ``A(q)`` the target chain up to its mount and ``M_t`` the target
mount with the fixture (:mod:`viscal.calibrate.mounts`). When one chain does not move the
problem is OpenCV's:

* **eye-in-hand** (the camera chain moves, ``A`` is constant): ``cv2.calibrateHandEye``
  with gripper poses ``H_i`` and target poses ``Y_i`` gives ``M_c``; the target in the base
  is the mean of ``H_i M_c Y_i``;
* **eye-to-hand** (the target chain moves): the same solver with the *inverse* poses
  ``A_i^-1`` gives the camera in the base ``H M_c``; the target mount is the mean of
  ``A_i^-1 H M_c Y_i``.

Methods: TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS (``calibrateHandEye``) and SHAH, LI
(``calibrateRobotWorldHandEye``, which estimates both mounts at once), and PAIRS, viscal's
robust consensus over a linear number of motion pairs (:mod:`viscal.calibrate.pairs`: every
view, bad views' pairs dropped). ``H`` and ``A`` come
from the model's *nominal* kinematics, so joint offsets the model has wrong bias every
closed-form answer -- which the full calibration then removes. The setup is
``model.meta['setup']`` when given, else inferred from which chain has moving joints; a
model where both chains move (a head camera watching the hand) has no closed form here.
Units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.calibrate.mounts import difference, mount_elements, segment
from viscal.kinematics.elements import FixedTransform, URDFJoint
from viscal.kinematics.model import RobotModel

HAND_EYE = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")
ROBOT_WORLD = ("SHAH", "LI")
CONSENSUS = "PAIRS"  # viscal.calibrate.pairs: a linear number of motion pairs, robust
METHODS = (CONSENSUS,) + HAND_EYE + ROBOT_WORLD
SETUPS = ("eye-in-hand", "eye-to-hand")
ROTATION_WEIGHT = 0.1  # m per rad: how a rotation residual counts against a position one
# OpenCV's solvers use every pair of views (their time grows with the square of the views:
# ~0.2 s per method at 160 views); beyond this many views they see this many, evenly spread
# over the set, and every view is used for the residuals that rank them
MAX_SOLVE_VIEWS = 12


@dataclass
class Estimate:
    """One closed-form answer: the camera mount ``camera`` and the target mount ``target``
    (4x4, from the parent frame of each chain's first mount element), and its residual on
    the data (RMS distance m, RMS rotation angle rad)."""

    method: str
    camera: np.ndarray
    target: np.ndarray
    rms_position: float
    rms_rotation: float

    @property
    def cost(self) -> float:
        return self.rms_position ** 2 + (ROTATION_WEIGHT * self.rms_rotation) ** 2


@dataclass
class ClosedForm:
    """The closed-form answers of every method, the best (lowest residual) first."""

    setup: str
    estimates: list[Estimate]
    starts: tuple[int, int]  # first mount element of the camera and the target chain
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def best(self) -> Estimate:
        return self.estimates[0]


def setup_of(model: RobotModel) -> str | None:
    """'eye-in-hand', 'eye-to-hand' or None (both chains move, or neither)."""
    given = model.meta.get("setup")
    if given in SETUPS:
        return given
    moves = {role: any(getattr(e, "joint", None) is not None
                       for e in model.chains[model.head if role == "camera" else model.arm].elements)
             for role in ("camera", "target")}
    if moves["camera"] and not moves["target"]:
        return "eye-in-hand"
    if moves["target"] and not moves["camera"]:
        return "eye-to-hand"
    return None


def _prefix(model: RobotModel, role: str, start: int, q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses of the frame before element ``start`` of the role's chain."""
    chain = model.head if role == "camera" else model.arm
    n_ops = sum(len(e.op_specs()) for e in model.chains[chain].elements[:start])
    f = model.frames(chain, q, n_ops=n_ops)  # from the chain's start (a pose-only flange)
    t = np.repeat(np.eye(4)[None], len(q), axis=0)
    t[:, :3, :3], t[:, :3, 3] = f.rot, f.pos
    return t


def _inv(t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(t)
    r = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = r
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", r, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _hom(r, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = np.asarray(r, float), np.asarray(t, float).reshape(3)
    return m


def _mean(ts: np.ndarray) -> np.ndarray:
    """The mean rigid transform of (N, 4, 4)."""
    return _hom(Rotation.from_matrix(ts[:, :3, :3]).mean().as_matrix(), ts[:, :3, 3].mean(axis=0))


def _residual(h, a, y, mc, mt) -> tuple[float, float]:
    pred = _inv(h @ mc) @ a @ mt
    dp = np.linalg.norm(pred[:, :3, 3] - y[:, :3, 3], axis=1)
    ang = Rotation.from_matrix(pred[:, :3, :3] @ np.swapaxes(y[:, :3, :3], 1, 2)).magnitude()
    return float(np.sqrt(np.mean(dp ** 2))), float(np.sqrt(np.mean(ang ** 2)))


def _cv(t: np.ndarray) -> tuple[list, list]:
    """(N, 4, 4) as OpenCV's lists of 3x3 rotations and 3x1 translations."""
    return ([np.ascontiguousarray(m[:3, :3]) for m in t],
            [np.ascontiguousarray(m[:3, 3].reshape(3, 1)) for m in t])


def _solve(method: str, setup: str, h, a, y) -> tuple[np.ndarray, np.ndarray]:
    """(M_c, M_t) by one OpenCV method."""
    import cv2

    if setup == "eye-in-hand":
        moving, fixed_end = h, a[0]
    else:
        moving, fixed_end = _inv(a), _inv(h[0])
    if method in HAND_EYE or method == CONSENSUS:
        keep = slice(None)
        if method == CONSENSUS:
            from viscal.calibrate import pairs
            got = pairs.solve(moving, y)
            if got is None:
                raise ValueError("the motion pairs do not determine the rotation")
            x, keep = got
        else:
            r, t = cv2.calibrateHandEye(*_cv(moving), *_cv(y), method=getattr(cv2, f"CALIB_HAND_EYE_{method}"))
            x = _hom(r, t)  # eye-in-hand: M_c; eye-to-hand: H M_c (the camera in the base)
        if setup == "eye-in-hand":
            mc = x
            mt = _inv(fixed_end) @ _mean((h @ mc @ y)[keep])  # A^-1 (the target in the base)
        else:
            mc = fixed_end @ x
            mt = _mean((moving @ x @ y)[keep])
        return mc, mt
    if setup == "eye-in-hand":  # cTw = cTg gTb bTw: world = target, gripper = mount parent
        rb, tb, rg, tg = cv2.calibrateRobotWorldHandEye(*_cv(y), *_cv(_inv(h)), method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{method}"))
        mc = _inv(_hom(rg, tg))
        mt = _inv(fixed_end) @ _inv(_hom(rb, tb))
        return mc, mt
    # eye-to-hand: the roles swap (the target is the "camera", the camera the "world")
    yi = _inv(y)
    rb, tb, rg, tg = cv2.calibrateRobotWorldHandEye(*_cv(yi), *_cv(_inv(a)), method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{method}"))
    mt = _inv(_hom(rg, tg))
    mc = fixed_end @ _inv(_hom(rb, tb))
    return mc, mt


def estimate(model: RobotModel, q: np.ndarray, measured: np.ndarray, rotations: np.ndarray,
             methods=METHODS, max_views: int = MAX_SOLVE_VIEWS) -> ClosedForm | None:
    """Closed-form mounts of ``model`` (its kinematics taken as they are) from
    configurations ``q`` (N, J) rad and measured target poses: positions ``measured``
    (N, 3) m and rotations ``rotations`` (N, 3, 3) or rotation vectors (N, 3), eye frame.
    None when the setup has no closed form (see the module doc) or fewer than 3 samples.
    With more than ``max_views`` samples the solvers see ``max_views`` of them, evenly
    spread over the set (so the time stays linear in the views); the residuals that rank
    the methods are those of every sample."""
    setup = setup_of(model)
    if setup is None or rotations is None or len(q) < 3:
        return None
    rot = np.asarray(rotations, dtype=float)
    if rot.ndim == 2:
        rot = Rotation.from_rotvec(rot).as_matrix()
    q = model.check_joints(q)
    y = np.repeat(np.eye(4)[None], len(q), axis=0)
    y[:, :3, :3], y[:, :3, 3] = rot, measured
    ends = mount_elements(model, "camera"), mount_elements(model, "target")
    starts = (ends[0][0] if ends[0] else len(model.chains[model.head].elements),
              ends[1][0] if ends[1] else len(model.chains[model.arm].elements))
    h = _prefix(model, "camera", starts[0], q)
    a = _prefix(model, "target", starts[1], q)
    out, failed = [], {}
    sub = (np.arange(len(q)) if len(q) <= max_views else
           np.unique(np.linspace(0, len(q) - 1, max_views).round().astype(int)))
    for m in methods:
        part = slice(None) if m == CONSENSUS else sub  # the pairs use every view
        try:
            mc, mt = _solve(m, setup, h[part], a[part], y[part])
        except Exception as exc:  # noqa: BLE001 -- OpenCV raises cv2.error on degenerate data
            failed[m] = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            continue
        if not (np.isfinite(mc).all() and np.isfinite(mt).all()):
            failed[m] = "no finite answer"
            continue
        out.append(Estimate(m, mc, mt, *_residual(h, a, y, mc, mt)))
    if not out:
        return None
    out.sort(key=lambda e: e.cost)
    return ClosedForm(setup, out, starts, failed)


# ----- as a starting point ------------------------------------------------------------

def _origin(el: URDFJoint) -> np.ndarray:
    from viscal.robots.urdf import _origin_matrix
    return _origin_matrix(el.xyz, el.rpy)


def _put(model: RobotModel, values: np.ndarray, role: str, start: int, desired: np.ndarray,
         free: set[str]) -> bool:
    """Set the last mount element of ``role`` whose six correction parameters are all free
    (or, for the target, the fixture) so that the mount from ``start`` is ``desired``."""
    chain = model.chains[model.head if role == "camera" else model.arm].elements
    total = segment(model, role, start, values)
    f = model.fixture
    fixture_names = [f"{f.name}.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    if role == "target" and f.oriented and set(fixture_names) <= free:
        fix = segment(model, role, len(chain), values)
        pre = total @ _inv(fix)
        new = _inv(pre) @ desired
        from viscal.robots.urdf import _origin_matrix
        r0 = _origin_matrix((0, 0, 0), f.rpy0)
        corr = FixedTransform.from_matrix("c", _hom(r0[:3, :3].T @ new[:3, :3], np.zeros(3)))
        for k, v in zip(fixture_names, (*new[:3, 3], corr.rx, corr.ry, corr.rz)):
            values[model.index[k]] = v
        return True
    for k in reversed(range(start, len(chain))):
        el = chain[k]
        names = [f"{el.name}.{c}" for c in ("dx", "dy", "dz", "drx", "dry", "drz")]
        if not isinstance(el, URDFJoint) or not set(names) <= free:
            continue
        here = segment(model, role, k, values)
        pre = total @ _inv(here)
        post = segment(model, role, k + 1, values)
        corr = _inv(_origin(el)) @ _inv(pre) @ desired @ _inv(post)
        c = FixedTransform.from_matrix("c", corr)
        for n, v in zip(names, (c.x, c.y, c.z, c.rx, c.ry, c.rz)):
            values[model.index[n]] = v
        return True
    return False


def start_values(model: RobotModel, q: np.ndarray, measured: np.ndarray, rotations,
                 free: list[str], cf: ClosedForm | None = None) -> tuple[np.ndarray | None, ClosedForm | None]:
    """A starting parameter vector: ``model``'s values with the free mount corrections set
    to the best closed-form answer -- or None when there is none, no mount correction is
    free, or it explains the data no better than ``model`` itself (RMS position plus
    ``ROTATION_WEIGHT`` times RMS rotation). Returns (values or None, the closed form)."""
    cf = cf if cf is not None else estimate(model, q, measured, rotations)
    if cf is None:
        return None, None
    free_set = set(free)
    values = model.values.copy()
    best = cf.best
    moved = [_put(model, values, "camera", cf.starts[0], best.camera, free_set),
             _put(model, values, "target", cf.starts[1], best.target, free_set)]
    if not any(moved):
        return None, cf
    rot = np.asarray(rotations, dtype=float)
    rot = Rotation.from_rotvec(rot).as_matrix() if rot.ndim == 2 else rot

    def cost(v):
        pred = model.predict(q, v, orientation=True)
        dp = np.linalg.norm(pred.points - measured, axis=1)
        ang = Rotation.from_matrix(pred.rotations @ np.swapaxes(rot, 1, 2)).magnitude()
        return float(np.mean(dp ** 2) + ROTATION_WEIGHT ** 2 * np.mean(ang ** 2))

    return (values if cost(values) < cost(model.values) else None), cf


def cross_check(cf: ClosedForm, calibrated: RobotModel) -> dict:
    """How far the calibrated mounts are from the best closed-form ones (translation m,
    rotation rad), with every method's residual -- plain data for text and JSON."""
    best = cf.best
    far = {}
    for role, start, m in (("camera", cf.starts[0], best.camera), ("target", cf.starts[1], best.target)):
        t, r = difference(m, segment(calibrated, role, start))
        far[role] = {"translation": t, "rotation": r}
    return {"setup": cf.setup, "method": best.method, "from_calibrated": far,
            "methods": {e.method: {"rms_position": e.rms_position, "rms_rotation": e.rms_rotation}
                        for e in cf.estimates},
            "failed": dict(cf.failed)}


def cross_check_lines(check: dict) -> list[str]:
    """Text lines of :func:`cross_check` (mm and degrees, labelled)."""
    out = [f"Closed-form hand-eye cross-check ({check['setup']}, OpenCV {check['method']}, the "
           "lowest residual at the initial kinematics):"]
    for role, d in check["from_calibrated"].items():
        out.append(f"  calibrated {role} mount vs closed form: {d['translation'] * 1000:.2f} mm, "
                   f"{math.degrees(d['rotation']):.3f} deg")
    out.append("  residual of each method (rms mm / deg): " + ", ".join(
        f"{k} {v['rms_position'] * 1000:.2f}/{math.degrees(v['rms_rotation']):.3f}"
        for k, v in check["methods"].items()))
    for k, why in check.get("failed", {}).items():
        out.append(f"  {k} failed: {why}")
    own = check.get("calibrated")
    if own:
        b = check["methods"][check["method"]]
        out.append(f"  this calibration's training residual: {own['rms_position'] * 1000:.2f} mm / "
                   f"{math.degrees(own['rms_rotation']):.3f} deg")
        if b["rms_position"] < own["rms_position"] and b["rms_rotation"] < own["rms_rotation"]:
            out.append(f"  note: the closed form ({check['method']}) fits the training poses better "
                       "in both translation and rotation: the calibration's weighting or its "
                       "priors pull it away from them (see 'weighting' above; --weights floor "
                       "weighs every view alike)")
    return out
