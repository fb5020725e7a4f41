"""Built-in models of NASA's Robonaut (Nickels & Huber, Table I), right arm and neck (and,
as variant ``both``, the left arm too).

The paper's Table I is read as **standard DH** (``Rz(theta) Tz(d) Tx(a) Rx(alpha)``), not
as the printed ``Trans(x,a) Rot(x,alpha) Trans(z,d) Rot(z,theta)`` formula: read that way
every consecutive pair of joint axes is perpendicular, and with the neck base turned 180
degrees about the chest's vertical the neck chain's last frame *is* an optical frame (x
right, y down, z along the line of sight, tilted 30 degrees down by the -60 degree pitch
offset). The printed formula gives a degenerate arm (wrist pitch parallel to wrist yaw)
and collinear neck pitch and roll axes. See ``docs/kinematics.md`` for the evidence.

Base frame (chest): x forward, y left, z up, origin where the shoulder-roll and neck-yaw
axes meet. Arm base: z0 points to the robot's right (``rx = +90 deg``), so d1 is the
chest-to-shoulder distance. Neck base: z up, x backward (``rz = 180 deg``), so d8 is the
chest-to-neck height. The eye mount is nominally the identity: the eye (left camera) frame
is the neck's last DH frame.

Left arm (variant ``both``, e.g. ``robonaut-a+both``): the paper gives only the right arm's
table; the left arm is *assumed* to be its mirror image in the chest's x-z plane (the
sagittal plane): base ``rx = -90 deg`` (z0 to the robot's left), every alpha and theta
offset negated, lengths equal, and each joint's positive sense mirrored, so that joint
angles ``-q`` put the left fixture at the mirror image of where ``q`` puts the right one
(checked in ``tests/test_multiarm.py``); limits mirrored. Its chain is ``left_arm``, its
joints ``left_arm.<row>``, its fixture ``left_fixture`` (the same position in its hand
frame), its base ``left_arm_base``; the paper's ties apply to it as well.

Joint limits are not given in the paper; the ones here are assumptions that make a
plausible humanoid workspace with the fixture in front of the eyes (documented in
``docs/kinematics.md``). Angles in rad, lengths in m.
"""

from __future__ import annotations

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.elements import ChainSpec, DHJoint, Fixture, FixedTransform, Tie
from viscal.kinematics.model import RobotModel, Target

DEG = np.pi / 180.0
CM = 0.01

# Table I: (row, theta deg, d cm, alpha deg, a cm, limits deg)
ARM_TABLE_I = [
    ("shoulder_roll", 0.0, 30.48, -90.0, -6.35, (-170, 170)),
    ("shoulder_pitch", 0.0, 0.0, 90.0, 6.35, (-150, 100)),
    ("elbow_roll", 0.0, 36.83, -90.0, -5.08, (-170, 170)),
    ("elbow_pitch", 0.0, 0.0, 90.0, 5.08, (-150, 10)),
    ("wrist_roll", 0.0, 36.83, -90.0, 0.0, (-170, 170)),
    ("wrist_pitch", -90.0, 0.0, 90.0, 0.0, (-80, 80)),
    ("wrist_yaw", 0.0, -1.27, 0.0, 3.81, (-40, 40)),
]
NECK_TABLE_I = [
    ("yaw", 0.0, 28.575, 90.0, -5.08, (-60, 60)),
    ("pitch", -60.0, 0.0, 90.0, -11.96, (-30, 30)),
    ("roll", -90.0, 2.92, 0.0, 0.0, (-30, 30)),
]
# Table II: the paper's full calibration of Unit A (theta deg, d cm, alpha deg, a cm).
ARM_TABLE_II = [(-8.444, 31.856, -90, -5.056), (-1.535, 0, 90, 5.056), (-2.013, 35.498, -90, -0.99),
                (-3.780, 0, 90, 0.99), (3.414, 35.498, -90, 0), (-95.58, 0, 90, 0),
                (4.227, -0.053, 0, 11.358)]
NECK_TABLE_II = [(-1.057, 28.292, 90, -6.773), (-59.969, 0, 90, -12.667), (-90.0, 2.537, 0, 0)]

# Footnotes 2 and 3 of Table I: other designs' shoulder (d1) and neck (d8) lengths, cm.
VARIANTS = {"shoulder32.94": ("arm", "shoulder_roll", 32.94),
            "neck27.31": ("neck", "yaw", 27.31)}

