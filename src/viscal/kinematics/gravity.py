"""Gravity torques on the joints of URDF chains, for the joint-compliance model.

A joint that is not infinitely stiff deflects under the gravity load of everything it
carries: the angle the links actually take is ``q + offset + c * tau(q)``, with ``c`` the
joint's compliance (rad per N m; m per N for a prismatic joint) and ``tau`` the gravity
torque (N m; force in N) about (along) its axis. This module computes ``tau`` for every
moving joint of the chains and every configuration at once.

Mass model: each chain element (a URDF joint) carries one lumped rigid :class:`Body` --
its child link and everything rigidly attached to it that is not further down the chain
(side branches such as gripper fingers or a force sensor, their own moving joints taken
at 0), folded into one mass (kg) and one centre of mass (m, in the child link's frame).
The torque on joint j is then the sum over the bodies at and after j:

    tau_j = z_j . sum_k (p_k - o_j) x (m_k g)     (revolute)
    tau_j = z_j . sum_k m_k g                     (prismatic)

with ``z_j``/``o_j`` the joint's axis and a point on it, ``p_k`` body k's centre of mass
(all in the chains' base frame) and ``g`` (m/s^2) gravity in that frame. Torques use the
nominal geometry (the URDF origins, no corrections, no offsets, no deflection): the
compliance effect is already first-order small, so ``tau`` depends on ``q`` only and is
computed once per configuration set. Units: SI throughout.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import AXES, Op, forward
from viscal.kinematics.elements import ChainSpec, URDFJoint

STANDARD_GRAVITY = 9.81  # m/s^2, along -z of the URDF root frame (REP-103)


@dataclass
class Body:
    """A lumped rigid body: ``mass`` (kg) with its centre of mass ``com`` (m) in the frame
    of the child link of the chain element that carries it."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        self.mass = float(self.mass)
        self.com = tuple(float(v) for v in self.com)
        if not (math.isfinite(self.mass) and self.mass >= 0):
            raise ModelError(f"a body's mass must be finite and >= 0 kg, got {self.mass}")
        if len(self.com) != 3 or not all(math.isfinite(v) for v in self.com):
            raise ModelError(f"a body's centre of mass must be three finite numbers, got {self.com}")


@dataclass
class Gravity:
    """Gravity ``g`` (m/s^2) in the chains' base frame and the lumped ``bodies`` by chain
    element name (an element without a body carries no mass). ``source`` says where the
    masses came from (``urdf``: the URDF's ``<inertial>`` elements; ``lumped``: 1 kg per
    moving link, see :func:`viscal.robots.urdf.gravity_from_urdf`)."""

    g: tuple[float, float, float] = (0.0, 0.0, -STANDARD_GRAVITY)
    bodies: dict[str, Body] = field(default_factory=dict)
    source: str = "urdf"

    def __post_init__(self):
        self.g = tuple(float(v) for v in self.g)
        if len(self.g) != 3 or not all(math.isfinite(v) for v in self.g):
            raise ModelError(f"gravity must be three finite numbers (m/s^2), got {self.g}")

    def check(self, chains: Sequence[ChainSpec]) -> None:
        """Refuse bodies on unknown elements and chains that are not URDF joints."""
        names = set()
        for spec in chains:
            for el in spec.elements:
                if not isinstance(el, URDFJoint):
                    raise ModelError(f"joint compliance needs URDF joints; chain {spec.name!r} "
                                     f"has element {el.name!r} of type {type(el).__name__}")
                names.add(el.name)
        unknown = sorted(set(self.bodies) - names)
        if unknown:
            raise ModelError(f"gravity bodies on elements that are in no chain: {', '.join(unknown)}")

    def torques(self, chains: Sequence[ChainSpec], joint_names: list[str],
                q: np.ndarray) -> np.ndarray:
        """Gravity torque (N m; N for prismatic joints) on every joint, (N, J), for
        configurations ``q`` (N, J) rad -- zero for joints of no chain."""
        q = np.asarray(q, dtype=float)
        col = {n: k for k, n in enumerate(joint_names)}
        g = np.asarray(self.g)
        tau = np.zeros(q.shape)
        for spec in chains:
            ops, motion, marks = _nominal_ops(spec, col)
            keep = sorted(set(motion.values()) | {m + a for m in marks for a in range(3)})
            slot = {k: r for r, k in enumerate(keep)}
            fr = forward(ops, np.zeros(0), q, keep=keep)
            mass = 0.0
            moment = np.zeros((q.shape[0], 3))  # sum of m_k p_k over the bodies so far, kg m
            for k in range(len(spec.elements) - 1, -1, -1):
                el = spec.elements[k]
                body = self.bodies.get(el.name)
                if body is not None and body.mass > 0:
                    s = slot[marks[k]]
                    com = fr.origin[:, s] + sum(c * fr.axis[:, s + a]
                                                for a, c in enumerate(body.com))
                    mass += body.mass
                    moment += body.mass * com
                if k in motion and mass > 0:
                    s = slot[motion[k]]
                    z, o = fr.axis[:, s], fr.origin[:, s]
                    if el.kind == "prismatic":
                        t = mass * (z @ g)
                    else:
                        t = np.einsum("ni,ni->n", z, np.cross(moment - mass * o, g))
                    tau[:, col[el.joint]] = t
        return tau


def _nominal_ops(spec: ChainSpec, col: dict[str, int]):
    """The chain's operations at its nominal geometry (corrections and offsets left out),
    with three zero translations after every element whose recorded axes are the child
    frame's x, y, z columns: (ops, {element: motion op index}, [element: first marker])."""
    ops: list[Op] = []
    motion: dict[int, int] = {}
    marks: list[int] = []
    for k, el in enumerate(spec.elements):
        for kind, axis, fname, carries, const in el.op_specs():
            if carries:
                motion[k] = len(ops)
                ops.append(Op(kind=kind, axis=AXES[axis], joint=col[el.joint]))
            elif fname is None:
                ops.append(Op(kind=kind, axis=AXES[axis], const=const))
        marks.append(len(ops))
        ops += [Op(kind="t", axis=a) for a in range(3)]
    return ops, motion, marks
