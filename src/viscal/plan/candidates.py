"""Candidate configurations for pose planning, and the checks that make a pose usable.

A candidate is drawn uniformly within the joint limits less a margin and kept when all of
these hold (every check batched over the candidates):

* **in view** -- the whole fixture ball is inside the camera's field of view (the centre's
  angle from the optical axis, plus the ball's angular radius, within the half field of
  view), at a usable distance along the line of sight (:class:`viscal.sim.truth.View`:
  0.35-1.2 m), and in front of the chest;
* **facing** -- the ball faces the camera: the angle between the fixture's offset from the
  hand frame (the direction the ball stands off the hand, ``R_hand P_e``) and the direction
  from the ball to the eye is at most ``max_facing`` (rad; default pi/2, 90 deg: the camera
  sees the ball's outer half, the hand and the mount behind the ball's centre); beyond it
  the camera looks at the ball past the hand that carries it, which then covers part of it;
* **not occluded** -- the line of sight from the eye to the ball (ending one ball radius
  short of its centre) clears every arm capsule;
* **no collision** -- the arm's capsules from ``body_check_from`` on (the links past the
  shoulder), and the fixture ball, clear the torso capsule and the head capsule (the neck
  chain's links past the neck-yaw row, moving with the head) by ``clearance``; the hand and
  the ball clear the upper arm.

The capsule approximation (``viscal.plan.geometry``): each arm link is the polyline through
the origins of its DH translations (``d`` then ``a``) swept by ``link_radius`` (the hand by
``hand_radius``); the torso is one vertical capsule below the chest origin; the head is the
neck chain's polyline from the neck-pitch row to the eye, swept by ``head_radius``. It is
coarse on purpose -- enough to throw out poses that put the arm through the body or in
front of the ball, not a substitute for the robot's own collision checker. Self-collision
between neighbouring arm links (the elbow folding) is left to the joint limits; the lower
body, the other arm and the environment are not modelled.

Several arms (:attr:`RobotModel.fixtures`): the checks are of one ``target`` -- its arm's
links, its fixture -- and candidates for a target are drawn with every other arm parked
(:func:`viscal.plan.generate.park`: straight out to the side, out of view), as they are
collected; the parked arms are not modelled in the checks.

Units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.model import RobotModel
from viscal.plan.geometry import Capsule, chain_frames_of, chain_points, segment_distance
from viscal.sim.truth import View

CHECKS = ("view", "facing", "occlusion", "collision")


def park(model: RobotModel, q: np.ndarray, target: int) -> np.ndarray:
    """Every arm but ``target``'s parked (:func:`viscal.plan.generate.park`)."""
    from viscal.plan.generate import park as _park  # the capture stage's parking pose

    return _park(model, q, target)


def _torso() -> tuple[Capsule, ...]:
    # Robonaut-sized torso: 15 cm radius, from just below the shoulders 55 cm down, its axis
    # 5 cm behind the chest origin (the shoulders are 30 cm to each side of the origin).
    return (Capsule("torso", (-0.05, 0.0, -0.05), (-0.05, 0.0, -0.55), 0.15),)


@dataclass
class Workspace:
    """Where a calibration pose may be; see the module docstring. Lengths m, angles rad."""

    margin: float = 0.05
    view: View = field(default_factory=View)
    max_facing: float = math.pi / 2
    link_radius: float = 0.05
    hand_radius: float = 0.04
    head_radius: float = 0.10
    body: tuple[Capsule, ...] = field(default_factory=_torso)
    clearance: float = 0.02
    body_check_from: int = 2   # arm chain element index from which links are checked
    head_from: int = 2         # neck chain element index from which links form the head
    upper_arm: int = 3         # arm chain element holding the upper arm link
    hand_from: int = -1        # arm chain element(s) from which links are the hand (last)

    def __post_init__(self):
        if self.margin < 0:
            raise CalibrationError(f"joint-limit margin must be >= 0 rad, got {self.margin}")
        if not 0 < self.max_facing <= math.pi:
            raise CalibrationError(f"max facing angle must be in (0, pi] rad, got {self.max_facing:g}")


