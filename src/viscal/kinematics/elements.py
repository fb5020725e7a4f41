"""Chain elements: DH joints (standard / modified, optional Hayati beta) and fixed transforms.

Each element names its parameters and expands into elementary operations (see
:mod:`viscal.kinematics.chain`):

* standard DH:  ``Rz(theta + q) Tz(d) Tx(a) Rx(alpha) [Ry(beta)]``
* modified DH (Craig): ``Rx(alpha) [Ry(beta)] Tx(a) Rz(theta + q) Tz(d)``
* fixed transform (URDF ``<origin xyz rpy>``): ``T(x, y, z) Rz(rz) Ry(ry) Rx(rx)``
* URDF joint: its nominal ``<origin>`` (constants), a small origin correction
  ``T(dx, dy, dz) Rz(drz) Ry(dry) Rx(drx)`` (parameters, 0 nominally, so never near a
  gimbal lock), then the motion about (or along) its ``<axis>`` by ``q + offset``

A prismatic DH joint adds its joint variable to ``d`` instead of ``theta``. A DH row with
no joint (``joint=None``) is a passive row whose parameters still exist and can be
calibrated (Robonaut Unit A's neck roll, always at 0).
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ModelError

ANGLE, LENGTH = "angle", "length"
# joint compliance: rad per N m (revolute) or m per N (prismatic), see kinematics.gravity
COMPLIANCE = "compliance"
# dimensionless (a strain of the measured points, see Strain)
RATIO = "ratio"
# the camera-to-joints time offset (s, see viscal.kinematics.timing)
TIME = "time"
SI_UNIT = {ANGLE: "rad", LENGTH: "m", COMPLIANCE: "rad/(N m)", RATIO: "1", TIME: "s"}
# paper-style displays: (factor from SI, unit)
DISPLAY = {ANGLE: (180.0 / np.pi, "deg"), LENGTH: (100.0, "cm"),
           COMPLIANCE: (180.0 / np.pi, "deg/(N m)"), RATIO: (100.0, "%"),
           TIME: (1000.0, "ms")}


@dataclass
class DHJoint:
    """One Denavit-Hartenberg row; angles in rad, lengths in m.

    ``joint`` is the joint's name in calibration sets (None for a passive row);
    ``limits`` are the joint's (lower, upper) range in rad (or m if prismatic)."""

    name: str
    theta: float = 0.0
    d: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    beta: float | None = None
    convention: str = "standard"
    joint: str | None = None
    kind: str = "revolute"
    limits: tuple[float, float] = (-np.pi, np.pi)

    def __post_init__(self):
        if self.convention not in ("standard", "modified"):
            raise ModelError(f"DH row {self.name!r}: convention must be 'standard' or 'modified', "
                             f"not {self.convention!r}")
        if self.kind not in ("revolute", "prismatic"):
            raise ModelError(f"DH row {self.name!r}: joint type must be 'revolute' or 'prismatic', "
                             f"not {self.kind!r}")
        lo, hi = self.limits
        if not lo < hi:
            raise ModelError(f"DH row {self.name!r}: joint limits {self.limits} are empty")

    def fields(self) -> list[tuple[str, float, str]]:
        """(field, value, ANGLE|LENGTH) for every parameter of this row, in op order."""
        out = [("theta", self.theta, ANGLE), ("d", self.d, LENGTH), ("a", self.a, LENGTH),
               ("alpha", self.alpha, ANGLE)]
        if self.beta is not None:
            out.append(("beta", self.beta, ANGLE))
        return out

    def op_specs(self) -> list[OpSpec]:
        """The elementary operations in order (see :data:`OpSpec`)."""
        rev = self.joint is not None and self.kind == "revolute"
        pri = self.joint is not None and self.kind == "prismatic"
        beta = [("r", "y", "beta", False, 0.0)] if self.beta is not None else []
        if self.convention == "standard":
            return ([("r", "z", "theta", rev, 0.0), ("t", "z", "d", pri, 0.0),
                     ("t", "x", "a", False, 0.0), ("r", "x", "alpha", False, 0.0)] + beta)
        return ([("r", "x", "alpha", False, 0.0)] + beta +
                [("t", "x", "a", False, 0.0), ("r", "z", "theta", rev, 0.0),
                 ("t", "z", "d", pri, 0.0)])


