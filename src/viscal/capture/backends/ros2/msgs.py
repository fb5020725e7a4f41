"""ROS 2 message types as Cyclone DDS IDL structs, so that viscal speaks ROS 2's wire
protocol without a ROS install.

Each struct carries the type name ROS 2's middleware registers on the wire
(``sensor_msgs::msg::dds_::JointState_``), fields in the order and of the CDR types of
the ``.msg`` definition (Humble and later: ``CameraInfo`` fields ``d``, ``k``, ``r``,
``p``). ROS 2 puts topics in the DDS name space ``rt/`` (:func:`dds_topic`).

Bulk octets: the ``data`` field of ``Image`` and ``PointCloud2`` is declared
``sequence[uint8]`` (so the type information sent in discovery says ``sequence<octet>``,
as a ROS 2 peer expects), but the binding's own encoder for it packs one Python int per
byte (~0.1 s for a 640x480 float image, the ~9.5 frames/s limit measured here). On the
wire a ``sequence<octet>`` is a 4-byte length then the bytes, exactly what the binding's
encoder of ``bytes`` fields writes with one copy; :func:`_bulk_octets` installs that
encoder for these fields after the type is built. Values may then be ``bytes``,
``bytearray``, ``memoryview`` or a contiguous numpy array; received values are ``bytes``
(``numpy.frombuffer`` views them without a copy).
"""


import math
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32

ROS2_TYPES: dict[str, type] = {}  # "sensor_msgs/msg/Image" -> struct


def dds_topic(name: str) -> str:
    """The DDS topic of ROS 2 topic ``name``: ``/joint_states`` -> ``rt/joint_states``."""
    return "rt/" + name.lstrip("/")


def _ros(ros_name: str):
    def reg(cls):
        ROS2_TYPES[ros_name] = cls
        return cls
    return reg


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def from_seconds(cls, t: float) -> "Time":
        sec = int(t // 1)
        return cls(sec, min(int(round((t - sec) * 1e9)), 999_999_999))

    def seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def from_seconds(cls, t: float) -> "Duration":
        """Rounded up to the nanosecond: a move is never given less time than planned."""
        ns = math.ceil(t * 1e9)
        return cls(ns // 1_000_000_000, ns % 1_000_000_000)

    def seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@_ros("sensor_msgs/msg/JointState")
@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64] = field(default_factory=list)
    velocities: sequence[float64] = field(default_factory=list)
    accelerations: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)
    time_from_start: Duration = field(default_factory=Duration)


@_ros("trajectory_msgs/msg/JointTrajectory")
@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header = field(default_factory=Header)
    joint_names: sequence[str] = field(default_factory=list)
    points: sequence[JointTrajectoryPoint] = field(default_factory=list)


@_ros("sensor_msgs/msg/Image")
@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: sequence[uint8] = field(default_factory=bytes)


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32 = 0
    y_offset: uint32 = 0
    height: uint32 = 0
    width: uint32 = 0
    do_rectify: bool = False


@_ros("sensor_msgs/msg/CameraInfo")
@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    distortion_model: str = ""
    d: sequence[float64] = field(default_factory=list)
    k: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: array[float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: uint32 = 0
    binning_y: uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@dataclass
class PointField(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    name: str = ""
    offset: uint32 = 0
    datatype: uint8 = 0
    count: uint32 = 0


@_ros("sensor_msgs/msg/PointCloud2")
@dataclass
class PointCloud2(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    fields: sequence[PointField] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: uint32 = 0
    row_step: uint32 = 0
    data: sequence[uint8] = field(default_factory=bytes)
    is_dense: bool = False


def _bulk_octets(cls: type, member: str = "data") -> bool:
    """Encode ``cls.member`` (a ``sequence<octet>``) in one copy instead of per byte; the
    bytes on the wire are identical. False (the binding's own encoder is kept) where this
    binding's internals are not as expected."""
    from cyclonedds.idl._machinery import BytesMachine

    class OctetSequence(BytesMachine):
        def serialize(self, buffer, value, *args, **kw):
            super().serialize(buffer, memoryview(value).cast("B"), *args, **kw)

    try:
        idl = cls.__idl__
        idl.populate()
        done = False
        for machine in (idl.v1_machine, idl.v2_machine):
            members = getattr(machine, "members_machines", None)
            if isinstance(members, dict) and member in members:
                members[member] = OctetSequence()
                done = True
        return done
    except Exception:  # pragma: no cover - another binding version
        return False


BULK = {cls.__name__: _bulk_octets(cls) for cls in (Image, PointCloud2)}
