"""Inverse kinematics on a hand-eye model: the joint angles that put a target where the
head sees something (the paper's IV-D, reaching for a wrench the head sees).

The goal is a point ``y`` (3,) m in the eye (camera) frame -- or a pose, a point and a
rotation (3, 3) of the target frame in the eye frame. The unknowns are the joints of the
chosen target's arm chain; every other joint (the head's, the other arms') stays at the
value of ``near``, the configuration the head saw the goal from. The model's own
prediction (:meth:`~viscal.kinematics.model.RobotModel.predict`) is what is inverted, so
everything a calibration put into it -- joint offsets, geometry, mounts, compliance, the
stereo rig's errors -- is used: a calibrated model sends the hand to where the calibrated
robot *believes* the eyes see the goal.

Solver: damped least squares (Levenberg-Marquardt on the joints) on the model's analytic
joint Jacobians (``d_joints``; for poses the rotation columns are the joint axes in the
eye frame), all restarts advanced together as one (R, ...) batch. Each step solves
``(J J^T + lambda^2 I) u = e - J z`` and moves by ``dq = J^T u + z``, where
``z = gain (near - q)`` pulls the redundant directions towards ``near`` (the null-space
term vanishes in the limit, so it never biases the reached point). Joint limits: a joint
at a bound whose step points outward is frozen for that step (its column removed), and
every step is clipped into the limits. The damping of each restart grows when a step
does not lower its error and shrinks when it does.

Among the restarts that reach the goal (position within ``tol`` m, rotation within
``rot_tol`` rad) the one nearest ``near`` (joint-space distance) wins. When none does,
:class:`ReachError` says why: the arm's closest approach is ``gap`` m away and, when the
closest restart ended with joints held at their limits pushing outward, which ones.
Units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ViscalError
from viscal.kinematics.chain import forward, point_jacobian
from viscal.kinematics.model import RobotModel


GRACE = 10  # steps the others get once one restart has met the tolerances


class ReachError(ViscalError):
    """The goal cannot be reached: ``gap`` m is the closest the arm gets (and ``rot_gap``
    rad the rotation left, for a pose); ``limits`` names the joints held at a limit at
    that closest approach (empty: the goal is simply out of reach)."""

    def __init__(self, message: str, gap: float = math.nan, rot_gap: float = math.nan,
                 limits: tuple[str, ...] = (), q: np.ndarray | None = None):
        super().__init__(message)
        self.gap, self.rot_gap, self.limits, self.q = gap, rot_gap, tuple(limits), q


@dataclass
class Options:
    """Solver settings: ``restarts`` (the start at ``near`` plus random ones, uniform
    within the limits), ``seed`` for those, ``tol`` (m) and ``rot_tol`` (rad) of the
    reached pose, ``max_iter`` steps, the initial damping ``damping`` (m; lambda in
    ``J J^T + lambda^2 I``), ``gain`` of the pull towards ``near`` (per step, 0..1)."""

    restarts: int = 8
    seed: int = 0
    tol: float = 1e-7
    rot_tol: float = 1e-6
    max_iter: int = 200
    damping: float = 0.001
    gain: float = 0.05


@dataclass
class Reached:
    """A solution: the whole configuration ``q`` (J,) rad (the arm's joints solved, the
    others as in ``near``), the reached point ``point`` (3,) in the eye frame and its
    ``error`` (m) from the goal, the rotation error ``rot_error`` (rad; NaN for a point
    goal), the joints within 1e-9 of a limit ``at_limits``, ``iterations``, how many of
    the restarts reached the goal, and the joint-space ``distance`` (rad) from ``near``.
    ``sigma`` (m, the predicted RMS distance of the real hand from the goal, sqrt of the
    trace of the reached point's covariance) and
    ``sigma_axes`` (3,) (eye frame) come from a calibration's posterior covariance
    (:func:`viscal.reach.uncertainty.point_sigma`), NaN without one."""

    q: np.ndarray
    point: np.ndarray
    error: float
    rot_error: float
    at_limits: list[str]
    iterations: int
    solved_restarts: int
    restarts: int
    distance: float
    sigma: float = math.nan
    sigma_axes: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    joint_names: list[str] = field(default_factory=list)


def arm_joints(model: RobotModel, target: int = 0) -> np.ndarray:
    """Indices (into the model's joints) of target ``target``'s arm chain."""
    if model.pose_only:
        raise ReachError(f"model {model.name!r} is pose-only (its 'joints' are the flange "
                         "pose): there are no joint angles to solve for")
    names = model.joints_of(model.arms[target])
    if not names:
        raise ReachError(f"model {model.name!r}: the chain {model.arms[target]!r} carrying "
                         "the target has no moving joint (nothing to reach with: a camera "
                         "on the same arm, or a fixed target)")
    return np.array([model.joint_names.index(n) for n in names], dtype=int)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (R, 3) of rotations (R, 3, 3) (angle up to pi)."""
    w = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    s = np.linalg.norm(w, axis=1) / 2
    c = (np.trace(r, axis1=1, axis2=2) - 1) / 2
    ang = np.arctan2(s, c)
    out = np.zeros_like(w)
    small = s < 1e-12
    big = ~small
    out[big] = w[big] * (ang[big] / (2 * s[big]))[:, None]
    near_pi = small & (c < 0)
    for i in np.flatnonzero(near_pi):  # a half turn: the axis from the symmetric part
        m = (r[i] + np.eye(3)) / 2
        k = int(np.argmax(np.diag(m)))
        axis = m[:, k] / math.sqrt(max(m[k, k], 1e-300))
        out[i] = math.pi * axis
    return out


class _Problem:
    """The residuals and Jacobians of a goal at a batch of arm configurations (R, n).

    The head (and every joint off the arm) stays at ``near``, so its frame is computed
    once; the arm's chain runs once per step with its joint frames recorded, which gives
    the point's Jacobian (``z x (p - o)`` per joint) and, for a pose, the rotation's (the
    joint axes), both rotated into the eye frame, then through the camera's strain or the
    stereo rig when the model has one -- the same arithmetic as
    :meth:`~viscal.kinematics.model.RobotModel.predict`, less the parameter columns. A
    model with joint compliance (its angles deflect with the configuration) is solved
    through :meth:`predict` itself."""

    def __init__(self, model, goal_point, goal_rot, target, arm, near):
        self.model, self.target, self.arm = model, target, arm
        self.goal = np.asarray(goal_point, dtype=float)
        self.goal_rot = None if goal_rot is None else np.asarray(goal_rot, dtype=float)
        self.near = near
        p = model.values
        self.ops = model.target_ops(target)
        self.joint_ops = [k for k, op in enumerate(self.ops) if op.joint is not None]
        col = {int(j): c for c, j in enumerate(arm)}
        self.to_joint = np.zeros((len(self.joint_ops), len(arm)))
        self.is_rot = np.zeros(len(self.joint_ops), dtype=bool)
        for k, opk in enumerate(self.joint_ops):
            op = self.ops[opk]
            if op.joint in col:
                self.to_joint[k, col[op.joint]] = op.scale
            self.is_rot[k] = op.kind == "r"
        self.fast = not model._compliance
        q_near, _ = model._deflected(near[None], p)
        head = model.frames(model.head, q_near, p)
        self.head_rot, self.head_pos = head.rot[0], head.pos[0]
        self.strain = None if model.strain is None else np.eye(3) + model._strain_matrix(p)
        self.rig = None
        if model.rig is not None:
            from viscal.kinematics.elements import StereoRig
            idx = [model.index[f"{model.rig.name}.{f}"] for f in StereoRig.FIELDS]
            self.rig = (model.rig.nominal, p[idx])

    def _arm(self, q: np.ndarray, keep: bool):
        """The target's chain at configurations ``q`` from its start frame (a pose-only
        arm's flange), its joint frames recorded with ``keep``."""
        rot0, pos0 = self.model.start_frames(self.model.arms[self.target], q)
        return forward(self.ops, self.model.values, q, rot0, pos0,
                       keep=self.joint_ops if keep else False)

    def full(self, x: np.ndarray) -> np.ndarray:
        q = self.near[None].repeat(len(x), axis=0)
        q[:, self.arm] = x
        return q

    def __call__(self, x: np.ndarray, jacobian: bool):
        """(residuals (R, 3 or 6), Jacobians (R, 3 or 6, n) or None, eye points (R, 3))."""
        if not self.fast:
            return self._predicted(x, jacobian)
        pose = self.goal_rot is not None
        fr = self._arm(self.full(x), jacobian or pose)
        r_t = self.head_rot.T
        y = (fr.pos - self.head_pos) @ self.head_rot  # R_h^T (p - o_h), row by row
        jac = None
        if jacobian:
            jb = point_jacobian(fr, [self.ops[k] for k in self.joint_ops], fr.pos, self.is_rot)
            jac = r_t @ (jb @ self.to_joint)  # (R, 3, n)
        if self.strain is not None:
            y = y @ self.strain.T
            jac = None if jac is None else self.strain @ jac
        if self.rig is not None:
            from viscal.kinematics.stereo import measure_jacobians
            y, d_y, _ = measure_jacobians(y, *self.rig)
            jac = None if jac is None else d_y @ jac
        e = self.goal[None] - y
        if pose:
            rot = r_t @ fr.rot
            w = _rotvec(self.goal_rot[None] @ np.swapaxes(rot, 1, 2))
            e = np.concatenate([e, w], axis=1)
            if jacobian:
                axes = (r_t @ np.swapaxes(fr.axis, 1, 2)) * self.is_rot  # (R, 3, K)
                jac = np.concatenate([jac, axes @ self.to_joint], axis=1)
        return e, jac, y

    def _predicted(self, x, jacobian):
        m = self.model
        pose = self.goal_rot is not None
        q = self.full(x)
        pred = m.predict(q, jacobian=jacobian, orientation=pose, target=self.target)
        e = self.goal[None] - pred.points
        jac = pred.d_joints[:, :, self.arm] if jacobian else None
        if pose:
            w = _rotvec(self.goal_rot[None] @ np.swapaxes(pred.rotations, 1, 2))
            e = np.concatenate([e, w], axis=1)
            if jacobian:
                qd, _ = m._deflected(q, m.values)
                fr = self._arm(qd, True)
                axes = (self.head_rot.T @ np.swapaxes(fr.axis, 1, 2)) * self.is_rot
                jac = np.concatenate([jac, axes @ self.to_joint], axis=1)
        return e, jac, pred.points


def reach(model: RobotModel, point, near=None, rotation=None, target: int = 0,
          options: Options | None = None) -> Reached:
    """The configuration that puts target ``target``'s point (its fixture centre, or a
    tool point: :mod:`viscal.reach.tool`) at ``point`` (3,) m in the eye frame -- and, with
    ``rotation`` (3, 3), the target frame at that orientation in the eye frame. ``near``
    (J,) rad: the configuration to stay close to and the one the other joints (the
    head's) keep; default the middle of the limits. Raises :class:`ReachError` when no
    restart gets there (see the module doc)."""
    opts = options or Options()
    point = np.asarray(point, dtype=float).reshape(-1)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise ReachError(f"the goal must be 3 finite coordinates (m, eye frame), got {point}")
    if rotation is not None:
        rotation = np.asarray(rotation, dtype=float)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3),
                                                       atol=1e-6):
            raise ReachError("the goal rotation must be a 3x3 rotation matrix")
    lim = model.joint_limits
    if near is None:
        near = lim.mean(axis=1)
    near = np.asarray(near, dtype=float).reshape(-1)
    if near.shape != (len(model.joint_names),) or not np.isfinite(near).all():
        raise ReachError(f"model {model.name!r}: --near must give {len(model.joint_names)} "
                         f"finite joint values ({', '.join(model.joint_names)}), got "
                         f"{near.size}")
    if target < 0 or target >= len(model.fixtures):
        raise ReachError(f"model {model.name!r} has no target {target}")
    arm = arm_joints(model, target)
    lo, hi = lim[arm, 0], lim[arm, 1]
    prob = _Problem(model, point, rotation, target, arm, near)
    goal_near = np.clip(near[arm], lo, hi)
    n_r = max(1, int(opts.restarts))
    rng = np.random.default_rng(opts.seed)
    starts = goal_near[None].repeat(n_r, axis=0)
    starts[1:] = rng.uniform(lo, hi, size=(n_r - 1, len(arm)))
    x, e, jac, it = _solve(prob, starts, lo, hi, goal_near, opts, rotation is not None)
    if not _converged(e, opts).any():
        # a goal at the edge of the workspace: a second round, four times as many starts
        more = rng.uniform(lo, hi, size=(4 * n_r, len(arm)))
        x2, e2, jac2, it2 = _solve(prob, more, lo, hi, goal_near, opts, rotation is not None)
        x, e, jac = (np.concatenate([a, b]) for a, b in ((x, x2), (e, e2), (jac, jac2)))
        it, n_r = it + it2, 5 * n_r
    q_full = prob.full(x)
    # the answer checked by the model's own prediction (whatever path the steps took)
    prob.fast = False
    e, _, points = prob(x, False)
    pos_err = np.linalg.norm(e[:, :3], axis=1)
    rot_err = np.linalg.norm(e[:, 3:], axis=1) if rotation is not None else np.zeros(n_r)
    ok = (pos_err <= opts.tol) & (rot_err <= opts.rot_tol)
    names = [model.joint_names[j] for j in arm]
    if not ok.any():
        best = int(np.argmin(pos_err + 0.1 * rot_err))
        held = _held(jac[best], e[best], x[best], lo, hi, names)
        gap, rgap = float(pos_err[best]), float(rot_err[best]) if rotation is not None else math.nan
        what = f"out of reach by {_length(gap)}" + (
            f" and {math.degrees(rgap):.1f} deg" if rotation is not None and rgap > opts.rot_tol
            else "")
        if held:
            what = f"{what}: at a joint limit: {', '.join(held)}"
        raise ReachError(f"{what} (the closest of {n_r} starts; goal {_fmt(point)} m in the eye "
                         "frame)", gap=gap, rot_gap=rgap, limits=held, q=q_full[best].copy())
    dist = np.linalg.norm(x - near[arm], axis=1)
    best = int(np.flatnonzero(ok)[np.argmin(dist[ok])])
    at = [names[k] for k in np.flatnonzero((x[best] - lo < 1e-9) | (hi - x[best] < 1e-9))]
    return Reached(q=q_full[best].copy(), point=points[best].copy(), error=float(pos_err[best]),
                   rot_error=float(rot_err[best]) if rotation is not None else math.nan,
                   at_limits=at, iterations=it, solved_restarts=int(ok.sum()), restarts=n_r,
                   distance=float(dist[best]), joint_names=list(model.joint_names))