@dataclass
class FixedTransform:
    """A rigid transform with six parameters: translation (m) then fixed-axis roll-pitch-yaw
    (rad) as in URDF: ``T(x, y, z) Rz(rz) Ry(ry) Rx(rx)``."""

    name: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    def fields(self) -> list[tuple[str, float, str]]:
        return [("x", self.x, LENGTH), ("y", self.y, LENGTH), ("z", self.z, LENGTH),
                ("rz", self.rz, ANGLE), ("ry", self.ry, ANGLE), ("rx", self.rx, ANGLE)]

    def op_specs(self) -> list[OpSpec]:
        return _six_ops(("x", "y", "z", "rz", "ry", "rx"))

    @classmethod
    def from_matrix(cls, name: str, t: np.ndarray) -> "FixedTransform":
        """The fixed transform equal to 4x4 matrix ``t`` (roll-pitch-yaw extracted; at a
        gimbal lock, pitch = +-90 deg, the yaw is set to 0 and the roll carries the rest)."""
        r = t[:3, :3]
        ry = float(np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0])))
        if np.hypot(r[0, 0], r[1, 0]) < 1e-10:
            rz = 0.0
            c, s = np.cos(ry), np.sin(ry)
            m = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]) @ r  # Ry(ry)^T r = Rx(rx)
            rx = float(np.arctan2(m[2, 1], m[1, 1]))
        else:
            rz = float(np.arctan2(r[1, 0], r[0, 0]))
            rx = float(np.arctan2(r[2, 1], r[2, 2]))
        return cls(name, float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), rx, ry, rz)


@dataclass
class Fixture:
    """The calibration target at (x, y, z) m in the frame at the end of the arm chain (the
    hand frame): a sphere's centre (``radius`` m, used by vision only), or, with an
    orientation, a target frame such as a chessboard whose full pose is measured. The
    orientation is a nominal roll-pitch-yaw ``rpy0`` (rad, constants) followed by a small
    correction ``Rz(rz) Ry(ry) Rx(rx)`` (the parameters), so that a board held near
    pitch +-90 deg is no gimbal lock for the calibration."""

    name: str = "fixture"
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    radius: float = 0.035
    rx: float | None = None
    ry: float | None = None
    rz: float | None = None
    rpy0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # parameter group of x..rz: "target" (the target's mount), or "geometry" where a URDF
    # joint is the target's mount and the fixture is only its redundant twin
    group: str = "target"

    @property
    def oriented(self) -> bool:
        return self.rx is not None

    def fields(self) -> list[tuple[str, float, str]]:
        out = [("x", self.x, LENGTH), ("y", self.y, LENGTH), ("z", self.z, LENGTH)]
        if self.oriented:
            out += [("rz", self.rz, ANGLE), ("ry", self.ry, ANGLE), ("rx", self.rx, ANGLE)]
        return out

    def op_specs(self) -> list[OpSpec]:
        ops = _six_ops(("x", "y", "z", "rz", "ry", "rx"))
        if not self.oriented:
            return ops[:3]
        r, p, w = self.rpy0
        nominal = [(k, a, None, False, float(v)) for k, a, v in
                   (("r", "z", w), ("r", "y", p), ("r", "x", r)) if v != 0.0]
        return ops[:3] + nominal + ops[3:]


# (kind 'r' | 't', local axis 'x' | 'y' | 'z', parameter field or None for a constant,
#  carries the joint variable, constant value)
OpSpec = tuple


def _six_ops(fields) -> list[OpSpec]:
    kinds = ("t", "t", "t", "r", "r", "r")
    axes = ("x", "y", "z", "z", "y", "x")
    return [(k, a, f, False, 0.0) for k, a, f in zip(kinds, axes, fields)]


def _axis_alignment(axis) -> tuple[float, float]:
    """(phi, theta) with Rz(phi) Ry(theta) e_z = axis (unit)."""
    a = np.asarray(axis, dtype=float)
    return float(np.arctan2(a[1], a[0])) if np.hypot(a[0], a[1]) > 1e-12 else 0.0, \
        float(np.arccos(np.clip(a[2], -1.0, 1.0)))


