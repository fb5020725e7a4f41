"""The ROBOT.yaml of a ROS 2 robot: what ``--robot ros2:ROBOT.yaml`` reads.

Units: rad, rad/s, s. Schema 1::

    viscal-ros2-robot: 1
    robot: robonaut-a                  # viscal model (built-in or model file) of the joints
    domain_id: 0                       # optional: default ROS_DOMAIN_ID, else 0
    local: true                        # optional: the robot runs on this machine (default false)
    joint_states: {topic: /joint_states, type: sensor_msgs/msg/JointState}
    camera:
      depth: {topic: /head/depth/image_rect, type: sensor_msgs/msg/Image}  # or PointCloud2
      info: {topic: /head/depth/camera_info, type: sensor_msgs/msg/CameraInfo}
      reliable: false                  # QoS of the camera topics (ROS 2 sensor data: best effort)
    controllers:                       # ros2_control JointTrajectoryControllers
    - topic: /arm_controller/joint_trajectory
      type: trajectory_msgs/msg/JointTrajectory
      joints: [arm.shoulder_roll, ...] # viscal names; each joint in exactly one controller
    joints:                            # viscal name -> the robot's name and limits (rad)
      arm.shoulder_roll: {name: left_arm_joint0, min: -1.2, max: 1.2}
    max_speed: 0.6                     # rad/s, the fastest any joint may be commanded
    settle: {still_speed: 0.01, duration: 0.5, tolerance: 0.01, timeout: 60.0}
    timeouts: {connect: 10.0, joint_states: 0.5, frame: 5.0}

``local: true`` (``viscal sim ros2`` writes it) says the robot is a process on this machine:
with ``CYCLONEDDS_URI`` unset, both sides then use loopback-only DDS
(:data:`~viscal.capture.backends.ros2.dds.LOOPBACK_URI`); a set ``CYCLONEDDS_URI`` always wins.

Every joint of the model must be mapped, and only those; a wrong name, message type,
number or a joint in no controller is a :class:`~viscal.errors.DataError` naming the
file, line and field. Read through :mod:`viscal.yamlfile`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from viscal.errors import DataError, ViscalError
from viscal.fileio import atomic_write_text
from viscal.yamlfile import number_hint, read_yaml

SCHEMA_KEY = "viscal-ros2-robot"
SCHEMA = 1
JOINT_TYPES = ("sensor_msgs/msg/JointState",)
DEPTH_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/PointCloud2")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
COMMAND_TYPES = ("trajectory_msgs/msg/JointTrajectory",)
SETTLE = {"still_speed": 0.01, "duration": 0.5, "tolerance": 0.01, "timeout": 60.0}
TIMEOUTS = {"connect": 10.0, "joint_states": 0.5, "frame": 5.0}


@dataclass
class Topic:
    """A ROS 2 topic (``/joint_states``) and its message type (``sensor_msgs/msg/JointState``)."""

    topic: str
    type: str


@dataclass
class Controller:
    """A JointTrajectoryController's command topic and the viscal joints it moves."""

    topic: str
    joints: list[str]
    type: str = COMMAND_TYPES[0]


@dataclass
class RobotConfig:
    path: str
    robot: str                       # model spec as written (resolved against the file)
    joint_names: list[str]           # viscal names, in the model's order
    ros_names: list[str]             # the robot's names, same order
    limits: np.ndarray               # (J, 2) rad
    max_speed: float                 # rad/s
    joint_states: Topic
    depth: Topic
    info: Topic
    controllers: list[Controller]
    domain_id: int | None = None
    camera_reliable: bool = False
    settle: dict = field(default_factory=lambda: dict(SETTLE))
    timeouts: dict = field(default_factory=lambda: dict(TIMEOUTS))
    # the depth camera's noise model for the BallFinder (viscal.vision.DepthNoiseModel
    # fields, SI: sigma_1m, sigma_min, correlation_gain, common_1m), None = the default
    depth_noise: dict | None = None
    local: bool = False              # the robot runs on this machine: loopback DDS by default

    def domain(self) -> int:
        """The DDS domain: the file's ``domain_id``, else ``ROS_DOMAIN_ID``, else 0."""
        if self.domain_id is not None:
            return self.domain_id
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        if not text.isdigit() or int(text) > 232:
            raise DataError(f"ROS_DOMAIN_ID={text!r} is not a domain id (0-232)")
        return int(text)


def _topic_name(doc, where, value) -> str:
    if not isinstance(value, str) or not value.strip("/") or any(c.isspace() for c in value):
        raise doc.error(where, f"a topic name such as /joint_states, got {value!r}")
    return "/" + value.strip().lstrip("/")