def _solve(prob, x, lo, hi, near, opts: Options, pose: bool):
    """Damped least squares from starts ``x`` (R, n) together: (x, residuals, Jacobians,
    steps taken). A restart stops when it meets the tolerances or stalls (its damping at
    the maximum, or five steps in a row that lower its squared error by less than 1e-6 of
    itself); all stop when the first (the start at ``near``) meets them, or ``GRACE``
    steps after any other did."""
    x = x.copy()
    e, jac, _ = prob(x, True)
    cost = _cost(e, pose)
    lam = np.full(len(x), float(opts.damping))
    done = _converged(e, opts)
    slow = np.zeros(len(x), dtype=int)
    it, first = 0, None
    for it in range(1, opts.max_iter + 1):
        if done.any() and first is None:
            first = it
        if done[0] or (done | (lam >= 1e3) | (slow >= 5)).all() or (
                first is not None and it >= first + GRACE):
            break
        step = _steps(jac, e, x, lo, hi, lam, near, opts.gain * (~done))
        x_new = np.clip(x + step, lo, hi)
        e_new, jac_new, _ = prob(x_new, True)
        cost_new = _cost(e_new, pose)
        better = (cost_new < cost) & ~done
        slow = np.where(better & (cost - cost_new < 1e-6 * cost), slow + 1,
                        np.where(better, 0, slow))
        x[better], e[better], jac[better], cost[better] = (x_new[better], e_new[better],
                                                           jac_new[better], cost_new[better])
        lam = np.where(better, np.maximum(lam / 10, 1e-5), np.minimum(lam * 10, 1e3))
        done = done | _converged(e, opts)
    return x, e, jac, it