@dataclass
class URDFJoint:
    """A URDF joint: nominal ``<origin>`` (xyz m, rpy rad), ``<axis>``, type (revolute,
    continuous, prismatic or fixed) and name (``joint``; None for fixed joints).

    Calibration parameters: ``offset`` (rad or m, added to the joint reading; not for fixed
    joints) and the origin correction ``dx, dy, dz`` (m), ``drx, dry, drz`` (rad), applied
    after the nominal origin. ``group`` overrides the correction's parameter group
    (``camera``, ``target``, ``base``; default ``geometry``). ``compliance`` (rad per N m,
    or m per N if prismatic; None = not modelled) is the joint's deflection per unit
    gravity torque (group ``compliance``, see :mod:`viscal.kinematics.gravity`); it has
    no operation of its own: the model adds ``compliance * torque(q)`` to the joint."""

    name: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    kind: str = "fixed"
    joint: str | None = None
    limits: tuple[float, float] = (-np.pi, np.pi)
    offset: float = 0.0
    dx: float = 0.0
    dy: float = 0.0
    dz: float = 0.0
    drx: float = 0.0
    dry: float = 0.0
    drz: float = 0.0
    group: str | None = None
    compliance: float | None = None

    def __post_init__(self):
        if self.kind not in ("revolute", "continuous", "prismatic", "fixed"):
            raise ModelError(f"URDF joint {self.name!r}: unsupported type {self.kind!r} "
                             "(revolute, continuous, prismatic, fixed)")
        if self.kind != "fixed":
            n = float(np.linalg.norm(self.axis))
            if not n > 0:
                raise ModelError(f"URDF joint {self.name!r}: its axis is zero")
            self.axis = tuple(float(v) / n for v in self.axis)
            if self.joint is None:
                self.joint = self.name
        else:
            self.joint = None
            if self.compliance is not None:
                raise ModelError(f"URDF joint {self.name!r}: a fixed joint has no compliance")

    @property
    def moving(self) -> bool:
        return self.kind != "fixed"

    def fields(self) -> list[tuple[str, float, str]]:
        out = [("offset", self.offset, LENGTH if self.kind == "prismatic" else ANGLE)] \
            if self.moving else []
        out += [("dx", self.dx, LENGTH), ("dy", self.dy, LENGTH), ("dz", self.dz, LENGTH),
                ("drz", self.drz, ANGLE), ("dry", self.dry, ANGLE), ("drx", self.drx, ANGLE)]
        return out + ([("compliance", self.compliance, COMPLIANCE)]
                      if self.compliance is not None else [])

    def op_specs(self) -> list[OpSpec]:
        x, y, z = self.xyz
        r, p, w = self.rpy
        ops: list[OpSpec] = [(k, a, None, False, float(v)) for k, a, v in
                             (("t", "x", x), ("t", "y", y), ("t", "z", z),
                              ("r", "z", w), ("r", "y", p), ("r", "x", r)) if v != 0.0]
        ops += _six_ops(("dx", "dy", "dz", "drz", "dry", "drx"))
        if self.moving:
            phi, theta = _axis_alignment(self.axis)
            align = [(k, a, None, False, v) for k, a, v in (("r", "z", phi), ("r", "y", theta))
                     if v != 0.0]
            motion = ("r" if self.kind != "prismatic" else "t", "z", "offset", True, 0.0)
            ops += align + [motion] + [(k, a, None, False, -v) for k, a, _, _, v in reversed(align)]
        return ops


@dataclass
class Strain:
    """A small symmetric strain ``S`` of the camera's 3-D measurements (dimensionless): the
    camera measures ``(I + S) p`` for a target at ``p`` in the eye frame. It is the
    first-order effect of what a rigid mount cannot express -- focal lengths and principal
    point a fraction of a percent off (PnP or stereo depth), a board printed at the wrong
    scale: anisotropic scales (``sxx``, ``syy``, ``szz``) and shears (``sxy``, ``sxz``,
    ``syz``). Its rotation part would be the camera mount's, so ``S`` is symmetric.
    Parameters ``vision.sxx`` ...; group ``vision``."""

    name: str = "vision"
    sxx: float = 0.0
    syy: float = 0.0
    szz: float = 0.0
    sxy: float = 0.0
    sxz: float = 0.0
    syz: float = 0.0

    FIELDS = ("sxx", "syy", "szz", "sxy", "sxz", "syz")

    def fields(self) -> list[tuple[str, float, str]]:
        return [(f, getattr(self, f), RATIO) for f in self.FIELDS]


