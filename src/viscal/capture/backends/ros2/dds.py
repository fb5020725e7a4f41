"""Thin helpers over the ``cyclonedds`` binding: a participant in the configured domain,
readers and writers with ROS 2's QoS, and taking only valid samples.

QoS (as ROS 2 sets them): sensor data -- joint states and camera topics -- are read best
effort with a short history (a best-effort reader matches both best-effort and reliable
writers); commands are written reliable, volatile, keep last 10 (what a ros2_control
JointTrajectoryController subscribes with). The DDS configuration itself (interfaces,
peers, discovery) is Cyclone's: it reads ``CYCLONEDDS_URI`` when the participant is made.
"""

from __future__ import annotations

import time


def participant(domain: int):
    from cyclonedds.domain import DomainParticipant

    return DomainParticipant(int(domain))


def sensor_qos(depth: int = 1, reliable: bool = False):
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    rel = Policy.Reliability.Reliable(duration(milliseconds=100)) if reliable \
        else Policy.Reliability.BestEffort
    return Qos(rel, Policy.History.KeepLast(depth), Policy.Durability.Volatile)


def command_qos():
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(Policy.Reliability.Reliable(duration(milliseconds=100)),
               Policy.History.KeepLast(10), Policy.Durability.Volatile)


def reader(dp, topic_name: str, msg_type, qos):
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from viscal.capture.backends.ros2.msgs import dds_topic

    return DataReader(dp, Topic(dp, dds_topic(topic_name), msg_type), qos=qos)


def writer(dp, topic_name: str, msg_type, qos):
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from viscal.capture.backends.ros2.msgs import dds_topic

    return DataWriter(dp, Topic(dp, dds_topic(topic_name), msg_type), qos=qos)


def take(rd, msg_type, n: int = 64) -> list:
    """The valid samples waiting in ``rd`` (dispose / unregister notices dropped)."""
    return [s for s in rd.take(N=n) if isinstance(s, msg_type)]


def matched(wr) -> int:
    """Number of readers matched to writer ``wr``."""
    return len(wr.get_matched_subscriptions())


def wait_acks(wr, seconds: float) -> bool:
    from cyclonedds.util import duration

    try:
        return bool(wr.wait_for_acks(duration(seconds=seconds)))
    except AttributeError:  # cyclonedds 11.0.1 DataWriter.wait_for_acks fails on its timeout path
        return False


def wall_stamp() -> float:
    """ROS time of a message stamped now: the system clock (s since the epoch)."""
    return time.time()
