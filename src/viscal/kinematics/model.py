"""A hand-eye robot model: an arm chain carrying the fixture and a head chain carrying the eye
(or several arms, each with its own target, sharing one head).

Both chains start at the base (chest) frame. For configuration i the model predicts the
fixture centre in the eye frame (the paper's III-B):

    P_e,i = T_ce(q_i)^-1 . T_ch(q_i) . P_e

with ``T_ch`` the arm chain (chest to hand), ``T_ce`` the head chain (chest to eye, its
last element the camera mounting) and ``P_e`` the fixture centre in the hand frame.

Every parameter has a dotted name: ``<chain>.<row>.<theta|d|a|alpha|beta>`` for DH rows,
``<transform>.<x|y|z|rx|ry|rz>`` for fixed transforms, ``fixture.<x|y|z>``. A parameter
vector is a float array in :attr:`RobotModel.names` order (SI units).

Several arms: ``targets`` adds (arm chain, fixture) pairs beside the primary ``arm`` and
``fixture`` (e.g. Robonaut's left hand); every arm chain starts at the base, the head is
shared, and a prediction takes each sample's target index (``target`` (N,), 0 = the
primary). Every fixture's parameters are named by its own name (``left_fixture.x``).

Joint compliance (URDF joints with a ``compliance`` value and a model with ``gravity``,
see :mod:`viscal.kinematics.gravity`): parameter ``<joint>.compliance`` (group
``compliance``, rad per N m) and the chains see ``q + compliance * tau(q)`` instead of
``q``, ``tau`` the gravity torque at the nominal geometry (cached per configuration set).

The camera-to-joints time offset (parameter ``time.offset``, group ``time``, s; see
:mod:`viscal.kinematics.timing`): a prediction given joint velocities ``dq`` (N, J)
rad/s sees ``q + dq * offset``; without them the offset has no effect.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import Op, forward, point_jacobian
from viscal.kinematics.compile import ParamInfo, compile_model  # noqa: F401 (re-export)
from viscal.kinematics.elements import (ChainSpec, Fixture, FixedTransform, FlangePose,
                                       StereoRig, Strain, Tie, left_jacobians, pose_matrices)
from viscal.kinematics.gravity import Gravity
from viscal.kinematics.plans import JacobianPlan, Memo, jacobian_plan
from viscal.kinematics.timing import TimeOffset


@dataclass
class Prediction:
    """Predicted fixture centres ``points`` (N, 3) in the eye frame; with Jacobians,
    ``d_params`` (N, 3, P) and ``d_joints`` (N, 3, J); for oriented targets the rotation
    of the target frame in the eye frame ``rotations`` (N, 3, 3) and ``d_rot_params``."""

    points: np.ndarray
    d_params: np.ndarray | None = None
    d_joints: np.ndarray | None = None
    rotations: np.ndarray | None = None
    d_rot_params: np.ndarray | None = None


@dataclass
class Target:
    """An additional arm: the chain ``chain`` (from the base) carrying ``fixture``."""

    chain: str
    fixture: Fixture


@dataclass
class RobotModel:
    """Arm + head chains from a common base frame, and the fixture on the arm.

    ``arm`` and ``head`` name the chains in ``chains``; ``base_names`` and ``camera_names``
    name the fixed transforms that are the chains' base transforms and the camera mounting
    (used for parameter groups); ``ties`` are the model's designed symmetric pairs;
    ``priors`` overrides the default prior standard deviations
    (:mod:`viscal.calibrate.priors`); ``gravity`` the lumped masses for joint compliance
    (needed when a joint has one)."""

    name: str
    chains: dict[str, ChainSpec]
    fixture: Fixture
    arm: str = "arm"
    head: str = "neck"
    description: str = ""
    ties: list[Tie] = field(default_factory=list)
    base_names: tuple[str, ...] = ()
    camera_names: tuple[str, ...] = ()
    camera: dict | None = None
    meta: dict = field(default_factory=dict)
    priors: dict = field(default_factory=dict)  # name / glob / group -> prior sigma (SI)
    gravity: Gravity | None = None
    strain: Strain | None = None  # the camera's measurement strain (group vision), if modelled
    more_targets: list[Target] = field(default_factory=list)  # further arms, each with a target
    rig: StereoRig | None = None  # the stereo head's rig errors in the loop (group vision)
    time: TimeOffset = field(default_factory=TimeOffset)  # camera-to-joints offset (group time)

    def __post_init__(self):
        self._compile()

    def __getstate__(self):
        # the remembered predictions and Jacobian plans stay behind (a copy starts afresh)
        return {k: v for k, v in self.__dict__.items() if k not in ("_memo", "_plans")}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._memo, self._plans = Memo(), {}

    # ----- structure -------------------------------------------------------------------
    def _compile(self) -> None:
        compile_model(self)  # the parameter table, joints and operations (kinematics.compile)

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def fixtures(self) -> list[Fixture]:
        """Every target, the primary first (index = a sample's target index)."""
        return [self.fixture, *(t.fixture for t in self.more_targets)]

    @property
    def arms(self) -> list[str]:
        """The arm chain of every target, in the order of :attr:`fixtures`."""
        return [self.arm, *(t.chain for t in self.more_targets)]

    def joints_of(self, chain: str) -> list[str]:
        """The joint names of chain ``chain``, base to tip."""
        out: list[str] = []
        for el in self.chains[chain].elements:
            if isinstance(el, FlangePose):
                out += el.joints
            elif getattr(el, "joint", None) is not None:
                out.append(el.joint)
        return out

    def target_index(self, labels) -> np.ndarray:
        """Target indices (N,) of per-sample target names (fixture names; None or '' = the
        primary); an unknown name is a ModelError naming the targets there are."""
        names = [f.name for f in self.fixtures]
        where = {n: k for k, n in enumerate(names)}
        out = np.zeros(len(labels), dtype=int)
        for i, lab in enumerate(labels):
            if lab is None or lab == "":
                continue
            if lab not in where:
                raise ModelError(f"model {self.name!r} has no target {lab!r} (its targets: "
                                 f"{', '.join(names)})")
            out[i] = where[lab]
        return out

    def ops(self, chain: str) -> list[Op]:
        return self._ops[chain]

    @property
    def pose_only(self) -> bool:
        """Does an arm or the head start at a flange pose read from the samples?"""
        return bool(self._poses)

    def start_frames(self, chain: str, q: np.ndarray):
        """(rotations (N, 3, 3), positions (N, 3)) where chain ``chain``'s operations
        start for configurations ``q`` (N, J): the sample's flange pose when the chain's
        first element is a :class:`FlangePose`, else (None, None) -- the base frame."""
        cols = self._poses.get(chain)
        if cols is None:
            return None, None
        return pose_matrices(np.asarray(q, dtype=float)[:, cols])

    def frames(self, chain: str, q: np.ndarray, params: np.ndarray | None = None,
               n_ops: int | None = None, keep=False):
        """Forward kinematics of the first ``n_ops`` operations (default all) of chain
        ``chain`` from its start frame (:meth:`start_frames`) for configurations ``q``
        (N, J), at ``params`` (default the model's values): the model's own and every
        caller's one way to run a chain (a pose-only chain's ops alone miss its flange)."""
        p = self.values if params is None else params
        q = self.check_joints(q)
        ops = self._ops[chain] if n_ops is None else list(self._ops[chain][:n_ops])
        rot0, pos0 = self.start_frames(chain, q)
        return forward(ops, p, q, rot0, pos0, keep=keep)

    def _forward(self, ops, chain: str, p, q, keep):
        rot0, pos0 = self.start_frames(chain, q)
        return forward(ops, p, q, rot0, pos0, keep=keep)

    def target_ops(self, target: int = 0) -> list[Op]:
        """The operations from the base to target ``target``'s point (its arm, its fixture)."""
        return self._all_target_ops[target]

    # ----- values ----------------------------------------------------------------------
    def value(self, name: str) -> float:
        return float(self.values[self._idx(name)])

    def _idx(self, name: str) -> int:
        try:
            return self.index[name]
        except KeyError:
            raise ModelError(f"model {self.name!r} has no parameter {name!r}") from None

    def with_values(self, values: np.ndarray, name: str | None = None) -> "RobotModel":
        """A copy of this model whose elements carry ``values`` (P,) (e.g. a calibration)."""
        values = np.asarray(values, dtype=float)
        if values.shape != (self.n_params,):
            raise ModelError(f"model {self.name!r}: expected {self.n_params} parameter values, "
                             f"got shape {values.shape}")
        new = copy.copy(self)
        new.chains = {c: ChainSpec(spec.name, [dataclasses.replace(e) for e in spec.elements])
                      for c, spec in self.chains.items()}
        new.fixture = dataclasses.replace(self.fixture)
        new.more_targets = [Target(t.chain, dataclasses.replace(t.fixture))
                            for t in self.more_targets]
        if self.strain is not None:
            new.strain = dataclasses.replace(self.strain)
        new.ties = list(self.ties)
        new.priors = dict(self.priors)
        if name is not None:
            new.name = name
        elements = {(c, e.name): e for c, spec in new.chains.items() for e in spec.elements}
        holders = {f.name: f for f in new.fixtures}
        new.time = dataclasses.replace(self.time)
        holders[new.time.name] = new.time
        if new.strain is not None:
            holders[new.strain.name] = new.strain
        if self.rig is not None:
            new.rig = dataclasses.replace(self.rig)
            holders[new.rig.name] = new.rig
        for info, v in zip(self.infos, values):
            if info.chain is None:
                setattr(holders[info.element], info.field, float(v))
            else:
                setattr(elements[(info.chain, info.element)], info.field, float(v))
        new._compile()
        return new

    def with_target_orientation(self, rotation: np.ndarray) -> "RobotModel":
        """A copy whose oriented target has nominal orientation ``rotation`` (3x3, in the hand
        frame) and zero correction: the same model re-parameterised around a better
        starting point (e.g. estimated from pose measurements)."""
        if not self.fixture.oriented:
            raise ModelError(f"model {self.name!r} has a point target, not an oriented one")
        f = FixedTransform.from_matrix("t", np.block([[rotation, np.zeros((3, 1))],
                                                      [np.zeros((1, 3)), np.ones((1, 1))]]))
        new = self.with_values(self.values)
        new.fixture.rpy0 = (f.rx, f.ry, f.rz)
        new.fixture.rx = new.fixture.ry = new.fixture.rz = 0.0
        new._compile()
        return new

    def target_rotation(self, params: np.ndarray | None = None, target: int = 0) -> np.ndarray:
        """The target frame's rotation in the hand frame (3x3)."""
        p = self.values if params is None else params
        ops = self._all_target_ops[target][len(self._ops[self.arms[target]]):]
        return forward(ops, p, np.zeros((1, len(self.joint_names))), keep=False).rot[0]

    # ----- kinematics --------------------------------------------------------------------
    def check_joints(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise ModelError(f"model {self.name!r}: configurations must have shape "
                             f"(N, {len(self.joint_names)}), got {q.shape}")
        return q

    def joint_torques(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques (N, J) in N m (N for prismatic joints) at configurations ``q``
        (N, J) rad; the last configuration set's are cached (they depend on ``q`` only)."""
        if self.gravity is None:
            raise ModelError(f"model {self.name!r} has no gravity data")
        q = self.check_joints(q)
        hit = self._tau_cache
        if hit is not None and hit[0].shape == q.shape and np.array_equal(hit[0], q):
            return hit[1]
        tau = self.gravity.torques([self.chains[c] for c in self._chain_order],
                                   self.joint_names, q)
        self._tau_cache = (q.copy(), tau)
        return tau

    def _deflected(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The joint angles the chains see, ``q + c * tau(q)`` for every joint with a
        compliance ``c``, and the torques (None without compliance: ``q`` itself)."""
        if not self._compliance:
            return q, None
        tau = self.joint_torques(q)
        k, j = np.array(self._compliance).T
        q = q.copy()
        q[:, j] += tau[:, j] * p[k]
        return q, tau

    def chain_frames(self, q: np.ndarray, params: np.ndarray | None = None, keep: bool = True):
        """Frames of the arm and head chains: (arm Frames, head Frames)."""
        p = self.values if params is None else params
        q, _ = self._deflected(self.check_joints(q), p)
        return (self._forward(self._ops[self.arm], self.arm, p, q, keep),
                self._forward(self._ops[self.head], self.head, p, q, keep))

    def hand_point_base(self, q: np.ndarray, params: np.ndarray | None = None,
                        target: np.ndarray | int | None = None) -> np.ndarray:
        """Fixture centre in the base (chest) frame, (N, 3) m, of each sample's target."""
        p = self.values if params is None else params
        q, _ = self._deflected(self.check_joints(q), p)
        t = self._targets_of(target, len(q))
        out = np.empty((len(q), 3))
        for k in np.unique(t):
            idx = np.flatnonzero(t == k)
            out[idx] = self._forward(self._all_target_ops[k], self.arms[k], p, q[idx], False).pos
        return out

    def _targets_of(self, target, n: int) -> np.ndarray:
        if target is None:
            return np.zeros(n, dtype=int)
        t = np.broadcast_to(np.asarray(target, dtype=int), (n,))
        if t.size and (t.min() < 0 or t.max() >= len(self._all_target_ops)):
            raise ModelError(f"model {self.name!r}: target index outside 0..{len(self._all_target_ops) - 1}")
        return t

    def predict(self, q: np.ndarray, params: np.ndarray | None = None,
                jacobian: bool = False, wrt: np.ndarray | None = None,
                orientation: bool = False, target: np.ndarray | int | None = None,
                dq: np.ndarray | None = None) -> Prediction:
        """Fixture centres in the eye frame for configurations ``q`` (N, J) rad, and with
        ``jacobian`` their derivatives with respect to every parameter and joint -- or,
        when ``wrt`` lists parameter indices, with respect to those only (in that order;
        ``d_joints`` is then not computed). Restricting ``wrt`` to the parameters a
        calibration moves is what makes a daily calibration cheap.

        With ``orientation`` the target frame's rotation in the eye frame is predicted too
        (``rotations`` (N, 3, 3)), and with ``jacobian`` its derivatives ``d_rot_params``
        (N, 3, P): the eye-frame rotation vector per unit parameter change.

        With joint compliance the chains see the deflected angles (see the module doc);
        a compliance column is ``d point / d q_j * tau_j`` (exact: the torques do not depend
        on the parameters) and ``d_joints`` is with respect to the deflected angles.

        ``target`` (N,) (or one int): each sample's target index into :attr:`fixtures`
        (default 0, the primary).

        ``dq`` (N, J) rad/s: the joint velocities at the samples' stamps; the chains then
        see ``q + dq * time.offset`` and the ``time.offset`` column is the joint Jacobian
        times ``dq`` (:mod:`viscal.kinematics.timing`). Without ``dq`` that column is 0."""
        p = self.values if params is None else np.asarray(params, dtype=float)
        q = self.check_joints(q)
        t = self._targets_of(target, len(q))
        wrt = None if wrt is None else np.asarray(wrt, dtype=int)
        if dq is not None:
            dq = np.asarray(dq, dtype=float).reshape(q.shape)
        q_in = q if dq is None else np.hstack([q, dq])  # the memo's key: velocities count
        hit = self._memo.recall(q_in, p, t, jacobian, wrt, orientation)
        if hit is not None:
            return hit
        if dq is not None:
            q = q + dq * p[self._time_index]
        q, tau = self._deflected(q, p)
        if len(self._all_target_ops) == 1 or (t == t[:1]).all():
            groups = [(slice(None), int(t[0]) if len(t) else 0)]
        else:
            groups = [(np.flatnonzero(t == k), int(k)) for k in np.unique(t)]
        pred = self._predict(q, tau, p, groups, jacobian, wrt, orientation, dq)
        return self._memo.remember(q_in, p, t, jacobian, wrt, orientation, pred)

    def _predict(self, q, tau, p, groups, jacobian, wrt, orientation, dq=None) -> Prediction:
        """:meth:`predict` at the deflected angles ``q`` (torques ``tau``) for ``groups``,
        (rows, target index) pairs that partition the samples by target: each arm
        chain runs on its own rows, the shared head chain and the rig once on all."""
        n = q.shape[0]
        head_ops = self._ops[self.head]
        if not jacobian:
            head = self._forward(head_ops, self.head, p, q, False)
            arm_pos, arm_rot = self._arm_frames(groups, p, q, n)
            y, _, rot_t = self._eye_point(arm_pos, head)
            if self._strain_index is not None:
                y = y @ (np.eye(3) + self._strain_matrix(p)).T
            if self._rig_index is not None:
                from viscal.kinematics.stereo import measure
                y = measure(y, self.rig.nominal, p[self._rig_index:self._rig_index + 9])
            return Prediction(points=y, rotations=rot_t @ arm_rot if orientation else None)
        spec = self._jacobian_plan(wrt)
        ncol = len(spec.cols)
        head_plan = spec.chains[-1]
        head = self._forward(head_ops, self.head, p, q, head_plan.keep)
        arm_plans = [spec.chains[k] for _, k in groups]
        arms = [self._forward(self._all_target_ops[k], self.arms[k], p, q[rows], pl.keep)
                for (rows, k), pl in zip(groups, arm_plans)]
        if len(groups) == 1:
            arm_pos, arm_rot = arms[0].pos, arms[0].rot
        else:
            arm_pos, arm_rot = np.empty((n, 3)), np.empty((n, 3, 3))
            for (rows, _), fr in zip(groups, arms):
                arm_pos[rows], arm_rot[rows] = fr.pos, fr.rot
        y, p_base, rot_t = self._eye_point(arm_pos, head)
        jp = np.zeros((n, 3, ncol))
        jr = np.zeros((n, 3, ncol)) if orientation else None
        c_time = spec.col_of.get(self._time_index)
        joints = wrt is None or c_time is not None
        jq = np.zeros((n, 3, len(self.joint_names))) if joints else None
        # the rotation's joint Jacobian, for the time column of an oriented target
        jw = np.zeros((n, 3, len(self.joint_names))) if joints and orientation else None
        parts = [(rows, fr, pl, 1.0) for (rows, _), fr, pl in zip(groups, arms, arm_plans)]
        parts.append((slice(None), head, head_plan, -1.0))
        for rows, frames, pl, sign in parts:
            if not pl.ops:
                continue
            whole = isinstance(rows, slice)
            r_t = rot_t if whole else rot_t[rows]
            j_ops = sign * (r_t @ point_jacobian(frames, pl.ops, p_base if whole else p_base[rows]))
            if orientation:
                w_ops = sign * (r_t @ np.swapaxes(frames.axis, 1, 2)) * pl.is_rot
            # operation -> parameter column as one matrix product (N*3, K) @ (K, C)
            if pl.to_col is not None:
                m, k_ops = len(j_ops), len(pl.ops)
                jp[rows] += (j_ops.reshape(-1, k_ops) @ pl.to_col).reshape(m, 3, ncol)
                if orientation:
                    jr[rows] += (w_ops.reshape(-1, k_ops) @ pl.to_col).reshape(m, 3, ncol)
            if jq is not None:
                for k, joint, scale in pl.joints:
                    jq[rows, :, joint] += scale * j_ops[:, :, k]
                    if jw is not None:
                        jw[rows, :, joint] += scale * w_ops[:, :, k]
            for k, joint, c, scale in pl.compliance:
                lever = scale * (tau if whole else tau[rows])[:, joint, None]
                jp[rows, :, c] += lever * j_ops[:, :, k]
                if orientation:
                    jr[rows, :, c] += lever * w_ops[:, :, k]
        if jq is not None and self._poses:
            self._pose_joint_columns(jq, q, p_base, rot_t, groups, jw)
        col_of = spec.col_of
        if self._strain_index is not None:
            y, jp, jq = self._strained(p, y, jp, jq, col_of)
        if self._rig_index is not None:
            y, jp, jq = self._rigged(p, y, jp, jq, col_of)
        if c_time is not None and dq is not None:  # d y / d offset = (d y / d q) dq
            jp[:, :, c_time] = np.einsum("nij,nj->ni", jq, dq)
            if jw is not None:
                jr[:, :, c_time] = np.einsum("nij,nj->ni", jw, dq)
        return Prediction(points=y, d_params=jp, d_joints=jq,
                          rotations=rot_t @ arm_rot if orientation else None, d_rot_params=jr)

    def _pose_joint_columns(self, jq, q, p_base, rot_t, groups, jw=None) -> None:
        """The point's derivatives (eye frame) with respect to the flange-pose columns of
        each chain that starts at one: ``e_k`` for the position (base frame), ``omega_k x
        (p - t)`` for rotation-vector component k, ``omega_k`` the k-th column of the
        left Jacobian of SO(3) at the sample's rotation vector -- exact, with no Euler
        angles and so no gimbal lock; negated for the head (it moves the eye frame)."""
        parts = [(rows, self.arms[k], 1.0) for rows, k in groups] + [(slice(None), self.head, -1.0)]
        for rows, chain, sign in parts:
            cols = self._poses.get(chain)
            if cols is None:
                continue
            qs = q[rows][:, cols]
            r_t = rot_t[rows]
            lever = p_base[rows] - qs[:, :3]
            omega = left_jacobians(qs[:, 3:6])  # (n, 3, 3), column k = omega_k
            d_rot = np.cross(np.swapaxes(omega, 1, 2), lever[:, None, :])  # (n, 3 k, 3 xyz)
            jq[rows, :, cols[0]:cols[0] + 3] += sign * r_t
            jq[rows, :, cols[3]:cols[3] + 3] += sign * (r_t @ np.swapaxes(d_rot, 1, 2))
            if jw is not None:  # the eye-frame rotation vector per unit flange rotation
                jw[rows, :, cols[3]:cols[3] + 3] += sign * (r_t @ omega)

    def _jacobian_plan(self, wrt) -> JacobianPlan:
        """What a Jacobian with respect to ``wrt`` needs from each chain
        (:func:`~viscal.kinematics.plans.jacobian_plan`), built once per selection."""
        key = None if wrt is None else wrt.tobytes()
        hit = self._plans.get(key)
        if hit is None:
            hit = jacobian_plan([*self._all_target_ops, self._ops[self.head]],
                                self._compliance, self.n_params, wrt,
                                joints=wrt is not None and self._time_index in wrt)
            kept = list(self._plans.items())[-3:]  # a new dict: a reader never sees one change
            self._plans = {**dict(kept), key: hit}
        return hit

    def _arm_frames(self, groups, p, q, n):
        """(positions (N, 3), rotations (N, 3, 3)) of each sample's target frame in the base."""
        if len(groups) == 1:
            k = groups[0][1]
            fr = self._forward(self._all_target_ops[k], self.arms[k], p, q, False)
            return fr.pos, fr.rot
        pos, rot = np.empty((n, 3)), np.empty((n, 3, 3))
        for rows, k in groups:
            fr = self._forward(self._all_target_ops[k], self.arms[k], p, q[rows], False)
            pos[rows], rot[rows] = fr.pos, fr.rot
        return pos, rot

    def _strain_matrix(self, p: np.ndarray) -> np.ndarray:
        xx, yy, zz, xy, xz, yz = p[self._strain_index:self._strain_index + 6]
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])

    def _strained(self, p, y, jp, jq, col_of):
        """Points and Jacobians through the measurement strain ``(I + S)``; the strain's own
        columns are ``d (S y) / d s``. Orientations are not strained."""
        m = np.eye(3) + self._strain_matrix(p)
        jp = m @ jp
        if jq is not None:
            jq = m @ jq
        zero = np.zeros(len(y))
        basis = {"sxx": (y[:, 0], zero, zero), "syy": (zero, y[:, 1], zero),
                 "szz": (zero, zero, y[:, 2]), "sxy": (y[:, 1], y[:, 0], zero),
                 "sxz": (y[:, 2], zero, y[:, 0]), "syz": (zero, y[:, 2], y[:, 1])}
        for k, f in enumerate(Strain.FIELDS):
            c = col_of.get(self._strain_index + k)
            if c is not None:
                jp[:, :, c] = np.stack(basis[f], axis=1)
        return y @ m.T, jp, jq

    def _rigged(self, p, y, jp, jq, col_of):
        """Points and Jacobians through the stereo head's measurement function
        (:mod:`viscal.kinematics.stereo`); the rig's own columns are its derivatives.
        Orientations are not affected."""
        from viscal.kinematics.stereo import measure_jacobians
        k0 = self._rig_index
        y, d_y, d_theta = measure_jacobians(y, self.rig.nominal, p[k0:k0 + len(StereoRig.FIELDS)])
        jp = d_y @ jp
        if jq is not None:
            jq = d_y @ jq
        for k in range(len(StereoRig.FIELDS)):
            c = col_of.get(k0 + k)
            if c is not None:
                jp[:, :, c] = d_theta[:, :, k]
        return y, jp, jq

    def _eye_point(self, arm_pos, head):
        """(eye-frame point, base-frame point, eye-from-base rotation) of target frames at
        ``arm_pos`` (N, 3) in the base frame."""
        rot_t = np.swapaxes(head.rot, 1, 2)
        y = np.einsum("nij,nj->ni", rot_t, arm_pos - head.pos)
        return y, arm_pos, rot_t