def _length(v: float) -> str:
    return f"{100 * v:.1f} cm" if v >= 0.01 else f"{1000 * v:.2g} mm"


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _cost(e: np.ndarray, pose: bool) -> np.ndarray:
    # rotations weighted as 10 cm of lever (a pose goal's metres and radians in one sum)
    if not pose:
        return np.einsum("ri,ri->r", e, e)
    return np.einsum("ri,ri->r", e[:, :3], e[:, :3]) + 0.01 * np.einsum("ri,ri->r", e[:, 3:],
                                                                          e[:, 3:])


def _converged(e: np.ndarray, opts: Options) -> np.ndarray:
    ok = np.linalg.norm(e[:, :3], axis=1) <= 0.3 * opts.tol
    if e.shape[1] > 3:
        ok &= np.linalg.norm(e[:, 3:], axis=1) <= 0.3 * opts.rot_tol
    return ok


def _free_mask(jac, e, x, lo, hi):
    """(R, n) True where a joint may move: not at a bound with the descent pointing out."""
    g = np.einsum("rij,ri->rj", jac, e)  # the steepest-descent direction J^T e
    at_lo, at_hi = x - lo < 1e-12, hi - x < 1e-12
    return ~((at_lo & (g < 0)) | (at_hi & (g > 0)))


