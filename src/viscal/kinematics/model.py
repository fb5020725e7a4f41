"""A hand-eye robot model: an arm chain carrying the fixture and a head chain carrying the eye.

Both chains start at the base (chest) frame. For configuration i the model predicts the
fixture centre in the eye frame (the paper's III-B):

    P_e,i = T_ce(q_i)^-1 . T_ch(q_i) . P_e

with ``T_ch`` the arm chain (chest to hand), ``T_ce`` the head chain (chest to eye, its
last element the camera mounting) and ``P_e`` the fixture centre in the hand frame.

Every parameter has a dotted name: ``<chain>.<row>.<theta|d|a|alpha|beta>`` for DH rows,
``<transform>.<x|y|z|rx|ry|rz>`` for fixed transforms, ``fixture.<x|y|z>``. A parameter
vector is a float array in :attr:`RobotModel.names` order (SI units).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import AXES, Op, forward, point_jacobian
from viscal.kinematics.elements import ANGLE, ChainSpec, DHJoint, Fixture, FixedTransform, Tie


@dataclass
class ParamInfo:
    """What a parameter is: its name, unit kind (ANGLE or LENGTH), group (offsets,
    geometry, base, camera, target), and the element and field it belongs to."""

    name: str
    kind: str
    group: str
    chain: str | None
    element: str
    field: str


@dataclass
class Prediction:
    """Predicted fixture centres ``points`` (N, 3) in the eye frame; with Jacobians,
    ``d_params`` (N, 3, P) and ``d_joints`` (N, 3, J)."""

    points: np.ndarray
    d_params: np.ndarray | None = None
    d_joints: np.ndarray | None = None


@dataclass
class RobotModel:
    """Arm + head chains from a common base frame, and the fixture on the arm.

    ``arm`` and ``head`` name the chains in ``chains``; ``base_names`` and ``camera_names``
    name the fixed transforms that are the chains' base transforms and the camera mounting
    (used for parameter groups); ``ties`` are the model's designed symmetric pairs."""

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

    def __post_init__(self):
        self._compile()

    # ----- structure -------------------------------------------------------------------
    def _compile(self) -> None:
        for role, cname in (("arm", self.arm), ("head", self.head)):
            if cname not in self.chains:
                raise ModelError(f"model {self.name!r}: {role} chain {cname!r} is not defined")
        names, values, infos = [], [], []
        joints: list[str] = []
        limits: list[tuple[float, float]] = []
        self._ops: dict[str, list[Op]] = {}
        for cname in (self.arm, self.head):
            ops: list[Op] = []
            for el in self.chains[cname].elements:
                is_dh = isinstance(el, DHJoint)
                prefix = f"{cname}.{el.name}" if is_dh else el.name
                jidx = None
                if is_dh and el.joint is not None:
                    if el.joint in joints:
                        raise ModelError(f"model {self.name!r}: joint {el.joint!r} appears twice")
                    jidx = len(joints)
                    joints.append(el.joint)
                    limits.append(tuple(el.limits))
                if is_dh:
                    group_of = {"theta": "offsets" if el.joint and el.kind == "revolute" else "geometry",
                                "d": "offsets" if el.joint and el.kind == "prismatic" else "geometry"}
                elif el.name in self.base_names:
                    group_of = {}
                    default_group = "base"
                elif el.name in self.camera_names:
                    group_of = {}
                    default_group = "camera"
                else:
                    group_of = {}
                    default_group = "geometry"
                field_index = {}
                for fname, val, kind in el.fields():
                    pname = f"{prefix}.{fname}"
                    if pname in names:
                        raise ModelError(f"model {self.name!r}: parameter {pname!r} is defined twice")
                    field_index[fname] = len(names)
                    names.append(pname)
                    values.append(float(val))
                    group = group_of.get(fname, "geometry") if is_dh else default_group
                    if is_dh and fname == "theta" and el.joint is None:
                        group = "offsets"  # a passive row's angle is calibrated like an offset
                    infos.append(ParamInfo(pname, kind, group, cname, el.name, fname))
                for kind, axis, fname, carries in el.op_specs():
                    ops.append(Op(kind=kind, axis=AXES[axis], param=field_index[fname],
                                  joint=jidx if carries else None))
            self._ops[cname] = ops
        self._fixture_index = len(names)
        for fname, val, kind in self.fixture.fields():
            pname = f"{self.fixture.name}.{fname}"
            names.append(pname)
            values.append(float(val))
            infos.append(ParamInfo(pname, kind, "target", None, self.fixture.name, fname))
        self.names: list[str] = names
        self.values: np.ndarray = np.array(values)
        self.infos: list[ParamInfo] = infos
        self.index: dict[str, int] = {n: i for i, n in enumerate(names)}
        self.joint_names: list[str] = joints
        self.joint_limits: np.ndarray = np.array(limits, dtype=float).reshape(-1, 2)
        for t in self.ties:
            for n in (t.follower, t.leader):
                if n not in self.index:
                    raise ModelError(f"model {self.name!r}: tie names unknown parameter {n!r}")

    @property
    def n_params(self) -> int:
        return len(self.names)

    def ops(self, chain: str) -> list[Op]:
        return self._ops[chain]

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
        new.ties = list(self.ties)
        if name is not None:
            new.name = name
        elements = {(c, e.name): e for c, spec in new.chains.items() for e in spec.elements}
        for info, v in zip(self.infos, values):
            if info.chain is None:
                setattr(new.fixture, info.field, float(v))
            else:
                setattr(elements[(info.chain, info.element)], info.field, float(v))
        new._compile()
        return new

    # ----- kinematics --------------------------------------------------------------------
    def check_joints(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise ModelError(f"model {self.name!r}: configurations must have shape "
                             f"(N, {len(self.joint_names)}), got {q.shape}")
        return q

    def chain_frames(self, q: np.ndarray, params: np.ndarray | None = None, keep: bool = True):
        """Frames of the arm and head chains: (arm Frames, head Frames)."""
        p = self.values if params is None else params
        q = self.check_joints(q)
        return (forward(self._ops[self.arm], p, q, keep=keep),
                forward(self._ops[self.head], p, q, keep=keep))

    def hand_point_base(self, q: np.ndarray, params: np.ndarray | None = None) -> np.ndarray:
        """Fixture centre in the base (chest) frame, (N, 3) m."""
        p = self.values if params is None else params
        arm, _ = self.chain_frames(q, p, keep=False)
        fx = p[self._fixture_index:self._fixture_index + 3]
        return arm.pos + arm.rot @ fx

    def predict(self, q: np.ndarray, params: np.ndarray | None = None,
                jacobian: bool = False, wrt: np.ndarray | None = None) -> Prediction:
        """Fixture centres in the eye frame for configurations ``q`` (N, J) rad, and with
        ``jacobian`` their derivatives with respect to every parameter and joint -- or,
        when ``wrt`` lists parameter indices, with respect to those only (in that order;
        ``d_joints`` is then not computed). Restricting ``wrt`` to the parameters a
        calibration moves is what makes a daily calibration cheap."""
        p = self.values if params is None else np.asarray(params, dtype=float)
        q = self.check_joints(q)
        if not jacobian:
            arm, head = self.chain_frames(q, p, keep=False)
            return Prediction(points=self._eye_point(arm, head, p))
        cols = np.arange(self.n_params) if wrt is None else np.asarray(wrt, dtype=int)
        col_of = {int(c): k for k, c in enumerate(cols)}
        plan = {}
        for cname in (self.arm, self.head):
            ops = self._ops[cname]
            plan[cname] = [k for k, op in enumerate(ops)
                           if op.param in col_of or (wrt is None and op.joint is not None)]
        arm = forward(self._ops[self.arm], p, q, keep=plan[self.arm])
        head = forward(self._ops[self.head], p, q, keep=plan[self.head])
        y, p_base, rot_t = self._eye_point(arm, head, p, parts=True)
        n = q.shape[0]
        jp = np.zeros((n, 3, len(cols)))
        jq = np.zeros((n, 3, len(self.joint_names))) if wrt is None else None
        for frames, cname, sign in ((arm, self.arm, 1.0), (head, self.head, -1.0)):
            ops = [self._ops[cname][k] for k in plan[cname]]
            if not ops:
                continue
            j_ops = sign * (rot_t @ point_jacobian(frames, ops, p_base))
            for k, op in enumerate(ops):
                c = col_of.get(op.param)
                if c is not None:
                    jp[:, :, c] += j_ops[:, :, k]
                if jq is not None and op.joint is not None:
                    jq[:, :, op.joint] += op.scale * j_ops[:, :, k]
        fx = [col_of.get(self._fixture_index + k) for k in range(3)]
        if any(c is not None for c in fx):
            d_fix = rot_t @ arm.rot  # (N, 3, 3): eye-frame motion per hand-frame fixture axis
            for k, c in enumerate(fx):
                if c is not None:
                    jp[:, :, c] = d_fix[:, :, k]
        return Prediction(points=y, d_params=jp, d_joints=jq)

    def _eye_point(self, arm, head, p, parts: bool = False):
        fx = p[self._fixture_index:self._fixture_index + 3]
        p_base = arm.pos + arm.rot @ fx
        rot_t = np.swapaxes(head.rot, 1, 2)
        y = np.einsum("nij,nj->ni", rot_t, p_base - head.pos)
        return (y, p_base, rot_t) if parts else y
