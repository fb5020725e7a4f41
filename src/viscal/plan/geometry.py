"""Coarse geometry for pose planning: capsules, segment distances, the robot's link polylines.

A *capsule* is the set of points within a radius of a line segment. The planner models the
arm as a polyline through the origins of its elementary operations (every DH ``d`` and ``a``
translation is a straight piece of link) swept by a radius, the body (torso, head) as a few
capsules fixed in the base (chest) frame, and the fixture as a sphere. Two capsules touch
when the distance between their segments is below the sum of their radii, so every check is
a segment-segment distance, computed here batched over configurations and segments.

Units: m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viscal.kinematics.chain import forward
from viscal.kinematics.model import RobotModel

_EPS = 1e-12  # relative threshold below which two segments count as parallel


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance between segments [p1, q1] and [p2, q2] (arrays (..., 3), broadcast), (...,).

    The closest points are found in closed form (Ericson, *Real-Time Collision Detection*,
    5.1.9), with degenerate (zero-length) segments handled as points."""
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    a, e, f, c, b = np.broadcast_arrays(a, e, f, c, b)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        # a segment is a point only when its length is exactly zero: a short segment (a
        # squared length below any threshold) is still solved as a segment, so its far end
        # is not lost (the divisions below stay within [0, 1] after clipping)
        seg1, seg2 = a > 0, e > 0
        a_ = np.where(seg1, a, 1.0)
        e_ = np.where(seg2, e, 1.0)
        # s on segment 1 for the closest points of the two infinite lines (0 if parallel)
        s = np.where(denom > _EPS * a * e, (b * f - c * e) / denom, 0.0)
        s = np.where(seg1, np.clip(s, 0.0, 1.0), 0.0)
        # segment 2 a point: the closest point of segment 1 to it
        s = np.where(~seg2 & seg1, np.clip(-c / a_, 0.0, 1.0), s)
        t = np.where(seg2, (b * s + f) / e_, 0.0)
        # t outside [0, 1]: clamp it and recompute s for that end of segment 2
        t_c = np.clip(t, 0.0, 1.0)
        s = np.where((t != t_c) & seg1, np.clip((t_c * b - c) / a_, 0.0, 1.0), s)
        t = t_c
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    return np.linalg.norm(c1 - c2, axis=-1)


def point_segment_distance(x: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from points ``x`` to segments [p, q] (broadcast (..., 3)), (...,)."""
    return segment_distance(x, x, p, q)


@dataclass
class Capsule:
    """A capsule fixed in the base (chest) frame: segment ``a``-``b`` (m) and ``radius`` (m)."""

    name: str
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float


def chain_frames_of(model: RobotModel, q: np.ndarray, chain: str, params: np.ndarray | None = None,
                    keep: bool = True):
    """Frames of any chain of ``model`` (an arm of several, or the head) at ``q`` (N, J) rad,
    with the joints deflected by compliance as the model's prediction sees them."""
    p = model.values if params is None else params
    q, _ = model._deflected(model.check_joints(q), p)
    rot0, pos0 = model.start_frames(chain, q)  # a pose-only chain starts at the flange
    return forward(model.ops(chain), p, q, rot0, pos0, keep=keep)


def chain_points(model: RobotModel, q: np.ndarray, chain: str, params: np.ndarray | None = None):
    """Link polyline of ``chain`` for configurations ``q`` (N, J): points (N, K+1, 3) in the
    base frame -- the base origin, then the frame origin after every translation operation
    -- and, for each of the K segments, the index of the chain element it belongs to."""
    p = model.values if params is None else params
    frames = chain_frames_of(model, q, chain, p, keep=True)
    ops = model.ops(chain)
    elem_of_op = []
    for k, el in enumerate(model.chains[chain].elements):
        elem_of_op += [k] * len(el.op_specs())
    trans = [i for i, op in enumerate(ops) if op.kind == "t"]
    n = frames.origin.shape[0]
    pts = np.concatenate([np.zeros((n, 1, 3)), frames.origin[:, trans]], axis=1)
    return pts, np.array([elem_of_op[i] for i in trans], dtype=int)