def _topic(doc, data: dict, where: tuple, types: tuple[str, ...], shown=None) -> Topic:
    """The topic at ``where`` in ``data`` (errors located at ``shown``, default ``where``)."""
    spec, at = data, where
    where = where if shown is None else shown
    for k in at:
        if isinstance(spec, dict):
            spec = spec.get(k)
        elif isinstance(spec, list) and isinstance(k, int) and k < len(spec):
            spec = spec[k]
        else:
            spec = None
    if not isinstance(spec, dict):
        raise doc.error(where, "needs a mapping {topic: /name, type: pkg/msg/Type}")
    _keys(doc, spec, where, ("topic", "type"))
    kind = spec.get("type")
    if kind not in types:
        raise doc.error(where + ("type",), f"message type {kind!r} is not supported here; "
                                           f"use {' or '.join(types)}")
    return Topic(_topic_name(doc, where + ("topic",), spec.get("topic")), kind)


def _keys(doc, spec: dict, where: tuple, allowed) -> None:
    extra = [k for k in spec if k not in allowed]
    if extra:
        raise doc.error(where + (extra[0],), f"unknown field {extra[0]!r} (known: "
                                             f"{', '.join(allowed)})")


def _number(doc, where, value, *, positive=True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise doc.error(where, f"needs a finite number, got {value!r}{number_hint(value)}")
    if positive and value <= 0:
        raise doc.error(where, f"must be positive, got {value!r}")
    return float(value)


def _numbers(doc, data, key: str, defaults: dict) -> dict:
    spec = data.get(key, {})
    if not isinstance(spec, dict):
        raise doc.error((key,), "needs a mapping")
    _keys(doc, spec, (key,), tuple(defaults))
    return {k: _number(doc, (key, k), spec.get(k, v)) for k, v in defaults.items()}


def _model(doc, robot):
    from viscal.robots import load_robot

    if not isinstance(robot, str) or not robot:
        raise doc.error(("robot",), "names the viscal model: a built-in robot or a model file")
    spec = robot
    beside = Path(doc.path).parent / robot  # a model file: beside the robot file
    if beside.exists():
        spec = str(beside)
    try:
        return spec, load_robot(spec)
    except ViscalError as exc:
        raise doc.error(("robot",), f"cannot load the model: {exc}") from None


def read_robot_config(path: str | Path) -> RobotConfig:
    """The ROBOT.yaml at ``path``, checked (module doc); DataError with file, line, field."""
    path = str(path)
    doc = read_yaml(path, DataError, "ROS 2 robot file")
    data = doc.data
    if not isinstance(data, dict):
        raise DataError("a ROS 2 robot file is a YAML mapping", path=path, line=doc.line(()))
    if data.get(SCHEMA_KEY) != SCHEMA or isinstance(data.get(SCHEMA_KEY), bool):
        raise doc.error((SCHEMA_KEY,), f"not a viscal ROS 2 robot file (needs "
                                       f"'{SCHEMA_KEY}: {SCHEMA}', got {data.get(SCHEMA_KEY)!r})")
    _keys(doc, data, (), (SCHEMA_KEY, "robot", "domain_id", "local", "joint_states", "camera",
                          "controllers", "joints", "max_speed", "settle", "timeouts"))
    spec, model = _model(doc, data.get("robot"))
    domain = data.get("domain_id")
    if domain is not None and (isinstance(domain, bool) or not isinstance(domain, int)
                               or not 0 <= domain <= 232):
        raise doc.error(("domain_id",), f"a DDS domain id 0-232, got {domain!r}")
    local = data.get("local", False)
    if not isinstance(local, bool):
        raise doc.error(("local",), f"true (the robot runs on this machine) or false, got "
                                    f"{local!r}")
    joint_states = _topic(doc, data, ("joint_states",), JOINT_TYPES)
    cam = data.get("camera")
    if not isinstance(cam, dict):
        raise doc.error(("camera",), "needs a mapping with depth and info topics")
    _keys(doc, cam, ("camera",), ("depth", "info", "reliable", "depth_noise"))
    depth = _topic(doc, data, ("camera", "depth"), DEPTH_TYPES)
    info = _topic(doc, data, ("camera", "info"), INFO_TYPES)
    reliable = cam.get("reliable", False)
    if not isinstance(reliable, bool):
        raise doc.error(("camera", "reliable"), f"true or false, got {reliable!r}")
    depth_noise = None
    if "depth_noise" in cam:
        noise = cam["depth_noise"]
        fields = ("sigma_1m", "sigma_min", "correlation_gain", "common_1m")
        if not isinstance(noise, dict):
            raise doc.error(("camera", "depth_noise"), f"a mapping of {', '.join(fields)}")
        _keys(doc, noise, ("camera", "depth_noise"), fields)
        for k, v in noise.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 or v == float("inf"):
                raise doc.error(("camera", "depth_noise", k), f"a non-negative number, got {v!r}")
        depth_noise = {k: float(v) for k, v in noise.items()}

    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise doc.error(("joints",), "needs a mapping: viscal joint name -> {name, min, max}")
    for name in joints:
        if name not in model.joint_names:
            raise doc.error(("joints", name), f"unknown joint {name!r}: model {model.name!r} "
                                              f"has {', '.join(model.joint_names)}")
    missing = [n for n in model.joint_names if n not in joints]
    if missing:
        raise doc.error(("joints",), f"joints of model {model.name!r} not mapped: "
                                     f"{', '.join(missing)}")
    ros_names, limits = [], []
    for name in model.joint_names:
        j = joints[name]
        where = ("joints", name)
        if not isinstance(j, dict):
            raise doc.error(where, "needs a mapping {name: ROBOT_JOINT, min: rad, max: rad}")
        _keys(doc, j, where, ("name", "min", "max"))
        ros = j.get("name")
        if not isinstance(ros, str) or not ros:
            raise doc.error(where + ("name",), f"the robot's joint name, got {ros!r}")
        lo = _number(doc, where + ("min",), j.get("min"), positive=False)
        hi = _number(doc, where + ("max",), j.get("max"), positive=False)
        if not lo < hi:
            raise doc.error(where + ("max",), f"max {hi:g} must exceed min {lo:g} rad")
        if max(abs(lo), abs(hi)) > 4 * math.pi:
            raise doc.error(where, f"limits [{lo:g}, {hi:g}] are not radians")
        ros_names.append(ros)
        limits.append((lo, hi))
    dup = [n for n in ros_names if ros_names.count(n) > 1]
    if dup:
        raise doc.error(("joints",), f"robot joint {dup[0]!r} is mapped twice")

    ctrls = data.get("controllers")
    if not isinstance(ctrls, list) or not ctrls:
        raise doc.error(("controllers",), "needs a list of {topic, type, joints}")
    controllers, owner = [], {}
    for i, c in enumerate(ctrls):
        where = ("controllers", i)
        if not isinstance(c, dict):
            raise doc.error(where, "needs a mapping {topic, type, joints}")
        _keys(doc, c, where, ("topic", "type", "joints"))
        t = _topic(doc, {"c": {"topic": c.get("topic"), "type": c.get("type")}}, ("c",),
                   COMMAND_TYPES, shown=where)
        names = c.get("joints")
        if not isinstance(names, list) or not names:
            raise doc.error(where + ("joints",), "needs a list of viscal joint names")
        for k, n in enumerate(names):
            if n not in joints:
                raise doc.error(where + ("joints", k), f"unknown joint {n!r} (not in joints)")
            if n in owner:
                raise doc.error(where + ("joints", k), f"joint {n!r} is already commanded by "
                                                       f"controller {owner[n]}")
            owner[n] = i
        controllers.append(Controller(t.topic, list(names), t.type))
    idle = [n for n in model.joint_names if n not in owner]
    if idle:
        raise doc.error(("controllers",), f"joints in no controller: {', '.join(idle)}")
    if "max_speed" not in data:
        raise doc.error(("max_speed",), "needs the speed limit in rad/s")
    max_speed = _number(doc, ("max_speed",), data["max_speed"])
    return RobotConfig(path, spec, list(model.joint_names), ros_names, np.array(limits),
                       max_speed, joint_states, depth, info, controllers, domain, reliable,
                       _numbers(doc, data, "settle", SETTLE),
                       _numbers(doc, data, "timeouts", TIMEOUTS), depth_noise, local)


def config_dict(cfg: RobotConfig) -> dict:
    """The file contents of ``cfg`` (plain data, for :func:`write_robot_config`)."""
    out = {SCHEMA_KEY: SCHEMA, "robot": cfg.robot}
    if cfg.domain_id is not None:
        out["domain_id"] = cfg.domain_id
    if cfg.local:
        out["local"] = True
    out["joint_states"] = {"topic": cfg.joint_states.topic, "type": cfg.joint_states.type}
    out["camera"] = {"depth": {"topic": cfg.depth.topic, "type": cfg.depth.type},
                     "info": {"topic": cfg.info.topic, "type": cfg.info.type},
                     "reliable": cfg.camera_reliable,
                     **({"depth_noise": dict(cfg.depth_noise)} if cfg.depth_noise else {})}
    out["controllers"] = [{"topic": c.topic, "type": c.type, "joints": list(c.joints)}
                          for c in cfg.controllers]
    out["joints"] = {n: {"name": r, "min": float(lo), "max": float(hi)}
                     for n, r, (lo, hi) in zip(cfg.joint_names, cfg.ros_names, cfg.limits)}
    out["max_speed"] = cfg.max_speed
    out["settle"] = dict(cfg.settle)
    out["timeouts"] = dict(cfg.timeouts)
    return out


def write_robot_config(path: str | Path, cfg: RobotConfig) -> None:
    """Write ``cfg`` as a ROBOT.yaml, atomically."""
    text = ("# viscal: a ROS 2 robot (topics, joint names, limits in rad, speed in rad/s, "
            "times in s)\n" + yaml.safe_dump(config_dict(cfg), sort_keys=False, width=10_000,
                                             default_flow_style=None))
    atomic_write_text(path, text, DataError)
