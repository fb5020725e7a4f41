"""Pose-only robots: a hand-eye model whose arm is the flange pose the robot reports.

Most hand-eye users have no joint angles, only the controller's flange (tool) pose in the
robot's base frame per view (``x y z rx ry rz``, ROS TF ``base -> tool0``). Such a model's
moving chain is one :class:`~viscal.kinematics.elements.FlangePose` (the sample's flange
pose, joint columns ``flange.x, .y, .z`` m and ``flange.rx, .ry, .rz`` rad, a rotation
vector) followed by a mount; the other chain is the other mount alone:

* ``eye-in-hand``: camera chain = flange pose, ``camera_joint`` (flange -> camera);
  target chain = ``target_joint`` (base -> target);
* ``eye-to-hand``: camera chain = ``camera_joint`` (base -> camera); target chain =
  flange pose, ``target_joint`` (flange -> target).

The mounts are fixed :class:`~viscal.kinematics.elements.URDFJoint` elements at the
identity whose corrections are groups ``camera`` and ``target`` -- exactly the mounts of a
``model from-urdf --setup`` model: the same priors (10 cm / 10 deg), the same ``--free
camera,target``, the same closed-form (AX = XB) start, the same mounts and ``--tf-yaml``
(frames named by ``frame`` names in ``meta``). The fixture offset is the target mount's
twin (group ``geometry``), as with a named target joint. What pose-only data cannot have
-- joint offsets, link geometry, compliance, base transforms -- is refused by the
parameter selection with the reason (:func:`refusal`).
"""

from __future__ import annotations

from viscal.errors import CalibrationError, ModelError
from viscal.kinematics.elements import ChainSpec, Fixture, FlangePose, Strain, URDFJoint
from viscal.kinematics.model import RobotModel

SETUPS = ("eye-in-hand", "eye-to-hand")
# the groups a pose-only model has no parameter of, and why
MISSING = {
    "offsets": "its arm is the flange pose the robot reports, so there are no joint angles "
               "and no joint offsets",
    "geometry": "its arm is the flange pose the robot reports, so there is no link geometry "
                "(the fixture offset is the target mount's twin and stays held)",
    "compliance": "its arm is the flange pose the robot reports, so there are no joints to "
                  "deflect",
    "base": "the flange poses are given in the robot's base frame, so there is no base "
            "transform to calibrate",
}


def model_from_poses(setup: str, flange_frame: str = "tool0", base_frame: str = "base_link",
                     camera_frame: str = "camera_optical_frame", target_frame: str = "target",
                     name: str | None = None, target_pose: bool = True,
                     vision: bool = True) -> RobotModel:
    """The pose-only hand-eye model of ``setup`` (see the module doc). ``target_pose``:
    the target's orientation is measured (a board); ``vision``: the camera's measurement
    strain (group ``vision``) as in ``model from-urdf``."""
    if setup not in SETUPS:
        raise ModelError(f"unknown setup {setup!r} for a pose-only robot ({', '.join(SETUPS)})")
    for what, frame in (("flange", flange_frame), ("base", base_frame),
                        ("camera", camera_frame), ("target", target_frame)):
        if not frame or not frame.strip() or any(c.isspace() for c in frame):
            raise ModelError(f"--{what}-frame {frame!r} is not a frame name (no spaces)")
    flange = FlangePose("flange", frame=flange_frame, base_frame=base_frame)
    camera = URDFJoint("camera_joint", group="camera")
    target = URDFJoint("target_joint", group="target")
    if setup == "eye-in-hand":
        chains = {"arm": ChainSpec("arm", [target]), "head": ChainSpec("head", [flange, camera])}
    else:
        chains = {"arm": ChainSpec("arm", [flange, target]), "head": ChainSpec("head", [camera])}
    fixture = Fixture("fixture", radius=0.035, group="geometry")
    if target_pose:
        fixture.rx = fixture.ry = fixture.rz = 0.0
    meta = {"robot": "pose-only", "setup": setup, "base_link": base_frame,
            "flange_frame": flange_frame, "camera_link": camera_frame,
            "target_link": target_frame, "camera_joint": "camera_joint",
            "target_joint": "target_joint"}
    where = "on the flange" if setup == "eye-in-hand" else "fixed in the base frame"
    return RobotModel(
        name=name or f"pose-only {setup}", chains=chains, fixture=fixture, arm="arm",
        head="head", meta=meta, strain=Strain() if vision else None,
        description=f"pose-only robot, {setup}: the flange pose {base_frame} -> "
                    f"{flange_frame} from each sample (columns flange.x..flange.rz); camera "
                    f"{camera_frame} {where}, target {target_frame} "
                    + ("fixed in the base frame" if setup == "eye-in-hand" else "on the flange"))


def refusal(model: RobotModel, pattern: str) -> str | None:
    """Why ``pattern`` (a group name) cannot be freed on ``model``, or None."""
    if not model.pose_only or pattern not in MISSING:
        return None
    return (f"--free {pattern}: model {model.name!r} is pose-only: {MISSING[pattern]} "
            "(free camera, target, vision)")


def check_mode(model: RobotModel, mode: str) -> None:
    """A mode that frees only what pose-only data cannot have is refused."""
    if model.pose_only and mode == "daily":
        raise CalibrationError(f"--mode daily estimates joint offsets; model {model.name!r} is "
                               f"pose-only: {MISSING['offsets']} (use --mode custom --free "
                               "camera,target, or full)")
