"""What makes a calibration's repeated predictions cheap: Jacobian plans and remembered
predictions of a :class:`~viscal.kinematics.model.RobotModel`.

A calibration asks a model for the same kind of Jacobian -- with respect to the same free
parameters -- dozens of times, and for the same points more than once (the solver's
residuals then their Jacobian, one solve's end as the next one's start, the
identifiability check and the report at the solution). A :class:`JacobianPlan` is the
bookkeeping of one parameter selection, built once: per chain the operations whose frames
to record, their map to parameter columns, and the joint and compliance terms. A
:class:`Memo` keeps the last few predictions with their exact inputs and answers a
request with the same inputs by a copy: the same numbers, since a Jacobian prediction's
points are those of a plain one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from viscal.kinematics.chain import Op


@dataclass
class ChainPlan:
    """One chain's part of a Jacobian: the indices of its operations to record ``keep``
    and those operations, their map to parameter columns ``to_col`` (K, C) (None: none is a
    parameter column), which of them rotate, and the (operation, joint, scale) and
    (operation, joint, column, scale) terms of the joint and compliance columns."""

    keep: list[int]
    ops: list[Op]
    to_col: np.ndarray | None
    is_rot: np.ndarray
    joints: list[tuple[int, int, float]]
    compliance: list[tuple[int, int, int, float]]


@dataclass
class JacobianPlan:
    """The columns ``cols`` (parameter indices), parameter index -> column, and one
    :class:`ChainPlan` per chain (every target's, then the head's)."""

    cols: np.ndarray
    col_of: dict[int, int]
    chains: list[ChainPlan]


def jacobian_plan(chains: list[list[Op]], compliance: list[tuple[int, int]], n_params: int,
                  wrt: np.ndarray | None, joints: bool = False) -> JacobianPlan:
    """The plan of a Jacobian with respect to parameters ``wrt`` (indices; None: all
    ``n_params`` and every joint) of the operation lists ``chains``; ``compliance`` lists
    the (parameter index, joint index) of each joint compliance; ``joints``: the joint
    columns too (the time offset's column is the joint Jacobian times the velocities)."""
    cols = np.arange(n_params) if wrt is None else np.asarray(wrt, dtype=int)
    col_of = {int(c): k for k, c in enumerate(cols)}
    comp_of = {j: col_of[k] for k, j in compliance if k in col_of}  # joint -> column
    plans = []
    for all_ops in chains:
        keep = [k for k, op in enumerate(all_ops) if op.param in col_of
                or op.joint in comp_of or ((wrt is None or joints) and op.joint is not None)]
        ops = [all_ops[k] for k in keep]
        to_col = np.zeros((len(ops), len(cols)))
        for k, op in enumerate(ops):
            c = col_of.get(op.param)
            if c is not None:
                to_col[k, c] += 1.0
        plans.append(ChainPlan(
            keep, ops, to_col if to_col.any() else None,
            np.array([op.kind == "r" for op in ops], dtype=bool),
            [(k, op.joint, op.scale) for k, op in enumerate(ops) if op.joint is not None],
            [(k, op.joint, comp_of[op.joint], op.scale) for k, op in enumerate(ops)
             if op.joint in comp_of]))
    return JacobianPlan(cols, col_of, plans)


def copied(pred, jacobian: bool, orientation: bool):
    """A copy of prediction ``pred`` with only what a request for (``jacobian``,
    ``orientation``) returns, so a remembered prediction is never shared with a caller."""
    def c(a):
        return None if a is None else a.copy()
    return dataclasses.replace(
        pred, points=c(pred.points),
        d_params=c(pred.d_params) if jacobian else None,
        d_joints=c(pred.d_joints) if jacobian else None,
        rotations=c(pred.rotations) if orientation else None,
        d_rot_params=c(pred.d_rot_params) if jacobian and orientation else None)


class Memo:
    """The last :attr:`SIZE` predictions of a model with their inputs: configurations
    ``q`` (before any deflection), parameters ``p``, target indices ``t``, whether with a
    Jacobian (and with respect to which ``wrt``) and with orientations. An entry answers a
    request with equal inputs that asks for no more than it holds."""

    SIZE = 3

    def __init__(self):
        self._entries: list = []

    def recall(self, q, p, t, jacobian: bool, wrt, orientation: bool):
        """A copy of the remembered prediction for exactly these inputs, or None."""
        for e_q, e_p, e_t, e_jac, e_wrt, e_orient, pred in self._entries:
            if ((jacobian and not e_jac) or (orientation and not e_orient)
                    or e_p.shape != p.shape or e_q.shape != q.shape):
                continue
            if jacobian and not (e_wrt is None and wrt is None or e_wrt is not None and
                                 wrt is not None and np.array_equal(e_wrt, wrt)):
                continue
            if np.array_equal(e_p, p) and np.array_equal(e_t, t) and np.array_equal(e_q, q):
                return copied(pred, jacobian, orientation)
        return None

    def remember(self, q, p, t, jacobian: bool, wrt, orientation: bool, pred):
        """Keep ``pred`` for these inputs (copies of them) and return a copy of it."""
        entry = (q.copy(), p.copy(), np.array(t), jacobian, None if wrt is None else wrt.copy(),
                 orientation, pred)
        self._entries = [entry, *self._entries[:self.SIZE - 1]]  # a new list: readers
        return copied(pred, jacobian, orientation)
