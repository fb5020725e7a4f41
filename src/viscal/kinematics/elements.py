"""Chain elements: DH joints (standard / modified, optional Hayati beta) and fixed transforms.

Each element names its parameters and expands into elementary operations (see
:mod:`viscal.kinematics.chain`):

* standard DH:  ``Rz(theta + q) Tz(d) Tx(a) Rx(alpha) [Ry(beta)]``
* modified DH (Craig): ``Rx(alpha) [Ry(beta)] Tx(a) Rz(theta + q) Tz(d)``
* fixed transform (URDF ``<origin xyz rpy>``): ``T(x, y, z) Rz(rz) Ry(ry) Rx(rx)``

A prismatic DH joint adds its joint variable to ``d`` instead of ``theta``. A DH row with
no joint (``joint=None``) is a passive row whose parameters still exist and can be
calibrated (Robonaut Unit A's neck roll, always at 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from viscal.errors import ModelError

ANGLE, LENGTH = "angle", "length"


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

    def op_specs(self) -> list[tuple[str, str, str, bool]]:
        """(kind 'r'|'t', axis 'x'|'y'|'z', field, carries the joint variable) in order."""
        rev = self.joint is not None and self.kind == "revolute"
        pri = self.joint is not None and self.kind == "prismatic"
        beta = [("r", "y", "beta", False)] if self.beta is not None else []
        if self.convention == "standard":
            return ([("r", "z", "theta", rev), ("t", "z", "d", pri), ("t", "x", "a", False),
                     ("r", "x", "alpha", False)] + beta)
        return ([("r", "x", "alpha", False)] + beta +
                [("t", "x", "a", False), ("r", "z", "theta", rev), ("t", "z", "d", pri)])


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

    def op_specs(self) -> list[tuple[str, str, str, bool]]:
        return [("t", "x", "x", False), ("t", "y", "y", False), ("t", "z", "z", False),
                ("r", "z", "rz", False), ("r", "y", "ry", False), ("r", "x", "rx", False)]

    @classmethod
    def from_matrix(cls, name: str, t: np.ndarray) -> "FixedTransform":
        """The fixed transform equal to 4x4 matrix ``t`` (roll-pitch-yaw extracted)."""
        r = t[:3, :3]
        ry = float(np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0])))
        rz = float(np.arctan2(r[1, 0], r[0, 0]))
        rx = float(np.arctan2(r[2, 1], r[2, 2]))
        return cls(name, float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), rx, ry, rz)


@dataclass
class Fixture:
    """The calibration target: a sphere whose centre is at (x, y, z) m in the frame at the
    end of the arm chain (the hand frame); ``radius`` (m) is used by vision only."""

    name: str = "fixture"
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    radius: float = 0.035

    def fields(self) -> list[tuple[str, float, str]]:
        return [("x", self.x, LENGTH), ("y", self.y, LENGTH), ("z", self.z, LENGTH)]


Element = DHJoint | FixedTransform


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