def _steps(jac, e, x, lo, hi, lam, near, gain) -> np.ndarray:
    """Damped least-squares steps (R, n) with frozen outward-pushing joints and the
    null-space pull ``z = gain (near - x)``."""
    free = _free_mask(jac, e, x, lo, hi)
    jf = jac * free[:, None, :]
    # the pull fades with the error (its second-order effect on the point must not stall
    # the convergence): full at 5 cm and more
    fade = np.minimum(1.0, np.linalg.norm(e[:, :3], axis=1) / 0.05)
    z = (gain * fade)[:, None] * (near[None] - x) * free
    rhs = e - np.einsum("rij,rj->ri", jf, z)
    a = jf @ np.swapaxes(jf, 1, 2) + (lam ** 2)[:, None, None] * np.eye(e.shape[1])
    try:
        u = np.linalg.solve(a, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:  # a singular arm (a rank-deficient J and tiny damping)
        u = (np.linalg.pinv(a) @ rhs[:, :, None])[:, :, 0]
    return np.einsum("rij,ri->rj", jf, u) + z


def _held(jac, e, x, lo, hi, names) -> tuple[str, ...]:
    """The joints at a limit that the descent pushes outward (at the closest approach)."""
    free = _free_mask(jac[None], e[None], x[None], lo, hi)[0]
    return tuple(names[k] for k in np.flatnonzero(~free))