@dataclass
class StereoRig:
    """The stereo head's rig errors against its nominal calibration (``fx``, ``fy``,
    ``cx``, ``cy`` px, ``baseline`` m: constants), the parameters of group ``vision`` when
    its calibration is in the loop (see :mod:`viscal.kinematics.stereo`): focal scales
    ``sfx``, ``sfy`` and baseline scale ``sb`` (dimensionless), principal-point offsets
    ``ocx``, ``ocy`` and the right image's ``dcx`` in units of the focal length (rad), the
    right camera's residual rotation ``rx``, ``ry``, ``rz`` (rad). Parameters ``rig.sfx`` ..."""

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    name: str = "rig"
    sfx: float = 0.0
    sfy: float = 0.0
    ocx: float = 0.0
    ocy: float = 0.0
    sb: float = 0.0
    dcx: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    FIELDS = ("sfx", "sfy", "ocx", "ocy", "sb", "dcx", "rx", "ry", "rz")
    RATIOS = ("sfx", "sfy", "sb")

    @property
    def nominal(self) -> tuple[float, float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy, self.baseline)

    def fields(self) -> list[tuple[str, float, str]]:
        return [(f, getattr(self, f), RATIO if f in self.RATIOS else ANGLE) for f in self.FIELDS]

    def prior_sigmas(self) -> dict[str, float]:
        """Default prior standard deviation of each rig error: what a good factory (or
        checkerboard) stereo calibration of such a head leaves, with some margin -- focal
        and baseline scales 0.5 %, left principal point 2 px, the right image's disparity
        offset 0.5 px, the right camera's rotation 0.1 deg per axis (SI: 1 for scales,
        rad for the rest). A rig certificate that states its own uncertainties overrides
        them through the model's ``priors:``."""
        deg = math.pi / 180.0
        return {"sfx": 0.005, "sfy": 0.005, "ocx": 2.0 / self.fx, "ocy": 2.0 / self.fy,
                "sb": 0.005, "dcx": 0.5 / self.fx, "rx": 0.1 * deg, "ry": 0.1 * deg,
                "rz": 0.1 * deg}


POSE_FIELDS = ("x", "y", "z", "rx", "ry", "rz")


@dataclass
class FlangePose:
    """The robot's reported flange (tool) pose in its base frame, read from each sample:
    the arm of a pose-only robot (a controller's ``x y z rx ry rz``, ROS TF ``base ->
    tool0``), with no joint angles and no kinematic parameters. Its six joint columns are
    ``<name>.x, .y, .z`` (m) and ``<name>.rx, .ry, .rz`` (rad, a rotation vector); the
    transform is ``T(x, y, z) exp([r]x)``. It must be the first element of its chain: the
    chain then starts at the sample's flange frame (see
    :meth:`viscal.kinematics.model.RobotModel.start_frames`). ``frame`` and ``base_frame``
    name the two frames (for the mounts' parent frames and ROS transforms)."""

    name: str = "flange"
    frame: str = "tool0"
    base_frame: str = "base_link"

    # the range of each column: +-5 m for the position, +-pi for a rotation vector's
    # components (a rotation vector's norm is at most pi)
    LIMITS = ((-5.0, 5.0),) * 3 + ((-math.pi, math.pi),) * 3

    @property
    def joints(self) -> list[str]:
        return [f"{self.name}.{f}" for f in POSE_FIELDS]

    def fields(self) -> list[tuple[str, float, str]]:
        return []

    def op_specs(self) -> list[OpSpec]:
        return []


def pose_matrices(q6: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotations (N, 3, 3), positions (N, 3)) of flange poses ``q6`` (N, 6): x, y, z (m)
    and a rotation vector (rad), by Rodrigues' formula (exact at small angles)."""
    q6 = np.asarray(q6, dtype=float)
    w = q6[:, 3:6]
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-4
    th2 = th * th
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(w)
    rot = np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)
    return rot, q6[:, :3].copy()


def left_jacobians(w: np.ndarray) -> np.ndarray:
    """(N, 3, 3) left Jacobians of SO(3) at rotation vectors ``w`` (N, 3): the angular
    velocity (base frame) of ``exp([w]x)`` per unit change of each component of ``w``,
    ``I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2`` (series below 1e-4 rad)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-4
    th2 = th * th
    safe = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    c = np.where(small, 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0,
                 (safe - np.sin(safe)) / (safe ** 3))
    k = skew(w)
    return np.eye(3) + b[:, None, None] * k + c[:, None, None] * (k @ k)


def skew(w: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    out = np.zeros((len(w), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return out


Element = DHJoint | FixedTransform | URDFJoint | FlangePose


@dataclass
class Tie:
    """``follower = factor * leader`` (absolute values), e.g. a symmetric pair ``a2 = -a1``."""

    follower: str
    leader: str
    factor: float = 1.0


@dataclass
class ChainSpec:
    """A named chain from the base (chest) frame: its elements in order."""

    name: str
    elements: list[Element] = field(default_factory=list)