# The paper's symmetric pairs, tied in a full calibration (Table II: a2 = -a1, a4 = -a3, d5 = d3).
TIES = [Tie("arm.shoulder_pitch.a", "arm.shoulder_roll.a", -1.0),
        Tie("arm.elbow_pitch.a", "arm.elbow_roll.a", -1.0),
        Tie("arm.wrist_roll.d", "arm.elbow_roll.d", 1.0)]

FIXTURE = Fixture("fixture", x=0.10, y=0.0, z=0.05, radius=0.035)
BOTH = "both"  # the variant with the left arm as well


def _rows(chain: str, table, values=None, active_roll: bool = True,
          mirror: bool = False) -> list[DHJoint]:
    rows = []
    m = -1.0 if mirror else 1.0
    for k, (name, th, d, al, a, lim) in enumerate(table):
        if values is not None:
            th, d, al, a = values[k]
        passive = chain == "neck" and name == "roll" and not active_roll
        lo, hi = (-lim[1], -lim[0]) if mirror else lim
        rows.append(DHJoint(name, theta=m * th * DEG, d=d * CM, a=a * CM, alpha=m * al * DEG,
                            joint=None if passive else f"{chain}.{name}",
                            limits=(lo * DEG, hi * DEG)))
    return rows


def robonaut(unit: str = "A", variants: tuple[str, ...] = (), table: str = "I") -> RobotModel:
    """Robonaut's right arm (7 DOF) and neck (3 DH rows) with Table I's (or II's) values.

    Unit A's neck roll is a passive row (always at 0, still calibrated as an offset);
    Unit B's is an active joint. ``variants`` picks Table I's footnote designs
    (``shoulder32.94``: d1 = 32.94 cm; ``neck27.31``: d8 = 27.31 cm)."""
    unit = unit.upper()
    if unit not in ("A", "B"):
        raise ModelError(f"unknown Robonaut unit {unit!r} (A or B)")
    arm_vals = ARM_TABLE_II if table == "II" else None
    neck_vals = NECK_TABLE_II if table == "II" else None
    arm = _rows("arm", ARM_TABLE_I, arm_vals)
    neck = _rows("neck", NECK_TABLE_I, neck_vals, active_roll=unit == "B")
    both = BOTH in variants
    for v in variants:
        if v == BOTH:
            continue
        if v not in VARIANTS:
            raise ModelError(f"unknown Robonaut design variant {v!r} "
                             f"(known: {', '.join(sorted([*VARIANTS, BOTH]))})")
        chain, row, d_cm = VARIANTS[v]
        next(r for r in (arm if chain == "arm" else neck) if r.name == row).d = d_cm * CM
    name = f"robonaut-{unit.lower()}" + "".join(f"+{v}" for v in variants)
    chains = {
        "arm": ChainSpec("arm", [FixedTransform("arm_base", rx=90 * DEG), *arm]),
        "neck": ChainSpec("neck", [FixedTransform("neck_base", rz=180 * DEG), *neck,
                                   FixedTransform("eye_mount")]),
    }
    more, ties, bases = [], list(TIES), ["arm_base", "neck_base"]
    if both:
        left = _rows("left_arm", ARM_TABLE_I, arm_vals, mirror=True)
        for v in variants:
            if v in VARIANTS and VARIANTS[v][0] == "arm":
                next(r for r in left if r.name == VARIANTS[v][1]).d = VARIANTS[v][2] * CM
        chains["left_arm"] = ChainSpec("left_arm", [FixedTransform("left_arm_base", rx=-90 * DEG),
                                                    *left])
        more = [Target("left_arm", Fixture(**{**vars(FIXTURE), "name": "left_fixture"}))]
        ties += [Tie("left_" + t.follower, "left_" + t.leader, t.factor) for t in TIES]
        bases.append("left_arm_base")
    arms = "both arms" if both else "right arm"
    return RobotModel(name=name, chains=chains, fixture=Fixture(**vars(FIXTURE)),
                      description=f"NASA Robonaut Unit {unit}, {arms} and neck, Table {table} "
                                  "(Nickels & Huber), read as standard DH"
                                  + ("; the left arm assumed the mirror of the right" if both
                                     else ""),
                      ties=ties, base_names=tuple(bases), camera_names=("eye_mount",),
                      more_targets=more)