@dataclass
class CandidateSet:
    """Usable configurations ``q`` (N, J) rad and the check statistics of the draw:
    ``drawn`` configurations, ``rejected[check]`` how many each check removed (in order);
    ``target`` (N,) the target index each candidate is for (None: all the primary)."""

    q: np.ndarray
    drawn: int
    rejected: dict[str, int]
    target: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.q)

    @property
    def targets(self) -> np.ndarray:
        """(N,) target index of every candidate (0 without several targets)."""
        return np.zeros(len(self.q), dtype=int) if self.target is None else self.target

    @staticmethod
    def join(sets: list["CandidateSet"]) -> "CandidateSet":
        """The candidates of several targets together (draw statistics summed)."""
        rej = {k: sum(c.rejected.get(k, 0) for c in sets) for k in CHECKS}
        return CandidateSet(np.concatenate([c.q for c in sets]), sum(c.drawn for c in sets), rej,
                            np.concatenate([c.targets for c in sets]))


def check(model: RobotModel, q: np.ndarray, ws: Workspace | None = None,
          params: np.ndarray | None = None, target: int = 0) -> dict[str, np.ndarray]:
    """Each check's pass mask (N,) for configurations ``q`` (N, J) of target ``target``
    (its arm, its fixture): keys ``CHECKS`` and ``limits``. The ``view`` mask is computed
    for every configuration; the other checks are only meaningful (and only evaluated)
    where the fixture is in view."""
    ws = ws or Workspace()
    p = model.values if params is None else np.asarray(params, float)
    q = model.check_joints(q)
    n = len(q)
    lo = model.joint_limits[:, 0] + ws.margin
    hi = model.joint_limits[:, 1] - ws.margin
    out = {"limits": np.all((q >= lo) & (q <= hi), axis=1)}
    arm = model.arms[target]
    head_f = chain_frames_of(model, q, model.head, p, keep=False)
    base_pts = model.hand_point_base(q, p, target=target)
    eye_pts = np.einsum("nji,nj->ni", head_f.rot, base_pts - head_f.pos)
    radius = float(model.fixtures[target].radius)
    v = ws.view
    x, y, z = eye_pts.T
    dist = np.linalg.norm(eye_pts, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ang = np.arcsin(np.clip(radius / np.maximum(dist, radius), 0.0, 1.0))
        in_view = ((z > v.z_min) & (z < v.z_max)
                   & (np.abs(np.arctan2(x, z)) + ang < v.half_fov_x)
                   & (np.abs(np.arctan2(y, z)) + ang < v.half_fov_y)
                   & (base_pts[:, 0] > v.front_min))
    out["view"] = in_view
    for k in CHECKS[1:]:
        out[k] = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(in_view)
    if idx.size == 0:
        return out
    qv = q[idx]
    ball = base_pts[idx]
    arm_pts, arm_el = chain_points(model, qv, arm, p)
    head_pts, head_el = chain_points(model, qv, model.head, p)
    eye = head_pts[:, -1]
    hand = arm_pts[:, -1]
    # facing: fixture stand-off direction against the direction to the eye
    off = ball - hand
    to_eye = eye - ball
    with np.errstate(divide="ignore", invalid="ignore"):
        cosang = np.einsum("ni,ni->n", off, to_eye) / (np.linalg.norm(off, axis=1)
                                                       * np.linalg.norm(to_eye, axis=1))
    facing = np.where(np.linalg.norm(off, axis=1) > 1e-9, cosang >= math.cos(ws.max_facing), True)
    # arm segments and their radii
    a0, a1 = arm_pts[:, :-1], arm_pts[:, 1:]
    n_el = len(model.chains[arm].elements)
    hand_el = ws.hand_from % n_el
    rad = np.where(arm_el >= hand_el, ws.hand_radius, ws.link_radius)
    # occlusion: the line of sight, stopped one ball radius short of the centre
    sight = ball - eye
    slen = np.linalg.norm(sight, axis=1, keepdims=True)
    end = eye + sight * np.clip(1.0 - radius / np.maximum(slen, 1e-9), 0.0, 1.0)
    d_sight = segment_distance(eye[:, None], end[:, None], a0, a1)
    clear_sight = np.all(d_sight > rad[None, :], axis=1)
    # collision: arm links past the shoulder and the ball against torso and head
    checked = arm_el >= ws.body_check_from
    ca0, ca1, crad = a0[:, checked], a1[:, checked], rad[checked]
    ok = np.ones(len(idx), dtype=bool)
    for cap in ws.body:
        ta, tb = np.asarray(cap.a, float), np.asarray(cap.b, float)
        d = segment_distance(ca0, ca1, ta, tb)
        ok &= np.all(d > crad[None, :] + cap.radius + ws.clearance, axis=1)
        ok &= segment_distance(ball, ball, ta, tb) > radius + cap.radius + ws.clearance
    hsel = head_el >= ws.head_from
    h0, h1 = head_pts[:, :-1][:, hsel], head_pts[:, 1:][:, hsel]
    if h0.shape[1]:
        d = segment_distance(ca0[:, :, None], ca1[:, :, None], h0[:, None], h1[:, None])
        ok &= np.all(d > crad[None, :, None] + ws.head_radius + ws.clearance, axis=(1, 2))
        d = segment_distance(ball[:, None], ball[:, None], h0, h1)
        ok &= np.all(d > radius + ws.head_radius + ws.clearance, axis=1)
    upper = arm_el == ws.upper_arm
    handsel = arm_el >= hand_el
    if upper.any() and handsel.any():
        u0, u1 = a0[:, upper], a1[:, upper]
        d = segment_distance(a0[:, handsel][:, :, None], a1[:, handsel][:, :, None],
                             u0[:, None], u1[:, None])
        ok &= np.all(d > ws.hand_radius + ws.link_radius + ws.clearance, axis=(1, 2))
        d = segment_distance(ball[:, None], ball[:, None], u0, u1)
        ok &= np.all(d > radius + ws.link_radius + ws.clearance, axis=1)
    out["facing"][idx] = facing
    out["occlusion"][idx] = clear_sight
    out["collision"][idx] = ok
    return out


def usable(model: RobotModel, q: np.ndarray, ws: Workspace | None = None,
           params: np.ndarray | None = None, target: int = 0) -> np.ndarray:
    """Mask (N,) of configurations that pass every check and the joint limits."""
    c = check(model, q, ws, params, target)
    return c["limits"] & c["view"] & c["facing"] & c["occlusion"] & c["collision"]


def generate(model: RobotModel, n: int, rng: np.random.Generator, ws: Workspace | None = None,
             max_draws: int = 5_000_000, batch: int = 20_000,
             target: int | None = None) -> CandidateSet:
    """``n`` usable configurations drawn uniformly within the joint limits less the margin.

    With several targets: ``target`` (an index) draws for that target only, with the other
    arms parked; None draws ``n`` for every target (``n`` x targets candidates, in target
    order, :attr:`CandidateSet.target` saying which)."""
    if target is None:
        if len(model.fixtures) == 1:
            return generate(model, n, rng, ws, max_draws, batch, 0)
        return CandidateSet.join([generate(model, n, rng, ws, max_draws, batch, k)
                                  for k in range(len(model.fixtures))])
    several = len(model.fixtures) > 1
    ws = ws or Workspace()
    if n < 1:
        raise CalibrationError(f"the number of candidates must be at least 1, got {n}")
    lo = model.joint_limits[:, 0] + ws.margin
    hi = model.joint_limits[:, 1] - ws.margin
    if np.any(hi <= lo):
        bad = [model.joint_names[j] for j in np.flatnonzero(hi <= lo)]
        raise CalibrationError(f"joint-limit margin {ws.margin} rad leaves no range for {', '.join(bad)}")
    found: list[np.ndarray] = []
    rejected = {k: 0 for k in CHECKS}
    count = drawn = 0
    while count < n:
        if drawn >= max_draws:
            raise CalibrationError(f"found only {count} of {n} usable configurations after {drawn} "
                                   "random draws: check the joint limits, camera and workspace")
        qb = rng.uniform(lo, hi, size=(batch, len(lo)))
        if several:
            qb = park(model, qb, target)
        drawn += batch
        c = check(model, qb, ws, target=target)
        alive = np.ones(batch, dtype=bool)
        for k in CHECKS:
            rejected[k] += int((alive & ~c[k]).sum())
            alive &= c[k]
        found.append(qb[alive])
        count += int(alive.sum())
    q = np.concatenate(found)
    extra = len(q) - n
    if extra:  # do not count the surplus of the last batch as drawn
        q = q[:n]
    return CandidateSet(q=q, drawn=drawn, rejected=rejected,
                        target=np.full(len(q), target, dtype=int) if several else None)
