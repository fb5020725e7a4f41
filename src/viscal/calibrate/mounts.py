"""The camera and target mounts of a model as rigid transforms in their parent frames --
what a ROS user pastes into a launch file -- and their static-transform text.

A *mount* is the rigid part of a chain after its last moving joint: the elements of group
``camera`` at the end of the camera (head) chain, of group ``target`` at the end of the
target (arm) chain plus the fixture (the target frame in the hand frame). For a URDF model
its transform is given from the *parent link* of the mount's first joint to the camera
link (the target frame), composing each joint's ``<origin>`` with its calibrated
correction -- exactly what the calibrated URDF (``viscal model to-urdf``) gives between
those two links. The first joint is the one the model names (``meta['camera_joint']`` /
``meta['target_joint']``), else the first whose child link carries nothing but the camera
(target) -- ``camera_joint`` from ``panda_link8`` rather than the flange joint above it --
moved up to include every joint whose correction is not zero, so the transform is always
the whole calibration. Units: m, rad; quaternions (qx, qy, qz, qw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.kinematics.chain import forward
from viscal.kinematics.elements import FlangePose, URDFJoint
from viscal.kinematics.model import RobotModel

ROLES = ("camera", "target")
CORRECTIONS = ("dx", "dy", "dz", "drx", "dry", "drz")


@dataclass
class Mount:
    """One mount: the transform ``matrix`` (4x4) of frame ``child`` in frame ``parent``
    through the elements ``joints`` (and, for the target, the fixture)."""

    role: str
    parent: str
    child: str
    joints: list[str]
    matrix: np.ndarray
    nominal: np.ndarray | None = None  # the same transform in the initial model
    notes: list[str] = field(default_factory=list)

    @property
    def xyz(self) -> np.ndarray:
        return self.matrix[:3, 3].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """(qx, qy, qz, qw), qw >= 0."""
        q = Rotation.from_matrix(self.matrix[:3, :3]).as_quat()
        return -q if q[3] < 0 else q

    @property
    def rpy(self) -> np.ndarray:
        """URDF roll-pitch-yaw (rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
        return Rotation.from_matrix(self.matrix[:3, :3]).as_euler("xyz")

    def change(self) -> tuple[float, float] | None:
        """(translation m, rotation rad) from the nominal transform to this one."""
        if self.nominal is None:
            return None
        return difference(self.nominal, self.matrix)

    def as_dict(self) -> dict:
        out = {"parent": self.parent, "child": self.child, "joints": self.joints,
               "xyz": self.xyz.tolist(), "quaternion": self.quaternion.tolist(),
               "rpy": self.rpy.tolist()}
        if self.nominal is not None:
            nom = Mount(self.role, self.parent, self.child, self.joints, self.nominal)
            t, r = self.change()
            out["nominal"] = {"xyz": nom.xyz.tolist(), "quaternion": nom.quaternion.tolist(),
                              "rpy": nom.rpy.tolist()}
            out["change"] = {"translation": t, "rotation": r}
        if self.notes:
            out["notes"] = list(self.notes)
        return out


def difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(distance m, rotation angle rad) between two rigid transforms (4x4)."""
    t = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    r = float(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude())
    return t, r


def _op_ranges(model: RobotModel, chain: str) -> list[tuple[int, int]]:
    """(first, end) op indices of each element of ``chain``."""
    out, k = [], 0
    for el in model.chains[chain].elements:
        n = len(el.op_specs())
        out.append((k, k + n))
        k += n
    return out


def _matrix(ops, values: np.ndarray, n_joints: int) -> np.ndarray:
    f = forward(list(ops), values, np.zeros((1, n_joints)), keep=False)
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = f.rot[0], f.pos[0]
    return t


def mount_elements(model: RobotModel, role: str) -> list[int]:
    """Indices (in their chain) of the elements after the chain's last moving joint: the
    ``role`` mount ('camera': the head chain, 'target': the arm chain)."""
    chain = model.head if role == "camera" else model.arm
    els = model.chains[chain].elements
    last = max((k for k, e in enumerate(els)
                if getattr(e, "joint", None) is not None or isinstance(e, FlangePose)), default=-1)
    return list(range(last + 1, len(els)))


def segment(model: RobotModel, role: str, start: int, values: np.ndarray | None = None) -> np.ndarray:
    """The transform (4x4) from the frame before element ``start`` of the role's chain to
    the camera (eye) frame or the target frame, at parameter ``values`` (default the
    model's); the elements from ``start`` on must not move."""
    values = model.values if values is None else np.asarray(values, dtype=float)
    chain = model.head if role == "camera" else model.arm
    first = _op_ranges(model, chain)[start][0] if model.chains[chain].elements[start:] else \
        len(model.ops(chain))
    ops = list(model.ops(chain)[first:])
    if role == "target":
        ops += model._target_ops[len(model.ops(model.arm)):]
    return _matrix(ops, values, len(model.joint_names))


def _urdf(model: RobotModel):
    from viscal.robots.urdf import URDF
    path = model.meta.get("urdf")
    if not path:
        return None
    try:
        return URDF(path, force=True)
    except Exception:  # noqa: BLE001 -- the file moved: name frames by joints instead
        return None


MISSING_URDF = "cannot read the model's URDF {path}: frames named after joints"


def _missing_urdf(model: RobotModel, urdf) -> str | None:
    """The note of a model whose ``meta.urdf`` names a file that cannot be read."""
    path = model.meta.get("urdf")
    return MISSING_URDF.format(path=path) if path and urdf is None else None


def _only_end(urdf, joint: str, end: str) -> bool:
    """Does the child link of ``joint`` carry nothing but the path to ``end`` and what is
    below ``end``?"""
    child = urdf.joints[joint].find("child").get("link")
    below = [l for l in urdf.links if child in urdf.lineage(l)]
    path = set(urdf.lineage(end))
    return all(l in path or end in urdf.lineage(l) for l in below)


def _start(model: RobotModel, role: str, els: list[int], urdf) -> int:
    chain = model.chains[model.head if role == "camera" else model.arm].elements
    end = model.meta.get("camera_link" if role == "camera" else "target_link")
    start = els[0]
    named = model.meta.get(f"{role}_joint")
    names = [chain[k].name for k in els]
    if named in names:
        start = els[names.index(named)]
    elif urdf is not None and end in urdf.links:
        for k in els:
            if chain[k].name in urdf.joints and _only_end(urdf, chain[k].name, end):
                start = k
                break
    corrected = [k for k in els if isinstance(chain[k], URDFJoint)
                 and any(getattr(chain[k], f) != 0.0 for f in CORRECTIONS)]
    return min([start, *corrected])


def mounts(model: RobotModel, initial: RobotModel | None = None) -> dict[str, Mount]:
    """The camera and target mounts of ``model`` (see the module doc); with ``initial``
    (the model before calibration, same structure) each carries its nominal transform."""
    urdf = _urdf(model)
    out = {}
    for role in ROLES:
        els = mount_elements(model, role)
        chain = model.chains[model.head if role == "camera" else model.arm].elements
        if not els and role == "camera":
            continue
        if els:
            start = _start(model, role, els, urdf)
        else:
            start = len(chain)  # the target is the fixture alone, on the last moving link
        first = chain[start] if start < len(chain) else None
        if first is not None and urdf is not None and first.name in urdf.joints:
            parent = urdf.joints[first.name].find("parent").get("link")
        elif first is None and urdf is not None and chain and chain[-1].name in urdf.joints:
            parent = urdf.joints[chain[-1].name].find("child").get("link")
        elif start == 0:
            parent = model.meta.get("base_link", "base")
        elif isinstance(chain[start - 1], FlangePose):
            parent = chain[start - 1].frame  # a pose-only robot's flange frame
        else:
            parent = f"{chain[start - 1].name} (child frame)"
        names = [e.name for e in chain[start:]]
        notes = [n for n in (_missing_urdf(model, urdf),) if n]
        if role == "camera":
            child = model.meta.get("camera_link", f"{model.head} eye")
        else:
            link = model.meta.get("target_link", f"{model.arm} hand")
            f = model.fixture
            names.append(f.name)
            nominal_fixture = (f.x, f.y, f.z) == (0.0, 0.0, 0.0) and \
                (not f.oriented or (f.rx, f.ry, f.rz) == (0.0, 0.0, 0.0) and f.rpy0 == (0.0, 0.0, 0.0))
            child = link if nominal_fixture else f"{link}_target"
            if not nominal_fixture:
                notes.append(f"the target frame is {link} moved by the fixture offset: a frame "
                             "of its own")
        nom = segment(initial, role, start) if initial is not None else None
        out[role] = Mount(role, parent, child, names, segment(model, role, start), nom, notes)
    return out


def mounts_dict(model: RobotModel, initial: RobotModel | None = None) -> dict:
    """``mounts`` as plain data for JSON (m, rad)."""
    return {role: m.as_dict() for role, m in mounts(model, initial).items()}


def mount_lines(ms: dict[str, Mount]) -> list[str]:
    """Text lines: each mount as xyz (m), quaternion and rpy (rad), and its change."""
    out = []
    for role, m in ms.items():
        out.append(f"  {role}: {m.child} in {m.parent}  (through {', '.join(m.joints)})")
        out.append("    xyz (m)          " + " ".join(f"{v:+.6f}" for v in m.xyz))
        out.append("    qx qy qz qw      " + " ".join(f"{v:+.6f}" for v in m.quaternion))
        out.append("    rpy (rad)        " + " ".join(f"{v:+.6f}" for v in m.rpy))
        ch = m.change()
        if ch is not None:
            out.append(f"    change from the initial model: {ch[0] * 1000:.2f} mm, "
                       f"{math.degrees(ch[1]):.3f} deg")
        out += [f"    ({n})" for n in m.notes]
    return out


# ----- static transforms for ROS ----------------------------------------------------------

def _num(v: float) -> str:
    return repr(0.0 if abs(v) < 1e-15 else float(v))


def ros2_args(m: Mount) -> list[str]:
    """Arguments of ROS 2's ``static_transform_publisher`` (named form)."""
    x, y, z = m.xyz
    qx, qy, qz, qw = m.quaternion
    return ["--x", _num(x), "--y", _num(y), "--z", _num(z), "--qx", _num(qx), "--qy", _num(qy),
            "--qz", _num(qz), "--qw", _num(qw), "--frame-id", m.parent, "--child-frame-id", m.child]


def ros1_args(m: Mount) -> list[str]:
    """Arguments of ROS 1's ``tf2_ros static_transform_publisher`` (x y z qx qy qz qw
    parent child)."""
    return [*(_num(v) for v in m.xyz), *(_num(v) for v in m.quaternion), m.parent, m.child]


def tf_text(ms: dict[str, Mount], model_name: str, roles=ROLES) -> str:
    """A YAML document: per mount its transform, the static_transform_publisher command
    lines for ROS 2 and ROS 1, and a ROS 2 launch snippet in both the YAML and the Python
    launch formats."""
    import yaml

    chosen = [ms[r] for r in roles if r in ms]
    nodes_yaml = [{"node": {"pkg": "tf2_ros", "exec": "static_transform_publisher",
                            "name": f"viscal_{m.role}_mount", "args": " ".join(ros2_args(m))}}
                  for m in chosen]
    py = ["from launch import LaunchDescription", "from launch_ros.actions import Node", "",
          "", "def generate_launch_description():",
          f"    # viscal: calibrated mounts of {model_name}", "    return LaunchDescription(["]
    for m in chosen:
        py.append(f"        Node(package='tf2_ros', executable='static_transform_publisher', "
                  f"name='viscal_{m.role}_mount',")
        py.append(f"             arguments={ros2_args(m)!r}),")
    py.append("    ])")
    doc = {"viscal-tf": 1, "model": model_name,
           "units": "m; quaternion (qx, qy, qz, qw); rpy rad (R = Rz(yaw) Ry(pitch) Rx(roll))",
           "transforms": [{"role": m.role, "parent": m.parent, "child": m.child,
                           "xyz": [float(v) for v in m.xyz],
                           "quaternion": [float(v) for v in m.quaternion],
                           "rpy": [float(v) for v in m.rpy],
                           "ros2": "ros2 run tf2_ros static_transform_publisher "
                                   + " ".join(ros2_args(m)),
                           "ros1": "rosrun tf2_ros static_transform_publisher "
                                   + " ".join(ros1_args(m))} for m in chosen],
           "launch_yaml": yaml.safe_dump({"launch": nodes_yaml}, sort_keys=False),
           "launch_py": "\n".join(py) + "\n"}
    head = ("# Static transforms of the calibrated mounts (viscal). Publish them only for frames\n"
            "# your robot_state_publisher does not already publish from the URDF (else use the\n"
            "# calibrated URDF of `viscal model to-urdf`): a frame has one parent in TF.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, width=1000, default_flow_style=None)


def write_tf(path: str, model: RobotModel, initial: RobotModel | None = None) -> dict[str, Mount]:
    """Write :func:`tf_text` of ``model``'s mounts to ``path`` atomically."""
    from viscal.errors import ViscalError
    from viscal.fileio import atomic_write_text
    ms = mounts(model, initial)
    lost = _missing_urdf(model, _urdf(model))
    if lost:  # the frame names would be joints' names, not TF frames: never a launch file
        from viscal.errors import ModelError
        raise ModelError(f"--tf-yaml: {lost} (the URDF moved? a model file's urdf is relative "
                         "to its own folder)")
    atomic_write_text(path, tf_text(ms, model.name), ViscalError)
    return ms
