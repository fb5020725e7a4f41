"""Convert between URDF-joint models and DH models, so either world's tools can be used.

* URDF -> DH (:func:`dh_from_urdf`): every serial chain of revolute joints has a standard-DH
  description plus a base and a tool transform. At the zero configuration the joint axes
  are lines in the chain's base frame; frame i-1 has z on joint i's axis, frame i's x lies
  on the common normal from axis i to axis i+1 (through the previous origin where they are
  parallel, along z_i x z_i+1 where they intersect), and each row's theta, d, a, alpha
  follow from consecutive frames. The chain's first element is the fixed transform from
  its base to frame 0 (``<chain>_base``), its last the transform from frame n to the end
  link (``<chain>_tool``, the camera mounting on the head chain). The result is checked
  against the source model: both predict the same target positions (and orientations) at
  random configurations to 1e-9 m / rad, or the conversion is refused.
* DH -> URDF (:func:`urdf_from_dh`): one URDF joint per DH row and fixed joints for the
  fixed transforms, links named after them, under a base link; revolute joints with their
  limits. The target is a fixed ``<arm>_target`` link at the fixture; the camera link is
  the head chain's end.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import forward
from viscal.kinematics.elements import ChainSpec, DHJoint, Fixture, FixedTransform, URDFJoint
from viscal.kinematics.model import RobotModel


def _frame(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def _joint_frames(model: RobotModel, chain: str) -> tuple[list[np.ndarray], np.ndarray, list]:
    """At q = 0: each moving joint's frame (the axis is its z after alignment: we take the
    frame just before the motion op, rotated so z is the axis), the chain end's frame, and
    the moving elements."""
    els = model.chains[chain].elements
    q0 = np.zeros((1, len(model.joint_names)))
    ops = model.ops(chain)
    fr = forward(ops, model.values, q0, keep=True)
    frames, moving = [], []
    k = -1
    for el in els:
        specs = el.op_specs()
        for s in specs:
            k += 1
            if s[3]:  # carries the joint variable
                if s[0] != "r":
                    raise ModelError(f"joint {el.name!r}: prismatic joints are not converted to DH yet")
                z = fr.axis[0, k]
                o = fr.origin[0, k]
                frames.append((o, z))
                moving.append(el)
    end = _frame(fr.rot[0], fr.pos[0])
    return frames, end, moving


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def _dh_chain(name: str, model: RobotModel, chain: str) -> list:
    axes, end, moving = _joint_frames(model, chain)
    if not axes:
        raise ModelError(f"chain {chain!r} has no moving joint to convert")
    n = len(axes)
    # frames F_0 .. F_n (4x4, in the chain base frame)
    o1, z1 = axes[0]
    ref = np.array([1.0, 0, 0]) if abs(z1[0]) < 0.9 else np.array([0, 1.0, 0])
    x0 = _unit(np.cross(z1, np.cross(ref, z1)))
    F = [_frame(np.column_stack([x0, np.cross(z1, x0), z1]), o1)]
    for i in range(1, n):
        p, zp = F[-1][:3, 3], F[-1][:3, 2]
        oi, zi = axes[i]
        c = np.cross(zp, zi)
        w = oi - p
        if np.linalg.norm(c) < 1e-9:
            # parallel axes: the normal from the previous origin, d = 0
            perp = w - (w @ zp) * zp
            x = _unit(perp) if np.linalg.norm(perp) > 1e-12 else F[-1][:3, 0]
            origin = oi - (w @ zp) * zp
        else:
            # the common normal of the lines p + s zp and oi + t zi
            a = np.array([[zp @ zp, -(zp @ zi)], [zp @ zi, -(zi @ zi)]])
            s, t = np.linalg.solve(a, np.array([w @ zp, w @ zi]))
            normal = (oi + t * zi) - (p + s * zp)
            x = _unit(normal) if np.linalg.norm(normal) > 1e-9 else _unit(c)
            origin = oi + t * zi
        F.append(_frame(np.column_stack([x, np.cross(zi, x), zi]), origin))
    F.append(F[-1].copy())  # frame n: after the last joint, no offset (theta = d = a = alpha = 0)
    rows = []
    for i in range(1, n + 1):
        A, B = F[i - 1], F[i]
        zp, xp, yp, p = A[:3, 2], A[:3, 0], A[:3, 1], A[:3, 3]
        x, z, o = B[:3, 0], B[:3, 2], B[:3, 3]
        clean = lambda v: 0.0 if abs(v) < 1e-12 else float(v)  # noqa: E731  (no "-0.000")
        theta = clean(math.atan2(x @ yp, x @ xp))
        d = clean((o - p) @ zp)
        a = clean((o - p) @ x)
        alpha = clean(math.atan2(np.cross(zp, z) @ x, zp @ z))
        el = moving[i - 1]
        rows.append(DHJoint(el.name, theta=theta, d=d, a=a, alpha=alpha, joint=el.joint,
                            limits=tuple(el.limits)))
    base = FixedTransform.from_matrix(f"{name}_base", F[0])
    tool = FixedTransform.from_matrix(f"{name}_tool", np.linalg.inv(F[n]) @ end)
    return [base, *rows, tool]


def dh_from_urdf(model: RobotModel, name: str | None = None) -> RobotModel:
    """The standard-DH model with the same kinematics as ``model`` (URDF joints; joint
    compliance, which DH rows cannot carry, must be zero and is dropped)."""
    if model.pose_only:
        raise ModelError(f"model {model.name!r} is pose-only: its arm is the flange pose each "
                         "sample reports, which has no joints to write as DH rows")
    bent = [i.name for i, v in zip(model.infos, model.values) if i.group == "compliance" and v != 0]
    if bent:
        raise ModelError(f"model {model.name!r}: DH rows cannot carry joint compliance "
                         f"({', '.join(bent)}); not converted")
    chains = {c: ChainSpec(c, _dh_chain(c, model, c)) for c in (model.arm, model.head)}
    f = model.fixture
    out = RobotModel(name=name or f"{model.name} (DH)", chains=chains,
                     fixture=Fixture(f.name, f.x, f.y, f.z, f.radius, f.rx, f.ry, f.rz, f.rpy0),
                     arm=model.arm, head=model.head,
                     description=f"standard DH of {model.name}",
                     base_names=(f"{model.arm}_base", f"{model.head}_base"),
                     camera_names=(f"{model.head}_tool",), meta=dict(model.meta))
    _check_same(model, out)
    return out


def _check_same(a: RobotModel, b: RobotModel) -> None:
    q = np.random.default_rng(0).uniform(-1.0, 1.0, (20, len(a.joint_names)))
    pa, pb = a.predict(q, orientation=a.fixture.oriented), b.predict(q, orientation=a.fixture.oriented)
    err = np.abs(pa.points - pb.points).max()
    if a.fixture.oriented:
        err = max(err, np.abs(pa.rotations - pb.rotations).max())
    if not err < 1e-9:
        raise ModelError(f"conversion of {a.name!r} does not reproduce its kinematics "
                         f"(difference {err:.3g}); not converted")


def _origin_attrs(t: np.ndarray) -> str:
    f = FixedTransform.from_matrix("o", t)
    xyz = " ".join(repr(0.0 if abs(v) < 1e-12 else float(v)) for v in (f.x, f.y, f.z))
    rpy = " ".join(repr(0.0 if abs(v) < 1e-12 else float(v)) for v in (f.rx, f.ry, f.rz))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _element_matrix(el) -> np.ndarray:
    ops = [(k, a, (getattr(el, f) if f is not None else c)) for k, a, f, _, c in el.op_specs()]
    t = np.eye(4)
    for kind, axis, v in ops:
        m = np.eye(4)
        i = "xyz".index(axis)
        if kind == "t":
            m[i, 3] = v
        else:
            c, s = math.cos(v), math.sin(v)
            j, k = (i + 1) % 3, (i + 2) % 3
            m[j, j] = m[k, k] = c
            m[k, j], m[j, k] = s, -s
        t = t @ m
    return t


def _fixed_joint(name: str, parent: str, child: str, t: np.ndarray) -> str:
    return (f'  <joint name={quoteattr(name)} type="fixed">\n'
            f'    <parent link={quoteattr(parent)}/>\n    <child link={quoteattr(child)}/>\n'
            f'    {_origin_attrs(t)}\n  </joint>')


def urdf_from_dh(model: RobotModel, base_link: str = "base") -> str:
    """A URDF (text) with ``model``'s kinematics at its current parameter values."""
    links = [base_link]
    joints = []
    for cname in (model.arm, model.head):
        parent = base_link
        pending = np.eye(4)  # fixed transform accumulated before the next joint
        for el in model.chains[cname].elements:
            if isinstance(el, DHJoint) and el.joint is not None:
                if el.kind != "revolute":
                    raise ModelError(f"DH row {el.name!r}: only revolute rows are written to URDF")
                # Rz(theta + q) Tz(d) Tx(a) Rx(alpha) [Ry(beta)]: the joint at the row's start
                child = f"{cname}_{el.name}_link"
                lo, hi = el.limits
                joints.append(f'  <joint name={quoteattr(el.joint)} type="revolute">\n'
                              f'    <parent link={quoteattr(parent)}/>\n    <child link={quoteattr(child)}/>\n'
                              f'    {_origin_attrs(pending @ _element_matrix(DHJoint("r", theta=el.theta)))}\n'
                              f'    <axis xyz="0 0 1"/>\n'
                              f'    <limit lower="{lo!r}" upper="{hi!r}" effort="0" velocity="0"/>\n'
                              f'  </joint>')
                links.append(child)
                parent = child
                rest = DHJoint("r", d=el.d, a=el.a, alpha=el.alpha, beta=el.beta,
                               convention=el.convention)
                if el.convention == "modified":
                    raise ModelError(f"DH row {el.name!r}: modified-DH rows are not written to URDF yet")
                pending = _element_matrix(rest)
            else:
                pending = pending @ _element_matrix(el)
        end = f"{cname}_end" if cname == model.arm else f"{cname}_camera"
        joints.append(_fixed_joint(end + "_joint", parent, end, pending))
        links.append(end)
        if cname == model.arm:
            f = model.fixture
            t = np.eye(4)
            t[:3, 3] = (f.x, f.y, f.z)
            if f.oriented:
                t[:3, :3] = model.target_rotation()
            joints.append(_fixed_joint(f"{cname}_target_joint", end, f"{cname}_target", t))
            links.append(f"{cname}_target")
    body = "\n".join(f"  <link name={quoteattr(l)}/>" for l in links) + "\n" + "\n".join(joints)
    return (f'<?xml version="1.0"?>\n<!-- {model.name}: written by viscal model convert; '
            f'camera link {model.head}_camera, target link {model.arm}_target (the fixture) -->\n'
            f'<robot name={quoteattr(model.name)}>\n{body}\n</robot>\n')
