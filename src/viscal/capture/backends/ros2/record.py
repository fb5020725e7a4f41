"""Record while collecting: each sample's raw ROS 2 messages into a ROS 2 bag.

For every sample a :class:`~.driver.Ros2Robot` measures, the bag gets the messages as
they came off the wire -- the ``JointState`` messages of the ``before`` s up to the frame
and until one stamped after it, the ``CameraInfo`` and the depth ``Image`` or
``PointCloud2`` the sample was measured in -- serialised back to their CDR bytes (the
same bytes ROS 2 writes; :mod:`.msgs`). The bag is written with the ``rosbags`` writer
(extra ``viscal[ros]``), in MCAP storage, rosbag2 metadata version 8, so that
``viscal ingest BAG --settle S`` (S at most the ROBOT.yaml's ``settle.duration``) re-processes
the collection offline, e.g. with a better BallFinder: every recorded window holds a still
period (the settled robot) with exactly the frame the sample was measured in.

Timestamps in the bag are the receipt times (ns since the epoch); the messages keep
their header stamps, which ingestion uses.
"""

from __future__ import annotations

import time
from pathlib import Path

from viscal.errors import DataError

BEFORE = 2.0  # s of joint states recorded before each sample's frame (the settled robot)


class BagRecorder:
    """A ROS 2 bag folder at ``path`` (must not exist yet), topics from ``cfg``."""

    def __init__(self, path: str, cfg, storage: str = "mcap"):
        try:
            from rosbags.rosbag2 import StoragePlugin, Writer
            from rosbags.typesys import Stores, get_typestore
        except ImportError:  # pragma: no cover - depends on the installed extras
            raise DataError("recording a bag needs the 'rosbags' package: "
                            "pip install 'viscal[ros]'", path=path) from None
        self.path = str(path)
        if Path(path).exists():
            raise DataError("the bag folder exists already; give a new one to --record-bag "
                            "(a resumed collection records into a bag of its own)", path=path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(Path(path), version=8, storage_plugin=plugin)
        self._writer.open()
        ts = get_typestore(Stores.ROS2_HUMBLE)
        add = self._writer.add_connection
        self._conn = {"joints": add(cfg.joint_states.topic, cfg.joint_states.type, typestore=ts),
                      "depth": add(cfg.depth.topic, cfg.depth.type, typestore=ts),
                      "info": add(cfg.info.topic, cfg.info.type, typestore=ts)}
        self.samples = 0
        self._last_joint_ns = -1  # a joint message is written once, even if windows overlap

    def sample(self, joints: list, info, info_ns: int, depth, depth_ns: int) -> None:
        """Write one sample: ``joints`` a list of (receipt ns, JointState message),
        ``info`` / ``depth`` the CameraInfo and the depth message with their receipt ns."""
        out = [(t, "joints", msg) for t, msg in joints if t > self._last_joint_ns]
        out += [(info_ns, "info", info), (depth_ns, "depth", depth)]
        for t, key, msg in sorted(out, key=lambda x: x[0]):
            self._writer.write(self._conn[key], int(t), msg.serialize())
        if joints:
            self._last_joint_ns = max(self._last_joint_ns, max(t for t, _ in joints))
        self.samples += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def wall_ns() -> int:
    return time.time_ns()
