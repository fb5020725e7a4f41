"""Compiling a robot model's structure: its parameter table (names, values, what each is),
its joints and limits, and each chain's operation list for the batched forward kinematics.
Run once when a :class:`~viscal.kinematics.model.RobotModel` is made; a model that cannot
be compiled (an undefined chain, a name defined twice, a flange pose not first) is a
ModelError naming the model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import AXES, Op
from viscal.kinematics.elements import COMPLIANCE, DHJoint, FlangePose, URDFJoint
from viscal.kinematics.plans import Memo


@dataclass
class ParamInfo:
    """What a parameter is: its name, unit kind (ANGLE, LENGTH or COMPLIANCE), group
    (offsets, geometry, base, camera, target, compliance), and the element and field it
    belongs to."""

    name: str
    kind: str
    group: str
    chain: str | None
    element: str
    field: str


def compile_model(model) -> None:
    """Set ``model``'s parameter table (``names``, ``values``, ``infos``, ``index``), joints
    (``joint_names``, ``joint_limits``) and the private operation lists, from its chains,
    targets, time offset and camera errors."""
    for role, cname in (("arm", model.arm), ("head", model.head),
                        *(("arm", t.chain) for t in model.more_targets)):
        if cname not in model.chains:
            raise ModelError(f"model {model.name!r}: {role} chain {cname!r} is not defined")
    fixtures = [model.fixture, *(t.fixture for t in model.more_targets)]
    arms = [model.arm, *(t.chain for t in model.more_targets)]
    if len({f.name for f in fixtures}) < len(fixtures) or model.head in arms:
        raise ModelError(f"model {model.name!r}: every target needs its own name and arm "
                         "chain, apart from the head")
    names, values, infos = [], [], []
    joints: list[str] = []
    limits: list[tuple[float, float]] = []
    compliance: list[tuple[int, int]] = []  # (parameter index, joint index)
    model._ops: dict[str, list[Op]] = {}
    model._poses: dict[str, list[int]] = {}  # chain -> its flange pose's 6 joint indices
    model._chain_order = list(dict.fromkeys([*arms, model.head]))
    for cname in model._chain_order:
        ops: list[Op] = []
        for k_el, el in enumerate(model.chains[cname].elements):
            if isinstance(el, FlangePose):
                if k_el != 0:
                    raise ModelError(f"model {model.name!r}: flange pose {el.name!r} must be "
                                     f"the first element of chain {cname!r}")
                for jn, lim in zip(el.joints, FlangePose.LIMITS):
                    if jn in joints:
                        raise ModelError(f"model {model.name!r}: joint {jn!r} appears twice")
                    joints.append(jn)
                    limits.append(lim)
                model._poses[cname] = list(range(len(joints) - 6, len(joints)))
                continue
            is_dh = isinstance(el, DHJoint)
            prefix = f"{cname}.{el.name}" if is_dh else el.name
            jidx = None
            if getattr(el, "joint", None) is not None:
                if el.joint in joints:
                    raise ModelError(f"model {model.name!r}: joint {el.joint!r} appears twice")
                jidx = len(joints)
                joints.append(el.joint)
                limits.append(tuple(el.limits))
            field_index = {}
            for fname, val, kind in el.fields():
                pname = f"{prefix}.{fname}"
                if pname in names:
                    raise ModelError(f"model {model.name!r}: parameter {pname!r} is defined twice")
                field_index[fname] = len(names)
                if kind == COMPLIANCE:
                    compliance.append((len(names), jidx))
                names.append(pname)
                values.append(float(val))
                infos.append(ParamInfo(pname, kind, parameter_group(model, el, fname), cname, el.name, fname))
            for kind, axis, fname, carries, const in el.op_specs():
                ops.append(Op(kind=kind, axis=AXES[axis],
                              param=field_index[fname] if fname is not None else None,
                              const=const, joint=jidx if carries else None))
        model._ops[cname] = ops
    model._all_target_ops: list[list[Op]] = []
    for cname, fx in zip(arms, fixtures):
        first = len(names)
        for fname, val, kind in fx.fields():
            pname = f"{fx.name}.{fname}"
            if pname in names:
                raise ModelError(f"model {model.name!r}: parameter {pname!r} is defined twice")
            names.append(pname)
            values.append(float(val))
            infos.append(ParamInfo(pname, kind, fx.group, None, fx.name, fname))
        lookup = {f: first + k for k, (f, _, _) in enumerate(fx.fields())}
        model._all_target_ops.append(model._ops[cname] + [
            Op(kind=kind, axis=AXES[axis], param=lookup[fname] if fname is not None else None,
               const=const)
            for kind, axis, fname, _, const in fx.op_specs()])
    model._target_ops = model._all_target_ops[0]
    # every model has the camera-to-joints time offset, after the targets (the camera's
    # strain or rig, when modelled, stays last)
    model._time_index = len(names)
    names.append(f"{model.time.name}.offset")
    values.append(float(model.time.offset))
    infos.append(ParamInfo(names[-1], "time", "time", None, model.time.name, "offset"))
    model._strain_index = None
    if model.strain is not None:
        model._strain_index = len(names)
        for fname, val, kind in model.strain.fields():
            pname = f"{model.strain.name}.{fname}"
            names.append(pname)
            values.append(float(val))
            infos.append(ParamInfo(pname, kind, "vision", None, model.strain.name, fname))
    model._rig_index = None
    if model.rig is not None:
        if model.strain is not None:
            raise ModelError(f"model {model.name!r}: a measurement strain and a stereo rig "
                             "both model the camera's errors; keep one")
        model._rig_index = len(names)
        for fname, val, kind in model.rig.fields():
            pname = f"{model.rig.name}.{fname}"
            names.append(pname)
            values.append(float(val))
            infos.append(ParamInfo(pname, kind, "vision", None, model.rig.name, fname))
    model.names: list[str] = names
    model.values: np.ndarray = np.array(values)
    model.infos: list[ParamInfo] = infos
    model.index: dict[str, int] = {n: i for i, n in enumerate(names)}
    model.joint_names: list[str] = joints
    model.joint_limits: np.ndarray = np.array(limits, dtype=float).reshape(-1, 2)
    model._compliance = compliance
    model._tau_cache: tuple[np.ndarray, np.ndarray] | None = None
    model._memo = Memo()  # recent predictions (viscal.kinematics.plans)
    model._plans: dict = {}  # Jacobian plans per parameter selection (_jacobian_plan)
    if model._compliance and model.gravity is None:
        raise ModelError(f"model {model.name!r}: joint compliance needs gravity data "
                         "(masses and centres of mass)")
    if model.gravity is not None:
        model.gravity.check([model.chains[c] for c in model._chain_order])
    for t in model.ties:
        for n in (t.follower, t.leader):
            if n not in model.index:
                raise ModelError(f"model {model.name!r}: tie names unknown parameter {n!r}")


def parameter_group(model, el, fname: str) -> str:
    """The parameter group of field ``fname`` of element ``el``."""
    if isinstance(el, DHJoint):
        offset_field = "theta" if el.kind == "revolute" else "d"
        return "offsets" if (fname == offset_field and el.joint is not None) or \
            (fname == "theta" and el.joint is None) else "geometry"
    if isinstance(el, URDFJoint):
        if fname == "compliance":
            return "compliance"
        return "offsets" if fname == "offset" else (el.group or "geometry")
    if el.name in model.base_names:
        return "base"
    if el.name in model.camera_names:
        return "camera"
    return "geometry"
