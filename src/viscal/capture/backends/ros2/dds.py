"""Thin helpers over the ``cyclonedds`` binding: a participant in the configured domain,
readers and writers with ROS 2's QoS, and taking only valid samples.

QoS (as ROS 2 sets them): sensor data -- joint states and camera topics -- are read best
effort with a short history (a best-effort reader matches both best-effort and reliable
writers); commands are written reliable, volatile, keep last 10 (what a ros2_control
JointTrajectoryController subscribes with). The DDS configuration itself (interfaces,
peers, discovery) is Cyclone's: it reads ``CYCLONEDDS_URI`` when the participant is made.
A robot on this machine (the ROBOT.yaml's ``local: true``, which ``viscal sim ros2`` writes)
with ``CYCLONEDDS_URI`` unset gets :data:`LOOPBACK_URI` instead: loopback only, unicast
discovery, so that two processes on one machine find each other with nothing exported.
"""

from __future__ import annotations

import os
import time

# Cyclone DDS on the loopback interface only, discovery by unicast to 127.0.0.1 (no
# multicast; ports from the participant index): how two processes on one machine meet.
LOOPBACK_URI = ('<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" '
                'multicast="false"/></Interfaces><AllowMulticast>false</AllowMulticast>'
                '</General><Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer '
                'Address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')
_domains: dict = {}  # domain id -> the cyclonedds Domain made here with LOOPBACK_URI (kept alive)


def uri() -> str:
    """The DDS configuration Cyclone reads from the environment ('' when unset)."""
    return os.environ.get("CYCLONEDDS_URI", "").strip()


def on_loopback(local: bool) -> bool:
    """True when :func:`participant` puts a participant of a ``local`` robot on loopback."""
    return bool(local) and not uri()


def participant(domain: int, local: bool = False):
    """A participant in DDS ``domain``; with ``local`` and ``CYCLONEDDS_URI`` unset, the
    domain is first created in this process with :data:`LOOPBACK_URI` (once per domain id;
    a domain this process already has keeps its configuration)."""
    from cyclonedds.core import DDSException
    from cyclonedds.domain import Domain, DomainParticipant

    domain = int(domain)
    if on_loopback(local) and domain not in _domains:
        try:
            _domains[domain] = Domain(domain, LOOPBACK_URI)
        except DDSException:  # the domain exists here already (made by an earlier participant)
            pass
    return DomainParticipant(domain)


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
